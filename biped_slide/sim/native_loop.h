/* What the engines' loops in C share (mujoco_step.c's bs_mj_run, pybullet_step.c's bs_pb_run): a C
 * controller's tick called on the state, the last step's force and t, its record written and the tick
 * logged, as sim/runner.py's Python loop does before each step. */
#ifndef BS_NATIVE_LOOP_H
#define BS_NATIVE_LOOP_H

#include <string.h>

/* A C controller's tick (bs_tick_step_packed of a generated tick library): its state, the packed input
 * [q (nq), v (nq), F_x, F_y, t], the torque it writes and its record (bs_tick_record). */
typedef int (*bs_loop_tick_fn)(void *state, const double *in, double *tau, void *record);

/* Keep in step with LoopIO in sim/native.py. */
typedef struct {
    bs_loop_tick_fn tick;
    void *tick_state;
    double *in, *tau;          /* the tick's packed input (2 nq + 3) and torque */
    char *records;             /* one record of record_size bytes per tick */
    long record_size;
    double *log_q, *log_v;     /* ticks x nq: the state each tick's controller saw */
    double *log_force;         /* ticks x 2: the force it saw */
    double *log_mu;            /* ticks: the friction at the foot then */
} bs_loop_io;

/* Tick k of a loop: the controller's tick on (q, v, force, t) into io->tau, and the tick logged. */
static void bs_loop_tick(const bs_loop_io *io, long k, int nq, const double *q, const double *v,
                         const double *force, double t, double mu) {
    double *in = io->in;
    memcpy(in, q, sizeof(double) * (size_t)nq);
    memcpy(in + nq, v, sizeof(double) * (size_t)nq);
    in[2 * nq] = force[0];
    in[2 * nq + 1] = force[1];
    in[2 * nq + 2] = t;
    io->tick(io->tick_state, in, io->tau, io->records + k * io->record_size);
    memcpy(io->log_q + k * nq, q, sizeof(double) * (size_t)nq);
    memcpy(io->log_v + k * nq, v, sizeof(double) * (size_t)nq);
    io->log_force[2 * k] = force[0];
    io->log_force[2 * k + 1] = force[1];
    io->log_mu[k] = mu;
}

#endif
