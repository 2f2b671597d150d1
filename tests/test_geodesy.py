"""Tests for gpsvwo.geodesy: published reference values plus round-trip and derivative checks."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.integrate import quad
from scipy.spatial.transform import Rotation

from gpsvwo.errors import GeodesyError
from gpsvwo.geodesy import (
    R_ECEF_E,
    UTM_K0,
    WGS84_A,
    WGS84_B,
    WGS84_E2,
    GeodeticPoint,
    LocalFrame,
    ecef_to_enu,
    ecef_to_geodetic,
    enu_to_ecef,
    enu_to_geodetic,
    geodetic_to_ecef,
    geodetic_to_enu,
    geodetic_to_utm,
    utm_central_meridian_deg,
    utm_convergence_deg,
    utm_scale_factor,
    utm_to_geodetic,
    utm_trajectory_to_enu,
)
from gpsvwo.testing import assert_close_ulps, ulp_tolerance
from gpsvwo.types import Trajectory

DAEJEON = GeodeticPoint(36.3721, 127.3604, 70.0)


@pytest.fixture
def rng() -> np.random.Generator:
    return np.random.default_rng(20240517)


def meridian_radius(lat_rad: float) -> float:
    """M = a (1 - e^2) / (1 - e^2 sin^2 lat)^(3/2), m."""
    return WGS84_A * (1 - WGS84_E2) / (1 - WGS84_E2 * math.sin(lat_rad) ** 2) ** 1.5


def prime_vertical_radius(lat_rad: float) -> float:
    """N = a / sqrt(1 - e^2 sin^2 lat), m."""
    return WGS84_A / math.sqrt(1 - WGS84_E2 * math.sin(lat_rad) ** 2)


def meridian_arc(lat_deg: float) -> float:
    """Meridian arc length from the equator, by numerical quadrature (independent of series)."""
    val, _ = quad(meridian_radius, 0.0, math.radians(lat_deg), epsabs=1e-9, epsrel=1e-13)
    return float(val)


def wrap180(d: np.ndarray) -> np.ndarray:
    return (np.asarray(d) + 180.0) % 360.0 - 180.0


# --------------------------------------------------------------------------- ECEF
def test_wgs84_constants() -> None:
    assert WGS84_B == pytest.approx(6356752.314245, abs=1e-6)  # NIMA TR8350.2 table 3.1
    assert WGS84_E2 == pytest.approx(6.69437999014e-3, rel=1e-11)


def test_ecef_everest_geographiclib_reference() -> None:
    # GeographicLib Geocentric class documentation example (Mt Everest):
    # 27.99 N 86.93 E 8820 m -> 302271.4 5635928.4 2979666.1 (printed to 0.1 m)
    xyz = geodetic_to_ecef(27.99, 86.93, 8820.0)
    assert xyz.shape == (3,)
    np.testing.assert_allclose(xyz, [302271.4, 5635928.4, 2979666.1], atol=0.05)
    lat, lon, h = ecef_to_geodetic(xyz)
    assert float(lat) == pytest.approx(27.99, abs=1e-12)
    assert float(lon) == pytest.approx(86.93, abs=1e-12)
    assert float(h) == pytest.approx(8820.0, abs=1e-8)


def test_ecef_axis_points_exact() -> None:
    np.testing.assert_allclose(geodetic_to_ecef(0.0, 0.0, 0.0), [WGS84_A, 0, 0], atol=1e-9)
    np.testing.assert_allclose(geodetic_to_ecef(0.0, 90.0, 10.0), [0, WGS84_A + 10, 0], atol=1e-9)
    np.testing.assert_allclose(geodetic_to_ecef(90.0, 0.0, 0.0), [0, 0, WGS84_B], atol=1e-9)
    np.testing.assert_allclose(geodetic_to_ecef(-90.0, 45.0, 5.0), [0, 0, -WGS84_B - 5], atol=1e-9)
    lat, lon, h = ecef_to_geodetic(
        np.array([[0, 0, WGS84_B + 3], [0, 0, -WGS84_B], [-WGS84_A, 0, 0]])
    )
    np.testing.assert_allclose(lat, [90, -90, 0], atol=1e-12)
    np.testing.assert_allclose(h, [3, 0, 0], atol=1e-8)
    assert abs(wrap180(lon[2] - 180.0)) < 1e-12


def test_ecef_roundtrip_grid_including_poles() -> None:
    lat, lon, alt = np.meshgrid(
        np.linspace(-90, 90, 73),
        np.linspace(-180, 180, 25),
        np.array([-400.0, 0.0, 8848.0, 4e5, 3.6e7]),
        indexing="ij",
    )
    lat, lon, alt = lat.ravel(), lon.ravel(), alt.ravel()
    xyz = geodetic_to_ecef(lat, lon, alt)
    assert xyz.shape == (lat.size, 3)
    lat2, lon2, alt2 = ecef_to_geodetic(xyz)
    assert lat2.shape == lat.shape
    np.testing.assert_allclose(lat2, lat, atol=1e-9)
    np.testing.assert_allclose(alt2, alt, atol=1e-6)
    off_pole = np.abs(lat) < 90
    assert np.max(np.abs(wrap180(lon2 - lon)[off_pole])) < 1e-9
    # the tighter test: ECEF -> geodetic -> ECEF reproduces the point to a micrometre
    np.testing.assert_allclose(geodetic_to_ecef(lat2, lon2, alt2), xyz, atol=1e-6, rtol=0)


def test_ecef_to_geodetic_random_near_surface(rng: np.random.Generator) -> None:
    n = 2000
    lat = np.rad2deg(np.arcsin(rng.uniform(-1, 1, n)))
    lon = rng.uniform(-180, 180, n)
    alt = rng.uniform(-1e4, 1e5, n)
    lat2, lon2, alt2 = ecef_to_geodetic(geodetic_to_ecef(lat, lon, alt))
    assert np.max(np.abs(lat2 - lat)) < 1e-11
    assert np.max(np.abs(wrap180(lon2 - lon))) < 1e-11
    assert np.max(np.abs(alt2 - alt)) < 1e-7


@pytest.mark.parametrize(
    "xyz",
    [
        [np.nan, 0.0, 0.0],
        [1.0, 2.0, 3.0],  # near the Earth's centre
        [[1.0, 2.0]],
    ],
)
def test_ecef_to_geodetic_rejects_bad_input(xyz: list[float]) -> None:
    with pytest.raises(GeodesyError):
        ecef_to_geodetic(np.asarray(xyz))


def test_geodetic_to_ecef_rejects_bad_latitude() -> None:
    with pytest.raises(GeodesyError):
        geodetic_to_ecef(90.5, 0.0, 0.0)
    with pytest.raises(GeodesyError):
        geodetic_to_ecef(np.array([10.0, np.inf]), 0.0, 0.0)


# --------------------------------------------------------------------------- ENU
def test_R_ECEF_E_is_rotation_and_up_is_ellipsoid_normal() -> None:
    lat = np.array([-90.0, -33.0, 0.0, 36.37, 90.0])
    lon = np.array([0.0, 151.2, -75.0, 127.36, 10.0])
    R = R_ECEF_E(lat, lon)
    assert R.shape == (5, 3, 3)
    np.testing.assert_allclose(
        np.einsum("nji,njk->nik", R, R), np.broadcast_to(np.eye(3), R.shape),
        atol=ulp_tolerance(1.0),
    )
    assert_close_ulps(np.linalg.det(R), np.ones(5), ulps=128)
    assert R_ECEF_E(36.37, 127.36).shape == (3, 3)
    # up = d xyz / d h; north and east along increasing latitude / longitude
    for la, lo, Ri in zip(lat[1:4], lon[1:4], R[1:4], strict=True):
        up = geodetic_to_ecef(la, lo, 1.0) - geodetic_to_ecef(la, lo, 0.0)
        north = geodetic_to_ecef(la + 1e-6, lo, 0.0) - geodetic_to_ecef(la - 1e-6, lo, 0.0)
        east = geodetic_to_ecef(la, lo + 1e-6, 0.0) - geodetic_to_ecef(la, lo - 1e-6, 0.0)
        np.testing.assert_allclose(up, Ri[:, 2], atol=1e-9)
        np.testing.assert_allclose(north / np.linalg.norm(north), Ri[:, 1], atol=1e-9)
        np.testing.assert_allclose(east / np.linalg.norm(east), Ri[:, 0], atol=1e-9)


def test_enu_of_point_one_km_north_has_curvature_drop() -> None:
    o = DAEJEON
    M = meridian_radius(math.radians(o.lat_deg)) + o.alt_m
    dlat = math.degrees(1000.0 / M)  # 1 km of meridian arc (at the origin's height)
    p = geodetic_to_enu(o.lat_deg + dlat, o.lon_deg, o.alt_m, o)
    assert p.shape == (3,)
    assert abs(p[0]) < 1e-9
    assert p[1] == pytest.approx(1000.0, abs=2e-3)
    # the ground drops below the tangent plane by s^2 / (2 M) = 0.0786 m
    assert p[2] == pytest.approx(-(1000.0**2) / (2 * M), abs=1e-4)
    assert p[2] == pytest.approx(-0.0786, abs=5e-4)


def test_enu_of_point_one_km_east_along_parallel() -> None:
    o = DAEJEON
    lat = math.radians(o.lat_deg)
    Nh = prime_vertical_radius(lat) + o.alt_m
    s = 1000.0
    dlon = math.degrees(s / (Nh * math.cos(lat)))
    p = geodetic_to_enu(o.lat_deg, o.lon_deg + dlon, o.alt_m, o)
    assert p[0] == pytest.approx(s, abs=1e-3)
    # the parallel bends towards the pole and below the tangent plane
    assert p[1] == pytest.approx(s**2 * math.tan(lat) / (2 * Nh), abs=1e-4)
    assert p[2] == pytest.approx(-(s**2) / (2 * Nh), abs=1e-4)


def test_enu_roundtrip_and_local_frame(rng: np.random.Generator) -> None:
    frame = LocalFrame(DAEJEON)
    p_E = rng.uniform(-2e4, 2e4, (500, 3))
    lat, lon, alt = frame.to_geodetic(p_E)
    assert lat.shape == (500,)
    np.testing.assert_allclose(frame.to_enu(lat, lon, alt), p_E, atol=1e-7)
    np.testing.assert_allclose(geodetic_to_enu(lat, lon, alt, DAEJEON), p_E, atol=1e-7)
    lat2, lon2, alt2 = enu_to_geodetic(p_E, DAEJEON)
    np.testing.assert_allclose(lat2, lat, atol=1e-12)
    xyz = enu_to_ecef(p_E, DAEJEON)
    np.testing.assert_allclose(ecef_to_enu(xyz, DAEJEON), p_E, atol=1e-8)
    # the origin maps to zero; straight up maps to (0, 0, h)
    np.testing.assert_allclose(
        frame.to_enu(DAEJEON.lat_deg, DAEJEON.lon_deg, DAEJEON.alt_m), 0, atol=1e-8
    )
    np.testing.assert_allclose(
        frame.to_enu(DAEJEON.lat_deg, DAEJEON.lon_deg, DAEJEON.alt_m + 12.5),
        [0, 0, 12.5],
        atol=1e-8,
    )
    # distances are preserved exactly (E is a rigid frame)
    d_ecef = np.linalg.norm(xyz[1:] - xyz[:-1], axis=1)
    np.testing.assert_allclose(np.linalg.norm(np.diff(p_E, axis=0), axis=1), d_ecef, rtol=1e-12)


def test_geodetic_point_validation() -> None:
    p = GeodeticPoint(36, 127, 5)
    assert isinstance(p.lat_deg, float)
    with pytest.raises(GeodesyError):
        GeodeticPoint(91.0, 0.0, 0.0)
    with pytest.raises(GeodesyError):
        GeodeticPoint(0.0, 180.5, 0.0)
    with pytest.raises(GeodesyError):
        GeodeticPoint(0.0, 0.0, float("nan"))
    with pytest.raises(GeodesyError):
        GeodeticPoint(0.0, float("inf"), 0.0)
    with pytest.raises(AttributeError):
        p.lat_deg = 1.0  # type: ignore[misc]
    with pytest.raises(GeodesyError):
        LocalFrame((36.0, 127.0, 0.0))  # type: ignore[arg-type]


# --------------------------------------------------------------------------- UTM references
def test_meridian_arc_reference_and_quadrature() -> None:
    # Published WGS84 meridian arc from the equator to 45 deg: 4 984 944.378 m
    # (e.g. Wikipedia "Meridian arc", WGS84 quarter-meridian tables); checked independently
    # by integrating the meridian radius of curvature.
    assert meridian_arc(45.0) == pytest.approx(4984944.378, abs=1e-3)
    for lat in (1.0, 20.0, 36.37, 45.0, 60.0, 84.0):
        e, n = geodetic_to_utm(lat, 129.0, zone=52)
        assert float(e) == pytest.approx(500000.0, abs=1e-9)
        assert float(n) == pytest.approx(UTM_K0 * meridian_arc(lat), abs=1e-6)
    # quarter meridian 10 001 965.729 m (Wikipedia "Meridian arc")
    assert float(geodetic_to_utm(90.0, 3.0, zone=31)[1]) == pytest.approx(
        UTM_K0 * 10001965.729, abs=1e-3
    )


def test_utm_origin_of_zone_31() -> None:
    e, n = geodetic_to_utm(0.0, 3.0, zone=31)
    assert float(e) == 500000.0
    assert float(n) == 0.0
    e, n = geodetic_to_utm(0.0, 3.0, zone=31, northern=False)
    assert float(n) == 10_000_000.0
    assert utm_central_meridian_deg(52) == 129.0
    assert utm_central_meridian_deg(1) == -177.0


def test_utm_geoconvert_documentation_point() -> None:
    # GeographicLib GeoConvert man page: 33.3 44.4 <-> "38n 444140.54 3684706.36"
    e, n = geodetic_to_utm(33.3, 44.4, zone=38)
    assert float(e) == pytest.approx(444140.54, abs=0.005)
    assert float(n) == pytest.approx(3684706.36, abs=0.005)


@pytest.mark.parametrize(
    ("lat", "lon", "zone", "northern", "east", "north", "gamma", "k"),
    [
        # GeographicLib `echo LAT LON | GeoConvert -u -s -p 9 [-c]` (Krüger, 6th order)
        # Perth airport (YPPH): 50s 402314.322464520 6465770.872261507; -c 0.5467937033262
        # 0.999717683177112
        (-31.93980, 115.96650, 50, False, 402314.322464520, 6465770.872261507,
         0.5467937033262, 0.999717683177112),
        # Ulaanbaatar (ZMCK): 48n 636793.955125689 5279163.338930206; -c 1.3464793685012
        # 0.999829953765984
        (47.6514, 106.8216, 48, True, 636793.955125689, 5279163.338930206,
         1.3464793685012, 0.999829953765984),
    ],
)  # fmt: skip
def test_utm_forward_geoconvert_reference(
    lat: float, lon: float, zone: int, northern: bool, east: float, north: float,
    gamma: float, k: float,
) -> None:  # fmt: skip
    e, n = geodetic_to_utm(lat, lon, zone=zone, northern=northern)
    assert float(e) == pytest.approx(east, abs=1e-6)
    assert float(n) == pytest.approx(north, abs=1e-6)
    assert float(utm_convergence_deg(lat, lon, zone)) == pytest.approx(gamma, abs=1e-11)
    assert float(utm_scale_factor(lat, lon, zone)) == pytest.approx(k, abs=1e-13)
    la, lo = utm_to_geodetic(east, north, zone=zone, northern=northern)
    assert float(la) == pytest.approx(lat, abs=1e-12)
    assert float(lo) == pytest.approx(lon, abs=1e-12)


def test_utm_inverse_geoconvert_reference() -> None:
    # `echo 38n 444140.54 3684706.36 | GeoConvert -p 9` -> 33.30000003988349 44.39999994689769
    # with convergence -0.3294222515151 and scale 0.999638469353107 (-c)
    lat, lon = utm_to_geodetic(444140.54, 3684706.36, zone=38)
    assert float(lat) == pytest.approx(33.30000003988349, abs=1e-12)
    assert float(lon) == pytest.approx(44.39999994689769, abs=1e-12)
    assert float(utm_convergence_deg(lat, lon, 38)) == pytest.approx(-0.3294222515151, abs=1e-11)
    assert float(utm_scale_factor(lat, lon, 38)) == pytest.approx(0.999638469353107, abs=1e-13)
    # `echo 50s 402357 6465717 | GeoConvert -p 9` -> -31.94028962404897 115.96694602276638
    lat, lon = utm_to_geodetic(402357.0, 6465717.0, zone=50, northern=False)
    assert float(lat) == pytest.approx(-31.94028962404897, abs=1e-12)
    assert float(lon) == pytest.approx(115.96694602276638, abs=1e-12)


# --------------------------------------------------------------------------- UTM properties
def test_utm_roundtrip_over_zone(rng: np.random.Generator) -> None:
    n = 3000
    lat = rng.uniform(-80.0, 84.0, n)
    lon = 129.0 + rng.uniform(-4.0, 4.0, n)  # the zone plus a generous overlap
    for northern in (True, False):
        e, nn = geodetic_to_utm(lat, lon, zone=52, northern=northern)
        assert e.shape == (n,)
        lat2, lon2 = utm_to_geodetic(e, nn, zone=52, northern=northern)
        assert np.max(np.abs(lat2 - lat)) < 1e-11
        assert np.max(np.abs(lon2 - lon)) < 1e-11
    # near the pole and on the equator
    lat = np.array([-89.999, 0.0, 0.0, 89.999, 89.9999999])
    lon = np.array([131.0, 126.0, 129.0, 127.0, 132.0])
    e, nn = geodetic_to_utm(lat, lon, zone=52)
    lat2, lon2 = utm_to_geodetic(e, nn, zone=52)
    np.testing.assert_allclose(lat2, lat, atol=1e-10)
    np.testing.assert_allclose(lon2[:4], lon[:4], atol=1e-7)


def test_utm_equator_symmetry() -> None:
    e1, n1 = geodetic_to_utm(10.0, 130.5, zone=52)
    e2, n2 = geodetic_to_utm(-10.0, 130.5, zone=52)
    e3, _ = geodetic_to_utm(10.0, 127.5, zone=52)
    assert float(e1) == pytest.approx(float(e2), abs=1e-9)
    assert float(n1) == pytest.approx(-float(n2), abs=1e-9)
    assert float(e1) - 500000.0 == pytest.approx(500000.0 - float(e3), abs=1e-9)
    assert float(utm_convergence_deg(-10.0, 130.5, 52)) == pytest.approx(
        -float(utm_convergence_deg(10.0, 130.5, 52)),
        abs=ulp_tolerance(utm_convergence_deg(10.0, 130.5, 52), ulps=256),
    )


@pytest.mark.parametrize(
    ("lat", "lon"), [(36.3721, 127.3604), (-33.9, 131.7), (70.0, 126.2), (5.0, 129.0)]
)
def test_utm_convergence_and_scale_match_numeric_derivatives(lat: float, lon: float) -> None:
    """gamma and k are the angle and length of the projection's Jacobian (conformal map)."""
    phi = math.radians(lat)
    M = meridian_radius(phi)
    Nc = prime_vertical_radius(phi) * math.cos(phi)

    def derivative(dlat: float, dlon: float) -> np.ndarray:
        """d(E, N)/d(step) by Richardson-extrapolated central differences (error O(h^4))."""

        def central(h: float) -> np.ndarray:
            hi = np.array(geodetic_to_utm(lat + h * dlat, lon + h * dlon, zone=52))
            lo = np.array(geodetic_to_utm(lat - h * dlat, lon - h * dlon, zone=52))
            return (hi - lo) / math.radians(2 * h)

        h = 2e-4  # deg
        return (4 * central(h / 2) - central(h)) / 3

    en_n = derivative(1.0, 0.0) / M  # per metre moved north on the ellipsoid
    en_e = derivative(0.0, 1.0) / Nc  # per metre moved east
    # true north's grid bearing is -gamma; true east's grid bearing is 90 - gamma
    gamma_n = -math.degrees(math.atan2(en_n[0], en_n[1]))
    gamma_e = 90.0 - math.degrees(math.atan2(en_e[0], en_e[1]))
    gamma = float(utm_convergence_deg(lat, lon, 52))
    assert gamma == pytest.approx(gamma_n, abs=1e-8)
    assert gamma == pytest.approx(gamma_e, abs=1e-8)
    k = float(utm_scale_factor(lat, lon, 52))
    assert k == pytest.approx(float(np.linalg.norm(en_n)), abs=1e-10)
    assert k == pytest.approx(float(np.linalg.norm(en_e)), abs=1e-10)


