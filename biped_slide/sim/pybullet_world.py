"""The PyBullet world: the same URDF, torque control at the control rate, sensed contact force.

Set-up (each a PyBullet default that would otherwise falsify the paper's model):

* every link's linear and angular damping and every joint's damping are set
  to zero (PyBullet's 0.04 quadratic drag is about 1.2 m/s^2 at 5 m/s);
* every joint's default velocity motor is disabled (``VELOCITY_CONTROL`` with
  ``force=0``), so hip and knee are torque controlled and the three base
  joints are free and unactuated;
* the URDF's inertias are used (``URDF_USE_INERTIA_FROM_FILE``); every link,
  the massless ones included, carries an explicit ``<inertial>``.

Friction: Bullet multiplies the two bodies' coefficients, so the ground has 1
and the foot gets mu(x) at the contact point's ground coordinate, every step.

The contact force handed to the controller is summed over the engine's
contact points between the foot and the ground, in the paper's plane: for
``getContactPoints(robot, ground)``, body A is the robot, and the force on it
is ``normalForce * contactNormalOnB + lateralFriction1 * lateralFrictionDir1 +
lateralFriction2 * lateralFrictionDir2``.  The sign of the friction terms was
checked against the measured deceleration (tests/test_pybullet.py); it is the
opposite of what a first trial had suggested.

Only the flat plane is built so far; the trapezoid and the scenario runner
are issue 4's remaining work.
"""

from __future__ import annotations

import math
from collections.abc import Callable

import numpy as np
import pybullet as pb

from biped_slide.conventions import PLANE
from biped_slide.errors import BipedSlideError
from biped_slide.model import N_BASE, BipedModel


