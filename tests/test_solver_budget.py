"""The solver budget of a tuning's runs (:mod:`cosim.loop.budget`): a count of work, not of wall time.

A run whose vehicle hands more solves to the fast backend's safety net than
its budget stops at that step, the same step on every run of it, with status
``solver_budget`` and where it stopped in its record; the trial then fails
with ``solver_budget``. A run within its budget is the run without one.
The over-budget run is a trial the default search space drew over the WHOI
Micro-Modem (the paper's protocol, 15 rounds, over CSMA), which without the
budget spends minutes of wall time in the safety net (docs/tune.md).
"""

from __future__ import annotations

import io
import json

import pandas as pd
import pytest

from cosim.loop.budget import SolverBudget, check_budget_share
from cosim.campaign.store import TIMING_COLUMNS
from cosim.errors import ConfigError
from cosim.tune.evaluate import execute_trial_run, run_task, seed_configs, trial_outcome
from cosim.tune.space import trial_scenario
from cosim.tune.study import TuneSettings, load_base

#: The trial of the default space that spent 4-5 min a run in the safety net over the WHOI modem, as drawn.
SLOW_TRIAL = {"negotiation.protocol": "paper", "controller.L": 15, "controller.kappa": 53.90097873348223,
              "controller.gamma": 0.8020537052571767, "controller.cone_margin_deg_per_s": 3.946396642257443,
              "network.encoding.knots": 4, "network.encoding.position.bits": 11, "network.encoding.heading.bits": 14,
              "network.mac.kind": "csma", "network.mac.backoff_ms": 5.146179859649564, "network.queue_policy": "replace"}
WHOI = "network.preset=acoustic_whoi_micromodem"


def trial_run(values: dict, overrides: list[str], share: float | None) -> tuple[dict, pd.DataFrame]:
    """Seed 0 of the trial ``values`` on ``docking_acoustic`` with ``overrides``, as the tuner runs it: metrics, timeseries."""
    base = load_base(TuneSettings("docking_acoustic", "unused", overrides=overrides))
    (cfg,) = seed_configs(trial_scenario(base, values), 1)
    files = execute_trial_run(run_task(cfg, 1, 0, values, None, share))["files"]
    return json.loads(files["metrics.json"]), pd.read_parquet(io.BytesIO(files["timeseries.parquet"]))


def test_a_run_past_its_solver_budget_stops_at_the_same_step_every_time_and_the_trial_fails(built_fmus):
    overrides = [WHOI, "duration_s=10"]
    metrics, series = trial_run(SLOW_TRIAL, overrides, 0.01)
    budget = metrics["solver_budget"]
    assert metrics["status"] == "solver_budget" and budget["limit"] == 2  # 1 % of 200 control steps
    assert budget["safety_net_solves"]["v1"] > budget["limit"] and "v1" in metrics["stop_reason"]
    assert metrics["safety_net_solves"] == sum(budget["safety_net_solves"].values())  # (every run records the total)
    assert metrics["error"] == metrics["stop_reason"] and metrics["stopped_at_s"] < 10
    assert series["time_s"].iloc[-1] == metrics["stopped_at_s"] and len(series) < 200
    again, _ = trial_run(SLOW_TRIAL, overrides, 0.01)
    assert (again["stopped_at_s"], again["solver_budget"]) == (metrics["stopped_at_s"], budget)
    outcome = trial_outcome([metrics], 10.0, 1.0)
    assert not outcome.within_limits and outcome.failed_limit == "solver_budget" and outcome.constraints[0] > 0


def test_a_run_within_its_budget_is_the_run_without_one(built_fmus):
    shipped = {"negotiation.protocol": "delay_tolerant"}  # (the scenario's own settings: no solve needs the safety net)
    with_budget, series = trial_run(shipped, ["duration_s=3"], 0.01)
    without, series_without = trial_run(shipped, ["duration_s=3"], None)
    assert with_budget["status"] == "ok" and with_budget["solver_budget"]["safety_net_solves"] == {"v1": 0, "v2": 0}
    assert "solver_budget" not in without and "stopped_at_s" not in with_budget
    assert without["safety_net_solves"] == 0
    skip = TIMING_COLUMNS | {"campaign", "wall_time_s", "solver_budget"}
    assert {k: v for k, v in with_budget.items() if k not in skip} == {k: v for k, v in without.items() if k not in skip}
    pd.testing.assert_frame_equal(series.drop(columns="step_ms"), series_without.drop(columns="step_ms"))


@pytest.mark.parametrize("share", [-0.01, 1.01, float("nan"), True, "1%"])
def test_a_budget_that_is_no_share_of_the_steps_is_refused_in_one_line(share):
    with pytest.raises(ConfigError, match=r"^--safety-net-budget: a share of the control steps in \[0, 1\]") as err:
        check_budget_share(share)
    assert "\n" not in str(err.value)


def test_the_limit_is_the_share_of_the_control_steps_and_at_least_one():
    assert SolverBudget(0.01).limit(1200) == 12 and SolverBudget(0.01).limit(50) == 1 and SolverBudget(1.0).limit(7) == 7
