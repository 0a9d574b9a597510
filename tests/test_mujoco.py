"""The MuJoCo world: the model's coordinates and dynamics, Coulomb sliding, the sensed force, terrain, falls, runs."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pinocchio as pin
import pytest

mujoco = pytest.importorskip("mujoco")

from biped_slide.controller import BalanceController, Mode  # noqa: E402
from biped_slide.errors import BipedSlideError, ModelError  # noqa: E402
from biped_slide.model import BipedModel, default_urdf_path  # noqa: E402
from biped_slide.sim import Engine, balanced_posture, release_state, run_closed_loop  # noqa: E402
from biped_slide.sim.mujoco_world import ContactSettings, MuJoCoWorld  # noqa: E402
from biped_slide.sim.runner import RunLog  # noqa: E402
from biped_slide.sim.terrain import Friction, Terrain  # noqa: E402

MU = 0.15


def _other_urdf(tmp_path: Path) -> Path:
    """Another planar robot: other masses and lengths, a full inertia, rotated placements, a hip about +y,
    an actuated arm on the torso (a branch), a telescopic shin under the calf, and a collision box on the torso."""
    text = default_urdf_path().read_text()
    edits = [
        ('<mass value="6.8"/>', '<mass value="7.9"/>'),
        (
            '<inertia ixx="0.49" ixy="0" ixz="0" iyy="0.49" iyz="0" izz="0.49"/>',
            '<inertia ixx="0.40" ixy="0.01" ixz="0.02" iyy="0.55" iyz="-0.01" izz="0.30"/>',
        ),
        (
            '<child link="thigh"/>\n    <origin xyz="0 0 0" rpy="0 0 0"/>\n    <axis xyz="0 -1 0"/>',
            '<child link="thigh"/>\n    <origin xyz="0.02 0 -0.05" rpy="0 0.3 0"/>\n    <axis xyz="0 1 0"/>',
        ),
        ('<child link="calf"/>\n    <origin xyz="0 0 -0.33" rpy="0 0 0"/>', '<child link="calf"/>\n    '
         '<origin xyz="0.01 0 -0.36" rpy="0 -0.4 0"/>'),
        (
            '<geometry><box size="0.08 0.16 0.40"/></geometry>\n    </visual>',
            '<geometry><box size="0.08 0.16 0.40"/></geometry>\n    </visual>\n    <collision>\n'
            '      <origin xyz="0 0 0.2" rpy="0 0 0"/>\n      <geometry><box size="0.08 0.16 0.40"/></geometry>\n'
            "    </collision>",
        ),
    ]  # fmt: skip
    for old, new in edits:
        assert old in text, old
        text = text.replace(old, new, 1)
    extra = """
  <link name="arm">
    <inertial>
      <origin xyz="0.1 0 0" rpy="0 0 0"/>
      <mass value="1.5"/>
      <inertia ixx="0.01" ixy="0" ixz="0" iyy="0.02" iyz="0" izz="0.01"/>
    </inertial>
  </link>
  <joint name="shoulder" type="revolute">
    <parent link="torso"/>
    <child link="arm"/>
    <origin xyz="0 0 0.35" rpy="0 0.2 0"/>
    <axis xyz="0 -1 0"/>
    <limit lower="-3" upper="3" effort="50" velocity="10"/>
  </joint>
  <link name="shin">
    <inertial>
      <origin xyz="0 0 -0.02" rpy="0 0 0"/>
      <mass value="0.5"/>
      <inertia ixx="0.001" ixy="0" ixz="0" iyy="0.001" iyz="0" izz="0.001"/>
    </inertial>
  </link>
  <joint name="telescope" type="prismatic">
    <parent link="calf"/>
    <child link="shin"/>
    <origin xyz="0 0 -0.3" rpy="0 0.2 0"/>
    <axis xyz="0.6 0 -0.8"/>
    <limit lower="-0.1" upper="0.1" effort="100" velocity="1"/>
  </joint>
