"""One MAVLink connection with an explicit message set: :class:`MavlinkEndpoint`.

:class:`MavlinkEndpoint` is the only place that touches ``pymavlink.mavutil``. It
uses mavutil for what it is good at (parsing a connection string such as
``udpout:127.0.0.1:14550`` / ``udpin:0.0.0.0:14551`` / ``tcp:host:5760`` /
``tcpin:0.0.0.0:5760``, see :mod:`links.mavlink.connection`, and owning the
socket), and fixes the message set explicitly:

* the dialect is ``pymavlink.dialects.v20.common`` (imported by name, MAVLink 2
  wire format, also parses MAVLink 1 frames). ``mavutil.set_dialect`` is *not*
  called (it swaps a process-wide module, and which wire version it picks
  depends on the ``MAVLINK20`` environment variable); instead the connection's
  ``mav`` object is replaced by one from that module, and mavutil's
  first-byte protocol auto-switch (which writes ``os.environ["MAVLINK20"]``) is
  turned off. Nothing here reads ``MAVLINK20`` or ``MAVLINK_DIALECT``.
  (Importing ``mavutil`` itself still sets ``MAVLINK_DIALECT=all`` in the
  environment if unset; that is pymavlink's import-time behaviour.)

Conventions
-----------
Vehicle state (sent by :class:`~links.mavlink.telemetry.TelemetryPublisher`):

* ``LOCAL_POSITION_NED``: ``x = N``, ``y = E``, ``z = 0``; ``vx, vy`` are the body
  velocities ``(u, v)`` rotated by ``psi`` into NED; ``vz = 0``.
* ``ATTITUDE``: ``roll = pitch = 0``, ``yaw = psi`` wrapped to (-pi, pi],
  ``yawspeed = r``.

Commands: ArduSub-style ``MANUAL_CONTROL`` with normalized axes (see
:mod:`links.mavlink.manual_control`). ArduSub only obeys ``MANUAL_CONTROL`` from
its ground station system id (parameter ``SYSID_MYGCS``, default 255) and falls
back to its GCS failsafe without a GCS ``HEARTBEAT``: the command endpoint
defaults to system 255 and should call :meth:`MavlinkEndpoint.send_gcs_heartbeat`
at 1 Hz.

Every frame sent or received can be logged to a ``.tlog``
(:class:`~links.mavlink.tlog.TlogWriter`).
"""

from __future__ import annotations

import math
import struct
import time
from collections import Counter, deque
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

import numpy as np
from pymavlink import mavutil
from pymavlink.dialects.v20 import common as mavlink_common

from links.errors import BusError, LinkConfigError
from links.mavlink.connection import SerialAddress, parse_connection
from links.mavlink.manual_control import (
    MANUAL_CONTROL_SCALE,
    NEUTRAL,
    ManualControlFields,
    ManualControlSample,
    encode_axes,
)
from links.mavlink.tlog import TlogWriter

MAVLINK = mavlink_common
"""The MAVLink message set used by this module (MAVLink 2, ``common`` dialect)."""

GCS_SYSTEM_ID = 255
REPLAY_WINDOW_S = 2.0
"""How long after a sender's last frame a sequence number far behind it is a replay (as DroneCAN's transfer-id timeout)."""
_UINT32 = 2**32


def _wrap_angle(angle: float) -> float:
    wrapped = math.remainder(angle, 2.0 * math.pi)
    return math.pi if wrapped == -math.pi else wrapped


