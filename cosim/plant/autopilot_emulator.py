"""``cosim autopilot-emulator``: an emulator of ArduSub autopilots (one per vehicle) plus their plant, in real time.

**An emulator, not ArduSub.** Each vehicle is a
:class:`~links.mavlink.ardusub.ArduSubEmulator` on its own MAVLink connection
(system id k + 1, as SYSID_THISMAV), which implements the ArduSub behaviour the
controller depends on: HEARTBEAT (MAV_TYPE_SUBMARINE, ArduPilot, custom mode),
SET_MODE (MANUAL = 19 and the other ArduSub mode numbers), arming with
MAV_CMD_COMPONENT_ARM_DISARM and a pre-arm check (a ground-station HEARTBEAT),
MANUAL_CONTROL from SYSID_MYGCS only, the pilot-input failsafe
(FS_PILOT_INPUT / FS_PILOT_TIMEOUT) and the GCS failsafe, ATTITUDE and
LOCAL_POSITION_NED at the interval MAV_CMD_SET_MESSAGE_INTERVAL asks for.
Armed in MANUAL, the pilot's axes are mixed into the four thruster commands
(:class:`~cosim.actuation.esc.MixerSlave`) that drive the ``Thrusters4`` ->
``Vehicle3DOF`` FMUs, stepped against the wall clock; in any other state it
holds neutral.

A vehicle's connection is what the vehicle side of a real ArduSub uses, e.g.
``udpout:127.0.0.1:14551`` toward a ground station listening on
``udpin:127.0.0.1:14551``. SIGTERM / SIGINT end it cleanly.
"""

from __future__ import annotations

import sys
from collections.abc import Callable, Sequence
from dataclasses import dataclass

from controllers.allocation import TauNormalization, ThrustAllocator
from cosim.actuation.esc import MixerSlave
from cosim.clock import to_ns
from cosim.config.scenario import ScenarioConfig
from cosim.errors import ConfigError
from cosim.plant.esc_emulator import run_in_real_time
from cosim.plant.fmu_plant import ThrusterPlant
from cosim.plant.models import plant_spec
from links.mavlink.ardusub import ArduSubEmulator, ArduSubParameters
from links.mavlink.endpoint import MavlinkEndpoint

READY_LINE = "autopilot-emulator: ready"


@dataclass(frozen=True)
class AutopilotEmulatorOptions:
    """How the emulator runs (``cosim autopilot-emulator``'s options)."""

    step_s: float = 0.005
    duration_s: float | None = None
    parameters: ArduSubParameters = ArduSubParameters()


def run_autopilot_emulator(cfg: ScenarioConfig, fmu_paths: dict, connections: Sequence[str],
                           options: AutopilotEmulatorOptions = AutopilotEmulatorOptions(),
                           should_stop: Callable[[], bool] = lambda: False,
                           log: Callable[[str], None] = lambda text: print(text, file=sys.stderr, flush=True)) -> dict:
    """Run the emulated autopilots until ``should_stop()`` or ``options.duration_s``; return counters.

    Raises
    ------
    ConfigError
        If there is not one connection per vehicle.
    BusError, LinkConfigError
        Before anything runs: a connection that cannot be opened, a bad parameter.
    """
    names = [v.name for v in cfg.vehicles]
    if len(connections) != len(names):
        raise ConfigError(f"autopilot-emulator: {len(connections)} --connection given for {len(names)} vehicles {names}")
    mapping = TauNormalization(tuple(cfg.controller.tau_max))
    endpoints: list[MavlinkEndpoint] = []
    plant = None
    try:
        autopilots = {}
        for k, (name, connection) in enumerate(zip(names, connections)):
            endpoints.append(MavlinkEndpoint(connection, source_system=k + 1))
            autopilots[name] = ArduSubEmulator(endpoints[-1], options.parameters)
        slaves = {name: MixerSlave(f"{name}.autopilot", mapping, ThrustAllocator()) for name in names}
        plant = ThrusterPlant(plant_spec(cfg, fmu_paths), slaves, master_step_ns=to_ns(options.step_s))
        log(f"{READY_LINE} (vehicles {', '.join(names)} on {', '.join(connections)})")
        io = _AutopilotIO(plant, autopilots, log)
        counters = run_in_real_time(plant, options.step_s, options.duration_s, io, should_stop, log,
                                    "autopilot-emulator")
        log(f"autopilot-emulator: stopped after {counters['emulator_steps'] * options.step_s:.2f} s")
        return counters
    finally:
        if plant is not None:
            plant.close()
        for endpoint in endpoints:
            endpoint.close()


class _AutopilotIO:
    """Each step: every autopilot reads its messages, runs its failsafes, mixes, and sends what is due."""

    def __init__(self, plant: ThrusterPlant, autopilots: dict[str, ArduSubEmulator], log) -> None:
        self.plant, self.autopilots, self.log = plant, autopilots, log
        self._logged = {name: 0 for name in autopilots}

    def __call__(self, t_ns: int) -> None:
        states = self.plant.states()
        for name, autopilot in self.autopilots.items():
            autopilot.poll()
            autopilot.check_failsafes()
            self.plant.slaves[name].set_axes(autopilot.pilot_axes())
            autopilot.send_due(t_ns // 1_000_000, states[name])
            for event in autopilot.events[self._logged[name]:]:
                self.log(f"autopilot-emulator: {name}: {event}")
            self._logged[name] = len(autopilot.events)
