/* The whole 1 kHz controller tick of biped_slide in C (the API is bs_tick.h).
 *
 * Hand-written (not generated); each stage is the twin of one Python function of biped_slide.controller, named
 * in its comment, written with the same operations in the same order so that the same inputs give the same
 * numbers.  BalanceController.step (balance.py) is bs_tick_step.  The generated parts are the robot's sizes
 * (bs_tick_config.h), the parameters and the glue to the CasADi functions (bs_tick_model.c).
 */
#include <math.h>
#include <stdlib.h>
#include <string.h>

#include "bs_tick.h"

#define ACTIVE_TOL 1e-7 /* solvers.ACTIVE_TOL */
#define QP_MAX_ITER 100
#define FLIGHT_RIDGE 1e-8 /* flight.RIDGE */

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
    /* FrictionEstimator */
    double mu;
    int mu_valid;
    /* ModeSwitch */
    int mode;
    double slow_since; /* NAN: None */
    /* GroundEstimate, ReversalBlend */
    double slope, ground_mu; /* ground_mu INFINITY: unknown */
    bs_reversal reversal;
    /* SlopePreview: the ground map (kept by a reset) and the turn under way */
    bs_ground_map map;
    bs_preview preview;
    /* BalanceController */
    double u_error_prev, tau_last[BS_NACT], force_last[2], U_prev; /* U_prev NAN: None */
    double torso_integral;
    bs_parameter_rate rate; /* ParameterRate */
    int contact_seen;
    double flight_takeoff; /* LandingLaw: the CoM's height above the contact point at take-off, NAN on the ground */
    int flight_ticks;
    mode_qp qp[BS_N_MODES];
    /* work */
    double p_c[2], J_pc[2 * BS_NQ], com_rel[2], J_com_rel[2 * (BS_NQ - BS_NBASE)], J_U[BS_NQ - BS_NBASE];
    double K[M_MAX * M_MAX], rhs[M_MAX], x_in[BS_N_MAX], qp_work[BS_QP_WORK(BS_N_MAX, BS_NEQ_MAX, BS_NIN_MAX)];
    int qp_iwork[BS_QP_IWORK(BS_N_MAX, BS_NEQ_MAX, BS_NIN_MAX)];
    long long iw[BS_CASADI_IW + 1];
    double w[BS_CASADI_W + 1];
};

static const char *const QP_STATUS[BS_QP_N_STATUS] = {
    "HOT_START", "ACTIVE_SET_SOLVED", "non_finite_qp", "invalid_input", "ACTIVE_SET_SINGULAR",
    "ACTIVE_SET_INFEASIBLE", "ACTIVE_SET_MAX_ITER", "ACTIVE_SET_INACCURATE"};
static const char *const MODE_NAME[BS_N_MODES] = {"sliding", "stopping", "standing"};

const char *bs_qp_status_name(int status) { return status >= 0 && status < BS_QP_N_STATUS ? QP_STATUS[status] : "?"; }
const char *bs_mode_name(int mode) { return mode >= 0 && mode < BS_N_MODES ? MODE_NAME[mode] : "?"; }

/* ------------------------------------------------------------------ stages */
/* torso.clamp (Eq. 26): NaN passes through, as in Python. */
static double clamp(double x, double low, double high) { return x < low ? low : (x > high ? high : x); }

/* FrictionEstimator.update (Eq. 15). */
double bs_friction_update(const bs_friction_params *p, double *mu, int *valid, double fx, double fy)
{
    if (isfinite(fx) && isfinite(fy) && fy > p->fy_min) {
        double bound = p->mu_abs_max, raw = -fx / fy;
        raw = -bound > raw ? -bound : raw; /* min(max(raw, -bound), bound) */
        raw = bound < raw ? bound : raw;
        *mu += p->alpha * (raw - *mu);
        *valid = 1;
    } else {
        *valid = 0;
    }
    return *mu;
}

/* ModeSwitch.update. */
int bs_mode_switch(const bs_switch_params *p, int *mode, double *slow_since, double foot_speed, double t, int prepare,
                   int can_stick)
{
    double speed = isfinite(foot_speed) ? fabs(foot_speed) : INFINITY;
    if (*mode == BS_SLIDING && prepare) {
        *mode = BS_STOPPING;
        *slow_since = NAN;
        return 1;
    }
    if (*mode == BS_STOPPING && !prepare && (speed > p->slip_speed || !can_stick)) {
        *mode = BS_SLIDING;
        return 1;
    }
    if (*mode != BS_STANDING) {
        if (speed < p->stop_speed) {
            if (isnan(*slow_since)) *slow_since = t;
            double hold = p->stuck_time > p->stop_time ? p->stuck_time : p->stop_time; /* max(stop, stuck) */
            if (t - *slow_since >= (can_stick ? p->stop_time : hold)) {
                *mode = BS_STANDING;
                *slow_since = NAN;
                return 1;
            }
        } else {
            *slow_since = NAN;
        }
        return 0;
    }
    if (speed > p->slip_speed) {
        *mode = BS_SLIDING;
        return 1;
    }
    return 0;
}

