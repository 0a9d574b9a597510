"""The QP assembly as one generated C function, traced from the constraint objects.

:class:`~biped_slide.controller.qp.WholeBodyQP` stacks its constraints by
calling each one's ``fill`` on NumPy views: the general path, which any new
constraint class joins by being added to the list.  Each ``fill`` is plain
arithmetic on the arrays of a :class:`~biped_slide.controller.qp.QPContext`,
so the same code run on *object* arrays of CasADi expressions writes the
stacks symbolically.  :func:`qp_function` does that: it evaluates the model
terms and the convergence equation symbolically from (q, v), fills a
QPContext with those expressions, lets the constraint objects write
A, b, C, l, u (and the eliminated form's force map S, s0), and returns
them as one ``casadi.Function`` of

* ``q``, ``v``: configuration and velocity (nq each),
* ``p``: the per-tick scalars of :data:`QP_PARAMETERS`.

:func:`shipped_qp_functions` builds the three the controller uses
(``qp_sliding``, ``qp_stopping``, ``qp_standing``: the paper's eliminated
form, Eq. 47 with Eqs. 29-35 and 48-51), which :mod:`biped_slide.codegen`
compiles together with the model and equation terms.  At run time the
controller then assembles its QP with one foreign call instead of a few
dozen small NumPy operations; the matrices equal the general path's up to
rounding (tested).
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

import casadi as ca
import numpy as np

from biped_slide.controller.qp import Constraint, Layout, QPContext, WholeBodyQP, paper_constraints
from biped_slide.convergence import ConvergenceEquation
from biped_slide.errors import CodegenError
from biped_slide.model import N_BASE, BipedModel

#: The per-tick scalars of a compiled QP function, in the order of its input ``p``.
QP_PARAMETERS: tuple[str, ...] = ("mu", "U_ddot_ref", "q2_ddot_ref", "alpha_min", "alpha_max")

#: Controller mode -> (equation name, standing contact) of the shipped QP functions.
SHIPPED_QPS: dict[str, tuple[str, bool]] = {
    "sliding": ("sliding", False),
    "stopping": ("standing", False),
    "standing": ("standing", True),
}


def qp_function_name(mode: str) -> str:
    """Name of the compiled QP function of a mode (``qp_sliding`` ...)."""
    return f"qp_{mode}"


class _Expr:
    """A scalar CasADi expression that NumPy treats as an opaque object.

    ``casadi.SX`` times a NumPy array tries to convert the array to a CasADi
    matrix (which fails for object arrays); wrapped, the scalar defers to
    NumPy, which then applies the operation element by element.
    """

    __slots__ = ("sx",)

    def __init__(self, sx: ca.SX) -> None:
        self.sx = sx

    @staticmethod
    def _binary(fn):
        def op(self, other):
            if isinstance(other, np.ndarray):
                return NotImplemented
            return _Expr(fn(self.sx, other.sx if isinstance(other, _Expr) else other))

        return op

    __add__ = _binary(lambda a, b: a + b)
    __radd__ = _binary(lambda a, b: b + a)
    __sub__ = _binary(lambda a, b: a - b)
    __rsub__ = _binary(lambda a, b: b - a)
    __mul__ = _binary(lambda a, b: a * b)
    __rmul__ = _binary(lambda a, b: b * a)
    __truediv__ = _binary(lambda a, b: a / b)
    __rtruediv__ = _binary(lambda a, b: b / a)

    def __neg__(self) -> _Expr:
        return _Expr(-self.sx)

    def __pos__(self) -> _Expr:
        return self


def _as_objects(x: ca.SX) -> np.ndarray:
    """A (dense) SX matrix as a 2-D object array of wrapped scalar expressions."""
    x = ca.densify(x)
    out = np.empty((x.size1(), x.size2()), dtype=object)
    for i in range(x.size1()):
        for j in range(x.size2()):
            out[i, j] = _Expr(x[i, j])
    return out


def _to_sx(arr: np.ndarray) -> ca.SX:
    """An object (or float) array, 1-D as a column, as a dense SX matrix."""
    a = np.asarray(arr, dtype=object)
    if a.ndim == 1:
        a = a.reshape(-1, 1)
    out = ca.SX.zeros(a.shape[0], a.shape[1])
    for i in range(a.shape[0]):
        for j in range(a.shape[1]):
            e = a[i, j]
            out[i, j] = e.sx if isinstance(e, _Expr) else ca.SX(float(e))
    return ca.densify(out)


def qp_function(
    name: str,
    dynamics: ca.Function,
    equation: ConvergenceEquation,
    constraints: Sequence[Constraint],
    layout: Layout,
    actuation: np.ndarray,
    mass: float,
    gravity: float,
    standing_contact: bool,
) -> ca.Function:
    """The QP stacks of ``constraints`` as a ``casadi.Function`` (q, v, p) -> A, b, C, l, u, S, s0.

    Parameters
    ----------
    name : str
        Function name.
    dynamics : casadi.Function
        The model terms (``SymbolicModel.dynamics_function()``).
    equation : ConvergenceEquation
        The mode's equation (J_U and Jdot_U qd_p of the task row); its
        parameters are taken from ``p`` by name (:data:`QP_PARAMETERS`).
    constraints : sequence of Constraint
        The rows, in the order :class:`WholeBodyQP` stacks them; each
        ``fill`` must be plain arithmetic on the context's arrays.
    layout : Layout
        Variable layout.
    actuation : numpy.ndarray
        The actuation matrix B.
    mass, gravity : float
        Total mass and gravity (constants of the function).
    standing_contact : bool
        Which force map S, s0 (F = S qdd + s0) to output.

    Raises
    ------
    CodegenError
        If a constraint cannot be traced, or an equation parameter is not one of :data:`QP_PARAMETERS`.
    """
    nq = layout.nq
    q = ca.SX.sym("q", nq)
    v = ca.SX.sym("v", nq)
    p = ca.SX.sym("p", len(QP_PARAMETERS))
    par = {key: _Expr(p[k]) for k, key in enumerate(QP_PARAMETERS)}
    terms = dict(zip([dynamics.name_out(i) for i in range(dynamics.n_out())], dynamics(q, v), strict=True))
    missing = [key for key in equation.parameters if key not in par]
    if missing:
        raise CodegenError(f"equation {equation.name!r} parameter(s) {missing} are not QP parameters {QP_PARAMETERS}")
    eq_fn = equation.function()
    eq_out = dict(
        zip(
            [eq_fn.name_out(i) for i in range(eq_fn.n_out())],
            eq_fn(q[N_BASE:], v[N_BASE:], *(par[key].sx for key in equation.parameters)),
            strict=True,
        )
    )
    ctx = QPContext(
        D=_as_objects(terms["D"]),
        h=_as_objects(terms["Cv"] + terms["G"])[:, 0],
        B=np.array(actuation, dtype=float),
        J=_as_objects(terms["J"]),
        J_pc=_as_objects(terms["J_pc"]),
        drift_pc=_as_objects(terms["drift_pc"])[:, 0],
        J_rel=_as_objects(terms["J_com_rel"]),
        drift_rel=_as_objects(terms["com_rel_drift"])[:, 0],
        J_U=_as_objects(eq_out["J_U"])[0],
        Jdot_U_dqp=_Expr(eq_out["Jdot_U_dqp"][0, 0]),
        U_ddot_ref=par["U_ddot_ref"],
        q2_ddot_ref=par["q2_ddot_ref"],
        mu=par["mu"],
        alpha_min=par["alpha_min"],
        alpha_max=par["alpha_max"],
        mass=float(mass),
        gravity=float(gravity),
        knee_index=nq - 1,
    )
    # A WholeBodyQP only for its stacking (sizes and order); the weights do not enter the stacks.
    qp = WholeBodyQP(layout, constraints, 1.0, 1.0, np.full(layout.n, -1.0), np.full(layout.n, 1.0))
    A = np.zeros((qp.n_eq, layout.n), dtype=object)
    b = np.zeros(qp.n_eq, dtype=object)
    C = np.zeros((qp.n_in, layout.n), dtype=object)
    lo = np.zeros(qp.n_in, dtype=object)
    hi = np.zeros(qp.n_in, dtype=object)
    try:
        qp.fill(ctx, A, b, C, lo, hi)
        S, s0 = ctx.force_map(standing_contact)
    except (RuntimeError, TypeError, ValueError, AttributeError, NotImplementedError) as exc:
        raise CodegenError(f"cannot trace the constraints of {name!r} symbolically: {exc}") from None
    outputs = {"A": A, "b": b, "C": C, "l": lo, "u": hi, "S": S, "s0": s0}
    return ca.Function(name, [q, v, p], [_to_sx(x) for x in outputs.values()], ["q", "v", "p"], list(outputs))


def shipped_qp_functions(
    model: BipedModel, dynamics: ca.Function, equations: Sequence[ConvergenceEquation]
) -> list[ca.Function]:
    """``qp_sliding``, ``qp_stopping``, ``qp_standing``: the controller's QPs (eliminated form).

    Empty when ``equations`` lacks the shipped ``sliding`` or ``standing``
    equation (the controller then assembles with the general path).
    """
    by_name = {eq.name: eq for eq in equations}
    if not all(eq_name in by_name for eq_name, _ in SHIPPED_QPS.values()):
        return []
    B = model.actuation_matrix()
    layout = Layout(model.nq, B.shape[1], False)
    return [
        qp_function(
            qp_function_name(mode),
            dynamics,
            by_name[eq_name],
            paper_constraints(standing, explicit_force=False),
            layout,
            B,
            model.total_mass,
            model.gravity,
            standing,
        )
        for mode, (eq_name, standing) in SHIPPED_QPS.items()
    ]


def compile_qp_functions(
    model: BipedModel, qps: dict[str, WholeBodyQP], cache_dir: str | Path | None = None
) -> dict[str, object]:
    """Trace and compile the QPs of a controller whose constraint lists are not the shipped ones.

    Parameters
    ----------
    model : BipedModel
        The robot.
    qps : dict[str, WholeBodyQP]
        The controller's QP per mode name (``sliding``, ``stopping``, ``standing``).
    cache_dir : str or Path, optional
        Build cache (default :func:`biped_slide.codegen.default_cache_dir`); the
        library goes into a folder named by its sources' hash, so it is built
        once per constraint set.

    Returns
    -------
    dict[str, CompiledFunction]
        The compiled ``qp_<mode>`` function per mode name.

    Raises
    ------
    CodegenError
        If a constraint cannot be traced or there is no C compiler.
    """
    from biped_slide import codegen  # codegen imports this module lazily too
    from biped_slide.convergence import PostureSymbols, shipped_equations
    from biped_slide.symbolic import SymbolicModel

    symbolic = SymbolicModel(model)
    equations = {eq.name: eq for eq in shipped_equations(PostureSymbols(symbolic))}
    dynamics = symbolic.dynamics_function()
    B = model.actuation_matrix()
    functions = []
    for mode, qp in qps.items():
        eq_name, standing = SHIPPED_QPS[mode]
        functions.append(
            qp_function(
                qp_function_name(mode),
                dynamics,
                equations[eq_name],
                qp.constraints,
                qp.layout,
                B,
                model.total_mass,
                model.gravity,
                standing,
            )
        )
    if codegen.find_compiler() is None:
        raise CodegenError("no C compiler found for the compiled QP assembly")
    sources = codegen.generate_sources(functions)
    digest = codegen._sha256(b"".join(sources.values()))[:16]
    directory = Path(cache_dir) if cache_dir is not None else codegen.default_cache_dir()
    lib = codegen.load_library(directory / f"qp-{digest}", functions, rebuild=True, sources=sources)
    return {mode: lib[qp_function_name(mode)] for mode in qps}
