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
from dataclasses import dataclass, field
from pathlib import Path
from typing import Annotated, Any, Literal, Optional, Union

from pydantic import AfterValidator, BaseModel, ConfigDict, Field, PrivateAttr, field_validator, model_validator

from controllers.backends import check_backend
from controllers.problem import cone_margin_tightens
from cosim.config.actuation import ActuationConfig, TelemetryConfig
from cosim.config.base import (
    SCENARIO_PACKAGE,
    Float,
    Int,
    NonNegVec3,
    Point2,
    Identifier,
    PositiveVec3,
    State6,
    StepSeconds,
    StrictModel,
    apply_overrides,
    read_yaml,
    resolve_named_file,
    shipped_names,
    validate,
)
from cosim.config.plant import PlantConfig, PlantModel, without_unset_user_plants
from cosim.errors import ConfigError
from links.errors import LinkConfigError, LinkError, LinksError
from links.modem.mac import MediumAccess, NoMac, TdmaSchedule, parse_mac_config, resolve_mac
from links.modem.model import LinkParams
from links.modem.presets import resolve_link
from links.negotiation.codec import Encoding, frame_sizes


#: Bounds of a start state and of the scene (documented in docs/reliability.md). The DMPC's solvers are tuned for
#: a docking approach of tens of metres: a start 10^6 m away (or one outside its keep_within circle) makes every
#: solve fail and fall back to IPOPT for seconds each, a run that seems wedged.
WORKSPACE_M = 10_000.0
#: Largest |u|, |v| of a start state [m/s] and |r| [rad/s]; |psi| [rad].
MAX_SPEED_MPS, MAX_YAW_RATE_RAD_S, MAX_HEADING_RAD = 20.0, 10.0, 2 * math.pi
#: Largest horizon N and rounds L (the paper's Table I: N = 30, L = 15); CasADi builds the whole horizon.
MAX_HORIZON, MAX_ROUNDS = 1000, 1000

_STATE_BOUNDS = (("N", WORKSPACE_M, "m"), ("E", WORKSPACE_M, "m"), ("psi", MAX_HEADING_RAD, "rad"),
                 ("u", MAX_SPEED_MPS, "m/s"), ("v", MAX_SPEED_MPS, "m/s"), ("r", MAX_YAW_RATE_RAD_S, "rad/s"))


def _within_bounds(values: tuple[float, ...], names: tuple = _STATE_BOUNDS, what: str = "a start state") -> tuple[float, ...]:
    for value, (name, bound, unit) in zip(values, names):
        if abs(value) > bound:
            raise ValueError(f"{name} = {value:g} {unit} is beyond the bound +-{bound:g} {unit} of {what}")
    return values


class CameraConfig(StrictModel):
    """A camera on a vehicle: mount angle, half-angle, and what it must keep in view."""

    name: Identifier
    phi_deg: Float = Field(description="Mount angle from the vehicle's x-axis, deg (positive to starboard).")
    alpha_deg: Float = Field(25.0, gt=0, lt=90, description="Half-angle of the visual cone, deg.")
    target: Identifier = Field(description="A vehicle name or an object name.")


class VehicleConfig(StrictModel):
    """One vehicle: name, initial state x0 = [N, E, psi, u, v, r], cameras, and its own plant (default: ``plant``)."""

    name: Identifier
    x0: Annotated[State6, AfterValidator(_within_bounds)]
    cameras: list[CameraConfig] = []
    plant: Optional[PlantModel] = Field(None, description="This vehicle's own FMU or SSP (overrides plant.fmu / plant.ssp).")


class ObjectConfig(StrictModel):
    """A fixed object (e.g. O_A) and the distance constraint (29) it imposes."""

    name: Identifier
    position: Annotated[Point2, AfterValidator(lambda p: _within_bounds(p, _STATE_BOUNDS[:2], "the scene"))]
    keep_within: dict[str, Annotated[Float, Field(gt=0, le=2 * WORKSPACE_M)]] = Field(
        default_factory=dict, description="vehicle name -> d_max [m]"
    )


