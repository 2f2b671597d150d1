"""The GPS-fusion policy both back-ends apply: what to do with a fix, and with which noise.

A back-end places a fix at one of its poses, predicts it and fuses it its own way (an EKF
update in the MSCKF, a factor in the smoother). What it does with it is decided here, the
same for both (docs/architecture.md, "One GPS-fusion policy"):

1. **Placement** (:func:`placement`): a fix before the first keyframe, or whose keyframe
   the back-end no longer holds, is skipped and counted.
2. **Initialization** (:func:`start`, :func:`align`): before the V→E extrinsic exists a fix
   starts it from the truth (a perturbed start, paper Sec. V-A; that fix is then fused)
   or goes to the shared aligner, which solves once it has enough fixes (deferred or
   failed solutions are counted; those fixes are not fused again).
3. **Fusion** only in the fused variants (``not fuses_gps``: skipped, counted).
4. **Gate** (:meth:`GpsPolicy.gate`): the chi² gate at ``chi2_prob``, loosened to
   ``nonlinear_chi2_prob`` in the extrinsic's nonlinear regime
   (:func:`gpsvwo.backends.common.gps_init.nonlinear_regime`), where a large residual is the
   linearization's error, not an outlier (the fix is then fused without a robust loss).
5. **Second-order noise** (:meth:`GpsPolicy.second_order`) while the extrinsic is estimated.
6. **Bias cap** (:meth:`GpsPolicy.bias_sigma`): the GPS bias's sigma is capped by the
   largest sigma the receiver reported over a window.
7. **Outcome and rejection streak** (:meth:`GpsPolicy.classify`, :meth:`GpsPolicy.record`):
   rejected (and, with a robust loss, down-weighted) fixes count as bad; a streak of them
   long enough in time and number is a divergence.
8. **Realign and recover** (:meth:`GpsPolicy.recovery_plan`): the extrinsic's yaw and
   translation re-solved from the streak's newest fixes, and the sigmas the back-end gives
   its state after the recovery.

The parameters come from each back-end's config through :func:`params_from_config` (the
one place that maps the shared sections' keys onto the policy's); each back-end's
``policy_params`` names only the four settings where the back-ends differ. The shared
aligner comes from the config through :func:`aligner_from_config`, and every fix enters
through :func:`receive_fix`.
"""

from __future__ import annotations

import math
from collections import Counter
from dataclasses import dataclass
from enum import Enum
from typing import TYPE_CHECKING, Protocol

import numpy as np
from numpy.typing import ArrayLike, NDArray

from gpsvwo.backends.common.gps_init import (
    AlignmentDeferred,
    GpsAligner,
    GpsAlignment,
    Realignment,
    SigmaWindow,
    nonlinear_regime,
    realign_extrinsic,
)
from gpsvwo.errors import AlignmentError
from gpsvwo.geodesy import GeodeticPoint, LocalFrame
from gpsvwo.types import GpsFix

if TYPE_CHECKING:
    from gpsvwo.backends.config import BackendSections, GpsConfig

F64 = NDArray[np.float64]

__all__ = [
    "Gate",
    "GpsPolicy",
    "GpsPolicyParams",
    "Outcome",
    "RecoveryPlan",
    "Skip",
    "Start",
    "Streak",
    "StreakPair",
    "align",
    "aligner_from_config",
    "fix_covariance",
    "fix_in_E",
    "params_from_config",
    "placement",
    "receive_fix",
    "start",
]

StreakPair = tuple[int, F64, F64, F64]
"""A bad fix kept for a re-alignment: (stamp ns, antenna in V (3,), fix in E (3,), its
(east, north, up) sigma (3,))."""

_MAX_PAIRS = 2000  # bad fixes kept for a re-alignment (400 s of 5 Hz fixes)


class Skip(Enum):
    """A fix that is not fused; the value is the diagnostics counter both back-ends keep."""

    BEFORE_FIRST_KEYFRAME = "gps_before_first_keyframe"
    UNPLACEABLE = "gps_unplaceable"
    NOT_FUSED = "gps_not_fused"
    ALIGNMENT_DEFERRED = "alignment_deferred"
    ALIGNMENT_FAILED = "alignment_failed"


class Start(Enum):
    """What a fix does for the V→E initialization."""

    DONE = "done"  # the extrinsic exists: fuse the fix
    FROM_TRUTH = "from_truth"  # start from the perturbed truth, then fuse the fix
    COLLECT = "collect"  # give the fix to the aligner


class Outcome(Enum):
    """A gated fix: fused as an inlier, fused but down-weighted by the robust loss, or
    rejected."""

    INLIER = "inlier"
    DOWNWEIGHTED = "downweighted"
    REJECTED = "rejected"


