"""Scenarios as data, terrain geometry, the contact force on every ground shape, and the CLI's errors."""

from __future__ import annotations

import math

import numpy as np
import pytest

from biped_slide.cli import main
from biped_slide.model import BipedModel
from biped_slide.scenario import ScenarioError, load_scenario, parse_assignment, scenario_names
from biped_slide.sim.terrain import Friction, Terrain, TerrainError


def test_shipped_scenarios_load_with_the_papers_values() -> None:
    assert scenario_names() == ["sine-friction", "stand-recovery", "trapezoid"]
    trap = load_scenario("trapezoid")
    assert trap["release.speed"] == 5.0 and trap["friction.mean"] == 0.15 and trap["terrain.slope_deg"] == 10.0
    assert trap["terrain.uphill"] == trap["terrain.top"] == trap["terrain.downhill"] == 2.0
    sine = load_scenario("sine-friction")
    f = sine.friction()
    assert f(0.5) == pytest.approx(0.25) and f(1.5) == pytest.approx(0.05)  # 0.15 + 0.1 sin(2 pi s / 2)
    stand = load_scenario("stand-recovery")
    assert stand["release.speed"] == 0.0 and stand["release.com_offset"] == 0.02
    assert stand["scenario.initial_mode"] == "standing"


def test_overrides_are_typed_and_checked() -> None:
    s = load_scenario("trapezoid", overrides={"release.speed": 4, "sliding.epsilon": 0.03})
    assert s["release.speed"] == 4.0 and isinstance(s["release.speed"], float)
    assert s.controller_config().sliding.epsilon == 0.03
    assert parse_assignment("terrain.kind=flat") == ("terrain.kind", "flat")
    assert parse_assignment("release.speed = 3.5") == ("release.speed", 3.5)
    cases = {
        "release.sped": "unknown scenario key 'release.sped'",
        "release.speed": "must be >= 0",
        "terrain.kind": "must be one of",
        "scenario.seed": "must be a int",
        "sliding.epsilon": "sliding.epsilon",
    }
    values = {
        "release.sped": 1.0,
        "release.speed": -1.0,
        "terrain.kind": "hill",
        "scenario.seed": 1.5,
        "sliding.epsilon": -2.0,
    }
    for key, message in cases.items():
        with pytest.raises(ScenarioError, match=message.replace("(", r"\(")):
            load_scenario("trapezoid", overrides={key: values[key]})
    with pytest.raises(ScenarioError, match="unknown scenario 'hill'"):
        load_scenario("hill")
    with pytest.raises(ScenarioError, match="KEY=VALUE"):
        parse_assignment("speed")


def test_user_config_file_overrides_tables(tmp_path) -> None:
    cfg = tmp_path / "mine.toml"
    cfg.write_text("[release]\nspeed = 3.0\n[controller.friction]\ntime_constant = 0.01\n")
    s = load_scenario("sine-friction", config=cfg)
    assert s["release.speed"] == 3.0
    assert s.controller_config().friction.time_constant == 0.01
    bad = tmp_path / "bad.toml"
    bad.write_text("[release\n")
    with pytest.raises(ScenarioError, match="not valid TOML"):
        load_scenario("sine-friction", config=bad)


def test_trapezoid_geometry() -> None:
    t = Terrain.trapezoid(1.1, 2.0, 2.0, 2.0, 30.0, 10.0)
    a = math.radians(10.0)
    top = 2.0 * math.sin(a)
    assert t.height(0.5) == 0.0
    assert t.height(1.1 + 2.0 * math.cos(a)) == pytest.approx(top)
    assert t.height(1.1 + 2.0 * math.cos(a) + 1.0) == pytest.approx(top)
    assert t.height(1.1 + 4.0 * math.cos(a) + 2.0) == pytest.approx(0.0, abs=1e-12)
    # lengths along the slope: the ground coordinate grows by 2 m over each slope
    assert t.arc_length(1.1 + 2.0 * math.cos(a)) - t.arc_length(1.1) == pytest.approx(2.0)
    assert len(t.kinks_x) == 4
    # nearest ground point: on a face, the face normal; over a convex kink, the radial direction
    g = t.closest(np.array([2.0, t.height(2.0) + 0.05]))
    np.testing.assert_allclose(g.normal, [-math.sin(a), math.cos(a)], atol=1e-12)
    kink = np.array([1.1 + 2.0 * math.cos(a), top])
    bisector = np.array([-math.sin(a / 2), math.cos(a / 2)])
    g = t.closest(kink + 0.02 * bisector)
    assert g.at_vertex and g.distance == pytest.approx(0.02)
    np.testing.assert_allclose(g.normal, bisector, atol=1e-12)
    assert t.closest(np.array([0.5, -0.01])).distance == pytest.approx(-0.01)
    with pytest.raises(TerrainError, match="slope_deg"):
        Terrain.trapezoid(1.0, 2.0, 2.0, 2.0, 1.0, 95.0)
    with pytest.raises(TerrainError, match="amplitude"):
        Friction(0.1, 0.2)


@pytest.mark.parametrize("ground", ["plane", "boxes"])
def test_pybullet_contact_force_sign_on_each_ground_shape(model: BipedModel, ground: str) -> None:
    """Bullet's friction sign differs between a plane and a box: the sensed F_x must be -mu F_y on both."""
    from biped_slide.controller import BalanceController
    from biped_slide.sim import balanced_posture, release_state
    from biped_slide.sim.pybullet_world import PyBulletWorld
    from biped_slide.sim.runner import run_closed_loop

    terrain = Terrain.flat() if ground == "plane" else Terrain(np.array([[-20.0, 0.0], [0.0, 0.0], [40.0, 1e-12]]))
    world = PyBulletWorld(model, 0.15, terrain=terrain)
    posture = balanced_posture(model, 0.0, 0.0, mu=0.15)
    world.reset(*release_state(model, posture, 5.0))
    ctrl = BalanceController(model)
    ctrl.reset(mu=0.15)
    try:
        log = run_closed_loop(ctrl, world, 0.5)
    finally:
        world.close()
    F = np.array(log.force[100:])
    np.testing.assert_allclose(F[:, 0] / F[:, 1], -0.15, atol=1e-3)
    assert log.fall_reason is None


