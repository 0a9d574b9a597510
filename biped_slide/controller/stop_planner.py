"""Can the whole robot still stop and stand from a given state?  A plan of the stop with the whole body's dynamics.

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
  foot's sphere centre at its start's height above the ground (the straight
  line of angle alpha under the foot, or the scenario's profile with its
  slope changes rounded over ``ground_blend``, :func:`ground_frame`), the
  force on the friction cone's edge against the foot's motion,
  F_t = -s mu F_n (the tangential and normal components of the ground under
  the foot at that knot; s the sign of the foot's speed along the ground,
  which keeps its sign);
* the stance (``stick_knots`` knots of h_2 in [5, 40] ms): the centre held
  where the slide left it, |F_t| <= mu F_n about the ground's normal there;
* everywhere: |tau| within the robot's limits, 0 <= F_n <= ``alpha_max`` m g
  (Eq. 48's bound), |theta| <= ``torso_max`` (short of the fall) and the CoM
  at least ``clearance`` above the foot;
* at the end: at rest (qd = 0, qdd = 0, so in static balance) with
  |theta| <= ``end_torso``.

The cost regularises the torques and the accelerations; ``settle_weight``
adds one on the torso angle and the velocities along the way, which a
receding-horizon use needs (:mod:`biped_slide.controller.stop_mpc`).  IPOPT
solves it (CasADi's ``Opti``), from the start's posture or from a ``guess``
(a previous plan resampled on the new knots: a warm start).  A trajectory it returns with every
constraint met to 1e-6 shows that a stop exists (whatever IPOPT's verdict
on the regularising cost); none is evidence, not proof, that none does (the
search is local, and the transcription coarse: h_2 up to 40 ms).  The model
is the reference simulator's: the foot's sphere centre is the point foot,
and static friction equals kinetic, mu the ground's at the start (a
friction that varies along the ground is taken as constant over the stop).
The slide keeps its direction: a slide back down a slope too steep for its
friction, onto other ground, is not planned, so on such a slope no stop is
found.  What it answers for the envelope's failures is in
``docs/controller.md`` ("Is a failed stop recoverable at all?");
:mod:`biped_slide.analysis.stop_plan` plans from a logged run, and
:mod:`biped_slide.controller.stop_mpc` replans it as the robot moves.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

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
    ground : numpy.ndarray or None
        The ground's profile, vertices (x, z) of a piecewise-linear z = h(x) in m (as
        :class:`~biped_slide.sim.terrain.Terrain` holds them), or None for the straight line of angle
        ``slope`` under the foot.  With a profile the slide follows it across its slope changes and the stance
        stands on the ground where the slide ends; ``slope`` is then unused.
    settle_weight : float
        A cost of settling on every knot, settle_weight (theta^2 + 0.1 |qd|^2) (rad, rad/s, m/s), beside the
        regularising cost of the torques and accelerations.  0 (the default) only asks for a stop to exist;
        a receding-horizon use, which replans from the state it reaches before the plan ends, needs it, or
        each plan leaves the settling to its far end and the horizon recedes before it comes.
    ground_blend : float
        The width over which a profile's slope changes are rounded (m): the profile's slope is
        h'(x) = s_0 + sum_i (s_i - s_{i-1}) sigma((x - x_i) / ground_blend), sigma the logistic function,
        so that the transcription's constraints stay smooth.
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
    ground: np.ndarray | None = None
    ground_blend: float = 0.01
    settle_weight: float = 0.0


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
    iterations : int
        IPOPT's iterations.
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
    iterations: int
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
        ("settle_weight", p.settle_weight, 0.0, math.inf),
    ):
        if not (isinstance(value, int | float) and math.isfinite(value) and lo <= value < hi):
            raise BipedSlideError(f"stop plan: {name} must be a number in [{lo}, {hi}), got {value!r}")
    if p.ground is not None:
        g = np.asarray(p.ground, dtype=float)
        if g.ndim != 2 or g.shape[1] != 2 or len(g) < 2 or not np.all(np.isfinite(g)) or np.any(np.diff(g[:, 0]) <= 0):
            raise BipedSlideError(
                f"stop plan: ground must be an (n >= 2, 2) array of finite (x, z) with x increasing, got {p.ground!r}"
            )
    if not (isinstance(p.ground_blend, int | float) and math.isfinite(p.ground_blend) and p.ground_blend > 0.0):
        raise BipedSlideError(f"stop plan: ground_blend must be a positive number of metres, got {p.ground_blend!r}")
    for name, value, least in (("slide_knots", p.slide_knots, 0), ("stick_knots", p.stick_knots, 2)):
        if isinstance(value, bool) or not isinstance(value, int) or value < least:
            raise BipedSlideError(f"stop plan: {name} must be an integer >= {least}, got {value!r}")


def ground_frame(problem: StopProblem, c0: np.ndarray):
    """The ground as CasADi expressions of a point c = (x, z): its height offset, tangent and normal.

    Returns ``(offset, tangent, normal)``, functions of c (a 2-vector).  ``offset(c)`` is the height of c
    above the ground along its normal: for the straight line of angle ``slope`` through c0 the distance
    n . (c - c0); for a profile (z_c - h(x_c)) / sqrt(1 + h'(x_c)^2), h rounded as :class:`StopProblem`
    says, exact on a straight piece.  A foot's sphere centre that keeps ``offset(c0)`` rolls or slides on
    the ground.  ``tangent`` and ``normal`` are the unit vectors of the ground at x_c (forward, and away
    from the ground).
    """
    import casadi as ca

    if problem.ground is None:
        t = ca.DM([math.cos(problem.slope), math.sin(problem.slope)])
        n = ca.DM([-math.sin(problem.slope), math.cos(problem.slope)])
        c0 = ca.DM(np.asarray(c0, dtype=float))
        return (lambda c: ca.dot(n, c - c0)), (lambda c: t), (lambda c: n)
    v = np.asarray(problem.ground, dtype=float)
    s = np.diff(v[:, 1]) / np.diff(v[:, 0])
    eps = float(problem.ground_blend)
    # the slope changes (a vertex between two pieces of one slope adds nothing); sigma(u) = (1 + tanh(u / 2)) / 2
    # and softplus(u) = max(u, 0) + log(1 + exp(-|u|)) keep finite values and derivatives however far x is
    kinks = [(float(v[i, 0]), float(s[i] - s[i - 1])) for i in range(1, len(s)) if s[i] != s[i - 1]]

    def softplus(u):
        return ca.fmax(u, 0) + ca.log1p(ca.exp(-ca.fabs(u)))

    def height(x):
        h = v[0, 1] + s[0] * (x - v[0, 0])
        for xi, change in kinks:
            h = h + change * eps * softplus((x - xi) / eps)
        return h

    def rate(x):
        d = s[0]
        for xi, change in kinks:
            d = d + change * 0.5 * (1 + ca.tanh(0.5 * (x - xi) / eps))
        return d

    def tangent(c):
        d = rate(c[0])
        return ca.vertcat(1, d) / ca.sqrt(1 + d * d)

    def normal(c):
        d = rate(c[0])
        return ca.vertcat(-d, 1) / ca.sqrt(1 + d * d)

    def offset(c):
        d = rate(c[0])
        return (c[1] - height(c[0])) / ca.sqrt(1 + d * d)

    return offset, tangent, normal


def plan_stop(model: BipedModel, problem: StopProblem, max_iter: int = 3000, guess: StopPlan | None = None) -> StopPlan:
    """Search a stop from ``problem``'s state that ends at rest, standing (see the module docstring).

    Parameters
    ----------
    model : BipedModel
        The robot.
    problem : StopProblem
        The state, the ground and the bounds.
    max_iter : int
        IPOPT's iteration limit.
    guess : StopPlan, optional
        IPOPT's starting point: a trajectory on the problem's knots (q, v, qdd, tau and the forces; its phase
        lengths give h_1 and h_2).  Without it the start's posture, the slide decelerating to a stop.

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
    knots = p.slide_knots + p.stick_knots + 1
    if guess is not None and (guess.q.shape != (knots, model.nq) or guess.tau.shape[0] != knots):
        raise BipedSlideError(f"stop plan: the guess has {guess.q.shape[0]} knots, the problem {knots}")
    sym = SymbolicModel(model)
    nq = model.nq
    B = ca.DM(np.asarray(model.actuation_matrix(), dtype=float))
    n_act = B.shape[1]
    centre = sym.contact_point + ca.vertcat(0, model.foot_radius)
    f = ca.Function("stop_terms", [sym.q, sym.v], [sym.D, sym.Cv + sym.G, sym.J_contact, centre, sym.com])
    q0, v0 = np.asarray(p.q0, dtype=float), np.asarray(p.v0, dtype=float)
    _, _, J0, c0, _ = (x.full() for x in f(q0, v0))
    offset, tangent, normal = ground_frame(p, c0.ravel())
    lift0 = float(offset(ca.DM(c0)))
    speed0 = float(np.asarray(tangent(ca.DM(c0))).ravel() @ (J0 @ v0))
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
    stance_centre, stance_frame = None, None
    for k in range(n + 1):
        D, hk, J, c, com = f(Q[:, k], V[:, k])
        # the ground's frame under the foot: where the slide is at this knot, fixed once the foot stands
        t_k, n_k = (tangent(c), normal(c)) if stance_frame is None else stance_frame
        force = F[0, k] * t_k + F[1, k] * n_k
        opti.subject_to(D @ A[:, k] + hk == B @ T[:, k] + J.T @ force)
        opti.subject_to(opti.bounded(-tau_max, T[:, k], tau_max))
        opti.subject_to(opti.bounded(0.0, F[1, k], p.alpha_max * mg))
        opti.subject_to(opti.bounded(-p.torso_max, Q[N_BASE, k], p.torso_max))
        opti.subject_to(ca.dot(n_k, com - c) >= p.clearance)
        if k < n:
            step = h1 if k < n1 else h2
            opti.subject_to(V[:, k + 1] == V[:, k] + step * A[:, k])
            opti.subject_to(Q[:, k + 1] == Q[:, k] + step * V[:, k + 1])
        if k < n1:  # sliding: on the ground, on the cone's edge against the motion
            opti.subject_to(offset(c) == lift0)
            opti.subject_to(F[0, k] == -sign * p.mu * F[1, k])
            opti.subject_to(sign * ca.dot(t_k, J @ V[:, k]) >= 0)
        else:  # the stance: the centre where the slide left it, inside the cone
            if stance_centre is None:
                stance_centre, stance_frame = c, (t_k, n_k)
                opti.subject_to(offset(c) == lift0)
            else:
                opti.subject_to(c == stance_centre)
            opti.subject_to(opti.bounded(-p.mu * F[1, k], F[0, k], p.mu * F[1, k]))
        cost += 1e-5 * ca.sumsqr(T[:, k]) + 1e-4 * ca.sumsqr(A[N_BASE:, k])
        if p.settle_weight > 0.0:
            cost += p.settle_weight * (Q[N_BASE, k] ** 2 + 0.1 * ca.sumsqr(V[:, k]))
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
    if guess is not None:
        opti.set_initial(Q, guess.q.T)
        opti.set_initial(V, guess.v.T)
        opti.set_initial(A, guess.qdd.T)
        opti.set_initial(T, guess.tau.T)
        opti.set_initial(F, np.vstack([guess.force_tangential_N, guess.force_normal_N]))
        if n1:
            opti.set_initial(h1, min(max(guess.slide_time_s / n1, 0.0), 0.02))
        opti.set_initial(h2, min(max(guess.stance_time_s / n2, 0.005), 0.04))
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
        iterations=int(opti.stats().get("iter_count", 0)),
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
