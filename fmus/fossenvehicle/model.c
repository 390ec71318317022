/*
 * model.c -- FossenVehicle, the planar vehicle of Fossen (2011), Handbook of
 * Marine Craft Hydrodynamics and Motion Control, ch. 6 and 10, in 3 DOF
 * (surge, sway, yaw), relative to a constant irrotational water current:
 *
 *   eta_dot  = R(psi) nu,                         eta = (north, east, yaw)
 *   M nu_r_dot + C(nu_r) nu_r + D(nu_r) nu_r = tau_eff,
 *   nu_dot   = nu_r_dot + nu_c_dot,               nu = (surge, sway, yaw rate)
 *
 * with nu_c = R(psi)^T [current_north, current_east, 0]^T, so that
 * nu_c_dot = (r v_c, -r u_c, 0), nu_r = nu - nu_c, and
 *
 *   M = M_RB + M_A = [ m - X_udot        0               0            ]
 *                    [ 0                 m - Y_vdot      m x_g - Y_rdot ]
 *                    [ 0                 m x_g - N_vdot  I_z - N_rdot   ]
 *
 *   C_RB(nu_r) = [ 0       -m r   -m x_g r ]   (the parametrization independent of the
 *                [ m r      0      0       ]    linear velocities, Fossen (2011) ch. 6,
 *                [ m x_g r  0      0       ]    which stays valid relative to a current)
 *
 *   C_A(nu_r)  = [ 0                      0           Y_vdot v_r + Y_rdot r ]
 *                [ 0                      0           -X_udot u_r           ]
 *                [ -Y_vdot v_r - Y_rdot r X_udot u_r  0                     ]
 *
 *   D(nu_r) nu_r = ( d_u u_r + d_uu |u_r| u_r,
 *                    d_v v_r + d_vr r + d_vv |v_r| v_r,
 *                    d_rv v_r + d_r r + d_rr |r| r ).
 *
 * The thrusters have a dead band: tau_eff = sign(tau) max(|tau| - band, 0) per
 * degree of freedom (band = deadband_force for surge and sway, deadband_moment
 * for yaw). One doStep(h) integrates `substeps` classical RK4 steps of size
 * h / substeps with the inputs held.
 *
 * Start values: the parameters initial_north ... initial_yaw_rate (the outputs
 * are initial="calculated" from them). A singular or indefinite mass matrix,
 * negative damping or dead band, or a non-finite input is an Error with a
 * logged message naming it.
 */

#include <math.h>

#include "model.h"

#define NX 6

