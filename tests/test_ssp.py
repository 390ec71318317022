"""SSP in and out: ``cosim fmu export-ssp``, ``fmpy.ssp`` reading and simulating it, our master running SSPs, bad SSPs."""

from __future__ import annotations

import math
import zipfile

import numpy as np
import pytest
from fmpy.ssp.simulation import simulate_ssp
from fmpy.ssp.ssd import read_ssd, read_ssv
from typer.testing import CliRunner

from controllers.model import STATE_NAMES
from cosim.cli.app import app
from cosim.clock import to_ns
from cosim.config.scenario import load_scenario
from cosim.errors import ConfigError
from cosim.fmi.master import JACOBI, FixedStepAlgorithm, System, TimeSeriesRecorder
from cosim.fmi.simulate import SimulationOptions, simulate
from cosim.fmi.ssp import ComponentSpec, read_ssp, write_ssp
from cosim.plant.models import export_vehicle_ssp

runner = CliRunner()
STEP = 2.0**-7  # exact in binary: FMPy's float clock and ours meet exactly
PARAMETERS = "resources/VehicleSystem.ssv"


@pytest.fixture(scope="module")
def vehicle_ssp(tmp_path_factory, built_fmus):
    out = tmp_path_factory.mktemp("ssp") / "vehicle.ssp"
    result = runner.invoke(app, ["fmu", "export-ssp", str(out), "--scenario", "docking", "--vehicle", "v2"])
    assert result.exit_code == 0, result.output
    return out


def commands(t: float) -> list[float]:
    return [0.6 * math.sin(1.3 * t + i) + (0.2 if i % 2 else -0.1) for i in range(1, 5)]


def test_export_is_read_by_fmpy_with_the_scenario_parameters(vehicle_ssp):
    ssd = read_ssd(str(vehicle_ssp), validate=True)
    assert [c.name for c in ssd.system.elements] == ["Thrusters", "Vehicle"]
    assert [c.name for c in ssd.system.connectors] == ["cmd1", "cmd2", "cmd3", "cmd4", *STATE_NAMES]
    assert len(ssd.system.connections) == 4 + 3 + 6
    values = {p.name: p.value for p in read_ssv(str(vehicle_ssp), resource=PARAMETERS).parameters}
    x0 = load_scenario("docking").vehicles[1].x0
    assert [float(values[f"Vehicle.{s}0"]) for s in STATE_NAMES] == list(x0)
    assert float(values["Thrusters.time_constant"]) == 0.03 and values["Vehicle.substeps"] == "1"


def test_fmpy_simulate_ssp_reproduces_our_jacobi_master(vehicle_ssp):
    """Alignment for FMPy's conventions (DESIGN section 9): FMPy's connectors start at 0.0 and a system input
    reaches its component one step late, so we give the thrusters ``cmd(t - h)`` (0 at t = 0); FMPy stamps a row
    with the time at the start of the step, so its row k is our state at (k + 1) h."""
    stop = 2.0
    inputs = {f"cmd{i + 1}": (lambda t, i=i: commands(t)[i]) for i in range(4)}
    reference = simulate_ssp(str(vehicle_ssp), stop_time=stop, step_size=STEP, input=inputs,
                             parameter_set=read_ssv(str(vehicle_ssp), resource=PARAMETERS))
    with read_ssp(vehicle_ssp) as ssp, System(FixedStepAlgorithm(to_ns(STEP), JACOBI)) as system:
        ssp.add_to(system, to_ns(STEP))
        system.setup(0)
        recorder = TimeSeriesRecorder(system, [ssp.outputs[s] for s in STATE_NAMES])
        system.add_observer(recorder)
        writer = system.input_writer([ssp.inputs[f"cmd{i}"][0] for i in range(1, 5)])
        for k in range(round(stop / STEP)):
            writer.write(commands((k - 1) * STEP) if k else [0.0] * 4)
            system.step()
        ours = recorder.as_array()
    assert len(reference) == len(ours) == 256
    np.testing.assert_allclose(ours[:, 0], reference["time"] + STEP, rtol=0, atol=1e-12)
    for j, state in enumerate(STATE_NAMES):
        np.testing.assert_allclose(ours[:, 1 + j], reference[state], rtol=0, atol=1e-9, err_msg=state)
    assert np.ptp(ours[:, 1]) > 0.05 and np.ptp(ours[:, 3]) > 0.01  # it moves and turns


