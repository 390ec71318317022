"""``cosim bench tune`` on a tiny run: the figures it promises are there and computed from the runs.

No timing assertions (the machine is shared): only that every figure exists,
that the ratios come from the interleaved pairs, that the warm run built no
agent, and that the replayed traffic is the run's (messages came out).
"""

from __future__ import annotations

import json

from typer.testing import CliRunner

from cosim.bench.spread import pair_ratios
from cosim.cli.app import app


def test_bench_tune_reports_cold_warm_and_the_network_path(tmp_path, built_fmus):
    out = tmp_path / "tune.json"
    result = CliRunner().invoke(app, ["bench", "tune", "--duration", "0.5", "--repeats", "1", "--json", str(out)])
    assert result.exit_code == 0, result.output
    res = json.loads(out.read_text())
    assert res["scenario"] == "docking_acoustic" and res["steps"] == 10 and res["repeats"] == 1
    assert len(res["cold_s"]) == len(res["warm_s"]) == len(res["cold_cpu_s"]) == len(res["warm_cpu_s"]) == 1
    assert len(res["load_averages"]) == 2 and res["cold_cpu_s"][0] > 0 and res["warm_cpu_s"][0] > 0
    assert res["warm_agents_built"] == [0]  # the warm run took both agents from the process's pool
    ratio = res["warm_over_cold"]
    assert ratio["n"] == 1 and ratio["median"] == pair_ratios(res["warm_s"], res["cold_s"])[0]
    assert res["warm_over_cold_cpu"]["median"] == pair_ratios(res["warm_cpu_s"], res["cold_cpu_s"])[0]
    for key in ("network_path_ms_per_step", "events_table_ms_per_step"):
        spread = res[key]
        assert spread["n"] == 3 and 0.0 <= spread["min"] <= spread["median"] <= spread["max"]
    assert res["transport_calls"] > 10 and res["messages_delivered"] > 0
    assert "warm / cold" in result.output and "network path per control step" in result.output
    assert "no verdict" in result.output  # one pair: fewer than a verdict needs
