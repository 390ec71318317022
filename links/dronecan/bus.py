"""DroneCAN thruster commands over a python-can bus.

The controller side sends ``uavcan.equipment.esc.RawCommand`` with
:class:`RawCommandSender`; the plant side (HIL runtime, or a real vehicle's ESCs)
decodes them with :class:`EscEndpoint` and may answer with
``uavcan.equipment.esc.Status``.

Only the ``dronecan`` library's DSDL types and transport framing are used
(``dronecan.transport.Transfer.to_frames`` / ``from_frames``), over a plain
:class:`can.BusABC` opened by :func:`open_bus` with python-can's own conventions
(``can.Bus(interface=..., channel=..., bitrate=...)``). ``dronecan.make_node`` is
deliberately not used: its python-can driver passes receive timeouts in
milliseconds where python-can takes seconds and calls ``flush_tx_buffer()``,
which ``udp_multicast`` does not implement. Reassembly of multi-frame transfers
is done here (:class:`TransferReassembler`, toggle and transfer-id checks, CRC
checked by ``Transfer.from_frames``) rather than with
``dronecan.transport.TransferManager``, whose stale-transfer cleanup mutates a
dict while iterating over it.

Interfaces
----------
``virtual``
    In-process bus for tests (``channel`` names the bus; use a unique name).
``udp_multicast``
    Between processes on one machine (``channel`` is the multicast group, e.g.
    ``239.74.163.2``; ``options={"port": 43113}``). Note: a sender also receives
    its own frames on this interface (multicast loopback), which the endpoints
    here tolerate because they filter by data type.
``socketcan``, ``slcan``, ``pcan``
    Real hardware (``channel`` e.g. ``can0``, ``/dev/ttyACM0``, ``PCAN_USBBUS1``).
    SocketCAN takes its bitrate from ``ip link set can0 type can bitrate 1000000``;
    ``slcan`` and ``pcan`` take ``bitrate`` (DroneCAN normally runs at 1 Mbit/s).

Scaling of ``RawCommand``
-------------------------
A normalized command ``c`` in [-1, 1] is sent as ``round(c * 8191)`` clamped to
the int14 range [-8192, 8191] (so |c| > 1 saturates, and +-1 map to +-8191). On
receipt an int14 ``v`` becomes ``v / 8191`` clamped to [-1, 1] (so -8192 -> -1).
The array index is the ESC index; ESCs below the highest index used that are not
one of ours are sent 0.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

import can
import dronecan
import numpy as np
from dronecan.transport import Frame, Transfer, TransferError
from pydantic import BaseModel, ConfigDict, Field, ValidationError, field_validator, model_validator

from controllers.thrusters import DEFAULT_GEOMETRY, THRUSTER_COUNT, ThrusterGeometry
from links.errors import BusError, LinkConfigError

RAW_COMMAND_TYPE = dronecan.uavcan.equipment.esc.RawCommand
ESC_STATUS_TYPE = dronecan.uavcan.equipment.esc.Status
RAW_COMMAND_DTID: int = RAW_COMMAND_TYPE.default_dtid  # 1030
ESC_STATUS_DTID: int = ESC_STATUS_TYPE.default_dtid  # 1034
INT14_MIN = -8192
INT14_MAX = 8191
RAW_COMMAND_MAX_ESCS = 20
TRANSFER_ID_MODULO = 32
DEFAULT_PRIORITY = 16
"""Transfer priority 0 (highest) .. 31 (lowest); ArduPilot sends ESC commands at high priority."""

INTERFACES_NEEDING_CHANNEL = frozenset({"virtual", "udp_multicast", "socketcan", "slcan", "pcan"})
"""Interfaces this project documents; for these a missing ``channel`` is a config error."""


def check_bus_fields(interface: str, channel, options, needing_channel=INTERFACES_NEEDING_CHANNEL) -> None:
    """python-can bus fields that cannot work together; a ValueError says which (for validators).

    Parameters
    ----------
    interface, channel, options
        As given to ``can.Bus``.
    needing_channel : set of str
        Interfaces for which a missing channel is an error.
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


