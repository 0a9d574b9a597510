/* One control period of the reference simulator: contact dynamics, impacts, integration, terrain and friction.
 *
 * Hand-written (not generated).  biped_slide.sim.reference_compiled compiles it on first use into the
 * build cache, together with the CasADi-generated C of three functions of the model: model_terms (the
 * terms of Eq. 38 and the contact point's Jacobian), reference_kinematics (the foot sphere's centre and
 * the joints' positions) and reference_push (the Jacobian of a point of a link).  Python passes their
 * function pointers and argument, result and work arrays, set up by output name, in the bs_ref struct.
 *
 * Python reference: the Python backend of ReferenceSimulator in biped_slide/sim/reference.py
 * (_accelerations, _lift_off, _impulse, _step_python, _update_geometry, _reset_python, _fall_code) and
 * Terrain.closest, Terrain.height, Terrain.arc_length and Friction in biped_slide/sim/terrain.py.  This
 * file mirrors them line for line: the same branches, thresholds and order of operations.
 *
 * Matrices are column-major (the generated functions' layout): element (i, j) of an r-row matrix is
 * M[i + j * r].  No allocation: the caller passes every buffer, the work buffer included
 * (bs_ref_work_size doubles).
 */
#include <math.h>
#include <stddef.h>

#include "native_loop.h"

#ifndef M_PI
#define M_PI 3.14159265358979323846
#endif

/* The structs shared with Python (bs_call, bs_ref, bs_ref_loop, the types bs_int and bs_fn, and their layout
 * functions), generated from their one definition in reference_compiled.py (biped_slide.cstruct) into the
 * build's folder. */
#include "bs_reference_layout.h"

/* ------------------------------------------------------------------ small helpers */

static int call(const bs_call *f) { return f->fn(f->arg, f->res, f->iw, f->w, 0); }

/* Solve M X = Y in place: M (m x m, leading dimension m) is overwritten by its elimination and Y
 * (m x nrhs, leading dimension m) by X.  Gaussian elimination with partial pivoting.  0, or -1 for a
 * singular (or non-finite) M. */
static int solve(int m, double *M, double *Y, int nrhs)
{
    int c, i, j, k;
    for (c = 0; c < m; ++c) {
        int piv = c;
        double best = fabs(M[c + c * m]);
        for (i = c + 1; i < m; ++i) {
            double a = fabs(M[i + c * m]);
            if (a > best) {
                best = a;
                piv = i;
            }
        }
        if (!(best > 0.0) || !isfinite(best)) return -1;
        if (piv != c) {
            double t;
            for (j = c; j < m; ++j) {
                t = M[c + j * m];
                M[c + j * m] = M[piv + j * m];
                M[piv + j * m] = t;
            }
            for (k = 0; k < nrhs; ++k) {
                t = Y[c + k * m];
                Y[c + k * m] = Y[piv + k * m];
                Y[piv + k * m] = t;
            }
        }
        for (i = c + 1; i < m; ++i) {
            double f = M[i + c * m] / M[c + c * m];
            if (f == 0.0) continue;
            for (j = c + 1; j < m; ++j) M[i + j * m] -= f * M[c + j * m];
            for (k = 0; k < nrhs; ++k) Y[i + k * m] -= f * Y[c + k * m];
        }
    }
    for (k = 0; k < nrhs; ++k) {
        double *y = Y + k * m;
        for (i = m - 1; i >= 0; --i) {
            double s = y[i];
            for (j = i + 1; j < m; ++j) s -= M[i + j * m] * y[j];
            y[i] = s / M[i + i * m];
        }
    }
    return 0;
}

/* The work buffer's pieces. */
#define W_K(s) ((s)->work)                                              /* (nq + 2)^2 */
#define W_X(s) (W_K(s) + ((s)->nq + 2) * ((s)->nq + 2))                 /* 2 (nq + 2) */
#define W_RHS(s) (W_X(s) + 2 * ((s)->nq + 2))                           /* nq */
#define W_QDD(s) (W_RHS(s) + (s)->nq)                                   /* nq */
#define W_JF(s) (W_QDD(s) + (s)->nq)                                    /* 2 nq */
#define W_DJT(s) (W_JF(s) + 2 * (s)->nq)                                /* 2 nq */
#define W_VNEW(s) (W_DJT(s) + 2 * (s)->nq)                              /* nq */

/* Doubles of work buffer a simulator of nq coordinates needs. */
int bs_ref_work_size(int nq) { return (nq + 2) * (nq + 2) + 2 * (nq + 2) + 7 * nq; }

