"""Robot descriptions: a URDF plus a small TOML that names the roles of its joints and frames.

This module only reads and checks the TOML (no Pinocchio): the model is
built from it by :meth:`biped_slide.model.BipedModel.from_description`, which
also checks the roles against the URDF.

A description (``urdf/<name>.toml`` in the repository, shipped in the wheel as
the package ``biped_slide.robots``, or a user's TOML anywhere) reads:

.. code-block:: toml

    [robot]
    name = "point_foot_biped"
    urdf = "point_foot_biped.urdf"      # relative to this file
    summary = "the Table 1 biped of the paper"

    [roles]
    base = ["base_x", "base_z"]         # the planar base: prismatic forward, then up
    torso = "theta"                     # revolute: the torso angle from the vertical
    foot = { frame = "foot", radius = 0.02 }
    actuated = ["hip", "knee"]
    torque_limits = [150.0, 150.0]      # N m (N for a prismatic joint), one per actuated joint
    balance_joint = "hip"               # solved at release to put the CoM on its target

    [posture]                           # the posture task (Eqs. 33-35): joint = reference [rad or m]
    knee = -1.5707963267948966

    [controller]                        # optional: values other than Tables 2-3 for this robot
    "sliding.epsilon" = 0.03

    [departures]                        # optional: biped_slide's departures from Tables 2-3 at this robot's
    "standing.torso.beta_theta" = 0.003 # size, in place of the shipped departures.toml (off with
                                        # controller.departures = false, like the shipped ones)

    [scenarios]                         # optional: the shipped scenarios that make physical sense for it
    names = ["trapezoid", "sine-friction", "stand-recovery"]

    [scenarios.overrides.stand-recovery]   # optional: scenario keys for this robot (a smaller robot's own
    "release.com_offset" = 0.014           # version of an experiment); the user's --set still wins

:func:`load_description` reads one by shipped name or path;
:func:`with_foot_radius` writes a copy of a URDF with another foot radius
(so that the engines, which read the URDF, see the same sphere as the model).
"""

from __future__ import annotations

import math
import tempfile
import tomllib
import xml.etree.ElementTree as ET
from dataclasses import dataclass, field
from importlib import resources
from pathlib import Path
from typing import Any

from biped_slide.errors import ModelError

#: The description of the paper's Table 1 biped, the default robot.
DEFAULT_ROBOT = "point_foot_biped"


def _robots_folder() -> Path:
    return Path(str(resources.files("biped_slide.robots")))


def shipped_robots() -> list[str]:
    """Names of the shipped robot descriptions."""
    return sorted(p.stem for p in _robots_folder().glob("*.toml"))


@dataclass(frozen=True)
class RobotRoles:
    """What each joint and frame of a robot's URDF is for.

    Attributes
    ----------
    base : tuple[str, str]
        The planar base's prismatic joints, forward then up (q_b = [x_b, y_b]).
    torso : str
        The revolute joint of the torso angle theta (the first posture coordinate).
    foot_frame : str
        The frame at the centre of the foot sphere.
    foot_radius : float
        The sphere's radius, m.
    actuated : tuple[str, ...]
        The actuated joints, in the order of tau.
    torque_limits : tuple[float, ...]
        |tau| bound per actuated joint, N m (N for a prismatic joint).
    posture : tuple[tuple[str, float], ...]
        The posture task's joints with their references (Eqs. 33-35; the knee
        at -90 degrees for the paper's biped), rad or m.
    balance_joint : str
        The joint solved at release so that the CoM is on its target.
    """

    base: tuple[str, ...]
    torso: str
    foot_frame: str
    foot_radius: float
    actuated: tuple[str, ...]
    torque_limits: tuple[float, ...]
    posture: tuple[tuple[str, float], ...]
    balance_joint: str

    def with_foot_radius(self, radius: float) -> RobotRoles:
        """The same roles with another foot radius (m)."""
        return RobotRoles(**{**self.__dict__, "foot_radius": float(radius)})


