"""The closed loop the engines run in C against its plain twin, the runner's Python loop.

MuJoCo's ``bs_mj_run`` (``sim/mujoco_step.c``), PyBullet's ``bs_pb_run``
(``sim/pybullet_step.c``) and the reference simulator's ``bs_ref_run``
(``sim/reference.c``) call the same C controller as the Python loop and the
same engine; the loop in C must give the same log, bit for bit, and leave
the world and the controller as the Python loop leaves them.
"""

from __future__ import annotations

import numpy as np
import pytest

from biped_slide.build import find_compiler
from biped_slide.controller import BalanceController
from biped_slide.controller.modes import Mode
from biped_slide.errors import BipedSlideError
from biped_slide.scenario import load_scenario, make_engine, release, robot_model
from biped_slide.sim import runner
from biped_slide.sim.faults import FaultConfig
from biped_slide.sim.native import NativeLoop
from biped_slide.sim.pybullet_native import CLIENT_TABLE, elf_symbols, native_step
from biped_slide.sim.pybullet_world import PyBulletWorld

pytestmark = pytest.mark.skipif(find_compiler() is None, reason="needs a C compiler")


try:
    import mujoco  # noqa: F401

    ENGINES = ["mujoco", "pybullet", "reference"]
except ImportError:  # MuJoCo is an extra
    ENGINES = ["pybullet", "reference"]


@pytest.fixture(params=ENGINES)
def engine(request: pytest.FixtureRequest) -> str:
    return request.param


def _setup(name: str, overrides: dict | None = None, backend: str = "c", engine: str = "mujoco"):
    sc = load_scenario(name, overrides=overrides)
    model = robot_model(sc)
    mode = Mode(sc["scenario.initial_mode"])
    friction = sc.friction()
    ctrl = BalanceController(model, sc.controller_config(), dt=sc["scenario.dt"], mode=mode, backend=backend)
    ctrl.reset(mode, mu=friction(0.0) if mode is Mode.SLIDING else None)
    sim = make_engine(sc, engine, model, sc.terrain())
    q0, v0 = release(sc, model)
    sim.reset(q0, v0)
    return ctrl, sim


def _run(name: str, duration: float, native: bool, engine: str, overrides: dict | None = None, **kw):
    ctrl, sim = _setup(name, overrides, engine=engine)
    assert sim.can_run_native()
    log = runner.run_closed_loop(ctrl, sim, duration, engine=engine, native=native, **kw)
    return log, ctrl, sim


def _assert_same(name: str, duration: float, engine: str, overrides: dict | None = None) -> runner.RunLog:
    a, ca, sa = _run(name, duration, False, engine, overrides)
    b, cb, sb = _run(name, duration, True, engine, overrides)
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


def test_both_worlds_run_the_loop_natively(engine: str) -> None:
    ctrl, sim = _setup("stand-recovery", engine=engine)
    assert isinstance(sim, NativeLoop) and sim.can_run_native() and ctrl.native_tick() is not None


def test_standing_gives_the_same_log_as_the_python_loop(engine: str) -> None:
    log = _assert_same("stand-recovery", 0.6, engine)
    assert len(log.records) == 600 and log.fall_reason is None


@pytest.mark.slow
def test_a_fall_stops_both_loops_at_the_same_tick(engine: str) -> None:
    log = _assert_same("stand-recovery", 1.0, engine, {"release.com_offset": 0.12})
    assert log.fall_reason == "torso beyond 90 degrees" and 100 < len(log.records) < 1000


@pytest.mark.slow
def test_the_chunks_do_not_change_the_log(engine: str, monkeypatch: pytest.MonkeyPatch) -> None:
    a, _, _ = _run("stand-recovery", 0.3, True, engine)
    monkeypatch.setattr(runner, "NATIVE_CHUNK", 7)
    reports: list[tuple[int, int]] = []
    b, _, _ = _run("stand-recovery", 0.3, True, engine, progress=lambda k, n: reports.append((k, n)))
    assert a.records == b.records
    np.testing.assert_array_equal(np.array(a.q), np.array(b.q))
    assert reports[0] == (7, 300) and reports[-1] == (300, 300) and len(reports) == 43


@pytest.mark.slow
@pytest.mark.parametrize(
    ("name", "duration"),
    [
        ("trapezoid", 2.6),  # flights off the convex kinks (MuJoCo: the one face at each kink)
        ("sine-friction", 1.5),  # the friction along the ground, computed in C
    ],
)
def test_the_scenarios_give_the_same_log(name: str, duration: float, engine: str) -> None:
    log = _assert_same(name, duration, engine)
    assert len(log.records) == round(duration * 1000) and log.fall_reason is None
    if name == "sine-friction":
        assert len(set(log.mu_true)) > 100


