"""Sweeps: the spec, the runs and their ids, the stop prediction, the outputs, resume, failures, local and Ray.

The stop prediction is checked against closed forms (flat ground, a slope
climbed and slid back down, a gentle descent), against an independent ODE
solution for a sinusoidal mu(s) and against a simulated run; the Wilson
interval against the root of its defining equation; a reproduced worst
case against its row's log digest; the Ray table against the local one.
"""

from __future__ import annotations

import csv
import dataclasses
import json
import math
import tomllib
from pathlib import Path

import numpy as np
import pytest

from biped_slide.analysis.prediction import mu_star_jump, predict_scenario_stop, predict_stop, stop_margin_deg
from biped_slide.cli import main
from biped_slide.scenario import load_scenario, parse_value
from biped_slide.sim.terrain import Friction, Terrain, TerrainError
from biped_slide.sweep.backends import BackendError, check_backend
from biped_slide.sweep.driver import run_sweep
from biped_slide.sweep.expand import RunTask, expand, run_id
from biped_slide.sweep.journal import Journal
from biped_slide.sweep.outputs import axis_cells, wilson_interval
from biped_slide.sweep.run import outcome, run_task, task_scenario, toml_value
from biped_slide.sweep.spec import SuccessRule, SweepSpecError, check_keys, load_spec, sweep_names

G = 9.81


# ---------------------------------------------------------------------------- terrain for the envelope
def test_trapezoid_with_a_negative_slope_is_a_valley_and_slope_zero_is_flat() -> None:
    a = math.radians(-8.0)
    t = Terrain.trapezoid(1.0, 2.0, 1.5, 2.0, 3.0, -8.0)
    bottom = 2.0 * math.sin(a)  # < 0
    xs = [0.0, 1.0, 1.0 + 2.0 * math.cos(a), 1.0 + 2.0 * math.cos(a) + 1.5, 1.0 + 4.0 * math.cos(a) + 1.5]
    assert t.kinks_x == pytest.approx(xs[1:])
    assert t.height(0.5) == 0.0 and t.height(xs[2]) == pytest.approx(bottom) and bottom < 0.0
    assert t.height(xs[2] + 0.7) == pytest.approx(bottom)  # the valley's flat floor
    assert t.height(xs[4] + 1.0) == pytest.approx(0.0, abs=1e-12)  # back at the level of the release
    assert t.slope_angle(1.5) == pytest.approx(a) and t.slope_angle(xs[3] + 0.5) == pytest.approx(-a)
    assert t.arc_length(xs[2]) == pytest.approx(3.0)  # 1 m flat + 2 m along the slope
    mirror = Terrain.trapezoid(1.0, 2.0, 1.5, 2.0, 3.0, 8.0)
    np.testing.assert_allclose(t.vertices[:, 1], -mirror.vertices[:, 1], atol=1e-15)
    flat = Terrain.trapezoid(1.0, 2.0, 1.5, 2.0, 3.0, 0.0)
    assert flat.is_flat and flat.kinks_x == [] and flat.height(3.0) == 0.0
    for bad in (60.0, -60.0, math.nan):
        with pytest.raises(TerrainError, match="slope_deg"):
            Terrain.trapezoid(1.0, 2.0, 1.5, 2.0, 3.0, bad)
    valley = load_scenario("trapezoid", overrides={"terrain.slope_deg": -10.0}).terrain()
    assert min(valley.vertices[:, 1]) < 0.0 and max(valley.vertices[:, 1]) == 0.0


# ---------------------------------------------------------------------------- the stop prediction
def test_prediction_on_flat_ground_is_v0_over_mu_g() -> None:
    for v0, mu in ((1.0, 0.15), (5.0, 0.05), (2.5, 0.25)):
        p = predict_stop(Terrain.flat(), Friction(mu), v0)
        assert p.t_stop_s == pytest.approx(v0 / (mu * G), rel=1e-12)
        assert p.s_stop_m == pytest.approx(v0**2 / (2 * mu * G), rel=1e-12)
        assert not p.slid_back and not p.capped
    assert predict_stop(Terrain.flat(), Friction(0.15), 0.0).t_stop_s == 0.0


def test_prediction_on_a_slope_too_steep_to_hold_slides_back() -> None:
    """Up a 13-degree slope with mu 0.1 < tan 13: up, stop, slide back down, then stop on the flat behind."""
    mu, alpha, v0 = 0.1, math.radians(13.0), 3.0
    terrain = Terrain.trapezoid(0.0, 50.0, 1.0, 50.0, 1.0, 13.0)  # the slope starts at the release point
    up = G * (math.sin(alpha) + mu * math.cos(alpha))
    t1, d = v0 / up, v0**2 / (2 * up)
    down = G * (math.sin(alpha) - mu * math.cos(alpha))
    t2 = math.sqrt(2 * d / down)
    v1 = down * t2
    t3 = v1 / (mu * G)
    p = predict_stop(terrain, Friction(mu), v0)
    assert p.slid_back and not p.capped
    assert p.t_stop_s == pytest.approx(t1 + t2 + t3, rel=1e-9)
    assert p.s_stop_m == pytest.approx(-(v1**2) / (2 * mu * G), rel=1e-9)
    held = predict_stop(terrain, Friction(0.3), v0)  # tan 13 deg = 0.23 < 0.3: it stays where it stops
    up = G * (math.sin(alpha) + 0.3 * math.cos(alpha))
    assert not held.slid_back and held.t_stop_s == pytest.approx(v0 / up, rel=1e-9)


