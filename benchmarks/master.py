"""``cosim bench master``: our master's cost per FMU step against FMPy's own loop.

Both sides simulate the same ``Vehicle3DOF`` FMU from its ``.fmu`` file, with
the same step, the same number of steps and constant inputs: load, initialize,
step (setting the inputs and reading every output at each step, as
:func:`fmpy.simulate_fmu` does with an input signal and its recorder) and free.
Repetitions are interleaved (fmpy, ours, fmpy, ours, ... with the first side
alternating) and the medians are compared, so both are measured under the same
machine load. The figure to watch is the ratio ours / fmpy (goal <= 1.0).

The library is imported inside the functions that use it: ``cosim --help``
imports this module to list the command (``python -X importtime``).
"""

from __future__ import annotations

import statistics
import time
from pathlib import Path

import numpy as np
import typer

from cosim.clock import to_ns
from cosim.errors import PROJECT_ERRORS, ConfigError

INPUTS = {"tau_X": 2.0, "tau_Y": -1.0, "tau_N": 0.3, "current_N": 0.1, "current_E": -0.05}


def _run_fmpy(fmu_path: Path, step: float, steps: int) -> float:
    from fmpy import simulate_fmu

    signal = np.array([(0.0, *INPUTS.values())], dtype=[("time", float)] + [(name, float) for name in INPUTS])
    start = time.perf_counter()
    result = simulate_fmu(
        str(fmu_path), validate=False, stop_time=steps * step, step_size=step, output_interval=step, input=signal,
    )
    elapsed = time.perf_counter() - start
    if len(result) < steps:
        raise ConfigError(f"fmpy.simulate_fmu returned {len(result)} rows for {steps} steps")
    return elapsed


def _run_ours(fmu_path: Path, step: float, steps: int) -> float:
    from cosim.sim.master import FixedStepAlgorithm, System

    step_ns = to_ns(step)
    start = time.perf_counter()
    with System(FixedStepAlgorithm(step_ns)) as system:
        fmu = system.add_fmu("vehicle", fmu_path, step_ns)
        system.setup(0)
        inputs = system.input_writer([f"vehicle.{name}" for name in INPUTS])
        outputs = system.output_reader([f"vehicle.{name}" for name in fmu.output_names])
        values = np.fromiter(INPUTS.values(), dtype=float)
        rows = [outputs.read()]
        for _ in range(steps):
            inputs.write(values)
            system.advance()
            rows.append(outputs.read())
    return time.perf_counter() - start


def bench_master(
    fmu_path: Path | str | None = None, step: float = 0.001, steps: int = 5000, repetitions: int = 5,
    fmi_version: str = "2.0",
) -> dict:
    """Measure our master against :func:`fmpy.simulate_fmu` side by side.

    Parameters
    ----------
    fmu_path : path, optional
        The Vehicle3DOF FMU (default: build/find ``fmus/build/Vehicle3DOF-fmi{2,3}.fmu``).
    step : float
        Communication step [s].
    steps : int
        Steps per run.
    repetitions : int
        Runs per side (interleaved); the median is reported.
    fmi_version : {"2.0", "3.0"}
        Which built FMU to use when ``fmu_path`` is not given.

    Returns
    -------
    dict
        ``ratio`` (ours / fmpy wall time), ``ours_steps_per_s``, ``fmpy_steps_per_s``,
        ``ours_s_per_step``, ``fmpy_s_per_step``, ``steps``, ``repetitions``, ``fmu``.
    """
    if steps < 1 or repetitions < 1:
        raise ConfigError(f"bench master: steps and repetitions must be >= 1, got {steps} and {repetitions}")
    if to_ns(step) <= 0:
        raise ConfigError(f"bench master: step must be positive, got {step}")
    if fmu_path is None:
        from cosim.sim.fmus import build_fmus

        try:
            fmu_path = build_fmus()["Vehicle3DOF"][fmi_version]
        except KeyError:
            raise ConfigError(f"bench master: unknown FMI version {fmi_version!r} (use 2.0 or 3.0)") from None
    fmu_path = Path(fmu_path)
    if not fmu_path.is_file():
        raise ConfigError(f"bench master: FMU file not found: {fmu_path}")
    # Warm up both (imports, page cache) outside the measurement.
    _run_fmpy(fmu_path, step, 1)
    _run_ours(fmu_path, step, 1)
    ours, fmpy = [], []
    for repetition in range(repetitions):
        if repetition % 2 == 0:
            fmpy.append(_run_fmpy(fmu_path, step, steps))
            ours.append(_run_ours(fmu_path, step, steps))
        else:
            ours.append(_run_ours(fmu_path, step, steps))
            fmpy.append(_run_fmpy(fmu_path, step, steps))
    ours_median, fmpy_median = statistics.median(ours), statistics.median(fmpy)
    return {
        "fmu": str(fmu_path),
        "steps": steps,
        "repetitions": repetitions,
        "ratio": ours_median / fmpy_median,
        "ours_steps_per_s": steps / ours_median,
        "fmpy_steps_per_s": steps / fmpy_median,
        "ours_s_per_step": ours_median / steps,
        "fmpy_s_per_step": fmpy_median / steps,
    }


def bench_master_command(
    steps: int = typer.Option(5000, "--steps", help="FMU steps per run."),
    step: float = typer.Option(0.001, "--step", help="Communication step [s]."),
    repetitions: int = typer.Option(5, "--repetitions", help="Interleaved runs per side (median reported)."),
    fmi_version: str = typer.Option("2.0", "--fmi-version", help="2.0 or 3.0."),
    fmu: Path = typer.Option(None, "--fmu", help="Vehicle3DOF FMU (default: the built one)."),
) -> dict:
    """Our master vs fmpy.simulate_fmu on Vehicle3DOF: wall time per step, ratio ours/fmpy."""
    try:
        result = bench_master(fmu, step=step, steps=steps, repetitions=repetitions, fmi_version=fmi_version)
    except PROJECT_ERRORS as error:
        typer.echo(f"error: {error}", err=True)
        raise typer.Exit(code=2) from None
    typer.echo(f"FMU: {result['fmu']}  ({steps} steps of {step} s, median of {repetitions} interleaved runs)")
    typer.echo(f"ours : {result['ours_steps_per_s']:12.0f} steps/s  ({result['ours_s_per_step'] * 1e6:.2f} us/step)")
    typer.echo(f"fmpy : {result['fmpy_steps_per_s']:12.0f} steps/s  ({result['fmpy_s_per_step'] * 1e6:.2f} us/step)")
    typer.echo(f"ratio ours/fmpy: {result['ratio']:.3f}  (goal <= 1.0)")
    return result
