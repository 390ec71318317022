"""``cosim tune``: the space and its refusals, the verdict of a trial, a real tiny tuning and its outputs,
``cosim run best.yaml`` reproducing its seed-0 run, the dashboard over HTTP, resume after kill -9, the run timeout.

Tunings are tiny: 2-3 trials x 1-2 seeds of 0.3 simulated seconds with N = 5 on the IPOPT reference.
"""

from __future__ import annotations

import copy
import json
import os
import signal
import subprocess
import sys
import threading
import time
import urllib.request
from pathlib import Path

import pandas as pd
import pytest
import yaml
from typer.testing import CliRunner

from cosim.campaign.executors import LocalExecutor
from cosim.campaign.store import TIMING_COLUMNS
from cosim.cli.app import app
from cosim.errors import ConfigError
from cosim.tune.evaluate import trial_outcome
from cosim.tune.report import write_outputs
from cosim.tune.space import load_space, trial_scenario
from cosim.tune.study import MANIFEST, TuneSettings, _check_manifest, check_settings, load_base, run_tune

optuna = pytest.importorskip("optuna")

COSIM = str(Path(sys.executable).with_name("cosim"))
TINY = ["duration_s=0.3", "controller.N=5", "controller.backend=ipopt"]
#: A docking criterion every run meets at once: the tiny runs dock, and the limits decide.
LOOSE = ["metrics.dock_radius_m=20", "metrics.dock_speed_mps=10", "metrics.dock_hold_s=0"]
SPACE = {"params": {"controller.kappa": {"type": "float", "low": 10, "high": 60, "log": True},
                    "controller.L": {"type": "int", "low": 2, "high": 4}}}


def space_file(tmp_path: Path, data: dict, name: str = "space.yaml") -> Path:
    path = tmp_path / name
    path.write_text(yaml.safe_dump(data))
    return path


def settings(tmp_path: Path, **extra) -> TuneSettings:
    base = {"scenario": "docking", "out_dir": tmp_path / "out", "trials": 2, "seeds": 1, "overrides": TINY}
    base.update(extra)
    return TuneSettings(**base)


# -- the space: refusals before any run --------------------------------------------------------------


@pytest.mark.parametrize("params, message", [
    ({"network.preset": {"type": "choice", "values": ["acoustic_whoi_micromodem"]}}, "is the modem's"),
    ({"network.bitrate_bps": {"type": "float", "low": 100, "high": 1000}}, "is the modem's"),
    ({"network.loss.p": {"type": "float", "low": 0, "high": 0.1}}, "is the modem's"),
    ({"limits.max_bearing_violation_deg": {"type": "float", "low": 1, "high": 5}}, "not a negotiation setting"),
    ({"controller.kapa": {"type": "float", "low": 1, "high": 5}}, "unknown path"),
    ({"network.mac.slot_width": {"type": "float", "low": 1, "high": 5}}, "unknown path"),
    ({"controller.kappa": {"type": "float", "low": 5, "high": 5}}, "empty range"),
    ({"controller.kappa": {"type": "float", "low": 0, "high": 5, "log": True}}, "log range needs low > 0"),
    ({"network.queue_policy": {"type": "choice", "values": []}}, "empty choice"),
    ({"controller.kappa": {"type": "normal", "low": 0, "high": 5}}, "type: float|int|choice"),
    ({"controller.L": {"type": "int", "low": 2, "high": 4, "when": {"negotiation.protocol": ["paper"]}},
      "negotiation.protocol": {"type": "choice", "values": ["paper", "delay_tolerant"]}}, "must come before it"),
])
def test_a_bad_space_is_refused_in_one_line_naming_the_parameter(tmp_path, params, message):
    base = load_base(settings(tmp_path, scenario="docking_acoustic"))
    with pytest.raises(ConfigError, match=message) as err:
        load_space(space_file(tmp_path, {"params": params}), base)
    assert "\n" not in str(err.value) and f"params.{list(params)[0]}" in str(err.value)


