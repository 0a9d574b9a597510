"""Section 2 of the benchmarks: the code paths of the per-tick functions against each other.

For each generated function (``model_terms``, ``<equation>_terms``,
``qp_<mode>``): the compiled library called directly (inputs copied into
its buffers, one ``ctypes`` call), the same through
``CompiledFunction.__call__``, ``casadi.Function`` called from Python, and
the NumPy path: Pinocchio for the model terms
(:class:`~biped_slide.providers.PinocchioProvider`), the equations' NumPy
twins, and the constraint objects in NumPy for the QP assembly.  Each pair
must agree to :data:`AGREEMENT_TOL`.
"""

from __future__ import annotations

import math
from copy import deepcopy

import numpy as np

from biped_slide.bench.inputs import Recording
from biped_slide.bench.timing import rel_err, stats, timed
from biped_slide.controller import BalanceController, Mode
from biped_slide.controller.compiled_qp import (
    ParameterSlots,
    controller_functions,
    load_controller_library,
    qp_parameter_names,
)
from biped_slide.controller.modes import mode_params, mode_role, standing_contact
from biped_slide.equations import ModeEquations
from biped_slide.model import N_BASE, BipedModel
from biped_slide.providers import PinocchioProvider
from biped_slide.terms import MODEL_FUNCTION, EquationTerms, ModelTerms, equation_function_name

#: Agreement tolerance of the code paths (relative to max(1, |value|)).
AGREEMENT_TOL = 1e-12
#: The friction coefficient the sliding terms are evaluated with.
MU = 0.15


def _record_values(rec: ModelTerms | EquationTerms) -> dict[str, np.ndarray]:
    return {name: np.asarray(value, dtype=float) for name, value in vars(rec).items()}


