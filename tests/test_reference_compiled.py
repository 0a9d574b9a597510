"""The compiled reference step against its Python twin, and the external force against Pinocchio.

The two backends of :class:`~biped_slide.sim.reference.ReferenceSimulator`
run the same physics, the compiled one in ``reference.c`` with the
generated model terms, the Python one with NumPy and Pinocchio.  They agree
to rounding, not bit for bit: NumPy's ``linalg.solve`` is LAPACK's LU
(blocked, with FMA kernels) where ``reference.c`` eliminates in plain C, a
NumPy matrix product may use FMA where C adds in order, Pinocchio's foot
centre differs from the generated one in the last bits, and Python's
``math.hypot`` (correctly rounded) differs from C's ``hypot`` by one unit in
the last place in about 1 case in 400.  Each of these is ~1e-16 relative;
through the contact system a step's velocities agree to ~1e-15 and its
contact force to ~1e-13 (relative to 1 + the largest entry; measured over
these tests), within the bound of 1e-12 used below.  Closed loops then agree
as far as the controller's QP keeps the same active sets.
"""

from __future__ import annotations

import math
import warnings

import numpy as np
import pinocchio as pin
import pytest

from biped_slide.conventions import PLANE
from biped_slide.errors import BipedSlideError
from biped_slide.model import N_BASE, BipedModel
from biped_slide.providers import compiled_provider
from biped_slide.sim import reference
from biped_slide.sim.reference import IMPACT_SPEED, ReferenceSimulator
from biped_slide.sim.terrain import Friction, Terrain

MU = 0.15
TOL = 1e-12


@pytest.fixture(scope="module")
def provider(model: BipedModel):
    return compiled_provider(model, ())


@pytest.fixture(scope="module")
def trapezoid() -> Terrain:
    return Terrain.trapezoid(1.1, 2.0, 2.0, 2.0, 30.0, 10.0)


def _pair(model, provider, mu=MU, terrain=None, **kw) -> tuple[ReferenceSimulator, ReferenceSimulator]:
    py = ReferenceSimulator(model, mu, terrain=terrain, provider=provider, backend="python", **kw)
    cc = ReferenceSimulator(model, mu, terrain=terrain, backend="compiled", **kw)
    assert py.backend == "python" and cc.backend == "compiled"
    return py, cc


def _posture(rng: np.random.Generator) -> np.ndarray:
    return np.array([rng.uniform(-0.5, 0.5), rng.uniform(-0.8, 0.8), rng.uniform(-2.0, -0.4)])


def _state_at(model, terrain, rng, centre, cdot, v_scale=1.0) -> tuple[np.ndarray, np.ndarray]:
    """(q, v) with a random posture, the foot sphere's centre at ``centre`` moving at ``cdot``."""
    q = np.concatenate([[0.0, 0.0], _posture(rng)])
    c0 = model.foot_centre(q)
    q[:N_BASE] = np.asarray(centre) - c0  # the base is the two prismatic joints along x and z
    v = np.concatenate([[0.0, 0.0], rng.uniform(-v_scale, v_scale, model.nq - N_BASE)])
    J = model.contact_point_jacobian(q)
    v[:N_BASE] = np.asarray(cdot) - J[:, N_BASE:] @ v[N_BASE:]
    return q, v


class _Spy:
    """Counts the Python twin's impulses (stop or not) and lift-offs."""

    def __init__(self, sim: ReferenceSimulator) -> None:
        self.impulses: list[bool] = []
        self.lift_offs = 0
        impulse, lift_off = sim._impulse, sim._lift_off

        def _impulse(terms, g, stop):
            self.impulses.append(bool(stop))
            return impulse(terms, g, stop)

        def _lift_off(rhs, D):
            self.lift_offs += 1
            return lift_off(rhs, D)

        sim._impulse, sim._lift_off = _impulse, _lift_off


