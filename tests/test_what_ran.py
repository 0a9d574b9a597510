"""Every run says what ran: the controller's tick backend and the loop, in its log, its files and a sweep's rows.

A closed-loop run (:func:`biped_slide.sim.runner.run_closed_loop`) runs its
ticks in the engine's loop in C or in the runner's Python loop
(:func:`~biped_slide.sim.runner.native_loop_reason` chooses); the controller's
tick runs in C or Python (``BalanceController.backend``).  Both reach
``metrics.json`` (``tick_backend``, ``loop``), ``scenario.json`` (with the
reasons), ``compare.md``, ``report.md`` and a sweep's runs table.  Short runs
(0.05 s of the standing recovery in the reference simulator).
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from biped_slide.cli import main
from biped_slide.scenario import ScenarioRun, load_scenario, run_scenario
from biped_slide.sim import runner
from biped_slide.sweep.expand import RunTask

SHORT = {"scenario.duration": 0.05}
#: The controller's default backend and the Python one (``controller.backend``).
BACKENDS = {"default": {}, "python": {"controller.backend": "python"}}


def _check(run: ScenarioRun, backend: str) -> None:
    c = run.controller
    assert run.tick_backend == run.log.tick_backend == c.backend
    assert run.loop == run.log.loop and run.loop in ("c", "python")
    assert (run.loop == "c") == (run.loop_reason == "")
    if backend == "python":
        assert c.backend == "python" and run.loop == "python"
        assert c.backend_reason in run.loop_reason and "Python" in run.loop_reason
    if c.backend == "c" and c.c_binding == "extension":  # a C compiler: the reference simulator's step is compiled
        assert run.loop == "c" and run.loop_reason == ""  # and it runs the loop in C with the C tick


@pytest.mark.parametrize("backend", list(BACKENDS))
def test_a_run_says_its_tick_backend_and_loop(backend: str) -> None:
    run = run_scenario(load_scenario("stand-recovery", overrides={**SHORT, **BACKENDS[backend]}), "reference")
    assert len(run.log.records) == 50
    _check(run, backend)
    info = run.execution()
    assert info == {
        "tick_backend": run.controller.backend,
        "tick_backend_reason": run.controller.backend_reason,
        "c_binding": run.controller.c_binding,
        "loop": run.loop,
        "loop_reason": run.loop_reason,
    }
    assert all(isinstance(v, str) for v in info.values())
    assert (info["tick_backend_reason"] == "") == (info["tick_backend"] == "c")


@pytest.mark.parametrize("backend", list(BACKENDS))
def test_simulate_writes_them_into_metrics_and_scenario_json(
    backend: str, tmp_path: Path, monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture
) -> None:
    """``biped-slide simulate``: metrics.json's top-level ``tick_backend`` and ``loop`` are the run's (text, not
    numbers), scenario.json holds them with the reasons; compare.md shows them once, not among the metrics."""
    from biped_slide.analysis import report
    from biped_slide.analysis.compare import compare

    runs: list[ScenarioRun] = []

    def keep(*args, **kwargs) -> ScenarioRun:
        runs.append(run_scenario(*args, **kwargs))
        return runs[-1]

    monkeypatch.setattr(report, "run_scenario", keep)
    out = tmp_path / "run"
    sets = [a for k, v in {**SHORT, **BACKENDS[backend]}.items() for a in ("--set", f"{k}={v}")]
    assert main(["simulate", "stand-recovery", "--engine", "reference", "--out", str(out), *sets]) == 0
    capsys.readouterr()
    (run,) = runs
    _check(run, backend)
    metrics = json.loads((out / "metrics.json").read_text())
    assert metrics["tick_backend"] == run.controller.backend and metrics["loop"] == run.loop
    assert isinstance(metrics["tick_backend"], str) and isinstance(metrics["loop"], str)
    meta = json.loads((out / "scenario.json").read_text())
    assert {k: meta[k] for k in run.execution()} == run.execution()
    assert meta["scenario"]["scenario"]["duration"] == 0.05  # the scenario's keys as before
    text = compare(out, out, tmp_path / "cmp").read_text()
    assert f"| tick_backend | {run.controller.backend} | {run.controller.backend} |" in text
    assert f"| loop | {run.loop} | {run.loop} |" in text
    assert text.count("| loop |") == 1 and text.count("| tick_backend |") == 1
    if backend == "python":  # metrics.json without them (an older run's): compare reads the log's meta
        for key in ("tick_backend", "loop"):
            del metrics[key]
        (out / "metrics.json").write_text(json.dumps(metrics))
        text = compare(out, out, tmp_path / "cmp-old").read_text()
        assert "| loop | python | python |" in text


def test_the_report_says_what_ran_per_engine(tmp_path: Path) -> None:
    from biped_slide.analysis.report import write_report

    per = {
        "reference": {"section": "4.3", "fell": False, "qp_failures": 0, "tick_backend": "c", "loop": "c"},
        "pybullet": {"section": "4.3", "fell": False, "qp_failures": 0},  # an older run's metrics
    }
    text = write_report(tmp_path, {"stand-recovery": per}).read_text()
    line = "Ran with (the controller's tick, the loop): reference: tick c, loop c; pybullet: tick n/a, loop n/a."
    assert line in text.splitlines()


# ---------------------------------------------------------------------------- where the loop is chosen
class _PlainEngine:
    """An engine without a loop in C (no :class:`~biped_slide.sim.native.NativeLoop`)."""


class _Controller:
    def __init__(self, backend: str | None, tick: object = None) -> None:
        if backend is not None:
            self.backend, self.backend_reason, self.c_binding = backend, "the test's reason", "ctypes (no extension)"
        self.tick = tick

    def native_tick(self) -> object:
        return self.tick


class _NativeEngine:
    def __init__(self, ready: bool, backend: str = "compiled") -> None:
        self.ready, self.backend = ready, backend

    def can_run_native(self) -> bool:
        return self.ready

    def run_native(self, controller, n, force, faults=None):  # pragma: no cover - never called here
        raise AssertionError


def test_native_loop_reason_names_the_first_reason_that_applies() -> None:
    why = runner.native_loop_reason
    c_tick = _Controller("c", tick=object())
    assert why(c_tick, _NativeEngine(True)) == ""
    assert "native=False" in why(c_tick, _NativeEngine(True), native=False)
    assert "_PlainEngine" in why(c_tick, _PlainEngine()) and "no loop in C" in why(c_tick, _PlainEngine())
    assert "backend 'python'" in why(c_tick, _NativeEngine(False, backend="python"))
    assert "cannot run its loop in C now" in why(c_tick, _NativeEngine(False))
    assert "the test's reason" in why(_Controller("python"), _NativeEngine(True))
    assert "ctypes (no extension)" in why(_Controller("c"), _NativeEngine(True))
    assert "_Controller" in why(_Controller(None), _NativeEngine(True))


def test_tick_backend_of_a_wrapping_controller_is_the_balance_controllers() -> None:
    class Wrapper:
        def __init__(self, inner: object) -> None:
            self.controller = inner

    assert runner.tick_backend(_Controller("c")) == "c"
    assert runner.tick_backend(Wrapper(_Controller("c"))) == "c"  # StopMPC steps its balance controller
    assert runner.tick_backend(Wrapper(object())) == runner.tick_backend(object()) == "python"


def test_native_false_runs_the_python_loop_and_says_so() -> None:
    from biped_slide.controller import BalanceController, Mode
    from biped_slide.scenario import make_engine, release, robot_model

    sc = load_scenario("stand-recovery")
    model = robot_model(sc)
    ctrl = BalanceController(model, sc.controller_config(), dt=sc["scenario.dt"], mode=Mode.STANDING)
    logs = []
    for native in (True, False):
        ctrl.reset(Mode.STANDING)
        sim = make_engine(sc, "reference", model, sc.terrain())
        sim.reset(*release(sc, model))
        logs.append(runner.run_closed_loop(ctrl, sim, 0.02, engine="reference", native=native))
        sim.close()
    a, b = logs
    assert b.loop == "python" and "native=False" in b.loop_reason
    assert a.loop == ("c" if a.loop_reason == "" else "python")
    assert a.tick_backend == b.tick_backend == ctrl.backend
    np.testing.assert_array_equal(np.array(a.q), np.array(b.q))  # the same log either way


# ---------------------------------------------------------------------------- a sweep's rows
@pytest.mark.parametrize("backend", list(BACKENDS))
def test_a_sweep_row_carries_them(backend: str, monkeypatch: pytest.MonkeyPatch, tmp_path: Path) -> None:
    from biped_slide.sweep import run as sweep_run
    from biped_slide.sweep.outputs import build_table, summarise, summary_markdown, write_csv, write_parquet
    from biped_slide.sweep.spec import load_spec

    runs: list[ScenarioRun] = []

    def keep(*args, **kwargs) -> ScenarioRun:
        runs.append(run_scenario(*args, **kwargs))
        return runs[-1]

    monkeypatch.setattr(sweep_run, "run_scenario", keep)
    overrides = {**SHORT, **BACKENDS[backend]}
    task = RunTask("0123456789abcdef", "stand-recovery", "reference", overrides, {"predicted": False})
    result = sweep_run.run_task(task)
    row = result["row"]
    assert row["error"] is None, row["traceback"]
    (run,) = runs
    _check(run, backend)
    assert row["tick_backend"] == run.controller.backend and row["loop"] == run.loop
    spec_file = tmp_path / "spec.toml"
    spec_file.write_text('[sweep]\nname = "one"\nscenarios = ["stand-recovery"]\nengines = ["reference"]\n'
                         "[grid]\nrelease.com_offset = [0.02]\n")  # fmt: skip
    spec = load_spec(spec_file)
    columns, rows = build_table([result], spec)
    assert columns[:5] == ["run_id", "scenario", "engine", "tick_backend", "loop"]
    write_csv(tmp_path / "runs.csv", columns, rows)
    write_parquet(tmp_path / "runs.parquet", columns, rows)
    import pyarrow.parquet as pq

    table = pq.read_table(tmp_path / "runs.parquet")
    assert table.schema.field("tick_backend").type == "string" and table.schema.field("loop").type == "string"
    assert table.column("loop").to_pylist() == [run.loop]
    summary = summarise(spec, rows, {}, [])
    key = f"tick {run.controller.backend}, loop {run.loop}"
    assert summary["ran_with"] == {"reference": {key: 1}}
    assert f"Runs per tick backend and loop: reference: 1 with {key}." in summary_markdown(summary)