# --------------------------------------------------------------------- config
class CanBusConfig(BaseModel):
    """Which CAN bus to use and how this node appears on it.

    Parameters
    ----------
    interface : str
        A python-can interface name (``can.interfaces.VALID_INTERFACES``):
        ``virtual``, ``udp_multicast``, ``socketcan``, ``slcan``, ``pcan``, ...
    channel : str or int or None
        python-can channel (bus name, multicast group, ``can0``, serial port,
        ``PCAN_USBBUS1``). Required for the interfaces listed above.
    bitrate : int or None
        Bit rate [bit/s] where the interface sets it (``slcan``, ``pcan``).
    node_id : int
        DroneCAN node id of this node, 1..127.
    esc_indices : list of int
        ESC index (``RawCommand`` array index) of thruster 0..3, in the order of
        :class:`~controllers.thrusters.ThrusterGeometry`.
    priority : int
        Transfer priority 0..31 of the frames this node sends.
    options : dict
        Extra keyword arguments passed to ``can.Bus`` (e.g. ``{"port": 43113}``
        for ``udp_multicast``).
    """

    model_config = ConfigDict(extra="forbid", frozen=True)

    interface: str
    channel: str | int | None = None
    bitrate: int | None = Field(default=None, gt=0, le=8_000_000)
    node_id: int = Field(ge=1, le=127)
    esc_indices: list[int] = Field(default_factory=lambda: list(range(THRUSTER_COUNT)))
    priority: int = Field(default=DEFAULT_PRIORITY, ge=0, le=31)
    options: dict[str, Any] = Field(default_factory=dict)

    @field_validator("interface")
    @classmethod
    def _known_interface(cls, value: str) -> str:
        known = sorted(can.interfaces.VALID_INTERFACES)
        if value not in can.interfaces.VALID_INTERFACES:
            raise ValueError(f"unknown python-can interface {value!r}; python-can knows: {', '.join(known)}")
        return value

    @field_validator("esc_indices")
    @classmethod
    def _valid_esc_indices(cls, value: list[int]) -> list[int]:
        check_esc_indices(value, THRUSTER_COUNT)
        return value

    @model_validator(mode="after")
    def _channel_present(self) -> CanBusConfig:
        check_bus_fields(self.interface, self.channel, self.options, INTERFACES_NEEDING_CHANNEL)
        return self


def check_esc_indices(esc_indices: Sequence[int], thruster_count: int) -> None:
    """Raise ``ValueError`` unless ``esc_indices`` are ``thruster_count`` distinct indices in 0..19."""
    indices = list(esc_indices)
    if len(indices) != thruster_count:
        raise ValueError(
            f"esc_indices has {len(indices)} entries but the thruster geometry has {thruster_count} thrusters"
        )
    if len(set(indices)) != len(indices):
        raise ValueError(f"esc_indices must be distinct, got {indices}")
    bad = [i for i in indices if not 0 <= i < RAW_COMMAND_MAX_ESCS]
    if bad:
        raise ValueError(f"esc_indices must be in 0..{RAW_COMMAND_MAX_ESCS - 1} (RawCommand length), got {bad}")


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
        problems = "; ".join(
            f"{'.'.join(str(p) for p in item['loc']) or '<root>'}: {item['msg']}" for item in error.errors()
        )
        raise LinkConfigError(f"{source}: {problems}") from error
    except TypeError as error:
        raise LinkConfigError(f"{source}: expected a mapping, got {type(data).__name__}") from error


def open_bus(config: CanBusConfig | Mapping[str, Any]) -> can.BusABC:
    """Open the python-can bus described by ``config``.

    Parameters
    ----------
    config : CanBusConfig or mapping
        Validated first (see :func:`load_can_bus_config`).

    Returns
    -------
    can.BusABC
        ``can.Bus(interface=..., channel=..., bitrate=..., **options)``; for
        ``virtual``, ``receive_own_messages`` defaults to False.

    Raises
    ------
    LinkConfigError
        If the configuration is invalid (nothing is opened).
    BusError
        If python-can cannot open the bus (driver missing, no such device, ...);
        the message names the interface and channel.
    """
    config = load_can_bus_config(config)
    kwargs: dict[str, Any] = {"interface": config.interface, "channel": config.channel}
    if config.bitrate is not None:
        kwargs["bitrate"] = config.bitrate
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


# ------------------------------------------------------------------ encoding
def encode_raw_command(commands: Sequence[float] | np.ndarray) -> list[int]:
    """Normalized commands -> int14 values ``round(c * 8191)`` clamped to [-8192, 8191].

    Raises
    ------
    ValueError
        If any command is not finite (a NaN must never reach a thruster).
    """
    values = np.asarray(commands, dtype=float).reshape(-1)
    if not np.all(np.isfinite(values)):
        raise ValueError(f"thruster commands must be finite, got {values.tolist()}")
    return [int(v) for v in np.clip(np.rint(values * INT14_MAX), INT14_MIN, INT14_MAX)]


