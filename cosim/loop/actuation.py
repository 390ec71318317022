"""The thruster command path: tau -> allocation -> frames -> ESC endpoint -> ``Thrusters4`` inputs.

Controller side
---------------
:class:`DroneCanCommandPath` allocates each vehicle's tau to four normalized
commands (:class:`~controllers.allocation.ThrustAllocator`) and sends them as
one ``uavcan.equipment.esc.RawCommand`` per vehicle
(:class:`~links.dronecan.esc.RawCommandSender`; four int14 values fit one
8-byte CAN frame). :class:`MavlinkCommandPath` sends ArduSub-style
``MANUAL_CONTROL`` instead.

Plant side
----------
:class:`EscSlave` and :class:`ManualControlSlave` are master slaves (see
:class:`cosim.sim.master.Slave`) whose outputs ``cmd1..cmd4`` are connected to a
vehicle's ``Thrusters4`` inputs. They only learn the commands from the frames
they decode (an :class:`~links.dronecan.esc.EscEndpoint` /
:class:`~links.mavlink.endpoint.MavlinkEndpoint` on the bus): nothing bypasses the
frames, so int14 quantization and frame timing act on the plant.

Timing rule (virtual clock)
---------------------------
A frame's arrival time is the end of its serialization on the bus: the sender
(:class:`VirtualClockBus`) starts it when the bus is free and not before the
control time, and it occupies :func:`~links.dronecan.timing.can_frame_bits` bit times (exact bit
stuffing, 3-bit interframe space) at ``bus.bitrate``; all vehicles' frames of
a control step queue one after the other on the shared bus. A decoded command
takes effect at the first thruster FMU step that *starts at or after* its
arrival (the slave is stepped on the thruster grid, right before the thruster
FMU). With 1 Mbit/s and a 1 ms thruster step, the command computed at ``t_k``
acts from ``t_k + 1 ms``; the thrusters then follow it with their lag.

In the HIL runtime the same slaves stamp arrivals with the wall clock (relative
to the run start), so the controller's real computation time acts on the plant.
"""

from __future__ import annotations

import itertools
import select
import time
import uuid
from collections import deque
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field

import can
import numpy as np

from controllers.allocation import ThrustAllocator
from controllers.thrusters import DEFAULT_GEOMETRY, THRUSTER_COUNT, ThrusterGeometry
from cosim.clock import to_ns
from cosim.errors import ConfigError
from links.errors import BusError
from cosim.sim.fmu import VariableBlock
from cosim.config.actuation import ActuationConfig
from links.dronecan.bus import CanBusConfig, load_can_bus_config, open_bus
from links.dronecan.esc import INT14_MAX, EscEndpoint, RawCommandSender
from links.dronecan.timing import can_frame_bits

COMMAND_OUTPUTS = tuple(f"cmd{i}" for i in range(1, THRUSTER_COUNT + 1))

_virtual_names = itertools.count()


class VirtualClockBus:
    """A sending wrapper around a python-can bus that models serialization on the virtual clock.

    :attr:`now_ns` is set by the plant before the controller's frames of a step
    are sent; each frame gets ``timestamp`` = the end of its transmission [s]
    (the bus must be opened with ``preserve_timestamps=True``, as python-can's
    ``virtual`` interface allows). Frames are serialized back to back.
    """

    def __init__(self, bus: can.BusABC, bitrate: int, log: Callable[[can.Message], None] | None = None) -> None:
        self.bus = bus
        self.bitrate = int(bitrate)
        self.now_ns = 0
        self.free_at_ns = 0
        self.frames = 0
        self.bits = 0
        self._log = log

    @property
    def channel_info(self) -> str:
        return self.bus.channel_info

    def send(self, message: can.Message, timeout: float | None = None) -> None:
        bits = can_frame_bits(message)
        start = max(self.now_ns, self.free_at_ns)
        end = start + (bits * 1_000_000_000 + self.bitrate - 1) // self.bitrate
        self.free_at_ns = end
        message.timestamp = end / 1e9
        self.bus.send(message, timeout=timeout)
        self.frames += 1
        self.bits += bits
        if self._log is not None:
            self._log(message)


