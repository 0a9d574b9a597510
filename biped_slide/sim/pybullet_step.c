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
 * the C API's structs read here are declared (SharedMemoryPublic.h of Bullet 3).
 */
#include <math.h>
#include <string.h>

#include "native_loop.h"
#include "terrain_friction.h"

/* SharedMemoryPublic.h's b3JointSensorState */
typedef struct {
    double position, velocity, force_torque[6], motor_torque;
} bs_pb_joint_state;

/* SharedMemoryPublic.h's b3LinkState */
typedef struct {
    double world_position[3], world_orientation[4];
    double local_inertial_position[3], local_inertial_orientation[4];
    double world_link_frame_position[3], world_link_frame_orientation[4];
    double world_linear_velocity[3], world_angular_velocity[3];
    double world_aabb_min[3], world_aabb_max[3];
} bs_pb_link_state;

/* SharedMemoryPublic.h's b3ContactPointData */
typedef struct {
    int flags, body_a, body_b, link_a, link_b;
    double position_on_a[3], position_on_b[3], normal_on_b[3], distance;
    double normal_force, friction_1, friction_2;
    double friction_direction_1[3], friction_direction_2[3];
} bs_pb_contact;

/* SharedMemoryPublic.h's b3ContactInformation */
typedef struct {
    int n;
    bs_pb_contact *points;
} bs_pb_contacts;

typedef void *handle;

/* The C API's functions the loop calls (keep in step with _Api in pybullet_native.py). */
typedef struct {
    handle (*init_step)(handle client);                                  /* b3InitStepSimulationCommand */
    handle (*submit)(handle client, handle command);                     /* b3SubmitClientCommandAndWaitStatus */
    int (*status_type)(handle status);                                   /* b3GetStatusType */
    handle (*joint_control)(handle client, int body, int mode);         /* b3JointControlCommandInit2 */
    int (*set_torque)(handle command, int dof, double value);           /* b3JointControlSetDesiredForceTorque */
    handle (*actual_state)(handle client, int body);                    /* b3RequestActualStateCommandInit */
    int (*forward_kinematics)(handle command, int compute);             /* ..ComputeForwardKinematics */
    int (*joint_state)(handle client, handle status, int joint, bs_pb_joint_state *state); /* b3GetJointState */
    int (*link_state)(handle client, handle status, int link, bs_pb_link_state *state);    /* b3GetLinkState */
    handle (*contact_request)(handle client);                           /* b3InitRequestContactPointInformation */
    void (*contact_filter_a)(handle command, int body);                 /* b3SetContactFilterBodyA */
    void (*contact_information)(handle client, bs_pb_contacts *info);  /* b3GetContactPointInformation */
    handle (*dynamics)(handle client);                                  /* b3InitChangeDynamicsInfo */
    int (*lateral_friction)(handle command, int body, int link, double mu); /* ..SetLateralFriction */
} bs_pb_api;

/* Keep in step with _World in pybullet_native.py. */
typedef struct {
    bs_pb_api api;
    handle client;
    int robot, foot_link, nq, n_act, n_grounds, torso;
    int state_done, contacts_done;  /* the statuses of a completed state and contact request */
    const int *joints;      /* nq: PyBullet's joint of each model coordinate */
    const int *dofs;        /* n_act: the actuated joints' velocity (u) index */
    const int *grounds;     /* n_grounds: the ground bodies */
    int friction_kind;      /* 0 constant (mu), 1 along the ground (friction) */
    bs_friction_along friction;
    /* state, in and out */
    int mu_set_valid, on_ground, others;
    double mu, mu_set, airborne;
    double force[2];
    double *q, *v;          /* nq */
} bs_pb_world;

size_t bs_pb_world_size(void) { return sizeof(bs_pb_world); }

/* Keep in step with Loop in pybullet_native.py. */
typedef struct {
    bs_loop_io io;
    double dt, max_airborne;
    long ticks;
} bs_pb_loop;

size_t bs_pb_loop_size(void) { return sizeof(bs_pb_loop); }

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