def decode_raw_command(values: Sequence[int]) -> np.ndarray:
    """int14 values -> normalized commands ``v / 8191`` clamped to [-1, 1]."""
    return np.clip(np.asarray(values, dtype=float) / INT14_MAX, -1.0, 1.0)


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


# --------------------------------------------------------------- reassembly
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


# ------------------------------------------------------------------- sending
class RawCommandSender:
    """Send ``uavcan.equipment.esc.RawCommand`` broadcasts for the four thrusters.

    Parameters
    ----------
    bus : can.BusABC
        An open bus (see :func:`open_bus`).
    node_id : int
        Source node id, 1..127.
    esc_indices : sequence of int
        ESC index of each thruster (default 0, 1, 2, 3).
    priority : int
        Transfer priority 0..31.
    send_timeout_s : float
        Timeout passed to ``bus.send``.

    Raises
    ------
    LinkConfigError
        On an invalid node id, priority or ESC index list.
    """

    def __init__(
        self,
        bus: can.BusABC,
        node_id: int,
        esc_indices: Sequence[int] = tuple(range(THRUSTER_COUNT)),
        priority: int = DEFAULT_PRIORITY,
        send_timeout_s: float = 0.05,
    ) -> None:
        if not 1 <= int(node_id) <= 127:
            raise LinkConfigError(f"DroneCAN node_id must be in 1..127, got {node_id}")
        if not 0 <= int(priority) <= 31:
            raise LinkConfigError(f"DroneCAN priority must be in 0..31, got {priority}")
        try:
            check_esc_indices(esc_indices, THRUSTER_COUNT)
        except ValueError as error:
            raise LinkConfigError(f"RawCommandSender: {error}") from error
        self.bus = bus
        self.node_id = int(node_id)
        self.esc_indices = tuple(int(i) for i in esc_indices)
        self.priority = int(priority)
        self.send_timeout_s = send_timeout_s
        self._array_length = max(self.esc_indices) + 1
        self._next_transfer_id = 0
        self.transfers_sent = 0

    @classmethod
    def from_config(cls, bus: can.BusABC, config: CanBusConfig) -> RawCommandSender:
        """A sender with the node id, ESC indices and priority of ``config``."""
        return cls(bus, config.node_id, config.esc_indices, config.priority)

    @property
    def next_transfer_id(self) -> int:
        """Transfer id (0..31) the next RawCommand will carry."""
        return self._next_transfer_id

    def raw_values(self, commands: Sequence[float] | np.ndarray) -> list[int]:
        """The RawCommand ``cmd`` array for per-thruster normalized ``commands``."""
        values = np.asarray(commands, dtype=float).reshape(-1)
        if values.shape != (len(self.esc_indices),):
            raise ValueError(f"expected {len(self.esc_indices)} thruster commands, got {values.shape[0]}")
        encoded = encode_raw_command(values)
        cmd = [0] * self._array_length
        for thruster, esc in enumerate(self.esc_indices):
            cmd[esc] = encoded[thruster]
        return cmd

    def send(self, commands: Sequence[float] | np.ndarray) -> list[int]:
        """Send one RawCommand for per-thruster normalized commands (|c| > 1 saturates).

        Returns
        -------
        list of int
            The int14 ``cmd`` array sent (index = ESC index).

        Raises
        ------
        ValueError
            Wrong number of commands or a non-finite command (nothing is sent).
        BusError
            If the bus refuses the frame.
        """
        return self._send_cmd(self.raw_values(commands))

    def send_zero(self) -> list[int]:
        """Send a zero-thrust RawCommand (controller stop, watchdog expiry)."""
        return self._send_cmd([0] * self._array_length)

    def _send_cmd(self, cmd: list[int]) -> list[int]:
        messages = transfer_to_messages(RAW_COMMAND_TYPE(cmd=cmd), self.node_id, self._next_transfer_id, self.priority)
        try:
            for message in messages:
                self.bus.send(message, timeout=self.send_timeout_s)
        except (can.CanError, OSError) as error:
            raise BusError(f"RawCommand send failed on {self.bus.channel_info}: {error}") from error
        self._next_transfer_id = (self._next_transfer_id + 1) % TRANSFER_ID_MODULO
        self.transfers_sent += 1
        return cmd


