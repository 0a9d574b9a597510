"""Friction estimate (Eq. 15) and the sliding/standing switch (Section 3.1, Fig. 4)."""

from __future__ import annotations

from biped_slide.config import FrictionParams, SwitchParams
from biped_slide.controller.modes import Mode
from biped_slide.controller.ops import FLOAT, Ops

#: The modes by their code in the law's state (the order of :class:`Mode`).
MODE_CODES = tuple(Mode)
SLIDING, STOPPING, STANDING = (float(k) for k in range(len(MODE_CODES)))


def standing_friction(params: FrictionParams, ground_read: bool, *, o: Ops = FLOAT) -> float:
    """The standing friction cone's coefficient of Eq. (51): friction_margin times mu_0, or times slid_mu.

    ``ground_read`` says the foot has slid on this ground (its friction is read,
    :class:`~biped_slide.controller.ground.GroundEstimate`); then ``slid_mu``, where it is set (> 0), takes the
    place of Table 3's reference ground mu_0 (docs/controller.md, "The operating envelope").
    """
    mu = o.where(o.and_(ground_read, params.slid_mu > 0.0), params.slid_mu, params.mu_0)
    return params.friction_margin * mu


def filter_gain(time_constant: float, dt: float, *, o: Ops = FLOAT) -> float:
    """A first-order low-pass filter's gain a = 1 - exp(-dt / T) after dt (exact discretisation); 1 for T = 0."""
    return o.where(time_constant == 0.0, 1.0, lambda: 1.0 - o.exp(-dt / time_constant))


def friction_estimate(
    mu: float, fx: float, fy: float, params: FrictionParams, mass: float, gravity: float, dt: float, *, o: Ops = FLOAT
) -> tuple[float, bool]:
    """One tick of the estimate mu* = -F_x / F_y of Eq. (15): (mu* after it, whether the force was used).

    The raw ratio is used only while F_y > ``fy_min_ratio`` m g, clipped to
    ``|mu*| <= mu_abs_max`` and low-passed with time constant
    ``time_constant`` (:func:`filter_gain`); otherwise ``mu`` is held.

    Parameters
    ----------
    mu : float
        The estimate before this tick.
    fx, fy : float
        The measured contact force on the robot, N.
    params : FrictionParams
        The estimate's settings.
    mass, gravity, dt : float
        kg, m/s^2, s.
    o : Ops
        The arithmetic (:mod:`biped_slide.controller.ops`).
    """
    fy_min = params.fy_min_ratio * mass * gravity
    used = o.and_(o.and_(o.isfinite(fx), o.isfinite(fy)), fy > fy_min)

    def filtered() -> float:
        bound = params.mu_abs_max
        raw = o.min(o.max(-fx / fy, -bound), bound)
        return mu + filter_gain(params.time_constant, dt, o=o) * (raw - mu)

    return o.where(used, filtered, mu), used


def mode_switch(
    mode: float,
    slow_since: float,
    slow: bool,
    foot_speed: float,
    t: float,
    prepare: bool,
    can_stick: bool,
    params: SwitchParams,
    *,
    o: Ops = FLOAT,
) -> tuple[float, float, bool, bool]:
    """One tick of the sliding/stopping/standing switch (see :class:`ModeSwitch`).

    Parameters
    ----------
    mode : float
        The mode's code (:data:`SLIDING`, :data:`STOPPING`, :data:`STANDING`).
    slow_since, slow : float, bool
        Since when the foot has been slower than ``stop_speed`` (s), and whether it is.
    foot_speed : float
        The foot's horizontal speed, m/s (not finite counts as fast).
    t : float
        Time, s.
    prepare, can_stick : bool
        The stopping phase is asked for; a stopped foot can stay stopped.
    params : SwitchParams
        The thresholds.
    o : Ops
        The arithmetic.

    Returns
    -------
    tuple
        (mode, slow_since, slow, switched) after this tick.
    """
    speed = o.where(o.isfinite(foot_speed), lambda: o.abs(foot_speed), o.inf)
    to_stopping = o.and_(mode == SLIDING, prepare)
    back_to_sliding = o.and_(o.and_(mode == STOPPING, o.not_(prepare)), o.or_(speed > params.slip_speed,
                                                                              o.not_(can_stick)))

    def moving() -> tuple:
        def slower() -> tuple:
            since = o.where(slow, slow_since, t)
            hold = o.where(can_stick, params.stop_time, lambda: o.max(params.stop_time, params.stuck_time))
            stopped = t - since >= hold
            return o.where(stopped, (STANDING, 0.0, False, True), (mode, since, True, False))

        return o.where(speed < params.stop_speed, slower, (mode, 0.0, False, False))

    def standing() -> tuple:
        return o.where(speed > params.slip_speed, (SLIDING, slow_since, slow, True), (mode, slow_since, slow, False))

    return o.where(
        to_stopping,
        (STOPPING, 0.0, False, True),
        lambda: o.where(
            back_to_sliding,
            (SLIDING, slow_since, slow, True),
            lambda: o.where(mode != STANDING, moving, standing),
        ),
    )


