"""Sensor and actuator faults, and pushes: what the controller may meet beyond a clean simulation.

Every fault is a scenario key of the ``[faults]`` table, off by default, and
seeded from ``scenario.seed`` (the same scenario and seed give the same
noise, tick by tick):

========================== ======================================================== ==========
key                        what it does                                              unit
========================== ======================================================== ==========
``force_noise_rel``        the sensed force times (1 + n), n ~ N(0, sigma) per axis  -
``force_noise_abs``        plus N(0, sigma) per axis                                 N
``force_bias_x``, ``_y``   plus a constant                                           N
``force_dropout``          the probability that a tick's force is lost (NaN)         -
``force_delay_ticks``      the controller sees the force of k ticks ago              ticks
``state_noise_q``          q plus N(0, sigma) per coordinate (rad or m)              rad, m
``state_noise_v``          v plus N(0, sigma) per coordinate                         rad/s, m/s
``state_delay_ticks``      the controller sees q, v of k ticks ago                   ticks
``torque_scale``           the actuators deliver at most this times the limits       -
``push_force``             a horizontal force at the torso's CoM, forward positive   N
``push_time``              when the push starts                                      s
``push_duration``          how long it lasts                                         s
========================== ======================================================== ==========

:class:`Sensors` turns the engine's true state and force into the
controller's measurement; the runner (:func:`biped_slide.sim.runner.run_closed_loop`)
logs the true ones.  ``torque_scale`` clips the torque the engine applies
(the controller does not know: an actuator weaker than its model); the push
goes through the engine's ``apply_external_force`` (the reference simulator
and PyBullet have it).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, fields

import numpy as np
import pinocchio as pin

from biped_slide.config import settings_from_keys
from biped_slide.errors import BipedSlideError
from biped_slide.model import BipedModel


@dataclass(frozen=True)
class FaultConfig:
    """The faults of a run (all off by default); see the module docstring for each key."""

    force_noise_rel: float = 0.0
    force_noise_abs: float = 0.0
    force_bias_x: float = 0.0
    force_bias_y: float = 0.0
    force_dropout: float = 0.0
    force_delay_ticks: int = 0
    state_noise_q: float = 0.0
    state_noise_v: float = 0.0
    state_delay_ticks: int = 0
    torque_scale: float = 1.0
    push_force: float = 0.0
    push_time: float = 0.0
    push_duration: float = 0.0

    def __post_init__(self) -> None:
        for f in fields(self):
            value = getattr(self, f.name)
            if isinstance(value, bool) or not isinstance(value, int | float) or not math.isfinite(value):
                raise BipedSlideError(f"faults.{f.name} must be a finite number, got {value!r}")
        nonnegative = ("force_noise_rel", "force_noise_abs", "state_noise_q", "state_noise_v", "push_time")
        for name in (*nonnegative, "push_duration", "force_delay_ticks", "state_delay_ticks"):
            if getattr(self, name) < 0:
                raise BipedSlideError(f"faults.{name} must be >= 0, got {getattr(self, name)!r}")
        if not 0.0 <= self.force_dropout <= 1.0:
            raise BipedSlideError(f"faults.force_dropout must be a probability in [0, 1], got {self.force_dropout!r}")
        if not self.torque_scale > 0.0:
            raise BipedSlideError(f"faults.torque_scale must be > 0, got {self.torque_scale!r}")
        for name in ("force_delay_ticks", "state_delay_ticks"):
            if int(getattr(self, name)) != getattr(self, name):
                raise BipedSlideError(f"faults.{name} must be a whole number of ticks, got {getattr(self, name)!r}")

    @classmethod
    def from_values(cls, values: dict[str, object]) -> FaultConfig:
        """From a scenario's flat keys (``faults.<name>``); absent keys keep their default."""
        return settings_from_keys(cls, "faults", values, "fault")

    @property
    def sensors_faulty(self) -> bool:
        """True when the controller's measurement differs from the truth."""
        defaults = FaultConfig()
        return any(
            getattr(self, n) != getattr(defaults, n)
            for n in ("force_noise_rel", "force_noise_abs", "force_bias_x", "force_bias_y", "force_dropout",
                      "force_delay_ticks", "state_noise_q", "state_noise_v", "state_delay_ticks")
        )  # fmt: skip

    @property
    def pushes(self) -> bool:
        """True when a push is set (a nonzero force for a positive duration)."""
        return self.push_force != 0.0 and self.push_duration > 0.0

    def push_at(self, t: float) -> float:
        """The push's horizontal force at time t (N): ``push_force`` for ``push_time <= t < push_time + push_duration``.

        The ends are compared to half a microsecond so that tick times like
        k * dt fall on the intended side.
        """
        if not self.pushes:
            return 0.0
        start, end = self.push_time - 5e-7, self.push_time + self.push_duration - 5e-7
        return self.push_force if start <= t < end else 0.0


