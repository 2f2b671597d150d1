"""Umeyama/Horn point-set alignment (SE(3), Sim(3), 4-DoF yaw + translation) and its covariance.

Used by the back-ends' initialization (VWO track -> GPS in E) and by the evaluation (estimate
-> ground truth). Every solver finds the transform that maps ``src`` onto ``dst``::

    dst_i ~ s R src_i + t

in the least-squares sense (S. Umeyama, "Least-squares estimation of transformation
parameters between two point patterns", IEEE TPAMI 13(4), 1991, eqs. (38)-(42); B. K. P.
Horn, "Closed-form solution of absolute orientation using unit quaternions", JOSA A 4, 1987).

Degenerate geometry is detected from the singular values ``sigma_1 >= sigma_2 >= sigma_3`` of
the centred scatter matrix of each point set (RMS spread along its principal axes, m):

* coincident: ``sigma_1 <= COINCIDENT_RTOL * max(1, |centroid|)``;
* collinear (SE(3)/Sim(3) only): ``sigma_2 <= COLLINEAR_RTOL * sigma_1``, which leaves the
  rotation about the line unobservable. This is a numerical guard for the solver only: a
  nearly straight track passes it and still leaves that rotation to the noise. The ATE
  (:func:`gpsvwo.alignment.align_for_ate`) judges the geometry against the
  residual error instead and falls back to 4-DoF;
* 4-DoF needs only a non-zero horizontal (xy) spread, so collinear tracks are fine unless
  they are vertical.

Error-state conventions follow docs/architecture.md: rotation errors are right
perturbations, ``R = R_hat Exp(dtheta)``.
"""

from __future__ import annotations

import enum
import math
from dataclasses import dataclass
from typing import TypeAlias

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy.linalg import cho_factor, cho_solve
from scipy.spatial.transform import Rotation

from gpsvwo.errors import AlignmentError
from gpsvwo.geometry import skew

FloatArray: TypeAlias = NDArray[np.float64]

__all__ = [
    "COINCIDENT_RTOL",
    "COLLINEAR_RTOL",
    "SE3_MIN_CONDITIONING",
    "AlignMode",
    "Alignment",
    "AlignmentChoice",
    "align",
    "align_for_ate",
    "align_se3",
    "align_sim3",
    "align_4dof",
    "alignment_residuals",
    "alignment_covariance",
    "alignment_gain",
    "parse_align_mode",
    "retract",
]

COINCIDENT_RTOL: float = 1e-9
"""Points whose RMS spread is below this fraction of max(1 m, |centroid|) are coincident."""
COLLINEAR_RTOL: float = 1e-6
"""Points whose second principal spread is below this fraction of the first are collinear
(a numerical guard; :data:`SE3_MIN_CONDITIONING` is the test of a
meaningful SE(3) alignment)."""
SE3_MIN_CONDITIONING: float = 5.0
"""Smallest conditioning ``kappa = rho_perp / rmse_se3`` at which an ATE keeps its SE(3)
alignment (:func:`align_for_ate`). ``rho_perp`` is the RMS distance of the points from their
principal axis, ``rmse_se3`` the RMS residual of the SE(3) fit. Residual errors of RMS
``rmse_se3`` can tilt the alignment about that axis by up to about ``1 / kappa`` rad, so 5
bounds the tilt the errors can induce to 0.2 rad (11 deg); docs/evaluation.md derives it."""
_SINGULAR_RTOL = 1e-12  # smallest/largest eigenvalue of the Jacobi-scaled normal matrix


class AlignMode(enum.Enum):
    """Which transform an alignment estimates."""

    SE3 = "se3"
    """Rotation + translation (6 DoF)."""
    SIM3 = "sim3"
    """Rotation + translation + scale (7 DoF)."""
    FOUR_DOF = "4dof"
    """Yaw about z + translation (4 DoF): gravity-aligned frames such as V and E."""
    NONE = "none"
    """Identity: no alignment, the points are compared as they are."""


def _dof(mode: AlignMode) -> int:
    return {AlignMode.SE3: 6, AlignMode.SIM3: 7, AlignMode.FOUR_DOF: 4, AlignMode.NONE: 0}[mode]


