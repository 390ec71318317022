"""MAVLink telemetry out and ArduSub-style thruster commands, behind one class.

:class:`MavlinkEndpoint` is the only place that touches ``pymavlink.mavutil``. It
uses mavutil for what it is good at (parsing a connection string such as
``udpout:127.0.0.1:14550`` / ``udpin:0.0.0.0:14551`` / ``tcp:host:5760`` /
``tcpin:0.0.0.0:5760`` and owning the socket), and fixes the message set
explicitly:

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
Telemetry (:class:`TelemetryPublisher`), per vehicle, one system id each:

* ``HEARTBEAT`` at 1 Hz: ``MAV_TYPE_SUBMARINE``; autopilot
  ``MAV_AUTOPILOT_GENERIC`` by default, because a simulated vehicle does not
  answer the parameter and mission protocols a ground station starts when it sees
  ``MAV_AUTOPILOT_ARDUPILOTMEGA`` (pass ``autopilot=MAV_AUTOPILOT_ARDUPILOTMEGA``
  to look like ArduSub).
* ``LOCAL_POSITION_NED``: ``x = N``, ``y = E``, ``z = 0``; ``vx, vy`` are the body
  velocities ``(u, v)`` rotated by ``psi`` into NED; ``vz = 0``.
* ``ATTITUDE``: ``roll = pitch = 0``, ``yaw = psi`` wrapped to (-pi, pi],
  ``yawspeed = r``.
* ``time_boot_ms`` is the simulation time in ms (mod 2**32).

Commands (:class:`ManualControlMapping`), ArduSub conventions:

* ``MANUAL_CONTROL`` ``x`` forward, ``y`` lateral (starboard +), ``r`` yaw
  (clockwise +), each ``round(1000 * clip(tau_k / tau_max_k, -1, 1))``; ``z = 500``
  (neutral: no heave in the planar model); ``buttons = 0``. The decoder maps back
  ``tau_k = clip(field / 1000, -1, 1) * tau_max_k``.
* ArduSub only obeys ``MANUAL_CONTROL`` from its ground station system id
  (parameter ``SYSID_MYGCS``, default 255) and falls back to its GCS failsafe
  without a GCS ``HEARTBEAT``: the command endpoint defaults to system 255 and
  should call :meth:`MavlinkEndpoint.send_gcs_heartbeat` at 1 Hz.

Traffic log: :class:`TlogWriter` writes pymavlink's ``.tlog`` format (8-byte
big-endian microseconds since the Unix epoch, then the raw frame), readable with
``mavutil.mavlink_connection(path)``.
"""

from __future__ import annotations

import ipaddress
import math
import socket
import struct
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from pymavlink import mavutil
from pymavlink.dialects.v20 import common as mavlink_common

from links.errors import BusError, LinkConfigError

MAVLINK = mavlink_common
"""The MAVLink message set used by this module (MAVLink 2, ``common`` dialect)."""

SUPPORTED_SCHEMES = ("udpin", "udpout", "udpbcast", "tcp", "tcpin")
INPUT_SCHEMES = frozenset({"udpin", "tcpin"})
GCS_SYSTEM_ID = 255
MANUAL_CONTROL_SCALE = 1000
MANUAL_CONTROL_Z_NEUTRAL = 500
DEFAULT_TAU_MAX = (5.0, 5.0, 1.5)
"""Table I's input limits |tau| <= [5 N, 5 N, 1.5 N m]: full stick."""
_UINT32 = 2**32


