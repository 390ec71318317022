"""The plant side of the thruster path: master slaves that decode frames into thruster commands.

:class:`EscSlave` and :class:`ManualControlSlave` are master slaves (see
:class:`cosim.fmi.master.Slave`) whose outputs ``cmd1..cmd4`` are connected to a
vehicle's ``Thrusters4`` inputs. They only learn the commands from the frames
they decode (an :class:`~links.dronecan.esc.EscEndpoint` /
:class:`~links.mavlink.endpoint.MavlinkEndpoint` on the bus): nothing bypasses
the frames, so int14 quantization and frame timing act on the plant (the timing
rule is in :mod:`cosim.actuation.buses`).
"""

from __future__ import annotations

import select
import time
from collections import deque
from collections.abc import Callable, Sequence
from dataclasses import dataclass

import can
import numpy as np

from controllers.allocation import ThrustAllocator
from controllers.thrusters import THRUSTER_COUNT
from cosim.actuation.buses import bus_options, open_can, shutdown_all
from cosim.errors import ConfigError
from cosim.fmi.fmu import VariableBlock
from links.dronecan.allocation import AllocationClient
from links.dronecan.bus import waiting_frames
from links.dronecan.esc import ArmingListener, EscEndpoint
from links.dronecan.stack import (
    ALLOCATION_DTID,
    ARMING_STATUS_DTID,
    MODE_OPERATIONAL,
    DroneCanNode,
    unique_id_for,
)
from links.errors import BusError
from links.mavlink.endpoint import MavlinkEndpoint

COMMAND_OUTPUTS = tuple(f"cmd{i}" for i in range(1, THRUSTER_COUNT + 1))


class _CommandSlave:
    """A master slave with outputs ``cmd1..cmd4`` (no inputs); subclasses fill :attr:`_pending`."""

    input_names: list[str] = []

    def __init__(self, name: str, arrival_ns: Callable[[float], int] | None) -> None:
        self.name = name
        self.output_names = list(COMMAND_OUTPUTS)
        self._arrival_ns = arrival_ns
        self._pending: deque[tuple[int, np.ndarray]] = deque()
        self.current = np.zeros(THRUSTER_COUNT)
        self.applied = 0
        self.history: list[tuple[int, np.ndarray]] = []
        self.keep_history = False

    def real_block(self, names: Sequence[str]) -> VariableBlock:
        refs = []
        for n in names:
            if n not in self.output_names:
                raise ConfigError(f"{self.name}: no variable {n!r}; outputs: {', '.join(self.output_names)}")
            refs.append(self.output_names.index(n))
        return VariableBlock(names, refs)

    def read(self, block: VariableBlock) -> np.ndarray:
        block.values[:] = self.current[list(block.value_references)]
        return block.values

    def write(self, block: VariableBlock) -> None:
        raise ConfigError(f"{self.name}: has no inputs")

    def setup(self, start_ns: int) -> None:
        self._poll()

    def _poll(self) -> None:  # pragma: no cover - abstract
        raise NotImplementedError

    def do_step(self, t_ns: int, h_ns: int) -> None:
        """Apply every command that arrived by ``t_ns`` (newest wins): it drives the thrusters over ``[t, t+h]``."""
        self._poll()
        changed = False
        while self._pending and self._pending[0][0] <= t_ns:
            _, commands = self._pending.popleft()
            self.current = commands
            self.applied += 1
            changed = True
        if changed and self.keep_history:
            self.history.append((t_ns, self.current.copy()))

    def terminate(self) -> None:
        pass


