"""A campaign file: a base scenario swept over any config path, resolved and validated case by case.

A campaign YAML names a ``base`` scenario, fixed ``set`` overrides and ``sweep``
axes over dotted config paths (the same paths as ``cosim run --set``)::

    name: smoke
    base: docking                 # a shipped scenario or a YAML path (relative to this file)
    set:                          # applied to every case
      duration_s: 0.5
      controller.N: 5
    sweep:
      mode: grid                  # grid: cartesian product; list: axes zipped (same length)
      axes:
        controller.L: [1, 2]
        seed: [0, 1]
        plant.vehicle.current_ne: # values may be lists or mappings; labels name them
          values: [[0, 0], [0.05, 0]]
          labels: [still, current]
        protocol:                 # a bundle axis (not a config path): each value sets several paths
          set:
            - {negotiation.protocol: paper, network.encoding: paper}
            - {negotiation.protocol: delay_tolerant, network.encoding: "quantised:6"}
          labels: [paper, delay-tolerant]
    cases:                        # optional explicit cases, appended after the axes'
      - {controller.L: 3, seed: 7}

:func:`load_campaign` resolves and validates every case before anything runs
(an error names the axis and value, the case and the field). Each case's run id
is the resolved :class:`~cosim.config.scenario.ScenarioConfig`'s ``run_id()``.
"""

from __future__ import annotations

import copy
import dataclasses
import itertools
import json
import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Literal

from pydantic import Field, ValidationError, field_validator, model_validator

from cosim.config.base import (
    CAMPAIGN_PACKAGE,
    StrictModel,
    apply_override,
    parse_override,
    read_yaml,
    resolve_named_file,
    shipped_names,
    validate,
)
from cosim.config.scenario import ScenarioConfig, resolve_scenario_path
from cosim.errors import ConfigError
from links.errors import short_repr


class AxisSpec(StrictModel):
    """One sweep axis: values (any YAML) of its config path, or bundles of several paths, with optional labels.

    An axis with ``set`` is a *bundle axis*: its name is a column of the runs
    table, not a config path, and each of its values is a mapping of dotted
    paths to values that one case sets together (a protocol is a negotiation,
    a MAC and an encoding at once).
    """

    values: list[Any] | None = Field(None, min_length=1)
    set: list[dict[str, Any]] | None = Field(None, min_length=1)
    labels: list[str] | None = None

    @model_validator(mode="after")
    def _labels_match(self) -> "AxisSpec":
        if (self.values is None) == (self.set is None):
            raise ValueError("an axis has either values (of its config path) or set (bundles of paths), not both")
        if self.labels is not None and len(self.labels) != len(self.choices):
            raise ValueError(f"labels: {len(self.labels)} labels for {len(self.choices)} values")
        return self

    @property
    def choices(self) -> list[Any]:
        """The axis's values, or its bundles."""
        return self.values if self.values is not None else self.set

    def overrides(self, path: str, k: int) -> dict[str, Any]:
        """The dotted paths and values value ``k`` of the axis sets."""
        return dict(self.set[k]) if self.set is not None else {path: self.values[k]}

    def label(self, k: int) -> Any:
        if self.labels is not None:
            return self.labels[k]
        return value_label(self.choices[k])


class SweepSpec(StrictModel):
    """Axes over dotted config paths, combined as a grid (cartesian) or a list (zipped)."""

    mode: Literal["grid", "list"] = "grid"
    axes: dict[str, AxisSpec] = Field(default_factory=dict)

    @field_validator("axes", mode="before")
    @classmethod
    def _shorthand(cls, axes: Any) -> Any:
        if isinstance(axes, dict):
            return {k: ({"values": v} if isinstance(v, list) else v) for k, v in axes.items()}
        return axes

    @model_validator(mode="after")
    def _zipped_lengths(self) -> "SweepSpec":
        if self.mode == "list" and self.axes:
            lengths = {path: len(a.choices) for path, a in self.axes.items()}
            if len(set(lengths.values())) > 1:
                raise ValueError(f"axes: mode 'list' zips the axes, which need the same length; got {lengths}")
        for name, axis in self.axes.items():
            for bundle in axis.set or []:
                clash = sorted(p for p in bundle if p in self.axes and p != name)
                if clash:
                    raise ValueError(f"axes.{name}: its bundles set {clash}, which another axis also sweeps")
        return self


