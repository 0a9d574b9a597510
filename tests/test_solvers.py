"""Every QP solver behind the one call: KKT conditions, one sign convention, the config key, failures.

The problems are the controller's own, at perturbed sliding and standing
states (both contact models, the friction cone active in standing).
"""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from biped_slide.config import ConfigError, load_config
from biped_slide.controller import BalanceController, Mode, QPProblem
from biped_slide.controller.solvers import (
    SOLVERS,
    DaqpSolver,
    ProxSuiteSolver,
    QPSolution,
    make_solver,
    polish_numpy,
)
from biped_slide.errors import BipedSlideError
from biped_slide.model import BipedModel
from biped_slide.sim import balanced_posture, release_state

MU = 0.15


def _tiny() -> QPProblem:
    """min x^2 / 2 on [-1, 1], no rows."""
    rows, empty = np.zeros((0, 1), order="F"), np.zeros(0)
    return QPProblem(np.eye(1), np.zeros(1), rows, empty, rows.copy(), empty, empty, -np.ones(1), np.ones(1))


def _installed(name: str) -> bool:
    try:
        make_solver(name, _tiny())
    except BipedSlideError:
        return False
    return True


@pytest.fixture(scope="module")
def problems(model: BipedModel) -> list[tuple[Mode, QPProblem, np.ndarray]]:
    """(mode, problem, the controller's answer) at 12 sliding and 12 standing states."""
    config = load_config()
    config = dataclasses.replace(config, stopping=dataclasses.replace(config.stopping, enabled=False))
    ctrl = BalanceController(model, config)
    rng = np.random.default_rng(7)
    base = balanced_posture(model, 0.0, 0.0, mu=MU)
    mg = model.total_mass * model.gravity
    out = []
    for mode in (Mode.SLIDING, Mode.STANDING):
        for _ in range(12):
            q, v = release_state(model, base + rng.uniform(-0.3, 0.3, 3), rng.uniform(0.5, 4.0))
            v[2:] = rng.uniform(-1.0, 1.0, 3)
            J = model.contact_point_jacobian(q)
            if mode is Mode.STANDING:
                v[:2] -= np.linalg.solve(J[:, :2], J @ v)
            else:
                v[1] -= J[1] @ v
            ctrl.reset(mode=mode, mu=MU)
            _, rec = ctrl.step(q, v, np.array([-MU * mg, mg]), 0.0)
            assert rec.qp_ok, rec.qp_status
            out.append((mode, ctrl.last_problem.copy(), ctrl.last_solution.x.copy()))
    return out


def _check_kkt(p: QPProblem, s: QPSolution, tol_primal: float, tol_dual: float) -> None:
    assert s.ok, s.status
    eq_res, viol = p.residuals(s.x)
    assert eq_res <= tol_primal and viol <= tol_primal
    assert s.max_equality_residual == pytest.approx(eq_res, abs=1e-12)
    assert p.dual_residual(s.x, s.y, s.z, s.z_box) <= tol_dual
    assert s.dual_residual == pytest.approx(p.dual_residual(s.x, s.y, s.z, s.z_box), abs=1e-9)
    # the sign convention: <= 0 where a lower bound is active, >= 0 at an upper one, 0 where inactive
    cx = p.C @ s.x
    for z, value, lo, hi in ((s.z, cx, p.l, p.u), (s.z_box, s.x, p.lower, p.upper)):
        inactive = (value - lo > 1e-6) & (hi - value > 1e-6)
        assert np.all(np.abs(z[inactive]) <= tol_dual)
        assert np.all(z[(value - lo <= 1e-6) & (hi - value > 1e-6)] <= tol_dual)
        assert np.all(z[(hi - value <= 1e-6) & (value - lo > 1e-6)] >= -tol_dual)


