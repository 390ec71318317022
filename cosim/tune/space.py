"""The search space of ``cosim tune``: which negotiation settings are searched, over which values.

A space file is YAML::

    extends: default          # optional: start from the shipped space (else the file replaces it)
    drop: [network.mac.kind]  # optional, with extends: leave these paths out
    params:
      controller.kappa: {type: float, low: 5, high: 100, log: true}
      negotiation.rounds_per_step: {type: int, low: 1, high: 3, when: {negotiation.protocol: [delay_tolerant]}}
      network.queue_policy: {type: choice, values: [replace, drop_tail]}

Paths are the dotted paths of ``--set``. ``when`` (and ``unless``) make a
parameter conditional on the value another path has in the trial (a searched
one listed before it, else the scenario's). The modem is the user's: a space
naming ``network.preset`` or a link field is refused, and so is anything
outside ``controller.*``, ``negotiation.*``, ``network.encoding``,
``network.mac`` and ``network.queue_policy`` (the verdict's ``limits`` and
``metrics`` above all). Every check runs before any trial.
"""

from __future__ import annotations

import copy
import math
from dataclasses import dataclass, field
from importlib import resources
from pathlib import Path
from typing import Any, get_args, get_origin

from pydantic import BaseModel

from cosim.config.base import apply_override, read_yaml
from cosim.config.scenario import ControllerConfig, NegotiationConfig
from cosim.errors import ConfigError
from links.modem.mac import AlohaMac, CsmaMac, NoMac, TdmaConfig
from links.negotiation.quantise import DEFAULT_HEADING, DEFAULT_POSITION

#: The shipped default space (a file of this package).
DEFAULT_SPACE = "docking.yaml"

#: The network paths a space may search; every other ``network.*`` path is the user's modem.
SEARCHABLE_NETWORK = ("network.encoding", "network.mac", "network.queue_policy")
_ENCODING_FIELDS = frozenset({"knots", "position.range", "position.bits", "heading.range", "heading.bits"})
_MAC_FIELDS = frozenset(name for model in (NoMac, TdmaConfig, AlohaMac, CsmaMac) for name in model.model_fields)
_SECTIONS: dict[str, type[BaseModel]] = {"controller": ControllerConfig, "negotiation": NegotiationConfig}
_TYPES = ("float", "int", "choice")


@dataclass(frozen=True)
class Param:
    """One searched path: a float (linear or log), an int, or a choice, possibly conditional."""

    path: str
    kind: str
    low: float | None = None
    high: float | None = None
    log: bool = False
    values: tuple = ()
    when: dict[str, tuple] = field(default_factory=dict)
    unless: dict[str, tuple] = field(default_factory=dict)

    def applies(self, effective: dict[str, Any]) -> bool:
        """Whether the trial's values so far (``effective``: path -> value) make this parameter searched."""
        return all(effective.get(p) in v for p, v in self.when.items()) and \
            not any(effective.get(p) in v for p, v in self.unless.items())

    def suggest(self, trial) -> Any:
        """This parameter's value for an Optuna ``trial``."""
        if self.kind == "float":
            return trial.suggest_float(self.path, self.low, self.high, log=self.log)
        if self.kind == "int":
            return trial.suggest_int(self.path, int(self.low), int(self.high), log=self.log)
        return trial.suggest_categorical(self.path, list(self.values))

    def holds(self, value: Any) -> bool:
        """Whether ``value`` is one this parameter can take (a number in its range, or one of its choices)."""
        if self.kind == "choice":
            return any(v == value and isinstance(v, bool) == isinstance(value, bool) for v in self.values)
        if isinstance(value, bool) or not isinstance(value, (int, float)) or not self.low <= value <= self.high:
            return False
        return self.kind == "float" or value == int(value)

    def describe(self) -> str:
        if self.kind == "choice":
            return "{" + ", ".join("null" if v is None else str(v) for v in self.values) + "}"
        return f"[{self.low:g}, {self.high:g}]" + (" log" if self.log else "") + (" int" if self.kind == "int" else "")


