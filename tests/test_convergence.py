"""Convergence equations: Eq. (1) against the model's dynamics, derived terms against finite differences."""

from __future__ import annotations

import casadi as ca
import numpy as np
import pytest

from biped_slide.convergence import Contact, ConvergenceEquation, PostureSymbols
from biped_slide.errors import BipedSlideError
from biped_slide.model import BipedModel
from tests.conftest import random_states


def test_shipped_equations_satisfy_eq_1(model: BipedModel, sliding, standing) -> None:
    for eq in (sliding, standing):
        report = eq.verify(model, n_states=300, seed=7)
        assert report.passed, str(report)
        assert report.max_residual <= 1e-9
        assert "passed" in str(report)


def test_wrong_equation_is_rejected(model: BipedModel, symbols: PostureSymbols) -> None:
    s = symbols
    mu = ca.SX.sym("mu")
    # Friction sign flipped in U: dE/dt = U P no longer holds.
    wrong = ConvergenceEquation(
        "wrong_sign",
        s,
        E=s.L_c,
        U=mu * s.y_com - s.x_com,
        P=s.m * (s.ydd_com + s.g),
        contact=Contact.SLIDING,
        parameters={"mu": mu},
        friction_parameter="mu",
    )
    report = wrong.verify(model, n_states=50)
    assert not report.passed and report.max_residual > 1e-3
    assert "FAILED" in str(report) and report.worst_state["q"]


def test_standing_equation_fails_under_sliding(model: BipedModel, symbols: PostureSymbols, standing) -> None:
    # The standing terms under a sliding contact: the identity must break.
    mu = ca.SX.sym("mu")
    moved = ConvergenceEquation(
        "standing_as_sliding",
        symbols,
        E=standing.E,
        U=standing.U,
        P=standing.P,
        contact=Contact.SLIDING,
        parameters={"mu": mu},
        friction_parameter="mu",
    )
    assert not moved.verify(model, n_states=30).passed


def test_sliding_P_is_the_vertical_contact_force(model: BipedModel, sliding) -> None:
    # Eq. (12): P_sl = F_y of the constrained dynamics; Eq. (9): dL_c/dt = U_sl F_y.
    rng = np.random.default_rng(11)
    for q, v in random_states(11, 20):
        mu = rng.uniform(-0.2, 0.4)
        tau = rng.uniform(-40, 40, 2)
        qdd, F = sliding.contact_dynamics(model, q, v, tau, {"mu": mu})
        terms = sliding.evaluate(q[2:], v[2:], mu=mu)
        P = float(terms.J_P @ qdd[2:] + terms.P0)
        assert P == pytest.approx(F[1], rel=1e-10)
        assert F[0] == pytest.approx(-mu * F[1], rel=1e-12)
        # Newton: the CoM acceleration is F/m - g (independent of the equation's symbols).
        h = 1e-4
        acom = model.com(q + h * v + 0.5 * h * h * qdd) - 2 * model.com(q) + model.com(q - h * v + 0.5 * h * h * qdd)
        acom /= h * h
        np.testing.assert_allclose(acom, F / model.total_mass - [0, model.gravity], atol=1e-5)


def test_standing_foot_stays_fixed(model: BipedModel, standing) -> None:
    rng = np.random.default_rng(5)
    for q, v in random_states(5, 10):
        qdd, _ = standing.contact_dynamics(model, q, v, rng.uniform(-40, 40, 2), {})
        acc = model.contact_point_jacobian(q) @ qdd + model.contact_point_drift(q, v)
        np.testing.assert_allclose(acc, 0.0, atol=1e-10)


def test_standing_E_is_angular_momentum_about_contact_point(model: BipedModel, standing) -> None:
    # E_st (Eq. 18) = L_c + m (x yd - y xd): with the base at rest this is the
    # angular momentum about the (fixed) contact point, computed here from Pinocchio.
    for q, v in random_states(8, 10):
        qp, dqp = q[2:], v[2:]
        v_fixed = v.copy()
        # choose the base velocity so the contact point is at rest
        Jp = model.contact_point_jacobian(q)
        v_fixed[:2] = np.linalg.solve(Jp[:, :2], -Jp[:, 2:] @ dqp)
        rel = model.com_relative(q)
        vcom = model.com_relative_jacobian(q) @ dqp
        expected = model.centroidal_angular_momentum(q, v_fixed) + model.total_mass * (
            rel[0] * vcom[1] - rel[1] * vcom[0]
        )
        assert float(standing.evaluate(qp, dqp).E) == pytest.approx(expected, rel=1e-12)


def _fd_gradient(f, x: np.ndarray, h: float = 1e-6) -> np.ndarray:
    return np.array([(f(x + h * e) - f(x - h * e)) / (2 * h) for e in np.eye(len(x))]).T


