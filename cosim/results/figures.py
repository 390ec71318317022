"""Figures of one run, drawn from the recorded time series.

* ``trajectories.png`` — the paper's Fig. 3: paths with their start, end and the
  dock, camera cones every few seconds (each labelled with its camera and time,
  none after the dock), fixed objects and their d_max circles.
* ``bearings.png`` — the paper's Fig. 2: every camera's bearing against its limits,
  and a panel zoomed on the violations (the bearing beyond the limit, in degrees).
* ``distance.png`` — inter-vehicle distance, the dock radius and t_dock.
* ``duals.png`` — max |lambda| per camera and max |mu| per edge on separate axes,
  one line per dual when every agent's copy of it coincides.
* ``solve_time.png`` — the controller's wall time per control step against the
  control period, overruns marked.
* ``latency_histogram.png``, ``losses.png``, ``bitrate.png`` — the modem network's
  delivery latency, messages lost on the channel apart from those the transmit
  queue replaced by design, and each sender's wire rate against the modem capacity.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
from matplotlib.patches import Polygon  # noqa: E402

from controllers.problem import DockingProblem  # noqa: E402
from cosim.results.metrics import bearing_violations_deg, camera_bearings, pose  # noqa: E402

COLORS = ("tab:blue", "tab:orange", "tab:green", "tab:red", "tab:purple", "tab:brown", "tab:pink", "tab:gray")
LIMIT_COLOR = "black"
"""Limits, thresholds and reference lines: a colour no data curve (:data:`COLORS`) uses."""
CAMERA_STYLES = ("-", "--", ":", "-.")
CONE_EVERY_S = 5.0
CONE_LENGTH_M = 1.0
MIN_CONE_SPACING_M = 0.3
DOCK_CLEAR_M = 0.8
"""No cone is drawn closer than this to the dock point (they would pile up there)."""
VIOLATION_ZOOM_DEG = 0.3
"""The violation panel spans at least +-this [deg] (more to hold the worst): Fig. 2 is about violations of 0.1-1 deg."""
COPY_TOLERANCE = 1e-9
"""Relative difference under which two agents' copies of a dual count as the same."""
REPLACED = "replaced"
"""The drop cause of a message superseded in the transmit queue by a newer one of its stream (by design)."""


@dataclass(frozen=True)
class RunMarks:
    """What the figures mark beyond the time series.

    Attributes
    ----------
    t_dock_s : float or None
        Docking time [s] (metrics.json's ``t_dock_s``), None if the run did not dock.
    control_period_s : float or None
        The controller's period [s]; None: the median step of ``time_s``.
    capacity_bps : dict of str to float
        Modem capacity [bit/s] per sending vehicle (the bitrate of its links).
    duration_s : float or None
        The run's simulated length [s]: the last bin of the network figures ends there.
    """

    t_dock_s: float | None = None
    control_period_s: float | None = None
    capacity_bps: dict[str, float] = field(default_factory=dict)
    duration_s: float | None = None


def _save(fig, path: Path) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def _index_at(t: np.ndarray, time_s: float | None) -> int | None:
    if time_s is None or not len(t):
        return None
    return int(min(np.searchsorted(t, time_s), len(t) - 1))


def dock_point(ts: dict, problem: DockingProblem, t_dock_s: float | None) -> np.ndarray | None:
    """(North, East) [m] where the vehicles docked: their mean position at ``t_dock_s`` (None if they did not dock)."""
    k = _index_at(ts["time_s"], t_dock_s)
    if k is None:
        return None
    return np.mean([pose(ts, name)[k, :2] for name in problem.names], axis=0)


def cone_marks(t: np.ndarray, p: np.ndarray, dock: np.ndarray | None, k_end: int) -> list[int]:
    """Indices at which to draw a vehicle's cones: every :data:`CONE_EVERY_S` up to ``k_end``, decluttered.

    A mark is skipped where the vehicle moved less than :data:`MIN_CONE_SPACING_M`
    since the last drawn one, or lies within :data:`DOCK_CLEAR_M` of the dock.
    """
    if not len(t):
        return []
    candidates = np.unique(np.searchsorted(t, np.arange(t[0], t[k_end] + 1e-9, CONE_EVERY_S)))
    drawn: list[int] = []
    for m in candidates:
        if dock is not None and drawn and np.linalg.norm(p[m, :2] - dock) < DOCK_CLEAR_M:
            continue
        if not drawn or np.linalg.norm(p[m, :2] - p[drawn[-1], :2]) > MIN_CONE_SPACING_M:
            drawn.append(int(m))
    return drawn


