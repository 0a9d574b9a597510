/* The whole 1 kHz controller tick of biped_slide in C: the API.
 *
 * Hand-written, and only the binding: the control law itself (the friction estimate, the mode switch, the ground
 * estimate, the stopping plan, the reversal blend, the slope preview, the torso recovery, the saturated PDs, the
 * landing law, the torque's fallback) is generated from the Python of biped_slide.controller.law, traced with
 * CasADi into the functions bs_law_targets, bs_law_output, bs_law_landing, bs_law_fallback, bs_law_reset and
 * bs_law_forget_preview of biped_slide_terms.c.  `biped-slide codegen --controller --out DIR` writes this file
 * beside the generated parts: bs_tick_config.h (the robot's sizes), bs_tick_layout.h (the structs below, one double
 * per leaf of the Python structures), bs_tick_model.c (the glue to the model's functions and each mode's QP),
 * bs_tick_params.c (the configured parameters as bs_tick_default_params) and biped_slide_terms.c.
 *
 * Life cycle:
 *     bs_tick *s = bs_tick_create(&bs_tick_default_params);   or bs_tick_init on memory of the caller's
 *     bs_tick_reset(s, BS_SLIDING, 0.15);      mode and initial friction estimate (NAN: friction.mu_0)
 *     int rc = bs_tick_step(s, q, v, force, t, tau, &record);   once per control period
 *     bs_tick_set_params(s, &params);          new parameters at run time, the history kept
 *     bs_tick_destroy(s);
 * bs_tick_create is the only call that allocates (one block of bs_tick_size() bytes, or none with bs_tick_init on
 * memory of the caller's); bs_tick_step never allocates, never blocks, does no I/O, and always writes a finite
 * torque.
 *
 * Units SI; q, v are the generalised coordinates and velocities (BS_NQ each) in the robot description's
 * order, force the measured contact force [F_x, F_y] on the robot in the paper plane (N), t the time (s),
 * tau the torques of the BS_NACT actuated joints (N m, or N for a prismatic joint).
 */
#ifndef BS_TICK_H
#define BS_TICK_H

#include "bs_tick_config.h"
#include "bs_tick_layout.h"

