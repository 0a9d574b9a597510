"""Dual-objective convergence equations (paper Section 2, Eqs. 1-20).

A convergence equation is a triple (E, U, P) with

    dE/dt = J_E qdd_p + Jdot_E qd_p = U(q_p) * P(q_p, qd_p, qdd_p)     (Eq. 1)

where E = J_E(q_p) qd_p is the posture stability criterion, U(q_p) the
equilibrium variable and P the instantaneous constraint.  Tracking
U -> U_ref = -epsilon E (Eq. 2) with P > 0 (Eq. 3) drives E to zero.

:class:`ConvergenceEquation` holds E, U and P as CasADi expressions of the
posture symbols (:class:`PostureSymbols`) and parameters such as mu, derives
J_E, J_U, their drift terms and the affine form of P that the QP needs, and
:meth:`ConvergenceEquation.verify` checks Eq. (1) at random states against
the model's own (Pinocchio) dynamics under the equation's contact assumption.

Two equations ship: :func:`sliding_equation` (Eqs. 10-12, mu a parameter so
that mu* of Eq. 15 can be fed in) and :func:`standing_equation` (Eqs. 18-20).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field
from enum import Enum

import casadi as ca
import numpy as np

from biped_slide.errors import BipedSlideError
from biped_slide.model import N_BASE, BipedModel
from biped_slide.symbolic import SymbolicModel
from biped_slide.terms import EQUATION_TERM_NAMES, EquationTerms, equation_function_name, term_shape

#: A NumPy twin of an equation's terms: (model, qp, dqp, parameters) -> EquationTerms, from Pinocchio's numbers.
NumericTwin = Callable[[BipedModel, np.ndarray, np.ndarray, dict[str, float]], EquationTerms]


class Contact(Enum):
    """Contact assumption under which an equation holds.

    ``SLIDING``: the contact point stays on the ground (zero vertical
    acceleration) and Coulomb friction F_x = -mu F_y acts (Eqs. 7, 13).
    ``STANDING``: the contact point is fixed (zero acceleration), the
    horizontal force is whatever keeps it there (Eq. 16).
    """

    SLIDING = "sliding"
    STANDING = "standing"


class PostureSymbols:
    """The symbols and model quantities an equation is written in.

    All are CasADi ``SX`` expressions of ``qp``, ``dqp``, ``ddqp`` (posture
    coordinates q_p = [theta, q1, q2] and their derivatives); the base is
    eliminated because every quantity here is invariant to it.

    Attributes
    ----------
    qp, dqp, ddqp : casadi.SX
        Posture coordinates and derivatives (n x 1).
    m, g : float
        Total mass (kg) and gravity (m/s^2).
    x_com, y_com : casadi.SX
        CoM relative to the contact point (Eqs. 6-20), m.
    J_x, J_y : casadi.SX
        1 x n Jacobians of x_com, y_com in q_p (Eqs. 8, 16).
    xd_com, yd_com, xdd_com, ydd_com : casadi.SX
        Their first and second time derivatives.
    L_c : casadi.SX
        Centroidal angular momentum, counter-clockwise positive (Eq. 6).
    """

    def __init__(self, symbolic: SymbolicModel) -> None:
        n = symbolic.n_posture
        self.n = n
        self.qp = ca.SX.sym("qp", n)
        self.dqp = ca.SX.sym("dqp", n)
        self.ddqp = ca.SX.sym("ddqp", n)
        self.m = symbolic.mass
        self.g = symbolic.g

        def posture(expr: ca.SX) -> ca.SX:
            return symbolic.in_posture(expr, self.qp, self.dqp)

        rel = posture(symbolic.com_relative)
        J_rel = posture(symbolic.J_com_relative)
        drift = posture(symbolic.com_relative_drift)
        self.x_com, self.y_com = rel[0], rel[1]
        self.J_x, self.J_y = J_rel[0, :], J_rel[1, :]
        self.xd_com = self.J_x @ self.dqp
        self.yd_com = self.J_y @ self.dqp
        self.xdd_com = self.J_x @ self.ddqp + drift[0]
        self.ydd_com = self.J_y @ self.ddqp + drift[1]
        self.L_c = posture(symbolic.Lc)


@dataclass
class VerificationReport:
    """Outcome of :meth:`ConvergenceEquation.verify`.

    Attributes
    ----------
    equation : str
        Name of the equation.
    n_states : int
        Number of random states checked.
    max_residual : float
        Largest relative residual |dE/dt - U P| / scale, where scale is the sum
        of the magnitudes of the terms (|J_E qdd_p| + |Jdot_E qd_p| + |U P|).
    tolerance : float
        The bound the residual is judged against.
    worst_state : dict
        q, v, tau and parameters at the worst residual.
    """

    equation: str
    n_states: int
    max_residual: float
    tolerance: float
    worst_state: dict = field(default_factory=dict)

    @property
    def passed(self) -> bool:
        """True when every residual is within the tolerance."""
        return bool(self.max_residual <= self.tolerance)

    def __str__(self) -> str:
        verdict = "passed" if self.passed else "FAILED"
        return (
            f"{self.equation}: dE/dt = U*P {verdict} at {self.n_states} random states, "
            f"max relative residual {self.max_residual:.3e} (tolerance {self.tolerance:.1e})"
        )


class ConvergenceEquation:
    """A dual-objective convergence equation (E, U, P) of Eq. (1).

    Parameters
    ----------
    name : str
        Identifier, also the prefix of generated C functions (a C identifier).
    symbols : PostureSymbols
        The symbols E, U and P are written in.
    E : casadi.SX
        Posture stability criterion, free of ``ddqp``: the paper's are
        E = J_E(qp) dqp; a term in ``qp`` alone (or E nonlinear in ``dqp``) is
        allowed, dE/dt then being dE/d(dqp) ddqp + dE/d(qp) dqp.
    U : casadi.SX
        Equilibrium variable, free of ``ddqp``.  A function of ``qp`` alone
        (the paper's) is tracked in acceleration: J_U qdd_p + Jdot_U qd_p =
        Udd_ref (Eqs. 5, 33-37).  One with a velocity term (``order`` 1, for
        example a capture point x + xd / omega) is tracked one derivative
        lower: dU/d(dqp) qdd_p + dU/d(qp) qd_p = Ud_ref, Eq. (36) alone.
    P : casadi.SX
        Instantaneous constraint, affine in ``ddqp``.
    contact : Contact
        The contact assumption under which Eq. (1) holds.
    parameters : dict[str, casadi.SX], optional
        Scalar parameter symbols (for example ``{"mu": mu}``).
    friction_parameter : str, optional
        For ``Contact.SLIDING``: the parameter that is the friction
        coefficient of F_x = -mu F_y.
    description : str
        One line for reports.
    numeric : callable, optional
        A NumPy twin of the terms, ``numeric(model, qp, dqp, params) ->
        EquationTerms``, written from Pinocchio's quantities independently
        of the CasADi derivation; the provider contract test checks every
        provider against it.  The shipped equations have one.

    Raises
    ------
    BipedSlideError
        If E, U or P do not have the structure Eq. (1) requires.
    """

    def __init__(
        self,
        name: str,
        symbols: PostureSymbols,
        E: ca.SX,
        U: ca.SX,
        P: ca.SX,
        contact: Contact,
        parameters: dict[str, ca.SX] | None = None,
        friction_parameter: str | None = None,
        description: str = "",
        numeric: NumericTwin | None = None,
    ) -> None:
        if not name.isidentifier():
            raise BipedSlideError(f"equation name must be an identifier, got {name!r}")
        self.name = name
        self.symbols = s = symbols
        self.contact = Contact(contact)
        self.parameters: dict[str, ca.SX] = dict(parameters or {})
        self.description = description
        self.numeric = numeric
        for key, sym in self.parameters.items():
            if not (isinstance(sym, ca.SX) and sym.is_symbolic() and sym.numel() == 1):
                raise BipedSlideError(f"parameter {key!r} must be a scalar casadi.SX symbol")
        if self.contact is Contact.SLIDING:
            if friction_parameter not in self.parameters:
                raise BipedSlideError(
                    f"sliding equation {name!r} needs friction_parameter naming one of "
                    f"{list(self.parameters)}, got {friction_parameter!r}"
                )
        self.friction_parameter = friction_parameter
        for label, expr in (("E", E), ("U", U), ("P", P)):
            if not isinstance(expr, ca.SX) or expr.numel() != 1:
                raise BipedSlideError(f"{label} of equation {name!r} must be a scalar casadi.SX expression")
        if ca.depends_on(U, s.ddqp):
            raise BipedSlideError(f"U of equation {name!r} must not depend on ddqp")
        if ca.depends_on(E, s.ddqp):
            raise BipedSlideError(f"E of equation {name!r} must not depend on ddqp")
        self.E, self.U, self.P = E, U, P
        #: 2: U(qp), tracked in acceleration (the paper's); 1: U(qp, dqp), tracked in velocity.
        self.order = 1 if ca.depends_on(U, s.dqp) else 2

        # Derived terms (Eqs. 1, 5, 34-35).
        self.J_E = ca.jacobian(E, s.dqp)
        if not ca.depends_on(self.J_E, s.dqp) and ca.substitute(E, s.dqp, ca.SX.zeros(s.n)).is_zero():
            self.Jdot_E_dqp = ca.jtimes(self.J_E @ s.dqp, s.qp, s.dqp)  # E = J_E(qp) dqp: d/dt(J_E) dqp
        else:
            self.Jdot_E_dqp = ca.jtimes(E, s.qp, s.dqp)  # dE/d(qp) dqp: E's change at ddqp = 0
        self.J_U = ca.jacobian(U, s.qp)
        self.Jdot_U_dqp = ca.jtimes(self.J_U @ s.dqp, s.qp, s.dqp)
        if self.order == 2:  # the equilibrium task's row and drift: Udd = J_U qdd_p + Jdot_U qd_p (Eq. 5)
            self.task_row, self.task_drift = self.J_U, self.Jdot_U_dqp
        else:  # Ud = dU/d(dqp) qdd_p + dU/d(qp) qd_p
            self.task_row, self.task_drift = ca.jacobian(U, s.dqp), ca.jtimes(U, s.qp, s.dqp)
        self.J_P = ca.jacobian(P, s.ddqp)
        if ca.depends_on(self.J_P, s.ddqp):
            raise BipedSlideError(f"P of equation {name!r} must be affine in ddqp")
        self.P0 = ca.substitute(P, s.ddqp, ca.SX.zeros(s.n))
        self.E_dot = self.J_E @ s.ddqp + self.Jdot_E_dqp

        args = [s.qp, s.dqp, *self.parameters.values()]
        names = ["qp", "dqp", *self.parameters]
        self._check = ca.Function(
            f"{name}_check", [*args, s.ddqp], [self.E_dot, self.J_E @ s.ddqp, self.Jdot_E_dqp, U, P]
        )
        outputs = self.term_outputs()
        if tuple(outputs) != EQUATION_TERM_NAMES:  # pragma: no cover - a programming error, caught by the tests
            raise RuntimeError(f"term outputs {list(outputs)} are not EquationTerms' {list(EQUATION_TERM_NAMES)}")
        self._terms = ca.Function(
            equation_function_name(name),
            args,
            [ca.densify(x) for x in outputs.values()],
            names,
            list(outputs),
        )

    # ----------------------------------------------------------------- terms
    def term_outputs(self) -> dict[str, ca.SX]:
        """The terms the controller needs each tick, by name.

        E, U, J_E (1 x n), J_U (1 x n), Jdot_U qd_p (Eq. 35), Jdot_E qd_p,
        J_P (1 x n) and P0 with P = J_P qdd_p + P0, and the equilibrium
        task's row and drift (``task_row`` qdd_p + ``task_drift`` is Udd for
        an equation of order 2, Ud for one of order 1).
        """
        return {
            "E": self.E,
            "U": self.U,
            "J_E": self.J_E,
            "J_U": self.J_U,
            "Jdot_U_dqp": self.Jdot_U_dqp,
            "Jdot_E_dqp": self.Jdot_E_dqp,
            "J_P": self.J_P,
            "P0": self.P0,
            "task_row": self.task_row,
            "task_drift": self.task_drift,
        }

    def function(self) -> ca.Function:
        """``casadi.Function`` (qp, dqp, *parameters) -> :meth:`term_outputs`."""
        return self._terms

    def evaluate(self, qp: np.ndarray, dqp: np.ndarray, **params: float) -> EquationTerms:
        """Evaluate the terms in-process (CasADi), as :class:`~biped_slide.terms.EquationTerms`.

        Scalars (E, U, the drifts, P0) come back as ``float``, the 1 x n
        Jacobians (J_E, J_U, J_P) as 1-D arrays of length n.
        """
        values = self._terms(qp, dqp, *self._param_values(params))
        out: dict[str, np.ndarray | float] = {}
        for key, value in zip(self.term_outputs(), values, strict=True):
            arr = np.array(value)
            out[key] = float(arr[0, 0]) if term_shape(EquationTerms, key, 0, self.symbols.n) == () else arr.ravel()
        return EquationTerms(**out)

    @property
    def parameter_names(self) -> tuple[str, ...]:
        """The parameters' names, in the order of the generated function's inputs after qp and dqp."""
        return tuple(self.parameters)

    def _param_values(self, params: dict[str, float]) -> list[float]:
        unknown = sorted(set(params) - set(self.parameters))
        if unknown:
            raise BipedSlideError(f"unknown parameter(s) {unknown} for equation {self.name!r}")
        missing = [k for k in self.parameters if k not in params]
        if missing:
            raise BipedSlideError(f"equation {self.name!r} needs parameter(s) {missing}")
        return [float(params[k]) for k in self.parameters]

    # ---------------------------------------------------------- verification
    def contact_dynamics(
        self, model: BipedModel, q: np.ndarray, v: np.ndarray, tau: np.ndarray, params: dict[str, float]
    ) -> tuple[np.ndarray, np.ndarray]:
        """Solve Eq. (38) under this equation's contact assumption.

        Returns (qdd, F) with F = [F_x, F_y] the contact force on the robot.
        Sliding: unknowns qdd and F_y with F = [-mu, 1] F_y and the contact
        point's vertical acceleration zero.  Standing: unknowns qdd and F with
        the contact point's acceleration zero.
        """
        nq = model.nq
        D = model.mass_matrix(q)
        h = model.coriolis_vector(q, v) + model.gravity_vector(q)
        J = model.contact_jacobian(q)
        Jp = model.contact_point_jacobian(q)
        drift = model.contact_point_drift(q, v)
        rhs_dyn = model.actuation_matrix() @ tau - h
        if self.contact is Contact.SLIDING:
            mu = float(params[self.friction_parameter])
            force_dir = np.array([-mu, 1.0])
            K = np.zeros((nq + 1, nq + 1))
            K[:nq, :nq] = D
            K[:nq, nq] = -J.T @ force_dir
            K[nq, :nq] = Jp[1]
            sol = np.linalg.solve(K, np.concatenate([rhs_dyn, [-drift[1]]]))
            return sol[:nq], force_dir * sol[nq]
        K = np.zeros((nq + 2, nq + 2))
        K[:nq, :nq] = D
        K[:nq, nq:] = -J.T
        K[nq:, :nq] = Jp
        sol = np.linalg.solve(K, np.concatenate([rhs_dyn, -drift]))
        return sol[:nq], sol[nq:]

    def verify(
        self,
        model: BipedModel,
        n_states: int = 200,
        seed: int = 0,
        tolerance: float = 1e-9,
        params: dict[str, tuple[float, float]] | None = None,
    ) -> VerificationReport:
        """Check dE/dt = U P (Eq. 1) at random states against the model's dynamics.

        At each state (q, qd) and random joint torques tau, the accelerations
        come from Pinocchio's D, C qd, G, B and J under the contact
        assumption (:meth:`contact_dynamics`); dE/dt is then the exact
        derivative of E along that motion and is compared with U * P.

        Parameters
        ----------
        model : BipedModel
            The robot; must be the one the equation's symbols were built from.
        n_states : int
            Number of random states.
        seed : int
            Seed of the random generator (the report is deterministic).
        tolerance : float
            Relative residual bound for :attr:`VerificationReport.passed`.
        params : dict[str, (low, high)], optional
            Sampling range per parameter; (-0.3, 0.5) when not given.

        Returns
        -------
        VerificationReport
        """
        if n_states < 1:
            raise BipedSlideError(f"n_states must be >= 1, got {n_states}")
        if model.n_posture != self.symbols.n:
            raise BipedSlideError(
                f"model has {model.n_posture} posture coordinates, equation {self.name!r} has {self.symbols.n}"
            )
        ranges = {k: (-0.3, 0.5) for k in self.parameters}
        for key, rng_ in (params or {}).items():
            if key not in self.parameters:
                raise BipedSlideError(f"unknown parameter {key!r} for equation {self.name!r}")
            ranges[key] = rng_
        rng = np.random.default_rng(seed)
        n_act = model.actuation_matrix().shape[1]
        worst = -1.0
        worst_state: dict = {}
        for _ in range(n_states):
            q = np.concatenate([rng.uniform(-2.0, 2.0, N_BASE), rng.uniform(-1.5, 1.5, model.n_posture)])
            v = rng.uniform(-3.0, 3.0, model.nq)
            tau = rng.uniform(-50.0, 50.0, n_act)
            values = {k: float(rng.uniform(*ranges[k])) for k in self.parameters}
            qdd, _ = self.contact_dynamics(model, q, v, tau, values)
            qp, dqp, ddqp = q[N_BASE:], v[N_BASE:], qdd[N_BASE:]
            e_dot, term_a, term_b, u, p = (float(x) for x in self._check(qp, dqp, *self._param_values(values), ddqp))
            scale = abs(term_a) + abs(term_b) + abs(u * p)
            residual = abs(e_dot - u * p) / scale if scale > 0.0 else 0.0
            if residual > worst:
                worst = residual
                worst_state = {"q": q.tolist(), "v": v.tolist(), "tau": tau.tolist(), "params": values}
        return VerificationReport(self.name, n_states, worst, tolerance, worst_state)


def _posture_state(model: BipedModel, qp: np.ndarray, dqp: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    q = np.zeros(model.nq)
    v = np.zeros(model.nq)
    q[N_BASE:], v[N_BASE:] = qp, dqp
    return q, v


def _relative_com(model: BipedModel, q: np.ndarray, v: np.ndarray) -> tuple:
    """x, y, J_x, J_y, Jdot_x qd_p, Jdot_y qd_p, L_c row (posture columns) and its drift, from Pinocchio."""
    x, y = model.com_relative(q)
    J_x, J_y = model.com_relative_jacobian(q)
    dx, dy = model.com_relative_drift(q, v)
    row = model.centroidal_momentum_jacobian(q)[N_BASE:]
    return x, y, J_x, J_y, dx, dy, row, model.centroidal_momentum_drift(q, v)


def _sliding_numeric(model: BipedModel, qp: np.ndarray, dqp: np.ndarray, params: dict[str, float]) -> EquationTerms:
    """Eqs. (10)-(12) from Pinocchio's relative CoM and centroidal momentum matrix."""
    q, v = _posture_state(model, qp, dqp)
    mu = float(params["mu"])
    x, y, J_x, J_y, dx, dy, row, drift = _relative_com(model, q, v)
    m, g = model.total_mass, model.gravity
    return EquationTerms(
        E=float(row @ dqp),
        U=-(mu * y + x),
        J_E=row,
        J_U=-(mu * J_y + J_x),
        Jdot_U_dqp=-(mu * dy + dx),
        Jdot_E_dqp=drift,
        J_P=m * J_y,
        P0=m * (dy + g),
        task_row=-(mu * J_y + J_x),
        task_drift=-(mu * dy + dx),
    )