class GraphConfig(StrictModel):
    """Undirected communication/consensus graph; each edge's order fixes the sign of mu."""

    edges: list[tuple[str, str]]


class ControllerConfig(StrictModel):
    """MPC and negotiation settings (Table I defaults)."""

    mode: Literal["distributed", "centralized"] = "distributed"
    backend: str = "ipopt"
    dt: StepSeconds = Field(0.05, gt=0, description="Control period [s].")
    N: Int = Field(30, ge=1, le=MAX_HORIZON, description="Horizon length.")
    L: Int = Field(15, ge=1, le=MAX_ROUNDS, description="Negotiation rounds per step.")
    kappa: Float = Field(30.0, ge=0)
    gamma: Float = Field(2.0, ge=0)
    P: NonNegVec3 = (15.0, 15.0, 15.0)
    W: NonNegVec3 = (10.0, 10.0, 10.0)
    R: PositiveVec3 = (10.0, 10.0, 10.0)
    tau_max: PositiveVec3 = (5.0, 5.0, 1.5)
    dual_warm_start: Literal["keep", "shift"] = "keep"
    cone_margin_deg: Float = Field(
        0.0, ge=0, description="Constraint tightening of the inter-vehicle camera cones: the LOS duals price the "
        "cone of half-angle alpha - delta, delta = min(cone_margin_deg + cone_margin_deg_per_s * age of the "
        "neighbour's plan [s], cone_margin_max_deg) [deg]. 0 with a zero rate: the cones as declared.")
    cone_margin_deg_per_s: Float = Field(
        0.0, ge=0, description="How fast the cone margin grows with the age of the neighbour's plan [deg/s].")
    cone_margin_max_deg: Float = Field(10.0, ge=0, description="The largest cone margin [deg] (below every "
                                       "inter-vehicle camera's half-angle).")

    @field_validator("backend")
    @classmethod
    def _known_backend(cls, value: str) -> str:
        check_backend(value, what="")  # (a ControllerConfigError is a ValueError: a field error)
        return value


