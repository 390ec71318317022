"""The one run session: a scenario's control loop built, run, and every record written.

:func:`scenario_loop` builds the loop of a config (problem, controller,
transport) around a plant and a pacer; :func:`loop_metrics` scores what it
recorded; :func:`write_run_records` is the one writer of ``metrics.json``,
``timeseries.parquet`` and ``events.parquet``, for ``cosim run``, a campaign
case (:func:`run_scenario`, virtual clock) and ``cosim hil`` (wall clock,
:mod:`cosim.hil.runtime`). They differ only in the pacer, the plant and the
extra fields they hand the writer. A failure mid-run (an FMU error) stops the
run, and what was recorded up to then is still written, with the error in
``metrics.json``.
"""

from __future__ import annotations

import time
from collections.abc import Callable, Iterable
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import pyarrow as pa

from cosim.config.scenario import ScenarioConfig
from cosim.config.spec import RunSpec, resolve_run
from cosim.loop.budget import SOLVER_BUDGET, SolverBudget
from cosim.loop.control_loop import ControlLoop, LoopOutcome, Pacer, Watchdog
from cosim.loop.shutdown import Shutdown
from cosim.loop.telemetry import telemetry_observer
from cosim.negotiation.controller import Controller
from cosim.negotiation.transports import Transport, make_transport
from cosim.plant.open import open_plant
from cosim.results.files import write_json_atomic
from cosim.results.metrics import Verdict, compute_metrics, failure_cause
from cosim.results.tables import columns_to_table, write_parquet_atomic


def scenario_loop(cfg: ScenarioConfig | RunSpec, plant, transport: Transport | None = None, pacer: Pacer | None = None,
                  watchdog: Watchdog | None = None, observers: Iterable[Callable] = (),
                  shutdown: Shutdown | None = None) -> ControlLoop:
    """The control loop of a scenario around ``plant`` (the controller and transport the config asks for).

    ``cfg``: the validated scenario, or its :class:`~cosim.config.spec.RunSpec` when the caller
    resolved it already (so the docking problem is built once per run).
    """
    spec = cfg if isinstance(cfg, RunSpec) else resolve_run(cfg)
    cfg = spec.cfg
    transport = transport or make_transport(spec.network, spec.neighbours(), cfg.seed)
    controller = Controller(spec.controller, spec.negotiation, spec.problem, transport)
    interrupted = (lambda: shutdown.requested) if shutdown is not None and shutdown.mode == "raise" else (lambda: False)
    return ControlLoop(controller, plant, spec.controller.period_ns, pacer, watchdog, observers, interrupted)


def loop_metrics(cfg: ScenarioConfig, loop: ControlLoop, arrays: dict[str, np.ndarray] | None = None) -> dict:
    """The docking metrics of what ``loop`` recorded (with ``cfg``'s criterion) and the controller's counters.

    ``arrays``: the record's ``loop.recorder.arrays()`` when the caller has them already (made here otherwise).
    """
    rec = loop.recorder
    out: dict = {}
    if rec.rows:
        m, limits = cfg.metrics, cfg.limits
        verdict = Verdict(m.dock_radius_m, m.dock_speed_mps, m.dock_hold_s, limits.max_bearing_violation_deg,
                          limits.distance_tolerance_m)
        ts = rec.arrays() if arrays is None else arrays
        out.update(compute_metrics(ts, loop.controller.problem, verdict, rec.solve_times_s, rec.step_times_s))
    out.update(loop.controller.counters())
    out.update(loop.controller.negotiation_metrics(max(rec.rows, 1) * cfg.controller.dt))
    return out


def run_scenario(cfg: ScenarioConfig, out_dir: Path, fmu_paths: dict, progress=None, figures: bool = True,
                 shutdown: Shutdown | None = None, tags: RunTags | None = None,
                 budget: SolverBudget | None = None) -> dict:
    """Run one scenario on the virtual clock and write its outputs into ``out_dir``.

    A first signal (``shutdown``, see :mod:`cosim.loop.shutdown`; without one,
    Ctrl-C) ends the loop; what it recorded is written all the same, with
    status ``interrupted``, and no later signal interrupts the writing.
    ``tags``: a campaign's fields and constant columns, written with the records.
    ``budget``: stop once a vehicle handed more solves to its solver's safety net
    (:mod:`cosim.loop.budget`; status ``solver_budget``, ``stopped_at_s``).
    Returns the metrics dict (also written to ``out_dir/metrics.json``).
    """
    session_start = time.perf_counter()
    shutdown = shutdown or Shutdown()  # (not entered: no handlers of its own, only the protected writes)
    out_dir = Path(out_dir)
    spec = resolve_run(cfg)
    observers = []
    if cfg.telemetry is not None:
        out_dir.mkdir(parents=True, exist_ok=True)  # the .tlog is written as the run goes
        observers.append(telemetry_observer(spec, out_dir / "telemetry.tlog"))
    try:
        with open_plant(cfg, fmu_paths) as plant:
            loop = scenario_loop(spec, plant, observers=observers, shutdown=shutdown)
            if budget is not None:
                budget.watch(loop, cfg.control_steps())
            wall_start = time.perf_counter()
            outcome = loop.run(cfg.control_steps(), progress)
            with shutdown.protected():
                wall = time.perf_counter() - wall_start
                plant_metrics = plant.metrics()  # thruster path: frames_sent, decoded commands, ...
    finally:
        with shutdown.protected():
            for observer in observers:
                observer.close()
    extra = plant_metrics | {"wall_time_s": wall}
    if observers:
        extra["telemetry_failures"] = observers[0].failures
    with shutdown.protected():
        status, error = run_status(outcome), outcome.error
        if outcome.interrupted and tags is not None and tags.timeout_s is not None and shutdown.first_signal == "SIGALRM":
            status, error = "timeout", timeout_message(tags.timeout_s, error)
        if budget is not None:
            extra["solver_budget"] = budget.record(loop, cfg.control_steps())
            if outcome.stop_reason is not None and budget.over(loop, cfg.control_steps()):
                status, error = SOLVER_BUDGET, outcome.stop_reason
                extra |= {"stop_reason": outcome.stop_reason, "stopped_at_s": loop.recorder.columns["time_s"][-1]}
        metrics, events = write_run_records(RunRecords(cfg, out_dir, loop, status, error), extra, tags, session_start)
    loop.controller.release()  # (its agents, pristine again, serve this process's next run of the problem)
    shutdown.data_safe()
    if figures and loop.recorder.rows:
        # matplotlib is imported here: a run without figures (a campaign case, a trial, a HIL run) never pays it
        from cosim.loop.figure_marks import run_marks
        from cosim.results.figures import run_figures

        node_names = {i: n for n, i in cfg.vehicle_ids().items()}
        run_figures(loop.recorder.arrays(), loop.controller.problem, out_dir / "figures", cfg.metrics.dock_radius_m,
                    events, node_names, run_marks(cfg, metrics))
    return metrics


