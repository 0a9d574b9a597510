"""What the closed loop needs of a simulator: the :class:`Engine` protocol.

An engine holds the robot's state, takes joint torques for one control
period and returns the contact force a sensor at the foot would measure.
The runner (:func:`biped_slide.sim.runner.run_closed_loop`) is typed on it;
the model-consistent reference simulator
(:class:`~biped_slide.sim.reference.ReferenceSimulator`) and PyBullet
(:class:`~biped_slide.sim.pybullet_world.PyBulletWorld`) implement it, and
so can any later engine: nothing else is asked of it.  An engine that can
also run the closed loop itself in compiled code implements
:class:`~biped_slide.sim.native.NativeLoop` besides.

Conventions: q and v in the model's coordinates (``BipedModel``), SI units;
the force [F_x, F_y] is the ground's force on the robot in the paper's
plane (x forward, y up), N.
"""

from __future__ import annotations

from typing import Protocol, runtime_checkable

import numpy as np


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
