"""DroneCAN RawCommand / Status over python-can: config, encoding, framing, robustness."""

from __future__ import annotations

import json
import os
import select
import subprocess
import sys
import textwrap
import time
import uuid
from collections.abc import Iterator
from pathlib import Path

import can
import dronecan
import numpy as np
import pytest
from dronecan.transport import Frame, Transfer

from links.dronecan.bus import CanBusConfig, load_can_bus_config, open_bus
from links.dronecan.esc import (
    ESC_STATUS_DTID,
    INT14_MAX,
    RAW_COMMAND_DTID,
    EscCommandSample,
    EscEndpoint,
    EscStatusMonitor,
    RawCommandSender,
    decode_raw_command,
    encode_raw_command,
)
from links.dronecan.node import DEFAULT_ESC_INDICES
from links.dronecan.transfer import TransferReassembler, transfer_to_messages
from links.errors import BusError, LinkConfigError

REPO = Path(__file__).resolve().parents[1]


@pytest.fixture
def channel_name() -> str:
    return f"test_dronecan_{uuid.uuid4().hex}"


@pytest.fixture
def bus_pair(channel_name: str) -> Iterator[tuple[can.BusABC, can.BusABC, can.BusABC]]:
    """Controller bus, ESC bus and a sniffer bus on one virtual channel."""
    buses = [can.Bus(interface="virtual", channel=channel_name, receive_own_messages=False) for _ in range(3)]
    yield buses[0], buses[1], buses[2]
    for bus in buses:
        bus.shutdown()


def drain(bus: can.BusABC, timeout_s: float = 0.2) -> list[can.Message]:
    messages = []
    wait = timeout_s
    while (message := bus.recv(timeout=wait)) is not None:
        messages.append(message)
        wait = 0.01
    return messages


def dronecan_decode(messages: list[can.Message]) -> Transfer:
    """Independent decoder: dronecan's own Frame + Transfer.from_frames."""
    frames = [Frame(message_id=m.arbitration_id, data=bytes(m.data)) for m in messages]
    transfer = Transfer()
    transfer.from_frames(frames)
    return transfer


def quantized(commands: np.ndarray) -> np.ndarray:
    return np.clip(np.rint(np.asarray(commands) * 8191), -8192, 8191) / 8191


# ----------------------------------------------------------------- config
def test_config_accepts_the_documented_interfaces() -> None:
    for interface, channel in [
        ("virtual", "x"),
        ("udp_multicast", "239.74.163.2"),
        ("socketcan", "can0"),
        ("slcan", "/dev/ttyACM0"),
        ("pcan", "PCAN_USBBUS1"),
    ]:
        CanBusConfig(interface=interface, channel=channel, bitrate=1_000_000)
    assert list(DEFAULT_ESC_INDICES) == [0, 1, 2, 3]


def test_unknown_interface_is_named_with_the_known_list() -> None:
    with pytest.raises(LinkConfigError) as info:
        load_can_bus_config({"interface": "vcan_magic", "channel": "x"}, source="hil.yaml")
    message = str(info.value)
    assert "hil.yaml" in message and "interface" in message and "vcan_magic" in message
    for known in ("virtual", "socketcan", "udp_multicast", "pcan", "slcan"):
        assert known in message
    with pytest.raises(LinkConfigError, match="unknown python-can interface 'vcan_magic'"):
        open_bus({"interface": "vcan_magic", "channel": "x"})


@pytest.mark.parametrize("interface", ["virtual", "udp_multicast", "socketcan", "slcan", "pcan"])
def test_missing_channel_is_a_config_error(interface: str) -> None:
    with pytest.raises(LinkConfigError, match=f"{interface}.*needs a channel"):
        open_bus({"interface": interface})


@pytest.mark.parametrize(
    ("esc_indices", "expected"),
    [([0, 1, 2], "3 entries but the thruster geometry has 4"), ([0, 1, 1, 2], "distinct"), ([0, 1, 2, 20], "0..19")],
)
def test_bad_esc_indices_are_config_errors(esc_indices: list[int], expected: str) -> None:
    with can.Bus(interface="virtual", channel=f"e{uuid.uuid4().hex}") as bus, pytest.raises(
        LinkConfigError, match="esc_indices"
    ) as info:
        EscEndpoint(bus, 20, esc_indices=esc_indices)
    assert expected in str(info.value)


