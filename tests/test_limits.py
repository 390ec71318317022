"""The verdict ``within_limits``: docked, and every camera and keep-within distance within its limit.

Unit tests score synthetic time series; the others score real short closed loops
(the ``small_closed_loop`` fixture), ``cosim run``'s summary and a campaign report.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from controllers.problem import Camera, DockingProblem, FixedObject, MpcSettings, Vehicle
from cosim.config.scenario import load_scenario
from cosim.errors import ConfigError
from cosim.loop.session import loop_metrics
from cosim.results.metrics import Verdict, compute_metrics, limit_verdict

SMALL = ["controller.N=10", "controller.L=4", "controller.backend=ipopt"]  # as the small_closed_loop fixture


def pair(v2_ne: tuple[float, float], steps: int = 40, objects=()) -> tuple[dict, DockingProblem]:
    """v1 at the origin facing North, a camera on its axis looking at v2, which stands still at ``v2_ne``."""
    zeros = np.zeros(steps)
    ts = {"time_s": np.arange(steps) * 0.05}
    for name, (north, east) in (("v1", (0.0, 0.0)), ("v2", v2_ne)):
        ts.update({f"{name}.N": zeros + north, f"{name}.E": zeros + east, f"{name}.psi": zeros})
        ts.update({f"{name}.{k}": zeros for k in ("u", "v", "r", "tau_X", "tau_Y", "tau_N")})
    problem = DockingProblem(
        vehicles=(Vehicle("v1", (0,) * 6), Vehicle("v2", (0,) * 6)), edges=(("v1", "v2"),),
        cameras=(Camera("v1.A", "v1", 0.0, math.radians(25), "v2"),), objects=tuple(objects), mpc=MpcSettings(),
    )
    return ts, problem


def score(ts, problem, bearing_limit=1.0, tolerance=0.05) -> dict:
    return compute_metrics(ts, problem, Verdict(max_bearing_violation_deg=bearing_limit, distance_tolerance_m=tolerance),
                           [], [0.01])


def test_docked_with_no_limit_broken_is_within_limits():
    ts, problem = pair((0.1, 0.1))  # in contact from the start, still: docked at t = 0
    m = score(ts, problem)
    assert m["docked"] and m["within_limits"]
    assert m["limit_violations"] == [] and m["failed_limit"] is None


def test_a_camera_out_of_its_cone_by_more_than_the_limit_breaks_the_verdict():
    # v2 45 deg off the axis from the third step on: 20 deg outside the 25 deg cone; never docked.
    ts, problem = pair((0.5, 0.5))
    ts["v2.E"][:2] = 0.0  # on the axis for the first two steps
    m = score(ts, problem)
    assert not m["docked"] and not m["within_limits"]
    (broken,) = m["limit_violations"]
    assert broken["limit"] == "bearing" and broken["of"] == "v1.A"
    assert broken["worst"] == pytest.approx(20.0) and broken["by"] == pytest.approx(19.0)
    assert broken["first_time_s"] == pytest.approx(0.10)
    assert m["failed_limit"] == "bearing"  # a broken limit names the verdict before "not docked"
    assert score(ts, problem, bearing_limit=20.5)["limit_violations"] == []


def test_a_keep_within_distance_counts_with_its_tolerance():
    ts, problem = pair((0.1, 0.1), objects=[FixedObject("O", (0.6, 0.0), {"v1": 0.5})])  # v1 stays 0.6 m from O
    m = score(ts, problem, tolerance=0.05)
    assert m["docked"] and not m["within_limits"] and m["failed_limit"] == "distance"
    (broken,) = m["limit_violations"]
    assert (broken["of"], broken["bound"]) == ("v1->O", pytest.approx(0.55))
    assert broken["by"] == pytest.approx(0.05) and broken["first_time_s"] == 0.0
    assert score(ts, problem, tolerance=0.1)["within_limits"]


def test_the_verdict_orders_violations_by_first_time_and_says_not_docked_alone():
    late = {"limit": "distance", "of": "v1->O", "bound": 3.05, "worst": 3.2, "by": 0.15, "first_time_s": 4.0}
    early = {"limit": "bearing", "of": "v2.A", "bound": 1.0, "worst": 2.0, "by": 1.0, "first_time_s": 1.5}
    verdict = limit_verdict(True, [late, early])
    assert verdict["limit_violations"] == [early, late] and verdict["failed_limit"] == "bearing"
    assert not verdict["within_limits"]
    assert limit_verdict(False, []) == {"within_limits": False, "limit_violations": [], "failed_limit": "not docked"}


def test_limits_are_scenario_fields_with_defaults_and_checked_values():
    cfg = load_scenario("docking")
    assert (cfg.limits.max_bearing_violation_deg, cfg.limits.distance_tolerance_m) == (1.0, 0.05)
    with pytest.raises(ConfigError, match="limits.max_bearing_violation_deg"):
        load_scenario("docking", ["limits.max_bearing_violation_deg=-1"])
    with pytest.raises(ConfigError, match="limits.nope"):
        load_scenario("docking", ["limits.nope=1"])


# -- real closed loops -------------------------------------------------------------------------


def _loop_verdict(small_closed_loop, overrides: list[str]) -> dict:
    _, loop = small_closed_loop(overrides, duration_s=0.5)
    return loop_metrics(load_scenario("docking", SMALL + overrides, duration_s=0.5), loop)


def test_a_closed_loop_that_breaks_a_camera_and_a_distance_names_both(small_closed_loop):
    # v1 starts 2.1 m from O_A, heading 11.5 deg off it: a 2 deg camera and a 2.04 m bound (+ 0.05 m of
    # tolerance) are broken at once. (A start further out than one horizon's reach is refused at validation.)
    m = _loop_verdict(small_closed_loop, ["vehicles.v1.cameras.A.alpha_deg=2", "objects.O_A.keep_within.v1=2.04"])
    assert not m["within_limits"]
    broken = {(b["limit"], b["of"]): b for b in m["limit_violations"]}
    assert set(broken) >= {("bearing", "v1.A"), ("distance", "v1->O_A")}
    assert broken[("bearing", "v1.A")]["worst"] == pytest.approx(m["bearing_violation_deg_by_camera"]["v1.A"])
    assert broken[("distance", "v1->O_A")]["worst"] == pytest.approx(m["target_distance_m_by_pair"]["v1->O_A"])
    assert broken[("distance", "v1->O_A")]["first_time_s"] == 0.0


def test_a_closed_loop_docked_by_a_loose_criterion_is_within_limits(small_closed_loop):
    m = _loop_verdict(small_closed_loop, ["metrics.dock_radius_m=20", "metrics.dock_speed_mps=10", "metrics.dock_hold_s=0"])
    assert m["docked"] and m["max_bearing_violation_deg"] <= 1.0
    assert m["within_limits"] and m["failed_limit"] is None
    tight = _loop_verdict(small_closed_loop, ["metrics.dock_radius_m=20", "metrics.dock_speed_mps=10",
                                              "metrics.dock_hold_s=0", "limits.distance_tolerance_m=0",
                                              "objects.O_A.keep_within.v1=2.04"])
    assert tight["docked"] and not tight["within_limits"] and tight["failed_limit"] == "distance"


def test_cosim_run_summary_says_within_limits_and_the_broken_limit(tmp_path, built_fmus):
    from typer.testing import CliRunner

    from cosim.cli.app import app

    proc = CliRunner().invoke(app, ["run", "docking", "--duration", "0.3", "--no-figures", "--out", str(tmp_path / "r"),
                                    *[a for s in SMALL for a in ("--set", s)], "--set", "objects.O_A.keep_within.v1=2.04"])
    assert proc.exit_code == 0, proc.output
    assert "docked within limits" in proc.stdout
    assert "limit broken: distance v1->O_A" in proc.stdout and "first at t=0.00 s" in proc.stdout


def test_a_campaign_report_counts_docked_within_limits_and_the_limit_failed_most(tmp_path, built_fmus):
    from cosim.campaign.report import write_report
    from cosim.campaign.runner import run_campaign
    from cosim.campaign.spec import campaign_from_dict
    from cosim.campaign.store import read_runs

    loose = {"metrics.dock_radius_m": 20, "metrics.dock_speed_mps": 10, "metrics.dock_hold_s": 0}  # docked at once
    campaign = campaign_from_dict({
        "name": "limits", "base": "docking", "figures": False,
        "set": {"duration_s": 0.3, "controller.N": 5, "controller.backend": "ipopt", **loose},
        "sweep": {"mode": "grid", "axes": {"objects.O_A.keep_within.v1": [2.09, 3.0], "limits.distance_tolerance_m": [0.0, 0.5]}},
    })
    run_campaign(campaign, tmp_path, jobs=1)
    df = read_runs(tmp_path)
    assert df["docked"].all()
    assert list(df["within_limits"]) == [False, True, True, True]  # only 2.09 m with no tolerance breaks (v1 is 2.1 m off)
    assert list(df["failed_limit"].fillna("-")) == ["distance", "-", "-", "-"]
    report = write_report(tmp_path).read_text()
    assert "docked: 4 (100%); docked within limits: 3 (75%)" in report
    assert "by the limit broken first: distance 1 (most often: distance)" in report
    assert (tmp_path / "figures" / "heatmap_within.png").is_file()


def test_plans_outside_the_encodings_ranges_are_named_as_what_the_negotiation_shows(tmp_path, fmu_paths):
    """Plans that leave the quantised ranges are not sent (CSMA over a half-duplex modem, docs/links.md): the
    record says so beside the broken limit, and a campaign report counts such runs."""
    import pandas as pd

    from cosim.campaign.report import failed_limit_line
    from cosim.loop.session import run_scenario

    narrow = "network.encoding={kind: quantised, knots: 6, position: {range: 2.0, bits: 10}}"  # v1 starts 5 m out
    cfg = load_scenario("docking_acoustic", [*SMALL, narrow], duration_s=0.5)
    m = run_scenario(cfg, tmp_path, fmu_paths, figures=False)
    assert not m["within_limits"] and m["messages_unencodable"] > 0
    assert m["failure_cause"].startswith(f"{m['messages_unencodable']} plans outside the quantised encoding's ranges")
    wide = run_scenario(load_scenario("docking_acoustic", SMALL, duration_s=0.5), tmp_path / "wide", fmu_paths,
                        figures=False)
    assert wide["messages_unencodable"] == 0 and wide["failure_cause"] is None
    df = pd.DataFrame({"status": ["ok"] * 3, "within": [0, 0, 1], "failed_limit": ["bearing", "not docked", None],
                       "messages_unencodable": [0, 12, 0]})
    line = failed_limit_line(df)
    assert "bearing 1" in line and "in 1 of them plans left the quantised encoding's ranges" in line