def test_the_default_space_covers_the_negotiation_and_drops_the_network_without_a_modem(tmp_path):
    acoustic = load_space(None, load_base(settings(tmp_path, scenario="docking_acoustic")))
    paths = {p.path for p in acoustic.params}
    assert {"negotiation.protocol", "negotiation.send_threshold_m", "negotiation.keepalive_rounds", "negotiation.dual_step_gain",
            "controller.kappa", "controller.gamma", "controller.L", "network.encoding.knots",
            "network.encoding.position.bits", "network.mac.kind", "network.mac.cycle_quantum_ms",
            "network.queue_policy"} <= paths
    ideal = load_space(None, load_base(settings(tmp_path)))
    assert not any(p.path.startswith("network.") for p in ideal.params) and "controller.kappa" in {p.path for p in ideal.params}
    with pytest.raises(ConfigError, match="has no modem"):
        load_space(space_file(tmp_path, {"params": {"network.queue_policy": {"type": "choice", "values": ["replace"]}}}),
                   load_base(settings(tmp_path)))


def test_a_space_extending_the_default_narrows_and_drops(tmp_path):
    base = load_base(settings(tmp_path, scenario="docking_acoustic"))
    narrowed = load_space(space_file(tmp_path, {"extends": "default", "drop": ["network.mac.kind"],
                                                "params": {"controller.kappa": {"type": "float", "low": 20, "high": 40}}}), base)
    by_path = {p.path: p for p in narrowed.params}
    assert "network.mac.kind" not in by_path and (by_path["controller.kappa"].low, by_path["controller.kappa"].high) == (20, 40)
    assert "negotiation.protocol" in by_path


def test_a_tuning_from_before_the_solver_budget_resumes_only_without_one(tmp_path):
    manifest = {"base_hash": "h", "seeds": 3, "space": [], "safety_net_budget": 0.0}
    (tmp_path / MANIFEST).write_text(json.dumps({k: v for k, v in manifest.items() if k != "safety_net_budget"}))
    _check_manifest(tmp_path, manifest, resume=True)  # (it ran without a budget: the same tuning)
    with pytest.raises(ConfigError, match="another --safety-net-budget"):
        _check_manifest(tmp_path, {**manifest, "safety_net_budget": 0.01}, resume=True)


@pytest.mark.parametrize("extra, message", [({"trials": 0}, "--trials"), ({"seeds": 0}, "--seeds"),
                                             ({"run_timeout_s": -1.0}, "--run-timeout"), ({"sampler": "grid"}, "--sampler"),
                                             ({"safety_net_budget": 1.5}, "--safety-net-budget"),
                                             ({"safety_net_budget": float("nan")}, "--safety-net-budget")])
def test_a_zero_budget_or_bad_option_is_refused(tmp_path, extra, message):
    with pytest.raises(ConfigError, match=message):
        check_settings(settings(tmp_path, **extra))


def test_the_cli_refuses_a_modem_space_before_any_run_and_writes_nothing(tmp_path):
    bad = space_file(tmp_path, {"params": {"network.latency_ms": {"type": "float", "low": 10, "high": 100}}})
    proc = CliRunner().invoke(app, ["tune", "docking_acoustic", "--out", str(tmp_path / "out"), "--space", str(bad)])
    assert proc.exit_code == 2
    assert proc.stderr.count("\n") == 1 and "network.latency_ms" in proc.stderr and "is the modem's" in proc.stderr
    assert not (tmp_path / "out").exists()
    zero = CliRunner().invoke(app, ["tune", "docking", "--out", str(tmp_path / "out"), "--trials", "0"])
    assert zero.exit_code == 2 and "--trials" in zero.stderr and not (tmp_path / "out").exists()


# -- a trial's scenario and verdict ---------------------------------------------------------------------


