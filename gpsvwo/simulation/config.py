"""Frozen, validated configuration of the KAIST-format simulator (one dataclass per component).

Every value is checked in ``__post_init__`` and a bad one raises
:class:`gpsvwo.errors.ConfigError` naming its key (``gps.bias_tau_s`` ...). The classes load
from plain data with :func:`gpsvwo.config.from_dict`, so a YAML file of overrides works the
same as for the estimator's configuration. Units are SI unless a name says otherwise.
"""

from __future__ import annotations

import enum
import math
from dataclasses import dataclass, field

from gpsvwo.errors import ConfigError

__all__ = [
    "GpsModel",
    "TrajectoryConfig",
    "WorldConfig",
    "WheelConfig",
    "GpsConfig",
    "VrsConfig",
    "CameraSimConfig",
    "SimulationConfig",
    "DEFAULT_ORIGIN_LAT_LON_ALT",
    "DEFAULT_START_TIME_NS",
    "OUTAGE_SPACING_S",
]

#: Default origin of the world frame E: near KAIST, Daejeon (deg, deg, m ellipsoidal).
DEFAULT_ORIGIN_LAT_LON_ALT: tuple[float, float, float] = (36.3721, 127.3604, 60.0)
#: Default first stamp: 2018-04-17 21:20:00 UTC in Unix ns (KAIST recorded in 2017-2018).
DEFAULT_START_TIME_NS: int = 1_524_000_000_000_000_000
#: Least time between two GPS outages placed at random, s.
OUTAGE_SPACING_S: float = 10.0


def _check(cond: bool, key: str, msg: str) -> None:
    if not cond:
        raise ConfigError(f"{key}: {msg}")


def _finite(v: float) -> bool:
    return isinstance(v, int | float) and math.isfinite(v)


def _positive(key: str, v: float) -> None:
    _check(_finite(v) and v > 0, key, f"must be finite and > 0, got {v!r}")


def _non_negative(key: str, v: float) -> None:
    _check(_finite(v) and v >= 0, key, f"must be finite and >= 0, got {v!r}")


def _within(key: str, v: float, lo: float, hi: float, unit: str = "") -> None:
    _check(_finite(v) and lo <= v <= hi, key,
           f"must be in [{lo:g}, {hi:g}]{' ' + unit if unit else ''}, got {v!r}")


def _range(key: str, pair: tuple[float, float], lo: float = 0.0) -> None:
    a, b = pair
    _check(_finite(a) and _finite(b) and lo <= a <= b, key,
           f"must be [min, max] with {lo} <= min <= max, got {list(pair)}")


class GpsModel(enum.Enum):
    """Noise model of the consumer GPS (``gps.csv``)."""

    WHITE = "white"
    """White Gaussian noise N(0, diag(1, 1, 4)) m² (paper Sec. V-A, eq. 33); honest covariance."""
    KAIST = "kaist"
    """Consumer receiver: Gauss-Markov bias, white noise, multipath jumps, optimistic covariance."""


