"""The KKT error and the next active-set prediction, as CasADi expressions (what the generated step ends with).

The stopping test is the max of the scaled stationarity, the infeasibility and
the complementarity, as IPOPT scales them; the active set of the next
iteration is predicted by the primal-dual rule ``lambda + c (g - bound)``
beyond the bound (a semismooth Newton method for the complementarity
conditions).
"""

from __future__ import annotations

from functools import reduce

import casadi as ca
import numpy as np

from controllers.backends.newton_kkt.description import (
    ACTIVE_SET_WEIGHT,
    ReducedProblem,
)


def kkt_terms(problem: ReducedProblem, yu, lam_g, lam_u, g):
    """Per row of g and per input: infeasibility + complementarity error and the next active-set masks.

    ``yu`` are the inputs (in ``problem.u_pos`` order) with bound multipliers
    ``lam_u``; ``g`` the constraints with multipliers ``lam_g``. Returns
    ``(row_err, a_next, t_next, in_err, m_next, tu_next)``, lists of
    scalars: a row is predicted active (``a_next`` 1, target ``t_next``) by
    the primal-dual rule ``lambda + c (g - bound)`` beyond the bound; an input
    is free (``m_next`` 1) unless the rule fixes it at ``tu_next``.
    """
    c = ACTIVE_SET_WEIGHT
    lbu, ubu = problem.lbu, problem.ubu
    row_err, a_next, t_next = [], [], []
    for j in range(problem.ng):
        lb, ub, gj, lj = problem.lbg[j], problem.ubg[j], g[j], lam_g[j]
        if problem.eq[j]:
            row_err.append(ca.fabs(gj - lb))
            a_next.append(ca.SX(1.0))
            t_next.append(ca.SX(lb))
            continue
        up = lj + c * (gj - ub) > 0 if np.isfinite(ub) else ca.SX(0)
        lo = lj + c * (gj - lb) < 0 if np.isfinite(lb) else ca.SX(0)
        a_next.append(ca.logic_or(up, lo))
        t_next.append(ca.if_else(up, ub if np.isfinite(ub) else 0.0, lb if np.isfinite(lb) else 0.0))
        row_err.append(fmax_all(side_errors(gj, lj, lb, ub)))
    in_err, m_next, tu_next = [], [], []
    for i in range(yu.shape[0]):
        lb, ub, ui, li = lbu[i], ubu[i], yu[i], lam_u[i]
        up = li + c * (ui - ub) > 0 if np.isfinite(ub) else ca.SX(0)
        lo = li + c * (ui - lb) < 0 if np.isfinite(lb) else ca.SX(0)
        m_next.append(1 - ca.logic_or(up, lo))
        tu_next.append(ca.if_else(up, ub if np.isfinite(ub) else 0.0, lb if np.isfinite(lb) else 0.0))
        in_err.append(fmax_all(side_errors(ui, li, lb, ub)))
    return row_err, a_next, t_next, in_err, m_next, tu_next


def side_errors(v, lam, lb: float, ub: float) -> list:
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


def dual_scale(lam_g, ng: int):
    """IPOPT's scaling of the dual infeasibility: s_d = max(1, mean |lambda| / 100)."""
    return ca.fmax(1.0, ca.sum1(ca.fabs(lam_g)) / max(ng, 1) / 100.0)


def fmax_all(terms: list):
    """The largest of ``terms`` (a left fold of ``fmax``)."""
    return reduce(ca.fmax, terms)