@pytest.mark.parametrize("node_id", [0, 128, -1])
def test_node_id_range(node_id: int) -> None:
    with can.Bus(interface="virtual", channel=f"n{uuid.uuid4().hex}") as bus:
        with pytest.raises(LinkConfigError, match="node_id"):
            EscEndpoint(bus, node_id)
        with pytest.raises(LinkConfigError, match="node_id"):
            RawCommandSender(bus, node_id)


def test_sender_and_endpoint_reject_wrong_esc_count(bus_pair: tuple[can.BusABC, ...]) -> None:
    tx, rx, sniffer = bus_pair
    with pytest.raises(LinkConfigError, match="esc_indices has 2 entries"):
        RawCommandSender(tx, 10, esc_indices=[0, 1])
    with pytest.raises(LinkConfigError, match="esc_indices has 5 entries"):
        EscEndpoint(rx, 20, esc_indices=[0, 1, 2, 3, 4])
    assert drain(sniffer, 0.05) == []


SCENARIO_WITHOUT_CAN = textwrap.dedent(
    """
    import sys
    import cosim.config.scenario as scenario
    plain = scenario.load_scenario("docking")
    dronecan = scenario.load_scenario("docking", ["actuation.mode=dronecan"])
    print(plain.actuation.bus.interface, dronecan.actuation.mode, "can" in sys.modules, "dronecan" in sys.modules)
    """
)


def test_validating_a_scenario_imports_neither_python_can_nor_dronecan() -> None:
    """The bus model imports python-can only to check a non-default interface or to open a bus."""
    env = dict(os.environ, PYTHONPATH=str(REPO))
    result = subprocess.run(
        [sys.executable, "-c", SCENARIO_WITHOUT_CAN], capture_output=True, text=True, cwd=REPO, env=env, timeout=120
    )
    assert result.returncode == 0, result.stderr
    assert result.stdout.split() == ["virtual", "dronecan", "False", "False"]


@pytest.mark.parametrize(
    ("interface", "channel"), [("socketcan", "can_does_not_exist9"), ("slcan", "/dev/does-not-exist"), ("pcan", "PCAN_USBBUS9")]
)
def test_hardware_interfaces_fail_with_bus_error_here(interface: str, channel: str) -> None:
    with pytest.raises(BusError, match=f"interface='{interface}'.*{channel}"):
        open_bus({"interface": interface, "channel": channel, "bitrate": 1_000_000})


def test_open_bus_virtual_from_config(channel_name: str) -> None:
    config = CanBusConfig(interface="virtual", channel=channel_name)
    bus_a, bus_b = open_bus(config), open_bus(config.model_dump())
    try:
        RawCommandSender(bus_a, 10).send([0.1, 0.2, 0.3, 0.4])
        endpoint = EscEndpoint(bus_b, 20)
        sample = endpoint.wait_for_command(1.0)
        assert sample is not None
        np.testing.assert_allclose(sample.commands, quantized(np.array([0.1, 0.2, 0.3, 0.4])))
    finally:
        bus_a.shutdown()
        bus_b.shutdown()


# --------------------------------------------------------------- encoding
def test_int14_scaling_and_saturation() -> None:
    assert encode_raw_command([0.0, 1.0, -1.0, 0.5]) == [0, 8191, -8191, 4096]
    assert encode_raw_command([1.7, -3.0, 1e9, -1e9]) == [8191, -8192, 8191, -8192]
    np.testing.assert_array_equal(decode_raw_command([8191, -8191, -8192, 0]), [1.0, -1.0, -1.0, 0.0])
    with pytest.raises(ValueError, match="finite"):
        encode_raw_command([0.0, np.nan, 0.0, 0.0])


