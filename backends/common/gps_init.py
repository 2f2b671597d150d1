"""The V→E initializer both back-ends share: SE(3) alignment of GPS fixes to VWO antenna positions.

After K fixes and D metres of travel, the antenna positions predicted by visual-wheel
odometry in V (``p_V_G``) are aligned to the fixes in E (``p_E_G``) with
:func:`gpsvwo.alignment.align_se3` (Umeyama), giving ``R_E_V``, ``p_E_V`` and their covariance
(:func:`gpsvwo.alignment.alignment_covariance`, fixes weighted by their sigma, VWO positions
taken as exact) — the paper's Sec. V-B initialization.

With ``mode="auto"`` the SE(3) tilt (pitch and roll of ``R_E_V``) is only kept when the GPS
constrains it (sigma below ``max_tilt_sigma_deg``); otherwise — typically: a straight first
20 m, or a 2 m vertical GPS noise over a short track — it falls back to the 4-DoF alignment
(yaw + translation, pitch = roll = 0: V is the vehicle frame at start, z up) and gives pitch
and roll the prior sigma ``tilt_sigma_deg``.

The covariance is honest about consumer GPS (docs/msckf.md, "Alignment covariance"):

* outliers (multipath jumps) are dropped first: fixes whose residual exceeds ~4 robust
  sigmas of a least-median-of-squares 4-DoF fit, keeping at least half of the fixes;
* the covariance is the first-order "sandwich" ``L C Lᵀ`` of the weighted least-squares
  estimate (:func:`gpsvwo.alignment.alignment_gain`), with ``C`` the reported per-fix
  covariance (scaled up by the a-posteriori variance factor when the residuals are larger
  than reported) PLUS, when ``bias_sigma_m`` and ``bias_tau_s`` are given, a first-order
  Gauss-Markov error common to the fixes (``Cov(e_i, e_j) = Σ_b exp(-|t_i - t_j| / τ)``):
  over a short baseline its slow variation tilts and turns the fit, which white noise
  would average away;
* :attr:`GpsAlignment.bias_cross` is the covariance between the alignment error and the
  bias at the last fix, so a filter with a bias state starts correlated with it;
* with ``max_yaw_sigma_deg`` the solution is only handed over once its yaw sigma is below
  it (or after ``max_distance_m``): :class:`AlignmentDeferred` until then.
"""

from __future__ import annotations

import math
from collections import deque
from collections.abc import Iterator
from dataclasses import dataclass
from typing import Literal

import numpy as np
from numpy.typing import ArrayLike, NDArray

from gpsvwo.alignment import (
    Alignment,
    AlignMode,
    align_4dof,
    align_se3,
    alignment_covariance,
    alignment_gain,
)
from gpsvwo.errors import AlignmentError, ConfigError
from gpsvwo.geometry import rot_x, rot_y, ypr_from_rot

F64 = NDArray[np.float64]

__all__ = ["AlignmentDeferred", "GpsAligner", "GpsAlignment", "Realignment", "SigmaWindow",
           "nonlinear_regime", "realign_extrinsic"]


class SigmaWindow:
    """The largest sigma a receiver reported (per axis) over the last ``window_s``.

    The cap of a GPS bias by the receiver's own accuracy estimate (``gps_bias_cap_by_fix``)
    uses it in both back-ends: a bias correlated over a minute cannot shrink within seconds,
    but a consumer receiver's reported sigma does (it is optimistic for tens of seconds at a
    time), so the cap follows the window's largest report, not the latest one.
    """

    def __init__(self, window_s: float) -> None:
        if not (math.isfinite(window_s) and window_s >= 0):
            raise ConfigError(f"SigmaWindow: window_s must be >= 0, got {window_s}")
        self.window_ns = int(window_s * 1e9)
        self._q: deque[tuple[int, F64]] = deque()

    def clear(self) -> None:
        """Forget every report."""
        self._q.clear()

    def max(self, stamp_ns: int, sigma: ArrayLike, *, add: bool = False) -> F64:
        """(3,) the largest of ``sigma`` and the reports within ``window_s`` before
        ``stamp_ns`` (``add``: remember ``sigma`` for later calls). A zero window gives
        ``sigma`` itself."""
        s = np.asarray(sigma, dtype=np.float64)
        if self.window_ns <= 0:
            return s
        q = self._q
        while q and q[0][0] < int(stamp_ns) - self.window_ns:
            q.popleft()
        if add:
            q.append((int(stamp_ns), s))
        out = s
        for _, r in q:
            out = np.maximum(out, r)
        return out


