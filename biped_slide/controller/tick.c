/* The whole 1 kHz controller tick of biped_slide in C (the API is bs_tick.h): the binding.
 *
 * Hand-written, and no control law in it: each step calls the model's kinematics, the law up to the QP
 * (bs_law_targets), the mode's QP assembly, the solver (bs_qp.c, bs_kkt.c), the landing law in flight
 * (bs_law_landing) and the law's output (bs_law_output), in the order of BalanceController.step.  The law's
 * functions are generated from the Python of biped_slide.controller.law (biped_slide_terms.c); their inputs and
 * outputs are the structs of bs_tick_layout.h, each a block of doubles in the order of the Python structure.
 */
#include <math.h>
#include <stdlib.h>
#include <string.h>

#include "bs_tick.h"
#include "biped_slide_terms.h"

#define ACTIVE_TOL 1e-7 /* solvers.ACTIVE_TOL */
#define QP_MAX_ITER 100

#define M_MAX BS_QP_M(BS_N_MAX, BS_NEQ_MAX, BS_NIN_MAX)

/* One mode's QP: its stacks (the assembly's outputs), the solution, the solver's hot start. */
typedef struct {
    double H[BS_N_MAX * BS_N_MAX], g[BS_N_MAX];
    double A[BS_NEQ_MAX * BS_N_MAX], b[BS_NEQ_MAX], C[BS_NIN_MAX * BS_N_MAX + 1], l[BS_NIN_MAX + 1],
        u[BS_NIN_MAX + 1];
    double S[2 * BS_NQ], s0[2];
    double lower[BS_N_MAX], upper[BS_N_MAX];
    double x[BS_N_MAX], duals[BS_NEQ_MAX + BS_NIN_MAX + BS_N_MAX], stats[3];
    int act[BS_NIN_MAX + BS_N_MAX];
    int hot_valid;
} mode_qp;

struct bs_tick {
    bs_tick_params par;
    bs_tick_state state;
    bs_ground_map map;
    mode_qp qp[BS_N_MODES];
    /* work */
    bs_tick_state state_next;
    bs_tick_inputs in;
    bs_tick_targets targets;
    bs_tick_qp_result result;
    bs_tick_flight_terms flight;
    bs_tick_record record;
    double flight_tau[BS_NACT];
    double K[M_MAX * M_MAX], rhs[M_MAX], x_in[BS_N_MAX], qp_work[BS_QP_WORK(BS_N_MAX, BS_NEQ_MAX, BS_NIN_MAX)];
    int qp_iwork[BS_QP_IWORK(BS_N_MAX, BS_NEQ_MAX, BS_NIN_MAX)];
    long long iw[BS_CASADI_IW + 1];
    double w[BS_CASADI_W + 1];
};

static const char *const QP_STATUS[BS_QP_N_STATUS] = BS_QP_STATUS_NAMES; /* bs_tick_config.h */
static const char *const MODE_NAME[BS_N_MODES] = BS_MODE_NAMES;

const char *bs_qp_status_name(int status) { return status >= 0 && status < BS_QP_N_STATUS ? QP_STATUS[status] : "?"; }
const char *bs_mode_name(int mode) { return mode >= 0 && mode < BS_N_MODES ? MODE_NAME[mode] : "?"; }

/* ------------------------------------------------------------- the law's calls */
/* One generated function of the law: up to 5 inputs and 2 outputs, each a block of doubles. */
typedef int (*law_fn)(const casadi_real **arg, casadi_real **res, casadi_int *iw, casadi_real *w, int mem);

static int call_law(bs_tick *s, law_fn fn, const double *a0, const double *a1, const double *a2, const double *a3,
                    const double *a4, double *r0, double *r1)
{
    const casadi_real *arg[BS_LAW_SZ_ARG];
    casadi_real *res[BS_LAW_SZ_RES];
    int k;
    for (k = 0; k < BS_LAW_SZ_ARG; ++k) arg[k] = 0;
    for (k = 0; k < BS_LAW_SZ_RES; ++k) res[k] = 0;
    arg[0] = a0, arg[1] = a1, arg[2] = a2, arg[3] = a3, arg[4] = a4;
    res[0] = r0, res[1] = r1;
    return fn(arg, res, s->iw, s->w, 0);
}

