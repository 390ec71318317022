"""Run a campaign: every case once, in parallel, durably.

The campaign file and its validation are :mod:`cosim.campaign.spec`'s;
the folder's layout and durability rules :mod:`cosim.campaign.store`'s.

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
    MANIFEST,
    commit_run,
    is_finished,
    metrics_row,
    prepare_out_dir,
    run_dir,
    write_runs_table,
)
from cosim.campaign.worker import execute_case, failure_payload, timeout_message
from cosim.errors import ConfigError, CosimError
from cosim.plant.shipped import build_fmus
from cosim.results.files import (
    FolderLock,
    ensure_writable_folder,
    remove_stale_temp_files,
    write_json_atomic,
)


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

#: ``runs.parquet`` is rewritten at most this often while running [s] (and always at the end).
TABLE_EVERY_S = 1.0
#: A case whose worker died is tried this many times before it is recorded as failed.
MAX_ATTEMPTS = 3
#: With a run timeout T, a run its worker has not returned after ``2 T + STUCK_GRACE_S`` is recorded as
#: ``timeout`` by the parent, which ends the worker (stuck in native code no signal reaches) [s].
STUCK_GRACE_S = 30.0


def run_campaign(
    campaign: Campaign,
    out_dir: Path,
    executor=None,
    *,
    jobs: int | None = None,
    resume: bool = False,
    retry_failed: bool = False,
    overwrite: bool = False,
    progress: Progress | None = None,
    run_timeout_s: float | None = None,
) -> CampaignResult:
    """Run every case of ``campaign`` into ``out_dir`` (see the module docstring).

    Parameters
    ----------
    executor : cosim.campaign.executors.LocalExecutor or DaskExecutor, optional
        Where runs execute; default a :class:`~cosim.campaign.executors.LocalExecutor` with ``jobs`` processes.
    resume : bool
        Continue a campaign in ``out_dir``: finished runs are kept, the others run.
    retry_failed : bool
        With ``resume``, also rerun the cases recorded as failed.
    overwrite : bool
        Clear a previous campaign's folder first (not with ``resume``).
    progress : callable, optional
        ``progress(finished, failed, total, running)`` after each change.
    run_timeout_s : float, optional
        Stop a run after this many seconds: its worker ends it and writes what it
        recorded, status ``timeout``; a worker that cannot (stuck in native code)
        is ended by the parent after ``2 run_timeout_s + STUCK_GRACE_S`` and the run
        recorded as ``timeout`` (the other runs of that worker pool are run again, not charged).

    KeyboardInterrupt stops the workers, keeps what finished and writes the table;
    the result then has ``interrupted=True``.
    """
    out_dir = Path(out_dir)
    if retry_failed and not resume:
        raise ConfigError("--retry-failed reruns the failed runs of a campaign being resumed: it needs --resume")
    if run_timeout_s is not None and not 0 < run_timeout_s < float("inf"):
        raise ConfigError(f"--run-timeout: must be a positive number of seconds, got {run_timeout_s}")
    ensure_writable_folder(out_dir)
    run = _CampaignRun(campaign, out_dir, campaign.spec.figures, progress)
    run.run_timeout_s = run_timeout_s
    start = time.perf_counter()
    with FolderLock(out_dir, "campaign"):
        prepare_out_dir(campaign, out_dir, resume, overwrite)
        shutil.rmtree(out_dir / "runs" / ".staging", ignore_errors=True)
        remove_stale_temp_files(out_dir)  # (a parent killed mid-write leaves its temp file; the lock says it is gone)
        write_json_atomic(out_dir / MANIFEST, campaign.manifest())
        todo = run.scan_finished(retry_failed)
        write_runs_table(out_dir, run.rows)
        if todo:
            _prebuild_fmus()
            run.execute(todo, executor or LocalExecutor(jobs), own_executor=executor is None)
    run.result.wall_s = time.perf_counter() - start
    run.report(running=0)
    return run.result


class _CampaignRun:
    """One invocation of :func:`run_campaign`: its rows, counters and the cases in flight."""

    def __init__(self, campaign: Campaign, out_dir: Path, figures: bool, progress: Progress | None) -> None:
        self.campaign = campaign
        self.out_dir = out_dir
        self.figures = figures
        self.progress = progress
        self.result = CampaignResult(out_dir, len(campaign.cases))
        self.rows: dict[int, dict] = {}
        self.inflight: dict[Any, Case] = {}
        self.attempts: dict[int, int] = {}
        self.run_timeout_s: float | None = None
        self.running_since: dict[Any, float] = {}  # future -> when it was first seen running (the stuck check)
        #: Cases in flight when a local pool broke: any of them may have crashed it, so none is charged;
        #: each is run again alone (:meth:`_submit`), where a crash can only be its own.
        self.suspects: deque[Case] = deque()
        self.isolated: Case | None = None

    def report(self, running: int | None = None) -> None:
        if self.progress is not None:
            r = self.result
            self.progress(r.finished, r.failed, r.total, len(self.inflight) if running is None else running)

    def _record(self, case: Case, metrics: dict, ran: bool) -> None:
        self.rows[case.index] = metrics_row(metrics, case)
        if ran:
            self.result.ran += 1
        else:
            self.result.skipped += 1
        self.result.failed += self.rows[case.index]["status"] != "ok"

    def scan_finished(self, retry_failed: bool) -> deque[Case]:
        """Keep the runs already in the folder (a resume); the cases still to run."""
        todo: deque[Case] = deque()
        for case in self.campaign.cases:
            if not is_finished(self.out_dir, case.run_id):
                todo.append(case)
                continue
            try:
                metrics = json.loads((run_dir(self.out_dir, case.run_id) / "metrics.json").read_text())
            except (OSError, json.JSONDecodeError):  # not written by this module: run it again
                metrics = None
            if metrics is None or (retry_failed and metrics.get("status") != "ok"):
                shutil.rmtree(run_dir(self.out_dir, case.run_id))
                todo.append(case)
            else:
                self._record(case, metrics, ran=False)
        return todo

    def _task(self, case: Case) -> dict:
        return {"run_id": case.run_id, "case": case.index, "values": case.values, "config": case.config,
                "figures": self.figures, "run_timeout_s": self.run_timeout_s}

    def execute(self, todo: deque[Case], executor, own_executor: bool) -> None:
        """Run ``todo`` on ``executor``, committing each run as it finishes."""
        last_table = time.monotonic()
        window = max(2, 2 * executor.workers)
        self.report()
        try:
            while todo or self.inflight or self.suspects:
                self._submit(todo, executor, window)
                done = executor.wait(list(self.inflight), timeout=0.5)
                todo.extendleft(reversed(self._collect(done, executor)))
                todo.extendleft(reversed(self._end_stuck(executor)))
                if done:
                    self.report()
                    if time.monotonic() - last_table >= TABLE_EVERY_S:
                        write_runs_table(self.out_dir, self.rows)
                        last_table = time.monotonic()
        except KeyboardInterrupt:
            self.result.interrupted = True
            executor.close(cancel=True)
            own_executor = False
        finally:
            write_runs_table(self.out_dir, self.rows)
            if own_executor:
                executor.close()
            try:
                (self.out_dir / "runs" / ".staging").rmdir()
            except OSError:
                pass

    def _submit(self, todo: deque[Case], executor, window: int) -> None:
        """Fill the workers: with suspects of a broken pool, one of them alone at a time; else up to ``window``."""
        if self.suspects:
            if not self.inflight:
                self.isolated = self.suspects.popleft()
                self.inflight[executor.submit(execute_case, self._task(self.isolated))] = self.isolated
            return
        while todo and len(self.inflight) < window:
            case = todo.popleft()
            self.inflight[executor.submit(execute_case, self._task(case))] = case

    def _collect(self, done, executor) -> list[Case]:
        """Commit the finished runs; the cases to run again (their worker died).

        A broken local pool fails every case in flight, and cannot tell which
        one crashed it: those become suspects, uncharged, each run again alone.
        Only a case whose worker died while it ran alone (or a Dask task its
        scheduler gave up on) is charged an attempt.
        """
        lost: list[Case] = []
        for fut in done:
            case = self.inflight.pop(fut)
            alone, self.isolated = case is self.isolated, (None if case is self.isolated else self.isolated)
            task = self._task(case)
            try:
                payload = executor.result(fut)
            except WorkerLost as exc:
                if executor.broken and not alone:
                    self.suspects.append(case)  # (not charged: any case in flight may have broken the pool)
                    continue
                self.attempts[case.index] = self.attempts.get(case.index, 0) + 1
                if self.attempts[case.index] < MAX_ATTEMPTS:
                    (self.suspects if executor.broken else lost).append(case)
                    continue
                payload = failure_payload(task, exc, f"the worker running it died ({MAX_ATTEMPTS} times, running alone)"
                                          if executor.broken else "the worker running it died")
            except Exception as exc:  # noqa: BLE001 - recorded as a failed run
                payload = failure_payload(task, exc, "")
            self._record(case, commit_run(self.out_dir, case.run_id, payload["files"]), ran=True)
        if executor.broken:
            self.suspects.extend(self.inflight.values())
            self.inflight.clear()
            self.isolated = None
            executor.restart()
        return lost


    def _end_stuck(self, executor) -> list[Case]:
        """Record the runs past ``2 T + STUCK_GRACE_S`` as ``timeout`` and end their workers; the cases to run again.

        Ending a local worker restarts the pool, so the other runs in flight are
        run again (not charged an attempt: they did nothing wrong). On Dask the
        task is cancelled; a worker thread stuck in native code stays busy.
        """
        if self.run_timeout_s is None:
            return []
        now, limit = time.monotonic(), 2 * self.run_timeout_s + STUCK_GRACE_S
        for future in [f for f in self.running_since if f not in self.inflight]:
            del self.running_since[future]
        stuck = []
        for future in self.inflight:
            if future.running() or future.done():
                started = self.running_since.setdefault(future, now)
                if now - started > limit:
                    stuck.append(future)
        if not stuck:
            return []
        for future in stuck:
            case = self.inflight.pop(future)
            self.running_since.pop(future, None)
            payload = failure_payload(self._task(case), TimeoutError(f"its worker did not return within {limit:g} s"),
                                      timeout_message(self.run_timeout_s, "stuck in a call no signal ends"), "timeout")
            self._record(case, commit_run(self.out_dir, case.run_id, payload["files"]), ran=True)
            future.cancel()
        if getattr(executor, "name", "") != "local":
            return []
        again = list(self.inflight.values())
        self.inflight.clear()
        self.running_since.clear()
        executor.restart()
        return again


def _prebuild_fmus() -> None:
    """Build the FMUs once in the parent, so parallel workers never race to build them."""
    try:
        build_fmus()
    except CosimError as exc:
        raise ConfigError(f"the plant FMUs could not be built: {exc}") from None
