"""Measurements, calibration and trajectories: frozen dataclasses with int64-ns stamps.

Frames follow docs/conventions.md: ``R_A_B`` rotates coordinates in B into A and ``p_A_B`` is
B's origin expressed in A. Units are SI (m, rad, s) unless a name says otherwise; stamps are
integer nanoseconds (Unix time for real data).
"""

from __future__ import annotations

import enum
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import TypeAlias

import numpy as np
from numpy.typing import NDArray

#: Array aliases of the whole package.
FloatArray: TypeAlias = NDArray[np.float64]
IntArray: TypeAlias = NDArray[np.int64]


def _as_f64(a: object, shape: tuple[int, ...], name: str) -> FloatArray:
    arr = np.asarray(a, dtype=np.float64)
    if arr.shape != shape:
        raise ValueError(f"{name} must have shape {shape}, got {arr.shape}")
    return arr


# --------------------------------------------------------------------------- measurements
@dataclass(frozen=True, slots=True)
class WheelTicks:
    """Cumulative encoder counts of the left and right (rear) wheels.

    Attributes:
        stamp_ns: time of the reading, ns.
        left_ticks: cumulative left count (ticks, int64).
        right_ticks: cumulative right count (ticks, int64).
    """

    stamp_ns: int
    left_ticks: int
    right_ticks: int


@dataclass(frozen=True, slots=True)
class WheelTwist:
    """Body twist of O reported by a wheel-odometry node (e.g. ROS ``nav_msgs/Odometry``).

    Attributes:
        stamp_ns: time, ns.
        v_mps: forward speed along O's x axis, m/s.
        omega_radps: yaw rate about O's z axis, rad/s.
        sigma_v_mps: reported 1-sigma of ``v_mps`` (NaN when the source gives none).
        sigma_omega_radps: reported 1-sigma of ``omega_radps`` (NaN when unknown).
    """

    stamp_ns: int
    v_mps: float
    omega_radps: float
    sigma_v_mps: float = float("nan")
    sigma_omega_radps: float = float("nan")


@dataclass(frozen=True, slots=True)
class WheelAngles:
    """Absolute wheel rotation angles (ROS ``sensor_msgs/JointState`` positions).

    Attributes:
        stamp_ns: time, ns.
        left_rad: cumulative left wheel angle, rad.
        right_rad: cumulative right wheel angle, rad.
    """

    stamp_ns: int
    left_rad: float
    right_rad: float


class ImageEncoding(enum.Enum):
    """Pixel layout of a raw image as stored by the source."""

    MONO8 = "mono8"
    BGR8 = "bgr8"
    RGB8 = "rgb8"
    BAYER_BGGR8 = "bayer_bggr8"
    BAYER_RGGB8 = "bayer_rggb8"
    BAYER_GBRG8 = "bayer_gbrg8"
    BAYER_GRBG8 = "bayer_grbg8"
    COMPRESSED = "compressed"


@dataclass(frozen=True, slots=True, eq=False)
class Image:
    """One camera frame, decoded lazily.

    The pixels are produced by ``load`` only when :meth:`gray` is called, so a reader can
    stream thousands of frames without holding them. Bayer decoding happens in the reader's
    loader, never in the tracker.

    Attributes:
        stamp_ns: exposure time, ns.
        source: where the pixels come from (file path or ``bag:topic#index``), for messages.
        encoding: encoding of the stored data.
        load: callable returning the grey image, ``(H, W) uint8``; raises
            :class:`gpsvwo.errors.DataFormatError` when the data cannot be decoded.
        camera: camera name (``"left"``).
    """

    stamp_ns: int
    source: str
    encoding: ImageEncoding
    load: Callable[[], NDArray[np.uint8]] = field(repr=False)
    camera: str = "left"

    def gray(self) -> NDArray[np.uint8]:
        """Decode and return the grey image, ``(H, W) uint8``."""
        return self.load()


class GpsSource(enum.Enum):
    """Which receiver produced a fix."""

    GPS = "gps"
    VRS = "vrs"


