"""Bad robot descriptions and bad states give clear errors naming the problem."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from biped_slide.errors import ModelError, StateError
from biped_slide.model import BipedModel, default_urdf_path


def _variant(tmp_path: Path, old: str, new: str) -> Path:
    text = default_urdf_path().read_text()
    assert old in text
    path = tmp_path / "variant.urdf"
    path.write_text(text.replace(old, new, 1))
    return path


def test_missing_urdf(tmp_path: Path) -> None:
    with pytest.raises(ModelError, match=r"URDF file not found: .*nope\.urdf"):
        BipedModel(tmp_path / "nope.urdf")


def test_malformed_urdf(tmp_path: Path) -> None:
    path = tmp_path / "bad.urdf"
    path.write_text("<robot name='x'><link name='a'></robot>")
    with pytest.raises(ModelError, match=r"malformed URDF .*bad\.urdf"):
        BipedModel(path)


def test_not_a_robot(tmp_path: Path) -> None:
    path = tmp_path / "x.urdf"
    path.write_text("<html/>")
    with pytest.raises(ModelError, match="root element is <html>"):
        BipedModel(path)


@pytest.mark.parametrize("jtype", ["continuous", "floating", "planar"])
def test_unsupported_joint_type(tmp_path: Path, jtype: str) -> None:
    path = _variant(tmp_path, '<joint name="knee" type="revolute">', f'<joint name="knee" type="{jtype}">')
    with pytest.raises(ModelError, match=f"unsupported joint 'knee' of type '{jtype}'"):
        BipedModel(path)


def test_out_of_plane_axis(tmp_path: Path) -> None:
    text = default_urdf_path().read_text()
    knee = text.index('<joint name="knee"')
    axis = text.index('<axis xyz="0 -1 0"/>', knee)
    path = tmp_path / "v.urdf"
    path.write_text(text[:axis] + '<axis xyz="1 0 0"/>' + text[axis + len('<axis xyz="0 -1 0"/>') :])
    with pytest.raises(ModelError, match="revolute joint 'knee' has axis"):
        BipedModel(path)


def test_base_must_be_two_prismatic_joints(tmp_path: Path) -> None:
    path = _variant(tmp_path, '<axis xyz="0 0 1"/>', '<axis xyz="0 1 0"/>')
    with pytest.raises(ModelError, match="prismatic base joint along"):
        BipedModel(path)


def test_missing_foot_frame() -> None:
    with pytest.raises(ModelError, match="no frame 'toe'"):
        BipedModel(foot_frame="toe")


def test_bad_foot_radius() -> None:
    with pytest.raises(ModelError, match="foot radius"):
        BipedModel(foot_radius=-0.1)


@pytest.mark.parametrize(
    ("value", "pattern"),
    [
        (np.zeros(4), r"q must have shape \(5,\), got shape \(4,\)"),
        (np.zeros((5, 1)), r"q must have shape \(5,\), got shape \(5, 1\)"),
        (np.array([0, 0, np.nan, 0, 0]), r"q has non-finite entries at index \[2\]"),
        (np.array([0, np.inf, 0, 0, 0]), r"q has non-finite entries at index \[1\]"),
        ("abc", "q must be a vector of 5 numbers"),
    ],
)
def test_bad_q(model: BipedModel, value: object, pattern: str) -> None:
    with pytest.raises(StateError, match=pattern):
        model.mass_matrix(value)


@pytest.mark.parametrize("method", ["coriolis_matrix", "coriolis_vector", "contact_drift", "com_relative_drift"])
def test_bad_v(model: BipedModel, method: str) -> None:
    with pytest.raises(StateError, match=r"v must have shape \(5,\)"):
        getattr(model, method)(np.zeros(5), np.zeros(6))
    with pytest.raises(StateError, match=r"v has non-finite entries at index \[4\]"):
        getattr(model, method)(np.zeros(5), np.array([0, 0, 0, 0, np.nan]))
