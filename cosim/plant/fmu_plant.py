"""The vehicle plants of a scenario: a small FMU system per vehicle in one master.

Each vehicle's plant is a :class:`~cosim.plant.models.VehicleModel`: the
shipped ``Vehicle3DOF`` by default, or a user's FMU or SSP with its mapping
(checked before anything is instantiated, :mod:`cosim.plant.models`).

:class:`VehiclePlant` (``direct`` actuation): the controller's generalized
forces go straight to each plant's force inputs; a plant that takes thruster
commands gets the commands of :class:`controllers.allocation.ThrustAllocator`
(the default thruster geometry) instead.

:class:`ThrusterPlant` (the thruster path): per vehicle a command slave (see
:mod:`cosim.actuation.esc`) drives a ``Thrusters4`` FMU (``cmd1..cmd4``), which
drives the plant's force inputs; a plant that takes thruster commands is driven
by the command slave directly. The plant only knows the slaves' outputs: who
sends the frames the slaves decode is not its business.

The master's step is the control period (or a few milliseconds in the
real-time emulator); each FMU has its own communication step
(``plant.step_s``, ``actuation.thruster_step_s``), which must divide it.
"""

from __future__ import annotations

import numpy as np

from controllers.allocation import ThrustAllocator
from controllers.model import INPUT_NAMES, STATE_NAMES
from controllers.thrusters import THRUSTER_COUNT
from cosim.actuation.esc import COMMAND_OUTPUTS
from cosim.clock import to_ns
from cosim.errors import ConfigError
from cosim.fmi.master import FixedStepAlgorithm, System
from cosim.plant.models import PlantSpec, VehicleModel, thruster_parameters


class _Plant:
    """What both plants share: one master, every vehicle's plant model, its state outputs, the current."""

    def __init__(self, spec: PlantSpec, master_step_ns: int) -> None:
        self.spec = spec
        self.names = list(spec.models)
        self.models: dict[str, VehicleModel] = spec.models
        self.system = System(FixedStepAlgorithm(master_step_ns))
        self.system.fmu_isolation = spec.shipped_isolation

    def _finish_setup(self) -> None:
        self.system.setup(0)
        self._state = self.system.output_reader([f"{n}.{s}" for n in self.names for s in self.models[n].states])
        current = self.spec.current_ne
        if any(current):
            self.system.set_inputs({f"{n}.{name}": value for n in self.names
                                    for name, value in zip(self.models[n].current, current)})

    def _add_vehicle(self, name: str) -> None:
        self.models[name].add_to(self.system, f"{name}.", self.spec.plant_step_ns)

    @property
    def time_ns(self) -> int:
        return self.system.time_ns

    def states(self) -> dict[str, np.ndarray]:
        # (the rows of a new array: no vehicle's state shares memory with another's or with an earlier step's)
        return dict(zip(self.names, self._state.read().reshape(len(self.names), len(STATE_NAMES))))

    def advance_to(self, t_ns: int) -> None:
        self.system.step_until(t_ns)

    def close(self) -> None:
        try:
            self.system.close()
        finally:
            self.spec.close_models()

    def __enter__(self):
        return self

    def __exit__(self, *exc) -> None:
        self.close()


class VehiclePlant(_Plant):
    """Every vehicle's plant in one :class:`~cosim.fmi.master.System`, tau (or its thruster commands) as inputs.

    Parameters
    ----------
    spec : PlantSpec
        The scenario's plant (:func:`cosim.plant.models.plant_spec`); the plant closes its models.
    """

    def __init__(self, spec: PlantSpec) -> None:
        super().__init__(spec, spec.control_step_ns)
        try:
            for name in self.names:
                self._add_vehicle(name)
            self._finish_setup()
            self._tau = self.system.input_writer([f"{n}.{s}" for n in self.names
                                                  for s in self.models[n].forces or self.models[n].commands])
            self._allocator = ThrustAllocator() if any(self.models[n].commands for n in self.names) else None
            #: Per vehicle, in input order: its name and whether tau goes to its inputs as it is (else allocated).
            self._tau_sources = tuple((n, bool(self.models[n].forces)) for n in self.names)
        except BaseException:
            self.close()
            raise

    def set_tau(self, taus: dict[str, np.ndarray]) -> None:
        parts = []
        for n, direct in self._tau_sources:
            tau = np.asarray(taus[n], dtype=float)
            parts.append(tau if direct else self._allocator.allocate(tau))
        self._tau.write(np.concatenate(parts))


