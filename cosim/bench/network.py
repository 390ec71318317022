"""``cosim bench network``: does the modem network stay linear in time on an overloaded link?

Two vehicles stream negotiation-sized messages (776 bytes, 15 per 50 ms, the
paper's rate) at each other over the 0.5 Mbit/s acoustic preset, which cannot
carry them. With the preset's finite driver queue most messages are dropped
at once; with ``queue_limit_messages: null`` every message is kept and
scheduled ever further in the future, so thousands are in flight and every
busy interval stays relevant. The figure is the growth ratio: wall time per
simulated second in the last tenth of the stream over the first tenth, both
queue settings measured side by side in one run, interleaved ``--repeats``
times (median, minimum and maximum of the ratio printed). A network whose per-query
cost grows with what is in flight shows a ratio well above 1.

The library is imported inside the functions that use it: ``cosim --help``
imports this module to list the command (``python -X importtime``).
"""

from __future__ import annotations

import statistics
import time

import typer
from rich.table import Table

from cosim.bench.spread import Spread
from cosim.clock import NS_PER_S
from cosim.console import SafeConsole, positive

PRESET = "acoustic_paper_60m"
MESSAGE_BYTES = 776
PERIOD_NS = 50_000_000 // 15


def stream(duration_s: float, queue_limit_messages, seed: int = 0) -> dict:
    """Stream both ways for ``duration_s``; wall time per tenth of the run and what is left in flight."""
    from links.modem.network import Network

    overrides = {} if queue_limit_messages == "preset" else {"queue_limit_messages": queue_limit_messages}
    net = Network.from_preset(PRESET, [1, 2], overrides=overrides, seed=seed,
                              position_of=lambda node, t_ns: (0.0, 60.0 * (node - 1)))
    payload = bytes(MESSAGE_BYTES)
    steps = int(duration_s * NS_PER_S // PERIOD_NS)
    tenth = max(1, steps // 10)
    walls, delivered = [], 0
    start = time.perf_counter()
    for k in range(steps):
        t = k * PERIOD_NS
        net.offer(t, 1, 2, payload, 2 * k)
        net.offer(t, 2, 1, payload, 2 * k + 1)
        delivered += len(net.deliveries_until(t + PERIOD_NS - 1))
        if (k + 1) % tenth == 0:
            walls.append(time.perf_counter() - start)
            start = time.perf_counter()
    counters = net.counters
    return {
        "queue_limit_messages": queue_limit_messages,
        "wall_s_per_tenth": walls,
        "growth_ratio": walls[-1] / walls[0] if walls and walls[0] > 0 else None,
        "delivered": delivered,
        "in_flight": counters.messages_in_flight,
        "dropped": counters.messages_dropped,
    }


def bench_network_command(
    duration: float = typer.Option(60.0, "--duration", callback=positive, help="Simulated seconds of streaming."),
    repeats: int = typer.Option(3, "--repeats", min=1, help="Interleaved repetitions of both queue settings, one "
                                "growth ratio each (median, minimum and maximum printed)."),
) -> None:
    """Modem network cost over time on an overloaded acoustic link: finite vs unbounded driver queue."""
    console = SafeConsole()
    limits = ("preset", None)
    runs: dict = {limit: [] for limit in limits}
    for rep in range(repeats):  # preset, unbounded, unbounded, preset, ...: load falls on both alike
        for limit in (limits if rep % 2 == 0 else limits[::-1]):
            runs[limit].append(stream(duration, limit))
    table = Table(title=f"{PRESET}, 2 x {1e9 / PERIOD_NS:.0f} messages/s of {MESSAGE_BYTES} B, {duration:g} s simulated, "
                        f"{repeats} interleaved repeat(s)")
    for col in ("driver queue", "wall first tenth [s]", "wall last tenth [s]", "last / first: median (min-max, n)",
                "delivered", "in flight at end"):
        table.add_column(col, justify="right")
    for limit in limits:
        rs = runs[limit]
        spread = Spread.of(r["growth_ratio"] for r in rs)
        table.add_row("preset (4 messages)" if limit == "preset" else "unbounded",
                      f"{statistics.median(r['wall_s_per_tenth'][0] for r in rs):.3f}",
                      f"{statistics.median(r['wall_s_per_tenth'][-1] for r in rs):.3f}",
                      "-" if spread is None else spread.text(".2f"), str(rs[0]["delivered"]), str(rs[0]["in_flight"]))
    console.print(table)
