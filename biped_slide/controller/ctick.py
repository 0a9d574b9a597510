"""The whole controller tick as a self-contained C library: generation, hash checks, build and the ctypes binding.

``generate_tick(out_dir, model, config)`` writes, for one robot, its
convergence equations and its parameters:

* ``bs_tick.h``: the documented C API (create, reset, step, destroy; the
  record struct, the stages), copied from ``tick.h`` beside this module;
* ``bs_tick.c``: the tick, each stage the twin of one Python function
  (``tick.c``); ``bs_qp.c``: the dual active-set QP solver
  (``qp_active_set.c``); ``bs_kkt.c``: the polish and hot start the Python
  controller uses too (``kkt.c``);
* ``bs_tick_config.h`` (generated): the robot's sizes;
  ``bs_tick_model.c`` (generated): the parameters, baked in as
  ``bs_tick_default_params``, and the glue to the CasADi functions;
  ``biped_slide_terms.c``/``.h`` (CasADi): the model terms, the equations
  and each mode's QP assembly (:func:`~biped_slide.controller.compiled_qp.controller_functions`);
* ``main.c``: an example that replays a CSV of states, forces and times and
  writes a CSV of torques (:data:`INPUT_COLUMNS`, :data:`OUTPUT_COLUMNS`),
  with its timing; ``Makefile`` (``make`` builds it with ``cc``);
* ``manifest.json``: the sha256 of every file, the sizes, CasADi's version,
  the robot description's hash (and the library's, when compiled), checked
  by :func:`check_tick` as :func:`biped_slide.codegen.check_library` checks
  the term library.

:func:`load_tick` builds the library into the build cache
(:mod:`biped_slide.build`, keyed by the sources' hash) and binds it;
:class:`CompiledTick` runs one tick per foreign call.
:class:`~biped_slide.controller.BalanceController` with ``backend="c"``
uses it.  :func:`tick_support` says why a controller cannot have a C tick
(an untraceable constraint, the explicit-force form, another QP solver).
"""

from __future__ import annotations

import ctypes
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
from biped_slide.config import ControllerConfig, ModeParams
from biped_slide.controller.compiled_qp import qp_function_name, qp_functions, qp_parameter_names
from biped_slide.controller.formulation import Constraint, Formulation
from biped_slide.controller.modes import (
    Mode,
    mode_constraints,
    mode_formulations,
    mode_params,
    mode_role,
    torque_limits,
)
from biped_slide.controller.pd import saturated_rate
from biped_slide.controller.rate import stage_gain
from biped_slide.controller.stopping import plans_capture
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
TICK_STEM = "bs_tick"
MANIFEST = "manifest.json"
MANIFEST_FORMAT = 1
EXAMPLE = "bs_tick_example"
CFLAGS: tuple[str, ...] = build.DEFAULT_CFLAGS
#: The QP statuses of the C tick (bs_qp_status_name), by code.
QP_STATUS = ("HOT_START", "ACTIVE_SET_SOLVED", "non_finite_qp", "invalid_input", "ACTIVE_SET_SINGULAR",
             "ACTIVE_SET_INFEASIBLE", "ACTIVE_SET_MAX_ITER", "ACTIVE_SET_INACCURATE")  # fmt: skip
#: The modes by their C code (BS_SLIDING ...).
MODES = tuple(Mode)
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
    """What :func:`tick_sources` generated: the files by name, and the sizes."""

    files: dict[str, bytes]
    nq: int
    n_act: int
    n_posture: int


