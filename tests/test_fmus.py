"""The Vehicle3DOF and Thrusters4 FMUs: validity, dynamics against the Python reference, checks."""

from __future__ import annotations

import math

import numpy as np
import pytest
from fmpy import read_model_description
from fmpy.validation import validate_fmu
from scipy.integrate import solve_ivp
from scipy.optimize import linprog

from controllers.model import STATE_NAMES, VehicleParameters, rk4_step
from controllers.thrusters import DEFAULT_GEOMETRY
from cosim.clock import to_ns
from cosim.errors import FMUError
from cosim.fmi.fmu import FMUInstance

VERSIONS = ("2.0", "3.0")
MODELS = ("Vehicle3DOF", "Thrusters4")
INITIAL_NAMES = ("N0", "E0", "psi0", "u0", "v0", "r0")
TAU_NAMES = ("tau_X", "tau_Y", "tau_N")
CMD_NAMES = ("cmd1", "cmd2", "cmd3", "cmd4")
THRUST_NAMES = ("thrust1", "thrust2", "thrust3", "thrust4")


def open_vehicle(path, x0, parameters=None):
    vehicle = FMUInstance(path, "vehicle")
    vehicle.set_parameters({**dict(zip(INITIAL_NAMES, map(float, x0))), **(parameters or {})})
    vehicle.setup(0)
    return vehicle


@pytest.mark.parametrize("version", VERSIONS)
@pytest.mark.parametrize("model", [*MODELS, "FossenVehicle", "TypeFeedthrough"])
def test_fmu_validates_with_zero_problems(built_fmus, model, version):
    assert validate_fmu(str(built_fmus[model][version])) == []


@pytest.mark.parametrize("version", VERSIONS)
@pytest.mark.parametrize("model", MODELS)
def test_model_description_is_complete(built_fmus, model, version):
    description = read_model_description(str(built_fmus[model][version]))
    assert description.fmiVersion == version
    assert description.coSimulation.modelIdentifier == model
    assert description.coSimulation.canHandleVariableCommunicationStepSize
    for variable in description.modelVariables:
        assert variable.description, variable.name
    units = {unit.name for unit in description.unitDefinitions}
    assert {"N", "N.m"} <= units


@pytest.mark.parametrize("version", VERSIONS)
def test_thruster_defaults_equal_python_geometry(built_fmus, version):
    description = read_model_description(str(built_fmus["Thrusters4"][version]))
    start = {v.name: float(v.start) for v in description.modelVariables if v.causality == "parameter"}
    geometry = DEFAULT_GEOMETRY
    assert [start[f"x{i}"] for i in range(1, 5)] == list(geometry.x)
    assert [start[f"y{i}"] for i in range(1, 5)] == list(geometry.y)
    assert [start[f"angle{i}"] for i in range(1, 5)] == list(geometry.angle_deg)
    assert start["max_forward"] == geometry.max_forward_N
    assert start["max_reverse"] == geometry.max_reverse_N
    assert start["exponent"] == geometry.exponent
    assert start["time_constant"] == geometry.time_constant_s


