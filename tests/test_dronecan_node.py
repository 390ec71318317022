"""DroneCAN node services: pydronecan's two bugs pinned, our node, the monitor, allocation, arming.

The bus is python-can's ``virtual`` interface here; the independent client on
``udp_multicast`` against ``cosim hil`` is in tests/test_hil_nodes.py.
"""

from __future__ import annotations

import time
import uuid
from collections.abc import Iterator

import can
import dronecan
import numpy as np
import pytest
from dronecan.transport import Frame, Transfer, TransferManager

from cosim.actuation.buses import VehicleBus
from cosim.actuation.esc import EscSlave
from cosim.actuation.nodes import ControllerNodes
from links.dronecan.allocation import UnservedAllocationRequests
from links.dronecan.esc import ArmingListener, EscEndpoint, RawCommandSender
from links.dronecan.monitor import ClashDetector, MessageRates
from links.dronecan.stack import (
    ALLOCATION,
    ALLOCATION_DTID,
    ARMING_STATUS_DTID,
    NODE_STATUS_DTID,
    DroneCanNode,
    NodeDriver,
    ReassemblingTransferManager,
)
from links.dronecan.transfer import (
    ArrivalClock,
    TransferReassembler,
    transfer_to_messages,
)
from links.errors import BusError

GET_NODE_INFO = dronecan.uavcan.protocol.GetNodeInfo


@pytest.fixture
def channel() -> str:
    return f"test_node_{uuid.uuid4().hex}"


@pytest.fixture
def buses(channel: str) -> Iterator[list[can.BusABC]]:
    """Three connections to one virtual bus: ours, another node's, a sniffer."""
    opened = [can.Bus(interface="virtual", channel=channel, receive_own_messages=False) for _ in range(3)]
    yield opened
    for bus in opened:
        bus.shutdown()


def drain(bus: can.BusABC) -> list[can.Message]:
    out = []
    while (message := bus.recv(timeout=0.0)) is not None:
        out.append(message)
    return out


def feed(bus: can.BusABC, *nodes) -> None:
    """What a connection's reader does: every waiting frame to every local node, then let them spin."""
    for message in drain(bus):
        for node in nodes:
            node.push(message)
    for node in nodes:
        node.spin()


def decode(messages: list[can.Message]) -> Transfer:
    """Independent decoder: dronecan's own Frame and Transfer.from_frames."""
    transfer = Transfer()
    transfer.from_frames([Frame(message_id=m.arbitration_id, data=bytes(m.data)) for m in messages])
    return transfer


def by_type(messages: list[can.Message], dtid: int, source: int) -> list[Transfer]:
    single = [m for m in messages if not m.arbitration_id & 0x80 and (m.arbitration_id >> 8) & 0xFFFF == dtid
              and m.arbitration_id & 0x7F == source]
    return [decode([m]) for m in single]


# ------------------------------------------------------------ the two bugs
@pytest.mark.filterwarnings("ignore:The 'bustype' argument is deprecated")
def test_dronecan_python_can_driver_bug_and_our_driver(channel: str, buses) -> None:
    """pydronecan's driver passes ms as s and flushes a buffer virtual/udp_multicast lack; ours does neither."""
    from dronecan.driver.python_can import PythonCAN

    theirs = PythonCAN(channel, bustype="virtual", bitrate=1_000_000)
    seen_timeouts = []
    real_recv = theirs._bus.recv
    theirs._bus.recv = lambda timeout=None: seen_timeouts.append(timeout) or real_recv(timeout=0)  # spy on a real bus
    try:
        theirs.receive(0.05)
        assert seen_timeouts == [50.0]  # 0.05 s asked for, 50 s given to python-can
        theirs.send(0x1000, b"\x00\xc0", extended=True)
        with pytest.raises(NotImplementedError):  # its writer thread called flush_tx_buffer()
            for _ in range(1000):  # the writer thread reports through a queue; bounded polling
                theirs.receive(0)
                time.sleep(0.005)
    finally:
        theirs.close()
    # Ours sends synchronously, never flushes, and never hands a timeout to python-can.
    _, other, sniffer = buses
    drain(sniffer)  # their frame did go out before the flush failed
    ours = NodeDriver(other, own_node_id=lambda: 10)
    ours.send(0x1000, b"\x00\xc0", extended=True)
    assert [bytes(m.data) for m in drain(sniffer)] == [b"\x00\xc0"]
    assert ours.receive(3600.0) is None  # nothing pushed: returns at once
    ours.push(can.Message(arbitration_id=0x1000 | 42, data=b"\x01\xc0", is_extended_id=True))
    ours.push(can.Message(arbitration_id=0x1000 | 10, data=b"\x01\xc0", is_extended_id=True))  # our own, looped back
    assert ours.receive(0).id == 0x1000 | 42 and ours.receive(0) is None


