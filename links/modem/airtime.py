"""How long bits take on an underwater channel: serialization, propagation, a message's air time.

Exact integer nanoseconds on the virtual clock (rational arithmetic, no float
drift), shared by the network (:mod:`links.modem.network`), which schedules
transmissions, and the medium access rules (:mod:`links.modem.mac`), which
size TDMA slots from the same figures.

A float is an exact rational (``float.as_integer_ratio``), so each figure is
computed in integers: the same value :class:`fractions.Fraction` arithmetic
gives (a test checks it), in a fraction of its time (the network computes
several per message).
"""

from __future__ import annotations

import math
from collections.abc import Iterable
from fractions import Fraction

from links.clock import NS_PER_S


def _ratio(value: float) -> tuple[int, int]:
    """``value`` as an exact ``(numerator, denominator)``, denominator > 0."""
    try:
        return value.as_integer_ratio()
    except AttributeError:  # (a number type without it: numpy integers before 2.0, say)
        return Fraction(value).as_integer_ratio()


def serialization_ns(wire_bytes: int, bitrate_bps: float) -> int:
    """Time to clock ``wire_bytes`` onto the wire: ``ceil(bits * 1e9 / bitrate)`` ns, exact."""
    if math.isinf(bitrate_bps) or wire_bytes == 0:
        return 0
    numerator, denominator = _ratio(bitrate_bps)
    return -(-(wire_bytes * 8 * NS_PER_S * denominator) // numerator)


def propagation_ns(range_m: float, speed_mps: float) -> int:
    """``range / speed`` in ns, nearest (ties to even), exact rational arithmetic."""
    if math.isinf(speed_mps) or range_m == 0:
        return 0
    range_num, range_den = _ratio(range_m)
    speed_num, speed_den = _ratio(speed_mps)
    return _round_half_even(range_num * NS_PER_S * speed_den, range_den * speed_num)


def _round_half_even(numerator: int, denominator: int) -> int:
    """``round(Fraction(numerator, denominator))``: the nearest integer, ties to even."""
    if denominator < 0:
        numerator, denominator = -numerator, -denominator
    quotient, remainder = divmod(numerator, denominator)
    twice = 2 * remainder
    if twice > denominator or (twice == denominator and quotient % 2 == 1):
        quotient += 1
    return quotient


def airtime_ns(fragment_wire_bytes: Iterable[int], bitrate_bps: float) -> int:
    """Air time of a message whose fragments (wire bytes each, overhead included) go back to back."""
    total = 0
    for size in fragment_wire_bytes:  # (a loop: most messages are one fragment, and a generator costs more)
        total += serialization_ns(size, bitrate_bps)
    return total
