"""The problem as the Newton-KKT backend sees it: sizes, index maps, bounds and derivatives, as data.

The description layer (acados' ``ocp_nlp`` dims and structure): what the
reduced local problem is and whether it has the stage structure the Riccati
path needs. Nothing here generates code or solves for numbers; the code
generation (:mod:`.riccati`, :mod:`.sensitivity`, :mod:`.general`) reads these
objects.

Exact reduction: the consensus sequence Theta enters the local problem only
through ``P (eta - Theta)^2 + c_theta Theta`` and is unconstrained, so its
stationarity is solved in closed form, ``Theta = eta - c_theta / (2 P)``. The
backend works on the remaining variables ``y = (u_0, x_1, u_1, x_2, ...)``;
the reduced problem has the same multipliers for the remaining constraints.
"""

from __future__ import annotations

from dataclasses import dataclass

import casadi as ca
import numpy as np

from controllers.errors import ControllerConfigError
from controllers.ocp import Nlp

#: Weight c of the primal-dual active-set rule ``active <=> lambda + c * (g - bound)`` beyond the bound.
ACTIVE_SET_WEIGHT = 1.0


@dataclass(frozen=True)
class ReducedProblem:
    """The local problem in the reduced variables ``y`` (Theta eliminated), with its derivatives.

    Attributes
    ----------
    nlp : Nlp
        The problem as stated by :func:`controllers.ocp.local_problem`.
    N, nu, nx : int
        Horizon, inputs and states per knot.
    ny, ng, nb, n_p, nw : int
        Sizes of ``y``, of ``g``, of the bounded entries of ``y``, of ``p`` and of the Nlp's ``w``.
    nd : int
        Number of dynamics rows: the first ``nd`` rows of ``g`` (``ocp._shooting`` states them first).
    ymap : ndarray
        Index into ``w`` of each entry of ``y``.
    ib, lby, uby : ndarray
        Positions in ``y`` of the bounded entries, and their bounds.
    lbg, ubg : ndarray
        Bounds of ``g``.
    eq : ndarray of bool
        Rows of ``g`` that are equalities.
    obj : ndarray of bool
        Inequality rows of ``g`` (the object constraints; no dynamics row).
    iu_y, ix_y : list of list of int
        Positions of u_k and of x_{k+1} in ``y``, per knot k.
    u_pos : ndarray
        All input positions in ``y``, knot by knot.
    lbu, ubu : ndarray
        Bounds of the inputs, in ``u_pos`` order.
    y, p, lam_g : SX
        Symbols of the reduced variables, the parameters (the Nlp's) and the multipliers of ``g``.
    w_of : Function
        ``(y, p) -> w``: the Nlp's decision vector, Theta from its closed form.
    f, g : SX
        Objective and constraints in ``(y, p)``.
    J, H, grad_f : SX
        Jacobian of ``g``, Hessian of the Lagrangian ``f + lam_g' g`` and gradient of ``f``, in ``y``.
    """

    nlp: Nlp
    N: int
    nu: int
    nx: int
    ny: int
    ng: int
    nb: int
    n_p: int
    nw: int
    nd: int
    ymap: np.ndarray
    ib: np.ndarray
    lby: np.ndarray
    uby: np.ndarray
    lbg: np.ndarray
    ubg: np.ndarray
    eq: np.ndarray
    obj: np.ndarray
    iu_y: list
    ix_y: list
    u_pos: np.ndarray
    lbu: np.ndarray
    ubu: np.ndarray
    y: ca.SX
    p: ca.SX
    lam_g: ca.SX
    w_of: ca.Function
    f: ca.SX
    g: ca.SX
    J: ca.SX
    H: ca.SX
    grad_f: ca.SX

    @property
    def cache_tag(self) -> str:
        """The name this problem shape's generated code is cached under (with a suffix per function)."""
        return f"newton_kkt_{self.ny}_{self.ng}_{self.nb}"


@dataclass(frozen=True)
class StageStructure:
    """A reduced problem with the stage structure of the Riccati path, and its object rows by knot.

    ``obj_rows[k]`` lists the inequality rows of ``g`` on the state x_{k+1}
    (each touches only that state); ``mo`` is the most rows any knot has.
    """

    problem: ReducedProblem
    obj_rows: list

    @property
    def mo(self) -> int:
        """Object rows per stage (knots with fewer are padded to it)."""
        return max((len(r) for r in self.obj_rows), default=0)

    def multiplier_gather(self) -> np.ndarray:
        """Position of each row of ``g`` in the stage-ordered multipliers ``[dynamics rows; object rows by stage]``.

        A Riccati sweep returns the object rows' multipliers as ``mo`` per
        stage; indexing that vector with this array puts them in the Nlp's row order.
        """
        prob, mo = self.problem, self.mo
        gather = np.zeros(prob.ng, dtype=int)
        gather[:prob.nd] = np.arange(prob.nd)
        for k in range(prob.N):
            for r, j in enumerate(self.obj_rows[k]):
                gather[j] = prob.nd + k * mo + r
        return gather


