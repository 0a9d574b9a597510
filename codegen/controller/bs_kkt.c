/* Active-set KKT solves of the whole-body QP (polish and hot start), and the finiteness check of its stacks.
 *
 * Hand-written (not generated); compiled on first use into the build cache by
 * biped_slide.controller.kkt and called through ctypes.  Python reference:
 * polish_numpy and QPProblem.finite in biped_slide/controller (solvers.py, formulation.py), which this
 * file mirrors row for row (same active-set rule, same KKT row order, same acceptance tests).
 *
 * Matrices are column-major (Fortran order), as NumPy's order="F" buffers.
 * No allocation: the caller passes the work buffers.
 */
#include <math.h>

/* Pointers in p (column-major matrices):
 *   in:   p[0] H (n x n), p[1] g (n), p[2] A (n_eq x n), p[3] b (n_eq), p[4] C (n_in x n), p[5] l (n_in),
 *         p[6] u (n_in), p[7] lower (n), p[8] upper (n), p[9] x (n, the solver's answer);
 *   out:  p[10] xp (n), p[11] stats[2] = {eq_res, viol};
 *   work: p[12] K (m x m, m = 2n + n_eq + n_in), p[13] rhs (m);
 *   p[14] act (n_in + n ints): the active set, 0 inactive, 1 at the lower bound, 2 at the upper bound,
 *         inequality rows first, then the variables' box;
 *   out:  p[15] duals (n_eq + n_in + n): the multipliers y of the equalities, z of the inequality rows and
 *         z_box of the box, zero where inactive, for H x + g + A^T y + C^T z + z_box = 0 (ProxSuite's sign);
 *         stats[2] = the stationarity residual |H x + g + A^T y + C^T z + z_box|_inf.
 * dims: n, n_eq, n_in. */

/* Solve K y = rhs in place (K m x m, column-major with leading dimension m_max; the solution is left in rhs,
 * K overwritten) by Gaussian elimination with partial pivoting.  Returns 0, or -1 for a singular K.
 * The one dense solve of this file and of the C tick's active-set solver (qp_active_set.c). */
int bs_lu_solve(double *K, double *rhs, int m, int m_max)
{
    int i, j, c;
    for (c = 0; c < m; ++c) {
        int piv = c;
        double best = fabs(K[c + c * m_max]);
        for (i = c + 1; i < m; ++i) {
            double a = fabs(K[i + c * m_max]);
            if (a > best) {
                best = a;
                piv = i;
            }
        }
        if (!(best > 0.0)) return -1;
        if (piv != c) {
            double t;
            for (j = 0; j < m; ++j) {
                t = K[c + j * m_max];
                K[c + j * m_max] = K[piv + j * m_max];
                K[piv + j * m_max] = t;
            }
            t = rhs[c];
            rhs[c] = rhs[piv];
            rhs[piv] = t;
        }
        for (i = c + 1; i < m; ++i) {
            double f = K[i + c * m_max] / K[c + c * m_max];
            if (f == 0.0) continue;
            for (j = c + 1; j < m; ++j) K[i + j * m_max] -= f * K[c + j * m_max];
            rhs[i] -= f * rhs[c];
        }
    }
    for (i = m - 1; i >= 0; --i) {
        double s = rhs[i];
        for (j = i + 1; j < m; ++j) s -= K[i + j * m_max] * rhs[j];
        rhs[i] = s / K[i + i * m_max];
    }
    return 0;
}

/* Solve the KKT system [H Aa^T; Aa 0] [x; lambda] = [-g; ba] of the active set act (equality rows first,
 * then the active inequality rows in order, then the active box rows in order).  The solution is left in
 * rhs (x, then the multipliers in that row order), by bs_lu_solve.
 * Returns the number of active rows k >= 0, or -1 for a singular matrix. */
