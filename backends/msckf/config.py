"""Tuning of the MSCKF GPS-VWO back-end: one frozen dataclass, its constraints declared.

The sections both back-ends share (``variant``, ``init``, ``gps``, ``recovery``, ``visual``;
:mod:`gpsvwo.backends.config`) are composed in; the keys below are the MSCKF's own. The
constants are the former keys whose value is fixed, each with why.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Annotated, ClassVar

from gpsvwo.backends.base import ExtrinsicParam, Variant
from gpsvwo.backends.config import (
    BackendSections,
    GpsConfig,
    InitConfig,
    RecoveryConfig,
    VisualConfig,
)
from gpsvwo.config import Range, Rule, composed

__all__ = ["PSD_TOLERANCE", "TRI_GN_ITERATIONS", "TRI_MAX_CONDITION", "MsckfConfig"]

#: Relative tolerance of the positive-semi-definiteness check of the covariance (was
#: ``msckf.psd_tolerance``): eigenvalues down to ``-1e-9 · λ_max`` are round-off of double
#: precision after a few thousand updates, anything below is a bug.
PSD_TOLERANCE = 1e-9
#: Largest condition number of the linear triangulation system (was
#: ``msckf.tri_max_condition``): 1e6 keeps the low-parallax features (0.2°) whose depth is
#: still determined to double precision with a margin of 1e10.
TRI_MAX_CONDITION = 1e6
#: Levenberg-Marquardt iterations of the inverse-depth refinement (was
#: ``msckf.tri_gn_iterations``): it converges quadratically from the linear solution; 10
#: leave the step below 1e-12 on every feature of the test drives.
TRI_GN_ITERATIONS = 10


def _window_fits(c: MsckfConfig) -> bool:
    return c.visual.min_observations <= c.max_clones + 1


def _depths(c: MsckfConfig) -> bool:
    return c.visual.max_depth_m > c.tri_min_depth_m


@dataclass(frozen=True)
class MsckfConfig(BackendSections):
    """Options of :class:`gpsvwo.backends.msckf.MsckfBackend` (tuning only; calibration apart).

    Attributes:
        variant: how GPS is used (paper Sec. V), composed from the root's ``variant``.
        init: the V→E initialization (the root's ``init``).
        gps: GPS fusion and the GPS bias (the root's ``gps``).
        recovery: divergence recovery (the root's ``recovery``).
        visual: feature tracks (the root's ``visual``).
        extrinsic: the part of ``R_E_V = Rz(yaw) Ry(pitch) Rx(roll)`` estimated online by
            ``gps-vwo`` (eq. 7): one active angle, or ``3dof`` (a full right perturbation).
        max_clones: sliding-window size N (eq. 1): clones kept after marginalization.
        gps_iterations: iterations of the GPS update in the nonlinear regime (see
            ``gps.gate_nonlinearity``): an iterated EKF that moves the mean to the posterior
            mode instead of a linearized step; 1 = plain EKF. In the linear regime one EKF
            step is taken.
        visual_chi2_prob: chi² gate probability of each feature's projected residual.
        tri_min_parallax_deg: smallest angle between the anchor bearing and another bearing.
        tri_min_depth_m: nearest admissible depth in every camera, m.
        tri_max_reprojection_px: largest reprojection error after refinement, px.
        fej_with_gps: keep the first-estimate Jacobians once GPS fixes are fused (after the
            alignment in ``gps-vwo`` and ``gps-vwo-fixed``). Off by default: GPS makes
            global translation and heading observable, so there is no VWO nullspace left to
            protect, while every fused fix moves the clones away from their first
            estimates (the alignment's ``p_E_V`` uncertainty alone, metres, is folded into
            them), and visual Jacobians at those stale points no longer match residuals
            taken at the current ones (docs/msckf.md, "First-estimate Jacobians").
    """

    SECTION: ClassVar[str] = "msckf"
    #: ``recovery.pose_sigma_m`` when it is ``None``: the smallest 1-sigma added to every
    #: position at a recovery, m (the streak's mean residual is used when larger).
    RECOVERY_POSE_SIGMA_M: ClassVar[float] = 10.0
    RULES: ClassVar[tuple[Rule, ...]] = (
        Rule("max_clones", _window_fits,
             "must be >= visual.min_observations - 1, got {max_clones}"),
        Rule("tri_min_depth_m", _depths, "must be below visual.max_depth_m, got "
             "{tri_min_depth_m}"),
    )

    variant: Variant = composed(lambda: Variant.GPS_VWO, "variant")
    init: InitConfig = composed(InitConfig, "init")
    gps: GpsConfig = composed(GpsConfig, "gps")
    recovery: RecoveryConfig = composed(RecoveryConfig, "recovery")
    visual: VisualConfig = composed(VisualConfig, "visual")
    extrinsic: ExtrinsicParam = ExtrinsicParam.YAW
    max_clones: Annotated[int, Range(ge=2)] = 11
    gps_iterations: Annotated[int, Range(ge=1)] = 5
    visual_chi2_prob: Annotated[float, Range(gt=0, lt=1)] = 0.95
    tri_min_parallax_deg: Annotated[float, Range(ge=0)] = 0.2
    tri_min_depth_m: Annotated[float, Range(gt=0)] = 0.5
    tri_max_reprojection_px: Annotated[float, Range(gt=0)] = 5.0
    fej_with_gps: bool = False


    @property
    def estimates_extrinsic(self) -> bool:
        """Whether the extrinsic rotation is part of the filter state after initialization."""
        return self.variant is Variant.GPS_VWO
