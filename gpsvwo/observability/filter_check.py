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

The drive ``gpsvwo observability --method filter`` runs (``gpsvwo.testing.drive``, through
``gpsvwo.commands.observability``) is noise-free by default, while the filter still weights
its measurements with their nominal noise: the estimate then stays at the truth and the
filter's Jacobians are those of the true trajectory, so ``I`` is exactly the linearized
system's information. With noise the Jacobians move with the estimate, and information along
an unobservable direction is the signature of an inconsistent filter.

This module imports neither ``frontend`` nor ``backends`` (docs/architecture.md): it takes the
drive's events as opaque records and reaches the filter through the :class:`FilterProbe`
protocol. ``gpsvwo.commands.observability`` holds the MSCKF probe and the drive.
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Sequence
from dataclasses import dataclass, field
from typing import Any, Protocol

import numpy as np
import scipy.linalg

from gpsvwo.errors import ConfigError, NumericalError
from gpsvwo.geometry import FloatArray, rot_from_ypr, so3_log
from gpsvwo.observability.core import analyze_matrix
from gpsvwo.observability.model import Parameterization
from gpsvwo.observability.naming import Block, BlockKind, TangentLayout
from gpsvwo.observability.report import ObservabilityReport

__all__ = [
    "FilterProbe",
    "FilterCheck",
    "information_added",
    "analyze_filter_covariance",
    "run_filter_check",
]

NS = 1_000_000_000


# --------------------------------------------------------------------------- the check
class FilterProbe(Protocol):
    """A running filter as the check sees it (see ``gpsvwo.commands.observability.MsckfProbe``).

    The extrinsic's error state must be the 1-DoF active angle (additive) or the right
    perturbation of ``R_E_V`` (3-DoF); the pose's ``(δθ, δp)`` with ``R = R̂ Exp(δθ)``,
    ``p = p̂ + δp`` (the conventions of :mod:`~gpsvwo.observability.naming`).
    """

    def process(self, record: Any) -> None:
        """Feed one event (a keyframe or a GPS fix) to the filter."""
        ...

    def add_anchor(self) -> bool:
        """Append the anchor copy of the first pose once the filter has a state.

        Returns:
            Whether the anchor exists (call after every event until it does).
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
    if hasattr(record, "stamp_ns"):  # keyframes only (a GPS event's fix carries its stamp)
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

    Feeds every event to ``probe``, appends the anchor copy as soon as the filter has a
    state, records the extrinsic's sigma at every keyframe, then calls
    :func:`analyze_filter_covariance` on the prior and the final joint covariance.

    Args:
        probe: the running filter (e.g. ``gpsvwo.commands.observability.MsckfProbe``).
        records: the drive's events in time order (keyframes carry ``stamp_ns``).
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
