"""ArduSub over MAVLink: the ground-station side, the autopilot emulator, and a HIL run against it.

The protocol tests use real UDP sockets on 127.0.0.1 and injected clocks for
every timeout; the HIL tests (slow) run ``cosim hil`` against ``cosim
autopilot-emulator`` (an emulator of ArduSub's MAVLink behaviour, not ArduSub).
"""

from __future__ import annotations

import json
import signal
import threading
import time
from pathlib import Path

import numpy as np
import pyarrow.parquet as pq
import pytest
import yaml
from hil_helpers import CONFIGS, LIGHT_CONTROLLER, cosim, wait_until_running
from pymavlink import mavutil

from cosim.config.hil import load_hil_config
from cosim.errors import ConfigError
from cosim.hil.runtime import run_hil
from links.errors import BusError
from links.mavlink.ardusub import (
    ARM_DISARM,
    MODE_MANUAL,
    ArduSubEmulator,
    ArduSubLink,
    ArduSubParameters,
)
from links.mavlink.connection import SerialAddress, free_ports, parse_connection
from links.mavlink.endpoint import MAVLINK, MavlinkEndpoint


class FakeClock:
    def __init__(self) -> None:
        self.now = 1000.0

    def __call__(self) -> float:
        return self.now


@pytest.fixture
def pair():
    """A ground station (system 255, udpin) and a vehicle (system 1, udpout) on one loopback port."""
    (port,) = free_ports("127.0.0.1")
    gcs = MavlinkEndpoint(f"udpin:127.0.0.1:{port}", source_system=255)
    vehicle = MavlinkEndpoint(f"udpout:127.0.0.1:{port}", source_system=1)
    yield gcs, vehicle
    gcs.close()
    vehicle.close()


def deliver(autopilot: ArduSubEmulator, count: int) -> None:
    """Hand the autopilot the next ``count`` messages sent to it, waiting for each (bounded)."""
    for _ in range(count):
        message = autopilot.endpoint.recv(timeout_s=2.0)
        assert message is not None, "a message sent over loopback never arrived"
        autopilot.handle(message)


def received(endpoint: MavlinkEndpoint, kind, timeout_s: float = 1.0) -> list:
    """Every message of ``kind`` (a name or a list) that arrives within ``timeout_s`` of the last one."""
    out = []
    while (message := endpoint.recv(kind, timeout_s=timeout_s if not out else 0.05)) is not None:
        out.append(message)
    return out


# ------------------------------------------------------------ connection strings
def test_serial_connection_strings_as_mavutil_takes_them() -> None:
    assert parse_connection("/dev/ttyACM0,115200") == SerialAddress("/dev/ttyACM0", 115200)
    assert parse_connection("/dev/ttyUSB1") == SerialAddress("/dev/ttyUSB1", 115200)
    assert parse_connection("COM3,57600").connection_string == "COM3,57600"
    assert parse_connection("udpin:0.0.0.0:14550").connection_string == "udpin:0.0.0.0:14550"
    with pytest.raises(BusError, match="baud rate 'fast'"):
        parse_connection("/dev/ttyACM0,fast")


def test_a_serial_device_that_does_not_exist_fails_before_anything_is_opened(tmp_path) -> None:
    with pytest.raises(BusError, match=r"serial device /dev/ttyACM97 does not exist"):
        MavlinkEndpoint("/dev/ttyACM97,115200", tlog_path=tmp_path / "x.tlog")
    assert not (tmp_path / "x.tlog").exists()


@pytest.mark.parametrize(
    "autopilots, message",
    [
        ({"v1": "/dev/ttyACM0,fast", "v2": "udpin:127.0.0.1:14552"}, r"actuation\.mavlink\.autopilots.*baud rate"),
        ({"v1": "udpin:127.0.0.1:14551"}, r"actuation\.mavlink\.autopilots: expected one connection for each vehicle"),
        ({"v1": "udpin:127.0.0.1:14551", "v2": "udpin:127.0.0.1:14551"}, "its own autopilot connection"),
    ],
)
def test_bad_autopilot_config_names_the_field(tmp_path, autopilots, message) -> None:
    data = yaml.safe_load((CONFIGS / "ardusub_emulated.yaml").read_text())
    data["actuation"]["mavlink"]["autopilots"] = autopilots
    path = tmp_path / "bad.yaml"
    path.write_text(yaml.safe_dump(data))
    with pytest.raises(ConfigError, match=message):
        load_hil_config(path)