class LoggedBus:
    """A python-can bus whose sent and received frames also go to a python-can writer (``.asc``/``.blf``)."""

    def __init__(self, bus: can.BusABC, writer: can.Listener | None) -> None:
        self.bus = bus
        self.writer = writer
        self.frames_sent = 0
        self.frames_received = 0

    @property
    def channel_info(self) -> str:
        return self.bus.channel_info

    def send(self, message: can.Message, timeout: float | None = None) -> None:
        self.bus.send(message, timeout=timeout)
        self.frames_sent += 1
        if self.writer is not None:
            logged = can.Message(
                timestamp=time.time(), arbitration_id=message.arbitration_id, data=bytes(message.data),
                is_extended_id=message.is_extended_id, is_rx=False, channel=0,
            )
            self.writer.on_message_received(logged)

    def recv(self, timeout: float | None = None) -> can.Message | None:
        message = self.bus.recv(timeout=timeout)
        if message is not None:
            self.frames_received += 1
            if self.writer is not None:
                message.is_rx = True
                self.writer.on_message_received(message)
        return message

    def shutdown(self) -> None:
        self.bus.shutdown()


def open_can_writer(path) -> can.Listener:
    """A python-can log writer chosen by suffix (``.asc`` -> ``can.ASCWriter``, ``.blf`` -> ``can.BLFWriter``)."""
    path = str(path)
    if path.endswith(".blf"):
        return can.BLFWriter(path)
    return can.ASCWriter(path)


# -------------------------------------------------------------- bus layout
@dataclass(frozen=True)
class VehicleBus:
    """Where one vehicle's commands go: bus channel, node ids, ESC indices."""

    vehicle: str
    index: int
    channel: str | int | None
    controller_node_id: int
    esc_node_id: int
    esc_indices: tuple[int, ...]


def vehicle_buses(act: ActuationConfig, names: Sequence[str], virtual_prefix: str | None = None) -> list[VehicleBus]:
    """The bus layout of every vehicle (see :mod:`cosim.config.hil`); errors name the field.

    For a ``virtual`` bus without a channel, a unique channel name is generated
    (``virtual_prefix`` if given), so two runs in one process never share a bus.
    """
    unknown = sorted(set(act.vehicles) - set(names))
    if unknown:
        raise ConfigError(f"actuation.vehicles: unknown vehicle(s) {unknown}; vehicles are {list(names)}")
    shared = act.bus.channel
    if shared in (None, "") and act.bus.interface == "virtual":
        shared = virtual_prefix or f"cosim-{uuid.uuid4().hex[:8]}-{next(_virtual_names)}"
    out = []
    for k, name in enumerate(names):
        override = act.vehicles.get(name)
        controller = act.controller_node_id + k
        esc = act.esc_node_id + k
        for what, node in (("controller_node_id", controller), ("esc_node_id", esc)):
            if not 1 <= node <= 127:
                raise ConfigError(f"actuation.{what}: vehicle {name!r} (index {k}) would get node id {node}, outside 1..127")
        indices = tuple(override.esc_indices) if override and override.esc_indices else tuple(act.esc_indices)
        channel = override.channel if override and override.channel not in (None, "") else shared
        out.append(VehicleBus(name, k, channel, controller, esc, indices))
    ids = [b.controller_node_id for b in out] + [b.esc_node_id for b in out]
    if len(set(ids)) != len(ids):
        raise ConfigError(
            f"actuation.esc_node_id: node ids of controllers {[b.controller_node_id for b in out]} and ESC endpoints "
            f"{[b.esc_node_id for b in out]} overlap; move esc_node_id or controller_node_id apart"
        )
    return out


def can_bus_config(section: CanBusConfig, channel, extra: dict | None = None) -> CanBusConfig:
    """``section``'s bus on ``channel``, with ``extra`` can.Bus options (validated again)."""
    data = {**section.model_dump(), "channel": channel, "options": {**section.options, **(extra or {})}}
    return load_can_bus_config(data, source="actuation.bus")


