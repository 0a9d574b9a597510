"""The whole controller tick as a self-contained C library: generation, hash checks, build and the ctypes binding.

``generate_tick(out_dir, model, config)`` writes, for one robot, its
convergence equations, its constraints and its parameters:

* ``bs_tick.h``: the documented C API (create, reset, step, set_params,
  destroy), copied from ``tick.h`` beside this module; ``bs_tick.c``: the
  binding (``tick.c``): kinematics, the law, the QP assembly, the solver, the
  law again, with no control law of its own; ``bs_qp.c``: the dual
  active-set QP solver (``qp_active_set.c``); ``bs_kkt.c``: the polish and
  hot start the Python controller uses too (``kkt.c``);
* ``bs_tick_config.h`` (generated): the robot's sizes;
  ``bs_tick_layout.h`` (generated): the structs of the law's parameters,
  state, inputs, targets and record (:mod:`biped_slide.controller.law_codegen`);
  ``bs_tick_model.c`` (generated): the glue to the CasADi functions and each
  mode's QP structure; ``bs_tick_params.c`` (generated): the configured
  parameters as ``bs_tick_default_params``, the only file with their values;
  ``biped_slide_terms.c``/``.h`` (CasADi): the model terms, the equations,
  each mode's QP assembly and the law traced from its Python;
* ``main.c``: an example that replays a CSV of states, forces and times and
  writes a CSV of torques (:func:`input_columns`, :func:`output_columns`),
  with its timing; ``Makefile`` (``make`` builds it with ``cc``);
* ``manifest.json``: the sha256 of every file, the sizes, CasADi's version,
  the robot description's hash (and the library's, when compiled), checked
  by :func:`check_tick` as :func:`biped_slide.codegen.check_library` checks
  the term library.

:func:`load_tick` builds the library into the build cache
(:mod:`biped_slide.build`, keyed by the hash of the sources it compiles,
which hold no parameter's value) and :class:`CompiledTick` binds it, its
parameters given at run time; one tick per foreign call.
:class:`~biped_slide.controller.BalanceController` with ``backend="c"``
uses it.  :func:`tick_support` says why a controller cannot have a C tick
(an untraceable constraint, the explicit-force form, another QP solver).
"""

from __future__ import annotations

import ctypes
import dataclasses
import importlib.machinery
import importlib.util
import json
import math
import sys
import sysconfig
from collections.abc import Sequence
from dataclasses import dataclass
from functools import cache
from pathlib import Path

import casadi as ca
import numpy as np

from biped_slide import build
from biped_slide.codegen import LIBRARY_STEM, compile_into_manifest, generate_sources, term_functions
from biped_slide.config import ControllerConfig
from biped_slide.controller.compiled_qp import qp_function_name, qp_functions, qp_parameter_names
from biped_slide.controller.formulation import Constraint, Formulation
from biped_slide.controller.friction import MODE_CODES
from biped_slide.controller.law import law_parameters, robot_constants
from biped_slide.controller.law_codegen import LawLayouts, Layout, stages_of, trace_law
from biped_slide.controller.modes import Mode, mode_constraints, mode_formulations, mode_role
from biped_slide.controller.preview import MAP_MAX
from biped_slide.equations import ModeEquations, resolve_mode_equations
from biped_slide.errors import BipedSlideError, CodegenError
from biped_slide.files import prepare_output_dir, write_bytes_atomic
from biped_slide.model import N_BASE, BipedModel
from biped_slide.terms import MODEL_FUNCTION

HERE = Path(__file__).parent
#: The hand-written C files and their names in the output.
HAND_WRITTEN = {"bs_tick.h": "tick.h", "bs_tick.c": "tick.c", "bs_qp.c": "qp_active_set.c", "bs_kkt.c": "kkt.c",
                "main.c": "tick_main.c"}  # fmt: skip
#: The files compiled into the library (and the example, with main.c).
LIBRARY_SOURCES = ("bs_tick.c", "bs_qp.c", "bs_kkt.c", "bs_tick_model.c", f"{LIBRARY_STEM}.c")
#: The configured parameters (``bs_tick_default_params``), compiled into the example, not into the library.
PARAMS_SOURCE = "bs_tick_params.c"
#: The files the library's build does not read (its cache key leaves them out): the values, the example.
UNBUILT = (PARAMS_SOURCE, "main.c", "Makefile")
TICK_STEM = "bs_tick"
MANIFEST = "manifest.json"
MANIFEST_FORMAT = 1
EXAMPLE = "bs_tick_example"
CFLAGS: tuple[str, ...] = build.DEFAULT_CFLAGS
#: The QP statuses of the C tick by code: the C constant (``BS_QP_<name>``), the record's ``qp_status``, what it
#: means.  ``bs_tick_config.h`` is generated from this table (the enum and ``bs_qp_status_name``'s strings).
QP_STATUSES = (
    ("HOT_START", "HOT_START", "the last active set is still optimal"),
    ("SOLVED", "ACTIVE_SET_SOLVED", "the dual active-set solver, then the polish"),
    ("NON_FINITE", "non_finite_qp", "the assembled stacks are not finite"),
    ("INVALID_INPUT", "invalid_input", "q, v or t not finite (no QP)"),
    ("SINGULAR", "ACTIVE_SET_SINGULAR", "a KKT system was singular"),
    ("INFEASIBLE", "ACTIVE_SET_INFEASIBLE", "the QP is infeasible"),
    ("MAX_ITER", "ACTIVE_SET_MAX_ITER", "the solver's step limit"),
    ("INACCURATE", "ACTIVE_SET_INACCURATE", "residuals above 1e-6"),
)
#: The QP statuses of the C tick (bs_qp_status_name), by code.
QP_STATUS = tuple(name for _, name, _ in QP_STATUSES)
#: The record's ``qp_status`` code of a tick that assembled no QP (an input that is not finite).
INVALID_INPUT = QP_STATUS.index("invalid_input")
#: The modes by their C code (BS_SLIDING ...): the law's mode codes.
MODES = MODE_CODES
#: The CPython extension that calls a C tick without ctypes (``tick_python.c``).
PYTHON_SOURCE = HERE / "tick_python.c"
PYTHON_MODULE = "_bs_tick_python"


