"""``DIR/report.md`` of a tuning, with its figures, and every output file of :mod:`cosim.tune.outputs`."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

from cosim.results.files import write_text_atomic
from cosim.tune.outputs import (
    FIGURES,
    as_set,
    baseline_summary,
    best_trial,
    closest_trial,
    draw_failures,
    draw_history,
    draw_importances,
    draw_pareto_figure,
    failure_counts,
    finished_trials,
    importances,
    none_held,
    pareto_trials,
    rechecks,
    set_options,
    write_best,
    write_pareto,
    write_trials_table,
)


@dataclass
class TuneSummary:
    """What the outputs say, for the command's closing lines."""

    trials: int
    within: int
    best: object
    closest: object
    best_path: Path | None
    report: Path


def write_outputs(out_dir: Path, study, base: dict, seeds: int) -> TuneSummary:
    """trials.parquet, best.yaml (if any trial is within limits), pareto.yaml, report.md and its figures."""
    out_dir = Path(out_dir)
    write_trials_table(out_dir, study)
    best_path = write_best(out_dir, study, base)
    write_pareto(out_dir, study, base)
    fig_dir = out_dir / FIGURES
    fig_dir.mkdir(exist_ok=True)
    figures = []
    if finished_trials(study):
        draw_pareto_figure(fig_dir / "pareto.png", study)
        draw_history(fig_dir / "history.png", study)
        figures += [("Pareto front: t_dock against wire rate", "pareto.png"), ("Optimisation history", "history.png")]
    found = importances(study)
    if found:
        draw_importances(fig_dir / "importances.png", found)
        figures.append(("Parameter importances (Optuna)", "importances.png"))
    counts = failure_counts(study)
    if counts:
        draw_failures(fig_dir / "failures.png", counts)
        figures.append(("Which limit stopped the failing trials", "failures.png"))
    lines = _head(out_dir, study, base, seeds, counts) + _pareto_lines(study)
    if not found:
        lines += ["Parameter importances: too few finished trials (or no varying parameter) to estimate them.", ""]
    for title, name in figures:
        lines += [f"## {title}", "", f"![{title}]({FIGURES}/{name})", ""]
    report = out_dir / "report.md"
    write_text_atomic(report, "\n".join(lines))
    done = finished_trials(study)
    return TuneSummary(len(study.get_trials(deepcopy=False)), sum(bool(t.user_attrs.get("within_limits")) for t in done),
                       best_trial(study), closest_trial(study), best_path, report)


def _modem(base: dict) -> str:
    net = base.get("network") or {}
    if net.get("preset") is None:
        return "the ideal link (no modem)"
    skip = {"preset", "encoding", "mac", "queue_policy", "key", "charge_solver_time", "edges", "topology"}
    extra = ", ".join(f"{k} {v}" for k, v in net.items() if k not in skip)
    return f"`{net['preset']}` ({net.get('topology')}{', ' + extra if extra else ''})"


def _head(out_dir: Path, study, base: dict, seeds: int, counts) -> list[str]:
    trials = study.get_trials(deepcopy=False)
    done = finished_trials(study)
    within = [t for t in done if t.user_attrs.get("within_limits")]
    limits = base["limits"]
    lines = [f"# Tuning report: {base['name']}", "",
             f"- modem: {_modem(base)}; {seeds} seeds per trial (scenario seed {base['seed']} + 0..{seeds - 1})",
             f"- limits: bearing violation <= {limits['max_bearing_violation_deg']} deg, keep-within distance "
             f"<= bound + {limits['distance_tolerance_m']} m, docked, in every seed",
             f"- trials: {len(trials)}; finished {len(done)}; within limits in every seed: {len(within)}",
             f"- the study: `{out_dir.name}/study.db` (`optuna-dashboard sqlite:///{out_dir}/study.db`)"]
    baseline = baseline_summary(study, seeds)
    lines += [f"- {baseline}" if baseline else "- the scenario's own settings were not run (`--no-baseline`)", ""]
    best = best_trial(study)
    if best is not None:
        lines += [f"**Best within limits: trial {best.number}**, worst-seed t_dock {best.values[0]:.2f} s, wire rate "
                  f"{best.values[1]:.0f} bit/s per vehicle; its scenario: `best.yaml`.", "",
                  "    " + set_options(base, best.params), ""]
        lines += _recheck_lines(study)
    else:
        closest = closest_trial(study)
        lines += ["**No trial was within limits in every seed**; `best.yaml` is not written.", ""]
        if closest is not None:
            lines += [f"The closest: trial {closest.number} ({closest.user_attrs.get('seeds_within', 0)} of {seeds} seeds "
                      f"within limits; violated: {closest.user_attrs.get('failed_limit')}; constraints "
                      f"{[round(c, 3) for c in closest.user_attrs.get('constraints', [])]} (bearing excess deg, "
                      "distance excess m, seeds not docked)).", "",
                      "    " + set_options(base, closest.params), ""]
    if counts:
        lines += ["Which limit stopped the failing trials: " + ", ".join(f"{n} {c}" for n, c in counts.most_common()), ""]
    failed = [t for t in trials if t.user_attrs.get("error")]
    if failed:
        lines += [f"{len(failed)} trials made no valid scenario, e.g. trial {failed[0].number}: {failed[0].user_attrs['error']}", ""]
    return lines


def _recheck_lines(study) -> list[str]:
    checked = rechecks(study)
    if not checked:
        return ["Not re-checked on unseen seeds (`--check-seeds 0`).", ""]
    seeds = ", ".join(map(str, checked[0]["seeds"]))
    lines = [f"Re-checked on {len(checked[0]['seeds'])} seeds the search never saw ({seeds}), the fastest candidates "
             "first, until one held in all of them:", "",
             "| trial | t_dock, worst search seed [s] | unseen seeds within limits | t_dock, worst unseen seed [s] | failed most |",
             "|---|---|---|---|---|"]
    t_dock = {t.number: t.values[0] for t in finished_trials(study)}
    for r in checked:
        lines.append(f"| {r['trial']} | {t_dock.get(r['trial'], float('nan')):.2f} | {r['within']} of {len(r['seeds'])} | "
                     f"{r['t_dock_worst_s']:.2f} | {r['failed_limit'] or '-'} |")
    if none_held(checked):
        lines += ["", f"**None of the {len(checked)} held on the unseen seeds**: `best.yaml` is the search's fastest, "
                  "lucky in its seeds. More seeds per trial (`--seeds`) or more candidates (`--check-candidates`) "
                  "may find one that holds."]
    return lines + [""]


def _pareto_lines(study) -> list[str]:
    front = pareto_trials(study)
    if not front:
        return []
    lines = ["## Pareto front (within limits)", "", "| trial | t_dock, worst seed [s] | wire rate [bit/s] | settings |", "|---|---|---|---|"]
    for t in front:
        lines.append(f"| {t.number} | {t.values[0]:.2f} | {t.values[1]:.0f} | {'<br>'.join(as_set(t.params))} |")
    return lines + ["", "The same as `--set` lists: `pareto.yaml`.", ""]