@dataclass(frozen=True, slots=True, eq=False)
class Alignment:
    """A similarity transform mapping source points onto destination points.

    ``dst ~ scale * R @ src + t``. For ``src`` in frame B and ``dst`` in frame A this is
    ``R_A_B``, ``p_A_B`` (and a scale for Sim(3)).

    Attributes:
        R: (3, 3) rotation.
        t: (3,) translation, in dst units (m).
        scale: scale factor (1 unless Sim(3)).
        rmse_m: root-mean-square residual ``sqrt(mean ||dst_i - apply(src_i)||^2)``, m.
        n: number of point pairs used.
        mode: which solver produced it.
    """

    R: FloatArray
    t: FloatArray
    scale: float
    rmse_m: float
    n: int
    mode: AlignMode = AlignMode.SE3

    def __post_init__(self) -> None:
        R = np.asarray(self.R, dtype=np.float64)
        t = np.asarray(self.t, dtype=np.float64)
        if R.shape != (3, 3):
            raise AlignmentError(f"Alignment.R must have shape (3, 3), got {R.shape}")
        if t.shape != (3,):
            raise AlignmentError(f"Alignment.t must have shape (3,), got {t.shape}")
        if not (math.isfinite(self.scale) and self.scale > 0):
            raise AlignmentError(f"Alignment.scale must be finite and > 0, got {self.scale}")
        object.__setattr__(self, "R", R)
        object.__setattr__(self, "t", t)
        object.__setattr__(self, "scale", float(self.scale))
        object.__setattr__(self, "rmse_m", float(self.rmse_m))
        object.__setattr__(self, "n", int(self.n))

    def apply(self, points: ArrayLike) -> FloatArray:
        """Map points: ``scale R p + t``; ``points`` (3,) or (N, 3) -> same shape."""
        p = np.asarray(points, dtype=np.float64)
        if p.ndim not in (1, 2) or p.shape[-1] != 3:
            raise AlignmentError(f"points must have shape (3,) or (N, 3), got {p.shape}")
        return self.scale * p @ self.R.T + self.t

    @property
    def T(self) -> FloatArray:
        """(4, 4) homogeneous matrix ``[[s R, t], [0, 1]]``."""
        T = np.eye(4)
        T[:3, :3] = self.scale * self.R
        T[:3, 3] = self.t
        return T

    @property
    def yaw_deg(self) -> float:
        """Yaw of ``R = Rz(yaw) Ry(pitch) Rx(roll)``, deg."""
        return math.degrees(math.atan2(self.R[1, 0], self.R[0, 0]))

    @property
    def pitch_deg(self) -> float:
        """Pitch of ``R = Rz(yaw) Ry(pitch) Rx(roll)``, deg, in [-90, 90]."""
        return math.degrees(math.atan2(-self.R[2, 0], math.hypot(self.R[0, 0], self.R[1, 0])))

    @property
    def roll_deg(self) -> float:
        """Roll of ``R = Rz(yaw) Ry(pitch) Rx(roll)``, deg."""
        return math.degrees(math.atan2(self.R[2, 1], self.R[2, 2]))


# --------------------------------------------------------------------------- validation
def _check_pair(src: ArrayLike, dst: ArrayLike) -> tuple[FloatArray, FloatArray]:
    try:
        s = np.asarray(src, dtype=np.float64)
        d = np.asarray(dst, dtype=np.float64)
    except (TypeError, ValueError) as exc:
        raise AlignmentError(f"alignment points must be numeric: {exc}") from exc
    if s.ndim != 2 or s.shape[1] != 3:
        raise AlignmentError(f"src must have shape (N, 3), got {s.shape}")
    if d.shape != s.shape:
        raise AlignmentError(f"src and dst must have the same shape, got {s.shape} and {d.shape}")
    if s.shape[0] < 3:
        raise AlignmentError(f"alignment needs at least 3 point pairs, got {s.shape[0]}")
    if not (np.all(np.isfinite(s)) and np.all(np.isfinite(d))):
        bad = np.flatnonzero(~(np.isfinite(s).all(1) & np.isfinite(d).all(1)))
        raise AlignmentError(f"alignment points contain NaN/inf (rows {bad[:10].tolist()})")
    return s, d


def _check_weights(weights: ArrayLike | None, n: int) -> FloatArray:
    if weights is None:
        return np.full(n, 1.0 / n)
    w = np.asarray(weights, dtype=np.float64)
    if w.shape != (n,):
        raise AlignmentError(f"weights must have shape ({n},), got {w.shape}")
    if not np.all(np.isfinite(w)) or np.any(w < 0):
        raise AlignmentError("weights must be finite and non-negative")
    if np.count_nonzero(w) < 3:
        raise AlignmentError("alignment needs at least 3 points with non-zero weight")
    return w / w.sum()


