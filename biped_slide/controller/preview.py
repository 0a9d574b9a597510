"""A slope change ahead on the ground map: the sliding target turns around it instead of after it.

Where the ground's slope changes, mu* of Eq. (15) jumps: from mu to
tan(gamma + s atan mu) at the foot of an uphill (0.2 to 0.45 on 13
degrees), back down at its top, and the other way round into and out of a
valley (gamma the ground's angle, s the direction of the slide).  The
sliding balance line U_sl = x + mu* y = 0 (Eq. 11) jumps with it by
Delta mu* y_com, 0.1 m and more, in the one tick the foot crosses the
kink; the CoM follows at the rate the PD allows, and the whole time it
lags, the contact force's moment about the CoM spins the robot one way.

A controller that knows the ground ahead (a map: the kinks of a
piecewise-linear profile, :attr:`biped_slide.sim.terrain.Terrain.kinks`)
can spread the turn over ``duration`` D on both sides of the crossing,
as :class:`~biped_slide.controller.stopping.ReversalBlend` does at the turn
of a slide: the sliding equation is evaluated with the friction parameter

    mu_eq = (1 - w) mu*_before + w mu*_after,   w = clamp(1/2 + tau / (2 D), 0, 1),

tau = -T before the kink (T = d / |v_com|, d the contact point's distance
to it along x; the CoM's speed, since the turn itself moves the foot
relative to the CoM, as the reversal's does) and the time since the crossing
after it.  Before, mu*_before is the estimate
and mu*_after = tan(gamma_after + s atan mu) is predicted from the map's
slope and the kinetic friction estimate (:class:`~biped_slide.controller.
ground.GroundEstimate`); after, mu*_before is the last estimate before the
crossing and mu*_after the estimate.  The CoM lags the true balance line
by w Delta mu* y before the kink and by (1 - w) Delta mu* y after it, by
opposite signs: the contact force's moment over the turn sums to zero
(to first order), where the jump leaves it all of one sign.  The QP's
contact model keeps the measured mu* throughout.

Only concave kinks turn (the ground's angle rises across the kink: the foot
of an uphill, a valley's floor and its exit; after > before in either
direction of travel).  Over a convex edge the ground falls away: the foot
would need its vertical velocity changed at once by about v sin(Delta
gamma), which the ground cannot pull for, so it leaves the ground (see
"Flight" in docs/controller.md) and there is no contact force to turn; a
lean towards the new balance line taken before the edge, where the contact
force is already falling, measured worse (on the paper's trapezoid the foot
slid back at the top's downhill edge and the robot fell).
"""

from __future__ import annotations

import math
from collections.abc import Iterable

from biped_slide.controller.ground import sliding_mu_star

#: The most slope changes a ground map holds (the C tick's BS_MAP_MAX).
MAP_MAX = 32


class SlopePreview:
    """The sliding equation's friction parameter around a slope change of the ground map (module docstring).

    Parameters
    ----------
    duration : float
        D [s], the half-width of the turn; 0 turns the preview off.
    kinks : iterable of (float, float, float), optional
        The map: (x [m], ground angle before [rad], ground angle after [rad]) of each slope change, in any
        order (angles positive uphill in +x).  None or empty: no map, no preview.
    """

    def __init__(self, duration: float, kinks: Iterable[tuple[float, float, float]] | None = None) -> None:
        if not (math.isfinite(duration) and duration >= 0.0):
            raise ValueError(f"the preview duration must be a non-negative number of seconds, got {duration!r}")
        self.duration = float(duration)
        self.set_map(kinks)

    def set_map(self, kinks: Iterable[tuple[float, float, float]] | None) -> None:
        """Replace the ground map (see the class docstring) and forget any turn under way."""
        rows = sorted((float(x), float(a), float(b)) for x, a, b in (kinks or ()))
        if len(rows) > MAP_MAX:
            raise ValueError(f"a ground map holds at most {MAP_MAX} slope changes, got {len(rows)}")
        for k, (x, a, b) in enumerate(rows):
            if not (math.isfinite(x) and abs(a) < 0.5 * math.pi and abs(b) < 0.5 * math.pi):
                raise ValueError(
                    f"a ground map's kink needs a finite x and angles within +-90 degrees, got {(x, a, b)}"
                )
            if k and x == rows[k - 1][0]:
                raise ValueError(f"a ground map has two slope changes at x = {x} m")
        self.kinks: tuple[tuple[float, float, float], ...] = tuple(rows)
        self.reset()

    def reset(self) -> None:
        """No turn under way (a new run, a new mode)."""
        self._ahead: int | None = None  # the kink being approached, within D
        self._direction = 0.0
        self._mu_last = 0.0
        self.t_cross: float | None = None
        self._mu_before = 0.0

    @property
    def active(self) -> bool:
        """True while a turn is under way (approaching a kink within D, or within D after crossing one)."""
        return self._ahead is not None or self.t_cross is not None

    def _next_kink(self, x_foot: float, direction: float) -> int | None:
        best, best_d = None, math.inf
        for k, (x, _, _) in enumerate(self.kinks):
            d = (x - x_foot) * direction
            if 0.0 < d < best_d:
                best, best_d = k, d
        return best

    def update(self, t: float, x_foot: float, speed: float, mu_est: float, mu_kinetic: float) -> float | None:
        """The friction parameter for the sliding equation this tick, or None (no slope change near: mu*).

        Parameters
        ----------
        t : float
            Time, s.
        x_foot : float
            The contact point's x on the map, m.
        speed : float
            The CoM's horizontal velocity, m/s: its sign is the direction of travel, its size gives the time
            to the kink.
        mu_est : float
            mu* of Eq. (15) now.
        mu_kinetic : float
            The ground's kinetic friction coefficient (its estimate); not finite: unknown, no preview ahead.
        """
        D = self.duration
        if D <= 0.0 or not self.kinks or not (math.isfinite(x_foot) and math.isfinite(speed)):
            return None
        if self.t_cross is not None:
            w = 0.5 + (t - self.t_cross) / (2.0 * D)
            if w < 1.0:
                return (1.0 - w) * self._mu_before + w * mu_est
            self.t_cross = None
        if self._ahead is not None:
            x_k = self.kinks[self._ahead][0]
            if (x_k - x_foot) * self._direction <= 0.0:  # crossed
                self._ahead = None
                self.t_cross, self._mu_before = t, self._mu_last
                return 0.5 * (self._mu_before + mu_est)
        if speed == 0.0 or not math.isfinite(mu_kinetic):
            self._ahead = None
            return None
        s = 1.0 if speed > 0.0 else -1.0
        k = self._next_kink(x_foot, s)
        if k is None:
            self._ahead = None
            return None
        x_k, before, after = self.kinks[k]
        T = (x_k - x_foot) * s / abs(speed)
        if T >= D or after <= before:  # far, or a convex edge (the ground falls away: no turn, see the docstring)
            self._ahead = None
            return None
        gamma_after = after if s > 0.0 else before
        mu_after = sliding_mu_star(gamma_after, max(mu_kinetic, 0.0), s)
        self._ahead, self._direction, self._mu_last = k, s, mu_est
        w = 0.5 * (1.0 - T / D)
        return (1.0 - w) * mu_est + w * mu_after
