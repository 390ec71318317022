"""Configuration of the thruster command path (scenario key ``actuation``) and of telemetry out.

:class:`ActuationConfig`: how the controller's tau reaches the plant.
``direct`` (tau straight to the Vehicle3DOF inputs), ``dronecan`` (allocation
-> ``esc.RawCommand`` frames on a python-can bus -> ESC endpoint ->
``Thrusters4`` FMU -> Vehicle3DOF) or ``mavlink`` (ArduSub-style
``MANUAL_CONTROL`` over loopback UDP -> decoded on the plant side ->
allocation -> ``Thrusters4`` -> Vehicle3DOF).

The thruster geometry is always :data:`controllers.thrusters.DEFAULT_GEOMETRY`
(the ``Thrusters4`` FMU's defaults); only the thruster time constant can be
overridden (``actuation.thruster_time_constant_s``, e.g. 0 to isolate the
effect of quantization and frame timing from the thruster lag).

Buses
-----
All vehicles share one CAN bus (``actuation.bus``, a
:class:`links.dronecan.bus.CanBusConfig`; a ``virtual`` bus may omit its
channel, and every run then gets a channel name of its own). Vehicle ``k`` (0-based, in
scenario order) sends RawCommand from node ``controller_node_id + k`` and its
ESC endpoint has node id ``esc_node_id + k`` and accepts RawCommand only from
its own controller node; each vehicle's thrusters are ESC indices
``esc_indices`` (default 0..3, geometry order). On the shared bus, frames of
all vehicles are serialized one after the other at ``bus.bitrate``.
A real ESC obeys RawCommand from any node: on real hardware give each vehicle
its own bus with ``actuation.vehicles.<name>.channel``.
"""

from __future__ import annotations

from typing import Literal

from pydantic import Field, StrictInt, field_validator

from controllers.thrusters import THRUSTER_COUNT
from cosim.config.base import StrictModel
from links.dronecan.bus import CanBusConfig
from links.dronecan.node import check_esc_indices
from links.errors import BusError
from links.mavlink.connection import parse_connection


def _check_esc_indices(value: list[int]) -> list[int]:
    check_esc_indices(value, THRUSTER_COUNT)
    return value


class VehicleActuation(StrictModel):
    """Per-vehicle overrides of the bus layout."""

    esc_indices: list[int] | None = None
    channel: str | int | None = Field(None, description="This vehicle's own bus channel instead of the shared one.")

    @field_validator("esc_indices")
    @classmethod
    def _indices(cls, value: list[int] | None) -> list[int] | None:
        return None if value is None else _check_esc_indices(value)


def _check_connection(value: str) -> str:
    try:
        parse_connection(value)
    except BusError as error:
        raise ValueError(str(error)) from None
    return value


class MavlinkActuation(StrictModel):
    """``actuation.mode: mavlink``: MANUAL_CONTROL per vehicle.

    Without ``autopilots`` (simulation, and ``cosim hil`` in process) each
    vehicle is an ArduSub-like decoder on a loopback UDP pair. With
    ``autopilots`` (``cosim hil`` only) each vehicle is an ArduSub autopilot at
    a mavutil connection string: the controller is its ground station (see
    :mod:`cosim.plant.ardusub`).
    """

    host: str = "127.0.0.1"
    base_port: int | None = Field(
        None, ge=1024, le=65000,
        description="Vehicle k listens on base_port + k; default: free ports picked at start (parallel runs do not collide).",
    )
    gcs_heartbeat_hz: float = Field(1.0, gt=0)
    autopilots: dict[str, str] = Field(
        default_factory=dict,
        description="cosim hil: vehicle name -> the connection to its ArduSub autopilot, as mavutil takes it "
                    "(udpin:0.0.0.0:14550, udpout:192.168.2.2:14550, tcp:127.0.0.1:5760, /dev/ttyACM0,115200).",
    )
    system_ids: dict[str, StrictInt] = Field(
        default_factory=dict,
        description="cosim hil: vehicle name -> its autopilot's MAVLink system id (ArduSub SYSID_THISMAV, 1..254); "
                    "default vehicle k (from 0) is k + 1, as the emulator. Each vehicle is bound to it: another "
                    "system's autopilot on the port is refused, never armed or commanded.",
    )
    autopilot_component: int = Field(1, ge=1, le=255,
                                     description="The autopilot's MAVLink component id (MAV_COMP_ID_AUTOPILOT1 = 1).")
    heartbeat_timeout_s: float = Field(
        10.0, gt=0, description="Wait this long for each autopilot's HEARTBEAT (a spawned emulator: emulator.startup_timeout_s).",
    )
    command_timeout_s: float = Field(5.0, gt=0, description="Wait this long for the mode change and arming to be confirmed.")
    state_rate_hz: float = Field(50.0, gt=0, description="ATTITUDE and LOCAL_POSITION_NED rate asked of each autopilot.")

    @field_validator("autopilots")
    @classmethod
    def _connections(cls, value: dict[str, str]) -> dict[str, str]:
        for name, connection in value.items():
            try:
                _check_connection(connection)
            except ValueError as error:
                raise ValueError(f"{name}: {error}") from None
        if len(set(value.values())) != len(value):
            raise ValueError(f"every vehicle needs its own autopilot connection, got {value}")
        return value

    @field_validator("system_ids")
    @classmethod
    def _system_ids(cls, value: dict[str, int]) -> dict[str, int]:
        for name, system in value.items():
            if isinstance(system, bool) or not 1 <= system <= 254:
                raise ValueError(f"{name}: a MAVLink system id of an autopilot is 1..254 (255 is the ground station), "
                                 f"got {system}")
        return value

    def system_id(self, names: list[str], name: str) -> int:
        """The autopilot system id vehicle ``name`` is bound to (``system_ids``, else its index + 1)."""
        return self.system_ids.get(name, names.index(name) + 1)