def push_point(model: BipedModel) -> tuple[str, np.ndarray]:
    """(link, point in the link's frame, m) where a push acts: the centre of mass of the torso's body.

    The torso's body is the one the torso joint (``RobotRoles.torso``)
    moves; its centre of mass comes from Pinocchio's inertia of that joint.
    """
    m = model.model
    joint = m.getJointId(model.roles.torso)
    bodies = [f for f in m.frames if f.type == pin.FrameType.BODY and f.parentJoint == joint]
    if not bodies:
        raise BipedSlideError(f"the torso joint {model.roles.torso!r} moves no body to push")
    body = min(bodies, key=lambda f: np.linalg.norm(f.placement.translation))  # the joint's own child link
    com_in_joint = m.inertias[joint].lever
    return body.name, np.asarray(body.placement.actInv(com_in_joint), dtype=float)


@dataclass
class Pusher:
    """The push of a :class:`FaultConfig` applied to an engine tick by tick.

    Attributes
    ----------
    faults : FaultConfig
    link : str
        The pushed link, and ``point`` in its frame (m): :func:`push_point`.
    point : numpy.ndarray
    pushing : bool
        Whether the engine holds the push now.
    """

    faults: FaultConfig
    link: str
    point: np.ndarray
    pushing: bool = False

    def before_step(self, engine, t: float) -> float:
        """Before the step of the tick at time t: the push applied, or cleared after it; its force, N."""
        push = self.faults.push_at(t)
        if push != 0.0:
            engine.apply_external_force(self.link, self.point, np.array([push, 0.0]))
            self.pushing = True
        else:
            self.release(engine)
        return push

    def release(self, engine) -> None:
        """The push cleared from the engine if it holds it."""
        if self.pushing:
            engine.clear_external_force()
            self.pushing = False


class Sensors:
    """The controller's measurement of q, v and the contact force, with the faults of :class:`FaultConfig`.

    Parameters
    ----------
    faults : FaultConfig
        The sensor faults (the actuator ones are the runner's).
    seed : int
        Seeds the noise and the dropouts (one generator, drawn in a fixed order every tick).

    Attributes
    ----------
    force_ring, q_ring, v_ring : numpy.ndarray
        The last ``force_delay_ticks + 1`` sensed forces and ``state_delay_ticks + 1``
        sensed states (q and v, allocated at the first tick), ring buffers.
    rings : numpy.ndarray
        Their positions (int32): the force ring's next slot and fill, the state ring's next slot and fill.
        A loop in C (``sim/native_loop.h``) measures on these same arrays.
    """

    def __init__(self, faults: FaultConfig, seed: int) -> None:
        self.faults = faults
        self._rng = np.random.default_rng([int(seed), 20261215])
        self.force_ring = np.zeros((int(faults.force_delay_ticks) + 1, 2))
        self.q_ring: np.ndarray | None = None
        self.v_ring: np.ndarray | None = None
        self.rings = np.zeros(4, dtype=np.intc)

    def allocate(self, nq: int) -> None:
        """The state rings for nq coordinates (once; the first :meth:`measure` does it too)."""
        if self.q_ring is None:
            length = int(self.faults.state_delay_ticks) + 1
            self.q_ring, self.v_ring = np.zeros((length, nq)), np.zeros((length, nq))

    def draws(self, n: int, nq: int) -> np.ndarray:
        """The next n ticks' random numbers, (n, 5 + 2 nq), in the order a tick draws them.

        Columns: the force's relative noise (2), its absolute noise (2), the
        dropout's uniform draw, q's noise (nq) and v's (nq), standard normal
        but for the uniform one.
        """
        normal, uniform = self._rng.standard_normal, self._rng.random
        out = np.empty((n, 5 + 2 * nq))
        for k in range(n):  # consecutive normals are one stream: the force's four, then q's and v's 2 nq
            row = out[k]
            row[0:4] = normal(4)
            row[4] = uniform()
            row[5:] = normal(2 * nq)
        return out

    def measure(self, q: np.ndarray, v: np.ndarray, force: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(q, v, force) as the controller sees them this tick."""
        f = self.faults
        nq = len(q)
        self.allocate(nq)
        d = self.draws(1, nq)[0]
        fm = np.array(force, dtype=float)
        fm = fm * (1.0 + f.force_noise_rel * d[0:2]) + f.force_noise_abs * d[2:4]
        fm = fm + (f.force_bias_x, f.force_bias_y)
        if d[4] < f.force_dropout:
            fm = np.full(2, np.nan)
        qm = q + f.state_noise_q * d[5 : 5 + nq]
        vm = v + f.state_noise_v * d[5 + nq :]
        r = self.rings
        oldest_force = _ring_push(self.force_ring, r, 0, fm)
        oldest_state = _ring_push(self.q_ring, r, 2, qm)
        self.v_ring[(int(r[2]) - 1) % len(self.v_ring)] = vm  # the same slot as q's
        return self.q_ring[oldest_state].copy(), self.v_ring[oldest_state].copy(), self.force_ring[oldest_force].copy()


def _ring_push(ring: np.ndarray, rings: np.ndarray, at: int, value: np.ndarray) -> int:
    """Put ``value`` in the ring's next slot (``rings[at]``, its fill ``rings[at + 1]``); the oldest slot's index.

    The ring keeps the last ``len(ring)`` values, like a deque of that maxlen.
    """
    length = len(ring)
    head = int(rings[at])
    ring[head] = value
    head = (head + 1) % length
    fill = min(int(rings[at + 1]) + 1, length)
    rings[at], rings[at + 1] = head, fill
    return (head - fill) % length