static int solve_active(const int *dims, void *const *p, const int *act)
{
    const int n = dims[0], n_eq = dims[1], n_in = dims[2];
    const int m_max = 2 * n + n_eq + n_in;
    const double *H = p[0], *g = p[1], *A = p[2], *b = p[3], *C = p[4], *l = p[5], *u = p[6];
    const double *lower = p[7], *upper = p[8];
    double *K = p[12], *rhs = p[13];
    int i, j, r, k = 0, m;
    for (i = 0; i < m_max * m_max; ++i) K[i] = 0.0;
    for (j = 0; j < n; ++j)
        for (i = 0; i < n; ++i) K[i + j * m_max] = H[i + j * n];
    for (i = 0; i < n; ++i) rhs[i] = -g[i];
    for (r = 0; r < n_eq; ++r, ++k) {
        for (j = 0; j < n; ++j) {
            K[(n + k) + j * m_max] = A[r + j * n_eq];
            K[j + (n + k) * m_max] = A[r + j * n_eq];
        }
        rhs[n + k] = b[r];
    }
    for (r = 0; r < n_in; ++r) {
        if (!act[r]) continue;
        for (j = 0; j < n; ++j) {
            K[(n + k) + j * m_max] = C[r + j * n_in];
            K[j + (n + k) * m_max] = C[r + j * n_in];
        }
        rhs[n + k] = act[r] == 1 ? l[r] : u[r];
        ++k;
    }
    for (i = 0; i < n; ++i) {
        if (!act[n_in + i]) continue;
        K[(n + k) + i * m_max] = 1.0;
        K[i + (n + k) * m_max] = 1.0;
        rhs[n + k] = act[n_in + i] == 1 ? lower[i] : upper[i];
        ++k;
    }
    m = n + k;
    return bs_lu_solve(K, rhs, m, m_max) == 0 ? k : -1;
}

/* Copy the solution to xp and the multipliers to duals, compute the residuals into stats; 0 if finite, 2 if not. */
static int finish(const int *dims, void *const *p, const int *act)
{
    const int n = dims[0], n_eq = dims[1], n_in = dims[2];
    const double *H = p[0], *g = p[1];
    const double *A = p[2], *b = p[3], *C = p[4], *l = p[5], *u = p[6], *lower = p[7], *upper = p[8];
    const double *rhs = p[13];
    double *xp = p[10], *stats = p[11], *duals = p[15];
    double *y = duals, *z = duals + n_eq, *zb = duals + n_eq + n_in;
    double eq_res = 0.0, viol = 0.0, dual_res = 0.0;
    int i, j, r, k;
    for (i = 0; i < n; ++i) {
        xp[i] = rhs[i];
        if (!isfinite(xp[i])) return 2;
    }
    k = n;
    for (r = 0; r < n_eq; ++r) y[r] = rhs[k++];
    for (r = 0; r < n_in; ++r) z[r] = act[r] ? rhs[k++] : 0.0;
    for (i = 0; i < n; ++i) zb[i] = act[n_in + i] ? rhs[k++] : 0.0;
    for (r = 0; r < n_eq; ++r) {
        double s = -b[r];
        for (j = 0; j < n; ++j) s += A[r + j * n_eq] * xp[j];
        if (fabs(s) > eq_res) eq_res = fabs(s);
    }
    for (r = 0; r < n_in; ++r) {
        double s = 0.0;
        for (j = 0; j < n; ++j) s += C[r + j * n_in] * xp[j];
        if (l[r] - s > viol) viol = l[r] - s;
        if (s - u[r] > viol) viol = s - u[r];
    }
    for (i = 0; i < n; ++i) {
        if (lower[i] - xp[i] > viol) viol = lower[i] - xp[i];
        if (xp[i] - upper[i] > viol) viol = xp[i] - upper[i];
    }
    for (j = 0; j < n; ++j) {
        double s = g[j] + zb[j];
        for (i = 0; i < n; ++i) s += H[i + j * n] * xp[i];
        for (r = 0; r < n_eq; ++r) s += A[r + j * n_eq] * y[r];
        for (r = 0; r < n_in; ++r) s += C[r + j * n_in] * z[r];
        if (fabs(s) > dual_res) dual_res = fabs(s);
    }
    stats[0] = eq_res;
    stats[1] = viol;
    stats[2] = dual_res;
    return 0;
}

/* Polish: the active set of x (p[9]) is the rows within tol of a bound (written to act), then the
 * KKT solve of that set.  Returns 0 when the polished point is accepted (residual and violation
 * <= 1e-8, within 1e-4 (1 + |x|_inf) of x), else 1 singular, 2 non-finite, 3 infeasible or far. */
