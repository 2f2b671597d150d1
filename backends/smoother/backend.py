"""The GTSAM fixed-lag smoother back-end: keyframe poses, wheel/visual/GPS factors, online yaw."""

from __future__ import annotations

import logging
import math
import time
from collections import Counter, deque
from dataclasses import dataclass
from typing import Any

import gtsam
import numpy as np
from numpy.typing import NDArray

from gpsvwo.backends.common.gps_init import (
    GpsAligner,
    GpsAlignment,
    Realignment,
    SigmaWindow,
    nonlinear_regime,
    realign_extrinsic,
)
from gpsvwo.backends.common.truth import checked_initial_extrinsic
from gpsvwo.backends.config import GPS_BIAS_CAP_BY_FIX, RECOVERY_REALIGN
from gpsvwo.backends.smoother.config import (
    BATCH_MAX_ITERATIONS,
    CARRY_P_E_V,
    DIVERGENCE_SIGMA_M,
    EXTRA_ITERATIONS,
    FACTORIZATION,
    HOLD_GPS_POSES,
    HOLD_MAX_POSES,
    MAX_RECOVERIES,
    RELINEARIZE_SKIP,
    RELINEARIZE_THRESHOLD,
    REVISE_SLIP_DELTAS,
    SMART_RANK_TOLERANCE,
    SMART_REFINE,
    WHEEL_COV_FLOOR,
    WHEEL_COV_SCALE,
    SmootherConfig,
)
from gpsvwo.backends.smoother.factors import (
    antenna_in_keyframe,
    floor_covariance,
    gm_bias_factor,
    gm_discretization,
    gps_fixed_bias_factor,
    gps_fixed_factor,
    gps_yaw_bias_factor,
    gps_yaw_error,
    gps_yaw_factor,
    pose_in_E,
    robust_noise,
    rot_pr,
    wrap_angle,
    yaw_second_order_cov,
    yaw_sigma_of_rotation_cov,
    yaw_translation_cov,
)
from gpsvwo.errors import AlignmentError, ConfigError
from gpsvwo.frontend.events import FrontendEvent, GpsEvent, KeyframeEvent, WheelDelta
from gpsvwo.geodesy import GeodeticPoint, LocalFrame
from gpsvwo.geometry import rot_from_ypr, so3_exp, ypr_from_rot
from gpsvwo.types import Calibration, Estimate, EstimateStatus, GpsFix

F64 = NDArray[np.float64]

__all__ = ["ExtrinsicSample", "SmootherBackend"]

log = logging.getLogger("gpsvwo.smoother")

YAW_KEY = gtsam.symbol("e", 0)
"""Key of the extrinsic yaw (a 1-D ``Vector`` value)."""


def pose_key(i: int) -> int:
    """Key of the i-th keyframe's ``Pose3`` (O in V)."""
    return int(gtsam.symbol("x", i))


def bias_key(j: int) -> int:
    """Key of the GPS bias ``b_E_G`` (``Point3``, in E) at the j-th fused fix."""
    return int(gtsam.symbol("b", j))


_B = ord("b")


def is_bias_key(k: int) -> bool:
    """Whether ``k`` is a GPS bias key."""
    return bool(gtsam.Symbol(int(k)).chr() == _B)


@dataclass(frozen=True)
class ExtrinsicSample:
    """The extrinsic ``R_E_V`` at one keyframe (angles of eq. 7; sigma NaN when not estimated).

    Attributes:
        stamp_ns: keyframe stamp, ns.
        yaw_rad: yaw, rad.
        pitch_rad: pitch, rad.
        roll_rad: roll, rad.
        yaw_sigma_rad: 1-sigma of the yaw, rad.
        pitch_sigma_rad: 1-sigma of the pitch, rad (NaN: held fixed).
        roll_sigma_rad: 1-sigma of the roll, rad (NaN: held fixed).
    """

    stamp_ns: int
    yaw_rad: float
    pitch_rad: float
    roll_rad: float
    yaw_sigma_rad: float
    pitch_sigma_rad: float
    roll_sigma_rad: float


class _Extrinsic:
    """The V→E extrinsic after the initialization: yaw (variable or constant), the rest fixed."""

    def __init__(self, yaw: float, pitch: float, roll: float, p_E_V: F64, estimated: bool,
                 yaw_sigma: float, offset: bool = False) -> None:
        self.pitch = pitch
        self.roll = roll
        self.p_E_V = p_E_V                          # the current estimate: base + δt
        self.p_E_V_base = p_E_V.copy()              # the factors' constant (carry_p_E_V)
        self.offset = offset                        # δt is part of the variable e0
        self.estimated = estimated
        self.yaw_sigma = yaw_sigma
        self.R_pr = rot_pr(pitch, roll)             # constant: Ry(pitch) Rx(roll)
        self.yaw = yaw

    @property
    def dim(self) -> int:
        """Dimension of the variable ``e0``: 1 (yaw) or 4 (yaw, δt)."""
        return 4 if self.offset else 1

    def value(self) -> F64:
        """The value of ``e0``: ``(yaw)`` or ``(yaw, δt)``."""
        if self.offset:
            return np.concatenate([[self.yaw], self.p_E_V - self.p_E_V_base])
        return np.array([self.yaw])

    def set_value(self, x: F64) -> None:
        """Read ``e0`` back: the yaw, and ``p_E_V = base + δt``."""
        self.yaw = float(x[0])
        if self.offset:
            self.p_E_V = self.p_E_V_base + np.asarray(x[1:4], dtype=np.float64)

    def nominal_cov(self) -> F64:
        """A stand-in covariance of ``e0`` when no marginal is at hand: the yaw's sigma, and
        1 m for each offset axis."""
        return np.diag([self.yaw_sigma**2] + [1.0] * (self.dim - 1))

    def rebase(self, p_E_V: F64) -> None:
        """A new constant ``p_E_V`` (a re-alignment): ``δt`` restarts at 0."""
        self.p_E_V = np.asarray(p_E_V, dtype=np.float64).copy()
        self.p_E_V_base = self.p_E_V.copy()

    @property
    def yaw(self) -> float:
        """The yaw, rad (not wrapped)."""
        return self._yaw

    @yaw.setter
    def yaw(self, value: float) -> None:
        self._yaw = float(value)
        c, s = math.cos(value), math.sin(value)
        self.R_E_V: F64 = np.array(((c, -s, 0.0), (s, c, 0.0), (0.0, 0.0, 1.0))) @ self.R_pr


@dataclass
class _Track:
    """Observations of one feature track: keyframe stamps and undistorted pixels."""

    stamps: list[int]
    uv: list[F64]


def _ms_stats(v: list[float]) -> dict[str, float]:
    if not v:
        return {"n": 0, "mean": float("nan"), "median": float("nan"), "p99": float("nan")}
    a = np.asarray(v)
    return {"n": int(a.size), "mean": float(a.mean()), "median": float(np.median(a)),
            "p99": float(np.percentile(a, 99))}


def _factor_keys(f: Any) -> list[int]:
    return [int(k) for k in f.keys()]


def _delta_pose(d: WheelDelta) -> Any:
    """``d``'s motion ``T_O0_O1`` as a ``gtsam.Pose3``."""
    return gtsam.Pose3(gtsam.Rot3(d.R_O0_O1), np.asarray(d.p_O0_O1, dtype=np.float64))


