"""The sign conventions documented in docs/conventions.md, checked on the model."""

from __future__ import annotations

import numpy as np
import pinocchio as pin

from biped_slide.conventions import NORMAL, PLANE
from biped_slide.model import BipedModel


def _point(model: BipedModel, q: np.ndarray, joint: str, local: list[float]) -> np.ndarray:
    pin.forwardKinematics(model.model, model.data, q)
    oMi = model.data.oMi[model.model.getJointId(joint)]
    return PLANE @ (oMi.rotation @ np.array(local) + oMi.translation)


def test_normal_is_minus_y() -> None:
    np.testing.assert_array_equal(NORMAL, [0.0, -1.0, 0.0])


def test_positive_theta_tilts_torso_backwards(model: BipedModel) -> None:
    q = np.array([0.0, 0.0, 0.3, 0.0, 0.0])
    top = _point(model, q, "theta", [0, 0, 0.4])
    np.testing.assert_allclose(top, [-0.4 * np.sin(0.3), 0.4 * np.cos(0.3)], atol=1e-15)


def test_positive_hip_swings_foot_forward_negative_knee_back(model: BipedModel) -> None:
    assert model.contact_point(np.array([0, 0, 0, 0.3, 0]))[0] > 0
    q = np.array([0, 0, 0, 0.0, -0.5])
    assert model.contact_point(q)[0] < 0
    knee = _point(model, q, "knee", [0, 0, 0])
    np.testing.assert_allclose(knee, [0.0, -0.33], atol=1e-15)


def test_counter_clockwise_spin_has_positive_momentum(model: BipedModel) -> None:
    # The whole robot rotating counter-clockwise (theta rate > 0, base chosen so the
    # CoM is at rest) has L_c = sum of I_i * omega > 0.
    q = np.array([0.0, 0.0, 0.0, 0.4, -0.8])
    v = np.array([0.0, 0.0, 1.0, 0.0, 0.0])
    Jc = pin.jacobianCenterOfMass(model.model, model.data, q)
    v[:2] = -np.linalg.solve((PLANE @ Jc)[:, :2], (PLANE @ Jc)[:, 2:] @ v[2:])
    assert model.centroidal_angular_momentum(q, v) > 0.49 + 0.11 + 0.09


def test_gravity_pulls_down(model: BipedModel) -> None:
    G = model.gravity_vector(np.zeros(5))
    assert G[1] == np.float64(model.total_mass * 9.81) and G[0] == 0.0
