"""The event-driven network: exact delays, loss statistics, MAC effects, reproducibility."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy import stats

from links.errors import LinkConfigError, LinkError
from links.modem.events import DROP_CAUSES, EVENTS_SCHEMA
from links.modem.model import LinkParams, parse_link_params
from links.modem.network import (
    Network,
    SharedMedium,
    fully_connected,
    propagation_ns,
    serialization_ns,
)
from links.modem.presets import get_preset

S = 1_000_000_000
MS = 1_000_000


def link(**fields) -> LinkParams:
    return parse_link_params({"bitrate_bps": math.inf, **fields})


def on_a_line(spacing_m: float):
    """Node n at (spacing * n, 0)."""
    return lambda node, t_ns: (spacing_m * node, 0.0)


def dropped_ids(network: Network) -> dict[int, str]:
    rows = network.events_table().to_pylist()
    return {row["message_id"]: row["cause"] for row in rows if row["event"] == "drop"}


# ---------------------------------------------------------------- exact timing


def test_serialization_rounds_up_and_propagation_rounds_to_nearest():
    assert serialization_ns(1, 3.0) == 2_666_666_667  # 8/3 s, partial ns rounds up
    assert serialization_ns(125, 1e6) == 1_000_000  # exact, no spurious +1
    assert serialization_ns(10, math.inf) == 0
    assert propagation_ns(1.0, 1500.0) == 666_667  # 666 666.67 -> nearest
    assert propagation_ns(0.0, 1500.0) == 0
    assert propagation_ns(1e3, math.inf) == 0


def test_fixed_message_at_fixed_range_has_exact_delay():
    params = link(bitrate_bps=10_000, propagation_speed_mps=1500, latency_ms=5)
    network = Network(fully_connected([0, 1], params), seed=1, position_of=on_a_line(750.0))
    network.offer(2 * S, 0, 1, bytes(100), message_id=1)
    # 800 bits / 10 kbit/s = 80 ms; 750 m / 1500 m/s = 500 ms; latency 5 ms
    (delivery,) = network.deliveries_until(10 * S)
    assert delivery.t_ns == 2 * S + 80 * MS + 500 * MS + 5 * MS
    assert delivery.delay_ns == 585 * MS
    assert delivery.payload == bytes(100)


def test_fragments_overheads_and_fifo_queueing_add_up_exactly():
    params = link(bitrate_bps=8_000, mtu_bytes=100, frame_overhead_bytes=10, propagation_speed_mps=1500)
    network = Network(fully_connected([0, 1], params), seed=1, position_of=on_a_line(1.0))
    network.offer(0, 0, 1, bytes(250), message_id=1)  # 90 + 90 + 70 payload -> 280 wire bytes
    network.offer(0, 0, 1, bytes(10), message_id=2)  # waits for message 1: 20 wire bytes
    first, second = network.deliveries_until(10 * S)
    propagation = 666_667
    assert len(first.fragments) == 3 and [len(f) for f in first.fragments] == [90, 90, 70]
    assert first.t_ns == 280 * MS + propagation  # 280 bytes at 1 kB/s
    assert second.t_ns == 280 * MS + 20 * MS + propagation
    counters = network.counters
    assert counters.wire_bits_sent[0] == 8 * 300
    assert counters.payload_bits_sent[0] == 8 * 260
    assert counters.payload_bits_delivered[1] == 8 * 260


def test_ideal_link_delivers_at_exactly_the_offer_time_without_loss():
    network = Network(fully_connected([0, 1, 2], get_preset("ideal")), seed=3, position_of=on_a_line(100.0))
    for k in range(1000):
        network.offer(k * 50 * MS, k % 3, (k + 1) % 3, bytes(720), message_id=k)
        (delivery,) = network.deliveries_until(k * 50 * MS)
        assert delivery.t_ns == k * 50 * MS and delivery.message_id == k
    assert network.counters.messages_delivered == 1000
    assert network.counters.messages_dropped == 0


def test_range_comes_from_position_of_at_offer_time():
    positions = {0: (0.0, 0.0), 1: (300.0, 400.0)}  # 500 m
    network = Network(
        fully_connected([0, 1], link(propagation_speed_mps=1500)), seed=0,
        position_of=lambda node, t_ns: positions[node],
    )
    network.offer(0, 0, 1, b"x", message_id=0)
    (delivery,) = network.deliveries_until(S)
    assert delivery.t_ns == round(500 / 1500 * S)


# ---------------------------------------------------------------- statistics


def offer_many(params: LinkParams, count: int, seed: int = 11, size: int = 10, spacing_ns: int = S):
    network = Network(fully_connected([0, 1], params), seed=seed)
    for k in range(count):
        network.offer(k * spacing_ns, 0, 1, bytes(size), message_id=k)
    deliveries = network.deliveries_until(count * spacing_ns + 100 * S)
    return network, deliveries


def test_bernoulli_loss_rate_within_four_sigma():
    count, p = 20_000, 0.2
    network, deliveries = offer_many(link(loss={"kind": "bernoulli", "p": p}), count)
    lost = count - len(deliveries)
    assert abs(lost - count * p) <= 4 * math.sqrt(count * p * (1 - p))
    assert network.counters.drops_by_cause["loss"] == lost


def test_gilbert_elliott_burst_length_and_stationary_loss_rate():
    count, p, r = 40_000, 0.05, 0.25
    _, deliveries = offer_many(link(loss={"kind": "gilbert_elliott", "p": p, "r": r}), count)
    lost = np.ones(count, dtype=bool)
    lost[[d.message_id for d in deliveries]] = False
    # stationary loss rate p / (p + r); Markov-correlated, variance inflated by (1 + l) / (1 - l)
    rate = p / (p + r)
    correlation = 1 - p - r
    sigma_rate = math.sqrt(rate * (1 - rate) / count * (1 + correlation) / (1 - correlation))
    assert abs(lost.mean() - rate) <= 4 * sigma_rate
    # bursts: maximal runs of consecutive losses, geometric with mean 1/r
    edges = np.diff(np.concatenate(([0], lost.astype(np.int8), [0])))
    bursts = np.flatnonzero(edges == -1) - np.flatnonzero(edges == 1)
    sigma_mean = math.sqrt(1 - r) / r / math.sqrt(len(bursts))
    assert abs(bursts.mean() - 1 / r) <= 4 * sigma_mean
    assert len(bursts) > 1000


@pytest.mark.parametrize(
    ("jitter", "reference"),
    [
        ({"kind": "uniform", "width_ms": 10.0}, stats.uniform(loc=0, scale=10.0)),
        ({"kind": "normal", "mean_ms": 20.0, "sigma_ms": 5.0}, stats.truncnorm(-4.0, np.inf, loc=20.0, scale=5.0)),
        ({"kind": "normal", "mean_ms": 0.0, "sigma_ms": 3.0}, stats.halfnorm(scale=3.0)),
        ({"kind": "exponential", "mean_ms": 8.0}, stats.expon(scale=8.0)),
    ],
    ids=["uniform", "normal", "half-normal", "exponential"],
)
def test_jitter_delay_distribution_matches_the_configured_one(jitter, reference):
    count = 10_000
    _, deliveries = offer_many(link(latency_ms=1.0, jitter=jitter), count)
    extra_ms = np.array([d.delay_ns - 1 * MS for d in deliveries]) / MS
    assert len(extra_ms) == count and extra_ms.min() >= 0
    assert stats.kstest(extra_ms, reference.cdf).pvalue > 1e-3
    assert abs(extra_ms.mean() - reference.mean()) <= 4 * reference.std() / math.sqrt(count)
    assert extra_ms.std() == pytest.approx(reference.std(), rel=0.05)


def test_without_reorder_jitter_never_lets_a_message_overtake():
    jitter = {"kind": "exponential", "mean_ms": 50.0}
    _, in_order = offer_many(link(jitter=jitter), 2000, spacing_ns=5 * MS)
    assert [d.message_id for d in in_order] == list(range(2000))
    _, reordered = offer_many(link(jitter=jitter, reorder=True), 2000, spacing_ns=5 * MS)
    assert [d.message_id for d in reordered] != list(range(2000))
    assert sorted(d.message_id for d in reordered) == list(range(2000))


def test_range_dependent_loss_follows_the_logistic_edge():
    params = link(loss={"kind": "range_dependent", "range_50_m": 100.0, "width_m": 5.0})
    for spacing, expected in ((50.0, 0.0), (100.0, 0.5), (150.0, 1.0)):
        network = Network(fully_connected([0, 1], params), seed=5, position_of=on_a_line(spacing))
        for k in range(4000):
            network.offer(k * MS, 0, 1, b"x", message_id=k)
        delivered = len(network.deliveries_until(10 * S))
        assert abs((4000 - delivered) / 4000 - expected) <= 4 * math.sqrt(0.25 / 4000) + 1e-3


# ---------------------------------------------------------------- fragments, queue, MAC


def test_a_message_arrives_only_when_every_fragment_does():
    params = link(mtu_bytes=50, frame_overhead_bytes=10, loss={"kind": "bernoulli", "p": 0.3})
    network = Network(fully_connected([0, 1], params), seed=2)
    for k in range(300):
        network.offer(k * MS, 0, 1, bytes(120), message_id=k)  # 3 fragments of 40 bytes
    delivered = {d.message_id for d in network.deliveries_until(10 * S)}
    rows = network.events_table().to_pylist()
    lost_fragments: dict[int, set[int]] = {}
    for row in rows:
        if row["event"] == "fragment_drop":
            lost_fragments.setdefault(row["message_id"], set()).add(row["fragment_index"])
    exactly_one = [k for k, frags in lost_fragments.items() if len(frags) == 1]
    assert exactly_one, "seeded run should contain messages that lost exactly one fragment"
    for k in range(300):
        assert (k in delivered) == (k not in lost_fragments)
    assert network.counters.messages_delivered + network.counters.drops_by_cause["loss"] == 300


def test_forced_loss_of_the_middle_fragment_loses_the_message():
    # the receiver transmits exactly while the middle fragment arrives (half-duplex)
    params = link(bitrate_bps=8_000, mtu_bytes=110, frame_overhead_bytes=10, half_duplex=True)
    network = Network(fully_connected([0, 1], params), seed=0)
    network.offer(0, 0, 1, bytes(300), message_id=7)  # fragments on [0,110), [110,220), [220,330) ms
    network.offer(120 * MS, 1, 0, bytes(1), message_id=8)  # 11 wire bytes: [120, 131) ms
    deliveries = network.deliveries_until(S)
    assert [d.message_id for d in deliveries] == []  # 8 also lost: 0 is sending then
    rows = [r for r in network.events_table().to_pylist() if r["event"] == "fragment_drop" and r["message_id"] == 7]
    assert [(r["fragment_index"], r["cause"]) for r in rows] == [(1, "half_duplex")]
    assert dropped_ids(network) == {7: "half_duplex", 8: "half_duplex"}


def test_queue_overflow_drops_with_cause_and_recovers_when_drained():
    params = link(bitrate_bps=8_000, queue_limit_messages=2)  # 100 bytes = 100 ms
    network = Network(fully_connected([0, 1], params), seed=0)
    for k in range(3):
        network.offer(0, 0, 1, bytes(100), message_id=k)
    network.offer(250 * MS, 0, 1, bytes(100), message_id=3)  # queue has drained to one message
    delivered = [d.message_id for d in network.deliveries_until(S)]
    assert delivered == [0, 1, 3]
    assert dropped_ids(network) == {2: "queue_overflow"}
    assert network.counters.drops_by_cause["queue_overflow"] == 1
    # byte limit
    by_bytes = Network(fully_connected([0, 1], link(bitrate_bps=8_000, queue_limit_bytes=250)), seed=0)
    for k in range(3):
        by_bytes.offer(0, 0, 1, bytes(100), message_id=k)
    assert [d.message_id for d in by_bytes.deliveries_until(S)] == [0, 1]
    assert dropped_ids(by_bytes) == {2: "queue_overflow"}


def test_half_duplex_turnaround_keeps_the_receiver_deaf_after_sending():
    params = link(bitrate_bps=8_000, half_duplex=True, turnaround_ms=20)
    network = Network(fully_connected([0, 1], params), seed=0)
    network.offer(0, 1, 0, bytes(10), message_id=1)  # node 1 sends [0, 10) ms, deaf until 30 ms
    network.offer(15 * MS, 0, 1, bytes(10), message_id=2)  # arrives [15, 25) ms: lost
    network.offer(40 * MS, 0, 1, bytes(10), message_id=3)  # arrives [40, 50) ms: fine
    assert [d.message_id for d in network.deliveries_until(S)] == [1, 3]
    assert dropped_ids(network) == {2: "half_duplex"}
    # full duplex links do not interfere
    full = Network(fully_connected([0, 1], link(bitrate_bps=8_000)), seed=0)
    full.offer(0, 1, 0, bytes(10), message_id=1)
    full.offer(5 * MS, 0, 1, bytes(10), message_id=2)
    assert [d.message_id for d in full.deliveries_until(S)] == [1, 2]


def test_overlapping_transmissions_collide_at_a_shared_medium_receiver():
    params = link(bitrate_bps=8_000, propagation_speed_mps=1500, half_duplex=True)
    medium = SharedMedium(params=params, nodes=(0, 1, 2))
    network = Network(medium=medium, seed=0, position_of=on_a_line(150.0))  # 100 ms per 150 m
    network.offer(0, 0, 1, bytes(100), message_id=1)  # at node 1: [100, 200) ms
    network.offer(50 * MS, 2, 1, bytes(100), message_id=2)  # at node 1: [150, 250) ms -> collision
    network.offer(1 * S, 0, 1, bytes(100), message_id=3)  # alone: delivered
    network.offer(1 * S + 100 * MS, 2, 1, bytes(100), message_id=4)  # arrives [1.2, 1.3) s: back to back, fine
    assert [d.message_id for d in network.deliveries_until(3 * S)] == [3, 4]
    assert dropped_ids(network) == {1: "collision", 2: "collision"}
    assert network.counters.drops_by_cause["collision"] == 2


def test_shared_medium_broadcast_is_one_transmission_heard_by_all():
    params = link(bitrate_bps=8_000, propagation_speed_mps=1500)
    network = Network(medium=SharedMedium(params, (0, 1, 2)), seed=0, position_of=on_a_line(150.0))
    network.offer(0, 0, (1, 2), bytes(100), message_id=9)
    deliveries = network.deliveries_until(S)
    assert [(d.dst, d.t_ns) for d in deliveries] == [(1, 200 * MS), (2, 300 * MS)]
    assert network.counters.wire_bits_sent[0] == 800  # once on the medium
    # a transmission not addressed to node 1 still collides there
    busy = Network(medium=SharedMedium(params, (0, 1, 2)), seed=0, position_of=on_a_line(150.0))
    busy.offer(0, 0, 1, bytes(100), message_id=1)
    busy.offer(0, 2, 0, bytes(100), message_id=2)  # heard by 1 at [100, 200) ms too; at 0 [200, 300) ms
    assert [d.message_id for d in busy.deliveries_until(S)] == [2]
    assert dropped_ids(busy) == {1: "collision"}


# ---------------------------------------------------------------- reproducibility, events, errors


def random_traffic(seed: int, extra_link: bool = False) -> Network:
    params = link(
        bitrate_bps=20_000, propagation_speed_mps=1500, mtu_bytes=64, frame_overhead_bytes=4,
        jitter={"kind": "normal", "mean_ms": 5, "sigma_ms": 2},
        loss={"kind": "gilbert_elliott", "p": 0.1, "r": 0.3, "loss_good": 0.02},
    )
    links = {(0, 1): params, (1, 0): params}
    if extra_link:
        links[(0, 2)] = params
    network = Network(links, seed=seed, position_of=on_a_line(60.0))
    for k in range(400):
        network.offer(k * 50 * MS, 0, 1, bytes(150), message_id=k)
        network.offer(k * 50 * MS, 1, 0, bytes(40), message_id=10_000 + k)
        if extra_link:
            network.offer(k * 50 * MS, 0, 2, bytes(150), message_id=20_000 + k)
    network.deliveries_until(30 * S)
    return network


def test_same_seed_gives_an_identical_event_table_and_another_seed_does_not():
    first = random_traffic(seed=42).events_table()
    assert first.schema == EVENTS_SCHEMA
    assert first.equals(random_traffic(seed=42).events_table())
    assert not first.equals(random_traffic(seed=43).events_table())


def test_adding_a_link_does_not_perturb_the_others():
    def on_link(table, src, dst):
        return [r for r in table.to_pylist() if r["src"] == src and r["dst"] == dst]

    plain = random_traffic(seed=42).events_table()
    extended = random_traffic(seed=42, extra_link=True).events_table()
    assert on_link(plain, 0, 1) == on_link(extended, 0, 1)
    assert on_link(plain, 1, 0) == on_link(extended, 1, 0)


def test_events_and_counters_account_for_every_message():
    network = random_traffic(seed=1)
    counters = network.counters
    assert counters.messages_offered == 800
    assert counters.messages_offered == counters.messages_delivered + counters.messages_dropped + counters.messages_in_flight
    assert set(counters.drops_by_cause) == set(DROP_CAUSES)
    table = network.events_table()
    events = table.column("event").to_pylist()
    assert events.count("send") == 800
    assert events.count("delivery") == counters.messages_delivered
    assert events.count("drop") == counters.messages_dropped
    times = table.column("time_ns").to_numpy()
    assert np.all(np.diff(times) >= 0)


def test_misuse_is_a_link_error():
    network = Network(fully_connected([0, 1], link(mtu_bytes=20, frame_overhead_bytes=4)), seed=0)
    with pytest.raises(LinkError, match="no link 0->5"):
        network.offer(0, 0, 5, b"x", message_id=0)
    with pytest.raises(LinkError, match="fragment 1 has 17 bytes"):
        network.offer(0, 0, 1, [b"a" * 16, b"b" * 17], message_id=0)
    network.offer(10, 0, 1, b"x", message_id=1)
    with pytest.raises(LinkError, match="before"):
        network.offer(5, 0, 1, b"x", message_id=2)
    network.deliveries_until(100)
    with pytest.raises(LinkError, match="before"):
        network.offer(50, 0, 1, b"x", message_id=3)
    with pytest.raises(LinkError, match="integer"):
        network.offer(200.0, 0, 1, b"x", message_id=3)
    with pytest.raises(LinkError, match="exactly one"):
        Network(seed=0)
    with pytest.raises(LinkError, match="itself"):
        Network({(1, 1): link()}, seed=0)


def test_network_from_preset_with_overrides():
    network = Network.from_preset(
        "acoustic_paper_60m", [0, 1, 2], overrides={"latency_ms": 2}, seed=4, position_of=on_a_line(60.0)
    )
    assert sorted(network.links) == [(0, 1), (0, 2), (1, 0), (1, 2), (2, 0), (2, 1)]
    network.offer(0, 0, 1, bytes(720), message_id=1)
    (delivery,) = network.deliveries_until(S)
    assert delivery.t_ns == 11_520_000 + 40 * MS + 2 * MS  # 5760 bits at 0.5 Mbit/s + 60 m + latency
    shared = Network.from_preset("acoustic_evologics_s2c_r", [0, 1], shared_medium=True, seed=0)
    assert shared.medium is not None and shared.medium.params.half_duplex
    with pytest.raises(LinkConfigError, match=r"^network\.bitrate_bps"):
        Network.from_preset("ideal", [0, 1], overrides={"bitrate_bps": -5})


def test_busy_intervals_find_every_overlap_a_scan_finds():
    """The sorted busy-interval index against a brute-force scan, with pruning, on random intervals."""
    from links.modem.network import _BusyIntervals

    rng = np.random.default_rng(5)
    index, brute = _BusyIntervals(), []
    for step in range(400):
        start = int(rng.integers(0, 100_000))
        end = start + int(rng.integers(0, 3_000))
        index.add(start, end, step)
        brute.append((start, end, step))
        q_start = int(rng.integers(0, 100_000))
        q_end = q_start + int(rng.integers(0, 2_000))
        hits = {t for s, e, t in index.candidates(q_start, q_end) if s < q_end and q_start < e or s <= q_start < e}
        want = {t for s, e, t in brute if s < q_end and q_start < e or s <= q_start < e}
        assert hits == want, (q_start, q_end)
        if step % 50 == 49:  # forget what ends by a horizon, as the network does
            horizon = int(rng.integers(0, 60_000))
            index.prune(horizon)
            kept = {t for _, _, t in index.candidates(-10**9, 10**9)}
            assert {t for _, e, t in brute if e > horizon} <= kept  # it may keep a few more, never fewer
            brute = [iv for iv in brute if iv[2] in kept]


def test_bench_network_stream_piles_up_an_overload_without_a_queue_limit():
    """The stream of ``cosim bench network``: its figures are there (no timing assertion)."""
    from cosim.bench.network import stream

    bounded, unbounded = stream(2.0, "preset"), stream(2.0, None)
    assert len(bounded["wall_s_per_tenth"]) == len(unbounded["wall_s_per_tenth"]) == 10
    assert unbounded["in_flight"] > 10 * max(1, bounded["in_flight"])  # the overload piles up without a limit
    assert unbounded["growth_ratio"] > 0 and bounded["dropped"] > 0 and unbounded["dropped"] == 0
