"""Where each quantity sits in the flat input and output buffers of the Riccati path's generated functions.

Every generated function has one flat input and one flat output (called
through ctypes on preallocated buffers, :mod:`controllers.codegen`); the
runtime reads and writes them by these slices and offsets, computed once per
problem shape from its sizes.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from controllers.backends.newton_kkt.blocks import column_size, factor_blocks
from controllers.backends.newton_kkt.description import StageStructure


@dataclass(frozen=True)
class NewtonBuffers:
    """The Newton step's buffers.

    Input ``[y, lam_g, p, m_u, t_u, a_g, t_g]`` (the iterate, the parameters,
    the active set); output ``[y, lam_g, lam_u, g, f, err, checksum, next
    (m_u, t_u, a_g, t_g), w]`` at the new point, followed by the factor blocks
    in the step's variant with factors. ``y``, ``lam_g`` and ``y_lam_g`` are
    the same slices of input and output.
    """

    n_in: int
    n_out: int
    n_factors: int
    y: slice
    lam_g: slice
    y_lam_g: slice
    p: slice
    masks: slice
    m_u: slice
    t_u: slice
    a_g: slice
    t_g: slice
    state: slice
    objective: int
    error: int
    checksum: int
    next_masks: slice
    w: slice


@dataclass(frozen=True)
class SensitivityBuffers:
    """The sensitivity step's buffers.

    Input ``[factors, p, p_prev, y, lam_g, lam_u]``: it is the tail of the
    output buffer of the Newton step with factors, from the factors on, so the
    factors are read in place. Output ``[p, y, lam_g, lam_u, f, checksum, max
    move, w]``; its ``(p, y, lam_g, lam_u)`` (``out_carry``) is the next call's
    ``(p_prev, y, lam_g, lam_u)`` (``carry``): one copy. ``out_state`` is the
    moved ``(y, lam_g, lam_u)``, in the Newton step's state order.
    """

    n_in: int
    n_out: int
    p: slice
    p_prev: slice
    state: slice
    carry: slice
    out_carry: slice
    out_state: slice
    out_lam_g: slice
    out_objective: int
    out_checksum: int
    out_step: int
    out_w: slice


@dataclass(frozen=True)
class ResidualBuffers:
    """The residual function's buffers: input ``[y, lam_g, lam_u, p]``, output ``[err, checksum, next masks]``."""

    n_in: int
    n_out: int
    point: slice
    p: slice
    error: int
    checksum: int
    next_masks: slice


@dataclass(frozen=True)
class BufferLayout:
    """The buffers of the Newton step, the sensitivity step and the residual function; ``x0``: where x0 is in ``p``."""

    newton: NewtonBuffers
    sensitivity: SensitivityBuffers
    residual: ResidualBuffers
    x0: slice

    @classmethod
    def of(cls, stages: StageStructure) -> BufferLayout:
        """The layout of ``stages``' generated functions (:mod:`.riccati`, :mod:`.sensitivity`)."""
        prob = stages.problem
        ny, ng, n_p, nuN = prob.ny, prob.ng, prob.n_p, prob.N * prob.nu
        n_state = ny + ng + nuN
        n_masks = 2 * nuN + 2 * ng
        blocks_b, blocks_f = factor_blocks(prob.nx, prob.nu, stages.mo)
        n_factors = prob.N * (column_size(blocks_b) + column_size(blocks_f))
        return cls(_newton(ny, ng, n_p, nuN, prob.nw, n_factors), _sensitivity(n_state, n_p, ny, ng, prob.nw, n_factors),
                   _residual(n_state, n_p, n_masks), prob.nlp.param_layout["x0"][0])


def _consecutive(*sizes: int) -> list[slice]:
    """Slices of consecutive pieces of the given sizes."""
    o = np.cumsum([0, *sizes])
    return [slice(int(o[i]), int(o[i + 1])) for i in range(len(sizes))]


def _newton(ny: int, ng: int, n_p: int, nuN: int, nw: int, n_factors: int) -> NewtonBuffers:
    y, lam_g, p, m_u, t_u, a_g, t_g = _consecutive(ny, ng, n_p, nuN, nuN, ng, ng)
    _, _, lam_u, _, f, err, checksum, next_masks, w = _consecutive(ny, ng, nuN, ng, 1, 1, 1, 2 * nuN + 2 * ng, nw)
    return NewtonBuffers(
        n_in=t_g.stop, n_out=w.stop, n_factors=n_factors, y=y, lam_g=lam_g, y_lam_g=slice(0, lam_g.stop), p=p,
        masks=slice(m_u.start, t_g.stop), m_u=m_u, t_u=t_u, a_g=a_g, t_g=t_g, state=slice(0, lam_u.stop),
        objective=f.start, error=err.start, checksum=checksum.start, next_masks=next_masks, w=w)


def _sensitivity(n_state: int, n_p: int, ny: int, ng: int, nw: int, n_factors: int) -> SensitivityBuffers:
    _, p, p_prev, state = _consecutive(n_factors, n_p, n_p, n_state)
    out_p, out_state, f, checksum, step, w = _consecutive(n_p, n_state, 1, 1, 1, nw)
    return SensitivityBuffers(
        n_in=state.stop, n_out=w.stop, p=p, p_prev=p_prev, state=state, carry=slice(p_prev.start, state.stop),
        out_carry=slice(0, out_state.stop), out_state=out_state, out_lam_g=slice(out_state.start + ny, out_state.start + ny + ng),
        out_objective=f.start, out_checksum=checksum.start, out_step=step.start, out_w=w)


def _residual(n_state: int, n_p: int, n_masks: int) -> ResidualBuffers:
    point, p = _consecutive(n_state, n_p)
    return ResidualBuffers(n_in=p.stop, n_out=2 + n_masks, point=point, p=p, error=0, checksum=1,
                           next_masks=slice(2, 2 + n_masks))
