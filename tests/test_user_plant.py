"""A user's plant FMU or SSP in a scenario: the FossenVehicle FMU, docking_mismatch, mappings and their errors."""

from __future__ import annotations

import math
import shutil
import zipfile

import numpy as np
import pyarrow.parquet as pq
import pytest

from controllers.allocation import ThrustAllocator
from controllers.model import STATE_NAMES, VehicleParameters, rk4_step
from cosim.clock import to_ns
from cosim.config.plant import without_unset_user_plants
from cosim.config.scenario import config_hash, load_scenario
from cosim.errors import ConfigError, FMUError
from cosim.fmi.fmu import FMUInstance
from cosim.loop.session import run_scenario, scenario_loop
from cosim.plant.local import open_local_plant
from cosim.plant.models import export_vehicle_ssp

FOSSEN_STATES = ("north", "east", "yaw", "surge_velocity", "sway_velocity", "yaw_rate")
FOSSEN_FORCES = ("force_surge", "force_sway", "moment_yaw")
DEFAULTS = dict(mass=8.0, inertia_z=0.8, x_g=0.05, X_udot=-2.0, Y_vdot=-3.0, Y_rdot=-0.2, N_vdot=-0.2, N_rdot=-0.25,
                d_u=30.0, d_v=30.0, d_r=1.0, d_vr=0.5, d_rv=0.5, d_uu=5.0, d_vv=8.0, d_rr=0.5,
                deadband_force=0.1, deadband_moment=0.02)
QUICK = ["controller.N=5", "controller.L=2", "controller.backend=ipopt"]


def fossen_reference(p: dict, x: np.ndarray, tau: np.ndarray, current: tuple[float, float], h: float, substeps: int):
    """Fossen (2011) 3-DOF relative to a constant current, written out independently of the C model (RK4)."""
    m, xg = p["mass"], p["x_g"]
    mass = np.array([[m - p["X_udot"], 0, 0], [0, m - p["Y_vdot"], m * xg - p["Y_rdot"]],
                     [0, m * xg - p["N_vdot"], p["inertia_z"] - p["N_rdot"]]])
    band = np.array([p["deadband_force"], p["deadband_force"], p["deadband_moment"]])
    effective = np.sign(tau) * np.maximum(np.abs(tau) - band, 0.0)

    def f(state):
        psi, nu = state[2], state[3:]
        rotation = np.array([[math.cos(psi), -math.sin(psi)], [math.sin(psi), math.cos(psi)]])
        nu_c = np.array([*rotation.T @ np.asarray(current), 0.0])
        u, v, r = nu - nu_c
        c_rb = np.array([[0, -m * r, -m * xg * r], [m * r, 0, 0], [m * xg * r, 0, 0]])
        a, b = p["Y_vdot"] * v + p["Y_rdot"] * r, -p["X_udot"] * u
        c_a = np.array([[0, 0, a], [0, 0, b], [-a, -b, 0]])
        damping = np.array([p["d_u"] * u + p["d_uu"] * abs(u) * u, p["d_v"] * v + p["d_vr"] * r + p["d_vv"] * abs(v) * v,
                            p["d_rv"] * v + p["d_r"] * r + p["d_rr"] * abs(r) * r])
        relative = np.array([u, v, r])
        nu_dot = np.linalg.solve(mass, effective - (c_rb + c_a) @ relative - damping) + np.array([r * nu_c[1], -r * nu_c[0], 0])
        return np.concatenate([rotation @ nu[:2], [nu[2]], nu_dot])

    hs = h / substeps
    for _ in range(substeps):
        k1 = f(x)
        k2 = f(x + hs / 2 * k1)
        k3 = f(x + hs / 2 * k2)
        k4 = f(x + hs * k3)
        x = x + hs / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
    return x


def open_fossen(path, x0, parameters=None) -> FMUInstance:
    fmu = FMUInstance(path, "fossen")
    fmu.set_parameters({**{f"initial_{s}": float(v) for s, v in zip(FOSSEN_STATES, x0)}, **(parameters or {})})
    fmu.setup(0)
    return fmu


