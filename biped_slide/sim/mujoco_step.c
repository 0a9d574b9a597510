/* The MuJoCo world's step in C: MuJoCo's own stages called from one foreign call, with the glue
 * of biped_slide/sim/mujoco_world.py (the friction reference's repeated solve, the sensed contact
 * force, the one face at a kink, the foot's constraint rows) mirrored line for line, so that the
 * compiled step gives the same bits as MuJoCoWorld's Python methods (tests/test_mujoco_compiled.py).
 *
 * A step is   bs_mj_advance (MuJoCo's mj_step2 with the friction reference's solves; the contact
 * force; the integration; the kinematics when the friction or a kink needs the foot's position)
 * then      bs_mj_prepare (the friction at the foot, one face at each kink, mj_step1, the state
 * read out and the foot's constraint rows),
 * the friction at the foot being computed between the two by the caller (any function of x), or by
 * bs_mj_step itself for a friction along the ground (FrictionAlong: the sine of the arc length).
 * Nothing is allocated: the solve's scratch is taken from MuJoCo's own stack in mjData.
 * bs_mj_run runs the closed loop itself for a number of ticks: a C controller's tick, then bs_mj_step.
 *
 * Built against the headers and the libmujoco of the installed `mujoco` package (the same
 * library the Python bindings loaded), whose mjModel and mjData the caller passes by address.
 */
#include <math.h>
#include <string.h>

#include <mujoco/mujoco.h>

#include "native_loop.h"
#include "terrain_friction.h"

/* The structs shared with Python (bs_mj_world, bs_mj_loop and their layout functions), generated from their
 * one definition in mujoco_compiled.py (biped_slide.cstruct) into a folder the build passes as an include
 * dir. */
#include "bs_mujoco_layout.h"

static double min_of(double a, double b) { return b < a ? b : a; }  /* Python's min(a, b) */

/* MuJoCoWorld._solve */
static void solve(const mjModel *m, mjData *d, bs_mj_world *w) {
    int nrows = w->nrows;
    if (!(w->elliptic && nrows)) {
        mj_fwdConstraint(m, d);
        for (int g = 0; g < w->ngeom; g++) w->slid[g] = 0;
        return;
    }
    mjtNum *force = d->efc_force, *vel = d->efc_vel, *kbip = d->efc_KBIP, *qacc = d->qacc;
    double excess = w->excess, stick = w->stick, margin = w->margin;
    int have_other = 0;
    double other = 0.0;
    for (int g = 0; g < w->ngeom; g++) {
        if (w->slid[g] && (!have_other || w->slid_decel[g] > other)) {
            other = w->slid_decel[g];
            have_other = 1;
        }
    }
    for (int r = 0; r < nrows; r++) {
        int adr = w->row_adr[r], ground = w->row_ground[r];
        int known = w->slid[ground] || have_other;
        double decel = w->slid[ground] ? w->slid_decel[ground] : other;
        double b = stick;
        if (known) {
            double v1 = vel[adr + 1], v2 = vel[adr + 2];
            double speed = sqrt(v1 * v1 + v2 * v2);
            if (speed > 0.0) b = min_of(stick, (decel + margin) / speed);
        }
        kbip[4 * (adr + 1) + 1] = b;
        kbip[4 * (adr + 2) + 1] = b;
    }
    mj_referenceConstraint(m, d);
    mj_fwdConstraint(m, d);
    double mu = w->mu * (1.0 - 1e-9);
    mj_markStack(d);
    mjtNum *acc = mj_stackAllocNum(d, d->nefc > 0 ? (size_t)d->nefc : 1);
    for (int pass = 1; pass <= w->passes; pass++) {
        int changed = 0, jacobian_done = 0;
        for (int g = 0; g < w->ngeom; g++) w->slid[g] = 0;
        for (int r = 0; r < nrows; r++) {
            int adr = w->row_adr[r], ground = w->row_ground[r];
            double fn = force[adr], f1 = force[adr + 1], f2 = force[adr + 2];
            double b_now = kbip[4 * (adr + 1) + 1], b;
            if (fn > 0.0 && f1 * f1 + f2 * f2 >= pow(mu * fn, 2.0)) { /* on the cone: sliding */
                double v1 = vel[adr + 1], v2 = vel[adr + 2];
                double speed = sqrt(v1 * v1 + v2 * v2);
                if (speed == 0.0) continue;
                if (!jacobian_done) {
                    mj_mulJacVec(m, d, acc, qacc);
                    jacobian_done = 1;
                }
                double a1 = acc[adr + 1], a2 = acc[adr + 2];
                double decel = -(a1 * v1 + a2 * v2) / speed;
                w->slid[ground] = 1;
                w->slid_decel[ground] = decel;
                double gap = b_now * speed - decel;
                if (0.0 <= gap && gap <= 2.0 * excess) continue;
                b = min_of(stick, (decel + excess) / speed);
            } else if (b_now >= stick) {
                continue;
            } else {
                b = stick;
            }
            kbip[4 * (adr + 1) + 1] = b;
            kbip[4 * (adr + 2) + 1] = b;
            changed = 1;
        }
        if (!changed || pass == w->passes) break;
        mj_referenceConstraint(m, d);
        mj_fwdConstraint(m, d);
    }
    mj_freeStack(d);
}

