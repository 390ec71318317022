"""Event-driven network of emulated modems on the integer-nanosecond virtual clock.

The network carries bytes; it knows sizes and times, nothing about what the
bytes mean. Every send, fragment, loss, drop and delivery goes to its event log
(:mod:`links.modem.events`, :meth:`Network.events_table`).

Timeline of one message offered at ``t`` on link ``src -> dst``
-----------------------------------------------------------------
1. **Queue.** Each transmitter is a FIFO: on directed links one transmitter per
   link, on a shared medium one per node. The message waits until earlier
   messages are completely on the wire. With ``queue_policy: replace`` a queued
   message of the same stream (same sender, destinations and kind) that is not
   yet on the air is dropped (``replaced``) and the new one takes its place. If
   the queue then holds ``queue_limit_messages`` unfinished messages, or the new
   one would take it past ``queue_limit_bytes`` wire bytes, the new message is
   dropped (``queue_overflow``).
1b. **Medium access.** When a message reaches the head of the queue and the
   transmitter is free (an *attempt*), the network asks the MAC's agent
   (:mod:`links.modem.mac`; the network never looks at the MAC's kind), which
   starts it now, makes it wait (a TDMA slot, an ALOHA delay, a CSMA back-off;
   logged as ``defer`` / ``backoff`` events, and the attempt is repeated then),
   or drops it (``slot_overrun``, ``channel_busy``). When it goes on the air the
   agent gives its reception deadline (TDMA: the slot) and any ``slot`` row.
   Attempts are processed in time order as offers and delivery queries advance
   the clock, so a queued message can be replaced until the moment it goes on
   the air, and carrier sense hears every transmission started before it.
   Without a MAC (``none``) a message starts as soon as the transmitter is free.
2. **Fragmentation.** A ``bytes`` payload is cut into fragments of at most
   ``fragment_capacity_bytes`` (``mtu_bytes - frame_overhead_bytes``); a list
   of fragments (e.g. MAVLink frames from :mod:`links.negotiation.codec`) is sent one
   fragment per list item. Each fragment costs ``len + frame_overhead_bytes``
   bytes on the wire. Fragments follow each other back to back.
3. **Serialization.** ``ceil(wire_bits * 1e9 / bitrate_bps)`` ns per fragment,
   computed exactly in rational arithmetic (a fragment has not arrived until
   its last bit has, so partial nanoseconds round up).
4. **Propagation.** ``range / propagation_speed_mps``, with the range from
   ``position_of`` at the offer time ``t`` (not at the later transmit time,
   so the network never asks for positions in the future), rounded to the
   nearest ns (ties to even), the same for every fragment.
5. **Latency + jitter**, once per message after the last fragment is received,
   each rounded to the nearest ns. Unless ``reorder`` is set, a message is never
   delivered before an earlier message on the same link (``src, dst``).

So ``delivery = tx_start(first) + sum(serialization) + propagation + latency + jitter``,
and the ``ideal`` preset delivers at exactly ``t``.

Losses (a message arrives only when every fragment does)
--------------------------------------------------------
- ``loss``: the link's random loss model, one draw per fragment.
- ``outside_slot`` (TDMA): a fragment whose reception ends after its slot's
  transmit window plus the guard time (a sender further away than the guard covers).
- ``half_duplex``: on a half-duplex link (or medium) the receiver is deaf while
  it transmits on a half-duplex link or the medium, and for ``turnaround_ms``
  after (the transmitting link's turnaround); a fragment whose reception
  overlaps that window is lost.
- ``collision``: on a shared medium every transmission reaches every other
  member node (each with its own propagation delay); two receptions that
  overlap in time at a node destroy each other's fragments there.

Intervals are half-open ``[start, end)``: back-to-back receptions do not collide.

Causality
---------
Offers must come in non-decreasing time order, and never before the last
``deliveries_until`` time. A delivery returned by ``deliveries_until(t)`` is
final: everything that could still disturb it would start at or after ``t``.

Randomness
----------
Every ordered pair ``(src, dst)`` has its own ``numpy.random.Generator`` seeded
with ``[seed, src, dst]`` (node ids are non-negative integers), so a run is
reproducible to the bit and adding a link leaves the draws of the others
untouched; a random MAC draws from one generator per node (see
:mod:`links.modem.mac`). The loss and jitter draws of a message are made when it
goes on the air, in queue order. Per fragment the loss model draws (none: no draw; Bernoulli: one
uniform; Gilbert-Elliott: one for the state transition, one for the loss;
range-dependent: one uniform); per delivered-or-not message the jitter model
draws once (none: no draw).
"""

from __future__ import annotations

import bisect
import heapq
import math
from collections import deque
from collections.abc import Callable, Iterable, Mapping, Sequence
from dataclasses import dataclass, field
from types import MappingProxyType
from typing import NamedTuple, Optional, Union

import numpy as np
import pyarrow as pa

from links.clock import NS_PER_S, to_ns
from links.errors import LinkConfigError, LinkError
from links.modem.airtime import propagation_ns, serialization_ns
from links.modem.events import DROP_CAUSES, EventLog, MessageTag
from links.modem.mac import Attempt, MediumAccess, NoMac
from links.modem.model import (
    BernoulliLoss,
    ExponentialJitter,
    GilbertElliottLoss,
    LinkParams,
    NoJitter,
    NoLoss,
    NormalJitter,
    RangeDependentLoss,
    UniformJitter,
)
from links.modem.presets import resolve_link

NodeId = int
PositionOf = Callable[[NodeId, int], Sequence[float]]

