"""Synthetic drives for the MSCKF tests: a planar car with turns, landmarks, wheel deltas, GPS.

Independent of ``gpsvwo.simulation``: it builds the back-end's input events directly.

* Trajectory: constant speed, straight segments and ±(45..120)° turns at a constant yaw rate,
  integrated exactly on 10 ms arcs, in E (z = 0), starting at ``yaw0_deg``.
* Wheel deltas: the exact relative pose between two stamps, perturbed as the front-end's
  model says: ``T_true = T̂ Exp(ξ)``, ``ξ ~ N(0, Σ)``, ``Σ = diag(q_rot, q_pos) Δt``. A
  keyframe interval is split at the GPS stamps inside it; each piece gets its own noise and
  the pieces compose (covariances through the adjoint), so the GPS delta and the next
  keyframe delta share their noise exactly as a real preintegration's do.
* Camera: landmarks on both sides of the road, projected with :func:`gpsvwo.camera.project`
  (radtan), N(0, σ²) pixel noise, undistorted with :func:`gpsvwo.camera.pixels_to_normalized`;
  the track id is the landmark id; a track is lost when its landmark leaves the view.
* GPS: antenna truth + N(0, diag(σ²)) at ``gps_hz``, as lat/lon/alt through a
  :class:`gpsvwo.geodesy.LocalFrame`; optional outage window and one outlier jump.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray

from gpsvwo.blas import single_threaded_blas  # noqa: F401  (re-exported for the tests)
from gpsvwo.camera import in_image, pixels_to_normalized, project
from gpsvwo.frontend.events import FeatureObservations, GpsEvent, KeyframeEvent, WheelDelta
from gpsvwo.geodesy import GeodeticPoint, LocalFrame
from gpsvwo.geometry import rot_z, se3_adjoint, se3_exp
from gpsvwo.types import Calibration, CameraCalibration, GpsFix

F64 = NDArray[np.float64]
NS = 1_000_000_000
DT_NS = 10_000_000  # 10 ms integration grid

R_O_C = np.array([[0.0, 0.0, 1.0], [-1.0, 0.0, 0.0], [0.0, -1.0, 0.0]])
P_O_C = np.array([1.7, 0.0, 1.4])
P_O_G = np.array([-0.32, 0.0, 1.75])
ORIGIN = GeodeticPoint(36.3724, 127.3604, 80.0)


def camera_calibration() -> CameraCalibration:
    """KAIST-like 1280×560 pinhole + radtan intrinsics."""
    K = np.array([[800.0, 0.0, 640.0], [0.0, 800.0, 280.0], [0.0, 0.0, 1.0]])
    return CameraCalibration(1280, 560, K, np.array([-0.05, 0.01, 0.0005, -0.0003, 0.0]))


@dataclass(frozen=True)
class SynthConfig:
    """Parameters of a synthetic drive (SI units, seconds)."""

    duration_s: float = 60.0
    speed_mps: float = 10.0
    accel_mps2: float = 2.0        # starts from rest; 0 = cruise speed from t = 0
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
    q_rot: tuple[float, float, float] = (1e-5, 1e-5, 4e-6)    # rad²/s
    q_pos: tuple[float, float, float] = (1e-3, 1e-3, 1e-4)    # m²/s
    wheel_noise: bool = True
    outage_s: tuple[float, float] | None = None
    gps_jump: tuple[float, tuple[float, float, float]] | None = None
    max_depth_m: float = 80.0


@dataclass(eq=False)
class SynthDrive:
    """A generated drive: events plus the truth needed by the tests."""

    config: SynthConfig
    events: list[KeyframeEvent | GpsEvent]
    calibration: Calibration
    origin: GeodeticPoint
    R_E_V: F64
    p_E_V: F64
    kf_stamps: NDArray[np.int64]
    R_E_O: F64                       # (K, 3, 3) at keyframes
    p_E_O: F64                       # (K, 3)
    gps_stamps: NDArray[np.int64] = field(default_factory=lambda: np.zeros(0, np.int64))
    gps_E: F64 = field(default_factory=lambda: np.zeros((0, 3)))
    gps_true_E: F64 = field(default_factory=lambda: np.zeros((0, 3)))
    features_per_frame: float = 0.0

    def T_V_O_true(self, i: int) -> tuple[F64, F64]:
        """True ``(R_V_O, p_V_O)`` at keyframe ``i`` (V = O at the first keyframe)."""
        R = self.R_E_V.T @ self.R_E_O[i]
        p = self.R_E_V.T @ (self.p_E_O[i] - self.p_E_V)
        return R, p


def _yaw_rate_profile(sc: SynthConfig, n: int, rng: np.random.Generator) -> F64:
    dt = DT_NS / NS
    w = np.zeros(n)
    t = sc.first_straight_s
    if sc.accel_mps2 > 0:
        t += sc.speed_mps / sc.accel_mps2
    while t < n * dt:
        turn = math.radians(rng.uniform(45.0, 120.0)) * rng.choice([-1.0, 1.0])
        dur = rng.uniform(4.0, 7.0)
        i0, i1 = int(t / dt), int((t + dur) / dt)
        w[i0:i1] = turn / dur
        t += dur + rng.uniform(3.0, 9.0)
    return w


def _noise_cov(sc: SynthConfig, dt_s: float) -> F64:
    return np.diag(np.concatenate([sc.q_rot, sc.q_pos])) * dt_s


def make_drive(sc: SynthConfig) -> SynthDrive:
    """Generate a drive (deterministic for a given ``sc.seed``)."""
    rng = np.random.default_rng(sc.seed)
    n = int(round(sc.duration_s * NS / DT_NS)) + 1
    dt = DT_NS / NS
    w = _yaw_rate_profile(sc, n, rng)
    t_grid = np.arange(n) * dt
    speed = (np.full(n, sc.speed_mps) if sc.accel_mps2 <= 0
             else np.minimum(sc.speed_mps, sc.accel_mps2 * (t_grid + 0.5 * dt)))
    v = sc.speed_mps
    psi = np.empty(n)
    p = np.zeros((n, 3))
    psi[0] = math.radians(sc.yaw0_deg)
    p[0] = np.array([3.0, -2.0, 0.0])
    for k in range(n - 1):
        wk = w[k] * speed[k] / v      # turns keep their radius while accelerating
        vk = speed[k]
        if abs(wk) < 1e-12:
            dx, dy = vk * dt, 0.0
        else:
            dx, dy = vk / wk * math.sin(wk * dt), vk / wk * (1.0 - math.cos(wk * dt))
        c, s = math.cos(psi[k]), math.sin(psi[k])
        p[k + 1] = p[k] + np.array([c * dx - s * dy, s * dx + c * dy, 0.0])
        psi[k + 1] = psi[k] + wk * dt
    grid_ns = np.arange(n, dtype=np.int64) * DT_NS
    s_grid = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(p, axis=0), axis=1))])

    def T_at(i: int) -> F64:
        T = np.eye(4)
        T[:3, :3] = rot_z(psi[i])
        T[:3, 3] = p[i]
        return T

    def idx(t_ns: int) -> int:
        return int(t_ns // DT_NS)

    kf_step = int(round(NS / sc.keyframe_hz))
    kf_stamps = np.arange(0, grid_ns[-1] + 1, kf_step, dtype=np.int64)
    gps_step = int(round(NS / sc.gps_hz))
    gps_stamps_all = np.arange(int(sc.gps_offset_s * NS), grid_ns[-1] + 1, gps_step,
                               dtype=np.int64)

    def measured_delta(t0: int, t1: int) -> tuple[F64, F64]:
        """One piece: (T̂ (4, 4), Σ (6, 6))."""
        T = np.linalg.solve(T_at(idx(t0)), T_at(idx(t1)))
        S = _noise_cov(sc, (t1 - t0) / NS)
        if sc.wheel_noise and t1 > t0:
            xi = rng.multivariate_normal(np.zeros(6), S)
            T = T @ se3_exp(-xi)
        return T, S

    def compose(a: tuple[F64, F64], b: tuple[F64, F64]) -> tuple[F64, F64]:
        Ta, Sa = a
        Tb, Sb = b
        Ad = se3_adjoint(np.linalg.inv(Tb))
        return Ta @ Tb, Ad @ Sa @ Ad.T + Sb

    def as_delta(t0: int, t1: int, TS: tuple[F64, F64], dist: float) -> WheelDelta:
        T, S = TS
        return WheelDelta(int(t0), int(t1), T[:3, :3].copy(), T[:3, 3].copy(),
                          0.5 * (S + S.T), dist)

    # camera & landmarks
    cam = camera_calibration()
    lm = np.zeros((0, 3))
    if sc.camera:
        path_len = v * sc.duration_s
        n_lm = int(path_len * sc.landmarks_per_m)
        s_idx = rng.integers(0, n, size=2 * n_lm)
        side = np.repeat([1.0, -1.0], n_lm)
        lat = rng.uniform(4.0, 30.0, size=2 * n_lm) * side
        lon = rng.uniform(-0.5, 0.5, size=2 * n_lm)
        h = rng.uniform(0.0, 8.0, size=2 * n_lm)
        c, s = np.cos(psi[s_idx]), np.sin(psi[s_idx])
        base = p[s_idx]
        lm = np.column_stack([base[:, 0] + c * lon - s * lat, base[:, 1] + s * lon + c * lat, h])
        # landmarks ahead of the start
        extra = np.column_stack([p[0, 0] + rng.uniform(-10, 60, 200) * math.cos(psi[0])
                                 - rng.uniform(-30, 30, 200) * math.sin(psi[0]),
                                 p[0, 1] + rng.uniform(-10, 60, 200) * math.sin(psi[0])
                                 + rng.uniform(-30, 30, 200) * math.cos(psi[0]),
                                 rng.uniform(0.0, 8.0, 200)])
        lm = np.vstack([lm, extra])

    def observe(i: int) -> FeatureObservations:
        T = T_at(i)
        R_E_C = T[:3, :3] @ R_O_C
        p_E_C = T[:3, 3] + T[:3, :3] @ P_O_C
        p_C = (lm - p_E_C) @ R_E_C
        near = (p_C[:, 2] > 1.0) & (p_C[:, 2] < sc.max_depth_m)
        ids = np.flatnonzero(near)
        uv, valid, _ = project(p_C[ids], cam)
        uv = uv + rng.normal(0.0, sc.pixel_sigma_px, uv.shape)
        ok = valid & in_image(uv, cam, 2.0)
        ids, uv = ids[ok], uv[ok]
        xn = pixels_to_normalized(uv, cam) if len(ids) else np.zeros((0, 2))
        return FeatureObservations(int(grid_ns[i]), ids.astype(np.int64), uv, xn)

    frame = LocalFrame(ORIGIN)
    events: list[KeyframeEvent | GpsEvent] = []
    gps_st, gps_m, gps_t = [], [], []
    prev_ids: set[int] = set()
    n_feat = []
    pending = (np.eye(4), np.zeros((6, 6)))      # the measured delta into the next keyframe
    for k, tk in enumerate(kf_stamps):
        tk = int(tk)
        if k == 0:
            delta = WheelDelta.identity(tk)
        else:
            t_prev_kf = int(kf_stamps[k - 1])
            delta = as_delta(t_prev_kf, tk, pending,
                             float(s_grid[idx(tk)] - s_grid[idx(t_prev_kf)]))
        feats = observe(idx(tk)) if sc.camera else FeatureObservations.empty(tk)
        cur = set(feats.track_ids.tolist())
        lost = np.array(sorted(prev_ids - cur), dtype=np.int64)
        prev_ids = cur
        n_feat.append(len(feats))
        events.append(KeyframeEvent(tk, delta, feats, lost, has_image=sc.camera))
        # the next interval, split at the GPS stamps inside it
        t_next = int(kf_stamps[k + 1]) if k + 1 < len(kf_stamps) else None
        if t_next is None:
            break
        inside = gps_stamps_all[(gps_stamps_all >= tk) & (gps_stamps_all < t_next)]
        acc = (np.eye(4), np.zeros((6, 6)))
        t_prev = tk
        for tg in inside.tolist():
            acc = compose(acc, measured_delta(t_prev, tg)) if tg > t_prev else acc
            t_prev = tg
            tsec = tg / NS
            if sc.outage_s is not None and sc.outage_s[0] <= tsec < sc.outage_s[1]:
                continue
            Tg = T_at(idx(tg))
            ant = Tg[:3, 3] + Tg[:3, :3] @ P_O_G
            meas = ant + rng.normal(0.0, 1.0, 3) * np.asarray(sc.gps_sigma_m)
            if sc.gps_jump is not None and abs(tsec - sc.gps_jump[0]) < 0.5 / sc.gps_hz:
                meas = meas + np.asarray(sc.gps_jump[1])
            lat, lon, alt = frame.to_geodetic(meas)
            fix = GpsFix(tg, float(lat), float(lon), float(alt),
                         np.diag(np.square(sc.gps_sigma_m)))
            events.append(GpsEvent(fix, tk, as_delta(tk, tg, acc,
                                                     float(s_grid[idx(tg)] - s_grid[idx(tk)]))))
            gps_st.append(tg)
            gps_m.append(meas)
            gps_t.append(ant)
        pending = compose(acc, measured_delta(t_prev, t_next))

    kidx = (kf_stamps // DT_NS).astype(int)
    R_E_O = np.array([rot_z(psi[i]) for i in kidx])
    calib = Calibration(camera=cam if sc.camera else None,
                        R_O_C=R_O_C if sc.camera else None,
                        p_O_C=P_O_C if sc.camera else None, p_O_G=P_O_G)
    return SynthDrive(sc, events, calib, ORIGIN, R_E_O[0].copy(), p[0].copy(), kf_stamps,
                      R_E_O, p[kidx].copy(), np.asarray(gps_st, dtype=np.int64),
                      np.asarray(gps_m).reshape(-1, 3), np.asarray(gps_t).reshape(-1, 3),
                      float(np.mean(n_feat)))

