"""The MuJoCo world: the robot Pinocchio parsed, written as MJCF, under torque control with Coulomb sliding.

Model.  :func:`build_mjcf` writes the MJCF from :class:`~biped_slide.model.BipedModel`
(``joints``: kinds, axes, placements, masses, CoMs, inertias; ``foot_frame``,
``foot_radius``), not from a copy of the Table 1 robot, so any robot the
model accepts runs unchanged.  Each Pinocchio joint becomes a MuJoCo joint of
the same name (prismatic -> ``slide``, revolute -> ``hinge``, axis and
anchor as Pinocchio has them).  MuJoCo refuses moving bodies without mass,
so a massless link with a single child and nothing attached (the planar
base's ``base_x`` and ``base_z`` links) is folded into its child's body: the
child's body then carries the chain of joints, each expressed in the child's
frame, which MuJoCo applies one after the other exactly as Pinocchio
composes the chain.  The base of the shipped robot is thus one torso body
with ``slide`` along +x, ``slide`` along +z and a ``hinge`` about URDF -y
(the plane normal, :mod:`biped_slide.conventions`).  MuJoCo's qpos and qvel
are mapped to the model's q and v through the joints' addresses (looked up
by name), so order and sign are the model's.

Dynamics settings (each chosen so that nothing but the rigid-body dynamics
of Eq. (38) and the contact acts):

* ``inertiafromgeom="false"``: the masses and inertias are the URDF's, the
  geoms carry none;
* every joint unlimited, with MuJoCo's defaults of zero ``damping``,
  ``armature``, ``stiffness`` and ``frictionloss`` written out;
* torque control: one ``motor`` (gear 1, no control or force limit) per
  actuated joint (``BipedModel.actuated``), nothing on the base;
* gravity from Pinocchio's model; no air density or viscosity (MuJoCo's
  defaults).

Contact.  The foot is a sphere of ``foot_radius`` centred on the foot frame,
in contact with each ground geom through an explicit ``<pair>`` with
``condim=3`` (normal and two tangential directions: no torsional or rolling
friction, so the sphere rolls freely, as in PyBullet); the pairs' friction
is mu at the foot's ground x, set before each step when it changes.  Other
links collide only through the URDF's own ``<collision>`` primitives (the
shipped robot has none), and only with the ground (``contype``/``conaffinity``:
no self-collision).  :class:`ContactSettings` holds the solver settings that
make the soft contact Coulomb's while sliding; its docstring says why the
friction reference is solved each step (MuJoCo's convex contact lifts a
sliding foot otherwise), and near a kink only the face nearest the foot's
centre carries the contact (:meth:`MuJoCoWorld._one_face_at_kinks`).
``docs/experiments.md`` gives the measurements behind each choice.

The sensed force is MuJoCo's own: for each contact between the foot and a
ground geom, :func:`mujoco.mj_contactForce` gives the force in the contact
frame (normal, tangent 1, tangent 2), the frame's rows rotate it to the
world, and its sign is that of the force on the foot (the contact frame's
normal points from ``geom1`` to ``geom2``, the force in that frame acts on
``geom2``).  The sum over contacts, in the paper's plane, is [F_x, F_y].

Terrain (:mod:`biped_slide.sim.terrain`), as in the PyBullet world: flat
ground is a plane; any other profile one box per straight piece, its top
face on the piece; at a concave kink the two boxes run on past the kink,
each under the other's face, at a convex kink they end at the kink line.
No mesh, so no internal edges.

Each step is MuJoCo's ``mj_step1``, then ``mj_step2``'s stages with the
constraint solve repeated (:meth:`MuJoCoWorld._solve`); the sensed force is
that of the step's solve, at the state of its start.

A fall ends the run: the torso beyond 90 degrees, any link but the foot
touching the ground (a contact of another geom, or a joint below the ground
for links without collision geometry), or the foot off the ground for
longer than ``max_airborne``.
"""

from __future__ import annotations

import math
import warnings
import xml.etree.ElementTree as ET
from collections.abc import Callable
from dataclasses import dataclass
from typing import TYPE_CHECKING

import mujoco
import numpy as np
import pinocchio as pin

from biped_slide import build
from biped_slide.conventions import N_BASE, PLANE
from biped_slide.errors import BipedSlideError, CodegenError, ModelError
from biped_slide.model import BipedModel
from biped_slide.sim.native import FaultSetup, LoopBuffers, LoopChunk, checked_tick
from biped_slide.sim.terrain import FrictionAlong, Terrain

if TYPE_CHECKING:
    from biped_slide.controller.balance import BalanceController

#: Depth of the terrain boxes, their half width across the plane and their extension past a concave kink, m.
BOX_DEPTH = 1.0
BOX_HALF_WIDTH = 1.0
CONCAVE_OVERLAP = 0.25
#: Distance at which the foot's contact starts, m: a foot released exactly on the ground is in contact at once.
CONTACT_MARGIN = 1e-6
#: A pair's margin that turns it off (no contact is that deep), m.
_OFF_MARGIN = -1.0

#: The backends: ``auto`` is ``compiled`` when possible, else ``python``.
BACKENDS = ("auto", "compiled", "python")
_INTEGRATORS = {"euler": "Euler", "implicitfast": "implicitfast"}  # the two mj_step1/mj_step2 supports
_CONES = ("elliptic", "pyramidal")


