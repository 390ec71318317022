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

Each vehicle's ESCs are one DroneCAN node (``org.dockcosim.esc.<vehicle>``,
:class:`~cosim.actuation.esc.EscNodeOptions`): NodeStatus at 1 Hz (mode OPERATIONAL),
a GetNodeInfo server, with ``--dynamic-node-id`` an anonymous start that asks
for node ID ``esc_node_id + k`` by dynamic allocation (no esc.Status until
granted), and with ``--require-arming`` no thrust until the vehicle's
controller node sends ArmingStatus FULLY_ARMED.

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
from dataclasses import dataclass

from cosim.actuation.buses import shutdown_all, vehicle_buses
from cosim.actuation.esc import EscNodeOptions, open_esc_slaves
from cosim.clock import to_ns
from cosim.config.scenario import ScenarioConfig
from cosim.fmi.proxy import set_stop_check
from cosim.plant.fmu_plant import ThrusterPlant
from cosim.plant.models import plant_spec
from links.dronecan.bus import CanBusConfig
from links.mavlink.endpoint import MavlinkEndpoint

READY_LINE = "esc-emulator: ready"


def emulator_config(cfg: ScenarioConfig, bus: CanBusConfig) -> ScenarioConfig:
    """The scenario with the DroneCAN actuation on ``bus`` (validated again)."""
    data = cfg.model_dump(mode="json")
    data["actuation"]["mode"] = "dronecan"
    data["actuation"]["bus"] = bus.model_dump(mode="json")
    return ScenarioConfig.model_validate(data)


@dataclass(frozen=True)
class EmulatorOptions:
    """How the emulator runs (``cosim esc-emulator``'s options)."""

    state_out: str = "udpout:127.0.0.1:14570"
    step_s: float = 0.005
    state_rate_hz: float = 100.0
    duration_s: float | None = None
    command_timeout_s: float | None = 0.5
    dynamic_node_id: bool = False
    require_arming: bool = False


def run_emulator(cfg: ScenarioConfig, fmu_paths: dict, bus: CanBusConfig, options: EmulatorOptions = EmulatorOptions(),
                 should_stop: Callable[[], bool] = lambda: False,
                 log: Callable[[str], None] = lambda text: print(text, file=sys.stderr, flush=True)) -> dict:
    """Run the emulator until ``should_stop()`` or ``options.duration_s``; return counters.

    Raises
    ------
    ConfigError, BusError
        Before anything runs: bad bus or state endpoint.
    """
    cfg = emulator_config(cfg, bus)
    endpoint = MavlinkEndpoint(options.state_out, source_system=1)
    buses = []
    try:
        # (frames=None: a command acts from the first thruster step after the emulator read it)
        nodes = EscNodeOptions(options.dynamic_node_id, options.require_arming, cfg.seed)
        slaves, buses = open_esc_slaves(cfg.actuation, vehicle_buses(cfg.actuation, [v.name for v in cfg.vehicles]), None,
                                        nodes=nodes)
        plant = ThrusterPlant(plant_spec(cfg, fmu_paths), slaves, master_step_ns=to_ns(options.step_s))
    except BaseException:
        endpoint.close()
        shutdown_all(buses)
        raise
    try:
        log(f"{READY_LINE} (bus {bus.interface}:{bus.channel}, vehicles {', '.join(plant.names)}, state -> {options.state_out})")
        io = _EscEmulatorIO(plant, endpoint, options, log)
        counters = run_in_real_time(plant, options.step_s, options.duration_s, io, should_stop, log, "esc-emulator")
        counters.update(io.counters)
        counters.update({"esc_commands_decoded": sum(s.decoded for s in slaves.values()),
                         "esc_status_sent": sum(s.status_sent for s in slaves.values())})
        log(f"esc-emulator: stopped after {counters['emulator_steps'] * options.step_s:.2f} s, "
            f"{counters['esc_commands_decoded']} RawCommands decoded")
        return counters
    finally:
        plant.close()
        shutdown_all(buses)
        endpoint.close()


