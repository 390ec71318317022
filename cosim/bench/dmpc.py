"""``cosim bench`` (DMPC): the fast backend against IPOPT, side by side, on the same closed loop.

For each scenario the same closed loop (:func:`~cosim.loop.session.scenario_loop`
over the FMU plant) runs per backend, interleaved in one process and in time
(each backend but ipopt, then ipopt, whose loop pauses a third and two thirds
of the way for the others' second and third runs), and the per-control-step
wall time (all agents, all rounds) is compared: a backend's ``step_ms_p50`` is
the median over its runs of each run's median step (so that one run that
shared the machine with another job does not decide), and ``speedup`` is
ipopt's over the backend's, measured in the same process. ``fast`` is ``newton_sens`` (a
Newton step in a control step's first round, sensitivity steps in the rounds
after it, Newton to tolerance in the last); ``newton_kkt``, every round to
tolerance, and ``newton_rti``, one Newton step in every round before the last,
are shown beside it. Each backend's step is split into its solver
calls (``solves_per_step``, ``solve_ms_p50``) and everything else per solve
(``overhead_us_per_solve``: the agent's dual algebra, messages, the link). Agreement is checked on the trajectories
(``max_traj_diff_m``: max over time and vehicles of the position difference)
and on the closed-loop cost (17) (``cost_rel_diff``).

A scaling table follows: n = 2, 4, 8, 16 vehicles on a line graph, no
objects, consensus and LOS cameras along the line, the first 6 control steps
with the fast backend (more backends with ``--scaling-backend``); per-step
time, its ratio to n = 2 and the slope of log(step) against log(n). Beside
them, what each solve was (Newton iterations per solve, the share of
sensitivity steps): the per-agent time follows the negotiation's difficulty,
which grows with n in the start-up (larger dual steps trip the sensitivity
guard and need more Newton iterations). ``cosim bench scaling`` runs the
table alone, on a ring too, over as many steps as asked, with or without
the cameras.

Solver construction (including the one-off C compilation of the fast backend,
cached on disk) happens before the first step and is not timed.

The library is imported inside the functions that use it: ``cosim --help``
imports this module to list the command, and ``cosim.loop`` costs 1.6 s of
imports (CasADi, FMPy, python-can, dronecan; ``python -X importtime``).
"""

from __future__ import annotations

import json as _json
import math
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Callable, Optional

import numpy as np
import typer
from rich.console import Console
from rich.table import Table

from cosim.console import positive

FAST = "fast"
EXACT = "newton_kkt"  # the fast backend's exact variant (every round to tol), for comparison
RTI = "newton_rti"  # one Newton step per intermediate round (the default before newton_sens)
REFERENCE = "ipopt"
# (only fast by default: a second backend's scaling takes the bench close to its 3 minutes; add
# newton_rti with --scaling-backend, whose per-agent cost does not depend on the sensitivity guard)
SCALING_BACKENDS = (FAST,)
# The fast backend's peers (controllers.backends.peers), compared over a shorter closed loop (PeerComparison)
PEER_BACKENDS = ("fatrop", "sqp_hpipm", "sqp_qpoases", "sqp_qrqp", "sqp_qrqp_rti")
# (the peers about as slow per step as the reference: HPIPM in CasADi's interface, qpOASES on the condensed
# Hessian; they run the shorter PeerComparison.slow_window_s)
SLOW_PEERS = ("sqp_hpipm", "sqp_qpoases")


