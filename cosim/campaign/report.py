"""``cosim report DIR``: a campaign's runs.parquet -> DIR/report.md and DIR/figures/*.png.

Figures (PNG, matplotlib Agg):

- ``heatmap_success.png``, ``heatmap_t_dock.png``, ``heatmap_bearing.png``: docking
  success rate, median ``t_dock_s`` (docked runs only) and the worst
  ``max_bearing_violation_deg`` over two axes (``x``, ``y``), aggregated over
  every other axis (seeds, ...);
- ``lines_<metric>.png``: success rate, median t_dock, worst bearing violation and
  median final distance against a third axis (``line``, e.g. a latency), one
  line per value of ``x``.

The report also has a per-axis summary, the worst cases (failed first, then not
docked, then the largest bearing violation and final distance) and every failed
run's error. Runs that negotiated over a modem add the figures and the table of
:mod:`cosim.campaign.protocols` (t_dock against wire rate with Pareto fronts,
data-age distributions, protocols by modem), grouped by the heatmaps' axes.
"""

from __future__ import annotations

import math
from pathlib import Path

import matplotlib
import matplotlib.ticker

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from cosim.campaign.protocols import (  # noqa: E402
    draw_data_age,
    draw_pareto,
    has_link_metrics,
    protocol_table,
    step_data_ages,
    with_wire_rate,
)
from cosim.campaign.report_input import report_manifest  # noqa: E402
from cosim.campaign.store import RUNS_TABLE, read_runs  # noqa: E402
from cosim.errors import ConfigError  # noqa: E402
from cosim.results.files import write_text_atomic  # noqa: E402

FIGURES = "figures"


def _order(df, column: str, axes: dict[str, list]) -> list:
    """An axis's values in campaign order (then any others, sorted)."""
    present = list(dict.fromkeys(df[column].dropna().tolist()))
    ordered = [v for v in axes.get(column, []) if v in present]
    rest = [v for v in present if v not in ordered]
    try:
        rest = sorted(rest)
    except TypeError:
        pass
    return ordered + rest


def _fmt(value) -> str:
    if value is None or (isinstance(value, float) and math.isnan(value)):
        return "-"
    if isinstance(value, (bool, np.bool_)):
        return "yes" if value else "no"
    if isinstance(value, (float, np.floating)):
        return f"{value:.4g}"
    return str(value).replace("|", "\\|")


def _prepare(df):
    df = df.copy()
    ok = df["status"] == "ok"
    docked = df["docked"] if "docked" in df else None
    df["success"] = (docked.fillna(False).astype(bool) & ok).astype(float) if docked is not None else 0.0
    within = df["within_limits"] if "within_limits" in df else None
    df["within"] = (within.fillna(False).astype(bool) & ok).astype(float) if within is not None else 0.0
    for col in ("t_dock_s", "max_bearing_violation_deg", "final_distance_m"):
        if col not in df:
            df[col] = np.nan
        df[col] = df[col].astype(float)
    return df


AGGREGATES = (
    # (file stem, column, how, title, colour map)
    ("success", "success", "mean", "docking success rate", "RdYlGn"),
    ("within", "within", "mean", "docked within limits, rate", "RdYlGn"),
    ("t_dock", "t_dock_s", "median", "median t_dock [s] (docked runs)", "viridis_r"),
    ("bearing", "max_bearing_violation_deg", "max", "worst max bearing violation [deg]", "magma_r"),
)


def _grid(df, x: str, y: str | None, column: str, how: str, axes: dict) -> tuple[np.ndarray, list, list]:
    xs = _order(df, x, axes)
    ys = _order(df, y, axes) if y else [None]
    data = np.full((len(ys), len(xs)), np.nan)
    for i, yv in enumerate(ys):
        for j, xv in enumerate(xs):
            sel = df[df[x] == xv] if y is None else df[(df[x] == xv) & (df[y] == yv)]
            values = sel[column].dropna()
            if column == "t_dock_s":
                values = sel.loc[sel["success"] > 0, column].dropna()
            if len(values):
                data[i, j] = getattr(values, how)()
    return data, xs, ys


