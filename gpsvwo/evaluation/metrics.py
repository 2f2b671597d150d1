"""Trajectory metrics: association by stamp, ATE (SE(3) / 4-DoF / no alignment), RPE, error series.

Conventions (docs/evaluation.md):

* The *estimate* ``P_i = T_A_O(t_i)`` is compared with the *reference* (ground truth)
  ``Q_i`` interpolated at the estimate's stamps ``t_i`` (:func:`associate`): SO(3)
  geodesic for the rotation and linear for the position
  (:func:`gpsvwo.geometry.interpolate_pose`). Estimates outside the reference's time span,
  or inside a reference gap longer than ``max_gap_s``, are dropped.
* ATE aligns the estimate's positions onto the reference's (:mod:`gpsvwo.alignment`, the
  same Umeyama/Horn solvers the estimators' initialization uses): ``SE3`` (Umeyama without
  scale, the paper's metric), ``FOUR_DOF`` (yaw + translation, for gravity-aligned frames)
  or ``NONE`` (compare in E as they are). The per-pose error is
  ``e_i = || q_i - (s R p_i + t) ||`` (m). Which alignment is used follows one rule,
  :func:`align_for_ate`, for every ATE gpsvwo reports (``gpsvwo run``'s metrics, ``gpsvwo
  eval``, the benchmark): an SE(3) alignment whose rotation about the direction of travel
  the geometry does not determine falls back to 4-DoF, and says so.
* RPE compares relative motions, which no global alignment changes: with
  ``E_ij = (Q_i^-1 Q_j)^-1 (P_i^-1 P_j)``, the translational error is ``||t(E_ij)||`` and
  the rotational error the angle of ``R(E_ij)``. :func:`rpe_kitti` uses pairs at path
  lengths 100, 200, ..., 800 m along the reference and reports % and deg/m, as the KITTI
  odometry devkit; :func:`rpe_delta` uses pairs a fixed number of frames, seconds or
  metres apart and reports m and deg, as ``evo_rpe``.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any, Literal, TypeAlias

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy.spatial.transform import Rotation

from gpsvwo.alignment import (
    SE3_MIN_CONDITIONING,
    Alignment,
    AlignmentChoice,
    AlignMode,
    align_for_ate,
    parse_align_mode,
)
from gpsvwo.errors import AlignmentError, GpsvwoError
from gpsvwo.geometry import interpolate_pose
from gpsvwo.types import Trajectory

FloatArray: TypeAlias = NDArray[np.float64]
IntArray: TypeAlias = NDArray[np.int64]

__all__ = [
    "DEFAULT_MAX_GAP_S",
    "KITTI_LENGTHS_M",
    "Association",
    "AlignmentChoice",
    "AteResult",
    "ErrorSeries",
    "ErrorStats",
    "KittiRpeResult",
    "RpeResult",
    "SE3_MIN_CONDITIONING",
    "align_for_ate",
    "associate",
    "ate",
    "distance_error_series",
    "gps_outages",
    "parse_align_mode",
    "rpe_delta",
    "rpe_kitti",
]

DEFAULT_MAX_GAP_S: float = 0.5
"""Largest reference gap (s) an estimate stamp may be interpolated across."""
KITTI_LENGTHS_M: tuple[float, ...] = (100.0, 200.0, 300.0, 400.0, 500.0, 600.0, 700.0, 800.0)
"""The segment lengths of the KITTI odometry benchmark, m."""
_NS = 1e9


# --------------------------------------------------------------------------- helpers
def _rotations(q_wxyz: FloatArray) -> FloatArray:
    """(N, 4) wxyz -> (N, 3, 3)."""
    if q_wxyz.shape[0] == 0:
        return np.zeros((0, 3, 3))
    return np.asarray(Rotation.from_quat(q_wxyz[:, [1, 2, 3, 0]]).as_matrix())


def _quaternions(R: FloatArray) -> FloatArray:
    """(N, 3, 3) -> (N, 4) wxyz with w >= 0."""
    if R.shape[0] == 0:
        return np.zeros((0, 4))
    q = Rotation.from_matrix(R).as_quat()[:, [3, 0, 1, 2]]
    return np.asarray(q * np.where(q[:, :1] < 0.0, -1.0, 1.0))


def _rotation_angles(R: FloatArray) -> FloatArray:
    """Angles (rad) of (N, 3, 3) rotations, accurate for small and large angles."""
    if R.shape[0] == 0:
        return np.zeros(0)
    s = 0.5 * np.stack([R[:, 2, 1] - R[:, 1, 2], R[:, 0, 2] - R[:, 2, 0],
                        R[:, 1, 0] - R[:, 0, 1]], axis=1)
    c = 0.5 * (np.trace(R, axis1=1, axis2=2) - 1.0)
    return np.asarray(np.arctan2(np.linalg.norm(s, axis=1), c))


def _poses(traj: Trajectory) -> FloatArray:
    """(N, 4, 4) homogeneous poses of a trajectory."""
    n = len(traj)
    T = np.tile(np.eye(4), (n, 1, 1))
    T[:, :3, :3] = _rotations(traj.q_A_B)
    T[:, :3, 3] = traj.p_A_B
    return T


def _inv(T: FloatArray) -> FloatArray:
    """Inverse of (N, 4, 4) rigid transforms."""
    out = np.tile(np.eye(4), (T.shape[0], 1, 1))
    Rt = np.transpose(T[:, :3, :3], (0, 2, 1))
    out[:, :3, :3] = Rt
    out[:, :3, 3] = -np.einsum("nij,nj->ni", Rt, T[:, :3, 3])
    return out


@dataclass(frozen=True, slots=True)
class ErrorStats:
    """Summary statistics of a set of non-negative errors (NaN when there are none).

    Attributes:
        rmse: root mean square.
        mean: mean.
        median: median.
        max: largest.
        min: smallest.
        std: population standard deviation (ddof 0, as evo).
        n: number of errors.
    """

    rmse: float
    mean: float
    median: float
    max: float
    min: float
    std: float
    n: int

    @classmethod
    def of(cls, errors: ArrayLike) -> ErrorStats:
        """Statistics of a (N,) array."""
        e = np.asarray(errors, dtype=np.float64).reshape(-1)
        if e.size == 0:
            nan = float("nan")
            return cls(nan, nan, nan, nan, nan, nan, 0)
        return cls(float(np.sqrt(np.mean(e * e))), float(np.mean(e)), float(np.median(e)),
                   float(np.max(e)), float(np.min(e)), float(np.std(e)), int(e.size))

    def to_dict(self, unit: str = "") -> dict[str, float | int | None]:
        """``{"rmse<unit>": ..., ..., "n": n}``, NaN written as None (valid JSON)."""
        out: dict[str, float | int | None] = {}
        for k in ("rmse", "mean", "median", "max", "min", "std"):
            out[k + unit] = _json_float(getattr(self, k))
        out["n"] = self.n
        return out


def _json_float(v: float) -> float | None:
    return None if not math.isfinite(v) else float(v)


# --------------------------------------------------------------------------- association
@dataclass(frozen=True, eq=False)
class Association:
    """Estimate poses paired with the reference interpolated at their stamps.

    Attributes:
        estimate: (M,) matched estimate poses (a subset of the input, in order).
        reference: (M,) reference poses at the same stamps.
        estimate_index: (M,) indices of the matched poses in the input estimate.
        dropped_outside: estimate poses outside the reference's time span.
        dropped_gap: estimate poses inside a reference gap longer than the maximum.
    """

    estimate: Trajectory
    reference: Trajectory
    estimate_index: IntArray
    dropped_outside: int
    dropped_gap: int

    @property
    def matched(self) -> int:
        """Number of pairs."""
        return len(self.estimate)

    @property
    def stamps_ns(self) -> IntArray:
        """(M,) stamps of the pairs, ns."""
        return self.estimate.stamps_ns


def associate(estimate: Trajectory, reference: Trajectory, *,
              max_gap_s: float = DEFAULT_MAX_GAP_S) -> Association:
    """Pair every estimate pose with the reference interpolated at its stamp.

    For an estimate stamp ``t`` with reference stamps ``t_k <= t <= t_k+1``, the reference
    pose is ``interpolate_pose(Q_k, Q_k+1, (t - t_k)/(t_k+1 - t_k))`` (SO(3) geodesic,
    linear position); a stamp equal to a reference stamp takes that pose exactly.

    Args:
        estimate: the estimated poses ``T_A_B``.
        reference: the ground truth ``T_A_B`` in the same frames.
        max_gap_s: estimates whose bracketing reference poses are further apart than this
            (s) are dropped (the reference has a hole there).

    Returns:
        the pairs and the drop counts.

    Raises:
        GpsvwoError: ``max_gap_s`` not positive.
    """
    if not (max_gap_s > 0):
        raise GpsvwoError(f"max_gap_s must be > 0, got {max_gap_s}")
    te = estimate.stamps_ns
    tr = reference.stamps_ns
    n = te.shape[0]
    if n == 0 or tr.shape[0] == 0:
        empty_t = Trajectory(np.zeros(0, np.int64), np.zeros((0, 3)), np.zeros((0, 4)),
                             estimate.parent, estimate.child)
        empty_r = Trajectory(np.zeros(0, np.int64), np.zeros((0, 3)), np.zeros((0, 4)),
                             reference.parent, reference.child)
        return Association(empty_t, empty_r, np.zeros(0, np.int64), int(n), 0)
    inside = (te >= tr[0]) & (te <= tr[-1])
    k = np.clip(np.searchsorted(tr, te, side="right") - 1, 0, tr.shape[0] - 1)
    exact = inside & (tr[k] == te)
    k1 = np.minimum(k + 1, tr.shape[0] - 1)
    gap_ns = tr[k1] - tr[k]
    max_gap_ns = int(round(max_gap_s * _NS))
    ok_gap = exact | (inside & (gap_ns <= max_gap_ns))
    keep = inside & ok_gap
    idx = np.nonzero(keep)[0].astype(np.int64)
    p = np.empty((idx.size, 3))
    R = np.empty((idx.size, 3, 3))
    Rr = _rotations(reference.q_A_B)
    for out_i, i in enumerate(idx):
        kk = int(k[i])
        if exact[i]:
            p[out_i] = reference.p_A_B[kk]
            R[out_i] = Rr[kk]
            continue
        t0, t1 = int(tr[kk]), int(tr[kk + 1])
        alpha = (int(te[i]) - t0) / (t1 - t0)
        T0 = np.eye(4)
        T0[:3, :3], T0[:3, 3] = Rr[kk], reference.p_A_B[kk]
        T1 = np.eye(4)
        T1[:3, :3], T1[:3, 3] = Rr[kk + 1], reference.p_A_B[kk + 1]
        T = interpolate_pose(T0, T1, alpha)
        p[out_i] = T[:3, 3]
        R[out_i] = T[:3, :3]
    q = _quaternions(R)
    for out_i, i in enumerate(idx):  # keep the reference's own quaternions where exact
        if exact[i]:
            q[out_i] = reference.q_A_B[int(k[i])]
    est = Trajectory(te[idx], estimate.p_A_B[idx], estimate.q_A_B[idx], estimate.parent,
                     estimate.child)
    ref = Trajectory(te[idx], p, q, reference.parent, reference.child)
    return Association(est, ref, idx, int(np.count_nonzero(~inside)),
                       int(np.count_nonzero(inside & ~ok_gap)))


def _no_overlap(estimate: Trajectory, reference: Trajectory) -> str:
    """Why no estimate pose was paired: an empty trajectory, or time spans that miss."""
    if len(estimate) == 0 or len(reference) == 0:
        which = "the estimate" if len(estimate) == 0 else "the reference"
        return f"{which} holds no poses"

    def span(t: Trajectory) -> str:
        return f"{t.stamps_ns[0] * 1e-9:.3f} to {t.stamps_ns[-1] * 1e-9:.3f} s"

    return (f"no estimate pose lies inside the reference's time span (estimate: "
            f"{len(estimate)} poses, {span(estimate)}; reference: {len(reference)} poses, "
            f"{span(reference)}); are the stamps in the same clock?")


def _associated(estimate: Trajectory, reference: Trajectory, max_gap_s: float,
                association: Association | None) -> Association:
    return association if association is not None else associate(
        estimate, reference, max_gap_s=max_gap_s)


# --------------------------------------------------------------------------- ATE
@dataclass(frozen=True, eq=False)
class AteResult:
    """Absolute trajectory error after an alignment.

    Attributes:
        rmse: RMS of the position errors, m.
        mean: mean position error, m.
        median: median position error, m.
        max: largest position error, m.
        min: smallest position error, m.
        std: population standard deviation of the position errors, m.
        matched: number of estimate poses paired with the reference.
        alignment: the transform applied to the estimate (``dst = s R src + t``, identity
            for ``NONE``); its ``mode`` says which (the mode used, see ``choice``).
        errors: (M,) position error per pose ``||q_i - (s R p_i + t)||``, m.
        stamps_ns: (M,) stamps of the pairs, ns.
        rot_errors_deg: (M,) rotation error per pose, the angle of
            ``R_ref_i^T R R_est_i``, deg.
        aligned: the aligned estimate at the matched stamps (positions and orientations).
        reference: the reference interpolated at the matched stamps.
        dropped: estimate poses not matched (outside the reference span or in a gap).
        choice: the requested and the used alignment and any warning
            (:func:`align_for_ate`); None means the alignment was used as requested.
    """

    rmse: float
    mean: float
    median: float
    max: float
    min: float
    std: float
    matched: int
    alignment: Alignment
    errors: FloatArray
    stamps_ns: IntArray
    rot_errors_deg: FloatArray
    aligned: Trajectory
    reference: Trajectory
    dropped: int = 0
    choice: AlignmentChoice | None = None

    @property
    def mode(self) -> AlignMode:
        """The alignment mode used."""
        return self.alignment.mode

    @property
    def requested_mode(self) -> AlignMode:
        """The alignment mode asked for (differs from :attr:`mode` after a fallback)."""
        return self.choice.requested if self.choice is not None else self.alignment.mode

    @property
    def warning(self) -> str | None:
        """What was degenerate about the requested alignment and what was done, or None."""
        return self.choice.warning if self.choice is not None else None

    @property
    def horizontal_errors(self) -> FloatArray:
        """(M,) horizontal (east/north) part of each position error after the alignment, m."""
        d = self.reference.p_A_B[:, :2] - self.aligned.p_A_B[:, :2]
        return np.asarray(np.linalg.norm(d, axis=1), dtype=np.float64)

    @property
    def horizontal_rmse(self) -> float:
        """RMS of the horizontal (east/north) position errors after the alignment, m."""
        return ErrorStats.of(self.horizontal_errors).rmse

    def to_dict(self) -> dict[str, Any]:
        """Plain-data summary (no per-pose arrays) with the ``ate_*_m`` keys of ``gpsvwo eval``."""
        R = self.alignment.R
        yaw = math.degrees(math.atan2(R[1, 0], R[0, 0]))
        rot = ErrorStats.of(self.rot_errors_deg)
        kappa = self.choice.conditioning if self.choice is not None else None
        return {
            "alignment": self.alignment.mode.value,
            "alignment_requested": self.requested_mode.value,
            "alignment_warning": self.warning,
            "alignment_conditioning": None if kappa is None else _json_float(kappa),
            "matched": self.matched,
            "dropped": self.dropped,
            "ate_rmse_m": _json_float(self.rmse),
            "ate_horizontal_rmse_m": _json_float(self.horizontal_rmse),
            "ate_mean_m": _json_float(self.mean),
            "ate_median_m": _json_float(self.median),
            "ate_max_m": _json_float(self.max),
            "ate_min_m": _json_float(self.min),
            "ate_std_m": _json_float(self.std),
            "ate_rot_rmse_deg": _json_float(rot.rmse),
            "ate_rot_mean_deg": _json_float(rot.mean),
            "alignment_yaw_deg": yaw,
            "alignment_rotation_deg": math.degrees(float(_rotation_angles(R[None])[0])),
            "alignment_t_m": [float(v) for v in self.alignment.t],
            "alignment_scale": float(self.alignment.scale),
        }


def ate(estimate: Trajectory, reference: Trajectory, align_mode: AlignMode | str = AlignMode.SE3,
        *, max_gap_s: float = DEFAULT_MAX_GAP_S, association: Association | None = None,
        fallback: bool = True) -> AteResult:
    """Absolute trajectory error of ``estimate`` against ``reference``.

    The estimate's positions are aligned onto the reference's by the rule of
    :func:`align_for_ate` (``SE3`` = Umeyama without scale, ``FOUR_DOF`` = yaw +
    translation, ``NONE`` = as they are, in E; ``SIM3`` is accepted too; a degenerate
    ``SE3`` falls back to ``FOUR_DOF`` with a warning in ``choice``), then
    ``e_i = ||q_i - (s R p_i + t)||``.

    Args:
        estimate: (N poses) the estimate ``T_A_B``.
        reference: the ground truth ``T_A_B`` (same frames), interpolated at the estimate's
            stamps (:func:`associate`).
        align_mode: :class:`AlignMode` or its value (``"se3"``, ``"4dof"``, ``"none"``).
        max_gap_s: see :func:`associate`.
        association: reuse a precomputed association (then ``max_gap_s`` is ignored).
        fallback: False raises on a degenerate ``SE3`` instead of falling back to 4-DoF.

    Returns:
        the statistics, per-pose errors and aligned trajectory.

    Raises:
        AlignmentError: no pose matched, or degenerate geometry for the alignment (fewer
            than 3 pairs, coincident points, no horizontal motion for 4-DoF, a degenerate
            Sim(3); a degenerate SE(3) with ``fallback=False``).
    """
    mode = parse_align_mode(align_mode)
    a = _associated(estimate, reference, max_gap_s, association)
    if a.matched == 0:
        raise AlignmentError(_no_overlap(estimate, reference))
    src, dst = a.estimate.p_A_B, a.reference.p_A_B
    al, choice = align_for_ate(src, dst, mode, fallback=fallback)
    p_al = al.scale * src @ al.R.T + al.t
    errors = np.linalg.norm(dst - p_al, axis=1)
    R_est = _rotations(a.estimate.q_A_B)
    R_al = np.einsum("ij,njk->nik", al.R, R_est)
    R_ref = _rotations(a.reference.q_A_B)
    rot_err = np.degrees(_rotation_angles(np.einsum("nji,njk->nik", R_ref, R_al)))
    aligned = Trajectory(a.stamps_ns, p_al, _quaternions(R_al), reference.parent, estimate.child)
    st = ErrorStats.of(errors)
    return AteResult(st.rmse, st.mean, st.median, st.max, st.min, st.std, a.matched, al,
                     errors, a.stamps_ns.copy(), rot_err, aligned, a.reference,
                     a.dropped_outside + a.dropped_gap, choice)


# --------------------------------------------------------------------------- RPE
def _relative_errors(P: FloatArray, Q: FloatArray, i: IntArray,
                     j: IntArray) -> tuple[FloatArray, FloatArray]:
    """Translation (m) and rotation (rad) of ``E_ij = (Q_i^-1 Q_j)^-1 (P_i^-1 P_j)``."""
    dP = _inv(P[i]) @ P[j]
    dQ = _inv(Q[i]) @ Q[j]
    E = _inv(dQ) @ dP
    return np.linalg.norm(E[:, :3, 3], axis=1), _rotation_angles(E[:, :3, :3])


@dataclass(frozen=True, eq=False)
class KittiRpeResult:
    """Relative pose error over path-length segments, as the KITTI odometry benchmark.

    Attributes:
        t_err_pct: mean translational error over all segments, % of the segment length.
        r_err_deg_per_m: mean rotational error over all segments, deg/m.
        lengths_m: (L,) the segment lengths, m.
        per_length_t_err_pct: (L,) mean translational error per length, % (NaN if none).
        per_length_r_err_deg_per_m: (L,) mean rotational error per length, deg/m.
        per_length_count: (L,) number of segments per length.
        segment_start_ns: (S,) stamp of each segment's first pose, ns.
        segment_end_ns: (S,) stamp of each segment's last pose, ns.
        segment_length_m: (S,) nominal length of each segment, m.
        segment_t_err_pct: (S,) translational error of each segment, %.
        segment_r_err_deg_per_m: (S,) rotational error of each segment, deg/m.
        matched: number of associated poses the segments were taken from.
        path_length_m: length of the matched reference path, m.
    """

    t_err_pct: float
    r_err_deg_per_m: float
    lengths_m: FloatArray
    per_length_t_err_pct: FloatArray
    per_length_r_err_deg_per_m: FloatArray
    per_length_count: IntArray
    segment_start_ns: IntArray
    segment_end_ns: IntArray
    segment_length_m: FloatArray
    segment_t_err_pct: FloatArray
    segment_r_err_deg_per_m: FloatArray
    matched: int
    path_length_m: float

    @property
    def segments(self) -> int:
        """Number of segments evaluated."""
        return int(self.segment_start_ns.shape[0])

    def to_dict(self) -> dict[str, Any]:
        """Plain-data summary (NaN as None)."""
        return {
            "rpe_t_err_pct": _json_float(self.t_err_pct),
            "rpe_r_err_deg_per_m": _json_float(self.r_err_deg_per_m),
            "segments": self.segments,
            "path_length_m": self.path_length_m,
            "per_length": [
                {"length_m": float(L), "t_err_pct": _json_float(float(t)),
                 "r_err_deg_per_m": _json_float(float(r)), "count": int(c)}
                for L, t, r, c in zip(self.lengths_m, self.per_length_t_err_pct,
                                      self.per_length_r_err_deg_per_m, self.per_length_count,
                                      strict=True)],
        }


def rpe_kitti(estimate: Trajectory, reference: Trajectory, *,
              lengths_m: Sequence[float] = KITTI_LENGTHS_M, step: int = 10,
              max_gap_s: float = DEFAULT_MAX_GAP_S,
              association: Association | None = None) -> KittiRpeResult:
    """KITTI-style relative pose error over 100-800 m (the devkit's ``calcSequenceErrors``).

    Every ``step``-th associated pose ``i`` starts one segment per length ``L``; it ends at
    the first pose ``j`` whose path distance along the reference exceeds ``d_i + L``
    (segments running past the end are left out). With ``E = (Q_i^-1 Q_j)^-1 (P_i^-1 P_j)``
    the segment's errors are ``100 ||t(E)|| / L`` (%) and ``angle(R(E)) / L`` (deg/m);
    the overall numbers are the means over every segment of every length, as KITTI's.

    Args:
        estimate: the estimate.
        reference: the ground truth (same frames; no alignment is needed).
        lengths_m: segment lengths, m.
        step: start a segment at every ``step``-th matched pose (KITTI: 10 at 10 Hz).
        max_gap_s: see :func:`associate`.
        association: reuse a precomputed association.

    Returns:
        the result; with a path shorter than the shortest length the means are NaN and
        there are no segments.

    Raises:
        GpsvwoError: ``step`` < 1 or a non-positive length.
    """
    if step < 1:
        raise GpsvwoError(f"step must be >= 1, got {step}")
    lengths = np.asarray(lengths_m, dtype=np.float64).reshape(-1)
    if lengths.size == 0 or np.any(~(lengths > 0)):
        raise GpsvwoError(f"lengths_m must be positive, got {list(lengths_m)}")
    a = _associated(estimate, reference, max_gap_s, association)
    m = a.matched
    q = a.reference.p_A_B
    dist = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(q, axis=0), axis=1))]) \
        if m > 0 else np.zeros(0)
    starts = np.arange(0, m, step, dtype=np.int64)
    I_list, J_list, L_list = [], [], []
    for L in lengths:
        j = np.searchsorted(dist, dist[starts] + L, side="right") if m > 0 else starts
        ok = j < m
        I_list.append(starts[ok])
        J_list.append(j[ok].astype(np.int64))
        L_list.append(np.full(int(np.count_nonzero(ok)), L))
    i_all = np.concatenate(I_list) if I_list else np.zeros(0, np.int64)
    j_all = np.concatenate(J_list) if J_list else np.zeros(0, np.int64)
    L_all = np.concatenate(L_list) if L_list else np.zeros(0)
    # order segments by start, then by length, as the devkit emits them
    order = np.lexsort((L_all, i_all))
    i_all, j_all, L_all = i_all[order], j_all[order], L_all[order]
    if i_all.size:
        t_err, r_err = _relative_errors(_poses(a.estimate), _poses(a.reference), i_all, j_all)
    else:
        t_err, r_err = np.zeros(0), np.zeros(0)
    t_pct = 100.0 * t_err / L_all
    r_dpm = np.degrees(r_err) / L_all
    per_t = np.array([float(np.mean(t_pct[L_all == L])) if np.any(L_all == L) else np.nan
                      for L in lengths])
    per_r = np.array([float(np.mean(r_dpm[L_all == L])) if np.any(L_all == L) else np.nan
                      for L in lengths])
    counts = np.array([int(np.count_nonzero(L_all == L)) for L in lengths], dtype=np.int64)
    nan = float("nan")
    return KittiRpeResult(
        float(np.mean(t_pct)) if t_pct.size else nan,
        float(np.mean(r_dpm)) if r_dpm.size else nan,
        lengths, per_t, per_r, counts, a.stamps_ns[i_all], a.stamps_ns[j_all], L_all, t_pct,
        r_dpm, m,
        float(dist[-1]) if m else 0.0)


DeltaUnit = Literal["frames", "seconds", "meters"]


@dataclass(frozen=True, eq=False)
class RpeResult:
    """Relative pose error over pose pairs a fixed delta apart.

    Attributes:
        delta: the spacing of the pairs, in ``unit``.
        unit: ``"frames"``, ``"seconds"`` or ``"meters"``.
        trans: statistics of the translational errors ``||t(E_ij)||``, m.
        rot_deg: statistics of the rotational errors ``angle(R(E_ij))``, deg.
        pairs_i: (K,) first index of each pair into the associated poses.
        pairs_j: (K,) second index.
        trans_errors: (K,) translational error per pair, m.
        rot_errors_deg: (K,) rotational error per pair, deg.
        stamps_ns: (K,) stamp of each pair's first pose, ns.
    """

    delta: float
    unit: str
    trans: ErrorStats
    rot_deg: ErrorStats
    pairs_i: IntArray
    pairs_j: IntArray
    trans_errors: FloatArray
    rot_errors_deg: FloatArray
    stamps_ns: IntArray

    def to_dict(self) -> dict[str, Any]:
        """Plain-data summary (NaN as None)."""
        return {"delta": self.delta, "unit": self.unit, "pairs": self.trans.n,
                "trans": self.trans.to_dict("_m"), "rot": self.rot_deg.to_dict("_deg")}


def rpe_delta(estimate: Trajectory, reference: Trajectory, delta: float,
              unit: DeltaUnit = "frames", *, step: int = 1,
              max_gap_s: float = DEFAULT_MAX_GAP_S,
              association: Association | None = None) -> RpeResult:
    """Relative pose error over pairs ``delta`` frames, seconds or metres apart.

    Pairs start at every ``step``-th associated pose ``i``; the partner ``j`` is ``i + delta``
    (frames), the first pose at least ``delta`` s later (seconds), or the first pose whose
    reference path distance exceeds ``d_i + delta`` (meters, KITTI's rule). The errors
    are those of ``E_ij = (Q_i^-1 Q_j)^-1 (P_i^-1 P_j)`` in m and deg, the definition of
    ``evo_rpe`` (``--delta D --delta_unit f --all_pairs`` equals ``step=1``; without
    ``--all_pairs`` evo uses ``step=delta``).

    Args:
        estimate: the estimate.
        reference: the ground truth.
        delta: the spacing (> 0; a whole number for frames).
        unit: ``"frames"``, ``"seconds"`` or ``"meters"``.
        step: start a pair at every ``step``-th pose.
        max_gap_s: see :func:`associate`.
        association: reuse a precomputed association.

    Returns:
        the statistics and per-pair errors (empty, NaN statistics, if no pair fits).

    Raises:
        GpsvwoError: bad ``delta``, ``unit`` or ``step``.
    """
    if unit not in ("frames", "seconds", "meters"):
        raise GpsvwoError(f"unit must be 'frames', 'seconds' or 'meters', got {unit!r}")
    if not (delta > 0) or (unit == "frames" and int(delta) != delta):
        raise GpsvwoError(f"delta must be > 0 (a whole number of frames), got {delta}")
    if step < 1:
        raise GpsvwoError(f"step must be >= 1, got {step}")
    a = _associated(estimate, reference, max_gap_s, association)
    m = a.matched
    i = np.arange(0, m, step, dtype=np.int64)
    if unit == "frames":
        j = i + int(delta)
    elif unit == "seconds":
        t = a.stamps_ns
        j = np.searchsorted(t, t[i] + int(round(delta * _NS)), side="left").astype(np.int64)
    else:
        q = a.reference.p_A_B
        dist = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(q, axis=0), axis=1))]) \
            if m else np.zeros(0)
        j = np.searchsorted(dist, dist[i] + delta, side="right").astype(np.int64)
    ok = j < m
    i, j = i[ok], j[ok]
    if i.size:
        te, re = _relative_errors(_poses(a.estimate), _poses(a.reference), i, j)
    else:
        te, re = np.zeros(0), np.zeros(0)
    re_deg = np.degrees(re)
    return RpeResult(float(delta), unit, ErrorStats.of(te), ErrorStats.of(re_deg), i, j, te,
                     re_deg, a.stamps_ns[i])


# --------------------------------------------------------------------------- series, outages
@dataclass(frozen=True, eq=False)
class ErrorSeries:
    """Position error over time (Fig. 6 of the paper).

    Attributes:
        stamps_ns: (M,) stamps, ns.
        time_s: (M,) seconds since ``t0_ns``.
        error_m: (M,) position error, m.
        t0_ns: the time origin, ns.
    """

    stamps_ns: IntArray
    time_s: FloatArray
    error_m: FloatArray
    t0_ns: int


def distance_error_series(estimate: Trajectory, reference: Trajectory,
                          align_mode: AlignMode | str = AlignMode.NONE, *,
                          horizontal: bool = False, t0_ns: int | None = None,
                          max_gap_s: float = DEFAULT_MAX_GAP_S) -> ErrorSeries:
    """Distance between estimate and reference over time, for error-vs-time plots.

    Args:
        estimate: the estimate.
        reference: the ground truth.
        align_mode: alignment before measuring (default ``NONE``: the error in E, which is
            what a GPS-fused estimate is judged by).
        horizontal: measure only the xy (east-north) distance.
        t0_ns: time origin (default: the reference's first stamp, so several estimates of
            one sequence share the axis).
        max_gap_s: see :func:`associate`.

    Returns:
        the series.

    Raises:
        AlignmentError: as :func:`ate`.
    """
    r = ate(estimate, reference, align_mode, max_gap_s=max_gap_s)
    if horizontal:
        err = np.linalg.norm(r.reference.p_A_B[:, :2] - r.aligned.p_A_B[:, :2], axis=1)
    else:
        err = r.errors
    t0 = int(reference.stamps_ns[0]) if t0_ns is None else int(t0_ns)
    return ErrorSeries(r.stamps_ns, (r.stamps_ns - t0) / _NS, np.asarray(err, dtype=np.float64),
                       t0)


def gps_outages(fix_stamps_ns: ArrayLike, min_duration_s: float = 20.0, *,
                start_ns: int | None = None, end_ns: int | None = None) -> list[tuple[int, int]]:
    """Intervals without a GPS fix lasting at least ``min_duration_s`` (Fig. 6 shading).

    Args:
        fix_stamps_ns: (K,) stamps of the GPS fixes used, ns (any order).
        min_duration_s: shortest gap counted as an outage, s (the paper shades >= 20 s).
        start_ns: start of the run; a gap before the first fix counts too.
        end_ns: end of the run; a gap after the last fix counts too.

    Returns:
        ``[(t_begin_ns, t_end_ns), ...]`` in time order: from the last fix before the gap
        to the first fix after it (or the run's start/end).
    """
    t = np.sort(np.asarray(fix_stamps_ns, dtype=np.int64).reshape(-1))
    min_ns = int(round(min_duration_s * _NS))
    edges: list[int] = []
    if start_ns is not None:
        edges.append(int(start_ns))
    edges.extend(int(x) for x in t)
    if end_ns is not None:
        edges.append(int(end_ns))
    out = []
    for a, b in zip(edges[:-1], edges[1:], strict=True):
        if b - a >= min_ns:
            out.append((a, b))
    return out
