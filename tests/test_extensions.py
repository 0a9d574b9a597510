"""A researcher's own equation, constraint, task and robot, in closed loop, with no edit to biped_slide.

Each extension is written here the way a user would write it: in a module of
their own (in a temporary folder, imported by reference), or a URDF and a
description TOML of their own.
"""

from __future__ import annotations

import re
import shutil
import subprocess
import sys
import textwrap
from pathlib import Path

import numpy as np
import pytest

from biped_slide.cli import main
from biped_slide.config import load_config
from biped_slide.controller import BalanceController, Mode
from biped_slide.equations import EquationError, resolve_mode_equations
from biped_slide.errors import BipedSlideError
from biped_slide.model import BipedModel
from biped_slide.scenario import load_scenario, run_scenario
from biped_slide.sim import balanced_posture, release_state

USER_EQUATIONS = '''
import casadi as ca
from biped_slide import Contact, ConvergenceEquation, standing_equation


def copy_of_standing(symbols):
    """The shipped standing equation, as a researcher's factory."""
    return standing_equation(symbols)


def wrong_sign(symbols):
    """The standing equation with the sign of U flipped: it violates dE/dt = U P."""
    s = symbols
    return ConvergenceEquation("wrong", s, E=s.L_c + s.m * (s.x_com * s.yd_com - s.y_com * s.xd_com),
                               U=s.x_com, P=ca.SX(s.m * s.g), contact=Contact.STANDING)


def scaled_standing(symbols):
    """Eqs. (18)-(20) with E and P per unit mass and a parameter-free U: holds, and balances."""
    s = symbols
    L_p = s.L_c + s.m * (s.x_com * s.yd_com - s.y_com * s.xd_com)
    return ConvergenceEquation("standing_per_mass", s, E=L_p / s.m, U=-s.x_com, P=ca.SX(s.g),
                               contact=Contact.STANDING)


not_an_equation = 42
'''

USER_CONSTRAINTS = '''
import numpy as np
from biped_slide import Constraint, Variable


class TorsoRateDamping(Constraint):
    """A weighted task: the torso's acceleration follows -kd thetadot (a cost, not a constraint)."""

    name = "torso_rate_damping"

    def __init__(self, kd: float, weight: float) -> None:
        self.kd, self.weight = kd, weight

    def size(self, layout):
        return 1

    def fill(self, ctx, layout, A, lo, hi):
        A[0, 2] = 1.0
        lo[0] = hi[0] = -self.kd * ctx.v[2]


class SoftHeight(Constraint):
    """Rows on a named term with a slack of their own: J_y qdd_p - s <= a_max, the slack weighted."""

    name = "soft_height"
    equality = False

    def __init__(self, a_max: float, weight: float) -> None:
        self.a_max = a_max
        self.slack = Variable("height_slack", 1, 1e3, weight)

    def variables(self):
        return (self.slack,)

    def size(self, layout):
        return 1

    def fill(self, ctx, layout, A, lo, hi):
        A[0, 2 : layout.nq] = ctx.model.J_com_rel[1]
        A[0, layout.index("height_slack")] = -1.0
        lo[0] = -np.inf
        hi[0] = self.a_max - ctx.model.com_rel_drift[1]


class Branching(Constraint):
    """Rows that branch on a value: they cannot be traced to C."""

    name = "branching"
    equality = False

    def size(self, layout):
        return 1

    def fill(self, ctx, layout, A, lo, hi):
        A[0, 0] = 1.0
        lo[0] = -500.0 if float(ctx.mu) >= 0.0 else -400.0
        hi[0] = 500.0
'''


