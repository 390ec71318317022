"""Event-triggered sending: a sender's chosen silence (up to its keep-alive) is stepped in full by the elapsed rule.

The stall of issue 22 (the event-triggered sender over EvoLogics, about 0.9 m
apart): the elapsed step scale was capped at ``max_dual_step_scale`` (4
periods in docking_acoustic) while a vehicle whose plan held still sent only
every ``keepalive_rounds`` (10). Its neighbour stepped 4 of every 10 periods
of its data, the other end of the edge every period of the other's: the two
copies of each dual grew at different rates and the vehicles stopped short.
"""

from __future__ import annotations

import pytest

from cosim.config.scenario import NegotiationConfig
from cosim.negotiation.protocols import DelayTolerant


def scale_after_silence(config: NegotiationConfig, silent_rounds: int) -> float:
    protocol = DelayTolerant({}, None, 50_000_000, config, charge_solver_time=False)
    protocol._last_step_round[("v1", "v2")] = 100
    return protocol._step_scale("v1", "v2", 100 + silent_rounds)


def test_a_keepalive_silence_is_stepped_in_full_beyond_the_cap():
    event = NegotiationConfig(protocol="delay_tolerant", send_threshold_m=0.02, keepalive_rounds=10,
                              dual_step_gain=1.6, max_dual_step_scale=4)
    assert scale_after_silence(event, 10) == pytest.approx(1.6 * 10)  # a keep-alive's silence, in full
    assert scale_after_silence(event, 40) == pytest.approx(1.6 * 10)  # a lost keep-alive: capped at its period


def test_without_event_triggering_the_cap_is_as_configured():
    periodic = NegotiationConfig(protocol="delay_tolerant", dual_step_gain=1.6, max_dual_step_scale=4)
    assert scale_after_silence(periodic, 12) == pytest.approx(1.6 * 4)
    no_keepalive = NegotiationConfig(protocol="delay_tolerant", send_threshold_m=0.02, max_dual_step_scale=4)
    assert scale_after_silence(no_keepalive, 12) == pytest.approx(4.0)  # (gain 1)
