"""``cosim fmu simulate`` takes what ``fmpy simulate`` users type (issue 23, E), run in process.

FMPy's list options (``--output-variables N E``, ``--start-values NAME VALUE ...``)
in any order, ``--step-size`` (FMPy's solver step, not the output interval),
``--fmi-logging`` (every FMI call), ``--debug-logging``, ``--validate``,
``--show-plot``, ``-h`` and upper-case placeholders in the help.
"""

from __future__ import annotations

import csv
import zipfile

import pytest
from typer.testing import CliRunner

from cosim.cli.app import app

RUNNER = CliRunner()


@pytest.fixture(scope="module")
def vehicle(built_fmus):
    return str(built_fmus["Vehicle3DOF"]["3.0"])


def simulate(*args: str):
    return RUNNER.invoke(app, ["fmu", "simulate", *args])


def header(path) -> list[str]:
    with open(path, newline="") as file:
        return next(csv.reader(file))


def test_output_variables_space_separated_and_start_values_in_any_order(vehicle, tmp_path):
    out = tmp_path / "a.csv"
    result = simulate(vehicle, "--start-values", "tau_X", "2", "--output-variables", "N", "E", "u",
                      "--stop-time", "0.2", "--output-file", str(out))
    assert result.exit_code == 0, result.output
    assert header(out) == ["time", "N", "E", "u"]
    with open(out, newline="") as file:
        last = list(csv.DictReader(file))[-1]
    assert float(last["u"]) > 0  # the start value tau_X = 2 pushed the vehicle forward
    again = simulate(vehicle, "--output-variables", "N", "--start-values", "tau_X", "2", "--output-variables=E",
                     "--stop-time", "0.2", "--output-file", str(tmp_path / "b.csv"))
    assert again.exit_code == 0, again.output
    assert header(tmp_path / "b.csv") == ["time", "N", "E"]


@pytest.mark.parametrize("tokens, expected", [
    (["--output-variables"], "--output-variables: expected one or more variable names"),
    (["--start-values", "tau_X"], "--start-values: expected NAME VALUE pairs"),
    (["stray"], "unknown option or argument 'stray'"),
])
def test_a_malformed_list_option_is_a_one_line_error(vehicle, tokens, expected):
    result = simulate(vehicle, *tokens)
    assert result.exit_code == 2 and expected in result.output, result.output


def test_step_size_is_fmpys_solver_step_and_never_the_output_interval(vehicle, tmp_path):
    out = tmp_path / "s.csv"
    result = simulate(vehicle, "--step-size", "0.01", "--stop-time", "0.5", "--output-interval", "0.1",
                      "--output-file", str(out))
    assert result.exit_code == 0 and "--step-size 0.01 ignored" in result.output
    with open(out, newline="") as file:
        assert len(list(csv.reader(file))) == 1 + 6  # 0, 0.1, ..., 0.5: the output interval alone sets the rows
    old = simulate(vehicle, "--step", "0.25", "--stop-time", "0.5", "--output-file", str(tmp_path / "o.csv"))
    assert old.exit_code == 0 and "--step is --output-interval" in old.output


def test_fmi_logging_prints_every_fmi_call(vehicle):
    result = simulate(vehicle, "--fmi-logging", "--stop-time", "0.1", "--isolation", "in_process")
    assert result.exit_code == 0, result.output
    assert "[FMI] fmi3InstantiateCoSimulation(" in result.output and "[FMI] fmi3DoStep(" in result.output


def test_validate_refuses_a_broken_model_description_before_simulating(vehicle, tmp_path):
    broken = tmp_path / "broken.fmu"
    with zipfile.ZipFile(vehicle) as source, zipfile.ZipFile(broken, "w") as target:
        for item in source.infolist():
            data = source.read(item)
            if item.filename == "modelDescription.xml":  # the same value reference twice: FMPy's validator says so
                data = data.replace(b'valueReference="2"', b'valueReference="1"', 1)
            target.writestr(item, data)
    result = simulate(str(broken), "--validate", "--stop-time", "0.1")
    assert result.exit_code == 2 and "the FMU is not valid" in result.output, result.output
    assert simulate(vehicle, "--validate", "--stop-time", "0.1").exit_code == 0


def test_show_plot_without_a_display_saves_the_figure(vehicle, tmp_path):
    out = tmp_path / "p.csv"
    result = simulate(vehicle, "--show-plot", "--stop-time", "0.1", "--output-file", str(out))
    assert result.exit_code == 0 and (tmp_path / "p.png").stat().st_size > 0, result.output


def test_short_help_and_upper_case_placeholders():
    result = RUNNER.invoke(app, ["fmu", "simulate", "-h"])
    assert result.exit_code == 0
    for placeholder in ("FMU_OR_SSP", "START_TIME", "STOP_TIME", "OUTPUT_INTERVAL", "OUTPUT_FILE", "STEP_SIZE",
                        "--output-variables NAME [NAME ...]", "--start-values NAME VALUE"):
        assert placeholder in " ".join(result.output.split()), placeholder
