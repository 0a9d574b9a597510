"""The operating envelope: the failure cases of the paper's controller stay up, and a sample of the envelope holds.

Each case below fell (or ended leaning) with the paper's controller before
biped_slide's changes (docs/controller.md, "The operating envelope").  A run
succeeds as a sweep's does: it has not fallen, it ends standing, the torso
within 5 degrees of upright.
"""

from __future__ import annotations

import numpy as np
import pytest

from biped_slide.config import load_config
from biped_slide.controller.torso import torso_recovery_coefficient
from biped_slide.description import load_description
from biped_slide.scenario import load_scenario, run_scenario
from biped_slide.sweep.expand import expand
from biped_slide.sweep.run import outcome, run_task, task_scenario
from biped_slide.sweep.spec import load_spec

ENGINES = ("reference", "pybullet")


def _run(engine: str, **overrides: object):
    run = run_scenario(load_scenario("trapezoid", overrides=overrides), engine)
    torso = np.degrees(run.log.theta)
    return run, torso


def _assert_ends_upright(run, torso: np.ndarray) -> None:
    assert run.log.fall_reason is None, run.log.fall_reason
    assert run.log.records[-1].mode == "standing"
    assert abs(torso[-1]) < 5.0, torso[-1]


@pytest.mark.slow
@pytest.mark.parametrize("engine", ENGINES)
def test_it_stops_on_a_slope_and_its_torso_does_not_drift(engine: str) -> None:
    """Stopped on an 8-degree downhill: the torso drifted back at 9 degrees per second and fell at 8.6-9.7 s."""
    run, torso = _run(
        engine,
        **{"friction.mean": 0.242, "release.speed": 5.89, "terrain.slope_deg": 8.0, "terrain.run_out": 80.0},
        **{"scenario.duration": 12.0},
    )
    _assert_ends_upright(run, torso)
    stand = next(i for i, r in enumerate(run.log.records) if r.mode == "standing")
    foot_x = run.model.contact_point(run.log.q[stand])[0]
    assert np.degrees(run.terrain.slope_angle(foot_x)) == pytest.approx(-8.0)  # it stopped on the downhill
    assert np.all(np.abs(torso[-2000:]) < 5.0)  # upright for the last 2 s


@pytest.mark.slow
@pytest.mark.parametrize("engine", ENGINES)
@pytest.mark.parametrize("speed", [2.0, 3.0, 3.5])
def test_too_slow_for_the_hill_it_slides_back_and_stops_behind(engine: str, speed: float) -> None:
    """Onto the 10-degree uphill with mu 0.10 < tan 10: it stops, slides back down and stops on the run-in."""
    run, torso = _run(engine, **{"friction.mean": 0.10, "release.speed": speed, "scenario.duration": 10.0})
    _assert_ends_upright(run, torso)
    foot_speed = np.array([r.foot_speed for r in run.log.records])
    assert foot_speed.min() < -0.5  # it did slide back
    assert run.model.contact_point(run.log.q[-1])[0] < 1.1  # on the flat run-in, before the hill


@pytest.mark.slow
@pytest.mark.parametrize("engine", ENGINES)
@pytest.mark.parametrize(("mu", "speed"), [(0.10, 5.0), (0.10, 6.0), (0.15, 5.0), (0.15, 6.0), (0.20, 5.0)])
def test_a_13_degree_trapezoid(engine: str, mu: float, speed: float) -> None:
    """13 degrees: 8 of 9 runs fell in PyBullet (mu 0.10-0.20 at 4.5-6 m/s); these five stay up in both engines.

    Not yet the other four (docs/controller.md): at 4.5 m/s the slide ends near the crest and the torso
    falls (mu 0.20 in both engines, mu 0.10 and 0.15 in PyBullet), and at 6 m/s mu 0.20 the torso passes 90
    degrees (reference).
    """
    run, torso = _run(
        engine, **{"friction.mean": mu, "release.speed": speed, "terrain.slope_deg": 13.0, "scenario.duration": 12.0}
    )
    _assert_ends_upright(run, torso)


