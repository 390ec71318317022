"""``cosim bench tune``: is a run cheap enough to search? Cold against warm, and the network path per step.

One invocation measures, for one scenario (default ``docking_acoustic``, the
modem case a tuning trial runs):

- **cold**: the wall time of ``cosim run SCENARIO --no-figures`` in a new
  process (imports, the agents' solvers built, the disk cache of generated code
  warm, the run, its records);
- **warm**: the same run as a warm campaign worker does it
  (:func:`cosim.campaign.worker.execute_case` in this process, after one run
  that warmed it): imports kept, the agents' solvers reused from the process's
  pool (:mod:`cosim.negotiation.agent_pool`; how many were built is printed, 0
  when the pool works);
- **network path per step**: every call the run made to its transport (send,
  deliveries, positions), recorded once and replayed on a fresh transport
  (encode, fragment, MAC, network events, decode): its CPU per control step,
  and the events table built at the end, per step. The replay is the run's own
  traffic, to the bit (the same deliveries come out), without the solves.

Cold and warm alternate (cold, warm, warm, cold, ...) ``--repeats`` times, so
load from other jobs falls on both; the ratio warm / cold is one per pair, with
its spread and a verdict on the goal (<= 0.25x), of wall times (the goal's) and
of CPU seconds (the cold process's and its children's, the warm run's
process time: less moved by other jobs' load on a shared host). The network path's goal is
< 1 ms per step.

The library is imported inside the functions that use it: ``cosim --help``
imports this module to list the command (``python -X importtime``).
"""

from __future__ import annotations

import json
import os
import resource
import subprocess
import sys
import time
from pathlib import Path
from typing import Optional

import numpy as np
import typer

from cosim.bench.spread import Spread, describe, pair_ratios
from cosim.console import SafeConsole, fail, positive
from cosim.errors import PROJECT_ERRORS
from cosim.results.files import write_json_atomic
from cosim.scratch import ScratchFolder

console = SafeConsole()
WARM_GOAL = 0.25
NETWORK_GOAL_MS = 1.0
TRANSPORT_CALLS = ("send", "deliveries_until", "update_positions")


def _children_cpu_s() -> float:
    usage = resource.getrusage(resource.RUSAGE_CHILDREN)
    return usage.ru_utime + usage.ru_stime


def cold_run(scenario: str, duration: float | None, out: Path) -> tuple[float, float]:
    """Wall and CPU seconds (its own and its children's) of ``cosim run SCENARIO --no-figures`` in a new process."""
    cmd = [sys.executable, "-m", "cosim.cli", "run", scenario, "--no-figures", "--out", str(out), "--overwrite"]
    if duration is not None:
        cmd += ["--duration", repr(duration)]
    cpu, start = _children_cpu_s(), time.perf_counter()
    done = subprocess.run(cmd, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, check=False)
    wall, cpu = time.perf_counter() - start, _children_cpu_s() - cpu
    if done.returncode != 0:
        raise RuntimeError(f"cold run failed ({done.returncode}): {done.stdout.decode(errors='replace')[-2000:]}")
    return wall, cpu


def warm_run(cfg) -> tuple[float, float, int]:
    """Wall and CPU seconds of the run as a warm campaign worker does it, and the agents it built."""
    from cosim.negotiation.agent_pool import AGENT_POOL
    from cosim.tune.evaluate import execute_trial_run, run_task

    built = AGENT_POOL.built
    cpu, start = time.process_time(), time.perf_counter()
    result = execute_trial_run(run_task(cfg, 0, 0, {}, None))
    wall, cpu = time.perf_counter() - start, time.process_time() - cpu
    metrics = json.loads(result["files"]["metrics.json"])
    if metrics.get("status") != "ok":
        raise RuntimeError(f"warm run {metrics.get('status')}: {metrics.get('error')}")
    return wall, cpu, AGENT_POOL.built - built


