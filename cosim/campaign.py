"""Campaigns: a base scenario swept over any config path, run in parallel, durably.

A campaign YAML names a ``base`` scenario, fixed ``set`` overrides and ``sweep``
axes over dotted config paths (the same paths as ``cosim run --set``)::

    name: smoke
    base: docking                 # a shipped scenario or a YAML path (relative to this file)
    set:                          # applied to every case
      duration_s: 0.5
      controller.N: 5
    sweep:
      mode: grid                  # grid: cartesian product; list: axes zipped (same length)
      axes:
        controller.L: [1, 2]
        seed: [0, 1]
        plant.vehicle.current_ne: # values may be lists or mappings; labels name them
          values: [[0, 0], [0.05, 0]]
          labels: [still, current]
    cases:                        # optional explicit cases, appended after the axes'
      - {controller.L: 3, seed: 7}

:func:`load_campaign` resolves and validates every case before anything runs
(an error names the axis and value, the case and the field). Each case's run id
is the resolved :class:`~cosim.config.ScenarioConfig`'s ``run_id()``.

:func:`run_campaign` writes, under the output folder::

    campaign.json        manifest: the campaign, its axes and every case's run id
    runs/<id>/           each run's own outputs (metrics.json, timeseries.parquet, figures/)
    runs.parquet         one row a run: swept values, scalar metrics, status, error, wall time

Durability: a worker runs a case in a private temp folder and sends the files
back; only the parent writes into the output folder. It writes them into
``runs/.staging/`` and renames the folder to ``runs/<id>`` (one atomic rename),
so ``runs/<id>/metrics.json`` exists exactly when the run finished. ``runs.parquet``
is rebuilt from the finished runs and replaced atomically. After ``kill -9`` at
any moment, ``resume=True`` drops the staging leftovers, keeps every finished run
and runs the others: each case ends up run exactly once, and no file is half
written. A lock (``flock`` on ``.lock``) keeps two parents off one folder.
"""

from __future__ import annotations

import copy
import fcntl
import itertools
import json
import os
import shutil
import tempfile
import time
import traceback
from collections import deque
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable, Literal

import pyarrow as pa
from pydantic import BaseModel, ConfigDict, Field, ValidationError, field_validator, model_validator

from cosim.config import (
    ScenarioConfig,
    apply_override,
    format_validation_error,
    read_yaml,
    resolve_scenario_path,
)
from cosim.errors import ConfigError, CosimError
from cosim.results import write_json_atomic, write_parquet_atomic

CAMPAIGN_PACKAGE = "cosim.campaigns"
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


# -- the campaign file ---------------------------------------------------------------


class _Strict(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True)


class AxisSpec(_Strict):
    """One sweep axis: values (any YAML) and optional labels for tables and figures."""

    values: list[Any] = Field(min_length=1)
    labels: list[str] | None = None

    @model_validator(mode="after")
    def _labels_match(self) -> "AxisSpec":
        if self.labels is not None and len(self.labels) != len(self.values):
            raise ValueError(f"labels: {len(self.labels)} labels for {len(self.values)} values")
        return self

    def label(self, k: int) -> Any:
        if self.labels is not None:
            return self.labels[k]
        return value_label(self.values[k])


class SweepSpec(_Strict):
    """Axes over dotted config paths, combined as a grid (cartesian) or a list (zipped)."""

    mode: Literal["grid", "list"] = "grid"
    axes: dict[str, AxisSpec] = Field(default_factory=dict)

    @field_validator("axes", mode="before")
    @classmethod
    def _shorthand(cls, axes: Any) -> Any:
        if isinstance(axes, dict):
            return {k: ({"values": v} if isinstance(v, list) else v) for k, v in axes.items()}
        return axes

    @model_validator(mode="after")
    def _zipped_lengths(self) -> "SweepSpec":
        if self.mode == "list" and self.axes:
            lengths = {path: len(a.values) for path, a in self.axes.items()}
            if len(set(lengths.values())) > 1:
                raise ValueError(f"axes: mode 'list' zips the axes, which need the same length; got {lengths}")
        return self