@dataclass(frozen=True)
class TrajectoryConfig:
    """The drive: a random route on a street grid, its speed profile, slopes and bumps.

    Attributes:
        length_km: route length, km (0.5-12 typical); ignored when ``duration_s`` is set.
        duration_s: drive duration including stops, s; ``None`` = drive ``length_km``.
        block_m: [min, max] distance between parallel streets, m.
        turn_probability: probability of turning (left or right, equally) at an
            intersection; 0 gives a straight drive. U-turns never happen.
        stop_probability: probability of stopping before an intersection.
        stop_s: [min, max] duration of one stop, s.
        start_still_s: standstill before the car starts, s.
        end_still_s: standstill after the final stop, s.
        speed_mps: [min, max] cruise speed of a leg (between turns and stops), m/s.
        speed_variation_mps: amplitude of the slow speed variation while cruising, m/s.
        accel_mps2: largest acceleration, m/s².
        decel_mps2: largest braking deceleration, m/s².
        max_lateral_accel_mps2: bound of v²·κ, sets the speed in turns, m/s².
        turn_radius_m: [min, max] radius of the constant-curvature part of a turn, m
            (right turns draw from the lower half, left turns from the upper half).
        transition_m: length of the clothoid (linear-curvature) entry and exit of a turn, m.
        lane_offset_m: the car keeps this far right of the street centre line, m.
        max_grade: largest road grade (rise / run) of the terrain; 0 is flat.
        terrain_wavelength_m: [min, max] wavelength of the terrain undulations, m.
        bumps_per_km: rate of road bumps (each one a damped pitch/roll oscillation), 1/km.
        bump_pitch_deg: peak pitch of a bump at 10 m/s, deg.
        bump_roll_deg: peak roll of a bump at 10 m/s, deg.
        roughness_deg: amplitude of the continuous pitch/roll road roughness, deg.
        lateral_slip_gain: body sideslip angle per lateral acceleration, rad/(m/s²); 0 = no
            lateral slip (pure differential drive).
    """

    length_km: float = 2.5
    duration_s: float | None = None
    block_m: tuple[float, float] = (80.0, 200.0)
    turn_probability: float = 0.45
    stop_probability: float = 0.25
    stop_s: tuple[float, float] = (3.0, 15.0)
    start_still_s: float = 3.0
    end_still_s: float = 2.0
    speed_mps: tuple[float, float] = (8.0, 14.0)
    speed_variation_mps: float = 0.4
    accel_mps2: float = 1.2
    decel_mps2: float = 1.8
    max_lateral_accel_mps2: float = 2.5
    turn_radius_m: tuple[float, float] = (9.0, 18.0)
    transition_m: float = 6.0
    lane_offset_m: float = 1.8
    max_grade: float = 0.04
    terrain_wavelength_m: tuple[float, float] = (300.0, 1500.0)
    bumps_per_km: float = 3.0
    bump_pitch_deg: float = 0.8
    bump_roll_deg: float = 0.4
    roughness_deg: float = 0.1
    lateral_slip_gain: float = 0.0

    def __post_init__(self) -> None:
        p = "trajectory"
        _within(f"{p}.length_km", self.length_km, 0.05, 50.0, "km")
        if self.duration_s is not None:
            _within(f"{p}.duration_s", self.duration_s, 1.0, 20000.0, "s")
        _range(f"{p}.block_m", self.block_m, lo=40.0)
        for k in ("turn_probability", "stop_probability"):
            _within(f"{p}.{k}", getattr(self, k), 0.0, 1.0)
        _range(f"{p}.stop_s", self.stop_s)
        _range(f"{p}.speed_mps", self.speed_mps)
        _check(self.speed_mps[0] >= 1.0 and self.speed_mps[1] <= 40.0, f"{p}.speed_mps",
               f"must lie in [1, 40] m/s, got {list(self.speed_mps)}")
        for k in ("start_still_s", "end_still_s", "speed_variation_mps", "max_grade",
                  "bumps_per_km", "bump_pitch_deg", "bump_roll_deg", "roughness_deg",
                  "lateral_slip_gain", "lane_offset_m"):
            _non_negative(f"{p}.{k}", getattr(self, k))
        _check(self.speed_variation_mps < self.speed_mps[0], f"{p}.speed_variation_mps",
               "must be below the smallest cruise speed")
        for k in ("accel_mps2", "decel_mps2", "max_lateral_accel_mps2", "transition_m"):
            _positive(f"{p}.{k}", getattr(self, k))
        _range(f"{p}.turn_radius_m", self.turn_radius_m, lo=5.0)
        quarter = 0.5 * math.pi * self.turn_radius_m[0]
        _check(self.transition_m <= quarter, f"{p}.transition_m",
               f"must be <= pi/2 * the smallest turn radius ({quarter:.1f} m), "
               f"got {self.transition_m}")
        _check(self.max_grade <= 0.15, f"{p}.max_grade", f"must be <= 0.15, got {self.max_grade}")
        _range(f"{p}.terrain_wavelength_m", self.terrain_wavelength_m, lo=50.0)
        _check(self.lane_offset_m <= 6.0, f"{p}.lane_offset_m",
               f"must be <= 6 m, got {self.lane_offset_m}")


