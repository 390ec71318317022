"""The thruster buses of a scenario: layout, opening, and how frames are timed.

Both sides of the thruster path use this module: the controller side
(:mod:`cosim.actuation.commands`) sends frames, the plant side
(:mod:`cosim.actuation.esc`) decodes them.

Frame timing
------------
On the virtual clock (:class:`VirtualFrames`, simulation) a frame's arrival
time is the end of its serialization on the bus: the sender
(:class:`VirtualClockBus`) starts it when the bus is free and not before the
control time, and it occupies :func:`can_frame_bits` bit times (exact bit
stuffing, 3-bit interframe space) at ``bus.bitrate``; all vehicles' frames of
a control step queue one after the other on the shared bus. A decoded command
takes effect at the first thruster FMU step that *starts at or after* its
arrival (the slave is stepped on the thruster grid, right before the thruster
FMU). With 1 Mbit/s and a 1 ms thruster step, the command computed at ``t_k``
acts from ``t_k + 1 ms``; the thrusters then follow it with their lag.

On the wall clock (:class:`WallFrames`, the HIL runtime) the same slaves stamp
arrivals with the wall clock relative to the run start, so the controller's
real computation time acts on the plant.
"""

from __future__ import annotations

import itertools
import time
import uuid
from collections.abc import Callable, Sequence
from dataclasses import dataclass

import can

from cosim.clock import to_ns
from cosim.config.actuation import ActuationConfig
from cosim.errors import ConfigError
from links.dronecan.bus import CanBusConfig, load_can_bus_config, open_bus
from links.dronecan.timing import can_frame_bits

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


class VirtualFrames:
    """Frames on the virtual clock (simulation): stamped with their end of serialization.

    The controller side's buses are :class:`VirtualClockBus` wrappers;
    :meth:`set_now` tells them the control time before a step's frames are
    sent. A decoded frame arrives at its stamp. A MAVLink slave waits for every
    datagram sent to it before it steps (``waits_for_datagrams``), so a run does
    not depend on socket scheduling.
    """

    waits_for_datagrams = True
    #: Extra can.Bus keywords: the virtual interface keeps the sender's timestamps.
    bus_options = {"preserve_timestamps": True}

    def __init__(self) -> None:
        self._buses: list[VirtualClockBus] = []

    def controller_bus(self, bus: can.BusABC, bitrate: int, can_log: can.Listener | None) -> VirtualClockBus:
        wrapped = VirtualClockBus(bus, bitrate, log=None if can_log is None else can_log.on_message_received)
        self._buses.append(wrapped)
        return wrapped

    def set_now(self, t_ns: int) -> None:
        for bus in self._buses:
            bus.now_ns = t_ns

    def arrival_ns(self, stamp: float) -> int:
        """Arrival [ns] of a frame stamped by :class:`VirtualClockBus` (seconds on the virtual clock)."""
        return to_ns(stamp)


class WallFrames:
    """Frames on the wall clock (HIL): a frame arrives when it is stamped, relative to :attr:`epoch_s`.

    Set :attr:`epoch_s` (``time.time()``) when the run's clock starts.
    """

    waits_for_datagrams = False
    bus_options: dict = {}

    def __init__(self) -> None:
        self.epoch_s = time.time()

    def controller_bus(self, bus: can.BusABC, bitrate: int, can_log: can.Listener | None) -> LoggedBus:
        return LoggedBus(bus, can_log)

    def set_now(self, t_ns: int) -> None:
        """Frames are stamped by the bus itself."""

    def arrival_ns(self, stamp: float) -> int:
        return to_ns(stamp - self.epoch_s)


def bus_options(interface: str, frames) -> dict:
    """Extra ``can.Bus`` keywords for a connection this process opens to a bus of ``interface``.

    On python-can's ``virtual`` interface a connection never hears its own
    frames, and on the virtual clock keeps the sender's timestamps.
    """
    if interface != "virtual":
        return {}
    return {**(frames.bus_options if frames is not None else {}), "receive_own_messages": False}


def shutdown_all(buses) -> None:
    """Shut every bus down; one that fails must not keep the others open or mask the original error."""
    for bus in buses:
        try:
            bus.shutdown()
        except Exception:  # noqa: BLE001 - python-can raises interface-specific errors here
            pass
