"""The control law of one tick, written once: the Python tick evaluates it, the C tick is generated from it.

:class:`~biped_slide.controller.BalanceController` runs each tick as

1. the model terms at (q, qd) (:mod:`biped_slide.providers`);
2. :func:`tick_targets`: the friction estimate (Eq. 15), flight, the ground
   estimate, the stop prediction, the mode switch, the equation's friction
   parameter (the reversal blend, the slope preview), the mode's convergence
   equation (Eqs. 10-12 or 18-20), the torso recovery (Eqs. 21-27) and the
   saturated PDs (Eqs. 36-37): what the QP is asked;
3. the whole-body QP (Eqs. 28-35 with 39-51), assembled and solved (a
   solver, not the law);
4. :func:`flight_target_torque` in flight with ``flight.landing``;
5. :func:`tick_output`: the torque (the QP's, the fallback, the landing law's)
   and the tick's record.

Each function takes the parameters ``P`` (:class:`LawParams`: the config's
sections and the robot's constants), the state ``S`` (:class:`TickState`),
the tick's inputs, and ``o`` (:mod:`biped_slide.controller.ops`); it returns
the new state and named outputs, and changes nothing.  The Python backend
calls them with ``o = FLOAT``; :mod:`biped_slide.controller.law_codegen`
traces them with ``o = SYMBOLIC`` into the C tick's generated functions, so an
edit to any stage (say :func:`~biped_slide.controller.torso.equilibrium_offset`)
reaches both backends.  The stages themselves are
:data:`DEFAULT_STAGES`; ``controller.stages`` replaces any of them by
reference (``module:function``, same signature), in both backends.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field, fields, replace
from typing import Any

from biped_slide.config import (
    FlightParams,
    FrictionParams,
    GroundParams,
    LimitParams,
    PDParams,
    StoppingParams,
    SwitchParams,
    TorsoParams,
)
from biped_slide.controller import flight as _flight
from biped_slide.controller import friction as _friction
from biped_slide.controller import ground as _ground
from biped_slide.controller import pd as _pd
from biped_slide.controller import preview as _preview
from biped_slide.controller import rate as _rate
from biped_slide.controller import stopping as _stopping
from biped_slide.controller import torso as _torso
from biped_slide.controller.friction import SLIDING, STANDING, STOPPING
from biped_slide.controller.ops import FLOAT, Ops
from biped_slide.controller.preview import GroundMap, PreviewState
from biped_slide.controller.rate import RateState
from biped_slide.controller.stopping import ReversalState
from biped_slide.conventions import N_BASE

_NAN = math.nan

#: The stages of the tick by name: each a function of :mod:`biped_slide.controller` (see its docstring).
DEFAULT_STAGES: dict[str, Callable[..., Any]] = {
    "friction_estimate": _friction.friction_estimate,
    "mode_switch": _friction.mode_switch,
    "standing_friction": _friction.standing_friction,
    "ground_estimate": _ground.ground_estimate,
    "can_stick": _ground.can_stick,
    "mu_star_after": _ground.mu_star_after,
    "planned_duration": _stopping.planned_duration,
    "should_prepare_stop": _stopping.should_prepare_stop,
    "capture_rate": _stopping.capture_rate,
    "paced_target": _stopping.paced_target,
    "reversal_blend": _stopping.reversal_blend,
    "slope_preview": _preview.slope_preview,
    "parameter_rate": _rate.parameter_rate,
    "torso_recovery_coefficient": _torso.torso_recovery_coefficient,
    "equilibrium_offset": _torso.equilibrium_offset,
    "torso_integral": _torso.torso_integral,
    "saturated_pd": _pd.saturated_pd,
    "saturated_rate": _pd.saturated_rate,
    "landing_clock": _flight.landing_clock,
    "flight_torque": _flight.flight_torque,
}


class Stages:
    """The stage functions one controller's law calls (:data:`DEFAULT_STAGES`, some replaced by reference), each
    an attribute of its name."""

    def __init__(self, functions: dict[str, Callable[..., Any]] | None = None) -> None:
        self.functions = dict(DEFAULT_STAGES if functions is None else functions)
        self.__dict__.update(self.functions)

    @property
    def key(self) -> tuple:
        """What identifies these stages for a cache: each function's module, name and code."""
        out = []
        for name, fn in sorted(self.functions.items()):
            code = getattr(fn, "__code__", None)
            out.append((name, getattr(fn, "__module__", ""), getattr(fn, "__qualname__", repr(fn)),
                        None if code is None else (code.co_code, repr(code.co_consts))))  # fmt: skip
        return tuple(out)