def test_utm_daejeon_convergence_sign_and_scale() -> None:
    # kaist_format.md: meridian convergence about -0.95 deg at Daejeon in zone 52
    gamma = float(utm_convergence_deg(36.3721, 127.3604, 52))
    assert -1.0 < gamma < -0.9
    # spherical approximation gamma ~ atan(tan(dlon) sin(lat))
    approx = math.degrees(
        math.atan(math.tan(math.radians(127.3604 - 129.0)) * math.sin(math.radians(36.3721)))
    )
    assert gamma == pytest.approx(approx, abs=0.01)
    k = float(utm_scale_factor(36.3721, 127.3604, 52))
    assert 0.9996 < k < 1.0
    assert abs(1.0 - k) < 4e-4
    assert k == pytest.approx(
        UTM_K0 * (1 + (math.radians(1.6396) * math.cos(math.radians(36.3721))) ** 2 / 2), abs=3e-6
    )


def test_utm_rejects_bad_zone_and_far_points() -> None:
    for zone in (0, 61, -3):
        with pytest.raises(GeodesyError):
            geodetic_to_utm(36.0, 127.0, zone=zone)
        with pytest.raises(GeodesyError):
            utm_to_geodetic(500000.0, 4e6, zone=zone)
    with pytest.raises(GeodesyError):
        geodetic_to_utm(36.0, 127.0, zone=52.0)  # type: ignore[arg-type]
    with pytest.raises(GeodesyError):
        geodetic_to_utm(36.0, 30.0, zone=52)
    with pytest.raises(GeodesyError):
        geodetic_to_utm(95.0, 127.0, zone=52)
    with pytest.raises(GeodesyError):
        utm_to_geodetic(np.nan, 4e6, zone=52)


