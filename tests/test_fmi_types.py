"""Every FMI variable type: the FMU layer, typed connections, and ``cosim fmu simulate`` against ``fmpy.simulate_fmu``."""

from __future__ import annotations

import csv
import math
import zipfile

import numpy as np
import pytest
from fmpy import simulate_fmu
from fmpy.util import read_csv
from typer.testing import CliRunner

from cosim.cli.app import app
from cosim.clock import to_ns
from cosim.errors import ConfigError, FMUError
from cosim.fmi.fmu import FMUInstance
from cosim.fmi.master import FixedStepAlgorithm, System
from cosim.fmi.simulate import SimulationOptions, read_input_file, simulate, write_csv

runner = CliRunner()
VERSIONS = ("2.0", "3.0")
#: The co-simulation FMUs of the test set (all built from fmus/, none vendored).
MODELS = ("TypeFeedthrough", "Vehicle3DOF", "Thrusters4", "FossenVehicle")
STRING_OUTPUT, BINARY_OUTPUT = 10002, 11002  # value references (fmus/typefeedthrough/config.h)

SCALAR_INPUTS = """\
"time","Float64_continuous_input","Float64_discrete_input","Int32_input","Boolean_input","Enumeration_input"
0.25,0.0,1.5,-3,0,1
0.4,2.0,1.5,-3,0,1
0.4,5.0,2.5,100,1,3
0.5123,1.0,2.5,100,1,3
0.6153,1.0,-7.25,2147483647,0,2
1.25,3.0,-7.25,7,0,2
"""
FMI3_INPUTS = """\
"time","Float64_continuous_input","Float64_discrete_input","Int8_input","UInt64_input","Boolean_input","Enumeration_input","Float32_continuous_input","UInt16_input"
0.25,0.0,1.5,-3,7,0,1,0.1,65535
0.4,2.0,1.5,-3,7,0,1,0.3,65535
0.4,5.0,2.5,100,9,1,3,0.7,3
0.5123,1.0,2.5,100,9,1,3,0.2,3
0.6153,1.0,-7.25,120,11,0,2,0.2,0
1.25,3.0,-7.25,120,11,0,2,0.9,0
"""
ARRAY_INPUTS = """\
"time","Float64_array_input","Int8_input"
0.25,1 2 3,-3
0.4,1 2 3,-3
0.4,4 5 6,100
0.8,-1 0 1,120
"""


def assert_equal_to_fmpy(ours, reference) -> None:
    """Same rows at the same times; floats to 1e-12, integers and Booleans exactly (every column FMPy records)."""
    assert len(ours.times_s) == len(reference)
    np.testing.assert_allclose(ours.times_s, reference["time"], rtol=0, atol=1e-12)
    assert [n for n in ours.names if n in reference.dtype.names] == list(reference.dtype.names[1:])
    for name in reference.dtype.names[1:]:
        expected, actual = reference[name], np.asarray(ours.columns[name])
        assert actual.shape == expected.shape, name
        if np.issubdtype(expected.dtype, np.floating):
            np.testing.assert_allclose(actual, expected, rtol=0, atol=1e-12, err_msg=name)
        else:
            assert actual.dtype == expected.dtype or (actual.dtype.kind in "iub" and expected.dtype.kind in "iub"), name
            np.testing.assert_array_equal(actual, expected, err_msg=name)


@pytest.mark.parametrize("version", VERSIONS)
@pytest.mark.parametrize("model", MODELS)
def test_simulate_defaults_equal_fmpy_on_every_output(built_fmus, model, version):
    """No option: both take the DefaultExperiment (TypeFeedthrough starts at 0.25 s) and FMPy's output interval."""
    path = built_fmus[model][version]
    ours = simulate(path)
    reference = simulate_fmu(str(path))
    assert ours.error is None
    assert_equal_to_fmpy(ours, reference)
    if model == "TypeFeedthrough":
        assert ours.times_s[0] == 0.25 and ours.times_s[-1] == pytest.approx(1.25)


@pytest.mark.parametrize(("version", "text"), [("2.0", SCALAR_INPUTS), ("3.0", FMI3_INPUTS), ("3.0", ARRAY_INPUTS)],
                         ids=["fmi2-scalars", "fmi3-scalars", "fmi3-array"])
