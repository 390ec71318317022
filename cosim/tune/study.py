"""The tuning driver: one Optuna study in ``DIR/study.db``, asked and told by one process, runs on the campaign executors.

:func:`run_tune` asks the study for trials (TPE or NSGA-II, seeded, two
objectives: the worst seed's t_dock and the wire rate; constraints: every
seed within limits), runs each trial's K seeds as campaign runs
(:func:`cosim.tune.evaluate.execute_trial_run` on a
:class:`~cosim.campaign.executors.LocalExecutor` or
:class:`~cosim.campaign.executors.DaskExecutor`), commits each run into
``DIR/runs/<run id>/`` (:func:`cosim.campaign.store.commit_run`) and tells
the study the trial's verdict. The seeds run in stages of ``stage_seeds``: a
trial out of limits in one stage runs no more (racing, as irace races
configurations: the later seeds cannot make it count), so more seeds per
trial cost most for the trials that may be the answer. With ``check_seeds`` M, the fastest trials
within limits are then run on M seeds the search never saw, fastest first,
until one holds in all of them (:func:`recheck_candidates`).

Resume. A trial is asked (state RUNNING, its parameters stored) before any of
its runs start, and told only after all of them are committed. After a
``kill -9`` the study holds the trials that were running as RUNNING;
``resume=True`` adopts them, in trial-number order, under their own numbers:
the seeds already committed in ``runs/`` are read back, the others run, and
the trial is told. No trial is lost, none is run twice, and the runs that
finished before the kill are not run again. A trial killed between its ask
and the end of its suggestions (it has no ``suggested`` attribute) never ran:
it is marked FAIL and not counted in the budget.
"""

from __future__ import annotations

import json
import logging
import time
import warnings
from collections.abc import Callable
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

from cosim.campaign.executors import LocalExecutor, WorkerLost
from cosim.campaign.store import commit_run, is_finished, run_dir
from cosim.campaign.worker import failure_payload
from cosim.config.base import apply_overrides, read_yaml
from cosim.config.scenario import config_hash, resolve_scenario_path, validate_scenario
from cosim.errors import ConfigError, CosimError
from cosim.loop.budget import DEFAULT_SAFETY_NET_BUDGET, check_budget_share
from cosim.plant.shipped import build_fmus
from cosim.results.files import FolderLock, ensure_writable_folder, write_json_atomic
from cosim.tune.evaluate import (TrialOutcome, check_budget, execute_trial_run, run_task, run_within_limits, seed_configs,
                                 trial_outcome)
from cosim.tune.outputs import held, ranked_feasible
from cosim.tune.space import SearchSpace, load_space, trial_scenario

STUDY_DB = "study.db"
STUDY_NAME = "cosim-tune"
MANIFEST = "tune.json"
#: A run whose worker died is tried this many times before it is recorded as failed.
MAX_ATTEMPTS = 3


@dataclass
class TuneSettings:
    """What ``cosim tune`` was asked (the command line)."""

    scenario: str
    out_dir: Path
    trials: int = 20
    seeds: int = 3
    space: Path | None = None
    overrides: list[str] = field(default_factory=list)
    resume: bool = False
    run_timeout_s: float | None = None
    sampler: str = "tpe"
    sampler_seed: int = 0
    check_seeds: int = 0
    check_candidates: int = 5
    stage_seeds: int = 3
    baseline: bool = True
    #: Share of a run's control steps in which a vehicle may hand a solve to the safety net (0: no budget).
    safety_net_budget: float = DEFAULT_SAFETY_NET_BUDGET


@dataclass
class TrialRecord:
    """A told trial, as the progress callback sees it."""

    number: int
    values: dict[str, Any]
    outcome: TrialOutcome | None
    error: str | None = None


@dataclass
class TuneResult:
    """What :func:`run_tune` did."""

    out_dir: Path
    study: Any
    base: dict
    space: SearchSpace
    settings: TuneSettings
    told: int = 0
    adopted: int = 0
    reused_runs: int = 0
    wall_s: float = 0.0


Progress = Callable[[TrialRecord, int, int], None]  # (trial just told, trials done, budget)


def _optuna():
    try:
        import optuna
    except ImportError:
        raise ConfigError("cosim tune needs the optional extra: pip install 'dock-cosim[tune]'") from None
    optuna.logging.set_verbosity(logging.WARNING)
    return optuna


