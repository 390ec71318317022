"""A vehicle outside this process: commands out on its bus, state back over MAVLink.

``cosim hil`` with a remote plant (``bus_udp_multicast.yaml``,
``socketcan_can0.yaml``) sends the commands on the configured bus; the vehicle
state comes back as MAVLink ``LOCAL_POSITION_NED`` + ``ATTITUDE`` on
``udpin:127.0.0.1:<emulator.state_port>``, from ``cosim esc-emulator`` or from a
real vehicle's navigation.
"""

from __future__ import annotations

import threading
import time
from pathlib import Path

import numpy as np

from cosim.actuation.commands import DroneCanController
from links.errors import BusError
from links.mavlink.endpoint import MavlinkEndpoint
from links.mavlink.telemetry import usable_state_message, vehicle_state


class StateReceiver:
    """Vehicle states from MAVLink LOCAL_POSITION_NED + ATTITUDE (system id k + 1 = vehicle k).

    A background thread blocks on the socket (releasing the GIL) and keeps the
    newest message of each kind, so a control step only takes a snapshot and
    never waits on the socket.
    """

    def __init__(self, connection: str, names: list[str], tlog_path: Path) -> None:
        self.names = names
        self.endpoint = MavlinkEndpoint(connection, source_system=250, tlog_path=tlog_path)
        self._pos: dict[int, object] = {}
        self._att: dict[int, object] = {}
        self.last_rx: float | None = None
        self.received = 0
        self.rejected = 0
        self.error: str | None = None
        self._lock = threading.Lock()
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, name="mavlink-state", daemon=True)
        self._thread.start()

    def _run(self) -> None:
        while not self._stop.is_set():
            try:
                message = self.endpoint.recv(["LOCAL_POSITION_NED", "ATTITUDE"], timeout_s=0.05)
            except BusError as exc:
                self.error = str(exc)
                return
            if message is None:
                continue
            if not usable_state_message(message):
                self.rejected += 1  # (a non-finite position or attitude; the last good one stands)
                continue
            system = message.get_srcSystem()
            with self._lock:
                (self._pos if message.get_type() == "LOCAL_POSITION_NED" else self._att)[system] = message
                self.last_rx = time.monotonic()
                self.received += 1

    def poll(self, timeout_s: float = 0.0) -> None:
        """Wait up to ``timeout_s`` (the thread does the receiving)."""
        if timeout_s > 0:
            time.sleep(timeout_s)
        if self.error is not None:
            raise BusError(f"vehicle state link: {self.error}")

    def complete(self) -> bool:
        with self._lock:
            return all(k + 1 in self._pos and k + 1 in self._att for k in range(len(self.names)))

    def states(self) -> dict[str, np.ndarray]:
        with self._lock:
            pos, att = dict(self._pos), dict(self._att)
        return {name: vehicle_state(pos[k + 1], att[k + 1]) for k, name in enumerate(self.names)}

    def close(self) -> None:
        self._stop.set()
        self._thread.join(timeout=1.0)
        self.endpoint.close()


class RemotePlant:
    """The loop's plant (a :class:`~cosim.loop.control_loop.LoopPlant`) when the vehicles live elsewhere.

    Parameters
    ----------
    controller_side : DroneCanController
        The controller's connections to the real bus.
    receiver : StateReceiver
        Where the vehicle state comes back.
    """

    def __init__(self, controller_side: DroneCanController, receiver: StateReceiver) -> None:
        self.controller_side = controller_side
        self.receiver = receiver

    def states(self) -> dict[str, np.ndarray]:
        self.receiver.poll(0.0)
        return self.receiver.states()

    def apply(self, t_ns: int, taus: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
        return self.controller_side.send(t_ns, taus)

    def advance_to(self, t_ns: int) -> None:
        """The vehicles move on their own."""

    def send_zero(self) -> None:
        self.controller_side.send_zero(0)

    def stop(self, watchdog_fired: bool) -> None:
        """Zero thrust for every vehicle, and what the command path does on a stop (disarm)."""
        self.controller_side.stop(watchdog_fired)

    def metrics(self) -> dict:
        out = self.controller_side.metrics()
        out["state_messages_received"] = self.receiver.received
        out["state_messages_rejected"] = self.receiver.rejected
        return out

    def close(self) -> None:
        try:
            self.controller_side.close()
        finally:
            self.receiver.close()
