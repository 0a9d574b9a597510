"""CasADi mirror of the Pinocchio model (symbolic kinematics and dynamics).

Pinocchio's PyPI wheel has no ``pinocchio.casadi``, so the symbolic terms the
convergence equations and the code generator need are rebuilt here in CasADi
from the model *that Pinocchio parsed*: joint placements, axes and the body
inertias (fixed links already merged by Pinocchio).  Any planar URDF that
:class:`~biped_slide.model.BipedModel` accepts works without code changes.

The dynamics are derived by the Lagrangian route, independently of
Pinocchio's recursive algorithms:

* D(q) = sum_i m_i Jv_i^T Jv_i + Jw_i^T (R_i I_i R_i^T) Jw_i,
* G(q) = dV/dq with V = -sum_i m_i g . c_i,
* C(q, qd) qd = Ddot qd - 1/2 d(qd^T D qd)/dq (Christoffel form).

The tests prove the mirror equal to Pinocchio's numbers to 1e-10.
"""

from __future__ import annotations

from dataclasses import dataclass

import casadi as ca
import numpy as np

from biped_slide.conventions import NORMAL, PLANE
from biped_slide.model import N_BASE, BipedModel
from biped_slide.terms import MODEL_FUNCTION, MODEL_TERM_NAMES


def _skew(w: ca.SX) -> ca.SX:
    return ca.vertcat(
        ca.horzcat(0, -w[2], w[1]),
        ca.horzcat(w[2], 0, -w[0]),
        ca.horzcat(-w[1], w[0], 0),
    )


def _axis_rotation(axis: np.ndarray, angle: ca.SX) -> ca.SX:
    """Rodrigues' formula, R = I + sin(a) [k]x + (1 - cos(a)) [k]x^2."""
    K = ca.SX(_skew_np(axis))
    return ca.SX.eye(3) + ca.sin(angle) * K + (1 - ca.cos(angle)) * (K @ K)


def _skew_np(w: np.ndarray) -> np.ndarray:
    return np.array([[0.0, -w[2], w[1]], [w[2], 0.0, -w[0]], [-w[1], w[0], 0.0]])


@dataclass
class BodyTerms:
    """Symbolic world-frame quantities of one body (functions of q, qd)."""

    rotation: ca.SX
    origin: ca.SX
    com: ca.SX
    omega: ca.SX
    mass: float
    inertia_world: ca.SX