class NetworkConfig(BaseModel):
    """How negotiation messages travel: the emulated modem network (DESIGN sections 4-6).

    ``preset: null`` (the default) is the ideal in-process link of Algorithm 1.
    A preset name selects a modem from :mod:`links.modem.presets`; any link parameter
    (``bitrate_bps``, ``latency_ms``, ``jitter``, ``loss``, ``mtu_bytes``,
    ``queue_policy``, ...) given next to it overrides the preset, e.g.
    ``--set network.loss='{kind: bernoulli, p: 0.1}'``. ``edges`` overrides per
    directed edge (``"v1->v2": {bitrate_bps: 5000}``) on top of that. ``mac``
    is the medium access rule (:mod:`links.modem.mac`: ``none``, ``tdma``,
    ``aloha``, ``csma``, as a name or a mapping with a ``kind``; a TDMA
    ``schedule`` names vehicles). ``encoding`` is a name (``paper``,
    ``knots:M``, ``quantised:M``, ...) or a quantised mapping
    (:mod:`links.negotiation.codec`).
    """

    model_config = ConfigDict(extra="allow", frozen=True)

    preset: Optional[str] = None
    topology: Literal["per_edge", "shared_medium"] = "per_edge"
    encoding: Union[str, dict[str, Any]] = "paper"
    mac: Union[str, dict[str, Any]] = "none"
    key: str = Field("dock-cosim-scenario-key", min_length=1, description="MAVLink 2 signing key (hashed with SHA-256).")
    charge_solver_time: bool = Field(False, description="Delay each round's send by the measured solve time.")
    edges: dict[str, dict[str, Any]] = {}

    def link_overrides(self) -> dict[str, Any]:
        """The link parameters given next to ``preset``."""
        return dict(self.model_extra or {})

    def links(self, edges: list[tuple[str, str]]) -> dict[tuple[str, str], LinkParams]:
        """Every directed link ``(src, dst)`` by vehicle name: the preset, its overrides, the per-edge ones."""
        base = resolve_link(self.preset, self.link_overrides(), path="network")
        out = {}
        for i, j in edges:
            for src, dst in ((i, j), (j, i)):
                out[(src, dst)] = resolve_link(base, self.edges.get(f"{src}->{dst}"), path=f"network.edges.{src}->{dst}")
        return out

    def resolve(self, node_ids: dict[str, int], edges: list[tuple[str, str]], horizon_knots: int) -> "ResolvedNetwork":
        """This section resolved against the vehicles, the graph and the horizon (see :class:`ResolvedNetwork`).

        Raises
        ------
        links.errors.LinksError
            Naming the field: an invalid encoding, link or MAC; an MTU that
            cannot carry the messages; a random-access MAC on a ``per_edge``
            network; a TDMA slot too short for one message plus guard and turnaround.
        """
        payload = Encoding.parse(self.encoding, "network.encoding").payload_bytes(horizon_knots)
        if self.preset is None:
            return ResolvedNetwork(dict(node_ids), self.encoding, self.key, payload, ideal=True)
        shared = self.topology == "shared_medium"
        base = resolve_link(self.preset, self.link_overrides(), path="network")
        links = {pair: base for i, j in edges for pair in ((i, j), (j, i))} if shared else self.links(edges)
        channels = [base] if shared or not links else list(links.values())  # what the MAC must serve
        wire = [self._message_wire_bytes(params, horizon_knots) for params in channels]
        config = parse_mac_config(self.mac, "network.mac")
        rules = [resolve_mac(config, params, node_ids, sizes, shared, path="network.mac")
                 for params, sizes in zip(channels, wire)]
        tdma = [rule for rule in rules if isinstance(rule, TdmaSchedule)]
        return ResolvedNetwork(dict(node_ids), self.encoding, self.key, payload, ideal=False, links=links,
                               shared_medium=base if shared else None,
                               mac=max(tdma, key=lambda rule: rule.slot_ns) if tdma else rules[0],
                               message_wire_bytes=max(wire, key=sum))

    def _message_wire_bytes(self, params: LinkParams, horizon_knots: int) -> tuple[int, ...]:
        """Wire bytes of each fragment of one negotiation message on a link with ``params``."""
        try:
            frames = frame_sizes(self.encoding, horizon_knots, params.fragment_capacity_bytes)
        except LinkError as exc:  # the link's MTU cannot carry the messages: say which field sets it
            raise LinkConfigError(f"network.mtu_bytes: {params.mtu_bytes} (frame_overhead_bytes "
                                  f"{params.frame_overhead_bytes}) cannot carry {self.encoding} messages: {exc}") from None
        return tuple(size + params.frame_overhead_bytes for size in frames)


@dataclass(frozen=True)
class ResolvedNetwork:
    """The ``network`` section resolved once, from the validated scenario: what a transport is built from.

    Made by :meth:`NetworkConfig.resolve` during validation (its errors are
    the scenario's); :meth:`ScenarioConfig.resolved_network` hands it out, and
    :func:`cosim.negotiation.transports.make_transport` consumes it.

    Attributes
    ----------
    node_ids
        Vehicle name -> network node id (also the MAVLink system id).
    encoding, key
        The payload encoding and signing key, as configured.
    payload_bytes
        Payload of one negotiation message in that encoding.
    links
        Every directed link of the graph ``(src, dst)`` by vehicle name; empty
        for the ideal in-process link (``preset: null``).
    shared_medium
        With ``topology: shared_medium``: the one channel's parameters (every
        vehicle a member); else ``None``.
    mac
        The MAC rule (:mod:`links.modem.mac`), a TDMA cycle sized for the
        largest message on the slowest link.
    message_wire_bytes
        Wire bytes of each fragment of one message (overheads included), on
        the link where it is largest; empty for the ideal link.
    ideal
        The ideal in-process link of Algorithm 1 (``preset: null``): no modem network.
    """

    node_ids: dict[str, int]
    encoding: Union[str, dict[str, Any]]
    key: str
    payload_bytes: int
    ideal: bool
    links: dict[tuple[str, str], LinkParams] = field(default_factory=dict)
    shared_medium: Optional[LinkParams] = None
    mac: MediumAccess = NoMac()
    message_wire_bytes: tuple[int, ...] = ()


