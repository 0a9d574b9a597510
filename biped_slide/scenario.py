"""The paper's experiments as data: scenario files, overrides, and one closed-loop run.

A scenario (``biped_slide/config/scenarios/<name>.toml``) holds every
physical parameter of a run: release state, terrain, friction, foot radius,
duration, period, seed and the fall rule.  :func:`load_scenario` reads it,
merges an optional user file (same tables) and ``--set`` style dotted
overrides, and validates each value against the shipped file's type.
Overrides rooted at ``sliding``, ``standing`` or ``controller`` go to the
controller's parameter files (:func:`biped_slide.config.load_config`).

:func:`run_scenario` builds the robot, the terrain and the engine
(``pybullet``, ``reference`` or ``mujoco``), releases the robot (Sections 4.1-4.3) and
runs :func:`biped_slide.sim.runner.run_closed_loop`.
"""

from __future__ import annotations

import copy
import importlib.util
import math
import re
import tomllib
from collections.abc import Callable
from dataclasses import dataclass, field
from importlib import resources
from pathlib import Path
from typing import Any

import numpy as np

from biped_slide.config import ConfigError, ControllerConfig, load_config
from biped_slide.controller import BalanceController, Mode
from biped_slide.controller.stop_mpc import StopMPC, StopMPCConfig
from biped_slide.description import RobotDescription, load_description
from biped_slide.equations import names_other_equations, resolve_mode_equations
from biped_slide.errors import BipedSlideError, ModelError
from biped_slide.model import BipedModel
from biped_slide.providers import compiled_provider
from biped_slide.sim.engine import Engine
from biped_slide.sim.faults import FaultConfig
from biped_slide.sim.posture import balanced_posture, release_state
from biped_slide.sim.runner import RunLog, run_closed_loop
from biped_slide.sim.terrain import Friction, Terrain
from biped_slide.terms import TermProvider

#: The simulators :func:`make_engine` builds; ``mujoco`` needs the ``mujoco`` extra.
ENGINES = ("pybullet", "reference", "mujoco")
_CONTROLLER_ROOTS = ("sliding", "standing", "controller")
_CHOICES = {
    "terrain.kind": ("flat", "trapezoid"),
    "scenario.initial_mode": ("sliding", "standing"),
}


class ScenarioError(ConfigError):
    """A scenario name, file, key or value that cannot be used."""


def available_engines() -> tuple[str, ...]:
    """The engines of :data:`ENGINES` whose simulator is installed (MuJoCo is an optional extra)."""
    return tuple(e for e in ENGINES if e != "mujoco" or importlib.util.find_spec("mujoco") is not None)


def scenario_names() -> list[str]:
    """Names of the shipped scenarios."""
    folder = resources.files("biped_slide.config") / "scenarios"
    return sorted(p.name[:-5] for p in folder.iterdir() if p.name.endswith(".toml"))


def _read_toml(path: Path) -> dict:
    try:
        with open(path, "rb") as fh:
            return tomllib.load(fh)
    except FileNotFoundError:
        raise ScenarioError(f"scenario file {str(path)!r} does not exist") from None
    except tomllib.TOMLDecodeError as exc:
        raise ScenarioError(f"scenario file {str(path)!r} is not valid TOML: {exc}") from None


def parse_value(text: str) -> Any:
    """A ``--set`` value: a TOML value (number, bool, string, array), else the bare string."""
    try:
        return tomllib.loads(f"v = {text}")["v"]
    except tomllib.TOMLDecodeError:
        return text


def parse_assignment(text: str) -> tuple[str, Any]:
    """``"key=value"`` -> (key, parsed value)."""
    key, sep, value = text.partition("=")
    key = key.strip()
    if not sep or not re.fullmatch(r"[A-Za-z_][\w-]*(\.[A-Za-z_][\w-]*)+", key):
        raise ScenarioError(f"--set expects KEY=VALUE with a dotted KEY such as release.speed=4.0, got {text!r}")
    return key, parse_value(value.strip())


#: Keys whose value is a table of the user's own (joint name -> value), kept whole.
_TABLE_KEYS = ("release.joints",)
#: Keys a scenario may set that the shipped ones leave out: the robot's foot (its description's
#: otherwise), the faults (:mod:`biped_slide.sim.faults`, all off by default) and the receding-horizon
#: stop (:mod:`biped_slide.controller.stop_mpc`, off by default).
_OPTIONAL_KEYS: dict[str, Any] = {
    "robot.foot_radius": 0.0,
    **{f"faults.{name}": value for name, value in FaultConfig().__dict__.items()},
    **{f"stop_mpc.{name}": value for name, value in StopMPCConfig().__dict__.items()},
}