def _run_loop(cfg, fmus: dict, pauses: dict[int, Callable[[], None]] | None = None) -> dict:
    """One closed loop; its step times, trajectories, metrics and counters.

    ``pauses``: after step k (1-based) call ``pauses[k]()`` -- between two steps,
    outside their timing (the bench runs other closed loops there).
    """
    from cosim.loop.session import loop_metrics, scenario_loop
    from cosim.plant.local import open_local_plant
    from cosim.results.metrics import positions, stage_cost_17

    with open_local_plant(cfg, fmus) as plant:
        t0 = time.perf_counter()
        loop = scenario_loop(cfg, plant)
        loop.controller.ready()  # one-off compilation, counted in the setup time and not in the steps
        setup_s = time.perf_counter() - t0
        outcome = loop.run(cfg.control_steps(), None if not pauses else (lambda done, _total: pauses[done]() if done in pauses else None))
    record, agents = loop.recorder, loop.controller.agents
    names = loop.controller.problem.names
    metrics = loop_metrics(cfg, loop) if record.rows else {}
    pos = positions(record.arrays(), names) if record.rows else np.zeros((0, len(names), 2))
    stage_cost = stage_cost_17(record.arrays(), loop.controller.problem) if record.rows else np.zeros(0)
    fallbacks = sum(getattr(a.solver, "fallbacks", 0) for a in agents.values())
    # (the Newton backends' solves their Newton path and continuation did not finish: to the safety net, FATROP)
    safety_net = sum(getattr(a.solver, "safety_net_solves", 0) for a in agents.values())
    # What the agents' solves were (newton_kkt's counters; IPOPT has none): summed over agents and steps.
    solver_stats: dict[str, int] = {}
    for agent in agents.values():
        for key, count in getattr(agent.solver, "stats", {}).items():
            solver_stats[key] = solver_stats.get(key, 0) + count
    solves = sum(a.counters.solves for a in agents.values())
    return {
        "step_s": np.asarray(record.step_times_s),
        "solve_s": np.asarray(record.solve_times_s),
        "positions": pos,
        "stage_cost": stage_cost,
        "metrics": metrics,
        "counters": loop.controller.counters(),
        "backend_fallbacks": fallbacks,
        "safety_net_solves": safety_net,
        "solver_stats": solver_stats,
        "solves": solves,
        "setup_s": setup_s,
        "dt": cfg.controller.dt,
        "error": outcome.error,
    }


def _pctl(values: np.ndarray, q: float) -> float | None:
    return float(np.percentile(values, q)) if values.size else None


def bench_scenario(name: str, duration_s: float, backends: tuple[str, ...], fmus: dict | None = None,
                   fast_repeats: int = 3, log: Callable[[str], None] | None = None,
                   peers: PeerComparison | None = None) -> dict:
    """One scenario, every backend on the same closed loop, interleaved; figures per backend, then per peer.

    ``backends[0]`` is the reference, ``backends[-1]`` the fast backend the
    peers (``peers``, :class:`PeerComparison`) are compared with.
    """
    from cosim.config.scenario import load_scenario
    from cosim.plant.shipped import locate_fmus

    ref, others = backends[0], backends[1:]
    cfgs = {b: load_scenario(name, [f"controller.backend={b}"], duration_s=duration_s) for b in backends}
    fmus = fmus or locate_fmus(cfgs[ref].plant.fmi_version)
    runs: dict[str, list[dict]] = {b: [] for b in backends}
    peers = peers or PeerComparison(())
    if peers.names and max(peers.window(b) for b in peers.names) > duration_s:
        raise ValueError(f"peer window {max(peers.window(b) for b in peers.names):g} s is longer than the closed loop "
                         f"of {duration_s:g} s (the reference's run must cover it)")
    window = {b: load_scenario(name, [f"controller.backend={b}"], duration_s=peers.window(b)) for b in peers.names}
    window_runs: dict[str, list[dict]] = {b: [] for b in window}

    def run(b: str, pauses=None, where=runs, cfg=None) -> None:
        t0 = time.perf_counter()
        where[b].append(_run_loop(cfg or cfgs[b], fmus, pauses))
        if log:
            r = where[b][-1]
            log(f"{name}: {b}{' (peer window)' if where is window_runs else ''} run {len(where[b])}: "
                f"{len(r['step_s'])} steps, step p50 {1e3 * np.median(r['step_s']):.3f} ms, "
                f"{time.perf_counter() - t0:.1f} s wall (setup {r['setup_s']:.1f} s)")

    def run_others() -> None:
        for b in others:
            run(b)

    def run_peer(peer: str) -> Callable[[], None]:
        return lambda: run(peer, where=window_runs, cfg=window[peer])

    # Interleaved in time: the other backends' first runs, then the reference (once: it is the slow
    # one), whose closed loop pauses at equal intervals for the others' next runs and for the peers.
    # A burst of load from other jobs on the host then falls on both sides alike; run back to back, the
    # others' few seconds of runs could all fall into one burst while the reference's minute averages over it.
    repeats = max(1, fast_repeats)
    run_others()
    n_steps = int(round(duration_s / cfgs[ref].controller.dt))
    jobs = _interleaved([run_peer(p) for p in peers.names], [run_others] * (repeats - 1))
    at: dict[int, list] = {}
    for k, job in enumerate(jobs, start=1):
        at.setdefault(max(1, round(k * n_steps / (len(jobs) + 1))), []).append(job)
    run(ref, {step: (lambda js=js: [j() for j in js]) for step, js in at.items()})
    out: dict = {"duration_s": duration_s, "runs": {b: len(v) for b, v in runs.items()},
                 "backends": {b: _backend_row(runs[b], runs[ref]) for b in backends}}
    ref_p50 = out["backends"][ref]["step_ms_p50"]
    for b in backends:
        row = out["backends"][b]
        row["speedup"] = ref_p50 / row["step_ms_p50"] if row["step_ms_p50"] > 0 else None
    if peers.names:
        out["peer_window"] = _peer_rows(window_runs, runs[ref][0], runs[backends[-1]], peers)
    return out


