"""``cosim fmu build|validate|simulate`` and ``cosim bench master``."""

from __future__ import annotations

import csv
import math
import zipfile

import pytest
from fmpy import read_model_description
from typer.testing import CliRunner

from cosim.bench.master import bench_master
from cosim.cli.app import app

runner = CliRunner()


def output_of(result) -> str:
    """stdout and stderr of a CliRunner result, whatever the Click version captures."""
    text = result.output or ""
    try:
        text += result.stderr or ""
    except ValueError:  # stderr not captured separately
        pass
    return text


def read_csv(path):
    with open(path, newline="") as handle:
        rows = list(csv.reader(handle))
    return rows[0], [[float(value) for value in row] for row in rows[1:]]


@pytest.mark.parametrize(("model", "version"), [("Vehicle3DOF", "2.0"), ("Thrusters4", "3.0")])
def test_simulate_writes_time_and_every_output(built_fmus, tmp_path, model, version):
    path = built_fmus[model][version]
    out = tmp_path / "results.csv"
    settings = ["--set", "u0=1", "--set", "substeps=2"] if model == "Vehicle3DOF" else ["--set", "cmd1=1"]
    result = runner.invoke(
        app, ["fmu", "simulate", str(path), "--stop-time", "1", "--step", "0.01", "--out", str(out), *settings]
    )
    assert result.exit_code == 0, output_of(result)
    header, rows = read_csv(out)
    outputs = [v.name for v in read_model_description(str(path)).modelVariables if v.causality == "output"]
    assert header == ["time", *outputs]
    assert len(rows) == 101
    assert rows[0][0] == 0.0 and rows[-1][0] == pytest.approx(1.0)
    last = dict(zip(header, rows[-1]))
    if model == "Vehicle3DOF":
        assert last["u"] == pytest.approx(math.exp(-3.0), rel=1e-6)  # u' = -3 u
    else:
        assert last["thrust1"] == pytest.approx(8.0, rel=1e-9)


def test_simulate_unknown_set_name_exits_2_naming_it(built_fmus, tmp_path):
    result = runner.invoke(
        app,
        ["fmu", "simulate", str(built_fmus["Vehicle3DOF"]["3.0"]), "--stop-time", "1", "--step", "0.01",
         "--out", str(tmp_path / "r.csv"), "--set", "psi_zero=0.5"],
    )
    assert result.exit_code == 2
    text = output_of(result)
    assert "psi_zero" in text and "psi0" in text
    assert "Traceback" not in text
    assert not (tmp_path / "r.csv").exists()


def test_simulate_step_not_dividing_stop_time_ends_with_a_short_step_as_fmpy(built_fmus, tmp_path):
    """The FMU can handle a variable step: the last step is shortened to the stop time (fmpy.simulate_fmu's rule)."""
    from fmpy import simulate_fmu

    path = built_fmus["Vehicle3DOF"]["2.0"]
    result = runner.invoke(
        app, ["fmu", "simulate", str(path), "--stop-time", "1", "--step", "0.03", "--out", str(tmp_path / "r.csv"),
              "--set", "u0=1"],
    )
    assert result.exit_code == 0, output_of(result)
    header, rows = read_csv(tmp_path / "r.csv")
    reference = simulate_fmu(str(path), stop_time=1, output_interval=0.03, start_values={"u0": 1})
    assert len(rows) == len(reference) == 35 and rows[-1][0] == 1.0 and rows[-2][0] == pytest.approx(0.99)
    for k, name in enumerate(header[1:], start=1):
        assert [row[k] for row in rows] == pytest.approx(list(reference[name]), abs=1e-12)


def test_simulate_missing_fmu_exits_2(tmp_path):
    result = runner.invoke(
        app, ["fmu", "simulate", str(tmp_path / "nope.fmu"), "--stop-time", "1", "--step", "0.1",
              "--out", str(tmp_path / "r.csv")],
    )
    assert result.exit_code == 2
    assert "nope.fmu" in output_of(result)


def test_validate_built_fmus_exits_0(built_fmus):
    result = runner.invoke(app, ["fmu", "validate"])
    assert result.exit_code == 0, output_of(result)
    paths = [str(path) for versions in built_fmus.values() for path in versions.values()]
    result = runner.invoke(app, ["fmu", "validate", *paths])
    assert result.exit_code == 0, output_of(result)
    assert output_of(result).count(": OK") == len(paths) == 8


def test_validate_reports_problems_and_exits_nonzero(built_fmus, tmp_path):
    broken = tmp_path / "Broken.fmu"
    with zipfile.ZipFile(built_fmus["Vehicle3DOF"]["3.0"]) as source, zipfile.ZipFile(broken, "w") as target:
        for item in source.infolist():
            data = source.read(item.filename)
            if item.filename == "modelDescription.xml":
                data = data.replace(b'description="Surge force" unit="N" start="0"', b'description="Surge force" unit="N"')
            target.writestr(item, data)
    result = runner.invoke(app, ["fmu", "validate", str(broken)])
    assert result.exit_code == 1
    assert "tau_X" in output_of(result) and "no start value" in output_of(result)


def test_build_into_a_folder(tmp_path):
    result = runner.invoke(app, ["fmu", "build", "--out", str(tmp_path)])
    assert result.exit_code == 0, output_of(result)
    names = sorted(path.name for path in tmp_path.glob("*.fmu"))
    assert names == sorted(f"{model}-fmi{v}.fmu" for model in ("FossenVehicle", "Thrusters4", "TypeFeedthrough", "Vehicle3DOF")
                           for v in (2, 3))
    stamps = {path.name: path.stat().st_mtime_ns for path in tmp_path.glob("*.fmu")}
    result = runner.invoke(app, ["fmu", "build", "--out", str(tmp_path)])  # up to date: not rebuilt
    assert result.exit_code == 0
    assert stamps == {path.name: path.stat().st_mtime_ns for path in tmp_path.glob("*.fmu")}


def test_bench_master_returns_figures(built_fmus):
    result = bench_master(built_fmus["Vehicle3DOF"]["2.0"], steps=20, repetitions=1)
    assert {"ratio", "ours_steps_per_s", "fmpy_steps_per_s"} <= set(result)
    assert result["ratio"] > 0


def test_bench_master_command_prints_a_ratio(built_fmus):
    result = runner.invoke(app, ["bench", "master", "--steps", "20", "--repetitions", "1", "--fmi-version", "3.0"])
    assert result.exit_code == 0, output_of(result)
    assert "ratio ours/fmpy" in output_of(result)