def test_dronecan_transfer_manager_cleanup_bug_and_ours() -> None:
    """Stock remove_inactive_transfers raises (dict mutated while iterated); ours expires on an injected clock."""
    long_status = transfer_to_messages(dronecan.uavcan.equipment.esc.Status(esc_index=1, rpm=100), 20, 0)
    first = Frame(message_id=long_status[0].arbitration_id, data=bytes(long_status[0].data))
    stock = TransferManager()
    stock.receive_frame(first)
    with pytest.raises(RuntimeError, match="changed size during iteration"):
        stock.remove_inactive_transfers(timeout=-1.0)  # every partial transfer is stale at once
    now = [0.0]
    ours = ReassemblingTransferManager(TransferReassembler(None, clock=lambda: now[0]))
    ours.receive_frame(first)
    assert ours.reassembler.transfers_in_progress == 1
    now[0] = 2.0
    ours.remove_inactive_transfers(timeout=1.0)
    assert ours.reassembler.transfers_in_progress == 0 and ours.counters.expired_transfers == 1


def test_a_transfer_that_does_not_decode_never_raises_out_of_spin(buses) -> None:
    ours, other, _ = buses
    node = DroneCanNode(ours, "org.test.node", 10, message_types=None)
    frames = transfer_to_messages(dronecan.uavcan.equipment.esc.Status(esc_index=1, rpm=100), 20, 3)
    bad = bytearray(frames[1].data)
    bad[0] ^= 0xFF  # payload corrupted: CRC mismatch
    frames[1] = can.Message(arbitration_id=frames[1].arbitration_id, data=bytes(bad), is_extended_id=True)
    for message in frames:
        node.push(message)
    node.spin()  # dronecan's Node with its own manager raises TransferError here
    assert node.counters.bad_transfers == 1


# ------------------------------------------------------------ our node
def test_get_node_info_answered_to_an_independent_client(buses) -> None:
    ours, client, _ = buses
    node = DroneCanNode(ours, "org.dockcosim.controller.v1", 10, unique_id=bytes(range(16)), software_version=(3, 7))
    request = Transfer(payload=GET_NODE_INFO.Request(), source_node_id=100, dest_node_id=10, transfer_id=5,
                       transfer_priority=30, service_not_message=True, request_not_response=True)
    for frame in request.to_frames():
        client.send(can.Message(arbitration_id=frame.message_id, data=bytes(frame.bytes), is_extended_id=True))
    feed(ours, node)
    response = decode([m for m in drain(client) if m.arbitration_id & 0x80])
    assert response.service_not_message and not response.request_not_response
    assert (response.source_node_id, response.dest_node_id, response.transfer_id) == (10, 100, 5)
    info = response.payload
    assert info.name.decode() == "org.dockcosim.controller.v1"
    assert (info.software_version.major, info.software_version.minor) == (3, 7)
    assert bytes(info.hardware_version.unique_id.to_bytes()) == bytes(range(16))