def _interleaved(peer_jobs: list, other_jobs: list) -> list:
    """The peers' jobs with the other backends' repeats spread evenly among them (in time order)."""
    jobs = list(peer_jobs)
    for k, job in enumerate(other_jobs, start=1):
        jobs.insert(round(k * len(peer_jobs) / (len(other_jobs) + 1)) + k - 1, job)
    return jobs


def _backend_row(runs: list[dict], ref_runs: list[dict]) -> dict:
    """A backend's figures over its runs (``speedup`` is set by the caller, from the reference's row)."""
    ref_run = ref_runs[0]
    # A run's median step; a backend's figure is the median over its runs (robust to a run that
    # shared the machine with another job).
    run_p50 = [float(np.median(r["step_s"])) for r in runs]
    steps = np.concatenate([r["step_s"] for r in runs]) * 1e3
    solves = np.concatenate([r["solve_s"] for r in runs]) * 1e3
    first = runs[0]
    diff, cost_diff = _agreement(first, ref_run, len(first["step_s"]))
    # repeat-to-repeat agreement of the same backend (determinism check)
    rep = [float(np.max(np.linalg.norm(r["positions"] - first["positions"], axis=2), initial=0.0))
           for r in runs[1:] if r["positions"].shape == first["positions"].shape]
    # Where a step's time goes: solver calls vs. everything else (agent algebra, messages, link).
    n_solves = solves.size
    return {
        "step_ms_p50": float(np.median(run_p50)) * 1e3,
        "step_ms_p99": _pctl(steps, 99),
        "step_ms_p50_per_run": [v * 1e3 for v in run_p50],
        "solve_ms_p50": _pctl(solves, 50),
        "solves_per_step": n_solves / steps.size if steps.size else None,
        "overhead_us_per_solve": (steps.sum() - solves.sum()) * 1e3 / n_solves if n_solves else None,
        "realtime_factor": first["metrics"].get("realtime_factor"),
        "closed_loop_cost": first["metrics"].get("closed_loop_cost"),
        "cost_rel_diff": cost_diff,
        "max_traj_diff_m": diff,
        "repeat_traj_diff_m": max(rep, default=None),
        "steps": int(len(first["step_s"])),
        "solver_fallbacks": first["counters"]["solver_fallbacks"],
        "backend_ipopt_fallbacks": first["backend_fallbacks"],
        "safety_net_solves": first["safety_net_solves"],
        "setup_s": first["setup_s"],
        "error": first["error"],
    }


def _agreement(run: dict, ref_run: dict, steps: int) -> tuple[float, float | None]:
    """Max position difference [m] and relative closed-loop cost (17) difference against the reference, over ``steps``."""
    n = min(steps, len(run["positions"]), len(ref_run["positions"]))
    diff = float(np.linalg.norm(run["positions"][:n] - ref_run["positions"][:n], axis=2).max(initial=0.0))
    cost, ref_cost = float(np.sum(run["stage_cost"][:n])), float(np.sum(ref_run["stage_cost"][:n]))
    return diff, (abs(cost - ref_cost) / abs(ref_cost) if ref_cost else None)