def input_columns(nq: int) -> list[str]:
    """Columns of the example's input CSV: ``t, q0..q{nq-1}, v0..v{nq-1}, fx, fy`` (one row per tick, SI units)."""
    return ["t", *(f"q{k}" for k in range(nq)), *(f"v{k}" for k in range(nq)), "fx", "fy"]


def output_columns(n_act: int) -> list[str]:
    """Columns of the example's output CSV: ``t, tau0.., mode, status, qp_status`` (codes of ``bs_tick.h``)."""
    return ["t", *(f"tau{k}" for k in range(n_act)), "mode", "status", "qp_status"]


def _c(x: float) -> str:
    """A double as C source that reads back to the same bits."""
    x = float(x)
    if math.isnan(x):
        return "NAN"
    if math.isinf(x):
        return "INFINITY" if x > 0 else "(-INFINITY)"
    return repr(x)


def _array(name: str, values, kind: str = "double") -> str:
    vals = ", ".join(_c(v) if kind == "double" else str(int(v)) for v in np.ravel(values, order="F"))
    return f"static const {kind} {name}[] = {{{vals or '0'}}};\n"


def tick_support(model: BipedModel, config: ControllerConfig, explicit_force: bool = False) -> str:
    """Why this controller cannot run as the C tick ('' when it can; a constraint that cannot be traced into the
    compiled assembly is found when the assembly is traced, :func:`tick_sources`)."""
    if explicit_force:
        return "the explicit-force form has no compiled assembly"
    if config.solver.name != "proxsuite":
        return f"the C tick solves with its own active-set solver, the twin of 'proxsuite', not {config.solver.name!r}"
    if not model.posture_joints:
        return "the robot has no posture joint"
    return ""


@dataclass(frozen=True)
class TickSources:
    """What :func:`tick_sources` generated: the files by name, the sizes, the law's layouts and its parameters."""

    files: dict[str, bytes]
    nq: int
    n_act: int
    n_posture: int
    layouts: LawLayouts
    #: The configured parameters as the vector of ``bs_tick_params`` (what ``bs_tick_params.c`` holds).
    params: np.ndarray


def _qp_layout_block(k: int, mode: Mode, f: Formulation) -> str:
    """The constant arrays of one mode's QP and its bs_qp_layout (the QP's structure, not a parameter)."""
    lay = f.layout
    own = f.problem
    key = mode.value
    arrays = _array(f"H0_{key}", f.H0) + _array(f"g0_{key}", np.zeros(lay.n))
    arrays += _array(f"lower_{key}", own.lower) + _array(f"upper_{key}", own.upper)
    return arrays + (
        f"static const bs_qp_layout QP_{key.upper()} = {{{lay.n}, {f.n_eq}, {f.n_in}, {lay.tau.start}, "
        f"{lay.blocks['delta_U'].start}, {lay.blocks['delta_q'].start}, {int(bool(f.cost_blocks))}, H0_{key}, "
        f"g0_{key}, lower_{key}, upper_{key}}};\n"
    )


def _code_tables() -> str:
    """The C enums of the modes and the QP statuses, and their names, from :data:`MODES` and :data:`QP_STATUSES`."""
    modes = ", ".join(f"BS_{m.name} = {k}" for k, m in enumerate(MODES))
    lines = [f"/* Modes (biped_slide.controller.modes.Mode, in its order; the record's and the state's mode). */\n"
             f"enum {{ {modes}, BS_N_MODES = {len(MODES)} }};\n",
             "#define BS_MODE_NAMES {" + ", ".join(f'"{m.value}"' for m in MODES) + "}\n",
             "/* QP statuses (the record's qp_status: the strings of bs_qp_status_name). */\nenum {\n"]  # fmt: skip
    lines += [f"    BS_QP_{c} = {k}, /* \"{name}\": {doc} */\n" for k, (c, name, doc) in enumerate(QP_STATUSES)]
    lines.append(f"    BS_QP_N_STATUS = {len(QP_STATUSES)}\n}};\n")
    lines.append("#define BS_QP_STATUS_NAMES {" + ", ".join(f'"{name}"' for name in QP_STATUS) + "}\n")
    lines.append(f"#define BS_MAP_MAX {MAP_MAX}  /* slope changes a ground map holds (preview.MAP_MAX) */\n")
    return "".join(lines)


def _out_index(fn: ca.Function) -> dict[str, int]:
    """A CasADi function's output positions by name."""
    return {fn.name_out(i): i for i in range(fn.n_out())}


def _parameter_field(layouts: LawLayouts, role: str, name: str) -> str:
    """The ``bs_tick_params`` field of a role's equation parameter."""
    for f in layouts.params.fields:
        if f.path == ("equation_parameters", role, name):
            return f.name
    raise BipedSlideError(f"equation parameter {role}.parameters.{name} is not in the tick's parameters")