def test_a_trial_scenario_spells_out_the_shorthands_it_reaches_into(tmp_path):
    base = load_base(settings(tmp_path, scenario="docking_acoustic"))
    data = trial_scenario(base, {"network.encoding.knots": 9, "network.encoding.position.bits": 10,
                                 "network.mac.kind": "csma", "network.mac.backoff_ms": 5.0})
    assert data["network"]["encoding"]["knots"] == 9 and data["network"]["encoding"]["position"]["bits"] == 10
    assert data["network"]["encoding"]["heading"]["bits"] == 12  # the default quantiser kept
    assert data["network"]["mac"] == {"kind": "csma", "backoff_ms": 5.0}  # another kind: the tdma fields dropped
    kept = trial_scenario(base, {"network.mac.cycle_quantum_ms": 100})["network"]["mac"]
    assert kept == {"kind": "tdma", "max_range_m": 20.0, "cycle_quantum_ms": 100}
    paper = trial_scenario(base, {"negotiation.protocol": "paper", "controller.L": 4})
    assert paper["negotiation"] == {"protocol": "paper"} and paper["controller"]["L"] == 4
    assert base["network"]["encoding"] == "quantised:6"  # the base is not changed


def _run(t_dock=10.0, bearing=0.0, docked=True, status="ok", wire=(100.0, 200.0), violations=()):
    return {"status": status, "docked": docked, "t_dock_s": t_dock if docked else None, "final_distance_m": 0.5,
            "max_bearing_violation_deg": bearing, "within_limits": docked and not violations and bearing <= 1.0,
            "failed_limit": (violations[0]["limit"] if violations else (None if docked else "not docked")),
            "limit_violations": list(violations), "wire_bits_per_s": {"v1": wire[0], "v2": wire[1]}, "run_id": "x"}


def test_a_trial_is_its_worst_seed_and_counts_only_if_every_seed_is_within_limits():
    good = trial_outcome([_run(10.0), _run(12.5, wire=(300.0, 50.0))], 60.0, 1.0)
    assert good.values == [12.5, 300.0] and good.within_limits and good.seeds_within == 2
    assert all(c <= 0 for c in good.constraints)
    cone = {"limit": "bearing", "of": "v1.B", "bound": 1.0, "worst": 2.5, "by": 1.5, "first_time_s": 3.0}
    bad = trial_outcome([_run(10.0), _run(11.0, bearing=2.5, violations=[cone])], 60.0, 1.0)
    assert not bad.within_limits and bad.failed_limit == "bearing" and bad.seeds_within == 1
    assert bad.constraints[0] == pytest.approx(1.5) and bad.constraints[2] == 0
    lost = trial_outcome([_run(docked=False), _run(status="timeout")], 60.0, 1.0)
    assert lost.values[0] == pytest.approx(60.5) and lost.constraints[2] == 2 and lost.seeds_within == 0


# -- a real tiny tuning -------------------------------------------------------------------------------------


@pytest.fixture(scope="module")
def tuned(tmp_path_factory, built_fmus):
    tmp = tmp_path_factory.mktemp("tune")
    space = space_file(tmp, SPACE)
    chosen = TuneSettings("docking", tmp / "out", trials=3, seeds=2, space=space, overrides=TINY + LOOSE, check_seeds=1)
    seen = []
    with LocalExecutor(2) as executor:
        result = run_tune(chosen, executor, progress=lambda record, done, total: seen.append((record.number, done, total)))
    summary = write_outputs(chosen.out_dir, result.study, result.base, chosen.seeds)
    return result, summary, seen


def test_a_tuning_records_every_trial_and_seed_with_its_params_metrics_and_run_id(tuned):
    result, summary, seen = tuned
    out = result.out_dir
    assert sorted(n for n, _, _ in seen) == [0, 1, 2] and seen[-1][1:] == (3, 3)
    every = pd.read_parquet(out / "trials.parquet")
    df = every[~every["recheck"]]
    assert len(df) == 6 and sorted(df["trial"]) == [0, 0, 1, 1, 2, 2] and sorted(df["seed"]) == [0, 0, 0, 1, 1, 1]
    assert every["run_id"].is_unique and (df["trial_state"] == "COMPLETE").all()
    for column in ("param.controller.kappa", "param.controller.L", "within_limits", "max_bearing_violation_deg",
                   "final_distance_m", "solves", "trial_t_dock_s"):
        assert df[column].notna().all(), column
    assert {p.name for p in (out / "runs").iterdir() if not p.name.startswith(".")} == set(every["run_id"])
    (check,) = every[every["recheck"]].itertuples()  # the best trial on a seed the search never saw
    assert check.trial == summary.best.number and check.seed == 2 and check.seed_index == 2
    trials = result.study.get_trials()
    assert all(set(t.constraints) == {"bearing_excess_deg", "distance_excess_m", "seeds_not_docked"} for t in trials)


