"""Local north/east offsets <-> latitude and longitude around a geodetic origin (WGS-84), by pymap3d.

A ground station draws a vehicle on its map from GLOBAL_POSITION_INT; the
simulation knows positions in metres north and east of its origin, in the
origin's local tangent plane (NED, down = 0). The conversion is pymap3d's
``ned2geodetic`` / ``geodetic2ned`` (exact WGS-84 through ECEF). It replaced a
first-order formula (``lat = lat0 + N / M(lat0)``, ``lon = lon0 + E / (R_N cos lat0)``),
which is off by 3 cm at 300 m north and east of an origin at 63.4 deg N and
35 cm at 1 km (it ignores the meridians' convergence): more than the 1 mm a
docking scene needs (docs/reliability.md, H).
"""

from __future__ import annotations

from dataclasses import dataclass

import pymap3d

@dataclass(frozen=True)
class GeodeticOrigin:
    """Where north = east = 0 is on the Earth (degrees, WGS-84; altitude above mean sea level [m])."""

    lat_deg: float
    lon_deg: float
    alt_m: float = 0.0

    def to_geodetic(self, north_m: float, east_m: float) -> tuple[float, float]:
        """(lat, lon) [deg] of the point ``north_m``, ``east_m`` from the origin in its tangent plane."""
        lat, lon, _ = pymap3d.ned2geodetic(north_m, east_m, 0.0, self.lat_deg, self.lon_deg, self.alt_m)
        return float(lat), (float(lon) + 180.0) % 360.0 - 180.0

    def to_local(self, lat_deg: float, lon_deg: float) -> tuple[float, float]:
        """(north, east) [m] of a point at the origin's altitude (the inverse of :meth:`to_geodetic`)."""
        north, east, _ = pymap3d.geodetic2ned(lat_deg, lon_deg, self.alt_m, self.lat_deg, self.lon_deg, self.alt_m)
        return float(north), float(east)
