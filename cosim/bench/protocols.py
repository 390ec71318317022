"""``cosim bench protocols``: wall time per simulated second, the new protocols' campaign against comms_degradation.

The cases come from the two shipped campaigns, shortened to ``--duration``
simulated seconds: from ``comms_degradation`` its no-loss case on each modem
(the paper's protocol, seed 0), from ``acoustic_protocols`` every case of the
delay-tolerant protocol variants on each modem with 3 % loss (seed 0). Each case
runs the way a campaign worker runs it (:func:`cosim.campaign.worker.execute_case`:
FMUs loaded, files written to a temp folder), one process, alternating: every
new-protocol case is followed by the next comms_degradation case (those
cycle), ``--repeats`` times, so the machine's load falls on both alike. The
figure is the ratio of the medians of wall time per simulated second (new
protocols / comms_degradation; goal <= 1.5), one per repeat, printed as the
median, minimum and maximum over the repeats with a verdict that says when
the spread straddles the goal.

The library is imported inside the functions that use it: ``cosim --help``
imports this module to list the command (``python -X importtime``).
"""

from __future__ import annotations

import itertools
import statistics
import time

import typer
from rich.table import Table

from cosim.bench.spread import Spread, verdict
from cosim.console import SafeConsole, fail, positive
from cosim.errors import PROJECT_ERRORS

console = SafeConsole()


def selected_cases(duration: float) -> dict[str, list]:
    """The cases of each campaign the benchmark times (see the module docstring)."""
    from cosim.campaign.spec import load_campaign

    comms = load_campaign("comms_degradation", [f"duration_s={duration}"])
    protocols = load_campaign("acoustic_protocols", [f"duration_s={duration}"])
    return {
        "comms_degradation": [c for c in comms.cases if c.values["network.loss"] == "no loss" and c.values["seed"] == 0],
        "acoustic_protocols": [c for c in protocols.cases if c.values["protocol"] != "paper"
                               and c.values["network.loss"] == "3 %" and c.values["seed"] == 0],
    }


def time_case(case, duration: float) -> float:
    """Wall seconds per simulated second of one case, run as a campaign worker runs it."""
    from cosim.campaign.worker import execute_case

    start = time.perf_counter()
    payload = execute_case({"run_id": case.run_id, "case": case.index, "values": case.values, "config": case.config,
                            "figures": False})
    wall = time.perf_counter() - start
    if b'"status": "ok"' not in payload["files"]["metrics.json"]:
        raise RuntimeError(f"bench protocols: case {case.values} failed")
    return wall / duration


def bench_protocols_command(
    duration: float = typer.Option(10.0, "--duration", callback=positive, help="Simulated seconds per case."),
    repeats: int = typer.Option(3, "--repeats", min=1, help="Interleaved repetitions of every case, one ratio each "
                                "(their median, minimum and maximum are printed; a verdict needs 3)."),
) -> None:
    """Wall time per simulated second: acoustic_protocols' delay-tolerant cases against comms_degradation (goal <= 1.5x)."""
    from cosim.plant.shipped import build_fmus

    try:
        build_fmus()
        cases = selected_cases(duration)
        walls: dict[str, list[float]] = {name: [] for name in cases}
        ratios: list[float] = []  # one per repeat: the ratio of that repeat's medians
        per_case: dict[tuple[str, str], list[float]] = {}
        comms = itertools.cycle(cases["comms_degradation"])
        order = [pair for case in cases["acoustic_protocols"]
                 for pair in (("acoustic_protocols", case), ("comms_degradation", next(comms)))]
        for _ in range(repeats):
            this_repeat: dict[str, list[float]] = {name: [] for name in cases}
            for name, case in order:
                seconds = time_case(case, duration)
                walls[name].append(seconds)
                this_repeat[name].append(seconds)
                label = ", ".join(str(v) for k, v in case.values.items() if k not in ("seed", "network.loss"))
                per_case.setdefault((name, label), []).append(seconds)
            ratios.append(statistics.median(this_repeat["acoustic_protocols"])
                          / statistics.median(this_repeat["comms_degradation"]))
    except PROJECT_ERRORS as exc:
        raise fail(exc) from None
    table = Table(title=f"wall time per simulated second, {duration:g} s per case, {repeats} repeat(s), interleaved")
    for column in ("campaign", "case", "wall / simulated s"):
        table.add_column(column, justify="right" if column != "case" else "left")
    for (name, label), values in per_case.items():
        table.add_row(name, label, f"{statistics.median(values):.3f}")
    console.print(table)
    medians = {name: statistics.median(values) for name, values in walls.items()}
    spread = Spread.of(ratios)
    console.print(f"median wall / simulated s: acoustic_protocols {medians['acoustic_protocols']:.3f}, comms_degradation "
                  f"{medians['comms_degradation']:.3f}; ratio of each repeat's medians, median (min-max) of "
                  f"{spread.n} repeats: [bold]{spread.text('.2f')}[/bold]: "
                  f"{verdict(spread, 1.5, higher_is_better=False)} the <= 1.5x goal", highlight=False)
