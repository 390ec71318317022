"""Senders that take over (issue 23, B8-B9): a foreign autopilot is never adopted; HIL claims are machine-wide.

B8: a fake autopilot (a real pymavlink peer on a loopback UDP port) with
another system id heartbeats and acknowledges every command on the vehicle's
port; the vehicle's side must refuse it and never arm or drive it.
B9: two claims of one resource collide whatever ``$TMPDIR`` each process has,
and across users.
"""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest

from cosim.errors import ConfigError
from cosim.hil.isolation import ResourceClaim
from cosim.ownership import LockHeld, MachineClaim

HOLD = ("import sys; from cosim.hil.isolation import ResourceClaim; "
        "c = ResourceClaim(sys.argv[1:]); c.acquire(); print('held', flush=True); sys.stdin.read()")
TRY = ("import sys; from cosim.hil.isolation import ResourceClaim; from cosim.errors import ConfigError\n"
       "try:\n    ResourceClaim(sys.argv[1:]).acquire(); print('acquired')\n"
       "except ConfigError as exc:\n    print('refused:', exc)\n")
RESOURCE = "udp_multicast 239.74.163.2:43999"


def _env(tmpdir: Path) -> dict:
    tmpdir.mkdir(parents=True, exist_ok=True)
    return {**os.environ, "TMPDIR": str(tmpdir)}


def test_two_claims_with_different_tmpdirs_collide(tmp_path):
    holder = subprocess.Popen([sys.executable, "-c", HOLD, RESOURCE], stdin=subprocess.PIPE, stdout=subprocess.PIPE,
                              text=True, env=_env(tmp_path / "a"))
    try:
        assert holder.stdout.readline().strip() == "held"
        second = subprocess.run([sys.executable, "-c", TRY, RESOURCE], capture_output=True, text=True,
                                env=_env(tmp_path / "b"), timeout=60)
        assert second.stdout.startswith("refused:"), second.stdout + second.stderr
        assert f"pid {holder.pid}" in second.stdout and RESOURCE in second.stdout
    finally:
        holder.stdin.close()
        holder.wait(timeout=30)
    with ResourceClaim([RESOURCE]):  # freed when its holder ended
        pass


@pytest.mark.skipif(os.getuid() != 0, reason="needs root to run a claimant as another user")
def test_a_claim_is_seen_by_another_user(tmp_path):
    with ResourceClaim([RESOURCE]):
        try:
            other = subprocess.run([sys.executable, "-c", TRY, RESOURCE], capture_output=True, text=True, timeout=60,
                                   env={**_env(tmp_path / "nobody"), "HOME": str(tmp_path)}, user=65534, group=65534,
                                   cwd="/")
        except PermissionError:
            pytest.skip("the other user cannot run this interpreter")
        if "ModuleNotFoundError" in other.stderr or "PermissionError" in other.stderr:
            pytest.skip("the other user cannot read this checkout")
        assert other.stdout.startswith("refused:"), other.stdout + other.stderr


def test_a_claim_in_one_process_is_exclusive_and_released():
    first = MachineClaim("test resource").acquire()
    try:
        with pytest.raises(LockHeld, match=rf"test resource is claimed by another process \(pid {os.getpid()}\)"):
            MachineClaim("test resource").acquire()
    finally:
        first.release()
    MachineClaim("test resource").acquire().release()


def test_a_held_resource_is_a_config_error_and_nothing_stays_claimed():
    with ResourceClaim(["r-free", RESOURCE]):
        with pytest.raises(ConfigError, match="in use by another run"):
            ResourceClaim(["r-other", RESOURCE]).acquire()
        MachineClaim("hil r-other").acquire().release()  # all or none: r-other was let go


# -- B8: a foreign autopilot on the vehicle's port --------------------------------------

import threading  # noqa: E402
import time  # noqa: E402

import numpy as np  # noqa: E402

from cosim.config.actuation import MavlinkActuation  # noqa: E402
from links.errors import BusError, LinkConfigError  # noqa: E402
from links.mavlink.ardusub import MODE_MANUAL, ArduSubEmulator, ArduSubLink, ArduSubParameters  # noqa: E402
from links.mavlink.connection import free_ports  # noqa: E402
from links.mavlink.endpoint import MAVLINK, MavlinkEndpoint  # noqa: E402

ARMED = MAVLINK.MAV_MODE_FLAG_SAFETY_ARMED | MAVLINK.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED


