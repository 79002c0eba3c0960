"""ENU <-> geodetic (mavplan.geodesy): exact to a millimetre, checked against an independent implementation."""

from __future__ import annotations

import math

import numpy as np
import pymap3d
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from mavplan.geodesy import (
    GeodeticOrigin,
    enu_points_to_geodetic,
    enu_to_geodetic,
    geodetic_to_enu,
    relative_altitude,
)

SITL = GeodeticOrigin(-35.363261, 149.165230, 584.0)
ORIGINS = [
    SITL,
    GeodeticOrigin(80.0, 15.5, 120.0),
    GeodeticOrigin(-89.0, -45.0, 2800.0),
    GeodeticOrigin(0.0, 179.9, 0.0),
]
WGS84_A = 6378137.0
WGS84_F = 1 / 298.257223563
WGS84_E2 = WGS84_F * (2 - WGS84_F)


def _points_out_to(radius_m: float, n: int, seed: int) -> np.ndarray:
    rng = np.random.default_rng(seed)
    east, north = rng.uniform(-radius_m, radius_m, (2, n))
    up = rng.uniform(-100.0, 3000.0, n)
    return np.column_stack([east, north, up])


def _ecef_gap_m(lat1, lon1, h1, lat2, lon2, h2) -> np.ndarray:
    """Distance (m) between two sets of geodetic points, via ECEF."""
    a = np.array(pymap3d.geodetic2ecef(lat1, lon1, h1))
    b = np.array(pymap3d.geodetic2ecef(lat2, lon2, h2))
    return np.linalg.norm(a - b, axis=0)


@pytest.mark.parametrize("origin", ORIGINS, ids=lambda o: f"lat{o.lat_deg:g}")
def test_round_trip_enu_geodetic_enu_is_within_a_millimetre_out_to_50_km(origin):
    p = _points_out_to(50_000.0, 200, seed=1)
    lat, lon, h = enu_to_geodetic(p[:, 0], p[:, 1], p[:, 2], origin)
    e, n, u = geodetic_to_enu(lat, lon, h, origin)
    err = np.linalg.norm(np.column_stack([e, n, u]) - p, axis=1)
    assert err.max() < 1e-3


@pytest.mark.parametrize("origin", ORIGINS, ids=lambda o: f"lat{o.lat_deg:g}")
def test_enu_to_geodetic_agrees_with_pymap3d_within_a_millimetre(origin):
    p = _points_out_to(50_000.0, 200, seed=2)
    lat, lon, h = enu_to_geodetic(p[:, 0], p[:, 1], p[:, 2], origin)
    lat_ref, lon_ref, h_ref = pymap3d.enu2geodetic(p[:, 0], p[:, 1], p[:, 2], origin.lat_deg, origin.lon_deg, origin.height_m)
    assert _ecef_gap_m(lat, lon, h, lat_ref, lon_ref, h_ref).max() < 1e-3


@pytest.mark.parametrize("origin", ORIGINS, ids=lambda o: f"lat{o.lat_deg:g}")
def test_geodetic_to_enu_agrees_with_pymap3d_within_a_millimetre(origin):
    p = _points_out_to(50_000.0, 100, seed=3)
    lat, lon, h = pymap3d.enu2geodetic(p[:, 0], p[:, 1], p[:, 2], origin.lat_deg, origin.lon_deg, origin.height_m)
    e, n, u = geodetic_to_enu(lat, lon, h, origin)
    e_ref, n_ref, u_ref = pymap3d.geodetic2enu(lat, lon, h, origin.lat_deg, origin.lon_deg, origin.height_m)
    gap = np.linalg.norm(np.column_stack([e - e_ref, n - n_ref, u - u_ref]), axis=1)
    assert gap.max() < 1e-3


@settings(max_examples=60, deadline=None, derandomize=True)
@given(
    lat0=st.floats(-89.5, 89.5),
    lon0=st.floats(-180.0, 180.0),
    east=st.floats(-50_000, 50_000),
    north=st.floats(-50_000, 50_000),
    up=st.floats(-200, 5_000),
)
def test_any_origin_round_trips_and_matches_pymap3d(lat0, lon0, east, north, up):
    origin = GeodeticOrigin(lat0, lon0, 100.0)
    lat, lon, h = enu_to_geodetic(east, north, up, origin)
    back = np.array(geodetic_to_enu(lat, lon, h, origin), dtype=float)
    assert np.linalg.norm(back - [east, north, up]) < 1e-3
    ref = pymap3d.enu2geodetic(east, north, up, lat0, lon0, 100.0)
    assert _ecef_gap_m(lat, lon, h, *ref) < 1e-3


def test_origin_maps_to_its_own_coordinates():
    lat, lon, h = enu_to_geodetic(0.0, 0.0, 0.0, SITL)
    assert float(lat) == pytest.approx(SITL.lat_deg, abs=1e-12)
    assert float(lon) == pytest.approx(SITL.lon_deg, abs=1e-12)
    assert float(h) == pytest.approx(SITL.height_m, abs=1e-6)


def _radii_of_curvature(lat_deg: float) -> tuple[float, float]:
    """Meridian (north-south) and prime-vertical (east-west) radii of WGS84 at ``lat_deg`` (m)."""
    s2 = math.sin(math.radians(lat_deg)) ** 2
    w = math.sqrt(1 - WGS84_E2 * s2)
    return WGS84_A * (1 - WGS84_E2) / w**3, WGS84_A / w


@pytest.mark.parametrize("distance_m", [500.0, 5_000.0, 50_000.0])
def test_relative_altitude_exceeds_enu_up_by_d_squared_over_2r(distance_m):
    m_radius, n_radius = _radii_of_curvature(SITL.lat_deg)
    points = np.array([[distance_m, 0.0, 150.0], [0.0, distance_m, 150.0]])
    rel = relative_altitude(points, [0.0, 0.0, 0.0], SITL)
    expected = np.array([distance_m**2 / (2 * n_radius), distance_m**2 / (2 * m_radius)])
    # the d^2/2R term, to 1 % plus a millimetre (higher-order terms grow as d^4)
    np.testing.assert_allclose(rel - 150.0, expected, rtol=1e-2, atol=1e-3)
    if distance_m == 500.0:
        assert 0.015 < rel[0] - 150.0 < 0.025  # "2 cm at 500 m" (DESIGN.md)


def test_relative_altitude_is_height_above_home_not_above_origin():
    home = np.array([200.0, -100.0, 5.0])
    point = np.array([[200.0, -100.0, 105.0]])
    assert relative_altitude(point, home, SITL)[0] == pytest.approx(100.0, abs=1e-6)
    lat, lon, h = enu_points_to_geodetic(np.vstack([home, point[0]]), SITL).T
    assert h[1] - h[0] == pytest.approx(relative_altitude(point, home, SITL)[0], abs=1e-9)
