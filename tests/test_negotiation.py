"""Negotiation protocols: the delay-tolerant protocol against Algorithm 1, fresh data, config errors, docking_acoustic."""

from __future__ import annotations

import numpy as np
import pyarrow.parquet as pq
import pytest

from controllers.agent import DmpcAgent
from cosim.config.base import read_yaml
from cosim.config.problem import build_problem
from cosim.config.scenario import load_scenario, resolve_scenario_path
from cosim.errors import ConfigError
from cosim.loop.session import run_scenario
from cosim.results.metrics import positions


def delay_tolerant(period: int) -> list[str]:
    return [f"negotiation={{protocol: delay_tolerant, rounds_per_step: 4, send_period_rounds: {period}}}"]


def test_delay_tolerant_protocol_converges_to_the_paper_as_its_send_period_goes_to_one_round(small_closed_loop):
    paper, _ = small_closed_loop([], 1.5)
    deviations = []
    for period in (8, 4, 2, 1):
        run, _ = small_closed_loop(delay_tolerant(period), 1.5)
        deviations.append(float(np.abs(positions(run, ["v1", "v2"]) - positions(paper, ["v1", "v2"])).max()))
        if period == 1:  # one send per round on the ideal link: Algorithm 1 to the last bit
            assert run.keys() == paper.keys()
            for column in paper:
                np.testing.assert_array_equal(run[column], paper[column], err_msg=column)
    assert deviations[-1] == 0.0
    assert all(a > b for a, b in zip(deviations, deviations[1:])), deviations
    assert deviations[0] > 1e-4  # a real difference to converge from


def test_paper_rounds_on_the_ideal_link_use_data_one_round_old(small_closed_loop):
    _, loop = small_closed_loop([], 0.5)
    metrics = loop.controller.negotiation_metrics(0.5)
    assert metrics["data_age_ms_p50"] == pytest.approx(50.0 / 4, abs=1e-6)  # sent at the previous round's start
    assert metrics["data_age_ms_p99"] == pytest.approx(50.0 / 4, abs=1e-6)
    # every round of every step steps the duals with neighbour data, except the very first round
    assert metrics["dual_updates_per_s"]["v1"] == pytest.approx(4 / 0.05, rel=0.01)


def test_sending_every_fourth_round_steps_the_duals_only_with_fresh_data(small_closed_loop):
    _, loop = small_closed_loop(delay_tolerant(4), 1.0)
    metrics = loop.controller.negotiation_metrics(1.0)
    for name in ("v1", "v2"):
        assert metrics["messages_transmitted"][name] == 20  # one in four of 80 rounds
        assert metrics["dual_updates_per_s"][name] == pytest.approx(20.0)  # one step per fresh message
    # a plan sent at a round's start is used by the next four rounds' solves: 12.5 to 50 ms old
    assert metrics["data_age_ms_p50"] == pytest.approx(31.25, abs=6.25 + 1e-6)
    assert metrics["data_age_ms_max"] == pytest.approx(50.0, abs=1e-6)


def test_event_triggered_sending_sends_less_and_keeps_alive(small_closed_loop):
    _, loop = small_closed_loop(["negotiation={protocol: delay_tolerant, send_threshold_m: 0.05, keepalive_rounds: 10}"],
                          2.0)
    sent = loop.controller.negotiation_metrics(2.0)["messages_transmitted"]
    assert all(4 <= count < 40 for count in sent.values()), sent  # 40 rounds: fewer sends, at least the keep-alives


def test_a_duplicate_or_older_message_is_never_applied_twice():
    problem = build_problem(load_scenario("docking", ["controller.N=10", "controller.backend=ipopt"]))
    receiver = DmpcAgent(problem, "v1", "ipopt", scaled_dual_steps=True)
    sender = DmpcAgent(problem, "v2", "ipopt")
    for agent in (receiver, sender):
        agent.begin_step(0, problem.initial_state(agent.name))
    receiver.solve_round(0)
    first = sender.solve_round(0)
    assert receiver.receive(first) is True
    assert receiver.update_duals_with_fresh_data({"v2": 1.0}) is True
    duals = {k: v.copy() for k, v in receiver.lam.items()}
    assert receiver.receive(first) is False  # a duplicate
    assert receiver.update_duals_with_fresh_data({"v2": 1.0}) is False
    assert all(np.array_equal(duals[k], receiver.lam[k]) for k in duals)
    sender.begin_step(1, problem.initial_state("v2"))
    newer = sender.solve_round(0)
    assert receiver.receive(newer) is True and receiver.receive(first) is False  # an older one after a newer one
    assert receiver.inbox["v2"] is newer
    assert receiver.counters.dual_updates == 1


