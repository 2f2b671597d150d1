"""The MSCKF visual update: feature store, triangulation, nullspace projection, compression.

As OpenVINS's ``UpdaterMSCKF`` (Mourikis & Roumeliotis 2007): the features whose tracks
ended, or that were seen in a clone about to be marginalized, are triangulated from the
clones (linear 3-D solve, then Levenberg-Marquardt in inverse depth anchored in the first
observing camera), rejected when their parallax is too low, the solve ill-conditioned, the
point behind a camera or too far, or the reprojection error large. Their stacked residuals
in normalized coordinates are projected onto the left nullspace of the feature Jacobian
(batched Householder QR), chi²-gated per feature, compressed when taller than the clone
state (through the normal matrix, equivalent to the QR compression), and handed to
:func:`gpsvwo.backends.msckf.helper.update`. Everything is vectorized over the
features of equal track length.
"""

from __future__ import annotations

import math
from collections import Counter
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray

from gpsvwo.backends.msckf import helper
from gpsvwo.backends.msckf.config import (
    PSD_TOLERANCE,
    TRI_GN_ITERATIONS,
    TRI_MAX_CONDITION,
    MsckfConfig,
)
from gpsvwo.backends.msckf.models import camera_residuals, inverse_depth_residuals
from gpsvwo.backends.msckf.state import MsckfState, clone_name

F64 = NDArray[np.float64]

__all__ = ["FeatureStore", "VisualResult", "compress", "triangulate", "visual_update"]


class FeatureStore:
    """Per-track observations keyed by clone stamp, bounded by the sliding window.

    ``track id -> {stamp_ns: xn (2,)}``; :meth:`drop_stamp` removes a marginalized clone's
    observations, :meth:`remove` a used track, so the store never outgrows the window.
    """

    def __init__(self) -> None:
        self._obs: dict[int, dict[int, F64]] = {}
        self._last: dict[int, int] = {}

    def __len__(self) -> int:
        return len(self._obs)

    def __contains__(self, tid: object) -> bool:
        return tid in self._obs

    def add(self, stamp_ns: int, track_ids: NDArray[np.int64], xn: F64) -> None:
        """Add the observations (K,) ids and (K, 2) normalized coordinates of one frame."""
        s = int(stamp_ns)
        for tid, x in zip(track_ids.tolist(), xn, strict=True):
            self._obs.setdefault(tid, {})[s] = x
            self._last[tid] = s

    def track_ids(self) -> list[int]:
        """All stored track ids."""
        return list(self._obs)

    def not_seen_at(self, stamp_ns: int) -> set[int]:
        """Tracks whose last observation is older than ``stamp_ns`` (they ended)."""
        return {t for t, s in self._last.items() if s < stamp_ns}

    def seen_at(self, stamps: set[int]) -> set[int]:
        """Tracks with an observation at any of ``stamps``."""
        return {t for t, o in self._obs.items() if not stamps.isdisjoint(o)}

    def observations(self, tid: int) -> tuple[list[int], F64]:
        """``(stamps oldest first, xn (m, 2))`` of a track."""
        o = self._obs[tid]
        st = sorted(o)
        return st, np.array([o[s] for s in st])

    def length(self, tid: int) -> int:
        """Number of observations of a track."""
        return len(self._obs[tid])

    def remove(self, tid: int) -> None:
        """Forget a track (used or rejected)."""
        self._obs.pop(tid, None)
        self._last.pop(tid, None)

    def drop_stamp(self, stamp_ns: int) -> None:
        """Forget every observation at ``stamp_ns`` (its clone was marginalized)."""
        s = int(stamp_ns)
        empty = []
        for t, o in self._obs.items():
            if o.pop(s, None) is not None and not o:
                empty.append(t)
        for t in empty:
            self.remove(t)


@dataclass
class VisualResult:
    """What one visual update did.

    Attributes:
        candidates: features offered.
        used: features whose rows entered the update.
        rejected: count per reason.
        rows: residual rows after the nullspace projection (before compression).
        accepted: whether the stacked update was applied.
        chi2_per_dof: mean of the accepted features' ``chi² / dof``.
    """

    candidates: int = 0
    used: int = 0
    rejected: Counter[str] = field(default_factory=Counter)
    rows: int = 0
    accepted: bool = False
    chi2_per_dof: float = float("nan")


@dataclass(frozen=True, eq=False)
class Triangulation:
    """Triangulated features of one group (equal track length m).

    Attributes:
        ok: (F,) success flags.
        p_V_f: (F, 3) positions in V, m (NaN where not ok).
        reason: (F,) rejection reason ('' when ok).
    """

    ok: NDArray[np.bool_]
    p_V_f: F64
    reason: NDArray[np.str_]


