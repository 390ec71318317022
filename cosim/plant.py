"""The vehicle plants of a scenario: a small FMU system per vehicle in one master.

``direct`` actuation: the controller's generalized forces go straight to the
``Vehicle3DOF`` inputs. (The thruster path, ``Thrusters4`` driven by decoded
DroneCAN frames, is assembled in the same system by :mod:`cosim.hil`.)

The master's step is the control period; each FMU has its own communication
step (``plant.step_s``), which must divide it.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from controllers.model import INPUT_NAMES, STATE_NAMES
from cosim.clock import to_ns
from cosim.config import ScenarioConfig
from cosim.fmu_cli import build_fmus
from cosim.master import FixedStepAlgorithm, System

def locate_fmus(fmi_version: str) -> dict[str, Path]:
    """Paths of the built FMUs for ``fmi_version``, building any that are missing or stale."""
    return {model: versions[fmi_version] for model, versions in build_fmus().items()}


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
    """Every vehicle's ``Vehicle3DOF`` FMU in one :class:`~cosim.master.System`.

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