def _heatmap(path: Path, data: np.ndarray, ticks: tuple[list, list], labels: tuple[str, str | None], title: str, cmap: str,
             vrange=None, column: str | None = None) -> plt.Figure:
    """``data`` as a heatmap with ``ticks`` = (xs, ys) and axis ``labels`` = (x, y)."""
    (xs, ys), (x, y) = ticks, labels
    fig, ax = plt.subplots(figsize=(max(4.8, 1.6 + 1.1 * len(xs)), 1.6 + 0.6 * len(ys)), dpi=110)
    masked = np.ma.masked_invalid(data)
    vmin, vmax = vrange if vrange else (None, None)
    finite = data[np.isfinite(data)]
    if not finite.size:
        title += "\n(" + EMPTY_WHY.get(column, "no run recorded this metric") + ")"
    elif vrange is None and np.ptp(finite) <= 1e-9 * max(1.0, abs(float(finite.max()))):
        vmin, vmax = min(0.0, float(finite.min())), max(0.0, float(finite.max())) + max(1.0, abs(float(finite.max())))
    im = ax.imshow(masked, cmap=cmap, aspect="auto", vmin=vmin, vmax=vmax)
    ax.set_xticks(range(len(xs)), [str(v) for v in xs], rotation=30, ha="right")
    ax.set_yticks(range(len(ys)), [str(v) if v is not None else "" for v in ys])
    ax.set_xlabel(axis_title(x), fontsize=8)
    if y:
        ax.set_ylabel(axis_title(y, sep="\n"), fontsize=8)
    for i in range(data.shape[0]):
        for j in range(data.shape[1]):
            ax.text(j, i, "n/a" if np.isnan(data[i, j]) else f"{data[i, j]:.3g}", ha="center", va="center", fontsize=8,
                    color="black", bbox={"facecolor": "white", "alpha": 0.6, "pad": 1, "edgecolor": "none"})
    ax.set_title(title, fontsize=10)
    if finite.size:
        fig.colorbar(im, ax=ax)
    fig.tight_layout()
    fig.savefig(path)
    plt.close(fig)
    return fig


AXIS_MEANING = {
    "controller.L": "negotiation rounds per step",
    "controller.N": "horizon [knots]",
    "controller.dt": "control period [s]",
    "plant.vehicle.current_ne": "water current (North, East) [m/s]",
    "network.preset": "modem preset",
    "network.loss": "message loss",
    "network.latency_ms": "latency [ms]",
    "network.bitrate_bps": "bitrate [bit/s]",
    "mean_delivery_latency_ms": "measured delivery latency [ms]",
    "seed": "random seed",
}
"""What a swept path means, with its unit: figure axes and legends name both (a label such as '0.05 N' alone reads as newtons)."""


def axis_title(path: str | None, sep: str = ": ") -> str | None:
    """``path`` with its meaning and unit where known, e.g. ``plant.vehicle.current_ne: water current (North, East) [m/s]``."""
    if path is None or path not in AXIS_MEANING:
        return path
    return f"{path}{sep}{AXIS_MEANING[path]}"


EMPTY_WHY = {
    "t_dock_s": "no run docked: no t_dock to show",
    "max_bearing_violation_deg=0": "every point is 0: no run left a cone",
}
"""Why a panel is empty (``column``), or all zero (``column=0``)."""


def frame_panel(ax, column: str) -> None:
    """Fix the y axis of a line panel so that it cannot mislead.

    No values at all: the panel says why. The success rate spans 0-100 %. A
    panel whose values are all the same (e.g. no bearing violation in any run)
    is not autoscaled around that value: it spans from 0 and says so.
    """
    ys = np.concatenate([np.asarray(line.get_ydata(), dtype=float) for line in ax.lines] or [np.zeros(0)])
    ys = ys[np.isfinite(ys)]
    if column == "success":
        ax.set_ylim(-0.05, 1.05)
        ax.yaxis.set_major_formatter(matplotlib.ticker.PercentFormatter(1.0))
    if not ys.size:
        ax.set_ylim(0.0, 1.0)
        ax.set_yticks([])
        ax.text(0.5, 0.5, EMPTY_WHY.get(column, "no run recorded this metric"), ha="center", va="center",
                transform=ax.transAxes, fontsize=9, color="grey")
        return
    low, high = float(ys.min()), float(ys.max())
    if column != "success" and high - low <= 1e-9 * max(1.0, abs(high)):
        top = max(0.0, high) + max(1.0, abs(high))
        ax.set_ylim(min(0.0, low) - 0.05 * top, top)
        ax.text(0.5, 0.9, EMPTY_WHY.get(f"{column}=0", "") if high == 0 and f"{column}=0" in EMPTY_WHY
                else f"every point is {high:.4g}", ha="center", va="top", transform=ax.transAxes, fontsize=8, color="grey")
    elif column != "success":
        ax.ticklabel_format(axis="y", useOffset=False)


