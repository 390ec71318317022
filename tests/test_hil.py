"""HIL runtime: the udp_multicast bench with the emulator as a child process, watchdog, logs, bad input.

The bench test runs the product's own acceptance criterion (>= 99% of control
steps on time, ``runtime.required_on_time_fraction``) on the deadline
statistics the runtime records in metrics.json; it is the only timing
assertion here. The controller of ``bus_udp_multicast.yaml`` (the distributed MPC
on the ``fast`` backend) has step p99 ~14 ms against the 50 ms period on this
2-core machine, with ``runtime.realtime_priority`` granted.
"""

from __future__ import annotations

import json
import os
import signal
import time
from pathlib import Path

import can
import numpy as np
import pyarrow.parquet as pq
import pytest
import yaml
from dronecan.transport import Frame, Transfer
from hil_helpers import CONFIGS, bench_bus, bench_config, cosim, wait_for_raw_commands, wait_until_running
from typer.testing import CliRunner

from cosim.cli.app import app
from cosim.config.hil import load_hil_config
from cosim.errors import ConfigError
from cosim.hil.runtime import run_hil
from links.dronecan.esc import RAW_COMMAND_DTID
from links.errors import BusError
from links.mavlink.connection import free_ports

pytestmark = pytest.mark.slow  # the real-time loop, in a subprocess where signals and child processes are tested

def raw_commands_from_log(path: Path) -> dict[int, list[list[int]]]:
    """Every RawCommand the controller sent, decoded from the .asc log by dronecan's own parser."""
    out: dict[int, list[list[int]]] = {}
    for m in can.ASCReader(str(path)):
        if m.is_rx or (m.arbitration_id >> 8) & 0xFFFF != RAW_COMMAND_DTID:
            continue
        transfer = Transfer()
        transfer.from_frames([Frame(message_id=m.arbitration_id, data=bytes(m.data))])
        out.setdefault(transfer.source_node_id, []).append(list(transfer.payload.cmd))
    return out


def test_bench_udp_multicast_with_emulator_child(tmp_path):
    out = tmp_path / "bench"
    steps = 80  # (4 s of real time at 50 ms: every check below holds from the first seconds on)
    proc = cosim("hil", str(bench_config(tmp_path, paper_controller=True)), "--duration", str(steps * 0.05), "--out", str(out))
    text, _ = proc.communicate(timeout=120)
    assert proc.returncode == 0, text
    metrics = json.loads((out / "metrics.json").read_text())
    for key in ("deadline_misses", "period_jitter_ms_p99", "frames_sent"):
        assert key in metrics
    assert metrics["steps"] == steps and metrics["stop_reason"].startswith("completed")
    assert metrics["on_time_fraction"] >= metrics["required_on_time_fraction"] == 0.99, metrics["deadline_misses"]
    assert metrics["emulator_exit_code"] == 0 and metrics["zero_command_sent"]
    assert metrics["commands_sent"] == 2 * steps + 2  # one RawCommand per vehicle and step, plus the final zero command
    assert metrics["frames_sent"] == metrics["commands_sent"] + metrics["node_frames_sent"]  # + NodeStatus, ...
    # Independent decoder against what the allocator commanded, after quantization.
    ts = pq.read_table(out / "timeseries.parquet").to_pydict()
    sent = raw_commands_from_log(out / "can.asc")
    for node, vehicle in ((10, "v1"), (11, "v2")):
        commanded = np.column_stack([ts[f"{vehicle}.cmd{j}"] for j in range(1, 5)])
        expected = np.clip(np.rint(commanded * 8191), -8192, 8191).astype(int).tolist()
        assert sent[node][:-1] == expected
        assert sent[node][-1] == [0, 0, 0, 0]
    # The emulator (another process) decoded all of them and the vehicles moved under them.
    assert f"{2 * steps + 2} RawCommands decoded" in (out / "esc_emulator.log").read_text()
    assert ts["v1.N"][-1] != ts["v1.N"][0]
    assert (out / "vehicle_state.tlog").stat().st_size > 0
    # esc.Status came back from the emulator's ESC nodes and is in the log as received frames.
    assert metrics["esc_status_received"] > steps // 2
    assert any(m.is_rx and m.arbitration_id & 0x7F == 20 for m in can.ASCReader(str(out / "can.asc")))