@dataclass(frozen=True)
class ContactSettings:
    """MuJoCo's solver and contact settings (``docs/experiments.md`` has the measurements behind the defaults).

    Attributes
    ----------
    cone : str
        ``"elliptic"`` (the friction cone itself) or ``"pyramidal"`` (four
        edges mixing normal and friction forces).
    impratio : float
        Ratio of the frictional to the normal constraint impedance (MuJoCo
        divides the friction rows' regulariser by it); large values make
        friction hard: no creep while sticking, and Coulomb's mu F_n exactly
        while sliding.
    solref : tuple of float
        (time constant s, damping ratio) of the normal direction's reference
        acceleration, critically damped.
    solimp : tuple of float
        (d0, d_width, width m, midpoint, power) impedance of the contact.
    friction_passes : int
        Constraint solves per step at most (elliptic cone).  MuJoCo's
        friction rows ask for the slip acceleration -B v_t (v_t the slip
        velocity); in its convex contact model the part of that demand the
        friction cone cannot meet becomes normal force, which lifts a
        sliding foot off the ground (with MuJoCo's B = 2 / (d_width
        time constant), about 2000 m/s^2 at 5 m/s).  So the first solve asks
        for the slip deceleration of the last step plus ``carry_margin``
        (a foot that did not slide in the last step: the slip stopped within
        the step, B = ``stick_damping``, which sticks a contact that can), and
        each further solve of a contact whose friction is on the cone asks
        for the deceleration the last solve gave plus ``slip_excess``, until
        the demand exceeds it by 0 to 2 ``slip_excess``: the friction stays
        on the cone (Coulomb) and the lift it adds is about mu
        ``slip_excess``.  0: MuJoCo's own reference (B from ``solref``),
        one solve.
    slip_excess : float
        Deceleration asked for beyond the one Coulomb friction delivers, m/s^2.
    carry_margin : float
        The first solve's margin over the last step's deceleration, m/s^2.
    stick_damping : float
        B of a foot that did not slide and of a contact inside the cone, 1/s (1/dt: the slip stopped in a step).
    noslip_iterations : int
        Iterations of MuJoCo's post-solve that suppresses slip (0: off).
    integrator : str
        ``"euler"`` (semi-implicit) or ``"implicitfast"``.
    iterations : int
        Main solver iterations.
    tolerance : float
        Main solver tolerance.
    """

    cone: str = "elliptic"
    impratio: float = 100.0
    solref: tuple[float, float] = (0.005, 1.0)
    solimp: tuple[float, float, float, float, float] = (0.3, 0.95, 0.00005, 0.5, 2.0)
    friction_passes: int = 4
    slip_excess: float = 0.5
    carry_margin: float = 2.0
    stick_damping: float = 1000.0
    noslip_iterations: int = 0
    integrator: str = "euler"
    iterations: int = 100
    tolerance: float = 1e-10

    def __post_init__(self) -> None:
        if self.cone not in _CONES:
            raise BipedSlideError(f"cone must be one of {list(_CONES)}, got {self.cone!r}")
        if self.integrator not in _INTEGRATORS:
            raise BipedSlideError(f"integrator must be one of {list(_INTEGRATORS)}, got {self.integrator!r}")
        if not (math.isfinite(self.impratio) and self.impratio > 0.0):
            raise BipedSlideError(f"impratio must be positive, got {self.impratio!r}")
        if len(self.solref) != 2 or not all(math.isfinite(x) and x > 0.0 for x in self.solref):
            raise BipedSlideError(f"solref must be (time constant, damping ratio) > 0, got {self.solref!r}")
        if len(self.solimp) != 5 or not all(math.isfinite(x) for x in self.solimp):
            raise BipedSlideError(f"solimp must be five finite numbers, got {self.solimp!r}")
        if self.friction_passes < 0 or self.iterations < 1 or self.noslip_iterations < 0:
            raise BipedSlideError(
                "friction_passes and noslip_iterations must be >= 0 and iterations >= 1, got "
                f"{self.friction_passes!r}, {self.iterations!r}, {self.noslip_iterations!r}"
            )
        for name in ("slip_excess", "carry_margin", "stick_damping"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value > 0.0):
                raise BipedSlideError(f"{name} must be positive, got {value!r}")
        if not (math.isfinite(self.tolerance) and self.tolerance >= 0.0):
            raise BipedSlideError(f"tolerance must be >= 0, got {self.tolerance!r}")


# ----------------------------------------------------------------------------- MJCF
def _f(x: float) -> str:
    return repr(float(x))


def _vec(v: np.ndarray) -> str:
    return " ".join(_f(x) for x in np.asarray(v, dtype=float).ravel())


def _quat(R: np.ndarray) -> str:
    q = np.zeros(4)
    mujoco.mju_mat2Quat(q, np.ascontiguousarray(R, dtype=float).ravel())
    return _vec(q)


def _se3(R: np.ndarray, p: np.ndarray) -> np.ndarray:
    T = np.eye(4)
    T[:3, :3], T[:3, 3] = R, p
    return T


def _inverse(T: np.ndarray) -> np.ndarray:
    R, p = T[:3, :3], T[:3, 3]
    return _se3(R.T, -R.T @ p)


def _rpy(text: str | None) -> np.ndarray:
    """URDF roll-pitch-yaw (fixed x, y, z axes) as a rotation matrix."""
    r, p, y = (float(x) for x in (text or "0 0 0").split())
    cr, sr, cp, sp, cy, sy = math.cos(r), math.sin(r), math.cos(p), math.sin(p), math.cos(y), math.sin(y)
    Rx = np.array([[1, 0, 0], [0, cr, -sr], [0, sr, cr]])
    Ry = np.array([[cp, 0, sp], [0, 1, 0], [-sp, 0, cp]])
    Rz = np.array([[cy, -sy, 0], [sy, cy, 0], [0, 0, 1]])
    return Rz @ Ry @ Rx


@dataclass(frozen=True)
class _Collision:
    """A URDF collision primitive of a link other than the foot, in its Pinocchio joint's frame."""

    joint: int
    name: str
    kind: str
    size: np.ndarray
    pose: np.ndarray