class PyBulletWorld:
    """A headless (or GUI) PyBullet simulation of the biped on flat ground.

    Parameters
    ----------
    model : BipedModel
        The robot; its URDF is loaded.
    mu : float or callable
        Ground friction, constant or a function of the ground coordinate x (m).
    dt : float
        Physics and control period, s.
    gui : bool
        Open PyBullet's GUI instead of ``DIRECT``.
    """

    def __init__(
        self, model: BipedModel, mu: float | Callable[[float], float], dt: float = 1e-3, gui: bool = False
    ) -> None:
        if not (math.isfinite(dt) and dt > 0):
            raise BipedSlideError(f"dt must be positive, got {dt!r}")
        self.model = model
        self.mu_fn: Callable[[float], float] = mu if callable(mu) else (lambda _x, _m=float(mu): _m)
        self.dt = dt
        self.client = pb.connect(pb.GUI if gui else pb.DIRECT)
        c = self.client
        pb.setGravity(0, 0, -model.gravity, physicsClientId=c)
        pb.setTimeStep(dt, physicsClientId=c)
        plane = pb.createCollisionShape(pb.GEOM_PLANE, physicsClientId=c)
        self.ground = pb.createMultiBody(0, plane, physicsClientId=c)
        pb.changeDynamics(self.ground, -1, lateralFriction=1.0, physicsClientId=c)
        self.robot = pb.loadURDF(
            str(model.urdf_path), useFixedBase=True, flags=pb.URDF_USE_INERTIA_FROM_FILE, physicsClientId=c
        )
        names = {pb.getJointInfo(self.robot, j, physicsClientId=c)[1].decode(): j for j in range(self._n_joints())}
        try:
            self.joint_ids = [names[j.name] for j in model.joints]
            self.foot_link = names[self._foot_joint_name(names)]
        except KeyError as exc:
            raise BipedSlideError(f"PyBullet did not load joint {exc} of {model.urdf_path}") from None
        for link in range(-1, self._n_joints()):
            pb.changeDynamics(
                self.robot, link, linearDamping=0.0, angularDamping=0.0, jointDamping=0.0, physicsClientId=c
            )
        for j in range(self._n_joints()):
            pb.setJointMotorControl2(self.robot, j, pb.VELOCITY_CONTROL, force=0.0, physicsClientId=c)
        self.actuated = [self.joint_ids[i] for i in model.actuated]
        self.t = 0.0
        self.force = np.zeros(2)
        self._read_state()

    def _n_joints(self) -> int:
        return pb.getNumJoints(self.robot, physicsClientId=self.client)

    def _foot_joint_name(self, names: dict[str, int]) -> str:
        for name, j in names.items():
            if pb.getJointInfo(self.robot, j, physicsClientId=self.client)[12].decode() == self.model.foot_frame:
                return name
        raise KeyError(self.model.foot_frame)

    def close(self) -> None:
        """Disconnect from PyBullet."""
        if pb.isConnected(self.client):
            pb.disconnect(self.client)

    def reset(self, q: np.ndarray, v: np.ndarray) -> None:
        """Set the state (q, v) of the model's coordinates."""
        q = self.model.check_q(q)
        v = self.model.check_v(v)
        for k, j in enumerate(self.joint_ids):
            pb.resetJointState(self.robot, j, q[k], v[k], physicsClientId=self.client)
        self.t = 0.0
        self.force = np.zeros(2)
        self._read_state()
        self._set_friction()

    def _read_state(self) -> None:
        """Read the joint states once per step; q, v and the friction use this copy."""
        states = pb.getJointStates(self.robot, self.joint_ids, physicsClientId=self.client)
        self._q = np.array([s[0] for s in states])
        self._v = np.array([s[1] for s in states])
        self._mu = float(self.mu_fn(float(self.model.contact_point(self._q)[0])))

    @property
    def q(self) -> np.ndarray:
        """Configuration in the model's coordinates."""
        return self._q.copy()

    @property
    def v(self) -> np.ndarray:
        """Velocity in the model's coordinates."""
        return self._v.copy()

    def mu_at_foot(self) -> float:
        """Friction coefficient at the contact point now."""
        return self._mu

    def _set_friction(self) -> None:
        pb.changeDynamics(self.robot, self.foot_link, lateralFriction=self._mu, physicsClientId=self.client)

    def contact_force(self) -> np.ndarray:
        """Force of the ground on the foot, [F_x, F_y] in the paper's plane, N."""
        total = np.zeros(3)
        for cp in pb.getContactPoints(self.robot, self.ground, linkIndexA=self.foot_link, physicsClientId=self.client):
            total += cp[9] * np.array(cp[7]) + cp[10] * np.array(cp[11]) + cp[12] * np.array(cp[13])
        return PLANE @ total

    def other_link_contacts(self) -> list[int]:
        """Links other than the foot that touch the ground."""
        links = {cp[3] for cp in pb.getContactPoints(self.robot, self.ground, physicsClientId=self.client)}
        return sorted(links - {self.foot_link})

    def step(self, tau: np.ndarray) -> np.ndarray:
        """Apply joint torques for one period and return the sensed contact force."""
        tau = np.asarray(tau, dtype=float)
        if tau.shape != (len(self.actuated),) or not np.all(np.isfinite(tau)):
            raise BipedSlideError(f"torque must be {len(self.actuated)} finite numbers, got {tau.tolist()}")
        self._set_friction()
        pb.setJointMotorControlArray(
            self.robot, self.actuated, pb.TORQUE_CONTROL, forces=tau.tolist(), physicsClientId=self.client
        )
        pb.stepSimulation(physicsClientId=self.client)
        self.t += self.dt
        self._read_state()
        self.force = self.contact_force()
        return self.force.copy()

    def fall_reason(self) -> str | None:
        """Why the robot has fallen, or None (torso beyond 90 degrees, another link on the ground)."""
        if abs(self._q[N_BASE]) > math.pi / 2:
            return "torso beyond 90 degrees"
        others = self.other_link_contacts()
        if others:
            return f"link(s) {others} touching the ground"
        return None