def _peer_rows(window_runs: dict[str, list[dict]], ref_run: dict, fast_runs: list[dict], peers: PeerComparison) -> dict:
    """Per peer, over its window: step p50/p99, speedup against the reference, the fast backend's against it.

    The fast backend's and the reference's figures are over the same first
    steps of their own runs (the fast backend's: the median over its runs,
    which are spread over the reference's run as the peers' are). A peer is
    ``within_tolerance`` when its closed loop is the reference's to
    ``peers.max_traj_diff_m`` and ``peers.max_cost_rel_diff`` and it ran to the end.
    """
    rows = {}
    for b in peers.names:
        r = window_runs[b][0]
        k = int(round(peers.window(b) / ref_run["dt"]))
        steps = r["step_s"] * 1e3
        p50 = float(np.median(steps))
        ref_p50 = float(np.median(ref_run["step_s"][:k])) * 1e3
        fast_p50 = float(np.median([np.median(f["step_s"][:k]) for f in fast_runs])) * 1e3
        diff, cost_diff = _agreement(r, ref_run, k)
        rows[b] = {
            "window_s": peers.window(b), "steps": int(len(steps)), "step_ms_p50": p50, "step_ms_p99": _pctl(steps, 99),
            "fast_step_ms_p50": fast_p50, "reference_step_ms_p50": ref_p50,
            "speedup": ref_p50 / p50 if p50 > 0 else None, "fast_speedup": p50 / fast_p50 if fast_p50 > 0 else None,
            "solve_ms_p50": _pctl(r["solve_s"] * 1e3, 50), "max_traj_diff_m": diff, "cost_rel_diff": cost_diff,
            "backend_ipopt_fallbacks": r["backend_fallbacks"], "solver_fallbacks": r["counters"]["solver_fallbacks"],
            "setup_s": r["setup_s"], "error": r["error"],
            "within_tolerance": bool(r["error"] is None and len(steps) == k and diff <= peers.max_traj_diff_m
                                     and cost_diff is not None and cost_diff <= peers.max_cost_rel_diff),
        }
    best = min(peers.names, key=lambda b: rows[b]["step_ms_p50"] / rows[b]["fast_step_ms_p50"])
    return {"rows": rows, "best_peer": best, "fast_speedup_over_best": rows[best]["fast_speedup"]}


def scaling_config(n: int, topology: str, cameras: bool, base: str = "docking"):
    """n vehicles 3 m apart along North, all heading North, consensus on a line or ring, no objects."""
    from cosim.config.base import read_yaml
    from cosim.config.scenario import resolve_scenario_path

    data = read_yaml(resolve_scenario_path(base))
    names = [f"v{i + 1}" for i in range(n)]
    vehicles = []
    for i, name in enumerate(names):
        cams = []
        if cameras and i + 1 < n:  # a forward camera on the vehicle behind, looking at the next one
            cams.append({"name": "F", "phi_deg": 0.0, "alpha_deg": 25.0, "target": names[i + 1]})
        vehicles.append({"name": name, "x0": [3.0 * i, 0.5 * (i % 2), 0.0, 0.0, 0.0, 0.0], "cameras": cams})
    edges = [[names[i], names[i + 1]] for i in range(n - 1)]
    if topology == "ring" and n > 2:
        edges.append([names[-1], names[0]])
    data.update(name=f"scaling_{topology}_{n}", vehicles=vehicles, objects=[], graph={"edges": edges})
    return data


def bench_scaling(ns=(2, 4, 8, 16), topologies=("line", "ring"), steps: int = 6, cameras: bool = True,
                  backend: str = FAST, log: Callable[[str], None] | None = None) -> dict:
    """Per-step time of the fast backend against the number of vehicles."""
    from cosim.config.scenario import validate_scenario
    from cosim.plant.shipped import locate_fmus

    fmus = None
    out: dict = {}
    for topo in topologies:
        rows = []
        for n in ns:
            data = scaling_config(n, topo, cameras and topo == "line")
            data["controller"] = dict(data["controller"], backend=backend)
            data["duration_s"] = steps * float(data["controller"]["dt"])
            cfg = validate_scenario(data, f"<scaling {topo} n={n}>")
            fmus = fmus or locate_fmus(cfg.plant.fmi_version)
            r = _run_loop(cfg, fmus)
            st = r["step_s"][1:] if len(r["step_s"]) > 1 else r["step_s"]  # the first step is the cold start
            stats, solves = r["solver_stats"], r["solves"]
            rows.append({"n": n, "step_ms_p50": float(np.median(st) * 1e3), "step_ms_per_agent": float(np.median(st) * 1e3 / n),
                         "solve_ms_p50": float(np.median(r["solve_s"]) * 1e3), "fallbacks": r["counters"]["solver_fallbacks"],
                         "backend_ipopt_fallbacks": r["backend_fallbacks"], "safety_net_solves": r["safety_net_solves"],
                         "solves": solves,
                         # (the work per agent and round, over all steps: why per-agent time moves with n)
                         "newton_iters_per_solve": (stats["fast_iters"] + stats["general_iters"]) / solves if stats else None,
                         "sensitivity_share": stats["sensitivity_steps"] / solves if stats else None})
            if log:
                log(f"scaling {backend} {topo} n={n}: step p50 {rows[-1]['step_ms_p50']:.3f} ms")
        base = rows[0]["step_ms_p50"]
        for row in rows:
            row["ratio_to_n2"] = row["step_ms_p50"] / base
        x = np.log([r["n"] for r in rows])
        y = np.log([r["step_ms_p50"] for r in rows])
        slope = float(np.polyfit(x, y, 1)[0]) if len(rows) > 1 else None
        # From n = 4 on every graph has inner vehicles (two neighbours on a line): the
        # growth with n alone, without the step from "all vehicles are end vehicles".
        inner = [i for i, r in enumerate(rows) if r["n"] >= 4]
        slope4 = float(np.polyfit(x[inner], y[inner], 1)[0]) if len(inner) > 1 else None
        out[topo] = {"rows": rows, "loglog_slope": slope, "loglog_slope_from_n4": slope4,
                     "cameras": bool(cameras and topo == "line"), "steps": steps}
    return out