def _equation_cases(
    equations: ModeEquations, layouts: LawLayouts, by_name: dict, qp: str, dqp: str, outputs: Sequence[str]
) -> list[str]:
    """The ``case`` of each mode calling its equation's function at (``qp``, ``dqp``) (C expressions), its friction
    parameter the variable ``mu`` and its other parameters read from ``par``, writing each of ``outputs`` (pairs
    of an output's name and a C destination)."""
    c = []
    for k, mode in enumerate(Mode):
        role = mode_role(mode)
        eq = equations.role(role)
        fn = by_name[eq.function().name()]
        pars = [("mu" if n == eq.friction_parameter else f"par->{_parameter_field(layouts, role, n)}")
                for n in eq.parameters]  # fmt: skip
        idx = _out_index(fn)
        c.append(f"    case {k}: {{ /* {mode.value}: {fn.name()} */\n")
        if pars:
            c.append(f"        const double pars[{len(pars)}] = {{{', '.join(pars)}}};\n")
        c.append(
            f"        const double *arg[{max(fn.sz_arg(), fn.n_in())}] = {{0}};\n"
            f"        double *res[{max(fn.sz_res(), fn.n_out())}] = {{0}};\n"
            f"        arg[0] = {qp};\n        arg[1] = {dqp};\n"
        )
        for i in range(len(pars)):
            c.append(f"        arg[{2 + i}] = &pars[{i}];\n")
        c.append(
            "".join(f"        res[{idx[name]}] = {dest};\n" for name, dest in outputs)
            + ("        (void)mu;\n" if eq.friction_parameter is None else "")
            + ("        (void)par;\n" if not [n for n in eq.parameters if n != eq.friction_parameter] else "")
            + f"        return {fn.name()}(arg, res, iw, w, 0);\n    }}\n"
        )
    return c


def _c_initialiser(layout: Layout, values: np.ndarray) -> str:
    """A designated initialiser of ``layout``'s struct with ``values`` (no positional initialiser)."""
    lines = []
    for f in layout.fields:
        vals = values[f.offset : f.offset + f.size]
        if not layout.is_array(f):
            lines.append(f"    .{f.name} = {_c(vals[0])},")
        else:
            lines.append(f"    .{f.name} = {{{', '.join(_c(x) for x in vals)}}},")
    return "\n".join(lines)


def law_parameter_values(model: BipedModel, config: ControllerConfig, dt: float, layouts: LawLayouts) -> np.ndarray:
    """The vector of ``bs_tick_params`` for this robot and config (the Python backend's parameters, as numbers)."""
    return layouts.params.values(law_parameters(config, robot_constants(model, dt)))


