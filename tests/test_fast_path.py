"""The fast tick (compiled QP assembly, compiled KKT polish, hot start) equals the general path.

States are replayed from closed-loop runs in the reference simulator (a 5 m/s
slide on mu = 0.15 that goes sliding -> stopping -> standing, and the
standing recovery of Section 4.3), so every QP is one the controller meets.
"""

from __future__ import annotations

import numpy as np
import pytest

from biped_slide.controller import BalanceController, Mode
from biped_slide.controller.formulation import Constraint, JointAccelerationBounds
from biped_slide.errors import BipedSlideError
from biped_slide.model import BipedModel
from biped_slide.sim import ReferenceSimulator, balanced_posture, release_state
from biped_slide.sim.runner import run_closed_loop

pytestmark = pytest.mark.slow  # closed-loop runs of seconds each

MU = 0.15


def _record(model: BipedModel, q, v, duration: float, mode: Mode) -> list[tuple]:
    ctrl = BalanceController(model, mode=mode)
    ctrl.reset(mode=mode, mu=MU)
    sim = ReferenceSimulator(model, MU)
    sim.reset(q, v)
    log = run_closed_loop(ctrl, sim, duration)
    assert log.fall_reason is None
    return list(zip(log.q, log.v, log.force, log.t, strict=True))


@pytest.fixture(scope="module")
def recorded(model: BipedModel) -> dict[str, tuple[Mode, list[tuple]]]:
    posture = balanced_posture(model, 0.0, 0.0, mu=MU)
    q, v = release_state(model, posture, 5.0)
    v[2] = 0.5
    slide = _record(model, q, v, 3.6, Mode.SLIDING)  # sliding, stopping from 3.1 s, standing from 3.34 s
    posture = balanced_posture(model, 0.0, 0.02, mu=0.0)
    q, v = release_state(model, posture, 0.0)
    stand = _record(model, q, v, 1.0, Mode.STANDING)
    return {"slide": (Mode.SLIDING, slide), "stand": (Mode.STANDING, stand)}


def _replay(ctrl: BalanceController, mode: Mode, states: list[tuple]) -> tuple[np.ndarray, list]:
    ctrl.reset(mode=mode, mu=MU)
    taus, recs = [], []
    for q, v, f, t in states:
        tau, rec = ctrl.step(q, v, f, t)
        taus.append(tau.copy())
        recs.append(rec)
    return np.array(taus), recs


def _reference(model: BipedModel, mode: Mode, **kwargs) -> BalanceController:
    """The general path: constraint objects, NumPy polish, ProxSuite at every tick."""
    ctrl = BalanceController(model, mode=mode, compiled_qp=False, **kwargs)
    for solver in ctrl.solvers.values():
        solver.configure(hot_start=False, compiled_kkt=False)
    return ctrl


@pytest.mark.parametrize("run", ["slide", "stand"])
def test_fast_path_gives_the_general_paths_torques(model: BipedModel, recorded, run: str) -> None:
    mode, states = recorded[run]
    fast = BalanceController(model, mode=mode)
    assert fast.compiled_path, fast.compiled_path_reason
    tau_fast, rec_fast = _replay(fast, mode, states)
    tau_ref, rec_ref = _replay(_reference(model, mode), mode, states)
    modes = {r.mode for r in rec_fast}
    assert modes == ({"sliding", "stopping", "standing"} if run == "slide" else {"standing"})
    assert [r.mode for r in rec_fast] == [r.mode for r in rec_ref]
    assert all(r.qp_ok for r in rec_fast) and all(r.qp_ok for r in rec_ref)
    assert np.max(np.abs(tau_fast - tau_ref)) <= 1e-9
    pred = np.array([[r.fx_pred, r.fy_pred] for r in rec_fast]) - [[r.fx_pred, r.fy_pred] for r in rec_ref]
    assert np.max(np.abs(pred)) <= 1e-7
    # the hot start carries most ticks; ProxSuite runs when the active set changes
    hot = sum(r.qp_status == "HOT_START" for r in rec_fast)
    assert hot > 0.9 * len(states)
    assert all(r.qp_status == "PROXQP_SOLVED" for r in rec_ref)


