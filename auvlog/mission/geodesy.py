"""Local NED <-> geodetic coordinates around a :class:`GeoOrigin` (WGS84, flat earth).

Global mission frames carry lat/lon; the steering controller works in local NED metres.
The conversion is a flat-earth (equirectangular) approximation with the WGS84 meridian and
prime-vertical radii at the origin latitude; longitude differences wrap to +/-180.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

__all__ = ["DEFAULT_ORIGIN", "GeoOrigin", "global_to_local", "local_to_global"]

# WGS84
_WGS84_A = 6378137.0
_WGS84_F = 1.0 / 298.257223563
_WGS84_E2 = _WGS84_F * (2.0 - _WGS84_F)


@dataclass(frozen=True)
class GeoOrigin:
    """Geodetic origin of the local NED frame: lat_deg, lon_deg (degrees), alt_m (m)."""

    lat_deg: float
    lon_deg: float
    alt_m: float = 0.0


#: Origin of a run whose scenario sets none (GLOBAL_POSITION_INT to a ground station,
#: /plant/location for Foxglove's Map): Monterey Bay, where the Naval Postgraduate School
#: ran ARIES (lat deg, lon deg).
DEFAULT_ORIGIN = (36.6, -121.9)


def _radii(lat0_deg: float) -> tuple[float, float]:
    """(meridian radius, prime-vertical radius) in metres at latitude lat0_deg."""
    s = math.sin(math.radians(lat0_deg))
    w = 1.0 - _WGS84_E2 * s * s
    r_n = _WGS84_A / math.sqrt(w)
    r_m = _WGS84_A * (1.0 - _WGS84_E2) / (w * math.sqrt(w))
    return r_m, r_n


def global_to_local(lat_deg: float, lon_deg: float, origin: GeoOrigin) -> tuple[float, float]:
    """(north m, east m) of lat/lon (degrees) from origin, flat-earth (equirectangular).

    Uses the WGS84 meridian and prime-vertical radii at the origin latitude; the error
    grows with the square of the distance (well under 1 m within a few km).
    """
    r_m, r_n = _radii(origin.lat_deg)
    dlat = math.radians(lat_deg - origin.lat_deg)
    dlon_deg = (lon_deg - origin.lon_deg + 180.0) % 360.0 - 180.0
    dlon = math.radians(dlon_deg)
    return dlat * r_m, dlon * r_n * math.cos(math.radians(origin.lat_deg))


def local_to_global(x_m: float, y_m: float, origin: GeoOrigin) -> tuple[float, float]:
    """(lat deg, lon deg) of local north x_m / east y_m (m): inverse of global_to_local."""
    r_m, r_n = _radii(origin.lat_deg)
    lat = origin.lat_deg + math.degrees(x_m / r_m)
    lon = origin.lon_deg + math.degrees(y_m / (r_n * math.cos(math.radians(origin.lat_deg))))
    lon = (lon + 180.0) % 360.0 - 180.0
    return lat, lon

