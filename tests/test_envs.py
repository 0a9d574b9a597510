"""The gymnasium environment ``biped_slide/SlidingBiped-v0``: registration, gymnasium's checker in every engine,
the baseline against the closed-loop runner, seeding, the spaces of other robots, the reward's terms, bad keywords.
"""

from __future__ import annotations

import math
import re
import subprocess
import sys
import warnings
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

from biped_slide.envs import (
    ENV_ID,
    BaselinePolicy,
    EnvError,
    SlidingBipedEnv,
    baseline_return,
)
from biped_slide.errors import BipedSlideError
from biped_slide.model import N_BASE
from biped_slide.scenario import ENGINES, ScenarioError, load_scenario, release, run_scenario

ROOT = Path(__file__).resolve().parents[1]
SHORT = {"scenario.duration": 0.1}
#: The only remarks gymnasium's checker may make: unbounded observations, a torque (not [-1, 1]) action space.
ALLOWED_WARNINGS = ("infinity", "symmetric and normalized")


def _env(engine: str = "pybullet", scenario: str = "stand-recovery", **kwargs) -> SlidingBipedEnv:
    return SlidingBipedEnv(scenario, engine=engine, **{**SHORT, **kwargs})


def _episode(env: gym.Env, actions: np.ndarray, seed: int | None) -> tuple[np.ndarray, np.ndarray]:
    """Observations and rewards of the actions from reset(seed), to the end of the actions or the episode."""
    obs, _ = env.reset(seed=seed)
    observations, rewards = [obs], []
    for a in actions:
        obs, reward, terminated, truncated, _ = env.step(a)
        observations.append(obs)
        rewards.append(reward)
        if terminated or truncated:
            break
    return np.array(observations), np.array(rewards)


# ---------------------------------------------------------------------------- registration
def test_importing_the_package_registers_the_id_and_loads_no_engine() -> None:
    code = (
        "import sys, gymnasium\n"
        f"assert {ENV_ID!r} not in gymnasium.registry\n"
        "import biped_slide.envs\n"
        f"spec = gymnasium.spec({ENV_ID!r})\n"
        "print(spec.entry_point)\n"
        "print([m for m in ('pybullet', 'pinocchio', 'casadi', 'proxsuite') if m in sys.modules])\n"
    )
    out = subprocess.run([sys.executable, "-c", code], check=True, capture_output=True, text=True, timeout=120)
    entry, heavy = out.stdout.strip().splitlines()
    assert entry == "biped_slide.envs.sliding_biped:SlidingBipedEnv"
    assert heavy == "[]"


def test_make_passes_dotted_keys_and_overrides() -> None:
    env = gym.make(ENV_ID, scenario="trapezoid", engine="reference", **{"release.speed": 4.0, "scenario.duration": 0.1})
    try:
        base = env.unwrapped
        assert isinstance(base, SlidingBipedEnv)
        obs, _ = env.reset()
        nq = base.model.nq
        assert base.scenario["release.speed"] == 4.0
        assert obs[nq] == pytest.approx(4.0)  # every link released at 4 m/s forward: the base's velocity
    finally:
        env.close()
    with _env("reference", overrides={"sliding.epsilon": 0.03, "friction.mean": 0.2}) as env:
        assert env.controller.config.sliding.epsilon == 0.03
        assert env.scenario["friction.mean"] == 0.2


def test_a_config_file_keyword(tmp_path: Path) -> None:
    config = tmp_path / "mine.toml"
    config.write_text("[release]\ncom_offset = 0.01\n[standing]\nepsilon = 0.02\n")
    with _env("reference", config=config) as env:
        assert env.scenario["release.com_offset"] == 0.01
        assert env.controller.config.standing.epsilon == 0.02


# ---------------------------------------------------------------------------- gymnasium's checker
@pytest.mark.parametrize("engine", ENGINES)
def test_check_env_passes(engine: str) -> None:
    env = gym.make(ENV_ID, scenario="stand-recovery", engine=engine, render_mode="rgb_array", **SHORT)
    try:
        with warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("always")
            check_env(env.unwrapped)
    finally:
        env.close()
    remarks = [str(w.message) for w in caught if not any(a in str(w.message) for a in ALLOWED_WARNINGS)]
    assert not remarks, remarks


