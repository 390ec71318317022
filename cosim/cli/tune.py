"""``cosim tune``: search the negotiation settings that dock over a modem within the limits (docs/tune.md).

The library is imported inside the command (Optuna, the campaign runner), so
that ``cosim --help`` does not pay for it.
"""

from __future__ import annotations

import time
from pathlib import Path
from typing import Optional

import typer
from rich.markup import escape
from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeElapsedColumn, TimeRemainingColumn

from cosim.cli.campaign import _open_executor
from cosim.config.base import SCENARIO_PACKAGE, shipped_names
from cosim.console import SafeConsole, fail
from cosim.errors import PROJECT_ERRORS
from cosim.loop.budget import DEFAULT_SAFETY_NET_BUDGET

console = SafeConsole()


def tune_command(
    scenario: str = typer.Argument("docking_acoustic", help=f"A shipped scenario ({', '.join(shipped_names(SCENARIO_PACKAGE))}) or a YAML path."),
    out: Path = typer.Option(..., "--out", "-o", help="Output folder: study.db, runs/, trials.parquet, best.yaml, pareto.yaml, report.md."),
    trials: int = typer.Option(20, "--trials", help="Trials in the study (with --resume: the total, counting the earlier ones)."),
    seeds: int = typer.Option(3, "--seeds", help="Seeded loss realisations per trial; a trial counts only if all are within limits."),
    space: Optional[Path] = typer.Option(None, "--space", help="Search space YAML (replaces the default, or narrows it with extends: default)."),
    jobs: Optional[int] = typer.Option(None, "-j", "--jobs", help="Local worker processes (default: the core count)."),
    dask_local: Optional[int] = typer.Option(None, "--dask-local", help="Run on a new Dask LocalCluster with N worker processes."),
    scheduler: Optional[str] = typer.Option(None, "--scheduler", help="Run on an existing Dask cluster: tcp://HOST:PORT."),
    set_: list[str] = typer.Option([], "--set", help="Fixed override, e.g. the modem: dotted.path=YAML_VALUE (repeatable)."),
    resume: bool = typer.Option(False, "--resume", help="Continue the study in --out (also after kill -9)."),
    run_timeout: Optional[float] = typer.Option(None, "--run-timeout", help="Seconds of wall time a run may take; past it the run is a timeout."),
    sampler: str = typer.Option("tpe", "--sampler", help="Optuna sampler: tpe (default) or nsga2, both seeded."),
    sampler_seed: int = typer.Option(0, "--sampler-seed", min=0, help="Seed of the sampler (0 or more)."),
    check_seeds: Optional[int] = typer.Option(None, "--check-seeds", help="Re-run the fastest trials on this many seeds the search never saw (default: --seeds; 0: no check)."),
    stage_seeds: int = typer.Option(3, "--stage-seeds", help="Run a trial's seeds in stages of this many; a trial out of limits in a stage runs no more."),
    check_candidates: int = typer.Option(5, "--check-candidates", help="Re-check at most this many of the fastest trials, fastest first, until one holds on the unseen seeds."),
    baseline: bool = typer.Option(True, "--baseline/--no-baseline", help="Run the scenario's own settings as the first trial."),
    safety_net_budget: float = typer.Option(DEFAULT_SAFETY_NET_BUDGET, "--safety-net-budget", help="Share of a run's control steps in which a vehicle may hand a solve to the solver's safety net; past it the run stops, status solver_budget (0: no budget)."),
) -> None:
    """Search negotiation settings: minimise worst-seed t_dock and wire rate, within limits in every seed.

    Exit status: 0 done (also when no trial was within limits: the report says so), 2 invalid input, 130 interrupted.
    """
    from cosim.loop.shutdown import Shutdown
    from cosim.tune.report import write_outputs
    from cosim.tune.study import TuneSettings, check_settings, run_tune

    settings = TuneSettings(scenario, out, trials, seeds, space, list(set_), resume, run_timeout, sampler, sampler_seed,
                            seeds if check_seeds is None else check_seeds, check_candidates,
                            stage_seeds, baseline, safety_net_budget)
    try:
        base, searched = check_settings(settings)
    except PROJECT_ERRORS as exc:
        raise fail(exc) from None
    console.print(f"tune [bold]{escape(base['name'])}[/bold]: {trials} trials x {seeds} seeds over "
                  f"{len(searched.params)} parameters ({escape(searched.source)}) -> {out}", highlight=False)
    executor = _open_executor(jobs, dask_local, scheduler)
    try:
        with Shutdown(), _progress(trials) as tick:
            result = run_tune(settings, executor, tick)
        summary = write_outputs(out, result.study, result.base, seeds)
    except PROJECT_ERRORS as exc:
        executor.close(cancel=True)
        raise fail(exc) from None
    except KeyboardInterrupt:
        executor.close(cancel=True)
        console.print(f"[yellow]interrupted:[/yellow] continue with --resume --out {out}", highlight=False)
        raise typer.Exit(130) from None
    finally:
        try:
            executor.close()
        except Exception:  # noqa: BLE001 - already closed
            pass
    _print_summary(result, summary, out)


