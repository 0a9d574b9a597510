"""The MuJoCo world's compiled step against its plain twin, the Python methods: the same bits, step by step."""

from __future__ import annotations

import numpy as np
import pytest

mujoco = pytest.importorskip("mujoco")

from biped_slide.build import find_compiler  # noqa: E402
from biped_slide.controller import BalanceController  # noqa: E402
from biped_slide.errors import BipedSlideError  # noqa: E402
from biped_slide.model import BipedModel  # noqa: E402
from biped_slide.scenario import load_scenario, release  # noqa: E402
from biped_slide.sim.mujoco_world import ContactSettings, MuJoCoWorld  # noqa: E402
from biped_slide.sim.terrain import Friction, Terrain  # noqa: E402

pytestmark = pytest.mark.skipif(find_compiler() is None, reason="needs a C compiler")


@pytest.fixture(scope="module")
def model() -> BipedModel:
    return BipedModel()


def _closed_loop(model: BipedModel, scenario: str, backend: str, ticks: int, push: float = 0.0, **world) -> dict:
    """``ticks`` of a scenario in closed loop with the C controller; every tick's q, v, force, mu and fall."""
    sc = load_scenario(scenario)
    friction, terrain = sc.friction(), sc.terrain()
    mu = friction.mean if friction.amplitude == 0.0 else friction.on(terrain)
    ctrl = BalanceController(model, sc.controller_config(), dt=sc["scenario.dt"], backend="c")
    ctrl.reset(ctrl.mode, mu=friction(0.0) if ctrl.mode.value == "sliding" else None)
    w = MuJoCoWorld(model, mu, dt=sc["scenario.dt"], terrain=terrain, backend=backend, **world)
    assert w.backend == backend
    q0, v0 = release(sc, model)
    w.reset(q0, v0)
    out: dict[str, list] = {"q": [], "v": [], "force": [], "mu": [], "fall": [], "airborne": []}
    force = w.force.copy()
    for k in range(ticks):
        if push and k == ticks // 3:
            w.apply_external_force("torso", np.array([0.0, 0.0, 0.2]), np.array([push, 0.0]))
        if push and k == ticks // 2:
            w.clear_external_force()
        tau, _ = ctrl.step(w.q, w.v, force, w.t)
        force = w.step(tau)
        for key, value in (("q", w.q), ("v", w.v), ("force", force), ("mu", w.mu_at_foot()),
                           ("fall", w.fall_reason()), ("airborne", w.airborne_time)):  # fmt: skip
            out[key].append(value)
        if out["fall"][-1] is not None:
            break
    return out


def _assert_same(a: dict, b: dict) -> None:
    assert len(a["q"]) == len(b["q"])
    for key in ("q", "v", "force"):
        np.testing.assert_array_equal(np.array(a[key]), np.array(b[key]), err_msg=key)
    assert a["mu"] == b["mu"] and a["fall"] == b["fall"] and a["airborne"] == b["airborne"]


def test_standing_on_flat_ground_gives_the_same_bits(model: BipedModel) -> None:
    a, b = (_closed_loop(model, "stand-recovery", backend, 600) for backend in ("python", "compiled"))
    _assert_same(a, b)
    assert max(abs(f[0]) for f in a["force"]) > 10.0  # friction at work (the stand-recovery's CoM offset)


@pytest.mark.slow
@pytest.mark.parametrize(
    ("scenario", "ticks", "push"),
    [
        ("trapezoid", 2600, 0.0),  # the convex kinks' flights and the one face at each kink (0.23, 0.75, 1.74 s)
        ("sine-friction", 1500, 0.0),  # friction varying along the ground: advance, the friction in Python, prepare
        ("sine-friction", 900, 40.0),  # a push on the torso for 0.15 s
    ],
)
def test_scenarios_give_the_same_bits(model: BipedModel, scenario: str, ticks: int, push: float) -> None:
    a, b = (_closed_loop(model, scenario, backend, ticks, push) for backend in ("python", "compiled"))
    _assert_same(a, b)
    if scenario == "sine-friction":
        assert len(set(a["mu"])) > 100  # the friction changed under the foot
    if scenario == "trapezoid":
        assert max(a["airborne"]) > 0.05  # a flight over a kink