def tick_sources(
    model: BipedModel,
    config: ControllerConfig,
    equations: ModeEquations | None = None,
    dt: float = 1e-3,
    constraints: dict[Mode, list[Constraint]] | None = None,
) -> TickSources:
    """Every file of the C tick of this robot, equations and constraints, in memory.

    ``constraints`` are each mode's constraints and weighted tasks beyond the
    paper's (default the config's, :func:`~biped_slide.controller.modes.mode_constraints`;
    a controller passes its own, those given to it as objects included).  The
    parameters' values are in ``bs_tick_params.c`` only (and
    :attr:`TickSources.params`): the library's other sources hold none, so
    one build serves every value.

    Raises
    ------
    CodegenError
        If a constraint cannot be traced into the compiled assembly, or the
        controller has no C tick (:func:`tick_support`).
    """
    reason = tick_support(model, config)
    if reason:
        raise CodegenError(f"no C tick: {reason}")
    if not (math.isfinite(dt) and dt > 0.0):
        raise BipedSlideError(f"dt must be a positive number of seconds, got {dt!r}")
    if equations is None:
        equations = resolve_mode_equations(config, model)
    if constraints is None:
        constraints = mode_constraints(config)
    formulations = mode_formulations(model, config, False, constraints)
    terms = term_functions(model, equations.unique())
    model_fn = next(fn for fn in terms if fn.name() == MODEL_FUNCTION)
    qps = qp_functions(model, equations, formulations, model_fn)
    law = trace_law(model, config, equations, stages_of(config), dt)
    law_fns = list(law.functions.values())
    functions = [*terms, *qps, *law_fns]
    files = dict(generate_sources(functions))
    nq, n_act, n_posture = model.nq, model.actuation_matrix().shape[1], len(model.posture_joints)
    by_name = {fn.name(): fn for fn in functions}
    layouts = law.layouts

    # ---- bs_tick_config.h
    n_max = max(f.layout.n for f in formulations.values())
    neq_max = max(f.n_eq for f in formulations.values())
    nin_max = max(f.n_in for f in formulations.values())
    w_max = max(fn.sz_w() for fn in functions)
    iw_max = max(fn.sz_iw() for fn in functions)
    files["bs_tick_config.h"] = (
        "/* The robot's sizes for the C tick (generated by biped-slide codegen --controller; do not edit). */\n"
        "#ifndef BS_TICK_CONFIG_H\n#define BS_TICK_CONFIG_H\n"
        f"#define BS_NQ {nq}          /* generalised coordinates */\n"
        f"#define BS_NBASE {N_BASE}        /* of which the base (the foot's position) comes first */\n"
        f"#define BS_NACT {n_act}        /* actuated joints */\n"
        f"#define BS_NPOSTURE {n_posture}    /* posture joints (PD-tracked) */\n"
        f"#define BS_N_MAX {n_max}       /* QP variables, largest over the modes */\n"
        f"#define BS_NEQ_MAX {neq_max}     /* QP equality rows, largest over the modes */\n"
        f"#define BS_NIN_MAX {nin_max}     /* QP inequality rows, largest over the modes */\n"
        f"#define BS_CASADI_W {w_max}    /* work of the CasADi functions */\n"
        f"#define BS_CASADI_IW {iw_max}\n"
        f"#define BS_LAW_SZ_ARG {max(5, *(fn.sz_arg() for fn in law_fns))}  /* the law's functions' arguments */\n"
        f"#define BS_LAW_SZ_RES {max(2, *(fn.sz_res() for fn in law_fns))}\n"
        f"{_code_tables()}"
        "#endif\n"
    ).encode()

    # ---- bs_tick_layout.h: the structs of the law's layouts
    docs = {
        "params": "the parameters (biped_slide.controller.law.LawParams: the config's sections, the robot's constants)",
        "ground_map": "the ground map (biped_slide.controller.preview.GroundMap)",
        "state": "the law's state (biped_slide.controller.law.TickState)",
        "inputs": "one tick's inputs (biped_slide.controller.law.TickInputs)",
        "targets": "what the law asks of the QP (biped_slide.controller.law.Targets)",
        "qp": "the QP's solution as the law reads it (biped_slide.controller.law.QPResult)",
        "record": "the tick's record (biped_slide.controller.law.Output, TickRecord's fields)",
        "flight": "the landing law's free-flight terms",
    }
    h = ["/* The structs the law's generated functions read and write (generated by biped-slide codegen --controller\n"
         " * from the Python structures of biped_slide.controller.law; do not edit).  Each is a block of doubles, one\n"
         " * per leaf of the Python structure in its order: a pointer to it is the vector the generated function\n"
         " * takes. */\n"
         "#ifndef BS_TICK_LAYOUT_H\n#define BS_TICK_LAYOUT_H\n\n"]  # fmt: skip
    for key, doc in docs.items():
        layout = getattr(layouts, key)
        h.append(layout.c_struct(doc))
        h.append(f"#define {layout.name.upper()}_SIZE {layout.size}\n")
        h.append(f"_Static_assert(sizeof({layout.name}) == {layout.size} * sizeof(double), \"{layout.name}: one "
                 "double per leaf\");\n\n")  # fmt: skip
    h.append("#endif\n")
    files["bs_tick_layout.h"] = "".join(h).encode()

    # ---- bs_tick_params.c: the configured values
    values = law_parameter_values(model, config, dt, layouts)
    files["bs_tick_params.c"] = (
        "/* The parameters of the configuration the tick was generated for (generated by biped-slide codegen\n"
        " * --controller; do not edit): each value printed so that it reads back to the same double. */\n"
        '#include <math.h>\n\n#include "bs_tick.h"\n\n'
        f"const bs_tick_params bs_tick_default_params = {{\n{_c_initialiser(layouts.params, values)}\n}};\n"
    ).encode()

    # ---- bs_tick_model.c: the glue to the model's functions, each mode's QP
    c = [
        "/* The glue of the C tick to the model's, the equations' and the QPs' CasADi functions, and each mode's QP\n"
        " * structure.  Generated by biped-slide codegen --controller (do not edit): no parameter's value is here\n"
        " * (they come in par, bs_tick_params). */\n",
        '#include <math.h>\n#include <stddef.h>\n\n#include "bs_tick.h"\n#include "biped_slide_terms.h"\n\n',
    ]
    for k, mode in enumerate(Mode):
        c.append(_qp_layout_block(k, mode, formulations[mode]))
    c.append(
        "\nconst bs_qp_layout *bs_model_qp_layout(int mode)\n{\n"
        "    return mode == 0 ? &QP_SLIDING : mode == 1 ? &QP_STOPPING : &QP_STANDING;\n}\n\n"
    )
    mt = by_name[MODEL_FUNCTION]
    idx = _out_index(mt)
    c.append(
        "int bs_model_kinematics(const double *q, const double *v, double *p_c, double *J_pc, double *com_rel,\n"
        "                        double *J_com_rel, double *Lc, long long *iw, double *w)\n{\n"
        f"    const double *arg[{max(mt.sz_arg(), 2)}] = {{0}};\n"
        f"    double *res[{max(mt.sz_res(), mt.n_out())}] = {{0}};\n"
        "    arg[0] = q;\n    arg[1] = v;\n"
        f"    res[{idx['p_c']}] = p_c;\n    res[{idx['J_pc']}] = J_pc;\n    res[{idx['com_rel']}] = com_rel;\n"
        f"    res[{idx['J_com_rel']}] = J_com_rel;\n    res[{idx['Lc']}] = Lc;\n"
        f"    return {MODEL_FUNCTION}(arg, res, iw, w, 0);\n}}\n\n"
    )
    n_c = nq - N_BASE
    c.append(
        "int bs_model_flight(int mode, const bs_tick_params *par, const double *q, const double *v, double mu,\n"
        "                    bs_tick_flight_terms *out, long long *iw, double *w)\n"
        f"{{\n    double G[{nq}], com_rel[2], drift[2], J_rel[{2 * n_c}];\n    int i, rc;\n"
        "    {\n"
        f"        const double *arg[{max(mt.sz_arg(), 2)}] = {{0}};\n"
        f"        double *res[{max(mt.sz_res(), mt.n_out())}] = {{0}};\n"
        "        arg[0] = q;\n        arg[1] = v;\n"
        f"        res[{idx['D']}] = out->D;\n        res[{idx['Cv']}] = out->h;\n        res[{idx['G']}] = G;\n"
        f"        res[{idx['com_rel_drift']}] = drift;\n        res[{idx['com_rel']}] = com_rel;\n"
        f"        res[{idx['J_com_rel']}] = J_rel;\n"
        f"        rc = {MODEL_FUNCTION}(arg, res, iw, w, 0);\n"
        "        if (rc) return rc;\n"
        "    }\n"
        f"    for (i = 0; i < {nq}; ++i) out->h[i] += G[i], out->v[i] = v[i];\n"
        f"    for (i = 0; i < {n_c}; ++i) out->J_y[i] = J_rel[2 * i + 1];\n"
        "    out->drift_y = drift[1];\n    out->y = com_rel[1];\n"
        "    switch (mode) {\n"
    )
    c += _equation_cases(equations, layouts, by_name, f"q + {N_BASE}", f"v + {N_BASE}",
                         (("task_row", "out->task_row"), ("task_drift", "&out->task_drift")))  # fmt: skip
    c.append("    default:\n        return -1;\n    }\n}\n\n")
    c.append(
        "int bs_model_qp(int mode, const bs_tick_params *par, const double *q, const double *v, double mu,\n"
        "                double task_ref, const double *posture_ddot, double alpha_min, double alpha_max, double *A,\n"
        "                double *b, double *C, double *l, double *u, double *S, double *s0, double *H, double *g,\n"
        "                long long *iw, double *w)\n{\n    switch (mode) {\n"
    )
    for k, mode in enumerate(Mode):
        role = mode_role(mode)
        eq = equations.role(role)
        fn = by_name[qp_function_name(mode.value)]
        names = qp_parameter_names(n_posture, eq)
        slot = {n: i for i, n in enumerate(names)}
        idx = _out_index(fn)
        c.append(
            f"    case {k}: {{ /* {mode.value}: {fn.name()} */\n"
            f"        double p[{len(names)}];\n"
            f"        const double *arg[{max(fn.sz_arg(), 3)}] = {{0}};\n"
            f"        double *res[{max(fn.sz_res(), fn.n_out())}] = {{0}};\n"
            f"        p[{slot['mu']}] = mu;\n        p[{slot['U_task_ref']}] = task_ref;\n"
        )
        for j in range(n_posture):
            c.append(f"        p[{slot[f'posture_ddot_ref[{j}]']}] = posture_ddot[{j}];\n")
        c.append(f"        p[{slot['alpha_min']}] = alpha_min;\n        p[{slot['alpha_max']}] = alpha_max;\n")
        own = [name for name in names if name.startswith("equation.")]
        for name in own:
            field = _parameter_field(layouts, role, name.removeprefix("equation."))
            c.append(f"        p[{slot[name]}] = par->{field};\n")
        if not own:
            c.append("        (void)par;\n")
        c.append("        arg[0] = q;\n        arg[1] = v;\n        arg[2] = p;\n")
        for out in ("A", "b", "C", "l", "u", "S", "s0"):
            c.append(f"        res[{idx[out]}] = {out};\n")
        if "H" in idx:
            c.append(f"        res[{idx['H']}] = H;\n        res[{idx['g']}] = g;\n")
        else:
            c.append("        (void)H;\n        (void)g;\n")
        c.append(f"        return {fn.name()}(arg, res, iw, w, 0);\n    }}\n")
    c.append("    default:\n        return -1;\n    }\n}\n")
    files["bs_tick_model.c"] = "".join(c).encode()

    for name, src in HAND_WRITTEN.items():
        files[name] = (HERE / src).read_bytes()
    files["Makefile"] = _makefile().encode()
    return TickSources(files, nq, n_act, n_posture, layouts, values)


