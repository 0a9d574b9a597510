"""Where a controller's tick runs: its backends behind one small protocol, each holding the law's state.

:class:`TickBackend` is what :class:`~biped_slide.controller.BalanceController` asks of a backend: one tick
(``step``), a reset, new parameters (the law's :class:`~biped_slide.controller.law.LawParams`, at run time),
a ground map, the mode, the friction estimate, and the last QP and its solution. Two implement it:

* :class:`PythonTick`: the law of :mod:`biped_slide.controller.law` on floats, the QP assembled by the
  controller's formulations and solved by its solver; the state is a
  :class:`~biped_slide.controller.law.TickState` (:attr:`PythonTick.state`);
* :class:`CTick`: the whole tick in C (:mod:`biped_slide.controller.ctick`: the same law, traced), called
  through the CPython extension (or ctypes), with a handle for the engines' loops in C
  (:meth:`CTick.native_tick`); its state is the C struct ``bs_tick_state``.

The controller (its model, config, formulations, solvers and terms) is the backends' shared context: a
backend reads the QP pieces from it, and holds nothing else of it.
"""

from __future__ import annotations

import ctypes
import math
import time
from collections.abc import Sequence
from typing import Any, Protocol

import numpy as np

from biped_slide.controller.ctick import MODES as C_MODES
from biped_slide.controller.ctick import QP_STATUS as C_QP_STATUS
from biped_slide.controller.ctick import CompiledTick, load_tick, record_spec
from biped_slide.controller.formulation import QPProblem
from biped_slide.controller.friction import MODE_CODES
from biped_slide.controller.law import (
    LawParams,
    Output,
    QPResult,
    TickInputs,
    TickState,
    flight_target_torque,
    forget_preview,
    initial_state,
    tick_fallback,
    tick_output,
    tick_targets,
)
from biped_slide.controller.modes import Mode
from biped_slide.controller.preview import GroundMap
from biped_slide.controller.record import NativeTick, TickRecord
from biped_slide.controller.solvers import QPSolution, failed_solution
from biped_slide.errors import BipedSlideError
from biped_slide.model import N_BASE

__all__ = ["STAGE_MARKS", "CTick", "PythonTick", "TickBackend"]

_NAN = float("nan")
_MODE_NAMES = tuple(mode_.value for mode_ in C_MODES)
_ns = time.perf_counter_ns

#: What lies between consecutive ``marks`` of a Python tick (:meth:`PythonTick.step`).
STAGE_MARKS = (
    "model_terms",  # input checks, the model terms
    "law_targets",  # the law up to the QP (law.tick_targets): mu*, the switch, the equation, torso, PDs
    "qp_assembly",
    "qp_solve",
    "output",  # torque, predicted force, the TickRecord
)


class TickBackend(Protocol):
    """What a controller asks of where its tick runs."""

    #: ``"python"`` or ``"c"``.
    name: str

    def step(self, q, v, contact_force, t, marks: list[int] | None = None) -> tuple[np.ndarray, TickRecord]:
        """One tick: the torque (always finite, within the limits) and its record."""

    def reset(self, mode: Mode, mu: float | None) -> None:
        """Forget the history: start in ``mode`` with the friction estimate ``mu`` (None: ``friction.mu_0``)."""

    def set_params(self, params: LawParams) -> None:
        """Take new values of the law's parameters, keeping the state."""

    def set_ground_map(self, kinks: Sequence[tuple[float, float, float]]) -> None:
        """Take a (checked, sorted) ground map, forgetting a preview under way."""

    @property
    def mode(self) -> Mode:
        """The current mode."""

    @property
    def mu(self) -> float:
        """The friction estimate mu* after the last tick."""

    @property
    def last_problem(self) -> QPProblem | None:
        """The QP of the last tick that reached the solver."""

    @property
    def last_solution(self) -> QPSolution | None:
        """Its solution."""


