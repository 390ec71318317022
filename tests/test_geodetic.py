"""The local tangent plane is pymap3d's (issue 23, H): exact to 1 mm over the working area, also far north.

The first-order formula it replaced is shown off by more than 1 mm there (why it went).
"""

from __future__ import annotations

import math

import pymap3d
import pytest

from links.mavlink.geodetic import GeodeticOrigin

#: Trondheim fjord (the paper's waters), the equator, and the far south.
ORIGINS = [GeodeticOrigin(63.43, 10.39, 0.0), GeodeticOrigin(0.0, -179.9, 0.0), GeodeticOrigin(-54.8, -68.3, 5.0)]
AREA = [(n, e) for n in (-1000.0, -300.0, 0.0, 250.0, 1000.0) for e in (-1000.0, -40.0, 0.0, 300.0, 1000.0)]


def geodesic_offsets(origin: GeodeticOrigin, lat: float, lon: float) -> tuple[float, float]:
    """(north, east) of a point in the origin's tangent plane, through ECEF written out here (WGS-84)."""
    a, f = 6378137.0, 1 / 298.257223563
    e2 = f * (2 - f)

    def ecef(lat_deg, lon_deg, h):
        la, lo = math.radians(lat_deg), math.radians(lon_deg)
        n = a / math.sqrt(1 - e2 * math.sin(la) ** 2)
        return ((n + h) * math.cos(la) * math.cos(lo), (n + h) * math.cos(la) * math.sin(lo), (n * (1 - e2) + h) * math.sin(la))

    x0, y0, z0 = ecef(origin.lat_deg, origin.lon_deg, origin.alt_m)
    lat_r = math.radians(origin.lat_deg)
    la, lo = math.radians(origin.lat_deg), math.radians(origin.lon_deg)
    up_h = 0.0
    # the point lies in the tangent plane: find its height above the ellipsoid that keeps "down" = 0
    for _ in range(5):
        x, y, z = ecef(lat, lon, origin.alt_m + up_h)
        dx, dy, dz = x - x0, y - y0, z - z0
        up = math.cos(la) * math.cos(lo) * dx + math.cos(la) * math.sin(lo) * dy + math.sin(la) * dz
        up_h -= up
    north = -math.sin(lat_r) * math.cos(lo) * dx - math.sin(lat_r) * math.sin(lo) * dy + math.cos(lat_r) * dz
    east = -math.sin(lo) * dx + math.cos(lo) * dy
    return north, east


@pytest.mark.parametrize("origin", ORIGINS)
def test_the_conversion_is_exact_to_a_millimetre_over_the_working_area(origin):
    for north, east in AREA:
        lat, lon = origin.to_geodetic(north, east)
        n, e = geodesic_offsets(origin, lat, lon)
        assert math.hypot(n - north, e - east) < 1e-3, (north, east)
        back = origin.to_local(lat, lon)
        assert math.hypot(back[0] - north, back[1] - east) < 1e-3


def test_the_first_order_formula_it_replaced_is_off_by_centimetres():
    origin = ORIGINS[0]
    s = math.sin(math.radians(origin.lat_deg))
    a, f = 6378137.0, 1 / 298.257223563
    e2 = f * (2 - f)
    meridional, prime_vertical = a * (1 - e2) / (1 - e2 * s * s) ** 1.5, a / math.sqrt(1 - e2 * s * s)
    lat = origin.lat_deg + math.degrees(300.0 / meridional)
    lon = origin.lon_deg + math.degrees(300.0 / (prime_vertical * math.cos(math.radians(origin.lat_deg))))
    n, e, _ = pymap3d.geodetic2ned(lat, lon, 0.0, origin.lat_deg, origin.lon_deg, 0.0)
    assert math.hypot(n - 300.0, e - 300.0) > 0.01