def test_utm_longitude_wraps_across_antimeridian() -> None:
    e1, n1 = geodetic_to_utm(-41.28646, 174.77624, zone=60)  # Wellington
    e2, n2 = geodetic_to_utm(-41.28646, 174.77624 - 360.0, zone=60)
    assert float(e1) == pytest.approx(313784.3, abs=0.5)  # Turbo87/utm test value 313784
    assert float(e1) == pytest.approx(float(e2), abs=1e-6)
    assert float(n1) == pytest.approx(float(n2), abs=1e-6)
    e3, n3 = geodetic_to_utm(-41.28646, 174.77624, zone=1, northern=False)  # 8.2 deg west of CM
    assert float(e3) < 500000.0 - 6e5
    lat, lon = utm_to_geodetic(e3, n3, zone=1, northern=False)
    assert float(lat) == pytest.approx(-41.28646, abs=1e-9)
    assert float(lon) == pytest.approx(174.77624, abs=1e-9)


# --------------------------------------------------------------------------- trajectories
def _rz(a: float) -> np.ndarray:
    return Rotation.from_euler("z", a).as_matrix()


def _quat_wxyz(R: np.ndarray) -> np.ndarray:
    return Rotation.from_matrix(R).as_quat()[..., [3, 0, 1, 2]]