@pytest.mark.parametrize("name", ["sliding", "standing"])
def test_derived_terms_against_finite_differences(name: str, request: pytest.FixtureRequest) -> None:
    eq: ConvergenceEquation = request.getfixturevalue(name)
    params = {"mu": 0.15} if name == "sliding" else {}
    for q, v in random_states(21, 10):
        qp, dqp = q[2:], v[2:]
        t = eq.evaluate(qp, dqp, **params)

        def term(key: str, x: np.ndarray, y: np.ndarray = dqp) -> np.ndarray:
            return np.ravel(getattr(eq.evaluate(x, y, **params), key))

        # J_U = dU/dqp (Eq. 5) and Jdot_U qd = d/dt(J_U) qd (Eq. 35)
        np.testing.assert_allclose(t.J_U.ravel(), _fd_gradient(lambda x: term("U", x), qp).ravel(), atol=1e-8)
        dJU = (term("J_U", qp + 1e-6 * dqp) - term("J_U", qp - 1e-6 * dqp)) / 2e-6
        assert float(t.Jdot_U_dqp) == pytest.approx(float(dJU @ dqp), abs=1e-7)
        # E = J_E qd (Eq. 1) and Jdot_E qd
        assert float(t.E) == pytest.approx(float(t.J_E @ dqp), abs=1e-12)
        dJE = (term("J_E", qp + 1e-6 * dqp) - term("J_E", qp - 1e-6 * dqp)) / 2e-6
        assert float(t.Jdot_E_dqp) == pytest.approx(float(dJE @ dqp), abs=1e-6)


def test_model_drifts_against_finite_differences(model: BipedModel) -> None:
    h = 1e-6
    for q, v in random_states(4, 10):
        for jac, drift in (
            (model.contact_point_jacobian, model.contact_point_drift),
            (model.com_relative_jacobian, model.com_relative_drift),
        ):
            dJ = (jac(q + h * v) - jac(q - h * v)) / (2 * h)
            cols = v if dJ.shape[1] == 5 else v[2:]
            np.testing.assert_allclose(drift(q, v), dJ @ cols, atol=1e-7)


def test_material_contact_drift_is_its_acceleration(model: BipedModel) -> None:
    # The material point is fixed in the calf: integrate its velocity J(q) v along a
    # motion with qdd = 0 and compare the finite-difference acceleration with the drift.
    r = model.foot_radius
    for q, v in random_states(9, 5):
        h = 1e-5

        def material_position(t: float, q0: np.ndarray = q, v0: np.ndarray = v) -> np.ndarray:
            # position at time t of the calf point that is the contact point at t = 0
            qt = q0 + t * v0
            phi0, phit = q0[2:].sum(), qt[2:].sum()
            centre = model.contact_point(qt) + [0.0, r]
            rot = np.array([[np.cos(phit - phi0), -np.sin(phit - phi0)], [np.sin(phit - phi0), np.cos(phit - phi0)]])
            return centre + rot @ np.array([0.0, -r])

        acc = (material_position(h) - 2 * material_position(0.0) + material_position(-h)) / h**2
        vel = (material_position(h) - material_position(-h)) / (2 * h)
        np.testing.assert_allclose(vel, model.contact_jacobian(q) @ v, atol=1e-8)
        np.testing.assert_allclose(acc, model.contact_drift(q, v), atol=1e-5)


# ------------------------------------------------------------ bad equations
def test_structural_errors(symbols: PostureSymbols) -> None:
    s = symbols
    with pytest.raises(BipedSlideError, match="U of equation 'u_dd' must not depend on ddqp"):
        ConvergenceEquation("u_dd", s, E=s.L_c, U=s.xdd_com, P=ca.SX(1.0), contact=Contact.STANDING)
    # U with a velocity term is tracked in velocity (order 1); E may be nonlinear in dqp
    assert ConvergenceEquation("u_dqp", s, E=s.L_c, U=s.dqp[0], P=ca.SX(1.0), contact=Contact.STANDING).order == 1
    assert ConvergenceEquation("e_sq", s, E=s.L_c**2, U=-s.x_com, P=ca.SX(1.0), contact=Contact.STANDING).order == 2
    with pytest.raises(BipedSlideError, match="must not depend on ddqp"):
        ConvergenceEquation("e_dd", s, E=s.ddqp[0], U=-s.x_com, P=ca.SX(1.0), contact=Contact.STANDING)
    with pytest.raises(BipedSlideError, match="P of equation 'p_sq' must be affine"):
        ConvergenceEquation("p_sq", s, E=s.L_c, U=-s.x_com, P=s.ydd_com**2, contact=Contact.STANDING)
    with pytest.raises(BipedSlideError, match="needs friction_parameter"):
        ConvergenceEquation("nomu", s, E=s.L_c, U=-s.x_com, P=ca.SX(1.0), contact=Contact.SLIDING)
    with pytest.raises(BipedSlideError, match="must be an identifier"):
        ConvergenceEquation("not valid", s, E=s.L_c, U=-s.x_com, P=ca.SX(1.0), contact=Contact.STANDING)


def test_parameter_errors(sliding, model: BipedModel) -> None:
    with pytest.raises(BipedSlideError, match=r"needs parameter\(s\) \['mu'\]"):
        sliding.evaluate(np.zeros(3), np.zeros(3))
    with pytest.raises(BipedSlideError, match=r"unknown parameter\(s\) \['nu'\]"):
        sliding.evaluate(np.zeros(3), np.zeros(3), mu=0.1, nu=1.0)
    with pytest.raises(BipedSlideError, match="n_states must be >= 1"):
        sliding.verify(model, n_states=0)
