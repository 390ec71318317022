"""Run outputs on disk: claimed folders, atomic writes, file modes that follow the umask.

Every write is atomic (a temp file in the same folder, then rename): a reader,
or a campaign resuming after ``kill -9``, sees either the old file or the
complete new one, never half of one. Temp files are created private (0600);
the finished file gets the mode the user's umask gives a new file.

An output folder holds one run (or one campaign): :class:`OutputFolder`
claims it before any work starts (writable, empty or cleared with
``overwrite``, locked against a second writer).

Parquet files with units and run ids: :mod:`cosim.results.tables`.
"""

from __future__ import annotations

import fcntl
import functools
import json
import math
import os
import re
import shutil
import tempfile
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq

from cosim.errors import ConfigError

LOCK_FILE = ".lock"
#: Files that make a folder one of ours (an --overwrite clears only such a folder).
RUN_MARKERS = ("metrics.json", "campaign.json")


# -- file modes ------------------------------------------------------------------


@functools.cache
def current_umask() -> int:
    """The process umask (read once), without changing it (Linux ``/proc``; elsewhere set and restored)."""
    try:
        for line in Path("/proc/self/status").read_text().splitlines():
            if line.startswith("Umask:"):
                return int(line.split()[1], 8)
    except OSError:  # pragma: no cover - not Linux
        pass
    mask = os.umask(0o022)  # pragma: no cover
    os.umask(mask)  # pragma: no cover
    return mask  # pragma: no cover


def apply_umask(path: Path, directory: bool = False) -> None:
    """Give ``path`` the mode a new file (0666) or folder (0777) gets under the umask."""
    os.chmod(path, (0o777 if directory else 0o666) & ~current_umask())


# -- atomic writes ---------------------------------------------------------------


def write_atomic(path: Path, write: Callable[[Path], None]) -> None:
    """Call ``write(tmp)`` on a temp file beside ``path``, then rename it onto ``path``."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, name = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    os.close(fd)
    tmp = Path(name)
    try:
        write(tmp)
        apply_umask(tmp)
        os.replace(tmp, path)
    finally:
        tmp.unlink(missing_ok=True)


def write_text_atomic(path: Path, text: str) -> None:
    write_atomic(path, lambda tmp: tmp.write_text(text))


def write_json_atomic(path: Path, data: Any) -> None:
    """JSON with sorted keys; NaN/inf become null (JSON has no such numbers)."""
    write_text_atomic(path, json.dumps(jsonable(data), indent=2, sort_keys=True) + "\n")


# -- output folders --------------------------------------------------------------


class FolderLock:
    """An exclusive advisory ``flock`` on ``DIR/.lock``, released by the kernel if the process dies."""

    def __init__(self, folder: Path, what: str = "run") -> None:
        self.path = Path(folder) / LOCK_FILE
        self.what = what
        self.fd: int | None = None

    def __enter__(self) -> FolderLock:
        self.fd = os.open(self.path, os.O_RDWR | os.O_CREAT, 0o666 & ~current_umask())
        try:
            fcntl.flock(self.fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            os.close(self.fd)
            self.fd = None
            raise ConfigError(f"{self.path.parent}: another {self.what} is writing into this folder") from None
        return self

    def __exit__(self, *exc) -> None:
        if self.fd is not None:
            fcntl.flock(self.fd, fcntl.LOCK_UN)
            os.close(self.fd)
            self.fd = None


def check_writable_file(path: Path, option: str = "--out") -> Path:
    """A file about to be written: not a folder, and its folder exists (or can be made) and is writable."""
    path = Path(path)
    if path.is_dir():
        raise ConfigError(f"{option} {path}: is a folder; give a file name")
    if path.exists() and not path.is_file():  # (a device such as /dev/full, a FIFO: the atomic rename would replace it)
        raise ConfigError(f"{option} {path}: not a regular file; give a file name")
    ensure_writable_folder(path.parent, option)
    return path


def ensure_writable_folder(folder: Path, option: str = "--out") -> None:
    """``folder`` exists (made if needed) and this process can write into it; else a ConfigError naming ``option``."""
    folder = Path(folder)
    if folder.exists() and not folder.is_dir():
        raise ConfigError(f"{option} {folder}: exists and is not a folder")
    try:
        folder.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise ConfigError(f"{option} {folder}: cannot create the folder: {exc.strerror}") from None
    if not os.access(folder, os.W_OK | os.X_OK):
        raise ConfigError(f"{option} {folder}: not writable")


class OutputFolder:
    """A run's output folder, claimed before any work starts (a context manager holding its lock).

    On entry the folder exists, is writable, holds nothing but this run's
    files and is locked against a second writer. An existing non-empty folder
    is refused unless ``overwrite``; then it is cleared, but only if it is one
    of ours (holds a ``metrics.json`` or ``campaign.json``), so a mistyped
    ``--out ~`` never wipes a home folder.

    Parameters
    ----------
    path : Path
        The folder.
    overwrite : bool
        Clear a previous run's folder instead of refusing it.
    option : str
        The option that named it, for errors.
    """

    def __init__(self, path: Path, overwrite: bool = False, option: str = "--out") -> None:
        self.path = Path(path)
        self.overwrite = overwrite
        self.option = option
        self._lock = FolderLock(self.path)

    def __enter__(self) -> Path:
        ensure_writable_folder(self.path, self.option)
        self._lock.__enter__()
        try:
            self._make_empty()
        except BaseException:
            self._lock.__exit__()
            raise
        return self.path

    def _make_empty(self) -> None:
        content = [p for p in self.path.iterdir() if p.name != LOCK_FILE]
        if content and not self.overwrite:
            raise ConfigError(f"{self.option} {self.path}: not empty (it holds {content[0].name}); "
                              "pass --overwrite to replace what is there, or choose another folder")
        clear_run_folder(self.path, self.option)

    def __exit__(self, *exc) -> None:
        self._lock.__exit__()


def remove_stale_temp_files(folder: Path) -> int:
    """Delete the temp files of writes a killed process left in ``folder`` (see :func:`write_atomic`); how many."""
    stale = list(Path(folder).glob(".*.tmp"))
    for path in stale:
        path.unlink(missing_ok=True)
    return len(stale)


def clear_run_folder(folder: Path, option: str = "--out") -> None:
    """Delete everything in ``folder`` but its lock, if it is one of ours (holds a run's or campaign's files).

    Refuses any other non-empty folder, so a mistyped ``--out ~ --overwrite``
    never wipes a home folder.
    """
    content = [p for p in Path(folder).iterdir() if p.name != LOCK_FILE] if Path(folder).is_dir() else []
    if not content:
        return
    if not any((Path(folder) / marker).exists() for marker in RUN_MARKERS):
        raise ConfigError(f"{option} {folder}: not a run folder (no {' or '.join(RUN_MARKERS)}); refusing to clear it")
    for item in content:
        shutil.rmtree(item) if item.is_dir() and not item.is_symlink() else item.unlink()


def jsonable(value: Any) -> Any:
    """``value`` with numpy scalars and arrays as plain Python, NaN/inf as None (JSON has no such numbers)."""
    if isinstance(value, dict):
        return {str(k): jsonable(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [jsonable(v) for v in value]
    if isinstance(value, np.ndarray):
        return jsonable(value.tolist())
    if isinstance(value, (np.floating, float)):
        f = float(value)
        return f if math.isfinite(f) else None
    if isinstance(value, np.integer):
        return int(value)
    if isinstance(value, np.bool_):
        return bool(value)
    return value
