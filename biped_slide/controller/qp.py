"""The whole-body QP of Section 3 (Eqs. 28-35, 39-51) as small constraint objects.

The optimisation variable is u = [qdd, tau, (F), delta_U, delta_q]:

* the paper's **eliminated** form (Eqs. 39-47) substitutes the contact force
  F = m [-mu; 1] (J_y qdd_p + Jdot_y qd_p + g) (sliding) or
  F = m [J_x qdd_p + Jdot_x qd_p; J_y qdd_p + Jdot_y qd_p + g] (standing) into
  Eq. (38), so u = [qdd, tau, delta_U, delta_q] (Eq. 28);
* the **explicit-force** form keeps F as two variables and adds the contact
  rows the substitution implies (NOTES.md): Coulomb F_x = -mu F_y and zero
  vertical acceleration of the contact point while sliding, zero
  acceleration of the contact point while standing.

Both give the same torques (tested).  Each constraint is an object with a
row count and a ``fill`` method that writes its rows; :class:`WholeBodyQP`
only stacks them, so a researcher adds a constraint by writing one class
and passing it in the list.  The QP is created once and warm-started every
tick with ProxSuite's dense solver.
"""

from __future__ import annotations

import ctypes
from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np
from proxsuite import proxqp
from scipy.linalg import lapack

from biped_slide.controller import kkt
from biped_slide.model import N_BASE


@dataclass
class QPContext:
    """Per-tick numbers the constraints read (arrays are overwritten in place).

    Attributes
    ----------
    D, h : numpy.ndarray
        Inertia matrix and h = C qd + G of Eq. (38).
    B : numpy.ndarray
        Actuation matrix.
    J, J_pc, drift_pc : numpy.ndarray
        Material contact Jacobian (force), contact-point Jacobian (constraint)
        and its drift Jdot_pc qd.
    J_rel, drift_rel : numpy.ndarray
        [J_x; J_y] (2 x n_posture) and [Jdot_x qd_p, Jdot_y qd_p].
    J_U : numpy.ndarray
        Jacobian of the equilibrium variable (n_posture).
    Jdot_U_dqp : float
        Its drift.
    U_ddot_ref, q2_ddot_ref : float
        Task accelerations from the PD (Eqs. 36-37).
    mu : float
        Friction coefficient of the mode (mu* sliding, the margin-scaled mu_0 standing).
    alpha_min, alpha_max : float
        Normal-force proportions (Eq. 48).
    mass, gravity : float
    """

    D: np.ndarray
    h: np.ndarray
    B: np.ndarray
    J: np.ndarray
    J_pc: np.ndarray
    drift_pc: np.ndarray
    J_rel: np.ndarray
    drift_rel: np.ndarray
    J_U: np.ndarray
    Jdot_U_dqp: float = 0.0
    U_ddot_ref: float = 0.0
    q2_ddot_ref: float = 0.0
    mu: float = 0.0
    alpha_min: float = 0.5
    alpha_max: float = 2.5
    mass: float = 1.0
    gravity: float = 9.81
    knee_index: int = -1

    @classmethod
    def zeros(cls, nq: int, n_act: int) -> QPContext:
        """A context of the right shapes, filled with zeros."""
        npost = nq - N_BASE
        return cls(
            D=np.eye(nq),
            h=np.zeros(nq),
            B=np.zeros((nq, n_act)),
            J=np.zeros((2, nq)),
            J_pc=np.zeros((2, nq)),
            drift_pc=np.zeros(2),
            J_rel=np.zeros((2, npost)),
            drift_rel=np.zeros(2),
            J_U=np.zeros(npost),
        )

    def set_tick(
        self,
        D: np.ndarray,
        Cv: np.ndarray,
        G: np.ndarray,
        J: np.ndarray,
        J_pc: np.ndarray,
        drift_pc: np.ndarray,
        J_rel: np.ndarray,
        drift_rel: np.ndarray,
        J_U: np.ndarray,
        Jdot_U_dqp: float,
        U_ddot_ref: float,
        q2_ddot_ref: float,
        mu: float,
        alpha_min: float,
        alpha_max: float,
    ) -> None:
        """Overwrite the per-tick numbers in place.

        ``D`` to ``drift_rel`` are the ``model_terms`` outputs as they come
        (vectors as columns); ``J_U`` is the equation's Jacobian row.
        """
        self.D[:] = D
        self.h[:] = Cv[:, 0] + G[:, 0]
        self.J[:] = J
        self.J_pc[:] = J_pc
        self.drift_pc[:] = drift_pc[:, 0]
        self.J_rel[:] = J_rel
        self.drift_rel[:] = drift_rel[:, 0]
        self.J_U[:] = J_U
        self.Jdot_U_dqp = Jdot_U_dqp
        self.U_ddot_ref, self.q2_ddot_ref = U_ddot_ref, q2_ddot_ref
        self.mu, self.alpha_min, self.alpha_max = mu, alpha_min, alpha_max

    def force_map(self, standing: bool) -> tuple[np.ndarray, np.ndarray]:
        """F = S qdd + s0 (N) of the eliminated form: returns (S, s0), S of shape (2, nq)."""
        nq = self.D.shape[0]
        m, g = self.mass, self.gravity
        S = np.zeros((2, nq), dtype=self.D.dtype)  # object dtype when traced symbolically
        if standing:
            S[:, N_BASE:] = m * self.J_rel
            s0 = m * (self.drift_rel + np.array([0.0, g]))
        else:
            row = m * self.J_rel[1]
            S[0, N_BASE:] = -self.mu * row
            S[1, N_BASE:] = row
            fy0 = m * (self.drift_rel[1] + g)
            s0 = np.array([-self.mu * fy0, fy0])
        return S, s0


