"""The local problem (25) restated in the two forms optimal-control solvers take.

A peer solver does not read the :class:`~controllers.ocp.Nlp` layout (blocks
U, X, Theta, the dynamics rows first): each wants the problem ordered its own
way. Both forms start from the exact reduction of the fast backend
(:func:`~controllers.backends.newton_kkt.description.reduced_problem`: Theta
in closed form, ``Theta = eta - c_theta / (2 P)``), so every solver works on
the same variables, and map their solutions back to the Nlp's ``w`` and
``lam_g``:

* :func:`stage_form` (multiple shooting, as FATROP and HPIPM detect it):
  ``x = (x_0, u_0, x_1, u_1, ..., u_{N-1}, x_N)`` with the initial state a
  variable fixed by the row ``x_0 - p_x0 = 0``, and the rows by stage,
  ``[x_1 - F(x_0, u_0); x_0 - p_x0; x_2 - F(x_1, u_1); h(x_1); ...; h(x_N)]``
  (gap-closing rows, then the stage's path rows);
* :func:`condensed_form` (single shooting, as acados hands a condensed QP to
  qpOASES or DAQP): the inputs are the only variables, the states a
  function of them; rows are the object constraints alone. The dynamics
  multipliers the Nlp's ``lam_g`` holds come from the adjoint recursion
  (stationarity in the states), so the result satisfies the Nlp's KKT
  conditions like any other backend's.

``F`` is read off the Nlp's dynamics rows ``F(x_k, u_k) - x_{k+1}``: they are
affine in x_{k+1} with coefficient ``-I`` (checked), so ``F`` is the row at
x_{k+1} = 0.
"""

from __future__ import annotations

from dataclasses import dataclass

import casadi as ca
import numpy as np

from controllers.backends.newton_kkt.description import ReducedProblem, row_knots
from controllers.errors import ControllerConfigError


@dataclass(frozen=True)
class PeerForm:
    """A local problem restated for a peer: ``min f(x, p) s.t. lbg <= g(x, p) <= ubg, lbx <= x <= ubx``.

    Attributes
    ----------
    kind : str
        ``"stage"`` or ``"condensed"``.
    x, p, f, g : SX
        Variables, parameters (the Nlp's), objective and constraints.
    lbx, ubx, lbg, ubg : ndarray
        Bounds (constants: the initial state enters through ``p``).
    equality : list of bool
        Which rows of ``g`` are equalities (FATROP's ``equality`` option).
    x_from_w : ndarray of int
        Position in the Nlp's ``w`` of each entry of ``x``; -1 for the
        initial state, which comes from ``p[x0_in_p]``.
    x0_in_p : slice
        The initial state in ``p``.
    row_of : ndarray of int
        The Nlp row each row of ``g`` restates; -1 for the initial-state rows.
    row_sign : ndarray
        ``g[i] = row_sign[i] * g_nlp[row_of[i]]`` (the gap-closing rows are ``x_{k+1} - F``, the Nlp's ``F - x_{k+1}``).
    nlp_solution : Function
        ``(x, lam_g, p) -> (w, lam_g_nlp)``: the solution in the Nlp's layout.
    """

    kind: str
    x: ca.SX
    p: ca.SX
    f: ca.SX
    g: ca.SX
    lbx: np.ndarray
    ubx: np.ndarray
    lbg: np.ndarray
    ubg: np.ndarray
    equality: list
    x_from_w: np.ndarray
    x0_in_p: slice
    row_of: np.ndarray
    row_sign: np.ndarray
    nlp_solution: ca.Function

    @property
    def nx(self) -> int:
        """Number of variables."""
        return self.x.shape[0]

    @property
    def ng(self) -> int:
        """Number of rows."""
        return self.g.shape[0]

    def primal_start(self, w0: np.ndarray, p: np.ndarray, out: np.ndarray) -> None:
        """Write the variables of the Nlp point ``w0`` (initial state from ``p``) into ``out``."""
        take = self.x_from_w >= 0
        out[take] = np.asarray(w0, dtype=float)[self.x_from_w[take]]
        if not take.all():
            out[~take] = p[self.x0_in_p]

    def dual_start(self, lam_g_nlp: np.ndarray | None, out: np.ndarray) -> None:
        """Write the Nlp's multipliers as this form's (zero for rows the Nlp has not) into ``out``."""
        out[:] = 0.0
        if lam_g_nlp is None:
            return
        mapped = self.row_of >= 0
        out[mapped] = self.row_sign[mapped] * np.asarray(lam_g_nlp, dtype=float)[self.row_of[mapped]]


