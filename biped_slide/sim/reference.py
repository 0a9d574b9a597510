"""A model-consistent reference simulator with an exact point contact.

It integrates the model's own dynamics, Eq. (38),

    D qdd + C qd + G = B tau + J_c^T F,

with the controller's contact model (docs/conventions.md), on any
piecewise-linear terrain (:mod:`biped_slide.sim.terrain`).  The foot is a
sphere of radius r about the centre c; the ground point nearest to c gives
the normal n and tangent t, and the gap is phi = |c - ground| - r.  The
force acts on the foot's material point c - r n (J_c); the contact
conditions constrain the sphere's centre:

* **sliding**: phi stays zero (the centre follows the ground, or an arc of
  radius r around a convex kink), F = F_n (n - mu(s) sign(t . c_dot) t)
  (Coulomb, Eq. 7);
* **sticking**: c is fixed; kept while |t . F| <= mu n . F, else the foot
  slips opposite to the friction force;
* **flight**: F_n would be negative (the ground cannot pull), so F = 0
  until the sphere touches the ground again.

On flat ground, n = UP and c - r n is the contact point p_c, so this is the
model of the controller exactly.  A touchdown, or the sphere meeting a
concave kink (a new slope it moves into), is an inelastic impact: an
impulse through J_c along n - mu t (or, if that would reverse the slide, one
that stops the centre) removes the approach velocity.  A slide sticks when
t . c_dot changes sign within a step.  Torques are held over each control
period; the state is integrated with semi-implicit Euler at ``substeps``
internal steps; constraint drift is removed by Baumgarte stabilisation.

A fall: the torso beyond 90 degrees, a joint below the ground, or the foot
off the ground for longer than ``max_airborne``.

This isolates the controller from a physics engine's contact artefacts:
what the QP predicts is what happens, up to the integration step.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
import pinocchio as pin

from biped_slide.errors import BipedSlideError
from biped_slide.model import N_BASE, BipedModel
from biped_slide.providers import compiled_provider
from biped_slide.sim.terrain import Closest, Terrain
from biped_slide.terms import ModelTerms, TermProvider

#: Normal approach speed above which contact with a new face is an impact, m/s (slower
#: approaches, e.g. numerical drift, are left to the Baumgarte stabilisation).
IMPACT_SPEED = 0.05


@dataclass
class ContactState:
    """Contact phase and, while sticking, the anchor of the sphere's centre."""

    sticking: bool = False
    direction: float = 1.0
    anchor: np.ndarray | None = None
    airborne: bool = False
    lifted: bool = False


