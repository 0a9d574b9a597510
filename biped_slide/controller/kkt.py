"""The compiled active-set KKT solves and stack check of the QP (``kkt.c``), bound through ``ctypes``.

``kkt.c`` is a small hand-written C file (the only one in biped_slide that
CasADi does not generate).  It does, without allocating, what
:func:`biped_slide.controller.solvers.polish_numpy` and
:meth:`QPProblem.finite <biped_slide.controller.formulation.QPProblem.finite>`
do with NumPy: the active-set KKT solve that makes a QP's answer bit-for-bit
reproducible, with its acceptance tests, the multipliers and the KKT
residuals, the hot start that re-solves the last active set, and the
finiteness check of the stacks.  About 1 us a call, against about 30 us for
the NumPy version (dozens of small array operations).

It is compiled on first use into the build cache (:mod:`biped_slide.build`),
once per source hash; :func:`library` returns None (and the solver uses the
NumPy version) when there is no C compiler or the build fails.
"""

from __future__ import annotations

import ctypes
import warnings
from functools import cache
from pathlib import Path

import numpy as np

from biped_slide import build
from biped_slide.controller.formulation import QPProblem
from biped_slide.errors import CodegenError

SOURCE = Path(__file__).with_name("kkt.c")
CFLAGS: tuple[str, ...] = build.DEFAULT_CFLAGS


@cache
def library() -> ctypes.CDLL | None:
    """The loaded helper library, built if needed; None (with a warning) when it cannot be built."""
    try:
        lib = build.load_library(build.cached_library("bs_kkt", SOURCE, cflags=CFLAGS))
    except CodegenError as exc:
        warnings.warn(f"compiled KKT polish unavailable ({exc}); using the NumPy version", RuntimeWarning, stacklevel=2)
        return None
    for fn in (lib.bs_kkt_polish, lib.bs_kkt_hot):
        fn.argtypes = [ctypes.c_void_p, ctypes.c_void_p, ctypes.c_double]
        fn.restype = ctypes.c_int
    lib.bs_stacks_ok.argtypes = [ctypes.c_void_p, ctypes.c_void_p]
    lib.bs_stacks_ok.restype = ctypes.c_int
    return lib


class KKTHelper:
    """``kkt.c`` bound to one problem's arrays and its own work buffers (rebound when the arrays change).

    After a successful :meth:`polish` or :meth:`hot`, :attr:`x` holds the
    solution, :attr:`duals` the multipliers [y, z, z_box] (ProxSuite's sign),
    both views of :attr:`solution`, and :attr:`stats` [equality residual,
    violation, stationarity residual].
    :attr:`active` is the active set of the last polish (0 inactive, 1 at
    the lower bound, 2 at the upper), inequality rows first, then the box.
    """

    def __init__(self, lib: ctypes.CDLL, problem: QPProblem) -> None:
        self._lib = lib
        n, n_eq, n_in = problem.n, problem.n_eq, problem.n_in
        self.dims = np.array([n, n_eq, n_in], dtype=np.intc)
        m_max = 2 * n + n_eq + n_in
        self.K = np.zeros((m_max, m_max), order="F")
        self.rhs = np.zeros(m_max)
        self.x_in = np.zeros(n)
        #: [x, y, z, z_box] of the last solve, in one buffer (one copy takes them all).
        self.solution = np.zeros(n + n_eq + n_in + n)
        self.x = self.solution[:n]
        self.duals = self.solution[n:]
        self.stats = np.zeros(3)
        self.active = np.zeros(n_in + n, dtype=np.intc)
        self.problem: QPProblem | None = None
        self.bind(problem)

    def bind(self, problem: QPProblem) -> None:
        """Point the helper at ``problem``'s arrays (call whenever they are replaced)."""
        arrays = [problem.H, problem.g, problem.A, problem.b, problem.C, problem.l, problem.u]
        arrays += [problem.lower, problem.upper, self.x_in, self.x, self.stats, self.K, self.rhs]
        for a in arrays:
            if not (a.flags.f_contiguous and a.dtype == np.float64):
                raise ValueError("the compiled KKT helper needs column-major float64 buffers")
        arrays += [self.active, self.duals]
        self._arrays = arrays  # keep them alive while their addresses are used
        self._ptrs = (ctypes.c_void_p * len(arrays))(*(a.ctypes.data for a in arrays))
        self.args = (self.dims.ctypes.data, ctypes.addressof(self._ptrs))
        self.problem = problem

    def stacks_ok(self) -> bool:
        """A, b, C finite and below 1e150 in magnitude, l and u without NaN."""
        return self._lib.bs_stacks_ok(*self.args) == 1

    def polish(self, x: np.ndarray, tol: float) -> bool:
        """Re-solve on x's active set (rows within ``tol`` of a bound); True when the point is accepted."""
        self.x_in[:] = x
        return self._lib.bs_kkt_polish(*self.args, tol) == 0

    def hot(self, tol: float) -> bool:
        """Re-solve on the last polish's active set; True when it is the QP's exact solution."""
        return self._lib.bs_kkt_hot(*self.args, tol) == 0

    def refine(self, tol: float) -> bool:
        """After a :meth:`polish`, make its active set optimal; True when the set is, with its solution in place.

        The polish takes the rows within ``tol`` of a bound at the solver's iterate; a row that the iterate
        leaves just inside ``tol`` without being active gives a feasible point that is not the QP's solution
        (its multiplier has the wrong sign), and which rows those are depends on the iterate's last digits.
        Each round solves the set (:meth:`hot`'s test) and drops the active rows whose multiplier has the wrong
        sign, until every multiplier has the right sign at a feasible point (a KKT point: the QP's exact
        solution, the same whatever the iterate); False when a set is singular or its point infeasible.
        """
        n_eq = int(self.dims[1])
        for _ in range(len(self.active) + 1):
            code = self._lib.bs_kkt_hot(*self.args, tol)
            if code == 0:
                return True
            if code != 4:  # singular or not finite
                return False
            z = self.duals[n_eq:]  # the inequality rows' multipliers, then the box's: the order of active
            wrong = ((self.active == 1) & (z > 0.0)) | ((self.active == 2) & (z < 0.0))
            if not wrong.any():  # right-signed multipliers: a KKT point if feasible (hot also asks inactive rows
                return bool(self.stats[0] <= 1e-8 and self.stats[1] <= 1e-8)  # tol inside, which is stricter)
            self.active[wrong] = 0
        return False