def _draw_cone(ax, apex_ne, heading: float, cam, color: str, style: str) -> None:
    """One camera cone at ``apex_ne`` (East, North) with the camera's short name at its far end."""
    xi = heading + cam.phi_rad
    tips = [(apex_ne[0] + CONE_LENGTH_M * np.sin(e), apex_ne[1] + CONE_LENGTH_M * np.cos(e))
            for e in (xi - cam.alpha_rad, xi + cam.alpha_rad)]
    ax.add_patch(Polygon([apex_ne, *tips], closed=True, facecolor=color, alpha=0.07, edgecolor="none"))
    for tip in tips:
        ax.plot([apex_ne[0], tip[0]], [apex_ne[1], tip[1]], color=color, ls=style, alpha=0.55, lw=0.8)
    label_at = (apex_ne[0] + 1.05 * CONE_LENGTH_M * np.sin(xi), apex_ne[1] + 1.05 * CONE_LENGTH_M * np.cos(xi))
    ax.text(*label_at, cam.name.split(".")[-1], color=color, fontsize=6, ha="center", va="center")


def plot_trajectories(ts: dict, problem: DockingProblem, path: Path, marks: RunMarks | None = None) -> plt.Figure:
    """Fig. 3: paths, start/end/dock, labelled camera cones, fixed objects and their d_max circles."""
    marks = marks or RunMarks()
    fig, ax = plt.subplots(figsize=(8.6, 6))
    t = ts["time_s"]
    dock = dock_point(ts, problem, marks.t_dock_s)
    k_dock = _index_at(t, marks.t_dock_s)
    k_end = k_dock if k_dock is not None else len(t) - 1
    for k, name in enumerate(problem.names):
        color = COLORS[k % len(COLORS)]
        p = pose(ts, name)
        ax.plot(p[:, 1], p[:, 0], color=color, label=name)  # x = East, y = North
        ax.plot(p[0, 1], p[0, 0], "o", color=color, ms=7)
        ax.plot(p[-1, 1], p[-1, 0], "s", color=color, ms=6, mfc="white", zorder=5)
        cams = [c for c in problem.cameras if c.vehicle == name]
        for m in cone_marks(t, p, dock, k_end):
            for c, cam in enumerate(cams):
                _draw_cone(ax, (p[m, 1], p[m, 0]), p[m, 2], cam, color, CAMERA_STYLES[c % len(CAMERA_STYLES)])
            ax.annotate(f"{t[m]:.0f} s", (p[m, 1], p[m, 0]), xytext=(-4, -9), textcoords="offset points", fontsize=6,
                        color=color, ha="right")
        for c, cam in enumerate(cams):
            ax.plot([], [], color=color, ls=CAMERA_STYLES[c % len(CAMERA_STYLES)], lw=0.8,
                    label=f"cone {cam.name} -> {cam.target}")
    ax.plot([], [], "o", color="grey", label="start")
    ax.plot([], [], "s", color="grey", mfc="white", label="end")
    if dock is not None:
        ax.plot(dock[1], dock[0], "X", color=LIMIT_COLOR, ms=10, mfc="gold", label=f"dock (t_dock = {marks.t_dock_s:.1f} s)")
    for obj in problem.objects:
        ax.plot(obj.position[1], obj.position[0], "*", color=LIMIT_COLOR, ms=12, label=obj.name)
        for vehicle, d_max in obj.keep_within.items():
            a = np.linspace(0, 2 * np.pi, 200)
            ax.plot(obj.position[1] + d_max * np.sin(a), obj.position[0] + d_max * np.cos(a), "--", color=LIMIT_COLOR,
                    lw=0.8, label=f"d_max = {d_max:g} m ({vehicle} from {obj.name})")
    ax.set_xlabel("East [m]")
    ax.set_ylabel("North [m]")
    ax.set_aspect("equal")
    ax.grid(alpha=0.3)
    ax.legend(loc="upper left", bbox_to_anchor=(1.02, 1.0), fontsize=8, borderaxespad=0.0)  # outside: no path hidden
    shown = "until the dock" if dock is not None else "over the run"
    ax.set_title(f"Trajectories; camera cones every {CONE_EVERY_S:g} s {shown} (time at the apex, camera at the far end)",
                 fontsize=9)
    _save(fig, path)
    return fig