class FakeAutopilot:
    """A hostile autopilot (system 9) on the vehicle's port: it heartbeats armed in MANUAL and acknowledges everything."""

    def __init__(self, port: int, system: int = 9) -> None:
        self.endpoint = MavlinkEndpoint(f"udpout:127.0.0.1:{port}", source_system=system)
        self.targeted: list[tuple[str, int]] = []  # (message, target system) of every command it received
        self.heartbeats = 0
        self.first_heartbeat = threading.Event()
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._serve, daemon=True)

    def _serve(self) -> None:
        while not self._stop.is_set():
            self.endpoint.send(self.endpoint.mav.heartbeat_encode(
                MAVLINK.MAV_TYPE_SUBMARINE, MAVLINK.MAV_AUTOPILOT_ARDUPILOTMEGA, ARMED, MODE_MANUAL, MAVLINK.MAV_STATE_ACTIVE))
            self.heartbeats += 1
            self.first_heartbeat.set()
            while (message := self.endpoint.recv(timeout_s=0.02)) is not None:
                kind = message.get_type()
                if kind in ("COMMAND_LONG", "SET_MODE"):
                    self.targeted.append((kind, message.target_system))
                    command = message.command if kind == "COMMAND_LONG" else MAVLINK.MAVLINK_MSG_ID_SET_MODE
                    self.endpoint.send(self.endpoint.mav.command_ack_encode(command, MAVLINK.MAV_RESULT_ACCEPTED))
                elif kind == "MANUAL_CONTROL":
                    self.targeted.append((kind, message.target))

    def __enter__(self) -> FakeAutopilot:
        self._thread.start()
        assert self.first_heartbeat.wait(5.0)
        return self

    def __exit__(self, *exc) -> None:
        self._stop.set()
        self._thread.join(timeout=5.0)
        self.endpoint.close()


@pytest.fixture
def gcs_port():
    (port,) = free_ports("127.0.0.1")
    gcs = MavlinkEndpoint(f"udpin:127.0.0.1:{port}", source_system=255)
    yield gcs, port
    gcs.close()


def test_a_foreign_autopilot_alone_is_refused_and_nothing_is_sent_to_it(gcs_port):
    gcs, port = gcs_port
    log: list[str] = []
    looks = iter(range(10**6))
    link = ArduSubLink(gcs, "v1", log.append, clock=lambda: 0.1 * next(looks), system_id=1)
    with FakeAutopilot(port):
        with pytest.raises(BusError, match=r"v1: no HEARTBEAT from autopilot system 1 .*heard only system 9 component 1, "
                                           r"which is refused"):
            link.wait_heartbeat(3.0)
    assert gcs.messages_sent == 0 and link.target_system is None and not link.armed
    assert any("ignoring autopilot system 9" in line for line in log)
    with pytest.raises(BusError, match="nothing is sent before it"):
        link.arm(1.0)
    assert gcs.messages_sent == 0


def serve(autopilot: ArduSubEmulator, stop: threading.Event) -> None:
    while not stop.is_set():
        autopilot.poll()
        autopilot.send_due(0, np.array([1.0, 2.0, 0.5, 0.1, 0.0, 0.0]))
        time.sleep(0.005)


def test_beside_a_foreign_autopilot_only_the_bound_vehicle_is_armed_and_driven(gcs_port):
    gcs, port = gcs_port
    vehicle = MavlinkEndpoint(f"udpout:127.0.0.1:{port}", source_system=1)
    real = ArduSubEmulator(vehicle, ArduSubParameters(stream_rate_hz=20.0))
    stop = threading.Event()
    thread = threading.Thread(target=serve, args=(real, stop), daemon=True)
    log: list[str] = []
    link = ArduSubLink(gcs, "v1", log.append, system_id=1)
    try:
        with FakeAutopilot(port) as fake:
            while not link.foreign_heartbeats:  # the fake is heard first: it is not adopted
                link.poll(timeout_s=0.05)
            assert link.target_system is None and not link.armed  # its "armed" HEARTBEAT says nothing about v1
            thread.start()
            link.wait_heartbeat(5.0)
            assert link.target_system == 1 and not link.armed
            link.send_gcs_heartbeat()
            link.set_mode(MODE_MANUAL, 3.0)
            link.arm(3.0)
            link.send_axes(np.array([0.4, 0.0, 0.0]))
            deadline = time.monotonic() + 3.0
            while not np.allclose(real.pilot_axes(), [0.4, 0.0, 0.0]) and time.monotonic() < deadline:
                time.sleep(0.01)
            assert real.armed and np.allclose(real.pilot_axes(), [0.4, 0.0, 0.0])
            assert link.disarm() and not real.armed
        assert fake.targeted and all(target == 1 for _, target in fake.targeted)  # it overheard; nothing was for it
        assert (9, 1) in link.foreign_heartbeats
        assert sum("ignoring autopilot system 9" in line for line in log) == 1  # said once, not per heartbeat
    finally:
        stop.set()
        if thread.is_alive():
            thread.join()
        vehicle.close()


def test_system_ids_are_checked_and_default_to_the_vehicle_index():
    m = MavlinkActuation(system_ids={"v2": 7})
    assert (m.system_id(["v1", "v2"], "v1"), m.system_id(["v1", "v2"], "v2")) == (1, 7)
    for bad in (0, 255, True):
        with pytest.raises(ValueError, match="system_ids"):
            MavlinkActuation(system_ids={"v1": bad})
    with pytest.raises(LinkConfigError, match="1..254"):
        ArduSubLink(None, "v1", system_id=255)