def _principal_spreads(p: FloatArray, w: FloatArray) -> tuple[FloatArray, FloatArray]:
    """Weighted centroid (3,) and principal RMS spreads (3,) descending, m."""
    mu = w @ p
    c = p - mu
    scatter = (c * w[:, None]).T @ c
    ev = np.clip(np.linalg.eigvalsh(scatter)[::-1], 0.0, None)
    return mu, np.sqrt(ev)


def _check_geometry(p: FloatArray, w: FloatArray, name: str, need_2d: bool) -> None:
    mu, sig = _principal_spreads(p, w)
    if sig[0] <= COINCIDENT_RTOL * max(1.0, float(np.linalg.norm(mu))):
        raise AlignmentError(
            f"{name} points are coincident (RMS spread {sig[0]:.3g} m): alignment is undefined"
        )
    if need_2d and sig[1] <= COLLINEAR_RTOL * sig[0]:
        raise AlignmentError(
            f"{name} points are collinear (principal spreads {sig[0]:.3g} m, {sig[1]:.3g} m): "
            "the rotation about the line is unobservable; a 4-DoF alignment (yaw + "
            "translation) needs only horizontal motion and suits gravity-aligned frames"
        )


def _rmse(dst: FloatArray, pred: FloatArray) -> float:
    return float(np.sqrt(np.mean(np.sum((dst - pred) ** 2, axis=1))))


# --------------------------------------------------------------------------- solvers
def _umeyama(
    src: FloatArray, dst: FloatArray, w: FloatArray, with_scale: bool
) -> tuple[FloatArray, FloatArray, float]:
    """Weighted Umeyama: ``Sigma = sum w (d - mu_d)(s - mu_s)^T = U D V^T``, ``R = U S V^T``."""
    _check_geometry(src, w, "src", need_2d=True)
    _check_geometry(dst, w, "dst", need_2d=True)
    mu_s, mu_d = w @ src, w @ dst
    cs, cd = src - mu_s, dst - mu_d
    sigma = (cd * w[:, None]).T @ cs
    U, D, Vt = np.linalg.svd(sigma)
    if D[1] <= COLLINEAR_RTOL**2 * D[0]:
        raise AlignmentError(
            f"src/dst cross-covariance has rank < 2 (singular values {D}): rotation undefined"
        )
    S = np.diag([1.0, 1.0, np.sign(np.linalg.det(U) * np.linalg.det(Vt)) or 1.0])
    R = U @ S @ Vt
    scale = 1.0
    if with_scale:
        var_s = float(np.sum(w * np.sum(cs * cs, axis=1)))
        scale = float(np.sum(D * np.diag(S)) / var_s)
    t = mu_d - scale * R @ mu_s
    return R, t, scale


def align_se3(src: ArrayLike, dst: ArrayLike, weights: ArrayLike | None = None) -> Alignment:
    """Rigid alignment ``dst ~ R src + t`` (weighted Umeyama without scale).

    Minimizes ``sum_i w_i ||dst_i - R src_i - t||^2``.

    Args:
        src: (N, 3) source points (N >= 3, not collinear).
        dst: (N, 3) destination points.
        weights: optional (N,) non-negative weights (e.g. 1 / sigma_i^2).

    Returns:
        the alignment; ``rmse_m`` is the unweighted RMS residual.

    Raises:
        AlignmentError: too few points, mismatched shapes, NaN/inf, coincident or collinear
            points.
    """
    s, d = _check_pair(src, dst)
    w = _check_weights(weights, s.shape[0])
    R, t, _ = _umeyama(s, d, w, with_scale=False)
    return Alignment(R, t, 1.0, _rmse(d, s @ R.T + t), s.shape[0], AlignMode.SE3)


def align_sim3(src: ArrayLike, dst: ArrayLike, weights: ArrayLike | None = None) -> Alignment:
    """Similarity alignment ``dst ~ s R src + t`` (Umeyama 1991, eqs. 40-42).

    Args:
        src: (N, 3) source points (N >= 3, not collinear).
        dst: (N, 3) destination points.
        weights: optional (N,) non-negative weights.

    Returns:
        the alignment with its scale.

    Raises:
        AlignmentError: as :func:`align_se3`.
    """
    s, d = _check_pair(src, dst)
    w = _check_weights(weights, s.shape[0])
    R, t, scale = _umeyama(s, d, w, with_scale=True)
    return Alignment(R, t, scale, _rmse(d, scale * s @ R.T + t), s.shape[0], AlignMode.SIM3)


