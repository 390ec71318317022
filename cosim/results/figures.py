"""Figures of one run, drawn from the recorded time series.

* ``trajectories.png`` — the paper's Fig. 3: paths, camera cones every few
  seconds, fixed objects and their d_max circles.
* ``bearings.png`` — the paper's Fig. 2: every camera's bearing against its limits.
* ``distance.png`` — inter-vehicle distance and the dock radius.
* ``duals.png`` — max |lambda| per camera and max |mu| per edge, per agent.
* ``solve_time.png`` — wall time per control step.
"""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from controllers.problem import DockingProblem  # noqa: E402
from cosim.results.metrics import camera_bearings, pose  # noqa: E402

COLORS = ("tab:blue", "tab:orange", "tab:green", "tab:red", "tab:purple", "tab:brown", "tab:pink", "tab:gray")
CONE_EVERY_S = 5.0
CONE_LENGTH_M = 1.0
MIN_CONE_SPACING_M = 0.2


def _save(fig, path: Path) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def plot_trajectories(ts: dict, problem: DockingProblem, path: Path) -> None:
    fig, ax = plt.subplots(figsize=(6.5, 6))
    t = ts["time_s"]
    marks = np.unique(np.searchsorted(t, np.arange(t[0], t[-1] + 1e-9, CONE_EVERY_S)))
    for k, name in enumerate(problem.names):
        color = COLORS[k % len(COLORS)]
        p = pose(ts, name)
        ax.plot(p[:, 1], p[:, 0], color=color, label=name)  # x = East, y = North
        ax.plot(p[0, 1], p[0, 0], "o", color=color)
        drawn = [marks[0]] if len(marks) else []
        for m in marks[1:]:  # skip marks where the vehicle has hardly moved (after docking)
            if np.linalg.norm(p[m, :2] - p[drawn[-1], :2]) > MIN_CONE_SPACING_M:
                drawn.append(m)
        for cam in (c for c in problem.cameras if c.vehicle == name):
            for m in drawn:
                xi = p[m, 2] + cam.phi_rad
                for edge in (xi - cam.alpha_rad, xi + cam.alpha_rad):
                    ax.plot([p[m, 1], p[m, 1] + CONE_LENGTH_M * np.sin(edge)], [p[m, 0], p[m, 0] + CONE_LENGTH_M * np.cos(edge)],
                            color=color, alpha=0.35, lw=0.8)
    for obj in problem.objects:
        ax.plot(obj.position[1], obj.position[0], "k*", ms=12, label=obj.name)
        for d_max in obj.keep_within.values():
            a = np.linspace(0, 2 * np.pi, 200)
            ax.plot(obj.position[1] + d_max * np.sin(a), obj.position[0] + d_max * np.cos(a), "k--", lw=0.8)
    ax.set_xlabel("East [m]")
    ax.set_ylabel("North [m]")
    ax.set_aspect("equal")
    ax.grid(alpha=0.3)
    ax.legend(loc="best")
    ax.set_title(f"Trajectories, camera cones every {CONE_EVERY_S:g} s")
    _save(fig, path)


def plot_bearings(ts: dict, problem: DockingProblem, path: Path) -> None:
    fig, ax = plt.subplots(figsize=(7, 4))
    t = ts["time_s"]
    for k, (name, b) in enumerate(camera_bearings(ts, problem).items()):
        cam = next(c for c in problem.cameras if c.name == name)
        color = COLORS[k % len(COLORS)]
        ax.plot(t, np.rad2deg(b), color=color, label=f"{name} -> {cam.target}")
        for s in (-1, 1):
            ax.axhline(s * np.rad2deg(cam.alpha_rad), color=color, ls=":", lw=0.8)
    ax.set_xlabel("time [s]")
    ax.set_ylabel("bearing off camera axis [deg]")
    ax.grid(alpha=0.3)
    ax.legend(loc="best", fontsize=8)
    ax.set_title("Camera bearings against their half-angles")
    _save(fig, path)


def plot_distance(ts: dict, problem: DockingProblem, path: Path, dock_radius_m: float) -> None:
    fig, ax = plt.subplots(figsize=(7, 3.5))
    t = ts["time_s"]
    for i, j in problem.edges:
        d = np.linalg.norm(pose(ts, i)[:, :2] - pose(ts, j)[:, :2], axis=1)
        ax.plot(t, d, label=f"|p_{i} - p_{j}|")
    ax.axhline(dock_radius_m, color="k", ls="--", lw=0.8, label="dock radius")
    ax.set_xlabel("time [s]")
    ax.set_ylabel("distance [m]")
    ax.grid(alpha=0.3)
    ax.legend(loc="best")
    _save(fig, path)