/* (2 x nq) times (nq): out = J v. */
static void mat2_vec(const double *J, const double *v, int nq, double *out)
{
    int i, j;
    for (i = 0; i < 2; ++i) {
        double acc = 0.0;
        for (j = 0; j < nq; ++j) acc += J[i + 2 * j] * v[j];
        out[i] = acc;
    }
}

/* D copied into the leading nq x nq block of the m x m matrix K. */
static void put_D(const bs_ref *s, double *K, int m)
{
    int i, j, nq = s->nq;
    for (j = 0; j < nq; ++j)
        for (i = 0; i < nq; ++i) K[i + j * m] = s->D[i + j * nq];
}

/* ------------------------------------------------------------------ terrain and friction (terrain.py) */

/* Terrain._segment: the piece whose x range holds x, the end pieces continued. */
static int segment(const double *vx, int n_seg, double x)
{
    int i = 0;
    while (i <= n_seg && vx[i] <= x) ++i; /* searchsorted(vx, x, side="right") */
    --i;
    if (i < 0) i = 0;
    if (i > n_seg - 1) i = n_seg - 1;
    return i;
}

/* Terrain.height. */
static double height(const bs_ref *s, double x)
{
    int k = segment(s->vert_x, s->n_seg, x);
    return s->seg_z0[k] + s->slope[k] * (x - s->seg_x0[k]);
}

/* Terrain.closest: the nearest ground point to c, the outward normal, the signed distance and whether the
 * point is a convex kink seen from c.  out: point[2], normal[2], distance; returns at_vertex. */
static int closest(const bs_ref *s, const double *c, double *point, double *normal, double *distance)
{
    const double cx = c[0], cz = c[1];
    double best_gap = INFINITY, bpx = 0.0, bpz = 0.0;
    int best_k = 0, best_clipped = 0, k, last = s->n_seg - 1;
    double dx, dz, side;
    for (k = 0; k < s->n_seg; ++k) {
        const double x0 = s->seg_x0[k], z0 = s->seg_z0[k], ux = s->seg_dx[k], uz = s->seg_dz[k];
        const double along = (cx - x0) * ux + (cz - z0) * uz;
        double clipped = along, px, pz, gap;
        if (k > 0 && clipped < 0.0) clipped = 0.0;
        if (k < last && clipped > s->seg_len[k]) clipped = s->seg_len[k];
        px = x0 + clipped * ux;
        pz = z0 + clipped * uz;
        gap = hypot(cx - px, cz - pz);
        if (gap < best_gap) {
            best_gap = gap;
            best_k = k;
            bpx = px;
            bpz = pz;
            best_clipped = clipped != along;
        }
    }
    dx = s->seg_dx[best_k];
    dz = s->seg_dz[best_k];
    side = (cx - bpx) * -dz + (cz - bpz) * dx;
    point[0] = bpx;
    point[1] = bpz;
    if (best_clipped && best_gap > 1e-12 && side > 0.0) {
        normal[0] = (cx - bpx) / best_gap;
        normal[1] = (cz - bpz) / best_gap;
    } else {
        normal[0] = -dz;
        normal[1] = dx;
        best_clipped = 0;
    }
    *distance = side >= 0.0 ? best_gap : -fabs(side);
    return best_clipped;
}

/* mu under ground x: Friction(s) with s = Terrain.arc_length(x) of the friction's terrain. */
static double friction(const bs_ref *s, double x)
{
    int k;
    double arc;
    if (s->friction_kind == 0 || s->mu_amplitude == 0.0) return s->mu_mean;
    k = segment(s->fric_x, s->n_fric, x);
    arc = s->fric_s0[k] + (x - s->fric_x[k]) * s->fric_stretch[k];
    return s->mu_mean + s->mu_amplitude * sin(2.0 * M_PI * arc / s->mu_wavelength + s->mu_phase);
}

/* _update_geometry: the sphere's centre, the nearest ground point and mu there, for the current q. */
static int update_geometry(bs_ref *s)
{
    if (call(&s->kin)) return -1;
    s->c[0] = s->foot_centre[0];
    s->c[1] = s->foot_centre[1];
    s->at_vertex = closest(s, s->c, s->ground, s->normal, &s->distance);
    s->mu = friction(s, s->c[0]);
    return 0;
}

/* ------------------------------------------------------------------ dynamics */

/* Jacobian of the material point c - r n (where the ground pushes): J_pc + r [n_y; -n_x] J_w. */
static void force_jacobian(const bs_ref *s, double *Jf)
{
    const double tn[2] = {s->normal[1], -s->normal[0]};
    int i, j;
    for (j = 0; j < s->nq; ++j)
        for (i = 0; i < 2; ++i) Jf[i + 2 * j] = s->J_pc[i + 2 * j] + s->r * (tn[i] * s->J_w[j]);
}

