"""Medium access control (MAC): when a node's modem may put its next queued message on the air.

The network (:mod:`links.modem.network`) asks the MAC each time a transmitter
has a message at the head of its queue (an *attempt*). The MAC knows sizes,
times and (for carrier sense) what the node hears; it knows nothing about what
the bytes mean. Anchors: UnetStack's MAC service (TDMA and ALOHA without a
reservation handshake, ``AlohaACS``: ALOHA with carrier sensing) and the
binary exponential back-off of IEEE 802.15.4 CSMA-CA.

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
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Annotated, Any, Literal, Optional, Union

from pydantic import Field, ValidationError, model_validator

from links.clock import to_ns
from links.errors import LinkConfigError, format_validation_error
from links.modem.airtime import airtime_ns, propagation_ns
from links.modem.model import LinkParams, NonNegativeFinite, PositiveFinite, _Frozen

#: MACs whose rules are about a channel every member hears.
NEEDS_SHARED_MEDIUM = ("aloha", "csma")


class NoMac(_Frozen):
    """Transmit whenever the transmitter is free."""

    kind: Literal["none"] = "none"


class TdmaConfig(_Frozen):
    """TDMA as configured: who owns which slot, the range the guard covers, the slot length.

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

    @model_validator(mode="after")
    def _one_slot_rule(self) -> "TdmaConfig":
        if self.slot_ms is not None and self.cycle_quantum_ms is not None:
            raise ValueError("cycle_quantum_ms sizes the slot: give it or slot_ms, not both")
        return self


class AlohaMac(_Frozen):
    """Pure ALOHA with an optional uniform random delay before each message."""

    kind: Literal["aloha"] = "aloha"
    max_delay_ms: NonNegativeFinite = 0.0


class CsmaMac(_Frozen):
    """Carrier sense with binary exponential random back-off (IEEE 802.15.4 CSMA-CA defaults, a 10 ms unit)."""

    kind: Literal["csma"] = "csma"
    backoff_ms: PositiveFinite = 10.0
    min_exponent: Annotated[int, Field(ge=0, le=16)] = 3
    max_exponent: Annotated[int, Field(ge=0, le=16)] = 5
    max_backoffs: Annotated[int, Field(ge=0)] = 4

    @model_validator(mode="after")
    def _exponents_ordered(self) -> "CsmaMac":
        if self.max_exponent < self.min_exponent:
            raise ValueError(f"max_exponent ({self.max_exponent}) must be >= min_exponent ({self.min_exponent})")
        return self

    def backoff_ns(self, busy_so_far: int, uniform: float) -> int:
        """The wait before the next carrier sense after ``busy_so_far`` busy channels, for a draw in [0, 1)."""
        exponent = min(self.min_exponent + busy_so_far, self.max_exponent)
        return to_ns(uniform * 2**exponent * self.backoff_ms / 1000.0)


MacConfig = Union[NoMac, TdmaConfig, AlohaMac, CsmaMac]
_MAC_MODELS = {"none": NoMac, "tdma": TdmaConfig, "aloha": AlohaMac, "csma": CsmaMac}
MAC_KINDS = tuple(_MAC_MODELS)


def parse_mac_config(data: Any, path: str = "mac") -> MacConfig:
    """A MAC config from a kind name (``"tdma"``) or a mapping with a ``kind``.

    Raises
    ------
    links.errors.LinkConfigError
        Unknown kind (the message lists the known ones) or an invalid field, named ``path.field``.
    """
    if isinstance(data, (NoMac, TdmaConfig, AlohaMac, CsmaMac)):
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


@dataclass(frozen=True)
class TdmaSchedule:
    """A resolved TDMA cycle on the virtual clock.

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

    def transmit_start(self, node: int, t_ns: int, message_airtime_ns: int) -> Optional[int]:
        """The earliest time at or after ``t_ns`` at which ``node`` may send a message of that air time.

        ``None`` if it never may (the message is longer than a transmit window,
        or the node owns no slot).
        """
        own = [k for k, owner in enumerate(self.schedule) if owner == node]
        if not own or message_airtime_ns > self.window_ns:
            return None
        cycle = t_ns // self.cycle_ns
        for c in (cycle, cycle + 1):
            for k in own:
                slot_start = c * self.cycle_ns + k * self.slot_ns
                start = max(t_ns, slot_start)
                if start + message_airtime_ns <= slot_start + self.window_ns:
                    return start
        return None  # unreachable: the next cycle's first own slot always fits

    def slot_start(self, t_ns: int) -> int:
        """Start of the slot that contains ``t_ns``."""
        return t_ns - t_ns % self.slot_ns

    def reception_deadline_ns(self, transmit_start_ns: int) -> int:
        """A transmission started at that time must be received by then (window + guard)."""
        return self.slot_start(transmit_start_ns) + self.window_ns + self.guard_ns


MediumAccess = Union[NoMac, TdmaSchedule, AlohaMac, CsmaMac]
"""What :class:`links.modem.network.Network` takes as ``mac``."""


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
    if mac.kind in NEEDS_SHARED_MEDIUM and not shared_medium:
        raise LinkConfigError(f"{path}: {mac.kind} arbitrates a channel every node hears; it needs "
                              "topology shared_medium, not per_edge")
    if isinstance(mac, TdmaConfig):
        return tdma_schedule(mac, params, node_ids, message_fragments_wire_bytes, path)
    return mac
