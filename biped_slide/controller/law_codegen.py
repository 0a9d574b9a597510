"""The control law traced into CasADi functions, and the C structs of its parameters, state and record.

:mod:`biped_slide.controller.law` is written once, in Python.  This module

* lays out each of its structures (:class:`~biped_slide.controller.law.LawParams`,
  :class:`~biped_slide.controller.law.TickState`, the ground map, the
  tick's inputs, :class:`~biped_slide.controller.law.Targets`,
  :class:`~biped_slide.controller.law.QPResult`,
  :class:`~biped_slide.controller.law.Output`) as a :class:`Layout`: its
  numeric leaves in order, each with a C name and a size, walked from the
  dataclasses themselves (so a new config field is a new parameter of the C
  tick with no other edit);
* traces the law's functions with the symbolic arithmetic
  (:data:`~biped_slide.controller.ops.SYMBOLIC`) into ``casadi.Function``s
  whose inputs and outputs are those layouts as dense vectors
  (:func:`trace_law`), which :mod:`biped_slide.controller.ctick`
  generates as C with the model's terms;
* writes each layout as a C struct of doubles (:meth:`Layout.c_struct`), so that a
  pointer to the struct is the vector the generated function reads.

The generated C is keyed by its own text (the build cache hashes the
sources), so a C tick older than the Python law can never run.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from functools import lru_cache
from typing import Any

import casadi as ca
import numpy as np

from biped_slide.config import ControllerConfig
from biped_slide.controller.friction import MODE_CODES
from biped_slide.controller.law import (
    DEFAULT_STAGES,
    LawParams,
    LawStructure,
    Output,
    QPResult,
    Stages,
    Targets,
    TickInputs,
    flight_target_torque,
    forget_preview,
    initial_state,
    law_parameters,
    robot_constants,
    tick_fallback,
    tick_output,
    tick_targets,
)
from biped_slide.controller.modes import mode_role
from biped_slide.controller.ops import SYMBOLIC
from biped_slide.controller.preview import MAP_MAX, GroundMap
from biped_slide.conventions import N_BASE
from biped_slide.equations import ModeEquations
from biped_slide.errors import BipedSlideError
from biped_slide.references import load_object

#: The generated functions of the law, by role.
FUNCTION_NAMES = {
    "targets": "bs_law_targets",
    "output": "bs_law_output",
    "landing": "bs_law_landing",
    "fallback": "bs_law_fallback",
    "reset": "bs_law_reset",
    "forget_preview": "bs_law_forget_preview",
}


def law_structure(model: Any, config: ControllerConfig, equations: ModeEquations) -> LawStructure:
    """What the law of this robot and these equations fixes when it is built (:class:`LawStructure`)."""
    eqs = [equations.role(mode_role(mode)) for mode in MODE_CODES]
    return LawStructure(
        nq=model.nq,
        n_act=model.actuation_matrix().shape[1],
        posture_joints=tuple(int(j) for j in model.posture_joints),
        first_order=tuple(eq.order == 1 for eq in eqs),  # type: ignore[arg-type]
        friction_parameter=tuple(eq.friction_parameter is not None for eq in eqs),  # type: ignore[arg-type]
        paper_standing=config.standing.equation.strip() == "standing",
    )


def stages_of(config: ControllerConfig) -> Stages:
    """The law's stages: :data:`~biped_slide.controller.law.DEFAULT_STAGES` with ``controller.stages`` replacing
    some by reference.

    Raises
    ------
    BipedSlideError
        For a stage name that is not one of the law's, or a reference that is not a function.
    """
    functions = dict(DEFAULT_STAGES)
    for name, reference in config.stages.items():
        key = f"controller.stages.{name}"
        if name not in DEFAULT_STAGES:
            raise BipedSlideError(f"{key}: no such stage of the law; the stages are {sorted(DEFAULT_STAGES)}")
        fn = load_object(reference, key)
        if not callable(fn):
            raise BipedSlideError(f"{key}: {reference!r} is not a function")
        functions[name] = fn
    return Stages(functions)


# ------------------------------------------------------------------ layouts
def _is_number(x: Any) -> bool:
    return isinstance(x, (bool, int, float, np.integer, np.floating)) and not isinstance(x, str)


def _walk(obj: Any, path: tuple[str, ...]) -> Iterator[tuple[tuple[str, ...], int]]:
    """The numeric leaves of ``obj`` as (path, size): scalars size 1, flat sequences of numbers their length."""
    if _is_number(obj):
        yield path, 1
    elif dataclasses.is_dataclass(obj) and not isinstance(obj, type):
        for f in dataclasses.fields(obj):
            yield from _walk(getattr(obj, f.name), (*path, f.name))
    elif isinstance(obj, dict):
        for k in obj:
            yield from _walk(obj[k], (*path, str(k)))
    elif isinstance(obj, (tuple, list)):
        if all(_is_number(x) for x in obj):
            if obj:
                yield path, len(obj)
        else:
            for k, x in enumerate(obj):
                yield from _walk(x, (*path, str(k)))
    # anything else (a string, a reference, None) is fixed when the law is built: no leaf


def _rebuild(obj: Any, take: Callable[[int], list]) -> Any:
    """``obj`` with each numeric leaf replaced by the next values ``take(size)`` gives (the walk's order)."""
    if _is_number(obj):
        return take(1)[0]
    if dataclasses.is_dataclass(obj) and not isinstance(obj, type):
        new = object.__new__(type(obj))
        for f in dataclasses.fields(obj):
            object.__setattr__(new, f.name, _rebuild(getattr(obj, f.name), take))
        return new
    if isinstance(obj, dict):
        return {k: _rebuild(v, take) for k, v in obj.items()}
    if isinstance(obj, (tuple, list)):
        if all(_is_number(x) for x in obj):
            return type(obj)(take(len(obj))) if obj else obj
        return type(obj)(_rebuild(x, take) for x in obj)
    return obj


@dataclass(frozen=True)
class Field:
    """One leaf of a layout: its C name, its path in the structure, its first index and its size (doubles)."""

    name: str
    path: tuple[str, ...]
    offset: int
    size: int


class Layout:
    """The numeric leaves of a structure, in order: one vector of doubles, one C struct.

    Parameters
    ----------
    name : str
        The C struct's name (``bs_tick_params`` ...).
    template : object
        A structure of the layout's shape (dataclasses, dicts, tuples of numbers); strings and other
        non-numbers are not leaves.
    """

    def __init__(self, name: str, template: Any) -> None:
        self.name = name
        self.template = template
        self.fields: list[Field] = []
        offset = 0
        seen: dict[str, tuple[str, ...]] = {}
        for path, size in _walk(template, ()):
            c_name = "_".join(path)
            if c_name in seen:
                raise BipedSlideError(f"{name}: the leaves {seen[c_name]} and {path} have one C name {c_name!r}")
            seen[c_name] = path
            self.fields.append(Field(c_name, path, offset, size))
            offset += size
        #: The number of doubles.
        self.size = offset

    def values(self, obj: Any) -> np.ndarray:
        """The leaves of ``obj`` (this layout's shape) as a vector of doubles (bools 1.0 / 0.0)."""
        flat = np.empty(self.size)
        for f in self.fields:
            flat[f.offset : f.offset + f.size] = np.asarray(_at(obj, f.path), dtype=float).ravel()
        return flat

    def symbolic(self) -> tuple[ca.SX, Any]:
        """An SX vector of this layout's size and the template with its leaves as the vector's elements."""
        x = ca.SX.sym(self.name, self.size)
        k = 0

        def take(n: int) -> list:
            nonlocal k
            out = [x[k + j] for j in range(n)]
            k += n
            return out

        return x, _rebuild(self.template, take)

    def vector(self, obj: Any) -> ca.SX:
        """The leaves of a symbolic ``obj`` (this layout's shape) as one SX column."""
        items: list = []
        for f in self.fields:
            value = _at(obj, f.path)
            if isinstance(value, (tuple, list)):
                items.extend(value)
            elif isinstance(value, ca.SX) and value.numel() > 1:
                items.extend(value[j] for j in range(value.numel()))
            else:
                items.append(value)
        if len(items) != self.size:
            raise BipedSlideError(f"{self.name}: {len(items)} values for a layout of {self.size}")
        return ca.vertcat(*[ca.SX(float(v)) if _is_number(v) else v for v in items])

    def c_struct(self, doc: str) -> str:
        """The C struct of this layout: one double (or array of doubles) per leaf, in order, no padding."""
        lines = [f"/* {doc} */", "typedef struct {"]
        for f in self.fields:
            suffix = f"[{f.size}]" if f.size > 1 or _is_sequence_leaf(self.template, f.path) else ""
            lines.append(f"    double {f.name}{suffix}; /* {'.'.join(f.path)} */")
        lines.append(f"}} {self.name};")
        return "\n".join(lines) + "\n"

    def is_array(self, f: Field) -> bool:
        """Whether a field is an array in C (a sequence leaf, even of one element)."""
        return _is_sequence_leaf(self.template, f.path)

    def offsets(self) -> dict[str, int]:
        """Each C field's offset in bytes."""
        return {f.name: 8 * f.offset for f in self.fields}


def _at(obj: Any, path: tuple[str, ...]) -> Any:
    """The value at ``path`` in a structure (attributes, dict keys, sequence indices)."""
    value = obj
    for part in path:
        if isinstance(value, (tuple, list)):
            value = value[int(part)]
        elif isinstance(value, dict):
            value = value[part]
        else:
            value = getattr(value, part)
    return value


def _is_sequence_leaf(template: Any, path: tuple[str, ...]) -> bool:
    return isinstance(_at(template, path), (tuple, list))


# -------------------------------------------------------------- templates
@dataclass(frozen=True)
class LawLayouts:
    """The layouts of one law: parameters, ground map, state, inputs, targets, QP result, record, flight terms."""

    params: Layout
    ground_map: Layout
    state: Layout
    inputs: Layout
    targets: Layout
    qp: Layout
    record: Layout
    flight: Layout


def law_layouts(model: Any, config: ControllerConfig, structure: LawStructure, dt: float = 1e-3) -> LawLayouts:
    """The layouts of the law of this robot and config (:class:`Layout`)."""
    nq, n_act, n_p = structure.nq, structure.n_act, structure.n_posture
    P = law_parameters(config, robot_constants(model, dt))
    S = initial_state(P, structure)
    S = dataclasses.replace(S, mu_valid=0.0, slow=0.0, U_prev_set=0.0, contact_seen=0.0, takeoff_set=0.0)
    zeros = (0.0,) * nq
    rows = (0.0,) * (nq - N_BASE)  # a row over the joint coordinates q_p
    inputs = TickInputs(0.0, (0.0, 0.0), zeros, zeros, (0.0, 0.0), (zeros, zeros), (0.0, 0.0), (rows, rows),
                        0.0)  # fmt: skip
    p0 = (0.0,) * n_p
    targets = Targets(*([0.0] * 21), posture_ref=p0, posture_dot_ref=p0, posture_ddot_ref=p0, alpha_min=0.0,
                      alpha_max=0.0)  # fmt: skip
    qp = QPResult(0.0, 0.0, 0.0, (0.0,) * n_act, 0.0, p0, 0.0, 0.0)
    record = Output(*([0.0] * 17), posture_ref=p0, posture_dot_ref=p0, posture_ddot_ref=p0, qp_ok=0.0,
                    qp_status=0.0, qp_iterations=0.0, fallback=0.0, slack_U=0.0, slack_posture=p0, fx_pred=0.0,
                    fy_pred=0.0, tau=(0.0,) * n_act, flight=0.0, force_held=0.0)  # fmt: skip
    slots = (0.0,) * MAP_MAX
    ground_map = GroundMap(0.0, slots, slots, slots)
    flight = {"D": (0.0,) * (nq * nq), "h": zeros, "task_row": rows, "task_drift": 0.0, "J_y": rows, "drift_y": 0.0,
              "y": 0.0, "v": zeros}  # fmt: skip
    return LawLayouts(
        params=Layout("bs_tick_params", P),
        ground_map=Layout("bs_ground_map", ground_map),
        state=Layout("bs_tick_state", S),
        inputs=Layout("bs_tick_inputs", inputs),
        targets=Layout("bs_tick_targets", targets),
        qp=Layout("bs_tick_qp_result", qp),
        record=Layout("bs_tick_record", record),
        flight=Layout("bs_tick_flight_terms", flight),
    )


# ------------------------------------------------------------------ tracing
@dataclass(frozen=True)
class LawFunctions:
    """The traced law: its CasADi functions by role (:data:`FUNCTION_NAMES`) and its layouts."""

    functions: dict[str, ca.Function]
    layouts: LawLayouts
    structure: LawStructure


def _symbolic_equation(P: LawParams, equations: ModeEquations, q_p: Any, dq_p: Any) -> Callable:
    """The law's equation call on symbols: each role's equation traced, the mode's picked."""
    qp_sx, dqp_sx = ca.vertcat(*q_p), ca.vertcat(*dq_p)

    def call(mode: Any, mu_equation: Any) -> tuple:
        per_role = {}
        for role in ("sliding", "standing"):
            eq = equations.role(role)
            own = P.equation_parameters.get(role, {})
            args = []
            for name in eq.parameters:
                if name == eq.friction_parameter:
                    args.append(mu_equation)
                elif name in own:
                    args.append(own[name])
                else:
                    raise BipedSlideError(f"equation {eq.name!r} needs {role}.parameters {[name]}")
            out = eq.function()(qp_sx, dqp_sx, *args)
            names = [eq.function().name_out(i) for i in range(eq.function().n_out())]
            values = dict(zip(names, out, strict=True))
            J_U = values["J_U"]
            per_role[role] = (values["E"], values["U"], tuple(J_U[k] for k in range(J_U.numel())))
        return SYMBOLIC.pick(mode, (per_role["sliding"], per_role["standing"], per_role["standing"]))

    return call


def trace_law(
    model: Any,
    config: ControllerConfig,
    equations: ModeEquations,
    stages: Stages | None = None,
    dt: float = 1e-3,
) -> LawFunctions:
    """The law of this robot, equations and stages traced into CasADi functions (see the module docstring).

    The functions read every parameter from their ``par`` input: one trace serves every parameter value.
    """
    stages = stages or stages_of(config)
    structure = law_structure(model, config, equations)
    return _trace_cached(_TraceKey(model, config, equations, stages, dt, structure))


class _TraceKey:
    """What a trace depends on: the robot's structure, the equations, the stages, the shape of the config."""

    def __init__(self, model: Any, config: ControllerConfig, equations: ModeEquations, stages: Stages, dt: float,
                 structure: LawStructure) -> None:  # fmt: skip
        self.model, self.config, self.equations, self.stages, self.dt = model, config, equations, stages, dt
        self.structure = structure
        shape = law_layouts(model, config, structure, dt)
        eq_names = tuple(equations.role(r).function().name() for r in ("sliding", "standing"))
        eq_ids = tuple(equations.role(r).function().serialize() for r in ("sliding", "standing"))  # the expressions
        self._key = (
            structure,
            tuple(model.actuation_matrix().ravel().tolist()),
            eq_names,
            eq_ids,
            stages.key,
            tuple(f.name for f in shape.params.fields),
        )

    def __hash__(self) -> int:
        return hash(self._key)

    def __eq__(self, other: object) -> bool:
        return isinstance(other, _TraceKey) and self._key == other._key


@lru_cache(maxsize=16)
def _trace_cached(key: _TraceKey) -> LawFunctions:
    model, config, equations, stages, dt = key.model, key.config, key.equations, key.stages, key.dt
    structure = key.structure
    lay = law_layouts(model, config, structure, dt)
    o = SYMBOLIC
    par, P = lay.params.symbolic()
    gmap_x, gmap = lay.ground_map.symbolic()
    st_x, S = lay.state.symbolic()
    in_x, X = lay.inputs.symbolic()
    equation = _symbolic_equation(P, equations, X.q[N_BASE:], X.v[N_BASE:])
    S1, T = tick_targets(P, S, gmap, X, structure, equation, stages, o=o)
    targets = ca.Function(FUNCTION_NAMES["targets"], [par, gmap_x, st_x, in_x],
                          [lay.state.vector(S1), lay.targets.vector(T)], ["par", "map", "state", "in"],
                          ["state_out", "targets"])  # fmt: skip

    # the landing law on the state after tick_targets and its targets
    s1_x, S1s = lay.state.symbolic()
    t_x, Ts = lay.targets.symbolic()
    fl_x, F = lay.flight.symbolic()
    nq = structure.nq
    D = ca.reshape(ca.vertcat(*F["D"]), nq, nq)
    terms = {"D": D, "h": ca.vertcat(*F["h"]), "task_row": list(F["task_row"]), "task_drift": F["task_drift"],
             "J_y": list(F["J_y"]), "drift_y": F["drift_y"], "y": F["y"]}  # fmt: skip
    tau_flight = flight_target_torque(P, S1s, Ts, terms, model.actuation_matrix(), list(F["v"]), stages, o=o)
    landing = ca.Function(FUNCTION_NAMES["landing"], [par, s1_x, t_x, fl_x], [ca.vertcat(*tau_flight)],
                          ["par", "state", "targets", "flight"], ["tau"])  # fmt: skip

    qp_x, Q = lay.qp.symbolic()
    n_act = structure.n_act
    ftau = ca.SX.sym("flight_tau", n_act)
    S2, out = tick_output(P, S1s, Ts, Q, [ftau[k] for k in range(n_act)], o=o)
    output = ca.Function(FUNCTION_NAMES["output"], [par, s1_x, t_x, qp_x, ftau],
                         [lay.state.vector(S2), lay.record.vector(out)],
                         ["par", "state", "targets", "qp", "flight_tau"], ["state_out", "record"])  # fmt: skip

    t_sym, status = ca.SX.sym("t"), ca.SX.sym("status")
    fb = tick_fallback(P, S, t_sym, status, o=o)
    fallback = ca.Function(FUNCTION_NAMES["fallback"], [par, st_x, t_sym, status], [lay.record.vector(fb)],
                           ["par", "state", "t", "status"], ["record"])  # fmt: skip

    mode, mu, has_mu = ca.SX.sym("mode"), ca.SX.sym("mu"), ca.SX.sym("has_mu")
    S0 = initial_state(P, structure, mode, ca.if_else(has_mu, mu, P.friction.mu_0), o=o)
    reset = ca.Function(FUNCTION_NAMES["reset"], [par, mode, mu, has_mu], [lay.state.vector(S0)],
                        ["par", "mode", "mu", "has_mu"], ["state"])  # fmt: skip
    forget = ca.Function(FUNCTION_NAMES["forget_preview"], [st_x], [lay.state.vector(forget_preview(S))], ["state"],
                         ["state_out"])  # fmt: skip
    functions = {"targets": targets, "output": output, "landing": landing, "fallback": fallback, "reset": reset,
                 "forget_preview": forget}  # fmt: skip
    return LawFunctions({k: _cse(fn) for k, fn in functions.items()}, lay, structure)


def _cse(fn: ca.Function) -> ca.Function:
    """``fn`` with its common subexpressions shared (CasADi's ``cse``): the same numbers, fewer operations."""
    ins = fn.sx_in()
    outs = ca.cse(fn.call(ins))
    return ca.Function(fn.name(), ins, outs, fn.name_in(), fn.name_out())
