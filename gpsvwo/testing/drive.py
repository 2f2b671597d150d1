"""The synthetic drive of the tests and tools: a planar car's back-end events with exact truth.

:func:`make_drive` builds what the front-end would hand a back-end
(:class:`~gpsvwo.frontend.events.KeyframeEvent`, :class:`~gpsvwo.frontend.events.GpsEvent`)
for a car on a level plane in E, together with its truth, so that a back-end can be tested
without the front-end and without files. The MSCKF and smoother tests and
``gpsvwo observability --method filter`` all use it. Units are SI; stamps are ns on a 10 ms
grid.

* **Motion** (``motion``): a speed and a yaw rate on the grid, integrated exactly on 10 ms
  arcs from ``(3, -2, 0)`` m at the heading ``yaw0_deg``:

  - ``turns``: straight for ``first_straight_s``, then random turns of ±(45..120)° over
    4-7 s, 3-9 s apart, at ``speed_mps``;
  - ``general``: straight for ``first_straight_s``, then a yaw rate of two sines (up to
    ~0.4 rad/s) at ``speed_mps`` ± 25 % (a 17 s period);
  - ``straight``: ``speed_mps`` on one heading; ``still``: standing.

  With ``accel_mps2 > 0`` the car starts from rest and the straight start begins once it is
  at speed. The yaw rate follows the speed, so a turn keeps its radius while accelerating.
* **Wheel deltas**: the exact relative pose between two stamps, perturbed as the front-end's
  model says: ``T_true = T̂ Exp(ξ)``, ``ξ ~ N(0, Σ)``, ``Σ = diag(q_rot, q_pos) Δt``. A
  keyframe interval is split at the GPS stamps inside it; each piece gets its own noise and
  the pieces compose (covariances through the adjoint), so the GPS delta and the next
  keyframe delta share their noise exactly as a real preintegration's do.
* **Camera**: landmarks on both sides of the road and around the start, projected with
  :func:`gpsvwo.camera.project` (pinhole + radtan ``distortion``), N(0, σ²) pixel noise,
  undistorted with :func:`gpsvwo.camera.pixels_to_normalized`; the track id is the landmark
  id, and a track is lost when its landmark leaves the view.
* **GPS**: the antenna ``p_E_O + R_E_O p_O_G`` + N(0, diag(σ²)) at ``gps_hz``, reported with
  that covariance, as lat/lon/alt through a :class:`~gpsvwo.geodesy.LocalFrame` at
  :data:`ORIGIN`; an optional outage window and one outlier jump. :func:`with_gps_error`
  replaces the errors of a drive's fixes (e.g. by a Gauss-Markov bias).

One generator, ``numpy.random.default_rng(seed)``, draws the turns, the landmarks and then,
keyframe by keyframe, the pixel, wheel and GPS noise. ``wheel_noise``, ``pixel_noise`` and
``gps_noise`` switch a noise off (and its draws with it), so ``noise-free`` drives give the
filter exact measurements weighted with their nominal covariance.

Why not :mod:`gpsvwo.simulation`: the simulator writes a KAIST folder of raw sensors (encoder
ticks, images or quads of a textured city, GPS with planned outages) along a timed route on a
street grid, and needs the front-end to become events. The drive here must be events with the
front-end's noise model, with motions chosen by the test (a straight line, standing still, an
outage at a given time), and cheap. What the two share is the sensor geometry of the core:
:mod:`gpsvwo.camera`'s projection and undistortion, and :mod:`gpsvwo.geodesy`'s local frame.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace

import numpy as np
from numpy.typing import NDArray

from gpsvwo.camera import in_image, pixels_to_normalized, project
from gpsvwo.errors import ConfigError
from gpsvwo.frontend.events import FeatureObservations, GpsEvent, KeyframeEvent, WheelDelta
from gpsvwo.geodesy import GeodeticPoint, LocalFrame
from gpsvwo.geometry import FloatArray, rot_z, se3_adjoint, se3_exp
from gpsvwo.types import Calibration, CameraCalibration, GpsFix

__all__ = [
    "MOTIONS",
    "ORIGIN",
    "P_O_C",
    "P_O_G",
    "R_O_C",
    "SynthConfig",
    "SynthDrive",
    "camera_calibration",
    "make_drive",
    "with_gps_error",
]

NS = 1_000_000_000
DT_NS = 10_000_000  # 10 ms integration grid

#: The motions :class:`SynthConfig` knows.
MOTIONS = ("turns", "general", "straight", "still")
#: Camera in O: looking forward (z_C = x_O), x_C = -y_O, y_C = -z_O.
R_O_C: FloatArray = np.array([[0.0, 0.0, 1.0], [-1.0, 0.0, 0.0], [0.0, -1.0, 0.0]])
#: Camera position in O, m.
P_O_C: FloatArray = np.array([1.7, 0.0, 1.4])
#: The KAIST car's GPS antenna in O, m (the default lever arm).
P_O_G: FloatArray = np.array([-0.32, 0.0, 1.75])
#: Origin of E.
ORIGIN = GeodeticPoint(36.3724, 127.3604, 80.0)
_RADTAN = (-0.05, 0.01, 0.0005, -0.0003, 0.0)


def camera_calibration(distortion: tuple[float, ...] = _RADTAN) -> CameraCalibration:
    """KAIST-like 1280×560 pinhole intrinsics (f = 800 px) with radtan ``distortion``."""
    K = np.array([[800.0, 0.0, 640.0], [0.0, 800.0, 280.0], [0.0, 0.0, 1.0]])
    return CameraCalibration(1280, 560, K, np.array(distortion, dtype=np.float64))


@dataclass(frozen=True)
class SynthConfig:
    """Parameters of a synthetic drive (SI units, seconds; see the module docstring).

    Attributes:
        motion: ``turns``, ``general``, ``straight`` or ``still``.
        duration_s: length, s.
        speed_mps: cruise (``general``: mean) speed, m/s.
        accel_mps2: run-up from rest, m/s² (0: at speed from t = 0).
        keyframe_hz: keyframe rate, Hz.
        gps_hz: GPS rate, Hz.
        gps_offset_s: first GPS stamp, s.
        seed: seeds the one generator of the drive.
        camera: generate camera features.
        pixel_sigma_px: pixel noise 1-sigma, px.
        landmarks_per_m: landmarks per metre of nominal path (``speed_mps × duration_s``)
            and side.
        gps_sigma_m: GPS 1-sigma (east, north, up), m (also the reported covariance).
        yaw0_deg: initial heading in E (the extrinsic yaw; V = O at the first keyframe), deg.
        first_straight_s: straight start of ``turns`` and ``general``, s.
        q_rot: wheel rotation noise density, rad²/s.
        q_pos: wheel translation noise density, m²/s.
        wheel_noise: perturb the wheel deltas.
        pixel_noise: perturb the pixels.
        gps_noise: perturb the GPS fixes.
        outage_s: ``(start, end)`` of a GPS outage, s.
        gps_jump: ``(t_s, offset_m)``: the fix nearest ``t_s`` jumps by ``offset_m`` (3,).
        max_depth_m: farthest landmark the camera sees, m.
        p_O_G: GPS antenna in O (lever arm), m.
        distortion: radtan ``(k1, k2, p1, p2, k3)`` of the camera.
    """

    motion: str = "turns"
    duration_s: float = 60.0
    speed_mps: float = 10.0
    accel_mps2: float = 2.0
    keyframe_hz: float = 10.0
    gps_hz: float = 5.0
    gps_offset_s: float = 0.03
    seed: int = 0
    camera: bool = True
    pixel_sigma_px: float = 1.0
    landmarks_per_m: float = 0.8
    gps_sigma_m: tuple[float, float, float] = (1.0, 1.0, 2.0)
    yaw0_deg: float = 30.0
    first_straight_s: float = 6.0
    q_rot: tuple[float, float, float] = (1e-5, 1e-5, 4e-6)
    q_pos: tuple[float, float, float] = (1e-3, 1e-3, 1e-4)
    wheel_noise: bool = True
    pixel_noise: bool = True
    gps_noise: bool = True
    outage_s: tuple[float, float] | None = None
    gps_jump: tuple[float, tuple[float, float, float]] | None = None
    max_depth_m: float = 80.0
    p_O_G: tuple[float, float, float] = (-0.32, 0.0, 1.75)
    distortion: tuple[float, float, float, float, float] = _RADTAN

    def __post_init__(self) -> None:
        if self.motion not in MOTIONS:
            raise ConfigError(f"motion must be one of {', '.join(MOTIONS)}, got {self.motion!r}")
        if not (self.duration_s > 0 and self.keyframe_hz > 0 and self.gps_hz > 0):
            raise ConfigError("need duration_s > 0 and positive keyframe_hz and gps_hz")
        if self.speed_mps < 0 or self.accel_mps2 < 0:
            raise ConfigError("need speed_mps >= 0 and accel_mps2 >= 0")

    @property
    def noisy(self) -> bool:
        """Whether any measurement carries noise."""
        return self.wheel_noise or self.pixel_noise or self.gps_noise


@dataclass(eq=False)
class SynthDrive:
    """A generated drive: the events in time order plus the truth the tests need.

    Attributes:
        config: what generated it.
        events: keyframes and GPS fixes in time order.
        calibration: camera (when on), ``R_O_C``, ``p_O_C`` and the lever arm ``p_O_G``.
        origin: origin of E.
        R_E_V: (3, 3) true extrinsic rotation (V = O at the first keyframe).
        p_E_V: (3,) true extrinsic translation, m.
        kf_stamps: (K,) keyframe stamps, ns.
        R_E_O: (K, 3, 3) true attitudes at the keyframes.
        p_E_O: (K, 3) true positions at the keyframes, m.
        gps_stamps: (N,) stamps of the fixes, ns.
        gps_E: (N, 3) measured antenna positions in E, m.
        gps_true_E: (N, 3) true antenna positions, m.
        features_per_frame: mean number of features seen per keyframe.
    """

    config: SynthConfig
    events: list[KeyframeEvent | GpsEvent]
    calibration: Calibration
    origin: GeodeticPoint
    R_E_V: FloatArray
    p_E_V: FloatArray
    kf_stamps: NDArray[np.int64]
    R_E_O: FloatArray
    p_E_O: FloatArray
    gps_stamps: NDArray[np.int64] = field(default_factory=lambda: np.zeros(0, np.int64))
    gps_E: FloatArray = field(default_factory=lambda: np.zeros((0, 3)))
    gps_true_E: FloatArray = field(default_factory=lambda: np.zeros((0, 3)))
    features_per_frame: float = 0.0

    def T_V_O_true(self, i: int) -> tuple[FloatArray, FloatArray]:
        """True ``(R_V_O, p_V_O)`` at keyframe ``i`` (V = O at the first keyframe)."""
        R = self.R_E_V.T @ self.R_E_O[i]
        p = self.R_E_V.T @ (self.p_E_O[i] - self.p_E_V)
        return R, p

    @property
    def duration_s(self) -> float:
        """Time from the first to the last keyframe, s."""
        return float(self.kf_stamps[-1] - self.kf_stamps[0]) / NS

    @property
    def distance_m(self) -> float:
        """Length of the path through the keyframes, m."""
        return float(np.sum(np.linalg.norm(np.diff(self.p_E_O, axis=0), axis=1)))

    @property
    def motion_direction_E(self) -> FloatArray | None:
        """(3,) direction of travel of a ``straight`` drive in E, else None."""
        return self.R_E_O[0][:, 0].copy() if self.config.motion == "straight" else None


# --------------------------------------------------------------------------- motion
def _turns(cfg: SynthConfig, n: int, rng: np.random.Generator) -> FloatArray:
    """Yaw rate (n,) of ``turns``: random turns after the straight start, rad/s."""
    dt = DT_NS / NS
    w = np.zeros(n)
    t = cfg.first_straight_s
    if cfg.accel_mps2 > 0:
        t += cfg.speed_mps / cfg.accel_mps2
    while t < n * dt:
        turn = math.radians(rng.uniform(45.0, 120.0)) * rng.choice([-1.0, 1.0])
        dur = rng.uniform(4.0, 7.0)
        i0, i1 = int(t / dt), int((t + dur) / dt)
        w[i0:i1] = turn / dur
        t += dur + rng.uniform(3.0, 9.0)
    return w


def _profile(
    cfg: SynthConfig, t: FloatArray, rng: np.random.Generator
) -> tuple[FloatArray, FloatArray]:
    """Speed (m/s) and yaw rate (rad/s) on the grid ``t`` (n,)."""
    n = t.size
    if cfg.motion == "still":
        return np.zeros(n), np.zeros(n)
    if cfg.motion == "general":
        t0 = cfg.first_straight_s + (cfg.speed_mps / cfg.accel_mps2 if cfg.accel_mps2 > 0 else 0.0)
        cruise = cfg.speed_mps * (1.0 + 0.25 * np.sin(2.0 * np.pi * t / 17.0))
        w = np.where(
            t < t0,
            0.0,
            0.3 * np.sin(2.0 * np.pi * (t - t0) / 14.0)
            + 0.12 * np.sin(2.0 * np.pi * (t - t0) / 5.3),
        )
    else:
        cruise = np.full(n, cfg.speed_mps)
        w = _turns(cfg, n, rng) if cfg.motion == "turns" else np.zeros(n)
    dt = DT_NS / NS
    speed = cruise if cfg.accel_mps2 <= 0 else np.minimum(cruise, cfg.accel_mps2 * (t + 0.5 * dt))
    # turns keep their radius while accelerating
    w = np.divide(w * speed, cruise, out=np.zeros(n), where=cruise > 0)
    return speed, w


def _integrate(cfg: SynthConfig, speed: FloatArray, w: FloatArray) -> tuple[FloatArray, FloatArray]:
    """Heading (n,) and position (n, 3) integrated exactly on the 10 ms arcs."""
    n = speed.size
    dt = DT_NS / NS
    psi = np.empty(n)
    p = np.zeros((n, 3))
    psi[0] = math.radians(cfg.yaw0_deg)
    p[0] = np.array([3.0, -2.0, 0.0])
    for k in range(n - 1):
        wk, vk = w[k], speed[k]
        if abs(wk) < 1e-12:
            dx, dy = vk * dt, 0.0
        else:
            dx, dy = vk / wk * math.sin(wk * dt), vk / wk * (1.0 - math.cos(wk * dt))
        c, s = math.cos(psi[k]), math.sin(psi[k])
        p[k + 1] = p[k] + np.array([c * dx - s * dy, s * dx + c * dy, 0.0])
        psi[k + 1] = psi[k] + wk * dt
    return psi, p


def _landmarks(
    cfg: SynthConfig, psi: FloatArray, p: FloatArray, rng: np.random.Generator
) -> FloatArray:
    """(M, 3) landmarks in E: both sides of the road, and 200 around the start."""
    n = psi.size
    n_lm = int(cfg.speed_mps * cfg.duration_s * cfg.landmarks_per_m)
    s_idx = rng.integers(0, n, size=2 * n_lm)
    side = np.repeat([1.0, -1.0], n_lm)
    lat = rng.uniform(4.0, 30.0, size=2 * n_lm) * side
    lon = rng.uniform(-0.5, 0.5, size=2 * n_lm)
    h = rng.uniform(0.0, 8.0, size=2 * n_lm)
    c, s = np.cos(psi[s_idx]), np.sin(psi[s_idx])
    base = p[s_idx]
    lm = np.column_stack([base[:, 0] + c * lon - s * lat, base[:, 1] + s * lon + c * lat, h])
    # each coordinate of the points around the start draws its own offsets
    c0, s0 = math.cos(psi[0]), math.sin(psi[0])
    x = p[0, 0] + rng.uniform(-10, 60, 200) * c0 - rng.uniform(-30, 30, 200) * s0
    y = p[0, 1] + rng.uniform(-10, 60, 200) * s0 + rng.uniform(-30, 30, 200) * c0
    return np.vstack([lm, np.column_stack([x, y, rng.uniform(0.0, 8.0, 200)])])


# --------------------------------------------------------------------------- the sensors
class _Sensors:
    """The truth on the grid and the measurement models that draw from the drive's generator."""

    def __init__(self, cfg: SynthConfig, rng: np.random.Generator) -> None:
        self.cfg, self.rng = cfg, rng
        n = int(round(cfg.duration_s * NS / DT_NS)) + 1
        self.t_grid: FloatArray = np.arange(n, dtype=np.float64) * (DT_NS / NS)
        self.grid_ns = np.arange(n, dtype=np.int64) * DT_NS
        speed, w = _profile(cfg, self.t_grid, rng)
        self.psi, self.p = _integrate(cfg, speed, w)
        self.s_grid = np.concatenate(
            [[0.0], np.cumsum(np.linalg.norm(np.diff(self.p, axis=0), axis=1))]
        )
        self.cam = camera_calibration(cfg.distortion)
        self.lm = _landmarks(cfg, self.psi, self.p, rng) if cfg.camera else np.zeros((0, 3))
        self.q = np.diag(np.concatenate([cfg.q_rot, cfg.q_pos]))
        self.p_O_G = np.asarray(cfg.p_O_G, dtype=np.float64)
        self.frame = LocalFrame(ORIGIN)

    @staticmethod
    def idx(t_ns: int) -> int:
        return int(t_ns // DT_NS)

    def T_at(self, i: int) -> FloatArray:
        T = np.eye(4)
        T[:3, :3] = rot_z(float(self.psi[i]))
        T[:3, 3] = self.p[i]
        return T

    def distance(self, t0: int, t1: int) -> float:
        return float(self.s_grid[self.idx(t1)] - self.s_grid[self.idx(t0)])

    def measured_delta(self, t0: int, t1: int) -> tuple[FloatArray, FloatArray]:
        """One piece of wheel motion: (T̂ (4, 4), Σ (6, 6))."""
        T = np.asarray(
            np.linalg.solve(self.T_at(self.idx(t0)), self.T_at(self.idx(t1))), dtype=np.float64
        )
        S: FloatArray = self.q * ((t1 - t0) / NS)
        if self.cfg.wheel_noise and t1 > t0:
            xi = self.rng.multivariate_normal(np.zeros(6), S)
            T = T @ se3_exp(-xi)
        return T, S

    @staticmethod
    def compose(
        a: tuple[FloatArray, FloatArray], b: tuple[FloatArray, FloatArray]
    ) -> tuple[FloatArray, FloatArray]:
        Ta, Sa = a
        Tb, Sb = b
        Ad = se3_adjoint(np.linalg.inv(Tb))
        return Ta @ Tb, Ad @ Sa @ Ad.T + Sb

    def as_delta(self, t0: int, t1: int, TS: tuple[FloatArray, FloatArray]) -> WheelDelta:
        T, S = TS
        return WheelDelta(
            int(t0),
            int(t1),
            T[:3, :3].copy(),
            T[:3, 3].copy(),
            0.5 * (S + S.T),
            self.distance(t0, t1),
        )

    def observe(self, t_ns: int) -> FeatureObservations:
        """The camera at ``t_ns`` (empty without a camera)."""
        if not self.cfg.camera:
            return FeatureObservations.empty(t_ns)
        i = self.idx(t_ns)
        T = self.T_at(i)
        R_E_C = T[:3, :3] @ R_O_C
        p_E_C = T[:3, 3] + T[:3, :3] @ P_O_C
        p_C = (self.lm - p_E_C) @ R_E_C
        ids = np.flatnonzero((p_C[:, 2] > 1.0) & (p_C[:, 2] < self.cfg.max_depth_m))
        uv, valid, _ = project(p_C[ids], self.cam)
        if self.cfg.pixel_noise:
            uv = uv + self.rng.normal(0.0, self.cfg.pixel_sigma_px, uv.shape)
        ok = valid & in_image(uv, self.cam, 2.0)
        ids, uv = ids[ok], uv[ok]
        xn = pixels_to_normalized(uv, self.cam) if len(ids) else np.zeros((0, 2))
        return FeatureObservations(int(self.grid_ns[i]), ids.astype(np.int64), uv, xn)

    def gps(self, t_ns: int) -> tuple[GpsFix, FloatArray, FloatArray] | None:
        """The fix at ``t_ns`` with the measured and the true antenna in E (None in an outage)."""
        cfg = self.cfg
        tsec = t_ns / NS
        if cfg.outage_s is not None and cfg.outage_s[0] <= tsec < cfg.outage_s[1]:
            return None
        T = self.T_at(self.idx(t_ns))
        ant = T[:3, 3] + T[:3, :3] @ self.p_O_G
        meas = ant
        if cfg.gps_noise:
            meas = ant + self.rng.normal(0.0, 1.0, 3) * np.asarray(cfg.gps_sigma_m)
        if cfg.gps_jump is not None and abs(tsec - cfg.gps_jump[0]) < 0.5 / cfg.gps_hz:
            meas = meas + np.asarray(cfg.gps_jump[1])
        lat, lon, alt = self.frame.to_geodetic(meas)
        fix = GpsFix(t_ns, float(lat), float(lon), float(alt), np.diag(np.square(cfg.gps_sigma_m)))
        return fix, meas, ant


def make_drive(cfg: SynthConfig) -> SynthDrive:
    """Generate a drive (deterministic for a given ``cfg``; see the module docstring)."""
    rng = np.random.default_rng(cfg.seed)
    sen = _Sensors(cfg, rng)
    kf_stamps = np.arange(0, sen.grid_ns[-1] + 1, int(round(NS / cfg.keyframe_hz)), dtype=np.int64)
    gps_all = np.arange(
        int(cfg.gps_offset_s * NS), sen.grid_ns[-1] + 1, int(round(NS / cfg.gps_hz)), dtype=np.int64
    )
    events: list[KeyframeEvent | GpsEvent] = []
    gps_st, gps_m, gps_t = [], [], []
    prev_ids: set[int] = set()
    n_feat = []
    pending = (np.eye(4), np.zeros((6, 6)))  # the measured delta into the next keyframe
    for k, tk in enumerate(kf_stamps.tolist()):
        delta = (
            WheelDelta.identity(tk) if k == 0 else sen.as_delta(int(kf_stamps[k - 1]), tk, pending)
        )
        feats = sen.observe(tk)
        cur = set(feats.track_ids.tolist())
        lost = np.array(sorted(prev_ids - cur), dtype=np.int64)
        prev_ids = cur
        n_feat.append(len(feats))
        events.append(KeyframeEvent(tk, delta, feats, lost, has_image=cfg.camera))
        if k + 1 == len(kf_stamps):
            break
        # the next interval, split at the GPS stamps inside it
        t_next = int(kf_stamps[k + 1])
        acc = (np.eye(4), np.zeros((6, 6)))
        t_prev = tk
        for tg in gps_all[(gps_all >= tk) & (gps_all < t_next)].tolist():
            if tg > t_prev:
                acc = sen.compose(acc, sen.measured_delta(t_prev, tg))
            t_prev = tg
            got = sen.gps(tg)
            if got is None:
                continue
            fix, meas, ant = got
            events.append(GpsEvent(fix, tk, sen.as_delta(tk, tg, acc)))
            gps_st.append(tg)
            gps_m.append(meas)
            gps_t.append(ant)
        pending = sen.compose(acc, sen.measured_delta(t_prev, t_next))
    kidx = (kf_stamps // DT_NS).astype(int)
    R_E_O = np.array([rot_z(float(sen.psi[i])) for i in kidx])
    calib = Calibration(
        camera=sen.cam if cfg.camera else None,
        R_O_C=R_O_C if cfg.camera else None,
        p_O_C=P_O_C if cfg.camera else None,
        p_O_G=sen.p_O_G.copy(),
    )
    return SynthDrive(
        cfg,
        events,
        calib,
        ORIGIN,
        R_E_O[0].copy(),
        sen.p[0].copy(),
        kf_stamps,
        R_E_O,
        sen.p[kidx].copy(),
        np.asarray(gps_st, dtype=np.int64),
        np.asarray(gps_m).reshape(-1, 3),
        np.asarray(gps_t).reshape(-1, 3),
        float(np.mean(n_feat)),
    )


def with_gps_error(
    drive: SynthDrive, err: np.ndarray, reported_sigma_m: tuple[float, ...]
) -> SynthDrive:
    """The drive with its fixes replaced by ``truth + err`` and a reported 1-sigma.

    Args:
        drive: a drive of :func:`make_drive`.
        err: (N, 3) error of each fix in E (ENU), m, in the order of ``drive.gps_stamps``.
        reported_sigma_m: (3,) 1-sigma every fix reports (east, north, up), m.

    Returns:
        A copy of the drive with new GPS events and ``gps_E`` (the truth is unchanged).
    """
    frame = LocalFrame(drive.origin)
    cov = np.diag(np.square(reported_sigma_m))
    p = drive.gps_true_E + np.asarray(err, dtype=np.float64)
    if p.shape != drive.gps_true_E.shape:
        raise ConfigError(f"err must be {drive.gps_true_E.shape}, got {np.shape(err)}")
    events: list[KeyframeEvent | GpsEvent] = []
    k = 0
    for ev in drive.events:
        if isinstance(ev, GpsEvent):
            lat, lon, alt = frame.to_geodetic(p[k])
            fix = replace(
                ev.fix, lat_deg=float(lat), lon_deg=float(lon), alt_m=float(alt), covariance_enu=cov
            )
            ev = replace(ev, fix=fix)
            k += 1
        events.append(ev)
    return replace(drive, events=events, gps_E=p)