# ---------------------------------------------------------------- addresses
@dataclass(frozen=True)
class ConnectionAddress:
    """A parsed ``scheme:host:port`` MAVLink connection string."""

    scheme: str
    host: str
    port: int

    @property
    def connection_string(self) -> str:
        """The string mavutil is given."""
        return f"{self.scheme}:{self.host}:{self.port}"

    @property
    def is_input(self) -> bool:
        """Whether this end listens (``udpin``, ``tcpin``) rather than connects out."""
        return self.scheme in INPUT_SCHEMES

    @classmethod
    def parse(cls, connection_string: str) -> ConnectionAddress:
        """Validate and resolve a connection string without opening anything.

        Raises
        ------
        BusError
            Naming the string: unknown scheme, missing or bad port, host that
            does not resolve.
        """
        if not isinstance(connection_string, str) or connection_string.count(":") != 2:
            raise BusError(
                f"MAVLink connection string {connection_string!r} is not 'scheme:host:port' "
                f"(scheme one of {', '.join(SUPPORTED_SCHEMES)}), e.g. 'udpout:127.0.0.1:14550'"
            )
        scheme, host, port_text = connection_string.split(":")
        if scheme not in SUPPORTED_SCHEMES:
            raise BusError(
                f"MAVLink connection string {connection_string!r}: unknown scheme {scheme!r}; "
                f"supported: {', '.join(SUPPORTED_SCHEMES)}"
            )
        try:
            port = int(port_text)
        except ValueError:
            raise BusError(f"MAVLink connection string {connection_string!r}: port {port_text!r} is not an integer") from None
        if not 1 <= port <= 65535:
            raise BusError(f"MAVLink connection string {connection_string!r}: port {port} not in 1..65535")
        if not host:
            raise BusError(f"MAVLink connection string {connection_string!r}: empty host")
        try:
            ipaddress.ip_address(host)
        except ValueError:
            try:
                socket.getaddrinfo(host, port, socket.AF_INET)
            except OSError as error:
                raise BusError(f"MAVLink connection string {connection_string!r}: host {host!r} does not resolve: {error}") from error
        return cls(scheme=scheme, host=host, port=port)


