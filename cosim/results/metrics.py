"""Per-run metrics (DESIGN section 7), computed from the recorded time series.

Inputs are plain arrays keyed by the time-series column names written by
:mod:`cosim.loop.control_loop` (``v1.N``, ``v1.E``, ``v1.psi``, ``v1.u``, ... ,
``v1.tau_X``, ...), so the same code scores a run that was just made and one
read back from ``timeseries.parquet``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from controllers.los import bearing
from controllers.problem import DockingProblem


def pose(ts: dict[str, np.ndarray], name: str) -> np.ndarray:
    """(T, 3) N, E, psi of vehicle ``name``."""
    return np.stack([ts[f"{name}.N"], ts[f"{name}.E"], ts[f"{name}.psi"]], axis=1)


def positions(ts: dict[str, np.ndarray], names) -> np.ndarray:
    """(T, len(names), 2) N, E of every vehicle in ``names``, for comparing trajectories."""
    return np.stack([pose(ts, n)[:, :2] for n in names], axis=1)


def ned_velocity(ts: dict[str, np.ndarray], name: str) -> np.ndarray:
    """(T, 2) velocity in the N-E frame, J(psi) applied to (u, v)."""
    psi, u, v = ts[f"{name}.psi"], ts[f"{name}.u"], ts[f"{name}.v"]
    c, s = np.cos(psi), np.sin(psi)
    return np.stack([c * u - s * v, s * u + c * v], axis=1)


def docking_time(t: np.ndarray, distance: np.ndarray, rel_speed: np.ndarray, radius: float, speed: float, hold_s: float) -> float | None:
    """Start of the first interval, lasting at least ``hold_s``, with both criteria met.

    Returns None if the vehicles never dock within the record.
    """
    ok = (distance < radius) & (rel_speed < speed)
    start = None
    for k in range(len(t)):
        if ok[k]:
            if start is None:
                start = k
            if t[k] - t[start] >= hold_s - 1e-9:
                return float(t[start])
        else:
            start = None
    return None


def camera_bearings(ts: dict[str, np.ndarray], problem: DockingProblem) -> dict[str, np.ndarray]:
    """Bearing [rad] of every camera's target off its axis, along the record."""
    out = {}
    for cam in problem.cameras:
        observer = pose(ts, cam.vehicle)
        obj = problem.object(cam.target)
        target = np.broadcast_to(np.asarray(obj.position), observer[:, :2].shape) if obj else pose(ts, cam.target)[:, :2]
        out[cam.name] = bearing(observer, target, cam.phi_rad)
    return out


def camera_range(ts: dict[str, np.ndarray], problem: DockingProblem, cam) -> np.ndarray:
    """Distance [m] from a camera's vehicle to what it looks at, along the record."""
    observer = pose(ts, cam.vehicle)[:, :2]
    obj = problem.object(cam.target)
    target = np.asarray(obj.position) if obj else pose(ts, cam.target)[:, :2]
    return np.linalg.norm(target - observer, axis=1)


def bearing_violations_deg(ts: dict[str, np.ndarray], problem: DockingProblem, dock_radius_m: float) -> dict[str, np.ndarray]:
    """Angle [deg] by which every camera's target is outside its cone, along the record (0 inside).

    Within the dock radius the vehicles are in contact: the bearing between two
    (nearly) coincident points is meaningless and is not scored.
    """
    bearings = camera_bearings(ts, problem)
    out = {}
    for cam in problem.cameras:
        over = np.maximum(0.0, np.abs(bearings[cam.name]) - cam.alpha_rad)
        over[camera_range(ts, problem, cam) < dock_radius_m] = 0.0
        out[cam.name] = np.rad2deg(over)
    return out


