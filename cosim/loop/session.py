"""``cosim run``'s job as a library call: one scenario's control loop on the virtual clock, its files written.

:func:`scenario_loop` builds the loop of a config (problem, controller,
transport); :func:`loop_metrics` scores what it recorded; :func:`run_scenario`
does both around the plant the config asks for and writes
``timeseries.parquet``, ``events.parquet``, ``metrics.json`` and the figures.
A failure mid-run (an FMU error) stops the run, and what was recorded up to
then is still written, with the error in ``metrics.json``.
"""

from __future__ import annotations

import time
from collections.abc import Callable, Iterable
from pathlib import Path

from cosim.clock import to_ns
from cosim.config.problem import build_problem
from cosim.config.scenario import ScenarioConfig
from cosim.loop.control_loop import ControlLoop, LoopOutcome, Pacer, Watchdog
from cosim.loop.shutdown import Shutdown
from cosim.loop.telemetry import TelemetryObserver
from cosim.negotiation.controller import Controller
from cosim.negotiation.transports import Transport
from cosim.plant.local import open_local_plant
from cosim.results.figures import run_figures
from cosim.results.files import write_json_atomic
from cosim.results.metrics import compute_metrics
from cosim.results.tables import columns_to_table, write_parquet_atomic


def scenario_loop(cfg: ScenarioConfig, plant, transport: Transport | None = None, pacer: Pacer | None = None,
                  watchdog: Watchdog | None = None, observers: Iterable[Callable] = (),
                  shutdown: Shutdown | None = None) -> ControlLoop:
    """The control loop of a scenario around ``plant`` (the controller and transport the config asks for)."""
    controller = Controller(cfg, build_problem(cfg), transport)
    interrupted = (lambda: shutdown.requested) if shutdown is not None and shutdown.mode == "raise" else (lambda: False)
    return ControlLoop(controller, plant, to_ns(cfg.controller.dt), pacer, watchdog, observers, interrupted)


def loop_metrics(cfg: ScenarioConfig, loop: ControlLoop) -> dict:
    """The docking metrics of what ``loop`` recorded (with ``cfg``'s criterion) and the controller's counters."""
    rec = loop.recorder
    out: dict = {}
    if rec.rows:
        m = cfg.metrics
        out.update(compute_metrics(rec.arrays(), loop.controller.problem, m.dock_radius_m, m.dock_speed_mps,
                                   m.dock_hold_s, rec.solve_times_s, rec.step_times_s,
                                   cfg.limits.max_bearing_violation_deg, cfg.limits.distance_tolerance_m))
    out.update(loop.controller.counters())
    out.update(loop.controller.negotiation_metrics(max(rec.rows, 1) * cfg.controller.dt))
    return out


def run_scenario(cfg: ScenarioConfig, out_dir: Path, fmu_paths: dict, progress=None, figures: bool = True,
                 shutdown: Shutdown | None = None) -> dict:
    """Run one scenario and write its outputs into ``out_dir``.

    A first signal (``shutdown``, see :mod:`cosim.loop.shutdown`; without one,
    Ctrl-C) ends the loop; what it recorded is written all the same, with
    status ``interrupted``, and no later signal interrupts the writing.
    Returns the metrics dict (also written to ``out_dir/metrics.json``).
    """
    shutdown = shutdown or Shutdown()  # (not entered: no handlers of its own, only the protected writes)
    out_dir = Path(out_dir)
    observers = []
    if cfg.telemetry is not None:
        out_dir.mkdir(parents=True, exist_ok=True)  # the .tlog is written as the run goes
        observers.append(TelemetryObserver(cfg, out_dir / "telemetry.tlog"))
    try:
        with open_local_plant(cfg, fmu_paths) as plant:
            loop = scenario_loop(cfg, plant, observers=observers, shutdown=shutdown)
            wall_start = time.perf_counter()
            outcome = loop.run(cfg.control_steps(), progress)
            with shutdown.protected():
                wall = time.perf_counter() - wall_start
                plant_metrics = plant.metrics()  # thruster path: frames_sent, decoded commands, ...
    finally:
        with shutdown.protected():
            for observer in observers:
                observer.close()
    with shutdown.protected():
        metrics, events = _write_results(cfg, out_dir, loop, outcome, plant_metrics | {"wall_time_s": wall}, observers)
    shutdown.data_safe()
    if figures and loop.recorder.rows:
        node_names = {i: n for n, i in cfg.vehicle_ids().items()}
        run_figures(loop.recorder.arrays(), loop.controller.problem, out_dir / "figures", cfg.metrics.dock_radius_m,
                    events, node_names)
    return metrics


def run_status(outcome: LoopOutcome) -> str:
    """``ok``, ``interrupted`` (a signal or Ctrl-C) or ``failed`` (an error stopped the loop)."""
    return "interrupted" if outcome.interrupted else ("failed" if outcome.error else "ok")


def _write_results(cfg: ScenarioConfig, out_dir: Path, loop: ControlLoop, outcome: LoopOutcome, extra: dict,
                   observers: list) -> tuple[dict, object]:
    """metrics.json, timeseries.parquet and (with a network) events.parquet of a finished loop; the metrics and events."""
    rec, transport = loop.recorder, loop.controller.transport
    metrics: dict = {"run_id": cfg.run_id(), "scenario": cfg.name, "status": run_status(outcome), "error": outcome.error}
    metrics.update(loop_metrics(cfg, loop))
    metrics.update(extra)
    metrics.update(transport.communication_metrics(max(rec.rows, 1) * cfg.controller.dt))
    if observers:
        metrics["telemetry_failures"] = observers[0].failures
    metrics["config"] = cfg.model_dump(mode="json")
    if rec.rows:
        write_parquet_atomic(out_dir / "timeseries.parquet", columns_to_table(rec.columns), cfg.run_id())
    events = transport.events_table()
    if events is not None:
        write_parquet_atomic(out_dir / "events.parquet", events, cfg.run_id())
    write_json_atomic(out_dir / "metrics.json", metrics)
    return metrics, events
