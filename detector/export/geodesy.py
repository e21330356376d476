"""Local ENU metres to WGS-84 latitude / longitude / ellipsoidal height, and back.

A recording's GNSS position is east / north / up metres about the mission origin. A
ROS ``NavSatFix`` wants geodetic coordinates, so the export places that origin at a
documented point on the WGS-84 ellipsoid and converts exactly (ENU -> ECEF ->
geodetic), not with a flat-earth approximation.
"""

from __future__ import annotations

import math

import numpy as np

WGS84_A = 6378137.0  # semi-major axis, m
WGS84_F = 1.0 / 298.257223563
WGS84_E2 = WGS84_F * (2.0 - WGS84_F)  # first eccentricity squared

# Default origin of the mission frame: the Université Toulouse III campus (where the
# method's authors work), at 150 m above the ellipsoid. Any origin can be given.
DEFAULT_ORIGIN: tuple[float, float, float] = (43.5615, 1.4677, 150.0)


def check_origin(origin: tuple[float, float, float]) -> tuple[float, float, float]:
    """Validate ``(latitude deg, longitude deg, height m)``; ValueError naming the bad part.

    Examples
    --------
    >>> check_origin((43.5, 1.4, 150))
    (43.5, 1.4, 150.0)
    """
    if len(origin) != 3:
        raise ValueError(f"origin: expected LAT,LON,ALT, got {len(origin)} values")
    lat, lon, alt = (float(v) for v in origin)
    if not (math.isfinite(lat) and -89.0 <= lat <= 89.0):
        raise ValueError(f"origin: latitude {lat!r} must be within -89..89 degrees")
    if not (math.isfinite(lon) and -180.0 <= lon <= 180.0):
        raise ValueError(f"origin: longitude {lon!r} must be within -180..180 degrees")
    if not (math.isfinite(alt) and -1000.0 <= alt <= 10000.0):
        raise ValueError(f"origin: height {alt!r} must be within -1000..10000 m")
    return lat, lon, alt


def _ecef(lat: np.ndarray, lon: np.ndarray, h: np.ndarray) -> np.ndarray:
    sl, cl = np.sin(lat), np.cos(lat)
    n = WGS84_A / np.sqrt(1.0 - WGS84_E2 * sl * sl)
    return np.stack(
        [(n + h) * cl * np.cos(lon), (n + h) * cl * np.sin(lon), (n * (1.0 - WGS84_E2) + h) * sl],
        axis=-1,
    )


def _rotation(lat0: float, lon0: float) -> np.ndarray:
    """Rows: the east, north, up unit vectors at the origin, in ECEF."""
    sf, cf, sl, cl = math.sin(lat0), math.cos(lat0), math.sin(lon0), math.cos(lon0)
    return np.array([[-sl, cl, 0.0], [-sf * cl, -sf * sl, cf], [cf * cl, cf * sl, sf]])


def enu_to_geodetic(
    east: np.ndarray, north: np.ndarray, up: np.ndarray, origin: tuple[float, float, float]
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Latitude, longitude (degrees) and ellipsoidal height (m) of ENU points.

    NaN in any coordinate gives NaN in all three outputs for that point.

    Examples
    --------
    >>> lat, lon, h = enu_to_geodetic(np.array([0.0]), np.array([1000.0]), np.array([0.0]),
    ...                               (0.0, 0.0, 0.0))
    >>> round(float(lat[0]), 6), round(float(lon[0]), 6)  # 110,574 m per degree there
    (0.009044, 0.0)
    """
    lat0, lon0, h0 = check_origin(origin)
    f0, l0 = math.radians(lat0), math.radians(lon0)
    enu = np.stack(np.broadcast_arrays(*(np.asarray(v, np.float64) for v in (east, north, up))), -1)
    xyz = _ecef(np.array(f0), np.array(l0), np.array(h0)) + enu @ _rotation(f0, l0)
    x, y, z = xyz[..., 0], xyz[..., 1], xyz[..., 2]
    p = np.hypot(x, y)
    lat = np.arctan2(z, p * (1.0 - WGS84_E2))
    h = np.zeros_like(p)
    # Fixed-point iteration on latitude; the error shrinks by about e^2 each step, so
    # eight steps reach float64 precision for any height within the checked range.
    for _ in range(8):
        sl = np.sin(lat)
        n = WGS84_A / np.sqrt(1.0 - WGS84_E2 * sl * sl)
        h = p / np.cos(lat) - n
        lat = np.arctan2(z, p * (1.0 - WGS84_E2 * n / (n + h)))
    return np.degrees(lat), np.degrees(np.arctan2(y, x)), h


def geodetic_to_enu(
    lat: np.ndarray, lon: np.ndarray, h: np.ndarray, origin: tuple[float, float, float]
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The inverse of :func:`enu_to_geodetic`: ENU metres about ``origin``.

    Examples
    --------
    >>> e, n, u = geodetic_to_enu(*enu_to_geodetic(np.array([12.5]), np.array([-3.0]),
    ...                           np.array([1.0]), (43.5, 1.4, 150.0)), (43.5, 1.4, 150.0))
    >>> [round(float(v[0]), 9) for v in (e, n, u)]
    [12.5, -3.0, 1.0]
    """
    lat0, lon0, h0 = check_origin(origin)
    f0, l0 = math.radians(lat0), math.radians(lon0)
    xyz = _ecef(np.radians(lat), np.radians(lon), np.asarray(h, np.float64))
    d = (xyz - _ecef(np.array(f0), np.array(l0), np.array(h0))) @ _rotation(f0, l0).T
    return d[..., 0], d[..., 1], d[..., 2]