def _mode_block(
    mode: Mode, p: ModeParams, f: Formulation, first_order: bool, equation_friction: bool, dt: float
) -> tuple[str, str]:
    """The constant arrays of one mode's QP and its bs_mode_params initialiser."""
    lay = f.layout
    own = f.problem
    key = mode.value
    arrays = _array(f"H0_{key}", f.H0) + _array(f"g0_{key}", np.zeros(lay.n))
    arrays += _array(f"lower_{key}", own.lower) + _array(f"upper_{key}", own.upper)
    t, pu, pp = p.torso, p.pd_U, p.pd_posture
    names = ("rho_E", "delta_rho_E", "rho_U", "delta_rho_U", "delta_theta", "delta_thetadot", "beta_theta",
             "beta_thetadot", "theta_ref", "integral_rate", "integral_max", "integral_hold_time")  # fmt: skip
    torso = ", ".join(_c(getattr(t, k)) for k in names)
    pd = [", ".join(_c(getattr(x, k)) for k in ("kp1", "delta_x", "kd1", "kc", "kp2", "delta_xdot")) for x in (pu, pp)]
    sliding_contact = 0 if mode is Mode.STANDING else 1
    rate_alpha = stage_gain(p.parameter_rate_time_constant, dt)  # as the Python tick computes it
    block = (
        f"        {{ /* {key} */\n"
        f"            {_c(p.epsilon)}, {_c(p.qp.alpha_min)}, {_c(p.qp.alpha_max)},\n"
        f"            {{{torso}}},\n"
        f"            {{{pd[0]}}},\n"
        f"            {{{pd[1]}}},\n"
        f"            {sliding_contact}, {int(first_order)}, {int(equation_friction)}, {_c(rate_alpha)},\n"
        f"            {{{lay.n}, {f.n_eq}, {f.n_in}, {lay.tau.start}, {lay.blocks['delta_U'].start}, "
        f"{lay.blocks['delta_q'].start}, {int(bool(f.cost_blocks))}, H0_{key}, g0_{key}, lower_{key}, upper_{key}}},\n"
        f"        }}"
    )
    return arrays, block


def _out_index(fn: ca.Function) -> dict[str, int]:
    """A CasADi function's output positions by name."""
    return {fn.name_out(i): i for i in range(fn.n_out())}


def _equation_cases(
    equations: ModeEquations, config: ControllerConfig, by_name: dict, qp: str, dqp: str, outputs: Sequence[str]
) -> list[str]:
    """The ``case`` of each mode calling its equation's function at (``qp``, ``dqp``) (C expressions), its friction
    parameter the variable ``mu`` and its other parameters baked in, writing each of ``outputs`` to the C
    variable of that name."""
    c = []
    for k, mode in enumerate(Mode):
        eq = equations.role(mode_role(mode))
        fn = by_name[eq.function().name()]
        values = dict(mode_params(config, mode).parameters)
        missing = [n for n in eq.parameters if n != eq.friction_parameter and n not in values]
        if missing:
            raise BipedSlideError(f"equation {eq.name!r} needs {mode_role(mode)}.parameters {missing}")
        pars = [("mu" if n == eq.friction_parameter else _c(values[n])) for n in eq.parameters]
        idx = _out_index(fn)
        c.append(f"    case {k}: {{ /* {mode.value}: {fn.name()} */\n")
        if pars:
            c.append(f"        const double par[{len(pars)}] = {{{', '.join(pars)}}};\n")
        c.append(
            f"        const double *arg[{max(fn.sz_arg(), fn.n_in())}] = {{0}};\n"
            f"        double *res[{max(fn.sz_res(), fn.n_out())}] = {{0}};\n"
            f"        arg[0] = {qp};\n        arg[1] = {dqp};\n"
        )
        for i in range(len(pars)):
            c.append(f"        arg[{2 + i}] = &par[{i}];\n")
        c.append(
            "".join(f"        res[{idx[name]}] = {name};\n" for name in outputs)
            + ("        (void)mu;\n" if eq.friction_parameter is None else "")
            + f"        return {fn.name()}(arg, res, iw, w, 0);\n    }}\n"
        )
    return c


