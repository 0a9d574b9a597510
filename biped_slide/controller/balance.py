"""BalanceController: one 1 kHz tick of the paper's control system (Fig. 4).

In order, each :meth:`BalanceController.step`:

1. evaluates the model terms (compiled C when available, :mod:`biped_slide.providers`) at (q, qd);
2. estimates mu* = -F_x / F_y from the measured force (Eq. 15) and runs the
   friction switch (sliding while the foot slides, standing with mu_0 once it
   has stopped, with hysteresis);
3. evaluates the mode's convergence equation (Eqs. 10-12 or 18-20), the
   torso recovery coefficient and offset (Eqs. 21-25) and the equilibrium
   target U_ref = -epsilon E - Delta U (Eq. 27);
4. runs the saturated double-loop PD for U and each posture joint (the knee
   q2 for the paper's biped; Eqs. 36-37);
5. solves the whole-body QP (Eqs. 28-35 with 39-51): one formulation
   (:mod:`biped_slide.controller.formulation`) and one solver
   (:mod:`biped_slide.controller.solvers`, ProxSuite by default) per mode,
   created once.

With compiled terms, the QP's matrices are written by one generated C
function per mode (traced from the constraint objects, see
:mod:`biped_slide.controller.compiled_qp`): the *compiled path*.  The
*general path* (``compiled_qp=False``, or constraints that cannot be traced)
fills a :class:`~biped_slide.controller.formulation.QPContext` and lets each
constraint object write its rows; both give the same torques (tested on
recorded closed-loop states).

A QP that fails, or an input that is not finite, never yields NaN: the
record says what happened and the torque falls back to the last good one
(zero before any), clipped to the torque limits.

While the foot is off the ground (measured F_y <= ``flight.fy_max`` after
the first contact) the QP's torque is not used: every mode's QP assumes the
contact (Eqs. 39-47, P_sl = F_y > 0), so its torque would act on a force
that does not exist.  With ``flight.landing`` the joints place the foot for
the landing (:mod:`biped_slide.controller.flight`), otherwise the torque is
zero (``docs/controller.md``, "Flight").
"""

from __future__ import annotations

import ctypes
import math
import time
import warnings
from collections.abc import Sequence
from dataclasses import asdict, dataclass, fields

import numpy as np

from biped_slide.config import ControllerConfig, ModeParams, load_config
from biped_slide.controller.compiled_qp import (
    load_controller_library,
    qp_function_name,
    qp_functions,
    qp_parameter_names,
)
from biped_slide.controller.ctick import MODES as C_MODES
from biped_slide.controller.ctick import QP_STATUS as C_QP_STATUS
from biped_slide.controller.ctick import CompiledTick, load_tick, tick_support
from biped_slide.controller.flight import LandingLaw
from biped_slide.controller.formulation import Constraint, Formulation, QPContext, QPProblem, rolling_contact
from biped_slide.controller.friction import FrictionEstimator, ModeSwitch, standing_friction
from biped_slide.controller.ground import GroundEstimate
from biped_slide.controller.modes import (
    Mode,
    mode_constraints,
    mode_formulations,
    mode_params,
    mode_role,
    standing_contact,
    torque_limits,
)
from biped_slide.controller.pd import saturated_pd, saturated_rate
from biped_slide.controller.preview import SlopePreview
from biped_slide.controller.rate import ParameterRate
from biped_slide.controller.solvers import QPSolution, QPSolver, failed_solution, make_solver
from biped_slide.controller.stopping import (
    ReversalBlend,
    capture_rate,
    paced_target,
    planned_duration,
    plans_capture,
    should_prepare_stop,
)
from biped_slide.controller.torso import clamp, equilibrium_offset, torso_integral, torso_recovery_coefficient
from biped_slide.convergence import ConvergenceEquation
from biped_slide.equations import ModeEquations, resolve_mode_equations
from biped_slide.errors import BipedSlideError, CodegenError
from biped_slide.model import N_BASE, BipedModel
from biped_slide.providers import compiled_provider
from biped_slide.terms import TermProvider


@dataclass(slots=True)
class TickRecord:
    """Everything one tick computed, as the paper plots it (SI units).

    ``mu_est`` is mu* of Eq. (15); ``mu_used`` the coefficient the QP used;
    ``mu_equation`` the one the equation used (``mu_used`` but while a slide
    turns, :class:`~biped_slide.controller.stopping.ReversalBlend`, and around
    a slope change of the ground map, :class:`~biped_slide.controller.preview.SlopePreview`);
    ``E``, ``U``, ``U_ref`` the mode's criterion, equilibrium variable and
    target; ``delta_U`` the torso offset of Eq. (25); ``beta_E``, ``beta_U``
    Eqs. (21)-(22) (``torso_coefficient`` their product); ``*_ref`` the PD
    references (``posture_*`` one per posture joint, in the order of the
    robot's description); ``slack_U``, ``slack_posture`` the QP relaxations;
    ``fx_pred``, ``fy_pred`` the contact force the QP solution implies;
    ``tau`` the torque returned, one per actuated joint; ``force_held``
    True when the contact force given was not finite (a lost sample) and
    the last finite one was used in its place.
    """

    t: float
    mode: str
    switched: bool
    foot_speed: float
    mu_est: float
    mu_used: float
    mu_equation: float
    E: float
    U: float
    U_dot: float
    U_ref: float
    delta_U: float
    beta_E: float
    beta_U: float
    torso_coefficient: float
    U_dot_ref: float
    U_ddot_ref: float
    posture_ref: tuple[float, ...]
    posture_dot_ref: tuple[float, ...]
    posture_ddot_ref: tuple[float, ...]
    qp_ok: bool
    qp_status: str
    qp_iterations: int
    fallback: bool
    slack_U: float
    slack_posture: tuple[float, ...]
    fx_pred: float
    fy_pred: float
    tau: tuple[float, ...]
    flight: bool
    force_held: bool

    def as_dict(self) -> dict:
        """The record as a plain dict."""
        return asdict(self)


