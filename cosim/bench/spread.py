"""The spread of a ratio over interleaved repeats, and a verdict that says when the spread straddles a goal.

Every ratio a bench prints comes from pairs measured side by side (A, B, A,
B, ... in slices of one window, so that a burst of load from other jobs on the
host falls on both alike): one ratio per pair, then their minimum, median and
maximum. A goal is met only when the whole spread is on its side; a spread
across it straddles the goal, and fewer than :data:`MIN_REPEATS` pairs give
no verdict at all.
"""

from __future__ import annotations

import statistics
from dataclasses import dataclass
from typing import Iterable, Sequence

#: The fewest interleaved pairs a verdict is given on.
MIN_REPEATS = 3


@dataclass(frozen=True)
class Spread:
    """Minimum, median and maximum of ``n`` values (one per interleaved pair)."""

    min: float
    median: float
    max: float
    n: int

    @classmethod
    def of(cls, values: Iterable[float]) -> "Spread | None":
        """The spread of ``values`` (finite ones only); None when there are none."""
        vals = [float(v) for v in values if v is not None and v == v and abs(v) != float("inf")]
        if not vals:
            return None
        return cls(min(vals), statistics.median(vals), max(vals), len(vals))

    def as_dict(self) -> dict:
        """``{"min", "median", "max", "n"}`` (what the benches' JSON holds)."""
        return {"min": self.min, "median": self.median, "max": self.max, "n": self.n}

    def text(self, spec: str = ".3g") -> str:
        """``median (min-max, n=K)``."""
        return f"{format(self.median, spec)} ({format(self.min, spec)}-{format(self.max, spec)}, n={self.n})"


def pair_ratios(numerators: Sequence[float], denominators: Sequence[float]) -> list[float]:
    """One ratio per interleaved pair (``numerators[k] / denominators[k]``); pairs with a zero denominator left out."""
    if len(numerators) != len(denominators):
        raise ValueError(f"pair_ratios: {len(numerators)} numerators against {len(denominators)} denominators")
    return [a / b for a, b in zip(numerators, denominators) if b]


def verdict(spread: Spread | None, goal: float, higher_is_better: bool = True) -> str:
    """``meets`` (the whole spread on the goal's side), ``MISSES`` (all of it on the other), ``STRADDLES`` the goal,
    or ``no verdict`` (fewer than :data:`MIN_REPEATS` pairs)."""
    if spread is None or spread.n < MIN_REPEATS:
        return f"no verdict: {0 if spread is None else spread.n} of the {MIN_REPEATS} interleaved repeats a verdict needs"
    worst, best = (spread.min, spread.max) if higher_is_better else (spread.max, spread.min)
    good = (lambda v: v >= goal) if higher_is_better else (lambda v: v <= goal)
    if good(worst):
        return "meets"
    if not good(best):
        return "MISSES"
    return "STRADDLES"


def describe(spread: Spread | None, goal: float, higher_is_better: bool = True, spec: str = ".3g") -> str:
    """``median (min-max, n=K): <verdict> the goal`` for a bench's line."""
    if spread is None:
        return "-"
    sign = ">=" if higher_is_better else "<="
    return f"{spread.text(spec)}: {verdict(spread, goal, higher_is_better)} the {sign} {goal:g} goal"