def bench_code_paths(model: BipedModel, recordings: list[Recording], equations: ModeEquations, n_states: int) -> dict:
    """Every generated function on recorded states: times of each path and the agreement between them."""
    ctrl = BalanceController(model, equations=equations, compiled_qp=False)  # formulations of the general path
    functions = controller_functions(model, ctrl.config, equations)
    library = load_controller_library(model, functions)
    numpy_twin = PinocchioProvider(model, equations.unique())
    states = [s for rec in recordings for s in rec.states()]
    step = max(1, len(states) // n_states)
    states = states[::step][:n_states]
    by_eq = {equation_function_name(eq.name): eq for eq in equations.unique()}
    out: dict = {}
    for fn in functions:
        name = fn.name()
        compiled = library[name]
        raw_ns, call_ns, casadi_ns, numpy_ns = [], [], [], []
        err_casadi = err_numpy = 0.0
        numpy_label = None
        for k, (q, v, _f, _t) in enumerate(states):
            mode = None
            if name == MODEL_FUNCTION:
                args: list = [q, v]
            elif name.startswith("qp_"):
                mode = Mode(name[3:])
                qpar = mode_params(ctrl.config, mode).qp
                fr = ctrl.config.friction
                mu = fr.friction_margin * fr.mu_0 if standing_contact(mode) else MU
                p = np.zeros(compiled.named_inputs["p"].shape)
                names = qp_parameter_names(len(model.posture_joints), equations.role(mode_role(mode)))
                slots = ParameterSlots(p, names)
                slots["mu"], slots["U_task_ref"] = mu, 0.5 * math.sin(k)
                for j in range(len(model.posture_joints)):
                    slots[f"posture_ddot_ref[{j}]"] = 0.3 * math.cos(k + j)
                slots["alpha_min"], slots["alpha_max"] = qpar.alpha_min, qpar.alpha_max
                args = [q, v, p]
            else:
                eq = by_eq[name]
                args = [q[N_BASE:], v[N_BASE:], *([MU] * len(eq.parameters))]

            def raw(args=args, compiled=compiled):
                bufs = compiled.inputs
                for i, a in enumerate(args):
                    bufs[i][:] = a
                compiled.call_raw()

            raw_ns.append(timed(raw))
            call_ns.append(timed(lambda args=args, compiled=compiled: compiled(*args)))
            casadi_ns.append(timed(lambda args=args, fn=fn: fn(*args)))
            got = {key: a.copy() for key, a in compiled(*args).items()}
            want = dict(zip([fn.name_out(i) for i in range(fn.n_out())], (np.array(x) for x in fn(*args)), strict=True))
            err_casadi = max(err_casadi, *(rel_err(got[key], want[key]) for key in want))
            if name == MODEL_FUNCTION:
                numpy_label = "Pinocchio (BipedModel.terms)"
                numpy_ns.append(timed(lambda q=q, v=v: numpy_twin.model_terms(q, v)))
                ref = _record_values(numpy_twin.model_terms(q, v))
                err_numpy = max(err_numpy, *(rel_err(got[key], ref[key]) for key in ref))
            elif mode is not None:
                numpy_label = "NumPy constraint objects (Formulation.assemble, context given)"
                formulation = ctrl.formulations[mode]
                ctx = _context(ctrl, q, v, mode, slots)
                numpy_ns.append(timed(lambda f=formulation, ctx=ctx: f.assemble(ctx)))
                problem = formulation.assemble(ctx)
                for key in ("A", "b", "C", "l", "u"):
                    err_numpy = max(err_numpy, rel_err(got[key], getattr(problem, key)))
            else:
                eq = by_eq[name]
                if eq.numeric is not None:
                    numpy_label = "NumPy twins of the equations (Pinocchio quantities)"
                    twin = numpy_twin.equation(eq.name)
                    params = dict.fromkeys(eq.parameters, MU)
                    qp, dqp = q[N_BASE:], v[N_BASE:]
                    numpy_ns.append(timed(lambda twin=twin, qp=qp, dqp=dqp, params=params: twin(qp, dqp, params)))
                    ref = _record_values(twin(qp, dqp, params))
                    err_numpy = max(err_numpy, *(rel_err(got[key], ref[key]) for key in ref))
        entry = {
            "compiled_direct": stats(raw_ns),
            "compiled_call": stats(call_ns),
            "casadi": stats(casadi_ns),
            "numpy": stats(numpy_ns) if numpy_ns else None,
            "numpy_label": numpy_label,
            "agreement_casadi": err_casadi,
            "agreement_numpy": err_numpy if numpy_ns else None,
        }
        med = entry["compiled_direct"]["median_us"]
        entry["ratio_casadi"] = entry["casadi"]["median_us"] / med
        entry["ratio_numpy"] = entry["numpy"]["median_us"] / med if numpy_ns else None
        entry["agrees"] = err_casadi <= AGREEMENT_TOL and (not numpy_ns or err_numpy <= AGREEMENT_TOL)
        out[name] = entry
    return out


def _context(ctrl: BalanceController, q: np.ndarray, v: np.ndarray, mode: Mode, p: ParameterSlots):
    """A QPContext filled as the general path fills it, with the QP function's parameters ``p``."""
    terms = ctrl.provider.model_terms(q, v)
    eq = ctrl.equations.role(mode_role(mode))
    params = {eq.friction_parameter: p["mu"]} if eq.friction_parameter else None
    eq_terms = ctrl.provider.equation(eq.name)(q[N_BASE:], v[N_BASE:], params)
    ctx = deepcopy(ctrl.ctx)
    ctx.set_terms(terms, eq_terms)
    ctx.q, ctx.v = q, v
    ctx.U_ddot_ref = p["U_task_ref"]
    ctx.posture_ddot_ref[:] = [p[f"posture_ddot_ref[{j}]"] for j in range(len(ctx.posture_ddot_ref))]
    ctx.mu, ctx.alpha_min, ctx.alpha_max = p["mu"], p["alpha_min"], p["alpha_max"]
    return ctx