def triangulate(xn: F64, R_V_C: F64, p_V_C: F64, cfg: MsckfConfig, focal_px: float
                ) -> Triangulation:
    """Triangulate F features seen by m cameras each (vectorized).

    Linear step: with unit bearings ``b_i`` in the anchor camera A (the first), solve
    ``Σ (I - b_i b_iᵀ) p_A_f = Σ (I - b_i b_iᵀ) p_A_Ci`` (the 3-D method of OpenVINS). Then
    Levenberg-Marquardt on :func:`gpsvwo.backends.msckf.models.inverse_depth_residuals`.

    Args:
        xn: (F, m, 2) undistorted normalized observations.
        R_V_C: (F, m, 3, 3) camera attitudes in V.
        p_V_C: (F, m, 3) camera positions in V, m.
        cfg: thresholds (``tri_*``).
        focal_px: focal length to express the reprojection error in pixels.

    Returns:
        the :class:`Triangulation`.
    """
    F, m = xn.shape[:2]
    reason = np.full(F, "", dtype=object)
    R_V_A, p_V_A = R_V_C[:, 0], p_V_C[:, 0]
    R_A_C = np.einsum("fji,fmjk->fmik", R_V_A, R_V_C)
    p_A_C = np.einsum("fji,fmj->fmi", R_V_A, p_V_C - p_V_A[:, None])
    b = np.einsum("fmij,fmj->fmi", R_A_C, np.concatenate([xn, np.ones((F, m, 1))], -1))
    b /= np.linalg.norm(b, axis=-1, keepdims=True)
    # parallax: largest angle between the anchor bearing and any other
    cosang = np.clip(np.einsum("fi,fmi->fm", b[:, 0], b), -1.0, 1.0)
    parallax = np.degrees(np.arccos(cosang.min(axis=1)))
    reason[parallax < cfg.tri_min_parallax_deg] = "parallax"
    N = np.eye(3) - b[..., :, None] * b[..., None, :]           # (F, m, 3, 3)
    A = N.sum(axis=1)
    rhs = np.einsum("fmij,fmj->fi", N, p_A_C)
    ev = np.linalg.eigvalsh(A)
    with np.errstate(divide="ignore", invalid="ignore"):
        cond = ev[:, 2] / ev[:, 0]
    bad_cond = ~((ev[:, 0] > 0) & (cond < TRI_MAX_CONDITION))  # round-off can make ev0 < 0
    reason[(reason == "") & bad_cond] = "condition"
    A_safe = np.where(bad_cond[:, None, None], np.eye(3), A)
    p_A_f = np.linalg.solve(A_safe, rhs[..., None])[..., 0]
    z = p_A_f[:, 2]
    bad_depth = ~((z > cfg.tri_min_depth_m) & (z < cfg.visual.max_depth_m))
    reason[(reason == "") & bad_depth] = "depth"
    ok = reason == ""
    # Levenberg-Marquardt in inverse depth
    zs = np.where(ok, z, 1.0)
    abr = np.column_stack([p_A_f[:, 0] / zs, p_A_f[:, 1] / zs, 1.0 / zs])
    R_C_A = np.swapaxes(R_A_C, -1, -2)
    p_C_A = -np.einsum("fmij,fmj->fmi", R_C_A, p_A_C)
    lam = np.full(F, 1e-3)
    r, H, _ = inverse_depth_residuals(xn, R_C_A, p_C_A, abr[:, None, :])
    cost = np.einsum("fmi,fmi->f", r, r)
    for _ in range(TRI_GN_ITERATIONS):
        Hf = H.reshape(F, 2 * m, 3)
        rf = r.reshape(F, 2 * m)
        JtJ = np.einsum("fki,fkj->fij", Hf, Hf)
        g = np.einsum("fki,fk->fi", Hf, rf)
        damp = JtJ + lam[:, None, None] * (np.diagonal(JtJ, axis1=1, axis2=2)[:, None, :]
                                           * np.eye(3))
        damp[~ok] = np.eye(3)
        step = -np.linalg.solve(damp, g[..., None])[..., 0]
        cand = abr + step
        r2, H2, _ = inverse_depth_residuals(xn, R_C_A, p_C_A, cand[:, None, :])
        c2 = np.einsum("fmi,fmi->f", r2, r2)
        better = ok & np.isfinite(c2) & (c2 < cost)
        abr = np.where(better[:, None], cand, abr)
        r = np.where(better[:, None, None], r2, r)
        H = np.where(better[:, None, None, None], H2, H)
        cost = np.where(better, c2, cost)
        lam = np.where(better, lam * 0.1, lam * 10.0)
        # converged: every accepted step tiny (1e-7 in normalized units / inverse metres)
        if not np.any(ok & (np.max(np.abs(step), axis=1) > 1e-7) & (lam < 1e3)):
            break
    _, _, depth = inverse_depth_residuals(xn, R_C_A, p_C_A, abr[:, None, :])
    with np.errstate(invalid="ignore"):
        bad = ~((abr[:, 2] > 0) & np.all(depth > cfg.tri_min_depth_m, axis=1)
                & (1.0 / abr[:, 2] < cfg.visual.max_depth_m))
    reason[(reason == "") & bad] = "depth"
    reproj = np.sqrt(np.max(np.einsum("fmi,fmi->fm", r, r), axis=1)) * focal_px
    reason[(reason == "") & ~(reproj <= cfg.tri_max_reprojection_px)] = "reprojection"
    ok = reason == ""
    rho = np.where(ok, abr[:, 2], 1.0)
    p_A = np.column_stack([abr[:, 0], abr[:, 1], np.ones(F)]) / rho[:, None]
    p_V_f = np.einsum("fij,fj->fi", R_V_A, p_A) + p_V_A
    p_V_f[~ok] = np.nan
    return Triangulation(ok, p_V_f, reason.astype(str))