def _agree(py: ReferenceSimulator, cc: ReferenceSimulator, tol: float = TOL) -> None:
    scale_q = 1.0 + np.max(np.abs(py.q))
    scale_v = 1.0 + np.max(np.abs(py.v))
    scale_f = 1.0 + np.max(np.abs(py.force))
    assert np.max(np.abs(cc.q - py.q)) <= tol * scale_q, (cc.q - py.q).tolist()
    assert np.max(np.abs(cc.v - py.v)) <= tol * scale_v, (cc.v - py.v).tolist()
    assert np.max(np.abs(cc.force - py.force)) <= tol * scale_f, (cc.force - py.force).tolist()
    a, b = cc.contact, py.contact
    assert (a.sticking, a.airborne, a.lifted) == (b.sticking, b.airborne, b.lifted)
    if b.sticking:
        np.testing.assert_allclose(a.anchor, b.anchor, rtol=0.0, atol=TOL)
    elif not b.airborne:  # the slide direction is not used while sticking or in flight (at rest its sign is rounding's)
        assert a.direction == b.direction
    assert cc.mu_at_foot() == pytest.approx(py.mu_at_foot(), rel=1e-15, abs=1e-15)
    assert cc.airborne_time == py.airborne_time and cc.t == py.t
    assert cc.fall_reason() == py.fall_reason()


def _run_phase(model, provider, terrain, make_state, expect, n=6, seed=0, steps=1, tau_scale=5.0, mu=MU):
    """Step both backends from ``n`` seeded states; ``expect(spy, py_before, py)`` says the phase happened."""
    rng = np.random.default_rng(seed)
    py, cc = _pair(model, provider, mu=mu, terrain=terrain)
    spy = _Spy(py)
    hits = 0
    for _ in range(20 * n):
        q, v = make_state(rng)
        tau = rng.uniform(-tau_scale, tau_scale, 2)
        py.reset(q, v)
        cc.reset(q, v)
        _agree(py, cc)
        before = py.contact
        before = reference.ContactState(before.sticking, before.direction, before.anchor, before.airborne)
        at_vertex = py._ground().at_vertex
        spy.impulses.clear()
        spy.lift_offs = 0
        for _ in range(steps):
            np.testing.assert_array_equal(py.step(tau), py.force)
            cc.step(tau)
        _agree(py, cc)
        if expect(spy, before, py, at_vertex):
            hits += 1
            if hits == n:
                return
    pytest.fail(f"only {hits} of {n} states showed the phase")


def _on_flat(model, rng, speed, gap=0.0, down=0.0):
    r = model.foot_radius
    return _state_at(model, None, rng, [rng.uniform(-1, 1), r + gap], [speed, down])


def test_sliding_step(model, provider) -> None:
    def state(rng):
        return _on_flat(model, rng, rng.choice([-1, 1]) * rng.uniform(0.3, 3.0))

    def expect(spy, before, py, _v):
        return not before.sticking and not before.airborne and not py.contact.airborne and not spy.impulses

    _run_phase(model, provider, None, state, expect)


def test_sticking_step(model, provider) -> None:
    def state(rng):
        return _on_flat(model, rng, 0.0)

    def expect(spy, before, py, _v):
        return before.sticking and py.contact.sticking and not spy.impulses

    _run_phase(model, provider, None, state, expect, tau_scale=1.0)


def test_sticking_that_slips(model, provider) -> None:
    def state(rng):
        return _on_flat(model, rng, 0.0)

    def expect(spy, before, py, _v):
        return before.sticking and not py.contact.sticking and not py.contact.airborne

    _run_phase(model, provider, None, state, expect, tau_scale=60.0, mu=0.05)


def test_flight_step(model, provider) -> None:
    def state(rng):
        return _on_flat(model, rng, rng.uniform(-2, 2), gap=0.2, down=rng.uniform(0.0, 1.0))

    def expect(spy, before, py, _v):
        return before.airborne and py.contact.airborne and py.airborne_time == py.dt

    _run_phase(model, provider, None, state, expect)