def test_input_file_and_start_values_equal_fmpy(built_fmus, tmp_path, version, text):
    """Interpolated and held inputs, a jump at 0.4 s, a discrete change off the grid (0.6153 s), start values."""
    csv = tmp_path / "inputs.csv"
    csv.write_text(text)
    path = built_fmus["TypeFeedthrough"][version]
    start = {"Int32_parameter": 5, "Float64_parameter": "0.125", "Boolean_parameter": "false",
             "Enumeration_parameter": 3}
    if version == "3.0":
        start.update({"Int8_parameter": -7, "UInt64_parameter": 18446744073709551615, "Float32_parameter": 0.75})
    ours = simulate(path, SimulationOptions(stop_time=0.7, output_interval=0.01, start_values=start, input_file=csv))
    reference = simulate_fmu(str(path), stop_time=0.7, output_interval=0.01, start_values=start, input=read_csv(csv))
    assert_equal_to_fmpy(ours, reference)
    if text is not ARRAY_INPUTS:
        assert 0.6153 in np.round(ours.times_s, 12)  # the input event is a communication point, as in FMPy


@pytest.mark.parametrize("version", VERSIONS)
def test_strings_and_binaries_equal_what_fmpy_reads(built_fmus, version):
    """FMPy does not record String / Binary: read them from its own FMU object after every step."""
    path = built_fmus["TypeFeedthrough"][version]
    seen = []

    def read(time, recorder):
        fmu = recorder.fmu
        text = fmu.getString([STRING_OUTPUT])[0]  # FMPy's FMI 2.0 getString returns the bytes
        seen.append((text.decode() if isinstance(text, bytes) else text,
                     fmu.getBinary([BINARY_OUTPUT])[0] if version == "3.0" else None))
        return True

    start = {"String_parameter": "x, \"y\" ", "String_input": "é"}
    if version == "3.0":
        start["Binary_input"] = "00ff10"
    simulate_fmu(str(path), stop_time=0.3, start_values=start, step_finished=read)
    ours = simulate(path, SimulationOptions(stop_time=0.3, start_values=start))
    assert ours.columns["String_output"][0] == 'x, "y" é#0'
    assert ours.columns["String_output"][1:] == [s for s, _ in seen]
    if version == "3.0":
        assert ours.columns["Binary_output"][0] == bytes.fromhex("cafe00ff10") + b"\x00"
        assert ours.columns["Binary_output"][1:] == [b for _, b in seen]


def test_output_variables_start_time_and_a_short_last_step_follow_fmpy(built_fmus):
    path = built_fmus["TypeFeedthrough"]["3.0"]
    options = dict(start_time=0.1, stop_time=0.35, output_interval=0.03)
    names = ["steps", "Float64_integral", "Int16_output"]
    ours = simulate(path, SimulationOptions(**options, output_variables=names, start_values={"Float64_continuous_input": 2}))
    reference = simulate_fmu(str(path), **options, output=names, start_values={"Float64_continuous_input": 2})
    assert ours.names == ["Float64_integral", "Int16_output", "steps"]  # FMPy's order: by type
    assert_equal_to_fmpy(ours, reference)
    assert ours.times_s[-1] == pytest.approx(0.35) and ours.columns["Float64_integral"][-1] == pytest.approx(0.5)