class MavlinkEndpoint:
    """One MAVLink connection (UDP or TCP) with an explicit dialect and optional tlog.

    Parameters
    ----------
    connection_string : str
        ``udpout:HOST:PORT`` (send to a ground station), ``udpin:HOST:PORT``
        (listen), ``udpbcast:...``, ``tcp:HOST:PORT`` (connect), ``tcpin:...``,
        or a serial port ``/dev/ttyACM0,115200`` (see :mod:`links.mavlink.connection`).
    source_system : int
        MAVLink system id of this end, 1..255 (a vehicle id for telemetry, 255
        for a ground station sending MANUAL_CONTROL).
    source_component : int
        Component id, 0..255 (default ``MAV_COMP_ID_AUTOPILOT1`` = 1).
    tlog_path : str or Path or None
        If given, every frame sent or received is logged there (see :class:`~links.mavlink.tlog.TlogWriter`).
    tlog_clock : callable
        Seconds since the Unix epoch for the tlog records.

    Raises
    ------
    BusError
        If the connection string is malformed, the host does not resolve, a
        ``tcp`` peer refuses the connection, a listening port cannot be bound
        or a serial device does not exist.
        Nothing has been sent when this is raised.
    LinkConfigError
        If a system or component id is out of range.
    """

    def __init__(
        self,
        connection_string: str,
        source_system: int = 1,
        source_component: int = MAVLINK.MAV_COMP_ID_AUTOPILOT1,
        tlog_path: str | Path | None = None,
        tlog_clock: Callable[[], float] = time.time,
    ) -> None:
        if not 1 <= int(source_system) <= 255:
            raise LinkConfigError(f"MAVLink source_system must be in 1..255, got {source_system}")
        if not 0 <= int(source_component) <= 255:
            raise LinkConfigError(f"MAVLink source_component must be in 0..255, got {source_component}")
        self.address = parse_connection(connection_string)
        self.source_system = int(source_system)
        self.source_component = int(source_component)
        try:
            if isinstance(self.address, SerialAddress):
                self.address.check_exists()
                connection = mavutil.mavlink_connection(
                    self.address.device, baud=self.address.baud, source_system=self.source_system,
                    source_component=self.source_component, autoreconnect=False,
                )
            else:
                connection = mavutil.mavlink_connection(
                    self.address.connection_string,
                    source_system=self.source_system,
                    source_component=self.source_component,
                    autoreconnect=False,
                    retries=0,
                    reconnect_delay=0.0,
                )
        except (OSError, ValueError) as error:
            raise BusError(f"cannot open MAVLink endpoint {connection_string!r}: {type(error).__name__}: {error}") from error
        self._connection = connection
        self.mav = MAVLINK.MAVLink(connection, srcSystem=self.source_system, srcComponent=self.source_component)
        self.mav.robust_parsing = True
        connection.mav = self.mav
        self._datagram_messages: deque = deque()
        if isinstance(connection, mavutil.mavudp):
            connection.recv_msg = self._recv_datagram
        connection.first_byte = False  # no protocol auto-switch (it would write os.environ)
        connection.WIRE_PROTOCOL_VERSION = MAVLINK.WIRE_PROTOCOL_VERSION
        self.tlog = TlogWriter(tlog_path, clock=tlog_clock) if tlog_path is not None else None
        self.messages_sent = 0
        self.messages_received = 0
        self.rejected: Counter[str] = Counter()
        self._last_frame: dict[tuple[int, int], tuple[bytes, int, float]] = {}  # (system, component) -> last accepted
        self._start_monotonic = time.monotonic()

    # -- lifecycle
    def close(self) -> None:
        """Close the socket and the tlog (idempotent)."""
        if self._connection is not None:
            try:
                self._connection.close()
            except OSError:
                pass
            self._connection = None
        if self.tlog is not None:
            self.tlog.close()

    def __enter__(self) -> MavlinkEndpoint:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    @property
    def connection_string(self) -> str:
        """The validated connection string."""
        return self.address.connection_string

    def _require_open(self) -> Any:
        if self._connection is None:
            raise BusError(f"MAVLink endpoint {self.connection_string!r} is closed")
        return self._connection

    # -- raw send / receive
    def send(self, message: Any, source_system: int | None = None) -> bytes:
        """Pack and send one message; return the frame bytes.

        Parameters
        ----------
        message : pymavlink message
            E.g. from ``endpoint.mav.heartbeat_encode(...)``.
        source_system : int, optional
            Send with this system id instead of the endpoint's (one socket for
            several vehicles).
        """
        self._require_open()
        previous = self.mav.srcSystem
        if source_system is not None:
            if not 1 <= int(source_system) <= 255:
                raise LinkConfigError(f"MAVLink source_system must be in 1..255, got {source_system}")
            self.mav.srcSystem = int(source_system)
        try:
            self.mav.send(message)
        except OSError as error:
            raise BusError(f"MAVLink send failed on {self.connection_string!r}: {error}") from error
        finally:
            self.mav.srcSystem = previous
        frame = bytes(message.get_msgbuf())
        if self.tlog is not None:
            self.tlog.write(frame)
        self.messages_sent += 1
        return frame

    def recv(self, types: str | Sequence[str] | None = None, timeout_s: float = 0.0) -> Any | None:
        """Next message (of ``types`` if given) within ``timeout_s``, else None.

        ``timeout_s = 0`` reads what has already arrived without waiting. Never
        returned, and counted in :attr:`rejected` by reason: bytes that do not
        parse (``bad_data``: a broken frame or CRC), bytes that make pymavlink
        raise (``unparseable``), an exact repeat of the last frame from the
        same system and component (``duplicate``: a duplicated or replayed
        datagram), and, within ``REPLAY_WINDOW_S`` of that sender's last frame,
        one whose sequence number is more than half the 8-bit window behind it
        (``stale``: a replay of a recent frame). MAVLink without signing has no
        authentication, so an older replay is indistinguishable from new data.
        """
        connection = self._require_open()
        wanted = None if types is None else ([types] if isinstance(types, str) else list(types))
        deadline = time.monotonic() + timeout_s
        while True:
            remaining = deadline - time.monotonic()
            try:
                # pymavlink's recv_match(timeout=0) returns before it reads anything; without a
                # timeout a non-blocking recv_match reads what is waiting and then returns None.
                message = connection.recv_match(type=wanted, blocking=remaining > 0,
                                                timeout=remaining if remaining > 0 else None)
            except OSError as error:
                raise BusError(f"MAVLink receive failed on {self.connection_string!r}: {error}") from error
            except (ValueError, TypeError, IndexError, KeyError, struct.error, UnicodeDecodeError, mavutil.mavlink.MAVError):
                self.rejected["unparseable"] += 1  # (hostile bytes can make pymavlink raise instead of BAD_DATA)
                continue
            if message is None:
                return None
            if message.get_type() == "BAD_DATA":
                self.rejected["bad_data"] += 1
                continue
            verdict = self._replay_verdict(message)
            if verdict is not None:
                self.rejected[verdict] += 1
                continue
            self.messages_received += 1
            if self.tlog is not None:
                self.tlog.write(message.get_msgbuf())
            return message

    def _recv_datagram(self) -> Any | None:
        """mavutil's ``recv_msg`` for UDP, one datagram at a time: every frame in it, nothing carried over.

        pymavlink parses UDP as a byte stream, so a datagram of noise that ends
        in what looks like the start of a frame would swallow the next, genuine
        datagram. Over UDP a frame never spans two datagrams: what a datagram
        leaves unparsed is dropped (the parser starts afresh), and a datagram
        without a whole frame comes back as ``BAD_DATA``.
        """
        connection = self._connection
        if not self._datagram_messages:
            connection.pre_message()
            data = connection.recv()
            if not data:
                return None
            messages = self.mav.parse_buffer(data) or []
            # (the generated parser's own state: reset as its constructor sets it)
            self.mav.buf, self.mav.buf_index = bytearray(), 0
            self.mav.expected_length = MAVLINK.HEADER_LEN_V1 + 2
            self.mav.have_prefix_error = False
            self._datagram_messages.extend(messages or [MAVLINK.MAVLink_bad_data(bytes(data), "no whole frame")])
        message = self._datagram_messages.popleft()
        if message.get_type() != "BAD_DATA":
            connection.post_message(message)
        return message

    def _replay_verdict(self, message: Any) -> str | None:
        """``duplicate`` or ``stale`` for a replayed frame (see :meth:`recv`), else None (the frame is then the sender's last)."""
        source = (message.get_srcSystem(), message.get_srcComponent())
        frame, seq, now = bytes(message.get_msgbuf()), message.get_seq(), time.monotonic()
        last = self._last_frame.get(source)
        if last is not None and last[0] == frame:
            return "duplicate"
        if last is not None and now - last[2] < REPLAY_WINDOW_S and (seq - last[1]) % 256 > 128:
            return "stale"
        self._last_frame[source] = (frame, seq, now)
        return None

    # -- telemetry
    def send_heartbeat(
        self,
        mav_type: int = MAVLINK.MAV_TYPE_SUBMARINE,
        autopilot: int = MAVLINK.MAV_AUTOPILOT_GENERIC,
        system_status: int = MAVLINK.MAV_STATE_ACTIVE,
        armed: bool = False,
        source_system: int | None = None,
    ) -> bytes:
        """HEARTBEAT of a vehicle (``MAV_TYPE_SUBMARINE``; on ``autopilot`` see :mod:`links.mavlink.telemetry`)."""
        base_mode = MAVLINK.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED | (MAVLINK.MAV_MODE_FLAG_SAFETY_ARMED if armed else 0)
        message = self.mav.heartbeat_encode(mav_type, autopilot, base_mode, 0, system_status)
        return self.send(message, source_system)

    def send_gcs_heartbeat(self) -> bytes:
        """HEARTBEAT of a ground station (keeps ArduSub's GCS failsafe quiet)."""
        message = self.mav.heartbeat_encode(
            MAVLINK.MAV_TYPE_GCS, MAVLINK.MAV_AUTOPILOT_INVALID, 0, 0, MAVLINK.MAV_STATE_ACTIVE
        )
        return self.send(message)

    def send_local_position_ned(
        self, time_boot_ms: int, eta: Sequence[float], nu: Sequence[float], source_system: int | None = None
    ) -> bytes:
        """LOCAL_POSITION_NED from ``eta = (N, E, psi)`` and body ``nu = (u, v, r)``."""
        north, east, psi = (float(v) for v in eta[:3])
        u, v = float(nu[0]), float(nu[1])
        cos_psi, sin_psi = math.cos(psi), math.sin(psi)
        message = self.mav.local_position_ned_encode(
            int(time_boot_ms) % _UINT32,
            north,
            east,
            0.0,
            u * cos_psi - v * sin_psi,
            u * sin_psi + v * cos_psi,
            0.0,
        )
        return self.send(message, source_system)

    def send_attitude(
        self, time_boot_ms: int, eta: Sequence[float], nu: Sequence[float], source_system: int | None = None
    ) -> bytes:
        """ATTITUDE with ``yaw = psi`` (wrapped to (-pi, pi]) and ``yawspeed = r``."""
        message = self.mav.attitude_encode(
            int(time_boot_ms) % _UINT32, 0.0, 0.0, _wrap_angle(float(eta[2])), 0.0, 0.0, float(nu[2])
        )
        return self.send(message, source_system)

    def send_global_position_int(
        self, time_boot_ms: int, lat_deg: float, lon_deg: float, alt_m: float, eta: Sequence[float],
        nu: Sequence[float], source_system: int | None = None,
    ) -> bytes:
        """GLOBAL_POSITION_INT at (lat, lon), ``alt_m`` above MSL (relative altitude 0), NED velocity, heading psi."""
        psi = float(eta[2])
        u, v = float(nu[0]), float(nu[1])
        cos_psi, sin_psi = math.cos(psi), math.sin(psi)
        message = self.mav.global_position_int_encode(
            int(time_boot_ms) % _UINT32,
            int(round(lat_deg * 1e7)),
            int(round(lon_deg * 1e7)),
            int(round(alt_m * 1000)),
            0,
            int(round(100 * (u * cos_psi - v * sin_psi))),
            int(round(100 * (u * sin_psi + v * cos_psi))),
            0,
            int(round(math.degrees(psi) * 100)) % 36000,
        )
        return self.send(message, source_system)

    def send_sys_status(self, load: float | None, source_system: int | None = None) -> bytes:
        """SYS_STATUS: ``load`` (fraction of the control period the controller computed, None: unknown); no battery data."""
        load_permille = 0 if load is None else int(min(max(round(1000 * load), 0), 1000))
        message = self.mav.sys_status_encode(0, 0, 0, load_permille, 65535, -1, -1, 0, 0, 0, 0, 0, 0)
        return self.send(message, source_system)

    def send_named_value_float(self, time_boot_ms: int, name: str, value: float, source_system: int | None = None) -> bytes:
        """NAMED_VALUE_FLOAT ``name`` (at most 10 characters) = ``value``.

        Raises
        ------
        LinkConfigError
            If the name does not fit.
        """
        if not 1 <= len(name) <= 10:
            raise LinkConfigError(f"NAMED_VALUE_FLOAT name must have 1..10 characters, got {name!r}")
        message = self.mav.named_value_float_encode(int(time_boot_ms) % _UINT32, name.encode(), float(value))
        return self.send(message, source_system)

    # -- commands
    def send_manual_control_fields(self, fields: ManualControlFields, target_system: int = 1) -> bytes:
        """MANUAL_CONTROL with the given axes (each clamped to its valid range)."""
        message = self.mav.manual_control_encode(
            int(target_system),
            int(np.clip(fields.x, -MANUAL_CONTROL_SCALE, MANUAL_CONTROL_SCALE)),
            int(np.clip(fields.y, -MANUAL_CONTROL_SCALE, MANUAL_CONTROL_SCALE)),
            int(np.clip(fields.z, 0, MANUAL_CONTROL_SCALE)),
            int(np.clip(fields.r, -MANUAL_CONTROL_SCALE, MANUAL_CONTROL_SCALE)),
            int(fields.buttons),
        )
        return self.send(message)

    def send_manual_control(self, axes: Sequence[float] | np.ndarray, target_system: int = 1) -> ManualControlFields:
        """ArduSub-style MANUAL_CONTROL for normalized ``axes`` (x, y, r; z = 500, buttons 0); return the fields sent.

        Raises
        ------
        ValueError
            If ``axes`` is not three finite numbers (nothing is sent).
        """
        fields = encode_axes(axes)
        self.send_manual_control_fields(fields, target_system)
        return fields

    def send_neutral(self, target_system: int = 1) -> ManualControlFields:
        """Zero command: x = y = r = 0, z = 500, no buttons."""
        self.send_manual_control_fields(NEUTRAL, target_system)
        return NEUTRAL

    def recv_manual_control(self, timeout_s: float = 0.0, target_system: int | None = None) -> ManualControlSample | None:
        """Next MANUAL_CONTROL (for ``target_system`` if given), decoded to normalized axes, or None."""
        deadline = time.monotonic() + timeout_s
        while True:
            message = self.recv("MANUAL_CONTROL", timeout_s=max(0.0, deadline - time.monotonic()))
            if message is None:
                return None
            if target_system is not None and message.target != target_system:
                continue
            return ManualControlSample.from_message(message, received_s=time.monotonic())
