"""Run a campaign: every case once, in parallel, durably.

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

import json
import shutil
import time
from collections import deque
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Callable

from cosim.campaign.executors import LocalExecutor, WorkerLost
from cosim.campaign.spec import Campaign, Case
from cosim.campaign.store import (
    MANIFEST, _Lock, commit_run, is_finished, metrics_row, prepare_out_dir, run_dir, write_runs_table,
)
from cosim.campaign.worker import _failure_payload, execute_case
from cosim.errors import ConfigError, CosimError
from cosim.results.files import write_json_atomic
from cosim.sim.fmus import build_fmus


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


Progress = Callable[[int, int, int, int], None]  # (finished, failed, total, running)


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
    executor : cosim.campaign.executors.Executor, optional
        Where runs execute; default a :class:`~cosim.campaign.executors.LocalExecutor` with ``jobs`` processes.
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


def _prebuild_fmus(versions: set[str]) -> None:
    """Build the FMUs once in the parent, so parallel workers never race to build them."""
    try:
        build_fmus()
    except CosimError as exc:
        raise ConfigError(f"the plant FMUs could not be built: {exc}") from None
