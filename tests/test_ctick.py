"""The whole tick in C (biped_slide.controller.ctick): each stage against its Python twin, the C API, the backend."""

from __future__ import annotations

import ctypes
import dataclasses
import math
import subprocess
from pathlib import Path

import numpy as np
import pytest

from biped_slide.config import load_config
from biped_slide.controller import BalanceController, Mode
from biped_slide.controller.ctick import (
    CompiledTick,
    check_tick,
    generate_tick,
    load_tick,
    tick_sources,
)
from biped_slide.controller.formulation import Constraint
from biped_slide.controller.friction import FrictionEstimator, ModeSwitch
from biped_slide.controller.ground import GroundEstimate
from biped_slide.controller.pd import saturated_pd, saturated_rate
from biped_slide.controller.preview import MAP_MAX, SlopePreview
from biped_slide.controller.rate import ParameterRate, stage_gain
from biped_slide.controller.stopping import (
    ReversalBlend,
    capture_rate,
    paced_target,
    planned_duration,
    shift_time,
    should_prepare_stop,
    time_to_stop,
)
from biped_slide.controller.torso import (
    equilibrium_offset,
    torso_angle_error,
    torso_integral,
    torso_recovery_coefficient,
)
from biped_slide.errors import BipedSlideError
from biped_slide.model import BipedModel
from biped_slide.scenario import load_scenario, run_scenario
from tests import tick_example

REPO = Path(__file__).resolve().parents[1]
D = ctypes.c_double
P = ctypes.POINTER


class _Torso(ctypes.Structure):
    _fields_ = [(k, D) for k in ("rho_E", "delta_rho_E", "rho_U", "delta_rho_U", "delta_theta", "delta_thetadot",
                                 "beta_theta", "beta_thetadot", "theta_ref", "integral_rate",
                                 "integral_max", "integral_hold_time")]  # fmt: skip


class _PD(ctypes.Structure):
    _fields_ = [(k, D) for k in ("kp1", "delta_x", "kd1", "kc", "kp2", "delta_xdot")]


class _Friction(ctypes.Structure):
    _fields_ = [(k, D) for k in ("mu_0", "mu_abs_max", "friction_margin", "fy_min", "alpha", "slid_mu")]


class _Switch(ctypes.Structure):
    _fields_ = [(k, D) for k in ("stop_speed", "stop_time", "slip_speed", "stuck_time")]


class _Stopping(ctypes.Structure):
    _fields_ = [("enabled", ctypes.c_int), ("pace_shift", ctypes.c_int), ("plan_shift", ctypes.c_int),
                ("capture", ctypes.c_int), ("duration", D), ("pace_speed", D), ("exit_duration", D),
                ("reversal_duration", D), ("plan_rate", D), ("capture_max_rate", D),
                ("capture_max_accel", D)]  # fmt: skip


class _Ground(ctypes.Structure):
    _fields_ = [(k, D) for k in ("slope_speed", "stick_margin", "alpha", "preview_duration")]


class _Map(ctypes.Structure):
    _fields_ = [("n", ctypes.c_int), ("x", D * MAP_MAX), ("before", D * MAP_MAX), ("after", D * MAP_MAX)]


class _Preview(ctypes.Structure):
    _fields_ = [("ahead", ctypes.c_int), ("direction", D), ("mu_last", D), ("t_cross", D), ("mu_before", D)]


class _Reversal(ctypes.Structure):
    _fields_ = [(k, D) for k in ("direction", "t_reversal", "mu_before", "mu_before_last")]


class _ParameterRate(ctypes.Structure):
    _fields_ = [(k, D) for k in ("U_prev", "U_dot_prev", "stage1", "value")]


def _struct(cls, params, **extra):
    return cls(*(extra[name] if name in extra else getattr(params, name) for name, _ in cls._fields_))


@pytest.fixture(scope="module")
def config():
    return load_config()


@pytest.fixture(scope="module")
def tick_lib(model: BipedModel, config) -> ctypes.CDLL:
    path, _ = load_tick(model, config)
    lib = ctypes.CDLL(str(path))
    lib.bs_friction_update.restype = D
    lib.bs_friction_update.argtypes = [P(_Friction), P(D), P(ctypes.c_int), D, D]
    lib.bs_mode_switch.argtypes = [P(_Switch), P(ctypes.c_int), P(D), D, D, ctypes.c_int, ctypes.c_int]
    lib.bs_time_to_stop.restype = D
    lib.bs_time_to_stop.argtypes = [D, D]
    lib.bs_shift_time.restype = D
    lib.bs_shift_time.argtypes = [D, D, D, D]
    lib.bs_planned_duration.restype = D
    lib.bs_planned_duration.argtypes = [P(_Stopping), D, D, D]
    lib.bs_capture_rate.argtypes = [P(_Stopping), D, D, D, D, D, D, D]
    lib.bs_capture_rate.restype = D
    lib.bs_should_prepare_stop.argtypes = [P(_Stopping), D, D, ctypes.c_int, D, D]
    lib.bs_paced_target.restype = D
    lib.bs_paced_target.argtypes = [P(_Stopping), D, D, D, D, D, D, D]
    lib.bs_torso_coefficient.argtypes = [P(_Torso), D, D, P(D), P(D)]
    lib.bs_equilibrium_offset.restype = D
    lib.bs_equilibrium_offset.argtypes = [P(_Torso), D, D, D, D]
    lib.bs_torso_angle_error.restype = D
    lib.bs_torso_angle_error.argtypes = [P(_Torso), D]
    lib.bs_torso_integral.restype = D
    lib.bs_torso_integral.argtypes = [P(_Torso), D, D, D, D, D]
    lib.bs_ground_update.argtypes = [P(_Ground), P(D), P(D), D, D, D, ctypes.c_int]
    lib.bs_ground_can_stick.argtypes = [P(_Ground), D, D]
    lib.bs_ground_mu_star_after.restype = D
    lib.bs_ground_mu_star_after.argtypes = [D, D, D]
    lib.bs_reversal_reset.argtypes = [P(_Reversal)]
    lib.bs_reversal_update.argtypes = [P(_Stopping), P(_Reversal), D, D, D, D, D, D, ctypes.c_int, P(D)]
    lib.bs_preview_reset.argtypes = [P(_Preview)]
    lib.bs_preview_update.argtypes = [P(_Map), D, P(_Preview), D, D, D, D, D, P(D)]
    lib.bs_parameter_rate_reset.argtypes = [P(_ParameterRate)]
    lib.bs_parameter_rate_update.restype = D
    lib.bs_parameter_rate_update.argtypes = [P(_ParameterRate), D, D, D, D, ctypes.c_int]
    lib.bs_saturated_pd.argtypes = [P(_PD), D, D, D, P(D), P(D)]
    lib.bs_fallback_torque.argtypes = [P(D), P(D), P(D)]
    return lib