@pytest.mark.parametrize("version", ["2.0", "3.0"])
def test_fossen_vehicle_steps_as_its_equations(built_fmus, version):
    rng = np.random.default_rng(15)
    for substeps in (1, 3):
        for _ in range(3):
            x0 = rng.uniform(-1, 1, 6) * np.array([5, 5, math.pi, 0.6, 0.6, 0.4])
            tau = rng.uniform(-1, 1, 3) * np.array([5, 5, 1.5])
            current = tuple(rng.uniform(-0.3, 0.3, 2))
            with open_fossen(built_fmus["FossenVehicle"][version], x0, {"substeps": substeps}) as fmu:
                fmu.set_real(fmu.real_block(FOSSEN_FORCES), tau)
                fmu.set_real(fmu.real_block(["current_north", "current_east"]), current)
                fmu.do_step(0, to_ns(0.05))
                actual = fmu.get_real(fmu.real_block(FOSSEN_STATES))
            expected = fossen_reference(DEFAULTS, x0, tau, current, 0.05, substeps)
            np.testing.assert_allclose(actual, expected, rtol=0, atol=1e-12)


def test_fossen_in_pure_surge_with_matched_parameters_is_vehicle3dof(built_fmus):
    """v = r = 0 stays 0 (no sway or yaw force), and surge with M11 = 10, D11 = 30 is Vehicle3DOF's."""
    matched = {"mass": 10.0, "X_udot": 0.0, "d_u": 30.0, "d_uu": 0.0, "deadband_force": 0.0, "substeps": 1}
    step = rk4_step(VehicleParameters(), 0.05)
    x = np.array([1.0, 2.0, 0.3, 0.2, 0.0, 0.0])
    with open_fossen(built_fmus["FossenVehicle"]["2.0"], x, matched) as fmu:
        forces, states = fmu.real_block(FOSSEN_FORCES), fmu.real_block(FOSSEN_STATES)
        for k, surge in enumerate([4.0, -2.0, 5.0]):
            fmu.set_real(forces, [surge, 0.0, 0.0])
            fmu.do_step(k * to_ns(0.05), to_ns(0.05))
            x = np.asarray(step(x, [surge, 0.0, 0.0])).ravel()
            np.testing.assert_allclose(fmu.get_real(states), x, rtol=0, atol=1e-12)


def test_fossen_dead_band_swallows_small_commands(built_fmus):
    x0 = np.array([0.0, 0.0, 0.1, 0.0, 0.0, 0.0])
    with open_fossen(built_fmus["FossenVehicle"]["3.0"], x0) as fmu:
        fmu.set_real(fmu.real_block(FOSSEN_FORCES), [0.099, -0.099, 0.0199])
        fmu.do_step(0, to_ns(0.5))
        np.testing.assert_array_equal(fmu.get_real(fmu.real_block(FOSSEN_STATES)), x0)
        fmu.set_real(fmu.real_block(FOSSEN_FORCES), [0.3, 0.0, 0.0])
        fmu.do_step(to_ns(0.5), to_ns(0.5))
        assert fmu.get("surge_velocity") > 0


def test_fossen_refuses_an_indefinite_mass_matrix(built_fmus):
    fmu = FMUInstance(built_fmus["FossenVehicle"]["2.0"])
    fmu.set_parameters({"N_vdot": -50.0})
    with pytest.raises(FMUError, match="must be positive definite"):
        fmu.setup(0)
    fmu.close()


def gap(ts) -> np.ndarray:
    return np.hypot(ts["v1.N"] - ts["v2.N"], ts["v1.E"] - ts["v2.E"])


def test_docking_mismatch_runs_end_to_end_and_differs_from_docking(tmp_path, fmu_paths):
    runs = {}
    for name in ("docking", "docking_mismatch"):
        cfg = load_scenario(name, duration_s=3.0)
        metrics = run_scenario(cfg, tmp_path / name, fmu_paths, figures=False)
        assert metrics["status"] == "ok" and metrics["error"] is None and metrics["solver_fallbacks"] == 0
        runs[name] = {c: np.asarray(v) for c, v in pq.read_table(tmp_path / name / "timeseries.parquet").to_pydict().items()}
    mismatch = runs["docking_mismatch"]
    assert gap(mismatch)[-1] < gap(mismatch)[0] - 0.3  # under way, as docking
    difference = max(np.max(np.abs(mismatch[f"v1.{s}"] - runs["docking"][f"v1.{s}"])) for s in STATE_NAMES)
    assert difference > 1e-3  # the plant is not the controllers' model
    cfg = load_scenario("docking_mismatch")
    with open_local_plant(cfg, fmu_paths) as plant:
        assert plant.fmus.system.instance("v1.vehicle").model_identifier == "FossenVehicle"
        np.testing.assert_array_equal(plant.states()["v2"], cfg.vehicles[1].x0)