@dataclass(frozen=True)
class GpsPolicyParams:
    """The policy's settings, read from a back-end's config by its ``policy_params``.

    Attributes:
        chi2_prob: chi² gate probability (3 dof); 1 turns the gate off.
        nonlinear_chi2_prob: the gate in the extrinsic's nonlinear regime; 1: no gate.
        gate_nonlinearity: ``k`` of :func:`~gpsvwo.backends.common.gps_init.nonlinear_regime`.
        second_order: add the extrinsic's second-order term to the fix's noise.
        robust_k: the robust loss's threshold in whitened sigmas: a fused fix with
            ``NIS > k²`` (gate on) is down-weighted and counts as bad; None: no robust loss
            (only rejected fixes count).
        recovery: whether a streak of bad fixes triggers a recovery (it is counted either
            way).
        streak_s: the streak must span at least this long, s.
        streak_min: ... and hold at least this many bad fixes.
        realign_min_fixes: fewest fixes of a re-alignment (the initializer's ``K``).
        realign_min_distance_m: shortest antenna path of one (the initializer's ``D``), m.
        realign_max_rmse_m: a re-alignment with a larger RMS residual is not used, m.
        realign_min_sigma_deg: the extrinsic's smallest sigma after a re-alignment, deg.
        recovery_sigma_m: position 1-sigma (at least) after a recovery, m.
        recovery_yaw_sigma_deg: extrinsic 1-sigma after a recovery without re-alignment
            (added, or as a floor: the back-end's way), deg.
        recovery_sigma_from_residual: the position sigma is at least the streak's mean
            residual (the re-alignment's RMS after one).
        settle_s: the estimates stay DEGRADED this long after a recovery, s.
        degraded_after_s: ... and after this long without an accepted fix, s.
        bias_cap: cap the GPS bias's sigma by the fix's reported one (the bias modelled
            and ``gps_bias_cap_by_fix``).
        bias_cap_window_s: the cap uses the largest sigma reported over this window, s.
    """

    chi2_prob: float
    nonlinear_chi2_prob: float
    gate_nonlinearity: float
    second_order: bool
    robust_k: float | None
    recovery: bool
    streak_s: float
    streak_min: int
    realign_min_fixes: int
    realign_min_distance_m: float
    realign_max_rmse_m: float
    realign_min_sigma_deg: float
    recovery_sigma_m: float
    recovery_yaw_sigma_deg: float
    recovery_sigma_from_residual: bool
    settle_s: float
    degraded_after_s: float
    bias_cap: bool
    bias_cap_window_s: float


@dataclass(frozen=True)
class Gate:
    """The gate of one fix.

    Attributes:
        prob: the chi² probability to gate at (None: not gated).
        threshold: the NIS threshold (3 dof; inf when not gated).
        nonlinear: the fix is in the extrinsic's nonlinear regime (counted ``gps_ungated``;
            the MSCKF iterates its update).
        robust: whether a robust loss applies (a finite gate; an ungated fix's residual is
            the linearization's, not an outlier's).
    """

    prob: float | None
    threshold: float
    nonlinear: bool
    robust: bool


@dataclass(frozen=True)
class Streak:
    """A streak of bad fixes that calls for a recovery.

    Attributes:
        n: bad fixes in it.
        span_s: from its first fix to its last, s.
        mean_residual_m: norm of the mean residual of its fixes, m (0 when not given).
    """

    n: int
    span_s: float
    mean_residual_m: float


@dataclass(frozen=True)
class RecoveryPlan:
    """What a recovery gives the state.

    Attributes:
        realignment: the re-solved extrinsic, or None (not asked, not possible).
        extrinsic_sigma_rad: the extrinsic's sigma: the re-alignment's (at least
            ``realign_min_sigma_deg``), or ``recovery_yaw_sigma_deg`` without one.
        position_sigma_m: the positions' sigma (at least ``recovery_sigma_m``).
    """

    realignment: Realignment | None
    extrinsic_sigma_rad: float
    position_sigma_m: float


class _Aligner(Protocol):
    def add(
        self, stamp_ns: int, p_V_G: ArrayLike, p_E_G: ArrayLike, sigma_m: ArrayLike = ...
    ) -> None: ...

    def ready(self) -> bool: ...

    def solve(self) -> GpsAlignment: ...


def placement(has_keyframe: bool, placed: bool) -> Skip | None:
    """Whether a fix can be placed: after the first keyframe, at a pose the back-end holds."""
    if not has_keyframe:
        return Skip.BEFORE_FIRST_KEYFRAME
    if not placed:
        return Skip.UNPLACEABLE
    return None