# ---------------------------------------------------------------------- tlog
class TlogWriter:
    """Append MAVLink frames to a ``.tlog`` file (mavutil's telemetry-log format).

    Each record is ``struct.pack(">Q", microseconds since the Unix epoch)``
    followed by the raw MAVLink frame, as ``mavutil`` writes and reads them.

    Parameters
    ----------
    path : str or Path
        File to create (truncated) or, with ``append=True``, extend.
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


# ------------------------------------------------------------ manual control
@dataclass(frozen=True)
class ManualControlFields:
    """The MANUAL_CONTROL axes sent or received.

    ``saturated``: on the sending side, tau exceeded ``tau_max`` on some axis and
    was clamped; on the receiving side, an axis was outside +-1000 and was clamped.
    """

    x: int
    y: int
    z: int
    r: int
    buttons: int = 0
    saturated: bool = False


@dataclass(frozen=True)
class ManualControlMapping:
    """Normalized tau <-> ArduSub MANUAL_CONTROL axes.

    Parameters
    ----------
    tau_max : tuple of float
        (X [N], Y [N], N [N m]) that maps to full stick (+-1000).
    """

    tau_max: tuple[float, float, float] = DEFAULT_TAU_MAX

    def __post_init__(self) -> None:
        if len(self.tau_max) != 3 or not all(math.isfinite(v) and v > 0 for v in self.tau_max):
            raise LinkConfigError(f"ManualControlMapping.tau_max must be three positive numbers, got {self.tau_max}")

    def encode(self, tau: Sequence[float] | np.ndarray) -> ManualControlFields:
        """Axes for ``tau`` (saturated to +-1000; ``saturated`` tells if it was).

        Raises
        ------
        ValueError
            If ``tau`` is not three finite numbers.
        """
        tau = np.asarray(tau, dtype=float)
        if tau.shape != (3,) or not np.all(np.isfinite(tau)):
            raise ValueError(f"tau must be 3 finite numbers, got {tau!r}")
        normalized = tau / np.asarray(self.tau_max)
        saturated = bool(np.any(np.abs(normalized) > 1.0))
        x, y, r = (int(v) for v in np.rint(np.clip(normalized, -1.0, 1.0) * MANUAL_CONTROL_SCALE))
        return ManualControlFields(x=x, y=y, z=MANUAL_CONTROL_Z_NEUTRAL, r=r, buttons=0, saturated=saturated)

    def decode(self, x: int, y: int, r: int) -> np.ndarray:
        """tau (3,) from received axes (out-of-range axes are clamped)."""
        normalized = np.clip(np.array([x, y, r], dtype=float) / MANUAL_CONTROL_SCALE, -1.0, 1.0)
        return normalized * np.asarray(self.tau_max)

    def decode_message(self, message: Any) -> np.ndarray:
        """tau (3,) from a received ``MANUAL_CONTROL`` message."""
        return self.decode(message.x, message.y, message.r)


@dataclass(frozen=True)
class ManualControlSample:
    """A MANUAL_CONTROL received and decoded."""

    tau: np.ndarray
    fields: ManualControlFields
    source_system: int
    target_system: int
    received_s: float


# ----------------------------------------------------------------- endpoint
def _wrap_angle(angle: float) -> float:
    wrapped = math.remainder(angle, 2.0 * math.pi)
    return math.pi if wrapped == -math.pi else wrapped


class MavlinkEndpoint:
    """One MAVLink connection (UDP or TCP) with an explicit dialect and optional tlog.

    Parameters
    ----------
    connection_string : str
        ``udpout:HOST:PORT`` (send to a ground station), ``udpin:HOST:PORT``
        (listen), ``udpbcast:...``, ``tcp:HOST:PORT`` (connect), ``tcpin:...``.
    source_system : int
        MAVLink system id of this end, 1..255 (a vehicle id for telemetry, 255
        for a ground station sending MANUAL_CONTROL).
    source_component : int
        Component id, 0..255 (default ``MAV_COMP_ID_AUTOPILOT1`` = 1).
    tlog_path : str or Path or None
        If given, every frame sent or received is logged there (see :class:`TlogWriter`).
    tlog_clock : callable
        Seconds since the Unix epoch for the tlog records.

    Raises
    ------
    BusError
        If the connection string is malformed, the host does not resolve, a
        ``tcp`` peer refuses the connection or a listening port cannot be bound.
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
        self.address = ConnectionAddress.parse(connection_string)
        self.source_system = int(source_system)
        self.source_component = int(source_component)
        try:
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
        connection.first_byte = False  # no protocol auto-switch (it would write os.environ)
        connection.WIRE_PROTOCOL_VERSION = MAVLINK.WIRE_PROTOCOL_VERSION
        self.tlog = TlogWriter(tlog_path, clock=tlog_clock) if tlog_path is not None else None
        self.messages_sent = 0
        self.messages_received = 0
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
        connection = self._require_open()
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

        ``timeout_s = 0`` reads what has already arrived without waiting.
        ``BAD_DATA`` (unparseable bytes) is never returned.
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
            if message is None:
                return None
            if message.get_type() == "BAD_DATA":
                continue
            self.messages_received += 1
            if self.tlog is not None:
                self.tlog.write(message.get_msgbuf())
            return message

    # -- telemetry
    def send_heartbeat(
        self,
        mav_type: int = MAVLINK.MAV_TYPE_SUBMARINE,
        autopilot: int = MAVLINK.MAV_AUTOPILOT_GENERIC,
        system_status: int = MAVLINK.MAV_STATE_ACTIVE,
        armed: bool = False,
        source_system: int | None = None,
    ) -> bytes:
        """HEARTBEAT of a vehicle (``MAV_TYPE_SUBMARINE``; see the module notes on ``autopilot``)."""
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

    def send_manual_control(
        self,
        tau: Sequence[float] | np.ndarray,
        mapping: ManualControlMapping = ManualControlMapping(),
        target_system: int = 1,
    ) -> ManualControlFields:
        """ArduSub-style MANUAL_CONTROL for ``tau`` (z = 500, buttons 0); return the axes sent.

        Raises
        ------
        ValueError
            If ``tau`` is not three finite numbers (nothing is sent).
        """
        fields = mapping.encode(tau)
        self.send_manual_control_fields(fields, target_system)
        return fields

    def send_neutral(self, target_system: int = 1) -> ManualControlFields:
        """Zero command: x = y = r = 0, z = 500, no buttons."""
        fields = ManualControlFields(x=0, y=0, z=MANUAL_CONTROL_Z_NEUTRAL, r=0)
        self.send_manual_control_fields(fields, target_system)
        return fields

    def recv_manual_control(
        self, mapping: ManualControlMapping = ManualControlMapping(), timeout_s: float = 0.0, target_system: int | None = None
    ) -> ManualControlSample | None:
        """Next MANUAL_CONTROL (for ``target_system`` if given), decoded to tau, or None."""
        deadline = time.monotonic() + timeout_s
        while True:
            message = self.recv("MANUAL_CONTROL", timeout_s=max(0.0, deadline - time.monotonic()))
            if message is None:
                return None
            if target_system is not None and message.target != target_system:
                continue
            out_of_range = any(abs(a) > MANUAL_CONTROL_SCALE for a in (message.x, message.y, message.r))
            fields = ManualControlFields(
                x=message.x, y=message.y, z=message.z, r=message.r, buttons=message.buttons, saturated=out_of_range
            )
            return ManualControlSample(
                tau=mapping.decode_message(message),
                fields=fields,
                source_system=message.get_srcSystem(),
                target_system=message.target,
                received_s=time.monotonic(),
            )