__all__ = ["Delivery", "Network", "NetworkCounters", "SharedMedium", "ChannelUsage", "fully_connected",
           "serialization_ns", "propagation_ns"]


@dataclass(frozen=True)
class SharedMedium:
    """All ``nodes`` share one channel with parameters ``params``.

    Every transmission is heard by every other member; overlapping receptions
    collide; each node has one FIFO transmitter.
    """

    params: LinkParams
    nodes: tuple[NodeId, ...]

    def __post_init__(self) -> None:
        if len(set(self.nodes)) != len(self.nodes) or len(self.nodes) < 2:
            raise LinkError(f"shared medium needs >= 2 distinct nodes, got {self.nodes!r}")
        for node in self.nodes:
            _check_node_id(node)


@dataclass(frozen=True)
class Delivery:
    """A message that arrived completely.

    Attributes
    ----------
    t_ns
        Delivery time on the virtual clock.
    src, dst
        Transmitter and receiver.
    message_id, kind
        As given to :meth:`Network.offer`.
    fragments
        The fragments as offered (for a codec: one MAVLink frame each).
    offered_ns
        When the message was offered.
    """

    t_ns: int
    src: NodeId
    dst: NodeId
    message_id: int
    kind: str
    fragments: tuple[bytes, ...]
    offered_ns: int

    @property
    def payload(self) -> bytes:
        """The fragments joined back together."""
        return b"".join(self.fragments)

    @property
    def delay_ns(self) -> int:
        """Delivery time minus offer time."""
        return self.t_ns - self.offered_ns


@dataclass(frozen=True)
class NetworkCounters:
    """Totals since the network was created.

    Attributes
    ----------
    messages_offered
        Messages offered (a message to several destinations counts once per destination).
    messages_delivered, messages_dropped, messages_in_flight
        Outcomes; ``offered = delivered + dropped + in_flight``.
    drops_by_cause
        Dropped messages per cause (all of :data:`DROP_CAUSES` present).
    wire_bits_sent
        Per transmitting node: bits put on the wire (payload + overhead, every
        transmitted fragment, lost or not; a broadcast on a shared medium once).
    payload_bits_sent
        Per transmitting node: payload bits of messages accepted for transmission
        (per destination).
    payload_bits_delivered
        Per receiving node: payload bits of delivered messages.
    """

    messages_offered: int
    messages_delivered: int
    messages_dropped: int
    messages_in_flight: int
    drops_by_cause: Mapping[str, int]
    wire_bits_sent: Mapping[NodeId, int]
    payload_bits_sent: Mapping[NodeId, int]
    payload_bits_delivered: Mapping[NodeId, int]


class _LinkTiming:
    """What one link's parameters fix for every message on it, worked out once (per transmitter).

    Serialization times are kept per fragment size: a codec's frames come in a few sizes.
    """

    __slots__ = ("params", "fragment_capacity", "overhead", "replace", "latency_ns", "turnaround_ns",
                 "_serialization")

    def __init__(self, params: LinkParams) -> None:
        self.params = params
        self.fragment_capacity = params.fragment_capacity_bytes
        self.overhead = params.frame_overhead_bytes
        self.replace = params.queue_policy == "replace"
        self.latency_ns = _ms_to_ns(params.latency_ms)
        self.turnaround_ns = _ms_to_ns(params.turnaround_ms)
        self._serialization: dict[int, int] = {}

    def serialization_ns(self, wire_bytes: int) -> int:
        ns = self._serialization.get(wire_bytes)
        if ns is None:
            ns = self._serialization[wire_bytes] = serialization_ns(wire_bytes, self.params.bitrate_bps)
        return ns

    def propagation_ns(self, range_m: float) -> int:
        return propagation_ns(range_m, self.params.propagation_speed_mps)


@dataclass(slots=True)
class _Queued:
    """A message accepted by a transmitter and not yet on the air."""

    offered_ns: int
    destinations: tuple[NodeId, ...]
    link: _LinkTiming
    pieces: list[bytes]
    wire_sizes: list[int]
    tag: MessageTag  # sender, message id, kind, fragment count and the message's sizes
    orders: tuple[int, ...]  # per destination: its place among offers (ties between deliveries)
    ranges: dict  # node -> range at the offer time, for every node that hears the transmission
    # What the MAC sees of it (and its per-message MAC state); made at its first attempt, since
    # most queued messages are replaced before they get one.
    attempt: Optional[Attempt] = None

    @property
    def wire_total(self) -> int:
        return self.tag.wire_bytes


@dataclass(slots=True)
class _InFlight:
    """One destination's reception of a message put on the air.

    Fragment ``i`` is sent over ``schedule[i]`` = ``(tx_start, tx_end, transmission id)`` and
    received ``propagation_ns`` later; ``randomly_lost[i]`` is its loss draw.
    """

    order: int
    dst: NodeId
    tag: MessageTag  # the message's, with this dst
    queued: _Queued  # the message as it was queued (its pieces, sizes, link and offer time)
    schedule: list[tuple[int, int, int]]
    propagation_ns: int
    randomly_lost: list[bool]
    delivery_ns: int
    range_m: float
    rx_deadline_ns: Optional[int]

    def reception(self, index: int) -> tuple[int, int, int]:
        """Fragment ``index``'s reception start and end at ``dst``, and its transmission id."""
        tx_start, tx_end, transmission_id = self.schedule[index]
        return tx_start + self.propagation_ns, tx_end + self.propagation_ns, transmission_id


