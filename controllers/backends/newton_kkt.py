"""A fast exact backend: active-set (semismooth) Newton on the KKT system, code-generated.

Why it is fast and exact
------------------------
Between negotiation rounds the local problem changes only in its *linear*
cost terms (the duals) and its warm start, so the previous primal-dual point
is almost the new one and the active set almost never changes. This backend
runs Newton's method on the full KKT conditions of the NLP (exact Lagrangian
Hessian, so quadratic convergence to the same local optimum as IPOPT), with the
active set of the inequalities predicted by the primal-dual active-set rule
``active <=> lambda + c * (g - bound) > 0`` and re-predicted every iteration
(a semismooth Newton method for the complementarity conditions). It stops when
the KKT residuals are at the tolerance *and* the active set is consistent
(active: right-signed multiplier; inactive: feasible), so the returned point
satisfies the same KKT conditions IPOPT's does (stopping test: max of the
scaled stationarity, infeasibility and complementarity <= ``tol`` = 1e-9).

One Newton iteration is a single call (ctypes, preallocated buffers) of a
CasADi function code-generated to C and compiled with gcc (cached on disk by
content hash under ``$TMPDIR/dock_cosim_codegen``), built from stage functions
looped over the horizon as acados builds its solvers: exact Hessian and
Jacobian, a Riccati sweep over the horizon that eliminates, stage by stage,
the inputs fixed at a bound and the active state constraints of the next knot
(a state constraint on x_{k+1} is a mixed constraint on (x_k, u_k) through the
dynamics: a 3x3 Schur complement), the update, the KKT error and the next
active-set prediction at the new point. The sweeps are ``mapaccum`` loops over
one stage function, which keeps the generated code small. Problems without
this stage structure use the full KKT system with CasADi's sparse QR instead.

Exact reduction: the consensus sequence Theta enters only
``P (eta - Theta)^2 + c_theta Theta`` and is unconstrained, so its stationarity
is solved in closed form, ``Theta = eta - c_theta / (2 P)``; the reduced
problem has the same multipliers for the remaining constraints.

Real-time iteration (``newton_rti``): in the negotiation
rounds before the last of a control step the problem of round r + 1 differs
from round r's only by the dual step, so one Newton step from round r's
primal-dual point lands next to the new optimum (median KKT error after it:
1e-11 on ``paper_table1``, 5e-8 on ``docking`` over 20 s; returned in
``NlpResult.kkt_error``). Those rounds take that
one step, as acados' ``SQP_RTI`` does once per sampling instant; the last round
of every step, any cold start and any step that leaves the KKT error above
``rti_max_error`` iterate to ``tol``, so the input applied to the vehicle is the
converged optimum for the final duals.

Sensitivity steps (``newton_sens``, ``sensitivity=True``, what ``fast`` picks): after a Newton
solve of a control step, the next intermediate rounds solve that Newton
system again with the change of the gradient as the right-hand side (the
duals enter the cost linearly, so that change is exact): the tangential
predictor of parametric NLP, two looped sweeps over the factors the Newton
step wrote (a few microseconds, against tens for a Newton step). The active
set and the linearization are kept; a move longer than
``sensitivity_max_step`` goes back to a Newton step, and the last round of
every step iterates Newton to ``tol`` from there, so the applied input is
exact. Its error is second order in the dual step (tested).

Globalization, for solves far from the solution (a large dual jump, thrust
saturated on many knots):

* convexification: where the Lagrangian Hessian is indefinite (large dynamics
  multipliers times the model's curvature) a stage's reduced input Hessian
  is shifted to positive definite by Gershgorin's bound, as acados'
  ``GERSHGORIN_LEVENBERG_MARQUARDT`` does (:func:`_convexified`); where it is
  positive definite, as near any minimum, the step stays the exact Newton step;
* a non-monotone line search on the KKT error (Grippo, Lampariello and
  Lucidi's rule, as in semismooth Newton codes): a full step whose error is
  not below the largest of the last ``LINE_SEARCH_MEMORY`` iterates' is
  halved until the error falls (Armijo), by a compiled residual function (a
  few microseconds a trial).

On ``cosim bench``'s scaling line with eight vehicles run for 3 s, the solves
handed to IPOPT were 149 of 7 200 with neither (and 20 iterations), 83 with
the line search alone, 26 with the convexification alone and none with both
(40 iterations each); with sixteen vehicles, 371 of 14 400 with neither and 63
with both. On ``docking``'s v1 with a dual jump of sigma 60, the line search
lets 33 of 40 random cases converge on the Newton path against 24. On
``paper_table1`` neither acts (no stage indefinite, no full step refused); on
``docking`` the line search backtracks 310 times in 20 s and the closed loop
ends within 3e-12 m of the one without it.

Safety net: if the Newton iteration does not reach the tolerance within
``max_iter`` iterations (or produces non-finite numbers) the solve is handed to
IPOPT from the same warm start and counted in ``fallbacks``.
"""

from __future__ import annotations

import math
import time
from collections import deque
from dataclasses import dataclass
from functools import reduce

import casadi as ca
import numpy as np

from controllers.backends.base import NlpResult
from controllers.codegen import CFunction, Codegen, VmFunction, compile_function, wait_compiled
from controllers.ocp import Nlp
from controllers.errors import ControllerConfigError