class PythonTick:
    """The law on floats (:mod:`biped_slide.controller.law`), the QP by the controller's formulation and solver.

    Parameters
    ----------
    ctrl : BalanceController
        The context (the controller imports the backends, not the other way round): the model's terms, the
        equations, the formulations and solvers, the law's structure and stages.
    params : LawParams
        The law's parameters.
    """

    name = "python"

    def __init__(self, ctrl: Any, params: LawParams) -> None:
        self.ctrl = ctrl
        self.params = params
        self.ground_map = GroundMap.of(())
        n_act = len(ctrl.tau_max)
        self._nan_tau = (_NAN,) * n_act
        self._zero_tau = [0.0] * n_act
        self.state: TickState = initial_state(params, ctrl._structure)
        self.last_problem: QPProblem | None = None
        self.last_solution: QPSolution | None = None

    # ---------------------------------------------------------------- protocol
    def reset(self, mode: Mode, mu: float | None) -> None:
        self.state = initial_state(self.params, self.ctrl._structure, float(MODE_CODES.index(mode)), mu)
        self.last_problem = None
        self.last_solution = None

    def set_params(self, params: LawParams) -> None:
        self.params = params

    def set_ground_map(self, kinks: Sequence[tuple[float, float, float]]) -> None:
        self.ground_map = GroundMap.of(kinks)
        self.state = forget_preview(self.state)

    @property
    def mode(self) -> Mode:
        return MODE_CODES[int(self.state.mode)]

    @property
    def mu(self) -> float:
        return self.state.mu

    # -------------------------------------------------------------------- tick
    def _record(self, out: Output) -> TickRecord:
        """The TickRecord of the law's output (the mode's name, Python's bools and tuples)."""
        return TickRecord(
            out.t, MODE_CODES[int(out.mode)].value, bool(out.switched), out.foot_speed, out.mu_est, out.mu_used,
            out.mu_equation, out.E, out.U, out.U_dot, out.U_ref, out.delta_U, out.beta_E, out.beta_U,
            out.torso_coefficient, out.U_dot_ref, out.U_ddot_ref, self.ctrl._posture_ref_tuple, out.posture_dot_ref,
            out.posture_ddot_ref, bool(out.qp_ok), out.qp_status, int(out.qp_iterations), bool(out.fallback),
            out.slack_U, tuple(out.slack_posture), out.fx_pred, out.fy_pred, out.tau, bool(out.flight),
            bool(out.force_held),
        )  # fmt: skip

    def _fallback(self, t: float, status: str) -> tuple[np.ndarray, TickRecord]:
        """The safe answer to an unusable input: the last good torque, clipped (:func:`~.law.tick_fallback`)."""
        out = tick_fallback(self.params, self.state, t, status)
        return np.array(out.tau, dtype=float), self._record(out)

    def _equation(self, mode_code: float, mu_equation: float) -> tuple[float, float, np.ndarray]:
        """The law's equation call: the mode's equation at this tick's (q_p, qd_p) and friction parameter."""
        c = self.ctrl
        mode = MODE_CODES[int(mode_code)]
        params = c._eq_params[mode]
        friction_parameter = c._friction_parameter[mode]
        if friction_parameter is not None:
            params[friction_parameter] = mu_equation
        eq = c._eq_terms[mode](self._qp_now, self._dqp_now, params)
        self._eq_now = eq
        return eq.E, eq.U, eq.J_U

    def step(self, q, v, contact_force, t, marks: list[int] | None = None) -> tuple[np.ndarray, TickRecord]:
        """One tick (:meth:`BalanceController.step`); ``marks`` gets ``perf_counter_ns`` at :data:`STAGE_MARKS`."""
        c = self.ctrl
        if marks is not None:
            marks.append(_ns())
        try:
            q = np.asarray(q, dtype=float).reshape(c.model.nq)
            v = np.asarray(v, dtype=float).reshape(c.model.nq)
            force = np.asarray(contact_force, dtype=float).reshape(2)
            t = float(t)
        except (TypeError, ValueError):
            return self._fallback(_NAN, "invalid_input")
        if not (math.isfinite(t) and np.isfinite(q).all() and np.isfinite(v).all()):
            return self._fallback(t, "invalid_input")

        P = self.params
        terms = c._model_terms(q, v)
        qp_, dqp = q[N_BASE:], v[N_BASE:]
        self._qp_now, self._dqp_now = qp_, dqp
        if marks is not None:
            marks.append(_ns())
        inputs = TickInputs(t, (float(force[0]), float(force[1])), q, v, terms.p_c, terms.J_pc, terms.com_rel,
                            terms.J_com_rel, float(terms.Lc))  # fmt: skip
        state, T = tick_targets(P, self.state, self.ground_map, inputs, c._structure, self._equation, c._stages)
        mode = MODE_CODES[int(T.mode)]
        mu_used, task_ref = T.mu_used, T.task_ref
        if marks is not None:
            marks.append(_ns())

        formulation = c.formulations[mode]
        compiled = formulation.compiled
        eq = self._eq_now  # the tracked target's equation (mu_equation)
        eq_tracked = True
        if compiled is not None:
            q_in, v_in, p_in = compiled.inputs
            slots = c._qp_inputs[mode]
            q_in[:] = q
            v_in[:] = v
            p_in[slots.mu] = mu_used
            p_in[slots.U_task_ref] = task_ref
            p_in[slots.posture] = T.posture_ddot_ref
            p_in[slots.alpha_min] = T.alpha_min
            p_in[slots.alpha_max] = T.alpha_max
            for k, value in slots.equation:
                p_in[k] = value
            compiled.call_raw()
            problem = formulation.problem
        else:
            ctx = c.ctx
            friction_parameter = c._friction_parameter[mode]
            if T.mu_equation != mu_used:  # the QP's rows keep the contact's friction (as the compiled assembly does)
                eq_params = c._eq_params[mode]
                eq_params[friction_parameter] = mu_used
                eq = c._eq_terms[mode](qp_, dqp, eq_params)  # (the provider's buffers: the tracked one is gone)
                eq_tracked = False
            ctx.set_terms(terms, eq)
            ctx.q, ctx.v = q, v
            ctx.U_ddot_ref = task_ref
            ctx.posture_ddot_ref[:] = T.posture_ddot_ref
            ctx.mu, ctx.alpha_min, ctx.alpha_max = mu_used, T.alpha_min, T.alpha_max
            problem = formulation.assemble(ctx)
        if marks is not None:
            marks.append(_ns())
        sol = c.solvers[mode].solve(problem)
        self.last_problem, self.last_solution = problem, sol
        if marks is not None:
            marks.append(_ns())
        lay = formulation.layout
        if sol.ok:
            x = sol.x
            if lay.force is not None:
                fx_pred, fy_pred = x[lay.force]
            elif compiled is not None:
                S, s0 = c._force_maps[mode]
                fx_pred, fy_pred = S @ x[lay.qdd] + s0
            else:
                S, s0 = c.ctx.force_map(not c._sliding_contact[mode], c._rolling[mode])
                fx_pred, fy_pred = S @ x[lay.qdd] + s0
            i_U, i_q = c._slacks[mode]
            result = QPResult(True, sol.status, sol.iterations, x[lay.tau].tolist(), float(x[i_U.start]),
                              x[i_q].tolist(), float(fx_pred), float(fy_pred))  # fmt: skip
        else:
            result = QPResult(False, sol.status, sol.iterations, self._nan_tau, _NAN, (_NAN,) * len(c.posture_joints),
                              _NAN, _NAN)  # fmt: skip
        flight_tau = self._zero_tau
        if T.landing:  # no contact: the landing law
            if not eq_tracked:  # the law follows the tracked target's equation, not the QP rows' (mu_used)
                self._equation(T.mode, T.mu_equation)
                eq = self._eq_now
            flight = {"D": terms.D, "h": terms.Cv + terms.G, "task_row": eq.task_row, "task_drift": eq.task_drift,
                      "J_y": terms.J_com_rel[1], "drift_y": terms.com_rel_drift[1], "y": float(terms.com_rel[1])}
            flight_tau = flight_target_torque(P, state, T, flight, c.ctx.B, v, c._stages)
        self.state, out = tick_output(P, state, T, result, flight_tau)
        rec = self._record(out)
        tau = np.array(out.tau, dtype=float)
        if marks is not None:
            marks.append(_ns())
        return tau, rec


