"""``cosim bench campaign``: campaign throughput ``-j 2`` vs ``-j 1``, and the parent's memory.

Throughput: the same small campaign (``--runs`` cases of the docking scenario,
``--duration`` simulated seconds each) runs with 1 and with 2 local worker
processes, side by side in one invocation and interleaved (1, 2, 1, 2, ... for
``--repeats``), into separate temp folders. Each side's worker pool is started
and warmed (CasADi and FMPy imported) before its clock starts, so the figure is
the steady-state runs per minute; the pool start-up is printed too. The figure
to watch is the ratio (goal >= 1.7x on two cores), one per interleaved repeat
(default 3), printed as median, minimum and maximum with a verdict that says
when the spread straddles the goal; a ratio above the core count is flagged
as noise, and fewer than two runs per worker are refused.

Memory (``--memory-runs N``): a campaign of N one-control-step runs with ``-j 2``
while a thread samples this (the parent) process's RSS; prints the peak (goal
< 500 MB for N = 1000).

The library is imported inside the functions that use it: ``cosim --help``
imports this module to list the command (``python -X importtime``).
"""

from __future__ import annotations

import os
import shutil
import statistics
import tempfile
import threading
import time
from pathlib import Path

import typer
from rich.table import Table

from cosim.bench.spread import Spread, pair_ratios, verdict
from cosim.console import SafeConsole, fail, positive
from cosim.errors import PROJECT_ERRORS

console = SafeConsole()
#: The parallel side's workers, and the fewest runs each must get: with one run per worker the pool's fixed
#: cost and the one slowest run decide the ratio (``--runs 2 --duration 0.5`` once claimed 3.16x on 2 cores).
JOBS, MIN_RUNS_PER_WORKER = 2, 2
GOAL = 1.7


def _print_throughput(results: dict[int, list[tuple[float, float, int, float]]], runs: int, duration: float) -> None:
    """The table, the ratio's spread over the interleaved repeats and its verdict, and the run-time check."""
    table = Table(title=f"campaign throughput: {runs} runs x {duration:g} s simulated (docking, N=10, L=3, ipopt)")
    for col in ("executor", "pool start-up [s]", "one run [s]", "campaign wall [s]", "runs / min"):
        table.add_column(col, justify="right")
    for jobs in (1, JOBS):
        wall = statistics.median(r[1] for r in results[jobs])
        table.add_row(f"-j {jobs}", f"{statistics.median(r[0] for r in results[jobs]):.2f}",
                      f"{statistics.median(r[3] for r in results[jobs]):.2f}", f"{wall:.2f}", f"{runs / wall * 60:.1f}")
    console.print(table)
    # one ratio per interleaved repeat: runs per minute with -j 2 over -j 1 = wall(-j 1) / wall(-j 2)
    spread = Spread.of(pair_ratios([r[1] for r in results[1]], [r[1] for r in results[JOBS]]))
    console.print(f"ratio (-j {JOBS} / -j 1 runs per minute), median (min-max) of {spread.n} interleaved repeats: "
                  f"[bold]{spread.text('.2f')}[/bold]: {verdict(spread, GOAL)} the {GOAL}x goal", highlight=False)
    cores = min(JOBS, os.cpu_count() or 1)
    if spread.max > cores * 1.05:
        console.print(f"[bold]NOISE[/bold]: a ratio of {spread.max:.2f}x is impossible with {JOBS} workers on "
                      f"{os.cpu_count()} CPUs (at most {cores}x): load from other jobs changed between the sides; "
                      "these figures say nothing about the executor", highlight=False)
    slowdown = statistics.median(r[3] for r in results[JOBS]) / statistics.median(r[3] for r in results[1])
    console.print(f"one run takes {slowdown:.2f}x as long with -j {JOBS} as with -j 1: near 1 means the cores were free "
                  "and the ratio is the executor's; near 2 means the two workers shared one core's worth of CPU "
                  "(other load on the machine), and no executor can do better", highlight=False)


def _warm(_: int) -> float:
    """Import what a run needs (in a worker), and hold the worker a moment so each gets one."""
    start = time.perf_counter()
    import cosim.loop.session  # noqa: F401  (CasADi, FMPy)
    from cosim.plant.shipped import locate_fmus

    locate_fmus("2.0")
    time.sleep(0.3)
    return time.perf_counter() - start


def bench_campaign_spec(runs: int, duration: float, N: int = 10, L: int = 3) -> dict:
    """A campaign of ``runs`` distinct cases (seeds) of the docking scenario."""
    return {
        "name": f"bench-{runs}",
        "base": "docking",
        "set": {"duration_s": duration, "controller.N": N, "controller.L": L, "controller.backend": "ipopt"},
        "figures": False,
        "sweep": {"mode": "grid", "axes": {"seed": list(range(runs))}},
    }


