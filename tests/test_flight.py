"""The landing law in flight (``flight.landing``): its map against Pinocchio's free flight, the law, its C twin."""

from __future__ import annotations

import ctypes
import dataclasses
import math

import numpy as np
import pinocchio as pin
import pytest

from biped_slide.config import ConfigError, FlightParams, load_config
from biped_slide.controller import BalanceController, Mode
from biped_slide.controller.flight import LandingLaw, flight_task_map, height_reference, landing_torque
from biped_slide.equations import resolve_mode_equations
from biped_slide.model import N_BASE, BipedModel
from biped_slide.scenario import load_scenario, run_scenario
from tests.conftest import random_states

D = ctypes.c_double
P = ctypes.POINTER


def _sliding_terms(model: BipedModel):
    """The sliding equation's terms at (q, v, mu) as EquationTerms (the controller's provider)."""
    config = load_config()
    eq = resolve_mode_equations(config, model).role("sliding")
    fn = BalanceController(model, config).provider.equation(eq.name)
    return lambda q, v, mu: fn(q[N_BASE:], v[N_BASE:], {eq.friction_parameter: mu})


@pytest.fixture(scope="module")
def sliding(model: BipedModel):
    return _sliding_terms(model)


def _free_flight(model: BipedModel, q: np.ndarray, v: np.ndarray, tau: np.ndarray) -> np.ndarray:
    """qdd of Eq. (38) without contact: Pinocchio's articulated-body algorithm."""
    return pin.aba(model.model, model.data, q, v, model.actuation_matrix() @ tau)


def _applied(terms, eq, qdd: np.ndarray) -> np.ndarray:
    """[task; y_dd] of Pinocchio's qdd: the equation's task row and the CoM height's row, with their drifts."""
    rows = np.vstack([eq.task_row, terms.J_com_rel[1]])
    return rows @ qdd[N_BASE:] + [eq.task_drift, terms.com_rel_drift[1]]


def _along(f, q: np.ndarray, v: np.ndarray, qdd: np.ndarray, h: float = 1e-4) -> float:
    """d^2/dt^2 of f(q(t)) at t = 0 on q(t) = q + v t + qdd t^2 / 2 (central differences)."""
    at = [f(q + v * s + 0.5 * qdd * s * s) for s in (-h, 0.0, h)]
    return (at[0] - 2.0 * at[1] + at[2]) / (h * h)


@pytest.mark.parametrize("robot", ["point_foot_biped", "biped_with_arm"])
def test_the_flight_map_is_free_flight(robot: str) -> None:
    """A tau + b are U's and the CoM height's accelerations in free flight under tau: checked against Pinocchio's
    forward dynamics without contact and second differences of U(q) and of the CoM's height above the contact
    point along the motion (the Table 1 biped, and one with an arm and three actuators)."""
    model = BipedModel.from_description(robot)
    sliding = _sliding_terms(model)
    rng = np.random.default_rng(11)
    B = model.actuation_matrix()
    for _ in range(12):
        q = np.concatenate([rng.uniform(-2, 2, N_BASE), rng.uniform(-1.5, 1.5, model.nq - N_BASE)])
        v = rng.uniform(-3, 3, model.nq)
        mu = float(rng.uniform(-0.3, 0.4))
        terms, eq = model.terms(q, v), sliding(q, v, mu)
        A, b = flight_task_map(terms, eq, B)
        tau = rng.normal(0.0, 60.0, B.shape[1])
        qdd = _free_flight(model, q, v, tau)
        got = A @ tau + b
        # exactly the rows applied to Pinocchio's qdd (before the next evaluations reuse the terms' buffers)
        np.testing.assert_allclose(got, _applied(terms, eq, qdd), atol=1e-9)
        U = _along(lambda x, v=v, mu=mu: float(sliding(x, v, mu).U), q, v, qdd)
        y = _along(lambda x, v=v: float(model.terms(x, v).com_rel[1]), q, v, qdd)
        np.testing.assert_allclose(got, [U, y], rtol=1e-5, atol=1e-4)


def test_the_landing_torque_reaches_its_targets(model: BipedModel, sliding) -> None:
    """Unsaturated, the torque puts U's and the CoM height's accelerations on their targets (Pinocchio's free
    flight); saturated, it stays within the limits; a non-finite map gives zero torque."""
    B = model.actuation_matrix()
    rng = np.random.default_rng(12)
    big = np.full(B.shape[1], 1e6)
    reached = 0
    for q, v in random_states(6, 12):
        terms, eq = model.terms(q, v), sliding(q, v, 0.15)
        A, b = flight_task_map(terms, eq, B)
        target = rng.normal(0.0, 5.0, 2)
        tau = landing_torque(A, b, target, big)
        if np.linalg.cond(A) < 1e4:
            qdd = _free_flight(model, q, v, tau)
            np.testing.assert_allclose(_applied(terms, eq, qdd), target, atol=1e-5)
            reached += 1
        limited = landing_torque(A, b, target * 1e4, np.array([150.0, 150.0]))
        assert np.all(np.abs(limited) <= 150.0)
    assert reached >= 8
    nan = np.full((2, B.shape[1]), math.nan)
    np.testing.assert_array_equal(landing_torque(nan, np.zeros(2), np.zeros(2), big), np.zeros(B.shape[1]))