def test_a_reset_after_a_kink_gives_the_same_bits(model: BipedModel) -> None:
    """A reset keeps the model's pairs as the last state left them: a face switched off at a kink is restored
    by the next step's one-face rule in both backends."""
    sc = load_scenario("trapezoid")
    terrain = sc.terrain()
    q0, v0 = release(sc, model)
    out = {}
    for backend in ("python", "compiled"):
        w = MuJoCoWorld(model, 0.15, terrain=terrain, backend=backend)
        w.reset(q0, v0)
        q = q0.copy()
        q[0] += terrain.kinks_x[0] - w.foot_centre()[0] + 0.001  # the foot just past the first kink
        w.reset(q, v0)
        off_at_kink = w.mj_model.pair_margin.copy()
        w.reset(q0, v0)
        margins = w.mj_model.pair_margin.copy()
        states = []
        for _ in range(20):
            w.step(np.zeros(2))
            states.append(np.r_[w.q, w.v, w.force])
        out[backend] = (off_at_kink, margins, np.array(states))
    assert np.any(out["python"][0] < 0.0)  # a face was switched off at the kink
    for a, b in zip(out["python"], out["compiled"], strict=True):
        np.testing.assert_array_equal(a, b)


def test_other_settings_give_the_same_bits(model: BipedModel) -> None:
    """The implicit integrator, the pyramidal cone (MuJoCo's own friction reference), one friction pass."""
    for settings in (ContactSettings(integrator="implicitfast"), ContactSettings(cone="pyramidal"),
                     ContactSettings(friction_passes=1)):  # fmt: skip
        a, b = (
            _closed_loop(model, "stand-recovery", backend, 200, settings=settings) for backend in ("python", "compiled")
        )
        _assert_same(a, b)


def test_another_link_on_the_ground_is_a_fall_in_both(tmp_path) -> None:
    """A robot with a collision box on its torso, dropped onto a hill's slope: its falls agree."""
    from tests.test_mujoco import _other_urdf

    other = BipedModel(_other_urdf(tmp_path))
    terrain = Terrain.trapezoid(0.0, 2.0, 1.0, 2.0, 1.0, 10.0)
    for start in (0.25, 0.0):  # the legs' joints meet the slope first; the torso's box sits on the ground
        falls = []
        for backend in ("python", "compiled"):
            w = MuJoCoWorld(other, 0.2, terrain=terrain, backend=backend)
            q = np.zeros(other.nq)
            q[0], q[1] = 1.0, terrain.height(1.0) + start
            w.reset(q, np.zeros(other.nq))
            for _ in range(400):
                w.step(np.zeros(len(other.actuated)))
                if w.fall_reason():
                    break
            falls.append((w.fall_reason(), w.t))
        assert falls[0] == falls[1] and falls[0][0] is not None, falls


def test_friction_as_a_python_function_runs_compiled(model: BipedModel) -> None:
    """Any function of x is evaluated between the two foreign calls of a step."""
    friction = Friction(0.15, 0.05, 0.5)
    ws = [MuJoCoWorld(model, lambda x: friction(x), backend=b) for b in ("python", "compiled")]
    for w in ws:
        q = np.zeros(model.nq)
        q[1] = 0.6
        w.reset(q, np.r_[3.0, np.zeros(model.nq - 1)])
        for _ in range(300):
            w.step(np.zeros(2))
    np.testing.assert_array_equal(ws[0].q, ws[1].q)
    assert ws[0].mu_at_foot() == ws[1].mu_at_foot() != 0.15


def test_backend_choice_and_bad_input(model: BipedModel, monkeypatch: pytest.MonkeyPatch) -> None:
    assert MuJoCoWorld(model, 0.15).backend == "compiled"  # auto, with a compiler
    with pytest.raises(BipedSlideError, match="'fast'"):
        MuJoCoWorld(model, 0.15, backend="fast")
    w = MuJoCoWorld(model, 0.15, backend="compiled")
    with pytest.raises(BipedSlideError, match="nan"):
        w.step(np.array([np.nan, 0.0]))
    assert np.all(np.isfinite(w.q))
    monkeypatch.setenv("CC", "/nonexistent/cc")
    with pytest.warns(RuntimeWarning, match="no C compiler"):
        assert MuJoCoWorld(model, 0.15, backend="compiled").backend == "python"
    assert MuJoCoWorld(model, 0.15).backend == "python"  # auto falls back quietly
