"""A campaign folder on disk: the manifest, each run's folder, the runs table, the lock.

Layout::

    campaign.json        manifest: the campaign, its axes and every case's run id
    runs/<id>/           each run's own outputs (metrics.json, timeseries.parquet, figures/)
    runs.parquet         one row a run: swept values, scalar metrics, status, error, wall time

Durability: only the parent process writes here. A run's files go into
``runs/.staging/`` and the folder is renamed to ``runs/<id>`` (one atomic
rename), so ``runs/<id>/metrics.json`` exists exactly when the run finished.
``runs.parquet`` is rebuilt from the finished runs and replaced atomically. A
lock (``flock`` on ``.lock``) keeps two parents off one folder.
"""

from __future__ import annotations

import json
import os
import shutil
import tempfile
from pathlib import Path
from typing import Any

import pandas as pd
import pyarrow as pa
import pyarrow.dataset as ds
import pyarrow.parquet as pq

from cosim.campaign.spec import Campaign, Case
from cosim.errors import ConfigError
from cosim.ownership import write_marker
from cosim.results.files import (
    LOCK_FILE,
    RUN_MARKER,
    apply_umask,
    clear_run_folder,
    mark_run_folder,
    run_folder_marker,
)
from cosim.results.tables import write_parquet_atomic

MANIFEST = "campaign.json"


RUNS_TABLE = "runs.parquet"


#: Columns that measure wall time, not behaviour: they differ between two runs of one case.
TIMING_COLUMNS = frozenset(
    {"wall_time_s", "run_wall_s", "solve_ms_p50", "solve_ms_p99", "solve_ms_mean", "solve_ms_max",
     "step_ms_p50", "step_ms_p99", "step_ms_mean", "step_ms_max", "realtime_factor"}
)


#: Row columns that are not metrics.
ID_COLUMNS = ("case", "run_id", "status", "error")


STRING_COLUMNS = frozenset({"run_id", "status", "error", "scenario"})


def flatten_scalars(metrics: dict, prefix: str = "") -> dict[str, Any]:
    """Every scalar of a metrics dict; nested dicts become dotted names; lists are skipped."""
    out: dict[str, Any] = {}
    for key, value in metrics.items():
        name = f"{prefix}{key}"
        if isinstance(value, dict):
            out.update(flatten_scalars(value, name + "."))
        elif value is None or isinstance(value, (bool, int, float, str)):
            out[name] = value
    return out


def metrics_row(metrics: dict, case: Case) -> dict[str, Any]:
    """One row of runs.parquet from a run's metrics.json."""
    row: dict[str, Any] = {"case": case.index, "run_id": case.run_id}
    metric_values = flatten_scalars({k: v for k, v in metrics.items() if k not in ("config", "campaign", "traceback")})
    for path, value in case.values.items():
        column = path if path not in metric_values else f"param.{path}"
        row[column] = value
        raw = case.overrides.get(path)
        if raw is not None and raw != value and _numeric(raw):  # a labelled axis: its numbers beside the label
            row[f"{column}.value"] = raw
    row["status"] = metrics.get("status", "failed")
    row["error"] = metrics.get("error")
    for key, value in metric_values.items():
        if key not in row:
            row[key] = value
    row["run_wall_s"] = metrics.get("run_wall_s", (metrics.get("campaign") or {}).get("run_wall_s"))
    return row


def _numeric(value: Any) -> bool:
    """A number, or a flat list of numbers (a vector such as a water current)."""
    if isinstance(value, bool):
        return False
    if isinstance(value, (int, float)):
        return True
    return isinstance(value, (list, tuple)) and bool(value) and all(
        isinstance(v, (int, float)) and not isinstance(v, bool) for v in value)