class AlignmentDeferred(AlignmentError):  # noqa: N818  (the smoother matches this name)
    """Not yet: the latest fix is an outlier of the fit (a multipath jump in progress), or
    the yaw is still too uncertain (``max_yaw_sigma_deg``): try at the next fix.

    Initializing then would hand the filter a loosely known extrinsic and, right after
    it, fixes that disagree with it by tens of metres, which a yaw of ~10° sigma can still
    absorb at the 95% gate. The pairs are kept; the next fix retries.
    """


@dataclass(frozen=True, eq=False)
class GpsAlignment:
    """The solved V→E extrinsic.

    Attributes:
        R_E_V: (3, 3) rotation of V into E.
        p_E_V: (3,) V's origin in E, m.
        covariance: (6, 6) covariance of ``(δθ, δt)``: ``R_E_V = R̂ Exp(δθ)`` (rad²),
            ``p_E_V = p̂ + δt`` (m²).
        mode: the alignment actually used (SE3 or FOUR_DOF).
        rmse_m: RMS residual of the alignment, m.
        n: number of fixes used.
        stamp_ns: stamp of the last fix used, ns.
        distance_m: antenna path length in V over the fixes used, m.
        bias_cross: (6, 3) covariance between ``(δθ, δt)`` and the GPS bias at
            ``stamp_ns`` (error convention: truth = estimate ⊞ δ, bias error = the bias
            itself), or None without a bias model.
        outliers: fixes dropped as outliers.
        variance_factor: the a-posteriori factor applied to the reported covariance (>= 1).
    """

    R_E_V: F64
    p_E_V: F64
    covariance: F64
    mode: AlignMode
    rmse_m: float
    n: int
    stamp_ns: int
    distance_m: float
    bias_cross: F64 | None = None
    outliers: int = 0
    variance_factor: float = 1.0

    def __iter__(self) -> Iterator[F64]:
        """Unpack as ``R_E_V, p_E_V, covariance``."""
        return iter((self.R_E_V, self.p_E_V, self.covariance))


def _ypr_sigma_deg(R: F64, cov_theta: F64) -> tuple[float, float, float]:
    """1-sigma of yaw, pitch and roll of ``R = Rz Ry Rx`` from the right-perturbation
    covariance, deg."""
    _, pitch, roll = ypr_from_rot(R)
    Rx = rot_x(roll)
    A = np.column_stack(((rot_y(pitch) @ Rx).T[:, 2], Rx.T[:, 1], [1.0, 0.0, 0.0]))
    J = np.linalg.solve(A, np.eye(3))
    C = J @ cov_theta @ J.T
    y, p, r = (math.degrees(math.sqrt(max(C[i, i], 0.0))) for i in range(3))
    return y, p, r


def _tilt_sigma_deg(R: F64, cov_theta: F64) -> tuple[float, float]:
    """1-sigma of pitch and roll of ``R = Rz Ry Rx`` from the right-perturbation covariance."""
    _, sp, sr = _ypr_sigma_deg(R, cov_theta)
    return sp, sr


