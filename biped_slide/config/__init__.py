"""Controller parameters as data (TOML), validated on load.

Three files ship beside this module:

* ``sliding.toml``: Table 2 (sliding balance, Section 4.1),
* ``standing.toml``: Table 3 (standing recovery, Section 4.3),
* ``controller.toml``: what the paper leaves open (knee reference, limits,
  friction-estimate filter, mode-switch thresholds, stopping, flight, the QP solver).

:func:`load_config` reads them (or files of the user's), applies dotted-key
overrides such as ``{"sliding.epsilon": 0.03}``, and validates every value;
an error names the file, the key and the bad value.
"""

from __future__ import annotations

import math
import tomllib
from collections.abc import Mapping
from dataclasses import MISSING, dataclass, field, fields
from importlib import resources
from pathlib import Path
from typing import Any

from biped_slide.errors import BipedSlideError


class ConfigError(BipedSlideError):
    """A parameter file or override is missing, malformed or out of range."""


_POSITIVE = "positive"
_NONNEGATIVE = "nonnegative"
_ANY = "any"


_REQUIRED = object()


def _field(check: str = _POSITIVE, doc: str = "", choices: tuple[str, ...] = (), default: Any = _REQUIRED) -> Any:
    """A parameter; one with a ``default`` may be left out of a file (files written before it existed)."""
    metadata = {"check": check, "doc": doc, "choices": choices}
    if default is _REQUIRED:
        return field(metadata=metadata)
    return field(default=default, metadata=metadata)


@dataclass(frozen=True)
class TorsoParams:
    """K_theta of Eqs. (21)-(25) plus the torso reference angle."""

    rho_E: float = _field(doc="kg m^2/s")
    delta_rho_E: float = _field(doc="kg m^2/s")
    rho_U: float = _field(doc="m")
    delta_rho_U: float = _field(doc="m")
    delta_theta: float = _field(doc="rad")
    delta_thetadot: float = _field(doc="rad/s")
    beta_theta: float = _field(_NONNEGATIVE, "m")
    beta_thetadot: float = _field(_NONNEGATIVE, "m")
    theta_ref: float = _field(_ANY, "rad")
    integral_rate: float = _field(_NONNEGATIVE, "m/s", default=0.0)
    integral_max: float = _field(_NONNEGATIVE, "m", default=0.0)
    integral_hold_time: float = _field(
        _NONNEGATIVE, "s: the integral holds while the torso returns within this of its reference; 0 never", default=0.0
    )


@dataclass(frozen=True)
class PDParams:
    """K_X = [Kp1, Delta_X, Kd1, k_c, Kp2, Delta_Xdot] of Eqs. (36)-(37)."""

    kp1: float = _field(_NONNEGATIVE)
    delta_x: float = _field()
    kd1: float = _field(_NONNEGATIVE)
    kc: float = _field(_NONNEGATIVE)
    kp2: float = _field(_NONNEGATIVE)
    delta_xdot: float = _field()


@dataclass(frozen=True)
class QPParams:
    """Weights and contact-force proportions of Eqs. (30)-(31), (48)-(51)."""

    rho_U: float = _field()
    rho_q: float = _field()
    alpha_max: float = _field()
    alpha_min: float = _field(_NONNEGATIVE)


@dataclass(frozen=True)
class ConstraintSpec:
    """A researcher's constraint or task by reference: ``module:Class`` (or ``file.py:Class``) and its parameters."""

    reference: str
    parameters: dict[str, Any]


@dataclass(frozen=True)
class ModeParams:
    """One mode's parameter set (Table 2 or Table 3).

    ``equation`` names the convergence equation: a shipped one (``sliding``,
    ``standing``) or a reference ``module:attribute`` / ``path/to/file.py:attribute``
    to a ``ConvergenceEquation`` or a factory of one (resolved by
    :mod:`biped_slide.equations`).  ``parameters`` are the values of the
    equation's parameters other than the friction coefficient;
    ``constraints`` the extra rows of the mode's QP.  ``parameter_rate_time_constant``
    [s] adds to the rate of U that the PD damps (Eqs. 36-37) the part that
    comes from the equation's friction parameter following mu*, low-passed
    with this time constant (:mod:`biped_slide.controller.rate`); 0 is the
    paper's rate J_U qdot.
    """

    equation: str
    epsilon: float
    torso: TorsoParams
    pd_U: PDParams
    pd_posture: PDParams
    qp: QPParams
    parameters: dict[str, float] = field(default_factory=dict)
    constraints: tuple[ConstraintSpec, ...] = ()
    parameter_rate_time_constant: float = 0.0