def test_prediction_down_a_gentle_slope() -> None:
    """Down 5 degrees (a valley) with mu 0.15 > tan 5: a constant deceleration g (mu cos a - sin a)."""
    mu, alpha, v0 = 0.15, math.radians(5.0), 2.0
    p = predict_stop(Terrain.trapezoid(0.0, 100.0, 1.0, 100.0, 1.0, -5.0), Friction(mu), v0)
    a = G * (mu * math.cos(alpha) - math.sin(alpha))
    assert p.t_stop_s == pytest.approx(v0 / a, rel=1e-9)
    assert p.x_stop_m == pytest.approx(v0**2 / (2 * a) * math.cos(alpha), rel=1e-9)


def test_prediction_with_sinusoidal_friction_matches_an_ode_solver() -> None:
    from scipy.integrate import solve_ivp

    friction = Friction(0.15, 0.1, 2.0, 0.7)

    def rhs(_t, y):
        return [y[1], -G * friction(y[0])]

    def stopped(_t, y):
        return y[1]

    stopped.terminal, stopped.direction = True, -1
    sol = solve_ivp(rhs, (0.0, 30.0), [0.0, 5.0], events=stopped, rtol=1e-11, atol=1e-12)
    p = predict_stop(Terrain.flat(), friction, 5.0)
    assert p.t_stop_s == pytest.approx(sol.t_events[0][0], abs=1e-6)
    assert p.s_stop_m == pytest.approx(sol.y_events[0][0][0], abs=1e-6)


def test_prediction_without_friction_is_capped_and_bad_input_is_refused() -> None:
    p = predict_stop(Terrain.flat(), Friction(0.0), 2.0, cap_s=7.0)
    assert p.capped and p.t_stop_s == 7.0 and p.s_stop_m == pytest.approx(14.0)
    with pytest.raises(TerrainError, match="speed"):
        predict_stop(Terrain.flat(), Friction(0.1), -1.0)
    with pytest.raises(TerrainError, match="cap_s"):
        predict_stop(Terrain.flat(), Friction(0.1), 1.0, cap_s=0.0)


def test_the_jump_of_mu_star_at_the_first_slope_change() -> None:
    """Against Section 4.1's reported mu* (0.338 uphill, -0.025 downhill, from 0.15), and where no change is reached."""

    def jump(**overrides: float) -> float:
        s = load_scenario("trapezoid", overrides=overrides)
        return mu_star_jump(s.terrain(), s.friction(), predict_scenario_stop(s))

    assert jump() == pytest.approx(0.338 - 0.15, abs=0.005)  # the foot of the 10-degree uphill
    assert jump(**{"terrain.slope_deg": -10.0}) == pytest.approx(-0.025 - 0.15, abs=0.005)  # a valley's landing
    assert jump(**{"release.speed": 1.0}) == 0.0  # it stops 0.34 m into the 1.1 m run-in
    assert jump(**{"terrain.slope_deg": 0.0}) == 0.0
    # released on a 13-degree slope (mu 0.1 < tan 13): the first change ahead is its top, 2 m up
    terrain, friction = Terrain.trapezoid(0.0, 2.0, 1.0, 2.0, 1.0, 13.0), Friction(0.1)
    alpha = math.radians(13.0)
    slow = predict_stop(terrain, friction, 3.0)  # up 1.42 m, then back down: the top is never reached
    assert slow.slid_back and slow.s_max_m == pytest.approx(9.0 / (2 * G * (math.sin(alpha) + 0.1 * math.cos(alpha))))
    assert mu_star_jump(terrain, friction, slow) == 0.0
    fast = predict_stop(terrain, friction, 6.0)  # 5.7 m of climb if the slope went on: over the top
    assert fast.s_max_m > 2.0
    assert mu_star_jump(terrain, friction, fast) == pytest.approx(0.1 - math.tan(alpha + math.atan(0.1)), rel=1e-12)


