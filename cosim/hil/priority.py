"""Process priority for a real-time runtime (the HIL controller and the ESC emulator)."""

from __future__ import annotations

import os


def set_priority(nice: int | None, log, realtime: int | None = None) -> None:
    """Ask for the CPU first, as a real-time runtime does; warn (and go on) if not permitted.

    ``realtime``: SCHED_FIFO priority 1..99 (Linux; the kernel's RT throttling
    still leaves 5 % of each second to other tasks). ``nice``: the CFS nice value.
    """
    if realtime is not None:
        try:
            os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(realtime))
            log(f"process priority: SCHED_FIFO {realtime}")
        except (AttributeError, PermissionError, OSError) as exc:
            log(f"process priority: cannot set SCHED_FIFO {realtime} ({exc}); running at the default priority")
    if nice is not None:
        try:
            os.setpriority(os.PRIO_PROCESS, 0, nice)
            log(f"process priority: nice {nice}")
        except (PermissionError, OSError) as exc:
            log(f"process priority: cannot set nice {nice} ({exc}); running at the default priority")
