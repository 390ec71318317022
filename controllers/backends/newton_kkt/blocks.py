"""Named blocks of a stage's column, and the columns the Riccati sweeps hand between functions.

A stage function of the generated code reads and writes flat columns; these
helpers give the blocks of such a column names and shapes. The factor blocks
(:func:`factor_blocks`) are the interface between the Newton step, which
writes them, and the sensitivity step, which reads them.
"""

from __future__ import annotations

import casadi as ca
import numpy as np


def pack(blocks: list, values: dict):
    """One column of the matrices ``values[name]``, vectorized in the order of ``blocks``."""
    return ca.vertcat(*[ca.vec(values[name]) for name, _ in blocks])


def unpack(blocks: list, column) -> dict:
    """The matrices of ``column`` by name: the inverse of :func:`pack` for ``blocks`` of ``(name, (rows, cols))``."""
    out, o = {}, 0
    for name, (r, c) in blocks:
        out[name] = ca.reshape(column[o:o + r * c], r, c)
        o += r * c
    return out


def column_size(blocks: list) -> int:
    """Length of the column of ``blocks``."""
    return sum(r * c for _, (r, c) in blocks)


def factor_blocks(nx: int, nu: int, mo: int) -> tuple[list, list]:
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


def step_unstacked(columns, nu: int, nx: int, mo: int, gather: np.ndarray):
    """``(dy, lam_g, lam_u)`` from a forward sweep's per-stage columns ``(du, dx+, lam, nu, lu)``.

    ``lam_g`` in the Nlp's row order (``gather``: dynamics rows, then object
    rows; :meth:`~.description.StageStructure.multiplier_gather`).
    """
    dy = ca.vec(columns[:nu + nx, :])
    lam_dyn = ca.vec(columns[nu + nx:nu + 2 * nx, :])
    lam_obj = ca.vec(columns[nu + 2 * nx:nu + 2 * nx + mo, :]) if mo else ca.MX(0, 1)
    return dy, ca.vertcat(lam_dyn, lam_obj)[gather.tolist()], ca.vec(columns[nu + 2 * nx + mo:, :])
