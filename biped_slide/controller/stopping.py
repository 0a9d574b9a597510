"""Stopping strategy: enter standing balance before the foot stops.

The paper leaves the sliding-to-standing switch to future work.  Balanced
sliding keeps the CoM at x_com = -mu* y_com (U_sl = 0, Eq. 11), about 7.6 cm
behind the foot for mu = 0.15, with the robot at rest relative to the foot.
When the foot sticks, friction stops decelerating the robot at once; with
the CoM that far behind and nothing moving, the standing controller cannot
recover (the paper recovers 2 cm).

The standing controller converges when U_st = -x_com tracks
-epsilon_st E_st (Eq. 2 with Eqs. 18-19), that is when x_com = epsilon_st E_st,
E_st being the angular momentum about the contact point.  So biped_slide
runs the *standing* equation, PD and torso parameters for the last
``duration`` seconds of the slide (predicted time to stop |v_foot| / a_c,
a_c = |mu*| g), while the QP keeps the *sliding* contact model
(F_x = -mu* F_y, Eqs. 39-42 and 49).  In the decelerating foot frame the
standing identity carries the extra moment m y_com a_foot; the standing
target pulls the CoM forward, and friction and that moment build up the
negative (forward) E_st that the standing controller needs at the stop.
When the foot stops, only the contact model changes.  With ``pace_shift``
the standing target is held back towards sliding balance while the slide
lasts (:func:`paced_target`).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

from biped_slide.config import ControllerConfig, StoppingParams
from biped_slide.controller.ops import FLOAT, Ops

__all__ = [
    "ReversalBlend",
    "ReversalState",
    "capture_error",
    "capture_rate",
    "paced_target",
    "planned_duration",
    "plans_capture",
    "reversal_blend",
    "shift_time",
    "should_prepare_stop",
    "time_to_stop",
]


def time_to_stop(foot_speed: float, decel: float, *, o: Ops = FLOAT) -> float:
    """Predicted time until the foot stops, |v| / a_c (inf without deceleration)."""
    stops = o.and_(o.and_(o.isfinite(foot_speed), o.isfinite(decel)), decel > 0.0)
    return o.where(stops, lambda: o.abs(foot_speed) / decel, o.inf)


def shift_time(mu: float, y_com: float, gravity: float, rate: float, *, o: Ops = FLOAT) -> float:
    """How long the CoM must shift forward at ``rate`` before the foot stops for the stop to be captured.

    Sliding balance holds the CoM at x = -|mu*| y behind the foot (U_sl = 0,
    Eq. 11) with the robot at rest relative to it and no angular momentum
    about the contact point (H = 0).  A shift of the CoM towards the foot at
    the rate c (relative to the foot) for a time T, the foot still sliding,
    gives at the stop

    * x = -|mu*| y + c T;
    * H = L_c - m y c: the CoM's relative motion about the contact point
      (forward: negative) and the centroidal angular momentum L_c, which
      changes at -F_y U_sl while the foot slides (the contact force passes
      U_sl = c T in front of the CoM, F_y ~ m g): L_c = -m g c T^2 / 2.

    Once the foot stands, H changes at -m g x only (a point foot), and a
    pendulum of height y, omega = sqrt(g / y), is captured over the foot
    (its divergent component of motion x - H / (m y omega) is zero, the
    capture point on the contact) when H = m y omega x:

        c (1 + omega T + omega^2 T^2 / 2) = omega |mu*| y,

    whose positive root is returned, omega T = sqrt(2 omega |mu*| y / c - 1) - 1
    (0 when omega |mu*| y <= c: the shift's own momentum already captures it).
    """
    plans = o.and_(o.and_(rate > 0.0, gravity > 0.0), o.and_(y_com > 0.0, o.isfinite(mu)))

    def planned() -> float:
        omega = o.sqrt(gravity / y_com)
        k = omega * o.abs(mu) * y_com / rate
        return o.where(k <= 1.0, 0.0, lambda: (o.sqrt(2.0 * k - 1.0) - 1.0) / omega)

    return o.where(plans, planned, 0.0)


def planned_duration(
    params: StoppingParams, mu: float, y_com: float, gravity: float, rate: float, *, o: Ops = FLOAT
) -> float:
    """The stopping phase's length: ``params.duration``, or with ``params.plan_shift`` the planned shift's if longer.

    The CoM decelerates at |mu*| g whatever the joints do; the foot moves at
    v_com - c while the CoM shifts towards it at c, so it stops when v_com has
    come down to c.  A shift of :func:`shift_time` T before that needs the
    phase to begin T + c / (|mu*| g) before the CoM would stop.  Only a
    shift that is needed (T > 0) plans; the phase is never shorter than
    ``params.duration``.
    """
    def planned() -> float:
        T = shift_time(mu, y_com, gravity, rate, o=o)
        return o.where(T <= 0.0, params.duration, lambda: o.max(params.duration, T + rate / (o.abs(mu) * gravity)))

    plans = o.and_(params.plan_shift, o.and_(o.abs(mu) > 0.0, gravity > 0.0))
    return o.where(plans, planned, params.duration)


def capture_error(
    rate: float, x: float, Lc: float, speed: float, mu: float, y: float, mass: float, gravity: float, *, o: Ops = FLOAT
) -> float:
    """The capture point's offset from the foot at the stop, the CoM moving towards it at ``rate`` till then, m.

    Everything in the slide's direction: the CoM moves forward at ``speed``
    (> 0) and friction opposes it (``mu`` = mu* > 0), so the CoM decelerates
    at a = mu g whatever the joints do (F_x = -mu F_y, F_y ~ m g).  With the
    CoM moving at c = ``rate`` relative to the foot, the foot moves at
    speed - c and stops after tau = (speed - c) / a.  Until then the
    contact force passes delta = x + mu y in front of the CoM (x = ``x`` +
    c t, y = ``y``) and the centroidal angular momentum changes at
    -m g delta.  At the stop

    * x_s = x + c tau,
    * L_s = Lc - m g (delta_0 tau + c tau^2 / 2),
    * H_s = L_s - m y c, the angular momentum about the contact point (E_st, Eq. 18),

    and on the stopped point foot H changes at -m g x only: the pendulum of
    height y (omega = sqrt(g / y)) comes to rest over the foot when its
    capture point x_s - H_s / (m y omega) is on the foot.  Returned: that
    offset; 0 is a captured stop, negative a CoM that falls back, positive
    one that falls over the foot.
    """
    return capture_error_of(x, Lc, speed, mu, y, mass, gravity, o=o)(rate)


def capture_error_of(
    x: float, Lc: float, speed: float, mu: float, y: float, mass: float, gravity: float, *, o: Ops = FLOAT
) -> Callable[[float], float]:
    """:func:`capture_error` as a function of the rate alone, what does not depend on it computed once."""
    omega = o.sqrt(gravity / y)
    a = mu * gravity  # the CoM's deceleration
    delta = x + mu * y
    mg, my = mass * gravity, mass * y
    my_omega = my * omega

    def error(rate: float) -> float:
        tau = o.max(speed - rate, 0.0) / a
        L_stop = Lc - mg * (delta * tau + 0.5 * rate * tau * tau)
        return x + rate * tau - (L_stop - my * rate) / my_omega

    return error


def capture_rate(
    params: StoppingParams,
    x: float,
    Lc: float,
    com_speed: float,
    mu: float,
    y: float,
    mass: float,
    gravity: float,
    *,
    o: Ops = FLOAT,
) -> float:
    """The CoM's rate towards the foot that, held until the foot stops, captures the stop, m/s.

    The root of :func:`capture_error` in [0, min(|v_com|, ``capture_max_rate``)]
    (bisection, 40 halvings), signed as ``com_speed``.  0 when the stop is
    captured without a shift (a CoM already far enough forward), the bound
    when even the bound falls back (the slide ends too soon), NaN when
    nothing decelerates the slide (no stop to plan).  Re-planned every tick,
    it closes the loop that :func:`shift_time`'s fixed rate leaves open: a
    slide that ends sooner than planned (a slope, a jump of mu*) asks a
    faster shift at once.  The stopping phase tracks it where it exceeds the
    standing PD's saturated rate (:func:`~biped_slide.controller.pd.saturated_rate`).

    Parameters
    ----------
    params : StoppingParams
        ``capture_max_rate`` (m/s).
    x : float
        The CoM's horizontal position relative to the contact point, m.
    Lc : float
        The centroidal angular momentum (counter-clockwise positive), kg m^2/s.
    com_speed : float
        The CoM's horizontal velocity, m/s.
    mu : float
        mu* = -F_x / F_y (Eq. 15).
    y : float
        The CoM's height above the contact point, m.
    mass, gravity : float
        kg, m/s^2.
    o : Ops
        The arithmetic (:mod:`biped_slide.controller.ops`).
    """
    if not o.symbolic:  # no NumPy scalars: garbage states overflow to inf without a warning, as in C
        x, Lc, com_speed, mu, y = float(x), float(Lc), float(com_speed), float(mu), float(y)
    s = o.where(com_speed >= 0.0, 1.0, -1.0)
    speed, mu_s = s * com_speed, s * mu
    x_s, L_s = s * x, s * Lc  # mirrored for a backward slide (x -> -x flips the angular momenta)

    def bisect() -> float:
        low, high = o.bisect(lambda rate: error(rate) < 0.0, 0.0, o.min(speed, params.capture_max_rate), 40)
        return s * 0.5 * (low + high)

    def planned() -> float:
        nonlocal error
        error = capture_error_of(x_s, L_s, speed, mu_s, y, mass, gravity, o=o)
        high = o.min(speed, params.capture_max_rate)
        return o.where(error(0.0) >= 0.0, 0.0, lambda: o.where(error(high) <= 0.0, s * high, bisect))

    error: Callable[[float], float]
    plans = o.and_(o.and_(mu_s > 0.0, y > 0.0), o.and_(speed > 0.0, gravity > 0.0))
    return o.where(plans, planned, math.nan)


def plans_capture(config: ControllerConfig) -> bool:
    """Whether the stopping phase tracks :func:`capture_rate`: ``stopping.capture`` with the paper's standing equation.

    The plan is a rate of the CoM relative to the foot, and the paper's
    standing equation has U_st = -x_com (Eq. 19), so the stopping phase asks
    Ud_st = -c.  With a researcher's standing equation, whose U may be
    anything, the stopping phase keeps the PD of Eqs. (36)-(37) on that U.
    """
    st = config.stopping
    return st.enabled and st.capture and config.standing.equation.strip() == "standing"


def should_prepare_stop(
    params: StoppingParams,
    foot_speed: float,
    decel: float,
    stopping: bool = False,
    com_speed: float = math.nan,
    duration: float | None = None,
    *,
    o: Ops = FLOAT,
) -> bool:
    """True when the slide is predicted to end within ``duration`` (default ``params.duration``).

    With ``params.pace_shift``, a stopping phase already under way (``stopping``)
    lasts while the CoM is predicted to stop within ``params.exit_duration``
    (|com_speed| / decel), lengthened by as much as ``duration`` exceeds
    ``params.duration``: the paced target holds sliding balance anyway, and
    the foot's speed, which the shift itself changes, no longer decides.
    """
    duration = params.duration if duration is None else duration

    def predicted() -> bool:
        def paced() -> bool:
            extra = o.max(duration - params.duration, 0.0)
            return time_to_stop(com_speed, decel, o=o) <= params.exit_duration + extra

        return o.where(o.and_(stopping, params.pace_shift), paced, lambda: time_to_stop(foot_speed, decel, o=o)
                       <= duration)  # fmt: skip

    return o.where(params.enabled, predicted, False)


def paced_target(
    params: StoppingParams,
    U_ref: float,
    mu: float,
    y_com: float,
    com_speed: float,
    foot_speed: float,
    decel: float,
    duration: float | None = None,
    *,
    o: Ops = FLOAT,
) -> float:
    """The stopping phase's U target: no further forward than the slide allows.

    While the foot slides, the centroidal angular momentum changes at
    -F_y U_sl (the contact force passes U_sl = x_com + mu y_com in front of
    the CoM), so a CoM shifted forward while the foot still slides pitches
    the robot forward for the rest of the slide.  With

        s = clamp(T_com / duration, 0, 1),   T_com = |v_com| / a_c,

    ``duration`` the phase's length (default ``params.duration``, see
    :func:`planned_duration`) and T_com the time until the CoM stops (it decelerates at a_c whatever the joints
    do, unlike the foot, whose speed the shift itself changes), the target
    U_st may not pass s U_bal, U_bal = mu y_com being U_st at sliding balance
    (U_sl = 0): the target is max(U_ref, s U_bal) for mu > 0 (min for a
    backward slide).  It applies only while friction opposes a foot faster
    than ``params.pace_speed``: slower, the shift's own relative velocity
    arrests the foot, and mu* of a (nearly) stuck foot is not the kinetic
    friction.  ``U_ref`` is returned unchanged otherwise or when
    ``params.pace_shift`` is off.
    """
    sliding = o.and_(mu * foot_speed > 0.0, o.abs(foot_speed) > params.pace_speed)

    def paced() -> float:
        s = o.min(time_to_stop(com_speed, decel, o=o) / (params.duration if duration is None else duration), 1.0)
        floor = s * mu * y_com
        return o.where(mu > 0.0, lambda: o.max(U_ref, floor), lambda: o.min(U_ref, floor))

    return o.where(o.and_(params.pace_shift, sliding), paced, U_ref)


@dataclass(slots=True)
class ReversalState:
    """What :func:`reversal_blend` keeps between ticks.

    ``direction`` is the slide's direction before the reversal (0: none expected); ``turned`` whether it has
    turned, at ``t_reversal`` (s); ``mu_before`` the estimate before the turn; ``mu_before_last`` the last
    estimate while approaching it.
    """

    direction: float = 0.0
    turned: bool = False
    t_reversal: float = 0.0
    mu_before: float = 0.0
    mu_before_last: float = 0.0


def reversal_blend(
    r: ReversalState,
    t: float,
    com_speed: float,
    foot_speed: float,
    accel: float,
    mu_est: float,
    mu_after: float,
    can_stick: bool,
    params: StoppingParams,
    *,
    o: Ops = FLOAT,
) -> tuple[ReversalState, bool, float]:
    """One tick of the blend of the sliding equation's friction parameter over a reversal (:class:`ReversalBlend`).

    Returns (the state after this tick, whether the equation takes the blend this tick, the blended parameter;
    0 when not blended).  The arguments are those of :meth:`ReversalBlend.update`.
    """
    D = params.reversal_duration
    idle = ReversalState()

    def begins() -> tuple[ReversalState, bool]:
        still = o.or_(o.or_(can_stick, com_speed == 0.0), foot_speed * com_speed <= 0.0)
        far = lambda: time_to_stop(com_speed, o.where(com_speed > 0.0, -accel, accel), o=o) >= D  # noqa: E731
        started = (ReversalState(o.sign(com_speed), r.turned, r.t_reversal, r.mu_before, mu_est), True)
        return o.where(still, (r, False), lambda: o.where(far(), (r, False), started))

    r1, live = o.where(r.direction == 0.0, begins, (r, True))

    def after(r2: ReversalState) -> tuple[ReversalState, bool, float]:
        w = 0.5 + (t - r2.t_reversal) / (2.0 * D)
        return o.where(w >= 1.0, (idle, False, 0.0), lambda: (r2, True, (1.0 - w) * r2.mu_before + w * mu_est))

    def approaching() -> tuple[ReversalState, bool, float]:
        direction = r1.direction
        has_turned = o.or_(foot_speed * direction <= 0.0, com_speed * direction <= 0.0)

        def before() -> tuple[ReversalState, bool, float]:
            T = time_to_stop(com_speed, -accel * direction, o=o)

            def blend() -> tuple[ReversalState, bool, float]:
                w = 0.5 * (1.0 - o.min(T / D, 1.0))
                kept = ReversalState(direction, r1.turned, r1.t_reversal, r1.mu_before, mu_est)
                return kept, True, (1.0 - w) * mu_est + w * mu_after

            return o.where(o.or_(can_stick, T > 1.5 * D), (idle, False, 0.0), blend)  # it will not reverse

        turn = lambda: after(ReversalState(direction, True, t, r1.mu_before_last, r1.mu_before_last))  # noqa: E731
        return o.where(has_turned, turn, before)

    return o.where(live, lambda: o.where(r1.turned, lambda: after(r1), approaching), (r1, False, 0.0))


class ReversalBlend:
    """A slide that reverses: the balance line turns at the reversal, so the target turns around it.

    On a slope steeper than its friction (the foot cannot stay stopped,
    :attr:`GroundEstimate.can_stick <biped_slide.controller.ground.GroundEstimate.can_stick>`
    False) a slide up the slope slows down, stops for an instant and slides
    back.  Friction turns with the motion, and mu* of Eq. (15) jumps from
    tan(gamma + s atan mu) to tan(gamma - s atan mu) (gamma the slope, s the
    direction before): the sliding balance U_sl = x + mu* y = 0 (Eq. 11)
    moves by (mu*_before - mu*_after) y_com at once, 0.1 m for mu = 0.1 on
    10 degrees.  Tracking that jump throws the torso (the hip is the
    fastest way to move the CoM).

    The blend spreads it over ``reversal_duration`` D on both sides of the reversal:
    the sliding equation is evaluated with the friction parameter

        mu_eq = (1 - w) mu*_before + w mu*_after,   w = clamp(1/2 + tau / (2 D), 0, 1),

    tau = -T (the predicted time to the reversal, |v| / a) before it and the
    time since it after; before, mu*_after is predicted from the slope and
    the kinetic friction, after, mu*_before is the last estimate before the
    reversal.  The contact model of the QP keeps the measured mu* throughout.
    """

    def __init__(self, params: StoppingParams) -> None:
        self.params = params
        self.reset()

    def reset(self) -> None:
        """No reversal under way."""
        self.state = ReversalState()

    @property
    def direction(self) -> float:
        """The slide's direction before the reversal; 0: none expected."""
        return self.state.direction

    @property
    def t_reversal(self) -> float | None:
        """When the slide turned (s), None before."""
        return self.state.t_reversal if self.state.turned else None

    @property
    def mu_before(self) -> float:
        return self.state.mu_before

    @property
    def active(self) -> bool:
        return self.state.direction != 0.0

    def update(
        self,
        t: float,
        com_speed: float,
        foot_speed: float,
        accel: float,
        mu_est: float,
        mu_after: float,
        can_stick: bool,
    ) -> float | None:
        """The friction parameter for the equation this tick, or None (no reversal: use mu*).

        Parameters
        ----------
        t : float
            Time, s.
        com_speed, foot_speed : float
            The CoM's and the foot's horizontal velocities, m/s.  The time to
            the reversal is the CoM's, |v_com| / a: it slows down at a whatever
            the joints do, unlike the foot, whose speed the blend itself changes.
        accel : float
            The CoM's horizontal acceleration, F_x / m = -mu* F_y / m, m/s^2.
        mu_est : float
            mu* of Eq. (15) now.
        mu_after : float
            mu* predicted after the reversal
            (:meth:`GroundEstimate.mu_star_after <biped_slide.controller.ground.GroundEstimate.mu_star_after>`).
        can_stick : bool
            Whether a stopped foot could stay stopped (then the slide ends, it does not reverse).
        """
        self.state, blended, value = reversal_blend(
            self.state, t, com_speed, foot_speed, accel, mu_est, mu_after, can_stick, self.params
        )
        return value if blended else None
