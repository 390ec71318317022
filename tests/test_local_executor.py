"""The local executor's workers live as long as it does: no retirement, so no lost replacement (CPython gh-115634).

CPython's ``ProcessPoolExecutor`` with ``max_tasks_per_child`` can leave the
pool with no worker while tasks are queued (a stale idle token stops the
replacement of a retired worker); a 120-trial tuning hung so. ``LocalExecutor``
does not retire its workers by default.
"""

from __future__ import annotations

import time

from cosim.campaign.executors import LocalExecutor


def test_many_queued_runs_finish_on_the_default_pool():
    with LocalExecutor(2) as executor:
        futures = [executor.submit(abs, -i) for i in range(200)]
        pending, deadline = set(futures), time.monotonic() + 120
        while pending and time.monotonic() < deadline:
            pending -= executor.wait(list(pending), timeout=0.5)
        assert not pending, f"{len(pending)} of 200 queued tasks never ran"
        assert [executor.result(f) for f in futures] == list(range(200))
        assert executor.max_tasks_per_child is None  # (a retiring pool is what hangs: see the module docstring)