def test_round_trip_quantization_error_is_half_lsb() -> None:
    commands = np.linspace(-1.0, 1.0, 1001)
    recovered = decode_raw_command(encode_raw_command(commands))
    assert np.max(np.abs(recovered - commands)) <= 0.5 / INT14_MAX + 1e-15


# ------------------------------------------------------- over the bus
def test_send_and_decode_on_virtual_bus(bus_pair: tuple[can.BusABC, ...]) -> None:
    tx, rx, _ = bus_pair
    sender = RawCommandSender(tx, node_id=10)
    endpoint = EscEndpoint(rx, node_id=20)
    rng = np.random.default_rng(5)
    for commands in rng.uniform(-1.3, 1.3, size=(25, 4)):
        sender.send(commands)
        sample = endpoint.wait_for_command(1.0)
        assert isinstance(sample, EscCommandSample)
        np.testing.assert_allclose(sample.commands, quantized(np.clip(commands, -1, 1)), atol=1e-15)
        assert np.all(np.abs(sample.commands) <= 1.0)
        assert sample.source_node_id == 10
    np.testing.assert_array_equal(endpoint.commands(), endpoint.latest.commands)
    assert endpoint.counters.transfers == 25
    assert endpoint.counters.malformed_frames == endpoint.counters.bad_transfers == 0


def test_independent_decoder_matches_commanded(bus_pair: tuple[can.BusABC, ...]) -> None:
    tx, _, sniffer = bus_pair
    sender = RawCommandSender(tx, node_id=42, priority=5)
    commanded = np.array([0.25, -0.75, 1.5, -0.001])
    sent = sender.send(commanded)
    messages = drain(sniffer)
    assert len(messages) == 1  # 4 x int14 = 56 bits = 7 bytes + tail byte
    message = messages[0]
    assert message.is_extended_id and len(message.data) == 8
    assert (message.arbitration_id >> 8) & 0xFFFF == RAW_COMMAND_DTID == 1030
    assert message.arbitration_id & 0x7F == 42 and (message.arbitration_id >> 24) & 0x1F == 5
    transfer = dronecan_decode(messages)
    assert dronecan.get_dronecan_data_type(transfer.payload).full_name == "uavcan.equipment.esc.RawCommand"
    assert list(transfer.payload.cmd) == sent == [2048, -6143, 8191, -8]
    np.testing.assert_allclose(np.array(transfer.payload.cmd) / 8191, quantized(np.clip(commanded, -1, 1)))
    assert transfer.source_node_id == 42 and transfer.transfer_priority == 5


def test_transfer_id_increments_mod_32(bus_pair: tuple[can.BusABC, ...]) -> None:
    tx, _, sniffer = bus_pair
    sender = RawCommandSender(tx, node_id=10)
    for _ in range(40):
        sender.send([0.0, 0.1, 0.2, 0.3])
    ids = [dronecan_decode([m]).transfer_id for m in drain(sniffer)]
    assert ids == [i % 32 for i in range(40)]
    assert sender.next_transfer_id == 40 % 32


def test_esc_index_mapping_and_zero_command(bus_pair: tuple[can.BusABC, ...]) -> None:
    tx, rx, sniffer = bus_pair
    sender = RawCommandSender(tx, node_id=10, esc_indices=[5, 3, 4, 6])
    endpoint = EscEndpoint(rx, node_id=20, esc_indices=[5, 3, 4, 6])
    sender.send([1.0, -1.0, 0.5, -0.5])
    sample = endpoint.wait_for_command(1.0)
    assert sample.raw == (0, 0, 0, -8191, 4096, 8191, -4096)
    np.testing.assert_allclose(sample.commands, quantized(np.array([1.0, -1.0, 0.5, -0.5])))
    assert list(dronecan_decode(drain(sniffer)).payload.cmd) == [0, 0, 0, -8191, 4096, 8191, -4096]
    sender.send_zero()
    sample = endpoint.wait_for_command(1.0)
    assert sample.raw == (0,) * 7
    np.testing.assert_array_equal(sample.commands, np.zeros(4))


