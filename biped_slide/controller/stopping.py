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

from biped_slide.config import ControllerConfig, StoppingParams

__all__ = [
    "ReversalBlend",
    "capture_error",
    "capture_rate",
    "paced_target",
    "planned_duration",
    "plans_capture",
    "shift_time",
    "should_prepare_stop",
    "time_to_stop",
]


def time_to_stop(foot_speed: float, decel: float) -> float:
    """Predicted time until the foot stops, |v| / a_c (inf without deceleration)."""
    if not (math.isfinite(foot_speed) and math.isfinite(decel)) or decel <= 0.0:
        return math.inf
    return abs(foot_speed) / decel


def shift_time(mu: float, y_com: float, gravity: float, rate: float) -> float:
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
    if not (rate > 0.0 and gravity > 0.0 and y_com > 0.0 and math.isfinite(mu)):
        return 0.0
    omega = math.sqrt(gravity / y_com)
    k = omega * abs(mu) * y_com / rate
    if k <= 1.0:
        return 0.0
    return (math.sqrt(2.0 * k - 1.0) - 1.0) / omega


def planned_duration(params: StoppingParams, mu: float, y_com: float, gravity: float, rate: float) -> float:
    """The stopping phase's length: ``params.duration``, or with ``params.plan_shift`` the planned shift's if longer.

    The CoM decelerates at |mu*| g whatever the joints do; the foot moves at
    v_com - c while the CoM shifts towards it at c, so it stops when v_com has
    come down to c.  A shift of :func:`shift_time` T before that needs the
    phase to begin T + c / (|mu*| g) before the CoM would stop.  Only a
    shift that is needed (T > 0) plans; the phase is never shorter than
    ``params.duration``.
    """
    if not params.plan_shift or not (abs(mu) > 0.0 and gravity > 0.0):
        return params.duration
    T = shift_time(mu, y_com, gravity, rate)
    if T <= 0.0:
        return params.duration
    return max(params.duration, T + rate / (abs(mu) * gravity))


def capture_error(
    rate: float, x: float, Lc: float, speed: float, mu: float, y: float, mass: float, gravity: float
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
    omega = math.sqrt(gravity / y)
    tau = max(speed - rate, 0.0) / (mu * gravity)
    delta = x + mu * y
    L_stop = Lc - mass * gravity * (delta * tau + 0.5 * rate * tau * tau)
    return x + rate * tau - (L_stop - mass * y * rate) / (mass * y * omega)


def capture_rate(
    params: StoppingParams, x: float, Lc: float, com_speed: float, mu: float, y: float, mass: float, gravity: float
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
    """
    x, Lc, com_speed, mu, y = float(x), float(Lc), float(com_speed), float(mu), float(y)  # no NumPy scalars:
    s = 1.0 if com_speed >= 0.0 else -1.0  # garbage states overflow to inf without a warning, as in C
    speed, mu_s = s * com_speed, s * mu
    if not (mu_s > 0.0 and y > 0.0 and speed > 0.0 and gravity > 0.0):
        return math.nan
    x_s, L_s = s * x, s * Lc  # mirrored for a backward slide (x -> -x flips the angular momenta)
    high = min(speed, params.capture_max_rate)
    if capture_error(0.0, x_s, L_s, speed, mu_s, y, mass, gravity) >= 0.0:
        return 0.0
    if capture_error(high, x_s, L_s, speed, mu_s, y, mass, gravity) <= 0.0:
        return s * high
    low = 0.0
    for _ in range(40):
        mid = 0.5 * (low + high)
        if capture_error(mid, x_s, L_s, speed, mu_s, y, mass, gravity) < 0.0:
            low = mid
        else:
            high = mid
    return s * 0.5 * (low + high)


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
) -> bool:
    """True when the slide is predicted to end within ``duration`` (default ``params.duration``).

    With ``params.pace_shift``, a stopping phase already under way (``stopping``)
    lasts while the CoM is predicted to stop within ``params.exit_duration``
    (|com_speed| / decel), lengthened by as much as ``duration`` exceeds
    ``params.duration``: the paced target holds sliding balance anyway, and
    the foot's speed, which the shift itself changes, no longer decides.
    """
    if not params.enabled:
        return False
    duration = params.duration if duration is None else duration
    if stopping and params.pace_shift:
        return time_to_stop(com_speed, decel) <= params.exit_duration + max(duration - params.duration, 0.0)
    return time_to_stop(foot_speed, decel) <= duration


def paced_target(
    params: StoppingParams,
    U_ref: float,
    mu: float,
    y_com: float,
    com_speed: float,
    foot_speed: float,
    decel: float,
    duration: float | None = None,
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
    if not params.pace_shift:
        return U_ref
    if not (mu * foot_speed > 0.0 and abs(foot_speed) > params.pace_speed):  # not sliding
        return U_ref
    s = min(time_to_stop(com_speed, decel) / (params.duration if duration is None else duration), 1.0)
    floor = s * mu * y_com
    return max(U_ref, floor) if mu > 0.0 else min(U_ref, floor)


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
        self.direction = 0.0  # the slide's direction before the reversal; 0: none expected
        self.t_reversal: float | None = None
        self.mu_before = 0.0
        self._mu_before_last = 0.0

    @property
    def active(self) -> bool:
        return self.direction != 0.0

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
        D = self.params.reversal_duration
        if not self.active:
            if can_stick or com_speed == 0.0 or foot_speed * com_speed <= 0.0:
                return None
            if time_to_stop(com_speed, -accel if com_speed > 0.0 else accel) >= D:
                return None
            self.direction = 1.0 if com_speed > 0.0 else -1.0
            self._mu_before_last = mu_est
        if self.t_reversal is None:
            if foot_speed * self.direction <= 0.0 or com_speed * self.direction <= 0.0:  # it has turned
                self.t_reversal = t
                self.mu_before = self._mu_before_last
            else:
                T = time_to_stop(com_speed, -accel * self.direction)
                if can_stick or T > 1.5 * D:  # it will not reverse after all
                    self.reset()
                    return None
                self._mu_before_last = mu_est
                w = 0.5 * (1.0 - min(T / D, 1.0))
                return (1.0 - w) * mu_est + w * mu_after
        w = 0.5 + (t - self.t_reversal) / (2.0 * D)
        if w >= 1.0:
            self.reset()
            return None
        return (1.0 - w) * self.mu_before + w * mu_est