# ---------------------------------------------------------------------------- the baseline
@pytest.mark.parametrize("engine", ENGINES)
def test_one_baseline_episode_per_engine_is_the_closed_loop_run(engine: str) -> None:
    """Residual 0 is the balance controller: the episode is run_scenario's run, tick for tick."""
    duration = 0.2
    env = _env(engine, **{"scenario.duration": duration})
    with env:
        obs0, _ = env.reset()
        policy = BaselinePolicy(env)
        observations, rewards = [obs0], []
        terminated = truncated = False
        while not (terminated or truncated):
            obs, reward, terminated, truncated, info = env.step(policy(observations[-1]))
            observations.append(obs)
            rewards.append(reward)
    assert not terminated and truncated, info["fall_reason"]
    assert len(rewards) == round(duration / env.dt) and info["t"] == pytest.approx(duration)
    run = run_scenario(load_scenario("stand-recovery", overrides={"scenario.duration": duration}), engine)
    nq = env.model.nq
    states = np.array(observations)
    assert run.log.fall_reason is None
    np.testing.assert_array_equal(states[:-1, :nq], np.array(run.log.q))
    np.testing.assert_array_equal(states[:-1, nq : 2 * nq], np.array(run.log.v))
    np.testing.assert_array_equal(states[:-1, 2 * nq : 2 * nq + 2], np.array(run.log.force))
    # the observed mu* is the controller's estimate after the tick before (the filter's state)
    np.testing.assert_array_equal(states[1:, -1], run.log.column("mu_est"))
    assert 0.0 < sum(rewards) < duration * 2.0  # upright and alive each at most 1 per second, tracking <= 0


def test_baseline_return_is_that_episodes_sum() -> None:
    result = baseline_return("stand-recovery", "pybullet", **SHORT)
    with _env("pybullet") as env:
        _, rewards = _episode(env, np.zeros((100, 2)), None)
    assert result.episode_return == pytest.approx(float(np.sum(rewards)), rel=1e-12)
    assert result.steps == 100 and result.truncated and not result.terminated
    assert sum(result.reward_terms.values()) == pytest.approx(result.episode_return, rel=1e-12)
    assert result.reward_terms["alive"] == pytest.approx(0.1, rel=1e-12)  # 1 per simulated second, no fall


def _policy_episode(env: SlidingBipedEnv) -> tuple[np.ndarray, float]:
    """Observations and return of the baseline policy over one episode from the unseeded reset."""
    obs, _ = env.reset()
    policy = BaselinePolicy(env)
    observations, total, done = [obs], 0.0, False
    while not done:
        obs, reward, terminated, truncated, _ = env.step(policy(obs))
        observations.append(obs)
        total += reward
        done = terminated or truncated
    return np.array(observations), total


@pytest.mark.slow
@pytest.mark.parametrize("engine", ENGINES)
def test_the_torque_mode_baseline_reproduces_the_residual_one(engine: str) -> None:
    """A controller fed only the observations (torque mode) acts as the env's own (residual 0); the env's own
    estimator gives the controller's mu*, and the shadow controller the same tracking term."""
    with _env(engine) as env:
        residual, residual_return = _policy_episode(env)
    with _env(engine, action="torque") as env:
        torque, torque_return = _policy_episode(env)
        assert env.last_record is None
    with _env(engine, action="torque", shadow_controller=True) as env:
        shadow, shadow_return = _policy_episode(env)
    np.testing.assert_array_equal(torque, residual)
    np.testing.assert_array_equal(shadow, residual)
    assert shadow_return == residual_return
    assert torque_return > residual_return  # no tracking term (it is <= 0) without a controller to give U - U_ref


def test_a_zero_torque_step_differs_from_the_baselines_and_falls() -> None:
    with _env("reference") as base, _env("reference", action="torque", **{"scenario.duration": 3.0}) as zero:
        base.reset()
        zero.reset()
        a = np.zeros(2)
        obs_base, *_ = base.step(a)
        obs_zero, *_ = zero.step(a)
        nq = base.model.nq
        assert not np.array_equal(obs_base[nq : 2 * nq], obs_zero[nq : 2 * nq])
        terminated = truncated = False
        while not (terminated or truncated):
            *_, terminated, truncated, info = zero.step(a)
        assert terminated and not truncated  # an unpowered biped collapses before 3 s: the fall rule ends it
        assert info["fall_reason"] and info["t"] < 3.0


