"""``cosim bench`` (DMPC): the fast backend against IPOPT, side by side, on the same closed loop.

For each scenario the same closed loop (:func:`~cosim.loop.session.scenario_loop`
over the FMU plant) runs per backend and per peer, all of them in one process
and interleaved in slices of one window (:func:`interleave`: ``slice_steps``
control steps of each loop in turn, the order rotating, so that a burst of load
from other jobs on the host falls on every backend alike). Every ratio is one
per slice -- the same control steps of both loops, run one after the other --
and is reported as its spread (min, median, max; :mod:`cosim.bench.spread`)
with a verdict against its goal: ``meets`` only when the whole spread is on
the goal's side. ``speedup`` is ipopt's step over the backend's, over ipopt's
first ``reference_window_s`` (a few hundred times slower than ``fast``, ipopt
is timed there only); its whole closed loop, which the agreement figures
need, runs at the same time in a separate process (the same loop to the bit:
``reference_repeat_diff_m``). ``fast`` is ``newton_sens`` (a
Newton step in a control step's first round, sensitivity steps in the rounds
after it, Newton to tolerance in the last); ``newton_kkt``, every round to
tolerance, and ``newton_rti``, one Newton step in every round before the last,
are shown beside it. Each backend's step is split into its solver
calls (``solves_per_step``, ``solve_ms_p50``) and everything else per solve
(``overhead_us_per_solve``: the agent's dual algebra, messages, the link); a
separate loop of ``fast`` times each of its generated calls
(:func:`breakdown_run`). Agreement is checked on the trajectories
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

from cosim.bench.spread import Spread, describe, verdict
from cosim.console import SafeConsole, non_negative, positive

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
#: Goals: fast over IPOPT per control step (issue 4), fast over the best peer (issue 24)
SPEEDUP_GOAL, PEER_GOAL = 100.0, 10.0


class SteppedLoop:
    """A scenario's closed loop on the FMU plant, advanced a slice of steps at a time.

    Several of them advance in turn (:func:`interleave`), so that the load of
    other jobs on the host falls on every backend alike. The steps are those
    of :meth:`cosim.loop.control_loop.ControlLoop.run` (no watchdog: the
    bench's loops have none). Solver construction (including the one-off C
    compilation of the fast backend, cached on disk) happens here and is not timed.
    """

    def __init__(self, cfg, fmus: dict, label: str) -> None:
        from contextlib import ExitStack

        from cosim.loop.control_loop import LoopOutcome
        from cosim.loop.session import scenario_loop
        from cosim.plant.local import open_local_plant

        self.cfg, self.label, self.total = cfg, label, cfg.control_steps()
        self._stack = ExitStack()
        try:
            plant = self._stack.enter_context(open_local_plant(cfg, fmus))
            t0 = time.perf_counter()
            self.loop = scenario_loop(cfg, plant)
            self.loop.controller.ready()  # one-off compilation, counted in the setup time and not in the steps
            self.setup_s = time.perf_counter() - t0
        except BaseException:
            self._stack.close()
            raise
        self.outcome = LoopOutcome(0, self.total)
        self.loop.pacer.start()

    @property
    def done(self) -> bool:
        """All steps run, or the loop failed."""
        return self.outcome.steps >= self.total or self.outcome.error is not None

    def advance(self, n: int) -> None:
        """Run the next ``n`` control steps (fewer at the end, none once failed)."""
        from cosim.clock import to_s
        from cosim.errors import PROJECT_ERRORS

        loop = self.loop
        for _ in range(n):
            if self.done:
                return
            k = self.outcome.steps
            t_ns = k * loop.period_ns
            try:
                loop.pacer.wait(k)
                loop.step(k, t_ns)
                self.outcome.steps += 1
                loop.plant.advance_to(t_ns + loop.period_ns)
            except PROJECT_ERRORS as exc:
                self.outcome.error, self.outcome.failed_at_ns = f"t={to_s(t_ns):.3f} s: {exc}", t_ns

    def close(self) -> dict:
        """Close the plant; the loop's step times, trajectories, metrics and counters."""
        try:
            return _loop_figures(self.cfg, self.loop, self.outcome.error, self.setup_s)
        finally:
            self._stack.close()


def _loop_figures(cfg, loop, error: str | None, setup_s: float) -> dict:
    """What the bench keeps of a closed loop that ran."""
    from cosim.loop.session import loop_metrics
    from cosim.results.metrics import positions, stage_cost_17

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
        "error": error,
    }


def _run_loop(cfg, fmus: dict, after_step: Callable[[SteppedLoop], None] | None = None) -> dict:
    """One closed loop, start to end; its step times, trajectories, metrics and counters.

    ``after_step``: called with the loop after each control step, outside the timed step.
    """
    loop = SteppedLoop(cfg, fmus, "")
    if after_step is None:
        loop.advance(loop.total)
    else:
        while not loop.done:
            loop.advance(1)
            after_step(loop)
    return loop.close()


def active_camera_constraints(loop: SteppedLoop) -> int:
    """The LOS constraints between vehicles that are active now: positive multipliers, per knot and cone side.

    Each camera is counted once, in its observer's copy of the duals (the
    target keeps its own copy, equal over an ideal link).
    """
    count = 0
    for agent in loop.loop.controller.agents.values():
        for cam in agent.cameras:
            if cam.vehicle == agent.name:
                count += int(np.count_nonzero(agent.lam[cam.name] > 0.0))
    return count


