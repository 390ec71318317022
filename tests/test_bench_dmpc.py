"""``cosim bench`` (DMPC) on a tiny configuration: the figures it promises are there and consistent.

No timing assertions (the machine is shared): only that the ratios are
computed from the runs, and that the agreement figures are those of the same
closed loop.
"""

from __future__ import annotations

import json

import numpy as np

from benchmarks.dmpc import FAST, REFERENCE, ScalingSpec, _json_default, bench_dmpc


def test_bench_reports_speedup_agreement_and_scaling(built_fmus):
    lines: list[str] = []
    res = bench_dmpc(scenarios=("docking",), duration_s=0.3, backends=(REFERENCE, FAST), fast_repeats=2,
                     scaling=ScalingSpec(ns=(2, 3), steps=2, backends=(FAST,)), log=lines.append)
    s = res["scenarios"]["docking"]
    assert s["runs"] == {REFERENCE: 1, FAST: 2}
    # the second fast run happened during the reference's closed loop (it logs when it is done)
    done = [line.split(":")[1].strip().split(" run ")[0] for line in lines if line.startswith("docking:")]
    assert done == [FAST, FAST, REFERENCE], lines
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
    json.loads(json.dumps(res, default=_json_default))  # what --json writes


def test_bench_refuses_an_unknown_scaling_backend_before_running_anything():
    from typer.testing import CliRunner

    from cosim.cli.app import app

    result = CliRunner().invoke(app, ["bench", "--scaling-backend", "nope"])
    assert result.exit_code != 0
    assert "--scaling-backend" in result.output and "'nope'" in result.output and "newton_sens" in result.output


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
