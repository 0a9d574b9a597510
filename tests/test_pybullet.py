"""The PyBullet world: engine defaults removed, the sensed force's sign, and a closed-loop slide."""

from __future__ import annotations

import numpy as np
import pybullet as pb
import pytest

from biped_slide.controller import BalanceController
from biped_slide.model import BipedModel
from biped_slide.sim import balanced_posture, release_state
from biped_slide.sim.pybullet_world import PyBulletWorld
from biped_slide.sim.runner import RunLog, run_closed_loop

MU = 0.15


@pytest.fixture(scope="module")
def slide(model: BipedModel) -> RunLog:
    world = PyBulletWorld(model, MU)
    posture = balanced_posture(model, 0.0, 0.0, mu=MU)
    world.reset(*release_state(model, posture, 5.0))
    ctrl = BalanceController(model)
    ctrl.reset(mu=MU)
    try:
        return run_closed_loop(ctrl, world, 6.0)
    finally:
        world.close()


def test_engine_defaults_are_removed(model: BipedModel) -> None:
    world = PyBulletWorld(model, MU)
    try:
        c = world.client
        masses = [pb.getDynamicsInfo(world.robot, j, physicsClientId=c)[0] for j in range(-1, world._n_joints())]
        assert sum(masses) == pytest.approx(26.9, abs=1e-9)  # no 1 kg default link
        for j in range(world._n_joints()):
            assert pb.getJointInfo(world.robot, j, physicsClientId=c)[6] == 0.0  # joint damping
        # free fall of the whole robot in the air: no drag (0.04 quadratic damping would show)
        q = np.zeros(5)
        q[1] = 5.0
        v = np.zeros(5)
        v[0] = 5.0
        world.reset(q, v)
        for _ in range(200):
            world.step(np.zeros(2))
        np.testing.assert_allclose(world.v[:2], [5.0, -model.gravity * 0.2], atol=1e-6)
        assert np.allclose(world.v[2:], 0.0, atol=1e-9)
    finally:
        world.close()


@pytest.mark.slow
def test_sensed_friction_points_against_the_slide(model: BipedModel, slide: RunLog) -> None:
    # CoM deceleration measured from the states equals F_x / m, and F_x < 0 while sliding forward.
    t = slide.t[100:500]
    x = np.array([model.com(q)[0] for q in slide.q[100:500]])
    accel = 2.0 * np.polyfit(t, x, 2)[0]
    F = np.array(slide.force[101:501])
    assert np.all(F[:, 0] < 0.0)
    assert accel == pytest.approx(np.mean(F[:, 0]) / model.total_mass, rel=0.02)
    assert accel == pytest.approx(-MU * model.gravity, rel=0.03)
    np.testing.assert_allclose(slide.column("mu_est")[200:500], MU, atol=2e-3)  # Eq. (15) sees mu


@pytest.mark.slow
def test_flat_slide_stops_and_stands_in_pybullet(slide: RunLog) -> None:
    assert slide.fall_reason is None and len(slide.records) == 6000
    mode = slide.column("mode")
    assert mode[-1] == "standing" and not np.any(slide.column("fallback"))
    i_stand = int(np.argmax(mode == "standing"))
    assert 3.0 < slide.t[i_stand] < 3.8
    assert np.all(mode[i_stand:] == "standing")
    assert np.max(np.abs(np.degrees(slide.theta))) < 60.0


def test_the_sensed_force_selects_the_paper_plane_exactly() -> None:
    """contact_force picks [F_x, F_y] out of the world force by index: the same bits as PLANE @ f."""
    from biped_slide.conventions import PLANE
    from biped_slide.sim.pybullet_world import _AXES

    rng = np.random.default_rng(3)
    for f in rng.normal(scale=300.0, size=(200, 3)):
        np.testing.assert_array_equal(PLANE @ f, f[list(_AXES)])
