"""A MAC is one object the network asks; the scenario's network section is resolved once."""

from __future__ import annotations

import pickle
from collections.abc import Hashable, Sequence
from typing import ClassVar

import pytest

from cosim.config.scenario import load_scenario
from cosim.negotiation.transports import NetworkTransport, make_transport
from links.errors import LinkConfigError
from links.modem.mac import (
    TRANSMIT,
    Attempt,
    CarrierBusy,
    MacDecision,
    MacEvent,
    OnAir,
    TdmaSchedule,
    drop_message,
    wait_or_transmit,
)
from links.modem.model import LinkParams
from links.modem.network import Network, SharedMedium, fully_connected

MS = 1_000_000


class EvenStarts:
    """A MAC defined here, not in links.modem: messages start only at multiples of ``period_ns``.

    A message whose air time is over ``longest_ns`` is dropped with a cause of
    its own (``too_long``); receptions must end within one period of their
    start; every first transmission of a node is logged as a ``first_start`` row.
    """

    kind = "even_starts"
    needs_shared_medium: ClassVar[bool] = False
    drop_causes: ClassVar[tuple[str, ...]] = ("too_long",)

    def __init__(self, period_ns: int, longest_ns: int) -> None:
        self.period_ns = period_ns
        self.longest_ns = longest_ns
        self.opened_with: list = []

    def open(self, seed: int, senders: Sequence[int], carrier_busy: CarrierBusy) -> "_EvenStartsAgent":
        self.opened_with.append((seed, tuple(senders)))
        return _EvenStartsAgent(self)


class _EvenStartsAgent:
    def __init__(self, rule: EvenStarts) -> None:
        self.rule = rule
        self.started: set[int] = set()

    def attempt(self, message: Attempt, t_ns: int) -> MacDecision:
        if message.airtime_ns > self.rule.longest_ns:
            return drop_message("too_long")
        return wait_or_transmit(-t_ns % self.rule.period_ns, "defer", "even_start")

    def on_air(self, transmitter: Hashable, src: int, start_ns: int) -> OnAir:
        events = () if src in self.started else (MacEvent(start_ns, "first_start", self.rule.period_ns),)
        self.started.add(src)
        return OnAir(start_ns + self.rule.period_ns, events)


def test_a_mac_defined_outside_links_modem_plugs_into_the_network_as_one_object():
    params = LinkParams(bitrate_bps=8_000.0)  # 1 ms per byte
    rule = EvenStarts(period_ns=100 * MS, longest_ns=60 * MS)
    network = Network(fully_connected([1, 2], params), seed=7, mac=rule)
    assert rule.opened_with == [(7, (1, 2))] and network.mac is rule
    network.offer(30 * MS, 1, 2, bytes(50), 1)    # waits for 100 ms, 50 ms on the air
    network.offer(40 * MS, 2, 1, bytes(70), 2)    # 70 ms: too long
    network.offer(250 * MS, 2, 1, bytes(20), 3)   # waits for 300 ms
    delivered = network.deliveries_until(10**10)
    assert [(d.message_id, d.t_ns) for d in delivered] == [(1, 150 * MS), (3, 320 * MS)]
    assert network.counters.drops_by_cause["too_long"] == 1
    events = network.events_table().to_pydict()
    rows = list(zip(events["time_ns"], events["event"], events["src"], events["cause"], events["delay_ns"]))
    assert (30 * MS, "defer", 1, "even_start", 70 * MS) in rows
    assert (250 * MS, "defer", 2, "even_start", 50 * MS) in rows
    assert [r for r in rows if r[1] == "first_start"] == [(100 * MS, "first_start", 1, None, 100 * MS),
                                                           (300 * MS, "first_start", 2, None, 100 * MS)]
    assert [r[3] for r in rows if r[1] == "drop"] == ["too_long"]


def test_a_plugged_mac_reception_deadline_drops_late_receptions_as_outside_slot():
    params = LinkParams(bitrate_bps=8_000.0, propagation_speed_mps=1500.0)
    far = {1: (0.0, 0.0), 2: (0.0, 150.0)}  # 100 ms of propagation: past the 100 ms deadline
    network = Network(medium=SharedMedium(params, (1, 2)), seed=0, position_of=lambda node, t: far[node],
                      mac=EvenStarts(period_ns=100 * MS, longest_ns=60 * MS))
    network.offer(0, 1, (2,), bytes(10), 1)
    assert network.deliveries_until(10**10) == []
    assert network.counters.drops_by_cause["outside_slot"] == 1


def test_a_random_access_rule_on_directed_links_and_a_non_rule_are_refused():
    class Shouting(EvenStarts):
        needs_shared_medium = True

    with pytest.raises(LinkConfigError, match="even_starts needs a shared medium"):
        Network(fully_connected([1, 2], LinkParams(bitrate_bps=1000.0)), mac=Shouting(MS, MS))
    with pytest.raises(LinkConfigError, match="expected a medium access rule of links.modem.mac, got str"):
        Network(fully_connected([1, 2], LinkParams(bitrate_bps=1000.0)), mac="tdma")
    assert TRANSMIT == MacDecision() and not TRANSMIT.wait_ns and not TRANSMIT.drop


def test_the_network_section_is_resolved_once_and_the_transport_is_built_from_that_resolution():
    cfg = load_scenario("docking_acoustic")
    resolved = cfg.resolved_network()
    assert resolved is cfg.resolved_network()  # kept from validation, not resolved again
    assert not resolved.ideal and resolved.node_ids == {"v1": 1, "v2": 2}
    assert isinstance(resolved.mac, TdmaSchedule) and resolved.mac.schedule == (1, 2)
    assert resolved.mac.cycle_ns % (50 * MS) == 0  # cycle_quantum_ms: 50
    assert set(resolved.links) == {("v1", "v2"), ("v2", "v1")} and resolved.shared_medium is not None
    assert resolved.message_wire_bytes and all(size <= resolved.shared_medium.mtu_bytes for size in resolved.message_wire_bytes)
    transport = make_transport(resolved, {"v1": ("v2",), "v2": ("v1",)}, cfg.seed)
    assert isinstance(transport, NetworkTransport) and transport.network.mac is resolved.mac
    assert transport.network.medium.nodes == (1, 2)
    # a copy with a section the resolution reads replaced resolves again; one with other sections does not
    other = cfg.model_copy(update={"network": cfg.network.model_copy(update={"mac": "none"})})
    assert other.resolved_network().mac.kind == "none" and cfg.resolved_network() is resolved
    assert cfg.model_copy(update={"duration_s": 5.0}).resolved_network() is resolved
    # a config travels to campaign workers by pickle, its resolution with it
    assert pickle.loads(pickle.dumps(cfg)).resolved_network() == resolved


def test_the_ideal_link_resolves_to_the_in_process_transport_with_the_encodings_message_size():
    cfg = load_scenario("docking", ["network.encoding=quantised:6"])
    resolved = cfg.resolved_network()
    assert resolved.ideal and resolved.links == {} and resolved.mac.kind == "none"
    transport = make_transport(resolved, {"v1": ("v2",), "v2": ("v1",)}, cfg.seed)
    assert transport.payload_bits_per_message == 8 * resolved.payload_bytes > 0
