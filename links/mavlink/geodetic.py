"""Local north/east offsets <-> latitude and longitude around a geodetic origin (WGS-84).

A ground station draws a vehicle on its map from GLOBAL_POSITION_INT; the
simulation knows positions in metres north and east of its origin. Over the
hundreds of metres of a docking scene the local tangent plane is exact to well
under a millimetre: ``lat = lat0 + N / M(lat0)``, ``lon = lon0 + E / (R_N(lat0) cos lat0)``
with the WGS-84 meridional radius of curvature ``M`` and prime-vertical radius
``R_N``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

WGS84_A = 6378137.0
"""Semi-major axis [m]."""
WGS84_F = 1 / 298.257223563
WGS84_E2 = WGS84_F * (2 - WGS84_F)
"""First eccentricity squared."""


def radii_of_curvature(lat_deg: float) -> tuple[float, float]:
    """(meridional M, prime vertical R_N) radii of curvature [m] of WGS-84 at latitude ``lat_deg``."""
    s = math.sin(math.radians(lat_deg))
    w = 1.0 - WGS84_E2 * s * s
    return WGS84_A * (1.0 - WGS84_E2) / w**1.5, WGS84_A / math.sqrt(w)


@dataclass(frozen=True)
class GeodeticOrigin:
    """Where north = east = 0 is on the Earth (degrees, WGS-84; altitude above mean sea level [m])."""

    lat_deg: float
    lon_deg: float
    alt_m: float = 0.0

    def to_geodetic(self, north_m: float, east_m: float) -> tuple[float, float]:
        """(lat, lon) [deg] of a point ``north_m``, ``east_m`` from the origin."""
        meridional, prime_vertical = radii_of_curvature(self.lat_deg)
        lat = self.lat_deg + math.degrees(north_m / meridional)
        lon = self.lon_deg + math.degrees(east_m / (prime_vertical * math.cos(math.radians(self.lat_deg))))
        return lat, (lon + 180.0) % 360.0 - 180.0

    def to_local(self, lat_deg: float, lon_deg: float) -> tuple[float, float]:
        """(north, east) [m] of a point from the origin (the inverse of :meth:`to_geodetic`)."""
        meridional, prime_vertical = radii_of_curvature(self.lat_deg)
        dlon = (lon_deg - self.lon_deg + 180.0) % 360.0 - 180.0
        return (math.radians(lat_deg - self.lat_deg) * meridional,
                math.radians(dlon) * prime_vertical * math.cos(math.radians(self.lat_deg)))