class _progress:
    """A rich progress bar (trials, best so far, ETA) on a terminal; a line per finished trial otherwise."""

    def __init__(self, total: int) -> None:
        self.total = total
        self.best: float | None = None
        self.bar = Progress(TextColumn("trials"), BarColumn(), MofNCompleteColumn(), TextColumn("{task.fields[best]}"),
                            TimeElapsedColumn(), TextColumn("ETA"), TimeRemainingColumn(), console=console) \
            if console.is_terminal else None
        self.start = time.perf_counter()

    def __enter__(self):
        if self.bar is not None:
            self.bar.__enter__()
            self.task = self.bar.add_task("trials", total=self.total, best="best: -")
        return self.tick

    def __exit__(self, *exc) -> None:
        if self.bar is not None:
            self.bar.__exit__(*exc)

    def tick(self, record, done: int, total: int) -> None:
        outcome = record.outcome
        if outcome is not None and outcome.within_limits and (self.best is None or outcome.t_dock_s < self.best):
            self.best = outcome.t_dock_s
        best = f"best within limits: {self.best:.2f} s" if self.best is not None else "best within limits: none yet"
        if self.bar is not None:
            self.bar.update(self.task, completed=done, total=total, best=best)
            return
        if outcome is None:
            what = f"invalid settings: {record.error}"
        else:
            verdict = "within limits" if outcome.within_limits else f"not within limits ({outcome.failed_limit})"
            what = (f"t_dock {outcome.t_dock_s:.2f} s, wire {outcome.wire_bits_per_s:.0f} bit/s, {verdict}, "
                    f"{outcome.seeds_within} seeds within")
        console.print(f"trial {record.number} ({done}/{total}, {time.perf_counter() - self.start:.0f} s): {escape(what)}; {best}",
                      highlight=False, soft_wrap=True)


def _print_summary(result, summary, out: Path) -> None:
    from cosim.tune.outputs import baseline_summary, none_held, rechecks

    adopted = f", {result.adopted} resumed" if result.adopted else ""
    reused = f", {result.reused_runs} runs kept from before" if result.reused_runs else ""
    console.print(f"{summary.trials} trials ({result.told} this time{adopted}{reused}) in {result.wall_s:.1f} s; "
                  f"within limits in every seed: {summary.within}", highlight=False, soft_wrap=True)
    baseline = baseline_summary(result.study, result.settings.seeds)
    if baseline:
        console.print(baseline, highlight=False, soft_wrap=True)
    if summary.best is not None:
        best = summary.best
        console.print(f"best: trial {best.number}, t_dock {best.values[0]:.2f} s (worst seed), wire {best.values[1]:.0f} bit/s "
                      f"-> {summary.best_path}", highlight=False, soft_wrap=True)
        checked = rechecks(result.study)  # (read once: each read is a query of the study's storage)
        for record in checked:
            console.print(f"re-checked trial {record['trial']} on {len(record['seeds'])} unseen seeds: {record['within']} "
                          f"within limits, worst t_dock {record['t_dock_worst_s']:.2f} s", highlight=False, soft_wrap=True)
        if none_held(checked):
            console.print("[yellow]none of the re-checked trials held on the unseen seeds[/yellow]: best.yaml is the "
                          "search's fastest (see report.md)", highlight=False, soft_wrap=True)
    else:
        closest = summary.closest
        near = (f"; the closest: trial {closest.number} (violated: {closest.user_attrs.get('failed_limit')})"
                if closest is not None else "")
        console.print(f"no trial was within limits in every seed{near}; no best.yaml", highlight=False, soft_wrap=True)
    console.print(f"wrote {out}/trials.parquet, pareto.yaml, report.md; dashboard: optuna-dashboard sqlite:///{out.resolve()}/study.db",
                  highlight=False, soft_wrap=True)
