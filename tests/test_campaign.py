"""Campaigns: expansion and validation, durable runs (kill -9 + resume), failures, Dask, report.

Runs are tiny (0.5 s simulated, N = 5; about 1 s each with the FMU load).
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pandas as pd
import pytest
from typer.testing import CliRunner

from cosim.campaign.runner import run_campaign
from cosim.campaign.spec import campaign_from_dict, load_campaign
from cosim.campaign.store import TIMING_COLUMNS, comparable, read_runs
from cosim.cli.app import app
from cosim.config.scenario import load_scenario
from cosim.errors import ConfigError
from links.mavlink.connection import free_ports

COSIM = str(Path(sys.executable).with_name("cosim"))
TINY = {"duration_s": 0.5, "controller.N": 5, "controller.backend": "ipopt"}


def tiny_campaign(**extra) -> dict:
    spec = {
        "name": "tiny",
        "base": "docking",
        "set": dict(TINY),
        "figures": False,
        "sweep": {"mode": "grid", "axes": {"controller.L": [1, 2], "plant.vehicle.current_ne": {"values": [[0, 0], [0.1, 0]], "labels": ["still", "drift"]}}},
    }
    spec.update(extra)
    return spec


# -- expansion and validation (nothing runs) ----------------------------------------------


def test_grid_list_and_cases_expand_with_run_ids_of_the_resolved_config():
    grid = campaign_from_dict(tiny_campaign())
    assert [c.values for c in grid.cases] == [
        {"controller.L": 1, "plant.vehicle.current_ne": "still"}, {"controller.L": 1, "plant.vehicle.current_ne": "drift"},
        {"controller.L": 2, "plant.vehicle.current_ne": "still"}, {"controller.L": 2, "plant.vehicle.current_ne": "drift"},
    ]
    expected = load_scenario("docking", ["duration_s=0.5", "controller.N=5", "controller.backend=ipopt", "controller.L=2",
                                         "plant.vehicle.current_ne=[0.1, 0]"])
    assert grid.cases[3].run_id == expected.run_id()
    assert len({c.run_id for c in grid.cases}) == 4

    listed = campaign_from_dict(tiny_campaign(sweep={"mode": "list", "axes": {"controller.L": [1, 2, 3], "seed": [0, 1, 2]}},
                                              cases=[{"controller.L": 4, "seed": 9}]))
    assert [(c.values["controller.L"], c.values["seed"]) for c in listed.cases] == [(1, 0), (2, 1), (3, 2), (4, 9)]
    assert listed.axes == {"controller.L": [1, 2, 3, 4], "seed": [0, 1, 2, 9]}


def test_a_bundle_axis_sets_several_paths_per_value_and_is_one_column():
    protocol = {"set": [{"controller.L": 1, "network.encoding": "paper"},
                        {"controller.L": 3, "network.encoding": "quantised:6", "network.preset": "ideal"}],
                "labels": ["one round", "three rounds, compact"]}
    campaign = campaign_from_dict(tiny_campaign(sweep={"axes": {"protocol": protocol, "seed": [0, 1]}}))
    assert campaign.axes == {"protocol": ["one round", "three rounds, compact"], "seed": [0, 1]}
    assert [c.values for c in campaign.cases][2] == {"protocol": "three rounds, compact", "seed": 0}
    third = load_scenario("docking", ["duration_s=0.5", "controller.N=5", "controller.backend=ipopt", "controller.L=3",
                                      "network.encoding=quantised:6", "network.preset=ideal"])
    assert campaign.cases[2].run_id == third.run_id()
    with pytest.raises(ConfigError, match="its bundles set .'controller.L'., which another axis also sweeps"):
        campaign_from_dict(tiny_campaign(sweep={"axes": {"protocol": protocol, "controller.L": [1, 2]}}))
    with pytest.raises(ConfigError, match="either values .* or set"):
        campaign_from_dict(tiny_campaign(sweep={"axes": {"protocol": {"values": [1], "set": [{"seed": 1}]}}}))


@pytest.mark.parametrize(
    ("sweep", "expected"),
    [
        ({"axes": {"controller.L": [1, 0]}}, ["sweep axis controller.L = 0", "greater than or equal to 1"]),
        ({"axes": {"controller.Lx": [1, 2]}}, ["sweep axis controller.Lx", "no such config field"]),
        ({"axes": {"network.preset": ["ideal", "no_such_modem"]}}, ["network.preset = no_such_modem", "no_such_modem"]),
        ({"mode": "list", "axes": {"controller.L": [1, 2], "seed": [0]}}, ["same length"]),
        ({"axes": {"seed": [0, 0]}}, ["same config", "case 0"]),
        ({"axes": {"controller.backend": ["ipopt", "nope"]}}, ["sweep axis controller.backend = nope", "unknown solver backend"]),
    ],
)
def test_validation_names_the_bad_axis_and_value_before_anything_runs(tmp_path, sweep, expected):
    with pytest.raises(ConfigError) as info:
        campaign = campaign_from_dict(tiny_campaign(sweep=sweep), "bad.yaml")
        run_campaign(campaign, tmp_path / "out", jobs=1)
    for text in expected:
        assert text in str(info.value)
    assert not (tmp_path / "out").exists()


@pytest.mark.slow
def test_cli_rejects_an_invalid_campaign_and_writes_nothing(tmp_path):
    path = tmp_path / "bad.yaml"
    path.write_text(json.dumps(tiny_campaign(sweep={"axes": {"controller.N": [5, -1]}})))
    result = CliRunner().invoke(app, ["campaign", str(path), "--out", str(tmp_path / "out")])
    assert result.exit_code == 2
    assert "controller.N = -1" in result.stderr  # errors go to stderr
    assert not (tmp_path / "out").exists()


# -- running: local processes, failures, Dask ---------------------------------------------

# A valid config whose run raises before its first step: nobody listens on the telemetry port.
FAILING = {"telemetry": {"connection": f"tcp:127.0.0.1:{free_ports('127.0.0.1', kind='tcp')[0]}"}}


@pytest.fixture(scope="module")
def local_run(tmp_path_factory, built_fmus):
    campaign = campaign_from_dict(tiny_campaign(cases=[FAILING]))
    out = tmp_path_factory.mktemp("local")
    seen = []
    result = run_campaign(campaign, out, jobs=2, progress=lambda *a: seen.append(a))
    return campaign, out, result, seen


def test_a_failing_run_is_recorded_with_its_error_and_the_campaign_goes_on(local_run):
    campaign, out, result, seen = local_run
    assert (result.total, result.ran, result.failed, result.interrupted) == (5, 5, 1, False)
    df = read_runs(out)
    assert sorted(df["run_id"]) == sorted(c.run_id for c in campaign.cases)
    bad = df[df["case"] == 4]
    assert list(bad["status"]) == ["failed"]
    assert "BusError" in bad["error"].iloc[0] and "tcp:127.0.0.1" in bad["error"].iloc[0]
    good = df[df["case"] < 4]
    assert (good["status"] == "ok").all() and good["error"].isna().all()
    assert good["solves"].gt(0).all() and good["final_distance_m"].gt(5).all()
    metrics = json.loads((out / "runs" / bad["run_id"].iloc[0] / "metrics.json").read_text())
    assert metrics["status"] == "failed" and "Traceback" in metrics["traceback"]
    assert seen[-1] == (5, 1, 5, 0)


@pytest.mark.slow
def test_dask_local_cluster_gives_the_same_runs_table_as_local_processes(local_run, tmp_path):
    pytest.importorskip("distributed")
    from cosim.campaign.executors import DaskExecutor

    campaign, out, _, _ = local_run
    with DaskExecutor(n_local=2) as executor:
        assert executor.workers == 2
        result = run_campaign(campaign, tmp_path / "dask", executor)
    assert (result.ran, result.failed) == (5, 1)
    local, dask = comparable(read_runs(out)), comparable(read_runs(tmp_path / "dask"))
    assert not TIMING_COLUMNS & set(local.columns)
    pd.testing.assert_frame_equal(local, dask)


def test_a_folder_holding_a_campaign_needs_resume(local_run):
    campaign, out, _, _ = local_run
    with pytest.raises(ConfigError, match="--resume"):
        run_campaign(campaign, out, jobs=1)
    result = run_campaign(campaign, out, jobs=1, resume=True)  # nothing left to run
    assert (result.ran, result.skipped) == (0, 5)
    other = campaign_from_dict(tiny_campaign(set={**TINY, "duration_s": 0.45}))
    with pytest.raises(ConfigError, match="other cases"):
        run_campaign(other, out, jobs=1, resume=True)


# -- kill -9 of a real `cosim campaign` mid-run, then --resume; the report of it -------------


def _finished(out: Path) -> dict[str, tuple[int, int]]:
    runs = out / "runs"
    if not runs.is_dir():
        return {}
    found = {}
    for d in runs.iterdir():
        m = d / "metrics.json"
        if not d.name.startswith(".") and m.is_file():
            st = m.stat()
            found[d.name] = (st.st_ino, st.st_mtime_ns)
    return found


@pytest.fixture(scope="module")
def killed_and_resumed(tmp_path_factory, built_fmus):
    import psutil

    out = tmp_path_factory.mktemp("smoke") / "out"
    campaign = load_campaign("smoke")
    total = len(campaign.cases)
    parent = subprocess.Popen([COSIM, "campaign", "smoke", "--out", str(out), "-j", "2"],
                              stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, start_new_session=True)
    deadline = time.monotonic() + 300  # (a bound: the kill lands as soon as the first run finished)
    workers = []
    while time.monotonic() < deadline and not _finished(out):
        try:
            workers = psutil.Process(parent.pid).children(recursive=True) or workers
        except psutil.NoSuchProcess:
            break
        time.sleep(0.02)
    os.kill(parent.pid, signal.SIGKILL)
    parent.wait(timeout=10)
    before = _finished(out)
    gone, alive = psutil.wait_procs(workers, timeout=10)
    at_kill = _finished(out)  # the workers are gone too: nothing can land now (only the parent writes the folder)
    resumed = subprocess.run([COSIM, "campaign", "smoke", "--out", str(out), "--resume", "-j", "2"],
                             capture_output=True, text=True, timeout=120)
    return {"out": out, "campaign": campaign, "total": total, "before": before, "at_kill": at_kill,
            "orphans": alive, "resumed": resumed}


@pytest.mark.slow
def test_resume_after_kill9_of_the_parent_runs_every_case_exactly_once(killed_and_resumed):
    k = killed_and_resumed
    out, total = k["out"], k["total"]
    assert 0 < len(k["before"]) < total, "the kill must land mid-campaign"
    assert k["at_kill"] == k["before"], "no run may land after the parent died"
    assert not k["orphans"], f"worker processes outlived the parent: {k['orphans']}"
    assert k["resumed"].returncode == 0, k["resumed"].stdout + k["resumed"].stderr
    assert f"{len(k['before'])} kept from before" in k["resumed"].stdout

    after = _finished(out)
    expected = {c.run_id for c in k["campaign"].cases}
    assert set(after) == expected
    assert sorted(p.name for p in (out / "runs").iterdir() if not p.name.startswith(".")) == sorted(expected)
    assert not list((out / "runs" / ".staging").glob("*")) if (out / "runs" / ".staging").exists() else True
    for run_id, stamp in k["before"].items():  # the runs finished before the kill were not run again
        assert after[run_id] == stamp
    df = read_runs(out)
    assert len(df) == total and df["run_id"].is_unique and set(df["run_id"]) == expected
    assert (df["status"] == "ok").all()
    assert not list(out.rglob("*.tmp"))


@pytest.mark.slow
def test_report_of_the_smoke_campaign_has_its_figures(killed_and_resumed):
    out = killed_and_resumed["out"]
    result = CliRunner().invoke(app, ["report", str(out)])
    assert result.exit_code == 0, result.output
    report = (out / "report.md").read_text()
    pngs = sorted((out / "figures").glob("*.png"))
    assert {p.name for p in pngs} == {"heatmap_success.png", "heatmap_within.png", "heatmap_t_dock.png", "heatmap_bearing.png",
                                      "lines.png"}
    for png in pngs:
        data = png.read_bytes()
        assert data[:8] == b"\x89PNG\r\n\x1a\n" and len(data) > 5000
        assert f"figures/{png.name}" in report
    assert "## Worst" in report and "controller.L" in report and "6 of 6 finished" in report