def test_a_compilation_longer_than_the_esc_timeout_is_not_a_silent_esc(tmp_path, built_fmus, monkeypatch):
    """The solvers compile before the emulator starts: gcc on a cold cache (here a stand-in, 2.5 s against an
    ESC timeout of 1 s) is never counted as ESC nodes that went silent."""
    from cosim.negotiation.controller import Controller

    compile_for_real, compiled = Controller.ready, []

    def slow_compilation(self):  # (ready() is idempotent: only its first call compiles)
        if not compiled:
            time.sleep(2.5)
            compiled.append(True)
        compile_for_real(self)

    monkeypatch.setattr(Controller, "ready", slow_compilation)
    hil, cfg = load_hil_config(bench_config(tmp_path, esc_timeout_s=1.0, state_timeout_s=5.0), duration_s=1.0)
    paths = {model: versions[cfg.plant.fmi_version] for model, versions in built_fmus.items()}
    metrics = run_hil(hil, cfg, tmp_path / "out", paths)
    assert metrics["stop_reason"].startswith("completed") and not metrics["watchdog_fired"], metrics["stop_reason"]
    assert metrics["steps"] == 20 and metrics["emulator_exit_code"] == 0


def test_killed_emulator_fires_the_watchdog(tmp_path):
    out = tmp_path / "kill"
    config = bench_config(tmp_path)
    listener = bench_bus(config)
    try:
        proc = cosim("hil", str(config), "--duration", "60", "--out", str(out))
        log = out / "hil.log"
        pid = int(wait_until_running(out).split("spawned esc-emulator pid ")[1].split(":")[0])
        wait_for_raw_commands(listener, node_id=10, count=21)  # the loop ran past step 20
    finally:
        listener.shutdown()
    os.kill(pid, signal.SIGKILL)  # a real signal to the real child process
    text, _ = proc.communicate(timeout=60)
    assert proc.returncode == 3, text
    assert "WATCHDOG" in text and "esc-emulator" in text and "logs intact" in text
    metrics = json.loads((out / "metrics.json").read_text())
    assert metrics["watchdog_fired"] and metrics["zero_command_sent"]
    assert "killed by SIGKILL" in metrics["stop_reason"] or "no vehicle state" in metrics["stop_reason"]
    assert metrics["emulator_exit_code"] == -signal.SIGKILL
    assert 20 < metrics["steps"] < 1200
    sent = raw_commands_from_log(out / "can.asc")
    assert sent[10][-1] == [0, 0, 0, 0] and sent[11][-1] == [0, 0, 0, 0]
    assert len(sent[10]) == metrics["steps"] + 1
    assert pq.read_table(out / "timeseries.parquet").num_rows == metrics["steps"]
    assert "WATCHDOG" in log.read_text()


def test_sil_virtual_sigint_stops_with_zero_and_telemetry(tmp_path):
    """In-process virtual bus; telemetry read back by a pymavlink client; SIGINT -> zero command, exit 130."""
    from links.mavlink.endpoint import MAVLINK, MavlinkEndpoint

    (port,) = free_ports("127.0.0.1")
    data = yaml.safe_load((CONFIGS / "sil_virtual.yaml").read_text())
    data["telemetry"]["connection"] = f"udpout:127.0.0.1:{port}"
    data["runtime"]["max_consecutive_misses"] = 1000  # (the test is about the signal, not the machine's load)
    config = tmp_path / "sil.yaml"
    config.write_text(yaml.safe_dump(data))
    out = tmp_path / "sil"
    with MavlinkEndpoint(f"udpin:127.0.0.1:{port}", source_system=254) as gcs:
        proc = cosim("hil", str(config), "--duration", "30", "--out", str(out))
        seen: dict[tuple[int, str], object] = {}
        deadline = time.monotonic() + 60
        while time.monotonic() < deadline and len(seen) < 6:
            message = gcs.recv(["HEARTBEAT", "LOCAL_POSITION_NED", "ATTITUDE"], timeout_s=0.5)
            if message is not None:
                seen[(message.get_srcSystem(), message.get_type())] = message
        for _ in range(10):  # ten more telemetry periods of the running loop: commands sent, esc.Status back
            gcs.recv(["LOCAL_POSITION_NED"], timeout_s=5.0)
        proc.send_signal(signal.SIGINT)
        text, _ = proc.communicate(timeout=60)
    assert {s for s, _ in seen} == {1, 2} and len(seen) == 6, seen.keys()
    assert seen[(1, "HEARTBEAT")].type == MAVLINK.MAV_TYPE_SUBMARINE
    assert abs(seen[(1, "LOCAL_POSITION_NED")].x - 4.0) < 0.5 and abs(seen[(2, "LOCAL_POSITION_NED")].y + 2.0) < 0.5
    assert proc.returncode == 130, text
    metrics = json.loads((out / "metrics.json").read_text())
    assert metrics["stop_reason"] == "received SIGINT" and metrics["zero_command_sent"]
    assert metrics["esc_status_received"] > 0  # esc.Status came back on the bus
    sent = raw_commands_from_log(out / "can.asc")
    assert sent[10][-1] == [0, 0, 0, 0] and len(sent[10]) == metrics["steps"] + 1
    from pymavlink import mavutil

    tlog = mavutil.mavlink_connection(str(out / "telemetry.tlog"))
    assert tlog.recv_match(type="LOCAL_POSITION_NED") is not None


