"""A run's solver budget: solves the fast backend hands to its safety net, counted per vehicle, stop past the budget.

The fast backend (``newton_sens``: Newton on the KKT system, then a
continuation) finishes a solve in tens of microseconds; a solve it cannot
finish goes to its safety net (FATROP, then IPOPT), which takes a whole
control period or more. A vehicle whose controller needs the safety net
often is not real-time deployable: on the vehicle each such solve is a
missed control deadline (the HIL watchdog, ``runtime.max_consecutive_misses``,
stops a run on them). The budget is a share of the run's control steps; a
run whose vehicle hands more solves than that to the safety net stops at the
step it did, with status ``solver_budget`` and the place it stopped in its
record (``stopped_at_s``, ``stop_reason``, ``solver_budget``).

The count is one of work (solves), never of wall time, so a run stops at
the same step on any machine and under any load; a run that stays within
the budget runs to its end and is the same run as without one.
"""

from __future__ import annotations

import math
import time
from pathlib import Path

from cosim.config.scenario import ScenarioConfig
from cosim.config.spec import resolve_run
from cosim.errors import ConfigError
from cosim.loop.control_loop import ControlLoop, StepRecord, Watchdog
from cosim.loop.session import RunRecords, RunTags, run_status, scenario_loop, timeout_message, write_run_records
from cosim.loop.shutdown import Shutdown
from cosim.loop.telemetry import telemetry_observer
from cosim.plant.open import open_plant

#: A run's status when its solver budget stopped it.
SOLVER_BUDGET = "solver_budget"


def check_budget_share(share: float | None, option: str = "--safety-net-budget") -> None:
    """A share of the control steps in [0, 1] (0: no budget), or None (no budget).

    Raises
    ------
    cosim.errors.ConfigError
        ``share`` is not a number in [0, 1].
    """
    if share is None:
        return
    if isinstance(share, bool) or not isinstance(share, (int, float)) or not (math.isfinite(share) and 0 <= share <= 1):
        raise ConfigError(f"{option}: a share of the control steps in [0, 1] (e.g. 0.01; 0: no budget), got {share!r}")


def safety_net_limit(share: float, control_steps: int) -> int:
    """The most solves a vehicle may hand to the safety net in a run of ``control_steps`` steps (at least 1)."""
    return max(1, math.floor(share * control_steps))


def safety_net_counts(loop: ControlLoop) -> dict[str, int]:
    """Per vehicle, the solves its solver handed to the safety net so far (0 for a backend without one)."""
    return {name: int(getattr(agent.solver, "safety_net_solves", 0)) for name, agent in loop.controller.agents.items()}


def budget_rule(loop: ControlLoop, limit: int):
    """The watchdog rule (after a step) that stops ``loop`` once a vehicle handed more than ``limit`` solves to the safety net."""
    def over_budget(record: StepRecord) -> str | None:
        over = {name: n for name, n in safety_net_counts(loop).items() if n > limit}
        if not over:
            return None
        who = ", ".join(f"{name} {n}" for name, n in sorted(over.items()))
        return (f"solver budget: solves handed to the safety net ({who}) exceed {limit} "
                f"by t={record.t_ns / 1e9:.3f} s; the run stopped after that step")
    return over_budget


def run_with_solver_budget(cfg: ScenarioConfig, out_dir: Path, fmu_paths: dict, share: float, shutdown: Shutdown,
                           tags: RunTags | None = None) -> dict:
    """Run ``cfg`` on the virtual clock (no figures), stopped at its solver budget; write its records.

    The session of :func:`cosim.loop.session.run_scenario` (without figures)
    with :func:`budget_rule` in the loop's watchdog. The metrics add
    ``solver_budget``: the ``share``, the ``limit`` (solves per vehicle) and
    the ``safety_net_solves`` of each vehicle; a run the budget stopped has
    status ``solver_budget``, its ``stop_reason`` (also its ``error``) and
    ``stopped_at_s`` (the time of its last recorded step).

    Returns
    -------
    dict
        The metrics, also written to ``out_dir/metrics.json``.
    """
    session_start = time.perf_counter()
    spec = resolve_run(cfg)
    limit = safety_net_limit(share, cfg.control_steps())
    observers = []
    if cfg.telemetry is not None:
        Path(out_dir).mkdir(parents=True, exist_ok=True)  # the .tlog is written as the run goes
        observers.append(telemetry_observer(spec, Path(out_dir) / "telemetry.tlog"))
    try:
        with open_plant(cfg, fmu_paths) as plant:
            loop = scenario_loop(spec, plant, watchdog=Watchdog(), observers=observers, shutdown=shutdown)
            loop.watchdog.after.append(budget_rule(loop, limit))
            wall_start = time.perf_counter()
            outcome = loop.run(cfg.control_steps())
            with shutdown.protected():
                extra = plant.metrics() | {"wall_time_s": time.perf_counter() - wall_start, "solver_budget": {
                    "share": share, "limit": limit, "safety_net_solves": safety_net_counts(loop)}}
    finally:
        with shutdown.protected():
            for observer in observers:
                observer.close()
    if observers:
        extra["telemetry_failures"] = observers[0].failures
    with shutdown.protected():
        status, error = run_status(outcome), outcome.error
        if outcome.interrupted and tags is not None and tags.timeout_s is not None and shutdown.first_signal == "SIGALRM":
            status, error = "timeout", timeout_message(tags.timeout_s, error)
        elif outcome.stop_reason is not None:
            status, error = SOLVER_BUDGET, outcome.stop_reason
            extra |= {"stop_reason": outcome.stop_reason, "stopped_at_s": loop.recorder.columns["time_s"][-1]}
        metrics, _ = write_run_records(RunRecords(cfg, Path(out_dir), loop, status, error), extra, tags, session_start)
    loop.controller.release()
    shutdown.data_safe()
    return metrics
