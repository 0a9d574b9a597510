"""The offline plan of a stop: a plan it finds obeys the robot's dynamics (Pinocchio's numbers, not the CasADi
mirror it was built on), its contact and Coulomb's law, and ends at rest upright, on a straight ground or across
a slope change of a profile; a warm start from a plan returns that plan; a stop that friction cannot hold is not
found; bad input is refused by name."""

from __future__ import annotations

import math

import numpy as np
import pytest

from biped_slide.analysis.stop_plan import TOLERANCE, StopProblem, plan_stop, problem_from_log
from biped_slide.cli import main
from biped_slide.conventions import N_BASE
from biped_slide.errors import BipedSlideError
from biped_slide.model import BipedModel
from biped_slide.scenario import load_scenario, release
from biped_slide.sim.terrain import Terrain


@pytest.fixture(scope="module")
def model() -> BipedModel:
    return BipedModel.from_description("point_foot_biped")


@pytest.fixture(scope="module")
def slow_slide(model):
    """Released at 0.6 m/s on flat ground, mu 0.15: a slide of about 0.4 s (a point mass: 0.6 / (0.15 g))."""
    scenario = load_scenario("trapezoid", overrides={"terrain.slope_deg": 0.0, "release.speed": 0.6})
    q0, v0 = release(scenario, model)
    problem = StopProblem(q0=q0, v0=v0, slope=0.0, mu=0.15, slide_knots=15, stick_knots=15)
    return problem, plan_stop(model, problem)


@pytest.mark.slow
def test_a_slow_slide_on_flat_ground_ends_standing(slow_slide) -> None:
    problem, plan = slow_slide
    assert plan.found and plan.max_violation <= TOLERANCE
    assert np.allclose(plan.q[0], problem.q0) and np.allclose(plan.v[0], problem.v0)
    assert np.allclose(plan.v[-1], 0.0, atol=1e-6) and np.allclose(plan.qdd[-1], 0.0, atol=1e-6)
    assert abs(plan.q[-1, N_BASE]) <= problem.end_torso + 1e-6
    assert plan.t_s[0] == 0.0 and np.all(np.diff(plan.t_s) > 0.0)
    assert plan.t_s[-1] == pytest.approx(plan.slide_time_s + plan.stance_time_s)
    assert plan.torso_peak_deg <= 80.0 + 1e-6


@pytest.mark.slow
def test_the_plan_obeys_the_dynamics_the_contact_and_coulomb(model, slow_slide) -> None:
    """Eq. (38) with Pinocchio's D, C qd + G and contact Jacobian at every knot; the foot's centre on the ground
    and, in the stance, still; the force on the cone's edge while sliding, inside it standing."""
    problem, plan = slow_slide
    B = model.actuation_matrix()
    n1 = problem.slide_knots
    centres = np.array([model.foot_centre(q) for q in plan.q])
    for k in range(len(plan.t_s)):
        q, v = plan.q[k], plan.v[k]
        force = np.array([plan.force_tangential_N[k], plan.force_normal_N[k]])  # flat ground: (F_x, F_y)
        lhs = model.mass_matrix(q) @ plan.qdd[k] + model.coriolis_vector(q, v) + model.gravity_vector(q)
        rhs = B @ plan.tau[k] + model.contact_jacobian(q).T @ force
        assert np.allclose(lhs, rhs, atol=1e-6 * (1.0 + np.abs(rhs).max())), k
        assert np.all(np.abs(plan.tau[k]) <= model.torque_limits + 1e-6)
        assert plan.force_normal_N[k] >= -1e-6
        if k < n1:
            assert plan.force_tangential_N[k] == pytest.approx(-0.15 * plan.force_normal_N[k], abs=1e-6)
        else:
            assert abs(plan.force_tangential_N[k]) <= 0.15 * plan.force_normal_N[k] + 1e-6
    assert np.allclose(centres[:, 1], centres[0, 1], atol=1e-8)  # on the ground throughout
    assert np.allclose(centres[n1:], centres[n1], atol=1e-8)  # still once it stands
    assert centres[n1, 0] > centres[0, 0]  # it slid forward first
    # at rest in static balance: the CoM over the foot, the force the weight
    assert model.com(plan.q[-1])[0] == pytest.approx(centres[-1, 0], abs=1e-6)
    assert plan.force_normal_N[-1] == pytest.approx(model.total_mass * model.gravity, rel=1e-6)


