"""MAVLink telemetry out, so a ground station can watch a run live (DESIGN section 6).

Per vehicle (system id k + 1, scenario order), through one
:class:`~links.mavlink.endpoint.MavlinkEndpoint`, logged to a ``.tlog``:
HEARTBEAT (MAV_TYPE_SUBMARINE) and SYS_STATUS (load = the controller's step
time over the control period), LOCAL_POSITION_NED and ATTITUDE; with
``telemetry.origin`` GLOBAL_POSITION_INT (the vehicle on QGroundControl's map);
with ``telemetry.named_values`` NAMED_VALUE_FLOAT ``DOCK_DIST`` (the docking
pair's distance) and ``BRG_VIOL`` (the vehicle's worst camera bearing outside
its cone now, the same figure as the run's ``max_bearing_violation_deg``). The
rates are on the clock the caller passes: virtual time in ``cosim run`` (a
run faster than real time sends faster), wall time in ``cosim hil``.

The ``.tlog`` is stamped in the run's timeline: the wall time the observer
started plus the step's time, the timeline ``time_boot_ms`` counts in. A
MAVProxy or QGroundControl replay of a run faster than real time then plays at
the simulated pace, not several times too fast.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
import time
from pathlib import Path

import numpy as np

from controllers.model import STATE_NAMES
from controllers.problem import DockingProblem
from cosim.config.actuation import TelemetryConfig
from cosim.config.spec import RunSpec
from cosim.loop.control_loop import StepRecord
from cosim.results.metrics import bearing_violations_deg, docking_distance
from links.errors import BusError
from links.mavlink.endpoint import MavlinkEndpoint
from links.mavlink.geodetic import GeodeticOrigin
from links.mavlink.telemetry import TelemetryPublisher


class TelemetryObserver:
    """Publishes every vehicle's state; called once per control step with the step's record.

    Parameters
    ----------
    telemetry : TelemetryConfig
        Connection, rates, origin, named values.
    names : sequence of str
        The vehicles, in scenario order (system id k + 1).
    period_s : float
        The control period (the SYS_STATUS load is the step time over it).
    problem : DockingProblem, optional
        The run's docking problem, for the named values (``telemetry.named_values``).
    dock_radius_m : float
        The docking criterion's radius (the bearing violations ignore the last metres as the metrics do).
    tlog_path : Path
        Where the sent frames are logged.
    on_failure : callable, optional
        Told each failed send (text); the run goes on either way.
    """

    def __init__(self, telemetry: TelemetryConfig, names: Sequence[str], period_s: float,
                 problem: DockingProblem | None, dock_radius_m: float, tlog_path: Path,
                 on_failure: Callable[[str], None] | None = None) -> None:
        self.on_failure = on_failure
        self.names = list(names)
        self.period_s = period_s
        origin = telemetry.origin
        geodetic = None if origin is None else GeodeticOrigin(origin.lat, origin.lon, origin.alt_m)
        self.problem = problem if telemetry.named_values else None
        self.dock_radius_m = dock_radius_m
        self.epoch_s = time.time()
        self.sim_s = 0.0
        self.endpoint = MavlinkEndpoint(telemetry.connection, source_system=1, tlog_path=tlog_path,
                                        tlog_clock=self.tlog_clock)
        self.publishers = [
            TelemetryPublisher(self.endpoint, telemetry.rate_hz, telemetry.heartbeat_rate_hz, system_id=k + 1,
                               origin=geodetic)
            for k in range(len(self.names))
        ]
        self.failures: list[str] = []

    def tlog_clock(self) -> float:
        """The ``.tlog`` stamp [s since the Unix epoch]: the observer's start plus the current step's time."""
        return self.epoch_s + self.sim_s

    def named_values(self, states: dict[str, np.ndarray]) -> dict[str, dict[str, float]]:
        """Per vehicle ``{"DOCK_DIST": m, "BRG_VIOL": deg}`` for the current states (empty without named values)."""
        if self.problem is None:
            return {}
        now = {"time_s": np.zeros(1)}
        for name, x in states.items():
            for k, state in enumerate(STATE_NAMES):
                now[f"{name}.{state}"] = np.array([x[k]])
        distance = float(docking_distance(now, self.problem)[0])
        violations = bearing_violations_deg(now, self.problem, self.dock_radius_m)
        worst = {name: 0.0 for name in states}
        for cam in self.problem.cameras:
            worst[cam.vehicle] = max(worst[cam.vehicle], float(violations[cam.name][0]))
        return {name: {"DOCK_DIST": distance, "BRG_VIOL": worst[name]} for name in states}

    def __call__(self, record: StepRecord) -> None:
        states = record.states
        self.sim_s = record.t_ns / 1e9
        load = record.step_wall_s / self.period_s
        values = self.named_values(states)
        for publisher, name in zip(self.publishers, self.names):
            try:
                publisher.update(record.t_ns, states[name][:3], states[name][3:], load=load,
                                 named_values=values.get(name))
            except BusError as exc:  # a ground station going away must not stop the run
                self.failures.append(f"t={record.t_ns / 1e9:.3f} s: {exc}")
                if self.on_failure is not None:
                    self.on_failure(self.failures[-1])

    def close(self) -> None:
        self.endpoint.close()


def telemetry_observer(spec: RunSpec, tlog_path: Path, on_failure: Callable[[str], None] | None = None) -> TelemetryObserver:
    """The telemetry observer of a resolved run (its ``telemetry`` section, vehicles, period, problem)."""
    cfg = spec.cfg
    return TelemetryObserver(cfg.telemetry, [v.name for v in cfg.vehicles], cfg.controller.dt, spec.problem,
                             cfg.metrics.dock_radius_m, tlog_path, on_failure)