@pytest.mark.parametrize("version", VERSIONS)
def test_get_and_set_every_type_round_trip(built_fmus, version):
    with FMUInstance(built_fmus["TypeFeedthrough"][version]) as fmu:
        values = {"Float64_parameter": 1.25, "Int32_parameter": -4, "Boolean_parameter": False,
                  "String_parameter": "abc", "Enumeration_parameter": 3}
        if version == "3.0":
            values.update({"Float32_parameter": 0.5, "Int8_parameter": -128, "UInt8_parameter": 255,
                           "Int16_parameter": -32768, "UInt16_parameter": 65535, "UInt32_parameter": 4294967295,
                           "Int64_parameter": -(2**63), "UInt64_parameter": 2**64 - 1,
                           "Binary_parameter": b"\x00\x01", "Float64_array_input": [1.5, 2.5, 3.5]})
        fmu.set_parameters(values)
        for name, value in values.items():
            got = fmu.get(name)
            assert (got.tolist() if isinstance(got, np.ndarray) else got) == value, name
        assert fmu.variable_type("Boolean_output").c_type.__name__ == ("c_int" if version == "2.0" else "c_bool")
        fmu.setup(to_ns(0.25))
        for k in range(2):
            fmu.do_step(to_ns(0.25 + 0.01 * k), to_ns(0.01))
        assert fmu.get("steps") == 2
        assert fmu.get("String_output") == "abc#2"
        if version == "3.0":
            assert fmu.shape("Int32_matrix_output") == (2, 3) and fmu.shape("Float32_sized_output") == (3,)
            np.testing.assert_array_equal(fmu.get("Float64_array_output"), [1.5 + 2.5, 2.5 + 5.0, 3.5 + 7.5])
            assert fmu.get("Int8_output") == 0  # -128 * 2 wraps around to 0 in Int8
            assert fmu.get("UInt8_output") == 254  # 255 * 2 mod 256
            assert fmu.get("Binary_output") == b"\x00\x01\x02"


def test_bad_values_and_mixed_blocks_are_named(built_fmus):
    with FMUInstance(built_fmus["TypeFeedthrough"]["3.0"], "ft") as fmu:
        for name, value in [("Int8_parameter", 128), ("UInt8_parameter", -1), ("Int32_parameter", 1.5),
                            ("Boolean_parameter", "yes"), ("Binary_parameter", "zz"), ("Float64_array_input", "1 2")]:
            with pytest.raises(FMUError, match=name):
                fmu.set(name, value)
        with pytest.raises(FMUError, match="one block holds variables of one type"):
            fmu.block(["Int8_output", "Int16_output"])
        with pytest.raises(FMUError, match="cannot be given a start value"):
            fmu.set_parameters({"steps": 3})
        with pytest.raises(FMUError, match="n_sized.*no configuration mode"):
            fmu.set("n_sized", 4)
        with pytest.raises(FMUError, match="not Float64/Real"):
            fmu.real_block(["Int8_output"])


def feedthrough_pair(built_fmus, first="3.0", second="3.0") -> System:
    system = System(FixedStepAlgorithm(to_ns(0.01)))
    system.add_fmu("a", built_fmus["TypeFeedthrough"][first], to_ns(0.01),
                   {"Int32_input": 7, "String_parameter": "A:", "Float64_continuous_input": 1.5})
    system.add_fmu("b", built_fmus["TypeFeedthrough"][second], to_ns(0.01), {"String_parameter": "B:"})
    return system


@pytest.mark.parametrize(("first", "second"), [("3.0", "3.0"), ("2.0", "3.0"), ("3.0", "2.0")])
def test_connections_of_every_type_carry_the_values(built_fmus, first, second):
    """Int32 -> Float64 (Integer to Real), Boolean across FMI versions (int and bool), String, Enumeration;
    FMI 3.0 also Float32 -> Float64, Binary, arrays."""
    with feedthrough_pair(built_fmus, first, second) as system:
        pairs = [("Int32_output", "Float64_discrete_input"), ("Boolean_output", "Boolean_input"),
                 ("String_output", "String_input"), ("Enumeration_output", "Enumeration_input"),
                 ("Float64_integral", "Float64_continuous_input")]
        if first == second == "3.0":
            pairs += [("Binary_output", "Binary_input"), ("Float64_array_output", "Float64_array_input"),
                      ("UInt8_output", "Float32_continuous_input"), ("Int32_matrix_output", "Int32_matrix_input")]
        for source, destination in pairs:
            system.connect(f"a.{source} -> b.{destination}")
        system.setup(to_ns(0.25))
        system.advance(to_ns(0.03))
        a = system.value_reader([f"a.{s}" for s, _ in pairs]).read()
        b_inputs = system.value_reader([f"b.{d}" for _, d in pairs]).read()
        for (source, destination), sent, received in zip(pairs, a, b_inputs):
            if isinstance(sent, np.ndarray):
                np.testing.assert_array_equal(received, sent, err_msg=destination)
            else:
                assert received == sent, (source, destination)  # Gauss-Seidel: a stepped before b
        assert system.value_reader(["b.String_output"]).read() == ["B:A:#3#3"]