</robot>"""
    text = text.replace("</robot>", extra)
    text = text.replace(
        '<parent link="calf"/>\n    <child link="foot"/>\n    <origin xyz="0 0 -0.33"',
        '<parent link="shin"/>\n    <child link="foot"/>\n    <origin xyz="0 0 -0.05"',
    )
    path = tmp_path / "other.urdf"
    path.write_text(text)
    return path


@pytest.fixture(scope="module")
def other(tmp_path_factory: pytest.TempPathFactory) -> BipedModel:
    return BipedModel(_other_urdf(tmp_path_factory.mktemp("urdf")))


def _states(model: BipedModel, seed: int, n: int, height: float = 0.0) -> list[tuple[np.ndarray, np.ndarray]]:
    rng = np.random.default_rng(seed)
    out = []
    for _ in range(n):
        q = np.concatenate([rng.uniform(-2, 2, 2) + [0.0, height], rng.uniform(-1.5, 1.5, model.nq - 2)])
        out.append((q, rng.uniform(-3, 3, model.nq)))
    return out


def _mass_matrix(world: MuJoCoWorld) -> np.ndarray:
    """MuJoCo's joint-space inertia matrix, dense (the call's signature changed in MuJoCo 4)."""
    n = world.mj_model.nv
    M = np.zeros((n, n))
    if hasattr(world.mj_data, "qM"):
        mujoco.mj_fullM(world.mj_model, M, world.mj_data.qM)
    else:
        mujoco.mj_fullM(world.mj_model, world.mj_data, M)
    return M


def _free_acceleration(model: BipedModel, q: np.ndarray, v: np.ndarray, tau: np.ndarray) -> np.ndarray:
    """Eq. (38) without contact, from Pinocchio's terms: D^-1 (B tau - C qd - G)."""
    rhs = model.actuation_matrix() @ tau - model.coriolis_vector(q, v) - model.gravity_vector(q)
    return np.linalg.solve(model.mass_matrix(q), rhs)


# ------------------------------------------------------------------------------------------- the model
@pytest.mark.parametrize("robot", ["table1", "other"])
def test_state_and_kinematics_are_the_models(model: BipedModel, other: BipedModel, robot: str) -> None:
    """q, v in and out unchanged; MuJoCo's foot, joints and foot velocity are Pinocchio's at random states."""
    m = model if robot == "table1" else other
    world = MuJoCoWorld(m, MU)
    d = world.mj_data
    for q, v in _states(m, 1, 20):
        world.reset(q, v)
        np.testing.assert_array_equal(world.q, q)
        np.testing.assert_array_equal(world.v, v)
        np.testing.assert_allclose(world.foot_centre(), m.foot_centre(q), atol=1e-12)
        lowest = world.foot_centre() - [0.0, m.foot_radius]
        np.testing.assert_allclose(lowest, m.contact_point(q), atol=1e-12)
        pin.forwardKinematics(m.model, m.data, q)
        for k, info in enumerate(m.joints):  # every hinge where Pinocchio has its joint (a slide has no point)
            if info.kind == "revolute":
                jid = mujoco.mj_name2id(world.mj_model, mujoco.mjtObj.mjOBJ_JOINT, info.name)
                np.testing.assert_allclose(d.xanchor[jid], m.data.oMi[k + 1].translation, atol=1e-12)
        vel = np.zeros(6)
        mujoco.mj_objectVelocity(world.mj_model, d, mujoco.mjtObj.mjOBJ_GEOM, world.foot_geom, vel, 0)
        centre_velocity = np.array([vel[3], vel[5]])  # [angular; linear], world frame: paper x, y = world x, z
        np.testing.assert_allclose(centre_velocity, m.contact_point_jacobian(q) @ v, atol=1e-10)
        assert abs(vel[4]) < 1e-12 and abs(vel[0]) < 1e-12 and abs(vel[2]) < 1e-12  # in the plane


