"""DroneCAN thruster commands and ESC status: ``esc.RawCommand`` and ``esc.Status``.

The controller side sends ``uavcan.equipment.esc.RawCommand`` with
:class:`RawCommandSender`; the plant side (HIL runtime, or a real vehicle's ESCs)
decodes them with :class:`EscEndpoint` and may answer with
``uavcan.equipment.esc.Status``, which :class:`EscStatusMonitor` reads back.
Both ends work on a plain :class:`can.BusABC` (see :func:`links.dronecan.bus.open_bus`)
with the framing of :mod:`links.dronecan.transfer`.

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
from collections.abc import Callable, Sequence
from dataclasses import dataclass

import can
import dronecan
import numpy as np

from links.dronecan.bus import receive
from links.dronecan.node import (
    DEFAULT_ESC_INDICES,
    DEFAULT_PRIORITY,
    DEFAULT_THRUSTER_COUNT,
    check_node,
)
from links.dronecan.stack import ARMED, ARMING_STATUS, DroneCanNode
from links.dronecan.transfer import (
    TRANSFER_ID_MODULO,
    TRANSFER_ID_TIMEOUT_S,
    ReceiveCounters,
    TransferReassembler,
    transfer_to_messages,
)
from links.errors import BusError

RAW_COMMAND_TYPE = dronecan.uavcan.equipment.esc.RawCommand
ESC_STATUS_TYPE = dronecan.uavcan.equipment.esc.Status
RAW_COMMAND_DTID: int = RAW_COMMAND_TYPE.default_dtid  # 1030
ESC_STATUS_DTID: int = ESC_STATUS_TYPE.default_dtid  # 1034
INT14_MIN = -8192
INT14_MAX = 8191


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


def quantize(commands: Sequence[float] | np.ndarray) -> np.ndarray:
    """What an ESC sees of normalized commands: the int14 round trip (:func:`encode_raw_command`, then decode)."""
    return decode_raw_command(encode_raw_command(commands)).reshape(np.shape(commands))


def _send_frames(bus: can.BusABC, messages: list[can.Message], timeout_s: float, what: str) -> None:
    try:
        for message in messages:
            bus.send(message, timeout=timeout_s)
    except (can.CanError, OSError) as error:
        raise BusError(f"{what} send failed on {bus.channel_info}: {error}") from error


# ------------------------------------------------------------------- sending
class RawCommandSender:
    """Send ``uavcan.equipment.esc.RawCommand`` broadcasts for a vehicle's thrusters.

    Parameters
    ----------
    bus : can.BusABC
        An open bus (see :func:`links.dronecan.bus.open_bus`).
    node_id : int
        Source node id, 1..127.
    esc_indices : sequence of int
        ESC index of each thruster (default 0, 1, 2, 3).
    priority : int
        Transfer priority 0..31.
    send_timeout_s : float
        Timeout passed to ``bus.send``.
    thruster_count : int
        How many thrusters the vehicle has (``esc_indices`` gives one ESC each).

    Raises
    ------
    LinkConfigError
        On an invalid node id, priority or ESC index list.
    """

    def __init__(
        self,
        bus: can.BusABC,
        node_id: int,
        esc_indices: Sequence[int] = DEFAULT_ESC_INDICES,
        priority: int = DEFAULT_PRIORITY,
        send_timeout_s: float = 0.05,
        thruster_count: int = DEFAULT_THRUSTER_COUNT,
    ) -> None:
        self.node_id, self.esc_indices, self.priority = check_node(
            "RawCommandSender", node_id, esc_indices, priority, thruster_count
        )
        self.bus = bus
        self.send_timeout_s = send_timeout_s
        self._array_length = max(self.esc_indices) + 1
        self._next_transfer_id = 0
        self.transfers_sent = 0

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
        _send_frames(self.bus, messages, self.send_timeout_s, "RawCommand")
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
        Normalized commands per thruster (in ``esc_indices`` order), in [-1, 1].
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

    With the load ``L = |c|**thrust_exponent`` (thrust over full thrust in that
    direction): ``rpm = sign(c) * rpm_max * sqrt(L)`` (thrust ~ rpm^2),
    ``current = idle + full_current * L**1.5`` (power ~ thrust^1.5),
    ``voltage = battery - internal_resistance * current``.
    """

    rpm_max: float = 3500.0
    idle_current_A: float = 0.1
    full_current_A: float = 12.0
    battery_voltage_V: float = 16.0
    internal_resistance_ohm: float = 0.02
    temperature_K: float = 300.0
    thrust_exponent: float = 1.0
    """Thrust curve ``F ~ |c|**thrust_exponent`` of the thruster."""

    def status(self, command: float, esc_index: int) -> dict[str, float | int]:
        """The ``esc.Status`` fields of ESC ``esc_index`` driven at ``command`` (clipped to [-1, 1])."""
        command = min(max(float(command), -1.0), 1.0)
        load = abs(command) ** self.thrust_exponent
        current = self.idle_current_A + self.full_current_A * load**1.5
        return {
            "error_count": 0,
            "voltage": self.battery_voltage_V - self.internal_resistance_ohm * current,
            "current": current,
            "temperature": self.temperature_K,
            "rpm": int(round(math.copysign(self.rpm_max * math.sqrt(load), command))),
            "power_rating_pct": int(round(100 * abs(command))),
            "esc_index": esc_index,
        }