def _Rz(yaw: float) -> FloatArray:
    c, s = math.cos(yaw), math.sin(yaw)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def align_4dof(src: ArrayLike, dst: ArrayLike, weights: ArrayLike | None = None) -> Alignment:
    """Yaw + translation alignment ``dst ~ Rz(yaw) src + t`` (closed form).

    With centred points ``a = src - mu_s``, ``b = dst - mu_d`` the least-squares yaw is
    ``yaw = atan2(sum w (a_x b_y - a_y b_x), sum w (a_x b_x + a_y b_y))`` and
    ``t = mu_d - Rz(yaw) mu_s``. Only the horizontal spread matters, so collinear
    (straight-line) tracks are fine.

    Args:
        src: (N, 3) source points in a gravity-aligned frame (N >= 3).
        dst: (N, 3) destination points in a gravity-aligned frame.
        weights: optional (N,) non-negative weights.

    Returns:
        the alignment (pitch = roll = 0, scale = 1).

    Raises:
        AlignmentError: too few points, mismatched shapes, NaN/inf, or no horizontal spread
            (all points coincident in xy, e.g. a purely vertical track).
    """
    s, d = _check_pair(src, dst)
    w = _check_weights(weights, s.shape[0])
    for name, p in (("src", s), ("dst", d)):
        xy = np.column_stack([p[:, :2], np.zeros(p.shape[0])])
        mu, sig = _principal_spreads(xy, w)
        if sig[0] <= COINCIDENT_RTOL * max(1.0, float(np.linalg.norm(mu))):
            raise AlignmentError(
                f"{name} points are coincident in xy (horizontal RMS spread {sig[0]:.3g} m): "
                "the yaw is unobservable"
            )
    mu_s, mu_d = w @ s, w @ d
    a, b = s - mu_s, d - mu_d
    sin_sum = float(np.sum(w * (a[:, 0] * b[:, 1] - a[:, 1] * b[:, 0])))
    cos_sum = float(np.sum(w * (a[:, 0] * b[:, 0] + a[:, 1] * b[:, 1])))
    if math.hypot(sin_sum, cos_sum) <= COLLINEAR_RTOL**2 * float(
        np.sqrt(np.sum(w * np.sum(a[:, :2] ** 2, 1)) * np.sum(w * np.sum(b[:, :2] ** 2, 1)))
    ):
        raise AlignmentError("src and dst horizontal motions are uncorrelated: yaw undefined")
    R = _Rz(math.atan2(sin_sum, cos_sum))
    t = mu_d - R @ mu_s
    return Alignment(R, t, 1.0, _rmse(d, s @ R.T + t), s.shape[0], AlignMode.FOUR_DOF)


def align(
    src: ArrayLike,
    dst: ArrayLike,
    mode: AlignMode = AlignMode.SE3,
    weights: ArrayLike | None = None,
) -> Alignment:
    """Align ``src`` onto ``dst`` with the solver chosen by ``mode``.

    Args:
        src: (N, 3) source points.
        dst: (N, 3) destination points.
        mode: :class:`AlignMode`; ``NONE`` returns the identity (rmse of the raw points).
        weights: optional (N,) non-negative weights.

    Returns:
        the alignment.

    Raises:
        AlignmentError: degenerate input (see the solver of each mode) or an unknown mode.
    """
    if not isinstance(mode, AlignMode):
        raise AlignmentError(f"mode must be an AlignMode, got {mode!r}")
    if mode is AlignMode.SE3:
        return align_se3(src, dst, weights)
    if mode is AlignMode.SIM3:
        return align_sim3(src, dst, weights)
    if mode is AlignMode.FOUR_DOF:
        return align_4dof(src, dst, weights)
    s, d = _check_pair(src, dst)
    _check_weights(weights, s.shape[0])
    return Alignment(np.eye(3), np.zeros(3), 1.0, _rmse(d, s), s.shape[0], AlignMode.NONE)


# --------------------------------------------------------------------------- residual model
# --------------------------------------------------------------------------- the ATE rule



def parse_align_mode(mode: AlignMode | str) -> AlignMode:
    """An :class:`AlignMode` from itself or its value (``"se3"``, ``"4dof"``, ``"none"``, ...).

    Raises:
        AlignmentError: unknown name (the message lists the valid ones).
    """
    if isinstance(mode, AlignMode):
        return mode
    key = str(mode).strip().lower()
    for m in AlignMode:
        if key in (m.value, m.name.lower()):
            return m
    raise AlignmentError(f"unknown alignment {mode!r}; valid: "
                         f"{', '.join(m.value for m in AlignMode)}")


