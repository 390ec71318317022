"""MAVLink telemetry, ArduSub MANUAL_CONTROL, tlog and errors, on real loopback sockets."""

from __future__ import annotations

import math
import select
import socket
import time
from collections.abc import Iterator
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from pymavlink import mavutil
from pymavlink.dialects.v20 import common as mavlink2

from controllers.allocation import TauNormalization
from controllers.errors import ControllerConfigError
from links.errors import BusError, LinkConfigError
from links.mavlink.connection import ConnectionAddress, free_ports
from links.mavlink.endpoint import MavlinkEndpoint
from links.mavlink.manual_control import decode_axes, encode_axes
from links.mavlink.telemetry import TelemetryPublisher
from links.mavlink.tlog import TlogWriter

LOOPBACK = "127.0.0.1"
TAU_MAX = (5.0, 5.0, 1.5)


@pytest.fixture
def isolated_mavutil(monkeypatch: pytest.MonkeyPatch) -> None:
    """A third-party mavutil client mutates process globals; restore them after the test."""
    monkeypatch.setenv("MAVLINK20", "1")
    monkeypatch.setattr(mavutil, "mavlink", mavutil.mavlink)
    monkeypatch.setattr(mavutil, "current_dialect", mavutil.current_dialect)
    monkeypatch.setattr(mavutil, "mavfile_global", mavutil.mavfile_global)


@pytest.fixture
def udp_listener() -> Iterator[tuple[socket.socket, int]]:
    """A plain UDP socket on loopback, parsed independently with pymavlink's v2 parser."""
    listener = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    listener.bind((LOOPBACK, 0))
    listener.settimeout(2.0)
    yield listener, listener.getsockname()[1]
    listener.close()


def read_datagrams(listener: socket.socket, count: int) -> list[bytes]:
    return [listener.recvfrom(65535)[0] for _ in range(count)]


def parse_frames(datagrams: list[bytes]) -> list:
    parser = mavlink2.MAVLink(None)
    messages = []
    for datagram in datagrams:
        messages += parser.parse_buffer(datagram) or []
    return messages


# ------------------------------------------------------------------ errors
@pytest.mark.parametrize(
    ("connection_string", "expected"),
    [
        ("udpout:127.0.0.1", "not 'scheme:host:port'"),
        ("127.0.0.1:14550", "not 'scheme:host:port'"),
        ("serial:127.0.0.1:14550", "unknown scheme 'serial'"),
        ("udpout:127.0.0.1:fourteen", "port 'fourteen' is not an integer"),
        ("udpout:127.0.0.1:70000", "not in 1..65535"),
        ("udpout::14550", "empty host"),
        ("udpout:no-such-host.invalid:14550", "does not resolve"),
    ],
)
def test_malformed_connection_strings_raise_bus_error(connection_string: str, expected: str) -> None:
    with pytest.raises(BusError, match=expected) as info:
        MavlinkEndpoint(connection_string)
    assert repr(connection_string) in str(info.value)


def test_tcp_to_closed_port_raises_bus_error_quickly() -> None:
    (port,) = free_ports(LOOPBACK, kind="tcp")
    with pytest.raises(BusError, match=rf"tcp:127.0.0.1:{port}.*refused"):
        MavlinkEndpoint(f"tcp:{LOOPBACK}:{port}")


def test_bad_ids_are_config_errors_and_nothing_is_sent(udp_listener: tuple[socket.socket, int]) -> None:
    listener, port = udp_listener
    for kwargs in ({"source_system": 0}, {"source_system": 256}, {"source_component": 300}):
        with pytest.raises(LinkConfigError):
            MavlinkEndpoint(f"udpout:{LOOPBACK}:{port}", **kwargs)
    listener.settimeout(0.1)
    with pytest.raises(TimeoutError):
        listener.recvfrom(65535)