@dataclass
class _PairState:
    """Per ordered pair: its random stream, Gilbert-Elliott state, last delivery time."""

    rng: np.random.Generator
    in_bad_state: bool = False
    last_delivery_ns: int = -1


@dataclass
class _Transmitter:
    """One FIFO transmitter: its queue and the message on the air (until ``free_at_ns``)."""

    key: object
    link: _LinkTiming
    hearers: tuple[NodeId, ...]  # every node its transmissions reach (ranges are taken at each offer)
    free_at_ns: int = 0
    on_air_bytes: int = 0
    queue: deque = field(default_factory=deque)  # of _Queued, oldest first
    attempt_pending: bool = False


class ChannelUsage(NamedTuple):
    """How busy the medium was, from every fragment put on the air.

    Attributes
    ----------
    utilization
        Fraction of the time at least one transmission was on the air.
    max_concurrent
        Most transmissions on the air at one instant (1 for a collision-free MAC).
    peak_bits_per_s
        Largest bits on the air (all transmitters) in one window, per second.
    """

    utilization: float
    max_concurrent: int
    peak_bits_per_s: float


class _BusyIntervals:
    """One node's busy intervals ``(start, end, tag)``, sorted by start, with overlap queries.

    A query looks only at the intervals that can overlap it: those starting
    after ``start - longest`` (the longest interval held) and not after its
    end, found by bisection. Pruning drops a prefix. So an overloaded link
    with an unbounded queue, which keeps thousands of future transmissions
    scheduled, costs O(log n + k) per fragment instead of O(n).
    """

    def __init__(self) -> None:
        self._starts: list[int] = []
        self._items: list[tuple[int, int, int]] = []
        self._longest = 0

    def add(self, start: int, end: int, tag: int = -1) -> None:
        i = bisect.bisect_right(self._starts, start)
        self._starts.insert(i, start)
        self._items.insert(i, (start, end, tag))
        self._longest = max(self._longest, end - start)

    def candidates(self, start: int, end: int) -> list[tuple[int, int, int]]:
        """Every interval that may overlap ``[start, end]`` (a superset: callers test overlap)."""
        lo = bisect.bisect_left(self._starts, start - self._longest)
        hi = bisect.bisect_right(self._starts, max(start, end))
        return self._items[lo:hi]

    def prune(self, horizon: int) -> None:
        """Forget intervals that end by ``horizon`` (at least all that start ``longest`` before it)."""
        cut = bisect.bisect_left(self._starts, horizon - self._longest)
        if cut:
            del self._starts[:cut]
            del self._items[:cut]


def _busy_intervals(per_node: dict[NodeId, _BusyIntervals], node: NodeId) -> _BusyIntervals:
    """``node``'s intervals in ``per_node``, made empty at first use."""
    intervals = per_node.get(node)
    if intervals is None:
        intervals = per_node[node] = _BusyIntervals()
    return intervals


def _check_node_id(node: object) -> None:
    if isinstance(node, bool) or not isinstance(node, (int, np.integer)) or node < 0:
        raise LinkError(f"node ids must be non-negative integers, got {node!r}")


def fully_connected(nodes: Iterable[NodeId], params: LinkParams) -> dict[tuple[NodeId, NodeId], LinkParams]:
    """Directed links ``i -> j`` for every ordered pair of distinct ``nodes``, all with ``params``."""
    node_list = list(nodes)
    return {(i, j): params for i in node_list for j in node_list if i != j}


def _ms_to_ns(milliseconds: float) -> int:
    return to_ns(milliseconds / 1000.0)


def _check_mac(mac: object, shared_medium: bool) -> MediumAccess:
    if not isinstance(mac, MediumAccess):
        raise LinkConfigError(f"mac: expected a medium access rule of links.modem.mac, got {type(mac).__name__}")
    if mac.needs_shared_medium and not shared_medium:
        raise LinkConfigError(f"mac: {mac.kind} needs a shared medium (Network(medium=...)), not directed links")
    return mac