@dataclass(frozen=True, slots=True)
class AlignmentChoice:
    """Which alignment an ATE was asked for, which one it used, and why.

    Attributes:
        requested: the mode asked for.
        used: the mode applied (``FOUR_DOF`` when an SE(3) request fell back).
        conditioning: ``kappa = rho_perp / rmse`` of the check (:func:`align_for_ate`):
            for SE(3) the spread about the principal axis over the SE(3) residual, for 4-DoF
            the horizontal spread over the 4-DoF residual; ``inf`` for an exact fit, None
            when not computed (``NONE``, or numerically collinear points).
        warning: a sentence saying what was degenerate and what was done, or None.
    """

    requested: AlignMode
    used: AlignMode
    conditioning: float | None = None
    warning: str | None = None

    @property
    def fell_back(self) -> bool:
        """Whether the alignment used differs from the one requested."""
        return self.used is not self.requested


def _spread_about_axis(p: FloatArray) -> tuple[float, float]:
    """``(sigma_1, rho_perp)``: the RMS spread along the principal axis of ``p`` (N, 3) and
    the RMS distance of the points from that axis, ``sqrt(sigma_2^2 + sigma_3^2)``, m."""
    c = p - p.mean(axis=0)
    ev = np.clip(np.linalg.eigvalsh(c.T @ c / max(p.shape[0], 1)), 0.0, None)
    return float(math.sqrt(ev[2])), float(math.sqrt(ev[0] + ev[1]))


def _horizontal_spread(p: FloatArray) -> float:
    """RMS horizontal (xy) distance of ``p`` (N, 3) from its centroid, m."""
    c = p[:, :2] - p[:, :2].mean(axis=0)
    return float(math.sqrt(np.mean(np.sum(c * c, axis=1)))) if p.shape[0] else 0.0


def _kappa(spread_m: float, rmse_m: float) -> float:
    return math.inf if rmse_m <= 0.0 else spread_m / rmse_m


def _align_4dof_checked(s: FloatArray, d: FloatArray) -> tuple[Alignment, AlignmentChoice]:
    """The 4-DoF alignment, with a warning when only the errors determine its yaw."""
    al = align(s, d, AlignMode.FOUR_DOF)
    spread = min(_horizontal_spread(s), _horizontal_spread(d))
    kappa = _kappa(spread, al.rmse_m)
    warning = None
    if kappa < SE3_MIN_CONDITIONING:
        warning = (f"the 4-DoF alignment's yaw is poorly determined: the points spread only "
                   f"{spread:.3g} m horizontally against a residual of {al.rmse_m:.3g} m "
                   f"(conditioning {kappa:.2g} < {SE3_MIN_CONDITIONING:g}); the yaw may fit "
                   "the errors")
    return al, AlignmentChoice(AlignMode.FOUR_DOF, AlignMode.FOUR_DOF, kappa, warning)