#: Every sensor fault, a torque scale and a push (the envelope's kinds of fault).
FAULTS = FaultConfig(
    force_noise_rel=0.04, force_noise_abs=1.0, force_bias_x=0.5, force_dropout=0.02, force_delay_ticks=2,
    state_noise_q=0.001, state_noise_v=0.01, state_delay_ticks=1, torque_scale=0.9,
    push_force=8.0, push_time=0.3, push_duration=0.1,
)  # fmt: skip


def _assert_same_with_faults(name: str, duration: float, engine: str, faults: FaultConfig) -> runner.RunLog:
    logs = []
    for native in (False, True):
        ctrl, sim = _setup(name, engine=engine)
        logs.append(runner.run_closed_loop(ctrl, sim, duration, engine=engine, native=native, faults=faults, seed=3))
        sim.close()
    a, b = logs
    assert len(a.records) == len(b.records) and a.fall_reason == b.fall_reason and a.records == b.records
    for key in ("q", "v", "force", "sensed_q", "sensed_v", "sensed_force", "tau_applied"):
        np.testing.assert_array_equal(np.array(getattr(a, key)), np.array(getattr(b, key)), err_msg=key)
    assert a.mu_true == b.mu_true and a.push == b.push
    return b


def test_faults_give_the_same_log_as_the_python_loop(engine: str) -> None:
    log = _assert_same_with_faults("stand-recovery", 0.5, engine, FAULTS)
    assert len(log.records) == 500 and len(log.sensed_q) == 500 and len(log.tau_applied) == 500
    assert sum(p != 0.0 for p in log.push) == 100  # the push's ticks (run in Python)
    assert np.isnan(np.array(log.sensed_force)).any()  # a dropout
    # each kind alone: sensors only, the torque scale only
    _assert_same_with_faults("stand-recovery", 0.2, engine, FaultConfig(state_noise_v=0.02, force_delay_ticks=1))
    _assert_same_with_faults("stand-recovery", 0.2, engine, FaultConfig(torque_scale=0.5))


@pytest.mark.slow
def test_a_run_that_continues_finds_its_push(engine: str) -> None:
    # a second run_closed_loop on the same world and controller starts at t = 0.25 s: the push at 0.3 s
    faults = FaultConfig(push_force=8.0, push_time=0.3, push_duration=0.1, force_noise_rel=0.02)
    logs = []
    for native in (False, True):
        ctrl, sim = _setup("stand-recovery", engine=engine)
        runner.run_closed_loop(ctrl, sim, 0.25, native=native, faults=faults, seed=1)
        logs.append(runner.run_closed_loop(ctrl, sim, 0.3, native=native, faults=faults, seed=2))
        sim.close()
    a, b = logs
    assert a.records == b.records and a.push == b.push and sum(p != 0.0 for p in b.push) == 100


@pytest.mark.slow
def test_faults_on_the_trapezoid_give_the_same_log(engine: str) -> None:
    log = _assert_same_with_faults("trapezoid", 2.6, engine, FAULTS)
    assert len(log.records) == 2600 and log.fall_reason is None


@pytest.mark.slow
@pytest.mark.parametrize(("robot", "nq"), [("biped_with_arm", 6), ("child_biped", 5)])
def test_other_robots_give_the_same_log(robot: str, nq: int, engine: str) -> None:
    # another size of q (the arm's joint), another scale
    log = _assert_same("sine-friction", 1.0, engine, {"robot.description": robot})
    assert len(log.records) == 1000 and len(log.q[0]) == nq and log.fall_reason is None


CAPTURE = """
import casadi as ca

from biped_slide import Contact, ConvergenceEquation


def capture_point(symbols):
    s = symbols
    h = ca.SX.sym("height")
    L_p = s.L_c + s.m * (s.x_com * s.yd_com - s.y_com * s.xd_com)
    return ConvergenceEquation("capture_point", s, E=L_p / (s.m * ca.sqrt(s.g * h)), U=-s.x_com,
                               P=ca.sqrt(s.g / h), contact=Contact.STANDING, parameters={"height": h})
"""


@pytest.mark.slow
def test_a_researchers_equation_gives_the_same_log(tmp_path) -> None:
    # the capture-point standing equation of docs/new-convergence-equation.md, from a file of its own
    path = tmp_path / "capture.py"
    path.write_text(CAPTURE)
    overrides = {
        "standing.equation": f"{path}:capture_point",
        "standing.parameters.height": 0.518,
        "standing.epsilon": 1.0,
        "standing.torso.rho_E": 0.0165,
        "standing.torso.delta_rho_E": 0.00826,
    }
    log = _assert_same("stand-recovery", 0.5, "pybullet", overrides)
    assert len(log.records) == 500 and log.fall_reason is None


