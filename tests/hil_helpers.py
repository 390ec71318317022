"""Helpers shared by the HIL tests: the bench config on private ports, ``cosim`` in a subprocess, waits on events.

The bench config takes its timing from the test, not from the production defaults:
``runtime.bus_check_s`` (the listen-only node-ID check before the controller's
nodes go live, 2 s on a real bus) is :data:`BUS_CHECK_S` unless a test asks otherwise;
no test here has a clash on its private port.

The controller is a light one (:data:`LIGHT_CONTROLLER`: a horizon of 10, 3 rounds) unless a test asks for the
file's own, the paper's distributed MPC: these tests are about the bench's plumbing (frames, nodes, watchdogs,
signals), and the one that checks the paper's controller keeps its period asks for it.
"""

from __future__ import annotations

import subprocess
import sys
import time
import uuid
from pathlib import Path

import can
import yaml

from links.dronecan.esc import RAW_COMMAND_DTID
from links.mavlink.connection import free_ports

REPO = Path(__file__).resolve().parents[1]
CONFIGS = REPO / "hil_configs"
#: ``runtime.bus_check_s`` of the tests' bench configs [s].
BUS_CHECK_S = 0.3
#: Overrides of the tests' bench controller: its shape is compiled once, and its steps leave the machine idle.
LIGHT_CONTROLLER = ("controller.N=10", "controller.L=3")


def bench_config(tmp_path: Path, paper_controller: bool = False, **runtime) -> Path:
    """bus_udp_multicast.yaml on a private multicast port and state port, ``runtime`` fields over the file's.

    ``runtime.bus_check_s`` is :data:`BUS_CHECK_S` unless given; the controller is
    :data:`LIGHT_CONTROLLER` unless ``paper_controller``.
    """
    data = yaml.safe_load((CONFIGS / "bus_udp_multicast.yaml").read_text())
    if not paper_controller:
        data["overrides"] = [*data.get("overrides", []), *LIGHT_CONTROLLER]
    data["actuation"]["bus"]["options"] = {"port": 40000 + uuid.uuid4().int % 20000}
    data["emulator"]["state_port"] = free_ports("127.0.0.1")[0]
    data["runtime"].update({"bus_check_s": BUS_CHECK_S, **runtime})
    path = tmp_path / "bench.yaml"
    path.write_text(yaml.safe_dump(data))
    return path


def cosim(*args: str, **kw) -> subprocess.Popen:
    """``python -m cosim.cli ARGS`` from the repository root, output (both streams) in one text pipe."""
    return subprocess.Popen([sys.executable, "-m", "cosim.cli", *args], cwd=REPO, stdout=subprocess.PIPE,
                            stderr=subprocess.STDOUT, text=True, **kw)


def wait_until_running(out_dir: Path, timeout_s: float = 90.0, marker: str = "running") -> str:
    """Poll ``out_dir/hil.log`` until ``marker`` is in it (bounded); return the log's text.

    A remote plant logs ``running`` once its first state arrived; an in-process
    one starts its loop right after logging its ``warm-up`` step.
    """
    log = out_dir / "hil.log"
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        text = log.read_text() if log.exists() else ""
        if marker in text:
            return text
        time.sleep(0.05)
    raise AssertionError(f"the HIL run never started; {log}:\n{log.read_text() if log.exists() else '(none)'}")


def bench_bus(config: Path) -> can.BusABC:
    """A python-can bus of our own on the bench config's udp_multicast group (an independent listener)."""
    bus = yaml.safe_load(config.read_text())["actuation"]["bus"]
    return can.Bus(interface="udp_multicast", channel=bus["channel"], **bus["options"])


def wait_for_raw_commands(bus: can.BusABC, node_id: int, count: int, timeout_s: float = 60.0) -> None:
    """Read ``bus`` until ``count`` RawCommand transfers from ``node_id`` went by (bounded): the loop is that far."""
    seen = 0
    deadline = time.monotonic() + timeout_s
    while seen < count:
        if time.monotonic() > deadline:
            raise AssertionError(f"only {seen} of {count} RawCommands from node {node_id} within {timeout_s} s")
        m = bus.recv(timeout=0.1)
        if m is not None and m.is_extended_id and m.data and m.arbitration_id & 0x7F == node_id \
                and (m.arbitration_id >> 8) & 0xFFFF == RAW_COMMAND_DTID and m.data[-1] & 0x80:
            seen += 1
