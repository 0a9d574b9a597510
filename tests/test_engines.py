"""The Engine protocol: both engines implement it, and the runner needs nothing more of a simulator."""

from __future__ import annotations

import numpy as np

from biped_slide.controller import BalanceController, Mode
from biped_slide.model import BipedModel
from biped_slide.sim import Engine, ReferenceSimulator, balanced_posture, release_state, run_closed_loop
from biped_slide.sim.pybullet_world import PyBulletWorld


def test_both_engines_are_engines(model: BipedModel) -> None:
    ref = ReferenceSimulator(model, 0.15)
    pyb = PyBulletWorld(model, 0.15)
    try:
        for engine in (ref, pyb):
            assert isinstance(engine, Engine)
            q, v = release_state(model, balanced_posture(model, 0.0, 0.02), 0.0)
            engine.reset(q, v)
            assert engine.t == 0.0 and np.array_equal(engine.force, np.zeros(2))
            np.testing.assert_allclose(engine.q, q, atol=1e-12)
            force = engine.step(np.zeros(2))
            assert force.shape == (2,) and engine.t == engine.dt
            assert engine.fall_reason() is None and engine.mu_at_foot() == 0.15
    finally:
        ref.close()
        pyb.close()
        pyb.close()  # idempotent


class _Pinned:
    """A minimal engine of the test's own: the robot held at its release state, the weight on the foot."""

    def __init__(self, model: BipedModel, q: np.ndarray, v: np.ndarray) -> None:
        self.dt = 1e-3
        self.t = 0.0
        self.q, self.v = q.copy(), v.copy()
        self.force = np.zeros(2)
        self.weight = model.total_mass * model.gravity
        self.closed = False
        self.torques: list[np.ndarray] = []

    def reset(self, q: np.ndarray, v: np.ndarray) -> None:
        self.q, self.v, self.t = q.copy(), v.copy(), 0.0

    def step(self, tau: np.ndarray) -> np.ndarray:
        self.torques.append(np.array(tau))
        self.t += self.dt
        self.force = np.array([0.0, self.weight])
        return self.force

    def mu_at_foot(self) -> float:
        return 0.15

    def fall_reason(self) -> str | None:
        return "stop" if len(self.torques) == 7 else None

    def close(self) -> None:
        self.closed = True


def test_the_runner_drives_any_engine(model: BipedModel) -> None:
    q, v = release_state(model, balanced_posture(model, 0.0, 0.0), 0.0)
    engine = _Pinned(model, q, v)
    assert isinstance(engine, Engine)
    ctrl = BalanceController(model, mode=Mode.STANDING)
    log = run_closed_loop(ctrl, engine, 0.05, engine="pinned")
    assert log.engine == "pinned" and log.fall_reason == "stop"
    assert len(log.records) == 7 and len(engine.torques) == 7
    assert all(r.qp_ok for r in log.records) and log.wall_time_s > 0.0
