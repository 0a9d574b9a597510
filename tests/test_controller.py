"""BalanceController: single ticks (QP properties) and closed loop in the reference simulator."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from biped_slide.config import ConfigError, load_config
from biped_slide.controller import BalanceController, Mode
from biped_slide.controller.friction import FrictionEstimator, ModeSwitch, standing_friction
from biped_slide.controller.ground import GroundEstimate
from biped_slide.controller.pd import saturated_pd
from biped_slide.controller.torso import equilibrium_offset, torso_recovery_coefficient
from biped_slide.convergence import Contact, ConvergenceEquation
from biped_slide.model import BipedModel
from biped_slide.sim import ReferenceSimulator, balanced_posture, release_state
from biped_slide.sim.runner import RunLog, run_closed_loop

MU = 0.15


@pytest.fixture(scope="module")
def controller(model: BipedModel) -> BalanceController:
    return BalanceController(model)


@pytest.fixture(scope="module")
def explicit_controller(model: BipedModel) -> BalanceController:
    return BalanceController(model, explicit_force=True)


def _tick_states(model: BipedModel, seed: int, n: int) -> list[tuple[np.ndarray, np.ndarray]]:
    """Perturbed sliding postures around the balanced release posture."""
    rng = np.random.default_rng(seed)
    base = balanced_posture(model, 0.0, 0.0, mu=MU)
    out = []
    for _ in range(n):
        posture = base + rng.uniform(-0.3, 0.3, 3)
        q, v = release_state(model, posture, rng.uniform(0.5, 5.0))
        v[2:] = rng.uniform(-1.0, 1.0, 3)
        # keep the contact point on the ground: cancel its vertical velocity with the base
        v[1] -= model.contact_point_jacobian(q)[1] @ v
        out.append((q, v))
    return out


def _force(model: BipedModel, mu: float) -> np.ndarray:
    mg = model.total_mass * model.gravity
    return np.array([-mu * mg, mg])


@pytest.mark.slow
@pytest.mark.parametrize("mode", [Mode.SLIDING, Mode.STANDING])
def test_tick_satisfies_dynamics_contact_and_limits(model: BipedModel, controller: BalanceController, mode) -> None:
    mg = model.total_mass * model.gravity
    for q, v in _tick_states(model, 1 if mode is Mode.SLIDING else 2, 20):
        if mode is Mode.STANDING:
            v[:2] -= np.linalg.solve(model.contact_point_jacobian(q)[:, :2], model.contact_point_jacobian(q) @ v)
        controller.reset(mode=mode, mu=MU)
        controller.config = dataclasses.replace(
            controller.config, stopping=dataclasses.replace(controller.config.stopping, enabled=False)
        )
        tau, rec = controller.step(q, v, _force(model, MU), 0.0)
        assert rec.mode == mode.value and rec.qp_ok, rec.qp_status
        qp = controller.last_problem
        x = controller.last_solution.x
        assert np.max(np.abs(qp.A @ x - qp.b)) <= 1e-8
        assert np.all(np.abs(tau) <= controller.tau_max + 1e-12)
        p = controller.params(mode).qp
        assert p.alpha_min * mg - 1e-6 <= rec.fy_pred <= p.alpha_max * mg + 1e-6
        if mode is Mode.SLIDING:
            assert rec.fx_pred == pytest.approx(-rec.mu_used * rec.fy_pred, abs=1e-9)
        else:
            assert abs(rec.fx_pred) <= rec.mu_used * rec.fy_pred + 1e-6
    controller.config = load_config()


@pytest.mark.parametrize("mode", [Mode.SLIDING, Mode.STANDING])
def test_qp_torques_reproduce_pinocchio_contact_dynamics(model: BipedModel, controller, sliding, standing, mode):
    """Apply the QP's torque to Pinocchio's constrained dynamics: the accelerations and force match."""
    eq: ConvergenceEquation = sliding if mode is Mode.SLIDING else standing
    for q, v in _tick_states(model, 3, 10):
        if mode is Mode.STANDING:
            v[:2] -= np.linalg.solve(model.contact_point_jacobian(q)[:, :2], model.contact_point_jacobian(q) @ v)
        controller.reset(mode=mode, mu=MU)
        tau, rec = controller.step(q, v, _force(model, MU), 0.0)
        assert rec.qp_ok, rec.qp_status
        params = {"mu": rec.mu_used} if eq.contact is Contact.SLIDING else {}
        qdd, F = eq.contact_dynamics(model, q, v, tau, params)
        x = controller.last_solution.x
        np.testing.assert_allclose(qdd, x[:5], atol=1e-6)
        np.testing.assert_allclose(F, [rec.fx_pred, rec.fy_pred], atol=1e-5)


def test_slacks_vanish_when_tasks_are_feasible(model: BipedModel, controller: BalanceController) -> None:
    posture = balanced_posture(model, 0.0, 0.0, mu=MU)
    q, v = release_state(model, posture, 4.0)
    controller.reset(mu=MU)
    _, rec = controller.step(q, v, _force(model, MU), 0.0)
    # Not exactly zero: the 1e-9 torque regularisation trades ~reg*tau/rho (~1e-8) of slack.
    assert rec.qp_ok and abs(rec.slack_U) < 1e-6 and max(abs(x) for x in rec.slack_posture) < 1e-6


@pytest.mark.parametrize("mode", [Mode.SLIDING, Mode.STANDING])
def test_explicit_force_form_gives_the_same_torques(model, controller, explicit_controller, mode) -> None:
    for q, v in _tick_states(model, 4, 15):
        if mode is Mode.STANDING:
            v[:2] -= np.linalg.solve(model.contact_point_jacobian(q)[:, :2], model.contact_point_jacobian(q) @ v)
        controller.reset(mode=mode, mu=MU)
        explicit_controller.reset(mode=mode, mu=MU)
        tau_a, rec_a = controller.step(q, v, _force(model, MU), 0.0)
        tau_b, rec_b = explicit_controller.step(q, v, _force(model, MU), 0.0)
        assert rec_a.qp_ok and rec_b.qp_ok
        assert rec_a.mode == rec_b.mode
        # a random state may start the stopping phase at once; its capture task asks more than the PD's, and the
        # two forms' 1e-9 torque regularisation then trades a few 1e-7 of the torque (relative)
        np.testing.assert_allclose(tau_a, tau_b, atol=1e-6, rtol=1e-6)
        np.testing.assert_allclose([rec_a.fx_pred, rec_a.fy_pred], [rec_b.fx_pred, rec_b.fy_pred], atol=1e-5, rtol=1e-6)


def test_infeasible_qp_is_reported_and_falls_back(model: BipedModel) -> None:
    cfg = load_config(overrides={"controller.limits.tau_scale": 0.5 / 150.0, "sliding.qp.alpha_min": 2.4})
    ctrl = BalanceController(model, cfg)
    posture = balanced_posture(model, 0.3, 0.0, mu=MU)
    q, v = release_state(model, posture, 3.0)
    tau, rec = ctrl.step(q, v, _force(model, MU), 0.0)
    assert not rec.qp_ok and rec.fallback and rec.qp_status != "PROXQP_SOLVED"
    assert np.all(np.isfinite(tau)) and np.all(np.abs(tau) <= 0.5)


@pytest.mark.slow
@pytest.mark.parametrize("backend", ["c", "python"])
def test_fuzz_never_nan_never_out_of_limits(model: BipedModel, backend: str) -> None:
    """Random, huge and non-finite inputs; about half the forces are flights (F_y <= 1 N): the landing law too."""
    ctrl = BalanceController(model, dataclasses.replace(load_config(), backend=backend))
    rng = np.random.default_rng(99)
    specials = [np.nan, np.inf, -np.inf, 1e300, -1e300]
    for k in range(300):
        q = rng.normal(0, 3, 5)
        v = rng.normal(0, 20, 5)
        f = rng.normal(0, 500, 2)
        if k % 3 == 0:
            arr = [q, v, f][k % 9 // 3]
            arr[rng.integers(len(arr))] = specials[k % len(specials)]
        tau, rec = ctrl.step(q, v, f, k * 1e-3)
        assert tau.shape == (2,) and np.all(np.isfinite(tau)), (k, rec)
        assert np.all(np.abs(tau) <= ctrl.tau_max)
    for bad in ([1, 2, 3], "x", None):
        tau, rec = ctrl.step(bad, np.zeros(5), np.zeros(2), 0.0)
        assert rec.qp_status == "invalid_input" and np.all(np.isfinite(tau))


# ---------------------------------------------------------------- unit pieces
def test_pd_saturates(controller: BalanceController) -> None:
    p = controller.config.sliding.pd_U
    xdot_ref, xddot_ref = saturated_pd(1.0, 0.0, 0.0, p)
    assert xdot_ref == p.kp1 and xddot_ref == p.kp2
    xdot_ref, xddot_ref = saturated_pd(0.0, 0.0, 100.0, p)
    assert xdot_ref == -p.kd1 and xddot_ref == -p.kp2
    # linear region: Eq. (36)-(37) exactly
    xdot_ref, xddot_ref = saturated_pd(0.001, 0.0, 0.1, p)
    assert xdot_ref == pytest.approx(p.kp1 * 0.001 / p.delta_x - p.kd1 * p.kc * 0.1)
    assert xddot_ref == pytest.approx(p.kp2 * (xdot_ref - 0.1) / p.delta_xdot)


def test_torso_recovery_coefficient_ramps(controller: BalanceController) -> None:
    t = controller.config.sliding.torso
    assert torso_recovery_coefficient(t.rho_E + 1, 0.0, t) == (0.0, 1.0)
    assert torso_recovery_coefficient(t.rho_E - t.delta_rho_E, 0.0, t) == (1.0, 1.0)
    bE, bU = torso_recovery_coefficient(t.rho_E - t.delta_rho_E / 2, t.rho_U - t.delta_rho_U / 4, t)
    assert bE == pytest.approx(0.5) and bU == pytest.approx(0.25)
    assert equilibrium_offset(0.0, 0.0, 1.0, t) == 0.0
    assert equilibrium_offset(1.0, 0.0, 1.0, t) == pytest.approx(t.beta_theta)  # saturated, torso back
    assert equilibrium_offset(0.0, 0.0, 0.0, t) == 0.0


def test_friction_estimator_and_switch(controller: BalanceController) -> None:
    cfg = controller.config
    est = FrictionEstimator(cfg.friction, 26.9, 9.81, 1e-3)
    for _ in range(200):
        mu = est.update(-0.3 * 264.0, 264.0)
    assert mu == pytest.approx(0.3, abs=1e-6)
    assert est.update(-10.0, 1.0) == mu and not est.valid  # F_y too small: held
    assert est.update(np.nan, 264.0) == mu
    sw = ModeSwitch(cfg.switch)
    assert not sw.update(1.0, 0.0)
    assert not sw.update(0.0, 0.1)
    assert sw.update(0.0, 0.1 + cfg.switch.stop_time) and sw.mode is Mode.STANDING
    assert not sw.update(0.5 * (cfg.switch.stop_speed + cfg.switch.slip_speed), 0.2)  # hysteresis
    assert sw.update(2 * cfg.switch.slip_speed, 0.3) and sw.mode is Mode.SLIDING
    assert sw.update(1.0, 0.4, prepare=True) and sw.mode is Mode.STOPPING


# --------------------------------------------------------------- closed loop
def _run(model: BipedModel, q, v, duration: float, mode=Mode.SLIDING, overrides=None) -> tuple[RunLog, object]:
    ctrl = BalanceController(model, load_config(overrides=overrides or {}), mode=mode)
    ctrl.reset(mode=mode, mu=MU)
    sim = ReferenceSimulator(model, MU)
    sim.reset(q, v)
    return run_closed_loop(ctrl, sim, duration), sim


@pytest.fixture(scope="module")
def slide_log(model: BipedModel) -> RunLog:
    posture = balanced_posture(model, 0.0, 0.0, mu=MU)
    q, v = release_state(model, posture, 5.0)
    v[2] = 0.5  # a torso rate at release, so that there is something to balance
    log, _ = _run(model, q, v, 7.0)
    return log


@pytest.mark.slow
def test_slide_from_release_posture_stops_and_stays_balanced(model: BipedModel, slide_log: RunLog) -> None:
    log = slide_log
    assert log.fall_reason is None and len(log.records) == 7000
    mode = log.column("mode")
    assert not np.any(log.column("fallback"))
    # the foot stops near v0 / (mu g) = 3.4 s, and the mode switches to standing once
    i_stand = int(np.argmax(mode == "standing"))
    t_stand = log.t[i_stand]
    assert 3.0 < t_stand < 3.8
    assert np.all(mode[i_stand:] == "standing")
    # the switch comes as the foot speed falls below stop_speed; standing after the slide, the QP may ask for
    # more friction than the ground's 0.15 (the cone of controller.friction.slid_mu, 0.225), and the foot creeps
    # by under a millimetre, well under the slip speed, before it sticks within 0.3 s and stays stuck
    speeds = np.abs(log.column("foot_speed")[i_stand:])
    assert speeds[0] < load_config().switch.stop_speed
    assert np.max(speeds) < 0.2 * load_config().switch.slip_speed
    assert np.max(speeds[300:]) < 1e-5
    creep = [model.contact_point(qk)[0] for qk in log.q[i_stand:]]
    assert np.ptp(creep) < 1e-3
    foot_x = np.array([qk[0] for qk in log.q[i_stand + 50 :]])  # any slip would move the hip with the foot
    assert np.ptp(foot_x) < 0.2  # the robot stands where it stopped (hip sway only)
    theta = np.degrees(log.theta)
    assert np.max(np.abs(theta)) < 60.0
    assert abs(theta[-1]) < 5.0  # torso upright again
    # U tracks U_ref while sliding (after the release transient)
    sl = (mode == "sliding") & (log.t > 0.5)
    err = np.abs(log.column("U") - log.column("U_ref"))[sl]
    assert np.max(err) < 0.005
    F = np.array(log.force)
    mg = 26.9 * 9.81
    assert np.all(F[1:, 1] > 0.5 * mg - 1.0) and np.all(F[1:, 1] < 2.5 * mg + 1.0)


@pytest.mark.slow
def test_E_decays_as_eqs_1_and_2_predict(model: BipedModel) -> None:
    posture = balanced_posture(model, 0.0, 0.0, mu=MU)
    q, v = release_state(model, posture, 5.0)
    v[2] = 0.8
    no_torso = {"sliding.torso.beta_theta": 0.0, "sliding.torso.beta_thetadot": 0.0}
    log, _ = _run(model, q, v, 1.5, overrides=no_torso)
    assert np.all(log.column("delta_U") == 0.0)
    E = log.column("E")
    U = log.column("U")
    P = np.array([f[1] for f in log.force])
    P[0] = model.total_mass * model.gravity
    dt = 1e-3
    # Eq. (1): E(t) = E(0) + int U P dt, with the simulator's measured F_y as P.
    E_int = E[0] + np.concatenate([[0.0], np.cumsum(U[:-1] * P[1:] * dt)])
    assert np.max(np.abs(E - E_int)) < 0.005 * abs(E[0])
    # Eqs. (1)-(2): once U has caught up with U_ref (the PD starts from U = 0), U = -eps E gives
    # E(t) = E(t1) exp(-eps int_t1^t P dt); the PD's tracking lag is the remaining difference.
    eps = load_config().sliding.epsilon
    i1 = int(np.argmax(np.abs(U - log.column("U_ref")) < 1e-3))
    assert 0 < i1 < 300
    pred = E[i1] * np.exp(-eps * np.concatenate([[0.0], np.cumsum(P[i1:-1] * dt)]))
    assert np.max(np.abs(E[i1:] - pred)) < 0.15 * abs(E[i1])
    assert abs(E[1000]) < 0.01 * abs(E[0])


@pytest.mark.slow
def test_standing_recovery_from_com_offset(model: BipedModel) -> None:
    posture = balanced_posture(model, 0.0, 0.02, mu=0.0)
    q, v = release_state(model, posture, 0.0)
    log, sim = _run(model, q, v, 6.0, mode=Mode.STANDING)
    assert log.fall_reason is None
    assert np.all(log.column("mode") == "standing")
    assert sim.contact.sticking
    foot_x = np.array([model.contact_point(qk)[0] for qk in log.q])
    assert np.max(np.abs(foot_x - foot_x[0])) < 1e-6  # no slip
    F = np.array(log.force)[1:]
    assert np.all(np.abs(F[:, 0]) <= MU * F[:, 1] + 1e-9)
    U = log.column("U")
    assert abs(U[0] + 0.02) < 1e-9
    # After the first second U follows the torso feedback's U_ref (Eqs. 21-25), within that feedback's
    # authority (beta_theta + beta_thetadot and the integral term's bound), and ends at the foot.
    torso = load_config().standing.torso
    U_ref = log.column("U_ref")
    assert np.max(np.abs(U[1000:] - U_ref[1000:])) < 0.002
    assert np.max(np.abs(U_ref)) <= torso.beta_theta + torso.beta_thetadot + torso.integral_max + 1e-12
    assert abs(U[-1]) < 0.001
    theta = np.degrees(log.theta)
    assert 20.0 < np.max(np.abs(theta)) < 90.0
    assert abs(theta[-1]) < 10.0


@pytest.mark.slow
def test_same_inputs_same_log(model: BipedModel) -> None:
    posture = balanced_posture(model, 0.2, 0.0, mu=MU)
    q, v = release_state(model, posture, 2.0)
    a, _ = _run(model, q, v, 0.3)
    b, _ = _run(model, q, v, 0.3)
    assert [r.as_dict() for r in a.records] == [r.as_dict() for r in b.records]
    assert all(np.array_equal(x, y) for x, y in zip(a.q, b.q, strict=True))
    assert all(math.isfinite(x) for r in a.records for x in r.tau)


def test_constructor_errors(model: BipedModel) -> None:
    from biped_slide.errors import BipedSlideError

    with pytest.raises(BipedSlideError, match=r"equation 'sliding' needs|not parameters of equation 'sliding'"):
        BalanceController(model, load_config(overrides={"sliding.parameters.omega": 3.0}))
    with pytest.raises(BipedSlideError, match=r"dt must be a positive number of seconds, got 0\.0"):
        BalanceController(model, dt=0.0)


def test_stopping_mode_uses_standing_equation_with_sliding_contact(model: BipedModel) -> None:
    posture = balanced_posture(model, 0.0, 0.0, mu=MU)
    q, v = release_state(model, posture, 0.3)  # 0.3 m/s at 1.47 m/s^2: 0.2 s from the stop
    ctrl = BalanceController(model)
    ctrl.reset(mu=MU)
    _, rec = ctrl.step(q, v, _force(model, MU), 0.0)
    assert rec.mode == "stopping" and rec.switched and rec.qp_ok
    assert rec.U == pytest.approx(-model.com_relative(q)[0], abs=1e-12)  # U_st = -x_com, Eq. (19)
    assert rec.fx_pred == pytest.approx(-rec.mu_used * rec.fy_pred, abs=1e-9)  # sliding contact


def test_the_standing_cone_takes_slid_mu_once_the_ground_is_read(model: BipedModel) -> None:
    """Eq. (51)'s cone: friction_margin mu_0 on ground not yet read (a robot that starts standing, Section 4.3), and
    friction_margin slid_mu once the foot has slid (the ground's friction estimated); slid_mu 0 is mu_0 always."""
    fr = load_config().friction
    assert standing_friction(fr, False) == pytest.approx(0.9 * 0.15)
    assert standing_friction(fr, True) == pytest.approx(0.9 * 0.25)
    paper = load_config(departures=False).friction
    assert paper.slid_mu == 0.0 and standing_friction(paper, True) == standing_friction(paper, False)
    ground = GroundEstimate(load_config().ground, 1e-3)
    assert not ground.read
    ground.update(0.1, 0.0, 0.15, True)  # slower than slope_speed: nothing is read
    assert not ground.read
    ground.update(1.0, 0.0, 0.15, True)
    assert ground.read and ground.mu == pytest.approx(0.15)
    with pytest.raises(ConfigError, match=r"controller\.friction\.slid_mu"):
        load_config(overrides={"controller.friction.slid_mu": -0.1})