def test_each_piece_alone_agrees(model: BipedModel, recorded) -> None:
    """Compiled assembly, compiled polish and hot start, switched one at a time."""
    mode, states = recorded["slide"]
    states = states[3000:3500]  # around the stop: all three modes
    tau_ref, _ = _replay(_reference(model, mode), mode, states)
    for compiled_qp, compiled_kkt, hot_start in [(True, False, False), (False, True, False), (False, True, True)]:
        ctrl = BalanceController(model, mode=mode, compiled_qp=compiled_qp)
        for solver in ctrl.solvers.values():
            solver.configure(hot_start=hot_start, compiled_kkt=compiled_kkt)
        tau, _ = _replay(ctrl, mode, states)
        assert np.max(np.abs(tau - tau_ref)) <= 1e-9, (compiled_qp, compiled_kkt, hot_start)


def test_fast_path_is_deterministic(model: BipedModel, recorded) -> None:
    mode, states = recorded["stand"]
    a = _replay(BalanceController(model, mode=mode), mode, states)
    b = _replay(BalanceController(model, mode=mode), mode, states)
    assert np.array_equal(a[0], b[0])
    assert [r.as_dict() for r in a[1]] == [r.as_dict() for r in b[1]]


def test_extra_constraints_are_compiled_and_agree(model: BipedModel, recorded) -> None:
    mode, states = recorded["stand"]
    states = states[:300]
    extra = [JointAccelerationBounds([0, 2, 3, 4], [400.0, 410.0, 420.0, 430.0])]
    fast = BalanceController(model, mode=mode, extra_constraints=extra)
    assert fast.compiled_path, fast.compiled_path_reason
    assert fast.formulations[Mode.STANDING].n_in == 3 + 4
    ref = _reference(model, mode, extra_constraints=extra)
    tau_fast, _ = _replay(fast, mode, states)
    tau_ref, _ = _replay(ref, mode, states)
    assert np.max(np.abs(tau_fast - tau_ref)) <= 1e-9
    plain, _ = _replay(BalanceController(model, mode=mode), mode, states)
    assert np.max(np.abs(tau_fast - plain)) <= 1e-9  # loose bounds: inactive, same answer


class _NotTraceable(Constraint):
    """Rows that branch on a value: cannot be traced symbolically, the general path runs them."""

    name = "branching"
    equality = False

    def size(self, layout) -> int:
        return 1

    def fill(self, ctx, layout, A, lo, hi) -> None:
        A[0, 0] = 1.0
        lo[0] = -500.0 if float(ctx.mu) >= 0.0 else -400.0
        hi[0] = 500.0


def test_untraceable_constraint_falls_back_to_the_general_path(model: BipedModel, recorded) -> None:
    mode, states = recorded["stand"]
    warning = r"cannot be compiled, so the controller assembles them in NumPy: .*'branching'"
    with pytest.warns(RuntimeWarning, match=warning):
        ctrl = BalanceController(model, mode=mode, extra_constraints=[_NotTraceable()])
    assert not ctrl.compiled_path and "cannot trace" in ctrl.compiled_path_reason
    _, recs = _replay(ctrl, mode, states[:100])
    assert all(r.qp_ok for r in recs)
    with pytest.raises(BipedSlideError, match="compiled QP assembly requested but unavailable"):
        BalanceController(model, mode=mode, extra_constraints=[_NotTraceable()], compiled_qp=True)


def test_switching_the_kkt_helper_mid_run_keeps_the_answers(model: BipedModel, recorded) -> None:
    mode, states = recorded["slide"]
    states = states[3000:3400]
    ref, _ = _replay(_reference(model, mode), mode, states)
    ctrl = BalanceController(model, mode=mode)
    ctrl.reset(mode=mode, mu=MU)
    taus = []
    for k, (q, v, f, t) in enumerate(states):
        if k % 50 == 0:  # alternate compiled / NumPy polish after solves have used the work buffers
            for solver in ctrl.solvers.values():
                solver.configure(compiled_kkt=k % 100 == 0, hot_start=False)
        taus.append(ctrl.step(q, v, f, t)[0].copy())
    assert np.max(np.abs(np.array(taus) - ref)) <= 1e-9
