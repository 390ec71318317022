"""The integer-nanosecond time base of the virtual clock.

The modem network runs on it, and the co-simulation above this package builds
its clock on the same two definitions, so both count time alike.
"""

from __future__ import annotations

NS_PER_S = 1_000_000_000


def to_ns(seconds: float) -> int:
    """Seconds to integer nanoseconds, rounded to the nearest nanosecond."""
    return int(round(seconds * NS_PER_S))