@dataclass(frozen=True)
class LimitParams:
    """Variable limits u_min < u < u_max of Eq. (29); the torque limits are the robot's, times ``tau_scale``."""

    tau_scale: float = _field(doc="the robot description's torque limits are multiplied by this")
    qdd_max: float = _field(doc="m/s^2 or rad/s^2")
    slack_max: float = _field()


@dataclass(frozen=True)
class FrictionParams:
    """Friction estimate of Eq. (15) and the standing reference mu_0."""

    mu_0: float = _field()
    fy_min_ratio: float = _field()
    time_constant: float = _field(_NONNEGATIVE, "s")
    mu_abs_max: float = _field()
    friction_margin: float = _field()
    slid_mu: float = _field(
        _NONNEGATIVE,
        "the standing cone's mu once the foot has slid and the ground's friction is read (0: mu_0 always)",
        default=0.0,
    )


@dataclass(frozen=True)
class SwitchParams:
    """Hysteresis of the sliding/standing switch."""

    stop_speed: float = _field(doc="m/s")
    stop_time: float = _field(_NONNEGATIVE, "s")
    slip_speed: float = _field(doc="m/s")
    stuck_time: float = _field(_NONNEGATIVE, "s: stopped this long where the slope should not hold it", default=0.2)


@dataclass(frozen=True)
class StoppingParams:
    """The stopping strategy that ends a slide (biped_slide's, not the paper's)."""

    enabled: bool
    duration: float = _field(doc="s")
    pace_shift: bool
    exit_duration: float = _field(doc="s")
    pace_speed: float = _field(_NONNEGATIVE, "m/s")
    reversal_duration: float = _field(doc="s: a slide that turns blends its balance line over this on each side")
    plan_shift: bool = _field(doc="start the stopping phase early enough for the CoM's shift", default=True)
    capture: bool = _field(doc="track the CoM rate that captures the stop where the PD's is too slow", default=False)
    capture_max_rate: float = _field(doc="m/s: the fastest planned rate of the CoM towards the foot", default=1.0)
    capture_max_accel: float = _field(doc="m/s^2: the CoM's acceleration towards the planned rate", default=20.0)


@dataclass(frozen=True)
class GroundParams:
    """The ground's slope from the foot's motion and the stick test (biped_slide's, not the paper's)."""

    slope_speed: float = _field(doc="m/s: the slope is read from the foot's velocity only above this speed")
    time_constant: float = _field(_NONNEGATIVE, "s: low-pass filter of the slope and friction estimates")
    stick_margin: float = _field(doc="a stopped foot stays when mu >= stick_margin tan|slope|")
    preview_duration: float = _field(
        _NONNEGATIVE, "s: the sliding target turns over this time on each side of a slope change of the ground map"
    )
    slope_max: float = _field(
        doc="rad: the slope one tick's foot velocity reads is held within +-slope_max (pi/2: not at all)",
        default=math.pi / 2,
    )


@dataclass(frozen=True)
class ContactParams:
    """The contact model of the standing QP (biped_slide's, not the paper's)."""

    rolling: bool = _field(
        doc="standing: the sphere foot rolls without slipping (the contact point moves as the foot turns) instead of "
        "its centre staying fixed",
        default=False,
    )


@dataclass(frozen=True)
class FlightParams:
    """When the foot counts as off the ground, and what the joints do then (biped_slide's, not the paper's)."""

    fy_max: float = _field(_NONNEGATIVE, "N: measured F_y at or below this is flight")
    landing: bool = _field(
        doc="in flight the joints place the foot for the landing (the mode's U on its target, the leg extending); "
        "false: zero torque",
        default=False,
    )
    extension_rate: float = _field(_NONNEGATIVE, "m/s: with landing, the rate the leg extends at", default=1.0)
    extension_max: float = _field(_NONNEGATIVE, "m: with landing, the leg's extension beyond take-off", default=0.15)
    height_kp: float = _field(_NONNEGATIVE, "1/s^2: with landing, the leg length's PD", default=100.0)
    height_kd: float = _field(_NONNEGATIVE, "1/s: with landing, the leg length's PD", default=20.0)