class CampaignSpec(_Strict):
    """A campaign file."""

    name: str
    description: str = ""
    base: str = Field(description="A shipped scenario name or a scenario YAML path (relative to the campaign file).")
    set: dict[str, Any] = Field(default_factory=dict, description="dotted.path -> value, applied to every case.")
    sweep: SweepSpec = SweepSpec()
    cases: list[dict[str, Any]] = Field(default_factory=list, description="Explicit cases: dotted.path -> value.")
    figures: bool = Field(True, description="Write each run's PNG figures.")

    @model_validator(mode="after")
    def _some_case(self) -> "CampaignSpec":
        if not self.sweep.axes and not self.cases:
            raise ValueError("a campaign needs sweep.axes or cases (or both)")
        return self


def value_label(value: Any) -> Any:
    """A scalar for a table column: scalars as they are, anything else as compact JSON."""
    if value is None or isinstance(value, (bool, int, float, str)):
        return value
    return json.dumps(value, separators=(",", ":"), sort_keys=True)


@dataclass(frozen=True)
class Case:
    """One resolved case: its index, run id, swept values (labels) and resolved config."""

    index: int
    run_id: str
    values: dict[str, Any]
    overrides: dict[str, Any]
    config: dict = field(repr=False)


@dataclass(frozen=True)
class Campaign:
    """A validated campaign: the spec, where it came from, its axes and every case."""

    spec: CampaignSpec
    source: str
    base_path: str
    axes: dict[str, list[Any]]
    cases: tuple[Case, ...]

    @property
    def name(self) -> str:
        return self.spec.name

    def manifest(self) -> dict:
        return {
            "name": self.spec.name,
            "description": self.spec.description,
            "source": self.source,
            "base": self.base_path,
            "spec": self.spec.model_dump(mode="json"),
            # a list, not a mapping: the file is written with sorted keys and axis order matters
            "axes": [{"path": path, "values": list(labels)} for path, labels in self.axes.items()],
            "cases": [{"case": c.index, "run_id": c.run_id, "values": c.values} for c in self.cases],
        }


def shipped_campaigns() -> list[str]:
    from importlib import resources

    return sorted(p.name[:-5] for p in resources.files(CAMPAIGN_PACKAGE).iterdir() if p.name.endswith(".yaml"))


def resolve_campaign_path(name_or_path: str | Path) -> Path:
    """A campaign YAML path as given, or a shipped campaign by name."""
    from importlib import resources

    path = Path(name_or_path)
    if path.suffix in (".yaml", ".yml") or path.exists():
        if not path.is_file():
            raise ConfigError(f"{name_or_path}: no such campaign file")
        return path
    shipped = shipped_campaigns()
    if str(name_or_path) not in shipped:
        raise ConfigError(f"unknown campaign {str(name_or_path)!r}; shipped campaigns: {', '.join(shipped)}")
    return Path(str(resources.files(CAMPAIGN_PACKAGE) / f"{name_or_path}.yaml"))


def _base_path(base: str, campaign_dir: Path | None) -> Path:
    candidate = Path(base)
    if campaign_dir is not None and not candidate.is_absolute() and candidate.suffix in (".yaml", ".yml"):
        relative = campaign_dir / candidate
        if relative.is_file():
            return relative
    return resolve_scenario_path(base)


def load_campaign(name_or_path: str | Path, overrides: list[str] | tuple[str, ...] = ()) -> Campaign:
    """Read, expand and validate a campaign file (a path or a shipped name).

    ``overrides`` are extra ``dotted.path=VALUE`` items added to the campaign's ``set``.
    """
    path = resolve_campaign_path(name_or_path)
    return campaign_from_dict(read_yaml(path), str(path), path.parent, overrides)


