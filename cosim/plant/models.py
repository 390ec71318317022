"""What each vehicle's plant is: the shipped Vehicle3DOF, or a user's FMU or SSP checked against its mapping.

:func:`resolve_vehicle_models` turns a scenario's plant section into one
:class:`VehicleModel` per vehicle, before anything is instantiated. For a
user's plant (``plant.fmu`` / ``plant.ssp`` / ``vehicles[i].plant``) it reads
the model description(s) and checks every mapped variable: it exists, has the
causality the signal needs (outputs for the states, inputs for the forces,
commands and current, a start value for x0), is a Float64 / Real scalar, and
has the signal's unit when it declares one (its name, a common spelling of it,
or its SI base units through the FMU's unit definitions: ``deg`` is not
``rad``); every parameter must exist, take a start value and fit its type. An
error names the scenario, the field, the FMU, the variable and what was
expected.

:func:`plant_spec` is what the plants (:mod:`cosim.plant.fmu_plant`) take from a scenario: the
resolved models and the few numbers they need, so that no plant reads the whole config.

:func:`vehicle_fmu_parameters` and :func:`thruster_parameters` are the shipped
FMUs' parameters from a config; :func:`export_vehicle_ssp` writes the shipped
vehicle system (Thrusters4 -> Vehicle3DOF) as an SSP.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from controllers.model import INPUT_NAMES, STATE_NAMES
from controllers.thrusters import DEFAULT_GEOMETRY, THRUSTER_COUNT, ThrusterGeometry
from cosim.clock import to_ns
from cosim.config.plant import (
    COMMAND_SIGNALS,
    CURRENT_SIGNALS,
    FORCE_SIGNALS,
    SIGNAL_UNITS,
    PlantMapping,
    PlantModel,
)
from cosim.config.scenario import ScenarioConfig, VehicleConfig
from cosim.errors import ConfigError, FMUError
from cosim.fmi.fmu import (
    read_fmu_description,
    settable_before_initialization,
    settable_in_initialization,
)
from cosim.fmi.ssp import ComponentSpec, SspSystem, read_ssp, write_ssp
from cosim.fmi.variables import (
    convert_value,
    fmi_type,
    is_float64,
    unknown_variable_message,
    variable_shape,
    variable_unit,
)

#: The shipped vehicle FMU and its component name in every vehicle's plant.
SHIPPED_VEHICLE = "Vehicle3DOF"
VEHICLE_COMPONENT = "vehicle"
#: Unit spellings taken as the same unit.
UNIT_ALIASES = {"N.m": {"N.m", "Nm", "N*m", "N·m", "m.N"}, "1": {"1", ""}}
#: SI base-unit exponents (kg, m, s, rad) of the project's units.
BASE_UNITS = {"m": (0, 1, 0, 0), "rad": (0, 0, 0, 1), "m/s": (0, 1, -1, 0), "rad/s": (0, 0, -1, 1),
              "N": (1, 1, -2, 0), "N.m": (1, 2, -2, 0), "1": (0, 0, 0, 0)}


@dataclass
class VehicleModel:
    """One vehicle's plant, resolved and checked: what to instantiate and which variable is which signal.

    Names are relative to the vehicle (``"vehicle.N"``, ``"Vehicle.N"`` for an
    SSP component); the plant prefixes them with ``"<vehicle name>."``.

    Attributes
    ----------
    fmus : list of (str, Path, dict)
        Component name, FMU file, start values (empty for an SSP: it adds its own).
    states : tuple of str
        The six state outputs, in the order N, E, psi, u, v, r.
    forces, commands : tuple of str or None
        The three force inputs or the four thruster-command inputs (one of them).
    current : tuple of str or None
        The two current inputs, if the plant has them.
    ssp : SspSystem, optional
        The SSP the components come from.
    """

    fmus: list[tuple[str, Path, dict]]
    states: tuple[str, ...]
    forces: tuple[str, ...] | None
    commands: tuple[str, ...] | None
    current: tuple[str, ...] | None
    ssp: SspSystem | None = None
    start_values: dict[str, Any] = field(default_factory=dict)
    isolation: str = "in_process"

    def add_to(self, system, prefix: str, step_ns: int) -> None:
        """Instantiate the components in ``system`` as ``prefix + component`` (in or out of process: :attr:`isolation`)."""
        previous, system.fmu_isolation = system.fmu_isolation, self.isolation
        try:
            if self.ssp is not None:
                self.ssp.add_to(system, step_ns, prefix, self.start_values)
                return
            for name, path, parameters in self.fmus:
                system.add_fmu(prefix + name, path, step_ns, parameters)
        finally:
            system.fmu_isolation = previous

    def close(self) -> None:
        if self.ssp is not None:
            self.ssp.close()


@dataclass
class PlantSpec:
    """What a plant takes from the scenario, resolved once by :func:`plant_spec`.

    The plant built from it owns :attr:`models` and closes them.

    Attributes
    ----------
    models : dict
        Vehicle name -> :class:`VehicleModel`, in the scenario's vehicle order.
    control_step_ns, plant_step_ns : int
        The control period (``controller.dt``) and the vehicle FMUs' step (``plant.step_s``).
    current_ne : tuple of float
        The constant current (``plant.vehicle.current_ne``), north and east.
    shipped_isolation : {"in_process", "process"}
        Where the shipped FMUs around a vehicle (the thrusters) run: out of process only when
        ``plant.isolation`` asks for every FMU.
    thruster_step_s : float
        ``actuation.thruster_step_s`` (the thruster path's command slave and Thrusters4 step).
    thruster_time_constant_s : float or None
        ``actuation.thruster_time_constant_s`` (None: the geometry's).
    thrusters_fmu : Path or None
        The built Thrusters4 FMU, if there is one.
    """

    models: dict[str, VehicleModel]
    control_step_ns: int
    plant_step_ns: int
    current_ne: tuple[float, ...]
    shipped_isolation: str
    thruster_step_s: float
    thruster_time_constant_s: float | None
    thrusters_fmu: Path | None

    def close_models(self) -> None:
        for model in self.models.values():
            model.close()


def plant_spec(cfg: ScenarioConfig, fmu_paths: Mapping[str, Path]) -> PlantSpec:
    """The :class:`PlantSpec` of a validated scenario: every vehicle's model resolved (:func:`resolve_vehicle_models`)."""
    return PlantSpec(resolve_vehicle_models(cfg, fmu_paths), to_ns(cfg.controller.dt), to_ns(cfg.plant.step_s),
                     tuple(cfg.plant.vehicle.current_ne), "process" if cfg.plant.isolation == "process" else "in_process",
                     cfg.actuation.thruster_step_s, cfg.actuation.thruster_time_constant_s, fmu_paths.get("Thrusters4"))


def vehicle_fmu_parameters(cfg: ScenarioConfig, x0) -> dict[str, float]:
    """Vehicle3DOF parameters (rigid body and start state) from the config."""
    v = cfg.plant.vehicle
    params = {f"m{k}{k}": m for k, m in zip((1, 2, 3), v.M)}
    params.update({f"d{k}{k}": d for k, d in zip((1, 2, 3), v.D)})
    params.update({f"dq{k}{k}": d for k, d in zip((1, 2, 3), v.D_quad)})
    params["substeps"] = v.substeps
    params.update({f"{s}0": float(x) for s, x in zip(STATE_NAMES, x0)})
    return params


def thruster_parameters(geometry: ThrusterGeometry = DEFAULT_GEOMETRY, time_constant_s: float | None = None) -> dict[str, float]:
    """Thrusters4 FMU parameters from a geometry (the FMU's defaults for :data:`DEFAULT_GEOMETRY`)."""
    params = {}
    for k in range(THRUSTER_COUNT):
        params[f"x{k + 1}"] = geometry.x[k]
        params[f"y{k + 1}"] = geometry.y[k]
        params[f"angle{k + 1}"] = geometry.angle_deg[k]
    params["max_forward"] = geometry.max_forward_N
    params["max_reverse"] = geometry.max_reverse_N
    params["exponent"] = geometry.exponent
    params["time_constant"] = geometry.time_constant_s if time_constant_s is None else time_constant_s
    return params


def shipped_vehicle_model(cfg: ScenarioConfig, vehicle: VehicleConfig, fmu_paths: Mapping[str, Path]) -> VehicleModel:
    """The shipped Vehicle3DOF with ``plant.vehicle``'s parameters and the vehicle's x0."""
    c = VEHICLE_COMPONENT
    return VehicleModel([(c, fmu_paths[SHIPPED_VEHICLE], vehicle_fmu_parameters(cfg, vehicle.x0))],
                        tuple(f"{c}.{s}" for s in STATE_NAMES), tuple(f"{c}.{s}" for s in INPUT_NAMES), None,
                        tuple(f"{c}.{s}" for s in CURRENT_SIGNALS))


def resolve_vehicle_models(cfg: ScenarioConfig, fmu_paths: Mapping[str, Path]) -> dict[str, VehicleModel]:
    """Every vehicle's :class:`VehicleModel`, user plants checked against their model descriptions.

    Raises
    ------
    ConfigError
        A mapping or a parameter does not fit the FMU (the message names the
        scenario, the field, the FMU, the variable and what was expected), or
        a plant file is not an FMU / SSP.
    """
    models: dict[str, VehicleModel] = {}
    try:
        for index, vehicle in enumerate(cfg.vehicles):
            own = vehicle.plant
            if own is not None:
                models[vehicle.name] = _user_model(cfg, vehicle, own, fmu_paths, f"vehicles.{index}.plant")
            elif cfg.plant.user_plant:
                models[vehicle.name] = _user_model(cfg, vehicle, cfg.plant, fmu_paths, "plant")
            else:
                models[vehicle.name] = shipped_vehicle_model(cfg, vehicle, fmu_paths)
            source = vehicle.plant if vehicle.plant is not None else cfg.plant
            third_party = source.user_plant and not (source.ssp is None and source.fmu in fmu_paths)
            models[vehicle.name].isolation = plant_isolation(cfg.plant.isolation, third_party)
    except BaseException:
        for model in models.values():
            model.close()
        raise
    return models


def plant_isolation(setting: str, third_party: bool) -> str:
    """Where a vehicle's plant FMUs run (``plant.isolation``): ``auto`` puts a user's .fmu file or SSP in a child process.

    The shipped FMUs (also when named as ``plant.fmu``, e.g. ``FossenVehicle``)
    are the project's own, tested, and fast in process; a third-party binary
    may crash or hang, which only a child process contains.
    """
    if setting == "auto":
        return "process" if third_party else "in_process"
    return setting


class _Checker:
    """Looks up mapped names in an FMU or an SSP and raises naming the scenario, the field and the file."""

    def __init__(self, cfg: ScenarioConfig, field_path: str, source: str) -> None:
        self.where = f"scenario {cfg.name!r}, {field_path}"
        self.source = source
        self.descriptions: dict[str, Any] = {}  # component (relative prefix) -> model description
        self.ssp: SspSystem | None = None

    def fail(self, field_path: str, message: str) -> ConfigError:
        return ConfigError(f"{self.where}.{field_path}: {self.source}: {message}")

    def lookup(self, field_path: str, name: str, causality: str) -> tuple[str, Any, Any]:
        """(relative qualified name, FMPy variable, model description) of a mapped name."""
        if self.ssp is not None:
            try:
                targets = self.ssp.resolve(name, causality)
            except ConfigError as error:
                raise self.fail(field_path, str(error).removeprefix(f"{self.ssp.path.name}: ")) from None
            if len(targets) != 1:
                raise self.fail(field_path, f"{name!r} drives {len(targets)} component inputs {targets}; map one")
            component, _, variable_name = targets[0].partition(".")
        else:
            component, variable_name = VEHICLE_COMPONENT, name
        description = self.descriptions[component]
        for variable in description.modelVariables:
            if variable.name == variable_name:
                return f"{component}.{variable_name}", variable, description
        names = [v.name for v in description.modelVariables]
        raise self.fail(field_path, unknown_variable_message(variable_name, "the FMU", names))


def _user_model(cfg: ScenarioConfig, vehicle: VehicleConfig, plant: PlantModel, fmu_paths: Mapping[str, Path],
                field_path: str) -> VehicleModel:
    checker = _Checker(cfg, field_path, "")
    where = f"scenario {cfg.name!r}, {field_path}.{'ssp' if plant.ssp is not None else 'fmu'}"
    path = None if plant.ssp is not None else _fmu_path(plant.fmu, fmu_paths, where)
    try:
        if plant.ssp is not None:
            checker.ssp = read_ssp(plant.ssp)
            checker.source = Path(plant.ssp).name
            checker.descriptions = {name: c.description for name, c in checker.ssp.components.items()}
        else:
            checker.source = path.name
            checker.descriptions = {VEHICLE_COMPONENT: read_fmu_description(path)}
    except (FMUError, ConfigError) as error:
        raise ConfigError(f"{where}: {error}") from None
    try:
        return _mapped_model(cfg, vehicle, plant, checker, path)
    except BaseException:
        if checker.ssp is not None:
            checker.ssp.close()
        raise


def _fmu_path(value: str, fmu_paths: Mapping[str, Path], where: str) -> Path:
    if value in fmu_paths:
        return Path(fmu_paths[value])
    path = Path(value)
    if path.suffix.lower() == ".fmu":
        return path
    raise ConfigError(f"{where}: {value!r} is neither an .fmu file nor a shipped FMU ({', '.join(fmu_paths)})")


def _mapped_model(cfg: ScenarioConfig, vehicle: VehicleConfig, plant: PlantModel, checker: _Checker,
                  path: Path | None) -> VehicleModel:
    mapping: PlantMapping = plant.mapping
    states = tuple(_check_signal(checker, f"mapping.outputs.{s}", mapping.outputs[s], s, "output") for s in STATE_NAMES)
    signals = COMMAND_SIGNALS if mapping.takes_commands else FORCE_SIGNALS
    inputs = tuple(_check_signal(checker, f"mapping.inputs.{s}", mapping.inputs[s], s, "input") for s in signals)
    current = tuple(_check_signal(checker, f"mapping.current.{s}", mapping.current[s], s, "input")
                    for s in CURRENT_SIGNALS) if mapping.current else None
    if any(cfg.plant.vehicle.current_ne) and current is None:
        raise checker.fail("mapping.current", "plant.vehicle.current_ne is not zero but the plant has no current "
                           "inputs: map current_N and current_E")
    start_names = mapping.start or mapping.outputs
    start_values: dict[str, Any] = {}
    for signal, x in zip(STATE_NAMES, vehicle.x0):
        qualified = _check_start(checker, f"mapping.start.{signal}" if mapping.start else f"mapping.outputs.{signal}",
                                 start_names[signal])
        start_values[qualified] = float(x)
    for name, value in plant.parameters.items():
        qualified, variable, description = checker.lookup(f"parameters.{name}", name, "input")
        _check_parameter(checker, f"parameters.{name}", variable, description, value)
        start_values[qualified] = value
    by_component: dict[str, dict] = {}
    for qualified, value in start_values.items():
        component, _, variable_name = qualified.partition(".")
        by_component.setdefault(component, {})[variable_name] = value
    commands = mapping.takes_commands
    if checker.ssp is not None:
        return VehicleModel([], states, None if commands else inputs, inputs if commands else None, current,
                            checker.ssp, start_values)
    return VehicleModel([(VEHICLE_COMPONENT, path, by_component.get(VEHICLE_COMPONENT, {}))], states,
                        None if commands else inputs, inputs if commands else None, current)


def _check_signal(checker: _Checker, field_path: str, name: str, signal: str, causality: str) -> str:
    qualified, variable, description = checker.lookup(field_path, name, causality)
    expected = f"a Float64 (Real) {causality} in {SIGNAL_UNITS[signal]}"
    if variable.causality != causality:
        raise checker.fail(field_path, f"variable {name!r} has causality {variable.causality!r}, expected {expected}")
    if not is_float64(variable.type) or variable_shape(variable):
        shape = f" of shape {variable_shape(variable)}" if variable_shape(variable) else ""
        raise checker.fail(field_path, f"variable {name!r} is of type {variable.type}{shape}, expected {expected}")
    problem = _unit_problem(variable, description, SIGNAL_UNITS[signal])
    if problem:
        raise checker.fail(field_path, f"variable {name!r} {problem}")
    return qualified


def _check_start(checker: _Checker, field_path: str, name: str) -> str:
    qualified, variable, _ = checker.lookup(field_path, name, "input")
    if not (settable_before_initialization(variable) or settable_in_initialization(variable)):
        raise checker.fail(field_path, f"x0 cannot be set through {name!r} (causality {variable.causality}, "
                           f"initial {variable.initial}): map mapping.start to the parameters that hold the start state")
    if not is_float64(variable.type):
        raise checker.fail(field_path, f"variable {name!r} is of type {variable.type}, expected a Float64 (Real) start value")
    return qualified


def _check_parameter(checker: _Checker, field_path: str, variable, description, value: Any) -> None:
    if not (settable_before_initialization(variable) or settable_in_initialization(variable)):
        raise checker.fail(field_path, f"{variable.name!r} cannot be given a start value "
                           f"(causality {variable.causality}, variability {variable.variability})")
    type_ = fmi_type(variable.type, "2.0" if description.fmiVersion == "2.0" else "3.0")
    if type_ is None:
        raise checker.fail(field_path, f"{variable.name!r} is of type {variable.type}, which is not supported")
    try:
        convert_value(variable, type_, value)
    except ValueError as error:
        raise checker.fail(field_path, str(error)) from None


def _unit_problem(variable, description, expected: str) -> str | None:
    """Why a variable's declared unit is not ``expected`` (None: it is, or it declares none)."""
    unit = variable_unit(variable)
    if unit is None or unit == expected or unit in UNIT_ALIASES.get(expected, ()):
        return None
    definitions = {u.name: u for u in getattr(description, "unitDefinitions", [])}
    base = getattr(definitions.get(unit), "baseUnit", None)
    if base is not None and expected in BASE_UNITS:
        exponents = tuple(int(getattr(base, k, 0) or 0) for k in ("kg", "m", "s", "rad"))
        plain = float(getattr(base, "factor", 1.0) or 1.0) == 1.0 and float(getattr(base, "offset", 0.0) or 0.0) == 0.0
        if exponents == BASE_UNITS[expected] and plain:
            return None
    return f"has unit {unit!r}, expected {expected!r}"


# ------------------------------------------------------------------ export


def export_vehicle_ssp(cfg: ScenarioConfig, vehicle_name: str, fmu_paths: Mapping[str, Path], out: Path,
                       stop_time: float | None = None) -> Path:
    """Write the shipped vehicle system of one vehicle as an SSP: Thrusters4 -> Vehicle3DOF with its parameters.

    System inputs ``cmd1 .. cmd4`` drive the thrusters, whose ``tau_X, tau_Y,
    tau_N`` drive the vehicle, whose states are the system outputs ``N .. r``;
    the parameters (the vehicle's rigid body and x0 from the scenario, the
    thruster geometry and lag) are one system-level ``.ssv``.

    Raises
    ------
    ConfigError
        Unknown vehicle name.
    """
    vehicles = {v.name: v for v in cfg.vehicles}
    if vehicle_name not in vehicles:
        raise ConfigError(f"--vehicle: no vehicle {vehicle_name!r} in scenario {cfg.name!r} ({', '.join(vehicles)})")
    commands = tuple(f"cmd{k}" for k in range(1, THRUSTER_COUNT + 1))
    thrusters = ComponentSpec("Thrusters", Path(fmu_paths["Thrusters4"]),
                              tuple((c, "input", "Real", None) for c in commands)
                              + tuple((t, "output", "Real", SIGNAL_UNITS[t]) for t in INPUT_NAMES))
    vehicle = ComponentSpec("Vehicle", Path(fmu_paths[SHIPPED_VEHICLE]),
                            tuple((t, "input", "Real", SIGNAL_UNITS[t]) for t in INPUT_NAMES)
                            + tuple((s, "output", "Real", SIGNAL_UNITS[s]) for s in STATE_NAMES))
    parameters = {f"Thrusters.{n}": float(v)
                  for n, v in thruster_parameters(time_constant_s=cfg.actuation.thruster_time_constant_s).items()}
    parameters.update({f"Vehicle.{n}": v for n, v in vehicle_fmu_parameters(cfg, vehicles[vehicle_name].x0).items()})
    connections = ([(c, f"Thrusters.{c}") for c in commands] + [(f"Thrusters.{t}", f"Vehicle.{t}") for t in INPUT_NAMES]
                   + [(f"Vehicle.{s}", s) for s in STATE_NAMES])
    system_connectors = ([(c, "input", "Real", None) for c in commands]
                         + [(s, "output", "Real", SIGNAL_UNITS[s]) for s in STATE_NAMES])
    try:
        return write_ssp(out, "VehicleSystem", (thrusters, vehicle), system_connectors, connections, parameters,
                         stop_time)
    except OSError as error:
        raise FMUError(f"cannot write {out}: {error}") from None
