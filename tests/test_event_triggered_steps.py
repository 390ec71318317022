"""Event-triggered sending: every dual step is the rounds elapsed times one rate both ends of an edge share.

The stall of issue 22 (the event-triggered sender over EvoLogics, about 0.9 m
apart): the elapsed step scale was capped at ``max_dual_step_scale`` (4
periods in docking_acoustic) while a vehicle whose plan held still sent only
every ``keepalive_rounds`` (10). Its neighbour stepped 4 of every 10 periods
of its data, the other end of the edge every period of the other's: the two
copies of each dual grew at different rates and the vehicles stopped short.
Raising the cap to ``keepalive_rounds`` cured that but made every step over
the WHOI modem, whose TDMA cycle (12 periods) spaces all data beyond either
cap, 2.5 times longer, and the prices diverged. The rule now: the elapsed
rounds times ``min(1, max_dual_step_scale / T)``, ``T`` the MAC cycle in
rounds (at least ``send_period_rounds``), capped at the keep-alive rounded up
to whole cycles (docs/cone_tightening.md).
"""

from __future__ import annotations

import pytest

from cosim.config.scenario import NegotiationConfig, load_scenario
from cosim.config.spec import resolve_run
from cosim.negotiation.protocols import DelayTolerant

PERIOD_NS = 50_000_000
EVOLOGICS_CYCLE_NS = 200_000_000  # 4 periods (docking_acoustic's TDMA cycle over the EvoLogics preset)
WHOI_CYCLE_NS = 600_000_000  # 12 periods


def event_config(**fields) -> NegotiationConfig:
    """docking_acoustic's dual steps with the campaign's event-triggered sending."""
    settings = {"protocol": "delay_tolerant", "send_threshold_m": 0.02, "keepalive_rounds": 10,
                "dual_step_gain": 1.6, "max_dual_step_scale": 4} | fields
    return NegotiationConfig(**settings)


def scale_after_silence(config: NegotiationConfig, silent_rounds: int, mac_cycle_ns: int | None = None) -> float:
    """The step scale of v1 with v2's data ``silent_rounds`` after v2's data last stepped v1's duals."""
    protocol = DelayTolerant({}, None, PERIOD_NS, config, charge_solver_time=False, mac_cycle_ns=mac_cycle_ns)
    protocol._last_step_round[("v1", "v2")] = 100
    return protocol._step_scale("v1", "v2", 100 + silent_rounds)


def gain_over(config: NegotiationConfig, intervals: list[int], mac_cycle_ns: int | None) -> float:
    """The sum of the step scales of a copy whose neighbour's data came ``intervals`` rounds apart."""
    return sum(scale_after_silence(config, e, mac_cycle_ns) for e in intervals)


@pytest.mark.parametrize(("cycle_ns", "one", "other"), [
    (EVOLOGICS_CYCLE_NS, [4] * 6, [12, 12]),  # one vehicle sends on every slot, the other only on its keep-alive
    (EVOLOGICS_CYCLE_NS, [4] * 6, [4, 8, 12]),
    (WHOI_CYCLE_NS, [6] * 4, [12, 12]),
    (None, [1] * 20, [10, 10]),  # no MAC cycle: a send every round against a keep-alive every 10
])
def test_both_copies_gain_the_same_per_round_whatever_the_two_send_intervals(cycle_ns, one, other):
    assert sum(one) == sum(other)
    assert gain_over(event_config(), one, cycle_ns) == pytest.approx(gain_over(event_config(), other, cycle_ns))


def test_over_evologics_a_keepalive_silence_is_stepped_in_full():
    config = event_config()
    assert scale_after_silence(config, 4, EVOLOGICS_CYCLE_NS) == pytest.approx(1.6 * 4)  # one TDMA cycle
    assert scale_after_silence(config, 12, EVOLOGICS_CYCLE_NS) == pytest.approx(1.6 * 12)  # the keep-alive's slot
    assert scale_after_silence(config, 40, EVOLOGICS_CYCLE_NS) == pytest.approx(1.6 * 12)  # lost: capped there


def test_over_whoi_a_message_every_cycle_steps_as_periodic_sending_does():
    config = event_config()
    periodic = NegotiationConfig(protocol="delay_tolerant", dual_step_gain=1.6, max_dual_step_scale=4)
    for silence in (12, 24, 36):  # a cycle; a lost message or two
        assert scale_after_silence(config, silence, WHOI_CYCLE_NS) == pytest.approx(1.6 * 4)
        assert scale_after_silence(periodic, silence, WHOI_CYCLE_NS) == pytest.approx(1.6 * 4)
    assert scale_after_silence(config, 6, WHOI_CYCLE_NS) == pytest.approx(1.6 * 2)  # half a cycle: half a step


def test_the_send_period_is_the_cycle_without_a_mac_cycle():
    config = event_config(send_period_rounds=8)
    assert scale_after_silence(config, 8) == pytest.approx(1.6 * 4)  # rate 4 / 8
    assert scale_after_silence(config, 16) == pytest.approx(1.6 * 8)  # the keep-alive (10) rounded up to 2 periods
    assert scale_after_silence(config, 24) == pytest.approx(1.6 * 8)


def test_the_first_step_with_a_neighbours_data_is_unscaled():
    protocol = DelayTolerant({}, None, PERIOD_NS, event_config(), charge_solver_time=False, mac_cycle_ns=WHOI_CYCLE_NS)
    assert protocol._step_scale("v1", "v2", 7) == pytest.approx(1.6)


def test_without_event_triggering_the_cap_is_as_configured():
    periodic = NegotiationConfig(protocol="delay_tolerant", dual_step_gain=1.6, max_dual_step_scale=4)
    for cycle_ns in (None, EVOLOGICS_CYCLE_NS, WHOI_CYCLE_NS):
        assert scale_after_silence(periodic, 3, cycle_ns) == 1.6 * 3
        assert scale_after_silence(periodic, 12, cycle_ns) == 1.6 * 4
    no_keepalive = NegotiationConfig(protocol="delay_tolerant", send_threshold_m=0.02, max_dual_step_scale=4)
    assert scale_after_silence(no_keepalive, 12, WHOI_CYCLE_NS) == pytest.approx(4.0)  # (gain 1)


@pytest.mark.parametrize(("scenario", "overrides", "cycle_ns"), [
    ("docking_acoustic", [], EVOLOGICS_CYCLE_NS),
    ("docking_acoustic", ["network.preset=acoustic_whoi_micromodem"], WHOI_CYCLE_NS),
    ("docking_acoustic", ["network.mac=csma"], None),  # a MAC without a cycle
    ("docking", [], None),  # the ideal link: no MAC
])
def test_the_run_hands_the_protocol_its_mac_cycle(scenario, overrides, cycle_ns):
    assert resolve_run(load_scenario(scenario, overrides)).negotiation.mac_cycle_ns == cycle_ns
