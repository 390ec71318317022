"""The modem network's event log: one row per send, fragment, loss, drop, delivery and MAC decision.

:class:`EventLog` keeps the rows in the order they were logged and turns them
into a ``pyarrow`` table with :data:`EVENTS_SCHEMA`, ordered by time.
"""

from __future__ import annotations

from operator import itemgetter
from typing import NamedTuple, Optional

import pyarrow as pa

DROP_CAUSES = (
    "loss",
    "queue_overflow",
    "collision",
    "half_duplex",
    "replaced",
    "outside_slot",
    "slot_overrun",
    "channel_busy",
)
"""Why a message was dropped: a fragment lost at random (``loss``), a full transmit
queue (``queue_overflow``), overlapping receptions (``collision``), a deaf
half-duplex receiver (``half_duplex``), a newer message of the same stream in
its place in the queue (``replaced``), a TDMA reception that ended after its
slot (``outside_slot``), a message longer than a TDMA transmit window
(``slot_overrun``), or a CSMA node that found the channel busy at every attempt
(``channel_busy``)."""

EVENTS_SCHEMA = pa.schema(
    [
        pa.field("time_ns", pa.int64()),
        pa.field("event", pa.string()),
        pa.field("src", pa.int64()),
        pa.field("dst", pa.int64()),
        pa.field("message_id", pa.int64()),
        pa.field("kind", pa.string()),
        pa.field("fragment_index", pa.int32()),
        pa.field("fragment_count", pa.int32()),
        pa.field("payload_bytes", pa.int64()),
        pa.field("wire_bytes", pa.int64()),
        pa.field("cause", pa.string()),
        pa.field("delay_ns", pa.int64()),
        pa.field("range_m", pa.float64()),
    ]
)
"""Columns of :meth:`EventLog.table` (the network's ``events_table``).

``event`` is one of ``send`` (message offered), ``fragment`` (a fragment put on
the wire; ``time_ns`` = its transmit start), ``fragment_drop`` (a fragment lost
at the receiver; ``time_ns`` = its reception end), ``drop`` (message lost,
``cause`` = that of its first lost fragment, or ``queue_overflow`` at offer
time) and ``delivery``. ``fragment_index`` is -1 on message-level rows;
``delay_ns`` is set on ``delivery`` rows (delivery minus offer time).

MAC rows (:mod:`links.modem.mac`): ``slot`` (a TDMA node starts transmitting in
one of its slots; ``time_ns`` = the slot's start, ``delay_ns`` = the slot
length, only ``src`` set), ``defer`` (a message waits for its TDMA slot;
``delay_ns`` = the wait, ``cause`` = ``tdma_slot``) and ``backoff`` (a random
wait before the next attempt; ``cause`` = ``aloha_delay``, ``random_backoff`` (CSMA,
before its first carrier sense) or ``channel_busy``).
"""


class MessageTag(NamedTuple):
    """What every row about one message shares.

    ``dst`` is None on the ``fragment`` rows of a broadcast on a shared medium;
    ``payload_bytes`` and ``wire_bytes`` are the message's totals.
    """

    src: int
    dst: Optional[int]
    message_id: int
    kind: str
    fragment_count: int
    payload_bytes: int
    wire_bytes: int


class EventLog:
    """Rows of :data:`EVENTS_SCHEMA`, in the order they were logged."""

    def __init__(self) -> None:
        self._rows: list[tuple] = []

    def message(
        self,
        time_ns: int,
        event: str,
        tag: MessageTag,
        cause: Optional[str] = None,
        delay_ns: Optional[int] = None,
        range_m: Optional[float] = None,
    ) -> None:
        """Log a message-level row (``send``, ``drop``, ``delivery``; ``fragment_index`` -1)."""
        self.message_to(time_ns, event, tag, tag.dst, cause, delay_ns, range_m)

    def message_to(self, time_ns: int, event: str, tag: MessageTag, dst: Optional[int], cause: Optional[str] = None,
                   delay_ns: Optional[int] = None, range_m: Optional[float] = None) -> None:
        """:meth:`message` with ``dst`` in place of the tag's (one row per receiver of a broadcast)."""
        self._rows.append(
            (time_ns, event, tag.src, dst, tag.message_id, tag.kind, -1, tag.fragment_count,
             tag.payload_bytes, tag.wire_bytes, cause, delay_ns, range_m)
        )

    def fragment(
        self,
        time_ns: int,
        event: str,
        tag: MessageTag,
        index: int,
        payload_bytes: int,
        wire_bytes: int,
        cause: Optional[str] = None,
        range_m: Optional[float] = None,
    ) -> None:
        """Log a row about fragment ``index`` of a message (``fragment``, ``fragment_drop``)."""
        self._rows.append(
            (time_ns, event, tag.src, tag.dst, tag.message_id, tag.kind, index, tag.fragment_count,
             payload_bytes, wire_bytes, cause, None, range_m)
        )

    def mac(self, time_ns: int, event: str, src: int, tag: Optional[MessageTag] = None, cause: Optional[str] = None,
            delay_ns: Optional[int] = None) -> None:
        """Log a MAC row (``slot``, ``defer``, ``backoff``); about a message when ``tag`` is given."""
        if tag is None:
            self._rows.append((time_ns, event, src, None, None, None, -1, None, None, None, cause, delay_ns, None))
            return
        self._rows.append(
            (time_ns, event, tag.src, tag.dst, tag.message_id, tag.kind, -1, tag.fragment_count,
             tag.payload_bytes, tag.wire_bytes, cause, delay_ns, None)
        )

    def table(self) -> pa.Table:
        """Every row so far, ordered by ``time_ns`` (ties: in the order they were logged).

        Returns
        -------
        pyarrow.Table
            With schema :data:`EVENTS_SCHEMA`.
        """
        if not self._rows:
            return EVENTS_SCHEMA.empty_table()
        rows = sorted(self._rows, key=itemgetter(0))  # (a stable sort: ties keep the logged order)
        columns = zip(*rows)  # (pyarrow takes each column's tuple as it is)
        arrays = [pa.array(column, type=fld.type) for column, fld in zip(columns, EVENTS_SCHEMA)]
        return pa.Table.from_arrays(arrays, schema=EVENTS_SCHEMA)