def _link_collisions(model: BipedModel) -> list[_Collision]:
    """The URDF's ``<collision>`` boxes, spheres and cylinders of every link but the foot (meshes are skipped)."""
    root = ET.parse(model.urdf_path).getroot()
    pin_model = model.model
    out: list[_Collision] = []
    for link in root.iter("link"):
        name = link.get("name", "")
        if name == model.foot_frame or not pin_model.existFrame(name):
            continue
        frame = pin_model.frames[pin_model.getFrameId(name)]
        link_pose = _se3(np.array(frame.placement.rotation), np.array(frame.placement.translation))
        for k, col in enumerate(link.findall("collision")):
            origin = col.find("origin")
            xyz = np.array([float(x) for x in (origin.get("xyz", "0 0 0") if origin is not None else "0 0 0").split()])
            pose = link_pose @ _se3(_rpy(origin.get("rpy") if origin is not None else None), xyz)
            geo = col.find("geometry")
            shape = None if geo is None else next(iter(geo), None)
            if shape is None:
                continue
            if shape.tag == "box":
                kind, size = "box", np.array([float(x) for x in shape.get("size", "0 0 0").split()]) / 2.0
            elif shape.tag == "sphere":
                kind, size = "sphere", np.array([float(shape.get("radius", "0"))])
            elif shape.tag == "cylinder":
                kind = "cylinder"
                size = np.array([float(shape.get("radius", "0")), float(shape.get("length", "0")) / 2.0])
            else:  # meshes: the joint-below-ground rule still catches such a link
                continue
            if not np.all(size > 0.0):
                raise ModelError(f"URDF {model.urdf_path}: collision {shape.tag} of link {name!r} has size {size}")
            out.append(_Collision(int(frame.parentJoint), f"{name}_collision_{k}", kind, size, pose))
    return out


def _terrain_geoms(terrain: Terrain) -> list[str]:
    """Ground geoms: a plane for flat ground, else one box per straight piece (no internal edges)."""
    common = 'contype="0" conaffinity="1" condim="3" friction="0 0 0" class="contact"'
    if terrain.is_flat:
        return [f'<geom name="ground" type="plane" size="0 0 1" {common}/>']
    geoms = []
    slopes = terrain.slopes
    n = len(slopes)
    for k, (a, b) in enumerate(terrain.segments()):
        length = float(np.linalg.norm(b - a))
        d = (b - a) / length
        start = 0.0 if k == 0 or slopes[k] < slopes[k - 1] else -CONCAVE_OVERLAP
        end = length + (CONCAVE_OVERLAP if k < n - 1 and slopes[k + 1] > slopes[k] else 0.0)
        normal = np.array([-d[1], d[0]])
        mid = a + d * (start + end) / 2.0 - normal * BOX_DEPTH / 2.0
        angle = -math.atan2(d[1], d[0])  # the box's x axis onto the piece: about +y by -angle of the piece
        quat = [math.cos(angle / 2.0), 0.0, math.sin(angle / 2.0), 0.0]
        half = [(end - start) / 2.0, BOX_HALF_WIDTH, BOX_DEPTH / 2.0]
        geoms.append(
            f'<geom name="ground_{k}" type="box" pos="{_vec([mid[0], 0.0, mid[1]])}" quat="{_vec(quat)}" '
            f'size="{_vec(half)}" {common}/>'
        )
    return geoms


def _ground_names(terrain: Terrain) -> list[str]:
    return ["ground"] if terrain.is_flat else [f"ground_{k}" for k in range(len(terrain.slopes))]


def _kinks(terrain: Terrain) -> list[tuple[float, float, float, float, int, int]]:
    """Each kink (a slope change) as (x, z, direction x, z of its bisector's normal, piece before, piece after).

    Piece k is pair k of :func:`build_mjcf`.
    """
    out = []
    slopes = terrain.slopes
    for k in range(len(slopes) - 1):
        if abs(slopes[k + 1] - slopes[k]) > 1e-12:
            d1 = np.array([1.0, slopes[k]]) / math.hypot(1.0, slopes[k])
            d2 = np.array([1.0, slopes[k + 1]]) / math.hypot(1.0, slopes[k + 1])
            u = (d1 + d2) / np.linalg.norm(d1 + d2)
            px, pz = terrain.vertices[k + 1]
            out.append((float(px), float(pz), float(u[0]), float(u[1]), k, k + 1))
    return out


def _bodies(model: BipedModel) -> tuple[dict[int, list[int]], list[list[int]]]:
    """Pinocchio joints grouped into MuJoCo bodies: a massless link with one child and nothing attached joins it."""
    joints = model.joints
    children: dict[int, list[int]] = {i: [] for i in range(len(joints) + 1)}
    for i, info in enumerate(joints, start=1):
        children[info.parent].append(i)
    attached = {model.foot_joint} | {c.joint for c in _link_collisions(model)}

    def massless(i: int) -> bool:
        info = joints[i - 1]
        return info.mass == 0.0 and not np.any(info.inertia)

    groups: list[list[int]] = []
    starts = list(children[0])
    while starts:
        chain = [starts.pop(0)]
        while massless(chain[-1]) and len(children[chain[-1]]) == 1 and chain[-1] not in attached:
            chain.append(children[chain[-1]][0])
        last = chain[-1]
        if massless(last):
            raise ModelError(
                f"URDF {model.urdf_path}: link of joint {joints[last - 1].name!r} has no mass and "
                f"{len(children[last])} child joints; MuJoCo needs mass on every moving body"
            )
        groups.append(chain)
        starts = children[last] + starts
    return children, groups


