"""The wall clock as the control loop's pacer: a release grid, deadlines, and their statistics.

Step ``k`` is released at ``t0 + k dt`` and is *on time* if its commands were
on the bus before the next release ``t0 + (k+1) dt``; otherwise it is a
deadline miss (the next step then starts at once; the release grid does not
move). Reported (:meth:`WallClockPacer.metrics`): ``deadline_misses``,
``on_time_fraction``, ``period_jitter_ms_p50/p99`` (``|period between
consecutive command sends - dt|``), ``latency_ms_p50/p99`` (release to send).
"""

from __future__ import annotations

import time
from collections.abc import Callable

import numpy as np

#: Longest sleep between checks of a stop request while waiting for a release [s].
STOP_POLL_S = 0.01


def percentile(values, q: float) -> float | None:
    """The ``q``-th percentile of ``values``, None for no values."""
    return float(np.percentile(values, q)) if len(values) else None


class WallClockPacer:
    """Releases step ``k`` at ``t0 + k * period_s`` (wall clock) and times each step's send.

    Parameters
    ----------
    period_s : float
        The control period.
    stop_requested : callable
        True when a stop was asked for (a signal): waiting ends at once.
    on_start : callable, optional
        Called when the clock starts (``t0``), e.g. to set a frame clock's epoch.
    """

    def __init__(self, period_s: float, stop_requested: Callable[[], bool] = lambda: False,
                 on_start: Callable[[], None] | None = None) -> None:
        self.period_s = period_s
        self._stop_requested = stop_requested
        self._on_start = on_start
        self.t0 = 0.0
        self._released = 0.0
        self.send_times_s: list[float] = []
        self.latencies_s: list[float] = []
        self.misses = 0
        self.consecutive_misses = 0

    def start(self) -> None:
        self.t0 = time.monotonic()
        if self._on_start is not None:
            self._on_start()

    def wait(self, k: int) -> None:
        release = self.t0 + k * self.period_s
        while not self._stop_requested():
            wait = release - time.monotonic()
            if wait <= 0:
                break
            time.sleep(min(wait, STOP_POLL_S))
        self._released = time.monotonic()

    def sent(self, k: int) -> dict[str, float | bool]:
        sent_at = time.monotonic()
        late = sent_at > self.t0 + (k + 1) * self.period_s
        self.misses += late
        self.consecutive_misses = self.consecutive_misses + 1 if late else 0
        self.send_times_s.append(sent_at - self.t0)
        self.latencies_s.append(sent_at - self._released)
        return {"latency_ms": (sent_at - self._released) * 1e3, "deadline_miss": bool(late)}

    def metrics(self, steps: int) -> dict:
        """Deadline and jitter figures over ``steps`` recorded steps (see the module docstring)."""
        periods = np.diff(self.send_times_s) if len(self.send_times_s) > 1 else np.zeros(0)
        jitter_ms = np.abs(periods - self.period_s) * 1e3
        latency_ms = np.asarray(self.latencies_s) * 1e3
        return {
            "deadline_misses": int(self.misses),
            "on_time_fraction": (steps - self.misses) / steps if steps else None,
            "period_jitter_ms_p50": percentile(jitter_ms, 50),
            "period_jitter_ms_p99": percentile(jitter_ms, 99),
            "latency_ms_p50": percentile(latency_ms, 50),
            "latency_ms_p99": percentile(latency_ms, 99),
        }
