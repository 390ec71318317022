/*
 * config.h -- Faulty: Vehicle3DOF with a fault injected at fault_time (tests only).
 *
 * Value references are the indices into ModelData.float64 (see model.h); they
 * must match FMI2.xml and FMI3.xml.
 */

#ifndef config_h
#define config_h

#define MODEL_IDENTIFIER Faulty
#define INSTANTIATION_TOKEN "{3f6b2a1c-9d4e-4c7a-b8e5-faulty000023}"

typedef enum {
    vr_time = 0,
    /* outputs: the states */
    vr_N = 1,
    vr_E = 2,
    vr_psi = 3,
    vr_u = 4,
    vr_v = 5,
    vr_r = 6,
    /* inputs */
    vr_tau_X = 7,
    vr_tau_Y = 8,
    vr_tau_N = 9,
    vr_current_N = 10,
    vr_current_E = 11,
    /* parameters */
    vr_m11 = 12,
    vr_m22 = 13,
    vr_m33 = 14,
    vr_d11 = 15,
    vr_d22 = 16,
    vr_d33 = 17,
    vr_dq11 = 18,
    vr_dq22 = 19,
    vr_dq33 = 20,
    vr_N0 = 21,
    vr_E0 = 22,
    vr_psi0 = 23,
    vr_u0 = 24,
    vr_v0 = 25,
    vr_r0 = 26,
    vr_fault_time = 27,
} RealValueReference;

/* Int32 (FMI 2.0 Integer) variables: value reference INT32_VR_BASE + index. */
typedef enum {
    index_substeps = 0,
    index_mode = 1
} IntegerIndex;

/* Elements of each type's storage (model.h). */
#define N_FLOAT64 28
#define N_INT32 2

#define N_INTERNAL_STATES 1

#endif /* config_h */