#: The QP solvers a config may name (those of :mod:`biped_slide.controller.solvers`).
SOLVER_NAMES: tuple[str, ...] = ("proxsuite", "daqp", "quadprog", "osqp")


@dataclass(frozen=True)
class SolverParams:
    """Which QP solver the controller calls (``biped_slide.controller.solvers``)."""

    name: str = _field(_ANY, "the solver", SOLVER_NAMES)


#: Where the controller's tick runs (``controller.backend``): ``auto`` the C tick when it can be built, else Python.
BACKEND_NAMES: tuple[str, ...] = ("auto", "c", "python")


@dataclass(frozen=True)
class ControllerConfig:
    """Everything :class:`~biped_slide.controller.BalanceController` needs.

    ``backend`` is ``controller.backend``: ``"c"`` (the whole tick as compiled C,
    :mod:`biped_slide.controller.ctick`), ``"python"``, or ``"auto"`` (C when the
    controller can have it, else Python).
    """

    sliding: ModeParams
    standing: ModeParams
    limits: LimitParams
    friction: FrictionParams
    switch: SwitchParams
    stopping: StoppingParams
    ground: GroundParams
    flight: FlightParams
    solver: SolverParams
    contact: ContactParams = ContactParams()
    backend: str = "auto"
    #: ``controller.stages``: stages of the control law replaced by reference, stage name -> ``module:function``
    #: (biped_slide.controller.law.DEFAULT_STAGES names them; both backends run the replacement).
    stages: dict[str, str] = field(default_factory=dict)


def settings_from_keys(cls: type, table: str, values: Mapping[str, Any], what: str) -> Any:
    """A dataclass ``cls`` from a scenario's flat keys ``<table>.<field>``; absent keys keep their default.

    ``what`` names the keys in the error for a key that is no field of ``cls``.

    Raises
    ------
    BipedSlideError
        Naming the unknown keys and the known ones.
    """
    names = {f.name for f in fields(cls)}
    prefix = f"{table}."
    given = {k.removeprefix(prefix): v for k, v in values.items() if k.startswith(prefix)}
    unknown = sorted(set(given) - names)
    if unknown:
        raise BipedSlideError(f"unknown {what} key(s) {[prefix + u for u in unknown]}; they are {sorted(names)}")
    return cls(**given)


def default_path(name: str) -> Path:
    """Path of a shipped parameter file (``sliding``, ``standing``, ``controller`` or ``departures``)."""
    return Path(str(resources.files("biped_slide.config") / f"{name}.toml"))


def _read(path: Path) -> dict:
    try:
        with path.open("rb") as fh:
            return tomllib.load(fh)
    except FileNotFoundError:
        raise ConfigError(f"parameter file not found: {path}") from None
    except tomllib.TOMLDecodeError as exc:
        raise ConfigError(f"malformed TOML in {path}: {exc}") from None


def _number(where: str, value: Any) -> float:
    if isinstance(value, bool) or not isinstance(value, int | float):
        raise ConfigError(f"{where} must be a number, got {value!r}")
    value = float(value)
    if not math.isfinite(value):
        raise ConfigError(f"{where} must be finite, got {value!r}")
    return value


def _check(where: str, check: str, value: float) -> None:
    if check == _POSITIVE and not value > 0.0:
        raise ConfigError(f"{where} must be > 0, got {value!r}")
    if check == _NONNEGATIVE and not value >= 0.0:
        raise ConfigError(f"{where} must be >= 0, got {value!r}")