class NegotiationConfig(StrictModel):
    """Which negotiation protocol the agents run (:mod:`cosim.negotiation.protocols`).

    ``paper``: Algorithm 1, ``controller.L`` rounds per control step, a send and
    a dual step every round. ``delay_tolerant``: ``rounds_per_step`` rounds;
    each agent solves every round from the prices it holds, sends by the send
    rule and steps the duals only with fresh neighbour data. The fields after
    ``protocol`` belong to ``delay_tolerant``.
    """

    protocol: Literal["paper", "delay_tolerant"] = "paper"
    rounds_per_step: Int = Field(1, ge=1, le=255, description="Rounds (solves) per control step.")
    send_period_rounds: Int = Field(1, ge=1, description="At least this many rounds between two sends of an agent.")
    send_threshold_m: Optional[Float] = Field(
        None, gt=0, allow_inf_nan=False,
        description="Event-triggered sending: send only when the plan moved this far [m] since it was last "
                    "transmitted (or keepalive_rounds passed); null sends every send_period_rounds.")
    keepalive_rounds: Optional[Int] = Field(None, ge=1, description="With send_threshold_m: send at least this often.")
    dual_step_scale: Literal["elapsed", "fixed"] = Field(
        "elapsed", description="How a dual step's kappa and gamma are scaled: by the rounds since that neighbour's data "
                               "last stepped (elapsed, at most max_dual_step_scale), or not (fixed); times dual_step_gain.")
    dual_step_gain: Float = Field(1.0, gt=0, allow_inf_nan=False, description="Factor on the scaled dual steps.")
    max_dual_step_scale: Float = Field(
        20.0, ge=1, allow_inf_nan=False,
        description="Cap of the elapsed rounds. With event-triggered sending, the step after one MAC cycle of T "
                    "rounds: every step is elapsed x min(1, this / T), elapsed capped at keepalive_rounds rounded "
                    "up to whole cycles.")
    own_plan: Literal["transmitted", "current"] = Field(
        "transmitted", description="The own side of a dual step: the plan last transmitted, or the current solution.")

    @model_validator(mode="after")
    def _fields_of_the_protocol(self) -> "NegotiationConfig":
        if self.protocol == "paper":  # (a resolved config repeats the defaults: only changed fields count)
            extra = sorted(name for name, field in type(self).model_fields.items()
                           if name != "protocol" and getattr(self, name) != field.default)
            if extra:
                raise ValueError(f"{extra} belong to protocol delay_tolerant; protocol paper uses controller.L")
        if self.keepalive_rounds is not None and self.send_threshold_m is None:
            raise ValueError("keepalive_rounds: needs send_threshold_m (without a threshold every send is periodic)")
        return self


class MetricsConfig(StrictModel):
    """Docking criterion of DESIGN section 7."""

    dock_radius_m: Float = Field(0.25, gt=0)
    dock_speed_mps: Float = Field(0.05, gt=0)
    dock_hold_s: Float = Field(1.0, ge=0)


class LimitsConfig(StrictModel):
    """What a run must keep to count as ``within_limits`` (DESIGN section 10), beside docking."""

    max_bearing_violation_deg: Float = Field(
        1.0, ge=0, allow_inf_nan=False,
        description="Largest angle [deg] a camera's target may leave its cone by (every camera, the whole run).")
    distance_tolerance_m: Float = Field(
        0.05, ge=0, allow_inf_nan=False,
        description="Margin [m] on every objects.*.keep_within bound before the distance counts as broken.")