# ---------------------------------------------------------------------------- seeding
def test_the_same_seed_gives_the_same_episode_bit_for_bit() -> None:
    kwargs = {"release.perturbation": 0.02, "scenario.duration": 0.1}
    actions = np.random.default_rng(0).uniform(-20.0, 20.0, (100, 2))
    with _env("pybullet", **kwargs) as env, _env("pybullet", **kwargs) as other:
        obs_a, rew_a = _episode(env, actions, 7)
        _episode(env, actions[::-1], 3)  # another episode in between
        obs_b, rew_b = _episode(env, actions, 7)
        obs_c, rew_c = _episode(other, actions, 7)
        obs_d, _ = _episode(env, actions, 8)
    assert len(rew_a) == 100
    for obs, rew in ((obs_b, rew_b), (obs_c, rew_c)):
        np.testing.assert_array_equal(obs, obs_a)
        np.testing.assert_array_equal(rew, rew_a)
    assert not np.array_equal(obs_d[0], obs_a[0])  # another seed, another perturbation


def test_the_seed_is_the_scenarios_release_seed() -> None:
    """reset(seed=s) releases as run_scenario with scenario.seed = s; the first unseeded reset uses the scenario's."""
    kwargs = {"release.perturbation": 0.02, "scenario.seed": 11}
    with _env("reference", **kwargs) as env:
        first, info = env.reset()
        seeded, _ = env.reset(seed=5)
        drawn, info_drawn = env.reset()
    nq = env.model.nq
    for seed, obs in ((11, first), (5, seeded)):
        q0, v0 = release(load_scenario("stand-recovery", overrides={**kwargs, "scenario.seed": seed}), env.model)
        np.testing.assert_array_equal(obs[:nq], q0)
        np.testing.assert_array_equal(obs[nq : 2 * nq], v0)
    assert info["seed"] == 11
    assert info_drawn["seed"] not in (5, 11) and not np.array_equal(drawn, seeded)


# ---------------------------------------------------------------------------- spaces
def test_the_spaces_follow_the_robot() -> None:
    with _env("reference", "stand-recovery", **{"robot.description": "biped_with_arm"}) as env:
        m = env.model
        assert (m.nq, len(m.actuated)) == (6, 3)
        assert env.observation_space.shape == (2 * 6 + 3,)
        assert env.action_space.shape == (3,)
        np.testing.assert_array_equal(env.action_space.high, env.controller.tau_max)
        assert env.action_names == [m.coordinate_names[k] for k in m.actuated]
        assert env.observation_names[:6] == [f"q.{n}" for n in m.coordinate_names]
        obs, _ = env.reset()
        assert obs in env.observation_space and obs.dtype == np.float64
        obs, *_ = env.step(np.zeros(3))
        assert obs in env.observation_space


def test_the_action_bounds_are_the_controllers_torque_limits() -> None:
    with _env("reference", "trapezoid", residual_scale=0.25, **{"controller.limits.tau_scale": 0.5}) as env:
        np.testing.assert_allclose(env.tau_max, env.model.torque_limits * 0.5)
        np.testing.assert_allclose(env.action_space.high, 0.25 * env.tau_max)
        np.testing.assert_array_equal(env.action_space.low, -env.action_space.high)
        assert env.observation_space.high[-1] == env.controller.config.friction.mu_abs_max
    with _env("reference", action="torque") as env:
        env.reset()
        env.step(np.array([1e4, -1e4]))  # clipped to the limits, as the engine receives it
        *_, info = env.step(np.array([1e4, -1e4]))
        np.testing.assert_array_equal(info["tau"], [env.tau_max[0], -env.tau_max[1]])


def test_the_observed_friction_estimate_is_coulombs_while_sliding() -> None:
    """While the foot slides, -F_x / F_y is the ground's mu (0.15 on the trapezoid's run-in)."""
    with SlidingBipedEnv("trapezoid", engine="reference", **{"scenario.duration": 0.1}) as env:
        observations, _ = _episode(env, np.zeros((100, 2)), None)
    fx, fy, mu = observations[-1, -3], observations[-1, -2], observations[-1, -1]
    assert fy > 0.0 and -fx / fy == pytest.approx(0.15, abs=1e-6)
    assert mu == pytest.approx(0.15, abs=5e-3)


