"""The whole tick in C (biped_slide.controller.ctick): the C API, the backend against the Python tick, the example."""

from __future__ import annotations

import ctypes
import dataclasses
import json
import math
import subprocess
from pathlib import Path

import numpy as np
import pytest

from biped_slide.config import load_config
from biped_slide.controller import BalanceController, Mode
from biped_slide.controller.ctick import (
    HAND_WRITTEN,
    CompiledTick,
    check_tick,
    generate_tick,
    load_tick,
    tick_sources,
)
from biped_slide.controller.formulation import Constraint
from biped_slide.controller.preview import MAP_MAX
from biped_slide.errors import BipedSlideError
from biped_slide.scenario import load_scenario, run_scenario
from tests import tick_example

REPO = Path(__file__).resolve().parents[1]
D = ctypes.c_double
P = ctypes.POINTER


@pytest.fixture(scope="module")
def config():
    return load_config()


def _same(a: float, b: float) -> bool:
    return a == b or (math.isnan(a) and math.isnan(b))


def test_the_ground_map_is_checked_and_kept_by_a_reset(model, config) -> None:
    """bs_tick_set_ground_map refuses what SlopePreview.set_map refuses; the controller names the bad kink."""
    ctrl = BalanceController(model, dataclasses.replace(
        config, ground=dataclasses.replace(config.ground, preview_duration=0.2)), backend="c")  # fmt: skip
    lib, state = ctrl._ctick.lib, ctrl._ctick.state
    x, b, a = (D * 3)(0.0, 1.0, 2.0), (D * 3)(0.0, 0.1, 0.0), (D * 3)(0.1, 0.0, -0.1)
    assert tick_lib_call(lib, state, 3, x, b, a) == 0
    assert tick_lib_call(lib, state, 3, (D * 3)(0.0, 1.0, 1.0), b, a) == -1  # two at one x
    assert tick_lib_call(lib, state, 3, (D * 3)(0.0, math.nan, 2.0), b, a) == -1
    assert tick_lib_call(lib, state, 3, x, (D * 3)(0.0, 2.0, 0.0), a) == -1  # beyond 90 degrees
    assert tick_lib_call(lib, state, MAP_MAX + 1, x, b, a) == -1
    with pytest.raises(BipedSlideError, match=r"1\.0 m"):
        ctrl.set_ground_map([(1.0, 0.0, 0.1), (1.0, 0.1, 0.0)])
    with pytest.raises(BipedSlideError, match="at most"):
        ctrl.set_ground_map([(float(k), 0.0, 0.1 * (k % 2)) for k in range(MAP_MAX + 1)])
    ctrl.set_ground_map([(2.0, 0.2, 0.0), (1.0, 0.0, 0.2)])  # sorted on the way in
    assert ctrl.preview.kinks == ((1.0, 0.0, 0.2), (2.0, 0.2, 0.0))
    ctrl.reset()
    assert ctrl.preview.kinks == ((1.0, 0.0, 0.2), (2.0, 0.2, 0.0))


def tick_lib_call(lib, state, n: int, x, before, after) -> int:
    """bs_tick_set_ground_map through ctypes."""
    lib.bs_tick_set_ground_map.argtypes = [ctypes.c_void_p, ctypes.c_int, ctypes.c_void_p, ctypes.c_void_p,
                                           ctypes.c_void_p]  # fmt: skip
    lib.bs_tick_set_ground_map.restype = ctypes.c_int
    return lib.bs_tick_set_ground_map(state, n, x, before, after)


@pytest.fixture(scope="module")
def tick(model, config) -> CompiledTick:
    path, sources = load_tick(model, config)
    return CompiledTick(path, sources.layouts, sources.params, model.nq, model.actuation_matrix().shape[1])


def _recorded():
    inputs = np.loadtxt(tick_example.DATA / "tick_log_input.csv", delimiter=",", skiprows=1)
    mode, mu = (tick_example.DATA / "tick_log_start.txt").read_text().split()
    return inputs, Mode(mode), float(mu)


