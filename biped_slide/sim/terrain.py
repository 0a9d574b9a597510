"""Ground profiles and friction along the ground (Sections 4.1-4.2).

The ground is a piecewise-linear profile z = h(x) in the paper's plane
(x forward, z up; the paper's y).  It is given by its vertices; between
them it is straight, so the slope changes are its only kinks.

* :meth:`Terrain.flat` is the plane z = 0;
* :meth:`Terrain.trapezoid` is Section 4.1's hill: a flat run-in from the
  release point x = 0, an uphill, a flat top, a downhill and a flat
  run-out (a negative slope turns it into a valley, descending first;
  slope 0 is the plane).  The uphill and downhill lengths are measured
  **along the slope** (the paper says "the lengths of the uphill, flat-top
  and downhill sections are 2 m"; its slope-change times 0.23, 0.75, 1.73
  and 2.97 s fit a 1.1 m run-in and 2 m along each slope).

Friction is a function of the ground coordinate s, the distance along the
ground from x = 0 (on flat ground s = x): :class:`Friction` is either a
constant or Section 4.2's mu(s) = mean + amplitude sin(2 pi s / wavelength).

Both simulators use :meth:`Terrain.closest` (the point of the profile
closest to the foot's centre, with the outward normal), so a sphere
rolling over a convex kink follows an arc and one arriving at a concave
kink meets the new slope with an impact, as a rigid sphere would.
"""

from __future__ import annotations

import math
from bisect import bisect_right
from dataclasses import dataclass

import numpy as np

from biped_slide.errors import BipedSlideError


class TerrainError(BipedSlideError):
    """A terrain or friction profile with a bad parameter."""


def _check(name: str, value: float, positive: bool = True) -> float:
    value = float(value)
    if not math.isfinite(value) or (value <= 0.0 if positive else value < 0.0):
        raise TerrainError(f"{name} must be {'positive' if positive else 'nonnegative'} and finite, got {value!r}")
    return value


@dataclass(frozen=True)
class Closest:
    """The ground point nearest to a point c, the outward unit normal there, and the distance.

    ``at_vertex`` is True when the nearest point is a kink (a convex corner
    seen from c); the normal then turns with c, which adds the curvature
    term |t . c_dot|^2 / distance to the normal acceleration.
    """

    point: np.ndarray
    normal: np.ndarray
    distance: float
    at_vertex: bool

    @property
    def tangent(self) -> np.ndarray:
        """Unit tangent pointing forward (+x), normal rotated clockwise."""
        return np.array([self.normal[1], -self.normal[0]])


