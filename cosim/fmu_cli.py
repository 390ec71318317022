"""``cosim fmu build|validate|simulate``.

- ``build``: compile every FMU of ``fmus/`` in FMI 2.0 and 3.0 (skips the ones
  that are up to date).
- ``validate``: :func:`fmpy.validation.validate_fmu` on each FMU; prints every
  problem and exits 1 if there is any.
- ``simulate``: steps ONE FMU through the project's master
  (:class:`cosim.master.System`) and writes every output as CSV columns,
  ``time`` first, like ``fmpy simulate``.

Errors print one line (no traceback) and exit with code 2.
"""

from __future__ import annotations

import importlib.util
from pathlib import Path
from types import ModuleType

import numpy as np
import typer

from cosim.clock import decimation, to_ns
from cosim.errors import ConfigError, CosimError, FMUError

fmu_app = typer.Typer(no_args_is_help=True, help="Build, validate and simulate FMUs.")

FMUS_DIR = Path(__file__).resolve().parents[1] / "fmus"


def load_fmu_builder() -> ModuleType:
    """Load ``fmus/build.py`` (it is not part of an importable package).

    Raises
    ------
    ConfigError
        The file is missing (e.g. an installation without the source tree).
    """
    path = FMUS_DIR / "build.py"
    if not path.is_file():
        raise ConfigError(f"FMU build script not found: {path} (cosim fmu build needs the source tree)")
    spec = importlib.util.spec_from_file_location("dock_cosim_fmus_build", path)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def build_fmus(out_dir: Path | None = None, force: bool = False) -> dict[str, dict[str, Path]]:
    """Build all FMUs; ``{"Vehicle3DOF": {"2.0": path, "3.0": path}, ...}``.

    Raises
    ------
    FMUError
        The build failed (the message names the model and FMI version).
    """
    builder = load_fmu_builder()
    try:
        return builder.build_all(builder.DEFAULT_OUT_DIR if out_dir is None else out_dir, force=force)
    except builder.FMUBuildError as error:
        raise FMUError(str(error)) from error


def parse_assignments(assignments: list[str] | None) -> dict[str, str]:
    """``["NAME=VALUE", ...]`` -> ``{NAME: VALUE}`` (ConfigError on a malformed item)."""
    values: dict[str, str] = {}
    for item in assignments or []:
        name, separator, value = item.partition("=")
        if not separator or not name.strip() or not value.strip():
            raise ConfigError(f"--set {item!r}: expected NAME=VALUE")
        values[name.strip()] = value.strip()
    return values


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
    from cosim.master import FixedStepAlgorithm, System, TimeSeriesRecorder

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


def _fail(error: Exception) -> typer.Exit:
    typer.echo(f"error: {error}", err=True)
    return typer.Exit(code=2)


@fmu_app.command("build")
def build_command(
    out: Path = typer.Option(None, "--out", help="Output folder (default: fmus/build)."),
    force: bool = typer.Option(False, "--force", help="Rebuild even if up to date."),
) -> None:
    """Build Vehicle3DOF and Thrusters4 for FMI 2.0 and 3.0."""
    try:
        paths = build_fmus(out.resolve() if out else None, force=force)
    except CosimError as error:
        raise _fail(error) from None
    for versions in paths.values():
        for path in versions.values():
            typer.echo(str(path))


@fmu_app.command("validate")
def validate_command(
    fmus: list[Path] = typer.Argument(None, help="FMU files (default: every .fmu in fmus/build)."),
) -> None:
    """Validate FMUs with FMPy; print every problem; exit 1 if there is any."""
    from fmpy.validation import validate_fmu

    try:
        if not fmus:
            fmus = sorted((FMUS_DIR / "build").glob("*.fmu"))
            if not fmus:
                raise ConfigError(f"no FMUs in {FMUS_DIR / 'build'}; run 'cosim fmu build' first")
        for path in fmus:
            if not path.is_file():
                raise FMUError(f"FMU file not found: {path}")
    except CosimError as error:
        raise _fail(error) from None
    total = 0
    for path in fmus:
        problems = validate_fmu(str(path))
        total += len(problems)
        typer.echo(f"{path}: {'OK' if not problems else f'{len(problems)} problem(s)'}")
        for problem in problems:
            typer.echo(f"  - {problem}")
    if total:
        raise typer.Exit(code=1)


@fmu_app.command("simulate")
def simulate_command(
    fmu: Path = typer.Argument(..., help="The .fmu file."),
    stop_time: float = typer.Option(..., "--stop-time", help="Stop time [s]."),
    step: float = typer.Option(..., "--step", help="Communication step [s]; must divide the stop time."),
    out: Path = typer.Option(..., "--out", help="CSV file to write (time first, then every output)."),
    assignments: list[str] = typer.Option(None, "--set", help="NAME=VALUE start value or parameter (repeatable)."),
) -> None:
    """Simulate one FMU through the cosim master and write its outputs as CSV."""
    try:
        rows = simulate_fmu_to_csv(fmu, stop_time, step, out, parse_assignments(assignments))
    except CosimError as error:
        raise _fail(error) from None
    typer.echo(f"wrote {out} ({rows.shape[0]} rows, {rows.shape[1] - 1} outputs)")