@dataclass(frozen=True)
class ModeLaw:
    """One mode's parameters as the law reads them (Table 2 sliding, Table 3 stopping and standing)."""

    epsilon: Any
    torso: TorsoParams
    pd_U: PDParams
    pd_posture: PDParams
    alpha_min: Any
    alpha_max: Any
    rate_time_constant: Any


@dataclass(frozen=True)
class RobotConstants:
    """The robot's and the tick's numbers: control period [s], gravity [m/s^2], total mass [kg], the actuators'
    torque limits before ``limits.tau_scale`` [N m], the posture joints' references [rad]."""

    dt: Any
    gravity: Any
    mass: Any
    torque_limits: tuple
    posture_references: tuple


def robot_constants(model: Any, dt: float) -> RobotConstants:
    """The robot's constants of a :class:`~biped_slide.model.BipedModel` and the control period ``dt`` [s]."""
    return RobotConstants(dt, model.gravity, model.total_mass, tuple(float(x) for x in model.torque_limits),
                          tuple(float(x) for x in model.posture_references))  # fmt: skip


@dataclass(frozen=True)
class LawParams:
    """Every number the law reads, by name: the config's sections and the robot's constants.

    Its leaves (:mod:`biped_slide.controller.law_codegen`) are the C tick's ``bs_tick_params``, set at run time.
    """

    robot: RobotConstants
    sliding: ModeLaw
    standing: ModeLaw
    limits: LimitParams
    friction: FrictionParams
    switch: SwitchParams
    stopping: StoppingParams
    ground: GroundParams
    flight: FlightParams
    #: Each role's (``sliding``, ``standing``) equation's own parameters by name (``sliding.parameters`` ...).
    equation_parameters: dict[str, dict[str, Any]] = field(default_factory=dict)


@dataclass(frozen=True)
class LawStructure:
    """What is fixed when the law is built: the robot's sizes, which joints are posture joints, what each mode's
    equation is (order, friction parameter) and where the QP's torque and relaxations are in its solution."""

    nq: int
    n_act: int
    posture_joints: tuple[int, ...]
    first_order: tuple[bool, bool, bool]
    friction_parameter: tuple[bool, bool, bool]
    paper_standing: bool
    #: Each mode's U rate has the part from its friction parameter (:mod:`biped_slide.controller.rate`).
    rate_applies: tuple[bool, ...] = field(init=False)

    def __post_init__(self) -> None:
        rate = tuple(f and not o for f, o in zip(self.friction_parameter, self.first_order, strict=True))
        object.__setattr__(self, "rate_applies", rate)

    @property
    def n_posture(self) -> int:
        return len(self.posture_joints)


