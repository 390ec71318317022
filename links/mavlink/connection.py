"""MAVLink connection strings (``scheme:host:port``), checked without opening anything, and free local ports.

pymavlink is not imported here, so a configuration's connection string can be
validated without it.
"""

from __future__ import annotations

import ipaddress
import socket
from dataclasses import dataclass

from links.errors import BusError

SUPPORTED_SCHEMES = ("udpin", "udpout", "udpbcast", "tcp", "tcpin")
INPUT_SCHEMES = frozenset({"udpin", "tcpin"})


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
