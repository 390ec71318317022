"""The controller as DroneCAN nodes: one node per vehicle, a bus monitor, optionally an allocation server.

What a real bus expects of the commanding node (:mod:`links.dronecan.stack`):
NodeStatus at 1 Hz (uptime; mode INITIALIZATION until the first command,
OPERATIONAL while commanding, OFFLINE in the last one; health WARNING once the
watchdog fired), a GetNodeInfo server (name ``org.dockcosim.controller.<vehicle>``,
the package version, a unique ID derived from the name and node ID), and
``uavcan.equipment.safety.ArmingStatus`` (FULLY_ARMED at :data:`ARMING_STATUS_HZ`
while commanding, DISARMED when stopping).

The nodes start passive (anonymous: they send nothing) so the bus can be
checked before anything is sent (:meth:`ControllerNodes.go_live`): a node-ID
clash between two other nodes, or another node already using one of our IDs,
is a :class:`~links.errors.BusError` then. Live, the first node on each
channel hosts a :class:`~links.dronecan.monitor.BusMonitor` (the HIL watchdog
reads when each ESC last sent NodeStatus) and, with
``actuation.node_id_allocation``, a dynamic node-ID allocation server; without
it, allocation requests are logged and not answered.

This is for a real-time run against a bus (``cosim hil``); simulated runs on
the virtual clock model only the command frames.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from importlib import metadata

from cosim.actuation.buses import VehicleBus
from links.dronecan.allocation import AllocationServer, UnservedAllocationRequests
from links.dronecan.monitor import BusMonitor
from links.dronecan.stack import (
    ALLOCATION_DTID,
    ARMED,
    ARMING_STATUS,
    DISARMED,
    HEALTH_WARNING,
    MODE_OFFLINE,
    MODE_OPERATIONAL,
    NODE_STATUS_DTID,
    DroneCanNode,
    unique_id_for,
)
from links.errors import BusError

ARMING_STATUS_HZ = 2.0
"""ArmingStatus rate while commanding (PX4 publishes it at up to 10 Hz; an ESC needs it well inside its own timeouts)."""
NAME_PREFIX = "org.dockcosim.controller"


def software_version() -> tuple[int, int]:
    """(major, minor) of the installed dock-cosim distribution, for GetNodeInfo."""
    try:
        parts = metadata.version("dock-cosim").split(".")
        return int(parts[0]), int(parts[1])
    except (metadata.PackageNotFoundError, ValueError, IndexError):
        return 0, 0


class ControllerNodes:
    """Every vehicle's controller node on its bus connection (see the module docstring).

    Parameters
    ----------
    layout : list of VehicleBus
        Node ids and channels.
    buses : dict
        Channel -> the connection's sending wrapper (frames the nodes send are logged and counted there).
    node_id_allocation : bool
        Serve dynamic node-ID requests (``actuation.node_id_allocation``).
    log : callable
        Told events (clashes, unanswered allocation requests, allocations).
    """

    def __init__(self, layout: Sequence[VehicleBus], buses: dict, node_id_allocation: bool,
                 log: Callable[[str], None]) -> None:
        self.layout = list(layout)
        self.node_id_allocation = node_id_allocation
        self.log = log
        version = software_version()
        self.nodes: dict[str, DroneCanNode] = {}
        self.by_channel: dict = {}
        for b in self.layout:
            name = f"{NAME_PREFIX}.{b.vehicle}"
            node = DroneCanNode(buses[b.channel], name, None, unique_id_for(name, b.controller_node_id), version,
                                message_types={NODE_STATUS_DTID, ALLOCATION_DTID}, accept_anonymous=True)
            self.nodes[b.vehicle] = node
            self.by_channel.setdefault(b.channel, []).append(node)
        self.monitors: dict = {ch: BusMonitor(nodes[0], on_clash=log) for ch, nodes in self.by_channel.items()}
        self._allocation: list = []
        self._arming_timers: list = []
        self.live = False

    def push(self, channel, message) -> None:
        """Hand a received frame to every node on ``channel``."""
        for node in self.by_channel[channel]:
            node.push(message)

    def spin(self) -> None:
        """Process received frames and due timers of every node (NodeStatus, ArmingStatus, requests)."""
        for node in self.nodes.values():
            node.spin()

    def esc_silent_for(self, b: VehicleBus) -> float | None:
        """Seconds since vehicle ``b``'s ESC node last sent NodeStatus (None: never)."""
        return self.monitors[b.channel].silent_for(b.esc_node_id)

    def check_bus(self) -> None:
        """Raise if the passive listening saw a node-ID clash or another node using one of our IDs.

        Raises
        ------
        BusError
            Naming the node ID and the evidence; nothing has been sent.
        """
        for channel, monitor in self.monitors.items():
            for description in monitor.clashes.clashes.values():
                raise BusError(f"CAN bus {channel}: {description}; give every node its own ID before running")
            for b in self.layout:
                if b.channel == channel and b.controller_node_id in monitor.last_seen:
                    raise BusError(f"CAN bus {channel}: node ID {b.controller_node_id} (actuation.controller_node_id "
                                   f"for {b.vehicle}) is already used by another node on the bus; "
                                   "move actuation.controller_node_id")

    def go_live(self) -> None:
        """Check the bus (:meth:`check_bus`), then take our node IDs and start the services."""
        self.check_bus()
        for b in self.layout:
            self.nodes[b.vehicle].assign(b.controller_node_id)
        for channel, monitor in self.monitors.items():
            if self.node_id_allocation:
                self._allocation.append(AllocationServer(monitor))
            else:
                self._allocation.append(UnservedAllocationRequests(monitor.node, self.log,
                                                                   "actuation.node_id_allocation"))
        self.live = True

    def commanding(self) -> None:
        """The first command goes out: mode OPERATIONAL, ArmingStatus FULLY_ARMED now and periodically."""
        for node in self.nodes.values():
            node.mode = MODE_OPERATIONAL
            self._arm(node, ARMED)
            self._arming_timers.append(node.periodic(1.0 / ARMING_STATUS_HZ, lambda n=node: self._arm(n, ARMED)))

    def stop(self, watchdog_fired: bool) -> None:
        """Stopping: ArmingStatus DISARMED and a last NodeStatus (OFFLINE; health WARNING if the watchdog fired)."""
        for timer in self._arming_timers:
            timer.try_remove()
        self._arming_timers = []
        if not self.live:
            return
        for node in self.nodes.values():
            self._arm(node, DISARMED)
            if watchdog_fired:
                node.health = HEALTH_WARNING
            node.mode = MODE_OFFLINE
            node.broadcast_node_status()

    @staticmethod
    def _arm(node: DroneCanNode, status: int) -> None:
        node.broadcast(ARMING_STATUS(status=status))

    def frames_sent(self) -> int:
        return sum(node.driver.frames_sent for node in self.nodes.values())

    def close(self) -> None:
        for server in self._allocation:
            if isinstance(server, AllocationServer):
                server.close()
        for monitor in self.monitors.values():
            monitor.close()