def _R_from_wxyz(q: np.ndarray) -> np.ndarray:
    return Rotation.from_quat(q[..., [1, 2, 3, 0]]).as_matrix()


def test_utm_trajectory_to_enu_positions_and_grid_north_heading() -> None:
    frame = LocalFrame(DAEJEON)
    # points near the origin and up to ~30 km away, all heading due grid north, level
    lat = np.array([DAEJEON.lat_deg, 36.40, 36.20, 36.55])
    lon = np.array([DAEJEON.lon_deg, 127.40, 127.10, 127.60])
    alt = np.array([70.0, 85.0, 40.0, 120.0])
    e, n = geodetic_to_utm(lat, lon, zone=52)
    p_U = np.stack([e, n, alt], axis=1)
    q_U = np.tile(_quat_wxyz(_rz(math.pi / 2)), (4, 1))  # x forward = grid north
    traj = Trajectory(np.arange(4, dtype=np.int64) * 10**8, p_U, q_U, parent="UTM", child="O")
    out = utm_trajectory_to_enu(traj, frame, zone=52)
    assert out.parent == "E" and out.child == "O"
    np.testing.assert_array_equal(out.stamps_ns, traj.stamps_ns)
    np.testing.assert_allclose(out.p_A_B, frame.to_enu(lat, lon, alt), atol=1e-6)
    R_E_O = _R_from_wxyz(out.q_A_B)
    for i in range(4):
        # independent check: the forward axis is the E direction of a small step due grid
        # north at constant height; the up axis is the E direction of a step straight up
        lat1, lon1 = utm_to_geodetic(e[i], n[i] + 0.05, zone=52)
        step = frame.to_enu(lat1, lon1, alt[i]) - frame.to_enu(lat[i], lon[i], alt[i])
        np.testing.assert_allclose(R_E_O[i][:, 0], step / np.linalg.norm(step), atol=1e-6)
        up = frame.to_enu(lat[i], lon[i], alt[i] + 1.0) - out.p_A_B[i]
        np.testing.assert_allclose(R_E_O[i][:, 2], up, atol=1e-7)
    # at the origin a vehicle heading due grid north heads 0.97 deg west of true north
    yaw0 = math.degrees(math.atan2(R_E_O[0][1, 0], R_E_O[0][0, 0]))
    gamma0 = float(utm_convergence_deg(DAEJEON.lat_deg, DAEJEON.lon_deg, 52))
    assert yaw0 == pytest.approx(90.0 - gamma0, abs=1e-9)
    assert yaw0 > 90.9