def plot_bearings(ts: dict, problem: DockingProblem, path: Path, dock_radius_m: float = 0.0) -> plt.Figure:
    """Fig. 2: bearings against their limits, and a panel zoomed on the violations (bearing beyond the limit)."""
    fig, (ax, zoom) = plt.subplots(2, 1, figsize=(7.5, 6.2), sharex=True, height_ratios=(3, 2))
    t = ts["time_s"]
    violations = bearing_violations_deg(ts, problem, dock_radius_m)
    worst = 0.0
    for k, (name, b) in enumerate(camera_bearings(ts, problem).items()):
        cam = next(c for c in problem.cameras if c.name == name)
        color = COLORS[k % len(COLORS)]
        ax.plot(t, np.rad2deg(b), color=color, label=f"{name} -> {cam.target}")
        beyond = np.abs(np.rad2deg(b)) - np.rad2deg(cam.alpha_rad)
        peak = float(np.max(violations[name])) if len(t) else 0.0
        worst = max(worst, peak)
        zoom.plot(t, beyond, color=color, label=f"{name}: worst {peak:.3g} deg")
    for i, half in enumerate(sorted({round(float(np.rad2deg(c.alpha_rad)), 9) for c in problem.cameras})):
        styles = ("--", "-.", ":")
        for s in (-1, 1):
            ax.axhline(s * half, color=LIMIT_COLOR, ls=styles[i % 3], lw=1.0, label=f"limit ±{half:g} deg" if s > 0 else None)
    zoom.axhline(0.0, color=LIMIT_COLOR, ls="--", lw=1.0, label="limit (the cone's edge)")
    high = max(VIOLATION_ZOOM_DEG, 1.3 * worst)
    zoom.axhspan(0.0, high, color="tab:red", alpha=0.06, lw=0)
    zoom.set_ylim(-high, high)
    zoom.set_ylabel("|bearing| - half-angle [deg]\n(> 0: outside the cone)", fontsize=8)
    zoom.set_title(f"zoom on the violations: worst {worst:.3g} deg (not scored within {dock_radius_m:g} m of the target)",
                   fontsize=9)
    zoom.set_xlabel("time [s]")
    ax.set_ylabel("bearing off camera axis [deg]")
    for a in (ax, zoom):
        a.grid(alpha=0.3)
        a.legend(loc="upper left", bbox_to_anchor=(1.01, 1.0), fontsize=7, borderaxespad=0.0)
    ax.set_title("Camera bearings against their half-angles", fontsize=10)
    _save(fig, path)
    return fig


def plot_distance(ts: dict, problem: DockingProblem, path: Path, dock_radius_m: float,
                  t_dock_s: float | None = None) -> plt.Figure:
    """Inter-vehicle distance per edge, the dock radius and the docking time."""
    fig, ax = plt.subplots(figsize=(7, 3.5))
    t = ts["time_s"]
    for k, (i, j) in enumerate(problem.edges):
        d = np.linalg.norm(pose(ts, i)[:, :2] - pose(ts, j)[:, :2], axis=1)
        ax.plot(t, d, color=COLORS[k % len(COLORS)], label=f"|p_{i} - p_{j}|")
    ax.axhline(dock_radius_m, color=LIMIT_COLOR, ls="--", lw=0.8, label=f"dock radius {dock_radius_m:g} m")
    if t_dock_s is not None:
        ax.axvline(t_dock_s, color=LIMIT_COLOR, ls=":", lw=1.0, label=f"t_dock = {t_dock_s:.1f} s")
    ax.set_xlabel("time [s]")
    ax.set_ylabel("distance [m]")
    ax.grid(alpha=0.3)
    ax.legend(loc="best")
    ax.set_title("Distance between the vehicles" + ("" if t_dock_s is not None else " (did not dock)"), fontsize=10)
    _save(fig, path)
    return fig


