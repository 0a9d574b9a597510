/* The embedded QP comparison's harness (biped_slide.bench.embedded_qp): every recorded QP of one shape solved by
 * the C tick's dual active-set solver (bs_qp.c), CasADi's qrqp (its generated C, function QRQP) and ProxSuite
 * (qp_proxsuite_shim.cpp, cold and warm-started), each answer then polished by kkt.c; clock_gettime around each
 * solve.  A failure is no answer, an answer whose polish is not the optimum (a multiplier of the wrong sign, or
 * stationarity off by more than 1e-6), or an unpolished answer more than 1e-6 off its constraints (the rule of
 * ProxSuiteSolver for an answer the polish refuses).  Hand-written.
 *
 *     qp_harness QPS.bin TAU_START N_ACT [PER_QP.txt] > result.json
 * PER_QP.txt, if given, gets one line per solver and QP: solver index, QP index, status (0 solved, 1 failed),
 * largest torque difference from x_ref after the polish.
 *
 * QPS.bin: int32 n, n_eq, n_in, count, then count records of doubles H (n x n), g, A (n_eq x n), b, C (n_in x n),
 * l, u, lower, upper, x_ref (the Python controller's answer), matrices column-major. */
#define _POSIX_C_SOURCE 199309L
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <time.h>

#include "bs_tick.h"

#ifndef QRQP
#error "compile with -DQRQP=<the generated qrqp function>"
#endif
#define CAT2(a, b) a##b
#define CAT(a, b) CAT2(a, b)
int QRQP(const double **arg, double **res, long long *iw, double *w, int mem);
int CAT(QRQP, _work)(long long *sz_arg, long long *sz_res, long long *sz_iw, long long *sz_w);
int CAT(QRQP, _checkout)(void);

void *bs_prox_new(int n, int n_eq, int n_in);
void bs_prox_free(void *p);
int bs_prox_solve(void *p, const double *const *prob, int warm, double *x, int *iterations);

static double now_us(void)
{
    struct timespec t;
    clock_gettime(CLOCK_MONOTONIC, &t);
    return (double)t.tv_sec * 1e6 + (double)t.tv_nsec * 1e-3;
}

static int compare(const void *a, const void *b)
{
    double x = *(const double *)a, y = *(const double *)b;
    return x < y ? -1 : (x > y ? 1 : 0);
}