const ModelVariable modelVariables[] = {
    {"time", TypeFloat64, KindIndependent, vr_time, 1},
    {"north", TypeFloat64, KindOutput, vr_north, 1},
    {"east", TypeFloat64, KindOutput, vr_east, 1},
    {"yaw", TypeFloat64, KindOutput, vr_yaw, 1},
    {"surge_velocity", TypeFloat64, KindOutput, vr_surge_velocity, 1},
    {"sway_velocity", TypeFloat64, KindOutput, vr_sway_velocity, 1},
    {"yaw_rate", TypeFloat64, KindOutput, vr_yaw_rate, 1},
    {"force_surge", TypeFloat64, KindInput, vr_force_surge, 1},
    {"force_sway", TypeFloat64, KindInput, vr_force_sway, 1},
    {"moment_yaw", TypeFloat64, KindInput, vr_moment_yaw, 1},
    {"current_north", TypeFloat64, KindInput, vr_current_north, 1},
    {"current_east", TypeFloat64, KindInput, vr_current_east, 1},
    {"mass", TypeFloat64, KindParameter, vr_mass, 1},
    {"inertia_z", TypeFloat64, KindParameter, vr_inertia_z, 1},
    {"x_g", TypeFloat64, KindParameter, vr_x_g, 1},
    {"X_udot", TypeFloat64, KindParameter, vr_X_udot, 1},
    {"Y_vdot", TypeFloat64, KindParameter, vr_Y_vdot, 1},
    {"Y_rdot", TypeFloat64, KindParameter, vr_Y_rdot, 1},
    {"N_vdot", TypeFloat64, KindParameter, vr_N_vdot, 1},
    {"N_rdot", TypeFloat64, KindParameter, vr_N_rdot, 1},
    {"d_u", TypeFloat64, KindParameter, vr_d_u, 1},
    {"d_v", TypeFloat64, KindParameter, vr_d_v, 1},
    {"d_r", TypeFloat64, KindParameter, vr_d_r, 1},
    {"d_vr", TypeFloat64, KindParameter, vr_d_vr, 1},
    {"d_rv", TypeFloat64, KindParameter, vr_d_rv, 1},
    {"d_uu", TypeFloat64, KindParameter, vr_d_uu, 1},
    {"d_vv", TypeFloat64, KindParameter, vr_d_vv, 1},
    {"d_rr", TypeFloat64, KindParameter, vr_d_rr, 1},
    {"deadband_force", TypeFloat64, KindParameter, vr_deadband_force, 1},
    {"deadband_moment", TypeFloat64, KindParameter, vr_deadband_moment, 1},
    {"initial_north", TypeFloat64, KindParameter, vr_initial_north, 1},
    {"initial_east", TypeFloat64, KindParameter, vr_initial_east, 1},
    {"initial_yaw", TypeFloat64, KindParameter, vr_initial_yaw, 1},
    {"initial_surge_velocity", TypeFloat64, KindParameter, vr_initial_surge_velocity, 1},
    {"initial_sway_velocity", TypeFloat64, KindParameter, vr_initial_sway_velocity, 1},
    {"initial_yaw_rate", TypeFloat64, KindParameter, vr_initial_yaw_rate, 1},
    {"substeps", TypeInt32, KindParameter, vr_substeps, 1},
};
const size_t nModelVariables = sizeof(modelVariables) / sizeof(modelVariables[0]);

void setStartValues(ModelInstance *comp) {
    double *p = comp->data.float64;
    int i;
    for (i = 0; i < N_FLOAT64; i++) {
        p[i] = 0.0;
    }
    p[vr_mass] = 8.0;
    p[vr_inertia_z] = 0.8;
    p[vr_x_g] = 0.05;
    p[vr_X_udot] = -2.0;
    p[vr_Y_vdot] = -3.0;
    p[vr_Y_rdot] = -0.2;
    p[vr_N_vdot] = -0.2;
    p[vr_N_rdot] = -0.25;
    p[vr_d_u] = 30.0;
    p[vr_d_v] = 30.0;
    p[vr_d_r] = 1.0;
    p[vr_d_vr] = 0.5;
    p[vr_d_rv] = 0.5;
    p[vr_d_uu] = 5.0;
    p[vr_d_vv] = 8.0;
    p[vr_d_rr] = 0.5;
    p[vr_deadband_force] = 0.1;
    p[vr_deadband_moment] = 0.02;
    comp->data.int32[vr_substeps - INT32_VR_BASE] = 2;
}

/* M and its inverse (row major) from the parameters; Error if M is not positive definite. */
static Status invertMassMatrix(ModelInstance *comp) {
    const double *p = comp->data.float64;
    double *inverse = comp->data.internal;
    const double m11 = p[vr_mass] - p[vr_X_udot];
    const double m22 = p[vr_mass] - p[vr_Y_vdot];
    const double m23 = p[vr_mass] * p[vr_x_g] - p[vr_Y_rdot];
    const double m32 = p[vr_mass] * p[vr_x_g] - p[vr_N_vdot];
    const double m33 = p[vr_inertia_z] - p[vr_N_rdot];
    const double det = m22 * m33 - m23 * m32;
    int i;
    if (!(m11 > 0.0) || !(m22 > 0.0) || !(m33 > 0.0) || !(det > 0.0) || !isfinite(det)) {
        logMessage(comp, Error, "logStatusError",
                   "The mass matrix M = M_RB + M_A must be positive definite: M11 = %g, M22 = %g, M33 = %g, "
                   "det of the sway-yaw block = %g.", m11, m22, m33, det);
        return Error;
    }
    for (i = 0; i < 9; i++) {
        inverse[i] = 0.0;
    }
    inverse[0] = 1.0 / m11;
    inverse[4] = m33 / det;
    inverse[5] = -m23 / det;
    inverse[7] = -m32 / det;
    inverse[8] = m22 / det;
    return OK;
}

