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

import math
import warnings
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from biped_slide.config import ControllerConfig, ModeParams, load_config
from biped_slide.controller.compiled_qp import (
    load_controller_library,
    qp_function_name,
    qp_functions,
    qp_parameter_names,
)
from biped_slide.controller.ctick import CompiledTick, tick_support
from biped_slide.controller.formulation import Constraint, Formulation, QPContext, QPProblem, rolling_contact
from biped_slide.controller.friction import FrictionEstimator
from biped_slide.controller.law import TickState, law_parameters, robot_constants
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
from biped_slide.controller.preview import SlopePreview
from biped_slide.controller.record import NativeTick, TickRecord
from biped_slide.controller.solvers import QPSolution, QPSolver, make_solver
from biped_slide.controller.tick_backends import CTick, PythonTick, TickBackend
from biped_slide.convergence import ConvergenceEquation
from biped_slide.equations import ModeEquations, resolve_mode_equations
from biped_slide.errors import BipedSlideError, CodegenError
from biped_slide.model import BipedModel
from biped_slide.providers import compiled_provider
from biped_slide.terms import TermProvider


@dataclass(frozen=True)
class _QPInputs:
    """Indices of the per-tick numbers in a compiled QP function's input ``p`` (and the equation's constants)."""

    mu: int
    U_task_ref: int
    posture: slice
    alpha_min: int
    alpha_max: int
    equation: tuple[tuple[int, float], ...]


_NAN = float("nan")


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
        self._tick: TickBackend | None = None
        self.model = model or BipedModel()
        self.config = config or load_config()
        if not (math.isfinite(dt) and dt > 0.0):
            raise BipedSlideError(f"dt must be a positive number of seconds, got {dt!r}")
        self.dt = dt
        m = self.model
        n_act = m.actuation_matrix().shape[1]
        self.tau_max = torque_limits(m, self.config)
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
        self._robot = robot_constants(m, dt)
        self._law_params = law_parameters(self.config, self._robot)
        self._structure = law_structure(m, self.config, self.equations)
        self._stages = stages_of(self.config)
        #: mu* after the last tick (``friction.mu``), with either backend.
        self.friction = FrictionEstimator(self.config.friction, m.total_mass, m.gravity, dt)
        #: The ground map (``set_ground_map``).
        self.preview = SlopePreview(self.config.ground.preview_duration)
        self.backend, self.backend_reason = self._attach_backend(backend, explicit_force)
        self.reset(mode)

    # ------------------------------------------------------------ C backend
    def _attach_backend(self, wanted: str | None, explicit_force: bool) -> tuple[str, str]:
        """Build and bind the C tick when asked or possible; (backend, why not C)."""
        from biped_slide.config import BACKEND_NAMES

        choice = self._config.backend if wanted is None else wanted
        if choice not in BACKEND_NAMES:
            raise BipedSlideError(f"backend must be one of {list(BACKEND_NAMES)}, got {choice!r}")
        self._tick = PythonTick(self, self._law_params)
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
                self._tick = CTick(self, self._law_params)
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

    # ---------------------------------------------------------------- the backend
    @property
    def tick(self) -> TickBackend:
        """Where :meth:`step` runs (:mod:`biped_slide.controller.tick_backends`): its state, its parameters."""
        return self._tick

    @property
    def state(self) -> TickState | None:
        """The law's state after the last tick (the Python backend's; None with the C backend, whose state is the
        C struct ``bs_tick_state``: ``tick.compiled.law_state()``)."""
        return getattr(self._tick, "state", None)

    @property
    def _ctick(self) -> CompiledTick | None:
        return self._tick.compiled if isinstance(self._tick, CTick) else None

    @property
    def _c_layouts(self):
        return self._tick.layouts if isinstance(self._tick, CTick) else None

    @property
    def c_binding(self) -> str:
        """How the C tick is called: "extension" (tick_python.c), or "ctypes (why not the extension)"; '' in Python."""
        return self._tick.binding if isinstance(self._tick, CTick) else ""

    @property
    def last_problem(self) -> QPProblem | None:
        """The QP of the last tick that reached the solver (its arrays are reused by the next tick)."""
        return self._tick.last_problem

    @property
    def last_solution(self) -> QPSolution | None:
        """The solution of the last tick's QP (with the C backend, read from its buffers when asked)."""
        return self._tick.last_solution

    def native_tick(self) -> NativeTick | None:
        """This controller's C tick for a loop in C, or None (the Python backend, or no CPython extension).

        The loop calls ``function(state, inputs, tau, record)`` once per
        tick, as :meth:`step` would with the same inputs, and hands the
        records to :meth:`native_records`.
        """
        return self._tick.native_tick() if isinstance(self._tick, CTick) else None

    def native_records(self, buffer: np.ndarray, count: int) -> list[TickRecord]:
        """The records of the first ``count`` ticks a C loop ran with :meth:`native_tick`, in order.

        ``buffer`` holds them, one ``NativeTick.record_size`` bytes after the
        other (a C-contiguous array of at least ``count`` records).  The
        controller then reads as after the last of them through :meth:`step`
        (``friction.mu``, :attr:`last_problem`, :attr:`last_solution`).
        """
        if not isinstance(self._tick, CTick):
            raise BipedSlideError("native_records needs the C tick through its extension (native_tick is None)")
        records = self._tick.native_records(buffer, count)
        self.friction.mu = self._tick.mu
        return records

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
        self._config = config
        self._mode_params = {mode_: mode_params(config, mode_) for mode_ in Mode}
        if getattr(self, "_tick", None) is not None:  # after construction: the law takes the new values at once
            self._law_params = law_parameters(config, self._robot)
            self._tick.set_params(self._law_params)  # (the C tick at run time, keeping its history)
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
        return self._tick.mode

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
        self._tick.set_ground_map(self.preview.kinks)

    def reset(self, mode: Mode = Mode.SLIDING, mu: float | None = None) -> None:
        """Forget the history (filter, switch, last torque, previous U error); the ground map is kept."""
        self._tick.reset(mode, mu)
        self.friction.reset(mu)

    # ------------------------------------------------------------------ tick
    def step(
        self,
        q: np.ndarray,
        v: np.ndarray,
        contact_force: np.ndarray,
        t: float,
        marks: list[int] | None = None,
    ) -> tuple[np.ndarray, TickRecord]:
        """One control tick (:mod:`biped_slide.controller.law`, in this controller's backend).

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
            after each stage of :data:`~biped_slide.controller.tick_backends.STAGE_MARKS`, for the benchmarks
            (the Python backend); the result does not depend on it.

        Returns
        -------
        tau : numpy.ndarray
            Joint torques of the actuated joints (the robot description's order),
            N m (N for a prismatic joint), always finite and within limits.
        record : TickRecord
        """
        tau, rec = self._tick.step(q, v, contact_force, t, marks)
        self.friction.mu = rec.mu_est  # mu* after the tick (the estimate holds over an invalid input)
        return tau, rec