def test_cosim_fmu_simulate_runs_the_ssp_through_our_master(vehicle_ssp, tmp_path):
    """Constant commands from an input file. Jacobi gives the vehicle the thrusters' tau one step later than
    Gauss-Seidel does; starting at rest (a first step with zero tau changes nothing), Jacobi is Gauss-Seidel
    delayed by exactly one step."""
    csv = tmp_path / "cmd.csv"
    csv.write_text('"time","cmd1","cmd2","cmd3","cmd4"\n0,0.5,0.5,0.5,0.5\n1,0.5,0.5,0.5,0.5\n')
    results = {method: simulate(vehicle_ssp, SimulationOptions(stop_time=1.0, output_interval=0.01, input_file=csv,
                                                                method=method)) for method in ("jacobi", "gauss-seidel")}
    jacobi = results["jacobi"]
    assert jacobi.names[:6] == list(STATE_NAMES) and "Thrusters.tau_X" in jacobi.names
    assert jacobi.columns["N"][0] == load_scenario("docking").vehicles[1].x0[0]  # exported for v2
    surge = np.asarray(jacobi.columns["Vehicle.u"])
    assert surge[-1] > 0.3 and np.all(np.diff(surge) >= 0)  # four thrusters forward: surge builds up
    for state in STATE_NAMES:
        gauss_seidel = np.asarray(results["gauss-seidel"].columns[state])
        np.testing.assert_allclose(gauss_seidel[:-1], np.asarray(jacobi.columns[state])[1:], rtol=0, atol=1e-12)


def feedthrough_ssp(tmp_path, built_fmus, edit=None, parameters=None, name="bad.ssp"):
    """Two TypeFeedthrough components A -> B (Int32 -> Float64 and String -> String); ``edit`` rewrites the SSD."""
    fmu = built_fmus["TypeFeedthrough"]["3.0"]
    components = (ComponentSpec("A", fmu, (("Int32_output", "output", "Integer", None),
                                           ("String_output", "output", "String", None))),
                  ComponentSpec("B", fmu, (("Float64_discrete_input", "input", "Real", None),
                                           ("String_input", "input", "String", None),
                                           ("Boolean_input", "input", "Boolean", None))))
    connections = [("A.Int32_output", "B.Float64_discrete_input"), ("A.String_output", "B.String_input"),
                   ("B.Float64_discrete_output", "y")]
    out = write_ssp(tmp_path / name, "Pair", components, [("y", "output", "Real", None)], connections,
                    parameters if parameters is not None else {"A.Int32_parameter": 4, "B.String_parameter": "b:"})
    if edit is not None:
        with zipfile.ZipFile(out) as archive:
            members = {n: archive.read(n) for n in archive.namelist()}
        members = edit(members)
        with zipfile.ZipFile(out, "w") as archive:
            for member, data in members.items():
                archive.writestr(member, data)
    return out


def replace_in(member: str, old: str, new: str):
    def edit(members):
        text = members[member].decode()
        assert old in text
        members[member] = text.replace(old, new).encode()
        return members
    return edit


def test_connector_not_declared_is_an_error_until_declared(built_fmus, tmp_path):
    """B.Float64_discrete_output is connected but not declared: an unknown connector, named."""
    with pytest.raises(ConfigError, match=r"connection B\.Float64_discrete_output -> Pair\.y: component 'B' has no "
                                          r"connector 'Float64_discrete_output'"):
        read_ssp(feedthrough_ssp(tmp_path, built_fmus))


