"""The closed loop run by the MuJoCo world in C (``bs_mj_run``) against its plain twin, the runner's Python loop.

Both run the same C controller and the same compiled step; the compiled loop
must give the same log, bit for bit, and leave the world and the controller
as the Python loop leaves them.
"""

from __future__ import annotations

import numpy as np
import pytest

pytest.importorskip("mujoco")

from biped_slide.build import find_compiler
from biped_slide.controller import BalanceController
from biped_slide.controller.modes import Mode
from biped_slide.errors import BipedSlideError
from biped_slide.scenario import load_scenario, make_engine, release, robot_model
from biped_slide.sim import runner
from biped_slide.sim.engine import NativeLoop
from biped_slide.sim.faults import FaultConfig
from biped_slide.sim.mujoco_world import MuJoCoWorld

pytestmark = pytest.mark.skipif(find_compiler() is None, reason="needs a C compiler")


def _setup(name: str, overrides: dict | None = None, backend: str = "c"):
    sc = load_scenario(name, overrides=overrides)
    model = robot_model(sc)
    mode = Mode(sc["scenario.initial_mode"])
    friction = sc.friction()
    ctrl = BalanceController(model, sc.controller_config(), dt=sc["scenario.dt"], mode=mode, backend=backend)
    ctrl.reset(mode, mu=friction(0.0) if mode is Mode.SLIDING else None)
    sim = make_engine(sc, "mujoco", model, sc.terrain())
    q0, v0 = release(sc, model)
    sim.reset(q0, v0)
    return ctrl, sim


def _run(name: str, duration: float, native: bool, overrides: dict | None = None, **kw):
    ctrl, sim = _setup(name, overrides)
    log = runner.run_closed_loop(ctrl, sim, duration, engine="mujoco", native=native, **kw)
    return log, ctrl, sim


def _assert_same(name: str, duration: float, overrides: dict | None = None) -> runner.RunLog:
    a, ca, sa = _run(name, duration, False, overrides)
    b, cb, sb = _run(name, duration, True, overrides)
    assert len(a.records) == len(b.records) and a.fall_reason == b.fall_reason
    assert a.records == b.records
    for key in ("q", "v", "force"):
        np.testing.assert_array_equal(np.array(getattr(a, key)), np.array(getattr(b, key)), err_msg=key)
    assert a.mu_true == b.mu_true
    # the world after the loop
    assert (sa.t, sa.airborne_time, sa.mu_at_foot()) == (sb.t, sb.airborne_time, sb.mu_at_foot())
    np.testing.assert_array_equal(sa.q, sb.q)
    np.testing.assert_array_equal(sa.v, sb.v)
    np.testing.assert_array_equal(sa.force, sb.force)
    # the controller after the loop
    assert ca.mode is cb.mode and ca.friction.mu == cb.friction.mu
    np.testing.assert_array_equal(ca.last_solution.x, cb.last_solution.x)
    assert ca.last_solution.status == cb.last_solution.status
    return b


def test_the_mujoco_world_runs_the_loop_natively() -> None:
    ctrl, sim = _setup("stand-recovery")
    assert isinstance(sim, MuJoCoWorld) and isinstance(sim, NativeLoop)
    assert sim.can_run_native() and ctrl.native_tick() is not None


def test_standing_gives_the_same_log_as_the_python_loop() -> None:
    log = _assert_same("stand-recovery", 0.6)
    assert len(log.records) == 600 and log.fall_reason is None


def test_a_fall_stops_both_loops_at_the_same_tick() -> None:
    log = _assert_same("stand-recovery", 1.0, {"release.com_offset": 0.12})
    assert log.fall_reason == "torso beyond 90 degrees" and 100 < len(log.records) < 1000


def test_the_chunks_do_not_change_the_log(monkeypatch: pytest.MonkeyPatch) -> None:
    a, _, _ = _run("stand-recovery", 0.3, True)
    monkeypatch.setattr(runner, "NATIVE_CHUNK", 7)
    reports: list[tuple[int, int]] = []
    b, _, _ = _run("stand-recovery", 0.3, True, progress=lambda k, n: reports.append((k, n)))
    assert a.records == b.records
    np.testing.assert_array_equal(np.array(a.q), np.array(b.q))
    assert reports[0] == (7, 300) and reports[-1] == (300, 300) and len(reports) == 43


@pytest.mark.slow
@pytest.mark.parametrize(
    ("name", "duration"),
    [
        ("trapezoid", 2.6),  # flights off the convex kinks, the one face at each kink
        ("sine-friction", 1.5),  # the friction along the ground, computed in C
    ],
)
def test_the_scenarios_give_the_same_log(name: str, duration: float) -> None:
    log = _assert_same(name, duration)
    assert len(log.records) == round(duration * 1000) and log.fall_reason is None
    if name == "sine-friction":
        assert len(set(log.mu_true)) > 100


@pytest.mark.slow
@pytest.mark.parametrize(("robot", "nq"), [("biped_with_arm", 6), ("child_biped", 5)])
def test_other_robots_give_the_same_log(robot: str, nq: int) -> None:
    # another size of q (the arm's joint), another scale
    log = _assert_same("sine-friction", 1.0, {"robot.description": robot})
    assert len(log.records) == 1000 and len(log.q[0]) == nq and log.fall_reason is None


def test_the_python_loop_runs_where_the_native_one_cannot() -> None:
    # the Python tick: no C tick to call from C
    ctrl, sim = _setup("stand-recovery", backend="python")
    assert ctrl.native_tick() is None
    with pytest.raises(BipedSlideError, match="C tick False"):
        sim.run_native(ctrl, 10, np.zeros(2))
    log = runner.run_closed_loop(ctrl, sim, 0.05)
    assert len(log.records) == 50
    # a friction the world cannot compute in C
    sc = load_scenario("stand-recovery")
    model = robot_model(sc)
    world = MuJoCoWorld(model, lambda x: 0.15 + 0.0 * x)
    assert world.backend == "compiled" and not world.can_run_native()
    # a push (the faults' loop, in Python)
    ctrl, sim = _setup("stand-recovery")
    faults = FaultConfig(push_force=30.0, push_time=0.01, push_duration=0.01)
    log = runner.run_closed_loop(ctrl, sim, 0.05, faults=faults)
    assert len(log.push) == 50


def test_native_records_checks_its_buffer() -> None:
    ctrl, _ = _setup("stand-recovery")
    tick = ctrl.native_tick()
    with pytest.raises(BipedSlideError, match="cannot hold 2 records"):
        ctrl.native_records(np.zeros(tick.record_size // 8), 2)
    with pytest.raises(BipedSlideError, match="C tick"):
        _setup("stand-recovery", backend="python")[0].native_records(np.zeros(10), 0)