@pytest.mark.parametrize("robot", ["table1", "other"])
def test_unconstrained_dynamics_are_pinocchios(model: BipedModel, other: BipedModel, robot: str) -> None:
    """In the air, MuJoCo's mass matrix and acceleration are Eq. (38)'s (no damping, armature or springs added)."""
    m = model if robot == "table1" else other
    world = MuJoCoWorld(m, MU)
    d = world.mj_data
    rng = np.random.default_rng(2)
    for q, v in _states(m, 3, 20, height=10.0):  # far above the ground
        tau = rng.uniform(-40, 40, len(m.actuated))
        world.reset(q, v)
        d.ctrl[world.actuator_ids] = tau
        mujoco.mj_forward(world.mj_model, d)
        assert d.ncon == 0
        M = _mass_matrix(world)
        np.testing.assert_allclose(M, m.mass_matrix(q), atol=1e-12)
        expected = _free_acceleration(m, q, v, tau)
        np.testing.assert_allclose(d.qacc, expected, rtol=1e-10, atol=1e-9 * np.max(np.abs(expected)))


def test_free_flight_follows_pinocchio_step_by_step(model: BipedModel) -> None:
    """200 steps of flight under constant torques: MuJoCo's semi-implicit Euler is Pinocchio's ABA integrated alike."""
    world = MuJoCoWorld(model, MU)
    q, v = _states(model, 4, 1, height=10.0)[0]
    tau = np.array([12.0, -7.0])
    world.reset(q, v)
    for _ in range(200):
        a = pin.aba(model.model, model.data, q, v, model.actuation_matrix() @ tau)
        v = v + world.dt * a
        q = q + world.dt * v
        world.step(tau)
    np.testing.assert_allclose(world.v, v, atol=1e-9)
    np.testing.assert_allclose(world.q, q, atol=1e-11)
    assert world.airborne_time == pytest.approx(0.2) and world.fall_reason() is None


def test_massless_base_links_fold_into_the_torso_body(model: BipedModel) -> None:
    """slide x, slide z and the torso hinge about URDF -y in one body; torque motors on the actuated joints only."""
    world = MuJoCoWorld(model, MU)
    m = world.mj_model
    names = [mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_JOINT, j) for j in range(m.njnt)]
    assert names == [j.name for j in model.joints]
    torso = m.jnt_bodyid[0]
    assert list(m.jnt_bodyid[:3]) == [torso] * 3 and m.body_mass[torso] == pytest.approx(15.6)
    slide, hinge = mujoco.mjtJoint.mjJNT_SLIDE, mujoco.mjtJoint.mjJNT_HINGE
    assert list(m.jnt_type) == [slide, slide, hinge, hinge, hinge]
    np.testing.assert_allclose(m.jnt_axis[:3], [[1, 0, 0], [0, 0, 1], [0, -1, 0]], atol=1e-15)
    assert not np.any(m.dof_damping) and not np.any(m.dof_armature) and not np.any(m.jnt_stiffness)
    assert not np.any(m.dof_frictionloss) and not np.any(m.jnt_limited)
    assert [m.actuator_trnid[a, 0] for a in range(m.nu)] == model.actuated
    assert np.all(m.actuator_gear[:, 0] == 1.0) and not np.any(m.actuator_ctrllimited)
    assert m.body_mass.sum() == pytest.approx(model.total_mass)


def test_mujoco_world_is_an_engine(model: BipedModel) -> None:
    world = MuJoCoWorld(model, MU)
    assert isinstance(world, Engine)
    q, v = release_state(model, balanced_posture(model, 0.0, 0.02), 0.0)
    world.reset(q, v)
    assert world.t == 0.0 and np.array_equal(world.force, np.zeros(2)) and world.mu_at_foot() == MU
    force = world.step(np.zeros(2))
    assert force.shape == (2,) and world.t == world.dt and force[1] > 0.0  # on the ground from the first step
    assert world.fall_reason() is None
    with pytest.raises(BipedSlideError, match="torque must be 2 finite numbers"):
        world.step(np.array([np.nan, 0.0]))
    with pytest.raises(BipedSlideError, match="dt must be positive"):
        MuJoCoWorld(model, MU, dt=0.0)
    with pytest.raises(BipedSlideError, match="cone must be one of"):
        ContactSettings(cone="square")
    world.close()
    world.close()  # idempotent