def test_the_friction_angle_left_where_the_slide_stops() -> None:
    """atan(mu) - |alpha| at the predicted stop: all of atan(mu) on flat ground, a sliver on a slope that barely
    holds the robot, and flat ground's again when the slide goes back down a slope that cannot."""
    flat = predict_stop(Terrain.flat(), Friction(0.15), 2.0)
    assert stop_margin_deg(Terrain.flat(), Friction(0.15), flat) == pytest.approx(math.degrees(math.atan(0.15)))
    terrain = Terrain.trapezoid(1.0, 3.0, 1.0, 3.0, 1.0, 10.0)  # run-in, uphill, top, downhill, run-out
    holds = predict_stop(terrain, Friction(0.2), 3.0)  # tan 10 degrees = 0.176 < 0.2: it stops on the uphill
    assert not holds.slid_back and terrain.slope_angle(holds.x_stop_m) == pytest.approx(math.radians(10.0))
    assert stop_margin_deg(terrain, Friction(0.2), holds) == pytest.approx(math.degrees(math.atan(0.2)) - 10.0)
    back = predict_stop(terrain, Friction(0.1), 3.0)  # 0.1 < tan 10 degrees: back down onto the run-in
    assert back.slid_back and terrain.slope_angle(back.x_stop_m) == 0.0
    assert stop_margin_deg(terrain, Friction(0.1), back) == pytest.approx(math.degrees(math.atan(0.1)))
    wavy = Friction(0.15, 0.1, 2.0, 0.7)  # mu where it stops, not the mean
    p = predict_stop(Terrain.flat(), wavy, 5.0)
    assert stop_margin_deg(Terrain.flat(), wavy, p) == pytest.approx(math.degrees(math.atan(wavy(p.s_stop_m))))


def test_prediction_against_a_simulated_slide() -> None:
    """The robot sliding at 1 m/s on mu = 0.15 stops when its CoM, as a point mass, would: 1 / (0.15 g) = 0.68 s."""
    from biped_slide.analysis.log import log_columns
    from biped_slide.analysis.metrics import compute_metrics
    from biped_slide.scenario import run_scenario

    s = load_scenario("sine-friction", overrides={"release.speed": 1.0, "friction.amplitude": 0.0})
    p = predict_scenario_stop(s)
    assert p.t_stop_s == pytest.approx(1.0 / (0.15 * G))
    run = run_scenario(s, "pybullet", duration=p.t_stop_s + 0.15)
    metrics = compute_metrics(run.log, run.scenario, log_columns(run.log, run.scenario, run.model))
    assert metrics["stop_time_s"] == pytest.approx(p.t_stop_s, abs=0.05)


# ---------------------------------------------------------------------------- the spec
def _write(tmp: Path, text: str, name: str = "spec.toml") -> Path:
    path = tmp / name
    path.write_text(text)
    return path


TINY = """
[sweep]
name = "tiny"
scenarios = ["stand-recovery"]
engines = ["pybullet"]

[duration]
settle_s = 0.2

[grid]
release.com_offset = [0.0, 0.02]
friction.amplitude = [0.0, 0.5]   # 0.5 exceeds the mean 0.15: that run raises

[[heatmap]]
x = "release.com_offset"
y = "friction.amplitude"
"""


def test_shipped_specs_load_and_the_envelope_covers_what_it_must() -> None:
    assert {"envelope", "quick"} <= set(sweep_names())
    quick = load_spec("quick")
    assert quick.samples >= 1 and quick.engines == ["pybullet", "reference"]
    env = load_spec("envelope", validate=False)
    assert env.engines == ["pybullet", "reference"] and env.fixed == {"faults.push_duration": 0.1}
    assert env.duration.settle_s == 4.0 and env.success == SuccessRule("standing", 5.0)
    # The fault keys come from another part of the project: until the scenarios have them, they are
    # left out of the checks against the scenarios (the drawn ones need no check to be expanded).
    env.fixed = {}
    tasks = expand(env)
    for engine in env.engines:
        assert sum(t.engine == engine for t in tasks) >= 500
    values = {k: [t.overrides[k] for t in tasks] for k in tasks[0].overrides}
    assert min(values["friction.mean"]) < 0.06 and max(values["friction.mean"]) > 0.24
    assert max(values["friction.amplitude"]) > 0.07
    assert all(t.overrides["friction.amplitude"] <= t.overrides["friction.mean"] for t in tasks)
    slopes = values["terrain.slope_deg"]
    assert min(slopes) < -12.0 and max(slopes) > 12.0 and slopes.count(0.0) > 50  # downhill, uphill first, flat
    assert min(values["release.speed"]) < 0.2 and max(values["release.speed"]) > 5.8
    assert max(values["release.perturbation"]) > 0.028
    assert max(values["faults.force_noise_rel"]) > 0.045 and set(values["faults.force_delay_ticks"]) == {0, 1, 2}
    assert max(abs(f) for f in values["faults.push_force"]) > 9.0
    env.random = {k: v for k, v in env.random.items() if not k.startswith("faults.")}
    check_keys(env)  # every other key checks against the scenario today


def test_the_envelope_below_6_degrees_is_the_envelope_on_gentler_slopes_with_samples_of_its_own() -> None:
    env, held = load_spec("envelope", validate=False), load_spec("envelope-held", validate=False)
    assert held.name == "envelope-held" and held.seed != env.seed
    for field in ("scenarios", "engines", "samples", "constraints", "fixed", "grid", "duration", "success", "heatmaps"):
        assert getattr(held, field) == getattr(env, field), field
    assert {k: v for k, v in held.random.items() if k != "terrain.slope_deg"} == {
        k: v for k, v in env.random.items() if k != "terrain.slope_deg"
    }
    tasks = expand(held)
    slopes = [t.overrides["terrain.slope_deg"] for t in tasks]
    assert max(map(abs, slopes)) <= 6.0 and min(slopes) < -5.8 and max(slopes) > 5.8 and slopes.count(0.0) > 50
    ids = {t.run_id for t in expand(env)}
    assert not ids & {t.run_id for t in tasks}  # none of its runs is one of the envelope's


