"""Thruster command path in simulation: frames drive the plant, config errors, MANUAL_CONTROL path."""

from __future__ import annotations

import uuid

import can
import numpy as np
import pytest
from dronecan.transport import Frame, Transfer

from cosim.actuation.buses import open_can, vehicle_buses
from cosim.config.scenario import load_scenario
from cosim.errors import ConfigError
from cosim.loop.session import scenario_loop
from cosim.plant.fmu_plant import ThrusterPlant, VehiclePlant
from cosim.plant.local import open_local_plant
from links.dronecan.bus import CanBusConfig
from links.dronecan.esc import INT14_MAX, RAW_COMMAND_DTID, quantize
from links.dronecan.timing import can_frame_bits
from links.errors import BusError

# A cheap controller keeps these runs short; the physics is the same.
FAST = ["controller.mode=centralized", "controller.backend=ipopt", "controller.N=10"]


def run(cfg, fmu_paths, **kw):
    with open_local_plant(cfg, fmu_paths, **kw) as plant:
        loop = scenario_loop(cfg, plant)
        outcome = loop.run(cfg.control_steps())
        extra = {}
        if isinstance(plant.fmus, ThrusterPlant):
            path = plant.controller_side.command_path
            extra = {"inputs": plant.fmus.thruster_inputs(), "metrics": plant.metrics(), "slaves": plant.fmus.slaves,
                     "log": path.log if hasattr(path, "log") else None, "path": path}
    assert outcome.error is None
    return loop.recorder.arrays(), extra


@pytest.fixture(scope="module")
def direct_and_dronecan(fmu_paths):
    direct = run(load_scenario("docking", FAST + ["actuation.mode=direct"], 2.0), fmu_paths)
    dronecan = run(load_scenario("docking", FAST + ["actuation.mode=dronecan"], 2.0), fmu_paths, keep_history=True)
    return direct, dronecan


def test_make_plant_picks_the_path(fmu_paths):
    with open_local_plant(load_scenario("docking", [], 0.1), fmu_paths) as plant:
        assert isinstance(plant.fmus, VehiclePlant)
    with open_local_plant(load_scenario("docking", ["actuation.mode=dronecan"], 0.1), fmu_paths) as plant:
        assert isinstance(plant.fmus, ThrusterPlant)
        system = plant.fmus.system
        assert {f"v1.{k}" for k in ("esc", "thrusters", "vehicle")} <= set(system.instance_names)
        assert "v1.thrusters.tau_N -> v1.vehicle.tau_N" in [str(c) for c in system.connections]
        assert "v1.esc.cmd4 -> v1.thrusters.cmd4" in [str(c) for c in system.connections]


def test_dronecan_path_tracks_direct_path(direct_and_dronecan):
    (direct, _), (dronecan, extra) = direct_and_dronecan
    for v in ("v1", "v2"):
        for s in ("N", "E"):
            assert np.max(np.abs(direct[f"{v}.{s}"] - dronecan[f"{v}.{s}"])) < 0.02
        assert np.max(np.abs(direct[f"{v}.psi"] - dronecan[f"{v}.psi"])) < 0.03
    # ...but it is not the same trajectory: quantization, frame timing and thruster lag act.
    assert np.max(np.abs(direct["v1.N"] - dronecan["v1.N"])) > 1e-5
    m = extra["metrics"]
    assert m["frames_sent"] == 2 * 40 and m["esc_commands_decoded"] == 2 * 40 and m["esc_frames_dropped"] == 0