def campaign_from_dict(data: dict, source: str = "<campaign>", directory: Path | None = None,
                       overrides: list[str] | tuple[str, ...] = ()) -> Campaign:
    """Validate a campaign mapping and resolve every case (see :func:`load_campaign`)."""
    from cosim.config import parse_override

    try:
        spec = CampaignSpec.model_validate(data)
    except ValidationError as exc:
        raise ConfigError(format_validation_error(exc, source)) from None
    if overrides:
        fixed = dict(spec.set)
        for text in overrides:
            key, value = parse_override(text)
            fixed[key] = value
        spec = spec.model_copy(update={"set": fixed})
    base = _base_path(spec.base, directory)
    base_data = read_yaml(base)
    for key, value in spec.set.items():
        try:
            apply_override(base_data, key, copy.deepcopy(value))
        except ConfigError as exc:
            raise ConfigError(f"{source}: set.{key}: {exc}") from None

    raw_cases, axes = _expand(spec)
    cases: list[Case] = []
    problems: dict[str, list[int]] = {}
    seen: dict[str, int] = {}
    for index, (overrides_k, values_k, origin) in enumerate(raw_cases):
        data_k = copy.deepcopy(base_data)
        try:
            for key, value in overrides_k.items():
                apply_override(data_k, key, copy.deepcopy(value))
            cfg = ScenarioConfig.model_validate(data_k)
        except ConfigError as exc:
            problems.setdefault(f"{origin}: {exc}", []).append(index)
            continue
        except ValidationError as exc:
            problems.setdefault(_blame(exc, overrides_k, origin), []).append(index)
            continue
        run_id = cfg.run_id()
        if run_id in seen:
            problems.setdefault(
                f"{origin}: resolves to the same config (run id {run_id}) as case {seen[run_id]}; "
                "an axis value that changes nothing would run the same case twice", []).append(index)
            continue
        seen[run_id] = index
        cases.append(Case(index, run_id, values_k, overrides_k, cfg.model_dump(mode="json")))
    _check_backends(cases, spec, problems)
    if problems:
        lines = [f"{source}: {len(problems)} problem(s) in the campaign's cases (nothing was run):"]
        for message, where in itertools.islice(problems.items(), 20):
            shown = ", ".join(map(str, where[:8])) + (", ..." if len(where) > 8 else "")
            lines.append(f"  case {shown}: {message}")
        if len(problems) > 20:
            lines.append(f"  ... and {len(problems) - 20} more")
        raise ConfigError("\n".join(lines))
    return Campaign(spec, source, str(base), axes, tuple(cases))


def _check_backends(cases: list[Case], spec: CampaignSpec, problems: dict[str, list[int]]) -> None:
    """``controller.backend`` is a free string in the scenario model: check it against the registry now."""
    from controllers.backends import known_backends

    known = known_backends()
    for case in cases:
        backend = case.config["controller"]["backend"]
        if backend in known:
            continue
        if "controller.backend" in case.overrides:
            where = f"sweep axis controller.backend = {backend}"
        elif "controller.backend" in spec.set:
            where = f"set.controller.backend = {backend}"
        else:
            where = f"base scenario controller.backend = {backend}"
        problems.setdefault(f"{where}: unknown solver backend; known: {', '.join(known)}", []).append(case.index)


def _expand(spec: CampaignSpec) -> tuple[list[tuple[dict, dict, str]], dict[str, list[Any]]]:
    """(overrides, column values, description) per case, and each axis's labels in order."""
    sweep = spec.sweep
    paths = list(sweep.axes)
    axes = {p: [sweep.axes[p].label(k) for k in range(len(sweep.axes[p].values))] for p in paths}
    out: list[tuple[dict, dict, str]] = []
    if paths:
        sizes = [range(len(sweep.axes[p].values)) for p in paths]
        combos = itertools.product(*sizes) if sweep.mode == "grid" else zip(*sizes)
        for ks in combos:
            overrides = {p: sweep.axes[p].values[k] for p, k in zip(paths, ks)}
            values = {p: sweep.axes[p].label(k) for p, k in zip(paths, ks)}
            origin = ", ".join(f"sweep axis {p} = {value_label(sweep.axes[p].values[k])}" for p, k in zip(paths, ks))
            out.append((overrides, values, origin))
    for k, case in enumerate(spec.cases):
        values = {p: value_label(v) for p, v in case.items()}
        for p in case:
            axes.setdefault(p, [])
        for p, v in values.items():
            if v not in axes[p]:
                axes[p].append(v)
        origin = f"cases.{k} (" + ", ".join(f"{p} = {v}" for p, v in values.items()) + ")"
        out.append((dict(case), values, origin))
    return out, axes


def _blame(exc: ValidationError, overrides: dict[str, Any], origin: str) -> str:
    """A validation error of one case, naming the swept axis (or set entry) it comes from."""
    messages = []
    for err in exc.errors():
        loc = ".".join(str(p) for p in err["loc"])
        axis = next((p for p in overrides if loc == p or loc.startswith(p + ".") or p.startswith(loc + ".")), None)
        msg = err["msg"].removeprefix("Value error, ")
        got = err.get("input")
        shown = "" if isinstance(got, dict) or err["type"] == "value_error" else f" (got {got!r})"
        if err["type"] == "extra_forbidden":
            msg = "no such config field"
        where = f"sweep axis {axis} = {value_label(overrides[axis])}" if axis else origin
        messages.append(f"{where}: {loc + ': ' if loc else ''}{msg}{shown}")
    return "; ".join(messages)


