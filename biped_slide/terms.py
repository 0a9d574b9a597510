"""The per-tick terms as named, typed data: one type for the model, one for an equation.

Everything the controller and the reference simulator evaluate at a state
is one of two records:

* :class:`ModelTerms`: the terms of the Euler-Lagrange equation (38) and of
  the contact and the relative centre of mass (Eqs. 6-8, 16, 39-51) at
  (q, qd);
* :class:`EquationTerms`: the terms of one convergence equation (Eqs. 1,
  5, 34-35) at (q_p, qd_p) and its parameters.

Three providers fill them (:mod:`biped_slide.providers`): Pinocchio/NumPy,
in-process CasADi and the compiled C.  Their field names are the output
names of the generated functions, so the order of the outputs is never
relied on: a provider maps each output to its field by name.

Shapes are those of the paper: a vector is 1-D, a Jacobian row of one scalar
(1 x n) is 1-D of length n, a matrix is 2-D, a scalar is a ``float``.
``nq`` is the number of coordinates, ``n_posture`` that of q_p.
"""

from __future__ import annotations

from dataclasses import dataclass, field, fields
from typing import Any, Protocol

import numpy as np


def _term(shape: tuple[str | int, ...], doc: str) -> dict[str, Any]:
    """Field metadata: the term's shape (sizes named ``nq``, ``n_posture``) and one line of documentation."""
    return {"shape": shape, "doc": doc}


@dataclass
class ModelTerms:
    """The model's terms at (q, qd), paper plane, SI units (Eq. 38 and Eqs. 6-8, 16).

    Attributes
    ----------
    D : numpy.ndarray
        Inertia matrix D(q) of Eq. (38), (nq, nq).
    Cv : numpy.ndarray
        C(q, qd) qd of Eq. (38), (nq,).
    G : numpy.ndarray
        Gravity vector G(q) of Eq. (38), (nq,).
    J : numpy.ndarray
        Jacobian of the foot's material contact point, where the force acts
        (J of Eq. 38), (2, nq).
    Jdot_v : numpy.ndarray
        Its drift Jdot qd, (2,).
    p_c : numpy.ndarray
        The geometric contact point p_c(q) = [x, y] in the world's plane, (2,).
    J_pc : numpy.ndarray
        Jacobian of the geometric contact point p_c(q), (2, nq).
    drift_pc : numpy.ndarray
        Its drift Jdot_pc qd, (2,).
    com_rel : numpy.ndarray
        [x_com, y_com], the CoM relative to the contact point (Eqs. 6-20), (2,).
    J_com_rel : numpy.ndarray
        [J_x; J_y], its Jacobian in q_p (Eqs. 8, 16), (2, n_posture).
    com_rel_drift : numpy.ndarray
        [Jdot_x qd_p, Jdot_y qd_p], (2,).
    Lc : float
        Centroidal angular momentum L_c, counter-clockwise positive (Eq. 6).
    """

    D: np.ndarray = field(metadata=_term(("nq", "nq"), "inertia matrix D(q), Eq. (38) [kg, kg m, kg m^2]"))
    Cv: np.ndarray = field(metadata=_term(("nq",), "Coriolis and centrifugal term C(q, qd) qd, Eq. (38) [N, N m]"))
    G: np.ndarray = field(metadata=_term(("nq",), "gravity vector G(q), Eq. (38) [N, N m]"))
    J: np.ndarray = field(metadata=_term((2, "nq"), "Jacobian of the material contact point (force), Eq. (38)"))
    Jdot_v: np.ndarray = field(metadata=_term((2,), "drift of the material contact point [m/s^2]"))
    p_c: np.ndarray = field(metadata=_term((2,), "geometric contact point p_c(q) in the world's plane [m]"))
    J_pc: np.ndarray = field(metadata=_term((2, "nq"), "Jacobian of the geometric contact point p_c(q)"))
    drift_pc: np.ndarray = field(metadata=_term((2,), "drift of the geometric contact point [m/s^2]"))
    com_rel: np.ndarray = field(
        metadata=_term((2,), "[x_com, y_com], CoM relative to the contact point, Eqs. (6)-(20) [m]")
    )
    J_com_rel: np.ndarray = field(metadata=_term((2, "n_posture"), "[J_x; J_y] in q_p, Eqs. (8), (16)"))
    com_rel_drift: np.ndarray = field(metadata=_term((2,), "[Jdot_x qd_p, Jdot_y qd_p] [m/s^2]"))
    Lc: float = field(metadata=_term((), "centroidal angular momentum L_c, Eq. (6) [kg m^2/s]"))


