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
from collections.abc import Iterable, Sequence
from dataclasses import dataclass
from typing import Any

from biped_slide.controller.ground import sliding_mu_star
from biped_slide.controller.ops import FLOAT, Ops

#: The most slope changes a ground map holds (the C tick's BS_MAP_MAX).
MAP_MAX = 32


@dataclass(frozen=True)
class GroundMap:
    """The ground map as the law reads it: the kinks' x (ascending, m) and the ground's angle before and after
    each (rad); ``n`` of them are in use (the C tick's map holds :data:`MAP_MAX` slots)."""

    n: Any
    x: Sequence[Any]
    before: Sequence[Any]
    after: Sequence[Any]

    @classmethod
    def of(cls, kinks: Sequence[tuple[float, float, float]]) -> GroundMap:
        """The map of (x, before, after) kinks, x ascending."""
        return cls(float(len(kinks)), tuple(k[0] for k in kinks), tuple(k[1] for k in kinks),
                   tuple(k[2] for k in kinks))  # fmt: skip


@dataclass(slots=True)
class PreviewState:
    """What :func:`slope_preview` keeps between ticks: the kink approached (``ahead``, at ``ahead_x`` in
    ``direction``, the estimate ``mu_last`` then) and a crossing under way (``crossing``, since ``t_cross``, from
    ``mu_before``)."""

    ahead: bool = False
    ahead_x: float = 0.0
    direction: float = 0.0
    mu_last: float = 0.0
    crossing: bool = False
    t_cross: float = 0.0
    mu_before: float = 0.0


def slope_preview(
    r: PreviewState,
    ground_map: GroundMap,
    duration: float,
    t: float,
    x_foot: float,
    speed: float,
    mu_est: float,
    mu_kinetic: float,
    *,
    o: Ops = FLOAT,
) -> tuple[PreviewState, bool, float]:
    """One tick of the sliding equation's friction parameter around a slope change ahead (:class:`SlopePreview`).

    Returns (the state after this tick, whether the equation takes the previewed parameter, that parameter;
    0 when not).  ``duration`` is D [s]; the other arguments are those of :meth:`SlopePreview.update`.
    """
    D = duration
    off = o.or_(o.or_(D <= 0.0, ground_map.n == 0.0), o.not_(o.and_(o.isfinite(x_foot), o.isfinite(speed))))
    none = lambda state: (state, False, 0.0)  # noqa: E731

    def approach(r2: PreviewState) -> tuple[PreviewState, bool, float]:
        no_ahead = PreviewState(False, r2.ahead_x, r2.direction, r2.mu_last, r2.crossing, r2.t_cross, r2.mu_before)

        def towards() -> tuple[PreviewState, bool, float]:
            s = o.sign(speed)
            found: Any = False
            best_d: Any = math.inf
            best_x = best_before = best_after = 0.0
            for k in range(len(ground_map.x)):
                d = (ground_map.x[k] - x_foot) * s
                nearer = o.and_(o.and_(k < ground_map.n, 0.0 < d), d < best_d)
                found = o.or_(found, nearer)
                best_d = o.where(nearer, d, best_d)
                best_x = o.where(nearer, ground_map.x[k], best_x)
                best_before = o.where(nearer, ground_map.before[k], best_before)
                best_after = o.where(nearer, ground_map.after[k], best_after)

            def near() -> tuple[PreviewState, bool, float]:
                T = (best_x - x_foot) * s / o.abs(speed)

                def turn() -> tuple[PreviewState, bool, float]:
                    gamma_after = o.where(s > 0.0, best_after, best_before)
                    mu_after = sliding_mu_star(gamma_after, o.max(mu_kinetic, 0.0), s, o=o)
                    w = 0.5 * (1.0 - T / D)
                    state = PreviewState(True, best_x, s, mu_est, r2.crossing, r2.t_cross, r2.mu_before)
                    return state, True, (1.0 - w) * mu_est + w * mu_after

                far_or_convex = o.or_(T >= D, best_after <= best_before)  # the ground falls away: no turn
                return o.where(far_or_convex, lambda: none(no_ahead), turn)

            return o.where(found, near, lambda: none(no_ahead))

        still = o.or_(speed == 0.0, o.not_(o.isfinite(mu_kinetic)))
        return o.where(still, lambda: none(no_ahead), towards)

    def ahead(r2: PreviewState) -> tuple[PreviewState, bool, float]:
        crossed = o.and_(r2.ahead, (r2.ahead_x - x_foot) * r2.direction <= 0.0)

        def cross() -> tuple[PreviewState, bool, float]:
            state = PreviewState(False, r2.ahead_x, r2.direction, r2.mu_last, True, t, r2.mu_last)
            return state, True, 0.5 * (r2.mu_last + mu_est)

        return o.where(crossed, cross, lambda: approach(r2))

    def on() -> tuple[PreviewState, bool, float]:
        w = 0.5 + (t - r.t_cross) / (2.0 * D)
        blending = o.and_(r.crossing, w < 1.0)
        done = PreviewState(r.ahead, r.ahead_x, r.direction, r.mu_last, False, r.t_cross, r.mu_before)
        return o.where(
            blending,
            lambda: (r, True, (1.0 - w) * r.mu_before + w * mu_est),
            lambda: ahead(o.where(r.crossing, done, r)),
        )

    return o.where(off, lambda: none(r), on)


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
        self.state = PreviewState()
        self._map = GroundMap.of(self.kinks)

    @property
    def t_cross(self) -> float | None:
        """When the foot crossed the last kink (s), while the turn after it lasts; None otherwise."""
        return self.state.t_cross if self.state.crossing else None

    @property
    def active(self) -> bool:
        """True while a turn is under way (approaching a kink within D, or within D after crossing one)."""
        return self.state.ahead or self.state.crossing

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
        self.state, previewed, value = slope_preview(
            self.state, self._map, self.duration, t, x_foot, speed, mu_est, mu_kinetic
        )
        return value if previewed else None