/* friction.standing_friction: friction_margin times mu_0, or times slid_mu (> 0) once the ground is read. */
static double bs_standing_friction(const bs_friction_params *p, int ground_read)
{
    return p->friction_margin * (ground_read && p->slid_mu > 0.0 ? p->slid_mu : p->mu_0);
}

/* ground.GroundEstimate.update. */
void bs_ground_update(const bs_ground_params *p, double *slope, double *mu, double foot_vx, double foot_vy,
                      double mu_star, int in_contact)
{
    double speed = hypot(foot_vx, foot_vy), raw, s, m;
    if (!(in_contact && speed > p->slope_speed && isfinite(speed) && isfinite(mu_star))) return;
    raw = foot_vx != 0.0 ? atan(foot_vy / foot_vx) : *slope;
    *slope += p->alpha * (raw - *slope);
    s = foot_vx > 0.0 ? 1.0 : -1.0;
    m = s * tan(atan(mu_star) - *slope);
    m = 0.0 > m ? 0.0 : m; /* max(m, 0.0) */
    *mu = isinf(*mu) ? m : *mu + p->alpha * (m - *mu);
}

/* ground.GroundEstimate.can_stick. */
int bs_ground_can_stick(const bs_ground_params *p, double slope, double mu)
{
    return mu >= p->stick_margin * tan(fabs(slope));
}

/* ground.GroundEstimate.mu_star_after. */
double bs_ground_mu_star_after(double slope, double mu, double direction)
{
    double m = isinf(mu) ? 0.0 : mu;
    return tan(slope - copysign(1.0, direction) * atan(m));
}

/* stopping.time_to_stop. */
double bs_time_to_stop(double foot_speed, double decel)
{
    if (!(isfinite(foot_speed) && isfinite(decel)) || decel <= 0.0) return INFINITY;
    return fabs(foot_speed) / decel;
}

/* stopping.shift_time. */
double bs_shift_time(double mu, double y_com, double gravity, double rate)
{
    double omega, k;
    if (!(rate > 0.0 && gravity > 0.0 && y_com > 0.0 && isfinite(mu))) return 0.0;
    omega = sqrt(gravity / y_com);
    k = omega * fabs(mu) * y_com / rate;
    if (k <= 1.0) return 0.0;
    return (sqrt(2.0 * k - 1.0) - 1.0) / omega;
}

/* stopping.planned_duration (rate: p->plan_rate). */
double bs_planned_duration(const bs_stopping_params *p, double mu, double y_com, double gravity)
{
    double T, d;
    if (!p->plan_shift || !(fabs(mu) > 0.0 && gravity > 0.0)) return p->duration;
    T = bs_shift_time(mu, y_com, gravity, p->plan_rate);
    if (T <= 0.0) return p->duration;
    d = T + p->plan_rate / (fabs(mu) * gravity);
    return d > p->duration ? d : p->duration; /* max(duration, d) */
}

/* stopping.capture_error. */
double bs_capture_error(double rate, double x, double Lc, double speed, double mu, double y, double mass, double gravity)
{
    double omega = sqrt(gravity / y), tau, delta, L_stop;
    tau = (speed - rate > 0.0 ? speed - rate : 0.0) / (mu * gravity); /* max(speed - rate, 0) / (mu g) */
    delta = x + mu * y;
    L_stop = Lc - mass * gravity * (delta * tau + 0.5 * rate * tau * tau);
    return x + rate * tau - (L_stop - mass * y * rate) / (mass * y * omega);
}

/* stopping.capture_rate (NAN: no stop to plan). */
double bs_capture_rate(const bs_stopping_params *p, double x, double Lc, double com_speed, double mu, double y,
                       double mass, double gravity)
{
    double s = com_speed >= 0.0 ? 1.0 : -1.0, speed = s * com_speed, mu_s = s * mu, x_s = s * x, L_s = s * Lc;
    double low = 0.0, high, mid;
    int k;
    if (!(mu_s > 0.0 && y > 0.0 && speed > 0.0 && gravity > 0.0)) return NAN;
    high = speed < p->capture_max_rate ? speed : p->capture_max_rate; /* min(speed, capture_max_rate) */
    if (bs_capture_error(0.0, x_s, L_s, speed, mu_s, y, mass, gravity) >= 0.0) return 0.0;
    if (bs_capture_error(high, x_s, L_s, speed, mu_s, y, mass, gravity) <= 0.0) return s * high;
    for (k = 0; k < 40; ++k) {
        mid = 0.5 * (low + high);
        if (bs_capture_error(mid, x_s, L_s, speed, mu_s, y, mass, gravity) < 0.0)
            low = mid;
        else
            high = mid;
    }
    return s * 0.5 * (low + high);
}

/* stopping.should_prepare_stop. */
int bs_should_prepare_stop(const bs_stopping_params *p, double foot_speed, double decel, int stopping, double com_speed,
                           double duration)
{
    double extra;
    if (!p->enabled) return 0;
    if (stopping && p->pace_shift) {
        extra = duration - p->duration;
        extra = 0.0 > extra ? 0.0 : extra; /* max(extra, 0.0) */
        return bs_time_to_stop(com_speed, decel) <= p->exit_duration + extra;
    }
    return bs_time_to_stop(foot_speed, decel) <= duration;
}

