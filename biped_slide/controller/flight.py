"""Flight: the foot off the ground, placed by the joints for the landing (biped_slide's, not the paper's).

Off the ground there is no contact force, so Eq. (38) is the free-floating

    D(q) qdd + C(q, qd) qd + G(q) = B tau,

and the joint torques change neither the CoM's parabola nor the angular
momentum about it: only where the foot is relative to the CoM.  That is
what the landing needs.  The mode's equilibrium variable U (Eq. 1) is the
CoM's place relative to the contact point (for sliding, Eq. 11, the sliding
balance line through the foot), and a landing on a sliding foot is an
impulse along the friction cone's edge, the line that U = 0 puts through
the CoM.  So in flight the torques keep U on its target, as the QP does on
the ground, and set the CoM's height above the foot: from its take-off
value, rising at ``extension_rate`` up to ``extension_max`` more, so that a
leg that would otherwise fold or stay retracted reaches the ground sooner
(the ground falls away beyond a convex edge).

Both are accelerations affine in tau:

    qdd = D^-1 (B tau - C qd - G),
    [task; y_dd] = T_p qdd_p + [task_drift; Jdot_y qd_p] = A tau + b,

T_p the equation's task row (U's acceleration for an equation of order 2,
its rate for one of order 1) and the CoM height's row J_y (Eq. 8), and the
torque is the regularised least-squares solution of A tau = [task_ref;
y_dd_ref] - b, clipped to the limits.  :func:`flight_task_map` is the map,
:func:`flight_torque` the law (the C tick runs its trace,
:mod:`biped_slide.controller.law_codegen`), :class:`LandingLaw` the same with its clock kept.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from biped_slide.config import FlightParams
from biped_slide.controller.ops import FLOAT, Ops
from biped_slide.conventions import N_BASE
from biped_slide.terms import EquationTerms, ModelTerms

#: The least-squares regularisation, relative to trace(A^T A): it keeps a singular A (a straight leg) finite.
RIDGE = 1e-8


def free_flight_map(
    D: Any,
    h: Any,
    actuation: np.ndarray,
    task_row: Any,
    task_drift: Any,
    J_y: Any,
    drift_y: Any,
    *,
    o: Ops = FLOAT,
) -> tuple[Any, Any]:
    """A and b of [task; y_dd] = A tau + b in free flight (no contact force in Eq. 38), from the terms.

    ``D`` is the mass matrix, ``h`` = C qd + G, ``actuation`` B (nq x n_act), ``task_row`` and ``task_drift``
    the equation's task row and drift, ``J_y`` and ``drift_y`` the CoM height's row of J_com_rel and its drift.
    """
    n_act = actuation.shape[1]
    X = o.solve(D, o.hcat([actuation, o.column(h)]))
    qdd_tau, qdd_0 = X[N_BASE:, :n_act], -X[N_BASE:, n_act]
    rows = o.vcat([o.row(task_row), o.row(J_y)])
    A = rows @ qdd_tau
    b = rows @ o.column(qdd_0) + o.column(o.vector([task_drift, drift_y]))
    return A, b


def flight_task_map(terms: ModelTerms, equation: EquationTerms, actuation: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """A and b of [task; y_dd] = A tau + b in free flight (no contact force in Eq. 38).

    Parameters
    ----------
    terms : ModelTerms
        The model's terms at (q, qd): D, C qd, G, the CoM's place relative to the contact point and its drift.
    equation : EquationTerms
        The mode's equation at (q_p, qd_p): its task row and drift (U's acceleration, or its rate for an equation
        of order 1).
    actuation : numpy.ndarray
        B of Eq. (38), nq x n_act.

    Returns
    -------
    A : numpy.ndarray
        2 x n_act: the rows of the task and of the CoM's height above the contact point (m/s^2 per N m).
    b : numpy.ndarray
        (2,): both at zero torque.
    """
    A, b = free_flight_map(terms.D, terms.Cv + terms.G, actuation, equation.task_row, equation.task_drift,
                           terms.J_com_rel[1], terms.com_rel_drift[1])  # fmt: skip
    return A, b[:, 0]


def height_reference(takeoff_height: float, ticks: float, dt: float, params: FlightParams, *, o: Ops = FLOAT) -> float:
    """The CoM's height above the contact point asked ``ticks`` ticks into a flight, m.

    The take-off height plus min(``extension_max``, ``extension_rate`` ticks dt).
    """
    return takeoff_height + o.min(params.extension_max, params.extension_rate * ticks * dt)


def landing_torque(A: Any, b: Any, target: Any, tau_max: Any, *, o: Ops = FLOAT) -> Any:
    """The torque of A tau = target - b in the least-squares sense (regularised by :data:`RIDGE`), clipped.

    Zero when it is not finite (a model that is not).
    """
    M = A.T @ A
    ridge = RIDGE * o.trace(M)
    M = M + o.where(ridge > 0.0, ridge, RIDGE) * o.eye(M.shape[0])
    tau = o.solve(M, A.T @ (o.column(target) - o.column(b)))
    n = len(tau_max)
    tau = [tau[k] if o.symbolic else float(tau[k, 0]) for k in range(n)]
    finite = o.all_finite(tau)
    return [o.where(finite, lambda k=k: o.min(o.max(tau[k], -tau_max[k]), tau_max[k]), 0.0) for k in range(n)]


def landing_clock(
    flying: bool, takeoff_set: bool, takeoff: float, ticks: float, y: float, *, o: Ops = FLOAT
) -> tuple[bool, float, float]:
    """The landing law's clock after a tick: (a take-off height is held, that height [m], ticks into the flight).

    In flight the first tick reads the take-off height (the CoM's height ``y`` above the contact point) and each
    tick counts; on the ground the next flight starts anew.
    """
    return o.where(
        flying,
        lambda: (True, o.where(takeoff_set, takeoff, y), o.where(takeoff_set, ticks, 0.0) + 1.0),
        (False, 0.0, 0.0),
    )


def flight_torque(
    D: Any,
    h: Any,
    actuation: np.ndarray,
    task_row: Any,
    task_drift: Any,
    J_y: Any,
    drift_y: Any,
    y: float,
    y_dot: float,
    task_ref: float,
    takeoff: float,
    ticks: float,
    params: FlightParams,
    dt: float,
    tau_max: Any,
    *,
    o: Ops = FLOAT,
) -> list:
    """One flight tick's torque (N m), within +-``tau_max``: the task on ``task_ref``, the leg extending.

    ``takeoff`` and ``ticks`` are the clock after this tick (:func:`landing_clock`), ``y`` and ``y_dot`` the CoM's
    height above the contact point and its rate; the other terms those of :func:`free_flight_map`.  A task
    reference that is not finite gives zero torque.
    """

    def torque() -> list:
        y_ref = height_reference(takeoff, ticks, dt, params, o=o)
        target = o.vector([task_ref, params.height_kp * (y_ref - y) - params.height_kd * y_dot])
        A, b = free_flight_map(D, h, actuation, task_row, task_drift, J_y, drift_y, o=o)
        return landing_torque(A, b, target, tau_max, o=o)

    return o.where(o.isfinite(task_ref), torque, [0.0] * len(tau_max))


class LandingLaw:
    """The joints in flight: the mode's U on its target, the leg extending for the landing.

    Parameters
    ----------
    params : FlightParams
        ``extension_rate`` (m/s), ``extension_max`` (m), ``height_kp`` (1/s^2), ``height_kd`` (1/s).
    dt : float
        The control period, s.
    """

    def __init__(self, params: FlightParams, dt: float) -> None:
        self.params = params
        self.dt = float(dt)
        self.reset()

    def set_params(self, params: FlightParams) -> None:
        """New settings; a flight under way keeps its take-off height."""
        self.params = params

    def reset(self) -> None:
        """On the ground: the next flight reads its take-off height anew."""
        #: The CoM's height above the contact point at take-off (m), NaN on the ground.
        self.takeoff_height = math.nan
        #: Ticks into the flight.
        self.ticks = 0

    def torque(
        self,
        terms: ModelTerms,
        equation: EquationTerms,
        qd_p: np.ndarray,
        task_ref: float,
        actuation: np.ndarray,
        tau_max: np.ndarray,
    ) -> np.ndarray:
        """One flight tick's torque (N m), within +-``tau_max``.

        ``task_ref`` is the equilibrium task's reference the ground tick would give the QP (U_ddot_ref of
        Eqs. 36-37, or U_dot_ref for an equation of order 1); a non-finite one gives zero torque.
        """
        y = float(terms.com_rel[1])
        held = not math.isnan(self.takeoff_height)
        _, self.takeoff_height, ticks = landing_clock(True, held, self.takeoff_height, float(self.ticks), y)
        self.ticks = int(ticks)
        tau = flight_torque(terms.D, terms.Cv + terms.G, actuation, equation.task_row, equation.task_drift,
                            terms.J_com_rel[1], terms.com_rel_drift[1], y, float(terms.J_com_rel[1] @ qd_p),
                            task_ref, self.takeoff_height, self.ticks, self.params, self.dt, tau_max)  # fmt: skip
        return np.array(tau, dtype=float)