@dataclass(frozen=True)
class WorldConfig:
    """The city built along the route: facades, poles, trees and road markings.

    Attributes:
        road_half_width_m: half the carriageway width (centre line to kerb), m.
        setback_m: [min, max] distance of a facade behind the kerb, m (at least 3.5: poles
            and trees stand on the sidewalk in front of the facades).
        building_width_m: [min, max] width of one building along the street, m.
        building_gap_m: [min, max] gap between neighbouring buildings, m (at least 0.5, so
            that side walls never coincide).
        building_height_m: [min, max] building height, m.
        building_depth_m: depth of the side walls drawn at both ends of a building, m.
        cross_street_m: facades also line the first this-many metres of undriven cross
            streets at driven intersections, m (0: none).
        pole_spacing_m: mean spacing of poles along each kerb, m (0: no poles).
        tree_spacing_m: mean spacing of trees along each kerb, m (0: no trees).
        lane_dash_m: [dash, gap] lengths of the centre-line dashes, m (dash 0: none).
        crosswalks: paint zebra crossings before intersections.
        brick_fraction: fraction of buildings with a brick-panel texture (more corners).
    """

    road_half_width_m: float = 7.0
    setback_m: tuple[float, float] = (3.5, 6.0)
    building_width_m: tuple[float, float] = (12.0, 40.0)
    building_gap_m: tuple[float, float] = (1.0, 8.0)
    building_height_m: tuple[float, float] = (6.0, 30.0)
    building_depth_m: float = 12.0
    cross_street_m: float = 60.0
    pole_spacing_m: float = 30.0
    tree_spacing_m: float = 25.0
    lane_dash_m: tuple[float, float] = (3.0, 5.0)
    crosswalks: bool = True
    brick_fraction: float = 0.25

    def __post_init__(self) -> None:
        p = "world"
        _within(f"{p}.road_half_width_m", self.road_half_width_m, 3.0, 20.0, "m")
        _range(f"{p}.setback_m", self.setback_m, lo=3.5)
        _range(f"{p}.building_width_m", self.building_width_m, lo=3.0)
        _range(f"{p}.building_gap_m", self.building_gap_m, lo=0.5)
        _range(f"{p}.building_height_m", self.building_height_m, lo=3.0)
        for k in ("building_depth_m", "cross_street_m", "pole_spacing_m", "tree_spacing_m"):
            _non_negative(f"{p}.{k}", getattr(self, k))
        _check(self.pole_spacing_m == 0 or self.pole_spacing_m >= 5.0, f"{p}.pole_spacing_m",
               f"must be 0 or >= 5 m, got {self.pole_spacing_m}")
        _check(self.tree_spacing_m == 0 or self.tree_spacing_m >= 5.0, f"{p}.tree_spacing_m",
               f"must be 0 or >= 5 m, got {self.tree_spacing_m}")
        dash, gap = self.lane_dash_m
        _check(_finite(dash) and _finite(gap) and dash >= 0 and (dash == 0 or gap > 0),
               f"{p}.lane_dash_m", f"must be [dash >= 0, gap > 0], got {list(self.lane_dash_m)}")
        _within(f"{p}.brick_fraction", self.brick_fraction, 0.0, 1.0)


@dataclass(frozen=True)
class WheelConfig:
    """Rear-wheel encoders (KAIST ``encoder.csv``) and the calibration written for them.

    Attributes:
        rate_hz: encoder rate, Hz.
        resolution: ticks per revolution.
        left_diameter_m: TRUE left wheel diameter, m (KAIST: 0.623479).
        right_diameter_m: TRUE right wheel diameter, m (KAIST: 0.622806).
        wheelbase_m: TRUE distance between the encoder wheels, m (KAIST: 1.52439).
        written_left_diameter_scale: the calibration file says ``scale * true`` (1: exact).
        written_right_diameter_scale: same for the right wheel.
        written_wheelbase_scale: same for the wheelbase.
        slip_bursts_per_km: rate of wheel-slip bursts (ticks that do not match the rolled
            distance), 1/km; 0 = none.
        slip_burst_s: [min, max] duration of a burst, s.
        slip_fraction: [min, max] magnitude of the extra (or missing) rotation of the
            slipping wheel, as a fraction of its rolled distance.
    """

    rate_hz: float = 100.0
    resolution: int = 4096
    left_diameter_m: float = 0.623479
    right_diameter_m: float = 0.622806
    wheelbase_m: float = 1.52439
    written_left_diameter_scale: float = 1.0
    written_right_diameter_scale: float = 1.0
    written_wheelbase_scale: float = 1.0
    slip_bursts_per_km: float = 0.0
    slip_burst_s: tuple[float, float] = (0.3, 1.5)
    slip_fraction: tuple[float, float] = (0.02, 0.10)

    def __post_init__(self) -> None:
        p = "wheel"
        _within(f"{p}.rate_hz", self.rate_hz, 1.0, 1000.0, "Hz")
        _check(isinstance(self.resolution, int) and 1 <= self.resolution <= 10**7,
               f"{p}.resolution", f"must be an integer in [1, 1e7], got {self.resolution!r}")
        for k in ("left_diameter_m", "right_diameter_m", "wheelbase_m"):
            _positive(f"{p}.{k}", getattr(self, k))
        for k in ("written_left_diameter_scale", "written_right_diameter_scale",
                  "written_wheelbase_scale"):
            _within(f"{p}.{k}", getattr(self, k), 0.5, 1.5)
        _non_negative(f"{p}.slip_bursts_per_km", self.slip_bursts_per_km)
        _range(f"{p}.slip_burst_s", self.slip_burst_s)
        _range(f"{p}.slip_fraction", self.slip_fraction)
        _check(self.slip_fraction[1] < 1.0, f"{p}.slip_fraction", "must be < 1")


