"""The controller beyond the paper's set-ups: the ground's slope, the stick test, a slide that turns, torso integral."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from biped_slide.config import load_config
from biped_slide.controller import Mode
from biped_slide.controller.friction import ModeSwitch
from biped_slide.controller.ground import GroundEstimate
from biped_slide.controller.preview import SlopePreview
from biped_slide.controller.stopping import ReversalBlend, should_prepare_stop
from biped_slide.controller.torso import equilibrium_offset, torso_integral


def _coulomb_force(slope: float, mu: float, direction: float, normal: float = 250.0) -> tuple[float, float]:
    """[F_x, F_y] of a foot sliding in ``direction`` on a slope (rad): N n - s mu N t (an independent model)."""
    t = np.array([math.cos(slope), math.sin(slope)])
    n = np.array([-math.sin(slope), math.cos(slope)])
    f = normal * n - direction * mu * normal * t
    return float(f[0]), float(f[1])


@pytest.mark.parametrize("slope_deg", [-12.0, -5.0, 0.0, 4.0, 10.0, 13.0])
@pytest.mark.parametrize("direction", [1.0, -1.0])
def test_slope_and_friction_from_the_foot_motion_and_the_force(slope_deg: float, direction: float) -> None:
    """A foot sliding along a slope: the estimate recovers the slope and the ground's mu from mu* = -F_x / F_y."""
    cfg = load_config().ground
    ground = GroundEstimate(cfg, 1e-3)
    slope, mu = math.radians(slope_deg), 0.12
    fx, fy = _coulomb_force(slope, mu, direction)
    mu_star = -fx / fy
    assert mu_star == pytest.approx(math.tan(slope + direction * math.atan(mu)))  # Eq. (14)
    speed = 1.5
    for _ in range(1500):
        ground.update(direction * speed * math.cos(slope), direction * speed * math.sin(slope), mu_star, True)
    assert ground.slope == pytest.approx(slope, abs=1e-9)
    assert ground.mu == pytest.approx(mu, abs=1e-9)
    assert ground.can_stick == (mu >= cfg.stick_margin * math.tan(abs(slope)))
    fx_after, fy_after = _coulomb_force(slope, mu, -direction)
    assert ground.mu_star_after(direction) == pytest.approx(-fx_after / fy_after)


def test_slope_estimate_holds_while_slow_or_airborne() -> None:
    ground = GroundEstimate(load_config().ground, 1e-3)
    for _ in range(300):
        ground.update(1.0 * math.cos(0.1), 1.0 * math.sin(0.1), math.tan(0.1 + math.atan(0.3)), True)
    slope, mu = ground.slope, ground.mu
    ground.update(0.01, -0.5 * 0.01, 0.9, True)  # slower than slope_speed
    ground.update(3.0, 2.0, 0.0, False)  # off the ground
    ground.update(float("nan"), 0.0, 0.1, True)
    assert (ground.slope, ground.mu) == (slope, mu)
    ground.reset()
    assert ground.slope == 0.0 and ground.can_stick  # unknown ground: a stop is taken as a stop


def test_no_standing_where_the_foot_cannot_stay() -> None:
    params = load_config().switch
    switch = ModeSwitch(params, Mode.SLIDING)
    for k in range(50):
        assert not switch.update(0.0, k * 1e-3, prepare=False, can_stick=False)
    assert switch.mode is Mode.SLIDING
    stuck = [switch.update(0.0, (50 + k) * 1e-3, prepare=False, can_stick=False) for k in range(300)]
    assert sum(stuck) == 1 and switch.mode is Mode.STANDING  # it stayed stopped: the ground held it after all
    assert 1e-3 * (50 + stuck.index(True)) == pytest.approx(params.stuck_time, abs=1.5e-3)
    switch.reset(Mode.SLIDING)
    switch.reset(Mode.STOPPING)
    assert switch.update(0.05, 0.0, prepare=False, can_stick=False) and switch.mode is Mode.SLIDING
    switch.reset(Mode.SLIDING)
    changed = [switch.update(0.0, k * 1e-3, prepare=False, can_stick=True) for k in range(50)]
    assert any(changed) and switch.mode is Mode.STANDING