def test_lift_off(model, provider) -> None:
    def state(rng):
        return _on_flat(model, rng, rng.uniform(-2, 2), down=0.0)

    def expect(spy, before, py, _v):
        return not before.airborne and spy.lift_offs > 0 and py.contact.lifted

    _run_phase(model, provider, None, state, expect, tau_scale=150.0)


def test_touchdown_impact(model, provider) -> None:
    def state(rng):
        return _on_flat(model, rng, rng.uniform(-2, 2), gap=2e-5, down=-rng.uniform(0.4, 1.0))

    def expect(spy, before, py, _v):
        return before.airborne and not py.contact.airborne and spy.impulses and not spy.impulses[0]

    _run_phase(model, provider, None, state, expect)


def test_slide_that_stops(model, provider) -> None:
    def state(rng):
        return _on_flat(model, rng, rng.choice([-1, 1]) * rng.uniform(1e-5, 4e-4), gap=0.0)

    def expect(spy, before, py, _v):
        return not before.sticking and not before.airborne and py.contact.sticking and True in spy.impulses

    _run_phase(model, provider, None, state, expect, tau_scale=0.5)


def test_convex_kink_arc(model, provider, trapezoid) -> None:
    """Over the top of the uphill the nearest ground point is the kink and the centre follows an arc around it."""
    r = model.foot_radius
    a = math.radians(10.0)
    k = 2  # the vertex at the top of the uphill (behind, release point, foot of the hill, top)
    vx, vz = trapezoid.vertices[k + 1]
    n_up, n_top = np.array([-math.sin(a), math.cos(a)]), np.array([0.0, 1.0])

    def state(rng):
        w = rng.uniform(0.2, 0.8)
        n = (1 - w) * n_up + w * n_top
        n /= np.linalg.norm(n)
        return _state_at(model, trapezoid, rng, [vx, vz] + r * n, rng.uniform(1.0, 4.0) * np.array([n[1], -n[0]]))

    def expect(spy, before, py, at_vertex):
        return at_vertex and not before.airborne and not spy.impulses

    _run_phase(model, provider, trapezoid, state, expect, tau_scale=1.0)


def test_impact_with_a_steeper_face(model, provider, trapezoid) -> None:
    """Sliding into the foot of the uphill (a concave kink): the new face is met with an impulse."""
    r = model.foot_radius
    a = math.radians(10.0)
    x_k = trapezoid.vertices[2, 0]

    def state(rng):
        speed = rng.uniform(2.0, 5.0)
        x = x_k - r * math.tan(a / 2) - rng.uniform(0.1, 0.9) * speed * 1e-3
        return _state_at(model, trapezoid, rng, [x, r], [speed, 0.0], v_scale=0.3)

    def expect(spy, before, py, _v):
        return not before.airborne and spy.impulses and py.contact.airborne is False and py._ground().normal[0] < 0

    _run_phase(model, provider, trapezoid, state, expect, tau_scale=1.0)


def test_terrain_query_and_friction_in_c(model, provider, trapezoid) -> None:
    """reference.c's nearest ground point, height and mu(s) against Terrain and Friction."""
    friction = Friction(0.15, 0.1, 2.0, 0.3)
    sim = ReferenceSimulator(model, friction, terrain=trapezoid, backend="compiled")
    engine = sim._engine
    rng = np.random.default_rng(3)
    along = friction.on(trapezoid)
    kinks = trapezoid.vertices[1:-1]
    points = [rng.uniform([-25, -0.5], [40, 1.0]) for _ in range(300)]
    points += [kinks[rng.integers(len(kinks))] + rng.normal(0.0, 0.03, 2) for _ in range(300)]
    slopes = trapezoid.slopes
    convex = trapezoid.vertices[1:-1][slopes[:-1] > slopes[1:] + 1e-12]  # the tops of the uphill and the downhill
    assert len(convex) == 2
    points += [convex[k % 2] + [0.0, rng.uniform(1e-3, 0.05)] for k in range(100)]
    vertex_hits = 0
    for c in points:
        point, normal, distance, at_vertex, mu = engine.closest(c)
        want = trapezoid.closest(c)
        np.testing.assert_allclose(point, want.point, rtol=0, atol=1e-15)
        np.testing.assert_allclose(normal, want.normal, rtol=0, atol=1e-15)
        assert distance == pytest.approx(want.distance, rel=1e-15, abs=1e-17)
        assert at_vertex == want.at_vertex
        vertex_hits += at_vertex
        assert mu == pytest.approx(along(float(c[0])), rel=1e-15)
        assert engine.height(c[0]) == trapezoid.height(float(c[0]))
    assert vertex_hits >= 50  # straight above the top of the downhill the flat top is as near as the kink