def load_base(settings: TuneSettings) -> dict:
    """The scenario mapping the trials start from: the file with ``--set`` applied, validated."""
    path = resolve_scenario_path(settings.scenario)
    data = apply_overrides(read_yaml(path), settings.overrides)
    return validate_scenario(data, str(path)).model_dump(mode="json")


#: The names of the two objectives, both minimised.
OBJECTIVES = ("t_dock_worst_seed_s", "wire_bits_per_s")
#: The names of a trial's constraints (Optuna's ``Trial.set_constraint``; each met when <= 0).
CONSTRAINTS = ("bearing_excess_deg", "distance_excess_m", "seeds_not_docked")


def open_study(out_dir: Path, settings: TuneSettings, resume: bool):
    """The study in ``out_dir/study.db``: new, or (``resume``) the one there, with a freshly seeded sampler."""
    optuna = _optuna()
    storage = optuna.storages.RDBStorage(f"sqlite:///{Path(out_dir).resolve() / STUDY_DB}")
    existing = [s.study_name for s in optuna.get_all_study_summaries(storage)]
    if STUDY_NAME in existing and not resume:
        raise ConfigError(f"{out_dir}: already holds a study ({STUDY_DB}); pass --resume to continue it, or choose another --out")
    done = len(optuna.load_study(study_name=STUDY_NAME, storage=storage).trials) if STUDY_NAME in existing else 0
    seed = settings.sampler_seed + done  # (deterministic from the study's state: a resumed search draws on)
    if settings.sampler == "nsga2":
        sampler = optuna.samplers.NSGAIISampler(seed=seed, population_size=8)
    elif settings.sampler == "tpe":
        sampler = optuna.samplers.TPESampler(seed=seed, n_startup_trials=8, multivariate=True)
    else:
        raise ConfigError(f"--sampler: expected tpe or nsga2, got {settings.sampler!r}")
    study = optuna.create_study(study_name=STUDY_NAME, storage=storage, directions=["minimize", "minimize"],
                                sampler=sampler, load_if_exists=resume)
    if study.metric_names is None:
        with warnings.catch_warnings():  # (experimental in Optuna: it says so on every call)
            warnings.simplefilter("ignore")
            study.set_metric_names(list(OBJECTIVES))  # (the dashboard's axis labels)
    return study


def _manifest(settings: TuneSettings, base: dict, space: SearchSpace) -> dict:
    return {"scenario": settings.scenario, "overrides": list(settings.overrides), "seeds": settings.seeds,
            "safety_net_budget": float(settings.safety_net_budget),
            "base_hash": config_hash(base), "space": [asdict(p) for p in space.params], "space_source": space.source,
            "base": base}


def _check_manifest(out_dir: Path, manifest: dict, resume: bool) -> None:
    path = out_dir / MANIFEST
    if not path.is_file():
        if resume and (out_dir / STUDY_DB).is_file():
            raise ConfigError(f"{out_dir}: has a {STUDY_DB} but no {MANIFEST}; choose another --out")
        return
    if not resume:
        raise ConfigError(f"{out_dir}: already holds a tuning ({MANIFEST}); pass --resume to continue it, or choose another --out")
    old = json.loads(path.read_text())
    old.setdefault("safety_net_budget", 0.0)  # (a tuning from before the budget ran without one)
    for key, what in (("base_hash", "scenario (after --set)"), ("seeds", "--seeds"), ("space", "search space"),
                      ("safety_net_budget", "--safety-net-budget")):
        if json.dumps(old.get(key), sort_keys=True, default=str) != json.dumps(manifest[key], sort_keys=True, default=str):
            raise ConfigError(f"{out_dir}: the tuning there has another {what}; resume it with the same options, "
                              "or choose another --out")


def check_settings(settings: TuneSettings) -> tuple[dict, SearchSpace]:
    """The base scenario and the space of ``settings``, every input checked (one-line :class:`ConfigError`)."""
    check_budget(settings.trials, settings.seeds, settings.run_timeout_s)
    check_budget_share(settings.safety_net_budget)
    if settings.check_seeds < 0:
        raise ConfigError(f"--check-seeds: a count of seeds >= 0, got {settings.check_seeds}")
    if settings.stage_seeds < 1:
        raise ConfigError(f"--stage-seeds: at least 1 seed a stage, got {settings.stage_seeds}")
    if settings.check_candidates < 1:
        raise ConfigError(f"--check-candidates: at least 1 trial to re-check, got {settings.check_candidates}")
    if settings.sampler not in ("tpe", "nsga2"):
        raise ConfigError(f"--sampler: expected tpe or nsga2, got {settings.sampler!r}")
    base = load_base(settings)
    return base, load_space(settings.space, base)


