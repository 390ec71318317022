"""One campaign run, in a worker process (a local process or a Dask worker).

A worker runs a case in a private temp folder and returns the files; it never
writes into the campaign folder (:mod:`cosim.campaign.store` commits them).
"""

from __future__ import annotations

import contextlib
import json
import signal
import threading
import time
import traceback

from cosim.config.scenario import validate_scenario
from cosim.loop.budget import SolverBudget
from cosim.loop.session import RunTags, run_scenario, timeout_message
from cosim.loop.shutdown import Shutdown
from cosim.plant.shipped import locate_fmus
from cosim.results.files import jsonable, write_json_atomic
from cosim.scratch import ScratchFolder

_FMU_CACHE: dict[str, dict] = {}


def execute_case(task: dict) -> dict:
    """Run one case in a private temp folder; return its files (relative path -> bytes).

    Runs in a worker (a local process or a Dask worker). Whatever the run raises
    is recorded in its ``metrics.json`` (status ``failed``, the error text and the
    traceback); the campaign goes on. A run longer than ``task["run_timeout_s"]``
    is stopped (:func:`run_timer`) with what it recorded written, status ``timeout``.
    A task with a ``safety_net_budget`` (a share of the control steps; 0 or
    None: none) stops at that budget (:mod:`cosim.loop.budget`), status ``solver_budget``.
    Nothing is written into the campaign folder here: the parent commits the
    returned files atomically.
    """
    start = time.perf_counter()
    scratch = ScratchFolder(f"run-{task['run_id']}")
    tmp = scratch.path / "run"  # (beside the scratch folder's lock file, not over it)
    tmp.mkdir()
    timeout_s = task.get("run_timeout_s")
    try:
        with run_timer(timeout_s) as shutdown:
            try:
                cfg = validate_scenario(task["config"], f"run {task['run_id']}")
                version = cfg.plant.fmi_version
                if version not in _FMU_CACHE:
                    _FMU_CACHE[version] = locate_fmus(version)
                share = task.get("safety_net_budget")
                run_scenario(cfg, tmp, _FMU_CACHE[version], figures=task.get("figures", True), shutdown=shutdown,
                             tags=case_tags(task), budget=SolverBudget(share) if share else None)
            except KeyboardInterrupt as exc:  # the timer fired outside the control loop (setup, a solver's build)
                _write_failure(tmp, task, exc, start, shutdown, "before the control loop ran")
            except Exception as exc:  # noqa: BLE001 - a failed run is recorded, never raised
                _write_failure(tmp, task, exc, start, shutdown)
        return {"run_id": task["run_id"], "files": {str(p.relative_to(tmp)): p.read_bytes() for p in sorted(tmp.rglob("*")) if p.is_file()}}
    finally:
        scratch.close()


@contextlib.contextmanager
def run_timer(timeout_s: float | None):
    """A :class:`~cosim.loop.shutdown.Shutdown` that a timer trips after ``timeout_s`` seconds (None: never).

    In a process's main thread (the local workers) the timer is SIGALRM, whose
    handler raises wherever Python is waiting, also in an out-of-process FMU's
    call (:mod:`cosim.fmi.proxy`); elsewhere (a Dask worker's thread) it only
    flags the stop, which the control loop sees before its next step.
    """
    shutdown = Shutdown()
    if timeout_s is None:
        yield shutdown
        return
    if threading.current_thread() is threading.main_thread():
        previous = signal.signal(signal.SIGALRM, lambda signum, frame: shutdown.request(signum))
        signal.setitimer(signal.ITIMER_REAL, timeout_s)
        try:
            yield shutdown
        finally:
            signal.setitimer(signal.ITIMER_REAL, 0)
            signal.signal(signal.SIGALRM, previous)
        return
    timer = threading.Timer(timeout_s, shutdown.signals.append, (signal.SIGALRM,))
    timer.daemon = True
    timer.start()
    try:
        yield shutdown
    finally:
        timer.cancel()


def case_tags(task: dict) -> RunTags:
    """A case's fields in ``metrics.json`` and its identity and swept values as constant timeseries columns.

    Then one query over every run's ``timeseries.parquet`` (:func:`cosim.campaign.store.timeseries_dataset`,
    or DuckDB's ``read_parquet('runs/*/timeseries.parquet')``) can group by the swept values.
    """
    timeout_s = task.get("run_timeout_s")
    fields = {"campaign": {"case": task["case"], "values": task["values"]}}
    if timeout_s is not None:
        fields["run_timeout_s"] = timeout_s
    return RunTags(metrics=fields, columns={"run_id": task["run_id"], "case": task["case"], **task["values"]},
                   timeout_s=timeout_s)


def _write_failure(tmp, task: dict, exc: BaseException, start: float, shutdown: Shutdown, error: str | None = None) -> None:
    """The one ``metrics.json`` of a case that raised before its records were written (``timeout`` if its timer fired)."""
    metrics = failure_metrics(task, exc)
    if error is not None:
        metrics["error"] = error
    if shutdown.requested:
        metrics["status"] = "timeout"
        metrics["error"] = timeout_message(task["run_timeout_s"], metrics["error"])
    metrics.update(case_tags(task).metrics)
    metrics["run_wall_s"] = time.perf_counter() - start
    write_json_atomic(tmp / "metrics.json", metrics)


def failure_metrics(task: dict, exc: BaseException) -> dict:
    """The metrics.json of a run that raised (or whose worker died)."""
    return {
        "run_id": task["run_id"],
        "status": "failed",
        "error": f"{type(exc).__name__}: {exc}",
        "traceback": "".join(traceback.format_exception(type(exc), exc, exc.__traceback__))[-4000:],
        "config": task["config"],
    }


def failure_payload(task: dict, exc: BaseException, why: str, status: str = "failed") -> dict:
    """The files of a run the parent records itself (its worker died, or is stuck past its timeout)."""
    metrics = failure_metrics(task, exc)
    metrics["status"] = status
    if why:
        metrics["error"] = f"{why}: {metrics['error']}"
    metrics.update(case_tags(task).metrics)
    metrics["run_wall_s"] = None
    return {"run_id": task["run_id"], "files": {"metrics.json": (json.dumps(jsonable(metrics), indent=2, sort_keys=True) + "\n").encode()}}