#define D(x) ((double *)(void *)(x))
#define CD(x) ((const double *)(const void *)(x))

/* -------------------------------------------------------------- the solve */
/* ProxSuiteSolver.solve's flow with this file's solver in ProxSuite's place: the stack check, the hot start
 * (the last polished active set, kkt.c), else the active-set solve and the polish on its active set (kkt.c). */
static int solve_qp(bs_tick *s, int mode, int *iterations)
{
    const bs_qp_layout *L = bs_model_qp_layout(mode);
    mode_qp *Q = &s->qp[mode];
    const int dims[3] = {L->n, L->n_eq, L->n_in};
    void *p[16];
    const double *prob[9];
    int rc, i;
    p[0] = Q->H, p[1] = Q->g, p[2] = Q->A, p[3] = Q->b, p[4] = Q->C, p[5] = Q->l, p[6] = Q->u, p[7] = Q->lower;
    p[8] = Q->upper, p[9] = s->x_in, p[10] = Q->x, p[11] = Q->stats, p[12] = s->K, p[13] = s->rhs, p[14] = Q->act;
    p[15] = Q->duals;
    *iterations = 0;
    if (bs_stacks_ok(dims, p) != 1) {
        Q->hot_valid = 0;
        return BS_QP_NON_FINITE;
    }
    if (Q->hot_valid && bs_kkt_hot(dims, p, ACTIVE_TOL) == 0) return BS_QP_HOT_START;
    for (i = 0; i < 9; ++i) prob[i] = p[i];
    Q->hot_valid = 0;
    rc = bs_qp_solve(dims, prob, QP_MAX_ITER, Q->act, s->x_in, s->qp_work, s->qp_iwork, iterations);
    if (rc != BS_QP_SOLVED) return rc;
    if (bs_kkt_polish(dims, p, ACTIVE_TOL) == 0) {
        Q->hot_valid = 1;
        return BS_QP_SOLVED;
    }
    { /* not polished: the solver's own point, if accurate (ProxSuiteSolver._solve_once) */
        const int n = L->n, n_eq = L->n_eq, n_in = L->n_in;
        double eq_res = 0.0, viol = 0.0;
        int r, j;
        for (r = 0; r < n_eq; ++r) {
            double t = -Q->b[r];
            for (j = 0; j < n; ++j) t += Q->A[r + j * n_eq] * s->x_in[j];
            if (fabs(t) > eq_res) eq_res = fabs(t);
        }
        for (r = 0; r < n_in; ++r) {
            double t = 0.0;
            for (j = 0; j < n; ++j) t += Q->C[r + j * n_in] * s->x_in[j];
            if (Q->l[r] - t > viol) viol = Q->l[r] - t;
            if (t - Q->u[r] > viol) viol = t - Q->u[r];
        }
        for (j = 0; j < n; ++j) {
            if (Q->lower[j] - s->x_in[j] > viol) viol = Q->lower[j] - s->x_in[j];
            if (s->x_in[j] - Q->upper[j] > viol) viol = s->x_in[j] - Q->upper[j];
        }
        if (!(eq_res <= 1e-6 && viol <= 1e-6)) return BS_QP_INACCURATE;
        for (j = 0; j < n; ++j) Q->x[j] = s->x_in[j];
        for (j = 0; j < n_eq + n_in + n; ++j) Q->duals[j] = NAN; /* ProxSuite's multipliers are not at hand */
        Q->stats[0] = eq_res, Q->stats[1] = viol, Q->stats[2] = NAN;
        return BS_QP_SOLVED;
    }
}

/* ------------------------------------------------------------- life cycle */
unsigned long bs_tick_size(void) { return (unsigned long)sizeof(bs_tick); }

int bs_tick_set_params(bs_tick *s, const bs_tick_params *params)
{
    int m, i;
    if (!s || !params) return -1;
    s->par = *params;
    for (m = 0; m < BS_N_MODES; ++m) {
        const bs_qp_layout *L = bs_model_qp_layout(m);
        mode_qp *Q = &s->qp[m];
        memcpy(Q->H, L->H0, sizeof(double) * (size_t)(L->n * L->n));
        memcpy(Q->g, L->g0, sizeof(double) * (size_t)L->n);
        for (i = 0; i < L->n; ++i) {
            Q->lower[i] = L->lower[i];
            Q->upper[i] = L->upper[i];
        }
        Q->hot_valid = 0;
    }
    return 0;
}