def align_for_ate(src: ArrayLike, dst: ArrayLike, mode: AlignMode | str = AlignMode.SE3, *,
                  fallback: bool = True) -> tuple[Alignment, AlignmentChoice]:
    """The alignment rule of every ATE gpsvwo reports (``gpsvwo run``, ``gpsvwo eval``, bench).

    ``SE3`` and ``SIM3`` need the points to extend sideways from their principal axis: a
    rotation ``dtheta`` about that axis moves point ``i`` by ``dtheta |c_i,perp|``, so residual
    errors of RMS ``rmse`` can mimic a rotation of up to ``rmse / rho_perp`` rad
    (Cauchy-Schwarz; no discount for the number of poses, since trajectory errors are
    correlated in time). The SE(3) alignment is kept when the conditioning
    ``kappa = rho_perp / rmse_se3 >= SE3_MIN_CONDITIONING`` (``rho_perp`` the smaller of the
    two point sets'); otherwise, or when the points are numerically collinear, it is
    degenerate. A degenerate ``SE3`` falls back to ``FOUR_DOF`` (yaw + translation, which
    needs only horizontal motion and is exact for gravity-aligned frames such as E and V)
    and the choice carries a warning; a degenerate ``SIM3`` raises (a 4-DoF alignment has
    no scale). ``FOUR_DOF`` is checked the same way with the horizontal spread: a poorly
    determined yaw gives a warning (there is nothing simpler to fall back to). ``NONE`` is
    the identity.

    Args:
        src: (N, 3) estimate positions.
        dst: (N, 3) reference positions.
        mode: the requested :class:`AlignMode` or its value (``"se3"``, ``"4dof"``, ...).
        fallback: False raises on a degenerate ``SE3`` instead of falling back.

    Returns:
        the alignment applied and the :class:`AlignmentChoice` describing it.

    Raises:
        AlignmentError: too few points, NaN, coincident points, no horizontal motion for
            the 4-DoF alignment, a degenerate ``SIM3``, or a degenerate ``SE3`` with
            ``fallback=False``.
    """
    requested = parse_align_mode(mode)
    s = np.asarray(src, dtype=np.float64)
    d = np.asarray(dst, dtype=np.float64)
    if requested is AlignMode.NONE:
        return align(s, d, requested), AlignmentChoice(requested, requested)
    if requested is AlignMode.FOUR_DOF:
        return _align_4dof_checked(s, d)
    name = "SE(3)" if requested is AlignMode.SE3 else "Sim(3)"
    valid = (s.ndim == 2 and s.ndim == d.ndim and s.shape == d.shape and s.shape[-1] == 3
             and s.shape[0] >= 3 and bool(np.all(np.isfinite(s)) and np.all(np.isfinite(d))))
    if not valid:
        return align(s, d, requested), AlignmentChoice(requested, requested)  # raises
    (sig_s, rho_s), (sig_d, rho_d) = _spread_about_axis(s), _spread_about_axis(d)
    scale_m = max(1.0, float(np.linalg.norm(s.mean(axis=0))), float(np.linalg.norm(d.mean(0))))
    if min(sig_s, sig_d) <= COINCIDENT_RTOL * scale_m:
        return align(s, d, requested), AlignmentChoice(requested, requested)  # raises
    rho = min(rho_s, rho_d)
    reason: str | None = None
    kappa: float | None = None
    al: Alignment | None = None
    if rho_s <= COLLINEAR_RTOL * sig_s or rho_d <= COLLINEAR_RTOL * sig_d:
        reason = (f"the points lie on a line ({rho:.3g} m from their principal axis, "
                  f"{min(sig_s, sig_d):.3g} m along it), so the rotation about the line is "
                  "undetermined")
    else:
        try:
            al = align(s, d, requested)
        except AlignmentError as e:   # the solver's rank test on the cross-covariance
            reason = str(e)
        if al is not None:
            kappa = _kappa(rho, al.rmse_m)
            if kappa < SE3_MIN_CONDITIONING:
                tilt = math.degrees(1.0 / kappa) if kappa > 0 else math.inf
                reason = (f"the points extend only {rho:.3g} m sideways from their principal "
                          f"axis against a residual of {al.rmse_m:.3g} m of the {name} fit "
                          f"(conditioning {kappa:.2g} < {SE3_MIN_CONDITIONING:g}), so the "
                          "rotation about the direction of travel would fit the errors "
                          f"(by up to {min(tilt, 180.0):.0f} deg)")
    if reason is None and al is not None:
        return al, AlignmentChoice(requested, requested, kappa)
    if requested is AlignMode.SIM3 or not fallback:
        hint = ("a 4-DoF alignment (yaw + translation) does not need that rotation but has "
                "no scale" if requested is AlignMode.SIM3 else
                "a 4-DoF alignment (yaw + translation) does not need that rotation")
        raise AlignmentError(f"the {name} alignment is degenerate: {reason}; {hint}")
    al4 = align(s, d, AlignMode.FOUR_DOF)
    warning = (f"the {name} alignment is degenerate: {reason}; used the 4-DoF alignment "
               "(yaw + translation; E is gravity-aligned) instead")
    return al4, AlignmentChoice(requested, AlignMode.FOUR_DOF, kappa, warning)