def test_a_vehicle_can_have_its_own_plant(fmu_paths):
    mapping = load_scenario("docking_mismatch").plant.mapping.model_dump()
    cfg = load_scenario("docking", [f"vehicles.v2.plant={{fmu: FossenVehicle, mapping: {mapping}, "
                                    "parameters: {deadband_force: 0.0}}"], duration_s=0.1)
    with open_local_plant(cfg, fmu_paths) as plant:
        system = plant.fmus.system
        assert system.instance("v1.vehicle").model_identifier == "Vehicle3DOF"
        assert system.instance("v2.vehicle").model_identifier == "FossenVehicle"
        assert system.instance("v2.vehicle").get("deadband_force") == 0.0
        np.testing.assert_array_equal(plant.states()["v2"], cfg.vehicles[1].x0)


def test_an_ssp_plant_with_thruster_commands(tmp_path, fmu_paths):
    """The exported vehicle system as every vehicle's plant: tau is allocated to its cmd inputs (direct mode)."""
    base = load_scenario("docking")
    ssp = export_vehicle_ssp(base, "v1", fmu_paths, tmp_path / "vehicle.ssp")
    mapping = ("{outputs: {N: N, E: E, psi: psi, u: u, v: v, r: r}, inputs: {cmd1: cmd1, cmd2: cmd2, cmd3: cmd3, "
               "cmd4: cmd4}, start: {N: Vehicle.N0, E: Vehicle.E0, psi: Vehicle.psi0, u: Vehicle.u0, v: Vehicle.v0, "
               "r: Vehicle.r0}}")
    cfg = load_scenario("docking", [f"plant.ssp={ssp}", f"plant.mapping={mapping}", *QUICK], duration_s=0.5)
    with open_local_plant(cfg, fmu_paths) as plant:
        for vehicle in cfg.vehicles:
            np.testing.assert_array_equal(plant.states()[vehicle.name], vehicle.x0)
        loop = scenario_loop(cfg, plant)
        outcome = loop.run(cfg.control_steps())
        assert outcome.error is None
        system = plant.fmus.system
        tau = loop.recorder.arrays()
        last = np.array([tau[f"v1.tau_{c}"][-1] for c in "XYN"])
        commands = system.get_outputs([f"v1.Thrusters.cmd{i}" for i in range(1, 5)])
        np.testing.assert_allclose(commands, ThrustAllocator().allocate(last), rtol=0, atol=1e-12)
        assert np.hypot(*(plant.states()["v1"][:2] - np.asarray(cfg.vehicles[0].x0[:2]))) > 1e-3


def test_an_ssp_plant_on_the_thruster_bus(tmp_path, fmu_paths):
    """actuation.mode dronecan: the decoded RawCommands drive the SSP's cmd inputs directly (no Thrusters4 added)."""
    ssp = export_vehicle_ssp(load_scenario("docking"), "v1", fmu_paths, tmp_path / "vehicle.ssp")
    mapping = ("{outputs: {N: N, E: E, psi: psi, u: u, v: v, r: r}, inputs: {cmd1: cmd1, cmd2: cmd2, cmd3: cmd3, "
               "cmd4: cmd4}, start: {N: Vehicle.N0, E: Vehicle.E0, psi: Vehicle.psi0, u: Vehicle.u0, v: Vehicle.v0, "
               "r: Vehicle.r0}}")
    cfg = load_scenario("docking", [f"plant.ssp={ssp}", f"plant.mapping={mapping}", "actuation.mode=dronecan", *QUICK],
                        duration_s=0.3)
    with open_local_plant(cfg, fmu_paths) as plant:
        assert "v1.thrusters" not in plant.fmus.system.instance_names
        outcome = scenario_loop(cfg, plant).run(cfg.control_steps())
        assert outcome.error is None
        decoded = plant.fmus.thruster_inputs()["v1"]
        assert np.any(decoded != 0) and np.all(np.abs(decoded) <= 1)


