"""Who is on a DroneCAN bus: the node table, node-ID clashes and message rates.

:class:`BusMonitor` puts ``dronecan.app.node_monitor.NodeMonitor`` (NodeStatus
of every node, GetNodeInfo asked of each new one) on one of our nodes and adds
what it lacks:

* **node-ID clashes** (:class:`ClashDetector`): two nodes configured with one
  ID both send NodeStatus from that ID. One node's uptime advances with the
  clock and its transfer IDs by one per NodeStatus; two interleaved nodes
  produce an uptime that jumps ahead of what the elapsed time allows, a stream
  that keeps going after another stream with a lower uptime began (a restart
  ends the old stream, a clash does not), or one transfer ID twice in a row
  (two nodes started together). A GetNodeInfo answer with a second unique ID
  for one node ID is a clash too.
* **last seen** per node (monotonic seconds), which the HIL watchdog reads.
* **message rates** (:class:`MessageRates`): transfers per second by source
  node and data type, over a sliding window.

Timestamps are the frames' receive stamps (``ts_monotonic``), so the logic is
checked with injected times.
"""

from __future__ import annotations

import time
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass, field

import dronecan
from dronecan.app.node_monitor import NodeMonitor

from links.dronecan.bus import receive
from links.dronecan.stack import HEALTH_NAMES, MODE_NAMES, NODE_STATUS, DroneCanNode
from links.errors import BusError

OFFLINE_TIMEOUT_S = NODE_STATUS().OFFLINE_TIMEOUT_MS / 1000
"""DroneCAN: a node whose NodeStatus is silent this long is offline (3 s)."""
UPTIME_TOLERANCE_S = 1.5
"""How far one node's reported uptime may drift from the elapsed time (integer seconds, rounded, plus jitter)."""
REPEATED_TRANSFER_ID_S = 16.0
"""One node repeats a NodeStatus transfer ID only after 32 of them (32 s at 1 Hz, 16 s at the 2 Hz a node may use)."""


@dataclass
class _UptimeStream:
    uptime_s: int
    seen_s: float
    started_s: float


@dataclass
class ClashDetector:
    """Finds node IDs used by more than one node from their NodeStatus uptimes (see the module docstring)."""

    clashes: dict[int, str] = field(default_factory=dict)
    _streams: dict[int, list[_UptimeStream]] = field(default_factory=dict)
    _last_transfer: dict[int, tuple[int, float]] = field(default_factory=dict)

    def observe(self, node_id: int, uptime_s: int, t_s: float, transfer_id: int | None = None) -> str | None:
        """Take one NodeStatus; return the clash description the first time one is evident."""
        streams = [s for s in self._streams.get(node_id, []) if t_s - s.seen_s <= OFFLINE_TIMEOUT_S]
        self._streams[node_id] = streams
        if transfer_id is not None:
            previous = self._last_transfer.get(node_id)
            self._last_transfer[node_id] = (transfer_id, t_s)
            if previous is not None and previous[0] == transfer_id and t_s - previous[1] < REPEATED_TRANSFER_ID_S:
                return self._report(node_id, f"NodeStatus transfer ID {transfer_id} arrived twice in "
                                             f"{t_s - previous[1]:.2f} s")
        match = next((s for s in streams
                      if abs((uptime_s - s.uptime_s) - (t_s - s.seen_s)) <= UPTIME_TOLERANCE_S), None)
        evidence = None
        if match is not None:
            newer = [s for s in streams if s.started_s > match.started_s and s.uptime_s < match.uptime_s]
            if newer:
                evidence = f"uptimes {match.uptime_s} s and {newer[0].uptime_s} s keep arriving interleaved"
            match.uptime_s, match.seen_s = uptime_s, t_s
        else:
            ahead = [s for s in streams if uptime_s - s.uptime_s > t_s - s.seen_s + UPTIME_TOLERANCE_S]
            if ahead:
                evidence = (f"uptime jumped from {ahead[0].uptime_s} s to {uptime_s} s "
                            f"in {t_s - ahead[0].seen_s:.1f} s")
            streams.append(_UptimeStream(uptime_s, t_s, t_s))
        return self._report(node_id, evidence)

    def observe_unique_id(self, node_id: int, unique_id: bytes, known: bytes | None) -> str | None:
        """Take a GetNodeInfo answer; a second unique ID for one node ID is a clash."""
        if known is None or known == unique_id:
            return None
        return self._report(node_id, f"GetNodeInfo answered with unique IDs {known.hex()} and {unique_id.hex()}")

    def _report(self, node_id: int, evidence: str | None) -> str | None:
        if evidence is None or node_id in self.clashes:
            return None
        self.clashes[node_id] = f"node-ID clash: two nodes use node ID {node_id} ({evidence})"
        return self.clashes[node_id]


