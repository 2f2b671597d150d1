"""The smoother's V→E extrinsic: the yaw variable ``e0`` (with the ``p_E_V`` offset), its prior,
its start (truth or GPS alignment) and the test of its convergence."""

from __future__ import annotations

import math
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import gtsam
import numpy as np
from numpy.typing import NDArray

from gpsvwo.backends.common.gps_init import GpsAlignment
from gpsvwo.backends.common.outputs import ExtrinsicSample
from gpsvwo.backends.common.truth import perturbed_truth
from gpsvwo.backends.smoother.config import SmootherConfig
from gpsvwo.backends.smoother.factors import (
    floor_covariance,
    rot_pr,
    yaw_sigma_of_rotation_cov,
    yaw_translation_cov,
)
from gpsvwo.backends.smoother.keys import YAW_KEY
from gpsvwo.backends.smoother.marginal import EXTRINSIC, Marginal
from gpsvwo.geometry import rot_from_ypr, ypr_from_rot

F64 = NDArray[np.float64]

__all__ = [
    "Extrinsic",
    "ExtrinsicSample",
    "ExtrinsicStart",
    "YawConvergence",
    "extrinsic_prior",
    "start_from_alignment",
    "start_from_truth",
    "start_extrinsic",
]


class Extrinsic:
    """The V→E extrinsic after the initialization: yaw (variable or constant), the rest fixed."""

    def __init__(
        self,
        yaw: float,
        pitch: float,
        roll: float,
        p_E_V: F64,
        estimated: bool,
        yaw_sigma: float,
        offset: bool = False,
    ) -> None:
        self.pitch = pitch
        self.roll = roll
        self.p_E_V = p_E_V  # the current estimate: base + δt
        self.p_E_V_base = p_E_V.copy()  # the factors' constant (carry_p_E_V)
        self.offset = offset  # δt is part of the variable e0
        self.estimated = estimated
        self.yaw_sigma = yaw_sigma
        self.R_pr = rot_pr(pitch, roll)  # constant: Ry(pitch) Rx(roll)
        self.yaw = yaw

    @property
    def dim(self) -> int:
        """Dimension of the variable ``e0``: 1 (yaw) or 4 (yaw, δt)."""
        return 4 if self.offset else 1

    def value(self) -> F64:
        """The value of ``e0``: ``(yaw)`` or ``(yaw, δt)``."""
        if self.offset:
            return np.concatenate([[self.yaw], self.p_E_V - self.p_E_V_base])
        return np.array([self.yaw])

    def set_value(self, x: F64) -> None:
        """Read ``e0`` back: the yaw, and ``p_E_V = base + δt``."""
        self.yaw = float(x[0])
        if self.offset:
            self.p_E_V = self.p_E_V_base + np.asarray(x[1:4], dtype=np.float64)

    def nominal_cov(self) -> F64:
        """A stand-in covariance of ``e0`` when no marginal is at hand: the yaw's sigma, and
        1 m for each offset axis."""
        return np.diag([self.yaw_sigma**2] + [1.0] * (self.dim - 1))

    def rebase(self, p_E_V: F64) -> None:
        """A new constant ``p_E_V`` (a re-alignment): ``δt`` restarts at 0."""
        self.p_E_V = np.asarray(p_E_V, dtype=np.float64).copy()
        self.p_E_V_base = self.p_E_V.copy()

    @property
    def yaw(self) -> float:
        """The yaw, rad (not wrapped)."""
        return self._yaw

    @yaw.setter
    def yaw(self, value: float) -> None:
        self._yaw = float(value)
        c, s = math.cos(value), math.sin(value)
        self.R_E_V: F64 = np.array(((c, -s, 0.0), (s, c, 0.0), (0.0, 0.0, 1.0))) @ self.R_pr


def extrinsic_prior(
    ext: Extrinsic, cov: Marginal, yaw_sigma: float | None = None, offset_sigma: float | None = None
) -> Any:
    """A prior on ``e0`` at its estimate for a fresh graph: 4× its last marginal (from
    ``cov``, the newest keyframe's), the yaw's sigma then set to ``yaw_sigma`` and the
    offset's to ``offset_sigma`` (when given: a divergence re-anchor)."""
    n = ext.dim
    Ce = 4.0 * cov.cov(EXTRINSIC) if cov.ext_dim == n else ext.nominal_cov()
    if not np.all(np.isfinite(Ce)):
        Ce = ext.nominal_cov()
    if yaw_sigma is not None:
        Ce[0, :] = Ce[:, 0] = 0.0
        Ce[0, 0] = yaw_sigma**2
    if offset_sigma is not None and n > 1:
        Ce[1:, :] = Ce[:, 1:] = 0.0
        Ce[1:, 1:] = np.eye(n - 1) * offset_sigma**2
    Ce[0, 0] = max(Ce[0, 0], 1e-8)
    return gtsam.PriorFactorVector(
        YAW_KEY, ext.value(), gtsam.noiseModel.Gaussian.Covariance(floor_covariance(Ce, 1e-10))
    )


@dataclass(frozen=True, eq=False)
class ExtrinsicStart:
    """The extrinsic at the initialization, what it adds to the graph, and its record.

    Attributes:
        ext: the extrinsic.
        prior_cov: (d, d) prior covariance of ``e0`` (None: the yaw is a constant).
        info: the ``init`` entry of the diagnostics.
    """

    ext: Extrinsic
    prior_cov: F64 | None
    info: dict[str, Any]


