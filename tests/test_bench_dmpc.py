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
    Interleaving,
    PeerComparison,
    ScalingSpec,
    _json_default,
    bench_dmpc,
    interleave,
    slice_ratios,
)
from cosim.bench.spread import Spread, verdict

PEER = "sqp_qrqp"


def short_docking(folder) -> str:
    """The `docking` scenario with a horizon of 6 knots, as a file: every generated solver compiles in seconds
    (test_peers.py's shape), where the full horizon's peers take minutes of gcc on a cold cache."""
    import yaml

    from cosim.config.base import read_yaml
    from cosim.config.scenario import resolve_scenario_path

    data = read_yaml(resolve_scenario_path("docking"))
    data["controller"]["N"] = 6
    path = folder / "docking.yaml"
    path.write_text(yaml.safe_dump(data))
    return str(path)


def test_bench_reports_speedup_agreement_peers_scaling_and_the_floor(built_fmus, tmp_path):
    lines: list[str] = []
    docking = short_docking(tmp_path)
    res = bench_dmpc(scenarios=(docking,), duration_s=0.3, backends=(REFERENCE, FAST),
                     scaling=ScalingSpec(ns=(2, 3), steps=2, backends=(FAST,), base=docking),
                     peers=PeerComparison((PEER,), 0.15),
                     interleaving=Interleaving(slice_steps=2, reference_window_s=0.15), breakdown_window_s=0.1,
                     log=lines.append)
    s = res["scenarios"][docking]
    ref, fast = s["backends"][REFERENCE], s["backends"][FAST]
    # ipopt is timed over its window, interleaved; its whole closed loop ran in another process, to the same bits
    assert ref["steps"] == 3 and fast["steps"] == 6 and s["reference_window_s"] == 0.15
    assert s["reference_separate_process"] and s["reference_repeat_diff_m"] == 0.0
    assert ref["speedup"] == 1.0 and ref["max_traj_diff_m"] == 0.0
    # the speedup is the median of one ratio per slice (3 steps of ipopt in slices of 2: 2 slices)
    assert fast["speedup_spread"]["n"] == 2 and fast["speedup"] == fast["speedup_spread"]["median"]
    assert fast["speedup_spread"]["min"] <= fast["speedup"] <= fast["speedup_spread"]["max"]
    assert fast["solves_per_step"] == 30  # 2 agents x 15 rounds
    assert fast["max_traj_diff_m"] < 1e-4 and fast["cost_rel_diff"] < 1e-4  # against the whole reference loop
    assert fast["backend_ipopt_fallbacks"] == 0 and fast["error"] is None
    for key in ("speedup", "step_ms_p50", "max_traj_diff_m", "cost_rel_diff"):
        assert key in res and key in res["summary"][docking]
    summary = res["summary"][docking]
    assert summary["speedup_by_backend"][FAST] == fast["speedup"]
    assert summary["speedup_verdict"].startswith("no verdict")  # 2 slices: fewer than a verdict needs
    line = res["scaling"][FAST]["line"]
    assert [r["n"] for r in line["rows"]] == [2, 3] and line["rows"][0]["ratio_to_n2"] == 1.0
    assert np.isfinite(line["loglog_slope"])
    for row in line["rows"]:  # every solve is a sensitivity step or at least one Newton iteration
        assert 0.0 <= row["sensitivity_share"] <= 1.0
        assert row["newton_iters_per_solve"] >= 1.0 - row["sensitivity_share"] - 1e-12
    # the peer's row: over its window, interleaved with the same first steps of the reference's and fast's loops
    window = s["peer_window"]
    peer = window["rows"][PEER]
    assert window["best_peer"] == PEER and peer["steps"] == 3 and peer["window_s"] == 0.15
    assert peer["fast_step_ms_p50"] > 0 and peer["step_ms_p50"] > 0 and peer["reference_step_ms_p50"] > 0
    assert peer["fast_speedup"] == peer["fast_speedup_spread"]["median"] == window["fast_speedup_over_best"]
    assert peer["speedup"] == peer["speedup_spread"]["median"] and peer["speedup_spread"]["n"] == 2
    assert peer["within_tolerance"] and peer["max_traj_diff_m"] < 1e-6 and peer["backend_ipopt_fallbacks"] == 0
    assert summary["best_peer"] == PEER and summary["fast_speedup_over_best_peer_verdict"].startswith("no verdict")
    # the breakdown: generated calls, the solver's Python and the rest add up to the total per agent and round
    b = s["breakdown"]
    assert b["rounds"] == 2 * 30 and b["generated"]["newton"]["calls_per_round"] > 0
    assert b["total_us"] == pytest.approx(b["generated_us"] + b["solver_python_us"] + b["outside_solver_us"])
    assert 0 < b["generated_us"] < b["solver_us"] < b["total_us"]
    assert b["profile"]["allocating_calls_per_round"]["copy"] > 0 and b["profile"]["top_own_time"]
    # the floor: a Riccati sweep's flops at the measured rates, against the fast backend's round
    floor = res["floor"]
    assert floor["sweep_flops"] > 0 and floor["floor_us"] == floor["sweep_flops"] / (floor["peak_gflops"] * 1e3)
    assert floor["fast_round_us"][docking] == fast["step_ms_p50"] / fast["solves_per_step"] * 1e3
    json.loads(json.dumps(res, default=_json_default))  # what --json writes


