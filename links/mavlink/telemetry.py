"""Vehicle telemetry out: when each message is due, and sending it.

Per vehicle, one system id each (see :class:`~links.mavlink.endpoint.MavlinkEndpoint`
for the message contents):

* ``HEARTBEAT`` at 1 Hz: ``MAV_TYPE_SUBMARINE``; autopilot
  ``MAV_AUTOPILOT_GENERIC`` by default, because a simulated vehicle does not
  answer the parameter and mission protocols a ground station starts when it sees
  ``MAV_AUTOPILOT_ARDUPILOTMEGA`` (pass ``autopilot=MAV_AUTOPILOT_ARDUPILOTMEGA``
  to look like ArduSub). ``SYS_STATUS`` with it (the controller's load).
* ``LOCAL_POSITION_NED`` and ``ATTITUDE`` at ``rate_hz``; with a geodetic
  ``origin`` also ``GLOBAL_POSITION_INT`` (what puts the vehicle on a ground
  station's map, :mod:`links.mavlink.geodetic`); and any named values as
  ``NAMED_VALUE_FLOAT``.
* ``time_boot_ms`` is the simulation time in ms (mod 2**32).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any

import numpy as np

from links.errors import LinkConfigError
from links.mavlink.endpoint import MAVLINK, MavlinkEndpoint
from links.mavlink.geodetic import GeodeticOrigin


class TelemetryPublisher:
    """Decide from the (virtual or wall) time when a vehicle's telemetry is due, and send it.

    Parameters
    ----------
    endpoint : MavlinkEndpoint
        Where to send.
    rate_hz : float
        LOCAL_POSITION_NED and ATTITUDE rate.
    heartbeat_rate_hz : float
        HEARTBEAT rate (1 Hz).
    system_id : int or None
        Vehicle system id (default: the endpoint's ``source_system``); lets several
        vehicles share one endpoint.
    autopilot : int
        HEARTBEAT autopilot field (``MAV_AUTOPILOT_GENERIC`` by default).
    origin : GeodeticOrigin, optional
        Where north = east = 0 is: GLOBAL_POSITION_INT is sent with the state.

    Notes
    -----
    Times are integer nanoseconds. The first :meth:`update` sends everything;
    after that a stream is sent when its next due time is reached, and due times
    advance on a fixed grid (no drift; a long gap sends once, not a burst). A
    time earlier than the last one (a new run) restarts the schedule.
    """

    def __init__(
        self,
        endpoint: MavlinkEndpoint,
        rate_hz: float = 10.0,
        heartbeat_rate_hz: float = 1.0,
        system_id: int | None = None,
        autopilot: int = MAVLINK.MAV_AUTOPILOT_GENERIC,
        origin: GeodeticOrigin | None = None,
    ) -> None:
        if not (math.isfinite(rate_hz) and rate_hz > 0 and math.isfinite(heartbeat_rate_hz) and heartbeat_rate_hz > 0):
            raise LinkConfigError(f"telemetry rates must be > 0 Hz, got {rate_hz} and {heartbeat_rate_hz}")
        self.endpoint = endpoint
        self.period_ns = int(round(1e9 / rate_hz))
        self.heartbeat_period_ns = int(round(1e9 / heartbeat_rate_hz))
        self.system_id = system_id
        self.autopilot = autopilot
        self.origin = origin
        self._next_state_ns: int | None = None
        self._next_heartbeat_ns: int | None = None
        self._last_ns: int | None = None
        self.sent: dict[str, int] = {"HEARTBEAT": 0, "SYS_STATUS": 0, "LOCAL_POSITION_NED": 0, "ATTITUDE": 0,
                                     "GLOBAL_POSITION_INT": 0, "NAMED_VALUE_FLOAT": 0}

    @staticmethod
    def _advance(due_ns: int, now_ns: int, period_ns: int) -> int:
        steps = (now_ns - due_ns) // period_ns + 1
        return due_ns + steps * period_ns

    def update(self, time_ns: int, eta: Sequence[float], nu: Sequence[float], armed: bool = False,
               load: float | None = None, named_values: dict[str, float] | None = None) -> list[str]:
        """Send whatever is due at ``time_ns``; return the message names sent.

        ``load`` (fraction of the control period the controller computed) goes
        in SYS_STATUS; ``named_values`` (name -> value) go out with the state.
        """
        time_ns = int(time_ns)
        if self._last_ns is not None and time_ns < self._last_ns:
            self._next_state_ns = self._next_heartbeat_ns = None
        self._last_ns = time_ns
        sent: list[str] = []
        time_boot_ms = time_ns // 1_000_000
        if self._next_heartbeat_ns is None or time_ns >= self._next_heartbeat_ns:
            self.endpoint.send_heartbeat(autopilot=self.autopilot, armed=armed, source_system=self.system_id)
            self.endpoint.send_sys_status(load, source_system=self.system_id)
            sent += ["HEARTBEAT", "SYS_STATUS"]
            base = time_ns if self._next_heartbeat_ns is None else self._next_heartbeat_ns
            self._next_heartbeat_ns = self._advance(base, time_ns, self.heartbeat_period_ns)
        if self._next_state_ns is None or time_ns >= self._next_state_ns:
            self.endpoint.send_local_position_ned(time_boot_ms, eta, nu, source_system=self.system_id)
            self.endpoint.send_attitude(time_boot_ms, eta, nu, source_system=self.system_id)
            sent += ["LOCAL_POSITION_NED", "ATTITUDE"]
            if self.origin is not None:
                lat, lon = self.origin.to_geodetic(float(eta[0]), float(eta[1]))
                self.endpoint.send_global_position_int(time_boot_ms, lat, lon, self.origin.alt_m, eta, nu,
                                                       source_system=self.system_id)
                sent.append("GLOBAL_POSITION_INT")
            for name, value in (named_values or {}).items():
                self.endpoint.send_named_value_float(time_boot_ms, name, value, source_system=self.system_id)
                sent.append("NAMED_VALUE_FLOAT")
            base = time_ns if self._next_state_ns is None else self._next_state_ns
            self._next_state_ns = self._advance(base, time_ns, self.period_ns)
        for name in sent:
            self.sent[name] += 1
        return sent


STATE_FIELDS = {"LOCAL_POSITION_NED": ("x", "y", "vx", "vy"), "ATTITUDE": ("yaw", "yawspeed")}
"""The fields of the two messages a vehicle state is made of (:func:`vehicle_state`)."""


def usable_state_message(message: Any) -> bool:
    """False for a LOCAL_POSITION_NED or ATTITUDE whose state fields are not all finite (a NaN must not reach a controller)."""
    fields = STATE_FIELDS.get(message.get_type(), ())
    return all(math.isfinite(getattr(message, name)) for name in fields)


def vehicle_state(position: Any, attitude: Any) -> np.ndarray:
    """x = [N, E, psi, u, v, r] from a vehicle's LOCAL_POSITION_NED and ATTITUDE (the inverse of what is sent).

    The NED velocity (vx, vy) is rotated by -yaw into the body frame; the
    messages carry float32, so the state is float32-exact.
    """
    psi = float(attitude.yaw)
    c, s = math.cos(psi), math.sin(psi)
    u = c * position.vx + s * position.vy
    v = -s * position.vx + c * position.vy
    return np.array([position.x, position.y, psi, u, v, float(attitude.yawspeed)])