@dataclass(frozen=True)
class SearchSpace:
    """The parameters a tuning searches, in order (a ``when`` refers to an earlier one)."""

    params: tuple[Param, ...]
    source: str

    def suggest(self, trial, base: dict) -> dict[str, Any]:
        """The values of one trial (define-by-run: conditional parameters only where they apply)."""
        values: dict[str, Any] = {}
        for param in self.params:
            if param.applies(_effective(base, values, param)):
                values[param.path] = param.suggest(trial)
        return values

    def baseline(self, base: dict) -> tuple[dict[str, Any], list[str]]:
        """``base``'s own values of the parameters that apply to it, and the paths whose value the space cannot hold.

        The first trial of a tuning (as Optuna's ``enqueue_trial``): the user's
        settings are measured beside the search's. A path whose value is
        outside its range or choices (or a shorthand the space cannot spell,
        e.g. a float encoding where it searches quantiser bits) is left out,
        and the sampler draws it.
        """
        spelled = copy.deepcopy(base)
        network = spelled.get("network") or {}
        if str(network.get("encoding", "")).startswith("quantised") or isinstance(network.get("encoding"), dict):
            network["encoding"] = encoding_mapping(network["encoding"])
        values: dict[str, Any] = {}
        outside: list[str] = []
        for param in self.params:
            if not param.applies(_effective(base, values, param)):
                continue
            value = lookup(spelled, param.path)
            if param.holds(value):
                values[param.path] = value
            else:
                outside.append(param.path)
        return values, outside


def _effective(base: dict, values: dict, param: Param) -> dict[str, Any]:
    out = {}
    for path in (*param.when, *param.unless):
        out[path] = values[path] if path in values else lookup(base, path)
    return out


def lookup(data: dict, dotted: str) -> Any:
    """The value at ``dotted`` in a scenario mapping (``None`` where a section or key is absent)."""
    node: Any = data
    for part in dotted.split("."):
        if isinstance(node, dict):
            node = node.get(part)
        elif isinstance(node, str) and part == "kind":  # a MAC given by its kind's name
            return node
        else:
            return None
    return node


# -- loading and checks --------------------------------------------------------------------------


def load_space(path: Path | None, base: dict) -> SearchSpace:
    """The default space, or the file at ``path`` (replacing it, or with ``extends: default`` narrowing it).

    ``base`` is the scenario mapping (after ``--set``): without a modem
    (``network.preset`` null) the default space leaves the network paths out.

    Raises
    ------
    cosim.errors.ConfigError
        One line naming the file and the parameter: an unknown path, a modem
        field, a path outside the negotiation settings, an empty range, an
        unknown type, or a ``when`` on a later parameter.
    """
    default_file = resources.files("cosim.tune").joinpath("spaces", DEFAULT_SPACE)
    default = _parse(read_yaml(Path(str(default_file))), f"cosim/tune/spaces/{DEFAULT_SPACE}")
    if lookup(base, "network.preset") is None:
        default = {p: v for p, v in default.items() if not p.startswith("network.")}
    if path is None:
        params, source = default, f"the default space (cosim/tune/spaces/{DEFAULT_SPACE})"
    else:
        data = read_yaml(Path(path))
        if not isinstance(data, dict):
            raise ConfigError(f"{path}: a space file is a mapping with params (and optionally extends, drop)")
        unknown = sorted(set(data) - {"params", "extends", "drop"})
        if unknown:
            raise ConfigError(f"{path}: unknown keys {unknown}; a space file has params, extends and drop")
        own = _parse(data, str(path))
        if data.get("extends") not in (None, "default"):
            raise ConfigError(f"{path}: extends: the only space to extend is 'default', got {data['extends']!r}")
        params, source = (dict(own), str(path))
        if data.get("extends") == "default":
            params = {p: v for p, v in default.items() if p not in set(data.get("drop") or ())}
            params.update(own)
    space = SearchSpace(tuple(params.values()), source)
    check_space(space, base)
    return space