# -- one run (in a worker process) ----------------------------------------------------

_FMU_CACHE: dict[str, dict] = {}


def execute_case(task: dict) -> dict:
    """Run one case in a private temp folder; return its files (relative path -> bytes).

    Runs in a worker (a local process or a Dask worker). Whatever the run raises
    is recorded in its ``metrics.json`` (status ``failed``, the error text and the
    traceback); the campaign goes on. Nothing is written into the campaign folder
    here: the parent commits the returned files atomically.
    """
    start = time.perf_counter()
    tmp = Path(tempfile.mkdtemp(prefix=f"cosim-run-{task['run_id']}-"))
    try:
        try:
            from cosim.config import validate_scenario
            from cosim.scenario import run_scenario

            cfg = validate_scenario(task["config"], f"run {task['run_id']}")
            version = cfg.plant.fmi_version
            if version not in _FMU_CACHE:
                from cosim.plant import locate_fmus

                _FMU_CACHE[version] = locate_fmus(version)
            metrics = run_scenario(cfg, tmp, _FMU_CACHE[version], figures=task.get("figures", True))
        except Exception as exc:  # noqa: BLE001 - a failed run is recorded, never raised
            metrics = failure_metrics(task, exc)
        metrics["campaign"] = {"case": task["case"], "values": task["values"], "run_wall_s": time.perf_counter() - start}
        write_json_atomic(tmp / "metrics.json", metrics)
        return {"run_id": task["run_id"], "files": {str(p.relative_to(tmp)): p.read_bytes() for p in sorted(tmp.rglob("*")) if p.is_file()}}
    finally:
        shutil.rmtree(tmp, ignore_errors=True)


def failure_metrics(task: dict, exc: BaseException) -> dict:
    """The metrics.json of a run that raised (or whose worker died)."""
    return {
        "run_id": task["run_id"],
        "status": "failed",
        "error": f"{type(exc).__name__}: {exc}",
        "traceback": "".join(traceback.format_exception(type(exc), exc, exc.__traceback__))[-4000:],
        "config": task["config"],
    }


# -- rows and the runs table ----------------------------------------------------------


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
        row[path if path not in metric_values else f"param.{path}"] = value
    row["status"] = metrics.get("status", "failed")
    row["error"] = metrics.get("error")
    for key, value in metric_values.items():
        if key not in row:
            row[key] = value
    row["run_wall_s"] = (metrics.get("campaign") or {}).get("run_wall_s")
    return row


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
        else:
            columns[name] = pa.array([None if v is None else (v if isinstance(v, str) else str(v)) for v in values], pa.string())
    return pa.table(columns)


# -- the runner ------------------------------------------------------------------------


@dataclass
class CampaignResult:
    """What :func:`run_campaign` did."""

    out_dir: Path
    total: int
    ran: int = 0
    skipped: int = 0
    failed: int = 0
    interrupted: bool = False
    wall_s: float = 0.0

    @property
    def finished(self) -> int:
        return self.ran + self.skipped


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
        for rel, data in files.items():
            target = staging / rel
            target.parent.mkdir(parents=True, exist_ok=True)
            target.write_bytes(data)
        if final.exists():  # an unfinished folder (not made by this module): replace it
            shutil.rmtree(final)
        os.rename(staging, final)
    finally:
        if staging.exists():
            shutil.rmtree(staging, ignore_errors=True)
    return json.loads(files["metrics.json"])


def write_runs_table(out_dir: Path, rows: dict[int, dict]) -> Path:
    path = Path(out_dir) / RUNS_TABLE
    write_parquet_atomic(path, rows_to_table([rows[k] for k in sorted(rows)]))
    return path