class ScenarioConfig(StrictModel):
    """A whole closed-loop scenario."""

    name: str
    description: str = ""
    duration_s: Float = Field(60.0, gt=0)
    seed: Int = 0
    vehicles: list[VehicleConfig] = Field(min_length=1)
    objects: list[ObjectConfig] = []
    graph: GraphConfig
    controller: ControllerConfig = ControllerConfig()
    plant: PlantConfig = PlantConfig()
    network: NetworkConfig = NetworkConfig()
    negotiation: NegotiationConfig = NegotiationConfig()
    actuation: ActuationConfig = ActuationConfig()
    telemetry: Optional[TelemetryConfig] = Field(None, description="MAVLink telemetry out for a ground station (off when null).")
    metrics: MetricsConfig = MetricsConfig()
    limits: LimitsConfig = LimitsConfig()
    _resolved_network: Optional[tuple[tuple, ResolvedNetwork]] = PrivateAttr(None)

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
                if c.target in vehicles and self._tightens_cones() and self.controller.cone_margin_max_deg >= c.alpha_deg:
                    raise ValueError(
                        f"controller.cone_margin_max_deg: {self.controller.cone_margin_max_deg:g} deg would close the "
                        f"cone of vehicles.{v.name}.cameras.{c.name} (alpha_deg = {c.alpha_deg:g}); keep it below")
                if c.target in vehicles and not _adjacent(self.graph.edges, v.name, c.target):
                    raise ValueError(
                        f"vehicles.{v.name}.cameras.{c.name}.target: {c.target!r} is not a neighbour of "
                        f"{v.name!r} in graph.edges (LOS duals travel along edges)"
                    )
        starts = {v.name: v.x0 for v in self.vehicles}
        reach = self._horizon_reach_m()
        for o in self.objects:
            for name, d_max in o.keep_within.items():
                if name not in vehicles:
                    raise ValueError(f"objects.{o.name}.keep_within: unknown vehicle {name!r}")
                distance = math.dist(starts[name][:2], o.position)
                if distance > d_max + reach:
                    raise ValueError(f"vehicles.{name}.x0: starts {distance:.4g} m from {o.name}, more than one "
                                     f"horizon's reach ({reach:.3g} m at full thrust from rest) outside its "
                                     f"objects.{o.name}.keep_within.{name} = {d_max:g} m: constraint (29) would be "
                                     "infeasible over the whole horizon")
        self._check_network(vehicles)
        ratio = self.controller.dt / self.plant.step_s
        if abs(ratio - round(ratio)) > 1e-9 or round(ratio) < 1:
            raise ValueError(f"plant.step_s: {self.plant.step_s} s does not divide controller.dt = {self.controller.dt} s")
        if self.control_steps() < 1:
            raise ValueError(f"duration_s: {self.duration_s:g} s is shorter than one control period "
                             f"(controller.dt = {self.controller.dt:g} s): the run would have no step")
        return self

    def _tightens_cones(self) -> bool:
        c = self.controller
        return cone_margin_tightens(c.cone_margin_deg, c.cone_margin_deg_per_s, c.cone_margin_max_deg)

    def _horizon_reach_m(self) -> float:
        """How far a vehicle at rest can move within one horizon at full surge/sway thrust, drag ignored (an upper bound)."""
        accel = min(self.controller.tau_max[k] / self.plant.vehicle.M[k] for k in (0, 1))
        return 0.5 * accel * (self.controller.N * self.controller.dt) ** 2

    def _check_network(self, vehicles: set[str]) -> None:
        """Check the network section's fields against the scenario, then resolve it (once) and keep the result."""
        net = self.network
        _strict_link_numbers(net.link_overrides(), "network")
        for edge, values in net.edges.items():
            _strict_link_numbers(values, f"network.edges.{edge}")
        try:
            Encoding.parse(net.encoding, "network.encoding")
            mac = parse_mac_config(net.mac, "network.mac")
            if net.preset is None:
                extra = sorted(net.link_overrides()) + (["edges"] if net.edges else [])
                extra += ["mac"] if mac.kind != "none" else []
                if extra:
                    raise ValueError(f"network.preset: link parameters {extra} need a preset to apply to (e.g. ideal)")
            for edge in net.edges:
                src, arrow, dst = edge.partition("->")
                if not arrow or src not in vehicles or dst not in vehicles or not _adjacent(self.graph.edges, src, dst):
                    raise ValueError(f"network.edges: {edge!r} must be 'SRC->DST' for an edge of graph.edges")
                if net.topology == "shared_medium":
                    raise ValueError("network.edges: per-edge overrides need topology per_edge")
            self._resolved_network = (self._network_sources(), self._resolve_network())
        except LinksError as exc:
            raise ValueError(str(exc)) from None

    def _network_sources(self) -> tuple:
        """The sections the resolved network is made from (a copy with any of them replaced resolves again)."""
        return (self.network, self.vehicles, self.graph, self.controller)

    def _resolve_network(self) -> ResolvedNetwork:
        return self.network.resolve(self.vehicle_ids(), self.graph.edges, self.controller.N)

    def resolved_network(self) -> ResolvedNetwork:
        """The network section resolved against the vehicles, the graph and the horizon (during validation).

        A copy made with ``model_copy(update=...)`` that replaced one of those
        sections resolves it again (unchecked: validate a changed config instead).
        """
        cached = self._resolved_network
        sources = self._network_sources()
        if cached is None or any(held is not now for held, now in zip(cached[0], sources)):
            cached = self._resolved_network = (sources, self._resolve_network())
        return cached[1]

    def vehicle_ids(self) -> dict[str, int]:
        """Vehicle name -> its id, 1, 2, ... in scenario order: network node id and MAVLink system id."""
        return {v.name: k + 1 for k, v in enumerate(self.vehicles)}

    def control_steps(self) -> int:
        """How many control periods ``duration_s`` holds."""
        return int(round(self.duration_s / self.controller.dt))

    def run_id(self) -> str:
        """A short hash of the fully resolved config: the same config gives the same id.

        User-plant fields at their defaults are left out (:func:`~cosim.config.plant.without_unset_user_plants`).
        """
        return config_hash(without_unset_user_plants(self.model_dump(mode="json")))


