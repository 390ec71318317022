/*
 * config.h -- FossenVehicle: a planar 3-DOF vehicle with the physics the
 * controllers' model leaves out (Coriolis-centripetal terms, added mass with
 * off-diagonal terms, coupled and quadratic damping, a thruster dead band) and
 * its own variable names, to test a controller against a plant it does not
 * know exactly (scenario docking_mismatch).
 *
 * Value references are the indices into ModelData.float64 (see model.h); they
 * must match FMI2.xml and FMI3.xml.
 */

#ifndef config_h
#define config_h

#define MODEL_IDENTIFIER FossenVehicle
#define INSTANTIATION_TOKEN "{3b9f1c52-7e0d-4a86-b1c4-5f2e8d9a6c17}"

typedef enum {
    vr_time = 0,
    /* outputs: the states */
    vr_north = 1,
    vr_east = 2,
    vr_yaw = 3,
    vr_surge_velocity = 4,
    vr_sway_velocity = 5,
    vr_yaw_rate = 6,
    /* inputs */
    vr_force_surge = 7,
    vr_force_sway = 8,
    vr_moment_yaw = 9,
    vr_current_north = 10,
    vr_current_east = 11,
    /* parameters: rigid body, added mass (SNAME notation), damping, dead band, start state */
    vr_mass = 12,
    vr_inertia_z = 13,
    vr_x_g = 14,
    vr_X_udot = 15,
    vr_Y_vdot = 16,
    vr_Y_rdot = 17,
    vr_N_vdot = 18,
    vr_N_rdot = 19,
    vr_d_u = 20,
    vr_d_v = 21,
    vr_d_r = 22,
    vr_d_vr = 23,
    vr_d_rv = 24,
    vr_d_uu = 25,
    vr_d_vv = 26,
    vr_d_rr = 27,
    vr_deadband_force = 28,
    vr_deadband_moment = 29,
    vr_initial_north = 30,
    vr_initial_east = 31,
    vr_initial_yaw = 32,
    vr_initial_surge_velocity = 33,
    vr_initial_sway_velocity = 34,
    vr_initial_yaw_rate = 35,
    vr_substeps = INT32_VR_BASE + 0
} ValueReference;

/* Elements of each type's storage (model.h). */
#define N_FLOAT64 36
#define N_INT32 1

/* The inverse mass matrix, computed at initialization: 9 elements, row major. */
#define N_INTERNAL_STATES 9

#endif /* config_h */