def test_a_foot_without_radius_is_refused(tmp_path: Path) -> None:
    path = tmp_path / "point.urdf"
    path.write_text(default_urdf_path().read_text().replace('<sphere radius="0.02"/>', '<sphere radius="0"/>'))
    with pytest.raises(ModelError, match="positive radius"):
        MuJoCoWorld(BipedModel(path), MU)


# ------------------------------------------------------------------------------------------- sliding
@pytest.fixture(scope="module")
def slide(model: BipedModel) -> RunLog:
    """The controller's balanced slide from 5 m/s on flat ground, mu = 0.15, 1.2 s."""
    world = MuJoCoWorld(model, MU)
    world.reset(*release_state(model, balanced_posture(model, 0.0, 0.0, mu=MU), 5.0))
    ctrl = BalanceController(model)
    ctrl.reset(mu=MU)
    return run_closed_loop(ctrl, world, 1.2, engine="mujoco")


def test_slide_decelerates_at_mu_g(model: BipedModel, slide: RunLog) -> None:
    """Coulomb: the foot decelerates at mu g (within 2 %), the CoM at the sensed F_x / m (within 1 %)."""
    t = slide.t
    window = (t >= 0.2) & (t <= 1.2)
    foot = np.array([model.contact_point(q)[0] for q in slide.q])
    com = np.array([model.com(q)[0] for q in slide.q])
    decel_foot = -2.0 * np.polyfit(t[window], foot[window], 2)[0]
    decel_com = -2.0 * np.polyfit(t[window], com[window], 2)[0]
    F = np.array(slide.force)
    assert decel_foot == pytest.approx(MU * model.gravity, rel=0.02)
    assert decel_com == pytest.approx(-np.mean(F[window, 0]) / model.total_mass, rel=0.01)
    assert slide.fall_reason is None


def test_sliding_friction_is_minus_mu_times_the_normal_force(model: BipedModel, slide: RunLog) -> None:
    """While sliding forward the sensed F_x = -mu F_y on every tick, F_y carries the weight, and the foot stays down."""
    F = np.array(slide.force[1:])  # force[k] is what step k-1 returned
    assert np.all(F[:, 1] > 0.0)
    np.testing.assert_allclose(F[:, 0] / F[:, 1], -MU, atol=1e-9)
    np.testing.assert_allclose(np.mean(F[:, 1]), model.total_mass * model.gravity, rtol=0.01)
    depth = -np.array([model.contact_point(q)[1] for q in slide.q])
    assert np.max(np.abs(depth)) < 1e-4  # a stiff contact: less than 0.1 mm in or out of the ground


@pytest.mark.parametrize("ground", ["plane", "boxes"])
def test_contact_force_sign_on_each_ground_shape(model: BipedModel, ground: str) -> None:
    """The force on the robot, world frame, on a plane and on boxes: F_x opposes the slide, F_x = -mu F_y."""
    terrain = Terrain.flat() if ground == "plane" else Terrain(np.array([[-20.0, 0.0], [0.0, 0.0], [40.0, 1e-12]]))
    world = MuJoCoWorld(model, MU, terrain=terrain)
    assert (world.mj_model.geom_type[list(world.ground_geoms)] == (0 if ground == "plane" else 6)).all()
    world.reset(*release_state(model, balanced_posture(model, 0.0, 0.0, mu=MU), 5.0))
    ctrl = BalanceController(model)
    ctrl.reset(mu=MU)
    log = run_closed_loop(ctrl, world, 0.4)
    F = np.array(log.force[1:])
    assert log.fall_reason is None and np.all(F[:, 0] < 0.0) and np.all(F[:, 1] > 0.0)
    np.testing.assert_allclose(F[:, 0] / F[:, 1], -MU, atol=1e-9)