@dataclass(frozen=True, slots=True, eq=False)
class GpsFix:
    """One GNSS position fix.

    Attributes:
        stamp_ns: time, ns.
        lat_deg: WGS84 latitude, degrees.
        lon_deg: WGS84 longitude, degrees.
        alt_m: ellipsoidal (or as-reported) altitude, m.
        covariance_enu: (3, 3) position covariance in East-North-Up, m^2 (NaN when unknown).
        status: receiver status; ROS ``NavSatStatus`` (-1 no fix, 0 fix, 1 SBAS, 2 GBAS) or
            KAIST ``fix_state`` for VRS (1 normal, 4 fixed RTK, 5 float RTK).
        source: which receiver.
    """

    stamp_ns: int
    lat_deg: float
    lon_deg: float
    alt_m: float
    covariance_enu: FloatArray
    status: int = 0
    source: GpsSource = GpsSource.GPS

    def __post_init__(self) -> None:
        object.__setattr__(
            self, "covariance_enu", _as_f64(self.covariance_enu, (3, 3), "covariance_enu")
        )


Measurement: TypeAlias = WheelTicks | WheelTwist | WheelAngles | Image | GpsFix


def measurement_kind(m: Measurement) -> str:
    """Sensor name of a measurement: ``wheel``, ``gps``, ``vrs_gps`` or ``camera``."""
    if isinstance(m, WheelTicks | WheelTwist | WheelAngles):
        return "wheel"
    if isinstance(m, GpsFix):
        return "vrs_gps" if m.source is GpsSource.VRS else "gps"
    return "camera"


# --------------------------------------------------------------------------- calibration
@dataclass(frozen=True, slots=True)
class EncoderCalibration:
    """Wheel-encoder intrinsics (KAIST ``EncoderParameter.txt``).

    Attributes:
        resolution: ticks per wheel revolution (both wheels).
        left_diameter_m: left wheel diameter, m.
        right_diameter_m: right wheel diameter, m.
        wheelbase_m: distance between the two encoder wheels, m (``b`` in eq. (2)).
    """

    resolution: float
    left_diameter_m: float
    right_diameter_m: float
    wheelbase_m: float

    def __post_init__(self) -> None:
        for name in ("resolution", "left_diameter_m", "right_diameter_m", "wheelbase_m"):
            v = getattr(self, name)
            if not (np.isfinite(v) and v > 0):
                raise ValueError(f"EncoderCalibration.{name} must be finite and > 0, got {v}")


@dataclass(frozen=True, slots=True, eq=False)
class CameraCalibration:
    """Pinhole + radtan (plumb_bob) intrinsics (ROS camera-calibration YAML).

    Attributes:
        width: image width, px.
        height: image height, px.
        K: (3, 3) camera matrix, px.
        distortion: (5,) radtan coefficients ``(k1, k2, p1, p2, k3)``.
        distortion_model: ``"plumb_bob"`` / ``"radtan"``.
    """

    width: int
    height: int
    K: FloatArray
    distortion: FloatArray
    distortion_model: str = "plumb_bob"

    def __post_init__(self) -> None:
        object.__setattr__(self, "K", _as_f64(self.K, (3, 3), "K"))
        object.__setattr__(self, "distortion", _as_f64(self.distortion, (5,), "distortion"))
        if self.width <= 0 or self.height <= 0:
            raise ValueError(f"image size must be positive, got {self.width}x{self.height}")

    @property
    def fx(self) -> float:
        """Focal length along x, px."""
        return float(self.K[0, 0])

    @property
    def fy(self) -> float:
        """Focal length along y, px."""
        return float(self.K[1, 1])

    @property
    def cx(self) -> float:
        """Principal point x, px."""
        return float(self.K[0, 2])

    @property
    def cy(self) -> float:
        """Principal point y, px."""
        return float(self.K[1, 2])


@dataclass(frozen=True, slots=True, eq=False)
class Calibration:
    """Everything a data set says about its sensors (never tuning values).

    Attributes:
        encoder: wheel-encoder intrinsics, or None when the source has no ticks.
        camera: camera intrinsics, or None without a camera.
        R_O_C: (3, 3) rotation of the camera frame C into the odometer frame O.
        p_O_C: (3,) camera origin in O, m.
        p_O_G: (3,) GPS antenna in O, m (lever arm; from the config when the data set lacks it).
    """

    encoder: EncoderCalibration | None = None
    camera: CameraCalibration | None = None
    R_O_C: FloatArray | None = None
    p_O_C: FloatArray | None = None
    p_O_G: FloatArray = field(default_factory=lambda: np.zeros(3))

    def __post_init__(self) -> None:
        if self.R_O_C is not None:
            object.__setattr__(self, "R_O_C", _as_f64(self.R_O_C, (3, 3), "R_O_C"))
        if self.p_O_C is not None:
            object.__setattr__(self, "p_O_C", _as_f64(self.p_O_C, (3,), "p_O_C"))
        object.__setattr__(self, "p_O_G", _as_f64(self.p_O_G, (3,), "p_O_G"))