def test_thruster_inputs_are_decoded_int14_over_8191(direct_and_dronecan):
    _, (_, extra) = direct_and_dronecan
    log = extra["log"]
    for v in ("v1", "v2"):
        slave = extra["slaves"][v]
        raw_sent = log.raw[v]
        commanded = np.array(log.commanded[v])
        # What went on the wire is the allocator's command, quantized to int14.
        assert [list(r) for _, r in slave.raw_history] == raw_sent
        np.testing.assert_array_equal(np.array(raw_sent) / INT14_MAX, quantize(commanded))
        # What the thruster FMU holds at the end is the last decoded command, exactly.
        np.testing.assert_array_equal(extra["inputs"][v], np.array(raw_sent[-1][:4]) / INT14_MAX)
        # Timing rule: a command acts from the first 1 ms thruster step at or after its arrival.
        arrivals = [at for at, _ in slave.raw_history]
        effective = [t for t, _ in slave.history]
        assert effective == [-(-at // 1_000_000) * 1_000_000 for at in arrivals]
        assert all(0 < at % 50_000_000 < 1_000_000 for at in arrivals)


def test_shared_bus_serializes_vehicles_frames(direct_and_dronecan):
    _, (_, extra) = direct_and_dronecan
    a1 = [at for at, _ in extra["slaves"]["v1"].raw_history]
    a2 = [at for at, _ in extra["slaves"]["v2"].raw_history]
    assert all(t2 > t1 for t1, t2 in zip(a1, a2))  # v2's frame waits behind v1's
    assert all(131_000 <= t1 % 50_000_000 <= 155_000 for t1 in a1)  # one 8-byte frame at 1 Mbit/s


def test_links_default_thruster_count_is_the_geometry_s():
    from controllers.thrusters import THRUSTER_COUNT
    from links.dronecan.node import DEFAULT_THRUSTER_COUNT

    assert DEFAULT_THRUSTER_COUNT == THRUSTER_COUNT


def test_can_frame_bits():
    frame = can.Message(arbitration_id=0x1040600A, data=bytes(8), is_extended_id=True)
    assert 131 <= can_frame_bits(frame) <= 155
    assert can_frame_bits(can.Message(arbitration_id=0x555, data=b"", is_extended_id=False)) >= 47
    alternating = can.Message(arbitration_id=0x0AAAAAAA, data=bytes([0x55] * 8), is_extended_id=True)
    zeros = can.Message(arbitration_id=0, data=bytes(8), is_extended_id=True)
    assert can_frame_bits(zeros) > can_frame_bits(alternating)  # stuff bits


def test_frames_are_decodable_by_dronecan(fmu_paths):
    """A sniffer on the virtual bus decodes every RawCommand with dronecan's own parser."""
    channel = f"test-act-{uuid.uuid4().hex}"
    cfg = load_scenario("docking", FAST + ["actuation.mode=dronecan", f"actuation.bus.channel={channel}"], 0.3)
    sniffer = can.Bus(interface="virtual", channel=channel, receive_own_messages=False)
    try:
        _, extra = run(cfg, fmu_paths, keep_history=True)
        frames = []
        while (m := sniffer.recv(timeout=0.05)) is not None:
            frames.append(m)
    finally:
        sniffer.shutdown()
    decoded = {10: [], 11: []}
    for m in frames:
        if (m.arbitration_id >> 8) & 0xFFFF != RAW_COMMAND_DTID:
            continue
        transfer = Transfer()
        transfer.from_frames([Frame(message_id=m.arbitration_id, data=bytes(m.data))])
        decoded[transfer.source_node_id].append(list(transfer.payload.cmd))
    assert decoded[10] == extra["log"].raw["v1"] and decoded[11] == extra["log"].raw["v2"]


def test_mavlink_path_tracks_direct_path(fmu_paths, direct_and_dronecan):
    (direct, _), _ = direct_and_dronecan
    port = 15000 + uuid.uuid4().int % 2000 * 2
    cfg = load_scenario("docking", FAST + ["actuation.mode=mavlink", f"actuation.mavlink.base_port={port}"], 2.0)
    mav, extra = run(cfg, fmu_paths)
    for v in ("v1", "v2"):
        assert np.max(np.abs(direct[f"{v}.N"] - mav[f"{v}.N"])) < 0.02
        slave = extra["slaves"][v]
        assert slave.received == 40
        # The plant side saw tau quantized to 1/1000 of full stick, nothing else.
        taus = np.column_stack([mav[f"{v}.tau_{k}"] for k in "XYN"])
        expected = np.rint(np.clip(taus / [5, 5, 1.5], -1, 1) * 1000) / 1000 * [5, 5, 1.5]
        np.testing.assert_allclose(np.array(slave.decoded_taus), expected, atol=1e-12)
    assert extra["metrics"]["manual_control_decoded"] == 80


# ----------------------------------------------------------------- bad input
@pytest.mark.parametrize(
    "override, field",
    [
        ("actuation.bus.interface=nosuchcan", "actuation.bus.interface"),
        ("actuation.bus.interface=udp_multicast", "actuation.bus"),
        ("actuation.esc_indices=[0, 1, 2]", "actuation.esc_indices"),
        ("actuation.esc_indices=[0, 1, 1, 2]", "actuation.esc_indices"),
        ("actuation.mode=canfd", "actuation.mode"),
        ("actuation.thruster_step_s=-1", "actuation.thruster_step_s"),
    ],
)
def test_bad_actuation_config_names_the_field(override, field):
    with pytest.raises(ConfigError) as info:
        load_scenario("docking", ["actuation.mode=dronecan", override])
    assert field in str(info.value)
    if "udp_multicast" in override:
        assert "needs a channel" in str(info.value)


def test_bad_layout_fails_before_any_frame(fmu_paths):
    with pytest.raises(ConfigError, match="actuation.thruster_step_s"):
        open_local_plant(load_scenario("docking", ["actuation.mode=dronecan", "actuation.thruster_step_s=0.003"]), fmu_paths)
    with pytest.raises(ConfigError, match="esc_node_id"):
        open_local_plant(load_scenario("docking", ["actuation.mode=dronecan", "actuation.esc_node_id=11"]), fmu_paths)
    with pytest.raises(ConfigError, match="actuation.bus.interface"):
        open_local_plant(load_scenario("docking", ["actuation.mode=dronecan", "actuation.bus={interface: udp_multicast, channel: 239.1.1.1}"]), fmu_paths)
    with pytest.raises(ConfigError, match="actuation.vehicles"):
        vehicle_buses(load_scenario("docking", ["actuation.mode=dronecan", "actuation.vehicles={v9: {channel: x}}"]).actuation, ["v1", "v2"])


def test_opening_a_missing_socketcan_bus_names_it():
    with pytest.raises(BusError, match="can0"):
        open_can(CanBusConfig(interface="socketcan", channel="can0"), "can0")


def test_esc_slave_decodes_and_times_out_like_an_esc():
    """Real-time ESC side: a RawCommand acts at the next step; silence for the timeout -> zero thrust."""
    from cosim.actuation.esc import EscSlave
    from links.dronecan.esc import EscEndpoint, RawCommandSender

    channel = f"test-esc-{uuid.uuid4().hex}"
    tx = can.Bus(interface="virtual", channel=channel, receive_own_messages=False)
    rx = can.Bus(interface="virtual", channel=channel, receive_own_messages=False)
    try:
        now = [100.0]
        slave = EscSlave("v1.esc", EscEndpoint(rx, 20, accept_from=10), clock=lambda: now[0])
        RawCommandSender(tx, 11).send([1.0, 1.0, 1.0, 1.0])  # another vehicle's controller: ignored
        RawCommandSender(tx, 10).send([0.5, -0.25, 1.5, -2.0])
        slave.do_step(0, 1_000_000)
        np.testing.assert_array_equal(slave.current, quantize([0.5, -0.25, 1.0, -1.0]))
        assert slave.decoded == 1 and not slave.expire(0.05)
        now[0] += 0.05
        assert not slave.expire(0.05)  # exactly the timeout: still commanded
        now[0] += 0.03
        assert slave.expire(0.05) and not slave.expire(0.05)
        np.testing.assert_array_equal(slave.current, np.zeros(4))
    finally:
        tx.shutdown()
        rx.shutdown()
