"""``cosim run``: one closed-loop scenario, a summary table, and its files.

The library is imported inside the command, so that ``cosim --help`` and the
light commands do not pay for it (``cosim.loop`` costs 1.6 s of imports:
CasADi, FMPy, python-can; ``python -X importtime``).
"""

from __future__ import annotations

from pathlib import Path
from typing import Optional

import typer
from rich.markup import escape
from rich.progress import (
    BarColumn,
    Progress,
    TextColumn,
    TimeElapsedColumn,
    TimeRemainingColumn,
)
from rich.table import Table

from cosim.config.base import SCENARIO_PACKAGE, folder_slug, shipped_names
from cosim.console import SafeConsole, fail
from cosim.errors import PROJECT_ERRORS
from cosim.loop.shutdown import (  # (signal and threading only: no start-up cost)
    EXIT_SIGNAL,
    Shutdown,
)

console = SafeConsole()

SUMMARY_KEYS = (
    ("docked", "docked"),
    ("within_limits", "docked within limits"),
    ("failed_limit", "not within limits because"),
    ("failure_cause", "what the negotiation shows"),
    ("t_dock_s", "t_dock [s]"),
    ("final_distance_m", "final distance [m]"),
    ("min_distance_m", "min distance [m]"),
    ("max_bearing_violation_deg", "max bearing violation [deg]"),
    ("max_target_distance_m", "max distance to target [m]"),
    ("closed_loop_cost", "closed-loop cost (17)"),
    ("solve_ms_p50", "solve p50 [ms]"),
    ("step_ms_p50", "step p50 [ms]"),
    ("realtime_factor", "realtime factor (simulated s / controller wall s)"),
    ("safety_net_solves", "solves handed to the safety net"),
    ("solver_fallbacks", "solver fallbacks"),
    ("stale_rounds", "stale rounds"),
    ("wire_bits_per_s", "wire rate [bit/s]"),
    ("channel_utilization", "channel utilization"),
    ("data_age_ms_p50", "data age p50 [ms]"),
    ("data_age_ms_p99", "data age p99 [ms]"),
    ("dual_updates_per_s", "dual updates [1/s]"),
)


def format_value(value) -> str:
    if value is None:
        return "-"
    if isinstance(value, bool):
        return "yes" if value else "no"
    if isinstance(value, float):
        return f"{value:.4g}"
    if isinstance(value, dict):  # per vehicle
        return ", ".join(f"{key} {format_value(item)}" for key, item in value.items())
    return str(value)


def violation_line(broken: dict) -> str:
    """One broken limit of ``metrics.json``'s ``limit_violations``, in words."""
    unit = "deg" if broken["limit"] == "bearing" else "m"
    return (f"limit broken: {broken['limit']} {broken['of']}: worst {broken['worst']:.4g} {unit} > {broken['bound']:.4g} {unit}"
            f" (by {broken['by']:.3g}), first at t={broken['first_time_s']:.2f} s")


def summary_table(metrics: dict, title: str) -> Table:
    table = Table(title=title, show_header=True)
    table.add_column("metric")
    table.add_column("value", justify="right")
    for key, label in SUMMARY_KEYS:
        if key in metrics:
            table.add_row(escape(label), format_value(metrics[key]))
    return table


def _run_with_progress(cfg, out_dir: Path, fmus: dict, figures: bool, shutdown) -> dict:
    """A progress bar on a terminal; elsewhere (a log, CI) a line at every tenth of the run."""
    from cosim.loop.session import run_scenario

    if not console.is_terminal:
        reported = [0]

        def line(done: int, total: int) -> None:
            tenth = 10 * done // max(total, 1)
            if tenth > reported[0]:
                reported[0] = tenth
                console.print(f"simulating: {done}/{total} steps ({10 * tenth} %)", highlight=False)

        return run_scenario(cfg, out_dir, fmus, progress=line, figures=figures, shutdown=shutdown)
    with Progress(TextColumn("simulating"), BarColumn(), TextColumn("{task.completed}/{task.total} steps"),
                  TimeElapsedColumn(), TimeRemainingColumn(), console=console, transient=True) as progress:
        task = progress.add_task("run", total=None)

        def tick(done: int, total: int) -> None:
            progress.update(task, completed=done, total=total)

        return run_scenario(cfg, out_dir, fmus, progress=tick, figures=figures, shutdown=shutdown)


