"""Run outputs on disk: claimed folders, atomic writes, file modes that follow the umask.

Every write is atomic (a temp file in the same folder, then rename): a reader,
or a campaign resuming after ``kill -9``, sees either the old file or the
complete new one, never half of one. Temp files are created private (0600);
the finished file gets the mode the user's umask gives a new file.

An output folder holds one run (or one campaign): :class:`OutputFolder`
claims it before any work starts (writable, empty or cleared with
``overwrite``, locked against a second writer, marked as ours by
:data:`RUN_MARKER`). Clearing removes only what a marked run wrote.

Parquet files with units and run ids: :mod:`cosim.results.tables`.
"""

from __future__ import annotations

import fnmatch
import functools
import json
import math
import os
import tempfile
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

from cosim.errors import ConfigError
from cosim.ownership import ExclusiveLock, read_marker, write_marker

LOCK_FILE = ".lock"
#: The file that marks a folder as a run's (or campaign's) output folder of this project:
#: JSON naming the tool, the kind, the run id and the files the run wrote (:mod:`cosim.ownership`).
RUN_MARKER = ".cosim-run"
#: What a run of each kind writes (``fnmatch`` patterns, folders end in ``/``), beside what its
#: marker lists: a run killed before it could list its files leaves only these.
RUN_OUTPUTS: dict[str, tuple[str, ...]] = {
    "run": ("metrics.json", "timeseries.parquet", "events.parquet", "telemetry.tlog", "figures/", "figures/*.png",
            ".*.tmp", "figures/.*.tmp"),
    "hil": ("metrics.json", "timeseries.parquet", "events.parquet", "scenario.json", "hil.log", "can.asc", "can.blf",
            "telemetry.tlog", "vehicle_state.tlog", "commands_*.tlog", "autopilot_emulator.log", "esc_emulator.log",
            "figures/", "figures/*.png", ".*.tmp", "figures/.*.tmp"),
    "campaign": ("campaign.json", "runs.parquet", "report.md", "runs/", "runs/.staging/", "runs/.staging/*/",
                 "figures/", "figures/*.png", ".*.tmp", "figures/.*.tmp"),
}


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
    """An exclusive lock on ``DIR/.lock`` (:class:`cosim.ownership.ExclusiveLock`), released by the kernel if the process dies."""

    def __init__(self, folder: Path, what: str = "run") -> None:
        self.path = Path(folder) / LOCK_FILE
        self.what = what
        self._lock = ExclusiveLock(self.path, f"{self.path.parent}: another {what} is writing into this folder",
                                   mode=0o666 & ~current_umask())

    def __enter__(self) -> FolderLock:
        self._lock.acquire()
        return self

    def __exit__(self, *exc) -> None:
        self._lock.release()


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
    files, is locked against a second writer and is marked as a run folder
    (:data:`RUN_MARKER`). An existing non-empty folder is refused unless
    ``overwrite``; then it is cleared by :func:`clear_run_folder`, which removes
    only what a marked run wrote and refuses a folder holding anything else, so
    a mistyped ``--out ~`` never wipes a home folder. On exit the marker lists
    every file the run wrote (a run that failed to start included).

    Parameters
    ----------
    path : Path
        The folder.
    overwrite : bool
        Clear a previous run's folder instead of refusing it.
    option : str
        The option that named it, for errors.
    kind : str
        What the folder holds (``run``, ``hil``), written into the marker.
    run_id : str, optional
        The run's id, written into the marker.
    """

    def __init__(self, path: Path, overwrite: bool = False, option: str = "--out", kind: str = "run",
                 run_id: str | None = None) -> None:
        self.path = Path(path)
        self.overwrite = overwrite
        self.option = option
        self.kind = kind
        self.run_id = run_id
        self._lock = FolderLock(self.path)

    def __enter__(self) -> Path:
        ensure_writable_folder(self.path, self.option)
        self._lock.__enter__()
        try:
            self._make_empty()
            mark_run_folder(self.path, self.kind, self.run_id)
        except BaseException:
            self._lock.__exit__()
            raise
        return self.path

    def _make_empty(self) -> None:
        content = [p for p in self.path.iterdir() if p.name not in (LOCK_FILE, RUN_MARKER)]
        if content and not self.overwrite:
            raise ConfigError(f"{self.option} {self.path}: not empty (it holds {content[0].name}); "
                              "pass --overwrite to replace what is there, or choose another folder")
        clear_run_folder(self.path, self.option)

    def __exit__(self, *exc) -> None:
        try:
            record_run_files(self.path)
        except OSError:  # (a full disk: the outputs' own errors say so; the fallback names still cover them)
            pass
        finally:
            self._lock.__exit__()


def remove_stale_temp_files(folder: Path) -> int:
    """Delete the temp files of writes a killed process left in ``folder`` (see :func:`write_atomic`); how many."""
    stale = [p for p in Path(folder).glob(".*.tmp") if p.is_file() and not p.is_symlink()]
    for path in stale:
        path.unlink(missing_ok=True)
    return len(stale)


# -- run markers: what may be cleared --------------------------------------------


def mark_run_folder(folder: Path, kind: str, run_id: str | None = None, files: list[str] | None = None,
                    name: str | None = None) -> None:
    """Mark ``folder`` as a run folder of this project (:data:`RUN_MARKER`), listing ``files`` it wrote."""
    if kind not in RUN_OUTPUTS:
        raise ValueError(f"unknown run folder kind {kind!r}")
    fields: dict[str, Any] = {"files": sorted(files or [])}
    if run_id is not None:
        fields["run_id"] = run_id
    if name is not None:
        fields["name"] = name
    write_marker(Path(folder) / RUN_MARKER, kind, **fields)


def run_folder_marker(folder: Path, kinds: tuple[str, ...] | None = None) -> dict | None:
    """The run marker of ``folder`` if it is one of ours (of one of ``kinds``), else ``None``."""
    return read_marker(Path(folder) / RUN_MARKER, kinds or tuple(RUN_OUTPUTS))


def record_run_files(folder: Path) -> None:
    """List in ``folder``'s marker every file and folder now in it (symlinks are never listed)."""
    folder = Path(folder)
    marker = run_folder_marker(folder)
    if marker is None:
        return
    written = _listing(folder, folder)
    write_marker(folder / RUN_MARKER, marker["kind"], **{**_marker_fields(marker), "files": written})