#ifdef __cplusplus
extern "C" {
#endif

/* The modes (BS_SLIDING, BS_STOPPING, BS_STANDING, BS_N_MODES) and the QP statuses (BS_QP_HOT_START ...
 * BS_QP_N_STATUS) are enums of bs_tick_config.h, generated from biped_slide.controller.ctick's tables. */

/* Return codes of bs_tick_step. */
enum {
    BS_TICK_OK = 0,            /* the QP was solved; tau is its torque (in flight the landing law's, or zero) */
    BS_TICK_INVALID_INPUT = 1, /* q, v or t not finite: tau is the last good torque, clipped; no state changed */
    BS_TICK_QP_FAILED = 2,     /* the QP failed: tau is the last good torque, clipped (in flight as BS_TICK_OK) */
    BS_TICK_NULL_ARGUMENT = -1 /* a NULL pointer was passed; nothing written but a zero tau if tau was given */
};

/* The ground map (preview.GroundMap, bs_ground_map of bs_tick_layout.h): at most BS_MAP_MAX slope changes
 * (bs_tick_config.h, preview.MAP_MAX). */

/* One mode's QP (a Formulation of biped_slide.controller.formulation, eliminated-force form): its structure,
 * fixed when the tick is generated (bs_model_qp_layout). */
typedef struct {
    int n, n_eq, n_in;             /* variables, equality rows, inequality rows */
    int i_tau, i_delta_U, i_delta_q; /* where tau, delta_U and delta_q (BS_NPOSTURE) start in u; qdd starts at 0 */
    int variable_cost;             /* 1 when weighted tasks make H, g change each tick (written by the assembly) */
    const double *H0, *g0;         /* the constant objective (n x n column-major, n) */
    const double *lower, *upper;   /* the box of u (n each; +-inf where open) */
} bs_qp_layout;

/* The parameters of the configuration the tick was generated with (bs_tick_params.c; not in the library that
 * Python loads, which is given its parameters at run time). */
extern const bs_tick_params bs_tick_default_params;

/* ---- life cycle and the tick ---- */
typedef struct bs_tick bs_tick;

unsigned long bs_tick_size(void);                 /* bytes of a state */
bs_tick *bs_tick_init(void *memory, const bs_tick_params *params); /* a state in the caller's memory (aligned
                                                     for a double, bs_tick_size() bytes); reset to sliding, mu_0 */
bs_tick *bs_tick_create(const bs_tick_params *params); /* malloc + bs_tick_init; NULL if no memory */
void bs_tick_destroy(bs_tick *s);                 /* free a state of bs_tick_create (NULL is ignored) */
/* Forget the history (bs_law_reset): mode (BS_*), friction estimate mu (NAN: friction.mu_0), filters, timers, last
 * torque and force, the ground estimate, the reversal blend, the torso integral, the solver's hot start.  The
 * ground map is kept.  Returns 0, or -1 for a bad mode or a NULL state. */
int bs_tick_reset(bs_tick *s, int mode, double mu);
/* One tick (BalanceController.step).  record may be NULL.  Returns a BS_TICK_* code. */
int bs_tick_step(bs_tick *s, const double *q, const double *v, const double *force, double t, double *tau,
                 bs_tick_record *record);
/* Replace the parameters (any values; the same robot, equations and constraints), keeping the history; the
 * solver's hot start is dropped.  Returns 0, or -1 for a NULL argument. */
int bs_tick_set_params(bs_tick *s, const bs_tick_params *params);
/* Give the controller the ground map (SlopePreview.set_map): n kinks (0: none), x strictly ascending and finite
 * [m], the ground's angle before and after each, within +-pi/2 [rad]; the preview under way is forgotten.  A reset
 * keeps the map.  Returns 0, or -1 for a NULL state, n outside 0..BS_MAP_MAX or a bad kink (the map unchanged). */
int bs_tick_set_ground_map(bs_tick *s, int n, const double *x, const double *before, const double *after);
/* bs_tick_step with q, v, force and t packed in one buffer in = [q (BS_NQ), v (BS_NQ), fx, fy, t] (fewer arguments
 * for a foreign-function caller such as Python's ctypes).  record may be NULL. */
int bs_tick_step_packed(bs_tick *s, const double *in, double *tau, bs_tick_record *record);
int bs_tick_mode(const bs_tick *s);               /* the current mode */
const bs_tick_state *bs_tick_law_state(const bs_tick *s); /* the law's state (read only) */
const char *bs_qp_status_name(int status);        /* the record's qp_status of a BS_QP_* code */
const char *bs_mode_name(int mode);               /* "sliding", "stopping", "standing" */

/* The last tick's QP of a mode and its solution, for inspection (pointers into the state, valid until the next
 * step): out[0..8] = H, g, A, b, C, l, u, lower, upper; out[9] = x (n); out[10] = duals [y, z, z_box];
 * out[11] = stats [equality residual, violation, stationarity residual].  Returns 0, or -1 for a bad mode. */
int bs_tick_qp_buffers(bs_tick *s, int mode, double **out);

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
/* model_terms at (q, v): the contact point p_c (2), J_pc (2 x BS_NQ, column-major), com_rel (2), J_com_rel
 * (2 x BS_NQ - BS_NBASE, column-major), the centroidal angular momentum Lc (1). */
int bs_model_kinematics(const double *q, const double *v, double *p_c, double *J_pc, double *com_rel,
                        double *J_com_rel, double *Lc, long long *iw, double *w);
/* In flight (the landing law's terms, bs_tick_flight_terms): D, h = C qd + G, the CoM height's row of J_com_rel and
 * its drift, the CoM's height, and the mode's equation's task_row and task_drift with friction parameter mu (its
 * other parameters from par). */
int bs_model_flight(int mode, const bs_tick_params *par, const double *q, const double *v, double mu,
                    bs_tick_flight_terms *out, long long *iw, double *w);
/* The mode's QP assembly (compiled_qp.qp_function): p = mu, U task reference, posture accelerations, alpha_min,
 * alpha_max and the equation's own parameters (from par); writes A, b, C, l, u, the force map S (2 x BS_NQ), s0 (2),
 * and H, g when the mode's cost is variable. */
int bs_model_qp(int mode, const bs_tick_params *par, const double *q, const double *v, double mu, double task_ref,
                const double *posture_ddot, double alpha_min, double alpha_max, double *A, double *b, double *C,
                double *l, double *u, double *S, double *s0, double *H, double *g, long long *iw, double *w);
/* Each mode's QP structure. */
const bs_qp_layout *bs_model_qp_layout(int mode);

#ifdef __cplusplus
}
#endif
#endif