@dataclass
class MessageRates:
    """Transfers per second by (source node, data type name), over the last ``window_s`` seconds."""

    window_s: float = 5.0
    _seen: dict[tuple[int, str], deque] = field(default_factory=dict)

    def observe(self, source_node_id: int, type_name: str, t_s: float) -> None:
        self._seen.setdefault((source_node_id, type_name), deque()).append(t_s)

    def rates(self, now_s: float) -> dict[tuple[int, str], float]:
        """Rate [Hz] of each stream over the window ending at ``now_s``."""
        out = {}
        for key, stamps in self._seen.items():
            while stamps and now_s - stamps[0] > self.window_s:
                stamps.popleft()
            if stamps:
                out[key] = len(stamps) / self.window_s
        return out


@dataclass(frozen=True)
class NodeRow:
    """One line of the node table."""

    node_id: int
    name: str
    health: str
    mode: str
    uptime_s: int
    unique_id: str
    last_seen_s: float


class BusMonitor:
    """The nodes on a bus as one of our nodes sees them (see the module docstring).

    Parameters
    ----------
    node : DroneCanNode
        The node that listens (it must take NodeStatus; with an id it also asks
        GetNodeInfo of every new node, anonymous it only listens).
    on_clash : callable, optional
        Told each clash description once.
    clock : callable
        Monotonic seconds for "now" (what ``last_seen`` is compared with).
    count_rates : bool
        Count every incoming transfer for :meth:`rates` (the node must take every type).
    """

    def __init__(self, node: DroneCanNode, on_clash: Callable[[str], None] | None = None,
                 clock: Callable[[], float] = time.monotonic, count_rates: bool = False) -> None:
        self.node = node
        self.clock = clock
        self.on_clash = on_clash
        self.clashes = ClashDetector()
        self.last_seen: dict[int, float] = {}
        self.malformed_frames = 0  # datagrams on the bus that were no CAN frame
        self.rates_counter = MessageRates()
        self._unique_ids: dict[int, bytes] = {}
        self.node_monitor = NodeMonitor(node.node)
        node.add_handler(NODE_STATUS, self._on_status)
        self.node_monitor.add_update_handler(self._on_update)
        if count_rates:
            node.node.add_transfer_hook(self._on_transfer)

    def count_malformed(self) -> None:
        """One more datagram on the bus that was no CAN frame."""
        self.malformed_frames += 1

    def _on_status(self, event) -> None:
        node_id = event.transfer.source_node_id
        stamp = event.transfer.ts_monotonic
        self.last_seen[node_id] = stamp
        self._clash(self.clashes.observe(node_id, int(event.message.uptime_sec), stamp, event.transfer.transfer_id))

    def _on_update(self, event) -> None:
        info = event.entry.info
        if info is None:
            return
        unique_id = bytes(info.hardware_version.unique_id.to_bytes())
        self._clash(self.clashes.observe_unique_id(event.entry.node_id, unique_id, self._unique_ids.get(event.entry.node_id)))
        self._unique_ids.setdefault(event.entry.node_id, unique_id)

    def _on_transfer(self, transfer) -> None:
        if getattr(transfer, "direction", "rx") != "rx" or transfer.payload is None:
            return
        name = dronecan.get_dronecan_data_type(transfer.payload).full_name
        self.rates_counter.observe(transfer.source_node_id, name, transfer.ts_monotonic or self.clock())

    def _clash(self, description: str | None) -> None:
        if description is not None and self.on_clash is not None:
            self.on_clash(description)

    def silent_for(self, node_id: int) -> float | None:
        """Seconds since the last NodeStatus from ``node_id`` (None: never seen)."""
        seen = self.last_seen.get(node_id)
        return None if seen is None else self.clock() - seen

    def rows(self) -> list[NodeRow]:
        """The node table, by node ID (nodes silent for the offline timeout are left out)."""
        now = self.clock()
        out = []
        for entry in sorted(self.node_monitor.find_all(lambda _: True), key=lambda e: e.node_id):
            seen = self.last_seen.get(entry.node_id, entry.monotonic_timestamp)
            if now - seen > OFFLINE_TIMEOUT_S or entry.status is None:
                continue
            info = entry.info
            name = info.name.decode() if info is not None else "?"
            uid = bytes(info.hardware_version.unique_id.to_bytes()).hex() if info is not None else ""
            out.append(NodeRow(entry.node_id, name, HEALTH_NAMES.get(entry.status.health, str(entry.status.health)),
                               MODE_NAMES.get(entry.status.mode, str(entry.status.mode)), int(entry.status.uptime_sec),
                               uid, now - seen))
        return out

    def rates(self) -> dict[tuple[int, str], float]:
        """Message rates [Hz] by (source node, data type name)."""
        return self.rates_counter.rates(self.clock())

    def close(self) -> None:
        self.node_monitor.close()


