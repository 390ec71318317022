"""What a careful new user met (issue 23, E): a typo that listed nothing, progress a log never saw, a hidden scenario."""

from __future__ import annotations

import re
from pathlib import Path

import pytest
from typer.testing import CliRunner

from cosim.cli.app import app

RUNNER = CliRunner()


def test_a_misspelt_causality_is_an_error_with_the_one_meant(built_fmus):
    fmu = str(built_fmus["Vehicle3DOF"]["2.0"])
    result = RUNNER.invoke(app, ["fmu", "info", fmu, "--causality", "inptu"])
    assert result.exit_code == 2 and "did you mean 'input'" in result.output, result.output
    listed = RUNNER.invoke(app, ["fmu", "info", fmu, "--causality", "input"])
    assert listed.exit_code == 0 and "tau_X" in listed.output


def test_a_run_that_is_not_on_a_terminal_prints_a_line_every_tenth(tmp_path, built_fmus):
    result = RUNNER.invoke(app, ["run", "docking", "--duration", "0.5", "--no-figures", "-o", str(tmp_path / "r"),
                                 "--set", "controller.N=8", "--set", "controller.L=2", "--set", "controller.backend=ipopt"])
    assert result.exit_code == 0, result.output
    lines = [line for line in result.output.splitlines() if line.startswith("simulating: ")]
    assert [line.rsplit("(", 1)[1] for line in lines] == [f"{p} %)" for p in range(10, 101, 10)]


def test_the_dask_start_up_line_says_worker_processes(tmp_path, built_fmus):
    spec = tmp_path / "one.yaml"
    spec.write_text("name: one\nbase: docking\nset: {duration_s: 0.1, controller.N: 5, controller.backend: ipopt}\n"
                    "sweep: {axes: {controller.L: [1]}}\n")
    result = RUNNER.invoke(app, ["campaign", str(spec), "--out", str(tmp_path / "c"), "--dask-local", "1"])
    assert result.exit_code == 0, result.output
    assert "a new LocalCluster of 1 worker process(es), one thread each" in result.output


def test_a_folder_that_already_holds_a_campaign_is_refused_before_any_worker_starts(tmp_path, built_fmus):
    spec = tmp_path / "one.yaml"
    spec.write_text("name: one\nbase: docking\nset: {duration_s: 0.1, controller.N: 5, controller.backend: ipopt}\n"
                    "sweep: {axes: {controller.L: [1]}}\n")
    out = tmp_path / "c"
    assert RUNNER.invoke(app, ["campaign", str(spec), "--out", str(out), "-j", "1"]).exit_code == 0
    again = RUNNER.invoke(app, ["campaign", str(spec), "--out", str(out), "-j", "1"])
    assert again.exit_code == 2 and "already holds a campaign" in again.output
    assert "worker process" not in again.output  # the refusal came before the executor was announced


def test_a_labelled_axis_keeps_its_numbers_beside_the_label(tmp_path, built_fmus):
    from cosim.campaign.runner import run_campaign
    from cosim.campaign.spec import load_campaign
    from cosim.campaign.store import read_runs

    campaign = load_campaign("smoke")
    run_campaign(campaign, tmp_path / "smoke", jobs=2)
    runs = read_runs(tmp_path / "smoke").sort_values("case")
    assert list(runs["plant.vehicle.current_ne"])[:3] == ["still", "0.05 m/s north", "0.10 m/s north"]
    assert [list(v) for v in runs["plant.vehicle.current_ne.value"]][:3] == [[0.0, 0.0], [0.05, 0.0], [0.1, 0.0]]
    assert "controller.L.value" not in runs  # an unlabelled axis is its numbers already
    assert runs["controller.L"].dtype.kind == "i"
    (tmp_path / "smoke" / "campaign.json").unlink()  # a runs table alone: the numbers are no axis of their own
    from cosim.campaign.report import write_report

    assert "plant.vehicle.current_ne.value" not in write_report(tmp_path / "smoke").read_text()


def test_a_folder_of_a_shipped_name_does_not_hide_the_shipped_scenario_or_campaign(tmp_path, monkeypatch):
    from cosim.config.base import CAMPAIGN_PACKAGE, SCENARIO_PACKAGE, resolve_named_file
    from cosim.errors import ConfigError

    monkeypatch.chdir(tmp_path)
    (tmp_path / "docking").mkdir()  # e.g. left by `cosim run docking --out docking`
    (tmp_path / "smoke").mkdir()
    assert resolve_named_file("docking", SCENARIO_PACKAGE, "scenario").name == "docking.yaml"
    assert resolve_named_file("smoke", CAMPAIGN_PACKAGE, "campaign").name == "smoke.yaml"
    own = tmp_path / "mine"
    own.write_text("name: mine\n")
    assert resolve_named_file("mine", SCENARIO_PACKAGE, "scenario") == Path("mine")  # a bare name no file ships
    for given, says in (("./docking", "a folder, not a scenario file"), ("gone.yaml", "no such scenario file"),
                        ("dockin", "did you mean 'docking'?")):
        with pytest.raises(ConfigError, match=re.escape(says)):
            resolve_named_file(given, SCENARIO_PACKAGE, "scenario")


def test_a_bad_campaign_set_value_names_the_set_not_the_sweep_case():
    from cosim.campaign.spec import campaign_from_dict, load_campaign
    from cosim.errors import ConfigError

    with pytest.raises(ConfigError, match=re.escape("--set controller.kappa=true: controller.kappa: Input should be a valid number")):
        load_campaign("smoke", ["controller.kappa=true"])
    with pytest.raises(ConfigError, match=re.escape("sweep axis controller.L = x")):  # an axis's own value is the axis's
        campaign_from_dict({"name": "bad", "base": "docking", "sweep": {"axes": {"controller.L": [1, "x"]}}},
                           overrides=["controller.kappa=20"])