def test_utm_trajectory_to_enu_general_orientations(rng: np.random.Generator) -> None:
    frame = LocalFrame(DAEJEON)
    m = 50
    lat = DAEJEON.lat_deg + rng.uniform(-0.2, 0.2, m)
    lon = DAEJEON.lon_deg + rng.uniform(-0.2, 0.2, m)
    alt = rng.uniform(0, 200, m)
    e, n = geodetic_to_utm(lat, lon, zone=52)
    R_L_O = Rotation.random(m, random_state=rng).as_matrix()  # in each point's own ENU
    gamma = np.deg2rad(utm_convergence_deg(lat, lon, 52))
    R_U_O = np.stack([_rz(g) @ R for g, R in zip(gamma, R_L_O, strict=True)])
    traj = Trajectory(np.arange(m, dtype=np.int64), np.stack([e, n, alt], 1), _quat_wxyz(R_U_O))
    out = utm_trajectory_to_enu(traj, frame, zone=52)
    R_E_L = R_ECEF_E(DAEJEON.lat_deg, DAEJEON.lon_deg).T @ R_ECEF_E(lat, lon)
    np.testing.assert_allclose(_R_from_wxyz(out.q_A_B), R_E_L @ R_L_O, atol=1e-12)
    assert np.all(out.q_A_B[:, 0] >= 0)
    # orthometric heights: a constant geoid undulation shifts heights only
    out2 = utm_trajectory_to_enu(traj, frame, alt_is_ellipsoidal=False, geoid_height_m=25.0)
    np.testing.assert_allclose(out2.p_A_B, frame.to_enu(lat, lon, alt + 25.0), atol=1e-6)


