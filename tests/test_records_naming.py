"""Records that agree with each other (issue 23, E): the FMU's unit names, one name for counts, and vehicles
named the same way in events.parquet and timeseries.parquet."""

from __future__ import annotations

import json
import zipfile
from xml.etree import ElementTree

import pyarrow.parquet as pq
import pytest

from cosim.config.scenario import load_scenario
from cosim.loop.session import run_scenario
from cosim.results.tables import COUNT, column_unit

OVER_A_MODEM = ["controller.N=8", "controller.L=3", "controller.backend=ipopt", "network.preset=optical_bluecomm200"]


@pytest.fixture(scope="module")
def run_folder(tmp_path_factory, built_fmus):
    folder = tmp_path_factory.mktemp("named") / "run"
    cfg = load_scenario("docking", OVER_A_MODEM, duration_s=0.5)
    run_scenario(cfg, folder, {m: v["2.0"] for m, v in built_fmus.items()}, figures=True)
    return folder


def test_events_name_the_vehicles_as_the_time_series_does(run_folder):
    events = pq.read_table(run_folder / "events.parquet")
    series = pq.read_table(run_folder / "timeseries.parquet").column_names
    vehicles = {c.split(".", 1)[0] for c in series if c.endswith(".N")}
    assert vehicles == {"v1", "v2"}
    names = events.column_names
    assert names.index("src_vehicle") == names.index("src") + 1 and names.index("dst_vehicle") == names.index("dst") + 1
    rows = events.select(["src", "src_vehicle", "dst", "dst_vehicle"]).to_pylist()
    assert {r["src_vehicle"] for r in rows} <= vehicles and {r["src_vehicle"] for r in rows} == vehicles
    ids = {v["name"]: k + 1 for k, v in enumerate(json.loads((run_folder / "metrics.json").read_text())["config"]["vehicles"])}
    for r in rows:
        assert ids[r["src_vehicle"]] == r["src"]
        assert (r["dst"] is None and r["dst_vehicle"] is None) or ids[r["dst_vehicle"]] == r["dst"]


def test_the_records_use_the_fmus_unit_names_and_one_name_for_counts(run_folder, built_fmus):
    series = pq.read_schema(run_folder / "timeseries.parquet")
    units = json.loads(series.metadata[b"units"])
    with zipfile.ZipFile(built_fmus["Vehicle3DOF"]["2.0"]) as fmu:
        model = ElementTree.fromstring(fmu.read("modelDescription.xml"))
    declared = {v.get("name"): child.get("unit") for v in model.iter("ScalarVariable") for child in v}
    assert units["v1.tau_N"] == declared["tau_N"] == "N.m"
    assert units["v1.tau_X"] == declared["tau_X"] == "N"
    for counted in ("v1.stale_rounds", "v1.fallbacks", "v1.dual_updates"):
        assert units[counted] == COUNT, counted
    events = json.loads(pq.read_schema(run_folder / "events.parquet").metadata[b"units"])
    assert events["fragment_count"] == COUNT
    assert {u for u in units.values() if u.lower() in ("n", "#", "counts", "number")} <= {"N"}  # "N" only as newtons


def test_column_unit_knows_counts_by_name_and_suffix():
    assert column_unit("v1.dual_updates") == column_unit("fragment_count") == column_unit("messages_sent") == COUNT
    assert column_unit("message_id") == "1" and column_unit("v1.tau_N") == "N.m"


def test_a_run_over_a_modem_draws_every_figure(run_folder):
    names = {p.name for p in (run_folder / "figures").glob("*.png")}
    assert names == {"trajectories.png", "bearings.png", "distance.png", "duals.png", "solve_time.png",
                     "latency_histogram.png", "losses.png", "bitrate.png"}
