"""The co-simulation master: algorithm (with mock slaves) and real FMU systems."""

from __future__ import annotations

import math
import shutil
import zipfile

import numpy as np
import pytest

from controllers.model import STATE_NAMES, VehicleParameters, rk4_step
from controllers.thrusters import DEFAULT_GEOMETRY
from cosim.clock import to_ns
from cosim.errors import ConfigError, FMUError
from cosim.fmi.fmu import FMUInstance, VariableBlock
from cosim.fmi.master import (
    JACOBI,
    Connection,
    FixedStepAlgorithm,
    System,
    TimeSeriesRecorder,
)

MS = to_ns(0.001)
TAU_NAMES = ("tau_X", "tau_Y", "tau_N")
CMD_NAMES = [f"v1.thrusters.cmd{i}" for i in range(1, 5)]


class MockIntegrator:
    """A pure-Python slave: output ``y`` integrates input ``u`` (``y += u h``); logs its steps."""

    output_names = ["y"]
    input_names = ["u"]

    def __init__(self, name: str, log: list, fail_at_ns: int | None = None) -> None:
        self.name = name
        self.log = log
        self.fail_at_ns = fail_at_ns
        self.values = {"y": 0.0, "u": 0.0}

    def real_block(self, names):
        for name in names:
            if name not in self.values:
                raise FMUError(f"mock {self.name!r} has no variable {name!r}")
        return VariableBlock(names, range(len(names)))

    def read(self, block):
        block.values[:] = [self.values[name] for name in block.names]
        return block.values

    def write(self, block):
        for name, value in zip(block.names, block.values):
            self.values[name] = float(value)

    def setup(self, start_ns):
        self.log.append((self.name, "setup", start_ns))

    def do_step(self, t_ns, h_ns):
        if self.fail_at_ns is not None and t_ns >= self.fail_at_ns:
            raise FMUError(f"mock {self.name!r} refuses to step")
        self.log.append((self.name, t_ns, h_ns, self.values["u"]))
        self.values["y"] += self.values["u"] * h_ns / 1e9

    def terminate(self):
        self.log.append((self.name, "terminate"))


def chain(method: str = "gauss-seidel", steps=(MS, MS)) -> tuple[System, list]:
    """``source.y -> sink.u`` with ``sink`` added FIRST (the sort must put source first)."""
    log: list = []
    system = System(FixedStepAlgorithm(to_ns(0.004), method=method))
    system.add_instance("sink", MockIntegrator("sink", log), steps[1])
    system.add_instance("source", MockIntegrator("source", log), steps[0])
    system.connect("source.y -> sink.u")
    system.setup(0)
    system.set_inputs({"source.u": 1.0})
    return system, log


def test_gauss_seidel_steps_source_before_destination_with_its_new_output():
    system, log = chain()
    system.advance()
    steps = [entry for entry in log if entry[1] != "setup"]
    assert [entry[0] for entry in steps] == ["source", "sink"] * 4
    # The sink stepping from t sees the source output at t + h.
    sink_inputs = [entry[3] for entry in steps if entry[0] == "sink"]
    np.testing.assert_allclose(sink_inputs, [0.001, 0.002, 0.003, 0.004])
    assert system.time_ns == to_ns(0.004)


def test_jacobi_uses_the_outputs_at_the_start_of_the_step():
    system, log = chain(JACOBI)
    system.advance()
    sink_inputs = [entry[3] for entry in log if entry[0] == "sink" and entry[1] != "setup"]
    np.testing.assert_allclose(sink_inputs, [0.0, 0.001, 0.002, 0.003])


def test_decimation_steps_each_instance_on_its_own_grid():
    system, log = chain(steps=(MS, 2 * MS))
    system.step_until(to_ns(0.008))
    source_steps = [entry[1] for entry in log if entry[0] == "source" and entry[1] != "setup"]
    sink_steps = [(entry[1], entry[2]) for entry in log if entry[0] == "sink" and entry[1] != "setup"]
    assert source_steps == [k * MS for k in range(8)]
    assert sink_steps == [(k * 2 * MS, 2 * MS) for k in range(4)]


def test_observer_is_called_after_every_master_step():
    system, _ = chain()
    seen = []
    system.add_observer(lambda t_ns, sys_: seen.append((t_ns, sys_.get_outputs(["source.y"])[0])))
    system.advance(to_ns(0.012))
    assert [t for t, _ in seen] == [to_ns(0.004), to_ns(0.008), to_ns(0.012)]
    np.testing.assert_allclose([y for _, y in seen], [0.004, 0.008, 0.012])