def fix_in_E(frame: LocalFrame | None, fix: GpsFix) -> tuple[LocalFrame, F64]:
    """E (the frame given, or one at this fix when None: the first fix is E's origin) and
    the fix's position in it (3,), m."""
    if frame is None:
        frame = LocalFrame(GeodeticPoint(fix.lat_deg, fix.lon_deg, fix.alt_m))
    z_E = np.asarray(frame.to_enu(fix.lat_deg, fix.lon_deg, fix.alt_m), dtype=np.float64)
    return frame, z_E.reshape(3)


def start(initialized: bool, has_truth: bool) -> Start:
    """What a fix does for the initialization: nothing once the extrinsic exists; a
    perturbed start begins from the truth at the first fix; otherwise the aligner."""
    if initialized:
        return Start.DONE
    return Start.FROM_TRUTH if has_truth else Start.COLLECT


def align(
    aligner: _Aligner,
    stamp_ns: int,
    p_V_G: F64,
    z_E: F64,
    sigma_m: F64,
    counts: Counter[str],
) -> GpsAlignment | None:
    """Give one pair to the aligner (counted in ``counts["gps_init"]``); its solution once
    it is ready and solves (a deferred or failed solution is counted under its
    :class:`Skip`: :attr:`Skip.ALIGNMENT_DEFERRED`, :attr:`Skip.ALIGNMENT_FAILED`)."""
    aligner.add(stamp_ns, p_V_G, z_E, sigma_m)
    counts["gps_init"] += 1
    if not aligner.ready():
        return None
    try:
        return aligner.solve()
    except AlignmentDeferred:
        counts[Skip.ALIGNMENT_DEFERRED.value] += 1
    except AlignmentError:
        counts[Skip.ALIGNMENT_FAILED.value] += 1
    return None


def fix_covariance(fix: GpsFix, mode: str, sigma_m: tuple[float, float, float]) -> tuple[F64, bool]:
    """The fix's covariance in E, m², and whether it came from the config.

    ``mode`` ``fix``: the fix's own ``covariance_enu`` when finite and positive definite;
    otherwise (or ``config``) ``diag(sigma_m²)``.
    """
    if mode == "fix":
        C = fix.covariance_enu
        if np.all(np.isfinite(C)):
            C = 0.5 * (C + C.T)
            try:
                np.linalg.cholesky(C)
                return np.asarray(C, dtype=np.float64), False
            except np.linalg.LinAlgError:
                pass
    return np.diag(np.square(np.asarray(sigma_m, dtype=np.float64))), True


def params_from_config(
    cfg: BackendSections,
    *,
    robust_k: float | None,
    recovery_sigma_from_residual: bool,
    bias_cap: bool,
) -> GpsPolicyParams:
    """The policy's parameters from a back-end's shared sections (``init``, ``gps``,
    ``recovery``); the keyword arguments are the settings each back-end chooses itself."""
    return GpsPolicyParams(
        chi2_prob=cfg.gps.chi2_prob,
        nonlinear_chi2_prob=cfg.gps.nonlinear_chi2_prob,
        gate_nonlinearity=cfg.gps.gate_nonlinearity,
        second_order=cfg.gps.second_order,
        robust_k=robust_k,
        recovery=cfg.recovery.enabled,
        streak_s=cfg.recovery.streak_s,
        streak_min=cfg.recovery.streak_min_rejects,
        realign_min_fixes=cfg.init.min_fixes,
        realign_min_distance_m=cfg.init.min_distance_m,
        realign_max_rmse_m=cfg.recovery.realign_max_rmse_m,
        realign_min_sigma_deg=cfg.recovery.realign_min_sigma_deg,
        recovery_sigma_m=cfg.recovery_pose_sigma_m,
        recovery_yaw_sigma_deg=cfg.recovery.yaw_sigma_deg,
        recovery_sigma_from_residual=recovery_sigma_from_residual,
        settle_s=cfg.recovery.settle_s,
        degraded_after_s=cfg.gps.degraded_after_s,
        bias_cap=bias_cap,
        bias_cap_window_s=cfg.gps.bias.cap_window_s,
    )