@dataclass(frozen=True)
class PeerComparison:
    """The peer comparison: which peer backends, over how long a closed loop, and the agreement asked of them.

    Peers run a shorter closed loop than the fast backends (``window_s``): each
    is about as slow as the reference, and ``cosim bench`` must stay within its
    few minutes; the ``slow`` ones (a step of 0.2-0.6 s) a shorter one still
    (``slow_window_s``). Each peer is compared over its window with the same
    first steps of the reference's and the fast backend's runs. The tolerance
    is the issue's: the same closed loop as the reference to 1 cm and 0.5 % of
    the cost.
    """

    names: tuple[str, ...] = PEER_BACKENDS
    window_s: float = 3.0
    slow: tuple[str, ...] = SLOW_PEERS
    slow_window_s: float = 1.0
    max_traj_diff_m: float = 0.01
    max_cost_rel_diff: float = 0.005

    def window(self, peer: str) -> float:
        """The simulated seconds of ``peer``'s closed loop: ``slow_window_s`` for the ``slow`` peers."""
        return min(self.window_s, self.slow_window_s) if peer in self.slow else self.window_s


@dataclass(frozen=True)
class ScalingSpec:
    """The DMPC benchmark's scaling table: numbers of vehicles, control steps per loop, backends."""

    ns: tuple[int, ...] = (2, 4, 8, 16)
    steps: int = 6
    backends: tuple[str, ...] = SCALING_BACKENDS


def bench_dmpc(scenarios=("paper_table1", "docking"), duration_s: float = 20.0, backends=(REFERENCE, EXACT, RTI, FAST),
               fast_repeats: int = 3, scaling: ScalingSpec | None = ScalingSpec(),
               peers: PeerComparison | None = PeerComparison(), floor: bool = True,
               log: Callable[[str], None] | None = None) -> dict:
    """The DMPC benchmark: per scenario and backend, step times, speedup and agreement; the peers; scaling; the floor.

    Returns ``{"scenarios": {name: {"backends": {backend: {...}}, "peer_window": {...}}}, "scaling": {backend:
    {...}}, "floor": {...}, "summary": {...}}``; ``summary`` holds, per scenario, the fast backend's (the last of
    ``backends``) ``speedup``, every backend's ``step_ms_p50`` and ``speedup``, the fast backend's
    ``max_traj_diff_m`` and ``cost_rel_diff``, and with peers the best peer and the fast backend's speedup over it.
    ``peers``, ``scaling`` None: none; ``floor`` False: no floor (:func:`cosim.bench.floor.measure_floor`).
    """
    from cosim.config.scenario import load_scenario
    from cosim.plant.shipped import locate_fmus

    t0 = time.perf_counter()
    backends = tuple(backends)
    result: dict = {"backends": list(backends), "duration_s": duration_s, "scenarios": {}}
    fmus = None
    for name in scenarios:
        if fmus is None:
            fmus = locate_fmus(load_scenario(name).plant.fmi_version)
        result["scenarios"][name] = bench_scenario(name, duration_s, backends, fmus, fast_repeats, log, peers)
    if scaling is not None:
        # (the line graph only, the case; the ring is in ``cosim bench scaling``: with its 9 s
        # this bench took 172 s in a run on a loaded host, too close to its 3 minutes)
        result["scaling"] = {b: bench_scaling(scaling.ns, ("line",), steps=scaling.steps, backend=b, log=log)
                             for b in scaling.backends}
    fast = backends[-1]
    result["summary"] = {
        name: {
            "speedup": s["backends"][fast]["speedup"],
            "step_ms_p50": {b: s["backends"][b]["step_ms_p50"] for b in backends},
            "speedup_by_backend": {b: s["backends"][b]["speedup"] for b in backends},
            "step_ms_p99": {b: s["backends"][b]["step_ms_p99"] for b in backends},
            "max_traj_diff_m": s["backends"][fast]["max_traj_diff_m"],
            "cost_rel_diff": s["backends"][fast]["cost_rel_diff"],
            "realtime_factor": {b: s["backends"][b]["realtime_factor"] for b in backends},
            **({"best_peer": s["peer_window"]["best_peer"],
                "fast_speedup_over_best_peer": s["peer_window"]["fast_speedup_over_best"]} if "peer_window" in s else {}),
        }
        for name, s in result["scenarios"].items()
    }
    if floor:
        from cosim.bench.floor import measure_floor

        result["floor"] = measure_floor(_fast_round_us(result, fast))
    # flat copies of the headline keys (first scenario), for quick greps of the JSON
    if result["summary"]:
        first = next(iter(result["summary"].values()))
        result.update({k: first[k] for k in ("speedup", "step_ms_p50", "max_traj_diff_m", "cost_rel_diff")})
    result["wall_s"] = time.perf_counter() - t0
    return result


