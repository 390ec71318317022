"""Private temporary folders that do not outlive a killed process for long.

An extracted FMU or SSP, and a campaign run's working folder, live in a
:class:`ScratchFolder` under the system temp folder. Closing it (or dropping
the last reference) deletes it. A process killed with SIGKILL (a campaign
worker stopped by Dask, the OOM killer) deletes nothing, so each folder holds
an exclusive lock (:class:`cosim.ownership.ExclusiveLock`) on a lock file inside
it for its owner's lifetime; the kernel drops the lock when the owner dies,
whatever killed it. Each folder is also marked as the project's own
(:data:`MARKER`, written before the lock is taken). The first scratch folder a
process makes sweeps the temp folder and deletes only the ``cosim-*`` folders
of this user that carry that marker and whose lock it can take: their owner is
gone. A folder without the marker (a user's ``cosim-notes``) is never touched,
however old; a name prefix or a lock file name proves nothing. The lock, not a
process id, decides, so a folder of a live process in another PID namespace
sharing ``/tmp`` is never taken for an orphan. (libcosim keeps
its extracted FMUs in a file cache for the same reason; a cache would keep
one copy per FMU, but an FMU may write into its own folder, so each instance
keeps a private one, as FMPy does.)
"""

from __future__ import annotations

import os
import shutil
import tempfile
import weakref
from pathlib import Path

from cosim.ownership import ExclusiveLock, is_locked_elsewhere, read_marker, write_marker

PREFIX = "cosim-"
LOCK_NAME = ".cosim-owner.lock"
#: The file marking a scratch folder as made by this project (:func:`cosim.ownership.write_marker`).
MARKER = ".cosim-scratch"
MARKER_KIND = "scratch"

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
        lock = ExclusiveLock(self.path / LOCK_NAME, f"{self.path}: held by another process").acquire()  # new: free
        write_marker(self.path / MARKER, MARKER_KIND, what=kind)
        self._finalizer = weakref.finalize(self, _remove, str(self.path), lock)

    def close(self) -> None:
        """Delete the folder and everything in it (idempotent)."""
        self._finalizer()

    def __enter__(self) -> ScratchFolder:
        return self

    def __exit__(self, *exc) -> None:
        self.close()


def _remove(path: str, lock: ExclusiveLock) -> None:
    shutil.rmtree(path, ignore_errors=True)
    lock.release()


def sweep_orphans_once() -> None:
    """:func:`sweep_orphans` on the system temp folder, the first time a process calls it."""
    global _swept  # one sweep per process: the cost of a listing of /tmp, not one per FMU
    if not _swept:
        _swept = True
        sweep_orphans(Path(tempfile.gettempdir()))


def sweep_orphans(root: Path) -> list[Path]:
    """Delete the marked ``cosim-*`` scratch folders under ``root`` that this user owns and no live process holds.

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
    """A scratch folder of this user, marked as ours, whose owner's lock is free."""
    try:
        if folder.is_symlink() or not folder.is_dir() or folder.stat().st_uid != os.getuid():
            return False
    except OSError:
        return False
    marker = read_marker(folder / MARKER, (MARKER_KIND,))
    if marker is None or marker.get("uid") != os.getuid():
        return False
    return is_locked_elsewhere(folder / LOCK_NAME) is False