def _standing_numeric(model: BipedModel, qp: np.ndarray, dqp: np.ndarray, params: dict[str, float]) -> EquationTerms:
    """Eqs. (18)-(20) from Pinocchio: E is the angular momentum about the contact point."""
    q, v = _posture_state(model, qp, dqp)
    x, y, J_x, J_y, dx, dy, row, drift = _relative_com(model, q, v)
    m, g = model.total_mass, model.gravity
    J_E = row + m * (x * J_y - y * J_x)
    return EquationTerms(
        E=float(J_E @ dqp),
        U=-x,
        J_E=J_E,
        J_U=-J_x,
        Jdot_U_dqp=-dx,
        Jdot_E_dqp=drift + m * (x * dy - y * dx),
        J_P=np.zeros(model.n_posture),
        P0=m * g,
        task_row=-J_x,
        task_drift=-dx,
    )


def sliding_equation(symbols: PostureSymbols) -> ConvergenceEquation:
    """The sliding equation, Eqs. (10)-(12).

    E_sl = L_c, U_sl = -(mu y_com + x_com), P_sl = m (J_y qdd_p + Jdot_y qd_p + g),
    under Coulomb sliding F_x = -mu F_y.  ``mu`` is a parameter so that the
    estimate mu* of Eq. (15) (which also absorbs the slope, Eq. 14) can be fed in.
    """
    s = symbols
    mu = ca.SX.sym("mu")
    return ConvergenceEquation(
        "sliding",
        s,
        E=s.L_c,
        U=-(mu * s.y_com + s.x_com),
        P=s.m * (s.ydd_com + s.g),
        contact=Contact.SLIDING,
        parameters={"mu": mu},
        friction_parameter="mu",
        description="Eqs. (10)-(12): E = L_c, U = -(mu y_com + x_com), P = F_y",
        numeric=_sliding_numeric,
    )


def standing_equation(symbols: PostureSymbols) -> ConvergenceEquation:
    """The standing equation, Eqs. (18)-(20).

    E_st = L_c + m (x_com yd_com - y_com xd_com) (the angular momentum about
    the contact point), U_st = -x_com, P_st = m g, with the foot fixed.
    """
    s = symbols
    return ConvergenceEquation(
        "standing",
        s,
        E=s.L_c + s.m * (s.x_com * s.yd_com - s.y_com * s.xd_com),
        U=-s.x_com,
        P=ca.SX(s.m * s.g),
        contact=Contact.STANDING,
        description="Eqs. (18)-(20): E = L_c + m(x yd - y xd), U = -x_com, P = m g",
        numeric=_standing_numeric,
    )


def shipped_equations(symbols: PostureSymbols) -> list[ConvergenceEquation]:
    """The two equations of the paper: sliding and standing."""
    return [sliding_equation(symbols), standing_equation(symbols)]
