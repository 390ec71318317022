"""Scenario configuration: YAML validated by pydantic, with ``--set`` overrides.

Everything a run needs is in one :class:`ScenarioConfig`. Loading goes
file -> dict -> overrides applied to the dict -> validation, so an override is
validated exactly like the file. An error names the file, the field path and
what was expected; nothing is written before the config is valid.
"""

from __future__ import annotations

import hashlib
import json
import math
from importlib import resources
from pathlib import Path
from typing import Annotated, Any, Literal, Optional

import yaml
from pydantic import AfterValidator, BaseModel, ConfigDict, Field, ValidationError, field_validator, model_validator

from cosim.errors import ConfigError
from cosim.hil_config import ActuationConfig, TelemetryConfig



def _sized(n: int, meaning: str, lower: float | None = None, strict: bool = False):
    """A list of exactly ``n`` floats (stored as a tuple); the error says what the values mean."""

    def check(values: tuple[float, ...]) -> tuple[float, ...]:
        if len(values) != n:
            raise ValueError(f"expected {n} values {meaning}, got {len(values)}")
        if lower is not None:
            bad = [v for v in values if (v <= lower if strict else v < lower)]
            if bad:
                raise ValueError(f"every value must be {'>' if strict else '>='} {lower:g}, got {list(values)}")
        return tuple(values)

    return Annotated[tuple[float, ...], AfterValidator(check)]


Vec3 = _sized(3, "[X, Y, N]")
PositiveVec3 = _sized(3, "[X, Y, N]", 0.0, strict=True)
NonNegVec3 = _sized(3, "[X, Y, N]", 0.0)
State6 = _sized(6, "[N, E, psi, u, v, r]")
Point2 = _sized(2, "[N, E]")


class _Strict(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True)


class CameraConfig(_Strict):
    """A camera on a vehicle: mount angle, half-angle, and what it must keep in view."""

    name: str
    phi_deg: float = Field(description="Mount angle from the vehicle's x-axis, deg (positive to starboard).")
    alpha_deg: float = Field(25.0, gt=0, lt=90, description="Half-angle of the visual cone, deg.")
    target: str = Field(description="A vehicle name or an object name.")


class VehicleConfig(_Strict):
    """One vehicle: name, initial state x0 = [N, E, psi, u, v, r], cameras."""

    name: str
    x0: State6
    cameras: list[CameraConfig] = []


class ObjectConfig(_Strict):
    """A fixed object (e.g. O_A) and the distance constraint (29) it imposes."""

    name: str
    position: Point2
    keep_within: dict[str, Annotated[float, Field(gt=0)]] = Field(
        default_factory=dict, description="vehicle name -> d_max [m]"
    )


class GraphConfig(_Strict):
    """Undirected communication/consensus graph; each edge's order fixes the sign of mu."""

    edges: list[tuple[str, str]]


class ControllerConfig(_Strict):
    """MPC and negotiation settings (Table I defaults)."""

    mode: Literal["distributed", "centralized"] = "distributed"
    backend: str = "ipopt"
    dt: float = Field(0.05, gt=0, description="Control period [s].")
    N: int = Field(30, ge=1, description="Horizon length.")
    L: int = Field(15, ge=1, description="Negotiation rounds per step.")
    kappa: float = Field(30.0, ge=0)
    gamma: float = Field(2.0, ge=0)
    P: NonNegVec3 = (15.0, 15.0, 15.0)
    W: NonNegVec3 = (10.0, 10.0, 10.0)
    R: PositiveVec3 = (10.0, 10.0, 10.0)
    tau_max: PositiveVec3 = (5.0, 5.0, 1.5)
    dual_warm_start: Literal["keep", "shift"] = "keep"


class VehiclePlantConfig(_Strict):
    """Parameters of the Vehicle3DOF FMU (and of the controllers' model)."""

    M: PositiveVec3 = (10.0, 10.0, 1.0)
    D: NonNegVec3 = (30.0, 30.0, 1.0)
    D_quad: NonNegVec3 = (0.0, 0.0, 0.0)
    substeps: int = Field(1, ge=1)
    current_ne: Point2 = (0.0, 0.0)