class RecordingTransport:
    """A transport that passes every call on to ``inner`` and keeps it (name, arguments), in order."""

    def __init__(self, inner) -> None:
        self.inner = inner
        self.calls: list[tuple[str, tuple]] = []

    def __getattr__(self, name: str):
        attribute = getattr(self.inner, name)
        if name not in TRANSPORT_CALLS:
            return attribute

        def recorded(*args):
            # (the states' arrays copied: a plant may reuse them, and the replay must see these positions)
            kept = ({k: np.array(v) for k, v in args[0].items()},) if name == "update_positions" else args
            self.calls.append((name, kept))
            return attribute(*args)

        return recorded


def record_traffic(cfg) -> tuple[list[tuple[str, tuple]], int]:
    """Every transport call of one closed loop of ``cfg`` (its own transport, recorded), and its control steps."""
    from cosim.config.spec import resolve_run
    from cosim.loop.session import scenario_loop
    from cosim.negotiation.transports import make_transport
    from cosim.plant.open import open_plant
    from cosim.plant.shipped import locate_fmus

    spec = resolve_run(cfg)
    transport = RecordingTransport(make_transport(spec.network, spec.neighbours(), cfg.seed))
    with open_plant(cfg, locate_fmus(cfg.plant.fmi_version)) as plant:
        loop = scenario_loop(spec, plant, transport=transport)
        outcome = loop.run(cfg.control_steps())
    loop.controller.release()
    if outcome.error:
        raise RuntimeError(f"recording run failed: {outcome.error}")
    return transport.calls, outcome.steps


def replay_traffic(cfg, calls: list[tuple[str, tuple]], steps: int) -> dict:
    """The recorded calls on a fresh transport: CPU ms per step of the calls, and of the events table after."""
    from cosim.config.spec import resolve_run
    from cosim.negotiation.transports import make_transport

    spec = resolve_run(cfg)
    transport = make_transport(spec.network, spec.neighbours(), cfg.seed)
    bound = [(getattr(transport, name), args) for name, args in calls]
    delivered = 0
    start = time.thread_time()
    for method, args in bound:
        out = method(*args)
        if isinstance(out, list):
            delivered += len(out)
    path_s = time.thread_time() - start
    start = time.thread_time()
    transport.events_table()
    table_s = time.thread_time() - start
    return {"path_ms_per_step": 1e3 * path_s / steps, "events_table_ms_per_step": 1e3 * table_s / steps,
            "delivered": delivered}


def bench_tune(scenario: str = "docking_acoustic", duration: float | None = None, repeats: int = 3,
               log=console.print) -> dict:
    """Cold and warm runs interleaved, their ratios, and the network path per step (see the module docstring)."""
    from cosim.config.scenario import load_scenario
    from cosim.plant.shipped import build_fmus

    build_fmus()
    cfg = load_scenario(scenario, [], duration)
    with ScratchFolder("bench-tune") as scratch:  # (the cold runs' records, deleted at the end)
        runs, built, loads, first = _interleaved_runs(cfg, scenario, duration, repeats, scratch.path, log)
    first_wall, first_built = first
    calls, steps = record_traffic(cfg)
    replays = [replay_traffic(cfg, calls, steps) for _ in range(max(3, repeats))]
    cold, warm = [r[0] for r in runs["cold"]], [r[0] for r in runs["warm"]]
    cold_cpu, warm_cpu = [r[1] for r in runs["cold"]], [r[1] for r in runs["warm"]]
    return {
        "scenario": scenario, "duration_s": cfg.duration_s, "steps": steps, "repeats": repeats,
        "cold_s": cold, "warm_s": warm, "cold_cpu_s": cold_cpu, "warm_cpu_s": warm_cpu,
        "warm_agents_built": built, "load_averages": loads,
        "first_run_s": first_wall, "first_run_agents_built": first_built,
        "warm_over_cold": _spread_dict(Spread.of(pair_ratios(warm, cold))),
        "warm_over_cold_cpu": _spread_dict(Spread.of(pair_ratios(warm_cpu, cold_cpu))),
        "network_path_ms_per_step": _spread_dict(Spread.of(r["path_ms_per_step"] for r in replays)),
        "events_table_ms_per_step": _spread_dict(Spread.of(r["events_table_ms_per_step"] for r in replays)),
        "transport_calls": len(calls), "messages_delivered": replays[0]["delivered"],
    }


