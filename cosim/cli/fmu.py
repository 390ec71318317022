"""``cosim fmu build|validate|info|simulate|export-ssp``.

- ``build``: compile every FMU of ``fmus/`` in FMI 2.0 and 3.0 (skips the ones
  that are up to date).
- ``validate``: :func:`fmpy.validation.validate_fmu` on each FMU, then loads
  and instantiates it in a child process (:func:`cosim.fmi.proxy.check_loads`:
  a binary that crashes at load, e.g. a truncated ``.so`` that dies of SIGBUS,
  is a problem, not the end of the command); prints every problem and exits 1
  if there is any.
- ``info``: what an FMU (or an SSP) holds, like ``fmpy info``.
- ``simulate``: steps ONE FMU, or an SSP system, through the project's master
  (:class:`cosim.fmi.master.System`) with ``fmpy simulate``'s options and
  defaults (:mod:`cosim.fmi.simulate`) and writes the recorded variables as
  CSV, ``time`` first. Today's names stay as aliases: ``--step`` for
  ``--output-interval``, ``--out`` for ``--output-file``, ``--set NAME=VALUE``
  next to ``--start-values NAME VALUE``.
- ``export-ssp``: the shipped vehicle system (Thrusters4 -> Vehicle3DOF, with
  a scenario's parameters) as an ``.ssp`` that ``fmpy.ssp`` reads.

Errors print one line (no traceback) and exit with code 2; an FMU that fails
mid-run exits 1 after the rows recorded so far are written; SIGINT or SIGTERM
during ``simulate`` (also in a hanging out-of-process FMU) writes them and exits 130. The FMU and SSP
machinery (FMPy, lxml, the master) is imported inside the commands:
``cosim --help`` imports this module to list them (``python -X importtime``).
"""

from __future__ import annotations

from pathlib import Path
from typing import Optional

import typer

from cosim.console import fail, positive
from cosim.errors import PROJECT_ERRORS, ConfigError, FMUError

fmu_app = typer.Typer(no_args_is_help=True, help="Build, inspect, validate and simulate FMUs and SSPs.")


def parse_assignments(assignments: list[str] | None) -> dict[str, str]:
    """``["NAME=VALUE", ...]`` -> ``{NAME: VALUE}`` (ConfigError on a malformed item)."""
    values: dict[str, str] = {}
    for item in assignments or []:
        name, separator, value = item.partition("=")
        if not separator or not name.strip() or not value.strip():
            raise ConfigError(f"--set {item!r}: expected NAME=VALUE")
        values[name.strip()] = value.strip()
    return values


def split_names(items: list[str] | None) -> list[str] | None:
    """``--output-variables`` values: repeated, or several names in one separated by commas or spaces."""
    if not items:
        return None
    return [name for item in items for name in item.replace(",", " ").split()]


def parse_start_values(tokens: list[str]) -> dict[str, str]:
    """FMPy's ``--start-values NAME VALUE [NAME VALUE ...]`` (repeatable) from the command's extra tokens.

    Raises
    ------
    ConfigError
        An odd number of items, or a token that belongs to no option.
    """
    values: dict[str, str] = {}
    k = 0
    while k < len(tokens):
        if tokens[k] != "--start-values":
            raise ConfigError(f"unknown option or argument {tokens[k]!r} (see cosim fmu simulate --help)")
        items = []
        k += 1
        while k < len(tokens) and not tokens[k].startswith("--"):
            items.append(tokens[k])
            k += 1
        if not items or len(items) % 2:
            raise ConfigError(f"--start-values: expected NAME VALUE pairs, got {items}")
        values.update(zip(items[::2], items[1::2]))
    return values


@fmu_app.command("build")
def build_command(
    out: Path = typer.Option(None, "--out", help="Output folder (default: fmus/build)."),
    force: bool = typer.Option(False, "--force", help="Rebuild even if up to date."),
) -> None:
    """Build every FMU of fmus/ for FMI 2.0 and 3.0."""
    from cosim.plant.shipped import build_fmus
    from cosim.results.files import ensure_writable_folder

    try:
        if out is not None:
            ensure_writable_folder(out)
        paths = build_fmus(out.resolve() if out else None, force=force)
    except PROJECT_ERRORS as error:
        raise fail(error) from None
    for versions in paths.values():
        for path in versions.values():
            typer.echo(str(path))


