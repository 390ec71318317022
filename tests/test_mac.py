"""Medium access: TDMA never overlaps, ALOHA's throughput law, CSMA's carrier sense, the replace queue policy."""

from __future__ import annotations

import math

import numpy as np
import pytest

from links.errors import LinkConfigError
from links.modem.airtime import airtime_ns, serialization_ns
from links.modem.mac import (
    AlohaMac,
    CsmaMac,
    TdmaConfig,
    TdmaSchedule,
    parse_mac_config,
    resolve_mac,
    tdma_schedule,
)
from links.modem.model import LinkParams
from links.modem.network import Network, SharedMedium, fully_connected
from links.modem.presets import resolve_link

MS = 1_000_000


def acoustic(**changes) -> LinkParams:
    """The EvoLogics preset without random loss (the MAC's effects alone)."""
    return resolve_link("acoustic_evologics_s2c_r", {"loss": {"kind": "none"}, **changes})


def on_air(events: dict) -> list[tuple[int, int, int]]:
    """(start, end, node) of every fragment put on the air, from the event table."""
    params = acoustic()
    return [(t, t + serialization_ns(size, params.bitrate_bps), src)
            for t, event, src, size in zip(events["time_ns"], events["event"], events["src"], events["wire_bytes"])
            if event == "fragment"]


def random_traffic(network: Network, nodes, seconds: float, mean_gap_ms: float, max_bytes: int, seed: int) -> None:
    rng = np.random.default_rng(seed)
    t = 0
    k = 0
    while t < seconds * 1e9:
        t += int(rng.exponential(mean_gap_ms * MS))
        src = int(rng.choice(nodes))
        network.offer(t, src, tuple(n for n in nodes if n != src), bytes(int(rng.integers(1, max_bytes + 1))), k)
        k += 1
        if rng.random() < 0.2:
            network.deliveries_until(t)
    network.deliveries_until(t + 10**11)


