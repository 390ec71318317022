"""Step one FMU through the master and write its outputs as CSV, like ``fmpy simulate``."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from cosim.clock import decimation, to_ns
from cosim.errors import ConfigError
from cosim.sim.master import FixedStepAlgorithm, System, TimeSeriesRecorder


def simulate_fmu_to_csv(
    fmu_path: Path, stop_time: float, step: float, out: Path, start_values: dict[str, str] | None = None
) -> np.ndarray:
    """Step one FMU with our master from 0 to ``stop_time`` and write its outputs to ``out``.

    Returns
    -------
    numpy.ndarray
        ``(n_steps + 1, 1 + n_outputs)``, time [s] first (what was written).

    Raises
    ------
    ConfigError
        Non-positive stop time or step, or a step that does not divide the stop time.
    FMUError
        The FMU could not be loaded, a ``--set`` name is unknown, or a step failed.
    """
    stop_ns, step_ns = to_ns(stop_time), to_ns(step)
    if stop_ns <= 0:
        raise ConfigError(f"--stop-time must be positive, got {stop_time}")
    decimation(stop_ns, step_ns, what="--step")
    instance_name = "fmu"
    with System(FixedStepAlgorithm(step_ns)) as system:
        fmu = system.add_fmu(instance_name, fmu_path, step_ns, parameters=start_values)
        outputs = fmu.output_names
        system.setup(0)
        recorder = TimeSeriesRecorder(system, [f"{instance_name}.{name}" for name in outputs])
        recorder.sample_now(system)
        system.add_observer(recorder)
        try:
            system.step_until(stop_ns)
        finally:
            _write_csv(out, ["time", *outputs], recorder.as_array())
        return recorder.as_array()


def _write_csv(path: Path, header: list[str], rows: np.ndarray) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    partial = path.with_name(path.name + ".partial")
    np.savetxt(partial, rows, delimiter=",", header=",".join(header), comments="", fmt="%.17g")
    partial.replace(path)
