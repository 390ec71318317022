"""The general path: Newton on the full KKT system with CasADi's sparse QR, for problems without the stage structure.

Every inequality (rows of g and bounds on y) is in the system, enforced as an
equality where the active-set rule predicts it active and with a zero
multiplier elsewhere; the unknowns are ordered knot by knot, which keeps the
KKT matrix banded. One iteration is one call of a generated function (the
step, then the residuals at the new point); the stopping test and the next
active set are computed here in numpy. Slower than the Riccati path, and
without real-time or sensitivity steps.
"""

from __future__ import annotations

import time

import casadi as ca
import numpy as np

from controllers.backends.base import NlpResult
from controllers.backends.newton_kkt.description import (
    ACTIVE_SET_WEIGHT,
    ReducedProblem,
    row_knots,
)
from controllers.backends.newton_kkt.options import NewtonKktOptions
from controllers.codegen import compile_function, wait_compiled


class GeneralKktPath:
    """Newton-KKT iterations on the full system of ``problem`` (see the module docstring).

    Parameters
    ----------
    problem : ReducedProblem
        The reduced local problem.
    options : NewtonKktOptions
        ``tol``, ``max_iter``, ``linsol``, and ``compile``/``codegen`` for the step.
    """

    def __init__(self, problem: ReducedProblem, options: NewtonKktOptions) -> None:
        self.problem = problem
        self._tol = options.tol
        self._max_iter = options.max_iter
        step = _newton_qr(problem, options.linsol)
        if options.compile:
            step = ca.external("newton_qr", str(wait_compiled(*compile_function(step, problem.cache_tag + "_qr",
                                                                                options.codegen))))
        self._step = step
        # Bound multipliers of the last converged solve: a warm start carries only lam_g.
        self._lam_x = np.zeros(problem.nb)
        # (offsets in the step's output: y, lam_g, lam_x, g, stationarity, f)
        self._out = np.cumsum([0, problem.ny, problem.ng, problem.nb, problem.ng, problem.ny, 1])

    def solve(self, p: np.ndarray, w0: np.ndarray, lam_g0: np.ndarray | None,
              start: float) -> tuple[NlpResult | None, int]:
        """Iterate from the warm start ``(w0, lam_g0)``: the converged result (None if not converged) and the iterations.

        Not converged: ``max_iter`` reached, a non-finite iterate or a failed
        evaluation (e.g. a singular KKT system, an active set without LICQ).
        ``start`` is the solve's start time (``perf_counter``).
        """
        prob, o = self.problem, self._out
        y = np.asarray(w0, dtype=float)[prob.ymap]
        if lam_g0 is None:
            lam_g = np.zeros(prob.ng)
            lam_x = np.zeros(prob.nb)
        else:
            lam_g = np.asarray(lam_g0, dtype=float).copy()
            lam_x = self._lam_x.copy()
        a_g, t_g, a_x, t_x = self._first_active_set(y, lam_g, lam_x)
        ok = False
        it = 0
        for it in range(1, self._max_iter + 1):
            try:
                out = np.asarray(self._step(np.concatenate([y, lam_g, lam_x, p, a_g, t_g, a_x, t_x]))).ravel()
            except RuntimeError:  # e.g. a singular KKT system: IPOPT, as on the Riccati path
                break
            y, lam_g, lam_x, g, stat, fval = (out[o[i]:o[i + 1]].copy() for i in range(6))
            if not (np.all(np.isfinite(y)) and np.all(np.isfinite(lam_g))):
                break
            if self._converged(y, g, stat, lam_g, lam_x):
                ok = True
                break
            a_g, t_g, a_x, t_x = self._active(y, g, lam_g, lam_x)
        if not ok:
            self._lam_x = np.zeros(prob.nb)
            return None, it
        self._lam_x = lam_x
        return NlpResult(w=np.asarray(prob.w_of(y, p)).ravel(), lam_g=lam_g, objective=float(fval[0]), success=True,
                         status="Solve_Succeeded", iterations=it, solve_time_s=time.perf_counter() - start), it

    def _first_active_set(self, y: np.ndarray, lam_g: np.ndarray, lam_x: np.ndarray):
        """Active-set guess from the warm start alone: nonzero multipliers, bounds reached."""
        prob = self.problem
        # (an interior-point warm start has tiny multipliers on inactive rows: threshold them)
        thr = 1e-6 * max(1.0, float(np.max(np.abs(lam_g), initial=0.0)))
        g = np.where(lam_g > thr, prob.ubg, np.where(lam_g < -thr, prob.lbg, 0.0))
        g = np.where(np.isfinite(g), g, 0.0)
        return self._active(y, g, np.where(np.abs(lam_g) > thr, lam_g, 0.0), lam_x)

    def _active(self, y: np.ndarray, g: np.ndarray, lam_g: np.ndarray, lam_x: np.ndarray):
        """The active set the primal-dual rule predicts at a point: ``(a_g, t_g, a_x, t_x)``."""
        prob, c = self.problem, ACTIVE_SET_WEIGHT
        up = lam_g + c * (g - prob.ubg) > 0
        lo = lam_g + c * (g - prob.lbg) < 0
        a_g = (prob.eq | up | lo).astype(float)
        t_g = np.where(prob.eq, prob.lbg, np.where(up, prob.ubg, np.where(lo, prob.lbg, 0.0)))
        yb = y[prob.ib]
        upx = lam_x + c * (yb - prob.uby) > 0
        lox = lam_x + c * (yb - prob.lby) < 0
        a_x = (upx | lox).astype(float)
        t_x = np.where(upx, prob.uby, np.where(lox, prob.lby, 0.0))
        return a_g, t_g, a_x, t_x

    def _converged(self, y, g, stat, lam_g, lam_x) -> bool:
        """KKT within tol: stationarity, feasibility, multiplier signs, complementarity."""
        prob, tol = self.problem, self._tol
        # Scaled like IPOPT's dual infeasibility: s_d = max(1, mean |lambda| / 100).
        s_d = max(1.0, float(np.mean(np.abs(lam_g))) / 100.0) if lam_g.size else 1.0
        if np.max(np.abs(stat), initial=0.0) > tol * s_d:
            return False
        viol = np.maximum(np.maximum(prob.lbg - g, g - prob.ubg), 0.0)
        if np.max(viol, initial=0.0) > tol:
            return False
        yb = y[prob.ib]
        if np.max(np.maximum(np.maximum(prob.lby - yb, yb - prob.uby), 0.0), initial=0.0) > tol:
            return False
        ineq = ~prob.eq
        # Sign: lam >= 0 only at an (active) upper bound, <= 0 only at a lower bound.
        slack_up = np.where(np.isfinite(prob.ubg), prob.ubg - g, np.inf)
        slack_lo = np.where(np.isfinite(prob.lbg), g - prob.lbg, np.inf)
        bad_g = ineq & (((lam_g > tol) & (slack_up > tol)) | ((lam_g < -tol) & (slack_lo > tol)))
        sx_up = prob.uby - yb
        sx_lo = yb - prob.lby
        bad_x = ((lam_x > tol) & (sx_up > tol)) | ((lam_x < -tol) & (sx_lo > tol))
        return not (np.any(bad_g) or np.any(bad_x))


