"""``cosim campaign`` and ``cosim report``.

The library is imported inside each command, so that ``cosim --help`` and the
light commands do not pay for it (``cosim.campaign.runner`` costs 1.4 s of
imports, the report 0.6 s for matplotlib and pandas; ``python -X importtime``).
"""

from __future__ import annotations

import importlib.util
from pathlib import Path
from typing import Optional

import typer
from rich.markup import escape
from rich.progress import (
    BarColumn,
    MofNCompleteColumn,
    Progress,
    TextColumn,
    TimeElapsedColumn,
    TimeRemainingColumn,
)

from cosim.config.base import folder_slug
from cosim.console import SafeConsole, fail, positive
from cosim.errors import PROJECT_ERRORS, ConfigError

console = SafeConsole()


def campaign_command(
    campaign: str = typer.Argument(..., help="A campaign YAML, or a shipped campaign name (smoke, comms_degradation)."),
    out: Optional[Path] = typer.Option(None, "--out", "-o", help="Output folder (default results/campaigns/<name>)."),
    jobs: Optional[int] = typer.Option(None, "-j", "--jobs", help="Local worker processes (default: the core count)."),
    dask_local: Optional[int] = typer.Option(None, "--dask-local", help="Run on a new Dask LocalCluster with N worker processes."),
    scheduler: Optional[str] = typer.Option(None, "--scheduler", help="Run on an existing Dask cluster: tcp://HOST:PORT."),
    resume: bool = typer.Option(False, "--resume", help="Continue the campaign in --out: keep finished runs, run the rest."),
    retry_failed: bool = typer.Option(False, "--retry-failed", help="With --resume, also rerun the runs recorded as failed."),
    set_: list[str] = typer.Option([], "--set", help="Extra fixed override for every case: dotted.path=YAML_VALUE (repeatable)."),
    no_figures: bool = typer.Option(False, "--no-figures", help="Skip each run's PNG figures (the default unless the file asks)."),
    figures: bool = typer.Option(False, "--figures", help="Write each run's PNG figures (runs/<id>/figures/)."),
    overwrite: bool = typer.Option(False, "--overwrite", help="Clear a previous campaign in --out and start again."),
    dry_run: bool = typer.Option(False, "--dry-run", help="Validate and list the cases; run nothing."),
    max_cases: int = typer.Option(5000, "--max-cases", callback=positive,
                                  help="Refuse a campaign of more cases than this (each is validated before anything runs)."),
    run_timeout: Optional[float] = typer.Option(None, "--run-timeout", metavar="S",
                                                help="Stop a run after S seconds and record it as status timeout "
                                                     "(what it recorded is kept)."),
) -> None:
    """Run every case of a campaign; write DIR/runs.parquet and DIR/runs/<id>/.

    Every case is resolved and validated before anything runs. Results are
    written atomically as each run finishes; after a crash or Ctrl-C, run the
    same command with --resume. Exit status: 0 all ok, 1 some runs failed,
    2 invalid input, 130 interrupted.
    """
    from cosim.campaign.runner import run_campaign
    from cosim.campaign.spec import load_campaign
    from cosim.loop.shutdown import Shutdown

    try:
        spec = load_campaign(campaign, set_, max_cases)
        if retry_failed and not resume:
            raise ConfigError("--retry-failed reruns the failed runs of a campaign being resumed: it needs --resume")
        if scheduler is not None:
            check_scheduler_address(scheduler)
        if run_timeout is not None and not 0 < run_timeout < float("inf"):
            raise ConfigError(f"--run-timeout: must be a positive number of seconds, got {run_timeout}")
    except PROJECT_ERRORS as exc:
        raise fail(exc) from None
    if figures and no_figures:
        raise fail("--figures and --no-figures exclude each other")
    if figures or no_figures:
        spec = spec.with_figures(figures)
    out_dir = out or Path("results") / "campaigns" / folder_slug(spec.name, "campaign")
    axes = ", ".join(f"{p} ({len(v)})" for p, v in spec.axes.items())
    console.print(f"campaign [bold]{escape(spec.name)}[/bold]: {len(spec.cases)} runs over {escape(axes)} -> {out_dir}", highlight=False)
    if dry_run:
        for case in spec.cases:
            values = ", ".join(f"{p}={v}" for p, v in case.values.items())
            console.print(f"  {case.index:4d}  {case.run_id}  {escape(values)}", highlight=False)
        return
    try:
        from cosim.campaign.store import check_out_dir

        check_out_dir(spec, out_dir, resume, overwrite)  # (before any worker starts)
    except PROJECT_ERRORS as exc:
        raise fail(exc) from None
    executor = _open_executor(jobs, dask_local, scheduler)
    columns = (TextColumn("[bold]{task.description}"), BarColumn(), MofNCompleteColumn(),
               TextColumn("[red]{task.fields[failed]} failed[/red]"), TextColumn("{task.fields[running]} running"),
               TimeElapsedColumn(), TextColumn("ETA"), TimeRemainingColumn())
    try:
        # (SIGTERM stops a campaign like Ctrl-C: workers cancelled, the finished runs and the table kept)
        with Shutdown(), Progress(*columns, console=console) as progress:
            task = progress.add_task("runs", total=len(spec.cases), failed=0, running=0)

            def tick(finished: int, failed: int, total: int, running: int) -> None:
                progress.update(task, completed=finished, total=total, failed=failed, running=running)

            result = run_campaign(spec, out_dir, executor, resume=resume, retry_failed=retry_failed,
                                  overwrite=overwrite, progress=tick, run_timeout_s=run_timeout)
    except PROJECT_ERRORS as exc:
        executor.close(cancel=True)
        raise fail(exc) from None
    finally:
        try:
            executor.close()
        except Exception:  # noqa: BLE001 - already closed after Ctrl-C
            pass
    resumed = f", {result.skipped} kept from before" if result.skipped else ""
    console.print(
        f"{result.finished}/{result.total} runs finished ({result.failed} failed{resumed}) in {result.wall_s:.1f} s "
        f"-> {out_dir}/runs.parquet", highlight=False)
    if result.interrupted:
        console.print(f"[yellow]interrupted:[/yellow] finished runs are kept; continue with --resume --out {out_dir}", highlight=False)
        raise typer.Exit(130)
    console.print(f"report: cosim report {out_dir}", highlight=False)
    if result.failed:
        raise typer.Exit(1)