def test_closed_endpoint_refuses_to_send(udp_listener: tuple[socket.socket, int]) -> None:
    _, port = udp_listener
    endpoint = MavlinkEndpoint(f"udpout:{LOOPBACK}:{port}")
    endpoint.close()
    endpoint.close()
    with pytest.raises(BusError, match="closed"):
        endpoint.send_neutral()


def test_connection_address_parse() -> None:
    address = ConnectionAddress.parse("udpin:0.0.0.0:14551")
    assert (address.scheme, address.host, address.port, address.is_input) == ("udpin", "0.0.0.0", 14551, True)
    assert ConnectionAddress.parse("tcp:localhost:5760").connection_string == "tcp:localhost:5760"


# --------------------------------------------------------------- telemetry
def test_telemetry_read_by_pymavlink_client(isolated_mavutil: None) -> None:
    (port,) = free_ports(LOOPBACK)
    client = mavutil.mavlink_connection(f"udpin:{LOOPBACK}:{port}", dialect="common")
    try:
        with MavlinkEndpoint(f"udpout:{LOOPBACK}:{port}", source_system=7) as vehicle:
            publisher = TelemetryPublisher(vehicle, rate_hz=10.0)
            eta, nu = [4.0, 3.0, 1.5 * math.pi], [1.0, 0.5, -0.2]  # psi = 270 deg -> yaw -90 deg
            assert publisher.update(2_500_000_000, eta, nu) == ["HEARTBEAT", "SYS_STATUS", "LOCAL_POSITION_NED", "ATTITUDE"]
            heartbeat = client.recv_match(type="HEARTBEAT", blocking=True, timeout=2.0)
            position = client.recv_match(type="LOCAL_POSITION_NED", blocking=True, timeout=2.0)
            attitude = client.recv_match(type="ATTITUDE", blocking=True, timeout=2.0)
    finally:
        client.close()
    assert heartbeat is not None and position is not None and attitude is not None
    assert heartbeat.get_srcSystem() == 7 and position.get_srcSystem() == 7
    assert heartbeat.type == mavlink2.MAV_TYPE_SUBMARINE
    assert heartbeat.autopilot == mavlink2.MAV_AUTOPILOT_GENERIC
    assert heartbeat.system_status == mavlink2.MAV_STATE_ACTIVE
    assert (position.x, position.y, position.z) == (4.0, 3.0, 0.0)
    # body (u, v) = (1, 0.5) rotated by psi = 270 deg: north = v, east = -u
    assert position.vx == pytest.approx(0.5, abs=1e-6) and position.vy == pytest.approx(-1.0, abs=1e-6)
    assert position.time_boot_ms == attitude.time_boot_ms == 2500
    assert attitude.yaw == pytest.approx(-0.5 * math.pi, abs=1e-6)
    assert attitude.yawspeed == pytest.approx(-0.2, abs=1e-6)
    assert attitude.roll == attitude.pitch == 0.0


def test_ardupilot_autopilot_and_armed_flag(udp_listener: tuple[socket.socket, int]) -> None:
    listener, port = udp_listener
    with MavlinkEndpoint(f"udpout:{LOOPBACK}:{port}", source_system=2) as vehicle:
        vehicle.send_heartbeat(autopilot=mavlink2.MAV_AUTOPILOT_ARDUPILOTMEGA, armed=True)
        vehicle.send_gcs_heartbeat()
    vehicle_hb, gcs_hb = parse_frames(read_datagrams(listener, 2))
    assert vehicle_hb.autopilot == mavlink2.MAV_AUTOPILOT_ARDUPILOTMEGA
    assert vehicle_hb.base_mode & mavlink2.MAV_MODE_FLAG_SAFETY_ARMED
    assert gcs_hb.type == mavlink2.MAV_TYPE_GCS


