"""`biped-slide reproduce` end to end (every engine, full 10 s runs) and the paper's Section 4 properties.

The fixture runs the command once (about five minutes on two cores); the
tests read its ``results.json``, ``report.md`` and run folders.  The
properties below are checked for PyBullet and the reference simulator;
MuJoCo's are in ``tests/test_mujoco.py``.
"""

from __future__ import annotations

import importlib.util
import json
import math
import re
from pathlib import Path

import numpy as np
import pytest

from biped_slide.analysis.log import read_log
from biped_slide.analysis.report import simulate
from biped_slide.cli import main
from biped_slide.scenario import load_scenario

pytestmark = pytest.mark.slow  # closed-loop runs of seconds each

ENGINES = ("pybullet", "reference")
MG = 26.9 * 9.81
#: Engines whose logs must repeat bit for bit (MuJoCo when installed).
DETERMINISTIC = (*ENGINES, *(("mujoco",) if importlib.util.find_spec("mujoco") else ()))


@pytest.fixture(scope="module")
def reproduced(tmp_path_factory) -> tuple[Path, dict]:
    out = tmp_path_factory.mktemp("reproduce")
    assert main(["reproduce", "--out", str(out)]) == 0
    return out, json.loads((out / "results.json").read_text())


def test_report_lists_the_papers_numbers_with_figures(reproduced) -> None:
    out, _ = reproduced
    report = (out / "report.md").read_text()
    for name in ("trapezoid", "sine-friction", "stand-recovery"):
        assert f"## {name}" in report
        for engine in ENGINES:
            folder = out / name / engine
            for f in ("log.npz", "log.csv", "metrics.json", "scenario.json", "torso.png", "fy.png"):
                assert (folder / f).is_file(), folder / f
    for link in re.findall(r"!\[[^]]*\]\(([^)]+)\)", report):
        assert (out / link).is_file(), link
    assert "| torso angle stays within (Fig. 10) [deg] | 60 |" in report
    # Tables 2-3 as printed, beside the defaults, in the reference engine
    assert "## The tables as printed" in report
    printed = json.loads((out / "tables-as-printed.json").read_text())
    assert set(printed) == {"trapezoid", "sine-friction", "stand-recovery"}
    for name in printed:
        assert f"| {name} | reference | tables as printed |" in report
        scenario = json.loads((out / "tables-as-printed" / name / "reference" / "scenario.json").read_text())
        assert scenario["controller"] == {"controller.departures": False}
    engines = json.loads((out / "results.json").read_text())["trapezoid"]
    if "mujoco" in engines:  # a column per engine, and their agreement per scenario
        assert "ours, mujoco | diff, mujoco" in report and (out / "trapezoid" / "mujoco" / "log.npz").is_file()
        for name in ("trapezoid", "sine-friction", "stand-recovery"):
            assert f"### Agreement across engines, {name}" in report
    csv_header = (out / "sine-friction" / "pybullet" / "log.csv").read_text().splitlines()[0]
    for col in ("t_s", "mu_est", "mu_true", "U_m", "U_ref_m", "E_kg_m2_s", "torso_deg", "fy_N", "fx_N"):
        assert col in csv_header.split(",")


@pytest.mark.parametrize("engine", ENGINES)
def test_sine_friction_slides_stops_and_stands(reproduced, engine: str) -> None:
    out, results = reproduced
    m = results["sine-friction"][engine]
    assert not m["fell"] and m["duration_s"] == pytest.approx(10.0)
    assert m["qp_failures"] == 0
    assert 3.0 < m["stop_time_s"] < 4.0  # the paper: sliding stops after 3.6 s
    assert m["max_abs_torso_deg"] < 40.0  # the paper: within 20 degrees (ours larger, see report)
    assert m["max_u_error_m"] < 0.024  # the paper: at most 0.024 m (ours 0.017, at the release transient)
    assert m["max_abs_torso_sliding_deg"] < 20.0  # the paper: within 20 degrees while sliding (ours 18.5)
    assert m["mu_est_rmse"] < 0.02
    assert abs(m["final_torso_deg"]) < 2.0
    cols, _ = read_log(out / "sine-friction" / engine / "log.npz")
    mode = cols["mode"]
    i = int(np.argmax(mode == "standing"))
    assert i > 0 and np.all(mode[i:] == "standing")  # standing, and balanced, to the end
    contact = cols["in_contact"][1:]
    assert np.all(contact)
    fy, stopping = cols["fy_N"][1:], mode[1:] == "stopping"
    # the QP bounds its predicted F_y to [alpha_min, alpha_max] m g; over a tick of held torque the engine's
    # force drifts from it, most at the release (130.4 N against 131.9 N in the reference)
    assert np.all(fy[~stopping] > 0.5 * MG * 0.98) and np.all(fy < 2.5 * MG * 1.01)
    # the stopping phase keeps the sliding contact model while the capture rate brings the foot to rest: where
    # PyBullet's foot already sticks, F_y falls below the prediction (to 117 N for 30 ms against 216-242 N)
    assert np.all(fy[stopping] > 0.4 * MG)