# ----------------------------------------------------------------- receiving
@dataclass(frozen=True)
class EscCommandSample:
    """The latest decoded RawCommand, as seen by the ESC endpoint.

    Attributes
    ----------
    commands : numpy.ndarray, shape (4,)
        Normalized commands per thruster (in geometry order), in [-1, 1].
    raw : tuple of int
        The whole int14 ``cmd`` array received (index = ESC index).
    received_s : float
        Endpoint clock when the transfer completed [s] (``time.monotonic`` by default).
    bus_timestamp_s : float
        The bus timestamp of the first frame [s].
    source_node_id, transfer_id : int
        Who sent it, and its transfer id.
    """

    commands: np.ndarray
    raw: tuple[int, ...]
    received_s: float
    bus_timestamp_s: float
    source_node_id: int
    transfer_id: int


@dataclass(frozen=True)
class EscStatusModel:
    """Plausible ``esc.Status`` values from a thruster's command (T200-like ESC, scaled).

    ``rpm = sign(c) * rpm_max * sqrt(|F| / F_max)`` (thrust ~ rpm^2),
    ``current = idle + full_current * (|F| / F_max)**1.5`` (power ~ thrust^1.5),
    ``voltage = battery - internal_resistance * current``.
    """

    rpm_max: float = 3500.0
    idle_current_A: float = 0.1
    full_current_A: float = 12.0
    battery_voltage_V: float = 16.0
    internal_resistance_ohm: float = 0.02
    temperature_K: float = 300.0