def rows_to_table(rows: list[dict[str, Any]]) -> pa.Table:
    """A table from rows with possibly different keys; each column gets one type."""
    names: dict[str, None] = {}
    for row in rows:
        names.update(dict.fromkeys(row))
    columns = {}
    for name in names:
        values = [row.get(name) for row in rows]
        present = [v for v in values if v is not None]
        if not present and name not in STRING_COLUMNS:  # e.g. t_dock_s when nothing docked
            columns[name] = pa.array(values, pa.float64())
        elif present and all(isinstance(v, bool) for v in present):
            columns[name] = pa.array(values, pa.bool_())
        elif present and all(isinstance(v, int) and not isinstance(v, bool) for v in present):
            columns[name] = pa.array(values, pa.int64())
        elif present and all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in present):
            columns[name] = pa.array([None if v is None else float(v) for v in values], pa.float64())
        elif present and all(isinstance(v, (list, tuple)) and _numeric(v) for v in present):
            columns[name] = pa.array([None if v is None else [float(x) for x in v] for v in values],
                                     pa.list_(pa.float64()))
        else:
            columns[name] = pa.array([None if v is None else (v if isinstance(v, str) else str(v)) for v in values], pa.string())
    return pa.table(columns)


def run_dir(out_dir: Path, run_id: str) -> Path:
    return Path(out_dir) / "runs" / run_id


def is_finished(out_dir: Path, run_id: str) -> bool:
    return (run_dir(out_dir, run_id) / "metrics.json").is_file()


def commit_run(out_dir: Path, run_id: str, files: dict[str, bytes]) -> dict:
    """Write a run's files into ``runs/<id>`` with one atomic rename; return its metrics.

    If ``runs/<id>`` already holds a finished run, it is kept and the new files
    are dropped (a case is recorded exactly once).
    """
    final = run_dir(out_dir, run_id)
    if (final / "metrics.json").is_file():
        return json.loads((final / "metrics.json").read_text())
    staging_root = Path(out_dir) / "runs" / ".staging"
    staging_root.mkdir(parents=True, exist_ok=True)
    staging = Path(tempfile.mkdtemp(prefix=f"{run_id}-", dir=staging_root))
    try:
        # the marker first: a staging folder a kill left behind is still known as ours
        folders = {f"{parent.as_posix()}/" for rel in files for parent in Path(rel).parents if parent != Path(".")}
        write_marker(staging / RUN_MARKER, "run", run_id=run_id, files=sorted({*files, *folders}))
        for rel, data in files.items():
            target = staging / rel
            target.parent.mkdir(parents=True, exist_ok=True)
            target.write_bytes(data)
        if final.exists():  # an unfinished folder (not made by this module): replace it
            shutil.rmtree(final)
        apply_umask(staging, directory=True)  # (mkdtemp makes it private)
        os.rename(staging, final)
    finally:
        if staging.exists():
            shutil.rmtree(staging, ignore_errors=True)
    return json.loads(files["metrics.json"])


def write_runs_table(out_dir: Path, rows: dict[int, dict]) -> Path:
    path = Path(out_dir) / RUNS_TABLE
    write_parquet_atomic(path, rows_to_table([rows[k] for k in sorted(rows)]))
    return path


def prepare_out_dir(campaign: Campaign, out_dir: Path, resume: bool, overwrite: bool = False) -> None:
    """Check ``out_dir`` against the campaign: fresh (or cleared with ``overwrite``), or the same campaign to resume.

    A folder is continued (``resume``) or cleared (``overwrite``) only if it
    carries this project's campaign marker (:data:`~cosim.results.files.RUN_MARKER`);
    a fresh campaign needs an empty folder. On return the folder is marked.
    Call it holding the folder's :class:`~cosim.results.files.FolderLock`.
    """
    out_dir = Path(out_dir)
    manifest = out_dir / MANIFEST
    content = [p for p in out_dir.iterdir() if p.name not in (LOCK_FILE, RUN_MARKER)]
    if overwrite:
        if resume:
            raise ConfigError("--overwrite and --resume exclude each other: one clears the folder, the other continues it")
        clear_run_folder(out_dir)
    elif content:
        _check_resumable(campaign, out_dir, resume, manifest)
        return
    mark_run_folder(out_dir, "campaign", name=campaign.name)


def check_out_dir(campaign: Campaign, out_dir: Path, resume: bool, overwrite: bool = False) -> None:
    """The checks of :func:`prepare_out_dir` that change nothing, for a command to make before any worker starts."""
    out_dir = Path(out_dir)
    if overwrite and resume:
        raise ConfigError("--overwrite and --resume exclude each other: one clears the folder, the other continues it")
    if overwrite or not out_dir.is_dir():
        return
    if any(p.name not in (LOCK_FILE, RUN_MARKER) for p in out_dir.iterdir()):
        _check_resumable(campaign, out_dir, resume, out_dir / MANIFEST)


