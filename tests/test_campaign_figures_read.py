"""Campaign report figures that read at a glance (issue 23, G): no axis autoscaled around an all-zero series,
an empty panel says why, axes and legends name their units."""

from __future__ import annotations

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import matplotlib.legend  # noqa: E402
import matplotlib.ticker  # noqa: E402
import numpy as np  # noqa: E402
import pandas as pd  # noqa: E402

from cosim.campaign import report  # noqa: E402

AXES = {"controller.L": [1, 2], "plant.vehicle.current_ne": ["still", "0.05 m/s north"]}


def _runs(docked: bool) -> pd.DataFrame:
    rows = []
    for k, (L, current) in enumerate((a, b) for a in AXES["controller.L"] for b in AXES["plant.vehicle.current_ne"]):
        rows.append({"run_id": f"r{k}", "controller.L": L, "plant.vehicle.current_ne": current, "status": "ok",
                     "docked": docked, "within_limits": docked, "t_dock_s": 20.0 + k if docked else np.nan,
                     "max_bearing_violation_deg": 0.0,
                     "final_distance_m": 5.8265 - 0.001 * k})
    return report._prepare(pd.DataFrame(rows))


def _texts(ax) -> list[str]:
    return [t.get_text() for t in ax.texts]


def test_an_all_zero_panel_is_not_autoscaled_around_zero_and_says_so():
    fig, ax = plt.subplots()
    ax.plot([0, 1, 2], [0.0, 0.0, 0.0])
    report.frame_panel(ax, "max_bearing_violation_deg")
    low, high = ax.get_ylim()
    assert low < 0.0 and high >= 1.0  # matplotlib alone would span -0.06 .. 0.06
    assert any("no run left a cone" in t for t in _texts(ax))
    plt.close(fig)


def test_an_empty_panel_says_why_and_the_success_rate_spans_0_to_100_percent(tmp_path):
    fig = report._lines(tmp_path / "lines.png", _runs(docked=False), "controller.L", "plant.vehicle.current_ne", None, AXES)
    success, t_dock, bearing, distance = fig.axes
    assert any("no run docked" in t for t in _texts(t_dock))
    assert success.get_ylim() == (-0.05, 1.05)
    assert isinstance(success.yaxis.get_major_formatter(), matplotlib.ticker.PercentFormatter)
    assert bearing.get_ylim()[1] >= 1.0
    assert not distance.yaxis.get_major_formatter().get_useOffset()  # 5.8265 is printed, not +5.82 and 1e-3 steps
    assert (tmp_path / "lines.png").is_file()


def test_axes_and_legend_name_the_swept_quantity_and_its_unit(tmp_path):
    fig = report._lines(tmp_path / "lines.png", _runs(docked=True), "controller.L", "plant.vehicle.current_ne", None, AXES)
    legend = fig.axes[0].get_legend()
    assert "[m/s]" in legend.get_title().get_text()
    assert "negotiation rounds" in fig.axes[0].get_xlabel()
    assert not any("no run docked" in t for t in _texts(fig.axes[1]))


def test_heatmap_without_data_says_why_and_draws_no_colour_scale(tmp_path):
    data = np.full((2, 2), np.nan)
    fig = report._heatmap(tmp_path / "h.png", data, (["1", "2"], ["a", "b"]), ("controller.L", "plant.vehicle.current_ne"),
                          "median t_dock [s]", "viridis_r", None, "t_dock_s")
    assert len(fig.axes) == 1  # no colorbar around nothing
    assert "no run docked" in fig.axes[0].get_title()
    zero = report._heatmap(tmp_path / "z.png", np.zeros((2, 2)), (["1", "2"], ["a", "b"]), ("controller.L", None),
                           "worst bearing violation [deg]", "magma_r", None, "max_bearing_violation_deg")
    assert zero.axes[1].get_ylim()[1] >= 1.0  # the colour scale spans from 0, not -0.1 .. 0.1 around it


def test_pareto_keeps_colours_and_markers_in_legends_of_their_own(tmp_path):
    from cosim.campaign import protocols

    df = _runs(docked=True).rename(columns={"controller.L": "network.preset", "plant.vehicle.current_ne": "protocol"})
    df["wire_bits_per_s.v1"] = [4000.0, 5000.0, 16000.0, 20000.0]
    df = protocols.with_wire_rate(df)
    order = lambda frame, column: report._order(frame, column, {})  # noqa: E731
    fig = protocols.draw_pareto(tmp_path / "p.png", df, "network.preset", "protocol", order)
    legends = [c for c in fig.axes[0].get_children() if isinstance(c, matplotlib.legend.Legend)]
    titles = {lg.get_title().get_text(): [t.get_text() for t in lg.get_texts()] for lg in legends}
    assert titles == {"network.preset (colour)": ["1", "2"], "protocol (marker)": ["0.05 m/s north", "still"]}  # (sorted: no campaign order given)