def dual_copies(ts: dict) -> dict[str, dict[str, np.ndarray]]:
    """Every recorded dual by its name (``lambda[v1.B]``, ``mu[v1-v2]``): agent -> that agent's copy."""
    out: dict[str, dict[str, np.ndarray]] = {}
    for key in ts:
        agent, _, dual = key.partition(".")
        if dual.startswith(("lambda[", "mu[")):
            out.setdefault(dual, {})[agent] = np.asarray(ts[key], dtype=float)
    return out


def copies_coincide(copies: dict[str, np.ndarray]) -> bool:
    """Whether every agent's copy of one dual is the same series (to :data:`COPY_TOLERANCE`, relative)."""
    series = list(copies.values())
    scale = max(1.0, *(float(np.max(np.abs(s))) if s.size else 0.0 for s in series))
    return all(np.allclose(s, series[0], rtol=0.0, atol=COPY_TOLERANCE * scale, equal_nan=True) for s in series[1:])


def plot_duals(ts: dict, path: Path) -> plt.Figure:
    """lambda (per camera) and mu (per edge) on separate axes; one line per dual where the agents' copies coincide."""
    fig, axs = plt.subplots(2, 1, figsize=(7.5, 5.6), sharex=True)
    t = ts["time_s"]
    units = {"lambda": "max |lambda| over the horizon\n[cost per m]", "mu": "max |mu| over the horizon\n[cost per m or rad]"}
    notes = []
    for ax, family in zip(axs, ("lambda", "mu")):
        duals = {d: c for d, c in dual_copies(ts).items() if d.startswith(family + "[")}
        for k, (dual, copies) in enumerate(duals.items()):
            color = COLORS[k % len(COLORS)]
            if copies_coincide(copies):
                ax.plot(t, next(iter(copies.values())), color=color, label=f"{dual}: {', '.join(copies)} copies coincide")
                continue
            notes.append(dual)
            for a, (agent, series) in enumerate(copies.items()):
                ax.plot(t, series, color=color, ls=CAMERA_STYLES[a % len(CAMERA_STYLES)], label=f"{dual}, {agent}'s copy")
        ax.set_ylabel(units[family], fontsize=8)
        ax.grid(alpha=0.3)
        if duals:
            ax.legend(loc="upper left", bbox_to_anchor=(1.01, 1.0), fontsize=7, borderaxespad=0.0)
        else:
            ax.text(0.5, 0.5, f"no {family} recorded (centralized, or no such constraint)", ha="center", va="center",
                    transform=ax.transAxes, fontsize=9, color="grey")
    axs[-1].set_xlabel("time [s]")
    said = f"the agents' copies differ for {len(notes)} of them" if notes else "every agent's copies coincide"
    axs[0].set_title(f"Dual variables ({said})", fontsize=10)
    _save(fig, path)
    return fig


def plot_solve_time(ts: dict, path: Path, control_period_s: float | None = None) -> plt.Figure:
    """The controller's wall time per control step against the control period; overruns marked."""
    t, step_ms = ts["time_s"], np.asarray(ts["step_ms"], dtype=float)
    if control_period_s is None:
        control_period_s = float(np.median(np.diff(t))) if len(t) > 1 else None
    fig, ax = plt.subplots(figsize=(7.5, 3.8))
    ax.plot(t, step_ms, lw=0.8, color=COLORS[0], label="wall time of the step")
    over = np.zeros(len(t), dtype=bool)
    if control_period_s is not None:
        period_ms = control_period_s * 1e3
        over = step_ms > period_ms
        ax.axhline(period_ms, color=LIMIT_COLOR, ls="--", lw=1.0, label=f"control period {period_ms:g} ms")
        ax.plot(t[over], step_ms[over], "x", color="tab:red", ms=5, label=f"overrun ({int(over.sum())} of {len(t)} steps)")
    ax.set_xlabel("time [s]")
    ax.set_ylabel("wall time per control step [ms]")
    ax.set_yscale("log")
    ax.grid(alpha=0.3, which="both")
    ax.legend(loc="upper left", bbox_to_anchor=(1.01, 1.0), fontsize=7, borderaxespad=0.0)
    ax.set_title("Controller wall time per control step (every agent's negotiation rounds)", fontsize=10)
    _save(fig, path)
    return fig


