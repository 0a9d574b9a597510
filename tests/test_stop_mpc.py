"""The receding-horizon stop: its settings are checked by name, a replan's warm start is the last plan moved on,
the tracker holds a balanced robot with the static torques of Eq. (38), and in closed loop it keeps up a stop
the balance controller alone loses."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from biped_slide.cli import main
from biped_slide.controller.stop_mpc import PlanTracker, StopMPCConfig, resampled_guess
from biped_slide.controller.stop_planner import StopPlan
from biped_slide.errors import BipedSlideError
from biped_slide.model import BipedModel
from biped_slide.scenario import ScenarioError, load_scenario, release, run_scenario


@pytest.fixture(scope="module")
def model() -> BipedModel:
    return BipedModel.from_description("point_foot_biped")


def test_bad_settings_are_refused_by_name(capsys) -> None:
    for name, value in (("replan_period", 0.0), ("slide_knots", 0), ("stance_knots", 1), ("kp", -1.0),
                        ("settle_weight", math.nan), ("enabled", 1), ("max_iter", 2.5)):  # fmt: skip
        with pytest.raises(BipedSlideError, match=rf"stop_mpc\.{name}"):
            StopMPCConfig(**{name: value})
    with pytest.raises(BipedSlideError, match=r"stop_mpc\.period"):
        StopMPCConfig.from_values({"stop_mpc.period": 0.1})
    with pytest.raises(ScenarioError, match=r"stop_mpc\.replan_period"):
        load_scenario("trapezoid", overrides={"stop_mpc.replan_period": -0.05})
    assert main(["simulate", "trapezoid", "--set", "stop_mpc.max_stance=0", "--out", "/nonexistent/x"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "stop_mpc.max_stance" in err[0]
    assert not load_scenario("trapezoid").stop_mpc().enabled  # off by default


def _line_plan(n_slide: int, n_stance: int, slide: float, stance: float, nq: int) -> StopPlan:
    """A plan whose every trajectory is its knot time (each column a multiple of it): resampling is readable."""
    t = np.concatenate(
        [np.linspace(0.0, slide, n_slide, endpoint=False), slide + np.linspace(0.0, stance, n_stance + 1)]
    )
    col = np.outer(t, np.arange(1, nq + 1))
    return StopPlan(found=True, status="", converged=True, max_violation=0.0, iterations=1, slide_time_s=slide,
                    stance_time_s=stance, t_s=t, q=col, v=2 * col, qdd=3 * col, tau=col[:, :2], force_tangential_N=t,
                    force_normal_N=10 * t, torso_peak_deg=0.0)  # fmt: skip


def test_a_warm_start_is_the_last_plan_moved_on(model) -> None:
    plan = _line_plan(10, 10, 0.2, 1.0, model.nq)
    guess = resampled_guess(plan, 0.05, 20, 25)
    assert guess.q.shape == (46, model.nq) and guess.tau.shape == (46, 2) and guess.force_normal_N.shape == (46,)
    assert guess.slide_time_s == pytest.approx(0.15) and guess.stance_time_s == pytest.approx(1.0)
    assert guess.force_tangential_N[0] == pytest.approx(0.05)  # the plan at 0.05 s
    assert guess.force_tangential_N[20] == pytest.approx(0.2)  # the stance begins where the plan's did
    assert guess.force_tangential_N[-1] == pytest.approx(1.2)
    assert np.allclose(guess.q[:, 2], 3 * guess.force_tangential_N) and guess.t_s[0] == 0.0
    stood = resampled_guess(plan, 0.5, 0, 25)  # the foot stands: no slide, the stance 0.3 s in
    assert stood.q.shape == (26, model.nq) and stood.slide_time_s == 0.0
    assert stood.force_tangential_N[0] == pytest.approx(0.5) and stood.stance_time_s == pytest.approx(0.7)
    late = resampled_guess(plan, 1.19, 0, 25)  # at least 0.25 s of stance, the last state held beyond the end
    assert late.stance_time_s == pytest.approx(0.25) and late.force_tangential_N[-1] == pytest.approx(1.2)


def test_the_tracker_holds_a_balanced_robot_with_the_static_torques(model) -> None:
    """At rest with the CoM over the foot, asked to stay, the tracker gives the torques of Eq. (38) at
    qdd = 0, G = B tau + J^T F (Pinocchio's G and J, solved here by least squares)."""
    scenario = load_scenario("stand-recovery", overrides={"release.com_offset": 0.0})
    q, v = release(scenario, model)
    assert model.com(q)[0] == pytest.approx(model.contact_point(q)[0], abs=1e-9)
    tracker = PlanTracker(model, kp=400.0, kd=40.0)
    tau = tracker.torque(q, v, (q, v, np.zeros(model.nq)), angle=0.0, mu=0.15, sliding=False)
    M = np.hstack([model.actuation_matrix(), model.contact_jacobian(q).T])
    static, *_ = np.linalg.lstsq(M, model.gravity_vector(q), rcond=None)
    assert np.allclose(M @ static, model.gravity_vector(q), atol=1e-8)  # balanced: consistent
    assert tau is not None and np.allclose(tau, static[:2], atol=1e-4)


@pytest.mark.slow
def test_a_stop_the_controller_loses_on_an_uphill_is_kept_up(tmp_path) -> None:
    """Reference simulator, released at 1.98 m/s on flat ground before an 8.6-degree uphill (mu 0.159 with a
    sine of 0.044, force noise and delay, a push): the balance controller stops on the hill's foot and its torso
    passes 90 degrees; with the stop planned with the whole body it stands, upright within 5 degrees."""
    overrides = {
        "faults.force_delay_ticks": 1, "faults.force_noise_rel": 0.037899718830900396, "faults.push_duration": 0.1,
        "faults.push_force": 3.450476200745296, "faults.push_time": 1.8782241360610934,
        "friction.amplitude": 0.04443076109962761, "friction.mean": 0.15872313385372172,
        "friction.phase": 4.371118450590819, "release.perturbation": 0.005331104450473316,
        "release.speed": 1.9803828738219906, "scenario.seed": 192714737, "terrain.slope_deg": 8.581294530363854,
        "scenario.duration": 4.0,
    }  # fmt: skip
    alone = run_scenario(load_scenario("trapezoid", overrides=overrides), engine="reference")
    assert alone.log.fall_reason == "torso beyond 90 degrees"
    args = ["simulate", "trapezoid", "--engine", "reference", "--out", str(tmp_path / "mpc")]
    for key, value in {**overrides, "stop_mpc.enabled": "true"}.items():
        args += ["--set", f"{key}={value}"]
    assert main(args) == 0
    metrics = json.loads((tmp_path / "mpc" / "metrics.json").read_text())
    report = json.loads((tmp_path / "mpc" / "stop_mpc.json").read_text())
    assert not metrics["fell"] and abs(metrics["final_torso_deg"]) <= 5.0
    assert report["first_plan_found"] and report["state"] == "done" and report["plans_found"] >= 10
    assert (
        0.6 < report["start_s"] < report["end_s"] < 4.0
    )  # the plans held the robot from the stop's start, then let go