def controller_nodes(channel: str, buses, allocation: bool = False, log=None) -> ControllerNodes:
    layout = [VehicleBus("v1", 0, channel, 10, 20, (0, 1, 2, 3))]
    return ControllerNodes(layout, {channel: buses[0]}, allocation, log or (lambda text: None))


def test_controller_node_status_follows_the_run(channel: str, buses) -> None:
    ours, _, sniffer = buses
    nodes = controller_nodes(channel, buses)
    feed(ours, *nodes.nodes.values())
    assert drain(sniffer) == []  # passive until it goes live
    nodes.go_live()
    node = nodes.nodes["v1"]
    node.broadcast_node_status()
    (status,) = by_type(drain(sniffer), NODE_STATUS_DTID, 10)
    assert (status.payload.mode, status.payload.health) == (1, 0)  # INITIALIZATION, OK
    nodes.commanding()
    node.broadcast_node_status()
    sent = drain(sniffer)
    assert [t.payload.status for t in by_type(sent, ARMING_STATUS_DTID, 10)] == [255]  # FULLY_ARMED
    assert by_type(sent, NODE_STATUS_DTID, 10)[0].payload.mode == 0  # OPERATIONAL
    nodes.stop(watchdog_fired=True)
    sent = drain(sniffer)
    assert [t.payload.status for t in by_type(sent, ARMING_STATUS_DTID, 10)] == [0]  # DISARMED
    last = by_type(sent, NODE_STATUS_DTID, 10)[-1].payload
    assert (last.mode, last.health) == (7, 1)  # OFFLINE, WARNING
    nodes.close()


def test_bus_check_refuses_our_node_id_in_use_before_sending(channel: str, buses) -> None:
    ours, other, sniffer = buses
    nodes = controller_nodes(channel, buses)
    intruder = DroneCanNode(other, "org.example.intruder", 10)
    intruder.broadcast_node_status()
    feed(ours, *nodes.nodes.values())
    with pytest.raises(BusError, match=r"node ID 10 .*controller_node_id.* already used"):
        nodes.go_live()
    assert [m.arbitration_id & 0x7F for m in drain(sniffer)] == [10]  # only the intruder's NodeStatus
    nodes.close()


def test_allocation_request_with_allocation_off_is_logged_not_answered(channel: str, buses) -> None:
    ours, other, sniffer = buses
    log: list[str] = []
    node = DroneCanNode(ours, "org.dockcosim.controller.v1", 10, message_types={ALLOCATION_DTID}, accept_anonymous=True)
    UnservedAllocationRequests(node, log.append, "actuation.node_id_allocation")
    esc = DroneCanNode(other, "org.dockcosim.esc.v1", None, unique_id=bytes(range(16)))
    request = ALLOCATION(node_id=20, first_part_of_unique_id=True)
    request.unique_id.from_bytes(bytes(range(6)))
    for _ in range(3):
        esc.broadcast_anonymous(request)
    drain(sniffer)
    feed(ours, node)
    assert len(log) == 1 and "00 01 02 03 04 05" in log[0] and "preferred node ID 20" in log[0]
    assert "actuation.node_id_allocation is false" in log[0]
    assert drain(sniffer) == []  # not answered


# ------------------------------------------------------------ clashes, rates
def test_one_node_with_jitter_and_a_restart_is_no_clash() -> None:
    detector = ClashDetector()
    rng = np.random.default_rng(1)
    t = 100.0
    for k in range(60):
        t += 1.0 + rng.uniform(-0.05, 0.05)
        assert detector.observe(20, 500 + k, t, transfer_id=k % 32) is None
    for k in range(10):  # a restart: uptime from 0, transfer IDs from 0
        t += 1.0
        assert detector.observe(20, k, t, transfer_id=k) is None
    assert detector.clashes == {}


