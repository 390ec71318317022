"""Where campaign runs execute: local worker processes, or a Dask cluster.

Both executors have the same small interface, used by :func:`cosim.campaign.run_campaign`:

- ``submit(fn, arg) -> future``; ``wait(futures, timeout) -> done futures``;
  ``result(future)`` (raises :class:`WorkerLost` if the worker died);
- ``workers`` (how many runs can go at once), ``broken`` and ``restart()``
  (after a worker process died), ``close(cancel=False)``.

:class:`LocalExecutor` is a :class:`concurrent.futures.ProcessPoolExecutor` with
a ``spawn`` context (CasADi and FMPy do not like ``fork``), workers that live as
long as the executor (no ``max_tasks_per_child``: see :class:`LocalExecutor`),
one BLAS thread per worker, workers that ignore Ctrl-C (the parent decides) and
die with the parent (``PR_SET_PDEATHSIG``, and a watcher thread as a fallback),
so a ``kill -9`` of the parent leaves no orphans.

:class:`DaskExecutor` starts a ``LocalCluster(n_workers=N, threads_per_worker=1,
processes=True)`` or joins a scheduler (``tcp://HOST:PORT``). Dask is an optional
extra: ``pip install 'dock-cosim[dask]'``.
"""

from __future__ import annotations

import concurrent.futures as cf
import ctypes
import logging
import multiprocessing
import os
import signal
import threading
import time
from concurrent.futures.process import BrokenProcessPool
from typing import Any, Callable

from cosim.errors import ConfigError, CosimError


class WorkerLost(CosimError):
    """The worker running a task died (crash, OOM kill) before it returned."""


def default_jobs() -> int:
    """The cores this process may use."""
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except AttributeError:  # pragma: no cover - not Linux
        return max(1, os.cpu_count() or 1)


# -- local processes -------------------------------------------------------------------