def test_sine_friction_along_a_hill_steps_alike(model, provider, trapezoid) -> None:
    """mu(s) along the slope (the arc length of the trapezoid), sliding up the hill for 50 ms."""
    friction = Friction(0.2, 0.1, 1.5, 0.7)
    py, cc = _pair(model, provider, mu=friction, terrain=trapezoid)
    rng = np.random.default_rng(5)
    a = math.radians(10.0)
    x = trapezoid.vertices[2, 0] + 0.5
    c = np.array([x, math.tan(a) * 0.5]) + model.foot_radius * np.array([-math.sin(a), math.cos(a)])
    q, v = _state_at(model, trapezoid, rng, c, 3.0 * np.array([math.cos(a), math.sin(a)]), v_scale=0.2)
    for sim in (py, cc):
        sim.reset(q, v)
    mus = []
    for _ in range(50):
        tau = np.array([2.0, -1.0])
        py.step(tau)
        cc.step(tau)
        mus.append(py.mu_at_foot())
    _agree(py, cc, tol=1e-11)
    assert np.ptp(mus) > 0.005  # mu changed under the sliding foot


# ------------------------------------------------------------------ external force
def _pinocchio_point_jacobian(model: BipedModel, link: str, point: np.ndarray, q: np.ndarray) -> np.ndarray:
    """J (2 x nq) of a point of a link, from Pinocchio's frame Jacobian of a frame added there."""
    m = pin.Model(model.model)
    parent = m.getFrameId(link)
    f = m.frames[parent]
    placement = f.placement * pin.SE3(np.eye(3), np.asarray(point, float))
    fid = m.addFrame(pin.Frame("pushed", f.parentJoint, parent, placement, pin.FrameType.OP_FRAME))
    d = m.createData()
    pin.computeJointJacobians(m, d, q)
    pin.updateFramePlacements(m, d)
    return PLANE @ pin.getFrameJacobian(m, d, fid, pin.LOCAL_WORLD_ALIGNED)[:3]


@pytest.mark.parametrize("link", ["torso", "thigh", "calf", "foot"])
def test_external_force_is_J_transpose_f(model, provider, link) -> None:
    rng = np.random.default_rng(11)
    py, cc = _pair(model, provider)
    for _ in range(5):
        q, v = _on_flat(model, rng, 1.0)
        point, force = rng.uniform(-0.2, 0.2, 3), rng.uniform(-50, 50, 2)
        for sim in (py, cc):
            sim.reset(q, v)
            assert not np.any(sim.external_generalized_force())
            sim.apply_external_force(link, point, force)
        want = _pinocchio_point_jacobian(model, link, point, q).T @ force
        np.testing.assert_allclose(py.external_generalized_force(), want, rtol=0, atol=1e-12)
        np.testing.assert_allclose(cc.external_generalized_force(), want, rtol=0, atol=1e-12)


