"""pydronecan's node services on our bus connections, with its two known bugs worked around here and only here.

A :class:`DroneCanNode` is a ``dronecan.node.Node`` (the library's NodeStatus
publisher at 1 Hz with uptime, health and mode; its GetNodeInfo server; its
handlers, requests and scheduler, on which ``dronecan.app.node_monitor`` and
``dronecan.app.dynamic_node_id`` run) over one of our python-can connections.

The two bugs of pydronecan 1.0.x, and what replaces each:

1. **Its python-can driver** (``dronecan.driver.python_can.PythonCAN``, what
   ``dronecan.make_node(..., bustype=...)`` builds) passes receive timeouts to
   python-can in milliseconds where python-can takes seconds, and calls
   ``flush_tx_buffer()`` after every frame, which ``udp_multicast`` and
   ``virtual`` do not implement (python-can raises ``NotImplementedError``).
   :class:`NodeDriver` replaces it: a frame out goes straight to the
   connection's ``send(message, timeout)`` (seconds, nothing flushed); frames
   in are handed to it by the connection's one reader (:meth:`NodeDriver.push`),
   so no receive timeout ever reaches python-can through dronecan. One reader
   per connection is what the rest of the project needs anyway: several local
   nodes share a connection, ``udp_multicast`` loops our own frames back, and
   the CAN log must see every frame once.
2. **``TransferManager.remove_inactive_transfers``** deletes from the dict it
   iterates over (``RuntimeError: dictionary changed size during iteration``),
   and ``Node`` never calls it, so partial transfers pile up; ``Node`` also lets
   a transfer that does not decode (CRC mismatch, unknown type) raise out of
   ``spin()``. :class:`ReassemblingTransferManager` takes the manager's place
   in every node: dronecan's ``receive_frame`` / ``remove_inactive_transfers``
   interface over the project's one reassembly
   (:class:`~links.dronecan.transfer.TransferReassembler`: toggle checks,
   expiry that never mutates while iterating, nothing received raises).

:class:`DroneCanNode` polls everything from :meth:`DroneCanNode.spin`, which
never blocks: the owner calls it from its own loop (a control step, an
emulator step, the monitor's refresh).
"""

from __future__ import annotations

import hashlib
import logging
import time
from collections import deque
from collections.abc import Callable, Iterable
from typing import Any

import can
import dronecan
from dronecan.driver.common import AbstractDriver, CANFrame
from dronecan.node import Node
from dronecan.transport import Frame

from links.dronecan.transfer import (
    ArrivalClock,
    ReceiveCounters,
    TransferReassembler,
    is_data_frame,
    transfer_to_messages,
)
from links.errors import BusError, LinkConfigError

NODE_STATUS = dronecan.uavcan.protocol.NodeStatus
GET_NODE_INFO = dronecan.uavcan.protocol.GetNodeInfo
ALLOCATION = dronecan.uavcan.protocol.dynamic_node_id.Allocation
ARMING_STATUS = dronecan.uavcan.equipment.safety.ArmingStatus

NODE_STATUS_DTID: int = NODE_STATUS.default_dtid  # 341
ALLOCATION_DTID: int = ALLOCATION.default_dtid  # 1
ARMING_STATUS_DTID: int = ARMING_STATUS.default_dtid  # 1100

HEALTH_NAMES = {0: "OK", 1: "WARNING", 2: "ERROR", 3: "CRITICAL"}
MODE_NAMES = {0: "OPERATIONAL", 1: "INITIALIZATION", 2: "MAINTENANCE", 3: "SOFTWARE_UPDATE", 7: "OFFLINE"}
HEALTH_OK, HEALTH_WARNING = 0, 1
MODE_OPERATIONAL, MODE_INITIALIZATION, MODE_OFFLINE = 0, 1, 7
ARMED, DISARMED = 255, 0
"""``uavcan.equipment.safety.ArmingStatus`` values STATUS_FULLY_ARMED and STATUS_DISARMED."""

NODE_STATUS_PERIOD_S = NODE_STATUS().MAX_BROADCASTING_PERIOD_MS / 1000
"""NodeStatus period: DroneCAN's longest allowed, 1 s."""
NODE_NAME_MAX = 80
"""Length limit of ``GetNodeInfo.Response.name``."""

logger = logging.getLogger(__name__)


def unique_id_for(*parts: object) -> bytes:
    """A 16-byte unique ID derived from ``parts`` (reproducible: the same parts give the same ID).

    A real node reads its ID from its microcontroller; an emulated one needs an
    ID that stays the same from run to run, so allocation tables and node lists
    recognise it.
    """
    return hashlib.sha256(":".join(str(p) for p in parts).encode()).digest()[:16]


