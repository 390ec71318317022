"""``cosim bench master``: our master's cost per FMU step against FMPy's own loop, two rows.

- **Float64 vehicle** (the controllers' fast path): both sides simulate the
  same ``Vehicle3DOF`` FMU from its ``.fmu`` file, with the same step, the
  same number of steps and constant inputs: load, initialize, step (setting
  the inputs and reading every output at each step, as
  :func:`fmpy.simulate_fmu` does with an input signal and its recorder) and
  free. Ours is the master's :class:`~cosim.fmi.master.InputWriter` /
  :class:`~cosim.fmi.master.OutputReader` loop the plants use.
- **mixed types**: ``TypeFeedthrough`` (FMI 3.0: Float32, Float64, every
  integer type, Boolean, Enumeration, arrays) through ``cosim fmu simulate``'s
  library call (:func:`cosim.fmi.simulate.simulate`) against
  :func:`fmpy.simulate_fmu`, both with the same constant input signal on every
  scalar numeric input and recording the same outputs (the ones FMPy records:
  numbers and Booleans).

Repetitions are interleaved (fmpy, ours, fmpy, ours, ... with the first side
alternating) and the medians are compared, so both are measured under the same
machine load. The figure to watch is the ratio ours / fmpy (goal <= 1.0): one
ratio per interleaved pair, printed as the median with its minimum and maximum
(:mod:`cosim.bench.spread`); a spread across 1.0 is said to straddle the goal.

The library is imported inside the functions that use it: ``cosim --help``
imports this module to list the command (``python -X importtime``).
"""

from __future__ import annotations

import contextlib
import io
import statistics
import tempfile
import time
from collections.abc import Callable
from pathlib import Path

import numpy as np
import typer

from cosim.bench.spread import Spread, pair_ratios, verdict
from cosim.clock import to_ns
from cosim.console import fail, positive
from cosim.errors import PROJECT_ERRORS, ConfigError

INPUTS = {"tau_X": 2.0, "tau_Y": -1.0, "tau_N": 0.3, "current_N": 0.1, "current_E": -0.05}
#: The mixed-type FMU and its FMI version (FMI 3.0 has every type).
MIXED_MODEL, MIXED_VERSION = "TypeFeedthrough", "3.0"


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
    from cosim.fmi.master import FixedStepAlgorithm, System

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


def _mixed_signal(fmu_path: Path, stop_time: float, folder: Path) -> tuple[np.ndarray, Path, list[str]]:
    """A constant input on every scalar numeric / Boolean input (as an array and as FMPy's CSV), the recorded outputs.

    Two samples (start and stop): FMPy fails on a one-sample signal with discrete inputs.
    """
    from fmpy import read_model_description

    md = read_model_description(str(fmu_path))
    skip = {"String", "Binary", "Clock"}
    inputs = [v for v in md.modelVariables if v.causality == "input" and v.type not in skip and not v.shape]
    values = [1 if v.type == "Enumeration" else (1 if v.type == "Boolean" else 3) for v in inputs]
    signal = np.array([(0.0, *values), (stop_time, *values)], dtype=[("time", float)] + [(v.name, float) for v in inputs])
    csv = folder / "inputs.csv"
    rows = [",".join(f'"{n}"' for n in signal.dtype.names)] + [",".join(repr(float(x)) for x in row) for row in signal]
    csv.write_text("\n".join(rows) + "\n")
    outputs = [v.name for v in md.modelVariables if v.causality == "output" and v.type not in skip]
    return signal, csv, outputs


def _mixed_runs(fmu_path: Path, step: float, steps: int, folder: Path) -> tuple[Callable[[], float], Callable[[], float]]:
    from fmpy import simulate_fmu

    from cosim.fmi.simulate import SimulationOptions, simulate

    signal, csv, outputs = _mixed_signal(fmu_path, steps * step, folder)
    options = SimulationOptions(start_time=0.0, stop_time=steps * step, output_interval=step, output_variables=outputs,
                                input_file=csv)

    def fmpy_side() -> float:
        start = time.perf_counter()
        with contextlib.redirect_stdout(io.StringIO()):  # FMPy prints a warning per input the signal leaves out
            result = simulate_fmu(str(fmu_path), validate=False, start_time=0.0, stop_time=steps * step,
                                  output_interval=step, input=signal, output=outputs)
        elapsed = time.perf_counter() - start
        if len(result) < steps:
            raise ConfigError(f"fmpy.simulate_fmu returned {len(result)} rows for {steps} steps")
        return elapsed

    def ours_side() -> float:
        start = time.perf_counter()
        result = simulate(fmu_path, options)
        elapsed = time.perf_counter() - start
        if result.error or len(result.times_s) < steps:
            raise ConfigError(f"cosim simulate returned {len(result.times_s)} rows for {steps} steps: {result.error}")
        return elapsed

    return fmpy_side, ours_side


def _interleaved(fmpy_side: Callable[[], float], ours_side: Callable[[], float],
                 repetitions: int) -> tuple[list[float], list[float]]:
    """Wall times (ours, fmpy) of interleaved runs, one pair per repetition, after one warm-up of each."""
    fmpy_side()
    ours_side()
    ours, fmpy = [], []
    for repetition in range(repetitions):
        first, second = (fmpy_side, ours_side) if repetition % 2 == 0 else (ours_side, fmpy_side)
        for side in (first, second):
            (fmpy if side is fmpy_side else ours).append(side())
    return ours, fmpy