def _step_args(row: np.ndarray, nq: int) -> tuple:
    """(q, v, force, t) of a recorded row [t, q, v, fx, fy], as views of the row (no copy)."""
    return row[1 : 1 + nq], row[1 + nq : 1 + 2 * nq], row[1 + 2 * nq :], row[0]


def _replay(tick: CompiledTick, inputs: np.ndarray, mode: Mode, mu: float) -> tuple[np.ndarray, list[int]]:
    nq = tick.nq
    tick.reset(mode, mu)
    taus, codes = [], []
    for row in inputs:
        tick.q[:], tick.v[:], tick.force[:], _ = _step_args(row, nq)
        codes.append(tick.step(row[0]))
        taus.append(tick.tau.copy())
    return np.array(taus), codes


def test_reset_makes_the_tick_deterministic(tick) -> None:
    inputs, mode, mu = _recorded()
    first, codes = _replay(tick, inputs, mode, mu)
    again, codes_again = _replay(tick, inputs, mode, mu)
    np.testing.assert_array_equal(first, again)
    assert codes == codes_again and set(codes) == {0, 1}  # the recorded log holds a non-finite state
    assert np.isfinite(first).all()


def test_non_finite_inputs_give_the_last_good_torque_and_change_nothing(tick, model) -> None:
    inputs, mode, mu = _recorded()
    nq = model.nq
    clean = inputs[:80].copy()
    clean[:, 1:] = np.where(np.isfinite(clean[:, 1:]), clean[:, 1:], clean[0, 1:])  # no bad sample
    want, _ = _replay(tick, clean, mode, mu)
    for column, value in ((1, math.nan), (1 + nq, math.inf), (0, math.nan)):
        bad = np.insert(clean, 50, clean[49], axis=0)
        bad[50, column] = value
        got, codes = _replay(tick, bad, mode, mu)
        assert codes[50] == 1 and codes.count(1) == 1
        np.testing.assert_array_equal(got[50], want[49])  # the last good torque (within the limits)
        np.testing.assert_array_equal(np.delete(got, 50, axis=0), want)  # nothing else changed
    # a lost force sample is held, as the Python controller does
    held = clean.copy()
    held[60, -2:] = math.nan
    ctrl = BalanceController(model, backend="python")
    ctrl.reset(mode, mu)
    got, codes = _replay(tick, held, mode, mu)
    for k, row in enumerate(held):
        tau, rec = ctrl.step(*_step_args(row, nq))
        assert rec.force_held == (k == 60)
        assert np.max(np.abs(got[k] - tau)) <= 1e-9


def test_c_api_null_arguments_and_bad_mode(tick) -> None:
    lib = tick.lib
    tau = np.ones(tick.n_act)
    lib.bs_tick_step.argtypes = [ctypes.c_void_p] * 4 + [D] + [ctypes.c_void_p] * 2
    assert lib.bs_tick_step(tick.state, None, None, None, 0.0, tau.ctypes.data, None) == -1
    np.testing.assert_array_equal(tau, 0.0)
    assert lib.bs_tick_reset(tick.state, 7, 0.1) == -1
    assert lib.bs_tick_reset(None, 0, 0.1) == -1
    lib.bs_qp_status_name.restype = ctypes.c_char_p
    assert lib.bs_qp_status_name(0) == b"HOT_START" and lib.bs_qp_status_name(99) == b"?"


NO_ALLOC_HARNESS = r"""
#include <stdio.h>
#include <stdlib.h>
#include "bs_tick.h"
static long n_alloc = 0;
void *__real_malloc(size_t n);
void *__real_calloc(size_t n, size_t m);
void *__real_realloc(void *p, size_t n);
void *__wrap_malloc(size_t n) { ++n_alloc; return __real_malloc(n); }
void *__wrap_calloc(size_t n, size_t m) { ++n_alloc; return __real_calloc(n, m); }
void *__wrap_realloc(void *p, size_t n) { ++n_alloc; return __real_realloc(p, n); }
int main(void)
{
    double q[BS_NQ] = {0}, v[BS_NQ] = {0}, f[2] = {-15.0, 500.0}, tau[BS_NACT];
    bs_tick_record r;
    long before, k;
    bs_tick *s = bs_tick_create(&bs_tick_default_params);
    if (!s) return 3;
    before = n_alloc;
    q[BS_NBASE + 1] = -0.3;
    for (k = 0; k < 2000; ++k) {
        q[BS_NBASE] = 0.01 * (double)(k % 17);
        f[1] = k % 100 == 0 ? 0.0 / 0.0 : 500.0;
        bs_tick_step(s, q, v, f, 1e-3 * (double)k, tau, &r);
    }
    bs_tick_reset(s, BS_STANDING, 0.15);
    for (k = 0; k < 200; ++k) bs_tick_step(s, q, v, f, 1e-3 * (double)k, tau, &r);
    printf("%ld %ld\n", before, n_alloc - before);
    bs_tick_destroy(s);
    return 0;
}
"""


