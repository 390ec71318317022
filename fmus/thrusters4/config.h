/*
 * config.h -- Thrusters4: four horizontal vectored thrusters.
 *
 * Value references are the indices into ModelData.float64 (see model.h); they
 * must match FMI2.xml and FMI3.xml.
 */

#ifndef config_h
#define config_h

#define MODEL_IDENTIFIER Thrusters4
#define INSTANTIATION_TOKEN "{8c4e810f-3df3-4a00-8276-176fa3c91702}"

#define THRUSTER_COUNT 4

typedef enum {
    vr_time = 0,
    /* outputs */
    vr_thrust1 = 1, /* .. vr_thrust1 + 3 */
    vr_tau_X = 5,
    vr_tau_Y = 6,
    vr_tau_N = 7,
    /* inputs */
    vr_cmd1 = 8, /* .. vr_cmd1 + 3 */
    /* parameters */
    vr_x1 = 12,     /* .. vr_x1 + 3 */
    vr_y1 = 16,     /* .. vr_y1 + 3 */
    vr_angle1 = 20, /* .. vr_angle1 + 3 */
    vr_max_forward = 24,
    vr_max_reverse = 25,
    vr_exponent = 26,
    vr_time_constant = 27,
} RealValueReference;

/* Elements of each type's storage (model.h). */
#define N_FLOAT64 28

#define N_INTERNAL_STATES 1

#endif /* config_h */