@dataclass(frozen=True)
class VrsConfig:
    """The RTK/VRS receiver (``vrs_gps.csv``): centimetre-level fixes.

    Attributes:
        enabled: write ``vrs_gps.csv``.
        rate_hz: fix rate, Hz.
        sigma_h_m: horizontal 1-sigma per axis, m.
        sigma_v_m: vertical 1-sigma, m.
        follows_outages: no VRS fix inside the consumer GPS outages (same blocked sky).
        geoid_height_m: geoid undulation N written as ``alt - altitude_orthometric``, m.
    """

    enabled: bool = True
    rate_hz: float = 1.0
    sigma_h_m: float = 0.02
    sigma_v_m: float = 0.04
    follows_outages: bool = True
    geoid_height_m: float = 25.0

    def __post_init__(self) -> None:
        p = "gps.vrs"
        _within(f"{p}.rate_hz", self.rate_hz, 0.1, 100.0, "Hz")
        _positive(f"{p}.sigma_h_m", self.sigma_h_m)
        _positive(f"{p}.sigma_v_m", self.sigma_v_m)
        _check(_finite(self.geoid_height_m), f"{p}.geoid_height_m", "must be finite")


@dataclass(frozen=True)
class GpsConfig:
    """The consumer GPS (``gps.csv``): noise model, outages and the reported covariance.

    Attributes:
        model: ``white`` (paper Sec. V-A) or ``kaist`` (consumer receiver in a city).
        rate_hz: fix rate, Hz (the paper states 5 Hz).
        lever_arm_m: antenna position ``p_O_G`` in the vehicle frame, m.
        white_sigma_m: per-axis (east, north, up) 1-sigma of the white noise, m. The
            ``white`` model uses it alone, with an honest covariance ``diag(sigma²)``.
        bias_sigma_h_m: (kaist) stationary 1-sigma of the Gauss-Markov bias, each
            horizontal axis, m.
        bias_sigma_v_m: (kaist) same for the vertical axis, m.
        bias_tau_s: (kaist) time constant of the first-order Gauss-Markov bias, s.
        multipath_per_min: (kaist) mean rate of multipath jumps, 1/min.
        multipath_m: (kaist) [min, max] horizontal size of a jump, m.
        multipath_s: (kaist) [min, max] duration of a jump, s.
        reported_sigma_h_m: (kaist) nominal horizontal 1-sigma the receiver reports, each
            axis, m; it wanders slowly by a factor of about 1.5.
        reported_sigma_v_m: (kaist) nominal vertical 1-sigma the receiver reports, m.
        optimistic_fraction: (kaist) fraction of the time the reported sigma is optimistic,
            scaled by ``optimistic_scale``.
        optimistic_scale: (kaist) factor applied to the reported sigma when optimistic.
        optimistic_window_s: (kaist) [min, max] length of an optimistic window, s.
        outages: explicit outage windows ``[[start_s, duration_s], ...]`` after the start
            of the drive; no fix inside them.
        outage_durations_s: outages of these lengths placed at random, without overlap,
            after ``outage_margin_s``.
        outage_rate_per_km: extra random outages per km of the drive, 1/km.
        random_outage_s: [min, max] duration of an extra random outage, s.
        outage_margin_s: no random outage in the first and last this-many seconds, s.
        vrs: the RTK/VRS receiver.
    """

    model: GpsModel = GpsModel.KAIST
    rate_hz: float = 5.0
    lever_arm_m: tuple[float, float, float] = (-0.32, 0.0, 1.75)
    white_sigma_m: tuple[float, float, float] = (1.0, 1.0, 2.0)
    bias_sigma_h_m: float = 4.5
    bias_sigma_v_m: float = 5.0
    bias_tau_s: float = 40.0
    multipath_per_min: float = 0.4
    multipath_m: tuple[float, float] = (10.0, 50.0)
    multipath_s: tuple[float, float] = (2.0, 8.0)
    reported_sigma_h_m: float = 4.5
    reported_sigma_v_m: float = 5.5
    optimistic_fraction: float = 0.3
    optimistic_scale: float = 0.3
    optimistic_window_s: tuple[float, float] = (10.0, 60.0)
    outages: tuple[tuple[float, float], ...] = ()
    outage_durations_s: tuple[float, ...] = ()
    outage_rate_per_km: float = 0.0
    random_outage_s: tuple[float, float] = (20.0, 45.0)
    outage_margin_s: float = 60.0
    vrs: VrsConfig = field(default_factory=VrsConfig)

    def __post_init__(self) -> None:
        p = "gps"
        _check(isinstance(self.model, GpsModel), f"{p}.model",
               f"must be one of {[m.value for m in GpsModel]}, got {self.model!r}")
        _within(f"{p}.rate_hz", self.rate_hz, 0.1, 100.0, "Hz")
        _check(len(self.lever_arm_m) == 3 and all(_finite(v) and abs(v) < 10
                                                   for v in self.lever_arm_m),
               f"{p}.lever_arm_m", f"must be 3 finite values within 10 m, got {self.lever_arm_m}")
        _check(len(self.white_sigma_m) == 3 and all(_finite(v) and v >= 0
                                                     for v in self.white_sigma_m),
               f"{p}.white_sigma_m", f"must be 3 values >= 0, got {self.white_sigma_m}")
        for k in ("bias_sigma_h_m", "bias_sigma_v_m", "multipath_per_min", "outage_rate_per_km",
                  "outage_margin_s"):
            _non_negative(f"{p}.{k}", getattr(self, k))
        for k in ("bias_tau_s", "reported_sigma_h_m", "reported_sigma_v_m", "optimistic_scale"):
            _positive(f"{p}.{k}", getattr(self, k))
        _range(f"{p}.multipath_m", self.multipath_m)
        _range(f"{p}.multipath_s", self.multipath_s)
        _range(f"{p}.optimistic_window_s", self.optimistic_window_s)
        _check(self.optimistic_window_s[0] > 0, f"{p}.optimistic_window_s", "must be > 0")
        _range(f"{p}.random_outage_s", self.random_outage_s)
        _check(self.random_outage_s[0] > 0, f"{p}.random_outage_s", "must be > 0")
        _check(_finite(self.optimistic_fraction) and 0 <= self.optimistic_fraction < 1,
               f"{p}.optimistic_fraction", f"must be in [0, 1), got {self.optimistic_fraction!r}")
        for i, w in enumerate(self.outages):
            _check(len(w) == 2 and _finite(w[0]) and _finite(w[1]) and w[0] >= 0 and w[1] > 0,
                   f"{p}.outages[{i}]", f"must be [start_s >= 0, duration_s > 0], got {w}")
        for i, d in enumerate(self.outage_durations_s):
            _positive(f"{p}.outage_durations_s[{i}]", d)

    def outages_min_duration_s(self) -> float:
        """The shortest drive, s, that holds every explicit and every placed outage.

        An explicit window ``[start_s, duration_s]`` must end inside the drive. The placed
        ones (``outage_durations_s``) go longest first, each at least ``outage_margin_s``
        from both ends and :data:`OUTAGE_SPACING_S` from every other window; a drive longer
        than the value returned always has room for the next one, wherever the earlier ones
        fell (each earlier window of length ``w`` rules out at most ``w + d + 2 spacing`` of
        the start times of a window of length ``d``). 0 when there is no such outage. The
        random ones (``outage_rate_per_km``) scale with the drive and are not counted.
        """
        need = max((float(a) + float(d) for a, d in self.outages), default=0.0)
        placed = sorted((float(d) for d in self.outage_durations_s), reverse=True)
        taken = [float(d) for _, d in self.outages]
        for d in placed:
            blocked = sum(w + d + 2.0 * OUTAGE_SPACING_S for w in taken)
            need = max(need, math.floor(2.0 * self.outage_margin_s + d + blocked) + 1.0)
            taken.append(d)
        return need