def docking_distance(ts: dict[str, np.ndarray], problem: DockingProblem) -> np.ndarray:
    """Distance [m] between the docking pair (the first edge, else the first two vehicles), along the record."""
    names = problem.names
    if len(names) < 2:
        return np.full(len(ts["time_s"]), np.inf)
    a, b = problem.edges[0] if problem.edges else names[:2]
    return np.linalg.norm(pose(ts, a)[:, :2] - pose(ts, b)[:, :2], axis=1)


def stage_cost_17(ts: dict[str, np.ndarray], problem: DockingProblem) -> np.ndarray:
    """Stage cost (17) at every recorded step: Laplacian pose term + nu^T W nu + u^T R u."""
    mpc = problem.mpc
    P, W, R = (np.asarray(v, dtype=float) for v in (mpc.P, mpc.W, mpc.R))
    cost = np.zeros(len(ts["time_s"]))
    for i, j in problem.edges:
        d = pose(ts, i) - pose(ts, j)
        cost += (d**2) @ P
    for name in problem.names:
        nu = np.stack([ts[f"{name}.u"], ts[f"{name}.v"], ts[f"{name}.r"]], axis=1)
        tau = np.stack([ts[f"{name}.tau_X"], ts[f"{name}.tau_Y"], ts[f"{name}.tau_N"]], axis=1)
        cost += (nu**2) @ W + (tau**2) @ R
    return cost


def _percentile(values, q: float) -> float | None:
    values = np.asarray(values, dtype=float)
    return float(np.percentile(values, q)) if values.size else None


@dataclass(frozen=True)
class Verdict:
    """What a run is judged by: the docking criterion and the limits of ``within_limits``.

    Attributes
    ----------
    dock_radius_m, dock_speed_mps, dock_hold_s : float
        Docked: the pair within the radius, slower than the speed, for the hold time (DESIGN section 7).
    max_bearing_violation_deg, distance_tolerance_m : float
        The limits of the verdict ``within_limits`` (:func:`limit_verdict`; DESIGN section 10).
    """

    dock_radius_m: float = 0.25
    dock_speed_mps: float = 0.05
    dock_hold_s: float = 1.0
    max_bearing_violation_deg: float = 1.0
    distance_tolerance_m: float = 0.05


def compute_metrics(ts: dict[str, np.ndarray], problem: DockingProblem, verdict: Verdict,
                    solve_times_s: list[float], step_times_s: list[float]) -> dict:
    """The metrics.json figures of one run.

    Parameters
    ----------
    ts : dict of arrays
        The recorded time series (one row per control step, ``time_s`` first).
    problem : DockingProblem
        Vehicles, cameras, objects and weights of the run.
    verdict : Verdict
        The docking criterion and the limits.
    solve_times_s : list of float
        Wall time of every NLP solve (all agents).
    step_times_s : list of float
        Wall time of every control step (all agents, all rounds).
    """
    dock_radius_m = verdict.dock_radius_m
    t = np.asarray(ts["time_s"])
    names = problem.names
    dist = docking_distance(ts, problem)
    rel_speed = np.full(len(t), np.inf)
    if len(names) >= 2:
        a, b = problem.edges[0] if problem.edges else names[:2]
        rel_speed = np.linalg.norm(ned_velocity(ts, a) - ned_velocity(ts, b), axis=1)
    t_dock = docking_time(t, dist, rel_speed, dock_radius_m, verdict.dock_speed_mps, verdict.dock_hold_s)

    dt = float(np.median(np.diff(t))) if len(t) > 1 else problem.mpc.dt
    violation_deg = {}
    violation_time = {}
    broken: list[dict] = []
    for name, over in bearing_violations_deg(ts, problem, dock_radius_m).items():
        violation_deg[name] = float(over.max()) if over.size else 0.0
        violation_time[name] = float(np.count_nonzero(over > 0) * dt)
        broken += _broken_limit("bearing", name, t, over, verdict.max_bearing_violation_deg)

    target_dist = {}
    for obj in problem.objects:
        for name, d_max in obj.keep_within.items():
            d = np.linalg.norm(pose(ts, name)[:, :2] - np.asarray(obj.position), axis=1)
            target_dist[f"{name}->{obj.name}"] = float(d.max())
            broken += _broken_limit("distance", f"{name}->{obj.name}", t, d, d_max + verdict.distance_tolerance_m)

    wall = float(np.sum(step_times_s)) if step_times_s else 0.0
    solve_ms = np.asarray(solve_times_s) * 1e3
    simulated = float(t[-1] - t[0] + dt) if len(t) else 0.0
    return {
        "docked": t_dock is not None,
        "t_dock_s": t_dock,
        "final_distance_m": float(dist[-1]) if len(t) else None,
        "min_distance_m": float(dist.min()) if len(t) else None,
        "max_bearing_violation_deg": max(violation_deg.values(), default=0.0),
        "bearing_violation_deg_by_camera": violation_deg,
        "bearing_violation_time_s": violation_time,
        "max_target_distance_m": max(target_dist.values(), default=None),
        "target_distance_m_by_pair": target_dist,
        "closed_loop_cost": float(np.sum(stage_cost_17(ts, problem))),
        "solve_ms_p50": _percentile(solve_ms, 50),
        "solve_ms_p99": _percentile(solve_ms, 99),
        "step_ms_p50": _percentile(np.asarray(step_times_s) * 1e3, 50),
        "realtime_factor": simulated / wall if wall > 0 else None,
        "simulated_s": simulated,
        **limit_verdict(t_dock is not None, broken),
    }


