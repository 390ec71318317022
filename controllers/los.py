"""Line-of-sight geometry: the cone normals (13), constraint matrices (22)-(23), bearings.

Works on numpy arrays (for duals and metrics) and on CasADi expressions (for
the hard object constraints inside an OCP): only ``sin``/``cos`` and products
are used, taken from the module passed as ``xp``.
"""

from __future__ import annotations

import numpy as np


def cone_normals(heading, phi, alpha):
    """Normals ``n+`` and ``n-`` of (13) for a camera at ``xi = heading + phi``, as numpy arrays.

    A relative position ``e`` (target minus camera, N-E) is inside the cone
    when ``n+ . e <= 0`` and ``n- . e <= 0``.

    Parameters
    ----------
    heading : float or array
        Vehicle heading psi [rad] (array: one per knot).
    phi, alpha : float
        Camera mount angle and half-angle [rad].

    Returns
    -------
    (n_plus, n_minus) : tuple of ndarray
        Each of shape ``(..., 2)``. :func:`cone_normal_components` gives the
        components unstacked, for CasADi expressions too.
    """
    n_plus, n_minus = cone_normal_components(np.asarray(heading, dtype=float), phi, alpha)
    return np.stack(n_plus, axis=-1), np.stack(n_minus, axis=-1)


def cone_normal_components(heading, phi, alpha, xp=np, margin=None):
    """``((n+_N, n+_E), (n-_N, n-_E))`` of (13), unstacked, for numpy arrays or CasADi expressions alike.

    The normals are at ``heading + phi +- alpha``; by the angle-sum identities
    only ``sin`` and ``cos`` of the heading are evaluated (two trigonometric
    calls per knot instead of four).

    ``margin`` [rad] (a number or an expression of ``xp``) tightens the cone:
    the normals are those of the half-angle ``alpha - margin``, so ``n . e <= 0``
    keeps the target ``margin`` inside the cone (robust-MPC constraint
    tightening). ``None`` (the default) is the cone as declared, with its sines
    and cosines computed once as numbers.
    """
    c, s = xp.cos(heading), xp.sin(heading)
    if margin is None:
        cp, sp = np.cos(phi + alpha), np.sin(phi + alpha)
        cm, sm = np.cos(phi - alpha), np.sin(phi - alpha)
    else:
        cp, sp = xp.cos(phi + alpha - margin), xp.sin(phi + alpha - margin)
        cm, sm = xp.cos(phi - alpha + margin), xp.sin(phi - alpha + margin)
    return (-(s * cp + c * sp), c * cp - s * sp), (s * cm + c * sm, -(c * cm - s * sm))


def constraint_matrices(headings: np.ndarray, phi: float, alpha: float) -> np.ndarray:
    """A_{ij,k} of (23) along a trajectory: shape ``(K, 2, 2)``, rows n+ and n-.

    ``A[k] @ (p_j[k] - p_i[k]) <= 0`` is the LOS constraint at knot k.
    """
    n_plus, n_minus = cone_normals(headings, phi, alpha)
    return np.stack([n_plus, n_minus], axis=-2)


def bearing(observer_pose: np.ndarray, target_position: np.ndarray, phi: float) -> np.ndarray:
    """Bearing of the target off the camera axis [rad], wrapped to (-pi, pi].

    Parameters
    ----------
    observer_pose : array, shape (..., 3)
        N, E, psi of the observing vehicle.
    target_position : array, shape (..., 2)
        N, E of what the camera looks at.
    phi : float
        Camera mount angle [rad].
    """
    pose = np.asarray(observer_pose, dtype=float)
    tgt = np.asarray(target_position, dtype=float)
    d = tgt - pose[..., :2]
    angle = np.arctan2(d[..., 1], d[..., 0]) - (pose[..., 2] + phi)
    return np.angle(np.exp(1j * angle))