def _specials(rng: np.random.Generator, n: int, scale: float) -> np.ndarray:
    """Random numbers with zeros, infinities and NaNs among them (the stages' edge cases)."""
    x = rng.normal(0.0, scale, n)
    k = rng.integers(0, n, n // 10)
    x[k] = rng.choice([0.0, math.inf, -math.inf, math.nan], len(k))
    return x


def _same(a: float, b: float) -> bool:
    return (math.isnan(a) and math.isnan(b)) or a == b


# --------------------------------------------------------------- stage twins
def test_friction_update_is_the_python_twin(tick_lib, model, config) -> None:
    rng = np.random.default_rng(1)
    for time_constant in (0.005, 0.0):
        params = dataclasses.replace(config.friction, time_constant=time_constant)
        py = FrictionEstimator(params, model.total_mass, model.gravity, 1e-3)
        c = _Friction(params.mu_0, params.mu_abs_max, params.friction_margin, py.fy_min, py.alpha, params.slid_mu)
        mu, valid = D(py.mu), ctypes.c_int(0)
        fx, fy = _specials(rng, 400, 60.0), rng.normal(50.0, 60.0, 400)
        for a, b in zip(fx, fy, strict=True):
            want = py.update(a, b)
            got = tick_lib.bs_friction_update(ctypes.byref(c), ctypes.byref(mu), ctypes.byref(valid), a, b)
            assert got == want and mu.value == py.mu and bool(valid.value) == py.valid


def test_mode_switch_is_the_python_twin(tick_lib, config) -> None:
    rng = np.random.default_rng(2)
    variants = (config.switch, dataclasses.replace(config.switch, stop_time=0.002, stuck_time=0.006),
                dataclasses.replace(config.switch, stop_time=0.003, stuck_time=0.0))  # fmt: skip
    for p, start in ((p, start) for p in variants for start in Mode):
        c = _struct(_Switch, p)
        py = ModeSwitch(p, start)
        mode, slow = ctypes.c_int(list(Mode).index(start)), D(math.nan)
        t = 0.0
        for _ in range(600):
            t += 1e-3
            speed = float(rng.choice([0.0, 0.01, 0.05, 0.15, -0.3, math.nan]))
            prepare = bool(rng.integers(0, 2))
            can_stick = bool(rng.random() < 0.7)
            want = py.update(speed, t, prepare, can_stick)
            got = tick_lib.bs_mode_switch(ctypes.byref(c), ctypes.byref(mode), ctypes.byref(slow), speed, t, prepare,
                                          can_stick)  # fmt: skip
            assert bool(got) == want and list(Mode)[mode.value] is py.mode


def test_stopping_is_the_python_twin(tick_lib, config) -> None:
    rng = np.random.default_rng(3)
    rate = saturated_rate(config.standing.pd_U)  # the stopping phase runs the standing PD
    for enabled in (True, False):
        for pace_shift in (True, False):
            for plan_shift in (True, False):
                p = dataclasses.replace(config.stopping, enabled=enabled, pace_shift=pace_shift, plan_shift=plan_shift)
                c = _struct(_Stopping, p, plan_rate=rate)
                for _ in range(300):
                    foot, decel, com, mu, y, u_ref = _specials(rng, 6, 1.0)
                    decel = abs(decel) if rng.random() < 0.8 else decel
                    y = abs(y) if rng.random() < 0.8 else y
                    stopping = bool(rng.integers(0, 2))
                    g = 9.81 if rng.random() < 0.9 else float(_specials(rng, 1, 10.0)[0])
                    assert _same(tick_lib.bs_time_to_stop(foot, decel), time_to_stop(foot, decel))
                    assert _same(tick_lib.bs_shift_time(mu, y, g, rate), shift_time(mu, y, g, rate))
                    d = planned_duration(p, mu, y, g, rate)
                    assert _same(tick_lib.bs_planned_duration(c, mu, y, g), d)
                    assert bool(tick_lib.bs_should_prepare_stop(c, foot, decel, stopping, com, d)) == (
                        should_prepare_stop(p, foot, decel, stopping, com, d)
                    )
                    assert _same(tick_lib.bs_paced_target(c, u_ref, mu, y, com, foot, decel, d),
                                 paced_target(p, u_ref, mu, y, com, foot, decel, d))  # fmt: skip


def test_capture_rate_is_the_python_twin(tick_lib, config) -> None:
    """capture_rate on random slides (both directions, settled and not, non-finite inputs)."""
    rng = np.random.default_rng(8)
    for max_rate in (config.stopping.capture_max_rate, 0.2):
        p = dataclasses.replace(config.stopping, capture_max_rate=max_rate)
        c = _struct(_Stopping, p, plan_rate=saturated_rate(config.standing.pd_U), capture=1)
        for _ in range(500):
            x, Lc, v = _specials(rng, 3, 1.0) * (0.1, 2.0, 2.0)
            mu = float(rng.uniform(-0.5, 0.5)) if rng.random() < 0.9 else float(_specials(rng, 1, 0.3)[0])
            y = float(rng.uniform(0.3, 0.6)) if rng.random() < 0.95 else float(_specials(rng, 1, 0.5)[0])
            want = capture_rate(p, x, Lc, v, mu, y, 26.9, 9.81)
            assert _same(tick_lib.bs_capture_rate(c, x, Lc, v, mu, y, 26.9, 9.81), want)


def test_torso_and_pd_are_the_python_twins(tick_lib, config) -> None:
    rng = np.random.default_rng(4)
    for mode_params in (config.sliding, config.standing):
        torso, pd = _struct(_Torso, mode_params.torso), _struct(_PD, mode_params.pd_U)
        for _ in range(300):
            E, err, theta, thetadot, coef, x_ref, x, xd = _specials(rng, 8, 0.5)
            be, bu = D(), D()
            tick_lib.bs_torso_coefficient(torso, E, err, be, bu)
            want = torso_recovery_coefficient(E, err, mode_params.torso)
            assert _same(be.value, want[0]) and _same(bu.value, want[1])
            integral = float(rng.normal(0.0, 0.01))
            assert _same(tick_lib.bs_equilibrium_offset(torso, theta, thetadot, coef, integral),
                         equilibrium_offset(theta, thetadot, coef, mode_params.torso, integral))  # fmt: skip
            r, rr = D(), D()
            tick_lib.bs_saturated_pd(pd, x_ref, x, xd, r, rr)
            want = saturated_pd(x_ref, x, xd, mode_params.pd_U)
            assert _same(r.value, want[0]) and _same(rr.value, want[1])


def test_torso_integral_is_the_python_twin(tick_lib, config) -> None:
    """torso_integral and torso_angle_error, with the paper's law (rate 0), the shipped departures' standing
    integral, and a tight bound that the integral reaches."""
    rng = np.random.default_rng(6)
    standing = config.standing.torso
    assert standing.integral_rate > 0.0  # the departures are on by default
    tight = dataclasses.replace(standing, integral_rate=0.5, integral_max=1e-3)
    for params in (
        config.sliding.torso,
        standing,
        tight,
        dataclasses.replace(tight, integral_hold_time=0.0 if tight.integral_hold_time else 1.0),
    ):
        c = _struct(_Torso, params)
        integral_py = integral_c = 0.0
        for _ in range(400):
            theta, coef = _specials(rng, 2, 0.3)
            coef = abs(coef) if rng.random() < 0.9 else coef
            assert _same(tick_lib.bs_torso_angle_error(c, theta), torso_angle_error(theta, params))
            thetadot = float(_specials(rng, 1, 1.0)[0])
            integral_py = torso_integral(integral_py, theta, coef, params, 1e-3, thetadot)
            integral_c = tick_lib.bs_torso_integral(c, integral_c, theta, coef, 1e-3, thetadot)
            assert _same(integral_c, integral_py)
            if not math.isfinite(integral_py):
                integral_py = integral_c = 0.0
    assert abs(integral_py) > 0.0


def test_ground_estimate_is_the_python_twin(tick_lib, config) -> None:
    """GroundEstimate.update, can_stick and mu_star_after on random foot velocities (slides up and down
    slopes, slow and stopped feet, flights, non-finite mu*), for a filtered and an unfiltered estimate."""
    rng = np.random.default_rng(7)
    for time_constant in (config.ground.time_constant, 0.0):
        params = dataclasses.replace(config.ground, time_constant=time_constant)
        py = GroundEstimate(params, 1e-3)
        c = _Ground(params.slope_speed, params.stick_margin, py.alpha)
        slope, mu = D(py.slope), D(py.mu)
        gamma = 0.0
        for k in range(1500):
            if k % 100 == 0:
                gamma = float(rng.uniform(-0.3, 0.3))  # a new slope
            speed = float(rng.choice([0.0, 0.1, 0.25, 1.0, -0.5, -3.0]))
            vx, vy = speed * math.cos(gamma), speed * math.sin(gamma) + float(rng.normal(0.0, 0.01))
            if rng.random() < 0.05:
                vx = 0.0 if rng.random() < 0.5 else math.nan
            mu_star = float(rng.normal(0.15, 0.2)) if rng.random() < 0.95 else float(rng.choice([math.nan, math.inf]))
            contact = bool(rng.random() < 0.9)
            py.update(vx, vy, mu_star, contact)
            tick_lib.bs_ground_update(c, slope, mu, vx, vy, mu_star, contact)
            assert _same(slope.value, py.slope) and _same(mu.value, py.mu), k
            assert bool(tick_lib.bs_ground_can_stick(c, slope, mu)) == py.can_stick
            for direction in (1.0, -2.0, 0.0, -0.0):
                assert _same(tick_lib.bs_ground_mu_star_after(slope, mu, direction), py.mu_star_after(direction))
        py.reset()
        assert math.isinf(py.mu) and py.can_stick and py.mu_star_after(1.0) == math.tan(0.0)


def test_slope_preview_is_the_python_twin(tick_lib) -> None:
    """SlopePreview.update on slides across the kinks of random maps, both ways, turning back, stopping, with
    the friction unknown for a while, and on random inputs; its state after every tick too."""
    rng = np.random.default_rng(11)
    result = D()
    n_previewed = 0
    for run in range(40):
        n = int(rng.integers(0, 6))
        xs = np.sort(rng.choice(np.linspace(-3.0, 3.0, 61), n, replace=False))
        kinks = [(float(x), float(rng.uniform(-0.3, 0.3)), float(rng.uniform(-0.3, 0.3))) for x in xs]
        D_ = float(rng.choice([0.0, 0.1, 0.25]))
        py = SlopePreview(D_, kinks)
        cmap = _Map(n, (D * MAP_MAX)(*[k[0] for k in kinks]), (D * MAP_MAX)(*[k[1] for k in kinks]),
                    (D * MAP_MAX)(*[k[2] for k in kinks]))  # fmt: skip
        state = _Preview()
        tick_lib.bs_preview_reset(state)
        x, v, a = float(rng.uniform(-3.0, 3.0)), float(rng.uniform(-4.0, 4.0)), float(rng.uniform(-3.0, 3.0))
        noisy = run % 5 == 4
        for k in range(1500):
            t = 1e-3 * k
            mu_est = float(rng.normal(0.2, 0.1))
            mu_kin = math.inf if k < 100 and run % 3 == 0 else float(rng.uniform(-0.05, 0.3))
            if noisy:
                x, v = _specials(rng, 2, 2.0)
            want = py.update(t, x, v, mu_est, mu_kin)
            got = tick_lib.bs_preview_update(cmap, D_, state, t, x, v, mu_est, mu_kin, result)
            assert (want is not None) == bool(got), (run, k)
            if want is not None:
                assert _same(result.value, want), (run, k)
                n_previewed += 1
            ahead = -1 if py._ahead is None else py._ahead
            t_cross = math.nan if py.t_cross is None else py.t_cross
            same_state = (state.ahead, state.direction, state.mu_last, state.mu_before) == (
                ahead, py._direction, py._mu_last, py._mu_before)  # fmt: skip
            assert same_state and _same(state.t_cross, t_cross), (run, k)
            if not noisy:
                x += v * 1e-3
                v += a * 1e-3
    assert n_previewed > 2000


def test_the_ground_map_is_checked_and_kept_by_a_reset(model, config) -> None:
    """bs_tick_set_ground_map refuses what SlopePreview.set_map refuses; the controller names the bad kink."""
    ctrl = BalanceController(model, dataclasses.replace(
        config, ground=dataclasses.replace(config.ground, preview_duration=0.2)), backend="c")  # fmt: skip
    lib, state = ctrl._ctick.lib, ctrl._ctick.state
    x, b, a = (D * 3)(0.0, 1.0, 2.0), (D * 3)(0.0, 0.1, 0.0), (D * 3)(0.1, 0.0, -0.1)
    assert tick_lib_call(lib, state, 3, x, b, a) == 0
    assert tick_lib_call(lib, state, 3, (D * 3)(0.0, 1.0, 1.0), b, a) == -1  # two at one x
    assert tick_lib_call(lib, state, 3, (D * 3)(0.0, math.nan, 2.0), b, a) == -1
    assert tick_lib_call(lib, state, 3, x, (D * 3)(0.0, 2.0, 0.0), a) == -1  # beyond 90 degrees
    assert tick_lib_call(lib, state, MAP_MAX + 1, x, b, a) == -1
    with pytest.raises(BipedSlideError, match=r"1\.0 m"):
        ctrl.set_ground_map([(1.0, 0.0, 0.1), (1.0, 0.1, 0.0)])
    with pytest.raises(BipedSlideError, match="at most"):
        ctrl.set_ground_map([(float(k), 0.0, 0.1 * (k % 2)) for k in range(MAP_MAX + 1)])
    ctrl.set_ground_map([(2.0, 0.2, 0.0), (1.0, 0.0, 0.2)])  # sorted on the way in
    assert ctrl.preview.kinks == ((1.0, 0.0, 0.2), (2.0, 0.2, 0.0))
    ctrl.reset()
    assert ctrl.preview.kinks == ((1.0, 0.0, 0.2), (2.0, 0.2, 0.0))


def tick_lib_call(lib, state, n: int, x, before, after) -> int:
    """bs_tick_set_ground_map through ctypes."""
    lib.bs_tick_set_ground_map.argtypes = [ctypes.c_void_p, ctypes.c_int, ctypes.c_void_p, ctypes.c_void_p,
                                           ctypes.c_void_p]  # fmt: skip
    lib.bs_tick_set_ground_map.restype = ctypes.c_int
    return lib.bs_tick_set_ground_map(state, n, x, before, after)


def test_reversal_blend_is_the_python_twin(tick_lib, config) -> None:
    """ReversalBlend.update on slides that slow down, turn and speed up the other way (the foot and the CoM
    turning a few ticks apart), on slides that stop where the foot can stay, and on random inputs; its state
    after every tick too."""
    rng = np.random.default_rng(8)
    p = config.stopping
    c = _struct(_Stopping, p, plan_rate=saturated_rate(config.standing.pd_U))
    py, state = ReversalBlend(p), _Reversal()
    tick_lib.bs_reversal_reset(state)
    blended = D()
    n_blended = 0
    for run in range(60):
        v0 = float(rng.uniform(0.2, 2.0)) * (1.0 if run % 2 else -1.0)
        a = -math.copysign(float(rng.uniform(0.5, 3.0)), v0)  # against the motion
        lag = float(rng.uniform(-0.02, 0.02))
        stick_after = float(rng.uniform(0.0, 3.0)) if run % 3 == 0 else math.inf
        noisy = run % 5 == 4
        for k in range(1500):
            t = 1e-3 * k
            com = v0 + a * t
            foot = v0 + a * (t + lag)
            mu_est, mu_after = float(rng.normal(0.2, 0.05)), float(rng.normal(-0.1, 0.05))
            can_stick = t > stick_after
            if noisy:
                com, foot = _specials(rng, 2, 1.0)
                can_stick = bool(rng.random() < 0.3)
            want = py.update(t, com, foot, -mu_est * 9.81, mu_est, mu_after, can_stick)
            got = tick_lib.bs_reversal_update(c, state, t, com, foot, -mu_est * 9.81, mu_est, mu_after, can_stick,
                                              blended)  # fmt: skip
            assert (want is not None) == bool(got), (run, k)
            if want is not None:
                assert _same(blended.value, want), (run, k)
                n_blended += 1
            t_rev = math.nan if py.t_reversal is None else py.t_reversal
            assert (state.direction, state.mu_before, state.mu_before_last) == (
                py.direction,
                py.mu_before,
                py._mu_before_last,
            ) and _same(state.t_reversal, t_rev), (run, k)
        py.reset()
        tick_lib.bs_reversal_reset(state)
    assert n_blended > 1000  # the blend ran, before and after reversals


def test_parameter_rate_is_the_python_twin(tick_lib) -> None:
    """ParameterRate.update on smooth signals, jumps, flight restarts and random inputs with infinities and NaNs;
    its state after every tick too."""
    rng = np.random.default_rng(11)
    py, state = ParameterRate(1e-3), _ParameterRate()
    tick_lib.bs_parameter_rate_reset(state)
    for run in range(20):
        T = float(rng.uniform(0.002, 0.05))
        alpha = stage_gain(T, 1e-3)
        for k in range(500):
            U, U_dot = 0.3 * math.sin(0.01 * k * (run + 1)) + (0.1 if k > 250 else 0.0), float(rng.normal(0.0, 1.0))
            if run % 4 == 3:
                U, U_dot = _specials(rng, 2, 1.0)
            restart = bool(rng.random() < 0.1)
            want = py.update(U, U_dot, T, restart)
            got = tick_lib.bs_parameter_rate_update(state, alpha, 1e-3, U, U_dot, restart)
            assert _same(got, want), (run, k)
            assert _same(state.U_prev, py._U_prev) and _same(state.U_dot_prev, py._U_dot_prev), (run, k)
            assert _same(state.stage1, py._stage1) and _same(state.value, py.value), (run, k)
        py.reset()
        tick_lib.bs_parameter_rate_reset(state)


def test_fallback_torque_is_the_clip(tick_lib, model) -> None:
    n = model.actuation_matrix().shape[1]
    rng = np.random.default_rng(5)
    tau_max = np.full(n, 150.0)
    out = np.zeros(n)
    for _ in range(50):
        last = rng.normal(0.0, 200.0, n)
        tick_lib.bs_fallback_torque(*(a.ctypes.data_as(P(D)) for a in (last, tau_max, out)))
        np.testing.assert_array_equal(out, np.clip(last, -tau_max, tau_max))


# --------------------------------------------------------------------- C API
@pytest.fixture(scope="module")
def tick(model, config) -> CompiledTick:
    path, _ = load_tick(model, config)
    return CompiledTick(path, model.nq, model.actuation_matrix().shape[1], len(model.posture_joints))


def _recorded():
    inputs = np.loadtxt(tick_example.DATA / "tick_log_input.csv", delimiter=",", skiprows=1)
    mode, mu = (tick_example.DATA / "tick_log_start.txt").read_text().split()
    return inputs, Mode(mode), float(mu)


def _step_args(row: np.ndarray, nq: int) -> tuple:
    """(q, v, force, t) of a recorded row [t, q, v, fx, fy], as views of the row (no copy)."""
    return row[1 : 1 + nq], row[1 + nq : 1 + 2 * nq], row[1 + 2 * nq :], row[0]


def _replay(tick: CompiledTick, inputs: np.ndarray, mode: Mode, mu: float) -> tuple[np.ndarray, list[int]]:
    nq = tick.nq
    tick.reset(mode, mu)
    taus, codes = [], []
    for row in inputs:
        tick.q[:], tick.v[:], tick.force[:], _ = _step_args(row, nq)
        codes.append(tick.step(row[0]))
        taus.append(tick.tau.copy())
    return np.array(taus), codes


def test_reset_makes_the_tick_deterministic(tick) -> None:
    inputs, mode, mu = _recorded()
    first, codes = _replay(tick, inputs, mode, mu)
    again, codes_again = _replay(tick, inputs, mode, mu)
    np.testing.assert_array_equal(first, again)
    assert codes == codes_again and set(codes) == {0, 1}  # the recorded log holds a non-finite state
    assert np.isfinite(first).all()


def test_non_finite_inputs_give_the_last_good_torque_and_change_nothing(tick, model) -> None:
    inputs, mode, mu = _recorded()
    nq = model.nq
    clean = inputs[:80].copy()
    clean[:, 1:] = np.where(np.isfinite(clean[:, 1:]), clean[:, 1:], clean[0, 1:])  # no bad sample
    want, _ = _replay(tick, clean, mode, mu)
    for column, value in ((1, math.nan), (1 + nq, math.inf), (0, math.nan)):
        bad = np.insert(clean, 50, clean[49], axis=0)
        bad[50, column] = value
        got, codes = _replay(tick, bad, mode, mu)
        assert codes[50] == 1 and codes.count(1) == 1
        np.testing.assert_array_equal(got[50], want[49])  # the last good torque (within the limits)
        np.testing.assert_array_equal(np.delete(got, 50, axis=0), want)  # nothing else changed
    # a lost force sample is held, as the Python controller does
    held = clean.copy()
    held[60, -2:] = math.nan
    ctrl = BalanceController(model, backend="python")
    ctrl.reset(mode, mu)
    got, codes = _replay(tick, held, mode, mu)
    for k, row in enumerate(held):
        tau, rec = ctrl.step(*_step_args(row, nq))
        assert rec.force_held == (k == 60)
        assert np.max(np.abs(got[k] - tau)) <= 1e-9


def test_c_api_null_arguments_and_bad_mode(tick) -> None:
    lib = tick.lib
    tau = np.ones(tick.n_act)
    lib.bs_tick_step.argtypes = [ctypes.c_void_p] * 4 + [D] + [ctypes.c_void_p] * 2
    assert lib.bs_tick_step(tick.state, None, None, None, 0.0, tau.ctypes.data, None) == -1
    np.testing.assert_array_equal(tau, 0.0)
    assert lib.bs_tick_reset(tick.state, 7, 0.1) == -1
    assert lib.bs_tick_reset(None, 0, 0.1) == -1
    lib.bs_qp_status_name.restype = ctypes.c_char_p
    assert lib.bs_qp_status_name(0) == b"HOT_START" and lib.bs_qp_status_name(99) == b"?"


NO_ALLOC_HARNESS = r"""
#include <stdio.h>
#include <stdlib.h>
#include "bs_tick.h"
static long n_alloc = 0;
void *__real_malloc(size_t n);
void *__real_calloc(size_t n, size_t m);
void *__real_realloc(void *p, size_t n);
void *__wrap_malloc(size_t n) { ++n_alloc; return __real_malloc(n); }
void *__wrap_calloc(size_t n, size_t m) { ++n_alloc; return __real_calloc(n, m); }
void *__wrap_realloc(void *p, size_t n) { ++n_alloc; return __real_realloc(p, n); }
int main(void)
{
    double q[BS_NQ] = {0}, v[BS_NQ] = {0}, f[2] = {-15.0, 500.0}, tau[BS_NACT];
    bs_tick_record r;
    long before, k;
    bs_tick *s = bs_tick_create();
    if (!s) return 3;
    before = n_alloc;
    q[BS_NBASE + 1] = -0.3;
    for (k = 0; k < 2000; ++k) {
        q[BS_NBASE] = 0.01 * (double)(k % 17);
        f[1] = k % 100 == 0 ? 0.0 / 0.0 : 500.0;
        bs_tick_step(s, q, v, f, 1e-3 * (double)k, tau, &r);
    }
    bs_tick_reset(s, BS_STANDING, 0.15);
    for (k = 0; k < 200; ++k) bs_tick_step(s, q, v, f, 1e-3 * (double)k, tau, &r);
    printf("%ld %ld\n", before, n_alloc - before);
    bs_tick_destroy(s);
    return 0;
}
"""


@pytest.mark.slow  # compiles the whole tick (about 10 s)
def test_step_never_allocates(tmp_path: Path, model, config) -> None:
    """Every malloc, calloc and realloc of the tick's objects is counted (the linker's --wrap): none in step."""
    generate_tick(tmp_path, model, config, compile=False)
    (tmp_path / "harness.c").write_text(NO_ALLOC_HARNESS)
    wrap = "-Wl,--wrap=malloc,--wrap=calloc,--wrap=realloc"
    sources = ["harness.c", "bs_tick.c", "bs_qp.c", "bs_kkt.c", "bs_tick_model.c", "biped_slide_terms.c"]
    subprocess.run(["cc", "-O1", wrap, "-o", "harness", *sources, "-lm"], cwd=tmp_path, check=True)
    out = subprocess.run([str(tmp_path / "harness")], capture_output=True, text=True, check=True).stdout.split()
    assert out == ["1", "0"], out  # one allocation (create), none in 2200 steps and a reset


# --------------------------------------------------------------- the backend
def test_backend_choice_and_errors(model) -> None:
    with pytest.raises(BipedSlideError, match=r"backend must be one of \['auto', 'c', 'python'\], got 'fortran'"):
        BalanceController(model, backend="fortran")
    with pytest.raises(BipedSlideError, match=r"controller\.backend must be one of"):
        load_config(overrides={"controller.backend": "gpu"})
    assert BalanceController(model).backend == "c"
    assert BalanceController(model, config=load_config(overrides={"controller.backend": "python"})).backend == "python"
    with pytest.raises(BipedSlideError, match="the C backend is unavailable: the explicit-force form"):
        BalanceController(model, explicit_force=True, backend="c")
    auto = BalanceController(model, explicit_force=True)
    assert auto.backend == "python" and "explicit-force" in auto.backend_reason
    with pytest.raises(BipedSlideError, match="stage marks"):
        BalanceController(model, backend="c").step(np.zeros(5), np.zeros(5), np.zeros(2), 0.0, marks=[])


class _Opaque(Constraint):
    """A constraint that only NumPy can fill (it calls a NumPy routine on the state)."""

    name = "opaque"
    equality = False

    def size(self, layout) -> int:
        return 1

    def fill(self, ctx, layout, A, lo, hi) -> None:
        A[0, layout.tau] = np.sign(np.asarray(ctx.q, dtype=float)[2]) + 1.0
        lo[0], hi[0] = -np.inf, 1e6


def test_untraceable_constraint_refuses_the_c_backend(model) -> None:
    with pytest.warns(RuntimeWarning, match="cannot be compiled"):
        auto = BalanceController(model, extra_constraints=[_Opaque()])
    assert auto.backend == "python" and "QP assembly is not compiled" in auto.backend_reason
    with pytest.raises(BipedSlideError, match=r"C backend is unavailable: the QP assembly is not compiled"):
        with pytest.warns(RuntimeWarning):
            BalanceController(model, extra_constraints=[_Opaque()], backend="c")


def test_untraceable_configured_constraint_is_named_in_the_refusal(model) -> None:
    """A researcher's ``module:Class`` in ``sliding.constraints`` that only NumPy can fill: 'auto' runs the
    Python tick and says which entry, 'c' refuses naming it; the shipped torso task beside it is not blamed."""
    torso = {"class": "biped_slide.controller.tasks:TorsoTask", "parameters": {"kp": 100.0, "kd": 30.0, "weight": 1.0}}
    opaque = {"class": "tests.test_ctick:_Opaque", "parameters": {}}
    config = load_config(overrides={"sliding.constraints": [torso, opaque]})
    with pytest.warns(RuntimeWarning, match="cannot be compiled"):
        auto = BalanceController(model, config)
    assert auto.backend == "python"
    assert auto.backend_reason.startswith(
        "the QP assembly is not compiled: sliding.constraints[1] ('tests.test_ctick:_Opaque') cannot be traced"
    ), auto.backend_reason
    with pytest.raises(BipedSlideError, match=r"C backend is unavailable: .*sliding\.constraints\[1\] "
                                              r"\('tests\.test_ctick:_Opaque'\)"):  # fmt: skip
        with pytest.warns(RuntimeWarning):
            BalanceController(model, config, backend="c")


def test_weighted_tasks_given_as_objects_are_in_the_c_tick(model) -> None:
    """A torso task of other gains given to the controller as an object (every mode, so the standing and
    stopping QPs get a variable cost too) is traced into the C tick: the same H, g and torques as Python."""
    from biped_slide.controller.tasks import TorsoTask

    inputs, mode, mu = _recorded()
    nq = model.nq
    extra = [TorsoTask(kp=50.0, kd=10.0, weight=2.0)]
    py = BalanceController(model, backend="python", extra_constraints=extra)
    c = BalanceController(model, backend="c", extra_constraints=extra)
    assert all(f.cost_blocks for f in c.formulations.values())
    for ctrl in (py, c):
        ctrl.reset(mode, mu)
    seen = set()
    for row in inputs:
        args = _step_args(row, nq)
        tau_p, _ = py.step(*args)
        tau_c, rec_c = c.step(*args)
        assert np.max(np.abs(tau_c - tau_p)) <= 1e-9
        if rec_c.qp_ok:
            seen.add(rec_c.mode)
            np.testing.assert_allclose(c.last_problem.H, py.last_problem.H, rtol=0, atol=1e-9)
            np.testing.assert_allclose(c.last_problem.g, py.last_problem.g, rtol=0, atol=1e-9)
    assert seen == {"sliding", "stopping", "standing"}
    plain = BalanceController(model, backend="c")
    assert plain._ctick.path != c._ctick.path  # another library: the task is in its QP


def _records_agree(a, b, tol: float = 1e-9) -> None:
    for field in dataclasses.fields(a):
        x, y = getattr(a, field.name), getattr(b, field.name)
        if field.name in ("qp_status", "qp_iterations"):  # the solvers' own names and counts
            continue
        if isinstance(x, tuple):
            np.testing.assert_allclose(np.array(y, float), np.array(x, float), rtol=0, atol=tol, err_msg=field.name)
        elif isinstance(x, float):
            assert _same(x, y) or abs(x - y) <= tol * max(1.0, abs(x)), (field.name, x, y)
        else:
            assert x == y, (field.name, x, y)


def test_c_backend_gives_the_python_records_on_the_recorded_log(model) -> None:
    inputs, mode, mu = _recorded()
    nq = model.nq
    py, c = BalanceController(model, backend="python"), BalanceController(model, backend="c")
    for ctrl in (py, c):
        ctrl.reset(mode, mu)
    for row in inputs:
        args = _step_args(row, nq)
        tau_p, rec_p = py.step(*args)
        tau_c, rec_c = c.step(*args)
        assert np.max(np.abs(tau_c - tau_p)) <= 1e-9
        _records_agree(rec_p, rec_c)
        assert c.mode is py.mode
        if rec_c.qp_ok:
            sol_p, sol_c = py.last_solution, c.last_solution
            np.testing.assert_allclose(sol_c.x, sol_p.x, rtol=0, atol=1e-8)
            np.testing.assert_allclose(c.last_problem.A, py.last_problem.A, rtol=0, atol=1e-9)
            # the torso task (a departure, on by default) makes the sliding cost vary: C assembles it too
            np.testing.assert_allclose(c.last_problem.H, py.last_problem.H, rtol=0, atol=1e-9)
            np.testing.assert_allclose(c.last_problem.g, py.last_problem.g, rtol=0, atol=1e-9)
            if rec_c.mode == "sliding":
                H0 = c.formulations[Mode.SLIDING].H0
                assert np.max(np.abs(c.last_problem.H - H0)) > 0.5 and np.any(c.last_problem.g != 0.0)
    bad, _ = c.step("not a state", np.zeros(nq), np.zeros(2), 0.0)
    assert np.isfinite(bad).all()


@pytest.mark.slow  # builds the C tick of other parameters (about 10 s the first time)
def test_c_backend_takes_new_parameters_keeping_its_history(model) -> None:
    inputs, mode, mu = _recorded()
    nq = model.nq
    py, c = BalanceController(model, backend="python"), BalanceController(model, backend="c")
    for ctrl in (py, c):
        ctrl.reset(mode, mu)
    for k, row in enumerate(inputs[:120]):
        if k == 60:
            for ctrl in (py, c):
                cfg = ctrl.config
                ctrl.config = dataclasses.replace(cfg, sliding=dataclasses.replace(cfg.sliding, epsilon=0.05))
        args = _step_args(row, nq)
        assert np.max(np.abs(c.step(*args)[0] - py.step(*args)[0])) <= 1e-9
    with pytest.raises(BipedSlideError, match="need a new controller"):
        c.config = dataclasses.replace(c.config, sliding=dataclasses.replace(c.config.sliding, equation="standing"))


def test_new_parameters_reach_the_python_estimators_keeping_their_state(model) -> None:
    """A config assigned to a Python controller reaches its friction and ground estimates, the switch, the reversal
    blend and the preview (the C tick's bs_tick_set_params replaces them all), and their state stays."""
    ctrl = BalanceController(model, backend="python")
    ctrl.reset(Mode.SLIDING, 0.17)
    ctrl.ground.slope, ctrl.ground.mu = 0.1, 0.2
    ctrl.friction.valid = True
    cfg = ctrl.config
    new = dataclasses.replace(
        cfg,
        friction=dataclasses.replace(cfg.friction, time_constant=0.02, fy_min_ratio=0.3),
        ground=dataclasses.replace(cfg.ground, time_constant=0.05, preview_duration=0.2),
        switch=dataclasses.replace(cfg.switch, stop_speed=0.03),
        stopping=dataclasses.replace(cfg.stopping, reversal_duration=0.4),
    )
    ctrl.config = new
    assert ctrl.friction.alpha == pytest.approx(1.0 - math.exp(-ctrl.dt / 0.02)) and ctrl.friction.mu == 0.17
    assert ctrl.friction.fy_min == pytest.approx(0.3 * model.total_mass * model.gravity) and ctrl.friction.valid
    assert ctrl.ground.alpha == pytest.approx(1.0 - math.exp(-ctrl.dt / 0.05))
    assert (ctrl.ground.slope, ctrl.ground.mu) == (0.1, 0.2)
    assert ctrl.switch.params == new.switch and ctrl.reversal.params == new.stopping
    assert ctrl.preview.duration == 0.2


# ----------------------------------------------------------------- artefacts
def test_committed_controller_folder_is_up_to_date(model, config) -> None:
    """codegen/controller holds what ``biped-slide codegen --controller --no-compile --out codegen/controller``
    writes now (sources and manifest; the example is built by make, in CI)."""
    sources = tick_sources(model, config)
    folder = REPO / "codegen" / "controller"
    assert sorted(p.name for p in folder.iterdir()) == sorted([*sources.files, "manifest.json"])
    assert check_tick(folder, sources, require_library=False) == []


def test_tick_manifest_detects_stale_and_edited_sources(tmp_path: Path, model, config) -> None:
    sources = tick_sources(model, config)
    generate_tick(tmp_path, model, config, compile=False, sources=sources)
    assert check_tick(tmp_path, sources, require_library=False) == []
    assert "no compiled library recorded in the manifest" in check_tick(tmp_path, sources)
    other = tick_sources(model, dataclasses.replace(config, sliding=dataclasses.replace(config.sliding, epsilon=0.03)))
    assert any("stale" in p for p in check_tick(tmp_path, other, require_library=False))
    edited = tmp_path / "bs_tick.c"
    edited.write_bytes(edited.read_bytes() + b"\n")
    assert check_tick(tmp_path, sources, require_library=False) == ["bs_tick.c does not match its hash in the manifest"]


@pytest.mark.slow  # make compiles the whole tick (about 10 s)
def test_example_reproduces_the_recorded_log(tmp_path: Path) -> None:
    example = tick_example.build_example(tmp_path)
    rows, timing = tick_example.replay(example, tmp_path)
    diff, modes = tick_example.compare(rows)
    assert diff <= tick_example.TOLERANCE and modes == 0
    assert timing["ticks"] == rows.shape[0] and timing["median_us"] > 0.0


def replay_agreement(
    scenario: str,
    engine: str,
    robot: str | None = None,
    duration: float | None = None,
    departures: bool = True,
    overrides: dict | None = None,
) -> dict:
    """Run ``scenario`` with the Python controller, replay its logged inputs through the C tick; the differences."""
    overrides = {"controller.backend": "python", **({"robot.description": robot} if robot else {}), **(overrides or {})}
    if not departures:
        overrides["controller.departures"] = False
    sc = load_scenario(scenario, overrides=overrides)
    run = run_scenario(sc, engine, duration=duration)
    py = run.controller
    mode = Mode(sc["scenario.initial_mode"])
    c = BalanceController(py.model, dataclasses.replace(py.config, backend="c"), dt=sc["scenario.dt"], mode=mode,
                          equations=py.equations)  # fmt: skip
    c.set_ground_map(run.terrain.kinks)  # the run's map (used with ground.preview_duration > 0)
    c.reset(mode, mu=run.friction(0.0) if mode is Mode.SLIDING else None)
    log = run.log
    qs, vs, fs = log.sensed_q or log.q, log.sensed_v or log.v, log.sensed_force or log.force
    worst, modes, records = 0.0, 0, []
    for k, rec in enumerate(log.records):
        tau, rec_c = c.step(qs[k], vs[k], fs[k], rec.t)
        worst = max(worst, float(np.max(np.abs(tau - np.array(rec.tau)))))
        modes += rec_c.mode != rec.mode
        records.append(rec_c)
    return {"run": run, "records": records, "max_tau_diff": worst, "mode_differences": modes, "c": c}


@pytest.mark.slow
def test_other_robot_c_tick_agrees() -> None:
    """biped_with_arm (6 coordinates, 3 actuators): the C tick replays the Python run's inputs to 1e-9 N m."""
    out = replay_agreement("stand-recovery", "reference", robot="biped_with_arm", duration=1.5)
    assert out["c"].backend == "c" and out["run"].model.nq == 6 and len(out["records"][0].tau) == 3
    assert out["max_tau_diff"] <= 1e-9 and out["mode_differences"] == 0
    for rec_p, rec_c in zip(out["run"].log.records, out["records"], strict=True):
        _records_agree(rec_p, rec_c)


@pytest.mark.slow
@pytest.mark.parametrize("departures", [True, False], ids=["departures", "tables-as-printed"])
@pytest.mark.parametrize("engine", ["reference", "pybullet"])
@pytest.mark.parametrize("scenario", ["trapezoid", "sine-friction", "stand-recovery"])
def test_shipped_scenarios_c_tick_agrees_with_python(scenario: str, engine: str, departures: bool) -> None:
    """The three shipped scenarios, whole, with the default configuration (the departures on: the torso task
    in sliding, the standing torso integral) and with the tables as printed: the C tick fed the Python run's
    logged q, v, force and t gives its torques within 1e-9 N m at every tick, with the same mode sequence, and
    the same metrics."""
    from biped_slide.analysis.log import log_columns
    from biped_slide.analysis.metrics import compute_metrics

    out = replay_agreement(scenario, engine, departures=departures)
    c = out["c"]
    assert c.backend == "c"
    assert bool(c.config.sliding.constraints) == departures
    assert (c.config.standing.torso.integral_rate > 0.0) == departures
    assert out["max_tau_diff"] <= 1e-9, out["max_tau_diff"]
    assert out["mode_differences"] == 0
    run = out["run"]
    for rec_p, rec_c in zip(run.log.records, out["records"], strict=True):
        _records_agree(rec_p, rec_c)
    replayed = dataclasses.replace(run.log, records=out["records"])
    want = compute_metrics(run.log, run.scenario, log_columns(run.log, run.scenario, run.model))
    got = compute_metrics(replayed, run.scenario, log_columns(replayed, run.scenario, run.model))
    _metrics_agree(want, got)


@pytest.mark.slow
@pytest.mark.parametrize("engine", ["reference", "pybullet"])
def test_a_slide_that_turns_back_c_tick_agrees(engine: str) -> None:
    """Too slow for the hill (mu 0.10 < tan 10 degrees at 3 m/s): the foot stops where it cannot stay, slides
    back down and stops on the run-in; the ground estimate says it cannot stick, the reversal blend turns the
    equation's friction parameter. The C tick replays the Python run's inputs to 1e-9 N m, every record."""
    sc = {"friction.mean": 0.10, "release.speed": 3.0}
    out = replay_agreement("trapezoid", engine, duration=8.0, overrides=sc)
    records = out["run"].log.records
    blended = sum(1 for r in records if r.mode == "sliding" and r.mu_equation != r.mu_used)
    assert blended > 100  # the reversal blend ran (and the C tick gave the same mu_equation)
    assert min(r.foot_speed for r in records) < -0.5  # it slid back
    assert out["max_tau_diff"] <= 1e-9 and out["mode_differences"] == 0
    for rec_p, rec_c in zip(records, out["records"], strict=True):
        _records_agree(rec_p, rec_c)


@pytest.mark.slow
@pytest.mark.parametrize("engine", ["reference", "pybullet"])
def test_a_slope_preview_c_tick_agrees(engine: str) -> None:
    """The paper's trapezoid with its ground map and ``ground.preview_duration`` 0.1 s: the sliding equation's
    friction parameter turns around the two concave slope changes (the uphill's foot, the valley's floor), 0.1 s
    each side. The C tick, given the same map, replays the Python run's inputs to 1e-9 N m, every record."""
    out = replay_agreement("trapezoid", engine, duration=4.0, overrides={"controller.ground.preview_duration": 0.1})
    records = out["run"].log.records
    turned = sum(1 for r in records if r.mode == "sliding" and r.mu_equation != r.mu_used)
    assert 300 < turned < 420  # 2 x 200 ticks, less the ticks where the blend meets mu* (the reversal's own none)
    assert out["max_tau_diff"] <= 1e-9 and out["mode_differences"] == 0
    for rec_p, rec_c in zip(records, out["records"], strict=True):
        _records_agree(rec_p, rec_c)


@pytest.mark.slow
def test_a_rolling_foot_c_tick_agrees() -> None:
    """Section 4.3's standing recovery in PyBullet with ``controller.contact.rolling``: the standing QP's force map
    and rows are the rolling foot's in the traced C assembly too, and the C tick replays the Python run to
    1e-9 N m, every record."""
    out = replay_agreement("stand-recovery", "pybullet", duration=2.0, overrides={"controller.contact.rolling": True})
    records = out["run"].log.records
    assert sum(r.mode == "standing" for r in records) > 1500
    assert out["max_tau_diff"] <= 1e-9 and out["mode_differences"] == 0
    for rec_p, rec_c in zip(records, out["records"], strict=True):
        _records_agree(rec_p, rec_c)


def _metrics_agree(want, got, where: str = "") -> None:
    if isinstance(want, dict):
        assert set(want) == set(got), where
        for key in want:
            if "iterations" not in key:  # the solvers' own counts (ProxSuite's against the active-set solver's)
                _metrics_agree(want[key], got[key], f"{where}.{key}")
    elif isinstance(want, float):
        assert _same(want, got) or abs(want - got) <= 1e-9 * max(1.0, abs(want)), (where, want, got)
    else:
        assert want == got, (where, want, got)


def test_c_backend_keeps_friction_mu_the_estimate(model) -> None:
    """``controller.friction.mu`` (the gym environment's observed mu*) follows the C tick's estimate."""
    inputs, mode, _ = _recorded()
    nq = model.nq
    mu = 0.3  # away from the log's mu*, so that the estimate moves
    py, c = BalanceController(model, backend="python"), BalanceController(model, backend="c")
    for ctrl in (py, c):
        ctrl.reset(mode, mu)
    for row in inputs[:60]:
        args = _step_args(row, nq)
        py.step(*args)
        _, rec = c.step(*args)
        assert c.friction.mu == rec.mu_est and abs(c.friction.mu - py.friction.mu) <= 1e-12
    assert abs(c.friction.mu - mu) > 0.01  # it moved


def test_the_extension_gives_the_ctypes_bits(model) -> None:
    """The CPython extension (tick_python.c) against its plain twin, the ctypes call: every field, bit for bit."""
    inputs, mode, mu = _recorded()
    nq = model.nq
    ext, plain = BalanceController(model, backend="c"), BalanceController(model, backend="c")
    assert ext.c_binding == "extension"
    for ctrl in (ext, plain):
        ctrl.reset(mode, mu)
    rows = [tuple(r) for r in inputs[:300]]
    rows[100] = (rows[100][0], *([math.nan] * nq), *rows[100][1 + nq :])  # an invalid state: the fallback torque
    for k, row in enumerate(rows):
        r = np.array(row)
        q_, v_, f_, t_ = _step_args(r, nq)
        args = (q_, v_, f_, float(t_))
        if k % 7 == 3:  # lists and integer times take the ctypes path inside step: the same answer
            args = (list(args[0]), list(args[1]), list(args[2]), args[3])
        tau_e, rec_e = ext.step(*args)
        tau_p, rec_p = plain._step_ctypes(*args)
        np.testing.assert_array_equal(tau_e, tau_p)
        for field in dataclasses.fields(rec_p):
            x, y = getattr(rec_e, field.name), getattr(rec_p, field.name)
            if isinstance(y, tuple):
                assert type(x) is tuple and len(x) == len(y) and all(map(_same, x, y)), (k, field.name, x, y)
            else:
                assert type(x) is type(y) and (x == y or _same(x, y)), (k, field.name, x, y)
        assert ext.friction.mu == plain.friction.mu and ext.mode is plain.mode
        if rec_p.qp_status != "invalid_input":
            np.testing.assert_array_equal(ext.last_solution.x, plain.last_solution.x)
    assert rows and tau_e is not ext._ctick.tau  # a copy, not the buffer the next tick overwrites