def aligner_from_config(cfg: BackendSections) -> GpsAligner:
    """The shared V→E initializer of a back-end (``init`` and, when the bias is modelled,
    the Gauss-Markov bias of ``gps.bias`` in the alignment's covariance)."""
    bias_on = cfg.bias_enabled
    return GpsAligner(
        cfg.init.min_fixes,
        cfg.init.min_distance_m,
        cfg.init.alignment,
        cfg.init.max_tilt_sigma_deg,
        cfg.init.tilt_sigma_deg,
        bias_sigma_m=cfg.gps.bias.sigma if bias_on else None,
        bias_tau_s=cfg.gps.bias.tau_s if bias_on else None,
        bias_cap_by_fix=True,
        bias_cap_window_s=cfg.gps.bias.cap_window_s,
        max_yaw_sigma_deg=cfg.init.max_yaw_sigma_deg,
        max_distance_m=cfg.init.max_distance_m,
    )


def receive_fix(
    policy: GpsPolicy,
    frame: LocalFrame | None,
    fix: GpsFix,
    gps: GpsConfig,
    counts: Counter[str],
) -> tuple[LocalFrame, F64, F64]:
    """A placed fix's entry: E (:func:`fix_in_E`), its position in E (3,), m, and its
    covariance (:func:`fix_covariance`; one from the config counted in
    ``counts["gps_cov_config"]``), m², its sigmas noted by the policy (the bias cap)."""
    frame, z_E = fix_in_E(frame, fix)
    R_gps, from_config = fix_covariance(fix, gps.covariance, gps.sigma_m)
    counts["gps_cov_config"] += int(from_config)
    policy.note_fix(fix.stamp_ns, np.sqrt(np.diag(R_gps)))
    return frame, z_E, R_gps


def _chi2_3(prob: float) -> float:
    """The ``prob`` quantile of chi²(3) (inf for ``prob >= 1``)."""
    if prob < 1.0:
        from scipy.stats import chi2

        return float(chi2.ppf(prob, 3))
    return math.inf