def test_external_force_changes_the_motion_as_pinocchio_aba_says(model, provider) -> None:
    """In flight, one substep: the push changes qdd by D^-1 J_p^T f; Pinocchio's ABA with the force as fext."""
    rng = np.random.default_rng(12)
    py, cc = _pair(model, provider, substeps=1)
    link, point, force = "thigh", np.array([0.03, 0.0, -0.1]), np.array([40.0, -25.0])
    q, v = _on_flat(model, rng, 0.5, gap=0.3, down=0.2)
    m, d = model.model, model.model.createData()
    frame = m.frames[m.getFrameId(link)]
    tau = np.array([3.0, -2.0])
    pin.forwardKinematics(m, d, q)
    oMi = d.oMi[frame.parentJoint]
    f3 = np.array([force[0], 0.0, force[1]])  # paper plane (x, y) = URDF (x, z)
    f_local = oMi.rotation.T @ f3
    lever = frame.placement.act(point)  # in the joint's frame
    fext = [pin.Force.Zero() for _ in range(m.njoints)]
    fext[frame.parentJoint] = pin.Force(f_local, np.cross(lever, f_local))
    tau_full = model.actuation_matrix() @ tau
    dqdd_want = pin.aba(m, d, q, v, tau_full, pin.StdVec_Force(fext)) - pin.aba(m, d, q, v, tau_full)
    for sim in (py, cc):
        sim.reset(q, v)
        sim.step(tau)
        v_free = sim.v.copy()
        sim.reset(q, v)
        sim.apply_external_force(link, point, force)
        sim.step(tau)
        np.testing.assert_allclose((sim.v - v_free) / sim.h, dqdd_want, rtol=1e-9, atol=1e-9)
    _agree(py, cc)


def test_external_force_holds_until_cleared_and_reset_removes_it(model, provider) -> None:
    py, cc = _pair(model, provider)
    rng = np.random.default_rng(13)
    q, v = _on_flat(model, rng, 2.0)
    for sim in (py, cc):
        sim.reset(q, v)
        sim.apply_external_force("torso", [0.0, 0.0, 0.3], [30.0, 0.0])
    for _ in range(20):
        py.step(np.zeros(2))
        cc.step(np.zeros(2))
    _agree(py, cc)
    assert np.any(cc.external_generalized_force())
    for sim in (py, cc):
        sim.clear_external_force()
        assert not np.any(sim.external_generalized_force())
        sim.apply_external_force("calf", [0.0, 0.0, -0.1], [0.0, 10.0])
        sim.reset(q, v)
        assert not np.any(sim.external_generalized_force())


# ------------------------------------------------------------------ closed loop and scenarios
def _closed_loop(model, backend, case, duration):
    from biped_slide.config import load_config
    from biped_slide.controller import BalanceController, Mode
    from biped_slide.sim import balanced_posture, release_state, run_closed_loop

    mode = Mode.STANDING if case == "stand" else Mode.SLIDING
    posture = balanced_posture(model, 0.0, 0.02 if case == "stand" else 0.0, mu=0.0 if case == "stand" else MU)
    q, v = release_state(model, posture, 0.0 if case == "stand" else 5.0)
    if case == "slide":
        v[2] = 0.5  # a torso rate at release
    terrain = Terrain.trapezoid(1.1, 2.0, 2.0, 2.0, 30.0, 10.0) if case == "trapezoid" else None
    mu = Friction(0.15, 0.1, 2.0, 0.0) if case == "sine" else MU
    ctrl = BalanceController(model, load_config(), mode=mode)
    ctrl.reset(mode=mode, mu=MU if mode is Mode.SLIDING else None)
    sim = ReferenceSimulator(model, mu, terrain=terrain, backend=backend)
    sim.reset(q, v)
    return run_closed_loop(ctrl, sim, duration)