@dataclass(slots=True)
class TickState:
    """Everything the law keeps from one tick to the next (flags are 0/1 in the C tick)."""

    mu: Any = 0.0  # the friction estimate mu* (Eq. 15)
    mu_valid: Any = False
    mode: Any = SLIDING  # the mode's code (biped_slide.controller.friction.MODE_CODES)
    slow: Any = False  # the foot is below stop_speed, since slow_since [s]
    slow_since: Any = 0.0
    slope: Any = 0.0  # the ground estimate: slope [rad] and kinetic friction (inf: unknown)
    ground_mu: Any = math.inf
    reversal: ReversalState = field(default_factory=ReversalState)
    preview: PreviewState = field(default_factory=PreviewState)
    u_error_prev: Any = math.inf  # U_ref - U of the last tick (Eq. 22)
    tau_last: tuple = ()  # the last good torque
    force_last: tuple = (0.0, 0.0)  # the last finite contact force
    U_prev_set: Any = False  # U of the last tick (an equation of order 1)
    U_prev: Any = 0.0
    torso_integral: Any = 0.0
    rate: RateState = field(default_factory=RateState)
    contact_seen: Any = False
    takeoff_set: Any = False  # the landing law's clock (biped_slide.controller.flight.landing_clock)
    takeoff: Any = 0.0
    flight_ticks: Any = 0.0


@dataclass(slots=True)
class TickInputs:
    """One tick's inputs: time [s], the measured contact force [F_x, F_y] (N), q and qd, and the model terms the
    law reads: the contact point p_c and its Jacobian J_pc (2 x nq rows), the CoM relative to it and its
    Jacobian J_com_rel (2 x n_posture rows), the centroidal angular momentum L_c."""

    t: Any
    force: Sequence[Any]
    q: Sequence[Any]
    v: Sequence[Any]
    p_c: Sequence[Any]
    J_pc: Sequence[Sequence[Any]]
    com_rel: Sequence[Any]
    J_com_rel: Sequence[Sequence[Any]]
    Lc: Any


@dataclass(slots=True)
class Targets:
    """What :func:`tick_targets` asks of the QP and records (TickRecord's names where it has them)."""

    t: Any
    mode: Any
    switched: Any
    flight: Any
    landing: Any  # flight with flight.landing: the landing law's torque is asked
    force_held: Any
    foot_speed: Any
    mu_est: Any
    mu_used: Any
    mu_equation: Any
    E: Any
    U: Any
    U_dot: Any
    U_ref: Any
    delta_U: Any
    beta_E: Any
    beta_U: Any
    torso_coefficient: Any
    U_dot_ref: Any
    U_ddot_ref: Any
    task_ref: Any
    posture_ref: tuple
    posture_dot_ref: tuple
    posture_ddot_ref: tuple
    alpha_min: Any
    alpha_max: Any


@dataclass(slots=True)
class QPResult:
    """What the solver returned, read off its solution: success, status, iterations, the torque, the task
    relaxations and the contact force the solution implies (F = S qdd + s0)."""

    ok: Any
    status: Any
    iterations: Any
    tau: Sequence[Any]
    slack_U: Any
    slack_posture: Sequence[Any]
    fx_pred: Any
    fy_pred: Any


@dataclass(slots=True)
class Output:
    """The tick's torque and its record's fields (TickRecord's names; mode and qp_status as codes in C)."""

    t: Any
    mode: Any
    switched: Any
    foot_speed: Any
    mu_est: Any
    mu_used: Any
    mu_equation: Any
    E: Any
    U: Any
    U_dot: Any
    U_ref: Any
    delta_U: Any
    beta_E: Any
    beta_U: Any
    torso_coefficient: Any
    U_dot_ref: Any
    U_ddot_ref: Any
    posture_ref: tuple
    posture_dot_ref: tuple
    posture_ddot_ref: tuple
    qp_ok: Any
    qp_status: Any
    qp_iterations: Any
    fallback: Any
    slack_U: Any
    slack_posture: tuple
    fx_pred: Any
    fy_pred: Any
    tau: tuple
    flight: Any
    force_held: Any


def law_parameters(config: Any, robot: RobotConstants) -> LawParams:
    """The law's parameters from a :class:`~biped_slide.config.ControllerConfig` and the robot's constants."""

    def mode(p: Any) -> ModeLaw:
        return ModeLaw(p.epsilon, p.torso, p.pd_U, p.pd_posture, p.qp.alpha_min, p.qp.alpha_max,
                       p.parameter_rate_time_constant)  # fmt: skip

    parameters = {"sliding": dict(config.sliding.parameters), "standing": dict(config.standing.parameters)}
    return LawParams(robot, mode(config.sliding), mode(config.standing), config.limits, config.friction,
                     config.switch, config.stopping, config.ground, config.flight, parameters)  # fmt: skip


