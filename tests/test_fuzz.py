"""10,000 hostile frames per decoder (``make test-all``; 2,000 in ``make test``), seeded (issue 17): 0 crashes, 0 forgeries, 0 replays, 0 non-finite values accepted.

Each stream mixes genuine frames with junk, corrupted copies, exact repeats,
replays of recent frames, frames from the wrong source and well-formed frames
carrying NaN or infinity, and checks that what the decoder accepts is exactly
the genuine frames, once each, in order. (The negotiation decoder's own
hypothesis fuzz is in ``tests/test_codec.py``.)

What "forgery" and "replay" can mean depends on the wire: the negotiation
frames are signed, DroneCAN and unsigned MAVLink are not. On the last two a
forgery is a frame from a node other than the vehicle's controller, or a
corrupted frame; a replay is an exact repeat, or a frame of the sender's
recent past sent again (within half its sequence window: 15 DroneCAN
transfers, 127 MAVLink frames). An older replay is indistinguishable from new
data without authentication (docs/reliability.md).

The count thresholds below are fractions of :data:`FRAMES` (at 10,000 frames
they are the issue's numbers: > 100 NaN statuses, > 1000 rejected datagrams, ...).
"""

from __future__ import annotations

import math
import socket
import uuid

import can
import dronecan
import numpy as np
from sizes import examples

from links.dronecan.esc import (
    ESC_STATUS_DTID,
    RAW_COMMAND_DTID,
    EscEndpoint,
    EscStatusMonitor,
)
from links.dronecan.transfer import transfer_to_messages
from links.mavlink.connection import free_ports
from links.mavlink.endpoint import GCS_SYSTEM_ID, MAVLINK, MavlinkEndpoint
from links.mavlink.telemetry import usable_state_message

FRAMES = examples(full=10_000, default=2_000)
SEED = 1717


def junk_can_frame(rng: np.random.Generator) -> can.Message:
    """A random frame that is not by chance a RawCommand or Status of the streams under test."""
    while True:
        ident = int(rng.integers(0, 1 << 29))
        if (ident >> 8) & 0xFFFF not in (RAW_COMMAND_DTID, ESC_STATUS_DTID):
            break
    data = bytes(rng.integers(0, 256, int(rng.integers(0, 9)), dtype=np.uint8))
    return can.Message(arbitration_id=ident, data=data, is_extended_id=bool(rng.random() < 0.9))


def status_frames(node: int, tid: int, voltage: float) -> list[can.Message]:
    status = dronecan.uavcan.equipment.esc.Status(error_count=0, voltage=voltage, current=1.5, temperature=300.0,
                                                   rpm=1000, power_rating_pct=10, esc_index=0)
    return transfer_to_messages(status, node, tid)


def corrupted(frames: list[can.Message], rng: np.random.Generator) -> list[can.Message]:
    """The same transfer with one payload byte of a multi-frame transfer flipped (its CRC no longer holds)."""
    k = int(rng.integers(0, len(frames)))
    data = bytearray(frames[k].data)
    data[int(rng.integers(0, max(1, len(data) - 1)))] ^= 0xFF  # (never the tail byte)
    return [*frames[:k], can.Message(arbitration_id=frames[k].arbitration_id, data=bytes(data), is_extended_id=True),
            *frames[k + 1:]]


def test_dronecan_esc_decoders_take_10000_hostile_frames():
    rng = np.random.default_rng(SEED)
    now = [0.0]
    bus = can.Bus(interface="virtual", channel=f"fuzz-{uuid.uuid4().hex}")
    try:
        endpoint = EscEndpoint(bus, node_id=20, accept_from=10, clock=lambda: now[0])
        monitor = EscStatusMonitor(clock=lambda: now[0])
        genuine_commands, accepted_commands, recent = [], [], []
        genuine_status = accepted_status = non_finite_sent = 0
        command_tid = status_tid = 0
        for _ in range(FRAMES):
            kind = rng.random()
            frames: list[can.Message]
            if kind < 0.35:
                frames = [junk_can_frame(rng)]
            elif kind < 0.55:  # the controller's next command
                now[0] += 0.05
                cmd = [int(v) for v in rng.integers(-8192, 8192, 4)]
                frames = transfer_to_messages(dronecan.uavcan.equipment.esc.RawCommand(cmd=cmd), 10, command_tid)
                command_tid += 1
                genuine_commands.append(cmd)
                recent = (recent + [frames])[-15:]
            elif kind < 0.65 and recent:  # the last command again, or a recent one replayed
                frames = recent[-int(rng.integers(1, len(recent) + 1))]
            elif kind < 0.72:  # a well-formed command from another node
                cmd = [int(v) for v in rng.integers(-8192, 8192, 4)]
                frames = transfer_to_messages(dronecan.uavcan.equipment.esc.RawCommand(cmd=cmd), 11, command_tid)
            elif kind < 0.82:  # an ESC's status, genuine
                frames = status_frames(20, status_tid, float(rng.uniform(10, 20)))
                status_tid += 1
                genuine_status += 1
            elif kind < 0.9:  # a status with one byte flipped
                frames = corrupted(status_frames(20, status_tid, 12.0), rng)
                status_tid += 1
            else:  # a well-formed status saying NaN (DSDL's float16 encoder saturates infinity to 65504)
                frames = status_frames(20, status_tid, math.nan)
                status_tid += 1
                non_finite_sent += 1
            for frame in frames:
                sample = endpoint.handle_message(frame)
                if sample is not None:
                    accepted_commands.append(list(sample.raw[:4]))
                fields = monitor.handle_message(frame)
                if fields is not None:
                    assert all(math.isfinite(fields[k]) for k in ("voltage", "current", "temperature"))
                    accepted_status += 1
    finally:
        bus.shutdown()
    assert accepted_commands == genuine_commands  # nothing forged, nothing twice, in order
    assert accepted_status == genuine_status and non_finite_sent > FRAMES // 100 and monitor.counters.non_finite == non_finite_sent
    assert endpoint.counters.duplicate_transfers + endpoint.counters.stale_transfers > FRAMES // 100


