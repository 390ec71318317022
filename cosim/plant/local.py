"""The plant in this process, as the control loop sees it: FMUs, and the thruster path's both sides.

:func:`open_local_plant` builds what a scenario's ``actuation.mode`` asks for:

* ``direct``: a :class:`~cosim.plant.fmu_plant.VehiclePlant`; tau goes to its inputs;
* ``dronecan``: a :class:`~cosim.plant.fmu_plant.ThrusterPlant` whose ESC slaves
  decode the RawCommand frames a :class:`~cosim.actuation.commands.DroneCanController`
  sends on a python-can bus;
* ``mavlink``: the same with ArduSub-like MANUAL_CONTROL slaves and a
  :class:`~cosim.actuation.commands.MavlinkController` over loopback UDP.

On the virtual clock (:class:`~cosim.actuation.buses.VirtualFrames`, ``cosim run``)
the frames are timed by their serialization; on the wall clock
(:class:`~cosim.actuation.buses.WallFrames`, ``cosim hil`` with the plant in process)
by when they were sent. Either way the plant only sees what its slaves decode.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from controllers.allocation import TauNormalization, ThrustAllocator
from cosim.actuation.buses import VirtualFrames, shutdown_all, vehicle_buses
from cosim.actuation.commands import DroneCanController, MavlinkController
from cosim.actuation.esc import open_esc_slaves, open_manual_control_slaves
from cosim.config.scenario import ScenarioConfig
from cosim.errors import ConfigError
from cosim.plant.fmu_plant import ThrusterPlant, VehiclePlant
from cosim.plant.models import plant_spec
from links.mavlink.connection import free_ports
from links.mavlink.endpoint import GCS_SYSTEM_ID, MavlinkEndpoint


class LocalPlant:
    """FMUs in this process and (thruster path) the controller's connections to them.

    Parameters
    ----------
    fmus : VehiclePlant or ThrusterPlant
        The plant itself.
    controller_side : DroneCanController or MavlinkController, optional
        The command path (None: ``direct``, tau written to the FMU inputs).
    resources : list
        What else to close after the plant (the slaves' buses or endpoints).
    """

    def __init__(self, fmus, controller_side=None, resources=()) -> None:
        self.fmus = fmus
        self.controller_side = controller_side
        self._resources = list(resources)

    @property
    def names(self) -> list[str]:
        return self.fmus.names

    def states(self) -> dict[str, np.ndarray]:
        return self.fmus.states()

    def apply(self, t_ns: int, taus: dict[str, np.ndarray]) -> dict | None:
        """tau to the FMU inputs (``direct``), or allocated and sent as frames (the slaves decode them)."""
        if self.controller_side is None:
            self.fmus.set_tau(taus)
            return None
        return self.controller_side.send(t_ns, taus)

    def send_zero(self) -> None:
        """Zero thrust for every vehicle (a zero RawCommand, or MANUAL_CONTROL neutral)."""
        if self.controller_side is None:
            self.fmus.set_tau({n: np.zeros(3) for n in self.names})
        else:
            self.controller_side.send_zero(self.fmus.time_ns)

    def stop(self, watchdog_fired: bool) -> None:
        """A stop (HIL): zero thrust for every vehicle (:meth:`send_zero`)."""
        self.send_zero()

    def advance_to(self, t_ns: int) -> None:
        self.fmus.advance_to(t_ns)

    def metrics(self) -> dict:
        """Counters of the command path and of the slaves, merged into metrics.json."""
        if self.controller_side is None:
            return {}
        slaves = self.fmus.slaves.values()
        out = {"actuation_mode": "dronecan" if isinstance(self.controller_side, DroneCanController) else "mavlink"}
        out.update(self.controller_side.metrics())
        if out["actuation_mode"] == "dronecan":
            out["esc_commands_decoded"] = sum(s.decoded for s in slaves)
            out["esc_frames_dropped"] = sum(
                s.endpoint.counters.malformed_frames + s.endpoint.counters.bad_transfers + s.endpoint.counters.orphan_frames
                for s in slaves
            )
            out["esc_status_sent"] = sum(s.status_sent for s in slaves)
        else:
            out["manual_control_decoded"] = sum(s.received for s in slaves)
        return out

    def close(self) -> None:
        try:
            self.fmus.close()
        finally:
            if self.controller_side is not None:
                self.controller_side.close()
            for resource in self._resources:  # the slaves' CAN buses or MAVLink endpoints
                try:
                    resource.shutdown() if hasattr(resource, "shutdown") else resource.close()
                except Exception:  # noqa: BLE001 - closing must not mask the original error
                    pass

    def __enter__(self) -> LocalPlant:
        return self

    def __exit__(self, *exc) -> None:
        self.close()


def open_local_plant(cfg: ScenarioConfig, fmu_paths: dict[str, Path], frames=None, can_log=None,
                     keep_history: bool = False) -> LocalPlant:
    """The plant a config asks for (see the module docstring); ``frames`` defaults to the virtual clock."""
    mode = cfg.actuation.mode
    if mode == "direct":
        return LocalPlant(VehiclePlant(plant_spec(cfg, fmu_paths)))
    frames = frames or VirtualFrames()
    if mode == "dronecan":
        return _dronecan_plant(cfg, fmu_paths, frames, can_log, keep_history)
    return _mavlink_plant(cfg, fmu_paths, frames, keep_history)


def _dronecan_plant(cfg, fmu_paths, frames, can_log, keep_history) -> LocalPlant:
    act = cfg.actuation
    if isinstance(frames, VirtualFrames) and act.bus.interface != "virtual":
        raise ConfigError(
            f"actuation.bus.interface: a simulated run on the virtual clock needs the 'virtual' interface "
            f"(frame times are modelled), got {act.bus.interface!r}; run real buses with `cosim hil`"
        )
    layout = vehicle_buses(act, [v.name for v in cfg.vehicles])
    controller = DroneCanController(act, layout, frames, can_log, keep_log=keep_history)
    slaves, buses = {}, []
    try:
        slaves, buses = open_esc_slaves(act, layout, frames, keep_history)
        return LocalPlant(ThrusterPlant(plant_spec(cfg, fmu_paths), slaves), controller, buses)
    except BaseException:
        controller.close()
        shutdown_all(buses)
        raise


def _mavlink_plant(cfg, fmu_paths, frames, keep_history) -> LocalPlant:
    m = cfg.actuation.mavlink
    names = [v.name for v in cfg.vehicles]
    mapping = TauNormalization(tuple(cfg.controller.tau_max))
    ports = [m.base_port + k for k in range(len(names))] if m.base_port is not None else free_ports(m.host, len(names))
    expected = (lambda name: controller.command_path.sent[name]) if frames.waits_for_datagrams else None
    slaves, endpoints = open_manual_control_slaves(names, ports, m.host, mapping, ThrustAllocator(), expected, keep_history)
    try:
        gcs = {n: MavlinkEndpoint(f"udpout:{m.host}:{port}", source_system=GCS_SYSTEM_ID) for n, port in zip(names, ports)}
        controller = MavlinkController(gcs, mapping, m.gcs_heartbeat_hz)
        return LocalPlant(ThrusterPlant(plant_spec(cfg, fmu_paths), slaves), controller, endpoints)
    except BaseException:
        for endpoint in endpoints:
            endpoint.close()
        raise