@pytest.mark.slow  # compiles the whole tick (about 10 s)
def test_step_never_allocates(tmp_path: Path, model, config) -> None:
    """Every malloc, calloc and realloc of the tick's objects is counted (the linker's --wrap): none in step."""
    generate_tick(tmp_path, model, config, compile=False)
    (tmp_path / "harness.c").write_text(NO_ALLOC_HARNESS)
    wrap = "-Wl,--wrap=malloc,--wrap=calloc,--wrap=realloc"
    sources = ["harness.c", "bs_tick_params.c", "bs_tick.c", "bs_qp.c", "bs_kkt.c", "bs_tick_model.c",
               "biped_slide_terms.c"]
    subprocess.run(["cc", "-O1", wrap, "-o", "harness", *sources, "-lm"], cwd=tmp_path, check=True)
    out = subprocess.run([str(tmp_path / "harness")], capture_output=True, text=True, check=True).stdout.split()
    assert out == ["1", "0"], out  # one allocation (create), none in 2200 steps and a reset


# --------------------------------------------------------------- the backend
def test_backend_choice_and_errors(model) -> None:
    with pytest.raises(BipedSlideError, match=r"backend must be one of \['auto', 'c', 'python'\], got 'fortran'"):
        BalanceController(model, backend="fortran")
    with pytest.raises(BipedSlideError, match=r"controller\.backend must be one of"):
        load_config(overrides={"controller.backend": "gpu"})
    assert BalanceController(model).backend == "c"
    assert BalanceController(model, config=load_config(overrides={"controller.backend": "python"})).backend == "python"
    with pytest.raises(BipedSlideError, match="the C backend is unavailable: the explicit-force form"):
        BalanceController(model, explicit_force=True, backend="c")
    auto = BalanceController(model, explicit_force=True)
    assert auto.backend == "python" and "explicit-force" in auto.backend_reason
    with pytest.raises(BipedSlideError, match="stage marks"):
        BalanceController(model, backend="c").step(np.zeros(5), np.zeros(5), np.zeros(2), 0.0, marks=[])


class _Opaque(Constraint):
    """A constraint that only NumPy can fill (it calls a NumPy routine on the state)."""

    name = "opaque"
    equality = False

    def size(self, layout) -> int:
        return 1

    def fill(self, ctx, layout, A, lo, hi) -> None:
        A[0, layout.tau] = np.sign(np.asarray(ctx.q, dtype=float)[2]) + 1.0
        lo[0], hi[0] = -np.inf, 1e6


def test_untraceable_constraint_refuses_the_c_backend(model) -> None:
    with pytest.warns(RuntimeWarning, match="cannot be compiled"):
        auto = BalanceController(model, extra_constraints=[_Opaque()])
    assert auto.backend == "python" and "QP assembly is not compiled" in auto.backend_reason
    with pytest.raises(BipedSlideError, match=r"C backend is unavailable: the QP assembly is not compiled"):
        with pytest.warns(RuntimeWarning):
            BalanceController(model, extra_constraints=[_Opaque()], backend="c")