def test_publisher_schedule_on_virtual_time(udp_listener: tuple[socket.socket, int]) -> None:
    listener, port = udp_listener
    with MavlinkEndpoint(f"udpout:{LOOPBACK}:{port}", source_system=1) as vehicle:
        publisher = TelemetryPublisher(vehicle, rate_hz=3.0, heartbeat_rate_hz=1.0)
        step_ns = 50_000_000
        state_times = []
        heartbeat_times = []
        for k in range(int(10e9 // step_ns) + 1):  # 0 .. 10 s in 50 ms control steps
            sent = publisher.update(k * step_ns, [0, 0, 0], [0, 0, 0])
            if "LOCAL_POSITION_NED" in sent:
                state_times.append(k * step_ns)
            if "HEARTBEAT" in sent:
                heartbeat_times.append(k * step_ns)
        assert heartbeat_times == [s * 1_000_000_000 for s in range(11)]
        # 3 Hz on a 50 ms grid: first step at or after each multiple of 1/3 s, no drift
        expected = sorted({math.ceil(round(i * 1e9 / 3) / step_ns) * step_ns for i in range(31)})
        assert state_times == expected
        # a long gap sends once, not a burst
        assert publisher.update(20 * 10**9, [0, 0, 0], [0, 0, 0]) == ["HEARTBEAT", "SYS_STATUS", "LOCAL_POSITION_NED", "ATTITUDE"]
        assert publisher.update(20 * 10**9 + step_ns, [0, 0, 0], [0, 0, 0]) == []
        # time going backwards (a new run) restarts the schedule
        assert publisher.update(0, [0, 0, 0], [0, 0, 0]) == ["HEARTBEAT", "SYS_STATUS", "LOCAL_POSITION_NED", "ATTITUDE"]
        total = sum(publisher.sent.values())
    frames = parse_frames(read_datagrams(listener, total))
    assert [m.get_type() for m in frames].count("HEARTBEAT") == publisher.sent["HEARTBEAT"] == 13


def test_one_endpoint_several_vehicles(udp_listener: tuple[socket.socket, int]) -> None:
    listener, port = udp_listener
    with MavlinkEndpoint(f"udpout:{LOOPBACK}:{port}", source_system=1) as shared:
        for vehicle_id in (1, 2):
            TelemetryPublisher(shared, system_id=vehicle_id).update(0, [vehicle_id, 0, 0], [0, 0, 0])
    frames = parse_frames(read_datagrams(listener, 8))
    positions = {m.get_srcSystem(): m.x for m in frames if m.get_type() == "LOCAL_POSITION_NED"}
    assert positions == {1: 1.0, 2: 2.0}


def test_frames_are_mavlink2_whatever_the_environment(
    udp_listener: tuple[socket.socket, int], monkeypatch: pytest.MonkeyPatch
) -> None:
    listener, port = udp_listener
    dialect_before = mavutil.current_dialect
    for env in (None, "1"):
        if env is None:
            monkeypatch.delenv("MAVLINK20", raising=False)
        else:
            monkeypatch.setenv("MAVLINK20", env)
        monkeypatch.setenv("MAVLINK_DIALECT", "ardupilotmega")
        with MavlinkEndpoint(f"udpout:{LOOPBACK}:{port}") as vehicle:
            vehicle.send_heartbeat()
        (datagram,) = read_datagrams(listener, 1)
        assert datagram[0] == 0xFD  # MAVLink 2 magic
    assert mavutil.current_dialect == dialect_before


# ---------------------------------------------------------- manual control
def test_manual_control_mapping_values_and_saturation() -> None:
    mapping = TauNormalization(tau_max=(5.0, 5.0, 1.5))
    fields = encode_axes(mapping.normalize([2.5, -5.0, 0.75]))
    assert (fields.x, fields.y, fields.z, fields.r, fields.buttons, fields.saturated) == (500, -1000, 500, 500, 0, False)
    fields = encode_axes(mapping.normalize([10.0, -7.0, 3.0]))
    assert (fields.x, fields.y, fields.z, fields.r, fields.saturated) == (1000, -1000, 500, 1000, True)
    np.testing.assert_allclose(mapping.denormalize(decode_axes(1000, -500, 250)), [5.0, -2.5, 0.375])
    np.testing.assert_allclose(mapping.denormalize(decode_axes(5000, -5000, 0)), [5.0, -5.0, 0.0])
    with pytest.raises(ValueError, match="tau"):
        mapping.normalize([np.nan, 0.0, 0.0])
    with pytest.raises(ControllerConfigError):
        TauNormalization(tau_max=(5.0, 0.0, 1.5))


@settings(max_examples=200, deadline=None)
@given(st.tuples(st.floats(-5, 5), st.floats(-5, 5), st.floats(-1.5, 1.5)))
def test_manual_control_round_trip_within_half_step(tau: tuple[float, float, float]) -> None:
    mapping = TauNormalization(TAU_MAX)
    fields = encode_axes(mapping.normalize(tau))
    assert all(-1000 <= a <= 1000 for a in (fields.x, fields.y, fields.r)) and fields.z == 500
    error = np.abs(mapping.denormalize(decode_axes(fields.x, fields.y, fields.r)) - np.asarray(tau))
    assert np.all(error <= 0.5 * np.asarray(mapping.tau_max) / 1000 + 1e-12)


def test_manual_control_over_udp_round_trip() -> None:
    (port,) = free_ports(LOOPBACK)
    mapping = TauNormalization(TAU_MAX)
    with MavlinkEndpoint(f"udpin:{LOOPBACK}:{port}", source_system=1) as vehicle, MavlinkEndpoint(
        f"udpout:{LOOPBACK}:{port}", source_system=255, source_component=mavlink2.MAV_COMP_ID_MISSIONPLANNER
    ) as ground_station:
        sent = ground_station.send_manual_control(mapping.normalize([1.0, -2.0, 2.0]), target_system=1)
        assert sent.saturated and sent.r == 1000
        sample = vehicle.recv_manual_control(timeout_s=2.0)
        assert sample is not None
        assert (sample.fields.x, sample.fields.y, sample.fields.z, sample.fields.r) == (200, -400, 500, 1000)
        assert sample.fields.buttons == 0 and sample.source_system == 255 and sample.target_system == 1
        np.testing.assert_allclose(mapping.denormalize(sample.axes), [1.0, -2.0, 1.5])
        ground_station.send_neutral(target_system=1)
        neutral = vehicle.recv_manual_control(timeout_s=2.0)
        assert (neutral.fields.x, neutral.fields.y, neutral.fields.z, neutral.fields.r) == (0, 0, 500, 0)
        np.testing.assert_array_equal(mapping.denormalize(neutral.axes), np.zeros(3))
        # the vehicle answers the ground station over the same socket pair
        vehicle.send_heartbeat()
        assert ground_station.recv("HEARTBEAT", timeout_s=2.0).type == mavlink2.MAV_TYPE_SUBMARINE
        # a command for another vehicle is skipped by a filtered reader
        ground_station.send_neutral(target_system=9)
        assert vehicle.recv_manual_control(timeout_s=0.3, target_system=1) is None


def test_zero_timeout_reads_what_has_arrived_without_waiting() -> None:
    (port,) = free_ports(LOOPBACK)
    with MavlinkEndpoint(f"udpin:{LOOPBACK}:{port}", source_system=1) as vehicle, MavlinkEndpoint(
        f"udpout:{LOOPBACK}:{port}", source_system=255, source_component=mavlink2.MAV_COMP_ID_MISSIONPLANNER
    ) as ground_station:
        assert vehicle.recv("HEARTBEAT", timeout_s=0.0) is None  # nothing yet, and no wait
        ground_station.send_heartbeat()
        deadline = time.monotonic() + 2.0
        while not select.select([vehicle._require_open().port], [], [], 0.05)[0]:  # the datagram is in the socket
            assert time.monotonic() < deadline
        message = vehicle.recv("HEARTBEAT", timeout_s=0.0)
        assert message is not None and message.get_srcSystem() == 255
        assert vehicle.recv("HEARTBEAT", timeout_s=0.0) is None


def test_manual_control_over_tcp() -> None:
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as server:
        server.bind((LOOPBACK, 0))
        server.listen(1)
        server.settimeout(2.0)
        port = server.getsockname()[1]
        with MavlinkEndpoint(f"tcp:{LOOPBACK}:{port}", source_system=255) as ground_station:
            peer, _ = server.accept()
            with peer:
                peer.settimeout(2.0)
                ground_station.send_manual_control(TauNormalization(TAU_MAX).normalize([5.0, 0.0, -1.5]))
                (message,) = parse_frames([peer.recv(4096)])
    assert message.get_type() == "MANUAL_CONTROL"
    assert (message.x, message.y, message.z, message.r, message.buttons) == (1000, 0, 500, -1000, 0)


# --------------------------------------------------------------------- tlog
def test_tlog_readable_by_mavutil(tmp_path: Path, udp_listener: tuple[socket.socket, int], isolated_mavutil: None) -> None:
    listener, port = udp_listener
    path = tmp_path / "run.tlog"
    clock_s = iter(1_800_000_000.0 + 0.1 * k for k in range(100))
    with MavlinkEndpoint(f"udpout:{LOOPBACK}:{port}", source_system=3, tlog_path=path, tlog_clock=lambda: next(clock_s)) as v:
        TelemetryPublisher(v).update(0, [1.0, 2.0, 0.3], [0.4, 0.0, 0.0])
        v.send_neutral()
    assert path.stat().st_size > 0
    reader = mavutil.mavlink_connection(str(path))
    messages = []
    while (message := reader.recv_match()) is not None:
        messages.append(message)
    reader.close()
    assert [m.get_type() for m in messages] == ["HEARTBEAT", "SYS_STATUS", "LOCAL_POSITION_NED", "ATTITUDE", "MANUAL_CONTROL"]
    assert [round(m._timestamp, 3) for m in messages] == [1_800_000_000.0 + 0.1 * k for k in range(5)]
    assert messages[2].x == 1.0 and messages[4].z == 500
    assert len(read_datagrams(listener, 5)) == 5


def test_tlog_writer_records_received_frames_too(tmp_path: Path) -> None:
    (port,) = free_ports(LOOPBACK)
    path = tmp_path / "rx.tlog"
    with MavlinkEndpoint(f"udpin:{LOOPBACK}:{port}", tlog_path=path) as vehicle, MavlinkEndpoint(
        f"udpout:{LOOPBACK}:{port}", source_system=255
    ) as ground_station:
        ground_station.send_neutral()
        assert vehicle.recv_manual_control(timeout_s=2.0) is not None
        assert vehicle.tlog.records == 1
    raw = path.read_bytes()
    (frame,) = mavlink2.MAVLink(None).parse_buffer(raw[8:])
    assert frame.get_type() == "MANUAL_CONTROL"


def test_tlog_writer_explicit_timestamps(tmp_path: Path) -> None:
    path = tmp_path / "direct.tlog"
    encoder = mavlink2.MAVLink(None, srcSystem=4, srcComponent=1)
    with TlogWriter(path) as writer:
        for k in range(3):
            message = encoder.attitude_encode(k, 0, 0, 0.1 * k, 0, 0, 0)
            writer.write(message.pack(encoder), timestamp_s=1_700_000_000.0 + k)
    data = path.read_bytes()
    assert int.from_bytes(data[:8], "big") == 1_700_000_000_000_000
    assert writer.records == 3


def test_tlog_unwritable_path_is_bus_error(tmp_path: Path) -> None:
    with pytest.raises(BusError, match="MAVLink log"):
        TlogWriter(tmp_path / "missing-dir" / "x.tlog")
