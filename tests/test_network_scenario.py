"""Scenarios over the emulated modem network: identity with the ideal link, accounting, degradation."""

from __future__ import annotations

import json

import numpy as np
import pyarrow.parquet as pq
import pytest

from cosim.clock import to_ns
from cosim.config.scenario import load_scenario
from cosim.errors import ConfigError
from cosim.loop.session import run_scenario, scenario_loop
from cosim.negotiation.transports import make_transport
from cosim.plant.local import open_local_plant
from links.negotiation.codec import NegotiationEncoder, WireMessage

# Link tests, not solver tests: the reference backend, no code generation for these shapes.
SMALL = ["controller.N=10", "controller.L=4", "controller.backend=ipopt"]


def test_ideal_preset_is_the_in_process_link_to_the_last_bit(small_closed_loop):
    direct, _ = small_closed_loop([])
    over_network, loop = small_closed_loop(["network.preset=ideal", "network.encoding=float64"])
    assert direct.keys() == over_network.keys()
    for column in direct:
        np.testing.assert_array_equal(direct[column], over_network[column], err_msg=column)
    comm = loop.controller.transport.communication_metrics(1.0)
    assert comm["messages_sent"] == comm["messages_delivered"] == 2 * 20 * 4
    assert comm["frames_rejected"] == 0


def test_paper_table1_payload_is_1728_kbit_per_s_per_vehicle(tmp_path, fmu_paths):
    cfg = load_scenario("paper_table1", ["network.preset=ideal"], duration_s=0.25)
    metrics = run_scenario(cfg, tmp_path, fmu_paths, figures=False)
    for vehicle in ("v1", "v2"):
        assert metrics["payload_bits_per_s"][vehicle] == pytest.approx(1.728e6, rel=0.01)
        # MAVLink framing (header, fragment fields, CRC, signature) comes on top.
        assert metrics["wire_bits_per_s"][vehicle] > metrics["payload_bits_per_s"][vehicle]
    assert metrics["stale_rounds"] == 0 and metrics["messages_dropped"] == 0
    events = pq.read_table(tmp_path / "events.parquet").to_pydict()
    assert events["event"].count("delivery") == metrics["messages_delivered"]


def test_acoustic_modem_degrades_the_negotiation(tmp_path, fmu_paths):
    cfg = load_scenario("docking", SMALL + ["network.preset=acoustic_evologics_s2c_r"], duration_s=2.0)
    metrics = run_scenario(cfg, tmp_path, fmu_paths)
    assert metrics["status"] == "ok"
    rounds = 2 * 40 * 4
    assert metrics["stale_rounds"] > 0.9 * rounds  # almost nothing arrives by the next round
    for vehicle in ("v1", "v2"):
        assert metrics["wire_bits_per_s"][vehicle] <= 13_900 * 1.001  # capped by the modem bitrate
    events = pq.read_table(tmp_path / "events.parquet").to_pydict()
    assert "drop" in events["event"] or metrics["messages_delivered"] < metrics["messages_sent"]
    for name in ("latency_histogram", "losses", "bitrate"):
        assert (tmp_path / "figures" / f"{name}.png").stat().st_size > 5000
    assert json.loads((tmp_path / "metrics.json").read_text())["config"]["network"]["preset"] == "acoustic_evologics_s2c_r"


def test_forged_frames_are_rejected_counted_and_logged(fmu_paths):
    cfg = load_scenario("docking", SMALL + ["network.preset=ideal"], duration_s=0.05)
    with open_local_plant(cfg, fmu_paths) as plant:
        loop = scenario_loop(cfg, plant)
        transport = loop.controller.transport
        transport.update_positions(plant.states())
        forger = NegotiationEncoder(2, "not-the-scenario-key")
        wire = WireMessage(2, 0, 0, np.zeros((10, 3)), np.zeros((10, 3)))
        frames = forger.encode(wire, 0).frames
        transport.network.offer(0, 2, (1,), list(frames), 999)
        assert transport.deliveries_until(0) == []
    assert transport.frames_rejected() == len(frames)
    table = transport.events_table().to_pydict()
    assert table["event"].count("rejected") == len(frames)
    assert set(c for e, c in zip(table["event"], table["cause"]) if e == "rejected") == {"bad_signature"}


