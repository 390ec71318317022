"""Helpers shared by the HIL tests: the bench config on private ports, and running ``cosim`` in a subprocess."""

from __future__ import annotations

import subprocess
import sys
import time
import uuid
from pathlib import Path

import yaml

from links.mavlink.connection import free_ports

REPO = Path(__file__).resolve().parents[1]
CONFIGS = REPO / "hil_configs"


def bench_config(tmp_path: Path, **runtime) -> Path:
    """bus_udp_multicast.yaml on a private multicast port and state port."""
    data = yaml.safe_load((CONFIGS / "bus_udp_multicast.yaml").read_text())
    data["actuation"]["bus"]["options"] = {"port": 40000 + uuid.uuid4().int % 20000}
    data["emulator"]["state_port"] = free_ports("127.0.0.1")[0]
    data["runtime"].update(runtime)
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
        time.sleep(0.2)
    raise AssertionError(f"the HIL run never started; {log}:\n{log.read_text() if log.exists() else '(none)'}")