def _timed_side(campaign, jobs: int, root: Path, tag: str) -> tuple[float, float, int, float]:
    """(pool start-up s, campaign wall s, failed runs, median run wall s) for one side."""
    from cosim.campaign.executors import LocalExecutor
    from cosim.campaign.runner import run_campaign
    from cosim.campaign.store import read_runs

    out = root / tag
    start = time.perf_counter()
    executor = LocalExecutor(jobs)
    try:
        warm = [executor.submit(_warm, k) for k in range(jobs)]
        for f in warm:
            f.result()
        startup = time.perf_counter() - start
        t0 = time.perf_counter()
        result = run_campaign(campaign, out, executor)
        wall = time.perf_counter() - t0
        run_wall = float(read_runs(out)["run_wall_s"].median())
    finally:
        executor.close()
        shutil.rmtree(out, ignore_errors=True)
    return startup, wall, result.failed, run_wall


def _memory(runs: int, jobs: int, root: Path) -> dict:
    import psutil

    from cosim.campaign.runner import run_campaign
    from cosim.campaign.spec import campaign_from_dict

    me = psutil.Process()
    base_rss = me.memory_info().rss
    campaign = campaign_from_dict(bench_campaign_spec(runs, 0.05, N=2, L=1), "<bench memory>")
    samples: list[int] = [me.memory_info().rss]
    stop = threading.Event()

    def sample() -> None:
        while not stop.is_set():
            samples.append(me.memory_info().rss)
            stop.wait(0.2)

    thread = threading.Thread(target=sample, daemon=True)
    done = {"n": 0}

    def tick(finished: int, failed: int, total: int, running: int) -> None:
        if finished - done["n"] >= max(1, total // 20) or finished == total:
            done["n"] = finished
            console.print(f"  memory run: {finished}/{total} runs, parent RSS {me.memory_info().rss / 2**20:.0f} MB", highlight=False)

    thread.start()
    start = time.perf_counter()
    try:
        result = run_campaign(campaign, root / "memory", jobs=jobs, progress=tick)
    finally:
        stop.set()
        thread.join()
        shutil.rmtree(root / "memory", ignore_errors=True)
    wall = time.perf_counter() - start
    samples.append(me.memory_info().rss)
    return {"runs": runs, "failed": result.failed, "wall_s": wall, "base_mb": base_rss / 2**20,
            "peak_mb": max(samples) / 2**20, "end_mb": samples[-1] / 2**20}


def bench_campaign_command(
    runs: int = typer.Option(8, "--runs", min=1, help="Cases in the throughput campaign."),
    duration: float = typer.Option(3.0, "--duration", callback=positive, help="Simulated seconds per run (about 1 s of work each with -j 1)."),
    repeats: int = typer.Option(3, "--repeats", min=1, help="Interleaved repetitions of (-j 1, -j 2), one ratio each; "
                                "their median, minimum and maximum are printed (a verdict needs 3)."),
    memory_runs: int = typer.Option(0, "--memory-runs", min=0, help="Also run a campaign of this many one-step runs (-j 2) and report the parent's peak RSS (e.g. 1000)."),
    skip_throughput: bool = typer.Option(False, "--skip-throughput", help="Only the memory measurement."),
) -> None:
    """Runs per minute with -j 2 against -j 1 (goal >= 1.7x), and the parent's memory over a long campaign."""
    from cosim.campaign.spec import campaign_from_dict
    from cosim.plant.shipped import build_fmus

    if not skip_throughput and runs < MIN_RUNS_PER_WORKER * JOBS:
        raise typer.BadParameter(f"{runs} runs are too few to measure -j {JOBS} against -j 1: each worker needs at "
                                 f"least {MIN_RUNS_PER_WORKER} (use --runs {MIN_RUNS_PER_WORKER * JOBS} or more)",
                                 param_hint="--runs")
    try:
        build_fmus()
        root = Path(tempfile.mkdtemp(prefix="cosim-bench-campaign-"))
        try:
            if not skip_throughput:
                campaign = campaign_from_dict(bench_campaign_spec(runs, duration), "<bench>")
                results: dict[int, list[tuple[float, float, int, float]]] = {1: [], JOBS: []}
                for rep in range(repeats):
                    order = (1, JOBS) if rep % 2 == 0 else (JOBS, 1)
                    for jobs in order:
                        load = os.getloadavg()[0]
                        side = _timed_side(campaign, jobs, root, f"j{jobs}-{rep}")
                        results[jobs].append(side)
                        console.print(f"  -j {jobs}: {runs} runs in {side[1]:.1f} s (one run {side[3]:.2f} s median, pool start-up "
                                      f"{side[0]:.1f} s, {side[2]} failed; load average before: {load:.1f} on {os.cpu_count()} CPUs)",
                                      highlight=False)
                _print_throughput(results, runs, duration)
            if memory_runs:
                m = _memory(memory_runs, 2, root)
                memory_verdict = "under" if m["peak_mb"] < 500 else "OVER"
                console.print(
                    f"memory: {m['runs']} runs ({m['failed']} failed) in {m['wall_s']:.0f} s with -j 2; parent RSS "
                    f"start {m['base_mb']:.0f} MB, peak [bold]{m['peak_mb']:.0f} MB[/bold], end {m['end_mb']:.0f} MB "
                    f"({memory_verdict} the 500 MB goal)", highlight=False)
        finally:
            shutil.rmtree(root, ignore_errors=True)
    except PROJECT_ERRORS as exc:
        raise fail(exc) from None