def test_untraceable_configured_constraint_is_named_in_the_refusal(model) -> None:
    """A researcher's ``module:Class`` in ``sliding.constraints`` that only NumPy can fill: 'auto' runs the
    Python tick and says which entry, 'c' refuses naming it; the shipped torso task beside it is not blamed."""
    torso = {"class": "biped_slide.controller.tasks:TorsoTask", "parameters": {"kp": 100.0, "kd": 30.0, "weight": 1.0}}
    opaque = {"class": "tests.test_ctick:_Opaque", "parameters": {}}
    config = load_config(overrides={"sliding.constraints": [torso, opaque]})
    with pytest.warns(RuntimeWarning, match="cannot be compiled"):
        auto = BalanceController(model, config)
    assert auto.backend == "python"
    assert auto.backend_reason.startswith(
        "the QP assembly is not compiled: sliding.constraints[1] ('tests.test_ctick:_Opaque') cannot be traced"
    ), auto.backend_reason
    with pytest.raises(BipedSlideError, match=r"C backend is unavailable: .*sliding\.constraints\[1\] "
                                              r"\('tests\.test_ctick:_Opaque'\)"):  # fmt: skip
        with pytest.warns(RuntimeWarning):
            BalanceController(model, config, backend="c")


def test_weighted_tasks_given_as_objects_are_in_the_c_tick(model) -> None:
    """A torso task of other gains given to the controller as an object (every mode, so the standing and
    stopping QPs get a variable cost too) is traced into the C tick: the same H, g and torques as Python."""
    from biped_slide.controller.tasks import TorsoTask

    inputs, mode, mu = _recorded()
    nq = model.nq
    extra = [TorsoTask(kp=50.0, kd=10.0, weight=2.0)]
    py = BalanceController(model, backend="python", extra_constraints=extra)
    c = BalanceController(model, backend="c", extra_constraints=extra)
    assert all(f.cost_blocks for f in c.formulations.values())
    for ctrl in (py, c):
        ctrl.reset(mode, mu)
    seen = set()
    for row in inputs:
        args = _step_args(row, nq)
        tau_p, _ = py.step(*args)
        tau_c, rec_c = c.step(*args)
        assert np.max(np.abs(tau_c - tau_p)) <= 1e-9
        if rec_c.qp_ok:
            seen.add(rec_c.mode)
            np.testing.assert_allclose(c.last_problem.H, py.last_problem.H, rtol=0, atol=1e-9)
            np.testing.assert_allclose(c.last_problem.g, py.last_problem.g, rtol=0, atol=1e-9)
    assert seen == {"sliding", "stopping", "standing"}
    plain = BalanceController(model, backend="c")
    assert plain._ctick.path != c._ctick.path  # another library: the task is in its QP


def _records_agree(a, b, tol: float = 1e-9) -> None:
    for field in dataclasses.fields(a):
        x, y = getattr(a, field.name), getattr(b, field.name)
        if field.name in ("qp_status", "qp_iterations"):  # the solvers' own names and counts
            continue
        if isinstance(x, tuple):
            np.testing.assert_allclose(np.array(y, float), np.array(x, float), rtol=0, atol=tol, err_msg=field.name)
        elif isinstance(x, float):
            assert _same(x, y) or abs(x - y) <= tol * max(1.0, abs(x)), (field.name, x, y)
        else:
            assert x == y, (field.name, x, y)


def test_c_backend_gives_the_python_records_on_the_recorded_log(model) -> None:
    inputs, mode, mu = _recorded()
    nq = model.nq
    py, c = BalanceController(model, backend="python"), BalanceController(model, backend="c")
    for ctrl in (py, c):
        ctrl.reset(mode, mu)
    for row in inputs:
        args = _step_args(row, nq)
        tau_p, rec_p = py.step(*args)
        tau_c, rec_c = c.step(*args)
        assert np.max(np.abs(tau_c - tau_p)) <= 1e-9
        _records_agree(rec_p, rec_c)
        assert c.mode is py.mode
        if rec_c.qp_ok:
            sol_p, sol_c = py.last_solution, c.last_solution
            np.testing.assert_allclose(sol_c.x, sol_p.x, rtol=0, atol=1e-8)
            np.testing.assert_allclose(c.last_problem.A, py.last_problem.A, rtol=0, atol=1e-9)
            # the torso task (a departure, on by default) makes the sliding cost vary: C assembles it too
            np.testing.assert_allclose(c.last_problem.H, py.last_problem.H, rtol=0, atol=1e-9)
            np.testing.assert_allclose(c.last_problem.g, py.last_problem.g, rtol=0, atol=1e-9)
            if rec_c.mode == "sliding":
                H0 = c.formulations[Mode.SLIDING].H0
                assert np.max(np.abs(c.last_problem.H - H0)) > 0.5 and np.any(c.last_problem.g != 0.0)
    bad, _ = c.step("not a state", np.zeros(nq), np.zeros(2), 0.0)
    assert np.isfinite(bad).all()