def _flatten(tree: dict, prefix: str = "") -> dict[str, Any]:
    out: dict[str, Any] = {}
    for k, v in tree.items():
        if isinstance(v, dict) and f"{prefix}{k}" not in _TABLE_KEYS:
            out.update(_flatten(v, f"{prefix}{k}."))
        else:
            out[f"{prefix}{k}"] = v
    return out


def _checked(key: str, value: Any, template: Any) -> Any:
    """``value`` converted to the type of the shipped value, or a ScenarioError naming both."""
    if isinstance(template, bool):
        if isinstance(value, bool):
            return value
    elif isinstance(template, int):
        if isinstance(value, int) and not isinstance(value, bool):
            return value
    elif isinstance(template, float):
        if isinstance(value, int | float) and not isinstance(value, bool):
            value = float(value)
            if math.isfinite(value):
                return value
    elif isinstance(template, str):
        if isinstance(value, str):
            choices = _CHOICES.get(key)
            if choices is None or value in choices:
                return value
            raise ScenarioError(f"scenario key {key!r} must be one of {list(choices)}, got {value!r}")
    else:
        return value
    raise ScenarioError(f"scenario key {key!r} must be a {type(template).__name__}, got {value!r}")


@dataclass
class Scenario:
    """One experiment: the scenario tables and the controller overrides.

    Attributes
    ----------
    values : dict
        Flat dotted keys (``"release.speed"``) to validated values.
    controller_overrides : dict
        Dotted keys rooted at ``sliding``, ``standing`` or ``controller``.
    source : str
        Where the scenario came from (file path).
    """

    values: dict[str, Any]
    controller_overrides: dict[str, Any] = field(default_factory=dict)
    source: str = ""

    def __getitem__(self, key: str) -> Any:
        return self.values[key]

    @property
    def name(self) -> str:
        return str(self.values["scenario.name"])

    def robot(self) -> RobotDescription:
        """The robot's description (``robot.description``: a shipped name or a TOML path)."""
        try:
            return load_description(self["robot.description"])
        except ModelError as exc:
            raise ScenarioError(f"scenario key 'robot.description': {exc}") from None

    def controller_config(self) -> ControllerConfig:
        """The controller parameters: Tables 2-3 and controller.toml, the robot's values, then this scenario's."""
        robot = self.robot()
        return load_config(
            overrides=self.controller_overrides, robot_values=robot.controller, robot_departures=robot.departures
        )

    def model(self, workdir: Path | None = None) -> BipedModel:
        """The robot's model, with ``robot.foot_radius`` if the scenario sets one (see :func:`robot_model`)."""
        return robot_model(self, workdir)

    def terrain(self) -> Terrain:
        """The ground profile of the scenario."""
        if self["terrain.kind"] == "flat":
            return Terrain.flat()
        return Terrain.trapezoid(
            self["terrain.run_in"],
            self["terrain.uphill"],
            self["terrain.top"],
            self["terrain.downhill"],
            self["terrain.run_out"],
            self["terrain.slope_deg"],
        )

    def faults(self) -> FaultConfig:
        """The sensor and actuator faults and the push (``[faults]``; all off unless set)."""
        try:
            return FaultConfig.from_values(self.values)
        except BipedSlideError as exc:
            raise ScenarioError(f"scenario key {exc}") from None

    def stop_mpc(self) -> StopMPCConfig:
        """The receding-horizon stop's settings (``[stop_mpc]``; off unless ``stop_mpc.enabled``)."""
        try:
            return StopMPCConfig.from_values(self.values)
        except BipedSlideError as exc:
            raise ScenarioError(f"scenario key {exc}") from None

    def friction(self) -> Friction:
        """mu(s) along the ground."""
        return Friction(
            self["friction.mean"], self["friction.amplitude"], self["friction.wavelength"], self["friction.phase"]
        )

    def as_tree(self) -> dict:
        """The scenario as nested tables (for logs and reports)."""
        tree: dict = {}
        for dotted, value in {**self.values, **self.controller_overrides}.items():
            node = tree
            *head, last = dotted.split(".")
            for part in head:
                node = node.setdefault(part, {})
            node[last] = value
        return tree