def is_ordered_subsequence(items: list, of: list) -> bool:
    it = iter(of)
    return all(any(x == y for y in it) for x in items)


def test_mavlink_command_and_telemetry_decoders_take_10000_hostile_datagrams():
    rng = np.random.default_rng(SEED)
    port = free_ports("127.0.0.1")[0]
    encoder = MAVLINK.MAVLink(None, srcSystem=GCS_SYSTEM_ID, srcComponent=MAVLINK.MAV_COMP_ID_MISSIONPLANNER)
    vehicle = MAVLINK.MAVLink(None, srcSystem=1, srcComponent=MAVLINK.MAV_COMP_ID_AUTOPILOT1)
    genuine, accepted, recent = [], [], []
    nan_states_sent = usable_states = 0
    with MavlinkEndpoint(f"udpin:127.0.0.1:{port}", source_system=1) as receiver, \
            socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as sender:

        def drain() -> None:
            nonlocal usable_states
            while (message := receiver.recv(timeout_s=0.0)) is not None:
                if message.get_type() == "MANUAL_CONTROL" and message.target == 1:
                    accepted.append((message.x, message.y, message.z, message.r))
                elif message.get_type() in ("LOCAL_POSITION_NED", "ATTITUDE") and usable_state_message(message):
                    usable_states += 1

        for k in range(FRAMES):
            kind = rng.random()
            if kind < 0.3:  # noise
                datagram = bytes(rng.integers(0, 256, int(rng.integers(1, 300)), dtype=np.uint8))
            elif kind < 0.5:  # the ground station's next command
                axes = tuple(int(v) for v in rng.integers(-1000, 1001, 4))
                datagram = encoder.manual_control_encode(1, axes[0], axes[1], abs(axes[2]), axes[3], 0).pack(encoder)
                encoder.seq = (encoder.seq + 1) % 256
                genuine.append((axes[0], axes[1], abs(axes[2]), axes[3]))
                recent = (recent + [datagram])[-50:]  # (within half the 8-bit sequence window: see the module docstring)
            elif kind < 0.6 and recent:  # the last command again, or a recent one replayed
                datagram = recent[-int(rng.integers(1, len(recent) + 1))]
            elif kind < 0.7 and recent:  # a command with one byte flipped (its CRC no longer holds)
                datagram = bytearray(recent[-1])
                datagram[int(rng.integers(10, len(datagram) - 2))] ^= 0xFF
                datagram = bytes(datagram)
            elif kind < 0.75 and recent:  # a command cut short
                datagram = recent[-1][: int(rng.integers(1, len(recent[-1])))]
            elif kind < 0.8:  # a well-formed command for another vehicle
                datagram = encoder.manual_control_encode(2, 0, 0, 500, 0, 0).pack(encoder)
                encoder.seq = (encoder.seq + 1) % 256
            else:  # the vehicle's state, a third of it NaN or infinite
                bad = rng.random() < 1 / 3
                value = float(rng.choice([math.nan, math.inf])) if bad else float(rng.uniform(-10, 10))
                if rng.random() < 0.5:
                    msg = vehicle.local_position_ned_encode(k, value, 1.0, 0.0, 0.1, 0.0, 0.0)
                else:
                    msg = vehicle.attitude_encode(k, 0.0, 0.0, value, 0.0, 0.0, 0.01)
                datagram = msg.pack(vehicle)
                vehicle.seq = (vehicle.seq + 1) % 256
                nan_states_sent += bad
            sender.sendto(datagram, ("127.0.0.1", port))
            if k % 50 == 49:
                drain()
        drain()
    # Nothing forged, nothing replayed, in order. (pymavlink parses UDP as a byte stream: a noise datagram
    # that ends in a frame's start can swallow the next genuine frame, so some are lost, never altered.)
    assert is_ordered_subsequence(accepted, genuine), "a frame was accepted that was not sent, or twice"
    assert len(accepted) >= 0.9 * len(genuine), (len(accepted), len(genuine))
    assert nan_states_sent > 3 * FRAMES // 100 and usable_states > 0
    assert sum(receiver.rejected.values()) > FRAMES // 10 and receiver.rejected["duplicate"] + receiver.rejected["stale"] > FRAMES // 100
