"""An offline plan of a stop from a simulated run's log: the state at a time, the ground it ran on.

:func:`problem_from_log` reads the state at a time from ``biped-slide simulate``'s ``log.npz`` and the
ground from its scenario; :func:`~biped_slide.controller.stop_planner.plan_stop` plans the stop
(``biped-slide stop-plan RUN --time T``); :func:`write_plan` writes ``plan.json`` and ``plan.npz``.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from biped_slide.controller.stop_planner import TOLERANCE, StopPlan, StopProblem, ground_frame, plan_stop
from biped_slide.conventions import N_BASE
from biped_slide.errors import BipedSlideError
from biped_slide.model import BipedModel

__all__ = ["TOLERANCE", "StopPlan", "StopProblem", "ground_frame", "plan_stop", "problem_from_log", "write_plan"]


def problem_from_log(run_dir: Path, time_s: float, **bounds: float | int) -> tuple[BipedModel, StopProblem]:
    """The robot and its state at ``time_s`` in a simulated run's ``log.npz``, on the ground the log records there.

    The slope and the friction are the log's ``ground_angle_deg`` and ``mu_true`` at the foot, and the ground
    is the scenario's trapezoid (its vertices, :attr:`StopProblem.ground`) unless ``bounds`` says otherwise
    (``ground=None``: the straight line of that slope); ``bounds`` are :class:`StopProblem`'s other fields.

    Raises
    ------
    BipedSlideError
        A run directory without ``log.npz``, or a time outside the run, naming it.
    """
    from biped_slide.analysis.log import joint_columns, read_log

    path = Path(run_dir) / "log.npz"
    if not path.is_file():
        raise BipedSlideError(f"stop plan: no log.npz in {str(run_dir)!r}")
    cols, meta = read_log(path)
    t = cols["t_s"]
    if not (isinstance(time_s, int | float) and math.isfinite(time_s) and t[0] <= time_s <= t[-1]):
        raise BipedSlideError(f"stop plan: time {time_s!r} s is outside the run's {t[0]:g}-{t[-1]:g} s")
    k = int(np.argmin(np.abs(t - time_s)))
    robot = meta.get("scenario", {}).get("robot", {}).get("description", "point_foot_biped")
    model = BipedModel.from_description(robot)
    names = joint_columns(model)
    missing = [c for c in (*names["q"], *names["v"], "ground_angle_deg", "mu_true") if c not in cols]
    if missing:
        raise BipedSlideError(f"stop plan: the log in {str(run_dir)!r} has no column {', '.join(missing)}")
    q0 = np.array([cols[c][k] for c in names["q"]], dtype=float)
    v0 = np.array([cols[c][k] for c in names["v"]], dtype=float)
    slope = math.radians(float(cols["ground_angle_deg"][k]))
    if "ground" not in bounds:
        bounds["ground"] = _logged_ground(meta.get("scenario", {}).get("terrain", {}))
    return model, StopProblem(q0=q0, v0=v0, slope=slope, mu=float(cols["mu_true"][k]), **bounds)


def _logged_ground(terrain: dict) -> np.ndarray | None:
    """The vertices of the trapezoid a log's scenario ran on, or None for flat ground (or a log without one)."""
    from biped_slide.sim.terrain import Terrain

    keys = ("run_in", "uphill", "top", "downhill", "run_out", "slope_deg")
    if terrain.get("kind") != "trapezoid" or any(k not in terrain for k in keys):
        return None
    profile = Terrain.trapezoid(*(float(terrain[k]) for k in keys))
    return None if profile.is_flat else profile.vertices


def write_plan(plan: StopPlan, problem: StopProblem, out: Path) -> Path:
    """Write ``plan.json`` (the outcome, the phases, the problem) and ``plan.npz`` (the trajectory) into ``out``."""
    import json

    out = Path(out)
    summary = {
        "found": plan.found,
        "status": plan.status,
        "converged": plan.converged,
        "max_violation": plan.max_violation,
        "iterations": plan.iterations,
        "slide_time_s": plan.slide_time_s,
        "stance_time_s": plan.stance_time_s,
        "torso_peak_deg": plan.torso_peak_deg,
        "end_torso_deg": float(np.degrees(plan.q[-1, N_BASE])),
        "problem": {
            "q0": [float(x) for x in problem.q0],
            "v0": [float(x) for x in problem.v0],
            "slope_deg": math.degrees(problem.slope),
            "mu": problem.mu,
            "slide_knots": problem.slide_knots,
            "stick_knots": problem.stick_knots,
            "torso_max_deg": math.degrees(problem.torso_max),
            "end_torso_deg": math.degrees(problem.end_torso),
            "clearance_m": problem.clearance,
            "alpha_max": problem.alpha_max,
            "ground": None if problem.ground is None else np.asarray(problem.ground, dtype=float).tolist(),
            "ground_blend_m": problem.ground_blend,
            "settle_weight": problem.settle_weight,
        },
    }
    (out / "plan.json").write_text(json.dumps(summary, indent=2) + "\n")
    np.savez(
        out / "plan.npz", t_s=plan.t_s, q=plan.q, v=plan.v, qdd=plan.qdd, tau=plan.tau,
        force_tangential_N=plan.force_tangential_N, force_normal_N=plan.force_normal_N,
    )  # fmt: skip
    return out / "plan.json"
