/* The whole 1 kHz controller tick of biped_slide in C: the API.
 *
 * Hand-written (not generated).  `biped-slide codegen --controller --out DIR` writes it beside the
 * generated parts: bs_tick_config.h (the robot's sizes), bs_tick_model.c (the configured parameters
 * and the glue to the CasADi functions) and biped_slide_terms.c (the model, equation and QP-assembly
 * functions).  Each stage below mirrors one Python function of biped_slide.controller (named beside it),
 * so a change to the Python twin ports line for line.
 *
 * Life cycle:
 *     bs_tick *s = bs_tick_create();          parameters baked in at generation (bs_tick_default_params)
 *     bs_tick_reset(s, BS_SLIDING, 0.15);      mode and initial friction estimate (NAN: mu_0)
 *     int rc = bs_tick_step(s, q, v, force, t, tau, &record);   once per control period
 *     bs_tick_destroy(s);
 * bs_tick_create is the only call that allocates (one block of bs_tick_size() bytes, or none with
 * bs_tick_init on memory of the caller's); bs_tick_step never allocates, never blocks, and always writes a
 * finite torque.
 *
 * Units SI; q, v are the generalised coordinates and velocities (BS_NQ each) in the robot description's
 * order, force the measured contact force [F_x, F_y] on the robot in the paper plane (N), t the time (s),
 * tau the torques of the BS_NACT actuated joints (N m, or N for a prismatic joint).
 */
#ifndef BS_TICK_H
#define BS_TICK_H

#include "bs_tick_config.h"

