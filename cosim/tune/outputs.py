"""What ``cosim tune`` writes into its folder besides ``study.db`` and ``runs/``.

- ``trials.parquet``: a row per trial and seed: the trial's number, state and
  verdict, its parameters (``param.<path>``), every scalar metric of the run
  and the run id (an invalid trial has one row with its error); the
  candidates re-checked on unseen seeds add rows with ``recheck`` true;
- ``best.yaml``: the complete scenario of the fastest trial within limits
  (with a re-check: the fastest that also held on the unseen seeds), as
  its seed-0 run ran it (``cosim run best.yaml`` reproduces that run's
  metrics), under a comment header of its figures; not written when no trial
  is within limits;
- ``pareto.yaml``: every non-dominated trial within limits (t_dock against
  wire rate), as its ``--set`` list;
- ``report.md`` and ``figures/``: the Pareto front, the history, Optuna's
  parameter importances and which limit stopped the failing trials.
"""

from __future__ import annotations

import json
import math
import shlex
import warnings
from collections import Counter
from pathlib import Path
from typing import Any

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import yaml  # noqa: E402

from cosim.campaign.protocols import pareto_front  # noqa: E402
from cosim.campaign.store import flatten_scalars, rows_to_table, run_dir  # noqa: E402
from cosim.results.files import write_text_atomic  # noqa: E402
from cosim.results.tables import write_parquet_atomic  # noqa: E402
from cosim.tune.evaluate import run_failure  # noqa: E402
from cosim.tune.space import trial_overrides  # noqa: E402

FIGURES = "figures"


def as_set(values: dict[str, Any]) -> list[str]:
    """A trial's parameters as ``--set`` items (values in JSON, which YAML reads)."""
    return [f"{path}={json.dumps(value)}" for path, value in values.items()]


def set_options(base: dict, params: dict[str, Any]) -> str:
    """A trial's ``--set`` options for ``cosim run`` on ``base``'s scenario, quoted for a shell."""
    return " ".join(f"--set {shlex.quote(item)}" for item in as_set(trial_overrides(base, params)))


def finished_trials(study) -> list:
    """The trials told with values (state COMPLETE), by number."""
    import optuna

    return [t for t in study.get_trials(deepcopy=False) if t.state == optuna.trial.TrialState.COMPLETE]


def baseline_summary(study, seeds: int) -> str | None:
    """One sentence on the scenario's own settings (the baseline trial), or None if the study has none finished."""
    trial = next((t for t in finished_trials(study) if t.user_attrs.get("baseline")), None)
    if trial is None:
        return None
    sampled = trial.user_attrs.get("baseline_sampled") or []
    drawn = f" ({', '.join(sampled)} outside the space: drawn by the sampler)" if sampled else ""
    verdict = "within limits in every seed" if trial.user_attrs.get("within_limits") else \
        f"{trial.user_attrs.get('seeds_within', 0)} of {trial.user_attrs.get('seeds_run', seeds)} seeds run within limits " \
        f"(failed: {trial.user_attrs.get('failed_limit')})"
    return (f"the scenario's own settings{drawn}: trial {trial.number}, worst-seed t_dock {trial.values[0]:.2f} s, "
            f"wire {trial.values[1]:.0f} bit/s, {verdict}")


def feasible(trials: list) -> list:
    return [t for t in trials if t.user_attrs.get("within_limits")]


def ranked_feasible(study) -> list:
    """The trials within limits in every seed of the search, fastest (worst-seed t_dock) first, then by wire rate."""
    return sorted(feasible(finished_trials(study)), key=lambda t: (t.values[0], t.values[1], t.number))


def rechecks(study) -> list[dict]:
    """The re-checks on unseen seeds, in the order run (:func:`cosim.tune.study.recheck_candidates`)."""
    return list(study.user_attrs.get("rechecks") or [])


def held(record: dict) -> bool:
    """A re-check in which every unseen seed was within limits."""
    return record["within"] == len(record["seeds"])


def none_held(checked: list[dict]) -> bool:
    """Candidates were re-checked and not one of them held on the unseen seeds."""
    return bool(checked) and not any(held(r) for r in checked)


def best_trial(study):
    """The trial ``best.yaml`` is: the fastest within limits that also held on the unseen seeds, or None.

    Without a re-check (``--check-seeds 0``), or when no re-checked candidate
    held, the fastest trial within limits in every seed of the search (ties: the
    lower wire rate); None when no trial is within limits.
    """
    ranked = ranked_feasible(study)
    passed = {r["trial"] for r in rechecks(study) if held(r)}
    validated = [t for t in ranked if t.number in passed]
    return validated[0] if validated else (ranked[0] if ranked else None)


def pareto_trials(study) -> list:
    """The trials within limits that no other such trial beats in both t_dock and wire rate, by wire rate."""
    ok = feasible(finished_trials(study))
    front = set(pareto_front([(t.values[1], t.values[0]) for t in ok]))
    return sorted([t for t in ok if (t.values[1], t.values[0]) in front], key=lambda t: (t.values[1], t.number))


