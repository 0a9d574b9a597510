/* What the engines' loops in C share (mujoco_step.c's bs_mj_run, pybullet_step.c's bs_pb_run): a C
 * controller's tick called on the state, the last step's force and t, its record written and the tick
 * logged, as sim/runner.py's Python loop does before each step. */
#ifndef BS_NATIVE_LOOP_H
#define BS_NATIVE_LOOP_H

#include <math.h>
#include <string.h>

/* The structs shared with Python (bs_loop_tick_fn, bs_loop_faults, bs_loop_io, bs_friction_along) and
 * BS_LOOP_MAX_NQ, the most coordinates a loop measures with sensor faults: generated from their one
 * definition in sim/native.py (biped_slide.cstruct) into a folder the build passes as an include dir. */
#include "bs_native_layout.h"

/* sim/faults.py's _ring_push: value into the ring's next slot; the oldest slot. */
static int bs_ring_push(double *ring, int length, int width, int *rings, const double *value) {
    int head = rings[0];
    memcpy(ring + head * width, value, sizeof(double) * (size_t)width);
    head = (head + 1) % length;
    int fill = rings[1] + 1 < length ? rings[1] + 1 : length;
    rings[0] = head;
    rings[1] = fill;
    return ((head - fill) % length + length) % length;
}

/* Sensors.measure on tick k's draws: the measured q, v and force into the faults' logs. */
static void bs_loop_measure(bs_loop_faults *f, long k, int nq, const double *q, const double *v, const double *force) {
    const double *d = f->draws + k * (5 + 2 * nq);
    double fm[2], qm[BS_LOOP_MAX_NQ], vm[BS_LOOP_MAX_NQ];
    for (int i = 0; i < 2; i++) fm[i] = force[i] * (1.0 + f->noise_rel * d[i]) + f->noise_abs * d[2 + i];
    fm[0] = fm[0] + f->bias_x;
    fm[1] = fm[1] + f->bias_y;
    if (d[4] < f->dropout) fm[0] = fm[1] = NAN;
    for (int i = 0; i < nq; i++) {
        qm[i] = q[i] + f->noise_q * d[5 + i];
        vm[i] = v[i] + f->noise_v * d[5 + nq + i];
    }
    int oldest_force = bs_ring_push(f->force_ring, f->force_len, 2, f->rings, fm);
    int oldest_state = bs_ring_push(f->q_ring, f->state_len, nq, f->rings + 2, qm);
    memcpy(f->v_ring + ((f->rings[2] - 1 + f->state_len) % f->state_len) * nq, vm, sizeof(double) * (size_t)nq);
    memcpy(f->log_q + k * nq, f->q_ring + oldest_state * nq, sizeof(double) * (size_t)nq);
    memcpy(f->log_v + k * nq, f->v_ring + oldest_state * nq, sizeof(double) * (size_t)nq);
    memcpy(f->log_force + 2 * k, f->force_ring + 2 * oldest_force, sizeof(double) * 2);
}

/* Tick k of a loop: the controller's tick on (q, v, force) as its sensors give them (the truth without
 * sensor faults) and t, the tick logged (the truth), and the torque the actuators apply (io->tau, or its
 * clipped copy in the faults' log), which this returns. */
static const double *bs_loop_tick(const bs_loop_io *io, long k, int nq, const double *q, const double *v,
                                  const double *force, double t, double mu) {
    bs_loop_faults *f = io->faults;
    const double *qs = q, *vs = v, *fs = force;
    if (f && f->sensors) {
        bs_loop_measure(f, k, nq, q, v, force);
        qs = f->log_q + k * nq;
        vs = f->log_v + k * nq;
        fs = f->log_force + 2 * k;
    }
    double *in = io->inputs;
    memcpy(in, qs, sizeof(double) * (size_t)nq);
    memcpy(in + nq, vs, sizeof(double) * (size_t)nq);
    in[2 * nq] = fs[0];
    in[2 * nq + 1] = fs[1];
    in[2 * nq + 2] = t;
    io->tick(io->tick_state, in, io->tau, io->records + k * io->record_size);
    memcpy(io->log_q + k * nq, q, sizeof(double) * (size_t)nq);
    memcpy(io->log_v + k * nq, v, sizeof(double) * (size_t)nq);
    io->log_force[2 * k] = force[0];
    io->log_force[2 * k + 1] = force[1];
    io->log_mu[k] = mu;
    if (!(f && f->clip)) return io->tau;
    double *applied = f->log_tau + k * io->n_act;
    for (int i = 0; i < io->n_act; i++) { /* np.clip(tau, -limit, limit) */
        double x = io->tau[i], lo = -f->limit[i], hi = f->limit[i];
        applied[i] = x < lo ? lo : (x > hi ? hi : x);
    }
    return applied;
}

#endif