@pytest.mark.parametrize("version", VERSIONS)
def test_vehicle_matches_solve_ivp_with_piecewise_constant_tau(built_fmus, version):
    params = VehicleParameters()
    m, d = np.array(params.M), np.array(params.D)

    def ode(_t, x, tau):
        c, s = math.cos(x[2]), math.sin(x[2])
        nu = x[3:]
        return np.concatenate([[c * nu[0] - s * nu[1], s * nu[0] + c * nu[1], nu[2]], (tau - d * nu) / m])

    x0 = np.array([1.0, -2.0, 0.7, 0.3, -0.2, 0.15])
    segments = [  # (duration [s], tau)
        (0.5, [4.0, -1.0, 0.5]),
        (0.8, [-2.0, 3.0, -1.2]),
        (0.4, [0.0, 0.0, 1.5]),
        (1.3, [5.0, 5.0, -0.3]),
        (1.0, [-5.0, 0.5, 0.0]),
    ]
    step_ns = to_ns(0.001)
    vehicle = open_vehicle(built_fmus["Vehicle3DOF"][version], x0)
    tau_block = vehicle.real_block(TAU_NAMES)
    state_block = vehicle.real_block(STATE_NAMES)
    reference = x0.copy()
    t_ns = 0
    max_error = 0.0
    for duration, tau in segments:
        vehicle.set_real(tau_block, tau)
        for _ in range(to_ns(duration) // step_ns):
            vehicle.do_step(t_ns, step_ns)
            t_ns += step_ns
        solution = solve_ivp(ode, (0.0, duration), reference, args=(np.array(tau),), rtol=1e-12, atol=1e-12,
                             method="DOP853")
        reference = solution.y[:, -1]
        max_error = max(max_error, float(np.max(np.abs(vehicle.get_real(state_block) - reference))))
    vehicle.close()
    assert t_ns == to_ns(4.0)
    assert max_error < 1e-6


@pytest.mark.parametrize("version", VERSIONS)
@pytest.mark.parametrize(
    ("substeps", "current", "quadratic"),
    [(1, (0.0, 0.0), (0.0, 0.0, 0.0)), (4, (0.0, 0.0), (0.0, 0.0, 0.0)), (1, (0.3, -0.2), (0.0, 0.0, 0.0)),
     (2, (-0.25, 0.1), (5.0, 8.0, 0.5))],
    ids=["plain", "substeps4", "current", "current-quadratic"],
)
def test_one_step_equals_python_rk4(built_fmus, version, substeps, current, quadratic):
    rng = np.random.default_rng(7 + substeps)
    params = VehicleParameters(D_quad=quadratic)
    step = rk4_step(params, 0.05, substeps=substeps, current_ne=current)
    for _ in range(4):
        x0 = rng.uniform(-1.0, 1.0, 6) * np.array([5.0, 5.0, math.pi, 1.0, 1.0, 0.5])
        tau = rng.uniform(-1.0, 1.0, 3) * np.array(params.tau_max)
        vehicle = open_vehicle(
            built_fmus["Vehicle3DOF"][version], x0,
            {"substeps": substeps, "dq11": quadratic[0], "dq22": quadratic[1], "dq33": quadratic[2]},
        )
        vehicle.set_real(vehicle.real_block(["current_N", "current_E"]), current)
        vehicle.set_real(vehicle.real_block(TAU_NAMES), tau)
        vehicle.do_step(0, to_ns(0.05))
        actual = vehicle.get_real(vehicle.real_block(STATE_NAMES))
        vehicle.close()
        expected = np.asarray(step(x0, tau)).ravel()
        assert np.max(np.abs(actual - expected)) < 1e-12


@pytest.mark.parametrize("version", VERSIONS)
def test_a_get_or_set_the_fmu_refuses_raises_naming_the_call(built_fmus, version):
    # (the batched get and set call the FMU's C functions directly: the status is checked as FMPy checks it)
    vehicle = open_vehicle(built_fmus["Vehicle3DOF"][version], np.zeros(6))
    block = vehicle.real_block(TAU_NAMES)
    block.c_references[1] = 99999  # a value reference the FMU does not have: it answers Error
    accessor = "fmi2{}Real" if version == "2.0" else "fmi3{}Float64"
    with pytest.raises(FMUError, match=f"reading tau_X, tau_Y, tau_N.*{accessor.format('Get')}"):
        vehicle.read(block)
    with pytest.raises(FMUError, match=f"setting tau_X, tau_Y, tau_N.*{accessor.format('Set')}"):
        vehicle.write(block)
    vehicle.close()


@pytest.mark.parametrize("version", VERSIONS)
def test_vehicle_rejects_non_finite_input_and_bad_steps(built_fmus, version):
    vehicle = open_vehicle(built_fmus["Vehicle3DOF"][version], np.zeros(6))
    tau = vehicle.real_block(TAU_NAMES)
    vehicle.set_real(tau, [math.nan, 0.0, 0.0])
    with pytest.raises(FMUError, match="tau_X is not finite"):
        vehicle.do_step(0, to_ns(0.01))
    vehicle.close()

    vehicle = open_vehicle(built_fmus["Vehicle3DOF"][version], np.zeros(6))
    with pytest.raises(FMUError, match="step size must be positive"):
        vehicle.do_step(0, -to_ns(0.01))
    vehicle.close()

    vehicle = open_vehicle(built_fmus["Vehicle3DOF"][version], np.zeros(6))
    with pytest.raises(FMUError, match="m11"):
        vehicle.set("m11", 3.0)  # a fixed parameter after initialization
    vehicle.close()


@pytest.mark.parametrize("version", VERSIONS)
def test_vehicle_rejects_invalid_parameters_at_initialization(built_fmus, version):
    vehicle = FMUInstance(built_fmus["Vehicle3DOF"][version])
    vehicle.set_parameters({"m22": -1.0})
    with pytest.raises(FMUError, match="m22 must be positive"):
        vehicle.setup(0)
    vehicle.close()


def open_thrusters(path, parameters=None):
    thrusters = FMUInstance(path, "thrusters")
    thrusters.set_parameters(parameters or {})
    thrusters.setup(0)
    return thrusters


@pytest.mark.parametrize("version", VERSIONS)
def test_thrusters_steady_state_equals_geometry(built_fmus, version):
    thrusters = open_thrusters(built_fmus["Thrusters4"][version], {"time_constant": 0.0})
    cmd, thrust, tau = (thrusters.real_block(names) for names in (CMD_NAMES, THRUST_NAMES, TAU_NAMES))
    rng = np.random.default_rng(3)
    t_ns = 0
    for command in rng.uniform(-1.0, 1.0, (5, 4)):
        thrusters.set_real(cmd, command)
        thrusters.do_step(t_ns, to_ns(0.01))
        t_ns += to_ns(0.01)
        expected_thrust = DEFAULT_GEOMETRY.thrust(command)
        np.testing.assert_allclose(thrusters.get_real(thrust), expected_thrust, atol=1e-12)
        np.testing.assert_allclose(thrusters.get_real(tau), DEFAULT_GEOMETRY.matrix() @ expected_thrust, atol=1e-12)
    thrusters.close()


@pytest.mark.parametrize("version", VERSIONS)
def test_thrusters_lag_is_first_order(built_fmus, version):
    time_constant = DEFAULT_GEOMETRY.time_constant_s
    thrusters = open_thrusters(built_fmus["Thrusters4"][version])
    cmd, thrust = thrusters.real_block(CMD_NAMES), thrusters.real_block(THRUST_NAMES)
    thrusters.set_real(cmd, [1.0, -1.0, 0.5, 0.0])
    steady = DEFAULT_GEOMETRY.thrust([1.0, -1.0, 0.5, 0.0])
    step_ns = to_ns(0.002)
    for k in range(1, 51):
        thrusters.do_step((k - 1) * step_ns, step_ns)
        t = k * 0.002
        np.testing.assert_allclose(thrusters.get_real(thrust), steady * (1.0 - math.exp(-t / time_constant)),
                                   atol=1e-12)
    thrusters.close()


@pytest.mark.parametrize("version", VERSIONS)
def test_thrusters_saturate_commands(built_fmus, version):
    thrusters = open_thrusters(built_fmus["Thrusters4"][version], {"time_constant": 0.0, "exponent": 2.0})
    cmd, thrust = thrusters.real_block(CMD_NAMES), thrusters.real_block(THRUST_NAMES)
    thrusters.set_real(cmd, [3.0, -7.0, 1.0, -0.5])
    thrusters.do_step(0, to_ns(0.01))
    np.testing.assert_allclose(thrusters.get_real(thrust), [8.0, -6.0, 8.0, -6.0 * 0.25], atol=1e-12)
    thrusters.close()

    thrusters = open_thrusters(built_fmus["Thrusters4"][version])
    thrusters.set_real(thrusters.real_block(CMD_NAMES), [math.nan, 0.0, 0.0, 0.0])
    with pytest.raises(FMUError, match="cmd1 is not finite"):
        thrusters.do_step(0, to_ns(0.01))
    thrusters.close()


def test_default_thrusters_reach_every_corner_of_the_tau_box(built_fmus):
    geometry = DEFAULT_GEOMETRY
    matrix = geometry.matrix()
    bounds = [(-geometry.max_reverse_N, geometry.max_forward_N)] * 4
    thrusters = open_thrusters(built_fmus["Thrusters4"]["3.0"], {"time_constant": 0.0})
    cmd, tau = thrusters.real_block(CMD_NAMES), thrusters.real_block(TAU_NAMES)
    t_ns = 0
    for sx in (-1, 1):
        for sy in (-1, 1):
            for sn in (-1, 1):
                corner = np.array([5.0 * sx, 5.0 * sy, 1.5 * sn])
                result = linprog(np.zeros(4), A_eq=matrix, b_eq=corner, bounds=bounds, method="highs")
                assert result.status == 0, f"corner {corner} is not reachable"
                thrust = result.x
                command = np.where(thrust >= 0, thrust / geometry.max_forward_N, thrust / geometry.max_reverse_N)
                thrusters.set_real(cmd, command)
                thrusters.do_step(t_ns, to_ns(0.01))
                t_ns += to_ns(0.01)
                np.testing.assert_allclose(thrusters.get_real(tau), corner, atol=1e-9)
    thrusters.close()


def test_fmi3_get_rejects_a_value_count_that_does_not_match_the_references(built_fmus):
    """The typed fmi3Get* loops check nValues against nValueReferences and say which call failed."""
    import shutil

    from fmpy import extract
    from fmpy.fmi1 import FMICallException
    from fmpy.fmi3 import FMU3Slave

    path = built_fmus["Vehicle3DOF"]["3.0"]
    md = read_model_description(path)
    unzipped = extract(path)
    messages = []
    slave = FMU3Slave(guid=md.guid, unzipDirectory=unzipped, modelIdentifier=md.coSimulation.modelIdentifier,
                      instanceName="check")
    try:
        slave.instantiate(loggingOn=True, logMessage=lambda *args: messages.append(args[-1].decode()))
        slave.enterInitializationMode()
        slave.exitInitializationMode()
        reals = [v.valueReference for v in md.modelVariables if v.type == "Float64"][:2]
        assert len(slave.getFloat64(reals)) == 2
        with pytest.raises(FMICallException):
            slave.getFloat64(reals, nValues=1)
        assert any("fmi3GetFloat64: nValues (1) is too small" in m for m in messages)
        with pytest.raises(FMICallException):
            slave.getFloat64(reals, nValues=3)
        assert any("fmi3GetFloat64: nValues must equal the number of values the value references hold (2), got 3"
                   in m for m in messages)
        slave.terminate()
        slave.freeInstance()
    finally:
        shutil.rmtree(unzipped, ignore_errors=True)