/* _lift_off: the ground would have to pull; the foot leaves it.  qdd = D^-1 rhs, F = 0. */
static int lift_off(bs_ref *s, const double *rhs, double *qdd, double *F)
{
    const int nq = s->nq;
    double *K = W_K(s);
    int i;
    s->airborne = 1;
    s->sticking = 0;
    s->lifted = 1;
    put_D(s, K, nq);
    for (i = 0; i < nq; ++i) qdd[i] = rhs[i];
    F[0] = F[1] = 0.0;
    return solve(nq, K, qdd, 1);
}

/* _accelerations: qdd and the contact force F under the torques, for the contact state. */
static int accelerations(bs_ref *s, double *qdd, double *F)
{
    const int nq = s->nq;
    double *rhs = W_RHS(s), *K = W_K(s), *x = W_X(s), *Jf = W_JF(s);
    const double *n = s->normal;
    const double tan[2] = {n[1], -n[0]};
    double cdot[2], dirn[2], curvature, gap, target, mu = s->mu;
    int i, j, m;
    for (i = 0; i < nq; ++i) {
        double acc = 0.0;
        for (j = 0; j < s->n_act; ++j) acc += s->B[i + j * nq] * s->tau[j];
        rhs[i] = acc - s->Cv[i] - s->G[i];
    }
    if (s->push_on) /* a push: + J_p^T f */
        for (j = 0; j < nq; ++j)
            rhs[j] = rhs[j] + (s->push_J[2 * j] * s->push_force[0] + s->push_J[1 + 2 * j] * s->push_force[1]);
    if (s->airborne) {
        put_D(s, K, nq);
        for (i = 0; i < nq; ++i) qdd[i] = rhs[i];
        F[0] = F[1] = 0.0;
        return solve(nq, K, qdd, 1);
    }
    mat2_vec(s->J_pc, s->v, nq, cdot);
    force_jacobian(s, Jf);
    if (s->sticking) {
        double fn, ft;
        m = nq + 2;
        for (i = 0; i < m * m; ++i) K[i] = 0.0;
        put_D(s, K, m);
        for (j = 0; j < nq; ++j)
            for (i = 0; i < 2; ++i) {
                K[j + (nq + i) * m] = -Jf[i + 2 * j];
                K[(nq + i) + j * m] = s->J_pc[i + 2 * j];
            }
        for (i = 0; i < nq; ++i) x[i] = rhs[i];
        for (i = 0; i < 2; ++i) x[nq + i] = -s->drift_pc[i] - s->kd * cdot[i] - s->kp * (s->c[i] - s->anchor[i]);
        if (solve(m, K, x, 1)) return -1;
        F[0] = x[nq];
        F[1] = x[nq + 1];
        fn = n[0] * F[0] + n[1] * F[1];
        ft = tan[0] * F[0] + tan[1] * F[1];
        if (fn < 0.0) return lift_off(s, rhs, qdd, F);
        if (fabs(ft) <= mu * fn + 1e-9) {
            for (i = 0; i < nq; ++i) qdd[i] = x[i];
            return 0;
        }
        s->sticking = 0;
        s->direction = ft > 0 ? -1.0 : 1.0;
    }
    dirn[0] = n[0] - mu * s->direction * tan[0];
    dirn[1] = n[1] - mu * s->direction * tan[1];
    if (s->at_vertex && s->distance > 0) {
        double st = tan[0] * cdot[0] + tan[1] * cdot[1];
        curvature = st * st / s->distance;
    } else {
        curvature = 0.0;
    }
    m = nq + 1;
    put_D(s, K, m);
    for (j = 0; j < nq; ++j) {
        K[j + nq * m] = -Jf[2 * j] * dirn[0] + -Jf[1 + 2 * j] * dirn[1];
        K[nq + j * m] = n[0] * s->J_pc[2 * j] + n[1] * s->J_pc[1 + 2 * j];
    }
    K[nq + nq * m] = 0.0;
    gap = s->distance - s->r;
    target = -(n[0] * s->drift_pc[0] + n[1] * s->drift_pc[1]) - curvature - s->kd * (n[0] * cdot[0] + n[1] * cdot[1]) -
             s->kp * gap;
    for (i = 0; i < nq; ++i) x[i] = rhs[i];
    x[nq] = target;
    if (solve(m, K, x, 1)) return -1;
    if (x[nq] < 0.0) return lift_off(s, rhs, qdd, F);
    for (i = 0; i < nq; ++i) qdd[i] = x[i];
    F[0] = dirn[0] * x[nq];
    F[1] = dirn[1] * x[nq];
    return 0;
}