class _Counted:
    """A stand-in for a closed loop that only counts its steps (the scheduler's order is what is tested)."""

    def __init__(self, label, total, order):
        self.label, self.total, self._order = label, total, order
        self.outcome = type("Outcome", (), {"steps": 0})()

    @property
    def done(self):
        return self.outcome.steps >= self.total

    def advance(self, n):
        n = min(n, self.total - self.outcome.steps)
        if n:
            self._order.append((self.label, self.outcome.steps))
            self.outcome.steps += n


def test_interleave_runs_the_same_steps_of_every_loop_in_turn_and_rotates_who_goes_first():
    order: list = []
    interleave([_Counted("A", 6, order), _Counted("B", 6, order), _Counted("C", 2, order)], 2)
    # slice j covers steps 2j.. of every loop; C (a shorter window) drops out after its one slice
    assert order == [("A", 0), ("B", 0), ("C", 0), ("B", 2), ("A", 2), ("A", 4), ("B", 4)]


def test_slice_ratios_take_one_ratio_per_slice_over_the_steps_both_ran():
    slow, fast = np.array([10.0, 10, 20, 20, 30]), np.array([1.0, 1, 2, 4, 3, 9, 9])
    assert slice_ratios(slow, fast, 2) == [10.0, 20 / 3, 10.0]


def test_a_spread_meets_a_goal_only_when_all_of_it_is_on_the_goals_side():
    assert verdict(Spread.of([12, 15, 30]), 10) == "meets"
    assert verdict(Spread.of([7, 15, 30]), 10) == "STRADDLES"
    assert verdict(Spread.of([2, 3, 4]), 10) == "MISSES"
    assert verdict(Spread.of([0.4, 0.9, 2.3]), 1.0, higher_is_better=False) == "STRADDLES"
    assert verdict(Spread.of([12, 15]), 10).startswith("no verdict")
    assert Spread.of([3.0, 1.0, 2.0, float("nan")]) == Spread(1.0, 2.0, 3.0, 3)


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


def test_bench_campaign_refuses_fewer_than_two_runs_per_worker_before_running_anything():
    from typer.testing import CliRunner

    from cosim.cli.app import app

    result = CliRunner().invoke(app, ["bench", "campaign", "--runs", "2", "--duration", "0.5"])
    assert result.exit_code == 2, result.output
    assert "--runs" in result.output and "too few" in result.output


def test_bench_campaign_flags_a_speedup_above_the_core_count_as_noise(capsys, monkeypatch):
    from cosim.bench import campaign

    monkeypatch.setattr(campaign.os, "cpu_count", lambda: 2)
    # (pool start-up, campaign wall, failed, one run) per side and repeat: -j 2 once 3.2x faster than -j 1
    results = {1: [(0.1, 3.2, 0, 0.4), (0.1, 2.0, 0, 0.4), (0.1, 2.0, 0, 0.4)],
               2: [(0.1, 1.0, 0, 0.4), (0.1, 1.1, 0, 0.4), (0.1, 1.3, 0, 0.4)]}
    campaign._print_throughput(results, 8, 1.0)
    out = capsys.readouterr().out
    assert "NOISE" in out and "3.20x is impossible" in out
    assert "1.82 (1.54-3.20, n=3)" in out and "STRADDLES the 1.7x goal" in out


def test_timing_the_generated_calls_leaves_the_closed_loop_bit_identical(built_fmus):
    from cosim.bench.dmpc import SteppedLoop
    from cosim.config.scenario import load_scenario
    from cosim.plant.shipped import locate_fmus

    cfg = load_scenario("docking", [f"controller.backend={FAST}"], duration_s=0.15)
    fmus = locate_fmus(cfg.plant.fmi_version)
    plain, timed = SteppedLoop(cfg, fmus, "plain"), SteppedLoop(cfg, fmus, "timed")
    timers = [t for a in timed.loop.controller.agents.values() for t in a.solver.time_generated_calls().values()]
    interleave([plain, timed], 1)
    a, b = plain.close(), timed.close()
    assert a["positions"].shape == b["positions"].shape == (3, 2, 2)
    assert np.array_equal(a["positions"], b["positions"]) and np.array_equal(a["stage_cost"], b["stage_cost"])
    assert sum(t.calls for t in timers) >= 2 * 3  # at least one generated call per agent and step
    assert all(t.seconds >= 0 for t in timers)
