"""The QP assembly as generated C functions, traced from the constraint objects.

A :class:`~biped_slide.controller.formulation.Formulation` stacks its
constraints by calling each one's ``fill`` on NumPy views: the general path,
which any new constraint class joins by being added to the list.  Each
``fill`` is plain arithmetic on the arrays of a
:class:`~biped_slide.controller.formulation.QPContext`, so the same code run
on *object* arrays of CasADi expressions writes the stacks symbolically.
:func:`qp_function` does that: it evaluates the model terms and the mode's
convergence equation symbolically from (q, v), fills a QPContext with those
expressions, lets the constraint objects write A, b, C, l, u (and the
eliminated form's force map S, s0), and returns them as one
``casadi.Function`` of

* ``q``, ``v``: configuration and velocity (nq each),
* ``p``: the per-tick scalars named by :func:`qp_parameter_names` (written
  by name through :class:`ParameterSlots`): mu, the task accelerations, the
  normal-force proportions and the equation's own parameters.

:func:`controller_functions` gives everything the controller calls each
tick: the term functions of :func:`biped_slide.codegen.term_functions` and
one ``qp_<mode>`` per mode (the paper's eliminated form, Eq. 47 with Eqs.
29-35 and 48-51, plus any extra constraints); :func:`load_controller_library`
compiles them into one library of the build cache.  At run time the
controller then assembles its QP with one foreign call instead of a few
dozen small NumPy operations; the matrices equal the general path's up to
rounding (tested).
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

import casadi as ca
import numpy as np

from biped_slide.build import sha256
from biped_slide.codegen import TermLibrary, load_functions, term_functions
from biped_slide.config import ControllerConfig, load_config
from biped_slide.controller.formulation import Formulation, QPContext, rolling_contact
from biped_slide.controller.modes import Mode, mode_constraints, mode_formulations, mode_role, standing_contact
from biped_slide.convergence import ConvergenceEquation
from biped_slide.equations import ModeEquations, resolve_mode_equations
from biped_slide.errors import CodegenError
from biped_slide.model import N_BASE, BipedModel
from biped_slide.symbolic import SymbolicModel
from biped_slide.terms import MODEL_FUNCTION, EquationTerms, ModelTerms, term_shape


def qp_parameter_names(n_posture_task: int, equation: ConvergenceEquation) -> tuple[str, ...]:
    """The entries of a compiled QP function's input ``p``, in order.

    ``mu`` (the equation's friction parameter, and the friction cone's),
    ``U_task_ref`` (Udd_ref, or Ud_ref for an equation of order 1),
    ``posture_ddot_ref[k]`` for each posture joint,
    ``alpha_min``, ``alpha_max``, then ``equation.<name>`` for each of the
    equation's other parameters.
    """
    posture = tuple(f"posture_ddot_ref[{k}]" for k in range(n_posture_task))
    own = tuple(f"equation.{name}" for name in equation.parameters if name != equation.friction_parameter)
    return ("mu", "U_task_ref", *posture, "alpha_min", "alpha_max", *own)


def qp_function_name(mode: str) -> str:
    """Name of the compiled QP function of a mode (``qp_sliding`` ...)."""
    return f"qp_{mode}"


class ParameterSlots:
    """The entries of a compiled QP function's input ``p``, written by name (``slots["mu"] = 0.15``)."""

    __slots__ = ("_buffer", "_index")

    def __init__(self, buffer: np.ndarray, names: Sequence[str]) -> None:
        if buffer.shape != (len(names),):
            raise CodegenError(f"QP parameter buffer has shape {buffer.shape}, expected ({len(names)},) for {names}")
        self._buffer = buffer
        self._index = {name: k for k, name in enumerate(names)}

    def __setitem__(self, name: str, value: float) -> None:
        self._buffer[self._index[name]] = value

    def __getitem__(self, name: str) -> float:
        return float(self._buffer[self._index[name]])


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


def _named_outputs(fn: ca.Function, outputs: Sequence[ca.SX]) -> dict[str, ca.SX]:
    return dict(zip([fn.name_out(i) for i in range(fn.n_out())], outputs, strict=True))


