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
from dataclasses import dataclass, field, fields
from importlib import resources
from pathlib import Path
from typing import Any

from biped_slide.errors import BipedSlideError


class ConfigError(BipedSlideError):
    """A parameter file or override is missing, malformed or out of range."""


_POSITIVE = "positive"
_NONNEGATIVE = "nonnegative"
_ANY = "any"


def _field(check: str = _POSITIVE, doc: str = "", choices: tuple[str, ...] = ()) -> Any:
    return field(metadata={"check": check, "doc": doc, "choices": choices})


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
class ModeParams:
    """One mode's parameter set (Table 2 or Table 3)."""

    equation: str
    epsilon: float
    torso: TorsoParams
    pd_U: PDParams
    pd_knee: PDParams
    qp: QPParams


@dataclass(frozen=True)
class KneeParams:
    """The knee task's reference (Section 2.5)."""

    q2_ref: float = _field(_ANY, "rad")


@dataclass(frozen=True)
class LimitParams:
    """Variable limits u_min < u < u_max of Eq. (29)."""

    tau_max: tuple[float, ...] = _field(doc="N m, one per actuated joint")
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


@dataclass(frozen=True)
class SwitchParams:
    """Hysteresis of the sliding/standing switch."""

    stop_speed: float = _field(doc="m/s")
    stop_time: float = _field(_NONNEGATIVE, "s")
    slip_speed: float = _field(doc="m/s")


@dataclass(frozen=True)
class StoppingParams:
    """The stopping strategy that ends a slide (biped_slide's, not the paper's)."""

    enabled: bool
    duration: float = _field(doc="s")
    pace_shift: bool
    exit_duration: float = _field(doc="s")
    pace_speed: float = _field(_NONNEGATIVE, "m/s")


@dataclass(frozen=True)
class FlightParams:
    """When the foot counts as off the ground (biped_slide's, not the paper's)."""

    fy_max: float = _field(_NONNEGATIVE, "N: measured F_y at or below this is flight")


#: The QP solvers a config may name (those of :mod:`biped_slide.controller.solvers`).
SOLVER_NAMES: tuple[str, ...] = ("proxsuite", "daqp", "quadprog", "osqp")


@dataclass(frozen=True)
class SolverParams:
    """Which QP solver the controller calls (``biped_slide.controller.solvers``)."""

    name: str = _field(_ANY, "the solver", SOLVER_NAMES)


@dataclass(frozen=True)
class ControllerConfig:
    """Everything :class:`~biped_slide.controller.BalanceController` needs."""

    sliding: ModeParams
    standing: ModeParams
    knee: KneeParams
    limits: LimitParams
    friction: FrictionParams
    switch: SwitchParams
    stopping: StoppingParams
    flight: FlightParams
    solver: SolverParams


def default_path(name: str) -> Path:
    """Path of a shipped parameter file (``sliding``, ``standing`` or ``controller``)."""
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


def _check_keys(data: Any, names: list[str], where: str) -> None:
    """Raise :class:`ConfigError` unless ``data`` is a table with exactly ``names``."""
    if not isinstance(data, dict):
        raise ConfigError(f"{where} must be a table, got {data!r}")
    unknown = sorted(set(data) - set(names))
    if unknown:
        raise ConfigError(f"unknown key(s) {unknown} in {where}; expected {names}")
    missing = [n for n in names if n not in data]
    if missing:
        raise ConfigError(f"missing key(s) {missing} in {where}")


def _build(cls: type, data: Any, where: str) -> Any:
    _check_keys(data, [f.name for f in fields(cls)], where)
    values = {}
    for f in fields(cls):
        key = f"{where}.{f.name}"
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