def test_proxsuite_polish_and_hot_start_satisfy_the_kkt_conditions(problems) -> None:
    for compiled_kkt in (True, False):
        for _mode, p, x in problems:
            s = ProxSuiteSolver(p.n, p.n_eq, p.n_in, compiled_kkt=compiled_kkt)
            sol = s.solve(p)
            _check_kkt(p, sol, 1e-9, 1e-8)
            np.testing.assert_allclose(sol.x, x, atol=1e-9)
            again = s.solve(p)  # the same QP again: its active set holds
            if compiled_kkt:
                assert again.status == "HOT_START" and again.iterations == 0
                np.testing.assert_array_equal(again.x, sol.x)
                _check_kkt(p, again, 1e-9, 1e-8)
            assert sol.solve_time_s > 0.0


def test_numpy_polish_is_the_compiled_polish(problems) -> None:
    for _mode, p, x in problems:
        compiled = ProxSuiteSolver(p.n, p.n_eq, p.n_in).solve(p)
        numpy = polish_numpy(p, x)
        assert numpy is not None
        np.testing.assert_allclose(numpy.x, compiled.x, atol=1e-12)
        for a, b in ((numpy.y, compiled.y), (numpy.z, compiled.z), (numpy.z_box, compiled.z_box)):
            np.testing.assert_allclose(a, b, atol=1e-8)


@pytest.mark.parametrize("name", [n for n in SOLVERS if n != "proxsuite"])
def test_other_solvers_behind_the_same_call(problems, name: str) -> None:
    if not _installed(name):
        pytest.skip(f"{name} is not installed (the solvers extra)")
    tolerances = {"daqp": (1e-6, 1e-5, 2e-3), "quadprog": (1e-8, 1e-5, 1e-4), "osqp": (1e-6, 1e-4, 1e-3)}
    primal, dual, torque = tolerances[name]
    solved = 0
    for _mode, p, x in problems:
        sol = make_solver(name, p).solve(p)
        if name == "osqp" and not sol.ok:  # an ADMM iterate may stop short: reported, never NaN used
            assert sol.status.startswith("osqp") and not np.isfinite(sol.x).any()
            continue
        _check_kkt(p, sol, primal, dual)
        tau = slice(5, 7)  # after the five accelerations
        assert np.max(np.abs(sol.x[tau] - x[tau])) <= torque
        polished = make_solver(name, p, polish=True).solve(p)
        if polished.status.endswith("polished"):
            np.testing.assert_allclose(polished.x, x, atol=1e-8)  # on the same active set: the same answer
        solved += 1
    assert solved >= len(problems) // 2


def test_the_config_key_chooses_the_solver(model: BipedModel, problems) -> None:
    cfg = load_config(overrides={"controller.solver.name": "daqp"})
    if not _installed("daqp"):
        with pytest.raises(BipedSlideError, match="pip install"):
            BalanceController(model, cfg)
        return
    ctrl = BalanceController(model, cfg)
    assert all(isinstance(s, DaqpSolver) for s in ctrl.solvers.values())
    posture = balanced_posture(model, 0.0, 0.0, mu=MU)
    q, v = release_state(model, posture, 3.0)
    mg = model.total_mass * model.gravity
    tau, rec = ctrl.step(q, v, np.array([-MU * mg, mg]), 0.0)
    ref_tau, _ = BalanceController(model).step(q, v, np.array([-MU * mg, mg]), 0.0)
    assert rec.qp_ok and rec.qp_status.startswith("daqp")
    np.testing.assert_allclose(tau, ref_tau, atol=2e-3)


def test_bad_solver_names_are_refused(problems) -> None:
    with pytest.raises(ConfigError, match=r"controller.solver.name must be one of \['proxsuite'.*got 'gurobi'"):
        load_config(overrides={"controller.solver.name": "gurobi"})
    with pytest.raises(BipedSlideError, match="unknown QP solver 'gurobi'"):
        make_solver("gurobi", problems[0][1])


def test_a_non_finite_problem_is_a_failure_not_nan(problems) -> None:
    for name in SOLVERS:
        if not _installed(name):
            continue
        p = problems[0][1].copy()
        p.b[0] = np.nan
        sol = make_solver(name, p).solve(p)
        assert not sol.ok and sol.status == "non_finite_qp"