# ----------------------------------------------------------------- bad input
def test_shipped_hil_configs_validate():
    for name in ("sil_virtual", "bus_udp_multicast", "socketcan_can0"):
        hil, cfg = load_hil_config(CONFIGS / f"{name}.yaml")
        assert cfg.actuation.mode == "dronecan" and cfg.controller.backend == "fast"
    hil, cfg = load_hil_config(CONFIGS / "socketcan_can0.yaml")
    assert (cfg.actuation.bus.interface, cfg.actuation.bus.channel, cfg.actuation.bus.bitrate) == ("socketcan", "can0", 1_000_000)


def test_socketcan_can0_fails_clearly_before_any_command(tmp_path, built_fmus):
    hil, cfg = load_hil_config(CONFIGS / "socketcan_can0.yaml", duration_s=1.0)
    paths = {model: versions[cfg.plant.fmi_version] for model, versions in built_fmus.items()}
    with pytest.raises(BusError, match="can0"):
        run_hil(hil, cfg, tmp_path / "can0", paths)
    assert not (tmp_path / "can0" / "metrics.json").exists()
    assert "could not start" in (tmp_path / "can0" / "hil.log").read_text()


def test_unreachable_mavlink_endpoint_fails_before_any_command(tmp_path, built_fmus):
    data = yaml.safe_load((CONFIGS / "sil_virtual.yaml").read_text())
    data["telemetry"] = {"connection": f"tcp:127.0.0.1:{free_ports('127.0.0.1', kind='tcp')[0]}"}  # nobody listens
    config = tmp_path / "tcp.yaml"
    config.write_text(yaml.safe_dump(data))
    hil, cfg = load_hil_config(config, duration_s=1.0)
    paths = {model: versions[cfg.plant.fmi_version] for model, versions in built_fmus.items()}
    with pytest.raises(BusError, match="tcp:127.0.0.1"):
        run_hil(hil, cfg, tmp_path / "out", paths)
    assert list(can.ASCReader(str(tmp_path / "out" / "can.asc"))) == []  # nothing was sent


@pytest.mark.parametrize(
    "edit, message",
    [
        (lambda d: d["actuation"]["bus"].update(interface="nosuchcan"), "actuation.bus.interface"),
        (lambda d: d["actuation"]["bus"].pop("channel"), "needs a channel"),
        (lambda d: d["actuation"].update(esc_indices=[0, 1, 2]), "actuation.esc_indices"),
        (lambda d: d.update(telemetry={"connection": "udpout:no-such-host.invalid:14550"}), "telemetry.connection"),
        (lambda d: d.update(telemetry={"connection": "serial:/dev/ttyX"}), "telemetry.connection"),
        (lambda d: d["actuation"].update(mode="direct"), "actuation.mode"),
        (lambda d: d["emulator"].update(spawn=True) or d["actuation"]["bus"].update(interface="virtual"), "emulator.spawn"),
    ],
)
def test_bad_hil_config_is_rejected_with_the_field(tmp_path, edit, message):
    data = yaml.safe_load((CONFIGS / "bus_udp_multicast.yaml").read_text())
    edit(data)
    path = tmp_path / "bad.yaml"
    path.write_text(yaml.safe_dump(data))
    with pytest.raises(ConfigError, match=message.replace(".", r"\.")):
        load_hil_config(path)