def reference_run(name: str, duration_s: float) -> dict:
    """The reference's (IPOPT's) closed loop of scenario ``name``, start to end (run in a separate process).

    Only its trajectory, cost and counters are used (the agreement of every
    backend with it); its speed is measured over the first steps, interleaved
    with the others, in the bench's own process.
    """
    from cosim.config.scenario import load_scenario
    from cosim.plant.shipped import locate_fmus

    cfg = load_scenario(name, [f"controller.backend={REFERENCE}"], duration_s=duration_s)
    return _run_loop(cfg, locate_fmus(cfg.plant.fmi_version))


def interleave(loops: list[SteppedLoop], slice_steps: int, log: Callable[[str], None] | None = None) -> None:
    """Advance every loop by ``slice_steps`` in turn until all are done, the order rotating from slice to slice.

    Slice j of every loop covers the same control steps (``j * slice_steps``
    on), run one after the other: A, B, C, then B, C, A, ... A loop that is
    done (its window is shorter) drops out of the turns.
    """
    j = 0
    while True:
        active = [loop for loop in loops if not loop.done]
        if not active:
            return
        turn = j % len(active)
        for loop in active[turn:] + active[:turn]:
            loop.advance(slice_steps)
        j += 1
        if log and j % max(1, 100 // slice_steps) == 0:
            log(f"  interleaved slice {j}: " + ", ".join(f"{loop.label} {loop.outcome.steps}/{loop.total}"
                                                           for loop in loops))


def slice_ratios(numerator_s: np.ndarray, denominator_s: np.ndarray, slice_steps: int) -> list[float]:
    """One ratio per interleaved slice: the numerator's median step over the denominator's, over the steps both ran."""
    n = min(len(numerator_s), len(denominator_s))
    out = []
    for a in range(0, n, slice_steps):
        b = min(n, a + slice_steps)
        den = float(np.median(denominator_s[a:b]))
        if den > 0:
            out.append(float(np.median(numerator_s[a:b])) / den)
    return out


def _pctl(values: np.ndarray, q: float) -> float | None:
    return float(np.percentile(values, q)) if values.size else None


@dataclass(frozen=True)
class Interleaving:
    """How the bench interleaves its closed loops.

    ``slice_steps`` control steps of one loop, then of the next, ...; the
    reference (IPOPT, a few hundred times slower than ``fast``) is timed over
    its first ``reference_window_s`` only (at least the peers' window), in
    slices with every other backend; its whole closed loop, which the
    agreement figures need, runs at the same time in a separate process
    (``reference_process``; False: in this process, after the others).
    """

    slice_steps: int = 5
    reference_window_s: float = 3.0
    reference_process: bool = True


def bench_scenario(name: str, duration_s: float, backends: tuple[str, ...], fmus: dict | None = None,
                   log: Callable[[str], None] | None = None, peers: PeerComparison | None = None,
                   interleaving: Interleaving = Interleaving(), reference: Callable[[], dict] | None = None) -> dict:
    """One scenario, every backend on the same closed loop, interleaved; figures per backend, then per peer.

    ``backends[0]`` is the reference, ``backends[-1]`` the fast backend the
    peers (``peers``, :class:`PeerComparison`) are compared with.
    ``reference``: returns the reference's whole closed loop (:func:`reference_run`);
    None: run it here when the reference's window is shorter than the loop.
    """
    raw = measure_scenario(name, duration_s, backends, fmus, log, peers, interleaving)
    if reference is None and raw["reference_window_s"] < duration_s:
        reference = lambda: reference_run(name, duration_s)  # noqa: E731
    return score_scenario(raw, reference() if reference is not None else None)


def measure_scenario(name: str, duration_s: float, backends: tuple[str, ...], fmus: dict | None = None,
                     log: Callable[[str], None] | None = None, peers: PeerComparison | None = None,
                     interleaving: Interleaving = Interleaving()) -> dict:
    """Every backend's and peer's closed loop of scenario ``name``, interleaved in slices; the raw runs."""
    from cosim.config.scenario import load_scenario
    from cosim.plant.shipped import locate_fmus

    peers = peers or PeerComparison(())
    ref = backends[0]
    if peers.names and max(peers.window(b) for b in peers.names) > duration_s:
        raise ValueError(f"peer window {max(peers.window(b) for b in peers.names):g} s is longer than the closed loop "
                         f"of {duration_s:g} s (the reference's run must cover it)")
    ref_window = min(duration_s, max([interleaving.reference_window_s, *(peers.window(b) for b in peers.names)]))
    cfg = lambda b, d: load_scenario(name, [f"controller.backend={b}"], duration_s=d)  # noqa: E731
    fmus = fmus or locate_fmus(cfg(ref, duration_s).plant.fmi_version)
    specs = [(ref, ref_window, False)] + [(b, duration_s, False) for b in backends[1:]]
    specs += [(p, peers.window(p), True) for p in peers.names]
    loops = []
    try:
        for b, d, is_peer in specs:
            loops.append(SteppedLoop(cfg(b, d), fmus, f"{b} (peer)" if is_peer else b))
            if log:
                log(f"{name}: {loops[-1].label}: {loops[-1].total} steps, setup {loops[-1].setup_s:.1f} s")
        t0 = time.perf_counter()
        interleave(loops, interleaving.slice_steps, log)
        if log:
            log(f"{name}: {len(loops)} closed loops interleaved in slices of {interleaving.slice_steps} steps: "
                f"{time.perf_counter() - t0:.1f} s wall")
    finally:
        results = [loop.close() for loop in loops]
    runs = {b: r for (b, _, is_peer), r in zip(specs, results) if not is_peer}
    window_runs = {b: r for (b, _, is_peer), r in zip(specs, results) if is_peer}
    return {"name": name, "duration_s": duration_s, "backends": backends, "runs": runs, "window_runs": window_runs,
            "peers": peers, "reference_window_s": ref_window, "slice_steps": interleaving.slice_steps}


def score_scenario(raw: dict, reference: dict | None) -> dict:
    """The figures of :func:`measure_scenario`'s runs; ``reference``: the reference's whole closed loop (None: the
    reference's window covered it)."""
    backends, runs, ref = raw["backends"], raw["runs"], raw["backends"][0]
    ref_full = reference if reference is not None else runs[ref]
    out: dict = {"duration_s": raw["duration_s"], "reference_window_s": raw["reference_window_s"],
                 "slice_steps": raw["slice_steps"], "runs": {b: 1 for b in backends},
                 "reference_separate_process": reference is not None,
                 "backends": {b: _backend_row(runs[b], runs[ref], ref_full, raw["slice_steps"]) for b in backends}}
    if reference is not None:
        # the same closed loop twice (the window here, the whole loop there): they must agree to the bit
        out["reference_repeat_diff_m"], _ = _agreement(runs[ref], reference, len(runs[ref]["step_s"]))
    if raw["peers"].names:
        out["peer_window"] = _peer_rows(raw["window_runs"], runs[ref], ref_full, runs[backends[-1]], raw["peers"],
                                        raw["slice_steps"])
    return out


def _backend_row(run: dict, ref_window_run: dict, ref_full: dict, slice_steps: int) -> dict:
    """A backend's figures: its steps over the whole loop, its speed-up over the reference's window in slices."""
    steps = run["step_s"] * 1e3
    solves = run["solve_s"] * 1e3
    diff, cost_diff = _agreement(run, ref_full, len(run["step_s"]))
    spread = Spread.of(slice_ratios(ref_window_run["step_s"], run["step_s"], slice_steps))
    k = len(ref_window_run["step_s"])
    n_solves = solves.size
    return {
        "step_ms_p50": _pctl(steps, 50),
        "step_ms_p99": _pctl(steps, 99),
        "window_step_ms_p50": _pctl(steps[:k], 50),
        "speedup": spread.median if spread else None,
        "speedup_spread": spread.as_dict() if spread else None,
        "solve_ms_p50": _pctl(solves, 50),
        "solves_per_step": n_solves / steps.size if steps.size else None,
        # Where a step's time goes: solver calls vs. everything else (agent algebra, messages, link).
        "overhead_us_per_solve": (steps.sum() - solves.sum()) * 1e3 / n_solves if n_solves else None,
        "realtime_factor": run["metrics"].get("realtime_factor"),
        "closed_loop_cost": run["metrics"].get("closed_loop_cost"),
        "cost_rel_diff": cost_diff,
        "max_traj_diff_m": diff,
        "steps": int(len(run["step_s"])),
        "solver_fallbacks": run["counters"]["solver_fallbacks"],
        "backend_ipopt_fallbacks": run["backend_fallbacks"],
        "safety_net_solves": run["safety_net_solves"],
        "setup_s": run["setup_s"],
        "error": run["error"],
    }


def _agreement(run: dict, ref_run: dict, steps: int) -> tuple[float, float | None]:
    """Max position difference [m] and relative closed-loop cost (17) difference against the reference, over ``steps``."""
    n = min(steps, len(run["positions"]), len(ref_run["positions"]))
    diff = float(np.linalg.norm(run["positions"][:n] - ref_run["positions"][:n], axis=2).max(initial=0.0))
    cost, ref_cost = float(np.sum(run["stage_cost"][:n])), float(np.sum(ref_run["stage_cost"][:n]))
    return diff, (abs(cost - ref_cost) / abs(ref_cost) if ref_cost else None)


def _peer_rows(window_runs: dict[str, dict], ref_window_run: dict, ref_full: dict, fast_run: dict,
               peers: PeerComparison, slice_steps: int) -> dict:
    """Per peer, over its window: step p50/p99, speedups against the reference and the fast backend's against it.

    Every ratio is one per interleaved slice (the peer's, the reference's and
    the fast backend's slices cover the same steps, run one after the other),
    given as its spread. A peer is ``within_tolerance`` when its closed loop is
    the reference's to ``peers.max_traj_diff_m`` and ``peers.max_cost_rel_diff``
    and it ran to the end.
    """
    rows = {}
    for b in peers.names:
        r = window_runs[b]
        k = int(round(peers.window(b) / ref_full["dt"]))
        steps = r["step_s"] * 1e3
        fast_spread = Spread.of(slice_ratios(r["step_s"], fast_run["step_s"][:k], slice_steps))
        ref_spread = Spread.of(slice_ratios(ref_window_run["step_s"][:k], r["step_s"], slice_steps))
        diff, cost_diff = _agreement(r, ref_full, k)
        rows[b] = {
            "window_s": peers.window(b), "steps": int(len(steps)), "step_ms_p50": _pctl(steps, 50),
            "step_ms_p99": _pctl(steps, 99),
            "fast_step_ms_p50": _pctl(fast_run["step_s"][:k] * 1e3, 50),
            "reference_step_ms_p50": _pctl(ref_window_run["step_s"][:k] * 1e3, 50),
            "speedup": ref_spread.median if ref_spread else None,
            "speedup_spread": ref_spread.as_dict() if ref_spread else None,
            "fast_speedup": fast_spread.median if fast_spread else None,
            "fast_speedup_spread": fast_spread.as_dict() if fast_spread else None,
            "solve_ms_p50": _pctl(r["solve_s"] * 1e3, 50), "max_traj_diff_m": diff, "cost_rel_diff": cost_diff,
            "backend_ipopt_fallbacks": r["backend_fallbacks"], "solver_fallbacks": r["counters"]["solver_fallbacks"],
            "setup_s": r["setup_s"], "error": r["error"],
            "within_tolerance": bool(r["error"] is None and len(steps) == k and diff <= peers.max_traj_diff_m
                                     and cost_diff is not None and cost_diff <= peers.max_cost_rel_diff),
        }
    best = min(peers.names, key=lambda b: rows[b]["fast_speedup"] or math.inf)
    spread = rows[best]["fast_speedup_spread"]
    return {"rows": rows, "best_peer": best, "fast_speedup_over_best": rows[best]["fast_speedup"],
            "fast_speedup_over_best_spread": spread,
            "verdict": verdict(Spread(**spread) if spread else None, PEER_GOAL)}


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
                  backend: str = FAST, log: Callable[[str], None] | None = None, base: str = "docking") -> dict:
    """Per-step time of the fast backend against the number of vehicles (the controller and plant of ``base``)."""
    from cosim.config.scenario import validate_scenario
    from cosim.plant.shipped import locate_fmus

    fmus = None
    out: dict = {}
    for topo in topologies:
        rows = []
        for n in ns:
            data = scaling_config(n, topo, cameras and topo == "line", base)
            data["controller"] = dict(data["controller"], backend=backend)
            data["duration_s"] = steps * float(data["controller"]["dt"])
            cfg = validate_scenario(data, f"<scaling {topo} n={n}>")
            fmus = fmus or locate_fmus(cfg.plant.fmi_version)
            active: list[int] = []
            r = _run_loop(cfg, fmus, lambda loop: active.append(active_camera_constraints(loop)))
            st = r["step_s"][1:] if len(r["step_s"]) > 1 else r["step_s"]  # the first step is the cold start
            stats, solves = r["solver_stats"], r["solves"]
            rows.append({"n": n, "step_ms_p50": float(np.median(st) * 1e3), "step_ms_per_agent": float(np.median(st) * 1e3 / n),
                         "solve_ms_p50": float(np.median(r["solve_s"]) * 1e3), "fallbacks": r["counters"]["solver_fallbacks"],
                         "backend_ipopt_fallbacks": r["backend_fallbacks"], "safety_net_solves": r["safety_net_solves"],
                         "solves": solves,
                         # (the work per agent and round, over all steps: why per-agent time moves with n)
                         "newton_iters_per_solve": (stats["fast_iters"] + stats["general_iters"]) / solves if stats else None,
                         "continuations_per_step": stats.get("continuations", 0) / len(r["step_s"]) if stats else None,
                         "rounds_per_step": solves / n / len(r["step_s"]) if len(r["step_s"]) else None,
                         "us_per_agent_round": float(np.median(st)) * 1e6 / (solves / len(r["step_s"]))
                         if solves else None,
                         "sensitivity_share": stats["sensitivity_steps"] / solves if stats else None,
                         # (the duals a step ends with, which the next step's solves see: knots x cone sides)
                         "cameras": sum(len(v["cameras"]) for v in data["vehicles"]),
                         "active_camera_constraints_per_step": float(np.mean(active)) if active else 0.0,
                         "active_camera_constraints_max": max(active, default=0)})
            if log:
                log(f"scaling {backend} {topo} n={n}: step p50 {rows[-1]['step_ms_p50']:.3f} ms")
        first = rows[0]["step_ms_p50"]  # (not ``base``: the scenario the next topology's loops are built from)
        for row in rows:
            row["ratio_to_n2"] = row["step_ms_p50"] / first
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
    """The DMPC benchmark's scaling table: numbers of vehicles, control steps per loop, backends, and the
    scenario (name or path) whose controller and plant the vehicles take."""

    ns: tuple[int, ...] = (2, 4, 8, 16)
    steps: int = 6
    backends: tuple[str, ...] = SCALING_BACKENDS
    base: str = "docking"