def _bins(t: np.ndarray, bin_s: float, duration_s: float | None) -> np.ndarray:
    """Bin edges from 0 to the end of the run (``duration_s``, else the last event).

    A last partial bin is kept only if at least half a bin long, so that no
    short bin at the end reads as a burst or a gap.
    """
    end = duration_s if duration_s is not None else (float(t.max()) if t.size else 0.0)
    edges = np.arange(0.0, end + 1e-12, bin_s)
    if edges.size == 0 or end - edges[-1] >= 0.5 * bin_s:
        edges = np.append(edges, end)
    return edges


def binned(t: np.ndarray, edges: np.ndarray, weights: np.ndarray | None = None) -> np.ndarray:
    """Sum of ``weights`` (counts without) per half-open bin ``[edges[i], edges[i+1])``.

    Unlike :func:`numpy.histogram`, whose last bin is closed, an event at the
    run's end time falls outside: the last bin holds no more than its length.
    """
    index = np.searchsorted(edges, t, side="right") - 1
    keep = (index >= 0) & (index < edges.size - 1)
    w = np.ones(len(t)) if weights is None else np.asarray(weights, dtype=float)
    return np.bincount(index[keep], weights=w[keep], minlength=max(edges.size - 1, 0))


def _events(events) -> dict[str, np.ndarray]:
    return {name: np.asarray(events.column(name).to_pylist(), dtype=object) for name in events.column_names}


def plot_latency(ev: dict, path: Path) -> plt.Figure:
    """Histogram of the delivery latency [ms]."""
    fig, ax = plt.subplots(figsize=(6, 3.5))
    delivered = ev["event"] == "delivery"
    if delivered.any():
        ax.hist(ev["delay_ns"][delivered].astype(float) / 1e6, bins=40, color="tab:blue")
    ax.set_xlabel("delivery latency [ms]")
    ax.set_ylabel("messages")
    ax.set_title(f"{int(delivered.sum())} messages delivered")
    ax.grid(alpha=0.3)
    _save(fig, path)
    return fig


def plot_losses(ev: dict, path: Path, edges: np.ndarray) -> plt.Figure:
    """Messages lost on the channel (and frames rejected), apart from those the queue replaced by design."""
    t, kind, cause = ev["time_ns"].astype(float) / 1e9, ev["event"], ev["cause"].astype(str)
    dropped = kind == "drop"
    lost = (dropped & (cause != REPLACED)) | (kind == "rejected")
    replaced = dropped & (cause == REPLACED)
    fig, (ax, ax_r) = plt.subplots(2, 1, figsize=(7.5, 5.2), sharex=True)
    per = f"per {np.diff(edges)[0]:g} s" if edges.size > 1 else ""
    for k, c in enumerate(sorted(set(cause[lost]))):
        sel = lost & (cause == c)
        ax.stairs(binned(t[sel], edges), edges, color=COLORS[k % len(COLORS)],
                  label=f"{c} ({int(sel.sum())})" if c != "None" else f"frames rejected ({int(sel.sum())})")
    ax.set_title(f"{int(lost.sum())} messages lost on the channel or not sent", fontsize=10)
    ax.set_ylabel(f"messages lost\n{per}", fontsize=8)
    if not lost.any():
        ax.text(0.5, 0.5, "no message lost", ha="center", va="center", transform=ax.transAxes, color="grey")
    ax_r.stairs(binned(t[replaced], edges), edges, color="tab:gray", label=f"replaced ({int(replaced.sum())})")
    ax_r.set_title(f"{int(replaced.sum())} superseded in the transmit queue by a newer message of their stream (by design,"
                   " not a loss)", fontsize=9)
    ax_r.set_ylabel(f"messages replaced\n{per}", fontsize=8)
    ax_r.set_xlabel("time [s]")
    for a in (ax, ax_r):
        a.grid(alpha=0.3)
        a.set_ylim(bottom=0.0, top=max(1.0, a.get_ylim()[1]))
        if a.get_legend_handles_labels()[0]:
            a.legend(loc="upper left", bbox_to_anchor=(1.01, 1.0), fontsize=7, borderaxespad=0.0)
    _save(fig, path)
    return fig


