"""QP solvers behind one call: ``solver.solve(problem) -> QPSolution``.

Every solver takes a :class:`~biped_slide.controller.formulation.QPProblem`
and returns a :class:`QPSolution` with the primal, the multipliers (one
sign convention for all, ProxSuite's: H x + g + A^T y + C^T z + z_box = 0),
the residuals, a status and the time it took.  The controller picks one by
name (``controller.solver.name`` in ``controller.toml``):

* ``proxsuite`` (default): ProxSuite's dense solver, warm-started, with the
  active-set **polish** (the exact KKT solution on ProxSuite's active set,
  which makes answers reproducible bit for bit) and the **hot start** (the
  last active set tried first; ProxSuite runs only when it changes);
* ``daqp``, ``quadprog``, ``osqp``: the optional solvers of the ``solvers``
  extra (``pip install biped_slide[solvers]``), each called directly.

:func:`make_solver` builds one; :data:`SOLVERS` lists them.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Protocol

import numpy as np
from scipy.linalg import lapack

from biped_slide.controller import kkt
from biped_slide.controller.formulation import QPProblem
from biped_slide.errors import BipedSlideError

#: A row or bound within this distance of its limit at the solver's answer counts as active.
ACTIVE_TOL = 1e-7

_ns = time.perf_counter_ns


@dataclass(slots=True)
class QPSolution:
    """Outcome of one solve.

    Attributes
    ----------
    ok : bool
        A solution within tolerance was found.
    status : str
        The solver's status (``PROXQP_SOLVED``, ``HOT_START``, ``non_finite_qp`` ...).
    x : numpy.ndarray
        Primal solution (NaN when not ok).
    y, z, z_box : numpy.ndarray
        Multipliers of the equalities, the inequality rows and the box, with
        H x + g + A^T y + C^T z + z_box = 0 (a multiplier is <= 0 at a lower
        bound, >= 0 at an upper one, 0 where inactive).
    iterations : int
        Solver iterations (0 for a hot start).
    max_equality_residual, max_inequality_violation, dual_residual : float
        |A x - b|_inf, the largest row or box violation, and the
        stationarity residual |H x + g + A^T y + C^T z + z_box|_inf.
    solve_time_s : float
        Wall time of the call.
    """

    ok: bool
    status: str
    x: np.ndarray
    iterations: int
    max_equality_residual: float
    max_inequality_violation: float
    y: np.ndarray = field(default_factory=lambda: np.zeros(0))
    z: np.ndarray = field(default_factory=lambda: np.zeros(0))
    z_box: np.ndarray = field(default_factory=lambda: np.zeros(0))
    dual_residual: float = float("nan")
    solve_time_s: float = float("nan")


def failed_solution(problem: QPProblem, status: str, iterations: int = 0) -> QPSolution:
    """A solution that says the solve failed: NaN primal and duals, infinite residuals."""
    n, n_eq, n_in = problem.n, problem.n_eq, problem.n_in
    nan = float("nan")
    return QPSolution(
        False,
        status,
        np.full(n, nan),
        iterations,
        np.inf,
        np.inf,
        np.full(n_eq, nan),
        np.full(n_in, nan),
        np.full(n, nan),
        np.inf,
    )


class QPSolver(Protocol):
    """One call: ``solve(problem) -> QPSolution`` (a solver may keep a warm start between calls)."""

    name: str

    def solve(self, problem: QPProblem) -> QPSolution:
        """Solve ``problem``; never raises for a bad problem (the solution says it failed)."""
        ...

    def reset(self) -> None:
        """Forget any warm start."""
        ...


# ----------------------------------------------------------------- polish
def _solve_active_set(
    p: QPProblem, rows: list[int], rows_hi: list[bool], box: list[int], box_hi: list[bool]
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray] | None:
    """The KKT solve of one active set (``dgesv``): x, y, and the multipliers z, z_box (0 off the set); None if
    singular or not finite.  A row or bound is held at its upper side where ``*_hi`` says so, else its lower."""
    n, n_eq = p.n, p.n_eq
    m = n + n_eq + len(rows) + len(box)
    K = np.zeros((m, m), order="F")
    rhs = np.zeros(m)
    k = n + n_eq
    K[:n, :n] = p.H
    K[n:k, :n] = p.A
    K[:n, n:k] = p.A.T
    rhs[:n] = -p.g
    rhs[n:k] = p.b
    for i, hi in zip(rows, rows_hi, strict=True):
        K[k, :n] = p.C[i]
        K[:n, k] = p.C[i]
        rhs[k] = p.u[i] if hi else p.l[i]
        k += 1
    for i, hi in zip(box, box_hi, strict=True):
        K[k, i] = K[i, k] = 1.0
        rhs[k] = p.upper[i] if hi else p.lower[i]
        k += 1
    _, _, sol, info = lapack.dgesv(K, rhs)
    if info != 0 or not np.isfinite(sol[:n]).all():
        return None
    z = np.zeros(p.n_in)
    z[rows] = sol[n + n_eq : n + n_eq + len(rows)]
    z_box = np.zeros(n)
    z_box[box] = sol[n + n_eq + len(rows) :]
    return sol[:n].copy(), sol[n : n + n_eq].copy(), z, z_box


def polish_numpy(problem: QPProblem, x: np.ndarray, tol: float = ACTIVE_TOL) -> QPSolution | None:
    """Re-solve on x's active set with LAPACK, refined until optimal: the exact solution, bit-for-bit reproducible.

    An iterative solver's answer depends, at the 1e-12 level, on things such
    as the alignment of its buffers, so two identical runs could drift apart
    in closed loop.  Solving the equality-constrained KKT system of the
    active constraints (``dgesv``) gives the same bits for the same inputs
    and satisfies the active rows to machine precision.  The active set is
    the rows within ``tol`` of a bound at x; a row that x leaves just inside
    ``tol`` without being active gives a feasible point that is not the QP's
    solution (its multiplier has the wrong sign, for H x + g + C^T z = 0:
    z <= 0 at a lower bound, z >= 0 at an upper one), so such rows are
    dropped and the set solved again until every multiplier has the right
    sign.  Returns None (keep the solver's x) if the first polished point is
    not feasible or not near x, or a refined one is not feasible.
    ``kkt.c`` (``bs_kkt_polish``, then :meth:`~biped_slide.controller.kkt.KKTHelper.refine`)
    is the compiled twin of this function.
    """
    p = problem
    cx = p.C @ x
    act_lo = cx - p.l < tol
    act_hi = ~act_lo & (p.u - cx < tol)
    box_lo = x - p.lower < tol
    box_hi = ~box_lo & (p.upper - x < tol)
    rows = [i for i in range(p.n_in) if act_lo[i] or act_hi[i]]
    box = [i for i in range(p.n) if box_lo[i] or box_hi[i]]

    def solve() -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray] | None:
        return _solve_active_set(p, rows, [bool(act_hi[i]) for i in rows], box, [bool(box_hi[i]) for i in box])

    solved = solve()
    if solved is None:
        return None
    xp = solved[0]
    eq_res, viol = p.residuals(xp)
    if eq_res > 1e-8 or viol > 1e-8 or np.abs(xp - x).max() > 1e-4 * (1.0 + np.abs(x).max()):
        return None
    for _ in range(len(rows) + len(box) + 1):
        xp, y, z, z_box = solved
        wrong_rows = {i for i in rows if (z[i] < 0.0 if act_hi[i] else z[i] > 0.0)}
        wrong_box = {i for i in box if (z_box[i] < 0.0 if box_hi[i] else z_box[i] > 0.0)}
        if not wrong_rows and not wrong_box:
            eq_res, viol = p.residuals(xp)
            if eq_res > 1e-8 or viol > 1e-8:
                return None
            return QPSolution(True, "", xp, 0, eq_res, viol, y, z, z_box, p.dual_residual(xp, y, z, z_box))
        rows = [i for i in rows if i not in wrong_rows]
        box = [i for i in box if i not in wrong_box]
        solved = solve()
        if solved is None:
            return None
    return None


# -------------------------------------------------------------- ProxSuite
class ProxSuiteSolver:
    """ProxSuite's dense solver, warm-started, with the active-set polish and the hot start.

    Parameters
    ----------
    n, n_eq, n_in : int
        Problem dimensions (one solver object per problem shape, created once).
    eps_abs : float
        ProxSuite's absolute tolerance.
    hot_start : bool
        Try the last polished active set first (see :meth:`solve`).
    compiled_kkt : bool
        Polish and hot start with ``kkt.c`` (else the NumPy polish and no hot start).
    polish : bool
        Polish ProxSuite's answer on its active set (the hot start needs it);
        off, the solver returns ProxSuite's iterate as it is.

    Notes
    -----
    ProxSuite's default infeasibility thresholds (1e-4) declare some
    feasible QPs of this problem primal infeasible (26 of 200 perturbed
    sliding states in a test); they are set to 1e-12, which leaves only
    genuinely infeasible QPs reported as such.  A warm-started solve that
    fails is retried once from a cold start.  H, g and the box are given
    once; each tick passes the stacks A, b, C, l, u (and H, g when a
    weighted task makes them change, ``QPProblem.variable_cost``).
    """

    name = "proxsuite"

    def __init__(
        self,
        n: int,
        n_eq: int,
        n_in: int,
        eps_abs: float = 1e-9,
        hot_start: bool = True,
        compiled_kkt: bool = True,
        polish: bool = True,
    ) -> None:
        from proxsuite import proxqp

        self._proxqp = proxqp
        self.hot_start = hot_start
        self.polish = polish
        self.qp = proxqp.dense.QP(n, n_eq, n_in, True)
        st = self.qp.settings
        st.eps_abs = eps_abs
        st.eps_rel = 0.0
        st.max_iter = 200
        st.max_iter_in = 200
        st.eps_primal_inf = 1e-12
        st.eps_dual_inf = 1e-12
        self._dims = (n, n_eq, n_in)
        self._lib = kkt.library() if compiled_kkt else None
        self._kkt: kkt.KKTHelper | None = None
        self._problem: QPProblem | None = None
        self._initialised = False
        self._hot_valid = False
        self._polished = False
        self._status_names: dict[object, str] = {}

    def configure(self, *, hot_start: bool | None = None, compiled_kkt: bool | None = None) -> None:
        """Switch the hot start or the compiled KKT helper on or off (the reference path: both off)."""
        if hot_start is not None:
            self.hot_start = hot_start
        if compiled_kkt is not None:
            self._lib = kkt.library() if compiled_kkt else None
            self._kkt = None
            self._problem = None
        self._hot_valid = False

    def reset(self) -> None:
        """Forget the warm start and the hot start."""
        self._initialised = False
        self._hot_valid = False

    def _bind(self, problem: QPProblem) -> None:
        if (problem.n, problem.n_eq, problem.n_in) != self._dims:
            raise BipedSlideError(
                f"problem of size (n, n_eq, n_in) = {(problem.n, problem.n_eq, problem.n_in)} "
                f"given to a ProxSuite solver made for {self._dims}"
            )
        if self._lib is not None:
            if self._kkt is None:
                self._kkt = kkt.KKTHelper(self._lib, problem)
            else:
                self._kkt.bind(problem)
            self._stacks_ok, self._hot = self._lib.bs_stacks_ok, self._lib.bs_kkt_hot  # called directly: hot path
        self._problem = problem
        self._hot_valid = False

    def solve(self, problem: QPProblem) -> QPSolution:
        """Solve: hot start, else ProxSuite warm-started (one cold retry on failure), then the polish.

        The hot start (when the last solve was polished, and ``hot_start``):
        the KKT system of the last active set is solved (``kkt.c``); if the
        point satisfies the equalities, every inactive row and bound is at
        least :data:`ACTIVE_TOL` inside its limits and every active one has a
        multiplier of the right sign, it is the QP's exact solution, the one
        ProxSuite followed by the polish gives, and it is returned with
        status ``HOT_START`` and 0 iterations.  Otherwise ProxSuite solves,
        and its answer is polished on its active set.

        A QP whose matrices are not finite (garbage state) is not passed to
        the solver: it is reported as ``non_finite_qp``.
        """
        t0 = _ns()
        if problem is not self._problem:
            self._bind(problem)
        helper = self._kkt
        if not (self._stacks_ok(*helper.args) == 1 if helper is not None else problem.finite()):
            self._hot_valid = False
            sol = failed_solution(problem, "non_finite_qp")
        elif self._hot_valid and self._hot(*helper.args, ACTIVE_TOL) == 0:
            # The last active set is still optimal: its KKT solution is the answer ProxSuite + polish would give.
            sol = self._from_helper(problem, "HOT_START", 0)
        else:
            warm = self._initialised
            sol = self._solve_once(problem)
            if not sol.ok and warm:
                sol = self._solve_once(problem)  # _initialised was cleared: cold start
            self._hot_valid = self.hot_start and helper is not None and sol.ok and self._polished
        sol.solve_time_s = (_ns() - t0) * 1e-9
        return sol

    def _from_helper(self, problem: QPProblem, status: str, iterations: int) -> QPSolution:
        h = self._kkt
        out = h.solution.copy()
        n, n_eq, n_in = problem.n, problem.n_eq, problem.n_in
        eq_res, viol, dual_res = h.stats.tolist()
        k = n + n_eq
        return QPSolution(
            True, status, out[:n], iterations, eq_res, viol, out[n:k], out[k : k + n_in], out[k + n_in :], dual_res
        )

    def _status(self, status: object) -> str:
        name = self._status_names.get(status)
        if name is None:
            name = self._status_names[status] = str(status).split(".")[-1]
        return name

    def _solve_once(self, p: QPProblem) -> QPSolution:
        qp = self.qp
        if not self._initialised:
            # A cold start must not read a previous (or never written) result: determinism.
            qp.settings.initial_guess = self._proxqp.InitialGuess.EQUALITY_CONSTRAINED_INITIAL_GUESS
            qp.init(p.H, p.g, p.A, p.b, p.C, p.l, p.u, p.lower, p.upper)
            qp.solve()
            # Only now is there a previous result to warm-start from (reading none crashes ProxSuite).
            qp.settings.initial_guess = self._proxqp.InitialGuess.WARM_START_WITH_PREVIOUS_RESULT
            self._initialised = True
        else:
            # The box never changes; H and g only with a weighted task.
            if p.variable_cost:
                qp.update(p.H, p.g, p.A, p.b, p.C, p.l, p.u, None, None, False)
            else:
                qp.update(None, None, p.A, p.b, p.C, p.l, p.u, None, None, False)
            qp.solve()
        res = qp.results
        info = res.info
        x = res.x
        status = self._status(info.status)
        iterations = int(info.iter)
        self._polished = False
        if status == "PROXQP_SOLVED" and np.isfinite(x).all():
            if self.polish and self._kkt is not None:
                if self._kkt.polish(x, ACTIVE_TOL) and self._kkt.refine(ACTIVE_TOL):
                    self._polished = True
                    return self._from_helper(p, status, iterations)
            elif self.polish:
                polished = polish_numpy(p, x, ACTIVE_TOL)
                if polished is not None:
                    self._polished = True
                    polished.status, polished.iterations = status, iterations
                    return polished
            eq_res, viol = p.residuals(x)
            if eq_res <= 1e-6 and viol <= 1e-6:
                y, z = np.array(res.y), np.array(res.z)
                z_in, z_box = z[: p.n_in], z[p.n_in :]
                x = np.array(x)
                return QPSolution(
                    True, status, x, iterations, eq_res, viol, y, z_in, z_box, p.dual_residual(x, y, z_in, z_box)
                )
        # Do not warm-start the next solve from a failed iterate.
        self._initialised = False
        return failed_solution(p, status, iterations)


# ------------------------------------------------------------- the others
def _finish(problem: QPProblem, name: str, x, y, z, z_box, iterations: int, polish: bool) -> QPSolution:
    """A solution from another solver's answer (checked; optionally polished on its active set)."""
    if x is None or not np.all(np.isfinite(x)):
        return failed_solution(problem, f"{name}_failed", iterations)
    x = np.asarray(x, dtype=float)
    if polish:
        polished = polish_numpy(problem, x)
        if polished is not None:
            polished.status, polished.iterations = f"{name}_solved_polished", iterations
            return polished
    eq_res, viol = problem.residuals(x)
    if eq_res > 1e-6 or viol > 1e-6:
        return failed_solution(problem, f"{name}_inaccurate", iterations)
    return QPSolution(
        True, f"{name}_solved", x, iterations, eq_res, viol, y, z, z_box, problem.dual_residual(x, y, z, z_box)
    )


class DaqpSolver:
    """DAQP, a dual active-set solver, with its automatic proximal regularisation of a singular H.

    Parameters
    ----------
    primal_tol : float
        DAQP's primal feasibility tolerance.
    polish : bool
        Polish the answer on its active set (as the ProxSuite solver does).
    """

    name = "daqp"

    def __init__(self, primal_tol: float = 1e-9, polish: bool = False) -> None:
        import daqp

        self._daqp = daqp
        self.primal_tol = primal_tol
        self.polish = polish

    def reset(self) -> None:
        """DAQP keeps no warm start here."""

    def solve(self, problem: QPProblem) -> QPSolution:
        """Bounds first (DAQP's convention), then the equalities (sense 5) and the inequality rows."""
        t0 = _ns()
        p = problem
        if not p.finite():
            return failed_solution(p, "non_finite_qp")
        n, n_eq, n_in = p.n, p.n_eq, p.n_in
        A = np.ascontiguousarray(np.vstack([p.A, p.C]))
        bu = np.ascontiguousarray(np.concatenate([p.upper, p.b, np.minimum(p.u, 1e30)]))
        bl = np.ascontiguousarray(np.concatenate([p.lower, p.b, np.maximum(p.l, -1e30)]))
        bu[:n] = np.minimum(bu[:n], 1e30)
        bl[:n] = np.maximum(bl[:n], -1e30)
        sense = np.concatenate([np.zeros(n), np.full(n_eq, 5), np.zeros(n_in)]).astype(np.int32)
        x, _, flag, info = self._daqp.solve(
            np.ascontiguousarray(p.H), np.ascontiguousarray(p.g), A, bu, bl, sense, primal_tol=self.primal_tol
        )
        lam = np.asarray(info.get("lam", np.zeros(n + n_eq + n_in)), dtype=float)
        sol = _finish(
            p, "daqp", x if flag > 0 else None, lam[n : n + n_eq], lam[n + n_eq :], lam[:n],
            int(info.get("iterations", 0)), self.polish,
        )  # fmt: skip
        sol.solve_time_s = (_ns() - t0) * 1e-9
        return sol


class QuadprogSolver:
    """quadprog (Goldfarb-Idnani); it needs H > 0, so ``regularization`` is added where H's diagonal is 0.

    Parameters
    ----------
    regularization : float
        Added to the zero diagonal entries of H (the qdd block of this problem).
    polish : bool
        Polish the answer on its active set.
    """

    name = "quadprog"

    def __init__(self, regularization: float = 1e-9, polish: bool = False) -> None:
        import quadprog

        self._quadprog = quadprog
        self.regularization = regularization
        self.polish = polish

    def reset(self) -> None:
        """quadprog keeps no warm start."""

    def solve(self, problem: QPProblem) -> QPSolution:
        """As ``C^T x >= b`` rows: the equalities, l <= C x, C x <= u, then the box."""
        t0 = _ns()
        p = problem
        if not p.finite():
            return failed_solution(p, "non_finite_qp")
        n, n_eq = p.n, p.n_eq
        G = np.array(p.H, order="C") + self.regularization * np.diag((np.diag(p.H) == 0.0).astype(float))
        fl, fu = np.isfinite(p.l), np.isfinite(p.u)
        bl, bu = np.isfinite(p.lower), np.isfinite(p.upper)
        rows = [p.A, p.C[fl], -p.C[fu], np.eye(n)[bl], -np.eye(n)[bu]]
        rhs = [p.b, p.l[fl], -p.u[fu], p.lower[bl], -p.upper[bu]]
        try:
            x, _, _, iters, lam, _ = self._quadprog.solve_qp(
                G, -p.g, np.ascontiguousarray(np.vstack(rows).T), np.concatenate(rhs), n_eq
            )
        except ValueError:
            sol = failed_solution(p, "quadprog_failed")
            sol.solve_time_s = (_ns() - t0) * 1e-9
            return sol
        # G x - a = C lambda: for a row r x >= b the multiplier in H x + g + ... = 0 is -lambda.
        k = n_eq
        y = -lam[:n_eq]
        z = np.zeros(p.n_in)
        z[fl] -= lam[k : k + fl.sum()]
        k += fl.sum()
        z[fu] += lam[k : k + fu.sum()]
        k += fu.sum()
        z_box = np.zeros(n)
        z_box[bl] -= lam[k : k + bl.sum()]
        k += bl.sum()
        z_box[bu] += lam[k : k + bu.sum()]
        sol = _finish(p, "quadprog", x, y, z, z_box, int(iters[0]), self.polish)
        sol.solve_time_s = (_ns() - t0) * 1e-9
        return sol


class OsqpSolver:
    """OSQP (ADMM), warm-started, set up once per problem shape with a dense pattern so values update in place.

    Parameters
    ----------
    eps_abs : float
        OSQP's absolute tolerance (its iterates are accurate to about this).
    max_iter : int
        Iteration limit.
    polish : bool
        Polish the answer on its active set (makes it exact when OSQP finds the right set).
    """

    name = "osqp"

    def __init__(self, eps_abs: float = 1e-6, max_iter: int = 4000, polish: bool = False) -> None:
        import osqp
        from scipy import sparse

        self._osqp, self._sparse = osqp, sparse
        self.eps_abs, self.max_iter, self.polish = eps_abs, max_iter, polish
        self._solver = None
        self._H: np.ndarray | None = None

    def reset(self) -> None:
        """Drop the solver object (and its warm start)."""
        self._solver = None

    def solve(self, problem: QPProblem) -> QPSolution:
        """Rows [A; C; I] with bounds [b, b; l, u; lower, upper]."""
        t0 = _ns()
        p = problem
        if not p.finite():
            return failed_solution(p, "non_finite_qp")
        n, n_eq, n_in = p.n, p.n_eq, p.n_in
        M = np.vstack([p.A, p.C, np.eye(n)])
        lo = np.concatenate([p.b, np.maximum(p.l, -1e30), np.maximum(p.lower, -1e30)])
        hi = np.concatenate([p.b, np.minimum(p.u, 1e30), np.minimum(p.upper, 1e30)])
        sp = self._sparse
        if self._solver is None or self._H is None or not np.array_equal(self._H, p.H):
            s = self._osqp.OSQP()
            s.setup(
                sp.triu(sp.csc_matrix(p.H), format="csc"),
                p.g,
                sp.csc_matrix(np.ones_like(M)),  # dense pattern: values updated in place
                lo,
                hi,
                eps_abs=self.eps_abs,
                eps_rel=0.0,
                polishing=True,
                max_iter=self.max_iter,
                verbose=False,
                warm_starting=True,
            )
            self._solver, self._H = s, np.array(p.H)
        s = self._solver
        s.update(q=p.g, l=lo, u=hi, Ax=M.T.ravel())  # CSC of a dense pattern: column by column
        res = s.solve(raise_error=False)
        ok = res.info.status_val == 1  # solved ("solved inaccurate" and max_iter count as failures)
        y = np.asarray(res.y, dtype=float) if ok else np.zeros(n_eq + n_in + n)
        sol = _finish(
            p, "osqp", res.x if ok else None, y[:n_eq], y[n_eq : n_eq + n_in], y[n_eq + n_in :],
            int(res.info.iter), self.polish,
        )  # fmt: skip
        sol.solve_time_s = (_ns() - t0) * 1e-9
        return sol


#: Solver name -> (factory taking the problem, the package it needs).
SOLVERS: dict[str, tuple[Callable[..., QPSolver], str]] = {
    "proxsuite": (lambda problem, **kw: ProxSuiteSolver(problem.n, problem.n_eq, problem.n_in, **kw), "proxsuite"),
    "daqp": (lambda problem, **kw: DaqpSolver(**kw), "daqp"),
    "quadprog": (lambda problem, **kw: QuadprogSolver(**kw), "quadprog"),
    "osqp": (lambda problem, **kw: OsqpSolver(**kw), "osqp"),
}


def make_solver(name: str, problem: QPProblem, **options: object) -> QPSolver:
    """The solver called ``name`` for problems shaped like ``problem``.

    Raises
    ------
    BipedSlideError
        For an unknown name, or a solver whose package is not installed.
    """
    try:
        factory, package = SOLVERS[name]
    except KeyError:
        raise BipedSlideError(f"unknown QP solver {name!r}; choose one of {list(SOLVERS)}") from None
    try:
        return factory(problem, **options)
    except ImportError:
        raise BipedSlideError(
            f"QP solver {name!r} needs the package {package!r}: pip install 'biped_slide[solvers]'"
        ) from None