def open_can(section: CanBusConfig, channel, extra: dict | None = None) -> can.BusABC:
    """Open ``section``'s bus on ``channel`` (BusError naming interface and channel)."""
    return open_bus(can_bus_config(section, channel, extra), source="actuation.bus")


# ------------------------------------------------------------ plant slaves
class _CommandSlave:
    """A master slave with outputs ``cmd1..cmd4`` (no inputs); subclasses fill :attr:`_pending`."""

    input_names: list[str] = []

    def __init__(self, name: str, arrival_ns: Callable[[float], int] | None) -> None:
        self.name = name
        self.output_names = list(COMMAND_OUTPUTS)
        self._arrival_ns = arrival_ns
        self._pending: deque[tuple[int, np.ndarray]] = deque()
        self.current = np.zeros(THRUSTER_COUNT)
        self.applied = 0
        self.history: list[tuple[int, np.ndarray]] = []
        self.keep_history = False

    def real_block(self, names: Sequence[str]) -> VariableBlock:
        refs = []
        for n in names:
            if n not in self.output_names:
                raise ConfigError(f"{self.name}: no variable {n!r}; outputs: {', '.join(self.output_names)}")
            refs.append(self.output_names.index(n))
        return VariableBlock(names, refs)

    def read(self, block: VariableBlock) -> np.ndarray:
        block.values[:] = self.current[list(block.value_references)]
        return block.values

    def write(self, block: VariableBlock) -> None:
        raise ConfigError(f"{self.name}: has no inputs")

    def setup(self, start_ns: int) -> None:
        self._poll()

    def _poll(self) -> None:  # pragma: no cover - abstract
        raise NotImplementedError

    def do_step(self, t_ns: int, h_ns: int) -> None:
        """Apply every command that arrived by ``t_ns`` (newest wins): it drives the thrusters over ``[t, t+h]``."""
        self._poll()
        changed = False
        while self._pending and self._pending[0][0] <= t_ns:
            _, commands = self._pending.popleft()
            self.current = commands
            self.applied += 1
            changed = True
        if changed and self.keep_history:
            self.history.append((t_ns, self.current.copy()))

    def terminate(self) -> None:
        pass


class EscSlave(_CommandSlave):
    """The ESCs of one vehicle: an :class:`EscEndpoint` on the bus, outputs = decoded commands (int14 / 8191).

    Parameters
    ----------
    name : str
        Instance name (for errors).
    endpoint : EscEndpoint
        Decodes RawCommand from this vehicle's controller node only.
    arrival_ns : callable or None
        Bus timestamp [s] -> arrival on the plant clock [ns]; None: a command
        arrives when it is read (real-time emulator).
    send_status : bool
        Answer every decoded RawCommand with ``esc.Status`` (one per ESC).
    """

    def __init__(self, name: str, endpoint: EscEndpoint, arrival_ns=None, send_status: bool = False) -> None:
        super().__init__(name, arrival_ns)
        self.endpoint = endpoint
        self.send_status = send_status
        self._seen = None
        self.status_sent = 0
        self.decoded = 0
        self.last_decoded_monotonic: float | None = None
        self.timed_out = False
        self.raw_history: list[tuple[int, tuple[int, ...]]] = []

    def _poll(self) -> None:
        bus = self.endpoint.bus
        while True:
            try:
                message = bus.recv(timeout=0.0)
            except (can.CanError, OSError) as error:
                raise BusError(f"{self.name}: CAN receive failed: {error}") from error
            if message is None:
                return
            sample = self.endpoint.handle_message(message)
            if sample is None:
                continue
            at = self._arrival_ns(message.timestamp) if self._arrival_ns is not None else -1
            self.decoded += 1
            self.last_decoded_monotonic = time.monotonic()
            self._pending.append((at, sample.commands.copy()))
            if self.keep_history:
                self.raw_history.append((at, tuple(sample.raw)))
            if self.send_status:
                self.status_sent += self.endpoint.send_status(sample.commands)


    def expire(self, timeout_s: float) -> bool:
        """ESC command timeout (real time): no RawCommand for ``timeout_s`` -> zero thrust until the next one.

        Returns True when it has just timed out.
        """
        last = self.last_decoded_monotonic
        if last is None:
            return False
        if time.monotonic() - last <= timeout_s:
            self.timed_out = False
            return False
        if self.timed_out:
            return False
        self.timed_out = True
        self._pending.clear()
        self.current = np.zeros(THRUSTER_COUNT)
        return True


