"""``cosim bench breakdown``: the fast backend's time per agent and round, in its parts, without the whole bench."""

from __future__ import annotations

import json

import pytest


def test_bench_breakdown_prints_the_parts_of_a_round_and_they_add_up(built_fmus, tmp_path):
    from typer.testing import CliRunner

    from cosim.cli.app import app

    out = tmp_path / "breakdown.json"
    result = CliRunner().invoke(app, ["bench", "breakdown", "--window", "0.2", "--json", str(out)])
    assert result.exit_code == 0, result.output
    assert "docking: fast per agent and round" in result.output and "generated code" in result.output
    res = json.loads(out.read_text())
    assert res["rounds"] == 2 * 15 * 4  # two agents, 15 rounds a step, 4 steps of 0.05 s
    assert res["generated_us"] > 0 and res["generated"]["sensitivity"]["calls_per_round"] > 0
    parts = res["generated_us"] + res["solver_python_us"] + res["outside_solver_us"]
    assert parts == pytest.approx(res["total_us"], rel=1e-9)
    assert res["profile"] is None


def test_bench_breakdown_refuses_an_unknown_scenario():
    from typer.testing import CliRunner

    from cosim.cli.app import app

    result = CliRunner().invoke(app, ["bench", "breakdown", "--scenario", "nope"])
    assert result.exit_code != 0 and "unknown scenario 'nope'" in result.output + str(result.exception)
