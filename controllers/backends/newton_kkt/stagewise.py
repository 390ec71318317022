"""Horizon-long SX computations as one stage function ``map``-ped over the knots (as acados generates its stage functions).

The generated C is then about one stage long instead of N, which keeps it in
the instruction cache between Python calls and compiles in a fraction of the
time.
"""

from __future__ import annotations

from dataclasses import dataclass

import casadi as ca
import numpy as np


@dataclass(frozen=True)
class _Horizon:
    """A horizon-long computation split by stage.

    ``exprs[k]`` is stage k's part, in the symbols of ``groups`` (SX
    vectors); ``idx[k][gi]`` are the positions in ``groups[gi]`` of the
    symbols stage k's part uses, sorted.
    """

    name: str
    exprs: list
    groups: list
    idx: list

    @property
    def reference(self) -> int:
        """The stage whose expression becomes the stage function (the middle one: no boundary effects)."""
        return len(self.exprs) // 2


def stagewise(name: str, exprs: list, groups: list, args: list):
    """``vertcat(*exprs)`` evaluated at ``args``, with one stage function mapped over the horizon.

    Parameters
    ----------
    name : str
        Prefix of the generated functions' names.
    exprs : list of SX
        ``exprs[k]`` is stage k's part of a horizon-long SX computation, in
        the symbols of ``groups``.
    groups : list of SX
        The symbol vectors the expressions depend on.
    args : list of MX
        The values to substitute, group by group.

    Returns
    -------
    (MX, int)
        The stacked stage results, and how many stages the mapped function computes.

    Notes
    -----
    Stages whose expression has the structure of a reference stage -- the
    same size and the same number of symbols from each group, taken in index
    order, and the same numbers at a random point -- become one SX function
    evaluated by a ``map`` loop; the others stay straight-line.
    """
    horizon = _Horizon(name, exprs, groups, _symbol_indices(exprs, groups))
    ref = horizon.reference
    # (dense: a sparse stage column would be densified again, element by element, where it is used)
    stage = ca.Function(f"{name}_stage", [ca.vertcat(*[grp[i] for i in horizon.idx[ref][gi]]) if horizon.idx[ref][gi]
                                          else ca.SX(0, 1) for gi, grp in enumerate(groups)], [ca.densify(exprs[ref])])
    mapped = _stages_like_reference(horizon, stage)
    rest = [k for k in range(len(exprs)) if k not in mapped]
    column = {}  # stage -> ("map", column of the mapped block) or ("rest", slice of the rest vector)
    mapped_out = rest_out = None
    if mapped:
        mapped_out = _mapped(horizon, stage, mapped, args)
        column.update({k: ("map", j) for j, k in enumerate(mapped)})
    if rest:
        rest_out = ca.Function(f"{name}_rest", groups, [ca.densify(ca.vertcat(*[exprs[k] for k in rest]))])(*args)
        o = 0
        for k in rest:
            column[k] = ("rest", slice(o, o + exprs[k].shape[0]))
            o += exprs[k].shape[0]
    return _in_stage_order(column, mapped_out, rest_out, len(exprs)), len(mapped)


def _symbol_indices(exprs: list, groups: list) -> list:
    """For each expression, the sorted positions of its symbols in each group."""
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

    return [symbols_of(e) for e in exprs]


def _stages_like_reference(horizon: _Horizon, stage: ca.Function) -> list[int]:
    """The stages the reference ``stage`` function computes: same signature, same numbers at a random point.

    A stage that fails the test stays straight-line.
    """
    exprs, groups, idx = horizon.exprs, horizon.groups, horizon.idx
    n, ref = len(exprs), horizon.reference
    sig = [(exprs[k].shape[0], tuple(len(v) for v in idx[k])) for k in range(n)]
    cands = [k for k in range(n) if sig[k] == sig[ref]]
    rng = np.random.default_rng(0)
    vals = [rng.uniform(-1.0, 1.0, grp.numel()) for grp in groups]
    whole = np.asarray(ca.Function(f"{horizon.name}_check", groups, [ca.vertcat(*exprs)])(*vals)).ravel()
    offsets = np.cumsum([0] + [exprs[k].shape[0] for k in range(n)])
    mapped = []
    for k in cands:
        got = np.asarray(stage(*[vals[gi][idx[k][gi]] for gi in range(len(groups))])).ravel()
        want = whole[offsets[k]:offsets[k + 1]]
        if np.allclose(got, want, rtol=1e-12, atol=1e-12):
            mapped.append(k)
    return mapped


def _mapped(horizon: _Horizon, stage: ca.Function, mapped: list[int], args: list):
    """``stage`` evaluated by a ``map`` loop over the ``mapped`` stages: one column per stage."""
    idx, ref = horizon.idx, horizon.reference
    ins = []
    for gi, a in enumerate(args):
        m = len(idx[ref][gi])
        flat = [i for k in mapped for i in idx[k][gi]]
        ins.append(ca.reshape(a[flat], m, len(mapped)) if m else ca.MX(0, len(mapped)))
    return stage.map(len(mapped))(*ins)


def _in_stage_order(column: dict, mapped_out, rest_out, n: int):
    """The stages' results stacked in stage order, from the mapped block's columns and the rest vector.

    Built from contiguous pieces: runs of consecutive mapped columns and rest
    slices (sequential copies, where one index gather over the whole result would be slow).
    """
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
    return ca.vertcat(*pieces)