@dataclass(frozen=True)
class Layout:
    """Where each block of u lives."""

    nq: int
    n_act: int
    explicit_force: bool
    qdd: slice = field(init=False)
    tau: slice = field(init=False)
    force: slice | None = field(init=False)
    delta_U: int = field(init=False)
    delta_q: int = field(init=False)
    n: int = field(init=False)

    def __post_init__(self) -> None:
        k = self.nq + self.n_act
        object.__setattr__(self, "qdd", slice(0, self.nq))
        object.__setattr__(self, "tau", slice(self.nq, k))
        if self.explicit_force:
            object.__setattr__(self, "force", slice(k, k + 2))
            k += 2
        else:
            object.__setattr__(self, "force", None)
        object.__setattr__(self, "delta_U", k)
        object.__setattr__(self, "delta_q", k + 1)
        object.__setattr__(self, "n", k + 2)


class Constraint:
    """One block of QP rows: equalities A u = b or inequalities l <= C u <= u.

    Subclasses set ``name`` and ``equality`` and implement :meth:`size` and
    :meth:`fill`, which writes the rows into views of the stacked matrices.
    """

    name = "constraint"
    equality = True

    def size(self, layout: Layout) -> int:
        raise NotImplementedError

    def fill(self, ctx: QPContext, layout: Layout, A: np.ndarray, lo: np.ndarray, hi: np.ndarray) -> None:
        raise NotImplementedError


class EliminatedDynamics(Constraint):
    """Eq. (47): [D_X, -B] [qdd; tau] = -C_X qd - G_X, with F substituted (Eqs. 39-46)."""

    name = "dynamics"

    def __init__(self, standing: bool) -> None:
        self.standing = standing

    def size(self, layout: Layout) -> int:
        return layout.nq

    def fill(self, ctx, layout, A, lo, hi) -> None:
        S, s0 = ctx.force_map(self.standing)
        JT = ctx.J.T
        A[:, layout.qdd] = ctx.D - JT @ S
        A[:, layout.tau] = -ctx.B
        lo[:] = -ctx.h + JT @ s0
        hi[:] = lo