/* _impulse: an inelastic impact removes the centre's approach velocity along n (stop = 0) or all of it
 * (stop = 1, or when the impulse along n - mu t would reverse the slide). */
static int impulse(bs_ref *s, int stop)
{
    const int nq = s->nq;
    double *K = W_K(s), *Jf = W_JF(s), *X = W_DJT(s), *vnew = W_VNEW(s);
    const double *n = s->normal;
    const double tan[2] = {n[1], -n[0]};
    double A[4], cdot[2], P[2];
    int i, j, k;
    force_jacobian(s, Jf);
    put_D(s, K, nq);
    for (j = 0; j < nq; ++j) /* X = J_f^T, then D^-1 J_f^T */
        for (k = 0; k < 2; ++k) X[j + k * nq] = Jf[k + 2 * j];
    if (solve(nq, K, X, 2)) return -1;
    for (k = 0; k < 2; ++k)
        for (i = 0; i < 2; ++i) {
            double acc = 0.0;
            for (j = 0; j < nq; ++j) acc += s->J_pc[i + 2 * j] * X[j + k * nq];
            A[i + 2 * k] = acc;
        }
    mat2_vec(s->J_pc, s->v, nq, cdot);
    if (!stop) {
        const double sl = tan[0] * cdot[0] + tan[1] * cdot[1];
        const double direction = sl >= 0 ? 1.0 : -1.0;
        double dirn[2], nA[2], p_n, pd[2], cnew[2];
        dirn[0] = n[0] - s->mu * direction * tan[0];
        dirn[1] = n[1] - s->mu * direction * tan[1];
        nA[0] = n[0] * A[0] + n[1] * A[1];
        nA[1] = n[0] * A[2] + n[1] * A[3];
        p_n = -(n[0] * cdot[0] + n[1] * cdot[1]) / (nA[0] * dirn[0] + nA[1] * dirn[1]);
        pd[0] = p_n * dirn[0];
        pd[1] = p_n * dirn[1];
        for (j = 0; j < nq; ++j) vnew[j] = s->v[j] + (X[j] * pd[0] + X[j + nq] * pd[1]);
        mat2_vec(s->J_pc, vnew, nq, cnew);
        if ((tan[0] * cnew[0] + tan[1] * cnew[1]) * direction > 0.0) {
            for (j = 0; j < nq; ++j) s->v[j] = vnew[j];
            s->sticking = 0;
            s->direction = direction;
            s->airborne = 0;
            return 0;
        }
    }
    P[0] = -cdot[0];
    P[1] = -cdot[1];
    if (solve(2, A, P, 1)) return -1;
    for (j = 0; j < nq; ++j) s->v[j] = s->v[j] + (X[j] * P[0] + X[j + nq] * P[1]);
    s->sticking = 1;
    s->airborne = 0;
    s->anchor[0] = s->c[0];
    s->anchor[1] = s->c[1];
    return 0;
}

/* ------------------------------------------------------------------ falls */

/* _fall_code: 0 standing, 1 the torso beyond 90 degrees, 2 the foot off the ground too long, 3 + k joint k of
 * the checked joints below the ground.  Uses the joints of the last update_geometry. */
static int fall_code(const bs_ref *s)
{
    int k;
    if (fabs(s->q[s->theta_index]) > M_PI / 2) return 1;
    if (s->airborne_time > s->max_airborne + 1e-12) return 2;
    for (k = 0; k < s->n_joints; ++k)
        if (s->joints[1 + 2 * k] < height(s, s->joints[2 * k])) return 3 + k;
    return 0;
}

/* ------------------------------------------------------------------ entry points */

/* The model's terms at the current (q, v), evaluated unless still valid. */
static int terms(bs_ref *s)
{
    if (s->terms_valid) return 0;
    if (call(&s->terms)) return -1;
    s->terms_valid = 1;
    return 0;
}

/* The geometry and the fall code of the current q, the contact phase left as it is (a new simulator). */
int bs_ref_geometry(bs_ref *s)
{
    s->terms_valid = 0;
    if (update_geometry(s)) return -1;
    s->fall = fall_code(s);
    return 0;
}

/* _reset_python: the geometry, the contact phase (sticking if the centre is at rest on the ground), no force.
 * q and v are already in their buffers.  0, or -1 if a generated function fails. */
