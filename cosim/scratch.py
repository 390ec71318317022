"""Private temporary folders that do not outlive a killed process for long.

An extracted FMU or SSP, and a campaign run's working folder, live in a
:class:`ScratchFolder` under the system temp folder. Closing it (or dropping
the last reference) deletes it. A process killed with SIGKILL (a campaign
worker stopped by Dask, the OOM killer) deletes nothing, so each folder holds
an exclusive ``flock`` on a lock file inside it for its owner's lifetime; the
kernel drops the lock when the owner dies, whatever killed it. The first
scratch folder a process makes sweeps the temp folder and deletes every
``cosim-*`` folder of this user whose lock it can take: its owner is gone.
The lock, not a process id, decides, so a folder of a live process in another
PID namespace sharing ``/tmp`` is never taken for an orphan. (libcosim keeps
its extracted FMUs in a file cache for the same reason; a cache would keep
one copy per FMU, but an FMU may write into its own folder, so each instance
keeps a private one, as FMPy does.)
"""

from __future__ import annotations

import fcntl
import os
import shutil
import tempfile
import time
import weakref
from pathlib import Path

PREFIX = "cosim-"
LOCK_NAME = ".cosim-owner.lock"
#: A ``cosim-*`` folder with no lock file (made by an older version, or caught
#: between its creation and its lock) is left alone until it is this old.
UNLOCKED_GRACE_S = 3600.0

_swept = False


class ScratchFolder:
    """A new private folder ``<tmp>/cosim-<kind>-XXXXXXXX``, deleted by :meth:`close`.

    Parameters
    ----------
    kind : str
        What the folder holds (``fmu``, ``ssp``, ``run-<id>``); part of its name.
    """

    def __init__(self, kind: str) -> None:
        sweep_orphans_once()
        self.path = Path(tempfile.mkdtemp(prefix=f"{PREFIX}{kind}-"))
        lock = os.open(self.path / LOCK_NAME, os.O_CREAT | os.O_RDWR, 0o600)
        fcntl.flock(lock, fcntl.LOCK_EX | fcntl.LOCK_NB)  # a new file: nobody else holds it
        self._finalizer = weakref.finalize(self, _remove, str(self.path), lock)

    def close(self) -> None:
        """Delete the folder and everything in it (idempotent)."""
        self._finalizer()

    def __enter__(self) -> ScratchFolder:
        return self

    def __exit__(self, *exc) -> None:
        self.close()


def _remove(path: str, lock: int) -> None:
    shutil.rmtree(path, ignore_errors=True)
    os.close(lock)


def sweep_orphans_once() -> None:
    """:func:`sweep_orphans` on the system temp folder, the first time a process calls it."""
    global _swept  # one sweep per process: the cost of a listing of /tmp, not one per FMU
    if not _swept:
        _swept = True
        sweep_orphans(Path(tempfile.gettempdir()))


def sweep_orphans(root: Path) -> list[Path]:
    """Delete the ``cosim-*`` folders under ``root`` that this user owns and no live process holds.

    Returns
    -------
    list of pathlib.Path
        The folders deleted.
    """
    removed = []
    try:
        candidates = [p for p in root.iterdir() if p.name.startswith(PREFIX)]
    except OSError:
        return removed
    for folder in candidates:
        if _is_orphan(folder):
            shutil.rmtree(folder, ignore_errors=True)
            removed.append(folder)
    return removed


def _is_orphan(folder: Path) -> bool:
    try:
        if folder.is_symlink() or not folder.is_dir() or folder.stat().st_uid != os.getuid():
            return False
        lock_path = folder / LOCK_NAME
        if not lock_path.exists():
            return time.time() - folder.stat().st_mtime > UNLOCKED_GRACE_S
        lock = os.open(lock_path, os.O_RDWR)
    except OSError:
        return False
    try:
        fcntl.flock(lock, fcntl.LOCK_EX | fcntl.LOCK_NB)
    except OSError:
        return False  # held: its owner is alive
    finally:
        os.close(lock)  # (closing drops a lock just taken; the folder is deleted next)
    return True
