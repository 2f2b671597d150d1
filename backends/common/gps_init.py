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
"""

from __future__ import annotations

import math
from collections import deque
from collections.abc import Iterator
from dataclasses import dataclass
from typing import Literal

import numpy as np
from numpy.typing import ArrayLike, NDArray

from gpsvwo.alignment import AlignMode, align_4dof, align_se3, alignment_covariance
from gpsvwo.errors import AlignmentError, ConfigError
from gpsvwo.geometry import rot_x, rot_y, ypr_from_rot

F64 = NDArray[np.float64]

__all__ = ["GpsAligner", "GpsAlignment"]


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
    """

    R_E_V: F64
    p_E_V: F64
    covariance: F64
    mode: AlignMode
    rmse_m: float
    n: int
    stamp_ns: int
    distance_m: float

    def __iter__(self) -> Iterator[F64]:
        """Unpack as ``R_E_V, p_E_V, covariance``."""
        return iter((self.R_E_V, self.p_E_V, self.covariance))


def _tilt_sigma_deg(R: F64, cov_theta: F64) -> tuple[float, float]:
    """1-sigma of pitch and roll of ``R = Rz Ry Rx`` from the right-perturbation covariance."""
    _, pitch, roll = ypr_from_rot(R)
    Rx = rot_x(roll)
    A = np.column_stack(((rot_y(pitch) @ Rx).T[:, 2], Rx.T[:, 1], [1.0, 0.0, 0.0]))
    J = np.linalg.solve(A, np.eye(3))
    C = J @ cov_theta @ J.T
    return math.degrees(math.sqrt(max(C[1, 1], 0.0))), math.degrees(math.sqrt(max(C[2, 2], 0.0)))


class GpsAligner:
    """Collects (VWO antenna, GPS fix) pairs and solves the V→E alignment when ready.

    Args:
        min_fixes: K, fixes needed (>= 3).
        min_distance_m: D, antenna path length in V needed, m.
        mode: ``se3`` (the paper), ``4dof`` or ``auto`` (see the module docstring).
        max_tilt_sigma_deg: ``auto`` keeps the SE(3) tilt only below this sigma, deg.
        tilt_sigma_deg: pitch/roll sigma after a 4-DoF alignment, deg.
        max_pairs: the oldest pairs are dropped beyond this many.
    """

    def __init__(self, min_fixes: int = 10, min_distance_m: float = 20.0,
                 mode: Literal["se3", "4dof", "auto"] = "auto",
                 max_tilt_sigma_deg: float = 3.0, tilt_sigma_deg: float = 2.0,
                 max_pairs: int = 2000) -> None:
        if min_fixes < 3:
            raise ConfigError(f"GpsAligner: min_fixes must be >= 3, got {min_fixes}")
        if mode not in ("se3", "4dof", "auto"):
            raise ConfigError(f"GpsAligner: mode must be se3, 4dof or auto, got {mode!r}")
        self.min_fixes = int(min_fixes)
        self.min_distance_m = float(min_distance_m)
        self.mode = mode
        self.max_tilt_sigma_deg = float(max_tilt_sigma_deg)
        self.tilt_sigma_deg = float(tilt_sigma_deg)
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

    def solve(self) -> GpsAlignment:
        """Solve the alignment ``p_E_G ≈ R_E_V p_V_G + p_E_V`` over the collected pairs.

        Returns:
            the :class:`GpsAlignment` (unpacks as ``R_E_V, p_E_V, covariance``).

        Raises:
            AlignmentError: too few pairs or degenerate geometry (``se3``: collinear track).
        """
        if len(self) < 3:
            raise AlignmentError(f"GPS alignment needs >= 3 fixes, got {len(self)}")
        src = np.asarray(self._p_V)
        dst = np.asarray(self._p_E)
        sig = np.asarray(self._sigma)
        w = 1.0 / np.mean(sig**2, axis=1)
        sigma = np.sqrt(np.mean(sig**2, axis=0))      # RMS per-axis sigma for the covariance
        n, stamp, dist = len(self), self._stamps[-1], self.distance_m
        if self.mode in ("se3", "auto"):
            try:
                al = align_se3(src, dst, w)
                cov = alignment_covariance(src, dst, al, sigma)
                if self.mode == "se3":
                    return GpsAlignment(al.R, al.t, cov, AlignMode.SE3, al.rmse_m, n, stamp, dist)
                sp, sr = _tilt_sigma_deg(al.R, cov[:3, :3])
                if max(sp, sr) <= self.max_tilt_sigma_deg:
                    return GpsAlignment(al.R, al.t, cov, AlignMode.SE3, al.rmse_m, n, stamp, dist)
            except AlignmentError:
                if self.mode == "se3":
                    raise
        al4 = align_4dof(src, dst, w)
        c4 = alignment_covariance(src, dst, al4, sigma)        # over (dyaw, dt)
        cov = np.zeros((6, 6))
        st = math.radians(self.tilt_sigma_deg)
        cov[0, 0] = cov[1, 1] = st**2
        idx = np.array([2, 3, 4, 5])                           # R Rz(dyaw) = R Exp(e_z dyaw)
        cov[np.ix_(idx, idx)] = c4
        return GpsAlignment(al4.R, al4.t, cov, AlignMode.FOUR_DOF, al4.rmse_m, n, stamp, dist)