@pytest.mark.slow  # builds the C tick of other parameters (about 10 s the first time)
def test_c_backend_takes_new_parameters_keeping_its_history(model) -> None:
    inputs, mode, mu = _recorded()
    nq = model.nq
    py, c = BalanceController(model, backend="python"), BalanceController(model, backend="c")
    for ctrl in (py, c):
        ctrl.reset(mode, mu)
    for k, row in enumerate(inputs[:120]):
        if k == 60:
            for ctrl in (py, c):
                cfg = ctrl.config
                ctrl.config = dataclasses.replace(cfg, sliding=dataclasses.replace(cfg.sliding, epsilon=0.05))
        args = _step_args(row, nq)
        assert np.max(np.abs(c.step(*args)[0] - py.step(*args)[0])) <= 1e-9
    with pytest.raises(BipedSlideError, match="need a new controller"):
        c.config = dataclasses.replace(c.config, sliding=dataclasses.replace(c.config.sliding, equation="standing"))


def test_new_parameters_reach_the_law_keeping_its_state(model) -> None:
    """A config assigned to a controller reaches the law's parameters at once (both backends: the C tick takes them
    at run time, with no rebuild), and the law's state stays: the friction and ground estimates, the mode."""
    for backend in ("python", "c"):
        ctrl = BalanceController(model, backend=backend)
        ctrl.reset(Mode.SLIDING, 0.17)
        before = ctrl._ctick.path if backend == "c" else None
        cfg = ctrl.config
        new = dataclasses.replace(
            cfg,
            friction=dataclasses.replace(cfg.friction, time_constant=0.02, fy_min_ratio=0.3),
            ground=dataclasses.replace(cfg.ground, time_constant=0.05, preview_duration=0.2),
            switch=dataclasses.replace(cfg.switch, stop_speed=0.03),
            stopping=dataclasses.replace(cfg.stopping, reversal_duration=0.4),
        )
        ctrl.config = new
        assert ctrl._law_params.friction == new.friction and ctrl._law_params.stopping == new.stopping
        if backend == "c":
            assert ctrl._ctick.path == before  # the same library: the values are data
            state = ctrl._c_layouts.state
            values = dict(zip((f.name for f in state.fields), ctrl._ctick.law_state(), strict=False))
            assert values["mu"] == 0.17 and values["mode"] == 0.0
            params = ctrl._c_layouts.params
            offsets = {f.name: f.offset for f in params.fields}
            assert ctrl._ctick._params[offsets["friction_time_constant"]] == 0.02
        else:
            assert ctrl.state.mu == 0.17 and ctrl.mode is Mode.SLIDING
        assert ctrl.friction.alpha == pytest.approx(1.0 - math.exp(-ctrl.dt / 0.02)) and ctrl.friction.mu == 0.17


# ----------------------------------------------------------------- artefacts
def test_committed_controller_folder_is_up_to_date(model, config) -> None:
    """codegen/controller holds what ``biped-slide codegen --controller --no-compile --generated-only --out
    codegen/controller`` writes now: the generated files and the manifest, no copy of the hand-written C (the
    manifest names them; the example is built by make, in CI, with them beside it)."""
    sources = tick_sources(model, config)
    folder = REPO / "codegen" / "controller"
    generated = [name for name in sources.files if name not in HAND_WRITTEN]
    assert sorted(p.name for p in folder.iterdir() if p.suffix not in (".so", ".o")) == sorted(
        [*generated, "manifest.json"])  # fmt: skip
    assert check_tick(folder, sources, require_library=False) == []
    manifest = json.loads((folder / "manifest.json").read_text())
    assert manifest["omitted"] == {name: f"biped_slide/controller/{src}" for name, src in HAND_WRITTEN.items()}


