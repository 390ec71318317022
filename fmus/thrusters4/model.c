/*
 * model.c -- Thrusters4: four horizontal vectored thrusters (the numbers of
 * controllers/thrusters.py, DEFAULT_GEOMETRY).
 *
 * Per thruster i, with the command c_i saturated to [-1, 1]:
 *
 *   F_ss = max_forward |c|^exponent      (c >= 0)
 *        = -max_reverse |c|^exponent     (c <  0)
 *   dF/dt = (F_ss - F) / time_constant   (first-order lag)
 *
 * The lag is integrated exactly over each step with the command held:
 * F += (F_ss - F) (1 - exp(-h / T)); time_constant = 0 means no lag.
 * The outputs are the thrusts and tau = B F with B columns
 * (cos a_i, sin a_i, x_i sin a_i - y_i cos a_i).
 *
 * The thrusts start at rest (0 N) at initialization. A non-finite command
 * makes doStep return Error with a logged message naming it.
 */

#include <math.h>

#include "model.h"

#ifndef M_PI
#define M_PI 3.14159265358979323846
#endif

const ModelVariable modelVariables[] = {
    {"time", TypeFloat64, KindIndependent, 0, 1},
    {"thrust1", TypeFloat64, KindOutput, 1, 1},
    {"thrust2", TypeFloat64, KindOutput, 2, 1},
    {"thrust3", TypeFloat64, KindOutput, 3, 1},
    {"thrust4", TypeFloat64, KindOutput, 4, 1},
    {"tau_X", TypeFloat64, KindOutput, 5, 1},
    {"tau_Y", TypeFloat64, KindOutput, 6, 1},
    {"tau_N", TypeFloat64, KindOutput, 7, 1},
    {"cmd1", TypeFloat64, KindInput, 8, 1},
    {"cmd2", TypeFloat64, KindInput, 9, 1},
    {"cmd3", TypeFloat64, KindInput, 10, 1},
    {"cmd4", TypeFloat64, KindInput, 11, 1},
    {"x1", TypeFloat64, KindParameter, 12, 1},
    {"x2", TypeFloat64, KindParameter, 13, 1},
    {"x3", TypeFloat64, KindParameter, 14, 1},
    {"x4", TypeFloat64, KindParameter, 15, 1},
    {"y1", TypeFloat64, KindParameter, 16, 1},
    {"y2", TypeFloat64, KindParameter, 17, 1},
    {"y3", TypeFloat64, KindParameter, 18, 1},
    {"y4", TypeFloat64, KindParameter, 19, 1},
    {"angle1", TypeFloat64, KindParameter, 20, 1},
    {"angle2", TypeFloat64, KindParameter, 21, 1},
    {"angle3", TypeFloat64, KindParameter, 22, 1},
    {"angle4", TypeFloat64, KindParameter, 23, 1},
    {"max_forward", TypeFloat64, KindParameter, 24, 1},
    {"max_reverse", TypeFloat64, KindParameter, 25, 1},
    {"exponent", TypeFloat64, KindParameter, 26, 1},
    {"time_constant", TypeFloat64, KindParameter, 27, 1},
};
const size_t nModelVariables = sizeof(modelVariables) / sizeof(modelVariables[0]);

void setStartValues(ModelInstance *comp) {
    static const double x[THRUSTER_COUNT] = {0.2, 0.2, -0.2, -0.2};
    static const double y[THRUSTER_COUNT] = {0.15, -0.15, 0.15, -0.15};
    static const double angle[THRUSTER_COUNT] = {-45.0, 45.0, 45.0, -45.0};
    double *real = comp->data.float64;
    int i;
    for (i = 0; i < N_FLOAT64; i++) {
        real[i] = 0.0;
    }
    for (i = 0; i < THRUSTER_COUNT; i++) {
        real[vr_x1 + i] = x[i];
        real[vr_y1 + i] = y[i];
        real[vr_angle1 + i] = angle[i];
    }
    real[vr_max_forward] = 8.0;
    real[vr_max_reverse] = 6.0;
    real[vr_exponent] = 1.0;
    real[vr_time_constant] = 0.03;
}

static void computeTau(double *real) {
    double tau_X = 0.0, tau_Y = 0.0, tau_N = 0.0;
    int i;
    for (i = 0; i < THRUSTER_COUNT; i++) {
        const double a = real[vr_angle1 + i] * (M_PI / 180.0);
        const double fx = cos(a), fy = sin(a);
        const double thrust = real[vr_thrust1 + i];
        tau_X += fx * thrust;
        tau_Y += fy * thrust;
        tau_N += (real[vr_x1 + i] * fy - real[vr_y1 + i] * fx) * thrust;
    }
    real[vr_tau_X] = tau_X;
    real[vr_tau_Y] = tau_Y;
    real[vr_tau_N] = tau_N;
}

Status initialize(ModelInstance *comp) {
    double *real = comp->data.float64;
    int i;
    for (i = vr_x1; i < N_FLOAT64; i++) {
        if (!isfinite(real[i])) {
            logMessage(comp, Error, "logStatusError", "%s is not finite.", variableName(TypeFloat64, i));
            return Error;
        }
    }
    if (real[vr_max_forward] < 0.0 || real[vr_max_reverse] < 0.0) {
        logMessage(comp, Error, "logStatusError", "max_forward and max_reverse must not be negative.");
        return Error;
    }
    if (!(real[vr_exponent] > 0.0)) {
        logMessage(comp, Error, "logStatusError", "exponent must be positive, got %g.", real[vr_exponent]);
        return Error;
    }
    if (real[vr_time_constant] < 0.0) {
        logMessage(comp, Error, "logStatusError", "time_constant must not be negative, got %g.",
                   real[vr_time_constant]);
        return Error;
    }
    for (i = 0; i < THRUSTER_COUNT; i++) {
        real[vr_thrust1 + i] = 0.0;
    }
    computeTau(real);
    return OK;
}

Status doStep(ModelInstance *comp, double h) {
    double *real = comp->data.float64;
    const double time_constant = real[vr_time_constant];
    /* 1 - exp(-h/T), accurate for small h/T. */
    const double blend = time_constant > 0.0 ? -expm1(-h / time_constant) : 1.0;
    int i;

    for (i = 0; i < THRUSTER_COUNT; i++) {
        if (!isfinite(real[vr_cmd1 + i])) {
            logMessage(comp, Error, "logStatusError", "%s is not finite (%g) at t = %.9g s.", variableName(TypeFloat64, vr_cmd1 + i),
                       real[vr_cmd1 + i], comp->time);
            return Error;
        }
    }
    for (i = 0; i < THRUSTER_COUNT; i++) {
        double command = real[vr_cmd1 + i];
        double magnitude, steady;
        if (command > 1.0) command = 1.0;
        if (command < -1.0) command = -1.0;
        magnitude = pow(fabs(command), real[vr_exponent]);
        steady = command >= 0.0 ? real[vr_max_forward] * magnitude : -real[vr_max_reverse] * magnitude;
        real[vr_thrust1 + i] += (steady - real[vr_thrust1 + i]) * blend;
    }
    computeTau(real);
    return OK;
}