def test_a_user_plant_failing_mid_run_keeps_the_record(tmp_path, fmu_paths, monkeypatch):
    cfg = load_scenario("docking_mismatch", QUICK, duration_s=1.0)
    with open_local_plant(cfg, fmu_paths) as plant:
        loop = scenario_loop(cfg, plant)
        real_control = loop.controller.agents["v1"].control
        calls = {"n": 0}

        def control_then_nan():
            calls["n"] += 1
            return real_control() if calls["n"] <= 4 else np.array([0.0, math.inf, 0.0])

        monkeypatch.setattr(loop.controller.agents["v1"], "control", control_then_nan)
        outcome = loop.run(cfg.control_steps())
    # v1 is not the last FMI 2.0 instance: its message still reaches it (FMPy's logger proxy has one slot).
    assert "force_sway is not finite (inf)" in outcome.error and "v1.vehicle" in outcome.error
    assert loop.recorder.rows == 5


def broken_copies(tmp_path, fmu_paths) -> dict[str, str]:
    not_fmu = tmp_path / "notes.fmu"
    not_fmu.write_text("not a zip")
    degrees = tmp_path / "Degrees.fmu"
    with zipfile.ZipFile(fmu_paths["FossenVehicle"]) as source, zipfile.ZipFile(degrees, "w") as target:
        for item in source.infolist():
            data = source.read(item.filename)
            if item.filename == "modelDescription.xml":
                text = data.decode().replace('<Unit name="rad">', '<Unit name="deg">\n      <BaseUnit rad="1" '
                                             'factor="0.017453292519943295"/>\n    </Unit>\n    <Unit name="rad">', 1)
                start = text.index('name="yaw"')
                data = (text[:start] + text[start:].replace('unit="rad"', 'unit="deg"', 1)).encode()
            target.writestr(item, data)
    exchange = tmp_path / "ModelExchange.fmu"
    with zipfile.ZipFile(fmu_paths["FossenVehicle"]) as source, zipfile.ZipFile(exchange, "w") as target:
        for item in source.infolist():
            data = source.read(item.filename)
            if item.filename == "modelDescription.xml":
                text = data.decode()
                start, end = text.index("<CoSimulation"), text.index("</CoSimulation>") + len("</CoSimulation>")
                data = (text[:start] + '<ModelExchange modelIdentifier="FossenVehicle"/>' + text[end:]).encode()
            target.writestr(item, data)
    return {"not_fmu": str(not_fmu), "degrees": str(degrees), "exchange": str(exchange)}


@pytest.mark.parametrize(("overrides", "expected"), [
    (["plant.mapping.outputs.N=nort"], r"plant\.mapping\.outputs\.N: FossenVehicle-fmi2\.fmu: the FMU has no variable "
                                       r"'nort'; did you mean 'north'"),
    (["plant.mapping.inputs.tau_X=north"], r"plant\.mapping\.inputs\.tau_X: FossenVehicle-fmi2\.fmu: variable 'north' "
                                           r"has causality 'output', expected a Float64 \(Real\) input in N"),
    (["plant.mapping.outputs.psi=east"], r"plant\.mapping\.outputs\.psi: FossenVehicle-fmi2\.fmu: variable 'east' has "
                                         r"unit 'm', expected 'rad'"),
    (["plant.mapping.start={{}}"], r"plant\.mapping\.outputs\.N: FossenVehicle-fmi2\.fmu: x0 cannot be set through "
                                   r"'north' \(causality output, initial calculated\)"),
    (["plant.parameters.massx=9"], r"plant\.parameters\.massx: FossenVehicle-fmi2\.fmu: the FMU has no variable 'massx'; "
                                   r"did you mean 'mass'"),
    (["plant.parameters.substeps=1.5"], r"plant\.parameters\.substeps: FossenVehicle-fmi2\.fmu: 1.5 is not a valid "
                                        r"Integer value for 'substeps'"),
    (["plant.parameters.north=1"], r"plant\.parameters\.north: FossenVehicle-fmi2\.fmu: 'north' cannot be given a "
                                   r"start value"),
    (["plant.fmu=NoSuchModel"], r"plant\.fmu: 'NoSuchModel' is neither an \.fmu file nor a shipped FMU"),
    (["plant.vehicle.current_ne=[0.1, 0]", "plant.mapping.current={{}}"],
     r"plant\.mapping\.current: FossenVehicle-fmi2\.fmu: plant\.vehicle\.current_ne is not zero"),
    (["plant.fmu=TypeFeedthrough", "plant.mapping.outputs.N=Int32_output"],
     r"plant\.mapping\.outputs\.N: TypeFeedthrough-fmi2\.fmu: variable 'Int32_output' is of type Integer, "
     r"expected a Float64 \(Real\) output in m"),
    (["plant.fmu={not_fmu}"], r"plant\.fmu: .*notes\.fmu: not an FMU \(not a zip archive\)"),
    (["plant.fmu={degrees}"], r"plant\.mapping\.outputs\.psi: Degrees\.fmu: variable 'yaw' has unit 'deg', expected 'rad'"),
    (["plant.fmu={exchange}"], r"plant\.fmu: .*ModelExchange\.fmu: the FMU has no co-simulation interface"),
], ids=["missing", "causality", "unit", "start", "unknown-parameter", "parameter-type", "parameter-output",
        "not-shipped", "current", "type", "not-fmu", "deg", "no-cosimulation"])