class EscSlave(_CommandSlave):
    """The ESCs of one vehicle: an :class:`EscEndpoint` on the bus, outputs = decoded commands (int14 / 8191).

    Parameters
    ----------
    name : str
        Instance name (for errors).
    endpoint : EscEndpoint
        Decodes RawCommand from this vehicle's controller node only.
    arrival_ns : callable or None
        Bus timestamp [s] -> arrival on the plant clock [ns]; None: a command
        arrives when it is read (real-time emulator).
    send_status : bool
        Answer every decoded RawCommand with ``esc.Status`` (one per ESC).
    clock : callable
        Monotonic seconds, for the command timeout (:meth:`expire`).
    node : DroneCanNode, optional
        The ESC as a DroneCAN node (NodeStatus, GetNodeInfo, a dynamic node ID):
        every frame read is handed to it. Without an ID yet it sends no Status.
    arming : ArmingListener, optional
        If given, commands decode to zero thrust while the commanding node's
        ArmingStatus says disarmed.
    """

    def __init__(self, name: str, endpoint: EscEndpoint, arrival_ns=None, send_status: bool = False,
                 clock: Callable[[], float] = time.monotonic, node: DroneCanNode | None = None,
                 arming: ArmingListener | None = None) -> None:
        super().__init__(name, arrival_ns)
        self._clock = clock
        self.endpoint = endpoint
        self.send_status = send_status
        self.node = node
        self.arming = arming
        self.disarmed_commands = 0
        self._seen = None
        self.status_sent = 0
        self.decoded = 0
        self.last_decoded_monotonic: float | None = None
        self.timed_out = False
        self.raw_history: list[tuple[int, tuple[int, ...]]] = []

    def _poll(self) -> None:
        for message in waiting_frames(self.endpoint.bus, self.name, self.endpoint.count_malformed):
            if self.node is not None:
                self.node.push(message)
            sample = self.endpoint.handle_message(message)
            if sample is None:
                continue
            at = self._arrival_ns(message.timestamp) if self._arrival_ns is not None else -1
            self.decoded += 1
            self.last_decoded_monotonic = self._clock()
            commands = sample.commands.copy()
            if self.arming is not None and not self.arming.armed:
                commands[:] = 0.0
                self.disarmed_commands += 1
            self._pending.append((at, commands))
            if self.keep_history:
                self.raw_history.append((at, tuple(sample.raw)))
            if self.send_status and (self.node is None or self.node.node_id is not None):
                self.status_sent += self.endpoint.send_status(commands)
        if self.node is not None:
            self.node.spin()

    def expire(self, timeout_s: float) -> bool:
        """ESC command timeout (real time): no RawCommand for ``timeout_s`` -> zero thrust until the next one.

        Returns True when it has just timed out.
        """
        last = self.last_decoded_monotonic
        if last is None:
            return False
        if self._clock() - last <= timeout_s:
            self.timed_out = False
            return False
        if self.timed_out:
            return False
        self.timed_out = True
        self._pending.clear()
        self.current = np.zeros(THRUSTER_COUNT)
        return True


class MixerSlave(_CommandSlave):
    """An autopilot's motor outputs: the four thruster commands it mixes from its pilot axes.

    The ArduSub emulator (``cosim autopilot-emulator``) decides the axes
    (armed and in MANUAL: the pilot's, else neutral) and sets them with
    :meth:`set_axes`; the mix is the project's allocation of tau =
    ``mapping.denormalize(axes)``, as :class:`ManualControlSlave` does.
    """

    def __init__(self, name: str, mapping, allocator: ThrustAllocator) -> None:
        super().__init__(name, None)
        self.mapping = mapping
        self.allocator = allocator

    def set_axes(self, axes: np.ndarray) -> None:
        """Mix normalized (x, y, r) into the thruster commands applied from the next thruster step."""
        self.current = self.allocator.allocate(self.mapping.denormalize(np.asarray(axes, dtype=float)))

    def _poll(self) -> None:
        """The axes are set from outside."""


class ManualControlSlave(_CommandSlave):
    """An ArduSub-like vehicle: decodes MANUAL_CONTROL to tau, allocates it, outputs thruster commands.

    Parameters
    ----------
    endpoint : MavlinkEndpoint
        Listening (``udpin``) endpoint of this vehicle.
    mapping : TauNormalization
        tau_max of full stick.
    system_id : int
        Only MANUAL_CONTROL with this target system is obeyed.
    expected : callable
        Number of MANUAL_CONTROL sent so far to this vehicle (in simulation the
        slave waits, up to 1 s, for every datagram sent before it steps, so a
        run does not depend on socket scheduling). None in real time.
    """

    def __init__(self, name: str, endpoint, mapping, system_id: int, allocator: ThrustAllocator,
                 expected: Callable[[], int] | None = None, now_ns: Callable[[], int] | None = None) -> None:
        super().__init__(name, None)
        self.endpoint = endpoint
        self.mapping = mapping
        self.system_id = system_id
        self.allocator = allocator
        self._expected = expected
        self._now_ns = now_ns
        self.received = 0
        self.decoded_taus: list[np.ndarray] = []

    def _readable(self) -> bool:
        """Whether a datagram is waiting (a zero-timeout select on the endpoint's socket)."""
        connection = getattr(self.endpoint, "_connection", None)
        fd = getattr(connection, "fd", None)
        if fd is None:
            return True
        return bool(select.select([fd], [], [], 0)[0])

    def _poll(self) -> None:
        deadline = time.monotonic() + 1.0
        while True:
            need_more = self._expected is not None and self.received < self._expected()
            if not need_more and not self._readable():
                return
            # wait for a command we know is on its way; otherwise read what is there
            timeout = max(0.001, deadline - time.monotonic()) if need_more else 0.0
            sample = self.endpoint.recv_manual_control(timeout_s=timeout, target_system=self.system_id)
            if sample is None:
                if need_more:
                    raise BusError(f"{self.name}: MANUAL_CONTROL sent to system {self.system_id} never arrived on "
                                   f"{self.endpoint.connection_string!r}")
                return
            self.received += 1
            tau = self.mapping.denormalize(sample.axes)
            self.decoded_taus.append(tau)
            at = self._now_ns() if self._now_ns is not None else -1
            self._pending.append((at, self.allocator.allocate(tau)))