def _check_resumable(campaign: Campaign, out_dir: Path, resume: bool, manifest: Path) -> None:
    """A non-empty ``out_dir``: refused unless ``resume`` and it is this campaign's marked folder."""
    if not resume:
        if manifest.is_file():
            raise ConfigError(f"{out_dir}: already holds a campaign ({MANIFEST}); pass --resume to continue it, "
                              "--overwrite to start again, or choose another --out")
        raise ConfigError(f"{out_dir}: not empty and not a campaign folder; choose another --out")
    if run_folder_marker(out_dir, ("campaign",)) is None:
        raise ConfigError(f"--resume {out_dir}: not a campaign folder of dock-cosim (no {RUN_MARKER} campaign "
                          "marker); refusing to continue in it; choose another --out")
    if not manifest.is_file():
        return  # (killed before its manifest was written: start it again in place)
    try:
        old = json.loads(manifest.read_text())
    except (json.JSONDecodeError, UnicodeDecodeError) as exc:
        raise ConfigError(f"{manifest}: unreadable manifest: {exc}") from None
    if not isinstance(old, dict) or not isinstance(old.get("cases", []), list):
        raise ConfigError(f"{manifest}: not a campaign manifest")
    old_ids = [c.get("run_id") if isinstance(c, dict) else None for c in old.get("cases", [])]
    new_ids = [c.run_id for c in campaign.cases]
    if old_ids != new_ids:
        raise ConfigError(
            f"{out_dir}: holds campaign {old.get('name')!r} with other cases "
            f"({len(set(old_ids) - set(new_ids))} not in this campaign, {len(set(new_ids) - set(old_ids))} new); "
            "resume it with the same campaign file, or choose another --out")


def timeseries_dataset(out_dir: Path):
    """Every finished run's ``timeseries.parquet`` as one ``pyarrow.dataset`` (its run id and swept values are columns).

    Runs with other signals (another number of vehicles) are read with the union
    of their columns, missing ones null.
    """
    files = sorted(str(p) for p in Path(out_dir).glob("runs/*/timeseries.parquet"))
    if not files:
        raise ConfigError(f"{out_dir}: no run has a timeseries.parquet yet")
    schema = pa.unify_schemas([pq.read_schema(f) for f in files], promote_options="permissive")
    # Each file's schema names its own run; the union would name one of them for every row.
    # The rows carry theirs in the run_id column (the worker's constant columns).
    metadata = {k: v for k, v in (schema.metadata or {}).items() if k != b"run_id"}
    return ds.dataset(files, schema=schema.with_metadata(metadata), format="parquet")


def read_runs(out_dir: Path):
    """``runs.parquet`` of a campaign folder as a pandas DataFrame."""
    path = Path(out_dir) / RUNS_TABLE
    if not path.is_file():
        raise ConfigError(f"{out_dir}: no {RUNS_TABLE}; run `cosim campaign ... --out {out_dir}` first")
    try:
        return pd.read_parquet(path)
    except (OSError, pa.ArrowException, ValueError) as exc:
        raise ConfigError(f"{path}: not a readable Parquet file ({type(exc).__name__}: {exc}); "
                          f"rebuild it with `cosim campaign ... --resume --out {out_dir}`") from None


def read_manifest(out_dir: Path) -> dict:
    """``campaign.json`` of a campaign folder; ``axes`` as an ordered {path: values} mapping."""
    path = Path(out_dir) / MANIFEST
    if not path.is_file():
        raise ConfigError(f"{out_dir}: no {MANIFEST}; not a campaign folder")
    manifest = json.loads(path.read_text())
    axes = manifest.get("axes", [])
    if isinstance(axes, list):
        manifest["axes"] = {a["path"]: a["values"] for a in axes}
    return manifest


def comparable(df, drop: frozenset[str] = TIMING_COLUMNS):
    """The runs table without wall-time columns, sorted by case: equal across executors."""
    keep = [c for c in df.columns if c not in drop]
    return df[keep].sort_values("case").reset_index(drop=True)