def test_stopping_is_predicted_only_while_the_slide_slows_down() -> None:
    p = load_config().stopping
    assert should_prepare_stop(p, 0.5, 2.0)  # 0.25 s to the stop
    assert not should_prepare_stop(p, 0.5, -0.7)  # the foot speeds up (a slope steeper than its friction)
    assert not should_prepare_stop(p, 5.0, 1.0)


def test_torso_integral_removes_a_constant_equilibrium_bias() -> None:
    """A first-order model of standing: the torso drifts at a rate set by the equilibrium error."""
    params = load_config().standing.torso
    bias = 0.0045  # m, the contact point of a 2 cm foot on 13 degrees
    dt = 1e-3
    theta, integral = 0.0, 0.0
    assert params.integral_hold_time > 0.0  # a departure, on by default
    for _ in range(int(20.0 / dt)):
        offset = equilibrium_offset(theta, 0.0, 1.0, params, integral)
        thetadot = -2.0 * (offset - bias)  # rad/s per m of net offset: drifts until the offset cancels the bias
        theta += dt * thetadot
        integral = torso_integral(integral, theta, 1.0, params, dt, thetadot)
    assert abs(theta) < math.radians(0.5)
    assert abs(integral) <= params.integral_max
    paper = load_config(overrides={"standing.torso.integral_rate": 0.0}).standing.torso
    theta = 0.0
    for _ in range(int(20.0 / dt)):
        theta -= dt * 2.0 * (equilibrium_offset(theta, 0.0, 1.0, paper) - bias)
    assert abs(theta) > math.radians(5.0)  # the paper's law alone: a bias beyond beta_theta is never held


def test_the_torso_integral_holds_while_the_torso_returns() -> None:
    params = load_config().standing.torso
    assert params.integral_hold_time == 1.0
    assert torso_integral(0.002, 0.1, 1.0, params, 1e-3, -0.5) == 0.002  # returning towards theta_ref: held
    moving_away = torso_integral(0.002, 0.1, 1.0, params, 1e-3, 0.5)
    assert moving_away != 0.002 and torso_integral(0.002, 0.1, 1.0, params, 1e-3, 0.0) == moving_away
    assert torso_integral(0.002, 0.1, 1.0, params, 1e-3, -0.05) == moving_away  # a slow return: 2 s away
    windup = dataclasses.replace(params, integral_hold_time=0.0)
    assert torso_integral(0.002, 0.1, 1.0, windup, 1e-3, -0.5) == moving_away


def test_torso_integral_is_bounded_and_gated() -> None:
    params = load_config().standing.torso
    integral = 0.0
    for _ in range(100000):
        integral = torso_integral(integral, -1.0, 1.0, params, 1e-3)
    assert integral == pytest.approx(math.copysign(params.integral_max, integral))
    assert torso_integral(0.003, -1.0, 0.0, params, 1e-3) == 0.003  # beta_E beta_U = 0: frozen


def test_reversal_blend_turns_the_friction_parameter_smoothly() -> None:
    """Up a slope too steep to stop on: mu_eq goes from mu*_before to mu*_after without a jump."""
    p = load_config().stopping
    blend = ReversalBlend(p)
    mu_before, mu_after = 0.28, 0.075
    dt, v, a = 1e-3, 2.0, -0.28 * 9.81  # 0.73 s from the reversal, more than reversal_duration
    seen, t = [], 0.0
    while t < 3.0:
        mu_est = mu_before if v > 0.0 else mu_after
        accel = a if v > 0.0 else -0.075 * 9.81
        mu_eq = blend.update(t, v, v, accel, mu_est, mu_after, can_stick=False)
        seen.append(mu_est if mu_eq is None else mu_eq)
        v += accel * dt
        t += dt
    seen = np.array(seen)
    assert seen[0] == mu_before and seen[-1] == mu_after
    assert np.max(np.abs(np.diff(seen))) < 0.01 * (mu_before - mu_after)  # no step at the reversal
    assert np.all(np.diff(seen) <= 1e-15)  # monotone
    assert not blend.active
    stick = ReversalBlend(p)
    assert stick.update(0.0, 0.1, 0.1, -2.0, 0.2, 0.1, can_stick=True) is None  # a stop, not a reversal