bs_tick *bs_tick_init(void *memory, const bs_tick_params *params)
{
    bs_tick *s = memory;
    if (!s || !params) return NULL;
    memset(s, 0, sizeof(*s));
    bs_tick_set_params(s, params);
    bs_tick_reset(s, BS_SLIDING, NAN);
    return s;
}

bs_tick *bs_tick_create(const bs_tick_params *params)
{
    void *memory;
    if (!params) return NULL;
    memory = malloc(sizeof(bs_tick));
    if (!memory) return NULL;
    return bs_tick_init(memory, params);
}

void bs_tick_destroy(bs_tick *s) { free(s); }

int bs_tick_reset(bs_tick *s, int mode, double mu)
{
    int m;
    double code, has_mu;
    if (!s || mode < 0 || mode >= BS_N_MODES) return -1;
    code = (double)mode, has_mu = isnan(mu) ? 0.0 : 1.0;
    if (isnan(mu)) mu = 0.0;
    call_law(s, bs_law_reset, CD(&s->par), &code, &mu, &has_mu, NULL, D(&s->state), NULL);
    for (m = 0; m < BS_N_MODES; ++m) s->qp[m].hot_valid = 0;
    return 0;
}

int bs_tick_set_ground_map(bs_tick *s, int n, const double *x, const double *before, const double *after)
{
    int k;
    const double half_pi = 1.5707963267948966;
    if (!s || n < 0 || n > BS_MAP_MAX || (n > 0 && (!x || !before || !after))) return -1;
    for (k = 0; k < n; ++k) {
        if (!(isfinite(x[k]) && fabs(before[k]) < half_pi && fabs(after[k]) < half_pi)) return -1;
        if (k > 0 && !(x[k] > x[k - 1])) return -1;
    }
    memset(&s->map, 0, sizeof(s->map));
    s->map.n = (double)n;
    for (k = 0; k < n; ++k) s->map.x[k] = x[k], s->map.before[k] = before[k], s->map.after[k] = after[k];
    call_law(s, bs_law_forget_preview, CD(&s->state), NULL, NULL, NULL, NULL, D(&s->state_next), NULL);
    s->state = s->state_next;
    return 0;
}

int bs_tick_mode(const bs_tick *s) { return s ? (int)s->state.mode : -1; }

const bs_tick_state *bs_tick_law_state(const bs_tick *s) { return s ? &s->state : NULL; }

int bs_tick_qp_buffers(bs_tick *s, int mode, double **out)
{
    mode_qp *Q;
    if (!s || mode < 0 || mode >= BS_N_MODES) return -1;
    Q = &s->qp[mode];
    out[0] = Q->H, out[1] = Q->g, out[2] = Q->A, out[3] = Q->b, out[4] = Q->C, out[5] = Q->l, out[6] = Q->u;
    out[7] = Q->lower, out[8] = Q->upper, out[9] = Q->x, out[10] = Q->duals, out[11] = Q->stats;
    return 0;
}