def _is_number(annotation) -> bool:
    if annotation in (int, float):
        return True
    return any(_is_number(a) for a in getattr(annotation, "__args__", ()) if a is not type(None))


def _strict_link_numbers(values: dict[str, Any], where: str) -> None:
    """Link parameters given in a scenario are numbers where :class:`LinkParams` takes numbers: ``true`` is not
    1 bit/s, ``"5"`` not 5 ms (pydantic's lax mode would coerce them)."""
    for key, value in values.items():
        field = LinkParams.model_fields.get(key)
        if field is not None and _is_number(field.annotation) and isinstance(value, (bool, str)):
            raise ValueError(f"{where}.{key}: Input should be a valid number (got {value!r})")


def _adjacent(edges, a: str, b: str) -> bool:
    return any({a, b} == {i, j} for i, j in edges)


def config_hash(resolved: dict) -> str:
    """SHA-256 of canonical JSON (sorted keys), first 12 hex digits."""
    text = json.dumps(resolved, sort_keys=True, separators=(",", ":"), default=str)
    return hashlib.sha256(text.encode()).hexdigest()[:12]


# -- loading ---------------------------------------------------------------------

def shipped_scenarios() -> list[str]:
    """Names of the scenarios shipped in ``cosim/scenarios``."""
    return shipped_names(SCENARIO_PACKAGE)


def resolve_scenario_path(name_or_path: str) -> Path:
    """A path as given, or a shipped scenario by name; unknown names list the shipped ones."""
    return resolve_named_file(name_or_path, SCENARIO_PACKAGE, "scenario")


def validate_scenario(data: dict, source: str) -> ScenarioConfig:
    """Validate a scenario mapping; errors name ``source``, the field path and the problem."""
    return validate(ScenarioConfig, data, source)


def check_duration(duration_s: float | None, option: str = "--duration") -> None:
    """A duration given on the command line is a positive, finite number of seconds."""
    if duration_s is not None and not (isinstance(duration_s, (int, float)) and math.isfinite(duration_s) and duration_s > 0):
        raise ConfigError(f"{option}: must be a positive number of seconds, got {duration_s!r}")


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
    overridden: dict[str, str] = {}
    data = apply_overrides(read_yaml(path), overrides, overridden)
    check_duration(duration_s)
    if duration_s is not None:
        data["duration_s"] = duration_s
        overridden["duration_s"] = "--duration"
    return validate(ScenarioConfig, data, str(path), overridden)