class Terrain:
    """A piecewise-linear ground profile z = h(x).

    Parameters
    ----------
    vertices : array_like, shape (n, 2)
        Profile vertices (x, z) in m, x strictly increasing.  Outside the
        first and last vertex the ground continues with the end slopes.
    name : str
        A label for logs and reports.
    """

    def __init__(self, vertices: np.ndarray, name: str = "terrain") -> None:
        v = np.asarray(vertices, dtype=float)
        if v.ndim != 2 or v.shape[1] != 2 or len(v) < 2 or not np.all(np.isfinite(v)):
            raise TerrainError(f"terrain vertices must be an (n >= 2, 2) array of finite (x, z), got {v.tolist()}")
        if np.any(np.diff(v[:, 0]) <= 0.0):
            raise TerrainError(f"terrain vertex x must increase strictly, got {v[:, 0].tolist()}")
        self.vertices = v
        self.name = name
        d = np.diff(v, axis=0)
        self._lengths = np.hypot(d[:, 0], d[:, 1])
        self._dirs = d / self._lengths[:, None]
        self.slopes = d[:, 1] / d[:, 0]
        # the same numbers as Python floats: the per-tick queries below avoid NumPy's call overhead
        self._x, self._z, self._slope = v[:, 0].tolist(), v[:, 1].tolist(), self.slopes.tolist()
        self._last = len(self._slope) - 1
        self._pieces = [
            ((float(a[0]), float(a[1])), (float(u[0]), float(u[1])), float(n))
            for a, u, n in zip(v[:-1], self._dirs, self._lengths, strict=True)
        ]
        # arc length of each vertex, measured from x = 0
        s = np.concatenate([[0.0], np.cumsum(self._lengths)])
        self._s_vertex = s - self._arc_raw(0.0, s)

    @classmethod
    def flat(cls, length: float = 200.0) -> Terrain:
        """The plane z = 0 (from x = -length/2 to length/2, continued beyond)."""
        half = _check("flat length", length) / 2.0
        return cls(np.array([[-half, 0.0], [half, 0.0]]), "flat")

    @classmethod
    def trapezoid(
        cls,
        run_in: float,
        uphill: float,
        top: float,
        downhill: float,
        run_out: float,
        slope_deg: float,
        behind: float = 20.0,
    ) -> Terrain:
        """Section 4.1's hill; the slope lengths are along the slope, the flat lengths horizontal (m, degrees).

        A positive ``slope_deg`` climbs first (the paper's hill: uphill, top,
        downhill); a negative one descends first (a valley: the "uphill" piece
        goes down, the "downhill" piece climbs back).  ``slope_deg = 0`` is the
        flat ground (:meth:`flat`).
        """
        for name, value in (("run_in", run_in), ("top", top), ("run_out", run_out)):
            _check(name, value, positive=False)
        _check("uphill", uphill)
        _check("downhill", downhill)
        _check("behind", behind)
        if not (math.isfinite(slope_deg) and abs(slope_deg) < 60.0):
            raise TerrainError(f"slope_deg must be below 60 degrees in magnitude, got {slope_deg!r}")
        if slope_deg == 0.0:
            return cls.flat()
        a = math.radians(slope_deg)
        x = [-behind, 0.0, run_in]
        z = [0.0, 0.0, 0.0]
        for dx, dz in (
            (uphill * math.cos(a), uphill * math.sin(a)),
            (top, 0.0),
            (downhill * math.cos(a), -downhill * math.sin(a)),
            (run_out, 0.0),
        ):
            x.append(x[-1] + dx)
            z.append(z[-1] + dz)
        pts = [(xi, zi) for k, (xi, zi) in enumerate(zip(x, z, strict=True)) if k == 0 or xi > x[k - 1]]
        return cls(np.array(pts), "trapezoid")

    # ----------------------------------------------------------------- queries
    def _segment(self, x: float) -> int:
        """The piece under x: the last vertex at or before x (the end pieces continue beyond the ends)."""
        k = bisect_right(self._x, x) - 1
        return 0 if k < 0 else (self._last if k > self._last else k)

    def height(self, x: float) -> float:
        """Ground height h(x), m."""
        k = self._segment(x)
        return float(self._z[k] + self._slope[k] * (x - self._x[k]))

    def slope_angle(self, x: float) -> float:
        """Ground angle at x, rad (positive uphill)."""
        return math.atan(self._slope[self._segment(x)])

    def _arc_raw(self, x: float, s_vertex: np.ndarray) -> float:
        k = self._segment(x)
        return float(s_vertex[k] + (x - self._x[k]) * math.hypot(1.0, self._slope[k]))

    def arc_length(self, x: float) -> float:
        """Distance along the ground from x = 0 to x, m (negative behind the release point)."""
        return self._arc_raw(x, self._s_vertex)

    @property
    def kinks(self) -> list[tuple[float, float, float]]:
        """(x, ground angle before, ground angle after) of the interior vertices where the slope changes: m, rad."""
        change = np.flatnonzero(np.abs(np.diff(self.slopes)) > 1e-12)
        return [
            (float(self.vertices[k + 1, 0]), math.atan(self.slopes[k]), math.atan(self.slopes[k + 1])) for k in change
        ]

    @property
    def kinks_x(self) -> list[float]:
        """x of the interior vertices where the slope changes, m."""
        return [x for x, _, _ in self.kinks]

    @property
    def is_flat(self) -> bool:
        """True when the profile is the plane z = 0."""
        return bool(np.all(self.vertices[:, 1] == 0.0))

    def segments(self) -> list[tuple[np.ndarray, np.ndarray]]:
        """The straight pieces as (start, end) vertex pairs."""
        return [(self.vertices[k], self.vertices[k + 1]) for k in range(len(self.slopes))]

    def closest(self, c: np.ndarray) -> Closest:
        """The ground point nearest to c = (x, z), the outward normal there and the signed distance.

        The distance is negative when c is below the ground.
        """
        cx, cz = float(c[0]), float(c[1])
        best = (math.inf, 0, 0.0, 0.0, False)  # gap, segment, point x, point z, clipped
        last = len(self._lengths) - 1
        for k, ((x0, z0), (dx, dz), length) in enumerate(self._pieces):
            along = (cx - x0) * dx + (cz - z0) * dz
            clipped = along
            if k > 0 and clipped < 0.0:
                clipped = 0.0
            if k < last and clipped > length:
                clipped = length
            px, pz = x0 + clipped * dx, z0 + clipped * dz
            gap = math.hypot(cx - px, cz - pz)
            if gap < best[0]:
                best = (gap, k, px, pz, clipped != along)
        gap, k, px, pz, at_vertex = best
        dx, dz = self._pieces[k][1]
        side = (cx - px) * -dz + (cz - pz) * dx
        if at_vertex and gap > 1e-12 and side > 0.0:
            normal = np.array([(cx - px) / gap, (cz - pz) / gap])
        else:
            normal, at_vertex = np.array([-dz, dx]), False
        distance = gap if side >= 0.0 else -abs(side)
        return Closest(np.array([px, pz]), normal, distance, at_vertex)


@dataclass(frozen=True)
class Friction:
    """Ground friction as a function of the distance s along the ground (Section 4.2).

    mu(s) = mean + amplitude sin(2 pi s / wavelength + phase); amplitude 0
    is a constant coefficient.
    """

    mean: float
    amplitude: float = 0.0
    wavelength: float = 2.0
    phase: float = 0.0

    def __post_init__(self) -> None:
        _check("friction mean", self.mean, positive=False)
        _check("friction amplitude", self.amplitude, positive=False)
        _check("friction wavelength", self.wavelength)
        if not math.isfinite(self.phase):
            raise TerrainError(f"friction phase must be finite, got {self.phase!r}")
        if self.amplitude > self.mean:
            raise TerrainError(
                f"friction amplitude {self.amplitude!r} exceeds the mean {self.mean!r}: mu would go negative"
            )

    def __call__(self, s: float) -> float:
        """mu at ground coordinate s (m)."""
        if self.amplitude == 0.0:
            return self.mean
        return self.mean + self.amplitude * math.sin(2.0 * math.pi * s / self.wavelength + self.phase)

    def on(self, terrain: Terrain) -> FrictionAlong:
        """mu as a function of the ground x (m) on ``terrain``."""
        return FrictionAlong(self, terrain)


@dataclass(frozen=True, eq=False)
class FrictionAlong:
    """A :class:`Friction` laid along a terrain: mu(x) = friction(terrain.arc_length(x)), x the ground x in m.

    What :meth:`Friction.on` returns; a simulator can read its parameters
    (the compiled reference simulator evaluates it in C).
    """

    friction: Friction
    terrain: Terrain

    def __call__(self, x: float) -> float:
        """mu at ground x (m)."""
        if self.friction.amplitude == 0.0:
            return self.friction.mean
        return self.friction(self.terrain.arc_length(x))