def _makefile() -> str:
    srcs = " ".join(LIBRARY_SOURCES)
    return (
        "# The C tick of biped_slide (generated by biped-slide codegen --controller).\n"
        "# make            the example bs_tick_example (main.c): ./bs_tick_example IN.csv OUT.csv [MODE MU REPEATS]\n"
        "# make library    the shared library libbs_tick.so (its parameters given at run time: bs_tick_init)\n"
        "CC ?= cc\n"
        "CFLAGS ?= -O2\n"
        f"SOURCES = {srcs}\n"
        "HEADERS = bs_tick.h bs_tick_config.h bs_tick_layout.h biped_slide_terms.h\n\n"
        f"all: {EXAMPLE}\n\n"
        f"{EXAMPLE}: main.c {PARAMS_SOURCE} $(SOURCES) $(HEADERS)\n"
        f"\t$(CC) $(CFLAGS) -o $@ main.c {PARAMS_SOURCE} $(SOURCES) -lm\n\n"
        "library: libbs_tick.so\n\n"
        "libbs_tick.so: $(SOURCES) $(HEADERS)\n"
        "\t$(CC) $(CFLAGS) -fPIC -shared -o $@ $(SOURCES) -lm\n\n"
        "clean:\n"
        f"\trm -f {EXAMPLE} libbs_tick.so\n\n"
        ".PHONY: all library clean\n"
    )


def _manifest(sources: TickSources, urdf_sha256: str) -> dict:
    return {
        "format": MANIFEST_FORMAT,
        "kind": "controller tick",
        "casadi_version": ca.__version__,
        "urdf_sha256": urdf_sha256,
        "sizes": {"nq": sources.nq, "n_act": sources.n_act, "n_posture": sources.n_posture},
        "input_columns": input_columns(sources.nq),
        "output_columns": output_columns(sources.n_act),
        "sources": {name: build.sha256(data) for name, data in sorted(sources.files.items())},
        "library": None,
        "compiler": None,
    }