def run_tune(settings: TuneSettings, executor=None, progress: Progress | None = None) -> TuneResult:
    """Run (or resume) the tuning of ``settings`` into ``settings.out_dir``; the result (the study in it).

    Every check of the input (scenario, ``--set``, space, budget, folder) runs before any run.
    """
    base, space = check_settings(settings)
    out_dir = Path(settings.out_dir)
    ensure_writable_folder(out_dir)
    manifest = _manifest(settings, base, space)
    start = time.perf_counter()
    with FolderLock(out_dir, "tuning"):
        _check_manifest(out_dir, manifest, settings.resume)
        study = open_study(out_dir, settings, settings.resume)
        if settings.baseline and not study.get_trials(deepcopy=False):
            enqueue_baseline(study, space, base)
        write_json_atomic(out_dir / MANIFEST, manifest)
        result = TuneResult(out_dir, study, base, space, settings)
        driver = _Driver(result, progress)
        own = executor is None
        try:
            if driver.remaining() > 0 or driver.orphans():
                _prebuild_fmus()
                executor = executor or LocalExecutor(None)
                driver.run(executor)
            if settings.check_seeds > 0 and ranked_feasible(study):
                _prebuild_fmus()
                executor = executor or LocalExecutor(None)
                recheck_candidates(result, executor)
        finally:
            if own and executor is not None:
                executor.close()
    result.wall_s = time.perf_counter() - start
    return result


def enqueue_baseline(study, space: SearchSpace, base: dict) -> None:
    """The scenario's own settings as the study's first trial (user attribute ``baseline``).

    Optuna's ``enqueue_trial``: the settings the user came with are measured
    on the same seeds as the search's, so the report can say what the search
    gained over them, and the sampler learns from them. A setting the space
    cannot hold is drawn by the sampler and named in ``baseline_sampled``.
    """
    values, outside = space.baseline(base)
    study.enqueue_trial(values, user_attrs={"baseline": True, "baseline_sampled": outside})


def recheck_candidates(result: TuneResult, executor) -> list[dict]:
    """Re-run the fastest trials within limits, fastest first, on seeds the search never saw, until one holds.

    A search that saw K seeds can pick a trial that was lucky in them (a
    random-access MAC whose back-offs went well); the unseen seeds are a
    validation set, as in any model selection. Candidates are the trials within
    limits in every search seed, by worst-seed t_dock (then wire rate), at most
    ``check_candidates`` of them; the first whose M unseen seeds are all within
    limits is the one :func:`cosim.tune.outputs.best_trial` returns. The records,
    in the order checked, are the study's ``rechecks`` attribute, stored after
    each candidate (a killed re-check resumes from the runs committed in ``runs/``).
    """
    settings, study = result.settings, result.study
    records: list[dict] = []
    for trial in ranked_feasible(study)[: settings.check_candidates]:
        records.append(recheck_trial(result, executor, trial))
        study.set_user_attr("rechecks", records)
        if held(records[-1]):
            break
    return records