/* MuJoCoWorld._contacts */
static void contacts(const mjModel *m, const mjData *d, bs_mj_world *w) {
    double fx = 0.0, fz = 0.0, wrench[6];
    int touching = 0, nothers = 0;
    for (int i = 0; i < d->ncon; i++) {
        const mjContact *c = d->contact + i;
        int g1 = c->geom[0], g2 = c->geom[1], robot;
        double sign;
        if (g1 >= 0 && w->is_ground[g1]) {
            robot = g2;
            sign = 1.0; /* the contact frame's force acts on geom2 */
        } else if (g2 >= 0 && w->is_ground[g2]) {
            robot = g1;
            sign = -1.0;
        } else {
            continue;
        }
        if (robot != w->foot) {
            if (nothers < w->capacity) w->others[nothers] = robot;
            nothers++;
            continue;
        }
        touching = 1;
        mj_contactForce(m, d, i, wrench);
        double fn = wrench[0], f1 = wrench[1], f2 = wrench[2];
        const mjtNum *r = c->frame; /* rows: the normal, tangent 1, tangent 2 (world frame) */
        fx += sign * (fn * r[0] + f1 * r[3] + f2 * r[6]);
        fz += sign * (fn * r[2] + f1 * r[5] + f2 * r[8]);
    }
    w->force[0] = fx;
    w->force[1] = fz;
    w->foot_contact = touching;
    w->nothers = nothers < w->capacity ? nothers : w->capacity;
}

/* MuJoCoWorld.step up to its _prepare: 0, or -1 for a torque that is not finite (nothing done). */
int bs_mj_advance(const mjModel *m, mjData *d, bs_mj_world *w, const double *tau) {
    for (int k = 0; k < w->nu; k++)
        if (!isfinite(tau[k])) return -1;
    for (int k = 0; k < w->nu; k++) d->ctrl[w->actuators[k]] = tau[k];
    mj_fwdActuation(m, d);
    mj_fwdAcceleration(m, d);
    solve(m, d, w);
    mj_checkAcc(m, d);
    contacts(m, d, w);
    if (w->implicit)
        mj_implicit(m, d);
    else
        mj_Euler(m, d);
    if (w->kinematics) {
        mj_kinematics(m, d);
        w->foot_x = d->geom_xpos[3 * w->foot];
    }
    return 0;
}

/* MuJoCoWorld._one_face_at_kinks */
static void one_face_at_kinks(mjModel *m, const mjData *d, bs_mj_world *w) {
    const mjtNum *centre = d->geom_xpos + 3 * w->foot;
    double cx = centre[0], cz = centre[2];
    int off[64], noff = 0;
    for (int k = 0; k < w->nkinks && noff < 64; k++) {
        const double *kink = w->kinks + 6 * k;
        double dx = cx - kink[0], dz = cz - kink[1];
        if (sqrt(dx * dx + dz * dz) < w->near_kink)
            off[noff++] = (int)(dx * kink[2] + dz * kink[3] < 0.0 ? kink[5] : kink[4]);
    }
    int same = noff == w->noff;
    for (int k = 0; same && k < noff; k++) same = off[k] == w->off[k];
    if (same) return;
    for (int p = 0; p < w->npair; p++) m->pair_margin[p] = w->contact_margin;
    for (int k = 0; k < noff; k++) m->pair_margin[off[k]] = w->off_margin;
    for (int k = 0; k < noff; k++) w->off[k] = off[k];
    w->noff = noff;
}