def start_extrinsic(
    cfg: SmootherConfig, R_E_V: F64, p_E_V: F64, yaw_sigma: float, cov_yaw_t: F64 | None = None
) -> tuple[Extrinsic, F64 | None]:
    """The extrinsic after the initialization and the prior covariance of ``e0`` (None when
    the yaw is not estimated); ``cov_yaw_t`` (4, 4), the alignment's ``(δyaw, δt)``
    covariance, makes ``δt`` part of ``e0`` (the ``p_E_V`` offset, docs/smoother.md)."""
    y, p, r = ypr_from_rot(R_E_V)
    est = cfg.estimates_yaw
    offset = bool(est and cov_yaw_t is not None)
    ext = Extrinsic(
        float(y),
        float(p),
        float(r),
        np.asarray(p_E_V, dtype=np.float64),
        est,
        float(yaw_sigma) if est else float("nan"),
        offset,
    )
    if not est:
        return ext, None
    s = max(float(yaw_sigma), 1e-4)
    ext.yaw_sigma = s
    Ce = np.array([[s**2]])
    if offset:
        assert cov_yaw_t is not None
        Ce = floor_covariance(np.asarray(cov_yaw_t, dtype=np.float64), 1e-8)
        Ce[0, 0] = max(Ce[0, 0], s**2)
    return ext, Ce


def start_from_truth(cfg: SmootherConfig, truth: tuple[F64, F64], stamp_ns: int) -> ExtrinsicStart:
    """Start from the true extrinsic perturbed by ``init_*_error_deg`` (Sec. V-A)."""
    R_true, p_true = truth
    ypr, info = perturbed_truth(R_true, cfg, stamp_ns)
    ext, Ce = start_extrinsic(
        cfg, rot_from_ypr(*ypr), p_true, math.radians(cfg.init.perturbed_sigma_deg)
    )
    return ExtrinsicStart(ext, Ce, info)


def start_from_alignment(cfg: SmootherConfig, sol: GpsAlignment) -> ExtrinsicStart:
    """Initialize from the shared SE(3)/4-DoF alignment (pitch, roll, p_E_V then fixed)."""
    C = sol.covariance
    ext, Ce = start_extrinsic(
        cfg,
        sol.R_E_V,
        sol.p_E_V,
        yaw_sigma_of_rotation_cov(sol.R_E_V, C[:3, :3]),
        yaw_translation_cov(sol.R_E_V, C),
    )
    info = {
        "method": f"alignment-{sol.mode.value}",
        "stamp_ns": sol.stamp_ns,
        "fixes": sol.n,
        "distance_m": sol.distance_m,
        "rmse_m": sol.rmse_m,
        "yaw_deg": math.degrees(ext.yaw),
        "pitch_deg": math.degrees(ext.pitch),
        "roll_deg": math.degrees(ext.roll),
        "sigma_deg": np.degrees(np.sqrt(np.diag(C[:3, :3]))).tolist(),
        "sigma_p_E_V_m": np.sqrt(np.diag(C[3:, 3:])).tolist(),
    }
    return ExtrinsicStart(ext, Ce, info)


class YawConvergence:
    """Whether the yaw has converged: its sigma, its last step and a levelled-off sigma.

    Args:
        cfg: ``converged_yaw_*``.
        count: called with a counter's name when a stall is first seen.
    """

    def __init__(self, cfg: SmootherConfig, count: Callable[[str], None]) -> None:
        self.cfg = cfg
        self._count = count
        self.step = 0.0  # the yaw's move at the last keyframe, rad
        self._sigmas: deque[tuple[float, float]] = deque()  # (t_s, sigma) at keyframes
        self.stalled = False

    def converging(self, ext: Extrinsic | None) -> bool:
        """Whether the yaw is estimated and not converged: a large sigma, or still moving."""
        cfg = self.cfg
        return (
            ext is not None
            and ext.estimated
            and (
                (ext.yaw_sigma > math.radians(cfg.converged_yaw_sigma_deg) and not self.stalled)
                or self.step > math.radians(cfg.converged_yaw_step_deg)
            )
        )

    def track(self, ext: Extrinsic | None, t_s: float) -> None:
        """Whether the yaw sigma has levelled off (``converged_yaw_stall_s``); at a keyframe."""
        cfg = self.cfg
        if ext is None or not ext.estimated or cfg.converged_yaw_stall_s <= 0:
            return
        h = self._sigmas
        s = float(ext.yaw_sigma)
        if h and s > 1.01 * h[-1][1]:
            h.clear()  # a re-anchor or recovery: start again
        h.append((t_s, s))
        while len(h) > 1 and h[1][0] <= t_s - cfg.converged_yaw_stall_s:
            h.popleft()
        t_old, s_old = h[0]
        stalled = (
            t_old <= t_s - cfg.converged_yaw_stall_s
            and s >= (1.0 - cfg.converged_yaw_stall_ratio) * s_old
        )
        if stalled and not self.stalled and s > math.radians(cfg.converged_yaw_sigma_deg):
            self._count("yaw_sigma_stalls")
        self.stalled = stalled
