"""3. QP solvers on the recorded QPs: time per solve and largest torque difference from the controller."""

from __future__ import annotations

import math

from _common import row, setup

from biped_slide.bench.solvers import bench_solvers, recorded_qps
from biped_slide.controller import BalanceController

args, model, equations, provider, recordings = setup(__doc__)
qps = recorded_qps(model, recordings, provider, limit=300 if args.quick else 10**9)
layout = BalanceController(model, provider=provider).layout
result = bench_solvers(qps, {"median_us": math.nan, "p99_us": math.nan, "max_us": math.nan}, layout.tau)
for key, e in result.items():
    if key == "controller":
        continue
    if not e.get("installed"):
        print(f"{e['label']:60s} not installed")
    elif "error" in e:
        print(f"{e['label']:60s} failed: {e['error']}")
    else:
        print(row(e["label"][:60], e) + f"  failures {e['failures']}, max torque diff {e['max_torque_diff']:.1e}")