def dynamics_of(problem: ReducedProblem) -> list[ca.Function]:
    """``F_k(x_k, u_k) = x_{k+1}``, read off the Nlp's dynamics rows of each knot.

    Raises
    ------
    ControllerConfigError
        If a dynamics row is not ``F(x_k, u_k) - x_{k+1}`` (coefficient ``-I`` on x_{k+1}).
    """
    nx, y = problem.nx, problem.y
    sx0 = problem.nlp.param_layout["x0"][0]
    xs, us = ca.SX.sym("x", nx), ca.SX.sym("u", problem.nu)
    out = []
    for k in range(problem.N):
        rows = problem.g[nx * k: nx * k + nx]
        nxt = y[problem.ix_y[k]]
        coefficient = ca.jacobian(rows, nxt)
        if ca.depends_on(coefficient, ca.vertcat(y, problem.p)) or \
                np.abs(np.asarray(ca.evalf(coefficient)) + np.eye(nx)).max() > 0:
            raise ControllerConfigError(f"peer forms: dynamics rows of knot {k} are not F(x, u) - x_next")
        prev = y[problem.ix_y[k - 1]] if k > 0 else problem.p[sx0]
        stage = ca.substitute(rows, ca.vertcat(nxt, prev, y[problem.iu_y[k]]), ca.vertcat(ca.SX.zeros(nx), xs, us))
        out.append(ca.Function(f"F_{k}", [xs, us, problem.p], [stage]))
    return out


def stage_form(problem: ReducedProblem) -> PeerForm:
    """The multiple-shooting form in stage order (see the module docstring), for FATROP and HPIPM's structure detection."""
    N, nx = problem.N, problem.nx
    sx0 = problem.nlp.param_layout["x0"][0]
    x0 = ca.SX.sym("x0", nx)
    x = ca.vertcat(x0, problem.y)
    at_x0 = lambda e: ca.substitute(e, problem.p[sx0], x0)  # noqa: E731
    g_all = at_x0(problem.g)
    knot = row_knots(problem.J, N, problem.nu, nx)
    obj = np.flatnonzero(problem.obj)
    rows, signs, pieces = [], [], []

    def add(expr, of: list[int], sign: float) -> None:
        pieces.append(expr)
        rows.extend(of)
        signs.extend([sign] * len(of))

    for k in range(N):
        dyn = list(range(nx * k, nx * k + nx))
        add(-g_all[dyn], dyn, -1.0)  # x_{k+1} - F(x_k, u_k)
        if k == 0:
            add(x0 - problem.p[sx0], [-1] * nx, 1.0)
        path = [int(j) for j in obj if knot[j] == k - 1]  # rows on x_k (knot index of x_k is k - 1)
        if path:
            add(g_all[path], path, 1.0)
    last = [int(j) for j in obj if knot[j] == N - 1]
    if last:
        add(g_all[last], last, 1.0)
    row_of, row_sign = np.asarray(rows, dtype=int), np.asarray(signs)
    lbg, ubg = _row_bounds(problem, row_of, row_sign)
    lbx, ubx = np.full(nx + problem.ny, -np.inf), np.full(nx + problem.ny, np.inf)
    lbx[nx + problem.ib], ubx[nx + problem.ib] = problem.lby, problem.uby
    lam = ca.SX.sym("lam", row_of.size)
    mapped = np.flatnonzero(row_of >= 0)
    lam_nlp = ca.SX.zeros(problem.ng)
    lam_nlp[row_of[mapped].tolist()] = row_sign[mapped] * lam[mapped.tolist()]
    solution = ca.Function("nlp_solution", [x, lam, problem.p],
                           [problem.w_of(problem.y, problem.p), lam_nlp])
    return PeerForm("stage", x, problem.p, at_x0(problem.f), ca.vertcat(*pieces), lbx, ubx, lbg, ubg,
                    [bool(b) for b in lbg == ubg], np.concatenate([np.full(nx, -1), problem.ymap]), sx0,
                    row_of, row_sign, solution)