class ActuationConfig(StrictModel):
    """How the controller's tau reaches the plant (see the module docstring)."""

    mode: Literal["direct", "dronecan", "mavlink"] = "direct"
    bus: CanBusConfig = CanBusConfig()
    controller_node_id: int = Field(10, ge=1, le=127, description="Node id of vehicle 0's controller (vehicle k: + k).")
    esc_node_id: int = Field(20, ge=1, le=127, description="Node id of vehicle 0's ESC endpoint (vehicle k: + k).")
    esc_indices: list[int] = Field(default_factory=lambda: list(range(THRUSTER_COUNT)))
    priority: int = Field(16, ge=0, le=31, description="DroneCAN transfer priority of the RawCommand frames.")
    esc_status: bool = Field(False, description="ESC endpoints answer each RawCommand with esc.Status.")
    node_id_allocation: bool = Field(
        False, description="cosim hil: the controller serves DroneCAN dynamic node-ID requests (ESCs without a static ID).",
    )
    thruster_step_s: float = Field(0.001, gt=0, description="Thrusters4 FMU communication step [s].")
    thruster_time_constant_s: float | None = Field(None, ge=0, description="Override of the thruster lag (default: geometry).")
    vehicles: dict[str, VehicleActuation] = Field(default_factory=dict)
    mavlink: MavlinkActuation = MavlinkActuation()

    @field_validator("esc_indices")
    @classmethod
    def _indices(cls, value: list[int]) -> list[int]:
        return _check_esc_indices(value)


class GeodeticOriginConfig(StrictModel):
    """Where the scenario's north = east = 0 is on the Earth (WGS-84)."""

    lat: float = Field(..., ge=-90, le=90, description="Latitude [deg].")
    lon: float = Field(..., ge=-180, le=180, description="Longitude [deg].")
    alt_m: float = Field(0.0, description="Altitude of the vehicles' plane above mean sea level [m] (negative: below).")


class TelemetryConfig(StrictModel):
    """MAVLink telemetry out per vehicle: HEARTBEAT (MAV_TYPE_SUBMARINE), SYS_STATUS, LOCAL_POSITION_NED, ATTITUDE.

    With ``origin`` also GLOBAL_POSITION_INT (a ground station's map); with
    ``named_values`` also NAMED_VALUE_FLOAT ``DOCK_DIST`` (distance between the
    docking pair [m]) and ``BRG_VIOL`` (this vehicle's worst camera bearing
    outside its cone now [deg]).
    """

    connection: str = Field("udpout:127.0.0.1:14550", description="A mavutil connection string.")
    rate_hz: float = Field(10.0, gt=0)
    heartbeat_rate_hz: float = Field(1.0, gt=0)
    origin: GeodeticOriginConfig | None = Field(None, description="Geodetic origin: GLOBAL_POSITION_INT is sent (off when null).")
    named_values: bool = Field(False, description="Send NAMED_VALUE_FLOAT DOCK_DIST and BRG_VIOL.")

    @field_validator("connection")
    @classmethod
    def _parse(cls, value: str) -> str:
        return _check_connection(value)
