"""MAVLink connection strings, checked without opening anything, and free local ports.

Two forms, as ``mavutil.mavlink_connection`` takes them: a network endpoint
``scheme:host:port`` (:class:`ConnectionAddress`: ``udpin``, ``udpout``,
``udpbcast``, ``tcp``, ``tcpin``) and a serial port ``DEVICE[,BAUD]``
(:class:`SerialAddress`: ``/dev/ttyACM0,115200``, ``COM3,57600``; the baud
rate defaults to 115200), parsed by :func:`parse_connection`. pymavlink is not
imported here, so a configuration's connection string can be validated
without it.
"""

from __future__ import annotations

import ipaddress
import os
import re
import socket
from dataclasses import dataclass

from links.errors import BusError

SUPPORTED_SCHEMES = ("udpin", "udpout", "udpbcast", "tcp", "tcpin")
INPUT_SCHEMES = frozenset({"udpin", "tcpin"})
DEFAULT_BAUD = 115200
_SERIAL_DEVICE = re.compile(r"^(/dev/\S+|COM\d+)$", re.IGNORECASE)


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

    @property
    def label(self) -> str:
        """A short name for file names (the port)."""
        return str(self.port)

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


@dataclass(frozen=True)
class SerialAddress:
    """A serial MAVLink port ``DEVICE[,BAUD]`` (a flight controller on USB or a telemetry radio)."""

    device: str
    baud: int = DEFAULT_BAUD

    @property
    def connection_string(self) -> str:
        """The string mavutil is given (``DEVICE,BAUD``)."""
        return f"{self.device},{self.baud}"

    @property
    def is_input(self) -> bool:
        """A serial port is a point-to-point link: no peer address to learn."""
        return False

    @property
    def label(self) -> str:
        """A short name for file names (the device's last path part)."""
        return self.device.replace("\\", "/").rsplit("/", 1)[-1]

    def check_exists(self) -> None:
        """Raise :class:`~links.errors.BusError` if the device is not there (nothing is opened)."""
        if self.device.startswith("/dev/") and not os.path.exists(self.device):
            raise BusError(f"MAVLink serial device {self.device} does not exist (connection {self.connection_string!r}); "
                           "is the autopilot plugged in? (ls /dev/ttyACM* /dev/ttyUSB*)")

    @classmethod
    def parse(cls, connection_string: str) -> SerialAddress:
        """Validate ``DEVICE[,BAUD]`` (the device's existence is checked when opening).

        Raises
        ------
        BusError
            Naming the string: not a serial device path, or a baud rate that is not a positive integer.
        """
        device, _, baud_text = connection_string.partition(",")
        if not _SERIAL_DEVICE.match(device):
            raise BusError(f"MAVLink connection string {connection_string!r}: {device!r} is not a serial device "
                           "(expected e.g. /dev/ttyACM0,115200 or COM3,57600)")
        try:
            baud = int(baud_text) if baud_text else DEFAULT_BAUD
        except ValueError:
            raise BusError(f"MAVLink connection string {connection_string!r}: baud rate {baud_text!r} is not an integer") from None
        if baud <= 0:
            raise BusError(f"MAVLink connection string {connection_string!r}: baud rate must be positive, got {baud}")
        return cls(device=device, baud=baud)


def parse_connection(connection_string: str) -> ConnectionAddress | SerialAddress:
    """A network endpoint (``scheme:host:port``) or a serial port (``DEVICE[,BAUD]``), validated.

    Raises
    ------
    BusError
        Naming the string and what is wrong with it.
    """
    if isinstance(connection_string, str) and _SERIAL_DEVICE.match(connection_string.partition(",")[0]):
        return SerialAddress.parse(connection_string)
    return ConnectionAddress.parse(connection_string)


def free_ports(host: str, count: int = 1, kind: str = "udp") -> list[int]:
    """``count`` distinct ports free on ``host`` right now (bound to port 0 together, then released).

    Parameters
    ----------
    host : str
        Local address to bind, e.g. ``127.0.0.1``.
    count : int
        How many ports.
    kind : {"udp", "tcp"}
        Socket type the ports are free for.

    Returns
    -------
    list of int
        The ports; another process may take one before it is used.
    """
    socket_type = {"udp": socket.SOCK_DGRAM, "tcp": socket.SOCK_STREAM}[kind]
    sockets, ports = [], []
    try:
        for _ in range(count):
            sock = socket.socket(socket.AF_INET, socket_type)
            sock.bind((host, 0))
            sockets.append(sock)
            ports.append(sock.getsockname()[1])
    finally:
        for sock in sockets:
            sock.close()
    return ports