def test_frames_read_late_keep_their_arrival_times_in_order() -> None:
    """A reader that drains its socket seconds late (a slow start) sees when each frame came, never time going back.

    This was a false node-ID clash on a loaded machine: a NodeStatus that had
    waited longer than the trusted age was stamped "now", the next one (1 s
    newer) its real arrival, 0.8 s earlier.
    """
    now = [1000.0]
    arrival = ArrivalClock(lambda: now[0])
    wall = time.time()
    stamps = [arrival(can.Message(timestamp=wall - waited)) for waited in (4.0, 3.0, 2.0)]
    assert stamps == pytest.approx([996.0, 997.0, 998.0], abs=0.05)
    assert arrival(can.Message(timestamp=wall - 3600.0)) == pytest.approx(1000.0, abs=0.05)  # wall clock stepped
    assert arrival(can.Message(timestamp=wall - 0.5)) >= 1000.0 - 1e-9  # never before the frame before it
    detector = ClashDetector()
    assert [detector.observe(20, uptime, t, uptime) for uptime, t in zip((1, 2, 3), stamps)] == [None] * 3


@pytest.mark.parametrize(
    "sequence, evidence",
    [
        ([(0.0, 812, 4), (0.5, 3, 0), (1.0, 813, 5)], "keep arriving interleaved"),  # an old node's stream goes on
        ([(0.0, 3, 0), (0.5, 812, 4)], "uptime jumped"),  # the older node shows up second
        ([(0.0, 5, 7), (0.01, 5, 7)], "transfer ID 7 arrived twice"),  # two nodes started together
    ],
)
def test_clash_evidence(sequence, evidence) -> None:
    detector = ClashDetector()
    reports = [detector.observe(42, uptime, t, transfer_id=tid) for t, uptime, tid in sequence]
    assert reports[:-1] == [None] * (len(sequence) - 1)
    assert reports[-1].startswith("node-ID clash: two nodes use node ID 42") and evidence in reports[-1]
    assert detector.observe(42, 0, 50.0, 0) is None  # reported once


def test_message_rates_over_a_window() -> None:
    rates = MessageRates(window_s=5.0)
    for k in range(50):
        rates.observe(20, "uavcan.equipment.esc.Status", 0.1 * k)
    rates.observe(20, "uavcan.protocol.NodeStatus", 4.0)
    assert rates.rates(4.95) == {(20, "uavcan.equipment.esc.Status"): 10.0, (20, "uavcan.protocol.NodeStatus"): 0.2}
    assert rates.rates(20.0) == {}


# ------------------------------------------------------------ the ESC side
def test_esc_gives_no_thrust_until_armed(channel: str, buses) -> None:
    controller_bus, esc_bus, _ = buses
    node = DroneCanNode(esc_bus, "org.dockcosim.esc.v1", 20, message_types={ARMING_STATUS_DTID})
    arming = ArmingListener(node, accept_from=10)
    slave = EscSlave("v1.esc", EscEndpoint(esc_bus, 20, accept_from=10), node=node, arming=arming)
    sender = RawCommandSender(controller_bus, 10)
    armer = DroneCanNode(controller_bus, "org.dockcosim.controller.v1", 10)
    impostor = DroneCanNode(controller_bus, "org.example.other", 11)
    sender.send([0.5, 0.5, 0.5, 0.5])
    slave.do_step(0, 1)
    assert slave.decoded == 1 and np.all(slave.current == 0) and slave.disarmed_commands == 1
    impostor.broadcast(dronecan.uavcan.equipment.safety.ArmingStatus(status=255))  # not the commanding node
    sender.send([0.5, 0.5, 0.5, 0.5])
    slave.do_step(1, 1)
    assert np.all(slave.current == 0) and not arming.armed
    armer.broadcast(dronecan.uavcan.equipment.safety.ArmingStatus(status=255))
    slave.do_step(2, 1)
    sender.send([0.5, 0.5, 0.5, 0.5])
    slave.do_step(3, 1)
    np.testing.assert_allclose(slave.current, np.rint(0.5 * 8191) / 8191)
