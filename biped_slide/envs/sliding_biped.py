"""``biped_slide/SlidingBiped-v0``: one scenario of the paper as a gymnasium environment.

One :meth:`SlidingBipedEnv.step` is ``frame_skip`` control ticks (1 ms each
in the paper).  Each tick the balance controller (Fig. 4) runs on the
engine's state and the contact force of the previous tick, exactly as in
:func:`biped_slide.sim.runner.run_closed_loop`; its torque is then

* ``action="residual"``: tau = clip(tau_controller + a, -tau_max, tau_max),
  so the zero action is the paper's controller (the baseline policy);
* ``action="torque"``: tau = a, the policy's own torque.  The controller's
  friction estimator (Eq. 15, :class:`~biped_slide.controller.friction.FrictionEstimator`
  with the controller's parameters) gives the mu* of the observation; with
  ``shadow_controller=True`` the whole controller runs beside the policy (its
  torque not applied) for the reward's tracking term, at the cost of its QP
  every tick (far slower where the policy takes the robot to states the QP
  struggles with).

Observation (float64): q, v (the robot's coordinates, ``model.coordinate_names``),
the sensed contact force [F_x, F_y] of the last tick (N, paper plane) and the
controller's estimate mu* after its last tick.  Reward per tick, times dt
(so that a return is in seconds of good behaviour, whatever dt and
``frame_skip``)::

    r = alive_weight * [not fallen] + upright_weight * cos(theta)
        - tracking_weight * |U - U_ref| - torque_weight * mean((tau / tau_max)^2)

with theta the torso angle after the tick and U, U_ref the equilibrium
variable and its target of the mode's convergence equation (Eqs. 2, 27) in
the tick's record (no tracking term in torque mode without the shadow
controller).  The episode terminates at the engine's fall rule
(:meth:`~biped_slide.sim.engine.Engine.fall_reason`) or at a non-finite
state, and is truncated at ``scenario.duration``.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Mapping
from pathlib import Path
from typing import Any, ClassVar

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from biped_slide.controller import BalanceController, Mode, TickRecord
from biped_slide.controller.friction import FrictionEstimator
from biped_slide.equations import resolve_mode_equations
from biped_slide.errors import BipedSlideError
from biped_slide.model import N_BASE
from biped_slide.providers import compiled_provider
from biped_slide.scenario import ENGINES, Scenario, load_scenario, make_engine, release, robot_model
from biped_slide.sim.faults import FaultConfig, Pusher, Sensors, push_point

#: The two meanings of an action.
ACTIONS = ("torque", "residual")
#: The environment's own keywords; any other keyword must be a dotted scenario or controller key.
ENV_KEYWORDS = (
    "scenario",
    "engine",
    "action",
    "overrides",
    "config",
    "frame_skip",
    "residual_scale",
    "alive_weight",
    "upright_weight",
    "tracking_weight",
    "torque_weight",
    "shadow_controller",
    "render_mode",
)
#: Scenario keys beyond the shipped scenarios' tables that the environment applies.
APPLIED_OPTIONAL_KEYS = ("robot.foot_radius", *(f"faults.{name}" for name in FaultConfig().__dict__))
#: The reward's terms, in the order of ``info["reward_terms"]``.
REWARD_TERMS = ("alive", "upright", "tracking", "torque")


class EnvError(BipedSlideError):
    """A keyword, an action or a call order the environment cannot use."""


def _weight(name: str, value: Any) -> float:
    if isinstance(value, bool) or not isinstance(value, int | float) or not math.isfinite(value):
        raise EnvError(f"keyword {name!r} must be a finite number, got {value!r}")
    return float(value)


def _finite(*arrays: np.ndarray) -> bool:
    """All entries finite (a NaN or an infinity anywhere makes the sum non-finite; one call per array)."""
    return math.isfinite(sum(float(a.sum()) for a in arrays))


class SlidingBipedEnv(gym.Env[np.ndarray, np.ndarray]):
    """The sliding biped of a scenario (Section 4) in one engine, as a gymnasium environment.

    Parameters
    ----------
    scenario : str or Path
        A shipped scenario (``trapezoid``, ``sine-friction``, ``stand-recovery``)
        or a scenario TOML file (:func:`biped_slide.scenario.load_scenario`).
    engine : str
        One of :data:`biped_slide.scenario.ENGINES`.
    action : str
        ``residual`` (added to the balance controller's torque) or ``torque``.
    overrides : mapping, optional
        Dotted scenario or controller keys to values (``{"release.speed": 4.0}``,
        ``{"sliding.epsilon": 0.03}``), as the CLI's ``--set``.
    config : str or Path, optional
        A TOML file of scenario and controller tables, applied before ``overrides``.
    frame_skip : int
        Control ticks per step; the action is held over them.
    residual_scale : float
        The residual action's bound as a fraction of the torque limits.
    alive_weight, upright_weight, tracking_weight, torque_weight : float
        The reward's weights (see the module docstring); tracking in 1/m, the others dimensionless.
    shadow_controller : bool
        Torque mode: run the balance controller beside the policy (for the
        tracking term, ``info["mode"]`` and ``info["qp_ok"]``).  Residual mode always runs it.
    render_mode : str, optional
        ``rgb_array``: :meth:`render` draws the robot as the replay GIF does.
    **keys
        Any further keyword is a dotted scenario or controller key, as in
        ``overrides``: ``gym.make(ENV_ID, **{"release.speed": 4.0})``.  A key
        may not be given both ways.

    Attributes
    ----------
    scenario : Scenario
        The resolved scenario.
    model : BipedModel
        Its robot.
    controller : BalanceController
        The balance controller the env runs every tick.
    engine : Engine
        The simulator.
    tau_max : numpy.ndarray
        The actuated joints' torque limits (the controller's), N m.
    weights : dict
        The reward's weights by term (``alive``, ``upright``, ``tracking``, ``torque``); read at every tick.
    observation_names, action_names : list of str
        What each entry of an observation and of an action is.
    """

    metadata: ClassVar[dict[str, Any]] = {"render_modes": ["rgb_array"], "render_fps": 25}

    def __init__(
        self,
        scenario: str | Path = "trapezoid",
        *,
        engine: str = "pybullet",
        action: str = "residual",
        overrides: Mapping[str, Any] | None = None,
        config: str | Path | None = None,
        frame_skip: int = 1,
        residual_scale: float = 1.0,
        alive_weight: float = 1.0,
        upright_weight: float = 1.0,
        tracking_weight: float = 10.0,
        torque_weight: float = 0.0,
        shadow_controller: bool = False,
        render_mode: str | None = None,
        **keys: Any,
    ) -> None:
        bad = sorted(k for k in keys if "." not in k)
        if bad:
            raise EnvError(
                f"unknown keyword(s) {bad} of SlidingBipedEnv; its keywords are {list(ENV_KEYWORDS)}, "
                "and dotted scenario or controller keys such as 'release.speed' or 'sliding.epsilon'"
            )
        if overrides is not None and not isinstance(overrides, Mapping):
            raise EnvError(f"keyword 'overrides' must be a mapping of dotted keys to values, got {overrides!r}")
        overrides = dict(overrides or {})
        twice = sorted(set(overrides) & set(keys))
        if twice:
            raise EnvError(f"key(s) {twice} given both in 'overrides' and as keywords")
        if engine not in ENGINES:
            raise EnvError(f"unknown engine {engine!r}; choose one of {list(ENGINES)}")
        if action not in ACTIONS:
            raise EnvError(f"keyword 'action' must be one of {list(ACTIONS)}, got {action!r}")
        if isinstance(frame_skip, bool) or not isinstance(frame_skip, int) or frame_skip < 1:
            raise EnvError(f"keyword 'frame_skip' must be an integer >= 1, got {frame_skip!r}")
        residual_scale = _weight("residual_scale", residual_scale)
        if residual_scale <= 0.0:
            raise EnvError(f"keyword 'residual_scale' must be positive, got {residual_scale!r}")
        if not isinstance(shadow_controller, bool):
            raise EnvError(f"keyword 'shadow_controller' must be True or False, got {shadow_controller!r}")
        if render_mode is not None and render_mode not in self.metadata["render_modes"]:
            raise EnvError(f"render_mode must be one of {self.metadata['render_modes']} or None, got {render_mode!r}")
        self.weights = {
            "alive": _weight("alive_weight", alive_weight),
            "upright": _weight("upright_weight", upright_weight),
            "tracking": _weight("tracking_weight", tracking_weight),
            "torque": _weight("torque_weight", torque_weight),
        }
        self.scenario: Scenario = load_scenario(scenario, config, {**overrides, **keys})
        s = self.scenario
        # A key the scenario holds beyond the shipped tables (a table of a user's scenario file, or one a
        # later run_scenario reads) is refused: the env rebuilds run_scenario's pieces and would ignore it.
        applied = {*load_scenario("trapezoid").values, *APPLIED_OPTIONAL_KEYS}
        unapplied = sorted(set(s.values) - applied)
        if unapplied:
            raise EnvError(
                f"the environment does not apply the scenario key(s) {unapplied}; it applies the shipped "
                f"scenarios' keys and {list(APPLIED_OPTIONAL_KEYS)}"
            )
        self.engine_name = engine
        self.action_mode = action
        self.frame_skip = frame_skip
        #: Whether the balance controller runs every tick (residual mode, or torque mode with the shadow).
        self.runs_controller = action == "residual" or shadow_controller
        self.residual_scale = residual_scale
        self.render_mode = render_mode
        self.dt = float(s["scenario.dt"])
        self.duration = float(s["scenario.duration"])
        self.n_ticks = round(self.duration / self.dt)
        if self.n_ticks < 1:
            raise EnvError(f"scenario key 'scenario.duration' ({self.duration} s) is shorter than a tick ({self.dt} s)")
        self.metadata = {**self.metadata, "render_fps": 1.0 / (self.dt * frame_skip)}

        # the pieces of biped_slide.scenario.run_scenario, kept for every episode
        self.model = m = robot_model(s)
        self.terrain = s.terrain()
        self.friction = s.friction()
        self.initial_mode = Mode(s["scenario.initial_mode"])
        self.initial_mu = self.friction(0.0) if self.initial_mode is Mode.SLIDING else None
        controller_config = s.controller_config()
        equations = resolve_mode_equations(controller_config, self.model)
        self.provider = compiled_provider(self.model, equations.unique())
        self.controller = BalanceController(
            m, controller_config, provider=self.provider, dt=self.dt, mode=self.initial_mode, equations=equations
        )
        self.controller.set_ground_map(self.terrain.kinks)  # the map ahead (ground.preview_duration)
        self.estimator = FrictionEstimator(controller_config.friction, m.total_mass, m.gravity, self.dt)
        self.engine = make_engine(s, engine, self.model, self.terrain, provider=self.provider)

        self.tau_max = np.array(self.controller.tau_max, dtype=np.float64)
        bound = self.tau_max * (residual_scale if action == "residual" else 1.0)
        self.action_space = spaces.Box(-bound, bound, dtype=np.float64)
        mu_start = self.initial_mu if self.initial_mu is not None else controller_config.friction.mu_0
        mu_bound = max(controller_config.friction.mu_abs_max, abs(mu_start))  # mu* is clipped, then low-pass filtered
        n_obs = 2 * m.nq + 3
        low = np.full(n_obs, -np.inf)
        low[-1] = -mu_bound
        self.observation_space = spaces.Box(low, -low, dtype=np.float64)
        names = m.coordinate_names
        self.observation_names = [f"q.{n}" for n in names] + [f"v.{n}" for n in names]
        self.observation_names += ["force.x", "force.y", "mu_est"]
        self.action_names = [names[k] for k in m.actuated]
        self._fy_flight = controller_config.flight.fy_max
        self.faults = s.faults()
        self._torque_limit = self.faults.torque_scale * self.tau_max
        if self.faults.pushes:
            if not hasattr(self.engine, "apply_external_force"):
                raise EnvError(f"the engine {engine!r} cannot push the robot (faults.push_force)")
            self._push_link, self._push_point = push_point(m)
        self._sensors: Sensors | None = None
        self._sensed: tuple[np.ndarray, np.ndarray, np.ndarray] | None = None
        self._force = np.zeros(2)
        self._ticks: int | None = None  # None until reset
        self._ended = False
        self._record: TickRecord | None = None
        self._episode_seed: int | None = None

    # ------------------------------------------------------------------ API
    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None) -> tuple[np.ndarray, dict]:
        """Release the robot (Sections 4.1-4.3) and restart the controller.

        ``release.perturbation`` draws its noise from a generator of the
        episode's seed: ``seed`` when given (the release is then that of
        :func:`~biped_slide.scenario.run_scenario` with ``scenario.seed = seed``),
        the scenario's ``scenario.seed`` at the first reset without one, and
        afterwards a seed drawn from the env's ``np_random``.  ``options``
        takes no entries.
        """
        if options:
            raise EnvError(f"reset() takes no options, got {sorted(options)}")
        if seed is None and self._np_random is None:
            seed = int(self.scenario["scenario.seed"])
        super().reset(seed=seed)
        episode_seed = seed if seed is not None else int(self.np_random.integers(2**31))
        values = {**self.scenario.values, "scenario.seed": episode_seed}
        q0, v0 = release(dataclasses.replace(self.scenario, values=values), self.model)
        self.controller.reset(self.initial_mode, mu=self.initial_mu)
        self.estimator.reset(self.initial_mu)
        for solver in self.controller.solvers.values():  # no warm start carried over from the last episode
            solver.reset()
        self.engine.reset(q0, v0)
        self._force = np.array(self.engine.force, dtype=np.float64)
        self._sensors = Sensors(self.faults, episode_seed) if self.faults.sensors_faulty else None
        self._pusher = Pusher(self.faults, link=self._push_link, point=self._push_point) if self.faults.pushes else None
        self._sense()
        self._ticks = 0
        self._ended = False
        self._record = None
        self._episode_seed = episode_seed
        info = {"t": float(self.engine.t), "seed": episode_seed, "mode": self._mode()}
        return self._observation(), info

    def step(self, action: np.ndarray) -> tuple[np.ndarray, float, bool, bool, dict]:
        """Apply ``action`` for ``frame_skip`` ticks (it is clipped to the action space)."""
        if self._ticks is None:
            raise EnvError("call reset() before step()")
        if self._ended:
            raise EnvError("the episode has ended (terminated or truncated); call reset()")
        a = self._action(action)
        engine, controller = self.engine, self.controller
        residual = self.action_mode == "residual"
        runs_controller = self.runs_controller
        rec: TickRecord | None = None
        w = self.weights
        dt, tau_max, neg_tau_max = self.dt, self.tau_max, -self.tau_max
        torque_cost = 0.0
        if not residual and w["torque"] != 0.0:  # the same torque every tick
            x = a / tau_max
            torque_cost = float(x @ x) / len(x)
        terms = dict.fromkeys(REWARD_TERMS, 0.0)
        reason: str | None = None
        truncated = False
        faults = self.faults
        for _ in range(self.frame_skip):
            q_seen, v_seen, f_seen = self._sensed
            if runs_controller:
                tau_c, rec = controller.step(q_seen, v_seen, f_seen, engine.t)
                self._record = rec
            elif math.isfinite(f_seen[0]) and math.isfinite(f_seen[1]):  # the estimate of this force (Eq. 15)
                self.estimator.update(float(f_seen[0]), float(f_seen[1]))
            tau = np.minimum(np.maximum(tau_c + a, neg_tau_max), tau_max) if residual else a.copy()
            if faults.torque_scale < 1.0:  # weaker actuators than the model's (the policy does not know)
                tau = np.clip(tau, -self._torque_limit, self._torque_limit)
            if self._pusher is not None:
                self._pusher.before_step(engine, engine.t)
            self._force = np.array(engine.step(tau), dtype=np.float64)
            self._sense()
            self._ticks += 1
            q, v = engine.q, engine.v
            reason = engine.fall_reason()
            if reason is None and not _finite(q, v, self._force):
                reason = "the engine's state is not finite"
            error = abs(rec.U - rec.U_ref) if rec is not None else 0.0
            theta = float(q[N_BASE])
            terms["alive"] += w["alive"] * dt if reason is None else 0.0
            terms["upright"] += w["upright"] * math.cos(theta) * dt if math.isfinite(theta) else 0.0
            terms["tracking"] -= w["tracking"] * error * dt if math.isfinite(error) else 0.0
            if residual and w["torque"] != 0.0:
                x = tau / tau_max
                torque_cost = float(x @ x) / len(x)
            terms["torque"] -= w["torque"] * torque_cost * dt
            if reason is not None:
                break
            if self._ticks >= self.n_ticks:
                truncated = True
                break
        terminated = reason is not None
        self._ended = terminated or truncated
        reward = float(sum(terms.values()))
        info = {
            "t": float(engine.t),
            "mode": self._mode(),
            "mu_est": self._mu_est(),
            "qp_ok": bool(rec.qp_ok) if rec is not None else None,
            "tau": np.array(tau, dtype=np.float64),
            "reward_terms": terms,
            "fall_reason": reason,
        }
        return self._observation(), reward, terminated, truncated, info

    def render(self) -> np.ndarray | None:
        """The robot now, drawn as a frame of the replay GIF (H x W x 3 uint8), for ``render_mode="rgb_array"``."""
        if self.render_mode is None:
            return None
        if self._ticks is None:
            raise EnvError("call reset() before render()")
        from biped_slide.analysis.frames import replay_frames
        from biped_slide.analysis.video import draw_frame

        engine = self.engine
        mode = self._mode() or "torque control"
        frames = replay_frames(
            self.model,
            self.terrain,
            self.friction,
            np.asarray(engine.q, dtype=float)[None, :],
            np.array([float(engine.t)]),
            [mode],
            fps=self.metadata["render_fps"],
            mu=np.array([engine.mu_at_foot()]),
            mu_est=np.array([self._mu_est()]),
            in_contact=np.array([self._force[1] > self._fy_flight]),
            title=f"{self.scenario.name}, {self.engine_name}",
        )
        return np.asarray(draw_frame(frames, 0), dtype=np.uint8)

    def close(self) -> None:
        """Release the engine (idempotent)."""
        engine = getattr(self, "engine", None)
        if engine is not None:
            engine.close()

    # ------------------------------------------------------------------ helpers
    @property
    def episode_seed(self) -> int | None:
        """The seed of this episode's release perturbation."""
        return self._episode_seed

    @property
    def last_record(self) -> TickRecord | None:
        """The controller's record of the last tick (None right after a reset, and without a controller running)."""
        return self._record

    @property
    def ticks(self) -> int:
        """Control ticks since the last reset."""
        return self._ticks or 0

    def _mu_est(self) -> float:
        """mu* after the last tick: the controller's estimate, else the env's own estimator's."""
        return float(self.controller.friction.mu if self.runs_controller else self.estimator.mu)

    def _mode(self) -> str | None:
        """The controller's mode (None in torque mode without the shadow controller)."""
        return self.controller.mode.value if self.runs_controller else None

    def _action(self, action: Any) -> np.ndarray:
        try:
            a = np.asarray(action, dtype=np.float64).reshape(self.action_space.shape)
        except (TypeError, ValueError):
            raise EnvError(
                f"an action must be {self.action_space.shape[0]} numbers ({self.action_names}), got {action!r}"
            ) from None
        if not math.isfinite(float(a.sum())):
            raise EnvError(f"an action must be finite, got {a.tolist()}")
        return np.minimum(np.maximum(a, self.action_space.low), self.action_space.high)

    def _sense(self) -> None:
        """The measurement of this tick: the engine's state and force, through the sensor faults if any."""
        q, v = np.array(self.engine.q, dtype=np.float64), np.array(self.engine.v, dtype=np.float64)
        if self._sensors is None:
            self._sensed = (q, v, self._force.copy())
            return
        q, v, f = self._sensors.measure(q, v, self._force)
        if np.all(np.isfinite(f)):
            self._observed_force = f
        elif not hasattr(self, "_observed_force") or self._ticks == 0:
            self._observed_force = np.zeros(2)
        self._sensed = (q, v, f)

    def _observation(self) -> np.ndarray:
        """q, v, the force as sensed (through the sensor faults; a lost sample holds the last) and mu*."""
        q, v, f = self._sensed
        if self._sensors is not None:
            f = self._observed_force  # a lost sample (NaN to the controller) holds the last one here
        return np.concatenate([q, v, f, [self._mu_est()]])