class ReferenceSimulator:
    """Point-contact simulation of the model's own dynamics on a terrain.

    Parameters
    ----------
    model : BipedModel
        The robot.
    mu : float or callable
        Friction coefficient, constant or a function of the foot's ground
        coordinate x (m).
    dt : float
        Control period, s.
    substeps : int
        Internal integration steps per control period.
    provider : TermProvider, optional
        Where the model terms come from (default: the compiled ones,
        :func:`biped_slide.providers.compiled_provider`).  A provider shared
        with the controller is fine: each use of its record ends before the
        next call.
    baumgarte : float
        Time constant of the constraint stabilisation, s.
    terrain : Terrain, optional
        Ground profile (default flat).
    max_airborne : float
        Longest flight before the run counts as a fall, s.
    """

    def __init__(
        self,
        model: BipedModel,
        mu: float | Callable[[float], float],
        dt: float = 1e-3,
        substeps: int = 10,
        provider: TermProvider | None = None,
        baumgarte: float = 0.01,
        terrain: Terrain | None = None,
        max_airborne: float = 0.3,
    ) -> None:
        if substeps < 1:
            raise BipedSlideError(f"substeps must be >= 1, got {substeps}")
        if not (math.isfinite(dt) and dt > 0):
            raise BipedSlideError(f"dt must be positive, got {dt!r}")
        if not (math.isfinite(max_airborne) and max_airborne > 0):
            raise BipedSlideError(f"max_airborne must be positive, got {max_airborne!r}")
        self.model = model
        self.mu_fn: Callable[[float], float] = mu if callable(mu) else (lambda _x, _m=float(mu): _m)
        self.dt = dt
        self.substeps = substeps
        self.h = dt / substeps
        self.terrain = terrain or Terrain.flat()
        self.max_airborne = max_airborne
        self.provider = provider if provider is not None else compiled_provider(model, ())
        self._f = self.provider.model_terms
        self.kp = 1.0 / baumgarte**2
        self.kd = 2.0 / baumgarte
        self.B = model.actuation_matrix()
        self.r = model.foot_radius
        # Angular-velocity row of the calf: J (material point c - r UP) = J_pc + [r; 0] J_w.
        q0 = np.zeros(model.nq)
        t0 = self._f(q0, q0)
        self._J_w = (t0.J[0] - t0.J_pc[0]) / self.r if self.r > 0 else np.zeros(model.nq)
        self.q = np.zeros(model.nq)
        self.v = np.zeros(model.nq)
        self.t = 0.0
        self._t0, self._ticks = 0.0, 0  # t = t0 + ticks * dt, not a running sum
        self.force = np.zeros(2)
        self.contact = ContactState()
        self.airborne_time = 0.0
        self._update_geometry()

    # ----------------------------------------------------------------- geometry
    def centre(self) -> np.ndarray:
        """Centre of the foot sphere [x, z], m."""
        return self._c.copy()

    def _update_geometry(self) -> None:
        """The sphere's centre and the nearest ground point, once per new configuration."""
        self._c = self.model.foot_centre(self.q)
        self._g = self.terrain.closest(self._c)
        self._mu = float(self.mu_fn(float(self._c[0])))

    def _ground(self) -> Closest:
        return self._g

    def _force_jacobian(self, J_pc: np.ndarray, n: np.ndarray) -> np.ndarray:
        """Jacobian of the material point c - r n (where the ground pushes)."""
        return J_pc + self.r * np.outer([n[1], -n[0]], self._J_w)

    def reset(self, q: np.ndarray, v: np.ndarray, t: float = 0.0) -> None:
        """Start at (q, v); the contact sticks if the sphere's centre is at rest."""
        self.q = self.model.check_q(q).copy()
        self.v = self.model.check_v(v).copy()
        self.t = float(t)
        self._t0, self._ticks = self.t, 0
        self._update_geometry()
        g = self._ground()
        cdot = self._f(self.q, self.v).J_pc @ self.v
        s = float(g.tangent @ cdot)
        airborne = g.distance - self.r > 1e-6
        self.contact = ContactState(
            sticking=abs(s) < 1e-9 and not airborne,
            direction=1.0 if s >= 0 else -1.0,
            anchor=self.centre().copy(),
            airborne=airborne,
        )
        self.force = np.zeros(2)
        self.airborne_time = 0.0

    def contact_point(self) -> np.ndarray:
        """Current contact point [x, y], m (lowest point of the sphere)."""
        return self.model.contact_point(self.q)

    def mu_at_foot(self) -> float:
        """Friction coefficient under the foot now."""
        return self._mu

    # ----------------------------------------------------------------- dynamics
    def _accelerations(self, tau: np.ndarray, terms: ModelTerms) -> tuple[np.ndarray, np.ndarray]:
        D, J_pc, drift_pc = terms.D, terms.J_pc, terms.drift_pc
        nq = self.model.nq
        rhs = self.B @ tau - terms.Cv - terms.G
        c = self.contact
        if c.airborne:
            return np.linalg.solve(D, rhs), np.zeros(2)
        g = self._ground()
        n, tan = g.normal, g.tangent
        cpos = self._c
        cdot = J_pc @ self.v
        J_f = self._force_jacobian(J_pc, n)
        mu = self._mu
        if c.sticking:
            K = np.zeros((nq + 2, nq + 2))
            K[:nq, :nq] = D
            K[:nq, nq:] = -J_f.T
            K[nq:, :nq] = J_pc
            target = -drift_pc - self.kd * cdot - self.kp * (cpos - c.anchor)
            sol = np.linalg.solve(K, np.concatenate([rhs, target]))
            F = sol[nq:]
            fn, ft = float(n @ F), float(tan @ F)
            if fn < 0.0:
                return self._lift_off(rhs, D)
            if abs(ft) <= mu * fn + 1e-9:
                return sol[:nq], F
            c.sticking = False
            c.direction = -1.0 if ft > 0 else 1.0
        dirn = n - mu * c.direction * tan
        curvature = (float(tan @ cdot) ** 2 / g.distance) if g.at_vertex and g.distance > 0 else 0.0
        K = np.zeros((nq + 1, nq + 1))
        K[:nq, :nq] = D
        K[:nq, nq] = -J_f.T @ dirn
        K[nq, :nq] = n @ J_pc
        gap = g.distance - self.r
        target = -(n @ drift_pc) - curvature - self.kd * float(n @ cdot) - self.kp * gap
        sol = np.linalg.solve(K, np.concatenate([rhs, [target]]))
        if sol[nq] < 0.0:
            return self._lift_off(rhs, D)
        return sol[:nq], dirn * sol[nq]

    def _lift_off(self, rhs: np.ndarray, D: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The ground would have to pull: the foot leaves it."""
        self.contact.airborne = True
        self.contact.sticking = False
        self.contact.lifted = True
        return np.linalg.solve(D, rhs), np.zeros(2)

    def _impulse(self, terms: ModelTerms, g: Closest, stop: bool) -> None:
        """Inelastic impact: remove the centre's approach velocity along n (stop=False) or all of it (stop=True)."""
        D, J_pc = terms.D, terms.J_pc
        n, tan = g.normal, g.tangent
        J_f = self._force_jacobian(J_pc, n)
        Dinv_JT = np.linalg.solve(D, J_f.T)
        A = J_pc @ Dinv_JT
        cdot = J_pc @ self.v
        c = self.contact
        mu = self._mu
        if not stop:
            s = float(tan @ cdot)
            direction = 1.0 if s >= 0 else -1.0
            dirn = n - mu * direction * tan
            p_n = -float(n @ cdot) / float(n @ A @ dirn)
            v_new = self.v + Dinv_JT @ (p_n * dirn)
            if float(tan @ (J_pc @ v_new)) * direction > 0.0:
                self.v = v_new
                c.sticking, c.direction, c.airborne = False, direction, False
                return
        P = np.linalg.solve(A, -cdot)
        self.v = self.v + Dinv_JT @ P
        c.sticking, c.airborne = True, False
        c.anchor = self.centre().copy()

    def step(self, tau: np.ndarray) -> np.ndarray:
        """Advance one control period under torques ``tau``; return the contact force.

        The returned force [F_x, F_y] (N, on the robot, world frame) is that of
        the last internal step, as a force sensor sampled at the tick would give it.
        """
        tau = np.asarray(tau, dtype=float)
        if not np.all(np.isfinite(tau)):
            raise BipedSlideError(f"torque must be finite, got {tau.tolist()}")
        terms = None  # model terms at the current (q, v), evaluated once per state
        c = self.contact
        for _ in range(self.substeps):
            if terms is None:
                terms = self._f(self.q, self.v)
            qdd, F = self._accelerations(tau, terms)
            self.v = self.v + self.h * qdd
            self.q = self.q + self.h * self.v
            self._update_geometry()
            self.force = F
            terms = self._f(self.q, self.v)
            g = self._ground()
            approach = float(g.normal @ (terms.J_pc @ self.v))
            if c.airborne:
                if g.distance - self.r <= 0.0 and approach < 0.0:
                    self._impulse(terms, g, stop=False)
                    terms = None
            elif approach < -IMPACT_SPEED:
                self._impulse(terms, g, stop=c.sticking)
                terms = None
            elif not c.sticking:
                s = float(g.tangent @ (terms.J_pc @ self.v))
                if s * c.direction <= 0.0:
                    self._impulse(terms, g, stop=True)
                    terms = None
        self._ticks += 1
        self.t = self._t0 + self._ticks * self.dt
        self.airborne_time = self.airborne_time + self.dt if c.airborne else 0.0
        return self.force.copy()

    def close(self) -> None:
        """Nothing to release (the protocol's :meth:`~biped_slide.sim.engine.Engine.close`)."""

    def fall_reason(self) -> str | None:
        """Why the robot has fallen, or None.

        The torso beyond 90 degrees, a joint below the ground, or the foot off
        the ground for longer than ``max_airborne``.
        """
        theta = self.q[N_BASE]
        if abs(theta) > math.pi / 2:
            return "torso beyond 90 degrees"
        if self.airborne_time > self.max_airborne + 1e-12:
            return f"foot off the ground for more than {self.max_airborne} s"
        m = self.model
        pin.forwardKinematics(m.model, m.data, self.q)
        for jid in range(N_BASE + 1, m.model.njoints):
            p = m.data.oMi[jid].translation
            if p[2] < self.terrain.height(p[0]):
                return f"joint {m.model.names[jid]} below the ground"
        return None