@pytest.mark.parametrize(("source", "destination", "expected"), [
    ("Float64_continuous_output", "Int32_input", "cannot connect Float64 to Int32"),
    ("Boolean_output", "Float64_continuous_input", "cannot connect Boolean to Float64"),
    ("String_output", "Binary_input", "cannot connect String to Binary"),
    ("Enumeration_output", "Int32_input", "cannot connect Enumeration to Int32"),
    ("Float64_continuous_output", "Float32_continuous_input", "cannot connect Float64 to Float32"),
    ("Float64_array_output", "Float64_continuous_input", r"cannot connect shape \(3,\) to shape scalar"),
])
def test_incompatible_connections_are_refused_naming_both_types(built_fmus, source, destination, expected):
    with feedthrough_pair(built_fmus) as system:
        with pytest.raises(ConfigError, match=rf"a\.{source} -> b\.{destination}: {expected}"):
            system.connect(f"a.{source}", f"b.{destination}")


def test_fmu_error_mid_run_keeps_the_rows_and_the_cli_writes_them(built_fmus, tmp_path):
    path = built_fmus["TypeFeedthrough"]["2.0"]
    result = simulate(path, SimulationOptions(stop_time=0.5, output_interval=0.01, start_values={"fail_time": 0.3051}))
    assert "fail_time reached" in result.error and "t = 0.31" in result.error
    assert len(result.times_s) == 7 and result.times_s[-1] == pytest.approx(0.31)  # 0.25 .. 0.31
    out = tmp_path / "partial.csv"
    cli = runner.invoke(app, ["fmu", "simulate", str(path), "--stop-time", "0.5", "--output-interval", "0.01",
                              "--start-values", "fail_time", "0.3051", "--output-file", str(out)])
    assert cli.exit_code == 1 and "fail_time reached" in cli.output
    with open(out, newline="") as handle:
        rows = list(csv.reader(handle))
    assert rows[0][:2] == ["time", "Float64_continuous_output"] and len(rows) == 1 + 7
    assert rows[-1][rows[0].index("String_output")] == "label:#6"


def test_written_csv_reads_back_with_fmpy_and_as_an_input_file(built_fmus, tmp_path):
    numbers = ["Float64_continuous_output", "Float64_integral", "Int32_output", "Enumeration_output", "Boolean_output"]
    result = simulate(built_fmus["TypeFeedthrough"]["2.0"], SimulationOptions(stop_time=0.3, output_variables=numbers))
    out = write_csv(tmp_path / "result.csv", result)
    by_fmpy = read_csv(out)
    for name in numbers:
        np.testing.assert_array_equal(by_fmpy[name], np.asarray(result.columns[name]).astype(float))
    assert read_input_file(out)["Boolean_output"].tolist() == [float(b) for b in result.columns["Boolean_output"]]


def test_cli_simulate_takes_fmpy_options_and_todays_aliases(built_fmus, tmp_path):
    path = str(built_fmus["TypeFeedthrough"]["3.0"])
    new, old = tmp_path / "new.csv", tmp_path / "old.csv"
    first = runner.invoke(app, ["fmu", "simulate", path, "--start-time", "0", "--stop-time", "0.1", "--output-interval",
                                "0.02", "--output-file", str(new), "--start-values", "Int8_parameter", "-3",
                                "Float64_array_input", "1 2 3", "--output-variables", "Int8_output,steps"])
    second = runner.invoke(app, ["fmu", "simulate", path, "--start-time", "0", "--stop-time", "0.1", "--step", "0.02",
                                 "--out", str(old), "--set", "Int8_parameter=-3", "--set", "Float64_array_input=1 2 3",
                                 "--output-variables", "Int8_output", "--output-variables", "steps"])
    assert first.exit_code == 0 and second.exit_code == 0, first.output + second.output
    assert new.read_text() == old.read_text()
    assert new.read_text().splitlines()[0] == '"time","Int8_output","steps"'
    assert new.read_text().splitlines()[-1] == "0.1,-15,5"