/* stopping.paced_target. */
double bs_paced_target(const bs_stopping_params *p, double U_ref, double mu, double y_com, double com_speed,
                       double foot_speed, double decel, double duration)
{
    double s, floor_;
    if (!p->pace_shift) return U_ref;
    if (!(mu * foot_speed > 0.0 && fabs(foot_speed) > p->pace_speed)) return U_ref;
    s = bs_time_to_stop(com_speed, decel) / duration;
    s = 1.0 < s ? 1.0 : s; /* min(s, 1.0) */
    floor_ = s * mu * y_com;
    if (mu > 0.0) return floor_ > U_ref ? floor_ : U_ref; /* max(U_ref, floor) */
    return floor_ < U_ref ? floor_ : U_ref;               /* min(U_ref, floor) */
}

/* stopping.ReversalBlend.reset. */
void bs_reversal_reset(bs_reversal *r)
{
    r->direction = 0.0;
    r->t_reversal = NAN;
    r->mu_before = 0.0;
    r->mu_before_last = 0.0;
}

/* stopping.ReversalBlend.update (t_reversal NAN for None; 0 for None returned, else 1 and *mu_equation). */
int bs_reversal_update(const bs_stopping_params *p, bs_reversal *r, double t, double com_speed, double foot_speed,
                       double accel, double mu_est, double mu_after, int can_stick, double *mu_equation)
{
    double D = p->reversal_duration, w;
    if (r->direction == 0.0) {
        if (can_stick || com_speed == 0.0 || foot_speed * com_speed <= 0.0) return 0;
        if (bs_time_to_stop(com_speed, com_speed > 0.0 ? -accel : accel) >= D) return 0;
        r->direction = com_speed > 0.0 ? 1.0 : -1.0;
        r->mu_before_last = mu_est;
    }
    if (isnan(r->t_reversal)) {
        if (foot_speed * r->direction <= 0.0 || com_speed * r->direction <= 0.0) { /* it has turned */
            r->t_reversal = t;
            r->mu_before = r->mu_before_last;
        } else {
            double T = bs_time_to_stop(com_speed, -accel * r->direction), x;
            if (can_stick || T > 1.5 * D) { /* it will not reverse after all */
                bs_reversal_reset(r);
                return 0;
            }
            r->mu_before_last = mu_est;
            x = T / D;
            x = 1.0 < x ? 1.0 : x; /* min(T / D, 1.0) */
            w = 0.5 * (1.0 - x);
            *mu_equation = (1.0 - w) * mu_est + w * mu_after;
            return 1;
        }
    }
    w = 0.5 + (t - r->t_reversal) / (2.0 * D);
    if (w >= 1.0) {
        bs_reversal_reset(r);
        return 0;
    }
    *mu_equation = (1.0 - w) * r->mu_before + w * mu_est;
    return 1;
}

/* preview.SlopePreview.reset. */
void bs_preview_reset(bs_preview *r)
{
    r->ahead = -1;
    r->direction = 0.0;
    r->mu_last = 0.0;
    r->t_cross = NAN;
    r->mu_before = 0.0;
}

/* preview.SlopePreview.update (ahead -1 and t_cross NAN for None; 0 for None returned, else 1 and *mu_equation). */
int bs_preview_update(const bs_ground_map *map, double duration, bs_preview *r, double t, double x_foot,
                      double com_speed, double mu_est, double mu_kinetic, double *mu_equation)
{
    double D = duration, w, speed, s_, best_d, T, gamma_after;
    int k, best;
    if (D <= 0.0 || map->n == 0 || !(isfinite(x_foot) && isfinite(com_speed))) return 0;
    if (!isnan(r->t_cross)) {
        w = 0.5 + (t - r->t_cross) / (2.0 * D);
        if (w < 1.0) {
            *mu_equation = (1.0 - w) * r->mu_before + w * mu_est;
            return 1;
        }
        r->t_cross = NAN;
    }
    if (r->ahead >= 0 && (map->x[r->ahead] - x_foot) * r->direction <= 0.0) { /* crossed */
        r->ahead = -1;
        r->t_cross = t, r->mu_before = r->mu_last;
        *mu_equation = 0.5 * (r->mu_before + mu_est);
        return 1;
    }
    speed = fabs(com_speed);
    if (speed == 0.0 || !isfinite(mu_kinetic)) {
        r->ahead = -1;
        return 0;
    }
    s_ = com_speed > 0.0 ? 1.0 : -1.0;
    best = -1, best_d = INFINITY; /* SlopePreview._next_kink */
    for (k = 0; k < map->n; ++k) {
        double d = (map->x[k] - x_foot) * s_;
        if (0.0 < d && d < best_d) best = k, best_d = d;
    }
    if (best < 0) {
        r->ahead = -1;
        return 0;
    }
    T = (map->x[best] - x_foot) * s_ / speed;
    if (T >= D || map->after[best] <= map->before[best]) { /* far, or a convex edge */
        r->ahead = -1;
        return 0;
    }
    gamma_after = s_ > 0.0 ? map->after[best] : map->before[best];
    r->ahead = best, r->direction = s_, r->mu_last = mu_est;
    w = 0.5 * (1.0 - T / D);
    *mu_equation = (1.0 - w) * mu_est + w * tan(gamma_after + s_ * atan(mu_kinetic > 0.0 ? mu_kinetic : 0.0));
    return 1;
}

