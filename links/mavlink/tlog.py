"""MAVLink traffic logs in pymavlink's ``.tlog`` format.

Each record is 8-byte big-endian microseconds since the Unix epoch, then the
raw frame; ``mavutil.mavlink_connection(path)`` reads the file back.
"""

from __future__ import annotations

import struct
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

from links.errors import BusError


class TlogWriter:
    """Append MAVLink frames to a ``.tlog`` file (mavutil's telemetry-log format).

    Each record is ``struct.pack(">Q", microseconds since the Unix epoch)``
    followed by the raw MAVLink frame, as ``mavutil`` writes and reads them.

    Parameters
    ----------
    path : str or Path
        File to create (truncated) or, with ``append=True``, extend.
    append : bool
        Extend an existing file instead of truncating it.
    clock : callable
        Seconds since the Unix epoch for records written without a timestamp.
        For virtual time, pass e.g. ``lambda: epoch_start_s + sim_time_s``;
        readers reject jumps of more than 3 days between records.
    """

    def __init__(self, path: str | Path, append: bool = False, clock: Callable[[], float] = time.time) -> None:
        self.path = Path(path)
        self._clock = clock
        try:
            self._file = open(self.path, "ab" if append else "wb")  # noqa: SIM115 - closed in close()
        except OSError as error:
            raise BusError(f"cannot open MAVLink log {self.path}: {error}") from error
        self.records = 0

    def write(self, frame: bytes | Any, timestamp_s: float | None = None) -> None:
        """Write one frame (bytes, or a pymavlink message after it was packed)."""
        data = frame if isinstance(frame, (bytes, bytearray)) else frame.get_msgbuf()
        when = self._clock() if timestamp_s is None else timestamp_s
        self._file.write(struct.pack(">Q", int(round(when * 1e6))) + bytes(data))
        self.records += 1

    def flush(self) -> None:
        """Flush buffered records to the file."""
        self._file.flush()

    def close(self) -> None:
        """Flush and close (idempotent)."""
        if not self._file.closed:
            self._file.close()

    def __enter__(self) -> TlogWriter:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()