def recheck_trial(result: TuneResult, executor, trial) -> dict:
    """Run ``trial`` on ``check_seeds`` seeds the search never saw; its record.

    The seeds follow the search's: the scenario's seed + K, ..., + K + M - 1.
    The record: the trial, the seeds, their run ids, how many are within
    limits, the worst t_dock and the limit that failed most.
    """
    settings = result.settings
    k, m = settings.seeds, settings.check_seeds
    configs = seed_configs(trial_scenario(result.base, dict(trial.params)), k + m)[k:]
    tasks = [run_task(cfg, trial.number, k + j, dict(trial.params), settings.run_timeout_s, settings.safety_net_budget)
             for j, cfg in enumerate(configs)]
    runs: dict[int, dict] = {}
    futures = {}
    for j, task in enumerate(tasks):
        if is_finished(result.out_dir, task["run_id"]):
            runs[j] = json.loads((run_dir(result.out_dir, task["run_id"]) / "metrics.json").read_text())
        else:
            futures[executor.submit(execute_trial_run, task)] = j
    while futures:
        for fut in executor.wait(list(futures), timeout=0.5):
            j = futures.pop(fut)
            try:
                payload = executor.result(fut)
            except Exception as exc:  # noqa: BLE001 - recorded as a failed run (also a lost worker)
                payload = failure_payload(tasks[j], exc, "")
            runs[j] = commit_run(result.out_dir, tasks[j]["run_id"], payload["files"])
    outcome = trial_outcome([runs[j] for j in range(m)], float(result.base["duration_s"]),
                            float(result.base["limits"]["max_bearing_violation_deg"]))
    return {"trial": trial.number, "seeds": [result.base["seed"] + k + j for j in range(m)],
            "run_ids": [t["run_id"] for t in tasks], "within": outcome.seeds_within,
            "t_dock_worst_s": outcome.t_dock_s, "failed_limit": outcome.failed_limit}


@dataclass
class _Pending:
    """A trial being run: its seeds' tasks, the runs committed, and the seeds submitted so far (``submitted``)."""

    number: int
    values: dict[str, Any]
    tasks: list[dict]
    runs: dict[int, dict] = field(default_factory=dict)
    submitted: int = 0

    def stage_done(self) -> bool:
        return all(k in self.runs for k in range(self.submitted))

    def finished(self) -> bool:
        """Its verdict is in: every seed ran, or a stage broke a limit (racing: the later seeds cannot save it)."""
        return self.stage_done() and (self.submitted == len(self.tasks)
                                      or not all(run_within_limits(self.runs[k]) for k in range(self.submitted)))