def _fast_round_us(result: dict, fast: str) -> dict[str, float]:
    """The fast backend's time per agent and round [us], per scenario: its step p50 over the solves in a step."""
    return {name: s["backends"][fast]["step_ms_p50"] / s["backends"][fast]["solves_per_step"] * 1e3
            for name, s in result["scenarios"].items() if s["backends"][fast]["solves_per_step"]}


def _fmt(v, spec: str = ".4g") -> str:
    if v is None:
        return "-"
    if isinstance(v, float):
        return format(v, spec)
    return str(v)


def bench_dmpc_command(
    json: Optional[Path] = typer.Option(None, "--json", help="Write the results as JSON to this file."),
    duration: float = typer.Option(20.0, "--duration", callback=positive, help="Simulated seconds per closed loop."),
    quick: bool = typer.Option(False, "--quick", help="Short runs (3 s simulated, one fast repeat, n <= 8)."),
    scaling_backend: list[str] = typer.Option(list(SCALING_BACKENDS), "--scaling-backend",
                                              help="Backend of the scaling table (repeat the option for several)."),
    peer: list[str] = typer.Option(list(PEER_BACKENDS), "--peer", help="Peer backend (repeat the option for several)."),
    peer_window: float = typer.Option(PeerComparison.window_s, "--peer-window", min=0.1, callback=positive,
                                      help="Simulated seconds of the peers' closed loops."),
    no_peers: bool = typer.Option(False, "--no-peers", help="Leave the peers out."),
) -> None:
    """DMPC speed: the fast backend vs IPOPT and its peers on paper_table1 and docking, scaling in n, the floor."""
    console = Console(width=max(Console().width, 150))
    _check_backends(scaling_backend, "--scaling-backend")
    _check_backends(peer, "--peer")
    if peer_window > duration:
        raise typer.BadParameter(f"{peer_window:g} s is longer than --duration {duration:g} s (the reference's "
                                 "closed loop must cover the peers' window)", param_hint="--peer-window")
    peers = None if no_peers else PeerComparison(tuple(peer), peer_window)
    kwargs = dict(duration_s=duration, scaling=ScalingSpec(backends=tuple(scaling_backend)), peers=peers)
    if quick:
        kwargs.update(duration_s=min(duration, 3.0), fast_repeats=1,
                      scaling=ScalingSpec((2, 4, 8), 4, tuple(scaling_backend)),
                      peers=None if no_peers else PeerComparison(tuple(peer), min(peer_window, 1.0)))
    res = bench_dmpc(log=lambda s: console.print(f"[dim]{s}[/dim]", highlight=False), **kwargs)
    table = Table(title=f"DMPC per control step (2 agents x L rounds), {res['duration_s']:g} s simulated, FMU plant; "
                        f"fast = newton_sens (sensitivity steps between Newton solves), newton_kkt = every round to tol, "
                        f"newton_rti = one Newton step per round")
    for col in ("scenario", "backend", "step p50 [ms]", "step p99 [ms]", "speedup", "realtime x", "max traj diff [m]",
                "cost rel diff", "solves/step", "solve p50 [us]", "other/solve [us]", "ipopt fallbacks"):
        table.add_column(col, justify="right" if col not in ("scenario", "backend") else "left")
    for name, s in res["scenarios"].items():
        for b, r in s["backends"].items():
            solve_us = None if r["solve_ms_p50"] is None else r["solve_ms_p50"] * 1e3
            table.add_row(name, b, _fmt(r["step_ms_p50"]), _fmt(r["step_ms_p99"]), _fmt(r["speedup"], ".3g"),
                          _fmt(r["realtime_factor"], ".3g"), _fmt(r["max_traj_diff_m"], ".2e"), _fmt(r["cost_rel_diff"], ".2e"),
                          _fmt(r["solves_per_step"], ".3g"), _fmt(solve_us, ".4g"), _fmt(r["overhead_us_per_solve"], ".3g"),
                          _fmt(r["backend_ipopt_fallbacks"]))
    console.print(table)
    for name, s in res["scenarios"].items():
        ref = s["backends"][REFERENCE]["step_ms_p50"]
        solves = s["backends"][REFERENCE]["solves_per_step"]
        if ref and solves:
            console.print(f"{name}: 100x the reference is a step of {ref / 100:.3g} ms, "
                          f"{ref / 100 / solves * 1e3:.3g} us per agent and round, all included")
    if any("peer_window" in s for s in res["scenarios"].values()):
        console.print(_peer_table(res))
    if "floor" in res:
        for line in _floor_lines(res["floor"]):
            console.print(line, highlight=False)
    if "scaling" in res:
        console.print(_scaling_table(res["scaling"]))
    console.print(f"bench wall time {res['wall_s']:.1f} s")
    _write_json(json, res, console)