int bs_ref_reset(bs_ref *s)
{
    double cdot[2], sl;
    s->terms_valid = 0;
    if (update_geometry(s) || terms(s)) return -1;
    mat2_vec(s->J_pc, s->v, s->nq, cdot);
    sl = s->normal[1] * cdot[0] + -s->normal[0] * cdot[1];
    s->airborne = s->distance - s->r > 1e-6;
    s->sticking = fabs(sl) < 1e-9 && !s->airborne;
    s->direction = sl >= 0 ? 1.0 : -1.0;
    s->anchor[0] = s->c[0];
    s->anchor[1] = s->c[1];
    s->lifted = 0;
    s->force[0] = s->force[1] = 0.0;
    s->airborne_time = 0.0;
    s->fall = fall_code(s);
    return 0;
}

/* _step_python: one control period under the torques in s->tau, in s->substeps semi-implicit Euler steps.
 * 0; 1 for a non-finite torque (nothing changed); -1 for a singular contact system or a failed generated
 * function (the state is then that of the failing substep). */
int bs_ref_step(bs_ref *s)
{
    const int nq = s->nq;
    double *qdd = W_QDD(s), F[2], cdot[2], approach;
    int i, k;
    for (i = 0; i < s->n_act; ++i)
        if (!isfinite(s->tau[i])) return 1;
    for (k = 0; k < s->substeps; ++k) {
        if (terms(s)) return -1;
        if (s->push_on && call(&s->push)) return -1;
        if (accelerations(s, qdd, F)) return -1;
        for (i = 0; i < nq; ++i) s->v[i] = s->v[i] + s->h * qdd[i];
        for (i = 0; i < nq; ++i) s->q[i] = s->q[i] + s->h * s->v[i];
        s->terms_valid = 0;
        if (update_geometry(s)) return -1;
        s->force[0] = F[0];
        s->force[1] = F[1];
        if (terms(s)) return -1;
        mat2_vec(s->J_pc, s->v, nq, cdot);
        approach = s->normal[0] * cdot[0] + s->normal[1] * cdot[1];
        if (s->airborne) {
            if (s->distance - s->r <= 0.0 && approach < 0.0) {
                if (impulse(s, 0)) return -1;
                s->terms_valid = 0;
            }
        } else if (approach < -s->impact_speed) {
            if (impulse(s, s->sticking)) return -1;
            s->terms_valid = 0;
        } else if (!s->sticking) {
            const double sl = s->normal[1] * cdot[0] + -s->normal[0] * cdot[1];
            if (sl * s->direction <= 0.0) {
                if (impulse(s, 1)) return -1;
                s->terms_valid = 0;
            }
        }
    }
    s->airborne_time = s->airborne ? s->airborne_time + s->dt : 0.0;
    s->fall = fall_code(s);
    return 0;
}

/* The generalised force J_p^T f of the push at the current q (for tests and inspection); 0 or -1. */
int bs_ref_push_force(bs_ref *s, double *out)
{
    int j;
    if (call(&s->push)) return -1;
    for (j = 0; j < s->nq; ++j) out[j] = s->push_J[2 * j] * s->push_force[0] + s->push_J[1 + 2 * j] * s->push_force[1];
    return 0;
}

/* Terrain.closest and mu at a point c (for tests): out = point[2], normal[2], distance, at_vertex, mu(c_x). */
void bs_ref_closest(const bs_ref *s, const double *c, double *out)
{
    out[5] = (double)closest(s, c, out, out + 2, out + 4);
    out[6] = friction(s, c[0]);
}

/* Terrain.height at x (for tests). */
double bs_ref_height(const bs_ref *s, double x) { return height(s, x); }

/* ------------------------------------------------------------------ the closed loop in C */

/* The closed loop of sim/runner.py for at most n ticks: each tick the controller's tick on the state, the
 * last internal step's force and t, then bs_ref_step with its torque (the same bits as the Python loop over
 * ReferenceSimulator.step). It stops after the step with a fall code. Returns the ticks run, or -1 for a
 * torque that is not finite, -2 for a failed step (that tick's step not done). */
long bs_ref_run(bs_ref *s, bs_ref_loop *loop, long n)
{
    for (long k = 0; k < n; ++k) {
        const double *tau =
            bs_loop_tick(&loop->io, k, s->nq, s->q, s->v, s->force, loop->t0 + (double)loop->ticks * loop->dt, s->mu);
        for (int i = 0; i < s->n_act; ++i) s->tau[i] = tau[i];
        const int rc = bs_ref_step(s);
        if (rc) return rc == 1 ? -1 : -2;
        loop->ticks++;
        if (s->fall) return k + 1;
    }
    return n;
}