def _parse(data: dict, source: str) -> dict[str, Param]:
    params = data.get("params") if isinstance(data, dict) else None
    if not isinstance(params, dict) or not params:
        raise ConfigError(f"{source}: params: expected a mapping of dotted paths to {{type, ...}}, got {params!r}")
    return {path: _param(path, spec, source) for path, spec in params.items()}


def _param(path: str, spec: Any, source: str) -> Param:
    where = f"{source}: params.{path}"
    if not isinstance(spec, dict) or spec.get("type") not in _TYPES:
        raise ConfigError(f"{where}: expected {{type: float|int|choice, ...}}, got {spec!r}")
    kind = spec["type"]
    allowed = {"type", "when", "unless"} | ({"values"} if kind == "choice" else {"low", "high", "log"})
    extra = sorted(set(spec) - allowed)
    if extra:
        raise ConfigError(f"{where}: unknown keys {extra} for type {kind} (allowed: {', '.join(sorted(allowed))})")
    conditions = {name: _conditions(spec.get(name), f"{where}.{name}") for name in ("when", "unless")}
    if kind == "choice":
        values = spec.get("values")
        if not isinstance(values, list) or not values:
            raise ConfigError(f"{where}.values: an empty choice; give at least one value")
        return Param(path, kind, values=tuple(values), **conditions)
    low, high, log = spec.get("low"), spec.get("high"), spec.get("log", False)
    for name, value in (("low", low), ("high", high)):
        if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value) \
                or (kind == "int" and value != int(value)):
            raise ConfigError(f"{where}.{name}: expected a finite {'integer' if kind == 'int' else 'number'}, got {value!r}")
    if not low < high:
        raise ConfigError(f"{where}: an empty range [{low}, {high}]; low must be below high")
    if not isinstance(log, bool) or (log and low <= 0):
        raise ConfigError(f"{where}.log: a log range needs low > 0 (got low {low}, log {log!r})")
    return Param(path, kind, low=low, high=high, log=log, **conditions)


def _conditions(data: Any, where: str) -> dict[str, tuple]:
    if data is None:
        return {}
    if not isinstance(data, dict) or not all(isinstance(v, list) for v in data.values()):
        raise ConfigError(f"{where}: expected a mapping of dotted paths to lists of values, got {data!r}")
    return {path: tuple(values) for path, values in data.items()}


def check_space(space: SearchSpace, base: dict) -> None:
    """Refuse the modem, paths outside the negotiation settings, unknown paths, ``when`` on later parameters."""
    seen: set[str] = set()
    for param in space.params:
        where = f"{space.source}: params.{param.path}"
        refusal = searchable(param.path)
        if refusal:
            raise ConfigError(f"{where}: {refusal}")
        if not known_path(param.path):
            raise ConfigError(f"{where}: unknown path (not a field of the scenario)")
        if param.path.startswith("network.") and lookup(base, "network.preset") is None:
            raise ConfigError(f"{where}: the scenario has no modem (network.preset is null); set one with --set")
        for other in (*param.when, *param.unless):
            if not known_path(other):
                raise ConfigError(f"{where}: when/unless on an unknown path {other!r}")
            if other == param.path or (other not in seen and any(p.path == other for p in space.params)):
                raise ConfigError(f"{where}: when/unless on {other!r}, which must come before it in the space")
        seen.add(param.path)


def searchable(path: str) -> str | None:
    """Why ``path`` may not be searched (None if it may)."""
    if path == "network.preset" or (path.startswith("network.") and not any(
            path == p or path.startswith(p + ".") for p in SEARCHABLE_NETWORK)):
        return ("is the modem's (network.preset and the link fields are the user's, set with --set); "
                "it is never searched")
    root = path.split(".", 1)[0]
    if root not in ("controller", "negotiation", "network"):
        return ("is not a negotiation setting: a space searches controller.*, negotiation.*, "
                "network.encoding, network.mac and network.queue_policy")
    return None


