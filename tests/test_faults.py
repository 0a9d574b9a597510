"""Faults between the engine and the controller: sensor noise, bias, dropout and delay, weak actuators, pushes."""

from __future__ import annotations

import subprocess
import sys
import xml.etree.ElementTree as ET

import numpy as np
import pinocchio as pin
import pytest

from biped_slide.controller import BalanceController, Mode
from biped_slide.model import BipedModel
from biped_slide.scenario import ScenarioError, load_scenario, run_scenario
from biped_slide.sim import ReferenceSimulator, balanced_posture, release_state, run_closed_loop
from biped_slide.sim.faults import FaultConfig, Sensors, push_point


# ---------------------------------------------------------------------------- configuration
@pytest.mark.parametrize(
    ("key", "value", "words"),
    [
        ("force_noise_rel", -0.1, ">= 0"),
        ("force_dropout", 1.5, "[0, 1]"),
        ("force_delay_ticks", 1.5, "whole number"),
        ("torque_scale", 0.0, "> 0"),
        ("push_duration", float("nan"), "finite"),
        ("state_noise_q", True, "finite number"),
    ],
)
def test_bad_fault_values_are_named(key: str, value: object, words: str) -> None:
    with pytest.raises(Exception, match=rf"faults\.{key}.*{words.replace('[', '.').replace(']', '.')}"):
        FaultConfig(**{key: value})


def test_faults_are_scenario_keys_off_by_default() -> None:
    s = load_scenario("trapezoid")
    assert s.faults() == FaultConfig()
    s = load_scenario("trapezoid", overrides={"faults.force_noise_rel": 0.05, "faults.force_delay_ticks": 2})
    assert s.faults().force_noise_rel == 0.05 and s.faults().force_delay_ticks == 2 and s.faults().sensors_faulty
    with pytest.raises(ScenarioError, match=r"faults\.force_delay_ticks.*int"):
        load_scenario("trapezoid", overrides={"faults.force_delay_ticks": 1.5})
    with pytest.raises(ScenarioError, match=r"faults\.push_tme"):
        load_scenario("trapezoid", overrides={"faults.push_tme": 1.0})
    with pytest.raises(ScenarioError, match=r"faults\.force_dropout"):
        load_scenario("trapezoid", overrides={"faults.force_dropout": 2.0})


def test_cli_names_a_bad_fault_in_one_line(tmp_path) -> None:
    cmd = [sys.executable, "-m", "biped_slide.cli", "simulate", "trapezoid", "--out", str(tmp_path / "o")]
    out = subprocess.run([*cmd, "--set", "faults.torque_scale=-1"], capture_output=True, text=True)
    assert out.returncode == 2 and "faults.torque_scale" in out.stderr
    assert "Traceback" not in out.stderr and len(out.stderr.strip().splitlines()) == 1


# ---------------------------------------------------------------------------- sensors
def test_sensor_noise_bias_and_dropout_statistics() -> None:
    n = 20000
    f_true = np.array([-40.0, 300.0])
    s = Sensors(FaultConfig(force_noise_rel=0.05, force_noise_abs=2.0, force_bias_x=3.0, force_dropout=0.1), seed=4)
    got = np.array([s.measure(np.zeros(5), np.zeros(5), f_true)[2] for _ in range(n)])
    lost = np.isnan(got).any(axis=1)
    assert abs(lost.mean() - 0.1) < 4 * np.sqrt(0.1 * 0.9 / n)
    kept = got[~lost]
    np.testing.assert_allclose(kept.mean(axis=0), f_true + [3.0, 0.0], atol=4 * 16 / np.sqrt(len(kept)))
    expected_std = np.sqrt((0.05 * f_true) ** 2 + 2.0**2)  # independent relative and absolute parts
    np.testing.assert_allclose(kept.std(axis=0), expected_std, rtol=0.03)


def test_sensor_delays_are_whole_ticks_and_seeded() -> None:
    faults = FaultConfig(force_delay_ticks=2, state_delay_ticks=3, state_noise_q=0.0)
    s = Sensors(faults, seed=0)
    seen = [s.measure(np.full(5, k), np.full(5, -k), np.array([k, 10.0 * k])) for k in range(8)]
    for k, (q, v, f) in enumerate(seen):
        assert q[0] == max(k - 3, 0) and v[0] == -max(k - 3, 0)  # the oldest sample until the line fills
        assert f[0] == max(k - 2, 0)
    a = Sensors(FaultConfig(state_noise_q=0.01, force_noise_abs=1.0), seed=7)
    b = Sensors(FaultConfig(state_noise_q=0.01, force_noise_abs=1.0), seed=7)
    c = Sensors(FaultConfig(state_noise_q=0.01, force_noise_abs=1.0), seed=8)
    x = [a.measure(np.zeros(5), np.zeros(5), np.zeros(2)) for _ in range(5)]
    y = [b.measure(np.zeros(5), np.zeros(5), np.zeros(2)) for _ in range(5)]
    z = [c.measure(np.zeros(5), np.zeros(5), np.zeros(2)) for _ in range(5)]
    assert all(np.array_equal(p[0], r[0]) and np.array_equal(p[2], r[2]) for p, r in zip(x, y, strict=True))
    assert not all(np.array_equal(p[0], r[0]) for p, r in zip(x, z, strict=True))


