"""The shipped second and third robots balance with no code change, in both engines, in every experiment
their descriptions name; the child-size biped, Froude-scaled, reproduces the Table 1 biped's torso peaks."""

from __future__ import annotations

import numpy as np
import pytest

from biped_slide.description import load_description, shipped_robots
from biped_slide.scenario import load_scenario, run_scenario

pytestmark = pytest.mark.slow  # 10 s runs

ENGINES = ("pybullet", "reference")
OTHERS = [r for r in shipped_robots() if r != "point_foot_biped"]


def _peak(robot: str, scenario: str, engine: str) -> tuple[float, object]:
    run = run_scenario(load_scenario(scenario, overrides={"robot.description": robot}), engine)
    theta = np.degrees(run.log.theta)
    assert run.log.fall_reason is None, (robot, scenario, engine, run.log.fall_reason)
    assert all(r.qp_ok for r in run.log.records), (robot, scenario, engine)
    assert len(run.log.records) == round(run.scenario["scenario.duration"] / run.scenario["scenario.dt"])
    assert abs(theta[-1]) < 5.0, (robot, scenario, engine, theta[-1])
    assert run.log.records[-1].mode == "standing"
    return float(np.max(np.abs(theta))), run


def test_the_other_robots_are_shipped_and_name_their_experiments() -> None:
    assert set(OTHERS) == {"biped_with_arm", "child_biped"}
    for robot in OTHERS:
        assert set(load_description(robot).scenarios) == {"trapezoid", "sine-friction", "stand-recovery"}


@pytest.mark.parametrize("engine", ENGINES)
@pytest.mark.parametrize("robot", OTHERS)
def test_every_experiment_of_each_robot_stands_at_the_end(robot: str, engine: str) -> None:
    for scenario in load_description(robot).scenarios:
        peak, run = _peak(robot, scenario, engine)
        assert peak < 90.0
        if robot == "biped_with_arm":
            assert run.model.nq == 6 and len(run.log.records[0].tau) == 3


def test_the_child_is_the_adult_at_another_scale() -> None:
    """Dynamic similarity: the scaled robot, with the scaled controller, in the scaled experiment, moves like
    the Table 1 biped (the model-consistent engine: torso peaks within 6 %).  The trapezoid's differ most: at
    the landing after the downhill's edge the two part by 4 degrees at the same scaled time (with zero torque
    in flight as well), and its peaks are 43.5 and 45.9 degrees."""
    for scenario in ("trapezoid", "sine-friction", "stand-recovery"):
        child, _ = _peak("child_biped", scenario, "reference")
        adult, _ = _peak("point_foot_biped", scenario, "reference")
        assert child == pytest.approx(adult, rel=0.06), scenario