def test_tick_manifest_detects_stale_and_edited_sources(tmp_path: Path, model, config) -> None:
    sources = tick_sources(model, config)
    generate_tick(tmp_path, model, config, compile=False, sources=sources)
    assert check_tick(tmp_path, sources, require_library=False) == []
    assert "no compiled library recorded in the manifest" in check_tick(tmp_path, sources)
    other = tick_sources(model, dataclasses.replace(config, sliding=dataclasses.replace(config.sliding, epsilon=0.03)))
    assert any("stale" in p for p in check_tick(tmp_path, other, require_library=False))
    edited = tmp_path / "bs_tick.c"
    edited.write_bytes(edited.read_bytes() + b"\n")
    assert check_tick(tmp_path, sources, require_library=False) == ["bs_tick.c does not match its hash in the manifest"]


@pytest.mark.slow  # make compiles the whole tick (about 10 s)
def test_example_reproduces_the_recorded_log(tmp_path: Path) -> None:
    example = tick_example.build_example(tmp_path)
    rows, timing = tick_example.replay(example, tmp_path)
    diff, modes = tick_example.compare(rows)
    assert diff <= tick_example.TOLERANCE and modes == 0
    assert timing["ticks"] == rows.shape[0] and timing["median_us"] > 0.0


def replay_agreement(
    scenario: str,
    engine: str,
    robot: str | None = None,
    duration: float | None = None,
    departures: bool = True,
    overrides: dict | None = None,
) -> dict:
    """Run ``scenario`` with the Python controller, replay its logged inputs through the C tick; the differences."""
    overrides = {"controller.backend": "python", **({"robot.description": robot} if robot else {}), **(overrides or {})}
    if not departures:
        overrides["controller.departures"] = False
    sc = load_scenario(scenario, overrides=overrides)
    run = run_scenario(sc, engine, duration=duration)
    py = run.controller
    mode = Mode(sc["scenario.initial_mode"])
    c = BalanceController(py.model, dataclasses.replace(py.config, backend="c"), dt=sc["scenario.dt"], mode=mode,
                          equations=py.equations)  # fmt: skip
    c.set_ground_map(run.terrain.kinks)  # the run's map (used with ground.preview_duration > 0)
    c.reset(mode, mu=run.friction(0.0) if mode is Mode.SLIDING else None)
    log = run.log
    qs, vs, fs = log.sensed_q or log.q, log.sensed_v or log.v, log.sensed_force or log.force
    worst, modes, records = 0.0, 0, []
    for k, rec in enumerate(log.records):
        tau, rec_c = c.step(qs[k], vs[k], fs[k], rec.t)
        worst = max(worst, float(np.max(np.abs(tau - np.array(rec.tau)))))
        modes += rec_c.mode != rec.mode
        records.append(rec_c)
    return {"run": run, "records": records, "max_tau_diff": worst, "mode_differences": modes, "c": c}


@pytest.mark.slow
def test_other_robot_c_tick_agrees() -> None:
    """biped_with_arm (6 coordinates, 3 actuators): the C tick replays the Python run's inputs to 1e-9 N m."""
    out = replay_agreement("stand-recovery", "reference", robot="biped_with_arm", duration=1.5)
    assert out["c"].backend == "c" and out["run"].model.nq == 6 and len(out["records"][0].tau) == 3
    assert out["max_tau_diff"] <= 1e-9 and out["mode_differences"] == 0
    for rec_p, rec_c in zip(out["run"].log.records, out["records"], strict=True):
        _records_agree(rec_p, rec_c)