@fmu_app.command("validate")
def validate_command(
    fmus: list[Path] = typer.Argument(None, help="FMU files (default: every .fmu in fmus/build)."),
) -> None:
    """Validate FMUs with FMPy and load each in a child process; print every problem; exit 1 if there is any."""
    from fmpy.validation import validate_fmu

    from cosim.fmi.build import DEFAULT_OUT_DIR
    from cosim.fmi.fmu import archive_members
    from cosim.fmi.proxy import check_loads

    try:
        if not fmus:
            fmus = sorted(DEFAULT_OUT_DIR.glob("*.fmu"))
            if not fmus:
                raise ConfigError(f"no FMUs in {DEFAULT_OUT_DIR}; run 'cosim fmu build' first")
        for path in fmus:
            archive_members(path, "FMU", FMUError)  # missing, or not a zip: one line before FMPy sees it
    except PROJECT_ERRORS as error:
        raise fail(error) from None
    total = 0
    for path in fmus:
        problems = validate_fmu(str(path))
        if not problems:  # (a model description FMPy refuses is not worth loading)
            loading = check_loads(path)
            problems = [loading] if loading else []
        total += len(problems)
        typer.echo(f"{path}: {'OK' if not problems else f'{len(problems)} problem(s)'}")
        for problem in problems:
            typer.echo(f"  - {problem}")
    if total:
        raise typer.Exit(code=1)


@fmu_app.command("info")
def info_command(
    path: Path = typer.Argument(..., help="An .fmu or .ssp file."),
    causality: list[str] = typer.Option(None, "--causality", help="List only these causalities (repeatable)."),
) -> None:
    """Print the model information, default experiment and variables of an FMU (or an SSP's structure)."""
    from cosim.fmi.info import DEFAULT_CAUSALITIES, fmu_info, ssp_info

    try:
        text = ssp_info(path) if path.suffix.lower() == ".ssp" else fmu_info(path, causality or DEFAULT_CAUSALITIES)
    except PROJECT_ERRORS as error:
        raise fail(error) from None
    typer.echo(text)


def simulation_isolation(setting: str, path: Path) -> str:
    """``--isolation``: ``auto`` runs the project's own built FMUs (``fmus/build``) in process, anything else out.

    Raises
    ------
    ConfigError
        Not one of auto, in_process, process.
    """
    from cosim.fmi.build import DEFAULT_OUT_DIR

    if setting not in ("auto", "in_process", "process"):
        raise ConfigError(f"--isolation: expected auto, in_process or process, got {setting!r}")
    if setting != "auto":
        return setting
    own = path.suffix.lower() == ".fmu" and path.resolve().parent == DEFAULT_OUT_DIR.resolve()
    return "in_process" if own else "process"


