"""DroneCAN v0 framing: DSDL messages <-> the CAN frames of one transfer, and reassembly.

Sending serializes with ``dronecan.transport.Transfer.to_frames``
(:func:`transfer_to_messages`: broadcast, or anonymous with a discriminator).
Receiving (:class:`TransferReassembler`) parses each frame's 29-bit identifier
and tail byte (:class:`FrameHeader`), checks the toggle sequence and the
transfer id, and decodes a complete transfer with ``Transfer.from_frames``
(which checks the multi-frame CRC). This is the project's one reassembly: the
ESC endpoints use it on raw frames (:meth:`TransferReassembler.push`), and the
node services of :mod:`links.dronecan.stack` put it under dronecan's ``Node``
(:meth:`TransferReassembler.collect` / :meth:`TransferReassembler.decode`) in
place of ``dronecan.transport.TransferManager``, whose stale-transfer cleanup
mutates a dict while iterating over it. Nothing received ever raises: what is
dropped is counted in :class:`ReceiveCounters`.
"""

from __future__ import annotations

import time
from collections.abc import Callable, Iterable
from dataclasses import dataclass
from typing import Any

import can
from dronecan.transport import Frame, Transfer, TransferError

from links.dronecan.node import DEFAULT_PRIORITY

TRANSFER_ID_MODULO = 32
ANONYMOUS_DTID_MASK = 0x3
"""An anonymous message frame carries only the two lowest bits of its data type id."""


def transfer_to_messages(
    payload: Any, source_node_id: int, transfer_id: int, priority: int = DEFAULT_PRIORITY,
    discriminator: int | None = None,
) -> list[can.Message]:
    """Serialize a DSDL message object into the CAN frames of one broadcast transfer.

    ``source_node_id = 0`` makes an anonymous transfer (single frame, as a node
    without an id sends its dynamic node-ID request); it then needs a 14-bit
    ``discriminator``.
    """
    transfer = Transfer(
        payload=payload,
        source_node_id=source_node_id,
        transfer_id=transfer_id % TRANSFER_ID_MODULO,
        transfer_priority=priority,
        service_not_message=False,
        discriminator=discriminator,
    )
    return [
        can.Message(arbitration_id=frame.message_id, data=bytes(frame.bytes), is_extended_id=True)
        for frame in transfer.to_frames()
    ]


def frame_from_message(message: can.Message, ts_monotonic: float | None = None) -> Frame:
    """A ``dronecan.transport.Frame`` from a received ``can.Message`` (``ts_monotonic`` default: now)."""
    return Frame(
        message_id=message.arbitration_id,
        data=bytes(message.data),
        ts_monotonic=time.monotonic() if ts_monotonic is None else ts_monotonic,
        ts_real=message.timestamp,
        canfd=bool(message.is_fd),
    )


MAX_QUEUE_AGE_S = 30.0
"""A frame's bus timestamp is trusted as its arrival time only if it is this recent (else: now).

Beyond it the wall clock has probably been stepped (NTP), and the stamp says nothing.
"""


class ArrivalClock:
    """When each received frame arrived, on a monotonic ``clock``, never earlier than the frame before it.

    python-can stamps a received frame with the wall clock (the kernel's receive
    time on ``udp_multicast`` and ``socketcan``); a reader that drains its
    socket once per control step, or late after a slow start, would otherwise
    see every waiting frame arrive at once. A frame is stamped now, less the
    time it waited since its bus timestamp. Frames of one socket arrive in
    order, so the stamps are kept non-decreasing: a frame whose bus timestamp
    cannot be trusted (stamped "now") must not make the next ones go back in time.
    """

    def __init__(self, clock: Callable[[], float] = time.monotonic) -> None:
        self._clock = clock
        self._last = float("-inf")

    def __call__(self, message: can.Message) -> float:
        now = self._clock()
        waited = time.time() - (message.timestamp or 0.0)
        stamp = now - waited if 0.0 <= waited <= MAX_QUEUE_AGE_S else now
        self._last = max(self._last, stamp)
        return self._last


def is_data_frame(message: can.Message) -> bool:
    """An extended-id data frame with a tail byte: the only kind a DroneCAN transfer is made of."""
    return (
        message.is_extended_id and not message.is_remote_frame and not message.is_error_frame and len(message.data) > 0
    )