@dataclass
class EquationTerms:
    """One convergence equation's terms at (q_p, qd_p) (Eqs. 1, 5, 34-35).

    Attributes
    ----------
    E : float
        Posture stability criterion E = J_E qd_p.
    U : float
        Equilibrium variable U(q_p).
    J_E : numpy.ndarray
        dE/d qd_p, (n_posture,).
    J_U : numpy.ndarray
        dU/d q_p, (n_posture,) (Eq. 5).
    Jdot_U_dqp : float
        Jdot_U qd_p, the drift of U's acceleration (Eq. 35).
    Jdot_E_dqp : float
        Jdot_E qd_p.
    J_P : numpy.ndarray
        dP/d qdd_p, (n_posture,): P = J_P qdd_p + P0.
    P0 : float
        P at zero posture acceleration.
    task_row : numpy.ndarray
        The equilibrium task's row, (n_posture,): ``task_row @ qdd_p +
        task_drift`` is Udd for an equation of order 2 (J_U, Eq. 5), Ud for
        one of order 1 (dU/d qd_p).
    task_drift : float
        Its drift (Jdot_U qd_p for order 2, dU/d q_p qd_p for order 1).
    """

    E: float = field(metadata=_term((), "posture stability criterion E, Eq. (1)"))
    U: float = field(metadata=_term((), "equilibrium variable U, Eq. (1)"))
    J_E: np.ndarray = field(metadata=_term(("n_posture",), "dE/d qd_p"))
    J_U: np.ndarray = field(metadata=_term(("n_posture",), "dU/d q_p, Eq. (5)"))
    Jdot_U_dqp: float = field(metadata=_term((), "Jdot_U qd_p, Eq. (35)"))
    Jdot_E_dqp: float = field(metadata=_term((), "Jdot_E qd_p"))
    J_P: np.ndarray = field(metadata=_term(("n_posture",), "dP/d qdd_p (P = J_P qdd_p + P0)"))
    P0: float = field(metadata=_term((), "P at qdd_p = 0"))
    task_row: np.ndarray = field(metadata=_term(("n_posture",), "the equilibrium task's row (Udd or Ud)"))
    task_drift: float = field(metadata=_term((), "the equilibrium task's drift"))


#: Field names of :class:`ModelTerms`, the output names of the ``model_terms`` function.
MODEL_TERM_NAMES: tuple[str, ...] = tuple(f.name for f in fields(ModelTerms))
#: Field names of :class:`EquationTerms`, the output names of every ``<equation>_terms`` function.
EQUATION_TERM_NAMES: tuple[str, ...] = tuple(f.name for f in fields(EquationTerms))


def term_shape(cls: type, name: str, nq: int, n_posture: int) -> tuple[int, ...]:
    """The shape of field ``name`` of ``cls`` (:class:`ModelTerms` or :class:`EquationTerms`) for a robot."""
    sizes = {"nq": nq, "n_posture": n_posture}
    for f in fields(cls):
        if f.name == name:
            return tuple(sizes[s] if isinstance(s, str) else s for s in f.metadata["shape"])
    raise KeyError(f"{cls.__name__} has no term {name!r}")


def term_docs(cls: type) -> dict[str, str]:
    """One line per field of ``cls``: what it is, with its equation and unit."""
    return {f.name: f.metadata["doc"] for f in fields(cls)}


def equation_function_name(equation: str) -> str:
    """Name of the generated function of an equation's terms (``sliding`` -> ``sliding_terms``)."""
    return f"{equation}_terms"


#: Name of the generated function of the model's terms.
MODEL_FUNCTION = "model_terms"


class EquationEvaluator(Protocol):
    """One equation's terms from one provider: ``evaluator(qp, dqp, params) -> EquationTerms``."""

    name: str
    parameters: tuple[str, ...]

    def __call__(self, qp: np.ndarray, dqp: np.ndarray, params: dict[str, float] | None = None) -> EquationTerms:
        """The terms at (qp, dqp) with the parameters by name (``{"mu": 0.15}``)."""
        ...


class TermProvider(Protocol):
    """Fills :class:`ModelTerms` and :class:`EquationTerms` (Pinocchio/NumPy, CasADi or compiled C).

    A provider may return the same record object from every call, its
    arrays overwritten in place (the compiled provider does, to allocate
    nothing per tick): copy what must outlive the next call.
    """

    kind: str

    def model_terms(self, q: np.ndarray, v: np.ndarray) -> ModelTerms:
        """The model's terms at (q, qd)."""
        ...

    def equation(self, name: str) -> EquationEvaluator:
        """The evaluator of the equation called ``name``."""
        ...

    @property
    def equations(self) -> tuple[str, ...]:
        """Names of the equations this provider evaluates."""
        ...