def reduced_problem(nlp: Nlp) -> ReducedProblem:
    """The local problem ``nlp`` (blocks U, X, Theta) in the reduced variables ``y``, with its derivatives.

    Raises
    ------
    ControllerConfigError
        If Theta has bounds (its closed form would not hold).
    """
    su, (N, nu) = nlp.layout["U"]
    sx, (_, nx) = nlp.layout["X"]
    st, _ = nlp.layout["Theta"]
    nw = nlp.w.shape[0]
    th = np.arange(nw)[st]
    if np.any(np.isfinite(nlp.lbw[th])) or np.any(np.isfinite(nlp.ubw[th])):
        raise ControllerConfigError("newton_kkt: Theta must be unbounded")
    # Reduced variables y, stage-wise: u_0, x_1, u_1, x_2, ... (indices into w).
    iu = np.arange(nw)[su].reshape(N, nu)
    ix = np.arange(nw)[sx].reshape(N, nx)
    ymap = np.concatenate([np.concatenate([iu[k], ix[k]]) for k in range(N)])
    ny, ng = ymap.size, nlp.g.shape[0]
    y = ca.SX.sym("y", ny)
    w = _w_of_reduced(nlp, y, ymap, ix[:, :3].ravel(), th, N)
    w_of = ca.Function("w_of", [y, nlp.p], [w])
    f = ca.substitute(nlp.f, nlp.w, w)
    g = ca.substitute(nlp.g, nlp.w, w)
    # Bounded reduced variables.
    lby, uby = nlp.lbw[ymap], nlp.ubw[ymap]
    ib = np.flatnonzero(np.isfinite(lby) | np.isfinite(uby))
    lbg, ubg = nlp.lbg.copy(), nlp.ubg.copy()
    eq = lbg == ubg
    lam_g = ca.SX.sym("lam_g", ng)
    J = ca.jacobian(g, y)
    H = ca.hessian(f + ca.dot(lam_g, g), y)[0]
    grad_f = ca.gradient(f, y)
    iu_y = [list(range((nu + nx) * k, (nu + nx) * k + nu)) for k in range(N)]
    ix_y = [list(range((nu + nx) * k + nu, (nu + nx) * (k + 1))) for k in range(N)]
    u_pos = np.concatenate(iu_y)
    nd = nx * N  # dynamics rows come first (ocp._shooting)
    obj = ~eq
    obj[:nd] = False
    return ReducedProblem(
        nlp=nlp, N=N, nu=nu, nx=nx, ny=ny, ng=ng, nb=ib.size, n_p=nlp.p.shape[0], nw=nw, nd=nd, ymap=ymap,
        ib=ib, lby=lby[ib], uby=uby[ib], lbg=lbg, ubg=ubg, eq=eq, obj=obj, iu_y=iu_y, ix_y=ix_y, u_pos=u_pos,
        lbu=lby[u_pos], ubu=uby[u_pos], y=y, p=nlp.p, lam_g=lam_g, w_of=w_of, f=f, g=g, J=J, H=H, grad_f=grad_f)


def _w_of_reduced(nlp: Nlp, y: ca.SX, ymap: np.ndarray, eta_idx: np.ndarray, theta_idx: np.ndarray,
                  N: int) -> ca.SX:
    """The Nlp's ``w`` in ``(y, p)``: ``y`` where it came from, Theta = eta - c_theta / (2 P) at its own place.

    ``eta_idx`` are the positions in ``w`` of the knots' poses (x, y, psi),
    knot by knot over the ``N`` knots; ``theta_idx`` those of Theta.
    """
    P = np.asarray(pose_weight(nlp), dtype=float)
    sct, _ = nlp.param_layout["c_theta"]
    c_theta = ca.reshape(nlp.p[sct], 3, N)  # columns = knots (blocks are row-major)
    eta = ca.reshape(ca.vertcat(*[y[ymap.tolist().index(i)] for i in eta_idx]), 3, N)
    theta = eta - c_theta / (2 * ca.DM(P))
    w = ca.SX.zeros(nlp.w.shape[0])
    for j, i in enumerate(ymap):
        w[int(i)] = y[j]
    for j, i in enumerate(theta_idx):
        w[int(i)] = ca.vec(theta)[j]
    return w


def pose_weight(nlp: Nlp) -> np.ndarray:
    """P of (21), read back from the objective: d^2 f / d Theta^2 / 2 at the first knot."""
    st, _ = nlp.layout["Theta"]
    th = nlp.w[st][:3]
    H = ca.Function("h", [nlp.w, nlp.p], [ca.diag(ca.hessian(nlp.f, th)[0])])
    return np.asarray(H(np.zeros(nlp.w.shape[0]), np.zeros(nlp.p.shape[0]))).ravel() / 2.0


def stage_structure(problem: ReducedProblem) -> StageStructure | None:
    """``problem``'s stage structure, or None if the Riccati path cannot take it.

    It can where every bound is on an input, the Lagrangian Hessian couples
    only (x_k, u_k), the dynamics rows are ``x+ = F(x, u)`` and every other
    row touches the state of one knot only.
    """
    if not (bool(np.all(np.isin(problem.ib, problem.u_pos)))
            and block_structured(problem.H, problem.J, problem.N, problem.nu, problem.nx, problem.ng)):
        return None
    # Object rows by knot: row j constrains x_{k+1} (its Jacobian touches only that state).
    obj_idx = np.flatnonzero(problem.obj)
    knot = row_knots(problem.J, problem.N, problem.nu, problem.nx)
    return StageStructure(problem, [[int(j) for j in obj_idx if knot[j] == k] for k in range(problem.N)])


def row_knots(J: ca.SX, N: int, nu: int, nx: int) -> np.ndarray:
    """Stage of each constraint row: the largest knot of the variables it touches (u_k -> k, x_{k+1} -> k)."""
    knot_y = np.repeat(np.arange(N), nu + nx)
    rows, cols = J.sparsity().get_triplet()
    out = np.zeros(J.shape[0], dtype=int)
    np.maximum.at(out, np.asarray(rows, dtype=int), knot_y[np.asarray(cols, dtype=int)])
    return out


def block_structured(H: ca.SX, J: ca.SX, N: int, nu: int, nx: int, ng: int) -> bool:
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
