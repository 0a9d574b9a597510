/* A small dense dual active-set QP solver (Goldfarb and Idnani's method, each step one KKT solve).
 *
 * Hand-written for the whole-body QP of biped_slide (about 10 to 20 variables, equality dynamics and task
 * rows, a few inequality rows and a box).  Its Python counterpart is ProxSuite followed by the polish
 * (biped_slide.controller.solvers): the tick polishes this solver's answer with the same kkt.c, so both give the
 * KKT solution of the same active set (tested on recorded QPs).  No allocation: the caller passes the work
 * buffers (tick.h, BS_QP_WORK).
 *
 *     min 1/2 x'Hx + g'x   s.t.   A x = b,   l <= C x <= u,   lower <= x <= upper
 *
 * H may be singular (the qdd block of this QP has no weight) as long as every KKT matrix of a linearly
 * independent active set is regular, which holds when H is positive definite on the null space of A.
 * Every one-sided bound is a constraint s_c(x) = sigma (a_c x - bound) >= 0 (sigma = +1 at a lower bound,
 * -1 at an upper one; infinite bounds are skipped).  From the minimum under the equalities alone, the most
 * violated constraint p is added; while the step towards it would make an active multiplier negative, that
 * constraint is dropped first (a partial step); when no constraint is violated by more than VIOL_TOL the
 * point is optimal.  The KKT system of the active set
 *     [H  A'  N'] [z]   [n_p]
 *     [A  0   0 ] [.] = [ 0 ]
 *     [N  0   0 ] [w]   [ 0 ]
 * gives the primal direction z and the multipliers' direction -w (kkt.c's bs_lu_solve: Gaussian elimination,
 * partial pivoting).
 */
#include <math.h>

#include "bs_tick.h"

#define VIOL_TOL 1e-9 /* a constraint violated by less is satisfied */

/* Row c of the one-sided constraints: its normal's entries are written to nrm (sigma a_c), its bound returned
 * (sigma bound, so s_c = nrm . x - bound).  c = 2 r + side, r < n_in an inequality row, else the box of x[r - n_in]. */
static double constraint_row(const int *dims, const double *const *prob, int c, double *nrm)
{
    const int n = dims[0], n_in = dims[2];
    const double *C = prob[4], *l = prob[5], *u = prob[6], *lower = prob[7], *upper = prob[8];
    const int r = c / 2, upper_side = c % 2;
    const double sigma = upper_side ? -1.0 : 1.0;
    int j;
    if (r < n_in) {
        for (j = 0; j < n; ++j) nrm[j] = sigma * C[r + j * n_in];
        return sigma * (upper_side ? u[r] : l[r]);
    }
    for (j = 0; j < n; ++j) nrm[j] = 0.0;
    nrm[r - n_in] = sigma;
    return sigma * (upper_side ? upper[r - n_in] : lower[r - n_in]);
}

static int bound_is_finite(const int *dims, const double *const *prob, int c)
{
    const int n_in = dims[2], r = c / 2, upper_side = c % 2;
    if (r < n_in) return isfinite(upper_side ? prob[6][r] : prob[5][r]);
    return isfinite(upper_side ? prob[8][r - n_in] : prob[7][r - n_in]);
}

/* Solve the KKT system of the equalities and the k active constraints W with right-hand side rhs (in place:
 * rhs holds the solution on return).  K is m_max x m_max work.  Returns 0, or -1 when singular. */
static int kkt_solve(const int *dims, const double *const *prob, const int *W, int k, double *K, double *rhs,
                     double *nrm)
{
    const int n = dims[0], n_eq = dims[1], n_in = dims[2];
    const int m_max = BS_QP_M(n, n_eq, n_in), m = n + n_eq + k;
    const double *H = prob[0], *A = prob[2];
    int i, j, r;
    for (j = 0; j < m; ++j)
        for (i = 0; i < m; ++i) K[i + j * m_max] = 0.0;
    for (j = 0; j < n; ++j)
        for (i = 0; i < n; ++i) K[i + j * m_max] = H[i + j * n];
    for (r = 0; r < n_eq; ++r)
        for (j = 0; j < n; ++j) K[(n + r) + j * m_max] = K[j + (n + r) * m_max] = A[r + j * n_eq];
    for (r = 0; r < k; ++r) {
        constraint_row(dims, prob, W[r], nrm);
        for (j = 0; j < n; ++j) K[(n + n_eq + r) + j * m_max] = K[j + (n + n_eq + r) * m_max] = nrm[j];
    }
    if (bs_lu_solve(K, rhs, m, m_max) != 0) return -1;
    for (i = 0; i < m; ++i)
        if (!isfinite(rhs[i])) return -1;
    return 0;
}