class SymbolicModel:
    """Symbolic kinematics and dynamics of a :class:`BipedModel`.

    Parameters
    ----------
    model : BipedModel
        The parsed robot; its joint table is the only input.

    Attributes
    ----------
    q, v : casadi.SX
        Configuration and velocity symbols (nq x 1).
    bodies : list[BodyTerms]
        Per-joint body terms, in Pinocchio joint order.
    mass : float
        Total mass m, kg.
    g : float
        Gravity magnitude, m/s^2.
    """

    def __init__(self, model: BipedModel) -> None:
        self.biped = model
        nq = model.nq
        self.nq = nq
        self.n_posture = model.n_posture
        self.q = ca.SX.sym("q", nq)
        self.v = ca.SX.sym("v", nq)
        self.mass = model.total_mass
        self.g = model.gravity
        gravity_vec = np.asarray(model.model.gravity.linear, dtype=float)

        rotations: list[ca.SX] = [ca.SX.eye(3)]
        origins: list[ca.SX] = [ca.SX.zeros(3)]
        omegas: list[ca.SX] = [ca.SX.zeros(3)]
        self.bodies: list[BodyTerms] = []
        for k, joint in enumerate(model.joints):
            qk = self.q[k]
            R_parent, p_parent = rotations[joint.parent], origins[joint.parent]
            R_place = R_parent @ ca.SX(joint.placement_rotation)
            p_place = p_parent + R_parent @ ca.SX(joint.placement_translation)
            world_axis = R_place @ ca.SX(joint.axis)
            if joint.kind == "revolute":
                R = R_place @ _axis_rotation(joint.axis, qk)
                p = p_place
                omega = omegas[joint.parent] + world_axis * self.v[k]
            else:
                R = R_place
                p = p_place + world_axis * qk
                omega = omegas[joint.parent]
            rotations.append(R)
            origins.append(p)
            omegas.append(omega)
            self.bodies.append(
                BodyTerms(
                    rotation=R,
                    origin=p,
                    com=p + R @ ca.SX(joint.lever),
                    omega=omega,
                    mass=joint.mass,
                    inertia_world=R @ ca.SX(joint.inertia) @ R.T,
                )
            )
        self._rotations = rotations
        self._origins = origins
        self._omegas = omegas

        q, v = self.q, self.v
        # Whole-body CoM and its velocity.
        com = sum((b.mass * b.com for b in self.bodies), ca.SX.zeros(3)) / self.mass
        self.com_world = com
        self.vcom_world = ca.jtimes(com, q, v)

        # Mass matrix, gravity and Coriolis (Lagrangian derivation).
        D = ca.SX.zeros(nq, nq)
        V = 0
        L = ca.SX.zeros(3)
        for b in self.bodies:
            Jv = ca.jacobian(b.com, q)
            Jw = ca.jacobian(b.omega, v)
            D += b.mass * (Jv.T @ Jv) + Jw.T @ b.inertia_world @ Jw
            V -= b.mass * ca.dot(ca.SX(gravity_vec), b.com)
            vel = Jv @ v
            L += b.inertia_world @ b.omega + b.mass * ca.cross(b.com - com, vel - self.vcom_world)
        self.D = D
        self.G = ca.gradient(V, q)
        Dv = D @ v
        self.Cv = ca.jtimes(Dv, q, v) - 0.5 * ca.gradient(ca.dot(v, Dv), q)
        self.L_world = L
        #: Centroidal angular momentum L_c, counter-clockwise positive (Eq. 6).
        self.Lc = ca.dot(ca.SX(NORMAL), L)

        # Foot: sphere centre, geometric contact point and material point.
        fj = model.foot_joint
        R_f, p_f = rotations[fj], origins[fj]
        foot_centre = p_f + R_f @ ca.SX(model.foot_placement_translation)
        rho = ca.SX(-model.foot_radius * np.array([0.0, 0.0, 1.0]))
        P = ca.SX(PLANE)
        self.contact_point = P @ (foot_centre + rho)
        self.J_contact_point = ca.jacobian(self.contact_point, q)
        self.contact_point_drift = ca.jtimes(self.J_contact_point @ v, q, v)
        omega_f = omegas[fj]
        v_material = ca.jtimes(foot_centre, q, v) + ca.cross(omega_f, rho)
        self.J_contact = ca.jacobian(P @ v_material, v)
        # d/dt of a body-fixed offset adds omega x (omega x rho).
        self.contact_drift = ca.jtimes(self.J_contact @ v, q, v) + P @ ca.cross(omega_f, ca.cross(omega_f, rho))

        self.com = P @ com
        self.com_relative = self.com - self.contact_point
        J_rel_full = ca.jacobian(self.com_relative, q)
        self.J_com_relative = J_rel_full[:, N_BASE:]
        self.com_relative_drift = ca.jtimes(J_rel_full @ v, q, v)

    # --------------------------------------------------------------- helpers
    def function(self, name: str, outputs: dict[str, ca.SX]) -> ca.Function:
        """A ``casadi.Function`` of (q, v) with named, dense outputs."""
        return ca.Function(
            name,
            [self.q, self.v],
            [ca.densify(o) for o in outputs.values()],
            ["q", "v"],
            list(outputs),
        )

    def model_terms_function(self) -> ca.Function:
        """(q, v) -> every :class:`~biped_slide.terms.ModelTerms` field, by name (``model_terms``)."""
        expressions = {
            "D": self.D,
            "Cv": self.Cv,
            "G": self.G,
            "J": self.J_contact,
            "Jdot_v": self.contact_drift,
            "p_c": self.contact_point,
            "J_pc": self.J_contact_point,
            "drift_pc": self.contact_point_drift,
            "com_rel": self.com_relative,
            "J_com_rel": self.J_com_relative,
            "com_rel_drift": self.com_relative_drift,
            "Lc": self.Lc,
        }
        if tuple(expressions) != MODEL_TERM_NAMES:  # pragma: no cover - a programming error, caught by the tests
            raise RuntimeError(f"the mirror's terms {list(expressions)} are not ModelTerms' {list(MODEL_TERM_NAMES)}")
        return self.function(MODEL_FUNCTION, expressions)

    def posture_substitution(self, qp: ca.SX, dqp: ca.SX) -> tuple[ca.SX, ca.SX]:
        """Full (q, v) with zero base position and velocity, posture from (qp, dqp)."""
        zeros = ca.SX.zeros(N_BASE)
        return ca.vertcat(zeros, qp), ca.vertcat(zeros, dqp)

    def in_posture(self, expr: ca.SX, qp: ca.SX, dqp: ca.SX) -> ca.SX:
        """Express a (q, v) expression that is base-invariant in (qp, dqp).

        Valid for quantities that do not depend on the base coordinates
        (relative CoM, L_c, their Jacobians); the base is set to zero.
        """
        q_full, v_full = self.posture_substitution(qp, dqp)
        return ca.substitute(expr, ca.vertcat(self.q, self.v), ca.vertcat(q_full, v_full))