@pytest.mark.parametrize("seed", range(4))
@pytest.mark.parametrize("shared", [True, False])
def test_tdma_transmissions_never_overlap_and_stay_in_their_own_slots(seed, shared):
    nodes = [1, 2, 3]
    params = acoustic()
    max_bytes = 300
    tdma = tdma_schedule(TdmaConfig(max_range_m=30.0), params, {"a": 1, "b": 2, "c": 3},
                         [max_bytes + params.frame_overhead_bytes])
    positions = {1: (0.0, 0.0), 2: (12.0, 9.0), 3: (0.0, 25.0)}  # all within 30 m
    kwargs = {"seed": seed, "position_of": lambda node, t: positions[node], "mac": tdma}
    network = (Network(medium=SharedMedium(params, tuple(nodes)), **kwargs) if shared
               else Network(fully_connected(nodes, params), **kwargs))
    random_traffic(network, nodes, 120.0, 150.0, max_bytes, seed)
    events = network.events_table().to_pydict()
    # per node: one transmission at a time; across nodes: never two on the air at once
    transmissions = sorted({(start, end, node) for start, end, node in on_air(events)}) if shared else \
        sorted(on_air(events))
    starts = [(s, e, n) for s, e, n in transmissions]
    by_time = sorted(starts)
    for (s0, e0, n0), (s1, e1, n1) in zip(by_time, by_time[1:]):
        assert s1 >= e0 or n0 == n1, f"node {n0} [{s0}, {e0}) overlaps node {n1} [{s1}, {e1})"
    for start, end, node in transmissions:
        slot = tdma.slot_start(start)
        assert tdma.schedule[(slot // tdma.slot_ns) % len(tdma.schedule)] == node
        assert end <= slot + tdma.window_ns
    counters = network.counters
    assert counters.drops_by_cause["collision"] == counters.drops_by_cause["half_duplex"] == 0
    assert counters.drops_by_cause["outside_slot"] == 0
    assert counters.messages_delivered > 500
    assert "slot" in events["event"] and "defer" in events["event"]


def test_a_sender_beyond_the_guard_range_arrives_outside_its_slot_and_is_dropped_with_that_cause():
    params = acoustic()
    tdma = tdma_schedule(TdmaConfig(max_range_m=10.0), params, {"a": 1, "b": 2}, [200])
    far = {1: (0.0, 0.0), 2: (0.0, 200.0)}  # 133 ms of propagation against a 6.7 ms guard
    network = Network(fully_connected([1, 2], params), seed=0, position_of=lambda node, t: far[node], mac=tdma)
    network.offer(0, 1, 2, bytes(150), 7)
    assert network.deliveries_until(10**10) == []
    events = network.events_table().to_pydict()
    drops = [c for e, c in zip(events["event"], events["cause"]) if e == "drop"]
    assert drops == ["outside_slot"]


def test_tdma_slot_sizing_and_the_too_short_slot_error():
    params = acoustic()
    fragments = [118]
    tdma = tdma_schedule(TdmaConfig(max_range_m=20.0), params, {"v1": 1, "v2": 2}, fragments)
    airtime = airtime_ns(fragments, params.bitrate_bps)
    assert tdma.guard_ns == round(20.0 / 1500.0 * 1e9) and tdma.turnaround_ns == 10 * MS
    assert tdma.window_ns >= airtime and tdma.slot_ns - airtime - tdma.guard_ns - tdma.turnaround_ns < 1000
    assert tdma.cycle_ns == 2 * tdma.slot_ns
    with pytest.raises(LinkConfigError, match=r"mac\.slot_ms: 80 ms is shorter than one message's air time 67\.914 ms"):
        tdma_schedule(TdmaConfig(max_range_m=20.0, slot_ms=80.0), params, {"v1": 1, "v2": 2}, fragments)
    with pytest.raises(LinkConfigError, match=r"schedule: \['v3'\] own no slot"):
        tdma_schedule(TdmaConfig(schedule=("v1", "v2")), params, {"v1": 1, "v2": 2, "v3": 3}, fragments)
    with pytest.raises(LinkConfigError, match="unknown node"):
        tdma_schedule(TdmaConfig(schedule=("v1", "x")), params, {"v1": 1, "v2": 2}, fragments)
    with pytest.raises(LinkConfigError, match="longer than|shorter than"):
        tdma_schedule(TdmaConfig(slot_ms=10.0), params, {"v1": 1}, fragments)


def test_a_message_longer_than_the_transmit_window_is_dropped_as_slot_overrun():
    params = acoustic()
    tdma = TdmaSchedule((1, 2), slot_ns=100 * MS, guard_ns=5 * MS, turnaround_ns=10 * MS)
    network = Network(fully_connected([1, 2], params), seed=0, mac=tdma)
    network.offer(0, 1, 2, bytes(400), 1)  # 240 ms of air time against an 85 ms window
    network.offer(0, 1, 2, bytes(50), 2)
    delivered = network.deliveries_until(10**10)
    assert [d.message_id for d in delivered] == [2]
    assert network.counters.drops_by_cause["slot_overrun"] == 1


def pure_aloha_throughput(offered_load: float, senders: int, messages: int, seed: int, mac) -> tuple[float, float, Network]:
    """Measured throughput S (successful air time / time) at the sink of a shared medium, and its standard error.

    ``senders`` nodes send Poisson streams of fixed 10 ms messages to node 0;
    zero propagation delay, full duplex, no random loss. The standard error is
    that of the mean of 20 equal batches of the run (batch means).
    """
    params = LinkParams(bitrate_bps=100_000.0)  # 125 bytes: 10 ms
    airtime = serialization_ns(125, params.bitrate_bps)
    nodes = tuple(range(senders + 1))
    network = Network(medium=SharedMedium(params, nodes), seed=seed, mac=mac)
    rng = np.random.default_rng([seed, 99])
    duration = messages * airtime / offered_load
    arrivals = sorted((int(t), int(node)) for node in nodes[1:]
                      for t in np.cumsum(rng.exponential(duration / messages * senders, size=2 * messages // senders)))
    arrivals = [(t, node) for t, node in arrivals if t < duration]
    for k, (t, node) in enumerate(arrivals):
        network.offer(t, node, (0,), bytes(125), k)
    delivered = network.deliveries_until(int(duration) + 10**10)
    batches = np.histogram([d.offered_ns for d in delivered], bins=20, range=(0, duration))[0]
    per_batch = batches * airtime / (duration / 20)
    return float(per_batch.mean()), float(per_batch.std(ddof=1) / math.sqrt(20)), network


@pytest.mark.parametrize("offered_load", [0.25, 0.5, 1.0])
def test_pure_aloha_throughput_is_g_exp_minus_2g_within_its_confidence_band(offered_load):
    senders = 40
    measured, standard_error, network = pure_aloha_throughput(offered_load, senders, 12_000, 3, AlohaMac())
    # Pure ALOHA: a message survives if no other sender starts within one air time either side.
    # With n independent Poisson senders of load G/n each that is exp(-2G (n-1)/n): G exp(-2G) as n grows.
    expected = offered_load * math.exp(-2 * offered_load * (senders - 1) / senders)
    assert abs(measured - expected) < 4 * standard_error, (measured, expected, standard_error)
    assert abs(expected - offered_load * math.exp(-2 * offered_load)) < 4 * standard_error + 0.02 * expected
    assert network.counters.drops_by_cause["collision"] > 0


def test_carrier_sense_beats_pure_aloha_at_high_load_and_logs_its_backoffs():
    aloha, aloha_se, _ = pure_aloha_throughput(1.0, 20, 6_000, 5, AlohaMac())
    csma, csma_se, network = pure_aloha_throughput(1.0, 20, 6_000, 5, CsmaMac(backoff_ms=2.0, max_backoffs=6))
    assert csma > aloha + 4 * math.hypot(aloha_se, csma_se)
    events = network.events_table().to_pydict()
    backoffs = [c for e, c in zip(events["event"], events["cause"]) if e == "backoff"]
    assert set(backoffs) == {"random_backoff", "channel_busy"}


def test_csma_gives_up_after_max_backoffs_with_cause_channel_busy():
    params = LinkParams(bitrate_bps=1000.0)  # a 1 s transmission keeps the channel busy
    mac = CsmaMac(backoff_ms=10.0, min_exponent=0, max_exponent=2, max_backoffs=3)  # back-offs of at most 40 ms
    network = Network(medium=SharedMedium(params, (1, 2, 3)), seed=0, mac=mac)
    network.offer(0, 1, (2, 3), bytes(125), 1)
    network.offer(100 * MS, 2, (1, 3), bytes(10), 2)  # node 1 is on the air until 1 s
    network.deliveries_until(5 * 10**9)
    assert network.counters.drops_by_cause["channel_busy"] == 2  # one message to two destinations
    events = network.events_table().to_pydict()
    causes = [c for e, s, c in zip(events["event"], events["src"], events["cause"]) if e == "backoff" and s == 2]
    assert causes.count("channel_busy") == 3 and causes.count("random_backoff") <= 1


def test_aloha_random_delays_desynchronise_two_half_duplex_nodes_that_always_start_together():
    params = acoustic()  # half-duplex: a node that transmits hears nothing

    def delivered(mac) -> int:
        network = Network(medium=SharedMedium(params, (1, 2)), seed=1, mac=mac)
        for k in range(200):  # both offer at the same instant every 0.5 s
            network.offer(k * 500 * MS, 1, (2,), bytes(40), 2 * k)
            network.offer(k * 500 * MS, 2, (1,), bytes(40), 2 * k + 1)
        return len(network.deliveries_until(10**12))

    assert delivered(AlohaMac()) == 0  # both always transmit, neither ever hears the other
    assert delivered(AlohaMac(max_delay_ms=200.0)) > 200


def test_replace_keeps_only_the_newest_queued_message_of_a_stream():
    params = acoustic(queue_policy="replace", latency_ms=0.0)
    network = Network(fully_connected([1, 2], params), seed=0)
    for k in range(40):  # 20 messages per second on a link that carries about 10 of these
        network.offer(k * 50 * MS, 1, 2, bytes(150), k, kind="plan")
        network.offer(k * 50 * MS, 1, 2, bytes(20), 1000 + k, kind="other")  # another stream: never replaced by a plan
    delivered = network.deliveries_until(10**11)
    plans = [d for d in delivered if d.kind == "plan"]
    others = [d for d in delivered if d.kind == "other"]
    counters = network.counters
    assert counters.drops_by_cause["queue_overflow"] == 0 and counters.drops_by_cause["replaced"] > 20
    assert len(plans) + len(others) + counters.drops_by_cause["replaced"] == 80
    # whatever went on the air was the newest of its stream at that moment: offered ids strictly increase
    assert [d.message_id for d in plans] == sorted(d.message_id for d in plans)
    assert plans[-1].message_id == 39 and others[-1].message_id == 1039


def test_drop_tail_against_replace_on_an_overloaded_queue():
    def last_delivered(policy: str) -> int:
        network = Network(fully_connected([1, 2], acoustic(queue_policy=policy)), seed=0)
        for k in range(100):
            network.offer(k * 50 * MS, 1, 2, bytes(150), k)
        return network.deliveries_until(10**11)[-1].message_id

    assert last_delivered("replace") == 99
    assert last_delivered("drop_tail") < 99  # the queue held older messages when the newest arrived


def test_mac_config_errors_name_the_field():
    with pytest.raises(LinkConfigError, match=r"net\.mac\.kind: unknown MAC 'fdma'; known: none, tdma, aloha, csma"):
        parse_mac_config({"kind": "fdma"}, "net.mac")
    with pytest.raises(LinkConfigError, match=r"net\.mac: max_exponent \(2\) must be >= min_exponent \(3\)"):
        parse_mac_config({"kind": "csma", "min_exponent": 3, "max_exponent": 2}, "net.mac")
    with pytest.raises(LinkConfigError, match=r"net\.mac: csma .* needs topology shared_medium"):
        resolve_mac("csma", acoustic(), {"a": 1, "b": 2}, [100], shared_medium=False, path="net.mac")
    with pytest.raises(LinkConfigError, match="needs a shared medium"):
        Network(fully_connected([1, 2], acoustic()), mac=AlohaMac())
    with pytest.raises(LinkConfigError, match=r"nodes \[3\] own no TDMA slot"):
        Network(fully_connected([1, 2, 3], acoustic()), mac=TdmaSchedule((1, 2), slot_ns=100 * MS))