def known_path(path: str) -> bool:
    """Whether ``path`` names a field of a scenario that a space may set."""
    root, _, rest = path.partition(".")
    if root in _SECTIONS:
        return _model_path(_SECTIONS[root], rest.split(".")) if rest else False
    if path in SEARCHABLE_NETWORK:
        return True
    if path.startswith("network.encoding."):
        return path.removeprefix("network.encoding.") in _ENCODING_FIELDS
    if path.startswith("network.mac."):
        return path.removeprefix("network.mac.") in _MAC_FIELDS
    return False


def _model_path(model: type[BaseModel], parts: list[str]) -> bool:
    info = model.model_fields.get(parts[0])
    if info is None:
        return False
    if len(parts) == 1:
        return True
    nested = [a for a in (info.annotation, *get_args(info.annotation)) if isinstance(a, type) and issubclass(a, BaseModel)]
    if nested:
        return _model_path(nested[0], parts[1:])
    return get_origin(info.annotation) is dict


# -- a trial's scenario ---------------------------------------------------------------------------


def trial_scenario(base: dict, values: dict[str, Any]) -> dict:
    """The scenario mapping of a trial: ``base`` with ``values`` (path -> value) set.

    The shorthands a space may reach into are spelled out first: an encoding
    name (``quantised:6``) becomes its mapping when a path sets one of its
    fields, a MAC name becomes ``{kind: ...}``, and a MAC of another kind
    starts from that kind's defaults. The paper protocol drops the
    ``negotiation`` fields of the delay-tolerant one.
    """
    data = copy.deepcopy(base)
    network = data.setdefault("network", {}) if any(p.startswith("network.") for p in values) else data.get("network", {})
    if any(p.startswith("network.encoding.") for p in values):
        network["encoding"] = encoding_mapping(network.get("encoding", "paper"))
    if any(p.startswith("network.mac.") for p in values):
        mac = network.get("mac", "none")
        mac = {"kind": mac} if isinstance(mac, str) else dict(mac)
        kind = values.get("network.mac.kind", mac.get("kind", "none"))
        network["mac"] = mac if kind == mac.get("kind", "none") else {"kind": kind}
    if values.get("negotiation.protocol") == "paper":
        data["negotiation"] = {"protocol": "paper"}
    for path, value in values.items():
        apply_override(data, path, value)
    return data


def trial_overrides(base: dict, values: dict[str, Any]) -> dict[str, Any]:
    """``values`` as overrides that ``cosim run`` applies to ``base`` to give :func:`trial_scenario`'s mapping.

    ``--set`` cannot reach into a shorthand (``network.encoding: quantised:6`` is a value, not a
    section), so what :func:`trial_scenario` spells out is given whole: the encoding and the MAC as
    their mappings, the paper protocol's ``negotiation`` as ``{protocol: paper}``.
    """
    data = trial_scenario(base, values)
    whole = {}
    if any(p.startswith("network.encoding.") for p in values):
        whole["network.encoding"] = data["network"]["encoding"]
    if any(p.startswith("network.mac.") for p in values):
        whole["network.mac"] = data["network"]["mac"]
    if values.get("negotiation.protocol") == "paper":
        whole["negotiation"] = data["negotiation"]
    rest = {p: v for p, v in values.items() if not any(p == w or p.startswith(w + ".") for w in whole)}
    return whole | rest


def encoding_mapping(encoding: Any) -> dict:
    """A quantised encoding as its full mapping (``quantised:M`` or a mapping; any other name: quantised at 6 knots)."""
    if isinstance(encoding, dict):
        out = {"kind": "quantised", "position": DEFAULT_POSITION.describe(), "heading": DEFAULT_HEADING.describe()}
        out.update(copy.deepcopy(encoding))
        return out
    name, _, count = str(encoding).partition(":")
    knots = int(count) if name == "quantised" and count.isdigit() else 6
    return {"kind": "quantised", "knots": knots, "position": DEFAULT_POSITION.describe(),
            "heading": DEFAULT_HEADING.describe()}
