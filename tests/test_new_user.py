"""What a careful new user met (issue 23, E): a typo that listed nothing, progress that a log never saw, Dask's line."""

from __future__ import annotations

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
