"""ArduSub vehicles as the control loop's plant: the controller is each autopilot's ground station.

``cosim hil`` with ``actuation.mode: mavlink`` and ``actuation.mavlink.autopilots``
(one mavutil connection string per vehicle: UDP, TCP or a serial port). Before
the first command, per vehicle (:meth:`ArduSubPlant.start`):

1. wait for the autopilot's HEARTBEAT (``actuation.mavlink.heartbeat_timeout_s``;
   nothing is sent before it, and a timeout names the connection). Each vehicle
   is bound to its autopilot's system id (``actuation.mavlink.system_ids``, default
   vehicle k is k + 1) and component (``autopilot_component``): another
   autopilot heartbeating on the port is logged and refused, never armed or driven;
2. send the ground-station HEARTBEAT (system 255, ArduSub's SYSID_MYGCS; then
   at ``gcs_heartbeat_hz``), ask for ATTITUDE and LOCAL_POSITION_NED at
   ``state_rate_hz`` (MAV_CMD_SET_MESSAGE_INTERVAL) and wait for both;
3. SET_MODE MANUAL (custom mode 19), confirmed by the HEARTBEAT;
4. arm (MAV_CMD_COMPONENT_ARM_DISARM), confirmed by COMMAND_ACK and the HEARTBEAT.

Each control step sends MANUAL_CONTROL (the same command path as simulation,
:class:`~cosim.actuation.commands.MavlinkController`) at the control rate, 20 Hz
against ArduSub's pilot-input failsafe of up to FS_PILOT_TIMEOUT = 3 s; the
state is read from the autopilot's own LOCAL_POSITION_NED and ATTITUDE. Every
stop path sends MANUAL_CONTROL neutral and disarms (:meth:`ArduSubPlant.stop`).
Every frame each way is in ``commands_<vehicle>.tlog``.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from pathlib import Path

import numpy as np

from controllers.allocation import TauNormalization
from cosim.actuation.commands import MavlinkController
from cosim.config.actuation import MavlinkActuation
from links.errors import BusError
from links.mavlink.ardusub import MODE_MANUAL, ArduSubLink
from links.mavlink.endpoint import GCS_SYSTEM_ID, MavlinkEndpoint


class ArduSubPlant:
    """The loop's plant (a :class:`~cosim.loop.control_loop.LoopPlant`) when every vehicle is an ArduSub autopilot.

    Parameters
    ----------
    settings : MavlinkActuation
        The scenario's ``actuation.mavlink``: it names the autopilots.
    names : list of str
        The vehicles, in the scenario's order.
    tau_max : tuple of float
        ``controller.tau_max``: the generalized force that maps to a full stick.
    out_dir : Path
        Where ``commands_<vehicle>.tlog`` is written.
    log : callable
        Told the protocol steps and the autopilots' STATUSTEXT.

    Raises
    ------
    BusError
        If a connection cannot be opened (a serial device that does not exist,
        a port in use, ...); nothing has been sent.
    """

    def __init__(self, settings: MavlinkActuation, names: list[str], tau_max: tuple[float, ...], out_dir: Path,
                 log: Callable[[str], None]) -> None:
        m = self.settings = settings
        self.names = list(names)
        self.log = log
        endpoints: dict[str, MavlinkEndpoint] = {}
        try:
            for name in self.names:
                endpoints[name] = MavlinkEndpoint(m.autopilots[name], source_system=GCS_SYSTEM_ID,
                                                  tlog_path=Path(out_dir) / f"commands_{name}.tlog")
        except BaseException:
            for endpoint in endpoints.values():
                endpoint.close()
            raise
        self.links = {name: ArduSubLink(endpoint, name, log, system_id=m.system_id(self.names, name),
                                        component_id=m.autopilot_component)
                      for name, endpoint in endpoints.items()}
        self.mapping = TauNormalization(tuple(tau_max))
        self.controller_side: MavlinkController | None = None
        self.armed_by_us = False
        self.disarm_acknowledged: dict[str, bool] = {}

    def start(self, heartbeat_timeout_s: float) -> None:
        """Heartbeat, streams, MANUAL, armed, for every vehicle (see the module docstring).

        Raises
        ------
        BusError
            Naming the vehicle and connection: no heartbeat, no state, the mode refused, arming refused.
        """
        m = self.settings
        for link in self.links.values():
            link.wait_heartbeat(heartbeat_timeout_s)
        self.controller_side = MavlinkController({n: link.endpoint for n, link in self.links.items()}, self.mapping,
                                                 m.gcs_heartbeat_hz,
                                                 system_ids={n: link.target_system for n, link in self.links.items()})
        for link in self.links.values():
            link.send_gcs_heartbeat()
            link.request_streams(m.state_rate_hz)
        self._wait_states(m.command_timeout_s)
        try:
            for link in self.links.values():
                link.set_mode(MODE_MANUAL, m.command_timeout_s)
                link.send_gcs_heartbeat()
                link.arm(m.command_timeout_s)
                self.armed_by_us = True
                self.log(f"{link.name}: MANUAL, armed")
        except BaseException:
            if self.armed_by_us:  # one vehicle armed, the next refused: disarm what we armed
                self.stop(watchdog_fired=False)
            raise

    def _wait_states(self, timeout_s: float) -> None:
        deadline = time.monotonic() + timeout_s
        for link in self.links.values():
            while link.state() is None:
                if time.monotonic() > deadline:
                    raise BusError(f"{link.name}: no LOCAL_POSITION_NED + ATTITUDE from the autopilot on "
                                   f"{link.connection!r} within {timeout_s:g} s (the vehicle needs a position estimate)")
                link.poll(timeout_s=0.05)

    # -- the loop's plant ---------------------------------------------------------
    def states(self) -> dict[str, np.ndarray]:
        for link in self.links.values():
            link.poll()
        return {name: link.state() for name, link in self.links.items()}

    def apply(self, t_ns: int, taus: dict[str, np.ndarray]) -> None:
        """MANUAL_CONTROL for every vehicle (and the GCS heartbeat when due); tau is not recorded as thruster commands."""
        self.controller_side.send(t_ns, taus)

    def advance_to(self, t_ns: int) -> None:
        """The vehicles move on their own."""

    def send_zero(self) -> None:
        if self.controller_side is not None:
            self.controller_side.send_zero(0)

    def stop(self, watchdog_fired: bool) -> None:
        """MANUAL_CONTROL neutral and disarm, every vehicle (every stop path)."""
        for name, link in self.links.items():
            if link.target_system is not None:
                self.disarm_acknowledged[name] = link.disarm()
                self.log(f"{name}: MANUAL_CONTROL neutral, disarm "
                         + ("confirmed" if self.disarm_acknowledged[name] else "NOT confirmed by the autopilot"))

    # -- what the watchdog reads ----------------------------------------------------
    def silent_for(self, name: str) -> tuple[float | None, float | None]:
        """Seconds since vehicle ``name``'s last HEARTBEAT and last LOCAL_POSITION_NED."""
        now = time.monotonic()
        link = self.links[name]
        return (None if link.last_heartbeat_s is None else now - link.last_heartbeat_s,
                None if link.last_state_s is None else now - link.last_state_s)

    def metrics(self) -> dict:
        out = self.controller_side.metrics() if self.controller_side is not None else {}
        out["autopilot_status_texts"] = {n: link.status_texts for n, link in self.links.items()}
        out["foreign_autopilots"] = {n: {f"{s}.{c}": k for (s, c), k in link.foreign_heartbeats.items()}
                                     for n, link in self.links.items() if link.foreign_heartbeats}
        out["disarm_acknowledged"] = self.disarm_acknowledged
        return out

    def close(self) -> None:
        for link in self.links.values():
            link.endpoint.close()
