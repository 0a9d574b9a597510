"""Friction estimate (Eq. 15) and the sliding/standing switch (Section 3.1, Fig. 4)."""

from __future__ import annotations

import math

from biped_slide.config import FrictionParams, SwitchParams
from biped_slide.controller.modes import Mode


def standing_friction(params: FrictionParams, ground_read: bool) -> float:
    """The standing friction cone's coefficient of Eq. (51): friction_margin times mu_0, or times slid_mu.

    ``ground_read`` says the foot has slid on this ground (its friction is read,
    :class:`~biped_slide.controller.ground.GroundEstimate`); then ``slid_mu``, where it is set (> 0), takes the
    place of Table 3's reference ground mu_0 (docs/controller.md, "The operating envelope").
    """
    mu = params.slid_mu if ground_read and params.slid_mu > 0.0 else params.mu_0
    return params.friction_margin * mu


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
        self.alpha = 1.0 if params.time_constant == 0.0 else 1.0 - math.exp(-self.dt / params.time_constant)

    def reset(self, mu: float | None = None) -> None:
        """Restart from ``mu`` (default mu_0)."""
        self.mu = self.params.mu_0 if mu is None else float(mu)
        self.valid = False

    def update(self, fx: float, fy: float) -> float:
        """Feed one measured force [F_x, F_y] (N, on the robot); return mu*."""
        if math.isfinite(fx) and math.isfinite(fy) and fy > self.fy_min:
            bound = self.params.mu_abs_max
            raw = min(max(-fx / fy, -bound), bound)
            self.mu += self.alpha * (raw - self.mu)
            self.valid = True
        else:
            self.valid = False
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
        p = self.params
        speed = abs(foot_speed) if math.isfinite(foot_speed) else math.inf
        if self.mode is Mode.SLIDING and prepare:
            self.mode = Mode.STOPPING
            self._slow_since = None
            return True
        if self.mode is Mode.STOPPING and not prepare and (speed > p.slip_speed or not can_stick):
            self.mode = Mode.SLIDING
            return True
        if self.mode is not Mode.STANDING:
            if speed < p.stop_speed:
                if self._slow_since is None:
                    self._slow_since = t
                if t - self._slow_since >= (p.stop_time if can_stick else max(p.stop_time, p.stuck_time)):
                    self.mode = Mode.STANDING
                    self._slow_since = None
                    return True
            else:
                self._slow_since = None
            return False
        if speed > p.slip_speed:
            self.mode = Mode.SLIDING
            return True
        return False
