"""The run figures read at a glance (issue 23, G): what each figure must show, asserted on its matplotlib artists."""

from __future__ import annotations

import matplotlib.colors as mcolors
import numpy as np
import pyarrow as pa
import pytest

from cosim.config.problem import build_problem
from cosim.config.scenario import load_scenario
from cosim.loop.figure_marks import run_marks
from cosim.results import figures
from links.modem.events import EVENTS_SCHEMA

DT = 0.05
T_END = 10.0
T_DOCK = 6.0


@pytest.fixture(scope="module")
def problem():
    return build_problem(load_scenario("docking"))


@pytest.fixture(scope="module")
def ts():
    """A record of two vehicles closing in on each other and holding together from T_DOCK on."""
    t = np.arange(0.0, T_END, DT)
    s = np.minimum(t / T_DOCK, 1.0)[:, None]
    p1 = (1 - s) * np.array([4.0, 3.0]) + s * np.array([3.2, 1.0])
    p2 = (1 - s) * np.array([1.0, -2.0]) + s * np.array([3.0, 1.0])
    out = {"time_s": t}
    for name, p, psi in (("v1", p1, np.pi), ("v2", p2, 0.6)):
        out |= {f"{name}.N": p[:, 0], f"{name}.E": p[:, 1], f"{name}.psi": np.full(len(t), psi)}
    lam = 50.0 * np.exp(-t)
    out |= {"v1.lambda[v1.B]": lam, "v2.lambda[v1.B]": lam.copy(),  # copies that coincide
            "v1.mu[v1-v2]": 30.0 * np.exp(-t), "v2.mu[v1-v2]": 20.0 * np.exp(-t)}  # copies that differ
    step_ms = np.full(len(t), 10.0)
    step_ms[[5, 50, 120]] = 80.0  # three overruns of the 50 ms period
    out["step_ms"] = step_ms
    return out


def _labels(ax) -> list[str]:
    return ax.get_legend_handles_labels()[1]


def test_trajectories_mark_start_end_dock_dmax_and_label_every_cone(ts, problem, tmp_path):
    fig = figures.plot_trajectories(ts, problem, tmp_path / "t.png", figures.RunMarks(t_dock_s=T_DOCK))
    ax = fig.axes[0]
    labels = _labels(ax)
    assert {"start", "end", f"dock (t_dock = {T_DOCK:.1f} s)"} <= set(labels)
    assert "d_max = 3 m (v1 from O_A)" in labels
    assert {"cone v1.A -> O_A", "cone v1.B -> v2", "cone v2.A -> v1"} <= set(labels)
    texts = [x.get_text() for x in ax.texts]
    times = [float(x[:-2]) for x in texts if x.endswith(" s")]
    assert times and max(times) < T_DOCK  # no cone piles up at the dock
    assert {"A", "B"} <= set(texts)  # each cone names its camera
    assert (tmp_path / "t.png").is_file()


def test_cone_marks_skip_the_dock_and_a_vehicle_that_hardly_moves(ts, problem):
    p = figures.pose(ts, "v1")
    dock = figures.dock_point(ts, problem, T_DOCK)
    marks = figures.cone_marks(ts["time_s"], p, dock, len(ts["time_s"]) - 1)
    assert marks[0] == 0
    assert all(np.linalg.norm(p[m, :2] - dock) >= figures.DOCK_CLEAR_M for m in marks[1:])


def test_bearings_show_limits_in_their_own_colour_and_a_zoom_on_the_violations(ts, problem, tmp_path):
    fig = figures.plot_bearings(ts, problem, tmp_path / "b.png", dock_radius_m=0.25)
    top, zoom = fig.axes
    handles, labels = top.get_legend_handles_labels()
    limit = handles[labels.index("limit ±25 deg")]
    curve_colours = {mcolors.to_hex(h.get_color()) for h, lab in zip(handles, labels) if "->" in lab}
    assert mcolors.to_hex(limit.get_color()) not in curve_colours
    assert "zoom on the violations" in zoom.get_title()
    assert "limit (the cone's edge)" in _labels(zoom)
    assert any("worst" in lab for lab in _labels(zoom))


def test_bearing_zoom_spans_tenths_of_a_degree_and_holds_the_worst(ts, problem, tmp_path):
    zoom = figures.plot_bearings(ts, problem, tmp_path / "b.png", dock_radius_m=0.25).axes[1]
    worst = max(float(np.max(v)) for v in figures.bearing_violations_deg(ts, problem, 0.25).values())
    assert zoom.get_ylim() == pytest.approx((-max(0.3, 1.3 * worst), max(0.3, 1.3 * worst)))
    assert f"worst {worst:.3g} deg" in zoom.get_title()


def test_distance_marks_t_dock(ts, problem, tmp_path):
    ax = figures.plot_distance(ts, problem, tmp_path / "d.png", 0.25, T_DOCK).axes[0]
    handles, labels = ax.get_legend_handles_labels()
    line = handles[labels.index(f"t_dock = {T_DOCK:.1f} s")]
    assert np.allclose(line.get_xdata(), T_DOCK)
    assert "dock radius 0.25 m" in labels