def _check_keys(data: Any, names: list[str], where: str, optional: tuple[str, ...] = ()) -> None:
    """Raise :class:`ConfigError` unless ``data`` is a table with ``names`` (those in ``optional`` may be absent)."""
    if not isinstance(data, dict):
        raise ConfigError(f"{where} must be a table, got {data!r}")
    unknown = sorted(set(data) - set(names))
    if unknown:
        raise ConfigError(f"unknown key(s) {unknown} in {where}; expected {names}")
    missing = [n for n in names if n not in data and n not in optional]
    if missing:
        raise ConfigError(f"missing key(s) {missing} in {where}")


def _build(cls: type, data: Any, where: str) -> Any:
    defaulted = tuple(f.name for f in fields(cls) if f.default is not MISSING)
    _check_keys(data, [f.name for f in fields(cls)], where, defaulted)
    values = {}
    for f in fields(cls):
        key = f"{where}.{f.name}"
        if f.name not in data:
            continue  # its default
        raw = data[f.name]
        if f.type == "bool":
            if not isinstance(raw, bool):
                raise ConfigError(f"{key} must be true or false, got {raw!r}")
            values[f.name] = raw
        elif f.type == "str":
            choices = f.metadata["choices"]
            if not isinstance(raw, str) or (choices and raw not in choices):
                expected = f"one of {list(choices)}" if choices else "a string"
                raise ConfigError(f"{key} must be {expected}, got {raw!r}")
            values[f.name] = raw
        elif f.type in ("tuple[float, ...]",):
            if not isinstance(raw, list) or not raw:
                raise ConfigError(f"{key} must be a non-empty list of numbers, got {raw!r}")
            items = tuple(_number(f"{key}[{i}]", x) for i, x in enumerate(raw))
            for i, x in enumerate(items):
                _check(f"{key}[{i}]", f.metadata["check"], x)
            values[f.name] = items
        else:
            x = _number(key, raw)
            _check(key, f.metadata["check"], x)
            values[f.name] = x
    return cls(**values)


def _constraints(raw: Any, where: str) -> tuple[ConstraintSpec, ...]:
    if not isinstance(raw, list):
        raise ConfigError(f"{where} must be a list of {{ class = 'module:Class', parameters = {{...}} }}, got {raw!r}")
    out = []
    for k, entry in enumerate(raw):
        here = f"{where}[{k}]"
        if not isinstance(entry, dict):
            raise ConfigError(f"{here} must be a table {{ class = 'module:Class', parameters = {{...}} }}: {entry!r}")
        unknown = sorted(set(entry) - {"class", "parameters"})
        if unknown:
            raise ConfigError(f"unknown key(s) {unknown} in {here}; expected ['class', 'parameters']")
        reference = entry.get("class")
        if not isinstance(reference, str) or ":" not in reference:
            raise ConfigError(f"{here}.class must be a reference 'module:Class' or 'file.py:Class', got {reference!r}")
        parameters = entry.get("parameters", {})
        if not isinstance(parameters, dict):
            raise ConfigError(f"{here}.parameters must be a table, got {parameters!r}")
        out.append(ConstraintSpec(reference, dict(parameters)))
    return tuple(out)


def _mode(data: dict, where: str) -> ModeParams:
    optional = {"parameters": {}, "constraints": [], "parameter_rate_time_constant": 0.0}
    data = {**optional, **data}
    _check_keys(data, ["equation", "epsilon", "torso", "pd_U", "pd_posture", "qp", *optional], where)
    equation = data["equation"]
    if not isinstance(equation, str) or not equation.strip():
        raise ConfigError(
            f"{where}.equation must name an equation (a shipped one or 'module:attribute'), got {equation!r}"
        )
    epsilon = _number(f"{where}.epsilon", data["epsilon"])
    _check(f"{where}.epsilon", _POSITIVE, epsilon)
    rate_tc = _number(f"{where}.parameter_rate_time_constant", data["parameter_rate_time_constant"])
    _check(f"{where}.parameter_rate_time_constant", _NONNEGATIVE, rate_tc)
    params = data["parameters"]
    if not isinstance(params, dict):
        raise ConfigError(f"{where}.parameters must be a table of numbers, got {params!r}")
    mode = ModeParams(
        equation=equation.strip(),
        epsilon=epsilon,
        torso=_build(TorsoParams, data["torso"], f"{where}.torso"),
        pd_U=_build(PDParams, data["pd_U"], f"{where}.pd_U"),
        pd_posture=_build(PDParams, data["pd_posture"], f"{where}.pd_posture"),
        qp=_build(QPParams, data["qp"], f"{where}.qp"),
        parameters={str(k): _number(f"{where}.parameters.{k}", v) for k, v in params.items()},
        constraints=_constraints(data["constraints"], f"{where}.constraints"),
        parameter_rate_time_constant=rate_tc,
    )
    qp = mode.qp
    if not qp.alpha_min < qp.alpha_max:
        raise ConfigError(f"{where}.qp: alpha_min ({qp.alpha_min!r}) must be < alpha_max ({qp.alpha_max!r})")
    t = mode.torso
    for name, width in (("rho_E", "delta_rho_E"), ("rho_U", "delta_rho_U")):
        if getattr(t, width) > getattr(t, name):
            raise ConfigError(
                f"{where}.torso.{width} ({getattr(t, width)!r}) must not exceed {where}.torso.{name} "
                f"({getattr(t, name)!r})"
            )
    return mode


