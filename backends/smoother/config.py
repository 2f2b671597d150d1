"""Tuning of the GTSAM fixed-lag smoother back-end: one frozen dataclass, validated when built."""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Literal

from gpsvwo.backends.base import ExtrinsicParam, Variant
from gpsvwo.backends.common.init_options import check_alignment_wait
from gpsvwo.errors import ConfigError

__all__ = ["SmootherConfig"]


def _check(cond: bool, key: str, msg: str) -> None:
    if not cond:
        raise ConfigError(f"smoother.{key}: {msg}")


@dataclass(frozen=True)
class SmootherConfig:
    """Options of :class:`gpsvwo.backends.smoother.SmootherBackend` (tuning; calibration apart).

    Attributes:
        variant: how GPS is used (paper Sec. V): ``vwo``, ``gps-vwo-fixed`` or ``gps-vwo``.
        extrinsic: the part of ``R_E_V`` estimated online; only ``yaw`` is supported (the
            issue's 1-DoF variable; pitch, roll and ``p_E_V`` stay at the initialization).
        lag_s: the fixed lag: keyframes older than the newest by more than this are
            marginalized, s (default 1.1 s: the MSCKF's 11-clone window at 10 Hz).
        hold_gps_poses: while the yaw is estimated and not converged (sigma above
            ``converged_yaw_sigma_deg``), the keyframes that carry a GPS factor are kept in
            the smoother (their timestamps refreshed, like the yaw's), so that those factors
            are relinearized as the yaw moves instead of being marginalized at a wrong yaw:
            with a plain 1.1 s lag a 120° start locks 20° off with a 2° sigma. The other
            keyframes are marginalized at the lag as usual.
        hold_max_poses: at most this many held keyframes (the oldest are released first).
        smoother: ``incremental`` (``IncrementalFixedLagSmoother``: iSAM2) or ``batch``
            (``BatchFixedLagSmoother``: Levenberg-Marquardt over the window at every update).
        factorization: iSAM2's ``QR`` (default; Cholesky was seen to fail with
            ``IndeterminantLinearSystem`` after minutes of data) or ``CHOLESKY``.
        relinearize_threshold: iSAM2 relinearizes a variable whose update exceeds this
            (rad / m, applied to every tangent component).
        relinearize_skip: iSAM2 checks for relinearization every this many updates.
        extra_iterations: at most this many additional iSAM2 updates (no new factors: a
            relinearization and a Gauss-Newton step each) after a keyframe's update while the
            yaw is not converged; they stop when the yaw moves less than 0.01°.
        converged_yaw_sigma_deg: the yaw counts as converged below this sigma, deg ...
        converged_yaw_step_deg: ... and when the last keyframe moved it less than this, deg.
        converged_yaw_stall_s: a yaw whose sigma stays above ``converged_yaw_sigma_deg`` also
            counts as converged (when it has stopped moving) once its sigma has shrunk by less
            than ``converged_yaw_stall_ratio`` over this many seconds: the fixes no longer
            inform it, so holding their keyframes cannot help and only slows the smoother.
            Without a camera the wheels' heading drift trades with the yaw and its sigma
            levels off (the Husky bag: 5.7°). 0 disables, s.
        converged_yaw_stall_ratio: that relative shrink, in (0, 1).
        batch_max_iterations: Levenberg-Marquardt iterations of the batch smoother.
        init_min_fixes: GPS fixes K collected before the V→E alignment (shared initializer).
        init_min_distance_m: distance D the antenna must have travelled in V before it, m.
        init_max_yaw_sigma_deg: the alignment waits (counted in
            ``warnings.alignment_deferred``) until its yaw sigma is below this, deg; ``None``:
            it starts after ``init_min_fixes`` and ``init_min_distance_m`` (the shared
            initializer's option; why 3°: the MSCKF's option of the same name).
        init_max_distance_m: ... but the alignment starts anyway once the antenna has
            travelled this far in V, m.
        init_alignment: ``se3``, ``4dof`` or ``auto`` (see ``gpsvwo.backends.common.gps_init``).
        init_max_tilt_sigma_deg: ``auto`` keeps the SE(3) tilt only below this sigma, deg.
        init_tilt_sigma_deg: pitch/roll sigma after a 4-DoF alignment (reported only), deg.
        carry_p_E_V: ``gps-vwo`` after a GPS alignment: the alignment's ``p_E_V`` error is
            carried as an offset ``δt`` in the extrinsic variable ``e0 = (yaw, δt)``, with
            the alignment's joint (yaw, translation) covariance as its prior; the fixes see
            ``p_E_V + δt``. Without it ``p_E_V`` is a constant and its error stays in the GPS
            bias (a trajectory metres off in E). The MSCKF folds the same uncertainty into
            its poses. ``gps-vwo-fixed`` keeps ``p_E_V`` fixed (the variant's definition).
        init_yaw_error_deg: start the extrinsic from the TRUE ``R_E_V`` (backend argument
            ``initial_extrinsic``) with this yaw perturbation (paper Sec. V-A), deg; ``None``:
            no perturbation. Any of the three set selects the truth start.
        init_pitch_error_deg: as ``init_yaw_error_deg`` for pitch (held fixed: the smoother
            estimates the yaw only).
        init_roll_error_deg: as ``init_yaw_error_deg`` for roll (held fixed).
        init_perturbed_sigma_deg: prior 1-sigma of the yaw after a truth start, deg
            (default 180/√3: the std of a uniform error on [-180, 180]).
        init_pose_sigma_rad: prior 1-sigma of the attitude of the first keyframe (V = O), rad.
        init_pose_sigma_m: prior 1-sigma of its position, m.
        wheel_cov_floor: eigenvalue floor of a wheel delta's 6×6 covariance (rad², m²): keeps a
            zero or singular covariance (identical stamps, a still vehicle) invertible.
        wheel_cov_scale: multiplies every wheel delta's covariance.
        revise_slip_deltas: with the ``incremental`` smoother, a wheel slip the front-end
            finds late (its summed test fires a keyframe or more into the burst) replaces the
            wheel factors of the run's earlier keyframes still in the window by their
            camera-corrected deltas (``KeyframeEvent.wheel_revisions``), and the slip
            keyframe's own factor keeps only its own correction. Off (or with ``batch``, or
            for an interval already marginalized) the slip keyframe's delta takes their yaw
            back, as the MSCKF's does; the visual factors may already have turned those
            keyframes, and then the correction is counted twice.
        planar_sigma_rad: soft planar-motion prior (``None``: off): every keyframe's roll and
            pitch in V are pulled to 0 with this 1-sigma, rad (flat-ground assumption, V is
            z-up at start).
        planar_sigma_m: the same prior pulls every keyframe's height in V to 0, m.
        gps_covariance: ``fix`` (``covariance_enu``; the config when not finite/PD) or
            ``config``.
        gps_sigma_m: (east, north, up) 1-sigma used when the covariance comes from the
            config, m.
        gps_robust: robust loss of the GPS factors: ``none``, ``huber`` or ``cauchy``.
        gps_robust_k: its threshold, in sigmas of the whitened residual.
        gps_chi2_prob: chi² gate probability at insertion (3 dof), against the cached joint
            marginal of the pose and the yaw; a rejected fix is not added. 1.0 disables it.
        gps_gate_nonlinearity: the loose gate ``gps_nonlinear_chi2_prob`` is used while the
            yaw's second-order term at 3 sigma, ``½ (3 σ_yaw)² |p_V_G|``, exceeds this many
            sigmas of the innovation without the yaw's share (fix noise, pose and bias
            uncertainty; :func:`gpsvwo.backends.common.gps_init.nonlinear_regime`, as the MSCKF).
        gps_nonlinear_chi2_prob: gate probability in that nonlinear regime (as the MSCKF's).
            The chi² uses ``S`` with the yaw's second-order term, so a large-yaw-error start
            still converges while a jump of tens or hundreds of metres is rejected. 1
            suspends the gate there (the behaviour before; a 200 m jump then got in and sent
            a wheel+GPS run 173 km away).
        gps_second_order: add the covariance of the yaw's second-order term at insertion to
            the GPS noise (``factors.yaw_second_order_cov``) while the yaw is uncertain.
        gps_degraded_after_s: status DEGRADED after this long without an accepted fix, s.
        gps_bias: model the GPS bias (with ``gps_bias_tau_s > 0``); False turns it off
            (the MSCKF's switch of the same name).
        gps_bias_sigma_h_m: stationary 1-sigma of the GPS bias ``b_E_G`` (in E), east and
            north, m: a first-order Gauss-Markov process per axis (the same fields and
            meaning as the MSCKF's); with ``gps_bias_cap_by_fix`` the upper bound for a poor
            urban receiver, the level coming from the receiver's reports.
        gps_bias_sigma_v_m: the same for up, m.
        gps_bias_tau_s: its time constant, s; 0 disables the bias (the fix is then
            ``z = h(x, yaw) + white noise``). With it, every fused fix gets a ``Point3``
            bias variable chained by the exact discretization ``b_k+1 = e^{-dt/τ} b_k + w``,
            ``Var(w) = σ² (1 - e^{-2 dt/τ})``, and the first one a prior ``N(0, σ²)``.
        gps_bias_cap_by_fix: the bias sigma of each axis is the smaller of the configured
            one and the fix's reported sigma (the MSCKF's option of the same name): a
            receiver's accuracy estimate describes its total error, so a fix reported at 1 m
            cannot carry a 5 m bias. The initial alignment's covariance uses the same cap.
        gps_bias_cap_window_s: the cap uses the largest sigma the receiver reported over
            this window (the MSCKF's option of the same name), s; 0: the fix's own sigma.
            A consumer receiver's report is optimistic for tens of seconds at a time; a cap
            that followed it would collapse the bias there.
        gps_reject_streak_s: divergence guard: when the fixes of this long a span (s) were
            all rejected by the gate or down-weighted by the robust loss (whitened residual
            above ``gps_robust_k``), with at least ``gps_reject_streak_min`` of them, the
            smoother is re-anchored at the newest pose with loosened priors (position
            ``recovery_pose_sigma_m``, yaw ``recovery_yaw_sigma_deg``, the bias back to its
            stationary sigma). 0 disables it.
        gps_reject_streak_min: fewest fixes in such a streak.
        divergence_jump_m: divergence guard: a converged keyframe estimate farther than this
            from its wheel prediction (or not finite) is a blow-up: the update is undone by
            a re-anchor at the previous pose without that update's GPS factors, m.
        divergence_sigma_m: divergence guard: a newest-pose marginal with a position 1-sigma
            above this (or not finite) is a covariance blow-up: the next keyframe
            re-anchors, m.
        recovery_pose_sigma_m: position 1-sigma (at least) of the re-anchored pose, m.
        recovery_yaw_sigma_deg: yaw 1-sigma (at least) after a re-anchor, deg.
        recovery_realign: at a ``gps_reject_streak`` re-anchor, first re-solve the
            extrinsic's yaw and translation from the newest half of the streak's fixes
            against the odometry (a heading error of any size, e.g. after a burst of wheel
            slip, becomes a turn of ``R_E_V``); the yaw prior then has the fit's sigma (at
            least ``recovery_realign_min_sigma_deg``) instead of ``recovery_yaw_sigma_deg``.
            Only when the extrinsic
            is estimated (``gps-vwo``): ``gps-vwo-fixed`` keeps the one of its initialization.
        recovery_realign_max_rmse_m: a re-alignment whose RMS residual is larger is not used
            (the odometry itself is inconsistent over the fixes), m.
        recovery_realign_min_sigma_deg: smallest yaw 1-sigma after a re-alignment, deg.
        recovery_settle_s: status stays DEGRADED this long after a divergence re-anchor, s.
        pixel_sigma_px: 1-sigma of a feature observation on the undistorted image, px.
        smart_min_observations: fewest keyframes a track must be seen in to become a factor.
        smart_rank_tolerance: ``SmartProjectionParams.setRankTolerance`` (triangulation).
        smart_outlier_px: ``setDynamicOutlierRejectionThreshold``: a triangulated point
            whose reprojection error exceeds this is dropped, px.
        smart_refine: refine each DLT triangulation by Gauss-Newton (``setEnableEPI``);
            the outlier test then uses the refined point.
        smart_max_distance_m: ``setLandmarkDistanceThreshold``: farther points are dropped, m.
        max_features_per_keyframe: longest tracks first; the others wait or are dropped.
        marginal_covariance: compute the joint marginal of the newest pose (and the yaw) at
            every keyframe (``Estimate.covariance``, the yaw sigma and the GPS gate); off, the
            last one is reused (faster, but the gate then uses stale sigmas).
        max_recoveries: after this many smoother resets the run goes on dead-reckoning.
    """

    variant: Variant = Variant.GPS_VWO
    extrinsic: ExtrinsicParam = ExtrinsicParam.YAW
    lag_s: float = 1.1
    hold_gps_poses: bool = True
    hold_max_poses: int = 200
    smoother: Literal["incremental", "batch"] = "incremental"
    factorization: Literal["QR", "CHOLESKY"] = "QR"
    relinearize_threshold: float = 0.01
    relinearize_skip: int = 1
    extra_iterations: int = 3
    converged_yaw_sigma_deg: float = 5.0
    converged_yaw_step_deg: float = 0.1
    converged_yaw_stall_s: float = 30.0
    converged_yaw_stall_ratio: float = 0.02
    batch_max_iterations: int = 10
    init_min_fixes: int = 10
    init_min_distance_m: float = 20.0
    init_max_yaw_sigma_deg: float | None = 3.0
    init_max_distance_m: float = 300.0
    init_alignment: Literal["se3", "4dof", "auto"] = "auto"
    init_max_tilt_sigma_deg: float = 3.0
    init_tilt_sigma_deg: float = 2.0
    carry_p_E_V: bool = True
    init_yaw_error_deg: float | None = None
    init_pitch_error_deg: float | None = None
    init_roll_error_deg: float | None = None
    init_perturbed_sigma_deg: float = 180.0 / math.sqrt(3.0)
    init_pose_sigma_rad: float = 1e-6
    init_pose_sigma_m: float = 1e-6
    wheel_cov_floor: float = 1e-12
    wheel_cov_scale: float = 1.0
    revise_slip_deltas: bool = True
    planar_sigma_rad: float | None = None
    planar_sigma_m: float = 0.05
    gps_covariance: Literal["fix", "config"] = "fix"
    gps_sigma_m: tuple[float, float, float] = (1.0, 1.0, 2.0)
    gps_robust: Literal["none", "huber", "cauchy"] = "huber"
    gps_robust_k: float = 2.5
    gps_chi2_prob: float = 0.95
    gps_gate_nonlinearity: float = 1.0
    gps_nonlinear_chi2_prob: float = 0.9999
    gps_second_order: bool = True
    gps_degraded_after_s: float = 10.0
    gps_bias: bool = True
    gps_bias_sigma_h_m: float = 10.0
    gps_bias_sigma_v_m: float = 12.0
    gps_bias_tau_s: float = 60.0
    gps_bias_cap_by_fix: bool = True
    gps_bias_cap_window_s: float = 120.0
    gps_reject_streak_s: float = 20.0
    gps_reject_streak_min: int = 10
    divergence_jump_m: float = 30.0
    divergence_sigma_m: float = 1000.0
    recovery_pose_sigma_m: float = 5.0
    recovery_yaw_sigma_deg: float = 10.0
    recovery_realign: bool = True
    recovery_realign_max_rmse_m: float = 5.0
    recovery_realign_min_sigma_deg: float = 1.0
    recovery_settle_s: float = 5.0
    pixel_sigma_px: float = 1.0
    smart_min_observations: int = 3
    smart_rank_tolerance: float = 1.0
    smart_outlier_px: float = 10.0
    smart_refine: bool = False
    smart_max_distance_m: float = 150.0
    max_features_per_keyframe: int = 100
    marginal_covariance: bool = True
    max_recoveries: int = 50

    def __post_init__(self) -> None:
        _check(isinstance(self.variant, Variant), "variant",
               f"must be one of {[v.value for v in Variant]}, got {self.variant!r}")
        _check(isinstance(self.extrinsic, ExtrinsicParam), "extrinsic",
               f"must be one of {[v.value for v in ExtrinsicParam]}, got {self.extrinsic!r}")
        _check(self.extrinsic is ExtrinsicParam.YAW, "extrinsic",
               f"the smoother estimates the yaw only (issue 6), got {self.extrinsic.value!r}; "
               "use the msckf back-end for pitch, roll or 3dof")
        _check(self.smoother in ("incremental", "batch"), "smoother",
               f"must be 'incremental' or 'batch', got {self.smoother!r}")
        _check(self.factorization in ("QR", "CHOLESKY"), "factorization",
               f"must be 'QR' or 'CHOLESKY', got {self.factorization!r}")
        check_alignment_wait(self, _check)
        _check(self.init_alignment in ("se3", "4dof", "auto"), "init_alignment",
               f"must be one of ['se3', '4dof', 'auto'], got {self.init_alignment!r}")
        _check(self.gps_covariance in ("fix", "config"), "gps_covariance",
               f"must be one of ['fix', 'config'], got {self.gps_covariance!r}")
        _check(self.gps_robust in ("none", "huber", "cauchy"), "gps_robust",
               f"must be one of ['none', 'huber', 'cauchy'], got {self.gps_robust!r}")
        _check(isinstance(self.converged_yaw_stall_s, int | float)
               and math.isfinite(self.converged_yaw_stall_s) and self.converged_yaw_stall_s >= 0,
               "converged_yaw_stall_s", f"must be >= 0, got {self.converged_yaw_stall_s!r}")
        _check(isinstance(self.converged_yaw_stall_ratio, int | float)
               and 0 < self.converged_yaw_stall_ratio < 1,
               "converged_yaw_stall_ratio",
               f"must be in (0, 1), got {self.converged_yaw_stall_ratio!r}")
        for k in ("lag_s", "relinearize_threshold", "converged_yaw_sigma_deg",
                  "converged_yaw_step_deg",
                  "init_max_tilt_sigma_deg", "init_tilt_sigma_deg", "init_perturbed_sigma_deg",
                  "init_pose_sigma_rad", "init_pose_sigma_m", "wheel_cov_floor",
                  "wheel_cov_scale", "planar_sigma_m", "gps_robust_k",
                  "gps_gate_nonlinearity", "gps_degraded_after_s", "pixel_sigma_px",
                  "smart_rank_tolerance", "smart_outlier_px", "smart_max_distance_m",
                  "divergence_jump_m", "divergence_sigma_m", "recovery_pose_sigma_m",
                  "recovery_yaw_sigma_deg", "recovery_realign_max_rmse_m",
                  "recovery_realign_min_sigma_deg"):
            v = getattr(self, k)
            _check(isinstance(v, int | float) and math.isfinite(v) and v > 0, k,
                   f"must be finite and > 0, got {v!r}")
        for k in ("gps_bias_tau_s", "gps_reject_streak_s", "gps_bias_sigma_h_m",
                  "gps_bias_sigma_v_m", "recovery_settle_s", "gps_bias_cap_window_s"):
            v = getattr(self, k)
            _check(isinstance(v, int | float) and math.isfinite(v) and v >= 0, k,
                   f"must be finite and >= 0, got {v!r}")
        _check(isinstance(self.revise_slip_deltas, bool), "revise_slip_deltas",
               f"must be true or false, got {self.revise_slip_deltas!r}")
        _check(isinstance(self.gps_bias, bool), "gps_bias",
               f"must be true or false, got {self.gps_bias!r}")
        _check(isinstance(self.gps_bias_cap_by_fix, bool), "gps_bias_cap_by_fix",
               f"must be true or false, got {self.gps_bias_cap_by_fix!r}")
        if self.gps_bias and self.gps_bias_tau_s > 0:
            for k in ("gps_bias_sigma_h_m", "gps_bias_sigma_v_m"):
                _check(getattr(self, k) > 0, k,
                       "must be > 0 while the GPS bias is on (gps_bias and gps_bias_tau_s > 0)")
        _check(self.planar_sigma_rad is None or (math.isfinite(self.planar_sigma_rad)
                                                 and self.planar_sigma_rad > 0),
               "planar_sigma_rad", f"must be None or > 0, got {self.planar_sigma_rad}")
        for k in ("init_yaw_error_deg", "init_pitch_error_deg", "init_roll_error_deg"):
            v = getattr(self, k)
            _check(v is None or (math.isfinite(v) and abs(v) <= 180.0), k,
                   f"must be None or within [-180, 180] deg, got {v}")
        _check(len(self.gps_sigma_m) == 3 and all(math.isfinite(s) and s > 0
                                                  for s in self.gps_sigma_m),
               "gps_sigma_m", f"must be three finite values > 0, got {self.gps_sigma_m}")
        _check(0.0 < self.gps_nonlinear_chi2_prob <= 1.0, "gps_nonlinear_chi2_prob",
               f"must be in (0, 1], got {self.gps_nonlinear_chi2_prob}")
        _check(0.0 < self.gps_chi2_prob <= 1.0, "gps_chi2_prob",
               f"must be in (0, 1], got {self.gps_chi2_prob}")
        _check(self.init_min_fixes >= 3, "init_min_fixes",
               f"must be >= 3 (an alignment needs 3 points), got {self.init_min_fixes}")
        _check(math.isfinite(self.init_min_distance_m) and self.init_min_distance_m >= 0,
               "init_min_distance_m", f"must be >= 0, got {self.init_min_distance_m}")
        for k, lo in (("relinearize_skip", 1), ("extra_iterations", 0),
                      ("batch_max_iterations", 1), ("smart_min_observations", 2),
                      ("max_features_per_keyframe", 1), ("max_recoveries", 0),
                      ("hold_max_poses", 1), ("gps_reject_streak_min", 1)):
            v = getattr(self, k)
            _check(isinstance(v, int) and v >= lo, k, f"must be an integer >= {lo}, got {v!r}")

    @property
    def perturbed_start(self) -> bool:
        """Whether the extrinsic starts from the true one plus a perturbation (Sec. V-A)."""
        return any(v is not None for v in (self.init_yaw_error_deg, self.init_pitch_error_deg,
                                           self.init_roll_error_deg))

    @property
    def fuses_gps(self) -> bool:
        """Whether GPS fixes become factors after the initialization."""
        return self.variant is not Variant.VWO

    @property
    def models_gps_bias(self) -> bool:
        """Whether the fused fixes carry a Gauss-Markov bias variable."""
        return self.fuses_gps and self.aligns_with_gps_bias

    @property
    def aligns_with_gps_bias(self) -> bool:
        """Whether the V→E alignment's covariance counts the fixes' Gauss-Markov bias.

        On in every variant with ``gps_bias`` (as in the MSCKF): the bias is the receiver's,
        whether or not the fixes are fused afterwards. Without it the VWO variant's alignment
        took white fixes' sigma, passed ``init_max_yaw_sigma_deg`` after the first 20 m and
        placed the odometry in E up to 24° off (the rendered outage-s1 drive)."""
        return bool(self.gps_bias) and self.gps_bias_tau_s > 0

    @property
    def gps_bias_sigma(self) -> tuple[float, float, float]:
        """Stationary 1-sigma of the bias (east, north, up), m."""
        return (self.gps_bias_sigma_h_m, self.gps_bias_sigma_h_m, self.gps_bias_sigma_v_m)

    @property
    def estimates_yaw(self) -> bool:
        """Whether the yaw is a variable of the graph (``gps-vwo``)."""
        return self.variant is Variant.GPS_VWO
