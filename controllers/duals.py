"""Dual variables and their updates, eqs. (27) and (28).

Each agent keeps its own copy of every dual on its edges and updates it from
its own solution and the newest trajectories its neighbours sent. With an ideal
link both ends of an edge hold the same numbers; with a lossy one they drift
apart, which is one of the effects a campaign measures.
"""

from __future__ import annotations

import numpy as np

from controllers.los import constraint_matrices


def update_los_dual(
    lam: np.ndarray,
    kappa: float,
    observer_headings: np.ndarray,
    observer_positions: np.ndarray,
    target_positions: np.ndarray,
    phi: float,
    alpha: float,
) -> np.ndarray:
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

    Returns
    -------
    array, shape (K, 2)
        The new multipliers.
    """
    A = constraint_matrices(observer_headings, phi, alpha)
    violation = np.einsum("kab,kb->ka", A, target_positions - observer_positions)
    return np.maximum(0.0, lam + kappa * violation)


def update_consensus_dual(mu: np.ndarray, gamma: float, theta_from: np.ndarray, theta_to: np.ndarray) -> np.ndarray:
    """Subgradient step (28) for edge (from -> to): ``mu <- mu + gamma (theta_from - theta_to)``."""
    return mu + gamma * (theta_from - theta_to)


def los_linear_cost(lam: np.ndarray, observer_headings: np.ndarray, phi: float, alpha: float) -> np.ndarray:
    """Per-knot coefficient ``lambda^T A`` (shape (K, 2)) of the LOS dual term in (24).

    The target vehicle adds ``+lambda^T A p`` to its cost, the observer ``-lambda^T A p``.
    """
    A = constraint_matrices(observer_headings, phi, alpha)
    return np.einsum("ka,kab->kb", lam, A)
