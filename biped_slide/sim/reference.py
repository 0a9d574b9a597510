"""A model-consistent reference simulator with an exact point contact.

It integrates the model's own dynamics, Eq. (38),

    D qdd + C qd + G = B tau + J^T F,

with the same contact model the controller assumes (docs/conventions.md):
the force acts on the foot's material contact point (J), the contact
conditions constrain the contact point p_c (J_pc), on flat ground at
height 0:

* **sliding**: p_c stays on the ground, F_x = -mu(x) sign(s) F_y, where s is
  the contact point's horizontal velocity (Coulomb, Eq. 7);
* **sticking**: p_c is fixed; kept while |F_x| <= mu F_y, else the foot
  slips in the direction opposite to the friction force.

The slide sticks when s changes sign within a step (the horizontal velocity
of p_c is then removed by an impulse through J).  The foot leaving the
ground (F_y < 0) ends the run: a controller that keeps F_y >= alpha_min m g
never gets there.  Torques are held over each control period; the state is
integrated with semi-implicit Euler at ``substeps`` internal steps.  Small
drift of the constraints is removed by Baumgarte stabilisation.

This isolates the controller from a physics engine's contact artefacts:
what the QP predicts is what happens, up to the integration step.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
import pinocchio as pin

from biped_slide.codegen import TermLibrary, load_terms
from biped_slide.errors import BipedSlideError
from biped_slide.model import N_BASE, BipedModel


@dataclass
class ContactState:
    """Contact phase and, while sticking, the anchor of the contact point."""

    sticking: bool = False
    direction: float = 1.0
    anchor_x: float = 0.0
    lifted: bool = False


class ReferenceSimulator:
    """Point-contact simulation of the model's own dynamics.

    Parameters
    ----------
    model : BipedModel
        The robot.
    mu : float or callable
        Friction coefficient, constant or a function of the contact point's
        ground coordinate x (m).
    dt : float
        Control period, s.
    substeps : int
        Internal integration steps per control period.
    terms : TermLibrary, optional
        Term functions (compiled by default).
    baumgarte : float
        Time constant of the constraint stabilisation, s.
    """

    def __init__(
        self,
        model: BipedModel,
        mu: float | Callable[[float], float],
        dt: float = 1e-3,
        substeps: int = 10,
        terms: TermLibrary | None = None,
        baumgarte: float = 0.01,
    ) -> None:
        if substeps < 1:
            raise BipedSlideError(f"substeps must be >= 1, got {substeps}")
        if not (math.isfinite(dt) and dt > 0):
            raise BipedSlideError(f"dt must be positive, got {dt!r}")
        self.model = model
        self.mu_fn: Callable[[float], float] = mu if callable(mu) else (lambda _x, _m=float(mu): _m)
        self.dt = dt
        self.substeps = substeps
        self.h = dt / substeps
        self.terms = terms or load_terms(model)
        self._f = self.terms["model_terms"]
        index = {name: k for k, name in enumerate(self._f.output_names)}
        self._D, self._Cv, self._G = index["D"], index["Cv"], index["G"]
        self._J, self._J_pc, self._drift_pc = index["J"], index["J_pc"], index["drift_pc"]
        self.kp = 1.0 / baumgarte**2
        self.kd = 2.0 / baumgarte
        self.B = model.actuation_matrix()
        self.q = np.zeros(model.nq)
        self.v = np.zeros(model.nq)
        self.t = 0.0
        self.force = np.zeros(2)
        self.contact = ContactState()

    def reset(self, q: np.ndarray, v: np.ndarray, t: float = 0.0) -> None:
        """Start at (q, v); the contact sticks if the contact point is at rest."""
        self.q = self.model.check_q(q).copy()
        self.v = self.model.check_v(v).copy()
        self.t = float(t)
        s = float(self._f(self.q, self.v)[self._J_pc][0] @ self.v)
        pc = self.model.contact_point(self.q)
        self.contact = ContactState(sticking=abs(s) < 1e-9, direction=1.0 if s >= 0 else -1.0, anchor_x=pc[0])
        self.force = np.zeros(2)

    def contact_point(self) -> np.ndarray:
        """Current contact point [x, y], m."""
        return self.model.contact_point(self.q)

    def mu_at_foot(self) -> float:
        """Friction coefficient under the foot now."""
        return float(self.mu_fn(float(self.model.contact_point(self.q)[0])))

    def _accelerations(self, tau: np.ndarray, terms: list[np.ndarray]) -> tuple[np.ndarray, np.ndarray]:
        q, v = self.q, self.v
        D, Cv, G = terms[self._D], terms[self._Cv], terms[self._G]
        J, J_pc, drift_pc = terms[self._J], terms[self._J_pc], terms[self._drift_pc]
        nq = self.model.nq
        rhs = self.B @ tau - Cv[:, 0] - G[:, 0]
        pc_pos = self.model.contact_point(q)
        pc_vel = J_pc @ v
        c = self.contact
        mu = float(self.mu_fn(float(pc_pos[0])))
        if c.sticking:
            err = np.array([pc_pos[0] - c.anchor_x, pc_pos[1]])
            K = np.zeros((nq + 2, nq + 2))
            K[:nq, :nq] = D
            K[:nq, nq:] = -J.T
            K[nq:, :nq] = J_pc
            target = -drift_pc[:, 0] - self.kd * pc_vel - self.kp * err
            sol = np.linalg.solve(K, np.concatenate([rhs, target]))
            F = sol[nq:]
            if abs(F[0]) <= mu * F[1] + 1e-9:
                return sol[:nq], F
            c.sticking = False
            c.direction = -1.0 if F[0] > 0 else 1.0
        dirn = np.array([-mu * c.direction, 1.0])
        K = np.zeros((nq + 1, nq + 1))
        K[:nq, :nq] = D
        K[:nq, nq] = -J.T @ dirn
        K[nq, :nq] = J_pc[1]
        target = -drift_pc[1, 0] - self.kd * pc_vel[1] - self.kp * pc_pos[1]
        sol = np.linalg.solve(K, np.concatenate([rhs, [target]]))
        return sol[:nq], dirn * sol[nq]

    def _stick(self, terms: list[np.ndarray]) -> None:
        """Remove the contact point's horizontal velocity by an impulse through J."""
        D, J, J_pc = terms[self._D], terms[self._J], terms[self._J_pc]
        Dinv_JT = np.linalg.solve(D, J.T)
        impulse = np.linalg.solve(J_pc @ Dinv_JT, -(J_pc @ self.v))
        self.v = self.v + Dinv_JT @ impulse
        self.contact.sticking = True
        self.contact.anchor_x = float(self.model.contact_point(self.q)[0])

    def step(self, tau: np.ndarray) -> np.ndarray:
        """Advance one control period under torques ``tau``; return the contact force.

        The returned force [F_x, F_y] (N, on the robot) is that of the last
        internal step, as a force sensor sampled at the tick would give it.
        """
        tau = np.asarray(tau, dtype=float)
        if not np.all(np.isfinite(tau)):
            raise BipedSlideError(f"torque must be finite, got {tau.tolist()}")
        terms = None  # model terms at the current (q, v), evaluated once per state
        for _ in range(self.substeps):
            if terms is None:
                terms = self._f(self.q, self.v)
            qdd, F = self._accelerations(tau, terms)
            if F[1] < 0.0:
                self.contact.lifted = True
            self.v = self.v + self.h * qdd
            self.q = self.q + self.h * self.v
            self.force = F
            terms = None
            if not self.contact.sticking:
                terms = self._f(self.q, self.v)
                s = float(terms[self._J_pc][0] @ self.v)
                if s * self.contact.direction <= 0.0:
                    self._stick(terms)
                    terms = None
        self.t += self.dt
        return self.force.copy()

    def fall_reason(self) -> str | None:
        """Why the robot has fallen, or None: torso beyond 90 degrees, a link on the ground, foot lifted."""
        theta = self.q[N_BASE]
        if abs(theta) > math.pi / 2:
            return "torso beyond 90 degrees"
        if self.contact.lifted:
            return "foot left the ground"
        m = self.model
        pin.forwardKinematics(m.model, m.data, self.q)
        for jid in range(N_BASE + 1, m.model.njoints):
            if m.data.oMi[jid].translation[2] < 0.0:
                return f"joint {m.model.names[jid]} below the ground"
        return None
