"""The controller and the ESC emulator as DroneCAN nodes on udp_multicast, seen by an independent client.

The client here is written with dronecan's DSDL types and transport framing
over a plain python-can bus (none of the project's framing). Rates and
latencies are computed from the kernel's receive timestamps of the frames.
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import can
import dronecan
import numpy as np
import pytest
import yaml
from dronecan.transport import Frame, Transfer
from hil_helpers import bench_config, cosim, wait_for_raw_commands, wait_until_running
from typer.testing import CliRunner

from cosim.cli.app import app
from cosim.config.hil import load_hil_config
from cosim.hil.runtime import emulator_command

pytestmark = pytest.mark.slow

REPO = Path(__file__).resolve().parents[1]
NODE_STATUS_DTID = dronecan.uavcan.protocol.NodeStatus.default_dtid
GET_NODE_INFO = dronecan.uavcan.protocol.GetNodeInfo
ALLOCATION_DTID = dronecan.uavcan.protocol.dynamic_node_id.Allocation.default_dtid
CLIENT_NODE_ID = 100
#: The silent-ESC test's ``runtime.esc_timeout_s`` (above the 1 s NodeStatus period, with room for a loaded machine).
ESC_TIMEOUT_S = 2.0


def edit_config(path: Path, edit) -> tuple[Path, dict]:
    data = yaml.safe_load(path.read_text())
    edit(data)
    path.write_text(yaml.safe_dump(data))
    return path, data


def client_bus(data: dict) -> can.BusABC:
    bus = data["actuation"]["bus"]
    return can.Bus(interface="udp_multicast", channel=bus["channel"], **bus["options"])


def decode(messages: list[can.Message]) -> Transfer:
    transfer = Transfer()
    transfer.from_frames([Frame(message_id=m.arbitration_id, data=bytes(m.data)) for m in messages])
    return transfer


class IndependentClient:
    """Records NodeStatus and Allocation broadcasts, asks GetNodeInfo once of each node, times the answers."""

    def __init__(self, bus: can.BusABC) -> None:
        self.bus = bus
        self.status: dict[int, list[tuple[float, int]]] = {}
        self.allocations: list[tuple[int, int, int]] = []
        self.asked: dict[int, float] = {}
        self.answered: dict[int, tuple[float, str]] = {}
        self._partial: dict[int, list[can.Message]] = {}

    def _complete(self, m: can.Message) -> Transfer | None:
        """The transfer ``m`` completes (frames kept per identifier), or None."""
        if m.data[-1] & 0x80:  # start of transfer
            self._partial[m.arbitration_id] = []
        frames = self._partial.setdefault(m.arbitration_id, [])
        frames.append(m)
        return decode(frames) if m.data[-1] & 0x40 else None

    def handle(self, m: can.Message) -> None:
        aid = m.arbitration_id
        source = aid & 0x7F
        if aid & 0x80:  # a service frame: answers to our GetNodeInfo requests only
            if (aid >> 16) & 0xFF == GET_NODE_INFO.default_dtid and (aid >> 8) & 0x7F == CLIENT_NODE_ID \
                    and not aid & 0x8000 and (transfer := self._complete(m)) is not None:
                self.answered[source] = (m.timestamp, transfer.payload.name.decode())
            return
        dtid = (aid >> 8) & 0xFFFF
        if not source or dtid not in (NODE_STATUS_DTID, ALLOCATION_DTID):
            return
        transfer = self._complete(m)
        if transfer is None:
            return
        if dtid == NODE_STATUS_DTID:
            self.status.setdefault(source, []).append((m.timestamp, transfer.payload.mode))
        else:
            self.allocations.append((source, int(transfer.payload.node_id), len(transfer.payload.unique_id)))

    def ask(self, node_id: int, transfer_id: int) -> None:
        request = Transfer(payload=GET_NODE_INFO.Request(), source_node_id=CLIENT_NODE_ID, dest_node_id=node_id,
                           transfer_id=transfer_id, transfer_priority=30, service_not_message=True,
                           request_not_response=True)
        self.asked[node_id] = time.time()
        for frame in request.to_frames():
            self.bus.send(can.Message(arbitration_id=frame.message_id, data=bytes(frame.bytes), is_extended_id=True))

    def intervals(self, node_id: int) -> np.ndarray:
        stamps = [t for t, mode in self.status.get(node_id, []) if mode != 7]  # not the last (OFFLINE) one
        return np.diff(stamps)


def test_independent_client_sees_every_node_and_an_allocation(tmp_path):
    path, data = edit_config(bench_config(tmp_path), lambda d: (
        d["actuation"].update(node_id_allocation=True), d["emulator"].update(dynamic_node_id=True)))
    out = tmp_path / "nodes"
    bus = client_bus(data)
    client = IndependentClient(bus)
    try:
        proc = cosim("hil", str(path), "--duration", "6", "--out", str(out))
        deadline = time.monotonic() + 120
        while proc.poll() is None and time.monotonic() < deadline:
            message = bus.recv(timeout=0.05)
            if message is not None and message.is_extended_id and message.data:
                client.handle(message)
            for node_id in (10, 20):
                if node_id not in client.asked and len(client.status.get(node_id, [])) >= 2:
                    client.ask(node_id, transfer_id=node_id % 32)
        text, _ = proc.communicate(timeout=60)
    finally:
        bus.shutdown()
    assert proc.returncode == 0, text
    for node_id in (10, 11, 20, 21):  # the controller's nodes and the emulated ESC nodes
        intervals = client.intervals(node_id)
        assert len(intervals) >= 4, (node_id, client.status.get(node_id))
        assert np.all(np.abs(intervals - 1.0) <= 0.1), (node_id, intervals)  # 1 Hz +- 10 %
    for node_id, name in ((10, "org.dockcosim.controller.v1"), (20, "org.dockcosim.esc.v1")):
        answered_at, answered_name = client.answered[node_id]
        assert answered_name == name
        assert answered_at - client.asked[node_id] < 0.100, (node_id, answered_at - client.asked[node_id])
    # The ESCs started anonymous; the controller's allocation server (node 10) granted 20 and 21.
    assert {(10, 20, 16), (10, 21, 16)} <= set(client.allocations), client.allocations
    print("NodeStatus interval min/max [s]:", {n: (round(client.intervals(n).min(), 3), round(client.intervals(n).max(), 3))
                                               for n in (10, 11, 20, 21)},
          "GetNodeInfo answered in [ms]:", {n: round(1e3 * (client.answered[n][0] - client.asked[n]), 1) for n in (10, 20)})
    assert client.status[20][-1][1] == 0  # OPERATIONAL
    assert client.status[10][-1][1] == 7  # the last NodeStatus: OFFLINE


def start_emulator(hil_path: Path, tmp_path: Path) -> subprocess.Popen:
    hil, cfg = load_hil_config(hil_path)
    scenario_json = tmp_path / "scenario.json"
    scenario_json.write_text(json.dumps(cfg.model_dump(mode="json")))
    return subprocess.Popen(emulator_command(hil, cfg, scenario_json), cwd=REPO, stdout=subprocess.DEVNULL,
                            stderr=subprocess.STDOUT, env=dict(os.environ, PYTHONUNBUFFERED="1"))


def test_a_silent_esc_fires_the_watchdog_within_one_period(tmp_path):
    """The emulator (not a child of cosim hil here) is killed; the ESC-silence rule, not the state timeout, fires."""
    path, data = edit_config(bench_config(tmp_path, state_timeout_s=5.0, esc_timeout_s=ESC_TIMEOUT_S),
                             lambda d: d["emulator"].update(spawn=False))
    emulator = start_emulator(path, tmp_path)
    out = tmp_path / "silent"
    listener = client_bus(data)
    try:
        proc = cosim("hil", str(path), "--duration", "40", "--out", str(out))
        wait_until_running(out)
        wait_for_raw_commands(listener, node_id=10, count=20)  # the loop is running, the ESCs answering
        emulator.send_signal(signal.SIGKILL)
        text, _ = proc.communicate(timeout=60)
    finally:
        listener.shutdown()
        if emulator.poll() is None:
            emulator.kill()
        emulator.wait()
    assert proc.returncode == 3, text
    metrics = json.loads((out / "metrics.json").read_text())
    reason = metrics["stop_reason"]
    assert reason.startswith("ESC node 2") and f"runtime.esc_timeout_s = {ESC_TIMEOUT_S} s" in reason, reason
    node_id = int(reason.split()[2])
    what = "NodeStatus" if "no NodeStatus" in reason else "esc.Status"
    dtid = NODE_STATUS_DTID if what == "NodeStatus" else dronecan.uavcan.equipment.esc.Status.default_dtid
    frames = list(can.ASCReader(str(out / "can.asc")))
    last_heard = max(m.timestamp for m in frames if m.is_rx and m.arbitration_id & 0x7F == node_id
                     and (m.arbitration_id >> 8) & 0xFFFF == dtid)
    zero_sent = max(m.timestamp for m in frames if not m.is_rx and (m.arbitration_id >> 8) & 0xFFFF == 1030)
    period = 0.05
    print(f"watchdog: {reason}; zero command {zero_sent - last_heard:.3f} s after the last {what} heard")
    assert ESC_TIMEOUT_S <= zero_sent - last_heard <= ESC_TIMEOUT_S + period + 0.01, zero_sent - last_heard  # recorded
    assert ESC_TIMEOUT_S < float(reason.split(" for ")[1].split(" s")[0]) <= ESC_TIMEOUT_S + period
    assert metrics["zero_command_sent"]


CLASHING_NODES = """
import sys, time
from links.dronecan.bus import open_bus
from links.dronecan.stack import DroneCanNode
cfg = {"interface": "udp_multicast", "channel": sys.argv[1], "options": {"port": int(sys.argv[2])}}
buses = [open_bus(cfg), open_bus(cfg)]
nodes = [DroneCanNode(buses[0], "org.example.a", 42), DroneCanNode(buses[1], "org.example.b", 42)]
nodes[1].node.start_time_monotonic -= 300.0  # the second one booted five minutes earlier
print("up", flush=True)
end = time.monotonic() + float(sys.argv[3])
while time.monotonic() < end:
    for bus, node in zip(buses, nodes):
        while (m := bus.recv(0)) is not None:
            node.push(m)
        node.spin()
    time.sleep(0.01)
