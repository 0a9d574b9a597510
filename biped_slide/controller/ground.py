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
from biped_slide.controller.friction import filter_gain
from biped_slide.controller.ops import FLOAT, Ops


def sliding_mu_star(slope: float, mu: float, direction: float, *, o: Ops = FLOAT) -> float:
    """mu* of Eq. (15) for a foot sliding in ``direction`` (its sign) on ground of angle ``slope`` (rad) with
    kinetic friction ``mu``: tan(slope + s atan mu) (see the module docstring)."""
    return o.tan(slope + o.copysign(1.0, direction) * o.atan(mu))


def ground_estimate(
    slope: float,
    mu: float,
    foot_velocity_x: float,
    foot_velocity_y: float,
    mu_star: float,
    in_contact: bool,
    params: GroundParams,
    dt: float,
    *,
    o: Ops = FLOAT,
) -> tuple[float, float]:
    """One tick of the slope and kinetic-friction estimates (module docstring): (slope, mu) after it.

    ``mu`` is inf while the ground's friction is unknown (the foot has not slid on it).  Both hold while the foot
    is off the ground or slower than ``slope_speed``; the slope read from one tick's velocity is held within
    +-``slope_max``.
    """
    speed = o.sqrt(foot_velocity_x * foot_velocity_x + foot_velocity_y * foot_velocity_y)
    reads = o.and_(o.and_(in_contact, speed > params.slope_speed), o.and_(o.isfinite(speed), o.isfinite(mu_star)))

    def read() -> tuple[float, float]:
        alpha = filter_gain(params.time_constant, dt, o=o)
        raw = o.where(foot_velocity_x != 0.0, lambda: o.atan(foot_velocity_y / foot_velocity_x), slope)
        raw = o.clamp(raw, -params.slope_max, params.slope_max)  # a bump or an impact reads no cliff
        new_slope = slope + alpha * (raw - slope)
        s = o.sign(foot_velocity_x)
        kinetic = o.max(s * o.tan(o.atan(mu_star) - new_slope), 0.0)
        return new_slope, o.where(o.isinf(mu), kinetic, lambda: mu + alpha * (kinetic - mu))

    return o.where(reads, read, (slope, mu))


def can_stick(slope: float, mu: float, params: GroundParams, *, o: Ops = FLOAT) -> bool:
    """A stopped foot can stay stopped: mu >= stick_margin tan|slope| (mu inf, unknown: it can)."""
    return mu >= params.stick_margin * o.tan(o.abs(slope))


def mu_star_after(slope: float, mu: float, direction: float, *, o: Ops = FLOAT) -> float:
    """mu* of Eq. (15) once a slide in ``direction`` (the sign of v_x) has turned: tan(slope - s atan mu)
    (an unknown friction, mu inf, counts as 0)."""
    return sliding_mu_star(slope, o.where(o.isinf(mu), 0.0, mu), -direction, o=o)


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
        self.alpha = filter_gain(params.time_constant, self.dt)

    def reset(self, mu: float | None = None) -> None:
        """Flat ground, and ``mu`` (None: unknown, taken as able to hold the foot) for the friction."""
        self.slope = 0.0
        self.mu = math.inf if mu is None else abs(float(mu))

    def update(self, foot_velocity_x: float, foot_velocity_y: float, mu_star: float, in_contact: bool) -> None:
        """Feed the foot centre's velocity (m/s) and the friction estimate mu* of this tick."""
        self.slope, self.mu = ground_estimate(
            self.slope, self.mu, foot_velocity_x, foot_velocity_y, mu_star, in_contact, self.params, self.dt
        )

    def mu_star_after(self, direction: float) -> float:
        """mu* of Eq. (15) once a slide in ``direction`` (the sign of v_x) has turned: tan(gamma - s atan mu)."""
        return mu_star_after(self.slope, self.mu, direction)

    @property
    def read(self) -> bool:
        """True once the foot has slid on this ground (its friction is estimated)."""
        return not math.isinf(self.mu)

    @property
    def can_stick(self) -> bool:
        """True when a stopped foot can stay stopped: mu >= stick_margin tan|slope|."""
        return can_stick(self.slope, self.mu, self.params)