class CTick:
    """The whole tick in C: the law traced from its Python, the QP solved by the C active-set solver.

    Parameters
    ----------
    ctrl : BalanceController
        The context (the controller imports the backends, not the other way round): the model, the equations,
        the constraints, the formulations (for the QP views).
    params : LawParams
        The law's parameters, given to the C tick at run time.

    Raises
    ------
    CodegenError
        Without a C compiler or for a failed build.
    """

    name = "c"

    def __init__(self, ctrl: Any, params: LawParams) -> None:
        self.ctrl = ctrl
        self.params = params
        path, sources = load_tick(ctrl.model, ctrl.config, ctrl.equations, ctrl.dt, constraints=ctrl.extra_constraints)
        #: The law's layouts: the structs of the C tick (:func:`~biped_slide.controller.law_codegen.law_layouts`).
        self.layouts = sources.layouts
        #: The library and its state.
        self.compiled = CompiledTick(path, sources.layouts, self.layouts.params.values(params), ctrl.model.nq,
                                     len(ctrl.tau_max))  # fmt: skip
        ct = self.compiled
        self._info: tuple[int, ...] | None = None  # the last record's (mode, qp_ok, qp_status, qp_iterations)
        self._last_solution: QPSolution | None = None
        try:  # the same tick without ctypes' per-call cost (tick_python.c)
            self._extension = ct.python_step(TickRecord, _MODE_NAMES, C_QP_STATUS)
            #: How the C tick is called: "extension" (tick_python.c), or "ctypes (why not the extension)".
            self.binding = "extension"
        except BipedSlideError as exc:
            self._extension, self.binding = None, f"ctypes ({exc})"
        self._problems: dict[Mode, tuple[QPProblem, list[np.ndarray]]] = {}
        for mode_, f in ctrl.formulations.items():
            arrays = ct.qp_arrays(mode_, f.layout.n, f.n_eq, f.n_in)
            self._problems[mode_] = (QPProblem(*arrays[:9], variable_cost=f.problem.variable_cost), arrays[9:])
        self._record_spec = record_spec(self.layouts.record, TickRecord)
        self._mu = params.friction.mu_0

    # ---------------------------------------------------------------- protocol
    def reset(self, mode: Mode, mu: float | None) -> None:
        self.compiled.reset(mode, mu)
        self._info = None
        self._last_solution = None
        self._mu = self.params.friction.mu_0 if mu is None else float(mu)

    def set_params(self, params: LawParams) -> None:
        self.params = params
        self.compiled.set_params(self.layouts.params.values(params))

    def set_ground_map(self, kinks: Sequence[tuple[float, float, float]]) -> None:
        self.compiled.set_ground_map(kinks)

    @property
    def mode(self) -> Mode:
        return C_MODES[self.compiled.lib.bs_tick_mode(self.compiled.state)]

    @property
    def mu(self) -> float:
        return self._mu

    @property
    def last_problem(self) -> QPProblem | None:
        """The QP of the last tick that reached the solver (views of the C tick's buffers)."""
        if self._info is None:
            return None
        return self._problems[C_MODES[self._info[0]]][0]

    @property
    def last_solution(self) -> QPSolution | None:
        """The solution of the last tick's QP, read from the C tick's buffers when asked."""
        info = self._info
        if info is None:
            return self._last_solution
        mode_, ok, status, iterations = C_MODES[info[0]], info[1] == 1, C_QP_STATUS[info[2]], info[3]
        problem, (x, duals, stats) = self._problems[mode_]
        if ok:
            n_eq, n_in = problem.n_eq, problem.n_in
            d = duals.copy()
            self._last_solution = QPSolution(
                True, status, x.copy(), iterations, float(stats[0]), float(stats[1]),
                d[:n_eq], d[n_eq : n_eq + n_in], d[n_eq + n_in :], float(stats[2]),
            )  # fmt: skip
        else:
            self._last_solution = failed_solution(problem, status, iterations)
        return self._last_solution

    # -------------------------------------------------------------------- tick
    def step(self, q, v, contact_force, t, marks: list[int] | None = None) -> tuple[np.ndarray, TickRecord]:
        """One tick in C: through the CPython extension when it takes the inputs as they are, else ctypes."""
        if marks is not None:
            raise BipedSlideError("stage marks time the Python tick: use a controller of backend='python'")
        if self._extension is not None:
            out = self._extension(q, v, contact_force, t)
            if out is not None:
                tau, rec, info = out
                if info is not None:  # a QP was assembled (not an invalid input): last_problem, last_solution
                    self._info = info
                self._mu = rec.mu_est  # the C estimator's state after the tick
                return tau, rec
        return self._step_ctypes(q, v, contact_force, t)

    def _step_ctypes(self, q, v, contact_force, t) -> tuple[np.ndarray, TickRecord]:
        """One tick (bs_tick_step) through ctypes: one foreign call, the record read from its struct."""
        ct = self.compiled
        shape = ct.shape
        try:
            if type(q) is np.ndarray and q.shape == shape:  # the common case, without conversions
                ct.q[...] = q
            else:
                ct.q[...] = np.asarray(q, dtype=float).reshape(shape)
            if type(v) is np.ndarray and v.shape == shape:
                ct.v[...] = v
            else:
                ct.v[...] = np.asarray(v, dtype=float).reshape(shape)
            if type(contact_force) is np.ndarray and contact_force.shape == (2,):
                ct.force[...] = contact_force
            else:
                ct.force[...] = np.asarray(contact_force, dtype=float).reshape(2)
            ct.inputs[ct.i_t] = t
        except (TypeError, ValueError):
            ct.inputs[ct.i_t] = _NAN  # the C tick's fallback
        ct._step(*ct._args)
        d = ct.record.tolist()
        info = tuple(int(d[k]) for k in ct.info_offsets)  # mode, qp_ok, qp_status, qp_iterations
        if info[2] != ct.invalid_input:  # a QP was assembled (not an invalid input): mode, last_problem, last_solution
            self._info = info
        values: list = []
        for kind, offset, size in self._record_spec:
            x = d[offset]
            if kind == 0:
                values.append(x)
            elif kind == 1:
                values.append(x != 0.0)
            elif kind == 2:
                values.append(int(x))
            elif kind == 3:
                values.append(_MODE_NAMES[int(x)])
            elif kind == 4:
                values.append(C_QP_STATUS[int(x)])
            else:
                values.append(tuple(d[offset : offset + size]))
        rec = TickRecord(*values)
        self._mu = rec.mu_est
        return ct.tau.copy(), rec

    def native_tick(self) -> NativeTick | None:
        """This tick for a loop in C, or None without the CPython extension (see
        :meth:`BalanceController.native_tick`)."""
        ct = self.compiled
        if self._extension is None:
            return None
        return NativeTick(
            function=ctypes.cast(ct._step, ctypes.c_void_p).value,
            state=ct.state,
            inputs=ct.inputs.ctypes.data,
            tau=ct.tau.ctypes.data,
            record_size=ct.record_nbytes,
        )

    def native_records(self, buffer: np.ndarray, count: int) -> list[TickRecord]:
        """The records of the first ``count`` ticks a C loop ran (see :meth:`BalanceController.native_records`)."""
        ct = self.compiled
        if self._extension is None:
            raise BipedSlideError("native_records needs the C tick through its extension (native_tick is None)")
        count = int(count)
        if count < 0 or not buffer.flags.c_contiguous or buffer.nbytes < count * ct.record_nbytes:
            raise BipedSlideError(
                f"buffer of {buffer.nbytes} bytes (contiguous: {buffer.flags.c_contiguous}) cannot hold "
                f"{count} records of {ct.record_nbytes} bytes"
            )
        records = ct.extension_records(self._extension, buffer, count)
        if records:
            self._mu = records[-1].mu_est
            rows = buffer.view(np.float64)[: count * ct.record.size].reshape(count, ct.record.size)
            info = rows[:, list(ct.info_offsets)]  # mode, qp_ok, qp_status, qp_iterations
            assembled = np.flatnonzero(info[:, 2] != ct.invalid_input)  # a QP was assembled (not an invalid input)
            if assembled.size:
                self._info = tuple(int(x) for x in info[assembled[-1]])
        return records
