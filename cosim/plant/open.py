"""The one place a run's plant is chosen: :func:`open_plant`.

Where the plant lives follows from the scenario's ``actuation`` and from the
clock the run is paced by:

| clock | actuation | plant |
|---|---|---|
| virtual (``cosim run``, campaigns, tuning) | any | :class:`~cosim.plant.local.LocalPlant`: FMUs in this process, frames timed by their serialization |
| wall (``cosim hil``) | ``mavlink`` with ``autopilots`` | :class:`~cosim.plant.ardusub.ArduSubPlant`: each vehicle's autopilot |
| wall | ``mavlink`` on loopback, or ``dronecan`` on a ``virtual`` bus | :class:`~cosim.plant.local.LocalPlant` on the wall clock |
| wall | ``dronecan`` on a real bus | :class:`~cosim.plant.remote.RemotePlant`: commands on the bus, state back over MAVLink |

Call sequence of every plant: ``states()``, ``apply(t_ns, taus)``,
``advance_to(t_ns)`` once per control step, then ``stop(watchdog)`` (wall
clock: zero thrust), ``metrics()`` and ``close()``.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

from cosim.actuation.buses import WallFrames, vehicle_buses
from cosim.actuation.commands import DroneCanController
from cosim.config.scenario import ScenarioConfig
from cosim.plant.ardusub import ArduSubPlant
from cosim.plant.local import LocalPlant, open_local_plant
from cosim.plant.remote import RemotePlant, StateReceiver
from links.mavlink.tlog import TlogWriter


@dataclass
class WallClockSite:
    """What a plant on the wall clock (``cosim hil``) needs beside the scenario.

    Attributes
    ----------
    frames : WallFrames
        The wall-clock frame timing (its ``epoch_s`` is set when the run's clock starts).
    out_dir : Path
        Where the plant's logs go (command and state ``.tlog`` files).
    log : callable
        The run's event log (one text line per event).
    can_log : can.Listener, optional
        The CAN log every frame the controller sends or receives goes to.
    state_port : int
        The loopback UDP port a remote plant's state comes back on.
    """

    frames: WallFrames
    out_dir: Path
    log: Callable[[str], None]
    can_log: object | None
    state_port: int


def open_plant(cfg: ScenarioConfig, fmu_paths: dict, site: WallClockSite | None = None):
    """The plant a run of ``cfg`` drives; ``site`` is ``None`` on the virtual clock (see the module docstring)."""
    if site is None:
        return open_local_plant(cfg, fmu_paths)
    act = cfg.actuation
    if act.mode == "mavlink" and act.mavlink.autopilots:
        return ArduSubPlant(act.mavlink, [v.name for v in cfg.vehicles], tuple(cfg.controller.tau_max), site.out_dir,
                            site.log)
    if act.mode == "mavlink" or act.bus.interface == "virtual":
        plant = open_local_plant(cfg, fmu_paths, site.frames, can_log=site.can_log)
        for endpoint in getattr(plant.controller_side, "endpoints", {}).values():
            if endpoint.tlog is None:
                endpoint.tlog = TlogWriter(site.out_dir / f"commands_{endpoint.address.label}.tlog")
        return plant
    return _remote_plant(cfg, site)


def _remote_plant(cfg: ScenarioConfig, site: WallClockSite) -> RemotePlant:
    names = [v.name for v in cfg.vehicles]
    act = cfg.actuation
    controller = DroneCanController(act, vehicle_buses(act, names), site.frames, site.can_log,
                                    node_log=lambda text: site.log(f"DroneCAN: {text}"))
    try:
        receiver = StateReceiver(f"udpin:127.0.0.1:{site.state_port}", names, site.out_dir / "vehicle_state.tlog")
    except BaseException:
        controller.close()
        raise
    return RemotePlant(controller, receiver)


__all__ = ["ArduSubPlant", "LocalPlant", "RemotePlant", "WallClockSite", "open_plant"]
