"""Tasks of biped_slide's own that a mode's QP may add to the paper's (``constraints`` in a mode's table).

The paper's QP (Eqs. 28-35) tracks two tasks, the equilibrium variable U
and the posture (the knee), with the two actuators of the three-link biped;
the torso has no task of its own and is reached only through the
equilibrium offset Delta U of Eqs. (21)-(25), which the torso recovery
coefficient switches off while |E| is large.  When the equilibrium target
jumps (mu* at a slope change: 0.15 to 0.39 at the foot of a 13-degree
uphill, a U error of 0.13 m), the fastest way for the QP to move the CoM is
to swing the torso about the hip, and the torso is thrown forward
(-8 rad/s within 40 ms at 6 m/s, a fall).

:class:`TorsoTask` is a weighted task (a cost, not a constraint) on the
torso's angular acceleration, theta_dd = Kp (theta_ref - theta) - Kd theta_d:
with a weight of the posture task's order it makes the QP move the CoM
with the legs too, trading some of the posture task for the torso.  It is
one of biped_slide's named departures from the paper (``departures.toml``).
"""

from __future__ import annotations

import math

import numpy as np

from biped_slide.controller.formulation import Constraint, Layout, QPContext
from biped_slide.conventions import N_BASE
from biped_slide.errors import BipedSlideError


class TorsoTask(Constraint):
    """theta_dd = kp (theta_ref - theta) - kd theta_d, as a cost weight |.|^2 (biped_slide's, not the paper's).

    Parameters
    ----------
    kp : float
        Stiffness, 1/s^2.
    kd : float
        Damping, 1/s.
    weight : float
        The cost's weight (the paper's tasks: rho_U = 1000 and rho_q = 1 in sliding, Table 2).
    theta_ref : float
        Reference torso angle, rad (upright: 0).
    """

    name = "torso_task"

    def __init__(self, kp: float, kd: float, weight: float, theta_ref: float = 0.0) -> None:
        for label, value in (("kp", kp), ("kd", kd), ("weight", weight), ("theta_ref", theta_ref)):
            if isinstance(value, bool) or not isinstance(value, int | float) or not math.isfinite(value):
                raise BipedSlideError(f"TorsoTask {label} must be a finite number, got {value!r}")
        if kp < 0.0 or kd < 0.0 or not weight > 0.0:
            raise BipedSlideError(
                f"TorsoTask needs kp, kd >= 0 and weight > 0, got kp={kp!r} kd={kd!r} weight={weight!r}"
            )
        self.kp, self.kd, self.weight, self.theta_ref = float(kp), float(kd), float(weight), float(theta_ref)

    def size(self, layout: Layout) -> int:
        return 1

    def fill(self, ctx: QPContext, layout: Layout, A: np.ndarray, lo: np.ndarray, hi: np.ndarray) -> None:
        A[0, layout.qdd.start + N_BASE] = 1.0  # theta_dd, the first posture coordinate (the torso angle)
        lo[0] = hi[0] = self.kp * (self.theta_ref - ctx.q[N_BASE]) - self.kd * ctx.v[N_BASE]
