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
  CSV, ``time`` first. FMPy's names and forms: ``--output-variables N E``,
  ``--start-values NAME VALUE ...``, ``--step-size`` (its solver's step,
  ignored for co-simulation as FMPy does), ``--fmi-logging``, ``--validate``,
  ``--show-plot``, ``-h``; ``--out`` and ``--set NAME=VALUE`` are our own
  short forms, and the old ``--step`` (the output interval) still works with a note.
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

from cosim.console import fail, positive, printable
from cosim.errors import PROJECT_ERRORS, ConfigError, FMUError

fmu_app = typer.Typer(no_args_is_help=True, help="Build, inspect, validate and simulate FMUs and SSPs.",
                      context_settings={"help_option_names": ["-h", "--help"]})


def echo(text: str, **kwargs) -> None:
    """``typer.echo`` with control characters escaped (an FMU's names and descriptions are anyone's text)."""
    typer.echo(printable(str(text)), **kwargs)

#: FMI 2.0 and 3.0 causalities (FMI 3.0 has structuralParameter; FMI 2.0 had none of its own).
CAUSALITIES = ("input", "output", "parameter", "calculatedParameter", "structuralParameter", "local", "independent")


def check_causalities(causalities: list[str] | None) -> None:
    """``--causality`` values must be FMI causalities (a typo would list nothing and look like an empty FMU)."""
    from cosim.fmi.variables import near_matches

    for name in causalities or []:
        if name not in CAUSALITIES:
            hint = near_matches(name, CAUSALITIES)
            raise ConfigError(f"--causality: {name!r} is no FMI causality"
                              + (f"; did you mean {', '.join(repr(h) for h in hint)}?" if hint else "")
                              + f" (one of {', '.join(CAUSALITIES)})")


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


#: FMPy's options that take a list (``nargs='+'``): parsed from the command's extra tokens, in order.
LIST_OPTIONS = ("--start-values", "--output-variables")


def parse_list_options(tokens: list[str]) -> tuple[dict[str, str], list[str] | None]:
    """FMPy's ``--start-values NAME VALUE [NAME VALUE ...]`` and ``--output-variables NAME [NAME ...]``.

    Each may repeat; a list runs to the next token that starts with ``--`` (a
    negative number is a value). Returns the start values and the output
    variables (None when not given).

    Raises
    ------
    ConfigError
        An odd number of start-value items, an empty list, or a token that belongs to no option.
    """
    values: dict[str, str] = {}
    names: list[str] | None = None
    k = 0
    while k < len(tokens):
        option, _, inline = tokens[k].partition("=")
        if option not in LIST_OPTIONS:
            raise ConfigError(f"unknown option or argument {tokens[k]!r} (see cosim fmu simulate --help)")
        items = [inline] if inline else []
        k += 1
        while k < len(tokens) and not tokens[k].startswith("--"):
            items.append(tokens[k])
            k += 1
        if option == "--output-variables":
            if not items:
                raise ConfigError("--output-variables: expected one or more variable names")
            names = (names or []) + split_names(items)
        elif not items or len(items) % 2:
            raise ConfigError(f"--start-values: expected NAME VALUE pairs, got {items}")
        else:
            values.update(zip(items[::2], items[1::2]))
    return values, names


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
            echo(str(path))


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
        echo(f"{path}: {'OK' if not problems else f'{len(problems)} problem(s)'}")
        for problem in problems:
            echo(f"  - {problem}")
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
        check_causalities(causality)
        text = ssp_info(path) if path.suffix.lower() == ".ssp" else fmu_info(path, causality or DEFAULT_CAUSALITIES)
    except PROJECT_ERRORS as error:
        raise fail(error) from None
    echo(text)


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
    path: Path = typer.Argument(..., metavar="FMU_OR_SSP", help="The .fmu file, or an .ssp system."),
    start_time: Optional[float] = typer.Option(None, "--start-time", metavar="START_TIME",
                                               help="Start time [s] (default: the DefaultExperiment, else 0)."),
    stop_time: Optional[float] = typer.Option(None, "--stop-time", metavar="STOP_TIME",
                                              help="Stop time [s] (default: the DefaultExperiment, else start + 1)."),
    output_interval: Optional[float] = typer.Option(
        None, "--output-interval", metavar="OUTPUT_INTERVAL",
        help="Communication and output interval [s] (default: as FMPy picks it)."),
    step_size: Optional[float] = typer.Option(
        None, "--step-size", metavar="STEP_SIZE", callback=positive,
        help="FMPy's step of its own solver for a model-exchange FMU; a co-simulation FMU steps with its own "
             "solver, so FMPy ignores it there, and so does this command (it says so)."),
    output_file: Optional[Path] = typer.Option(None, "--output-file", "--out", metavar="OUTPUT_FILE",
                                               help="CSV file to write."),
    assignments: Optional[list[str]] = typer.Option(
        None, "--set", metavar="NAME=VALUE", help="A start value (repeatable), beside FMPy's --start-values."),
    input_file: Optional[Path] = typer.Option(None, "--input-file", metavar="INPUT_FILE",
                                              help="CSV input as FMPy reads it (time first)."),
    method: str = typer.Option("gauss-seidel", "--method", metavar="METHOD",
                               help="Connection order of an SSP: gauss-seidel or jacobi."),
    relative_tolerance: Optional[float] = typer.Option(
        None, "--relative-tolerance", metavar="RELATIVE_TOLERANCE",
        help="For the FMU's internal solver (default: the DefaultExperiment's)."),
    debug_logging: bool = typer.Option(False, "--debug-logging", help="Print the FMU's own log messages (loggingOn)."),
    fmi_logging: bool = typer.Option(False, "--fmi-logging", help="Print every FMI call, its arguments and status."),
    validate: bool = typer.Option(False, "--validate", help="Validate the FMU (fmpy.validation) before simulating."),
    show_plot: bool = typer.Option(False, "--show-plot", help="Plot the result (saved as a PNG without a display)."),
    isolation: str = typer.Option(
        "auto", "--isolation", metavar="ISOLATION",
        help="Where the FMUs run: process (a child process: a crash or hang of the FMU cannot take the command "
             "with it), in_process, or auto: the project's built FMUs here, any other in a child process."),
    output_interval_alias: Optional[float] = typer.Option(None, "--step", hidden=True, callback=positive),
) -> None:
    """Simulate one FMU or an SSP through the cosim master, like fmpy simulate, and write the rows as CSV.

    FMPy's list options work as FMPy takes them: --start-values NAME VALUE [NAME VALUE ...] and
    --output-variables NAME [NAME ...] (default: the outputs), anywhere after the FMU.
    """
    from cosim.fmi.simulate import SimulationOptions, simulate, write_csv
    from cosim.loop.shutdown import EXIT_SIGNAL, Shutdown
    from cosim.results.files import check_writable_file

    # SIGINT and SIGTERM stop the stepping (also a hanging out-of-process FMU); the rows before are written.
    with Shutdown() as shutdown:
        try:
            if output_file is not None:
                check_writable_file(output_file, "--output-file")
            start_values, output_variables = parse_list_options(list(context.args))
            interval = _output_interval(output_interval, output_interval_alias, step_size)
            if validate:
                _validate_or_fail(path)
            options = SimulationOptions(start_time, stop_time, interval, {**start_values, **parse_assignments(assignments)},
                                        output_variables, input_file, method, relative_tolerance,
                                        simulation_isolation(isolation, path), debug_logging, fmi_logging)
            if debug_logging:
                from cosim.fmi.fmu import log_fmu_messages

                log_fmu_messages()
            result = simulate(path, options)
        except PROJECT_ERRORS as error:
            raise fail(error) from None
        except KeyboardInterrupt:  # before the stepping began (loading, initialization)
            raise fail("interrupted", EXIT_SIGNAL) from None
        with shutdown.protected():
            _write_simulation(result, output_file, write_csv)
            if show_plot:
                _show_plot(result, output_file)
        shutdown.data_safe()
    if result.error:
        echo(f"error: the run stopped at t = {result.times_s[-1]:.9g} s: {result.error}", err=True)
        raise typer.Exit(code=EXIT_SIGNAL if result.interrupted else 1)