@pytest.mark.slow
@pytest.mark.parametrize("scenario", ["trapezoid", "stand-recovery"])
def test_the_child_robot_c_tick_agrees(scenario: str) -> None:
    """child_biped (the Table 1 biped at a child's scale, its own torque limits and stopping rate): the C tick
    replays the Python run's inputs to 1e-9 N m, every record."""
    out = replay_agreement(scenario, "reference", robot="child_biped", duration=3.0)
    assert out["c"].backend == "c" and out["run"].model.urdf_path.name == "child_biped.urdf"
    assert out["max_tau_diff"] <= 1e-9 and out["mode_differences"] == 0
    for rec_p, rec_c in zip(out["run"].log.records, out["records"], strict=True):
        _records_agree(rec_p, rec_c)


@pytest.mark.slow
@pytest.mark.parametrize("departures", [True, False], ids=["departures", "tables-as-printed"])
@pytest.mark.parametrize("engine", ["reference", "pybullet", "mujoco"])
@pytest.mark.parametrize("scenario", ["trapezoid", "sine-friction", "stand-recovery"])
def test_shipped_scenarios_c_tick_agrees_with_python(scenario: str, engine: str, departures: bool) -> None:
    """The three shipped scenarios, whole, with the default configuration (the departures on: the torso task
    in sliding, the standing torso integral) and with the tables as printed: the C tick fed the Python run's
    logged q, v, force and t gives its torques within 1e-9 N m at every tick, with the same mode sequence, and
    the same metrics."""
    from biped_slide.analysis.log import log_columns
    from biped_slide.analysis.metrics import compute_metrics

    out = replay_agreement(scenario, engine, departures=departures)
    c = out["c"]
    assert c.backend == "c"
    assert bool(c.config.sliding.constraints) == departures
    assert (c.config.standing.torso.integral_rate > 0.0) == departures
    assert out["max_tau_diff"] <= 1e-9, out["max_tau_diff"]
    assert out["mode_differences"] == 0
    run = out["run"]
    for rec_p, rec_c in zip(run.log.records, out["records"], strict=True):
        _records_agree(rec_p, rec_c)
    replayed = dataclasses.replace(run.log, records=out["records"])
    want = compute_metrics(run.log, run.scenario, log_columns(run.log, run.scenario, run.model))
    got = compute_metrics(replayed, run.scenario, log_columns(replayed, run.scenario, run.model))
    _metrics_agree(want, got)


@pytest.mark.slow
@pytest.mark.parametrize("engine", ["reference", "pybullet"])
def test_a_slide_that_turns_back_c_tick_agrees(engine: str) -> None:
    """Too slow for the hill (mu 0.10 < tan 10 degrees at 3 m/s): the foot stops where it cannot stay, slides
    back down and stops on the run-in; the ground estimate says it cannot stick, the reversal blend turns the
    equation's friction parameter. The C tick replays the Python run's inputs to 1e-9 N m, every record."""
    sc = {"friction.mean": 0.10, "release.speed": 3.0}
    out = replay_agreement("trapezoid", engine, duration=8.0, overrides=sc)
    records = out["run"].log.records
    blended = sum(1 for r in records if r.mode == "sliding" and r.mu_equation != r.mu_used)
    assert blended > 100  # the reversal blend ran (and the C tick gave the same mu_equation)
    assert min(r.foot_speed for r in records) < -0.5  # it slid back
    assert out["max_tau_diff"] <= 1e-9 and out["mode_differences"] == 0
    for rec_p, rec_c in zip(records, out["records"], strict=True):
        _records_agree(rec_p, rec_c)


@pytest.mark.slow
@pytest.mark.parametrize("engine", ["reference", "pybullet"])
def test_a_slope_preview_c_tick_agrees(engine: str) -> None:
    """The paper's trapezoid with its ground map and ``ground.preview_duration`` 0.1 s: the sliding equation's
    friction parameter turns around the two concave slope changes (the uphill's foot, the valley's floor), 0.1 s
    each side. The C tick, given the same map, replays the Python run's inputs to 1e-9 N m, every record."""
    out = replay_agreement("trapezoid", engine, duration=4.0, overrides={"controller.ground.preview_duration": 0.1})
    records = out["run"].log.records
    turned = sum(1 for r in records if r.mode == "sliding" and r.mu_equation != r.mu_used)
    assert 300 < turned < 420  # 2 x 200 ticks, less the ticks where the blend meets mu* (the reversal's own none)
    assert out["max_tau_diff"] <= 1e-9 and out["mode_differences"] == 0
    for rec_p, rec_c in zip(records, out["records"], strict=True):
        _records_agree(rec_p, rec_c)