class ExplicitDynamics(Constraint):
    """Eq. (38): D qdd - B tau - J^T F = -C qd - G with F as variables."""

    name = "dynamics"

    def size(self, layout: Layout) -> int:
        return layout.nq

    def fill(self, ctx, layout, A, lo, hi) -> None:
        A[:, layout.qdd] = ctx.D
        A[:, layout.tau] = -ctx.B
        A[:, layout.force] = -ctx.J.T
        lo[:] = -ctx.h
        hi[:] = lo


class CoulombSliding(Constraint):
    """Eq. (13): F_x + mu* F_y = 0 (explicit form)."""

    name = "coulomb"

    def size(self, layout: Layout) -> int:
        return 1

    def fill(self, ctx, layout, A, lo, hi) -> None:
        A[0, layout.force] = (1.0, ctx.mu)
        lo[0] = hi[0] = 0.0


class FootOnGround(Constraint):
    """Zero vertical acceleration of the contact point (explicit form)."""

    name = "foot_on_ground"

    def size(self, layout: Layout) -> int:
        return 1

    def fill(self, ctx, layout, A, lo, hi) -> None:
        A[0, layout.qdd] = ctx.J_pc[1]
        lo[0] = hi[0] = -ctx.drift_pc[1]


class FootFixed(Constraint):
    """Zero acceleration of the contact point (explicit form, standing)."""

    name = "foot_fixed"

    def size(self, layout: Layout) -> int:
        return 2

    def fill(self, ctx, layout, A, lo, hi) -> None:
        A[:, layout.qdd] = ctx.J_pc
        lo[:] = -ctx.drift_pc
        hi[:] = lo


class EquilibriumTask(Constraint):
    """First row of Eqs. (33)-(35): J_U qdd_p - delta_U = U_ddot_ref - Jdot_U qd_p."""

    name = "U_task"

    def size(self, layout: Layout) -> int:
        return 1

    def fill(self, ctx, layout, A, lo, hi) -> None:
        A[0, N_BASE : layout.nq] = ctx.J_U
        A[0, layout.delta_U] = -1.0
        lo[0] = hi[0] = ctx.U_ddot_ref - ctx.Jdot_U_dqp


class KneeTask(Constraint):
    """Second row of Eqs. (33)-(35): qdd_2 - delta_q = q2_ddot_ref (NOTES.md)."""

    name = "knee_task"

    def size(self, layout: Layout) -> int:
        return 1

    def fill(self, ctx, layout, A, lo, hi) -> None:
        A[0, ctx.knee_index] = 1.0
        A[0, layout.delta_q] = -1.0
        lo[0] = hi[0] = ctx.q2_ddot_ref


class NormalForceBounds(Constraint):
    """Eqs. (48)-(49): alpha_min m g <= F_y <= alpha_max m g."""

    name = "normal_force"
    equality = False

    def size(self, layout: Layout) -> int:
        return 1

    def fill(self, ctx, layout, A, lo, hi) -> None:
        mg = ctx.mass * ctx.gravity
        if layout.explicit_force:
            A[0, layout.force.start + 1] = 1.0
            lo[0], hi[0] = ctx.alpha_min * mg, ctx.alpha_max * mg
        else:  # divided by m, Eq. (49)
            A[0, N_BASE : layout.nq] = ctx.J_rel[1]
            base = ctx.drift_rel[1] + ctx.gravity
            lo[0] = ctx.alpha_min * ctx.gravity - base
            hi[0] = ctx.alpha_max * ctx.gravity - base