def test_a_polish_on_a_row_the_iterate_left_just_inside_its_bound_is_refined_to_the_solution() -> None:
    """min (x0 - 1)^2 + (x1 - 1)^2 with x0 + x1 = 2 and x0 <= 1.5: the solution (1, 1) leaves the row inactive.
    An iterate 1e-8 short of the bound makes the polish take the row as active and return a feasible point
    that is not the solution (its multiplier has the wrong sign); the refinement drops the row and returns (1, 1)
    with the row's multiplier 0, whatever the iterate's last digits."""
    from biped_slide.controller import kkt

    lib = kkt.library()
    if lib is None:
        pytest.skip("no C compiler for the KKT helper")
    f = np.asfortranarray
    p = QPProblem(H=f(2.0 * np.eye(2)), g=np.array([-2.0, -2.0]), A=f([[1.0, 1.0]]), b=np.array([2.0]),
                  C=f([[1.0, 0.0]]), l=np.array([-1e20]), u=np.array([1.5]), lower=np.full(2, -1e20),
                  upper=np.full(2, 1e20))  # fmt: skip
    helper = kkt.KKTHelper(lib, p)
    x = np.array([1.5 - 1e-8, 0.5 + 1e-8])
    assert helper.polish(x, 1e-7)  # accepted: feasible and near the iterate
    assert np.allclose(helper.x, [1.5, 0.5]) and helper.duals[1] < 0.0  # at the upper bound, a multiplier < 0
    assert helper.refine(1e-7)
    assert np.allclose(helper.x, [1.0, 1.0], atol=1e-12) and helper.duals[1] == 0.0 and helper.active[0] == 0
    assert helper.polish(np.array([1.0, 1.0]), 1e-7) and helper.refine(1e-7)  # an optimal set stays as it is
    assert np.allclose(helper.x, [1.0, 1.0], atol=1e-12)


def test_the_numpy_polish_refines_its_active_set_as_the_compiled_one_does() -> None:
    """The QP above: an iterate 1e-8 short of x0 <= 1.5 puts the row in the first active set, whose point (1.5, 0.5)
    is feasible but has the row's multiplier below 0; the NumPy polish drops the row as the compiled refinement
    does and returns the solution (1, 1), with every multiplier of the right sign."""
    f = np.asfortranarray
    p = QPProblem(H=f(2.0 * np.eye(2)), g=np.array([-2.0, -2.0]), A=f([[1.0, 1.0]]), b=np.array([2.0]),
                  C=f([[1.0, 0.0]]), l=np.array([-1e20]), u=np.array([1.5]), lower=np.full(2, -1e20),
                  upper=np.full(2, 1e20))  # fmt: skip
    sol = polish_numpy(p, np.array([1.5 - 1e-8, 0.5 + 1e-8]))
    assert sol is not None and sol.ok
    np.testing.assert_allclose(sol.x, [1.0, 1.0], atol=1e-12)
    assert sol.z[0] == 0.0 and sol.dual_residual < 1e-12
    # -x0 >= -1.5, the same row held at its lower side
    lower_side = dataclasses.replace(p, C=f([[-1.0, 0.0]]), l=np.array([-1.5]), u=np.array([1e20]))
    sol = polish_numpy(lower_side, np.array([1.5 - 1e-8, 0.5 + 1e-8]))
    assert sol is not None
    np.testing.assert_allclose(sol.x, [1.0, 1.0], atol=1e-12)
    no_rows = {"C": np.zeros((0, 2), order="F"), "l": np.zeros(0), "u": np.zeros(0)}
    bound = dataclasses.replace(p, **no_rows, upper=np.array([1.5, 1e20]))  # the same bound as a box bound
    sol = polish_numpy(bound, np.array([1.5 - 1e-8, 0.5 + 1e-8]))
    assert sol is not None
    np.testing.assert_allclose(sol.x, [1.0, 1.0], atol=1e-12)
    assert sol.z_box[0] == 0.0