@dataclass(frozen=True)
class CameraSimConfig:
    """The left stereo camera: rate, the feature-level output and the images.

    The intrinsics and the extrinsic are KAIST's published ones
    (:data:`gpsvwo.simulation.sensors.KAIST_CAMERA`, ``KAIST_R_O_C``, ``KAIST_P_O_C``).

    Attributes:
        enabled: simulate the camera at all.
        rate_hz: frame rate, Hz.
        pixel_noise_px: 1-sigma of the Gaussian noise on each feature coordinate, px.
        max_range_m: landmarks farther than this from the camera are not observed, m.
        min_range_m: landmarks nearer than this are not observed, m.
        images: render the Bayer PNGs (``simulate(..., images=True)`` turns it on too).
        write_features: write ``simulation/features.csv``.
        jobs: worker processes for the renderer.
    """

    enabled: bool = True
    rate_hz: float = 10.0
    pixel_noise_px: float = 0.5
    max_range_m: float = 80.0
    min_range_m: float = 0.5
    images: bool = False
    write_features: bool = True
    jobs: int = 2

    def __post_init__(self) -> None:
        p = "camera"
        _within(f"{p}.rate_hz", self.rate_hz, 0.1, 100.0, "Hz")
        _non_negative(f"{p}.pixel_noise_px", self.pixel_noise_px)
        _positive(f"{p}.max_range_m", self.max_range_m)
        _non_negative(f"{p}.min_range_m", self.min_range_m)
        _check(self.min_range_m < self.max_range_m, f"{p}.min_range_m",
               "must be below camera.max_range_m")
        _check(isinstance(self.jobs, int) and 1 <= self.jobs <= 64, f"{p}.jobs",
               f"must be an integer in [1, 64], got {self.jobs!r}")