int main(int argc, char **argv)
{
    FILE *f, *per = NULL;
    int hdr[4], n, n_eq, n_in, count, rec_len, k, s, tau0, n_act;
    double *data;
    const char *names[4] = {"active_set", "qrqp", "proxsuite_cold", "proxsuite_warm"};
    if (argc < 4) return 2;
    tau0 = atoi(argv[2]);
    n_act = atoi(argv[3]);
    f = fopen(argv[1], "rb");
    if (!f || fread(hdr, sizeof(int), 4, f) != 4) return 2;
    n = hdr[0], n_eq = hdr[1], n_in = hdr[2], count = hdr[3];
    rec_len = n * n + n + n_eq * n + n_eq + n_in * n + 2 * n_in + 2 * n + n;
    data = malloc(sizeof(double) * (size_t)rec_len * (size_t)count);
    if (!data || fread(data, sizeof(double), (size_t)rec_len * (size_t)count, f) != (size_t)rec_len * (size_t)count)
        return 2;
    fclose(f);
    if (argc > 4) per = fopen(argv[4], "w");
    {
        const int m = BS_QP_M(n, n_eq, n_in), dims[3] = {n, n_eq, n_in};
        double *work = malloc(sizeof(double) * (size_t)BS_QP_WORK(n, n_eq, n_in));
        int *iwork = malloc(sizeof(int) * (size_t)BS_QP_IWORK(n, n_eq, n_in)), *act = malloc(sizeof(int) * (size_t)(n_in + n));
        double *x = malloc(sizeof(double) * (size_t)n), *xp = malloc(sizeof(double) * (size_t)n);
        double *K = malloc(sizeof(double) * (size_t)(m * m)), *rhs = malloc(sizeof(double) * (size_t)m);
        double *duals = malloc(sizeof(double) * (size_t)(n_eq + n_in + n)), stats[3];
        double *times = malloc(sizeof(double) * (size_t)count), *a_buf = malloc(sizeof(double) * (size_t)((n_eq + n_in) * n));
        double *lba = malloc(sizeof(double) * (size_t)(n_eq + n_in)), *uba = malloc(sizeof(double) * (size_t)(n_eq + n_in));
        long long sz_arg, sz_res, sz_iw, sz_w;
        long long *qiw;
        double *qw;
        const double **qarg;
        double **qres;
        void *prox = bs_prox_new(n, n_eq, n_in);
        int mem = CAT(QRQP, _checkout)();
        CAT(QRQP, _work)(&sz_arg, &sz_res, &sz_iw, &sz_w);
        qiw = malloc(sizeof(long long) * (size_t)(sz_iw + 1));
        qw = malloc(sizeof(double) * (size_t)(sz_w + 1));
        qarg = calloc((size_t)sz_arg + 1, sizeof(double *));
        qres = calloc((size_t)sz_res + 1, sizeof(double *));
        printf("{\"n\": %d, \"n_eq\": %d, \"n_in\": %d, \"count\": %d", n, n_eq, n_in, count);
        for (s = 0; s < 4; ++s) {
            int failures = 0, iters_sum = 0, far = 0;
            double dtau = 0.0, dtau_raw = 0.0;
            for (k = 0; k < count; ++k) {
                double *r = data + (size_t)rec_len * (size_t)k;
                double *H = r, *g = H + n * n, *A = g + n, *b = A + n_eq * n, *C = b + n_eq, *l = C + n_in * n;
                double *u = l + n_in, *lower = u + n_in, *upper = lower + n, *x_ref = upper + n;
                const double *prob[9] = {H, g, A, b, C, l, u, lower, upper};
                void *p[16] = {H, g, A, b, C, l, u, lower, upper, x, xp, stats, K, rhs, act, duals};
                int rc, it = 0, i, j;
                double t0, t1, d;
                if (s == 1) { /* qrqp's constraint rows: [A; C] with bounds [b, b; l, u] */
                    for (j = 0; j < n; ++j) {
                        for (i = 0; i < n_eq; ++i) a_buf[i + j * (n_eq + n_in)] = A[i + j * n_eq];
                        for (i = 0; i < n_in; ++i) a_buf[n_eq + i + j * (n_eq + n_in)] = C[i + j * n_in];
                    }
                    for (i = 0; i < n_eq; ++i) lba[i] = uba[i] = b[i];
                    for (i = 0; i < n_in; ++i) lba[n_eq + i] = l[i], uba[n_eq + i] = u[i];
                    qarg[0] = H, qarg[1] = g, qarg[2] = a_buf, qarg[3] = lba, qarg[4] = uba, qarg[5] = lower;
                    qarg[6] = upper;
                    qres[0] = x;
                }
                t0 = now_us();
                if (s == 0) {
                    rc = bs_qp_solve(dims, prob, 100, act, x, work, iwork, &it) == BS_QP_SOLVED ? 0 : 1;
                } else if (s == 1) {
                    rc = QRQP(qarg, qres, qiw, qw, mem);
                } else {
                    rc = bs_prox_solve(prox, prob, s == 3, x, &it);
                }
                t1 = now_us();
                times[k] = t1 - t0;
                iters_sum += it;
                for (i = 0; i < n; ++i)
                    if (!isfinite(x[i])) rc = 1;
                if (rc != 0) {
                    ++failures;
                    if (per) fprintf(per, "%d %d 1 nan\n", s, k);
                    continue;
                }
                for (i = 0; i < n_act; ++i) {
                    d = fabs(x[tau0 + i] - x_ref[tau0 + i]);
                    if (d > dtau_raw) dtau_raw = d;
                }
                if (bs_kkt_polish(dims, p, 1e-7) == 0) {
                    /* the polished point must be the optimum: stationary, every active multiplier of its sign */
                    int optimal = stats[2] <= 1e-6;
                    for (i = 0; i < n_in + n; ++i) {
                        double z = duals[n_eq + i];
                        if ((act[i] == 1 && z > 1e-9) || (act[i] == 2 && z < -1e-9)) optimal = 0;
                    }
                    if (!optimal) {
                        ++failures;
                        if (per) fprintf(per, "%d %d 1 nan\n", s, k);
                        continue;
                    }
                    for (d = 0.0, i = 0; i < n_act; ++i)
                        if (fabs(xp[tau0 + i] - x_ref[tau0 + i]) > d) d = fabs(xp[tau0 + i] - x_ref[tau0 + i]);
                    if (d > dtau) dtau = d;
                    if (d > 1e-6) ++far;
                    if (per) fprintf(per, "%d %d 0 %.3e\n", s, k, d);
                } else { /* not polished: the solver's own point must be accurate (ProxSuiteSolver's rule) */
                    double viol = 0.0;
                    for (i = 0; i < n_eq; ++i) {
                        double t = -b[i];
                        for (j = 0; j < n; ++j) t += A[i + j * n_eq] * x[j];
                        if (fabs(t) > viol) viol = fabs(t);
                    }
                    for (i = 0; i < n_in; ++i) {
                        double t = 0.0;
                        for (j = 0; j < n; ++j) t += C[i + j * n_in] * x[j];
                        if (l[i] - t > viol) viol = l[i] - t;
                        if (t - u[i] > viol) viol = t - u[i];
                    }
                    for (j = 0; j < n; ++j) {
                        if (lower[j] - x[j] > viol) viol = lower[j] - x[j];
                        if (x[j] - upper[j] > viol) viol = x[j] - upper[j];
                    }
                    if (viol > 1e-6) {
                        ++failures;
                        if (per) fprintf(per, "%d %d 1 nan\n", s, k);
                        continue;
                    }
                    for (d = 0.0, i = 0; i < n_act; ++i)
                        if (fabs(x[tau0 + i] - x_ref[tau0 + i]) > d) d = fabs(x[tau0 + i] - x_ref[tau0 + i]);
                    if (d > dtau) dtau = d;
                    if (d > 1e-6) ++far;
                    if (per) fprintf(per, "%d %d 0 %.3e\n", s, k, d);
                }
            }
            qsort(times, (size_t)count, sizeof(double), compare);
            printf(", \"%s\": {\"median_us\": %.4f, \"p99_us\": %.4f, \"max_us\": %.4f, \"mean_iterations\": %.3f, "
                   "\"failures\": %d, \"max_torque_diff\": %.3e, \"max_torque_diff_unpolished\": %.3e, "
                   "\"torque_off_by_1e-6\": %d}",
                   names[s], count % 2 ? times[count / 2] : 0.5 * (times[count / 2 - 1] + times[count / 2]),
                   times[(int)floor(0.99 * (count - 1))], times[count - 1], (double)iters_sum / count, failures, dtau,
                   dtau_raw, far);
        }
        printf("}\n");
        bs_prox_free(prox);
        if (per) fclose(per);
    }
    return 0;
}