def _symbolic_record(cls: type, outputs: dict[str, ca.SX], nq: int, n_posture: int):
    """A terms record whose fields are object arrays (or a scalar) of wrapped expressions, in the record's shapes."""
    values = {}
    for name, sx in outputs.items():
        shape = term_shape(cls, name, nq, n_posture)
        objects = _as_objects(sx)
        values[name] = objects[0, 0] if shape == () else objects.reshape(shape, order="F")
    return cls(**values)


def qp_function(
    name: str,
    model_terms: ca.Function,
    equation: ConvergenceEquation,
    formulation: Formulation,
    actuation: np.ndarray,
    mass: float,
    gravity: float,
    standing: bool,
) -> ca.Function:
    """The QP stacks of ``formulation`` as a ``casadi.Function`` (q, v, p) -> A, b, C, l, u, S, s0.

    Parameters
    ----------
    name : str
        Function name.
    model_terms : casadi.Function
        The model terms (``SymbolicModel.model_terms_function()``), read by name.
    equation : ConvergenceEquation
        The mode's equation (J_U and Jdot_U qd_p of the task row); its
        parameters are taken from ``p`` by name (:func:`qp_parameter_names`).
    formulation : Formulation
        The rows, stacked as the controller stacks them; each constraint's
        ``fill`` must be plain arithmetic on the context's arrays.
    actuation : numpy.ndarray
        The actuation matrix B.
    mass, gravity : float
        Total mass and gravity (constants of the function).
    standing : bool
        Which force map S, s0 (F = S qdd + s0) to output: the fixed foot's or the sliding one's (standing, the
        rolling foot's when the rows hold it rolling, ``controller.contact.rolling``).

    Raises
    ------
    CodegenError
        If a constraint cannot be traced.
    """
    layout = formulation.layout
    nq = layout.nq
    q = ca.SX.sym("q", nq)
    v = ca.SX.sym("v", nq)
    posture_task = next((c for c in formulation.constraints if c.name == "posture_task"), None)
    n_posture = len(posture_task.joints) if posture_task is not None else 0
    names = qp_parameter_names(n_posture, equation)
    p = ca.SX.sym("p", len(names))
    par = {key: _Expr(p[k]) for k, key in enumerate(names)}
    terms = _named_outputs(model_terms, model_terms(q, v))
    eq_fn = equation.function()
    eq_args = [(par["mu"] if key == equation.friction_parameter else par[f"equation.{key}"]).sx
               for key in equation.parameters]  # fmt: skip
    eq_out = _named_outputs(eq_fn, eq_fn(q[N_BASE:], v[N_BASE:], *eq_args))
    ctx = QPContext(
        D=_as_objects(terms["D"]),
        h=_as_objects(terms["Cv"] + terms["G"])[:, 0],
        B=np.array(actuation, dtype=float),
        J=_as_objects(terms["J"]),
        J_pc=_as_objects(terms["J_pc"]),
        drift_pc=_as_objects(terms["drift_pc"])[:, 0],
        Jdot_v=_as_objects(terms["Jdot_v"])[:, 0],
        J_rel=_as_objects(terms["J_com_rel"]),
        drift_rel=_as_objects(terms["com_rel_drift"])[:, 0],
        J_U=_as_objects(eq_out["task_row"])[0],
        Jdot_U_dqp=_Expr(eq_out["task_drift"][0, 0]),
        U_ddot_ref=par["U_task_ref"],
        posture_ddot_ref=np.array([par[f"posture_ddot_ref[{k}]"] for k in range(n_posture)], dtype=object),
        mu=par["mu"],
        alpha_min=par["alpha_min"],
        alpha_max=par["alpha_max"],
        mass=float(mass),
        gravity=float(gravity),
    )
    ctx.model = _symbolic_record(ModelTerms, terms, nq, nq - N_BASE)
    ctx.equation = _symbolic_record(EquationTerms, eq_out, nq, nq - N_BASE)
    ctx.q, ctx.v = _as_objects(q)[:, 0], _as_objects(v)[:, 0]
    n = layout.n
    A = np.zeros((formulation.n_eq, n), dtype=object)
    b = np.zeros(formulation.n_eq, dtype=object)
    C = np.zeros((formulation.n_in, n), dtype=object)
    lo = np.zeros(formulation.n_in, dtype=object)
    hi = np.zeros(formulation.n_in, dtype=object)
    blocks = [(c, A[rows], b[rows], b[rows]) for c, rows in formulation.eq_blocks]
    blocks += [(c, C[rows], lo[rows], hi[rows]) for c, rows in formulation.in_blocks]
    for c, rows_A, rows_lo, rows_hi in blocks:  # the order and views of Formulation.fill
        try:
            c.fill(ctx, layout, rows_A, rows_lo, rows_hi)
        except (RuntimeError, TypeError, ValueError, AttributeError, NotImplementedError, IndexError) as exc:
            error = CodegenError(
                f"cannot trace constraint {c.name!r} ({type(c).__name__}) of {name!r} symbolically: "
                f"{type(exc).__name__}: {exc}"
            )
            error.constraint = c  # which one (the controller names its origin)
            raise error from None
    S, s0 = ctx.force_map(standing, rolling_contact(formulation.constraints))
    outputs = {"A": A, "b": b, "C": C, "l": lo, "u": hi, "S": S, "s0": s0}
    if formulation.cost_blocks:  # the weighted tasks: the objective changes each tick
        cost_A = np.zeros((formulation.n_cost, n), dtype=object)
        cost_b = np.zeros(formulation.n_cost, dtype=object)
        for c, rows in formulation.cost_blocks:
            try:
                c.fill(ctx, layout, cost_A[rows], cost_b[rows], cost_b[rows])
            except (RuntimeError, TypeError, ValueError, AttributeError, NotImplementedError, IndexError) as exc:
                error = CodegenError(
                    f"cannot trace weighted task {c.name!r} ({type(c).__name__}) of {name!r} symbolically: "
                    f"{type(exc).__name__}: {exc}"
                )
                error.constraint = c
                raise error from None
        outputs["H"], outputs["g"] = formulation.objective(cost_A, cost_b)
    return ca.Function(name, [q, v, p], [_to_sx(x) for x in outputs.values()], ["q", "v", "p"], list(outputs))


