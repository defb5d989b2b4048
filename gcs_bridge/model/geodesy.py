"""Local NED ↔ geodetic coordinates about an origin (pure).

The local frame is the tangent plane at the origin; it is mapped onto the sphere of radius
EARTH_RADIUS_M with the azimuthal equidistant projection (Snyder, *Map Projections — A Working Manual*,
USGS Professional Paper 1395, 1987, ch. 25, spherical forward and inverse formulas), the projection PX4
uses for its local frame. Distances along great circles through the origin are exact; altitude is the origin's
minus the local z (NED: z down).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

#: the sphere PX4 and most autopilots project on (PX4: CONSTANTS_RADIUS_OF_EARTH)
EARTH_RADIUS_M = 6_371_000.0
#: PX4 SITL's default home (PX4_HOME_LAT/LON/ALT): the origin when none is configured
PX4_SITL_ORIGIN = (47.397742, 8.545594, 488.0)


@dataclass(frozen=True, slots=True)
class GeodeticOrigin:
    """Where the local frame's origin lies: latitude and longitude in degrees, altitude m above MSL."""

    latitude_deg: float
    longitude_deg: float
    altitude_m: float

    def __post_init__(self) -> None:
        if not (math.isfinite(self.latitude_deg) and -90.0 < self.latitude_deg < 90.0):
            raise ValueError(f"origin latitude must be in (-90, 90) degrees, got {self.latitude_deg!r}")
        if not (math.isfinite(self.longitude_deg) and -180.0 <= self.longitude_deg <= 180.0):
            raise ValueError(f"origin longitude must be in [-180, 180] degrees, got {self.longitude_deg!r}")
        if not math.isfinite(self.altitude_m):
            raise ValueError(f"origin altitude must be finite, got {self.altitude_m!r}")

    def to_geodetic(self, north_m: float, east_m: float, down_m: float) -> tuple[float, float, float]:
        """(latitude °, longitude °, altitude m MSL) of a local NED point."""
        lat0, lon0 = math.radians(self.latitude_deg), math.radians(self.longitude_deg)
        x, y = north_m / EARTH_RADIUS_M, east_m / EARTH_RADIUS_M
        c = math.hypot(x, y)                      # angular distance from the origin
        if c == 0.0:
            return self.latitude_deg, self.longitude_deg, self.altitude_m - down_m
        sin_c, cos_c = math.sin(c), math.cos(c)
        lat = math.asin(cos_c * math.sin(lat0) + x * sin_c * math.cos(lat0) / c)
        lon = lon0 + math.atan2(y * sin_c, c * math.cos(lat0) * cos_c - x * math.sin(lat0) * sin_c)
        lon_deg = (math.degrees(lon) + 180.0) % 360.0 - 180.0
        return math.degrees(lat), lon_deg, self.altitude_m - down_m

    def to_local(self, latitude_deg: float, longitude_deg: float, altitude_m: float) -> tuple[float, float, float]:
        """The local NED point of a geodetic position (the inverse of `to_geodetic`)."""
        lat0, lon0 = math.radians(self.latitude_deg), math.radians(self.longitude_deg)
        lat, dlon = math.radians(latitude_deg), math.radians(longitude_deg) - lon0
        cos_c = math.sin(lat0) * math.sin(lat) + math.cos(lat0) * math.cos(lat) * math.cos(dlon)
        c = math.acos(max(-1.0, min(1.0, cos_c)))
        k = 1.0 if c == 0.0 else c / math.sin(c)
        north = k * (math.cos(lat0) * math.sin(lat) - math.sin(lat0) * math.cos(lat) * math.cos(dlon))
        east = k * math.cos(lat) * math.sin(dlon)
        return north * EARTH_RADIUS_M, east * EARTH_RADIUS_M, self.altitude_m - altitude_m


__all__ = ["EARTH_RADIUS_M", "PX4_SITL_ORIGIN", "GeodeticOrigin"]
