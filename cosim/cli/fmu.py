"""``cosim fmu build|validate|simulate``.

- ``build``: compile every FMU of ``fmus/`` in FMI 2.0 and 3.0 (skips the ones
  that are up to date).
- ``validate``: :func:`fmpy.validation.validate_fmu` on each FMU; prints every
  problem and exits 1 if there is any.
- ``simulate``: steps ONE FMU through the project's master
  (:class:`cosim.sim.master.System`) and writes every output as CSV columns,
  ``time`` first, like ``fmpy simulate``.

Errors print one line (no traceback) and exit with code 2. FMPy's validation
module is imported by ``validate`` only (it loads lxml's schema machinery).
"""

from __future__ import annotations

from pathlib import Path

import typer

from cosim.errors import PROJECT_ERRORS, ConfigError, FMUError
from cosim.sim.fmus import FMUS_DIR, build_fmus
from cosim.sim.simulate import simulate_fmu_to_csv

fmu_app = typer.Typer(no_args_is_help=True, help="Build, validate and simulate FMUs.")


def parse_assignments(assignments: list[str] | None) -> dict[str, str]:
    """``["NAME=VALUE", ...]`` -> ``{NAME: VALUE}`` (ConfigError on a malformed item)."""
    values: dict[str, str] = {}
    for item in assignments or []:
        name, separator, value = item.partition("=")
        if not separator or not name.strip() or not value.strip():
            raise ConfigError(f"--set {item!r}: expected NAME=VALUE")
        values[name.strip()] = value.strip()
    return values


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
    except PROJECT_ERRORS as error:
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
    except PROJECT_ERRORS as error:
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
    except PROJECT_ERRORS as error:
        raise _fail(error) from None
    typer.echo(f"wrote {out} ({rows.shape[0]} rows, {rows.shape[1] - 1} outputs)")