int bs_qp_solve(const int *dims, const double *const *prob, int max_iter, int *act, double *x, double *work,
                int *iwork, int *iterations)
{
    const int n = dims[0], n_eq = dims[1], n_in = dims[2];
    const int m_max = BS_QP_M(n, n_eq, n_in), n_con = 2 * (n_in + n);
    const double *g = prob[1], *b = prob[3];
    double *K = work, *rhs = K + m_max * m_max, *z = rhs + m_max, *nrm = z + m_max;
    double *uw = nrm + n, *du = uw + n;    /* multipliers of the active constraints, their direction */
    int *W = iwork, *in_w = iwork + n;     /* active constraints (at most n), membership by constraint */
    int i, j, k = 0, iter = 0;
    *iterations = 0;
    for (i = 0; i < n_con; ++i) in_w[i] = 0;
    /* the minimum under the equalities */
    for (i = 0; i < n; ++i) rhs[i] = -g[i];
    for (i = 0; i < n_eq; ++i) rhs[n + i] = b[i];
    if (kkt_solve(dims, prob, W, 0, K, rhs, nrm) != 0) return BS_QP_SINGULAR;
    for (i = 0; i < n; ++i) x[i] = rhs[i];
    for (;;) {
        int p = -1;
        double worst = -VIOL_TOL, bound_p, t_p = 0.0;
        for (i = 0; i < n_con; ++i) { /* the most violated constraint */
            double s, bnd;
            if (in_w[i] || !bound_is_finite(dims, prob, i)) continue;
            bnd = constraint_row(dims, prob, i, nrm);
            s = -bnd;
            for (j = 0; j < n; ++j) s += nrm[j] * x[j];
            if (s < worst) {
                worst = s;
                p = i;
            }
        }
        if (p < 0) break;
        for (;;) { /* step towards p, dropping constraints whose multipliers would turn negative */
            double t1 = INFINITY, t2 = INFINITY, t, nz = 0.0, zmax = 0.0, nmax = 0.0, s;
            int drop = -1;
            if (++iter > max_iter) {
                *iterations = iter - 1;
                return BS_QP_MAX_ITER;
            }
            bound_p = constraint_row(dims, prob, p, nrm);
            for (i = 0; i < n; ++i) {
                rhs[i] = nrm[i];
                if (fabs(nrm[i]) > nmax) nmax = fabs(nrm[i]);
            }
            for (i = n; i < n + n_eq + k; ++i) rhs[i] = 0.0;
            if (kkt_solve(dims, prob, W, k, K, rhs, z) != 0) {
                *iterations = iter;
                return BS_QP_SINGULAR;
            }
            constraint_row(dims, prob, p, nrm); /* (kkt_solve used nrm's place as scratch) */
            for (i = 0; i < n; ++i) {
                z[i] = rhs[i];
                nz += nrm[i] * z[i];
                if (fabs(z[i]) > zmax) zmax = fabs(z[i]);
            }
            for (i = 0; i < k; ++i) du[i] = -rhs[n + n_eq + i];
            for (i = 0; i < k; ++i)
                if (du[i] < 0.0 && -uw[i] / du[i] < t1) {
                    t1 = -uw[i] / du[i];
                    drop = i;
                }
            s = -bound_p;
            for (j = 0; j < n; ++j) s += nrm[j] * x[j];
            if (zmax > 1e-12 * nmax && nz > 0.0) t2 = -s / nz;
            t = t1 < t2 ? t1 : t2;
            if (!(t < INFINITY)) {
                *iterations = iter;
                return BS_QP_INFEASIBLE;
            }
            if (t2 < INFINITY)
                for (i = 0; i < n; ++i) x[i] += t * z[i];
            for (i = 0; i < k; ++i) uw[i] += t * du[i];
            t_p += t;
            if (t2 <= t1) { /* full step: p joins the active set */
                if (k == n) {
                    *iterations = iter;
                    return BS_QP_SINGULAR;
                }
                W[k] = p;
                uw[k] = t_p;
                in_w[p] = 1;
                ++k;
                break;
            }
            in_w[W[drop]] = 0; /* partial step: drop the blocking constraint, then step towards p again */
            for (i = drop; i < k - 1; ++i) {
                W[i] = W[i + 1];
                uw[i] = uw[i + 1];
            }
            --k;
        }
    }
    for (i = 0; i < n_in + n; ++i) act[i] = 0;
    for (i = 0; i < k; ++i) act[W[i] / 2] = W[i] % 2 ? 2 : 1;
    for (i = 0; i < n; ++i)
        if (!isfinite(x[i])) return BS_QP_SINGULAR;
    *iterations = iter;
    return BS_QP_SOLVED;
}