def test_duals_on_separate_axes_with_units_and_copies_that_coincide_said(ts, tmp_path):
    lam_ax, mu_ax = figures.plot_duals(ts, tmp_path / "u.png").axes
    assert "lambda" in lam_ax.get_ylabel() and "[cost per m" in lam_ax.get_ylabel()
    assert "mu" in mu_ax.get_ylabel() and "[cost per m or rad]" in mu_ax.get_ylabel()
    assert _labels(lam_ax) == ["lambda[v1.B]: v1, v2 copies coincide"]
    assert _labels(mu_ax) == ["mu[v1-v2], v1's copy", "mu[v1-v2], v2's copy"]
    assert "differ" in lam_ax.get_title()


def test_copies_coincide_only_within_tolerance():
    a = np.linspace(0.0, 80.0, 50)
    assert figures.copies_coincide({"v1": a, "v2": a + 1e-12})
    assert not figures.copies_coincide({"v1": a, "v2": a + 1e-3})


def test_step_time_draws_the_control_period_and_marks_overruns(ts, tmp_path):
    ax = figures.plot_solve_time(ts, tmp_path / "s.png", control_period_s=DT).axes[0]
    labels = _labels(ax)
    assert "control period 50 ms" in labels
    assert "overrun (3 of 200 steps)" in labels
    assert "per control step" in ax.get_title()


def _events(rows: list[dict]) -> pa.Table:
    full = [{f.name: r.get(f.name) for f in EVENTS_SCHEMA} for r in rows]
    return pa.Table.from_pylist(full, schema=EVENTS_SCHEMA)


@pytest.fixture(scope="module")
def events():
    """Each vehicle sends a 100-byte frame every 0.2 s up to and including the run's end (10 s); some are replaced, a few lost."""
    rows = []
    for k in range(int(T_END / 0.2) + 1):
        for src in (1, 2):
            rows.append({"time_ns": int(k * 0.2e9), "event": "fragment", "src": src, "wire_bytes": 100})
            rows.append({"time_ns": int(k * 0.2e9) + 1, "event": "drop", "src": src, "cause": "replaced"})
    rows += [{"time_ns": int(3e9), "event": "drop", "src": 1, "cause": "loss"},
             {"time_ns": int(4e9), "event": "drop", "src": 2, "cause": "collision"}]
    return _events(rows)


def test_losses_keep_replaced_apart_from_messages_lost_on_the_channel(events, tmp_path):
    ev = figures._events(events)
    lost_ax, replaced_ax = figures.plot_losses(ev, tmp_path / "l.png", figures._bins(np.zeros(0), 1.0, T_END)).axes
    assert set(_labels(lost_ax)) == {"loss (1)", "collision (1)"}
    assert _labels(replaced_ax) == ["replaced (102)"]
    assert "by design" in replaced_ax.get_title() and "2 messages lost" in lost_ax.get_title()


def test_bitrate_panel_per_sender_with_the_capacity_line_and_no_end_bin_burst(events, tmp_path):
    ev = figures._events(events)
    edges = figures._bins(np.zeros(0), 1.0, T_END)
    fig = figures.plot_bitrate(ev, tmp_path / "r.png", {1: "v1", 2: "v2"}, edges, {"v1": 13_900.0, "v2": 13_900.0})
    assert len(fig.axes) == 2  # one panel each: neither vehicle hides the other
    for ax, name in zip(fig.axes, ("v1", "v2")):
        assert "modem capacity 13.9 kbit/s" in _labels(ax)
        rate = ax.patches[0].get_data().values  # the StepPatch of the sender's rate [kbit/s]
        assert np.allclose(rate, 4.0)  # 5 frames x 800 bit per 1 s bin, the last bin too
        assert ax.get_ylabel().startswith(name)


def test_bins_are_half_open_and_end_with_the_run():
    edges = figures._bins(np.array([0.0, 10.0]), 1.0, 10.0)
    assert edges[0] == 0.0 and edges[-1] == 10.0 and len(edges) == 11
    assert figures.binned(np.array([0.0, 9.99, 10.0]), edges).tolist() == [1.0] + [0.0] * 8 + [1.0]
    assert figures._bins(np.zeros(0), 1.0, 10.2)[-1] == 10.0  # a 0.2 s tail bin is dropped
    assert figures._bins(np.zeros(0), 1.0, 10.6)[-1] == 10.6  # a 0.6 s one is kept


def test_run_marks_take_capacity_period_and_t_dock_from_the_scenario_and_metrics():
    acoustic = load_scenario("docking_acoustic")
    marks = run_marks(acoustic, {"t_dock_s": 27.5})
    bitrate = next(iter(acoustic.network.links([tuple(e) for e in acoustic.graph.edges]).values())).bitrate_bps
    assert marks.capacity_bps == {"v1": bitrate, "v2": bitrate}
    assert marks.t_dock_s == 27.5 and marks.control_period_s == acoustic.controller.dt
    assert marks.duration_s == acoustic.duration_s
    assert run_marks(load_scenario("docking"), {"t_dock_s": None}).capacity_bps == {}