def test_the_python_loop_runs_where_the_native_one_cannot(engine: str) -> None:
    # the Python tick: no C tick to call from C
    ctrl, sim = _setup("stand-recovery", backend="python", engine=engine)
    assert ctrl.native_tick() is None
    with pytest.raises(BipedSlideError, match="C tick False"):
        sim.run_native(ctrl, 10, np.zeros(2))
    log = runner.run_closed_loop(ctrl, sim, 0.05)
    assert len(log.records) == 50
    # the faults' loop with the Python tick
    faults = FaultConfig(push_force=30.0, push_time=0.01, push_duration=0.01, force_noise_rel=0.01)
    log = runner.run_closed_loop(ctrl, sim, 0.05, faults=faults)
    assert len(log.push) == 50 and len(log.sensed_force) == 50
    # a friction the world cannot compute in C
    model = robot_model(load_scenario("stand-recovery"))
    if engine == "mujoco":
        from biped_slide.sim.mujoco_world import MuJoCoWorld

        world = MuJoCoWorld(model, lambda x: 0.15 + 0.0 * x)
        assert world.backend == "compiled" and not world.can_run_native()
    elif engine == "pybullet":
        world = PyBulletWorld(model, lambda x: 0.15 + 0.0 * x)
        assert not world.can_run_native()
        world.close()
    else:
        from biped_slide.sim.reference import ReferenceSimulator

        world = ReferenceSimulator(model, lambda x: 0.15 + 0.0 * x)  # a Python function: the Python backend
        assert world.backend == "python" and not world.can_run_native()


def test_pybullet_times_its_physics_and_closes_in_python() -> None:
    _, sim = _setup("stand-recovery", engine="pybullet")
    sim.physics_ns = []  # the benchmarks' timing of stepSimulation runs in the Python step
    assert not sim.can_run_native()
    sim.physics_ns = None
    assert sim.can_run_native()
    sim.close()
    assert not sim.can_run_native()


def test_pybullet_finds_its_client_table_or_runs_in_python(monkeypatch: pytest.MonkeyPatch) -> None:
    import pybullet as pb

    from biped_slide.sim import pybullet_native

    symbols = elf_symbols(pb.__file__, {CLIENT_TABLE, "b3GetNumBodies"})
    assert set(symbols) == {CLIENT_TABLE, "b3GetNumBodies"} and all(v > 0 for v in symbols.values())
    assert elf_symbols(__file__, {CLIENT_TABLE}) == {}  # not an ELF file
    # another version of PyBullet's C API: the Python loop
    monkeypatch.setattr(pybullet_native, "API_VERSION", 0)
    world = PyBulletWorld(robot_model(load_scenario("stand-recovery")), 0.15)
    assert not world.can_run_native()
    world.close()
    monkeypatch.undo()
    # a module without the symbol (stripped): the Python loop
    monkeypatch.setattr(pybullet_native, "CLIENT_TABLE", "no_such_symbol")
    pybullet_native._module.cache_clear()
    try:
        world = PyBulletWorld(robot_model(load_scenario("stand-recovery")), 0.15)
        assert native_step(world) is None and not world.can_run_native()
        world.close()
    finally:
        monkeypatch.undo()
        pybullet_native._module.cache_clear()


def test_elf_symbols_finds_a_static_table(tmp_path) -> None:
    # an independent check of the symbol table's reading: a static array's offset from an exported function
    import ctypes

    from biped_slide.build import compile_shared

    source = tmp_path / "table.c"
    source.write_text("static int hidden_table[16] = {1};\nint *where_is_the_table(void) { return hidden_table; }\n")
    lib = tmp_path / "libtable.so"
    compile_shared([source], lib)
    found = elf_symbols(lib, {"hidden_table", "where_is_the_table", "not_there"})
    assert set(found) == {"hidden_table", "where_is_the_table"}
    loaded = ctypes.CDLL(str(lib))
    loaded.where_is_the_table.restype = ctypes.c_void_p
    function = ctypes.cast(loaded.where_is_the_table, ctypes.c_void_p).value
    table = loaded.where_is_the_table()
    assert table - function == found["hidden_table"] - found["where_is_the_table"]


def test_native_records_checks_its_buffer() -> None:
    ctrl, _ = _setup("stand-recovery", engine="pybullet")
    tick = ctrl.native_tick()
    with pytest.raises(BipedSlideError, match="cannot hold 2 records"):
        ctrl.native_records(np.zeros(tick.record_size // 8), 2)
    with pytest.raises(BipedSlideError, match="C tick"):
        _setup("stand-recovery", backend="python", engine="pybullet")[0].native_records(np.zeros(10), 0)