def _peer_table(res: dict) -> Table:
    """One row per scenario and peer, over the peer's window, beside the fast backend over the same steps."""
    table = Table(title="The fast backend against its peers: each peer's closed loop over its window (first steps of "
                        "the scenario), beside the same steps of ipopt's and fast's runs; same closed loop = within 1 cm "
                        "and 0.5 % of ipopt's cost")
    for col in ("scenario", "peer", "window [s]", "step p50 [ms]", "step p99 [ms]", "fast p50 [ms]", "speedup vs ipopt",
                "fast speedup vs it", "max traj diff [m]", "cost rel diff", "ipopt fallbacks", "same closed loop"):
        table.add_column(col, justify="right" if col not in ("scenario", "peer") else "left")
    for name, s in res["scenarios"].items():
        if "peer_window" not in s:
            continue
        for b, r in s["peer_window"]["rows"].items():
            same = "yes" if r["within_tolerance"] else f"NO{': ' + r['error'] if r['error'] else ''}"
            table.add_row(name, b, _fmt(r["window_s"], "g"), _fmt(r["step_ms_p50"]), _fmt(r["step_ms_p99"]),
                          _fmt(r["fast_step_ms_p50"]), _fmt(r["speedup"], ".3g"), _fmt(r["fast_speedup"], ".3g"),
                          _fmt(r["max_traj_diff_m"], ".2e"), _fmt(r["cost_rel_diff"], ".2e"),
                          _fmt(r["backend_ipopt_fallbacks"]), same)
        best = s["peer_window"]["best_peer"]
        table.add_row(name, f"best: {best}", "", "", "", "", "", _fmt(s["peer_window"]["fast_speedup_over_best"], ".3g"))
    return table


def _floor_lines(floor: dict) -> list[str]:
    """The per-agent, per-round budget of the fast backend against the floor of :func:`cosim.bench.floor.measure_floor`."""
    lines = [f"floor: one Riccati sweep of the local problem (N={floor['N']}, nx={floor['nx']}, nu={floor['nu']}) is "
             f"{floor['sweep_flops']:.0f} flops; this machine: {floor['peak_gflops']:.3g} GFLOP/s on a "
             f"{floor['matmul_n']}x{floor['matmul_n']} matmul (numpy BLAS), {floor['kernel_gflops']:.3g} GFLOP/s in the "
             f"compiled sweep ({floor['kernel_us']:.3g} us a sweep); floor {floor['floor_us']:.3g} us"]
    for name, us in floor["fast_round_us"].items():
        lines.append(f"{name}: fast takes {us:.3g} us per agent and round, all included: "
                     f"{us / floor['floor_us']:.3g}x the floor, {us / floor['kernel_us']:.3g}x the compiled sweep")
    return lines


