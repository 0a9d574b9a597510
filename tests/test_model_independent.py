"""BipedModel against an independent, from-scratch NumPy derivation of the Table 1 robot.

The Pinocchio model (:class:`biped_slide.model.BipedModel`) supplies the terms of
the Euler-Lagrange equation, paper Eq. (38),

    D(q) qdd + C(q, qd) qd + G(q) = B tau + J(q)^T F,

and the quantities of the centroidal dynamics, paper Eq. (6): the CoM relative
to the contact point (x_com, y_com), its Jacobians/drifts, and the centroidal
angular momentum L_c.  This module re-derives all of them here, by hand, from
the Table 1 numbers and the documented planar geometry only; the URDF and
Pinocchio are never consulted for the reference.

Reference geometry (paper plane: x forward, y up, angles counter-clockwise):

* q = [x_b, y_b, theta, q1, q2]; (x_b, y_b) is the hip.
* absolute link angles phi0 = theta, phi1 = theta + q1, phi2 = theta + q1 + q2;
  u(phi) = (-sin phi, cos phi) points up a torso, d(phi) = (sin phi, -cos phi)
  down a leg link.
* torso CoM = hip + 0.20 u(phi0); thigh CoM = hip + 0.165 d(phi1);
  knee = hip + 0.33 d(phi1); calf CoM = knee + 0.165 d(phi2);
  foot-sphere centre = knee + 0.33 d(phi2); contact point = centre - (0, r).

Derivatives in the reference.  Point Jacobians are analytic (every point is the
hip plus a sum of a_k * u/d(phi_k)).  Every further derivative (dD/dq, Jdot,
dV/dq) is taken by the *complex-step* method, f'(x) = Im f(x + i h) / h with
h = 1e-30, which has no subtractive cancellation and is exact to round-off, so
the model can be compared with the reference at ~1e-12 relative.  The analytic
Jacobians and the complex-step derivatives are themselves checked against real
central finite differences (h = 1e-6, ~1e-8 relative accuracy; tolerance 1e-6).

Physical-law checks use the model alone: D symmetric positive definite,
Ddot - 2C skew-symmetric, the power balance d/dt(T + V) = qd . B tau of
unconstrained motion, the gravity vector's base entries, and the drifts against
central finite differences of the model's own Jacobians (tolerance 1e-6
relative to the magnitude of the compared quantity, floored at 1).
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np
import pytest

from biped_slide.model import BipedModel

# ------------------------------------------------------------- Table 1 data
GRAVITY = 9.81
FOOT_RADIUS = 0.02
#: (mass kg, inertia about CoM kg m^2) of torso, thigh, calf.
MASSES = np.array([15.6, 6.8, 4.5])
INERTIAS = np.array([0.49, 0.11, 0.09])
TOTAL_MASS = 26.9

#: d(phi_k)/dq for the absolute angles of torso, thigh, calf.
ANGLE_ROWS = np.array(
    [
        [0.0, 0.0, 1.0, 0.0, 0.0],
        [0.0, 0.0, 1.0, 1.0, 0.0],
        [0.0, 0.0, 1.0, 1.0, 1.0],
    ]
)

#: A point is hip + a0 u(phi0) + a1 d(phi1) + a2 d(phi2); these are its (a0, a1, a2).
TORSO_COM = (0.20, 0.0, 0.0)
THIGH_COM = (0.0, 0.165, 0.0)
KNEE = (0.0, 0.33, 0.0)
CALF_COM = (0.0, 0.33, 0.165)
FOOT_CENTRE = (0.0, 0.33, 0.33)
LINK_COMS = (TORSO_COM, THIGH_COM, CALF_COM)

RHO = np.array([0.0, -FOOT_RADIUS])  # sphere centre -> lowest point

# -------------------------------------------------------------- tolerances
CLOSED_FORM_RTOL = 1e-12  # closed form / complex step vs Pinocchio
FD_STEP = 1e-6  # real central finite differences
FD_RTOL = 1e-6
CS_STEP = 1e-30  # complex step

N_STATES = 20
STATE_SEED = 20210
TORQUE_SEED = 38


def _random_states(seed: int, n: int) -> list[tuple[np.ndarray, np.ndarray]]:
    rng = np.random.default_rng(seed)
    states = []
    for _ in range(n):
        q = np.concatenate([rng.uniform(-2.0, 2.0, 2), rng.uniform(-1.5, 1.5, 3)])
        v = rng.uniform(-3.0, 3.0, 5)
        states.append((q, v))
    return states


STATES = _random_states(STATE_SEED, N_STATES)
STATE_IDS = [f"state{i}" for i in range(N_STATES)]
TORQUES = np.random.default_rng(TORQUE_SEED).uniform(-50.0, 50.0, (N_STATES, 2))

state_params = pytest.mark.parametrize(("q", "v"), STATES, ids=STATE_IDS)


# ------------------------------------------------------ reference kinematics
def _directions(q: np.ndarray) -> tuple[list[np.ndarray], list[np.ndarray]]:
    """[u(phi0), d(phi1), d(phi2)] and their derivatives w.r.t. their own angle."""
    phi = ANGLE_ROWS @ q
    s, c = np.sin(phi), np.cos(phi)
    dirs = [np.array([-s[0], c[0]]), np.array([s[1], -c[1]]), np.array([s[2], -c[2]])]
    ddirs = [np.array([-c[0], -s[0]]), np.array([c[1], s[1]]), np.array([c[2], s[2]])]
    return dirs, ddirs


def ref_point(q: np.ndarray, coeffs: tuple[float, float, float]) -> np.ndarray:
    """Plane position of the point hip + sum a_k dir_k(phi_k)."""
    dirs, _ = _directions(q)
    return q[:2] + sum(a * e for a, e in zip(coeffs, dirs, strict=True))


def ref_point_jacobian(q: np.ndarray, coeffs: tuple[float, float, float]) -> np.ndarray:
    """Analytic 2x5 Jacobian of :func:`ref_point`."""
    _, ddirs = _directions(q)
    J = np.zeros((2, 5), dtype=np.result_type(q, float))
    J[:, :2] = np.eye(2)
    for a, de, row in zip(coeffs, ddirs, ANGLE_ROWS, strict=True):
        J = J + a * np.outer(de, row)
    return J


def ref_contact_point(q: np.ndarray) -> np.ndarray:
    return ref_point(q, FOOT_CENTRE) + RHO


def ref_contact_point_jacobian(q: np.ndarray) -> np.ndarray:
    return ref_point_jacobian(q, FOOT_CENTRE)  # the offset -(0, r) is constant


def ref_com(q: np.ndarray) -> np.ndarray:
    return sum(m * ref_point(q, c) for m, c in zip(MASSES, LINK_COMS, strict=True)) / TOTAL_MASS


def ref_com_jacobian(q: np.ndarray) -> np.ndarray:
    return sum(m * ref_point_jacobian(q, c) for m, c in zip(MASSES, LINK_COMS, strict=True)) / TOTAL_MASS


def _rotation(a: np.ndarray) -> np.ndarray:
    return np.array([[np.cos(a), -np.sin(a)], [np.sin(a), np.cos(a)]])


def _rotation_derivative(a: np.ndarray) -> np.ndarray:
    return np.array([[-np.sin(a), -np.cos(a)], [np.cos(a), -np.sin(a)]])


def ref_material_jacobian(q: np.ndarray, q_ref: np.ndarray) -> np.ndarray:
    """Jacobian of the calf's body-fixed point that lies at the contact point when q = q_ref.

    That point is P(q) = foot_centre(q) + R(phi2(q) - phi2(q_ref)) rho.
    """
    a = ANGLE_ROWS[2] @ q - ANGLE_ROWS[2] @ q_ref
    return ref_point_jacobian(q, FOOT_CENTRE) + np.outer(_rotation_derivative(a) @ RHO, ANGLE_ROWS[2])


def ref_mass_matrix(q: np.ndarray) -> np.ndarray:
    """D = sum m_i Jv_i^T Jv_i + I_i Jw_i^T Jw_i (Jw_i = d phi_i / dq)."""
    D = np.zeros((5, 5), dtype=np.result_type(q, float))
    for m, inertia, coeffs, row in zip(MASSES, INERTIAS, LINK_COMS, ANGLE_ROWS, strict=True):
        Jv = ref_point_jacobian(q, coeffs)
        D = D + m * Jv.T @ Jv + inertia * np.outer(row, row)
    return D


def ref_potential(q: np.ndarray) -> np.ndarray:
    """V = sum m_i g y_i."""
    return GRAVITY * sum(m * ref_point(q, c)[1] for m, c in zip(MASSES, LINK_COMS, strict=True))


def ref_kinetic(q: np.ndarray, v: np.ndarray) -> float:
    """T = sum 0.5 m_i |v_i|^2 + 0.5 I_i phidot_i^2, straight from the link velocities."""
    T = 0.0
    for m, inertia, coeffs, row in zip(MASSES, INERTIAS, LINK_COMS, ANGLE_ROWS, strict=True):
        vi = ref_point_jacobian(q, coeffs) @ v
        T += 0.5 * m * float(vi @ vi) + 0.5 * inertia * float(row @ v) ** 2
    return T


def ref_centroidal_angular_momentum(q: np.ndarray, v: np.ndarray) -> float:
    """L_c = sum I_i phidot_i + m_i cross2(c_i - c, v_i - v_c)."""
    c, vc = ref_com(q), ref_com_jacobian(q) @ v
    L = 0.0
    for m, inertia, coeffs, row in zip(MASSES, INERTIAS, LINK_COMS, ANGLE_ROWS, strict=True):
        r = ref_point(q, coeffs) - c
        w = ref_point_jacobian(q, coeffs) @ v - vc
        L += inertia * float(row @ v) + m * float(r[0] * w[1] - r[1] * w[0])
    return L


# --------------------------------------------------------------- derivatives
def complex_step(f: Callable[[np.ndarray], np.ndarray], q: np.ndarray, direction: np.ndarray) -> np.ndarray:
    """Directional derivative of a real-analytic f at q along direction, exact to round-off."""
    return np.imag(f(q + 1j * CS_STEP * direction)) / CS_STEP


def central_difference(f: Callable[[np.ndarray], np.ndarray], q: np.ndarray, direction: np.ndarray) -> np.ndarray:
    """Directional derivative by real central differences, step FD_STEP."""
    return (np.asarray(f(q + FD_STEP * direction)) - np.asarray(f(q - FD_STEP * direction))) / (2.0 * FD_STEP)


def ref_coriolis_vector(q: np.ndarray, v: np.ndarray) -> np.ndarray:
    """C v = Ddot v - 0.5 d(v^T D v)/dq (Lagrange's equation)."""
    D_dot = complex_step(ref_mass_matrix, q, v)
    grad = np.array([complex_step(lambda x: v @ ref_mass_matrix(x) @ v, q, e) for e in np.eye(5)])
    return D_dot @ v - 0.5 * grad


def ref_gravity_vector(q: np.ndarray) -> np.ndarray:
    return np.array([complex_step(ref_potential, q, e) for e in np.eye(5)])


def ref_contact_point_drift(q: np.ndarray, v: np.ndarray) -> np.ndarray:
    return complex_step(ref_contact_point_jacobian, q, v) @ v


def ref_contact_drift(q: np.ndarray, v: np.ndarray) -> np.ndarray:
    """Acceleration at qdd = 0 of the calf's material point at the contact point."""
    return complex_step(lambda x: ref_material_jacobian(x, q), q, v) @ v


def ref_com_relative_drift(q: np.ndarray, v: np.ndarray) -> np.ndarray:
    return complex_step(lambda x: ref_com_jacobian(x) - ref_contact_point_jacobian(x), q, v) @ v


# ------------------------------------------------------------------ helpers
def assert_close(actual: object, expected: object, rtol: float, what: str) -> None:
    """max|actual - expected| <= rtol * max(1, max|expected|)."""
    a = np.asarray(actual, dtype=float)
    e = np.asarray(expected, dtype=float)
    assert a.shape == e.shape, f"{what}: shape {a.shape} != {e.shape}"
    scale = max(1.0, float(np.max(np.abs(e))) if e.size else 1.0)
    err = float(np.max(np.abs(a - e))) if e.size else 0.0
    assert err <= rtol * scale, f"{what}: max error {err:.3e} > {rtol:.0e} * {scale:.3e}\nactual\n{a}\nexpected\n{e}"


@pytest.fixture(scope="module")
def biped() -> BipedModel:
    return BipedModel()


# ============================================ the reference is self-consistent
@state_params
def test_reference_jacobians_match_finite_differences(q: np.ndarray, v: np.ndarray) -> None:
    for coeffs in (*LINK_COMS, KNEE, FOOT_CENTRE):
        fd = np.column_stack([central_difference(lambda x, c=coeffs: ref_point(x, c), q, e) for e in np.eye(5)])
        assert_close(ref_point_jacobian(q, coeffs), fd, FD_RTOL, f"analytic Jacobian of point {coeffs}")
    fd_material = central_difference(lambda x: ref_material_jacobian(x, q), q, v) @ v
    assert_close(ref_contact_drift(q, v), fd_material, FD_RTOL, "complex-step material drift")
    assert_close(complex_step(ref_mass_matrix, q, v), central_difference(ref_mass_matrix, q, v), FD_RTOL, "Ddot")
    fd_grad = np.array([central_difference(ref_potential, q, e) for e in np.eye(5)])
    assert_close(ref_gravity_vector(q), fd_grad, FD_RTOL, "dV/dq")


@state_params
def test_reference_mass_matrix_gives_kinetic_energy(q: np.ndarray, v: np.ndarray) -> None:
    T = 0.5 * v @ ref_mass_matrix(q) @ v
    assert abs(T - ref_kinetic(q, v)) <= CLOSED_FORM_RTOL * max(1.0, T)


# ============================================================== constants
def test_table1_constants(biped: BipedModel) -> None:
    assert biped.nq == 5
    assert biped.n_posture == 3
    assert biped.total_mass == pytest.approx(TOTAL_MASS, rel=CLOSED_FORM_RTOL)
    assert float(MASSES.sum()) == pytest.approx(TOTAL_MASS, rel=CLOSED_FORM_RTOL)
    assert biped.gravity == pytest.approx(GRAVITY, rel=CLOSED_FORM_RTOL)
    assert biped.foot_radius == pytest.approx(FOOT_RADIUS, rel=CLOSED_FORM_RTOL)


def test_actuation_matrix_selects_knee_and_hip(biped: BipedModel) -> None:
    expected = np.zeros((5, 2))
    expected[3, 0] = expected[4, 1] = 1.0
    np.testing.assert_array_equal(biped.actuation_matrix(), expected)


def test_neutral_posture_by_hand(biped: BipedModel) -> None:
    """q = 0: torso straight up, leg straight down under the hip."""
    q = np.zeros(5)
    y_com = (15.6 * 0.20 - 6.8 * 0.165 - 4.5 * (0.33 + 0.165)) / 26.9
    assert_close(biped.contact_point(q), [0.0, -0.68], CLOSED_FORM_RTOL, "neutral contact point")
    assert_close(biped.com(q), [0.0, y_com], CLOSED_FORM_RTOL, "neutral CoM")
    assert_close(biped.com_relative(q), [0.0, y_com + 0.68], CLOSED_FORM_RTOL, "neutral relative CoM")
    D = biped.mass_matrix(q)
    assert_close(D[:2, :2], 26.9 * np.eye(2), CLOSED_FORM_RTOL, "neutral base mass block")
    # pitch inertia about the hip: sum I_i + m_i l_i^2
    pitch = 0.49 + 0.11 + 0.09 + 15.6 * 0.20**2 + 6.8 * 0.165**2 + 4.5 * 0.495**2
    assert D[2, 2] == pytest.approx(pitch, rel=CLOSED_FORM_RTOL)


# ======================================= model vs reference: closed-form terms
@state_params
def test_positions(biped: BipedModel, q: np.ndarray, v: np.ndarray) -> None:
    assert_close(biped.contact_point(q), ref_contact_point(q), CLOSED_FORM_RTOL, "contact_point")
    assert_close(biped.com(q), ref_com(q), CLOSED_FORM_RTOL, "com")
    assert_close(biped.com_relative(q), ref_com(q) - ref_contact_point(q), CLOSED_FORM_RTOL, "com_relative")


@state_params
def test_jacobians(biped: BipedModel, q: np.ndarray, v: np.ndarray) -> None:
    J_pc = ref_contact_point_jacobian(q)
    assert_close(biped.contact_point_jacobian(q), J_pc, CLOSED_FORM_RTOL, "contact_point_jacobian")
    assert_close(biped.contact_jacobian(q), ref_material_jacobian(q, q), CLOSED_FORM_RTOL, "contact_jacobian")
    J_rel = ref_com_jacobian(q) - J_pc
    assert_close(J_rel[:, :2], np.zeros((2, 2)), CLOSED_FORM_RTOL, "base columns of the relative-CoM Jacobian")
    assert_close(biped.com_relative_jacobian(q), J_rel[:, 2:], CLOSED_FORM_RTOL, "com_relative_jacobian")


@state_params
def test_material_and_geometric_jacobians_differ_by_rolling_term(
    biped: BipedModel, q: np.ndarray, v: np.ndarray
) -> None:
    diff = biped.contact_jacobian(q) - biped.contact_point_jacobian(q)
    expected = np.vstack([FOOT_RADIUS * ANGLE_ROWS[2], np.zeros(5)])
    assert_close(diff, expected, CLOSED_FORM_RTOL, "contact_jacobian - contact_point_jacobian")


@state_params
def test_mass_matrix(biped: BipedModel, q: np.ndarray, v: np.ndarray) -> None:
    assert_close(biped.mass_matrix(q), ref_mass_matrix(q), CLOSED_FORM_RTOL, "mass_matrix")


@state_params
def test_gravity_vector(biped: BipedModel, q: np.ndarray, v: np.ndarray) -> None:
    assert_close(biped.gravity_vector(q), ref_gravity_vector(q), CLOSED_FORM_RTOL, "gravity_vector")


@state_params
def test_coriolis(biped: BipedModel, q: np.ndarray, v: np.ndarray) -> None:
    ref = ref_coriolis_vector(q, v)
    assert_close(biped.coriolis_vector(q, v), ref, CLOSED_FORM_RTOL, "coriolis_vector")
    assert_close(biped.coriolis_matrix(q, v) @ v, ref, CLOSED_FORM_RTOL, "coriolis_matrix @ v")


@state_params
def test_drifts(biped: BipedModel, q: np.ndarray, v: np.ndarray) -> None:
    assert_close(
        biped.contact_point_drift(q, v), ref_contact_point_drift(q, v), CLOSED_FORM_RTOL, "contact_point_drift"
    )
    assert_close(biped.contact_drift(q, v), ref_contact_drift(q, v), CLOSED_FORM_RTOL, "contact_drift")
    assert_close(biped.com_relative_drift(q, v), ref_com_relative_drift(q, v), CLOSED_FORM_RTOL, "com_relative_drift")


@state_params
def test_centroidal_angular_momentum(biped: BipedModel, q: np.ndarray, v: np.ndarray) -> None:
    ref = ref_centroidal_angular_momentum(q, v)
    assert biped.centroidal_angular_momentum(q, v) == pytest.approx(ref, rel=0.0, abs=CLOSED_FORM_RTOL * max(1.0, ref))


# ================================================ physical laws, model alone
@state_params
def test_mass_matrix_symmetric_positive_definite(biped: BipedModel, q: np.ndarray, v: np.ndarray) -> None:
    D = biped.mass_matrix(q)
    assert_close(D, D.T, CLOSED_FORM_RTOL, "D - D^T")
    assert np.linalg.eigvalsh(D).min() > 0.0


@state_params
def test_ddot_minus_two_c_is_skew(biped: BipedModel, q: np.ndarray, v: np.ndarray) -> None:
    D_dot = central_difference(biped.mass_matrix, q, v)
    N = D_dot - 2.0 * biped.coriolis_matrix(q, v)
    scale = max(1.0, float(np.max(np.abs(D_dot))))
    assert float(np.max(np.abs(N + N.T))) <= FD_RTOL * scale, f"Ddot - 2C not skew:\n{N + N.T}"


@pytest.mark.parametrize(
    ("q", "v", "tau"), [(q, v, t) for (q, v), t in zip(STATES, TORQUES, strict=True)], ids=STATE_IDS
)
def test_power_balance_unconstrained(biped: BipedModel, q: np.ndarray, v: np.ndarray, tau: np.ndarray) -> None:
    """d/dt (T + V) = qd . B tau with qdd = D^-1 (B tau - C qd - G)."""
    D, B = biped.mass_matrix(q), biped.actuation_matrix()
    G = biped.gravity_vector(q)
    qdd = np.linalg.solve(D, B @ tau - biped.coriolis_vector(q, v) - G)
    D_dot = central_difference(biped.mass_matrix, q, v)
    terms = np.array([0.5 * v @ D_dot @ v, v @ D @ qdd, G @ v])
    power = v @ B @ tau
    scale = max(1.0, float(np.max(np.abs(terms))), abs(power))
    assert abs(terms.sum() - power) <= FD_RTOL * scale, f"dE/dt = {terms.sum()!r}, input power = {power!r}"


@state_params
def test_gravity_base_entries(biped: BipedModel, q: np.ndarray, v: np.ndarray) -> None:
    G = biped.gravity_vector(q)
    assert abs(G[0]) <= CLOSED_FORM_RTOL * TOTAL_MASS * GRAVITY
    assert G[1] == pytest.approx(biped.total_mass * biped.gravity, rel=CLOSED_FORM_RTOL)
    assert G[1] == pytest.approx(TOTAL_MASS * GRAVITY, rel=CLOSED_FORM_RTOL)


@state_params
def test_drifts_match_jacobian_finite_differences(biped: BipedModel, q: np.ndarray, v: np.ndarray) -> None:
    fd_pc = central_difference(biped.contact_point_jacobian, q, v) @ v
    assert_close(biped.contact_point_drift(q, v), fd_pc, FD_RTOL, "contact_point_drift vs FD")
    # d/dt(J_material) qd has no centripetal part (d phi2/dq is constant); the material point's
    # acceleration adds omega x (omega x rho) = (0, r phi2dot^2).
    fd_mat = central_difference(biped.contact_jacobian, q, v) @ v
    centripetal = np.array([0.0, FOOT_RADIUS * float(ANGLE_ROWS[2] @ v) ** 2])
    assert_close(biped.contact_drift(q, v), fd_mat + centripetal, FD_RTOL, "contact_drift vs FD")
    fd_rel = central_difference(biped.com_relative_jacobian, q, v) @ v[2:]
    assert_close(biped.com_relative_drift(q, v), fd_rel, FD_RTOL, "com_relative_drift vs FD")