def bench_dmpc(scenarios=("paper_table1", "docking"), duration_s: float = 20.0, backends=(REFERENCE, EXACT, RTI, FAST),
               scaling: ScalingSpec | None = ScalingSpec(), peers: PeerComparison | None = PeerComparison(),
               floor: bool = True, interleaving: Interleaving = Interleaving(), breakdown_window_s: float | None = 3.0,
               log: Callable[[str], None] | None = None) -> dict:
    """The DMPC benchmark: per scenario and backend, step times, speedup and agreement; the peers; scaling; the floor.

    Returns ``{"scenarios": {name: {"backends": {backend: {...}}, "peer_window": {...}, "breakdown": {...}}},
    "scaling": {backend: {...}}, "floor": {...}, "summary": {...}}``; ``summary`` holds, per scenario, the fast
    backend's (the last of ``backends``) ``speedup`` and its spread, every backend's ``step_ms_p50`` and
    ``speedup``, the fast backend's ``max_traj_diff_m`` and ``cost_rel_diff``, and with peers the best peer and the
    fast backend's speedup over it. ``peers``, ``scaling`` None: none; ``floor`` False: no floor
    (:func:`cosim.bench.floor.measure_floor`); ``breakdown_window_s`` None: no breakdown (:func:`breakdown_run`).
    """
    from cosim.config.scenario import load_scenario
    from cosim.plant.shipped import locate_fmus

    t0 = time.perf_counter()
    backends = tuple(backends)
    result: dict = {"backends": list(backends), "duration_s": duration_s, "scenarios": {}}
    fmus = locate_fmus(load_scenario(scenarios[0]).plant.fmi_version) if scenarios else None
    with _reference_processes(scenarios, duration_s, backends, peers, interleaving) as references:
        raws = {name: measure_scenario(name, duration_s, backends, fmus, log, peers, interleaving)
                for name in scenarios}
        breakdowns = ({name: breakdown_run(name, min(duration_s, breakdown_window_s), fmus, backends[-1],
                                           profile_s=min(1.0, breakdown_window_s))
                       for name in scenarios} if breakdown_window_s else {})
        if scaling is not None:
            # (the line graph only, the case; the ring is in ``cosim bench scaling``)
            result["scaling"] = {b: bench_scaling(scaling.ns, ("line",), steps=scaling.steps, backend=b, log=log,
                                               base=scaling.base)
                                 for b in scaling.backends}
        for name, raw in raws.items():
            reference = references.get(name)
            if reference is None and raw["reference_window_s"] < duration_s:  # (no separate process)
                reference = lambda name=name: reference_run(name, duration_s)  # noqa: E731
            if log and reference is not None:
                log(f"{name}: waiting for the reference's whole closed loop ({duration_s:g} s)")
            result["scenarios"][name] = score_scenario(raw, reference() if reference is not None else None)
            if name in breakdowns:
                result["scenarios"][name]["breakdown"] = breakdowns[name]
    fast = backends[-1]
    result["summary"] = {name: _summary(s, backends) for name, s in result["scenarios"].items()}
    if floor:
        from cosim.bench.floor import measure_floor

        result["floor"] = measure_floor(_fast_round_us(result, fast))
    # flat copies of the headline keys (first scenario), for quick greps of the JSON
    if result["summary"]:
        first = next(iter(result["summary"].values()))
        result.update({k: first[k] for k in ("speedup", "step_ms_p50", "max_traj_diff_m", "cost_rel_diff")})
    result["wall_s"] = time.perf_counter() - t0
    return result


