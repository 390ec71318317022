"""What carries negotiation messages between agents.

A transport takes a message from a sender at a virtual time and hands it to
receivers when it has arrived. The orchestrator asks, before each round, for
everything delivered by that round's start (DESIGN section 4). Agents never
see a transport; transports never see an optimization problem.
"""

from __future__ import annotations

from typing import Protocol

from controllers.agent import NegotiationMessage


class Transport(Protocol):
    """Moves :class:`NegotiationMessage` objects on the virtual clock."""

    def send(self, t_ns: int, message: NegotiationMessage) -> None: ...

    def deliveries_until(self, t_ns: int) -> list[tuple[str, NegotiationMessage]]:
        """(receiver, message) pairs delivered at or before ``t_ns``, in arrival order."""
        ...


class InProcessTransport:
    """The ideal in-process link: a message reaches every neighbour at once, unaltered.

    With it the rounds are exactly Algorithm 1 of the paper.

    Parameters
    ----------
    neighbours : dict
        ``name -> neighbour names`` of the graph.
    """

    def __init__(self, neighbours: dict[str, tuple[str, ...]]) -> None:
        self.neighbours = neighbours
        self._queue: list[tuple[int, str, NegotiationMessage]] = []
        self.messages_sent = 0

    def send(self, t_ns: int, message: NegotiationMessage) -> None:
        self.messages_sent += 1
        for receiver in self.neighbours[message.sender]:
            self._queue.append((t_ns, receiver, message))

    def deliveries_until(self, t_ns: int) -> list[tuple[str, NegotiationMessage]]:
        due = [(r, m) for (t, r, m) in self._queue if t <= t_ns]
        self._queue = [q for q in self._queue if q[0] > t_ns]
        return due
