"""Code generation of the sensitivity step: the last Newton system solved again for a change of the parameters.

Between two negotiation rounds p changes only in the linear cost terms (the
dual step), so the KKT right-hand side changes by ``d grad_f / dp . dp`` and
nothing else. Solving the Newton system of the last iteration (its Riccati
factors, active set and derivatives frozen) with that right-hand side is two
cheap sweeps over the stored factors: the tangential predictor of parametric
NLP (Diehl's real-time iteration, Zavala and Biegler's advanced-step NMPC). It
keeps the active set; the final round of a step iterates Newton to tolerance
from its result, so the input applied is exact.
"""

from __future__ import annotations

import casadi as ca

from controllers.backends.newton_kkt.blocks import (
    column_size,
    factor_blocks,
    step_unstacked,
    unpack,
)
from controllers.backends.newton_kkt.description import StageStructure


def sensitivity_step(stages: StageStructure) -> ca.Function:
    """The parametric sensitivity of the last Newton step: the KKT solution moved by a change of p, to first order.

    With ``dq = mk * (dhu + B' dpv')`` (``dpv'`` of the next stage):
    backward ``dn0 = -SGQ dq``, ``dkf = -Qinv (dq + Gm' dn0)``,
    ``dpv = dhx + A' dpv' + Qvx' dkf + Gxm' dn0``; forward
    ``du = mk * (K dx + dkf)``, ``dx+ = A dx + B du``, multipliers
    ``dlam = P1 dx+ + dpv' + C' (Nx dx + dn0)`` -- the Newton step's own
    recursions with the gradient as the only right-hand side.

    Input: the factor blocks the Newton step outputs last
    (:func:`~.blocks.factor_blocks`), ``p``, the ``p`` of the previous solve and the
    current ``(y, lam_g, lam_u)``. Output: ``p`` (the next call's previous p),
    the moved ``(y, lam_g, lam_u)``, the objective there, a checksum (the sum of
    the moved state: it carries any NaN or inf), the move's max-norm and the
    iterate in the Nlp's layout. The sweeps are ``mapaccum`` loops over one
    stage, as in the Newton step.
    """
    prob, mo = stages.problem, stages.mo
    N, nx, nu, ny, ng = prob.N, prob.nx, prob.nu, prob.ny, prob.ng
    y, p, f = prob.y, prob.p, prob.f
    blocks_b, blocks_f = factor_blocks(nx, nu, mo)
    LB, LF = column_size(blocks_b), column_size(blocks_f)
    grad_fun = _gradient_change(stages)
    bwd = _backward_stage(nx, nu, mo, blocks_b)
    fwd = _forward_stage(nx, nu, mo, blocks_f)
    # Compose in MX.
    FB, FF = ca.MX.sym("exb", LB * N), ca.MX.sym("exf", LF * N)
    Pm, Pp = ca.MX.sym("p", p.shape[0]), ca.MX.sym("p_prev", p.shape[0])
    Y, LG, LU = ca.MX.sym("y", ny), ca.MX.sym("lam_g", ng), ca.MX.sym("lam_u", N * nu)
    DGr, dpvN = grad_fun(Y, Pm, Pp)
    _, FFr = bwd.mapaccum("sensitivity_bwd_loop", N)(dpvN, ca.reshape(FB, LB, N), DGr)
    rev = list(range(N - 1, -1, -1))
    _, columns = fwd.mapaccum("sensitivity_fwd_loop", N)(ca.MX.zeros(nx), ca.reshape(FF, LF, N), FFr[:, rev])
    dy, dlam_g, dlam_u = step_unstacked(columns, nu, nx, mo, stages.multiplier_gather())
    y1, lam_g1, lam_u1 = Y + dy, LG + dlam_g, LU + dlam_u
    f1 = ca.Function("objective", [y, p], [f])(y1, Pm)
    IN = ca.vertcat(FB, FF, Pm, Pp, Y, LG, LU)
    step_max = ca.mmax(ca.fabs(dy))
    return ca.Function("newton_sensitivity", [IN], [ca.vertcat(
        Pm, y1, lam_g1, lam_u1, f1, ca.sum1(ca.vertcat(y1, lam_g1, lam_u1)), step_max, prob.w_of(y1, Pm))])


def _gradient_change(stages: StageStructure) -> ca.Function:
    """``(y, p, p_prev) -> (per-stage (du_grad, dx_grad), last stage first; the terminal dx_grad)``.

    Exact, not a linearization: the duals enter the cost linearly.
    """
    prob = stages.problem
    N, nx, iu_y, ix_y, y, p = prob.N, prob.nx, prob.iu_y, prob.ix_y, prob.y, prob.p
    p_prev = ca.SX.sym("p_prev", p.shape[0])
    dgrad = ca.jtimes(prob.grad_f, p, p - p_prev)
    zx = ca.SX.zeros(nx)
    per_stage = [ca.vertcat(dgrad[iu_y[k]], dgrad[ix_y[k - 1]] if k > 0 else zx) for k in range(N)]
    return ca.Function("sensitivity_rhs", [y, p, p_prev], [ca.horzcat(*per_stage[::-1]), dgrad[ix_y[N - 1]]])


def _backward_stage(nx: int, nu: int, mo: int, blocks_b: list) -> ca.Function:
    """Backward stage: ``(dpv', factors, gradient change) -> (dpv, the stage's (dkf, dn0, dpv', dhu))``."""
    dpv1, exb, dg = ca.SX.sym("dpv1", nx), ca.SX.sym("exb", column_size(blocks_b)), ca.SX.sym("dg", nu + nx)
    b = unpack(blocks_b, exb)
    dhu, dhx = dg[:nu], dg[nu:]
    dq = b["mk"] * (dhu + b["B"].T @ dpv1)
    dn0 = -b["SGQ"] @ dq if mo else ca.SX(0, 1)
    dkf = -b["Qinv"] @ (dq + (b["Gm"].T @ dn0 if mo else 0))
    dpv = dhx + b["A"].T @ dpv1 + b["Qvx"].T @ dkf + (b["Gxm"].T @ dn0 if mo else 0)
    return ca.Function("sensitivity_bwd", [dpv1, exb, dg], [dpv, ca.vertcat(dkf, dn0, dpv1, dhu)])


def _forward_stage(nx: int, nu: int, mo: int, blocks_f: list) -> ca.Function:
    """Forward stage: ``(dx, factors, backward results) -> (dx+, the stage's (du, dx+, dlam, dnu, dlu))``."""
    dx, exf, ff = ca.SX.sym("dx", nx), ca.SX.sym("exf", column_size(blocks_f)), ca.SX.sym("ff", nu + mo + nx + nu)
    a = unpack(blocks_f, exf)
    dkf, dn0, dpv1, dhu = ff[:nu], ff[nu:nu + mo], ff[nu + mo:nu + mo + nx], ff[nu + mo + nx:]
    du = a["mk"] * (a["K"] @ dx + dkf)
    dx1 = a["A"] @ dx + a["B"] @ du
    dlam = a["P1"] @ dx1 + dpv1
    dnu = a["Nx"] @ dx + dn0 if mo else ca.SX(0, 1)
    if mo:
        dlam = dlam + a["C"].T @ dnu
    dlu = (1 - a["mk"]) * -(dhu + a["Huu"] @ du + a["Hux"] @ dx + a["B"].T @ dlam)
    return ca.Function("sensitivity_fwd", [dx, exf, ff], [dx1, ca.vertcat(du, dx1, dlam, dnu, dlu)])
