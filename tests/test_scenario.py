"""Closed loop FMU plant <-> DMPC agents, ``cosim run``, and bad scenario input."""

from __future__ import annotations

import json
import math

import numpy as np
import pyarrow.parquet as pq
import pytest
from typer.testing import CliRunner

from cosim.cli.app import app
from cosim.config.scenario import load_scenario
from cosim.errors import ConfigError
from cosim.loop.session import run_scenario, scenario_loop
from cosim.plant.local import open_local_plant


def gap(ts) -> np.ndarray:
    return np.hypot(ts["v1.N"] - ts["v2.N"], ts["v1.E"] - ts["v2.E"])


@pytest.mark.parametrize("mode", ["distributed", "centralized"])
def test_short_closed_loop_run_closes_the_gap(tmp_path, fmu_paths, mode):
    cfg = load_scenario("docking", [f"controller.mode={mode}"], duration_s=3.0)
    metrics = run_scenario(cfg, tmp_path, fmu_paths)
    assert metrics["status"] == "ok" and metrics["error"] is None
    ts = {c: np.asarray(v) for c, v in pq.read_table(tmp_path / "timeseries.parquet").to_pydict().items()}
    assert len(ts["time_s"]) == 60
    d = gap(ts)
    assert d[-1] < d[0] - 0.3  # 3 s of the tuned scenario: well under way
    assert metrics["max_target_distance_m"] <= 3.0 + 0.05
    assert metrics["solver_fallbacks"] == 0
    on_disk = json.loads((tmp_path / "metrics.json").read_text())
    for key in ("docked", "t_dock_s", "final_distance_m", "min_distance_m", "max_bearing_violation_deg",
                "bearing_violation_deg_by_camera", "max_target_distance_m", "closed_loop_cost", "solve_ms_p50",
                "solve_ms_p99", "step_ms_p50", "realtime_factor", "config"):
        assert key in on_disk
    assert on_disk["config"]["controller"]["mode"] == mode
    assert on_disk["run_id"] == cfg.run_id()
    for name in ("trajectories", "bearings", "distance", "duals", "solve_time"):
        png = tmp_path / "figures" / f"{name}.png"
        assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" and png.stat().st_size > 5000


def test_plant_starts_at_the_configured_state(fmu_paths):
    cfg = load_scenario("paper_table1", duration_s=0.05)
    with open_local_plant(cfg, fmu_paths) as plant:
        x = plant.states()
    np.testing.assert_array_equal(x["v1"], [4.0, 3.0, -0.2, 0, 0, 0])
    np.testing.assert_array_equal(x["v2"], [1.0, -2.0, -0.58, 0, 0, 0])


def test_fmu_error_mid_run_stops_with_its_message_and_keeps_the_record(tmp_path, fmu_paths, monkeypatch):
    cfg = load_scenario("docking", ["controller.N=5", "controller.L=2", "controller.backend=ipopt"], duration_s=1.0)
    with open_local_plant(cfg, fmu_paths) as plant:
        loop = scenario_loop(cfg, plant)
        real_control = loop.controller.agents["v2"].control
        calls = {"n": 0}

        def control_then_nan():
            calls["n"] += 1
            tau = real_control()
            return tau if calls["n"] <= 5 else np.array([math.nan, 0.0, 0.0])

        monkeypatch.setattr(loop.controller.agents["v2"], "control", control_then_nan)
        outcome = loop.run(cfg.control_steps())
    assert outcome.error is not None and "tau_X" in outcome.error and "v2.vehicle" in outcome.error
    assert loop.recorder.rows == 6  # five good steps, the sixth recorded before the FMU refused it


def test_run_id_is_a_function_of_the_resolved_config():
    a = load_scenario("docking")
    b = load_scenario("docking", ["controller.R=[0.1, 0.1, 0.1]"])  # same value as the file
    c = load_scenario("docking", ["seed=7"])
    assert a.run_id() == b.run_id() != c.run_id()


@pytest.mark.parametrize(
    "override, expected",
    [
        (["controller.dt=0"], "controller.dt"),
        (["controller.dt=-0.05"], "controller.dt"),
        (["controller.N=0"], "controller.N"),
        (["vehicles.v1.cameras.B.target=v9"], "vehicles.v1.cameras.B.target"),
        (["vehicles.v1.x0=[1, 2, 3]"], "vehicles.0.x0: expected 6 values"),
        (["controller.P=[1, 2]"], "controller.P: expected 3 values"),
        (["plant.step_s=0.003"], "plant.step_s"),
        (["controller.backend=acados"], "controller.backend"),
        (["controller.Rx=1"], "controller.Rx"),
        (["graph.edges=[[v1, v3]]"], "graph.edges.0"),
    ],
)
def test_bad_scenario_input_names_the_field(override, expected):
    with pytest.raises(ConfigError, match=expected.replace(".", r"\.").replace("[", r"\[")):
        cfg = load_scenario("docking", override)
        # The backend name is checked where backends are known: before any step runs.
        from controllers.backends import make_solver
        from controllers.ocp import local_problem
        from cosim.config.problem import build_problem

        make_solver(local_problem(build_problem(cfg), "v1"), cfg.controller.backend)


def test_unknown_scenario_lists_the_shipped_ones():
    with pytest.raises(ConfigError, match="shipped scenarios: docking, docking_acoustic, docking_mismatch, paper_table1"):
        load_scenario("dockign")


def test_cli_run_writes_outputs_and_bad_input_exits_2(tmp_path):
    runner = CliRunner()
    out = tmp_path / "run"
    result = runner.invoke(app, ["run", "docking", "--duration", "0.5", "--set", "controller.N=5", "--set", "controller.backend=ipopt", "--out", str(out), "--no-figures"])
    assert result.exit_code == 0, result.output
    assert "docked" in result.output and (out / "metrics.json").is_file() and (out / "timeseries.parquet").is_file()
    bad = runner.invoke(app, ["run", "docking", "--set", "controller.N=0", "--out", str(tmp_path / "bad")])
    assert bad.exit_code == 2
    assert "controller.N" in bad.output
    assert not (tmp_path / "bad").exists()  # nothing written before the config is valid
    unknown = runner.invoke(app, ["run", "nosuch"])
    assert unknown.exit_code == 2 and "docking, docking_acoustic, docking_mismatch, paper_table1" in unknown.output


def test_telemetry_reaches_a_ground_station_on_loopback(tmp_path, fmu_paths):
    from links.mavlink.connection import free_ports
    from links.mavlink.endpoint import MavlinkEndpoint

    (port,) = free_ports("127.0.0.1")
    with MavlinkEndpoint(f"udpin:127.0.0.1:{port}", source_system=255) as ground_station:
        cfg = load_scenario("docking", ["controller.N=5", "controller.L=2", "controller.backend=ipopt",
                                        f"telemetry={{connection: 'udpout:127.0.0.1:{port}', rate_hz: 20}}"], duration_s=0.5)
        metrics = run_scenario(cfg, tmp_path, fmu_paths, figures=False)
        seen = {}
        while (msg := ground_station.recv("LOCAL_POSITION_NED", timeout_s=1.0)) is not None:
            seen.setdefault(msg.get_srcSystem(), []).append((msg.x, msg.y))
    assert metrics["telemetry_failures"] == []
    assert set(seen) == {1, 2}  # one system id per vehicle
    assert seen[1][0] == pytest.approx((4.0, 3.0), abs=1e-5) and seen[2][0] == pytest.approx((1.0, -2.0), abs=1e-5)
    assert (tmp_path / "telemetry.tlog").stat().st_size > 0
