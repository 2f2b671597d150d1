"""WGS84 geodesy: geodetic <-> ECEF <-> local ENU (frame ``E``) and UTM, all vectorized.

Conventions
-----------
* Angles in degrees wherever a name ends in ``_deg`` (and for every public latitude and
  longitude), distances in metres. Heights are ellipsoidal (above the WGS84 ellipsoid).
* Inputs broadcast like numpy: scalars or ``(N,)`` arrays of latitude/longitude/altitude
  give ``(3,)`` or ``(N, 3)`` positions; positions ``(3,)`` or ``(N, 3)`` give scalars
  (0-d arrays) or ``(N,)`` arrays back.
* ``E`` is the East-North-Up frame whose origin is a :class:`GeodeticPoint` (see
  docs/architecture.md); ``R_ECEF_E`` rotates E coordinates into ECEF.
* UTM is the transverse Mercator projection with ``k0 = 0.9996``, false easting 500 km and
  false northing 10 000 km in the southern hemisphere, computed with Krüger's series in
  ``n`` to 6th order (C. F. F. Karney, "Transverse Mercator with an accuracy of a few
  nanometers", J. Geodesy 85 (2011), eqs. (7)-(13), (35)-(36)). Within 4000 km of the
  central meridian the series is accurate to about 5 nm, i.e. far below a millimetre
  anywhere inside a zone (and its usual overlap).
* Meridian convergence ``gamma`` follows GeographicLib/Karney: it is the bearing of grid
  north measured clockwise from true north. It is positive east of the central meridian in
  the northern hemisphere; at Daejeon (36.37 N, 127.36 E, zone 52, central meridian 129 E)
  it is about -0.97 deg. A direction with true bearing ``beta`` has grid bearing
  ``beta - gamma``; for yaw angles measured counter-clockwise from east,
  ``yaw_true = yaw_grid - gamma``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import TypeAlias

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy.spatial.transform import Rotation

from gpsvwo.errors import GeodesyError
from gpsvwo.types import Trajectory

FloatArray: TypeAlias = NDArray[np.float64]

__all__ = [
    "WGS84_A",
    "WGS84_F",
    "WGS84_B",
    "WGS84_E2",
    "UTM_K0",
    "UTM_FALSE_EASTING_M",
    "UTM_FALSE_NORTHING_SOUTH_M",
    "GeodeticPoint",
    "LocalFrame",
    "geodetic_to_ecef",
    "ecef_to_geodetic",
    "R_ECEF_E",
    "ecef_to_enu",
    "enu_to_ecef",
    "geodetic_to_enu",
    "enu_to_geodetic",
    "utm_central_meridian_deg",
    "geodetic_to_utm",
    "utm_to_geodetic",
    "utm_convergence_deg",
    "utm_scale_factor",
    "utm_trajectory_to_enu",
    "enu_poses_to_utm",
    "enu_trajectory_to_utm",
]

# --------------------------------------------------------------------------- ellipsoid
WGS84_A: float = 6378137.0
"""WGS84 semi-major axis, m."""
WGS84_F: float = 1.0 / 298.257223563
"""WGS84 flattening."""
WGS84_B: float = WGS84_A * (1.0 - WGS84_F)
"""WGS84 semi-minor axis, m."""
WGS84_E2: float = WGS84_F * (2.0 - WGS84_F)
"""WGS84 first eccentricity squared."""
_E = math.sqrt(WGS84_E2)
_EP2 = WGS84_E2 / (1.0 - WGS84_E2)  # second eccentricity squared

UTM_K0: float = 0.9996
"""UTM central scale factor."""
UTM_FALSE_EASTING_M: float = 500_000.0
"""UTM false easting, m."""
UTM_FALSE_NORTHING_SOUTH_M: float = 10_000_000.0
"""UTM false northing in the southern hemisphere, m."""

# Points closer than this to the Earth's centre are rejected by ecef_to_geodetic (the
# geodetic latitude is ill-defined near the centre and Bowring's iteration needs p, z away
# from the evolute of the ellipse).
_MIN_ECEF_RADIUS_M = 0.5 * WGS84_A
# UTM/Krüger is used only this far (deg of longitude) from the central meridian.
_MAX_TM_DLON_DEG = 30.0


# --------------------------------------------------------------------------- Krüger series
def _krueger_coefficients() -> tuple[float, FloatArray, FloatArray]:
    """Rectifying radius A and the 6th-order alpha/beta series (Karney 2011, eqs. 14, 35, 36)."""
    n = WGS84_F / (2.0 - WGS84_F)
    n2, n3, n4, n5, n6 = n**2, n**3, n**4, n**5, n**6
    A = WGS84_A / (1.0 + n) * (1.0 + n2 / 4.0 + n4 / 64.0 + n6 / 256.0)
    alpha = np.array(
        [
            n / 2 - 2 * n2 / 3 + 5 * n3 / 16 + 41 * n4 / 180 - 127 * n5 / 288 + 7891 * n6 / 37800,
            13 * n2 / 48 - 3 * n3 / 5 + 557 * n4 / 1440 + 281 * n5 / 630 - 1983433 * n6 / 1935360,
            61 * n3 / 240 - 103 * n4 / 140 + 15061 * n5 / 26880 + 167603 * n6 / 181440,
            49561 * n4 / 161280 - 179 * n5 / 168 + 6601661 * n6 / 7257600,
            34729 * n5 / 80640 - 3418889 * n6 / 1995840,
            212378941 * n6 / 319334400,
        ]
    )
    beta = np.array(
        [
            n / 2 - 2 * n2 / 3 + 37 * n3 / 96 - n4 / 360 - 81 * n5 / 512 + 96199 * n6 / 604800,
            n2 / 48 + n3 / 15 - 437 * n4 / 1440 + 46 * n5 / 105 - 1118711 * n6 / 3870720,
            17 * n3 / 480 - 37 * n4 / 840 - 209 * n5 / 4480 + 5569 * n6 / 90720,
            4397 * n4 / 161280 - 11 * n5 / 504 - 830251 * n6 / 7257600,
            4583 * n5 / 161280 - 108847 * n6 / 3991680,
            20648693 * n6 / 638668800,
        ]
    )
    return A, alpha, beta


_TM_A, _TM_ALPHA, _TM_BETA = _krueger_coefficients()
_J2 = 2.0 * np.arange(1, 7, dtype=np.float64)  # 2j for j = 1..6


# --------------------------------------------------------------------------- validation
def _as_float(a: ArrayLike, name: str) -> FloatArray:
    try:
        arr = np.asarray(a, dtype=np.float64)
    except (TypeError, ValueError) as exc:
        raise GeodesyError(f"{name} must be numeric, got {a!r}") from exc
    if not np.all(np.isfinite(arr)):
        raise GeodesyError(f"{name} must be finite, got {arr}")
    return arr


def _check_lat(lat_deg: ArrayLike) -> FloatArray:
    lat = _as_float(lat_deg, "latitude")
    if np.any(np.abs(lat) > 90.0):
        raise GeodesyError(f"latitude must lie in [-90, 90] deg, got {lat}")
    return lat


def _check_positions(p: ArrayLike, name: str) -> FloatArray:
    arr = _as_float(p, name)
    if arr.ndim not in (1, 2) or arr.shape[-1] != 3:
        raise GeodesyError(f"{name} must have shape (3,) or (N, 3), got {arr.shape}")
    return arr


def _check_zone(zone: int) -> int:
    if isinstance(zone, bool) or not isinstance(zone, int | np.integer):
        raise GeodesyError(f"UTM zone must be an integer in 1..60, got {zone!r}")
    if not 1 <= int(zone) <= 60:
        raise GeodesyError(f"UTM zone must be in 1..60, got {zone}")
    return int(zone)


# --------------------------------------------------------------------------- points & frames
@dataclass(frozen=True, slots=True)
class GeodeticPoint:
    """A WGS84 geodetic position.

    Attributes:
        lat_deg: latitude in [-90, 90], deg.
        lon_deg: longitude in [-180, 180], deg.
        alt_m: ellipsoidal height, m.

    Raises:
        GeodesyError: a value is not finite or out of range.
    """

    lat_deg: float
    lon_deg: float
    alt_m: float = 0.0

    def __post_init__(self) -> None:
        for name in ("lat_deg", "lon_deg", "alt_m"):
            v = getattr(self, name)
            try:
                fv = float(v)
            except (TypeError, ValueError) as exc:
                raise GeodesyError(f"GeodeticPoint.{name} must be a number, got {v!r}") from exc
            if not math.isfinite(fv):
                raise GeodesyError(f"GeodeticPoint.{name} must be finite, got {v}")
            object.__setattr__(self, name, fv)
        if not -90.0 <= self.lat_deg <= 90.0:
            raise GeodesyError(f"GeodeticPoint.lat_deg must be in [-90, 90], got {self.lat_deg}")
        if not -180.0 <= self.lon_deg <= 180.0:
            raise GeodesyError(f"GeodeticPoint.lon_deg must be in [-180, 180], got {self.lon_deg}")

    def ecef(self) -> FloatArray:
        """ECEF position of the point, ``(3,)`` m."""
        return geodetic_to_ecef(self.lat_deg, self.lon_deg, self.alt_m)


class LocalFrame:
    """The local East-North-Up frame ``E`` anchored at a geodetic origin.

    Attributes:
        origin: the origin of E.
        p_ECEF_E: ``(3,)`` ECEF position of E's origin, m.
        R_ECEF_E: ``(3, 3)`` rotation of E coordinates into ECEF.
    """

    __slots__ = ("origin", "p_ECEF_E", "R_ECEF_E")

    def __init__(self, origin: GeodeticPoint) -> None:
        if not isinstance(origin, GeodeticPoint):
            raise GeodesyError(f"LocalFrame origin must be a GeodeticPoint, got {origin!r}")
        self.origin = origin
        self.p_ECEF_E: FloatArray = origin.ecef()
        self.R_ECEF_E: FloatArray = R_ECEF_E(origin.lat_deg, origin.lon_deg)

    def __repr__(self) -> str:
        return f"LocalFrame(origin={self.origin!r})"

    def to_enu(self, lat_deg: ArrayLike, lon_deg: ArrayLike, alt_m: ArrayLike = 0.0) -> FloatArray:
        """Geodetic coordinates -> positions in E, ``(3,)`` or ``(N, 3)`` m."""
        return geodetic_to_enu(lat_deg, lon_deg, alt_m, self.origin)

    def to_geodetic(self, p_E: ArrayLike) -> tuple[FloatArray, FloatArray, FloatArray]:
        """Positions in E ``(3,)`` / ``(N, 3)`` m -> ``(lat_deg, lon_deg, alt_m)``."""
        return enu_to_geodetic(p_E, self.origin)

    def ecef_to_enu(self, xyz: ArrayLike) -> FloatArray:
        """ECEF positions ``(3,)`` / ``(N, 3)`` m -> positions in E, same shape."""
        xyz_arr = _check_positions(xyz, "xyz")
        return (xyz_arr - self.p_ECEF_E) @ self.R_ECEF_E

    def enu_to_ecef(self, p_E: ArrayLike) -> FloatArray:
        """Positions in E ``(3,)`` / ``(N, 3)`` m -> ECEF positions, same shape."""
        p = _check_positions(p_E, "p_E")
        return p @ self.R_ECEF_E.T + self.p_ECEF_E

    def R_E_ENU(self, lat_deg: ArrayLike, lon_deg: ArrayLike) -> FloatArray:
        """Rotation of the local ENU frame at (lat, lon) into E, ``(3, 3)`` or ``(N, 3, 3)``.

        ``R_E_ENU(p) = R_ECEF_E(origin)^T · R_ECEF_E(p)``: E is the tangent frame at the
        origin, which is tilted with respect to the tangent frame of a distant point by about
        the angle subtended at the Earth's centre (1 mrad per 6.4 km).
        """
        return np.einsum("ji,...jk->...ik", self.R_ECEF_E, R_ECEF_E(lat_deg, lon_deg))


# --------------------------------------------------------------------------- ECEF
def geodetic_to_ecef(lat_deg: ArrayLike, lon_deg: ArrayLike, alt_m: ArrayLike = 0.0) -> FloatArray:
    """WGS84 geodetic -> ECEF.

    ``x = (N + h) cos(lat) cos(lon)``, ``y = (N + h) cos(lat) sin(lon)``,
    ``z = (N (1 - e^2) + h) sin(lat)`` with ``N = a / sqrt(1 - e^2 sin^2 lat)``.

    Args:
        lat_deg, lon_deg, alt_m: broadcastable scalars or ``(N,)`` arrays (deg, deg, m).

    Returns:
        ``(..., 3)`` ECEF positions, m (``(3,)`` for scalars).
    """
    lat = np.deg2rad(_check_lat(lat_deg))
    lon = np.deg2rad(_as_float(lon_deg, "longitude"))
    h = _as_float(alt_m, "altitude")
    lat, lon, h = np.broadcast_arrays(lat, lon, h)
    sl, cl = np.sin(lat), np.cos(lat)
    N = WGS84_A / np.sqrt(1.0 - WGS84_E2 * sl * sl)
    return np.stack(
        [(N + h) * cl * np.cos(lon), (N + h) * cl * np.sin(lon), (N * (1.0 - WGS84_E2) + h) * sl],
        axis=-1,
    )


def ecef_to_geodetic(xyz: ArrayLike) -> tuple[FloatArray, FloatArray, FloatArray]:
    """ECEF -> WGS84 geodetic, exact to well below a micrometre.

    Bowring's iteration on the parametric latitude ``beta`` (Bowring 1976),
    ``lat = atan2(z + e'^2 b sin^3 beta, p - e^2 a cos^3 beta)``,
    ``beta = atan2((1 - f) sin lat, cos lat)``, run to convergence (3 iterations suffice
    for any point more than 3000 km from the centre). The height uses the form that is
    well conditioned at the poles and on the equator,
    ``h = p cos(lat) + z sin(lat) - a sqrt(1 - e^2 sin^2 lat)``.

    Args:
        xyz: ``(3,)`` or ``(N, 3)`` ECEF positions, m.

    Returns:
        ``(lat_deg, lon_deg, alt_m)``, each 0-d or ``(N,)``; longitude in (-180, 180].

    Raises:
        GeodesyError: bad shape, non-finite values, or a point within 0.5 a of the centre.
    """
    p_xyz = _check_positions(xyz, "xyz")
    x, y, z = p_xyz[..., 0], p_xyz[..., 1], p_xyz[..., 2]
    p = np.hypot(x, y)
    if np.any(np.hypot(p, z) < _MIN_ECEF_RADIUS_M):
        raise GeodesyError(
            f"ECEF position closer than {_MIN_ECEF_RADIUS_M:.0f} m to the Earth's centre"
        )
    lon = np.arctan2(y, x)
    beta = np.arctan2(z, (1.0 - WGS84_F) * p)
    lat = beta
    for _ in range(10):
        sb, cb = np.sin(beta), np.cos(beta)
        lat = np.arctan2(z + _EP2 * WGS84_B * sb**3, p - WGS84_E2 * WGS84_A * cb**3)
        beta_new = np.arctan2((1.0 - WGS84_F) * np.sin(lat), np.cos(lat))
        done = np.all(np.abs(beta_new - beta) < 1e-15)
        beta = beta_new
        if done:
            break
    sl, cl = np.sin(lat), np.cos(lat)
    h = p * cl + z * sl - WGS84_A * np.sqrt(1.0 - WGS84_E2 * sl * sl)
    return np.rad2deg(lat), np.rad2deg(lon), h


def R_ECEF_E(lat0_deg: ArrayLike, lon0_deg: ArrayLike) -> FloatArray:
    """Rotation of the ENU frame at (lat0, lon0) into ECEF.

    Columns are the east, north and up unit vectors in ECEF::

        e = (-sin lon, cos lon, 0)
        n = (-sin lat cos lon, -sin lat sin lon, cos lat)
        u = ( cos lat cos lon,  cos lat sin lon, sin lat)

    Args:
        lat0_deg, lon0_deg: scalars or broadcastable ``(N,)`` arrays, deg.

    Returns:
        ``(3, 3)`` for scalars, else ``(N, 3, 3)``.
    """
    lat = np.deg2rad(_check_lat(lat0_deg))
    lon = np.deg2rad(_as_float(lon0_deg, "longitude"))
    lat, lon = np.broadcast_arrays(lat, lon)
    sl, cl, so, co = np.sin(lat), np.cos(lat), np.sin(lon), np.cos(lon)
    zero = np.zeros_like(lat)
    cols = [
        np.stack([-so, co, zero], axis=-1),
        np.stack([-sl * co, -sl * so, cl], axis=-1),
        np.stack([cl * co, cl * so, sl], axis=-1),
    ]
    return np.stack(cols, axis=-1)


def _frame(origin: GeodeticPoint) -> LocalFrame:
    if not isinstance(origin, GeodeticPoint):
        raise GeodesyError(f"origin must be a GeodeticPoint, got {origin!r}")
    return LocalFrame(origin)


def ecef_to_enu(xyz: ArrayLike, origin: GeodeticPoint) -> FloatArray:
    """ECEF -> E (ENU at ``origin``): ``p_E = R_ECEF_E^T (xyz - p_ECEF_E)``.

    Args:
        xyz: ``(3,)`` or ``(N, 3)`` ECEF positions, m.
        origin: origin of E.

    Returns:
        positions in E, same shape as ``xyz``, m.
    """
    return _frame(origin).ecef_to_enu(xyz)


def enu_to_ecef(p_E: ArrayLike, origin: GeodeticPoint) -> FloatArray:
    """E (ENU at ``origin``) -> ECEF: ``xyz = R_ECEF_E p_E + p_ECEF_E``.

    Args:
        p_E: ``(3,)`` or ``(N, 3)`` positions in E, m.
        origin: origin of E.

    Returns:
        ECEF positions, same shape as ``p_E``, m.
    """
    return _frame(origin).enu_to_ecef(p_E)


def geodetic_to_enu(
    lat_deg: ArrayLike, lon_deg: ArrayLike, alt_m: ArrayLike, origin: GeodeticPoint
) -> FloatArray:
    """WGS84 geodetic -> E (ENU at ``origin``), through ECEF (exact, no flat-Earth terms).

    Args:
        lat_deg, lon_deg, alt_m: broadcastable scalars or ``(N,)`` arrays (deg, deg, m).
        origin: origin of E.

    Returns:
        ``(3,)`` or ``(N, 3)`` positions in E, m.
    """
    return ecef_to_enu(geodetic_to_ecef(lat_deg, lon_deg, alt_m), origin)


def enu_to_geodetic(
    p_E: ArrayLike, origin: GeodeticPoint
) -> tuple[FloatArray, FloatArray, FloatArray]:
    """E (ENU at ``origin``) -> WGS84 geodetic.

    Args:
        p_E: ``(3,)`` or ``(N, 3)`` positions in E, m.
        origin: origin of E.

    Returns:
        ``(lat_deg, lon_deg, alt_m)``, each 0-d or ``(N,)``.
    """
    return ecef_to_geodetic(enu_to_ecef(p_E, origin))


# --------------------------------------------------------------------------- UTM
def utm_central_meridian_deg(zone: int) -> float:
    """Central meridian of a UTM zone, ``6 zone - 183`` deg (zone 52 -> 129 E)."""
    return 6.0 * _check_zone(zone) - 183.0


def _dlon_rad(lon_deg: ArrayLike, zone: int) -> FloatArray:
    lon = _as_float(lon_deg, "longitude")
    dlon = (lon - utm_central_meridian_deg(zone) + 180.0) % 360.0 - 180.0
    if np.any(np.abs(dlon) > _MAX_TM_DLON_DEG):
        raise GeodesyError(
            f"longitude {lon} is more than {_MAX_TM_DLON_DEG} deg from the central meridian "
            f"of UTM zone {zone}"
        )
    return np.deg2rad(dlon)


def _tm_forward(
    lat_deg: ArrayLike, lon_deg: ArrayLike, zone: int
) -> tuple[FloatArray, FloatArray, FloatArray, FloatArray]:
    """Krüger forward series: ``(x, y, gamma_rad, k)`` with x, y relative to the false origin.

    Karney (2011): tau = tan(lat), sigma = sinh(e atanh(e tau / sqrt(1 + tau^2))),
    tau' = tau sqrt(1 + sigma^2) - sigma sqrt(1 + tau^2) (eq. 7);
    xi' = atan2(tau', cos lam), eta' = asinh(sin lam / sqrt(tau'^2 + cos^2 lam)) (eq. 10);
    xi + i eta = zeta' + sum_j alpha_j sin(2 j zeta') (eq. 11); y = k0 A xi, x = k0 A eta;
    p - i q = d zeta / d zeta', gamma = atan(tau' tan lam / sqrt(1 + tau'^2)) + atan2(q, p),
    k = k0 (A / a) sqrt(p^2 + q^2) sqrt(1 - e^2 sin^2 lat) sqrt(1 + tau^2) /
    sqrt(tau'^2 + cos^2 lam) (eqs. 12-13).
    """
    lat = np.deg2rad(_check_lat(lat_deg))
    lam = _dlon_rad(lon_deg, zone)
    lat, lam = np.broadcast_arrays(lat, lam)
    tau = np.tan(lat)
    stau = np.hypot(1.0, tau)
    sigma = np.sinh(_E * np.arctanh(_E * tau / stau))
    taup = tau * np.hypot(1.0, sigma) - sigma * stau
    cl, sl = np.cos(lam), np.sin(lam)
    xip = np.arctan2(taup, cl)
    etap = np.arcsinh(sl / np.hypot(taup, cl))
    a2x = _J2 * xip[..., None]
    a2e = _J2 * etap[..., None]
    s2x, c2x = np.sin(a2x), np.cos(a2x)
    sh2e, ch2e = np.sinh(a2e), np.cosh(a2e)
    xi = xip + np.sum(_TM_ALPHA * s2x * ch2e, axis=-1)
    eta = etap + np.sum(_TM_ALPHA * c2x * sh2e, axis=-1)
    p = 1.0 + np.sum(_J2 * _TM_ALPHA * c2x * ch2e, axis=-1)
    q = np.sum(_J2 * _TM_ALPHA * s2x * sh2e, axis=-1)
    gamma = np.arctan2(taup * np.tan(lam), np.hypot(1.0, taup)) + np.arctan2(q, p)
    k_sphere = np.sqrt(1.0 - WGS84_E2 * np.sin(lat) ** 2) * stau / np.hypot(taup, cl)
    k = UTM_K0 * (_TM_A / WGS84_A) * np.hypot(p, q) * k_sphere
    return UTM_K0 * _TM_A * eta, UTM_K0 * _TM_A * xi, gamma, k


def geodetic_to_utm(
    lat_deg: ArrayLike, lon_deg: ArrayLike, zone: int = 52, northern: bool = True
) -> tuple[FloatArray, FloatArray]:
    """WGS84 geodetic -> UTM easting/northing in a given zone (Krüger 6th order).

    Args:
        lat_deg, lon_deg: broadcastable scalars or ``(N,)`` arrays, deg.
        zone: UTM zone 1..60 (the point need not lie inside it; up to 30 deg away).
        northern: hemisphere of the grid; False adds the 10 000 km false northing.

    Returns:
        ``(easting_m, northing_m)``, each 0-d or ``(N,)``.

    Raises:
        GeodesyError: zone outside 1..60, latitude out of range, non-finite input, or a
            longitude more than 30 deg from the central meridian.
    """
    x, y, _, _ = _tm_forward(lat_deg, lon_deg, zone)
    return x + UTM_FALSE_EASTING_M, y + (0.0 if northern else UTM_FALSE_NORTHING_SOUTH_M)


def utm_convergence_deg(lat_deg: ArrayLike, lon_deg: ArrayLike, zone: int = 52) -> FloatArray:
    """Meridian convergence ``gamma``: bearing of grid north clockwise from true north, deg.

    Positive east of the central meridian in the northern hemisphere (GeographicLib's
    sign). Near Daejeon in zone 52 it is about -0.97 deg. Grid yaw (counter-clockwise from
    grid east) and true yaw relate as ``yaw_true = yaw_grid - gamma``.

    Args:
        lat_deg, lon_deg: broadcastable scalars or ``(N,)`` arrays, deg.
        zone: UTM zone 1..60.

    Returns:
        ``gamma``, 0-d or ``(N,)``, deg.
    """
    _, _, gamma, _ = _tm_forward(lat_deg, lon_deg, zone)
    return np.rad2deg(gamma)


def utm_scale_factor(lat_deg: ArrayLike, lon_deg: ArrayLike, zone: int = 52) -> FloatArray:
    """Point scale factor ``k`` of the UTM projection (grid distance / ellipsoid distance).

    ``k = 0.9996`` on the central meridian and grows roughly as
    ``k0 (1 + (dlon cos lat)^2 / 2)`` away from it (about 0.99986 at Daejeon). The arguments
    are those of :func:`utm_convergence_deg`; ``k`` is 0-d or ``(N,)``, dimensionless.
    """
    _, _, _, k = _tm_forward(lat_deg, lon_deg, zone)
    return k


def utm_to_geodetic(
    easting_m: ArrayLike, northing_m: ArrayLike, zone: int = 52, northern: bool = True
) -> tuple[FloatArray, FloatArray]:
    """UTM easting/northing -> WGS84 geodetic (Krüger 6th order, Newton for latitude).

    Karney (2011): xi + i eta = (y + i x) / (k0 A);
    zeta' = zeta - sum_j beta_j sin(2 j zeta) (eq. 11 inverted with eq. 36);
    tau' = sin xi' / sqrt(sinh^2 eta' + cos^2 xi'), lam = atan2(sinh eta', cos xi') (eq. 18);
    tau from tau' by Newton's method (eqs. 19-21).

    Args:
        easting_m, northing_m: broadcastable scalars or ``(N,)`` arrays, m.
        zone: UTM zone 1..60.
        northern: hemisphere of the grid.

    Returns:
        ``(lat_deg, lon_deg)``, each 0-d or ``(N,)``; longitude wrapped to [-180, 180).
    """
    z = _check_zone(zone)
    x = _as_float(easting_m, "easting") - UTM_FALSE_EASTING_M
    y = _as_float(northing_m, "northing") - (0.0 if northern else UTM_FALSE_NORTHING_SOUTH_M)
    x, y = np.broadcast_arrays(x, y)
    xi = y / (UTM_K0 * _TM_A)
    eta = x / (UTM_K0 * _TM_A)
    if np.any(np.abs(eta) > np.deg2rad(_MAX_TM_DLON_DEG)):
        raise GeodesyError(
            f"easting {x + UTM_FALSE_EASTING_M} m is more than "
            f"{_MAX_TM_DLON_DEG} deg of arc from the central meridian of UTM zone {z}"
        )
    a2x = _J2 * xi[..., None]
    a2e = _J2 * eta[..., None]
    xip = xi - np.sum(_TM_BETA * np.sin(a2x) * np.cosh(a2e), axis=-1)
    etap = eta - np.sum(_TM_BETA * np.cos(a2x) * np.sinh(a2e), axis=-1)
    sh_etap = np.sinh(etap)
    c_xip = np.cos(xip)
    taup = np.sin(xip) / np.hypot(sh_etap, c_xip)
    lam = np.arctan2(sh_etap, c_xip)
    # Newton: tau'(tau) = tau sqrt(1 + sigma^2) - sigma sqrt(1 + tau^2),
    # d tau' / d tau = (1 - e^2) sqrt(1 + tau'^2) sqrt(1 + tau^2) / (1 + (1 - e^2) tau^2).
    tau = taup / (1.0 - WGS84_E2)
    for _ in range(8):
        stau = np.hypot(1.0, tau)
        sigma = np.sinh(_E * np.arctanh(_E * tau / stau))
        taui = tau * np.hypot(1.0, sigma) - sigma * stau
        dtau = (
            (taup - taui)
            / np.hypot(1.0, taui)
            * (1.0 + (1.0 - WGS84_E2) * tau * tau)
            / ((1.0 - WGS84_E2) * stau)
        )
        tau = tau + dtau
        if np.all(np.abs(dtau) <= 1e-14 * np.maximum(1.0, np.abs(tau))):
            break
    lat = np.rad2deg(np.arctan(tau))
    lon = (np.rad2deg(lam) + utm_central_meridian_deg(z) + 180.0) % 360.0 - 180.0
    return lat, lon


# --------------------------------------------------------------------------- trajectories
def _Rz(angle_rad: FloatArray) -> FloatArray:
    c, s = np.cos(angle_rad), np.sin(angle_rad)
    R = np.zeros(angle_rad.shape + (3, 3))
    R[..., 0, 0] = c
    R[..., 0, 1] = -s
    R[..., 1, 0] = s
    R[..., 1, 1] = c
    R[..., 2, 2] = 1.0
    return R


def utm_trajectory_to_enu(
    traj: Trajectory,
    frame: LocalFrame,
    zone: int = 52,
    northern: bool = True,
    alt_is_ellipsoidal: bool = True,
    geoid_height_m: float = 0.0,
) -> Trajectory:
    """Convert a trajectory ``T_UTM_B`` (e.g. KAIST ``global_pose.csv``) into ``T_E_B``.

    The UTM "frame" at a point has x = grid east, y = grid north, z = local up. Positions go
    point by point through geodetic coordinates: ``(easting, northing) -> (lat, lon)``,
    ``alt = z`` (plus ``geoid_height_m`` when ``alt_is_ellipsoidal`` is False), then
    ``p_E = frame.to_enu(lat, lon, alt)``. Orientations are rotated in two steps::

        R_E_B = R_E_ENU(p) · Rz(-gamma(p)) · R_UTM_B

    * ``Rz(-gamma)`` turns grid axes into the true ENU axes at the point, because
      ``yaw_true = yaw_grid - gamma`` (gamma = :func:`utm_convergence_deg`, grid north's
      bearing from true north). At Daejeon (gamma ~ -0.97 deg) a vehicle heading due grid
      north comes out with yaw 90.97 deg in E, i.e. heading 0.97 deg west of true north.
    * ``R_E_ENU(p) = R_ECEF_E(origin)^T R_ECEF_E(p)`` accounts for the tilt between the
      tangent plane at the point and E's tangent plane at the origin (about 0.16 mrad per
      km of separation).

    The UTM scale factor needs no separate correction: it is absorbed by the conversion of
    the positions through geodetic coordinates, and the projection is conformal, so it does
    not distort orientations.

    Args:
        traj: trajectory with ``p_A_B`` = ``(N, 3)`` (easting, northing, altitude) in the
            given zone and ``q_A_B`` = ``(N, 4)`` Hamilton ``(w, x, y, z)`` quaternions
            rotating B into the UTM axes.
        frame: the E frame.
        zone: UTM zone 1..60 (52 for KAIST).
        northern: hemisphere of the grid.
        alt_is_ellipsoidal: True when z is an ellipsoidal height. False when it is an
            orthometric height; ``geoid_height_m`` (the geoid undulation N, assumed constant
            over the trajectory) is then added to get the ellipsoidal height.
        geoid_height_m: geoid undulation, m; used only when ``alt_is_ellipsoidal`` is False.

    Returns:
        trajectory with ``parent="E"``, same stamps and child.
    """
    if not math.isfinite(geoid_height_m):
        raise GeodesyError(f"geoid_height_m must be finite, got {geoid_height_m}")
    p_U = np.asarray(traj.p_A_B, dtype=np.float64)
    n = p_U.shape[0]
    if n == 0:
        return Trajectory(traj.stamps_ns, np.zeros((0, 3)), np.zeros((0, 4)), "E", traj.child)
    lat, lon = utm_to_geodetic(p_U[:, 0], p_U[:, 1], zone=zone, northern=northern)
    alt = p_U[:, 2] + (0.0 if alt_is_ellipsoidal else geoid_height_m)
    p_E = frame.to_enu(lat, lon, alt)
    gamma = np.deg2rad(utm_convergence_deg(lat, lon, zone))
    R_E_L = frame.R_E_ENU(lat, lon)
    q = _as_float(traj.q_A_B, "q_A_B")
    norms = np.linalg.norm(q, axis=1)
    if np.any(norms < 1e-9):
        raise GeodesyError("trajectory holds a zero-norm quaternion")
    R_U_B = Rotation.from_quat(q[:, [1, 2, 3, 0]] / norms[:, None]).as_matrix()
    R_E_B = R_E_L @ _Rz(-gamma) @ R_U_B
    q_xyzw = Rotation.from_matrix(R_E_B).as_quat()
    q_wxyz = q_xyzw[:, [3, 0, 1, 2]]
    q_wxyz *= np.where(q_wxyz[:, :1] < 0.0, -1.0, 1.0)  # canonical: w >= 0
    return Trajectory(traj.stamps_ns, p_E, q_wxyz, parent="E", child=traj.child)


def enu_trajectory_to_utm(traj: Trajectory, frame: LocalFrame, zone: int = 52,
                          northern: bool = True) -> Trajectory:
    """Convert a trajectory ``T_E_B`` into ``T_UTM_B``: the exact inverse of
    :func:`utm_trajectory_to_enu` (with ellipsoidal heights).

    Positions go through geodetic coordinates, ``p_E -> (lat, lon, alt) -> (easting,
    northing), z = alt``; orientations are rotated by ``R_UTM_B = Rz(gamma) · R_E_ENU(p)^T ·
    R_E_B``. Used by the simulator and the converters of real data to write KAIST's
    ``global_pose.csv``.

    Args:
        traj: trajectory with ``parent="E"``: ``p_A_B`` (N, 3) in E, ``q_A_B`` (N, 4) wxyz.
        frame: the E frame.
        zone: UTM zone 1..60.
        northern: hemisphere of the grid.

    Returns:
        trajectory with ``parent="UTM"``, same stamps and child.
    """
    p_E = np.asarray(traj.p_A_B, dtype=np.float64)
    n = p_E.shape[0]
    if n == 0:
        return Trajectory(traj.stamps_ns, np.zeros((0, 3)), np.zeros((0, 4)), "UTM", traj.child)
    q = _as_float(traj.q_A_B, "q_A_B")
    norms = np.linalg.norm(q, axis=1)
    if np.any(norms < 1e-9):
        raise GeodesyError("trajectory holds a zero-norm quaternion")
    R_E_B = Rotation.from_quat(q[:, [1, 2, 3, 0]] / norms[:, None]).as_matrix()
    R_U_B, p_U = enu_poses_to_utm(R_E_B, p_E, frame, zone, northern)
    q_wxyz = Rotation.from_matrix(R_U_B).as_quat()[:, [3, 0, 1, 2]]
    q_wxyz *= np.where(q_wxyz[:, :1] < 0.0, -1.0, 1.0)
    return Trajectory(traj.stamps_ns, p_U, q_wxyz, parent="UTM", child=traj.child)


def enu_poses_to_utm(R_E_B: FloatArray, p_E: FloatArray, frame: LocalFrame, zone: int = 52,
                     northern: bool = True) -> tuple[FloatArray, FloatArray]:
    """Poses ``T_E_B`` as ``(R_UTM_B (N, 3, 3), p_UTM_B (N, 3))``: the rotation and the
    (easting, northing, ellipsoidal height) of :func:`enu_trajectory_to_utm`, without the
    conversion to quaternions (the simulator writes the matrices to ``global_pose.csv``)."""
    lat, lon, alt = frame.to_geodetic(p_E)
    east, north = geodetic_to_utm(lat, lon, zone=zone, northern=northern)
    gamma = np.deg2rad(utm_convergence_deg(lat, lon, zone))
    R_E_L = frame.R_E_ENU(lat, lon)
    R_U_B = _Rz(gamma) @ np.swapaxes(R_E_L, -1, -2) @ R_E_B
    p_U = np.stack([np.asarray(east), np.asarray(north), np.asarray(alt)], axis=1)
    return R_U_B, p_U
