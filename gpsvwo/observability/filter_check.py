"""The empirical observability check on a running filter: what a drive tells it about V and E_V.

Method (the *anchor copy*, a stochastic clone of the first pose):

1. At the first keyframe the filter's state is the first pose ``x0 = (δθ_V_O, δp_V_O)`` with its
   prior ``P0`` (the anchor of V). The probe appends an exact copy of that block (perfectly
   correlated, like a clone) that no propagation and no measurement ever touches and that is
   never marginalized. It changes nothing in the filter: the other blocks' means and
   covariance are those of the unaugmented filter (``tests/test_observability_filter.py``).
   Through its correlation with the current pose it carries the joint posterior of
   ``(x0, extrinsic)`` to the end of the drive.
2. At the end, ``Λ_post = P_post⁻¹`` is the posterior information about
   ``(x0, extrinsic)`` and ``Λ_prior = P_prior⁻¹`` the prior information (``P0`` and the
   extrinsic's initial covariance, independent). Their difference
   ``I = Λ_post - Λ_prior`` is the information the measurements added (Gaussian, linearized:
   ``I = Oᵀ W⁻¹ O`` for the stacked ``O = [H_k Φ(k, 0)]`` and the noise ``W`` of measurements and
   process, which does not depend on the prior). Its nullspace is the set of unobservable
   directions of the initial state, the object of the Lie-derivative analysis.
3. With V free (a huge prior on the first pose) ``I`` over ``(θ0, p0, extrinsic)`` is analysed
   with :func:`~gpsvwo.observability.core.analyze_matrix` and named by the gauge generators
   of :mod:`~gpsvwo.observability.naming`. With V anchored (the default tiny prior) the first
   pose is known, so the unknowns are the extrinsic: the check analyses
   ``I_ext = P_post,ext⁻¹ - P_prior,ext⁻¹``, the information the drive added about the
   extrinsic given the anchor (the same nullspace as ``[O; anchor rows]``, the linear
   counterpart used in :mod:`~gpsvwo.observability.empirical`, and free of the cancellation of
   ``10¹²``-sized prior information on the pose).

The measurements of the built-in drive (:func:`synthetic_drive`) are noise-free by default,
while the filter still weights them with its nominal noise: the estimate then stays at the
truth and the filter's Jacobians are those of the true trajectory, so ``I`` is exactly the
linearized system's information. With noise the Jacobians move with the estimate, and
information along an unobservable direction is the signature of an inconsistent filter.

This module imports neither ``frontend`` nor ``backends`` (docs/architecture.md): the drive is
returned as plain records that mirror the front-end's events one for one, and the filter is
reached through the :class:`FilterProbe` protocol. ``gpsvwo.commands.observability`` holds the
MSCKF probe and the conversion of the records to events.
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Sequence
from dataclasses import dataclass, field
from typing import Any, Protocol

import numpy as np
import scipy.linalg

from gpsvwo.errors import ConfigError, NumericalError
from gpsvwo.geodesy import GeodeticPoint, LocalFrame
from gpsvwo.geometry import FloatArray, rot_from_ypr, rot_z, se3_exp, so3_log
from gpsvwo.observability.core import analyze_matrix
from gpsvwo.observability.model import Motion, Parameterization
from gpsvwo.observability.naming import Block, BlockKind, TangentLayout
from gpsvwo.observability.report import ObservabilityReport
from gpsvwo.types import Calibration, CameraCalibration, GpsFix

__all__ = [
    "MeasuredDelta",
    "KeyframeRecord",
    "GpsRecord",
    "SyntheticDrive",
    "synthetic_drive",
    "FilterProbe",
    "FilterCheck",
    "information_added",
    "analyze_filter_covariance",
    "run_filter_check",
]

NS = 1_000_000_000
_DT_NS = 10_000_000  # 10 ms integration grid
R_O_C = np.array([[0.0, 0.0, 1.0], [-1.0, 0.0, 0.0], [0.0, -1.0, 0.0]])
P_O_C = np.array([1.7, 0.0, 1.4])
P_O_G = np.array([-0.32, 0.0, 1.75])
ORIGIN = GeodeticPoint(36.3724, 127.3604, 80.0)


# --------------------------------------------------------------------------- the drive
@dataclass(frozen=True, eq=False)
class MeasuredDelta:
    """A measured wheel delta ``T_O0_O1`` (the fields of ``gpsvwo.frontend.events.WheelDelta``).

    Attributes:
        t0_ns: start stamp, ns.
        t1_ns: end stamp, ns.
        R: (3, 3) rotation of O at t1 into O at t0.
        p: (3,) position of O at t1 in O at t0, m.
        covariance: (6, 6) covariance of the right perturbation ``(δθ, δp)``.
        distance_m: distance rolled, m.
    """

    t0_ns: int
    t1_ns: int
    R: FloatArray
    p: FloatArray
    covariance: FloatArray
    distance_m: float


@dataclass(frozen=True, eq=False)
class KeyframeRecord:
    """One keyframe (the fields of ``gpsvwo.frontend.events.KeyframeEvent``).

    Attributes:
        stamp_ns: stamp, ns.
        wheel: delta from the previous keyframe (the identity at the first).
        track_ids: (n,) ids of the features seen.
        uv: (n, 2) pixels.
        xn: (n, 2) normalized (undistorted) coordinates.
        lost_track_ids: (L,) tracks seen before and not any more.
        has_image: whether a camera image belongs to the keyframe.
    """

    stamp_ns: int
    wheel: MeasuredDelta
    track_ids: np.ndarray
    uv: FloatArray
    xn: FloatArray
    lost_track_ids: np.ndarray
    has_image: bool


@dataclass(frozen=True, eq=False)
class GpsRecord:
    """One GPS fix (the fields of ``gpsvwo.frontend.events.GpsEvent``).

    Attributes:
        fix: the fix (geodetic, with its covariance).
        keyframe_stamp_ns: the last keyframe at or before the fix.
        wheel_from_keyframe: delta from that keyframe to the fix.
    """

    fix: GpsFix
    keyframe_stamp_ns: int
    wheel_from_keyframe: MeasuredDelta


@dataclass(frozen=True, eq=False)
class SyntheticDrive:
    """A simulated planar drive, as records in time order, with its truth.

    Attributes:
        motion: ``general`` (turns and speed changes), ``straight`` or ``still``.
        records: keyframes and GPS fixes in time order.
        calibration: camera (pinhole, no distortion) and lever arm ``p_O_G``.
        origin: origin of E.
        R_E_V: (3, 3) true extrinsic rotation (V = O at the first keyframe).
        p_E_V: (3,) true extrinsic translation, m.
        keyframe_ns: (K,) keyframe stamps.
        R_E_O: (K, 3, 3) true attitudes at the keyframes.
        p_E_O: (K, 3) true positions at the keyframes, m.
        motion_direction_E: (3,) direction of travel of a straight drive, else None.
        noise: whether the measurements are noisy.
        gps_sigma_m: nominal GPS 1-sigma (east, north, up), m.
    """

    motion: str
    records: tuple[KeyframeRecord | GpsRecord, ...]
    calibration: Calibration
    origin: GeodeticPoint
    R_E_V: FloatArray
    p_E_V: FloatArray
    keyframe_ns: np.ndarray
    R_E_O: FloatArray
    p_E_O: FloatArray
    motion_direction_E: FloatArray | None
    noise: bool
    gps_sigma_m: tuple[float, float, float]

    @property
    def duration_s(self) -> float:
        """Time from the first to the last keyframe, s."""
        return float(self.keyframe_ns[-1] - self.keyframe_ns[0]) / NS

    @property
    def distance_m(self) -> float:
        """Length of the path, m."""
        return float(np.sum(np.linalg.norm(np.diff(self.p_E_O, axis=0), axis=1)))


def _profile(motion: Motion, t: FloatArray, speed: float) -> tuple[FloatArray, FloatArray]:
    """Speed (m/s) and yaw rate (rad/s) on the grid ``t``."""
    if motion is Motion.STILL:
        return np.zeros_like(t), np.zeros_like(t)
    if motion is Motion.STRAIGHT:
        return np.full_like(t, speed), np.zeros_like(t)
    v = speed * (1.0 + 0.25 * np.sin(2.0 * np.pi * t / 17.0))
    w = np.where(t < 3.0, 0.0, 0.3 * np.sin(2.0 * np.pi * (t - 3.0) / 14.0)
                 + 0.12 * np.sin(2.0 * np.pi * (t - 3.0) / 5.3))
    return v, w


def _delta(T0: FloatArray, T1: FloatArray, t0: int, t1: int, q: FloatArray, dist: float,
           rng: np.random.Generator | None) -> MeasuredDelta:
    T: FloatArray = np.asarray(np.linalg.solve(T0, T1), dtype=np.float64)
    S = np.diag(q) * ((t1 - t0) / NS)
    if rng is not None and t1 > t0:
        T = T @ se3_exp(-rng.multivariate_normal(np.zeros(6), S))
    return MeasuredDelta(int(t0), int(t1), T[:3, :3].copy(), T[:3, 3].copy(), S, float(dist))


def synthetic_drive(
    motion: Motion | str = Motion.GENERAL,
    *,
    duration_s: float = 40.0,
    speed_mps: float = 8.0,
    lever_arm: bool = False,
    camera: bool = True,
    noise: bool = False,
    seed: int = 0,
    keyframe_hz: float = 10.0,
    gps_hz: float = 5.0,
    gps_sigma_m: tuple[float, float, float] = (1.0, 1.0, 2.0),
    pixel_sigma_px: float = 1.0,
    q_rot: tuple[float, float, float] = (1e-5, 1e-5, 4e-6),
    q_pos: tuple[float, float, float] = (1e-3, 1e-3, 1e-4),
    yaw0_deg: float = 30.0,
    landmarks_per_m: float = 0.5,
) -> SyntheticDrive:
    """A short planar drive in E (z = 0) with wheel deltas, GPS fixes and camera features.

    ``general`` starts straight for 3 s, then turns with a varying rate (up to ~0.4 rad/s) at a
    varying speed (``speed_mps`` ± 25 %); ``straight`` keeps ``speed_mps`` and its heading;
    ``still`` stands. Poses are integrated exactly on 10 ms arcs; keyframes at
    ``keyframe_hz``, GPS at ``gps_hz`` (30 ms after the keyframes). Every measurement carries
    its nominal covariance (wheel ``diag(q_rot, q_pos)·Δt``, GPS ``diag(gps_sigma_m²)``,
    pixel ``pixel_sigma_px``); with ``noise=False`` (the default) the values themselves are
    exact. The camera is a 1280×560 pinhole without distortion looking forward; landmarks
    line both sides of the road. V is the odometer frame at the first keyframe.

    Args:
        motion: ``general``, ``straight`` or ``still``.
        duration_s: length, s.
        speed_mps: (mean) speed, m/s.
        lever_arm: GPS antenna at ``(-0.32, 0, 1.75)`` m in O, else at O.
        camera: generate camera features.
        noise: add noise to the measurements.
        seed: seeds the landmarks and the noise.
        keyframe_hz, gps_hz: rates, Hz.
        gps_sigma_m, pixel_sigma_px, q_rot, q_pos: nominal noise (see above).
        yaw0_deg: initial heading in E (the extrinsic yaw), deg.
        landmarks_per_m: landmarks per metre of road and side.

    Returns:
        The :class:`SyntheticDrive`.
    """
    mot = Motion(motion)
    if not (duration_s > 0 and speed_mps >= 0 and keyframe_hz > 0 and gps_hz > 0):
        raise ConfigError("need duration_s > 0, speed_mps >= 0 and positive rates")
    rng = np.random.default_rng(seed)
    noise_rng = np.random.default_rng(seed + 1) if noise else None
    n = int(round(duration_s * NS / _DT_NS)) + 1
    dt = _DT_NS / NS
    t: FloatArray = np.arange(n, dtype=np.float64) * dt
    v, w = _profile(mot, t, speed_mps)
    psi = np.empty(n)
    p = np.zeros((n, 3))
    psi[0] = math.radians(yaw0_deg)
    p[0] = np.array([3.0, -2.0, 0.0])
    for k in range(n - 1):
        if abs(w[k]) < 1e-12:
            dx, dy = v[k] * dt, 0.0
        else:
            dx = v[k] / w[k] * math.sin(w[k] * dt)
            dy = v[k] / w[k] * (1.0 - math.cos(w[k] * dt))
        c, s = math.cos(psi[k]), math.sin(psi[k])
        p[k + 1] = p[k] + np.array([c * dx - s * dy, s * dx + c * dy, 0.0])
        psi[k + 1] = psi[k] + w[k] * dt
    dist = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(p, axis=0), axis=1))])

    def T_at(i: int) -> FloatArray:
        T = np.eye(4)
        T[:3, :3] = rot_z(psi[i])
        T[:3, 3] = p[i]
        return T

    p_O_G = P_O_G.copy() if lever_arm else np.zeros(3)
    qv = np.concatenate([q_rot, q_pos]).astype(np.float64)
    K = np.array([[800.0, 0.0, 640.0], [0.0, 800.0, 280.0], [0.0, 0.0, 1.0]])
    cam = CameraCalibration(1280, 560, K, np.zeros(5))
    lm = np.zeros((0, 3))
    if camera:
        n_lm = int(dist[-1] * landmarks_per_m)
        idx = rng.integers(0, n, size=2 * n_lm)
        lat = rng.uniform(4.0, 30.0, 2 * n_lm) * np.repeat([1.0, -1.0], n_lm)
        lon = rng.uniform(-0.5, 0.5, 2 * n_lm)
        ci, si = np.cos(psi[idx]), np.sin(psi[idx])
        lm = np.column_stack([p[idx, 0] + ci * lon - si * lat, p[idx, 1] + si * lon + ci * lat,
                              rng.uniform(0.0, 8.0, 2 * n_lm)])
        a, b = rng.uniform(-10.0, 60.0, 200), rng.uniform(-30.0, 30.0, 200)
        c0, s0 = math.cos(psi[0]), math.sin(psi[0])
        ahead = np.column_stack([p[0, 0] + c0 * a - s0 * b, p[0, 1] + s0 * a + c0 * b,
                                 rng.uniform(0.0, 8.0, 200)])
        lm = np.vstack([lm, ahead])

    def observe(i: int) -> tuple[np.ndarray, FloatArray, FloatArray]:
        T = T_at(i)
        R_E_C = T[:3, :3] @ R_O_C
        p_C = (lm - (T[:3, 3] + T[:3, :3] @ P_O_C)) @ R_E_C
        ids = np.flatnonzero((p_C[:, 2] > 1.0) & (p_C[:, 2] < 80.0))
        xn = p_C[ids, :2] / p_C[ids, 2:3]
        uv = xn @ K[:2, :2].T + K[:2, 2]
        if noise_rng is not None:
            uv = uv + noise_rng.normal(0.0, pixel_sigma_px, uv.shape)
        ok = (uv[:, 0] >= 2) & (uv[:, 0] <= cam.width - 2) & (uv[:, 1] >= 2) & (
            uv[:, 1] <= cam.height - 2)
        ids, uv = ids[ok], uv[ok]
        xn = (uv - K[:2, 2]) / np.diag(K)[:2]
        return ids.astype(np.int64), uv, xn

    frame = LocalFrame(ORIGIN)
    kf_step = int(round(NS / keyframe_hz))
    gps_step = int(round(NS / gps_hz))
    last = (n - 1) * _DT_NS
    kf_ns = np.arange(0, last + 1, kf_step, dtype=np.int64)
    gps_ns = np.arange(30_000_000, last + 1, gps_step, dtype=np.int64)
    records: list[KeyframeRecord | GpsRecord] = []
    prev: set[int] = set()
    sig = np.asarray(gps_sigma_m, dtype=np.float64)
    for k, tk in enumerate(kf_ns.tolist()):
        ik = tk // _DT_NS
        if k == 0:
            wheel = MeasuredDelta(tk, tk, np.eye(3), np.zeros(3), np.zeros((6, 6)), 0.0)
        else:
            t0 = int(kf_ns[k - 1])
            i0 = t0 // _DT_NS
            wheel = _delta(T_at(i0), T_at(ik), t0, tk, qv, dist[ik] - dist[i0], noise_rng)
        if camera:
            ids, uv, xn = observe(ik)
        else:
            ids, uv, xn = np.zeros(0, np.int64), np.zeros((0, 2)), np.zeros((0, 2))
        cur = set(ids.tolist())
        lost = np.array(sorted(prev - cur), dtype=np.int64)
        prev = cur
        records.append(KeyframeRecord(tk, wheel, ids, uv, xn, lost, camera))
        t_next = int(kf_ns[k + 1]) if k + 1 < len(kf_ns) else last + 1
        for tg in gps_ns[(gps_ns >= tk) & (gps_ns < t_next)].tolist():
            ig = tg // _DT_NS
            Tg = T_at(ig)
            ant = Tg[:3, 3] + Tg[:3, :3] @ p_O_G
            if noise_rng is not None:
                ant = ant + noise_rng.normal(0.0, 1.0, 3) * sig
            lat, lon, alt = frame.to_geodetic(ant)
            fix = GpsFix(int(tg), float(lat), float(lon), float(alt), np.diag(sig**2))
            d = _delta(T_at(ik), Tg, tk, tg, qv, dist[ig] - dist[ik], noise_rng)
            records.append(GpsRecord(fix, tk, d))
    kidx = (kf_ns // _DT_NS).astype(int)
    R_E_O = np.array([rot_z(psi[i]) for i in kidx])
    calib = Calibration(camera=cam if camera else None, R_O_C=R_O_C if camera else None,
                        p_O_C=P_O_C if camera else None, p_O_G=p_O_G)
    md = None
    if mot is Motion.STRAIGHT:
        md = R_E_O[0][:, 0].copy()
    return SyntheticDrive(mot.value, tuple(records), calib, ORIGIN, R_E_O[0].copy(),
                          p[0].copy(), kf_ns, R_E_O, p[kidx].copy(), md, noise,
                          (float(sig[0]), float(sig[1]), float(sig[2])))


# --------------------------------------------------------------------------- the check
class FilterProbe(Protocol):
    """A running filter as the check sees it (see ``gpsvwo.commands.observability.MsckfProbe``).

    The extrinsic's error state must be the 1-DoF active angle (additive) or the right
    perturbation of ``R_E_V`` (3-DoF); the pose's ``(δθ, δp)`` with ``R = R̂ Exp(δθ)``,
    ``p = p̂ + δp`` (the conventions of :mod:`~gpsvwo.observability.naming`).
    """

    def process(self, record: Any) -> None:
        """Feed one record (or event) to the filter."""
        ...

    def add_anchor(self) -> bool:
        """Append the anchor copy of the first pose once the filter has a state.

        Returns:
            Whether the anchor exists (call after every record until it does).
        """
        ...

    def joint_covariance(self) -> FloatArray | None:
        """(6 + D, 6 + D) covariance of (anchor, extrinsic); None before the extrinsic exists."""
        ...

    def prior_covariance(self) -> FloatArray:
        """(6 + D, 6 + D) prior of (first pose, extrinsic) (independent blocks)."""
        ...

    def anchor_mean(self) -> tuple[FloatArray, FloatArray]:
        """``(R_V_O, p_V_O)`` of the first pose (the linearization point of the anchor)."""
        ...

    def extrinsic(self) -> tuple[FloatArray, FloatArray]:
        """The current ``(R_E_V (3, 3), ypr (3,))``."""
        ...


@dataclass(frozen=True, eq=False)
class FilterCheck:
    """The check of one case on a running filter.

    Attributes:
        report: rank, singular values and named nullspace of the information the drive added
            (method ``filter``): over ``(theta_V_O, p_V_O, extrinsic)`` of the first pose with
            V free, over the extrinsic alone (given the anchor) with V anchored.
        information: the information the drive added, in the report's coordinates (before
            the noise floor, see :func:`analyze_filter_covariance`).
        ext_variance_ratio: (D,) posterior / prior marginal variance of each extrinsic
            component (1: nothing learnt; small: learnt).
        ext_sigma_prior_deg: (D,) prior 1-sigma of the extrinsic, deg.
        ext_sigma_post_deg: (D,) posterior 1-sigma, deg.
        null_information_ratio: (k,) posterior / prior information along each unobservable
            direction ``v`` (``vᵀ Λ_post v / vᵀ Λ_prior v``; 1: the direction keeps its prior).
        ext_error_deg: (D,) final estimate minus truth of the extrinsic angles (or rotation
            vector components), deg; NaN when the truth is unknown.
        t_s: (T,) times of the history (keyframes after the extrinsic exists), s.
        ext_sigma_history_deg: (T, D) 1-sigma of the extrinsic over the drive, deg.
        P_prior: (6 + D, 6 + D) prior covariance of (first pose, extrinsic).
        P_post: (6 + D, 6 + D) final covariance of (anchor copy, extrinsic).
    """

    report: ObservabilityReport
    information: FloatArray
    ext_variance_ratio: FloatArray
    ext_sigma_prior_deg: FloatArray
    ext_sigma_post_deg: FloatArray
    null_information_ratio: FloatArray
    ext_error_deg: FloatArray = field(default_factory=lambda: np.full(0, np.nan))
    t_s: FloatArray = field(default_factory=lambda: np.zeros(0))
    ext_sigma_history_deg: FloatArray = field(default_factory=lambda: np.zeros((0, 0)))
    P_prior: FloatArray = field(default_factory=lambda: np.zeros((0, 0)))
    P_post: FloatArray = field(default_factory=lambda: np.zeros((0, 0)))

    def information_ratio_along(self, v: np.ndarray) -> float:
        """Posterior / prior information along ``v`` (6 + D,) of (first pose, extrinsic).

        1 means the drive taught nothing along ``v``; use it with the nullspace of a
        noise-free run to measure the spurious information of a noisy one.
        """
        u = np.asarray(v, dtype=np.float64)
        L0 = _inverse_spd(self.P_prior, "prior")
        L1 = _inverse_spd(self.P_post, "posterior")
        return float(u @ L1 @ u) / float(u @ L0 @ u)

    def summary(self) -> dict[str, Any]:
        """JSON-safe summary: the case, rank, named directions and the variance ratios."""
        r = self.report
        return {
            "parameterization": r.parameterization,
            "anchored": r.anchored,
            "motion": r.motion,
            "lever_arm": r.lever_arm,
            "rank": r.rank,
            "dim": r.dim,
            "nullity": r.nullity,
            "named_directions": list(r.named_directions),
            "block_unobservable": [list(b) for b in r.block_unobservable],
            "singular_values": r.singular_values.tolist(),
            "gap": None if r.gap() == float("inf") else r.gap(),
            "ext_variance_ratio": self.ext_variance_ratio.tolist(),
            "ext_sigma_prior_deg": self.ext_sigma_prior_deg.tolist(),
            "ext_sigma_post_deg": self.ext_sigma_post_deg.tolist(),
            "null_information_ratio": self.null_information_ratio.tolist(),
            "ext_error_deg": [None if not math.isfinite(x) else x
                              for x in self.ext_error_deg.tolist()],
        }


def _inverse_spd(P: FloatArray, what: str) -> FloatArray:
    """Inverse of a symmetric positive-definite matrix, scaled to unit diagonal first."""
    d = np.sqrt(np.diag(P))
    if not np.all(np.isfinite(d)) or np.any(d <= 0):
        raise NumericalError(f"{what}: covariance has a non-positive or non-finite variance")
    S = P / np.outer(d, d)
    try:
        cho = scipy.linalg.cho_factor(0.5 * (S + S.T), lower=True)
    except (np.linalg.LinAlgError, ValueError) as exc:
        raise NumericalError(f"{what}: covariance is not positive definite: {exc}") from exc
    inv = scipy.linalg.cho_solve(cho, np.eye(P.shape[0]))
    out = inv / np.outer(d, d)
    return np.asarray(0.5 * (out + out.T), dtype=np.float64)


def information_added(P_prior: np.ndarray, P_post: np.ndarray) -> FloatArray:
    """The information the measurements added: ``P_post⁻¹ - P_prior⁻¹`` (symmetric).

    Both inverses are taken by Cholesky after scaling to unit diagonal (Jacobi), which keeps
    the precision when the variances span many orders of magnitude (1e6 m² next to 1e-6 rad²).

    Args:
        P_prior: (n, n) prior covariance.
        P_post: (n, n) posterior covariance of the same variables.

    Returns:
        (n, n) information matrix (PSD up to round-off).
    """
    A = np.asarray(P_prior, dtype=np.float64)
    B = np.asarray(P_post, dtype=np.float64)
    if A.shape != B.shape or A.ndim != 2 or A.shape[0] != A.shape[1]:
        raise ConfigError(f"need two square matrices of one shape, got {A.shape}, {B.shape}")
    I = _inverse_spd(B, "posterior") - _inverse_spd(A, "prior")
    return np.asarray(0.5 * (I + I.T), dtype=np.float64)


def _ext_name(par: Parameterization) -> str:
    return "theta_E_V" if par is Parameterization.THREE_DOF else f"{par.value}_E_V"


def analyze_filter_covariance(
    P_prior: np.ndarray,
    P_post: np.ndarray,
    *,
    parameterization: Parameterization | str,
    anchored: bool,
    R_E_V: np.ndarray,
    ypr_E_V: np.ndarray,
    p_O_G: np.ndarray,
    R_V_O0: np.ndarray | None = None,
    p_V_O0: np.ndarray | None = None,
    motion: str = "unknown",
    motion_direction_E: np.ndarray | None = None,
    tol: float = 1e-5,
    details: dict[str, Any] | None = None,
) -> FilterCheck:
    """Analyse the prior and posterior covariance of ``(first pose, extrinsic)`` of a filter.

    Args:
        P_prior: (6 + D, 6 + D) prior of ``(δθ_V_O, δp_V_O)`` of the first pose and the
            extrinsic error (D = 1 active angle, or 3 for a right perturbation of R_E_V).
        P_post: the same block of the posterior at the end of the drive (the anchor copy).
        parameterization: ``yaw``, ``pitch``, ``roll`` or ``3dof``.
        anchored: V anchored (the information about the extrinsic given the first pose is
            analysed) or free (the information about the first pose and the extrinsic).
        R_E_V: (3, 3) extrinsic rotation (linearization point, for naming the directions).
        ypr_E_V: (3,) its angles.
        p_O_G: (3,) lever arm.
        R_V_O0, p_V_O0: the first pose (default: identity, zero; V = O at the start).
        motion: label of the drive.
        motion_direction_E: (3,) direction of a straight drive in E, to tag an axis.
        tol: relative singular-value tolerance (on square roots of eigenvalues). Information
            eigenvalues below ``tol²`` times the largest eigenvalue of the posterior
            information are first set to zero: they are the round-off of the inversions, and
            a relative test on the added information alone would count them as rank when a
            drive teaches nothing at all.
        details: extra facts for the report.

    Returns:
        The :class:`FilterCheck` (no history).
    """
    par = Parameterization(parameterization)
    D = par.dof
    Pp = np.asarray(P_prior, dtype=np.float64)
    Pq = np.asarray(P_post, dtype=np.float64)
    if Pp.shape != (6 + D, 6 + D) or Pq.shape != Pp.shape:
        raise ConfigError(f"need ({6 + D}, {6 + D}) covariances for {par.value}, got "
                          f"{Pp.shape} and {Pq.shape}")
    R0 = np.eye(3) if R_V_O0 is None else np.asarray(R_V_O0, dtype=np.float64)
    p0 = np.zeros(3) if p_V_O0 is None else np.asarray(p_V_O0, dtype=np.float64)
    ext = Block(_ext_name(par), BlockKind.EXT_ROTATION if D == 3 else BlockKind.EXT_ANGLE, D)
    e = slice(6, 6 + D)
    if anchored:
        blocks: tuple[Block, ...] = (ext,)
        info = information_added(Pp[e, e], Pq[e, e])
        L_prior, L_post = _inverse_spd(Pp[e, e], "prior"), _inverse_spd(Pq[e, e], "posterior")
    else:
        blocks = (Block("theta_V_O", BlockKind.ROTATION, 3, R0, pose=0),
                  Block("p_V_O", BlockKind.POSITION, 3, p0, pose=0), ext)
        info = information_added(Pp, Pq)
        L_prior, L_post = _inverse_spd(Pp, "prior"), _inverse_spd(Pq, "posterior")
    # Noise floor: information below tol² of the largest POSTERIOR information is round-off of
    # the two inversions (when a drive teaches nothing, a relative test on I alone would
    # rank its round-off).
    w, V = np.linalg.eigh(info)
    floor = tol**2 * float(np.max(np.linalg.eigvalsh(L_post)))
    info_used = (V * np.where(w > floor, w, 0.0)) @ V.T
    info_used = 0.5 * (info_used + info_used.T)
    md = None if motion_direction_E is None else np.asarray(motion_direction_E, np.float64)
    layout = TangentLayout(blocks=blocks, parameterization=par,
                           R_E_V=np.asarray(R_E_V, dtype=np.float64),
                           ypr_E_V=np.asarray(ypr_E_V, dtype=np.float64),
                           p_O_G=np.asarray(p_O_G, dtype=np.float64), p_O_C=None,
                           motion_direction_E=md)
    det = {"analysed": ("information about the extrinsic given the anchored first pose"
                        if anchored else
                        "information about the first pose (anchor copy) and the extrinsic")}
    det["information floor"] = f"{floor:.3g} (tol² × largest posterior information)"
    det.update(details or {})
    lever = bool(np.linalg.norm(np.asarray(p_O_G)) > 0)
    report = analyze_matrix(info_used, [(b.name, b.dim) for b in blocks], tol, kind="information",
                            layout=layout, parameterization=par.value, lever_arm=lever,
                            motion=motion, anchored=anchored, method="filter", details=det)
    N = report.nullspace
    ratio = np.array([float(v @ L_post @ v) / float(v @ L_prior @ v) for v in N])
    var_ratio = np.diag(Pq)[e] / np.diag(Pp)[e]
    s_prior = np.degrees(np.sqrt(np.diag(Pp)[e]))
    s_post = np.degrees(np.sqrt(np.clip(np.diag(Pq)[e], 0.0, None)))
    return FilterCheck(report=report, information=info, ext_variance_ratio=var_ratio,
                       ext_sigma_prior_deg=s_prior, ext_sigma_post_deg=s_post,
                       null_information_ratio=ratio, P_prior=Pp.copy(), P_post=Pq.copy())


def _stamp_s(record: Any) -> float | None:
    if hasattr(record, "stamp_ns"):  # keyframes only (GPS records carry fix.stamp_ns)
        return float(record.stamp_ns) / NS
    return None


def run_filter_check(
    probe: FilterProbe,
    records: Iterable[Any],
    *,
    parameterization: Parameterization | str,
    anchored: bool,
    p_O_G: np.ndarray,
    motion: str = "unknown",
    motion_direction_E: np.ndarray | None = None,
    truth_ypr_E_V: Sequence[float] | None = None,
    tol: float = 1e-5,
    details: dict[str, Any] | None = None,
) -> FilterCheck:
    """Run a filter over a drive with the anchor copy and analyse what the drive taught it.

    Feeds every record to ``probe``, appends the anchor copy as soon as the filter has a
    state, records the extrinsic's sigma at every keyframe, then calls
    :func:`analyze_filter_covariance` on the prior and the final joint covariance.

    Args:
        probe: the running filter (e.g. ``gpsvwo.commands.observability.MsckfProbe``).
        records: the drive's records (or events) in time order.
        parameterization: the filter's extrinsic parameterization.
        anchored: whether the probe's prior anchors V.
        p_O_G: (3,) the lever arm of the drive.
        motion: label of the drive.
        motion_direction_E: (3,) direction of a straight drive in E.
        truth_ypr_E_V: true extrinsic angles (for the final error), if known.
        tol: relative singular-value tolerance.
        details: extra facts for the report.

    Returns:
        The :class:`FilterCheck`.

    Raises:
        NumericalError: the filter never created the extrinsic or its covariance is not PD.
    """
    par = Parameterization(parameterization)
    D = par.dof
    has_anchor = False
    t0: float | None = None
    ts: list[float] = []
    hist: list[FloatArray] = []
    for rec in records:
        probe.process(rec)
        if not has_anchor:
            has_anchor = probe.add_anchor()
        ts_rec = _stamp_s(rec)
        if t0 is None and ts_rec is not None:
            t0 = ts_rec
        if ts_rec is not None and has_anchor:
            P = probe.joint_covariance()
            if P is not None:
                ts.append(ts_rec - (t0 or 0.0))
                hist.append(np.degrees(np.sqrt(np.clip(np.diag(P)[6:6 + D], 0.0, None))))
    P_post = probe.joint_covariance()
    if not has_anchor or P_post is None:
        raise NumericalError("the filter never initialized its extrinsic: nothing to check")
    R_E_V, ypr = probe.extrinsic()
    R0, p0 = probe.anchor_mean()
    check = analyze_filter_covariance(probe.prior_covariance(), P_post, parameterization=par,
                                      anchored=anchored, R_E_V=R_E_V, ypr_E_V=ypr,
                                      p_O_G=p_O_G, R_V_O0=R0, p_V_O0=p0, motion=motion,
                                      motion_direction_E=motion_direction_E, tol=tol,
                                      details=details)
    err = np.full(D, np.nan)
    if truth_ypr_E_V is not None:
        y_true = np.asarray(truth_ypr_E_V, dtype=np.float64)
        if par is Parameterization.THREE_DOF:
            err = np.degrees(so3_log(rot_from_ypr(*y_true).T @ R_E_V))
        else:
            i = par.angle_index
            err = np.degrees([(ypr[i] - y_true[i] + np.pi) % (2 * np.pi) - np.pi])
    return FilterCheck(report=check.report, information=check.information,
                       ext_variance_ratio=check.ext_variance_ratio,
                       ext_sigma_prior_deg=check.ext_sigma_prior_deg,
                       ext_sigma_post_deg=check.ext_sigma_post_deg,
                       null_information_ratio=check.null_information_ratio,
                       ext_error_deg=np.asarray(err, dtype=np.float64), t_s=np.array(ts),
                       ext_sigma_history_deg=np.array(hist).reshape(-1, D),
                       P_prior=check.P_prior, P_post=check.P_post)