def test_non_finite_command_sends_nothing(bus_pair: tuple[can.BusABC, ...]) -> None:
    tx, _, sniffer = bus_pair
    sender = RawCommandSender(tx, node_id=10)
    with pytest.raises(ValueError):
        sender.send([0.0, np.inf, 0.0, 0.0])
    with pytest.raises(ValueError, match="expected 4"):
        sender.send([0.0, 0.0])
    assert drain(sniffer, 0.05) == []
    assert sender.next_transfer_id == 0


def test_minus_8192_decodes_to_minus_one(bus_pair: tuple[can.BusABC, ...]) -> None:
    tx, rx, _ = bus_pair
    endpoint = EscEndpoint(rx, node_id=20)
    for message in transfer_to_messages(dronecan.uavcan.equipment.esc.RawCommand(cmd=[-8192, 8191, -8191, 0]), 10, 0):
        tx.send(message)
    sample = endpoint.wait_for_command(1.0)
    np.testing.assert_array_equal(sample.commands, [-1.0, 1.0, -1.0, 0.0])


def test_long_raw_command_is_multi_frame_with_crc(bus_pair: tuple[can.BusABC, ...]) -> None:
    tx, rx, sniffer = bus_pair
    indices = [19, 0, 7, 12]
    sender = RawCommandSender(tx, node_id=10, esc_indices=indices)
    endpoint = EscEndpoint(rx, node_id=20, esc_indices=indices)
    sender.send([0.9, -0.9, 0.3, -0.3])
    messages = drain(sniffer)
    assert len(messages) == 6  # 20 x 14 bits = 35 bytes + 2 CRC bytes, 7 bytes a frame
    assert list(dronecan_decode(messages).payload.cmd)[19] == round(0.9 * 8191)
    sample = endpoint.wait_for_command(1.0)
    np.testing.assert_allclose(sample.commands, quantized(np.array([0.9, -0.9, 0.3, -0.3])))
    assert endpoint.counters.frames == 6 and endpoint.counters.transfers == 1


# ---------------------------------------------------------- robustness
def raw_command_messages(cmd: list[int], node_id: int = 10, transfer_id: int = 0) -> list[can.Message]:
    return transfer_to_messages(dronecan.uavcan.equipment.esc.RawCommand(cmd=cmd), node_id, transfer_id)


def test_malformed_frames_are_counted_not_raised() -> None:
    reassembler_endpoint = EscEndpoint(can.Bus(interface="virtual", channel=f"m{uuid.uuid4().hex}"), node_id=20)
    good_id = raw_command_messages([1, 2, 3, 4])[0].arbitration_id
    node_status = transfer_to_messages(
        dronecan.uavcan.protocol.NodeStatus(uptime_sec=5, health=0, mode=0, vendor_specific_status_code=0), 10, 0
    )
    bad = [
        can.Message(arbitration_id=0x123, data=b"\x01\x02\xc0", is_extended_id=False),  # standard id
        can.Message(arbitration_id=good_id, data=b"", is_extended_id=True),  # no tail byte
        can.Message(arbitration_id=good_id, is_extended_id=True, is_remote_frame=True, dlc=8),
        can.Message(arbitration_id=good_id, data=b"\x01\x02\xe0", is_extended_id=True),  # SOT with toggle set
        can.Message(arbitration_id=good_id, data=b"\x01\x02\x41", is_extended_id=True),  # orphan continuation
        *node_status,  # another data type
        can.Message(arbitration_id=(16 << 24) | (1 << 16) | (1 << 15) | (20 << 8) | 0x80 | 10, data=b"\x00\xc0", is_extended_id=True),
    ]
    for message in bad:
        assert reassembler_endpoint.handle_message(message) is None
    counters = reassembler_endpoint.counters
    assert counters.malformed_frames == 4
    assert counters.orphan_frames == 1
    assert counters.wrong_type == 2
    assert reassembler_endpoint.latest is None
    # a good command still gets through afterwards
    sample = reassembler_endpoint.handle_message(raw_command_messages([8191, 0, 0, 0])[0])
    assert sample is not None and sample.commands[0] == 1.0
    reassembler_endpoint.bus.shutdown()