def test_best_yaml_is_the_fastest_within_limits_and_cosim_run_reproduces_its_seed0_metrics(tuned, tmp_path):
    result, summary, _ = tuned
    out = result.out_dir
    assert summary.within == 3 and summary.best is not None
    best = (out / "best.yaml").read_text()
    assert best.startswith("# cosim tune: the fastest trial within limits") and f"trial {summary.best.number}" in best
    seed0 = summary.best.user_attrs["run_ids"][0]
    proc = CliRunner().invoke(app, ["run", str(out / "best.yaml"), "--no-figures", "--out", str(tmp_path / "again")])
    assert proc.exit_code == 0, proc.output
    again = json.loads((tmp_path / "again" / "metrics.json").read_text())
    recorded = json.loads((out / "runs" / seed0 / "metrics.json").read_text())
    assert again["run_id"] == seed0
    skip = TIMING_COLUMNS | {"campaign", "wall_time_s", "solver_budget"}  # (the tuning's: its budget, its counts)
    assert {k: v for k, v in again.items() if k not in skip} == {k: v for k, v in recorded.items() if k not in skip}


def test_pareto_yaml_and_the_report_name_the_front_and_the_figures(tuned):
    result, summary, _ = tuned
    out = result.out_dir
    front = yaml.safe_load((out / "pareto.yaml").read_text())["pareto"]
    assert front and all(any(s.startswith("controller.kappa=") for s in entry["set"]) for entry in front)
    report = (out / "report.md").read_text()
    assert f"**Best within limits: trial {summary.best.number}**" in report and "## Pareto front (within limits)" in report
    assert "Re-checked on 1 seeds the search never saw (2), the fastest candidates first" in report
    assert f"| {summary.best.number} | {summary.best.values[0]:.2f} | 1 of 1 |" in report and "None of the" not in report
    for name in ("pareto.png", "history.png"):
        assert (out / "figures" / name).read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" and f"figures/{name}" in report


def test_the_optuna_dashboard_server_lists_the_trials_over_http(tuned):
    optuna_dashboard = pytest.importorskip("optuna_dashboard")
    from wsgiref.simple_server import WSGIRequestHandler, make_server

    class Quiet(WSGIRequestHandler):
        def log_message(self, *args):
            pass

    result, _, _ = tuned
    storage = optuna.storages.RDBStorage(f"sqlite:///{result.out_dir / 'study.db'}")
    server = make_server("127.0.0.1", 0, optuna_dashboard.wsgi(storage), handler_class=Quiet)
    thread = threading.Thread(target=server.serve_forever, daemon=True)
    thread.start()
    try:
        base = f"http://127.0.0.1:{server.server_port}"
        studies = json.loads(urllib.request.urlopen(f"{base}/api/studies", timeout=30).read())["study_summaries"]
        (study,) = [s for s in studies if s["study_name"] == "cosim-tune"]
        detail = json.loads(urllib.request.urlopen(f"{base}/api/studies/{study['study_id']}", timeout=30).read())
        assert sorted(t["number"] for t in detail["trials"]) == [0, 1, 2]
        assert all(t["state"] == "Complete" for t in detail["trials"])
    finally:
        server.shutdown()
        server.server_close()


# -- kill -9 of a real `cosim tune`, then --resume ---------------------------------------------------------------


def _committed(out: Path) -> dict[str, tuple[int, int]]:
    runs = out / "runs"
    found = {}
    for d in runs.iterdir() if runs.is_dir() else ():
        m = d / "metrics.json"
        if not d.name.startswith(".") and m.is_file():
            found[d.name] = (m.stat().st_ino, m.stat().st_mtime_ns)
    return found