class CampaignSpec(StrictModel):
    """A campaign file."""

    name: str
    description: str = ""
    base: str = Field(description="A shipped scenario name or a scenario YAML path (relative to the campaign file).")
    set: dict[str, Any] = Field(default_factory=dict, description="dotted.path -> value, applied to every case.")
    sweep: SweepSpec = SweepSpec()
    cases: list[dict[str, Any]] = Field(default_factory=list, description="Explicit cases: dotted.path -> value.")
    figures: bool = Field(False, description="Write each run's PNG figures (off unless asked: the report draws its own).")

    @model_validator(mode="after")
    def _some_case(self) -> "CampaignSpec":
        if not self.sweep.axes and not self.cases:
            raise ValueError("a campaign needs sweep.axes or cases (or both)")
        return self


def value_label(value: Any) -> Any:
    """A scalar for a table column: scalars as they are, anything else as compact JSON."""
    if value is None or isinstance(value, (bool, int, float, str)):
        return value
    return json.dumps(value, separators=(",", ":"), sort_keys=True)


@dataclass(frozen=True)
class Case:
    """One resolved case: its index, run id, swept values (labels) and resolved config."""

    index: int
    run_id: str
    values: dict[str, Any]
    overrides: dict[str, Any]
    config: dict = field(repr=False)


@dataclass(frozen=True)
class Campaign:
    """A validated campaign: the spec, where it came from, its axes and every case."""

    spec: CampaignSpec
    source: str
    base_path: str
    axes: dict[str, list[Any]]
    cases: tuple[Case, ...]

    @property
    def name(self) -> str:
        return self.spec.name

    def with_figures(self, figures: bool) -> Campaign:
        """This campaign with (or without) the per-run PNG figures (the runs and their ids are the same)."""
        return dataclasses.replace(self, spec=self.spec.model_copy(update={"figures": figures}))

    def manifest(self) -> dict:
        return {
            "name": self.spec.name,
            "description": self.spec.description,
            "source": self.source,
            "base": self.base_path,
            "spec": self.spec.model_dump(mode="json"),
            # a list, not a mapping: the file is written with sorted keys and axis order matters
            "axes": [{"path": path, "values": list(labels)} for path, labels in self.axes.items()],
            "cases": [{"case": c.index, "run_id": c.run_id, "values": c.values} for c in self.cases],
        }


def shipped_campaigns() -> list[str]:
    """Names of the campaigns shipped in ``cosim/campaigns``."""
    return shipped_names(CAMPAIGN_PACKAGE)


def resolve_campaign_path(name_or_path: str | Path) -> Path:
    """A campaign YAML path as given, or a shipped campaign by name."""
    return resolve_named_file(name_or_path, CAMPAIGN_PACKAGE, "campaign")


def _base_path(base: str, campaign_dir: Path | None) -> Path:
    candidate = Path(base)
    if campaign_dir is not None and not candidate.is_absolute() and candidate.suffix in (".yaml", ".yml"):
        relative = campaign_dir / candidate
        if relative.is_file():
            return relative
    return resolve_scenario_path(base)


#: Most cases a campaign may have unless its caller raises the cap (``cosim campaign --max-cases``): each
#: case costs about 12 ms and 80 KB to resolve before anything runs, so 10^6 cases would be hours and 80 GB.
MAX_CASES = 5000


def load_campaign(name_or_path: str | Path, overrides: list[str] | tuple[str, ...] = (),
                  max_cases: int = MAX_CASES) -> Campaign:
    """Read, expand and validate a campaign file (a path or a shipped name).

    ``overrides`` are extra ``dotted.path=VALUE`` items added to the campaign's ``set``; a campaign of
    more than ``max_cases`` cases is refused before any case is built.
    """
    path = resolve_campaign_path(name_or_path)
    return campaign_from_dict(read_yaml(path), str(path), path.parent, overrides, max_cases)


def case_count(spec: CampaignSpec) -> int:
    """How many cases ``spec`` expands to (computed from the axes' lengths, without expanding them)."""
    lengths = [len(axis.choices) for axis in spec.sweep.axes.values()]
    swept = (math.prod(lengths) if spec.sweep.mode == "grid" else min(lengths)) if lengths else 0
    return swept + len(spec.cases)