def alignment_residuals(
    src: ArrayLike,
    dst: ArrayLike,
    R: ArrayLike,
    t: ArrayLike,
    scale: float = 1.0,
    mode: AlignMode = AlignMode.SE3,
) -> tuple[FloatArray, FloatArray]:
    """Point residuals of an alignment and their analytic Jacobian.

    ``r_i = dst_i - (s R src_i + t)``. The error state ``x`` and its retraction
    (:func:`retract`) depend on ``mode``:

    * SE3: ``x = (dtheta, dt)`` (6), ``R <- R Exp(dtheta)``, ``t <- t + dt``;
    * SIM3: ``x = (dtheta, dt, dlog_s)`` (7), additionally ``s <- s exp(dlog_s)``;
    * FOUR_DOF: ``x = (dyaw, dt)`` (4), ``R <- R Rz(dyaw)``.

    Jacobian blocks (right perturbation): ``dr/ddtheta = s R [src_i]_x``,
    ``dr/ddt = -I``, ``dr/ddlog_s = -s R src_i``, ``dr/ddyaw = -s R (e_z x src_i)``.

    Args:
        src: (N, 3) source points.
        dst: (N, 3) destination points.
        R: (3, 3) rotation.
        t: (3,) translation.
        scale: scale factor.
        mode: which error state (SE3, SIM3 or FOUR_DOF).

    Returns:
        ``r``: (N, 3) residuals, and ``H_r_D_x``: (N, 3, k) with k = 6, 7 or 4.
    """
    s = np.asarray(src, dtype=np.float64)
    d = np.asarray(dst, dtype=np.float64)
    R_ = np.asarray(R, dtype=np.float64)
    t_ = np.asarray(t, dtype=np.float64)
    if s.ndim != 2 or s.shape[1] != 3 or d.shape != s.shape:
        raise AlignmentError(f"src/dst must both be (N, 3), got {s.shape} and {d.shape}")
    if R_.shape != (3, 3) or t_.shape != (3,):
        raise AlignmentError(f"R must be (3, 3) and t (3,), got {R_.shape} and {t_.shape}")
    if mode is AlignMode.NONE:
        raise AlignmentError("the identity alignment (none) has no parameters to differentiate")
    n = s.shape[0]
    Rs = s @ R_.T  # (N, 3) rows R src_i
    r = d - scale * Rs - t_
    minus_I = np.broadcast_to(-np.eye(3), (n, 3, 3))
    if mode is AlignMode.FOUR_DOF:
        ez_x_s = np.column_stack([-s[:, 1], s[:, 0], np.zeros(n)])
        J_yaw = -scale * ez_x_s @ R_.T
        H = np.concatenate([J_yaw[:, :, None], minus_I], axis=2)
        return r, H
    J_theta = scale * np.einsum("ij,njk->nik", R_, skew(s))
    blocks = [J_theta, minus_I]
    if mode is AlignMode.SIM3:
        blocks.append(-scale * Rs[:, :, None])
    return r, np.concatenate(blocks, axis=2)


def retract(
    alignment: Alignment, dx: ArrayLike, mode: AlignMode | None = None
) -> tuple[FloatArray, FloatArray, float]:
    """Apply an error-state step to an alignment's parameters (see :func:`alignment_residuals`).

    Args:
        alignment: the linearization point.
        dx: (k,) step, k = 6 (SE3), 7 (SIM3) or 4 (FOUR_DOF).
        mode: error-state layout; defaults to ``alignment.mode``.

    Returns:
        ``(R (3, 3), t (3,), scale)`` after the step.
    """
    m = alignment.mode if mode is None else mode
    x = np.asarray(dx, dtype=np.float64)
    k = _dof(m)
    if k == 0 or x.shape != (k,):
        raise AlignmentError(f"step for {m} must have shape ({k},), got {x.shape}")
    if m is AlignMode.FOUR_DOF:
        return alignment.R @ _Rz(float(x[0])), alignment.t + x[1:4], alignment.scale
    R = alignment.R @ Rotation.from_rotvec(x[:3]).as_matrix()
    scale = alignment.scale * (math.exp(float(x[6])) if m is AlignMode.SIM3 else 1.0)
    return R, alignment.t + x[3:6], scale


def _inverse_information(info: FloatArray) -> FloatArray:
    """``info⁻¹`` of an alignment's normal matrix by Cholesky, after Jacobi scaling (so
    metres and radians compare fairly when judging its rank).

    Raises:
        AlignmentError: the scaled matrix is (numerically) singular.
    """
    info = 0.5 * (info + info.T)
    dinv = 1.0 / np.sqrt(np.clip(np.diag(info), 1e-300, None))
    info_n = info * np.outer(dinv, dinv)
    ev = np.linalg.eigvalsh(info_n)
    singular = AlignmentError(
        "alignment normal matrix is singular: the geometry does not constrain every "
        f"parameter (scaled eigenvalues {np.array2string(ev, precision=2)})"
    )
    if ev[0] <= _SINGULAR_RTOL * ev[-1]:
        raise singular
    try:
        factor = cho_factor(info_n, lower=True)
    except np.linalg.LinAlgError as exc:
        raise singular from exc
    return np.asarray(cho_solve(factor, np.eye(info.shape[0])) * np.outer(dinv, dinv),
                      dtype=np.float64)