@pytest.mark.slow
def test_resume_after_kill9_loses_no_trial_and_runs_none_twice(tmp_path, built_fmus):
    out = tmp_path / "out"
    space = space_file(tmp_path, SPACE)
    command = [COSIM, "tune", "docking", "--out", str(out), "--trials", "3", "--seeds", "2", "-j", "1",
               "--space", str(space), *[a for s in TINY for a in ("--set", s)]]
    parent = subprocess.Popen(command, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, start_new_session=True)
    deadline = time.monotonic() + 300
    while time.monotonic() < deadline and not _committed(out) and parent.poll() is None:
        time.sleep(0.02)
    os.killpg(parent.pid, signal.SIGKILL)  # the driver and its workers, at once
    parent.wait(timeout=30)
    before = _committed(out)
    storage = optuna.storages.RDBStorage(f"sqlite:///{out / 'study.db'}")
    killed = optuna.load_study(study_name="cosim-tune", storage=storage).get_trials()
    assert before and any(t.state.name == "RUNNING" for t in killed), "the kill must land mid-trial"

    resumed = subprocess.run(command + ["--resume"], capture_output=True, text=True, timeout=600)
    assert resumed.returncode == 0, resumed.stdout + resumed.stderr
    assert "resumed" in resumed.stdout and "runs kept from before" in resumed.stdout
    trials = optuna.load_study(study_name="cosim-tune", storage=storage).get_trials()
    assert [t.number for t in trials] == [0, 1, 2] and all(t.state.name == "COMPLETE" for t in trials)
    for old in killed:  # an adopted trial kept its number and its parameters
        assert trials[old.number].params == old.params
    after = _committed(out)
    for run_id, stamp in before.items():  # the runs committed before the kill were not run again
        assert after[run_id] == stamp
    df = pd.read_parquet(out / "trials.parquet")
    assert len(df) == 6 and set(df["run_id"]) == set(after) and df["run_id"].is_unique
    report = (out / "report.md").read_text()  # never docked in 0.3 s: no trial within limits, said so, exit 0
    assert "No trial was within limits in every seed" in report and "The closest: trial" in report
    assert not (out / "best.yaml").exists() and "no best.yaml" in resumed.stdout


def test_a_run_past_the_timeout_is_recorded_as_timeout(tmp_path, built_fmus):
    chosen = settings(tmp_path, trials=1, seeds=1, space=space_file(tmp_path, SPACE), run_timeout_s=0.05)
    with LocalExecutor(1) as executor:
        result = run_tune(chosen, executor)
    (trial,) = result.study.get_trials()
    assert trial.user_attrs["failed_limit"] == "timeout" and not trial.user_attrs["within_limits"]
    metrics = json.loads((chosen.out_dir / "runs" / trial.user_attrs["run_ids"][0] / "metrics.json").read_text())
    assert metrics["status"] == "timeout" and "run timeout: stopped after 0.05 s" in metrics["error"]


@pytest.mark.slow
def test_a_tuning_runs_on_a_dask_local_cluster_too(tmp_path, built_fmus):
    pytest.importorskip("distributed")
    from cosim.campaign.executors import DaskExecutor

    chosen = settings(tmp_path, trials=2, seeds=1, space=space_file(tmp_path, SPACE), overrides=TINY + LOOSE)
    with DaskExecutor(n_local=1) as executor:
        result = run_tune(chosen, executor)
    trials = result.study.get_trials()
    assert [t.state.name for t in trials] == ["COMPLETE", "COMPLETE"] and all(t.user_attrs["within_limits"] for t in trials)