class FrictionEstimator:
    """mu* = -F_x / F_y from the measured contact force (Eq. 15), filtered.

    The raw estimate is used only while F_y > ``fy_min_ratio`` m g (a small
    normal force makes the ratio meaningless); otherwise the last estimate is
    held.  It is clipped to ``|mu*| <= mu_abs_max`` and passed through a
    first-order low-pass filter of time constant ``time_constant``
    (exact discretisation, a = 1 - exp(-dt / T); T = 0 disables it).

    Parameters
    ----------
    params : FrictionParams
        Filter, guard and clip settings; ``mu_0`` is the initial estimate.
    mass, gravity : float
        Total mass (kg) and gravity (m/s^2), for the F_y guard.
    dt : float
        Control period, s.
    """

    def __init__(self, params: FrictionParams, mass: float, gravity: float, dt: float) -> None:
        self.mass, self.gravity, self.dt = mass, gravity, dt
        self.set_params(params)
        self.reset()

    def set_params(self, params: FrictionParams) -> None:
        """Take new settings, keeping the estimate and its validity (the filter goes on from where it is)."""
        self.params = params
        self.fy_min = params.fy_min_ratio * self.mass * self.gravity
        self.alpha = filter_gain(params.time_constant, self.dt)

    def reset(self, mu: float | None = None) -> None:
        """Restart from ``mu`` (default mu_0)."""
        self.mu = self.params.mu_0 if mu is None else float(mu)
        self.valid = False

    def update(self, fx: float, fy: float) -> float:
        """Feed one measured force [F_x, F_y] (N, on the robot); return mu* (:func:`friction_estimate`)."""
        self.mu, self.valid = friction_estimate(self.mu, fx, fy, self.params, self.mass, self.gravity, self.dt)
        return self.mu


class ModeSwitch:
    """Sliding until the foot has stopped, standing until it slips again.

    The foot counts as stopped when its speed stays below ``stop_speed`` for
    ``stop_time``; standing returns to sliding when the speed exceeds
    ``slip_speed`` (> stop_speed), so the switch does not chatter.  With
    ``prepare`` set, sliding passes through ``STOPPING`` first (and goes
    back to sliding if ``prepare`` clears while the foot still moves faster
    than ``slip_speed``).
    """

    def __init__(self, params: SwitchParams, mode: Mode = Mode.SLIDING) -> None:
        self.params = params
        self.reset(mode)

    def reset(self, mode: Mode = Mode.SLIDING) -> None:
        """Restart in ``mode``."""
        self.mode = mode
        self._slow_since: float | None = None

    def update(self, foot_speed: float, t: float, prepare: bool = False, can_stick: bool = True) -> bool:
        """Feed the foot's horizontal speed (m/s) at time t (s); True when the mode changed.

        ``prepare`` asks for the stopping phase (the slide is about to end).
        ``can_stick`` False (the ground too steep for its friction,
        :class:`~biped_slide.controller.ground.GroundEstimate`) keeps the
        controller sliding through a stop, the foot is expected to slide
        back, unless it stays stopped for ``stuck_time`` (the estimate was
        wrong: near the limit the ground holds it after all).
        """
        code = float(MODE_CODES.index(self.mode))
        slow = self._slow_since is not None
        code, since, slow, switched = mode_switch(
            code, self._slow_since if slow else 0.0, slow, foot_speed, t, prepare, can_stick, self.params
        )
        self.mode = MODE_CODES[int(code)]
        self._slow_since = since if slow else None
        return switched