class SmootherBackend:
    """GTSAM fixed-lag smoother GPS-VWO: implements :class:`gpsvwo.backends.base.Backend`.

    Variables: a ``Pose3`` of O in V per keyframe and, for ``gps-vwo``, the extrinsic yaw.
    Factors: the wheel deltas (``BetweenFactorPose3``), smart projection factors per feature
    track, GPS fixes (a ``CustomFactor`` on pose and yaw, or the built-in ``GPSFactorArm``
    with a constant yaw) and a prior on the first pose (V's anchor). See docs/smoother.md.

    Args:
        calibration: sensors (camera intrinsics and ``R_O_C``/``p_O_C`` enable the visual
            factors; ``p_O_G`` is the GPS lever arm).
        config: tuning (defaults: ``gps-vwo``, iSAM2 with QR, a 1.1 s lag).
        origin: origin of E; None = the first GPS fix.
        initial_extrinsic: the TRUE ``(R_E_V (3, 3), p_E_V (3,))`` in that E, needed by the
            ``init_*_error_deg`` experiments (paper Sec. V-A); ignored otherwise.

    Raises:
        ConfigError: a perturbed start without ``initial_extrinsic``, or a bad one.
    """

    def __init__(self, calibration: Calibration, config: SmootherConfig | None = None, *,
                 origin: GeodeticPoint | None = None,
                 initial_extrinsic: tuple[F64, F64] | None = None) -> None:
        self.config = cfg = config if config is not None else SmootherConfig()
        if not isinstance(cfg, SmootherConfig):
            raise ConfigError(
                f"smoother: config must be a SmootherConfig, got {type(cfg).__name__}")
        self.calibration = calibration
        self._truth = checked_initial_extrinsic("smoother", cfg.init.perturbed_start,
                                                initial_extrinsic)
        cam = calibration.camera
        self._camera_on = (cam is not None and calibration.R_O_C is not None
                           and calibration.p_O_C is not None)
        self._K_np = np.eye(3)
        self._K: Any = None
        self._T_O_C: Any = None
        self._smart_params: Any = None
        self._pixel_noise: Any = None
        if self._camera_on:
            assert cam is not None and calibration.R_O_C is not None
            K = np.asarray(cam.K, dtype=np.float64)
            self._K_np = K
            # undistorted pixels u = K (x/z, y/z, 1): the pinhole Cal3_S2 of the camera's K
            self._K = gtsam.Cal3_S2(float(K[0, 0]), float(K[1, 1]), float(K[0, 1]),
                                    float(K[0, 2]), float(K[1, 2]))
            self._T_O_C = gtsam.Pose3(gtsam.Rot3(np.asarray(calibration.R_O_C)),
                                      np.asarray(calibration.p_O_C, dtype=np.float64))
            sp = gtsam.SmartProjectionParams(gtsam.LinearizationMode.JACOBIAN_SVD,
                                             gtsam.DegeneracyMode.ZERO_ON_DEGENERACY)
            sp.setRankTolerance(SMART_RANK_TOLERANCE)
            sp.setLandmarkDistanceThreshold(cfg.visual.max_depth_m)
            sp.setDynamicOutlierRejectionThreshold(cfg.smart_outlier_px)
            sp.setEnableEPI(SMART_REFINE)
            self._smart_params = sp
            self._pixel_noise = gtsam.noiseModel.Isotropic.Sigma(2, cfg.visual.pixel_sigma_px)
        self._p_O_G = np.asarray(calibration.p_O_G, dtype=np.float64)
        self._frame = LocalFrame(origin) if origin is not None else None
        # the shared initializer's covariance with the same GM bias as the MSCKF's
        bias_on = cfg.bias_enabled
        self._aligner = GpsAligner(cfg.init.min_fixes, cfg.init.min_distance_m,
                                   cfg.init.alignment, cfg.init.max_tilt_sigma_deg,
                                   cfg.init.tilt_sigma_deg,
                                   bias_sigma_m=cfg.gps.bias.sigma if bias_on else None,
                                   bias_tau_s=cfg.gps.bias.tau_s if bias_on else None,
                                   bias_cap_by_fix=GPS_BIAS_CAP_BY_FIX,
                                   bias_cap_window_s=cfg.gps.bias.cap_window_s,
                                   max_yaw_sigma_deg=cfg.init.max_yaw_sigma_deg,
                                   max_distance_m=cfg.init.max_distance_m)
        if cfg.gps.chi2_prob < 1.0:
            from scipy.stats import chi2

            self._gate = float(chi2.ppf(cfg.gps.chi2_prob, 3))
        else:
            self._gate = math.inf
        if cfg.gps.nonlinear_chi2_prob < 1.0:
            from scipy.stats import chi2

            self._gate_nonlinear = float(chi2.ppf(cfg.gps.nonlinear_chi2_prob, 3))
        else:
            self._gate_nonlinear = math.inf
        self._smoother: Any = self._new_smoother()
        self._t0_ns: int | None = None
        self._alive: dict[int, int] = {}          # stamp_ns -> pose key, in the smoother
        self._key_t: dict[int, float] = {}        # pose key -> its smoother timestamp, s
        self._held: dict[int, int] = {}           # pose key -> stamp_ns, held (converging)
        self._next_index = 0
        self._latest: tuple[int, int] | None = None   # (stamp_ns, key)
        self._pose: Any = None                    # gtsam.Pose3 of the newest keyframe
        self._cov = np.eye(6) * 1e-12             # joint marginal of (ξ, δyaw): 6 or 7
        self._ext: _Extrinsic | None = None
        self._pending_graph = gtsam.NonlinearFactorGraph()
        self._pending_values = gtsam.Values()
        self._tracks: dict[int, _Track] = {}
        self._last_dt_ns = 100_000_000
        self._estimate: Estimate | None = None
        self._history: list[ExtrinsicSample] = []
        self._init_info: dict[str, Any] | None = None
        self._init_stamp: int | None = None
        self._last_gps_ok: int | None = None
        self._degraded_now = False
        self._dead_reckoning = False
        self._yaw_step = 0.0
        self._yaw_sigmas: deque[tuple[float, float]] = deque()   # (t_s, sigma) at keyframes
        self._yaw_stalled = False
        self._yaw_in_graph = False
        self._c: Counter[str] = Counter()
        self._failures: Counter[str] = Counter()
        self._logged: set[str] = set()
        self._gps_nis: list[float] = []
        self._t_kf: list[float] = []
        self._t_update: list[float] = []
        self._t_marg: list[float] = []
        self._t_gps: list[float] = []
        # GPS bias (gps_bias_tau_s > 0): a Point3 per fused fix, chained by GM factors
        self._bias_on = cfg.models_gps_bias
        self._bias_sigma_cfg = np.asarray(cfg.gps.bias.sigma, dtype=np.float64)
        self._bias_sigma = self._bias_sigma_cfg.copy()   # at the newest fix (capped)
        self._fix_sigmas = SigmaWindow(cfg.gps.bias.cap_window_s)   # reports in the cap window
        self._bias_next = 0
        self._bias_key: int | None = None          # newest bias (pending or in the smoother)
        self._bias_stamp: int | None = None        # its fix's stamp, ns
        self._bias_value = np.zeros(3)             # its mean (a prediction while pending)
        self._bias_cov_pred = np.diag(self._bias_sigma**2)   # its marginal (approx.)
        self._bias_sm_mean = np.zeros(3)
        self._bias_sm_stamp: int | None = None
        self._bias_sm_key: int | None = None       # newest bias inside the smoother
        self._bias_phi_acc = 1.0                   # b_newest ≈ φ_acc b_sm + w, Var(w) = Q_acc
        self._bias_Q_acc = np.zeros(3)
        self._bias_pending: list[int] = []
        self._bias_held: dict[int, int] = {}       # bias key -> its held pose key
        self._bias_norms: list[float] = []
        self._cov_full = self._cov                 # (pose, yaw, smoother's bias) marginal
        # divergence guards
        self._streak_n = 0
        self._streak_t0: int | None = None
        self._reanchor: str | None = None
        self._div: Counter[str] = Counter()
        self._streak_pairs: list[tuple[int, F64, F64, F64]] = []  # (stamp, p_V_G, z_E, sigma)
        self._realign_sigma: float | None = None   # yaw sigma of a re-alignment in progress
        self._realigns: list[dict[str, Any]] = []
        self._recovered_at: int | None = None
        self._wheel_degraded = False
        # the wheel factor of each keyframe interval in the smoother (revisable on a late
        # slip): t1 stamp -> (t0 stamp, factor slot, key0, key1, measured); the slots of the
        # newest direct update (None after a reset)
        self._wheel_factors: dict[int, tuple[int, int, int, int, Any]] = {}
        self._new_slots: list[int] | None = None

    # ------------------------------------------------------------------ protocol
    def process(self, event: FrontendEvent) -> Estimate | None:
        """Consume one event; a keyframe returns the new estimate, a GPS fix returns None."""
        if isinstance(event, KeyframeEvent):
            return self._on_keyframe(event)
        if isinstance(event, GpsEvent):
            t0 = time.perf_counter()
            self._on_gps(event)
            self._t_gps.append(1e3 * (time.perf_counter() - t0))
            return None
        raise TypeError(f"smoother: unknown event type {type(event).__name__}")

    def estimate(self) -> Estimate | None:
        """The estimate at the latest keyframe (None before the first)."""
        return self._estimate

    def diagnostics(self) -> dict[str, Any]:
        """Counters, failures, recoveries and timings (JSON-serializable)."""
        c = self._c
        return {
            "keyframes": c["keyframes"],
            "smoother": self.config.smoother,
            "lag_s": self.config.lag_s,
            "poses_held_max": self._c["held_max"],
            "poses_in_window": len(self._alive),
            "smart_factors": c["smart_factors"],
            "smart_observations": c["smart_observations"],
            "tracks_too_short": c["tracks_too_short"],
            "tracks_dropped_cap": c["tracks_dropped_cap"],
            "gps_fixes": c["gps_fixes"],
            "gps_used": c["gps_used"],
            "gps_rejected": c["gps_rejected"],
            "gps_used_for_init": c["gps_init"],
            "gps_ungated": c["gps_ungated"],
            "gps_not_fused": c["gps_not_fused"],
            "gps_before_first_keyframe": c["gps_before_first_keyframe"],
            "gps_unplaceable": c["gps_unplaceable"],
            "gps_covariance_from_config": c["gps_cov_config"],
            "gps_nis_mean": float(np.mean(self._gps_nis)) if self._gps_nis else float("nan"),
            "extra_iterations": c["extra_iterations"],
            "yaw_sigma_stalls": c["yaw_sigma_stalls"],
            "orphan_keys_guarded": c["orphan_keys_guarded"],
            "failures": dict(self._failures),
            "recoveries": c["recoveries"],
            "divergence_recoveries": dict(self._div),
            "divergence_realignments": list(self._realigns),
            "wheel_slip_keyframes": c["wheel_slip_keyframes"],
            "wheel_factors_revised": c["wheel_factors_revised"],
            "wheel_revisions_missed": c["wheel_revisions_missed"],
            "wheel_degraded_keyframes": c["wheel_degraded_keyframes"],
            "gps_bias": self._bias_diagnostics(),
            "dead_reckoning_keyframes": c["dead_reckoning"],
            "marginal_failures": c["marginal_failures"],
            "init": self._init_info,
            "p_E_V_offset": self._offset_diagnostics(),
            "warnings": {k: c[k] for k in ("wheel_gap", "keyframe_out_of_order",
                                           "alignment_failed", "alignment_deferred") if c[k]},
            "timing_ms": {"keyframe": _ms_stats(self._t_kf),
                          "smoother_update": _ms_stats(self._t_update),
                          "marginal_covariance": _ms_stats(self._t_marg),
                          "gps_event": _ms_stats(self._t_gps)},
        }

    def _offset_diagnostics(self) -> dict[str, Any] | None:
        """The carried ``p_E_V`` offset ``δt`` (``carry_p_E_V``), or None when not carried."""
        ext = self._ext
        if ext is None or not ext.offset:
            return None
        sig = (np.sqrt(np.clip(np.diag(self._cov[7:10, 7:10]), 0.0, None)).tolist()
               if self._cov.shape[0] == 10 else None)
        return {"final_m": (ext.p_E_V - ext.p_E_V_base).tolist(), "final_sigma_m": sig}

    def _bias_diagnostics(self) -> dict[str, Any]:
        cfg = self.config
        out: dict[str, Any] = {"enabled": self._bias_on,
                               "sigma_h_m": cfg.gps.bias.sigma_h_m,
                               "sigma_v_m": cfg.gps.bias.sigma_v_m,
                               "tau_s": cfg.gps.bias.tau_s}
        if self._bias_on:
            n = np.asarray(self._bias_norms)
            out.update({"variables": self._bias_next,
                        "final_m": [float(x) for x in self._bias_value],
                        "final_sigma_m": np.sqrt(np.maximum(np.diag(self._bias_cov_pred),
                                                            0.0)).tolist(),
                        "norm_mean_m": float(n.mean()) if n.size else float("nan"),
                        "norm_max_m": float(n.max()) if n.size else float("nan")})
        return out

    def gps_bias(self) -> tuple[F64, F64] | None:
        """The newest GPS bias ``b_E_G`` (3,) m and its (3, 3) covariance, or None."""
        if not self._bias_on or self._bias_key is None:
            return None
        return self._bias_value.copy(), self._bias_cov_pred.copy()

    # ------------------------------------------------------------------ accessors
    @property
    def initialized(self) -> bool:
        """Whether the V→E extrinsic has been initialized."""
        return self._ext is not None

    @property
    def smoother(self) -> Any:
        """The GTSAM smoother (read it; never update it from outside)."""
        return self._smoother

    def current_extrinsic(self) -> tuple[F64, F64] | None:
        """The current ``(R_E_V (3, 3), p_E_V (3,))``, or None before the initialization."""
        if self._ext is None:
            return None
        return self._ext.R_E_V.copy(), self._ext.p_E_V.copy()

    def extrinsic_history(self) -> list[ExtrinsicSample]:
        """The extrinsic at every keyframe since the initialization."""
        return list(self._history)

    def pose_covariance(self) -> F64:
        """(6, 6), (7, 7) or (10, 10) joint marginal covariance of the newest pose ``ξ`` (and
        ``e0``: the yaw, and with ``carry_p_E_V`` the ``p_E_V`` offset)."""
        return self._cov.copy()

    # ------------------------------------------------------------------ smoother
    def _new_smoother(self) -> Any:
        cfg = self.config
        if cfg.smoother == "batch":
            lm = gtsam.LevenbergMarquardtParams()
            lm.setMaxIterations(BATCH_MAX_ITERATIONS)
            lm.setLinearSolverType("MULTIFRONTAL_QR" if FACTORIZATION == "QR"
                                   else "MULTIFRONTAL_CHOLESKY")
            return gtsam.BatchFixedLagSmoother(cfg.lag_s, lm)
        p = gtsam.ISAM2Params()
        p.setFactorization(FACTORIZATION)
        p.setRelinearizeThreshold(RELINEARIZE_THRESHOLD)
        p.relinearizeSkip = RELINEARIZE_SKIP
        p.findUnusedFactorSlots = True            # the marginalized factors' slots are reused
        return gtsam.IncrementalFixedLagSmoother(cfg.lag_s, p)

    def _converging(self) -> bool:
        """Whether the yaw is estimated and not converged: a large sigma, or still moving."""
        ext = self._ext
        cfg = self.config
        return (ext is not None and ext.estimated
                and ((ext.yaw_sigma > math.radians(cfg.converged_yaw_sigma_deg)
                      and not self._yaw_stalled)
                     or self._yaw_step > math.radians(cfg.converged_yaw_step_deg)))

    def _track_yaw_sigma(self, t_s: float) -> None:
        """Whether the yaw sigma has levelled off (``converged_yaw_stall_s``); at a keyframe."""
        ext = self._ext
        cfg = self.config
        if ext is None or not ext.estimated or cfg.converged_yaw_stall_s <= 0:
            return
        h = self._yaw_sigmas
        s = float(ext.yaw_sigma)
        if h and s > 1.01 * h[-1][1]:
            h.clear()                              # a re-anchor or recovery: start again
        h.append((t_s, s))
        while len(h) > 1 and h[1][0] <= t_s - cfg.converged_yaw_stall_s:
            h.popleft()
        t_old, s_old = h[0]
        stalled = (t_old <= t_s - cfg.converged_yaw_stall_s
                   and s >= (1.0 - cfg.converged_yaw_stall_ratio) * s_old)
        if stalled and not self._yaw_stalled and s > math.radians(cfg.converged_yaw_sigma_deg):
            self._c["yaw_sigma_stalls"] += 1
        self._yaw_stalled = stalled

    def _iterate(self, yaw0: float) -> None:
        """Extra iSAM2 iterations (relinearize, one Gauss-Newton step) while the yaw moves."""
        prev = yaw0
        for _ in range(EXTRA_ITERATIONS):
            try:
                self._smoother.update()
                self._c["extra_iterations"] += 1
                y = float(self._smoother.calculateEstimateVector(YAW_KEY)[0])
            except Exception as exc:  # noqa: BLE001
                self._failure("iteration", exc)
                return
            if abs(y - prev) < math.radians(0.01):
                return
            prev = y

    def _hold(self, t_s: float, stamps: dict[int, float]) -> None:
        """Refresh the held GPS keyframes while the yaw converges; release them after."""
        if not self._held:
            return
        if not self._converging():
            self._held.clear()                    # marginalized one lag later
            self._bias_held.clear()
            return
        for k in self._held:
            stamps[k] = t_s
        for b in self._bias_held:
            stamps[b] = t_s

    def _t(self, stamp_ns: int) -> float:
        assert self._t0_ns is not None
        return (stamp_ns - self._t0_ns) * 1e-9

    def _failure(self, where: str, exc: BaseException) -> None:
        kind = f"{where}:{type(exc).__name__}"
        self._failures[kind] += 1
        if kind not in self._logged:
            self._logged.add(kind)
            msg = " ".join(str(exc).split())[:200]
            log.warning("smoother: %s failed (%s: %s); recovering (logged once)", where,
                        type(exc).__name__, msg)

    def _guard_orphans(self, graph: Any, values: Any) -> None:
        """Give every new value without a factor a weak prior (a key without a factor)."""
        missing = {int(k) for k in values.keys()}
        for i in range(graph.size()):
            if not missing:
                return
            f = graph.at(i)
            if f is not None:
                missing.difference_update(_factor_keys(f))
        for k in sorted(missing):
            self._c["orphan_keys_guarded"] += 1
            if int(k) == YAW_KEY:
                x = values.atVector(k)
                graph.add(gtsam.PriorFactorVector(
                    k, x, gtsam.noiseModel.Isotropic.Sigma(len(x), math.pi)))
            elif is_bias_key(k):
                graph.add(gtsam.PriorFactorPoint3(
                    k, values.atPoint3(k), gtsam.noiseModel.Isotropic.Sigma(3, 1e3)))
            else:
                graph.add(gtsam.PriorFactorPose3(
                    k, values.atPose3(k), gtsam.noiseModel.Isotropic.Sigma(6, 1e3)))

    def _update(self, graph: Any, values: Any, stamps: dict[int, float],
                remove: list[int] | None = None) -> bool:
        """One smoother update; on a GTSAM failure, reset from the last estimate and retry.

        Args:
            remove: slots of the smoother's factors to remove in the same update (revised
                wheel factors).

        Returns:
            True when the graph is updated (possibly after a reset), False when the
            keyframe could only be dead-reckoned.
        """
        self._guard_orphans(graph, values)
        self._new_slots = None
        try:
            self._smoother.update(graph, values, stamps, remove or [])
            if self.config.smoother == "incremental":
                self._new_slots = [int(i) for i in
                                   self._smoother.getISAM2Result().getNewFactorsIndices()]
            return True
        except Exception as exc:  # noqa: BLE001 - gtsam raises RuntimeError/IndexError/...
            self._failure("update", exc)
        return self._recover(graph, values, stamps)

    def _recover(self, graph: Any, values: Any, stamps: dict[int, float], *,
                 loosen: bool = False, drop_gps: bool = False) -> bool:
        """Reset the smoother around the newest estimate and re-add what still fits.

        The previous keyframe's pose, the yaw and the GPS bias get priors from their last
        marginals (inflated 4× in variance); the new factors whose keys are among them and
        the new keys are re-added; the visual factors reaching further back are dropped.

        Args:
            loosen: a divergence re-anchor: the pose's position sigma is raised to at least
                ``recovery_pose_sigma_m``, the yaw's to ``recovery_yaw_sigma_deg`` and the
                bias goes back to its stationary sigma.
            drop_gps: leave out this update's GPS factors and new bias variables (a blow-up:
                they are the likely cause).
        """
        cfg = self.config
        if not loosen and self._c["recoveries"] >= MAX_RECOVERIES:
            return self._give_up()
        self._c["recoveries"] += 1
        self._degraded_now = True
        if drop_gps:
            g0 = gtsam.NonlinearFactorGraph()
            for i in range(graph.size()):
                f = graph.at(i)
                if f is None or isinstance(f, gtsam.CustomFactor | gtsam.GPSFactorArm) \
                        or any(is_bias_key(k) for k in _factor_keys(f)):
                    continue
                g0.add(f)
            v0 = gtsam.Values()
            for k in values.keys():
                if not is_bias_key(k):
                    self._copy_value(values, v0, int(k))
            graph, values = g0, v0
            self._bias_pending = []
            if self._bias_key != self._bias_sm_key:
                self._bias_key = self._bias_sm_key
                self._bias_stamp = self._bias_sm_stamp if self._bias_sm_key is not None else None
                self._bias_value = self._bias_sm_mean.copy()
                self._bias_cov_pred = self._bias_sm_cov()
            self._bias_phi_acc, self._bias_Q_acc = 1.0, np.zeros(3)
        new_keys = {int(k) for k in values.keys()}
        self._wheel_factors.clear()               # a new smoother: no slot is valid
        self._new_slots = None
        for attempt in (0, 1):
            self._smoother = self._new_smoother()
            g = gtsam.NonlinearFactorGraph()
            v = gtsam.Values()
            ts: dict[int, float] = {}
            keep = set(new_keys)
            anchor: tuple[int, int] | None = None
            if attempt == 0 and self._latest is not None and self._pose is not None \
                    and self._latest[1] not in new_keys:
                anchor = self._latest
                keep.add(anchor[1])
                v.insert(anchor[1], self._pose)
                C = 4.0 * self._cov[:6, :6]
                if loosen:
                    C = self._loosened_pose_cov(C)
                C = floor_covariance(C, 1e-10)
                g.add(gtsam.PriorFactorPose3(anchor[1], self._pose,
                                             gtsam.noiseModel.Gaussian.Covariance(C)))
                ts[anchor[1]] = self._t(anchor[0])
            ext = self._ext
            if ext is not None and ext.estimated:
                keep.add(YAW_KEY)
                if YAW_KEY not in new_keys:
                    v.insert(YAW_KEY, ext.value())
                    s = max(2.0 * ext.yaw_sigma, 1e-4)
                    if loosen and self._realign_sigma is not None:
                        s = self._realign_sigma
                    elif loosen:
                        s = max(s, math.radians(cfg.recovery.yaw_sigma_deg))
                    if loosen:
                        ext.yaw_sigma = s
                        g.add(self._ext_prior(s, cfg.recovery_pose_sigma_m))
                    else:
                        g.add(self._ext_prior())
            b = self._bias_sm_key
            if self._bias_on and b is not None and b not in new_keys:
                keep.add(b)
                v.insertPoint3(b, self._bias_sm_value())
                Cb = (np.diag(self._bias_sigma**2) if loosen
                      else floor_covariance(4.0 * self._bias_sm_cov(), 1e-8))
                g.add(gtsam.PriorFactorPoint3(b, self._bias_sm_value(),
                                              gtsam.noiseModel.Gaussian.Covariance(Cb)))
                ts[b] = stamps.get(b, max(stamps.values()) if stamps else 0.0)
            for i in range(graph.size()):
                f = graph.at(i)
                if f is not None and set(_factor_keys(f)) <= keep:
                    g.add(f)
            for k in new_keys:
                if values.exists(k):
                    self._copy_value(values, v, k)
            if attempt == 1 or anchor is None:
                # no anchor: the new poses get a prior at their prediction
                for k in new_keys:
                    if int(k) != YAW_KEY and not is_bias_key(k):
                        C = 4.0 * self._cov[:6, :6]
                        if loosen:
                            C = self._loosened_pose_cov(C)
                        C = floor_covariance(C, 1e-8)
                        g.add(gtsam.PriorFactorPose3(k, values.atPose3(k),
                                                     gtsam.noiseModel.Gaussian.Covariance(C)))
            for k, t in stamps.items():
                if int(k) in keep:
                    ts[int(k)] = t
            self._guard_orphans(g, v)
            try:
                self._smoother.update(g, v, ts)
            except Exception as exc:  # noqa: BLE001
                self._failure(f"recovery{attempt}", exc)
                continue
            self._alive = {s: k for s, k in self._alive.items() if k in ts}
            self._key_t = {k: t for k, t in self._key_t.items() if k in ts}
            self._held.clear()
            self._bias_held.clear()
            self._tracks.clear()
            if self._bias_sm_key is not None and self._bias_sm_key not in ts:
                self._bias_sm_key = None
            return True
        return self._give_up()

    def _ext_prior(self, yaw_sigma: float | None = None, offset_sigma: float | None = None
                   ) -> Any:
        """A prior on ``e0`` at its estimate: 4× its last marginal (a fresh graph), the yaw's
        sigma then raised to ``yaw_sigma`` and the offset's to ``offset_sigma`` (when given:
        a divergence re-anchor)."""
        ext = self._ext
        assert ext is not None
        n = ext.dim
        Ce = (4.0 * self._cov[6:6 + n, 6:6 + n] if self._cov.shape[0] == 6 + n
              else ext.nominal_cov())
        if not np.all(np.isfinite(Ce)):
            Ce = ext.nominal_cov()
        if yaw_sigma is not None:
            Ce[0, :] = Ce[:, 0] = 0.0
            Ce[0, 0] = yaw_sigma**2
        if offset_sigma is not None and n > 1:
            Ce[1:, :] = Ce[:, 1:] = 0.0
            Ce[1:, 1:] = np.eye(n - 1) * offset_sigma**2
        Ce[0, 0] = max(Ce[0, 0], 1e-8)
        return gtsam.PriorFactorVector(YAW_KEY, ext.value(), gtsam.noiseModel.Gaussian.Covariance(
            floor_covariance(Ce, 1e-10)))

    def _loosened_pose_cov(self, C: F64) -> F64:
        """``C`` with its position block raised to at least ``recovery_pose_sigma_m``²."""
        C = np.array(C, dtype=np.float64)
        s2 = self.config.recovery_pose_sigma_m ** 2
        if not np.all(np.isfinite(C)) or np.max(np.linalg.eigvalsh(0.5 * (C + C.T))) > (
                DIVERGENCE_SIGMA_M ** 2):
            # a blown-up covariance is no prior: restart from (0.1 rad, the recovery sigma)
            return np.diag([0.01] * 3 + [s2] * 3)
        w, V = np.linalg.eigh(0.5 * (C[3:, 3:] + C[3:, 3:].T))
        C[3:, 3:] = (V * np.maximum(w, s2)) @ V.T
        return C

    @staticmethod
    def _copy_value(src: Any, dst: Any, k: int) -> None:
        if k == YAW_KEY:
            dst.insert(k, src.atVector(k))
        elif is_bias_key(k):
            dst.insertPoint3(k, src.atPoint3(k))
        else:
            dst.insert(k, src.atPose3(k))

    def _bias_sm_value(self) -> F64:
        """Mean of the smoother's newest bias."""
        return self._bias_sm_mean.copy()

    def _bias_sm_cov(self) -> F64:
        """Marginal covariance of the smoother's newest bias."""
        C = self._cov_full
        return (np.asarray(C[-3:, -3:]) if C.shape[0] in (9, 10)
                else np.diag(self._bias_sigma**2))

    def _give_up(self) -> bool:
        """Dead-reckon this keyframe; the next one starts a fresh graph at its prediction."""
        self._c["dead_reckoning"] += 1
        self._smoother = self._new_smoother()
        self._wheel_factors.clear()
        self._new_slots = None
        self._yaw_in_graph = False
        # the bias chain is gone: the next fused fix starts a new one from the last value
        self._bias_key = self._bias_sm_key = self._bias_stamp = None
        self._bias_cov_pred = np.diag(self._bias_sigma**2)
        self._bias_pending = []
        self._bias_held.clear()
        self._bias_phi_acc, self._bias_Q_acc = 1.0, np.zeros(3)
        self._alive.clear()
        self._key_t.clear()
        self._held.clear()
        self._tracks.clear()
        return False

    def _marginal(self, key: int) -> F64:
        """Joint marginal covariance of ``key``'s pose, the yaw (when estimated) and the
        smoother's newest GPS bias (when modelled), in that order: 6, 7, 9 or 10 square."""
        t0 = time.perf_counter()
        with_yaw = self._ext is not None and self._ext.estimated
        keys = [key] + ([YAW_KEY] if with_yaw else [])
        if self._bias_on and self._bias_sm_key is not None:
            keys.append(self._bias_sm_key)
        try:
            if self.config.smoother == "batch":
                C = self._dense_marginal(keys)
            elif len(keys) > 1:
                C = self._smoother.getISAM2().jointMarginalCovariance(keys).fullMatrix()
            else:
                C = self._smoother.marginalCovariance(key)
            C = np.asarray(C, dtype=np.float64)
            if not np.all(np.isfinite(C)):
                raise FloatingPointError("non-finite marginal covariance")
        except Exception as exc:  # noqa: BLE001
            self._failure("marginal", exc)
            self._c["marginal_failures"] += 1
            n = 6 + (self._ext.dim if with_yaw and self._ext is not None else 0)
            C = np.zeros((n, n))
            m0 = min(n, self._cov.shape[0])
            C[:m0, :m0] = self._cov[:m0, :m0]
            if with_yaw and self._cov.shape[0] < n:
                assert self._ext is not None
                C[6:, 6:] = self._ext.nominal_cov()
            if len(keys) > 1 + int(with_yaw):
                Cb = np.zeros((n + 3, n + 3))
                Cb[:n, :n] = C
                Cb[n:, n:] = self._bias_cov_pred
                C = Cb
        self._t_marg.append(1e3 * (time.perf_counter() - t0))
        return np.asarray(0.5 * (C + C.T), dtype=np.float64)

    def _dense_marginal(self, keys: list[int]) -> F64:
        """Joint marginal of ``keys`` by a dense QR of the window (the batch smoother).

        ``gtsam.Marginals`` factors the information with Cholesky, which failed on 131 of
        1 200 keyframes of the city drive. Here the window is linearized at the estimate
        with ``keys`` ordered last; the marginal information of those is ``R_llᵀ R_ll``
        from the R factor of the whitened Jacobian.
        """
        values = self._smoother.calculateEstimate()
        gfg = self._smoother.getFactors().linearize(values)
        order = gtsam.Ordering()
        last = set(keys)
        for k in values.keys():
            if int(k) not in last:
                order.push_back(k)
        for k in keys:
            order.push_back(k)
        A, _ = gfg.jacobian(order)
        ne = self._ext.dim if self._ext is not None else 1
        n = sum(ne if k == YAW_KEY else 3 if is_bias_key(k) else 6 for k in keys)
        if A.shape[0] < A.shape[1]:
            raise np.linalg.LinAlgError("the window is under-determined")
        R_ll = np.asarray(np.linalg.qr(A, mode="r"))[-n:, -n:]
        Ri = np.linalg.solve(R_ll, np.eye(n))          # triangular: cov = R⁻¹ R⁻ᵀ
        return np.asarray(Ri @ Ri.T, dtype=np.float64)

    # ------------------------------------------------------------------ keyframes
    def _on_keyframe(self, ev: KeyframeEvent) -> Estimate | None:
        t0 = time.perf_counter()
        cfg = self.config
        stamp = int(ev.stamp_ns)
        graph = gtsam.NonlinearFactorGraph()
        values = gtsam.Values()
        stamps: dict[int, float] = {}
        if self._latest is not None and stamp <= self._latest[0]:
            self._c["keyframe_out_of_order"] += 1
            return None
        key = pose_key(self._next_index)
        self._next_index += 1
        remove: list[int] = []        # slots of revised wheel factors
        # wheel factors of this update: (t0, t1, key0, key1, position in graph, measured)
        added: list[tuple[int, int, int, int, int, Any]] = []
        if self._latest is None or self._pose is None:
            self._t0_ns = stamp
            pose = gtsam.Pose3()
            sig = np.array([cfg.init.pose_sigma_rad] * 3 + [cfg.init.pose_sigma_m] * 3)
            graph.add(gtsam.PriorFactorPose3(key, pose, gtsam.noiseModel.Diagonal.Sigmas(sig)))
        else:
            w = ev.wheel
            if w.t0_ns != self._latest[0] or w.t1_ns != stamp:
                self._c["wheel_gap"] += 1
            self._last_dt_ns = stamp - self._latest[0]
            restart = self._dead_reckoning or self._latest[1] not in self._alive.values()
            if ev.wheel_revisions and not restart and self._reanchor is None:
                w = self._revise_wheel(ev, graph, remove, added)
            # the initial value where the earlier poses' revision will put it: the
            # front-end's delta, which carries the revisions' yaw
            pose = self._pose.compose(_delta_pose(ev.wheel))
            if restart:
                # the previous pose is gone (failed update): restart from the prediction
                C = floor_covariance(self._cov[:6, :6] + self._wheel_cov(w), 1e-8)
                graph.add(gtsam.PriorFactorPose3(key, pose,
                                                 gtsam.noiseModel.Gaussian.Covariance(C)))
                self._c["restarts_from_prediction"] += 1
            else:
                self._add_wheel_factor(graph, self._latest[1], key, w, added)
        values.insert(key, pose)
        t_s = self._t(stamp)
        stamps[key] = t_s
        if cfg.planar_sigma_rad is not None:
            self._add_planar_prior(graph, key, pose)
        self._c["keyframes"] += 1
        self._wheel_degraded = bool(ev.wheel_degraded)
        self._c["wheel_slip_keyframes"] += int(ev.wheel_slip)
        self._c["wheel_degraded_keyframes"] += int(ev.wheel_degraded)
        if self._camera_on:
            self._add_visual(ev, key, stamp, graph)
        ext = self._ext
        if ext is not None and ext.estimated and not self._yaw_in_graph \
                and not self._pending_values.exists(YAW_KEY):
            # a fresh graph after a failure: the yaw comes back with its last sigma (×2)
            values.insert(YAW_KEY, ext.value())
            graph.add(self._ext_prior())
        graph.push_back(self._pending_graph)
        values.insert(self._pending_values)
        self._pending_graph = gtsam.NonlinearFactorGraph()
        self._pending_values = gtsam.Values()
        if self._ext is not None and self._ext.estimated:
            stamps[YAW_KEY] = t_s                 # refreshed: never marginalized
        for b in self._bias_pending:
            stamps[b] = t_s
        if self._bias_key is not None:
            stamps[self._bias_key] = t_s          # the newest bias: refreshed
        self._hold(t_s, stamps)
        self._degraded_now = False
        tu = time.perf_counter()
        yaw0 = self._ext.yaw if self._ext is not None else 0.0
        if self._reanchor is not None:
            ok = self._divergence_recovery(self._reanchor, graph, values, stamps)
            self._reanchor = None
        else:
            ok = self._update(graph, values, stamps, remove)
        if ok and self._new_slots is not None:
            for t0w, t1w, k0, k1, pos, meas in added:
                self._wheel_factors[t1w] = (t0w, self._new_slots[pos], k0, k1, meas)
            self._c["wheel_factors_revised"] += len(remove)
        if ok and EXTRA_ITERATIONS and self._converging():
            self._iterate(yaw0)
        if ok and self._blown_up(key, pose):
            ok = self._divergence_recovery("blow_up", graph, values, stamps)
        if ok:
            self._bias_sm_key, self._bias_sm_stamp = self._bias_key, self._bias_stamp
            self._bias_pending = []
            self._bias_phi_acc, self._bias_Q_acc = 1.0, np.zeros(3)
        self._t_update.append(1e3 * (time.perf_counter() - tu))
        self._dead_reckoning = not ok
        if ok and self._ext is not None and self._ext.estimated:
            self._yaw_in_graph = True
        self._latest = (stamp, key)
        if ok:
            self._alive[stamp] = key
            for k, t in stamps.items():
                if k != YAW_KEY and not is_bias_key(k):
                    self._key_t[k] = t
            horizon = t_s - cfg.lag_s
            self._alive = {s: k for s, k in self._alive.items()
                           if self._key_t.get(k, -math.inf) >= horizon}
            self._key_t = {k: t for k, t in self._key_t.items() if t >= horizon}
            self._wheel_factors = {t1: e for t1, e in self._wheel_factors.items()
                                   if e[2] in self._key_t and e[3] in self._key_t}
            self._read_estimate(key, pose)
            if self._ext is not None and self._ext.estimated:
                self._yaw_step = abs(self._ext.yaw - yaw0)
            self._track_yaw_sigma(t_s)
            if self._ext is not None and self._cov_blown_up():
                self._reanchor = "covariance_blow_up"     # at the next keyframe
        else:
            self._degraded_now = True
            self._alive.clear()
            self._key_t.clear()
            self._pose = pose
            self._cov = self._cov.copy()
            self._cov[:6, :6] = self._cov[:6, :6] + floor_covariance(
                np.asarray(ev.wheel.covariance), WHEEL_COV_FLOOR)
            self._cov_full = self._cov
        self._record_extrinsic(stamp)
        self._estimate = self._make_estimate(stamp)
        self._t_kf.append(1e3 * (time.perf_counter() - t0))
        return self._estimate

    def _wheel_cov(self, d: WheelDelta) -> F64:
        """The wheel factor's covariance of ``d`` (scaled, eigenvalues floored)."""
        return floor_covariance(WHEEL_COV_SCALE * np.asarray(d.covariance),
                                WHEEL_COV_FLOOR)

    def _add_wheel_factor(self, graph: Any, k0: int, k1: int, d: WheelDelta,
                          added: list[tuple[int, int, int, int, int, Any]]) -> None:
        """Add the wheel factor of ``d`` between ``k0`` and ``k1`` to ``graph``, noted in
        ``added`` (its stamps, keys, position in ``graph`` and measurement)."""
        m = _delta_pose(d)
        added.append((d.t0_ns, d.t1_ns, k0, k1, graph.size(), m))
        graph.add(gtsam.BetweenFactorPose3(
            k0, k1, m, gtsam.noiseModel.Gaussian.Covariance(self._wheel_cov(d))))

    def _revise_wheel(self, ev: KeyframeEvent, graph: Any, remove: list[int],
                      added: list[tuple[int, int, int, int, int, Any]]) -> WheelDelta:
        """Replace the wheel factors a late slip revises; return this keyframe's delta.

        Each of ``ev.wheel_revisions`` whose interval's factor is still in the smoother gets
        its factor's slot in ``remove`` and a new factor with the corrected delta in
        ``graph`` (noted in ``added``); its yaw correction is then taken out of the slip
        keyframe's delta, which carries it for the back-ends that cannot revise. The others
        (marginalized, or a prior after a restart) stay in that delta.
        """
        cfg = self.config
        w = ev.wheel
        if not REVISE_SLIP_DELTAS or cfg.smoother != "incremental":
            return w
        factors = self._smoother.getFactors()
        dz = 0.0
        var = 0.0
        for r in ev.wheel_revisions:
            d = r.delta
            e = self._wheel_factors.get(int(d.t1_ns))
            if e is None or e[0] != d.t0_ns:
                self._c["wheel_revisions_missed"] += 1
                continue
            _, slot, k0, k1, meas = e
            f = factors.at(slot) if slot < factors.size() else None
            if (not isinstance(f, gtsam.BetweenFactorPose3) or _factor_keys(f) != [k0, k1]
                    or not f.measured().equals(meas, 1e-12)):
                self._c["wheel_revisions_missed"] += 1     # gone (marginalized)
                continue
            remove.append(slot)
            self._add_wheel_factor(graph, k0, k1, d, added)
            dz += r.yaw_correction_rad
            var += float(d.covariance[2, 2])
        if not remove:
            return w
        R = np.asarray(w.R_O0_O1, dtype=np.float64) @ so3_exp(np.array([0.0, 0.0, -dz]))
        C = np.array(w.covariance, dtype=np.float64)
        n = 1 + len(ev.wheel_revisions)
        C[2, 2] = max(C[2, 2] - var, C[2, 2] / n)
        return WheelDelta(w.t0_ns, w.t1_ns, R, np.asarray(w.p_O0_O1, dtype=np.float64), C,
                          w.distance_m)

    def _blown_up(self, key: int, prediction: Any) -> bool:
        """Whether the update diverged: a non-finite estimate, or (once the yaw has
        converged) one farther than ``divergence_jump_m`` from the wheel prediction."""
        if self._ext is None:
            return False
        try:
            p = self._smoother.calculateEstimatePose3(key)
            R, t = p.rotation().matrix(), np.asarray(p.translation())
        except Exception:  # noqa: BLE001 - a failing estimate is handled by _read_estimate
            return False
        if not (np.all(np.isfinite(R)) and np.all(np.isfinite(t))):
            return True
        if self._converging():
            return False
        return bool(np.linalg.norm(t - np.asarray(prediction.translation()))
                    > self.config.divergence_jump_m)

    def _cov_blown_up(self) -> bool:
        """Whether the newest marginal is not finite or its position sigma is absurd."""
        P = self._cov[3:6, 3:6]
        if not np.all(np.isfinite(self._cov)):
            return True
        return bool(np.max(np.linalg.eigvalsh(0.5 * (P + P.T)))
                    > DIVERGENCE_SIGMA_M ** 2)

    def _realign(self) -> Realignment | None:
        """Re-solve the extrinsic's yaw and translation from the newest half of the streak's
        fixes (the odometry since the fault; the older half may straddle it)."""
        cfg = self.config
        ext = self._ext
        pairs = self._streak_pairs
        if ext is None or len(pairs) < 3:
            return None
        t_half = pairs[-1][0] - (pairs[-1][0] - pairs[0][0]) // 2
        use = [q for q in pairs if q[0] >= t_half]
        return realign_extrinsic(ext.R_E_V, ext.p_E_V, np.array([q[1] for q in use]),
                                 np.array([q[2] for q in use]), np.array([q[3] for q in use]),
                                 min_fixes=cfg.init.min_fixes,
                                 min_distance_m=cfg.init.min_distance_m,
                                 max_rmse_m=cfg.recovery.realign_max_rmse_m)

    def _divergence_recovery(self, reason: str, graph: Any, values: Any,
                             stamps: dict[int, float]) -> bool:
        """Re-anchor the smoother at the newest pose with loosened priors (one log line).

        After a streak of rejected fixes (``gps_reject_streak``) with ``recovery_realign``,
        the extrinsic's yaw and translation are first re-solved from the streak's newest
        fixes (:func:`gpsvwo.backends.common.gps_init.realign_extrinsic`): the poses in V are kept
        and the yaw restarts at the fit with the fit's sigma.
        """
        cfg = self.config
        self._div[reason] += 1
        ext = self._ext
        ys = math.degrees(ext.yaw_sigma) if ext is not None and ext.estimated else float("nan")
        t_now = max(stamps.values()) if stamps else float("nan")
        # gps-vwo-fixed keeps its extrinsic (the variant's definition): re-anchoring only
        re = (self._realign() if reason == "gps_reject_streak" and RECOVERY_REALIGN
              and ext is not None and ext.estimated else None)
        self._streak_n, self._streak_t0 = 0, None
        self._streak_pairs = []
        if re is not None and ext is not None:
            dyaw = re.dyaw_rad
            ext.yaw = ext.yaw + dyaw
            ext.rebase(re.p_E_V)
            self._realign_sigma = max(re.yaw_sigma_rad,
                                      math.radians(cfg.recovery.realign_min_sigma_deg))
            self._realigns.append({"t_s": t_now, "yaw_turn_deg": math.degrees(dyaw),
                                   "yaw_sigma_deg": math.degrees(self._realign_sigma),
                                   "fixes": re.n, "distance_m": re.distance_m,
                                   "rmse_m": re.rmse_m})
            log.warning("smoother: divergence (%s) at t=%.1f s; re-initializing from GPS: "
                        "extrinsic yaw turned by %.1f deg (fit of the last %d fixes over %.0f "
                        "m, rmse %.1f m), re-anchoring at the last pose with position sigma >= "
                        "%.1f m [%d so far]", reason, t_now, math.degrees(dyaw), re.n,
                        re.distance_m, re.rmse_m, cfg.recovery_pose_sigma_m,
                        sum(self._div.values()))
        else:
            log.warning("smoother: divergence (%s) at t=%.1f s; re-anchoring at the last pose "
                        "with position sigma >= %.1f m, yaw sigma >= %.1f deg (was %.2f), bias "
                        "back to its stationary sigma [%d so far]", reason, t_now,
                        cfg.recovery_pose_sigma_m, cfg.recovery.yaw_sigma_deg, ys,
                        sum(self._div.values()))
        if self._latest is not None:
            self._recovered_at = self._latest[0]
        try:
            return self._recover(graph, values, stamps, loosen=True,
                                 drop_gps=reason == "blow_up")
        finally:
            self._realign_sigma = None

    def _read_estimate(self, key: int, fallback: Any) -> None:
        try:
            self._pose = self._smoother.calculateEstimatePose3(key)
            if self._ext is not None and self._ext.estimated:
                self._ext.set_value(np.asarray(self._smoother.calculateEstimateVector(YAW_KEY)))
        except Exception as exc:  # noqa: BLE001
            self._failure("estimate", exc)
            self._pose = fallback
        if self._bias_on and self._bias_sm_key is not None:
            try:
                self._bias_sm_mean = np.asarray(
                    self._smoother.calculateEstimatePoint3(self._bias_sm_key), dtype=np.float64)
            except Exception as exc:  # noqa: BLE001
                self._failure("estimate", exc)
            self._bias_value = self._bias_sm_mean.copy()
            self._bias_norms.append(float(np.linalg.norm(self._bias_value)))
        nx = 6 + self._ext.dim if self._ext is not None and self._ext.estimated else 6
        nb = nx + 3 if self._bias_on and self._bias_sm_key is not None else nx
        if self.config.marginal_covariance or self._cov_full.shape[0] != nb:
            self._cov_full = self._marginal(key)
            self._cov = self._cov_full[:nx, :nx].copy()
        if self._cov_full.shape[0] == nx + 3:
            self._bias_cov_pred = self._cov_full[nx:, nx:].copy()
        if self._ext is not None and self._ext.estimated and self._cov.shape[0] == nx:
            self._ext.yaw_sigma = math.sqrt(max(float(self._cov[6, 6]), 0.0))

    def _add_planar_prior(self, graph: Any, key: int, pose: Any) -> None:
        """Soft planar motion: roll, pitch and height of the keyframe in V pulled to 0."""
        cfg = self.config
        assert cfg.planar_sigma_rad is not None
        yaw = math.atan2(pose.rotation().matrix()[1, 0], pose.rotation().matrix()[0, 0])
        t = pose.translation()
        mean = gtsam.Pose3(gtsam.Rot3.Rz(yaw), np.array([t[0], t[1], 0.0]))
        free = 1e3
        sig = np.array([cfg.planar_sigma_rad, cfg.planar_sigma_rad, free, free, free,
                        cfg.planar_sigma_m])
        graph.add(gtsam.PriorFactorPose3(key, mean, gtsam.noiseModel.Diagonal.Sigmas(sig)))

    def _add_visual(self, ev: KeyframeEvent, key: int, stamp: int, graph: Any) -> None:
        """Store the observations; turn finished or window-spanning tracks into smart factors.

        A track becomes a factor when it is lost, or when its oldest observation would leave
        the window at the next keyframe; it is then removed (a continuing track starts
        afresh, as the MSCKF does).
        """
        cfg = self.config
        feats = ev.features
        if len(feats):
            ones = np.ones((len(feats), 1))
            uv = (np.hstack([feats.xn, ones]) @ self._K_np.T)[:, :2]
            for tid, u in zip(feats.track_ids.tolist(), uv, strict=True):
                tr = self._tracks.get(int(tid))
                if tr is None:
                    self._tracks[int(tid)] = _Track([stamp], [u])
                else:
                    tr.stamps.append(stamp)
                    tr.uv.append(u)
        alive = dict(self._alive)
        alive[stamp] = key
        horizon_now = self._t(stamp) - cfg.lag_s
        horizon_next = self._t(stamp) + self._last_dt_ns * 1e-9 - cfg.lag_s
        seen = set(feats.track_ids.tolist()) if len(feats) else set()
        ready: list[tuple[int, list[int], list[F64]]] = []
        done: list[int] = []
        for tid, tr in self._tracks.items():
            lost = tid not in seen
            spans = self._t(tr.stamps[0]) < horizon_next
            if not (lost or spans):
                continue
            done.append(tid)
            obs = [(s, u) for s, u in zip(tr.stamps, tr.uv, strict=True)
                   if s in alive and self._t(s) >= horizon_now]
            if len(obs) < cfg.visual.min_observations:
                self._c["tracks_too_short"] += 1
                continue
            ready.append((tid, [alive[s] for s, _ in obs], [u for _, u in obs]))
        for tid in done:
            del self._tracks[tid]
        ready.sort(key=lambda r: -len(r[1]))
        if len(ready) > cfg.visual.max_features:
            self._c["tracks_dropped_cap"] += len(ready) - cfg.visual.max_features
            ready = ready[:cfg.visual.max_features]
        for _, keys, uvs in ready:
            f = gtsam.SmartProjectionPoseFactorCal3_S2(self._pixel_noise, self._K,
                                                        self._T_O_C, self._smart_params)
            for k, u in zip(keys, uvs, strict=True):
                f.add(u, k)
            graph.add(f)
            self._c["smart_factors"] += 1
            self._c["smart_observations"] += len(keys)

    # ------------------------------------------------------------------ GPS
    def _gps_covariance(self, fix: GpsFix) -> F64:
        if self.config.gps.covariance == "fix":
            C = fix.covariance_enu
            if np.all(np.isfinite(C)):
                C = 0.5 * (C + C.T)
                try:
                    np.linalg.cholesky(C)
                    return np.asarray(C, dtype=np.float64)
                except np.linalg.LinAlgError:
                    pass
        self._c["gps_cov_config"] += 1
        return np.diag(np.square(np.asarray(self.config.gps.sigma_m, dtype=np.float64)))

    def _on_gps(self, ev: GpsEvent) -> None:
        cfg = self.config
        self._c["gps_fixes"] += 1
        if self._latest is None:
            self._c["gps_before_first_keyframe"] += 1
            return
        kstamp = int(ev.keyframe_stamp_ns)
        key = self._alive.get(kstamp)
        if key is None:
            self._c["gps_unplaceable"] += 1
            return
        fix = ev.fix
        if self._frame is None:
            self._frame = LocalFrame(GeodeticPoint(fix.lat_deg, fix.lon_deg, fix.alt_m))
        z_E = np.asarray(self._frame.to_enu(fix.lat_deg, fix.lon_deg, fix.alt_m),
                         dtype=np.float64).reshape(3)
        R_gps = self._gps_covariance(fix)
        if self._bias_on and GPS_BIAS_CAP_BY_FIX:
            self._fix_sigmas.max(fix.stamp_ns, np.sqrt(np.diag(R_gps)), add=True)
        d = ev.wheel_from_keyframe
        v, H_v_D = antenna_in_keyframe(np.asarray(d.R_O0_O1), np.asarray(d.p_O0_O1),
                                       self._p_O_G)
        latest = key == self._latest[1]
        if latest:
            pose, C = self._pose, self._cov_full
        else:
            try:
                pose = self._smoother.calculateEstimatePose3(key)
            except Exception as exc:  # noqa: BLE001
                self._failure("estimate", exc)
                self._c["gps_unplaceable"] += 1
                return
            C = self._marginal(key)
        R_V_O = pose.rotation().matrix()
        p_V_O = np.asarray(pose.translation(), dtype=np.float64)
        if self._ext is None:
            if self._truth is not None:
                self._init_from_truth(fix.stamp_ns)
            else:
                self._aligner.add(fix.stamp_ns, p_V_O + R_V_O @ v, z_E, np.sqrt(np.diag(R_gps)))
                self._c["gps_init"] += 1
                if self._aligner.ready():
                    try:
                        sol = self._aligner.solve()
                    except AlignmentError as exc:
                        self._c["alignment_deferred" if type(exc).__name__ ==
                                "AlignmentDeferred" else "alignment_failed"] += 1
                        return
                    self._init_from_alignment(sol)
                return
        ext = self._ext
        assert ext is not None
        if not cfg.fuses_gps:
            self._c["gps_not_fused"] += 1
            return
        g = gps_yaw_error(z_E, R_V_O, p_V_O, v, ext.yaw, ext.R_pr, ext.p_E_V)
        H_d = g.H_e_D_v @ H_v_D
        noise = R_gps + H_d @ np.asarray(d.covariance) @ H_d.T
        gate = self._gate
        H = (np.hstack([g.H_e_D_pose, g.H_e_D_yaw] + ([np.eye(3)] if ext.offset else []))
             if ext.estimated else g.H_e_D_pose)
        n = H.shape[1]
        Cx = C[:n, :n] if C.shape[0] >= n else np.pad(C, ((0, n - C.shape[0]),) * 2)
        e_pred = g.e
        S_extra = np.zeros((3, 3))
        S_bias = np.zeros((3, 3))       # the bias's share of the innovation
        if self._bias_on:
            if GPS_BIAS_CAP_BY_FIX:
                # a fix reported at 1 m cannot carry a 5 m bias (as the MSCKF's)
                self._bias_sigma = np.minimum(self._bias_sigma_cfg, self._fix_sigmas.max(
                    fix.stamp_ns, np.sqrt(np.diag(R_gps))))
                if self._bias_key is None:        # a new chain starts at the capped level
                    self._bias_cov_pred = np.diag(np.minimum(np.diag(self._bias_cov_pred),
                                                             self._bias_sigma**2))
            # the bias at this fix: b = φ b_prev + w (GM), b_prev the newest bias variable
            if self._bias_key is None:
                phi = 1.0
                b_pred = self._bias_value.copy()
                q = np.zeros(3)
                S_extra = self._bias_cov_pred
            else:
                assert self._bias_stamp is not None
                phi, q = gm_discretization((fix.stamp_ns - self._bias_stamp) * 1e-9,
                                           self._bias_sigma, cfg.gps.bias.tau_s)
                b_pred = phi * self._bias_value
                phi_t = phi * self._bias_phi_acc
                q_t = phi * phi * self._bias_Q_acc + q
                if (self._bias_sm_key is not None and C.shape[0] == n + 3):
                    # jointly with the pose (and yaw): the smoother's bias, propagated
                    H = np.hstack([H, phi_t * np.eye(3)])
                    Cx = C[:n + 3, :n + 3]
                    S_extra = np.diag(q_t)
                    S_bias = phi_t * phi_t * C[n:n + 3, n:n + 3] + S_extra
                else:
                    S_extra = phi * phi * self._bias_cov_pred + np.diag(q)
                    S_bias = S_extra
            e_pred = g.e + b_pred
        if ext.estimated:
            s_y = ext.yaw_sigma
            # the nonlinear regime is judged against the innovation's spread without the
            # yaw's share (the MSCKF's rule): fix noise, pose and bias uncertainty
            Hp = g.H_e_D_pose
            S_o = Hp @ C[:6, :6] @ Hp.T + noise + S_bias
            s_ref = float(np.sqrt(max(float(np.min(np.linalg.eigvalsh(0.5 * (S_o + S_o.T)))),
                                      0.0)))
            if nonlinear_regime(s_y, float(np.linalg.norm(g.p_V_G[:2])), s_ref,
                                cfg.gps.gate_nonlinearity):
                gate = self._gate_nonlinear
                self._c["gps_ungated"] += 1
            if cfg.gps.second_order:
                noise = noise + yaw_second_order_cov(ext.R_E_V, g.p_V_G, s_y)
        S = H @ Cx @ H.T + noise + S_extra
        try:
            nis = float(e_pred @ np.linalg.solve(S, e_pred))
        except np.linalg.LinAlgError:
            nis = math.inf
        pair = (int(fix.stamp_ns), p_V_O + R_V_O @ v, z_E, np.sqrt(np.diag(R_gps)))
        if not nis <= gate:
            self._c["gps_rejected"] += 1
            self._gps_streak(fix.stamp_ns, bad=True, pair=pair)
            return
        self._gps_streak(fix.stamp_ns,
                         bad=math.isfinite(gate) and nis > cfg.gps_robust_k ** 2, pair=pair)
        noise = floor_covariance(noise, 1e-6)
        bk: int | None = None
        if self._bias_on:
            bk = bias_key(self._bias_next)
            self._bias_next += 1
            self._pending_values.insertPoint3(bk, b_pred)
            if self._bias_key is None:
                self._pending_graph.add(gtsam.PriorFactorPoint3(
                    bk, self._bias_value, gtsam.noiseModel.Gaussian.Covariance(
                        floor_covariance(self._bias_cov_pred, 1e-8))))
                self._bias_phi_acc, self._bias_Q_acc = 1.0, np.zeros(3)
            else:
                self._pending_graph.add(gm_bias_factor(self._bias_key, bk, phi, q))
                self._bias_phi_acc = phi * self._bias_phi_acc
                self._bias_Q_acc = phi * phi * self._bias_Q_acc + q
            self._bias_cov_pred = phi * phi * self._bias_cov_pred + np.diag(q)
            self._bias_key, self._bias_stamp, self._bias_value = bk, fix.stamp_ns, b_pred
            self._bias_pending.append(bk)
        if ext.estimated:
            # an ungated fix (nonlinear regime) is fused without the robust loss: its large
            # residual is the yaw's linearization error, not an outlier (Huber would stall
            # the yaw half-way and the gate would then lock it out)
            nm = robust_noise(gtsam.noiseModel.Gaussian.Covariance(noise),
                              cfg.gps_robust if math.isfinite(gate) else "none",
                              cfg.gps_robust_k)
            if bk is None:
                f = gps_yaw_factor(key, YAW_KEY, z_E, v, ext.R_pr, ext.p_E_V_base, nm,
                                   ext.offset)
            else:
                f = gps_yaw_bias_factor(key, YAW_KEY, bk, z_E, v, ext.R_pr, ext.p_E_V_base, nm,
                                        ext.offset)
        elif bk is None:
            f = gps_fixed_factor(key, z_E, v, ext.R_E_V, ext.p_E_V, noise, cfg.gps_robust,
                                 cfg.gps_robust_k)
        else:
            nm = robust_noise(gtsam.noiseModel.Gaussian.Covariance(noise), cfg.gps_robust,
                              cfg.gps_robust_k)
            f = gps_fixed_bias_factor(key, bk, z_E, v, ext.R_E_V, ext.p_E_V, nm)
        self._pending_graph.add(f)
        if ext.estimated and HOLD_GPS_POSES and self._converging():
            self._held[key] = kstamp
            if bk is not None:
                self._bias_held[bk] = key
            while len(self._held) > HOLD_MAX_POSES:
                del self._held[next(iter(self._held))]
            if len(self._bias_held) > len(self._held):
                self._bias_held = {b: k for b, k in self._bias_held.items() if k in self._held}
            self._c["held_max"] = max(self._c["held_max"], len(self._held))
        self._c["gps_used"] += 1
        if math.isfinite(nis):
            self._gps_nis.append(nis)
        self._last_gps_ok = fix.stamp_ns

    def _gps_streak(self, stamp_ns: int, bad: bool,
                    pair: tuple[int, F64, F64, F64] | None = None) -> None:
        """Track a streak of rejected / down-weighted fixes; flag a re-anchor when too long.

        ``pair``: (stamp, antenna in V, fix in E, fix sigma), kept for a re-alignment."""
        cfg = self.config
        if not bad:
            self._streak_n, self._streak_t0 = 0, None
            self._streak_pairs = []
            return
        if cfg.recovery.streak_s <= 0:
            return
        if self._streak_t0 is None:
            self._streak_t0 = stamp_ns
            if self._reanchor is None:          # else: kept for the pending re-anchor
                self._streak_pairs = []
        if pair is not None and RECOVERY_REALIGN:
            if len(self._streak_pairs) >= 2000:         # bounded (the newest are kept)
                del self._streak_pairs[:1000]
            self._streak_pairs.append(pair)
        self._streak_n += 1
        if (self._streak_n >= cfg.recovery.streak_min_rejects
                and (stamp_ns - self._streak_t0) * 1e-9 >= cfg.recovery.streak_s):
            self._reanchor = "gps_reject_streak"
            self._streak_n, self._streak_t0 = 0, None

    # ------------------------------------------------------------------ initialization
    def _set_extrinsic(self, R_E_V: F64, p_E_V: F64, yaw_sigma: float,
                       cov_yaw_t: F64 | None = None) -> None:
        """The extrinsic after the initialization; ``cov_yaw_t`` (4, 4), the alignment's
        ``(δyaw, δt)`` covariance, makes ``δt`` part of ``e0`` (``carry_p_E_V``)."""
        cfg = self.config
        y, p, r = ypr_from_rot(R_E_V)
        est = cfg.estimates_yaw
        offset = bool(est and CARRY_P_E_V and cov_yaw_t is not None)
        self._ext = ext = _Extrinsic(float(y), float(p), float(r),
                                     np.asarray(p_E_V, dtype=np.float64), est,
                                     float(yaw_sigma) if est else float("nan"), offset)
        if est:
            s = max(float(yaw_sigma), 1e-4)
            ext.yaw_sigma = s
            Ce = np.array([[s**2]])
            if offset:
                assert cov_yaw_t is not None
                Ce = floor_covariance(np.asarray(cov_yaw_t, dtype=np.float64), 1e-8)
                Ce[0, 0] = max(Ce[0, 0], s**2)
            self._pending_values.insert(YAW_KEY, ext.value())
            self._pending_graph.add(gtsam.PriorFactorVector(
                YAW_KEY, ext.value(), gtsam.noiseModel.Gaussian.Covariance(Ce)))
            n = 6 + ext.dim
            C = np.zeros((n, n))
            C[:6, :6] = self._cov[:6, :6]
            C[6:, 6:] = Ce
            self._cov = C
            self._cov_full = C

    def _init_from_truth(self, stamp_ns: int) -> None:
        """Start from the true extrinsic perturbed by ``init_*_error_deg`` (Sec. V-A)."""
        cfg = self.config
        assert self._truth is not None
        R_true, p_true = self._truth
        err = np.radians([cfg.init.yaw_error_deg or 0.0, cfg.init.pitch_error_deg or 0.0,
                          cfg.init.roll_error_deg or 0.0])
        ypr = np.array(ypr_from_rot(R_true)) + err
        self._set_extrinsic(rot_from_ypr(*ypr), p_true,
                            math.radians(cfg.init.perturbed_sigma_deg))
        self._init_stamp = stamp_ns
        self._init_info = {"method": "truth+perturbation", "stamp_ns": int(stamp_ns),
                           "yaw_deg": math.degrees(ypr[0]), "pitch_deg": math.degrees(ypr[1]),
                           "roll_deg": math.degrees(ypr[2]),
                           "error_deg": np.degrees(err).tolist()}

    def _init_from_alignment(self, sol: GpsAlignment) -> None:
        """Initialize from the shared SE(3)/4-DoF alignment (pitch, roll, p_E_V then fixed)."""
        C = sol.covariance
        self._set_extrinsic(sol.R_E_V, sol.p_E_V, yaw_sigma_of_rotation_cov(sol.R_E_V, C[:3, :3]),
                            yaw_translation_cov(sol.R_E_V, C))
        self._init_stamp = sol.stamp_ns
        assert self._ext is not None
        self._init_info = {"method": f"alignment-{sol.mode.value}", "stamp_ns": sol.stamp_ns,
                           "fixes": sol.n, "distance_m": sol.distance_m, "rmse_m": sol.rmse_m,
                           "yaw_deg": math.degrees(self._ext.yaw),
                           "pitch_deg": math.degrees(self._ext.pitch),
                           "roll_deg": math.degrees(self._ext.roll),
                           "sigma_deg": np.degrees(np.sqrt(np.diag(C[:3, :3]))).tolist(),
                           "sigma_p_E_V_m": np.sqrt(np.diag(C[3:, 3:])).tolist()}

    # ------------------------------------------------------------------ outputs
    def _record_extrinsic(self, stamp: int) -> None:
        ext = self._ext
        if ext is None:
            return
        s = ext.yaw_sigma if ext.estimated else float("nan")
        self._history.append(ExtrinsicSample(stamp, wrap_angle(ext.yaw), ext.pitch, ext.roll,
                                             s, float("nan"), float("nan")))

    def _make_estimate(self, stamp: int) -> Estimate:
        assert self._pose is not None
        R_V_O = self._pose.rotation().matrix()
        p_V_O = np.asarray(self._pose.translation(), dtype=np.float64)
        ext = self._ext
        if ext is None:
            T = np.eye(4)
            T[:3, :3] = R_V_O
            T[:3, 3] = p_V_O
            C6 = self._cov[:6, :6]
            return Estimate(stamp, T, 0.5 * (C6 + C6.T), status=EstimateStatus.VWO_ONLY,
                            frame="V")
        T, J = pose_in_E(R_V_O, p_V_O, ext.R_E_V, ext.p_E_V, ext.offset)
        cov = J @ self._cov @ J.T if self._cov.shape[0] == J.shape[1] else self._cov[:6, :6]
        status = EstimateStatus.GPS_ALIGNED
        rec = self._recovered_at
        if self._degraded_now or self._wheel_degraded or (
                rec is not None and (stamp - rec) * 1e-9 < self.config.recovery.settle_s):
            status = EstimateStatus.DEGRADED
        elif self.config.fuses_gps:
            ref = self._last_gps_ok if self._last_gps_ok is not None else self._init_stamp
            if ref is not None and (stamp - ref) * 1e-9 > self.config.gps.degraded_after_s:
                status = EstimateStatus.DEGRADED
        return Estimate(stamp, T, 0.5 * (cov + cov.T), yaw_E_V_rad=wrap_angle(ext.yaw),
                        yaw_sigma_rad=ext.yaw_sigma if ext.estimated else float("nan"),
                        status=status, frame="E")