def declare_b_output(members):
    return replace_in("SystemStructure.ssd", '<ssd:Connector name="Boolean_input" kind="input"><ssc:Boolean/></ssd:Connector>',
                      '<ssd:Connector name="Boolean_input" kind="input"><ssc:Boolean/></ssd:Connector>'
                      '<ssd:Connector name="Float64_discrete_output" kind="output"><ssc:Real/></ssd:Connector>')(members)


def test_inline_and_component_bindings_with_a_prefix_apply(built_fmus, tmp_path):
    """Parameters from the .ssv (system level), inline on a component, with a prefix; Integer -> Real connection."""
    inline = ('<ssd:ParameterBindings><ssd:ParameterBinding prefix="Float64_"><ssd:ParameterValues>'
              '<ssv:ParameterSet version="1.0" name="inline"><ssv:Parameters>'
              '<ssv:Parameter name="parameter"><ssv:Real value="0.25"/></ssv:Parameter>'
              '</ssv:Parameters></ssv:ParameterSet></ssd:ParameterValues></ssd:ParameterBinding></ssd:ParameterBindings>')

    declared = '<ssd:Connector name="Float64_discrete_output" kind="output"><ssc:Real/></ssd:Connector>'

    def edit(members):
        members = declare_b_output(members)
        return replace_in("SystemStructure.ssd", f"{declared}\n        </ssd:Connectors>",
                          f"{declared}\n        </ssd:Connectors>{inline}")(members)

    path = feedthrough_ssp(tmp_path, built_fmus, edit)
    with read_ssp(path) as ssp:
        assert ssp.components["A"].parameters == {"Int32_parameter": 4}
        assert ssp.components["B"].parameters == {"String_parameter": "b:", "Float64_parameter": 0.25}
    result = simulate(path, SimulationOptions(start_time=0, stop_time=0.03, output_interval=0.01,
                                              output_variables=["y", "B.String_output"]))
    # Gauss-Seidel: B sees A's Int32_output = 4 k after A's step k; y = that + 0.25 k.
    assert result.columns["y"].tolist() == [0.0, 4.25, 8.5, 12.75]
    assert result.columns["B.String_output"][-1] == "b:label:#3#3"


@pytest.mark.parametrize(("edit", "expected"), [
    (replace_in("SystemStructure.ssd", 'startElement="A" startConnector="String_output" endElement="B" '
                'endConnector="String_input"', 'startElement="A" startConnector="String_output" endElement="B" '
                'endConnector="Boolean_input"'),
     r"connection A\.String_output -> B\.Boolean_input: cannot connect String to Boolean"),
    (replace_in("SystemStructure.ssd", 'endConnector="String_input"', 'endConnector="String_inpt"'),
     r"component 'B' has no connector 'String_inpt'; did you mean 'String_input'"),
    (replace_in("SystemStructure.ssd", 'startElement="A" startConnector="Int32_output"',
                'startElement="C" startConnector="Int32_output"'), r"no element 'C' \(components: A, B\)"),
    (replace_in("resources/Pair.ssv", '<ssv:Integer value="4"/>', '<ssv:Integer value="four"/>'),
     r"resources/Pair\.ssv: parameter 'A\.Int32_parameter': 'four' is not a valid Integer"),
    (replace_in("resources/Pair.ssv", 'name="A.Int32_parameter"', 'name="A.Int32_paramter"'),
     r"parameter 'A\.Int32_paramter'.*no variable 'Int32_paramter'; did you mean 'Int32_parameter'"),
    (replace_in("SystemStructure.ssd", '<ssd:Connector name="Int32_output" kind="output"><ssc:Integer/>',
                '<ssd:Connector name="Int32_output" kind="output"><ssc:Real/>'),
     r"connector 'Int32_output': declared Real, but the FMU's variable is of type Int32"),
    (replace_in("SystemStructure.ssd", '<ssd:Connector name="String_input" kind="input">',
                '<ssd:Connector name="String_input" kind="output">'),
     r"connector 'String_input'.*kind 'output' needs a variable of causality output"),
    (replace_in("SystemStructure.ssd", 'source="resources/TypeFeedthrough-fmi3.fmu">',
                'source="resources/Missing.fmu">'), r"source 'resources/Missing\.fmu' is not in the archive"),
    (replace_in("SystemStructure.ssd", '</ssd:Elements>', '<ssd:System name="Inner"/></ssd:Elements>'),
     "nested systems and signal dictionaries are not supported"),
    (replace_in("SystemStructure.ssd", 'version="1.0" name="Pair"', 'version="1.0" nam="Pair"'), "Failed to validate"),
], ids=["incompatible-types", "unknown-connector", "unknown-element", "unparsable-ssv-value", "unknown-parameter",
        "connector-type", "connector-kind", "missing-source", "nested-system", "schema"])