def test_bad_multi_frame_transfers_are_counted() -> None:
    counters_endpoint = EscEndpoint(
        can.Bus(interface="virtual", channel=f"b{uuid.uuid4().hex}"), node_id=20, esc_indices=[0, 1, 2, 19]
    )
    long_cmd = list(range(-10, 10))
    good = raw_command_messages(long_cmd, transfer_id=3)
    # corrupted payload byte: CRC mismatch
    corrupt = [can.Message(arbitration_id=m.arbitration_id, data=bytes(m.data), is_extended_id=True) for m in good]
    data = bytearray(corrupt[2].data)
    data[0] ^= 0xFF
    corrupt[2] = can.Message(arbitration_id=good[2].arbitration_id, data=bytes(data), is_extended_id=True)
    for message in corrupt:
        assert counters_endpoint.handle_message(message) is None
    assert counters_endpoint.counters.bad_transfers == 1
    # a lost middle frame: the toggle sequence breaks
    for message in good[:2] + good[3:]:
        assert counters_endpoint.handle_message(message) is None
    assert counters_endpoint.counters.malformed_frames == 1
    assert counters_endpoint.counters.orphan_frames == len(good) - 4  # the frames after the break
    # interleaved transfers from two sources both decode
    other = raw_command_messages([5] * 20, node_id=11, transfer_id=3)
    results = []
    for a, b in zip(good, other):
        results += [counters_endpoint.handle_message(a), counters_endpoint.handle_message(b)]
    samples = [r for r in results if r is not None]
    assert [s.source_node_id for s in samples] == [10, 11]
    assert samples[0].raw == tuple(long_cmd) and samples[1].raw == (5,) * 20
    counters_endpoint.bus.shutdown()


def test_partial_transfers_expire() -> None:
    now = [0.0]
    reassembler = TransferReassembler({RAW_COMMAND_DTID}, transfer_timeout_s=0.5, clock=lambda: now[0])
    first = raw_command_messages(list(range(20)))
    reassembler.push(first[0])
    assert reassembler.transfers_in_progress == 1
    now[0] = 1.0
    reassembler.push(raw_command_messages([1, 2, 3, 4], node_id=12)[0])
    assert reassembler.transfers_in_progress == 0
    assert reassembler.counters.expired_transfers == 1


def test_endpoint_accept_from_filters_sources(bus_pair: tuple[can.BusABC, ...]) -> None:
    tx, rx, _ = bus_pair
    endpoint = EscEndpoint(rx, node_id=20, accept_from=10)
    RawCommandSender(tx, node_id=11).send([1.0, 1.0, 1.0, 1.0])
    RawCommandSender(tx, node_id=10).send([0.5, 0.5, 0.5, 0.5])
    time.sleep(0.05)
    assert endpoint.poll(timeout_s=0.5) == 1
    assert endpoint.latest.source_node_id == 10


# ---------------------------------------------------------------- status
def test_status_is_multi_frame_and_plausible(bus_pair: tuple[can.BusABC, ...]) -> None:
    tx, rx, sniffer = bus_pair
    sender = RawCommandSender(tx, node_id=10)
    endpoint = EscEndpoint(rx, node_id=20)
    sender.send([1.0, -1.0, 0.25, 0.0])
    endpoint.wait_for_command(1.0)
    drain(sniffer)
    assert endpoint.send_status() == 4
    messages = drain(sniffer)
    assert len(messages) == 12  # 14 bytes payload + 2 CRC -> 3 frames each
    monitor = EscStatusMonitor()
    decoded = [r for r in (monitor.handle_message(m) for m in messages) if r is not None]
    assert [d["esc_index"] for d in decoded] == [0, 1, 2, 3]
    assert decoded[0]["rpm"] == 3500 and decoded[1]["rpm"] == -3500 and decoded[3]["rpm"] == 0
    assert 0 < decoded[2]["rpm"] < 3500
    assert decoded[0]["current"] > decoded[2]["current"] > decoded[3]["current"] > 0
    assert all(14.0 < d["voltage"] <= 16.0 for d in decoded)
    assert decoded[0]["power_rating_pct"] == 100 and decoded[3]["power_rating_pct"] == 0
    # independent check with dronecan's parser, grouped by transfer id
    by_transfer: dict[int, list[can.Message]] = {}
    for m in messages:
        by_transfer.setdefault(m.data[-1] & 0x1F, []).append(m)
    assert sorted(by_transfer) == [0, 1, 2, 3]
    transfer = dronecan_decode(by_transfer[1])
    assert transfer.data_type_id == ESC_STATUS_DTID
    assert transfer.payload.esc_index == 1 and transfer.payload.rpm == -3500
    # the controller side sees nothing but its own type
    assert monitor.counters.bad_transfers == 0


