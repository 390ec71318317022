"""A ``hil_configs/*.yaml`` file: a scenario reference with overrides, the bus, telemetry, the runtime.

See :mod:`cosim.hil.runtime` for what the runtime does with it.
"""

from __future__ import annotations

from pathlib import Path
from typing import Literal

from pydantic import Field, model_validator

from cosim.config.actuation import ActuationConfig, TelemetryConfig
from cosim.config.base import StrictModel, apply_overrides, read_yaml, validate
from cosim.config.scenario import (
    ScenarioConfig,
    check_duration,
    resolve_scenario_path,
    validate_scenario,
)
from cosim.errors import ConfigError


class EmulatorConfig(StrictModel):
    """The ESC + plant emulator child process (``cosim esc-emulator``)."""

    spawn: bool = Field(False, description="Spawn `cosim esc-emulator` as a child process and stop it at the end.")
    state_port: int = Field(14570, ge=1024, le=65535, description="UDP port the emulator sends vehicle state to.")
    step_s: float = Field(0.005, gt=0, description="Real-time step of the emulator's plant loop [s].")
    state_rate_hz: float = Field(100.0, gt=0, description="Rate of LOCAL_POSITION_NED + ATTITUDE back to the controller.")
    startup_timeout_s: float = Field(30.0, gt=0, description="Wait this long for the first vehicle state (and every ESC node).")
    dynamic_node_id: bool = Field(False, description="The emulator's ESC nodes ask for their node ID by dynamic allocation.")
    require_arming: bool = Field(False, description="The emulator's ESCs give no thrust until ArmingStatus says FULLY_ARMED.")


class RuntimeConfig(StrictModel):
    """Real-time pacing and watchdog."""

    max_consecutive_misses: int = Field(5, ge=1, description="Watchdog: this many consecutive deadline misses stop the run.")
    state_timeout_s: float = Field(0.5, gt=0, description="Watchdog: no vehicle state for this long stops the run.")
    can_log: Literal["asc", "blf"] = "asc"
    nice: int | None = Field(
        None, ge=-20, le=19,
        description="Nice value for the controller and the emulator child (negative needs CAP_SYS_NICE; else a warning).",
    )
    realtime_priority: int | None = Field(
        None, ge=1, le=99,
        description="SCHED_FIFO priority for the controller and the emulator child (Linux; needs CAP_SYS_NICE; else a warning).",
    )
    required_on_time_fraction: float = Field(0.99, ge=0, le=1, description="Documented bench criterion (reported).")
    esc_timeout_s: float = Field(
        2.0, gt=0,
        description="Watchdog (DroneCAN bus): an ESC node whose NodeStatus, or (with actuation.esc_status) esc.Status, "
                    "is silent this long stops the run.",
    )
    bus_check_s: float = Field(
        2.0, ge=0,
        description="DroneCAN bus: listen this long, sending nothing, for node-ID clashes before the controller's nodes go live.",
    )


class HilSettings(StrictModel):
    """What a HIL run takes from its file beside the scenario: the emulator and the runtime.

    The file's ``actuation`` and ``telemetry`` sections go into the scenario
    (:func:`load_hil_config`), which is then the one place they are read.
    """

    emulator: EmulatorConfig = EmulatorConfig()
    runtime: RuntimeConfig = RuntimeConfig()


class HilConfig(HilSettings):
    """A ``hil_configs/*.yaml`` file: the HIL settings and the scenario sections it sets."""

    scenario: str = Field("docking", description="A shipped scenario name or a YAML path.")
    overrides: list[str] = Field(default_factory=list, description="`dotted.path=VALUE` items applied to the scenario.")
    duration_s: float | None = Field(None, gt=0)
    actuation: ActuationConfig = ActuationConfig(mode="dronecan")
    telemetry: TelemetryConfig | None = None

    @model_validator(mode="after")
    def _consistent(self) -> HilConfig:
        if self.actuation.mode == "direct":
            raise ValueError("actuation.mode: a HIL run needs a command path, 'dronecan' or 'mavlink', got 'direct'")
        autopilots = self.actuation.mavlink.autopilots
        if self.emulator.spawn and self.actuation.mode == "mavlink":
            if not autopilots:
                raise ValueError("emulator.spawn: with actuation.mode: mavlink the emulator is the autopilots'; "
                                 "set actuation.mavlink.autopilots (udpin:127.0.0.1:PORT per vehicle)")
            not_udpin = {n: c for n, c in autopilots.items() if not c.startswith("udpin:")}
            if not_udpin:
                raise ValueError(f"emulator.spawn: the autopilot emulator sends to udpin connections; got {not_udpin}")
        if self.emulator.spawn and self.actuation.mode == "dronecan" and self.actuation.bus.interface == "virtual":
            raise ValueError("emulator.spawn: a 'virtual' bus does not cross processes; use udp_multicast (or a real bus)")
        return self


def load_hil_config(path: str | Path, duration_s: float | None = None) -> tuple[HilSettings, ScenarioConfig]:
    """Read and validate a HIL config and the scenario it references.

    The scenario gets the HIL file's ``overrides`` (applied in order), its
    ``actuation`` and ``telemetry`` sections, and the duration (``--duration`` over the file's
    ``duration_s`` over the scenario's). Errors name the file and the field.
    Returns the HIL settings and the scenario, which alone holds the actuation.
    """
    path = Path(path)
    if not path.is_file():
        raise ConfigError(f"{path}: no such HIL config file")
    hil = validate(HilConfig, read_yaml(path), str(path))
    scenario_ref = hil.scenario
    candidate = path.parent / scenario_ref
    if scenario_ref.endswith((".yaml", ".yml", ".json")) and candidate.is_file():
        scenario_ref = str(candidate)
    scenario_path = resolve_scenario_path(scenario_ref)
    scenario = apply_overrides(read_yaml(scenario_path), hil.overrides)
    scenario["actuation"] = hil.actuation.model_dump(mode="json")
    if hil.telemetry is not None:
        scenario["telemetry"] = hil.telemetry.model_dump(mode="json")
    check_duration(duration_s)
    duration = duration_s if duration_s is not None else hil.duration_s
    if duration is not None:
        scenario["duration_s"] = duration
    cfg = validate_scenario(scenario, f"{path} -> {scenario_path}")
    autopilots = hil.actuation.mavlink.autopilots
    names = [v.name for v in cfg.vehicles]
    if autopilots and set(autopilots) != set(names):
        raise ConfigError(f"{path}: actuation.mavlink.autopilots: expected one connection for each vehicle {names}, "
                          f"got {sorted(autopilots)}")
    unknown = sorted(set(hil.actuation.mavlink.system_ids) - set(names))
    if unknown:
        raise ConfigError(f"{path}: actuation.mavlink.system_ids: no vehicle named {', '.join(unknown)} (vehicles {names})")
    return HilSettings(emulator=hil.emulator, runtime=hil.runtime), cfg