class _Lock:
    """An exclusive ``flock`` on ``DIR/.lock`` (released by the kernel if the parent dies)."""

    def __init__(self, out_dir: Path) -> None:
        self.path = Path(out_dir) / ".lock"
        self.fd: int | None = None

    def __enter__(self) -> "_Lock":
        self.fd = os.open(self.path, os.O_RDWR | os.O_CREAT, 0o644)
        try:
            fcntl.flock(self.fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            os.close(self.fd)
            raise ConfigError(f"{self.path.parent}: another campaign is running in this folder") from None
        return self

    def __exit__(self, *exc) -> None:
        if self.fd is not None:
            fcntl.flock(self.fd, fcntl.LOCK_UN)
            os.close(self.fd)


Progress = Callable[[int, int, int, int], None]  # (finished, failed, total, running)


def prepare_out_dir(campaign: Campaign, out_dir: Path, resume: bool) -> None:
    """Check ``out_dir`` against the campaign (fresh, or the same campaign to resume)."""
    out_dir = Path(out_dir)
    manifest = out_dir / MANIFEST
    if manifest.is_file():
        if not resume:
            raise ConfigError(f"{out_dir}: already holds a campaign ({MANIFEST}); pass --resume to continue it, or choose another --out")
        try:
            old = json.loads(manifest.read_text())
        except json.JSONDecodeError as exc:
            raise ConfigError(f"{manifest}: unreadable manifest: {exc}") from None
        old_ids = [c["run_id"] for c in old.get("cases", [])]
        new_ids = [c.run_id for c in campaign.cases]
        if old_ids != new_ids:
            raise ConfigError(
                f"{out_dir}: holds campaign {old.get('name')!r} with other cases "
                f"({len(set(old_ids) - set(new_ids))} not in this campaign, {len(set(new_ids) - set(old_ids))} new); "
                "resume it with the same campaign file, or choose another --out")
    elif (out_dir / "runs").is_dir() and any((out_dir / "runs").iterdir()) and not resume:
        raise ConfigError(f"{out_dir}: has a runs/ folder but no {MANIFEST}; choose another --out")


def run_campaign(
    campaign: Campaign,
    out_dir: Path,
    executor=None,
    *,
    jobs: int | None = None,
    resume: bool = False,
    retry_failed: bool = False,
    figures: bool | None = None,
    progress: Progress | None = None,
    table_every_s: float = 1.0,
    max_attempts: int = 3,
) -> CampaignResult:
    """Run every case of ``campaign`` into ``out_dir`` (see the module docstring).

    Parameters
    ----------
    executor : cosim.executors.Executor, optional
        Where runs execute; default a :class:`~cosim.executors.LocalExecutor` with ``jobs`` processes.
    resume : bool
        Continue a campaign in ``out_dir``: finished runs are kept, the others run.
    retry_failed : bool
        With ``resume``, also rerun the cases recorded as failed.
    figures : bool, optional
        Per-run PNG figures; default the campaign's ``figures``.
    progress : callable, optional
        ``progress(finished, failed, total, running)`` after each change.
    table_every_s : float
        ``runs.parquet`` is rewritten at most this often while running (and always at the end).

    KeyboardInterrupt stops the workers, keeps what finished and writes the table;
    the result then has ``interrupted=True``.
    """
    from cosim.executors import LocalExecutor, WorkerLost

    out_dir = Path(out_dir)
    prepare_out_dir(campaign, out_dir, resume)
    out_dir.mkdir(parents=True, exist_ok=True)
    figures = campaign.spec.figures if figures is None else figures
    result = CampaignResult(out_dir, len(campaign.cases))
    start = time.perf_counter()
    with _Lock(out_dir):
        shutil.rmtree(out_dir / "runs" / ".staging", ignore_errors=True)
        write_json_atomic(out_dir / MANIFEST, campaign.manifest())
        rows: dict[int, dict] = {}
        todo: deque[Case] = deque()
        for case in campaign.cases:
            if is_finished(out_dir, case.run_id):
                try:
                    metrics = json.loads((run_dir(out_dir, case.run_id) / "metrics.json").read_text())
                except (OSError, json.JSONDecodeError):  # not written by this module: run it again
                    metrics = None
                if metrics is None or (retry_failed and metrics.get("status") != "ok"):
                    shutil.rmtree(run_dir(out_dir, case.run_id))
                    todo.append(case)
                    continue
                rows[case.index] = metrics_row(metrics, case)
                result.skipped += 1
                result.failed += rows[case.index]["status"] != "ok"
            else:
                todo.append(case)
        write_runs_table(out_dir, rows)
        if not todo:
            result.wall_s = time.perf_counter() - start
            if progress is not None:
                progress(result.finished, result.failed, result.total, 0)
            return result

        _prebuild_fmus({c.config["plant"]["fmi_version"] for c in todo})
        own_executor = executor is None
        if own_executor:
            executor = LocalExecutor(jobs)
        inflight: dict[Any, Case] = {}
        attempts: dict[int, int] = {}
        last_table = time.monotonic()
        window = max(2, 2 * executor.workers)

        def report() -> None:
            if progress is not None:
                progress(result.finished, result.failed, result.total, len(inflight))

        def record(case: Case, metrics: dict) -> None:
            rows[case.index] = metrics_row(metrics, case)
            result.ran += 1
            result.failed += rows[case.index]["status"] != "ok"

        report()
        try:
            while todo or inflight:
                while todo and len(inflight) < window:
                    case = todo.popleft()
                    task = {"run_id": case.run_id, "case": case.index, "values": case.values, "config": case.config, "figures": figures}
                    inflight[executor.submit(execute_case, task)] = case
                done = executor.wait(list(inflight), timeout=0.5)
                lost: list[Case] = []
                for fut in done:
                    case = inflight.pop(fut)
                    task = {"run_id": case.run_id, "case": case.index, "values": case.values, "config": case.config}
                    try:
                        payload = executor.result(fut)
                    except WorkerLost as exc:
                        attempts[case.index] = attempts.get(case.index, 0) + 1
                        if attempts[case.index] < max_attempts:
                            lost.append(case)
                            continue
                        payload = _failure_payload(task, exc, "the worker running it died")
                    except Exception as exc:  # noqa: BLE001 - recorded as a failed run
                        payload = _failure_payload(task, exc, "")
                    record(case, commit_run(out_dir, case.run_id, payload["files"]))
                if lost:
                    if executor.broken:
                        for fut, case in list(inflight.items()):
                            lost.append(case)
                        inflight.clear()
                        executor.restart()
                    todo.extendleft(reversed(lost))
                if done:
                    report()
                    if time.monotonic() - last_table >= table_every_s:
                        write_runs_table(out_dir, rows)
                        last_table = time.monotonic()
        except KeyboardInterrupt:
            result.interrupted = True
            executor.close(cancel=True)
            own_executor = False
        finally:
            write_runs_table(out_dir, rows)
            if own_executor:
                executor.close()
            try:
                (out_dir / "runs" / ".staging").rmdir()
            except OSError:
                pass
    result.wall_s = time.perf_counter() - start
    report_done = progress
    if report_done is not None:
        report_done(result.finished, result.failed, result.total, 0)
    return result


def _failure_payload(task: dict, exc: BaseException, why: str) -> dict:
    metrics = failure_metrics(task, exc)
    if why:
        metrics["error"] = f"{why}: {metrics['error']}"
    metrics["campaign"] = {"case": task["case"], "values": task["values"], "run_wall_s": None}
    from cosim.results import _jsonable

    return {"run_id": task["run_id"], "files": {"metrics.json": (json.dumps(_jsonable(metrics), indent=2, sort_keys=True) + "\n").encode()}}


def _prebuild_fmus(versions: set[str]) -> None:
    """Build the FMUs once in the parent, so parallel workers never race to build them."""
    from cosim.fmu_cli import build_fmus

    try:
        build_fmus()
    except CosimError as exc:
        raise ConfigError(f"the plant FMUs could not be built: {exc}") from None


def read_runs(out_dir: Path):
    """``runs.parquet`` of a campaign folder as a pandas DataFrame."""
    import pandas as pd

    path = Path(out_dir) / RUNS_TABLE
    if not path.is_file():
        raise ConfigError(f"{out_dir}: no {RUNS_TABLE}; run `cosim campaign ... --out {out_dir}` first")
    return pd.read_parquet(path)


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


__all__ = [
    "AxisSpec", "Campaign", "CampaignResult", "CampaignSpec", "Case", "SweepSpec", "TIMING_COLUMNS",
    "campaign_from_dict", "commit_run", "comparable", "execute_case", "load_campaign", "metrics_row",
    "read_manifest", "read_runs", "rows_to_table", "run_campaign", "shipped_campaigns",
]