# ------------------------------------------------------------ the emulator's behaviour
def test_emulator_arming_check_modes_and_pilot_input(pair) -> None:
    gcs, vehicle = pair
    clock = FakeClock()
    autopilot = ArduSubEmulator(vehicle, ArduSubParameters(), clock=clock)
    autopilot.send_due(0, np.zeros(6))  # first HEARTBEAT: the udpin side learns the peer
    assert received(gcs, "HEARTBEAT")[0].custom_mode == 0  # boots in STABILIZE
    arm = gcs.mav.command_long_encode(1, 1, ARM_DISARM, 0, 1, 0, 0, 0, 0, 0, 0)
    gcs.send(arm)
    deliver(autopilot, 1)
    assert not autopilot.armed  # pre-arm check: no GCS heartbeat yet
    refusal = received(gcs, ["STATUSTEXT", "COMMAND_ACK"])
    assert [m.get_type() for m in refusal] == ["STATUSTEXT", "COMMAND_ACK"]
    assert refusal[0].text == "PreArm: no GCS heartbeat" and refusal[1].result == MAVLINK.MAV_RESULT_FAILED
    gcs.send_gcs_heartbeat()
    gcs.send(gcs.mav.set_mode_encode(1, MAVLINK.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, 42))  # not an ArduSub mode
    gcs.send(arm)
    gcs.send_manual_control([0.5, 0.0, 0.0], target_system=1)
    deliver(autopilot, 4)
    assert autopilot.armed and autopilot.mode == 0
    assert np.all(autopilot.pilot_axes() == 0)  # armed, but STABILIZE: the emulator holds neutral
    gcs.send(gcs.mav.set_mode_encode(1, MAVLINK.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, MODE_MANUAL))
    gcs.send_manual_control([0.5, -0.25, 1.0], target_system=1)
    deliver(autopilot, 2)
    np.testing.assert_allclose(autopilot.pilot_axes(), [0.5, -0.25, 1.0])
    vehicle_port = vehicle._connection.port.getsockname()[1]  # the autopilot's own socket
    with MavlinkEndpoint(f"udpout:127.0.0.1:{vehicle_port}", source_system=200) as other:
        other.send_manual_control([-1.0, -1.0, -1.0], target_system=1)  # not SYSID_MYGCS: ignored
        deliver(autopilot, 1)
    np.testing.assert_allclose(autopilot.pilot_axes(), [0.5, -0.25, 1.0])
    assert "Unknown mode 42" in [m.text for m in received(gcs, "STATUSTEXT")]


def test_emulator_pilot_input_failsafe_disarms_after_fs_pilot_timeout(pair) -> None:
    gcs, vehicle = pair
    clock = FakeClock()
    autopilot = ArduSubEmulator(vehicle, ArduSubParameters(fs_pilot_timeout_s=1.0, fs_gcs_timeout_s=100.0), clock=clock)
    autopilot.send_due(0, np.zeros(6))
    gcs.recv("HEARTBEAT", timeout_s=1.0)
    gcs.send_gcs_heartbeat()
    gcs.send(gcs.mav.set_mode_encode(1, MAVLINK.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, MODE_MANUAL))
    gcs.send(gcs.mav.command_long_encode(1, 1, ARM_DISARM, 0, 1, 0, 0, 0, 0, 0, 0))
    deliver(autopilot, 3)
    assert autopilot.armed
    clock.now += 0.99
    autopilot.check_failsafes()
    assert autopilot.armed  # no MANUAL_CONTROL since arming, but not yet FS_PILOT_TIMEOUT
    clock.now += 0.02
    autopilot.check_failsafes()
    assert not autopilot.armed and autopilot.pilot_failsafe
    assert any("pilot-input failsafe" in e for e in autopilot.events)
    assert "Lost manual control" in [m.text for m in received(gcs, "STATUSTEXT")]
    autopilot.send_due(0, np.zeros(6))
    heartbeats = received(gcs, "HEARTBEAT")
    assert not heartbeats[-1].base_mode & MAVLINK.MAV_MODE_FLAG_SAFETY_ARMED


