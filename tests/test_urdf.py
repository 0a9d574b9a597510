"""The shipped URDF against the paper's Table 1 (and the structure the issue fixes)."""

from __future__ import annotations

import xml.etree.ElementTree as ET

import numpy as np
import pytest

from biped_slide.model import BipedModel, default_urdf_path

# Table 1 of the paper: mass (kg), inertia (kg m^2), length (m).
TABLE_1 = {
    "torso": (15.6, 0.49, 0.40),
    "thigh": (6.8, 0.11, 0.33),
    "calf": (4.5, 0.09, 0.33),
}


@pytest.fixture(scope="module")
def urdf() -> ET.Element:
    return ET.parse(default_urdf_path()).getroot()


def _link(root: ET.Element, name: str) -> ET.Element:
    return next(link for link in root.iter("link") if link.get("name") == name)


def _joint(root: ET.Element, name: str) -> ET.Element:
    return next(j for j in root.iter("joint") if j.get("name") == name)


@pytest.mark.parametrize("link", sorted(TABLE_1))
def test_masses_and_inertias_match_table_1(urdf: ET.Element, link: str) -> None:
    mass, inertia, _ = TABLE_1[link]
    inertial = _link(urdf, link).find("inertial")
    assert float(inertial.find("mass").get("value")) == mass
    # The sagittal (pitch) axis is URDF y: iyy is the planar inertia.
    assert float(inertial.find("inertia").get("iyy")) == inertia


def test_lengths_match_table_1(urdf: ET.Element) -> None:
    # Thigh length: hip to knee; calf length: knee to the foot-sphere centre.
    knee = np.array(_joint(urdf, "knee").find("origin").get("xyz").split(), dtype=float)
    foot = np.array(_joint(urdf, "foot_joint").find("origin").get("xyz").split(), dtype=float)
    assert np.linalg.norm(knee) == pytest.approx(TABLE_1["thigh"][2], abs=1e-15)
    assert np.linalg.norm(foot) == pytest.approx(TABLE_1["calf"][2], abs=1e-15)
    # Torso length: the visual box's height, with the CoM at its midpoint above the hip.
    size = np.array(_link(urdf, "torso").find("visual/geometry/box").get("size").split(), dtype=float)
    assert size[2] == pytest.approx(TABLE_1["torso"][2], abs=1e-15)


def test_com_at_link_midpoints(urdf: ET.Element) -> None:
    for link, (_, _, length) in TABLE_1.items():
        xyz = np.array(_link(urdf, link).find("inertial/origin").get("xyz").split(), dtype=float)
        sign = 1.0 if link == "torso" else -1.0
        np.testing.assert_allclose(xyz, [0.0, 0.0, sign * length / 2], atol=1e-15)


def test_pinocchio_parses_table_1(model: BipedModel) -> None:
    assert model.total_mass == pytest.approx(26.9, abs=1e-12)
    masses = {j.name: j.mass for j in model.joints}
    assert masses == {"base_x": 0.0, "base_z": 0.0, "theta": 15.6, "hip": 6.8, "knee": 4.5}
    inertias = {j.name: j.inertia[1, 1] for j in model.joints[2:]}
    assert inertias == pytest.approx({"theta": 0.49, "hip": 0.11, "knee": 0.09})


def test_configuration_is_q_b_then_q_p(model: BipedModel) -> None:
    assert model.nq == 5 and model.model.nv == 5
    assert [j.name for j in model.joints] == ["base_x", "base_z", "theta", "hip", "knee"]
    assert [j.kind for j in model.joints] == ["prismatic", "prismatic", "revolute", "revolute", "revolute"]
    # Wide limits, no continuous joints.
    assert np.all(model.model.upperPositionLimit[2:] >= 100.0)


def test_only_hip_and_knee_are_actuated(model: BipedModel) -> None:
    B = model.actuation_matrix()
    np.testing.assert_array_equal(B, np.array([[0, 0], [0, 0], [0, 0], [1, 0], [0, 1]], dtype=float))
    with pytest.raises(ValueError):
        B[0, 0] = 1.0  # read-only


def test_foot_sphere(model: BipedModel) -> None:
    assert model.foot_radius == 0.02
    # Straight posture: hip at the origin, contact point 0.66 m + r below it.
    np.testing.assert_allclose(model.contact_point(np.zeros(5)), [0.0, -0.68], atol=1e-15)