@pytest.mark.slow
@pytest.mark.parametrize("engine", ENGINES)
def test_10_degrees_at_6_m_s_on_mu_0_10_keeps_the_torso_within_60_degrees(engine: str) -> None:
    """The torso peaked at 87.7 degrees (PyBullet) on the paper's hill at 6 m/s and mu 0.10."""
    run, torso = _run(engine, **{"friction.mean": 0.10, "release.speed": 6.0, "scenario.duration": 10.0})
    _assert_ends_upright(run, torso)
    assert np.abs(torso).max() < 60.0


@pytest.mark.slow
@pytest.mark.parametrize("engine", ENGINES)
def test_a_slide_that_ends_on_a_rise_is_captured(engine: str) -> None:
    """mu 0.23, 2.35 m/s onto a 1.7-degree rise: the slide ends 0.15 s after mu* jumps to 0.28.

    The planned shift's fixed rate left the capture point 3.4 cm behind the foot at the stop, and the torso
    fell backwards (both engines); the capture rate, re-planned every tick (``stopping.capture``), stands it up.
    """
    case = {"friction.mean": 0.23, "release.speed": 2.35, "terrain.slope_deg": 1.74, "scenario.duration": 6.5}
    run, torso = _run(engine, **case)
    _assert_ends_upright(run, torso)
    without, _ = _run(engine, **case, **{"controller.stopping.capture": False})
    assert without.log.fall_reason is not None


@pytest.mark.slow
def test_with_a_map_the_stop_at_the_foot_of_a_rise_is_captured() -> None:
    """mu 0.152 at 1.88 m/s onto a 2.8-degree rise, reference: the impact at the rise ends the slide within 0.1 s,
    the CoM still on the old balance line, and the body spins back past 90 degrees. With the ground map and
    ``ground.preview_duration`` 0.1 s the balance line has turned half-way by the rise: it stands."""
    case = {"friction.mean": 0.152, "release.speed": 1.877, "terrain.slope_deg": 2.797, "scenario.duration": 5.5}
    run, torso = _run("reference", **case, **{"controller.ground.preview_duration": 0.1})
    _assert_ends_upright(run, torso)
    _, torso_without = _run("reference", **case)
    assert np.abs(torso).max() < 0.5 * np.abs(torso_without).max()


def test_the_standing_gate_is_open_for_the_return_the_recovery_commands() -> None:
    """Standing on U_ref = -epsilon E + Delta U, the torso's return carries E = Delta U / epsilon (Eq. 21's input).

    At the largest offset, beta_theta plus the integral's bound, the gate must still be fully open; Table 3's
    (shut at |E| = 1.0) throttled that return to nothing.  The same holds at the child's size.
    """
    child = load_description("child_biped")
    for config in (load_config(), load_config(robot_values=child.controller, robot_departures=child.departures)):
        t, eps = config.standing.torso, config.standing.epsilon
        E = (t.beta_theta + t.integral_max) / eps
        assert torso_recovery_coefficient(E, 0.0, t) == (1.0, 1.0)
        assert torso_recovery_coefficient(-E, 0.0, t) == (1.0, 1.0)
    default, paper = load_config().standing, load_config(departures=False).standing
    E = (default.torso.beta_theta + default.torso.integral_max) / default.epsilon  # 1.4 kg m^2/s
    assert torso_recovery_coefficient(E, 0.0, paper.torso)[0] == 0.0


@pytest.mark.slow
def test_after_a_stop_on_a_10_degree_uphill_the_torso_is_back_within_the_run() -> None:
    """mu 0.23 at 4.5 m/s onto a 10-degree uphill: the foot stops at 1.15 s, and the torso swings to 59 degrees.

    With Table 3's gate (Eq. 21) shut by that swing's angular momentum, the recovery did not act, and PyBullet's
    run ended 8.8 degrees off upright, 4 s after the predicted stop; with the gate open for the return the
    recovery commands, it ends upright.  The standing cone after a slide (controller.friction.slid_mu) brings it
    back as well, with the gate shut: the gate's counterfactual keeps Table 3's cone.
    """
    case = {
        "friction.mean": 0.22958146562924148, "release.speed": 4.508812559547415,
        "terrain.slope_deg": 10.041818620241857, "release.perturbation": 0.025001241851157013,
        "scenario.seed": 243351836, "faults.force_noise_rel": 0.025871494993523134,
        "faults.push_force": 2.578457585766996, "faults.push_time": 0.6107773885743604,
        "faults.push_duration": 0.1, "scenario.duration": 5.2591467614977745,
    }  # fmt: skip
    run, torso = _run("pybullet", **case)
    _assert_ends_upright(run, torso)
    gate = {"standing.torso.rho_E": 1.0, "standing.torso.delta_rho_E": 0.5, "controller.friction.slid_mu": 0.0}
    table3, torso3 = _run("pybullet", **case, **gate)
    assert table3.log.fall_reason is None and abs(torso3[-1]) > 5.0