class NewtonKktSolver:
    """Code-generated active-set Newton-KKT backend (see the module docstring).

    Parameters
    ----------
    nlp : Nlp
        A local problem of :func:`controllers.ocp.local_problem` (blocks U, X, Theta).
    tol : float
        Tolerance on the stationarity, feasibility and complementarity residuals.
    max_iter : int
        Newton iterations before falling back to IPOPT (40: a backtracked solve converges
        in more steps; on the scaling line of eight vehicles over 1.5 s, 87 solves went to
        IPOPT with 20 and 54 with 40, before the convexification).
    linsol : str
        CasADi linear solver for the KKT system of the general path (``"qr"`` or ``"ldl"``).
    compile : bool
        Generate C and compile it (else CasADi's virtual machine evaluates the step: slow, no gcc).
    rti : bool
        Real-time iteration for intermediate solves (``solve(..., intermediate=True)``,
        the negotiation rounds before the last): one Newton step from the
        previous solution, returned with its KKT error, like acados'
        ``SQP_RTI``. Final solves, cold starts and a step that leaves the KKT
        error above ``rti_max_error`` iterate to ``tol`` as usual.
    rti_max_error : float
        KKT error above which an intermediate step keeps iterating.
    sensitivity : bool
        With ``rti``: an intermediate solve after an intermediate Newton solve
        of the same control step (same x0, our own warm start) takes the parametric
        sensitivity step of that Newton solve's factorization instead (the
        tangential predictor: the duals moved, the linearization and the active
        set are kept; see :func:`_sensitivity_step`). Its KKT error is not
        measured (``kkt_error`` None); the final solve iterates to ``tol``.
    sensitivity_max_step : float
        Largest move (max-norm over the decision variables) a sensitivity step
        may make; a longer one leaves the linearization and is replaced by a
        Newton step. 0.02: on ``docking`` over a lossy acoustic link (20 %
        loss) this kept the closed loop within 4.5 um of ``newton_kkt`` over 3 s
        (0.1: 0.5 mm; no limit: 1.1 mm), while 4-5 % of the ideal-link rounds
        took the Newton step.
    line_search : bool
        The non-monotone line search on the KKT error (Riccati path; see the module docstring).
    riccati : bool
        Take the Riccati path when the problem has its stage structure (the
        local problems do). False: always the full KKT system with sparse QR
        (the path of other problems; slower, and without ``rti``/``sensitivity``).
    codegen : Codegen
        Cache directory and gcc flags of the generated code.
    """

    #: Step lengths the line search tries, 1/2 down to 1/2**LINE_SEARCH_TRIALS (12: with 6, none of the
    #: nine docking cases it rescues converged).
    LINE_SEARCH_TRIALS = 12
    #: Accepted iterates whose largest KKT error a full step must stay below (Grippo-Lampariello-Lucidi).
    LINE_SEARCH_MEMORY = 4

    @staticmethod
    def handles(nlp: Nlp) -> bool:
        """Whether ``nlp`` is an agent's local problem (blocks U, X, Theta)."""
        return {"U", "X", "Theta"} <= nlp.layout.keys()

    def __init__(self, nlp: Nlp, tol: float = 1e-9, max_iter: int = 40, linsol: str = "qr", compile: bool = True,
                 rti: bool = False, rti_max_error: float = 1e-3, sensitivity: bool = False,
                 sensitivity_max_step: float = 0.02, riccati: bool = True, line_search: bool = True,
                 codegen: Codegen = Codegen()) -> None:
        self.nlp = nlp
        self.line_search = line_search
        self.sensitivity = sensitivity
        self.sensitivity_max_step = sensitivity_max_step
        self.tol = tol
        self.max_iter = max_iter
        self.rti = rti
        self.rti_max_error = rti_max_error
        self.fallbacks = 0
        self._nw = int(nlp.w.shape[0])
        self._last_lam_g = None
        self._last_masks = None
        self._c = 1.0  # weight of the primal-dual active-set rule lambda + c * (g - bound)
        self._fallback = None
        lay = nlp.layout
        if not self.handles(nlp):
            raise ControllerConfigError(
                "controller.backend: newton_kkt (fast) solves the distributed local problem (25) only; "
                "use backend ipopt with controller.mode centralized"
            )
        su, (N, nu) = lay["U"]
        sx, (_, nx) = lay["X"]
        st, _ = lay["Theta"]
        th = np.arange(nlp.w.shape[0])[st]
        if np.any(np.isfinite(nlp.lbw[th])) or np.any(np.isfinite(nlp.ubw[th])):
            raise ValueError("newton_kkt: Theta must be unbounded")
        self.N = N
        # Reduced variables y, stage-wise: u_0, x_1, u_1, x_2, ... (indices into w).
        iu = np.arange(nlp.w.shape[0])[su].reshape(N, nu)
        ix = np.arange(nlp.w.shape[0])[sx].reshape(N, nx)
        self.ymap = np.concatenate([np.concatenate([iu[k], ix[k]]) for k in range(N)])
        self.ny = ny = self.ymap.size
        ng = nlp.g.shape[0]
        self.ng = ng
        y = ca.SX.sym("y", ny)
        p = nlp.p
        # Theta in closed form from its own stationarity.
        P = np.asarray(_pose_weight(nlp), dtype=float)
        sct, _ = nlp.param_layout["c_theta"]
        c_theta = ca.reshape(p[sct], 3, N)  # columns = knots (blocks are row-major)
        eta = ca.reshape(ca.vertcat(*[y[self.ymap.tolist().index(i)] for i in ix[:, :3].ravel()]), 3, N)
        theta = eta - c_theta / (2 * ca.DM(P))
        w = ca.SX.zeros(nlp.w.shape[0])
        for j, i in enumerate(self.ymap):
            w[int(i)] = y[j]
        for j, i in enumerate(th):
            w[int(i)] = ca.vec(theta)[j]
        self._w_of = ca.Function("w_of", [y, p], [w])
        f = ca.substitute(nlp.f, nlp.w, w)
        g = ca.substitute(nlp.g, nlp.w, w)
        # Bounded reduced variables.
        lby, uby = nlp.lbw[self.ymap], nlp.ubw[self.ymap]
        self.ib = np.flatnonzero(np.isfinite(lby) | np.isfinite(uby))
        self.lby, self.uby = lby[self.ib], uby[self.ib]
        nb = self.ib.size
        self.nb = nb
        self.lbg, self.ubg = nlp.lbg.copy(), nlp.ubg.copy()
        self.eq = self.lbg == self.ubg
        lam_g = ca.SX.sym("lam_g", ng)
        lam_x = ca.SX.sym("lam_x", nb)
        a_g = ca.SX.sym("a_g", ng)  # 1: row enforced as equality at target t_g
        t_g = ca.SX.sym("t_g", ng)
        a_x = ca.SX.sym("a_x", nb)
        t_x = ca.SX.sym("t_x", nb)
        E = ca.DM(ca.Sparsity.triplet(nb, ny, list(range(nb)), [int(i) for i in self.ib]), 1.0)
        J = ca.jacobian(g, y)
        lag = f + ca.dot(lam_g, g)
        H = ca.hessian(lag, y)[0]
        grad_f = ca.gradient(f, y)
        self._np = p.shape[0]
        nuN = N * nu
        # Input positions in y, and which inputs are bounded (the fast path needs all bounds on U).
        iu_y = [list(range((nu + nx) * k, (nu + nx) * k + nu)) for k in range(N)]
        ix_y = [list(range((nu + nx) * k + nu, (nu + nx) * (k + 1))) for k in range(N)]
        u_pos = np.concatenate(iu_y)
        self._fast = riccati and bool(np.all(np.isin(self.ib, u_pos))) and _block_structured(H, J, N, nu, nx, ng)
        self._ib_u = np.searchsorted(u_pos, self.ib) if self._fast else None
        self.nd = nd = nx * N  # dynamics rows come first (ocp._shooting)
        self.obj = ~self.eq
        self.obj[:nd] = False
        tag = f"newton_kkt_{ny}_{ng}_{nb}"
        if self._fast:
            m_u, t_u = ca.SX.sym("m_u", nuN), ca.SX.sym("t_u", nuN)
            # Object rows by knot: row j constrains x_{k+1} (its Jacobian touches only that state).
            obj_idx = np.flatnonzero(self.obj)
            knot = _row_knots(J, N, nu, nx)
            obj_rows = [[int(j) for j in obj_idx if knot[j] == k] for k in range(N)]
            ocp = _StageStructure(N=N, nx=nx, nu=nu, ny=ny, ng=ng, nd=nd, u_pos=u_pos, obj_rows=obj_rows, iu_y=iu_y,
                                  ix_y=ix_y, y=y, lam_g=lam_g, p=p, H=H, J=J, g=g, grad_f=grad_f, f=f)
            # With sensitivity steps, also the Newton step that writes its factors for them (used in the
            # intermediate rounds; the last round's needs none, and writing them costs a quarter of a step).
            fast_fun, factor_fun, sens_fun, resid_fun = _looped_step(ocp, m_u, t_u, a_g, t_g, self._kkt_terms, self._w_of,
                                                          sensitivity)
            n_in, n_out = fast_fun.size1_in(0), fast_fun.size1_out(0)
            self._nuN = nuN
            nw = self._nw
            o = np.cumsum([0, ny, ng, nuN, ng, 1, 1, 1, 2 * nuN + 2 * ng, nw])
            self._o_y, self._o_lg, self._o_lu, self._o_g, self._o_f, self._o_err, self._o_sum, self._o_next, self._o_w = (
                slice(o[i], o[i + 1]) for i in range(9))
            self._x0_slice = nlp.param_layout["x0"][0]
            self._i_masks = slice(ny + ng + self._np, None)
            self._i_lg, self._i_p = slice(ny, ny + ng), slice(ny + ng, ny + ng + self._np)
            lbu, ubu = nlp.lbw[self.ymap][u_pos], nlp.ubw[self.ymap][u_pos]
            self._lbu, self._ubu = lbu, ubu
            self._u_pos = u_pos

            def make(fun, suffix: str, name: str, n_i: int, n_o: int, **buffers):
                if compile:
                    return CFunction(compile_function(fun, tag + suffix, codegen), name, n_i, n_o, **buffers)
                return VmFunction(fun, n_i, **buffers)

            self._fast_fn = make(fast_fun, "_loop", "newton_riccati", n_in, n_out)
            # (only compiled where the line search is on: one more library per problem shape)
            self._resid_fn = (make(resid_fun, "_resid", "newton_residual", resid_fun.size1_in(0), resid_fun.size1_out(0))
                              if line_search else None)
            n_state = ny + ng + nuN
            #: (y, lam_g, lam_u) of the new point, first in the output; (y, lam_g), first in input and output.
            self._o_state, self._y_lg = slice(0, n_state), slice(0, ny + ng)
            self._factor_fn = self._sens_fn = None
            if sens_fun is not None:
                # The step that also writes its factors (same input buffer), into one buffer whose
                # tail is the sensitivity step's input (then p, the previous p, y, lam_g, lam_u).
                n_full = factor_fun.size1_out(0)
                n_factor = n_full - n_out
                shared = np.zeros(n_full + sens_fun.size1_in(0) - n_factor)
                self._factor_fn = make(factor_fun, "_factors", "newton_riccati", n_in, n_full,
                                       inp=self._fast_fn.inp, out=shared[:n_full])
                q = np.cumsum([0, n_factor, self._np, self._np, n_state])
                self._s_p, self._s_p_prev, self._s_state = (slice(q[i], q[i + 1]) for i in range(1, 4))
                # Out: p, the moved state (p_prev and state of the next call: one copy), f, a checksum,
                # the move's max, w.
                self._s_carry, self._s_o_carry = slice(q[2], q[4]), slice(0, self._np + n_state)
                self._s_o_lg = slice(self._np + ny, self._np + ny + ng)  # lam_g of the moved state
                self._s_o_f, self._s_o_sum, self._s_o_step = (self._np + n_state + i for i in range(3))
                self._s_o_w = slice(self._np + n_state + 3, None)
                self._sens_fn = make(sens_fun, "_sens", "newton_sensitivity", sens_fun.size1_in(0),
                                     sens_fun.size1_out(0), inp=shared[n_out:])
            #: x0 of the factorization in the shared buffer (bytes; None: none valid), see _solve_fast.
            self._factor_x0 = None
        # General path: the full KKT system (all inequalities), sparse QR.
        Ag, Ax = ca.diag(a_g), ca.diag(a_x)
        K = ca.blockcat([
            [H, J.T @ Ag, E.T @ Ax],
            [Ag @ J, -ca.diag(1 - a_g), ca.SX(ng, nb)],
            [Ax @ E, ca.SX(nb, ng), -ca.diag(1 - a_x)],
        ])
        rhs = ca.vertcat(-grad_f, a_g * (t_g - g), a_x * (t_x - E @ y))
        order = _interleave(N, ny, nb, self.ib, J)
        kkt = ca.Function("kkt", [y, lam_g, lam_x, p, a_g, t_g, a_x, t_x], [K[order, order], rhs[order]])
        ys, lgs, lxs = ca.SX.sym("ys", ny), ca.SX.sym("lgs", ng), ca.SX.sym("lxs", nb)
        stat = ca.substitute(grad_f + J.T @ lam_g, ca.vertcat(y, lam_g), ca.vertcat(ys, lgs)) + E.T @ lxs
        resid = ca.Function("resid", [ys, lgs, lxs, p], [ca.substitute(g, y, ys), stat, ca.substitute(f, y, ys)])
        nin = ny + ng + nb + self._np + 2 * ng + 2 * nb
        IN = ca.MX.sym("in", nin)
        parts = ca.vertsplit(IN, np.cumsum([0, ny, ng, nb, self._np, ng, ng, nb, nb]).tolist())
        Y, LG, LX, Pm, AG, TG, AX, TX = parts
        Km, rm = kkt(Y, LG, LX, Pm, AG, TG, AX, TX)
        sol = ca.solve(Km, rm, linsol)[np.argsort(order).tolist()]
        y1m, lg1m, lx1m = sol[:ny], sol[ny:ny + ng], sol[ny + ng:]
        y1m = Y + y1m
        g1m, s1m, f1m = resid(y1m, lg1m, lx1m, Pm)
        gen = ca.Function("newton_qr", [IN], [ca.densify(ca.vertcat(y1m, lg1m, lx1m, g1m, s1m, f1m))])
        self._gen_fn = gen if (self._fast or not compile) else ca.external("newton_qr", str(wait_compiled(*compile_function(gen, tag + "_qr", codegen))))
        self._lam_x = np.zeros(nb)
        self._c = 1.0
        self.stats = {"fast_iters": 0, "general_iters": 0, "sensitivity_steps": 0, "line_search_trials": 0}

    def _kkt_terms(self, yu, lam_g, lam_u, g, u_pos):
        """Per row of g and per input: infeasibility + complementarity error and the next active-set masks.

        Returns ``(row_err, a_next, t_next, in_err, m_next, tu_next)``, lists of
        scalars: a row is predicted active (``a_next`` 1, target ``t_next``) by
        the primal-dual rule ``lambda + c (g - bound)`` beyond the bound; an input
        is free (``m_next`` 1) unless the rule fixes it at ``tu_next``.
        """
        c = self._c
        lbu, ubu = self.nlp.lbw[self.ymap][u_pos], self.nlp.ubw[self.ymap][u_pos]
        row_err, a_next, t_next = [], [], []
        for j in range(self.ng):
            lb, ub, gj, lj = self.lbg[j], self.ubg[j], g[j], lam_g[j]
            if self.eq[j]:
                row_err.append(ca.fabs(gj - lb))
                a_next.append(ca.SX(1.0))
                t_next.append(ca.SX(lb))
                continue
            up = lj + c * (gj - ub) > 0 if np.isfinite(ub) else ca.SX(0)
            lo = lj + c * (gj - lb) < 0 if np.isfinite(lb) else ca.SX(0)
            a_next.append(ca.logic_or(up, lo))
            t_next.append(ca.if_else(up, ub if np.isfinite(ub) else 0.0, lb if np.isfinite(lb) else 0.0))
            row_err.append(_fmax_all(_side_errors(gj, lj, lb, ub)))
        in_err, m_next, tu_next = [], [], []
        for i in range(yu.shape[0]):
            lb, ub, ui, li = lbu[i], ubu[i], yu[i], lam_u[i]
            up = li + c * (ui - ub) > 0 if np.isfinite(ub) else ca.SX(0)
            lo = li + c * (ui - lb) < 0 if np.isfinite(lb) else ca.SX(0)
            m_next.append(1 - ca.logic_or(up, lo))
            tu_next.append(ca.if_else(up, ub if np.isfinite(ub) else 0.0, lb if np.isfinite(lb) else 0.0))
            in_err.append(_fmax_all(_side_errors(ui, li, lb, ub)))
        return row_err, a_next, t_next, in_err, m_next, tu_next

    # -- active set ------------------------------------------------------------

    def _active(self, y: np.ndarray, g: np.ndarray, lam_g: np.ndarray, lam_x: np.ndarray):
        c = self._c
        up = lam_g + c * (g - self.ubg) > 0
        lo = lam_g + c * (g - self.lbg) < 0
        a_g = (self.eq | up | lo).astype(float)
        t_g = np.where(self.eq, self.lbg, np.where(up, self.ubg, np.where(lo, self.lbg, 0.0)))
        yb = y[self.ib]
        upx = lam_x + c * (yb - self.uby) > 0
        lox = lam_x + c * (yb - self.lby) < 0
        a_x = (upx | lox).astype(float)
        t_x = np.where(upx, self.uby, np.where(lox, self.lby, 0.0))
        return a_g, t_g, a_x, t_x

    def _converged(self, y, g, stat, lam_g, lam_x, a_g, a_x) -> bool:
        """KKT within tol: stationarity, feasibility, multiplier signs, complementarity."""
        tol = self.tol
        # Scaled like IPOPT's dual infeasibility: s_d = max(1, mean |lambda| / 100).
        s_d = max(1.0, float(np.mean(np.abs(lam_g))) / 100.0) if lam_g.size else 1.0
        if np.max(np.abs(stat), initial=0.0) > tol * s_d:
            return False
        viol = np.maximum(np.maximum(self.lbg - g, g - self.ubg), 0.0)
        if np.max(viol, initial=0.0) > tol:
            return False
        yb = y[self.ib]
        if np.max(np.maximum(np.maximum(self.lby - yb, yb - self.uby), 0.0), initial=0.0) > tol:
            return False
        ineq = ~self.eq
        # Sign: lam >= 0 only at an (active) upper bound, <= 0 only at a lower bound.
        slack_up = np.where(np.isfinite(self.ubg), self.ubg - g, np.inf)
        slack_lo = np.where(np.isfinite(self.lbg), g - self.lbg, np.inf)
        bad_g = ineq & (((lam_g > tol) & (slack_up > tol)) | ((lam_g < -tol) & (slack_lo > tol)))
        sx_up = self.uby - yb
        sx_lo = yb - self.lby
        bad_x = ((lam_x > tol) & (sx_up > tol)) | ((lam_x < -tol) & (sx_lo > tol))
        return not (np.any(bad_g) or np.any(bad_x))

    # -- NlpSolver -------------------------------------------------------------

    def ready(self) -> None:
        """Wait for the background compilation and load the library (else done at the first solve)."""
        for fn in (getattr(self, "_fast_fn", None), getattr(self, "_factor_fn", None), getattr(self, "_sens_fn", None),
                   getattr(self, "_resid_fn", None)):
            if fn is not None:
                fn.ready()

    def solve(self, p: np.ndarray, w0: np.ndarray, lam_g0: np.ndarray | None = None,
              intermediate: bool = False) -> NlpResult:
        start = time.perf_counter()
        p = np.asarray(p, dtype=float)
        if self._fast:
            return self._solve_fast(lam_g0, p, w0, start, intermediate and self.rti)
        ny, ng, nb = self.ny, self.ng, self.nb
        y = np.asarray(w0, dtype=float)[self.ymap]
        if lam_g0 is None:
            lam_g = np.zeros(ng)
            lam_x = np.zeros(nb)
        else:
            lam_g = np.asarray(lam_g0, dtype=float).copy()
            lam_x = self._lam_x.copy()
        # First active-set guess from the warm start alone: nonzero multipliers, bounds reached.
        # (an interior-point warm start has tiny multipliers on inactive rows: threshold them)
        thr = 1e-6 * max(1.0, float(np.max(np.abs(lam_g), initial=0.0)))
        g = np.where(lam_g > thr, self.ubg, np.where(lam_g < -thr, self.lbg, 0.0))
        g = np.where(np.isfinite(g), g, 0.0)
        a_g, t_g, a_x, t_x = self._active(y, g, np.where(np.abs(lam_g) > thr, lam_g, 0.0), lam_x)
        ok = False
        it = 0
        o = np.cumsum([0, ny, ng, nb, ng, ny, 1])
        for it in range(1, self.max_iter + 1):
            self.stats["general_iters"] += 1
            try:
                out = np.asarray(self._gen_fn(np.concatenate([y, lam_g, lam_x, p, a_g, t_g, a_x, t_x]))).ravel()
            except RuntimeError:  # e.g. a singular KKT system (an active set without LICQ): IPOPT, as on the fast path
                break
            y, lam_g, lam_x, g, stat, fval = (out[o[i]:o[i + 1]].copy() for i in range(6))
            if not (np.all(np.isfinite(y)) and np.all(np.isfinite(lam_g))):
                break
            if self._converged(y, g, stat, lam_g, lam_x, a_g, a_x):
                ok = True
                break
            a_g, t_g, a_x, t_x = self._active(y, g, lam_g, lam_x)
        if ok:
            self._lam_x = lam_x
            return NlpResult(w=np.asarray(self._w_of(y, p)).ravel(), lam_g=lam_g, objective=float(fval[0]), success=True,
                             status="Solve_Succeeded", iterations=it, solve_time_s=time.perf_counter() - start)
        return self._ipopt(p, w0, lam_g0, start, it)

    def _solve_fast(self, lam_g0, p, w0, start, one_step: bool = False) -> NlpResult:
        """The Riccati path: one C call per Newton iteration, masks and KKT error computed in C.

        ``one_step``: real-time iteration (see ``rti``), when warm-started from our own solution.
        """
        own = lam_g0 is not None and lam_g0 is self._last_lam_g
        # (x0 compared as bytes: the same control step, exactly; a sub-microsecond test)
        if one_step and own and self.sensitivity and p[self._x0_slice].tobytes() == self._factor_x0:
            result = self._sensitivity_step(p, start)
            if result is not None:
                return result
        # (the factors only where a sensitivity step may follow: an intermediate round)
        fn = self._factor_fn if (one_step and self._factor_fn is not None) else self._fast_fn
        inp, out = fn.inp, fn.out
        ny, ng = self.ny, self.ng
        y = inp[:ny]
        np.asarray(w0, dtype=float).take(self.ymap, out=y)
        inp[self._i_p] = p
        if own:
            # Warm start from our own last solution: its multipliers and the active set
            # predicted at it (by the C function) are the best first guess.
            inp[self._i_lg] = lam_g0
            inp[self._i_masks] = self._last_masks
        else:
            self._initial_masks(y, lam_g0, inp)
        # (a cold start is never left inexact: it may be far from any optimum)
        accept = self.rti_max_error if (one_step and own) else self.tol
        tol = self.tol
        y_lg = self._y_lg
        ok = False
        it = 0
        err = float("nan")
        i_err, i_sum = self._o_err.start, self._o_sum.start
        # The current iterate's KKT error and (y, lam_g, lam_u), for the line search (the warm start's
        # error is not computed: its step is taken in full).
        cur_err, cur = math.inf, None
        recent = deque(maxlen=self.LINE_SEARCH_MEMORY)  # the non-monotone line search's reference errors
        for it in range(1, self.max_iter + 1):
            try:
                fn()
            except RuntimeError:  # a failed evaluation is handed to IPOPT like a non-convergence
                break
            err = out[i_err]
            if err <= accept:
                # (C fmax ignores NaN: check the iterate itself before accepting; a sum carries any
                # NaN or inf, and overflowing to inf only sends a finite iterate to the fallback)
                ok = math.isfinite(out[i_sum])
                break
            if not np.isfinite(err):
                break
            accept = tol  # a real-time step that was not good enough converges fully
            if self.line_search:
                if recent and err >= max(recent):
                    moved = self._backtrack(p, cur, cur_err, inp, out)
                    if moved is not None:
                        cur_err, cur = moved
                        recent.append(cur_err)
                        continue
                cur_err, cur = err, out[self._o_state].copy()
                recent.append(cur_err)
            inp[y_lg] = out[y_lg]
            inp[self._i_masks] = out[self._o_next]
        self.stats["fast_iters"] += it
        if ok:
            self._last_masks = out[self._o_next].copy()
            self._last_lam_g = lam_g = out[self._o_lg].copy()
            if fn is self._factor_fn:  # the factorization of this step seeds the next rounds' sensitivity steps
                s_in = self._sens_fn.inp
                s_in[self._s_state] = out[self._o_state]
                s_in[self._s_p_prev] = p
                self._factor_x0 = p[self._x0_slice].tobytes()
            else:  # a solve without factors moved on from the last factorization: it no longer applies
                self._factor_x0 = None
            status = "Solve_Succeeded" if err <= tol else "Real_Time_Iteration"
            return NlpResult(out[self._o_w].copy(), lam_g, float(out[self._o_f.start]), True, status, it,
                             time.perf_counter() - start, float(err))
        self._last_lam_g = None
        self._factor_x0 = None
        return self._ipopt(p, w0, lam_g0, start, it)

    def _backtrack(self, p, cur, cur_err, inp, out):
        """A shorter step along the Newton direction that lowers the KKT error; ``(err, point)`` or None.

        The direction from ``cur`` to the full step's point in ``out`` is the
        semismooth Newton direction of the KKT residual with the active set
        predicted at ``cur``, so the residual falls along it to first order;
        a full step that does not lower the error has overshot (far from the
        solution the active-set rule jumps between sets). Halving from 1/2,
        the first step with a sufficient decrease (Armijo, on the KKT error)
        becomes the next iterate, with the active set predicted there; if none
        does, the caller takes the full step (giving up instead sent 7 solves
        of a 20 s ``docking`` run to IPOPT, against none).
        """
        r = self._resid_fn
        r_in = r.inp
        n = cur.size
        r_in[n:] = p
        direction = out[self._o_state] - cur
        trial = r_in[:n]
        alpha = 0.5
        for _ in range(self.LINE_SEARCH_TRIALS):
            np.multiply(direction, alpha, out=trial)
            trial += cur
            res = r()
            self.stats["line_search_trials"] += 1
            if res[0] <= (1.0 - 1e-4 * alpha) * cur_err and math.isfinite(res[1]):
                inp[self._y_lg] = trial[self._y_lg]
                inp[self._i_masks] = res[2:]
                return float(res[0]), trial.copy()
            alpha *= 0.5
        return None

    def _sensitivity_step(self, p, start) -> NlpResult | None:
        """The tangential predictor from the last Newton solve (see ``sensitivity``); None if it failed."""
        fn = self._sens_fn
        s_in = fn.inp
        s_in[self._s_p] = p
        try:
            out = fn()
        except RuntimeError:
            return None
        if not math.isfinite(out[self._s_o_sum]) or out[self._s_o_step] > self.sensitivity_max_step:
            return None  # (a long move leaves the linearization: a Newton step instead)
        s_in[self._s_carry] = out[self._s_o_carry]  # the next round moves on from here, from this p
        self.stats["sensitivity_steps"] += 1
        self._last_lam_g = lam_g = out[self._s_o_lg].copy()
        # (positional: a keyword call costs as much as the rest of this line; fields in NlpResult's order)
        return NlpResult(out[self._s_o_w].copy(), lam_g, float(out[self._s_o_f]), True, "Sensitivity_Step", 1,
                         time.perf_counter() - start)

    def _initial_masks(self, y, lam_g0, inp) -> None:
        """Active-set guess from a foreign (or no) warm start: nonzero multipliers, reached bounds."""
        ny, ng, nuN = self.ny, self.ng, self._nuN
        lam_g = np.zeros(ng) if lam_g0 is None else np.asarray(lam_g0, dtype=float)
        # Bound multipliers are not part of a foreign warm start: guess the bound activity from y.
        yu = y[self._u_pos]
        near = 1e-6 * np.maximum(1.0, np.abs(self._ubu))  # an interior-point solution stops just inside
        upx = yu >= self._ubu - near
        lox = yu <= self._lbu + near
        # (an interior-point warm start has tiny multipliers on inactive rows: threshold them)
        thr = 1e-6 * max(1.0, float(np.max(np.abs(lam_g), initial=0.0)))
        up = (lam_g > thr) & ~self.eq
        lo = (lam_g < -thr) & ~self.eq
        inp[ny:ny + ng] = lam_g
        o = ny + ng + self._np
        inp[o:o + nuN] = ~(upx | lox)
        inp[o + nuN:o + 2 * nuN] = np.where(upx, self._ubu, np.where(lox, self._lbu, 0.0))
        o += 2 * nuN
        inp[o:o + ng] = self.eq | up | lo
        inp[o + ng:] = np.where(self.eq, self.lbg, np.where(up, self.ubg, np.where(lo, self.lbg, 0.0)))

    def _ipopt(self, p, w0, lam_g0, start, it) -> NlpResult:
        from controllers.backends.ipopt import IpoptSolver

        self.fallbacks += 1
        if self._fallback is None:
            self._fallback = IpoptSolver(self.nlp)
        res = self._fallback.solve(p, w0, lam_g0)
        self._lam_x = np.zeros(self.nb)
        res.status = f"fallback_ipopt:{res.status}"
        res.iterations += it
        res.solve_time_s = time.perf_counter() - start
        return res


