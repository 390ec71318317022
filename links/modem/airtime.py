"""How long bits take on an underwater channel: serialization, propagation, a message's air time.

Exact integer nanoseconds on the virtual clock (rational arithmetic, no float
drift), shared by the network (:mod:`links.modem.network`), which schedules
transmissions, and the medium access rules (:mod:`links.modem.mac`), which
size TDMA slots from the same figures.
"""

from __future__ import annotations

import math
from collections.abc import Iterable
from fractions import Fraction

from links.clock import NS_PER_S


def serialization_ns(wire_bytes: int, bitrate_bps: float) -> int:
    """Time to clock ``wire_bytes`` onto the wire: ``ceil(bits * 1e9 / bitrate)`` ns, exact."""
    if math.isinf(bitrate_bps) or wire_bytes == 0:
        return 0
    return math.ceil(Fraction(wire_bytes * 8 * NS_PER_S) / Fraction(bitrate_bps))


def propagation_ns(range_m: float, speed_mps: float) -> int:
    """``range / speed`` in ns, nearest (ties to even), exact rational arithmetic."""
    if math.isinf(speed_mps) or range_m == 0:
        return 0
    return round(Fraction(range_m) * NS_PER_S / Fraction(speed_mps))


def airtime_ns(fragment_wire_bytes: Iterable[int], bitrate_bps: float) -> int:
    """Air time of a message whose fragments (wire bytes each, overhead included) go back to back."""
    return sum(serialization_ns(size, bitrate_bps) for size in fragment_wire_bytes)
