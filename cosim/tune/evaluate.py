"""Robust evaluation of a trial: its settings over K seeded loss realisations, one verdict.

A trial's runs are campaign runs (:func:`cosim.campaign.worker.execute_case` on
the campaign executors, with the campaign worker's run timeout). A trial
counts (is feasible) only if every seed's run is ``within_limits``; its t_dock is the worst seed's, its wire rate the largest
``wire_bits_per_s`` of any vehicle in any seed. A run its solver budget stopped (status ``solver_budget``,
:mod:`cosim.loop.budget`) did not finish: like a timeout, it never counts.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

from cosim.campaign.worker import execute_case
from cosim.config.scenario import validate_scenario
from cosim.errors import ConfigError


def seed_configs(data: dict, seeds: int) -> list[dict]:
    """The validated, resolved scenarios of a trial's seeds: ``seed`` = the scenario's seed + 0, 1, ..., K - 1.

    Raises
    ------
    cosim.errors.ConfigError
        The trial's settings do not make a valid scenario (e.g. a random-access
        MAC on a per-edge network); the trial is then recorded as failed.
    """
    cfg = validate_scenario(data, "the trial's scenario")
    out = []
    for k in range(seeds):
        resolved = cfg.model_dump(mode="json")
        resolved["seed"] = cfg.seed + k
        out.append(validate_scenario(resolved, f"the trial's scenario (seed {cfg.seed + k})"))
    return out


def run_task(cfg, trial: int, seed_index: int, values: dict, timeout_s: float | None,
             safety_net_budget: float | None = None) -> dict:
    """The campaign task of one run of a trial.

    No figures; ``run_timeout_s``: the campaign worker's wall-clock timeout;
    ``safety_net_budget``: the share of the control steps a vehicle may hand
    a solve to the solver's safety net (:mod:`cosim.loop.budget`; 0 or None: no budget).
    """
    return {"run_id": cfg.run_id(), "case": trial, "values": {"trial": trial, "seed_index": seed_index, **values},
            "config": cfg.model_dump(mode="json"), "figures": False, "run_timeout_s": timeout_s,
            "safety_net_budget": safety_net_budget}


#: A trial's run is a campaign run: the campaign worker, with its ``--run-timeout`` (status ``timeout``).
execute_trial_run = execute_case


@dataclass
class TrialOutcome:
    """The verdict of a trial's runs: objectives, constraints (<= 0 is met) and why it failed."""

    t_dock_s: float
    wire_bits_per_s: float
    constraints: list[float]
    within_limits: bool
    failed_limit: str | None
    seeds_within: int
    worst: dict[str, Any] = field(default_factory=dict)

    @property
    def values(self) -> list[float]:
        return [self.t_dock_s, self.wire_bits_per_s]


def run_within_limits(metrics: dict) -> bool:
    """A run counts: it finished (status ok) and its verdict ``within_limits`` holds."""
    return metrics.get("status") == "ok" and bool(metrics.get("within_limits"))


def run_failure(metrics: dict) -> str | None:
    """Why a run does not count: ``timeout``, ``solver_budget``, ``failed``, its ``failed_limit``; None when it counts."""
    if metrics.get("status") != "ok":
        return metrics.get("status") or "failed"
    return None if run_within_limits(metrics) else (metrics.get("failed_limit") or "not docked")


def trial_outcome(runs: list[dict], duration_s: float, bearing_limit: float) -> TrialOutcome:
    """The verdict of a trial from its runs' metrics (one per seed).

    t_dock is the worst seed's; a seed that did not dock counts as
    ``duration_s`` plus its final distance (so that the search still sees which
    undocked trials came closer). The constraints, each met when <= 0: the
    worst bearing violation over the limit; the worst keep-within excess over
    its bound plus tolerance; the number of seeds that did not dock or did not
    finish.
    """
    t_docks, wires, bearing, distance, bad = [], [], [], [], 0
    for m in runs:
        finished = m.get("status") == "ok"
        t_dock = m.get("t_dock_s") if finished else None
        t_docks.append(t_dock if t_dock is not None else duration_s + float(m.get("final_distance_m") or duration_s))
        wires.append(max((v for v in (m.get("wire_bits_per_s") or {}).values() if v is not None), default=0.0))
        bearing.append(float(m.get("max_bearing_violation_deg") or 0.0) - bearing_limit if finished else math.inf)
        distance.append(max((v["by"] for v in m.get("limit_violations") or [] if v["limit"] == "distance"), default=0.0))
        bad += not (finished and m.get("docked"))
    reasons = [run_failure(m) for m in runs]
    failing = [r for r in reasons if r]
    worst_seed = max(range(len(runs)), key=lambda k: t_docks[k])
    constraints = [max(bearing), max(distance), float(bad)]
    return TrialOutcome(
        t_dock_s=max(t_docks), wire_bits_per_s=max(wires), constraints=[c if math.isfinite(c) else 1e9 for c in constraints],
        within_limits=not failing, failed_limit=max(set(failing), key=failing.count) if failing else None,
        seeds_within=len(runs) - len(failing), worst={"seed_index": worst_seed, "run_id": runs[worst_seed].get("run_id")},
    )


def check_budget(trials: int, seeds: int, run_timeout: float | None) -> None:
    """A budget of at least one trial of at least one seed; a positive timeout."""
    if trials < 1:
        raise ConfigError(f"--trials: a tuning needs at least 1 trial, got {trials}")
    if seeds < 1:
        raise ConfigError(f"--seeds: a trial needs at least 1 seed, got {seeds}")
    if run_timeout is not None and not (math.isfinite(run_timeout) and run_timeout > 0):
        raise ConfigError(f"--run-timeout: must be a positive number of seconds, got {run_timeout}")