def test_a_plan_outside_the_quantised_ranges_is_not_sent_but_counted_and_logged(small_closed_loop):
    tight = "network.encoding={kind: quantised, knots: 4, position: {range: 0.3, bits: 8}}"
    _, loop = small_closed_loop(["network.preset=ideal", tight], 1.0)
    transport = loop.controller.transport
    comm = transport.communication_metrics(1.0)
    assert comm["messages_unencodable"] > 0
    assert comm["messages_sent"] == 2 * (2 * 20 * 4 - comm["messages_unencodable"]) // 2
    events = transport.events_table().to_pydict()
    assert events["event"].count("unencodable") == comm["messages_unencodable"]
    assert set(c for e, c in zip(events["event"], events["cause"]) if e == "unencodable") == {"out_of_range"}


@pytest.mark.parametrize(
    "override, expected",
    [
        (["network.preset=acoustic_evologics_s2c_r", "network.encoding=quantised:6", "network.mac={kind: tdma, slot_ms: 50}"],
         "network.mac.slot_ms: 50 ms is shorter than one message's air time 67.914 ms + guard 66.667 ms"),
        (["network.preset=acoustic_evologics_s2c_r",
          "network.encoding={kind: quantised, knots: 6, position: {range: 20, bits: 33}}"],
         "network.encoding.position.bits: expected an integer 2..32, got 33"),
        (["network.preset=acoustic_evologics_s2c_r",
          "network.encoding={kind: quantised, knots: 6, position: {range: 20, bits: 8, resolution: 0.01}}"],
         "network.encoding.position: 8 bits over +-20 m give a quantum of 0.1569 m, coarser than the declared resolution"),
        (["network.preset=acoustic_evologics_s2c_r", "network.mac=csma"],
         "network.mac: csma arbitrates a channel every node hears; it needs topology shared_medium, not per_edge"),
        (["network.preset=acoustic_evologics_s2c_r", "network.mac=fdma"], "network.mac.kind: unknown MAC 'fdma'"),
        (["network.preset=acoustic_evologics_s2c_r", "network.mac={kind: tdma, schedule: [v1, v3]}"],
         "network.mac.schedule: unknown node"),
        (["network.mac=tdma"], "network.preset: link parameters ['mac'] need a preset"),
        (["negotiation.protocol=gossip"], "negotiation.protocol"),
        (["negotiation={protocol: paper, send_period_rounds: 3}"], "belong to protocol delay_tolerant"),
        (["negotiation={protocol: delay_tolerant, keepalive_rounds: 5}"], "keepalive_rounds: needs send_threshold_m"),
    ],
)
def test_bad_protocol_input_names_the_field_before_anything_runs(override, expected):
    with pytest.raises(ConfigError, match=expected.replace(".", r"\.").replace("[", r"\[").replace("+", r"\+")):
        load_scenario("docking", override)


def test_docking_acoustic_is_docking_with_a_protocol_section():
    """Same geometry and tuning as `docking`: only the network and negotiation (and the names) differ."""
    docking = read_yaml(resolve_scenario_path("docking"))
    acoustic = read_yaml(resolve_scenario_path("docking_acoustic"))
    different = {"name", "description", "network", "negotiation"}
    assert {k: v for k, v in docking.items() if k not in different} == {k: v for k, v in acoustic.items() if k not in different}
    assert acoustic["network"]["preset"] == "acoustic_evologics_s2c_r"
    assert acoustic["network"]["loss"] == {"kind": "bernoulli", "p": 0.03}


@pytest.mark.slow
def test_docking_acoustic_smoke_run(tmp_path, fmu_paths):
    cfg = load_scenario("docking_acoustic", duration_s=4.0)
    metrics = run_scenario(cfg, tmp_path, fmu_paths, figures=False)
    assert metrics["status"] == "ok"
    bitrate = 13_900
    for name in ("v1", "v2"):
        assert 0 < metrics["wire_bits_per_s"][name] <= 5760
        assert metrics["dual_updates_per_s"][name] > 1  # fresh data arrives: the half-duplex deadlock is gone
    assert 0 < metrics["channel_utilization"] < 1
    assert metrics["max_concurrent_transmissions"] == 1 and metrics["medium_peak_bits_per_s"] <= bitrate
    assert 0 < metrics["data_age_ms_p50"] <= metrics["data_age_ms_p99"] < 1000
    assert metrics["messages_dropped_by_cause"]["half_duplex"] == metrics["messages_dropped_by_cause"]["collision"] == 0
    events = pq.read_table(tmp_path / "events.parquet").column("event").to_pylist()
    assert {"slot", "defer", "delivery"} <= set(events)
