"""The vehicle plants of a scenario: a small FMU system per vehicle in one master.

:class:`VehiclePlant` (``direct`` actuation): the controller's generalized
forces go straight to each ``Vehicle3DOF``'s inputs.

:class:`ThrusterPlant` (the thruster path): per vehicle a command slave (see
:mod:`cosim.sim.esc`) drives a ``Thrusters4`` FMU (``cmd1..cmd4``), which
drives its ``Vehicle3DOF`` (``tau_X, tau_Y, tau_N``). The plant only knows the
slaves' outputs: who sends the frames the slaves decode is not its business.

The master's step is the control period (or a few milliseconds in the
real-time emulator); each FMU has its own communication step
(``plant.step_s``, ``actuation.thruster_step_s``), which must divide it.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from controllers.model import INPUT_NAMES, STATE_NAMES
from controllers.thrusters import DEFAULT_GEOMETRY, THRUSTER_COUNT, ThrusterGeometry
from cosim.clock import to_ns
from cosim.config.scenario import ScenarioConfig
from cosim.errors import ConfigError
from cosim.sim.esc import COMMAND_OUTPUTS
from cosim.sim.master import FixedStepAlgorithm, System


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


class _Plant:
    """What both plants share: one master, every vehicle's ``Vehicle3DOF``, its state outputs, the current."""

    def __init__(self, cfg: ScenarioConfig, master_step_ns: int) -> None:
        self.names = [v.name for v in cfg.vehicles]
        self.system = System(FixedStepAlgorithm(master_step_ns))

    def _finish_setup(self, cfg: ScenarioConfig) -> None:
        self.system.setup(0)
        self._state = self.system.output_reader([f"{n}.vehicle.{s}" for n in self.names for s in STATE_NAMES])
        current = cfg.plant.vehicle.current_ne
        if any(current):
            self.system.set_inputs({f"{n}.vehicle.current_{c}": val for n in self.names for c, val in zip("NE", current)})

    def _add_vehicle(self, cfg: ScenarioConfig, fmu_paths: dict[str, Path], vehicle) -> None:
        self.system.add_fmu(f"{vehicle.name}.vehicle", fmu_paths["Vehicle3DOF"], to_ns(cfg.plant.step_s),
                            vehicle_fmu_parameters(cfg, vehicle.x0))

    @property
    def time_ns(self) -> int:
        return self.system.time_ns

    def states(self) -> dict[str, np.ndarray]:
        x = self._state.read().reshape(len(self.names), len(STATE_NAMES))
        return {n: x[k].copy() for k, n in enumerate(self.names)}

    def advance_to(self, t_ns: int) -> None:
        self.system.step_until(t_ns)

    def close(self) -> None:
        self.system.close()

    def __enter__(self):
        return self

    def __exit__(self, *exc) -> None:
        self.close()


class VehiclePlant(_Plant):
    """Every vehicle's ``Vehicle3DOF`` FMU in one :class:`~cosim.sim.master.System`, tau as inputs.

    Parameters
    ----------
    cfg : ScenarioConfig
        The validated scenario.
    fmu_paths : dict
        Model name -> built ``.fmu`` path (see :func:`cosim.sim.fmus.locate_fmus`).
    """

    def __init__(self, cfg: ScenarioConfig, fmu_paths: dict[str, Path]) -> None:
        super().__init__(cfg, to_ns(cfg.controller.dt))
        try:
            for v in cfg.vehicles:
                self._add_vehicle(cfg, fmu_paths, v)
            self._finish_setup(cfg)
            self._tau = self.system.input_writer([f"{n}.vehicle.{s}" for n in self.names for s in INPUT_NAMES])
        except BaseException:
            self.system.close()
            raise

    def set_tau(self, taus: dict[str, np.ndarray]) -> None:
        self._tau.write(np.concatenate([np.asarray(taus[n], dtype=float) for n in self.names]))


class ThrusterPlant(_Plant):
    """Per vehicle ``command slave -> Thrusters4 -> Vehicle3DOF`` in one :class:`~cosim.sim.master.System`.

    Parameters
    ----------
    cfg : ScenarioConfig
        The validated scenario (``plant`` and ``actuation`` sections).
    fmu_paths : dict
        Model name -> built ``.fmu`` path (needs ``Vehicle3DOF`` and ``Thrusters4``).
    slaves : dict
        Vehicle name -> a master slave with outputs ``cmd1..cmd4`` (:mod:`cosim.sim.esc`).
    master_step_ns : int, optional
        Master step (default the control period); the real-time emulator uses a few ms.
    """

    def __init__(self, cfg: ScenarioConfig, fmu_paths: dict[str, Path], slaves: dict, master_step_ns: int | None = None) -> None:
        act = cfg.actuation
        master = to_ns(cfg.controller.dt) if master_step_ns is None else int(master_step_ns)
        thruster_ns = to_ns(act.thruster_step_s)
        for what, period in (("controller.dt", to_ns(cfg.controller.dt)), ("the master step", master)):
            if period % thruster_ns:
                raise ConfigError(f"actuation.thruster_step_s: {act.thruster_step_s} s does not divide {what} = {period / 1e9} s")
        if "Thrusters4" not in fmu_paths:
            raise ConfigError("actuation.mode: the thruster path needs the Thrusters4 FMU (see cosim fmu build)")
        super().__init__(cfg, master)
        self.slaves = slaves
        try:
            for v in cfg.vehicles:
                n = v.name
                self.system.add_instance(f"{n}.esc", slaves[n], thruster_ns)
                self.system.add_fmu(f"{n}.thrusters", fmu_paths["Thrusters4"], thruster_ns,
                                    thruster_parameters(time_constant_s=act.thruster_time_constant_s))
                self._add_vehicle(cfg, fmu_paths, v)
                self.system.connect_by_name(f"{n}.esc", f"{n}.thrusters", COMMAND_OUTPUTS)
                self.system.connect_by_name(f"{n}.thrusters", f"{n}.vehicle", INPUT_NAMES)
            self._finish_setup(cfg)
            self._cmd_inputs = self.system.output_reader([f"{n}.thrusters.{c}" for n in self.names for c in COMMAND_OUTPUTS])
        except BaseException:
            self.system.close()
            raise

    def thruster_inputs(self) -> dict[str, np.ndarray]:
        """The ``cmd1..cmd4`` inputs the Thrusters4 FMUs hold now."""
        x = self._cmd_inputs.read().reshape(len(self.names), THRUSTER_COUNT)
        return {n: x[k].copy() for k, n in enumerate(self.names)}