class ManualControlSlave(_CommandSlave):
    """An ArduSub-like vehicle: decodes MANUAL_CONTROL to tau, allocates it, outputs thruster commands.

    Parameters
    ----------
    endpoint : MavlinkEndpoint
        Listening (``udpin``) endpoint of this vehicle.
    mapping : TauNormalization
        tau_max of full stick.
    system_id : int
        Only MANUAL_CONTROL with this target system is obeyed.
    expected : callable
        Number of MANUAL_CONTROL sent so far to this vehicle (in simulation the
        slave waits, up to 1 s, for every datagram sent before it steps, so a
        run does not depend on socket scheduling). None in real time.
    """

    def __init__(self, name: str, endpoint, mapping, system_id: int, allocator: ThrustAllocator,
                 expected: Callable[[], int] | None = None, now_ns: Callable[[], int] | None = None) -> None:
        super().__init__(name, None)
        self.endpoint = endpoint
        self.mapping = mapping
        self.system_id = system_id
        self.allocator = allocator
        self._expected = expected
        self._now_ns = now_ns
        self.received = 0
        self.decoded_taus: list[np.ndarray] = []

    def _readable(self) -> bool:
        """Whether a datagram is waiting (a zero-timeout select on the endpoint's socket)."""
        connection = getattr(self.endpoint, "_connection", None)
        fd = getattr(connection, "fd", None)
        if fd is None:
            return True
        return bool(select.select([fd], [], [], 0)[0])

    def _poll(self) -> None:
        deadline = time.monotonic() + 1.0
        while True:
            need_more = self._expected is not None and self.received < self._expected()
            if not need_more and not self._readable():
                return
            # wait for a command we know is on its way; otherwise read what is there
            timeout = max(0.001, deadline - time.monotonic()) if need_more else 0.0
            sample = self.endpoint.recv_manual_control(timeout_s=timeout, target_system=self.system_id)
            if sample is None:
                if need_more:
                    raise BusError(f"{self.name}: MANUAL_CONTROL sent to system {self.system_id} never arrived on "
                                   f"{self.endpoint.connection_string!r}")
                return
            self.received += 1
            tau = self.mapping.denormalize(sample.axes)
            self.decoded_taus.append(tau)
            at = self._now_ns() if self._now_ns is not None else -1
            self._pending.append((at, self.allocator.allocate(tau)))


# ---------------------------------------------------------- controller side
@dataclass
class CommandLog:
    """What a command path sent: per vehicle, the allocator's commands and the raw values on the wire."""

    commanded: dict[str, list[np.ndarray]] = field(default_factory=dict)
    raw: dict[str, list[list[int]]] = field(default_factory=dict)
    zero_commands: int = 0