@pytest.mark.parametrize(
    ("text", "match"),
    [
        ('[sweep]\nscenarios=["trapezoid"]\n[grid]\nrelease.sped=[1.0]\n', "'release.sped'"),
        ('[sweep]\nscenarios=["trapezoid"]\n[grid]\nsliding.epsilonn=[0.1]\n', "'sliding.epsilonn'"),
        ('[sweep]\nscenarios=["nowhere"]\n', "unknown scenario 'nowhere'"),
        ('[sweep]\nscenarios=["trapezoid"]\nengines=["bullet"]\n', "engines"),
        ('[sweep]\nscenarios=["trapezoid"]\n[grids]\n', r"\['grids'\]"),
        ('[sweep]\nscenarios=["trapezoid"]\nsamples=2\n[random]\nrelease.speed={gauss=[1,2]}\n', "exactly one of"),
        ('[sweep]\nscenarios=["trapezoid"]\nsamples=2\n[random]\nrelease.speed={uniform=[2,1]}\n', "lo <= hi"),
        ('[sweep]\nscenarios=["trapezoid"]\nsamples=2\n[random]\nterrain.kind={choice=["flat"],weights=[1,2]}\n',
         "weights"),
        ('[sweep]\nscenarios=["trapezoid"]\n[random]\nrelease.speed={uniform=[1,2]}\n', "samples >= 1"),
        ('[sweep]\nscenarios=["trapezoid"]\n[grid]\nterrain.kind=["flat", 1.0]\n', "mixes values"),
        ('[sweep]\nscenarios=["trapezoid"]\n[grid]\nterrain.kind=["hill"]\n', "terrain.kind"),
        ('[sweep]\nscenarios=["trapezoid"]\n[grid]\nscenario.duration=[1.0]\n', "scenario.duration"),
        ('[sweep]\nscenarios=["trapezoid"]\nconstraints=["release.speed ~ 1"]\n', "cannot read constraint"),
        ('[sweep]\nscenarios=["trapezoid"]\nconstraints=["release.speedy < 1"]\n', "unknown key 'release.speedy'"),
        ('[sweep]\nscenarios=["trapezoid"]\n[grid]\nrelease.speed=[1.0]\n[[heatmap]]\nx="release.speed"\ny="a.b"\n',
         "'a.b' is not a swept key"),
        ('[sweep]\nscenarios=["trapezoid"]\n[grid]\nrelease.speed={linspace=[0,1,0]}\n', "count"),
        ("[sweep\n", "not valid TOML"),
    ],
)  # fmt: skip
def test_bad_specs_are_refused_naming_what_is_wrong(tmp_path: Path, text: str, match: str) -> None:
    with pytest.raises(SweepSpecError, match=match):
        load_spec(_write(tmp_path, text))