def visual_update(state: MsckfState, store: FeatureStore, track_ids: list[int],
                  R_O_C: F64, p_O_C: F64, focal_px: float, cfg: MsckfConfig, *,
                  fej: bool = True) -> VisualResult:
    """Run one MSCKF update with the given tracks (all of them are removed from the store).

    Args:
        state: the filter state (updated through the helper).
        store: the observation store.
        track_ids: candidate tracks (longest first are kept, up to the config's maximum).
        R_O_C: (3, 3) camera-to-odometer rotation.
        p_O_C: (3,) camera position in O, m.
        focal_px: focal length converting the pixel sigma to normalized coordinates, px.
        cfg: configuration.
        fej: Jacobians at the clones' first estimates (default ``cfg.fej``; the filter
            turns them off once GPS is fused, see ``MsckfConfig.fej_with_gps``).

    Returns:
        the :class:`VisualResult`.
    """
    res = VisualResult(candidates=len(track_ids))
    clone_stamps = list(state.clones)
    col_of = {s: i for i, s in enumerate(clone_stamps)}
    tracks: list[tuple[int, list[int], F64]] = []
    for tid in track_ids:
        st, xn = store.observations(tid)
        keep = [i for i, s in enumerate(st) if s in col_of]
        store.remove(tid)
        if len(keep) < cfg.visual.min_observations:
            res.rejected["too_few_observations"] += 1
            continue
        tracks.append((tid, [st[i] for i in keep], xn[keep]))
    tracks.sort(key=lambda t: -len(t[1]))
    if len(tracks) > cfg.visual.max_features:
        res.rejected["over_budget"] += len(tracks) - cfg.visual.max_features
        tracks = tracks[: cfg.visual.max_features]
    if not tracks:
        return res
    Rc = np.array([state.clones[s][0] for s in clone_stamps])      # (N, 3, 3)
    pc = np.array([state.clones[s][1] for s in clone_stamps])      # (N, 3)
    if fej:             # Jacobians at the clones' first estimates, residuals at the current
        Rj = np.array([state.fej[clone_name(s)][0] for s in clone_stamps])
        pj = np.array([state.fej[clone_name(s)][1] for s in clone_stamps])
    else:
        Rj, pj = Rc, pc
    P_cl = state.cov([clone_name(s) for s in clone_stamps])        # (6N, 6N)
    sigma_n = cfg.visual.pixel_sigma_px / focal_px
    var_n = sigma_n**2
    n_cols = 6 * len(clone_stamps)
    groups: dict[int, list[tuple[int, list[int], F64]]] = {}
    for t in tracks:
        groups.setdefault(len(t[1]), []).append(t)
    H_blocks: list[F64] = []
    r_blocks: list[F64] = []
    c2dof: list[float] = []
    for m, grp in groups.items():
        F = len(grp)
        ci = np.array([[col_of[s] for s in g[1]] for g in grp])        # (F, m)
        xn = np.array([g[2] for g in grp])                              # (F, m, 2)
        R_V_O, p_V_O = Rc[ci], pc[ci]
        R_V_C = R_V_O @ R_O_C
        p_V_C = p_V_O + np.einsum("fmij,j->fmi", R_V_O, p_O_C)
        tri = triangulate(xn, R_V_C, p_V_C, cfg, focal_px)
        for reason in tri.reason[~tri.ok]:
            res.rejected[str(reason)] += 1
        if not np.any(tri.ok):
            continue
        ci, xn, R_V_O, p_V_O = ci[tri.ok], xn[tri.ok], R_V_O[tri.ok], p_V_O[tri.ok]
        p_f = tri.p_V_f[tri.ok]
        F = p_f.shape[0]
        r, H_pose, H_pf, _ = camera_residuals(xn, R_V_O, p_V_O, R_O_C, p_O_C, p_f[:, None, :])
        if fej:
            _, H_pose, H_pf, _ = camera_residuals(xn, Rj[ci], pj[ci], R_O_C, p_O_C,
                                                  p_f[:, None, :])
        # clone Jacobians scattered into the global clone columns: (F, 2m, n_cols)
        k = 2 * m - 3
        H4 = np.zeros((F, m, n_cols, 2))
        cols = 6 * ci[:, :, None] + np.arange(6)                        # (F, m, 6)
        H4[np.arange(F)[:, None, None], np.arange(m)[None, :, None], cols] = np.swapaxes(
            H_pose, 2, 3)
        B = np.empty((F, 2 * m, n_cols + 1))
        B[:, :, :n_cols] = H4.transpose(0, 1, 3, 2).reshape(F, 2 * m, n_cols)
        B[:, :, n_cols] = r.reshape(F, 2 * m)
        # left-nullspace projection: Q2ᵀ [H_x | r], Q2 the last 2m-3 columns of the
        # complete (Householder) QR of the feature Jacobian H_f (2m, 3)
        Q = np.linalg.qr(H_pf.reshape(F, 2 * m, 3), mode="complete")[0]
        Bo = np.swapaxes(Q[:, :, 3:], 1, 2) @ B                         # (F, k, n_cols+1)
        H_o, r_o = Bo[:, :, :n_cols], Bo[:, :, n_cols]
        S = ((H_o.reshape(F * k, n_cols) @ P_cl).reshape(F, k, n_cols)
             @ np.swapaxes(H_o, 1, 2)) + var_n * np.eye(k)
        try:
            L = np.linalg.cholesky(S)
        except np.linalg.LinAlgError:
            res.rejected["innovation_not_pd"] += F
            continue
        y = np.linalg.solve(L, r_o[..., None])[..., 0]
        c2 = np.einsum("fi,fi->f", y, y)
        passed = c2 <= helper.chi2_threshold(k, cfg.visual_chi2_prob)
        res.rejected["chi2"] += int(np.count_nonzero(~passed))
        if not np.any(passed):
            continue
        c2dof.extend((c2[passed] / k).tolist())
        H_blocks.append(H_o[passed].reshape(-1, n_cols))
        r_blocks.append(r_o[passed].ravel())
        res.used += int(np.count_nonzero(passed))
    if not r_blocks:
        return res
    H = np.concatenate(H_blocks, axis=0)
    r_all = np.concatenate(r_blocks)
    n_rows = r_all.shape[0]
    res.rows = n_rows
    res.chi2_per_dof = float(np.mean(c2dof))
    if n_rows > n_cols:
        H, r_all = compress(H, r_all)
    names = [clone_name(s) for s in clone_stamps]
    out = helper.update(state, names, H, r_all, var_n * np.eye(H.shape[0]), None,
                        True, PSD_TOLERANCE)
    res.accepted = out.accepted
    return res