@dataclass(frozen=True)
class FrameHeader:
    """Fields of a DroneCAN v0 29-bit identifier and tail byte.

    ``data_type_id`` is the full id for a broadcast (16 bits) or a service (8
    bits), and only its two lowest bits for an anonymous frame (``anonymous``).
    """

    priority: int
    data_type_id: int
    source_node_id: int
    service: bool
    anonymous: bool
    start_of_transfer: bool
    end_of_transfer: bool
    toggle: bool
    transfer_id: int

    @classmethod
    def parse(cls, message_id: int, tail: int) -> FrameHeader:
        """Decode the identifier and the tail byte."""
        service = bool(message_id & 0x80)
        source = message_id & 0x7F
        anonymous = not service and source == 0
        if service:
            dtid = (message_id >> 16) & 0xFF
        elif anonymous:
            dtid = (message_id >> 8) & ANONYMOUS_DTID_MASK
        else:
            dtid = (message_id >> 8) & 0xFFFF
        return cls(
            priority=(message_id >> 24) & 0x1F,
            data_type_id=dtid,
            source_node_id=source,
            service=service,
            anonymous=anonymous,
            start_of_transfer=bool(tail & 0x80),
            end_of_transfer=bool(tail & 0x40),
            toggle=bool(tail & 0x20),
            transfer_id=tail & 0x1F,
        )


@dataclass
class ReceiveCounters:
    """What an endpoint received and what it dropped (never raised)."""

    frames: int = 0
    transfers: int = 0
    malformed_frames: int = 0
    """Standard-id, remote, error or empty frames, and frames that break a transfer's toggle sequence."""
    wrong_type: int = 0
    """Frames of other data types, services or anonymous messages (skipped)."""
    bad_transfers: int = 0
    """Complete transfers that failed to decode (CRC mismatch, unknown data type, bad payload)."""
    orphan_frames: int = 0
    """Continuation frames with no transfer in progress (e.g. lost first frame)."""
    expired_transfers: int = 0
    """Partial transfers dropped because their next frame never came."""
    short_commands: int = 0
    """RawCommands too short to cover all of our ESC indices (missing ones read as 0)."""
    stale_transfers: int = 0
    """Commands older than their source's last one (a replay), dropped."""
    non_finite: int = 0
    """Transfers whose floating-point fields were NaN or infinite (dropped by their reader)."""
    duplicate_transfers: int = 0
    """Transfers dropped as repeats of their stream's last one (same bytes and transfer id), within the transfer-id timeout."""


TRANSFER_ID_TIMEOUT_S = 2.0
"""DroneCAN v0's transfer-id timeout: a repeat of a stream's last transfer id within it is a duplicate."""
STREAM_ID_MASK = (1 << 24) - 1
"""The 29-bit identifier without its 5 priority bits: a transfer stream (data type, source, destination)."""


@dataclass
class _PartialTransfer:
    frames: list[Frame]
    next_toggle: bool
    last_seen_s: float


