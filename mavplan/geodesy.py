"""Local east-north-up (ENU) metres <-> WGS84 latitude, longitude, height, with pyproj.

The conversion is exact: geodetic -> geocentric (ECEF, ``+proj=cart``) ->
topocentric ENU around the origin (``+proj=topocentric``), as one PROJ
pipeline, and its inverse.  No flat-earth shortcut: at 50 km the up axis of
the local frame is already ~196 m off the local vertical.

Heights: ``h`` is ellipsoidal height in metres.  mavplan places the origin at
ellipsoidal height ``h0`` (the scenario's ``origin.alt_amsl``; the geoid
separation is not modelled, which shifts every height by the same constant and
leaves heights relative to the origin, as MAVLink's relative-altitude frames
use, exact).  Units: degrees and metres throughout.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache
from typing import TYPE_CHECKING

import numpy as np

if TYPE_CHECKING:
    from pyproj import Transformer


@dataclass(frozen=True)
class GeodeticOrigin:
    """Where the local frame's (0, 0, 0) sits: latitude, longitude (deg), height (m)."""

    lat_deg: float
    lon_deg: float
    height_m: float = 0.0


@lru_cache(maxsize=64)
def _pipeline(lat0: float, lon0: float, h0: float) -> Transformer:
    """The PROJ pipeline of one origin, built once per process (pyproj is imported on first use, ~0.1 s)."""
    from pyproj import Transformer

    return Transformer.from_pipeline(
        "+proj=pipeline "
        "+step +proj=axisswap +order=2,1 "  # lat, lon order in and out
        "+step +proj=unitconvert +xy_in=deg +xy_out=rad "
        "+step +proj=cart +ellps=WGS84 "
        f"+step +proj=topocentric +ellps=WGS84 +lat_0={lat0!r} +lon_0={lon0!r} +h_0={h0!r}"
    )


def geodetic_to_enu(
    lat_deg, lon_deg, height_m, origin: GeodeticOrigin
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Latitude, longitude (deg) and ellipsoidal height (m) -> east, north, up (m) around ``origin``."""
    t = _pipeline(origin.lat_deg, origin.lon_deg, origin.height_m)
    e, n, u = t.transform(
        np.asarray(lat_deg, dtype=float),
        np.asarray(lon_deg, dtype=float),
        np.asarray(height_m, dtype=float),
    )
    return np.asarray(e), np.asarray(n), np.asarray(u)


def enu_to_geodetic(
    east_m, north_m, up_m, origin: GeodeticOrigin
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """East, north, up (m) around ``origin`` -> latitude, longitude (deg), ellipsoidal height (m)."""
    from pyproj.enums import TransformDirection

    t = _pipeline(origin.lat_deg, origin.lon_deg, origin.height_m)
    lat, lon, h = t.transform(
        np.asarray(east_m, dtype=float),
        np.asarray(north_m, dtype=float),
        np.asarray(up_m, dtype=float),
        direction=TransformDirection.INVERSE,
    )
    return np.asarray(lat), np.asarray(lon), np.asarray(h)


def enu_points_to_geodetic(points_enu: np.ndarray, origin: GeodeticOrigin) -> np.ndarray:
    """(M, 3) ENU metres -> (M, 3) columns latitude deg, longitude deg, ellipsoidal height m."""
    p = np.atleast_2d(np.asarray(points_enu, dtype=float))
    lat, lon, h = enu_to_geodetic(p[:, 0], p[:, 1], p[:, 2], origin)
    return np.column_stack([lat, lon, h])


def relative_altitude(points_enu: np.ndarray, home_enu, origin: GeodeticOrigin) -> np.ndarray:
    """Height above home (m) of ENU points, as MAV_FRAME_GLOBAL_RELATIVE_ALT reads it.

    This is ellipsoidal height minus home's ellipsoidal height, which differs
    from the ENU up coordinate by about d^2 / 2R (2 cm at 500 m, 196 m at 50 km).
    """
    h = enu_points_to_geodetic(points_enu, origin)[:, 2]
    h_home = enu_points_to_geodetic(np.asarray(home_enu, dtype=float).reshape(1, 3), origin)[0, 2]
    return h - h_home