class PlantConfig(_Strict):
    """The plant FMUs and how the master steps them."""

    fmi_version: Literal["2.0", "3.0"] = "2.0"
    step_s: float = Field(0.005, gt=0, description="FMU communication step [s]; must divide controller.dt.")
    vehicle: VehiclePlantConfig = VehiclePlantConfig()


class NetworkConfig(BaseModel):
    """How negotiation messages travel: the emulated modem network (DESIGN sections 4-6).

    ``preset: null`` (the default) is the ideal in-process link of Algorithm 1.
    A preset name selects a modem from :mod:`links.presets`; any link parameter
    (``bitrate_bps``, ``latency_ms``, ``jitter``, ``loss``, ``mtu_bytes``, ...)
    given next to it overrides the preset, e.g.
    ``--set network.loss='{kind: bernoulli, p: 0.1}'``. ``edges`` overrides per
    directed edge (``"v1->v2": {bitrate_bps: 5000}``) on top of that.
    """

    model_config = ConfigDict(extra="allow", frozen=True)

    preset: Optional[str] = None
    topology: Literal["per_edge", "shared_medium"] = "per_edge"
    encoding: str = "paper"
    key: str = Field("dock-cosim-scenario-key", min_length=1, description="MAVLink 2 signing key (hashed with SHA-256).")
    charge_solver_time: bool = Field(False, description="Delay each round's send by the measured solve time.")
    edges: dict[str, dict[str, Any]] = {}

    def link_overrides(self) -> dict[str, Any]:
        """The link parameters given next to ``preset``."""
        return dict(self.model_extra or {})


class MetricsConfig(_Strict):
    """Docking criterion of DESIGN section 7."""

    dock_radius_m: float = Field(0.25, gt=0)
    dock_speed_mps: float = Field(0.05, gt=0)
    dock_hold_s: float = Field(1.0, ge=0)


