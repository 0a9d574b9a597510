"""The planar point-foot biped as a Pinocchio model (paper Section 2.1, Eq. 38).

:class:`BipedModel` loads a planar URDF (by default the shipped three-link
robot of Table 1) into Pinocchio and exposes, in the paper's plane and sign
conventions (:mod:`biped_slide.conventions`), the terms of the Euler-Lagrange
equation (38)

    D(q) qdd + C(q, qd) qd + G(q) = B tau + J(q)^T F,

the kinematics of the contact point, the centre of mass relative to the
contact point (x_com, y_com of Eqs. 6-20) with its Jacobians J_x, J_y in the
posture coordinates q_p, and the centroidal angular momentum L_c.

Contact point.  The foot is a sphere of radius ``r`` centred on the foot
frame; the contact point is the sphere's lowest point, p_c = p_foot - r*UP.
Two Jacobians belong to it:

* :meth:`BipedModel.contact_jacobian` is the Jacobian of the *material* point
  of the foot that momentarily coincides with p_c.  The contact force acts
  there, so it is the J of Eq. (38) (generalised force J^T F).
* :meth:`BipedModel.contact_point_jacobian` is the Jacobian of the geometric
  point p_c(q) (equal to that of the sphere centre).  x_com, y_com are
  measured from p_c, so the paper's contact conditions ("foot on the
  ground", "foot fixed") constrain this point.

Both coincide when the radius is zero (the paper's point foot); their
vertical rows always coincide.  See ``docs/conventions.md``.
"""

from __future__ import annotations

import dataclasses
import math
import xml.etree.ElementTree as ET
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pinocchio as pin

from biped_slide.conventions import FORWARD, N_BASE, NORMAL, PLANE, UP
from biped_slide.description import DEFAULT_ROBOT, RobotDescription, RobotRoles, load_description, with_foot_radius
from biped_slide.errors import ModelError, StateError
from biped_slide.terms import ModelTerms

#: Joint types of a URDF that biped_slide supports.
SUPPORTED_URDF_JOINTS = ("revolute", "prismatic", "fixed")

_REVOLUTE = {"JointModelRX", "JointModelRY", "JointModelRZ", "JointModelRevoluteUnaligned"}
_PRISMATIC = {"JointModelPX", "JointModelPY", "JointModelPZ", "JointModelPrismaticUnaligned"}
_UNIT_AXES = {"X": np.array([1.0, 0.0, 0.0]), "Y": np.array([0.0, 1.0, 0.0]), "Z": np.array([0.0, 0.0, 1.0])}


def default_urdf_path() -> Path:
    """Path of the shipped URDF of the Table 1 robot."""
    return load_description(DEFAULT_ROBOT).urdf


@dataclass(frozen=True)
class JointInfo:
    """One joint of the parsed model, as the CasADi mirror needs it.

    Attributes
    ----------
    name : str
        Joint name in the URDF.
    kind : str
        ``"revolute"`` or ``"prismatic"``.
    axis : numpy.ndarray
        Unit axis in the joint frame.
    parent : int
        Pinocchio index of the parent joint (0 is the universe).
    placement_rotation, placement_translation : numpy.ndarray
        Placement of the joint frame in the parent joint frame.
    mass : float
        Mass of the body carried by the joint (fixed links merged), kg.
    lever : numpy.ndarray
        Its CoM in the joint frame, m.
    inertia : numpy.ndarray
        Its 3x3 rotational inertia about the CoM, joint-frame axes, kg m^2.
    """

    name: str
    kind: str
    axis: np.ndarray
    parent: int
    placement_rotation: np.ndarray
    placement_translation: np.ndarray
    mass: float
    lever: np.ndarray
    inertia: np.ndarray


def _joint_axis(joint: pin.JointModel) -> np.ndarray:
    short = joint.shortname()
    if short.endswith("Unaligned"):
        axis = np.array(joint.extract().axis, dtype=float)
        return axis / np.linalg.norm(axis)
    return _UNIT_AXES[short[-1]].copy()