@dataclass(frozen=True)
class RobotDescription:
    """A robot: its URDF, the roles of its joints, and what it needs of the controller.

    Attributes
    ----------
    name : str
        Identifier (the TOML's ``robot.name``).
    urdf : Path
        The URDF file.
    roles : RobotRoles
        Base, torso, foot, actuated joints and their torque limits, the
        posture task's joints and references, the balance joint.
    summary : str
        One line for reports.
    controller : dict
        Dotted controller keys (``"sliding.epsilon"``) with this robot's values,
        applied under a scenario's own overrides.
    departures : dict or None
        Dotted keys: this robot's own version of biped_slide's departures from
        Tables 2-3 (the shipped ``departures.toml``, scaled to its size), used
        in its place while ``controller.departures`` is on; None: the shipped ones.
    scenarios : tuple of str
        The shipped scenarios that make physical sense for it (empty: all).
    scenario_overrides : dict
        Scenario name -> dotted scenario keys with this robot's values
        (applied under the user's own overrides).
    source : Path or None
        The TOML file.
    """

    name: str
    urdf: Path
    roles: RobotRoles
    summary: str = ""
    controller: dict[str, Any] = field(default_factory=dict)
    departures: dict[str, Any] | None = None
    scenarios: tuple[str, ...] = ()
    scenario_overrides: dict[str, dict[str, Any]] = field(default_factory=dict)
    source: Path | None = None


def with_foot_radius(urdf: Path, foot_link: str, radius: float, workdir: Path | None = None) -> Path:
    """A copy of ``urdf`` whose foot link's spheres (collision and visual) have radius ``radius`` (m)."""
    tree = ET.parse(urdf)
    # A URDF may name meshes relative to itself; its copy elsewhere would lose them.
    if any(m.get("filename", "").strip() for m in tree.getroot().iter("mesh")):
        raise ModelError(f"{urdf} uses mesh files: set its foot radius in the URDF itself, not through the scenario")
    spheres = [s for link in tree.getroot().iter("link") if link.get("name") == foot_link for s in link.iter("sphere")]
    if not spheres:
        raise ModelError(f"cannot set the foot radius: link {foot_link!r} of {urdf} has no <sphere>")
    for s in spheres:
        s.set("radius", repr(float(radius)))
    folder = Path(workdir) if workdir is not None else Path(tempfile.mkdtemp(prefix="biped_slide_urdf_"))
    folder.mkdir(parents=True, exist_ok=True)
    out = folder / f"{urdf.stem}_r{radius:g}.urdf"
    tree.write(out, encoding="unicode")
    return out


def _read(path: Path) -> dict:
    try:
        with open(path, "rb") as fh:
            return tomllib.load(fh)
    except FileNotFoundError:
        raise ModelError(f"robot description {str(path)!r} does not exist") from None
    except tomllib.TOMLDecodeError as exc:
        raise ModelError(f"robot description {str(path)!r} is not valid TOML: {exc}") from None


def _table(data: dict, key: str, where: str, required: bool = True) -> dict:
    value = data.get(key)
    if value is None and not required:
        return {}
    if not isinstance(value, dict):
        raise ModelError(f"{where} needs a [{key}] table, got {value!r}")
    return value


def _string(table: dict, key: str, where: str) -> str:
    value = table.get(key)
    if not isinstance(value, str) or not value:
        raise ModelError(f"{where}: {key} must be a non-empty string, got {value!r}")
    return value


def _names(table: dict, key: str, where: str) -> tuple[str, ...]:
    value = table.get(key)
    if not isinstance(value, list) or not value or not all(isinstance(v, str) and v for v in value):
        raise ModelError(f"{where}: {key} must be a non-empty list of joint names, got {value!r}")
    return tuple(value)


def _number(value: Any, where: str) -> float:
    if isinstance(value, bool) or not isinstance(value, int | float) or not math.isfinite(value):
        raise ModelError(f"{where} must be a finite number, got {value!r}")
    return float(value)