class EscEndpoint:
    """The ESC side of the thruster bus: decode RawCommand, optionally answer with Status.

    Parameters
    ----------
    bus : can.BusABC
        An open bus.
    node_id : int
        This node's id (used as the source of Status messages), 1..127.
    esc_indices : sequence of int
        ESC index of each thruster, in geometry order.
    accept_from : int or None
        Only accept RawCommand from this source node id (None: any).
    geometry : ThrusterGeometry
        For the Status model (thrust from command).
    status_model : EscStatusModel
        Parameters of the Status values.
    clock : callable
        Time source [s] for ``received_s`` (e.g. the HIL runtime's clock).

    Notes
    -----
    Nothing received ever raises out of :meth:`poll`: malformed frames, other data
    types and bad transfers are counted in :attr:`counters` and skipped.
    """

    def __init__(
        self,
        bus: can.BusABC,
        node_id: int,
        esc_indices: Sequence[int] = tuple(range(THRUSTER_COUNT)),
        accept_from: int | None = None,
        geometry: ThrusterGeometry = DEFAULT_GEOMETRY,
        status_model: EscStatusModel = EscStatusModel(),
        priority: int = DEFAULT_PRIORITY,
        clock: Callable[[], float] = time.monotonic,
    ) -> None:
        if not 1 <= int(node_id) <= 127:
            raise LinkConfigError(f"DroneCAN node_id must be in 1..127, got {node_id}")
        try:
            check_esc_indices(esc_indices, THRUSTER_COUNT)
        except ValueError as error:
            raise LinkConfigError(f"EscEndpoint: {error}") from error
        self.bus = bus
        self.node_id = int(node_id)
        self.esc_indices = tuple(int(i) for i in esc_indices)
        self.accept_from = accept_from
        self.geometry = geometry
        self.status_model = status_model
        self.priority = int(priority)
        self._clock = clock
        self.counters = ReceiveCounters()
        self._reassembler = TransferReassembler({RAW_COMMAND_DTID}, self.counters, clock=clock)
        self.latest: EscCommandSample | None = None
        self._status_transfer_id = 0

    @classmethod
    def from_config(cls, bus: can.BusABC, config: CanBusConfig, **kwargs: Any) -> EscEndpoint:
        """An endpoint with the node id and ESC indices of ``config``."""
        return cls(bus, config.node_id, config.esc_indices, priority=config.priority, **kwargs)

    def handle_message(self, message: can.Message) -> EscCommandSample | None:
        """Process one received frame; return the new sample if it completed a RawCommand."""
        transfer = self._reassembler.push(message)
        if transfer is None:
            return None
        if self.accept_from is not None and transfer.source_node_id != self.accept_from:
            self.counters.wrong_type += 1
            return None
        try:
            raw = tuple(int(v) for v in transfer.payload.cmd)
        except (AttributeError, TypeError, ValueError):
            self.counters.bad_transfers += 1
            return None
        if len(raw) <= max(self.esc_indices):
            self.counters.short_commands += 1
        decoded = decode_raw_command(raw)
        commands = np.array([decoded[i] if i < len(raw) else 0.0 for i in self.esc_indices])
        sample = EscCommandSample(
            commands=commands,
            raw=raw,
            received_s=self._clock(),
            bus_timestamp_s=float(message.timestamp),
            source_node_id=transfer.source_node_id,
            transfer_id=transfer.transfer_id,
        )
        self.latest = sample
        return sample

    def poll(self, timeout_s: float = 0.0, max_frames: int = 10_000) -> int:
        """Read the frames waiting on the bus (waiting up to ``timeout_s`` for the first).

        Returns
        -------
        int
            Number of RawCommands decoded in this call.
        """
        decoded = 0
        wait = timeout_s
        for _ in range(max_frames):
            try:
                message = self.bus.recv(timeout=wait)
            except (can.CanError, OSError) as error:
                raise BusError(f"CAN receive failed on {self.bus.channel_info}: {error}") from error
            if message is None:
                break
            wait = 0.0
            if self.handle_message(message) is not None:
                decoded += 1
        return decoded

    def wait_for_command(self, timeout_s: float) -> EscCommandSample | None:
        """Block until a new RawCommand arrives or ``timeout_s`` passes; return it or None."""
        deadline = time.monotonic() + timeout_s
        while True:
            remaining = deadline - time.monotonic()
            if remaining < 0:
                return None
            try:
                message = self.bus.recv(timeout=max(remaining, 0.0))
            except (can.CanError, OSError) as error:
                raise BusError(f"CAN receive failed on {self.bus.channel_info}: {error}") from error
            if message is None:
                return None
            sample = self.handle_message(message)
            if sample is not None:
                return sample

    def commands(self) -> np.ndarray:
        """Latest normalized commands per thruster, zeros before the first RawCommand."""
        return self.latest.commands.copy() if self.latest is not None else np.zeros(len(self.esc_indices))

    def status_values(self, commands: np.ndarray | None = None) -> list[dict[str, float | int]]:
        """The Status fields, per thruster, for ``commands`` (default: the latest)."""
        commands = self.commands() if commands is None else np.clip(np.asarray(commands, dtype=float), -1.0, 1.0)
        thrusts = self.geometry.thrust(commands)
        model = self.status_model
        values = []
        for thruster, esc in enumerate(self.esc_indices):
            thrust = float(thrusts[thruster])
            limit = self.geometry.max_forward_N if thrust >= 0 else self.geometry.max_reverse_N
            load = min(abs(thrust) / limit, 1.0)
            current = model.idle_current_A + model.full_current_A * load**1.5
            values.append(
                {
                    "error_count": 0,
                    "voltage": model.battery_voltage_V - model.internal_resistance_ohm * current,
                    "current": current,
                    "temperature": model.temperature_K,
                    "rpm": int(round(math.copysign(model.rpm_max * math.sqrt(load), thrust))),
                    "power_rating_pct": int(round(100 * abs(float(commands[thruster])))),
                    "esc_index": esc,
                }
            )
        return values

    def send_status(self, commands: np.ndarray | None = None) -> int:
        """Broadcast one ``esc.Status`` per ESC; return the number of transfers sent.

        Raises
        ------
        BusError
            If the bus refuses a frame.
        """
        sent = 0
        for fields in self.status_values(commands):
            messages = transfer_to_messages(
                ESC_STATUS_TYPE(**fields), self.node_id, self._status_transfer_id, self.priority
            )
            try:
                for message in messages:
                    self.bus.send(message, timeout=0.05)
            except (can.CanError, OSError) as error:
                raise BusError(f"esc.Status send failed on {self.bus.channel_info}: {error}") from error
            self._status_transfer_id = (self._status_transfer_id + 1) % TRANSFER_ID_MODULO
            sent += 1
        return sent


@dataclass
class EscStatusMonitor:
    """Controller-side reader of ``esc.Status`` (decoded per ESC index)."""

    counters: ReceiveCounters = field(default_factory=ReceiveCounters)
    latest: dict[int, dict[str, float | int]] = field(default_factory=dict)

    def __post_init__(self) -> None:
        self._reassembler = TransferReassembler({ESC_STATUS_DTID}, self.counters)

    def handle_message(self, message: can.Message) -> dict[str, float | int] | None:
        """Process one frame; return the Status fields if it completed one."""
        transfer = self._reassembler.push(message)
        if transfer is None:
            return None
        payload = transfer.payload
        fields = {
            "error_count": int(payload.error_count),
            "voltage": float(payload.voltage),
            "current": float(payload.current),
            "temperature": float(payload.temperature),
            "rpm": int(payload.rpm),
            "power_rating_pct": int(payload.power_rating_pct),
            "esc_index": int(payload.esc_index),
            "source_node_id": int(transfer.source_node_id),
        }
        self.latest[fields["esc_index"]] = fields
        return fields
