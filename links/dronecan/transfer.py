"""DroneCAN v0 framing: DSDL messages <-> the CAN frames of one broadcast transfer.

Sending serializes with ``dronecan.transport.Transfer.to_frames``
(:func:`transfer_to_messages`). Receiving (:class:`TransferReassembler`) parses
each frame's 29-bit identifier and tail byte (:class:`FrameHeader`), checks the
toggle sequence and the transfer id, and decodes a complete transfer with
``Transfer.from_frames`` (which checks the multi-frame CRC). Reassembly is done
here rather than with ``dronecan.transport.TransferManager``, whose
stale-transfer cleanup mutates a dict while iterating over it. Nothing received
ever raises: what is dropped is counted in :class:`ReceiveCounters`.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import can
from dronecan.transport import Frame, Transfer, TransferError

from links.dronecan.node import DEFAULT_PRIORITY

TRANSFER_ID_MODULO = 32


def transfer_to_messages(
    payload: Any, source_node_id: int, transfer_id: int, priority: int = DEFAULT_PRIORITY
) -> list[can.Message]:
    """Serialize a DSDL message object into the CAN frames of one broadcast transfer."""
    transfer = Transfer(
        payload=payload,
        source_node_id=source_node_id,
        transfer_id=transfer_id % TRANSFER_ID_MODULO,
        transfer_priority=priority,
        service_not_message=False,
    )
    return [
        can.Message(arbitration_id=frame.message_id, data=bytes(frame.bytes), is_extended_id=True)
        for frame in transfer.to_frames()
    ]


def frame_from_message(message: can.Message) -> Frame:
    """A ``dronecan.transport.Frame`` from a received ``can.Message``."""
    return Frame(
        message_id=message.arbitration_id,
        data=bytes(message.data),
        ts_monotonic=time.monotonic(),
        ts_real=message.timestamp,
        canfd=bool(message.is_fd),
    )


@dataclass(frozen=True)
class FrameHeader:
    """Fields of a DroneCAN v0 29-bit identifier and tail byte."""

    priority: int
    data_type_id: int | None
    source_node_id: int
    service: bool
    start_of_transfer: bool
    end_of_transfer: bool
    toggle: bool
    transfer_id: int

    @classmethod
    def parse(cls, message_id: int, tail: int) -> FrameHeader:
        """Decode the identifier; ``data_type_id`` is None for anonymous frames (2-bit id only)."""
        service = bool(message_id & 0x80)
        source = message_id & 0x7F
        if service:
            dtid: int | None = (message_id >> 16) & 0xFF
        elif source == 0:
            dtid = None
        else:
            dtid = (message_id >> 8) & 0xFFFF
        return cls(
            priority=(message_id >> 24) & 0x1F,
            data_type_id=dtid,
            source_node_id=source,
            service=service,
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
    """Complete transfers that failed to decode (CRC mismatch, bad payload)."""
    orphan_frames: int = 0
    """Continuation frames with no transfer in progress (e.g. lost first frame)."""
    expired_transfers: int = 0
    """Partial transfers dropped because their next frame never came."""
    short_commands: int = 0
    """RawCommands too short to cover all of our ESC indices (missing ones read as 0)."""


@dataclass
class _PartialTransfer:
    frames: list[Frame]
    next_toggle: bool
    last_seen_s: float


class TransferReassembler:
    """Turn CAN frames into complete DroneCAN broadcast transfers.

    Parameters
    ----------
    accepted_data_type_ids : set of int
        Message data type ids to reassemble; other frames are counted in
        ``counters.wrong_type`` and dropped before any decoding.
    counters : ReceiveCounters, optional
        Shared counters to update.
    transfer_timeout_s : float
        A partial transfer with no new frame for this long is dropped.
    clock : callable
        Monotonic clock [s].

    Notes
    -----
    Transfers are keyed by the 29-bit identifier (data type, source node,
    priority) and the 5-bit transfer id, as in the DroneCAN v0 specification.
    A start-of-transfer frame always restarts its key. The multi-frame CRC is
    checked by ``Transfer.from_frames`` with the data type's signature CRC.
    """

    def __init__(
        self,
        accepted_data_type_ids: set[int],
        counters: ReceiveCounters | None = None,
        transfer_timeout_s: float = 1.0,
        clock: Callable[[], float] = time.monotonic,
    ) -> None:
        self.accepted_data_type_ids = set(accepted_data_type_ids)
        self.counters = counters if counters is not None else ReceiveCounters()
        self.transfer_timeout_s = transfer_timeout_s
        self._clock = clock
        self._partial: dict[tuple[int, int], _PartialTransfer] = {}

    def push(self, message: can.Message) -> Transfer | None:
        """Feed one frame; return the decoded transfer it completes, if any. Never raises."""
        counters = self.counters
        counters.frames += 1
        if (
            not message.is_extended_id
            or message.is_remote_frame
            or message.is_error_frame
            or len(message.data) == 0
        ):
            counters.malformed_frames += 1
            return None
        header = FrameHeader.parse(message.arbitration_id, message.data[-1])
        if header.service or header.data_type_id not in self.accepted_data_type_ids:
            counters.wrong_type += 1
            return None
        now = self._clock()
        self._expire(now)
        key = (message.arbitration_id, header.transfer_id)
        frame = frame_from_message(message)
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
        transfer = Transfer()
        try:
            transfer.from_frames(partial.frames)
        except (TransferError, ValueError, IndexError, KeyError, TypeError, AttributeError) as error:
            del error
            counters.bad_transfers += 1
            return None
        counters.transfers += 1
        return transfer

    def _expire(self, now: float) -> None:
        stale = [k for k, p in self._partial.items() if now - p.last_seen_s > self.transfer_timeout_s]
        for key in stale:
            del self._partial[key]
            self.counters.expired_transfers += 1

    @property
    def transfers_in_progress(self) -> int:
        """Number of partial transfers held."""
        return len(self._partial)