def run_command(
    scenario: str = typer.Argument("docking", help=f"A shipped scenario ({', '.join(shipped_names(SCENARIO_PACKAGE))}) or a YAML path."),
    out: Optional[Path] = typer.Option(None, "--out", "-o", help="Output folder (default results/<scenario>-<run id>)."),
    duration: Optional[float] = typer.Option(None, "--duration", help="Simulated seconds (overrides duration_s)."),
    set_: list[str] = typer.Option([], "--set", help="Override a field: dotted.path=YAML_VALUE (repeatable)."),
    no_figures: bool = typer.Option(False, "--no-figures", help="Skip the PNG figures."),
    overwrite: bool = typer.Option(False, "--overwrite", help="Replace a previous run's files in --out (default: refuse a non-empty folder)."),
) -> None:
    """Run one scenario: plant FMUs <-> DMPC agents through the master."""
    from cosim.config.scenario import load_scenario
    from cosim.plant.shipped import locate_fmus
    from cosim.results.files import OutputFolder

    # The whole command inside one Shutdown: a signal after the run (while the summary prints) is counted, not fatal.
    with Shutdown() as shutdown:
        try:
            cfg = load_scenario(scenario, set_, duration)
            fmus = locate_fmus(cfg.plant.fmi_version)
            out_dir = out or Path("results") / f"{folder_slug(cfg.name, 'scenario')}-{cfg.run_id()}"
            with OutputFolder(out_dir, overwrite, kind="run", run_id=cfg.run_id()):
                console.print(f"scenario [bold]{escape(cfg.name)}[/bold] ({cfg.controller.mode}, backend "
                              f"{escape(cfg.controller.backend)}), run id {cfg.run_id()} -> {escape(str(out_dir))}",
                              highlight=False)
                metrics = _run_with_progress(cfg, out_dir, fmus, not no_figures, shutdown)
            _print_outcome(metrics, cfg, out_dir)
        except PROJECT_ERRORS as exc:
            raise fail(exc) from None
        except KeyboardInterrupt:  # before the loop started, or after the data was written (figures, summary)
            raise fail("interrupted", EXIT_SIGNAL) from None


def _print_outcome(metrics: dict, cfg, out_dir: Path) -> None:
    """The summary table, and the exit status: 130 if interrupted, 1 if an error stopped the run."""
    console.print(summary_table(metrics, escape(f"{cfg.name} — {cfg.controller.mode}")))
    for broken in metrics.get("limit_violations") or []:
        console.print(escape(violation_line(broken)), highlight=False, soft_wrap=True)
    if metrics.get("error"):
        console.print(f"[red]run stopped:[/red] {escape(str(metrics['error']))} (recorded data kept in "
                      f"{escape(str(out_dir))})", highlight=False)
        raise typer.Exit(EXIT_SIGNAL if metrics["status"] == "interrupted" else 1)
    console.print(f"wrote {escape(str(out_dir))}/: {escape(', '.join(written_files(out_dir)))}", highlight=False)


def written_files(out_dir: Path) -> list[str]:
    """The files a run left in ``out_dir`` (its own lock file aside), a folder of figures as ``figures/ (N)``."""
    names = []
    for path in sorted(out_dir.iterdir()):
        if path.name.startswith("."):
            continue
        if path.is_dir():
            names.append(f"{path.name}/ ({sum(1 for p in path.rglob('*') if p.is_file())} files)")
        else:
            names.append(path.name)
    return names
