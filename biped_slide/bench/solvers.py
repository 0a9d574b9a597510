"""Section 3 of the benchmarks: QP solvers on the QPs the controller met, through one call.

Every solver is the controller's own (:func:`biped_slide.controller.solvers.make_solver`):
nothing here knows a solver's settings.  On the same recorded problems
(snapshots of :attr:`BalanceController.last_problem`, each with the
controller's answer) each solver's time per solve and its largest torque
difference from the controller are measured.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from biped_slide.bench.inputs import Recording
from biped_slide.bench.timing import stats
from biped_slide.controller import BalanceController, QPProblem
from biped_slide.controller.solvers import ProxSuiteSolver, QPSolution, make_solver
from biped_slide.errors import BipedSlideError
from biped_slide.model import BipedModel
from biped_slide.terms import TermProvider


@dataclass
class RecordedQP:
    """One QP the controller met, with the controller's answer."""

    mode: str
    problem: QPProblem
    x: np.ndarray
    flight: bool = False  # the tick was a flight (its torque was not applied)


def recorded_qps(
    model: BipedModel, recordings: list[Recording], provider: TermProvider, limit: int
) -> list[RecordedQP]:
    """The QPs of the controller's ticks over the recordings (at most ``limit`` per recording)."""
    ctrl = BalanceController(model, provider=provider, backend="python")  # ProxSuite's polished answers
    out = []
    for rec in recordings:
        ctrl.reset(mode=rec.mode, mu=rec.mu)
        for q, v, f, t in rec.states()[:limit]:
            _, r = ctrl.step(q, v, f, t)
            if r.qp_ok and ctrl.last_problem is not None:
                out.append(RecordedQP(r.mode, ctrl.last_problem.copy(), ctrl.last_solution.x.copy(), r.flight))
    return out


def _replay(qps: list[RecordedQP], make: Callable[[QPProblem], object], cold: bool) -> tuple[list[int], list]:
    """Solve every recorded QP with one solver per mode (reset before each solve when ``cold``).

    As in the controller, each mode's problem is one set of arrays, refilled
    (untimed) with each recorded QP's numbers.
    """
    solvers: dict[str, object] = {}
    problems: dict[str, QPProblem] = {}
    times, solutions = [], []
    pc = time.perf_counter_ns
    for rec in qps:
        solver = solvers.get(rec.mode)
        if solver is None:
            problems[rec.mode] = rec.problem.copy()
            solver = solvers[rec.mode] = make(problems[rec.mode])
        problem = problems[rec.mode]
        problem.assign(rec.problem)
        if cold:
            solver.reset()
        t0 = pc()
        sol: QPSolution = solver.solve(problem)
        times.append(pc() - t0)
        solutions.append(sol)
    return times, solutions


def _proxsuite_detail(qps: list[RecordedQP]) -> dict:
    """ProxSuite's update and solve apart, its iterations, and the fixed cost of a call (an unchanged solved QP)."""
    t_update, t_solve, iters, t_again = [], [], [], []
    pc = time.perf_counter_ns
    solvers: dict[str, ProxSuiteSolver] = {}
    for rec in qps:
        p = rec.problem  # ProxSuite's own calls: nothing is bound to the arrays
        s = solvers.get(rec.mode)
        if s is None:
            s = solvers[rec.mode] = ProxSuiteSolver(p.n, p.n_eq, p.n_in, hot_start=False, polish=False)
            s.solve(p)  # init + the first solve
            continue
        t0 = pc()
        s.qp.update(None, None, p.A, p.b, p.C, p.l, p.u, None, None, False)
        t1 = pc()
        s.qp.solve()
        t2 = pc()
        t_update.append(t1 - t0)
        t_solve.append(t2 - t1)
        iters.append(s.qp.results.info.iter)
        t0 = pc()
        s.qp.solve()
        t_again.append(pc() - t0)
    return {
        "update_median_us": stats(t_update)["median_us"],
        "solve_median_us": stats(t_solve)["median_us"],
        "iterations_median": float(np.median(iters)) if iters else math.nan,
        "resolve_unchanged_median_us": stats(t_again)["median_us"],
    }


#: The solvers compared: key -> (label, solver name, options, cold).
CANDIDATES: dict[str, tuple[str, str, dict, bool]] = {
    "proxsuite_warm": ("ProxSuite dense, warm-started (update + solve), no polish", "proxsuite",
                       {"hot_start": False, "polish": False}, False),
    "proxsuite_cold": ("ProxSuite dense, cold (init + solve), no polish", "proxsuite",
                       {"hot_start": False, "polish": False}, True),
    "proxsuite_polished": ("ProxSuite dense, warm + polish, no hot start", "proxsuite", {"hot_start": False}, False),
    "osqp": ("OSQP, warm-started (update + solve), eps_abs 1e-6, polishing", "osqp", {}, False),
    "quadprog": ("quadprog (needs H > 0: 1e-9 added where H's diagonal is 0, the qdd block)", "quadprog", {}, False),
    "daqp": ("DAQP (dense active set, proximal regularisation of the singular H)", "daqp", {}, False),
}  # fmt: skip


def bench_solvers(qps: list[RecordedQP], controller_solve: dict, tau: slice) -> dict:
    """Every solver of :data:`CANDIDATES` on the same recorded QPs, against the controller's answers."""
    out: dict = {
        "controller": {
            "label": "controller's solve (hot start, else ProxSuite warm + polish)",
            **controller_solve,
            "max_torque_diff": 0.0,
            "failures": 0,
            "installed": True,
        }
    }
    for key, (label, name, options, cold) in CANDIDATES.items():
        try:
            make_solver(name, qps[0].problem, **options)
        except BipedSlideError:
            out[key] = {"label": label, "installed": False}
            continue

        def make(problem: QPProblem, name=name, options=options):
            return make_solver(name, problem, **options)

        try:
            _replay(qps, make, cold)  # warm-up pass
            times, solutions = _replay(qps, make, cold)
        except Exception as exc:  # a third-party solver's failure is a result, not a crash
            out[key] = {"label": label, "installed": True, "error": f"{type(exc).__name__}: {exc}"}
            continue
        diffs = [float(np.max(np.abs(s.x[tau] - r.x[tau]))) for s, r in zip(solutions, qps, strict=True) if s.ok]
        out[key] = {
            "label": label,
            "installed": True,
            **stats(times),
            "failures": int(sum(not s.ok for s in solutions)),
            "max_torque_diff": max(diffs) if diffs else math.nan,
            "median_torque_diff": float(np.median(diffs)) if diffs else math.nan,
            "max_dual_residual": float(max((s.dual_residual for s in solutions if s.ok), default=math.nan)),
        }
        if key == "proxsuite_warm":
            out[key].update(_proxsuite_detail(qps))
    return out