def test_cli_errors_are_one_line_with_status_2(capsys, tmp_path) -> None:
    for argv in (
        ["simulate", "hill"],
        ["simulate", "trapezoid", "--set", "release.sped=1"],
        ["simulate", "trapezoid", "--set", "speed"],
        ["simulate", "trapezoid", "--set", "terrain.slope_deg=abc"],
        ["simulate", "trapezoid", "--config", str(tmp_path / "missing.toml")],
    ):
        assert main(argv) == 2
        err = capsys.readouterr().err.strip()
        assert err.count("\n") == 0 and "error" in err and "Traceback" not in err


def test_cli_engine_choice_is_checked(capsys) -> None:
    with pytest.raises(SystemExit) as exc:
        main(["simulate", "trapezoid", "--engine", "bullet"])
    assert exc.value.code == 2
    err = capsys.readouterr().err
    assert "bullet" in err and all(engine in err for engine in ("pybullet", "reference", "mujoco"))


def test_cli_simulate_writes_log_metrics_figures_and_video(tmp_path, capsys) -> None:
    out = tmp_path / "run"
    argv = [
        "simulate",
        "stand-recovery",
        "--engine",
        "pybullet",
        "--out",
        str(out),
        "--duration",
        "0.3",
        "--video",
        "--set",
        "release.com_offset=0.01",
    ]
    assert main(argv) == 0
    assert "no fall" in capsys.readouterr().out
    for name in ("log.npz", "log.csv", "metrics.json", "scenario.json", "video.gif", "friction.png", "fx.png"):
        assert (out / name).stat().st_size > 0, name
    import json

    meta = json.loads((out / "scenario.json").read_text())
    assert meta["scenario"]["release"]["com_offset"] == 0.01
    rows = (out / "log.csv").read_text().splitlines()
    assert len(rows) == 1 + 300
    from PIL import Image

    with Image.open(out / "video.gif") as gif:
        assert gif.n_frames == 8  # 0.3 s at 25 frames per second


@pytest.mark.slow
@pytest.mark.parametrize("engine", ["reference", "pybullet", "mujoco"])
def test_coulomb_friction_along_the_slope(tmp_path, engine: str) -> None:
    """On the uphill, the force is Coulomb in the slope's frame (F_t = -mu F_n) and the foot moves along the slope."""
    from biped_slide.analysis.log import log_columns
    from biped_slide.scenario import run_scenario

    run = run_scenario(load_scenario("trapezoid"), engine, duration=0.6, workdir=tmp_path)
    cols = log_columns(run.log, run.scenario, run.model)
    on_slope = (cols["ground_angle_deg"] > 9.99) & (cols["t_s"] > 0.3) & cols["in_contact"]
    assert np.sum(on_slope) > 200
    a = np.radians(cols["ground_angle_deg"][on_slope])
    fx, fy = cols["fx_N"][on_slope], cols["fy_N"][on_slope]
    f_n = -np.sin(a) * fx + np.cos(a) * fy
    f_t = np.cos(a) * fx + np.sin(a) * fy
    np.testing.assert_allclose(f_t / f_n, -0.15, atol=2e-3)
    # the foot centre's velocity is along the slope
    q = np.array(run.log.q)[on_slope]
    v = np.array(run.log.v)[on_slope]
    J = np.array([run.model.contact_point_jacobian(qk) for qk in q])
    vel = np.einsum("kij,kj->ki", J, v)
    np.testing.assert_allclose(np.degrees(np.arctan2(vel[:, 1], vel[:, 0])), 10.0, atol=0.5)


def test_terrain_queries_are_the_piecewise_linear_profile() -> None:
    """height, slope_angle and arc_length against NumPy's interpolation of the vertices, beyond the ends too."""
    terrain = Terrain.trapezoid(1.0, 2.0, 0.5, 1.5, 3.0, 11.0)
    v = terrain.vertices
    x = np.concatenate([np.linspace(v[0, 0] - 5.0, v[-1, 0] + 5.0, 2001), v[:, 0]])
    inside = (x >= v[0, 0]) & (x <= v[-1, 0])
    np.testing.assert_allclose([terrain.height(float(xi)) for xi in x[inside]], np.interp(x[inside], v[:, 0], v[:, 1]),
                               atol=1e-12)  # fmt: skip
    assert terrain.height(v[0, 0] - 1.0) == pytest.approx(v[0, 1] - terrain.slopes[0])  # the end slopes continue
    assert terrain.height(v[-1, 0] + 1.0) == pytest.approx(v[-1, 1] + terrain.slopes[-1])
    for xi in x:
        k = min(max(int(np.searchsorted(v[:, 0], xi, side="right")) - 1, 0), len(terrain.slopes) - 1)
        assert terrain.slope_angle(float(xi)) == math.atan(terrain.slopes[k])
    s = np.array([terrain.arc_length(float(xi)) for xi in np.sort(x)])
    assert terrain.arc_length(0.0) == 0.0 and np.all(np.diff(s) >= 0.0)
    ds = np.diff(s)[np.diff(np.sort(x)) > 0]
    dx = np.diff(np.sort(x))[np.diff(np.sort(x)) > 0]
    assert np.all(ds >= dx - 1e-12)  # an arc is never shorter than its chord's x