def _output_interval(output_interval: float | None, alias: float | None, step_size: float | None) -> float | None:
    """The output interval from ``--output-interval`` (or the old ``--step``); ``--step-size`` is not it."""
    if alias is not None:
        if output_interval is not None:
            raise ConfigError("--step: give the output interval once, as --output-interval")
        echo("note: --step is --output-interval (FMPy's name); FMPy's --step-size is its own solver's step",
                   err=True)
        output_interval = alias
    if step_size is not None:
        echo(f"note: --step-size {step_size:g} ignored: a co-simulation FMU steps with its own solver "
                   "(as in fmpy simulate); the communication step is --output-interval", err=True)
    return output_interval


def _validate_or_fail(path: Path) -> None:
    """``--validate``: FMPy's checks of the model description; every problem, then a one-line error."""
    if path.suffix.lower() == ".ssp":
        from fmpy.ssp.ssd import read_ssd

        try:
            read_ssd(str(path), validate=True)
        except Exception as error:  # noqa: BLE001 - fmpy raises plain exceptions for schema errors
            raise ConfigError(f"{path}: the SSP is not valid: {error}") from None
        return
    from fmpy.validation import validate_fmu

    problems = validate_fmu(str(path))
    for problem in problems:
        echo(f"  {problem}", err=True)
    if problems:
        raise ConfigError(f"{path}: the FMU is not valid ({len(problems)} problem(s), above)")


def _write_simulation(result, output_file: Path | None, write_csv) -> None:
    rows, columns = len(result.times_s), len(result.names)
    if output_file is not None:
        write_csv(output_file, result)
        echo(f"wrote {output_file} ({rows} rows, {columns} variables)")
    else:
        echo(f"{rows} rows, {columns} variables (no --output-file: nothing written)")


def _show_plot(result, output_file: Path | None) -> None:
    """``--show-plot``: one panel per recorded variable against time; a PNG when there is no display."""
    import matplotlib
    import matplotlib.pyplot as plt
    import numpy as np

    numeric = [n for n in result.names if np.asarray(result.columns[n]).dtype.kind in "biuf"]
    figure, axes = plt.subplots(max(len(numeric), 1), 1, sharex=True, squeeze=False,
                                figsize=(8, 1.8 * max(len(numeric), 1) + 0.6))
    for ax, name in zip(axes[:, 0], numeric):
        ax.plot(result.times_s, np.asarray(result.columns[name]), drawstyle="steps-post" if np.asarray(
            result.columns[name]).dtype.kind in "biu" else "default")
        ax.set_ylabel(name)
        ax.grid(True, alpha=0.3)
    axes[-1, 0].set_xlabel("time [s]")
    if matplotlib.get_backend().lower() in ("agg", "pdf", "svg", "ps", "cairo", "template"):
        target = (output_file.with_suffix(".png") if output_file is not None else Path("simulate.png"))
        figure.savefig(target, dpi=100, bbox_inches="tight")
        echo(f"no display: the plot is in {target}")
    else:
        plt.show()
    plt.close(figure)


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
    echo(f"wrote {written}")