@dataclass(frozen=True)
class EscNodeOptions:
    """The ESCs as DroneCAN nodes (``cosim esc-emulator``): what real ESC firmware does on a bus.

    Attributes
    ----------
    dynamic_node_id : bool
        Start anonymous and ask for node ID ``esc_node_id + k`` by dynamic allocation.
    require_arming : bool
        No thrust until the commanding node's ArmingStatus says FULLY_ARMED.
    seed : int
        Seeds each allocation client's random intervals (with the vehicle index).
    """

    dynamic_node_id: bool = False
    require_arming: bool = False
    seed: int = 0


ESC_NAME_PREFIX = "org.dockcosim.esc"


def _esc_node(bus, b, options: EscNodeOptions, endpoint: EscEndpoint) -> tuple[DroneCanNode, ArmingListener | None]:
    """Vehicle ``b``'s ESC node (static or dynamic ID) and, if arming is required, its arming listener."""
    name = f"{ESC_NAME_PREFIX}.{b.vehicle}"
    node = DroneCanNode(bus, name, None if options.dynamic_node_id else b.esc_node_id, unique_id_for(name, b.index),
                        message_types={ALLOCATION_DTID, ARMING_STATUS_DTID})
    node.mode = MODE_OPERATIONAL  # an ESC is ready as soon as it runs
    if options.dynamic_node_id:
        def allocated(node_id: int) -> None:
            endpoint.node_id = node_id

        AllocationClient(node, b.esc_node_id, seed=options.seed * 1000 + b.index, on_allocated=allocated)
    arming = ArmingListener(node, b.controller_node_id) if options.require_arming else None
    return node, arming


def open_esc_slaves(act, layout, frames, keep_history: bool = False,
                    nodes: EscNodeOptions | None = None) -> tuple[dict[str, EscSlave], list[can.BusABC]]:
    """Per vehicle an :class:`EscSlave` on its own connection to the vehicle's bus.

    Each ESC endpoint is node ``esc_node_id + k`` and obeys RawCommand from its
    own controller node only. ``frames`` (:mod:`cosim.actuation.buses`) times the
    arrivals; None: a command arrives when it is read (the real-time emulator).
    ``nodes``: the ESCs are also DroneCAN nodes (see :class:`EscNodeOptions`).
    Returns the slaves and the buses to shut down after the plant closes.
    """
    slaves: dict[str, EscSlave] = {}
    buses: list[can.BusABC] = []
    options = bus_options(act.bus.interface, frames)
    try:
        for b in layout:
            bus = open_can(act.bus, b.channel, options)
            buses.append(bus)
            endpoint = EscEndpoint(bus, b.esc_node_id, b.esc_indices, accept_from=b.controller_node_id, priority=act.priority)
            node, arming = _esc_node(bus, b, nodes, endpoint) if nodes is not None else (None, None)
            slave = EscSlave(f"{b.vehicle}.esc", endpoint, None if frames is None else frames.arrival_ns,
                             send_status=act.esc_status, node=node, arming=arming)
            slave.keep_history = keep_history
            slaves[b.vehicle] = slave
    except BaseException:
        shutdown_all(buses)
        raise
    return slaves, buses


def open_manual_control_slaves(names, ports, host: str, mapping, allocator: ThrustAllocator, expected=None,
                               keep_history: bool = False) -> tuple[dict[str, ManualControlSlave], list]:
    """Per vehicle an ArduSub-like :class:`ManualControlSlave` listening on ``udpin:host:port`` (system id k + 1).

    ``expected(name)``: how many MANUAL_CONTROL were sent to that vehicle (the
    slave then waits for each, see :class:`ManualControlSlave`); None in real time.
    Returns the slaves and the endpoints to close after the plant closes.
    """
    slaves: dict[str, ManualControlSlave] = {}
    endpoints: list = []
    try:
        for k, (name, port) in enumerate(zip(names, ports)):
            endpoint = MavlinkEndpoint(f"udpin:{host}:{port}", source_system=k + 1)
            endpoints.append(endpoint)
            count = None if expected is None else (lambda n=name: expected(n))
            slave = ManualControlSlave(f"{name}.esc", endpoint, mapping, k + 1, allocator, count)
            slave.keep_history = keep_history
            slaves[name] = slave
    except BaseException:
        for endpoint in endpoints:
            endpoint.close()
        raise
    return slaves, endpoints