#: Tables whose keys are the user's own (an equation's parameters): an override may add one.
OPEN_TABLES = ("sliding.parameters", "standing.parameters", "controller.stages")


def apply_overrides(tree: dict[str, dict], overrides: dict[str, Any]) -> None:
    """Set dotted keys (``"sliding.torso.rho_E"``) in a tree of parsed TOML tables.

    Raises :class:`ConfigError` for a key that does not exist; a key directly
    under one of :data:`OPEN_TABLES` may be added.
    """
    for table in OPEN_TABLES:
        root, name = table.split(".")
        if isinstance(tree.get(root), dict):
            tree[root].setdefault(name, {})
    for dotted, value in overrides.items():
        parts = dotted.split(".")
        node: Any = tree
        for i, part in enumerate(parts):
            last = i == len(parts) - 1
            if last and isinstance(node, dict) and part not in node and ".".join(parts[:i]) in OPEN_TABLES:
                node[part] = value
                break
            if not isinstance(node, dict) or part not in node:
                raise ConfigError(f"unknown parameter {dotted!r} (no {'.'.join(parts[: i + 1])!r})")
            if last:
                if isinstance(node[part], dict):
                    raise ConfigError(f"parameter {dotted!r} is a table, not a value")
                node[part] = value
            else:
                node = node[part]


def read_departures(departures: bool | str | Path | Mapping[str, Any] = True) -> dict[str, Any]:
    """The departures from Tables 2-3 as dotted keys: the shipped ``departures.toml`` (True), none (False), a
    file's, or a table already read (a robot description's ``[departures]``).

    Raises
    ------
    ConfigError
        For a file that is not a ``[departures]`` table of dotted keys to values.
    """
    if departures is False:
        return {}
    if isinstance(departures, Mapping):
        where, table = "departures", dict(departures)
    else:
        path = default_path("departures") if departures is True else Path(departures)
        data = _read(path)
        table = data.get("departures")
        where = str(path)
        if set(data) != {"departures"} or not isinstance(table, dict):
            raise ConfigError(f"{path} must hold one [departures] table of dotted keys, got tables {sorted(data)}")
    for key, value in table.items():
        if key.split(".")[0] not in ("sliding", "standing", "controller") or isinstance(value, dict):
            raise ConfigError(f"{where}: departure {key!r} must be a dotted key under sliding, standing or controller")
    return dict(table)


