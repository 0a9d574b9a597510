"""The part of U's rate from its friction parameter (controller.rate) and its place in the tick."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from biped_slide.config import load_config
from biped_slide.controller import BalanceController
from biped_slide.controller.rate import ParameterRate
from biped_slide.errors import BipedSlideError

DT = 1e-3


def test_time_constant_zero_is_the_papers_rate() -> None:
    r = ParameterRate(DT)
    for k in range(100):
        assert r.update(0.3 * k, 1.0, 0.0) == 0.0
    assert not r.state.has_prev  # no history is kept either


@pytest.mark.parametrize("T", [0.005, 0.01, 0.03])
def test_a_friction_ramp_gives_its_rate_and_q_motion_gives_none(T: float) -> None:
    """U(q(t), mu(t)) = y (sin(w t) + mu(t)) with mu(t) = mu_0 + m t: J_U qdot = y w cos(w t) is the q part;
    the filter's output settles on the friction part y m (a ramp's rate passes two first-order stages
    unchanged), and the q part leaves only the trapezoid rule's error, O(dt^2)."""
    y, w, m = 0.5, 7.0, 1.3
    r = ParameterRate(DT)
    out = []
    for k in range(int(20 * T / DT) + 200):
        t = k * DT
        out.append(r.update(y * (math.sin(w * t) + 0.15 + m * t), y * w * math.cos(w * t), T))
    assert out[-1] == pytest.approx(y * m, abs=y * w**3 * DT**2)
    # the q part alone: no rate from the parameters
    r.reset()
    peak = max(abs(r.update(y * math.sin(w * k * DT), y * w * math.cos(w * k * DT), T)) for k in range(3000))
    assert peak < y * w**3 * DT**2


def test_the_step_response_is_two_first_order_stages() -> None:
    """A jump of U by h in one tick (mu* jumping at a change of slope) gives the impulse response of two
    stages of T: r(t) = (h / T^2) t exp(-t / T) in continuous time, peak h / (e T) at t = T, area h."""
    T, h = 0.01, 0.1
    r = ParameterRate(DT)
    r.update(0.0, 0.0, T)
    out = np.array([r.update(h, 0.0, T) for _ in range(400)])
    assert out.sum() * DT == pytest.approx(h, rel=1e-3)
    assert out.max() == pytest.approx(h / (math.e * T), rel=0.06)
    assert int(np.argmax(out)) * DT == pytest.approx(T, abs=2 * DT)


@pytest.mark.parametrize("T", [0.005, 0.01, 0.02])
def test_white_noise_on_U_is_attenuated_as_designed(T: float) -> None:
    """White noise of std sigma on U (the friction estimate's noise) leaves r with std sigma sqrt(dt / (4 T^3))
    (the two stages' derivative of white noise of density sigma^2 dt)."""
    sigma = 1e-3
    rng = np.random.default_rng(3)
    r = ParameterRate(DT)
    out = np.array([r.update(sigma * rng.standard_normal(), 0.0, T) for _ in range(60000)])
    assert out[5000:].std() == pytest.approx(sigma * math.sqrt(DT / (4 * T**3)), rel=0.1)


def test_flight_restarts_it_and_garbage_leaves_it() -> None:
    r = ParameterRate(DT)
    for k in range(50):
        r.update(0.01 * k, 0.0, 0.01)
    settled = r.value
    assert settled > 0.0
    assert r.update(math.inf, 0.0, 0.01) == settled  # a non-finite difference is skipped
    # in flight: r = 0 and U's history starts again, so the jump across the flight is not a rate
    assert r.update(7.0, 0.0, 0.01, restart=True) == 0.0
    assert r.update(7.0, 0.0, 0.01) == 0.0
    assert r.update(9.0, 0.0, 0.01) > 0.0
    r.reset()
    assert r.value == 0.0 and not r.state.has_prev


def test_bad_period_is_refused() -> None:
    with pytest.raises(ValueError, match="dt"):
        ParameterRate(0.0)


def test_config_key_validated_and_the_departure_sets_it() -> None:
    assert load_config(departures=False).sliding.parameter_rate_time_constant == 0.0
    assert load_config().sliding.parameter_rate_time_constant == 0.01
    assert load_config().standing.parameter_rate_time_constant == 0.0
    with pytest.raises(BipedSlideError, match=r"sliding\.parameter_rate_time_constant"):
        load_config(overrides={"sliding.parameter_rate_time_constant": -0.01})


@pytest.mark.parametrize("backend", ["python", "c"])
def test_the_tick_damps_U_s_whole_rate(backend: str) -> None:
    """A state held fixed while the friction estimate rises: U changes through mu* alone. With the time
    constant 0 the record's U_dot is J_U qdot, the same every tick (the paper's); with 10 ms it settles on
    U's actual rate, (U_n - U_{n-1}) / dt, the change that mu* makes."""
    q = np.array([0.0, 0.02, 0.05, 1.1, -1.57])
    v = np.array([4.0, 0.0, 0.0, 0.0, 0.0])
    runs = {}
    for T in (0.0, 0.01):
        config = load_config(overrides={"sliding.parameter_rate_time_constant": T})
        ctrl = BalanceController(config=dataclasses.replace(config, backend=backend))
        recs = []
        for k in range(150):  # F_x / F_y: mu* rising at 1 / s
            _, rec = ctrl.step(q, v, np.array([-(0.15 + k * DT) * 260.0, 260.0]), k * DT)
            assert rec.mode == "sliding" and rec.qp_ok
            recs.append(rec)
        runs[T] = recs
    paper, ours = runs[0.0], runs[0.01]
    assert paper[-1].U_dot == paper[-2].U_dot  # J_U qdot: the state does not move
    actual = (ours[-1].U - ours[-2].U) / DT
    assert abs(actual) > 0.3  # y_com (about 0.5 m) times 1 / s
    assert abs(paper[-1].U_dot - actual) > 0.3
    assert ours[-1].U_dot == pytest.approx(actual, rel=1e-3)