/* rate.ParameterRate.reset. */
void bs_parameter_rate_reset(bs_parameter_rate *r)
{
    r->U_prev = NAN;
    r->U_dot_prev = NAN;
    r->stage1 = 0.0;
    r->value = 0.0;
}

/* rate.ParameterRate.update with a = alpha > 0: the change of U less the trapezoid rule's from q, two stages;
 * restart (in flight) forgets the filter and starts U's history at this tick. */
double bs_parameter_rate_update(bs_parameter_rate *r, double alpha, double dt, double U, double U_dot, int restart)
{
    if (restart) {
        bs_parameter_rate_reset(r);
    } else if (!isnan(r->U_prev)) {
        double raw = (U - r->U_prev) / dt - 0.5 * (U_dot + r->U_dot_prev);
        if (isfinite(raw)) {
            r->stage1 += alpha * (raw - r->stage1);
            r->value += alpha * (r->stage1 - r->value);
        }
    }
    r->U_prev = U, r->U_dot_prev = U_dot;
    return r->value;
}

/* torso.torso_recovery_coefficient (Eqs. 21-22). */
void bs_torso_coefficient(const bs_torso_params *p, double E, double u_error_prev, double *beta_E, double *beta_U)
{
    *beta_E = clamp((p->rho_E - fabs(E)) / p->delta_rho_E, 0.0, 1.0);
    *beta_U = clamp((p->rho_U - fabs(u_error_prev)) / p->delta_rho_U, 0.0, 1.0);
}

#define TORSO_SIGN (-1.0) /* torso.TORSO_SIGN */

/* torso.torso_angle_error (Eq. 23). */
double bs_torso_angle_error(const bs_torso_params *p, double theta)
{
    return clamp(TORSO_SIGN * (p->theta_ref - theta) / p->delta_theta, -1.0, 1.0);
}

/* torso.equilibrium_offset (Eqs. 23-25, with biped_slide's integral term). */
double bs_equilibrium_offset(const bs_torso_params *p, double theta, double thetadot, double coefficient,
                             double integral)
{
    double du_theta = bs_torso_angle_error(p, theta);
    double du_thetadot = clamp(TORSO_SIGN * thetadot / p->delta_thetadot, -1.0, 1.0);
    return coefficient * (p->beta_theta * du_theta + p->beta_thetadot * du_thetadot + integral);
}

/* torso.torso_integral. */
double bs_torso_integral(const bs_torso_params *p, double integral, double theta, double coefficient, double dt,
                         double thetadot)
{
    double error = p->theta_ref - theta;
    if (p->integral_rate == 0.0) return 0.0;
    if (error * thetadot > 0.0 && fabs(error) < p->integral_hold_time * fabs(thetadot)) return integral; /* hold */
    integral += dt * coefficient * p->integral_rate * bs_torso_angle_error(p, theta);
    return clamp(integral, -p->integral_max, p->integral_max);
}

/* pd.saturated_pd (Eqs. 36-37). */
void bs_saturated_pd(const bs_pd_params *p, double x_ref, double x, double xdot, double *xdot_ref, double *xddot_ref)
{
    double r = p->kp1 * clamp((x_ref - x) / p->delta_x, -1.0, 1.0) - p->kd1 * clamp(p->kc * xdot, -1.0, 1.0);
    *xdot_ref = r;
    *xddot_ref = p->kp2 * clamp((r - xdot) / p->delta_xdot, -1.0, 1.0);
}

/* flight.flight_task_map and flight.landing_torque: the free-flight map [task; y_dd] = A tau + b and its
 * regularised least-squares torque, clipped; zero (and -1) when not finite. */