int bs_kkt_polish(const int *dims, void *const *p, double tol)
{
    const int n = dims[0], n_in = dims[2];
    const double *C = p[4], *l = p[5], *u = p[6], *lower = p[7], *upper = p[8], *x = p[9];
    const double *xp = p[10], *stats = p[11];
    int *act = p[14];
    int i, j, r, rc;
    double dist = 0.0, xmax = 0.0;
    for (r = 0; r < n_in; ++r) {
        double cx = 0.0;
        for (j = 0; j < n; ++j) cx += C[r + j * n_in] * x[j];
        act[r] = cx - l[r] < tol ? 1 : (u[r] - cx < tol ? 2 : 0);
    }
    for (i = 0; i < n; ++i) act[n_in + i] = x[i] - lower[i] < tol ? 1 : (upper[i] - x[i] < tol ? 2 : 0);
    if (solve_active(dims, p, act) < 0) return 1;
    rc = finish(dims, p, act);
    if (rc) return rc;
    for (i = 0; i < n; ++i) {
        if (fabs(xp[i] - x[i]) > dist) dist = fabs(xp[i] - x[i]);
        if (fabs(x[i]) > xmax) xmax = fabs(x[i]);
    }
    if (stats[0] > 1e-8 || stats[1] > 1e-8 || dist > 1e-4 * (1.0 + xmax)) return 3;
    return 0;
}

/* Hot start: the KKT solve of the given active set act (the previous tick's).  Accepted (0) only if the
 * point is optimal with that set and the polish of an exact solver's answer would pick the same set:
 * equality residual and violation <= 1e-8, every inactive row and bound at least tol inside, every active one with a
 * multiplier of the right sign (lower: lambda <= 0, upper: lambda >= 0, for H x + g + Aa^T lambda = 0).
 * Else 1 singular, 2 non-finite, 4 not optimal for this set (the caller solves with ProxSuite). */
int bs_kkt_hot(const int *dims, void *const *p, double tol)
{
    const int n = dims[0], n_eq = dims[1], n_in = dims[2];
    const double *C = p[4], *l = p[5], *u = p[6], *lower = p[7], *upper = p[8];
    const double *xp = p[10], *stats = p[11], *rhs = p[13];
    const int *act = p[14];
    int i, j, r, rc, k;
    if (solve_active(dims, p, act) < 0) return 1;
    rc = finish(dims, p, act);
    if (rc) return rc;
    if (stats[0] > 1e-8 || stats[1] > 1e-8) return 4;
    k = n + n_eq;
    for (r = 0; r < n_in; ++r) {
        if (act[r]) {
            double lam = rhs[k++];
            if (act[r] == 1 ? lam > 0.0 : lam < 0.0) return 4;
        } else {
            double cx = 0.0;
            for (j = 0; j < n; ++j) cx += C[r + j * n_in] * xp[j];
            if (!(cx - l[r] >= tol && u[r] - cx >= tol)) return 4;
        }
    }
    for (i = 0; i < n; ++i) {
        if (act[n_in + i]) {
            double lam = rhs[k++];
            if (act[n_in + i] == 1 ? lam > 0.0 : lam < 0.0) return 4;
        } else if (!(xp[i] - lower[i] >= tol && upper[i] - xp[i] >= tol)) {
            return 4;
        }
    }
    return 0;
}

/* 1 when the stacks are usable: A, b, C finite and below 1e150 in magnitude (A, b), l, u without NaN. */
int bs_stacks_ok(const int *dims, void *const *p)
{
    const int n = dims[0], n_eq = dims[1], n_in = dims[2];
    const double *A = p[2], *b = p[3], *C = p[4], *l = p[5], *u = p[6];
    int i;
    for (i = 0; i < n_eq * n; ++i)
        if (!(fabs(A[i]) < 1e150)) return 0;
    for (i = 0; i < n_eq; ++i)
        if (!(fabs(b[i]) < 1e150)) return 0;
    for (i = 0; i < n_in * n; ++i)
        if (!isfinite(C[i])) return 0;
    for (i = 0; i < n_in; ++i)
        if (isnan(l[i]) || isnan(u[i])) return 0;
    return 1;
}