def load_config(
    sliding: str | Path | None = None,
    standing: str | Path | None = None,
    controller: str | Path | None = None,
    overrides: dict[str, Any] | None = None,
    departures: bool | str | Path | None = None,
    robot_values: Mapping[str, Any] | None = None,
    robot_departures: Mapping[str, Any] | None = None,
) -> ControllerConfig:
    """Read and validate the three parameter files.

    Parameters
    ----------
    sliding, standing, controller : str or Path, optional
        Parameter files; the shipped ones when omitted.
    overrides : dict, optional
        Dotted keys rooted at ``sliding``, ``standing`` or ``controller``,
        for example ``{"controller.limits.tau_scale": 0.5}``, applied last.
    departures : bool or str or Path, optional
        biped_slide's departures from Tables 2-3 (``departures.toml``: dotted
        keys, applied before ``overrides``, to the shipped files only); False
        runs the tables as the paper prints them; a path reads another such
        file.  None (the default) follows the key ``controller.departures``
        (true in the shipped file; ``--set controller.departures=false``).
    robot_values : mapping, optional
        A robot's own values of the tables (its description's
        ``[controller]``), applied before the departures.
    robot_departures : mapping, optional
        A robot's own departures (its description's ``[departures]``, the
        same design scaled to its size), used in place of the shipped
        ``departures.toml`` whenever the departures are on.

    Notes
    -----
    The order: the files, the robot's values, the departures, ``overrides``.
    """
    paths = {
        "sliding": Path(sliding) if sliding else default_path("sliding"),
        "standing": Path(standing) if standing else default_path("standing"),
        "controller": Path(controller) if controller else default_path("controller"),
    }
    tree = {name: _read(path) for name, path in paths.items()}
    shipped = {name for name, given in (("sliding", sliding), ("standing", standing), ("controller", controller))
               if not given}  # fmt: skip
    if departures is None:
        default = {**(robot_values or {}), **(overrides or {})}.get("controller.departures")
        departures = tree["controller"].get("departures", True) if default is None else default
        if not isinstance(departures, bool):
            raise ConfigError(f"controller.departures must be true or false, got {departures!r}")
    if departures is True and robot_departures is not None:
        departures = robot_departures
    changes = {k: v for k, v in read_departures(departures).items() if k.split(".")[0] in shipped}
    apply_overrides(tree, dict(robot_values or {}))
    apply_overrides(tree, changes)
    apply_overrides(tree, overrides or {})
    ctrl = {"backend": "auto", **tree["controller"]}
    ctrl.setdefault("stages", {})
    _check_keys(
        ctrl,
        ["backend", "departures", "limits", "friction", "switch", "stopping", "ground", "flight", "solver", "contact",
         "stages"],
        f"controller ({paths['controller']})",
        optional=("departures", "contact", "stages"),
    )  # fmt: skip
    stages = ctrl["stages"]
    if not isinstance(stages, dict) or not all(isinstance(k, str) and isinstance(v, str) for k, v in stages.items()):
        raise ConfigError(f"controller.stages must be a table of stage = 'module:function', got {stages!r}")
    backend = ctrl["backend"]
    if not isinstance(backend, str) or backend not in BACKEND_NAMES:
        raise ConfigError(f"controller.backend must be one of {list(BACKEND_NAMES)}, got {backend!r}")
    config = ControllerConfig(
        sliding=_mode(tree["sliding"], "sliding"),
        standing=_mode(tree["standing"], "standing"),
        limits=_build(LimitParams, ctrl["limits"], "controller.limits"),
        friction=_build(FrictionParams, ctrl["friction"], "controller.friction"),
        switch=_build(SwitchParams, ctrl["switch"], "controller.switch"),
        stopping=_build(StoppingParams, ctrl["stopping"], "controller.stopping"),
        ground=_build(GroundParams, ctrl["ground"], "controller.ground"),
        flight=_build(FlightParams, ctrl["flight"], "controller.flight"),
        solver=_build(SolverParams, ctrl["solver"], "controller.solver"),
        contact=_build(ContactParams, ctrl.get("contact", {}), "controller.contact"),
        backend=backend,
        stages={str(k): v.strip() for k, v in stages.items()},
    )
    if config.stopping.exit_duration <= config.stopping.duration:  # no hysteresis: the mode flips every tick
        raise ConfigError(
            f"controller.stopping.exit_duration ({config.stopping.exit_duration!r}) must exceed duration "
            f"({config.stopping.duration!r}) for hysteresis"
        )
    if config.switch.slip_speed <= config.switch.stop_speed:
        raise ConfigError(
            f"controller.switch.slip_speed ({config.switch.slip_speed!r}) must exceed stop_speed "
            f"({config.switch.stop_speed!r}) for hysteresis"
        )
    if config.friction.friction_margin > 1.0:
        raise ConfigError(f"controller.friction.friction_margin must be <= 1, got {config.friction.friction_margin!r}")
    return config