#: URL schemes a Dask scheduler listens on (distributed's comm backends).
SCHEDULER_SCHEMES = ("tcp", "tls", "ws", "wss")


def check_scheduler_address(address: str) -> str:
    """``--scheduler``: ``SCHEME://HOST:PORT`` with a known scheme, a host and a port 1-65535; else a ConfigError."""
    scheme, sep, rest = address.partition("://")
    host, colon, port = rest.rpartition(":")
    problem = None
    if not sep or scheme not in SCHEDULER_SCHEMES:
        problem = f"expected {' or '.join(s + '://' for s in SCHEDULER_SCHEMES)}HOST:PORT"
    elif not colon or not host.strip("[]"):
        problem = "expected HOST:PORT after the scheme"
    elif not (port.isascii() and port.isdigit() and 1 <= int(port) <= 65535):
        problem = f"port {port!r} is not a number in 1..65535"
    if problem:
        raise ConfigError(f"--scheduler {address!r}: {problem} (e.g. tcp://127.0.0.1:8786)")
    return address


def _open_executor(jobs: Optional[int], dask_local: Optional[int], scheduler: Optional[str]):
    """The executor the options ask for (Dask if --dask-local or --scheduler, else local processes), announced."""
    try:
        if dask_local is not None or scheduler is not None:
            from cosim.campaign.executors import make_executor

            executor = make_executor(jobs, dask_local, scheduler)
            link = executor.dashboard_link
            if link and importlib.util.find_spec("bokeh") is None:  # distributed serves the dashboard with bokeh only
                link += " (install bokeh to see it)"
            where = (f"a new LocalCluster of {executor.workers} worker process(es), one thread each" if dask_local is not None
                     else f"the scheduler {scheduler}: {executor.workers} worker thread(s)")
            console.print(f"Dask: {where}" + (f"; dashboard {link}" if link else ""), highlight=False)
            return executor
        from cosim.campaign.executors import LocalExecutor, default_jobs

        executor = LocalExecutor(jobs if jobs is not None else default_jobs())
        console.print(f"local: {executor.workers} worker process(es)", highlight=False)
        return executor
    except PROJECT_ERRORS as exc:
        raise fail(exc) from None


def report_command(
    directory: Path = typer.Argument(..., help="A campaign output folder."),
    x: Optional[str] = typer.Option(None, "--x", help="Heatmap x axis (a swept path; default the first axis)."),
    y: Optional[str] = typer.Option(None, "--y", help="Heatmap y axis (default the second axis)."),
    line: Optional[str] = typer.Option(None, "--line", help="Line-plot x axis: a swept path or a metric column (default: a latency axis, "
                                       "else mean_delivery_latency_ms if present, else the third axis)."),
    worst: int = typer.Option(10, "--worst", min=0, help="Rows in the worst-cases table."),
) -> None:
    """Write DIR/report.md with figures under DIR/figures."""
    from cosim.campaign.report import write_report

    try:
        path = write_report(directory, x=x, y=y, line=line, worst=worst)
    except PROJECT_ERRORS as exc:
        raise fail(exc) from None
    console.print(f"wrote {path} and {directory}/figures/", highlight=False)