@dataclass(frozen=True)
class SimulationConfig:
    """Everything one simulated drive depends on (with the seed, it fixes the output).

    Attributes:
        scenario: name of the preset this came from (informational, written to truth.yaml).
        seed: seed of every random choice (route, world, noise).
        origin_lat_lon_alt: origin of the world frame E (= W), (deg, deg, m ellipsoidal).
        utm_zone: UTM zone of ``global_pose.csv`` (northern hemisphere).
        start_time_ns: Unix stamp of the first record, ns.
        trajectory: the drive.
        world: the city.
        wheel: the encoders.
        gps: the consumer and VRS receivers.
        camera: the camera.
    """

    scenario: str = "city"
    seed: int = 1
    origin_lat_lon_alt: tuple[float, float, float] = DEFAULT_ORIGIN_LAT_LON_ALT
    utm_zone: int = 52
    start_time_ns: int = DEFAULT_START_TIME_NS
    trajectory: TrajectoryConfig = field(default_factory=TrajectoryConfig)
    world: WorldConfig = field(default_factory=WorldConfig)
    wheel: WheelConfig = field(default_factory=WheelConfig)
    gps: GpsConfig = field(default_factory=GpsConfig)
    camera: CameraSimConfig = field(default_factory=CameraSimConfig)

    def __post_init__(self) -> None:
        _check(isinstance(self.seed, int) and 0 <= self.seed < 2**63, "seed",
               f"must be an integer in [0, 2^63), got {self.seed!r}")
        lat, lon, alt = self.origin_lat_lon_alt
        _check(_finite(lat) and _finite(lon) and _finite(alt) and -80 <= lat <= 84
               and -180 <= lon <= 180 and -500 <= alt <= 9000, "origin_lat_lon_alt",
               f"must be (lat in [-80, 84], lon in [-180, 180], alt in [-500, 9000]), "
               f"got {self.origin_lat_lon_alt}")
        _check(isinstance(self.utm_zone, int) and 1 <= self.utm_zone <= 60, "utm_zone",
               f"must be 1..60, got {self.utm_zone!r}")
        cm = 6.0 * self.utm_zone - 183.0
        _check(abs((lon - cm + 180.0) % 360.0 - 180.0) <= 9.0, "utm_zone",
               f"origin longitude {lon} is far from zone {self.utm_zone} (central meridian {cm})")
        _check(isinstance(self.start_time_ns, int) and 0 <= self.start_time_ns < 2**62,
               "start_time_ns", f"must be a non-negative integer, got {self.start_time_ns!r}")
        _check(isinstance(self.scenario, str) and bool(self.scenario), "scenario",
               "must be a non-empty string")