@pytest.mark.parametrize("engine", ENGINES)
def test_stand_recovery_returns_upright_without_slip(reproduced, engine: str) -> None:
    _, results = reproduced
    m = results["stand-recovery"][engine]
    assert not m["fell"] and m["qp_failures"] == 0
    assert m["friction_cone_violations"] == 0
    assert m["foot_slip_m"] < 0.01  # no slip: the sphere only rolls a little in PyBullet
    assert m["max_abs_fx_N"] < 0.15 * 2.5 * MG
    assert m["t_torso_upright_s"] is not None and m["t_torso_upright_s"] < 6.5  # the paper: after 6.0 s
    assert 40.0 < m["max_abs_torso_deg"] < 85.0  # the paper: 78 degrees at 0.5 s
    assert 0.3 < m["t_max_torso_s"] < 0.8


@pytest.mark.parametrize("engine", ENGINES)
def test_trapezoid_friction_estimate_absorbs_the_slope(reproduced, engine: str) -> None:
    """Eq. (14): on a slope, mu* = -F_x / F_y settles at tan(atan mu +- slope)."""
    _, results = reproduced
    m = results["trapezoid"][engine]
    up = math.tan(math.atan(0.15) + math.radians(10.0))
    down = math.tan(math.atan(0.15) - math.radians(10.0))
    assert m["mu_est_uphill"] == pytest.approx(up, abs=0.005)  # the paper: 0.338
    assert m["mu_est_downhill"] == pytest.approx(down, abs=0.005)  # the paper: -0.025
    # the paper's slope changes: 0.23, 0.75, 1.73, 2.97 s
    np.testing.assert_allclose(m["slope_change_times_s"], [0.23, 0.75, 1.73, 2.97], atol=0.15)


@pytest.mark.parametrize("engine", ENGINES)
def test_trapezoid_crossed_without_a_fall_then_stands(reproduced, engine: str) -> None:
    out, results = reproduced
    m = results["trapezoid"][engine]
    assert not m["fell"] and m["duration_s"] == pytest.approx(10.0) and m["qp_failures"] == 0
    assert m["max_abs_torso_deg"] < 60.0  # the paper: within 60 degrees
    assert all(0.0 <= r < 0.25 for r in m["u_recovery_times_s"])  # the paper: 0.12-0.18 s
    assert m["fy_p1_N"] > 0.5 * MG * 0.95 and m["fy_p99_N"] < 2.5 * MG * 1.05  # [132, 659] N but impacts
    assert 0.0 < m["airborne_s"] < 0.3  # brief flights over the convex kinks, the landing law (docs/controller.md)
    assert abs(m["final_torso_deg"]) < 2.0
    cols, _ = read_log(out / "trapezoid" / engine / "log.npz")
    mode = cols["mode"]
    i = int(np.argmax(mode == "standing"))
    assert i > 0 and np.all(mode[i:] == "standing") and cols["t_s"][i] > 3.0
    # sliding -> stopping -> standing, once each: the stop prediction does not chatter (docs/controller.md)
    assert [s["to"] for s in m["mode_switches"]] == ["stopping", "standing"]
    assert np.all(cols["in_contact"][i:])  # standing, balanced, to the end


@pytest.mark.parametrize("engine", DETERMINISTIC)
def test_same_scenario_and_seed_give_the_same_log(tmp_path, engine: str) -> None:
    scenario = load_scenario("trapezoid", overrides={"release.perturbation": 0.01, "scenario.seed": 3})
    a = simulate(scenario, engine, tmp_path / "a", duration=0.6)
    b = simulate(scenario, engine, tmp_path / "b", duration=0.6)
    assert a["log_sha256"] == b["log_sha256"]
    other = load_scenario("trapezoid", overrides={"release.perturbation": 0.01, "scenario.seed": 4})
    c = simulate(other, engine, tmp_path / "c", duration=0.6)
    assert c["log_sha256"] != a["log_sha256"]
    ca, _ = read_log(tmp_path / "a" / "log.npz")
    cb, _ = read_log(tmp_path / "b" / "log.npz")
    for k in ca:
        np.testing.assert_array_equal(ca[k], cb[k])


@pytest.mark.parametrize("engine", DETERMINISTIC)
def test_same_log_in_separate_processes(tmp_path, engine: str) -> None:
    """Two processes (fresh solver workspaces, fresh memory layout) write the same log, bit for bit."""
    import subprocess
    import sys

    digests = []
    for k in range(2):
        out = tmp_path / str(k)
        cmd = [
            sys.executable,
            "-m",
            "biped_slide.cli",
            "simulate",
            "trapezoid",
            "--engine",
            engine,
            "--duration",
            "3",
            "--out",
            str(out),
        ]
        subprocess.run(cmd, check=True, capture_output=True)
        digests.append(json.loads((out / "metrics.json").read_text())["log_sha256"])
    assert digests[0] == digests[1]