def closest_trial(study):
    """The failing trial nearest to the limits: most seeds within, then most seeds docked, then the smallest excess.

    (A trial that docked but broke a cone by a little is closer than one that never moved.)
    """
    trials = finished_trials(study)
    if not trials:
        return None

    def distance(t):
        bearing, dist, undocked = (list(t.user_attrs.get("constraints", [])) + [math.inf] * 3)[:3]
        return (-t.user_attrs.get("seeds_within", 0), undocked, max(0.0, bearing) + max(0.0, dist), t.values[0], t.number)

    return min(trials, key=distance)


def run_metrics(out_dir: Path, run_id: str) -> dict | None:
    path = run_dir(out_dir, run_id) / "metrics.json"
    return json.loads(path.read_text()) if path.is_file() else None


def write_trials_table(out_dir: Path, study) -> Path:
    """``trials.parquet``: a row per trial and seed (see the module docstring)."""
    rows = []
    for t in study.get_trials(deepcopy=False):
        head = {"trial": t.number, "trial_state": t.state.name, "trial_within_limits": t.user_attrs.get("within_limits"),
                "trial_failed_limit": t.user_attrs.get("failed_limit"),
                "trial_t_dock_s": t.values[0] if t.values else None,
                "trial_wire_bits_per_s": t.values[1] if t.values else None, "trial_error": t.user_attrs.get("error")}
        head.update({f"param.{path}": value for path, value in t.params.items()})
        run_ids = (t.user_attrs.get("run_ids") or [None])[: t.user_attrs.get("seeds_run")]  # (racing: the seeds run)
        rows += [_run_row(out_dir, head, k, run_id, False) for k, run_id in enumerate(run_ids)]
        for record in (r for r in rechecks(study) if r["trial"] == t.number):
            first = len(run_ids)
            rows += [_run_row(out_dir, head, first + j, run_id, True) for j, run_id in enumerate(record["run_ids"])]
    path = Path(out_dir) / "trials.parquet"
    write_parquet_atomic(path, rows_to_table(rows))
    return path


def _run_row(out_dir: Path, head: dict, seed_index: int, run_id: str | None, recheck: bool) -> dict:
    """A row of trials.parquet: the trial's columns, then the run's metrics (``recheck``: a seed the search never saw)."""
    row = dict(head, seed_index=seed_index if run_id else None, run_id=run_id, recheck=recheck)
    metrics = run_metrics(out_dir, run_id) if run_id else None
    if metrics:
        row["seed"] = (metrics.get("config") or {}).get("seed")
        row["run_failure"] = run_failure(metrics)
        scalars = flatten_scalars({k: v for k, v in metrics.items() if k not in ("config", "campaign", "traceback")})
        row.update({k: v for k, v in scalars.items() if k not in row})
    return row


def write_best(out_dir: Path, study, base: dict) -> Path | None:
    """``best.yaml`` (or None, and any previous one removed, when no trial is within limits)."""
    path = Path(out_dir) / "best.yaml"
    best = best_trial(study)
    if best is None:
        path.unlink(missing_ok=True)
        return None
    run_id = best.user_attrs["run_ids"][0]
    metrics = run_metrics(out_dir, run_id)
    header = [
        f"# cosim tune: the fastest trial within limits in every seed{_held_clause(study, best)}: trial {best.number} of {out_dir}",
        *_recheck_warning(study),
        f"# worst-seed t_dock {best.values[0]:.3f} s; wire rate {best.values[1]:.0f} bit/s per vehicle (busiest, any seed)",
        f"# this file is its seed-0 run ({run_id}): t_dock {metrics.get('t_dock_s')} s, max bearing violation "
        f"{metrics.get('max_bearing_violation_deg', 0.0):.3f} deg (limit {base['limits']['max_bearing_violation_deg']})",
        "# its settings: " + set_options(base, best.params),
        "# `cosim run best.yaml` reproduces the seed-0 run's metrics.",
    ]
    text = "\n".join(header) + "\n" + yaml.safe_dump(metrics["config"], sort_keys=False, default_flow_style=None, width=120)
    write_text_atomic(path, text)
    return path


def _held_clause(study, best) -> str:
    record = next((r for r in rechecks(study) if r["trial"] == best.number and held(r)), None)
    return "" if record is None else f" that also held on {len(record['seeds'])} unseen seeds ({', '.join(map(str, record['seeds']))})"


def _recheck_warning(study) -> list[str]:
    checked = rechecks(study)
    if not none_held(checked):
        return []
    return [f"# WARNING: none of the {len(checked)} fastest trials re-checked on unseen seeds (trials "
            f"{', '.join(str(r['trial']) for r in checked)}) held in all of them, this one included; see report.md"]


