"""One campaign run, in a worker process (a local process or a Dask worker).

A worker runs a case in a private temp folder and returns the files; it never
writes into the campaign folder (:mod:`cosim.campaign.store` commits them).
"""

from __future__ import annotations

import json
import time
import traceback

from cosim.config.scenario import validate_scenario
from cosim.loop.session import RunTags, run_scenario
from cosim.plant.shipped import locate_fmus
from cosim.results.files import jsonable, write_json_atomic
from cosim.scratch import ScratchFolder

_FMU_CACHE: dict[str, dict] = {}


def execute_case(task: dict) -> dict:
    """Run one case in a private temp folder; return its files (relative path -> bytes).

    Runs in a worker (a local process or a Dask worker). Whatever the run raises
    is recorded in its ``metrics.json`` (status ``failed``, the error text and the
    traceback); the campaign goes on. Nothing is written into the campaign folder
    here: the parent commits the returned files atomically.
    """
    start = time.perf_counter()
    scratch = ScratchFolder(f"run-{task['run_id']}")
    tmp = scratch.path / "run"  # (beside the scratch folder's lock file, not over it)
    tmp.mkdir()
    try:
        try:
            cfg = validate_scenario(task["config"], f"run {task['run_id']}")
            version = cfg.plant.fmi_version
            if version not in _FMU_CACHE:
                _FMU_CACHE[version] = locate_fmus(version)
            run_scenario(cfg, tmp, _FMU_CACHE[version], figures=task.get("figures", True), tags=case_tags(task))
        except Exception as exc:  # noqa: BLE001 - a failed run is recorded, never raised
            metrics = failure_metrics(task, exc)
            metrics.update(case_tags(task).metrics)
            metrics["run_wall_s"] = time.perf_counter() - start
            write_json_atomic(tmp / "metrics.json", metrics)
        return {"run_id": task["run_id"], "files": {str(p.relative_to(tmp)): p.read_bytes() for p in sorted(tmp.rglob("*")) if p.is_file()}}
    finally:
        scratch.close()


def case_tags(task: dict) -> RunTags:
    """A case's fields in ``metrics.json`` and its identity and swept values as constant timeseries columns.

    Then one query over every run's ``timeseries.parquet`` (:func:`cosim.campaign.store.timeseries_dataset`,
    or DuckDB's ``read_parquet('runs/*/timeseries.parquet')``) can group by the swept values.
    """
    return RunTags(metrics={"campaign": {"case": task["case"], "values": task["values"]}},
                   columns={"run_id": task["run_id"], "case": task["case"], **task["values"]})


def failure_metrics(task: dict, exc: BaseException) -> dict:
    """The metrics.json of a run that raised (or whose worker died)."""
    return {
        "run_id": task["run_id"],
        "status": "failed",
        "error": f"{type(exc).__name__}: {exc}",
        "traceback": "".join(traceback.format_exception(type(exc), exc, exc.__traceback__))[-4000:],
        "config": task["config"],
    }


def failure_payload(task: dict, exc: BaseException, why: str) -> dict:
    metrics = failure_metrics(task, exc)
    if why:
        metrics["error"] = f"{why}: {metrics['error']}"
    metrics.update(case_tags(task).metrics)
    metrics["run_wall_s"] = None
    return {"run_id": task["run_id"], "files": {"metrics.json": (json.dumps(jsonable(metrics), indent=2, sort_keys=True) + "\n").encode()}}