for bus in buses:
    bus.shutdown()
"""


def test_can_monitor_reports_a_node_id_clash(tmp_path):
    data = yaml.safe_load(bench_config(tmp_path).read_text())
    group, port = data["actuation"]["bus"]["channel"], data["actuation"]["bus"]["options"]["port"]
    env = dict(os.environ, PYTHONPATH=str(REPO))
    nodes = subprocess.Popen([sys.executable, "-c", CLASHING_NODES, group, str(port), "8"], cwd=REPO, env=env,
                             stdout=subprocess.PIPE, text=True)
    try:
        assert nodes.stdout.readline().strip() == "up"
        result = CliRunner().invoke(app, ["can", "monitor", "--interface", "udp_multicast", "--channel", group,
                                          "--option", f"port={port}", "--passive", "--duration", "4"])
        text = result.output
    finally:
        nodes.kill()
        nodes.wait()
    assert result.exit_code == 3, text
    assert "node-ID clash: two nodes use node ID 42" in text
    assert "uavcan.protocol.NodeStatus" in text  # the rates table


def test_dynamic_id_request_with_allocation_off_fails_before_any_command(tmp_path):
    path, _ = edit_config(bench_config(tmp_path), lambda d: d["emulator"].update(dynamic_node_id=True,
                                                                                 startup_timeout_s=5.0))
    out = tmp_path / "noalloc"
    result = CliRunner().invoke(app, ["hil", str(path), "--duration", "5", "--out", str(out)])
    text = result.output
    assert result.exit_code == 2, text
    assert "ESC node 20 (v1) sent no NodeStatus" in text and "actuation.node_id_allocation: true" in text
    log = (out / "hil.log").read_text()
    assert "dynamic node-ID request (unique ID" in log and "not answered: actuation.node_id_allocation is false" in log
    sent = [m for m in can.ASCReader(str(out / "can.asc")) if not m.is_rx]
    assert not any((m.arbitration_id >> 8) & 0xFFFF == 1030 for m in sent)  # no RawCommand went out