def test_controller_holds_the_last_force_through_a_lost_sample(model: BipedModel) -> None:
    """A NaN force is a lost sample, not a flight: the estimate holds and the torque stays the QP's."""
    ctrl = BalanceController(model, mode=Mode.STANDING)
    ctrl.reset(Mode.STANDING)
    q, v = release_state(model, balanced_posture(model, 0.0, 0.0), 0.0)
    weight = model.total_mass * model.gravity
    _, rec_a = ctrl.step(q, v, np.array([0.0, weight]), 0.0)
    tau_b, rec_b = ctrl.step(q, v, np.array([np.nan, np.nan]), 0.001)
    assert not rec_a.force_held and rec_b.force_held and not rec_b.flight and rec_b.qp_ok
    assert np.all(np.isfinite(tau_b)) and np.any(tau_b != 0.0)
    assert rec_b.mu_est == rec_a.mu_est
    fresh = BalanceController(model, mode=Mode.STANDING)
    fresh.reset(Mode.STANDING)
    fresh.step(q, v, np.array([0.0, weight]), 0.0)
    tau_c, _ = fresh.step(q, v, np.array([0.0, weight]), 0.001)  # the held force, given outright
    np.testing.assert_array_equal(tau_b, tau_c)


# ---------------------------------------------------------------------------- the closed loop
def _standing_run(model: BipedModel, faults: FaultConfig, duration: float = 0.4, seed: int = 0, sim=None):
    q, v = release_state(model, balanced_posture(model, 0.0, 0.0), 0.0)
    ctrl = BalanceController(model, mode=Mode.STANDING)
    ctrl.reset(Mode.STANDING)
    sim = sim or ReferenceSimulator(model, 0.6)
    sim.reset(q, v)
    try:
        return run_closed_loop(ctrl, sim, duration, faults=faults, seed=seed)
    finally:
        sim.close()


def test_no_faults_and_default_faults_give_the_same_log(model: BipedModel) -> None:
    a = _standing_run(model, FaultConfig(), 0.1)
    b = _standing_run(model, FaultConfig(torque_scale=1.0), 0.1)
    assert [r.tau for r in a.records] == [r.tau for r in b.records]
    assert not a.sensed_force and not a.tau_applied and not a.push


def test_the_log_keeps_the_truth_and_the_controller_sees_the_measurement(model: BipedModel) -> None:
    log = _standing_run(model, FaultConfig(force_bias_x=5.0, state_noise_q=1e-3, force_delay_ticks=1), 0.1)
    f_true, f_seen = np.array(log.force), np.array(log.sensed_force)
    np.testing.assert_allclose(f_seen[1:, 0], f_true[:-1, 0] + 5.0)  # a tick late, biased
    q_true, q_seen = np.array(log.q), np.array(log.sensed_q)
    assert 0.5e-3 < np.std(q_seen - q_true) < 1.5e-3
    again = _standing_run(model, FaultConfig(force_bias_x=5.0, state_noise_q=1e-3, force_delay_ticks=1), 0.1)
    assert [r.tau for r in log.records] == [r.tau for r in again.records]  # seeded


def test_torque_scale_clips_what_the_actuators_deliver(model: BipedModel) -> None:
    log = _standing_run(model, FaultConfig(torque_scale=0.05), 0.2)
    ctrl_tau, applied = np.array([r.tau for r in log.records]), np.array(log.tau_applied)
    limit = 0.05 * BalanceController(model).tau_max
    assert np.all(np.abs(applied) <= limit + 1e-12)
    assert np.any(np.abs(ctrl_tau) > limit)  # the controller asked for more (it does not know)
    np.testing.assert_array_equal(applied, np.clip(ctrl_tau, -limit, limit))


def test_push_point_is_the_torso_centre_of_mass_of_the_urdf(model: BipedModel) -> None:
    link, point = push_point(model)
    root = ET.parse(model.urdf_path).getroot()
    joint = next(j for j in root.iter("joint") if j.get("name") == model.roles.torso)
    child = joint.find("child").get("link")
    inertial = next(lk for lk in root.iter("link") if lk.get("name") == child).find("inertial/origin")
    assert link == child
    np.testing.assert_allclose(point, [float(x) for x in inertial.get("xyz").split()], atol=1e-12)


