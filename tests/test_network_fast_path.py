"""The network's per-message fast paths give the network it replaced, to the bit.

The offer and transmission paths keep per-link figures, skip comprehensions for
one-fragment messages, make a message's MAC attempt at its first attempt and
skip pruning passes (see :mod:`links.modem.network`). These workloads mix what
the fast paths special-case with what they do not (several fragments, bytes
payloads cut to the MTU, broadcasts to several receivers, collisions, deaf
half-duplex receivers, queue limits, replacement, every loss and jitter model,
TDMA, ALOHA and CSMA), and each digest was taken from the network before those
changes: every event row, delivery and counter must come out the same.
"""

from __future__ import annotations

import hashlib
import random

import pytest

from links.errors import LinkError
from links.modem.mac import AlohaMac, CsmaMac, NoMac, TdmaSchedule
from links.modem.model import LinkParams
from links.modem.network import Network, SharedMedium, fully_connected


def _moving(node: int, t_ns: int) -> tuple[float, float]:
    return (40.0 * node + t_ns / 2e7, 15.0 * (node % 2))


def _params(**fields) -> LinkParams:
    base = dict(bitrate_bps=9_600.0, propagation_speed_mps=1500.0, latency_ms=3.0, frame_overhead_bytes=8,
                mtu_bytes=72, half_duplex=True, turnaround_ms=2.0)
    return LinkParams(**{**base, **fields})


def _run(network: Network, nodes: tuple[int, ...], seed: int, messages: int = 400) -> str:
    """Offer ``messages`` random messages (one or several receivers, bytes or fragment lists), digest everything."""
    draw = random.Random(seed)
    digest = hashlib.sha256()
    t_ns = 0
    for message_id in range(messages):
        t_ns += draw.choice((0, 1_000_000, 7_000_000, 25_000_000))
        src = draw.choice(nodes)
        others = [n for n in nodes if n != src]
        dst = draw.choice(others) if draw.random() < 0.6 else others
        if draw.random() < 0.5:
            payload = bytes(draw.randrange(256) for _ in range(draw.choice((5, 30, 64, 150))))
        else:
            payload = [bytes([message_id % 256]) * draw.choice((10, 64)) for _ in range(draw.choice((1, 1, 2, 3)))]
        network.offer(t_ns, src, dst, payload, message_id, kind=draw.choice(("plan", "plan", "ack")))
        if draw.random() < 0.4:
            t_ns += draw.choice((0, 3_000_000, 40_000_000))
            for delivery in network.deliveries_until(t_ns):
                digest.update(repr((delivery.t_ns, delivery.src, delivery.dst, delivery.message_id, delivery.kind,
                                    delivery.fragments, delivery.offered_ns)).encode())
    for delivery in network.deliveries_until(t_ns + 10**10):
        digest.update(repr((delivery.t_ns, delivery.src, delivery.dst, delivery.message_id, delivery.kind,
                            delivery.fragments, delivery.offered_ns)).encode())
    digest.update(repr(sorted(network.events_table().to_pydict().items())).encode())
    counters = network.counters
    digest.update(repr((counters.messages_offered, counters.messages_delivered, counters.messages_dropped,
                        dict(counters.drops_by_cause), dict(counters.wire_bits_sent),
                        dict(counters.payload_bits_sent), dict(counters.payload_bits_delivered))).encode())
    digest.update(repr((network.channel_usage(t_ns + 1), network.wire_bits_transmitted(t_ns // 2))).encode())
    return digest.hexdigest()[:16]


NODES = (0, 1, 2)
WORKLOADS = {
    "medium_collisions": lambda: Network(
        medium=SharedMedium(_params(loss={"kind": "gilbert_elliott", "p": 0.1, "r": 0.4, "loss_bad": 0.5},
                                    jitter={"kind": "normal", "mean_ms": 2.0, "sigma_ms": 1.0}), NODES),
        seed=3, position_of=_moving),
    "medium_tdma_replace": lambda: Network(
        medium=SharedMedium(_params(queue_policy="replace", queue_limit_messages=3,
                                    loss={"kind": "bernoulli", "p": 0.05}), NODES),
        seed=4, position_of=_moving, mac=TdmaSchedule((0, 1, 2, 1), slot_ns=140_000_000, guard_ns=40_000_000,
                                                      turnaround_ns=2_000_000)),
    "medium_aloha": lambda: Network(
        medium=SharedMedium(_params(jitter={"kind": "exponential", "mean_ms": 1.5}), NODES),
        seed=5, position_of=_moving, mac=AlohaMac(max_delay_ms=30.0)),
    "medium_csma": lambda: Network(
        medium=SharedMedium(_params(queue_limit_bytes=400, loss={"kind": "range_dependent", "range_50_m": 90.0,
                                                                 "width_m": 20.0}), NODES),
        seed=6, position_of=_moving, mac=CsmaMac(backoff_ms=4.0, max_backoffs=2)),
    "directed_tdma": lambda: Network(
        fully_connected(NODES, _params(half_duplex=False, reorder=True, queue_limit_bytes=500,
                                       jitter={"kind": "uniform", "width_ms": 4.0})),
        seed=7, position_of=_moving, mac=TdmaSchedule((2, 0, 1), slot_ns=150_000_000, guard_ns=30_000_000)),
    "directed_ideal_ranges": lambda: Network(fully_connected(NODES, LinkParams(bitrate_bps=float("inf"))), seed=8),
}
DIGESTS = {
    "medium_collisions": "55d0704a525c908e",
    "medium_tdma_replace": "bfd1c3a828734f57",
    "medium_aloha": "966273a192fcc5ae",
    "medium_csma": "608280441c17ffd2",
    "directed_tdma": "799cd990d0f05a33",
    "directed_ideal_ranges": "3d9d0a4d84a81f50",
}


@pytest.mark.parametrize("name", sorted(WORKLOADS))
def test_the_fast_paths_give_the_network_they_replaced_to_the_bit(name):
    assert _run(WORKLOADS[name](), NODES, seed=len(name)) == DIGESTS[name]


def test_an_oversized_fragment_is_named_by_its_index():
    network = Network(fully_connected((0, 1), _params()), seed=0)
    with pytest.raises(LinkError, match=r"fragment 2 has 65 bytes, more than the link carries per fragment "
                                        r"\(64 = mtu_bytes 72 - frame_overhead_bytes 8\)"):
        network.offer(0, 0, 1, [b"a" * 10, b"b" * 64, b"c" * 65, b"d" * 70], 1)


def test_tdma_transmit_start_is_the_earliest_fit_a_scan_of_the_slots_finds():
    rule = TdmaSchedule((3, 1, 3, 2), slot_ns=100, guard_ns=20, turnaround_ns=10)
    for node in (1, 2, 3, 4):
        for airtime in (0, 1, 35, 70, 71):
            for t_ns in range(0, 900, 7):
                slots = [c * rule.cycle_ns + k * rule.slot_ns
                         for c in range(12) for k, owner in enumerate(rule.schedule) if owner == node]
                fits = [max(t_ns, slot) for slot in slots if max(t_ns, slot) + airtime <= slot + rule.window_ns]
                expected = min(fits) if fits else None
                assert rule.transmit_start(node, t_ns, airtime) == expected, (node, airtime, t_ns)