int bs_flight_torque(const double *D, const double *h, const int *actuated, const double *task_row, double task_drift,
                     const double *J_com_rel, double drift_y, const double *target, const double *tau_max, double *tau)
{
    double X[(BS_NACT + 1) * BS_NQ], K[BS_NQ * BS_NQ], A[2 * BS_NACT], b[2], r[2], M[BS_NACT * BS_NACT], trace, ridge;
    int i, j, c, ok = 1;
    /* X = D^-1 [B, h]: B's columns are unit vectors at the actuated coordinates */
    for (c = 0; c <= BS_NACT && ok; ++c) {
        double *x = X + c * BS_NQ;
        for (j = 0; j < BS_NQ; ++j) x[j] = c < BS_NACT ? (j == actuated[c] ? 1.0 : 0.0) : h[j];
        memcpy(K, D, sizeof(K));
        ok = bs_lu_solve(K, x, BS_NQ, BS_NQ) == 0;
    }
    /* A = [task_row; J_y] qdd_p per unit torque, b = the same at zero torque (qdd_p = -X_h) + the drifts */
    for (c = 0; c <= BS_NACT && ok; ++c) {
        const double *x = X + c * BS_NQ + BS_NBASE;
        double a0 = 0.0, a1 = 0.0;
        for (j = 0; j < BS_NQ - BS_NBASE; ++j) {
            a0 += task_row[j] * (c < BS_NACT ? x[j] : -x[j]);
            a1 += J_com_rel[2 * j + 1] * (c < BS_NACT ? x[j] : -x[j]);
        }
        if (c < BS_NACT)
            A[2 * c] = a0, A[2 * c + 1] = a1;
        else
            b[0] = a0 + task_drift, b[1] = a1 + drift_y;
    }
    if (ok) {
        /* (A^T A + ridge I) tau = A^T (target - b), ridge = FLIGHT_RIDGE trace(A^T A) */
        trace = 0.0;
        for (i = 0; i < BS_NACT; ++i)
            for (j = 0; j < BS_NACT; ++j) {
                M[i + BS_NACT * j] = A[2 * i] * A[2 * j] + A[2 * i + 1] * A[2 * j + 1];
                if (i == j) trace += M[i + BS_NACT * j];
            }
        ridge = FLIGHT_RIDGE * trace;
        if (!(ridge > 0.0)) ridge = FLIGHT_RIDGE;
        for (i = 0; i < BS_NACT; ++i) M[i + BS_NACT * i] += ridge;
        r[0] = target[0] - b[0], r[1] = target[1] - b[1];
        for (i = 0; i < BS_NACT; ++i) tau[i] = A[2 * i] * r[0] + A[2 * i + 1] * r[1];
        ok = bs_lu_solve(M, tau, BS_NACT, BS_NACT) == 0;
    }
    for (i = 0; i < BS_NACT && ok; ++i) ok = isfinite(tau[i]);
    if (!ok)
        for (i = 0; i < BS_NACT; ++i) tau[i] = 0.0;
    bs_fallback_torque(tau, tau_max, tau); /* np.minimum(np.maximum(tau, -tau_max), tau_max) */
    return ok ? 0 : -1;
}

/* LandingLaw.reset: on the ground, the next flight reads its take-off height anew. */
static void flight_reset(bs_tick *s)
{
    s->flight_takeoff = NAN;
    s->flight_ticks = 0;
}

/* LandingLaw.torque: the take-off height read on the flight's first tick, the leg's height reference, the torque. */
static void flight_landing(bs_tick *s, int mode, const double *q, const double *v, double mu, double task_ref,
                           double *tau)
{
    const bs_tick_params *par = &s->par;
    const bs_flight_params *f = &par->flight;
    double D[BS_NQ * BS_NQ], h[BS_NQ], drift[2], task_row[BS_NQ - BS_NBASE], task_drift, target[2], y, y_dot, y_ref;
    double extension;
    int i, j;
    y = s->com_rel[1];
    if (isnan(s->flight_takeoff)) s->flight_takeoff = y, s->flight_ticks = 0;
    s->flight_ticks += 1;
    for (i = 0; i < BS_NACT; ++i) tau[i] = 0.0;
    if (!isfinite(task_ref)) return;
    y_dot = 0.0;
    for (j = 0; j < BS_NQ - BS_NBASE; ++j) y_dot += s->J_com_rel[2 * j + 1] * v[BS_NBASE + j];
    extension = f->extension_rate * s->flight_ticks * par->dt;
    y_ref = s->flight_takeoff + (f->extension_max <= extension ? f->extension_max : extension);
    target[0] = task_ref;
    target[1] = f->height_kp * (y_ref - y) - f->height_kd * y_dot;
    if (bs_model_flight(mode, q, v, mu, D, h, drift, task_row, &task_drift, s->iw, s->w) != 0) return;
    bs_flight_torque(D, h, par->actuated, task_row, task_drift, s->J_com_rel, drift[1], target, par->tau_max, tau);
}