def compress(H: F64, r: F64) -> tuple[F64, F64]:
    """Measurement compression of a tall system with isotropic noise.

    The EKF update depends only on ``HᵀH`` and ``Hᵀr`` when ``R = σ² I``, so ``(H, r)``
    (m, n), (m,) is replaced by ``H_c = D^½ Vᵀ``, ``r_c = D^-½ Vᵀ Hᵀ r`` from
    ``HᵀH = V D Vᵀ``, dropping the directions with ``D ≈ 0`` (VWO's global translation and
    yaw, which vision cannot see). Equivalent to the QR compression of OpenVINS
    (``H_cᵀH_c = HᵀH``, ``H_cᵀr_c = Hᵀr``) for a third of the flops, since Q is never needed.

    Returns:
        ``(H_c (k, n), r_c (k,))`` with ``k <= n``.
    """
    Lam = H.T @ H
    D, V = np.linalg.eigh(0.5 * (Lam + Lam.T))
    keep = D > 1e-12 * max(float(D[-1]), 1e-300)
    sq = np.sqrt(D[keep])
    Vk = V[:, keep]
    return sq[:, None] * Vk.T, (Vk.T @ (H.T @ r)) / sq


def focal_length(fx: float, fy: float) -> float:
    """Mean focal length used to convert pixel noise to normalized coordinates, px."""
    return 0.5 * (fx + fy) if math.isfinite(fx + fy) else 1.0