@pytest.fixture
def user_folder(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> Path:
    """A folder outside the repository holding the user's modules, as the current folder."""
    (tmp_path / "mymodule.py").write_text(USER_EQUATIONS)
    (tmp_path / "myrows.py").write_text(USER_CONSTRAINTS)
    monkeypatch.chdir(tmp_path)
    return tmp_path


def test_a_copy_of_the_shipped_equation_by_reference_gives_the_same_torques(user_folder: Path) -> None:
    shipped = run_scenario(load_scenario("stand-recovery"), "reference", duration=0.3)
    scenario = load_scenario("stand-recovery", overrides={"standing.equation": "mymodule:copy_of_standing"})
    user = run_scenario(scenario, "reference", duration=0.3)
    tau_a = np.array([r.tau for r in shipped.log.records])
    tau_b = np.array([r.tau for r in user.log.records])
    assert tau_a.shape == tau_b.shape and np.max(np.abs(tau_a - tau_b)) <= 1e-12


def test_an_equation_from_a_file_path_and_its_own_name(user_folder: Path) -> None:
    config = load_config(overrides={"standing.equation": f"{user_folder / 'mymodule.py'}:scaled_standing"})
    equations = resolve_mode_equations(config, BipedModel())
    assert equations.standing.name == "standing_per_mass" and equations.sliding.name == "sliding"
    ctrl = BalanceController(config=config, mode=Mode.STANDING, equations=equations)
    model = ctrl.model
    q, v = release_state(model, balanced_posture(model, 0.0, 0.01), 0.0)
    _, rec = ctrl.step(q, v, np.array([0.0, model.total_mass * model.gravity]), 0.0)
    assert rec.qp_ok and ctrl.compiled_path
    assert rec.E == pytest.approx(ctrl.provider.equation("standing_per_mass")(q[2:], v[2:]).E)


@pytest.mark.parametrize(
    ("reference", "message"),
    [
        ("mymodule:wrong_sign", r"standing.equation: 'mymodule:wrong_sign' fails dE/dt = U P \(Eq. 1\)"),
        ("mymodule:not_an_equation", r"is a int, not a ConvergenceEquation or a factory of one"),
        ("mymodule:nothing", r"'mymodule' has no attribute 'nothing'"),
        ("nosuchmodule:factory", r"cannot import 'nosuchmodule'"),
        ("sliding", r"holds under the sliding contact; the standing mode needs standing"),
        ("walking", r"unknown equation 'walking'"),
    ],
)
def test_a_bad_equation_is_refused_before_anything_runs(user_folder: Path, reference: str, message: str) -> None:
    with pytest.raises(EquationError, match=message):
        load_scenario("stand-recovery", overrides={"standing.equation": reference})


def test_the_cli_refuses_a_wrong_equation_in_one_line_before_simulating(user_folder: Path, capsys) -> None:
    out = user_folder / "run"
    argv = ["simulate", "stand-recovery", "--set", "standing.equation=mymodule:wrong_sign", "--out", str(out)]
    assert main(argv) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "fails dE/dt = U P" in err[0] and err[0].startswith("biped-slide: error:")
    assert not out.exists()  # nothing ran, nothing was written


def test_verify_names_the_configured_equations(user_folder: Path, capsys) -> None:
    assert main(["verify", "--states", "10", "--set", "standing.equation=mymodule:scaled_standing"]) == 0
    out = capsys.readouterr().out
    assert "standing.equation = mymodule:scaled_standing: standing_per_mass: dE/dt = U*P passed" in out
    assert main(["verify", "--states", "10", "--set", "standing.equation=mymodule:wrong_sign"]) == 1
    assert "FAILED" in capsys.readouterr().out


def _states(model: BipedModel, n: int, mode: Mode) -> list[tuple[np.ndarray, np.ndarray]]:
    rng = np.random.default_rng(3)
    base = balanced_posture(model, 0.0, 0.0 if mode is Mode.SLIDING else 0.01, mu=0.15 if mode is Mode.SLIDING else 0.0)
    out = []
    for _ in range(n):
        speed = 3.0 if mode is Mode.SLIDING else 0.0
        q, v = release_state(model, base + rng.uniform(-0.2, 0.2, model.n_posture), speed)
        v[2:] = rng.uniform(-0.5, 0.5, model.n_posture)
        J = model.contact_point_jacobian(q)
        v[:2] -= np.linalg.solve(J[:, :2], J @ v) if mode is Mode.STANDING else [0.0, J[1] @ v]
        out.append((q, v))
    return out


def test_constraints_and_tasks_by_reference_compiled_and_in_numpy(user_folder: Path) -> None:
    rows = [
        {"class": "myrows:TorsoRateDamping", "parameters": {"kd": 5.0, "weight": 0.01}},
        {"class": "myrows:SoftHeight", "parameters": {"a_max": 2.0, "weight": 10.0}},
    ]
    config = load_config(overrides={"standing.constraints": rows, "sliding.constraints": rows[:1]})
    compiled = BalanceController(config=config, mode=Mode.STANDING)
    numpy = BalanceController(config=config, mode=Mode.STANDING, compiled_qp=False)
    assert compiled.compiled_path, compiled.compiled_path_reason
    standing = compiled.formulations[Mode.STANDING]
    assert [c.name for c, _ in standing.cost_blocks] == ["torso_rate_damping"]
    assert "height_slack" in standing.layout.blocks and standing.n_in == 3 + 1
    assert [c.name for c, _ in compiled.formulations[Mode.SLIDING].cost_blocks] == ["torso_rate_damping"]
    assert not compiled.formulations[Mode.SLIDING].in_blocks[-1][0].name == "soft_height"  # standing only
    model = compiled.model
    mg = model.total_mass * model.gravity
    for q, v in _states(model, 15, Mode.STANDING):
        compiled.reset(mode=Mode.STANDING)
        numpy.reset(mode=Mode.STANDING)
        tau_c, rec_c = compiled.step(q, v, np.array([0.0, mg]), 0.0)
        tau_n, rec_n = numpy.step(q, v, np.array([0.0, mg]), 0.0)
        assert rec_c.qp_ok and rec_n.qp_ok
        np.testing.assert_allclose(tau_c, tau_n, atol=1e-9)
        p = compiled.last_problem
        x = compiled.last_solution.x
        # the weighted task is a cost: H carries 2 w e_theta e_theta^T, g its target
        assert p.H[2, 2] == pytest.approx(2 * 0.01) and p.g[2] == pytest.approx(2 * 0.01 * 5.0 * v[2])
        # the soft row holds with its slack
        row = standing.layout.index("height_slack")
        lhs = model.com_relative_jacobian(q)[1] @ x[2 : model.nq] - x[row]
        assert lhs <= 2.0 - model.com_relative_drift(q, v)[1] + 1e-9 and x[row] >= -1e-9


def test_an_untraceable_constraint_warns_once_and_runs_in_numpy(user_folder: Path) -> None:
    config = load_config(overrides={"standing.constraints": [{"class": "myrows:Branching"}]})
    with pytest.warns(RuntimeWarning, match=r"cannot be compiled.*constraint 'branching' \(Branching\)"):
        ctrl = BalanceController(config=config, mode=Mode.STANDING)
    assert not ctrl.compiled_path
    model = ctrl.model
    q, v = _states(model, 1, Mode.STANDING)[0]
    assert ctrl.step(q, v, np.array([0.0, model.total_mass * model.gravity]), 0.0)[1].qp_ok


@pytest.mark.parametrize(
    ("entry", "message"),
    [
        ({"class": "myrows:NoSuch"}, r"standing.constraints\[0\]: 'myrows' has no attribute 'NoSuch'"),
        ({"class": "mymodule:copy_of_standing"}, r"is not a Constraint class"),
        ({"class": "myrows:TorsoRateDamping", "parameters": {"kd": 1.0}}, r"raised TypeError"),
    ],
)
def test_bad_constraints_name_the_entry(user_folder: Path, entry: dict, message: str) -> None:
    with pytest.raises(BipedSlideError, match=message):
        BalanceController(config=load_config(overrides={"standing.constraints": [entry]}))


def _user_robot(folder: Path) -> Path:
    """The child-size biped with every joint renamed, as a description of the user's own (not shipped)."""
    shipped = Path(__file__).resolve().parents[1] / "urdf"
    urdf = (shipped / "child_biped.urdf").read_text()
    for old, new in (('"theta"', '"pitch"'), ('"hip"', '"hip_pitch"'), ('"knee"', '"knee_pitch"')):
        urdf = urdf.replace(f"name={old}", f"name={new}")
    (folder / "robot.urdf").write_text(urdf)
    toml = (shipped / "child_biped.toml").read_text()
    toml = toml.replace('urdf = "child_biped.urdf"', 'urdf = "robot.urdf"')
    toml = toml.replace('name = "child_biped"', 'name = "mine"')
    toml = toml.replace('torso = "theta"', 'torso = "pitch"').replace('"hip", "knee"', '"hip_pitch", "knee_pitch"')
    toml = toml.replace('balance_joint = "hip"', 'balance_joint = "hip_pitch"').replace("\nknee = ", "\nknee_pitch = ")
    (folder / "robot.toml").write_text(toml)
    return folder / "robot.toml"


def test_a_robot_of_the_users_own_runs_and_names_the_log(user_folder: Path) -> None:
    path = _user_robot(user_folder)
    scenario = load_scenario("stand-recovery", overrides={"robot.description": str(path)})
    assert scenario["release.com_offset"] == 0.014  # the description's own value for this experiment
    run = run_scenario(scenario, "reference", duration=0.2)
    assert run.model.name == "mine" and run.model.coordinate_names[2:] == ["pitch", "hip_pitch", "knee_pitch"]
    assert run.log.fall_reason is None and all(r.qp_ok for r in run.log.records)
    from biped_slide.analysis.log import log_columns

    cols = log_columns(run.log, run.scenario, run.model)
    for name in ("tau_hip_pitch_N_m", "tau_knee_pitch_N_m", "knee_pitch_ref_rad", "pitch_rad", "hip_pitch_dot_rad_s"):
        assert name in cols, name


def test_bad_descriptions_name_what_is_wrong(tmp_path: Path) -> None:
    path = _user_robot(tmp_path)
    text = path.read_text()
    for old, new, message in [
        ('torso = "pitch"', 'torso = "hip_pitch"', r"torso joint 'hip_pitch' must be the third joint"),
        ('actuated = ["hip_pitch", "knee_pitch"]', 'actuated = ["hip_pitch", "ankle"]', r"'ankle' is not a joint"),
        ("torque_limits = [52.5, 52.5]", "torque_limits = [52.5]", r"one number per actuated joint"),
        ("\nknee_pitch = ", "\nshoulder = ", r"posture joint 'shoulder' is not a joint"),
    ]:
        bad = tmp_path / "bad.toml"
        bad.write_text(text.replace(old, new))
        with pytest.raises(BipedSlideError, match=message):
            BipedModel.from_description(bad)
    bad = tmp_path / "bad.toml"
    assert text.count("\n[departures]") == 1  # the child's, scaled
    without = re.sub(r"\n\[departures\].*?(?=\n# |\n\[)", "\n", text, flags=re.S)
    bad.write_text("departures = 3\n" + without)
    with pytest.raises(BipedSlideError, match=r"\[departures\] must be a table of dotted controller keys, got 3"):
        BipedModel.from_description(bad)


def test_the_arm_robot_has_six_coordinates_and_three_actuators() -> None:
    model = BipedModel.from_description("biped_with_arm")
    assert model.nq == 6 and model.actuation_matrix().shape == (6, 3)
    ctrl = BalanceController(model, mode=Mode.STANDING)
    assert ctrl.compiled_path and len(ctrl.posture_joints) == 2
    q, v = release_state(model, balanced_posture(model, 0.0, 0.01), 0.0)
    tau, rec = ctrl.step(q, v, np.array([0.0, model.total_mass * model.gravity]), 0.0)
    assert rec.qp_ok and tau.shape == (3,) and len(rec.posture_ref) == 2 and len(rec.slack_posture) == 2


@pytest.mark.slow
def test_from_a_folder_outside_the_repository_the_cli_runs_a_users_equation_in_both_engines(tmp_path: Path) -> None:
    (tmp_path / "mymodule.py").write_text(USER_EQUATIONS)
    exe = shutil.which("biped-slide")
    cmd = [exe] if exe else [sys.executable, "-m", "biped_slide.cli"]
    for engine in ("reference", "pybullet"):
        out = subprocess.run(
            [*cmd, "simulate", "stand-recovery", "--engine", engine, "--duration", "1.0",
             "--out", str(tmp_path / engine), "--set", "standing.equation=mymodule:copy_of_standing"],
            cwd=tmp_path, capture_output=True, text=True, timeout=600, check=False,
        )  # fmt: skip
        assert out.returncode == 0, out.stderr
        assert "no fall" in out.stdout
        assert (tmp_path / engine / "metrics.json").is_file()
    script = textwrap.dedent("""
        import numpy as np
        from biped_slide.analysis.log import read_log
        a, _ = read_log(__import__("pathlib").Path("reference/log.npz"))
        print(a["tau_hip_N_m"][-1])
    """)
    assert subprocess.run([sys.executable, "-c", script], cwd=tmp_path, capture_output=True, check=True).stdout


def _capture_point_with_velocity(symbols, omega: float = 4.35):
    """E = L_p - (m g / omega) x_com, U = -(x_com + xd_com / omega), P = m g: U has a velocity term."""
    import casadi as ca

    from biped_slide import Contact, ConvergenceEquation

    s = symbols
    L_p = s.L_c + s.m * (s.x_com * s.yd_com - s.y_com * s.xd_com)
    return ConvergenceEquation(
        "capture_velocity", s, E=L_p - s.m * s.g / omega * s.x_com, U=-(s.x_com + s.xd_com / omega),
        P=ca.SX(s.m * s.g), contact=Contact.STANDING,
    )  # fmt: skip


def test_an_equilibrium_variable_with_a_velocity_term_is_tracked_in_velocity(model: BipedModel, symbols) -> None:
    eq = _capture_point_with_velocity(symbols)
    assert eq.order == 1
    assert eq.verify(model, n_states=50).passed  # Eq. (1) holds with E's position term
    rng = np.random.default_rng(8)
    h = 1e-6
    for _ in range(5):
        qp, dqp = rng.uniform(-1.0, 1.0, 3), rng.uniform(-1.0, 1.0, 3)
        t = eq.evaluate(qp, dqp)
        # task_row = dU/d(qd_p), task_drift = dU/d(q_p) qd_p, by central differences
        row = [(eq.evaluate(qp, dqp + h * e).U - eq.evaluate(qp, dqp - h * e).U) / (2 * h) for e in np.eye(3)]
        np.testing.assert_allclose(t.task_row, row, atol=1e-7)
        drift = (eq.evaluate(qp + h * dqp, dqp).U - eq.evaluate(qp - h * dqp, dqp).U) / (2 * h)
        assert t.task_drift == pytest.approx(drift, abs=1e-7)
        e_drift = (eq.evaluate(qp + h * dqp, dqp).E - eq.evaluate(qp - h * dqp, dqp).E) / (2 * h)
        assert t.Jdot_E_dqp == pytest.approx(e_drift, rel=1e-6, abs=1e-7)  # E's change at qdd_p = 0
    from biped_slide.convergence import sliding_equation
    from biped_slide.equations import ModeEquations

    equations = ModeEquations(sliding=sliding_equation(symbols), standing=eq)
    for compiled_qp in (True, False):
        ctrl = BalanceController(model, mode=Mode.STANDING, equations=equations, compiled_qp=compiled_qp)
        assert ctrl.compiled_path is compiled_qp
        q, v = _states(model, 1, Mode.STANDING)[0]
        mg = model.total_mass * model.gravity
        _, first = ctrl.step(q, v, np.array([0.0, mg]), 0.0)
        _, rec = ctrl.step(q, v, np.array([0.0, mg]), 1e-3)
        assert first.qp_ok and rec.qp_ok and np.isnan(rec.U_ddot_ref)
        x = ctrl.last_solution.x
        terms = eq.evaluate(q[2:], v[2:])
        # the equilibrium row of the QP: dU/d(qd_p) qdd_p - delta_U = Ud_ref - dU/d(q_p) qd_p
        lhs = terms.task_row @ x[2:5] - x[ctrl.layout.index("delta_U")]
        assert lhs == pytest.approx(rec.U_dot_ref - terms.task_drift, abs=1e-9)