class GpsPolicy:
    """The decisions on GPS fixes, and the state they need (the bias cap's window, the
    streak of bad fixes).

    Args:
        params: the settings (a back-end's ``policy_params(config)``).
    """

    def __init__(self, params: GpsPolicyParams) -> None:
        self.params = p = params
        self._gate = Gate(p.chi2_prob, _chi2_3(p.chi2_prob), False, p.chi2_prob < 1.0)
        nl = p.nonlinear_chi2_prob
        self._gate_nl = Gate(nl if nl < 1.0 else None, _chi2_3(nl), True, nl < 1.0)
        self._fix_sigmas = SigmaWindow(p.bias_cap_window_s)
        self._n = 0
        self._t0: int | None = None
        self._r_sum = np.zeros(3)
        self._pairs: list[StreakPair] = []
        self.longest_streak = 0

    # ------------------------------------------------------------------ gate and noise
    def gate(self, sigma_e_rad: float | None, p_norm_m: float, sigma_ref_m: float) -> Gate:
        """The gate of a fix: loosened in the extrinsic's nonlinear regime.

        Args:
            sigma_e_rad: the largest 1-sigma of the estimated extrinsic angle(s), rad (None:
                the extrinsic is not estimated).
            p_norm_m: the antenna's distance from V's origin the back-end's model uses, m.
            sigma_ref_m: the smallest 1-sigma of the innovation without the extrinsic's
                share, m.
        """
        if sigma_e_rad is not None and nonlinear_regime(
            sigma_e_rad, p_norm_m, sigma_ref_m, self.params.gate_nonlinearity
        ):
            return self._gate_nl
        return self._gate

    def second_order(self, extrinsic_estimated: bool) -> bool:
        """Whether the extrinsic's second-order term joins the fix's noise."""
        return self.params.second_order and extrinsic_estimated

    def classify(self, nis: float, gate: Gate) -> Outcome:
        """A fix's outcome from its NIS: rejected beyond the gate; down-weighted beyond the
        robust threshold (a gated fix, with a robust loss); else an inlier."""
        if not nis <= gate.threshold:
            return Outcome.REJECTED
        k = self.params.robust_k
        if k is not None and math.isfinite(gate.threshold) and nis > k**2:
            return Outcome.DOWNWEIGHTED
        return Outcome.INLIER

    # ------------------------------------------------------------------ GPS bias
    def note_fix(self, stamp_ns: int, sigma_m: F64) -> None:
        """Remember a fix's reported sigma for the bias cap."""
        if self.params.bias_cap:
            self._fix_sigmas.max(stamp_ns, sigma_m, add=True)

    def bias_sigma(self, sigma_cfg: F64, current: F64, stamp_ns: int, sigma_m: F64) -> F64:
        """The GPS bias's stationary sigma at a fix: the configured one capped by the largest
        sigma reported over the window (with the cap), else ``current``."""
        if not self.params.bias_cap:
            return current
        return np.minimum(sigma_cfg, self._fix_sigmas.max(stamp_ns, sigma_m))

    # ------------------------------------------------------------------ streaks
    def record(
        self,
        stamp_ns: int,
        outcome: Outcome,
        pair: StreakPair | None = None,
        residual: F64 | None = None,
        *,
        recovery_pending: bool = False,
    ) -> Streak | None:
        """Count a gated fix in the streak of bad ones; the streak once it calls for a
        recovery (then the count restarts; the kept fixes wait for
        :meth:`recovery_plan`).

        Args:
            stamp_ns: the fix's stamp.
            outcome: :meth:`classify`'s.
            pair: the fix for a re-alignment (kept while bad, with ``realign``).
            residual: (3,) its residual, for the streak's mean.
            recovery_pending: a recovery is due that has not used the kept fixes yet: a new
                streak keeps them.
        """
        p = self.params
        if outcome is Outcome.INLIER:
            self.reset_streak()
            return None
        if self._t0 is None:
            self._t0, self._n, self._r_sum = int(stamp_ns), 0, np.zeros(3)
            if not recovery_pending:
                self._pairs = []
        if pair is not None and p.recovery:
            if len(self._pairs) >= _MAX_PAIRS:  # bounded (the newest are kept)
                del self._pairs[: len(self._pairs) // 2]
            self._pairs.append(pair)
        self._n += 1
        if residual is not None:
            self._r_sum = self._r_sum + residual
        self.longest_streak = max(self.longest_streak, self._n)
        span_s = (int(stamp_ns) - self._t0) * 1e-9
        if p.recovery and self._n >= p.streak_min and span_s >= p.streak_s:
            out = Streak(self._n, span_s, float(np.linalg.norm(self._r_sum / self._n)))
            self._n, self._t0 = 0, None
            return out
        return None

    def reset_streak(self) -> None:
        """Forget the streak and its fixes (an inlier, or a recovery)."""
        self._n, self._t0 = 0, None
        self._pairs = []

    def recovery_plan(
        self, R_E_V: F64 | None, p_E_V: F64 | None, *, realign: bool, residual_m: float = 0.0
    ) -> RecoveryPlan:
        """The recovery after a divergence; the streak is then forgotten.

        Args:
            R_E_V, p_E_V: the current extrinsic (None: not initialized).
            realign: re-solve the extrinsic (a streak of bad fixes, with the extrinsic
                estimated).
            residual_m: the streak's mean residual, m (with
                ``recovery_sigma_from_residual``).
        """
        p = self.params
        re = None
        if realign and R_E_V is not None and p_E_V is not None:
            re = self._realign(R_E_V, p_E_V)
        self.reset_streak()
        if re is not None:
            sigma_e = max(re.yaw_sigma_rad, math.radians(p.realign_min_sigma_deg))
            residual_m = re.rmse_m
        else:
            sigma_e = math.radians(p.recovery_yaw_sigma_deg)
        sig = (
            max(p.recovery_sigma_m, residual_m)
            if p.recovery_sigma_from_residual
            else p.recovery_sigma_m
        )
        return RecoveryPlan(re, sigma_e, sig)

    def _realign(self, R_E_V: F64, p_E_V: F64) -> Realignment | None:
        """The 4-DoF re-alignment over the newest half (in time) of the kept fixes: the
        odometry since the fault (the older half may straddle it)."""
        p = self.params
        pairs = self._pairs
        if len(pairs) < 3:
            return None
        t_half = pairs[-1][0] - (pairs[-1][0] - pairs[0][0]) // 2
        use = [q for q in pairs if q[0] >= t_half]
        return realign_extrinsic(
            R_E_V,
            p_E_V,
            np.array([q[1] for q in use]),
            np.array([q[2] for q in use]),
            np.array([q[3] for q in use]),
            min_fixes=p.realign_min_fixes,
            min_distance_m=p.realign_min_distance_m,
            max_rmse_m=p.realign_max_rmse_m,
        )

    # ------------------------------------------------------------------ status
    def settling(self, stamp_ns: int, recovered_ns: int | None) -> bool:
        """Whether an estimate at ``stamp_ns`` is within ``settle_s`` of a recovery (its
        status is then DEGRADED)."""
        return recovered_ns is not None and (stamp_ns - recovered_ns) * 1e-9 < self.params.settle_s

    def stale(self, stamp_ns: int, last_ok_ns: int | None, init_ns: int | None) -> bool:
        """Whether no fix was accepted for ``degraded_after_s`` before ``stamp_ns`` (counted
        from the initialization before the first): the status is then DEGRADED."""
        ref = last_ok_ns if last_ok_ns is not None else init_ns
        return ref is not None and (stamp_ns - ref) * 1e-9 > self.params.degraded_after_s