def campaign_from_dict(data: dict, source: str = "<campaign>", directory: Path | None = None,
                       overrides: list[str] | tuple[str, ...] = (), max_cases: int = MAX_CASES) -> Campaign:
    """Validate a campaign mapping and resolve every case (see :func:`load_campaign`)."""
    spec = validate(CampaignSpec, data, source)
    count = case_count(spec)
    if count > max_cases:
        raise ConfigError(f"{source}: {count} cases, more than the cap of {max_cases} (each is resolved and "
                          "validated before anything runs); raise it with --max-cases if you mean it")
    given: dict[str, str] = {}  # the command line's --set items by path: an error in their field names them
    if overrides:
        fixed = dict(spec.set)
        for text in overrides:
            key, value = parse_override(text)
            fixed[key] = value
            given[key] = f"--set {text}"
        spec = spec.model_copy(update={"set": fixed})
    base = _base_path(spec.base, directory)
    base_data = read_yaml(base)
    for key, value in spec.set.items():
        try:
            apply_override(base_data, key, copy.deepcopy(value))
        except ConfigError as exc:
            raise ConfigError(f"{source}: set.{key}: {exc}") from None

    raw_cases, axes = _expand(spec)
    cases: list[Case] = []
    problems: dict[str, list[int]] = {}
    seen: dict[str, int] = {}
    for index, (overrides_k, values_k, origin) in enumerate(raw_cases):
        data_k = copy.deepcopy(base_data)
        try:
            for key, value in overrides_k.items():
                apply_override(data_k, key, copy.deepcopy(value))
            cfg = ScenarioConfig.model_validate(data_k)
        except ConfigError as exc:
            problems.setdefault(f"{origin}: {exc}", []).append(index)
            continue
        except ValidationError as exc:
            problems.setdefault(_blame(exc, overrides_k, origin, given), []).append(index)
            continue
        run_id = cfg.run_id()
        if run_id in seen:
            problems.setdefault(
                f"{origin}: resolves to the same config (run id {run_id}) as case {seen[run_id]}; "
                "an axis value that changes nothing would run the same case twice", []).append(index)
            continue
        seen[run_id] = index
        cases.append(Case(index, run_id, values_k, overrides_k, cfg.model_dump(mode="json")))
    if problems:
        lines = [f"{source}: {len(problems)} problem(s) in the campaign's cases (nothing was run):"]
        for message, where in itertools.islice(problems.items(), 20):
            shown = ", ".join(map(str, where[:8])) + (", ..." if len(where) > 8 else "")
            lines.append(f"  case {shown}: {message}")
        if len(problems) > 20:
            lines.append(f"  ... and {len(problems) - 20} more")
        raise ConfigError("\n".join(lines))
    return Campaign(spec, source, str(base), axes, tuple(cases))


def _expand(spec: CampaignSpec) -> tuple[list[tuple[dict, dict, str]], dict[str, list[Any]]]:
    """(overrides, column values, description) per case, and each axis's labels in order."""
    sweep = spec.sweep
    paths = list(sweep.axes)
    axes = {p: [sweep.axes[p].label(k) for k in range(len(sweep.axes[p].choices))] for p in paths}
    out: list[tuple[dict, dict, str]] = []
    if paths:
        sizes = [range(len(sweep.axes[p].choices)) for p in paths]
        combos = itertools.product(*sizes) if sweep.mode == "grid" else zip(*sizes)
        for ks in combos:
            overrides: dict[str, Any] = {}
            for p, k in zip(paths, ks):
                overrides.update(sweep.axes[p].overrides(p, k))
            values = {p: sweep.axes[p].label(k) for p, k in zip(paths, ks)}
            origin = ", ".join(f"sweep axis {p} = {value_label(sweep.axes[p].choices[k])}" for p, k in zip(paths, ks))
            out.append((overrides, values, origin))
    for k, case in enumerate(spec.cases):
        values = {p: value_label(v) for p, v in case.items()}
        for p in case:
            axes.setdefault(p, [])
        for p, v in values.items():
            if v not in axes[p]:
                axes[p].append(v)
        origin = f"cases.{k} (" + ", ".join(f"{p} = {v}" for p, v in values.items()) + ")"
        out.append((dict(case), values, origin))
    return out, axes


def _blame(exc: ValidationError, overrides: dict[str, Any], origin: str, given: dict[str, str] | None = None) -> str:
    """A validation error of one case, naming the swept axis, or the command line's ``--set`` item, it comes from."""
    messages = []
    for err in exc.errors():
        loc = ".".join(str(p) for p in err["loc"])
        axis = next((p for p in overrides if loc == p or loc.startswith(p + ".") or p.startswith(loc + ".")), None)
        from_set = next((text for p, text in (given or {}).items() if loc == p or loc.startswith(p + ".")), None)
        msg = err["msg"].removeprefix("Value error, ")
        got = err.get("input")
        shown = "" if isinstance(got, dict) or err["type"] == "value_error" else f" (got {short_repr(got)})"
        if err["type"] == "extra_forbidden":
            msg = "no such config field"
        where = f"sweep axis {axis} = {value_label(overrides[axis])}" if axis else (from_set or origin)
        messages.append(f"{where}: {loc + ': ' if loc else ''}{msg}{shown}")
    return "; ".join(messages)
