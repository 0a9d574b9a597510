/* The PyBullet world's closed loop in C: biped_slide/sim/runner.py's loop over PyBulletWorld.step, with a C
 * controller's tick, through PyBullet's C API (Bullet's PhysicsClientC_API.h), mirrored operation for
 * operation so that it gives the same bits as the Python loop (tests/test_native_loop.py).
 *
 * Each tick: the controller's tick on q, v, the last step's force and t; the foot's friction set when it
 * changed (changeDynamics); the torques (setJointMotorControlArray, TORQUE_CONTROL); stepSimulation; the
 * joint states (getJointStates) and, with a friction along the ground, the foot's link frame
 * (getLinkState with the forward kinematics); the robot's contact points (getContactPoints) and from them
 * the sensed force, the foot's contact and the other links' contacts; the fall checks.
 *
 * PyBullet's functions are not linked: the caller passes their addresses (bs_pb_api), taken from the
 * pybullet module the Python bindings loaded, and the handle of the bindings' own physics client. Only
 * the C API's structs read here are declared (pybullet_api.h, after SharedMemoryPublic.h of Bullet 3).
 */
#include <math.h>
#include <string.h>

#include "native_loop.h"
#include "terrain_friction.h"

/* The C API's structs read here (pybullet_api.h), then the C API's handle and the structs shared with
 * Python (bs_pb_api, bs_pb_world, bs_pb_loop and their layout functions), generated from their one
 * definition in pybullet_native.py (biped_slide.cstruct) into a folder the build passes as an include dir. */
#include "pybullet_api.h"
#include "bs_pybullet_layout.h"

static int is_ground(const bs_pb_world *w, int body) {
    for (int k = 0; k < w->n_grounds; k++)
        if (w->grounds[k] == body) return 1;
    return 0;
}

/* PyBulletWorld._read_state, then the contact points and contact_force (the paper's plane: world x and z).
 * 0, or -3 for a state request PyBullet did not complete, -4 for a joint state or link state it did not
 * give, -5 for a contact request it did not complete. */
static int read_state(bs_pb_world *w) {
    const bs_pb_api *api = &w->api;
    handle command = api->actual_state(w->client, w->robot);
    if (w->friction_kind == 1) api->forward_kinematics(command, 1);
    handle status = api->submit(w->client, command);
    if (api->status_type(status) != w->state_done) return -3;
    bs_pb_joint_state js;
    for (int k = 0; k < w->nq; k++) {
        if (!api->joint_state(w->client, status, w->joints[k], &js)) return -4;
        w->q[k] = js.position;
        w->v[k] = js.velocity;
    }
    if (w->friction_kind == 1) {
        bs_pb_link_state ls;
        if (!api->link_state(w->client, status, w->foot_link, &ls)) return -4;
        w->mu = bs_friction_at(&w->friction, ls.world_link_frame_position[0]);
    }
    command = api->contact_request(w->client);
    api->contact_filter_a(command, w->robot);
    status = api->submit(w->client, command);
    if (api->status_type(status) != w->contacts_done) return -5;
    bs_pb_contacts info = {0, NULL};
    api->contact_information(w->client, &info);
    double fx = 0.0, fy = 0.0, fz = 0.0;
    int on_ground = 0, others = 0;
    for (int i = 0; i < info.n; i++) {
        const bs_pb_contact *cp = info.points + i;
        if (!is_ground(w, cp->body_b)) continue;
        if (cp->link_a != w->foot_link) {
            others = 1;
            continue;
        }
        on_ground = 1;
        const double *n = cp->normal_on_b, *d1 = cp->friction_direction_1, *d2 = cp->friction_direction_2;
        double triple = n[0] * (d1[1] * d2[2] - d1[2] * d2[1]) + n[1] * (d1[2] * d2[0] - d1[0] * d2[2]) +
                        n[2] * (d1[0] * d2[1] - d1[1] * d2[0]);
        double f1 = triple >= 0.0 ? cp->friction_1 : -cp->friction_1;
        double f2 = triple >= 0.0 ? cp->friction_2 : -cp->friction_2;
        fx += cp->normal_force * n[0] + f1 * d1[0] + f2 * d2[0];
        fy += cp->normal_force * n[1] + f1 * d1[1] + f2 * d2[1];
        fz += cp->normal_force * n[2] + f1 * d1[2] + f2 * d2[2];
    }
    (void)fy;
    w->force[0] = fx;
    w->force[1] = fz;
    w->on_ground = on_ground;
    w->others = others;
    return 0;
}

/* PyBulletWorld.step up to its state read: 0, or -1 for a torque that is not finite (nothing done). */
static int advance(bs_pb_world *w, const double *tau) {
    const bs_pb_api *api = &w->api;
    for (int k = 0; k < w->n_act; k++)
        if (!isfinite(tau[k])) return -1;
    if (!w->mu_set_valid || w->mu != w->mu_set) { /* _set_friction: only when it changes */
        handle command = api->dynamics(w->client);
        api->lateral_friction(command, w->robot, w->foot_link, w->mu);
        api->submit(w->client, command);
        w->mu_set = w->mu;
        w->mu_set_valid = 1;
    }
    handle command = api->joint_control(w->client, w->robot, 1); /* CONTROL_MODE_TORQUE */
    for (int k = 0; k < w->n_act; k++) api->set_torque(command, w->dofs[k], tau[k]);
    api->submit(w->client, command);
    api->submit(w->client, api->init_step(w->client)); /* stepSimulation does not check its status */
    return 0;
}

/* One step, as PyBulletWorld.step without a push: 0 or a negative status. */
int bs_pb_step(bs_pb_world *w, const double *tau) {
    int status = advance(w, tau);
    return status ? status : read_state(w);
}

/* PyBulletWorld._read_state and the contact points at the current state (after a reset). */
int bs_pb_read(bs_pb_world *w) { return read_state(w); }

/* The closed loop of sim/runner.py's _loop for at most n ticks (see the file's comment). It stops after the
 * step from which PyBulletWorld.fall_reason names a fall: the torso beyond 90 degrees, another link on the
 * ground, or the foot off the ground for longer than max_airborne. Returns the ticks run, or a negative
 * status of bs_pb_step (that tick's step not done). */
long bs_pb_run(bs_pb_world *w, bs_pb_loop *loop, long n) {
    for (long k = 0; k < n; k++) {
        const double *tau =
            bs_loop_tick(&loop->io, k, w->nq, w->q, w->v, w->force, (double)loop->ticks * loop->dt, w->mu);
        int status = bs_pb_step(w, tau);
        if (status) return status;
        loop->ticks++;
        w->airborne = w->on_ground ? 0.0 : w->airborne + loop->dt;
        if (fabs(w->q[w->torso]) > 3.141592653589793 / 2 || w->others || w->airborne > loop->max_airborne + 1e-12)
            return k + 1;
    }
    return n;
}
