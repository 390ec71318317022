"""telemetry.tlog is stamped in the run's simulated timeline (issue 23, E): a replay plays at the run's pace."""

from __future__ import annotations

import socket

import numpy as np
import pytest
from pymavlink import mavutil

from cosim.config.actuation import TelemetryConfig
from cosim.loop.control_loop import StepRecord
from cosim.loop.telemetry import TelemetryObserver


@pytest.fixture
def free_udp_port():
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _record(k: int, t_ns: int) -> StepRecord:
    states = {"v1": np.array([1.0 + k, 2.0, 0.1, 0.0, 0.0, 0.0]), "v2": np.array([0.0, -1.0, 0.0, 0.0, 0.0, 0.0])}
    return StepRecord(k, t_ns, states, {}, None, {}, 0.001, [], {})


def test_tlog_stamps_follow_time_boot_ms_not_the_wall_clock(tmp_path, free_udp_port):
    telemetry = TelemetryConfig(connection=f"udpout:127.0.0.1:{free_udp_port}", rate_hz=10.0)
    observer = TelemetryObserver(telemetry, ["v1", "v2"], 0.05, None, 0.25, tmp_path / "telemetry.tlog")
    try:
        for k in range(0, 200):  # 10 simulated seconds in a fraction of one wall second
            observer(_record(k, k * 50_000_000))
    finally:
        observer.close()
    log = mavutil.mavlink_connection(str(tmp_path / "telemetry.tlog"))
    stamps, boot_ms = [], []
    while (m := log.recv_match(type="LOCAL_POSITION_NED")) is not None:
        stamps.append(m._timestamp)
        boot_ms.append(m.time_boot_ms)
    assert len(stamps) >= 50
    # every record's stamp minus its time_boot_ms is the same instant: the run's start on the wall clock
    offsets = np.asarray(stamps) - np.asarray(boot_ms) / 1e3
    assert np.ptp(offsets) < 1e-3
    assert stamps[-1] - stamps[0] == pytest.approx((boot_ms[-1] - boot_ms[0]) / 1e3, abs=1e-3)
    assert stamps[-1] - stamps[0] > 9.0  # the simulated 10 s, although the loop took far less wall time