def _summary(s: dict, backends: tuple[str, ...]) -> dict:
    """A scenario's headline figures (the fast backend is the last of ``backends``)."""
    fast = backends[-1]
    spread = s["backends"][fast]["speedup_spread"]
    return {
        "speedup": s["backends"][fast]["speedup"],
        "speedup_spread": spread,
        "speedup_verdict": verdict(Spread(**spread) if spread else None, SPEEDUP_GOAL),
        "step_ms_p50": {b: s["backends"][b]["step_ms_p50"] for b in backends},
        "speedup_by_backend": {b: s["backends"][b]["speedup"] for b in backends},
        "step_ms_p99": {b: s["backends"][b]["step_ms_p99"] for b in backends},
        "max_traj_diff_m": s["backends"][fast]["max_traj_diff_m"],
        "cost_rel_diff": s["backends"][fast]["cost_rel_diff"],
        "realtime_factor": {b: s["backends"][b]["realtime_factor"] for b in backends},
        **({"best_peer": s["peer_window"]["best_peer"],
            "fast_speedup_over_best_peer": s["peer_window"]["fast_speedup_over_best"],
            "fast_speedup_over_best_peer_spread": s["peer_window"]["fast_speedup_over_best_spread"],
            "fast_speedup_over_best_peer_verdict": s["peer_window"]["verdict"]} if "peer_window" in s else {}),
    }