def test_friction_follows_mu_along_the_ground(model: BipedModel) -> None:
    """mu is set each step from the foot's x: the sensed ratio is -mu(x) at the step's start, on a sine profile."""
    friction = Friction(0.15, 0.1, 2.0)
    terrain = Terrain.flat()
    world = MuJoCoWorld(model, friction.on(terrain), terrain=terrain)
    world.reset(*release_state(model, balanced_posture(model, 0.0, 0.0, mu=0.15), 5.0))
    ctrl = BalanceController(model)
    ctrl.reset(mu=0.15)
    log = run_closed_loop(ctrl, world, 0.5)
    mu = np.array(log.mu_true)
    for q, m in zip(log.q, mu, strict=True):
        assert m == pytest.approx(friction(model.foot_centre(q)[0]), abs=1e-12)
    F = np.array(log.force)
    assert np.ptp(mu) > 0.09  # it varied
    np.testing.assert_allclose(F[1:, 0] / F[1:, 1], -mu[:-1], atol=1e-9)


def test_the_foot_sticks_without_creep(model: BipedModel) -> None:
    """Standing: once the contact has settled (5 ms time constant), the force is inside the cone and the foot still."""
    world = MuJoCoWorld(model, MU)
    q, v = release_state(model, balanced_posture(model, 0.0, 0.0), 0.0)
    world.reset(q, v)
    ctrl = BalanceController(model, mode=Mode.STANDING)
    ctrl.reset(Mode.STANDING)
    log = run_closed_loop(ctrl, world, 0.5)
    assert log.fall_reason is None
    F = np.array(log.force[50:])
    assert np.all(np.abs(F[:, 0]) < 0.5 * MU * F[:, 1])
    x = np.array([model.contact_point(q)[0] for q in log.q[50:]])
    assert np.max(np.abs(x - x[0])) < 2e-5  # no creep (the sphere rolls by r times the calf's turn)


# ------------------------------------------------------------------------------------------- terrain
def test_trapezoid_boxes_have_the_profile_and_no_internal_edges(model: BipedModel) -> None:
    """Rays cast down across the trapezoid hit the profile's height everywhere, at the kinks too (no step, no gap)."""
    terrain = Terrain.trapezoid(1.1, 2.0, 2.0, 2.0, 3.0, 10.0)
    world = MuJoCoWorld(model, MU, terrain=terrain)
    q = np.zeros(model.nq)
    q[0] = -100.0  # the robot out of the rays' way
    world.reset(q, np.zeros(model.nq))
    m, d = world.mj_model, world.mj_data
    assert len(world.ground_geoms) == len(terrain.slopes)
    geomid = np.zeros(1, dtype=np.int32)
    kinks = np.array(terrain.kinks_x)
    end = terrain.vertices[-1, 0]
    xs = np.concatenate([np.linspace(-1.0, end - 1e-6, 1301), (kinks[:, None] + [-1e-6, 0.0, 1e-6]).ravel()])
    for x in xs:
        dist = mujoco.mj_ray(m, d, np.array([x, 0.0, 5.0]), np.array([0.0, 0.0, -1.0]), None, 1, -1, geomid)
        assert geomid[0] in world.ground_geoms
        assert 5.0 - dist == pytest.approx(terrain.height(x), abs=1e-9), x