def node_info(name: str, software_version: tuple[int, int], unique_id: bytes) -> Any:
    """A ``uavcan.protocol.GetNodeInfo.Response`` naming this node (what its GetNodeInfo server answers).

    Raises
    ------
    LinkConfigError
        If the name is empty or longer than 80 characters, or the unique ID is not 16 bytes.
    """
    if not name or len(name) > NODE_NAME_MAX:
        raise LinkConfigError(f"DroneCAN node name must have 1..{NODE_NAME_MAX} characters, got {name!r}")
    if len(unique_id) != 16:
        raise LinkConfigError(f"DroneCAN unique ID must be 16 bytes, got {len(unique_id)}")
    info = GET_NODE_INFO.Response()
    info.name = name
    info.software_version.major, info.software_version.minor = (int(v) for v in software_version)
    info.hardware_version.unique_id.from_bytes(bytes(unique_id))
    return info


class NodeDriver(AbstractDriver):
    """dronecan's driver interface over one of our connections (replaces its python-can driver; module docstring).

    Parameters
    ----------
    bus : object with ``send(message, timeout)``
        A python-can bus or one of the project's sending wrappers (it logs and counts).
    own_node_id : callable
        The node's current id (0 while anonymous), so frames it sent that come
        back (``udp_multicast`` loopback) are not fed to it again.
    send_timeout_s : float
        Passed to ``bus.send``, in seconds as python-can takes it.
    clock : callable
        Monotonic seconds, stamped on received frames (dronecan's ``ts_monotonic``).
    """

    def __init__(self, bus, own_node_id: Callable[[], int], send_timeout_s: float = 0.05,
                 clock: Callable[[], float] = time.monotonic) -> None:
        super().__init__()
        self.bus = bus
        self._own_node_id = own_node_id
        self.send_timeout_s = send_timeout_s
        self._arrival = ArrivalClock(clock)
        self._received: deque[CANFrame] = deque()
        self.frames_sent = 0

    def push(self, message: can.Message) -> None:
        """Hand over one frame the connection's reader received (not our own, not a non-DroneCAN frame)."""
        if not is_data_frame(message):
            return
        own = self._own_node_id()
        if own and message.arbitration_id & 0x7F == own:
            return  # our own broadcast, request or response, looped back
        self._received.append(CANFrame(message.arbitration_id, bytearray(message.data), True,
                                       ts_monotonic=self._arrival(message),
                                       ts_real=message.timestamp or time.time()))

    def receive(self, timeout: float | None = None) -> CANFrame | None:
        """The next pushed frame, or None at once (never blocks, whatever ``timeout`` says)."""
        if not self._received:
            return None
        frame = self._received.popleft()
        self._rx_hook(frame)
        return frame

    def send_frame(self, frame: CANFrame) -> None:
        """Send one frame now (``bus.send`` with a timeout in seconds; no ``flush_tx_buffer``).

        Raises
        ------
        BusError
            If the bus refuses the frame.
        """
        if frame.canfd:
            raise BusError("DroneCAN node: CAN FD frames are not supported on this bus")
        message = can.Message(arbitration_id=frame.id, data=bytes(frame.data), is_extended_id=frame.extended)
        try:
            self.bus.send(message, timeout=self.send_timeout_s)
        except (can.CanError, OSError) as error:
            raise BusError(f"DroneCAN node send failed on {getattr(self.bus, 'channel_info', self.bus)}: {error}") from error
        self.frames_sent += 1
        self._tx_hook(frame)

    def close(self) -> None:
        """Nothing to do: the connection belongs to whoever opened it."""


class ReassemblingTransferManager:
    """dronecan's ``TransferManager`` interface over our reassembly (replaces the buggy one; module docstring).

    ``receive_frame`` returns a complete transfer's frames only when they also
    decode, so ``Node`` never raises on what it received; what is dropped is
    counted in :attr:`counters`.
    """

    def __init__(self, reassembler: TransferReassembler) -> None:
        self.reassembler = reassembler

    @property
    def counters(self) -> ReceiveCounters:
        return self.reassembler.counters

    def receive_frame(self, frame: Frame) -> list[Frame] | None:
        self.reassembler.counters.frames += 1
        frames = self.reassembler.collect(frame)
        if frames is None or self.reassembler.decode(frames) is None:
            return None
        return frames

    def remove_inactive_transfers(self, timeout: float = 1.0) -> None:
        self.reassembler.transfer_timeout_s = timeout
        self.reassembler.expire()