# --------------------------------------------------------------------------- trajectories
@dataclass(frozen=True, slots=True, eq=False)
class Trajectory:
    """A time series of poses ``T_A_B`` of a child frame B in a parent frame A.

    Attributes:
        stamps_ns: (N,) int64 stamps, strictly increasing.
        p_A_B: (N, 3) positions of B in A, m.
        q_A_B: (N, 4) Hamilton unit quaternions ``(w, x, y, z)`` rotating B into A.
        parent: name of frame A (e.g. ``"E"`` or ``"UTM"``).
        child: name of frame B (e.g. ``"O"``).
    """

    stamps_ns: NDArray[np.int64]
    p_A_B: FloatArray
    q_A_B: FloatArray
    parent: str = "E"
    child: str = "O"

    def __post_init__(self) -> None:
        s = np.asarray(self.stamps_ns, dtype=np.int64)
        n = s.shape[0]
        object.__setattr__(self, "stamps_ns", s)
        object.__setattr__(self, "p_A_B", _as_f64(self.p_A_B, (n, 3), "p_A_B"))
        object.__setattr__(self, "q_A_B", _as_f64(self.q_A_B, (n, 4), "q_A_B"))
        if n > 1 and np.any(np.diff(s) <= 0):
            raise ValueError("Trajectory stamps must be strictly increasing")

    def __len__(self) -> int:
        return int(self.stamps_ns.shape[0])

    def path_length_m(self) -> float:
        """Distance travelled along the positions, m."""
        if len(self) < 2:
            return 0.0
        return float(np.linalg.norm(np.diff(self.p_A_B, axis=0), axis=1).sum())


# --------------------------------------------------------------------------- estimates
class EstimateStatus(enum.Enum):
    """Where an estimator stands.

    * ``INITIALIZING`` — not enough data for any pose yet.
    * ``VWO_ONLY`` — visual-wheel odometry in V; GPS not aligned yet (or not fused).
    * ``GPS_ALIGNED`` — the V-to-E extrinsic is initialized; ``T_E_O`` is meaningful.
    * ``DEGRADED`` — estimating, but a fault is active (GPS outage, no features, rejected
      updates, recovered divergence).
    """

    INITIALIZING = "initializing"
    VWO_ONLY = "vwo_only"
    GPS_ALIGNED = "gps_aligned"
    DEGRADED = "degraded"


@dataclass(frozen=True, eq=False)
class Estimate:
    """One pose estimate of the vehicle.

    Attributes:
        stamp_ns: stamp, ns.
        T_E_O: (4, 4) pose of O in E (in V, i.e. ``T_V_O``, until GPS alignment: see
            ``frame``).
        covariance: (6, 6) covariance of the pose error ``ξ = (δθ, δp)``: rotation first,
            then translation (rad², m²), both in O's axes, i.e. the right perturbation
            ``T = T̂·Exp(ξ)`` of GTSAM's ``Pose3``. In E it includes the uncertainty of the
            extrinsic ``R_E_V``.
        yaw_E_V_rad: current extrinsic yaw of ``R_E_V = Rz(yaw) Ry(pitch) Rx(roll)``, rad
            (NaN before alignment).
        yaw_sigma_rad: its 1-sigma, rad (NaN when the back-end does not estimate it).
        status: estimator status.
        frame: ``"E"`` or ``"V"``: the parent frame of ``T_E_O``.
    """

    stamp_ns: int
    T_E_O: FloatArray
    covariance: FloatArray
    yaw_E_V_rad: float = float("nan")
    yaw_sigma_rad: float = float("nan")
    status: EstimateStatus = EstimateStatus.INITIALIZING
    frame: str = "E"

    def __post_init__(self) -> None:
        object.__setattr__(self, "T_E_O", _as_f64(self.T_E_O, (4, 4), "T_E_O"))
        object.__setattr__(self, "covariance", _as_f64(self.covariance, (6, 6), "covariance"))

    @property
    def R_E_O(self) -> FloatArray:
        """(3, 3) rotation of O into the parent frame (``T_E_O[:3, :3]``)."""
        return self.T_E_O[:3, :3]

    @property
    def p_E_O(self) -> FloatArray:
        """(3,) position of O in the parent frame, m (``T_E_O[:3, 3]``)."""
        return self.T_E_O[:3, 3]

    @property
    def gps_aligned(self) -> bool:
        """Whether ``T_E_O`` is in E (the GPS alignment happened), i.e. ``frame == "E"``."""
        return self.frame == "E"