def load_scenario(
    name_or_path: str | Path,
    config: str | Path | None = None,
    overrides: dict[str, Any] | None = None,
) -> Scenario:
    """Read a shipped scenario (by name) or a scenario file, then a user file and overrides.

    Parameters
    ----------
    name_or_path : str or Path
        ``trapezoid``, ``sine-friction``, ``stand-recovery``, or a TOML file
        with the same tables.
    config : str or Path, optional
        A TOML file whose tables override the scenario's (and may hold
        ``[sliding]``, ``[standing]``, ``[controller]`` tables for the controller).
    overrides : dict, optional
        Dotted keys to values, applied last (the CLI's ``--set``).
    """
    text = str(name_or_path)
    names = scenario_names()
    if text in names:
        path = Path(str(resources.files("biped_slide.config") / "scenarios" / f"{text}.toml"))
    elif text.endswith(".toml") or Path(text).exists():
        path = Path(text)
    else:
        raise ScenarioError(f"unknown scenario {text!r}; the shipped ones are {names}, or give a .toml file")
    tree = _read_toml(path)
    template = _read_toml(Path(str(resources.files("biped_slide.config") / "scenarios" / "trapezoid.toml")))
    flat_template = _flatten(template)
    updates: dict[str, Any] = {}
    if config is not None:
        updates.update(_flatten(_read_toml(Path(config))))
    updates.update(overrides or {})
    values = _flatten(tree)
    missing = sorted(set(flat_template) - set(values))
    if missing:
        raise ScenarioError(f"scenario {str(path)!r} lacks the keys {missing}")
    controller_overrides: dict[str, Any] = {}
    values.setdefault("release.joints", {})
    robot = updates.get("robot.description", values.get("robot.description"))
    if isinstance(robot, str):  # the robot's own values for this scenario, under the user's
        try:
            own = load_description(robot).scenario_overrides.get(str(values.get("scenario.name")), {})
        except ModelError as exc:
            raise ScenarioError(f"scenario key 'robot.description': {exc}") from None
        updates = {**own, **updates}
    for key, value in updates.items():
        table = next((t for t in _TABLE_KEYS if key.startswith(t + ".")), None)
        if key.split(".")[0] in _CONTROLLER_ROOTS:
            controller_overrides[key] = value
        elif table is not None:  # release.joints.knee = -1.4
            values[table] = {**values[table], key[len(table) + 1 :]: value}
        elif key in values or key in _OPTIONAL_KEYS:
            values[key] = value
        else:
            raise ScenarioError(
                f"unknown scenario key {key!r}; the keys are {sorted({*values, *_OPTIONAL_KEYS})} "
                "or sliding./standing./controller."
            )
    for key in values:
        template_value = flat_template.get(key, _OPTIONAL_KEYS.get(key, values[key]))
        values[key] = _checked(key, values[key], template_value)
    for table in _TABLE_KEYS:
        if not isinstance(values[table], dict):
            raise ScenarioError(f"scenario key {table!r} must be a table of joint = value, got {values[table]!r}")
        values[table] = {str(k): _checked(f"{table}.{k}", v, 0.0) for k, v in values[table].items()}
    scenario = Scenario(values, controller_overrides, str(path))
    _validate(scenario)
    return scenario


def _validate(s: Scenario) -> None:
    positive = ["scenario.duration", "scenario.dt", "fall.max_airborne", "friction.wavelength"]
    nonnegative = ["release.speed", "release.perturbation", "friction.mean", "friction.amplitude"]
    nonnegative += [key for key in ("robot.foot_radius",) if key in s.values]
    for key in positive:
        if not s[key] > 0.0:
            raise ScenarioError(f"scenario key {key!r} must be positive, got {s[key]!r}")
    for key in nonnegative:
        if not s[key] >= 0.0:
            raise ScenarioError(f"scenario key {key!r} must be >= 0, got {s[key]!r}")
    if s["scenario.seed"] < 0:
        raise ScenarioError(f"scenario key 'scenario.seed' must be >= 0, got {s['scenario.seed']!r}")
    if s["scenario.dt"] > 0.01:
        raise ScenarioError(f"scenario key 'scenario.dt' must be at most 0.01 s, got {s['scenario.dt']!r}")
    s.terrain()
    s.friction()
    s.faults()
    s.stop_mpc()
    s.robot()
    try:
        config = s.controller_config()
    except ConfigError as exc:
        raise ScenarioError(str(exc)) from None
    if names_other_equations(config):  # a researcher's equation is refused here, before anything runs or is written
        resolve_mode_equations(config, s.model())