class DroneCanNode:
    """One DroneCAN node of ours on a connection: dronecan's ``Node`` over a :class:`NodeDriver`.

    Parameters
    ----------
    bus : object with ``send(message, timeout)``
        The connection (or its sending wrapper) the node transmits on.
    name : str
        GetNodeInfo name, reverse-domain style (``org.dockcosim.controller.v1``).
    node_id : int or None
        1..127; None starts it anonymous (it sends nothing until
        :meth:`assign` gives it an id: a passive listener, or a node waiting for
        a dynamic node ID).
    unique_id : bytes
        16 bytes (default: :func:`unique_id_for` of the name).
    software_version : tuple of int
        (major, minor) in GetNodeInfo.
    message_types : iterable of int or None
        Broadcast data type ids this node listens to (NodeStatus for a monitor,
        ArmingStatus, ...; None: every type); service requests and responses
        are always taken.
    accept_anonymous : bool
        Also take anonymous frames (a dynamic node-ID allocation server needs them).
    clock : callable
        Monotonic seconds stamped on received frames.

    Raises
    ------
    LinkConfigError
        On a node id outside 1..127, an empty or too long name, a unique ID that is not 16 bytes.
    """

    def __init__(self, bus, name: str, node_id: int | None = None, unique_id: bytes | None = None,
                 software_version: tuple[int, int] = (0, 1), message_types: Iterable[int] | None = (),
                 accept_anonymous: bool = False, clock: Callable[[], float] = time.monotonic) -> None:
        if node_id is not None and not 1 <= int(node_id) <= 127:
            raise LinkConfigError(f"DroneCAN node_id must be in 1..127, got {node_id}")
        self.name = name
        self.unique_id = bytes(unique_id) if unique_id is not None else unique_id_for(name)
        info = node_info(name, software_version, self.unique_id)
        self.counters = ReceiveCounters()
        self.driver = NodeDriver(bus, lambda: self.node.node_id or 0, clock=clock)
        self.node = Node(self.driver, node_id=None if node_id is None else int(node_id),
                         node_status_interval=NODE_STATUS_PERIOD_S, node_info=info)
        self.node._transfer_manager = ReassemblingTransferManager(TransferReassembler(
            None if message_types is None else set(message_types), self.counters, clock=clock, accept_services=True, accept_anonymous=accept_anonymous))
        self.node.periodic(1.0, self.node._transfer_manager.remove_inactive_transfers)
        self._anonymous_transfer_id = 0

    # -- identity and state -------------------------------------------------
    @property
    def node_id(self) -> int | None:
        """The node id, None while anonymous."""
        return self.node.node_id or None

    def assign(self, node_id: int) -> None:
        """Give an anonymous node its id (after a bus check, or a dynamic allocation); it then starts sending."""
        try:
            self.node.node_id = int(node_id)
        except (ValueError, dronecan.UAVCANException) as error:
            raise LinkConfigError(f"DroneCAN node {self.name}: cannot take node id {node_id}: {error}") from error

    @property
    def mode(self) -> int:
        return self.node.mode

    @mode.setter
    def mode(self, value: int) -> None:
        self.node.mode = int(value)

    @property
    def health(self) -> int:
        return self.node.health

    @health.setter
    def health(self, value: int) -> None:
        self.node.health = int(value)

    # -- traffic ------------------------------------------------------------
    def push(self, message: can.Message) -> None:
        """Hand over a frame the connection's reader received; :meth:`spin` processes it."""
        self.driver.push(message)

    def spin(self) -> int:
        """Process every pushed frame and every due timer (NodeStatus, requests' timeouts); never blocks.

        Returns
        -------
        int
            Frames processed.
        """
        return self.node.spin(0)

    def add_handler(self, data_type, handler: Callable) -> Any:
        """Call ``handler(event)`` for every transfer of ``data_type`` (dronecan's ``Node.add_handler``)."""
        return self.node.add_handler(data_type, handler)

    def broadcast(self, payload, priority: int | None = None) -> None:
        """Broadcast a message from this node (it must have an id)."""
        self.node.broadcast(payload, priority=priority)

    def broadcast_node_status(self) -> None:
        """Send a NodeStatus now (e.g. the last one, with mode OFFLINE, when stopping)."""
        if self.node_id is not None:
            self.node._send_node_status()

    def broadcast_anonymous(self, payload, priority: int = 30) -> None:
        """Send a single-frame anonymous message (a dynamic node-ID request) while the node has no id.

        The 14-bit discriminator is taken from the unique ID, constant per node
        as the Allocation DSDL allows.
        """
        discriminator = int.from_bytes(hashlib.sha256(self.unique_id).digest()[:2], "big") & 0x3FFF
        for message in transfer_to_messages(payload, 0, self._anonymous_transfer_id, priority, discriminator):
            self.driver.bus.send(message, timeout=self.driver.send_timeout_s)
            self.driver.frames_sent += 1
        self._anonymous_transfer_id = (self._anonymous_transfer_id + 1) % 32

    def defer(self, delay_s: float, callback: Callable[[], None]) -> Any:
        """Run ``callback`` once after ``delay_s`` (the node's scheduler, polled by :meth:`spin`)."""
        return self.node.defer(delay_s, callback)

    def periodic(self, period_s: float, callback: Callable[[], None]) -> Any:
        """Run ``callback`` every ``period_s`` (zero phase drift; polled by :meth:`spin`)."""
        return self.node.periodic(period_s, callback)

    def uptime_s(self) -> int:
        """The uptime this node's NodeStatus reports."""
        return int(time.monotonic() - self.node.start_time_monotonic + 0.5)