/* Terrain.height */
static double height(const bs_mj_world *w, double x) {
    if (w->nvert == 0) return 0.0;
    int k = bs_piece(w->vert_x, w->nvert, x);
    return w->vert_z[k] + w->slope[k] * (x - w->vert_x[k]);
}

/* FrictionAlong.__call__ (Friction of Terrain.arc_length) */
static double friction_at(const bs_mj_world *w, double x) {
    bs_friction_along f = {w->nfric, w->mean, w->amplitude, w->wavelength, w->phase, w->fric_x, w->fric_s, w->fric_h};
    return bs_friction_at(&f, x);
}

/* MuJoCoWorld._prepare after the friction at the foot is known: 0, or -2 when the foot has more
 * contacts than the rows can hold. */
int bs_mj_prepare(mjModel *m, mjData *d, bs_mj_world *w, double mu) {
    w->mu = mu;
    if (!w->mu_set_valid || mu != w->mu_set) { /* only when it changes (the collision copies it) */
        for (int p = 0; p < w->npair; p++) {
            m->pair_friction[5 * p] = mu;
            m->pair_friction[5 * p + 1] = mu;
        }
        w->mu_set = mu;
        w->mu_set_valid = 1;
    }
    if (w->nkinks) one_face_at_kinks(m, d, w);
    mj_step1(m, d);
    for (int k = 0; k < w->nq; k++) {
        w->q[k] = d->qpos[w->identity ? k : w->qpos_adr[k]];
        w->v[k] = d->qvel[w->identity ? k : w->dof_adr[k]];
    }
    int nrows = 0;
    for (int i = 0; i < d->ncon; i++) {
        const mjContact *c = d->contact + i;
        int g1 = c->geom[0], g2 = c->geom[1], adr = c->efc_address;
        if (adr >= 0 && (g1 == w->foot || g2 == w->foot)) {
            if (nrows == w->capacity) return -2;
            w->row_adr[nrows] = adr;
            w->row_ground[nrows] = g2 == w->foot ? g1 : g2;
            nrows++;
        }
    }
    w->nrows = nrows;
    w->below = -1; /* MuJoCoWorld.fall_reason's joints below the ground, at this state */
    for (int k = 0; k < w->nabove; k++) {
        const mjtNum *a = d->xanchor + 3 * w->above[k];
        if (a[2] < height(w, a[0])) {
            w->below = w->above[k];
            break;
        }
    }
    return 0;
}

/* A whole step: bs_mj_advance then bs_mj_prepare(mu), mu the friction along the ground at the foot when
 * friction_kind is 1 (else the constant given). */
int bs_mj_step(mjModel *m, mjData *d, bs_mj_world *w, const double *tau, double mu) {
    int status = bs_mj_advance(m, d, w, tau);
    if (status) return status;
    return bs_mj_prepare(m, d, w, w->friction_kind == 1 ? friction_at(w, w->foot_x) : mu);
}

/* The friction along the ground at x (friction_kind 1), for a reset. */
double bs_mj_friction_at(const bs_mj_world *w, double x) { return friction_at(w, x); }

/* ------------------------------------------------------------------ the closed loop in C */

/* The closed loop of sim/runner.py's _loop for at most n ticks: each tick the controller's tick on the
 * state, the force of the last step and t, then bs_mj_step with its torque (so the same bits as the
 * Python loop over MuJoCoWorld.step). It stops after the step from which MuJoCoWorld.fall_reason
 * would name a fall: the torso beyond 90 degrees, another geom on the ground, a joint below the
 * ground, or the foot off the ground for longer than max_airborne.
 * Returns the ticks run, or a negative status of bs_mj_step (that tick's step not done). */
long bs_mj_run(mjModel *m, mjData *d, bs_mj_world *w, bs_mj_loop *loop, long n) {
    for (long k = 0; k < n; k++) {
        const double *tau =
            bs_loop_tick(&loop->io, k, w->nq, w->q, w->v, loop->force, (double)loop->ticks * loop->dt, w->mu);
        int status = bs_mj_step(m, d, w, tau, loop->mu);
        if (status) return status;
        loop->ticks++;
        loop->airborne = w->foot_contact ? 0.0 : loop->airborne + loop->dt;
        loop->force[0] = w->force[0];
        loop->force[1] = w->force[1];
        if (fabs(w->q[loop->torso]) > 3.141592653589793 / 2 || w->nothers > 0 || w->below >= 0 ||
            loop->airborne > loop->max_airborne + 1e-12)
            return k + 1;
    }
    return n;
}
