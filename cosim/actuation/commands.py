"""The controller side of the thruster path: tau -> allocation -> frames on the bus.

:class:`DroneCanCommandPath` allocates each vehicle's tau to four normalized
commands (:class:`~controllers.allocation.ThrustAllocator`) and sends them as
one ``uavcan.equipment.esc.RawCommand`` per vehicle
(:class:`~links.dronecan.esc.RawCommandSender`; four int14 values fit one
8-byte CAN frame). :class:`MavlinkCommandPath` sends ArduSub-style
``MANUAL_CONTROL`` instead.

:class:`DroneCanController` and :class:`MavlinkController` own a command path
with its bus connections (or endpoints), read what comes back (``esc.Status``)
and count; the loop's plants (:mod:`cosim.plant.local`, :mod:`cosim.plant.remote`)
send through them. How frames are timed is :mod:`cosim.actuation.buses`' business.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass, field

import can
import numpy as np

from controllers.allocation import ThrustAllocator
from controllers.thrusters import DEFAULT_GEOMETRY, THRUSTER_COUNT
from cosim.actuation.buses import (
    VehicleBus,
    bus_options,
    open_can,
    shutdown_all,
)
from cosim.actuation.nodes import ControllerNodes
from cosim.config.actuation import ActuationConfig
from links.dronecan.bus import waiting_frames
from links.dronecan.esc import EscStatusMonitor, RawCommandSender
from links.mavlink.endpoint import MavlinkEndpoint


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



class DroneCanController:
    """The controller's connections to the DroneCAN bus(es): RawCommand out, esc.Status in, optionally as nodes.

    Parameters
    ----------
    act : ActuationConfig
        The bus and node settings.
    layout : list of VehicleBus
        Per vehicle its channel, node ids and ESC indices (:func:`cosim.actuation.buses.vehicle_buses`).
    frames : VirtualFrames or WallFrames
        How frames are timed (:mod:`cosim.actuation.buses`).
    can_log : python-can Listener, optional
        Every frame sent and received is also written there.
    keep_log : bool
        Keep every command sent (tests, diagnostics).
    node_log : callable, optional
        With it the controller is a set of DroneCAN nodes (:class:`~cosim.actuation.nodes.ControllerNodes`,
        real-time runs against a bus), told the nodes' events; without it only command frames are sent.
    """

    def __init__(self, act: ActuationConfig, layout: Sequence[VehicleBus], frames, can_log: can.Listener | None = None,
                 keep_log: bool = False, node_log: Callable[[str], None] | None = None) -> None:
        self.frames = frames
        self.can_log = can_log
        self._raw: dict = {}  # channel -> the python-can bus
        self.buses: dict = {}  # channel -> the sending wrapper (VirtualClockBus or LoggedBus)
        try:
            for b in layout:  # one connection per distinct channel (a shared bus, or one per vehicle)
                if b.channel not in self.buses:
                    self._raw[b.channel] = open_can(act.bus, b.channel, bus_options(act.bus.interface, frames))
                    self.buses[b.channel] = frames.controller_bus(self._raw[b.channel], act.bus.bitrate, can_log)
        except BaseException:
            shutdown_all(self._raw.values())
            raise
        self.command_path = DroneCanCommandPath({b.vehicle: self.buses[b.channel] for b in layout}, layout,
                                                ThrustAllocator(), act.priority, keep_log=keep_log)
        self._own_nodes = {b.controller_node_id for b in layout}
        self.status_monitor = EscStatusMonitor()
        self.nodes = None if node_log is None else ControllerNodes(layout, self.buses, act.node_id_allocation, node_log)
        self.frames_received = 0
        self.frames_malformed = 0  # datagrams on the bus that were no CAN frame (dropped)
        self._sent_anything = False

    def go_live(self) -> None:
        """Nodes: check the bus after the passive listening, then take the node IDs (see :mod:`cosim.actuation.nodes`)."""
        if self.nodes is not None:
            self.nodes.go_live()
            self._sent_anything = True

    def send(self, t_ns: int, taus: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
        """Read what came back, then allocate and send the step's commands (stamped at ``t_ns`` on the virtual clock)."""
        self.frames.set_now(t_ns)
        self.poll()
        if self.nodes is not None and not self._sent_anything:
            self.go_live()
        if self.nodes is not None and self.command_path.transfers_sent == 0:
            self.nodes.commanding()
        self._sent_anything = True
        return self.command_path.send(taus)

    def send_zero(self, t_ns: int) -> None:
        """A zero-thrust RawCommand for every vehicle (controller stop, watchdog)."""
        self.frames.set_now(t_ns)
        self.command_path.send_zero()
        self._sent_anything = True

    def stop(self, watchdog_fired: bool) -> None:
        """Zero thrust for every vehicle, then (nodes) ArmingStatus DISARMED and a last NodeStatus."""
        self.send_zero(0)
        if self.nodes is not None:
            self.nodes.stop(watchdog_fired)

    def poll(self) -> None:
        """Read what is waiting on the bus (:meth:`drain`) and let the nodes handle it and their timers."""
        self.drain()
        if self.nodes is not None:
            self.nodes.spin()

    def drain(self) -> None:
        """Read every frame waiting on the bus: esc.Status into the monitor, the nodes, and the CAN log.

        Our own frames (``udp_multicast`` loops them back) are skipped once we
        have sent anything; before that a frame from one of our node IDs is
        another node's (which the bus check reports).
        """
        for channel, bus in self._raw.items():
            for message in waiting_frames(bus, bus.channel_info, self._count_malformed):
                if self._sent_anything and message.is_extended_id and message.arbitration_id & 0x7F in self._own_nodes:
                    continue
                self.frames_received += 1
                if self.can_log is not None:
                    message.is_rx = True
                    self.can_log.on_message_received(message)
                self.status_monitor.handle_message(message)
                if self.nodes is not None:
                    self.nodes.push(channel, message)

    def _count_malformed(self) -> None:
        self.frames_malformed += 1

    def metrics(self) -> dict:
        frames = sum(getattr(bus, "frames", getattr(bus, "frames_sent", 0)) for bus in self.buses.values())
        out = {"frames_sent": frames, "frames_received": self.frames_received, "frames_malformed": self.frames_malformed,
               "commands_sent": self.command_path.transfers_sent,
               "esc_status_received": self.status_monitor.counters.transfers}
        bits = sum(getattr(bus, "bits", 0) for bus in self.buses.values())
        if bits:
            out["bus_bits_sent"] = bits
        if self.nodes is not None:
            out["node_frames_sent"] = self.nodes.frames_sent()
        return out

    def close(self) -> None:
        if self.nodes is not None:
            self.nodes.close()
        shutdown_all(self._raw.values())
        self._raw = {}