def initial_state(P: LawParams, structure: LawStructure, mode: Any = SLIDING, mu: Any = None, *,
                  o: Ops = FLOAT) -> TickState:  # fmt: skip
    """The state after a reset: ``mode`` (its code), the estimate ``mu`` (None: ``friction.mu_0``), no history."""
    mu0 = P.friction.mu_0 if mu is None else mu
    return TickState(mu=mu0, mode=mode, tau_last=(0.0,) * structure.n_act)


def forget_preview(S: TickState) -> TickState:
    """The state with no slope preview under way (a new ground map)."""
    return replace(S, preview=PreviewState())


def tau_limits(P: LawParams) -> tuple:
    """|tau| bounds: the robot's torque limits times ``limits.tau_scale``."""
    return tuple(m * P.limits.tau_scale for m in P.robot.torque_limits)


def _clip(x: Any, m: Any, o: Ops) -> Any:
    return o.min(o.max(x, -m), m)


def mode_law(P: LawParams, mode: Any, o: Ops) -> ModeLaw:
    """The mode's parameters: sliding's for sliding, standing's for stopping and standing."""
    return o.pick(mode, (P.sliding, P.standing, P.standing))


def tick_targets(
    P: LawParams,
    S: TickState,
    ground_map: GroundMap,
    x: TickInputs,
    structure: LawStructure,
    equation: Callable[[Any, Any], tuple[Any, Any, Sequence[Any]]],
    stages: Stages | None = None,
    *,
    o: Ops = FLOAT,
) -> tuple[TickState, Targets]:
    """Step 2 of the tick (module docstring): the state after it and what the QP is asked.

    ``equation(mode, mu_equation)`` returns the mode's (E, U, J_U) at (q_p, qd_p) with the friction parameter
    ``mu_equation`` (and the equation's other parameters, ``P.equation_parameters``).
    """
    st = stages or Stages()
    rb, fr = P.robot, P.friction
    g, dt, mass = rb.gravity, rb.dt, rb.mass
    q, v = x.q, x.v
    v_p = v[N_BASE:]
    foot_speed = o.dot(x.J_pc[0], v)
    foot_vy = o.dot(x.J_pc[1], v)
    com_speed = foot_speed + o.dot(x.J_com_rel[0], v_p)  # the CoM's horizontal velocity

    # the friction estimate, held over a lost force sample (no false flight either)
    fx, fy = x.force[0], x.force[1]
    force_held = o.not_(o.and_(o.isfinite(fx), o.isfinite(fy)))
    fx, fy = o.where(force_held, S.force_last, (fx, fy))
    mu_new, valid = st.friction_estimate(S.mu, fx, fy, fr, mass, g, dt, o=o)
    mu_est, mu_valid = o.where(force_held, (S.mu, S.mu_valid), (mu_new, valid))
    force_last = (fx, fy)
    # flight: no contact force although the foot has touched the ground before
    in_contact = fy > P.flight.fy_max
    flight = o.and_(S.contact_seen, o.not_(in_contact))
    contact_seen = o.or_(S.contact_seen, in_contact)
    # the signed deceleration (negative: the contact force speeds the robot up), the ground under the foot
    decel = o.where(foot_speed >= 0.0, mu_est * g, -mu_est * g)
    slope, ground_mu = st.ground_estimate(S.slope, S.ground_mu, foot_speed, foot_vy, mu_est, in_contact, P.ground,
                                          dt, o=o)  # fmt: skip
    stick = st.can_stick(slope, ground_mu, P.ground, o=o)
    # the stop prediction: the stopping phase runs the standing PD, whose fastest U rate plans the shift
    stopping = S.mode == STOPPING
    y_com = x.com_rel[1]
    stop_rate = st.saturated_rate(P.standing.pd_U, o=o)
    duration = st.planned_duration(P.stopping, mu_est, y_com, g, stop_rate, o=o)
    prepare = st.should_prepare_stop(P.stopping, foot_speed, decel, stopping, com_speed, duration, o=o)
    plans = o.and_(o.and_(P.stopping.enabled, P.stopping.capture), structure.paper_standing)
    capture_on = o.and_(plans, S.mode != STANDING)  # standing reads neither the capture rate nor prepare
    capture = o.where(
        capture_on,
        lambda: st.capture_rate(P.stopping, x.com_rel[0], x.Lc, com_speed, mu_est, y_com, mass, g, o=o),
        _NAN,
    )
    # a slide that the plan must already shift at the standing PD's rate: stop now
    prepare = o.or_(prepare, o.and_(o.not_(stopping), o.abs(capture) >= stop_rate))
    prepare = o.and_(stick, prepare)
    mode, slow_since, slow, switched = st.mode_switch(S.mode, S.slow_since, S.slow, foot_speed, x.t, prepare, stick,
                                                      P.switch, o=o)  # fmt: skip
    u_error_prev = o.where(switched, o.inf, S.u_error_prev)
    integral = o.where(switched, 0.0, S.torso_integral)
    rate = o.where(switched, RateState(), S.rate)
    p = mode_law(P, mode, o)
    sliding_contact = mode != STANDING
    mu_used = o.where(sliding_contact, mu_est,
                      lambda: st.standing_friction(fr, o.not_(o.isinf(ground_mu)), o=o))  # fmt: skip

    # the mode's convergence equation, its friction parameter blended while a slide turns or a slope changes
    has_friction = o.pick(mode, structure.friction_parameter)

    def blend() -> tuple:
        mu_after = st.mu_star_after(slope, ground_mu, com_speed, o=o)
        reversal, blended, value = st.reversal_blend(S.reversal, x.t, com_speed, foot_speed, -mu_est * g, mu_est,
                                                     mu_after, stick, P.stopping, o=o)  # fmt: skip

        def preview() -> tuple:
            pv, previewed, pvalue = st.slope_preview(S.preview, ground_map, P.ground.preview_duration, x.t, x.p_c[0],
                                                     com_speed, mu_est, ground_mu, o=o)  # fmt: skip
            return reversal, pv, o.where(previewed, pvalue, mu_used)

        return o.where(blended, (reversal, PreviewState(), value), preview)

    def no_blend() -> tuple:
        reversal = o.where(S.reversal.direction != 0.0, ReversalState(), S.reversal)
        pv = o.where(o.or_(S.preview.ahead, S.preview.crossing), PreviewState(), S.preview)
        return reversal, pv, mu_used

    reversal, preview, mu_equation = o.where(o.and_(mode == SLIDING, has_friction), blend, no_blend)
    E, U, J_U = equation(mode, mu_equation)
    first_order = o.pick(mode, structure.first_order)

    def order_one() -> tuple:  # U(q, qd): its rate from the last tick (the task is tracked in velocity)
        U_dot = o.where(o.or_(switched, o.not_(S.U_prev_set)), 0.0, lambda: (U - S.U_prev) / dt)
        return U_dot, True, U, rate

    def order_two() -> tuple:
        U_dot_q = o.dot(J_U, v_p)

        def with_rate() -> tuple:  # + the part from the friction parameter (time constant 0: the paper's)
            r, value = st.parameter_rate(rate, U, U_dot_q, p.rate_time_constant, dt, flight, o=o)
            return U_dot_q + value, r

        U_dot, r = o.where(o.pick(mode, structure.rate_applies), with_rate, (U_dot_q, rate))
        return U_dot, S.U_prev_set, S.U_prev, r

    U_dot, U_prev_set, U_prev, rate = o.where(first_order, order_one, order_two)

    # torso recovery and the equilibrium target (Eqs. 21-27), paced while stopping
    beta_E, beta_U = st.torso_recovery_coefficient(E, u_error_prev, p.torso, o=o)
    coefficient = beta_E * beta_U
    theta, thetadot = q[N_BASE], v[N_BASE]
    delta_U = st.equilibrium_offset(theta, thetadot, coefficient, p.torso, integral, o=o)
    integral = st.torso_integral(integral, theta, coefficient, p.torso, dt, thetadot, o=o)
    U_ref = -p.epsilon * E - delta_U
    U_ref = o.where(mode == STOPPING, lambda: st.paced_target(P.stopping, U_ref, mu_est, y_com, com_speed,
                                                              foot_speed, decel, duration, o=o), U_ref)  # fmt: skip

    # the saturated PDs (Eqs. 36-37); U_st = -x_com of a planned capture: the CoM at the planned rate
    def captured() -> tuple:
        U_dot_ref = -capture
        clipped = o.clamp((U_dot_ref - U_dot) / p.pd_U.delta_xdot, -1.0, 1.0)
        return U_dot_ref, P.stopping.capture_max_accel * clipped

    U_dot_ref, U_ddot_ref = o.where(o.and_(mode == STOPPING, o.abs(capture) > stop_rate), captured,
                                    lambda: st.saturated_pd(U_ref, U, U_dot, p.pd_U, o=o))  # fmt: skip
    # the equilibrium task's reference: Udd_ref (Eqs. 36-37), or Ud_ref (Eq. 36) for a U with a velocity term
    task_ref = o.where(first_order, U_dot_ref, U_ddot_ref)
    U_ddot_ref = o.where(first_order, _NAN, U_ddot_ref)
    posture = [st.saturated_pd(ref, q[j], v[j], p.pd_posture, o=o)
               for j, ref in zip(structure.posture_joints, rb.posture_references, strict=True)]  # fmt: skip
    landing = o.and_(flight, P.flight.landing)
    takeoff_set, takeoff, ticks = st.landing_clock(landing, S.takeoff_set, S.takeoff, S.flight_ticks, y_com, o=o)

    state = TickState(
        mu=mu_est, mu_valid=mu_valid, mode=mode, slow=slow, slow_since=slow_since, slope=slope, ground_mu=ground_mu,
        reversal=reversal, preview=preview, u_error_prev=U_ref - U, tau_last=S.tau_last, force_last=force_last,
        U_prev_set=U_prev_set, U_prev=U_prev, torso_integral=integral, rate=rate, contact_seen=contact_seen,
        takeoff_set=takeoff_set, takeoff=takeoff, flight_ticks=ticks,
    )  # fmt: skip
    targets = Targets(
        t=x.t, mode=mode, switched=switched, flight=flight, landing=landing, force_held=force_held,
        foot_speed=foot_speed, mu_est=mu_est, mu_used=mu_used, mu_equation=mu_equation, E=E, U=U, U_dot=U_dot,
        U_ref=U_ref, delta_U=delta_U, beta_E=beta_E, beta_U=beta_U, torso_coefficient=coefficient,
        U_dot_ref=U_dot_ref, U_ddot_ref=U_ddot_ref, task_ref=task_ref, posture_ref=tuple(rb.posture_references),
        posture_dot_ref=tuple(r[0] for r in posture), posture_ddot_ref=tuple(r[1] for r in posture),
        alpha_min=p.alpha_min, alpha_max=p.alpha_max,
    )  # fmt: skip
    return state, targets