LINES = (
    ("success", "success", "mean", "docking success rate"),
    ("t_dock", "t_dock_s", "median", "median t_dock [s]"),
    ("bearing", "max_bearing_violation_deg", "max", "worst bearing violation [deg]"),
    ("final_distance", "final_distance_m", "median", "median final distance [m]"),
)


def _lines(path: Path, df, line: str, hue: str | None, group: str | None, axes: dict) -> plt.Figure:
    """Four panels against ``line``, one line per ``hue`` value.

    ``line`` is a swept axis (one point per value), or a measured column such as
    ``mean_delivery_latency_ms``: then one point per value of ``group`` (e.g. the
    modem preset) at the median of the measured column.
    """
    measured = line not in axes and np.issubdtype(df[line].dtype, np.number)
    fig, axs = plt.subplots(2, 2, figsize=(10, 6.5), dpi=110)
    hues = _order(df, hue, axes) if hue else [None]
    for ax, (_, column, how, title) in zip(axs.flat, LINES):
        for hv in hues:
            sel = df if hv is None else df[df[hue] == hv]
            label = str(hv) if hv is not None else None
            if measured:
                groups = _order(sel, group, axes) if group else [None]
                points = []
                for gv in groups:
                    g = sel if gv is None else sel[sel[group] == gv]
                    xs = g[line].dropna()
                    values = (g.loc[g["success"] > 0, column] if column == "t_dock_s" else g[column]).dropna()
                    if len(xs):
                        points.append((float(xs.median()), getattr(values, how)() if len(values) else np.nan, gv))
                points.sort(key=lambda p: p[0])
                ax.plot([p[0] for p in points], [p[1] for p in points], marker="o", label=label)
                if hv == hues[0] and group:
                    for px, py, gv in points:
                        if not np.isnan(py):
                            ax.annotate(str(gv), (px, py), fontsize=7, alpha=0.7, xytext=(3, 3), textcoords="offset points")
                ax.set_xscale("symlog", linthresh=1.0)
            else:
                xs = _order(df, line, axes)
                ys = []
                for xv in xs:
                    g = sel[sel[line] == xv]
                    values = (g.loc[g["success"] > 0, column] if column == "t_dock_s" else g[column]).dropna()
                    ys.append(getattr(values, how)() if len(values) else np.nan)
                ax.plot(range(len(xs)), ys, marker="o", label=label)
                ax.set_xticks(range(len(xs)), [str(v) for v in xs], rotation=20, ha="right")
        ax.set_title(title, fontsize=10)
        ax.set_xlabel(axis_title(line) + (f" (median per {group})" if measured and group else ""), fontsize=8)
        ax.grid(True, alpha=0.3)
        frame_panel(ax, column)
    if hue:
        axs.flat[0].legend(title=axis_title(hue), fontsize=8, title_fontsize=8)
    fig.tight_layout()
    fig.savefig(path)
    plt.close(fig)
    return fig


def _pick_line(df, axes: dict, used: set[str]) -> str | None:
    candidates = [a for a in axes if a not in used]
    for a in candidates:
        if "latency" in a:
            return a
    if "mean_delivery_latency_ms" in df and df["mean_delivery_latency_ms"].fillna(0).astype(float).abs().sum() > 0:
        return "mean_delivery_latency_ms"
    return candidates[0] if candidates else None


