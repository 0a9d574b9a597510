"""The planned stop: the shift time (``stopping.plan_shift``) and the capture rate re-planned every tick
(``stopping.capture``) against the pendulum they are derived for, the PD's rate.

:func:`~biped_slide.controller.stopping.shift_time` is checked by integrating
the two laws it rests on, not by its closed form: the centroidal angular
momentum of a sliding robot changes at -F_y U_sl, and a point-foot
pendulum stands once the foot stops only if its capture point is on the foot.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from biped_slide.config import load_config
from biped_slide.controller.ctick import tick_support
from biped_slide.controller.pd import saturated_pd, saturated_rate
from biped_slide.controller.stopping import capture_error, capture_rate, planned_duration, plans_capture, shift_time
from biped_slide.model import BipedModel

G = 9.81
M = 26.9
Y = 0.464  # the release posture's CoM height over the foot, m
RATE = 1.0 / (1.0 + 1.5 * 1.5)  # Table 3's K_U: Kp1 / (1 + Kd1 k_c)


def _state_at_stop(mu: float, T: float, dt: float = 1e-5) -> tuple[float, float]:
    """(x, H) at the foot's stop after a shift at RATE for T from sliding balance: dL_c/dt = -F_y U_sl integrated."""
    x, L = -mu * Y, 0.0
    for _ in range(round(T / dt)):
        L += -M * G * (x + mu * Y) * dt  # F_y = m g, U_sl = x + mu* y
        x += RATE * dt
    return x, L - M * Y * RATE  # H about the contact: L_c plus the CoM's motion relative to the foot


def _pendulum_after(x: float, H: float, t_end: float = 1.5, dt: float = 1e-5) -> np.ndarray:
    """The foot stopped: a pendulum of height Y on it, dH/dt = -m g x, x' = -H / (m Y); x over t_end."""
    xs = []
    for _ in range(round(t_end / dt)):
        H += -M * G * x * dt
        x += -H / (M * Y) * dt
        xs.append(x)
    return np.array(xs)


@pytest.mark.parametrize("mu", [0.3, 0.42, 0.48])
def test_the_planned_shift_puts_the_capture_point_on_the_foot(mu: float) -> None:
    T = shift_time(mu, Y, G, RATE)
    assert T > 0.0
    x, H = _state_at_stop(mu, T)
    omega = math.sqrt(G / Y)
    assert x - H / (M * Y * omega) == pytest.approx(0.0, abs=1e-4)  # the capture point, m from the foot
    # the pendulum released there comes to the foot; a shorter shift falls back, a longer one forward
    assert abs(_pendulum_after(x, H)[-1]) < 0.01
    assert _pendulum_after(*_state_at_stop(mu, 0.8 * T))[-1] < -0.05
    assert _pendulum_after(*_state_at_stop(mu, 1.2 * T))[-1] > 0.05


def test_no_shift_is_planned_when_the_shift_itself_captures_the_stop() -> None:
    omega = math.sqrt(G / Y)
    mu_limit = RATE / (omega * Y)  # omega |mu*| y = c
    assert shift_time(0.99 * mu_limit, Y, G, RATE) == 0.0
    assert shift_time(1.01 * mu_limit, Y, G, RATE) > 0.0
    assert shift_time(-0.42, Y, G, RATE) == shift_time(0.42, Y, G, RATE)  # a backward slide: the same
    assert shift_time(0.42, 0.0, G, RATE) == 0.0 and shift_time(math.nan, Y, G, RATE) == 0.0


def test_the_phase_begins_so_that_the_foot_stops_after_the_planned_shift() -> None:
    """The CoM slows at |mu*| g; the foot, at v_com - c once the shift runs, stops when v_com = c."""
    params = dataclasses.replace(load_config().stopping, plan_shift=True)
    mu = 0.42
    D = planned_duration(params, mu, Y, G, RATE)
    v_com = mu * G * D  # the speed at which the phase begins (the foot and CoM together)
    t, dt = 0.0, 1e-5
    while v_com - RATE > 0.0:  # the foot's speed
        v_com -= mu * G * dt
        t += dt
    assert t == pytest.approx(shift_time(mu, Y, G, RATE), abs=1e-4)
    # never shorter than the shipped phase, and the shipped phase without the plan
    assert planned_duration(params, 0.15, Y, G, RATE) == params.duration
    assert planned_duration(dataclasses.replace(params, plan_shift=False), mu, Y, G, RATE) == params.duration


def _settled_rate(pd) -> float:
    xdot = 0.0
    for _ in range(20000):  # the task follows its rate reference (first order, 1 ms), the error saturated
        xdot_ref, _ = saturated_pd(1.0, 0.0, xdot, pd)
        xdot += 0.01 * (xdot_ref - xdot)
    return xdot


def _slide_to_stop(x: float, L: float, v: float, mu: float, c: float, dt: float = 1e-5) -> tuple[float, float]:
    """(x, H) when the foot stops: the CoM decelerating at mu g, moving at c relative to the foot, which stops at v = c.

    The two laws of :func:`capture_error`, integrated: dL_c/dt = -F_y (x + mu y) with F_y = m g, x' = c.
    """
    while v > c:
        L += -M * G * (x + mu * Y) * dt
        x += c * dt
        v -= mu * G * dt
    return x, L - M * Y * c


@pytest.mark.parametrize(
    ("x", "L", "v", "mu", "c"),
    [(-0.07, 0.0, 0.8, 0.15, 0.2), (-0.2, 1.5, 2.0, 0.42, 0.5), (0.0, -1.0, 0.5, 0.3, 0.1), (-0.1, 0.0, 0.3, 0.2, 0.4)],
)
def test_the_capture_error_is_the_integrated_slide(x: float, L: float, v: float, mu: float, c: float) -> None:
    xs, H = _slide_to_stop(x, L, v, mu, c)
    omega = math.sqrt(G / Y)
    assert capture_error(c, x, L, v, mu, Y, M, G) == pytest.approx(xs - H / (M * Y * omega), abs=1e-4)


