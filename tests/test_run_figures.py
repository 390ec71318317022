"""Campaign and tuning runs write no per-run figures unless asked (issue 22 §3)."""

from __future__ import annotations

from cosim.campaign.spec import campaign_from_dict
from cosim.config.scenario import load_scenario
from cosim.tune.evaluate import run_task


def _campaign(**extra):
    spec = {"name": "f", "base": "docking", "set": {"duration_s": 0.3}, "sweep": {"axes": {"controller.L": [1, 2]}}}
    return campaign_from_dict(spec | extra)


def test_a_campaign_writes_no_run_figures_unless_its_file_or_the_option_asks():
    plain = _campaign()
    assert plain.spec.figures is False
    asked = _campaign(figures=True)
    assert asked.spec.figures is True and asked.with_figures(False).spec.figures is False
    assert plain.with_figures(True).spec.figures is True
    assert [c.run_id for c in plain.with_figures(True).cases] == [c.run_id for c in plain.cases]


def test_a_tuning_run_asks_for_no_figures():
    cfg = load_scenario("docking", duration_s=0.3)
    assert run_task(cfg, 0, 0, {}, None)["figures"] is False
