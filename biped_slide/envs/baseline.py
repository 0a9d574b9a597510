"""The balance controller as the baseline policy of ``biped_slide/SlidingBiped-v0``, and its returns.

:class:`BaselinePolicy` is the paper's controller acting on observations:
in residual mode its action is zero (the env adds it to the controller's
torque); in torque mode it runs a controller of its own on the observed q,
v and force and returns that controller's torque, which reproduces the
residual mode's episode tick for tick (with ``frame_skip=1``).
:func:`baseline_return` runs one episode of it; :func:`baseline_table`
writes the returns of several scenarios and engines as a Markdown table
(``docs/gym.md`` holds the measured one).
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np

from biped_slide.controller import BalanceController
from biped_slide.envs.sliding_biped import REWARD_TERMS, SlidingBipedEnv
from biped_slide.scenario import ENGINES, scenario_names

Policy = Callable[[np.ndarray], np.ndarray]


class BaselinePolicy:
    """The balance controller (Fig. 4) as a policy of a :class:`SlidingBipedEnv`.

    Parameters
    ----------
    env : gymnasium.Env
        The environment (a wrapper of one is unwrapped); its scenario and
        controller parameters are used.

    Notes
    -----
    Call :meth:`reset` after each ``env.reset()`` (:func:`run_episode` does).
    In torque mode the policy's clock is its own: step k is at k ``frame_skip`` dt.
    """

    def __init__(self, env: gym.Env) -> None:
        base = env.unwrapped
        if not isinstance(base, SlidingBipedEnv):
            raise TypeError(f"BaselinePolicy needs a SlidingBipedEnv, got {type(base).__name__}")
        self.env = base
        self.action_mode = base.action_mode
        self._zero = np.zeros(base.action_space.shape, dtype=np.float64)
        self.controller: BalanceController | None = None
        if self.action_mode == "torque":
            c = base.controller
            self.controller = BalanceController(
                base.model, c.config, provider=base.provider, dt=base.dt, mode=base.initial_mode, equations=c.equations
            )
            self.controller.set_ground_map(base.terrain.kinks)
        self.reset()

    def reset(self) -> None:
        """Start a new episode (the controller's history and warm starts forgotten)."""
        self._k = 0
        if self.controller is not None:
            self.controller.reset(self.env.initial_mode, mu=self.env.initial_mu)
            for solver in self.controller.solvers.values():
                solver.reset()

    def __call__(self, observation: np.ndarray) -> np.ndarray:
        """The action for ``observation`` (q, v, force, mu*)."""
        if self.controller is None:
            return self._zero.copy()
        nq = self.env.model.nq
        obs = np.asarray(observation, dtype=np.float64)
        t = self._k * self.env.frame_skip * self.env.dt
        self._k += 1
        tau, _ = self.controller.step(obs[:nq], obs[nq : 2 * nq], obs[2 * nq : 2 * nq + 2], t)
        return np.array(tau, dtype=np.float64)


@dataclass(frozen=True)
class EpisodeResult:
    """One episode of a policy.

    Attributes
    ----------
    scenario, engine, action : str
        What ran.
    episode_return : float
        Sum of the rewards.
    steps : int
        Env steps taken.
    sim_time_s : float
        Simulated time at the end, s.
    terminated, truncated : bool
        How it ended.
    fall_reason : str or None
        The fall rule that ended it.
    reward_terms : dict
        Each reward term summed over the episode (``alive``, ``upright``, ``tracking``, ``torque``).
    wall_time_s : float
        Wall-clock time of the steps (construction and reset excluded), s.
    """

    scenario: str
    engine: str
    action: str
    episode_return: float
    steps: int
    sim_time_s: float
    terminated: bool
    truncated: bool
    fall_reason: str | None
    reward_terms: dict[str, float]
    wall_time_s: float

    @property
    def steps_per_s(self) -> float:
        """Env steps per wall-clock second."""
        return self.steps / self.wall_time_s if self.wall_time_s > 0.0 else math.inf


def run_episode(env: gym.Env, policy: Policy | None = None, seed: int | None = None) -> EpisodeResult:
    """Run one episode of ``policy`` (default :class:`BaselinePolicy`) from ``env.reset(seed=seed)``."""
    base = env.unwrapped
    if policy is None:
        policy = BaselinePolicy(env)
    obs, _ = env.reset(seed=seed)
    if isinstance(policy, BaselinePolicy):
        policy.reset()
    total, steps = 0.0, 0
    sums: dict[str, float] = {}
    terminated = truncated = False
    info: dict[str, Any] = {}
    start = time.perf_counter()
    while not (terminated or truncated):
        obs, reward, terminated, truncated, info = env.step(policy(obs))
        total += float(reward)
        steps += 1
        for name, value in info.get("reward_terms", {}).items():
            sums[name] = sums.get(name, 0.0) + value
    wall = time.perf_counter() - start
    return EpisodeResult(
        scenario=base.scenario.name if isinstance(base, SlidingBipedEnv) else type(base).__name__,
        engine=base.engine_name if isinstance(base, SlidingBipedEnv) else "",
        action=base.action_mode if isinstance(base, SlidingBipedEnv) else "",
        episode_return=total,
        steps=steps,
        sim_time_s=float(info.get("t", math.nan)),
        terminated=bool(terminated),
        truncated=bool(truncated),
        fall_reason=info.get("fall_reason"),
        reward_terms=sums,
        wall_time_s=wall,
    )


def baseline_return(
    scenario: str | Path = "trapezoid", engine: str = "pybullet", seed: int | None = None, **env_kwargs: Any
) -> EpisodeResult:
    """One episode of the balance controller (residual 0) in ``engine`` on ``scenario``.

    ``env_kwargs`` are the env's keywords (reward weights, ``frame_skip``,
    dotted scenario keys such as ``**{"scenario.duration": 2.0}``); the
    action is always ``residual``.
    """
    env = SlidingBipedEnv(scenario, engine=engine, action="residual", **env_kwargs)
    try:
        return run_episode(env, BaselinePolicy(env), seed)
    finally:
        env.close()


def baseline_table(
    scenarios: Sequence[str] | None = None, engines: Sequence[str] | None = None, **env_kwargs: Any
) -> tuple[str, list[EpisodeResult]]:
    """The baseline's return on each scenario in each engine: a Markdown table and the results.

    Defaults: every shipped scenario, every engine of :data:`~biped_slide.scenario.ENGINES`.
    """
    scenarios = list(scenario_names() if scenarios is None else scenarios)
    engines = list(ENGINES if engines is None else engines)
    results = [baseline_return(s, e, **env_kwargs) for s in scenarios for e in engines]
    lines = [
        "| scenario | engine | return | alive | upright | tracking | torque | simulated s | ended | steps/s |",
        "|---|---|---|---|---|---|---|---|---|---|",
    ]
    for r in results:
        ended = f"fell: {r.fall_reason}" if r.terminated else "duration"
        terms = " | ".join(f"{r.reward_terms.get(name, 0.0):.4f}" for name in REWARD_TERMS)
        lines.append(
            f"| {r.scenario} | {r.engine} | {r.episode_return:.4f} | {terms} | {r.sim_time_s:.3f} | {ended} "
            f"| {r.steps_per_s:.0f} |"
        )
    return "\n".join(lines) + "\n", results