@pytest.mark.parametrize(("arguments", "expected"), [
    (["--start-values", "Int8_parameter"], "NAME VALUE pairs"),
    (["--start-values", "Int8_paramter", "1"], "did you mean 'Int8_parameter'"),
    (["--output-variables", "stepz"], "did you mean 'steps'"),
    (["--stop-time", "0.1", "--start-time", "0.2"], "before the start time"),
    (["--output-interval", "0"], "at least 1 ns"),
    (["--method", "newton"], "master method"),
    (["--relative-tolerance", "-1e-6"], "--relative-tolerance: must be a positive number"),
    (["--stoptime", "1"], "unknown option"),
])
def test_cli_simulate_bad_options_exit_2_naming_them(built_fmus, tmp_path, arguments, expected):
    result = runner.invoke(app, ["fmu", "simulate", str(built_fmus["TypeFeedthrough"]["3.0"]), *arguments,
                                 "--output-file", str(tmp_path / "x.csv")])
    assert result.exit_code == 2, result.output
    assert expected in result.output and "Traceback" not in result.output
    assert not (tmp_path / "x.csv").exists()


@pytest.mark.parametrize(("text", "expected"), [
    ('"t","x"\n0,1\n', "first column must be 'time'"),
    ('"time","Int8_input"\n0,1\n0.1,abc\n', "line 3: not a number"),
    ('"time","Int8_input"\n0,1\n0.1\n', "line 3: 1 values for 2 columns"),
    ('"time","String_input"\n0,1\n1,2\n', "numbers only"),
    ('"time","Int8_input"\n0.2,1\n0.1,2\n', "must not decrease"),
])
def test_bad_input_files_are_refused_before_anything_runs(built_fmus, tmp_path, text, expected):
    csv = tmp_path / "in.csv"
    csv.write_text(text)
    with pytest.raises(ConfigError, match=expected):
        simulate(built_fmus["TypeFeedthrough"]["3.0"], SimulationOptions(input_file=csv))


def test_broken_files_are_named(built_fmus, tmp_path, corrupted):
    not_zip = tmp_path / "notes.fmu"
    not_zip.write_text("not an archive")
    with pytest.raises(FMUError, match=r"notes\.fmu: not an FMU \(not a zip archive\)"):
        FMUInstance(not_zip)
    with pytest.raises(FMUError, match=r"corrupt\.fmu: corrupt FMU archive"):
        FMUInstance(corrupted(built_fmus["Vehicle3DOF"]["2.0"], "modelDescription.xml"))
    empty = tmp_path / "empty.fmu"
    with zipfile.ZipFile(empty, "w") as archive:
        archive.writestr("readme.txt", "hello")
    with pytest.raises(FMUError, match="no modelDescription.xml"):
        simulate(empty)


def test_cli_info_lists_types_causalities_and_shapes(built_fmus):
    result = runner.invoke(app, ["fmu", "info", str(built_fmus["TypeFeedthrough"]["3.0"])])
    assert result.exit_code == 0, result.output
    text = result.output
    assert "FMI Version        3.0" in text and "Start Time         0.25" in text
    line = next(row for row in text.splitlines() if row.strip().startswith("Int32_matrix_input"))
    assert "Int32" in line and "input" in line and "2x3" in line
    assert any("Enumeration (Option)" in row for row in text.splitlines())
    only_inputs = runner.invoke(app, ["fmu", "info", str(built_fmus["Vehicle3DOF"]["2.0"]), "--causality", "input"])
    assert "tau_X" in only_inputs.output and "m11" not in only_inputs.output
    missing = runner.invoke(app, ["fmu", "info", "nowhere.fmu"])
    assert missing.exit_code == 2 and "nowhere.fmu" in missing.output


def test_time_is_exact_on_the_integer_clock(built_fmus):
    """0.1 s steps land on exact ns: the last row is the stop time, not 0.1 * k accumulated."""
    result = simulate(built_fmus["Vehicle3DOF"]["3.0"], SimulationOptions(stop_time=1.0, output_interval=0.1))
    assert result.times_s[-1] == 1.0 and math.isclose(result.times_s[3], 0.3)
