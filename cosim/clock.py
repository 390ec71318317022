"""The one virtual clock: integer nanoseconds.

Control periods (50 ms), FMU communication steps and message arrivals are all
integers, so a 50 ms period is exactly 20 FMU steps of 2.5 ms for ever, with no
float drift (the libcosim convention).
"""

from __future__ import annotations

from cosim.errors import ConfigError
from links.clock import (  # the time base lives in the bottom layer, which the network uses too
    NS_PER_S,
    to_ns,
)

__all__ = ["NS_PER_S", "decimation", "to_ns", "to_s"]


def to_s(ns: int) -> float:
    """Integer nanoseconds to float seconds (for outputs only)."""
    return ns / NS_PER_S


def decimation(period_ns: int, step_ns: int, what: str = "step") -> int:
    """How many ``step_ns`` fit into ``period_ns``; an error names ``what`` if not exactly."""
    if step_ns <= 0:
        raise ConfigError(f"{what}: step must be positive, got {step_ns} ns")
    if period_ns % step_ns:
        raise ConfigError(
            f"{what}: step {to_s(step_ns)} s does not divide the period {to_s(period_ns)} s"
        )
    return period_ns // step_ns