def plot_bitrate(ev: dict, path: Path, node_names: dict[int, str], edges: np.ndarray,
                 capacity_bps: dict[str, float] | None = None) -> plt.Figure:
    """Each sender's wire rate in its own panel (none hides another), against its modem's capacity."""
    t = ev["time_ns"].astype(float) / 1e9
    frames = ev["event"] == "fragment"
    senders = list(node_names.items()) or [(None, "no sender")]
    fig, axs = plt.subplots(len(senders), 1, figsize=(7.5, 1.2 + 1.9 * len(senders)), sharex=True, sharey=True,
                            squeeze=False)
    widths = np.diff(edges)
    for ax, (k, (node, name)) in zip(axs[:, 0], enumerate(senders)):
        sel = frames & (ev["src"] == node)
        if edges.size > 1:
            bits = binned(t[sel], edges, 8.0 * ev["wire_bytes"][sel].astype(float))
            rate = bits / widths / 1e3
            ax.stairs(rate, edges, color=COLORS[k % len(COLORS)], lw=1.5,
                      label=f"{name} sent (mean {bits.sum() / max(edges[-1], 1e-12) / 1e3:.3g} kbit/s)")
        capacity = (capacity_bps or {}).get(name)
        if capacity is not None and np.isfinite(capacity):
            ax.axhline(capacity / 1e3, color=LIMIT_COLOR, ls="--", lw=1.0, label=f"modem capacity {capacity / 1e3:.3g} kbit/s")
        ax.set_ylabel(f"{name}\nwire rate [kbit/s]", fontsize=8)
        ax.set_ylim(bottom=0.0)
        ax.grid(alpha=0.3)
        ax.legend(loc="upper left", bbox_to_anchor=(1.01, 1.0), fontsize=7, borderaxespad=0.0)
    axs[-1, 0].set_xlabel("time [s]")
    axs[0, 0].set_title(f"Wire bitrate sent per vehicle, per {widths[0] if widths.size else 0:g} s bin", fontsize=10)
    _save(fig, path)
    return fig


def plot_network(events, out: Path, node_names: dict[int, str], bin_s: float = 1.0,
                 marks: RunMarks | None = None) -> list[Path]:
    """Delivery latency histogram, losses over time by cause, wire bitrate over time per sender.

    ``events`` is the run's ``events.parquet`` table (see :data:`links.modem.events.EVENTS_SCHEMA`).
    """
    marks = marks or RunMarks()
    ev = _events(events)
    edges = _bins(ev["time_ns"].astype(float) / 1e9, bin_s, marks.duration_s)
    paths = [out / "latency_histogram.png", out / "losses.png", out / "bitrate.png"]
    plot_latency(ev, paths[0])
    plot_losses(ev, paths[1], edges)
    plot_bitrate(ev, paths[2], node_names, edges, marks.capacity_bps)
    return paths


def run_figures(ts: dict, problem: DockingProblem, out: Path, dock_radius_m: float, events=None,
                node_names: dict[int, str] | None = None, marks: RunMarks | None = None) -> list[Path]:
    """Draw every figure of one run into ``out``.

    Network figures when ``events`` is given, nodes named by ``node_names``;
    ``marks`` adds t_dock, the control period and the modem capacity.
    """
    out = Path(out)
    marks = marks or RunMarks()
    paths = [out / n for n in ("trajectories.png", "bearings.png", "distance.png", "duals.png", "solve_time.png")]
    plot_trajectories(ts, problem, paths[0], marks)
    plot_bearings(ts, problem, paths[1], dock_radius_m)
    plot_distance(ts, problem, paths[2], dock_radius_m, marks.t_dock_s)
    plot_duals(ts, paths[3])
    plot_solve_time(ts, paths[4], marks.control_period_s)
    if events is not None:
        paths += plot_network(events, out, node_names or {}, marks=marks)
    return paths