class FrictionCone(Constraint):
    """Eqs. (50)-(51): -mu F_y <= F_x <= mu F_y (standing)."""

    name = "friction_cone"
    equality = False

    def size(self, layout: Layout) -> int:
        return 2

    def fill(self, ctx, layout, A, lo, hi) -> None:
        mu = ctx.mu
        if layout.explicit_force:
            fx, fy = layout.force.start, layout.force.start + 1
            A[0, fx], A[0, fy] = 1.0, -mu  # F_x - mu F_y <= 0
            A[1, fx], A[1, fy] = -1.0, -mu  # -F_x - mu F_y <= 0
            lo[:] = -np.inf
            hi[:] = 0.0
        else:  # divided by m
            Jx, Jy = ctx.J_rel
            dx, dy = ctx.drift_rel
            A[0, N_BASE : layout.nq] = Jx - mu * Jy
            A[1, N_BASE : layout.nq] = -Jx - mu * Jy
            lo[:] = -np.inf
            hi[0] = -dx + mu * (dy + ctx.gravity)
            hi[1] = dx + mu * (dy + ctx.gravity)


class JointAccelerationBounds(Constraint):
    """Extra per-joint acceleration bounds -limit_k <= qdd_{j_k} <= limit_k, one row each.

    Not part of the paper's QP: an example of the rows a researcher adds
    (``BalanceController(extra_constraints=[...])``), used by the scaling
    benchmark.  The limits are usually looser than the active ones, so the
    rows are present but inactive.

    Parameters
    ----------
    joints : sequence of int
        Velocity indices (0..nq-1) of the bounded accelerations.
    limits : sequence of float
        The bound of each row (positive).
    """

    name = "joint_acceleration"
    equality = False

    def __init__(self, joints: Sequence[int], limits: Sequence[float]) -> None:
        if len(joints) != len(limits) or any(not (lim > 0.0) for lim in limits):
            raise ValueError("JointAccelerationBounds needs one positive limit per joint")
        self.joints = [int(j) for j in joints]
        self.limits = [float(lim) for lim in limits]

    def size(self, layout: Layout) -> int:
        return len(self.joints)

    def fill(self, ctx, layout, A, lo, hi) -> None:
        for k, (j, lim) in enumerate(zip(self.joints, self.limits, strict=True)):
            A[k, layout.qdd.start + j] = 1.0
            lo[k] = -lim
            hi[k] = lim


def paper_constraints(standing: bool, explicit_force: bool = False) -> list[Constraint]:
    """The constraint list of the paper's QP for one mode (Eq. 29)."""
    tasks: list[Constraint] = [EquilibriumTask(), KneeTask()]
    if explicit_force:
        contact: list[Constraint] = [FootFixed()] if standing else [CoulombSliding(), FootOnGround()]
        dynamics: list[Constraint] = [ExplicitDynamics(), *contact]
    else:
        dynamics = [EliminatedDynamics(standing)]
    inequalities: list[Constraint] = [NormalForceBounds()]
    if standing:
        inequalities.append(FrictionCone())
    return [*dynamics, *tasks, *inequalities]


@dataclass
class QPSolution:
    """Outcome of one solve."""

    ok: bool
    status: str
    x: np.ndarray
    iterations: int
    max_equality_residual: float
    max_inequality_violation: float