class EscEndpoint:
    """The ESC side of the thruster bus: decode RawCommand, optionally answer with Status.

    Parameters
    ----------
    bus : can.BusABC
        An open bus.
    node_id : int
        This node's id (used as the source of Status messages), 1..127.
    esc_indices : sequence of int
        ESC index of each thruster, in the vehicle's thruster order.
    accept_from : int or None
        Only accept RawCommand from this source node id (None: any).
    status_model : EscStatusModel
        Parameters of the Status values.
    priority : int
        Transfer priority 0..31 of the Status frames.
    clock : callable
        Time source [s] for ``received_s`` (e.g. the HIL runtime's clock).
    thruster_count : int
        How many thrusters the vehicle has.

    Raises
    ------
    LinkConfigError
        On an invalid node id, priority or ESC index list.

    Notes
    -----
    Nothing received ever raises out of :meth:`poll`: malformed frames, other data
    types and bad transfers are counted in :attr:`counters` and skipped.
    """

    def __init__(
        self,
        bus: can.BusABC,
        node_id: int,
        esc_indices: Sequence[int] = DEFAULT_ESC_INDICES,
        accept_from: int | None = None,
        status_model: EscStatusModel = EscStatusModel(),
        priority: int = DEFAULT_PRIORITY,
        clock: Callable[[], float] = time.monotonic,
        thruster_count: int = DEFAULT_THRUSTER_COUNT,
    ) -> None:
        self.node_id, self.esc_indices, self.priority = check_node(
            "EscEndpoint", node_id, esc_indices, priority, thruster_count
        )
        self.bus = bus
        self.accept_from = accept_from
        self.status_model = status_model
        self._clock = clock
        self.counters = ReceiveCounters()
        self._reassembler = TransferReassembler({RAW_COMMAND_DTID}, self.counters, clock=clock)
        self.latest: EscCommandSample | None = None
        self._status_transfer_id = 0
        self._last_command: dict[int, tuple[int, float]] = {}  # source node -> (transfer id, when)

    def count_malformed(self) -> None:
        """One more datagram on the bus that was no CAN frame."""
        self.counters.malformed_frames += 1

    def _is_stale(self, transfer) -> bool:
        """A command that repeats or is older than its source's last one (a replay of a recent frame).

        Within the transfer-id timeout, the source's last accepted transfer id
        again, or one more than half the 5-bit window behind it, is old (as
        libuavcan's receivers judge it). (DroneCAN carries
        no authentication: a replay of a command 16 or more transfers old looks
        like a new one; see docs/reliability.md.)
        """
        now = self._clock()
        last = self._last_command.get(transfer.source_node_id)
        if last is not None and now - last[1] < TRANSFER_ID_TIMEOUT_S:
            distance = (transfer.transfer_id - last[0]) % TRANSFER_ID_MODULO
            if distance == 0 or distance > TRANSFER_ID_MODULO // 2:
                return True
        self._last_command[transfer.source_node_id] = (transfer.transfer_id, now)
        return False

    def handle_message(self, message: can.Message) -> EscCommandSample | None:
        """Process one received frame; return the new sample if it completed a RawCommand."""
        transfer = self._reassembler.push(message)
        if transfer is None:
            return None
        if self.accept_from is not None and transfer.source_node_id != self.accept_from:
            self.counters.wrong_type += 1
            return None
        if self._is_stale(transfer):
            self.counters.stale_transfers += 1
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
            message = receive(self.bus, wait, self.bus.channel_info, self.count_malformed)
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
            message = receive(self.bus, max(remaining, 0.0), self.bus.channel_info, self.count_malformed)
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
        return [self.status_model.status(commands[k], esc) for k, esc in enumerate(self.esc_indices)]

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
            _send_frames(self.bus, messages, 0.05, "esc.Status")
            self._status_transfer_id = (self._status_transfer_id + 1) % TRANSFER_ID_MODULO
            sent += 1
        return sent


class EscStatusMonitor:
    """Controller-side reader of ``esc.Status`` (decoded per ESC index), with when each ESC node last sent one.

    Parameters
    ----------
    clock : callable
        Monotonic seconds, for :meth:`silent_for`.
    """

    def __init__(self, clock: Callable[[], float] = time.monotonic) -> None:
        self.counters = ReceiveCounters()
        self.latest: dict[int, dict[str, float | int]] = {}
        self.last_seen: dict[int, float] = {}
        self._clock = clock
        self._reassembler = TransferReassembler({ESC_STATUS_DTID}, self.counters, clock=clock)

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
        if not all(math.isfinite(fields[k]) for k in ("voltage", "current", "temperature")):
            self.counters.non_finite += 1  # (float16 on the wire can say NaN or inf: never a reading)
            return None
        self.latest[fields["esc_index"]] = fields
        self.last_seen[fields["source_node_id"]] = transfer.ts_monotonic
        return fields

    def silent_for(self, node_id: int) -> float | None:
        """Seconds since ESC node ``node_id`` last sent esc.Status (None: never)."""
        seen = self.last_seen.get(node_id)
        return None if seen is None else self._clock() - seen


class ArmingListener:
    """The armed state an ESC honours: the latest ``ArmingStatus`` from its commanding node.

    Disarmed until the first FULLY_ARMED arrives, as ESC firmware that
    requires arming behaves.

    Parameters
    ----------
    node : DroneCanNode
        The ESC's node (it must take ArmingStatus frames).
    accept_from : int or None
        Only this source node's ArmingStatus counts (None: any).
    """

    def __init__(self, node: DroneCanNode, accept_from: int | None) -> None:
        self.accept_from = accept_from
        self.armed = False
        self.updates = 0
        node.add_handler(ARMING_STATUS, self._on_arming_status)

    def _on_arming_status(self, event) -> None:
        if self.accept_from is not None and event.transfer.source_node_id != self.accept_from:
            return
        self.armed = int(event.message.status) == ARMED
        self.updates += 1
