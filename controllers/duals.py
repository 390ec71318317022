"""Dual variables and their updates, eqs. (27) and (28).

Each agent keeps its own copy of every dual on its edges and updates it from
its own solution and the newest trajectories its neighbours sent. With an ideal
link both ends of an edge hold the same numbers; with a lossy one they drift
apart, which is one of the effects a campaign measures.
"""

from __future__ import annotations

import casadi as ca
import numpy as np

from controllers.los import cone_normal_components

# Every function here takes ``xp=numpy`` (arrays, the reference used by tests and
# reports) or ``xp=casadi`` (SX matrices, compiled into the agent's per-round
# function): one statement of the dual algebra for both.


def update_los_dual(
    lam,
    kappa: float,
    observer_headings,
    observer_positions,
    target_positions,
    phi: float,
    alpha: float,
    xp=np,
    margin=None,
):
    """Projected subgradient step (27) for the LOS dual of one camera.

    ``lambda <- max(0, lambda + kappa * A (p_target - p_observer))``, knot by
    knot. The paper writes the projection on the step; projecting the result
    onto the non-negative orthant is the projected subgradient method of
    Bertsekas [3] that it cites, and keeps lambda a valid multiplier.

    Parameters
    ----------
    lam : array, shape (K, 2)
        Current multipliers (n+ row, n- row) per knot.
    kappa : float
        Step size.
    observer_headings : array, shape (K,)
        Heading of the camera's vehicle along its latest trajectory (A is evaluated there).
    observer_positions, target_positions : array, shape (K, 2)
        Positions along the latest trajectories.
    phi, alpha : float
        Camera mount angle and half-angle [rad].
    xp : module
        ``numpy`` or ``casadi``.
    margin : float or expression, optional
        Tightening of the cone [rad]: the step prices the cone of half-angle
        ``alpha - margin`` (:func:`controllers.los.cone_normal_components`).

    Returns
    -------
    array, shape (K, 2)
        The new multipliers.
    """
    (pn, pe), (mn, me) = cone_normal_components(observer_headings, phi, alpha, xp, margin)
    e_n = target_positions[:, 0] - observer_positions[:, 0]
    e_e = target_positions[:, 1] - observer_positions[:, 1]
    violation = _columns([pn * e_n + pe * e_e, mn * e_n + me * e_e], xp)
    step = lam + kappa * violation
    return np.maximum(0.0, step) if xp is np else ca.fmax(0.0, step)


def update_consensus_dual(mu, gamma: float, theta_from, theta_to):
    """Subgradient step (28) for edge (from -> to): ``mu <- mu + gamma (theta_from - theta_to)``."""
    return mu + gamma * (theta_from - theta_to)


def los_linear_cost(lam, observer_headings, phi: float, alpha: float, xp=np, margin=None):
    """Per-knot coefficient ``lambda^T A`` (shape (K, 2)) of the LOS dual term in (24).

    The target vehicle adds ``+lambda^T A p`` to its cost, the observer ``-lambda^T A p``.
    With ``margin`` [rad], ``A`` is that of the tightened cone (as in :func:`update_los_dual`).
    """
    (pn, pe), (mn, me) = cone_normal_components(observer_headings, phi, alpha, xp, margin)
    return _columns([lam[:, 0] * pn + lam[:, 1] * mn, lam[:, 0] * pe + lam[:, 1] * me], xp)


def _columns(columns: list, xp):
    return np.stack(columns, axis=-1) if xp is np else ca.horzcat(*columns)
