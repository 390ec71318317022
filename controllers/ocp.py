"""Optimal control problems, stated symbolically and apart from any solver.

* :func:`local_problem` — the local problem (25)-(26) of one agent: stage cost
  (21) over knots 1..N, plus the dual terms of (24), which enter *linearly*
  through two parameter blocks (``c_pos`` for lambda^T A, ``c_theta`` for the
  signed sum of mu). The OCP itself knows nothing about neighbours.
* :func:`centralized_problem` — the centralized MPC (18) with the Laplacian
  cost (17) and the LOS constraints as hard constraints.

Both return an :class:`Nlp`: decision vector, parameters, objective,
constraints with bounds, and the slices that map a solution back to
trajectories. A backend (:mod:`controllers.backends`) turns it into numbers.

Multiple shooting: the states at knots 1..N are decision variables tied by
``x_{k+1} = F(x_k, u_k)`` equality constraints, with ``F`` the RK4 model of
:mod:`controllers.model`.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from functools import lru_cache

import casadi as ca
import numpy as np

from controllers.los import cone_normal_components
from controllers.model import NU, NX, rk4_step
from controllers.problem import DockingProblem, MpcSettings


@dataclass
class Nlp:
    """A parametric NLP ``min f(w, p) s.t. lbg <= g(w, p) <= ubg, lbw <= w <= ubw``.

    ``layout`` maps block names (``"v1.U"``, ``"v1.X"``, ``"v1.Theta"``) to
    ``(slice, shape)`` in ``w``; ``param_layout`` does the same for ``p``.
    """

    w: ca.SX
    p: ca.SX
    f: ca.SX
    g: ca.SX
    lbw: np.ndarray
    ubw: np.ndarray
    lbg: np.ndarray
    ubg: np.ndarray
    layout: dict[str, tuple[slice, tuple[int, int]]] = field(default_factory=dict)
    param_layout: dict[str, tuple[slice, tuple[int, int]]] = field(default_factory=dict)

    def unpack(self, vector: np.ndarray, name: str, params: bool = False) -> np.ndarray:
        """Block ``name`` of a solution (or parameter) vector, reshaped row-major."""
        sl, shape = (self.param_layout if params else self.layout)[name]
        return np.asarray(vector[sl]).reshape(shape)

    def pack(self, blocks: dict[str, np.ndarray], params: bool = False) -> np.ndarray:
        """Build a full vector from named blocks (missing blocks are zero)."""
        layout = self.param_layout if params else self.layout
        size = (self.p if params else self.w).shape[0]
        out = np.zeros(size)
        for name, value in blocks.items():
            sl, _ = layout[name]
            out[sl] = np.asarray(value, dtype=float).ravel()
        return out


def shift_knots(a: np.ndarray, by: int, out: np.ndarray | None = None) -> np.ndarray:
    """Move a knot-indexed array ``by`` knots forward in time, holding the last knot.

    The warm start of the next control step (and the alignment of a neighbour's
    older trajectory to the current step).

    Parameters
    ----------
    a : ndarray, shape (K, ...)
        Values per knot.
    by : int
        Knots to move; none for ``by <= 0``.
    out : ndarray, optional
        Where to write the result (same shape as ``a``, not overlapping it).
        Default: a new array, or ``a`` itself when there is nothing to move.

    Returns
    -------
    ndarray
        The moved values (``out`` when given).
    """
    if by <= 0:
        if out is None:
            return a
        out[...] = a
        return out
    # (one gather along the knots instead of two slice copies; mode clip: the rows are in range,
    # and the default mode buffers the output)
    return a.take(shifted_rows(a.shape[0], by), 0, out, "clip")  # (positional: axis, out, mode)


@lru_cache(maxsize=256)
def shifted_rows(knots: int, by: int) -> np.ndarray:
    """The knot each of ``knots`` knots takes its values from when moved ``by`` forward: ``min(k + by, knots - 1)``."""
    rows = np.minimum(np.arange(knots) + by, knots - 1)
    rows.flags.writeable = False
    return rows


class _Builder:
    """Accumulates variables, parameters and constraints with named blocks."""

    def __init__(self) -> None:
        self.w: list[ca.SX] = []
        self.p: list[ca.SX] = []
        self.g: list[ca.SX] = []
        self.lbw: list[np.ndarray] = []
        self.ubw: list[np.ndarray] = []
        self.lbg: list[np.ndarray] = []
        self.ubg: list[np.ndarray] = []
        self.layout: dict = {}
        self.param_layout: dict = {}
        self._nw = 0
        self._np = 0

    def variable(self, name: str, rows: int, cols: int, lower=-np.inf, upper=np.inf) -> ca.SX:
        sym = ca.SX.sym(name, cols, rows)  # column-major of the transpose = row-major blocks
        self.w.append(ca.vec(sym))
        self.layout[name] = (slice(self._nw, self._nw + rows * cols), (rows, cols))
        self._nw += rows * cols
        self.lbw.append(np.broadcast_to(np.asarray(lower, float), (rows, cols)).ravel())
        self.ubw.append(np.broadcast_to(np.asarray(upper, float), (rows, cols)).ravel())
        return sym.T

    def parameter(self, name: str, rows: int, cols: int) -> ca.SX:
        sym = ca.SX.sym(name, cols, rows)
        self.p.append(ca.vec(sym))
        self.param_layout[name] = (slice(self._np, self._np + rows * cols), (rows, cols))
        self._np += rows * cols
        return sym.T

    def constraint(self, expr: ca.SX, lower, upper) -> None:
        expr = ca.vec(expr)
        n = expr.shape[0]
        self.g.append(expr)
        self.lbg.append(np.broadcast_to(np.asarray(lower, float), (n,)).copy())
        self.ubg.append(np.broadcast_to(np.asarray(upper, float), (n,)).copy())

    def build(self, f: ca.SX) -> Nlp:
        cat = lambda xs: ca.vertcat(*xs) if xs else ca.SX(0, 1)  # noqa: E731
        npcat = lambda xs: np.concatenate(xs) if xs else np.zeros(0)  # noqa: E731
        return Nlp(
            w=cat(self.w), p=cat(self.p), f=f, g=cat(self.g),
            lbw=npcat(self.lbw), ubw=npcat(self.ubw), lbg=npcat(self.lbg), ubg=npcat(self.ubg),
            layout=self.layout, param_layout=self.param_layout,
        )


def _shooting(b: _Builder, problem: DockingProblem, name: str, x0: ca.SX) -> tuple[ca.SX, ca.SX]:
    """Inputs U (N, 3) and states X (N+1, 6, row 0 = x0) of one vehicle, with dynamics."""
    mpc = problem.mpc
    params = problem.vehicle(name).params
    tau_max = np.asarray(params.tau_max, dtype=float)
    F = rk4_step(params, mpc.dt)
    U = b.variable(f"{name}.U", mpc.N, NU, -tau_max, tau_max)
    Xk = b.variable(f"{name}.X", mpc.N, NX)
    X = ca.vertcat(x0.reshape((1, NX)), Xk)
    for k in range(mpc.N):
        b.constraint(F(X[k, :].T, U[k, :].T) - X[k + 1, :].T, 0.0, 0.0)
    _object_constraints(b, problem, name, X)
    return U, X


def _object_constraints(b: _Builder, problem: DockingProblem, name: str, X: ca.SX) -> None:
    """Hard local constraints for fixed objects: distance (29) and camera cones (13)."""
    N = problem.mpc.N
    for obj in problem.objects:
        d_max = obj.keep_within.get(name)
        if d_max is None:
            continue
        o = np.asarray(obj.position, dtype=float)
        for k in range(1, N + 1):
            e = o - X[k, 0:2].T
            b.constraint(ca.dot(e, e), -np.inf, d_max**2)
    for cam in problem.object_cameras(name):
        o = np.asarray(problem.object(cam.target).position, dtype=float)
        for k in range(1, N + 1):
            n_plus, n_minus = cone_normal_components(X[k, 2], cam.phi_rad, cam.alpha_rad, xp=ca)
            e = o - X[k, 0:2].T
            b.constraint(
                ca.vertcat(n_plus[0] * e[0] + n_plus[1] * e[1], n_minus[0] * e[0] + n_minus[1] * e[1]),
                -np.inf, 0.0,
            )


def _tracking_cost(mpc: MpcSettings, X: ca.SX, U: ca.SX, Theta: ca.SX | None) -> ca.SX:
    """Sum over knots 1..N of (21) (with Theta) or of the nu and u parts of (17) (without)."""
    P, W, R = (ca.DM(v).T for v in (mpc.P, mpc.W, mpc.R))  # row vectors, like X[k, :]
    cost = 0
    for k in range(mpc.N):
        x = X[k + 1, :]
        nu = x[3:6]
        cost += ca.sum2(W * nu**2) + ca.sum2(R * U[k, :] ** 2)
        if Theta is not None:
            cost += ca.sum2(P * (x[0:3] - Theta[k, :]) ** 2)
    return cost


def local_problem(problem: DockingProblem, name: str) -> Nlp:
    """The local problem (25)-(26) of agent ``name``.

    Decision blocks: ``U`` (N, 3), ``X`` (N, 6; knots 1..N), ``Theta`` (N, 3).
    Parameter blocks: ``x0`` (1, 6), ``c_pos`` (N, 2) — the summed lambda^T A
    of (24), multiplying the position at knots 1..N — and ``c_theta`` (N, 3) —
    the signed sum of mu multiplying Theta.
    """
    b = _Builder()
    mpc = problem.mpc
    x0 = b.parameter("x0", 1, NX)
    c_pos = b.parameter("c_pos", mpc.N, 2)
    c_theta = b.parameter("c_theta", mpc.N, 3)
    # Keep the decision order U, X, Theta: backends rely on the layout, not the order.
    U, X = _shooting(b, problem, name, x0.T)
    Theta = b.variable("Theta", mpc.N, 3)
    cost = _tracking_cost(mpc, X, U, Theta)
    cost += ca.sum1(ca.sum2(c_pos * X[1:, 0:2])) + ca.sum1(ca.sum2(c_theta * Theta))
    nlp = b.build(cost)
    # Expose the vehicle's own blocks under plain names as well.
    nlp.layout["U"] = nlp.layout[f"{name}.U"]
    nlp.layout["X"] = nlp.layout[f"{name}.X"]
    return nlp


def centralized_problem(problem: DockingProblem) -> Nlp:
    """The centralized MPC (18): Laplacian pose cost (17) and hard LOS constraints.

    Parameter block ``x0`` is (n, 6) in the order of ``problem.vehicles``.
    """
    b = _Builder()
    mpc = problem.mpc
    names = problem.names
    x0 = b.parameter("x0", len(names), NX)
    trajectories = {}
    cost = 0
    for idx, name in enumerate(names):
        U, X = _shooting(b, problem, name, x0[idx, :].T)
        trajectories[name] = X
        cost += _tracking_cost(mpc, X, U, None)
    P = ca.DM(mpc.P)
    for i, j in problem.edges:
        d = trajectories[i][1:, 0:3] - trajectories[j][1:, 0:3]
        cost += ca.mtimes(ca.sum1(d**2), P)  # eta^T (L kron P) eta = sum over edges
    for cam in problem.inter_vehicle_cameras():
        Xi, Xj = trajectories[cam.vehicle], trajectories[cam.target]
        for k in range(1, mpc.N + 1):
            n_plus, n_minus = cone_normal_components(Xi[k, 2], cam.phi_rad, cam.alpha_rad, xp=ca)
            e = (Xj[k, 0:2] - Xi[k, 0:2]).T
            b.constraint(
                ca.vertcat(n_plus[0] * e[0] + n_plus[1] * e[1], n_minus[0] * e[0] + n_minus[1] * e[1]),
                -np.inf, 0.0,
            )
    return b.build(cost)