def flight_target_torque(
    P: LawParams,
    S: TickState,
    T: Targets,
    terms: dict[str, Any],
    actuation: Any,
    v: Sequence[Any],
    stages: Stages | None = None,
    *,
    o: Ops = FLOAT,
) -> list:
    """Step 4 (module docstring): the landing law's torque in flight (:mod:`biped_slide.controller.flight`).

    ``terms`` holds the free-flight terms: ``D``, ``h`` (C qd + G), ``task_row``, ``task_drift`` (the mode's
    equation at ``mu_equation``), ``J_y`` (the CoM height's row of J_com_rel), ``drift_y`` (its drift) and ``y``
    (the CoM's height above the contact point); ``S`` is the state after :func:`tick_targets`.
    """
    st = stages or Stages()
    y_dot = o.dot(terms["J_y"], v[N_BASE:])
    return st.flight_torque(terms["D"], terms["h"], actuation, terms["task_row"], terms["task_drift"],
                            terms["J_y"], terms["drift_y"], terms["y"], y_dot, T.task_ref, S.takeoff, S.flight_ticks,
                            P.flight, P.robot.dt, tau_limits(P), o=o)  # fmt: skip


def tick_output(
    P: LawParams, S: TickState, T: Targets, qp: QPResult, flight_tau: Sequence[Any], *, o: Ops = FLOAT
) -> tuple[TickState, Output]:
    """Step 5 (module docstring): the torque and the record, and the state after the tick.

    A QP that failed gives the last good torque, clipped, and NaN for what its solution would have given; in
    flight the torque is ``flight_tau`` (the landing law's) with ``flight.landing``, else zero.
    """
    limits = tau_limits(P)
    ok = qp.ok
    n = len(limits)
    clipped = lambda tau: tuple(_clip(tau[k], limits[k], o) for k in range(n))  # noqa: E731
    torque = o.where(ok, lambda: clipped(qp.tau), lambda: clipped(S.tau_last))  # the QP's, or the last good one
    tau = o.where(T.flight, lambda: o.where(T.landing, tuple(flight_tau), (0.0,) * n), torque)
    slack_U, slack_posture, fx_pred, fy_pred = o.where(
        ok, (qp.slack_U, tuple(qp.slack_posture), qp.fx_pred, qp.fy_pred),
        (_NAN, (_NAN,) * len(qp.slack_posture), _NAN, _NAN),
    )  # fmt: skip
    out = Output(
        T.t, T.mode, T.switched, T.foot_speed, T.mu_est, T.mu_used, T.mu_equation, T.E, T.U, T.U_dot, T.U_ref,
        T.delta_U, T.beta_E, T.beta_U, T.torso_coefficient, T.U_dot_ref, T.U_ddot_ref, T.posture_ref,
        T.posture_dot_ref, T.posture_ddot_ref, ok, qp.status, qp.iterations, o.not_(ok), slack_U, slack_posture,
        fx_pred, fy_pred, tau, T.flight, T.force_held,
    )  # fmt: skip
    return replace(S, tau_last=o.where(ok, torque, S.tau_last)), out