def _vcom_x(model: BipedModel, q: np.ndarray, v: np.ndarray) -> float:
    """The CoM's forward velocity from Pinocchio (m/s)."""
    pin.centerOfMass(model.model, model.data, q, v)
    return float(model.data.vcom[0][0])


@pytest.mark.parametrize("engine", ["reference", "pybullet", "mujoco"])
def test_a_push_adds_its_impulse_to_the_momentum(model: BipedModel, engine: str) -> None:
    """Newton: m (v_com(T) - v_com(0)) = sum over ticks of (F_contact_x + F_push) dt, in both engines."""
    faults = FaultConfig(push_force=30.0, push_time=0.05, push_duration=0.1)
    sim = None
    if engine == "pybullet":
        from biped_slide.sim.pybullet_world import PyBulletWorld

        sim = PyBulletWorld(model, 0.6)
    elif engine == "mujoco":
        from biped_slide.sim.mujoco_world import MuJoCoWorld

        sim = MuJoCoWorld(model, 0.6)
    log = _standing_run(model, faults, 0.25, sim=sim)
    assert log.fall_reason is None
    push = np.array(log.push)
    assert push.sum() * 1e-3 == pytest.approx(30.0 * 0.1, rel=1e-9)  # 100 ticks of 30 N
    # the force each step returns is the step's mean contact force, logged on the next tick
    fx = np.array([f[0] for f in log.force[1:]])
    impulse = (fx + push[:-1]).sum() * 1e-3
    momentum = model.total_mass * (_vcom_x(model, log.q[-1], log.v[-1]) - _vcom_x(model, log.q[0], log.v[0]))
    assert momentum == pytest.approx(impulse, abs=0.02 * 3.0)  # 2 % of the push's 3 N s


def test_scenario_runs_with_faults_and_logs_them(tmp_path) -> None:
    from biped_slide.analysis.log import log_columns

    s = load_scenario(
        "stand-recovery",
        overrides={
            "scenario.duration": 0.2,
            "faults.force_noise_rel": 0.05,
            "faults.force_dropout": 0.2,
            "faults.torque_scale": 0.9,
            "faults.push_force": 10.0,
            "faults.push_time": 0.05,
            "faults.push_duration": 0.05,
        },
    )
    run = run_scenario(s, "reference")
    cols = log_columns(run.log, s, run.model)
    n = len(cols["t_s"])
    assert n == 200
    assert np.isnan(cols["sensed_fx_N"]).mean() == pytest.approx(0.2, abs=0.1)
    assert cols["force_held"].sum() == np.isnan(cols["sensed_fx_N"]).sum()
    assert cols["push_N"].sum() == pytest.approx(10.0 * 50)
    assert "applied_tau_hip_N_m" in cols and "sensed_hip_rad" in cols


class _PlainSensors:
    """The measurement written plainly (deques, one generator call per quantity): the twin of Sensors."""

    def __init__(self, faults: FaultConfig, seed: int) -> None:
        from collections import deque

        self.f = faults
        self.rng = np.random.default_rng([int(seed), 20261215])
        self.forces = deque(maxlen=faults.force_delay_ticks + 1)
        self.states = deque(maxlen=faults.state_delay_ticks + 1)

    def measure(self, q, v, force):
        f, rng = self.f, self.rng
        fm = np.array(force, dtype=float)
        fm = fm * (1.0 + f.force_noise_rel * rng.standard_normal(2)) + f.force_noise_abs * rng.standard_normal(2)
        fm = fm + (f.force_bias_x, f.force_bias_y)
        if rng.random() < f.force_dropout:
            fm = np.full(2, np.nan)
        self.forces.append(fm)
        self.states.append(
            (q + f.state_noise_q * rng.standard_normal(len(q)), v + f.state_noise_v * rng.standard_normal(len(v)))
        )
        return self.states[0][0], self.states[0][1], self.forces[0]


@pytest.mark.parametrize(
    "faults",
    [
        FaultConfig(force_noise_rel=0.05, force_noise_abs=2.0, force_bias_x=3.0, force_dropout=0.1, force_delay_ticks=2,
                    state_noise_q=0.01, state_noise_v=0.1, state_delay_ticks=3),
        FaultConfig(force_noise_rel=0.03),
        FaultConfig(state_delay_ticks=1, state_noise_v=0.2),
    ],
)  # fmt: skip
def test_sensors_rings_and_draws_measure_as_the_plain_twin(faults: FaultConfig) -> None:
    # the rings (which a loop in C shares) and the batched draws give the plain measurement, bit for bit
    a, b = Sensors(faults, seed=5), _PlainSensors(faults, seed=5)
    rng = np.random.default_rng(1)
    for _ in range(500):
        q, v, f = rng.normal(size=5), rng.normal(size=5), 100.0 * rng.normal(size=2)
        for x, y in zip(a.measure(q, v, f), b.measure(q, v, f), strict=True):
            np.testing.assert_array_equal(x, y)