def _loops_agree(a, b) -> None:
    assert len(a.records) == len(b.records) and a.fall_reason == b.fall_reason
    assert [r.mode for r in a.records] == [r.mode for r in b.records]
    assert max(np.max(np.abs(x - y)) for x, y in zip(a.q, b.q, strict=True)) < 1e-11
    assert max(np.max(np.abs(x - y)) for x, y in zip(a.v, b.v, strict=True)) < 1e-9
    assert max(np.max(np.abs(x - y)) for x, y in zip(a.force, b.force, strict=True)) < 1e-7  # N, of ~300
    taus = [np.abs(np.subtract(x.tau, y.tau)) for x, y in zip(a.records, b.records, strict=True)]
    assert np.max(taus) < 1e-7  # N m


@pytest.mark.slow  # about 3 s with the first controller's build
def test_closed_loop_agrees_and_is_bit_identical(model) -> None:
    """The controller in both backends, 50 ms of sliding; the compiled run twice gives the same bits."""
    a = _closed_loop(model, "python", "slide", 0.05)
    b = _closed_loop(model, "compiled", "slide", 0.05)
    _loops_agree(a, b)
    c = _closed_loop(model, "compiled", "slide", 0.05)
    assert [r.as_dict() for r in b.records] == [r.as_dict() for r in c.records]
    assert all(np.array_equal(x, y) for x, y in zip(b.q, c.q, strict=True))
    assert all(np.array_equal(x, y) for x, y in zip(b.force, c.force, strict=True))


@pytest.mark.slow
@pytest.mark.parametrize("case", ["slide", "stand", "trapezoid", "sine"])
def test_closed_loops_agree_for_half_a_second(model, case) -> None:
    """Sliding on flat ground (a torso rate at release), standing recovery, the trapezoid (the foot meets the
    uphill at 0.23 s and flies over its top at 0.75 s... within 0.5 s: the first impact), the sine friction."""
    _loops_agree(_closed_loop(model, "python", case, 0.5), _closed_loop(model, "compiled", case, 0.5))


#: Metrics that are not the physics: the solver's largest iteration count (an integer that a rounding-level
#: change of one tick's QP can move, 16 against 9 on the trapezoid), the timings, and the loop that ran (the
#: compiled backend's in C, the Python backend's in Python).
NOT_PHYSICS = ("qp_proxsuite_iterations_max", "realtime_factor", "wall_time_s", "loop")


def _three_digits(x: object) -> object:
    if isinstance(x, list):
        return [_three_digits(y) for y in x]
    if isinstance(x, dict):
        return {k: _three_digits(y) for k, y in x.items()}
    if isinstance(x, float) and math.isfinite(x):
        return float(f"{x:.3g}")
    return x


@pytest.mark.slow
@pytest.mark.parametrize("name", ["trapezoid", "sine-friction", "stand-recovery"])
def test_scenario_metrics_agree_to_the_reports_precision(model, name, monkeypatch, tmp_path) -> None:
    """The shipped scenarios (10 s each) in both backends: every metric of the report to 3 significant digits.

    The torso's final angle, a fraction of a degree, to 0.005 degrees: after the trapezoid's stop the foot creeps
    (the standing cone after a slide, controller.friction.slid_mu) and the backends' stick-slip switches can fall
    a tick apart (0.269 and 0.268 degrees at 10 s).
    """
    from biped_slide.analysis.log import log_columns
    from biped_slide.analysis.metrics import compute_metrics
    from biped_slide.scenario import load_scenario, run_scenario

    metrics = {}
    for backend in ("compiled", "python"):
        monkeypatch.setattr(reference, "DEFAULT_BACKEND", backend)
        run = run_scenario(load_scenario(name), "reference", workdir=tmp_path)
        assert run.log.fall_reason is None
        metrics[backend] = compute_metrics(run.log, run.scenario, log_columns(run.log, run.scenario, run.model))
    finals = [m.pop("final_torso_deg") for m in metrics.values()]
    assert finals[0] == pytest.approx(finals[1], abs=0.005)
    a, b = ({k: _three_digits(v) for k, v in m.items() if k not in NOT_PHYSICS} for m in metrics.values())
    assert a.keys() == b.keys()
    for key in a:  # to 3 significant digits: one unit of the third (a value on a rounding edge may round apart)
        x, y = a[key], b[key]
        if isinstance(x, float) and isinstance(y, float) and math.isfinite(x):
            assert abs(x - y) <= 1.01 * 10 ** (math.floor(math.log10(max(abs(x), 1e-12))) - 2), (key, x, y)
        else:
            assert x == y, (key, x, y)
    assert metrics["compiled"]["realtime_factor"] > 5 * metrics["python"]["realtime_factor"]