def parse_description(data: dict, source: Path) -> RobotDescription:
    """A :class:`RobotDescription` from the parsed TOML of ``source`` (the URDF is resolved beside it)."""
    where = f"robot description {source}"
    known = {"robot", "roles", "posture", "controller", "departures", "scenarios"}
    unknown = sorted(set(data) - known)
    if unknown:
        raise ModelError(f"{where}: unknown table(s) {unknown}; expected {sorted(known)}")
    robot = _table(data, "robot", where)
    roles = _table(data, "roles", where)
    posture = _table(data, "posture", where)
    name = _string(robot, "name", f"{where} [robot]")
    urdf = (source.parent / _string(robot, "urdf", f"{where} [robot]")).resolve()
    if not urdf.is_file():
        raise ModelError(f"{where}: URDF file not found: {urdf}")
    base = _names(roles, "base", f"{where} [roles]")
    if len(base) != 2:
        raise ModelError(f"{where} [roles]: base must name the two prismatic base joints (forward, up), got {base}")
    foot = roles.get("foot")
    if not isinstance(foot, dict):
        raise ModelError(f"{where} [roles]: foot must be a table {{ frame = ..., radius = ... }}, got {foot!r}")
    actuated = _names(roles, "actuated", f"{where} [roles]")
    limits = roles.get("torque_limits")
    if not isinstance(limits, list) or len(limits) != len(actuated):
        raise ModelError(
            f"{where} [roles]: torque_limits must hold one number per actuated joint {list(actuated)}, got {limits!r}"
        )
    torque = tuple(_number(x, f"{where} [roles] torque_limits[{k}]") for k, x in enumerate(limits))
    if any(t <= 0.0 for t in torque):
        raise ModelError(f"{where} [roles]: torque_limits must be positive, got {list(torque)}")
    if not posture:
        raise ModelError(f"{where}: [posture] must name at least one joint with its reference")
    references = {str(k): _number(v, f"{where} [posture] {k}") for k, v in posture.items()}
    radius = _number(foot.get("radius"), f"{where} [roles] foot.radius")
    if radius < 0.0:
        raise ModelError(f"{where} [roles]: foot.radius must be >= 0 m, got {radius!r}")
    rob_roles = RobotRoles(
        base=base,
        torso=_string(roles, "torso", f"{where} [roles]"),
        foot_frame=_string(foot, "frame", f"{where} [roles] foot"),
        foot_radius=radius,
        actuated=actuated,
        torque_limits=torque,
        posture=tuple(references.items()),
        balance_joint=_string(roles, "balance_joint", f"{where} [roles]"),
    )
    controller = _table(data, "controller", where, required=False)
    departures = data.get("departures")
    if departures is not None and not isinstance(departures, dict):
        raise ModelError(f"{where}: [departures] must be a table of dotted controller keys, got {departures!r}")
    scenarios = _table(data, "scenarios", where, required=False)
    names = scenarios.get("names", [])
    if not isinstance(names, list) or not all(isinstance(n, str) for n in names):
        raise ModelError(f"{where} [scenarios]: names must be a list of scenario names, got {names!r}")
    unknown = sorted(set(scenarios) - {"names", "overrides"})
    if unknown:
        raise ModelError(f"{where} [scenarios]: unknown key(s) {unknown}; expected names, overrides")
    overrides = scenarios.get("overrides", {})
    if not isinstance(overrides, dict) or not all(isinstance(v, dict) for v in overrides.values()):
        raise ModelError(f"{where} [scenarios.overrides]: a table of scenario = {{ key = value }}, got {overrides!r}")
    return RobotDescription(
        name=name,
        urdf=urdf,
        roles=rob_roles,
        summary=str(robot.get("summary", "")),
        controller=dict(controller),
        departures=None if departures is None else dict(departures),
        scenarios=tuple(names),
        scenario_overrides={str(k): dict(v) for k, v in overrides.items()},
        source=source,
    )


def load_description(name_or_path: str | Path = DEFAULT_ROBOT) -> RobotDescription:
    """A shipped robot (by name, see :func:`shipped_robots`) or a description TOML of the user's.

    Only the TOML is checked here; the roles are checked against the URDF
    when the model is built (:meth:`biped_slide.model.BipedModel.from_description`).

    Raises
    ------
    ModelError
        Naming the robot or the file and what is wrong with it.
    """
    text = str(name_or_path)
    shipped = shipped_robots()
    if text in shipped:
        path = _robots_folder() / f"{text}.toml"
    elif text.endswith(".toml") or Path(text).exists():
        path = Path(text)
    else:
        raise ModelError(f"unknown robot {text!r}; the shipped ones are {shipped}, or give a description .toml file")
    return parse_description(_read(path), path.resolve())