MONITOR_NAME = "org.dockcosim.monitor"


def watch_bus(bus, node_id: int | None, listen_first_s: float, duration_s: float | None,
              on_refresh: Callable[[BusMonitor], None], should_stop: Callable[[], bool] = lambda: False,
              refresh_s: float = 1.0, on_clash: Callable[[str], None] | None = None) -> BusMonitor:
    """Watch a bus (what ``cosim can monitor`` runs): the node table, clashes and message rates.

    Parameters
    ----------
    bus : can.BusABC
        An open bus; this function is its only reader.
    node_id : int or None
        The monitor's own node ID, taken after ``listen_first_s`` of listening
        (from then on it asks GetNodeInfo of every node); None: never transmit.
    listen_first_s : float
        Listen this long, sending nothing, before taking ``node_id``.
    duration_s : float or None
        Stop after this long (None: until ``should_stop()``).
    on_refresh : callable
        Called with the monitor every ``refresh_s`` and once at the end.
    should_stop : callable
        True to stop (a signal).
    on_clash : callable, optional
        Told each node-ID clash once.

    Raises
    ------
    BusError
        If the bus fails, or another node already uses ``node_id``.
    """
    node = DroneCanNode(bus, MONITOR_NAME, None, message_types=None, accept_anonymous=True)
    monitor = BusMonitor(node, on_clash=on_clash, count_rates=True)
    start = time.monotonic()
    next_refresh = start + refresh_s
    while not should_stop() and (duration_s is None or time.monotonic() - start < duration_s):
        message = receive(bus, 0.02, bus.channel_info, monitor.count_malformed)
        while message is not None:
            node.push(message)
            message = receive(bus, 0.0, bus.channel_info, monitor.count_malformed)
        if node_id is not None and node.node_id is None and time.monotonic() - start >= listen_first_s:
            if node_id in monitor.last_seen:
                raise BusError(f"node ID {node_id} is already used on the bus; give the monitor another --node-id")
            node.assign(node_id)
        node.spin()
        if time.monotonic() >= next_refresh:
            on_refresh(monitor)
            next_refresh += refresh_s
    on_refresh(monitor)
    return monitor