def run_in_real_time(plant: ThrusterPlant, step_s: float, duration_s: float | None, tick: Callable[[int], None],
                     should_stop: Callable[[], bool], log: Callable[[str], None], who: str) -> dict:
    """:func:`_run_in_real_time`, with ``should_stop`` also ending a wait for an out-of-process FMU.

    The stop handlers only set a flag, so a plant FMU that hangs in a child
    process (:mod:`cosim.fmi.proxy`) is killed once the flag is up.
    """
    previous = set_stop_check(should_stop)
    try:
        return _run_in_real_time(plant, step_s, duration_s, tick, should_stop, log, who)
    finally:
        set_stop_check(previous)


def _run_in_real_time(plant: ThrusterPlant, step_s: float, duration_s: float | None, tick: Callable[[int], None],
                      should_stop: Callable[[], bool], log: Callable[[str], None], who: str) -> dict:
    """Step ``plant`` against the wall clock in ``step_s`` steps, calling ``tick(t_ns)`` before each step.

    The one real-time loop of the emulators (``cosim esc-emulator``,
    ``cosim autopilot-emulator``): ``tick`` does their I/O (state out, commands
    in, timeouts). It ends on ``should_stop()``, after ``duration_s``, or when
    the parent process exits (checked once a second). Returns the step counters.
    """
    parent = os.getppid()
    step_ns = to_ns(step_s)
    start = time.monotonic()
    end_ns = None if duration_s is None else to_ns(duration_s)
    counters = {"emulator_steps": 0, "emulator_late_steps": 0}
    steps = 0
    parent_check = max(1, int(round(1.0 / step_s)))
    while not should_stop():
        t_ns = steps * step_ns
        if end_ns is not None and t_ns >= end_ns:
            break
        tick(t_ns)
        if steps % parent_check == 0 and os.getppid() != parent:
            log(f"{who}: parent process exited; stopping")
            break
        steps += 1
        wait = start + steps * step_s - time.monotonic()
        if wait > 0:
            time.sleep(wait)
        else:
            counters["emulator_late_steps"] += 1
        plant.advance_to(steps * step_ns)
    counters["emulator_steps"] = steps
    return counters


class _EscEmulatorIO:
    """The ESC emulator's I/O each step: state out, heartbeats, the ESC command timeout."""

    def __init__(self, plant: ThrusterPlant, endpoint: MavlinkEndpoint, options: EmulatorOptions, log) -> None:
        self.plant, self.endpoint, self.options, self.log = plant, endpoint, options, log
        self.state_period_ns = to_ns(1.0 / options.state_rate_hz)
        self.next_state_ns = self.next_heartbeat_ns = 0
        self.counters = {"state_messages_sent": 0, "command_timeouts": 0}

    def _send_state(self, t_ns: int) -> None:
        for k, (_name, x) in enumerate(self.plant.states().items()):
            self.endpoint.send_local_position_ned(t_ns // 1_000_000, x[:3], x[3:], source_system=k + 1)
            self.endpoint.send_attitude(t_ns // 1_000_000, x[:3], x[3:], source_system=k + 1)
        self.counters["state_messages_sent"] += 1

    def _expire_commands(self) -> None:
        timeout = self.options.command_timeout_s
        if timeout is None:
            return
        for name, slave in self.plant.slaves.items():
            if slave.expire(timeout):
                self.counters["command_timeouts"] += 1
                self.log(f"esc-emulator: {name}: no RawCommand for {timeout} s, thrust set to zero")

    def __call__(self, t_ns: int) -> None:
        if t_ns >= self.next_state_ns:
            self._send_state(t_ns)
            self.next_state_ns += self.state_period_ns
        if t_ns >= self.next_heartbeat_ns:
            for k in range(len(self.plant.names)):
                self.endpoint.send_heartbeat(armed=True, source_system=k + 1)
            self.next_heartbeat_ns += 1_000_000_000
        self._expire_commands()


def install_stop_handlers() -> Callable[[], bool]:
    """SIGTERM / SIGINT set a flag; returns ``should_stop``."""
    stop = {"flag": False}

    def handler(signum, frame):  # noqa: ARG001
        stop["flag"] = True

    signal.signal(signal.SIGTERM, handler)
    signal.signal(signal.SIGINT, handler)
    return lambda: stop["flag"]