def test_at_a_kink_the_face_nearest_the_foot_carries_the_contact(model: BipedModel) -> None:
    """Up the trapezoid: the impact at the concave kink is Coulomb in the new slope's frame (taken by the uphill face,
    not the flat box under it), and the foot leaves the convex kink at the top without an impact on the next box."""
    terrain = Terrain.trapezoid(1.1, 2.0, 2.0, 2.0, 3.0, 10.0)
    world = MuJoCoWorld(model, MU, terrain=terrain)
    world.reset(*release_state(model, balanced_posture(model, 0.0, 0.0, mu=MU), 5.0))
    ctrl = BalanceController(model)
    ctrl.reset(mu=MU)
    log = run_closed_loop(ctrl, world, 0.8)
    assert log.fall_reason is None
    t, F = log.t, np.array(log.force)
    x = np.array([model.foot_centre(q)[0] for q in log.q])
    up = np.flatnonzero((x > terrain.kinks_x[0] + 0.01) & (x < terrain.kinks_x[1] - 0.01) & (F[:, 1] > 0.0))
    a = math.radians(10.0)
    f_n = -math.sin(a) * F[up, 0] + math.cos(a) * F[up, 1]
    f_t = math.cos(a) * F[up, 0] + math.sin(a) * F[up, 1]
    assert t[up[0]] < 0.24  # the foot on the uphill from the kink on
    np.testing.assert_allclose(f_t / f_n, -MU, atol=1e-9)
    top = (t > 0.7) & (t < 0.8)
    mg = model.total_mass * model.gravity
    assert np.max(F[top, 1]) < 1.2 * mg  # no impact at the top
    assert np.any(top & (F[:, 1] == 0.0))  # the foot flies off the convex kink


# ------------------------------------------------------------------------------------------- falls
def test_falls(model: BipedModel, other: BipedModel) -> None:
    """The torso beyond 90 degrees, a link's collision box on the ground, a flight beyond max_airborne."""
    world = MuJoCoWorld(model, MU, max_airborne=0.05)
    q, v = release_state(model, balanced_posture(model, 0.0, 0.0), 0.0)
    q[2] = 1.7
    world.reset(q, v)
    assert world.fall_reason() == "torso beyond 90 degrees"
    q, v = release_state(model, balanced_posture(model, 0.0, 0.0), 0.0)
    q[1] += 1.0
    world.reset(q, v)
    for _ in range(40):
        world.step(np.zeros(2))
    assert world.fall_reason() is None
    for _ in range(20):
        world.step(np.zeros(2))
    assert world.fall_reason() == "foot off the ground for more than 0.05 s"
    # the other robot's torso carries a collision box: lay it on the ground
    lying = MuJoCoWorld(other, MU)
    q = np.zeros(other.nq)
    q[2] = 1.5  # torso tilted back, nearly flat
    q[1] = 0.035  # its box's lower edge just below the ground
    lying.reset(q, np.zeros(other.nq))
    lying.step(np.zeros(len(other.actuated)))
    assert lying.fall_reason() == "geom(s) ['torso_collision_0'] touching the ground"


def test_a_joint_below_the_ground_is_a_fall(model: BipedModel) -> None:
    world = MuJoCoWorld(model, MU)
    q, v = release_state(model, balanced_posture(model, 0.0, 0.0), 0.0)
    q[1] -= 0.5  # the whole robot half a metre down: the knee and the hip under the ground
    world.reset(q, v)
    assert world.fall_reason().startswith("joint ") and world.fall_reason().endswith("below the ground")


# ------------------------------------------------------------------------------------------- runs
def test_same_inputs_give_the_same_log(model: BipedModel) -> None:
    """Determinism: the same release (seeded perturbation) on the trapezoid logs the same bits; another one differs."""
    terrain = Terrain.trapezoid(0.2, 2.0, 2.0, 2.0, 3.0, 10.0)

    def run(seed: int) -> RunLog:
        posture = balanced_posture(model, 0.0, 0.0, mu=MU)
        posture = posture + np.random.default_rng(seed).normal(0.0, 0.01, size=3)
        world = MuJoCoWorld(model, MU, terrain=terrain)
        world.reset(*release_state(model, posture, 5.0))
        ctrl = BalanceController(model)
        ctrl.reset(mu=MU)
        return run_closed_loop(ctrl, world, 0.3)

    a, b, c = run(3), run(3), run(4)
    for name in ("q", "v", "force", "mu_true"):
        np.testing.assert_array_equal(np.array(getattr(a, name)), np.array(getattr(b, name)))
    np.testing.assert_array_equal(a.column("tau"), b.column("tau"))
    assert not np.array_equal(np.array(a.q), np.array(c.q))