Status initialize(ModelInstance *comp) {
    double *p = comp->data.float64;
    int i;
    for (i = vr_mass; i <= vr_initial_yaw_rate; i++) {
        if (!isfinite(p[i])) {
            logMessage(comp, Error, "logStatusError", "%s is not finite.", variableName(TypeFloat64, (uint32_t)i));
            return Error;
        }
    }
    for (i = vr_d_u; i <= vr_deadband_moment; i++) {
        if (p[i] < 0.0) {
            logMessage(comp, Error, "logStatusError", "%s must not be negative, got %g.",
                       variableName(TypeFloat64, (uint32_t)i), p[i]);
            return Error;
        }
    }
    if (comp->data.int32[vr_substeps - INT32_VR_BASE] < 1) {
        logMessage(comp, Error, "logStatusError", "substeps must be at least 1, got %d.",
                   (int)comp->data.int32[vr_substeps - INT32_VR_BASE]);
        return Error;
    }
    if (invertMassMatrix(comp) >= Error) {
        return Error;
    }
    for (i = 0; i < NX; i++) {
        p[vr_north + i] = p[vr_initial_north + i];
    }
    return OK;
}

static double deadZone(double value, double band) {
    const double magnitude = fabs(value) - band;
    if (magnitude <= 0.0) {
        return 0.0;
    }
    return value > 0.0 ? magnitude : -magnitude;
}

/* x_dot = f(x, tau) for x = (north, east, yaw, u, v, r). */
static void derivatives(const ModelInstance *comp, const double *x, double *xdot) {
    const double *p = comp->data.float64;
    const double *inverse = comp->data.internal;
    const double c = cos(x[2]), s = sin(x[2]);
    const double m = p[vr_mass], xg = p[vr_x_g];
    const double u_c = c * p[vr_current_north] + s * p[vr_current_east];
    const double v_c = -s * p[vr_current_north] + c * p[vr_current_east];
    const double ur = x[3] - u_c, vr = x[4] - v_c, r = x[5];
    double tau[3], rhs[3];
    int i;

    tau[0] = deadZone(p[vr_force_surge], p[vr_deadband_force]);
    tau[1] = deadZone(p[vr_force_sway], p[vr_deadband_force]);
    tau[2] = deadZone(p[vr_moment_yaw], p[vr_deadband_moment]);

    /* tau - C_RB(nu_r) nu_r - C_A(nu_r) nu_r - D(nu_r) nu_r */
    rhs[0] = tau[0] - (-m * r * vr - m * xg * r * r) - ((p[vr_Y_vdot] * vr + p[vr_Y_rdot] * r) * r)
             - (p[vr_d_u] * ur + p[vr_d_uu] * fabs(ur) * ur);
    rhs[1] = tau[1] - (m * r * ur) - (-p[vr_X_udot] * ur * r)
             - (p[vr_d_v] * vr + p[vr_d_vr] * r + p[vr_d_vv] * fabs(vr) * vr);
    rhs[2] = tau[2] - (m * xg * r * ur) - ((-p[vr_Y_vdot] * vr - p[vr_Y_rdot] * r) * ur + p[vr_X_udot] * ur * vr)
             - (p[vr_d_rv] * vr + p[vr_d_r] * r + p[vr_d_rr] * fabs(r) * r);

    for (i = 0; i < 3; i++) {
        xdot[3 + i] = inverse[3 * i] * rhs[0] + inverse[3 * i + 1] * rhs[1] + inverse[3 * i + 2] * rhs[2];
    }
    xdot[3] += r * v_c; /* nu_c_dot = (r v_c, -r u_c, 0) */
    xdot[4] -= r * u_c;
    xdot[0] = c * x[3] - s * x[4];
    xdot[1] = s * x[3] + c * x[4];
    xdot[2] = x[5];
}

Status doStep(ModelInstance *comp, double h) {
    return integrateStates(comp, derivatives, vr_north, NX, vr_force_surge, vr_current_east, h,
                           comp->data.int32[vr_substeps - INT32_VR_BASE]);
}
