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
contact points between the foot and the ground, in the paper's plane.  For
``getContactPoints(robot, ground)`` PyBullet orients ``contactNormalOnB``
for the query (from the ground to the robot) but reports the two friction
forces as Bullet's contact manifold holds them, and the manifold's body
order depends on the collision algorithm: a sphere on a ``GEOM_PLANE`` has
the robot first, a sphere on a ``GEOM_BOX`` the ground first.  Bullet builds
``lateralFrictionDir1/2`` from the manifold's own normal (``btPlaneSpace1``),
so ``dir1 x dir2`` is that normal, and the force on the robot is

    normalForce * n + s * (lateralFriction1 * dir1 + lateralFriction2 * dir2),
    s = sign((dir1 x dir2) . n),

per contact point: s = +1 on the plane, -1 on the boxes (taking the reported
friction forces at face value gets the box case wrong).  Both were checked against the measured deceleration, -mu g on
flat ground (tests/test_pybullet.py).

Terrain (:mod:`biped_slide.sim.terrain`): the flat ground is a
``GEOM_PLANE``; any other profile is one static box per straight piece, its
top face exactly on the piece.  At a concave kink the two boxes run on past
the kink, each under the other's face, so no edge or gap is exposed; at a
convex kink they end at the kink line, where their top edges meet.  The
slope changes are then the only kinks the sphere meets (no triangle mesh,
no internal-edge bumps).

A fall ends the run: the torso beyond 90 degrees, any link but the foot
touching the ground, or the foot off the ground for longer than
``max_airborne`` (0.3 s by default; the flights over the trapezoid's convex
kinks last about 0.1 s).

With a controller's C tick, :meth:`PyBulletWorld.run_native` runs the
closed loop in C through PyBullet's C API (:mod:`biped_slide.sim.pybullet_native`),
the same calls as :meth:`PyBulletWorld.step` and the same bits.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from typing import TYPE_CHECKING

import numpy as np
import pybullet as pb

from biped_slide.conventions import PLANE
from biped_slide.errors import BipedSlideError
from biped_slide.model import N_BASE, BipedModel
from biped_slide.sim.native import FaultSetup, LoopBuffers, LoopChunk, checked_tick
from biped_slide.sim.pybullet_native import Loop, native_step
from biped_slide.sim.terrain import Terrain

if TYPE_CHECKING:
    from biped_slide.controller.balance import BalanceController

#: The world axes of the paper's plane (PLANE's rows select them): [F_x, F_y] = f[_AXES] of a world force f.
_AXES = tuple(int(np.flatnonzero(row)[0]) for row in PLANE)

#: Depth of the terrain boxes and their extension past a concave kink, m.
BOX_DEPTH = 1.0
CONCAVE_OVERLAP = 0.25