def test_bad_ssps_are_refused_before_anything_runs(built_fmus, tmp_path, edit, expected):
    def both(members):
        return edit(declare_b_output(members))

    path = feedthrough_ssp(tmp_path, built_fmus, both)
    with pytest.raises(ConfigError, match=expected):
        read_ssp(path)
    result = runner.invoke(app, ["fmu", "simulate", str(path), "--output-file", str(tmp_path / "x.csv")])
    assert result.exit_code == 2 and "bad.ssp" in result.output
    assert not (tmp_path / "x.csv").exists()


def test_not_an_ssp_and_a_corrupt_archive_are_named(tmp_path, vehicle_ssp, corrupted):
    text = tmp_path / "plain.ssp"
    text.write_text("hello")
    with pytest.raises(ConfigError, match=r"plain\.ssp: not an SSP \(not a zip archive\)"):
        read_ssp(text)
    no_ssd = tmp_path / "nossd.ssp"
    with zipfile.ZipFile(no_ssd, "w") as archive:
        archive.writestr("readme.txt", "x")
    with pytest.raises(ConfigError, match="no SystemStructure.ssd"):
        read_ssp(no_ssd)
    with pytest.raises(ConfigError, match=r"corrupt\.ssp: corrupt SSP archive"):
        read_ssp(corrupted(vehicle_ssp, "SystemStructure.ssd"))


def test_export_bad_arguments_exit_2(tmp_path):
    for arguments, expected in ((["x.fmu"], "must end in .ssp"), ([str(tmp_path / "a.ssp"), "--vehicle", "v9"], "'v9'"),
                                ([str(tmp_path / "a.ssp"), "--fmi-version", "1.0"], "2.0 or 3.0")):
        result = runner.invoke(app, ["fmu", "export-ssp", *arguments])
        assert result.exit_code == 2 and expected in result.output, result.output


def test_fmi3_components_run_in_our_master(built_fmus, tmp_path):
    """fmpy.ssp runs FMI 1.0/2.0 components only; our master takes FMI 3.0 ones too, same trajectory."""
    cfg = load_scenario("docking")
    paths = {model: versions["3.0"] for model, versions in built_fmus.items()}
    fmi3 = export_vehicle_ssp(cfg, "v1", paths, tmp_path / "fmi3.ssp")
    fmi2 = export_vehicle_ssp(cfg, "v1", {m: v["2.0"] for m, v in built_fmus.items()}, tmp_path / "fmi2.ssp")
    options = SimulationOptions(stop_time=0.5, output_interval=0.01, start_values={"cmd1": 0.3, "cmd4": -0.2})
    a, b = simulate(fmi3, options), simulate(fmi2, options)
    for state in STATE_NAMES:
        np.testing.assert_allclose(a.columns[state], b.columns[state], rtol=0, atol=1e-12)