/* --------------------------------------------------------------- the tick */
int bs_tick_step(bs_tick *s, const double *q, const double *v, const double *force, double t, double *tau,
                 bs_tick_record *record)
{
    const bs_qp_layout *L;
    bs_tick_inputs *in;
    bs_tick_targets *T;
    bs_tick_qp_result *R;
    mode_qp *Q;
    int i, j, mode, status, iterations, ok;
    if (!s || !q || !v || !force || !tau) {
        if (tau)
            for (i = 0; i < BS_NACT; ++i) tau[i] = 0.0;
        return BS_TICK_NULL_ARGUMENT;
    }
    /* an input that is not finite: the law's fallback (BalanceController.step) */
    ok = isfinite(t);
    for (i = 0; i < BS_NQ; ++i) ok = ok && isfinite(q[i]) && isfinite(v[i]);
    if (!ok) {
        double code = BS_QP_INVALID_INPUT;
        call_law(s, bs_law_fallback, CD(&s->par), CD(&s->state), &t, &code, NULL, D(&s->record), NULL);
        for (i = 0; i < BS_NACT; ++i) tau[i] = s->record.tau[i];
        if (record) *record = s->record;
        return BS_TICK_INVALID_INPUT;
    }
    /* the model terms the law reads */
    in = &s->in;
    in->t = t;
    in->force[0] = force[0], in->force[1] = force[1];
    for (i = 0; i < BS_NQ; ++i) in->q[i] = q[i], in->v[i] = v[i];
    {
        double J_pc[2 * BS_NQ], J_rel[2 * (BS_NQ - BS_NBASE)];
        bs_model_kinematics(q, v, in->p_c, J_pc, in->com_rel, J_rel, &in->Lc, s->iw, s->w);
        for (j = 0; j < BS_NQ; ++j) in->J_pc_0[j] = J_pc[2 * j], in->J_pc_1[j] = J_pc[2 * j + 1];
        for (j = 0; j < BS_NQ - BS_NBASE; ++j) in->J_com_rel_0[j] = J_rel[2 * j], in->J_com_rel_1[j] = J_rel[2 * j + 1];
    }
    /* the law up to the QP */
    T = &s->targets;
    call_law(s, bs_law_targets, CD(&s->par), CD(&s->map), CD(&s->state), CD(in), NULL, D(&s->state_next), D(T));
    mode = (int)T->mode;
    if (mode < 0 || mode >= BS_N_MODES) mode = BS_SLIDING; /* (the law gives 0, 1 or 2) */
    L = bs_model_qp_layout(mode);
    Q = &s->qp[mode];
    /* the QP: assembly (generated), solve, its solution read off */
    bs_model_qp(mode, &s->par, q, v, T->mu_used, T->task_ref, T->posture_ddot_ref, T->alpha_min, T->alpha_max, Q->A,
                Q->b, Q->C, Q->l, Q->u, Q->S, Q->s0, L->variable_cost ? Q->H : NULL, L->variable_cost ? Q->g : NULL,
                s->iw, s->w);
    status = solve_qp(s, mode, &iterations);
    ok = status == BS_QP_HOT_START || status == BS_QP_SOLVED;
    R = &s->result;
    R->ok = ok, R->status = status, R->iterations = iterations;
    R->fx_pred = R->fy_pred = 0.0;
    if (ok) {
        for (i = 0; i < BS_NACT; ++i) R->tau[i] = Q->x[L->i_tau + i];
        for (j = 0; j < BS_NQ; ++j) {
            R->fx_pred += Q->S[2 * j] * Q->x[j];
            R->fy_pred += Q->S[2 * j + 1] * Q->x[j];
        }
        R->fx_pred += Q->s0[0];
        R->fy_pred += Q->s0[1];
        R->slack_U = Q->x[L->i_delta_U];
        for (i = 0; i < BS_NPOSTURE; ++i) R->slack_posture[i] = Q->x[L->i_delta_q + i];
    } else {
        for (i = 0; i < BS_NACT; ++i) R->tau[i] = NAN;
        R->fx_pred = R->fy_pred = R->slack_U = NAN;
        for (i = 0; i < BS_NPOSTURE; ++i) R->slack_posture[i] = NAN;
    }
    /* in flight with flight.landing: the landing law on the free-flight terms */
    for (i = 0; i < BS_NACT; ++i) s->flight_tau[i] = 0.0;
    if (T->landing != 0.0 && bs_model_flight(mode, &s->par, q, v, T->mu_equation, &s->flight, s->iw, s->w) == 0)
        call_law(s, bs_law_landing, CD(&s->par), CD(&s->state_next), CD(T), CD(&s->flight), NULL, s->flight_tau, NULL);
    /* the law's output: the torque and the record */
    call_law(s, bs_law_output, CD(&s->par), CD(&s->state_next), CD(T), CD(R), s->flight_tau, D(&s->state),
             D(&s->record));
    for (i = 0; i < BS_NACT; ++i) tau[i] = s->record.tau[i];
    if (record) *record = s->record;
    return ok ? BS_TICK_OK : BS_TICK_QP_FAILED;
}

int bs_tick_step_packed(bs_tick *s, const double *in, double *tau, bs_tick_record *record)
{
    if (!in) return bs_tick_step(s, NULL, NULL, NULL, NAN, tau, record);
    return bs_tick_step(s, in, in + BS_NQ, in + 2 * BS_NQ, in[2 * BS_NQ + 2], tau, record);
}