def _read_urdf(path: Path) -> ET.Element:
    if not path.is_file():
        raise ModelError(f"URDF file not found: {path}")
    try:
        root = ET.parse(path).getroot()
    except ET.ParseError as exc:
        raise ModelError(f"malformed URDF {path}: {exc}") from None
    if root.tag != "robot":
        raise ModelError(f"malformed URDF {path}: root element is <{root.tag}>, expected <robot>")
    for joint in root.iter("joint"):
        jtype = joint.get("type")
        if jtype not in SUPPORTED_URDF_JOINTS:
            raise ModelError(
                f"unsupported joint {joint.get('name')!r} of type {jtype!r} in {path}; "
                f"supported types: {', '.join(SUPPORTED_URDF_JOINTS)}"
            )
    return root


def _sphere_radius(root: ET.Element, link_name: str) -> float | None:
    for link in root.iter("link"):
        if link.get("name") != link_name:
            continue
        for sphere in link.findall("./collision/geometry/sphere"):
            return float(sphere.get("radius", "nan"))
    return None


def _as_vector(name: str, value: object, size: int) -> np.ndarray:
    try:
        arr = np.asarray(value, dtype=float)
    except (TypeError, ValueError):
        raise StateError(f"{name} must be a vector of {size} numbers, got {value!r}") from None
    if arr.shape != (size,):
        raise StateError(f"{name} must have shape ({size},), got shape {arr.shape}")
    if not np.all(np.isfinite(arr)):
        bad = [i for i in range(size) if not np.isfinite(arr[i])]
        raise StateError(f"{name} has non-finite entries at index {bad}: {arr.tolist()}")
    return arr


