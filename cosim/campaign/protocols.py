"""What a campaign report adds when its runs negotiated over a modem: cost against docking, data ages.

- ``pareto_wire_rate.png``: t_dock against the wire rate (bits on the air per
  second of the busier vehicle, ``wire_bits_per_s.*``), one point per run,
  coloured by a *group* axis (the modem), marked by a *hue* axis (the
  protocol); runs that did not dock sit in a strip above the plot. The line of
  each group is its Pareto front: the runs docked within limits that no other
  such run of the group beats in both wire rate and t_dock (runs that docked
  but broke a camera or distance limit are hollow).
- ``data_age.png``: the distribution (empirical CDF) of the age of the
  neighbour data every control step used (``<vehicle>.data_age_ms`` in each
  run's ``timeseries.parquet``), one panel per group, one line per hue,
  pooled over the other axes.
- a table per (group, hue): runs docked, docked within limits, median t_dock, worst bearing
  violation, median wire rate and data age (the README's "which protocol docks
  on which modem, at what wire rate").
"""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
import pandas as pd  # noqa: E402

WIRE_RATE = "wire_bits_per_s_max"


def with_wire_rate(df: pd.DataFrame) -> pd.DataFrame:
    """``df`` with :data:`WIRE_RATE`: the largest ``wire_bits_per_s.<vehicle>`` of each run (NaN without a modem)."""
    columns = [c for c in df.columns if c.startswith("wire_bits_per_s.")]
    out = df.copy()
    out[WIRE_RATE] = out[columns].astype(float).max(axis=1) if columns else np.nan
    return out


def has_link_metrics(df: pd.DataFrame) -> bool:
    """Whether the runs went over a modem (some run has a wire rate)."""
    return WIRE_RATE in df and df[WIRE_RATE].notna().any()


def pareto_front(points: list[tuple[float, float]]) -> list[tuple[float, float]]:
    """The points (cost, time) no other point beats in both, by increasing cost."""
    front: list[tuple[float, float]] = []
    for cost, time in sorted(points):
        if not front or time < front[-1][1]:
            front.append((cost, time))
    return front


def draw_pareto(path: Path, df: pd.DataFrame, group: str, hue: str | None, order) -> plt.Figure:
    """t_dock against the wire rate, a point per run, a Pareto front per ``group`` value."""
    fig, ax = plt.subplots(figsize=(10.5, 5.5), dpi=110)
    groups, hues = order(df, group), (order(df, hue) if hue else [None])
    markers = "osD^v<>pX*h"
    colours = plt.get_cmap("tab10")
    ok = df[df[WIRE_RATE].notna() & (df["status"] == "ok")]
    ceiling = float(np.nanmax(ok["t_dock_s"])) if ok["t_dock_s"].notna().any() else 60.0
    strip = ceiling * 1.12
    for gi, gv in enumerate(groups):
        sel = ok[ok[group] == gv]
        colour = colours(gi % 10)
        for hi, hv in enumerate(hues):
            part = sel if hv is None else sel[sel[hue] == hv]
            docked = part[part["success"] > 0]
            within = docked["within"] > 0 if "within" in docked else np.zeros(len(docked), bool)
            ax.scatter(docked.loc[within, WIRE_RATE], docked.loc[within, "t_dock_s"], color=colour,
                       marker=markers[hi % len(markers)], s=28, alpha=0.8, edgecolors="none")
            ax.scatter(docked.loc[~within, WIRE_RATE], docked.loc[~within, "t_dock_s"], facecolors="none",
                       edgecolors=colour, marker=markers[hi % len(markers)], s=28, alpha=0.8)
            missed = part[part["success"] <= 0]
            ax.scatter(missed[WIRE_RATE], np.full(len(missed), strip), color=colour, marker=markers[hi % len(markers)],
                       s=28, alpha=0.35, edgecolors="none")
        docked = sel[sel["within"] > 0] if "within" in sel else sel.iloc[:0]
        front = pareto_front(list(zip(docked[WIRE_RATE].astype(float), docked["t_dock_s"].astype(float))))
        if front:
            # the staircase runs on to the group's largest wire rate, so that a front of one point is a line too
            xs = [p[0] for p in front] + [max(float(sel[WIRE_RATE].max()), front[-1][0]) * 1.15]
            ys = [p[1] for p in front] + [front[-1][1]]
            ax.step(xs, ys, where="post", color=colour, lw=1.5, label=str(gv))
            ax.scatter([p[0] for p in front], [p[1] for p in front], s=70, facecolors="none", edgecolors=colour, lw=1.2)
        else:
            ax.plot([], [], color=colour, lw=1.5, label=f"{gv} (never docked within limits)")
    fronts = ax.get_legend_handles_labels()
    shapes = [ax.scatter([], [], color="grey", marker=markers[hi % len(markers)]) for hi, hv in enumerate(hues) if hv is not None]
    ax.axhline(strip * 0.97, color="grey", lw=0.5, ls=":")
    ax.text(0.01, strip * 1.005, "not docked", fontsize=8, color="grey", transform=ax.get_yaxis_transform())
    ax.set_xscale("log")
    ax.set_xlabel("wire rate of the busier vehicle [bit/s] (log)")
    ax.set_ylabel("t_dock [s]")
    ax.set_title(f"docking time against wire rate; Pareto front of the runs within limits per {group} "
                 "(hollow: docked, a limit broken)", fontsize=10)
    ax.grid(True, alpha=0.3, which="both")
    # outside: no point hidden; colours (a Pareto front each) and marker shapes in legends of their own
    first = ax.legend(*fronts, fontsize=7, loc="upper left", bbox_to_anchor=(1.01, 1.0), borderaxespad=0.0,
                      title=f"{group} (colour)", title_fontsize=7)
    if shapes:
        ax.add_artist(first)
        ax.legend(shapes, [str(hv) for hv in hues if hv is not None], fontsize=7, loc="lower left",
                  bbox_to_anchor=(1.01, 0.0), borderaxespad=0.0, title=f"{hue} (marker)", title_fontsize=7)
    fig.tight_layout()
    fig.savefig(path)
    plt.close(fig)
    return fig


