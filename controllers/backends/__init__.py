"""Solver backends: turn an :class:`controllers.ocp.Nlp` into numbers.

A backend is selected by name (``controller.backend`` in a scenario). Every
backend implements :class:`NlpSolver`; the agent and the centralized
controller only see that interface, so a faster backend drops in without
touching them. ``ipopt`` is the reference (as in the paper).
"""

from __future__ import annotations

from dataclasses import replace
from functools import partial

from controllers.backends.base import NlpResult, NlpSolver
from controllers.backends.ipopt import IpoptSolver
from controllers.backends.newton_kkt import NewtonKktSolver
from controllers.backends.peers import PEERS, PeerSolver
from controllers.errors import ControllerConfigError
from controllers.ocp import Nlp

#: The Newton backends' safety net: FATROP, the Riccati interior-point peer, evaluated by CasADi (no compiler
#: run in the middle of a closed loop); its own safety net is IPOPT. On the scaling line it finishes the solves
#: the Newton path and its continuation do not (docs/fast-backend.md).
SAFETY_NET = ("fatrop", partial(PeerSolver, spec=replace(PEERS["fatrop"], libraries=None), name="fatrop"))

BACKENDS = {
    "ipopt": IpoptSolver,
    "newton_kkt": partial(NewtonKktSolver, safety_net=SAFETY_NET),
    # newton_kkt with one Newton step per intermediate negotiation round (acados' SQP_RTI idea)
    "newton_rti": partial(NewtonKktSolver, rti=True, safety_net=SAFETY_NET),
    # newton_rti whose later intermediate rounds take the sensitivity step of the round's first
    # Newton step (the tangential predictor of parametric NLP)
    "newton_sens": partial(NewtonKktSolver, rti=True, sensitivity=True, safety_net=SAFETY_NET),
    # the peers: FATROP, sqpmethod with HPIPM, qpOASES or DAQP (controllers.backends.peers)
    **{name: partial(PeerSolver, spec=spec, name=name) for name, spec in PEERS.items()},
}
FAST = "fast"  # the fastest backend that handles the problem: newton_sens for (25), else ipopt


def known_backends() -> list[str]:
    """Every name ``controller.backend`` accepts: the registry's and the ``fast`` alias, sorted."""
    return sorted([*BACKENDS, FAST])


def check_backend(backend: str, what: str = "controller.backend") -> None:
    """Raise :class:`ControllerConfigError` naming ``what`` if ``backend`` is no registered name (nor ``fast``)."""
    if backend != FAST and backend not in BACKENDS:
        where = f"{what}: " if what else ""
        raise ControllerConfigError(f"{where}unknown solver backend {backend!r}; known: {', '.join(known_backends())}")


def make_solver(nlp: Nlp, backend: str) -> NlpSolver:
    """A solver for ``nlp`` from the backend registry; unknown names list the known ones.

    ``fast`` picks ``newton_sens`` for an agent's local problem (25) and
    ``ipopt`` for the centralized problem (18), which newton_kkt does not handle.
    """
    check_backend(backend)
    if backend == FAST:
        backend = "newton_sens" if NewtonKktSolver.handles(nlp) else "ipopt"
    return BACKENDS[backend](nlp)


__all__ = ["BACKENDS", "PEERS", "NlpResult", "NlpSolver", "check_backend", "known_backends", "make_solver"]
