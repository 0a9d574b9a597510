"""When a released robot stops: its CoM as a point mass sliding under Coulomb friction along the ground.

The model (a physical law, not a fit): the robot's centre of mass moves like
a point mass on the ground profile of :class:`~biped_slide.sim.terrain.Terrain`,
pressed onto it by gravity alone (normal force m g cos(alpha)), with the
kinetic friction mu(s) of :class:`~biped_slide.sim.terrain.Friction` opposing
its motion.  Along the arc length s, with alpha the ground angle (positive
uphill),

    d(v^2/2)/ds = -g (mu(s) cos(alpha) + sin(alpha))      moving forward (v > 0),
    d(v^2/2)/ds = -g (sin(alpha) - mu(s) cos(alpha))      moving back (v < 0),

that is dv/dt = -g (sin(alpha) + mu(s) cos(alpha) sign(v)).  When v reaches 0
the mass stays at rest where friction can hold it, |tan(alpha)| <= mu(s) (the
static coefficient taken equal to the kinetic one); on a steeper slope it
slides back down, under the second law, until it stops for good.  The
speed is continuous over the profile's kinks (no flight over a convex kink,
no impact at a concave one), the centripetal part of the normal force is
left out, and the controller's own motion of the CoM relative to the foot is
not modelled: the prediction is the slide's time scale, what a sweep needs
to know how long to run (``docs/sweeps.md``).

Integration: with constant friction the motion on each straight piece is
uniformly accelerated, and the integrator steps from event to event (a kink,
a stop) exactly; with a sinusoidal mu(s) it takes classical Runge-Kutta
steps of at most ``dt`` between the same events.  A slide that has not
ended by ``cap_s`` (mu = 0 on flat ground never stops) is reported as capped.

:func:`mu_star_jump` reads off the same slide how far the sliding balance
line jumps at the first slope change it reaches, and :func:`stop_margin_deg`
how much of the friction angle is left where it stops: the two quantities
the envelope's failures follow (``docs/controller.md``).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from biped_slide.controller.ground import sliding_mu_star
from biped_slide.scenario import Scenario, robot_model
from biped_slide.sim.terrain import Friction, Terrain, TerrainError

#: Default horizon of the prediction, s: a slide still going then is reported as capped.
CAP_S = 30.0


@dataclass(frozen=True)
class StopPrediction:
    """The predicted end of a slide.

    Attributes
    ----------
    t_stop_s : float
        Time from release until the CoM is at rest for good, s (``cap_s`` if capped).
    s_stop_m : float
        Where it stops, along the ground from the release point, m.
    x_stop_m : float
        The same point's horizontal coordinate, m.
    slid_back : bool
        True if it moved backwards at some time (stopped on a slope too steep for friction).
    capped : bool
        True if it was still moving at ``cap_s``.
    s_max_m : float
        The farthest point forward it reached, along the ground, m (at least 0, the release point).
    """

    t_stop_s: float
    s_stop_m: float
    x_stop_m: float
    slid_back: bool
    capped: bool
    s_max_m: float


class _Profile:
    """The ground as pieces of constant angle over the arc length (the end pieces continue to infinity)."""

    def __init__(self, terrain: Terrain) -> None:
        xs = terrain.vertices[:, 0]
        self.s_vertex = np.array([terrain.arc_length(float(x)) for x in xs])
        self.x_vertex = xs
        self.sin = [math.sin(math.atan(k)) for k in terrain.slopes]
        self.cos = [math.cos(math.atan(k)) for k in terrain.slopes]
        self.n = len(terrain.slopes)

    def piece(self, s: float) -> int:
        k = int(np.searchsorted(self.s_vertex, s, side="right")) - 1
        return min(max(k, 0), self.n - 1)

    def bounds(self, k: int) -> tuple[float, float]:
        lo = -math.inf if k == 0 else float(self.s_vertex[k])
        hi = math.inf if k == self.n - 1 else float(self.s_vertex[k + 1])
        return lo, hi

    def x(self, s: float, k: int) -> float:
        return float(self.x_vertex[k] + (s - self.s_vertex[k]) * self.cos[k])


def _first_root(s: float, v: float, a: float, target: float) -> float:
    """The smallest tau > 0 with s + v tau + a tau^2 / 2 = target (inf if none)."""
    d = target - s
    if a == 0.0:
        return d / v if v != 0.0 and d / v > 0.0 else math.inf
    disc = v * v + 2.0 * a * d
    if disc < 0.0:
        return math.inf
    r = math.sqrt(disc)
    roots = [(-v - r) / a, (-v + r) / a]
    positive = [t for t in roots if t > 0.0]
    return min(positive) if positive else math.inf


def predict_stop(
    terrain: Terrain,
    friction: Friction,
    speed: float,
    gravity: float = 9.81,
    cap_s: float = CAP_S,
    dt: float = 1e-3,
) -> StopPrediction:
    """The time a point mass released at x = 0 with forward ``speed`` needs to come to rest for good.

    Parameters
    ----------
    terrain : Terrain
        The ground profile.
    friction : Friction
        mu(s) along the ground.
    speed : float
        Release speed along the ground, m/s (>= 0).
    gravity : float
        g, m/s^2 (the robot model's).
    cap_s : float
        The horizon, s.
    dt : float
        Largest integration step with a varying mu(s), s.
    """
    for name, value in (("speed", speed), ("gravity", gravity), ("cap_s", cap_s), ("dt", dt)):
        if not math.isfinite(value) or value < 0.0 or (name != "speed" and value == 0.0):
            raise TerrainError(f"stop prediction: {name} must be {'>= 0' if name == 'speed' else '> 0'}, got {value!r}")
    g = float(gravity)
    profile = _Profile(terrain)
    s, v, t = 0.0, float(speed), 0.0
    k = profile.piece(s)
    slid_back = False
    s_max = 0.0
    max_step = dt if friction.amplitude > 0.0 else math.inf

    def accel(s_: float, direction: float) -> float:
        return -g * (profile.sin[k] + friction(s_) * profile.cos[k] * direction)

    while True:
        if v == 0.0:
            mu = friction(s)
            if mu * profile.cos[k] >= abs(profile.sin[k]):  # friction holds it: at rest for good
                return StopPrediction(t, s, profile.x(s, k), slid_back, False, s_max)
            direction = -math.copysign(1.0, profile.sin[k])  # slides down the slope
            slid_back = slid_back or direction < 0.0
        else:
            direction = math.copysign(1.0, v)
        if t >= cap_s:
            return StopPrediction(cap_s, s, profile.x(s, k), slid_back, True, s_max)
        a0 = accel(s, direction)
        lo, hi = profile.bounds(k)
        tau_stop = -v / a0 if v != 0.0 and v * a0 < 0.0 else math.inf
        tau_edge = _first_root(s, v, a0, hi if direction > 0.0 else lo)
        tau = min(max_step, tau_stop, tau_edge, cap_s - t)
        event = "stop" if tau == tau_stop else "edge" if tau == tau_edge else "step"
        # classical Runge-Kutta on (s, v) with this piece's angle and the direction fixed over the step
        k1s, k1v = v, a0
        k2s, k2v = v + 0.5 * tau * k1v, accel(s + 0.5 * tau * k1s, direction)
        k3s, k3v = v + 0.5 * tau * k2v, accel(s + 0.5 * tau * k2s, direction)
        k4s, k4v = v + tau * k3v, accel(s + tau * k3s, direction)
        s_new = s + tau / 6.0 * (k1s + 2.0 * k2s + 2.0 * k3s + k4s)
        v_new = v + tau / 6.0 * (k1v + 2.0 * k2v + 2.0 * k3v + k4v)
        t += tau
        if event == "stop" or v_new * direction <= 0.0:
            s, v = s_new, 0.0
        elif event == "edge":
            s, v = (hi, v_new) if direction > 0.0 else (lo, v_new)
            k += 1 if direction > 0.0 else -1
        else:
            s, v = s_new, v_new
            k_here = profile.piece(s)
            if k_here != k:  # a varying mu moved it just past an edge the constant-acceleration guess missed
                k = k_here
        s_max = max(s_max, s)


def mu_star_jump(terrain: Terrain, friction: Friction, prediction: StopPrediction) -> float:
    """The jump of mu* at the first slope change the slide reaches: how far the sliding balance line jumps.

    A foot sliding forward over ground of angle alpha with kinetic friction
    mu reads mu* = -F_x / F_y = tan(alpha + atan mu) (Eq. 15 on a slope;
    ``biped_slide.controller.ground``), and sliding balance (Eq. 11) holds the
    CoM at x_com = -mu* y_com. Where the slope changes from alpha_0 to
    alpha_1, mu* jumps by

        tan(alpha_1 + atan mu) - tan(alpha_0 + atan mu),

    mu taken where the slope changes, and the balance line by that times
    y_com: positive at the foot of an uphill (Section 4.1: 0.338 - 0.15 on
    10 degrees at mu 0.15), negative over a convex edge, where the foot lands
    on the steeper ground after a flight. A sweep of the envelope fails
    mostly beyond a jump of 0.1 (``docs/controller.md``).

    Parameters
    ----------
    terrain, friction : Terrain, Friction
        The ground and mu(s) along it.
    prediction : StopPrediction
        The slide's :func:`predict_stop`: the slope change counts as reached
        when the slide's farthest point (``s_max_m``) is at or beyond it.

    Returns
    -------
    float
        The jump (dimensionless), 0.0 on ground without a slope change ahead
        of the release point or when the slide stops before the first one.
    """
    for x, before, after in terrain.kinks:
        s_kink = terrain.arc_length(x)
        if s_kink <= 0.0:  # behind the release point
            continue
        if prediction.s_max_m < s_kink:
            return 0.0
        mu = friction(s_kink)
        return sliding_mu_star(after, mu, 1.0) - sliding_mu_star(before, mu, 1.0)
    return 0.0


def stop_margin_deg(terrain: Terrain, friction: Friction, prediction: StopPrediction) -> float:
    """The friction angle left where the slide is predicted to stop: atan(mu) - |alpha| there, degrees.

    A point foot stands on ground of angle alpha only while its contact force
    lies within the friction cone about the ground's normal, within atan(mu)
    of it; held up by gravity, the force is vertical, alpha from the normal.
    So the robot standing still where the slide ends has atan(mu) - |alpha|
    of the force's angle to balance with: all of atan(mu) on flat ground,
    next to nothing on a slope whose friction barely holds it.  The point
    mass of :func:`predict_stop` stops for good only where |tan(alpha)| <= mu
    (static friction taken as the kinetic), so the margin is not negative,
    except where a capped prediction (``capped``) leaves it still sliding.
    The envelope's failures concentrate where it is small
    (``docs/controller.md``, "Where the envelope's edge is").

    Parameters
    ----------
    terrain, friction : Terrain, Friction
        The ground and mu(s) along it.
    prediction : StopPrediction
        The slide's :func:`predict_stop`: where it stops (``x_stop_m``, ``s_stop_m``).

    Returns
    -------
    float
        The margin, degrees.
    """
    alpha = terrain.slope_angle(prediction.x_stop_m)
    return math.degrees(math.atan(friction(prediction.s_stop_m)) - abs(alpha))


def predict_scenario_stop(scenario: Scenario, cap_s: float = CAP_S) -> StopPrediction:
    """:func:`predict_stop` for a scenario: its terrain, friction, ``release.speed`` and the robot's gravity.

    A standing scenario (``scenario.initial_mode = "standing"``) is released
    at its ``release.speed`` too; at rest it is predicted to stop at once.
    """
    model = robot_model(scenario)
    return predict_stop(scenario.terrain(), scenario.friction(), scenario["release.speed"], model.gravity, cap_s)