class ThrusterPlant(_Plant):
    """Per vehicle ``command slave -> Thrusters4 -> plant`` (or ``command slave -> plant``) in one master.

    Parameters
    ----------
    spec : PlantSpec
        The scenario's plant (:func:`cosim.plant.models.plant_spec`; it needs the Thrusters4 FMU); the
        plant closes its models.
    slaves : dict
        Vehicle name -> a master slave with outputs ``cmd1..cmd4`` (:mod:`cosim.actuation.esc`).
    master_step_ns : int, optional
        Master step (default the control period); the real-time emulator uses a few ms.
    """

    def __init__(self, spec: PlantSpec, slaves: dict, master_step_ns: int | None = None) -> None:
        master = spec.control_step_ns if master_step_ns is None else int(master_step_ns)
        try:
            thruster_ns = _thruster_step_ns(spec, master)
        except ConfigError:
            spec.close_models()
            raise
        super().__init__(spec, master)
        self.slaves = slaves
        try:
            commands = []
            for name in self.names:
                commands += self._wire_vehicle(name, thruster_ns)
            self._finish_setup()
            self._cmd_inputs = self.system.output_reader(commands)
        except BaseException:
            self.close()
            raise

    def _wire_vehicle(self, n: str, thruster_ns: int) -> list[str]:
        """Add one vehicle's slave, thrusters and plant; returns the qualified names of its command inputs."""
        model = self.models[n]
        self.system.add_instance(f"{n}.esc", self.slaves[n], thruster_ns)
        if model.commands is not None:
            self._add_vehicle(n)
            for output, command in zip(COMMAND_OUTPUTS, model.commands):
                self.system.connect(f"{n}.esc.{output}", f"{n}.{command}")
            return [f"{n}.{command}" for command in model.commands]
        self.system.add_fmu(f"{n}.thrusters", self.spec.thrusters_fmu, thruster_ns,
                            thruster_parameters(time_constant_s=self.spec.thruster_time_constant_s))
        self._add_vehicle(n)
        self.system.connect_by_name(f"{n}.esc", f"{n}.thrusters", COMMAND_OUTPUTS)
        for force, target in zip(INPUT_NAMES, model.forces):
            self.system.connect(f"{n}.thrusters.{force}", f"{n}.{target}")
        return [f"{n}.thrusters.{c}" for c in COMMAND_OUTPUTS]

    def thruster_inputs(self) -> dict[str, np.ndarray]:
        """The ``cmd1..cmd4`` inputs the thruster FMUs (or command-driven plants) hold now."""
        x = self._cmd_inputs.read().reshape(len(self.names), THRUSTER_COUNT)
        return {n: x[k].copy() for k, n in enumerate(self.names)}


def _thruster_step_ns(spec: PlantSpec, master_step_ns: int) -> int:
    """``actuation.thruster_step_s`` in ns, checked: it divides the control period and the master step."""
    thruster_ns = to_ns(spec.thruster_step_s)
    for what, period in (("controller.dt", spec.control_step_ns), ("the master step", master_step_ns)):
        if period % thruster_ns:
            raise ConfigError(f"actuation.thruster_step_s: {spec.thruster_step_s} s does not divide {what} = {period / 1e9} s")
    if spec.thrusters_fmu is None:
        raise ConfigError("actuation.mode: the thruster path needs the Thrusters4 FMU (see cosim fmu build)")
    return thruster_ns
