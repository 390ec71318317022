"""Dynamic node-ID allocation (``uavcan.protocol.dynamic_node_id.Allocation``): both ends.

* :class:`AllocationServer`: ``dronecan.app.dynamic_node_id.CentralizedServer``
  on one of our nodes, with the node table of a
  :class:`~links.dronecan.monitor.BusMonitor` (it grants a request only once
  every node on the bus has answered GetNodeInfo, as the specification asks).
* :class:`UnservedAllocationRequests`: when allocation is off, requests are
  logged (once per requesting unique ID) and never answered.
* :class:`AllocationClient`: the allocatee, which pydronecan does not provide,
  following rules A-E of the Allocation DSDL: a first-stage request with the
  first 6 bytes of the unique ID every random Trequest in [600, 1000] ms; on a
  server's answer that matches a prefix of the unique ID, the next 6 (then 4)
  bytes after a random Tfollowup in [0, 400] ms; any Allocation message
  restarts the request timer; a full match with a node ID ends it.

The client's random intervals come from a seeded generator (reproducible).
"""

from __future__ import annotations

import random
from collections.abc import Callable

from dronecan.app.dynamic_node_id import CentralizedServer

from links.dronecan.monitor import BusMonitor
from links.dronecan.stack import ALLOCATION, DroneCanNode

_CONSTANTS = ALLOCATION()
REQUEST_PERIOD_S = (_CONSTANTS.MIN_REQUEST_PERIOD_MS / 1000, _CONSTANTS.MAX_REQUEST_PERIOD_MS / 1000)
FOLLOWUP_DELAY_S = (_CONSTANTS.MIN_FOLLOWUP_DELAY_MS / 1000, _CONSTANTS.MAX_FOLLOWUP_DELAY_MS / 1000)
UNIQUE_ID_BYTES_PER_REQUEST = _CONSTANTS.MAX_LENGTH_OF_UNIQUE_ID_IN_REQUEST  # 6


def _hex(unique_id: bytes) -> str:
    return " ".join(f"{b:02X}" for b in unique_id)


class AllocationServer:
    """A dynamic node-ID allocation server on ``monitor.node`` (dronecan's ``CentralizedServer``).

    Parameters
    ----------
    monitor : BusMonitor
        The node (it must have an id and take anonymous frames) and its node table.
    node_id_range : tuple of int
        IDs the server may hand out (a requested ID is granted if free).
    """

    def __init__(self, monitor: BusMonitor, node_id_range: tuple[int, int] = (1, 125)) -> None:
        self.server = CentralizedServer(monitor.node.node, monitor.node_monitor, dynamic_node_id_range=node_id_range)

    def allocations(self) -> dict[int, str]:
        """node ID -> unique ID (hex) of every allocation the server knows, its own included."""
        return {node_id: bytes(uid).hex() for uid, node_id in self.server.get_allocation_table() if uid}

    def close(self) -> None:
        self.server.close()


class UnservedAllocationRequests:
    """With allocation off: log each requesting node once, answer nothing.

    Parameters
    ----------
    node : DroneCanNode
        A node that takes anonymous Allocation frames.
    log : callable
        Told one line per requesting unique ID.
    setting : str
        The setting that would turn allocation on, named in the line.
    """

    def __init__(self, node: DroneCanNode, log: Callable[[str], None], setting: str) -> None:
        self.log = log
        self.setting = setting
        self.seen: set[bytes] = set()
        node.add_handler(ALLOCATION, self._on_request)

    def _on_request(self, event) -> None:
        if event.transfer.source_node_id != 0 or not event.message.first_part_of_unique_id:
            return
        prefix = bytes(event.message.unique_id.to_bytes())
        if prefix in self.seen:
            return
        self.seen.add(prefix)
        self.log(f"dynamic node-ID request (unique ID {_hex(prefix)} ..., preferred node ID "
                 f"{event.message.node_id or 'any'}) not answered: {self.setting} is false")


class AllocationClient:
    """Obtain a node ID for an anonymous :class:`~links.dronecan.stack.DroneCanNode` (rules A-E, module docstring).

    Parameters
    ----------
    node : DroneCanNode
        Anonymous; it must take Allocation frames. Given its ID when granted.
    preferred_node_id : int
        Asked for (0: no preference).
    seed : int
        Seeds the random request period and follow-up delay.
    on_allocated : callable, optional
        Called with the node ID once it is granted.
    """

    def __init__(self, node: DroneCanNode, preferred_node_id: int = 0, seed: int = 0,
                 on_allocated: Callable[[int], None] | None = None) -> None:
        self.node = node
        self.preferred_node_id = int(preferred_node_id)
        self.rng = random.Random(seed)
        self.on_allocated = on_allocated
        self.allocated_node_id: int | None = None
        self.requests_sent = 0
        self._request_timer = None
        self._followup = None
        node.add_handler(ALLOCATION, self._on_allocation)
        self._restart_request_timer()  # rule A

    def _restart_request_timer(self) -> None:
        if self._request_timer is not None:
            self._request_timer.try_remove()
        self._request_timer = self.node.defer(self.rng.uniform(*REQUEST_PERIOD_S), self._on_request_timer)

    def _send(self, first: bool, part: bytes) -> None:
        message = ALLOCATION()
        message.node_id = self.preferred_node_id
        message.first_part_of_unique_id = first
        message.unique_id.from_bytes(part)
        self.node.broadcast_anonymous(message)
        self.requests_sent += 1

    def _on_request_timer(self) -> None:  # rule B
        if self.allocated_node_id is not None:
            return
        self._restart_request_timer()
        self._send(True, self.node.unique_id[:UNIQUE_ID_BYTES_PER_REQUEST])

    def _on_allocation(self, event) -> None:
        if self.allocated_node_id is not None:
            return
        self._restart_request_timer()  # rule C
        if self._followup is not None:
            self._followup.try_remove()
            self._followup = None
        if event.transfer.source_node_id == 0:
            return  # another allocatee's request
        received = bytes(event.message.unique_id.to_bytes())
        if not self.node.unique_id.startswith(received):
            return
        if len(received) == len(self.node.unique_id) and event.message.node_id:  # rule E
            self._granted(int(event.message.node_id))
            return
        offset = len(received)  # rule D
        part = self.node.unique_id[offset:offset + UNIQUE_ID_BYTES_PER_REQUEST]
        self._followup = self.node.defer(self.rng.uniform(*FOLLOWUP_DELAY_S), lambda: self._send(False, part))

    def _granted(self, node_id: int) -> None:
        self.allocated_node_id = node_id
        if self._request_timer is not None:
            self._request_timer.try_remove()
        self.node.assign(node_id)
        if self.on_allocated is not None:
            self.on_allocated(node_id)
