"""The docking problem stated declaratively, apart from how it is solved.

In the spirit of acados and rockit: these dataclasses say *what* the vehicles,
cameras, objects, graph and MPC weights are. :mod:`controllers.ocp` turns one
vehicle's share into a local optimal control problem, a backend in
:mod:`controllers.backends` solves it, and :mod:`controllers.agent` runs the
negotiation (Algorithm 1) around it. The orchestrator builds a
:class:`DockingProblem` from the validated scenario config; nothing in this
package reads YAML.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from controllers.model import NX, VehicleParameters


@dataclass(frozen=True)
class Camera:
    """A camera with a visual cone, mounted on a vehicle.

    Parameters
    ----------
    name : str
        Unique camera name, e.g. ``"v1.A"``.
    vehicle : str
        The vehicle carrying it.
    phi_rad : float
        Mount angle relative to the vehicle's x-axis (phi_k in (13)).
    alpha_rad : float
        Half-angle of the visual cone (alpha_k in (13)).
    target : str
        What must stay inside the cone: a neighbour vehicle or a fixed object.
    """

    name: str
    vehicle: str
    phi_rad: float
    alpha_rad: float
    target: str


@dataclass(frozen=True)
class FixedObject:
    """A stationary object, e.g. O_A, that a vehicle inspects.

    Parameters
    ----------
    name : str
        Object name, used as a camera target.
    position : tuple of float
        (N, E) position [m].
    keep_within : dict
        ``{vehicle_name: d_max}``: the distance constraint (29) for that vehicle.
    """

    name: str
    position: tuple[float, float]
    keep_within: dict[str, float] = field(default_factory=dict)


@dataclass(frozen=True)
class Vehicle:
    """One vehicle: its name, initial state and rigid-body parameters."""

    name: str
    x0: tuple[float, ...]
    params: VehicleParameters = VehicleParameters()


def cone_margin_tightens(margin_deg: float, margin_deg_per_s: float, max_deg: float) -> bool:
    """Whether these cone-margin settings tighten the cones at all: some margin, and a cap above zero."""
    return (margin_deg > 0.0 or margin_deg_per_s > 0.0) and max_deg > 0.0


@dataclass(frozen=True)
class MpcSettings:
    """Horizon, weights and negotiation parameters (Table I defaults).

    Parameters
    ----------
    dt : float
        Control period and discretization step [s].
    N : int
        Prediction horizon (knots).
    L : int
        Negotiation rounds per control step (Algorithm 1).
    kappa, gamma : float
        Subgradient steps of the LOS duals (27) and of the consensus duals (28).
    P, W, R : tuple of float
        Diagonals of the pose, velocity and input weights in (17) and (21).
    dual_warm_start : {"keep", "shift"}
        Algorithm 1 line 6 keeps lambda^L as the next lambda^0 ("keep", the
        paper); "shift" also moves it one knot forward like the primal warm start.
    cone_margin_deg, cone_margin_deg_per_s, cone_margin_max_deg : float
        Constraint tightening of the inter-vehicle camera cones, as robust MPC
        does: the LOS duals (27) price the cone of half-angle ``alpha - delta``
        with ``delta = min(cone_margin_deg + cone_margin_deg_per_s * age,
        cone_margin_max_deg)`` and ``age`` [s] that of the neighbour's plan
        (control steps since it was made, times ``dt``). All zero by default:
        the cones as declared, Algorithm 1 to the bit.
    """

    dt: float = 0.05
    N: int = 30
    L: int = 15
    kappa: float = 30.0
    gamma: float = 2.0
    P: tuple[float, float, float] = (15.0, 15.0, 15.0)
    W: tuple[float, float, float] = (10.0, 10.0, 10.0)
    R: tuple[float, float, float] = (10.0, 10.0, 10.0)
    dual_warm_start: str = "keep"
    cone_margin_deg: float = 0.0
    cone_margin_deg_per_s: float = 0.0
    cone_margin_max_deg: float = 10.0

    @property
    def tightens_cones(self) -> bool:
        """Whether the camera cones are tightened by a margin (:meth:`cone_margin_rad`)."""
        return cone_margin_tightens(self.cone_margin_deg, self.cone_margin_deg_per_s, self.cone_margin_max_deg)

    def cone_margin_rad(self, age_steps: int) -> float:
        """The cone tightening [rad] for neighbour data made ``age_steps`` control steps ago."""
        age_s = max(age_steps, 0) * self.dt
        return math.radians(min(self.cone_margin_deg + self.cone_margin_deg_per_s * age_s, self.cone_margin_max_deg))


@dataclass(frozen=True)
class DockingProblem:
    """Vehicles, cameras, objects and the undirected graph of one scenario.

    ``edges`` are ordered pairs: the order is the arbitrary direction of (10)-(11)
    that decides the sign of the consensus duals mu.
    """

    vehicles: tuple[Vehicle, ...]
    edges: tuple[tuple[str, str], ...]
    cameras: tuple[Camera, ...] = ()
    objects: tuple[FixedObject, ...] = ()
    mpc: MpcSettings = MpcSettings()

    @property
    def names(self) -> tuple[str, ...]:
        return tuple(v.name for v in self.vehicles)

    def vehicle(self, name: str) -> Vehicle:
        for v in self.vehicles:
            if v.name == name:
                return v
        raise KeyError(name)

    def object(self, name: str) -> FixedObject | None:
        for o in self.objects:
            if o.name == name:
                return o
        return None

    def neighbours(self, name: str) -> tuple[str, ...]:
        """N_i of (9): every vertex joined to ``name`` by an edge, either way."""
        out = [j for (i, j) in self.edges if i == name] + [i for (i, j) in self.edges if j == name]
        return tuple(dict.fromkeys(out))

    def inter_vehicle_cameras(self) -> tuple[Camera, ...]:
        """Cameras whose target is a vehicle: these couple agents through lambda."""
        names = set(self.names)
        return tuple(c for c in self.cameras if c.target in names)

    def object_cameras(self, vehicle: str) -> tuple[Camera, ...]:
        """Cameras of ``vehicle`` that look at fixed objects: hard local constraints."""
        return tuple(c for c in self.cameras if c.vehicle == vehicle and self.object(c.target) is not None)

    def laplacian(self) -> np.ndarray:
        """Graph Laplacian L of (17), in the order of ``vehicles``."""
        idx = {n: k for k, n in enumerate(self.names)}
        lap = np.zeros((len(idx), len(idx)))
        for i, j in self.edges:
            a, b = idx[i], idx[j]
            lap[a, a] += 1
            lap[b, b] += 1
            lap[a, b] -= 1
            lap[b, a] -= 1
        return lap

    def initial_state(self, name: str) -> np.ndarray:
        x0 = np.asarray(self.vehicle(name).x0, dtype=float)
        assert x0.shape == (NX,)
        return x0