def test_step_not_dividing_master_step_names_the_instance():
    system = System(FixedStepAlgorithm(to_ns(0.05)))
    with pytest.raises(ConfigError, match="'v1.vehicle'"):
        system.add_instance("v1.vehicle", MockIntegrator("v1.vehicle", []), to_ns(0.003))


def test_advance_period_must_be_a_multiple_of_the_master_step():
    system, _ = chain()
    with pytest.raises(ConfigError, match="advance period"):
        system.advance(to_ns(0.006))


def test_bad_connections_are_rejected_with_names():
    system = System(FixedStepAlgorithm(to_ns(0.004)))
    system.add_instance("a", MockIntegrator("a", []), MS)
    system.add_instance("b", MockIntegrator("b", []), MS)
    with pytest.raises(ConfigError, match="expected"):
        system.connect("a.y => b.u")
    with pytest.raises(ConfigError, match="'c'"):
        system.connect("c.y -> b.u")
    with pytest.raises(FMUError, match="'yy'"):
        system.connect("a.yy -> b.u")
    with pytest.raises(ConfigError, match="not an input"):
        system.connect("a.y -> b.y")
    system.connect(Connection("a", "y", "b", "u"))
    with pytest.raises(ConfigError, match="already driven"):
        system.connect("a.y", "b.u")
    system.setup(0)
    with pytest.raises(ConfigError, match="driven by the connection"):
        system.set_inputs({"b.u": 1.0})
    with pytest.raises(ConfigError, match="not an input"):
        system.input_writer(["a.y"])


def test_failure_stops_the_run_and_keeps_recorded_data():
    log: list = []
    system = System(FixedStepAlgorithm(to_ns(0.004)))
    system.add_instance("a", MockIntegrator("a", log, fail_at_ns=to_ns(0.010)), MS)
    system.setup(0)
    rows = []
    system.add_observer(lambda t_ns, s: rows.append(t_ns))
    with pytest.raises(FMUError, match=r"'a' failed at t = 0.01 s"):
        system.advance(to_ns(0.020))
    assert rows == [to_ns(0.004), to_ns(0.008)]
    with pytest.raises(FMUError, match="earlier step failed"):
        system.advance()


# ---------------------------------------------------------------- real FMUs


def vehicle_system(built_fmus, version: str, method: str = "gauss-seidel") -> System:
    system = System(FixedStepAlgorithm(to_ns(0.05), method=method))
    system.add_fmu("v1.thrusters", built_fmus["Thrusters4"][version], step_ns=MS)
    system.add_fmu("v1.vehicle", built_fmus["Vehicle3DOF"][version], step_ns=5 * MS,
                   parameters={"psi0": 0.4, "u0": 0.2})
    system.connect_by_name("v1.thrusters", "v1.vehicle", TAU_NAMES)
    return system


@pytest.mark.parametrize("version", ["2.0", "3.0"])
def test_thrusters_drive_vehicle_with_decimation(built_fmus, version):
    command = np.array([0.8, 0.3, -0.5, 1.0])
    with vehicle_system(built_fmus, version) as system:
        system.setup(0)
        system.input_writer(CMD_NAMES).write(command)
        state = system.output_reader([f"v1.vehicle.{name}" for name in STATE_NAMES])
        system.advance(to_ns(0.1))
        actual = state.read()
        tau_at_end = system.get_outputs([f"v1.thrusters.{name}" for name in TAU_NAMES])

    # Reference: the vehicle steps every 5 ms with tau held; Gauss-Seidel gives it the
    # thrusters' output after their 1 ms step at the same time, i.e. at t + 1 ms.
    geometry = DEFAULT_GEOMETRY

    def tau_at(t):
        return geometry.matrix() @ (geometry.thrust(command) * (1.0 - math.exp(-t / geometry.time_constant_s)))

    step = rk4_step(VehicleParameters(), 0.005)
    x = np.array([0.0, 0.0, 0.4, 0.2, 0.0, 0.0])
    for k in range(20):
        x = np.asarray(step(x, tau_at(k * 0.005 + 0.001))).ravel()
    np.testing.assert_allclose(actual, x, atol=1e-10)
    np.testing.assert_allclose(tau_at_end, tau_at(0.1), atol=1e-10)


def test_jacobi_runs_the_same_system(built_fmus):
    with vehicle_system(built_fmus, "3.0", JACOBI) as system:
        system.setup(0)
        system.set_inputs(dict(zip(CMD_NAMES, [1.0, 1.0, 1.0, 1.0])))
        system.advance(to_ns(0.5))
        u = system.get_outputs(["v1.vehicle.u"])[0]
    assert 0.2 < u < 0.8  # accelerating forward under ~22.6 N