class _reference_processes:
    """The reference's whole closed loops, one per scenario whose reference window is shorter, in one worker process.

    Entered before the bench's own loops, so that they run at the same time;
    ``references[name]()`` waits for a scenario's. Without
    ``interleaving.reference_process`` (or with nothing to run there) the mapping is empty.
    """

    def __init__(self, scenarios, duration_s: float, backends, peers: PeerComparison | None,
                 interleaving: Interleaving) -> None:
        peers = peers or PeerComparison(())
        window = max([interleaving.reference_window_s, *(peers.window(b) for b in peers.names)])
        self._names = [n for n in scenarios if window < duration_s] if interleaving.reference_process else []
        self._duration_s, self._pool = duration_s, None

    def __enter__(self) -> dict[str, Callable[[], dict]]:
        if not self._names:
            return {}
        import multiprocessing
        from concurrent.futures import ProcessPoolExecutor

        self._pool = ProcessPoolExecutor(1, mp_context=multiprocessing.get_context("spawn"))
        futures = {name: self._pool.submit(reference_run, name, self._duration_s) for name in self._names}
        return {name: future.result for name, future in futures.items()}

    def __exit__(self, *exc) -> None:
        if self._pool is not None:
            self._pool.shutdown(wait=exc[0] is None, cancel_futures=exc[0] is not None)