@pytest.mark.slow
def test_a_slope_steeper_than_its_friction_cannot_be_stood_on(model) -> None:
    """At rest on 15 degrees with mu 0.1 < tan 15 degrees the weight lies outside the cone: no plan."""
    scenario = load_scenario("stand-recovery", overrides={"release.com_offset": 0.0})
    q0, v0 = release(scenario, model)
    problem = StopProblem(q0=q0, v0=v0, slope=math.radians(15.0), mu=0.1, slide_knots=0, stick_knots=8)
    plan = plan_stop(model, problem, max_iter=300)
    assert not plan.found and plan.max_violation > TOLERANCE


def test_bad_problems_are_refused_by_name(model, tmp_path) -> None:
    q0, v0 = np.zeros(model.nq), np.zeros(model.nq)
    for field, value in (("mu", -0.1), ("slope", 2.0), ("stick_knots", 1), ("slide_knots", -1), ("torso_max", 4.0),
                         ("alpha_max", math.inf), ("clearance", math.nan), ("settle_weight", -1.0),
                         ("ground_blend", 0.0), ("ground", np.array([[0.0, 0.0], [0.0, 1.0]]))):  # fmt: skip
        with pytest.raises(BipedSlideError, match=field):
            plan_stop(model, StopProblem(**{"q0": q0, "v0": v0, "slope": 0.0, "mu": 0.1, field: value}))
    with pytest.raises(BipedSlideError, match="q0"):
        plan_stop(model, StopProblem(q0=np.zeros(3), v0=v0, slope=0.0, mu=0.1))
    with pytest.raises(BipedSlideError, match="v0"):
        plan_stop(model, StopProblem(q0=q0, v0=np.full(model.nq, np.nan), slope=0.0, mu=0.1))
    with pytest.raises(BipedSlideError, match=r"no log\.npz"):
        problem_from_log(tmp_path, 0.5)


def test_a_guess_on_other_knots_is_refused(model, slow_slide) -> None:
    problem, plan = slow_slide
    other = StopProblem(q0=problem.q0, v0=problem.v0, slope=0.0, mu=0.15, slide_knots=10, stick_knots=15)
    with pytest.raises(BipedSlideError, match="the guess has 31 knots, the problem 26"):
        plan_stop(model, other, guess=plan)


@pytest.mark.slow
def test_a_warm_start_from_a_plan_finds_a_stop_in_fewer_iterations(model, slow_slide) -> None:
    """IPOPT started on a plan it found meets the constraints again, in a fraction of the cold start's
    iterations (here 17 against 84): what a receding-horizon use replans with."""
    problem, plan = slow_slide
    again = plan_stop(model, problem, guess=plan)
    assert again.found and again.max_violation <= TOLERANCE
    assert again.iterations < plan.iterations / 2


@pytest.mark.slow
def test_a_straight_profile_plans_as_its_slope(model) -> None:
    """A profile of one straight piece under the foot is the straight ground of its angle."""
    scenario = load_scenario("stand-recovery", overrides={"release.com_offset": 0.0})
    q0, v0 = release(scenario, model)
    slope = math.radians(4.0)
    p = model.contact_point(q0)
    line = np.array([[p[0] - 5.0, p[1] - 5.0 * math.tan(slope)], [p[0] + 5.0, p[1] + 5.0 * math.tan(slope)]])
    base = StopProblem(q0=q0, v0=v0, slope=slope, mu=0.2, slide_knots=0, stick_knots=10)
    straight = plan_stop(model, base)
    profiled = plan_stop(model, StopProblem(**{**base.__dict__, "ground": line}))
    assert straight.found and profiled.found
    assert np.allclose(profiled.q, straight.q, atol=1e-6) and np.allclose(profiled.tau, straight.tau, atol=1e-4)


