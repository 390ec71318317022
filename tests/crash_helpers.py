"""A campaign worker task that really crashes its process for one marked case (issue 23, A4).

Importable by spawned workers (light: the run's modules load only for the cases that run).
"""

from __future__ import annotations

import ctypes

#: The swept value that marks the case whose worker dies of SIGSEGV.
CRASH_KEY, CRASH_VALUE = "controller.L", 3


def crash_or_run(task: dict) -> dict:
    """Dereference NULL (a real segfault of the worker process) for the marked case; else run it."""
    if task["values"].get(CRASH_KEY) == CRASH_VALUE:
        ctypes.string_at(0)  # SIGSEGV
    from cosim.campaign.worker import execute_case

    return execute_case(task)