# ---------------------------------------------------------------------------- reward, frames, rendering
def test_each_reward_term_alone() -> None:
    dt = 1e-3
    zero = {"alive": 0.0, "upright": 0.0, "tracking": 0.0, "torque": 0.0}
    with _env("reference", action="torque", shadow_controller=True) as env:
        env.reset()
        env.weights = {**zero, "alive": 2.0}
        _, reward, *_ = env.step(np.zeros(2))
        assert reward == pytest.approx(2.0 * dt, rel=1e-12)
        env.weights = {**zero, "upright": 1.0}
        obs, reward, *_ = env.step(np.array([30.0, -10.0]))
        assert reward == pytest.approx(math.cos(obs[N_BASE]) * dt, rel=1e-12)
        env.weights = {**zero, "torque": 3.0}
        _, reward, *_ = env.step(np.array([75.0, -150.0]))
        assert reward == pytest.approx(-3.0 * (0.25 + 1.0) / 2.0 * dt, rel=1e-12)
        env.weights = {**zero, "tracking": 10.0}
        _, reward, *_, info = env.step(np.zeros(2))
        record = env.last_record
        assert reward == pytest.approx(-10.0 * abs(record.U - record.U_ref) * dt, rel=1e-12)
        assert reward < 0.0 and info["reward_terms"]["tracking"] == reward
    weights = {"alive_weight": 0.5, "upright_weight": 2.0, "tracking_weight": 3.0, "torque_weight": 4.0}
    with _env("reference", **weights) as env:
        assert env.weights == {"alive": 0.5, "upright": 2.0, "tracking": 3.0, "torque": 4.0}


def test_frame_skip_holds_the_action_over_ticks() -> None:
    with _env("pybullet") as one, _env("pybullet", frame_skip=7) as seven:
        obs_one, rew_one = _episode(one, np.zeros((100, 2)), None)
        obs_seven, rew_seven = _episode(seven, np.zeros((100, 2)), None)
    assert len(rew_seven) == math.ceil(100 / 7)  # the last step is cut at the duration
    np.testing.assert_array_equal(obs_seven[-1], obs_one[-1])
    np.testing.assert_array_equal(obs_seven[1:-1], obs_one[7:-1:7])
    assert float(np.sum(rew_seven)) == pytest.approx(float(np.sum(rew_one)), rel=1e-12)
    assert seven.metadata["render_fps"] == pytest.approx(1000.0 / 7)


@pytest.mark.slow
def test_rgb_array_rendering() -> None:
    with _env("reference", render_mode="rgb_array") as env:
        env.reset()
        env.step(np.zeros(2))
        image = env.render()
    assert image.shape == (360, 640, 3) and image.dtype == np.uint8
    assert len(np.unique(image.reshape(-1, 3), axis=0)) > 10  # a drawing, not a blank frame
    with _env("reference") as env:
        env.reset()
        assert env.render() is None


# ---------------------------------------------------------------------------- bad input
@pytest.mark.parametrize(
    ("kwargs", "error", "names"),
    [
        ({"enigne": "pybullet"}, EnvError, "'enigne'"),
        ({"release.sped": 4.0}, ScenarioError, "'release.sped'"),
        ({"release.speed": "fast"}, ScenarioError, "'release.speed'"),
        ({"sliding.epsilonn": 0.1}, ScenarioError, "epsilonn"),
        ({"engine": "bullet"}, EnvError, "'bullet'"),
        ({"action": "position"}, EnvError, "'position'"),
        ({"frame_skip": 0}, EnvError, "'frame_skip'"),
        ({"tracking_weight": float("nan")}, EnvError, "'tracking_weight'"),
        ({"residual_scale": -1.0}, EnvError, "'residual_scale'"),
        ({"render_mode": "human"}, EnvError, "'human'"),
        ({"overrides": {"release.speed": 1.0}, "release.speed": 2.0}, EnvError, "'release.speed'"),
        ({"scenario": "moonwalk"}, ScenarioError, "'moonwalk'"),
        ({"scenario.duration": 1e-4}, EnvError, "'scenario.duration'"),
    ],
)
def test_bad_keywords_name_themselves(kwargs: dict, error: type, names: str) -> None:
    with pytest.raises(error, match=re.escape(names)):
        SlidingBipedEnv(**{"engine": "reference", **kwargs})
    assert issubclass(error, BipedSlideError)


def test_a_scenario_key_the_env_would_not_apply_is_refused(tmp_path: Path) -> None:
    shipped = (ROOT / "biped_slide" / "config" / "scenarios" / "stand-recovery.toml").read_text()
    mine = tmp_path / "noted.toml"
    mine.write_text(shipped + "\n[notes]\nweather = 1.0\n")
    with pytest.raises(EnvError, match=re.escape("['notes.weather']")):
        SlidingBipedEnv(mine, engine="reference")
    with SlidingBipedEnv("stand-recovery", engine="reference", **{"robot.foot_radius": 0.03}) as env:
        assert env.model.foot_radius == 0.03  # an optional key, applied through the model