class GpsAligner:
    """Collects (VWO antenna, GPS fix) pairs and solves the V→E alignment when ready.

    Args:
        min_fixes: K, fixes needed (>= 3).
        min_distance_m: D, antenna path length in V needed, m.
        mode: ``se3`` (the paper), ``4dof`` or ``auto`` (see the module docstring).
        max_tilt_sigma_deg: ``auto`` keeps the SE(3) tilt only below this sigma, deg.
        tilt_sigma_deg: pitch/roll sigma after a 4-DoF alignment, deg.
        max_pairs: the oldest pairs are dropped beyond this many.
        bias_sigma_m: (east, north, up) stationary 1-sigma of a Gauss-Markov GPS bias, m
            (None: white fixes only).
        bias_tau_s: its correlation time, s (None or 0: no bias).
        bias_cap_by_fix: the bias sigma of each fix and axis is the smaller of
            ``bias_sigma_m`` and the fix's sigma (the largest one reported over the last
            ``bias_cap_window_s``).
        bias_cap_window_s: the cap's window, s (0: the fix's own sigma). A bias correlated
            over τ cannot shrink within seconds, and a receiver's reported sigma does:
            consumer receivers are briefly optimistic (a few times too small), so the cap
            follows the level reported over the window, not the latest value.
        outlier_rejection: drop multipath-like outliers before solving.
        variance_factor: scale the reported covariance up when the residuals exceed it.
        max_yaw_sigma_deg: the alignment is deferred (:class:`AlignmentDeferred`; the pairs
            are kept and the next fix retries) while its yaw sigma exceeds this, deg; None:
            never.
        max_distance_m: ... but not once the antenna has travelled this far, m.
    """

    def __init__(self, min_fixes: int = 10, min_distance_m: float = 20.0,
                 mode: Literal["se3", "4dof", "auto"] = "auto",
                 max_tilt_sigma_deg: float = 3.0, tilt_sigma_deg: float = 2.0,
                 max_pairs: int = 2000, *, bias_sigma_m: ArrayLike | None = None,
                 bias_tau_s: float | None = None, bias_cap_by_fix: bool = False,
                 bias_cap_window_s: float = 0.0, outlier_rejection: bool = True,
                 variance_factor: bool = True, max_yaw_sigma_deg: float | None = None,
                 max_distance_m: float = math.inf) -> None:
        if min_fixes < 3:
            raise ConfigError(f"GpsAligner: min_fixes must be >= 3, got {min_fixes}")
        if mode not in ("se3", "4dof", "auto"):
            raise ConfigError(f"GpsAligner: mode must be se3, 4dof or auto, got {mode!r}")
        self.min_fixes = int(min_fixes)
        self.min_distance_m = float(min_distance_m)
        self.mode = mode
        self.max_tilt_sigma_deg = float(max_tilt_sigma_deg)
        self.tilt_sigma_deg = float(tilt_sigma_deg)
        self.bias_sigma_m: F64 | None = None
        self.bias_tau_s = float(bias_tau_s) if bias_tau_s else 0.0
        if bias_sigma_m is not None and self.bias_tau_s > 0:
            b = np.broadcast_to(np.asarray(bias_sigma_m, dtype=np.float64), (3,)).copy()
            if not (np.all(np.isfinite(b)) and np.all(b >= 0)):
                raise ConfigError(f"GpsAligner: bias_sigma_m must be >= 0, got {bias_sigma_m}")
            self.bias_sigma_m = b
        self.outlier_rejection = bool(outlier_rejection)
        self.bias_cap_by_fix = bool(bias_cap_by_fix)
        if not (math.isfinite(bias_cap_window_s) and bias_cap_window_s >= 0):
            raise ConfigError(f"GpsAligner: bias_cap_window_s must be >= 0, got "
                              f"{bias_cap_window_s}")
        self.bias_cap_window_s = float(bias_cap_window_s)
        self.variance_factor = bool(variance_factor)
        if max_yaw_sigma_deg is not None and not max_yaw_sigma_deg > 0:
            raise ConfigError(f"GpsAligner: max_yaw_sigma_deg must be > 0 or None, got "
                              f"{max_yaw_sigma_deg}")
        self.max_yaw_sigma_deg = max_yaw_sigma_deg
        self.max_distance_m = float(max_distance_m)
        self._stamps: deque[int] = deque(maxlen=max_pairs)
        self._p_V: deque[F64] = deque(maxlen=max_pairs)
        self._p_E: deque[F64] = deque(maxlen=max_pairs)
        self._sigma: deque[F64] = deque(maxlen=max_pairs)

    def __len__(self) -> int:
        return len(self._stamps)

    def add(self, stamp_ns: int, p_V_G: ArrayLike, p_E_G: ArrayLike,
            sigma_m: ArrayLike = (1.0, 1.0, 2.0)) -> None:
        """Add one pair: the VWO antenna position (3,) in V and the fix (3,) in E at a stamp.

        ``sigma_m``: the fix's (east, north, up) 1-sigma, m (scalar or (3,)).
        """
        pv = np.asarray(p_V_G, dtype=np.float64).reshape(3)
        pe = np.asarray(p_E_G, dtype=np.float64).reshape(3)
        s = np.broadcast_to(np.asarray(sigma_m, dtype=np.float64), (3,)).copy()
        if not (np.all(np.isfinite(pv)) and np.all(np.isfinite(pe)) and np.all(s > 0)):
            return
        self._stamps.append(int(stamp_ns))
        self._p_V.append(pv)
        self._p_E.append(pe)
        self._sigma.append(s)

    @property
    def distance_m(self) -> float:
        """Antenna path length in V over the collected pairs, m."""
        if len(self._p_V) < 2:
            return 0.0
        p = np.asarray(self._p_V)
        return float(np.linalg.norm(np.diff(p, axis=0), axis=1).sum())

    def ready(self) -> bool:
        """Whether K fixes and D metres have been collected."""
        return len(self) >= self.min_fixes and self.distance_m >= self.min_distance_m

    def _inliers(self, src: F64, dst: F64, w: F64) -> NDArray[np.bool_]:
        """Fixes kept by a least-median-of-squares 4-DoF fit (50% breakdown).

        A multipath jump over the last third of a short track is absorbed by a
        least-squares fit (the yaw turns towards it), so residuals of an LS fit cannot find
        it. Instead, yaw hypotheses come from pairs of fixes far apart (the direction of
        ``p_E_j - p_E_i`` against ``p_V_j - p_V_i``); each gets the coordinate-wise median
        translation, and the one with the least median squared residual wins
        (Rousseeuw 1984). Fixes beyond 4.03 robust sigmas (the 99.9% radius of chi²(3)) of
        it are outliers; at least half are kept.
        """
        n = src.shape[0]
        keep = np.ones(n, dtype=bool)
        if not self.outlier_rejection or n < 6:
            return keep
        d_xy = np.linalg.norm(src[:, None, :2] - src[None, :, :2], axis=2)
        span = float(d_xy.max())
        if span <= 0:
            return keep
        ii, jj = np.nonzero(np.triu(d_xy >= span / 3.0, 1))
        if ii.size > 600:
            sel = np.linspace(0, ii.size - 1, 600).astype(int)
            ii, jj = ii[sel], jj[sel]
        a = src[jj, :2] - src[ii, :2]
        b = dst[jj, :2] - dst[ii, :2]
        yaws = np.arctan2(b[:, 1], b[:, 0]) - np.arctan2(a[:, 1], a[:, 0])
        best_med, best_res = np.inf, None
        for yaw in yaws:
            c, s_ = math.cos(yaw), math.sin(yaw)
            R = np.array([[c, -s_, 0.0], [s_, c, 0.0], [0.0, 0.0, 1.0]])
            off = dst - src @ R.T
            res = np.linalg.norm(off - np.median(off, axis=0), axis=1)
            med = float(np.median(res**2))
            if med < best_med:
                best_med, best_res = med, res
        assert best_res is not None
        # robust sigma per axis from the median squared 3-D residual (median chi²(3) = 2.366)
        scale = math.sqrt(best_med / 2.366) * (1.0 + 5.0 / max(n - 4, 1))
        keep = best_res <= max(4.03 * scale, 1e-6)
        k_min = max(3, (n + 1) // 2)
        if keep.sum() < k_min:
            keep = best_res <= np.sort(best_res)[k_min - 1]
        return keep

    def _cap_sigma(self) -> F64:
        """(n, 3) the cap of every collected fix: the largest sigma reported over the
        ``bias_cap_window_s`` up to it (its own sigma when the window is 0)."""
        sig = np.asarray(self._sigma, dtype=np.float64)
        if self.bias_cap_window_s <= 0 or sig.shape[0] < 2:
            return sig
        t = np.asarray(self._stamps, dtype=np.int64)
        w = int(self.bias_cap_window_s * 1e9)
        first = np.searchsorted(t, t - w, side="left")
        return np.stack([sig[f:i + 1].max(axis=0) for i, f in enumerate(first)])

    def bias_sigma_at_end(self) -> F64 | None:
        """(3,) bias sigma at the latest fix (capped, see ``bias_cap_by_fix``), m; None
        without a bias."""
        if self.bias_sigma_m is None or not len(self):
            return None
        if self.bias_cap_by_fix:
            return np.asarray(np.minimum(self.bias_sigma_m, self._cap_sigma()[-1]),
                              dtype=np.float64)
        return self.bias_sigma_m.copy()

    def _covariance(self, src: F64, dst: F64, al: Alignment, mode: AlignMode, w: F64,
                    sig: F64, t_s: F64, t_end_s: float, cap: F64 | None = None
                    ) -> tuple[F64, F64 | None, float]:
        """Sandwich covariance (k, k), bias cross-covariance (k, 3) and variance factor.

        The bias: ``Cov(e_i, e_j) = s_i s_j exp(-|t_i - t_j| / τ)`` per axis, ``s_i`` the
        bias sigma at fix i (capped by ``cap`` (n, 3), default ``sig``); the cross term is
        with the bias at the LATEST fix (t = 0).
        """
        sb_end = self.bias_sigma_at_end()
        L, r = alignment_gain(src, dst, al, w, mode)
        k = L.shape[1]
        n = src.shape[0]
        vf = 1.0
        if self.variance_factor and 3 * n > k:
            vf = max(1.0, float(np.sum((r / sig) ** 2)) / (3 * n - k))
        C = np.einsum("nja,na,nla->jl", L, vf * sig**2, L)
        cross = None
        if self.bias_sigma_m is not None:
            tau = self.bias_tau_s
            K = np.exp(-np.abs(t_s[:, None] - t_s[None, :]) / tau)
            c_end = np.exp(-np.abs(t_end_s - t_s) / tau)
            cross = np.zeros((k, 3))
            assert sb_end is not None            # a bias model and at least one fix
            for a in range(3):
                sb = np.full(n, float(self.bias_sigma_m[a]))
                if self.bias_cap_by_fix:
                    sb = np.minimum(sb, (sig if cap is None else cap)[:, a])
                La = L[:, :, a]                                  # (n, k)
                C += La.T @ (np.outer(sb, sb) * K) @ La
                cross[:, a] = La.T @ (sb * sb_end[a] * c_end)
        return 0.5 * (C + C.T), cross, vf

    def solve(self) -> GpsAlignment:
        """Solve the alignment ``p_E_G ≈ R_E_V p_V_G + p_E_V`` over the collected pairs.

        Returns:
            the :class:`GpsAlignment` (unpacks as ``R_E_V, p_E_V, covariance``).

        Raises:
            AlignmentDeferred: the latest fix is an outlier (outlier rejection on), or the
                yaw sigma exceeds ``max_yaw_sigma_deg`` before ``max_distance_m``.
            AlignmentError: too few pairs or degenerate geometry (``se3``: collinear track).
        """
        sol = self._solve()
        if self.max_yaw_sigma_deg is not None and sol.distance_m < self.max_distance_m:
            sy = _ypr_sigma_deg(sol.R_E_V, sol.covariance[:3, :3])[0]
            if sy > self.max_yaw_sigma_deg:
                raise AlignmentDeferred(
                    f"GPS alignment deferred: yaw sigma {sy:.1f} deg > "
                    f"{self.max_yaw_sigma_deg:g} deg after {sol.distance_m:.0f} m")
        return sol

    def _solve(self) -> GpsAlignment:
        if len(self) < 3:
            raise AlignmentError(f"GPS alignment needs >= 3 fixes, got {len(self)}")
        src_all = np.asarray(self._p_V)
        dst_all = np.asarray(self._p_E)
        sig_all = np.asarray(self._sigma)
        st_all = np.asarray(self._stamps, dtype=np.int64)
        w_all = 1.0 / np.mean(sig_all**2, axis=1)
        stamp, dist = int(st_all[-1]), self.distance_m
        keep = self._inliers(src_all, dst_all, w_all)
        if not keep[-1]:
            raise AlignmentDeferred(
                f"GPS alignment deferred: the latest fix is an outlier of the fit "
                f"({int((~keep).sum())} of {keep.size} fixes rejected)")
        src, dst, sig, w = src_all[keep], dst_all[keep], sig_all[keep], w_all[keep]
        cap = self._cap_sigma()[keep]
        t_s = (st_all[keep] - st_all[-1]) * 1e-9
        n, n_out = int(keep.sum()), int((~keep).sum())
        if self.mode in ("se3", "auto"):
            try:
                al = align_se3(src, dst, w)
                cov, cross, vf = self._covariance(src, dst, al, AlignMode.SE3, w, sig, t_s, 0.0,
                                                  cap)
                sp, sr = _tilt_sigma_deg(al.R, cov[:3, :3])
                if self.mode == "se3" or max(sp, sr) <= self.max_tilt_sigma_deg:
                    return GpsAlignment(al.R, al.t, cov, AlignMode.SE3, al.rmse_m, n, stamp,
                                        dist, cross, n_out, vf)
            except AlignmentError:
                if self.mode == "se3":
                    raise
        al4 = align_4dof(src, dst, w)
        c4, x4, vf = self._covariance(src, dst, al4, AlignMode.FOUR_DOF, w, sig, t_s, 0.0,
                                      cap)
        cov = np.zeros((6, 6))
        st = math.radians(self.tilt_sigma_deg)
        cov[0, 0] = cov[1, 1] = st**2
        idx = np.array([2, 3, 4, 5])                           # R Rz(dyaw) = R Exp(e_z dyaw)
        cov[np.ix_(idx, idx)] = c4
        cross6 = None
        if x4 is not None:
            cross6 = np.zeros((6, 3))
            cross6[idx] = x4
        return GpsAlignment(al4.R, al4.t, cov, AlignMode.FOUR_DOF, al4.rmse_m, n, stamp, dist,
                            cross6, n_out, vf)


@dataclass(frozen=True, eq=False)
class Realignment:
    """A re-solved V→E extrinsic after a divergence (:func:`realign_extrinsic`).

    Attributes:
        R_E_V: (3, 3) the new rotation of V into E (the old one turned about E's z).
        p_E_V: (3,) the new origin of V in E, m.
        dyaw_rad: the yaw turn applied to the old extrinsic, rad.
        yaw_sigma_rad: 1-sigma of the new yaw (scaled by the a-posteriori variance factor).
        rmse_m: RMS residual of the fit, m.
        n: fixes used.
        distance_m: antenna path length in V over them, m.
    """

    R_E_V: F64
    p_E_V: F64
    dyaw_rad: float
    yaw_sigma_rad: float
    rmse_m: float
    n: int
    distance_m: float


def nonlinear_regime(sigma_e_rad: float, p_norm_m: float, sigma_ref_m: float,
                     k: float) -> bool:
    """Whether a GPS update is in the extrinsic rotation's nonlinear regime.

    The second-order term of ``R_E_V Exp(Aδ) p_V_G`` at 3 sigma, ``½ (3 σ_e)² |p_V_G|``, is
    compared with ``k`` times ``sigma_ref_m``: the smallest 1-sigma of the innovation without
    the extrinsic's share (the fix's noise, the base pose's and the GPS bias's
    uncertainty). A chord error well inside that spread is not worth a loosened gate or an
    iterated update; one beyond it is the linearization's, not an outlier.

    Args:
        sigma_e_rad: the largest 1-sigma of the estimated extrinsic angles, rad.
        p_norm_m: ``|p_V_G|``, the antenna's distance from V's origin, m.
        sigma_ref_m: the innovation's smallest 1-sigma without the extrinsic, m.
        k: ``gps_gate_nonlinearity`` (both back-ends; the smoother's ``|p|`` is horizontal).
    """
    return 0.5 * (3.0 * sigma_e_rad) ** 2 * p_norm_m > k * sigma_ref_m


def realign_extrinsic(R_E_V: F64, p_E_V: F64, p_V_G: ArrayLike, p_E_G: ArrayLike,
                      sigma_m: ArrayLike, *, min_fixes: int = 10,
                      min_distance_m: float = 20.0,
                      max_rmse_m: float = 5.0) -> Realignment | None:
    """Re-solve the yaw and translation of the V→E extrinsic from recent fixes.

    After a divergence (a burst of wheel slip turns the heading by tens of degrees in
    seconds; the GPS fixes are then rejected as outliers) the odometry since the fault is
    still self-consistent, only turned and shifted against E. The 4-DoF fit
    ``p_E_G ≈ Rz(ψ) (R_E_V p_V_G + p_E_V) + t`` of the antenna positions predicted by the
    current extrinsic onto the fixes gives the turn ``ψ`` and shift ``t``; the new extrinsic is
    ``Rz(ψ) R_E_V``, ``Rz(ψ) p_E_V + t`` (pitch and roll of the old one kept).

    Args:
        R_E_V: (3, 3) the current extrinsic rotation.
        p_E_V: (3,) the current extrinsic translation, m.
        p_V_G: (N, 3) the antenna positions in V at the fixes' stamps (the odometry's).
        p_E_G: (N, 3) the fixes in E.
        sigma_m: (N, 3) the fixes' (east, north, up) 1-sigma, m.
        min_fixes: fewer fixes: no solution.
        min_distance_m: a shorter antenna path: no solution (the yaw is not determined).
        max_rmse_m: a worse fit (the odometry itself is not consistent over the fixes):
            no solution.

    Returns:
        the :class:`Realignment`, or None when the fixes do not determine it.
    """
    pv = np.asarray(p_V_G, dtype=np.float64).reshape(-1, 3)
    pe = np.asarray(p_E_G, dtype=np.float64).reshape(-1, 3)
    sg = np.asarray(sigma_m, dtype=np.float64).reshape(-1, 3)
    n = pv.shape[0]
    if n < max(3, min_fixes) or pe.shape[0] != n or sg.shape[0] != n:
        return None
    dist = float(np.linalg.norm(np.diff(pv, axis=0), axis=1).sum())
    if dist < min_distance_m:
        return None
    R0 = np.asarray(R_E_V, dtype=np.float64)
    p0 = np.asarray(p_E_V, dtype=np.float64).reshape(3)
    pred = pv @ R0.T + p0
    w = 1.0 / np.mean(sg**2, axis=1)
    try:
        al = align_4dof(pred, pe, w)
        s_rms = np.sqrt(np.mean(sg**2, axis=0))
        cov = alignment_covariance(pred, pe, al, s_rms, AlignMode.FOUR_DOF)
    except AlignmentError:
        return None
    if not (math.isfinite(al.rmse_m) and al.rmse_m <= max_rmse_m):
        return None
    vf = max(1.0, al.rmse_m**2 / float(np.mean(s_rms**2)))
    yaw_sigma = math.sqrt(max(float(cov[0, 0]), 0.0) * vf)
    dyaw = math.atan2(al.R[1, 0], al.R[0, 0])
    return Realignment(al.R @ R0, al.R @ p0 + al.t, dyaw, yaw_sigma, float(al.rmse_m), n, dist)