def test_the_closest_failing_trial_is_the_one_that_docked_and_broke_a_cone_least():
    from cosim.tune.outputs import best_trial, closest_trial

    study = optuna.create_study(directions=["minimize", "minimize"])
    for t_dock, constraints in ((65.8, [-1.0, 0.0, 1.0]), (52.0, [150.0, 0.0, 0.0]), (55.0, [0.4, 0.0, 0.0])):
        trial = study.ask()
        trial.set_user_attr("constraints", constraints)
        trial.set_user_attr("seeds_within", 0)
        trial.set_user_attr("within_limits", False)
        study.tell(trial, [t_dock, 100.0])
    assert best_trial(study) is None
    assert closest_trial(study).number == 2  # docked, 0.4 deg over: closer than 150 deg over, or never docked


@pytest.mark.parametrize("tuning", ["evologics_3pc", "evologics_30pc", "whoi_3pc", "whoi_6seeds"])
def test_the_documented_tunings_best_yaml_is_still_the_scenario_that_was_run(tuning):
    """docs/tune/*: each best.yaml validates, and its run id (derived from the resolved config) is the
    one its header recorded, so the documented figures are those of this file as the code reads it today."""
    import re

    from cosim.config.scenario import load_scenario

    path = Path(__file__).resolve().parents[1] / "docs" / "tune" / tuning / "best.yaml"
    recorded = re.search(r"its seed-0 run \(([0-9a-f]{12})\)", path.read_text()).group(1)
    assert load_scenario(str(path)).run_id() == recorded


def test_a_pareto_trials_set_list_runs_it_with_cosim_run():
    """pareto.yaml's lists go to `cosim run SCENARIO --set ...`: a path into the encoding shorthand
    (``quantised:6``) or a MAC field is given as the whole mapping the trial ran, so the run is the trial's."""
    from cosim.config.base import apply_overrides, read_yaml
    from cosim.config.scenario import load_scenario, resolve_scenario_path, validate_scenario
    from cosim.tune.outputs import as_set
    from cosim.tune.space import trial_overrides, trial_scenario

    modem = ["network.preset=acoustic_whoi_micromodem"]
    base = validate_scenario(apply_overrides(read_yaml(resolve_scenario_path("docking_acoustic")), modem),
                             "base").model_dump(mode="json")
    values = {"negotiation.protocol": "paper", "controller.L": 11, "controller.kappa": 42.5,
              "network.encoding.knots": 3, "network.encoding.position.bits": 13, "network.mac.kind": "csma",
              "network.mac.backoff_ms": 13.9}
    trial = validate_scenario(trial_scenario(base, values), "trial")
    with pytest.raises(ConfigError, match="network.encoding is a value, not a section"):
        load_scenario("docking_acoustic", modem + as_set(values))  # (the searched values alone do not)
    run = load_scenario("docking_acoustic", modem + as_set(trial_overrides(base, values)))
    assert run.run_id() == trial.run_id()
    assert run.model_dump()["network"]["mac"]["backoff_ms"] == 13.9 and run.controller.L == 11


# -- racing the seeds, and re-checking candidates on unseen seeds ------------------------------------------


def test_a_trial_out_of_limits_in_its_first_stage_runs_no_later_seed(tmp_path, built_fmus):
    # (0.3 s: no run docks, so every trial fails its first stage of 2 seeds and never runs seeds 2 and 3)
    failing = settings(tmp_path, trials=2, seeds=4, stage_seeds=2, space=space_file(tmp_path, SPACE))
    passing = settings(tmp_path, out_dir=tmp_path / "loose", trials=1, seeds=4, stage_seeds=2,
                       space=space_file(tmp_path, SPACE), overrides=TINY + LOOSE)
    with LocalExecutor(2) as executor:
        raced = run_tune(failing, executor).study.get_trials()
        (whole,) = run_tune(passing, executor).study.get_trials()
    assert [t.user_attrs["seeds_run"] for t in raced] == [2, 2] and not any(t.user_attrs["within_limits"] for t in raced)
    assert len(_committed(failing.out_dir)) == 4
    assert whole.user_attrs["seeds_run"] == 4 and whole.user_attrs["within_limits"] and whole.user_attrs["seeds_within"] == 4
    write_outputs(failing.out_dir, optuna.load_study(study_name="cosim-tune", storage=f"sqlite:///{failing.out_dir / 'study.db'}"),
                  load_base(failing), failing.seeds)
    assert len(pd.read_parquet(failing.out_dir / "trials.parquet")) == 4  # (a row per seed run, none for the skipped)


