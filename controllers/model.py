"""The one definition of the vehicle model, eqs. (1)-(7) of the paper.

Planar 3-DOF: ``x = [N, E, psi, u, v, r]``, ``M nu_dot + D nu = tau`` and
``eta_dot = J(psi) nu``. Every OCP, the centralized baseline and the tests that
check the C FMU use the functions below, so there is exactly one place where
the dynamics are written in Python.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import casadi as ca
import numpy as np

STATE_NAMES = ("N", "E", "psi", "u", "v", "r")
STATE_UNITS = ("m", "m", "rad", "m/s", "m/s", "rad/s")
INPUT_NAMES = ("tau_X", "tau_Y", "tau_N")
INPUT_UNITS = ("N", "N", "N.m")  # as the vehicle FMU declares them (FMI unit names)
NX = len(STATE_NAMES)
NU = len(INPUT_NAMES)


@dataclass(frozen=True)
class VehicleParameters:
    """Rigid-body parameters of one vehicle (Table I defaults).

    Parameters
    ----------
    M : tuple of float
        Diagonal of the inertia matrix (including added mass).
    D : tuple of float
        Diagonal of the linear damping matrix.
    D_quad : tuple of float
        Diagonal of an optional quadratic damping ``D_quad |nu| nu`` (paper: 0).
    tau_max : tuple of float
        Symmetric input bound ``|tau|_inf`` per DOF.
    """

    M: tuple[float, float, float] = (10.0, 10.0, 1.0)
    D: tuple[float, float, float] = (30.0, 30.0, 1.0)
    D_quad: tuple[float, float, float] = (0.0, 0.0, 0.0)
    tau_max: tuple[float, float, float] = field(default=(5.0, 5.0, 1.5))


def vehicle_ode(params: VehicleParameters, current_ne=(0.0, 0.0)) -> ca.Function:
    """Continuous dynamics ``x_dot = f(x, tau)`` as a CasADi function.

    Parameters
    ----------
    params : VehicleParameters
        Inertia and damping diagonals.
    current_ne : tuple of float
        Constant water current in the North-East frame [m/s]. Damping acts on
        the velocity relative to the water, as in the FMU.

    Returns
    -------
    casadi.Function
        ``f(x[6], tau[3]) -> x_dot[6]``.
    """
    x = ca.SX.sym("x", NX)
    tau = ca.SX.sym("tau", NU)
    psi = x[2]
    nu = x[3:6]
    c, s = ca.cos(psi), ca.sin(psi)
    # Current expressed in the body frame: nu_c = J(psi)^T [Vc_N, Vc_E, 0].
    nu_c = ca.vertcat(c * current_ne[0] + s * current_ne[1], -s * current_ne[0] + c * current_ne[1], 0)
    nu_r = nu - nu_c
    M = np.asarray(params.M, dtype=float)
    D = np.asarray(params.D, dtype=float)
    Dq = np.asarray(params.D_quad, dtype=float)
    damping = D * nu_r + Dq * ca.fabs(nu_r) * nu_r
    nu_dot = (tau - damping) / M
    eta_dot = ca.vertcat(c * nu[0] - s * nu[1], s * nu[0] + c * nu[1], nu[2])
    return ca.Function("f", [x, tau], [ca.vertcat(eta_dot, nu_dot)], ["x", "tau"], ["x_dot"])


def rk4_step(params: VehicleParameters, dt: float, substeps: int = 1, current_ne=(0.0, 0.0)) -> ca.Function:
    """Discrete model ``x+ = F(x, tau)``: ``substeps`` RK4 steps over ``dt`` with tau held.

    This is the discretization of Sec. V of the paper, and what the
    ``Vehicle3DOF`` FMU computes in one ``doStep(dt)`` with the same substeps.
    """
    f = vehicle_ode(params, current_ne)
    x = ca.SX.sym("x", NX)
    tau = ca.SX.sym("tau", NU)
    h = dt / substeps
    xk = x
    for _ in range(substeps):
        k1 = f(xk, tau)
        k2 = f(xk + h / 2 * k1, tau)
        k3 = f(xk + h / 2 * k2, tau)
        k4 = f(xk + h * k3, tau)
        xk = xk + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
    return ca.Function("F", [x, tau], [xk], ["x", "tau"], ["x_next"])
