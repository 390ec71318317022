"""What carries negotiation messages between agents.

A transport takes a message from a sender at a virtual time and hands it to
receivers when it has arrived. The orchestrator asks, before each round, for
everything delivered by that round's start (DESIGN section 4). Agents never
see a transport; transports never see an optimization problem.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Protocol

import numpy as np
import pyarrow as pa

from controllers.agent import NegotiationMessage
from cosim.config.scenario import ResolvedNetwork
from links.errors import EncodingRangeError
from links.modem.events import EVENTS_SCHEMA
from links.modem.network import Network, SharedMedium
from links.negotiation.codec import (
    NegotiationDecoder,
    NegotiationEncoder,
    WireMessage,
)


class Transport(Protocol):
    """Moves :class:`NegotiationMessage` objects on the virtual clock.

    ``keeps_time``: whether the transport's clock only moves forward from the first
    control step (a modem network does; nothing may be sent before t = 0).
    """

    keeps_time: bool

    def send(self, t_ns: int, message: NegotiationMessage) -> bool:
        """Hand ``message`` to the link at ``t_ns``; False if it could not be sent (and was counted)."""
        ...

    def deliveries_until(self, t_ns: int) -> list[tuple[str, NegotiationMessage]]:
        """(receiver, message) pairs delivered at or before ``t_ns``, in arrival order."""
        ...

    def update_positions(self, states: dict[str, np.ndarray]) -> None:
        """Live vehicle states at the start of a control step (for ranges)."""
        ...


class InProcessTransport:
    """The ideal in-process link: a message reaches every neighbour at once, unaltered.

    With it the rounds are exactly Algorithm 1 of the paper.

    Parameters
    ----------
    neighbours : dict
        ``name -> neighbour names`` of the graph.
    """

    keeps_time = False  # (a message is delivered at once: a warm-up exchange before t = 0 leaves no trace)

    def __init__(self, neighbours: dict[str, tuple[str, ...]], payload_bits_per_message: int = 0) -> None:
        self.neighbours = neighbours
        self.payload_bits_per_message = payload_bits_per_message
        self._queue: list[tuple[int, str, NegotiationMessage]] = []
        self.messages_sent = 0
        self.messages_delivered = 0
        self.payload_bits_sent = dict.fromkeys(neighbours, 0)

    def update_positions(self, states: dict[str, np.ndarray]) -> None:
        """Ranges do not matter to an ideal link."""

    def send(self, t_ns: int, message: NegotiationMessage) -> bool:
        for receiver in self.neighbours[message.sender]:
            self.messages_sent += 1
            self._queue.append((t_ns, receiver, message))
            self.payload_bits_sent[message.sender] += self.payload_bits_per_message
        return True

    def deliveries_until(self, t_ns: int) -> list[tuple[str, NegotiationMessage]]:
        due = [(r, m) for (t, r, m) in self._queue if t <= t_ns]
        # (usually everything sent is due: the queue is then emptied without a second pass)
        self._queue = [] if len(due) == len(self._queue) else [q for q in self._queue if q[0] > t_ns]
        self.messages_delivered += len(due)
        return due

    def communication_metrics(self, duration_s: float) -> dict:
        """Message counts and rates (payload bits as the configured encoding would size them)."""
        return {
            "payload_bits_per_s": {n: b / duration_s for n, b in self.payload_bits_sent.items()},
            "wire_bits_per_s": None,
            "channel_utilization": None,
            "messages_sent": self.messages_sent,
            "messages_delivered": self.messages_delivered,
            "messages_dropped": 0,
            "frames_rejected": 0,
            "mean_delivery_latency_ms": 0.0,
        }

    def events_table(self):
        """An ideal in-process link logs no events."""
        return None


class VehiclePositions:
    """Live vehicle positions by network node id: the network's ``position_of``.

    Refreshed once per control step from the measured states and held over
    the period (a vehicle moves millimetres in 50 ms).
    """

    def __init__(self, node_ids: dict[str, int]) -> None:
        self._name_of = {i: n for n, i in node_ids.items()}
        self._positions: dict[str, tuple[float, float]] = {}

    def update(self, states: dict[str, np.ndarray]) -> None:
        self._positions = {n: (float(x[0]), float(x[1])) for n, x in states.items()}

    def __call__(self, node: int, t_ns: int) -> tuple[float, float]:
        return self._positions[self._name_of[node]]


class NetworkTransport:
    """Negotiation over the emulated modem network, as signed MAVLink 2 frames.

    A message is encoded by the sender's :class:`~links.negotiation.codec.NegotiationEncoder`
    (fragmented to the link's MTU), offered to the :class:`~links.modem.network.Network`
    at the send time, and decoded by the receiver's
    :class:`~links.negotiation.codec.NegotiationDecoder` when the network delivers it. Only
    what the decoder accepts reaches an agent; rejected frames are counted and
    logged as events.

    Parameters
    ----------
    network : links.modem.network.Network
        The modem network; its node ids are ``node_ids``' values.
    node_ids : dict
        Vehicle name -> node id (also the MAVLink system id).
    neighbours : dict
        Vehicle name -> neighbour names: who a message is addressed to.
    encoding : str or mapping
        Payload encoding of the scenario (:meth:`links.negotiation.codec.Encoding.parse`).
    key : str
        Signing key of the scenario.
    positions : VehiclePositions
        The ``position_of`` the network was built with; :meth:`update_positions`
        refreshes it, and the network reads ranges from it at send time.
    """

    keeps_time = True  # the network's events only move forward from the first control step

    def __init__(self, network, node_ids: dict[str, int], neighbours: dict[str, tuple[str, ...]], encoding, key: str,
                 positions: VehiclePositions) -> None:
        self.network = network
        self.node_ids = node_ids
        self.names = {i: n for n, i in node_ids.items()}
        self.neighbours = neighbours
        self.encoders = {n: NegotiationEncoder(i, key, encoding=encoding) for n, i in node_ids.items()}
        self.decoders = {n: NegotiationDecoder(key, encoding=encoding) for n in node_ids}
        self.positions = positions
        self.payload_bits_sent = dict.fromkeys(node_ids, 0)
        self.rejected_events: list[dict] = []
        self.latencies_ns: list[int] = []
        self.unencodable = 0  # plans outside the quantised encoding's ranges, not sent
        self._routes: dict[str, tuple[tuple[int, ...], int | None]] = {}
        self._rejections_logged: dict[str, dict[str, int]] = {}  # per receiver, its decoder's counts at the last event

    def update_positions(self, states: dict[str, np.ndarray]) -> None:
        """Vehicle positions for ranges (held over the control period)."""
        self.positions.update(states)

    def send(self, t_ns: int, message: NegotiationMessage) -> bool:
        """Encode and offer ``message``; a plan outside the quantised encoding's ranges is not sent (counted, logged)."""
        src = message.sender
        wire = WireMessage(self.node_ids[src], message.step, message.round, message.eta, message.theta)
        receivers, capacity = self._route(src)
        try:
            encoded = self.encoders[src].encode(wire, t_ns, max_frame_bytes=capacity)
        except EncodingRangeError:
            self.unencodable += 1
            self.rejected_events.append({"time_ns": t_ns, "src": self.node_ids[src], "event": "unencodable",
                                         "cause": "out_of_range"})
            return False
        self.payload_bits_sent[src] += encoded.payload_bits * len(receivers)
        self.network.offer(t_ns, self.node_ids[src], receivers, list(encoded.frames), encoded.message_id)
        return True

    def _route(self, src: str) -> tuple[tuple[int, ...], int | None]:
        """``src``'s receivers (node ids) and the largest frame every one of its links carries (None: no limit).

        Worked out at its first send and kept: the network's links do not change.
        """
        route = self._routes.get(src)
        if route is None:
            receivers = tuple(self.node_ids[j] for j in self.neighbours[src])
            capacities = (self.network.link(self.node_ids[src], r).fragment_capacity_bytes for r in receivers)
            route = (receivers, min((c for c in capacities if c is not None), default=None))
            self._routes[src] = route
        return route

    def deliveries_until(self, t_ns: int) -> list[tuple[str, NegotiationMessage]]:
        out = []
        for delivery in self.network.deliveries_until(t_ns):
            receiver = self.names[delivery.dst]
            decoder = self.decoders[receiver]
            self.latencies_ns.append(delivery.delay_ns)
            for frame in delivery.fragments:
                rejected_before = decoder.frames_rejected
                for wire in decoder.decode(frame):
                    out.append((receiver, NegotiationMessage(self.names[wire.sender_id], wire.step, wire.round,
                                                             np.asarray(wire.eta, dtype=float), np.asarray(wire.theta, dtype=float))))
                if decoder.frames_rejected != rejected_before:
                    self._log_rejections(receiver, delivery)
        return out

    def _log_rejections(self, receiver: str, delivery) -> None:
        """A ``rejected`` event per reason whose count grew at ``receiver``'s decoder since the last one logged."""
        counts = self.decoders[receiver].rejected
        logged = self._rejections_logged.get(receiver, {})
        for reason, count in counts.items():
            if count > logged.get(reason, 0):
                self.rejected_events.append({"time_ns": delivery.t_ns, "src": delivery.src, "dst": delivery.dst,
                                             "message_id": delivery.message_id, "cause": reason})
        self._rejections_logged[receiver] = dict(counts)

    def frames_rejected(self) -> int:
        return sum(d.frames_rejected for d in self.decoders.values())

    def communication_metrics(self, duration_s: float) -> dict:
        """DESIGN section 7 communication figures: rates per vehicle, counts, latency."""
        counters = self.network.counters
        duration_ns = int(round(duration_s * 1e9))
        on_air = self.network.wire_bits_transmitted(duration_ns)
        wire = {n: on_air.get(i, 0.0) / duration_s for n, i in self.node_ids.items()}
        usage = self.network.channel_usage(duration_ns)
        return {
            "channel_utilization": usage.utilization,
            "max_concurrent_transmissions": usage.max_concurrent,
            "medium_peak_bits_per_s": usage.peak_bits_per_s,
            "payload_bits_per_s": {n: b / duration_s for n, b in self.payload_bits_sent.items()},
            "wire_bits_per_s": wire,
            "messages_sent": counters.messages_offered,
            "messages_delivered": counters.messages_delivered,
            "messages_dropped": counters.messages_dropped,
            "messages_dropped_by_cause": dict(counters.drops_by_cause),
            "frames_rejected": self.frames_rejected(),
            "messages_unencodable": self.unencodable,
            "mean_delivery_latency_ms": float(np.mean(self.latencies_ns)) / 1e6 if self.latencies_ns else None,
        }

    def events_table(self):
        """The network's events, plus one ``rejected`` row per frame the decoders refused and one
        ``unencodable`` row per plan outside the encoding's ranges.

        ``src_vehicle`` and ``dst_vehicle`` (after ``src`` and ``dst``, the node ids) name the
        vehicles as ``timeseries.parquet`` does (``v1``, the prefix of ``v1.N``); null where no
        vehicle is meant (a broadcast's ``dst``).
        """
        table = self.network.events_table()
        if self.rejected_events:
            rows = {f.name: [] for f in EVENTS_SCHEMA}
            for ev in self.rejected_events:
                for f in EVENTS_SCHEMA:
                    rows[f.name].append(ev.get(f.name, "rejected" if f.name == "event" else None))
            rejected = pa.table(rows, schema=EVENTS_SCHEMA)
            merged = pa.concat_tables([table, rejected])
            table = merged.take(pa.compute.sort_indices(merged, [("time_ns", "ascending")]))
        return with_vehicle_names(table, self.names)


def with_vehicle_names(events: pa.Table, names: dict[int, str]) -> pa.Table:
    """``events`` with ``src_vehicle`` / ``dst_vehicle`` beside ``src`` / ``dst``: node id -> vehicle name."""
    for column in ("dst", "src"):  # dst first: inserting src's column does not move dst's
        ids = events.column(column).to_pylist()
        named = pa.array([names.get(i) if i is not None else None for i in ids], type=pa.string())
        events = events.add_column(events.schema.get_field_index(column) + 1, f"{column}_vehicle", named)
    return events


def make_transport(network: ResolvedNetwork, neighbours: Mapping[str, tuple[str, ...]], seed: int) -> Transport:
    """The ideal in-process link (``network.preset: null``) or the emulated modem network.

    Parameters
    ----------
    network
        The scenario's resolved network (:meth:`cosim.config.scenario.ScenarioConfig.resolved_network`).
    neighbours
        Vehicle name -> neighbour names: who a vehicle's messages are addressed to.
    seed
        The scenario's seed (the network's random streams).
    """
    neighbours = dict(neighbours)
    if network.ideal:
        return InProcessTransport(neighbours, payload_bits_per_message=8 * network.payload_bytes)
    ids = dict(network.node_ids)
    positions = VehiclePositions(ids)
    if network.shared_medium is not None:
        medium = SharedMedium(network.shared_medium, tuple(ids.values()))
        modems = Network(medium=medium, seed=seed, position_of=positions, mac=network.mac)
    else:
        links = {(ids[src], ids[dst]): params for (src, dst), params in network.links.items()}
        modems = Network(links, seed=seed, position_of=positions, mac=network.mac)
    return NetworkTransport(modems, ids, neighbours, network.encoding, network.key, positions)
