"""MAVLink telemetry out, so a ground station can watch a run live (DESIGN section 6).

Per vehicle, HEARTBEAT (MAV_TYPE_SUBMARINE), LOCAL_POSITION_NED and ATTITUDE
with system id k + 1 (scenario order), through one
:class:`~links.mavlink.endpoint.MavlinkEndpoint`, logged to a ``.tlog``. The rates
are on the clock the caller passes: virtual time in ``cosim run`` (a run
faster than real time sends faster), wall time in ``cosim hil``.
"""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path

import numpy as np

from links.errors import BusError
from links.mavlink.endpoint import MavlinkEndpoint
from links.mavlink.telemetry import TelemetryPublisher


class TelemetryObserver:
    """Publishes every vehicle's state; called once per control step with ``(t_ns, states)``.

    Parameters
    ----------
    telemetry : cosim.config.hil.TelemetryConfig
        Connection string and rates.
    names : list of str
        Vehicle names, in scenario order (system id = index + 1).
    tlog_path : Path
        Where the sent frames are logged.
    on_failure : callable, optional
        Told each failed send (text); the run goes on either way.
    """

    def __init__(self, telemetry, names: list[str], tlog_path: Path, on_failure: Callable[[str], None] | None = None) -> None:
        self.on_failure = on_failure
        self.names = list(names)
        self.endpoint = MavlinkEndpoint(telemetry.connection, source_system=1, tlog_path=tlog_path)
        self.publishers = [
            TelemetryPublisher(self.endpoint, telemetry.rate_hz, telemetry.heartbeat_rate_hz, system_id=k + 1)
            for k in range(len(self.names))
        ]
        self.failures: list[str] = []

    def __call__(self, t_ns: int, states: dict[str, np.ndarray]) -> None:
        for publisher, name in zip(self.publishers, self.names):
            try:
                publisher.update(t_ns, states[name][:3], states[name][3:])
            except BusError as exc:  # a ground station going away must not stop the run
                self.failures.append(f"t={t_ns / 1e9:.3f} s: {exc}")
                if self.on_failure is not None:
                    self.on_failure(self.failures[-1])

    def close(self) -> None:
        self.endpoint.close()
