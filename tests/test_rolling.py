"""A standing foot that rolls (``controller.contact.rolling``): the force map, its explicit twin, and the engines."""

from __future__ import annotations

import dataclasses

import numpy as np
import pinocchio as pin
import pytest

from biped_slide.config import ConfigError, load_config
from biped_slide.controller import BalanceController, Mode
from biped_slide.controller.formulation import (
    EliminatedDynamics,
    ExplicitDynamics,
    FootFixed,
    FootOnGround,
    FootRolling,
    Layout,
    QPContext,
    paper_constraints,
    rolling_contact,
)
from biped_slide.errors import BipedSlideError
from biped_slide.model import BipedModel
from biped_slide.scenario import load_scenario, run_scenario
from tests.conftest import random_states


def _context(model: BipedModel, q: np.ndarray, v: np.ndarray) -> QPContext:
    B = model.actuation_matrix()
    ctx = QPContext.zeros(model.nq, B.shape[1])
    ctx.B[:] = B
    ctx.mass, ctx.gravity = model.total_mass, model.gravity
    t = model.terms(q, v)
    ctx.D[:], ctx.h[:] = t.D, t.Cv + t.G
    ctx.J[:], ctx.J_pc[:], ctx.drift_pc[:], ctx.Jdot_v[:] = t.J, t.J_pc, t.drift_pc, t.Jdot_v
    ctx.J_rel[:], ctx.drift_rel[:] = t.J_com_rel, t.com_rel_drift
    return ctx


def _eliminated(ctx: QPContext, tau: np.ndarray, rolling: bool) -> tuple[np.ndarray, np.ndarray]:
    """qdd and F of Eq. (47) under torques tau: the rows of EliminatedDynamics solved for qdd."""
    layout = Layout(ctx.D.shape[0], ctx.B.shape[1], False)
    row = EliminatedDynamics(True, rolling)
    n = row.size(layout)
    A, lo, hi = np.zeros((n, layout.n)), np.zeros(n), np.zeros(n)
    row.fill(ctx, layout, A, lo, hi)
    qdd = np.linalg.solve(A[:, layout.qdd], lo - A[:, layout.tau] @ tau)
    S, s0 = ctx.force_map(True, rolling)
    return qdd, S @ qdd + s0


def _explicit(ctx: QPContext, tau: np.ndarray, contact: list) -> tuple[np.ndarray, np.ndarray]:
    """qdd and F of Eq. (38) with F as unknowns and ``contact``'s rows: one square solve."""
    layout = Layout(ctx.D.shape[0], ctx.B.shape[1], True)
    rows = [ExplicitDynamics(), *contact]
    n = sum(r.size(layout) for r in rows)
    A, lo, hi = np.zeros((n, layout.n)), np.zeros(n), np.zeros(n)
    k = 0
    for r in rows:
        m = r.size(layout)
        r.fill(ctx, layout, A[k : k + m], lo[k : k + m], hi[k : k + m])
        k += m
    unknown = np.r_[np.arange(layout.qdd.start, layout.qdd.stop), np.arange(layout.force.start, layout.force.stop)]
    x = np.linalg.solve(A[:, unknown], lo - A[:, layout.tau] @ tau)
    return x[: ctx.D.shape[0]], x[ctx.D.shape[0] :]


def test_the_rolling_force_map_makes_the_dynamics_roll_the_foot(model: BipedModel) -> None:
    """Substituted into Eq. (38), the standing force map implies the contact it models, whatever the torques:
    held, the sphere's lowest point does not accelerate (J_pc qdd + Jdot_pc qd = 0); rolling, the material point
    at the contact has no horizontal acceleration (J_x qdd + Jdot_x qd = 0, Pinocchio's Jacobian of the foot's
    point) while the lowest point keeps its height, and that point then moves: at -r times the foot's angular
    acceleration, which the held map forbids.  The explicit form with :class:`FootRolling` and
    :class:`FootOnGround` gives the same qdd
    and F (two formulations, one solve each)."""
    rng = np.random.default_rng(3)
    r = model.foot_radius
    assert r > 0.0
    for q, v in random_states(11, 20):
        ctx = _context(model, q, v)
        tau = rng.uniform(-60.0, 60.0, ctx.B.shape[1])
        qdd, F = _eliminated(ctx, tau, rolling=False)
        assert np.allclose(ctx.J_pc @ qdd + ctx.drift_pc, 0.0, atol=1e-8)
        qdd_r, F_r = _eliminated(ctx, tau, rolling=True)
        assert abs(ctx.J[0] @ qdd_r + ctx.Jdot_v[0]) < 1e-8
        assert abs(ctx.J_pc[1] @ qdd_r + ctx.drift_pc[1]) < 1e-8
        a_pc = ctx.J_pc[0] @ qdd_r + ctx.drift_pc[0]
        assert abs(a_pc) > 1e-6  # the rolling foot's lowest point does accelerate
        for (want_qdd, want_F), contact in (((qdd, F), [FootFixed()]), ((qdd_r, F_r), [FootRolling(), FootOnGround()])):
            got_qdd, got_F = _explicit(ctx, tau, contact)
            assert np.allclose(got_qdd, want_qdd, rtol=1e-9, atol=1e-8)
            assert np.allclose(got_F, want_F, rtol=1e-9, atol=1e-7)