def test_charged_solver_time_delays_the_sends(small_closed_loop):
    _, loop = small_closed_loop(["network.preset=ideal", "network.charge_solver_time=true"], duration_s=0.1)
    events = loop.controller.transport.events_table().to_pydict()
    sends = [t for t, e in zip(events["time_ns"], events["event"]) if e == "send"]
    period = to_ns(0.05)
    grid = {period * k // 4 for k in range(4)} | {period + period * k // 4 for k in range(4)}
    assert any(t not in grid for t in sends)  # send = round start + measured solve time
    assert all(t >= 0 for t in sends) and sends == sorted(sends)


def test_a_solve_longer_than_the_period_delays_the_next_step(fmu_paths):
    """With charged solver time an overrun pushes the next step's sends back: send times never go back."""
    cfg = load_scenario("docking", SMALL + ["network.preset=ideal", "network.charge_solver_time=true"], duration_s=0.15)
    with open_local_plant(cfg, fmu_paths) as plant:
        loop = scenario_loop(cfg, plant)
        agent = loop.controller.agents["v1"]
        solve, calls = agent.solver.solve, []

        def first_solve_overruns(*args, **kwargs):  # the first solve is charged 1.5 control periods
            result = solve(*args, **kwargs)
            if not calls:
                result.solve_time_s += 0.075
            calls.append(result)
            return result

        agent.solver.solve = first_solve_overruns
        outcome = loop.run(cfg.control_steps())
    assert outcome.error is None and loop.recorder.rows == 3
    events = loop.controller.transport.events_table().to_pydict()
    sends = [t for t, e in zip(events["time_ns"], events["event"]) if e == "send"]
    assert sends == sorted(sends)
    # step 0 ran one round (v1 sent at 75 ms), and step 1 could only start then: nothing sent in between
    assert loop.controller.rounds_skipped >= cfg.controller.L - 1
    assert not [t for t in sends if to_ns(0.05) <= t < to_ns(0.075)] and max(sends) > to_ns(0.075)


@pytest.mark.parametrize(
    "override, expected",
    [
        (["network.preset=acoustic_nope"], "network.preset: unknown preset 'acoustic_nope'; known presets: ideal, optical_bluecomm200"),
        (["network.preset=ideal", "network.bitrate_bps=-5"], "network.bitrate_bps"),
        (["network.preset=ideal", "network.loss={kind: bernoulli, p: 1.5}"], "network.loss"),
        (["network.preset=ideal", "network.loss={kind: gilbert_elliott, p: 0.1, r: -0.2}"], "network.loss"),
        (["network.preset=ideal", "network.mtu_bytes=10", "network.frame_overhead_bytes=20"], "network.mtu_bytes"),
        # fragments smaller than the smallest signed frame, or more than 255 of them: refused before t = 0
        (["network.preset=optical_bluecomm200", "network.mtu_bytes=60"], "network.mtu_bytes: 60"),
        (["network.preset=optical_bluecomm200", "network.mtu_bytes=83"], "needs 720 frames of at most 41 bytes"),
        (["network.preset=ideal", "network.encoding=zip"], "network.encoding"),
        (["network.bitrate_bps=1000"], "network.preset"),
        (["network.preset=ideal", "network.edges={v1->v9: {bitrate_bps: 10}}"], "network.edges"),
    ],
)
def test_bad_network_input_names_the_field(override, expected):
    with pytest.raises(ConfigError, match=expected.replace(".", r"\.").replace("[", r"\[")):
        load_scenario("docking", override)


def test_per_edge_overrides_reach_the_links():
    cfg = load_scenario("docking", ["network.preset=acoustic_evologics_s2c_r", "network.edges={v1->v2: {bitrate_bps: 2000}}"])
    transport = make_transport(cfg.resolved_network(), {"v1": ("v2",), "v2": ("v1",)}, cfg.seed)
    assert transport.network.link(1, 2).bitrate_bps == 2000
    assert transport.network.link(2, 1).bitrate_bps == 13_900