class PyBulletWorld:
    """A headless (or GUI) PyBullet simulation of the biped on a terrain.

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
    terrain : Terrain, optional
        Ground profile (default flat).
    max_airborne : float
        Longest time the foot may be off the ground before the run counts as a fall, s.
    """

    def __init__(
        self,
        model: BipedModel,
        mu: float | Callable[[float], float],
        dt: float = 1e-3,
        gui: bool = False,
        terrain: Terrain | None = None,
        max_airborne: float = 0.3,
    ) -> None:
        if not (math.isfinite(dt) and dt > 0):
            raise BipedSlideError(f"dt must be positive, got {dt!r}")
        if not (math.isfinite(max_airborne) and max_airborne > 0):
            raise BipedSlideError(f"max_airborne must be positive, got {max_airborne!r}")
        self.model = model
        self.terrain = terrain or Terrain.flat()
        self.max_airborne = max_airborne
        self.mu_fn: Callable[[float], float] = mu if callable(mu) else (lambda _x, _m=float(mu): _m)
        self._mu_const = None if callable(mu) else float(mu)  # no contact point needed each step
        self.dt = dt
        self.client = pb.connect(pb.GUI if gui else pb.DIRECT)
        c = self.client
        pb.setGravity(0, 0, -model.gravity, physicsClientId=c)
        pb.setTimeStep(dt, physicsClientId=c)
        self.grounds = self._build_terrain()
        self._ground_set = frozenset(self.grounds)
        self._mu_set: float | None = None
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
        self._ticks = 0  # t = ticks * dt, not a running sum (no drift of the time stamps)
        self.force = np.zeros(2)
        self.airborne_time = 0.0
        self._points: list[tuple] = []
        #: Set to a list to have each step's ``stepSimulation`` time appended, ns (the benchmarks' physics floor).
        self.physics_ns: list[int] | None = None
        self._push: tuple[int, np.ndarray, np.ndarray] | None = None
        self._read_state()
        self._native = None if gui else native_step(self)

    def _build_terrain(self) -> list[int]:
        """Static ground bodies, friction 1 (the foot carries mu)."""
        c = self.client
        if self.terrain.is_flat:
            shapes = [(pb.createCollisionShape(pb.GEOM_PLANE, physicsClientId=c), [0, 0, 0], [0, 0, 0, 1])]
        else:
            shapes = []
            slopes = self.terrain.slopes
            n = len(slopes)
            for k, (a, b) in enumerate(self.terrain.segments()):
                d = (b - a) / np.linalg.norm(b - a)
                start = 0.0 if k == 0 or slopes[k] < slopes[k - 1] else -CONCAVE_OVERLAP
                end = np.linalg.norm(b - a) + (CONCAVE_OVERLAP if k < n - 1 and slopes[k + 1] > slopes[k] else 0.0)
                normal = np.array([-d[1], d[0]])
                mid = a + d * (start + end) / 2.0 - normal * BOX_DEPTH / 2.0
                half = [(end - start) / 2.0, 1.0, BOX_DEPTH / 2.0]
                shape = pb.createCollisionShape(pb.GEOM_BOX, halfExtents=half, physicsClientId=c)
                # rotate the box's x axis onto the piece: about +y by -angle
                orn = pb.getQuaternionFromEuler([0.0, -math.atan2(d[1], d[0]), 0.0])
                shapes.append((shape, [mid[0], 0.0, mid[1]], orn))
        bodies = []
        for shape, pos, orn in shapes:
            body = pb.createMultiBody(0, shape, basePosition=pos, baseOrientation=orn, physicsClientId=c)
            pb.changeDynamics(body, -1, lateralFriction=1.0, restitution=0.0, physicsClientId=c)
            bodies.append(body)
        return bodies

    def _n_joints(self) -> int:
        return pb.getNumJoints(self.robot, physicsClientId=self.client)

    def _foot_joint_name(self, names: dict[str, int]) -> str:
        for name, j in names.items():
            if pb.getJointInfo(self.robot, j, physicsClientId=self.client)[12].decode() == self.model.foot_frame:
                return name
        raise KeyError(self.model.foot_frame)

    def close(self) -> None:
        """Disconnect from PyBullet (idempotent)."""
        self._native = None  # its client handle ends with the connection
        if pb.isConnected(self.client):
            pb.disconnect(self.client)

    def reset(self, q: np.ndarray, v: np.ndarray) -> None:
        """Set the state (q, v) of the model's coordinates."""
        q = self.model.check_q(q)
        v = self.model.check_v(v)
        for k, j in enumerate(self.joint_ids):
            pb.resetJointState(self.robot, j, q[k], v[k], physicsClientId=self.client)
        self.t = 0.0
        self._ticks = 0  # t = ticks * dt, not a running sum (no drift of the time stamps)
        self.force = np.zeros(2)
        self.airborne_time = 0.0
        self._points = []
        self._push = None
        self._read_state()
        self._set_friction()

    def apply_external_force(self, link: str, point: np.ndarray, force: np.ndarray) -> None:
        """Push: the force [F_x, F_y] (N, paper plane) at ``point`` (m, in the frame of ``link``) from now on.

        PyBullet clears external forces after every step, so it is applied
        again before each one, at the point's position then, until
        :meth:`clear_external_force` or :meth:`reset`.

        Raises
        ------
        BipedSlideError
            For a link the robot does not have (the message lists its links),
            or a point or force that is not 3 (2) finite numbers.
        """
        c = self.client
        links = {pb.getJointInfo(self.robot, j, physicsClientId=c)[12].decode(): j for j in range(self._n_joints())}
        if link not in links:
            raise BipedSlideError(f"no link {link!r} moved by a joint; the robot's links are {sorted(links)}")
        p = np.asarray(point, dtype=float)
        f = np.asarray(force, dtype=float)
        if p.shape != (3,) or not np.all(np.isfinite(p)):
            raise BipedSlideError(f"point must be 3 finite numbers (m), got {np.asarray(point).tolist()}")
        if f.shape != (2,) or not np.all(np.isfinite(f)):
            raise BipedSlideError(f"force must be 2 finite numbers (N), got {np.asarray(force).tolist()}")
        self._push = (links[link], p, f)

    def clear_external_force(self) -> None:
        """No external force from now on."""
        self._push = None

    def _apply_push(self) -> None:
        link, point, force = self._push
        c = self.client
        state = pb.getLinkState(self.robot, link, computeForwardKinematics=True, physicsClientId=c)
        rotation = np.array(pb.getMatrixFromQuaternion(state[5], physicsClientId=c)).reshape(3, 3)
        at = np.asarray(state[4]) + rotation @ point
        pb.applyExternalForce(
            self.robot,
            link,
            [float(force[0]), 0.0, float(force[1])],
            at.tolist(),
            pb.WORLD_FRAME,
            physicsClientId=c,
        )

    def _read_state(self) -> None:
        """Read the joint states once per step; q, v and the friction use this copy."""
        states = pb.getJointStates(self.robot, self.joint_ids, physicsClientId=self.client)
        self._q = np.array([s[0] for s in states])
        self._v = np.array([s[1] for s in states])
        if self._mu_const is None:  # friction at the foot's x, the engine's own foot position
            foot = pb.getLinkState(
                self.robot, self.foot_link, computeForwardKinematics=True, physicsClientId=self.client
            )[4]
            self._mu = float(self.mu_fn(float(foot[0])))
        else:
            self._mu = self._mu_const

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
        if self._mu != self._mu_set:  # only when it changes: one engine call fewer per step on uniform ground
            pb.changeDynamics(self.robot, self.foot_link, lateralFriction=self._mu, physicsClientId=self.client)
            self._mu_set = self._mu

    def _ground_contacts(self) -> list[tuple]:
        """The robot's contact points with the ground bodies (one engine query for all of them)."""
        grounds = self._ground_set
        return [cp for cp in pb.getContactPoints(self.robot, physicsClientId=self.client) if cp[2] in grounds]

    def contact_force(self, points: list[tuple] | None = None) -> np.ndarray:
        """Force of the ground on the foot, [F_x, F_y] in the paper's plane, N."""
        fx = fy = fz = 0.0
        for cp in self._ground_contacts() if points is None else points:
            if cp[3] == self.foot_link:
                n, d1, d2 = cp[7], cp[11], cp[13]
                # sign((d1 x d2) . n): is the manifold's normal the query's?
                triple = (
                    n[0] * (d1[1] * d2[2] - d1[2] * d2[1])
                    + n[1] * (d1[2] * d2[0] - d1[0] * d2[2])
                    + n[2] * (d1[0] * d2[1] - d1[1] * d2[0])
                )
                f1, f2 = (cp[10], cp[12]) if triple >= 0.0 else (-cp[10], -cp[12])
                fx += cp[9] * n[0] + f1 * d1[0] + f2 * d2[0]
                fy += cp[9] * n[1] + f1 * d1[1] + f2 * d2[1]
                fz += cp[9] * n[2] + f1 * d1[2] + f2 * d2[2]
        f = (fx, fy, fz)
        return np.array((f[_AXES[0]], f[_AXES[1]]))  # PLANE @ f, without a matrix product per step

    def other_link_contacts(self, points: list[tuple] | None = None) -> list[int]:
        """Links other than the foot that touch the ground."""
        links = {cp[3] for cp in (self._ground_contacts() if points is None else points)}
        return sorted(links - {self.foot_link})

    def step(self, tau: np.ndarray) -> np.ndarray:
        """Apply joint torques for one period and return the sensed contact force."""
        tau = np.asarray(tau, dtype=float)
        if tau.shape != (len(self.actuated),) or not all(map(math.isfinite, tau.tolist())):
            raise BipedSlideError(f"torque must be {len(self.actuated)} finite numbers, got {tau.tolist()}")
        self._set_friction()
        if self._push is not None:
            self._apply_push()
        pb.setJointMotorControlArray(
            self.robot, self.actuated, pb.TORQUE_CONTROL, forces=tau.tolist(), physicsClientId=self.client
        )
        if self.physics_ns is None:
            pb.stepSimulation(physicsClientId=self.client)
        else:
            start = time.perf_counter_ns()
            pb.stepSimulation(physicsClientId=self.client)
            self.physics_ns.append(time.perf_counter_ns() - start)
        self._ticks += 1
        self.t = self._ticks * self.dt
        self._read_state()
        self._points = self._ground_contacts()
        self.force = self.contact_force(self._points)
        on_ground = any(cp[3] == self.foot_link for cp in self._points)
        self.airborne_time = 0.0 if on_ground else self.airborne_time + self.dt
        return self.force.copy()

    def can_run_native(self) -> bool:
        """Whether :meth:`run_native` can run: its C loop was built and checked, no push, no physics timing."""
        return self._native is not None and self._push is None and self.physics_ns is None

    def run_native(
        self, controller: BalanceController, n: int, force: np.ndarray, faults: FaultSetup | None = None
    ) -> LoopChunk:
        """The closed loop in C for at most ``n`` ticks: the controller's C tick, then this world's step.

        Each tick is what the runner's Python loop does over :meth:`step`,
        through PyBullet's C API (``pybullet_step.c``, the same bits); it
        stops after the step from which :meth:`fall_reason` names a fall.

        Raises
        ------
        BipedSlideError
            When it cannot run (:meth:`can_run_native`, or a controller without a C tick).
        """
        needs = "the PyBullet loop in C (built and checked), no push and no physics timing"
        tick = checked_tick(controller, n, self.can_run_native(), needs)
        f = np.asarray(force, dtype=float).reshape(2)
        native = self._native
        w = native.world
        native.q[:], native.v[:] = self._q, self._v
        w.force[0], w.force[1] = float(f[0]), float(f[1])
        w.mu, w.airborne = self._mu, self.airborne_time
        w.mu_set_valid = int(self._mu_set is not None)
        w.mu_set = 0.0 if self._mu_set is None else self._mu_set
        buffers = LoopBuffers.allocate(tick, n, self.model.nq, len(controller.tau_max), faults)
        loop = Loop(io=buffers.io, dt=self.dt, max_airborne=self.max_airborne, ticks=self._ticks)
        done = native.run(loop, n)
        # the Python state of the world after those steps, as step() leaves it
        self._ticks = int(loop.ticks)
        self.t = self._ticks * self.dt
        self._q, self._v = native.q.copy(), native.v.copy()
        self._mu = float(w.mu)
        self._mu_set = float(w.mu_set) if w.mu_set_valid else None
        self.airborne_time = float(w.airborne)
        self.force = np.array((w.force[0], w.force[1]))
        self._points = self._ground_contacts()
        return buffers.chunk(controller, done, self.force)

    def fall_reason(self) -> str | None:
        """Why the robot has fallen, or None.

        Torso beyond 90 degrees, another link on the ground, or the foot off
        the ground for longer than ``max_airborne``.
        """
        if abs(self._q[N_BASE]) > math.pi / 2:
            return "torso beyond 90 degrees"
        others = self.other_link_contacts(self._points)
        if others:
            names = [
                "base" if j < 0 else pb.getJointInfo(self.robot, j, physicsClientId=self.client)[12].decode()
                for j in others
            ]
            return f"link(s) {names} touching the ground"
        if self.airborne_time > self.max_airborne + 1e-12:
            return f"foot off the ground for more than {self.max_airborne} s"
        return None
