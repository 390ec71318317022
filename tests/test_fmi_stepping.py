"""The FMI master's C layer (``cosim/fmi/_stepping.c``): master steps of FMI 2.0 instances in one C call.

A system of FMI 2.0 FMUs stepping at the master step, without connections or
observers, takes its steps in C; with an observer the same system steps in
Python. Both give the same states to the bit, and an instance failing in the
middle of a batch fails with the same message, at the same time, with the other
instances where Python leaves them.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from cosim.clock import to_ns
from cosim.errors import FMUError
from cosim.fmi.build import build_fmu
from cosim.fmi.master import FixedStepAlgorithm, System
from native_helpers import assert_stale_build_refused

FAULTY_SOURCES = Path(__file__).resolve().parent / "fmus" / "faulty"
STATES = ["N", "E", "psi", "u", "v", "r"]
TAU = ["tau_X", "tau_Y", "tau_N"]
STEP = to_ns(0.005)
PERIOD = to_ns(0.05)


@pytest.fixture(scope="module")
def faulty_fmu(tmp_path_factory) -> Path:
    """The faulty FMU (FMI 2.0; mode 5: its doStep returns Error from ``fault_time`` on), built from C."""
    return build_fmu("Faulty", "2.0", tmp_path_factory.mktemp("faulty"), model_dir=FAULTY_SOURCES)


def two_vehicles(built_fmus, master_step: int, second: Path | None = None, parameters: dict | None = None) -> System:
    """Two vehicles stepping every 5 ms, in a master stepping every ``master_step`` (5 ms, or the control period)."""
    vehicle = built_fmus["Vehicle3DOF"]["2.0"]
    system = System(FixedStepAlgorithm(master_step))
    system.add_fmu("v1.vehicle", vehicle, STEP, parameters={"psi0": 0.4, "u0": 0.2})
    system.add_fmu("v2.vehicle", second or vehicle, STEP, parameters={"N0": 1.0, **(parameters or {})})
    return system


def control_periods(system: System, periods: int, observe: bool) -> tuple[list[np.ndarray], list[int]]:
    """``periods`` control periods of 10 master steps, a new thrust each; the states after each (and observed times)."""
    observed: list[int] = []
    if observe:  # (an observer: the steps go through Python)
        system.add_observer(lambda t_ns, _: observed.append(t_ns))
    system.setup(0)
    names = [f"{v}.vehicle.{name}" for v in ("v1", "v2") for name in STATES]
    writer = system.input_writer([f"{v}.vehicle.{name}" for v in ("v1", "v2") for name in TAU])
    reader = system.output_reader(names)
    rng = np.random.default_rng(4)
    states = []
    for k in range(periods):
        writer.write(rng.uniform(-5, 5, 6))
        system.step_until((k + 1) * PERIOD)
        states.append(reader.read().copy())
    return states, observed


@pytest.mark.parametrize("master_step", [STEP, PERIOD])
def test_batched_steps_are_the_python_steps_to_the_bit(built_fmus, master_step):
    with two_vehicles(built_fmus, master_step) as in_c, two_vehicles(built_fmus, master_step) as in_python:
        batched, _ = control_periods(in_c, 40, observe=False)
        stepped, observed = control_periods(in_python, 40, observe=True)
        assert in_c._fmi2_calls is not None and len(in_c._fmi2_calls) == 2  # (the C layer took the steps)
        assert observed == [master_step * (k + 1) for k in range(40 * PERIOD // master_step)]
        assert all(a.tobytes() == b.tobytes() for a, b in zip(batched, stepped))
        assert in_c.time_ns == in_python.time_ns == 40 * PERIOD
        assert [in_c.instance(n).time_ns for n in ("v1.vehicle", "v2.vehicle")] == [40 * PERIOD] * 2


@pytest.mark.parametrize("master_step", [STEP, PERIOD])
def test_an_instance_failing_inside_a_batch_fails_as_in_python(built_fmus, faulty_fmu, master_step):
    """The second instance's doStep returns Error from t = 0.123 s on: at the step from 0.125 s."""
    outcomes = []
    for observe in (False, True):
        with two_vehicles(built_fmus, master_step, faulty_fmu, {"mode": 5, "fault_time": 0.123}) as system:
            with pytest.raises(FMUError) as failed:
                control_periods(system, 10, observe)
            outcomes.append((str(failed.value), system.time_ns,
                             [system.instance(n).time_ns for n in ("v1.vehicle", "v2.vehicle")]))
    assert outcomes[0] == outcomes[1]
    message, time_ns, instance_times = outcomes[0]
    assert "instance 'v2.vehicle' failed at t = 0.125 s" in message and "Faulty: an error at t = 0.125 s" in message
    # (the system stands at the failing master step's start; the first instance made the step from 0.125 s,
    # the failing one did not)
    assert time_ns == to_ns(0.125) // master_step * master_step and instance_times == [to_ns(0.130), to_ns(0.125)]
    with pytest.raises(FMUError, match="an earlier step failed"):
        system.step_until(to_ns(1.0))


@pytest.mark.parametrize("how", [{"isolation": "process"}, {"log_calls": True}])
def test_an_instance_in_a_child_process_or_with_fmpys_call_logger_steps_in_python(built_fmus, how):
    """Its doStep is no address of this process, or every call must go through FMPy to be logged."""
    system = System(FixedStepAlgorithm(STEP))
    system.add_fmu("v1.vehicle", built_fmus["Vehicle3DOF"]["2.0"], STEP, **how)
    with system:
        system.setup(0)
        system.step_until(PERIOD)
        assert system._fmi2_calls is None and system.time_ns == PERIOD


