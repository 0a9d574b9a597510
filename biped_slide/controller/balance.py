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
from biped_slide.controller.ctick import CompiledTick, load_tick, record_spec, tick_support
from biped_slide.controller.formulation import Constraint, Formulation, QPContext, QPProblem, rolling_contact
from biped_slide.controller.friction import MODE_CODES, FrictionEstimator
from biped_slide.controller.law import (
    Output,
    QPResult,
    RobotConstants,
    TickInputs,
    flight_target_torque,
    forget_preview,
    initial_state,
    law_parameters,
    tick_fallback,
    tick_output,
    tick_targets,
)
from biped_slide.controller.law_codegen import law_structure, stages_of
from biped_slide.controller.modes import (
    Mode,
    mode_constraints,
    mode_formulations,
    mode_params,
    mode_role,
    standing_contact,
    torque_limits,
)
from biped_slide.controller.preview import GroundMap, SlopePreview
from biped_slide.controller.solvers import QPSolution, QPSolver, failed_solution, make_solver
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
_RECORD_FIELDS = tuple(f.name for f in fields(TickRecord))
_ns = time.perf_counter_ns

#: What lies between consecutive ``marks`` of :meth:`BalanceController.step`.
STAGE_MARKS = (
    "model_terms",  # input checks, the model terms
    "law_targets",  # the law up to the QP (law.tick_targets): mu*, the switch, the equation, torso, PDs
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
        # the law (biped_slide.controller.law): its parameters, what is fixed, its stages, its state
        self._robot = RobotConstants(dt, m.gravity, m.total_mass, tuple(m.torque_limits.tolist()),
                                     tuple(self._posture_refs))  # fmt: skip
        self._law_params = law_parameters(self.config, self._robot)
        self._structure = law_structure(m, self.config, self.equations)
        self._stages = stages_of(self.config)
        self._nan_tau = (_NAN,) * n_act
        self._zero_tau = [0.0] * n_act
        #: mu* after the last tick (``friction.mu``), with either backend.
        self.friction = FrictionEstimator(self.config.friction, m.total_mass, m.gravity, dt)
        #: The ground map (``set_ground_map``).
        self.preview = SlopePreview(self.config.ground.preview_duration)
        self._ground_map = GroundMap.of(())
        self.state = initial_state(self._law_params, self._structure)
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
        """Load (build) the C tick of ``config`` and make it this controller's tick.

        The library holds no parameter's value: the law's parameters (the layout of ``bs_tick_params``) are given
        at run time, so a new config of the same robot, equations and constraints reuses the build."""
        path, sources = load_tick(self.model, config, self.equations, self.dt, constraints=self.extra_constraints)
        values = sources.layouts.params.values(law_parameters(config, self._robot))
        self._c_layouts = sources.layouts
        tick = CompiledTick(path, sources.layouts, values, self.model.nq, len(self.tau_max))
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
        self._c_record_spec = record_spec(sources.layouts.record, TickRecord)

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
        info = self._c_ints
        if info is not None:
            mode_, ok, status, iterations = C_MODES[info[0]], info[1] == 1, C_QP_STATUS[info[2]], info[3]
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
                tau, rec, info = out
                if info is not None:  # a QP was assembled (not an invalid input): last_problem, last_solution
                    self._c_ints = info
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
            rows = buffer.view(np.float64)[: count * ct.record.size].reshape(count, ct.record.size)
            info = rows[:, list(ct.info_offsets)]  # mode, qp_ok, qp_status, qp_iterations
            assembled = np.flatnonzero(info[:, 2] != 3)  # a QP was assembled (not an invalid input)
            if assembled.size:
                self._c_ints = tuple(int(x) for x in info[assembled[-1]])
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
        d = ct.record.tolist()
        info = tuple(int(d[k]) for k in ct.info_offsets)  # mode, qp_ok, qp_status, qp_iterations
        if info[2] != 3:  # a QP was assembled (not an invalid input): mode, last_problem, last_solution read it
            self._c_ints = info
        values = []
        for (kind, offset, size), name in zip(self._c_record_spec, _RECORD_FIELDS, strict=True):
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
            del name
        rec = TickRecord(*values)
        self.friction.mu = rec.mu_est  # the record's mu_est is the C estimator's state after the tick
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
        if self._ctick is not None:  # the C tick takes the new parameters at run time, keeping its history
            self._ctick.set_params(self._c_layouts.params.values(law_parameters(config, self._robot)))
        self._config = config
        self._mode_params = {mode_: mode_params(config, mode_) for mode_ in Mode}
        if getattr(self, "_robot", None) is not None:  # after construction: the law takes the new values
            self._law_params = law_parameters(config, self._robot)
            self.friction.set_params(config.friction)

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
        return MODE_CODES[int(self.state.mode)]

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
        self._ground_map = GroundMap.of(self.preview.kinks)
        self.state = forget_preview(self.state)
        if self._ctick is not None:
            self._ctick.set_ground_map(self.preview.kinks)

    def reset(self, mode: Mode = Mode.SLIDING, mu: float | None = None) -> None:
        """Forget the history (filter, switch, last torque, previous U error)."""
        self.state = initial_state(self._law_params, self._structure, float(MODE_CODES.index(mode)), mu)
        self.friction.reset(mu)
        self.last_problem = None
        self.last_solution = None
        if self._ctick is not None:
            self._ctick.reset(mode, mu)

    # ------------------------------------------------------------------ tick
    def _record(self, out: Output) -> TickRecord:
        """The TickRecord of the law's output (the mode's name, Python's bools and tuples)."""
        return TickRecord(
            out.t, MODE_CODES[int(out.mode)].value, bool(out.switched), out.foot_speed, out.mu_est, out.mu_used,
            out.mu_equation, out.E, out.U, out.U_dot, out.U_ref, out.delta_U, out.beta_E, out.beta_U,
            out.torso_coefficient, out.U_dot_ref, out.U_ddot_ref, self._posture_ref_tuple, out.posture_dot_ref,
            out.posture_ddot_ref, bool(out.qp_ok), out.qp_status, int(out.qp_iterations), bool(out.fallback),
            out.slack_U, tuple(out.slack_posture), out.fx_pred, out.fy_pred, out.tau, bool(out.flight),
            bool(out.force_held),
        )  # fmt: skip

    def _fallback(self, t: float, status: str) -> tuple[np.ndarray, TickRecord]:
        """The safe answer to an unusable input: the last good torque, clipped (:func:`~.law.tick_fallback`)."""
        out = tick_fallback(self._law_params, self.state, t, status)
        return np.array(out.tau, dtype=float), self._record(out)

    def _equation(self, mode_code: float, mu_equation: float) -> tuple[float, float, np.ndarray]:
        """The law's equation call: the mode's equation at this tick's (q_p, qd_p) and friction parameter."""
        mode = MODE_CODES[int(mode_code)]
        params = self._eq_params[mode]
        friction_parameter = self._friction_parameter[mode]
        if friction_parameter is not None:
            params[friction_parameter] = mu_equation
        eq = self._eq_terms[mode](self._qp_now, self._dqp_now, params)
        self._eq_now = eq
        return eq.E, eq.U, eq.J_U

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

        P = self._law_params
        terms = self._model_terms(q, v)
        qp_, dqp = q[N_BASE:], v[N_BASE:]
        self._qp_now, self._dqp_now = qp_, dqp
        if marks is not None:
            marks.append(_ns())
        inputs = TickInputs(t, (float(force[0]), float(force[1])), q, v, terms.p_c, terms.J_pc, terms.com_rel,
                            terms.J_com_rel, float(terms.Lc))  # fmt: skip
        state, T = tick_targets(P, self.state, self._ground_map, inputs, self._structure, self._equation, self._stages)
        mode = MODE_CODES[int(T.mode)]
        mu_used, task_ref = T.mu_used, T.task_ref
        if marks is not None:
            marks.append(_ns())

        formulation = self.formulations[mode]
        compiled = formulation.compiled
        eq = self._eq_now  # the tracked target's equation (mu_equation)
        eq_tracked = True
        if compiled is not None:
            q_in, v_in, p_in = compiled.inputs
            slots = self._qp_inputs[mode]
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
            ctx = self.ctx
            friction_parameter = self._friction_parameter[mode]
            if T.mu_equation != mu_used:  # the QP's rows keep the contact's friction (as the compiled assembly does)
                eq_params = self._eq_params[mode]
                eq_params[friction_parameter] = mu_used
                eq = self._eq_terms[mode](qp_, dqp, eq_params)  # (the provider's buffers: the tracked one is gone)
                eq_tracked = False
            ctx.set_terms(terms, eq)
            ctx.q, ctx.v = q, v
            ctx.U_ddot_ref = task_ref
            ctx.posture_ddot_ref[:] = T.posture_ddot_ref
            ctx.mu, ctx.alpha_min, ctx.alpha_max = mu_used, T.alpha_min, T.alpha_max
            problem = formulation.assemble(ctx)
        if marks is not None:
            marks.append(_ns())
        sol = self.solvers[mode].solve(problem)
        self.last_problem, self.last_solution = problem, sol
        if marks is not None:
            marks.append(_ns())
        lay = formulation.layout
        n_posture = len(self.posture_joints)
        if sol.ok:
            x = sol.x
            if lay.force is not None:
                fx_pred, fy_pred = x[lay.force]
            elif compiled is not None:
                S, s0 = self._force_maps[mode]
                fx_pred, fy_pred = S @ x[lay.qdd] + s0
            else:
                S, s0 = self.ctx.force_map(not self._sliding_contact[mode], self._rolling[mode])
                fx_pred, fy_pred = S @ x[lay.qdd] + s0
            i_U, i_q = self._slacks[mode]
            result = QPResult(True, sol.status, sol.iterations, x[lay.tau].tolist(), float(x[i_U.start]),
                              x[i_q].tolist(), float(fx_pred), float(fy_pred))  # fmt: skip
        else:
            result = QPResult(False, sol.status, sol.iterations, self._nan_tau, _NAN, (_NAN,) * n_posture, _NAN,
                              _NAN)  # fmt: skip
        flight_tau = self._zero_tau
        if T.landing:  # no contact: the landing law
            if not eq_tracked:  # the law follows the tracked target's equation, not the QP rows' (mu_used)
                self._equation(T.mode, T.mu_equation)
                eq = self._eq_now
            flight = {"D": terms.D, "h": terms.Cv + terms.G, "task_row": eq.task_row, "task_drift": eq.task_drift,
                      "J_y": terms.J_com_rel[1], "drift_y": terms.com_rel_drift[1], "y": float(terms.com_rel[1])}
            flight_tau = flight_target_torque(P, state, T, flight, self.ctx.B, v, self._stages)
        self.state, out = tick_output(P, state, T, result, flight_tau)
        self.friction.mu = out.mu_est
        rec = self._record(out)
        tau = np.array(out.tau, dtype=float)
        if marks is not None:
            marks.append(_ns())
        return tau, rec