# ------------------------------------------------------------------ errors and choice of backend
def test_bad_inputs_name_the_value(model, provider) -> None:
    with pytest.raises(BipedSlideError, match=r"backend must be one of .*'fast'"):
        ReferenceSimulator(model, MU, backend="fast")
    with pytest.raises(BipedSlideError, match=r"mu must be finite and >= 0, got -0.1"):
        ReferenceSimulator(model, -0.1)
    with pytest.raises(BipedSlideError, match=r"mu must be a number.*'high'"):
        ReferenceSimulator(model, "high")
    with pytest.raises(BipedSlideError, match=r"substeps must be an integer >= 1, got 2.5"):
        ReferenceSimulator(model, MU, substeps=2.5)
    with pytest.raises(BipedSlideError, match=r"baumgarte must be a positive time constant in s, got 0.0"):
        ReferenceSimulator(model, MU, baumgarte=0.0)
    for sim in _pair(model, provider):
        q, v = _on_flat(model, np.random.default_rng(0), 1.0)
        sim.reset(q, v)
        with pytest.raises(BipedSlideError, match=r"torque must be finite, got \[nan, 0.0\]"):
            sim.step(np.array([np.nan, 0.0]))
        with pytest.raises(BipedSlideError, match=r"torque must have shape \(2,\), got \[1.0, 2.0, 3.0\]"):
            sim.step(np.array([1.0, 2.0, 3.0]))
        with pytest.raises(BipedSlideError, match=r"torque must have shape \(2,\), got 1.0"):
            sim.step(1.0)
        assert sim.t == 0.0  # nothing advanced
        np.testing.assert_array_equal(sim.q, q)
        if sim.backend == "compiled":
            with pytest.raises(ValueError, match="read-only"):  # the C step's buffer: change the state with reset
                sim.q[0] = 1.0
        with pytest.raises(BipedSlideError, match=r"no link 'arm'.*\['base_x_link', 'base_z_link', 'torso'"):
            sim.apply_external_force("arm", np.zeros(3), np.zeros(2))
        with pytest.raises(BipedSlideError, match=r"point must be 3 finite numbers, got \[0.0, 0.1\]"):
            sim.apply_external_force("torso", [0.0, 0.1], np.zeros(2))
        with pytest.raises(BipedSlideError, match=r"force must be 2 finite numbers, got \[1.0, inf\]"):
            sim.apply_external_force("torso", np.zeros(3), [1.0, math.inf])


def test_backend_choice_and_fallback(model, provider) -> None:
    assert ReferenceSimulator(model, MU, provider=provider).backend == "compiled"
    assert ReferenceSimulator(model, Friction(0.15, 0.1)).backend == "compiled"
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # auto with a Python function: the Python backend, silently
        assert ReferenceSimulator(model, lambda x: 0.1 + 0.01 * x, provider=provider).backend == "python"
    with pytest.warns(RuntimeWarning, match="mu is a Python function.*using the Python backend"):
        sim = ReferenceSimulator(model, lambda x: 0.2, provider=provider, backend="compiled")
    assert sim.backend == "python"