def serve(autopilot: ArduSubEmulator, stop: threading.Event) -> None:
    while not stop.is_set():
        autopilot.poll()
        autopilot.send_due(0, np.array([1.0, 2.0, 0.5, 0.1, 0.0, 0.0]))
        time.sleep(0.005)


def test_ground_station_sequence_against_the_emulator(pair) -> None:
    gcs, vehicle = pair
    autopilot = ArduSubEmulator(vehicle, ArduSubParameters(stream_rate_hz=2.0))
    stop = threading.Event()
    thread = threading.Thread(target=serve, args=(autopilot, stop), daemon=True)
    thread.start()
    log: list[str] = []
    link = ArduSubLink(gcs, "v1", log.append)
    try:
        link.wait_heartbeat(5.0)
        assert link.target_system == 1 and link.mode == 0 and not link.armed
        with pytest.raises(BusError, match="refused to arm .*FAILED.*PreArm: no GCS heartbeat"):
            link.arm(2.0)
        link.send_gcs_heartbeat()
        link.request_streams(50.0)
        link.set_mode(MODE_MANUAL, 2.0)
        link.arm(2.0)
        assert link.armed and link.mode == MODE_MANUAL
        link.send_axes(np.array([0.3, 0.0, -0.2]))
        deadline = time.monotonic() + 2.0
        while time.monotonic() < deadline and not np.allclose(autopilot.pilot_axes(), [0.3, 0.0, -0.2]):
            time.sleep(0.01)
        np.testing.assert_allclose(autopilot.pilot_axes(), [0.3, 0.0, -0.2])
        link.poll(0.1)
        np.testing.assert_allclose(link.state()[:3], [1.0, 2.0, 0.5], atol=1e-6)  # from its own messages
        assert link.disarm()
        assert not autopilot.armed and np.all(autopilot.pilot_axes() == 0)
    finally:
        stop.set()
        thread.join()


def test_no_heartbeat_is_a_timeout_naming_the_connection(pair) -> None:
    gcs, _ = pair
    clock = FakeClock()
    ticking = lambda: setattr(clock, "now", clock.now + 0.5) or clock.now  # noqa: E731 - each look advances
    link = ArduSubLink(gcs, "v1", clock=ticking)
    with pytest.raises(BusError, match=rf"v1: no HEARTBEAT from an autopilot on '{gcs.connection_string}' within 2 s"):
        link.wait_heartbeat(2.0)
    assert gcs.messages_sent == 0  # nothing was sent


# ------------------------------------------------------------ HIL against the emulator
def ardusub_config(tmp_path: Path, **mavlink) -> tuple[Path, dict]:
    data = yaml.safe_load((CONFIGS / "ardusub_emulated.yaml").read_text())
    ports = free_ports("127.0.0.1", 2)
    data["actuation"]["mavlink"]["autopilots"] = {"v1": f"udpin:127.0.0.1:{ports[0]}", "v2": f"udpin:127.0.0.1:{ports[1]}"}
    data["actuation"]["mavlink"].update(mavlink)
    data["overrides"] = [*data.get("overrides", []), *LIGHT_CONTROLLER]
    path = tmp_path / "ardusub.yaml"
    path.write_text(yaml.safe_dump(data))
    return path, data


def tlog_messages(path: Path) -> list:
    log = mavutil.mavlink_connection(str(path))
    out = []
    while (message := log.recv_match()) is not None:
        out.append(message)
    return out