def _broken_limit(limit: str, what: str, t: np.ndarray, values: np.ndarray, bound: float) -> list[dict]:
    """``[record]`` if ``values`` ever exceed ``bound`` (which limit, of what, by how much at worst, first when), else ``[]``."""
    over = np.flatnonzero(values > bound + 1e-12)
    if over.size == 0:
        return []
    worst = float(np.max(values))
    return [{"limit": limit, "of": what, "bound": float(bound), "worst": worst, "by": worst - float(bound),
             "first_time_s": float(t[over[0]])}]


def limit_verdict(docked: bool, violations: list[dict]) -> dict:
    """``within_limits``, ``limit_violations`` and ``failed_limit`` of a run (DESIGN section 10).

    Parameters
    ----------
    docked : bool
        Whether the run docked.
    violations : list of dict
        Every broken limit: ``limit`` (``bearing`` or ``distance``), ``of`` (the
        camera or the ``vehicle->object`` pair), ``bound``, ``worst``, ``by``
        (worst minus bound) and ``first_time_s``.

    Returns
    -------
    dict
        ``within_limits``: docked and no limit broken. ``limit_violations``: the
        violations, earliest first. ``failed_limit``: why the run is not within
        limits, in one word: the earliest broken limit (``bearing``,
        ``distance``), else ``not docked``; None when within limits.
    """
    ordered = sorted(violations, key=lambda v: (v["first_time_s"], v["limit"], v["of"]))
    failed = ordered[0]["limit"] if ordered else (None if docked else "not docked")
    return {"within_limits": bool(docked and not ordered), "limit_violations": ordered, "failed_limit": failed}


def failure_cause(metrics: dict) -> str | None:
    """What the negotiation's records say about a run that is not within limits; None when they say nothing.

    Today one cause is known: plans outside the quantised encoding's ranges
    (``messages_unencodable``), which are not sent, so the neighbour acts on
    ever older data. Over CSMA on a half-duplex modem one vehicle's cone prices
    can grow until its plans leave the range (docs/links.md): the verdict names
    the encoding, not only the limit the run broke afterwards.
    """
    if metrics.get("within_limits", True):
        return None
    unencodable = metrics.get("messages_unencodable") or 0
    if unencodable:
        return (f"{unencodable} plans outside the quantised encoding's ranges were not sent "
                f"(network.encoding; the unencodable rows of events.parquet)")
    return None
