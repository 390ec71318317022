"""``cosim bench`` (DMPC) on a tiny configuration: the figures it promises are there and consistent.

No timing assertions (the machine is shared): only that the ratios are
computed from the runs, and that the agreement figures are those of the same
closed loop.
"""

from __future__ import annotations

import json

import numpy as np
import pytest

from cosim.bench.dmpc import (
    FAST,
    REFERENCE,
    PeerComparison,
    ScalingSpec,
    _json_default,
    bench_dmpc,
)

PEER = "sqp_qrqp"


def test_bench_reports_speedup_agreement_peers_scaling_and_the_floor(built_fmus):
    lines: list[str] = []
    res = bench_dmpc(scenarios=("docking",), duration_s=0.3, backends=(REFERENCE, FAST), fast_repeats=2,
                     scaling=ScalingSpec(ns=(2, 3), steps=2, backends=(FAST,)), peers=PeerComparison((PEER,), 0.15),
                     log=lines.append)
    s = res["scenarios"]["docking"]
    assert s["runs"] == {REFERENCE: 1, FAST: 2}
    # the second fast run and the peer's happened during the reference's closed loop (each run logs when it is done)
    done = [line.split(":")[1].strip().split(" run ")[0] for line in lines if line.startswith("docking:")]
    assert done == [FAST, FAST, f"{PEER} (peer window)", REFERENCE], lines
    ref, fast = s["backends"][REFERENCE], s["backends"][FAST]
    assert ref["speedup"] == 1.0 and ref["max_traj_diff_m"] == 0.0
    # the speedup is the ratio of the two medians of run medians, nothing else
    assert fast["speedup"] == ref["step_ms_p50"] / fast["step_ms_p50"]
    assert fast["step_ms_p50"] == float(np.median(fast["step_ms_p50_per_run"]))
    assert fast["steps"] == 6 and fast["solves_per_step"] == 30  # 2 agents x 15 rounds
    assert fast["max_traj_diff_m"] < 1e-4 and fast["cost_rel_diff"] < 1e-4
    assert fast["repeat_traj_diff_m"] == 0.0  # the same backend twice: the same closed loop
    assert fast["backend_ipopt_fallbacks"] == 0 and fast["error"] is None
    for key in ("speedup", "step_ms_p50", "max_traj_diff_m", "cost_rel_diff"):
        assert key in res and key in res["summary"]["docking"]
    assert res["summary"]["docking"]["speedup_by_backend"][FAST] == fast["speedup"]
    line = res["scaling"][FAST]["line"]
    assert [r["n"] for r in line["rows"]] == [2, 3] and line["rows"][0]["ratio_to_n2"] == 1.0
    assert np.isfinite(line["loglog_slope"])
    for row in line["rows"]:  # every solve is a sensitivity step or at least one Newton iteration
        assert 0.0 <= row["sensitivity_share"] <= 1.0
        assert row["newton_iters_per_solve"] >= 1.0 - row["sensitivity_share"] - 1e-12
    # the peer's row: over its window, against the same first steps of the reference's and the fast backend's runs
    window = s["peer_window"]
    peer = window["rows"][PEER]
    assert window["best_peer"] == PEER and peer["steps"] == 3 and peer["window_s"] == 0.15
    assert peer["fast_step_ms_p50"] > 0 and peer["step_ms_p50"] > 0 and peer["reference_step_ms_p50"] > 0
    assert peer["fast_speedup"] == peer["step_ms_p50"] / peer["fast_step_ms_p50"] == window["fast_speedup_over_best"]
    assert peer["speedup"] == peer["reference_step_ms_p50"] / peer["step_ms_p50"]
    assert peer["within_tolerance"] and peer["max_traj_diff_m"] < 1e-6 and peer["backend_ipopt_fallbacks"] == 0
    assert res["summary"]["docking"]["best_peer"] == PEER
    # the floor: a Riccati sweep's flops at the measured rates, against the fast backend's round
    floor = res["floor"]
    assert floor["sweep_flops"] > 0 and floor["floor_us"] == floor["sweep_flops"] / (floor["peak_gflops"] * 1e3)
    assert floor["fast_round_us"]["docking"] == fast["step_ms_p50"] / fast["solves_per_step"] * 1e3
    json.loads(json.dumps(res, default=_json_default))  # what --json writes


def test_a_peer_window_longer_than_the_closed_loop_is_refused_before_anything_runs():
    with pytest.raises(ValueError, match="peer window 1 s is longer than the closed loop of 0.5 s"):
        bench_dmpc(scenarios=("docking",), duration_s=0.5, peers=PeerComparison((PEER,), 1.0), scaling=None,
                   floor=False)


def test_bench_refuses_an_unknown_scaling_backend_before_running_anything():
    from typer.testing import CliRunner

    from cosim.cli.app import app

    result = CliRunner().invoke(app, ["bench", "--scaling-backend", "nope"])
    assert result.exit_code != 0
    assert "--scaling-backend" in result.output and "'nope'" in result.output and "newton_sens" in result.output


@pytest.mark.parametrize("args, named", [(["--peer", "nope"], "--peer"),
                                         (["dmpc", "--duration", "1", "--peer-window", "2"], "--peer-window")])
def test_bench_refuses_an_unknown_peer_or_a_peer_window_beyond_the_loop_before_running_anything(args, named):
    from typer.testing import CliRunner

    from cosim.cli.app import app

    result = CliRunner().invoke(app, ["bench", *args])
    assert result.exit_code == 2, result.output
    assert named in result.output


def test_bench_scaling_runs_the_scaling_table_alone_over_the_steps_asked(built_fmus, tmp_path):
    from typer.testing import CliRunner

    from cosim.cli.app import app

    out = tmp_path / "scaling.json"
    result = CliRunner().invoke(app, ["bench", "scaling", "--steps", "3", "--n", "2", "--n", "3", "--json", str(out)])
    assert result.exit_code == 0, result.output
    assert "3 control steps" in result.output
    res = json.loads(out.read_text())
    assert res["steps"] == 3
    for topo in ("line", "ring"):
        rows = res["scaling"][FAST][topo]["rows"]
        assert [r["n"] for r in rows] == [2, 3]
        assert all(r["backend_ipopt_fallbacks"] == 0 and r["step_ms_p50"] > 0 for r in rows)
    refused = CliRunner().invoke(app, ["bench", "scaling", "--backend", "nope"])
    assert refused.exit_code != 0 and "--backend" in refused.output and "'nope'" in refused.output