@pytest.mark.slow
def test_a_slide_onto_an_uphill_follows_the_profile_and_stands_on_the_hill(model) -> None:
    """Released at 2 m/s with an 8-degree uphill 2 cm ahead of the foot: the foot's sphere stays on the ground
    (the terrain's own distance, within what the kink's rounding moves it), and the robot stands on the hill with its
    weight inside the cone about the hill's normal; Eq. (38) holds with Pinocchio's numbers throughout."""
    scenario = load_scenario("trapezoid", overrides={"terrain.slope_deg": 0.0, "release.speed": 2.0})
    q0, v0 = release(scenario, model)
    kink = model.contact_point(q0)[0] + 0.02
    rise = math.radians(8.0)
    ground = np.array([[kink - 20.0, 0.0], [kink, 0.0], [kink + 10.0, 10.0 * math.tan(rise)]])
    terrain = Terrain(ground)
    problem = StopProblem(q0=q0, v0=v0, slope=0.0, mu=0.25, slide_knots=20, stick_knots=15, ground=ground)
    plan = plan_stop(model, problem)
    assert plan.found
    r = model.foot_radius
    n1 = problem.slide_knots
    # the rounding lifts the profile by at most tan(8 deg) blend ln 2 (softplus against its corner), and the
    # plan keeps the start's own height above the rounded profile
    start_gap = terrain.closest(model.foot_centre(q0)).distance
    bound = abs(start_gap - r) + 2.0 * math.tan(rise) * problem.ground_blend * math.log(2.0) + 1e-6
    B = model.actuation_matrix()
    for k in range(len(plan.t_s)):
        q, v = plan.q[k], plan.v[k]
        c = model.foot_centre(q)
        gap = terrain.closest(c).distance
        assert abs(gap - r) <= bound, k
        # the ground's angle under the centre: the profile's, rounded over the kink as the plan rounds it
        angle = math.atan(math.tan(rise) / (1.0 + math.exp(-(c[0] - kink) / problem.ground_blend)))
        t, n = np.array([math.cos(angle), math.sin(angle)]), np.array([-math.sin(angle), math.cos(angle)])
        force = plan.force_tangential_N[k] * t + plan.force_normal_N[k] * n
        lhs = model.mass_matrix(q) @ plan.qdd[k] + model.coriolis_vector(q, v) + model.gravity_vector(q)
        rhs = B @ plan.tau[k] + model.contact_jacobian(q).T @ force
        assert np.allclose(lhs, rhs, atol=1e-6 * (1.0 + np.abs(rhs).max())), k
    stand = model.foot_centre(plan.q[n1])
    assert stand[0] > kink + 5.0 * problem.ground_blend  # on the hill
    weight = model.total_mass * model.gravity
    world = plan.force_tangential_N[-1] * np.array([math.cos(rise), math.sin(rise)]) + plan.force_normal_N[
        -1
    ] * np.array([-math.sin(rise), math.cos(rise)])
    assert np.allclose(world, [0.0, weight], atol=1e-6 * weight)  # at rest: the weight, vertical, 8 degrees off
    assert abs(plan.force_tangential_N[-1]) <= 0.25 * plan.force_normal_N[-1]  # the normal, inside the cone


def test_the_command_reads_a_run_and_refuses_a_time_outside_it(tmp_path, capsys) -> None:
    run = tmp_path / "run"
    assert main(["simulate", "stand-recovery", "--engine", "reference", "--duration", "0.05", "--out", str(run)]) == 0
    capsys.readouterr()
    assert main(["stop-plan", str(run), "--time", "7.0", "--out", str(tmp_path / "plan")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "time 7.0 s is outside the run's" in err[0]
    _, problem = problem_from_log(run, 0.02, stick_knots=5)
    assert problem.slope == 0.0 and problem.mu == pytest.approx(0.15) and problem.stick_knots == 5
    assert problem.ground is None  # flat ground: the straight line


@pytest.mark.slow
def test_a_trapezoid_run_is_planned_on_its_profile(tmp_path, capsys) -> None:
    run = tmp_path / "run"
    assert main(["simulate", "trapezoid", "--engine", "reference", "--duration", "0.02", "--out", str(run)]) == 0
    _, problem = problem_from_log(run, 0.01)
    expected = load_scenario("trapezoid").terrain().vertices
    assert problem.ground is not None and np.array_equal(problem.ground, expected)
    _, straight = problem_from_log(run, 0.01, ground=None)
    assert straight.ground is None
