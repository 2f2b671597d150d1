"""The configuration sections both back-ends compose: ``init``, ``gps`` (with ``gps.bias``),
``recovery`` and ``visual``, and the constants that replaced keys nobody should tune.

Each idea has one name and one default: the MSCKF and the smoother read the same section
object (the root :class:`gpsvwo.run_config.Config` holds one copy and composes it into
``msckf`` and ``smoother``), so a filter-against-smoother comparison runs the same
initialization, GPS model and recovery by construction. A constant below was a key whose
better value was measured (the value it keeps is that one) or a numerical setting with a
derivation instead of a measurement; its docstring says which.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Annotated, ClassVar, Literal

from gpsvwo.backends.base import Variant
from gpsvwo.config import Each, Range, Rule, Section

__all__ = [
    "BackendSections",
    "GpsBiasConfig",
    "GpsConfig",
    "InitConfig",
    "RecoveryConfig",
    "VisualConfig",
]

_Pos = Annotated[float, Range(gt=0)]
_NonNeg = Annotated[float, Range(ge=0)]
_Prob = Annotated[float, Range(gt=0, le=1)]
_Angle = Annotated[float, Range(ge=-180, le=180)]


def _max_after_min(c: InitConfig) -> bool:
    return c.max_distance_m >= c.min_distance_m


@dataclass(frozen=True)
class InitConfig(Section):
    """The V→E initialization, shared by both back-ends (``gpsvwo.backends.common.gps_init``).

    Attributes:
        min_fixes: GPS fixes K collected before the V→E alignment.
        min_distance_m: distance D the antenna must have travelled (in V) before it, m. With
            consumer GPS 20 m leave a yaw of ~10° (1-sigma) and 40 m ~5°
            (``benchmarks/msckf/alignment_consistency.py``); the covariance says so.
        max_yaw_sigma_deg: the alignment waits (counted in ``warnings.alignment_deferred``)
            until its yaw sigma is below this, deg; ``None``: it starts after ``min_fixes``
            and ``min_distance_m``. A consumer GPS error of a few metres correlated over a
            minute leaves a yaw sigma of ~10° after 20 m; the fixes that follow such a start
            are outside the linear regime (``gps.gate_nonlinearity``), and a multipath jump
            among them can turn the yaw, which ``gps-vwo-fixed`` then keeps for the whole run.
            Below 3° the linearization error ``½ (3σ)² |p|`` is about a metre at 100 m.
        max_distance_m: ... but the alignment starts anyway once the antenna has travelled
            this far in V, m (a track or a receiver that never gets there).
        alignment: ``se3`` (the paper), ``4dof`` (yaw + translation; pitch = roll = 0) or
            ``auto``: SE(3), unless the alignment's pitch or roll sigma exceeds
            ``max_tilt_sigma_deg`` (or SE(3) is degenerate), then 4-DoF.
        max_tilt_sigma_deg: see ``alignment``, deg.
        tilt_sigma_deg: 1-sigma given to pitch and roll after a 4-DoF alignment, deg.
        yaw_error_deg: start the extrinsic from the TRUE ``R_E_V`` (backend argument
            ``initial_extrinsic``) with this yaw perturbation (paper Sec. V-A), deg. ``None``:
            no perturbation. Any of the three set selects the truth start.
        pitch_error_deg: as ``yaw_error_deg``, for pitch (the smoother holds it fixed).
        roll_error_deg: as ``yaw_error_deg``, for roll (the smoother holds it fixed).
        perturbed_sigma_deg: 1-sigma of every estimated extrinsic angle after a truth start
            (default 180/√3 deg: the std of a uniform error on [-180, 180]), deg.
        pose_sigma_rad: prior 1-sigma of the attitude at the first keyframe, rad. V is
            defined as O there, so the default fixes the gauge (V anchored); the
            observability analysis frees V with a large one.
        pose_sigma_m: prior 1-sigma of the position at the first keyframe, m (likewise).
    """

    SECTION: ClassVar[str] = "init"
    RULES: ClassVar[tuple[Rule, ...]] = (
        Rule(
            "max_distance_m",
            _max_after_min,
            "must be >= init.min_distance_m = {min_distance_m}, got {max_distance_m}",
        ),
    )

    min_fixes: Annotated[int, Range(ge=3)] = 10
    min_distance_m: _NonNeg = 20.0
    max_yaw_sigma_deg: _Pos | None = 3.0
    max_distance_m: _NonNeg = 300.0
    alignment: Literal["se3", "4dof", "auto"] = "auto"
    max_tilt_sigma_deg: _Pos = 3.0
    tilt_sigma_deg: _Pos = 2.0
    yaw_error_deg: _Angle | None = None
    pitch_error_deg: _Angle | None = None
    roll_error_deg: _Angle | None = None
    perturbed_sigma_deg: _Pos = 180.0 / math.sqrt(3.0)
    pose_sigma_rad: _Pos = 1e-6
    pose_sigma_m: _Pos = 1e-6

    @property
    def perturbed_start(self) -> bool:
        """Whether the extrinsic starts from the true one plus a perturbation (Sec. V-A)."""
        return any(
            v is not None for v in (self.yaw_error_deg, self.pitch_error_deg, self.roll_error_deg)
        )


def _sigmas_when_on(c: GpsBiasConfig) -> bool:
    return not c.enabled or (c.sigma_h_m > 0 and c.sigma_v_m > 0)


@dataclass(frozen=True)
class GpsBiasConfig(Section):
    """The slowly varying part of the GPS error, a state ``b_E_G`` in both back-ends.

    A 3-D first-order Gauss-Markov process in E (``z = h(x) + b + n``), modelled in the fused
    variants and in the alignment's covariance of every variant (the bias is the
    receiver's). The defaults bound a poor single-frequency consumer receiver in an urban
    canyon (docs/msckf.md, "GPS bias"): up to ~10 m horizontally, more vertically
    (VDOP > HDOP), correlated over about a minute; each axis is capped by the receiver's
    reported sigma (always: docs/msckf.md "GPS bias"), so the level itself comes from its reports.

    Attributes:
        sigma_h_m: stationary 1-sigma of each horizontal bias axis (the upper bound of the
            cap), m.
        sigma_v_m: stationary 1-sigma of the vertical bias (likewise), m.
        tau_s: correlation time, s. 0 turns the bias off: the fixes are white noise, as in
            the paper (the smoother then adds no bias variables).
        cap_window_s: the cap uses the largest sigma the receiver reported over this window,
            s (0: the fix's own sigma; default 2 ``tau_s``). A bias correlated over
            ``tau_s`` cannot shrink within seconds, but a consumer receiver's reported sigma
            does: it is optimistic (a few times too small) for tens of seconds at a time, and
            a cap that followed it would collapse the bias there and hand it to the position.
    """

    SECTION: ClassVar[str] = "gps.bias"
    RULES: ClassVar[tuple[Rule, ...]] = (
        Rule(
            "sigma_h_m",
            _sigmas_when_on,
            "the bias sigmas must be > 0 while the bias is on (gps.bias.tau_s > 0)",
        ),
    )

    sigma_h_m: _NonNeg = 10.0
    sigma_v_m: _NonNeg = 12.0
    tau_s: _NonNeg = 60.0
    cap_window_s: _NonNeg = 120.0

    @property
    def enabled(self) -> bool:
        """Whether the bias is modelled (``tau_s > 0``)."""
        return self.tau_s > 0

    @property
    def sigma(self) -> tuple[float, float, float]:
        """(east, north, up) stationary 1-sigma of the bias, m."""
        return (self.sigma_h_m, self.sigma_h_m, self.sigma_v_m)


@dataclass(frozen=True)
class GpsConfig(Section):
    """How both back-ends use the GPS fixes after the initialization.

    Attributes:
        covariance: where a fix's covariance comes from: ``fix`` (``covariance_enu``; falls
            back to ``sigma_m`` when not finite/positive) or ``config``.
        sigma_m: (east, north, up) 1-sigma used when the covariance comes from the config, m.
        chi2_prob: chi² gate probability of a fix (3 dof); 1 suspends the gate.
        gate_nonlinearity: a fix is in the nonlinear regime (MSCKF: iterated update; both: the
            loose gate ``nonlinear_chi2_prob``) while the second-order term of the extrinsic
            rotation at 3 sigma, ``½ (3 σ_e)² |p_V_G|``, exceeds this many sigmas of the
            innovation without the extrinsic's share (fix noise, pose and bias uncertainty;
            :func:`gpsvwo.backends.common.gps_init.nonlinear_regime`): a residual that large
            is the linearization's error, not an outlier, and the 95% linearized gate would
            reject every fix of a large-error start (Sec. V-A).
        nonlinear_chi2_prob: gate probability in that nonlinear regime. The chi² uses ``S``
            with the second-order term, so it stays meaningful for large extrinsic errors; a
            very high probability keeps a large-error start converging while multipath jumps
            (tens of metres) cannot rotate a loosely known extrinsic. 1 suspends the gate
            there (a 200 m jump then got in and sent a wheel+GPS smoother run 173 km away).
        second_order: add the covariance of the extrinsic rotation's second-order term to the
            fix's noise while the extrinsic is uncertain
            (:func:`gpsvwo.backends.msckf.models.extrinsic_second_order_cov`,
            ``factors.yaw_second_order_cov``).
        degraded_after_s: status DEGRADED after this long without an accepted fix, s.
        bias: the GPS bias model.
    """

    SECTION: ClassVar[str] = "gps"

    covariance: Literal["fix", "config"] = "fix"
    sigma_m: Annotated[tuple[float, float, float], Each(Range(gt=0))] = (1.0, 1.0, 2.0)
    chi2_prob: _Prob = 0.95
    gate_nonlinearity: _Pos = 1.0
    nonlinear_chi2_prob: _Prob = 0.9999
    second_order: bool = True
    degraded_after_s: _Pos = 10.0
    bias: GpsBiasConfig = field(default_factory=GpsBiasConfig)


@dataclass(frozen=True)
class RecoveryConfig(Section):
    """Divergence recovery, shared by both back-ends (docs/msckf.md and docs/smoother.md,
    "Recovery").

    A streak of fixes the estimator refuses (chi²-rejected; in the smoother also those the
    robust loss down-weights) is taken as divergence; the estimator first re-solves the
    extrinsic's yaw and translation from the newest half of the streak's fixes against the
    odometry (always; ``gps-vwo`` only, ``gps-vwo-fixed`` keeps its
    extrinsic), then loosens its position (and the yaw when no re-alignment was usable) so
    that GPS pulls it back.

    Attributes:
        streak_s: a streak must last this long (no accepted fix in between) to count as
            divergence, s. GPS multipath jumps last seconds; they must stay below it.
            0 turns recovery off.
        streak_min_rejects: and hold at least this many refused fixes.
        pose_sigma_m: position 1-sigma given at a recovery, m. The MSCKF adds at least this
            to every position (the streak's mean residual when larger); the smoother raises
            the re-anchored pose's position sigma (and the ``p_E_V`` offset's) to at least
            this. ``None``: each back-end's own default, 10 m for the MSCKF and 5 m for the
            smoother (``MsckfConfig.RECOVERY_POSE_SIGMA_M``,
            ``SmootherConfig.RECOVERY_POSE_SIGMA_M``).
        yaw_sigma_deg: yaw 1-sigma given at a recovery without a usable re-alignment
            (``gps-vwo`` only; ``gps-vwo-fixed`` keeps its extrinsic), deg.
        settle_s: status stays DEGRADED this long after a recovery, s.
        realign_max_rmse_m: a re-alignment whose RMS residual is larger is not used (the
            odometry itself is inconsistent over the fixes), m.
        realign_min_sigma_deg: smallest 1-sigma of the re-solved extrinsic angle(s), deg.
    """

    SECTION: ClassVar[str] = "recovery"

    streak_s: _NonNeg = 20.0
    streak_min_rejects: Annotated[int, Range(ge=1)] = 10
    pose_sigma_m: _Pos | None = None
    yaw_sigma_deg: _Pos = 10.0
    settle_s: _NonNeg = 5.0
    realign_max_rmse_m: _Pos = 5.0
    realign_min_sigma_deg: _Pos = 1.0

    @property
    def enabled(self) -> bool:
        """Whether reject streaks are watched (``streak_s > 0``)."""
        return self.streak_s > 0


@dataclass(frozen=True)
class VisualConfig(Section):
    """How both back-ends use the front-end's feature tracks.

    Attributes:
        pixel_sigma_px: 1-sigma of a feature observation on the undistorted image, px.
        max_features: features used per keyframe, longest tracks first; the others wait or
            are dropped.
        min_observations: fewest keyframes a track must be seen in to be used.
        max_depth_m: farthest admissible landmark, m (MSCKF: depth in the anchor camera;
            smoother: ``SmartProjectionParams.setLandmarkDistanceThreshold``).
    """

    SECTION: ClassVar[str] = "visual"

    pixel_sigma_px: _Pos = 1.0
    max_features: Annotated[int, Range(ge=1)] = 100
    min_observations: Annotated[int, Range(ge=2)] = 3
    max_depth_m: _Pos = 150.0


class BackendSections(Section):
    """Base of both back-end configs: what they derive from the composed sections.

    A subclass is a frozen dataclass with the fields ``variant``, ``init``, ``gps`` and
    ``recovery`` and sets ``RECOVERY_POSE_SIGMA_M``, its default of ``recovery.pose_sigma_m``.
    """

    RECOVERY_POSE_SIGMA_M: ClassVar[float] = 0.0
    variant: Variant
    init: InitConfig
    gps: GpsConfig
    recovery: RecoveryConfig

    @property
    def recovery_pose_sigma_m(self) -> float:
        """``recovery.pose_sigma_m``, or the back-end's default when it is ``None``, m."""
        s = self.recovery.pose_sigma_m
        return self.RECOVERY_POSE_SIGMA_M if s is None else s

    @property
    def bias_enabled(self) -> bool:
        """Whether the GPS bias is modelled (``gps.bias.enabled``): in the V→E alignment's
        covariance of every variant (the bias is the receiver's, whether or not the fixes are
        fused afterwards; without it the VWO variant's alignment took white fixes' sigma and
        placed the odometry in E up to 24° off on the rendered outage-s1 drive), and as a
        state of the fused variants."""
        return self.gps.bias.enabled

    @property
    def fuses_gps(self) -> bool:
        """Whether GPS fixes are fused after the initialization."""
        return self.variant is not Variant.VWO

    @property
    def models_gps_bias(self) -> bool:
        """Whether the fused fixes carry the Gauss-Markov bias (a state, a variable)."""
        return self.fuses_gps and self.bias_enabled
