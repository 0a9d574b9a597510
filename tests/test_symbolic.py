"""The CasADi mirror equals Pinocchio's numbers (<= 1e-10) on the shipped and other planar URDFs."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from biped_slide.model import BipedModel, default_urdf_path
from biped_slide.symbolic import SymbolicModel
from biped_slide.terms import MODEL_TERM_NAMES
from tests.conftest import random_states

TOL = 1e-10


def _assert_mirror(model: BipedModel, symbolic: SymbolicModel, states: list[tuple[np.ndarray, np.ndarray]]) -> None:
    fn = symbolic.model_terms_function()
    names = [fn.name_out(i) for i in range(fn.n_out())]
    assert tuple(names) == MODEL_TERM_NAMES
    for q, v in states:
        pinocchio = vars(model.terms(q, v))
        for name, got in zip(names, (np.array(x) for x in fn(q, v)), strict=True):
            want = np.asarray(pinocchio[name]).reshape(got.shape)
            err = np.max(np.abs(got - want)) / max(1.0, np.max(np.abs(want)))
            assert err <= TOL, f"{name} differs by {err:.2e} at q={q.tolist()}, v={v.tolist()}"


def test_mirror_equals_pinocchio(model: BipedModel, symbolic: SymbolicModel) -> None:
    _assert_mirror(model, symbolic, random_states(1, 25))


def test_mirror_extra_quantities(model: BipedModel, symbolic: SymbolicModel) -> None:
    import casadi as ca

    f = ca.Function(
        "extra",
        [symbolic.q, symbolic.v],
        [symbolic.com, symbolic.contact_point, symbolic.J_contact_point, symbolic.contact_point_drift],
    )
    for q, v in random_states(2, 20):
        com, pc, Jpc, dpc = (np.array(x) for x in f(q, v))
        np.testing.assert_allclose(com.ravel(), model.com(q), atol=TOL)
        np.testing.assert_allclose(pc.ravel(), model.contact_point(q), atol=TOL)
        np.testing.assert_allclose(Jpc, model.contact_point_jacobian(q), atol=TOL)
        np.testing.assert_allclose(dpc.ravel(), model.contact_point_drift(q, v), atol=TOL)


def _other_planar_urdf(tmp_path: Path) -> Path:
    """A different planar robot: rotated placements, offset CoMs, full inertias,
    a massive fixed link, +y axes, and an in-plane prismatic (telescopic) calf."""
    text = default_urdf_path().read_text()
    edits = [
        # Torso CoM off the axis and a full (rotated) inertia tensor.
        (
            '<origin xyz="0 0 0.2" rpy="0 0 0"/>\n      <mass value="15.6"/>',
            '<origin xyz="0.03 0.01 0.21" rpy="0.1 0.2 0.3"/>\n      <mass value="15.6"/>',
        ),
        (
            '<inertia ixx="0.49" ixy="0" ixz="0" iyy="0.49" iyz="0" izz="0.49"/>',
            '<inertia ixx="0.40" ixy="0.01" ixz="0.02" iyy="0.49" iyz="-0.01" izz="0.30"/>',
        ),
        # Hip axis +y (clockwise-positive joint), knee placement rotated about y.
        (
            '<child link="thigh"/>\n    <origin xyz="0 0 0" rpy="0 0 0"/>\n    <axis xyz="0 -1 0"/>',
            '<child link="thigh"/>\n    <origin xyz="0.02 0 -0.05" rpy="0 0.3 0"/>\n    <axis xyz="0 1 0"/>',
        ),
        (
            '<child link="calf"/>\n    <origin xyz="0 0 -0.33" rpy="0 0 0"/>',
            '<child link="calf"/>\n    <origin xyz="0.01 0 -0.33" rpy="0 -0.4 0"/>',
        ),
    ]
    for old, new in edits:
        assert old in text, old
        text = text.replace(old, new, 1)
    extra = """
  <link name="battery">
    <inertial>
      <origin xyz="0.05 0 0.1" rpy="0 0 0"/>
      <mass value="2.0"/>
      <inertia ixx="0.01" ixy="0" ixz="0" iyy="0.02" iyz="0" izz="0.01"/>
    </inertial>
  </link>
  <joint name="battery_mount" type="fixed">
    <parent link="torso"/>
    <child link="battery"/>
    <origin xyz="0 0 0.3" rpy="0 0.5 0"/>
  </joint>
  <link name="shin">
    <inertial>
      <origin xyz="0 0 -0.02" rpy="0 0 0"/>
      <mass value="0.5"/>
      <inertia ixx="0.001" ixy="0" ixz="0" iyy="0.001" iyz="0" izz="0.001"/>
    </inertial>
  </link>
  <joint name="telescope" type="prismatic">
    <parent link="calf"/>
    <child link="shin"/>
    <origin xyz="0 0 -0.3" rpy="0 0.2 0"/>
    <axis xyz="0.6 0 -0.8"/>
    <limit lower="-0.1" upper="0.1" effort="100" velocity="1"/>
  </joint>
</robot>"""
    text = text.replace("</robot>", extra)
    # The foot now hangs from the telescopic shin.
    text = text.replace(
        '<parent link="calf"/>\n    <child link="foot"/>\n    <origin xyz="0 0 -0.33"',
        '<parent link="shin"/>\n    <child link="foot"/>\n    <origin xyz="0 0 -0.05"',
    )
    path = tmp_path / "other.urdf"
    path.write_text(text)
    return path


def test_mirror_on_another_planar_urdf(tmp_path: Path) -> None:
    model = BipedModel(_other_planar_urdf(tmp_path))
    assert model.nq == 6 and model.total_mass == pytest.approx(26.9 + 2.5)
    rng = np.random.default_rng(3)
    states = [
        (
            np.concatenate([rng.uniform(-2, 2, 2), rng.uniform(-1.5, 1.5, 3), rng.uniform(-0.1, 0.1, 1)]),
            rng.uniform(-3, 3, 6),
        )
        for _ in range(15)
    ]
    _assert_mirror(model, SymbolicModel(model), states)