def step_data_ages(directory: Path, run_ids) -> dict[str, np.ndarray]:
    """Per run id: every step's data age [ms] over its vehicles, from ``runs/<id>/timeseries.parquet``."""
    out = {}
    for run_id in run_ids:
        path = Path(directory) / "runs" / run_id / "timeseries.parquet"
        if not path.is_file():
            continue
        table = pd.read_parquet(path)
        columns = [c for c in table.columns if c.endswith(".data_age_ms")]
        if columns:
            values = table[columns].to_numpy(dtype=float).ravel()
            out[run_id] = values[np.isfinite(values)]
    return out


def draw_data_age(path: Path, df: pd.DataFrame, ages: dict[str, np.ndarray], group: str, hue: str | None, order) -> None:
    """Empirical CDFs of the per-step data age, a panel per ``group`` value, a line per ``hue`` value."""
    groups, hues = order(df, group), (order(df, hue) if hue else [None])
    cols = min(3, len(groups))
    rows = -(-len(groups) // cols)
    fig, axs = plt.subplots(rows, cols, figsize=(4.2 * cols, 3.2 * rows), dpi=110, squeeze=False)
    colours, styles = plt.get_cmap("tab10"), ("-", "--", "-.", ":")
    for ax, gv in zip(axs.flat, groups):
        for hi, hv in enumerate(hues):  # one colour per hue in every panel, also where a hue has no data
            ax.plot([], [], color=colours(hi % 10), ls=styles[hi % len(styles)], label=str(hv) if hv is not None else None)
            sel = df[(df[group] == gv) & ((df[hue] == hv) if hv is not None else True)]
            pooled = [ages[r] for r in sel["run_id"] if r in ages and ages[r].size]
            if not pooled:
                continue
            values = np.sort(np.concatenate(pooled))
            ax.step(values, np.arange(1, len(values) + 1) / len(values), where="post", color=colours(hi % 10),
                    ls=styles[hi % len(styles)])
        ax.set_xscale("log")
        ax.set_title(str(gv), fontsize=9)
        ax.set_xlabel("data age [ms] (log)")
        ax.set_ylabel("fraction of steps")
        ax.grid(True, alpha=0.3, which="both")
    for ax in list(axs.flat)[len(groups):]:
        ax.axis("off")
    if hue:
        axs.flat[0].legend(fontsize=7, title=hue, title_fontsize=7)
    fig.suptitle("age of the neighbour data each step used, from its send time", fontsize=10)
    fig.tight_layout()
    fig.savefig(path)
    plt.close(fig)


def protocol_table(df: pd.DataFrame, group: str, hue: str | None, order, fmt) -> list[str]:
    """Markdown rows per (group, hue): docked runs, t_dock, bearing, wire rate, data age."""
    head = f"| {group} | {hue or ''} | docked | docked within limits | median t_dock [s] | worst bearing violation [deg] | median wire rate [bit/s] | median data age p50 / p99 [ms] |"
    lines = ["## Protocols by modem", "", head, "|---|---|---|---|---|---|---|---|"]
    for gv in order(df, group):
        for hv in (order(df, hue) if hue else [None]):
            sel = df[(df[group] == gv) & ((df[hue] == hv) if hv is not None else True)]
            if sel.empty:
                continue
            docked = sel[sel["success"] > 0]
            age50 = sel["data_age_ms_p50"].median() if "data_age_ms_p50" in sel else None
            age99 = sel["data_age_ms_p99"].median() if "data_age_ms_p99" in sel else None
            lines.append(
                f"| {fmt(gv)} | {fmt(hv)} | {len(docked)} / {len(sel)} | {int((sel['within'] > 0).sum()) if 'within' in sel else '-'} / {len(sel)} | "
                f"{fmt(docked['t_dock_s'].median() if len(docked) else None)} | {fmt(sel['max_bearing_violation_deg'].max())} | "
                f"{fmt(sel[WIRE_RATE].median())} | {fmt(age50)} / {fmt(age99)} |")
    return lines + [""]