class WholeBodyQP:
    """Stacks constraints into one dense ProxSuite QP, created once, warm-started.

    Parameters
    ----------
    layout : Layout
        Variable layout.
    constraints : sequence of Constraint
        Equality and inequality blocks, stacked in order.
    rho_U, rho_q : float
        Weights of the relaxations (Eqs. 30-31).
    lower, upper : numpy.ndarray
        Variable limits (box) of Eq. (29).
    regularization : float
        Tiny weight on tau (and F) that keeps the Hessian definite in
        degenerate states; 1e-9 by default, far below rho_U, rho_q.
    eps_abs : float
        ProxSuite's absolute tolerance.

    Notes
    -----
    ProxSuite's default infeasibility thresholds (1e-4) declare some
    feasible QPs of this problem primal infeasible (26 of 200 perturbed
    sliding states in a test); they are set to 1e-12, which leaves only
    genuinely infeasible QPs reported as such.  A warm-started solve that
    fails is retried once from a cold start.

    Each answer is made reproducible bit for bit by a polish (the exact
    KKT solution on the active set); the next tick first tries that active
    set again (the hot start, see :meth:`solve`), so ProxSuite runs only
    when the active set changes.

    The stacked matrices ``A, b, C, l, u`` are written either by
    :meth:`assemble` (each constraint's ``fill``, the general path) or, for
    the shipped constraint lists, by a compiled function that writes them
    directly (:meth:`attach_compiled`, :meth:`assemble_compiled`); both
    give the same matrices up to rounding (tested).
    """

    def __init__(
        self,
        layout: Layout,
        constraints: Sequence[Constraint],
        rho_U: float,
        rho_q: float,
        lower: np.ndarray,
        upper: np.ndarray,
        regularization: float = 1e-9,
        eps_abs: float = 1e-9,
        hot_start: bool = True,
    ) -> None:
        self.layout = layout
        self.hot_start = hot_start
        self.last_solution: QPSolution | None = None
        self.constraints = list(constraints)
        n = layout.n
        self.eq_blocks: list[tuple[Constraint, slice]] = []
        self.in_blocks: list[tuple[Constraint, slice]] = []
        n_eq = n_in = 0
        for c in self.constraints:
            k = c.size(layout)
            if c.equality:
                self.eq_blocks.append((c, slice(n_eq, n_eq + k)))
                n_eq += k
            else:
                self.in_blocks.append((c, slice(n_in, n_in + k)))
                n_in += k
        self.n_eq, self.n_in = n_eq, n_in
        self.H = np.zeros((n, n), order="F")
        self.H[layout.tau, layout.tau] = regularization * np.eye(layout.n_act)
        if layout.force is not None:
            self.H[layout.force, layout.force] = regularization * np.eye(2)
        self.H[layout.delta_U, layout.delta_U] = 2.0 * rho_U  # u^T H u / 2 convention of ProxSuite
        self.H[layout.delta_q, layout.delta_q] = 2.0 * rho_q
        self.g = np.zeros(n)
        # Column-major, as ProxSuite (Eigen) takes them without a copy.
        self.A = np.zeros((n_eq, n), order="F")
        self.b = np.zeros(n_eq)
        self.C = np.zeros((n_in, n), order="F")
        self.l = np.zeros(n_in)
        self.u = np.zeros(n_in)
        self.lower = np.array(lower, dtype=float)
        self.upper = np.array(upper, dtype=float)
        self.qp = proxqp.dense.QP(n, n_eq, n_in, True)
        self.qp.settings.eps_abs = eps_abs
        self.qp.settings.eps_rel = 0.0
        self.qp.settings.max_iter = 200
        self.qp.settings.max_iter_in = 200
        self.qp.settings.eps_primal_inf = 1e-12
        self.qp.settings.eps_dual_inf = 1e-12
        self._initialised = False
        self._compiled = None
        # Preallocated work of the polish: KKT matrix and right-hand side.
        m_max = n + n_eq + n_in + n
        self._K = np.zeros((m_max, m_max), order="F")
        self._rhs = np.zeros(m_max)
        self._status_names: dict[object, str] = {}
        self._act = np.zeros(n_in + n, dtype=np.intc)  # active set of the last polish (kkt.c's codes)
        self._hot_valid = False
        self._polished = False
        self._kkt = kkt.library()
        self._bind_kkt()

    def configure(self, *, hot_start: bool | None = None, compiled_kkt: bool | None = None) -> None:
        """Switch the hot start or the compiled KKT helper on or off (the reference path: both off).

        Without the compiled helper, the polish and the stack check run in
        NumPy and there is no hot start (it needs the helper).
        """
        if hot_start is not None:
            self.hot_start = hot_start
        if compiled_kkt is not None:
            self._kkt = kkt.library() if compiled_kkt else None
            self._bind_kkt()
        self._hot_valid = False

    def _bind_kkt(self) -> None:
        """Point the compiled polish at the current stacks (called whenever they are replaced)."""
        if self._kkt is None:
            return
        n = self.layout.n
        self._dims = np.array([n, self.n_eq, self.n_in], dtype=np.intc)
        self._x_buf = np.zeros(n)
        self._xp_buf = np.zeros(n)
        self._stats = np.zeros(2)
        arrays = [self.H, self.g, self.A, self.b, self.C, self.l, self.u, self.lower, self.upper]
        arrays += [self._x_buf, self._xp_buf, self._stats, self._K, self._rhs]
        for a in arrays:
            if not (a.flags.f_contiguous and a.dtype == np.float64):
                raise ValueError("the compiled polish needs column-major float64 buffers")
        arrays.append(self._act)
        self._kkt_arrays = arrays  # keep them alive while their addresses are used
        self._ptrs = (ctypes.c_void_p * len(arrays))(*(a.ctypes.data for a in arrays))
        self._polish_args = (self._dims.ctypes.data, ctypes.addressof(self._ptrs))
        self._c_polish = self._kkt.bs_kkt_polish
        self._c_hot = self._kkt.bs_kkt_hot
        self._c_stacks_ok = self._kkt.bs_stacks_ok
        self._hot_valid = False

    # ------------------------------------------------------------ assembly
    def fill(self, ctx: QPContext, A: np.ndarray, b: np.ndarray, C: np.ndarray, l: np.ndarray, u: np.ndarray) -> None:
        """Write every constraint's rows into the given stacks (zeroed first).

        The stacks may be float arrays (:meth:`assemble`) or object arrays of
        CasADi expressions, which is how the compiled assembly is generated
        from the same constraint objects (:mod:`biped_slide.controller.compiled_qp`).
        """
        A[...] = 0.0
        C[...] = 0.0
        for c, rows in self.eq_blocks:
            c.fill(ctx, self.layout, A[rows], b[rows], b[rows])
        for c, rows in self.in_blocks:
            c.fill(ctx, self.layout, C[rows], l[rows], u[rows])

    def assemble(self, ctx: QPContext) -> None:
        """Write every constraint's rows for this tick (no allocation of the stacks)."""
        with np.errstate(all="ignore"):  # garbage states are caught in solve(), not warned about
            self.fill(ctx, self.A, self.b, self.C, self.l, self.u)

    def attach_compiled(self, function) -> None:
        """Let ``function`` (a compiled ``qp_<mode>`` term function) write the stacks.

        Its outputs A, b, C, l, u become this QP's stacks (the function's
        buffers, overwritten at each call); :meth:`assemble_compiled` then
        fills them from (q, v, p) in one foreign call.  The general
        :meth:`assemble` still works and writes into the same buffers.
        """
        out = dict(zip(function.output_names, function.outputs, strict=True))
        shapes = {"A": self.A.shape, "b": (self.n_eq, 1), "C": self.C.shape, "l": (self.n_in, 1), "u": (self.n_in, 1)}
        for key, shape in shapes.items():
            if key not in out or out[key].shape != shape:
                got = None if key not in out else out[key].shape
                raise ValueError(f"compiled QP function {function.name}: output {key} has shape {got}, need {shape}")
        if self._compiled is None:
            self._own_stacks = (self.A, self.b, self.C, self.l, self.u)
        self.A, self.C = out["A"], out["C"]
        self.b, self.l, self.u = out["b"][:, 0], out["l"][:, 0], out["u"][:, 0]
        self._compiled = function
        self.compiled_inputs = function.inputs
        self.compiled_outputs = out
        self._bind_kkt()

    def detach_compiled(self) -> None:
        """Go back to this QP's own stacks (the general path only)."""
        if self._compiled is not None:
            self.A, self.b, self.C, self.l, self.u = self._own_stacks
            self._compiled = None
            self._bind_kkt()

    def assemble_compiled(self) -> None:
        """Run the attached compiled assembly on the current contents of :attr:`compiled_inputs`."""
        self._compiled.call_raw()

    # -------------------------------------------------------------- solve
    #: A row or bound within this distance of its limit at the solver's answer counts as active.
    ACTIVE_TOL = 1e-7

    def _finite(self) -> bool:
        """Are the stacks usable? (no NaN, no infinite or huge A, b, C; l, u may hold +-inf)."""
        if self._kkt is not None:
            return self._c_stacks_ok(*self._polish_args) == 1
        return self._finite_numpy()

    def _finite_numpy(self) -> bool:
        """NumPy version of the check in ``kkt.c``."""
        return bool(
            np.abs(self.A).max(initial=0.0) < 1e150
            and np.abs(self.b).max(initial=0.0) < 1e150
            and np.isfinite(self.C).all()
            and not np.isnan(self.l).any()
            and not np.isnan(self.u).any()
        )

    def solve(self) -> QPSolution:
        """Solve the assembled QP: hot start, else ProxSuite warm-started (one cold retry on failure).

        The hot start (when the last solve was polished, and ``hot_start``):
        the KKT system of the last active set is solved (``kkt.c``); if the
        point satisfies the equalities, every inactive row and bound is at
        least :attr:`ACTIVE_TOL` inside its limits and every active one has a
        multiplier of the right sign, it is the QP's exact solution, the one
        ProxSuite followed by the polish gives, and it is returned with
        status ``HOT_START`` and 0 iterations.  Otherwise ProxSuite solves,
        and its answer is polished on its active set.

        A QP whose matrices are not finite (garbage state) is not passed to
        the solver: it is reported as ``non_finite_qp``.
        """
        if not self._finite():
            self._hot_valid = False
            sol = QPSolution(False, "non_finite_qp", np.full(self.layout.n, np.nan), 0, np.inf, np.inf)
            self.last_solution = sol
            return sol
        if self._hot_valid and self._c_hot(*self._polish_args, self.ACTIVE_TOL) == 0:
            # The last active set is still optimal: its KKT solution is the answer ProxSuite + polish would give.
            sol = QPSolution(True, "HOT_START", self._xp_buf.copy(), 0, float(self._stats[0]), float(self._stats[1]))
            self.last_solution = sol
            return sol
        warm = self._initialised
        sol = self._solve_once()
        if not sol.ok and warm:
            sol = self._solve_once()  # _initialised was cleared: cold start
        self._hot_valid = self.hot_start and self._kkt is not None and sol.ok and self._polished
        self.last_solution = sol
        return sol

    def _status(self, status: object) -> str:
        name = self._status_names.get(status)
        if name is None:
            name = self._status_names[status] = str(status).split(".")[-1]
        return name

    def _solve_once(self) -> QPSolution:
        qp = self.qp
        if not self._initialised:
            # A cold start must not read a previous (or never written) result: determinism.
            qp.settings.initial_guess = proxqp.InitialGuess.EQUALITY_CONSTRAINED_INITIAL_GUESS
            qp.init(self.H, self.g, self.A, self.b, self.C, self.l, self.u, self.lower, self.upper)
            qp.solve()
            # Only now is there a previous result to warm-start from (reading none crashes ProxSuite).
            qp.settings.initial_guess = proxqp.InitialGuess.WARM_START_WITH_PREVIOUS_RESULT
            self._initialised = True
        else:
            # H, g and the box never change: only the constraint stacks are passed.
            qp.update(None, None, self.A, self.b, self.C, self.l, self.u, None, None, False)
            qp.solve()
        res = qp.results
        info = res.info
        x = res.x
        status = self._status(info.status)
        self._polished = False
        if status == "PROXQP_SOLVED" and np.isfinite(x).all():
            polished = self._polish(x, self.ACTIVE_TOL)
            self._polished = polished is not None
            if polished is not None:
                xp, eq_res, viol = polished
                return QPSolution(True, status, xp, int(info.iter), eq_res, viol)
            eq_res, viol = self._residuals(x)
            if eq_res <= 1e-6 and viol <= 1e-6:
                return QPSolution(True, status, x, int(info.iter), eq_res, viol)
        else:
            eq_res = viol = float("inf")
        # Do not warm-start the next solve from a failed iterate.
        self._initialised = False
        return QPSolution(False, status, x, int(info.iter), eq_res, viol)

    def _residuals(self, x: np.ndarray) -> tuple[float, float]:
        """Largest equality residual and largest inequality/box violation at x."""
        eq_res = float(np.abs(self.A @ x - self.b).max(initial=0.0))
        cx = self.C @ x
        viol = max(
            float((self.l - cx).max(initial=0.0)),
            float((cx - self.u).max(initial=0.0)),
            float((self.lower - x).max(initial=0.0)),
            float((x - self.upper).max(initial=0.0)),
        )
        return eq_res, viol

    def _polish(self, x: np.ndarray, tol: float = 1e-7) -> tuple[np.ndarray, float, float] | None:
        """Re-solve on ProxSuite's active set (compiled ``kkt.c`` when available, else NumPy).

        Returns (x polished, equality residual, violation), or None to keep ProxSuite's x.
        """
        if self._kkt is None:
            return self._polish_numpy(x, tol)
        self._x_buf[:] = x
        if self._c_polish(*self._polish_args, tol) != 0:
            return None
        return self._xp_buf.copy(), float(self._stats[0]), float(self._stats[1])

    def _polish_numpy(self, x: np.ndarray, tol: float = 1e-7) -> tuple[np.ndarray, float, float] | None:
        """Re-solve on ProxSuite's active set: the exact KKT solution, bit-for-bit reproducible.

        ProxSuite's iterates depend, at the 1e-12 level, on the alignment of
        its internal buffers, so two identical runs could drift apart in
        closed loop.  Solving the equality-constrained KKT system of the
        active constraints with LAPACK (``dgesv``, on preallocated buffers)
        gives the same bits for the same inputs, and satisfies the active
        rows to machine precision.  Returns None (keep ProxSuite's x) if the
        polished point is not feasible or not near ProxSuite's.
        """
        n, n_eq = self.layout.n, self.n_eq
        K, rhs = self._K, self._rhs
        cx = self.C @ x
        act_lo = cx - self.l < tol
        act_hi = self.u - cx < tol
        box_lo = x - self.lower < tol
        box_hi = self.upper - x < tol
        k = n + n_eq
        K[:n, :n] = self.H  # kkt.c leaves its factors in K
        K[n:, :] = 0.0
        K[:n, n:] = 0.0
        K[n:k, :n] = self.A
        K[:n, n:k] = self.A.T
        rhs[:n] = -self.g
        rhs[n:k] = self.b
        if act_lo.any() or act_hi.any():
            for i in np.flatnonzero(act_lo | act_hi):
                K[k, :n] = self.C[i]
                K[:n, k] = self.C[i]
                rhs[k] = self.l[i] if act_lo[i] else self.u[i]
                k += 1
        if box_lo.any() or box_hi.any():
            for i in np.flatnonzero(box_lo | box_hi):
                K[k, i] = K[i, k] = 1.0
                rhs[k] = self.lower[i] if box_lo[i] else self.upper[i]
                k += 1
        _, _, sol, info = lapack.dgesv(K[:k, :k], rhs[:k])
        if info != 0:
            return None
        xp = sol[:n]
        if not np.isfinite(xp).all():
            return None
        eq_res, viol = self._residuals(xp)
        if eq_res > 1e-8 or viol > 1e-8 or np.abs(xp - x).max() > 1e-4 * (1.0 + np.abs(x).max()):
            return None
        return xp, eq_res, viol