def breakdown_run(name: str, window_s: float, fmus: dict, backend: str = FAST, profile_s: float = 1.0) -> dict:
    """Where the fast backend's time per agent and round goes: a separate closed loop over ``window_s``.

    Every call of the generated functions is timed
    (:meth:`~controllers.backends.newton_kkt.NewtonKktSolver.time_generated_calls`): the Newton step
    (linearisation and Riccati factorization in one generated call), the Newton step that also keeps its factors,
    the sensitivity step (back-substitution on those factors: the QP of the rounds after the first), the
    line search's residual. The solver's Python (warm start, masks, bookkeeping: its wall time less the generated
    calls) and everything outside the solver (the agent's dual round, messages, link) are the rest. Per agent and
    round [us]; the loop is not one of the timed ones (two clock reads per generated call on top). The same loop
    then runs ``profile_s`` more under :mod:`cProfile`: numpy's allocations and copies per round (exact counts) and
    the Python functions with the most own time (shares, inflated by the profiler).
    """
    from cosim.config.scenario import load_scenario

    cfg = load_scenario(name, [f"controller.backend={backend}"], duration_s=window_s + profile_s)
    loop = SteppedLoop(cfg, fmus, backend)
    timers: dict[str, list] = {}
    try:
        for agent in loop.loop.controller.agents.values():
            hook = getattr(agent.solver, "time_generated_calls", None)
            for key, timer in (hook() if hook else {}).items():
                timers.setdefault(key, []).append(timer)
        timed_steps = int(round(window_s / cfg.controller.dt))
        loop.advance(timed_steps)
        rounds = max(1, sum(a.counters.solves for a in loop.loop.controller.agents.values()))
        step_s = np.asarray(loop.loop.recorder.step_times_s)
        solve_s = np.asarray(loop.loop.recorder.solve_times_s)
        generated = {key: {"us_per_round": sum(t.seconds for t in ts) * 1e6 / rounds,
                           "calls_per_round": sum(t.calls for t in ts) / rounds,
                           "us_per_call": (sum(t.seconds for t in ts) * 1e6 / max(1, sum(t.calls for t in ts)))}
                     for key, ts in timers.items()}
        profile = _profile(loop, loop.total - timed_steps) if profile_s > 0 else None
    finally:
        loop.close()
    step_us, solve_us = float(step_s.sum()) * 1e6 / rounds, float(solve_s.sum()) * 1e6 / rounds
    generated_us = sum(g["us_per_round"] for g in generated.values())
    return {"window_s": window_s, "rounds": rounds, "total_us": step_us, "solver_us": solve_us,
            "generated": generated, "generated_us": generated_us, "solver_python_us": solve_us - generated_us,
            "outside_solver_us": step_us - solve_us, "profile": profile}


#: numpy's functions and methods that allocate an array or copy one (counted per round by :func:`_profile`)
_ALLOCATING = ("copy", "zeros", "empty", "ones", "concatenate", "array", "asarray", "full", "stack", "hstack",
               "vstack", "take", "clip", "where", "maximum", "minimum")


def _profile(loop: SteppedLoop, steps: int, top: int = 6) -> dict:
    """``steps`` more steps of ``loop`` under cProfile: allocating numpy calls per round, the top own-time functions."""
    import cProfile
    import pstats

    agents = loop.loop.controller.agents.values()
    solves0 = sum(a.counters.solves for a in agents)
    profiler = cProfile.Profile()
    profiler.enable()
    loop.advance(steps)
    profiler.disable()
    rounds = max(1, sum(a.counters.solves for a in agents) - solves0)
    stats = pstats.Stats(profiler).stats  # {(file, line, name): (primitive calls, calls, tottime, cumtime, callers)}
    alloc = {}
    for (file, _, func), (_, calls, _, _, _) in stats.items():
        name = func.strip("<>").removeprefix("method '").removeprefix("built-in method ").split("'")[0]
        name = name.removeprefix("numpy.").split(".")[-1]
        if file == "~" and "numpy" in func and name in _ALLOCATING:
            alloc[name] = alloc.get(name, 0) + calls / rounds
    total = sum(v[2] for v in stats.values()) or 1.0
    own = sorted(stats.items(), key=lambda kv: -kv[1][2])[:top]
    return {"rounds": rounds, "allocating_calls_per_round": dict(sorted(alloc.items(), key=lambda kv: -kv[1])),
            "top_own_time": [{"function": f"{Path(file).name}:{line}({func})", "share": v[2] / total}
                             for (file, line, func), v in own]}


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
    slice_steps: int = typer.Option(Interleaving.slice_steps, "--slice-steps", min=1,
                                    help="Control steps per interleaved slice (one ratio per slice)."),
    reference_window: float = typer.Option(Interleaving.reference_window_s, "--reference-window", callback=positive,
                                           help="Simulated seconds over which ipopt is timed, interleaved (its whole "
                                                "closed loop runs in a separate process for the agreement figures)."),
) -> None:
    """DMPC speed: the fast backend vs IPOPT and its peers on paper_table1 and docking, scaling in n, the floor."""
    console = SafeConsole(width=max(Console().width, 150))
    _check_backends(scaling_backend, "--scaling-backend")
    _check_backends(peer, "--peer")
    if peer_window > duration:
        raise typer.BadParameter(f"{peer_window:g} s is longer than --duration {duration:g} s (the reference's "
                                 "closed loop must cover the peers' window)", param_hint="--peer-window")
    peers = None if no_peers else PeerComparison(tuple(peer), peer_window)
    kwargs = dict(duration_s=duration, scaling=ScalingSpec(backends=tuple(scaling_backend)), peers=peers,
                  interleaving=Interleaving(slice_steps, min(reference_window, duration)))
    if quick:
        kwargs.update(duration_s=min(duration, 3.0), interleaving=Interleaving(slice_steps, min(reference_window, 1.0)),
                      scaling=ScalingSpec((2, 4, 8), 4, tuple(scaling_backend)),
                      peers=None if no_peers else PeerComparison(tuple(peer), min(peer_window, 1.0)))
    res = bench_dmpc(log=lambda s: console.print(f"[dim]{s}[/dim]", highlight=False), **kwargs)
    console.print(_backend_table(res))
    for name, s in res["scenarios"].items():
        ref = s["backends"][REFERENCE]["step_ms_p50"]
        solves = s["backends"][REFERENCE]["solves_per_step"]
        summary = res["summary"][name]
        console.print(f"{name}: fast over ipopt per control step, one ratio per interleaved slice of "
                      f"{s['slice_steps']} steps over ipopt's first {s['reference_window_s']:g} s: "
                      f"{describe(_spread(summary['speedup_spread']), SPEEDUP_GOAL)}"
                      + (f" (100x the reference: {ref / 100:.3g} ms a step, {ref / 100 / solves * 1e3:.3g} us per agent "
                         "and round)" if ref and solves else ""), highlight=False)
        if "reference_repeat_diff_m" in s:
            console.print(f"{name}: agreement against ipopt's whole {s['duration_s']:g} s closed loop, run in a separate "
                          f"process (its first steps there and here differ by {s['reference_repeat_diff_m']:.2g} m)",
                          highlight=False)
    if any("peer_window" in s for s in res["scenarios"].values()):
        console.print(_peer_table(res))
        for name, s in res["scenarios"].items():
            if "peer_window" in s:
                w = s["peer_window"]
                console.print(f"{name}: fast over the best peer ({w['best_peer']}): "
                              f"{describe(_spread(w['fast_speedup_over_best_spread']), PEER_GOAL)}", highlight=False)
    floor_us = res["floor"]["floor_us"] if "floor" in res else None
    if "floor" in res:
        for line in _floor_lines(res["floor"]):
            console.print(line, highlight=False)
    for name, s in res["scenarios"].items():
        if "breakdown" in s:
            for line in _breakdown_lines(name, s["breakdown"], floor_us):
                console.print(line, highlight=False)
    if "scaling" in res:
        console.print(_scaling_table(res["scaling"]))
    console.print(f"bench wall time {res['wall_s']:.1f} s")
    _write_json(json, res, console)