def build_mjcf(model: BipedModel, terrain: Terrain, dt: float, settings: ContactSettings) -> str:
    """The MJCF of ``model`` on ``terrain`` (see the module docstring for each setting)."""
    if model.foot_radius <= 0.0:
        raise ModelError(f"the MuJoCo world needs a foot sphere of positive radius, got {model.foot_radius!r} m")
    joints = model.joints
    children, groups = _bodies(model)
    collisions = _link_collisions(model)

    def placement(i: int) -> np.ndarray:
        info = joints[i - 1]
        return _se3(info.placement_rotation, info.placement_translation)

    def body(chain: list[int], indent: str) -> list[str]:
        last = chain[-1]
        pose = np.eye(4)
        for i in chain:
            pose = pose @ placement(i)
        name = joints[last - 1].name
        lines = [f'{indent}<body name="{name}_body" pos="{_vec(pose[:3, 3])}" quat="{_quat(pose[:3, :3])}">']
        inner = indent + "  "
        to_last = np.eye(4)  # pose of joint chain[k] in the last joint's frame, from the end of the chain
        frames: list[np.ndarray] = []
        for i in reversed(chain):
            frames.append(to_last)
            to_last = _inverse(placement(i)) @ to_last
        frames.reverse()
        for i, frame in zip(chain, frames, strict=True):
            info = joints[i - 1]
            kind = "slide" if info.kind == "prismatic" else "hinge"
            axis = frame[:3, :3] @ info.axis
            lines.append(
                f'{inner}<joint name="{info.name}" type="{kind}" axis="{_vec(axis)}" pos="{_vec(frame[:3, 3])}" '
                'limited="false" damping="0" armature="0" stiffness="0" frictionloss="0"/>'
            )
        info = joints[last - 1]
        inertia = info.inertia
        full = [inertia[0, 0], inertia[1, 1], inertia[2, 2], inertia[0, 1], inertia[0, 2], inertia[1, 2]]
        lines.append(f'{inner}<inertial pos="{_vec(info.lever)}" mass="{_f(info.mass)}" fullinertia="{_vec(full)}"/>')
        if last == model.foot_joint:
            lines.append(
                f'{inner}<geom name="foot" type="sphere" size="{_f(model.foot_radius)}" '
                f'pos="{_vec(model.foot_placement_translation)}" contype="0" conaffinity="0" condim="3" '
                'friction="0 0 0" class="contact"/>'
            )
        for c in collisions:
            if c.joint == last:
                lines.append(
                    f'{inner}<geom name="{c.name}" type="{c.kind}" size="{_vec(c.size)}" pos="{_vec(c.pose[:3, 3])}" '
                    f'quat="{_quat(c.pose[:3, :3])}" contype="1" conaffinity="0" condim="3" friction="0 0 0" '
                    'class="contact"/>'
                )
        for child in children[last]:
            chain_child = next(g for g in groups if g[0] == child)
            lines += body(chain_child, inner)
        lines.append(f"{indent}</body>")
        return lines

    s = settings
    gravity = np.asarray(model.model.gravity.linear, dtype=float)
    xml = [
        f'<mujoco model="{model.model.name or "biped"}">',
        '  <compiler angle="radian" inertiafromgeom="false" autolimits="false" balanceinertia="false"/>',
        f'  <option timestep="{_f(dt)}" gravity="{_vec(gravity)}" integrator="{_INTEGRATORS[s.integrator]}" '
        f'cone="{s.cone}" impratio="{_f(s.impratio)}" noslip_iterations="{s.noslip_iterations}" '
        f'iterations="{s.iterations}" tolerance="{_f(s.tolerance)}" density="0" viscosity="0"/>',
        "  <default>",
        f'    <default class="contact"><geom solref="{_vec(s.solref)}" solimp="{_vec(s.solimp)}" margin="0" '
        'gap="0" priority="0"/></default>',
        "  </default>",
        "  <worldbody>",
    ]
    xml += ["    " + g for g in _terrain_geoms(terrain)]
    for start in children[0]:
        xml += body(next(g for g in groups if g[0] == start), "    ")
    xml += ["  </worldbody>", "  <contact>"]
    for name in _ground_names(terrain):
        xml.append(
            f'    <pair name="foot_{name}" geom1="{name}" geom2="foot" condim="3" friction="0 0 0 0 0" '
            f'solref="{_vec(s.solref)}" solimp="{_vec(s.solimp)}" margin="{_f(CONTACT_MARGIN)}" gap="0"/>'
        )
    xml += ["  </contact>", "  <actuator>"]
    for idx in model.actuated:
        name = joints[idx].name
        xml.append(f'    <motor name="{name}" joint="{name}" gear="1" ctrllimited="false" forcelimited="false"/>')
    xml += ["  </actuator>", "</mujoco>"]
    return "\n".join(xml) + "\n"