def write_report(directory: Path, x: str | None = None, y: str | None = None, line: str | None = None, worst: int = 10) -> Path:
    """Write ``directory/report.md`` and its figures; return the report's path."""
    directory = Path(directory)
    df = read_runs(directory)
    manifest = report_manifest(directory, df)  # (checked: a bad campaign.json is a one-line error)
    if df.empty:
        raise ConfigError(f"{directory}: runs.parquet has no runs yet")
    axes: dict[str, list] = {a: v for a, v in manifest.get("axes", {}).items() if a in df.columns}
    x, y, line = _choose_axes(df, axes, directory, x, y, line)
    df = with_wire_rate(_prepare(df))
    figures = _draw_figures(df, axes, directory / FIGURES, x, y, line)
    order = lambda frame, column: _order(frame, column, axes)  # noqa: E731
    link_lines: list[str] = []
    if has_link_metrics(df):
        draw_pareto(directory / FIGURES / "pareto_wire_rate.png", df, x, y, order)
        figures.append((f"t_dock against wire rate, a Pareto front per {x}", "pareto_wire_rate.png"))
        ages = step_data_ages(directory, df["run_id"])
        if ages:
            draw_data_age(directory / FIGURES / "data_age.png", df, ages, x, y, order)
            figures.append((f"data age distribution per {x}", "data_age.png"))
        link_lines = protocol_table(df, x, y, order, _fmt)
    lines = _summary_lines(df, manifest, axes, directory, x, y)
    lines += link_lines + ["## Figures", ""]
    for title, name in figures:
        lines += [f"### {title}", "", f"![{title}]({FIGURES}/{name})", ""]
    lines += _axis_lines(df, axes) + _worst_lines(df, list(axes), worst) + _failed_lines(df, list(axes))
    lines += ["Each run's own files: `runs/<run id>/` (metrics.json, timeseries.parquet, figures/).", ""]
    path = directory / "report.md"
    write_text_atomic(path, "\n".join(lines))
    return path


def _choose_axes(df, axes: dict, directory: Path, x, y, line) -> tuple[str, str | None, str]:
    """The heatmaps' x and y axes and the line plot's abscissa: as asked, or the varying axes."""
    names = list(axes)
    for option, value in (("--x", x), ("--y", y), ("--line", line)):
        if value is not None and value not in df.columns:
            raise ConfigError(f"report {option}: {value!r} is not a column of runs.parquet; swept axes: {', '.join(names)}")
    varying = [a for a in names if df[a].nunique(dropna=False) > 1] or names
    x = x or (varying[0] if varying else None)
    if x is None:
        raise ConfigError(f"{directory}: the campaign has no swept axis to plot")
    y = y or next((a for a in varying if a != x), None)
    return x, y, line or _pick_line(df, axes, {x, y}) or x


def _draw_figures(df, axes: dict, fig_dir: Path, x: str, y: str | None, line: str) -> list[tuple[str, str]]:
    """The heatmaps and the line plot; (title, file name) of each."""
    fig_dir.mkdir(parents=True, exist_ok=True)
    figures: list[tuple[str, str]] = []
    for stem, column, how, title, cmap in AGGREGATES:
        data, xs, ys = _grid(df, x, y, column, how, axes)
        path = fig_dir / f"heatmap_{stem}.png"
        _heatmap(path, data, (xs, ys), (x, y), title, cmap, (0.0, 1.0) if stem in ("success", "within") else None, column)
        figures.append((title, path.name))
    measured = line not in axes
    hue = (y if measured else (x if line != x else y))
    group = x if measured else None
    _lines(fig_dir / "lines.png", df, line, hue, group, axes)
    figures.append((f"against {line}" + (f" (a point per {group})" if group else "") + (f", one line per {hue}" if hue else ""),
                    "lines.png"))
    return figures


def _summary_lines(df, manifest: dict, axes: dict, directory: Path, x: str, y: str | None) -> list[str]:
    n = len(df)
    ok = int((df["status"] == "ok").sum())
    docked = int(df["success"].sum())
    within = int(df["within"].sum())
    expected = len(manifest.get("cases", []))
    lines = [f"# Campaign report: {manifest.get('name', directory.name)}", ""]
    if manifest.get("description"):
        lines += [manifest["description"], ""]
    source = str(manifest.get("source", "?"))
    if "cosim/campaigns/" in source:  # a shipped campaign: the path inside the project
        source = "cosim/campaigns/" + source.rsplit("cosim/campaigns/", 1)[1]
    lines += [
        f"- base scenario: `{Path(manifest.get('base', '?')).name}`; campaign file: `{source}`",
        f"- runs: {n} of {expected} finished; {ok} ok, {n - ok} failed; docked: {docked} ({docked / n:.0%}); "
        f"docked within limits: {within} ({within / n:.0%})",
        failed_limit_line(df),
        "- swept axes: " + ", ".join(f"`{a}` ({len(v)} values)" for a, v in axes.items()),
        f"- heatmaps over `{x}`" + (f" x `{y}`" if y else "") + "; each cell aggregates the runs of every other axis",
        "",
    ]
    on_disk = manifest.get("finished_on_disk", 0)
    if on_disk > n:
        lines += [f"> {on_disk} runs are finished on disk (runs/<id>/metrics.json) but only {n} are in {RUNS_TABLE}: "
                  f"`cosim campaign ... --resume --out {directory}` adds the missing rows.", ""]
    if max(n, on_disk) < expected:
        lines += [f"> {expected - max(n, on_disk)} runs have not finished: continue with "
                  f"`cosim campaign ... --resume --out {directory}`.", ""]
    return lines