def _pose_weight(nlp: Nlp) -> np.ndarray:
    """P of (21), read back from the objective: d^2 f / d Theta^2 / 2 at the first knot."""
    st, _ = nlp.layout["Theta"]
    th = nlp.w[st][:3]
    H = ca.Function("h", [nlp.w, nlp.p], [ca.diag(ca.hessian(nlp.f, th)[0])])
    return np.asarray(H(np.zeros(nlp.w.shape[0]), np.zeros(nlp.p.shape[0]))).ravel() / 2.0


def _interleave(N: int, ny: int, nb: int, ib: np.ndarray, J: ca.SX) -> list[int]:
    """Order of the KKT unknowns [dy, lam_g, lam_x] that groups them by knot (keeps K banded)."""
    knot_y = np.repeat(np.arange(N), ny // N)
    sp = J.sparsity()
    rows, cols = sp.get_triplet()
    g_knot = np.zeros(J.shape[0], dtype=int)
    np.maximum.at(g_knot, np.asarray(rows, dtype=int), knot_y[np.asarray(cols, dtype=int)])
    key = np.concatenate([knot_y * 10 + 0, g_knot * 10 + 5, knot_y[ib] * 10 + 1])
    return np.argsort(key, kind="stable").tolist()


@dataclass(frozen=True)
class _StageStructure:
    """The reduced local problem as the generated steps see it: sizes, stage index maps, symbols, derivatives.

    ``y`` stacks (u_0, x_1, u_1, x_2, ...); ``iu_y[k]`` / ``ix_y[k]`` are the
    positions of u_k and x_{k+1} in it, ``u_pos`` all input positions;
    ``obj_rows[k]`` the inequality rows of g on x_{k+1}; the first ``nd`` rows
    of g are the dynamics. ``H`` is the Lagrangian Hessian in ``y`` (with
    multipliers ``lam_g``), ``J`` the Jacobian of ``g``.
    """

    N: int
    nx: int
    nu: int
    ny: int
    ng: int
    nd: int
    u_pos: np.ndarray
    obj_rows: list
    iu_y: list
    ix_y: list
    y: ca.SX
    lam_g: ca.SX
    p: ca.SX
    H: ca.SX
    J: ca.SX
    g: ca.SX
    grad_f: ca.SX
    f: ca.SX


def _looped_step(ocp: _StageStructure, m_u, t_u, a_g, t_g, kkt_terms, w_of,
                 sensitivity: bool) -> tuple[ca.Function, ca.Function | None, ca.Function | None, ca.Function]:
    """One Newton step on the KKT system by a Riccati sweep, with the current active set.

    ``m_u`` is 1 for a free input and 0 for one fixed by an active bound (its
    step is ``t_u - u``). Row j of ``obj_rows[k]`` is an inequality on the
    state x_{k+1}; with ``a_g[j] = 1`` it is enforced as the linearized
    equality ``g_j + C dx = t_g[j]``, else its multiplier is 0. A state
    constraint on x_{k+1} is a mixed constraint on (x_k, u_k) through the
    dynamics, so it is eliminated in stage k together with the input (a Schur
    complement).

    Every horizon-long part is a loop over one stage: the derivatives (H, J,
    g, grad f as per-stage blocks) and the residuals, KKT error and masks at
    the new point are stage functions ``map``-ped over the knots
    (:func:`_stagewise`, which checks that each stage really is the reference
    stage's function); the backward and forward Riccati sweeps are
    ``mapaccum`` loops. The generated C is a few stages long instead of the
    whole horizon: a fifth of the code of the straight-line version, which
    keeps it in the caches between calls from Python and compiles in seconds.
    """
    N, nx, nu, ny, ng, nd = ocp.N, ocp.nx, ocp.nu, ocp.ny, ocp.ng, ocp.nd
    u_pos, obj_rows, iu_y, ix_y = ocp.u_pos, ocp.obj_rows, ocp.iu_y, ocp.ix_y
    y, lam_g, p, H, J, g, grad_f, f = ocp.y, ocp.lam_g, ocp.p, ocp.H, ocp.J, ocp.g, ocp.grad_f, ocp.f
    mo = max((len(r) for r in obj_rows), default=0)
    Z = lambda r, c: ca.SX.zeros(r, c)  # noqa: E731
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
            r = obj_rows[k]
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
    LS = cols[0].shape[0]
    LM = masks[0].shape[0]
    nV = nx * nx + nx

    stage_blocks = [("A", (nx, nx)), ("B", (nx, nu)), ("d", (nx, 1)), ("Hxx", (nx, nx)), ("hx", (nx, 1)),
                    ("Huu", (nu, nu)), ("Hux", (nu, nx)), ("hu", (nu, 1))] + ([("C", (mo, nx)), ("gk", (mo, 1))] if mo else [])

    def unpack(S):  # the stage's blocks, in stage_blocks' order
        blocks = _unpack(stage_blocks, S)
        return [blocks[name] for name, _ in stage_blocks]

    # Backward stage: V_{k+1} -> V_k and the stage's gains.
    # (a stage's column [S; M] is one argument, its gains and V_{k+1} one result: no row slices
    # of the stage matrices between the loops)
    # The convexification's smallest eigenvalue: the input cost's own curvature (a constant, 2 R), so that
    # a shifted block steps as the objective alone would (a floor of 1e-4 made steps of 1e4 x the
    # gradient, and the Riccati recursion overflowed to inf within four stages).
    Huu_f = ca.hessian(f, y[iu_y[0]])[0]
    floor = 1e-4
    if not ca.depends_on(Huu_f, ca.vertcat(y, p)):
        floor = max(floor, float(np.min(np.diag(np.asarray(ca.evalf(Huu_f))))))
    V, SM = ca.SX.sym("V", nV), ca.SX.sym("SM", LS + LM)
    S, M = SM[:LS], SM[LS:]
    A, B, d, Hxx, hx, Huu, Hux, hu, *obj = unpack(S)
    Pv, pv = ca.reshape(V[:nx * nx], nx, nx), V[nx * nx:]
    mk, delta = M[:nu], M[nu:2 * nu]
    D = ca.diag(mk)
    PB = Pv @ B
    s_ = Pv @ d + pv
    Quu = Huu + B.T @ PB
    qu = hu + B.T @ s_
    Qinv = ca.inv(_convexified(D @ Quu @ D + ca.diag(1 - mk), floor))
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
    bwd_outs = [ca.vertcat(ca.vec(Pn), pn), ca.vertcat(*gains, V)]
    bwd = {False: ca.Function("riccati_bwd", [V, SM], bwd_outs)}
    if sensitivity:  # ...and what the sensitivity step's backward sweep needs of this stage (_sensitivity_step)
        blocks_b, blocks_f = _factor_blocks(nx, nu, mo)
        ex_b = _pack(blocks_b, dict(A=A, B=B, mk=mk, Qinv=Qinv, Qvx=Qvx, **(dict(SGQ=Sinv @ GQ, Gm=Gm, Gxm=Gxm) if mo else {})))
        bwd[True] = ca.Function("riccati_bwd", [V, SM], bwd_outs + [ex_b])
    LG = sum(x.shape[0] for x in gains)
    # Forward stage: dx_k -> dx_{k+1}, steps and multipliers.
    dx, GV = ca.SX.sym("dx", nx), ca.SX.sym("GV", LG + nV)
    G, Vn = GV[:LG], GV[LG:]
    A, B, d, Hxx, hx, Huu, Hux, hu, *obj = unpack(S)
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
    fwd = {False: ca.Function("riccati_fwd", [dx, SM, GV], [dx1, ca.vertcat(*outs)])}
    if sensitivity:  # ...and what its forward sweep needs (in stage order: this sweep's order)
        ex_f = _pack(blocks_f, dict(A=A, B=B, mk=mk, K=K, P1=ca.reshape(Vn[:nx * nx], nx, nx), Huu=Huu, Hux=Hux,
                                    **(dict(C=obj[0], Nx=Nx) if mo else {})))
        fwd[True] = ca.Function("riccati_fwd", [dx, SM, GV], [dx1, ca.vertcat(*outs), ex_f])
    # Compose in MX.
    Y, LGm, Pm = ca.MX.sym("y", ny), ca.MX.sym("lam_g", ng), ca.MX.sym("p", p.shape[0])
    MU, TU, AG, TG = ca.MX.sym("m_u", N * nu), ca.MX.sym("t_u", N * nu), ca.MX.sym("a_g", ng), ca.MX.sym("t_g", ng)
    per_stage, _ = _stagewise("derivs", [ca.vertcat(cols[k], masks[k]) for k in range(N)],
                                       [y, lam_g, p, m_u, t_u, a_g, t_g], [Y, LGm, Pm, MU, TU, AG, TG])
    SDM = ca.reshape(per_stage, LS + LM, N)
    VNm = ca.Function("derivs_terminal", [y, lam_g, p], [VN])(Y, LGm, Pm)
    # lam_g in the Nlp's row order: dynamics rows, then object rows gathered from (row-in-stage, stage).
    gather = np.zeros(ng, dtype=int)
    gather[:nd] = np.arange(nd)
    for k in range(N):
        for r, j in enumerate(obj_rows[k]):
            gather[j] = nd + k * mo + r
    # Residuals, KKT error and next masks at the new point, stage by stage: rows of g, the
    # stationarity of the stage's variables, its error terms and masks (one function, built
    # once for both variants of the step).
    ys, lgs, lus = ca.SX.sym("ys", ny), ca.SX.sym("lgs", ng), ca.SX.sym("lus", N * nu)
    Eu = ca.DM(ca.Sparsity.triplet(N * nu, ny, list(range(N * nu)), u_pos.tolist()), 1.0)
    g1 = ca.substitute(g, y, ys)
    stat1 = ca.substitute(grad_f + J.T @ lam_g, ca.vertcat(y, lam_g), ca.vertcat(ys, lgs)) + Eu.T @ lus
    f1 = ca.substitute(f, y, ys)
    row_err, a_next, t_next, in_err, m_next, tu_next = kkt_terms(ys[u_pos.tolist()], lgs, lus, g1, u_pos)
    stage_exprs, dest = [], []  # dest: (output, index) of each entry of a stage's column
    for k in range(N):
        rows = list(range(nx * k, nx * k + nx)) + list(obj_rows[k])
        ins = list(range(nu * k, nu * k + nu))
        var = iu_y[k] + ix_y[k]
        stage_exprs.append(ca.vertcat(
            g1[rows], ca.mmax(ca.fabs(stat1[var])), _fmax_all([row_err[j] for j in rows] + [in_err[i] for i in ins]),
            *[a_next[j] for j in rows], *[t_next[j] for j in rows], *[m_next[i] for i in ins], *[tu_next[i] for i in ins]))
        dest += ([("g", j) for j in rows] + [("stat", k), ("err", k)] + [("a", j) for j in rows] + [("t", j) for j in rows]
                 + [("m", i) for i in ins] + [("tu", i) for i in ins])
    Y1, LG1, LU1 = ca.MX.sym("y1", ny), ca.MX.sym("lam_g1", ng), ca.MX.sym("lam_u1", N * nu)
    flat, _ = _stagewise("resid", stage_exprs, [ys, lgs, lus, p], [Y1, LG1, LU1, Pm])
    at = {d: i for i, d in enumerate(dest)}
    errm = ca.fmax(ca.mmax(flat[[at[("stat", k)] for k in range(N)]]) / _dual_scale(LG1, ng),
                   ca.mmax(flat[[at[("err", k)] for k in range(N)]]))
    residual = ca.Function("residual", [Y1, LG1, LU1, Pm], [
        flat[[at[("g", j)] for j in range(ng)]], errm,
        flat[[at[(key, i)] for key, n in (("m", N * nu), ("tu", N * nu), ("a", ng), ("t", ng)) for i in range(n)]],
        ca.Function("objective", [ys, p], [f1])(Y1, Pm)])
    IN = ca.vertcat(Y, LGm, Pm, MU, TU, AG, TG)
    rev = list(range(N - 1, -1, -1))

    def step(with_factors: bool) -> ca.Function:
        """The Newton step; ``with_factors``: its output ends with the factor blocks (_factor_blocks)."""
        _, GVr, *EXb = bwd[with_factors].mapaccum("riccati_bwd_loop", N)(VNm, SDM[:, rev])
        _, O, *EXf = fwd[with_factors].mapaccum("riccati_fwd_loop", N)(ca.MX.zeros(nx), SDM, GVr[:, rev])
        dy, lam_g1, lam_u = _step_unstacked(O, nu, nx, mo, gather)
        y1 = Y + dy
        g1m, err, nxtm, f1m = residual(y1, lam_g1, lam_u, Pm)
        # The new iterate in the Nlp's layout, then the factorization (last: the sensitivity step reads it
        # in place). (a checksum of the new iterate: C's fmax in the KKT error ignores NaN, a sum carries
        # any NaN or inf)
        return ca.Function("newton_riccati", [IN], [ca.vertcat(
            y1, lam_g1, lam_u, g1m, f1m, err, ca.sum1(ca.vertcat(y1, lam_g1)), nxtm, w_of(y1, Pm),
            *[ca.vec(e) for e in EXb + EXf])])

    # The KKT error and next masks at a given point (the line search's trial points), with a checksum.
    LU = ca.MX.sym("lam_u", N * nu)
    _, err_at, nxt_at, _ = residual(Y, LGm, LU, Pm)
    at_point = ca.Function("newton_residual", [ca.vertcat(Y, LGm, LU, Pm)],
                           [ca.vertcat(err_at, ca.sum1(ca.vertcat(Y, LGm, LU)), nxt_at)])
    if not sensitivity:
        return step(False), None, None, at_point
    return step(False), step(True), _sensitivity_step(ocp, mo, gather, w_of), at_point


def _convexified(M: ca.SX, floor: float = 1e-4) -> ca.SX:
    """``M`` if it is positive definite, else ``M + delta I`` with delta from Gershgorin's bound (acados' GERSHGORIN_LEVENBERG_MARQUARDT).

    Far from the solution the Lagrangian Hessian can be indefinite (large
    dynamics multipliers times the model's curvature); a stage's reduced input
    Hessian then has a negative eigenvalue and the Riccati step heads for a
    saddle. Positive definiteness is tested by Sylvester's criterion (leading
    minors, a few flops for the 3 x 3 block); where it holds -- always near a
    minimum satisfying the second-order conditions -- the step is the exact
    Newton step, so the local quadratic convergence stays. Where it fails,
    the shift lifts the smallest Gershgorin bound to ``floor`` (the caller
    passes the input cost's curvature, 2 R: a smaller floor makes the step
    as long as the gradient over it).
    """
    M = (M + M.T) / 2
    n = M.shape[0]
    pd = ca.SX(1)
    for k in range(1, n + 1):
        pd = ca.logic_and(pd, ca.det(M[:k, :k]) > 0)
    gershgorin = reduce(ca.fmin, [M[i, i] - sum(ca.fabs(M[i, j]) for j in range(n) if j != i) for i in range(n)])
    delta = ca.if_else(pd, 0.0, ca.fmax(0.0, floor - gershgorin))
    return M + delta * ca.SX.eye(n)


def _step_unstacked(O, nu: int, nx: int, mo: int, gather: np.ndarray):
    """``(dy, lam_g, lam_u)`` from a forward sweep's per-stage columns ``(du, dx+, lam, nu, lu)``.

    ``lam_g`` in the Nlp's row order (``gather``: dynamics rows, then object rows).
    """
    dy = ca.vec(O[:nu + nx, :])
    lam_dyn = ca.vec(O[nu + nx:nu + 2 * nx, :])
    lam_obj = ca.vec(O[nu + 2 * nx:nu + 2 * nx + mo, :]) if mo else ca.MX(0, 1)
    return dy, ca.vertcat(lam_dyn, lam_obj)[gather.tolist()], ca.vec(O[nu + 2 * nx + mo:, :])


def _factor_blocks(nx: int, nu: int, mo: int) -> tuple[list, list]:
    """Names and shapes of a stage's factors that the sensitivity sweeps read: (backward, forward).

    The Newton step's backward sweep writes the first (last stage first), its
    forward sweep the second (first stage first): each sensitivity sweep then
    reads its own in its own order.
    """
    obj = mo > 0
    backward = [("A", (nx, nx)), ("B", (nx, nu)), ("mk", (nu, 1)), ("Qinv", (nu, nu)), ("Qvx", (nu, nx))] + (
        [("SGQ", (mo, nu)), ("Gm", (mo, nu)), ("Gxm", (mo, nx))] if obj else [])
    forward = [("A", (nx, nx)), ("B", (nx, nu)), ("mk", (nu, 1)), ("K", (nu, nx)), ("P1", (nx, nx)),
               ("Huu", (nu, nu)), ("Hux", (nu, nx))] + ([("C", (mo, nx)), ("Nx", (mo, nx))] if obj else [])
    return backward, forward


def _pack(blocks: list, values: dict):
    return ca.vertcat(*[ca.vec(values[name]) for name, _ in blocks])


def _unpack(blocks: list, column) -> dict:
    out, o = {}, 0
    for name, (r, c) in blocks:
        out[name] = ca.reshape(column[o:o + r * c], r, c)
        o += r * c
    return out


def _size(blocks: list) -> int:
    return sum(r * c for _, (r, c) in blocks)


def _sensitivity_step(ocp: _StageStructure, mo: int, gather: np.ndarray, w_of: ca.Function) -> ca.Function:
    """The parametric sensitivity of the last Newton step: the KKT solution moved by a change of p, to first order.

    Between two negotiation rounds p changes only in the linear cost terms
    (the dual step), so the KKT right-hand side changes by ``d grad_f / dp . dp``
    and nothing else. Solving the Newton system of the last iteration (its
    Riccati factors, active set and derivatives frozen) with that right-hand
    side is two cheap sweeps over the stored factors: the tangential predictor
    of parametric NLP (Diehl's real-time iteration, Zavala and Biegler's
    advanced-step NMPC). It keeps the active set; the final round of a step
    iterates Newton to tolerance from its result, so the input applied is exact.

    With ``dq = mk * (dhu + B' dpv')`` (``dpv'`` of the next stage):
    backward ``dn0 = -SGQ dq``, ``dkf = -Qinv (dq + Gm' dn0)``,
    ``dpv = dhx + A' dpv' + Qvx' dkf + Gxm' dn0``; forward
    ``du = mk * (K dx + dkf)``, ``dx+ = A dx + B du``, multipliers
    ``dlam = P1 dx+ + dpv' + C' (Nx dx + dn0)`` -- the Newton step's own
    recursions with the gradient as the only right-hand side.

    Input: the factor blocks the Newton step outputs last
    (:func:`_factor_blocks`), ``p``, the ``p`` of the previous solve and the
    current ``(y, lam_g, lam_u)``. Output: ``p`` (the next call's previous p),
    the moved ``(y, lam_g, lam_u)``, the objective there, a checksum (the sum of
    the moved state: it carries any NaN or inf), the move's max-norm and the
    iterate in the Nlp's layout. The sweeps are ``mapaccum`` loops over one
    stage, as in the Newton step (a few hundred flops a stage).
    """
    N, nx, nu, iu_y, ix_y = ocp.N, ocp.nx, ocp.nu, ocp.iu_y, ocp.ix_y
    y, lam_g, p, f, grad_f = ocp.y, ocp.lam_g, ocp.p, ocp.f, ocp.grad_f
    blocks_b, blocks_f = _factor_blocks(nx, nu, mo)
    LB, LF = _size(blocks_b), _size(blocks_f)
    # The gradient change per stage, last stage first for the backward sweep: (du_grad, dx_grad).
    p_prev = ca.SX.sym("p_prev", p.shape[0])
    dgrad = ca.jtimes(grad_f, p, p - p_prev)  # exact: the duals enter the cost linearly
    zx = ca.SX.zeros(nx)
    per_stage = [ca.vertcat(dgrad[iu_y[k]], dgrad[ix_y[k - 1]] if k > 0 else zx) for k in range(N)]
    grad_fun = ca.Function("sensitivity_rhs", [y, p, p_prev],
                           [ca.horzcat(*per_stage[::-1]), dgrad[ix_y[N - 1]]])
    # Backward stage: dpv' -> dpv, and the stage's (dkf, dn0, dpv').
    dpv1, exb, dg = ca.SX.sym("dpv1", nx), ca.SX.sym("exb", LB), ca.SX.sym("dg", nu + nx)
    b = _unpack(blocks_b, exb)
    dhu, dhx = dg[:nu], dg[nu:]
    dq = b["mk"] * (dhu + b["B"].T @ dpv1)
    dn0 = -b["SGQ"] @ dq if mo else ca.SX(0, 1)
    dkf = -b["Qinv"] @ (dq + (b["Gm"].T @ dn0 if mo else 0))
    dpv = dhx + b["A"].T @ dpv1 + b["Qvx"].T @ dkf + (b["Gxm"].T @ dn0 if mo else 0)
    bwd = ca.Function("sensitivity_bwd", [dpv1, exb, dg], [dpv, ca.vertcat(dkf, dn0, dpv1, dhu)])
    # Forward stage: dx -> dx+, the stage's (du, dx+, dlam, dnu, dlu).
    dx, exf, ff = ca.SX.sym("dx", nx), ca.SX.sym("exf", LF), ca.SX.sym("ff", nu + mo + nx + nu)
    a = _unpack(blocks_f, exf)
    dkf, dn0, dpv1, dhu = ff[:nu], ff[nu:nu + mo], ff[nu + mo:nu + mo + nx], ff[nu + mo + nx:]
    du = a["mk"] * (a["K"] @ dx + dkf)
    dx1 = a["A"] @ dx + a["B"] @ du
    dlam = a["P1"] @ dx1 + dpv1
    dnu = a["Nx"] @ dx + dn0 if mo else ca.SX(0, 1)
    if mo:
        dlam = dlam + a["C"].T @ dnu
    dlu = (1 - a["mk"]) * -(dhu + a["Huu"] @ du + a["Hux"] @ dx + a["B"].T @ dlam)
    fwd = ca.Function("sensitivity_fwd", [dx, exf, ff], [dx1, ca.vertcat(du, dx1, dlam, dnu, dlu)])
    # Compose in MX.
    ny, ng = ocp.ny, ocp.ng
    FB, FF = ca.MX.sym("exb", LB * N), ca.MX.sym("exf", LF * N)
    Pm, Pp = ca.MX.sym("p", p.shape[0]), ca.MX.sym("p_prev", p.shape[0])
    Y, LG, LU = ca.MX.sym("y", ny), ca.MX.sym("lam_g", ng), ca.MX.sym("lam_u", N * nu)
    DGr, dpvN = grad_fun(Y, Pm, Pp)
    _, FFr = bwd.mapaccum("sensitivity_bwd_loop", N)(dpvN, ca.reshape(FB, LB, N), DGr)
    _, O = fwd.mapaccum("sensitivity_fwd_loop", N)(ca.MX.zeros(nx), ca.reshape(FF, LF, N), FFr[:, list(range(N - 1, -1, -1))])
    dy, dlam_g, dlam_u = _step_unstacked(O, nu, nx, mo, gather)
    y1, lam_g1, lam_u1 = Y + dy, LG + dlam_g, LU + dlam_u
    f1 = ca.Function("objective", [y, p], [f])(y1, Pm)
    IN = ca.vertcat(FB, FF, Pm, Pp, Y, LG, LU)
    step_max = ca.mmax(ca.fabs(dy))
    return ca.Function("newton_sensitivity", [IN], [ca.vertcat(Pm, y1, lam_g1, lam_u1, f1, ca.sum1(ca.vertcat(y1, lam_g1, lam_u1)),
                                                               step_max, w_of(y1, Pm))])


def _dual_scale(lam_g, ng: int):
    """IPOPT's scaling of the dual infeasibility: s_d = max(1, mean |lambda| / 100)."""
    return ca.fmax(1.0, ca.sum1(ca.fabs(lam_g)) / max(ng, 1) / 100.0)


def _fmax_all(terms: list):
    return reduce(ca.fmax, terms)


def _stagewise(name: str, exprs: list, groups: list, args: list):
    """``vertcat(*exprs)`` evaluated at ``args``, with one stage function mapped over the horizon.

    ``exprs[k]`` is stage k's part of a horizon-long SX computation, in the
    symbols of ``groups`` (SX vectors; ``args`` are the MX values to
    substitute, group by group). Stages whose expression has the structure
    of a reference stage -- the same size and the same number of symbols from
    each group, taken in index order, and the same numbers at a random point --
    become one SX function evaluated by a ``map`` loop (acados generates its
    stage functions this way); the others stay straight-line. The generated C
    is then about one stage long instead of N, which keeps it in the
    instruction cache between Python calls and compiles in a fraction of the time.
    """
    where = {}
    for gi, grp in enumerate(groups):
        for i in range(grp.numel()):
            where[grp[i].element_hash()] = (gi, i)

    def symbols_of(e):
        idx = [[] for _ in groups]
        for sym in ca.symvar(e):
            gi, i = where[sym.element_hash()]
            idx[gi].append(i)
        return [sorted(v) for v in idx]

    n = len(exprs)
    idx = [symbols_of(e) for e in exprs]
    ref = n // 2
    sig = [(exprs[k].shape[0], tuple(len(v) for v in idx[k])) for k in range(n)]
    cands = [k for k in range(n) if sig[k] == sig[ref]]
    # (dense: a sparse stage column would be densified again, element by element, where it is used)
    stage = ca.Function(f"{name}_stage", [ca.vertcat(*[grp[i] for i in idx[ref][gi]]) if idx[ref][gi] else ca.SX(0, 1)
                                          for gi, grp in enumerate(groups)], [ca.densify(exprs[ref])])
    # The same numbers as the straight-line expressions at a random point, or straight-line it stays.
    rng = np.random.default_rng(0)
    vals = [rng.uniform(-1.0, 1.0, grp.numel()) for grp in groups]
    whole = np.asarray(ca.Function(f"{name}_check", groups, [ca.vertcat(*exprs)])(*vals)).ravel()
    offsets = np.cumsum([0] + [exprs[k].shape[0] for k in range(n)])
    mapped = []
    for k in cands:
        got = np.asarray(stage(*[vals[gi][idx[k][gi]] for gi in range(len(groups))])).ravel()
        want = whole[offsets[k]:offsets[k + 1]]
        if np.allclose(got, want, rtol=1e-12, atol=1e-12):
            mapped.append(k)
    rest = [k for k in range(n) if k not in mapped]
    column = {}  # stage -> ("map", column of the mapped block) or ("rest", slice of the rest vector)
    mapped_out = rest_out = None
    if mapped:
        ins = []
        for gi, a in enumerate(args):
            m = len(idx[ref][gi])
            flat = [i for k in mapped for i in idx[k][gi]]
            ins.append(ca.reshape(a[flat], m, len(mapped)) if m else ca.MX(0, len(mapped)))
        mapped_out = stage.map(len(mapped))(*ins)
        column.update({k: ("map", j) for j, k in enumerate(mapped)})
    if rest:
        rest_out = ca.Function(f"{name}_rest", groups, [ca.densify(ca.vertcat(*[exprs[k] for k in rest]))])(*args)
        o = 0
        for k in rest:
            column[k] = ("rest", slice(o, o + exprs[k].shape[0]))
            o += exprs[k].shape[0]
    # Stage order from contiguous pieces: runs of consecutive mapped columns and rest slices
    # (sequential copies, where one index gather over the whole result would be slow).
    pieces, k = [], 0
    while k < n:
        kind, where_k = column[k]
        if kind == "rest":
            pieces.append(rest_out[where_k])
            k += 1
            continue
        end = k + 1
        while end < n and column[end] == ("map", where_k + end - k):
            end += 1
        pieces.append(ca.vec(mapped_out[:, where_k:where_k + end - k]))
        k = end
    return ca.vertcat(*pieces), len(mapped)


def _side_errors(v, lam, lb: float, ub: float) -> list:
    """Infeasibility and complementarity of ``lb <= v <= ub`` with multiplier ``lam`` (>= 0 at ub)."""
    out = []
    if np.isfinite(ub):
        out += [ca.fmax(v - ub, 0), ca.fmin(ca.fmax(lam, 0), ca.fmax(ub - v, 0))]
    else:
        out.append(ca.fmax(lam, 0))
    if np.isfinite(lb):
        out += [ca.fmax(lb - v, 0), ca.fmin(ca.fmax(-lam, 0), ca.fmax(v - lb, 0))]
    else:
        out.append(ca.fmax(-lam, 0))
    return out


def _row_knots(J: ca.SX, N: int, nu: int, nx: int) -> np.ndarray:
    """Stage of each constraint row: the largest knot of the variables it touches (u_k -> k, x_{k+1} -> k)."""
    knot_y = np.repeat(np.arange(N), nu + nx)
    rows, cols = J.sparsity().get_triplet()
    out = np.zeros(J.shape[0], dtype=int)
    np.maximum.at(out, np.asarray(rows, dtype=int), knot_y[np.asarray(cols, dtype=int)])
    return out


def _block_structured(H: ca.SX, J: ca.SX, N: int, nu: int, nx: int, ng: int) -> bool:
    """Whether the Lagrangian Hessian couples only (x_k, u_k) and dynamics rows are x+ = F(x, u)."""
    ns = nu + nx
    rows, cols = H.sparsity().get_triplet()
    for r, c in zip(rows, cols):
        # stage of an entry: u_k -> k, x_{k+1} -> k+1 (as a state it pairs with u_{k+1})
        sr = r // ns + (1 if r % ns >= nu else 0)
        sc = c // ns + (1 if c % ns >= nu else 0)
        if sr != sc:
            return False
    if ng < nx * N:
        return False
    # Rows after the dynamics may touch only the states of one knot.
    rows, cols = J.sparsity().get_triplet()
    stage_of = {}
    for r, c in zip(rows, cols):
        if r < nx * N:
            continue
        if c % ns < nu:
            return False
        if stage_of.setdefault(r, c // ns) != c // ns:
            return False
    return True