def _worker_init(parent_pid: int) -> None:
    """In each worker: ignore Ctrl-C, and exit when the parent goes away."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    try:
        libc = ctypes.CDLL("libc.so.6", use_errno=True)
        libc.prctl(1, signal.SIGKILL)  # PR_SET_PDEATHSIG
    except OSError:  # pragma: no cover - not Linux/glibc
        pass

    def watch() -> None:
        while True:
            if os.getppid() != parent_pid:
                os._exit(1)
            time.sleep(0.5)

    threading.Thread(target=watch, name="parent-watch", daemon=True).start()
    if os.getppid() != parent_pid:  # the parent died before the watcher started
        os._exit(1)


class LocalExecutor:
    """Worker processes on this machine.

    Parameters
    ----------
    jobs : int, optional
        Worker processes (default: the core count).
    max_tasks_per_child : int, optional
        Replace a worker after this many runs (default None: workers live as
        long as the executor, keeping their imports and built solvers). Not
        set by default: CPython's pool (3.11 to 3.15b3, gh-115634) may then
        spawn no replacement, and once every worker has retired the queued
        runs wait forever (a 120-trial tuning hung so in its re-check).
    start_method : str
        ``spawn`` (default) or ``forkserver``.
    """

    name = "local"

    def __init__(self, jobs: int | None = None, max_tasks_per_child: int | None = None, start_method: str = "spawn") -> None:
        jobs = default_jobs() if jobs is None else jobs
        if jobs < 1:
            raise ConfigError(f"-j: need at least 1 worker process, got {jobs}")
        if start_method not in ("spawn", "forkserver"):
            raise ConfigError(f"start method must be spawn or forkserver (fork is unsafe with CasADi/FMPy), got {start_method!r}")
        for var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
            os.environ.setdefault(var, "1")  # inherited by the workers: one core each
        self.workers = jobs
        self.max_tasks_per_child = max_tasks_per_child
        self.context = multiprocessing.get_context(start_method)
        self._pool = self._new_pool()

    def _new_pool(self) -> cf.ProcessPoolExecutor:
        return cf.ProcessPoolExecutor(
            max_workers=self.workers, mp_context=self.context, initializer=_worker_init,
            initargs=(os.getpid(),), max_tasks_per_child=self.max_tasks_per_child,
        )

    def submit(self, fn: Callable, arg: Any) -> cf.Future:
        try:
            return self._pool.submit(fn, arg)
        except BrokenProcessPool:
            self.restart()
            return self._pool.submit(fn, arg)

    def wait(self, futures: list, timeout: float) -> set:
        done, _ = cf.wait(futures, timeout=timeout, return_when=cf.FIRST_COMPLETED)
        return done

    def result(self, future: cf.Future) -> Any:
        try:
            return future.result()
        except BrokenProcessPool as exc:
            raise WorkerLost(f"a worker process died ({exc})") from None

    @property
    def broken(self) -> bool:
        return bool(getattr(self._pool, "_broken", False))

    def restart(self) -> None:
        self._kill()
        self._pool = self._new_pool()

    def _kill(self) -> None:
        processes = list((getattr(self._pool, "_processes", None) or {}).values())
        self._pool.shutdown(wait=False, cancel_futures=True)
        for p in processes:
            if p.is_alive():
                p.kill()
        for p in processes:
            p.join(timeout=5)

    def close(self, cancel: bool = False) -> None:
        """Stop the workers: wait for them, or (``cancel``) kill them and drop what is queued."""
        if cancel:
            self._kill()
        else:
            self._pool.shutdown(wait=True)

    def __enter__(self) -> "LocalExecutor":
        return self

    def __exit__(self, *exc) -> None:
        self.close(cancel=exc[0] is not None)


# -- Dask ------------------------------------------------------------------------------


def _import_distributed():
    """``distributed``, imported on demand: an optional extra, and 0.5 s of imports (``python -X importtime``)."""
    try:
        import distributed
    except ImportError:
        raise ConfigError("the Dask executor needs the optional extra: pip install 'dock-cosim[dask]'") from None
    return distributed


class DaskExecutor:
    """Runs on a Dask cluster: a new ``LocalCluster`` (``n_local`` workers) or ``scheduler``.

    With ``scheduler``, the workers need this package (and a C compiler, to build the
    FMUs once) in their environment; results come back to the parent, which alone
    writes the campaign folder, so the workers need no shared filesystem.
    """

    name = "dask"

    def __init__(self, n_local: int | None = None, scheduler: str | None = None, dashboard: bool = False) -> None:
        if (n_local is None) == (scheduler is None):
            raise ConfigError("Dask executor: give exactly one of --dask-local N or --scheduler tcp://HOST:PORT")
        distributed = _import_distributed()
        self._cluster = None
        if n_local is not None:
            if n_local < 1:
                raise ConfigError(f"--dask-local: need at least 1 worker, got {n_local}")
            self._cluster = distributed.LocalCluster(
                n_workers=n_local, threads_per_worker=1, processes=True,
                dashboard_address=":0" if dashboard else None, silence_logs=logging.ERROR,
            )
            self.client = distributed.Client(self._cluster)
        else:
            try:
                self.client = distributed.Client(scheduler, timeout="10s")
            except (OSError, TimeoutError) as exc:
                raise ConfigError(f"--scheduler {scheduler}: cannot connect: {exc}") from None
        self._distributed = distributed
        self._counter = 0

    @property
    def workers(self) -> int:
        info = self.client.scheduler_info()
        threads = sum(w.get("nthreads", 1) for w in info.get("workers", {}).values())
        return max(1, threads)

    @property
    def dashboard_link(self) -> str | None:
        return getattr(self.client, "dashboard_link", None)

    def submit(self, fn: Callable, arg: Any):
        self._counter += 1
        key = f"cosim-run-{arg.get('run_id', 'task') if isinstance(arg, dict) else 'task'}-{self._counter}"
        return self.client.submit(fn, arg, key=key, pure=False)

    def wait(self, futures: list, timeout: float) -> set:
        if not futures:
            return set()
        try:
            done, _ = self._distributed.wait(futures, timeout=timeout, return_when="FIRST_COMPLETED")
        except TimeoutError:
            return set()
        return set(done)

    def result(self, future) -> Any:
        try:
            return future.result()
        except self._distributed.KilledWorker as exc:
            raise WorkerLost(f"Dask gave up on the task after its workers died ({exc})") from None
        finally:
            future.release()

    broken = False

    def restart(self) -> None:  # Dask reschedules tasks of dead workers itself
        pass

    def close(self, cancel: bool = False) -> None:
        try:
            if cancel:
                futures = list(self.client.futures.values()) if hasattr(self.client, "futures") else []
                if futures:
                    self.client.cancel(futures)
            self.client.close()
        finally:
            if self._cluster is not None:
                self._cluster.close()

    def __enter__(self) -> "DaskExecutor":
        return self

    def __exit__(self, *exc) -> None:
        self.close(cancel=exc[0] is not None)


def make_executor(jobs: int | None = None, dask_local: int | None = None, scheduler: str | None = None):
    """The executor the CLI options ask for (local processes unless a Dask option is given)."""
    if dask_local is not None or scheduler is not None:
        if dask_local is not None and scheduler is not None:
            raise ConfigError("--dask-local and --scheduler exclude each other")
        return DaskExecutor(dask_local, scheduler, dashboard=True)
    return LocalExecutor(jobs)


__all__ = ["DaskExecutor", "LocalExecutor", "WorkerLost", "default_jobs", "make_executor"]
