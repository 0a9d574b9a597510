"""Section 5 of the benchmarks: the tick against the number of extra inequality rows.

``JointAccelerationBounds`` rows (inactive) are added through
``BalanceController(extra_constraints=...)``; each controller variant is
built first, then the recording is replayed through each in turn, round
after round, so that a change of the machine's load spreads over all of them.
"""

from __future__ import annotations

import time

import numpy as np

from biped_slide.bench.inputs import Recording
from biped_slide.bench.tick import replay_steps
from biped_slide.bench.timing import stats
from biped_slide.controller import BalanceController, Mode
from biped_slide.controller.formulation import JointAccelerationBounds
from biped_slide.model import BipedModel
from biped_slide.terms import TermProvider

#: Extra inequality rows of the scaling benchmark.
EXTRA_ROWS = (0, 1, 2, 4, 8)


def bench_scaling(
    model: BipedModel,
    rec: Recording,
    provider: TermProvider,
    n_ticks: int,
    rounds: int = 1,
    extra_rows: tuple[int, ...] = EXTRA_ROWS,
) -> dict:
    """Section 5: whole step against the number of extra inequality rows (JointAccelerationBounds).

    Every controller is built first; then ``rounds`` rounds replay the
    recording through each in turn, so that a change of the machine's load
    spreads over all of them instead of biasing one.
    """
    short = rec.head(n_ticks)
    variants = (("compiled", True, True), ("compiled_proxsuite_every_tick", True, False), ("general", False, True))
    ctrls: dict[tuple[int, str], BalanceController] = {}
    build: dict[tuple[int, str], float] = {}
    for k in extra_rows:
        extra = (
            [JointAccelerationBounds([j % model.nq for j in range(k)], [400.0 + 10.0 * j for j in range(k)])]
            if k
            else []
        )
        for variant, compiled, hot in variants:
            t0 = time.perf_counter()
            ctrl = BalanceController(
                model, provider=provider, extra_constraints=extra, compiled_qp=compiled, backend="python"
            )
            build[k, variant] = time.perf_counter() - t0
            for solver in ctrl.solvers.values():
                solver.configure(hot_start=hot)
            replay_steps(ctrl, short)  # warm-up
            ctrls[k, variant] = ctrl
    times: dict[tuple[int, str], list[int]] = {key: [] for key in ctrls}
    statuses: dict[tuple[int, str], list[str]] = {key: [] for key in ctrls}
    for _ in range(rounds):
        for key, ctrl in ctrls.items():
            t, _, st = replay_steps(ctrl, short)
            times[key] += t
            statuses[key] += st
    rows = []
    for k in extra_rows:
        entry: dict = {"extra_rows": k}
        for variant, _, _ in variants:
            entry[variant] = {
                **stats(times[k, variant]),
                "construction_s": build[k, variant],
                "proxsuite_fraction": float(np.mean([s == "PROXQP_SOLVED" for s in statuses[k, variant]])),
            }
        qp = ctrls[k, "compiled"].formulations[Mode.STANDING]
        entry["qp_size_standing"] = {"n": qp.layout.n, "n_eq": qp.n_eq, "n_in": qp.n_in}
        rows.append(entry)
    return {"recording": rec.name, "ticks": len(short), "rounds": rounds, "rows": rows}
