"""What the closed loop needs of a simulator: the :class:`Engine` protocol.

An engine holds the robot's state, takes joint torques for one control
period and returns the contact force a sensor at the foot would measure.
The runner (:func:`biped_slide.sim.runner.run_closed_loop`) is typed on it;
the model-consistent reference simulator
(:class:`~biped_slide.sim.reference.ReferenceSimulator`) and PyBullet
(:class:`~biped_slide.sim.pybullet_world.PyBulletWorld`) implement it, and
so can any later engine: nothing else is asked of it.

Conventions: q and v in the model's coordinates (``BipedModel``), SI units;
the force [F_x, F_y] is the ground's force on the robot in the paper's
plane (x forward, y up), N.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING, Protocol, runtime_checkable

import numpy as np

if TYPE_CHECKING:
    from biped_slide.controller.balance import BalanceController, TickRecord
    from biped_slide.sim.native import NativeFaults


@runtime_checkable
class Engine(Protocol):
    """A simulator the closed loop can drive (see the module docstring for units and frames).

    Attributes
    ----------
    dt : float
        The control period one :meth:`step` advances, s.
    t : float
        Simulated time, s.
    q, v : numpy.ndarray
        Configuration and velocity now.
    force : numpy.ndarray
        The contact force sensed over the last step (zero after :meth:`reset`).
    """

    dt: float

    @property
    def t(self) -> float: ...

    @property
    def q(self) -> np.ndarray: ...

    @property
    def v(self) -> np.ndarray: ...

    @property
    def force(self) -> np.ndarray: ...

    def reset(self, q: np.ndarray, v: np.ndarray) -> None:
        """Start from (q, v) at t = 0."""
        ...

    def step(self, tau: np.ndarray) -> np.ndarray:
        """Apply the actuated joints' torques ``tau`` (N m) for one period; return the sensed contact force."""
        ...

    def mu_at_foot(self) -> float:
        """The ground's friction coefficient under the foot now."""
        ...

    def fall_reason(self) -> str | None:
        """Why the robot has fallen (a sentence), or None while it has not."""
        ...

    def close(self) -> None:
        """Release what the engine holds (a physics server, a window); idempotent."""
        ...


@dataclass(frozen=True)
class LoopChunk:
    """Ticks of the closed loop an engine ran in compiled code (:meth:`NativeLoop.run_native`).

    Attributes
    ----------
    records : list of TickRecord
        The controller's record of each tick.
    q, v : numpy.ndarray
        (ticks, nq): the state each tick's controller was given.
    force : numpy.ndarray
        (ticks, 2): the contact force it was given, N.
    mu_true : numpy.ndarray
        (ticks,): the friction under the foot at each tick.
    next_force : numpy.ndarray
        The force the next tick is given (that of the last step), N.
    sensed_q, sensed_v, sensed_force : numpy.ndarray or None
        With sensor faults, what the controller was given instead.
    tau_applied : numpy.ndarray or None
        With a torque scale, the torque the actuators delivered.
    """

    records: list[TickRecord]
    q: np.ndarray
    v: np.ndarray
    force: np.ndarray
    mu_true: np.ndarray
    next_force: np.ndarray
    sensed_q: np.ndarray | None = None
    sensed_v: np.ndarray | None = None
    sensed_force: np.ndarray | None = None
    tau_applied: np.ndarray | None = None


@runtime_checkable
class NativeLoop(Protocol):
    """An engine that can also run the closed loop itself, with a controller's C tick, in compiled code.

    :func:`~biped_slide.sim.runner.run_closed_loop` uses it when the
    controller has a C tick (:meth:`BalanceController.native_tick`) and
    :meth:`can_run_native` says yes; the log is the same, bit for bit, as
    that of its Python loop over :meth:`Engine.step`.
    """

    def can_run_native(self) -> bool:
        """Whether :meth:`run_native` can run now (the engine's compiled step, no Python callback per step)."""
        ...

    def run_native(
        self, controller: BalanceController, n: int, force: np.ndarray, faults: NativeFaults | None = None
    ) -> LoopChunk:
        """At most ``n`` ticks from the force ``force``: fewer when the robot fell in the last one.

        ``faults`` puts sensor faults and a torque scale between the engine and the controller, as
        the runner's Python loop does (not a push: the runner runs those ticks in Python).
        """
        ...