class ScenarioConfig(_Strict):
    """A whole closed-loop scenario."""

    name: str
    description: str = ""
    duration_s: float = Field(60.0, gt=0)
    seed: int = 0
    vehicles: list[VehicleConfig] = Field(min_length=1)
    objects: list[ObjectConfig] = []
    graph: GraphConfig
    controller: ControllerConfig = ControllerConfig()
    plant: PlantConfig = PlantConfig()
    network: NetworkConfig = NetworkConfig()
    actuation: ActuationConfig = ActuationConfig()
    telemetry: Optional[TelemetryConfig] = Field(None, description="MAVLink telemetry out for a ground station (off when null).")
    metrics: MetricsConfig = MetricsConfig()

    @field_validator("vehicles")
    @classmethod
    def _unique_vehicle_names(cls, vehicles: list[VehicleConfig]) -> list[VehicleConfig]:
        names = [v.name for v in vehicles]
        dup = {n for n in names if names.count(n) > 1}
        if dup:
            raise ValueError(f"duplicate vehicle names {sorted(dup)}")
        return vehicles

    @model_validator(mode="after")
    def _references_exist(self) -> "ScenarioConfig":
        vehicles = {v.name for v in self.vehicles}
        objects = {o.name for o in self.objects}
        for k, (a, b) in enumerate(self.graph.edges):
            for end in (a, b):
                if end not in vehicles:
                    raise ValueError(f"graph.edges.{k}: unknown vehicle {end!r}; vehicles are {sorted(vehicles)}")
            if a == b:
                raise ValueError(f"graph.edges.{k}: an edge joins two different vehicles, got {a!r} twice")
        for v in self.vehicles:
            for c in v.cameras:
                if c.target not in vehicles | objects:
                    raise ValueError(
                        f"vehicles.{v.name}.cameras.{c.name}.target: {c.target!r} is neither a vehicle "
                        f"{sorted(vehicles)} nor an object {sorted(objects)}"
                    )
                if c.target == v.name:
                    raise ValueError(f"vehicles.{v.name}.cameras.{c.name}.target: a camera cannot look at its own vehicle")
                if c.target in vehicles and not _adjacent(self.graph.edges, v.name, c.target):
                    raise ValueError(
                        f"vehicles.{v.name}.cameras.{c.name}.target: {c.target!r} is not a neighbour of "
                        f"{v.name!r} in graph.edges (LOS duals travel along edges)"
                    )
        for o in self.objects:
            for name in o.keep_within:
                if name not in vehicles:
                    raise ValueError(f"objects.{o.name}.keep_within: unknown vehicle {name!r}")
        self._check_network(vehicles)
        ratio = self.controller.dt / self.plant.step_s
        if abs(ratio - round(ratio)) > 1e-9 or round(ratio) < 1:
            raise ValueError(f"plant.step_s: {self.plant.step_s} s does not divide controller.dt = {self.controller.dt} s")
        return self

    def _check_network(self, vehicles: set[str]) -> None:
        from links.codec import Encoding
        from links.presets import resolve_link

        net = self.network
        try:
            Encoding.parse(net.encoding, "network.encoding")
            if net.preset is None:
                extra = sorted(net.link_overrides()) + (["edges"] if net.edges else [])
                if extra:
                    raise ValueError(f"network.preset: link parameters {extra} need a preset to apply to (e.g. ideal)")
                return
            base = resolve_link(net.preset, net.link_overrides(), path="network")
            for edge, overrides in net.edges.items():
                src, arrow, dst = edge.partition("->")
                if not arrow or src not in vehicles or dst not in vehicles or not _adjacent(self.graph.edges, src, dst):
                    raise ValueError(f"network.edges: {edge!r} must be 'SRC->DST' for an edge of graph.edges")
                if net.topology == "shared_medium":
                    raise ValueError("network.edges: per-edge overrides need topology per_edge")
                resolve_link(base, overrides, path=f"network.edges.{edge}")
        except ConfigError as exc:
            raise ValueError(str(exc)) from None

    def run_id(self) -> str:
        """A short hash of the fully resolved config: the same config gives the same id."""
        return config_hash(self.model_dump(mode="json"))


def _adjacent(edges, a: str, b: str) -> bool:
    return any({a, b} == {i, j} for i, j in edges)


def config_hash(resolved: dict) -> str:
    """SHA-256 of canonical JSON (sorted keys), first 12 hex digits."""
    text = json.dumps(resolved, sort_keys=True, separators=(",", ":"), default=str)
    return hashlib.sha256(text.encode()).hexdigest()[:12]


# -- loading ---------------------------------------------------------------------

SCENARIO_PACKAGE = "cosim.scenarios"


def shipped_scenarios() -> list[str]:
    """Names of the scenarios shipped in ``cosim/scenarios``."""
    return sorted(p.name[:-5] for p in resources.files(SCENARIO_PACKAGE).iterdir() if p.name.endswith(".yaml"))


def resolve_scenario_path(name_or_path: str) -> Path:
    """A path as given, or a shipped scenario by name; unknown names list the shipped ones."""
    path = Path(name_or_path)
    if path.suffix in (".yaml", ".yml") or path.exists():
        if not path.is_file():
            raise ConfigError(f"{name_or_path}: no such scenario file")
        return path
    shipped = shipped_scenarios()
    if name_or_path not in shipped:
        raise ConfigError(f"unknown scenario {name_or_path!r}; shipped scenarios: {', '.join(shipped)}")
    return Path(str(resources.files(SCENARIO_PACKAGE) / f"{name_or_path}.yaml"))


def read_yaml(path: Path) -> dict:
    """A YAML mapping from ``path``; a parse error names the file and line."""
    try:
        data = yaml.safe_load(path.read_text())
    except yaml.YAMLError as exc:
        raise ConfigError(f"{path}: invalid YAML: {exc}") from None
    if not isinstance(data, dict):
        raise ConfigError(f"{path}: expected a mapping at the top level, got {type(data).__name__}")
    return data