def generate_tick(
    out_dir: str | Path,
    model: BipedModel,
    config: ControllerConfig,
    *,
    compile: bool = True,
    cc: str | None = None,
    cflags: tuple[str, ...] = CFLAGS,
    sources: TickSources | None = None,
    hand_written: bool = True,
) -> dict:
    """Write the C tick's files and ``manifest.json`` into ``out_dir`` (and ``libbs_tick.so`` with ``compile``).

    ``hand_written`` False writes the generated files only: the hand-written C (:data:`HAND_WRITTEN`, the binding,
    the solver, the example) stays in ``biped_slide/controller``, and the manifest names it under ``omitted``
    (the committed ``codegen/controller``: each generated file once, no copies).

    Returns the manifest.  Raises :class:`CodegenError` without a compiler
    (``compile``), for a failed build, or when the controller has no C tick.
    """
    out = prepare_output_dir(out_dir)
    sources = sources or tick_sources(model, config)
    if not hand_written and compile:
        raise CodegenError("the generated files alone do not compile: write the hand-written ones too")
    for name, data in sources.files.items():
        if hand_written or name not in HAND_WRITTEN:
            write_bytes_atomic(out / name, data)
    manifest = _manifest(sources, build.sha256(model.urdf_path.read_bytes()))
    if not hand_written:
        manifest["omitted"] = {name: f"biped_slide/controller/{HAND_WRITTEN[name]}" for name in sorted(HAND_WRITTEN)}
    if compile:
        compile_into_manifest(manifest, out, LIBRARY_SOURCES, build.shared_library_name(TICK_STEM), cc, cflags)
    write_bytes_atomic(out / MANIFEST, (json.dumps(manifest, indent=2, sort_keys=True) + "\n").encode())
    return manifest


def check_tick(
    directory: str | Path, sources: TickSources, require_library: bool = True, ignore: Sequence[str] = ()
) -> list[str]:
    """Problems that make the C tick in ``directory`` untrustworthy (empty if none): stale sources (the current
    robot, equations or parameters generate others), edited files, a missing or corrupt library.  Files named in
    ``ignore`` are not compared (the build cache's: the parameters' values, which the library does not hold)."""
    directory = Path(directory)
    path = directory / MANIFEST
    if not path.is_file():
        return [f"no {MANIFEST} in {directory}; run 'biped-slide codegen --controller --out {directory}'"]
    try:
        manifest = json.loads(path.read_text())
    except (OSError, json.JSONDecodeError) as exc:
        return [f"corrupt {path}: {exc}"]
    if manifest.get("format") != MANIFEST_FORMAT or manifest.get("kind") != "controller tick":
        return [f"{path} is not the manifest of a controller tick of format {MANIFEST_FORMAT}"]
    problems = []
    expected = {name: build.sha256(data) for name, data in sources.files.items() if name not in ignore}
    recorded = {name: d for name, d in (manifest.get("sources") or {}).items() if name not in ignore}
    if recorded != expected:
        problems.append("sources differ from what the current robot, equations and parameters generate (stale)")
    omitted = set(manifest.get("omitted") or {})  # hand-written files the folder refers to instead of holding
    if not omitted <= set(HAND_WRITTEN):
        problems.append(f"the manifest omits files that are not hand-written: {sorted(omitted - set(HAND_WRITTEN))}")
    for name, digest in recorded.items():
        if name in omitted:
            continue
        p = directory / name
        if not p.is_file() or build.sha256(p.read_bytes()) != digest:
            problems.append(f"{name} does not match its hash in the manifest")
    lib = manifest.get("library")
    if not lib:
        if require_library:
            problems.append("no compiled library recorded in the manifest")
    else:
        p = directory / lib["file"]
        if not p.is_file():
            problems.append(f"library {lib['file']} is missing")
        elif build.sha256(p.read_bytes()) != lib["sha256"]:
            problems.append(f"library {lib['file']} does not match its hash in the manifest (corrupt)")
    return problems


# ------------------------------------------------------------------ runtime
#: The kinds of a record field for the CPython extension (tick_python.c's spec), by TickRecord's annotation.
_KIND = {"float": 0, "bool": 1, "int": 2, "tuple[float, ...]": 5}


def record_spec(layout: Layout, record_type: type) -> tuple[tuple[int, int, int], ...]:
    """The extension's spec of the record: (kind, offset, size) per field of ``record_type``, in its order, from
    the record's layout (the one definition the C struct is generated from).

    Raises
    ------
    CodegenError
        When a field of ``record_type`` is not in the layout, or has a type the extension cannot build.
    """
    by_name = {f.path[0]: f for f in layout.fields}
    spec = []
    for field in dataclasses.fields(record_type):
        f = by_name.get(field.name)
        if f is None:
            raise CodegenError(f"the record's layout has no field {field.name!r}")
        annotation = field.type if isinstance(field.type, str) else getattr(field.type, "__name__", str(field.type))
        if field.name == "mode":
            kind = 3
        elif field.name == "qp_status":
            kind = 4
        elif annotation in _KIND:
            kind = _KIND[annotation]
        else:
            raise CodegenError(f"record field {field.name!r} of type {annotation!r} has no kind in the extension")
        spec.append((kind, f.offset, f.size))
    return tuple(spec)


