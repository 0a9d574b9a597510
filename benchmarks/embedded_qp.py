"""Embedded QP solver candidates (docs/embedded.md): the C tick's active-set solver, CasADi's qrqp, ProxSuite."""

from __future__ import annotations

import json

from _common import row, setup

from biped_slide.bench.embedded_qp import bench_embedded_qp
from biped_slide.bench.solvers import recorded_qps
from biped_slide.controller import BalanceController

args, model, equations, provider, recordings = setup(__doc__)
qps = recorded_qps(model, recordings, provider, limit=300 if args.quick else 10**9)
layout = BalanceController(model, provider=provider, backend="python").layout
result = bench_embedded_qp(model, qps, layout.tau)
for name, e in result.items():
    print(row(name, e) + f"  iterations {e['iterations_median']:.0f}, failures {e['failures']}/{e['qps']}, "
          f"max torque diff {e['max_torque_diff']:.1e} (unpolished {e['max_torque_diff_unpolished']:.1e}), "
          f"max primal diff {e['max_primal_diff']:.1e}")  # fmt: skip
print(json.dumps(result))
