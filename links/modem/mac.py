"""Medium access control (MAC): when a node's modem may put its next queued message on the air.

Each MAC kind is one *rule*: a frozen object holding its parameters (what a
config gives, resolved against the links and the largest message) whose
:meth:`~MediumAccess.open` gives one network its running MAC (a
:class:`MacAgent`: the slot bookkeeping, back-off counters and random stream
are the agent's own). The network (:mod:`links.modem.network`) keeps the
medium, the queues, propagation, loss and the event log, and asks the agent

- at each *attempt* (a transmitter is free and has a message at the head of
  its queue): :meth:`MacAgent.attempt` answers transmit now, wait (the network
  logs the wait as a ``defer`` / ``backoff`` row and attempts again then) or
  drop (with a cause); for carrier sense the agent asks the network what a node
  hears (the ``carrier_busy`` it was opened with);
- when a message goes on the air: :meth:`MacAgent.on_air` answers by when its
  receptions must end (else they are lost, ``outside_slot``) and which MAC rows
  to log (a TDMA ``slot``).

So a new MAC is one rule and one agent in this module (its kind added to the
registry below if a config should name it); any object with the attributes of
:class:`MediumAccess` plugs into :class:`~links.modem.network.Network` as it is.
The MAC knows sizes, times and (for carrier sense) what the node hears; it
knows nothing about what the bytes mean. Anchors: UnetStack's MAC service (TDMA
and ALOHA without a reservation handshake, ``AlohaACS``: ALOHA with carrier
sensing) and the binary exponential back-off of IEEE 802.15.4 CSMA-CA.

Kinds (``kind`` field of the config):

``none``
    Transmit as soon as the transmitter is free (the network's behaviour
    before MACs existed; the default).
``tdma``
    Time-division: a cycle of equal slots, each owned by one node
    (``schedule``, in cycle order; a node may own several). A node transmits
    only inside the *transmit window* of its own slots, the slot minus the guard
    time (the propagation time over ``max_range_m``) and the half-duplex
    turnaround, and only a message whose whole air time fits in what is left of
    the window; otherwise it waits for its next slot (a ``defer`` event). A
    reception that ends after the window plus the guard (the sender was
    further away than ``max_range_m``) arrives outside its slot and is dropped
    (cause ``outside_slot``); a message longer than the window can never be
    sent (``slot_overrun``). Works on directed links and on a shared medium.
``aloha``
    Pure ALOHA: transmit when the transmitter is free, after an optional
    uniform random delay in ``[0, max_delay_ms]`` per message (a ``backoff``
    event) that de-synchronises nodes which would otherwise always start
    together. Needs a shared medium.
``csma``
    Carrier sense with random back-off, as IEEE 802.15.4's unslotted CSMA-CA
    (UnetStack's ``AlohaACS`` senses the carrier the same way): before each
    carrier sense the node waits ``uniform(0, 2**e) * backoff_ms`` (``e`` from
    ``min_exponent``, +1 after each busy channel, at most ``max_exponent``; a
    ``backoff`` event), then listens; if it hears a reception in progress it
    backs off again, and after ``max_backoffs`` busy channels the message is
    dropped (``channel_busy``). The first back-off keeps two nodes that get a
    message at the same instant from sensing an idle channel together. Needs a
    shared medium (it is what the node hears).

Random draws (ALOHA delays, CSMA back-offs) come from one generator per node,
seeded with ``[seed, node, 0, 1]``: a stream distinct from every link's
``[seed, src, dst]``, so a MAC leaves the link draws untouched.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Hashable, Mapping, Sequence
from dataclasses import dataclass
from functools import cached_property
from typing import Annotated, Any, ClassVar, Literal, NamedTuple, Optional, Protocol, Union, runtime_checkable

import numpy as np
from pydantic import Field, ValidationError, model_validator

from links.clock import to_ns
from links.errors import LinkConfigError, format_validation_error
from links.modem.airtime import airtime_ns, propagation_ns
from links.modem.model import LinkParams, NonNegativeFinite, PositiveFinite, _Frozen

CarrierBusy = Callable[[int, int], bool]
"""``carrier_busy(node, t_ns)``: does ``node`` hear a transmission at ``t_ns``? (The network answers.)"""


# ---------------------------------------------------------------------- what the network asks


@dataclass
class Attempt:
    """The message at the head of a transmitter's queue, as its MAC sees it.

    Attributes
    ----------
    src
        Transmitting node.
    wire_sizes
        Wire bytes of each fragment (overheads included), sent back to back.
    bitrate_bps
        The link's bitrate.
    state
        The MAC's own per-message state (e.g. back-offs so far); ``None`` until it sets one.
    """

    src: int
    wire_sizes: Sequence[int]
    bitrate_bps: float
    state: Any = None

    @property
    def airtime_ns(self) -> int:
        """Air time of the whole message."""
        return airtime_ns(self.wire_sizes, self.bitrate_bps)


class MacDecision(NamedTuple):
    """A MAC's answer to an attempt: transmit now (:data:`TRANSMIT`), wait, or drop.

    Attributes
    ----------
    wait_ns
        > 0: attempt again this much later (logged as an ``event`` row with ``cause``).
    event
        The row a wait is logged as (``defer``, ``backoff``).
    cause
        The wait's cause, or with ``drop`` the drop cause.
    drop
        Drop the message (cause ``cause``).
    """

    wait_ns: int = 0
    event: Optional[str] = None
    cause: Optional[str] = None
    drop: bool = False


TRANSMIT = MacDecision()
"""Put the message on the air now."""


def wait_or_transmit(wait_ns: int, event: str, cause: str) -> MacDecision:
    """Wait ``wait_ns`` (logged as ``event`` with ``cause``), or transmit now if it is 0."""
    return MacDecision(wait_ns, event, cause) if wait_ns else TRANSMIT


def drop_message(cause: str) -> MacDecision:
    """Drop the message with ``cause`` (one of the rule's ``drop_causes``)."""
    return MacDecision(cause=cause, drop=True)


class MacEvent(NamedTuple):
    """A MAC row about a node, not about one message (``slot``): at ``t_ns``, with ``delay_ns``."""

    t_ns: int
    event: str
    delay_ns: Optional[int] = None


class OnAir(NamedTuple):
    """A MAC's answer when a message goes on the air.

    Attributes
    ----------
    rx_deadline_ns
        Receptions ending after this are lost (``outside_slot``); ``None``: no deadline.
    events
        MAC rows to log about the transmitting node (before its fragment rows).
    """

    rx_deadline_ns: Optional[int] = None
    events: tuple[MacEvent, ...] = ()


NO_DEADLINE = OnAir()


@runtime_checkable
class MacAgent(Protocol):
    """One network's running MAC: its state, and the answers the network asks for.

    Call sequence: :meth:`attempt` at each attempt, in time order; after a
    :data:`TRANSMIT`, :meth:`on_air` once for that message at the same time.
    """

    def attempt(self, message: Attempt, t_ns: int) -> MacDecision:
        """May ``message`` go on the air at ``t_ns`` (its transmitter is free)?"""
        ...

    def on_air(self, transmitter: Hashable, src: int, start_ns: int) -> OnAir:
        """``src``'s ``transmitter`` (a link or a node) puts a message on the air at ``start_ns``."""
        ...


@runtime_checkable
class MediumAccess(Protocol):
    """A MAC rule: what :class:`links.modem.network.Network` takes as ``mac``.

    Attributes
    ----------
    kind
        Its name (in events and errors).
    needs_shared_medium
        Whether it arbitrates a channel every node hears (then directed links are an error).
    drop_causes
        The drop causes its agent may give (counted by the network).
    """

    kind: str
    needs_shared_medium: ClassVar[bool]
    drop_causes: ClassVar[tuple[str, ...]]

    def open(self, seed: int, senders: Sequence[int], carrier_busy: CarrierBusy) -> MacAgent:
        """The running MAC of one network whose transmitting nodes are ``senders``.

        Raises
        ------
        links.errors.LinkConfigError
            If the rule cannot serve those senders (a TDMA node without a slot).
        """
        ...


class NodeStreams:
    """One random generator per node, seeded with ``[seed, node, 0, 1]`` (made when first asked for)."""

    def __init__(self, seed: int) -> None:
        self._seed = seed
        self._rngs: dict[int, np.random.Generator] = {}

    def __call__(self, node: int) -> np.random.Generator:
        rng = self._rngs.get(node)
        if rng is None:
            rng = self._rngs[node] = np.random.default_rng([self._seed, node, 0, 1])
        return rng


class _ConfigIsTheRule:
    """A config that needs no resolving: it is its own rule."""

    def rule(self, params: LinkParams, node_ids: Mapping[str, int], message_fragments_wire_bytes: Sequence[int],
             path: str = "mac") -> MediumAccess:
        """The rule of this config for that link and largest message: the config itself."""
        return self  # type: ignore[return-value]


# ---------------------------------------------------------------------- none


class NoMac(_ConfigIsTheRule, _Frozen):
    """Transmit whenever the transmitter is free."""

    kind: Literal["none"] = "none"
    needs_shared_medium: ClassVar[bool] = False
    drop_causes: ClassVar[tuple[str, ...]] = ()

    def open(self, seed: int, senders: Sequence[int], carrier_busy: CarrierBusy) -> MacAgent:
        """An agent that always answers transmit."""
        return _Immediate()


class _Immediate:
    def attempt(self, message: Attempt, t_ns: int) -> MacDecision:
        return TRANSMIT

    def on_air(self, transmitter: Hashable, src: int, start_ns: int) -> OnAir:
        return NO_DEADLINE


# ---------------------------------------------------------------------- TDMA


class TdmaConfig(_Frozen):
    """TDMA as configured: who owns which slot, the range the guard covers, the slot length.

    Resolved into a :class:`TdmaSchedule` (the rule) by :func:`tdma_schedule`.

    Attributes
    ----------
    schedule
        Slot owners in cycle order (node labels, e.g. vehicle names); ``None``
        gives every node one slot in the order the caller lists them.
    max_range_m
        The range the guard time covers: guard = ``max_range_m`` / the link's
        propagation speed. A sender further away arrives outside its slot.
    slot_ms
        Slot length; ``None`` sizes it to the largest message's air time +
        guard + turnaround. A given slot shorter than that is an error.
    cycle_quantum_ms
        With a sized slot: lengthen the slots so that the cycle is a whole
        number of these (e.g. the control period, so that every exchange spans
        the same number of periods).
    """

    kind: Literal["tdma"] = "tdma"
    schedule: Optional[tuple[str, ...]] = Field(None, min_length=1)
    max_range_m: PositiveFinite = 100.0
    slot_ms: Optional[PositiveFinite] = None
    cycle_quantum_ms: Optional[PositiveFinite] = None
    needs_shared_medium: ClassVar[bool] = False

    @model_validator(mode="after")
    def _one_slot_rule(self) -> "TdmaConfig":
        if self.slot_ms is not None and self.cycle_quantum_ms is not None:
            raise ValueError("cycle_quantum_ms sizes the slot: give it or slot_ms, not both")
        return self

    def rule(self, params: LinkParams, node_ids: Mapping[str, int], message_fragments_wire_bytes: Sequence[int],
             path: str = "mac") -> "TdmaSchedule":
        """The cycle for that link and largest message (:func:`tdma_schedule`)."""
        return tdma_schedule(self, params, node_ids, message_fragments_wire_bytes, path)


@dataclass(frozen=True)
class TdmaSchedule:
    """The TDMA rule: a resolved cycle on the virtual clock.

    Attributes
    ----------
    schedule
        Node id owning each slot, in cycle order.
    slot_ns, guard_ns, turnaround_ns
        Slot length, guard time and turnaround; the transmit window is
        ``slot_ns - guard_ns - turnaround_ns`` from each slot's start.
    """

    schedule: tuple[int, ...]
    slot_ns: int
    guard_ns: int = 0
    turnaround_ns: int = 0
    kind: str = "tdma"
    needs_shared_medium: ClassVar[bool] = False
    drop_causes: ClassVar[tuple[str, ...]] = ("slot_overrun", "outside_slot")

    def __post_init__(self) -> None:
        if not self.schedule or any(isinstance(n, bool) or not isinstance(n, int) or n < 0 for n in self.schedule):
            raise LinkConfigError(f"mac.schedule: expected non-negative node ids, got {self.schedule!r}")
        if self.window_ns <= 0:
            raise LinkConfigError(
                f"mac.slot: a slot of {self.slot_ns} ns leaves no transmit window after the guard "
                f"({self.guard_ns} ns) and the turnaround ({self.turnaround_ns} ns)")

    @property
    def window_ns(self) -> int:
        """How long a slot's owner may transmit, from the slot's start."""
        return self.slot_ns - self.guard_ns - self.turnaround_ns

    @property
    def cycle_ns(self) -> int:
        """Length of one cycle (every slot once)."""
        return len(self.schedule) * self.slot_ns

    def open(self, seed: int, senders: Sequence[int], carrier_busy: CarrierBusy) -> MacAgent:
        """The cycle's agent; every sender must own a slot."""
        without = [node for node in senders if node not in self.schedule]
        if without:
            raise LinkConfigError(f"mac.schedule: nodes {without} own no TDMA slot and could never transmit")
        return _TdmaAgent(self)

    def transmit_start(self, node: int, t_ns: int, message_airtime_ns: int) -> Optional[int]:
        """The earliest time at or after ``t_ns`` at which ``node`` may send a message of that air time.

        ``None`` if it never may (the message is longer than a transmit window,
        or the node owns no slot).
        """
        own = self._slots_of.get(node)
        window_ns = self.window_ns
        if not own or message_airtime_ns > window_ns:
            return None
        cycle_ns = self.cycle_ns
        cycle = t_ns // cycle_ns
        for c in (cycle, cycle + 1):
            for k in own:
                slot_start = c * cycle_ns + k * self.slot_ns
                start = max(t_ns, slot_start)
                if start + message_airtime_ns <= slot_start + window_ns:
                    return start
        return None  # unreachable: the next cycle's first own slot always fits

    @cached_property
    def _slots_of(self) -> dict[int, tuple[int, ...]]:
        """Node -> the places of its slots in the cycle, in cycle order (worked out once: the rule is frozen)."""
        slots: dict[int, list[int]] = {}
        for k, owner in enumerate(self.schedule):
            slots.setdefault(owner, []).append(k)
        return {owner: tuple(places) for owner, places in slots.items()}

    def slot_start(self, t_ns: int) -> int:
        """Start of the slot that contains ``t_ns``."""
        return t_ns - t_ns % self.slot_ns

    def reception_deadline_ns(self, transmit_start_ns: int) -> int:
        """A transmission started at that time must be received by then (window + guard)."""
        return self.slot_start(transmit_start_ns) + self.window_ns + self.guard_ns


class _TdmaAgent:
    """Waits for the sender's slot; logs a ``slot`` row when a transmitter first uses a slot."""

    def __init__(self, rule: TdmaSchedule) -> None:
        self._rule = rule
        self._last_slot_ns: dict[Hashable, int] = {}  # per transmitter: the slot it last transmitted in

    def attempt(self, message: Attempt, t_ns: int) -> MacDecision:
        start = self._rule.transmit_start(message.src, t_ns, message.airtime_ns)
        if start is None:
            return drop_message("slot_overrun")
        return wait_or_transmit(start - t_ns, "defer", "tdma_slot")

    def on_air(self, transmitter: Hashable, src: int, start_ns: int) -> OnAir:
        slot = self._rule.slot_start(start_ns)
        events: tuple[MacEvent, ...] = ()
        if slot != self._last_slot_ns.get(transmitter, -1):
            self._last_slot_ns[transmitter] = slot
            events = (MacEvent(slot, "slot", self._rule.slot_ns),)
        return OnAir(self._rule.reception_deadline_ns(start_ns), events)


# ---------------------------------------------------------------------- ALOHA


class AlohaMac(_ConfigIsTheRule, _Frozen):
    """Pure ALOHA with an optional uniform random delay before each message."""

    kind: Literal["aloha"] = "aloha"
    max_delay_ms: NonNegativeFinite = 0.0
    needs_shared_medium: ClassVar[bool] = True
    drop_causes: ClassVar[tuple[str, ...]] = ()

    def open(self, seed: int, senders: Sequence[int], carrier_busy: CarrierBusy) -> MacAgent:
        """The agent: one delay per message from the sender's stream."""
        return _AlohaAgent(self, NodeStreams(seed))


class _AlohaAgent:
    def __init__(self, rule: AlohaMac, streams: NodeStreams) -> None:
        self._rule = rule
        self._streams = streams

    def attempt(self, message: Attempt, t_ns: int) -> MacDecision:
        if self._rule.max_delay_ms <= 0 or message.state is not None:
            return TRANSMIT
        message.state = "delayed"
        delay_ms = self._streams(message.src).uniform(0.0, self._rule.max_delay_ms)
        return wait_or_transmit(to_ns(delay_ms / 1000.0), "backoff", "aloha_delay")

    def on_air(self, transmitter: Hashable, src: int, start_ns: int) -> OnAir:
        return NO_DEADLINE


# ---------------------------------------------------------------------- CSMA


class CsmaMac(_ConfigIsTheRule, _Frozen):
    """Carrier sense with binary exponential random back-off (IEEE 802.15.4 CSMA-CA defaults, a 10 ms unit)."""

    kind: Literal["csma"] = "csma"
    backoff_ms: PositiveFinite = 10.0
    min_exponent: Annotated[int, Field(ge=0, le=16)] = 3
    max_exponent: Annotated[int, Field(ge=0, le=16)] = 5
    max_backoffs: Annotated[int, Field(ge=0)] = 4
    needs_shared_medium: ClassVar[bool] = True
    drop_causes: ClassVar[tuple[str, ...]] = ("channel_busy",)

    @model_validator(mode="after")
    def _exponents_ordered(self) -> "CsmaMac":
        if self.max_exponent < self.min_exponent:
            raise ValueError(f"max_exponent ({self.max_exponent}) must be >= min_exponent ({self.min_exponent})")
        return self

    def backoff_ns(self, busy_so_far: int, uniform: float) -> int:
        """The wait before the next carrier sense after ``busy_so_far`` busy channels, for a draw in [0, 1)."""
        exponent = min(self.min_exponent + busy_so_far, self.max_exponent)
        return to_ns(uniform * 2**exponent * self.backoff_ms / 1000.0)

    def open(self, seed: int, senders: Sequence[int], carrier_busy: CarrierBusy) -> MacAgent:
        """The agent: back-offs from the sender's stream, carrier sense from the network."""
        return _CsmaAgent(self, NodeStreams(seed), carrier_busy)


@dataclass
class _CsmaProgress:
    """One message's CSMA-CA so far."""

    busy_channels: int = 0


class _CsmaAgent:
    def __init__(self, rule: CsmaMac, streams: NodeStreams, carrier_busy: CarrierBusy) -> None:
        self._rule = rule
        self._streams = streams
        self._carrier_busy = carrier_busy

    def attempt(self, message: Attempt, t_ns: int) -> MacDecision:
        """A back-off before the first carrier sense, then transmit on an idle channel, back off on a busy
        one, give up (``channel_busy``) after ``max_backoffs`` busy channels."""
        rng = self._streams(message.src)
        if message.state is None:  # the random back-off before the first carrier sense
            message.state = _CsmaProgress()
            wait = self._rule.backoff_ns(0, rng.random())
            if wait:
                return MacDecision(wait, "backoff", "random_backoff")
        if not self._carrier_busy(message.src, t_ns):
            return TRANSMIT
        progress = message.state
        if progress.busy_channels >= self._rule.max_backoffs:
            return drop_message("channel_busy")
        progress.busy_channels += 1
        return MacDecision(max(1, self._rule.backoff_ns(progress.busy_channels, rng.random())), "backoff", "channel_busy")

    def on_air(self, transmitter: Hashable, src: int, start_ns: int) -> OnAir:
        return NO_DEADLINE


# ---------------------------------------------------------------------- from a config


MacConfig = Union[NoMac, TdmaConfig, AlohaMac, CsmaMac]
_MAC_MODELS = {"none": NoMac, "tdma": TdmaConfig, "aloha": AlohaMac, "csma": CsmaMac}
MAC_KINDS = tuple(_MAC_MODELS)
NEEDS_SHARED_MEDIUM = tuple(kind for kind, model in _MAC_MODELS.items() if model.needs_shared_medium)
"""MACs whose rules are about a channel every member hears."""


def parse_mac_config(data: Any, path: str = "mac") -> MacConfig:
    """A MAC config from a kind name (``"tdma"``) or a mapping with a ``kind``.

    Raises
    ------
    links.errors.LinkConfigError
        Unknown kind (the message lists the known ones) or an invalid field, named ``path.field``.
    """
    if isinstance(data, tuple(_MAC_MODELS.values())):
        return data
    if isinstance(data, str):
        data = {"kind": data}
    if not isinstance(data, Mapping):
        raise LinkConfigError(f"{path}: expected a MAC kind ({', '.join(MAC_KINDS)}) or a mapping with a kind, got {data!r}")
    if data.get("kind", "none") not in MAC_KINDS:
        raise LinkConfigError(f"{path}.kind: unknown MAC {data.get('kind')!r}; known: {', '.join(MAC_KINDS)}")
    try:
        return _MAC_MODELS[data.get("kind", "none")].model_validate(dict(data))
    except ValidationError as error:
        raise LinkConfigError(format_validation_error(error, prefix=path)) from error


def tdma_schedule(config: TdmaConfig, params: LinkParams, node_ids: Mapping[str, int],
                  message_fragments_wire_bytes: Sequence[int], path: str = "mac") -> TdmaSchedule:
    """Resolve a TDMA config against the link and the largest message.

    Parameters
    ----------
    config
        The configured TDMA.
    params
        The link (bitrate, propagation speed, turnaround).
    node_ids
        Node label -> node id, in the default schedule order.
    message_fragments_wire_bytes
        Wire bytes of each fragment of the largest message (overheads included).
    path
        Field path for errors.

    Raises
    ------
    links.errors.LinkConfigError
        A schedule naming an unknown node or leaving a node without a slot, or
        a ``slot_ms`` shorter than the message's air time + guard + turnaround.
    """
    labels = list(config.schedule) if config.schedule is not None else list(node_ids)
    unknown = [label for label in labels if label not in node_ids]
    if unknown:
        raise LinkConfigError(f"{path}.schedule: unknown node(s) {unknown}; nodes are {list(node_ids)}")
    missing = [label for label in node_ids if label not in labels]
    if missing:
        raise LinkConfigError(f"{path}.schedule: {missing} own no slot and could never transmit")
    airtime = airtime_ns(message_fragments_wire_bytes, params.bitrate_bps)
    guard = propagation_ns(config.max_range_m, params.propagation_speed_mps)
    turnaround = to_ns(params.turnaround_ms / 1000.0)
    needed = airtime + guard + turnaround
    if config.slot_ms is None:
        slot = max(1_000, math.ceil(needed / 1_000) * 1_000)  # whole microseconds, at least one
        if config.cycle_quantum_ms is not None:
            quantum = to_ns(config.cycle_quantum_ms / 1000.0)
            cycle = math.ceil(slot * len(labels) / quantum) * quantum
            slot = math.ceil(cycle / len(labels))
    else:
        slot = to_ns(config.slot_ms / 1000.0)
        if slot < needed:
            raise LinkConfigError(
                f"{path}.slot_ms: {config.slot_ms:g} ms is shorter than one message's air time "
                f"{airtime / 1e6:.3f} ms + guard {guard / 1e6:.3f} ms ({config.max_range_m:g} m at "
                f"{params.propagation_speed_mps:g} m/s) + turnaround {turnaround / 1e6:.3f} ms = {needed / 1e6:.3f} ms")
    return TdmaSchedule(tuple(node_ids[label] for label in labels), slot, guard, turnaround)


def resolve_mac(config: Any, params: LinkParams, node_ids: Mapping[str, int],
                message_fragments_wire_bytes: Sequence[int], shared_medium: bool, path: str = "mac") -> MediumAccess:
    """The network's MAC from its config (a kind name, a mapping or a model).

    Raises
    ------
    links.errors.LinkConfigError
        An invalid config, a random-access MAC without a shared medium, or a
        TDMA that cannot carry the message (see :func:`tdma_schedule`).
    """
    mac = parse_mac_config(config, path)
    if mac.needs_shared_medium and not shared_medium:
        raise LinkConfigError(f"{path}: {mac.kind} arbitrates a channel every node hears; it needs "
                              "topology shared_medium, not per_edge")
    return mac.rule(params, node_ids, message_fragments_wire_bytes, path)
