"""What ``cosim report`` reads, checked before anything is drawn: the runs table and the campaign manifest.

A bad ``campaign.json`` (cut short, not UTF-8, ``[]``, ``{"axes": 5}``, an axis
with no values) or a ``runs.parquet`` that no campaign wrote is a one-line
:class:`~cosim.errors.ConfigError` naming the file and what is wrong. A runs
table alone is enough (the shipped ``docs/acoustic_protocols/runs.parquet``):
the swept axes are then its columns between ``run_id`` and ``status``, as the
campaign runner writes them. Runs finished on disk (``runs/<id>/metrics.json``)
but missing from the table (a parent killed before it wrote the table) are
counted, so the report does not say "1 of 6 finished" when 4 are.
"""

from __future__ import annotations

import json
from pathlib import Path

from cosim.campaign.store import MANIFEST, RUNS_TABLE, is_finished
from cosim.errors import ConfigError

#: Columns every campaign's runs table has (``cosim.campaign.store.ID_COLUMNS``).
REQUIRED_COLUMNS = ("case", "run_id", "status")


def check_runs_table(directory: Path, df) -> None:
    """``df`` (``runs.parquet``) is a campaign's runs table: its identity columns are there."""
    missing = [c for c in REQUIRED_COLUMNS if c not in df.columns]
    if missing:
        raise ConfigError(f"{Path(directory) / RUNS_TABLE}: not a cosim campaign's runs table (no column "
                          f"{', '.join(repr(c) for c in missing)}; it has {', '.join(map(str, list(df.columns)[:6]))}"
                          f"{', ...' if len(df.columns) > 6 else ''})")


def report_manifest(directory: Path, df) -> dict:
    """The campaign manifest for a report: ``campaign.json`` checked, or one inferred from the runs table alone.

    ``axes`` is an ordered {path: values} mapping; ``finished_on_disk`` counts the manifest's cases
    whose run folder holds a ``metrics.json``.
    """
    directory = Path(directory)
    check_runs_table(directory, df)
    path = directory / MANIFEST
    if path.is_file():
        manifest = _read_manifest_file(path)
    else:
        manifest = _manifest_from_table(directory, df)
    cases = manifest.get("cases", [])
    manifest["finished_on_disk"] = sum(1 for c in cases if is_finished(directory, c["run_id"]))
    return manifest


def _read_manifest_file(path: Path) -> dict:
    try:
        text = path.read_bytes().decode("utf-8")
    except UnicodeDecodeError as exc:
        raise ConfigError(f"{path}: not a UTF-8 text file (byte {exc.start}: {exc.reason})") from None
    except OSError as exc:
        raise ConfigError(f"{path}: cannot read: {exc.strerror}") from None
    try:
        manifest = json.loads(text)
    except json.JSONDecodeError as exc:
        raise ConfigError(f"{path}: not valid JSON (line {exc.lineno}, column {exc.colno}: {exc.msg}); "
                          "a campaign writes it whole: rerun `cosim campaign ... --resume`") from None
    if not isinstance(manifest, dict):
        raise ConfigError(f"{path}: expected a JSON object (a campaign manifest), got {type(manifest).__name__}")
    manifest["axes"] = _checked_axes(path, manifest.get("axes", []))
    cases = manifest.get("cases", [])
    if not isinstance(cases, list) or not all(isinstance(c, dict) and isinstance(c.get("run_id"), str) for c in cases):
        raise ConfigError(f"{path}: cases: expected a list of {{case, run_id, values}} objects")
    return manifest


def _checked_axes(path: Path, axes) -> dict[str, list]:
    """``axes`` of a manifest (a list of {path, values}, or a {path: values} mapping) as {path: values}."""
    if isinstance(axes, dict):
        axes = [{"path": k, "values": v} for k, v in axes.items()]
    if not isinstance(axes, list):
        raise ConfigError(f"{path}: axes: expected a list of {{path, values}} objects, got {type(axes).__name__}")
    checked: dict[str, list] = {}
    for k, axis in enumerate(axes):
        if not isinstance(axis, dict) or not isinstance(axis.get("path"), str):
            raise ConfigError(f"{path}: axes.{k}: expected an object with a 'path' and its 'values'")
        values = axis.get("values")
        if not isinstance(values, list) or not values:
            raise ConfigError(f"{path}: axes.{k} ({axis['path']}): expected a non-empty list of values")
        checked[axis["path"]] = values
    return checked


def _manifest_from_table(directory: Path, df) -> dict:
    """A manifest from the runs table alone: the axes are the columns between ``run_id`` and ``status``.

    A labelled axis's numbers (``<path>.value`` beside the label column ``<path>``) belong to its axis.
    """
    columns = list(df.columns)
    start, stop = columns.index("run_id") + 1, columns.index("status")
    swept = [c for c in columns[start:stop] if not (c.endswith(".value") and c[: -len(".value")] in columns)]
    axes = {c: list(dict.fromkeys(df[c].tolist())) for c in swept}  # (a labelled axis's numbers are not an axis)
    cases = [{"case": int(c), "run_id": str(r)} for c, r in zip(df["case"], df["run_id"])]
    return {"name": directory.name, "source": f"{RUNS_TABLE} alone (no {MANIFEST})", "axes": axes, "cases": cases}
