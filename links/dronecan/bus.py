"""The CAN bus a DroneCAN node talks on: its description (:class:`CanBusConfig`) and opening it.

The description uses python-can's own names, and :func:`open_bus` opens it with
python-can's own conventions (``can.Bus(interface=..., channel=...,
bitrate=..., **options)``). It describes the bus only; how a node appears on it
(node id, ESC indices, priority) is given to the node classes (see
:mod:`links.dronecan.node`).

python-can is imported only where it is needed (the interface check and
:func:`open_bus`): a scenario with a bus section validates without it.

Interfaces
----------
``virtual``
    In-process bus for tests (``channel`` names the bus; use a unique name). A
    description may leave the channel out when its user names one for each run;
    opening needs it.
``udp_multicast``
    Between processes on one machine (``channel`` is the multicast group, e.g.
    ``239.74.163.2``; ``options={"port": 43113}``). Note: a sender also receives
    its own frames on this interface (multicast loopback), which the endpoints
    here tolerate because they filter by data type.
``socketcan``, ``slcan``, ``pcan``
    Real hardware (``channel`` e.g. ``can0``, ``/dev/ttyACM0``, ``PCAN_USBBUS1``).
    SocketCAN takes its bitrate from ``ip link set can0 type can bitrate 1000000``;
    ``slcan`` and ``pcan`` take ``bitrate`` (DroneCAN normally runs at 1 Mbit/s).
"""

from __future__ import annotations

import time
from collections.abc import Callable, Iterator, Mapping
from typing import TYPE_CHECKING, Any

from pydantic import (
    BaseModel,
    ConfigDict,
    Field,
    ValidationError,
    field_validator,
    model_validator,
)

from links.errors import BusError, LinkConfigError, format_validation_error

if TYPE_CHECKING:
    import can

DEFAULT_INTERFACE = "virtual"
"""python-can's in-process interface (built into python-can)."""
DEFAULT_BITRATE = 1_000_000
"""DroneCAN's usual bit rate [bit/s]."""
INTERFACES_NEEDING_CHANNEL = frozenset({"virtual", "udp_multicast", "socketcan", "slcan", "pcan"})
"""Interfaces this project documents; opening one of these without a ``channel`` is a config error."""
CHANNEL_NAMED_WHEN_OPENED = frozenset({"virtual"})
"""Interfaces whose description may leave the channel out (it is needed to open the bus)."""


def check_bus_fields(interface: str, channel, options, needing_channel=INTERFACES_NEEDING_CHANNEL) -> None:
    """Check python-can bus fields that cannot work together (for validators).

    Parameters
    ----------
    interface, channel, options
        As given to ``can.Bus``.
    needing_channel : set of str
        Interfaces for which a missing channel is an error.

    Raises
    ------
    ValueError
        Saying which field is wrong.
    """
    if interface in needing_channel and channel in (None, ""):
        raise ValueError(
            f"channel: interface {interface!r} needs a channel "
            "(virtual: a bus name; udp_multicast: a multicast group such as 239.74.163.2; "
            "socketcan: e.g. can0; slcan: a serial port; pcan: e.g. PCAN_USBBUS1)"
        )
    reserved = {"interface", "channel", "bitrate"} & set(options)
    if reserved:
        raise ValueError(f"options: must not repeat {sorted(reserved)}; use the fields of the same name")


class CanBusConfig(BaseModel):
    """Which CAN bus to use (python-can's own names: interface, channel, bitrate).

    Parameters
    ----------
    interface : str
        A python-can interface name (``can.interfaces.VALID_INTERFACES``):
        ``virtual``, ``udp_multicast``, ``socketcan``, ``slcan``, ``pcan``, ...
    channel : str or int or None
        python-can channel (bus name, multicast group, ``can0``, serial port,
        ``PCAN_USBBUS1``). Required for the interfaces listed in the module
        docstring; a ``virtual`` bus gets its name when it is opened.
    bitrate : int
        Bit rate [bit/s]: passed to ``can.Bus`` (interfaces that set no bit rate,
        such as ``virtual`` and ``socketcan``, ignore it); frame timing in
        simulation uses it.
    options : dict
        Extra keyword arguments passed to ``can.Bus`` (e.g. ``{"port": 43113}``
        for ``udp_multicast``).
    """

    model_config = ConfigDict(extra="forbid", frozen=True)

    interface: str = Field(
        DEFAULT_INTERFACE, description="python-can interface: virtual, udp_multicast, socketcan, slcan, pcan, ..."
    )
    channel: str | int | None = Field(
        None, description="python-can channel; a 'virtual' bus may leave it out and be given one when opened."
    )
    bitrate: int = Field(
        DEFAULT_BITRATE, gt=0, le=8_000_000, description="Bit rate [bit/s]; frame timing in simulation uses it."
    )
    options: dict[str, Any] = Field(default_factory=dict, description="Extra keyword arguments for can.Bus.")

    @field_validator("interface")
    @classmethod
    def _known_interface(cls, value: str) -> str:
        if value == DEFAULT_INTERFACE:  # built into python-can: the default bus validates without importing it
            return value
        # Imported here, not at the top: python-can takes about 0.1 s to import (python -X importtime),
        # which every scenario validation would pay.
        import can

        if value not in can.interfaces.VALID_INTERFACES:
            known = ", ".join(sorted(can.interfaces.VALID_INTERFACES))
            raise ValueError(f"unknown python-can interface {value!r}; python-can knows: {known}")
        return value

    @model_validator(mode="after")
    def _channel_present(self) -> CanBusConfig:
        check_bus_fields(self.interface, self.channel, self.options, INTERFACES_NEEDING_CHANNEL - CHANNEL_NAMED_WHEN_OPENED)
        return self