# --------------------------------------------------------- udp_multicast
def unique_group_and_port() -> tuple[str, int]:
    token = uuid.uuid4().int
    return f"239.74.{(token >> 8) % 250 + 3}.{token % 250 + 3}", 40000 + (token >> 16) % 20000


def test_udp_multicast_two_buses_in_one_process() -> None:
    group, port = unique_group_and_port()
    config = CanBusConfig(interface="udp_multicast", channel=group, options={"port": port})
    tx, rx = open_bus(config), open_bus(config)
    try:
        endpoint = EscEndpoint(rx, node_id=20)
        sender = RawCommandSender(tx, node_id=10)
        deadline = time.monotonic() + 5.0
        sample = None
        while sample is None and time.monotonic() < deadline:
            sender.send([0.5, -0.5, 0.125, -1.0])
            sample = endpoint.wait_for_command(0.2)
        assert sample is not None
        np.testing.assert_allclose(sample.commands, quantized(np.array([0.5, -0.5, 0.125, -1.0])))
    finally:
        tx.shutdown()
        rx.shutdown()


CHILD_ESC = textwrap.dedent(
    """
    import json, sys
    from links.dronecan.bus import open_bus
    from links.dronecan.esc import EscEndpoint
    config = json.loads(sys.argv[1])
    bus = open_bus(config)
    try:
        endpoint = EscEndpoint(bus, node_id=20)
        print("ready", flush=True)
        sample = endpoint.wait_for_command(8.0)
        if sample is not None:
            endpoint.send_status()
        print(json.dumps(None if sample is None else {"commands": sample.commands.tolist(),
                                                     "source": sample.source_node_id}), flush=True)
    finally:
        bus.shutdown()
    """
)


def test_udp_multicast_between_two_processes() -> None:
    group, port = unique_group_and_port()
    config = {"interface": "udp_multicast", "channel": group, "options": {"port": port}}
    env = dict(os.environ, PYTHONPATH=str(REPO))
    child = subprocess.Popen(
        [sys.executable, "-c", CHILD_ESC, json.dumps(config)],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        cwd=REPO,
        env=env,
    )
    bus = open_bus(config)
    try:
        ready, _, _ = select.select([child.stdout], [], [], 30.0)  # bounded wait for the child's imports
        assert ready, "ESC child process did not start within 30 s"
        assert child.stdout.readline().strip() == "ready"
        sender = RawCommandSender(bus, node_id=10)
        monitor = EscStatusMonitor()
        commanded = np.array([0.75, -0.25, 1.0, -0.6])
        deadline = time.monotonic() + 8.0
        while child.poll() is None and time.monotonic() < deadline:
            sender.send(commanded)
            end = time.monotonic() + 0.1
            while (message := bus.recv(timeout=max(0.0, end - time.monotonic()))) is not None:
                monitor.handle_message(message)  # own RawCommands loop back; filtered by type
        out, err = child.communicate(timeout=10)
        result = json.loads(out.strip().splitlines()[-1])
        assert result is not None, err
        np.testing.assert_allclose(result["commands"], quantized(commanded))
        assert result["source"] == 10
        # the Status answer crosses back
        while (message := bus.recv(timeout=0.5)) is not None:
            monitor.handle_message(message)
        assert sorted(monitor.latest) == [0, 1, 2, 3]
        assert monitor.latest[2]["rpm"] == 3500
    finally:
        if child.poll() is None:
            child.kill()
            child.communicate()
        bus.shutdown()