def parse_override(text: str) -> tuple[str, Any]:
    """``dotted.path=YAML_VALUE`` -> (path, value)."""
    if "=" not in text:
        raise ConfigError(f"--set {text!r}: expected dotted.path=VALUE")
    key, raw = text.split("=", 1)
    key = key.strip()
    if not key:
        raise ConfigError(f"--set {text!r}: empty field path")
    try:
        value = yaml.safe_load(raw)
    except yaml.YAMLError as exc:
        raise ConfigError(f"--set {key}: value {raw!r} is not valid YAML: {exc}") from None
    return key, value


def apply_override(data: dict, dotted: str, value: Any) -> None:
    """Set ``dotted`` in a nested dict/list structure, in place.

    A path segment selects a mapping key, a list index, or (for lists of
    mappings with a ``name``) the item of that name: ``vehicles.v1.x0``.
    Intermediate mappings are created as needed.
    """
    parts = dotted.split(".")
    node: Any = data
    for depth, part in enumerate(parts):
        last = depth == len(parts) - 1
        where = ".".join(parts[: depth + 1])
        if isinstance(node, list):
            index = _list_index(node, part, where)
            if last:
                node[index] = value
                return
            node = node[index]
        elif isinstance(node, dict):
            if last:
                node[part] = value
                return
            if part not in node or node[part] is None:
                node[part] = {}
            node = node[part]
        else:
            raise ConfigError(f"--set {dotted}: {'.'.join(parts[:depth])} is a value, not a section")


def _list_index(items: list, part: str, where: str) -> int:
    if part.lstrip("-").isdigit():
        index = int(part)
        if not -len(items) <= index < len(items):
            raise ConfigError(f"--set {where}: index {index} out of range (list has {len(items)} items)")
        return index
    for k, item in enumerate(items):
        if isinstance(item, dict) and item.get("name") == part:
            return k
    names = [item.get("name") for item in items if isinstance(item, dict)]
    raise ConfigError(f"--set {where}: no item named {part!r}; have {names}")


def validate_scenario(data: dict, source: str) -> ScenarioConfig:
    """Validate a scenario mapping; errors name ``source``, the field path and the problem."""
    try:
        return ScenarioConfig.model_validate(data)
    except ValidationError as exc:
        raise ConfigError(format_validation_error(exc, source)) from None


def format_validation_error(exc: ValidationError, source: str) -> str:
    """One line per problem: ``source: field.path: message (got value)``."""
    lines = []
    for err in exc.errors():
        path = ".".join(str(p) for p in err["loc"])
        msg = err["msg"].removeprefix("Value error, ")
        got = err.get("input")
        shown = "" if isinstance(got, dict) or err["type"] == "value_error" else f" (got {got!r})"
        lines.append(f"{source}: {path + ': ' if path else ''}{msg}{shown}")
    return "\n".join(lines)


def load_scenario(name_or_path: str, overrides: list[str] | tuple[str, ...] = (), duration_s: float | None = None) -> ScenarioConfig:
    """Load, override and validate a scenario.

    Parameters
    ----------
    name_or_path : str
        A shipped scenario name (see :func:`shipped_scenarios`) or a YAML path.
    overrides : list of str
        ``dotted.path=YAML_VALUE`` items, applied in order.
    duration_s : float, optional
        Shortcut for ``--set duration_s=...``.
    """
    path = resolve_scenario_path(name_or_path)
    data = read_yaml(path)
    for text in overrides:
        key, value = parse_override(text)
        apply_override(data, key, value)
    if duration_s is not None:
        if not (isinstance(duration_s, (int, float)) and math.isfinite(duration_s) and duration_s > 0):
            raise ConfigError(f"--duration: must be a positive number of seconds, got {duration_s!r}")
        data["duration_s"] = duration_s
    return validate_scenario(data, str(path))