def test_report_has_a_mujoco_column_and_the_agreement_table(tmp_path: Path) -> None:
    """reproduce's report: a column per engine, and per scenario the engines side by side with their spread."""
    from biped_slide.analysis.report import agreement_table, write_report

    def metrics(engine: str, stop: float, torso: float, up: float) -> dict:
        return {"engine": engine, "section": "4.1", "fell": False, "stop_time_s": stop, "max_abs_torso_deg": torso,
                "mu_est_uphill": up, "mu_est_downhill": None if engine == "reference" else -0.02,
                "max_u_error_m": 0.1}  # fmt: skip

    engines = ("pybullet", "reference", "mujoco")
    per = {e: metrics(e, 3.0 + k, 50.0 + k, 0.33 + 0.001 * k) for k, e in enumerate(engines)}
    table = agreement_table(per)
    heads = "stop time [s] | torso peak [deg] | mu* uphill | mu* downhill | max U error [m]"
    assert table[0] == f"| engine | fell | {heads} |"
    assert table[2] == "| pybullet | no | 3 | 50 | 0.33 | -0.02 | 0.1 |"
    assert table[3] == "| reference | no | 4 | 51 | 0.331 | n/a | 0.1 |"
    assert table[-1] == "| spread (max - min) | | 2 | 2 | 0.002 | 0 | 0 |"
    report = write_report(tmp_path, {"trapezoid": per}).read_text()
    assert " | ".join(f"ours, {e} | diff, {e}" for e in engines) in report
    assert "### Agreement across engines, trapezoid\n\n" + "\n".join(table) in report
    assert "(trapezoid/mujoco/torso.png)" in report


@pytest.mark.slow
@pytest.mark.parametrize("name", ["trapezoid", "sine-friction", "stand-recovery"])
def test_the_scenarios_run_without_a_fall_in_mujoco(tmp_path: Path, name: str) -> None:
    """The paper's three experiments, 10 s each, with the controller's parameters unchanged."""
    from biped_slide.analysis.log import log_columns
    from biped_slide.analysis.metrics import compute_metrics
    from biped_slide.scenario import load_scenario, run_scenario

    run = run_scenario(load_scenario(name), "mujoco", workdir=tmp_path)
    cols = log_columns(run.log, run.scenario, run.model)
    m = compute_metrics(run.log, run.scenario, cols)
    assert not m["fell"] and m["duration_s"] == pytest.approx(10.0) and m["qp_failures"] == 0
    assert abs(m["final_torso_deg"]) < 2.0
    if name == "stand-recovery":
        assert m["foot_slip_m"] < 0.01 and m["friction_cone_violations"] == 0
        assert 40.0 < m["max_abs_torso_deg"] < 85.0
    else:
        assert 3.0 < m["stop_time_s"] < 4.5 and cols["mode"][-1] == "standing"
    if name == "sine-friction":
        assert m["max_abs_torso_sliding_deg"] < 30.0 and m["mu_est_rmse"] < 0.02
        assert np.all(cols["in_contact"][1:])
    if name == "trapezoid":
        up = math.tan(math.atan(0.15) + math.radians(10.0))
        down = math.tan(math.atan(0.15) - math.radians(10.0))
        assert m["mu_est_uphill"] == pytest.approx(up, abs=0.005)
        assert m["mu_est_downhill"] == pytest.approx(down, abs=0.005)
        assert m["max_abs_torso_deg"] < 60.0 and 0.0 < m["airborne_s"] < 0.3
