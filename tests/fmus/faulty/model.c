/*
 * model.c -- Faulty: the Vehicle3DOF model (fmus/vehicle3dof) with a fault
 * injected into doStep once comp->time >= fault_time, chosen by `mode`:
 * 0 none, 1 segfault (a write through a null pointer), 2 abort(), 3 exit(3),
 * 4 hang (doStep never returns; it says so on stderr first, for the tests to wait on), 5 doStep returns
 * Error (logged). Built by the tests only (tests/test_fmu_proxy.py, tests/test_fmi_stepping.py).
 */


#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <unistd.h>

#include "model.h"

#define NX 6

const ModelVariable modelVariables[] = {
    {"time", TypeFloat64, KindIndependent, 0, 1},
    {"N", TypeFloat64, KindOutput, 1, 1},
    {"E", TypeFloat64, KindOutput, 2, 1},
    {"psi", TypeFloat64, KindOutput, 3, 1},
    {"u", TypeFloat64, KindOutput, 4, 1},
    {"v", TypeFloat64, KindOutput, 5, 1},
    {"r", TypeFloat64, KindOutput, 6, 1},
    {"tau_X", TypeFloat64, KindInput, 7, 1},
    {"tau_Y", TypeFloat64, KindInput, 8, 1},
    {"tau_N", TypeFloat64, KindInput, 9, 1},
    {"current_N", TypeFloat64, KindInput, 10, 1},
    {"current_E", TypeFloat64, KindInput, 11, 1},
    {"m11", TypeFloat64, KindParameter, 12, 1},
    {"m22", TypeFloat64, KindParameter, 13, 1},
    {"m33", TypeFloat64, KindParameter, 14, 1},
    {"d11", TypeFloat64, KindParameter, 15, 1},
    {"d22", TypeFloat64, KindParameter, 16, 1},
    {"d33", TypeFloat64, KindParameter, 17, 1},
    {"dq11", TypeFloat64, KindParameter, 18, 1},
    {"dq22", TypeFloat64, KindParameter, 19, 1},
    {"dq33", TypeFloat64, KindParameter, 20, 1},
    {"N0", TypeFloat64, KindParameter, 21, 1},
    {"E0", TypeFloat64, KindParameter, 22, 1},
    {"psi0", TypeFloat64, KindParameter, 23, 1},
    {"u0", TypeFloat64, KindParameter, 24, 1},
    {"v0", TypeFloat64, KindParameter, 25, 1},
    {"r0", TypeFloat64, KindParameter, 26, 1},
    {"fault_time", TypeFloat64, KindParameter, 27, 1},
    {"substeps", TypeInt32, KindParameter, INT32_VR_BASE + 0, 1},
    {"mode", TypeInt32, KindParameter, INT32_VR_BASE + 1, 1},
};
const size_t nModelVariables = sizeof(modelVariables) / sizeof(modelVariables[0]);

void setStartValues(ModelInstance *comp) {
    double *real = comp->data.float64;
    int i;
    for (i = 0; i < N_FLOAT64; i++) {
        real[i] = 0.0;
    }
    real[vr_m11] = 10.0;
    real[vr_m22] = 10.0;
    real[vr_m33] = 1.0;
    real[vr_d11] = 30.0;
    real[vr_d22] = 30.0;
    real[vr_d33] = 1.0;
    comp->data.int32[index_substeps] = 1;
    comp->data.int32[index_mode] = 0;
}

Status initialize(ModelInstance *comp) {
    double *real = comp->data.float64;
    int i;
    for (i = 0; i < 3; i++) {
        if (!(real[vr_m11 + i] > 0.0) || !isfinite(real[vr_m11 + i])) {
            logMessage(comp, Error, "logStatusError", "%s must be positive and finite, got %g.",
                       variableName(TypeFloat64, vr_m11 + i), real[vr_m11 + i]);
            return Error;
        }
        if (!isfinite(real[vr_d11 + i]) || !isfinite(real[vr_dq11 + i])) {
            logMessage(comp, Error, "logStatusError", "The damping %s / %s must be finite.",
                       variableName(TypeFloat64, vr_d11 + i), variableName(TypeFloat64, vr_dq11 + i));
            return Error;
        }
    }
    if (comp->data.int32[index_substeps] < 1) {
        logMessage(comp, Error, "logStatusError", "substeps must be at least 1, got %d.",
                   (int)comp->data.int32[index_substeps]);
        return Error;
    }
    for (i = 0; i < NX; i++) {
        if (!isfinite(real[vr_N0 + i])) {
            logMessage(comp, Error, "logStatusError", "%s is not finite.", variableName(TypeFloat64, vr_N0 + i));
            return Error;
        }
        real[vr_N + i] = real[vr_N0 + i];
    }
    return OK;
}

/* x_dot = f(x, tau) of controllers.model.vehicle_ode, same operation order. */
static void derivatives(const ModelInstance *comp, const double *x, double *xdot) {
    const double *real = comp->data.float64;
    const double psi = x[2];
    const double c = cos(psi), s = sin(psi);
    const double current_N = real[vr_current_N], current_E = real[vr_current_E];
    double nu_r[3];
    int i;

    /* Current in the body frame: nu_c = J(psi)^T [current_N, current_E, 0]. */
    nu_r[0] = x[3] - (c * current_N + s * current_E);
    nu_r[1] = x[4] - (-s * current_N + c * current_E);
    nu_r[2] = x[5];

    for (i = 0; i < 3; i++) {
        const double damping = real[vr_d11 + i] * nu_r[i] + real[vr_dq11 + i] * fabs(nu_r[i]) * nu_r[i];
        xdot[3 + i] = (real[vr_tau_X + i] - damping) / real[vr_m11 + i];
    }
    xdot[0] = c * x[3] - s * x[4];
    xdot[1] = s * x[3] + c * x[4];
    xdot[2] = x[5];
}

/* OK, or Error for mode 5 once the fault time is reached; modes 1-4 do not return. */
static Status injectFault(ModelInstance *comp) {
    volatile int *nowhere = NULL;
    if (comp->time < comp->data.float64[vr_fault_time]) {
        return OK;
    }
    switch (comp->data.int32[index_mode]) {
    case 1:
        *nowhere = 1;
        break;
    case 2:
        abort();
    case 3:
        exit(3);
    case 4:
        fputs("Faulty: doStep hangs\n", stderr);
        fflush(stderr);
        for (;;) {
            pause();
        }
    case 5:
        logMessage(comp, Error, "logStatusError", "Faulty: an error at t = %g s.", comp->time);
        return Error;
    default:
        break;
    }
    return OK;
}

Status doStep(ModelInstance *comp, double h) {
    if (injectFault(comp) != OK) {
        return Error;
    }
    return integrateStates(comp, derivatives, vr_N, NX, vr_tau_X, vr_current_E, h, comp->data.int32[index_substeps]);
}
