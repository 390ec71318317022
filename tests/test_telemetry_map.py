"""Telemetry a ground station maps: GLOBAL_POSITION_INT from a geodetic origin, SYS_STATUS, NAMED_VALUE_FLOAT.

The geodetic conversion is checked against the WGS-84 lengths of a degree;
the messages against pymavlink's parser; the whole path against a MAVSDK
client (a ground station's telemetry library) reading a live ``cosim hil`` run.
"""

from __future__ import annotations

import math
import threading
import time

import numpy as np
import pyarrow.parquet as pq
import pytest
import yaml
from hil_helpers import CONFIGS, cosim
from pymavlink import mavutil

from links.mavlink.connection import free_ports
from links.mavlink.endpoint import MavlinkEndpoint
from links.mavlink.geodetic import GeodeticOrigin
from links.mavlink.telemetry import TelemetryPublisher

ORIGIN = GeodeticOrigin(63.4305, 10.3951, -12.0)  # Trondheim harbour, 12 m down


@pytest.mark.parametrize(
    "lat, metres_per_degree_lat, metres_per_degree_lon",
    [(0.0, 110_574, 111_320), (45.0, 111_132, 78_847), (60.0, 111_412, 55_800)],  # WGS-84 tables
)
def test_a_degree_has_its_wgs84_length(lat, metres_per_degree_lat, metres_per_degree_lon) -> None:
    origin = GeodeticOrigin(lat, 10.0)
    north_lat, _ = origin.to_geodetic(1000.0, 0.0)
    _, east_lon = origin.to_geodetic(0.0, 1000.0)
    assert 1000.0 / (north_lat - lat) == pytest.approx(metres_per_degree_lat, abs=1.0)
    assert 1000.0 / (east_lon - 10.0) == pytest.approx(metres_per_degree_lon, abs=1.0)
    assert origin.to_local(*origin.to_geodetic(4.0, -3.0)) == pytest.approx((4.0, -3.0), abs=1e-6)  # degrees near 10 hold ~1e-9 m


def test_global_position_sys_status_and_named_values_on_the_wire() -> None:
    (port,) = free_ports("127.0.0.1")
    client = mavutil.mavlink_connection(f"udpin:127.0.0.1:{port}", dialect="common")
    try:
        with MavlinkEndpoint(f"udpout:127.0.0.1:{port}", source_system=2) as vehicle:
            publisher = TelemetryPublisher(vehicle, origin=ORIGIN)
            sent = publisher.update(3_000_000_000, [4.0, 3.0, -0.5 * math.pi], [0.2, 0.1, 0.0], load=0.173,
                                    named_values={"DOCK_DIST": 5.83, "BRG_VIOL": 0.25})
            got = {}
            for _ in range(len(sent)):
                m = client.recv_match(blocking=True, timeout=2.0)
                got.setdefault(m.get_type(), []).append(m)
    finally:
        client.close()
    assert sent == ["HEARTBEAT", "SYS_STATUS", "LOCAL_POSITION_NED", "ATTITUDE", "GLOBAL_POSITION_INT",
                    "NAMED_VALUE_FLOAT", "NAMED_VALUE_FLOAT"]
    position = got["GLOBAL_POSITION_INT"][0]
    lat, lon = ORIGIN.to_geodetic(4.0, 3.0)
    assert (position.lat, position.lon) == (round(lat * 1e7), round(lon * 1e7))
    assert position.alt == -12_000 and position.relative_alt == 0 and position.time_boot_ms == 3000
    assert position.hdg == 27_000  # psi = -90 deg is heading 270 deg
    # body (u, v) = (0.2, 0.1) at psi = -90 deg: north = v = 0.1, east = -u = -0.2 [m/s] in cm/s
    assert (position.vx, position.vy) == (10, -20)
    assert got["SYS_STATUS"][0].load == 173  # per mille of the control period
    named = {m.name: m.value for m in got["NAMED_VALUE_FLOAT"]}
    assert named == {"DOCK_DIST": pytest.approx(5.83), "BRG_VIOL": pytest.approx(0.25)}


@pytest.mark.slow
def test_mavsdk_sees_each_vehicle_at_its_latitude_and_longitude(tmp_path) -> None:
    from mavsdk import ComponentType, Configuration, Mavsdk
    from mavsdk.plugins.telemetry import Telemetry

    (port,) = free_ports("127.0.0.1")
    data = yaml.safe_load((CONFIGS / "sil_virtual.yaml").read_text())
    data["telemetry"] = {"connection": f"udpout:127.0.0.1:{port}", "rate_hz": 10,
                         "origin": {"lat": ORIGIN.lat_deg, "lon": ORIGIN.lon_deg, "alt_m": ORIGIN.alt_m},
                         "named_values": True}
    config = tmp_path / "map.yaml"
    config.write_text(yaml.safe_dump(data))
    ground_station = Mavsdk(Configuration.create_with_component_type(ComponentType.GROUND_STATION))
    ground_station.add_any_connection(f"udpin://127.0.0.1:{port}")
    out = tmp_path / "map"
    proc = cosim("hil", str(config), "--duration", "8", "--out", str(out))
    seen: dict[int, list] = {}
    lock = threading.Lock()
    try:
        deadline = time.monotonic() + 90
        subscribed: set[int] = set()
        telemetries = []
        while proc.poll() is None and time.monotonic() < deadline:
            for system in ground_station.get_systems():
                system_id = system.get_system_id()
                if system_id not in subscribed:
                    subscribed.add(system_id)
                    telemetries.append(Telemetry(system))

                    def on_position(position, user_data, sid=system_id):
                        with lock:
                            seen.setdefault(sid, []).append((position.latitude_deg, position.longitude_deg,
                                                             position.absolute_altitude_m))

                    telemetries[-1].subscribe_position(on_position)
            time.sleep(0.1)
        text, _ = proc.communicate(timeout=60)
    finally:
        ground_station.destroy()
    assert proc.returncode == 0, text
    ts = pq.read_table(out / "timeseries.parquet").to_pydict()
    for system_id, name in ((1, "v1"), (2, "v2")):
        samples = seen.get(system_id, [])
        assert len(samples) >= 10, (system_id, len(samples))
        track = np.column_stack([ts[f"{name}.N"], ts[f"{name}.E"]])
        for lat, lon, alt in samples:
            north, east = ORIGIN.to_local(lat, lon)
            # on the vehicle's recorded track, to the 1e-7 deg (1.1 cm) of GLOBAL_POSITION_INT
            assert np.min(np.hypot(track[:, 0] - north, track[:, 1] - east)) < 0.02, (name, north, east)
            assert alt == pytest.approx(ORIGIN.alt_m, abs=0.01)
    tlog = mavutil.mavlink_connection(str(out / "telemetry.tlog"))
    named = {}
    while (m := tlog.recv_match(type="NAMED_VALUE_FLOAT")) is not None:
        named.setdefault(m.name, []).append(m.value)
    first_gap = math.hypot(ts["v1.N"][0] - ts["v2.N"][0], ts["v1.E"][0] - ts["v2.E"][0])
    assert named["DOCK_DIST"][0] == pytest.approx(first_gap, rel=1e-6)
    assert min(named["BRG_VIOL"]) >= 0.0