/* BalanceController._fallback's torque: np.clip(tau_last, -tau_max, tau_max). */
void bs_fallback_torque(const double *tau_last, const double *tau_max, double *tau)
{
    int i;
    for (i = 0; i < BS_NACT; ++i) {
        double x = tau_last[i];
        x = x < -tau_max[i] ? -tau_max[i] : x;
        tau[i] = x > tau_max[i] ? tau_max[i] : x;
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
        const bs_qp_layout *L = &params->mode[m].qp;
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

bs_tick *bs_tick_create(void)
{
    void *memory = malloc(sizeof(bs_tick));
    if (!memory) return NULL;
    return bs_tick_init(memory, &bs_tick_default_params);
}

void bs_tick_destroy(bs_tick *s) { free(s); }

int bs_tick_reset(bs_tick *s, int mode, double mu)
{
    int m, i;
    if (!s || mode < 0 || mode >= BS_N_MODES) return -1;
    s->mu = isnan(mu) ? s->par.friction.mu_0 : mu; /* FrictionEstimator.reset */
    s->mu_valid = 0;
    s->mode = mode; /* ModeSwitch.reset */
    s->slow_since = NAN;
    s->u_error_prev = INFINITY;
    for (i = 0; i < BS_NACT; ++i) s->tau_last[i] = 0.0;
    s->contact_seen = 0;
    s->force_last[0] = s->force_last[1] = 0.0;
    s->U_prev = NAN;
    s->torso_integral = 0.0;
    bs_parameter_rate_reset(&s->rate);
    s->slope = 0.0; /* GroundEstimate.reset: flat, the friction unknown */
    s->ground_mu = INFINITY;
    bs_reversal_reset(&s->reversal);
    bs_preview_reset(&s->preview);
    flight_reset(s);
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
    s->map.n = n;
    for (k = 0; k < n; ++k) s->map.x[k] = x[k], s->map.before[k] = before[k], s->map.after[k] = after[k];
    bs_preview_reset(&s->preview);
    return 0;
}

int bs_tick_mode(const bs_tick *s) { return s ? s->mode : -1; }

int bs_tick_qp_buffers(bs_tick *s, int mode, double **out)
{
    mode_qp *Q;
    if (!s || mode < 0 || mode >= BS_N_MODES) return -1;
    Q = &s->qp[mode];
    out[0] = Q->H, out[1] = Q->g, out[2] = Q->A, out[3] = Q->b, out[4] = Q->C, out[5] = Q->l, out[6] = Q->u;
    out[7] = Q->lower, out[8] = Q->upper, out[9] = Q->x, out[10] = Q->duals, out[11] = Q->stats;
    return 0;
}

/* -------------------------------------------------------------- the solve */
/* ProxSuiteSolver.solve's flow with this file's solver in ProxSuite's place: the stack check, the hot start
 * (the last polished active set, kkt.c), else the active-set solve and the polish on its active set (kkt.c). */
static int solve_qp(bs_tick *s, int mode, int *iterations)
{
    const bs_qp_layout *L = &s->par.mode[mode].qp;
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

/* --------------------------------------------------------------- the tick */
static void fallback_record(const bs_tick *s, double t, const double *tau, bs_tick_record *r)
{
    int i;
    r->t = t;
    r->foot_speed = r->mu_used = r->mu_equation = r->E = r->U = r->U_dot = r->U_ref = r->delta_U = NAN;
    r->beta_E = r->beta_U = r->torso_coefficient = r->U_dot_ref = r->U_ddot_ref = NAN;
    r->mu_est = s->mu;
    for (i = 0; i < BS_NPOSTURE; ++i) {
        r->posture_ref[i] = s->par.posture_refs[i];
        r->posture_dot_ref[i] = r->posture_ddot_ref[i] = r->slack_posture[i] = NAN;
    }
    r->slack_U = r->fx_pred = r->fy_pred = NAN;
    for (i = 0; i < BS_NACT; ++i) r->tau[i] = tau[i];
    r->mode = s->mode;
    r->switched = r->qp_ok = r->qp_iterations = r->flight = r->force_held = 0;
    r->qp_status = BS_QP_INVALID_INPUT;
    r->fallback = 1;
}

int bs_tick_step(bs_tick *s, const double *q, const double *v, const double *force, double t, double *tau,
                 bs_tick_record *record)
{
    const bs_tick_params *par;
    const bs_mode_params *p;
    const bs_qp_layout *L;
    mode_qp *Q;
    double foot_speed, foot_vy, com_speed, fx, fy, mu_est, decel, mu_used, mu_equation, E, U, U_dot, beta_E, beta_U;
    double coefficient, duration, Lc, capture;
    double delta_U, U_ref, U_dot_ref, U_ddot_ref, task_ref, fx_pred, fy_pred, slack_U;
    double posture_dot_ref[BS_NPOSTURE], posture_ddot_ref[BS_NPOSTURE], slack_posture[BS_NPOSTURE];
    int i, j, mode, switched, prepare, flight, in_contact, force_held, first_order, qp_status, iterations, ok;
    int can_stick;
    if (!s || !q || !v || !force || !tau) {
        if (tau)
            for (i = 0; i < BS_NACT; ++i) tau[i] = 0.0;
        return BS_TICK_NULL_ARGUMENT;
    }
    par = &s->par;
    /* input check (BalanceController.step: the fallback of a non-finite input) */
    ok = isfinite(t);
    for (i = 0; i < BS_NQ; ++i) ok = ok && isfinite(q[i]) && isfinite(v[i]);
    if (!ok) {
        bs_fallback_torque(s->tau_last, par->tau_max, tau);
        if (record) fallback_record(s, t, tau, record);
        return BS_TICK_INVALID_INPUT;
    }
    /* model terms: the foot's and the CoM's horizontal speed */
    bs_model_kinematics(q, v, s->p_c, s->J_pc, s->com_rel, s->J_com_rel, &Lc, s->iw, s->w);
    foot_speed = foot_vy = 0.0;
    for (j = 0; j < BS_NQ; ++j) {
        foot_speed += s->J_pc[2 * j] * v[j];
        foot_vy += s->J_pc[2 * j + 1] * v[j];
    }
    com_speed = 0.0;
    for (j = 0; j < BS_NQ - BS_NBASE; ++j) com_speed += s->J_com_rel[2 * j] * v[BS_NBASE + j];
    com_speed = foot_speed + com_speed;
    /* friction estimate, held over a lost force sample */
    fx = force[0], fy = force[1];
    force_held = !(isfinite(fx) && isfinite(fy));
    if (force_held) {
        fx = s->force_last[0], fy = s->force_last[1];
        mu_est = s->mu;
    } else {
        s->force_last[0] = fx, s->force_last[1] = fy;
        mu_est = bs_friction_update(&par->friction, &s->mu, &s->mu_valid, fx, fy);
    }
    (void)fx;
    /* flight, stop prediction, mode switch */
    in_contact = fy > par->fy_flight;
    flight = s->contact_seen && !in_contact;
    s->contact_seen = s->contact_seen || in_contact;
    /* the signed deceleration (negative: the contact force speeds the robot up), the ground under the foot */
    decel = foot_speed >= 0.0 ? mu_est * par->gravity : -mu_est * par->gravity;
    bs_ground_update(&par->ground, &s->slope, &s->ground_mu, foot_speed, foot_vy, mu_est, in_contact);
    can_stick = bs_ground_can_stick(&par->ground, s->slope, s->ground_mu);
    duration = bs_planned_duration(&par->stopping, mu_est, s->com_rel[1], par->gravity);
    prepare = bs_should_prepare_stop(&par->stopping, foot_speed, decel, s->mode == BS_STOPPING, com_speed, duration);
    capture = NAN;
    if (par->stopping.capture && s->mode != BS_STANDING) { /* plans_capture, baked in; standing reads neither */
        capture = bs_capture_rate(&par->stopping, s->com_rel[0], Lc, com_speed, mu_est, s->com_rel[1], par->mass,
                                  par->gravity);
        prepare = prepare || (s->mode != BS_STOPPING && fabs(capture) >= par->stopping.plan_rate);
    }
    prepare = can_stick && prepare;
    switched = bs_mode_switch(&par->sw, &s->mode, &s->slow_since, foot_speed, t, prepare, can_stick);
    if (switched) {
        s->u_error_prev = INFINITY;
        s->torso_integral = 0.0;
        bs_parameter_rate_reset(&s->rate);
    }
    mode = s->mode;
    p = &par->mode[mode];
    L = &p->qp;
    Q = &s->qp[mode];
    mu_used = p->sliding_contact ? mu_est : bs_standing_friction(&par->friction, !isinf(s->ground_mu));
    /* the mode's convergence equation, its friction parameter blended while a slide turns (ReversalBlend) */
    mu_equation = mu_used;
    if (mode == BS_SLIDING && p->equation_friction) {
        double blended, accel = -mu_est * par->gravity; /* the CoM's, F_x / m with F_y ~ m g */
        double mu_after = bs_ground_mu_star_after(s->slope, s->ground_mu, com_speed);
        if (bs_reversal_update(&par->stopping, &s->reversal, t, com_speed, foot_speed, accel, mu_est, mu_after,
                               can_stick, &blended)) {
            mu_equation = blended;
            bs_preview_reset(&s->preview);
        } else if (s->map.n > 0 && bs_preview_update(&s->map, par->ground.preview_duration, &s->preview, t,
                                                     s->p_c[0], com_speed, mu_est, s->ground_mu, &blended)) {
            mu_equation = blended; /* a slope change of the ground map ahead or just crossed */
        }
    } else {
        if (s->reversal.direction != 0.0) bs_reversal_reset(&s->reversal);
        if (s->preview.ahead >= 0 || !isnan(s->preview.t_cross)) bs_preview_reset(&s->preview);
    }
    bs_model_equation(mode, q + BS_NBASE, v + BS_NBASE, mu_equation, &E, &U, s->J_U, s->iw, s->w);
    first_order = p->first_order;
    if (first_order) {
        U_dot = switched || isnan(s->U_prev) ? 0.0 : (U - s->U_prev) / par->dt;
        s->U_prev = U;
    } else {
        U_dot = 0.0;
        for (j = 0; j < BS_NQ - BS_NBASE; ++j) U_dot += s->J_U[j] * v[BS_NBASE + j];
        /* + the part from the friction parameter (ParameterRate; alpha 0: the paper's J_U qdot) */
        if (p->equation_friction && p->parameter_rate_alpha != 0.0)
            U_dot += bs_parameter_rate_update(&s->rate, p->parameter_rate_alpha, par->dt, U, U_dot, flight);
    }
    /* torso recovery and the equilibrium target (Eqs. 21-27), paced while stopping */
    bs_torso_coefficient(&p->torso, E, s->u_error_prev, &beta_E, &beta_U);
    coefficient = beta_E * beta_U;
    delta_U = bs_equilibrium_offset(&p->torso, q[BS_NBASE], v[BS_NBASE], coefficient, s->torso_integral);
    s->torso_integral = bs_torso_integral(&p->torso, s->torso_integral, q[BS_NBASE], coefficient, par->dt,
                                         v[BS_NBASE]);
    U_ref = -p->epsilon * E - delta_U;
    if (mode == BS_STOPPING)
        U_ref = bs_paced_target(&par->stopping, U_ref, mu_est, s->com_rel[1], com_speed, foot_speed, decel, duration);
    s->u_error_prev = U_ref - U;
    /* the saturated PDs (Eqs. 36-37) */
    if (mode == BS_STOPPING && fabs(capture) > par->stopping.plan_rate) { /* the CoM at the planned rate */
        U_dot_ref = -capture;
        U_ddot_ref = par->stopping.capture_max_accel * clamp((U_dot_ref - U_dot) / p->pd_U.delta_xdot, -1.0, 1.0);
    } else {
        bs_saturated_pd(&p->pd_U, U_ref, U, U_dot, &U_dot_ref, &U_ddot_ref);
    }
    task_ref = U_ddot_ref;
    if (first_order) task_ref = U_dot_ref, U_ddot_ref = NAN;
    for (i = 0; i < BS_NPOSTURE; ++i) {
        j = par->posture_joints[i];
        bs_saturated_pd(&p->pd_posture, par->posture_refs[i], q[j], v[j], &posture_dot_ref[i], &posture_ddot_ref[i]);
    }
    /* the QP: assembly (generated), solve */
    bs_model_qp(mode, q, v, mu_used, task_ref, posture_ddot_ref, p->alpha_min, p->alpha_max, Q->A, Q->b, Q->C, Q->l,
                Q->u, Q->S, Q->s0, L->variable_cost ? Q->H : NULL, L->variable_cost ? Q->g : NULL, s->iw, s->w);
    qp_status = solve_qp(s, mode, &iterations);
    ok = qp_status == BS_QP_HOT_START || qp_status == BS_QP_SOLVED;
    /* output: the torque (clipped), the predicted force, the relaxations; the fallback */
    if (ok) {
        for (i = 0; i < BS_NACT; ++i) {
            double x = Q->x[L->i_tau + i];
            x = x > -par->tau_max[i] ? x : -par->tau_max[i]; /* np.minimum(np.maximum(x, -tau_max), tau_max) */
            tau[i] = x < par->tau_max[i] ? x : par->tau_max[i];
            s->tau_last[i] = tau[i];
        }
        fx_pred = fy_pred = 0.0;
        for (j = 0; j < BS_NQ; ++j) {
            fx_pred += Q->S[2 * j] * Q->x[j];
            fy_pred += Q->S[2 * j + 1] * Q->x[j];
        }
        fx_pred += Q->s0[0];
        fy_pred += Q->s0[1];
        slack_U = Q->x[L->i_delta_U];
        for (i = 0; i < BS_NPOSTURE; ++i) slack_posture[i] = Q->x[L->i_delta_q + i];
    } else {
        bs_fallback_torque(s->tau_last, par->tau_max, tau);
        fx_pred = fy_pred = slack_U = NAN;
        for (i = 0; i < BS_NPOSTURE; ++i) slack_posture[i] = NAN;
    }
    if (flight) { /* no contact: the landing law, or zero torque */
        if (par->flight.landing)
            flight_landing(s, mode, q, v, mu_equation, task_ref, tau);
        else
            for (i = 0; i < BS_NACT; ++i) tau[i] = 0.0;
    } else if (s->flight_ticks) {
        flight_reset(s);
    }
    if (record) {
        bs_tick_record *r = record;
        r->t = t, r->foot_speed = foot_speed, r->mu_est = mu_est, r->mu_used = mu_used, r->mu_equation = mu_equation;
        r->E = E, r->U = U;
        r->U_dot = U_dot, r->U_ref = U_ref, r->delta_U = delta_U, r->beta_E = beta_E, r->beta_U = beta_U;
        r->torso_coefficient = coefficient, r->U_dot_ref = U_dot_ref, r->U_ddot_ref = U_ddot_ref;
        for (i = 0; i < BS_NPOSTURE; ++i) {
            r->posture_ref[i] = par->posture_refs[i];
            r->posture_dot_ref[i] = posture_dot_ref[i];
            r->posture_ddot_ref[i] = posture_ddot_ref[i];
            r->slack_posture[i] = slack_posture[i];
        }
        r->slack_U = slack_U, r->fx_pred = fx_pred, r->fy_pred = fy_pred;
        for (i = 0; i < BS_NACT; ++i) r->tau[i] = tau[i];
        r->mode = mode, r->switched = switched, r->qp_ok = ok, r->qp_status = qp_status;
        r->qp_iterations = iterations, r->fallback = !ok, r->flight = flight, r->force_held = force_held;
    }
    return ok ? BS_TICK_OK : BS_TICK_QP_FAILED;
}

int bs_tick_step_packed(bs_tick *s, const double *in, double *tau, bs_tick_record *record)
{
    if (!in) return bs_tick_step(s, NULL, NULL, NULL, NAN, tau, record);
    return bs_tick_step(s, in, in + BS_NQ, in + 2 * BS_NQ, in[2 * BS_NQ + 2], tau, record);
}
