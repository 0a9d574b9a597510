"""The ground under the foot: its slope from the foot's motion, and whether the foot can stop on it.

The friction estimate mu* = -F_x / F_y of Eq. (15) lumps the ground's slope
and its friction together (Section 4.1: mu* settles at 0.338 uphill,
tan(atan 0.15 + 10 deg)).  That is all the sliding controller needs, but
not what the end of a slide needs: on a slope steeper than the friction
allows (tan(slope) > mu), a foot that stops does not stay stopped; it slides
back down.  A controller that takes the stop for the end of the slide
stands on a foot that is slipping, and falls.

While the foot slides it moves along the ground, so the direction of the
foot centre's velocity (J_pc qd, the sphere's centre moves parallel to the
ground) is the ground's slope gamma.  With the foot moving in the direction
s = sign(v_x), the contact force F = N n - s mu N t (t, n the ground's
tangent and normal) gives

    mu* = tan(gamma + s atan(mu)),   so   mu = s tan(atan(mu*) - gamma),

the kinetic friction coefficient of the ground, and the foot can stop and
stay when mu >= tan|gamma| (with a margin).  Both estimates are low-pass
filtered and held while the foot is slower than ``slope_speed`` (its
direction then means little) or off the ground.
"""

from __future__ import annotations

import math

from biped_slide.config import GroundParams


def sliding_mu_star(slope: float, mu: float, direction: float) -> float:
    """mu* of Eq. (15) for a foot sliding in ``direction`` (its sign) on ground of angle ``slope`` (rad) with
    kinetic friction ``mu``: tan(slope + s atan mu) (see the module docstring)."""
    return math.tan(slope + math.copysign(1.0, direction) * math.atan(mu))


class GroundEstimate:
    """Slope of the ground under the foot and its kinetic friction coefficient (see the module docstring).

    Parameters
    ----------
    params : GroundParams
        ``slope_speed`` (m/s), ``time_constant`` (s), ``stick_margin``.
    dt : float
        Control period, s.
    """

    def __init__(self, params: GroundParams, dt: float) -> None:
        self.dt = dt
        self.set_params(params)
        self.reset()

    def set_params(self, params: GroundParams) -> None:
        """Take new settings, keeping the slope and friction estimates."""
        self.params = params
        self.alpha = 1.0 if params.time_constant == 0.0 else 1.0 - math.exp(-self.dt / params.time_constant)

    def reset(self, mu: float | None = None) -> None:
        """Flat ground, and ``mu`` (None: unknown, taken as able to hold the foot) for the friction."""
        self.slope = 0.0
        self.mu = math.inf if mu is None else abs(float(mu))

    def update(self, foot_velocity_x: float, foot_velocity_y: float, mu_star: float, in_contact: bool) -> None:
        """Feed the foot centre's velocity (m/s) and the friction estimate mu* of this tick."""
        p = self.params
        speed = math.hypot(foot_velocity_x, foot_velocity_y)
        if not (in_contact and speed > p.slope_speed and math.isfinite(speed) and math.isfinite(mu_star)):
            return
        raw = math.atan(foot_velocity_y / foot_velocity_x) if foot_velocity_x != 0.0 else self.slope
        self.slope += self.alpha * (raw - self.slope)
        s = 1.0 if foot_velocity_x > 0.0 else -1.0
        mu = max(s * math.tan(math.atan(mu_star) - self.slope), 0.0)
        self.mu = self.mu + self.alpha * (mu - self.mu) if self.read else mu

    def mu_star_after(self, direction: float) -> float:
        """mu* of Eq. (15) once a slide in ``direction`` (the sign of v_x) has turned: tan(gamma - s atan mu)."""
        mu = self.mu if self.read else 0.0
        return sliding_mu_star(self.slope, mu, -direction)

    @property
    def read(self) -> bool:
        """True once the foot has slid on this ground (its friction is estimated)."""
        return not math.isinf(self.mu)

    @property
    def can_stick(self) -> bool:
        """True when a stopped foot can stay stopped: mu >= stick_margin tan|slope|."""
        return self.mu >= self.params.stick_margin * math.tan(abs(self.slope))
