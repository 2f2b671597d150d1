"""Tuning of the GTSAM fixed-lag smoother back-end: one frozen dataclass, its constraints
declared.

The sections both back-ends share (``variant``, ``init``, ``gps``, ``recovery``, ``visual``;
:mod:`gpsvwo.backends.config`) are composed in; the keys below are the smoother's own. The
constants are the former keys whose value is fixed, each with why.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Annotated, ClassVar, Literal

from gpsvwo.backends.base import ExtrinsicParam, Variant
from gpsvwo.backends.config import (
    BackendSections,
    GpsConfig,
    InitConfig,
    RecoveryConfig,
    VisualConfig,
)
from gpsvwo.config import Range, composed

__all__ = [
    "BATCH_MAX_ITERATIONS", "DIVERGENCE_SIGMA_M", "EXTRA_ITERATIONS", "HOLD_MAX_POSES",
    "MAX_RECOVERIES", "RELINEARIZE_SKIP", "RELINEARIZE_THRESHOLD", "SMART_RANK_TOLERANCE",
    "SMART_REFINE", "WHEEL_COV_FLOOR", "SmootherConfig",
]

#: At most this many held keyframes (the oldest are released first; was
#: ``smoother.hold_max_poses``): a bound on the window's size, 20 s of 10 Hz keyframes, far
#: above what a converging yaw needs (the stall test releases them, ``converged_yaw_stall_s``).
HOLD_MAX_POSES = 200
#: iSAM2 relinearizes a variable whose update exceeds this (rad / m, every tangent
#: component; was ``smoother.relinearize_threshold``): 0.01 is GTSAM's documented default
#: scale, well below the noise of a keyframe's pose.
RELINEARIZE_THRESHOLD = 0.01
#: iSAM2 checks for relinearization at every update (was ``smoother.relinearize_skip``).
RELINEARIZE_SKIP = 1
#: At most this many additional iSAM2 updates (relinearize, one Gauss-Newton step) after a
#: keyframe while the yaw is not converged, stopping once it moves < 0.01° (was
#: ``smoother.extra_iterations``).
EXTRA_ITERATIONS = 3
#: Levenberg-Marquardt iterations of the batch smoother (was
#: ``smoother.batch_max_iterations``).
BATCH_MAX_ITERATIONS = 10
#: Eigenvalue floor of a wheel delta's 6×6 covariance, rad² and m² (was
#: ``smoother.wheel_cov_floor``): keeps a zero or singular covariance (identical stamps, a
#: still vehicle) invertible; 1e-12 is (1 µm)², far below any wheel noise.
WHEEL_COV_FLOOR = 1e-12
#: ``SmartProjectionParams.setRankTolerance`` of the triangulation (was
#: ``smoother.smart_rank_tolerance``): GTSAM's default.
SMART_RANK_TOLERANCE = 1.0
#: Refine each DLT triangulation by Gauss-Newton (``setEnableEPI``; was
#: ``smoother.smart_refine``): off, GTSAM's default; the outlier test uses the DLT point.
SMART_REFINE = False
#: A newest-pose marginal with a position 1-sigma above this (or not finite) is a
#: covariance blow-up and the next keyframe re-anchors, m (was
#: ``smoother.divergence_sigma_m``): 1 km is beyond any honest uncertainty of a run.
DIVERGENCE_SIGMA_M = 1000.0
#: After this many smoother resets the run goes on dead-reckoning (was
#: ``smoother.max_recoveries``): a bound so that a broken graph cannot loop.
MAX_RECOVERIES = 50


@dataclass(frozen=True)
class SmootherConfig(BackendSections):
    """Options of :class:`gpsvwo.backends.smoother.SmootherBackend` (tuning; calibration apart).

    The smoother estimates the extrinsic's yaw only (the issue's 1-DoF variable; pitch, roll
    and ``p_E_V`` stay at the initialization): use the msckf back-end for pitch, roll or
    ``3dof``.

    Attributes:
        variant: how GPS is used (paper Sec. V), composed from the root's ``variant``.
        init: the V→E initialization (the root's ``init``).
        gps: GPS fusion and the GPS bias (the root's ``gps``).
        recovery: divergence recovery (the root's ``recovery``).
        visual: feature tracks (the root's ``visual``).
        lag_s: the fixed lag: keyframes older than the newest by more than this are
            marginalized, s (default 1.1 s: the MSCKF's 11-clone window at 10 Hz).
        smoother: ``incremental`` (``IncrementalFixedLagSmoother``: iSAM2) or ``batch``
            (``BatchFixedLagSmoother``: Levenberg-Marquardt over the window at every update).
        converged_yaw_sigma_deg: the yaw counts as converged below this sigma, deg ...
        converged_yaw_step_deg: ... and when the last keyframe moved it less than this, deg.
        converged_yaw_stall_s: a yaw whose sigma stays above ``converged_yaw_sigma_deg`` also
            counts as converged (when it has stopped moving) once its sigma has shrunk by less
            than ``converged_yaw_stall_ratio`` over this many seconds: the fixes no longer
            inform it, so holding their keyframes cannot help and only slows the smoother.
            Without a camera the wheels' heading drift trades with the yaw and its sigma
            levels off (the Husky bag: 5.7°). 0 disables, s.
        converged_yaw_stall_ratio: that relative shrink, in (0, 1).
        planar_sigma_rad: soft planar-motion prior (``None``: off): every keyframe's roll and
            pitch in V are pulled to 0 with this 1-sigma, rad (flat-ground assumption, V is
            z-up at start).
        planar_sigma_m: the same prior pulls every keyframe's height in V to 0, m.
        gps_robust: robust loss of the GPS factors: ``none``, ``huber`` or ``cauchy``.
        gps_robust_k: its threshold, in sigmas of the whitened residual; a fix above it also
            counts in a reject streak (``recovery``).
        divergence_jump_m: divergence guard: a converged keyframe estimate farther than this
            from its wheel prediction (or not finite) is a blow-up: the update is undone by
            a re-anchor at the previous pose without that update's GPS factors, m.
        smart_outlier_px: ``setDynamicOutlierRejectionThreshold``: a triangulated point
            whose reprojection error exceeds this is dropped, px.
        marginal_covariance: compute the joint marginal of the newest pose (and the yaw) at
            every keyframe (``Estimate.covariance``, the yaw sigma and the GPS gate); off, the
            last one is reused (faster, but the gate then uses stale sigmas).
    """

    SECTION: ClassVar[str] = "smoother"
    #: ``recovery.pose_sigma_m`` when it is ``None``: the position 1-sigma (at least) of a
    #: re-anchored pose and of the ``p_E_V`` offset after a re-anchor, m.
    RECOVERY_POSE_SIGMA_M: ClassVar[float] = 5.0

    variant: Variant = composed(lambda: Variant.GPS_VWO, "variant")
    init: InitConfig = composed(InitConfig, "init")
    gps: GpsConfig = composed(GpsConfig, "gps")
    recovery: RecoveryConfig = composed(RecoveryConfig, "recovery")
    visual: VisualConfig = composed(VisualConfig, "visual")
    lag_s: Annotated[float, Range(gt=0)] = 1.1
    smoother: Literal["incremental", "batch"] = "incremental"
    converged_yaw_sigma_deg: Annotated[float, Range(gt=0)] = 5.0
    converged_yaw_step_deg: Annotated[float, Range(gt=0)] = 0.1
    converged_yaw_stall_s: Annotated[float, Range(ge=0)] = 30.0
    converged_yaw_stall_ratio: Annotated[float, Range(gt=0, lt=1)] = 0.02
    planar_sigma_rad: Annotated[float, Range(gt=0)] | None = None
    planar_sigma_m: Annotated[float, Range(gt=0)] = 0.05
    gps_robust: Literal["none", "huber", "cauchy"] = "huber"
    gps_robust_k: Annotated[float, Range(gt=0)] = 2.5
    divergence_jump_m: Annotated[float, Range(gt=0)] = 30.0
    smart_outlier_px: Annotated[float, Range(gt=0)] = 10.0
    marginal_covariance: bool = True

    @property
    def extrinsic(self) -> ExtrinsicParam:
        """The part of ``R_E_V`` estimated online: always the yaw (not a key)."""
        return ExtrinsicParam.YAW


    @property
    def estimates_yaw(self) -> bool:
        """Whether the yaw is a variable of the graph (``gps-vwo``)."""
        return self.variant is Variant.GPS_VWO