def _row(fmu_path: Path, steps: int, repetitions: int, ours: list[float], fmpy: list[float]) -> dict:
    """The row's figures: the ratio ours / fmpy of each interleaved pair, their spread (its median is ``ratio``)."""
    spread = Spread.of(pair_ratios(ours, fmpy))
    ours_median, fmpy_median = statistics.median(ours), statistics.median(fmpy)
    return {
        "fmu": str(fmu_path),
        "steps": steps,
        "repetitions": repetitions,
        "ratio": spread.median,
        "ratio_spread": spread.as_dict(),
        "verdict": verdict(spread, 1.0, higher_is_better=False),
        "ours_steps_per_s": steps / ours_median,
        "fmpy_steps_per_s": steps / fmpy_median,
        "ours_s_per_step": ours_median / steps,
        "fmpy_s_per_step": fmpy_median / steps,
    }


def _check(step: float, steps: int, repetitions: int) -> None:
    if steps < 1 or repetitions < 1:
        raise ConfigError(f"bench master: steps and repetitions must be >= 1, got {steps} and {repetitions}")
    if to_ns(step) <= 0:
        raise ConfigError(f"bench master: step must be positive, got {step}")


def _built(model: str, fmi_version: str) -> Path:
    from cosim.plant.shipped import build_fmus

    try:
        return build_fmus()[model][fmi_version]
    except KeyError:
        raise ConfigError(f"bench master: unknown FMI version {fmi_version!r} (use 2.0 or 3.0)") from None


def bench_master(
    fmu_path: Path | str | None = None, step: float = 0.001, steps: int = 5000, repetitions: int = 5,
    fmi_version: str = "2.0",
) -> dict:
    """Measure our master against :func:`fmpy.simulate_fmu` side by side on the Float64 vehicle.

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
    _check(step, steps, repetitions)
    fmu_path = Path(fmu_path) if fmu_path is not None else _built("Vehicle3DOF", fmi_version)
    if not fmu_path.is_file():
        raise ConfigError(f"bench master: FMU file not found: {fmu_path}")
    ours, fmpy = _interleaved(lambda: _run_fmpy(fmu_path, step, steps), lambda: _run_ours(fmu_path, step, steps),
                              repetitions)
    return _row(fmu_path, steps, repetitions, ours, fmpy)


def bench_master_mixed(fmu_path: Path | str | None = None, step: float = 0.001, steps: int = 5000,
                       repetitions: int = 5) -> dict:
    """``cosim fmu simulate`` against :func:`fmpy.simulate_fmu` side by side on the mixed-type FMU (same keys)."""
    _check(step, steps, repetitions)
    fmu_path = Path(fmu_path) if fmu_path is not None else _built(MIXED_MODEL, MIXED_VERSION)
    if not fmu_path.is_file():
        raise ConfigError(f"bench master: FMU file not found: {fmu_path}")
    with tempfile.TemporaryDirectory(prefix="cosim-bench-master-") as folder:
        fmpy_side, ours_side = _mixed_runs(fmu_path, step, steps, Path(folder))
        ours, fmpy = _interleaved(fmpy_side, ours_side, repetitions)
    return _row(fmu_path, steps, repetitions, ours, fmpy)


def _print_row(label: str, result: dict) -> None:
    typer.echo(f"{label}: {Path(result['fmu']).name}  ({result['steps']} steps, median of {result['repetitions']} "
               "interleaved runs)")
    typer.echo(f"  ours : {result['ours_steps_per_s']:12.0f} steps/s  ({result['ours_s_per_step'] * 1e6:.2f} us/step)")
    typer.echo(f"  fmpy : {result['fmpy_steps_per_s']:12.0f} steps/s  ({result['fmpy_s_per_step'] * 1e6:.2f} us/step)")
    spread = Spread(**result["ratio_spread"])
    typer.echo(f"  ratio ours/fmpy, median (min-max) of {spread.n} interleaved pairs: {spread.text('.3f')}: "
               f"{result['verdict']} the <= 1.0 goal")


def bench_master_command(
    steps: int = typer.Option(5000, "--steps", min=1, help="FMU steps per run."),
    step: float = typer.Option(0.001, "--step", callback=positive, help="Communication step [s]."),
    repetitions: int = typer.Option(5, "--repetitions", min=1, help="Interleaved runs per side (median reported)."),
    fmi_version: str = typer.Option("2.0", "--fmi-version", help="FMI version of the Float64 vehicle: 2.0 or 3.0."),
    fmu: Path = typer.Option(None, "--fmu", help="Vehicle3DOF FMU (default: the built one)."),
    skip_mixed: bool = typer.Option(False, "--skip-mixed", help="Only the Float64 vehicle row."),
) -> dict:
    """Our master vs fmpy.simulate_fmu: Float64 vehicle, and a mixed-type FMU; wall time per step, ratio ours/fmpy."""
    try:
        rows = {"float64": bench_master(fmu, step=step, steps=steps, repetitions=repetitions, fmi_version=fmi_version)}
        if not skip_mixed:
            rows["mixed"] = bench_master_mixed(step=step, steps=steps, repetitions=repetitions)
    except PROJECT_ERRORS as error:
        raise fail(error) from None
    _print_row("Float64 vehicle", rows["float64"])
    if "mixed" in rows:
        _print_row("mixed types", rows["mixed"])
    return rows
