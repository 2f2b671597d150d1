"""The smoother's visual factors: feature tracks turned into GTSAM smart projection factors."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import gtsam
import numpy as np
from numpy.typing import NDArray

from gpsvwo.backends.smoother.config import SMART_RANK_TOLERANCE, SMART_REFINE, SmootherConfig
from gpsvwo.backends.smoother.window import Health, Window
from gpsvwo.frontend.events import KeyframeEvent
from gpsvwo.types import Calibration

F64 = NDArray[np.float64]

__all__ = ["SmartTracks"]


@dataclass
class _Track:
    """Observations of one feature track: keyframe stamps and undistorted pixels."""

    stamps: list[int]
    uv: list[F64]


class SmartTracks:
    """Feature tracks waiting to become smart factors (docs/smoother.md, "Visual").

    Args:
        calibration: the camera's ``K`` and ``T_O_C`` (the caller checks they exist).
        cfg: ``smart_*``, ``pixel_sigma_px``, ``max_features_per_keyframe``, ``lag_s``.
        health: the back-end's counters.
    """

    def __init__(self, calibration: Calibration, cfg: SmootherConfig, health: Health) -> None:
        cam = calibration.camera
        assert cam is not None and calibration.R_O_C is not None
        assert calibration.p_O_C is not None
        self.cfg = cfg
        self.health = health
        K = np.asarray(cam.K, dtype=np.float64)
        self._K_np = K
        # undistorted pixels u = K (x/z, y/z, 1): the pinhole Cal3_S2 of the camera's K
        self._K = gtsam.Cal3_S2(
            float(K[0, 0]), float(K[1, 1]), float(K[0, 1]), float(K[0, 2]), float(K[1, 2])
        )
        self._T_O_C = gtsam.Pose3(
            gtsam.Rot3(np.asarray(calibration.R_O_C)),
            np.asarray(calibration.p_O_C, dtype=np.float64),
        )
        sp = gtsam.SmartProjectionParams(
            gtsam.LinearizationMode.JACOBIAN_SVD, gtsam.DegeneracyMode.ZERO_ON_DEGENERACY
        )
        sp.setRankTolerance(SMART_RANK_TOLERANCE)
        sp.setLandmarkDistanceThreshold(cfg.visual.max_depth_m)
        sp.setDynamicOutlierRejectionThreshold(cfg.smart_outlier_px)
        sp.setEnableEPI(SMART_REFINE)
        self._smart_params = sp
        self._pixel_noise = gtsam.noiseModel.Isotropic.Sigma(2, cfg.visual.pixel_sigma_px)
        self._tracks: dict[int, _Track] = {}

    def clear(self) -> None:
        """Forget every track (a reset: their keyframes are gone)."""
        self._tracks.clear()

    def add(self, ev: KeyframeEvent, key: int, stamp: int, graph: Any, window: Window) -> None:
        """Store the observations; turn finished or window-spanning tracks into smart factors.

        A track becomes a factor when it is lost, or when its oldest observation would leave
        the window at the next keyframe; it is then removed (a continuing track starts
        afresh, as the MSCKF does).
        """
        cfg = self.cfg
        c = self.health.c
        feats = ev.features
        if len(feats):
            ones = np.ones((len(feats), 1))
            uv = (np.hstack([feats.xn, ones]) @ self._K_np.T)[:, :2]
            for tid, u in zip(feats.track_ids.tolist(), uv, strict=True):
                tr = self._tracks.get(int(tid))
                if tr is None:
                    self._tracks[int(tid)] = _Track([stamp], [u])
                else:
                    tr.stamps.append(stamp)
                    tr.uv.append(u)
        alive = dict(window.alive)
        alive[stamp] = key
        t = window.t
        horizon_now = t(stamp) - cfg.lag_s
        horizon_next = t(stamp) + window.last_dt_ns * 1e-9 - cfg.lag_s
        seen = set(feats.track_ids.tolist()) if len(feats) else set()
        ready: list[tuple[int, list[int], list[F64]]] = []
        done: list[int] = []
        for tid, tr in self._tracks.items():
            lost = tid not in seen
            spans = t(tr.stamps[0]) < horizon_next
            if not (lost or spans):
                continue
            done.append(tid)
            obs = [
                (s, u)
                for s, u in zip(tr.stamps, tr.uv, strict=True)
                if s in alive and t(s) >= horizon_now
            ]
            if len(obs) < cfg.visual.min_observations:
                c["tracks_too_short"] += 1
                continue
            ready.append((tid, [alive[s] for s, _ in obs], [u for _, u in obs]))
        for tid in done:
            del self._tracks[tid]
        ready.sort(key=lambda r: -len(r[1]))
        if len(ready) > cfg.visual.max_features:
            c["tracks_dropped_cap"] += len(ready) - cfg.visual.max_features
            ready = ready[: cfg.visual.max_features]
        for _, keys, uvs in ready:
            f = gtsam.SmartProjectionPoseFactorCal3_S2(
                self._pixel_noise, self._K, self._T_O_C, self._smart_params
            )
            for k, u in zip(keys, uvs, strict=True):
                f.add(u, k)
            graph.add(f)
            c["smart_factors"] += 1
            c["smart_observations"] += len(keys)
