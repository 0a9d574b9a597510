"""The results pipeline end to end on short runs (the edit loop's check of report, metrics, bench and throughput).

The long runs and the paper's numbers are in ``test_reproduce.py`` and
``test_bench.py`` (slow); these exercise the same code on a few ticks.
"""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest

from biped_slide.analysis.report import reproduce
from biped_slide.analysis.throughput import realtime_factors
from biped_slide.bench import run_bench
from biped_slide.bench.inputs import Recording
from biped_slide.controller import Mode
from biped_slide.scenario import load_scenario, run_scenario


@pytest.mark.slow
def test_a_short_reproduce_writes_the_report_and_every_metric(tmp_path: Path) -> None:
    path = reproduce(tmp_path, engines=("reference",), scenarios=("trapezoid", "stand-recovery"), duration=0.1,
                     progress=False, robots=("biped_with_arm",))  # fmt: skip
    report = path.read_text()
    results = json.loads((tmp_path / "results.json").read_text())
    assert set(results) == {"trapezoid", "stand-recovery"}
    for name, per_engine in results.items():
        m = per_engine["reference"]
        assert not m["fell"] and m["duration_s"] == pytest.approx(0.1) and m["qp_failures"] == 0
        assert f"## {name}" in report
        assert (tmp_path / name / "reference" / "equilibrium.png").stat().st_size > 0
    assert results["trapezoid"]["reference"]["slope_change_times_s"] == [None, None, None, None]  # not reached
    assert results["stand-recovery"]["reference"]["foot_slip_m"] < 1e-6
    assert "Runs shortened to 0.1 s" in report
    assert "## Other robots" in report and "| biped_with_arm | stand-recovery | reference | no |" in report
    robots = json.loads((tmp_path / "robots.json").read_text())
    assert set(robots["biped_with_arm"]) == {"trapezoid", "stand-recovery"}
    assert (tmp_path / "robots" / "biped_with_arm" / "trapezoid" / "reference" / "torso.png").is_file()
    assert "## The tables as printed" in report and "| trapezoid | reference | tables as printed |" in report
    printed = json.loads((tmp_path / "tables-as-printed.json").read_text())
    assert set(printed) == {"trapezoid", "stand-recovery"} and not printed["trapezoid"]["reference"]["fell"]


def _tiny_recording() -> Recording:
    run = run_scenario(load_scenario("stand-recovery"), "reference", duration=0.05)
    log = run.log
    return Recording("stand-recovery", Mode.STANDING, 0.15, list(log.q), list(log.v), list(log.force), list(log.t))


def test_the_benchmark_runs_every_section_on_a_few_ticks(tmp_path: Path) -> None:
    result = run_bench(tmp_path, quick=True, recordings=[_tiny_recording()], extra_rows=(0,))
    assert result["agreement_ok"]
    assert result["tick"]["compiled"]["step"]["n"] == 50
    assert [r["extra_rows"] for r in result["scaling"]["rows"]] == [0]
    assert result["qp_solvers"]["proxsuite_polished"]["max_torque_diff"] <= 1e-12
    md = (tmp_path / "bench.md").read_text()
    assert "## 5. Scaling" in md and "Skipped: run_bench was called without a `realtime` callable" in md
    assert {t["key"] for t in result["targets"]} >= {
        "tick_median_us",
        "proxsuite_warm_median_us",
        "c_tick_median_us",
        "python_c_tick_median_us",
        "pybullet_c_realtime_factor",
    }
    assert result["c_tick"]["step"]["n"] == 2 * 50 and result["python_c_tick"]["max_torque_diff_vs_python"] <= 1e-9
    loop = result["pybullet_loop"]
    assert loop["loop"] == "native" and loop["realtime_factor"] == result["pybullet_c_realtime_factor"] > 0.0
    assert loop["floor_realtime_factor"] >= loop["python_loop_realtime_factor"] > 0.0  # the same run's parts
    assert "## 6. The whole tick in C" in md


def test_throughput_runs_in_a_fresh_process() -> None:
    out = realtime_factors(scenarios=["stand-recovery"], engines=["reference"], duration=0.05)
    leaf = out["stand-recovery"]["reference"]
    assert leaf["simulated_s"] == pytest.approx(0.05) and not leaf["fell"]
    assert leaf["realtime_factor"] > 0.0 and math.isfinite(leaf["peak_memory_MiB"])
    assert np.isfinite(leaf["wall_s"])