def _mode(data: dict, where: str, expected_equation: str) -> ModeParams:
    _check_keys(data, ["equation", "epsilon", "torso", "pd_U", "pd_knee", "qp"], where)
    if data["equation"] != expected_equation:
        raise ConfigError(f"{where}.equation must be {expected_equation!r}, got {data['equation']!r}")
    epsilon = _number(f"{where}.epsilon", data["epsilon"])
    _check(f"{where}.epsilon", _POSITIVE, epsilon)
    mode = ModeParams(
        equation=data["equation"],
        epsilon=epsilon,
        torso=_build(TorsoParams, data["torso"], f"{where}.torso"),
        pd_U=_build(PDParams, data["pd_U"], f"{where}.pd_U"),
        pd_knee=_build(PDParams, data["pd_knee"], f"{where}.pd_knee"),
        qp=_build(QPParams, data["qp"], f"{where}.qp"),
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


def apply_overrides(tree: dict[str, dict], overrides: dict[str, Any]) -> None:
    """Set dotted keys (``"sliding.torso.rho_E"``) in a tree of parsed TOML tables.

    Raises :class:`ConfigError` for a key that does not exist.
    """
    for dotted, value in overrides.items():
        parts = dotted.split(".")
        node: Any = tree
        for i, part in enumerate(parts):
            if not isinstance(node, dict) or part not in node:
                raise ConfigError(f"unknown parameter {dotted!r} (no {'.'.join(parts[: i + 1])!r})")
            if i == len(parts) - 1:
                if isinstance(node[part], dict):
                    raise ConfigError(f"parameter {dotted!r} is a table, not a value")
                node[part] = value
            else:
                node = node[part]


def load_config(
    sliding: str | Path | None = None,
    standing: str | Path | None = None,
    controller: str | Path | None = None,
    overrides: dict[str, Any] | None = None,
) -> ControllerConfig:
    """Read and validate the three parameter files.

    Parameters
    ----------
    sliding, standing, controller : str or Path, optional
        Parameter files; the shipped ones when omitted.
    overrides : dict, optional
        Dotted keys rooted at ``sliding``, ``standing`` or ``controller``,
        for example ``{"controller.limits.tau_max": [100, 100]}``.
    """
    paths = {
        "sliding": Path(sliding) if sliding else default_path("sliding"),
        "standing": Path(standing) if standing else default_path("standing"),
        "controller": Path(controller) if controller else default_path("controller"),
    }
    tree = {name: _read(path) for name, path in paths.items()}
    apply_overrides(tree, overrides or {})
    ctrl = tree["controller"]
    _check_keys(
        ctrl,
        ["knee", "limits", "friction", "switch", "stopping", "flight", "solver"],
        f"controller ({paths['controller']})",
    )
    config = ControllerConfig(
        sliding=_mode(tree["sliding"], "sliding", "sliding"),
        standing=_mode(tree["standing"], "standing", "standing"),
        knee=_build(KneeParams, ctrl["knee"], "controller.knee"),
        limits=_build(LimitParams, ctrl["limits"], "controller.limits"),
        friction=_build(FrictionParams, ctrl["friction"], "controller.friction"),
        switch=_build(SwitchParams, ctrl["switch"], "controller.switch"),
        stopping=_build(StoppingParams, ctrl["stopping"], "controller.stopping"),
        flight=_build(FlightParams, ctrl["flight"], "controller.flight"),
        solver=_build(SolverParams, ctrl["solver"], "controller.solver"),
    )
    if config.stopping.exit_duration < config.stopping.duration:
        raise ConfigError(
            f"controller.stopping.exit_duration ({config.stopping.exit_duration!r}) must not be below duration "
            f"({config.stopping.duration!r})"
        )
    if config.switch.slip_speed <= config.switch.stop_speed:
        raise ConfigError(
            f"controller.switch.slip_speed ({config.switch.slip_speed!r}) must exceed stop_speed "
            f"({config.switch.stop_speed!r}) for hysteresis"
        )
    if config.friction.friction_margin > 1.0:
        raise ConfigError(f"controller.friction.friction_margin must be <= 1, got {config.friction.friction_margin!r}")
    return config
