"""Can the whole robot still stop and stand from a given state?  An offline plan of the stop.

A controller that fails a run leaves open whether any controller could have
stood there.  :func:`plan_stop` asks the robot's own dynamics: from a state
(q, qd) on ground of angle alpha with friction mu, it searches torques and
contact forces for a slide that ends, then a stance on the stopped foot that
comes to rest in static balance with the torso near upright.  The equations
are Eq. (38), D qdd + C qd + G = B tau + J^T F, from the CasADi mirror of the
model (:class:`~biped_slide.symbolic.SymbolicModel`), written at every knot
of a direct transcription (semi-implicit Euler: qd_{k+1} = qd_k + h qdd_k,
q_{k+1} = q_k + h qd_{k+1}) with:

* the slide (``slide_knots`` knots of a common step h_1 in [0, 20] ms): the
  foot's sphere centre on the line parallel to the ground through its start,
  the force on the friction cone's edge against the foot's motion,
  F_t = -s mu F_n (the ground's tangential and normal components; s the sign
  of the foot's speed along the ground, which keeps its sign);
* the stance (``stick_knots`` knots of h_2 in [5, 40] ms): the centre held
  where the slide left it, |F_t| <= mu F_n;
* everywhere: |tau| within the robot's limits, 0 <= F_n <= ``alpha_max`` m g
  (Eq. 48's bound), |theta| <= ``torso_max`` (short of the fall) and the CoM
  at least ``clearance`` above the foot;
* at the end: at rest (qd = 0, qdd = 0, so in static balance) with
  |theta| <= ``end_torso``.

IPOPT solves it (CasADi's ``Opti``).  A trajectory it returns with every
constraint met to 1e-6 shows that a stop exists (whatever IPOPT's verdict
on the regularising cost); none is evidence, not proof, that none does (the
search is local, and the transcription coarse: h_2 up to 40 ms).  The model
is the reference simulator's: the foot's sphere centre is the point foot,
and static friction equals kinetic.  The robot stands on the ground under
the foot at the start: a slide back down a slope too steep for its
friction, onto other ground, is not planned, so on such a slope no stop is
found.  What it answers for the envelope's failures is in
``docs/controller.md``
("Is a failed stop recoverable at all?").
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from biped_slide.conventions import N_BASE
from biped_slide.errors import BipedSlideError
from biped_slide.model import BipedModel
from biped_slide.symbolic import SymbolicModel

#: The largest constraint violation of a plan that counts as found.
TOLERANCE = 1e-6


@dataclass(frozen=True)
class StopProblem:
    """A state to stop from, the ground under its foot, and the plan's bounds (SI units, angles in rad).

    Attributes
    ----------
    q0, v0 : numpy.ndarray
        The robot's configuration and velocity (nq each).
    slope : float
        The ground's angle under the foot, rad, positive uphill (+x rising).
    mu : float
        The ground's friction coefficient there (static = kinetic).
    slide_knots, stick_knots : int
        Knots of the slide (0: the foot is already at rest) and of the stance.
    torso_max : float
        |theta| bound along the way, rad.
    end_torso : float
        |theta| bound at the end, rad.
    clearance : float
        The CoM's height above the foot's sphere centre, at least, m.
    alpha_max : float
        F_n <= alpha_max m g (Eq. 48).
    """

    q0: np.ndarray
    v0: np.ndarray
    slope: float
    mu: float
    slide_knots: int = 40
    stick_knots: int = 50
    torso_max: float = math.radians(80.0)
    end_torso: float = math.radians(5.0)
    clearance: float = 0.25
    alpha_max: float = 2.5


@dataclass(frozen=True)
class StopPlan:
    """What :func:`plan_stop` found.

    Attributes
    ----------
    found : bool
        The trajectory returned meets every constraint within :data:`TOLERANCE`: a stop exists.  IPOPT may
        still report a failure of its own (an iterate that meets the constraints but not its optimality test);
        the cost is only a regulariser, so a feasible trajectory is the answer.
    status : str
        IPOPT's return status.
    converged : bool
        IPOPT's own verdict.
    max_violation : float
        The largest constraint violation of the returned trajectory.
    slide_time_s, stance_time_s : float
        The lengths of the two phases, s.
    t_s : numpy.ndarray
        Knot times, s (N + 1).
    q, v, qdd : numpy.ndarray
        (N + 1, nq) each.
    tau : numpy.ndarray
        (N + 1, n_actuated), N m.
    force_tangential_N, force_normal_N : numpy.ndarray
        The contact force along and normal to the ground (N + 1 each).
    torso_peak_deg : float
        The largest |theta| along the plan, degrees.
    """

    found: bool
    status: str
    converged: bool
    max_violation: float
    slide_time_s: float
    stance_time_s: float
    t_s: np.ndarray
    q: np.ndarray
    v: np.ndarray
    qdd: np.ndarray
    tau: np.ndarray
    force_tangential_N: np.ndarray
    force_normal_N: np.ndarray
    torso_peak_deg: float


def _check(model: BipedModel, p: StopProblem) -> None:
    for name, value, size in (("q0", p.q0, model.nq), ("v0", p.v0, model.nq)):
        arr = np.asarray(value, dtype=float)
        if arr.shape != (size,) or not np.all(np.isfinite(arr)):
            raise BipedSlideError(f"stop plan: {name} must be {size} finite numbers, got {value!r}")
    for name, value, lo, hi in (
        ("slope", p.slope, -0.5 * math.pi, 0.5 * math.pi),
        ("mu", p.mu, 0.0, math.inf),
        ("torso_max", p.torso_max, 0.0, math.pi),
        ("end_torso", p.end_torso, 0.0, math.pi),
        ("clearance", p.clearance, 0.0, math.inf),
        ("alpha_max", p.alpha_max, 0.0, math.inf),
    ):
        if not (isinstance(value, int | float) and math.isfinite(value) and lo <= value < hi):
            raise BipedSlideError(f"stop plan: {name} must be a number in [{lo}, {hi}), got {value!r}")
    for name, value, least in (("slide_knots", p.slide_knots, 0), ("stick_knots", p.stick_knots, 2)):
        if isinstance(value, bool) or not isinstance(value, int) or value < least:
            raise BipedSlideError(f"stop plan: {name} must be an integer >= {least}, got {value!r}")


def plan_stop(model: BipedModel, problem: StopProblem, max_iter: int = 3000) -> StopPlan:
    """Search a stop from ``problem``'s state that ends at rest, standing (see the module docstring).

    Parameters
    ----------
    model : BipedModel
        The robot.
    problem : StopProblem
        The state, the ground and the bounds.
    max_iter : int
        IPOPT's iteration limit.

    Returns
    -------
    StopPlan

    Raises
    ------
    BipedSlideError
        For a bad problem, naming the value.
    """
    import casadi as ca

    _check(model, problem)
    p = problem
    sym = SymbolicModel(model)
    nq = model.nq
    B = ca.DM(np.asarray(model.actuation_matrix(), dtype=float))
    n_act = B.shape[1]
    centre = sym.contact_point + ca.vertcat(0, model.foot_radius)
    f = ca.Function("stop_terms", [sym.q, sym.v], [sym.D, sym.Cv + sym.G, sym.J_contact, centre, sym.com])
    q0, v0 = np.asarray(p.q0, dtype=float), np.asarray(p.v0, dtype=float)
    tangent = ca.DM([math.cos(p.slope), math.sin(p.slope)])
    normal = ca.DM([-math.sin(p.slope), math.cos(p.slope)])
    _, _, J0, c0, _ = (x.full() for x in f(q0, v0))
    speed0 = float(np.asarray(tangent).ravel() @ (J0 @ v0))
    sign = 1.0 if speed0 >= 0.0 else -1.0
    mg = model.total_mass * model.gravity
    tau_max = ca.DM(np.asarray(model.torque_limits, dtype=float))
    n1, n2 = p.slide_knots, p.stick_knots
    n = n1 + n2

    opti = ca.Opti()
    Q, V, A = opti.variable(nq, n + 1), opti.variable(nq, n + 1), opti.variable(nq, n + 1)
    T, F = opti.variable(n_act, n + 1), opti.variable(2, n + 1)  # F: (tangential, normal)
    h1, h2 = opti.variable(), opti.variable()
    opti.subject_to(opti.bounded(0.0, h1, 0.02))
    opti.subject_to(opti.bounded(0.005, h2, 0.04))
    opti.subject_to(Q[:, 0] == q0)
    opti.subject_to(V[:, 0] == v0)
    cost = 0
    stance_centre = None
    for k in range(n + 1):
        D, hk, J, c, com = f(Q[:, k], V[:, k])
        force = F[0, k] * tangent + F[1, k] * normal
        opti.subject_to(D @ A[:, k] + hk == B @ T[:, k] + J.T @ force)
        opti.subject_to(opti.bounded(-tau_max, T[:, k], tau_max))
        opti.subject_to(opti.bounded(0.0, F[1, k], p.alpha_max * mg))
        opti.subject_to(opti.bounded(-p.torso_max, Q[N_BASE, k], p.torso_max))
        opti.subject_to(ca.dot(normal, com - c) >= p.clearance)
        if k < n:
            step = h1 if k < n1 else h2
            opti.subject_to(V[:, k + 1] == V[:, k] + step * A[:, k])
            opti.subject_to(Q[:, k + 1] == Q[:, k] + step * V[:, k + 1])
        if k < n1:  # sliding: on the ground, on the cone's edge against the motion
            opti.subject_to(ca.dot(normal, c - ca.DM(c0)) == 0)
            opti.subject_to(F[0, k] == -sign * p.mu * F[1, k])
            opti.subject_to(sign * ca.dot(tangent, J @ V[:, k]) >= 0)
        else:  # the stance: the centre where the slide left it, inside the cone
            if stance_centre is None:
                stance_centre = c
                opti.subject_to(ca.dot(normal, c - ca.DM(c0)) == 0)
            else:
                opti.subject_to(c == stance_centre)
            opti.subject_to(opti.bounded(-p.mu * F[1, k], F[0, k], p.mu * F[1, k]))
        cost += 1e-5 * ca.sumsqr(T[:, k]) + 1e-4 * ca.sumsqr(A[N_BASE:, k])
    opti.subject_to(V[:, n] == 0)
    opti.subject_to(A[:, n] == 0)
    opti.subject_to(opti.bounded(-p.end_torso, Q[N_BASE, n], p.end_torso))
    opti.minimize(cost)
    for k in range(n + 1):  # the guess: the start's posture, the slide decelerating to a stop
        opti.set_initial(Q[:, k], q0)
        opti.set_initial(V[:, k], v0 * (max(0.0, 1.0 - k / n1) if n1 else 0.0))
    opti.set_initial(F[1, :], mg)
    opti.set_initial(F[0, :], -sign * p.mu * mg if n1 else 0.0)
    opti.set_initial(h1, 0.01)
    opti.set_initial(h2, 0.02)
    opti.solver("ipopt", {"print_time": False}, {"max_iter": int(max_iter), "print_level": 0, "sb": "yes",
                                                 "tol": 1e-6, "acceptable_constr_viol_tol": TOLERANCE})  # fmt: skip
    try:
        solution = opti.solve()
        converged = True
    except RuntimeError:
        solution = opti.debug
        converged = False
    status = str(opti.stats().get("return_status", "unknown"))
    g = np.atleast_1d(np.asarray(solution.value(opti.g), dtype=float)).ravel()
    lbg = np.atleast_1d(np.asarray(solution.value(opti.lbg), dtype=float)).ravel()
    ubg = np.atleast_1d(np.asarray(solution.value(opti.ubg), dtype=float)).ravel()
    violation = float(np.max(np.maximum(lbg - g, 0.0) + np.maximum(g - ubg, 0.0))) if g.size else 0.0
    step1, step2 = float(solution.value(h1)), float(solution.value(h2))
    steps = np.array([step1] * n1 + [step2] * n2)
    q = np.asarray(solution.value(Q), dtype=float).T
    tan_f, nor_f = (np.asarray(solution.value(F), dtype=float)[i] for i in (0, 1))
    return StopPlan(
        found=bool(violation <= TOLERANCE),
        status=status,
        converged=converged,
        max_violation=violation,
        slide_time_s=n1 * step1,
        stance_time_s=n2 * step2,
        t_s=np.concatenate([[0.0], np.cumsum(steps)]),
        q=q,
        v=np.asarray(solution.value(V), dtype=float).T,
        qdd=np.asarray(solution.value(A), dtype=float).T,
        tau=np.asarray(solution.value(T), dtype=float).reshape(n_act, n + 1).T,
        force_tangential_N=tan_f,
        force_normal_N=nor_f,
        torso_peak_deg=float(np.degrees(np.max(np.abs(q[:, N_BASE])))),
    )


def problem_from_log(run_dir: Path, time_s: float, **bounds: float | int) -> tuple[BipedModel, StopProblem]:
    """The robot and its state at ``time_s`` in a simulated run's ``log.npz``, on the ground the log records there.

    The slope and the friction are the log's ``ground_angle_deg`` and ``mu_true`` at the foot; ``bounds`` are
    :class:`StopProblem`'s other fields.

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
    return model, StopProblem(q0=q0, v0=v0, slope=slope, mu=float(cols["mu_true"][k]), **bounds)


def write_plan(plan: StopPlan, problem: StopProblem, out: Path) -> Path:
    """Write ``plan.json`` (the outcome, the phases, the problem) and ``plan.npz`` (the trajectory) into ``out``."""
    import json

    out = Path(out)
    summary = {
        "found": plan.found,
        "status": plan.status,
        "converged": plan.converged,
        "max_violation": plan.max_violation,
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
        },
    }
    (out / "plan.json").write_text(json.dumps(summary, indent=2) + "\n")
    np.savez(
        out / "plan.npz", t_s=plan.t_s, q=plan.q, v=plan.v, qdd=plan.qdd, tau=plan.tau,
        force_tangential_N=plan.force_tangential_N, force_normal_N=plan.force_normal_N,
    )  # fmt: skip
    return out / "plan.json"