@cache
def python_extension():
    """``tick_python.c`` built for this interpreter (once per source and ABI) and imported.

    Raises
    ------
    CodegenError
        Without a C compiler or Python's headers, or for a failed build.
    """
    include = Path(sysconfig.get_paths()["include"])
    if not (include / "Python.h").is_file():
        raise CodegenError(f"Python's headers are not installed ({include / 'Python.h'} is missing)")
    abi = (sysconfig.get_config_var("EXT_SUFFIX") or sys.implementation.cache_tag).strip(".").replace(".", "_")
    cflags = (*build.DEFAULT_CFLAGS, f"-DBS_PYTHON_ABI={abi}")
    if sys.platform == "darwin":
        cflags += ("-undefined", "dynamic_lookup")
    path = build.cached_library("bs_tick_python", PYTHON_SOURCE, cflags=cflags, include_dirs=[include], libraries=())
    loader = importlib.machinery.ExtensionFileLoader(PYTHON_MODULE, str(path))
    spec = importlib.util.spec_from_loader(PYTHON_MODULE, loader)
    try:
        module = importlib.util.module_from_spec(spec)
        loader.exec_module(module)
    except ImportError as exc:
        raise CodegenError(f"cannot import {path}: {exc}") from None
    return module


@cache
def _bind(path: str) -> ctypes.CDLL:
    lib = build.load_library(Path(path))
    vp, d = ctypes.c_void_p, ctypes.c_double
    lib.bs_tick_size.restype = ctypes.c_ulong
    lib.bs_tick_init.argtypes = [vp, vp]
    lib.bs_tick_init.restype = vp
    lib.bs_tick_reset.argtypes = [vp, ctypes.c_int, d]
    lib.bs_tick_reset.restype = ctypes.c_int
    lib.bs_tick_set_params.argtypes = [vp, vp]
    lib.bs_tick_set_params.restype = ctypes.c_int
    lib.bs_tick_step.argtypes = [vp, vp, vp, vp, d, vp, vp]
    lib.bs_tick_step.restype = ctypes.c_int
    lib.bs_tick_qp_buffers.argtypes = [vp, ctypes.c_int, vp]
    lib.bs_tick_qp_buffers.restype = ctypes.c_int
    lib.bs_tick_mode.argtypes = [vp]
    lib.bs_tick_mode.restype = ctypes.c_int
    lib.bs_tick_law_state.argtypes = [vp]
    lib.bs_tick_law_state.restype = vp
    lib.bs_tick_set_ground_map.argtypes = [vp, ctypes.c_int, vp, vp, vp]
    lib.bs_tick_set_ground_map.restype = ctypes.c_int
    return lib


