"""Solver backends: turn an :class:`controllers.ocp.Nlp` into numbers.

A backend is selected by name (``controller.backend`` in a scenario). Every
backend implements :class:`NlpSolver`; the agent and the centralized
controller only see that interface, so a faster backend drops in without
touching them. ``ipopt`` is the reference (as in the paper).
"""

from __future__ import annotations

from controllers.backends.base import NlpResult, NlpSolver
from controllers.backends.ipopt import IpoptSolver
from controllers.backends.newton_kkt import NewtonKktSolver
from controllers.ocp import Nlp
from cosim.errors import ConfigError

BACKENDS = {"ipopt": IpoptSolver, "newton_kkt": NewtonKktSolver, "fast": NewtonKktSolver}


def make_solver(nlp: Nlp, backend: str) -> NlpSolver:
    """A solver for ``nlp`` from the backend registry; unknown names list the known ones."""
    try:
        cls = BACKENDS[backend]
    except KeyError:
        raise ConfigError(f"controller.backend: unknown backend {backend!r}; known: {', '.join(sorted(BACKENDS))}") from None
    return cls(nlp)


__all__ = ["BACKENDS", "NlpResult", "NlpSolver", "make_solver"]
