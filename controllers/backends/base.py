"""The interface every solver backend implements."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Protocol

import numpy as np


@dataclass
class NlpResult:
    """Outcome of one solve.

    Attributes
    ----------
    w : ndarray
        Primal solution (the decision vector of the Nlp layout).
    lam_g : ndarray
        Constraint multipliers (for warm starts and KKT checks).
    objective : float
        Objective value at ``w``.
    success : bool
        Whether the backend reports convergence.
    status : str
        Backend's return status text.
    iterations : int
        Iterations taken.
    solve_time_s : float
        Wall time of the solve call.
    """

    w: np.ndarray
    lam_g: np.ndarray
    objective: float
    success: bool
    status: str
    iterations: int
    solve_time_s: float


class NlpSolver(Protocol):
    """Solve a parametric NLP from a warm start."""

    def solve(self, p: np.ndarray, w0: np.ndarray, lam_g0: np.ndarray | None = None) -> NlpResult: ...