class CompiledTick:
    """One C tick state (bs_tick_init on memory owned here) and its buffers.

    Parameters
    ----------
    library : Path
        The built ``libbs_tick.so``.
    layouts : LawLayouts
        The law's layouts (:func:`~biped_slide.controller.law_codegen.law_layouts`): the structs' one definition.
    params : numpy.ndarray
        The parameters, the vector of ``bs_tick_params`` (:func:`law_parameter_values`).
    nq, n_act : int
        The robot's sizes (the library's ``bs_tick_config.h``).
    """

    def __init__(self, library: Path, layouts: LawLayouts, params: np.ndarray, nq: int, n_act: int) -> None:
        self.lib = _bind(str(library))
        self.path = Path(library)
        self.layouts = layouts
        self.nq, self.n_act = nq, n_act
        self._memory = np.zeros(int(self.lib.bs_tick_size()) // 8 + 1)
        self._params = np.ascontiguousarray(params, dtype=float).copy()
        if self._params.shape != (layouts.params.size,):
            raise CodegenError(f"{self._params.size} parameters for a tick of {layouts.params.size}")
        self.state = self.lib.bs_tick_init(self._memory.ctypes.data, self._params.ctypes.data)
        if not self.state:
            raise CodegenError(f"bs_tick_init failed in {library}")
        #: One record (bs_tick_record: doubles only), and views of its fields by name.
        self.record = np.zeros(layouts.record.size)
        #: Bytes of one bs_tick_record.
        self.record_nbytes = self.record.nbytes
        #: The packed input [q, v, fx, fy, t] of bs_tick_step_packed.
        self.inputs = np.zeros(2 * nq + 3)
        self.q, self.v, self.force = self.inputs[:nq], self.inputs[nq : 2 * nq], self.inputs[2 * nq : 2 * nq + 2]
        self.tau = np.zeros(n_act)
        self._step = self.lib.bs_tick_step_packed
        self._step.argtypes = None  # called with ctypes pointers made once (the fastest foreign call)
        self._step.restype = ctypes.c_int
        vp = ctypes.c_void_p
        self._args = (vp(self.state), vp(self.inputs.ctypes.data), vp(self.tau.ctypes.data),
                      vp(self.record.ctypes.data))  # fmt: skip
        self.i_t = 2 * nq + 2
        self.shape = (nq,)
        offsets = {f.path[0]: f.offset for f in layouts.record.fields}
        #: Where (mode, qp_ok, qp_status, qp_iterations) are in a record (doubles).
        self.info_offsets = tuple(offsets[k] for k in ("mode", "qp_ok", "qp_status", "qp_iterations"))
        #: A record's qp_status when the tick assembled no QP (:data:`INVALID_INPUT`).
        self.invalid_input = INVALID_INPUT

    def set_params(self, params: np.ndarray) -> None:
        """bs_tick_set_params: new parameters (the vector of ``bs_tick_params``), the history kept."""
        values = np.ascontiguousarray(params, dtype=float)
        if values.shape != self._params.shape:
            raise CodegenError(f"{values.size} parameters for a tick of {self._params.size}")
        self._params[:] = values
        self.lib.bs_tick_set_params(self.state, self._params.ctypes.data)

    def law_state(self) -> np.ndarray:
        """A copy of the law's state (bs_tick_state, the layout's vector)."""
        ptr = ctypes.cast(self.lib.bs_tick_law_state(self.state), ctypes.POINTER(ctypes.c_double))
        return np.ctypeslib.as_array(ptr, shape=(self.layouts.state.size,)).copy()

    def python_step(self, record_type: type, mode_names: tuple[str, ...], status_names: tuple[str, ...]):
        """``step(q, v, force, t) -> (tau, record, info) or None``: a tick through :func:`python_extension`.

        It fills :attr:`inputs` and runs ``bs_tick_step_packed`` on this state as :meth:`step` does,
        and builds ``record_type(...)`` from the record struct (:func:`record_spec`); ``info`` is (mode, qp_ok,
        qp_status, qp_iterations), None for an invalid input.  It returns None, doing nothing, for inputs that are
        not float64 vectors of the right sizes and a float t.

        Raises
        ------
        CodegenError
            When the extension cannot be built (:func:`python_extension`).
        """
        fn = ctypes.cast(self._step, ctypes.c_void_p).value
        spec = record_spec(self.layouts.record, record_type)
        return python_extension().bind(
            fn, self.state, self.inputs.ctypes.data, self.tau.ctypes.data, self.record.ctypes.data, self.nq,
            self.n_act, self.layouts.record.size, spec, (*self.info_offsets, INVALID_INPUT), record_type, mode_names,
            status_names,
            self.tau, self,
        )  # fmt: skip

    @staticmethod
    def extension_records(step, buffer: np.ndarray, count: int) -> list:
        """The records of ``count`` bs_tick_record structs in ``buffer``, built as ``step`` builds one.

        ``step`` is a function of :meth:`python_step`; ``buffer`` holds the structs one after the other.
        """
        return python_extension().records(step, buffer.ctypes.data, count)

    def reset(self, mode: Mode, mu: float | None) -> None:
        """bs_tick_reset."""
        self.lib.bs_tick_reset(self.state, MODES.index(mode), math.nan if mu is None else float(mu))

    def set_ground_map(self, kinks: Sequence[tuple[float, float, float]]) -> None:
        """bs_tick_set_ground_map with the kinks (x, angle before, angle after), x ascending.

        Raises
        ------
        CodegenError
            When the C tick refuses the map (the Python twin checks it first, with a message that names the kink).
        """
        x, before, after = (np.array([k[i] for k in kinks], dtype=float) for i in range(3))
        rc = self.lib.bs_tick_set_ground_map(self.state, len(kinks), x.ctypes.data, before.ctypes.data,
                                             after.ctypes.data)  # fmt: skip
        if rc != 0:
            raise CodegenError(f"the C tick refused the ground map {list(kinks)}")

    def step(self, t: float) -> int:
        """bs_tick_step on the contents of :attr:`q`, :attr:`v`, :attr:`force` at time t; returns its code."""
        self.inputs[self.i_t] = t
        return self._step(*self._args)

    def qp_arrays(self, mode: Mode, n: int, n_eq: int, n_in: int) -> list[np.ndarray]:
        """Views of the mode's QP buffers: H, g, A, b, C, l, u, lower, upper, x, duals, stats."""
        ptrs = (ctypes.POINTER(ctypes.c_double) * 12)()
        self.lib.bs_tick_qp_buffers(self.state, MODES.index(mode), ctypes.addressof(ptrs))
        shapes = [(n, n), (n,), (n_eq, n), (n_eq,), (n_in, n), (n_in,), (n_in,), (n,), (n,), (n,),
                  (n_eq + n_in + n,), (3,)]  # fmt: skip
        out = []
        for ptr, shape in zip(ptrs, shapes, strict=True):
            size = int(np.prod(shape))
            flat = np.ctypeslib.as_array(ptr, shape=(max(size, 1),))[:size]
            out.append(flat.reshape(shape, order="F"))
        return out


def load_tick(
    model: BipedModel,
    config: ControllerConfig,
    equations: ModeEquations | None = None,
    dt: float = 1e-3,
    cache_dir: str | Path | None = None,
    cc: str | None = None,
    constraints: dict[Mode, list[Constraint]] | None = None,
) -> tuple[Path, TickSources]:
    """The C tick of this controller built into the build cache (once per sources' hash); its library's path.

    Raises
    ------
    CodegenError
        Without a C compiler, for a failed build, or when the controller has no C tick.
    """
    if build.find_compiler(cc) is None:
        raise CodegenError(f"no C compiler found (tried {cc or 'cc'!r}) for the C tick")
    sources = tick_sources(model, config, equations, dt, constraints)
    built = [k for k in sorted(sources.files) if k not in UNBUILT]  # no parameter's value: one build for all
    key = build.cache_key([sources.files[k] for k in built], CFLAGS)
    directory = (Path(cache_dir) if cache_dir is not None else build.default_cache_dir()) / f"tick-{key}"
    if check_tick(directory, sources, ignore=UNBUILT):
        generate_tick(directory, model, config, cc=cc, sources=sources)
        problems = check_tick(directory, sources, ignore=UNBUILT)
        if problems:  # pragma: no cover - a fresh build is consistent
            raise CodegenError(f"the C tick built in {directory} is inconsistent: " + "; ".join(problems))
    manifest = json.loads((directory / MANIFEST).read_text())
    return directory / manifest["library"]["file"], sources
