"""The plant section of a scenario: the shipped Vehicle3DOF, or a user's FMU or SSP with a mapping.

By default every vehicle is the shipped ``Vehicle3DOF`` FMU with the
parameters of ``plant.vehicle`` (which is also the controllers' model). A
user's plant replaces it, for all vehicles (``plant.fmu`` / ``plant.ssp``) or
for one (``vehicles[i].plant``)::

    plant:
      fmu: my_vehicle.fmu              # a path, or a shipped FMU by name (FossenVehicle)
      mapping:
        outputs: {N: north, E: east, psi: yaw, u: surge_velocity, v: sway_velocity, r: yaw_rate}
        inputs: {tau_X: force_surge, tau_Y: force_sway, tau_N: moment_yaw}   # or cmd1 .. cmd4
        current: {current_N: current_north, current_E: current_east}        # optional
        start: {N: initial_north, ...}   # where x0 goes (default: the output variables)
      parameters: {mass: 8.0}           # start values

The controllers keep the project's model (``plant.vehicle``): a mismatch
between the two is what such a scenario measures. This module checks the
shape of the section; :mod:`cosim.plant.models` checks the mapping
against the FMU's model description before anything runs.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any, Literal, Optional

from pydantic import Field, field_validator, model_validator

from cosim.config.base import NonNegVec3, Point2, PositiveVec3, StrictModel

STATE_SIGNALS = ("N", "E", "psi", "u", "v", "r")
FORCE_SIGNALS = ("tau_X", "tau_Y", "tau_N")
COMMAND_SIGNALS = ("cmd1", "cmd2", "cmd3", "cmd4")
CURRENT_SIGNALS = ("current_N", "current_E")
#: The unit each signal has in the project (checked against a mapped variable's declared unit).
SIGNAL_UNITS = {"N": "m", "E": "m", "psi": "rad", "u": "m/s", "v": "m/s", "r": "rad/s",
                "tau_X": "N", "tau_Y": "N", "tau_N": "N.m", "current_N": "m/s", "current_E": "m/s",
                **dict.fromkeys(COMMAND_SIGNALS, "1")}


class VehiclePlantConfig(StrictModel):
    """Parameters of the Vehicle3DOF FMU (and of the controllers' model)."""

    M: PositiveVec3 = (10.0, 10.0, 1.0)
    D: NonNegVec3 = (30.0, 30.0, 1.0)
    D_quad: NonNegVec3 = (0.0, 0.0, 0.0)
    substeps: int = Field(1, ge=1)
    current_ne: Point2 = (0.0, 0.0)


class PlantMapping(StrictModel):
    """Which variable of the user's plant is which signal of the project."""

    outputs: dict[str, str] = Field(description="N, E, psi, u, v, r -> output variables.")
    inputs: dict[str, str] = Field(description="tau_X, tau_Y, tau_N (or cmd1 .. cmd4) -> input variables.")
    current: dict[str, str] = Field(default_factory=dict, description="current_N, current_E -> input variables.")
    start: dict[str, str] = Field(default_factory=dict, description="N .. r -> where x0 is set (default: the outputs).")

    @field_validator("outputs", "start")
    @classmethod
    def _every_state(cls, value: dict[str, str], info) -> dict[str, str]:
        if info.field_name == "start" and not value:
            return value
        if set(value) != set(STATE_SIGNALS):
            raise ValueError(f"expected exactly the states {list(STATE_SIGNALS)}, got {list(value)}")
        return value

    @field_validator("inputs")
    @classmethod
    def _forces_or_commands(cls, value: dict[str, str]) -> dict[str, str]:
        if set(value) not in (set(FORCE_SIGNALS), set(COMMAND_SIGNALS)):
            raise ValueError(f"expected exactly {list(FORCE_SIGNALS)} or exactly {list(COMMAND_SIGNALS)}, got {list(value)}")
        return value

    @field_validator("current")
    @classmethod
    def _current_names(cls, value: dict[str, str]) -> dict[str, str]:
        if value and set(value) != set(CURRENT_SIGNALS):
            raise ValueError(f"expected both of {list(CURRENT_SIGNALS)} (or none), got {list(value)}")
        return value

    @property
    def takes_commands(self) -> bool:
        """Whether the plant's inputs are the four thruster commands (else the generalized forces)."""
        return set(self.inputs) == set(COMMAND_SIGNALS)


class PlantModel(StrictModel):
    """A user's plant for one vehicle (``vehicles[i].plant``): an FMU or an SSP, its mapping, its start values."""

    fmu: Optional[str] = Field(None, description="An .fmu path (relative to the working folder) or a shipped FMU name.")
    ssp: Optional[str] = Field(None, description="An .ssp path (relative to the working folder).")
    mapping: Optional[PlantMapping] = None
    parameters: dict[str, Any] = Field(default_factory=dict, description="Start values by variable name.")

    @model_validator(mode="after")
    def _one_source_with_a_mapping(self) -> "PlantModel":
        if self.fmu is not None and self.ssp is not None:
            raise ValueError("give either fmu or ssp, not both")
        if self.fmu is None and self.ssp is None:
            if self.mapping is not None or self.parameters:
                raise ValueError("mapping and parameters need an fmu or an ssp to apply to")
            if type(self) is PlantModel:
                raise ValueError("a vehicle's plant needs an fmu or an ssp")
            return self
        if self.mapping is None:
            raise ValueError(f"{'fmu' if self.fmu is not None else 'ssp'}: a user's plant needs a mapping "
                             "(outputs N .. r, inputs tau_X .. tau_N or cmd1 .. cmd4)")
        _check_path(self.ssp, ".ssp", "ssp")
        if self.fmu is not None and (self.fmu.lower().endswith(".fmu") or "/" in self.fmu or "\\" in self.fmu):
            _check_path(self.fmu, ".fmu", "fmu")
        return self

    @property
    def user_plant(self) -> bool:
        """Whether this names a user's FMU or SSP (else: the shipped Vehicle3DOF)."""
        return self.fmu is not None or self.ssp is not None



USER_PLANT_FIELDS = ("fmu", "ssp", "mapping", "parameters")
#: Plant fields that change where a run executes, not what it computes: never part of the run id.
EXECUTION_FIELDS = ("isolation",)


def without_unset_user_plants(resolved: dict) -> dict:
    """A resolved scenario (``model_dump(mode="json")``) without the user-plant fields left at their defaults.

    The run id hashes this form, so a scenario without a user's plant keeps the
    id it had before ``plant.fmu`` / ``plant.ssp`` / ``vehicles[i].plant`` existed;
    ``plant.isolation`` (:data:`EXECUTION_FIELDS`) is left out too: the same run in
    or out of process computes the same numbers.
    """
    out = dict(resolved)
    plant = {k: v for k, v in out.get("plant", {}).items()
             if not (k in USER_PLANT_FIELDS and not v) and k not in EXECUTION_FIELDS}
    out["plant"] = plant
    out["vehicles"] = [{k: v for k, v in vehicle.items() if not (k == "plant" and v is None)}
                       for vehicle in out.get("vehicles", [])]
    return out


def _check_path(value: str | None, suffix: str, field: str) -> None:
    if value is None:
        return
    path = Path(value)
    if path.suffix.lower() != suffix:
        raise ValueError(f"{field}: expected a {suffix} file, got {value!r}")
    if not path.is_file():
        raise ValueError(f"{field}: no such file: {value} (relative paths start from the working folder "
                         f"{Path.cwd()})")


class PlantConfig(PlantModel):
    """The plant FMUs and how the master steps them (``fmu`` / ``ssp``: a user's plant for every vehicle)."""

    fmi_version: Literal["2.0", "3.0"] = "2.0"
    isolation: Literal["auto", "in_process", "process"] = Field(
        "auto", description="Where the plant FMUs run: auto (a user's FMU or SSP in a child process, the shipped "
                            "FMUs in this one), in_process (all here: fastest, but a native crash or a hang of an "
                            "FMU ends or wedges the run) or process (all in child processes).")
    step_s: float = Field(0.005, gt=0, description="FMU communication step [s]; must divide controller.dt.")
    vehicle: VehiclePlantConfig = VehiclePlantConfig()