# --------------------------------------------------------------- telemetry
class TelemetryPublisher:
    """Decide from the (virtual or wall) time when a vehicle's telemetry is due, and send it.

    Parameters
    ----------
    endpoint : MavlinkEndpoint
        Where to send.
    rate_hz : float
        LOCAL_POSITION_NED and ATTITUDE rate.
    heartbeat_rate_hz : float
        HEARTBEAT rate (1 Hz).
    system_id : int or None
        Vehicle system id (default: the endpoint's ``source_system``); lets several
        vehicles share one endpoint.
    autopilot : int
        HEARTBEAT autopilot field (``MAV_AUTOPILOT_GENERIC`` by default).

    Notes
    -----
    Times are integer nanoseconds. The first :meth:`update` sends everything;
    after that a stream is sent when its next due time is reached, and due times
    advance on a fixed grid (no drift; a long gap sends once, not a burst). A
    time earlier than the last one (a new run) restarts the schedule.
    """

    def __init__(
        self,
        endpoint: MavlinkEndpoint,
        rate_hz: float = 10.0,
        heartbeat_rate_hz: float = 1.0,
        system_id: int | None = None,
        autopilot: int = MAVLINK.MAV_AUTOPILOT_GENERIC,
    ) -> None:
        if not (math.isfinite(rate_hz) and rate_hz > 0 and math.isfinite(heartbeat_rate_hz) and heartbeat_rate_hz > 0):
            raise LinkConfigError(f"telemetry rates must be > 0 Hz, got {rate_hz} and {heartbeat_rate_hz}")
        self.endpoint = endpoint
        self.period_ns = int(round(1e9 / rate_hz))
        self.heartbeat_period_ns = int(round(1e9 / heartbeat_rate_hz))
        self.system_id = system_id
        self.autopilot = autopilot
        self._next_state_ns: int | None = None
        self._next_heartbeat_ns: int | None = None
        self._last_ns: int | None = None
        self.sent: dict[str, int] = {"HEARTBEAT": 0, "LOCAL_POSITION_NED": 0, "ATTITUDE": 0}

    @staticmethod
    def _advance(due_ns: int, now_ns: int, period_ns: int) -> int:
        steps = (now_ns - due_ns) // period_ns + 1
        return due_ns + steps * period_ns

    def update(self, time_ns: int, eta: Sequence[float], nu: Sequence[float], armed: bool = False) -> list[str]:
        """Send whatever is due at ``time_ns``; return the message names sent."""
        time_ns = int(time_ns)
        if self._last_ns is not None and time_ns < self._last_ns:
            self._next_state_ns = self._next_heartbeat_ns = None
        self._last_ns = time_ns
        sent: list[str] = []
        if self._next_heartbeat_ns is None or time_ns >= self._next_heartbeat_ns:
            self.endpoint.send_heartbeat(autopilot=self.autopilot, armed=armed, source_system=self.system_id)
            sent.append("HEARTBEAT")
            base = time_ns if self._next_heartbeat_ns is None else self._next_heartbeat_ns
            self._next_heartbeat_ns = self._advance(base, time_ns, self.heartbeat_period_ns)
        if self._next_state_ns is None or time_ns >= self._next_state_ns:
            time_boot_ms = time_ns // 1_000_000
            self.endpoint.send_local_position_ned(time_boot_ms, eta, nu, source_system=self.system_id)
            self.endpoint.send_attitude(time_boot_ms, eta, nu, source_system=self.system_id)
            sent += ["LOCAL_POSITION_NED", "ATTITUDE"]
            base = time_ns if self._next_state_ns is None else self._next_state_ns
            self._next_state_ns = self._advance(base, time_ns, self.period_ns)
        for name in sent:
            self.sent[name] += 1
        return sent
