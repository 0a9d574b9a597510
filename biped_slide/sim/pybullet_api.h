/* The structs of PyBullet's C API (Bullet's PhysicsClientC_API.h) that pybullet_step.c reads, declared here
 * as SharedMemoryPublic.h of Bullet 3 lays them out (only these: the functions are passed by address). C only
 * (Python never reads these structs); included by the generated bs_pybullet_layout.h, whose bs_pb_api's
 * function pointers take them. */
#ifndef BS_PYBULLET_API_H
#define BS_PYBULLET_API_H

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

#endif