def test_a_connected_or_decimated_system_steps_in_python(built_fmus):
    connected = System(FixedStepAlgorithm(to_ns(0.05)))
    connected.add_fmu("v1.thrusters", built_fmus["Thrusters4"]["2.0"], step_ns=to_ns(0.001))
    connected.add_fmu("v1.vehicle", built_fmus["Vehicle3DOF"]["2.0"], step_ns=to_ns(0.005))
    connected.connect_by_name("v1.thrusters", "v1.vehicle", TAU)
    with connected:
        connected.setup(0)
        connected.advance(to_ns(0.1))
        assert connected._fmi2_calls is None and connected.time_ns == to_ns(0.1)
    fmi3 = System(FixedStepAlgorithm(STEP))
    fmi3.add_fmu("v1.vehicle", built_fmus["Vehicle3DOF"]["3.0"], STEP)
    with fmi3:
        fmi3.setup(0)
        fmi3.step_until(PERIOD)
        assert fmi3._fmi2_calls is None and fmi3.time_ns == PERIOD


def test_the_c_layer_refuses_what_it_cannot_step():
    from cosim.fmi.native import stepping

    with pytest.raises(ValueError, match="at least one instance, a positive step"):
        stepping.step_fmi2((), 0, STEP, 1)
    with pytest.raises(ValueError, match="instance 0 has no fmi2DoStep or no component"):
        stepping.step_fmi2(((0, 0, 1),), 0, STEP, 1)
    with pytest.raises(ValueError, match="reach past 2\\*\\*53 ns"):
        stepping.step_fmi2(((1, 1, 1),), 0, 2**52, 3)


def test_a_c_layer_built_from_another_source_is_refused_in_one_line(monkeypatch):
    """A checkout updated without `make setup` keeps an old extension: the import says so and what to run."""
    assert_stale_build_refused(monkeypatch, "cosim.fmi._stepping", "cosim.fmi.native", "STEPPING_VERSION")


class CallbackFMU:
    """A slave whose fmi2DoStep is a C function made by ctypes from Python: it logs each call and, from
    ``discard_at_ns`` on, returns fmi2Discard with the simulation terminated (what a third-party FMU
    asking to end the simulation does), standing at its last successful time."""

    output_names: list = []
    input_names: list = []

    def __init__(self, name: str, log: list, discard_at_ns: int | None = None) -> None:
        import ctypes

        self.name, self.log, self.discard_at_ns = name, log, discard_at_ns
        self.time_ns = 0
        self._function = ctypes.CFUNCTYPE(ctypes.c_int, ctypes.c_void_p, ctypes.c_double, ctypes.c_double,
                                          ctypes.c_int)(self._fmi2_do_step)

    def _fmi2_do_step(self, component, t, h, no_set_prior) -> int:
        self.log.append((self.name, t, h, no_set_prior))
        return 2 if self.discard_at_ns is not None and t >= self.discard_at_ns / 1e9 else 0

    # the master's side: the C caller's view, and the same step for the Python path
    def fmi2_step_call(self):
        import ctypes

        return ctypes.cast(self._function, ctypes.c_void_p).value, 1, 1

    def stepped_to(self, t_ns: int) -> None:
        self.time_ns = t_ns

    def step_refused(self, t_ns: int, status: int) -> bool:
        assert status == 2
        return True  # (terminated: the instance stands at its last successful time, t_ns)

    def do_step(self, t_ns: int, h_ns: int) -> bool:
        status = self._fmi2_do_step(1, t_ns / 1e9, h_ns / 1e9, 1)
        if status > 1:
            return self.step_refused(t_ns, status)
        self.time_ns = t_ns + h_ns
        return False

    def setup(self, start_ns: int) -> None:
        self.time_ns = start_ns

    def terminate(self) -> None:
        pass


@pytest.mark.parametrize("discarding", [0, 1])
@pytest.mark.parametrize("discard_at", [0.123, 0.143, 0.148])
def test_a_terminate_request_inside_a_batch_ends_the_step_as_in_python(discarding, discard_at):
    """With ``on_terminate_request = "stop"`` the master finishes the step, and the rest of the call, as in Python.

    The instance asking to end may be the first or the last of a step, in its middle or at its last
    offset (0.145 s, the 10th of the master step from 0.1 s) or first (0.15 s).
    """
    runs = []
    for observe in (False, True):
        log: list = []
        system = System(FixedStepAlgorithm(PERIOD))
        system.on_terminate_request = "stop"
        for i in range(2):
            system.add_instance(f"i{i}", CallbackFMU(f"i{i}", log, to_ns(discard_at) if i == discarding else None), STEP)
        if observe:
            system.add_observer(lambda t_ns, _: log.append(("observed", t_ns)))
        system.setup(0)
        assert system._fmi2_calls is not None  # (the C layer takes the steps, up to the request)
        system.step_until(to_ns(0.3))
        calls = [entry for entry in log if entry[0] != "observed"]
        runs.append((calls, system.time_ns, system.ended_by, [system.instance(f"i{i}").time_ns for i in range(2)]))
    assert runs[0] == runs[1]
    assert runs[0][2] == f"i{discarding}" and runs[0][1] == to_ns(0.3)
