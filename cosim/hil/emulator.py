"""``cosim esc-emulator``: the ESCs plus the plant of every vehicle, on a CAN bus, in real time.

A separate process for bench tests without hardware. On the bus it behaves like
the vehicles' ESCs: per vehicle an :class:`~links.dronecan.esc.EscEndpoint`
(node ``esc_node_id + k``, accepting RawCommand only from node
``controller_node_id + k``, ESC indices ``esc_indices``) decodes
``esc.RawCommand``; the decoded commands drive that vehicle's ``Thrusters4`` ->
``Vehicle3DOF`` FMUs, stepped against the wall clock (``--step``, 5 ms by
default; the thruster FMU keeps ``actuation.thruster_step_s``). A command acts
from the first thruster step after the emulator read it. With ``--status`` each
RawCommand is answered with ``esc.Status`` (one per ESC). Like a real ESC, a
vehicle whose RawCommands stop for ``--command-timeout`` (0.5 s) gets zero
thrust until the next one. The emulator stops when its parent process exits.

The vehicle state goes back as a real vehicle's navigation would report it:
MAVLink ``LOCAL_POSITION_NED`` (x = N, y = E, NED velocity) and ``ATTITUDE``
(yaw = psi, yawspeed = r) per vehicle (system id k + 1) to ``--state-out``
(a mavutil connection string, e.g. ``udpout:127.0.0.1:14570``), plus a 1 Hz
``HEARTBEAT`` (MAV_TYPE_SUBMARINE). The controller side rebuilds
x = [N, E, psi, u, v, r] by rotating the NED velocity into the body frame
(float32 on the wire).

The vehicle parameters and initial states come from a scenario (``--scenario``
name or path, ``--set`` overrides). SIGTERM / SIGINT end it cleanly (exit 0).
"""

from __future__ import annotations

import os
import signal
import sys
import time
from collections.abc import Callable

from cosim.clock import to_ns
from cosim.config.scenario import ScenarioConfig
from links.dronecan.bus import CanBusConfig

READY_LINE = "esc-emulator: ready"


def emulator_config(cfg: ScenarioConfig, bus: CanBusConfig) -> ScenarioConfig:
    """The scenario with the DroneCAN actuation on ``bus`` (validated again)."""
    data = cfg.model_dump(mode="json")
    data["actuation"]["mode"] = "dronecan"
    data["actuation"]["bus"] = bus.model_dump(mode="json")
    return ScenarioConfig.model_validate(data)


def run_emulator(
    cfg: ScenarioConfig,
    fmu_paths: dict,
    bus: CanBusConfig,
    state_out: str,
    step_s: float = 0.005,
    state_rate_hz: float = 100.0,
    duration_s: float | None = None,
    should_stop: Callable[[], bool] = lambda: False,
    command_timeout_s: float | None = 0.5,
    log: Callable[[str], None] = lambda text: print(text, file=sys.stderr, flush=True),
) -> dict:
    """Run the emulator until ``should_stop()`` or ``duration_s``; return counters.

    Raises
    ------
    ConfigError, BusError
        Before anything runs: bad bus or state endpoint.
    """
    from cosim.sim.plant import ThrusterPlant
    from links.mavlink.endpoint import MavlinkEndpoint

    cfg = emulator_config(cfg, bus)
    step_ns = to_ns(step_s)
    state_period_ns = to_ns(1.0 / state_rate_hz)
    endpoint = MavlinkEndpoint(state_out, source_system=1)
    try:
        plant = ThrusterPlant(cfg, fmu_paths, clock="wall", controller_side=False, master_step_ns=step_ns)
    except Exception:
        endpoint.close()
        raise
    names = plant.names
    steps = 0
    late_steps = 0
    states_sent = 0
    parent = os.getppid()
    timeouts = 0
    try:
        log(f"{READY_LINE} (bus {bus.interface}:{bus.channel}, vehicles {', '.join(names)}, state -> {state_out})")
        start = time.monotonic()
        next_state_ns = 0
        next_heartbeat_ns = 0
        while not should_stop():
            t_ns = steps * step_ns
            if duration_s is not None and t_ns >= to_ns(duration_s):
                break
            if t_ns >= next_state_ns:
                for k, (name, x) in enumerate(plant.states().items()):
                    endpoint.send_local_position_ned(t_ns // 1_000_000, x[:3], x[3:], source_system=k + 1)
                    endpoint.send_attitude(t_ns // 1_000_000, x[:3], x[3:], source_system=k + 1)
                states_sent += 1
                next_state_ns += state_period_ns
            if t_ns >= next_heartbeat_ns:
                for k in range(len(names)):
                    endpoint.send_heartbeat(armed=True, source_system=k + 1)
                next_heartbeat_ns += 1_000_000_000
            if command_timeout_s is not None:
                for name, slave in plant.slaves.items():
                    if slave.expire(command_timeout_s):
                        timeouts += 1
                        log(f"esc-emulator: {name}: no RawCommand for {command_timeout_s} s, thrust set to zero")
            if steps % 200 == 0 and os.getppid() != parent:
                log("esc-emulator: parent process exited; stopping")
                break
            steps += 1
            wait = start + steps * step_s - time.monotonic()
            if wait > 0:
                time.sleep(wait)
            else:
                late_steps += 1
            plant.advance_to(steps * step_ns)
        metrics = plant.metrics()
        metrics.update({"emulator_steps": steps, "emulator_late_steps": late_steps, "state_messages_sent": states_sent,
                        "command_timeouts": timeouts})
        log(f"esc-emulator: stopped after {steps * step_s:.2f} s, {metrics.get('esc_commands_decoded', 0)} RawCommands decoded")
        return metrics
    finally:
        plant.close()
        endpoint.close()


def install_stop_handlers() -> Callable[[], bool]:
    """SIGTERM / SIGINT set a flag; returns ``should_stop``."""
    stop = {"flag": False}

    def handler(signum, frame):  # noqa: ARG001
        stop["flag"] = True

    signal.signal(signal.SIGTERM, handler)
    signal.signal(signal.SIGINT, handler)
    return lambda: stop["flag"]
