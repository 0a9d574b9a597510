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

from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np
from proxsuite import proxqp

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

    def force_map(self, standing: bool) -> tuple[np.ndarray, np.ndarray]:
        """F = S qdd + s0 (N) of the eliminated form: returns (S, s0), S of shape (2, nq)."""
        nq = self.D.shape[0]
        m, g = self.mass, self.gravity
        S = np.zeros((2, nq))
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
    ) -> None:
        self.layout = layout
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
        self.H = np.zeros((n, n))
        self.H[layout.tau, layout.tau] = regularization * np.eye(layout.n_act)
        if layout.force is not None:
            self.H[layout.force, layout.force] = regularization * np.eye(2)
        self.H[layout.delta_U, layout.delta_U] = 2.0 * rho_U  # u^T H u / 2 convention of ProxSuite
        self.H[layout.delta_q, layout.delta_q] = 2.0 * rho_q
        self.g = np.zeros(n)
        self.A = np.zeros((n_eq, n))
        self.b = np.zeros(n_eq)
        self.C = np.zeros((n_in, n))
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

    def assemble(self, ctx: QPContext) -> None:
        """Write every constraint's rows for this tick (no allocation of the stacks)."""
        self.A.fill(0.0)
        self.C.fill(0.0)
        with np.errstate(all="ignore"):  # garbage states are caught in solve(), not warned about
            for c, rows in self.eq_blocks:
                c.fill(ctx, self.layout, self.A[rows], self.b[rows], self.b[rows])
            for c, rows in self.in_blocks:
                c.fill(ctx, self.layout, self.C[rows], self.l[rows], self.u[rows])

    def solve(self) -> QPSolution:
        """Solve the assembled QP (warm-started; one cold retry on failure).

        A QP whose matrices are not finite (garbage state) is not passed to
        the solver: it is reported as ``non_finite_qp``.
        """
        stacks = (self.A, self.b, self.C, self.l[np.isfinite(self.l)], self.u[np.isfinite(self.u)])
        if not all(np.all(np.isfinite(a)) for a in stacks) or not (
            np.all(np.abs(self.A) < 1e150) and np.all(np.abs(self.b) < 1e150)
        ):
            return QPSolution(False, "non_finite_qp", np.full(self.layout.n, np.nan), 0, np.inf, np.inf)
        warm = self._initialised
        sol = self._solve_once()
        if not sol.ok and warm:
            sol = self._solve_once()  # _initialised was cleared: cold start
        return sol

    def _solve_once(self) -> QPSolution:
        if not self._initialised:
            # A cold start must not read a previous (or never written) result: determinism.
            self.qp.settings.initial_guess = proxqp.InitialGuess.EQUALITY_CONSTRAINED_INITIAL_GUESS
            self.qp.init(self.H, self.g, self.A, self.b, self.C, self.l, self.u, self.lower, self.upper)
            self._initialised = True
        else:
            self.qp.settings.initial_guess = proxqp.InitialGuess.WARM_START_WITH_PREVIOUS_RESULT
            self.qp.update(self.H, self.g, self.A, self.b, self.C, self.l, self.u, self.lower, self.upper, False)
        self.qp.solve()
        res = self.qp.results
        x = np.array(res.x)
        status = str(res.info.status).split(".")[-1]
        finite = bool(np.all(np.isfinite(x)))
        eq_res, viol = self._residuals(x) if finite else (float("inf"), float("inf"))
        ok = status == "PROXQP_SOLVED" and finite and eq_res <= 1e-6 and viol <= 1e-6
        if not ok:
            # Do not warm-start the next solve from a failed iterate.
            self._initialised = False
            return QPSolution(ok, status, x, int(res.info.iter), eq_res, viol)
        polished = self._polish(x)
        if polished is not None:
            x, eq_res, viol = polished
        return QPSolution(ok, status, x, int(res.info.iter), eq_res, viol)

    def _residuals(self, x: np.ndarray) -> tuple[float, float]:
        """Largest equality residual and largest inequality/box violation at x."""
        eq_res = float(np.max(np.abs(self.A @ x - self.b), initial=0.0))
        cx = self.C @ x
        viol = max(
            float(np.max(self.l - cx, initial=0.0)),
            float(np.max(cx - self.u, initial=0.0)),
            float(np.max(self.lower - x, initial=0.0)),
            float(np.max(x - self.upper, initial=0.0)),
        )
        return eq_res, viol

    def _polish(self, x: np.ndarray, tol: float = 1e-7) -> tuple[np.ndarray, float, float] | None:
        """Re-solve on ProxSuite's active set: the exact KKT solution, bit-for-bit reproducible.

        ProxSuite's iterates depend, at the 1e-12 level, on the alignment of
        its internal buffers, so two identical runs could drift apart in
        closed loop.  Solving the equality-constrained KKT system of the
        active constraints with LAPACK gives the same bits for the same
        inputs, and satisfies the active rows to machine precision.  Returns
        None (keep ProxSuite's x) if the polished point is not feasible.
        """
        n = self.layout.n
        cx = self.C @ x
        rows = [self.A]
        rhs = [self.b]
        act_lo = cx - self.l < tol
        act_hi = self.u - cx < tol
        act = act_lo | act_hi
        if np.any(act):
            rows.append(self.C[act])
            rhs.append(np.where(act_lo[act], self.l[act], self.u[act]))
        box_lo = x - self.lower < tol
        box_hi = self.upper - x < tol
        box = box_lo | box_hi
        if np.any(box):
            rows.append(np.eye(n)[box])
            rhs.append(np.where(box_lo[box], self.lower[box], self.upper[box]))
        Aa = np.vstack(rows)
        ba = np.concatenate(rhs)
        k = Aa.shape[0]
        K = np.zeros((n + k, n + k))
        K[:n, :n] = self.H
        K[:n, n:] = Aa.T
        K[n:, :n] = Aa
        try:
            sol = np.linalg.solve(K, np.concatenate([-self.g, ba]))
        except np.linalg.LinAlgError:
            return None
        xp = sol[:n]
        if not np.all(np.isfinite(xp)):
            return None
        eq_res, viol = self._residuals(xp)
        if eq_res > 1e-8 or viol > 1e-8 or np.max(np.abs(xp - x)) > 1e-4 * (1.0 + np.max(np.abs(x))):
            return None
        return xp, eq_res, viol
