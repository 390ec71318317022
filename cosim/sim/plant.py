"""The vehicle plants of a scenario: a small FMU system per vehicle in one master.

``direct`` actuation (:class:`FmuPlant`): the controller's generalized forces
go straight to the ``Vehicle3DOF`` inputs.

Thruster path (:class:`ThrusterPlant`, ``actuation.mode: dronecan | mavlink``):
per vehicle a ``Thrusters4`` FMU drives its ``Vehicle3DOF`` (connections
``tau_X, tau_Y, tau_N``), and the thrusters' ``cmd1..cmd4`` come from an ESC
slave that decodes the frames the controller side sent (see
:mod:`cosim.loop.actuation` for the timing rule). :func:`make_plant` picks the one a
config asks for. Both have the interface ``states()``, ``apply(taus)``,
``advance_to(t_ns)``, ``close()`` and are context managers.

The master's step is the control period; each FMU has its own communication
step (``plant.step_s``, ``actuation.thruster_step_s``), which must divide it.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from controllers.model import INPUT_NAMES, STATE_NAMES
from cosim.clock import to_ns
from cosim.config.scenario import ScenarioConfig
from cosim.errors import ConfigError
from cosim.sim.master import FixedStepAlgorithm, System
from links.mavlink.connection import free_ports

def vehicle_fmu_parameters(cfg: ScenarioConfig, x0) -> dict[str, float]:
    """Vehicle3DOF parameters (rigid body and start state) from the config."""
    v = cfg.plant.vehicle
    params = {f"m{k}{k}": m for k, m in zip((1, 2, 3), v.M)}
    params.update({f"d{k}{k}": d for k, d in zip((1, 2, 3), v.D)})
    params.update({f"dq{k}{k}": d for k, d in zip((1, 2, 3), v.D_quad)})
    params["substeps"] = v.substeps
    params.update({f"{s}0": float(x) for s, x in zip(STATE_NAMES, x0)})
    return params


class FmuPlant:
    """Every vehicle's ``Vehicle3DOF`` FMU in one :class:`~cosim.sim.master.System`.

    Parameters
    ----------
    cfg : ScenarioConfig
        The validated scenario.
    fmu_paths : dict
        Model name -> built ``.fmu`` path (see :func:`locate_fmus`).
    """

    def __init__(self, cfg: ScenarioConfig, fmu_paths: dict[str, Path]) -> None:
        self.names = [v.name for v in cfg.vehicles]
        self.system = System(FixedStepAlgorithm(to_ns(cfg.controller.dt)))
        step_ns = to_ns(cfg.plant.step_s)
        try:
            for v in cfg.vehicles:
                self.system.add_fmu(f"{v.name}.vehicle", fmu_paths["Vehicle3DOF"], step_ns, vehicle_fmu_parameters(cfg, v.x0))
            self.system.setup(0)
            self._state = self.system.output_reader([f"{n}.vehicle.{s}" for n in self.names for s in STATE_NAMES])
            self._tau = self.system.input_writer([f"{n}.vehicle.{s}" for n in self.names for s in INPUT_NAMES])
            current = cfg.plant.vehicle.current_ne
            if any(current):
                self.system.set_inputs({f"{n}.vehicle.current_{c}": val for n in self.names for c, val in zip("NE", current)})
        except Exception:
            self.system.close()
            raise

    def states(self) -> dict[str, np.ndarray]:
        x = self._state.read().reshape(len(self.names), len(STATE_NAMES))
        return {n: x[k].copy() for k, n in enumerate(self.names)}

    def apply(self, taus: dict[str, np.ndarray]) -> None:
        self._tau.write(np.concatenate([np.asarray(taus[n], dtype=float) for n in self.names]))

    def advance_to(self, t_ns: int) -> None:
        self.system.step_until(t_ns)

    def close(self) -> None:
        self.system.close()

    def __enter__(self) -> FmuPlant:
        return self

    def __exit__(self, *exc) -> None:
        self.close()


class ThrusterPlant:
    """Per vehicle ``ESC slave -> Thrusters4 -> Vehicle3DOF`` in one :class:`~cosim.sim.master.System`.

    The controller side of the command path (allocation and frames) is part of
    this object too, so :meth:`apply` has the same signature as
    :meth:`FmuPlant.apply`: ``apply(taus)`` allocates, sends one RawCommand (or
    MANUAL_CONTROL) per vehicle on the configured bus, and the plant only ever
    sees what its ESC slaves decode.

    Parameters
    ----------
    cfg : ScenarioConfig
        The validated scenario; ``cfg.actuation.mode`` is ``dronecan`` or ``mavlink``.
    fmu_paths : dict
        Model name -> built ``.fmu`` path (needs ``Vehicle3DOF`` and ``Thrusters4``).
    clock : {"virtual", "wall"}
        ``virtual``: frames are stamped with their end of serialization on the
        virtual clock (simulation). ``wall``: with the wall clock, relative to
        :attr:`epoch_s` (HIL runtime, set it at the run start).
    can_log : python-can Listener, optional
        Every frame the controller side sends is also written there.
    keep_history : bool
        Keep every decoded command (tests, diagnostics).
    controller_side : bool
        False for the ESC emulator: only the ESC side is built (no command
        path), and a decoded command acts from the first thruster step after it
        was read (real time).
    master_step_ns : int, optional
        Master step (default the control period); the emulator uses a few ms.
    """

    def __init__(self, cfg: ScenarioConfig, fmu_paths: dict[str, Path], clock: str = "virtual",
                 can_log=None, keep_history: bool = False, controller_side: bool = True,
                 master_step_ns: int | None = None) -> None:
        from controllers.allocation import TauNormalization, ThrustAllocator
        from cosim.loop.actuation import (
            COMMAND_OUTPUTS, DroneCanCommandPath, EscSlave, LoggedBus, ManualControlSlave, MavlinkCommandPath,
            VirtualClockBus, open_can, thruster_parameters, vehicle_buses, virtual_arrival,
        )
        from links.dronecan.esc import EscEndpoint, EscStatusMonitor

        act = cfg.actuation
        if act.mode not in ("dronecan", "mavlink"):
            raise ConfigError(f"actuation.mode: ThrusterPlant needs 'dronecan' or 'mavlink', got {act.mode!r}")
        if clock not in ("virtual", "wall"):
            raise ConfigError(f"ThrusterPlant clock: 'virtual' or 'wall', got {clock!r}")
        if act.mode == "dronecan" and clock == "virtual" and act.bus.interface != "virtual":
            raise ConfigError(
                f"actuation.bus.interface: a simulated run on the virtual clock needs the 'virtual' interface "
                f"(frame times are modelled), got {act.bus.interface!r}; run real buses with `cosim hil`"
            )
        if "Thrusters4" not in fmu_paths:
            raise ConfigError("actuation.mode: the thruster path needs the Thrusters4 FMU (see cosim fmu build)")
        self.mode = act.mode
        self.clock = clock
        self.epoch_s = 0.0
        self.names = [v.name for v in cfg.vehicles]
        period = to_ns(cfg.controller.dt)
        thruster_ns = to_ns(act.thruster_step_s)
        if period % thruster_ns:
            raise ConfigError(f"actuation.thruster_step_s: {act.thruster_step_s} s does not divide controller.dt = {cfg.controller.dt} s")
        self.allocator = ThrustAllocator()
        self.controller_side = controller_side
        self.command_path = None
        self._controller_raw = {}
        master = period if master_step_ns is None else int(master_step_ns)
        if master % thruster_ns:
            raise ConfigError(f"actuation.thruster_step_s: {act.thruster_step_s} s does not divide the master step {master / 1e9} s")
        self.system = System(FixedStepAlgorithm(master))
        self._buses: list = []
        self._endpoints: list = []
        self.slaves: dict = {}
        self.status_monitors: dict = {}
        self._timed: dict = {}
        step_ns = to_ns(cfg.plant.step_s)
        try:
            if act.mode == "dronecan":
                layout = vehicle_buses(act, self.names)
                extra = {"preserve_timestamps": True} if act.bus.interface == "virtual" and clock == "virtual" else {}
                if act.bus.interface == "virtual":
                    extra["receive_own_messages"] = False
                controller_buses = {}
                for b in layout:
                    if controller_side and b.channel not in controller_buses:
                        raw = open_can(act.bus, b.channel, extra)
                        self._buses.append(raw)
                        if clock == "virtual":
                            wrapped = VirtualClockBus(raw, act.bus.bitrate, log=None if can_log is None else can_log.on_message_received)
                        else:
                            wrapped = LoggedBus(raw, can_log)
                        controller_buses[b.channel] = wrapped
                        self._timed[b.channel] = wrapped
                if controller_side:
                    self._controller_raw = {b.vehicle: controller_buses[b.channel] for b in layout}
                    self.command_path = DroneCanCommandPath(self._controller_raw, layout, self.allocator, act.priority,
                                                            keep_log=keep_history)
                    arrival = virtual_arrival if clock == "virtual" else (lambda stamp: to_ns(stamp - self.epoch_s))
                else:
                    arrival = None
                for b in layout:
                    esc_bus = open_can(act.bus, b.channel, extra)
                    self._buses.append(esc_bus)
                    endpoint = EscEndpoint(esc_bus, b.esc_node_id, b.esc_indices, accept_from=b.controller_node_id,
                                           priority=act.priority)
                    slave = EscSlave(f"{b.vehicle}.esc", endpoint, arrival, send_status=act.esc_status)
                    slave.keep_history = keep_history
                    self.slaves[b.vehicle] = slave
                    self.status_monitors[b.esc_node_id] = EscStatusMonitor()
            else:
                if not controller_side:
                    raise ConfigError("actuation.mode: the ESC emulator needs 'dronecan'")
                from links.mavlink.endpoint import GCS_SYSTEM_ID, MavlinkEndpoint

                m = act.mavlink
                mapping = TauNormalization(tuple(cfg.controller.tau_max))
                gcs, ids = {}, {}
                ports = [m.base_port + k for k in range(len(self.names))] if m.base_port is not None else free_ports(m.host, len(self.names))
                for k, name in enumerate(self.names):
                    port = ports[k]
                    ids[name] = k + 1
                    vehicle_end = MavlinkEndpoint(f"udpin:{m.host}:{port}", source_system=k + 1)
                    self._endpoints.append(vehicle_end)
                    gcs[name] = MavlinkEndpoint(f"udpout:{m.host}:{port}", source_system=GCS_SYSTEM_ID)
                    self._endpoints.append(gcs[name])
                self.command_path = MavlinkCommandPath(gcs, mapping, ids)
                for k, name in enumerate(self.names):
                    expected = (lambda n=name: self.command_path.sent[n]) if clock == "virtual" else None
                    slave = ManualControlSlave(f"{name}.esc", self._endpoints[2 * k], mapping, k + 1, self.allocator, expected)
                    slave.keep_history = keep_history
                    self.slaves[name] = slave
            for v in cfg.vehicles:
                n = v.name
                self.system.add_instance(f"{n}.esc", self.slaves[n], thruster_ns)
                self.system.add_fmu(f"{n}.thrusters", fmu_paths["Thrusters4"], thruster_ns,
                                    thruster_parameters(time_constant_s=act.thruster_time_constant_s))
                self.system.add_fmu(f"{n}.vehicle", fmu_paths["Vehicle3DOF"], step_ns, vehicle_fmu_parameters(cfg, v.x0))
                self.system.connect_by_name(f"{n}.esc", f"{n}.thrusters", COMMAND_OUTPUTS)
                self.system.connect_by_name(f"{n}.thrusters", f"{n}.vehicle", INPUT_NAMES)
            self.system.setup(0)
            self._state = self.system.output_reader([f"{n}.vehicle.{s}" for n in self.names for s in STATE_NAMES])
            self._cmd_inputs = self.system.output_reader([f"{n}.thrusters.{c}" for n in self.names for c in COMMAND_OUTPUTS])
            current = cfg.plant.vehicle.current_ne
            if any(current):
                self.system.set_inputs({f"{n}.vehicle.current_{c}": val for n in self.names for c, val in zip("NE", current)})
        except Exception:
            self.close()
            raise

    def states(self) -> dict[str, np.ndarray]:
        x = self._state.read().reshape(len(self.names), len(STATE_NAMES))
        return {n: x[k].copy() for k, n in enumerate(self.names)}

    def thruster_inputs(self) -> dict[str, np.ndarray]:
        """The ``cmd1..cmd4`` inputs the Thrusters4 FMUs hold now."""
        x = self._cmd_inputs.read().reshape(len(self.names), 4)
        return {n: x[k].copy() for k, n in enumerate(self.names)}

    def apply(self, taus: dict[str, np.ndarray]) -> dict:
        """Allocate and send the commands for ``taus``; they reach the plant only as decoded frames."""
        for bus in self._timed.values():
            if hasattr(bus, "now_ns"):
                bus.now_ns = self.system.time_ns
        if self.command_path is None:
            raise ConfigError("ThrusterPlant: built without a controller side (controller_side=False)")
        self._drain_status()
        return self.command_path.send(taus)

    def send_zero(self) -> None:
        """Zero-thrust RawCommand (or MANUAL_CONTROL neutral) for every vehicle."""
        for bus in self._timed.values():
            if hasattr(bus, "now_ns"):
                bus.now_ns = self.system.time_ns
        if self.command_path is not None:
            self.command_path.send_zero()

    def _drain_status(self) -> None:
        if self.mode != "dronecan":
            return
        for bus in self._timed.values():
            raw = getattr(bus, "bus", bus)
            while (message := raw.recv(timeout=0.0)) is not None:
                monitor = self.status_monitors.get(message.arbitration_id & 0x7F)
                if monitor is not None:
                    monitor.handle_message(message)

    def advance_to(self, t_ns: int) -> None:
        self.system.step_until(t_ns)

    def metrics(self) -> dict:
        """Counters of the command path, merged into metrics.json."""
        sent = self.command_path.transfers_sent if self.command_path is not None else 0
        out = {"actuation_mode": self.mode, "frames_sent": 0, "commands_sent": sent}
        if self.mode == "dronecan":
            frames = bits = 0
            for bus in self._timed.values():
                frames += getattr(bus, "frames", getattr(bus, "frames_sent", 0))
                bits += getattr(bus, "bits", 0)
            out["frames_sent"] = frames
            if bits:
                out["bus_bits_sent"] = bits
            out["esc_commands_decoded"] = sum(s.decoded for s in self.slaves.values())
            out["esc_status_received"] = sum(m.counters.transfers for m in self.status_monitors.values())
            out["esc_frames_dropped"] = sum(
                s.endpoint.counters.malformed_frames + s.endpoint.counters.bad_transfers + s.endpoint.counters.orphan_frames
                for s in self.slaves.values()
            )
            out["esc_status_sent"] = sum(s.status_sent for s in self.slaves.values())
        else:
            out["frames_sent"] = self.command_path.transfers_sent
            out["manual_control_decoded"] = sum(s.received for s in self.slaves.values())
        return out

    def close(self) -> None:
        try:
            self.system.close()
        finally:
            for bus in self._buses:
                try:
                    bus.shutdown()
                except Exception:  # noqa: BLE001 - shutdown must not mask the original error
                    pass
            self._buses = []
            for endpoint in self._endpoints:
                endpoint.close()
            self._endpoints = []

    def __enter__(self) -> ThrusterPlant:
        return self

    def __exit__(self, *exc) -> None:
        self.close()


def make_plant(cfg: ScenarioConfig, fmu_paths: dict[str, Path], **kwargs):
    """The plant a config asks for: :class:`FmuPlant` (``direct``) or :class:`ThrusterPlant`."""
    if cfg.actuation.mode == "direct":
        return FmuPlant(cfg, fmu_paths)
    return ThrusterPlant(cfg, fmu_paths, **kwargs)
