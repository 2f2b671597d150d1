"""Tuning of the MSCKF GPS-VWO back-end: one frozen dataclass, validated on construction."""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Literal

from gpsvwo.backends.base import ExtrinsicParam, Variant
from gpsvwo.backends.common.init_options import check_alignment_wait
from gpsvwo.errors import ConfigError

__all__ = ["MsckfConfig"]


def _check(cond: bool, key: str, msg: str) -> None:
    if not cond:
        raise ConfigError(f"msckf.{key}: {msg}")


@dataclass(frozen=True)
class MsckfConfig:
    """Options of :class:`gpsvwo.backends.msckf.MsckfBackend` (tuning only; calibration apart).

    Attributes:
        variant: how GPS is used (paper Sec. V): ``vwo``, ``gps-vwo-fixed`` or ``gps-vwo``.
        extrinsic: the part of ``R_E_V = Rz(yaw) Ry(pitch) Rx(roll)`` estimated online by
            ``gps-vwo`` (eq. 7): one active angle, or ``3dof`` (a full right perturbation).
        max_clones: sliding-window size N (eq. 1): clones kept after marginalization.
        init_min_fixes: GPS fixes K collected before the V→E alignment.
        init_min_distance_m: distance D the antenna must have travelled (in V) before it, m.
            With consumer GPS 20 m leave a yaw of ~10° (1-sigma) and 40 m ~5°
            (``benchmarks/msckf/alignment_consistency.py``); the covariance says so.
        init_max_yaw_sigma_deg: the alignment waits (counted in
            ``warnings.alignment_deferred``) until its yaw sigma is below this, deg; ``None``:
            it starts after ``init_min_fixes`` and ``init_min_distance_m``. A consumer GPS
            error of a few metres correlated over a minute leaves a yaw sigma of ~10° after
            20 m; the fixes that follow such a start are outside the filter's linear regime
            (``gps_gate_nonlinearity``), and a multipath jump among them can turn the yaw,
            which ``gps-vwo-fixed`` then keeps for the whole run. Below 3° the linearization
            error ``½ (3σ)² |p|`` is about a metre at 100 m.
        init_max_distance_m: ... but the alignment starts anyway once the antenna has
            travelled this far in V, m (a track or a receiver that never gets there).
        init_alignment: ``se3`` (the paper), ``4dof`` (yaw + translation; pitch = roll = 0)
            or ``auto``: SE(3), unless the alignment's pitch or roll sigma exceeds
            ``init_max_tilt_sigma_deg`` (or SE(3) is degenerate), then 4-DoF.
        init_max_tilt_sigma_deg: see ``init_alignment``, deg.
        init_tilt_sigma_deg: 1-sigma given to pitch and roll after a 4-DoF alignment, deg.
        init_yaw_error_deg: start the extrinsic from the TRUE ``R_E_V`` (backend argument
            ``initial_extrinsic``) with this yaw perturbation (paper Sec. V-A), deg.
            ``None``: no perturbation. Any of the three set selects the truth start.
        init_pitch_error_deg: as ``init_yaw_error_deg``, for pitch.
        init_roll_error_deg: as ``init_yaw_error_deg``, for roll.
        init_perturbed_sigma_deg: 1-sigma of every estimated extrinsic angle after a truth
            start (default 180/√3 deg: the std of a uniform error on [-180, 180]), deg.
        init_pose_sigma_rad: prior 1-sigma of the attitude at the first keyframe (V = O), rad.
        init_pose_sigma_m: prior 1-sigma of the position at the first keyframe, m.
        gps_covariance: where a fix's covariance comes from: ``fix`` (``covariance_enu``;
            falls back to the config when not finite/positive) or ``config``.
        gps_sigma_m: (east, north, up) 1-sigma used when the covariance comes from the
            config, m.
        gps_chi2_prob: chi² gate probability of a GPS update (3 dof).
        gps_iterations: iterations of the GPS update in the nonlinear regime (see
            ``gps_gate_nonlinearity``): an iterated EKF that moves the mean
            to the posterior mode instead of a linearized step; 1 = plain EKF. In the linear
            regime one EKF step is taken.
        gps_second_order: add the second-order term of the extrinsic rotation to the GPS
            noise (:func:`gpsvwo.backends.msckf.models.extrinsic_second_order_cov`).
        gps_gate_nonlinearity: the GPS update is in the nonlinear regime (iterated, with the
            loose gate ``gps_nonlinear_chi2_prob``) while the second-order term of the
            extrinsic rotation at 3 sigma, ``½ (3 σ_e)² |p_V_G|``, exceeds this many
            sigmas of the innovation without the extrinsic's share (fix noise, pose and bias
            uncertainty; :func:`gpsvwo.backends.common.gps_init.nonlinear_regime`): a residual that
            large is the linearization's error, not an outlier, and the 95% linearized gate
            would reject every fix of a large-error start (Sec. V-A).
        gps_nonlinear_chi2_prob: gate probability in that nonlinear regime. The chi² uses
            ``S`` with the second-order term, so it stays meaningful for large extrinsic
            errors; a very high probability keeps a large-error start converging while
            multipath jumps (tens of metres) cannot rotate a loosely known extrinsic.
            1 suspends the gate there (the previous behaviour).
        gps_degraded_after_s: status DEGRADED after this long without an accepted fix, s.
        gps_bias: model the GPS error's slowly varying part as a state ``b_E_G`` (3-D
            first-order Gauss-Markov in E, ``z = h(x) + b + n``) in the fused variants, and
            in the alignment's covariance. The defaults below bound a poor single-frequency
            consumer receiver in an urban canyon (docs/msckf.md, "GPS bias"): up to ~10 m
            horizontally, more vertically (VDOP > HDOP), correlated over about a minute
            (satellite geometry, atmosphere and multipath change on that scale); with
            ``gps_bias_cap_by_fix`` the level itself comes from the receiver's reports.
        gps_bias_sigma_h_m: stationary 1-sigma of each horizontal bias axis (the upper bound
            with ``gps_bias_cap_by_fix``), m.
        gps_bias_sigma_v_m: stationary 1-sigma of the vertical bias (likewise), m.
        gps_bias_tau_s: correlation time of the bias, s. 0 (or ``gps_bias = False``)
            disables the bias (fixes are white noise, as in the paper).
        gps_bias_cap_by_fix: the bias sigma of each axis is the smaller of the configured
            one and the fix's reported sigma: a receiver's accuracy estimate describes its
            total error, so a fix reported at 1 m cannot carry a 5 m bias (simulated white
            fixes, RTK-grade receivers keep a small bias).
        gps_bias_cap_window_s: the cap uses the largest sigma the receiver reported over
            this window, s (0: the fix's own sigma; default 2 ``gps_bias_tau_s``). A bias
            correlated over ``gps_bias_tau_s``
            cannot shrink within seconds, but a consumer receiver's reported sigma does: it
            is optimistic (a few times too small) for tens of seconds at a time, and a cap
            that followed it would collapse the bias there and hand the bias to the position.
        gps_recovery: detect divergence (a long streak of chi²-rejected fixes) and recover by
            re-inflating the position (and the estimated extrinsic) along the directions VWO
            cannot observe, then let GPS pull the filter back (docs/msckf.md, "Recovery").
        gps_recovery_after_s: a streak must last this long (no accepted fix in between) to
            count as divergence, s. GPS multipath jumps last seconds; they must stay below it.
        gps_recovery_min_rejects: and contain at least this many rejected fixes.
        gps_recovery_sigma_m: smallest 1-sigma added to every position at a recovery, m
            (the mean residual of the streak is used when larger).
        gps_recovery_yaw_sigma_deg: 1-sigma added to the estimated extrinsic angle(s) at a
            recovery (``gps-vwo`` only; ``gps-vwo-fixed`` keeps its extrinsic), deg.
        gps_recovery_settle_s: status stays DEGRADED this long after a recovery, s.
        gps_recovery_realign: at a recovery, first re-solve the extrinsic's yaw and
            translation from the newest half of the streak's fixes against the odometry
            (a heading error of any size, e.g. after a burst of wheel slip, becomes a turn
            of ``R_E_V``); the estimated angle(s) then restart from the fit's sigma instead
            of getting ``gps_recovery_yaw_sigma_deg`` added. Only when the extrinsic
            is estimated (``gps-vwo``): ``gps-vwo-fixed`` keeps the one of its initialization.
        gps_recovery_realign_max_rmse_m: a re-alignment whose RMS residual is larger is not
            used (the odometry itself is inconsistent over the fixes), m.
        gps_recovery_realign_min_sigma_deg: smallest 1-sigma of the re-solved extrinsic
            angle(s), deg.
        init_outlier_rejection: drop fixes whose alignment residual is far beyond the
            residuals' robust scale (multipath jumps) and re-solve, before the covariance.
        pixel_sigma_px: 1-sigma of a feature observation, px (converted by the focal length
            to normalized coordinates).
        visual_chi2_prob: chi² gate probability of each feature's projected residual.
        max_features_per_update: longest tracks first; the others are dropped.
        tri_min_observations: fewest clones a feature must be seen in.
        tri_min_parallax_deg: smallest angle between the anchor bearing and another bearing.
        tri_min_depth_m: nearest admissible depth in every camera, m.
        tri_max_depth_m: farthest admissible depth in the anchor camera, m.
        tri_max_condition: largest condition number of the linear triangulation system.
        tri_gn_iterations: Gauss-Newton (Levenberg-Marquardt) iterations in inverse depth.
        tri_max_reprojection_px: largest reprojection error after refinement, px.
        fej: first-estimate Jacobians for the propagation and the visual update (Li &
            Mourikis 2013): keeps the unobservable VWO directions (global translation and
            rotation) unobservable in the linearized filter, so it stays consistent.
        fej_with_gps: keep the first-estimate Jacobians once GPS fixes are fused (after the
            alignment in ``gps-vwo`` and ``gps-vwo-fixed``). Off by default: GPS makes
            global translation and heading observable, so there is no VWO nullspace left to
            protect, while every fused fix moves the clones away from their first
            estimates (the alignment's ``p_E_V`` uncertainty alone, metres, is folded into
            them), and visual Jacobians at those stale points no longer match residuals
            taken at the current ones (docs/msckf.md, "First-estimate Jacobians").
        joseph_form: Joseph-form covariance update (else the symmetric ``P - K S Kᵀ``).
        psd_tolerance: relative tolerance of the positive-semi-definiteness check.
    """

    variant: Variant = Variant.GPS_VWO
    extrinsic: ExtrinsicParam = ExtrinsicParam.YAW
    max_clones: int = 11
    init_min_fixes: int = 10
    init_min_distance_m: float = 20.0
    init_max_yaw_sigma_deg: float | None = 3.0
    init_max_distance_m: float = 300.0
    init_alignment: Literal["se3", "4dof", "auto"] = "auto"
    init_max_tilt_sigma_deg: float = 3.0
    init_tilt_sigma_deg: float = 2.0
    init_yaw_error_deg: float | None = None
    init_pitch_error_deg: float | None = None
    init_roll_error_deg: float | None = None
    init_perturbed_sigma_deg: float = 180.0 / math.sqrt(3.0)
    init_pose_sigma_rad: float = 1e-6
    init_pose_sigma_m: float = 1e-6
    gps_covariance: Literal["fix", "config"] = "fix"
    gps_sigma_m: tuple[float, float, float] = (1.0, 1.0, 2.0)
    gps_chi2_prob: float = 0.95
    gps_iterations: int = 5
    gps_second_order: bool = True
    gps_gate_nonlinearity: float = 1.0
    gps_nonlinear_chi2_prob: float = 0.9999
    gps_degraded_after_s: float = 10.0
    gps_bias: bool = True
    gps_bias_sigma_h_m: float = 10.0
    gps_bias_sigma_v_m: float = 12.0
    gps_bias_tau_s: float = 60.0
    gps_bias_cap_by_fix: bool = True
    gps_bias_cap_window_s: float = 120.0
    gps_recovery: bool = True
    gps_recovery_after_s: float = 20.0
    gps_recovery_min_rejects: int = 10
    gps_recovery_sigma_m: float = 10.0
    gps_recovery_yaw_sigma_deg: float = 10.0
    gps_recovery_settle_s: float = 5.0
    gps_recovery_realign: bool = True
    gps_recovery_realign_max_rmse_m: float = 5.0
    gps_recovery_realign_min_sigma_deg: float = 1.0
    init_outlier_rejection: bool = True
    pixel_sigma_px: float = 1.0
    visual_chi2_prob: float = 0.95
    max_features_per_update: int = 100
    tri_min_observations: int = 3
    tri_min_parallax_deg: float = 0.2
    tri_min_depth_m: float = 0.5
    tri_max_depth_m: float = 150.0
    tri_max_condition: float = 1e6
    tri_gn_iterations: int = 10
    tri_max_reprojection_px: float = 5.0
    fej: bool = True
    fej_with_gps: bool = False
    joseph_form: bool = True
    psd_tolerance: float = 1e-9

    def __post_init__(self) -> None:
        _check(isinstance(self.variant, Variant), "variant",
               f"must be one of {[v.value for v in Variant]}, got {self.variant!r}")
        _check(isinstance(self.extrinsic, ExtrinsicParam), "extrinsic",
               f"must be one of {[v.value for v in ExtrinsicParam]}, got {self.extrinsic!r}")
        _check(self.max_clones >= 2, "max_clones", f"must be >= 2, got {self.max_clones}")
        _check(self.init_min_fixes >= 3, "init_min_fixes",
               f"must be >= 3 (an alignment needs 3 points), got {self.init_min_fixes}")
        _check(self.init_min_distance_m >= 0, "init_min_distance_m",
               f"must be >= 0, got {self.init_min_distance_m}")
        check_alignment_wait(self, _check)
        _check(self.init_alignment in ("se3", "4dof", "auto"), "init_alignment",
               f"must be one of ['se3', '4dof', 'auto'], got {self.init_alignment!r}")
        _check(self.gps_covariance in ("fix", "config"), "gps_covariance",
               f"must be one of ['fix', 'config'], got {self.gps_covariance!r}")
        for k in ("init_max_tilt_sigma_deg", "init_tilt_sigma_deg", "init_perturbed_sigma_deg",
                  "init_pose_sigma_rad", "init_pose_sigma_m", "gps_degraded_after_s",
                  "gps_gate_nonlinearity",
                  "pixel_sigma_px", "tri_min_depth_m", "tri_max_condition",
                  "tri_max_reprojection_px", "psd_tolerance"):
            v = getattr(self, k)
            _check(math.isfinite(v) and v > 0, k, f"must be finite and > 0, got {v}")
        for k in ("gps_bias_sigma_h_m", "gps_bias_sigma_v_m", "gps_bias_tau_s",
                  "gps_bias_cap_window_s", "gps_recovery_settle_s"):
            v = getattr(self, k)
            _check(math.isfinite(v) and v >= 0, k, f"must be finite and >= 0, got {v}")
        for k in ("gps_recovery_after_s", "gps_recovery_sigma_m", "gps_recovery_yaw_sigma_deg",
                  "gps_recovery_realign_max_rmse_m", "gps_recovery_realign_min_sigma_deg"):
            v = getattr(self, k)
            _check(math.isfinite(v) and v > 0, k, f"must be finite and > 0, got {v}")
        _check(0.0 < self.gps_nonlinear_chi2_prob <= 1.0, "gps_nonlinear_chi2_prob",
               f"must be in (0, 1], got {self.gps_nonlinear_chi2_prob}")
        _check(self.gps_recovery_min_rejects >= 1, "gps_recovery_min_rejects",
               f"must be >= 1, got {self.gps_recovery_min_rejects}")
        _check(not self.bias_enabled or (self.gps_bias_sigma_h_m > 0
                                         and self.gps_bias_sigma_v_m > 0),
               "gps_bias_sigma_h_m", "the bias sigmas must be > 0 when the bias is enabled")
        for k in ("init_yaw_error_deg", "init_pitch_error_deg", "init_roll_error_deg"):
            v = getattr(self, k)
            _check(v is None or (math.isfinite(v) and abs(v) <= 180.0), k,
                   f"must be None or within [-180, 180] deg, got {v}")
        _check(len(self.gps_sigma_m) == 3 and all(math.isfinite(s) and s > 0
                                                  for s in self.gps_sigma_m),
               "gps_sigma_m", f"must be three finite values > 0, got {self.gps_sigma_m}")
        for k in ("gps_chi2_prob", "visual_chi2_prob"):
            v = getattr(self, k)
            _check(0.0 < v < 1.0, k, f"must be in (0, 1), got {v}")
        _check(self.gps_iterations >= 1, "gps_iterations",
               f"must be >= 1, got {self.gps_iterations}")
        _check(self.max_features_per_update >= 1, "max_features_per_update",
               f"must be >= 1, got {self.max_features_per_update}")
        _check(self.tri_min_observations >= 2, "tri_min_observations",
               f"must be >= 2, got {self.tri_min_observations}")
        _check(self.tri_min_observations <= self.max_clones + 1, "tri_min_observations",
               f"must be <= max_clones + 1 = {self.max_clones + 1}, "
               f"got {self.tri_min_observations}")
        _check(math.isfinite(self.tri_min_parallax_deg) and self.tri_min_parallax_deg >= 0,
               "tri_min_parallax_deg", f"must be >= 0, got {self.tri_min_parallax_deg}")
        _check(self.tri_max_depth_m > self.tri_min_depth_m, "tri_max_depth_m",
               f"must exceed tri_min_depth_m = {self.tri_min_depth_m}, "
               f"got {self.tri_max_depth_m}")
        _check(self.tri_gn_iterations >= 1, "tri_gn_iterations",
               f"must be >= 1, got {self.tri_gn_iterations}")

    @property
    def perturbed_start(self) -> bool:
        """Whether the extrinsic starts from the true one plus a perturbation (Sec. V-A)."""
        return any(v is not None for v in (self.init_yaw_error_deg, self.init_pitch_error_deg,
                                           self.init_roll_error_deg))

    @property
    def bias_enabled(self) -> bool:
        """Whether the GPS bias is modelled (``gps_bias`` and ``gps_bias_tau_s > 0``)."""
        return bool(self.gps_bias) and self.gps_bias_tau_s > 0

    @property
    def gps_bias_sigma(self) -> tuple[float, float, float]:
        """(east, north, up) stationary 1-sigma of the GPS bias, m."""
        return (self.gps_bias_sigma_h_m, self.gps_bias_sigma_h_m, self.gps_bias_sigma_v_m)

    @property
    def fuses_gps(self) -> bool:
        """Whether GPS fixes are fused after the initialization."""
        return self.variant is not Variant.VWO

    @property
    def estimates_extrinsic(self) -> bool:
        """Whether the extrinsic rotation is part of the filter state after initialization."""
        return self.variant is Variant.GPS_VWO