def test_mapping_errors_name_the_field_the_fmu_and_the_variable(tmp_path, fmu_paths, overrides, expected):
    files = broken_copies(tmp_path, fmu_paths)
    cfg = load_scenario("docking_mismatch", [o.format(**files) for o in overrides])
    with pytest.raises(ConfigError, match=rf"scenario 'docking_mismatch', {expected}"):
        open_local_plant(cfg, fmu_paths)


@pytest.mark.parametrize(("overrides", "expected"), [
    (["plant.fmu=null"], r"plant: mapping and parameters need an fmu or an ssp"),
    (["plant.ssp=x.ssp"], r"plant: .*either fmu or ssp, not both"),
    (["plant.fmu=missing/Vehicle.fmu"], r"plant: .*fmu: no such file: missing/Vehicle\.fmu"),
    (["plant.mapping.inputs={tau_X: a, cmd1: b}"], r"plant\.mapping\.inputs: .*expected exactly"),
    (["plant.mapping.outputs={N: north}"], r"plant\.mapping\.outputs: .*expected exactly the states"),
    (["plant.mapping=null"], r"plant: .*a user's plant needs a mapping"),
], ids=["mapping-without-fmu", "fmu-and-ssp", "missing-file", "mixed-inputs", "missing-states", "no-mapping"])
def test_plant_section_errors_are_config_errors_naming_the_file_and_field(overrides, expected):
    # (an error in the very field a --set gave names that --set, issue 23 E; one in the section around it the file)
    given = overrides[0].split("=")[0].replace(".", r"\.")
    with pytest.raises(ConfigError, match=rf"(docking_mismatch\.yaml|--set {given}): {expected}"):
        load_scenario("docking_mismatch", overrides)


def test_a_scenario_without_a_user_plant_keeps_its_run_id():
    """The run id hashes the resolved config without the user-plant fields left at their defaults."""
    cfg = load_scenario("docking")
    dumped = cfg.model_dump(mode="json")
    assert dumped["plant"]["fmu"] is None and dumped["vehicles"][0]["plant"] is None
    canonical = without_unset_user_plants(dumped)
    assert set(canonical["plant"]) == {"fmi_version", "step_s", "vehicle"}
    assert all("plant" not in vehicle for vehicle in canonical["vehicles"])
    assert cfg.run_id() == config_hash(canonical)
    user = load_scenario("docking_mismatch")
    assert without_unset_user_plants(user.model_dump(mode="json"))["plant"]["fmu"] == "FossenVehicle"
    assert user.run_id() != load_scenario("docking_mismatch", ["plant.parameters.substeps=3"]).run_id()


def test_a_copied_fmu_by_path_works_like_the_shipped_name(tmp_path, fmu_paths):
    copy = tmp_path / "my_vehicle.fmu"
    shutil.copy(fmu_paths["FossenVehicle"], copy)
    cfg = load_scenario("docking_mismatch", [f"plant.fmu={copy}"])
    with open_local_plant(cfg, fmu_paths) as plant:
        assert plant.fmus.system.instance("v1.vehicle").path == copy
