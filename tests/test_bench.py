"""The benchmarks run (quick) and report every section and target; timings are never asserted."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from biped_slide.bench import run_bench
from biped_slide.bench.report import markdown

pytestmark = pytest.mark.slow  # closed-loop runs of seconds each

KEYS = (
    "tick_median_us",
    "tick_p99_us",
    "compiled_call_median_us",
    "casadi_call_median_us",
    "qp_solve_median_us",
    "proxsuite_warm_median_us",
    "realtime_factor",
    "pybullet_realtime_factor",
    "reference_realtime_factor",
    "mujoco_realtime_factor",
    "reference_step_median_us",
    "machine",
    "tick",
    "code_paths",
    "qp_solvers",
    "scaling",
    "targets",
    "agreement_ok",
)


@pytest.fixture(scope="module")
def bench(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, dict]:
    out = tmp_path_factory.mktemp("bench")
    messages: list[str] = []
    realtime_calls: list[bool] = []

    def realtime(quick: bool) -> dict[str, dict[str, dict[str, float]]]:
        realtime_calls.append(quick)  # the shape of biped_slide.analysis.throughput.realtime_factors
        return {
            "stand-recovery": {
                "reference": {"realtime_factor": 3.0, "peak_memory_MiB": 100.0},
                "pybullet": {"realtime_factor": 12.0, "peak_memory_MiB": 150.0},
            }
        }

    result = run_bench(out, quick=True, progress=messages.append, realtime=realtime)
    assert messages and realtime_calls == [True]
    return out, result


def test_writes_json_and_markdown_with_the_keys(bench) -> None:
    out, _ = bench
    data = json.loads((out / "bench.json").read_text())
    for key in KEYS:
        assert key in data, key
    assert data["realtime_factor"]["stand-recovery"]["reference"]["realtime_factor"] == 3.0
    pybullet = next(t for t in data["targets"] if t["key"] == "pybullet_realtime_factor")
    assert pybullet["value"] == 12.0 and pybullet["met"] is True
    ref = next(t for t in data["targets"] if t["key"] == "reference_realtime_factor")
    assert data["reference_realtime_factor"] == ref["value"] == 3.0 and ref["met"] is False
    assert ref["limit"] == 20.0 and "the controller's step alone has median" in ref["note"]
    mj = next(t for t in data["targets"] if t["key"] == "mujoco_realtime_factor")
    assert data["mujoco_realtime_factor"] is None and mj["value"] is None and mj["note"] == "not measured"
    md = (out / "bench.md").read_text()
    for heading in ("## Targets", "## 1. A tick", "## 2. Code paths", "## 3. QP solvers", "## 4.", "## 5. Scaling"):
        assert heading in md
    assert data["machine"]["cores"] and data["machine"]["python"] in md
    assert "| stand-recovery / pybullet | 12.00 | 150.0 |" in md
    assert "| reference simulator, simulated s per wall s (slowest scenario) | >= 20 | 3.00 | **no** |" in md
    assert "The reference engine's own step" in md


def test_the_reference_step_is_timed_in_both_backends(bench) -> None:
    _, result = bench
    step = result["reference_step"]
    assert step["compiled"]["n"] > step["python"]["n"] > 0
    assert result["reference_step_median_us"] == step["compiled"]["median_us"]
    assert step["max_velocity_diff"] < 1e-9  # the same physics (tests/test_reference_compiled.py)


def test_agreement_checks_pass(bench) -> None:
    _, result = bench
    assert result["agreement_ok"]
    for name, entry in result["code_paths"].items():
        assert entry["agrees"], (name, entry["agreement_casadi"], entry["agreement_numpy"])
    for path in ("compiled", "general"):
        assert result["tick"][path]["staged_matches_step_max_torque_diff"] <= 1e-9
    assert result["tick"]["compiled"]["compiled_path"] and not result["tick"]["general"]["compiled_path"]


def test_inputs_cover_both_contact_modes(bench) -> None:
    _, result = bench
    modes = {m for entry in result["inputs"] for m in entry["modes"]}
    assert {"sliding", "stopping", "standing"} <= modes


def test_solvers_and_scaling_are_reported(bench) -> None:
    _, result = bench
    solvers = result["qp_solvers"]
    assert solvers["proxsuite_warm"]["installed"] and solvers["proxsuite_warm"]["failures"] == 0
    assert solvers["proxsuite_warm"]["max_torque_diff"] < 1e-5  # ProxSuite without the polish, same QP
    assert solvers["proxsuite_polished"]["max_torque_diff"] <= 1e-12  # with the polish: the controller's answer
    for key in ("osqp", "quadprog", "daqp"):
        assert key in solvers  # installed or not, each has its row
        if solvers[key]["installed"] and solvers[key].get("n"):
            assert solvers[key]["max_dual_residual"] < 1e-5  # their multipliers in the one sign convention
    assert [r["extra_rows"] for r in result["scaling"]["rows"]] == [0, 1, 2, 4, 8]
    sizes = [r["qp_size_standing"]["n_in"] for r in result["scaling"]["rows"]]
    assert sizes == [3, 4, 5, 7, 11]


def test_without_realtime_the_section_is_skipped(bench) -> None:
    _, result = bench
    md = markdown({**result, "realtime_factor": None})
    assert "Skipped: run_bench was called without a `realtime` callable" in md
