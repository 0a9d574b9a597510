"""Embedded QP solver candidates, timed from C (docs/embedded.md): the C tick's active-set solver, CasADi's
generated qrqp, ProxSuite behind a C ABI."""

from __future__ import annotations

import json

from _common import setup

from biped_slide.bench.embedded_qp import bench_embedded_qp
from biped_slide.bench.solvers import recorded_qps
from biped_slide.controller import BalanceController

args, model, equations, provider, recordings = setup(__doc__)
qps = recorded_qps(model, recordings, provider, limit=300 if args.quick else 10**9)
layout = BalanceController(model, provider=provider, backend="python").layout
result = bench_embedded_qp(model, qps, layout.tau)
for shape, group in result.items():
    print(f"QPs of (n, n_eq, n_in) = ({shape.replace('x', ', ')}): {group['count']} ({group['flight_qps']} in flight)")
    for name in ("active_set", "qrqp", "proxsuite_cold", "proxsuite_warm"):
        e = group[name]
        print(f"  {name:16s} median {e['median_us']:8.2f} us  p99 {e['p99_us']:8.2f}  max {e['max_us']:9.1f}  "
              f"iterations {e['mean_iterations']:.2f}  failures {e['failures']}  "
              f"torque diff {e['max_torque_diff']:.1e} "
              f"(unpolished {e['max_torque_diff_unpolished']:.1e}), "
              f"off by > 1e-6: {e['torque_off_by_1e-6']}; failed or off: {e['failed_or_off_in_flight']} in flight, "
              f"{e['failed_or_off_in_contact']} in contact")  # fmt: skip
print(json.dumps(result))