@dataclass(frozen=True)
class _QPInputs:
    """Indices of the per-tick numbers in a compiled QP function's input ``p`` (and the equation's constants)."""

    mu: int
    U_task_ref: int
    posture: slice
    alpha_min: int
    alpha_max: int
    equation: tuple[tuple[int, float], ...]


@dataclass(frozen=True)
class NativeTick:
    """A controller's C tick, for a closed loop that calls it from C (a compiled engine's loop).

    The addresses stay valid while the controller lives and keeps its tick
    (a new :attr:`BalanceController.config` builds a new one: ask again).

    Attributes
    ----------
    function, state : int
        Addresses of ``bs_tick_step_packed`` and of the controller's tick state.
    inputs, tau : int
        Addresses of a packed input buffer [q, v, F_x, F_y, t] (2 nq + 3 doubles) and of a torque
        buffer (n_act doubles) the loop may use.
    record_size : int
        Bytes of one ``bs_tick_record``; a loop writes one per tick, one after the other, and
        :meth:`BalanceController.native_records` reads them.
    """

    function: int
    state: int
    inputs: int
    tau: int
    record_size: int


_NAN = float("nan")
_MODE_NAMES = tuple(mode_.value for mode_ in C_MODES)
_ns = time.perf_counter_ns

#: What lies between consecutive ``marks`` of :meth:`BalanceController.step`.
STAGE_MARKS = (
    "model_terms",  # input checks, model terms, foot and CoM speed
    "friction_switch",  # mu* estimate, flight, stop prediction, mode switch
    "convergence_terms",  # E, U, J_U and the drift of the mode's equation
    "torso",  # torso recovery coefficient and offset, U_ref (Eqs. 21-27)
    "pd",  # the saturated PDs (Eqs. 36-37)
    "qp_assembly",
    "qp_solve",
    "output",  # torque, predicted force, the TickRecord
)