def failed_limit_line(df) -> str:
    """Which limit kept the runs that are not within limits out, most often first (from ``failed_limit``)."""
    if "failed_limit" not in df:
        return "- limits: these runs predate the verdict `within_limits` (no `failed_limit` recorded)"
    ok = df["status"] == "ok"
    reasons = df.loc[ok & (df["within"] <= 0), "failed_limit"].fillna("not docked").value_counts()
    if reasons.empty:
        return "- every finished run docked within limits"
    counts = ", ".join(f"{name} {count}" for name, count in reasons.items())
    line = f"- not within limits, by the limit broken first: {counts} (most often: {reasons.index[0]})"
    if "messages_unencodable" in df:
        unsent = int((ok & (df["within"] <= 0) & (df["messages_unencodable"].fillna(0) > 0)).sum())
        if unsent:
            line += (f"; in {unsent} of them plans left the quantised encoding's ranges and were not sent "
                     "(`failure_cause` of their metrics.json)")
    return line


def _axis_lines(df, axes: dict) -> list[str]:
    lines = ["## By axis", ""]
    for a in axes:
        lines += [f"### `{a}`", "", "| value | runs | success rate | within limits | median t_dock [s] | worst bearing violation [deg] | median final distance [m] | failed |",
                  "|---|---|---|---|---|---|---|---|"]
        for v in _order(df, a, axes):
            sel = df[df[a] == v]
            t = sel.loc[sel["success"] > 0, "t_dock_s"].dropna()
            lines.append(
                f"| {_fmt(v)} | {len(sel)} | {sel['success'].mean():.0%} | {sel['within'].mean():.0%} | {_fmt(t.median() if len(t) else None)} | "
                f"{_fmt(sel['max_bearing_violation_deg'].max())} | {_fmt(sel['final_distance_m'].median())} | {int((sel['status'] != 'ok').sum())} |")
        lines.append("")
    return lines


def _worst_lines(df, names: list[str], worst: int) -> list[str]:
    ranked = df.assign(_failed=(df["status"] != "ok").astype(int), _undocked=(df["success"] <= 0).astype(int))
    ranked = ranked.sort_values(["_failed", "_undocked", "max_bearing_violation_deg", "final_distance_m"],
                                ascending=[False, False, False, False], na_position="last").head(worst)
    metric_cols = [c for c in ("docked", "within_limits", "failed_limit", "t_dock_s", "final_distance_m", "max_bearing_violation_deg", "max_target_distance_m",
                               "stale_rounds", "messages_dropped") if c in ranked]
    header = ["run id", *names, "status", *metric_cols]
    lines = [f"## Worst {len(ranked)} cases", "", "| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    for _, row in ranked.iterrows():
        cells = [f"`{row['run_id']}`", *(_fmt(row[a]) for a in names), _fmt(row["status"]), *(_fmt(row[c]) for c in metric_cols)]
        lines.append("| " + " | ".join(cells) + " |")
    return lines + [""]


def _failed_lines(df, names: list[str]) -> list[str]:
    failed = df[df["status"] != "ok"]
    if failed.empty:
        return []
    lines = ["## Failed runs", ""]
    for _, row in failed.iterrows():
        values = ", ".join(f"{a}={_fmt(row[a])}" for a in names)
        lines.append(f"- `{row['run_id']}` ({values}): {_fmt(row['error'])}")
    return lines + [""]