class TransferReassembler:
    """Turn CAN frames into complete DroneCAN transfers.

    Parameters
    ----------
    accepted_data_type_ids : set of int or None
        Message data type ids to reassemble (None: every message type); other
        frames are counted in ``counters.wrong_type`` and dropped before any decoding.
    counters : ReceiveCounters, optional
        Shared counters to update.
    transfer_timeout_s : float
        A partial transfer with no new frame for this long is dropped.
    clock : callable
        Monotonic clock [s].
    accept_services : bool
        Also reassemble service requests and responses (any service type).
    accept_anonymous : bool
        Also accept anonymous message frames whose two data-type bits match an
        accepted type (a dynamic node-ID request is the only anonymous transfer).

    Notes
    -----
    Transfers are keyed by the 29-bit identifier (data type, source node,
    priority; for a service also the destination) and the 5-bit transfer id, as
    in the DroneCAN v0 specification. A start-of-transfer frame always
    restarts its key. The multi-frame CRC is checked by ``Transfer.from_frames``
    with the data type's signature CRC. A completed transfer that repeats the
    last one of its stream (data type, source, destination: the identifier
    without its priority) byte for byte, transfer id included, within
    ``TRANSFER_ID_TIMEOUT_S``, is a replayed or duplicated frame and is
    dropped (the specification's receivers drop a repeated transfer id; the
    bytes are compared too, so two nodes that clash on one ID stay visible).
    """

    def __init__(
        self,
        accepted_data_type_ids: Iterable[int] | None,
        counters: ReceiveCounters | None = None,
        transfer_timeout_s: float = 1.0,
        clock: Callable[[], float] = time.monotonic,
        accept_services: bool = False,
        accept_anonymous: bool = False,
    ) -> None:
        self.accepted_data_type_ids = None if accepted_data_type_ids is None else set(accepted_data_type_ids)
        self.counters = counters if counters is not None else ReceiveCounters()
        self.transfer_timeout_s = transfer_timeout_s
        self.accept_services = accept_services
        self.accept_anonymous = accept_anonymous
        self._clock = clock
        self._arrival = ArrivalClock(clock)
        self._partial: dict[tuple[int, int], _PartialTransfer] = {}
        self._last_transfer: dict[int, tuple[bytes, float]] = {}  # stream -> (its last transfer's bytes, when)

    def push(self, message: can.Message) -> Transfer | None:
        """Feed one frame; return the decoded transfer it completes, if any. Never raises."""
        self.counters.frames += 1
        if not is_data_frame(message):
            self.counters.malformed_frames += 1
            return None
        frames = self.collect(frame_from_message(message, self._arrival(message)))
        return None if frames is None else self.decode(frames)

    def accepts(self, header: FrameHeader) -> bool:
        """Whether frames with this header are reassembled (see the parameters)."""
        if header.service:
            return self.accept_services
        if header.anonymous:
            return self.accept_anonymous and (
                self.accepted_data_type_ids is None
                or any(d & ANONYMOUS_DTID_MASK == header.data_type_id for d in self.accepted_data_type_ids)
            )
        return self.accepted_data_type_ids is None or header.data_type_id in self.accepted_data_type_ids

    def collect(self, frame: Frame) -> list[Frame] | None:
        """Feed one data frame; return the frames of the transfer it completes (not yet decoded), if any."""
        counters = self.counters
        header = FrameHeader.parse(frame.message_id, frame.bytes[-1])
        if not self.accepts(header):
            counters.wrong_type += 1
            return None
        now = self._clock()
        self.expire(now)
        key = (frame.message_id, header.transfer_id)
        if header.start_of_transfer:
            if header.toggle:
                counters.malformed_frames += 1
                self._partial.pop(key, None)
                return None
            partial = _PartialTransfer(frames=[], next_toggle=False, last_seen_s=now)
            self._partial[key] = partial
        else:
            partial = self._partial.get(key)
            if partial is None:
                counters.orphan_frames += 1
                return None
        if header.toggle != partial.next_toggle:
            counters.malformed_frames += 1
            del self._partial[key]
            return None
        partial.frames.append(frame)
        partial.next_toggle = not partial.next_toggle
        partial.last_seen_s = now
        if not header.end_of_transfer:
            return None
        del self._partial[key]
        return partial.frames

    def decode(self, frames: list[Frame]) -> Transfer | None:
        """The transfer made of ``frames`` (from :meth:`collect`), or None (counted) if it does not decode or is a repeat."""
        stream = frames[-1].message_id & STREAM_ID_MASK
        content = b"".join(bytes(f.bytes) for f in frames)  # (its tail bytes carry the transfer id)
        now = self._clock()
        last = self._last_transfer.get(stream)
        if last is not None and last[0] == content and now - last[1] < TRANSFER_ID_TIMEOUT_S:
            self.counters.duplicate_transfers += 1
            return None
        transfer = Transfer()
        try:
            transfer.from_frames(frames)
        except (TransferError, ValueError, IndexError, KeyError, TypeError, AttributeError):
            self.counters.bad_transfers += 1
            return None
        self._last_transfer[stream] = (content, now)  # (only a transfer that decoded: a corrupt one may come again)
        self.counters.transfers += 1
        return transfer

    def expire(self, now: float | None = None) -> int:
        """Drop partial transfers idle for more than ``transfer_timeout_s``; return how many."""
        now = self._clock() if now is None else now
        stale = [k for k, p in self._partial.items() if now - p.last_seen_s > self.transfer_timeout_s]
        for key in stale:  # a list first: never delete from the dict being iterated
            del self._partial[key]
        self.counters.expired_transfers += len(stale)
        return len(stale)

    @property
    def transfers_in_progress(self) -> int:
        """Number of partial transfers held."""
        return len(self._partial)