@pytest.mark.slow
def test_the_envelope_below_6_degrees_holds_in_a_sample() -> None:
    """The envelope's first 12 parameter sets in both engines, those on slopes under 6 degrees: every run succeeds.

    Under 6 degrees 607 of the whole envelope's 612 runs succeed, and 1024 of the 1040 of envelope-held, a sample
    of its own (docs/controller.md); steeper slopes are where most failures are.  Runs of the sweep itself
    (faults, pushes, predicted durations).
    """
    spec = load_spec("envelope")
    tasks = [t for t in expand(spec, samples=12) if abs(t.overrides.get("terrain.slope_deg", 0.0)) < 6.0]
    assert len(tasks) >= 8 and {t.engine for t in tasks} == {"reference", "pybullet"}
    failures = []
    for task in tasks:
        row = run_task(task)["row"]
        ok, cause = outcome(row, spec.success)
        if not ok:
            failures.append(f"{cause} ({row.get('traceback') or row['command']})")
    assert not failures, failures


#: Two PyBullet runs of the envelope below 6 degrees (docs/envelope-held/) that Table 3's standing cone loses:
#: their sample in the sweep ``envelope-held``, and its mean friction and slope (degrees).
_SLID_CASES = {
    # flat, mu 0.080 with a sine of 0.069: the foot stops where mu is 0.027; the torso swings, growing to 18 degrees
    "a low-friction stop": (416, 0.0797, 0.0),
    # a 3.6-degree valley, mu 0.214: the foot stops on the exit slope and the torso falls forward past 90 degrees
    "a valley's exit": (255, 0.2136, -3.59),
}


@pytest.mark.slow
@pytest.mark.parametrize("case", sorted(_SLID_CASES))
def test_standing_after_a_slide_the_foot_may_slip(case: str) -> None:
    """Standing after a slide the cone of Eq. (51) takes slid_mu (0.9 x 0.25) for Table 3's ground (0.9 x 0.15).

    The QP takes the foot as fixed; where the ground holds less, the foot slips by millimetres, and the robot
    stands.  With Table 3's cone the valley's exit falls and the low-friction stop swings by 18
    degrees to its end, growing; with slid_mu's, by 6 degrees over the last 2 s, shrinking (docs/controller.md,
    "The operating envelope").
    """
    sample, mu, slope = _SLID_CASES[case]
    task = next(t for t in expand(load_spec("envelope-held")) if t.sample == sample and t.engine == "pybullet")
    assert task.overrides["friction.mean"] == pytest.approx(mu, abs=1e-4)
    assert task.overrides["terrain.slope_deg"] == pytest.approx(slope, abs=0.01)

    def run(slid_mu: float):
        scenario, _ = task_scenario(task, {"controller.friction.slid_mu": slid_mu})
        out = run_scenario(scenario, task.engine)
        return out, np.degrees(out.log.theta)

    shipped, torso = run(0.25)
    _assert_ends_upright(shipped, torso)
    standing = np.array([r.mode == "standing" for r in shipped.log.records])
    mu_used = np.array([r.mu_used for r in shipped.log.records])
    assert np.allclose(mu_used[standing], 0.9 * 0.25)
    table3, torso3 = run(0.0)
    assert np.allclose([r.mu_used for r in table3.log.records if r.mode == "standing"], 0.9 * 0.15)
    if table3.log.fall_reason is None:  # the swing over the last 2 s: under 40 % of Table 3's (6 against 18 degrees)
        assert np.max(np.abs(torso[-2000:])) < np.max(np.abs(torso3[-2000:])) / 2.5 and abs(torso3[-1]) > 5.0