def _spread(d: dict | None) -> Spread | None:
    return Spread(**d) if d else None


def _spread_text(d: dict | None) -> str:
    return "-" if not d else Spread(**d).text(".3g")


def _backend_table(res: dict) -> Table:
    """One row per scenario and backend: steps over the whole loop, the speed-up over ipopt's window in slices."""
    table = Table(title=f"DMPC per control step (2 agents x L rounds), {res['duration_s']:g} s simulated, FMU plant; "
                        "fast = newton_sens (sensitivity steps between Newton solves), newton_kkt = every round to tol, "
                        "newton_rti = one Newton step per round; speedup = ipopt's step over the backend's, one ratio "
                        "per interleaved slice: median (min-max, n)")
    for col in ("scenario", "backend", "step p50 [ms]", "step p99 [ms]", "speedup vs ipopt", "realtime x",
                "max traj diff [m]", "cost rel diff", "solves/step", "solve p50 [us]", "other/solve [us]",
                "ipopt fallbacks"):
        table.add_column(col, justify="right" if col not in ("scenario", "backend") else "left")
    for name, s in res["scenarios"].items():
        for b, r in s["backends"].items():
            solve_us = None if r["solve_ms_p50"] is None else r["solve_ms_p50"] * 1e3
            table.add_row(name, b, _fmt(r["step_ms_p50"]), _fmt(r["step_ms_p99"]), _spread_text(r["speedup_spread"]),
                          _fmt(r["realtime_factor"], ".3g"), _fmt(r["max_traj_diff_m"], ".2e"),
                          _fmt(r["cost_rel_diff"], ".2e"), _fmt(r["solves_per_step"], ".3g"), _fmt(solve_us, ".4g"),
                          _fmt(r["overhead_us_per_solve"], ".3g"), _fmt(r["backend_ipopt_fallbacks"]))
    return table


def _peer_table(res: dict) -> Table:
    """One row per scenario and peer, over the peer's window, interleaved with ipopt and fast over the same steps."""
    table = Table(title="The fast backend against its peers: each peer's closed loop over its window (first steps of "
                        "the scenario), interleaved in slices with ipopt's and fast's; ratios: median (min-max, n) "
                        "over the slices; same closed loop = within 1 cm and 0.5 % of ipopt's cost")
    for col in ("scenario", "peer", "window [s]", "step p50 [ms]", "step p99 [ms]", "fast p50 [ms]", "speedup vs ipopt",
                "fast speedup vs it", "max traj diff [m]", "cost rel diff", "ipopt fallbacks", "same closed loop"):
        table.add_column(col, justify="right" if col not in ("scenario", "peer") else "left")
    for name, s in res["scenarios"].items():
        if "peer_window" not in s:
            continue
        for b, r in s["peer_window"]["rows"].items():
            same = "yes" if r["within_tolerance"] else f"NO{': ' + r['error'] if r['error'] else ''}"
            table.add_row(name, b, _fmt(r["window_s"], "g"), _fmt(r["step_ms_p50"]), _fmt(r["step_ms_p99"]),
                          _fmt(r["fast_step_ms_p50"]), _spread_text(r["speedup_spread"]),
                          _spread_text(r["fast_speedup_spread"]), _fmt(r["max_traj_diff_m"], ".2e"),
                          _fmt(r["cost_rel_diff"], ".2e"), _fmt(r["backend_ipopt_fallbacks"]), same)
        w = s["peer_window"]
        table.add_row(name, f"best: {w['best_peer']}", "", "", "", "", "", _spread_text(w["fast_speedup_over_best_spread"]))
    return table