class _Driver:
    """Asks, runs and tells the trials of one invocation."""

    def __init__(self, result: TuneResult, progress: Progress | None) -> None:
        self.result = result
        self.study = result.study
        self.settings = result.settings
        self.progress = progress
        self.pending: dict[int, _Pending] = {}
        self.handles: dict[int, Any] = {}  # trial number -> its optuna Trial
        self.inflight: dict[Any, tuple[int, int]] = {}
        self.attempts: dict[str, int] = {}
        self.duration_s = float(result.base["duration_s"])
        self.bearing_limit = float(result.base["limits"]["max_bearing_violation_deg"])

    # -- the budget ------------------------------------------------------------------
    def counted(self) -> int:
        """Trials the budget has spent: every finished trial that was evaluated."""
        states = self._states()
        return sum(1 for t in self.study.get_trials(deepcopy=False)
                   if t.state in (states.COMPLETE, states.FAIL) and t.user_attrs.get("suggested"))

    def remaining(self) -> int:
        return self.settings.trials - self.counted() - len(self.pending) - len(self.orphans())

    def orphans(self) -> list:
        states = self._states()
        return [t for t in self.study.get_trials(deepcopy=False)
                if t.state == states.RUNNING and t.number not in self.pending]

    @staticmethod
    def _states():
        return _optuna().trial.TrialState

    # -- the loop ---------------------------------------------------------------------
    def run(self, executor) -> None:
        concurrency = max(1, -(-executor.workers // min(self.settings.seeds, self.settings.stage_seeds))) + 1
        try:
            for frozen in sorted(self.orphans(), key=lambda t: t.number):
                self._adopt(frozen, executor)
            while self.pending or self.remaining() > 0:
                while self.remaining() > 0 and len(self.pending) < concurrency:
                    self._ask(executor)
                done = executor.wait(list(self.inflight), timeout=0.5) if self.inflight else set()
                self._collect(done, executor)
                for number, pending in list(self.pending.items()):
                    if pending.finished():
                        self._tell(self.pending.pop(number))
                    elif pending.stage_done():
                        self._submit_stage(pending, executor)
        except BaseException:
            executor.close(cancel=True)
            raise

    def _adopt(self, frozen, executor) -> None:
        """A trial left RUNNING by a killed driver: run its missing seeds under its own number, or drop it."""
        states = self._states()
        if not frozen.user_attrs.get("suggested"):
            self.study.tell(frozen.number, state=states.FAIL)  # killed between ask and suggestions: it never ran
            return
        self.result.adopted += 1
        self.handles[frozen.number] = _optuna().trial.Trial(self.study, frozen._trial_id)
        self._start(frozen.number, dict(frozen.params), executor)

    def _ask(self, executor) -> None:
        trial = self.study.ask()
        values = self.result.space.suggest(trial, self.result.base)
        trial.set_user_attr("suggested", True)
        self.handles[trial.number] = trial
        self._start(trial.number, values, executor)

    def _start(self, number: int, values: dict, executor) -> None:
        try:
            configs = seed_configs(trial_scenario(self.result.base, values), self.settings.seeds)
        except (CosimError, ValueError) as exc:  # the settings do not make a valid scenario
            self._tell_invalid(number, values, str(exc).splitlines()[0])
            return
        tasks = [run_task(cfg, number, k, values, self.settings.run_timeout_s, self.settings.safety_net_budget)
                 for k, cfg in enumerate(configs)]
        self.handles[number].set_user_attr("run_ids", [t["run_id"] for t in tasks])
        pending = _Pending(number, values, tasks)
        self.pending[number] = pending
        self._submit_stage(pending, executor)

    def _submit_stage(self, pending: _Pending, executor) -> None:
        """Submit the trial's next ``stage_seeds`` seeds (a seed committed before, e.g. before a kill, is read back)."""
        end = min(len(pending.tasks), pending.submitted + self.settings.stage_seeds)
        for k in range(pending.submitted, end):
            task = pending.tasks[k]
            if is_finished(self.result.out_dir, task["run_id"]):  # committed before a kill, or the same run in another trial
                pending.runs[k] = json.loads((run_dir(self.result.out_dir, task["run_id"]) / "metrics.json").read_text())
                self.result.reused_runs += 1
            else:
                self.inflight[executor.submit(execute_trial_run, task)] = (pending.number, k)
        pending.submitted = end

    def _collect(self, done, executor) -> None:
        lost = []
        for fut in done:
            number, k = self.inflight.pop(fut)
            task = self.pending[number].tasks[k]
            try:
                payload = executor.result(fut)
            except WorkerLost as exc:
                self.attempts[task["run_id"]] = self.attempts.get(task["run_id"], 0) + 1
                if self.attempts[task["run_id"]] < MAX_ATTEMPTS:
                    lost.append((number, k))
                    continue
                payload = failure_payload(task, exc, "the worker running it died")
            except Exception as exc:  # noqa: BLE001 - recorded as a failed run
                payload = failure_payload(task, exc, "")
            self.pending[number].runs[k] = commit_run(self.result.out_dir, task["run_id"], payload["files"])
        if lost and executor.broken:
            lost.extend(self.inflight.values())
            self.inflight.clear()
            executor.restart()
        for number, k in lost:
            self.inflight[executor.submit(execute_trial_run, self.pending[number].tasks[k])] = (number, k)

    def _tell(self, pending: _Pending) -> None:
        runs = [pending.runs[k] for k in range(pending.submitted)]
        outcome = trial_outcome(runs, self.duration_s, self.bearing_limit)
        trial = self.handles.pop(pending.number)
        trial.set_user_attr("seeds_run", pending.submitted)
        for name, value in zip(CONSTRAINTS, outcome.constraints):
            trial.set_constraint(name, value)
        for key, value in (("constraints", outcome.constraints), ("within_limits", outcome.within_limits),
                           ("failed_limit", outcome.failed_limit), ("seeds_within", outcome.seeds_within),
                           ("worst_seed", outcome.worst)):
            trial.set_user_attr(key, value)
        self.study.tell(trial, outcome.values)
        self.result.told += 1
        self._report(TrialRecord(pending.number, pending.values, outcome))

    def _tell_invalid(self, number: int, values: dict, error: str) -> None:
        trial = self.handles.pop(number)
        trial.set_user_attr("error", error)
        self.study.tell(trial, state=self._states().FAIL)
        self.result.told += 1
        self._report(TrialRecord(number, values, None, error))

    def _report(self, record: TrialRecord) -> None:
        if self.progress is not None:
            self.progress(record, self.counted(), self.settings.trials)


def _prebuild_fmus() -> None:
    """Build the FMUs once in the parent, so parallel workers never race to build them."""
    try:
        build_fmus()
    except CosimError as exc:
        raise ConfigError(f"the plant FMUs could not be built: {exc}") from None
