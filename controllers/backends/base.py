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
        Whether the backend converged to a finite solution (every backend
        checks finiteness, so a caller can use ``w`` when this is True).
    status : str
        Backend's return status text.
    iterations : int
        Iterations taken.
    solve_time_s : float
        Wall time of the solve call.
    kkt_error : float or None
        KKT error of ``w`` where the backend measures it (an inexact
        real-time iteration reports it instead of converging).
    """

    w: np.ndarray
    lam_g: np.ndarray
    objective: float
    success: bool
    status: str
    iterations: int
    solve_time_s: float
    kkt_error: float | None = None


class NlpSolver(Protocol):
    """Solve a parametric NLP from a warm start."""

    def solve(self, p: np.ndarray, w0: np.ndarray, lam_g0: np.ndarray | None = None,
              intermediate: bool = False) -> NlpResult:
        """Solve from the warm start ``(w0, lam_g0)``.

        ``intermediate`` says the result only seeds another solve of a nearby
        problem (a negotiation round before the last of a control step). A
        real-time-iteration backend may then return an inexact iterate; the
        reference backend ignores it and always converges.
        """
        ...

    def ready(self) -> None:
        """Finish one-off set-up now (a code-generating backend waits for its compiler)."""
        ...