@pytest.mark.slow
def test_hil_against_the_autopilot_emulator_arm_manual_dock_disarm_on_sigint(tmp_path) -> None:
    path, _ = ardusub_config(tmp_path)
    out = tmp_path / "ardusub"
    proc = cosim("hil", str(path), "--duration", "60", "--out", str(out))
    wait_until_running(out)
    time.sleep(3.0)
    proc.send_signal(signal.SIGINT)
    text, _ = proc.communicate(timeout=60)
    assert proc.returncode == 130, text
    metrics = json.loads((out / "metrics.json").read_text())
    assert metrics["stop_reason"] == "received SIGINT" and metrics["zero_command_sent"]
    assert metrics["disarm_acknowledged"] == {"v1": True, "v2": True}
    ts = pq.read_table(out / "timeseries.parquet").to_pydict()
    gap = [np.hypot(ts["v1.N"][k] - ts["v2.N"][k], ts["v1.E"][k] - ts["v2.E"][k]) for k in (0, -1)]
    assert gap[1] < gap[0] - 0.3  # the docking run: the vehicles close in, under MANUAL_CONTROL
    for system, name in ((1, "v1"), (2, "v2")):
        messages = tlog_messages(out / f"commands_{name}.tlog")
        kinds = [m.get_type() for m in messages]
        set_mode = next(m for m in messages if m.get_type() == "SET_MODE")
        assert set_mode.custom_mode == MODE_MANUAL and set_mode.target_system == system
        commands = [(m.command, m.param1) for m in messages if m.get_type() == "COMMAND_LONG" and m.command == ARM_DISARM]
        assert commands == [(ARM_DISARM, 1.0), (ARM_DISARM, 0.0)]  # armed once, disarmed on SIGINT
        autopilot = [m for m in messages if m.get_type() == "HEARTBEAT" and m.get_srcSystem() == system]
        armed = [bool(m.base_mode & MAVLINK.MAV_MODE_FLAG_SAFETY_ARMED) for m in autopilot]
        assert True in armed and armed[-1] is False and autopilot[-1].custom_mode == MODE_MANUAL
        manual = [m for m in messages if m.get_type() == "MANUAL_CONTROL"]
        assert len(manual) >= metrics["steps"] and (manual[-1].x, manual[-1].y, manual[-1].r, manual[-1].z) == (0, 0, 0, 500)
        arm_at = next(i for i, m in enumerate(messages) if m.get_type() == "COMMAND_LONG" and m.command == ARM_DISARM)
        assert kinds.index("SET_MODE") < arm_at < kinds.index("MANUAL_CONTROL")  # MANUAL, armed, then commanded
        stamps = np.array([m._timestamp for m in manual[:-2]])
        assert np.median(np.diff(stamps)) == pytest.approx(0.05, abs=0.005)  # at the control rate


@pytest.mark.slow
def test_hil_with_an_autopilot_that_never_sends_a_heartbeat(tmp_path, fmu_paths) -> None:
    path, data = ardusub_config(tmp_path, heartbeat_timeout_s=0.5)
    data["emulator"]["spawn"] = False
    path.write_text(yaml.safe_dump(data))
    hil, cfg = load_hil_config(path, duration_s=1.0)
    connection = data["actuation"]["mavlink"]["autopilots"]["v1"]
    with pytest.raises(BusError, match=f"v1: no HEARTBEAT from an autopilot on '{connection}' within 0.5 s"):
        run_hil(hil, cfg, tmp_path / "silent", fmu_paths)
    assert [m for m in tlog_messages(tmp_path / "silent" / "commands_v1.tlog")] == []  # nothing sent


def test_shipped_ardusub_configs_validate() -> None:
    for name in ("ardusub_emulated", "ardusub_bluerov2"):
        hil, cfg = load_hil_config(CONFIGS / f"{name}.yaml")
        assert cfg.actuation.mode == "mavlink" and set(cfg.actuation.mavlink.autopilots) == {"v1", "v2"}