class Network:
    """Emulated modems between nodes, advanced by offers and delivery queries.

    Parameters
    ----------
    links
        Directed links ``{(src, dst): LinkParams}`` (see :func:`fully_connected`).
    medium
        Instead of ``links``: one shared channel for a set of nodes.
    seed
        Network seed; the stream of pair ``(src, dst)`` is seeded with ``[seed, src, dst]``.
    position_of
        ``position_of(node, t_ns) -> (north, east[, down])`` in metres; ranges are
        Euclidean distances. ``None`` puts every node at the origin.
    mac
        Medium access: a rule of :mod:`links.modem.mac` or any object with the
        attributes of :class:`links.modem.mac.MediumAccess`; default none. The
        network opens it once (its agent holds the MAC's state) and asks the
        agent at every attempt and every transmission start.

    Raises
    ------
    links.errors.LinkError
        Neither or both of ``links`` and ``medium``, bad node ids, negative seed.
    links.errors.LinkConfigError
        A random-access MAC on directed links, a TDMA node without a slot.
    """

    def __init__(
        self,
        links: Optional[Mapping[tuple[NodeId, NodeId], LinkParams]] = None,
        *,
        medium: Optional[SharedMedium] = None,
        seed: int = 0,
        position_of: Optional[PositionOf] = None,
        mac: MediumAccess = NoMac(),
    ) -> None:
        if (links is None) == (medium is None):
            raise LinkError("Network needs exactly one of links= (directed) or medium= (shared)")
        if isinstance(seed, bool) or not isinstance(seed, (int, np.integer)) or seed < 0:
            raise LinkError(f"network seed must be a non-negative integer, got {seed!r}")
        self._seed = int(seed)
        self._medium = medium
        self._position_of = position_of
        if links is not None:
            checked: dict[tuple[NodeId, NodeId], LinkParams] = {}
            for key, params in links.items():
                if not (isinstance(key, tuple) and len(key) == 2):
                    raise LinkError(f"link keys must be (src, dst) tuples, got {key!r}")
                src, dst = key
                _check_node_id(src)
                _check_node_id(dst)
                if src == dst:
                    raise LinkError(f"link {src}->{dst}: a node cannot link to itself")
                if not isinstance(params, LinkParams):
                    raise LinkError(f"link {src}->{dst}: expected LinkParams, got {type(params).__name__}")
                checked[(int(src), int(dst))] = params
            self._links: Mapping[tuple[NodeId, NodeId], LinkParams] = MappingProxyType(checked)
        else:
            assert medium is not None
            self._links = MappingProxyType(fully_connected(medium.nodes, medium.params))
        self._mac = _check_mac(mac, shared_medium=medium is not None)
        self._mac_agent = mac.open(self._seed, sorted({src for src, _ in self._links}), self.carrier_busy)
        self._pairs: dict[tuple[NodeId, NodeId], _PairState] = {}
        self._transmitters: dict[object, _Transmitter] = {}
        # Transmission attempts due: (time, offer order of the head message, sequence, transmitter key).
        self._attempts: list[tuple[int, int, int, object]] = []
        self._attempt_seq = 0
        self._pending: list[tuple[int, int, _InFlight]] = []
        # Busy intervals per node: transmitting (half-duplex) and frames on the air arriving (medium).
        self._deaf: dict[NodeId, _BusyIntervals] = {}
        self._arrivals: dict[NodeId, _BusyIntervals] = {}
        # Earliest reception start among pending messages: a heap with lazy deletion.
        self._rx_starts: list[tuple[int, int]] = []
        self._pending_orders: set[int] = set()
        self._pruned_until_ns = -1  # the horizon of the last pruning
        self._events = EventLog()
        self._order = 0
        self._transmission_ids = 0
        self._last_offer_ns = 0
        self._watermark_ns = 0
        self._offered = 0
        self._delivered = 0
        self._drops = dict.fromkeys(DROP_CAUSES + tuple(c for c in mac.drop_causes if c not in DROP_CAUSES), 0)
        self._wire_bits: dict[NodeId, int] = {}
        self._air_time: list[tuple[NodeId, int, int, int]] = []  # (src, start, end, bits) per fragment
        self._payload_bits_sent: dict[NodeId, int] = {}
        self._payload_bits_delivered: dict[NodeId, int] = {}

    @classmethod
    def from_preset(
        cls,
        preset: Union[str, LinkParams],
        nodes: Sequence[NodeId],
        *,
        overrides: Optional[Mapping[str, object]] = None,
        shared_medium: bool = False,
        seed: int = 0,
        position_of: Optional[PositionOf] = None,
        path: str = "network",
        mac: MediumAccess = NoMac(),
    ) -> "Network":
        """A network of ``nodes``, all linked by one preset with overrides.

        Parameters
        ----------
        preset
            Preset name (see :func:`links.modem.presets.preset_names`) or parameters.
        nodes
            Node ids (vehicle ids).
        overrides
            Field overrides, as for :func:`links.modem.presets.resolve_link`.
        shared_medium
            One shared channel for all nodes (collisions) instead of a directed
            link for every ordered pair.
        seed, position_of, mac
            As for :class:`Network`.
        path
            Field-path prefix for configuration errors.

        Raises
        ------
        links.errors.LinkConfigError
            Unknown preset or invalid overrides.
        """
        params = resolve_link(preset, overrides, path=path)
        if shared_medium:
            return cls(medium=SharedMedium(params, tuple(nodes)), seed=seed, position_of=position_of, mac=mac)
        return cls(fully_connected(nodes, params), seed=seed, position_of=position_of, mac=mac)

    @property
    def mac(self) -> MediumAccess:
        """The medium access rule."""
        return self._mac

    # ------------------------------------------------------------------ queries

    @property
    def links(self) -> Mapping[tuple[NodeId, NodeId], LinkParams]:
        """The directed links (for a shared medium: every ordered pair of members)."""
        return self._links

    @property
    def medium(self) -> Optional[SharedMedium]:
        """The shared medium, or ``None`` for directed links."""
        return self._medium

    def link(self, src: NodeId, dst: NodeId) -> LinkParams:
        """Parameters of ``src -> dst``; :class:`LinkError` if there is no such link."""
        try:
            return self._links[(src, dst)]
        except KeyError:
            raise LinkError(f"no link {src}->{dst}; links: {sorted(self._links)}") from None

    @property
    def counters(self) -> NetworkCounters:
        """A snapshot of the totals."""
        dropped = sum(self._drops.values())
        return NetworkCounters(
            messages_offered=self._offered,
            messages_delivered=self._delivered,
            messages_dropped=dropped,
            messages_in_flight=self._offered - self._delivered - dropped,
            drops_by_cause=MappingProxyType(dict(self._drops)),
            wire_bits_sent=MappingProxyType(dict(self._wire_bits)),
            payload_bits_sent=MappingProxyType(dict(self._payload_bits_sent)),
            payload_bits_delivered=MappingProxyType(dict(self._payload_bits_delivered)),
        )

    def wire_bits_transmitted(self, t_ns: int) -> dict[NodeId, float]:
        """Per transmitting node: bits actually on the air by ``t_ns``.

        :attr:`counters` counts a message's bits when it is accepted into the
        queue; this counts only what the modem has transmitted by ``t_ns``
        (a fragment in progress pro rata), so a rate from it never exceeds the
        bitrate.
        """
        out: dict[NodeId, float] = {}
        for src, start, end, bits in self._air_time:
            if start >= t_ns:
                continue
            share = 1.0 if end <= t_ns or end == start else (t_ns - start) / (end - start)
            out[src] = out.get(src, 0.0) + bits * share
        return out

    def channel_usage(self, t_ns: int, window_ns: int = NS_PER_S) -> ChannelUsage:
        """How busy the medium was over ``[0, t_ns)``: utilization, concurrency, peak bits per second.

        Every transmitter's fragments count, on directed links as on a shared
        medium (an acoustic channel is one medium either way). The peak is the
        largest total of bits on the air in one of the consecutive windows of
        ``window_ns`` (a fragment spanning two windows counts pro rata).
        """
        if t_ns <= 0:
            raise LinkError(f"channel_usage: t_ns must be positive, got {t_ns}")
        spans = sorted((start, min(end, t_ns), bits * (min(end, t_ns) - start) / (end - start))
                       for _, start, end, bits in self._air_time if start < t_ns and end > start)
        busy, covered_until = 0, 0
        edges: list[tuple[int, int]] = []
        windows = np.zeros(-(-t_ns // window_ns))
        for start, end, bits in spans:
            busy += max(0, end - max(start, covered_until))
            covered_until = max(covered_until, end)
            edges += [(start, 1), (end, -1)]
            for w in range(start // window_ns, (end - 1) // window_ns + 1):
                overlap = min(end, (w + 1) * window_ns) - max(start, w * window_ns)
                windows[w] += bits * overlap / (end - start)
        concurrent = peak = 0
        for _, change in sorted(edges):  # (an end sorts before a start at the same instant: half-open)
            concurrent += change
            peak = max(peak, concurrent)
        return ChannelUsage(busy / t_ns, peak, float(windows.max()) * NS_PER_S / window_ns if len(windows) else 0.0)

    def events_table(self) -> pa.Table:
        """Every event so far, ordered by ``time_ns`` (ties: in the order they were logged).

        Returns
        -------
        pyarrow.Table
            With schema :data:`~links.modem.events.EVENTS_SCHEMA`.
        """
        return self._events.table()

    # ------------------------------------------------------------------ offering

    def offer(
        self,
        t_ns: int,
        src: NodeId,
        dst: Union[NodeId, Sequence[NodeId]],
        payload: Union[bytes, Sequence[bytes]],
        message_id: int,
        kind: str = "negotiation",
    ) -> None:
        """Hand a message to ``src``'s modem at time ``t_ns``.

        Parameters
        ----------
        t_ns
            Offer time; not before the previous offer nor the last ``deliveries_until``.
        src
            Transmitting node.
        dst
            Receiving node, or several: on directed links one copy per link, on a
            shared medium one broadcast transmission heard by all.
        payload
            ``bytes`` (fragmented to the link's MTU here) or a sequence of
            fragments, each at most ``fragment_capacity_bytes``.
        message_id
            Caller's id, echoed in deliveries and events (an integer).
        kind
            Free label carried into deliveries and events.

        Raises
        ------
        links.errors.LinkError
            Time going backwards, unknown link, fragment larger than the MTU allows.
        """
        t_ns = self._check_offer_time(t_ns)
        destinations = [dst] if isinstance(dst, (int, np.integer)) else list(dst)
        if not destinations:
            raise LinkError("offer: no destination")
        if len(set(destinations)) != len(destinations):
            raise LinkError(f"offer: repeated destination in {destinations!r}")
        if isinstance(message_id, bool) or not isinstance(message_id, (int, np.integer)):
            raise LinkError(f"offer: message_id must be an integer, got {message_id!r}")
        for node in destinations:
            self.link(src, node)
        self._run_attempts(t_ns)
        if self._medium is None:
            for node in destinations:
                self._enqueue(t_ns, src, (node,), payload, int(message_id), kind, transmitter_key=(src, node))
        else:
            self._enqueue(t_ns, src, tuple(destinations), payload, int(message_id), kind, transmitter_key=src)

    def _check_offer_time(self, t_ns: int) -> int:
        if isinstance(t_ns, bool) or not isinstance(t_ns, (int, np.integer)):
            raise LinkError(f"offer: t_ns must be an integer number of nanoseconds, got {t_ns!r}")
        t_ns = int(t_ns)
        floor = max(self._last_offer_ns, self._watermark_ns)
        if t_ns < floor:
            raise LinkError(f"offer at {t_ns} ns is before an earlier offer or delivery query ({floor} ns)")
        self._last_offer_ns = t_ns
        return t_ns

    @staticmethod
    def _fragments(payload: Union[bytes, Sequence[bytes]], link: _LinkTiming) -> list[bytes]:
        capacity = link.fragment_capacity
        if isinstance(payload, (bytes, bytearray, memoryview)):
            data = bytes(payload)
            if capacity is None or len(data) <= capacity:
                return [data]
            return [data[i : i + capacity] for i in range(0, len(data), capacity)]
        fragments = list(map(bytes, payload))
        if not fragments:
            raise LinkError("offer: empty fragment list")
        if capacity is not None and max(map(len, fragments)) > capacity:
            index = next(i for i, piece in enumerate(fragments) if len(piece) > capacity)
            params = link.params
            raise LinkError(
                f"offer: fragment {index} has {len(fragments[index])} bytes, more than the link carries "
                f"per fragment ({capacity} = mtu_bytes {params.mtu_bytes} - "
                f"frame_overhead_bytes {params.frame_overhead_bytes})"
            )
        return fragments

    def _pair(self, src: NodeId, dst: NodeId) -> _PairState:
        state = self._pairs.get((src, dst))
        if state is None:
            state = _PairState(rng=np.random.default_rng([self._seed, src, dst]))
            self._pairs[(src, dst)] = state
        return state

    def _new_transmitter(self, key: object, src: NodeId, dst: NodeId) -> _Transmitter:
        """The transmitter ``key`` of ``src`` (sending to ``dst`` among others), at its first message."""
        if self._medium is not None:
            hearers = tuple(node for node in self._medium.nodes if node != src)
        else:
            hearers = (dst,)
        transmitter = self._transmitters[key] = _Transmitter(key, _LinkTiming(self._links[(src, dst)]), hearers)
        return transmitter

    def _ranges(self, src: NodeId, hearers: tuple[NodeId, ...], t_ns: int) -> dict[NodeId, float]:
        """Range from ``src`` to each of ``hearers`` at ``t_ns`` (``src``'s position asked for once)."""
        position_of = self._position_of
        if position_of is None:
            return dict.fromkeys(hearers, 0.0)
        here = tuple(map(float, position_of(src, t_ns)))
        ranges = {}
        for node in hearers:
            distance = math.dist(here, tuple(map(float, position_of(node, t_ns))))
            if not math.isfinite(distance):
                raise LinkError(f"position_of gave a non-finite range {src}->{node} at {t_ns} ns")
            ranges[node] = distance
        return ranges

    def _queue_has_room(self, transmitter: _Transmitter, t_ns: int, wire_bytes: int, params: LinkParams) -> bool:
        on_air = transmitter.free_at_ns > t_ns
        if params.queue_limit_messages is not None and len(transmitter.queue) + on_air >= params.queue_limit_messages:
            return False
        if params.queue_limit_bytes is not None:
            queued = sum(q.wire_total for q in transmitter.queue) + (transmitter.on_air_bytes if on_air else 0)
            if queued + wire_bytes > params.queue_limit_bytes:
                return False
        return True

    def _enqueue(
        self,
        t_ns: int,
        src: NodeId,
        destinations: tuple[NodeId, ...],
        payload: Union[bytes, Sequence[bytes]],
        message_id: int,
        kind: str,
        transmitter_key: object,
    ) -> None:
        """Accept a message into its transmitter's queue (or drop it) and attempt it if the transmitter is idle."""
        transmitter = self._transmitters.get(transmitter_key)
        if transmitter is None:
            transmitter = self._new_transmitter(transmitter_key, src, destinations[0])
        link = transmitter.link
        pieces = self._fragments(payload, link)
        overhead = link.overhead
        if len(pieces) == 1:  # (most messages: no comprehension, no sum)
            payload_bytes = len(pieces[0])
            wire_sizes = [payload_bytes + overhead]
        else:
            wire_sizes = [len(piece) + overhead for piece in pieces]
            payload_bytes = sum(map(len, pieces))
        tag = MessageTag(src, destinations[0] if len(destinations) == 1 else None, message_id, kind, len(pieces),
                         payload_bytes, payload_bytes + overhead * len(pieces))
        for node in destinations:
            self._offered += 1
            self._events.message_to(t_ns, "send", tag, node)

        place = len(transmitter.queue)
        if link.replace:
            place = self._replace_queued(transmitter, t_ns, destinations, kind)
        if not self._queue_has_room(transmitter, t_ns, tag.wire_bytes, link.params):
            self._drop(t_ns, tag, destinations, "queue_overflow")
            return
        ranges = self._ranges(src, transmitter.hearers, t_ns)
        orders = (self._order,) if len(destinations) == 1 else tuple(range(self._order, self._order + len(destinations)))
        self._order += len(destinations)
        queued = _Queued(t_ns, destinations, link, pieces, wire_sizes, tag, orders, ranges)
        transmitter.queue.insert(place, queued)
        self._payload_bits_sent[src] = self._payload_bits_sent.get(src, 0) + 8 * payload_bytes * len(destinations)
        if not transmitter.attempt_pending:
            self._schedule_attempt(transmitter, max(t_ns, transmitter.free_at_ns))
        self._run_attempts(t_ns)

    def _replace_queued(self, transmitter: _Transmitter, t_ns: int, destinations: tuple[NodeId, ...], kind: str) -> int:
        """Drop a queued message of the same stream (cause ``replaced``); the new one's place in the queue."""
        for index, queued in enumerate(transmitter.queue):
            if queued.destinations == destinations and queued.tag.kind == kind:
                del transmitter.queue[index]
                self._drop(t_ns, queued.tag, destinations, "replaced")
                return index
        return len(transmitter.queue)

    def _drop(self, t_ns: int, tag: MessageTag, destinations: Sequence[NodeId], cause: str) -> None:
        for node in destinations:
            self._drops[cause] += 1
            self._events.message_to(t_ns, "drop", tag, node, cause)

    # ------------------------------------------------------------------ medium access

    def _schedule_attempt(self, transmitter: _Transmitter, t_ns: int) -> None:
        head = transmitter.queue[0]
        heapq.heappush(self._attempts, (t_ns, head.orders[0], self._attempt_seq, transmitter.key))
        self._attempt_seq += 1
        transmitter.attempt_pending = True

    def _run_attempts(self, t_ns: int) -> None:
        """Process every transmission attempt due at or before ``t_ns``, in time order."""
        while self._attempts and self._attempts[0][0] <= t_ns:
            when, _, _, key = heapq.heappop(self._attempts)
            transmitter = self._transmitters[key]
            transmitter.attempt_pending = False
            self._attempt(transmitter, when)

    def _attempt(self, transmitter: _Transmitter, s_ns: int) -> None:
        """The head of the queue at ``s_ns``: put it on the air, make it wait, or drop it (the MAC decides)."""
        while transmitter.queue:
            head = transmitter.queue[0]
            if head.attempt is None:
                head.attempt = Attempt(head.tag.src, head.wire_sizes, head.link.params.bitrate_bps)
            decision = self._mac_agent.attempt(head.attempt, s_ns)
            if decision.drop:
                transmitter.queue.popleft()
                self._drop(s_ns, head.tag, head.destinations, decision.cause)
                continue
            if decision.wait_ns:
                self._events.mac(s_ns, decision.event, head.tag.src, head.tag, cause=decision.cause,
                                 delay_ns=decision.wait_ns)
                self._schedule_attempt(transmitter, s_ns + decision.wait_ns)
                return
            transmitter.queue.popleft()
            self._start_transmission(transmitter, head, s_ns)
            if transmitter.queue:
                self._schedule_attempt(transmitter, transmitter.free_at_ns)
            return

    def carrier_busy(self, node: NodeId, t_ns: int) -> bool:
        """Carrier sense: does ``node`` hear a transmission at ``t_ns``? (What a MAC asks.)"""
        arrivals = self._arrivals.get(node)
        if arrivals is None:
            return False
        return any(start <= t_ns < end for start, end, _ in arrivals.candidates(t_ns, t_ns))

    def _start_transmission(self, transmitter: _Transmitter, message: _Queued, start_ns: int) -> None:
        """Put ``message``'s fragments on the air back to back from ``start_ns``; schedule its receptions."""
        link, src = message.link, message.tag.src
        schedule = []  # per fragment: (tx_start, tx_end, transmission id)
        start = start_ns
        for size in message.wire_sizes:
            end = start + link.serialization_ns(size)
            schedule.append((start, end, self._transmission_ids))
            self._air_time.append((src, start, end, 8 * size))
            self._transmission_ids += 1
            start = end
        transmitter.free_at_ns = start
        transmitter.on_air_bytes = message.wire_total
        self._wire_bits[src] = self._wire_bits.get(src, 0) + 8 * message.wire_total
        on_air = self._mac_agent.on_air(transmitter.key, src, start_ns)
        for event in on_air.events:
            self._events.mac(event.t_ns, event.event, src, delay_ns=event.delay_ns)
        for index, (tx_start, _tx_end, _tid) in enumerate(schedule):
            self._events.fragment(tx_start, "fragment", message.tag, index, len(message.pieces[index]),
                                  message.wire_sizes[index])
        if link.params.half_duplex:
            _busy_intervals(self._deaf, src).add(start_ns, start + link.turnaround_ns)
        # Propagation delay to every node that hears it: on a shared medium every member but the sender.
        delays = {node: link.propagation_ns(range_m) for node, range_m in message.ranges.items()}
        if self._medium is not None:
            for node, delay in delays.items():
                arrivals = _busy_intervals(self._arrivals, node)
                for tx_start, tx_end, tid in schedule:
                    arrivals.add(tx_start + delay, tx_end + delay, tid)
        for node, order in zip(message.destinations, message.orders):
            self._schedule_reception(message, schedule, node, order, delays[node], on_air.rx_deadline_ns)

    def _schedule_reception(self, message: _Queued, schedule: list[tuple[int, int, int]], dst: NodeId, order: int,
                            delay_ns: int, rx_deadline_ns: Optional[int]) -> None:
        """Draw ``dst``'s losses (one per fragment, in order) and jitter; its delivery time; keep it pending."""
        link, tag = message.link, message.tag
        params = link.params
        pair = self._pair(tag.src, dst)
        range_m = message.ranges[dst]
        randomly_lost = [self._draw_loss(pair, params, range_m) for _ in schedule]
        delivery = schedule[-1][1] + delay_ns + link.latency_ns + self._draw_jitter_ns(pair, params)
        if not params.reorder:
            delivery = max(delivery, pair.last_delivery_ns)
            pair.last_delivery_ns = delivery
        receiver_tag = tag if tag.dst is not None else tag._replace(dst=dst)  # (a broadcast's tag names no dst)
        in_flight = _InFlight(order, dst, receiver_tag, message, schedule, delay_ns, randomly_lost, delivery, range_m,
                              rx_deadline_ns)
        heapq.heappush(self._pending, (delivery, order, in_flight))
        heapq.heappush(self._rx_starts, (schedule[0][0] + delay_ns, order))
        self._pending_orders.add(order)

    @staticmethod
    def _draw_loss(pair: _PairState, params: LinkParams, range_m: float) -> bool:
        loss = params.loss
        if isinstance(loss, NoLoss):
            return False
        rng = pair.rng
        if isinstance(loss, BernoulliLoss):
            return bool(rng.random() < loss.p)
        if isinstance(loss, GilbertElliottLoss):
            if pair.in_bad_state:
                if rng.random() < loss.r:
                    pair.in_bad_state = False
            elif rng.random() < loss.p:
                pair.in_bad_state = True
            probability = loss.loss_bad if pair.in_bad_state else loss.loss_good
            return bool(rng.random() < probability)
        if isinstance(loss, RangeDependentLoss):
            return bool(rng.random() < loss.packet_error_rate(range_m))
        raise LinkError(f"unsupported loss model {loss!r}")

    @staticmethod
    def _draw_jitter_ns(pair: _PairState, params: LinkParams) -> int:
        jitter = params.jitter
        if isinstance(jitter, NoJitter):
            return 0
        rng = pair.rng
        if isinstance(jitter, UniformJitter):
            return _ms_to_ns(rng.uniform(0.0, jitter.width_ms))
        if isinstance(jitter, NormalJitter):
            if jitter.sigma_ms == 0:
                return _ms_to_ns(jitter.mean_ms)
            while True:  # truncated at 0 by resampling; acceptance >= 1/2 since mean >= 0
                value = rng.normal(jitter.mean_ms, jitter.sigma_ms)
                if value >= 0.0:
                    return _ms_to_ns(value)
        if isinstance(jitter, ExponentialJitter):
            return _ms_to_ns(rng.exponential(jitter.mean_ms)) if jitter.mean_ms > 0 else 0
        raise LinkError(f"unsupported jitter model {jitter!r}")

    # ------------------------------------------------------------------ delivering

    def deliveries_until(self, t_ns: int) -> list[Delivery]:
        """Remove and return every message delivered at or before ``t_ns``, in time order.

        Messages whose fate is decided by then (delivered or dropped) are logged.
        After this call, offers must have ``t_ns`` or later.

        Parameters
        ----------
        t_ns
            Virtual time; not before an earlier query.

        Returns
        -------
        list of Delivery
            Ordered by delivery time, ties in offer order.
        """
        if isinstance(t_ns, bool) or not isinstance(t_ns, (int, np.integer)):
            raise LinkError(f"deliveries_until: t_ns must be an integer, got {t_ns!r}")
        t_ns = int(t_ns)
        if t_ns < self._watermark_ns:
            raise LinkError(f"deliveries_until({t_ns}) is before an earlier query ({self._watermark_ns} ns)")
        self._watermark_ns = t_ns
        self._run_attempts(t_ns)
        delivered = []
        while self._pending and self._pending[0][0] <= t_ns:
            _, order, message = heapq.heappop(self._pending)
            self._pending_orders.discard(order)
            delivery = self._resolve(message)
            if delivery is not None:
                delivered.append(delivery)
        self._prune()
        return delivered

    def _fragment_fate(self, message: _InFlight, index: int, start: int, end: int, transmission_id: int) -> Optional[str]:
        """Why fragment ``index``, received over ``[start, end)``, is lost at ``message.dst``; None if it is not."""
        if message.randomly_lost[index]:
            return "loss"
        if message.rx_deadline_ns is not None and end > message.rx_deadline_ns:
            return "outside_slot"
        if message.queued.link.params.half_duplex and message.dst in self._deaf:
            for deaf_start, deaf_end, _ in self._deaf[message.dst].candidates(start, end):
                if deaf_start < end and start < deaf_end or deaf_start <= start < deaf_end:
                    return "half_duplex"
        if self._medium is not None and message.dst in self._arrivals:
            for other_start, other_end, tid in self._arrivals[message.dst].candidates(start, end):
                if tid != transmission_id and other_start < end and start < other_end:
                    return "collision"
        return None

    def _resolve(self, message: _InFlight) -> Optional[Delivery]:
        tag, sent = message.tag, message.queued
        first_cause = None
        first_time = 0
        for index in range(tag.fragment_count):
            start, end, transmission_id = message.reception(index)
            cause = self._fragment_fate(message, index, start, end, transmission_id)
            if cause is None:
                continue
            self._events.fragment(end, "fragment_drop", tag, index, len(sent.pieces[index]), sent.wire_sizes[index],
                                  cause=cause, range_m=message.range_m)
            if first_cause is None:
                first_cause, first_time = cause, end
        if first_cause is not None:
            self._drops[first_cause] += 1
            self._events.message(first_time, "drop", tag, cause=first_cause, range_m=message.range_m)
            return None
        self._delivered += 1
        self._payload_bits_delivered[message.dst] = (
            self._payload_bits_delivered.get(message.dst, 0) + 8 * tag.payload_bytes
        )
        self._events.message(message.delivery_ns, "delivery", tag, delay_ns=message.delivery_ns - sent.offered_ns,
                             range_m=message.range_m)
        return Delivery(
            t_ns=message.delivery_ns,
            src=tag.src,
            dst=message.dst,
            message_id=tag.message_id,
            kind=tag.kind,
            fragments=tuple(sent.pieces),
            offered_ns=sent.offered_ns,
        )

    def _prune(self) -> None:
        """Forget busy intervals that can no longer overlap a pending or future reception."""
        while self._rx_starts and self._rx_starts[0][1] not in self._pending_orders:
            heapq.heappop(self._rx_starts)  # that message was resolved
        horizon = min(self._watermark_ns, self._rx_starts[0][0]) if self._rx_starts else self._watermark_ns
        if horizon == self._pruned_until_ns:
            return  # (a pending reception holds the horizon; what was added since goes when it moves on)
        self._pruned_until_ns = horizon
        for intervals in self._deaf.values():
            intervals.prune(horizon)
        for intervals in self._arrivals.values():
            intervals.prune(horizon)