@fmu_app.command("simulate", context_settings={"allow_extra_args": True, "ignore_unknown_options": True})
def simulate_command(
    context: typer.Context,
    path: Path = typer.Argument(..., help="The .fmu file, or an .ssp system."),
    start_time: Optional[float] = typer.Option(None, "--start-time", help="Start time [s] (default: the DefaultExperiment, else 0)."),
    stop_time: Optional[float] = typer.Option(None, "--stop-time", help="Stop time [s] (default: the DefaultExperiment, else start + 1)."),
    output_interval: Optional[float] = typer.Option(
        None, "--output-interval", "--step", help="Communication and output interval [s] (default: as FMPy picks it)."),
    output_file: Optional[Path] = typer.Option(None, "--output-file", "--out", help="CSV file to write."),
    assignments: Optional[list[str]] = typer.Option(
        None, "--set", help="NAME=VALUE start value (repeatable); FMPy's --start-values NAME VALUE [NAME VALUE ...] "
                            "works too, after the FMU."),
    output_variables: Optional[list[str]] = typer.Option(
        None, "--output-variables", help="Variables to record (repeatable, or comma-separated; default: the outputs)."),
    input_file: Optional[Path] = typer.Option(None, "--input-file", help="CSV input as FMPy reads it (time first)."),
    method: str = typer.Option("gauss-seidel", "--method", help="Connection order of an SSP: gauss-seidel or jacobi."),
    relative_tolerance: Optional[float] = typer.Option(
        None, "--relative-tolerance", help="For the FMU's internal solver (default: the DefaultExperiment's)."),
    isolation: str = typer.Option(
        "auto", "--isolation", metavar="auto|in_process|process",
        help="Where the FMUs run: in a child process (a crash or hang of the FMU cannot take the command with it), "
             "in this one, or auto: the project's built FMUs here, any other in a child process."),
) -> None:
    """Simulate one FMU or an SSP through the cosim master, like fmpy simulate, and write the rows as CSV.

    Start values: --start-values NAME VALUE [NAME VALUE ...] (as fmpy simulate takes them) or --set NAME=VALUE.
    """
    from cosim.fmi.simulate import SimulationOptions, simulate, write_csv
    from cosim.loop.shutdown import EXIT_SIGNAL, Shutdown
    from cosim.results.files import check_writable_file

    # SIGINT and SIGTERM stop the stepping (also a hanging out-of-process FMU); the rows before are written.
    with Shutdown() as shutdown:
        try:
            if output_file is not None:
                check_writable_file(output_file, "--output-file")
            values = {**parse_start_values(list(context.args)), **parse_assignments(assignments)}
            options = SimulationOptions(start_time, stop_time, output_interval, values, split_names(output_variables),
                                        input_file, method, relative_tolerance, simulation_isolation(isolation, path))
            result = simulate(path, options)
        except PROJECT_ERRORS as error:
            raise fail(error) from None
        except KeyboardInterrupt:  # before the stepping began (loading, initialization)
            raise fail("interrupted", EXIT_SIGNAL) from None
        rows, columns = len(result.times_s), len(result.names)
        with shutdown.protected():
            if output_file is not None:
                write_csv(output_file, result)
                typer.echo(f"wrote {output_file} ({rows} rows, {columns} variables)")
            else:
                typer.echo(f"{rows} rows, {columns} variables (no --output-file: nothing written)")
        shutdown.data_safe()
    if result.error:
        typer.echo(f"error: the run stopped at t = {result.times_s[-1]:.9g} s: {result.error}", err=True)
        raise typer.Exit(code=EXIT_SIGNAL if result.interrupted else 1)


@fmu_app.command("export-ssp")
def export_ssp_command(
    out: Path = typer.Argument(..., help="The .ssp file to write."),
    scenario: str = typer.Option("docking", "--scenario", help="Scenario whose plant parameters the system takes."),
    vehicle: Optional[str] = typer.Option(None, "--vehicle", help="Vehicle whose x0 the system starts at (default: the first)."),
    fmi_version: str = typer.Option("2.0", "--fmi-version", help="FMI version of the FMUs (fmpy.ssp runs 2.0 only)."),
    stop_time: Optional[float] = typer.Option(None, "--stop-time", callback=positive, help="DefaultExperiment stop time to write [s]."),
) -> None:
    """Write the shipped vehicle system (Thrusters4 -> Vehicle3DOF with its parameters) as an SSP."""
    from cosim.config.scenario import load_scenario
    from cosim.plant.models import export_vehicle_ssp
    from cosim.plant.shipped import locate_fmus

    try:
        if out.suffix.lower() != ".ssp":
            raise ConfigError(f"{out}: the file to write must end in .ssp")
        if fmi_version not in ("2.0", "3.0"):
            raise ConfigError(f"--fmi-version: must be 2.0 or 3.0, got {fmi_version!r}")
        cfg = load_scenario(scenario)
        written = export_vehicle_ssp(cfg, vehicle or cfg.vehicles[0].name, locate_fmus(fmi_version), out, stop_time)
    except PROJECT_ERRORS as error:
        raise fail(error) from None
    typer.echo(f"wrote {written}")
