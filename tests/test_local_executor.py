"""The local executor's worker pool: retired workers are replaced (CPython gh-115634).

CPython's ``ProcessPoolExecutor`` with ``max_tasks_per_child`` can leave the
pool with no worker while tasks are queued (a stale idle token stops the
replacement); ``LocalExecutor`` fills the pool back up itself.
"""

from __future__ import annotations

import time

from cosim.campaign.executors import LocalExecutor


def test_queued_runs_finish_when_every_worker_retires_at_its_task_limit():
    # (the upstream reproducer: one worker, two tasks per child, ten tasks queued at once; before, it hung after two)
    with LocalExecutor(1, max_tasks_per_child=2) as executor:
        futures = [executor.submit(abs, -i) for i in range(10)]
        pending, deadline = set(futures), time.monotonic() + 120
        while pending and time.monotonic() < deadline:
            pending -= executor.wait(list(pending), timeout=0.5)
        assert not pending, f"{len(pending)} of 10 queued tasks never ran"
        assert [executor.result(f) for f in futures] == list(range(10))