def timeout_message(timeout_s: float, error: str | None) -> str:
    """The error text of a run its timeout stopped (where it was, when the loop knew)."""
    where = f" ({error})" if error else ""
    return f"run timeout: stopped after {timeout_s:g} s{where}"


def run_status(outcome: LoopOutcome) -> str:
    """``ok``, ``interrupted`` (a signal or Ctrl-C) or ``failed`` (an error stopped the loop)."""
    return "interrupted" if outcome.interrupted else ("failed" if outcome.error else "ok")


@dataclass(frozen=True)
class RunTags:
    """What a campaign (or a tuning) adds to a run's records.

    ``metrics``: fields added to ``metrics.json`` (e.g. ``{"campaign": {"case": 3, "values": ...}}``);
    ``columns``: constant columns added to every row of ``timeseries.parquet`` (the case's identity
    and swept values, so one query over every run's table can group by them). A column whose name
    is already recorded is prefixed ``param.``. ``timeout_s``: the case's run timeout; a run its
    timer (SIGALRM through the run's :class:`~cosim.loop.shutdown.Shutdown`) stopped is ``timeout``.
    """

    metrics: dict = field(default_factory=dict)
    columns: dict = field(default_factory=dict)
    timeout_s: float | None = None


@dataclass(frozen=True)
class RunRecords:
    """The records one run session writes: whose (``cfg``), where, what the loop recorded and how it ended.

    ``loop`` is ``None`` when the run never started (a HIL start that failed): then only ``metrics.json``.
    """

    cfg: ScenarioConfig
    out_dir: Path
    loop: ControlLoop | None
    status: str
    error: str | None


def write_run_records(records: RunRecords, extra: dict, tags: RunTags | None = None,
                      session_start: float | None = None) -> tuple[dict, object]:
    """Write ``metrics.json``, ``timeseries.parquet`` and (with a modem network) ``events.parquet``.

    The one writer of a run's records, for ``cosim run``, a campaign case and
    ``cosim hil`` alike: the same common fields (run id, status, error, the
    docking and communication metrics, the resolved config), then ``extra``
    (the caller's own fields: the plant's counters, HIL's stop reason and
    timing; they win over a common field of the same name), then the tags.
    Returns the metrics and the events table (``None`` without a network).
    """
    cfg, loop, out_dir = records.cfg, records.loop, records.out_dir
    run_id = cfg.run_id()
    metrics: dict = {"run_id": run_id, "scenario": cfg.name, "status": records.status, "error": records.error}
    events = None
    rows = loop.recorder.rows if loop is not None else 0
    # (the record's columns as arrays, made once: for the metrics and for the table)
    arrays = loop.recorder.arrays() if rows else None
    if loop is not None:
        metrics.update(loop_metrics(cfg, loop, arrays))
        transport = loop.controller.transport
        metrics.update(transport.communication_metrics(max(rows, 1) * cfg.controller.dt))
        metrics["failure_cause"] = failure_cause(metrics)
        events = transport.events_table()
    metrics.update(extra)
    if tags is not None:
        metrics.update(tags.metrics)
    if session_start is not None:
        metrics["run_wall_s"] = time.perf_counter() - session_start
    metrics["config"] = cfg.model_dump(mode="json")
    if rows:
        table = columns_to_table(arrays)
        write_parquet_atomic(out_dir / "timeseries.parquet", _with_constants(table, tags), run_id)
    if events is not None:
        write_parquet_atomic(out_dir / "events.parquet", events, run_id)
    write_json_atomic(out_dir / "metrics.json", metrics)
    return metrics, events


def _with_constants(table, tags: RunTags | None):
    """``table`` with the tags' constant columns appended (``param.`` before a name already recorded)."""
    if tags is None:
        return table
    for name, value in tags.columns.items():
        column = name if name not in table.column_names else f"param.{name}"
        table = table.append_column(column, pa.array([value] * table.num_rows))
    return table