@pytest.mark.slow
def test_a_rolling_foot_c_tick_agrees() -> None:
    """Section 4.3's standing recovery in PyBullet with ``controller.contact.rolling``: the standing QP's force map
    and rows are the rolling foot's in the traced C assembly too, and the C tick replays the Python run to
    1e-9 N m, every record."""
    out = replay_agreement("stand-recovery", "pybullet", duration=2.0, overrides={"controller.contact.rolling": True})
    records = out["run"].log.records
    assert sum(r.mode == "standing" for r in records) > 1500
    assert out["max_tau_diff"] <= 1e-9 and out["mode_differences"] == 0
    for rec_p, rec_c in zip(records, out["records"], strict=True):
        _records_agree(rec_p, rec_c)


def _metrics_agree(want, got, where: str = "") -> None:
    if isinstance(want, dict):
        assert set(want) == set(got), where
        for key in want:
            if "iterations" not in key:  # the solvers' own counts (ProxSuite's against the active-set solver's)
                _metrics_agree(want[key], got[key], f"{where}.{key}")
    elif isinstance(want, float):
        assert _same(want, got) or abs(want - got) <= 1e-9 * max(1.0, abs(want)), (where, want, got)
    else:
        assert want == got, (where, want, got)


def test_c_backend_keeps_friction_mu_the_estimate(model) -> None:
    """``controller.friction.mu`` (the gym environment's observed mu*) follows the C tick's estimate."""
    inputs, mode, _ = _recorded()
    nq = model.nq
    mu = 0.3  # away from the log's mu*, so that the estimate moves
    py, c = BalanceController(model, backend="python"), BalanceController(model, backend="c")
    for ctrl in (py, c):
        ctrl.reset(mode, mu)
    for row in inputs[:60]:
        args = _step_args(row, nq)
        py.step(*args)
        _, rec = c.step(*args)
        assert c.friction.mu == rec.mu_est and abs(c.friction.mu - py.friction.mu) <= 1e-12
    assert abs(c.friction.mu - mu) > 0.01  # it moved


def test_the_extension_gives_the_ctypes_bits(model) -> None:
    """The CPython extension (tick_python.c) against its plain twin, the ctypes call: every field, bit for bit."""
    inputs, mode, mu = _recorded()
    nq = model.nq
    ext, plain = BalanceController(model, backend="c"), BalanceController(model, backend="c")
    assert ext.c_binding == "extension"
    for ctrl in (ext, plain):
        ctrl.reset(mode, mu)
    rows = [tuple(r) for r in inputs[:300]]
    rows[100] = (rows[100][0], *([math.nan] * nq), *rows[100][1 + nq :])  # an invalid state: the fallback torque
    for k, row in enumerate(rows):
        r = np.array(row)
        q_, v_, f_, t_ = _step_args(r, nq)
        args = (q_, v_, f_, float(t_))
        if k % 7 == 3:  # lists and integer times take the ctypes path inside step: the same answer
            args = (list(args[0]), list(args[1]), list(args[2]), args[3])
        tau_e, rec_e = ext.step(*args)
        tau_p, rec_p = plain.tick._step_ctypes(*args)
        np.testing.assert_array_equal(tau_e, tau_p)
        for field in dataclasses.fields(rec_p):
            x, y = getattr(rec_e, field.name), getattr(rec_p, field.name)
            if isinstance(y, tuple):
                assert type(x) is tuple and len(x) == len(y) and all(map(_same, x, y)), (k, field.name, x, y)
            else:
                assert type(x) is type(y) and (x == y or _same(x, y)), (k, field.name, x, y)
        assert ext.friction.mu == plain.tick.mu and ext.mode is plain.mode
        if rec_p.qp_status != "invalid_input":
            np.testing.assert_array_equal(ext.last_solution.x, plain.last_solution.x)
    assert rows and tau_e is not ext._ctick.tau  # a copy, not the buffer the next tick overwrites