def _check_backends(names: list[str], option: str) -> None:
    """Refuse an unknown backend name before anything runs (Typer's usage error, naming ``option``)."""
    from controllers.backends import check_backend
    from controllers.errors import ControllerConfigError

    try:
        for b in names:
            check_backend(b, option)
    except ControllerConfigError as exc:
        raise typer.BadParameter(str(exc).removeprefix(f"{option}: "), param_hint=option) from None


def _scaling_table(scaling: dict) -> Table:
    """The scaling results of :func:`bench_scaling`, one row per backend, topology and n."""
    tables = [s for by_topo in scaling.values() for s in by_topo.values()]
    cameras, steps = any(s["cameras"] for s in tables), tables[0]["steps"]
    st = Table(title=f"Scaling in n (no objects, consensus{'; LOS cameras on the line' if cameras else ', no cameras'}), "
                     f"{steps} control steps")
    for col in ("backend", "topology", "n", "step p50 [ms]", "per agent [ms]", "step(n)/step(2)", "solves",
                "to ipopt", "to fatrop", "Newton its/solve", "sensitivity steps"):
        st.add_column(col, justify="right")
    for backend, by_topo in scaling.items():
        for topo, s in by_topo.items():
            for row in s["rows"]:
                st.add_row(backend, topo, str(row["n"]), _fmt(row["step_ms_p50"]), _fmt(row["step_ms_per_agent"]),
                           _fmt(row["ratio_to_n2"], ".3g"), _fmt(row["solves"]), _fmt(row["backend_ipopt_fallbacks"]),
                           _fmt(row["safety_net_solves"]),
                           _fmt(row["newton_iters_per_solve"], ".3g"),
                           "-" if row["sensitivity_share"] is None else f"{row['sensitivity_share']:.0%}")
            st.add_row(backend, topo, "slope", _fmt(s["loglog_slope"], ".3g"), "", "(log-log fit)")
            st.add_row(backend, topo, "slope n>=4", _fmt(s["loglog_slope_from_n4"], ".3g"), "", "(log-log fit)")
    return st


def _write_json(path: Optional[Path], res: dict, console: Console) -> None:
    if path is not None:
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_text(_json.dumps(res, indent=2, default=_json_default))
        console.print(f"wrote {path}")


def bench_scaling_command(
    json: Optional[Path] = typer.Option(None, "--json", help="Write the results as JSON to this file."),
    steps: int = typer.Option(6, "--steps", min=2, help="Control steps per closed loop (the bench's table: 6)."),
    backend: list[str] = typer.Option(list(SCALING_BACKENDS), "--backend",
                                      help="Backend (repeat the option for several)."),
    n: list[int] = typer.Option([2, 4, 8, 16], "--n", min=2, help="Numbers of vehicles (repeat the option)."),
    cameras: bool = typer.Option(True, "--cameras/--no-cameras", help="LOS cameras along the line (each looks at the next vehicle)."),
) -> None:
    """Only the scaling table (n = 2, 4, 8, 16 on a line and a ring), over as many control steps as asked.

    The DMPC benchmark's table covers the start-up (6 steps); longer runs show
    what the fast backend does once the vehicles saturate their thrust and the
    consensus duals wind up (the ipopt fallbacks column).
    """
    _check_backends(backend, "--backend")
    console = Console(width=max(Console().width, 150))
    t0 = time.perf_counter()
    res = {"steps": steps, "scaling": {b: bench_scaling(tuple(n), steps=steps, cameras=cameras, backend=b,
                                                        log=lambda s: console.print(f"[dim]{s}[/dim]")) for b in backend}}
    res["wall_s"] = time.perf_counter() - t0
    console.print(_scaling_table(res["scaling"]))
    console.print(f"bench wall time {res['wall_s']:.1f} s")
    _write_json(json, res, console)


def _json_default(o):
    if isinstance(o, np.generic):
        return o.item()
    if isinstance(o, float) and not math.isfinite(o):
        return None
    raise TypeError(type(o).__name__)


if __name__ == "__main__":
    app = typer.Typer(add_completion=False)
    app.command()(bench_dmpc_command)
    app()