#ifdef __cplusplus
extern "C" {
#endif

/* Modes (biped_slide.controller.modes.Mode, in its order). */
enum { BS_SLIDING = 0, BS_STOPPING = 1, BS_STANDING = 2, BS_N_MODES = 3 };

/* Return codes of bs_tick_step. */
enum {
    BS_TICK_OK = 0,            /* the QP was solved; tau is its torque (in flight the landing law's, or zero) */
    BS_TICK_INVALID_INPUT = 1, /* q, v or t not finite: tau is the last good torque, clipped; no state changed */
    BS_TICK_QP_FAILED = 2,     /* the QP failed: tau is the last good torque, clipped (in flight as BS_TICK_OK) */
    BS_TICK_NULL_ARGUMENT = -1 /* a NULL pointer was passed; nothing written but a zero tau if tau was given */
};

/* QP statuses (TickRecord.qp_status: the strings of bs_qp_status_name). */
enum {
    BS_QP_HOT_START = 0,        /* "HOT_START": the last active set is still optimal */
    BS_QP_SOLVED = 1,           /* "ACTIVE_SET_SOLVED": the dual active-set solver, then the polish */
    BS_QP_NON_FINITE = 2,       /* "non_finite_qp": the assembled stacks are not finite */
    BS_QP_INVALID_INPUT = 3,    /* "invalid_input": q, v or t not finite (no QP) */
    BS_QP_SINGULAR = 4,         /* "ACTIVE_SET_SINGULAR": a KKT system was singular */
    BS_QP_INFEASIBLE = 5,       /* "ACTIVE_SET_INFEASIBLE" */
    BS_QP_MAX_ITER = 6,         /* "ACTIVE_SET_MAX_ITER" */
    BS_QP_INACCURATE = 7,       /* "ACTIVE_SET_INACCURATE": residuals above 1e-6 */
    BS_QP_N_STATUS = 8
};

/* What one tick computed: the fields of biped_slide.controller.balance.TickRecord, same names, same units.
 * mode is a BS_* mode (TickRecord.mode is its name), qp_status a BS_QP_* code (TickRecord.qp_status its
 * bs_qp_status_name), the int flags are 0/1 (TickRecord's bools).  Not computed values are NAN, as in Python. */
typedef struct {
    double t, foot_speed, mu_est, mu_used, mu_equation, E, U, U_dot, U_ref, delta_U, beta_E, beta_U, torso_coefficient;
    double U_dot_ref, U_ddot_ref;
    double posture_ref[BS_NPOSTURE], posture_dot_ref[BS_NPOSTURE], posture_ddot_ref[BS_NPOSTURE];
    double slack_U, slack_posture[BS_NPOSTURE];
    double fx_pred, fy_pred;
    double tau[BS_NACT];
    int mode, switched, qp_ok, qp_status, qp_iterations, fallback, flight, force_held;
} bs_tick_record;

/* ---- parameters (biped_slide.config; one set per mode: Table 2 sliding, Table 3 stopping and standing) ---- */
typedef struct { double rho_E, delta_rho_E, rho_U, delta_rho_U, delta_theta, delta_thetadot, beta_theta, beta_thetadot,
                 theta_ref, integral_rate, integral_max, integral_hold_time; } bs_torso_params;
typedef struct { double kp1, delta_x, kd1, kc, kp2, delta_xdot; } bs_pd_params;
typedef struct { double mu_0, mu_abs_max, friction_margin, fy_min, alpha, slid_mu; } bs_friction_params; /* fy_min [N], alpha
                 the filter's 1 - exp(-dt / T) (1 without a filter), as biped_slide.controller.friction computes them */
typedef struct { double stop_speed, stop_time, slip_speed, stuck_time; } bs_switch_params;
typedef struct { int enabled, pace_shift, plan_shift, capture; double duration, pace_speed, exit_duration,
                 reversal_duration, plan_rate, capture_max_rate, capture_max_accel; } bs_stopping_params;
                 /* plan_rate: the stopping PD's saturated U rate (pd.saturated_rate) */
typedef struct { double slope_speed, stick_margin, alpha, preview_duration; } bs_ground_params; /* alpha the
                 filter's 1 - exp(-dt / time_constant) (1 without a filter), as biped_slide.controller.ground computes
                 it; preview_duration [s], 0: no preview of the ground map */
/* The ground map (preview.SlopePreview's kinks): n slope changes, x ascending [m], the ground's angle before and
 * after each [rad]; at most BS_MAP_MAX. */
#define BS_MAP_MAX 32
typedef struct { int n; double x[BS_MAP_MAX], before[BS_MAP_MAX], after[BS_MAP_MAX]; } bs_ground_map;
/* The state of preview.SlopePreview: ahead -1 for None, t_cross NAN for None. */
typedef struct { int ahead; double direction, mu_last, t_cross, mu_before; } bs_preview;
/* The state of stopping.ReversalBlend: direction 0 when no reversal is expected, t_reversal NAN before it. */
typedef struct { double direction, t_reversal, mu_before, mu_before_last; } bs_reversal;
/* flight (config.FlightParams): landing 1 for the landing law (flight.LandingLaw), 0 for zero torque; the leg's
 * extension_rate [m/s] and extension_max [m], the PD on the CoM's height above the foot height_kp [1/s^2],
 * height_kd [1/s]. */
typedef struct { int landing; double extension_rate, extension_max, height_kp, height_kd; } bs_flight_params;
/* The state of rate.ParameterRate: U_prev NAN before a tick of the mode. */
typedef struct { double U_prev, U_dot_prev, stage1, value; } bs_parameter_rate;

/* One mode's QP (a Formulation of biped_slide.controller.formulation, eliminated-force form). */
typedef struct {
    int n, n_eq, n_in;             /* variables, equality rows, inequality rows */
    int i_tau, i_delta_U, i_delta_q; /* where tau, delta_U and delta_q (BS_NPOSTURE) start in u; qdd starts at 0 */
    int variable_cost;             /* 1 when weighted tasks make H, g change each tick (written by the assembly) */
    const double *H0, *g0;         /* the constant objective (n x n column-major, n) */
    const double *lower, *upper;   /* the box of u (n each; +-inf where open) */
} bs_qp_layout;

typedef struct {
    double epsilon, alpha_min, alpha_max;
    bs_torso_params torso;
    bs_pd_params pd_U, pd_posture;
    int sliding_contact;           /* 1: the sliding contact (mu_used = mu*), 0: the fixed foot (friction_margin mu_0) */
    int first_order;               /* the equation's U has a velocity term: the task is tracked in velocity */
    int equation_friction;         /* the equation has a friction parameter (it gets mu_equation each tick) */
    double parameter_rate_alpha;   /* 1 - exp(-dt / parameter_rate_time_constant), 0 when that is 0: the gain of
                                      each stage of rate.ParameterRate (the paper's U rate J_U qdot at 0) */
    bs_qp_layout qp;
} bs_mode_params;

typedef struct {
    double dt, gravity, mass;      /* s, m/s^2, the robot's total mass [kg] */
    double tau_max[BS_NACT];
    int posture_joints[BS_NPOSTURE];
    double posture_refs[BS_NPOSTURE];
    int actuated[BS_NACT];         /* the coordinate each actuator drives (B of Eq. 38: B[actuated[i]][i] = 1) */
    double fy_flight;              /* flight.fy_max [N] */
    bs_flight_params flight;
    bs_friction_params friction;
    bs_switch_params sw;
    bs_stopping_params stopping;
    bs_ground_params ground;
    bs_mode_params mode[BS_N_MODES];
} bs_tick_params;

/* The parameters baked in at generation (bs_tick_model.c). */
extern const bs_tick_params bs_tick_default_params;

/* ---- life cycle and the tick ---- */
typedef struct bs_tick bs_tick;

unsigned long bs_tick_size(void);                 /* bytes of a state */
bs_tick *bs_tick_init(void *memory, const bs_tick_params *params); /* a state in the caller's memory (aligned
                                                     for a double, bs_tick_size() bytes); reset to sliding, mu_0 */
bs_tick *bs_tick_create(void);                    /* malloc + bs_tick_init with bs_tick_default_params; NULL if no
                                                     memory */
void bs_tick_destroy(bs_tick *s);                 /* free a state of bs_tick_create (NULL is ignored) */
/* Forget the history: mode (BS_*), friction estimate mu (NAN: mu_0), filters, hysteresis timer, last torque and
 * force, previous U error, the ground estimate (flat, friction unknown), the reversal blend, the torso integral,
 * the solver's hot start.  Returns 0, or -1 for a bad mode or a NULL state. */
int bs_tick_reset(bs_tick *s, int mode, double mu);
/* One tick (BalanceController.step).  record may be NULL.  Returns a BS_TICK_* code. */
int bs_tick_step(bs_tick *s, const double *q, const double *v, const double *force, double t, double *tau,
                 bs_tick_record *record);
/* Replace the parameters (same sizes: a library generated for the same robot, equations and constraints), keeping
 * the history; the solver's hot start is dropped.  Returns 0, or -1 for a NULL argument. */
int bs_tick_set_params(bs_tick *s, const bs_tick_params *params);
/* Give the controller the ground map (SlopePreview.set_map): n kinks (0: none), x strictly ascending and finite
 * [m], the ground's angle before and after each, within +-pi/2 [rad]; the preview under way is forgotten.  A reset
 * keeps the map.  Returns 0, or -1 for a NULL state, n outside 0..BS_MAP_MAX or a bad kink (the map unchanged). */
int bs_tick_set_ground_map(bs_tick *s, int n, const double *x, const double *before, const double *after);
/* bs_tick_step with q, v, force and t packed in one buffer in = [q (BS_NQ), v (BS_NQ), fx, fy, t] (fewer arguments
 * for a foreign-function caller such as Python's ctypes).  record may be NULL. */
int bs_tick_step_packed(bs_tick *s, const double *in, double *tau, bs_tick_record *record);
int bs_tick_mode(const bs_tick *s);               /* the current mode */
const char *bs_qp_status_name(int status);        /* TickRecord.qp_status of a BS_QP_* code */
const char *bs_mode_name(int mode);               /* "sliding", "stopping", "standing" */

/* The last tick's QP of a mode and its solution, for inspection (pointers into the state, valid until the next
 * step): out[0..8] = H, g, A, b, C, l, u, lower, upper; out[9] = x (n); out[10] = duals [y, z, z_box];
 * out[11] = stats [equality residual, violation, stationarity residual].  Returns 0, or -1 for a bad mode. */
int bs_tick_qp_buffers(bs_tick *s, int mode, double **out);

/* ---- the stages, each the twin of one Python function (exported for the unit tests) ---- */
/* FrictionEstimator.update: *mu, *valid updated in place; returns mu*. */
double bs_friction_update(const bs_friction_params *p, double *mu, int *valid, double fx, double fy);
/* ModeSwitch.update: *mode, *slow_since (NAN for None) updated; returns 1 when the mode changed. */
int bs_mode_switch(const bs_switch_params *p, int *mode, double *slow_since, double foot_speed, double t, int prepare,
                   int can_stick);
/* GroundEstimate.update: *slope, *mu (INFINITY: unknown) updated in place from the foot centre's velocity. */
void bs_ground_update(const bs_ground_params *p, double *slope, double *mu, double foot_vx, double foot_vy,
                      double mu_star, int in_contact);
int bs_ground_can_stick(const bs_ground_params *p, double slope, double mu);  /* GroundEstimate.can_stick */
double bs_ground_mu_star_after(double slope, double mu, double direction);     /* GroundEstimate.mu_star_after */
double bs_time_to_stop(double foot_speed, double decel);                      /* stopping.time_to_stop */
double bs_shift_time(double mu, double y_com, double gravity, double rate);  /* stopping.shift_time */
double bs_planned_duration(const bs_stopping_params *p, double mu, double y_com, double gravity); /* planned_duration */
double bs_capture_error(double rate, double x, double Lc, double speed, double mu, double y, double mass,
                        double gravity);                                       /* stopping.capture_error */
double bs_capture_rate(const bs_stopping_params *p, double x, double Lc, double com_speed, double mu, double y,
                       double mass, double gravity);                           /* stopping.capture_rate */
int bs_should_prepare_stop(const bs_stopping_params *p, double foot_speed, double decel, int stopping,
                           double com_speed, double duration);                 /* stopping.should_prepare_stop */
double bs_paced_target(const bs_stopping_params *p, double U_ref, double mu, double y_com, double com_speed,
                       double foot_speed, double decel, double duration);                       /* stopping.paced_target */
/* ReversalBlend.reset and .update: 1 and *mu_equation written when the equation takes a blended friction
 * parameter this tick, 0 (None) when it takes mu*. */
void bs_reversal_reset(bs_reversal *r);
int bs_reversal_update(const bs_stopping_params *p, bs_reversal *r, double t, double com_speed, double foot_speed,
                       double accel, double mu_est, double mu_after, int can_stick, double *mu_equation);
/* SlopePreview.reset and .update: 1 and *mu_equation written when the equation takes a previewed friction
 * parameter this tick, 0 (None) when it takes mu*. */
void bs_preview_reset(bs_preview *r);
int bs_preview_update(const bs_ground_map *map, double duration, bs_preview *r, double t, double x_foot,
                      double com_speed, double mu_est, double mu_kinetic, double *mu_equation);
/* ParameterRate.reset and .update (alpha > 0): r after this tick, the part of U's rate from its parameters. */
void bs_parameter_rate_reset(bs_parameter_rate *r);
double bs_parameter_rate_update(bs_parameter_rate *r, double alpha, double dt, double U, double U_dot, int restart);
void bs_torso_coefficient(const bs_torso_params *p, double E, double u_error_prev, double *beta_E,
                          double *beta_U);                                     /* torso.torso_recovery_coefficient */
double bs_torso_angle_error(const bs_torso_params *p, double theta);          /* torso.torso_angle_error */
double bs_equilibrium_offset(const bs_torso_params *p, double theta, double thetadot, double coefficient,
                             double integral);                                 /* torso.equilibrium_offset */
double bs_torso_integral(const bs_torso_params *p, double integral, double theta, double coefficient,
                         double dt, double thetadot);                          /* torso.torso_integral */
void bs_saturated_pd(const bs_pd_params *p, double x_ref, double x, double xdot, double *xdot_ref,
                     double *xddot_ref);                                       /* pd.saturated_pd */
/* flight.flight_task_map and flight.landing_torque: the torque that puts [task; y_dd] = target in free flight, from
 * D (BS_NQ x BS_NQ, symmetric), h = C qd + G (BS_NQ), the actuated coordinates, the equation's task row (n_posture)
 * and drift, J_com_rel (2 x n_posture, column-major: its second row is the CoM height's) and that row's drift
 * Jdot_y qd_p; regularised least squares, clipped to +-tau_max; zero when not finite.  Returns 0, -1 if zero. */
int bs_flight_torque(const double *D, const double *h, const int *actuated, const double *task_row, double task_drift,
                     const double *J_com_rel, double drift_y, const double *target, const double *tau_max, double *tau);
/* The fallback torque: tau = clip(tau_last, -tau_max, tau_max) (BalanceController._fallback). */
void bs_fallback_torque(const double *tau_last, const double *tau_max, double *tau);

/* The QP solver (bs_qp.c): min 1/2 x'Hx + g'x, A x = b, l <= C x <= u, lower <= x <= upper, dense column-major.
 * prob = {H, g, A, b, C, l, u, lower, upper}; dims = {n, n_eq, n_in}.  A dual active-set method (Goldfarb and
 * Idnani's, each step one KKT solve) from the equality-constrained minimum.  act (n_in + n ints) receives the
 * active set in kkt.c's convention; x (n) the solution.  work: BS_QP_WORK(n, n_eq, n_in) doubles, iwork:
 * BS_QP_IWORK(n, n_eq, n_in) ints.  Returns a BS_QP_* code (BS_QP_SOLVED on success) and the iterations. */
#define BS_QP_M(n, n_eq, n_in) (2 * (n) + (n_eq) + (n_in))
#define BS_QP_WORK(n, n_eq, n_in) (BS_QP_M(n, n_eq, n_in) * (BS_QP_M(n, n_eq, n_in) + 2) + 2 * (n) + (n_in) + (n))
#define BS_QP_IWORK(n, n_eq, n_in) (3 * (n) + 2 * (n_in))
int bs_qp_solve(const int *dims, const double *const *prob, int max_iter, int *act, double *x, double *work,
                int *iwork, int *iterations);

/* kkt.c (shared with the Python controller): the polish, the hot start, the stack check, and the dense solve
 * both kkt.c and qp_active_set.c use (K m x m, leading dimension m_max, solution left in rhs; 0 or -1). */
int bs_lu_solve(double *K, double *rhs, int m, int m_max);
int bs_kkt_polish(const int *dims, void *const *p, double tol);
int bs_kkt_hot(const int *dims, void *const *p, double tol);
int bs_stacks_ok(const int *dims, void *const *p);

/* ---- generated glue (bs_tick_model.c) ---- */
/* model_terms at (q, v): the contact point p_c (2), J_pc (2 x BS_NQ), com_rel (2), J_com_rel
 * (2 x BS_NQ - BS_NBASE), the centroidal angular momentum Lc (1). */
int bs_model_kinematics(const double *q, const double *v, double *p_c, double *J_pc, double *com_rel,
                        double *J_com_rel, double *Lc, long long *iw, double *w);
/* The mode's convergence equation at (q_p, qd_p) with its friction parameter mu: E, U, J_U (n_posture). */
int bs_model_equation(int mode, const double *qp, const double *dqp, double mu, double *E, double *U, double *J_U,
                      long long *iw, double *w);
/* In flight (flight.flight_task_map's terms): model_terms' D (BS_NQ x BS_NQ), h = C qd + G (BS_NQ) and com_rel_drift
 * (2) at (q, v), and the mode's equation's task_row (n_posture) and task_drift (1) with friction parameter mu. */
int bs_model_flight(int mode, const double *q, const double *v, double mu, double *D, double *h, double *com_rel_drift,
                    double *task_row, double *task_drift, long long *iw, double *w);
/* The mode's QP assembly (compiled_qp.qp_function): p = mu, U task reference, posture accelerations, alpha_min,
 * alpha_max (the equation's own parameters are baked in); writes A, b, C, l, u, the force map S (2 x BS_NQ), s0 (2),
 * and H, g when the mode's cost is variable. */
int bs_model_qp(int mode, const double *q, const double *v, double mu, double task_ref, const double *posture_ddot,
                double alpha_min, double alpha_max, double *A, double *b, double *C, double *l, double *u, double *S,
                double *s0, double *H, double *g, long long *iw, double *w);

#ifdef __cplusplus
}
#endif
#endif