def _breakdown_lines(name: str, b: dict, floor_us: float | None) -> list[str]:
    """Where the fast backend's time per agent and round goes (:func:`breakdown_run`), against the floor."""
    labels = {"newton": "Newton step (linearisation + Riccati)", "newton_with_factors": "Newton step keeping factors",
              "sensitivity": "sensitivity step (QP on kept factors)", "residual": "line-search residual"}
    parts = [f"{labels.get(k, k)} {g['us_per_round']:.3g} ({g['calls_per_round']:.2f} calls x {g['us_per_call']:.3g})"
             for k, g in b["generated"].items() if g["calls_per_round"]]
    head = (f"{name}: fast per agent and round, breakdown over a separate {b['window_s']:g} s loop "
            f"({b['rounds']} rounds), us: total {b['total_us']:.3g}")
    if floor_us:
        head += f" ({b['total_us'] / floor_us:.3g}x the floor of {floor_us:.3g})"
    lines = [head,
            f"  generated code {b['generated_us']:.3g}: " + ("; ".join(parts) or "none"),
            f"  the solver's Python between its generated calls (warm start, masks, copies, bookkeeping) "
            f"{b['solver_python_us']:.3g}",
            f"  outside the solver (the agent's dual round and Python, messages, link) {b['outside_solver_us']:.3g}"]
    if b.get("profile"):
        prof = b["profile"]
        lines.append("  numpy allocations and copies per round: " + ", ".join(
            f"{k} {v:.2f}" for k, v in prof["allocating_calls_per_round"].items() if v >= 0.01))
        lines.append("  most own time under cProfile: " + ", ".join(
            f"{t['function']} {t['share']:.0%}" for t in prof["top_own_time"]))
    return lines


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
                "to ipopt", "to fatrop", "Newton its/solve", "sensitivity steps", "dual rounds/step",
                "continuations/step", "active LOS/step (max)", "per agent and round [us]"):
        st.add_column(col, justify="right")
    for backend, by_topo in scaling.items():
        for topo, s in by_topo.items():
            for row in s["rows"]:
                st.add_row(backend, topo, str(row["n"]), _fmt(row["step_ms_p50"]), _fmt(row["step_ms_per_agent"]),
                           _fmt(row["ratio_to_n2"], ".3g"), _fmt(row["solves"]), _fmt(row["backend_ipopt_fallbacks"]),
                           _fmt(row["safety_net_solves"]),
                           _fmt(row["newton_iters_per_solve"], ".3g"),
                           "-" if row["sensitivity_share"] is None else f"{row['sensitivity_share']:.0%}",
                           _fmt(row.get("rounds_per_step"), ".3g"), _fmt(row.get("continuations_per_step"), ".3g"),
                           _active_text(row), _fmt(row.get("us_per_agent_round"), ".3g"))
            st.add_row(backend, topo, "slope", _fmt(s["loglog_slope"], ".3g"), "", "(log-log fit)")
            st.add_row(backend, topo, "slope n>=4", _fmt(s["loglog_slope_from_n4"], ".3g"), "", "(log-log fit)")
    return st


def _active_text(row: dict) -> str:
    """Active LOS constraints (positive multipliers) at the end of a step, over all cameras: mean (max) over the steps."""
    if "active_camera_constraints_per_step" not in row:
        return "-"
    return f"{row['active_camera_constraints_per_step']:.3g} ({row['active_camera_constraints_max']})"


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
    console = SafeConsole(width=max(Console().width, 150))
    t0 = time.perf_counter()
    res = {"steps": steps, "scaling": {b: bench_scaling(tuple(n), steps=steps, cameras=cameras, backend=b,
                                                        log=lambda s: console.print(f"[dim]{s}[/dim]")) for b in backend}}
    res["wall_s"] = time.perf_counter() - t0
    console.print(_scaling_table(res["scaling"]))
    console.print(f"bench wall time {res['wall_s']:.1f} s")
    _write_json(json, res, console)


def bench_breakdown_command(
    scenario: str = typer.Option("docking", "--scenario", help="Scenario whose closed loop is broken down."),
    window: float = typer.Option(3.0, "--window", callback=positive, help="Simulated seconds of the timed loop."),
    profile: float = typer.Option(0.0, "--profile", callback=non_negative,
                                  help="Simulated seconds more under cProfile (allocations per round; 0: none)."),
    json: Optional[Path] = typer.Option(None, "--json", help="Write the breakdown as JSON to this file."),
) -> None:
    """Only the breakdown of the fast backend's time per agent and round (the one ``cosim bench`` prints).

    The generated calls (timed one by one), the solver's Python between them
    and everything outside the solver, over a separate closed loop of
    ``--window`` simulated seconds; no ratio, so compare runs taken side by side.
    """
    from cosim.config.scenario import load_scenario
    from cosim.plant.shipped import locate_fmus

    console = SafeConsole(width=max(Console().width, 150))
    fmus = locate_fmus(load_scenario(scenario).plant.fmi_version)
    res = breakdown_run(scenario, window, fmus, FAST, profile_s=profile)
    for line in _breakdown_lines(scenario, res, None):
        console.print(line)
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