def test_fmu_step_not_dividing_the_period_names_the_instance(built_fmus):
    system = System(FixedStepAlgorithm(to_ns(0.05)))
    with pytest.raises(ConfigError, match="'v1.vehicle'"):
        system.add_fmu("v1.vehicle", built_fmus["Vehicle3DOF"]["2.0"], step_ns=to_ns(0.003))
    system.close()


def test_unknown_fmu_variable_in_connection_is_named(built_fmus):
    with vehicle_system(built_fmus, "2.0") as system:
        with pytest.raises(FMUError, match="'tau_Z'.*did you mean"):
            system.connect("v1.thrusters.tau_Z -> v1.vehicle.current_N")


def test_missing_fmu_file_is_named(tmp_path):
    missing = tmp_path / "nowhere" / "Missing.fmu"
    with pytest.raises(FMUError, match="Missing.fmu"):
        FMUInstance(missing)


def test_fmu_without_cosimulation_is_rejected(built_fmus, tmp_path):
    original = built_fmus["Vehicle3DOF"]["3.0"]
    edited = tmp_path / "VehicleME.fmu"
    with zipfile.ZipFile(original) as source, zipfile.ZipFile(edited, "w") as target:
        for item in source.infolist():
            data = source.read(item.filename)
            if item.filename == "modelDescription.xml":
                text = data.decode()
                start = text.index("<CoSimulation")
                end = text.index("/>", start) + 2
                text = text[:start] + '<ModelExchange modelIdentifier="Vehicle3DOF"/>' + text[end:]
                data = text.encode()
            target.writestr(item, data)
    with pytest.raises(FMUError, match=r"VehicleME.fmu.*no co-simulation"):
        FMUInstance(edited)
    shutil.rmtree(tmp_path, ignore_errors=True)


@pytest.mark.parametrize("version", ["2.0", "3.0"])
def test_fmu_error_mid_run_keeps_observer_rows(built_fmus, version):
    system = System(FixedStepAlgorithm(to_ns(0.05)))
    system.add_fmu("v1.vehicle", built_fmus["Vehicle3DOF"][version], step_ns=to_ns(0.01))
    system.setup(0)
    recorder = TimeSeriesRecorder(system, ["v1.vehicle.N", "v1.vehicle.u"])
    system.add_observer(recorder)
    tau = system.input_writer([f"v1.vehicle.{name}" for name in TAU_NAMES])
    tau.write([3.0, 0.0, 0.0])
    system.advance(to_ns(0.2))
    tau.write([math.nan, 0.0, 0.0])
    with pytest.raises(FMUError) as caught:
        system.advance()
    message = str(caught.value)
    assert "tau_X is not finite" in message
    assert "'v1.vehicle'" in message and "t = 0.2 s" in message
    rows = recorder.as_array()
    assert rows.shape == (4, 3)
    np.testing.assert_allclose(rows[:, 0], [0.05, 0.1, 0.15, 0.2])
    assert np.all(np.isfinite(rows)) and np.all(np.diff(rows[:, 1]) > 0)
    system.close()


def test_variable_step_needs_instances_on_the_master_step():
    log: list = []
    system = System(FixedStepAlgorithm(MS))
    system.add_instance("sink", MockIntegrator("sink", log), MS)
    system.add_instance("source", MockIntegrator("source", log), MS)
    system.connect("source.y -> sink.u")
    system.setup(0)
    seen = []
    system.add_observer(lambda t_ns, _: seen.append(t_ns))
    system.step_variable(to_ns(0.0015))
    system.step()
    assert seen == [to_ns(0.0015), to_ns(0.0025)]
    assert [(entry[0], entry[1], entry[2]) for entry in log if entry[1] != "setup"] == [
        ("source", 0, to_ns(0.0015)), ("sink", 0, to_ns(0.0015)), ("source", to_ns(0.0015), MS), ("sink", to_ns(0.0015), MS)]
    with pytest.raises(ConfigError, match="positive integer"):
        system.step_variable(0)
    decimated, _ = chain()  # master step 4 ms, instances 1 ms
    with pytest.raises(ConfigError, match=r"step_variable: instances \['sink', 'source'\] step with their own step"):
        decimated.step_variable(MS)


def test_an_fmi2_error_message_reaches_the_instance_that_logged_it(built_fmus):
    """FMPy's logger proxy keeps one logger per process: the first of two FMI 2.0 instances still gets its message."""
    with System(FixedStepAlgorithm(to_ns(0.05))) as system:
        for name in ("first", "second"):
            system.add_fmu(name, built_fmus["Vehicle3DOF"]["2.0"], to_ns(0.05))
        system.setup(0)
        system.set_inputs({"first.tau_Y": math.inf})
        with pytest.raises(FMUError, match=r"'first'.*fmi2DoStep returned Error: tau_Y is not finite \(inf\)"):
            system.advance()