def qp_functions(
    model: BipedModel,
    equations: ModeEquations,
    formulations: dict[Mode, Formulation],
    model_terms: ca.Function | None = None,
) -> list[ca.Function]:
    """One ``qp_<mode>`` per formulation, each with the equation its mode runs (``sliding.equation`` ...)."""
    if model_terms is None:
        model_terms = SymbolicModel(model).model_terms_function()
    out = []
    for mode, formulation in formulations.items():
        out.append(
            qp_function(
                qp_function_name(mode.value),
                model_terms,
                equations.role(mode_role(mode)),
                formulation,
                model.actuation_matrix(),
                model.total_mass,
                model.gravity,
                standing_contact(mode),
            )
        )
    return out


def controller_functions(
    model: BipedModel,
    config: ControllerConfig | None = None,
    equations: ModeEquations | None = None,
) -> list[ca.Function]:
    """Every function the controller calls each tick: the model and equation terms, and ``qp_<mode>``.

    Parameters
    ----------
    model : BipedModel
        The robot.
    config : ControllerConfig, optional
        Which equation each mode runs, its extra constraints and the QP's
        rows (default: the shipped parameters).
    equations : ModeEquations, optional
        The equations, if resolved already (default: those ``config`` names,
        :func:`biped_slide.equations.resolve_mode_equations`).
    """
    config = config or load_config()
    if equations is None:
        equations = resolve_mode_equations(config, model)
    terms = term_functions(model, equations.unique())
    formulations = mode_formulations(model, config, extra_constraints=mode_constraints(config))
    model_fn = next(fn for fn in terms if fn.name() == MODEL_FUNCTION)
    return [*terms, *qp_functions(model, equations, formulations, model_fn)]


def load_controller_library(
    model: BipedModel,
    functions: Sequence[ca.Function],
    cache_dir: str | Path | None = None,
    prefer_compiled: bool = True,
) -> TermLibrary:
    """``functions`` compiled into one library of the build cache (in-process CasADi without a compiler)."""
    return load_functions(
        functions,
        cache_dir=cache_dir,
        prefer_compiled=prefer_compiled,
        urdf_sha256=sha256(model.urdf_path.read_bytes()),
    )
