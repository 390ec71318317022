"""The interface every solver backend implements."""

from __future__ import annotations

import time
from dataclasses import dataclass
from typing import Callable, Protocol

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


class Fallback:
    """A backend's safety net: another solver for the solves it could not finish, from the same warm start, counted.

    Parameters
    ----------
    nlp : Nlp
        The problem (the solver is built from it at the first fallback: most runs never need it).
    make : callable
        ``make(nlp)`` builds the solver.
    name : str
        Its name, in the status of the results it returns (``fallback_<name>:<its status>``).

    Attributes
    ----------
    count : int
        Solves handed to it.
    """

    def __init__(self, nlp, make: Callable[..., NlpSolver], name: str) -> None:
        self.nlp, self.name, self.count = nlp, name, 0
        self._make = make
        self.solver: NlpSolver | None = None

    @property
    def ipopt_solves(self) -> int:
        """Of the solves handed over, those IPOPT finished: all of them if it is IPOPT, else its own fallbacks."""
        if self.name == "ipopt":
            return self.count
        return getattr(self.solver, "fallbacks", 0) if self.solver is not None else 0

    def solve(self, p: np.ndarray, w0: np.ndarray, lam_g0: np.ndarray | None, start: float,
              iterations: int) -> NlpResult:
        """The safety net's solve, its status marked, with the failed attempt's iterations and time included.

        ``start`` is the failed solve's start (``perf_counter``).
        """
        self.count += 1
        if self.solver is None:
            self.solver = self._make(self.nlp)
        res = self.solver.solve(p, w0, lam_g0)
        res.status = f"fallback_{self.name}:{res.status}"
        res.iterations += iterations
        res.solve_time_s = time.perf_counter() - start
        return res