@pytest.mark.parametrize(
    ("v", "mu", "lead"), [(0.8, 0.15, 0.0), (1.2, 0.3, 0.0), (0.9, 0.42, 0.03), (2.0, 0.25, -0.02)]
)
def test_the_capture_rate_brings_the_pendulum_to_rest_over_the_foot(v: float, mu: float, lead: float) -> None:
    """From sliding balance (or off it by ``lead``), the planned rate stops the pendulum over the foot;
    a slower shift falls back, a faster one forward."""
    params = load_config().stopping
    x = -mu * Y + lead
    c = capture_rate(params, x, 0.0, v, mu, Y, M, G)
    assert 0.0 < c < min(v, params.capture_max_rate)
    assert capture_error(c, x, 0.0, v, mu, Y, M, G) == pytest.approx(0.0, abs=1e-9)
    assert abs(_pendulum_after(*_slide_to_stop(x, 0.0, v, mu, c))[-1]) < 0.01
    assert _pendulum_after(*_slide_to_stop(x, 0.0, v, mu, 0.8 * c))[-1] < -0.02
    assert _pendulum_after(*_slide_to_stop(x, 0.0, v, mu, 1.2 * c))[-1] > 0.02


def test_the_capture_rate_mirrors_a_backward_slide_and_knows_its_bounds() -> None:
    params = load_config().stopping
    forward = capture_rate(params, -0.05, 0.3, 0.7, 0.15, Y, M, G)
    assert capture_rate(params, 0.05, -0.3, -0.7, -0.15, Y, M, G) == pytest.approx(-forward, rel=1e-12)
    assert capture_rate(params, 0.1, 0.0, 0.7, 0.15, Y, M, G) == 0.0  # the CoM ahead already falls forward
    # too late to capture: the slide ends before any rate up to the bound can bring the CoM over
    assert capture_rate(params, -0.2, 0.0, 0.2, 0.42, Y, M, G) == pytest.approx(0.2)
    slow = dataclasses.replace(params, capture_max_rate=0.1)
    assert capture_rate(slow, -0.2, 0.0, 2.0, 0.42, Y, M, G) == pytest.approx(0.1)
    for mu, v in ((0.0, 1.0), (-0.15, 1.0), (0.15, 0.0), (math.nan, 1.0)):  # nothing decelerates the slide
        assert math.isnan(capture_rate(params, -0.05, 0.0, v, mu, Y, M, G))


def test_capture_is_on_by_default_for_the_papers_standing_equation_only() -> None:
    config = load_config()
    assert config.stopping.capture and plans_capture(config)
    researcher = dataclasses.replace(config, standing=dataclasses.replace(config.standing, equation="mine.py:E"))
    assert not plans_capture(researcher)
    off = dataclasses.replace(config, stopping=dataclasses.replace(config.stopping, enabled=False))
    assert not plans_capture(off)


def test_the_saturated_rate_is_the_fixed_point_of_the_pd() -> None:
    pd = load_config().standing.pd_U
    assert saturated_rate(pd) == pytest.approx(RATE)
    assert _settled_rate(pd) == pytest.approx(saturated_rate(pd), rel=1e-6)
    fast = dataclasses.replace(pd, kp1=3.0, kd1=1.0, kc=1.0)  # k_c Xdot saturates first: Kp1 - Kd1
    assert saturated_rate(fast) == pytest.approx(2.0)
    assert _settled_rate(fast) == pytest.approx(saturated_rate(fast), rel=1e-6)


def test_plan_shift_is_on_by_default_and_in_the_c_tick() -> None:
    config = load_config()
    assert config.stopping.plan_shift is True
    off = dataclasses.replace(config, stopping=dataclasses.replace(config.stopping, plan_shift=False))
    assert tick_support(BipedModel(), config) == "" and tick_support(BipedModel(), off) == ""


@pytest.mark.slow
def test_a_stop_at_mu_042_on_flat_ground_stands_with_the_plan_and_falls_without() -> None:
    """The envelope's failure: flat ground, mu 0.42, released at 4 m/s (reference engine); the C tick agrees."""
    from biped_slide.scenario import load_scenario, run_scenario

    base = {"terrain.kind": "flat", "friction.mean": 0.42, "release.speed": 4.0, "scenario.duration": 5.3}
    off = {"controller.stopping.plan_shift": False, "controller.stopping.capture": False}
    without = run_scenario(load_scenario("trapezoid", overrides={**base, **off}), "reference")
    assert without.log.fall_reason is not None
    runs = {}
    for backend in ("python", "c"):
        scenario = load_scenario("trapezoid", overrides={**base, "controller.backend": backend})
        runs[backend] = run_scenario(scenario, "reference")
    run = runs["python"]
    torso = np.degrees(run.log.theta)
    assert run.log.fall_reason is None, run.log.fall_reason
    assert run.log.records[-1].mode == "standing"
    assert abs(torso[-1]) < 5.0
    assert np.max(np.abs(torso)) < 70.0
    c = runs["c"].log.records
    assert [r.mode for r in c] == [r.mode for r in run.log.records]
    # the ticks' 1e-13 differences, grown over 5 s of closed loop (the capture rate's bisection among them)
    assert max(np.max(np.abs(np.subtract(a.tau, b.tau))) for a, b in zip(c, run.log.records, strict=True)) <= 1e-8