def load_can_bus_config(data: Mapping[str, Any] | CanBusConfig, source: str = "can bus config") -> CanBusConfig:
    """Validate a mapping (e.g. a YAML section) into a :class:`CanBusConfig`.

    Raises
    ------
    LinkConfigError
        Naming ``source``, each failing field path and what was expected.
    """
    if isinstance(data, CanBusConfig):
        return data
    try:
        return CanBusConfig.model_validate(dict(data))
    except ValidationError as error:
        raise LinkConfigError(format_validation_error(error, source)) from error
    except TypeError as error:
        raise LinkConfigError(f"{source}: expected a mapping, got {type(data).__name__}") from error


def open_bus(config: CanBusConfig | Mapping[str, Any], source: str = "can bus config") -> can.BusABC:
    """Open the python-can bus described by ``config``.

    Parameters
    ----------
    config : CanBusConfig or mapping
        Validated first (see :func:`load_can_bus_config`).
    source : str
        Where ``config`` came from, named in configuration errors.

    Returns
    -------
    can.BusABC
        ``can.Bus(interface=..., channel=..., bitrate=..., **options)``; for
        ``virtual``, ``receive_own_messages`` defaults to False.

    Raises
    ------
    LinkConfigError
        If the configuration is invalid or names no channel (nothing is opened).
    BusError
        If python-can cannot open the bus (driver missing, no such device, ...);
        the message names the interface and channel.
    """
    config = load_can_bus_config(config, source)
    try:
        check_bus_fields(config.interface, config.channel, config.options)
    except ValueError as error:
        raise LinkConfigError(f"{source}: {error}") from error
    import can  # at first use, like the interface check (see there)

    kwargs: dict[str, Any] = {"interface": config.interface, "channel": config.channel, "bitrate": config.bitrate}
    if config.interface == "virtual":
        kwargs["receive_own_messages"] = False
    kwargs.update(config.options)
    try:
        return can.Bus(**kwargs)
    except (can.CanError, OSError, ImportError, ValueError, TypeError) as error:
        raise BusError(
            f"cannot open CAN bus interface={config.interface!r} channel={config.channel!r}: "
            f"{type(error).__name__}: {error}"
        ) from error


def receive(bus: can.BusABC, timeout_s: float, who: str, on_malformed: Callable[[], None] | None = None) -> can.Message | None:
    """The next frame on ``bus`` within ``timeout_s`` (seconds, as python-can takes them), or None.

    A datagram that is not a CAN frame (python-can's ``udp_multicast`` cannot
    unpack it: noise on the group, another program's traffic) is counted with
    ``on_malformed`` and dropped, as a node drops a corrupted frame, and the
    wait goes on. A failure of the bus itself is a :class:`~links.errors.BusError`
    naming ``who``.
    """
    import can  # at first use, like the interface check (see there)

    deadline = time.monotonic() + timeout_s
    while True:
        try:
            return bus.recv(timeout=max(0.0, deadline - time.monotonic()))
        except can.CanOperationError as error:
            if error.__cause__ is None or isinstance(error.__cause__, OSError):  # the bus, not the data
                raise BusError(f"{who}: CAN receive failed: {error}") from error
            if on_malformed is not None:
                on_malformed()
        except (can.CanError, OSError) as error:
            raise BusError(f"{who}: CAN receive failed: {error}") from error


def waiting_frames(bus: can.BusABC, who: str, on_malformed: Callable[[], None] | None = None) -> Iterator[can.Message]:
    """Every frame waiting on ``bus`` now (non-blocking :func:`receive` until none is left)."""
    while (message := receive(bus, 0.0, who, on_malformed)) is not None:
        yield message