def _marker_fields(marker: dict) -> dict:
    return {k: v for k, v in marker.items() if k not in ("tool", "kind", "pid", "uid", "created")}


def _listing(folder: Path, base: Path) -> list[str]:
    out = []
    with os.scandir(folder) as entries:
        for entry in entries:
            rel = Path(entry.path).relative_to(base).as_posix()
            if rel in (LOCK_FILE, RUN_MARKER) or entry.is_symlink():
                continue
            if entry.is_dir(follow_symlinks=False):
                out.append(rel + "/")
                out += _listing(Path(entry.path), base)
            elif entry.is_file(follow_symlinks=False):
                out.append(rel)
    return sorted(out)


def clear_run_folder(folder: Path, option: str = "--out") -> None:
    """Delete what a run wrote into ``folder`` (all but its lock and marker), if that is all it holds.

    The folder must carry this project's :data:`RUN_MARKER`; what may go is
    what the marker lists, the files a run of its kind writes
    (:data:`RUN_OUTPUTS`, for a run killed before it listed them) and nested
    run folders with markers of their own (a campaign's ``runs/<id>``). Any
    other entry, and any symlink, is refused by name before anything is
    deleted; a symlink is never followed.
    """
    folder = Path(folder)
    if not folder.is_dir():
        return
    content = [p for p in folder.iterdir() if p.name not in (LOCK_FILE, RUN_MARKER)]
    if not content:
        return
    marker = run_folder_marker(folder)
    if marker is None:
        raise ConfigError(f"{option} {folder}: not a run folder of dock-cosim (no {RUN_MARKER} marker); "
                          "refusing to clear it")
    files: list[Path] = []
    dirs: list[Path] = []
    _plan_removal(folder, folder, marker, option, files, dirs)
    for path in files:
        path.unlink(missing_ok=True)
    for path in sorted(dirs, key=lambda p: len(p.parts), reverse=True):
        path.rmdir()


def _owns(marker: dict, rel: str, is_dir: bool) -> bool:
    listed = set(marker.get("files") or ())
    if (rel + "/" if is_dir else rel) in listed:
        return True
    patterns = RUN_OUTPUTS.get(marker.get("kind"), ())
    name = rel + "/" if is_dir else rel
    return any(fnmatch.fnmatchcase(name, pattern) for pattern in patterns)


def _plan_removal(folder: Path, base: Path, marker: dict, option: str, files: list[Path], dirs: list[Path]) -> None:
    """Collect into ``files``/``dirs`` what may be deleted under ``folder``; a ConfigError on anything foreign."""
    with os.scandir(folder) as entries:
        for entry in sorted(entries, key=lambda e: e.name):
            path = Path(entry.path)
            rel = path.relative_to(base).as_posix()
            if folder == base and entry.name in (LOCK_FILE, RUN_MARKER):
                continue
            if entry.is_symlink():
                raise ConfigError(f"{option} {base}: holds the symlink {rel}, which no run writes; "
                                  "refusing to clear the folder (nothing was deleted)")
            if entry.is_dir(follow_symlinks=False):
                nested = run_folder_marker(path)
                if (nested is not None and nested.get("kind") == "run" and marker.get("kind") == "campaign"
                        and rel.startswith("runs/")):  # (a campaign's runs/<id>, or runs/.staging/<id>-...)
                    _plan_removal(path, path, nested, option, files, dirs)
                    files.append(path / RUN_MARKER)
                    lock = path / LOCK_FILE
                    if lock.is_file() and not lock.is_symlink():
                        files.append(lock)
                    dirs.append(path)
                    continue
                if _owns(marker, rel, is_dir=True):
                    _plan_removal(path, base, marker, option, files, dirs)
                    dirs.append(path)
                    continue
            elif entry.is_file(follow_symlinks=False) and _owns(marker, rel, is_dir=False):
                files.append(path)
                continue
            raise ConfigError(f"{option} {base}: holds {rel}, which no run wrote; "
                              "refusing to clear the folder (nothing was deleted)")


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