class BalanceController:
    """The sliding/standing balance controller of Lu et al. (2021).

    Parameters
    ----------
    model : BipedModel, optional
        The robot (default: the shipped Table 1 biped).
    config : ControllerConfig, optional
        Parameters (default: the shipped Table 2/3 files).
    provider : TermProvider, optional
        Where the model and equation terms come from (:mod:`biped_slide.providers`).
        Default: the generated functions compiled into one library with the
        compiled QP assembly (in-process CasADi without a C compiler).
    dt : float
        Control period, s (1 kHz in the paper).
    explicit_force : bool
        Use the explicit-force QP (F as variables) instead of the paper's
        eliminated form; the torques are the same.
    mode : Mode
        Initial mode.
    extra_constraints : sequence of Constraint
        Constraint objects appended to every mode's QP (a researcher's own
        rows, see ``docs/controller.md``).
    compiled_qp : bool or None
        Assemble the QP with generated C (the compiled path).  None (the
        default) uses it whenever the terms are compiled and the constraints
        can be traced, else the general path; True requires it (an error
        otherwise); False always uses the general path.  Extra constraints
        are traced and compiled into the build cache at construction.
    equations : sequence of ConvergenceEquation, optional
        The convergence equations the modes run (by ``sliding.equation``
        and ``standing.equation``); default the shipped two.
    backend : {"auto", "c", "python"}, optional
        Where :meth:`step` runs (default ``controller.backend`` of the
        config, shipped ``"auto"``): ``"c"`` the whole tick as compiled C
        (:mod:`biped_slide.controller.ctick`, built into the build cache on
        first use; the same :class:`TickRecord`, its QP solved by the C
        active-set solver and polished by the same ``kkt.c``), ``"python"``
        this module's Python tick, ``"auto"`` C whenever the controller can
        have it (compiled terms and QP assembly, the eliminated-force form,
        solver ``proxsuite``, a C compiler), else Python.  ``"c"`` when it
        cannot be had raises a :class:`BipedSlideError` that says why.

    Attributes
    ----------
    formulations : dict[Mode, Formulation]
        Each mode's QP rows.
    solvers : dict[Mode, QPSolver]
        Each mode's QP solver (``controller.solver.name``).
    compiled_path : bool
        Whether the compiled QP assembly is in use.
    compiled_path_reason : str
        Why not, when it is not.
    backend : str
        ``"c"`` or ``"python"``: where :meth:`step` runs.
    backend_reason : str
        Why the tick is not in C, when it is not.
    friction : FrictionEstimator
        The friction estimate; ``friction.mu`` is mu* after the last tick with
        either backend.  With the C backend the other stages' Python objects
        (``switch``, ``ground``, ``reversal``) are not stepped: their state is
        in the C tick (:attr:`mode` reads it).
    last_problem : QPProblem or None
        The QP of the last tick that reached the solver (its arrays are reused by the next tick).
    last_solution : QPSolution or None
        Its solution.
    """

    def __init__(
        self,
        model: BipedModel | None = None,
        config: ControllerConfig | None = None,
        provider: TermProvider | None = None,
        dt: float = 1e-3,
        explicit_force: bool = False,
        mode: Mode = Mode.SLIDING,
        extra_constraints: Sequence[Constraint] = (),
        compiled_qp: bool | None = None,
        equations: ModeEquations | None = None,
        backend: str | None = None,
    ) -> None:
        self._ctick: CompiledTick | None = None
        self._c_python = None  # the C tick through the CPython extension (tick_python.c), when it could be built
        #: How the C tick is called: "extension" (tick_python.c), or "ctypes (why not the extension)".
        self.c_binding = ""
        self._c_ints: tuple[int, ...] | list[int] | None = None  # the C tick's last record's ints (mode, qp_ok ...)
        self.model = model or BipedModel()
        self.config = config or load_config()
        if not (math.isfinite(dt) and dt > 0.0):
            raise BipedSlideError(f"dt must be a positive number of seconds, got {dt!r}")
        self.dt = dt
        m = self.model
        n_act = m.actuation_matrix().shape[1]
        self.tau_max = torque_limits(m, self.config)
        self._neg_tau_max = -self.tau_max
        self.equations: ModeEquations = equations or resolve_mode_equations(self.config, m)
        # the config's constraints of each mode, then the ones given here (every mode)
        self.extra_constraints = {
            mode_: [*rows, *extra_constraints] for mode_, rows in mode_constraints(self.config).items()
        }
        self.formulations: dict[Mode, Formulation] = mode_formulations(
            m, self.config, explicit_force, self.extra_constraints
        )
        self.layout = self.formulations[Mode.SLIDING].layout
        self._sliding_contact = {mode_: not standing_contact(mode_) for mode_ in Mode}
        self._rolling = {mode_: rolling_contact(f.constraints) for mode_, f in self.formulations.items()}
        self._slacks = {  # where each mode's task relaxations are in u
            mode_: (f.layout.blocks["delta_U"], f.layout.blocks["delta_q"]) for mode_, f in self.formulations.items()
        }
        self.provider = provider if provider is not None else compiled_provider(m, self.equations.unique())
        self._model_terms = self.provider.model_terms
        mode_eqs = {mode_: self.equations.role(mode_role(mode_)) for mode_ in Mode}
        self._eq_terms = {mode_: self.provider.equation(eq.name) for mode_, eq in mode_eqs.items()}
        # each mode's equation's parameters by name: the friction parameter gets mu* (mu_0 standing), the
        # others the values of sliding.parameters / standing.parameters
        self._friction_parameter = {mode_: eq.friction_parameter for mode_, eq in mode_eqs.items()}
        # U's rate from its friction parameter (controller.rate): where the equation has one, tracked in position
        self._parameter_rate = ParameterRate(dt)
        self._rate_applies = {
            mode_: eq.friction_parameter is not None and eq.order != 1 for mode_, eq in mode_eqs.items()
        }
        self._first_order = {mode_: eq.order == 1 for mode_, eq in mode_eqs.items()}
        self._eq_params: dict[Mode, dict[str, float] | None] = {
            mode_: self._equation_parameters(mode_, eq) for mode_, eq in mode_eqs.items()
        }
        self.solvers: dict[Mode, QPSolver] = {
            mode_: make_solver(self.config.solver.name, f.problem) for mode_, f in self.formulations.items()
        }
        self.compiled_path, self.compiled_path_reason = self._attach_compiled_qps(compiled_qp, explicit_force)
        self.posture_joints = list(m.posture_joints)
        self.posture_references = np.array(m.posture_references)
        self._posture_refs = self.posture_references.tolist()
        self._posture_ref_tuple = tuple(self._posture_refs)
        self.ctx = QPContext.zeros(m.nq, n_act, len(self.posture_joints))
        self.ctx.B = m.actuation_matrix().copy()
        self.ctx.mass, self.ctx.gravity = m.total_mass, m.gravity
        self.friction = FrictionEstimator(self.config.friction, m.total_mass, m.gravity, dt)
        self.switch = ModeSwitch(self.config.switch, mode)
        self.ground = GroundEstimate(self.config.ground, dt)
        self.reversal = ReversalBlend(self.config.stopping)
        self.preview = SlopePreview(self.config.ground.preview_duration)
        self.landing = LandingLaw(self.config.flight, dt)
        self._c_problems: dict[Mode, tuple[QPProblem, list[np.ndarray]]] = {}
        self.backend, self.backend_reason = self._attach_backend(backend, explicit_force)
        self.reset(mode)

    # ------------------------------------------------------------ C backend
    def _attach_backend(self, wanted: str | None, explicit_force: bool) -> tuple[str, str]:
        """Build and bind the C tick when asked or possible; (backend, why not C)."""
        from biped_slide.config import BACKEND_NAMES

        choice = self._config.backend if wanted is None else wanted
        if choice not in BACKEND_NAMES:
            raise BipedSlideError(f"backend must be one of {list(BACKEND_NAMES)}, got {choice!r}")
        if choice == "python":
            return "python", "backend 'python' chosen"
        reason = tick_support(self.model, self._config, explicit_force)
        if not reason and not self.compiled_path:
            origin = self._config_origin(self._untraced)
            reason = (
                f"the QP assembly is not compiled: {origin} cannot be traced into it, and the C tick's QP is that "
                f"assembly ({self.compiled_path_reason})"
                if origin
                else f"the QP assembly is not compiled ({self.compiled_path_reason})"
            )
        if not reason:
            try:
                self._bind_tick(self._config)
            except CodegenError as exc:
                reason = str(exc)
        if reason:
            if choice == "c":
                raise BipedSlideError(f"the C backend is unavailable: {reason}; use backend='python'")
            return "python", reason
        return "c", ""

    def _config_origin(self, constraint: Constraint | None) -> str:
        """The config key and ``module:Class`` a constraint object was built from ('' if it was given as an object)."""
        for role, mode_ in (("sliding", Mode.SLIDING), ("standing", Mode.STANDING)):
            for k, spec in enumerate(getattr(self._config, role).constraints):
                if constraint is not None and self.extra_constraints[mode_][k] is constraint:
                    return f"{role}.constraints[{k}] ({spec.reference!r})"
        return ""

    def _bind_tick(self, config: ControllerConfig) -> None:
        """Load (build) the C tick of ``config`` and make it this controller's tick, keeping its history."""
        path, _ = load_tick(self.model, config, self.equations, self.dt, constraints=self.extra_constraints)
        tick = CompiledTick(path, self.model.nq, len(self.tau_max), len(self.posture_joints))
        old = self._ctick
        if old is not None:
            if old._memory.shape != tick._memory.shape:
                raise BipedSlideError("the new parameters change the C tick's sizes: construct a new controller")
            tick._memory[:] = old._memory  # the history (the same struct), then the new parameters
            params = tick.lib.bs_tick_set_params
            params.argtypes = [ctypes.c_void_p, ctypes.c_void_p]
            params(tick.state, ctypes.addressof(ctypes.c_void_p.in_dll(tick.lib, "bs_tick_default_params")))
        self._ctick = tick
        try:  # the same tick without ctypes' per-call cost (tick_python.c)
            self._c_python = tick.python_step(TickRecord, _MODE_NAMES, C_QP_STATUS)
            self.c_binding = "extension"
        except CodegenError as exc:
            self._c_python, self.c_binding = None, f"ctypes ({exc})"
        self._c_problems = {}
        for mode_, f in self.formulations.items():
            arrays = tick.qp_arrays(mode_, f.layout.n, f.n_eq, f.n_in)
            own = f.problem
            problem = QPProblem(*arrays[:9], variable_cost=own.variable_cost)
            self._c_problems[mode_] = (problem, arrays[9:])
        n_p, k = len(self.posture_joints), 15  # bs_tick_record's doubles: 15 scalars, then the arrays
        i_U = k + 3 * n_p
        i_fx = i_U + 1 + n_p
        self._c_slices = (
            slice(k, k + n_p), slice(k + n_p, k + 2 * n_p), slice(k + 2 * n_p, i_U),  # posture refs
            i_U, slice(i_U + 1, i_fx), i_fx, slice(i_fx + 2, i_fx + 2 + len(self.tau_max)),
        )  # fmt: skip

    @property
    def last_problem(self) -> QPProblem | None:
        """The QP of the last tick that reached the solver (its arrays are reused by the next tick)."""
        if self._c_ints is not None:
            return self._c_problems[C_MODES[self._c_ints[0]]][0]
        return self._last_problem

    @last_problem.setter
    def last_problem(self, value: QPProblem | None) -> None:
        self._c_ints = None
        self._last_problem = value

    @property
    def last_solution(self) -> QPSolution | None:
        """The solution of the last tick's QP (with the C backend, read from its buffers when asked)."""
        ints = self._c_ints
        if ints is not None:
            mode_, ok, status, iterations = C_MODES[ints[0]], ints[2] == 1, C_QP_STATUS[ints[3]], ints[4]
            problem, (x, duals, stats) = self._c_problems[mode_]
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
        return self._last_solution

    @last_solution.setter
    def last_solution(self, value: QPSolution | None) -> None:
        self._last_solution = value

    def _step_c(self, q, v, contact_force, t) -> tuple[np.ndarray, TickRecord]:
        """:meth:`step` in C: through the CPython extension when it takes the inputs as they are, else ctypes."""
        if self._c_python is not None:
            out = self._c_python(q, v, contact_force, t)
            if out is not None:
                tau, rec, ints = out
                if ints is not None:  # a QP was assembled (not an invalid input): last_problem, last_solution
                    self._c_ints = ints
                self.friction.mu = rec.mu_est  # the C estimator's state after the tick: friction.mu reads it
                return tau, rec
        return self._step_ctypes(q, v, contact_force, t)

    def native_tick(self) -> NativeTick | None:
        """This controller's C tick for a loop in C, or None (the Python backend, or no CPython extension).

        The loop calls ``function(state, inputs, tau, record)`` once per
        tick, as :meth:`step` would with the same inputs, and hands the
        records to :meth:`native_records`.
        """
        ct = self._ctick
        if ct is None or self._c_python is None:
            return None
        return NativeTick(
            function=ctypes.cast(ct._step, ctypes.c_void_p).value,
            state=ct.state,
            inputs=ct.inputs.ctypes.data,
            tau=ct.tau.ctypes.data,
            record_size=ct.record_nbytes,
        )

    def native_records(self, buffer: np.ndarray, count: int) -> list[TickRecord]:
        """The records of the first ``count`` ticks a C loop ran with :meth:`native_tick`, in order.

        ``buffer`` holds them, one ``NativeTick.record_size`` bytes after the
        other (a C-contiguous array of at least ``count`` records).  The
        controller then reads as after the last of them through :meth:`step`
        (``friction.mu``, :attr:`last_problem`, :attr:`last_solution`).
        """
        ct = self._ctick
        if ct is None or self._c_python is None:
            raise BipedSlideError("native_records needs the C tick through its extension (native_tick is None)")
        count = int(count)
        if count < 0 or not buffer.flags.c_contiguous or buffer.nbytes < count * ct.record_nbytes:
            raise BipedSlideError(
                f"buffer of {buffer.nbytes} bytes (contiguous: {buffer.flags.c_contiguous}) cannot hold "
                f"{count} records of {ct.record_nbytes} bytes"
            )
        records = ct.extension_records(self._c_python, buffer, count)
        if records:
            self.friction.mu = records[-1].mu_est
            ints = buffer.view(np.uint8)[: count * ct.record_nbytes].reshape(count, ct.record_nbytes)
            ints = ints[:, 8 * ct.record_doubles.size :].copy().view(np.int32)  # (count, 8)
            assembled = np.flatnonzero(ints[:, 3] != 3)  # a QP was assembled (not an invalid input)
            if assembled.size:
                self._c_ints = tuple(int(x) for x in ints[assembled[-1]])
        return records

    def _step_ctypes(self, q, v, contact_force, t) -> tuple[np.ndarray, TickRecord]:
        """:meth:`step` in C (bs_tick_step) through ctypes: one foreign call, the record read from its struct."""
        ct = self._ctick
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
        d = ct.record_doubles.tolist()
        i = ct.record_ints.tolist()  # mode, switched, qp_ok, qp_status, qp_iterations, fallback, flight, force_held
        if i[3] != 3:  # a QP was assembled (not an invalid input): mode, last_problem, last_solution read it
            self._c_ints = i
        self.friction.mu = d[2]  # the record's mu_est is the C estimator's state after the tick: friction.mu reads it
        s1, s2, s3, i_U, s_q, i_fx, s_tau = self._c_slices
        rec = TickRecord(
            d[0], _MODE_NAMES[i[0]], i[1] == 1, d[1], d[2], d[3], d[4], d[5], d[6], d[7], d[8], d[9], d[10], d[11],
            d[12], d[13], d[14], tuple(d[s1]), tuple(d[s2]), tuple(d[s3]), i[2] == 1, C_QP_STATUS[i[3]], i[4],
            i[5] == 1, d[i_U], tuple(d[s_q]), d[i_fx], d[i_fx + 1], tuple(d[s_tau]), i[6] == 1, i[7] == 1,
        )  # fmt: skip
        return ct.tau.copy(), rec

    def _equation_parameters(self, mode: Mode, equation: ConvergenceEquation) -> dict[str, float] | None:
        """The parameters the mode's equation is evaluated with (the friction one is refreshed each tick)."""
        values = dict(self.params(mode).parameters)
        role = mode_role(mode)
        own = [name for name in equation.parameters if name != equation.friction_parameter]
        missing = [name for name in own if name not in values]
        if missing:
            raise BipedSlideError(f"equation {equation.name!r} needs {role}.parameters {missing}")
        unknown = sorted(set(values) - set(own))
        if unknown:
            raise BipedSlideError(
                f"{role}.parameters {unknown} are not parameters of equation {equation.name!r} (it has {own})"
            )
        if equation.friction_parameter:
            values[equation.friction_parameter] = 0.0
        return {name: values[name] for name in equation.parameters} or None

    def _attach_compiled_qps(self, wanted: bool | None, explicit_force: bool) -> tuple[bool, str]:
        """Trace and compile each mode's QP assembly and attach it when possible; (in use, reason if not)."""
        self._force_maps: dict[Mode, tuple[np.ndarray, np.ndarray]] = {}
        self._qp_inputs: dict[Mode, _QPInputs] = {}
        self._untraced: Constraint | None = None  # the constraint the assembly could not trace, if one
        if wanted is False:
            return False, "compiled_qp=False"
        reason = ""
        if explicit_force:
            reason = "the explicit-force form has no compiled assembly"
        elif self.provider.kind != "compiled":
            reason = f"the terms are not compiled (provider {self.provider.kind!r})"
        if not reason:
            try:
                functions = qp_functions(self.model, self.equations, self.formulations)
                library = load_controller_library(self.model, functions)
                for mode_, formulation in self.formulations.items():
                    function = library[qp_function_name(mode_.value)]
                    formulation.attach_compiled(function)
                    out = function.named
                    self._force_maps[mode_] = (out["S"], out["s0"][:, 0])  # F = S qdd + s0, refreshed by each call
                    names = qp_parameter_names(len(self.model.posture_joints), self.equations.role(mode_role(mode_)))
                    self._qp_inputs[mode_] = self._qp_slots(names, self._eq_params[mode_])
            except (CodegenError, ValueError) as exc:
                reason = str(exc)
                self._untraced = getattr(exc, "constraint", None)
        if reason:
            if wanted:
                raise BipedSlideError(f"compiled QP assembly requested but unavailable: {reason}")
            for formulation in self.formulations.values():
                formulation.detach_compiled()
            has_extra = any(self.extra_constraints.values())
            if has_extra and not explicit_force and self.provider.kind == "compiled":
                warnings.warn(
                    f"the QP's constraints cannot be compiled, so the controller assembles them in NumPy: {reason}",
                    RuntimeWarning,
                    stacklevel=3,
                )
            return False, reason
        return True, ""

    @staticmethod
    def _qp_slots(names: tuple[str, ...], eq_params: dict[str, float] | None) -> _QPInputs:
        """Where each per-tick number goes in a compiled QP function's ``p`` (looked up once, by name)."""
        index = {name: k for k, name in enumerate(names)}
        posture = [index[n] for n in names if n.startswith("posture_ddot_ref[")]
        own = {n.removeprefix("equation."): index[n] for n in names if n.startswith("equation.")}
        return _QPInputs(
            mu=index["mu"],
            U_task_ref=index["U_task_ref"],
            posture=slice(posture[0], posture[-1] + 1),
            alpha_min=index["alpha_min"],
            alpha_max=index["alpha_max"],
            equation=tuple((k, (eq_params or {})[name]) for name, k in own.items()),
        )

    @property
    def config(self) -> ControllerConfig:
        """The parameters; assigning new ones (``dataclasses.replace`` of the old) takes effect at the next tick."""
        return self._config

    @config.setter
    def config(self, config: ControllerConfig) -> None:
        if getattr(self, "_config", None) is not None:  # the QP's rows were built from the first config
            self._check_same_rows(config)
        if self._ctick is not None:  # the C tick bakes its parameters in: the new ones' tick, the same history
            self._bind_tick(config)
        self._config = config
        self._mode_params = {mode_: mode_params(config, mode_) for mode_ in Mode}
        # the stopping phase runs the standing PD: its fastest U rate plans the shift
        self._stop_rate = saturated_rate(self._mode_params[Mode.STOPPING].pd_U)
        self._plans_capture = plans_capture(config)
        if getattr(self, "preview", None) is not None:  # after construction: the estimators take the new values
            self._retune_estimators(config)

    def _retune_estimators(self, config: ControllerConfig) -> None:
        """The friction estimate, the switch, the ground estimate, the reversal blend and the preview with the
        parameters of ``config``, each keeping its state (as the C tick's bs_tick_set_params does)."""
        self.friction.set_params(config.friction)
        self.ground.set_params(config.ground)
        self.switch.params = config.switch
        self.reversal.params = config.stopping
        self.preview.duration = config.ground.preview_duration
        self.landing.set_params(config.flight)

    def _check_same_rows(self, config: ControllerConfig) -> None:
        old = self._config
        for role in ("sliding", "standing"):
            a, b = getattr(old, role), getattr(config, role)
            if (a.equation, a.parameters, a.constraints, a.qp.rho_U, a.qp.rho_q) != (
                b.equation,
                b.parameters,
                b.constraints,
                b.qp.rho_U,
                b.qp.rho_q,
            ):
                raise BipedSlideError(
                    f"{role}: a new equation, its parameters, constraints or task weights need a new controller"
                )
        if (old.limits, old.solver, old.backend, old.contact) != (
            config.limits,
            config.solver,
            config.backend,
            config.contact,
        ):
            raise BipedSlideError("new limits, solver, backend or contact model need a new controller")

    def params(self, mode: Mode) -> ModeParams:
        """The parameter set of a mode: Table 2 sliding, Table 3 stopping and standing."""
        return mode_params(self.config, mode)

    @property
    def mode(self) -> Mode:
        """The current mode."""
        if self._ctick is not None:
            return C_MODES[self._ctick.lib.bs_tick_mode(self._ctick.state)]
        return self.switch.mode

    def set_ground_map(self, kinks: Sequence[tuple[float, float, float]] | None) -> None:
        """Give the controller the ground ahead: the slope changes (x [m], angle before, angle after [rad]).

        With ``ground.preview_duration`` > 0 the sliding target turns around each slope change instead of after
        it (:class:`~biped_slide.controller.preview.SlopePreview`); :attr:`Terrain.kinks
        <biped_slide.sim.terrain.Terrain.kinks>` is such a map.  None or empty: no map.  A reset keeps the map.

        Raises
        ------
        BipedSlideError
            For a bad map (a kink not finite, an angle beyond +-90 degrees, two at one x, more than
            :data:`~biped_slide.controller.preview.MAP_MAX`), naming it.
        """
        try:
            self.preview.set_map(kinks)
        except (TypeError, ValueError) as exc:
            raise BipedSlideError(f"bad ground map: {exc}") from None
        if self._ctick is not None:
            self._ctick.set_ground_map(self.preview.kinks)

    def reset(self, mode: Mode = Mode.SLIDING, mu: float | None = None) -> None:
        """Forget the history (filter, switch, last torque, previous U error)."""
        self.friction.reset(mu)
        self.ground.reset()
        self.reversal.reset()
        self.preview.reset()
        self.landing.reset()
        self.switch.reset(mode)
        self._u_error_prev = math.inf
        self._tau_last = np.zeros(len(self.tau_max))
        self._contact_seen = False
        self._force_last = np.zeros(2)
        self._torso_integral = 0.0
        self._U_prev: float | None = None
        self._parameter_rate.reset()
        self.last_problem = None
        self.last_solution = None
        if self._ctick is not None:
            self._ctick.reset(mode, mu)

    # ------------------------------------------------------------------ tick
    def _fallback(self, t: float, status: str) -> tuple[np.ndarray, TickRecord]:
        """The safe answer to an unusable input: the last good torque, clipped."""
        tau = np.clip(self._tau_last, -self.tau_max, self.tau_max)
        values = {f.name: _NAN for f in fields(TickRecord)}
        values.update(
            t=t,
            mode=self.mode.value,
            switched=False,
            mu_est=self.friction.mu,
            mu_equation=_NAN,
            posture_ref=tuple(self.posture_references.tolist()),
            posture_dot_ref=(_NAN,) * len(self.posture_joints),
            posture_ddot_ref=(_NAN,) * len(self.posture_joints),
            slack_posture=(_NAN,) * len(self.posture_joints),
            qp_ok=False,
            qp_status=status,
            qp_iterations=0,
            fallback=True,
            tau=tuple(tau.tolist()),
            flight=False,
            force_held=False,
        )
        return tau, TickRecord(**values)

    def step(
        self,
        q: np.ndarray,
        v: np.ndarray,
        contact_force: np.ndarray,
        t: float,
        marks: list[int] | None = None,
    ) -> tuple[np.ndarray, TickRecord]:
        """One control tick.

        Parameters
        ----------
        q, v : numpy.ndarray
            Configuration and velocity (nq each).
        contact_force : numpy.ndarray
            Measured contact force [F_x, F_y] on the robot, N.
        t : float
            Time, s.
        marks : list of int, optional
            If given, ``time.perf_counter_ns()`` is appended at the start and
            after each stage of :data:`STAGE_MARKS`, for the benchmarks; the
            result does not depend on it.

        Returns
        -------
        tau : numpy.ndarray
            Joint torques of the actuated joints (the robot description's order),
            N m (N for a prismatic joint), always finite and within limits.
        record : TickRecord
        """
        if self._ctick is not None:
            if marks is not None:
                raise BipedSlideError("stage marks time the Python tick: use a controller of backend='python'")
            return self._step_c(q, v, contact_force, t)
        if marks is not None:
            marks.append(_ns())
        try:
            q = np.asarray(q, dtype=float).reshape(self.model.nq)
            v = np.asarray(v, dtype=float).reshape(self.model.nq)
            force = np.asarray(contact_force, dtype=float).reshape(2)
            t = float(t)
        except (TypeError, ValueError):
            return self._fallback(_NAN, "invalid_input")
        if not (math.isfinite(t) and np.isfinite(q).all() and np.isfinite(v).all()):
            return self._fallback(t, "invalid_input")

        m = self.model
        cfg = self._config
        terms = self._model_terms(q, v)
        J_rel = terms.J_com_rel
        foot_speed = float(terms.J_pc[0] @ v)
        com_speed = foot_speed + float(J_rel[0] @ v[N_BASE:])  # the CoM's horizontal velocity
        if marks is not None:
            marks.append(_ns())
        force_held = not (math.isfinite(force[0]) and math.isfinite(force[1]))
        if force_held:  # a lost sample: the last finite force stands in (the estimate holds, no false flight)
            force = self._force_last
            mu_est = self.friction.mu
        else:
            self._force_last = force.copy()
            mu_est = self.friction.update(force[0], force[1])
        # Flight: no contact force although the foot has touched the ground before
        # (the first tick of a run has no measurement yet).
        in_contact = force[1] > cfg.flight.fy_max
        flight = self._contact_seen and not in_contact
        self._contact_seen = self._contact_seen or in_contact
        # The contact force decelerates the robot by mu* F_y / m against its motion (slope
        # included: F_x is the whole horizontal force), and F_y averages m g over a slide; the
        # measured F_y carries the controller's own transients (tens of percent over ~10 ms),
        # which made the prediction, and the mode, flip every tick.  Negative: it speeds up.
        decel = mu_est * m.gravity if foot_speed >= 0.0 else -mu_est * m.gravity
        self.ground.update(foot_speed, float(terms.J_pc[1] @ v), mu_est, in_contact)
        can_stick = self.ground.can_stick
        stopping = self.switch.mode is Mode.STOPPING
        y_com = float(terms.com_rel[1])
        duration = planned_duration(cfg.stopping, mu_est, y_com, m.gravity, self._stop_rate)
        prepare = should_prepare_stop(cfg.stopping, foot_speed, decel, stopping, com_speed, duration)
        capture = math.nan  # the CoM's rate towards the foot that captures the stop (stopping.capture_rate)
        if self._plans_capture and self.switch.mode is not Mode.STANDING:  # standing reads neither it nor prepare
            x_com, Lc = float(terms.com_rel[0]), float(terms.Lc)
            capture = capture_rate(cfg.stopping, x_com, Lc, com_speed, mu_est, y_com, m.total_mass, m.gravity)
            # a slide that the plan must already shift at the standing PD's rate: stop now
            prepare = prepare or (not stopping and abs(capture) >= self._stop_rate)
        prepare = can_stick and prepare
        switched = self.switch.update(foot_speed, t, prepare, can_stick)
        if switched:
            self._u_error_prev = math.inf
            self._torso_integral = 0.0
            self._parameter_rate.reset()
        mode = self.switch.mode
        p = self._mode_params[mode]
        fr = cfg.friction
        sliding_contact = self._sliding_contact[mode]
        mu_used = mu_est if sliding_contact else standing_friction(fr, self.ground.read)
        if marks is not None:
            marks.append(_ns())

        qp_, dqp = q[N_BASE:], v[N_BASE:]
        eq_params = self._eq_params[mode]
        eq_tracked = True  # eq holds the tracked target's equation (mu_equation) after the QP
        friction_parameter = self._friction_parameter[mode]
        mu_equation = mu_used
        if mode is Mode.SLIDING and friction_parameter is not None:
            accel = -mu_est * m.gravity  # the CoM's, F_x / m with F_y ~ m g
            mu_after = self.ground.mu_star_after(com_speed)
            blended = self.reversal.update(t, com_speed, foot_speed, accel, mu_est, mu_after, can_stick)
            if blended is not None:  # a slide about to turn, or just turned: the balance line turns smoothly
                mu_equation = blended
                self.preview.reset()
            elif self.preview.kinks:  # a slope change of the ground map ahead or just crossed: the same
                previewed = self.preview.update(t, float(terms.p_c[0]), com_speed, mu_est, self.ground.mu)
                if previewed is not None:
                    mu_equation = previewed
        else:
            if self.reversal.active:
                self.reversal.reset()
            if self.preview.active:
                self.preview.reset()
        if friction_parameter is not None:
            eq_params[friction_parameter] = mu_equation
        eq = self._eq_terms[mode](qp_, dqp, eq_params)
        E, U = eq.E, eq.U
        first_order = self._first_order[mode]
        if first_order:  # U(q, qd): its rate from the last tick (the task is tracked in velocity)
            U_dot = 0.0 if switched or self._U_prev is None else (U - self._U_prev) / self.dt
            self._U_prev = U
        else:
            U_dot = float(eq.J_U @ dqp)
            if self._rate_applies[mode]:  # + the part from the friction parameter (time constant 0: the paper's)
                U_dot += self._parameter_rate.update(U, U_dot, p.parameter_rate_time_constant, flight)
        if marks is not None:
            marks.append(_ns())

        beta_E, beta_U = torso_recovery_coefficient(E, self._u_error_prev, p.torso)
        coefficient = beta_E * beta_U
        theta, thetadot = q[N_BASE], v[N_BASE]
        delta_U = equilibrium_offset(theta, thetadot, coefficient, p.torso, self._torso_integral)
        self._torso_integral = torso_integral(self._torso_integral, theta, coefficient, p.torso, self.dt, thetadot)
        U_ref = -p.epsilon * E - delta_U
        if mode is Mode.STOPPING:
            U_ref = paced_target(cfg.stopping, U_ref, mu_est, y_com, com_speed, foot_speed, decel, duration)
        self._u_error_prev = U_ref - U
        if marks is not None:
            marks.append(_ns())

        if mode is Mode.STOPPING and abs(capture) > self._stop_rate:  # U_st = -x_com: the CoM at the planned rate
            U_dot_ref = -capture
            U_ddot_ref = cfg.stopping.capture_max_accel * clamp((U_dot_ref - U_dot) / p.pd_U.delta_xdot, -1.0, 1.0)
        else:
            U_dot_ref, U_ddot_ref = saturated_pd(U_ref, U, U_dot, p.pd_U)
        task_ref = U_ddot_ref  # the equilibrium task's reference: Udd_ref (Eqs. 36-37) ...
        if first_order:  # ... or Ud_ref (Eq. 36) for an equilibrium variable with a velocity term
            task_ref, U_ddot_ref = U_dot_ref, _NAN
        posture_dot_ref, posture_ddot_ref = [], []
        for j, ref in zip(self.posture_joints, self._posture_refs, strict=True):
            xd, xdd = saturated_pd(ref, q[j], v[j], p.pd_posture)
            posture_dot_ref.append(xd)
            posture_ddot_ref.append(xdd)
        if marks is not None:
            marks.append(_ns())

        formulation = self.formulations[mode]
        compiled = formulation.compiled
        if compiled is not None:
            q_in, v_in, p_in = compiled.inputs
            slots = self._qp_inputs[mode]
            q_in[:] = q
            v_in[:] = v
            p_in[slots.mu] = mu_used
            p_in[slots.U_task_ref] = task_ref
            p_in[slots.posture] = posture_ddot_ref
            p_in[slots.alpha_min] = p.qp.alpha_min
            p_in[slots.alpha_max] = p.qp.alpha_max
            for k, value in slots.equation:
                p_in[k] = value
            compiled.call_raw()
            problem = formulation.problem
        else:
            ctx = self.ctx
            if mu_equation != mu_used:  # the QP's rows keep the contact's friction (as the compiled assembly does)
                eq_params[friction_parameter] = mu_used
                eq = self._eq_terms[mode](qp_, dqp, eq_params)  # (the provider's buffers: the tracked one is gone)
                eq_tracked = False
            ctx.set_terms(terms, eq)
            ctx.q, ctx.v = q, v
            ctx.U_ddot_ref = task_ref
            ctx.posture_ddot_ref[:] = posture_ddot_ref
            ctx.mu, ctx.alpha_min, ctx.alpha_max = mu_used, p.qp.alpha_min, p.qp.alpha_max
            problem = formulation.assemble(ctx)
        if marks is not None:
            marks.append(_ns())
        sol = self.solvers[mode].solve(problem)
        self.last_problem, self.last_solution = problem, sol
        if marks is not None:
            marks.append(_ns())
        lay = formulation.layout
        if sol.ok:
            x = sol.x
            tau = np.minimum(np.maximum(x[lay.tau], self._neg_tau_max), self.tau_max)
            if lay.force is not None:
                fx_pred, fy_pred = x[lay.force]
            elif compiled is not None:
                S, s0 = self._force_maps[mode]
                fx_pred, fy_pred = S @ x[lay.qdd] + s0
            else:
                S, s0 = self.ctx.force_map(not sliding_contact, self._rolling[mode])
                fx_pred, fy_pred = S @ x[lay.qdd] + s0
            self._tau_last = tau
            i_U, i_q = self._slacks[mode]
            slack_U, slack_posture = float(x[i_U.start]), tuple(x[i_q].tolist())
        else:
            tau = np.clip(self._tau_last, -self.tau_max, self.tau_max)
            fx_pred = fy_pred = slack_U = _NAN
            slack_posture = (_NAN,) * len(self.posture_joints)
        if flight:  # no contact: the landing law, or zero torque
            if cfg.flight.landing:
                if not eq_tracked:  # the law follows the tracked target's equation, not the QP rows' (mu_used)
                    eq_params[friction_parameter] = mu_equation
                    eq = self._eq_terms[mode](qp_, dqp, eq_params)
                tau = self.landing.torque(terms, eq, dqp, task_ref, self.ctx.B, self.tau_max)
            else:
                tau = np.zeros_like(tau)
        elif self.landing.ticks:
            self.landing.reset()
        rec = TickRecord(
            t=t,
            mode=mode.value,
            switched=switched,
            foot_speed=foot_speed,
            mu_est=mu_est,
            mu_used=mu_used,
            mu_equation=mu_equation,
            E=E,
            U=U,
            U_dot=U_dot,
            U_ref=U_ref,
            delta_U=delta_U,
            beta_E=beta_E,
            beta_U=beta_U,
            torso_coefficient=coefficient,
            U_dot_ref=U_dot_ref,
            U_ddot_ref=U_ddot_ref,
            posture_ref=self._posture_ref_tuple,
            posture_dot_ref=tuple(posture_dot_ref),
            posture_ddot_ref=tuple(posture_ddot_ref),
            qp_ok=sol.ok,
            qp_status=sol.status,
            qp_iterations=sol.iterations,
            fallback=not sol.ok,
            slack_U=slack_U,
            slack_posture=slack_posture,
            fx_pred=float(fx_pred),
            fy_pred=float(fy_pred),
            tau=tuple(tau.tolist()),
            flight=flight,
            force_held=force_held,
        )
        if marks is not None:
            marks.append(_ns())
        return tau, rec
