"""What the project owns: exclusive locks, identity markers, machine-wide claims.

One mechanism each, used everywhere:

- :class:`ExclusiveLock` is the project's only file lock (an output folder's
  ``.lock``, a scratch folder's owner lock). It is :class:`filelock.UnixFileLock`
  (``flock``, so the kernel drops it when its process dies, whatever killed it),
  never blocking, never falling back to a soft lock (a soft lock outlives a
  ``kill -9``), and leaving the lock file in place.
- :func:`write_marker` / :func:`read_marker`: a small JSON file naming the tool
  (``{"tool": "dock-cosim", "kind": ..., ...}``) that marks a folder as made by
  this project. Deleting is allowed only where a marker says the folder is ours,
  and only what the marker lists; a file name alone (``metrics.json``) proves
  nothing, anyone may use it.
- :class:`MachineClaim`: a claim every process of the machine sees, whoever runs
  it and whatever ``$TMPDIR`` says: a Linux abstract UNIX socket bound to a name
  derived from the resource. Binding is atomic, the kernel frees the name when
  the process dies, and the holder's pid comes back through ``SO_PEERCRED``.
"""

from __future__ import annotations

import hashlib
import json
import os
import socket
import struct
import time
from pathlib import Path
from typing import Any

import filelock

from cosim.errors import ConfigError

#: The identity every marker carries.
TOOL = "dock-cosim"
#: A marker larger than this is not one of ours (and is not read).
MARKER_MAX_BYTES = 16 * 2**20
#: The abstract-socket namespace prefix of a machine-wide claim.
CLAIM_PREFIX = "dock-cosim/"


class LockHeld(ConfigError):
    """Another process holds the lock."""


class ExclusiveLock:
    """An exclusive, non-blocking lock on the file ``path`` (a context manager).

    Parameters
    ----------
    path : Path
        The lock file (created if missing, kept on release).
    message : str
        The error when another process holds it.
    mode : int
        The lock file's mode when it is created.
    """

    def __init__(self, path: Path, message: str, mode: int = 0o600) -> None:
        self.path = Path(path)
        self.message = message
        self._lock = filelock.UnixFileLock(str(self.path), timeout=0, mode=mode, thread_local=False,
                                           fallback_to_soft=False, preserve_lock_file=True)

    def acquire(self) -> ExclusiveLock:
        try:
            self._lock.acquire()
        except filelock.Timeout:
            raise LockHeld(self.message) from None
        return self

    def release(self) -> None:
        if self._lock.is_locked:
            self._lock.release(force=True)

    @property
    def held(self) -> bool:
        return self._lock.is_locked

    def __enter__(self) -> ExclusiveLock:
        return self.acquire()

    def __exit__(self, *exc) -> None:
        self.release()


def is_locked_elsewhere(path: Path) -> bool | None:
    """Whether another process holds the :class:`ExclusiveLock` on the existing file ``path``.

    ``None`` if there is no such regular file (a symlink is never followed).
    Taking the lock to test it releases it at once.
    """
    try:
        if not Path(path).is_file() or Path(path).is_symlink():
            return None
    except OSError:
        return None
    probe = ExclusiveLock(path, "held")
    try:
        probe.acquire()
    except LockHeld:
        return True
    except OSError:
        return None
    probe.release()
    return False


# -- identity markers ------------------------------------------------------------------


def write_marker(path: Path, kind: str, **fields: Any) -> dict:
    """Write a marker ``path`` naming this tool and ``kind`` (plus ``fields``); return what was written."""
    data = {"tool": TOOL, "kind": kind, "pid": os.getpid(), "uid": os.getuid(),
            "created": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()), **fields}
    path = Path(path)
    tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp")
    fd = os.open(tmp, os.O_WRONLY | os.O_CREAT | os.O_TRUNC | os.O_NOFOLLOW, 0o644)
    with os.fdopen(fd, "w") as fh:
        json.dump(data, fh, indent=1, sort_keys=True)
        fh.write("\n")
    os.replace(tmp, path)
    return data


def read_marker(path: Path, kinds: tuple[str, ...] | None = None) -> dict | None:
    """The marker at ``path`` if it is one of ours (a regular file, our tool, one of ``kinds``); else ``None``."""
    path = Path(path)
    try:
        info = path.lstat()
        if not path.is_file() or path.is_symlink() or info.st_size > MARKER_MAX_BYTES:
            return None
        data = json.loads(path.read_bytes())
    except (OSError, ValueError):
        return None
    if not isinstance(data, dict) or data.get("tool") != TOOL:
        return None
    if kinds is not None and data.get("kind") not in kinds:
        return None
    return data


# -- machine-wide claims ---------------------------------------------------------------


def claim_address(resource: str) -> str:
    """The abstract-socket name of ``resource`` (a digest keeps it under the 107-byte limit)."""
    digest = hashlib.sha256(resource.encode()).hexdigest()[:32]
    return "\0" + CLAIM_PREFIX + digest


class MachineClaim:
    """A machine-wide exclusive claim on the name ``resource`` (see the module docstring).

    Raises :class:`LockHeld` (naming the resource and the holder's pid) if another
    process holds it; the claim lasts until :meth:`release` or the process ends.
    """

    def __init__(self, resource: str) -> None:
        self.resource = resource
        self._sock: socket.socket | None = None

    def acquire(self) -> MachineClaim:
        if self._sock is not None:
            return self
        sock = socket.socket(socket.AF_UNIX, socket.SOCK_STREAM)
        try:
            sock.bind(claim_address(self.resource))
        except OSError:
            sock.close()
            raise LockHeld(f"{self.resource} is claimed by another process (pid {holder_pid(self.resource) or '?'})") from None
        sock.listen(64)
        self._sock = sock
        return self

    def release(self) -> None:
        if self._sock is not None:
            self._sock.close()
            self._sock = None

    def __enter__(self) -> MachineClaim:
        return self.acquire()

    def __exit__(self, *exc) -> None:
        self.release()


def holder_pid(resource: str) -> int | None:
    """The pid of the process holding the claim on ``resource`` (``SO_PEERCRED``), or ``None``."""
    probe = socket.socket(socket.AF_UNIX, socket.SOCK_STREAM)
    probe.settimeout(0.5)
    try:
        probe.connect(claim_address(resource))
        pid, _uid, _gid = struct.unpack("3i", probe.getsockopt(socket.SOL_SOCKET, socket.SO_PEERCRED, struct.calcsize("3i")))
        return pid
    except OSError:
        return None
    finally:
        probe.close()
