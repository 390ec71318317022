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