# ---------------------------------------------------------------------------- running
def robot_model(scenario: Scenario, workdir: Path | None = None) -> BipedModel:
    """The scenario's robot: its description (``robot.description``), with ``robot.foot_radius`` if set (m).

    Another foot radius is written into a copy of the URDF, in ``workdir``
    (a temporary folder by default), so that the engines see it too.
    """
    return BipedModel.from_description(scenario.robot(), scenario.values.get("robot.foot_radius"), workdir)


@dataclass
class ScenarioRun:
    """A finished run: the scenario, its pieces and the log.

    Attributes
    ----------
    scenario : Scenario
        The resolved scenario (a copy).
    engine : str
        One of :data:`ENGINES`.
    model : BipedModel
        The robot that ran.
    terrain : Terrain
    friction : Friction
    controller : BalanceController
        The controller after the run.
    log : RunLog
        Every tick.
    q0, v0 : numpy.ndarray
        The release state.
    stop_mpc : dict or None
        With ``stop_mpc.enabled``, the receding-horizon stop's report
        (:meth:`~biped_slide.controller.stop_mpc.StopMPC.report`); None otherwise.
    """

    scenario: Scenario
    engine: str
    model: BipedModel
    terrain: Terrain
    friction: Friction
    controller: BalanceController
    log: RunLog
    q0: np.ndarray
    v0: np.ndarray
    stop_mpc: dict | None = None

    @property
    def wall_time_s(self) -> float:
        """Wall-clock time of the simulation loop, s."""
        return self.log.wall_time_s

    @property
    def tick_backend(self) -> str:
        """Where the controller's tick ran: ``"c"`` or ``"python"`` (its ``backend``)."""
        return self.controller.backend

    @property
    def loop(self) -> str:
        """Which loop ran the ticks: ``"c"`` (the engine's, in compiled code) or ``"python"`` (the runner's)."""
        return self.log.loop

    @property
    def loop_reason(self) -> str:
        """Why not the loop in C; ``""`` when it was (:func:`~biped_slide.sim.runner.native_loop_reason`)."""
        return self.log.loop_reason

    def execution(self) -> dict[str, str]:
        """What ran, for a run's files: the tick backend and why not C, how the C tick is called, the loop and why.

        Returns
        -------
        dict of str
            ``tick_backend`` (``"c"`` or ``"python"``), ``tick_backend_reason``
            (``""`` for C), ``c_binding`` (``"extension"``, ``"ctypes (...)"``, or
            ``""`` without a C tick), ``loop`` (``"c"`` or ``"python"``) and
            ``loop_reason`` (``""`` for C).
        """
        c = self.controller
        return {
            "tick_backend": c.backend,
            "tick_backend_reason": c.backend_reason,
            "c_binding": c.c_binding,
            "loop": self.log.loop,
            "loop_reason": self.log.loop_reason,
        }


def release(scenario: Scenario, model: BipedModel) -> tuple[np.ndarray, np.ndarray]:
    """The release state (q, v) of Sections 4.1-4.3.

    Sliding scenarios solve the balance joint (the hip) for
    U_sl(q_p) = x + mu y = com_offset (Eq. 11) with the friction under the
    release point; standing ones for x_com = com_offset (the CoM that far
    ahead of the foot).  The torso is at ``release.theta``, the posture
    task's joints at the robot's references, ``release.joints`` (name =
    value) over them.  A nonzero ``release.perturbation`` adds seeded normal
    noise to every posture coordinate.

    A slide that would end within the controller's stopping phase (speed
    v, v / (mu g) < ``controller.stopping.duration`` D) starts where that
    phase would have brought it: the balance line's friction scaled by
    s = v / (mu g D) (the paced target of
    :func:`~biped_slide.controller.stopping.paced_target`), so a release at
    0.1 m/s is not a robot leaning back as for a long slide and stopped at
    once.  Longer slides (the paper's) are released in sliding balance.
    """
    s = scenario
    mu = s.friction()(0.0) if s["scenario.initial_mode"] == "sliding" else 0.0
    stopping = s.controller_config().stopping
    if mu > 0.0 and stopping.enabled and stopping.pace_shift:
        mu *= min(s["release.speed"] / (mu * model.gravity * stopping.duration), 1.0)
    posture = balanced_posture(model, s["release.theta"], s["release.com_offset"], mu=mu, joints=s["release.joints"])
    if s["release.perturbation"] > 0.0:
        rng = np.random.default_rng(s["scenario.seed"])
        posture = posture + rng.normal(0.0, s["release.perturbation"], size=model.n_posture)
    return release_state(model, posture, s["release.speed"])