def _feasible_study(t_docks):
    study = optuna.create_study(directions=["minimize", "minimize"])
    for t_dock in t_docks:
        trial = study.ask()
        trial.set_user_attr("within_limits", True)
        study.tell(trial, [t_dock, 100.0])
    return study


def test_best_is_the_fastest_candidate_that_held_on_the_unseen_seeds():
    from cosim.tune.outputs import best_trial

    study = _feasible_study([30.0, 20.0, 25.0])
    assert best_trial(study).number == 1  # no re-check: the search's fastest
    study.set_user_attr("rechecks", [{"trial": 1, "seeds": [3, 4], "within": 1}, {"trial": 2, "seeds": [3, 4], "within": 2}])
    assert best_trial(study).number == 2
    study.set_user_attr("rechecks", [{"trial": 1, "seeds": [3, 4], "within": 0}])
    assert best_trial(study).number == 1  # none held: still the search's fastest (best.yaml and report.md warn)


def test_the_recheck_tries_the_fastest_first_and_stops_at_the_first_that_holds(tmp_path, monkeypatch):
    from cosim.tune import study as tune_study

    study = _feasible_study([30.0, 20.0, 25.0, 40.0])
    holds = {1: 0, 2: 2, 0: 2, 3: 2}  # unseen seeds within limits, of 2
    tried = []

    def recheck(result, executor, trial):
        tried.append(trial.number)
        return {"trial": trial.number, "seeds": [3, 4], "within": holds[trial.number]}

    monkeypatch.setattr(tune_study, "recheck_trial", recheck)
    result = tune_study.TuneResult(tmp_path, study, {}, None, settings(tmp_path, check_seeds=2, check_candidates=3))
    records = tune_study.recheck_candidates(result, None)
    assert tried == [1, 2] and [r["trial"] for r in records] == [1, 2] and study.user_attrs["rechecks"] == records
    holds[2] = 1
    tried.clear()
    tune_study.recheck_candidates(result, None)
    assert tried == [1, 2, 0]  # (at most check_candidates of them)


# -- the baseline: the scenario's own settings as the first trial --------------------------------------------


def test_the_baseline_is_the_scenarios_own_settings_where_the_space_holds_them(tmp_path):
    from cosim.config.scenario import validate_scenario
    from links.negotiation.codec import Encoding

    base = load_base(TuneSettings("docking_acoustic", Path("unused")))
    values, outside = load_space(None, base).baseline(base)
    assert outside == [] and values["controller.kappa"] == base["controller"]["kappa"]
    assert values["network.mac.kind"] == "tdma" and values["negotiation.send_threshold_m"] is None
    assert "controller.L" not in values  # (the paper's rounds: not searched under the delay-tolerant protocol)
    again = validate_scenario(trial_scenario(base, values), "<baseline>").model_dump(mode="json")
    encodings = [Encoding.parse(d["network"].pop("encoding")) for d in (again, copy.deepcopy(base))]
    base_rest = copy.deepcopy(base)
    base_rest["network"].pop("encoding")
    assert encodings[0] == encodings[1] and again == base_rest  # (the same scenario, the encoding spelled out)
    narrow = load_space(space_file(tmp_path, {"params": {
        "controller.kappa": {"type": "float", "low": 40, "high": 60},
        "negotiation.own_plan": {"type": "choice", "values": ["current"]}}}), base)
    assert narrow.baseline(base) == ({}, ["controller.kappa", "negotiation.own_plan"])


def test_the_first_trial_is_the_baseline_and_the_report_names_it(tuned):
    result, summary, _ = tuned
    first = result.study.get_trials()[0]
    assert first.user_attrs["baseline"] and first.params["controller.kappa"] == 30.0
    assert first.user_attrs["baseline_sampled"] == ["controller.L"]  # (docking's L = 15, outside [2, 4])
    assert "the scenario's own settings (controller.L outside the space" in summary.report.read_text()