class MavlinkController:
    """The controller's MANUAL_CONTROL endpoints (one GCS endpoint per vehicle), with a GCS heartbeat.

    Parameters
    ----------
    endpoints : dict
        Vehicle name -> a sending :class:`~links.mavlink.endpoint.MavlinkEndpoint`.
    mapping : TauNormalization
        tau_max of full stick.
    heartbeat_hz : float or None
        GCS HEARTBEAT rate on the run's clock (ArduSub's GCS failsafe watches it); None: none.
    system_ids : dict, optional
        Vehicle name -> the MAVLink system MANUAL_CONTROL targets (default vehicle k: k + 1;
        a real autopilot's is learned from its HEARTBEAT).
    """

    def __init__(self, endpoints: dict[str, MavlinkEndpoint], mapping, heartbeat_hz: float | None = None,
                 system_ids: dict[str, int] | None = None) -> None:
        self.endpoints = endpoints
        system_ids = system_ids if system_ids is not None else {n: k + 1 for k, n in enumerate(endpoints)}
        self.command_path = MavlinkCommandPath(endpoints, mapping, system_ids)
        self._heartbeat_period_ns = None if heartbeat_hz is None else int(round(1e9 / heartbeat_hz))
        self._next_heartbeat_ns = 0

    def send(self, t_ns: int, taus: dict[str, np.ndarray]) -> dict:
        if self._heartbeat_period_ns is not None and t_ns >= self._next_heartbeat_ns:
            self.command_path.heartbeat()
            self._next_heartbeat_ns = t_ns + self._heartbeat_period_ns
        return self.command_path.send(taus)

    def send_zero(self, t_ns: int) -> None:
        """MANUAL_CONTROL neutral for every vehicle."""
        self.command_path.send_zero()

    def metrics(self) -> dict:
        sent = self.command_path.transfers_sent
        return {"frames_sent": sent, "commands_sent": sent}

    def close(self) -> None:
        for endpoint in self.endpoints.values():
            endpoint.close()