def make_engine(
    scenario: Scenario,
    engine: str,
    model: BipedModel,
    terrain: Terrain,
    gui: bool = False,
    provider: TermProvider | None = None,
) -> Engine:
    """The simulator for ``engine`` (one of :data:`ENGINES`); ``provider`` gives the reference its model terms.

    The engines' modules are imported here, so that importing this module needs neither PyBullet nor MuJoCo.
    """
    friction = scenario.friction()
    mu = friction.mean if friction.amplitude == 0.0 else friction.on(terrain)
    if engine == "pybullet":
        from biped_slide.sim.pybullet_world import PyBulletWorld

        return PyBulletWorld(
            model,
            mu,
            dt=scenario["scenario.dt"],
            gui=gui,
            terrain=terrain,
            max_airborne=scenario["fall.max_airborne"],
        )
    if engine == "reference":
        from biped_slide.sim.reference import ReferenceSimulator

        return ReferenceSimulator(
            model,
            mu,
            dt=scenario["scenario.dt"],
            terrain=terrain,
            max_airborne=scenario["fall.max_airborne"],
            provider=provider,
        )
    if engine == "mujoco":
        try:
            from biped_slide.sim.mujoco_world import MuJoCoWorld
        except ImportError as exc:
            raise ScenarioError(f"engine 'mujoco' needs MuJoCo (pip install 'biped_slide[mujoco]'): {exc}") from None

        return MuJoCoWorld(
            model,
            mu,
            dt=scenario["scenario.dt"],
            terrain=terrain,
            max_airborne=scenario["fall.max_airborne"],
        )
    raise ScenarioError(f"unknown engine {engine!r}; choose one of {list(ENGINES)}")


def run_scenario(
    scenario: Scenario,
    engine: str = "pybullet",
    duration: float | None = None,
    progress: Callable[[int, int], None] | None = None,
    gui: bool = False,
    workdir: Path | None = None,
) -> ScenarioRun:
    """Run one scenario in closed loop.

    Parameters
    ----------
    scenario : Scenario
    engine : str
        One of :data:`ENGINES` (``pybullet``, ``reference``, ``mujoco``).
    duration : float, optional
        Simulated time, s (default: the scenario's ``scenario.duration``).
    progress : callable, optional
        Called as ``progress(tick, n_ticks)``.
    gui : bool
        PyBullet's GUI (pybullet engine only).
    workdir : Path, optional
        Where a modified URDF (other foot radius) is written.
    """
    if engine not in ENGINES:
        raise ScenarioError(f"unknown engine {engine!r}; choose one of {list(ENGINES)}")
    duration = scenario["scenario.duration"] if duration is None else float(duration)
    if not (math.isfinite(duration) and duration > 0.0):
        raise ScenarioError(f"duration must be a positive number of seconds, got {duration!r}")
    model = robot_model(scenario, workdir)
    terrain = scenario.terrain()
    friction = scenario.friction()
    mode = Mode(scenario["scenario.initial_mode"])
    config = scenario.controller_config()
    equations = resolve_mode_equations(config, model)  # a researcher's equation is verified here, before any step
    provider = compiled_provider(model, equations.unique())
    controller = BalanceController(
        model, config, provider=provider, dt=scenario["scenario.dt"], mode=mode, equations=equations
    )
    controller.set_ground_map(terrain.kinks)
    controller.reset(mode, mu=friction(0.0) if mode is Mode.SLIDING else None)
    sim = make_engine(scenario, engine, model, terrain, gui, provider=provider)
    q0, v0 = release(scenario, model)
    settings = scenario.stop_mpc()
    stop = None
    if settings.enabled:  # the stop planned with the whole body (in Python: it has no C tick)
        stop = StopMPC(controller, terrain, friction.on(terrain), settings)
    try:
        sim.reset(q0, v0)
        log = run_closed_loop(
            stop or controller, sim, duration, progress, engine=engine, faults=scenario.faults(),
            seed=scenario["scenario.seed"],
        )  # fmt: skip
    finally:
        sim.close()
    return ScenarioRun(
        copy.deepcopy(scenario), engine, model, terrain, friction, controller, log, q0, v0,
        stop_mpc=stop.report() if stop is not None else None,
    )  # fmt: skip