def write_pareto(out_dir: Path, study, base: dict) -> Path:
    """``pareto.yaml``: the non-dominated trials within limits, each as the ``--set`` list that runs it."""
    entries = [{"trial": t.number, "t_dock_s": round(t.values[0], 4), "wire_bits_per_s": round(t.values[1], 1),
                "set": as_set(trial_overrides(base, t.params))} for t in pareto_trials(study)]
    path = Path(out_dir) / "pareto.yaml"
    head = ("# cosim tune: the trials within limits in every seed that no other beats in both t_dock and wire rate;\n"
            "# each runs as `cosim run SCENARIO --set ...` with the tuning's own --set (the modem) first\n")
    write_text_atomic(path, head + yaml.safe_dump({"pareto": entries}, sort_keys=False, width=200))
    return path


# -- figures ---------------------------------------------------------------------------------------


def draw_pareto_figure(path: Path, study) -> None:
    trials = finished_trials(study)
    ok, bad = feasible(trials), [t for t in trials if not t.user_attrs.get("within_limits")]
    fig, ax = plt.subplots(figsize=(7.5, 4.8), dpi=110)
    ax.scatter([t.values[1] for t in bad], [t.values[0] for t in bad], facecolors="none", edgecolors="grey",
               label="a seed not within limits")
    ax.scatter([t.values[1] for t in ok], [t.values[0] for t in ok], color="tab:blue", label="within limits, every seed")
    front = pareto_trials(study)
    if front:
        ax.step([t.values[1] for t in front], [t.values[0] for t in front], where="post", color="tab:blue", lw=1.2)
        for t in front:
            ax.annotate(str(t.number), (t.values[1], t.values[0]), fontsize=7, xytext=(3, 3), textcoords="offset points")
    ax.set_xlabel("wire rate, busiest vehicle [bit/s]")
    ax.set_ylabel("t_dock, worst seed [s] (undocked: duration + final distance)")
    ax.set_title("trials: t_dock against wire rate; the line is the Pareto front", fontsize=10)
    ax.grid(True, alpha=0.3)
    ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path)
    plt.close(fig)


def draw_history(path: Path, study) -> None:
    trials = finished_trials(study)
    fig, ax = plt.subplots(figsize=(7.5, 4.2), dpi=110)
    colours = ["tab:blue" if t.user_attrs.get("within_limits") else "lightgrey" for t in trials]
    ax.scatter([t.number for t in trials], [t.values[0] for t in trials], c=colours, edgecolors="grey", lw=0.4)
    best, xs, ys = math.inf, [], []
    for t in trials:
        if t.user_attrs.get("within_limits") and t.values[0] < best:
            best = t.values[0]
        if math.isfinite(best):
            xs.append(t.number)
            ys.append(best)
    if xs:
        ax.step(xs, ys, where="post", color="tab:blue", label="best within limits so far")
        ax.legend(fontsize=8)
    ax.set_xlabel("trial")
    ax.set_ylabel("t_dock, worst seed [s]")
    ax.set_title("optimisation history (blue: within limits in every seed)", fontsize=10)
    ax.grid(True, alpha=0.3)
    fig.tight_layout()
    fig.savefig(path)
    plt.close(fig)


def importances(study) -> dict[str, float]:
    """Optuna's parameter importances for the worst-seed t_dock ({} when there are too few trials to tell)."""
    import optuna

    if len(finished_trials(study)) < 3:
        return {}
    try:
        with warnings.catch_warnings():  # (few trials per regime: Optuna warns for every parameter)
            warnings.simplefilter("ignore")
            return dict(optuna.importance.get_param_importances(study, target=lambda t: t.values[0]))
    except (RuntimeError, ValueError, ZeroDivisionError):
        return {}


def draw_importances(path: Path, found: dict[str, float]) -> None:
    names = list(found)[::-1]
    fig, ax = plt.subplots(figsize=(7.5, 0.8 + 0.35 * max(1, len(names))), dpi=110)
    ax.barh(names, [found[n] for n in names], color="tab:green")
    ax.set_xlabel("importance for t_dock (Optuna, fANOVA)")
    ax.set_title("parameter importances", fontsize=10)
    fig.tight_layout()
    fig.savefig(path)
    plt.close(fig)


def failure_counts(study) -> Counter:
    """How many finished trials each reason kept out of the limits (``bearing``, ``distance``, ``not docked``, ``timeout``, ...)."""
    return Counter(t.user_attrs.get("failed_limit") or "?" for t in finished_trials(study)
                   if not t.user_attrs.get("within_limits"))


def draw_failures(path: Path, counts: Counter) -> None:
    names = [n for n, _ in counts.most_common()]
    fig, ax = plt.subplots(figsize=(6, 3.2), dpi=110)
    ax.bar(names, [counts[n] for n in names], color="tab:red")
    ax.set_ylabel("failing trials")
    ax.set_title("which limit stopped the failing trials (the most frequent over their seeds)", fontsize=9)
    fig.tight_layout()
    fig.savefig(path)
    plt.close(fig)