def test_same_inputs_bit_identical(model, trapezoid) -> None:
    """The compiled backend is deterministic: the same run twice gives the same bits."""
    rng = np.random.default_rng(21)
    q, v = _state_at(model, trapezoid, rng, [0.9, model.foot_radius], [4.0, 0.0], v_scale=0.2)
    taus = rng.uniform(-5, 5, (400, 2))
    runs = []
    for _ in range(2):
        sim = ReferenceSimulator(model, Friction(0.15, 0.05), terrain=trapezoid, backend="compiled")
        sim.reset(q, v)
        runs.append(np.array([np.concatenate([sim.step(tau), sim.q, sim.v]) for tau in taus]))
    assert np.array_equal(runs[0], runs[1])
    assert np.all(np.isfinite(runs[0]))


def test_the_constants_are_the_python_backends(model, provider) -> None:
    """The compiled step takes the Python module's IMPACT_SPEED, Baumgarte gains, step and fall rule as data."""
    py, cc = _pair(model, provider, dt=2e-3, substeps=7, baumgarte=0.02, max_airborne=0.25)
    s = cc._engine.s
    assert s.impact_speed == IMPACT_SPEED == 0.05
    assert (
        (s.kp, s.kd, s.h, s.dt, s.substeps)
        == (py.kp, py.kd, py.h, py.dt, py.substeps)
        == (2500.0, 100.0, 2e-3 / 7, 2e-3, 7)
    )
    assert (s.max_airborne, s.r, s.theta_index) == (0.25, model.foot_radius, N_BASE)


def test_without_a_compiler_the_python_backend_runs_with_a_warning(model, provider, monkeypatch) -> None:
    monkeypatch.setattr(reference.build, "find_compiler", lambda cc=None: None)
    with pytest.warns(RuntimeWarning, match="no C compiler found; using the Python backend"):
        sim = ReferenceSimulator(model, MU, provider=provider)
    assert sim.backend == "python"


def test_generated_kinematics_against_pinocchio(model) -> None:
    """reference_kinematics (foot centre, joints) and reference_push (the point) against Pinocchio's placements."""
    from biped_slide.sim.reference_compiled import joint_of_link

    cc = ReferenceSimulator(model, MU, backend="compiled")
    engine = cc._engine
    rng = np.random.default_rng(17)
    m, d = model.model, model.model.createData()
    for _ in range(20):
        q = np.concatenate([rng.uniform(-2, 2, 2), rng.uniform(-1.5, 1.5, model.nq - N_BASE)])
        engine.q[:] = q
        out = engine.kinematics()
        np.testing.assert_allclose(out["foot_centre"][:, 0], model.foot_centre(q), rtol=0, atol=1e-15)
        pin.framesForwardKinematics(m, d, q)
        joints = np.array([PLANE @ d.oMi[j].translation for j in range(N_BASE + 1, m.njoints)]).T
        np.testing.assert_allclose(out["joints"], joints, rtol=0, atol=1e-15)
        for link in ("torso", "calf", "foot"):
            point = rng.uniform(-0.2, 0.2, 3)
            fid, joint, placement = joint_of_link(model, link)
            engine.set_push(joint, np.asarray(placement.act(point)), np.zeros(2))
            pushed = engine.push()
            np.testing.assert_allclose(pushed["position"][:, 0], PLANE @ d.oMf[fid].act(point), rtol=0, atol=1e-15)
            np.testing.assert_allclose(pushed["J"], _pinocchio_point_jacobian(model, link, point, q), atol=1e-14)


def test_a_struct_layout_mismatch_is_refused() -> None:
    """The library's layout of each struct it shares with Python is checked field by field on loading."""
    from biped_slide.cstruct import check_layout
    from biped_slide.errors import CodegenError
    from biped_slide.sim.reference_compiled import LAYOUT, REF

    assert REF in LAYOUT.layouts

    class _Lib:
        pass

    def layout(out, room: int) -> int:
        out[0], out[1] = 8, 0  # a struct of one pointer
        return 2

    lib = _Lib()
    lib.bs_ref_layout = layout
    with pytest.raises(CodegenError, match="struct layout of bs_ref \\[8, 0\\] differs from ctypes'"):
        check_layout(lib, REF)