def test_the_height_reference_rises_from_take_off_and_stops() -> None:
    p = FlightParams(fy_max=1.0, landing=True, extension_rate=1.0, extension_max=0.15)
    assert height_reference(0.5, 1, 1e-3, p) == pytest.approx(0.501)
    assert height_reference(0.5, 100, 1e-3, p) == pytest.approx(0.6)
    assert height_reference(0.5, 1000, 1e-3, p) == pytest.approx(0.65)
    still = dataclasses.replace(p, extension_rate=0.0)
    assert height_reference(0.5, 1000, 1e-3, still) == 0.5


def test_the_law_reads_take_off_once_per_flight(model: BipedModel, sliding) -> None:
    q, v = random_states(7, 1)[0]
    terms, eq = model.terms(q, v), sliding(q, v, 0.15)
    law = LandingLaw(load_config().flight, 1e-3)
    B, tau_max = model.actuation_matrix(), model.torque_limits
    law.torque(terms, eq, v[N_BASE:], 0.0, B, tau_max)
    assert law.takeoff_height == terms.com_rel[1] and law.ticks == 1
    law.torque(model.terms(q + 0.01, v), eq, v[N_BASE:], 0.0, B, tau_max)
    assert law.takeoff_height == terms.com_rel[1] and law.ticks == 2
    np.testing.assert_array_equal(law.torque(terms, eq, v[N_BASE:], math.nan, B, tau_max), np.zeros(2))
    law.set_params(dataclasses.replace(law.params, extension_max=0.05))  # new settings keep the flight
    assert law.takeoff_height == terms.com_rel[1] and law.ticks == 3 and law.params.extension_max == 0.05
    law.reset()
    assert math.isnan(law.takeoff_height) and law.ticks == 0


def _flight_tick(ctrl: BalanceController, model: BipedModel, q, v, t):
    """One tick with no contact force after one on the ground (the foot has touched it)."""
    ctrl.step(q, v, np.array([0.0, model.total_mass * model.gravity]), t)
    return ctrl.step(q, v, np.array([0.0, 0.0]), t + 1e-3)


@pytest.mark.parametrize("backend", ["python", "c"])
def test_in_flight_the_controller_uses_the_law_or_zero(model: BipedModel, backend: str) -> None:
    """flight.landing true: the torque is the law's (the same in both ticks); false: zero, as before it existed."""
    base = load_config()
    q, v = random_states(8, 1)[0]
    q[N_BASE:] = [0.05, 1.1, -1.57]
    taus = {}
    for landing in (True, False):
        cfg = dataclasses.replace(base, backend=backend, flight=dataclasses.replace(base.flight, landing=landing))
        ctrl = BalanceController(model, cfg, mode=Mode.SLIDING)
        tau, rec = _flight_tick(ctrl, model, q, v, 0.0)
        assert rec.flight
        taus[landing] = tau
    np.testing.assert_array_equal(taus[False], np.zeros(2))
    assert np.abs(taus[True]).max() > 1.0
    if backend == "c":
        py = BalanceController(model, dataclasses.replace(base, backend="python"), mode=Mode.SLIDING)
        tau_py, _ = _flight_tick(py, model, q, v, 0.0)
        np.testing.assert_allclose(taus[True], tau_py, atol=1e-9)


def test_flight_settings_are_checked() -> None:
    with pytest.raises(ConfigError, match="extension_rate"):
        load_config(overrides={"controller.flight.extension_rate": -1.0})
    with pytest.raises(ConfigError, match="landing"):
        load_config(overrides={"controller.flight.landing": "yes"})


@pytest.mark.slow
@pytest.mark.parametrize("engine", ["pybullet", "reference"])
def test_a_fast_valley_entry_lands_balanced(engine: str) -> None:
    """Into an 11-degree valley at 5.8 m/s (mu 0.1025): the foot flies off the top edge.  With zero torque the
    joints drift at their take-off rates, the robot lands off balance and the torso passes 90 degrees; placed for
    the landing, it stays up (torso peak 57.9 degrees in PyBullet, 56.4 in the reference)."""
    sets = {"friction.mean": 0.1025, "friction.amplitude": 0.0, "release.speed": 5.8, "terrain.slope_deg": -11.0,
            "scenario.duration": 4.0}  # fmt: skip
    outcome = {}
    for landing in (False, True):
        sc = load_scenario("trapezoid", overrides={**sets, "controller.flight.landing": landing})
        run = run_scenario(sc, engine)
        flight = sum(r.flight for r in run.log.records)
        outcome[landing] = (run.log.fall_reason, flight, float(np.max(np.abs(np.degrees(run.log.theta)))))
    assert outcome[False][0] is not None and outcome[False][1] > 50, outcome
    assert outcome[True][0] is None and outcome[True][2] < 62.0, outcome