def _interleaved_runs(cfg, scenario: str, duration: float | None, repeats: int, root: Path, log):
    """A first warm-up run in process, then ``repeats`` cold/warm pairs, alternating which goes first."""
    first_wall, _, first_built = warm_run(cfg)  # (imports, agents built: what the warm runs then reuse)
    log(f"  first in-process run (warms this process): {first_wall:.2f} s, {first_built} agents built", highlight=False)
    runs: dict[str, list[tuple[float, float]]] = {"cold": [], "warm": []}
    built, loads = [], []
    for rep in range(repeats):
        for side in (("cold", "warm") if rep % 2 == 0 else ("warm", "cold")):
            loads.append(os.getloadavg()[0])
            if side == "cold":
                runs["cold"].append(cold_run(scenario, duration, root / f"cold-{rep}"))
            else:
                wall, cpu, new = warm_run(cfg)
                runs["warm"].append((wall, cpu))
                built.append(new)
            log(f"  {side}: {runs[side][-1][0]:.2f} s, CPU {runs[side][-1][1]:.2f} s (load average before: "
                f"{loads[-1]:.1f} on {os.cpu_count()} CPUs)", highlight=False)
    return runs, built, loads, (first_wall, first_built)


def _spread_dict(spread: Spread | None) -> dict | None:
    return None if spread is None else spread.as_dict()


def _print(res: dict) -> None:
    ratio = Spread(**res["warm_over_cold"]) if res["warm_over_cold"] else None
    path = Spread(**res["network_path_ms_per_step"]) if res["network_path_ms_per_step"] else None
    table = res["events_table_ms_per_step"]
    console.print(f"{res['scenario']}, {res['duration_s']:g} s simulated ({res['steps']} control steps):", highlight=False)
    console.print(f"  cold run (new process): {Spread.of(res['cold_s']).text('.2f')} s; warm run (a warm worker, "
                  f"{sum(res['warm_agents_built'])} agents built): {Spread.of(res['warm_s']).text('.2f')} s", highlight=False)
    console.print(f"  warm / cold: [bold]{describe(ratio, WARM_GOAL, higher_is_better=False, spec='.3f')}[/bold]",
                  highlight=False)
    cpu = Spread(**res["warm_over_cold_cpu"]) if res["warm_over_cold_cpu"] else None
    console.print(f"  warm / cold in CPU seconds (less moved by other jobs' load): "
                  f"{describe(cpu, WARM_GOAL, higher_is_better=False, spec='.3f')}", highlight=False)
    console.print(f"  network path per control step (CPU, {res['transport_calls']} transport calls replayed, "
                  f"{res['messages_delivered']} messages delivered): [bold]"
                  f"{describe(path, NETWORK_GOAL_MS, higher_is_better=False, spec='.3f')}[/bold] ms; events table "
                  f"{table['median']:.3f} ms per step more", highlight=False)


def bench_tune_command(
    scenario: str = typer.Option("docking_acoustic", "--scenario", help="The scenario a trial runs (shipped name or YAML path)."),
    duration: Optional[float] = typer.Option(None, "--duration", callback=positive,
                                             help="Simulated seconds (default the scenario's)."),
    repeats: int = typer.Option(3, "--repeats", min=1, help="Interleaved (cold, warm) pairs, one ratio each (a verdict needs 3)."),
    json_out: Optional[Path] = typer.Option(None, "--json", help="Write the figures as JSON to this file."),
) -> None:
    """Cold run against a warm worker's run (goal <= 0.25x) and the network path per control step (goal < 1 ms)."""
    try:
        res = bench_tune(scenario, duration, repeats)
    except PROJECT_ERRORS as exc:
        raise fail(exc) from None
    _print(res)
    if json_out is not None:
        write_json_atomic(json_out, res)