def alignment_covariance(
    src: ArrayLike,
    dst: ArrayLike,
    alignment: Alignment,
    sigma_m: float | ArrayLike,
    mode: AlignMode | None = None,
) -> FloatArray:
    """Covariance of the alignment parameters from the Gauss-Newton normal matrix.

    Noise model: ``dst_i = s R src_i + t + n_i`` with ``n_i ~ N(0, diag(sigma^2))`` (the
    source points are taken as exact). ``P = (sum_i H_i^T W H_i)^-1`` with
    ``W = diag(1 / sigma^2)``, solved by Cholesky. For isotropic noise this is the
    covariance of the Umeyama/Horn estimate; for per-axis sigma it is that of the weighted
    least-squares (maximum-likelihood) estimate.

    Args:
        src: (N, 3) source points.
        dst: (N, 3) destination points.
        alignment: the estimate (its ``mode`` picks the error state unless ``mode`` is given).
        sigma_m: point noise 1-sigma, m: scalar (isotropic) or (3,) per dst axis.
        mode: error-state layout override.

    Returns:
        ``P``: (6, 6) for SE3 over ``(dtheta [rad], dt [m])`` (right perturbation of R);
        (7, 7) for SIM3 over ``(dtheta, dt, dlog_s)``; (4, 4) for FOUR_DOF over
        ``(dyaw [rad], dt [m])``; (0, 0) for NONE.

    Raises:
        AlignmentError: bad shapes, non-positive sigma, or a singular normal matrix
            (degenerate geometry).
    """
    m = alignment.mode if mode is None else mode
    if m is AlignMode.NONE:
        return np.zeros((0, 0))
    s, d = _check_pair(src, dst)
    sig_in = np.asarray(sigma_m, dtype=np.float64)
    if sig_in.shape not in ((), (3,)):
        raise AlignmentError(f"sigma_m must be a scalar or (3,), got shape {sig_in.shape}")
    sig = np.broadcast_to(sig_in, (3,))
    if not (np.all(np.isfinite(sig)) and np.all(sig > 0)):
        raise AlignmentError(f"sigma_m must be finite and > 0, got {sig_in}")
    _, H = alignment_residuals(s, d, alignment.R, alignment.t, alignment.scale, m)
    Hw = H / sig[None, :, None]
    info = np.einsum("nij,nik->jk", Hw, Hw)
    P = _inverse_information(info)
    return 0.5 * (P + P.T)


def alignment_gain(
    src: ArrayLike,
    dst: ArrayLike,
    alignment: Alignment,
    weights: ArrayLike | None = None,
    mode: AlignMode | None = None,
) -> tuple[FloatArray, FloatArray]:
    """First-order sensitivity of a weighted least-squares alignment to the dst errors.

    With ``dst_i = f_i(x_true) + e_i`` and the estimate minimizing ``sum_i w_i |r_i|^2``
    (:func:`align_se3`, :func:`align_4dof` with the same weights), the error of the
    estimate in the convention ``x_true = x_hat [+] delta`` (right perturbation, see
    :func:`alignment_residuals`) is, to first order, ``delta = sum_i L_i e_i`` with
    ``L_i = N^-1 w_i H_i^T`` and ``N = sum_i w_i H_i^T H_i``. For ANY error covariance
    ``C`` of the stacked ``e`` the covariance of the estimate is then ``L C L^T`` (the
    "sandwich"): with independent ``e_i ~ N(0, 1/w_i I)`` this is
    :func:`alignment_covariance`; with errors correlated in time (a GPS bias) it is not.

    Args:
        src: (N, 3) source points.
        dst: (N, 3) destination points.
        alignment: the estimate (its ``mode`` picks the error state unless ``mode`` is given).
        weights: optional (N,) non-negative weights the estimate used (uniform when None).
        mode: error-state layout override (SE3, SIM3 or FOUR_DOF).

    Returns:
        ``L``: (N, k, 3) and the residuals ``r`` (N, 3) at the estimate.

    Raises:
        AlignmentError: bad shapes or weights, or a singular normal matrix.
    """
    m = alignment.mode if mode is None else mode
    s, d = _check_pair(src, dst)
    w = _check_weights(weights, s.shape[0])
    r, H = alignment_residuals(s, d, alignment.R, alignment.t, alignment.scale, m)
    info = np.einsum("n,nij,nik->jk", w, H, H)
    Ninv = _inverse_information(info)
    # r_i(x_hat) = e_i - H_i delta, and the optimum has sum_i w_i H_i^T r_i = 0
    L = np.einsum("jk,n,nik->nji", Ninv, w, H)
    return L, r