def test_faults_apply_in_the_environment() -> None:
    """The scenario's faults act as in run_scenario: weaker actuators, a push, a noisy, lossy sensor."""
    keys = {"scenario.duration": 0.3, "faults.torque_scale": 0.2, "faults.push_force": 20.0}
    keys |= {"faults.push_time": 0.05, "faults.push_duration": 0.1, "faults.force_dropout": 0.3}
    keys |= {"faults.force_noise_rel": 0.05}
    runs = []
    for _ in range(2):
        with _env("reference", **keys) as env:
            obs, _ = env.reset(seed=3)
            taus, observations = [], [obs]
            done = False
            while not done:
                obs, _, terminated, truncated, info = env.step(np.zeros(2))
                taus.append(info["tau"])
                observations.append(obs)
                done = terminated or truncated
            runs.append((np.array(taus), np.array(observations)))
            limit = 0.2 * env.tau_max
    taus, observations = runs[0]
    assert np.all(np.abs(taus) <= limit + 1e-12) and np.any(np.isclose(np.abs(taus), limit))
    assert np.all(np.isfinite(observations))  # a lost sample is held in the observation too
    np.testing.assert_array_equal(runs[0][1], runs[1][1])  # seeded
    with _env("reference", **{"scenario.duration": 0.3}) as env:
        env.reset(seed=3)
        clean = [env.step(np.zeros(2))[0] for _ in range(300)]
    assert not np.allclose(np.array(clean)[-1, :2], observations[-1, :2])  # the push moved the robot


def test_bad_actions_and_call_order() -> None:
    with _env("reference", **{"scenario.duration": 0.002}) as env:
        with pytest.raises(EnvError, match="reset"):
            env.step(np.zeros(2))
        env.reset()
        with pytest.raises(EnvError, match=r"2 numbers \(\['hip', 'knee'\]\)"):
            env.step(np.zeros(3))
        with pytest.raises(EnvError, match="finite"):
            env.step(np.array([np.nan, 0.0]))
        with pytest.raises(EnvError, match="options"):
            env.reset(options={"speed": 1.0})
        env.step(np.zeros(2))
        *_, truncated, _ = env.step(np.zeros(2))
        assert truncated
        with pytest.raises(EnvError, match="ended"):
            env.step(np.zeros(2))


# ---------------------------------------------------------------------------- the documented returns
def _documented_returns() -> list[tuple[str, str, float]]:
    text = (ROOT / "docs" / "gym.md").read_text()
    table = text.split("<!-- baseline returns -->", 1)[1]
    rows = re.findall(r"^\| ([\w-]+) \| (\w+) \| (-?[\d.]+) \|", table, flags=re.M)
    return [(scenario, engine, float(value)) for scenario, engine, value in rows]


def test_the_docs_table_has_every_scenario_in_both_engines() -> None:
    rows = {(s, e) for s, e, _ in _documented_returns()}
    assert rows >= {(s, e) for s in ("trapezoid", "sine-friction", "stand-recovery") for e in ("pybullet", "reference")}


@pytest.mark.slow
@pytest.mark.parametrize(("scenario", "engine", "documented"), _documented_returns())
def test_the_documented_baseline_returns(scenario: str, engine: str, documented: float) -> None:
    """docs/gym.md's table is what baseline_return measures (full episodes; regenerate with baseline_table)."""
    if engine not in ENGINES:
        pytest.fail(f"docs/gym.md lists engine {engine!r}, not one of {ENGINES}")
    result = baseline_return(scenario, engine)
    assert round(result.episode_return, 4) == pytest.approx(documented, abs=1e-9)


def test_the_docs_examples_run() -> None:
    """docs/gym.md's first (an episode) and third (a baseline return) Python blocks; the second lists keywords."""
    blocks = re.findall(r"```python\n(.*?)```", (ROOT / "docs" / "gym.md").read_text(), flags=re.S)
    assert len(blocks) == 3
    for code in (blocks[0], blocks[2]):
        namespace: dict = {}
        exec(compile(code, "docs/gym.md", "exec"), namespace)
    assert namespace["result"].truncated and namespace["result"].steps == 50