def condensed_form(problem: ReducedProblem) -> PeerForm:
    """The single-shooting form (see the module docstring), for dense QP solvers such as qpOASES."""
    N, nu = problem.N, problem.nu
    sx0 = problem.nlp.param_layout["x0"][0]
    u = ca.SX.sym("u", N * nu)
    dynamics = dynamics_of(problem)
    states, xk = [], problem.p[sx0]
    for k in range(N):
        xk = dynamics[k](xk, u[nu * k: nu * k + nu], problem.p)
        states.append(xk)
    y_of_u = ca.SX.zeros(problem.ny)
    for k in range(N):
        y_of_u[problem.iu_y[k]] = u[nu * k: nu * k + nu]
        y_of_u[problem.ix_y[k]] = states[k]
    obj = np.flatnonzero(problem.obj)
    g_obj = ca.substitute(problem.g[obj.tolist()], problem.y, y_of_u) if obj.size else ca.SX(0, 1)
    row_of, row_sign = obj.astype(int), np.ones(obj.size)
    lbg, ubg = _row_bounds(problem, row_of, row_sign)
    lam = ca.SX.sym("lam", obj.size)
    solution = ca.Function("nlp_solution", [u, lam, problem.p],
                           [problem.w_of(y_of_u, problem.p), _adjoint_multipliers(problem, y_of_u, obj, lam)])
    return PeerForm("condensed", u, problem.p, ca.substitute(problem.f, problem.y, y_of_u), g_obj,
                    problem.lbu.copy(), problem.ubu.copy(), lbg, ubg, [bool(b) for b in lbg == ubg],
                    problem.ymap[problem.u_pos], sx0, row_of, row_sign, solution)


def _adjoint_multipliers(problem: ReducedProblem, y_of_u: ca.SX, obj: np.ndarray, lam_obj: ca.SX) -> ca.SX:
    """The Nlp's ``lam_g`` at the condensed point: the object rows' given, the dynamics rows' from stationarity in x.

    Stationarity in x_{k+1} with the dynamics row of knot k (coefficient ``-I``)
    gives, backwards from the last knot,
    ``lam_k = grad_{x_{k+1}} f + (d g_{k+1} / d x_{k+1})' lam_{k+1} + C_{k+1}' lam_obj``.
    """
    N, nx = problem.N, problem.nx
    lam_nlp = ca.SX.zeros(problem.ng)
    if obj.size:
        lam_nlp[obj.tolist()] = lam_obj
    grad = ca.substitute(problem.grad_f, problem.y, y_of_u)
    J = ca.substitute(problem.J, problem.y, y_of_u)
    obj_rows = obj.tolist()
    following = ca.SX.zeros(nx)
    for k in range(N - 1, -1, -1):
        cols = problem.ix_y[k]
        lam_k = grad[cols]
        if k + 1 < N:
            lam_k += J[list(range(nx * (k + 1), nx * (k + 2))), cols].T @ following
        if obj_rows:
            lam_k += J[obj_rows, cols].T @ lam_obj
        lam_nlp[list(range(nx * k, nx * k + nx))] = lam_k
        following = lam_k
    return lam_nlp


def _row_bounds(problem: ReducedProblem, row_of: np.ndarray, row_sign: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Bounds of the restated rows: the Nlp's (flipped where the sign is), zero for the initial-state rows."""
    lbg, ubg = np.zeros(row_of.size), np.zeros(row_of.size)
    mapped = row_of >= 0
    lo, up = problem.lbg[row_of[mapped]], problem.ubg[row_of[mapped]]
    flip = row_sign[mapped] < 0
    lbg[mapped] = np.where(flip, -up, lo)
    ubg[mapped] = np.where(flip, -lo, up)
    return lbg, ubg