def test_utm_trajectory_to_enu_empty() -> None:
    traj = Trajectory(np.zeros(0, dtype=np.int64), np.zeros((0, 3)), np.zeros((0, 4)), "UTM")
    out = utm_trajectory_to_enu(traj, LocalFrame(DAEJEON))
    assert len(out) == 0 and out.parent == "E"


def test_enu_to_utm_trajectory_is_exact_inverse():
    from scipy.spatial.transform import Rotation

    from gpsvwo.geodesy import GeodeticPoint, LocalFrame, enu_trajectory_to_utm
    from gpsvwo.geodesy import utm_trajectory_to_enu as to_enu
    from gpsvwo.types import Trajectory

    rng = np.random.default_rng(7)
    frame = LocalFrame(GeodeticPoint(36.3721, 127.3604, 60.0))
    n = 50
    p = rng.uniform(-8000, 8000, size=(n, 3)) * np.array([1, 1, 0.01])
    q = Rotation.random(n, random_state=3).as_quat()[:, [3, 0, 1, 2]]
    q *= np.where(q[:, :1] < 0, -1, 1)
    traj = Trajectory(np.arange(n, dtype=np.int64) * 10**8, p, q, parent="E")
    utm = enu_trajectory_to_utm(traj, frame, zone=52)
    assert utm.parent == "UTM"
    # a point east of the origin has a larger easting, one north a larger northing
    assert np.corrcoef(utm.p_A_B[:, 0], p[:, 0])[0, 1] > 0.999
    back = to_enu(utm, frame, zone=52)
    np.testing.assert_allclose(back.p_A_B, p, atol=1e-6, rtol=0)
    dots = np.abs(np.sum(back.q_A_B * q, axis=1))
    np.testing.assert_allclose(dots, 1.0, atol=1e-12, rtol=0)