def tick_sources(
    model: BipedModel,
    config: ControllerConfig,
    equations: ModeEquations | None = None,
    dt: float = 1e-3,
    constraints: dict[Mode, list[Constraint]] | None = None,
) -> TickSources:
    """Every file of the C tick of this robot, equations and parameters, in memory.

    ``constraints`` are each mode's constraints and weighted tasks beyond the
    paper's (default the config's, :func:`~biped_slide.controller.modes.mode_constraints`;
    a controller passes its own, those given to it as objects included).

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
    functions = [*terms, *qps]
    files = dict(generate_sources(functions))
    nq, n_act, n_posture = model.nq, model.actuation_matrix().shape[1], len(model.posture_joints)
    by_name = {fn.name(): fn for fn in functions}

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
        "#endif\n"
    ).encode()

    # ---- bs_tick_model.c
    c = [
        "/* The configured parameters and the glue to the CasADi functions of the C tick.\n"
        " * Generated by biped-slide codegen --controller (do not edit): the robot, its equations and the\n"
        " * parameters of biped_slide.config, each value printed so that it reads back to the same double. */\n",
        '#include <math.h>\n#include <stddef.h>\n\n#include "bs_tick.h"\n#include "biped_slide_terms.h"\n\n',
    ]
    first_order = {mode: equations.role(mode_role(mode)).order == 1 for mode in Mode}
    friction_parameter = {mode: equations.role(mode_role(mode)).friction_parameter is not None for mode in Mode}
    blocks = []
    for mode in Mode:
        arrays, block = _mode_block(mode, mode_params(config, mode), formulations[mode], first_order[mode],
                                    friction_parameter[mode], dt)  # fmt: skip
        c.append(arrays)
        blocks.append(block)
    fr, sw, st, gr, fl = config.friction, config.switch, config.stopping, config.ground, config.flight
    alpha = 1.0 if fr.time_constant == 0.0 else 1.0 - math.exp(-dt / fr.time_constant)  # FrictionEstimator
    alpha_ground = 1.0 if gr.time_constant == 0.0 else 1.0 - math.exp(-dt / gr.time_constant)  # GroundEstimate
    fy_min = fr.fy_min_ratio * model.total_mass * model.gravity
    tau_max = torque_limits(model, config)
    c.append(
        "const bs_tick_params bs_tick_default_params = {\n"
        f"    {_c(dt)}, {_c(model.gravity)}, {_c(model.total_mass)},\n"
        f"    {{{', '.join(_c(x) for x in tau_max)}}},\n"
        f"    {{{', '.join(str(j) for j in model.posture_joints)}}},\n"
        f"    {{{', '.join(_c(x) for x in model.posture_references)}}},\n"
        f"    {{{', '.join(str(j) for j in model.actuated)}}},\n"
        f"    {_c(fl.fy_max)},\n"
        f"    {{{int(fl.landing)}, {_c(fl.extension_rate)}, {_c(fl.extension_max)}, {_c(fl.height_kp)}, "
        f"{_c(fl.height_kd)}}},\n"
        f"    {{{_c(fr.mu_0)}, {_c(fr.mu_abs_max)}, {_c(fr.friction_margin)}, {_c(fy_min)}, {_c(alpha)}, "
        f"{_c(fr.slid_mu)}}},\n"
        f"    {{{_c(sw.stop_speed)}, {_c(sw.stop_time)}, {_c(sw.slip_speed)}, {_c(sw.stuck_time)}}},\n"
        f"    {{{int(st.enabled)}, {int(st.pace_shift)}, {int(st.plan_shift)}, {int(plans_capture(config))}, "
        f"{_c(st.duration)}, "
        f"{_c(st.pace_speed)}, {_c(st.exit_duration)}, {_c(st.reversal_duration)}, "
        f"{_c(saturated_rate(mode_params(config, Mode.STOPPING).pd_U))}, {_c(st.capture_max_rate)}, "
        f"{_c(st.capture_max_accel)}}},\n"
        f"    {{{_c(gr.slope_speed)}, {_c(gr.stick_margin)}, {_c(alpha_ground)}, {_c(gr.preview_duration)}}},\n"
        "    {\n" + ",\n".join(blocks) + "\n    },\n};\n\n"
    )
    # kinematics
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
    # equations
    c.append(
        "int bs_model_equation(int mode, const double *qp, const double *dqp, double mu, double *E, double *U,\n"
        "                      double *J_U, long long *iw, double *w)\n{\n    switch (mode) {\n"
    )
    c += _equation_cases(equations, config, by_name, "qp", "dqp", ("E", "U", "J_U"))
    c.append("    default:\n        return -1;\n    }\n}\n\n")
    # the terms of the landing law (flight.flight_task_map)
    idx = _out_index(mt)
    c.append(
        "int bs_model_flight(int mode, const double *q, const double *v, double mu, double *D, double *h,\n"
        "                    double *com_rel_drift, double *task_row, double *task_drift, long long *iw, double *w)\n"
        f"{{\n    double G[{nq}];\n    int i, rc;\n"
        "    {\n"
        f"        const double *arg[{max(mt.sz_arg(), 2)}] = {{0}};\n"
        f"        double *res[{max(mt.sz_res(), mt.n_out())}] = {{0}};\n"
        "        arg[0] = q;\n        arg[1] = v;\n"
        f"        res[{idx['D']}] = D;\n        res[{idx['Cv']}] = h;\n        res[{idx['G']}] = G;\n"
        f"        res[{idx['com_rel_drift']}] = com_rel_drift;\n"
        f"        rc = {MODEL_FUNCTION}(arg, res, iw, w, 0);\n"
        "        if (rc) return rc;\n"
        "    }\n"
        f"    for (i = 0; i < {nq}; ++i) h[i] += G[i];\n"
        "    switch (mode) {\n"
    )
    c += _equation_cases(equations, config, by_name, f"q + {N_BASE}", f"v + {N_BASE}", ("task_row", "task_drift"))
    c.append("    default:\n        return -1;\n    }\n}\n\n")
    # QP assembly
    c.append(
        "int bs_model_qp(int mode, const double *q, const double *v, double mu, double task_ref,\n"
        "                const double *posture_ddot, double alpha_min, double alpha_max, double *A, double *b,\n"
        "                double *C, double *l, double *u, double *S, double *s0, double *H, double *g,\n"
        "                long long *iw, double *w)\n{\n    switch (mode) {\n"
    )
    for k, mode in enumerate(Mode):
        eq = equations.role(mode_role(mode))
        fn = by_name[qp_function_name(mode.value)]
        names = qp_parameter_names(n_posture, eq)
        slot = {n: i for i, n in enumerate(names)}
        values = dict(mode_params(config, mode).parameters)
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
        for name in names:
            if name.startswith("equation."):
                c.append(f"        p[{slot[name]}] = {_c(values[name.removeprefix('equation.')])};\n")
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
    return TickSources(files, nq, n_act, n_posture)


def _makefile() -> str:
    srcs = " ".join(LIBRARY_SOURCES)
    return (
        "# The C tick of biped_slide (generated by biped-slide codegen --controller).\n"
        "# make            the example bs_tick_example (main.c): ./bs_tick_example IN.csv OUT.csv [MODE MU REPEATS]\n"
        "# make library    the shared library libbs_tick.so\n"
        "CC ?= cc\n"
        "CFLAGS ?= -O2\n"
        f"SOURCES = {srcs}\n"
        "HEADERS = bs_tick.h bs_tick_config.h biped_slide_terms.h\n\n"
        f"all: {EXAMPLE}\n\n"
        f"{EXAMPLE}: main.c $(SOURCES) $(HEADERS)\n"
        "\t$(CC) $(CFLAGS) -o $@ main.c $(SOURCES) -lm\n\n"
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
) -> dict:
    """Write the C tick's files and ``manifest.json`` into ``out_dir`` (and ``libbs_tick.so`` with ``compile``).

    Returns the manifest.  Raises :class:`CodegenError` without a compiler
    (``compile``), for a failed build, or when the controller has no C tick.
    """
    out = prepare_output_dir(out_dir)
    sources = sources or tick_sources(model, config)
    for name, data in sources.files.items():
        write_bytes_atomic(out / name, data)
    manifest = _manifest(sources, build.sha256(model.urdf_path.read_bytes()))
    if compile:
        compile_into_manifest(manifest, out, LIBRARY_SOURCES, build.shared_library_name(TICK_STEM), cc, cflags)
    write_bytes_atomic(out / MANIFEST, (json.dumps(manifest, indent=2, sort_keys=True) + "\n").encode())
    return manifest


def check_tick(directory: str | Path, sources: TickSources, require_library: bool = True) -> list[str]:
    """Problems that make the C tick in ``directory`` untrustworthy (empty if none): stale sources (the current
    robot, equations or parameters generate others), edited files, a missing or corrupt library."""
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
    expected = {name: build.sha256(data) for name, data in sources.files.items()}
    if manifest.get("sources") != expected:
        problems.append("sources differ from what the current robot, equations and parameters generate (stale)")
    for name, digest in (manifest.get("sources") or {}).items():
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
class _Record:
    """Layout of bs_tick_record: the doubles, then 8 ints (mode ... force_held)."""

    def __init__(self, n_act: int, n_posture: int) -> None:
        self.n_double = 15 + 4 * n_posture + 3 + n_act
        self.nbytes = 8 * self.n_double + 4 * 8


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
    lib.bs_tick_step.argtypes = [vp, vp, vp, vp, d, vp, vp]
    lib.bs_tick_step.restype = ctypes.c_int
    lib.bs_tick_qp_buffers.argtypes = [vp, ctypes.c_int, vp]
    lib.bs_tick_qp_buffers.restype = ctypes.c_int
    lib.bs_tick_mode.argtypes = [vp]
    lib.bs_tick_mode.restype = ctypes.c_int
    lib.bs_tick_set_ground_map.argtypes = [vp, ctypes.c_int, vp, vp, vp]
    lib.bs_tick_set_ground_map.restype = ctypes.c_int
    return lib


class CompiledTick:
    """One C tick state (bs_tick_init on memory owned here) and its buffers.

    Parameters
    ----------
    library : Path
        The built ``libbs_tick.so``.
    nq, n_act, n_posture : int
        The robot's sizes (the library's ``bs_tick_config.h``).
    """

    def __init__(self, library: Path, nq: int, n_act: int, n_posture: int) -> None:
        self.lib = _bind(str(library))
        self.path = Path(library)
        self.nq, self.n_act, self.n_posture = nq, n_act, n_posture
        self._memory = np.zeros(int(self.lib.bs_tick_size()) // 8 + 1)
        params = ctypes.c_void_p.in_dll(self.lib, "bs_tick_default_params")
        self.state = self.lib.bs_tick_init(self._memory.ctypes.data, ctypes.addressof(params))
        if not self.state:
            raise CodegenError(f"bs_tick_init failed in {library}")
        rec = _Record(n_act, n_posture)
        #: Bytes of one bs_tick_record.
        self.record_nbytes = rec.nbytes
        self._rec_bytes = np.zeros(rec.nbytes // 8, dtype=np.float64)
        self.record_doubles = self._rec_bytes[: rec.n_double]
        self.record_ints = self._rec_bytes[rec.n_double :].view(np.int32)
        #: The packed input [q, v, fx, fy, t] of bs_tick_step_packed.
        self.inputs = np.zeros(2 * nq + 3)
        self.q, self.v, self.force = self.inputs[:nq], self.inputs[nq : 2 * nq], self.inputs[2 * nq : 2 * nq + 2]
        self.tau = np.zeros(n_act)
        self._step = self.lib.bs_tick_step_packed
        self._step.argtypes = None  # called with ctypes pointers made once (the fastest foreign call)
        self._step.restype = ctypes.c_int
        vp = ctypes.c_void_p
        self._args = (vp(self.state), vp(self.inputs.ctypes.data), vp(self.tau.ctypes.data),
                      vp(self._rec_bytes.ctypes.data))  # fmt: skip
        self.i_t = 2 * nq + 2
        self.shape = (nq,)

    def python_step(self, record_type: type, mode_names: tuple[str, ...], status_names: tuple[str, ...]):
        """``step(q, v, force, t) -> (tau, record, ints) or None``: a tick through :func:`python_extension`.

        It fills :attr:`inputs` and runs ``bs_tick_step_packed`` on this state as :meth:`step` does,
        and builds ``record_type(...)`` from the record struct; it returns None, doing nothing, for
        inputs that are not float64 vectors of the right sizes and a float t.

        Raises
        ------
        CodegenError
            When the extension cannot be built (:func:`python_extension`).
        """
        fn = ctypes.cast(self._step, ctypes.c_void_p).value
        return python_extension().bind(
            fn, self.state, self.inputs.ctypes.data, self.tau.ctypes.data, self._rec_bytes.ctypes.data, self.nq,
            self.n_act, self.n_posture, self.record_doubles.size, record_type, mode_names, status_names, self.tau,
            self,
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
    key = build.cache_key([sources.files[k] for k in sorted(sources.files)], CFLAGS)
    directory = (Path(cache_dir) if cache_dir is not None else build.default_cache_dir()) / f"tick-{key}"
    if check_tick(directory, sources):
        generate_tick(directory, model, config, cc=cc, sources=sources)
        problems = check_tick(directory, sources)
        if problems:  # pragma: no cover - a fresh build is consistent
            raise CodegenError(f"the C tick built in {directory} is inconsistent: " + "; ".join(problems))
    manifest = json.loads((directory / MANIFEST).read_text())
    return directory / manifest["library"]["file"], sources