def tick_fallback(P: LawParams, S: TickState, t: Any, status: Any, *, o: Ops = FLOAT) -> Output:
    """The safe answer to an input that is not finite: the last good torque, clipped; the state unchanged."""
    limits = tau_limits(P)
    n_posture = len(P.robot.posture_references)
    nan_p = (_NAN,) * n_posture
    return Output(
        t=t, mode=S.mode, switched=False, foot_speed=_NAN, mu_est=S.mu, mu_used=_NAN, mu_equation=_NAN, E=_NAN,
        U=_NAN, U_dot=_NAN, U_ref=_NAN, delta_U=_NAN, beta_E=_NAN, beta_U=_NAN, torso_coefficient=_NAN,
        U_dot_ref=_NAN, U_ddot_ref=_NAN, posture_ref=tuple(P.robot.posture_references), posture_dot_ref=nan_p,
        posture_ddot_ref=nan_p, qp_ok=False, qp_status=status, qp_iterations=0, fallback=True, slack_U=_NAN,
        slack_posture=nan_p, fx_pred=_NAN, fy_pred=_NAN,
        tau=tuple(_clip(S.tau_last[k], limits[k], o) for k in range(len(limits))), flight=False, force_held=False,
    )  # fmt: skip


def output_fields() -> tuple[str, ...]:
    """The record's field names, in order (TickRecord's)."""
    return tuple(f.name for f in fields(Output))