def _preview_blend(preview, kink_x: float, mu_before: float, mu_after: float, v: float, dt: float = 1e-3):
    """Slide the foot at ``v`` across ``kink_x``; mu* jumps from mu_before to mu_after there.  The parameters seen."""
    seen, x, t = [], kink_x - 2.0 * math.copysign(1.0, v), 0.0
    while abs(x - kink_x) < 2.5:
        mu_est = mu_before if (kink_x - x) * v > 0.0 else mu_after
        got = preview.update(t, x, v, mu_est, 0.15)
        seen.append(mu_est if got is None else got)
        x += v * dt
        t += dt
    return np.array(seen)


@pytest.mark.parametrize("direction", [1.0, -1.0])
def test_slope_preview_turns_the_friction_parameter_around_the_kink(direction: float) -> None:
    """A slope change of the map ahead: mu_eq goes from mu*_before to mu*_after with no step, half-way at the
    kink, over D on each side; the prediction of mu*_after is the Coulomb force's on the slope beyond."""
    gamma = math.radians(10.0)
    mu = 0.15
    # uphill beyond the kink in the direction of motion: the angle after in +x, or before when moving in -x
    kink = (1.0, 0.0, gamma) if direction > 0 else (1.0, -gamma, 0.0)
    slope_beyond = gamma if direction > 0 else -gamma
    fx, fy = _coulomb_force(slope_beyond, mu, direction)
    mu_after = -fx / fy  # independent: the force of a foot sliding there
    fx0, fy0 = _coulomb_force(0.0, mu, direction)
    mu_before = -fx0 / fy0
    D, v = 0.2, 2.0 * direction
    preview = SlopePreview(D, [kink])
    seen = _preview_blend(preview, 1.0, mu_before, mu_after, v)
    assert seen[0] == mu_before and seen[-1] == mu_after
    steps = np.abs(np.diff(seen))
    assert np.max(steps) < 0.01 * abs(mu_after - mu_before)  # no step at the kink
    changing = np.flatnonzero(steps > 1e-12)
    assert (changing[-1] - changing[0] + 1) * 1e-3 == pytest.approx(2.0 * D, abs=3e-3)  # D on each side
    middle = (changing[0] + changing[-1]) // 2
    assert seen[middle] == pytest.approx(0.5 * (mu_before + mu_after), abs=0.01 * abs(mu_after - mu_before))
    assert not preview.active


def test_slope_preview_needs_a_map_a_speed_and_a_known_friction() -> None:
    """No map, a stopped foot, an unknown friction, a kink behind or far ahead: no preview (None)."""
    assert SlopePreview(0.2).update(0.0, 0.9, 2.0, 0.15, 0.15) is None
    preview = SlopePreview(0.2, [(1.0, 0.0, 0.1)])
    assert preview.update(0.0, 0.9, 0.0, 0.15, 0.15) is None  # not moving
    assert preview.update(0.0, 0.9, 2.0, 0.15, math.inf) is None  # friction not yet estimated
    assert preview.update(0.0, 0.9, -2.0, 0.15, 0.15) is None  # moving away from it
    assert preview.update(0.0, 0.0, 2.0, 0.15, 0.15) is None  # 0.5 s away, D = 0.2 s
    assert SlopePreview(0.0, [(1.0, 0.0, 0.1)]).update(0.0, 0.9, 2.0, 0.15, 0.15) is None  # off
    convex = SlopePreview(0.2, [(1.0, 0.1, 0.0), (2.0, 0.0, -0.1)])  # the top of an uphill, a downhill's edge
    assert convex.update(0.0, 0.9, 2.0, 0.4, 0.15) is None and convex.update(0.0, 1.9, 2.0, 0.15, 0.15) is None
    assert convex.update(0.0, 1.1, -2.0, -0.1, 0.15) is None  # the same edge crossed downhill the other way
    with pytest.raises(ValueError, match=r"-0\.1"):
        SlopePreview(-0.1)
    with pytest.raises(ValueError, match="inf"):
        SlopePreview(0.2, [(math.inf, 0.0, 0.1)])
