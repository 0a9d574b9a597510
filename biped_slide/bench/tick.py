"""Section 1 of the benchmarks: a tick of ``BalanceController.step``, whole and stage by stage."""

from __future__ import annotations

import time

import numpy as np

from biped_slide.bench.inputs import Recording
from biped_slide.bench.timing import stats
from biped_slide.controller import BalanceController
from biped_slide.controller.tick_backends import STAGE_MARKS
from biped_slide.model import BipedModel
from biped_slide.terms import TermProvider

#: The stages reported: the marks of ``step`` (:data:`~biped_slide.controller.balance.STAGE_MARKS`): the law up
#: to the QP (friction estimate, switch, equation, torso recovery, PDs: ``law_targets``) is one call.
STAGES = STAGE_MARKS


def staged_step(ctrl: BalanceController, q, v, force, t, acc: dict[str, list[int]]) -> np.ndarray:
    """One :meth:`BalanceController.step` with its stage marks binned into :data:`STAGES` (returns tau)."""
    marks: list[int] = []
    tau, _ = ctrl.step(q, v, force, t, marks=marks)
    d = dict(zip(STAGE_MARKS, np.diff(marks).tolist(), strict=True))
    for key in STAGES:
        acc[key].append(d[key])
    return tau


def replay_steps(ctrl: BalanceController, rec: Recording) -> tuple[list[int], np.ndarray, list[str]]:
    """Time ctrl.step over a recording (after ctrl.reset); the torques and QP statuses too."""
    ctrl.reset(mode=rec.mode, mu=rec.mu)
    pc = time.perf_counter_ns
    times, taus, statuses = [], [], []
    for q, v, f, t in rec.states():
        t0 = pc()
        tau, r = ctrl.step(q, v, f, t)
        times.append(pc() - t0)
        taus.append(tau)
        statuses.append(r.qp_status)
    return times, np.array(taus), statuses


def bench_tick(model: BipedModel, recordings: list[Recording], provider: TermProvider, repeats: int) -> dict:
    """Whole step and stages, compiled path and general path, over the recordings.

    Each recording is replayed once to warm up, then ``repeats`` times timed
    as a whole and once more with the stage marks; the marked pass must
    return the unmarked pass's torques (``staged_matches_step_max_torque_diff``).
    """
    out: dict = {}
    for path, compiled in (("compiled", True), ("general", False)):
        ctrl = BalanceController(model, provider=provider, compiled_qp=compiled, backend="python")
        step_ns: list[int] = []
        acc: dict[str, list[int]] = {k: [] for k in STAGES}
        statuses: list[str] = []
        max_diff = 0.0
        for rec in recordings:
            replay_steps(ctrl, rec)  # warm-up pass
            for _ in range(repeats):
                times, taus, st = replay_steps(ctrl, rec)
                step_ns += times
                statuses += st
                ctrl.reset(mode=rec.mode, mu=rec.mu)
                staged = np.array([staged_step(ctrl, q, v, f, t, acc) for q, v, f, t in rec.states()])
                max_diff = max(max_diff, float(np.max(np.abs(staged - taus))))
        stage_stats = {k: stats(v) for k, v in acc.items()}
        out[path] = {
            "step": stats(step_ns),
            "stages": stage_stats,
            "sum_of_stage_medians_us": float(sum(s["median_us"] for s in stage_stats.values())),
            "staged_matches_step_max_torque_diff": max_diff,
            "hot_start_fraction": float(np.mean([s == "HOT_START" for s in statuses])) if statuses else 0.0,
            "proxsuite_fraction": float(np.mean([s == "PROXQP_SOLVED" for s in statuses])) if statuses else 0.0,
            "compiled_path": ctrl.compiled_path,
        }
    return out
