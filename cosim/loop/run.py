"""``cosim run``'s job as a library call: one scenario, closed loop, its files written."""

from __future__ import annotations

import time
from pathlib import Path

from cosim.config.scenario import ScenarioConfig
from cosim.loop.closed_loop import ClosedLoop
from cosim.loop.telemetry import TelemetryObserver
from cosim.results.figures import run_figures
from cosim.results.files import columns_to_table, write_json_atomic, write_parquet_atomic
from cosim.sim.plant import make_plant


def run_scenario(cfg: ScenarioConfig, out_dir: Path, fmu_paths: dict, progress=None, figures: bool = True) -> dict:
    """Run one scenario and write its outputs into ``out_dir``.

    Returns the metrics dict (also written to ``out_dir/metrics.json``).
    """
    out_dir = Path(out_dir)
    telemetry = None
    if cfg.telemetry is not None:
        out_dir.mkdir(parents=True, exist_ok=True)  # the .tlog is written as the run goes
        telemetry = TelemetryObserver(cfg.telemetry, [v.name for v in cfg.vehicles], out_dir / "telemetry.tlog")
    try:
        with make_plant(cfg, fmu_paths) as plant:
            loop = ClosedLoop(cfg, plant)
            if telemetry is not None:
                loop.observers.append(telemetry)
            wall_start = time.perf_counter()
            record = loop.run(progress)
            wall = time.perf_counter() - wall_start
    finally:
        if telemetry is not None:
            telemetry.close()
    ts = record.arrays()
    metrics: dict = {"run_id": cfg.run_id(), "scenario": cfg.name, "status": "failed" if record.error else "ok", "error": record.error}
    if record.rows:
        metrics.update(loop.metrics(ts, record.solve_times_s, record.step_times_s))
    metrics.update(loop.counters())
    if hasattr(plant, "metrics"):
        metrics.update(plant.metrics())  # thruster path: frames_sent, decoded commands, ...
    metrics.update(loop.transport.communication_metrics(max(record.rows, 1) * cfg.controller.dt))
    metrics["wall_time_s"] = wall
    if telemetry is not None:
        metrics["telemetry_failures"] = telemetry.failures
    metrics["config"] = cfg.model_dump(mode="json")
    if record.rows:
        write_parquet_atomic(out_dir / "timeseries.parquet", columns_to_table(record.columns))
    events = loop.transport.events_table()
    if events is not None:
        write_parquet_atomic(out_dir / "events.parquet", events)
    write_json_atomic(out_dir / "metrics.json", metrics)
    if figures and record.rows:
        run_figures(ts, loop.problem, out_dir / "figures", cfg.metrics.dock_radius_m, events)
    return metrics