def _foot_angle(model: BipedModel, q: np.ndarray) -> float:
    """The foot frame's angle in the paper's plane (x forward, z up), counter-clockwise positive (Pinocchio)."""
    pin.forwardKinematics(model.model, model.data, q)
    pin.updateFramePlacements(model.model, model.data)
    R = model.data.oMf[model.foot_frame_id].rotation
    return float(np.arctan2(R[2, 0], R[0, 0]))


def test_the_material_point_and_the_lowest_point_differ_by_the_rolling_term(model: BipedModel) -> None:
    """On flat ground the lowest point of a sphere of radius r moves with its centre, the material point at the
    contact with the centre plus omega x (0, -r): (J - J_pc) qd = (r omega, 0), omega the foot's angular rate
    (finite differences of the foot's orientation from the model's kinematics)."""
    r = model.foot_radius
    h = 1e-6
    for q, v in random_states(12, 10):
        t = model.terms(q, v)
        diff = (t.J - t.J_pc) @ v
        phi = [_foot_angle(model, q + s * h * v) for s in (-1.0, 1.0)]
        omega = (phi[1] - phi[0]) / (2.0 * h)
        assert diff[0] == pytest.approx(r * omega, rel=1e-6, abs=1e-9)
        assert abs(diff[1]) < 1e-12


def test_the_contact_model_is_a_named_choice(model: BipedModel) -> None:
    """Off by default (the reference simulator holds the sphere's centre); a bad value is named; the standing
    rows follow it, the sliding and stopping ones do not; a live controller refuses a new contact model."""
    assert load_config().contact.rolling is False
    with pytest.raises(ConfigError, match=r"controller\.contact\.rolling must be true or false, got 'yes'"):
        load_config(overrides={"controller.contact.rolling": "yes"})
    on = load_config(overrides={"controller.contact.rolling": True})
    for explicit in (False, True):
        assert rolling_contact(paper_constraints(True, [4], explicit, rolling=True))
        assert not rolling_contact(paper_constraints(True, [4], explicit))
        assert not rolling_contact(paper_constraints(False, [4], explicit, rolling=True))
    ctrl = BalanceController(model, on, backend="python")
    rolls = {mode: rolling_contact(ctrl.formulations[mode].constraints) for mode in Mode}
    assert rolls == {Mode.SLIDING: False, Mode.STOPPING: False, Mode.STANDING: True}
    with pytest.raises(BipedSlideError, match="contact model need a new controller"):
        ctrl.config = dataclasses.replace(on, contact=load_config().contact)


def _standing_recovery(engine: str, rolling: bool) -> tuple[float, float]:
    """(torso peak in degrees, 90th percentile of |F_x predicted - F_x measured| in N) of 3 s of Section 4.3."""
    sc = load_scenario("stand-recovery", overrides={"controller.contact.rolling": rolling})
    run = run_scenario(sc, engine, duration=3.0)
    recs = [r for r in run.log.records if r.mode == "standing" and r.t > 0.05]
    errors = np.abs([r.fx_pred - f[0] for r, f in zip(recs, run.log.force[-len(recs) :], strict=True)])
    peak = max(abs(np.degrees(q[2])) for q in run.log.q)
    return peak, float(np.percentile(errors, 90))


@pytest.mark.slow
def test_pybullets_sphere_rolls_and_the_rolling_model_predicts_its_force() -> None:
    """PyBullet's sphere rolls while standing (the reference simulator holds its centre).  With the rolling model
    the QP's predicted F_x is closer to the one PyBullet measures and the standing recovery's torso peak falls
    (measured: 72.9 -> 50.7 degrees; docs/controller.md, "A foot that rolls")."""
    peak_held, err_held = _standing_recovery("pybullet", False)
    peak_roll, err_roll = _standing_recovery("pybullet", True)
    assert err_roll < 0.7 * err_held
    assert peak_roll < peak_held - 10.0