def plot_duals(ts: dict, path: Path) -> None:
    keys = [k for k in ts if ".lambda[" in k or ".mu[" in k]
    fig, ax = plt.subplots(figsize=(7, 3.5))
    for k in keys:
        ax.plot(ts["time_s"], ts[k], label=k)
    ax.set_xlabel("time [s]")
    ax.set_ylabel("max |dual| over the horizon")
    ax.grid(alpha=0.3)
    if keys:
        ax.legend(loc="best", fontsize=7)
    ax.set_title("Dual variables (each agent's copy)")
    _save(fig, path)


def plot_solve_time(ts: dict, path: Path) -> None:
    fig, ax = plt.subplots(figsize=(7, 3.5))
    ax.plot(ts["time_s"], ts["step_ms"], lw=0.8)
    ax.set_xlabel("time [s]")
    ax.set_ylabel("wall time per control step [ms]")
    ax.set_yscale("log")
    ax.grid(alpha=0.3, which="both")
    _save(fig, path)


def plot_network(events, out: Path, node_names: dict[int, str], bin_s: float = 1.0) -> list[Path]:
    """Delivery latency histogram, drops over time by cause, wire bitrate over time per sender.

    ``events`` is the run's ``events.parquet`` table (see :data:`links.modem.events.EVENTS_SCHEMA`).
    """
    ev = {name: np.asarray(events.column(name).to_pylist(), dtype=object) for name in events.column_names}
    t = ev["time_ns"].astype(float) / 1e9
    kind = ev["event"]
    paths = [out / "latency_histogram.png", out / "losses.png", out / "bitrate.png"]

    fig, ax = plt.subplots(figsize=(6, 3.5))
    delivered = kind == "delivery"
    if delivered.any():
        ax.hist(ev["delay_ns"][delivered].astype(float) / 1e6, bins=40, color="tab:blue")
    ax.set_xlabel("delivery latency [ms]")
    ax.set_ylabel("messages")
    ax.set_title(f"{int(delivered.sum())} messages delivered")
    ax.grid(alpha=0.3)
    _save(fig, paths[0])

    edges = np.arange(0.0, (t.max() if t.size else 0.0) + bin_s, bin_s)
    fig, ax = plt.subplots(figsize=(7, 3.5))
    drops = (kind == "drop") | (kind == "rejected")
    for cause in sorted({str(c) for c in ev["cause"][drops]}):
        sel = drops & (ev["cause"].astype(str) == cause)
        counts, _ = np.histogram(t[sel], bins=edges) if edges.size > 1 else (np.zeros(0), None)
        ax.step(edges[:-1], counts, where="post", label=cause)
    ax.set_xlabel("time [s]")
    ax.set_ylabel(f"messages lost per {bin_s:g} s")
    ax.grid(alpha=0.3)
    if drops.any():
        ax.legend(loc="best")
    ax.set_title(f"{int((kind == 'drop').sum())} dropped, {int((kind == 'rejected').sum())} frames rejected")
    _save(fig, paths[1])

    fig, ax = plt.subplots(figsize=(7, 3.5))
    frames = kind == "fragment"
    for node, name in node_names.items():
        sel = frames & (ev["src"] == node)
        if edges.size > 1:
            bits, _ = np.histogram(t[sel], bins=edges, weights=8.0 * ev["wire_bytes"][sel].astype(float))
            ax.step(edges[:-1], bits / bin_s / 1e3, where="post", label=name)
    ax.set_xlabel("time [s]")
    ax.set_ylabel("wire bitrate sent [kbit/s]")
    ax.grid(alpha=0.3)
    ax.legend(loc="best")
    _save(fig, paths[2])
    return paths


def run_figures(ts: dict, problem: DockingProblem, out: Path, dock_radius_m: float, events=None,
                node_names: dict[int, str] | None = None) -> list[Path]:
    """Draw every figure of one run into ``out`` (network figures when ``events`` is given, nodes named by ``node_names``)."""
    out = Path(out)
    paths = [out / n for n in ("trajectories.png", "bearings.png", "distance.png", "duals.png", "solve_time.png")]
    plot_trajectories(ts, problem, paths[0])
    plot_bearings(ts, problem, paths[1])
    plot_distance(ts, problem, paths[2], dock_radius_m)
    plot_duals(ts, paths[3])
    plot_solve_time(ts, paths[4])
    if events is not None:
        paths += plot_network(events, out, node_names or {})
    return paths