def _newton_qr(prob: ReducedProblem, linsol: str) -> ca.Function:
    """One Newton step on the full KKT system, and the residuals at the new point.

    Input ``[y, lam_g, lam_x, p, a_g, t_g, a_x, t_x]`` (``a``: 1 where a row or
    bound is enforced as an equality at target ``t``); output ``[y, lam_g,
    lam_x, g, stationarity, f]`` at the new point.
    """
    ny, ng, nb, y, lam_g, p = prob.ny, prob.ng, prob.nb, prob.y, prob.lam_g, prob.p
    H, J, g, f, grad_f = prob.H, prob.J, prob.g, prob.f, prob.grad_f
    lam_x = ca.SX.sym("lam_x", nb)
    a_g, t_g = ca.SX.sym("a_g", ng), ca.SX.sym("t_g", ng)
    a_x, t_x = ca.SX.sym("a_x", nb), ca.SX.sym("t_x", nb)
    E = ca.DM(ca.Sparsity.triplet(nb, ny, list(range(nb)), [int(i) for i in prob.ib]), 1.0)  # y -> bounded entries
    Ag, Ax = ca.diag(a_g), ca.diag(a_x)
    K = ca.blockcat([
        [H, J.T @ Ag, E.T @ Ax],
        [Ag @ J, -ca.diag(1 - a_g), ca.SX(ng, nb)],
        [Ax @ E, ca.SX(nb, ng), -ca.diag(1 - a_x)],
    ])
    rhs = ca.vertcat(-grad_f, a_g * (t_g - g), a_x * (t_x - E @ y))
    order = _interleave(prob)
    kkt = ca.Function("kkt", [y, lam_g, lam_x, p, a_g, t_g, a_x, t_x], [K[order, order], rhs[order]])
    ys, lgs, lxs = ca.SX.sym("ys", ny), ca.SX.sym("lgs", ng), ca.SX.sym("lxs", nb)
    stat = ca.substitute(grad_f + J.T @ lam_g, ca.vertcat(y, lam_g), ca.vertcat(ys, lgs)) + E.T @ lxs
    resid = ca.Function("resid", [ys, lgs, lxs, p], [ca.substitute(g, y, ys), stat, ca.substitute(f, y, ys)])
    IN = ca.MX.sym("in", ny + ng + nb + prob.n_p + 2 * ng + 2 * nb)
    Y, LG, LX, Pm, AG, TG, AX, TX = ca.vertsplit(IN, np.cumsum([0, ny, ng, nb, prob.n_p, ng, ng, nb, nb]).tolist())
    Km, rm = kkt(Y, LG, LX, Pm, AG, TG, AX, TX)
    sol = ca.solve(Km, rm, linsol)[np.argsort(order).tolist()]
    y1m, lg1m, lx1m = sol[:ny], sol[ny:ny + ng], sol[ny + ng:]
    y1m = Y + y1m
    g1m, s1m, f1m = resid(y1m, lg1m, lx1m, Pm)
    return ca.Function("newton_qr", [IN], [ca.densify(ca.vertcat(y1m, lg1m, lx1m, g1m, s1m, f1m))])


def _interleave(prob: ReducedProblem) -> list[int]:
    """Order of the KKT unknowns [dy, lam_g, lam_x] that groups them by knot (keeps K banded)."""
    knot_y = np.repeat(np.arange(prob.N), prob.nu + prob.nx)
    g_knot = row_knots(prob.J, prob.N, prob.nu, prob.nx)
    key = np.concatenate([knot_y * 10 + 0, g_knot * 10 + 5, knot_y[prob.ib] * 10 + 1])
    return np.argsort(key, kind="stable").tolist()