def test_cli_reports_bad_config_without_running(tmp_path):
    path = tmp_path / "bad.yaml"
    path.write_text("scenario: docking\nactuation: {mode: dronecan, bus: {interface: nosuchcan}}\n")
    result = CliRunner().invoke(app, ["hil", str(path), "--out", str(tmp_path / "out")])
    assert result.exit_code == 2 and "nosuchcan" in result.output
    assert not (tmp_path / "out").exists()


def test_hil_mavlink_manual_control_path(tmp_path, built_fmus):
    """ArduSub path in real time: MANUAL_CONTROL out (logged as .tlog), decoded on the plant side, neutral at the end."""
    from pymavlink import mavutil

    (base,) = free_ports("127.0.0.1")
    config = tmp_path / "mav.yaml"
    config.write_text(yaml.safe_dump({
        "scenario": "docking", "overrides": ["controller.mode=centralized", "controller.backend=ipopt", "controller.N=5"], "duration_s": 1.5,
        "actuation": {"mode": "mavlink", "mavlink": {"base_port": base}}, "runtime": {"realtime_priority": 10},
    }))
    hil, cfg = load_hil_config(config)
    paths = {model: versions[cfg.plant.fmi_version] for model, versions in built_fmus.items()}
    if free_ports("127.0.0.1")[0] in (base, base + 1):  # pragma: no cover - port reuse race
        pytest.skip("port race")
    metrics = run_hil(hil, cfg, tmp_path / "mav", paths)
    assert metrics["steps"] == 30 and metrics["zero_command_sent"]
    assert metrics["manual_control_decoded"] >= 2 * 29  # every command but the final neutral reached the plant
    ts = pq.read_table(tmp_path / "mav" / "timeseries.parquet").to_pydict()
    log = mavutil.mavlink_connection(str(tmp_path / "mav" / metrics["logs"]["command_tlogs"][0]))
    sent = []
    while (m := log.recv_match(type="MANUAL_CONTROL")) is not None:
        sent.append(m)
    assert len(sent) == 31 and all(m.z == 500 for m in sent)
    assert (sent[-1].x, sent[-1].y, sent[-1].r) == (0, 0, 0)
    expected_x = np.rint(np.clip(np.array(ts["v1.tau_X"]) / 5.0, -1, 1) * 1000).astype(int).tolist()
    assert [m.x for m in sent[:-1]] == expected_x


def test_esc_emulator_rejects_unknown_interface(tmp_path):
    result = CliRunner().invoke(app, ["esc-emulator", "--interface", "nosuchcan", "--channel", "x", "--duration", "1"])
    assert result.exit_code == 2 and "nosuchcan" in result.output and "interface" in result.output


def test_bus_error_mid_run_fires_the_watchdog(tmp_path, built_fmus, monkeypatch):
    from links.dronecan import esc as dronecan_esc

    original = dronecan_esc.RawCommandSender._send_cmd
    calls = {"n": 0}

    def flaky(self, cmd):
        calls["n"] += 1
        if calls["n"] == 21:  # step 10, v1: the bus refuses a frame once (e.g. bus-off); the zero command gets through
            raise BusError("RawCommand send failed on virtual: bus-off")
        return original(self, cmd)

    monkeypatch.setattr(dronecan_esc.RawCommandSender, "_send_cmd", flaky)
    hil, cfg = load_hil_config(CONFIGS / "sil_virtual.yaml", duration_s=5.0)
    hil = hil.model_copy(update={"telemetry": None})
    paths = {model: versions[cfg.plant.fmi_version] for model, versions in built_fmus.items()}
    metrics = run_hil(hil, cfg, tmp_path / "buserr", paths)
    assert metrics["watchdog_fired"] and metrics["stop_reason"].startswith("bus error at t = 0.50 s")
    assert "bus-off" in metrics["stop_reason"] and metrics["steps"] == 10
    log = (tmp_path / "buserr" / "hil.log").read_text()
    assert "WATCHDOG: bus error" in log
    assert metrics["zero_command_sent"] and "zero-thrust RawCommand sent" in log
