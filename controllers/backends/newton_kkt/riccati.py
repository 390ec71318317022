"""Code generation of the Riccati path: one Newton step on the KKT system as stage functions looped over the horizon.

One Newton iteration is one generated function: the exact Hessian and
Jacobian per stage, a Riccati sweep over the horizon that eliminates, stage by
stage, the inputs fixed at a bound and the active state constraints of the
next knot, the update, the KKT error and the next active-set prediction at the
new point. A state constraint on x_{k+1} is a mixed constraint on (x_k, u_k)
through the dynamics, so it is eliminated in stage k together with the input
(a Schur complement).

Every horizon-long part is a loop over one stage, as acados builds its
solvers: the derivatives (H, J, g, grad f as per-stage blocks) and the
residuals, KKT error and masks at the new point are stage functions
``map``-ped over the knots (:func:`~.stagewise.stagewise`, which checks that
each stage really is the reference stage's function); the backward and
forward Riccati sweeps are ``mapaccum`` loops. The generated C is a few
stages long instead of the whole horizon, which keeps it in the caches
between calls from Python and compiles in seconds.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import reduce

import casadi as ca
import numpy as np

from controllers.backends.newton_kkt.blocks import (
    column_size,
    factor_blocks,
    pack,
    step_unstacked,
    unpack,
)
from controllers.backends.newton_kkt.description import StageStructure
from controllers.backends.newton_kkt.kkt_error import dual_scale, fmax_all, kkt_terms
from controllers.backends.newton_kkt.stagewise import stagewise


@dataclass(frozen=True)
class RiccatiFunctions:
    """The generated functions of the Riccati path (each one flat input, one flat output).

    Attributes
    ----------
    newton : Function
        One Newton step: ``[y, lam_g, p, m_u, t_u, a_g, t_g]`` to ``[y, lam_g,
        lam_u, g, f, err, checksum, next (m_u, t_u, a_g, t_g), w]`` at the new point.
    newton_with_factors : Function or None
        The same step, its output followed by the factor blocks the
        sensitivity step reads (:func:`~.blocks.factor_blocks`); None unless asked for.
    residual : Function
        The KKT error at a given point (the line search's trial points):
        ``[y, lam_g, lam_u, p]`` to ``[err, checksum, next masks]``.
    """

    newton: ca.Function
    newton_with_factors: ca.Function | None
    residual: ca.Function


@dataclass(frozen=True)
class _StageColumn:
    """One stage's column ``[S; M]``: its derivative blocks S, then its active set M.

    M is ``(m_u, delta_u)`` -- 1 for a free input, and the step ``t_u - u``
    of an input fixed at its bound -- then, with object rows, their ``(a, t)``.
    """

    nx: int
    nu: int
    mo: int

    @property
    def blocks(self) -> list:
        """Names and shapes of S's blocks, in column order."""
        nx, nu, mo = self.nx, self.nu, self.mo
        return [("A", (nx, nx)), ("B", (nx, nu)), ("d", (nx, 1)), ("Hxx", (nx, nx)), ("hx", (nx, 1)),
                ("Huu", (nu, nu)), ("Hux", (nu, nx)), ("hu", (nu, 1))] + ([("C", (mo, nx)), ("gk", (mo, 1))] if mo else [])

    @property
    def n_s(self) -> int:
        """Length of S."""
        return column_size(self.blocks)

    @property
    def n_m(self) -> int:
        """Length of M."""
        return 2 * self.nu + 2 * self.mo

    @property
    def n_v(self) -> int:
        """Length of the cost-to-go ``V = (vec P, p)``."""
        return self.nx * self.nx + self.nx

    @property
    def n_gains(self) -> int:
        """Length of the gains the backward sweep hands to the forward one.

        ``(vec K, kf)`` and, with object rows, ``(vec Nx, n0)``.
        """
        nx, nu, mo = self.nx, self.nu, self.mo
        return nu * nx + nu + (mo * nx + mo if mo else 0)

    def unpack(self, S) -> list:
        """S's blocks, in :attr:`blocks` order."""
        blocks = unpack(self.blocks, S)
        return [blocks[name] for name, _ in self.blocks]


@dataclass(frozen=True)
class _StepParts:
    """What a Newton step is composed of, in MX: the stage functions and the horizon's columns.

    ``SDM`` holds one stage column per knot (:class:`_StageColumn`), ``VNm``
    the terminal cost-to-go; ``IN`` is the step's flat input, of which ``Y``
    and ``Pm`` are the current ``y`` and ``p``.
    """

    column: _StageColumn
    N: int
    backward: dict
    forward: dict
    IN: ca.MX
    Y: ca.MX
    Pm: ca.MX
    SDM: ca.MX
    VNm: ca.MX
    residual: ca.Function
    gather: np.ndarray
    w_of: ca.Function


def riccati_functions(stages: StageStructure, with_factors: bool) -> RiccatiFunctions:
    """The Newton step (with the current active set) by a Riccati sweep, and the residual function.

    The step's input ends with the active set: ``m_u`` is 1 for a free input
    and 0 for one fixed by an active bound (its step is ``t_u - u``). Row j of
    ``obj_rows[k]`` is an inequality on the state x_{k+1}; with ``a_g[j] = 1``
    it is enforced as the linearized equality ``g_j + C dx = t_g[j]``, else its
    multiplier is 0.

    ``with_factors``: also the variant of the step that writes the factors
    for the sensitivity step (the rounds that may be followed by one take it;
    writing the factors costs time the other rounds do not spend).
    """
    prob = stages.problem
    N, nx, nu, ny, ng = prob.N, prob.nx, prob.nu, prob.ny, prob.ng
    y, lam_g, p = prob.y, prob.lam_g, prob.p
    column = _StageColumn(nx, nu, stages.mo)
    a_g, t_g = ca.SX.sym("a_g", ng), ca.SX.sym("t_g", ng)  # a_g 1: row enforced as equality at target t_g
    m_u, t_u = ca.SX.sym("m_u", N * nu), ca.SX.sym("t_u", N * nu)
    cols, masks, VN = _stage_columns(stages, m_u, t_u, a_g, t_g)
    floor = _convexification_floor(stages)
    V, SM = ca.SX.sym("V", column.n_v), ca.SX.sym("SM", column.n_s + column.n_m)
    backward = _backward_stage(column, V, SM, floor, with_factors)
    forward = _forward_stage(column, SM, with_factors)
    # Compose in MX.
    Y, LGm, Pm = ca.MX.sym("y", ny), ca.MX.sym("lam_g", ng), ca.MX.sym("p", p.shape[0])
    MU, TU, AG, TG = ca.MX.sym("m_u", N * nu), ca.MX.sym("t_u", N * nu), ca.MX.sym("a_g", ng), ca.MX.sym("t_g", ng)
    per_stage, _ = stagewise("derivs", [ca.vertcat(cols[k], masks[k]) for k in range(N)],
                             [y, lam_g, p, m_u, t_u, a_g, t_g], [Y, LGm, Pm, MU, TU, AG, TG])
    SDM = ca.reshape(per_stage, column.n_s + column.n_m, N)
    VNm = ca.Function("derivs_terminal", [y, lam_g, p], [VN])(Y, LGm, Pm)
    residual = _residual_function(stages, Pm)
    parts = _StepParts(column=column, N=N, backward=backward, forward=forward, IN=ca.vertcat(Y, LGm, Pm, MU, TU, AG, TG),
                       Y=Y, Pm=Pm, SDM=SDM, VNm=VNm, residual=residual, gather=stages.multiplier_gather(),
                       w_of=prob.w_of)
    # The KKT error and next masks at a given point (the line search's trial points), with a checksum.
    LU = ca.MX.sym("lam_u", N * nu)
    _, err_at, nxt_at, _ = residual(Y, LGm, LU, Pm)
    at_point = ca.Function("newton_residual", [ca.vertcat(Y, LGm, LU, Pm)],
                           [ca.vertcat(err_at, ca.sum1(ca.vertcat(Y, LGm, LU)), nxt_at)])
    newton = _newton_step(parts, False)
    return RiccatiFunctions(newton, _newton_step(parts, True) if with_factors else None, at_point)


def convexified(M: ca.SX, floor: float = 1e-4) -> ca.SX:
    """``M`` if it is positive definite, else ``M + delta I`` with delta from Gershgorin's bound.

    acados' ``GERSHGORIN_LEVENBERG_MARQUARDT`` regularization, for one block,
    with the negative curvature mirrored.

    Far from the solution the Lagrangian Hessian can be indefinite (large
    dynamics multipliers times the model's curvature); a stage's reduced input
    Hessian then has a negative eigenvalue and the Riccati step heads for a
    saddle. Positive definiteness is tested by Sylvester's criterion (leading
    minors, a few flops for the 3 x 3 block); where it holds -- always near a
    minimum satisfying the second-order conditions -- the step is the exact
    Newton step, so the local quadratic convergence stays. Where it fails,
    the smallest Gershgorin bound ``b`` (at most the smallest eigenvalue, so
    negative here) is lifted to ``floor + |b|`` (``delta = floor - 2 b``): a
    direction of negative curvature gets at least its curvature with the sign
    flipped, plus ``floor`` (the caller passes the input cost's curvature,
    2 R). Lifting it to ``floor`` alone left that direction with the curvature
    ``floor``: steps as long as the gradient over it, a cost-to-go of 1e7
    and Newton steps whose KKT error blew up to 1e57 on the scaling line of
    sixteen vehicles (``docs/performance.md``).
    """
    M = (M + M.T) / 2
    n = M.shape[0]
    pd = ca.SX(1)
    for k in range(1, n + 1):
        pd = ca.logic_and(pd, ca.det(M[:k, :k]) > 0)
    gershgorin = reduce(ca.fmin, [M[i, i] - sum(ca.fabs(M[i, j]) for j in range(n) if j != i) for i in range(n)])
    delta = ca.if_else(pd, 0.0, ca.fmax(0.0, floor - 2 * gershgorin))
    return M + delta * ca.SX.eye(n)


def _stage_columns(stages: StageStructure, m_u, t_u, a_g, t_g) -> tuple[list, list, ca.SX]:
    """Per stage, the derivative blocks S_k and the active set M_k (SX); and the terminal ``(vec Hxx, hx)``.

    Stage k holds the dynamics rows of x_{k+1} (``A`` on x_k, ``B`` on u_k,
    the residual ``d``), the Hessian blocks of (x_k, u_k) and their
    gradient, and the object rows on x_{k+1} padded to ``mo`` rows. Stage 0
    has no state variable (x_0 is a parameter): its state blocks are zero.
    """
    prob, mo = stages.problem, stages.mo
    N, nx, nu, iu_y, ix_y = prob.N, prob.nx, prob.nu, prob.iu_y, prob.ix_y
    y, H, J, g, grad_f = prob.y, prob.H, prob.J, prob.g, prob.grad_f
    Z = ca.SX.zeros
    cols, masks = [], []
    for k in range(N):
        rows = list(range(nx * k, nx * k + nx))
        A = J[rows, ix_y[k - 1]] if k > 0 else Z(nx, nx)
        B = J[rows, iu_y[k]]
        Hxx = H[ix_y[k - 1], ix_y[k - 1]] if k > 0 else Z(nx, nx)
        hx = grad_f[ix_y[k - 1]] if k > 0 else Z(nx, 1)
        Hux = H[iu_y[k], ix_y[k - 1]] if k > 0 else Z(nu, nx)
        blocks = [A, B, g[rows], Hxx, hx, H[iu_y[k], iu_y[k]], Hux, grad_f[iu_y[k]]]
        mk = []
        if mo:
            r = stages.obj_rows[k]
            C = ca.vertcat(J[r, ix_y[k]], Z(mo - len(r), nx)) if r else Z(mo, nx)
            gk = ca.vertcat(g[r], Z(mo - len(r), 1)) if r else Z(mo, 1)
            ak = ca.vertcat(a_g[r], Z(mo - len(r), 1)) if r else Z(mo, 1)
            tk = ca.vertcat(t_g[r], Z(mo - len(r), 1)) if r else Z(mo, 1)
            blocks += [C, gk]
            mk = [ak, tk]
        cols.append(ca.vertcat(*[ca.vec(b) for b in blocks]))
        uk = m_u[nu * k: nu * k + nu]
        masks.append(ca.vertcat(uk, (1 - uk) * (t_u[nu * k: nu * k + nu] - y[iu_y[k]]), *mk))
    VN = ca.vertcat(ca.vec(H[ix_y[N - 1], ix_y[N - 1]]), grad_f[ix_y[N - 1]])
    return cols, masks, VN


def _convexification_floor(stages: StageStructure) -> float:
    """The smallest eigenvalue the convexification lifts a stage's input block to.

    The input cost's own curvature (a constant, 2 R) where it is one, so
    that a shifted block steps as the objective alone would: a tiny floor
    makes steps as long as the gradient over it, and the Riccati recursion
    overflows within a few stages.
    """
    prob = stages.problem
    Huu_f = ca.hessian(prob.f, prob.y[prob.iu_y[0]])[0]
    floor = 1e-4
    if not ca.depends_on(Huu_f, ca.vertcat(prob.y, prob.p)):
        floor = max(floor, float(np.min(np.diag(np.asarray(ca.evalf(Huu_f))))))
    return floor


def _backward_stage(column: _StageColumn, V, SM, floor: float, with_factors: bool) -> dict:
    """The backward Riccati stage ``(V_{k+1}, [S; M]) -> (V_k, [gains; V_{k+1}])``, keyed by ``with_factors``.

    A stage's column is one argument and its gains and V_{k+1} one result: no
    row slices of the stage matrices between the loops. The variant with
    factors (key True) also outputs what the sensitivity step's backward
    sweep reads of this stage.
    """
    nx, nu, mo = column.nx, column.nu, column.mo
    S, M = SM[:column.n_s], SM[column.n_s:]
    A, B, d, Hxx, hx, Huu, Hux, hu, *obj = column.unpack(S)
    Pv, pv = ca.reshape(V[:nx * nx], nx, nx), V[nx * nx:]
    mk, delta = M[:nu], M[nu:2 * nu]
    D = ca.diag(mk)
    PB = Pv @ B
    s_ = Pv @ d + pv
    Quu = Huu + B.T @ PB
    qu = hu + B.T @ s_
    Qinv = ca.inv(convexified(D @ Quu @ D + ca.diag(1 - mk), floor))
    qv = D @ (qu + Quu @ delta)
    Qux = Hux + PB.T @ A
    Qvx = D @ Qux
    if mo:
        C, gk = obj
        ak, tk = M[2 * nu:2 * nu + mo], M[2 * nu + mo:]
        Am = ca.diag(ak)
        Gm = Am @ (C @ B) @ D
        em = ak * (gk - tk + C @ (d + B @ delta))
        GQ = Gm @ Qinv
        Sinv = ca.inv(GQ @ Gm.T + ca.diag(1 - ak))
        n0 = Sinv @ (em - GQ @ qv)
        Gxm = Am @ C @ A
        Nx = Sinv @ (Gxm - GQ @ Qvx)
        kf = -Qinv @ (qv + Gm.T @ n0)
        K = -Qinv @ (Qvx + Gm.T @ Nx)
    else:
        kf = -Qinv @ qv
        K = -Qinv @ Qvx
    Pn = Hxx + A.T @ Pv @ A + Qvx.T @ K
    pn = hx + A.T @ s_ + Qux.T @ delta + Qvx.T @ kf
    gains = [ca.vec(K), kf]
    if mo:
        Pn = Pn + Gxm.T @ Nx
        pn = pn + Gxm.T @ n0
        gains += [ca.vec(Nx), n0]
    Pn = (Pn + Pn.T) / 2
    outs = [ca.vertcat(ca.vec(Pn), pn), ca.vertcat(*gains, V)]
    backward = {False: ca.Function("riccati_bwd", [V, SM], outs)}
    if with_factors:
        blocks_b, _ = factor_blocks(nx, nu, mo)
        ex_b = pack(blocks_b, dict(A=A, B=B, mk=mk, Qinv=Qinv, Qvx=Qvx, **(dict(SGQ=Sinv @ GQ, Gm=Gm, Gxm=Gxm) if mo else {})))
        backward[True] = ca.Function("riccati_bwd", [V, SM], outs + [ex_b])
    return backward


def _forward_stage(column: _StageColumn, SM, with_factors: bool) -> dict:
    """The forward Riccati stage, keyed by ``with_factors``.

    ``(dx_k, [S; M], [gains; V_{k+1}]) -> (dx_{k+1}, [du, dx+, lam, nu, lu])``: the
    stage's steps and multipliers. The variant with factors (key True) also outputs what the sensitivity
    step's forward sweep reads of this stage (in stage order: this sweep's order).
    """
    nx, nu, mo = column.nx, column.nu, column.mo
    dx, GV = ca.SX.sym("dx", nx), ca.SX.sym("GV", column.n_gains + column.n_v)
    G, Vn = GV[:column.n_gains], GV[column.n_gains:]
    S, M = SM[:column.n_s], SM[column.n_s:]
    A, B, d, Hxx, hx, Huu, Hux, hu, *obj = column.unpack(S)
    mk, delta = M[:nu], M[nu:2 * nu]
    K = ca.reshape(G[:nu * nx], nu, nx)
    kf = G[nu * nx:nu * nx + nu]
    v = K @ dx + kf
    du = ca.diag(mk) @ v + delta
    dx1 = A @ dx + B @ du + d
    lam = ca.reshape(Vn[:nx * nx], nx, nx) @ dx1 + Vn[nx * nx:]
    outs = [du, dx1]
    if mo:
        C, gk = obj
        o = nu * nx + nu
        Nx = ca.reshape(G[o:o + mo * nx], mo, nx)
        nu_k = Nx @ dx + G[o + mo * nx:]
        lam = lam + C.T @ nu_k
    lu = (1 - mk) * -(hu + Huu @ du + Hux @ dx + B.T @ lam)
    outs += [lam] + ([nu_k] if mo else []) + [lu]
    forward = {False: ca.Function("riccati_fwd", [dx, SM, GV], [dx1, ca.vertcat(*outs)])}
    if with_factors:
        _, blocks_f = factor_blocks(nx, nu, mo)
        ex_f = pack(blocks_f, dict(A=A, B=B, mk=mk, K=K, P1=ca.reshape(Vn[:nx * nx], nx, nx), Huu=Huu, Hux=Hux,
                                   **(dict(C=obj[0], Nx=Nx) if mo else {})))
        forward[True] = ca.Function("riccati_fwd", [dx, SM, GV], [dx1, ca.vertcat(*outs), ex_f])
    return forward


def _residual_function(stages: StageStructure, Pm) -> ca.Function:
    """``(y, lam_g, lam_u, p) -> (g, err, next masks, f)`` at a point, stage by stage.

    Per stage: its rows of g, the stationarity of its variables, its error
    terms and masks (one function, built once for both variants of the step).
    """
    prob = stages.problem
    N, nu, ny, ng, u_pos = prob.N, prob.nu, prob.ny, prob.ng, prob.u_pos
    y, lam_g, p, J, g, grad_f, f = prob.y, prob.lam_g, prob.p, prob.J, prob.g, prob.grad_f, prob.f
    ys, lgs, lus = ca.SX.sym("ys", ny), ca.SX.sym("lgs", ng), ca.SX.sym("lus", N * nu)
    Eu = ca.DM(ca.Sparsity.triplet(N * nu, ny, list(range(N * nu)), u_pos.tolist()), 1.0)
    g1 = ca.substitute(g, y, ys)
    stat1 = ca.substitute(grad_f + J.T @ lam_g, ca.vertcat(y, lam_g), ca.vertcat(ys, lgs)) + Eu.T @ lus
    f1 = ca.substitute(f, y, ys)
    terms = kkt_terms(prob, ys[u_pos.tolist()], lgs, lus, g1)
    stage_exprs, dest = _residual_stages(stages, g1, stat1, terms)
    Y1, LG1, LU1 = ca.MX.sym("y1", ny), ca.MX.sym("lam_g1", ng), ca.MX.sym("lam_u1", N * nu)
    flat, _ = stagewise("resid", stage_exprs, [ys, lgs, lus, p], [Y1, LG1, LU1, Pm])
    at = {d: i for i, d in enumerate(dest)}
    errm = ca.fmax(ca.mmax(flat[[at[("stat", k)] for k in range(N)]]) / dual_scale(LG1, ng),
                   ca.mmax(flat[[at[("err", k)] for k in range(N)]]))
    return ca.Function("residual", [Y1, LG1, LU1, Pm], [
        flat[[at[("g", j)] for j in range(ng)]], errm,
        flat[[at[(key, i)] for key, n in (("m", N * nu), ("tu", N * nu), ("a", ng), ("t", ng)) for i in range(n)]],
        ca.Function("objective", [ys, p], [f1])(Y1, Pm)])


def _residual_stages(stages: StageStructure, g1, stat1, terms) -> tuple[list, list]:
    """Each stage's residual column (SX), and where each of its entries goes: ``(output, index)``.

    ``terms`` are :func:`~.kkt_error.kkt_terms`' lists at the point.
    """
    prob = stages.problem
    N, nx, nu, iu_y, ix_y = prob.N, prob.nx, prob.nu, prob.iu_y, prob.ix_y
    row_err, a_next, t_next, in_err, m_next, tu_next = terms
    stage_exprs, dest = [], []
    for k in range(N):
        rows = list(range(nx * k, nx * k + nx)) + list(stages.obj_rows[k])
        ins = list(range(nu * k, nu * k + nu))
        var = iu_y[k] + ix_y[k]
        stage_exprs.append(ca.vertcat(
            g1[rows], ca.mmax(ca.fabs(stat1[var])), fmax_all([row_err[j] for j in rows] + [in_err[i] for i in ins]),
            *[a_next[j] for j in rows], *[t_next[j] for j in rows], *[m_next[i] for i in ins], *[tu_next[i] for i in ins]))
        dest += ([("g", j) for j in rows] + [("stat", k), ("err", k)] + [("a", j) for j in rows] + [("t", j) for j in rows]
                 + [("m", i) for i in ins] + [("tu", i) for i in ins])
    return stage_exprs, dest


def _newton_step(parts: _StepParts, with_factors: bool) -> ca.Function:
    """The Newton step: the two sweeps, the update and the residuals at the new point.

    Its output: the new iterate, its KKT error, a checksum, the next masks,
    the iterate in the Nlp's layout and, ``with_factors``, the factor blocks
    last (the sensitivity step reads them in place). The checksum is the sum
    of the new iterate: C's fmax in the KKT error ignores NaN, a sum carries
    any NaN or inf.
    """
    N, nx, nu, mo = parts.N, parts.column.nx, parts.column.nu, parts.column.mo
    rev = list(range(N - 1, -1, -1))
    _, GVr, *EXb = parts.backward[with_factors].mapaccum("riccati_bwd_loop", N)(parts.VNm, parts.SDM[:, rev])
    _, columns, *EXf = parts.forward[with_factors].mapaccum("riccati_fwd_loop", N)(ca.MX.zeros(nx), parts.SDM, GVr[:, rev])
    dy, lam_g1, lam_u = step_unstacked(columns, nu, nx, mo, parts.gather)
    y1 = parts.Y + dy
    g1m, err, nxtm, f1m = parts.residual(y1, lam_g1, lam_u, parts.Pm)
    return ca.Function("newton_riccati", [parts.IN], [ca.vertcat(
        y1, lam_g1, lam_u, g1m, f1m, err, ca.sum1(ca.vertcat(y1, lam_g1)), nxtm, parts.w_of(y1, parts.Pm),
        *[ca.vec(e) for e in EXb + EXf])])