class DroneCanCommandPath:
    """Controller side of the DroneCAN path: tau -> allocation -> one RawCommand per vehicle.

    Parameters
    ----------
    buses : dict
        Vehicle name -> an object with ``send(message, timeout)`` (a bus or a wrapper).
    layout : list of VehicleBus
        Node ids and ESC indices per vehicle.
    allocator : ThrustAllocator
        The allocation (default geometry).
    priority : int
        Transfer priority.
    """

    def __init__(self, buses: dict, layout: Sequence[VehicleBus], allocator: ThrustAllocator | None = None,
                 priority: int = 16, keep_log: bool = False) -> None:
        self.allocator = allocator or ThrustAllocator(DEFAULT_GEOMETRY)
        self.layout = {b.vehicle: b for b in layout}
        self.senders = {
            b.vehicle: RawCommandSender(buses[b.vehicle], b.controller_node_id, b.esc_indices, priority) for b in layout
        }
        self.keep_log = keep_log
        self.log = CommandLog()
        self.last_commands: dict[str, np.ndarray] = {n: np.zeros(THRUSTER_COUNT) for n in self.senders}
        self.transfers_sent = 0

    def send(self, taus: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
        """Allocate and send; return the allocator's (unquantized) commands per vehicle."""
        out = {}
        for name, sender in self.senders.items():
            commands = self.allocator.allocate(np.asarray(taus[name], dtype=float))
            raw = sender.send(commands)
            self.transfers_sent += 1
            self.last_commands[name] = commands
            out[name] = commands
            if self.keep_log:
                self.log.commanded.setdefault(name, []).append(commands)
                self.log.raw.setdefault(name, []).append(raw)
        return out

    def send_zero(self) -> None:
        """A zero-thrust RawCommand for every vehicle (controller stop, watchdog)."""
        for sender in self.senders.values():
            sender.send_zero()
            self.transfers_sent += 1
        self.log.zero_commands += 1


class MavlinkCommandPath:
    """Controller side of the ArduSub path: one GCS endpoint per vehicle sending MANUAL_CONTROL."""

    def __init__(self, endpoints: dict, mapping, system_ids: dict[str, int]) -> None:
        self.endpoints = endpoints
        self.mapping = mapping
        self.system_ids = system_ids
        self.sent: dict[str, int] = {n: 0 for n in endpoints}
        self.transfers_sent = 0
        self.last_fields: dict = {}

    def send(self, taus: dict[str, np.ndarray]) -> dict:
        for name, endpoint in self.endpoints.items():
            self.last_fields[name] = endpoint.send_manual_control(self.mapping.normalize(taus[name]), self.system_ids[name])
            self.sent[name] += 1
            self.transfers_sent += 1
        return self.last_fields

    def send_zero(self) -> None:
        for name, endpoint in self.endpoints.items():
            endpoint.send_neutral(self.system_ids[name])
            self.sent[name] += 1
            self.transfers_sent += 1

    def heartbeat(self) -> None:
        for endpoint in self.endpoints.values():
            endpoint.send_gcs_heartbeat()


def thruster_parameters(geometry: ThrusterGeometry = DEFAULT_GEOMETRY, time_constant_s: float | None = None) -> dict[str, float]:
    """Thrusters4 FMU parameters from a geometry (the FMU's defaults for :data:`DEFAULT_GEOMETRY`)."""
    params = {}
    for k in range(THRUSTER_COUNT):
        params[f"x{k + 1}"] = geometry.x[k]
        params[f"y{k + 1}"] = geometry.y[k]
        params[f"angle{k + 1}"] = geometry.angle_deg[k]
    params["max_forward"] = geometry.max_forward_N
    params["max_reverse"] = geometry.max_reverse_N
    params["exponent"] = geometry.exponent
    params["time_constant"] = geometry.time_constant_s if time_constant_s is None else time_constant_s
    return params


def quantize(commands) -> np.ndarray:
    """What an ESC sees of normalized commands: ``clip(round(c * 8191), -8192, 8191) / 8191``, clamped to [-1, 1]."""
    raw = np.clip(np.rint(np.asarray(commands, dtype=float) * INT14_MAX), -8192, INT14_MAX)
    return np.clip(raw / INT14_MAX, -1.0, 1.0)


def wall_arrival(epoch_s: float) -> Callable[[float], int]:
    """Arrival on the run clock [ns] of a frame stamped with the wall clock (time.time()) — HIL runtime."""
    return lambda stamp: to_ns(stamp - epoch_s)


def virtual_arrival(stamp: float) -> int:
    """Arrival [ns] of a frame stamped by :class:`VirtualClockBus` (seconds on the virtual clock)."""
    return to_ns(stamp)