def test_the_cli_refuses_bad_input_in_one_line(tmp_path: Path, capsys, monkeypatch) -> None:
    bad = _write(tmp_path, '[sweep]\nscenarios=["trapezoid"]\n[grid]\nrelease.sped=[1.0]\n')
    assert main(["sweep", str(bad), "--out", str(tmp_path / "o")]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "'release.sped'" in err
    assert main(["sweep", "no-such-sweep", "--out", str(tmp_path / "o")]) == 2
    assert "unknown sweep 'no-such-sweep'" in capsys.readouterr().err
    blocker = tmp_path / "file"
    blocker.write_text("")
    assert main(["sweep", "quick", "--out", str(blocker)]) == 2
    assert "not a directory" in capsys.readouterr().err
    with pytest.raises(SystemExit) as exc:
        main(["sweep", "quick", "--out", str(tmp_path / "o"), "--backend", "dask"])
    assert exc.value.code == 2 and "invalid choice: 'dask'" in capsys.readouterr().err
    monkeypatch.setitem(__import__("sys").modules, "ray", None)  # Ray not installed
    assert main(["sweep", "quick", "--out", str(tmp_path / "o"), "--backend", "ray"]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "pip install 'biped_slide[ray]'" in err
    with pytest.raises(BackendError, match="goes with --backend ray"):
        check_backend("local", "ray://somewhere:10001")


# ---------------------------------------------------------------------------- expansion
MONTE_CARLO = """
[sweep]
scenarios = ["sine-friction", { scenario = "trapezoid", set = { release.speed = 3.0 } }]
engines = ["reference", "pybullet"]
seed = 7
samples = 5
constraints = ["friction.amplitude <= friction.mean"]

[set]
release.perturbation = 0.001

[grid]
terrain.slope_deg = [5, 10]          # integers for a float key: the same runs as 5.0, 10.0

[random]
friction.mean = { uniform = [0.05, 0.25] }
friction.amplitude = { choice = [0.0, { uniform = [0.0, 0.08] }], weights = [1, 3] }
scenario.seed = { integer = [0, 99] }
"""


def test_expansion_is_deterministic_and_stable(tmp_path: Path) -> None:
    spec = load_spec(_write(tmp_path, MONTE_CARLO))
    tasks = expand(spec)
    assert len(tasks) == 2 * 2 * 5 * 2 and len({t.run_id for t in tasks}) == len(tasks)
    assert [t.run_id for t in expand(load_spec(_write(tmp_path, MONTE_CARLO)))] == [t.run_id for t in tasks]
    # keys in another order, floats for the integers: the same runs
    reordered = MONTE_CARLO.replace("terrain.slope_deg = [5, 10]", "terrain.slope_deg = [5.0, 10.0]")
    head, random = reordered.split("[random]")
    random_lines = random.strip().splitlines()
    reordered = head + "[random]\n" + "\n".join(reversed(random_lines)) + "\n"
    assert {t.run_id for t in expand(load_spec(_write(tmp_path, reordered, "b.toml")))} == {t.run_id for t in tasks}
    # fewer samples are a subset; another seed, other runs
    assert {t.run_id for t in expand(spec, samples=2)} < {t.run_id for t in tasks}
    other = load_spec(_write(tmp_path, MONTE_CARLO.replace("seed = 7", "seed = 8"), "c.toml"))
    assert not {t.run_id for t in expand(other)} & {t.run_id for t in tasks}
    for t in tasks:
        assert t.overrides["friction.amplitude"] <= t.overrides["friction.mean"]
        assert isinstance(t.overrides["terrain.slope_deg"], float) and t.overrides["release.perturbation"] == 0.001
        assert t.run_id == run_id(t.scenario, t.engine, t.overrides, t.duration)
    trap = [t for t in tasks if t.scenario == "trapezoid"]
    assert all(t.overrides["release.speed"] == 3.0 for t in trap)
    assert all("release.speed" not in t.overrides for t in tasks if t.scenario == "sine-friction")
    # both engines run the same parameter sets
    by_engine = {e: sorted(json.dumps([t.scenario, t.overrides], sort_keys=True) for t in tasks if t.engine == e)
                 for e in spec.engines}  # fmt: skip
    assert by_engine["reference"] == by_engine["pybullet"]
    amplitudes = [t.overrides["friction.amplitude"] for t in tasks]
    assert 0.0 in amplitudes and any(a > 0.0 for a in amplitudes)


def test_distributions_draw_what_they_say(tmp_path: Path) -> None:
    text = """
[sweep]
scenarios = ["trapezoid"]
engines = ["reference"]
samples = 2000
[random]
release.speed = { normal = [3.0, 0.5], clip = [2.0, 4.0] }
friction.mean = { loguniform = [0.01, 1.0] }
scenario.seed = { integer = [1, 3] }
terrain.kind = { choice = ["flat", "trapezoid"], weights = [3, 1] }
"""
    tasks = expand(load_spec(_write(tmp_path, text)))
    speed = np.array([t.overrides["release.speed"] for t in tasks])
    mean = np.array([t.overrides["friction.mean"] for t in tasks])
    assert speed.min() >= 2.0 and speed.max() <= 4.0 and abs(np.median(speed) - 3.0) < 0.05
    assert abs(np.mean(np.log10(mean)) + 1.0) < 0.05  # uniform in log between 10^-2 and 10^0
    assert {t.overrides["scenario.seed"] for t in tasks} == {1, 2, 3}
    flat = np.mean([t.overrides["terrain.kind"] == "flat" for t in tasks])
    assert abs(flat - 0.75) < 0.03


def test_axis_cells_bin_continuous_values_and_keep_categories() -> None:
    labels, cells = axis_cells([0.0, 0.5, 1.0, 0.26, None], 2)
    assert labels == ["0 to 0.5", "0.5 to 1"] and cells == [0, 1, 1, 0, None]
    labels, cells = axis_cells(["flat", "trapezoid", "flat"], 6)
    assert labels == ["flat", "trapezoid"] and cells == [0, 1, 0]
    labels, cells = axis_cells([0.1, 0.2, 0.1], 6)
    assert labels == ["0.1", "0.2"] and cells == [0, 1, 0]


# ---------------------------------------------------------------------------- pieces of the outputs
def test_toml_values_read_back_exactly() -> None:
    for value in (0.1, 1 / 3, 1e-05, -2.5e-300, 123456789.0, 0.0, 3, -7, True, False, "flat", 'a "quoted" \\ name',
                  [0.1, 2], math.inf):  # fmt: skip
        assert parse_value(toml_value(value)) == value
    assert tomllib.loads("v = " + toml_value({"knee": -1.4, "hip": 0.1}))["v"] == {"knee": -1.4, "hip": 0.1}


def test_wilson_interval() -> None:
    from scipy.optimize import brentq

    for k, n in ((8, 10), (0, 12), (12, 12), (37, 520), (1, 1)):
        lo, hi = wilson_interval(k, n)
        p_hat = k / n

        def f(p, p_hat=p_hat, n=n):
            return (p_hat - p) ** 2 - 1.959963984540054**2 * p * (1 - p) / n

        expect_lo = 0.0 if k == 0 else brentq(f, 1e-15, p_hat - 1e-12)
        expect_hi = 1.0 if k == n else brentq(f, p_hat + 1e-12, 1 - 1e-15)
        assert lo == pytest.approx(expect_lo, abs=1e-9)
        assert hi == pytest.approx(expect_hi, abs=1e-9)
    assert wilson_interval(8, 10) == pytest.approx((0.4902, 0.9433), abs=1e-4)
    assert wilson_interval(0, 0) is None


def test_the_success_rule() -> None:
    rule = SuccessRule()
    good = {"fell": False, "final_mode": "standing", "final_torso_deg": -4.9, "error": None}
    assert outcome(good, rule) == (True, "")
    assert outcome({**good, "final_torso_deg": 5.1}, rule) == (False, "torso beyond 5 deg at the end")
    assert outcome({**good, "final_mode": "sliding"}, rule) == (False, "ended sliding, not standing")
    assert outcome({**good, "fell": True, "fall_reason": "torso beyond 90 degrees"}, rule) == (
        False, "fell: torso beyond 90 degrees")  # fmt: skip
    assert outcome({"error": "TerrainError: bad"}, rule) == (False, "exception: TerrainError")
    assert outcome({**good, "final_torso_deg": 7.0}, SuccessRule(max_final_torso_deg=8.0))[0]


def test_the_journal_drops_a_line_cut_short(tmp_path: Path) -> None:
    journal = Journal(tmp_path)
    journal.append({"run_id": "a", "row": {"x": 0.1}})
    journal.append({"run_id": "b", "row": {"x": 1 / 3}})
    journal.close()
    with open(journal.path, "a") as fh:
        fh.write('{"run_id": "c", "row": {"x"')  # killed mid-line
    assert sorted(journal.read()) == ["a", "b"] and journal.read()["b"]["row"]["x"] == 1 / 3
    journal.open()
    journal.append({"run_id": "d", "row": {}})
    journal.close()
    assert sorted(journal.read()) == ["a", "b", "d"]


def test_the_progress_bar_counts_runs_and_estimates_the_time_left() -> None:
    import io
    import time

    from biped_slide.sweep.driver import SweepProgress

    stream = io.StringIO()  # not a terminal: a line at every 5 %
    bar = SweepProgress(40, done=10, label="sweep t", stream=stream)
    assert bar.eta_s() is None and "ETA ?" in bar.line()
    time.sleep(0.05)
    for k in range(10):
        bar.update(succeeded=k % 2 == 0)
    eta = bar.eta_s()
    assert eta == pytest.approx(2.0 * (time.perf_counter() - bar._start), rel=0.2)  # 20 left after 10 in this session
    lines = stream.getvalue().splitlines()
    assert [line.split("runs")[1].split("%")[0].strip() for line in lines] == ["27", "30", "35", "40", "45", "50"]
    assert lines[-1].startswith("sweep t [") and "20/40 runs  50% 5 failed" in lines[-1]
    assert "ETA 0:00" in lines[-1]


def test_a_run_that_raises_is_a_failure_row_with_its_traceback() -> None:
    task = RunTask("0" * 16, "stand-recovery", "pybullet", {"friction.amplitude": 0.5}, {"predicted": True,
                   "settle_s": 0.2, "cap_s": 30.0})  # fmt: skip
    result = run_task(task)
    row = result["row"]
    assert row["error"].startswith("TerrainError: friction amplitude 0.5 exceeds the mean")
    assert row["traceback"].startswith("Traceback") and "terrain.py" in row["traceback"]
    assert row["friction.amplitude"] == 0.5 and row["command"].startswith("biped-slide simulate stand-recovery")
    assert outcome(row, SuccessRule()) == (False, "exception: TerrainError")


# ---------------------------------------------------------------------------- a sweep, interrupted and resumed
class _Interrupt:
    """Stops a sweep like Ctrl-C after ``n`` results."""

    def __init__(self, n: int) -> None:
        self.n, self.seen = n, 0

    def __call__(self, _result: dict) -> None:
        self.seen += 1
        if self.seen >= self.n:
            raise KeyboardInterrupt


@pytest.fixture(scope="module")
def tiny(tmp_path_factory) -> dict:
    """The tiny spec on 2 local workers: interrupted after one run, then resumed to the end."""
    folder = tmp_path_factory.mktemp("tiny")
    spec = load_spec(_write(folder, TINY))
    out = folder / "out"
    with pytest.raises(KeyboardInterrupt):
        run_sweep(spec, out, workers=2, progress=False, on_result=_Interrupt(1))
    first = Journal(out).read()
    result = run_sweep(spec, out, workers=2, progress=False)
    return {"spec": spec, "out": out, "first": first, "result": result}


def _csv_rows(path: Path) -> list[dict[str, str]]:
    with open(path, newline="") as fh:
        return list(csv.DictReader(fh))


def test_an_interrupted_sweep_resumes_where_it_stopped(tiny) -> None:
    result = tiny["result"]
    assert len(tiny["first"]) == 1
    assert result.total == 4 and result.resumed == 1 and result.ran == 3
    rows = _csv_rows(tiny["out"] / "runs.csv")
    ids = [r["run_id"] for r in rows]
    assert ids == sorted(ids) and len(set(ids)) == 4
    (done_id, done), = tiny["first"].items()  # fmt: skip
    assert Journal(tiny["out"]).read()[done_id] == done  # the first session's run was not run again


def test_the_runs_that_raise_are_reported_and_the_sweep_finishes(tiny) -> None:
    rows = _csv_rows(tiny["out"] / "runs.csv")
    raised = [r for r in rows if r["error"]]
    assert len(raised) == 2 and all(r["friction.amplitude"] == "0.5" for r in raised)
    assert all("TerrainError" in r["error"] and r["traceback"].startswith("Traceback") for r in raised)
    assert all(r["success"] == "false" and r["cause"] == "exception: TerrainError" for r in raised)
    ran = [r for r in rows if not r["error"]]
    assert len(ran) == 2 and all(len(r["log_sha256"]) == 64 for r in ran)
    summary = json.loads((tiny["out"] / "summary.json").read_text())
    assert summary["causes"]["exception: TerrainError"] == {"pybullet": 2}


def test_the_tables_hold_every_parameter_and_metric_in_parquet_and_csv(tiny) -> None:
    import pyarrow.parquet as pq

    rows = _csv_rows(tiny["out"] / "runs.csv")
    table = pq.read_table(tiny["out"] / "runs.parquet")
    assert table.column_names == list(rows[0])
    for name in ("release.com_offset", "friction.amplitude", "scenario.duration", "terrain.kind", "max_abs_torso_deg",
                 "fy_max_N", "qp_failures", "predicted_stop_s", "mu_star_jump", "stop_margin_deg", "log_sha256",
                 "command", "traceback"):  # fmt: skip
        assert name in table.column_names, name
    data = table.to_pylist()
    for r, p in zip(rows, data, strict=True):
        assert r["run_id"] == p["run_id"] and r["log_sha256"] == (p["log_sha256"] or "")
        if p["final_torso_deg"] is not None:
            assert float(r["final_torso_deg"]) == p["final_torso_deg"]  # exact: floats written by repr
    assert table.schema.field("success").type == "bool" and table.schema.field("qp_failures").type == "int64"
    assert table.column_names[3:5] == ["tick_backend", "loop"]  # what ran, beside the engine
    for r in rows:  # a run that raised before its loop has neither
        assert (r["tick_backend"] in ("c", "python") and r["loop"] in ("c", "python")) != bool(r["error"])
    timings = _csv_rows(tiny["out"] / "timings.csv")
    assert [t["run_id"] for t in timings] == [r["run_id"] for r in rows]
    assert all(float(t["wall_time_s"]) > 0 for t, r in zip(timings, rows, strict=True) if not r["error"])


def test_the_summary_holds_the_interval_causes_worst_cases_and_maps(tiny) -> None:
    from PIL import Image

    out = tiny["out"]
    rows = _csv_rows(out / "runs.csv")
    summary = json.loads((out / "summary.json").read_text())
    k = sum(r["success"] == "true" for r in rows)
    lo, hi = wilson_interval(k, len(rows))
    assert summary["success"]["all"]["succeeded"] == k and summary["success"]["all"]["ci95"] == [lo, hi]
    text = (out / "summary.md").read_text()
    assert f"{100 * lo:.1f} % to {100 * hi:.1f} %" in text and "exception: TerrainError" in text
    worst = summary["worst"]
    assert [w["cause"] for w in worst[:2]] == ["exception: TerrainError"] * 2
    for w in worst:
        assert w["command"] in text
    (cells,) = summary["heatmaps"]
    assert sum(n for row in cells["succeeded_runs"]["pybullet"] for _, n in row) == 4
    assert sum(ok for row in cells["succeeded_runs"]["pybullet"] for ok, _ in row) == k
    with Image.open(out / cells["file"]) as im:
        assert im.size[0] > 100 and im.size[1] > 100
    ran = [r for r in rows if not r["error"]]
    assert sum(summary["ran_with"]["pybullet"].values()) == len(ran) == 2
    assert "Runs per tick backend and loop: pybullet: " in text


@pytest.mark.parametrize("folder", ["envelope", "envelope-held"])
def test_the_committed_summaries_still_read(folder: str) -> None:
    """docs/<folder>/summary.json gives its summary.md again (a summary without ``ran_with`` too)."""
    from biped_slide.sweep.outputs import summary_markdown

    docs = Path(__file__).resolve().parents[1] / "docs" / folder
    summary = json.loads((docs / "summary.json").read_text())
    assert summary_markdown(summary) == (docs / "summary.md").read_text()


def _worst_run(tiny) -> tuple[list[str], dict[str, str]]:
    import shlex

    rows = {r["run_id"]: r for r in _csv_rows(tiny["out"] / "runs.csv")}
    summary = json.loads((tiny["out"] / "summary.json").read_text())
    case = next(w for w in summary["worst"] if not rows[w["run_id"]]["error"])
    argv = shlex.split(case["command"])
    assert argv[:2] == ["biped-slide", "simulate"]
    return argv[1:], rows[case["run_id"]]


def test_a_worst_case_line_repeats_its_run_bit_for_bit(tiny) -> None:
    """The line's arguments, read as the command line reads them, give the row's log digest."""
    from biped_slide.analysis.log import log_columns
    from biped_slide.analysis.report import log_digest
    from biped_slide.cli import _build_parser, _overrides
    from biped_slide.scenario import run_scenario

    argv, row = _worst_run(tiny)
    args = _build_parser().parse_args(argv)
    run = run_scenario(load_scenario(args.scenario, overrides=_overrides(args)), args.engine)
    assert log_digest(log_columns(run.log, run.scenario, run.model)) == row["log_sha256"]


@pytest.mark.slow
def test_a_worst_case_line_through_the_cli_reproduces_its_run(tiny, tmp_path: Path, monkeypatch) -> None:
    argv, row = _worst_run(tiny)
    monkeypatch.chdir(tmp_path)
    assert main([*argv, "--out", "again"]) == 0
    metrics = json.loads((tmp_path / "again" / "metrics.json").read_text())
    assert metrics["log_sha256"] == row["log_sha256"]


def fragile_runner(task: RunTask) -> dict:
    """A stand-in for run_task (no simulation): speed 1 raises outside any try, speed 2 kills its process."""
    import os

    speed = task.overrides["release.speed"]
    if speed == 1.0:
        raise RuntimeError("the runner itself failed")
    if speed == 2.0:
        os._exit(3)
    row = {"run_id": task.run_id, "scenario": task.scenario, "engine": task.engine, "fell": False,
           "final_mode": "standing", "final_torso_deg": 0.0, "error": None, "release.speed": speed}  # fmt: skip
    return {"run_id": task.run_id, "row": row, "timing": {"run_id": task.run_id, "engine": task.engine}}


def test_a_runner_that_raises_or_a_worker_that_dies_does_not_stop_the_sweep(tmp_path: Path) -> None:
    spec = load_spec(_write(tmp_path, '[sweep]\nscenarios=["stand-recovery"]\nengines=["reference"]\n'
                                      "[grid]\nrelease.speed=[0.0, 1.0, 2.0, 3.0]\n"))  # fmt: skip
    result = run_sweep(spec, tmp_path / "out", workers=2, runner=fragile_runner, progress=False)
    assert result.total == result.ran == 4
    rows = {float(r["release.speed"]): r for r in _csv_rows(tmp_path / "out" / "runs.csv")}
    assert rows[0.0]["success"] == rows[3.0]["success"] == "true"
    assert rows[1.0]["error"] == "RuntimeError: the runner itself failed" and "fragile_runner" in rows[1.0]["traceback"]
    assert rows[2.0]["error"].startswith("WorkerDied") and rows[2.0]["cause"] == "exception: WorkerDied"


# ---------------------------------------------------------------------------- local and Ray
@pytest.mark.slow
def test_the_quick_sweep_gives_the_same_table_locally_and_on_ray(tmp_path: Path) -> None:
    import pyarrow.parquet as pq
    import ray

    spec = load_spec("quick")
    local = run_sweep(spec, tmp_path / "local", backend="local", workers=2, progress=False)
    assert not ray.is_initialized()
    remote = run_sweep(spec, tmp_path / "ray", backend="ray", workers=2, progress=False)
    assert not ray.is_initialized()  # the Ray it started is shut down
    assert local.ran == remote.ran == local.total == 8
    a = (tmp_path / "local" / "runs.csv").read_bytes()
    b = (tmp_path / "ray" / "runs.csv").read_bytes()
    assert a == b
    assert pq.read_table(tmp_path / "local" / "runs.parquet").equals(pq.read_table(tmp_path / "ray" / "runs.parquet"))
    pids = {r["pid"] for r in _csv_rows(tmp_path / "ray" / "timings.csv")}
    assert len(pids) >= 1 and str(__import__("os").getpid()) not in pids  # the runs ran in Ray's workers


def test_the_scenario_of_one_run_is_the_one_its_command_repeats() -> None:
    """task_scenario: the task's keys, the duration of its rule (the predicted stop plus settle_s), the extra keys."""
    spec = load_spec("envelope-held")
    task = expand(spec, samples=1)[0]
    scenario, prediction = task_scenario(task)
    assert prediction is not None
    assert scenario["scenario.duration"] == prediction.t_stop_s + spec.duration.settle_s
    assert all(scenario[k] == v for k, v in task.overrides.items())
    cone, again = task_scenario(task, {"controller.friction.slid_mu": 0.0})
    assert again == prediction and cone.controller_overrides["controller.friction.slid_mu"] == 0.0
    fixed = dataclasses.replace(task, duration={"predicted": False})
    plain, none = task_scenario(fixed)
    assert none is None and plain["scenario.duration"] == load_scenario("trapezoid")["scenario.duration"]