# ----------------------------------------------------------------------------- the world
class MuJoCoWorld:
    """A MuJoCo simulation of the biped on a terrain (the :class:`~biped_slide.sim.engine.Engine` protocol).

    Parameters
    ----------
    model : BipedModel
        The robot; its MJCF is written by :func:`build_mjcf`.
    mu : float or callable
        Ground friction, constant or a function of the ground coordinate x (m).
    dt : float
        Physics step and control period, s (one MuJoCo step per control tick).
    terrain : Terrain, optional
        Ground profile (default flat).
    max_airborne : float
        Longest time the foot may be off the ground before the run counts as a fall, s.
    settings : ContactSettings, optional
        Solver and contact settings (default: :class:`ContactSettings`'s).
    backend : str, optional
        ``"compiled"`` (MuJoCo's stages and this world's glue in one or two
        foreign calls a step, :mod:`biped_slide.sim.mujoco_compiled`; the same
        bits as the Python methods), ``"python"``, or ``"auto"`` (the default:
        compiled when a C compiler and MuJoCo's headers are found).  When
        ``compiled`` is asked for and cannot be built, the Python backend
        runs, with a warning.

    Attributes
    ----------
    backend : str
        The backend in use, ``"compiled"`` or ``"python"``.
    """

    def __init__(
        self,
        model: BipedModel,
        mu: float | Callable[[float], float],
        dt: float = 1e-3,
        terrain: Terrain | None = None,
        max_airborne: float = 0.3,
        settings: ContactSettings | None = None,
        backend: str | None = None,
    ) -> None:
        requested = "auto" if backend is None else backend
        if requested not in BACKENDS:
            raise BipedSlideError(f"backend must be one of {list(BACKENDS)}, got {backend!r}")
        if not (math.isfinite(dt) and dt > 0):
            raise BipedSlideError(f"dt must be positive, got {dt!r}")
        if not (math.isfinite(max_airborne) and max_airborne > 0):
            raise BipedSlideError(f"max_airborne must be positive, got {max_airborne!r}")
        self.model = model
        self.terrain = terrain or Terrain.flat()
        self._flat = self.terrain.is_flat
        self.max_airborne = max_airborne
        self.mu_fn: Callable[[float], float] = mu if callable(mu) else (lambda _x, _m=float(mu): _m)
        self._mu_const = None if callable(mu) else float(mu)
        self.dt = dt
        self.settings = settings or ContactSettings()
        self.xml = build_mjcf(model, self.terrain, dt, self.settings)
        try:
            self.mj_model = mujoco.MjModel.from_xml_string(self.xml)
        except ValueError as exc:
            raise ModelError(f"MuJoCo cannot compile the model of {model.urdf_path}: {exc}") from None
        self.mj_data = mujoco.MjData(self.mj_model)
        m, d = self.mj_model, self.mj_data
        # views of fixed-size arrays, taken once (MjData's constraint arrays change size and are read per step)
        self._qpos, self._qvel, self._ctrl, self._qacc = d.qpos, d.qvel, d.ctrl, d.qacc
        self._geom_xpos, self._xanchor = d.geom_xpos, d.xanchor
        self._pair_friction, self._pair_margin = m.pair_friction, m.pair_margin
        ids = [mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_JOINT, j.name) for j in model.joints]
        self.qpos_adr = np.array([m.jnt_qposadr[i] for i in ids])
        self.dof_adr = np.array([m.jnt_dofadr[i] for i in ids])
        self._identity = bool(
            np.array_equal(self.qpos_adr, np.arange(model.nq)) and np.array_equal(self.dof_adr, np.arange(model.nq))
        )
        self._above_ground_joints = ids[N_BASE:]  # joints that must stay above the ground (the hip and below)
        self.foot_geom = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_GEOM, "foot")
        self.ground_geoms = frozenset(g for g in range(m.ngeom) if m.geom_bodyid[g] == 0)
        self._kinks = _kinks(self.terrain)
        self._near_kink = 2.0 * model.foot_radius + 0.01  # the foot can reach the other face from this close
        self._pairs_off: tuple[int, ...] = ()
        self._geom_names = {g: mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_GEOM, g) for g in range(m.ngeom)}
        self.actuator_ids = np.array(
            [mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_ACTUATOR, model.joints[i].name) for i in model.actuated]
        )
        self._tau_shape = (len(self.actuator_ids),)
        s = self.settings
        self._passes = s.friction_passes if s.cone == "elliptic" else 1
        self._elliptic = s.cone == "elliptic" and s.friction_passes > 0  # the friction reference is ours
        self._implicit = s.integrator == "implicitfast"
        self._wrench = np.zeros(6)
        self._mu_set: float | None = None
        self.t = 0.0
        self._ticks = 0
        self.force = np.zeros(2)
        self.airborne_time = 0.0
        self._others: list[int] = []
        self._foot_contact = False
        self._c = None if requested == "python" else self._compiled_step(requested)
        self.backend = "python" if self._c is None else "compiled"
        self._c_friction = self._c is not None and isinstance(self.mu_fn, FrictionAlong)
        if self._c is not None:
            self._q, self._v = self._c.q, self._c.v  # the buffers the compiled step writes
        self.reset(np.zeros(model.nq), np.zeros(model.nq))

    def _compiled_step(self, requested: str):
        """The compiled step, or None (with a warning when it was asked for or its build failed)."""
        if build.find_compiler() is None:
            if requested == "compiled":
                warnings.warn("MuJoCo world: no C compiler found; using the Python backend (slower)", RuntimeWarning, 3)
            return None
        from biped_slide.sim.mujoco_compiled import CompiledMuJoCoStep

        s = self.settings
        try:
            return CompiledMuJoCoStep(
                self.mj_model, self.mj_data, foot=self.foot_geom, ground_geoms=self.ground_geoms,
                qpos_adr=self.qpos_adr, dof_adr=self.dof_adr, actuators=self.actuator_ids, kinks=self._kinks,
                terrain=self.terrain, above_ground=self._above_ground_joints,
                passes=self._passes, elliptic=self._elliptic, implicit=self._implicit, excess=s.slip_excess,
                stick=s.stick_damping, margin=s.carry_margin, near_kink=self._near_kink,
                contact_margin=CONTACT_MARGIN, off_margin=_OFF_MARGIN, variable_mu=self._mu_const is None,
                friction=self.mu_fn if isinstance(self.mu_fn, FrictionAlong) else None,
            )  # fmt: skip
        except CodegenError as exc:
            warnings.warn(
                f"MuJoCo world: the compiled step cannot be built ({exc}); using the Python backend", RuntimeWarning, 3
            )
            return None

    # ------------------------------------------------------------------ state
    def reset(self, q: np.ndarray, v: np.ndarray) -> None:
        """Set the state (q, v) of the model's coordinates at t = 0 (MuJoCo's warm start cleared)."""
        q = self.model.check_q(q)
        v = self.model.check_v(v)
        m, d = self.mj_model, self.mj_data
        mujoco.mj_resetData(m, d)
        d.qpos[self.qpos_adr] = q
        d.qvel[self.dof_adr] = v
        self.t = 0.0
        self._ticks = 0
        self.force = np.zeros(2)
        self.airborne_time = 0.0
        self._others = []
        self._foot_contact = False
        self._push: tuple[int, int, np.ndarray, np.ndarray] | None = None
        self._slid: dict[int, tuple[float, float]] = {}  # ground -> the foot's slip (deceleration, speed), last step
        if self._c is None:
            self._prepare()
            return
        self._c.reset()
        if self._mu_const is None or self._kinks:
            mujoco.mj_kinematics(m, d)
        self._mu = self._friction_at_foot()
        self._c.prepare(self._mu)

    def _friction_at_foot(self) -> float:
        """mu at the foot's x, the engine's own foot position (after the kinematics when it varies)."""
        if self._mu_const is not None:
            return self._mu_const
        x = float(self._geom_xpos[self.foot_geom, 0])
        return self._c.friction_at(x) if self._c_friction else float(self.mu_fn(x))

    def _prepare(self) -> None:
        """The position and velocity half of a MuJoCo step at the current state (``mj_step1``)."""
        m, d = self.mj_model, self.mj_data
        if self._mu_const is None or self._kinks:
            mujoco.mj_kinematics(m, d)  # the foot's position, before the collision
        self._mu = self._friction_at_foot()
        if self._mu != self._mu_set:  # only when it changes (the collision copies it into the contact)
            self._pair_friction[:, :2] = self._mu
            self._mu_set = self._mu
        if self._kinks:
            self._one_face_at_kinks()
        mujoco.mj_step1(m, d)  # kinematics, collisions, constraint rows, their velocities and references
        if self._identity:
            self._q, self._v = self._qpos.copy(), self._qvel.copy()
        else:
            self._q, self._v = self._qpos[self.qpos_adr], self._qvel[self.dof_adr]
        foot = self.foot_geom
        if d.ncon:
            con = d.contact
            self._geoms = con.geom.tolist()
            adrs = con.efc_address.tolist()
            # only the foot-ground pairs of build_mjcf involve the foot; their condim is 3
            self._foot_rows = [
                (adr, g1 if g2 == foot else g2)
                for (g1, g2), adr in zip(self._geoms, adrs, strict=True)
                if adr >= 0 and (g1 == foot or g2 == foot)
            ]
        else:
            self._geoms, self._foot_rows = [], []

    def _one_face_at_kinks(self) -> None:
        """Near a kink, the foot meets one of the two faces: the one on its side of the kink's bisector.

        The sphere sinks a fraction of a millimetre into the face it slides
        on (the soft contact).  At a convex kink the next box's corner would
        then be an obstacle in its path, met with an impact the rigid profile
        does not have; at a concave kink the face it leaves, sunk into
        deepest and so the stiffest, would take the impact of the face it
        meets.  The face beyond the bisector is switched off (its pair's
        margin made negative) until the foot's centre crosses the bisector:
        the face nearest to the centre carries the contact, as in the
        reference simulator (:meth:`Terrain.closest`).
        """
        cx, _, cz = self._geom_xpos[self.foot_geom].tolist()
        off = []
        for px, pz, ux, uz, before, after in self._kinks:
            dx, dz = cx - px, cz - pz
            if math.sqrt(dx * dx + dz * dz) < self._near_kink:
                off.append(after if dx * ux + dz * uz < 0.0 else before)
        off_t = tuple(off)
        if off_t != self._pairs_off:
            margin = self._pair_margin
            margin[:] = CONTACT_MARGIN
            margin[list(off_t)] = _OFF_MARGIN
            self._pairs_off = off_t

    def _solve(self) -> None:
        """The constraint solve, repeated for the foot contacts' friction reference (see :class:`ContactSettings`).

        Before the first solve, B of each foot contact's friction rows: the
        slip deceleration of the last step plus ``carry_margin`` over the
        slip speed now, if the foot was sliding on that ground (on a new
        ground, the largest deceleration of the foot's last contacts: the
        foot meets the next face of a kink), else ``stick_damping``.  After
        each solve: a contact whose friction is on the cone slides; it is
        done if the deceleration asked for exceeds the one it got by 0 to 2
        ``slip_excess``, else it asks for that deceleration plus
        ``slip_excess``.  A contact inside the cone with a B below
        ``stick_damping`` gets ``stick_damping`` (it may stick).  The solve
        is repeated while a reference changed, ``friction_passes`` solves at
        most.  B is set in MuJoCo's constraint rows (``efc_KBIP``) and the
        references recomputed by ``mj_referenceConstraint``.
        """
        m, d = self.mj_model, self.mj_data
        rows = self._foot_rows
        if not (self._elliptic and rows):
            mujoco.mj_fwdConstraint(m, d)
            self._slid = {}
            return
        # this step's constraint arrays (valid until the next mj_step1), and room for J qacc
        force, vel, kbip, acc, qacc = d.efc_force, d.efc_vel, d.efc_KBIP, np.empty(d.nefc), self._qacc
        st = self.settings
        excess, stick, margin = st.slip_excess, st.stick_damping, st.carry_margin
        carried = self._slid
        other = max(carried.values())[0] if carried else None
        for adr, ground in rows:
            decel = carried[ground][0] if ground in carried else other
            b = stick
            if decel is not None:
                v1, v2 = vel[adr + 1 : adr + 3].tolist()
                speed = math.sqrt(v1 * v1 + v2 * v2)  # not math.hypot: the compiled step's sqrt gives the same bits
                if speed > 0.0:
                    b = min(stick, (decel + margin) / speed)
            kbip[adr + 1 : adr + 3, 1] = b
        mujoco.mj_referenceConstraint(m, d)
        mujoco.mj_fwdConstraint(m, d)
        mu = self._mu * (1.0 - 1e-9)
        for solve in range(1, self._passes + 1):
            changed = False
            slid: dict[int, tuple[float, float]] = {}
            jacobian_done = False
            for adr, ground in rows:
                fn, f1, f2 = force[adr : adr + 3].tolist()
                b_now = float(kbip[adr + 1, 1])
                if fn > 0.0 and f1 * f1 + f2 * f2 >= (mu * fn) ** 2:  # on the cone: sliding
                    v1, v2 = vel[adr + 1 : adr + 3].tolist()
                    speed = math.sqrt(v1 * v1 + v2 * v2)
                    if speed == 0.0:
                        continue
                    if not jacobian_done:  # every row's acceleration J qacc in this solve
                        mujoco.mj_mulJacVec(m, d, acc, qacc)
                        jacobian_done = True
                    a1, a2 = acc[adr + 1 : adr + 3].tolist()
                    decel = -(a1 * v1 + a2 * v2) / speed  # the contact point's slip deceleration in this solve
                    slid[ground] = (decel, speed)
                    if 0.0 <= b_now * speed - decel <= 2.0 * excess:
                        continue
                    b = min(stick, (decel + excess) / speed)
                elif b_now >= stick:
                    continue
                else:
                    b = stick
                kbip[adr + 1 : adr + 3, 1] = b
                changed = True
            self._slid = slid
            if not changed or solve == self._passes:
                return
            mujoco.mj_referenceConstraint(m, d)
            mujoco.mj_fwdConstraint(m, d)

    @property
    def q(self) -> np.ndarray:
        """Configuration in the model's coordinates."""
        return self._q.copy()

    @property
    def v(self) -> np.ndarray:
        """Velocity in the model's coordinates."""
        return self._v.copy()

    def mu_at_foot(self) -> float:
        """Friction coefficient at the foot now."""
        return self._mu

    def foot_centre(self) -> np.ndarray:
        """MuJoCo's position of the foot sphere's centre now, [x, y] in the paper's plane, m."""
        return PLANE @ self._geom_xpos[self.foot_geom]

    # ---------------------------------------------------------------- contact
    def _contacts(self) -> None:
        """The foot's force over the step just taken and the other geoms touching the ground."""
        m, d = self.mj_model, self.mj_data
        fx = fz = 0.0
        foot = self.foot_geom
        grounds = self.ground_geoms
        others: list[int] = []
        touching = False
        wrench = self._wrench
        frames = d.contact.frame if self._geoms else None
        for i, (g1, g2) in enumerate(self._geoms):
            if g1 in grounds:
                robot, sign = g2, 1.0  # the contact frame's force acts on geom2
            elif g2 in grounds:
                robot, sign = g1, -1.0
            else:
                continue
            if robot != foot:
                others.append(robot)
                continue
            touching = True
            mujoco.mj_contactForce(m, d, i, wrench)
            fn, f1, f2 = wrench[:3].tolist()
            r = frames[i].tolist()  # rows: the normal, tangent 1, tangent 2 (world frame)
            fx += sign * (fn * r[0] + f1 * r[3] + f2 * r[6])
            fz += sign * (fn * r[2] + f1 * r[5] + f2 * r[8])
        self.force = np.array([fx, fz])  # the paper's plane: x forward, y up = world x, z
        self._foot_contact = touching
        self._others = others

    def contact_force(self) -> np.ndarray:
        """Force of the ground on the foot over the last step, [F_x, F_y] in the paper's plane, N."""
        return self.force.copy()

    # ------------------------------------------------------------------- push
    def apply_external_force(self, link: str, point: np.ndarray, force: np.ndarray) -> None:
        """Push: the force [F_x, F_y] (N, paper plane) at ``point`` (m, in the frame of ``link``) from now on.

        It is MuJoCo's ``xfrc_applied`` of the body the link's joint moves: the
        force, and its moment about that body's centre of mass, recomputed at
        each step from the point's position (Pinocchio's kinematics of the
        model at the step's state), until :meth:`clear_external_force` or
        :meth:`reset`.

        Raises
        ------
        BipedSlideError
            For a link the robot does not have (the message lists its links),
            or a point or force that is not 3 (2) finite numbers.
        """
        m = self.model.model
        links = [f.name for f in m.frames if f.type == pin.FrameType.BODY and f.parentJoint > 0]
        if link not in links:
            raise BipedSlideError(f"no link {link!r} moved by a joint; the robot's links are {links}")
        p = np.asarray(point, dtype=float)
        f = np.asarray(force, dtype=float)
        if p.shape != (3,) or not np.all(np.isfinite(p)):
            raise BipedSlideError(f"point must be 3 finite numbers (m), got {np.asarray(point).tolist()}")
        if f.shape != (2,) or not np.all(np.isfinite(f)):
            raise BipedSlideError(f"force must be 2 finite numbers (N), got {np.asarray(force).tolist()}")
        frame = m.getFrameId(link, pin.FrameType.BODY)
        joint_name = m.names[m.frames[frame].parentJoint]
        joint = mujoco.mj_name2id(self.mj_model, mujoco.mjtObj.mjOBJ_JOINT, joint_name)
        self._push = (frame, int(self.mj_model.jnt_bodyid[joint]), p, np.array([f[0], 0.0, f[1]]))
        if not hasattr(self, "_pin_data"):
            self._pin_data = m.createData()

    def clear_external_force(self) -> None:
        """No external force from now on."""
        self._push = None
        self.mj_data.xfrc_applied[:] = 0.0

    def _apply_push(self) -> None:
        frame, body, point, force = self._push
        pin.framesForwardKinematics(self.model.model, self._pin_data, np.array(self._q, dtype=float))
        at = np.asarray(self._pin_data.oMf[frame].act(point), dtype=float)
        wrench = self.mj_data.xfrc_applied[body]
        wrench[:3] = force
        wrench[3:] = np.cross(at - self.mj_data.xipos[body], force)

    # ------------------------------------------------------------------- step
    def step(self, tau: np.ndarray) -> np.ndarray:
        """Apply the actuated joints' torques for one period and return the sensed contact force."""
        tau = np.asarray(tau, dtype=float)
        if tau.shape != self._tau_shape or not all(map(math.isfinite, tau.tolist())):
            raise BipedSlideError(f"torque must be {len(self.actuator_ids)} finite numbers, got {tau.tolist()}")
        m, d = self.mj_model, self.mj_data
        if self._c is not None:
            return self._step_compiled(tau)
        self._ctrl[self.actuator_ids] = tau
        if self._push is not None:
            self._apply_push()
        # mj_step2, its constraint solve repeated for the friction reference
        mujoco.mj_fwdActuation(m, d)
        mujoco.mj_fwdAcceleration(m, d)
        self._solve()
        mujoco.mj_checkAcc(m, d)
        self._contacts()  # forces of this step, at the state of its start
        if self._implicit:
            mujoco.mj_implicit(m, d)
        else:
            mujoco.mj_Euler(m, d)
        self._ticks += 1
        self.t = self._ticks * self.dt
        self.airborne_time = 0.0 if self._foot_contact else self.airborne_time + self.dt
        self._prepare()
        return self.force.copy()

    def _step_compiled(self, tau: np.ndarray) -> np.ndarray:
        """:meth:`step` in C: bs_mj_step, or bs_mj_advance and bs_mj_prepare around the friction at the foot."""
        c = self._c
        c.tau[...] = tau
        if self._push is not None:
            self._apply_push()
        if self._mu_const is not None:
            c.step(self._mu_const)
        elif self._c_friction:  # the friction along the ground, in C
            c.step(0.0)
            self._mu = c.world.mu
        else:
            c.advance()
            self._mu = float(self.mu_fn(c.foot_x))
            c.prepare(self._mu)
        self._ticks += 1
        self.t = self._ticks * self.dt
        self._foot_contact = c.foot_contact
        self.airborne_time = 0.0 if self._foot_contact else self.airborne_time + self.dt
        self._others = c.others
        self.force = np.array(c.force)
        return self.force.copy()

    def can_run_native(self) -> bool:
        """Whether :meth:`run_native` can run: the compiled step, a friction it computes, no push."""
        return self._c is not None and self._push is None and (self._mu_const is not None or self._c_friction)

    def run_native(
        self, controller: BalanceController, n: int, force: np.ndarray, faults: FaultSetup | None = None
    ) -> LoopChunk:
        """The closed loop in C for at most ``n`` ticks: the controller's C tick, then this world's step.

        Each tick is what the runner's Python loop does over :meth:`step`:
        the controller's tick on q, v, ``force`` (then the last step's force)
        and t, then the step with its torque; the same bits, one foreign
        call for all of them (``bs_mj_run`` in ``mujoco_step.c``).  It
        stops after the step from which :meth:`fall_reason` names a fall.

        Raises
        ------
        BipedSlideError
            When it cannot run (:meth:`can_run_native`, or a controller without a C tick).
        """
        from biped_slide.sim.mujoco_compiled import Loop

        needs = "the compiled MuJoCo step with a friction it computes and no push"
        tick = checked_tick(controller, n, self.can_run_native(), needs)
        f = np.asarray(force, dtype=float).reshape(2)
        buffers = LoopBuffers.allocate(tick, n, self.model.nq, len(controller.tau_max), faults)
        c = self._c
        loop = Loop(
            io=buffers.io, force=(float(f[0]), float(f[1])), airborne=self.airborne_time, dt=self.dt,
            max_airborne=self.max_airborne, mu=0.0 if self._mu_const is None else self._mu_const,
            ticks=self._ticks, torso=N_BASE,
        )  # fmt: skip
        done = c.run(loop, n)
        # the Python state of the world after those steps, as step() leaves it
        self._ticks = int(loop.ticks)
        self.t = self._ticks * self.dt
        self._foot_contact = c.foot_contact
        self.airborne_time = float(loop.airborne)
        self._others = c.others
        self.force = np.array(c.force)
        if self._c_friction:
            self._mu = c.world.mu
        return buffers.chunk(controller, done, self.force)

    def fall_reason(self) -> str | None:
        """Why the robot has fallen, or None.

        Torso beyond 90 degrees, another link on the ground (a contact of its
        collision geometry, or a joint below the ground), or the foot off the
        ground for longer than ``max_airborne``.
        """
        if abs(self._q[N_BASE]) > math.pi / 2:
            return "torso beyond 90 degrees"
        if self._others:
            names = sorted({self._geom_names[g] for g in self._others})
            return f"geom(s) {names} touching the ground"
        if self._c is not None:  # the compiled step checked the joints (the same test, in C)
            below = self._c.below
        else:
            below = -1
            anchors = self._xanchor
            flat = self._flat
            for jid in self._above_ground_joints:
                x, _, z = anchors[jid].tolist()
                if z < (0.0 if flat else self.terrain.height(x)):
                    below = jid
                    break
        if below >= 0:
            return f"joint {mujoco.mj_id2name(self.mj_model, mujoco.mjtObj.mjOBJ_JOINT, below)} below the ground"
        if self.airborne_time > self.max_airborne + 1e-12:
            return f"foot off the ground for more than {self.max_airborne} s"
        return None

    def close(self) -> None:
        """Nothing to release: the MuJoCo model and data are freed with the object (idempotent)."""