class BipedModel:
    """Pinocchio model of a planar point-foot biped (paper Section 2.1).

    Parameters
    ----------
    urdf_path : str or Path, optional
        URDF to load; the shipped Table 1 robot (its description, roles
        included) when omitted.  Every joint must be revolute (about the
        plane normal), prismatic (in the plane) or fixed; the first two
        joints must be the prismatic base along ``FORWARD`` and ``UP``, the
        third the revolute torso joint.
    foot_frame : str, optional
        Name of the frame (link) at the centre of the foot sphere (default:
        the roles', else ``foot``).
    foot_radius : float, optional
        Sphere radius in m (default: the roles', else the foot link's
        ``<collision>`` sphere, else zero).
    roles : RobotRoles, optional
        What the joints are for (:mod:`biped_slide.description`).  Without
        them, a bare URDF's are inferred: the first two joints are the base,
        the third the torso, the joints with a positive ``effort`` limit are
        actuated with that limit, the last of them is the posture task's
        with reference 0, the first the balance joint.

    Notes
    -----
    q = [x_b, y_b, theta, q_p...] (Section 2.1): base (hip) position, then the
    posture coordinates q_p = [theta, ...] (for the Table 1 robot
    [theta, q1, q2]).  All quantities are SI and, unless stated, in the
    paper's plane: 2-vectors are (x forward, y up); scalars of rotation are
    counter-clockwise positive.  Nothing here assumes a number of joints:
    the roles name them.
    """

    def __init__(
        self,
        urdf_path: str | Path | None = None,
        foot_frame: str | None = None,
        foot_radius: float | None = None,
        roles: RobotRoles | None = None,
    ) -> None:
        description = None
        if urdf_path is None:
            description = load_description(DEFAULT_ROBOT)
            urdf_path = description.urdf
            roles = roles or description.roles
        self.description: RobotDescription | None = description
        if foot_frame is None:
            foot_frame = roles.foot_frame if roles is not None else "foot"
        elif roles is not None and foot_frame != roles.foot_frame:  # the caller's frame over the roles'
            roles = dataclasses.replace(roles, foot_frame=foot_frame)
        if foot_radius is None and roles is not None:
            foot_radius = roles.foot_radius
        path = Path(urdf_path)
        root = _read_urdf(path)
        try:
            self.model: pin.Model = pin.buildModelFromUrdf(str(path))
        except Exception as exc:  # Pinocchio raises RuntimeError/ValueError
            raise ModelError(f"Pinocchio cannot load URDF {path}: {exc}") from None
        self.urdf_path = path
        self.data: pin.Data = self.model.createData()
        model = self.model
        if model.nq != model.nv:
            raise ModelError(f"URDF {path}: nq={model.nq} != nv={model.nv}; only 1-DoF joints are supported")
        self.nq: int = model.nq
        self.n_posture: int = self.nq - N_BASE

        self.joints: list[JointInfo] = []
        for i in range(1, model.njoints):
            jm = model.joints[i]
            short = jm.shortname()
            name = model.names[i]
            if short in _REVOLUTE:
                kind = "revolute"
            elif short in _PRISMATIC:
                kind = "prismatic"
            else:  # pragma: no cover - excluded by _read_urdf
                raise ModelError(f"unsupported joint {name!r} ({short}) in {path}")
            inertia = model.inertias[i]
            placement = model.jointPlacements[i]
            self.joints.append(
                JointInfo(
                    name=name,
                    kind=kind,
                    axis=_joint_axis(jm),
                    parent=int(model.parents[i]),
                    placement_rotation=np.array(placement.rotation),
                    placement_translation=np.array(placement.translation),
                    mass=float(inertia.mass),
                    lever=np.array(inertia.lever),
                    inertia=np.array(inertia.inertia),
                )
            )
        self._check_planar(path)

        if not model.existFrame(foot_frame):
            raise ModelError(f"URDF {path} has no frame {foot_frame!r} for the foot")
        self.foot_frame: str = foot_frame
        self.foot_frame_id: int = model.getFrameId(foot_frame)
        foot = model.frames[self.foot_frame_id]
        self.foot_joint: int = int(foot.parentJoint)
        self.foot_placement_rotation = np.array(foot.placement.rotation)
        self.foot_placement_translation = np.array(foot.placement.translation)
        if foot_radius is None:
            foot_radius = _sphere_radius(root, foot_frame) or 0.0
        if not np.isfinite(foot_radius) or foot_radius < 0.0:
            raise ModelError(f"foot radius must be a finite number >= 0 m, got {foot_radius!r}")
        self.foot_radius: float = float(foot_radius)

        if roles is None:
            roles = self._inferred_roles(path)
        self.roles: RobotRoles = roles.with_foot_radius(self.foot_radius)
        self._apply_roles(path)
        self._B = np.zeros((self.nq, len(self.actuated)))
        for col, idx in enumerate(self.actuated):
            self._B[idx, col] = 1.0
        self._B.setflags(write=False)

        self.total_mass: float = float(sum(j.mass for j in self.joints))
        if self.total_mass <= 0.0:
            raise ModelError(f"URDF {path} has no mass")
        self.gravity: float = float(-np.dot(np.asarray(model.gravity.linear), UP))
        self._rho = -self.foot_radius * UP  # sphere centre -> lowest point, world

    @classmethod
    def from_description(
        cls,
        description: RobotDescription | str | Path = DEFAULT_ROBOT,
        foot_radius: float | None = None,
        workdir: Path | None = None,
    ) -> BipedModel:
        """The model of a robot description (a shipped name, a TOML path, or a loaded one).

        With ``foot_radius`` (m) other than the description's, a copy of the
        URDF with that sphere is written (into ``workdir``, else a temporary
        folder), so that the engines, which read the URDF, see it too.
        """
        if not isinstance(description, RobotDescription):
            description = load_description(description)
        roles = description.roles
        urdf = description.urdf
        if foot_radius is not None and not math.isclose(foot_radius, roles.foot_radius, rel_tol=0.0, abs_tol=1e-15):
            if not (math.isfinite(foot_radius) and foot_radius >= 0.0):
                raise ModelError(f"foot radius must be a finite number >= 0 m, got {foot_radius!r}")
            urdf = with_foot_radius(description.urdf, roles.foot_frame, foot_radius, workdir)
            roles = roles.with_foot_radius(foot_radius)
        model = cls(urdf, roles=roles)
        model.description = description
        return model

    # ------------------------------------------------------------------ roles
    def _inferred_roles(self, path: Path) -> RobotRoles:
        """The roles of a bare URDF (see the class docstring)."""
        effort = np.asarray(self.model.effortLimit, dtype=float)
        actuated = [k for k in range(self.nq) if effort[k] > 0.0]
        if not actuated:
            raise ModelError(f"URDF {path} has no actuated joint (no joint with effort > 0)")
        names = [j.name for j in self.joints]
        return RobotRoles(
            base=(names[0], names[1]),
            torso=names[N_BASE],
            foot_frame=self.foot_frame,
            foot_radius=self.foot_radius,
            actuated=tuple(names[k] for k in actuated),
            torque_limits=tuple(float(effort[k]) for k in actuated),
            posture=((names[actuated[-1]], 0.0),),
            balance_joint=names[actuated[0]],
        )

    def _apply_roles(self, path: Path) -> None:
        """Check the roles against the parsed URDF and resolve them to coordinate indices."""
        roles = self.roles
        names = [j.name for j in self.joints]
        index = {name: k for k, name in enumerate(names)}
        where = f"robot {path.name}"
        if tuple(names[:N_BASE]) != tuple(roles.base):
            raise ModelError(f"{where}: base joints {list(roles.base)} must be the first two joints, found {names[:2]}")
        if len(names) <= N_BASE or names[N_BASE] != roles.torso:
            raise ModelError(f"{where}: torso joint {roles.torso!r} must be the third joint, found {names[N_BASE:3]}")
        if self.joints[N_BASE].kind != "revolute":
            raise ModelError(f"{where}: torso joint {roles.torso!r} must be revolute")

        def posture_index(name: str, what: str) -> int:
            k = index.get(name)
            if k is None:
                raise ModelError(f"{where}: {what} {name!r} is not a joint of the URDF; its joints are {names}")
            if k < N_BASE:
                raise ModelError(f"{where}: {what} {name!r} is a base joint")
            return k

        self.actuated: list[int] = [posture_index(n, "actuated joint") for n in roles.actuated]
        if N_BASE in self.actuated:
            raise ModelError(f"{where}: the torso joint {roles.torso!r} cannot be actuated (the base is free)")
        if len(set(self.actuated)) != len(self.actuated):
            raise ModelError(f"{where}: an actuated joint is named twice in {list(roles.actuated)}")
        if len(roles.torque_limits) != len(roles.actuated):
            raise ModelError(f"{where}: {len(roles.torque_limits)} torque limits for {len(roles.actuated)} joints")
        self.torque_limits = np.array(roles.torque_limits, dtype=float)
        self.torque_limits.setflags(write=False)
        self.posture_joints: list[int] = [posture_index(n, "posture joint") for n, _ in roles.posture]
        self.posture_references = np.array([ref for _, ref in roles.posture], dtype=float)
        self.posture_references.setflags(write=False)
        missing = [roles.posture[k][0] for k, j in enumerate(self.posture_joints) if j not in self.actuated]
        if missing:
            raise ModelError(f"{where}: posture joint(s) {missing} are not actuated")
        self.balance_joint: int = posture_index(roles.balance_joint, "balance joint")
        if self.balance_joint == N_BASE:
            raise ModelError(f"{where}: the balance joint cannot be the torso joint {roles.torso!r}")
        #: Name of each coordinate of q (the URDF's joint names).
        self.coordinate_names: list[str] = names
        #: Unit of each coordinate: "m" (prismatic) or "rad" (revolute).
        self.coordinate_units: list[str] = ["m" if j.kind == "prismatic" else "rad" for j in self.joints]

    @property
    def name(self) -> str:
        """The robot's name: its description's, else the URDF's file name."""
        return self.description.name if self.description is not None else self.urdf_path.stem

    # ------------------------------------------------------------------ checks
    def _check_planar(self, path: Path) -> None:
        """Check the base and that every motion stays in the paper's plane."""
        q0 = pin.neutral(self.model)
        pin.forwardKinematics(self.model, self.data, q0)
        for k, info in enumerate(self.joints):
            world_axis = self.data.oMi[k + 1].rotation @ info.axis
            if k < N_BASE:
                expected = (FORWARD, UP)[k]
                if info.kind != "prismatic" or not np.allclose(world_axis, expected):
                    raise ModelError(
                        f"URDF {path}: joint {k + 1} ({info.name!r}) must be the prismatic base joint along "
                        f"{expected.tolist()}, found {info.kind} along {np.round(world_axis, 6).tolist()}"
                    )
            elif info.kind == "revolute":
                if not np.isclose(abs(np.dot(world_axis, NORMAL)), 1.0):
                    raise ModelError(
                        f"URDF {path}: revolute joint {info.name!r} has axis {np.round(world_axis, 6).tolist()} "
                        f"not normal to the sagittal plane {NORMAL.tolist()}"
                    )
            elif abs(np.dot(world_axis, NORMAL)) > 1e-12:
                raise ModelError(
                    f"URDF {path}: prismatic joint {info.name!r} moves out of the sagittal plane "
                    f"(axis {np.round(world_axis, 6).tolist()})"
                )

    def check_q(self, q: object) -> np.ndarray:
        """Return q as a float vector, or raise :class:`StateError` naming the problem."""
        return _as_vector("q", q, self.nq)

    def check_v(self, v: object) -> np.ndarray:
        """Return v (qd) as a float vector, or raise :class:`StateError`."""
        return _as_vector("v", v, self.nq)

    # --------------------------------------------------------- Eq. (38) terms
    def mass_matrix(self, q: object) -> np.ndarray:
        """Inertia matrix D(q) of Eq. (38), kg / kg m / kg m^2 (5x5, symmetric)."""
        q = self.check_q(q)
        M = pin.crba(self.model, self.data, q)
        return np.triu(M) + np.triu(M, 1).T

    def coriolis_matrix(self, q: object, v: object) -> np.ndarray:
        """Coriolis and centrifugal matrix C(q, qd) of Eq. (38); C qd is the term."""
        q, v = self.check_q(q), self.check_v(v)
        return np.array(pin.computeCoriolisMatrix(self.model, self.data, q, v))

    def coriolis_vector(self, q: object, v: object) -> np.ndarray:
        """C(q, qd) qd of Eq. (38), N / N m."""
        q, v = self.check_q(q), self.check_v(v)
        return pin.rnea(self.model, self.data, q, v, np.zeros(self.nq)) - pin.computeGeneralizedGravity(
            self.model, self.data, q
        )

    def gravity_vector(self, q: object) -> np.ndarray:
        """Gravity vector G(q) of Eq. (38), N / N m."""
        q = self.check_q(q)
        return np.array(pin.computeGeneralizedGravity(self.model, self.data, q))

    def actuation_matrix(self) -> np.ndarray:
        """Generalised force mapping B of Eq. (38) (nq x n_actuated, read-only)."""
        return self._B

    # ------------------------------------------------------------ kinematics
    def _foot(self, q: np.ndarray, v: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
        """Foot-centre world position and its 6xnq LOCAL_WORLD_ALIGNED Jacobian."""
        if v is None:
            pin.forwardKinematics(self.model, self.data, q)
        else:
            pin.forwardKinematics(self.model, self.data, q, v, np.zeros(self.nq))
        pin.updateFramePlacements(self.model, self.data)
        pin.computeJointJacobians(self.model, self.data, q)
        J6 = pin.getFrameJacobian(self.model, self.data, self.foot_frame_id, pin.LOCAL_WORLD_ALIGNED)
        return np.array(self.data.oMf[self.foot_frame_id].translation), np.array(J6)

    def foot_centre(self, q: object) -> np.ndarray:
        """Paper-plane position [x, y] of the foot sphere's centre, m (kinematics only, no Jacobian)."""
        q = self.check_q(q)
        pin.framesForwardKinematics(self.model, self.data, q)
        return PLANE @ np.asarray(self.data.oMf[self.foot_frame_id].translation)

    def contact_point(self, q: object) -> np.ndarray:
        """Paper-plane position [x, y] of the contact point (sphere's lowest point), m."""
        q = self.check_q(q)
        pin.framesForwardKinematics(self.model, self.data, q)
        return PLANE @ (np.asarray(self.data.oMf[self.foot_frame_id].translation) + self._rho)

    def contact_point_jacobian(self, q: object) -> np.ndarray:
        """Jacobian (2 x nq) of the geometric contact point p_c(q) = p_foot - r UP."""
        q = self.check_q(q)
        _, J6 = self._foot(q)
        return PLANE @ J6[:3]

    def contact_point_drift(self, q: object, v: object) -> np.ndarray:
        """Drift d/dt(J_pc) qd of the geometric contact point, m/s^2."""
        q, v = self.check_q(q), self.check_v(v)
        self._foot(q, v)
        a = pin.getFrameClassicalAcceleration(self.model, self.data, self.foot_frame_id, pin.LOCAL_WORLD_ALIGNED)
        return PLANE @ np.array(a.linear)

    def contact_jacobian(self, q: object) -> np.ndarray:
        """Contact Jacobian J(q) of Eq. (38) (2 x nq): the foot's material contact point.

        Its velocity is v_foot + omega x rho with rho = -r UP, so
        J = J_lin - [rho]_x J_ang.
        """
        q = self.check_q(q)
        _, J6 = self._foot(q)
        return PLANE @ (J6[:3] - pin.skew(self._rho) @ J6[3:])

    def contact_drift(self, q: object, v: object) -> np.ndarray:
        """Drift Jdot(q, qd) qd of the material contact point, m/s^2.

        a = a_foot + alpha x rho + omega x (omega x rho), taken at qdd = 0.
        """
        q, v = self.check_q(q), self.check_v(v)
        self._foot(q, v)
        vel = pin.getFrameVelocity(self.model, self.data, self.foot_frame_id, pin.LOCAL_WORLD_ALIGNED)
        acc = pin.getFrameClassicalAcceleration(self.model, self.data, self.foot_frame_id, pin.LOCAL_WORLD_ALIGNED)
        w = np.array(vel.angular)
        a = np.array(acc.linear) + np.cross(np.array(acc.angular), self._rho) + np.cross(w, np.cross(w, self._rho))
        return PLANE @ a

    def com(self, q: object) -> np.ndarray:
        """Paper-plane position of the whole-body centre of mass, m."""
        q = self.check_q(q)
        return PLANE @ np.array(pin.centerOfMass(self.model, self.data, q))

    def com_relative(self, q: object) -> np.ndarray:
        """[x_com, y_com]: CoM relative to the contact point (Eqs. 6-20), m."""
        q = self.check_q(q)
        return self.com(q) - self.contact_point(q)

    def com_relative_jacobian(self, q: object) -> np.ndarray:
        """[J_x; J_y] (2 x n_posture): Jacobian of com_relative in q_p (Eqs. 8, 16).

        The base columns of the full Jacobian vanish (translation moves the CoM
        and the contact point together), so only the q_p columns are kept.
        """
        q = self.check_q(q)
        Jc = np.array(pin.jacobianCenterOfMass(self.model, self.data, q))
        _, J6 = self._foot(q)
        return (PLANE @ (Jc - J6[:3]))[:, N_BASE:]

    def com_relative_drift(self, q: object, v: object) -> np.ndarray:
        """[Jdot_x qd_p, Jdot_y qd_p]: drift of the relative CoM acceleration, m/s^2."""
        q, v = self.check_q(q), self.check_v(v)
        pin.centerOfMass(self.model, self.data, q, v, np.zeros(self.nq))
        acom = np.array(self.data.acom[0])
        return PLANE @ acom - self.contact_point_drift(q, v)

    def centroidal_angular_momentum(self, q: object, v: object) -> float:
        """L_c: angular momentum about the CoM, counter-clockwise positive (Eq. 6, 10), kg m^2/s."""
        q, v = self.check_q(q), self.check_v(v)
        h = pin.computeCentroidalMomentum(self.model, self.data, q, v)
        return float(np.dot(np.array(h.angular), NORMAL))

    def centroidal_momentum_jacobian(self, q: object) -> np.ndarray:
        """dL_c/dqd (nq,): the angular row of the centroidal momentum matrix, counter-clockwise positive.

        L_c = row @ qd (Eq. 6).  The base columns vanish: translating the
        whole robot moves every body and the CoM together.
        """
        q = self.check_q(q)
        Ag = np.array(pin.computeCentroidalMap(self.model, self.data, q))
        return NORMAL @ Ag[3:]

    def centroidal_momentum_drift(self, q: object, v: object) -> float:
        """d/dt(dL_c/dqd) qd, so that dL_c/dt = row @ qdd + drift, kg m^2/s^2."""
        q, v = self.check_q(q), self.check_v(v)
        dAg = np.array(pin.computeCentroidalMapTimeVariation(self.model, self.data, q, v))
        return float(NORMAL @ (dAg[3:] @ v))

    def terms(self, q: object, v: object) -> ModelTerms:
        """Every :class:`~biped_slide.terms.ModelTerms` field at (q, qd), from Pinocchio's algorithms."""
        q, v = self.check_q(q), self.check_v(v)
        return ModelTerms(
            D=self.mass_matrix(q),
            Cv=self.coriolis_vector(q, v),
            G=self.gravity_vector(q),
            J=self.contact_jacobian(q),
            Jdot_v=self.contact_drift(q, v),
            p_c=self.contact_point(q),
            J_pc=self.contact_point_jacobian(q),
            drift_pc=self.contact_point_drift(q, v),
            com_rel=self.com_relative(q),
            J_com_rel=self.com_relative_jacobian(q),
            com_rel_drift=self.com_relative_drift(q, v),
            Lc=self.centroidal_angular_momentum(q, v),
        )

    def neutral(self) -> np.ndarray:
        """Configuration of zeros (the robot straight up, hip at the origin)."""
        return np.zeros(self.nq)
