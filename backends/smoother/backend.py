"""The GTSAM fixed-lag smoother back-end: keyframe poses, wheel/visual/GPS factors, online yaw.

:class:`SmootherBackend` is the orchestrator; its parts live next to it:
:mod:`~gpsvwo.backends.smoother.window` (the GTSAM smoother and its keys),
:mod:`~gpsvwo.backends.smoother.marginal` (the named blocks of the marginals),
:mod:`~gpsvwo.backends.smoother.bias` (the GPS bias chain),
:mod:`~gpsvwo.backends.smoother.extrinsic` (the yaw variable),
:mod:`~gpsvwo.backends.smoother.tracks` (the smart factors),
:mod:`~gpsvwo.backends.smoother.gps` (the GPS factors) and
:mod:`~gpsvwo.backends.smoother.recovery` (resets and re-anchors).
"""

from __future__ import annotations

import math
import time
from typing import Any

import gtsam
import numpy as np
from numpy.typing import NDArray

from gpsvwo.backends.common.frames import pose_in_E
from gpsvwo.backends.common.gps_policy import GpsPolicy, aligner_from_config
from gpsvwo.backends.common.loop import EventBackend
from gpsvwo.backends.common.outputs import (
    ExtrinsicSample,
    gps_counters,
    ms_stats,
    warning_counters,
)
from gpsvwo.backends.smoother import gps, recovery
from gpsvwo.backends.smoother.bias import BiasChain
from gpsvwo.backends.smoother.config import EXTRA_ITERATIONS, WHEEL_COV_FLOOR, SmootherConfig
from gpsvwo.backends.smoother.extrinsic import (
    Extrinsic,
    ExtrinsicStart,
    YawConvergence,
    extrinsic_prior,
)
from gpsvwo.backends.smoother.factors import floor_covariance, wrap_angle
from gpsvwo.backends.smoother.keys import YAW_KEY, bias_key, delta_pose, is_bias_key, pose_key
from gpsvwo.backends.smoother.marginal import EXTRINSIC, POSE, Marginal, dense_marginal
from gpsvwo.backends.smoother.recovery import Divergence
from gpsvwo.backends.smoother.tracks import SmartTracks
from gpsvwo.backends.smoother.window import Health, WheelAdded, Window
from gpsvwo.frontend.events import GpsEvent, KeyframeEvent
from gpsvwo.geodesy import GeodeticPoint, LocalFrame
from gpsvwo.types import Calibration, Estimate, EstimateStatus

F64 = NDArray[np.float64]

__all__ = ["YAW_KEY", "ExtrinsicSample", "SmootherBackend", "bias_key", "is_bias_key", "pose_key"]


class SmootherBackend(EventBackend[SmootherConfig]):
    """GTSAM fixed-lag smoother GPS-VWO: implements :class:`gpsvwo.backends.base.Backend`.

    Variables: a ``Pose3`` of O in V per keyframe and, for ``gps-vwo``, the extrinsic yaw.
    Factors: the wheel deltas (``BetweenFactorPose3``), smart projection factors per feature
    track, GPS fixes (a ``CustomFactor`` on pose and yaw, or the built-in ``GPSFactorArm``
    with a constant yaw) and a prior on the first pose (V's anchor). See docs/smoother.md.

    Args:
        calibration: sensors (camera intrinsics and ``R_O_C``/``p_O_C`` enable the visual
            factors; ``p_O_G`` is the GPS lever arm).
        config: tuning (defaults: ``gps-vwo``, iSAM2 with QR, a 1.1 s lag).
        origin: origin of E; None = the first GPS fix.
        initial_extrinsic: the TRUE ``(R_E_V (3, 3), p_E_V (3,))`` in that E, needed by the
            ``init_*_error_deg`` experiments (paper Sec. V-A); ignored otherwise.

    Raises:
        ConfigError: a perturbed start without ``initial_extrinsic``, or a bad one.
    """

    NAME = "smoother"
    CONFIG = SmootherConfig

    def __init__(
        self,
        calibration: Calibration,
        config: SmootherConfig | None = None,
        *,
        origin: GeodeticPoint | None = None,
        initial_extrinsic: tuple[F64, F64] | None = None,
    ) -> None:
        cfg = self._configure(calibration, config, initial_extrinsic)
        self._health = health = Health()
        self._c = health.c
        camera_on = (
            calibration.camera is not None
            and calibration.R_O_C is not None
            and calibration.p_O_C is not None
        )
        self._tracks = SmartTracks(calibration, cfg, health) if camera_on else None
        self._p_O_G = np.asarray(calibration.p_O_G, dtype=np.float64)
        self._frame = LocalFrame(origin) if origin is not None else None
        self._aligner = aligner_from_config(cfg)
        self._policy = GpsPolicy(gps.policy_params(cfg))
        self._window = Window(cfg, health)
        self._bias = BiasChain(cfg)
        self._div = Divergence()
        self._ext: Extrinsic | None = None
        self._yaw = YawConvergence(cfg, self._count)
        self._yaw_in_graph = False
        self._pose: Any = None  # gtsam.Pose3 of the newest keyframe
        # joint marginals of the newest keyframe: (pose, e0) and (pose, e0, smoother's bias)
        self._cov = Marginal(np.eye(6) * 1e-12)
        self._cov_full = self._cov
        self._estimate: Estimate | None = None
        self._history: list[ExtrinsicSample] = []
        self._init_info: dict[str, Any] | None = None
        self._init_stamp: int | None = None
        self._last_gps_ok: int | None = None
        self._degraded_now = False
        self._dead_reckoning = False
        self._wheel_degraded = False
        self._gps_nis: list[float] = []
        self._t_kf: list[float] = []
        self._t_update: list[float] = []
        self._t_marg: list[float] = []
        self._t_gps: list[float] = []

    # ------------------------------------------------------------------ protocol
    def diagnostics(self) -> dict[str, Any]:
        """Counters, failures, recoveries and timings (JSON-serializable)."""
        c = self._c
        return {
            "keyframes": c["keyframes"],
            "smoother": self.config.smoother,
            "lag_s": self.config.lag_s,
            "poses_held_max": c["held_max"],
            "poses_in_window": len(self._window.alive),
            "smart_factors": c["smart_factors"],
            "smart_observations": c["smart_observations"],
            "tracks_too_short": c["tracks_too_short"],
            "tracks_dropped_cap": c["tracks_dropped_cap"],
            **gps_counters(c),
            "gps_nis_mean": float(np.mean(self._gps_nis)) if self._gps_nis else float("nan"),
            "extra_iterations": c["extra_iterations"],
            "yaw_sigma_stalls": c["yaw_sigma_stalls"],
            "orphan_keys_guarded": c["orphan_keys_guarded"],
            "failures": dict(self._health.failures),
            "recoveries": c["recoveries"],
            "divergence_recoveries": dict(self._div.counts),
            "divergence_realignments": list(self._div.realigns),
            "wheel_slip_keyframes": c["wheel_slip_keyframes"],
            "wheel_factors_revised": c["wheel_factors_revised"],
            "wheel_revisions_missed": c["wheel_revisions_missed"],
            "wheel_degraded_keyframes": c["wheel_degraded_keyframes"],
            "gps_bias": self._bias.diagnostics(),
            "dead_reckoning_keyframes": c["dead_reckoning"],
            "marginal_failures": c["marginal_failures"],
            "init": self._init_info,
            "p_E_V_offset": self._offset_diagnostics(),
            "warnings": warning_counters(c),
            "timing_ms": {
                "keyframe": ms_stats(self._t_kf),
                "smoother_update": ms_stats(self._t_update),
                "marginal_covariance": ms_stats(self._t_marg),
                "gps_event": ms_stats(self._t_gps),
            },
        }

    def _offset_diagnostics(self) -> dict[str, Any] | None:
        """The carried ``p_E_V`` offset ``δt`` (``carry_p_E_V``), or None when not carried."""
        ext = self._ext
        if ext is None or not ext.offset:
            return None
        sig = (
            np.sqrt(np.clip(np.diag(self._cov.cov(EXTRINSIC)[1:, 1:]), 0.0, None)).tolist()
            if self._cov.ext_dim == 4
            else None
        )
        return {"final_m": (ext.p_E_V - ext.p_E_V_base).tolist(), "final_sigma_m": sig}

    def gps_bias(self) -> tuple[F64, F64] | None:
        """The newest GPS bias ``b_E_G`` (3,) m and its (3, 3) covariance, or None."""
        return self._bias.estimate()

    # ------------------------------------------------------------------ accessors
    @property
    def initialized(self) -> bool:
        """Whether the V→E extrinsic has been initialized."""
        return self._ext is not None

    @property
    def smoother(self) -> Any:
        """The GTSAM smoother (read it; never update it from outside).

        Fault-injection tests may replace it with a wrapper that fails on purpose; the
        back-end builds a new one at every reset.
        """
        return self._window.smoother

    @smoother.setter
    def smoother(self, value: Any) -> None:
        self._window.smoother = value

    def current_extrinsic(self) -> tuple[F64, F64] | None:
        """The current ``(R_E_V (3, 3), p_E_V (3,))``, or None before the initialization."""
        if self._ext is None:
            return None
        return self._ext.R_E_V.copy(), self._ext.p_E_V.copy()

    def extrinsic_history(self) -> list[ExtrinsicSample]:
        """The extrinsic at every keyframe since the initialization."""
        return list(self._history)

    def pose_covariance(self) -> F64:
        """(6, 6), (7, 7) or (10, 10) joint marginal covariance of the newest pose ``ξ`` (and
        ``e0``: the yaw, and with ``carry_p_E_V`` the ``p_E_V`` offset)."""
        return self._cov.matrix.copy()

    def window_poses(self) -> dict[int, int]:
        """``stamp_ns → pose key`` of the keyframes in the smoother's window (a copy)."""
        return dict(self._window.alive)

    @property
    def latest_key(self) -> int | None:
        """The pose key of the newest keyframe (None before the first)."""
        latest = self._window.latest
        return latest[1] if latest is not None else None

    def add_to_next_update(self, graph: Any = None, values: Any = None) -> None:
        """Add factors (a ``gtsam.NonlinearFactorGraph``) and values (``gtsam.Values``) to
        the next keyframe's update as they are: for fault-injection tests (a key without
        a factor, a rank-deficient key)."""
        if graph is not None:
            self._window.pending_graph.push_back(graph)
        if values is not None:
            self._window.pending_values.insert(values)

    # ------------------------------------------------------------------ parts
    def _count(self, name: str) -> None:
        self._c[name] += 1

    def _converging(self) -> bool:
        """Whether the yaw is estimated and not converged: a large sigma, or still moving."""
        return self._yaw.converging(self._ext)

    def _start_extrinsic(self, start: ExtrinsicStart, stamp_ns: int) -> None:
        """Take the initialized extrinsic; an estimated yaw enters the next update with its
        prior, and the marginals gain its block."""
        self._ext = ext = start.ext
        if start.prior_cov is not None:
            Ce = start.prior_cov
            w = self._window
            w.pending_values.insert(YAW_KEY, ext.value())
            w.pending_graph.add(
                gtsam.PriorFactorVector(
                    YAW_KEY, ext.value(), gtsam.noiseModel.Gaussian.Covariance(Ce)
                )
            )
            n = 6 + ext.dim
            C = np.zeros((n, n))
            C[:6, :6] = self._cov.cov(POSE)
            C[6:, 6:] = Ce
            self._cov = Marginal(C, ext.dim)
            self._cov_full = self._cov
        self._init_stamp = stamp_ns
        self._init_info = start.info

    def _iterate(self, yaw0: float) -> None:
        """Extra iSAM2 iterations (relinearize, one Gauss-Newton step) while the yaw moves."""
        prev = yaw0
        sm = self._window.smoother
        for _ in range(EXTRA_ITERATIONS):
            try:
                sm.update()
                self._c["extra_iterations"] += 1
                y = float(sm.calculateEstimateVector(YAW_KEY)[0])
            except Exception as exc:  # noqa: BLE001
                self._health.failure("iteration", exc)
                return
            if abs(y - prev) < math.radians(0.01):
                return
            prev = y

    def marginal(self, key: int) -> Marginal:
        """Joint marginal of ``key``'s pose, the yaw (when estimated) and the smoother's
        newest GPS bias (when modelled), in that order; the last one when GTSAM fails."""
        t0 = time.perf_counter()
        ext = self._ext
        with_yaw = ext is not None and ext.estimated
        ext_dim = ext.dim if with_yaw and ext is not None else 0
        keys = [key] + ([YAW_KEY] if with_yaw else [])
        with_bias = self._bias.in_marginal
        if with_bias:
            assert self._bias.sm_key is not None
            keys.append(self._bias.sm_key)
        sm = self._window.smoother
        try:
            if self.config.smoother == "batch":
                C = dense_marginal(sm, keys, ext.dim if ext is not None else 1)
            elif len(keys) > 1:
                C = sm.getISAM2().jointMarginalCovariance(keys).fullMatrix()
            else:
                C = sm.marginalCovariance(key)
            C = np.asarray(C, dtype=np.float64)
            if not np.all(np.isfinite(C)):
                raise FloatingPointError("non-finite marginal covariance")
        except Exception as exc:  # noqa: BLE001
            self._health.failure("marginal", exc)
            self._c["marginal_failures"] += 1
            C = self._marginal_fallback(ext_dim, with_bias)
        self._t_marg.append(1e3 * (time.perf_counter() - t0))
        return Marginal(np.asarray(0.5 * (C + C.T), dtype=np.float64), ext_dim, with_bias)

    def _marginal_fallback(self, ext_dim: int, with_bias: bool) -> F64:
        """The last marginal in the layout asked for: the newest pose's (and yaw's), the
        nominal covariance of a missing ``e0``, the bias chain's prediction."""
        n = 6 + ext_dim
        C = np.zeros((n + 3 if with_bias else n,) * 2)
        if ext_dim and self._cov.ext_dim == ext_dim:
            C[:n, :n] = self._cov.cov(POSE, EXTRINSIC)  # pose and e0, correlated
        else:
            C[:6, :6] = self._cov.cov(POSE)
            if ext_dim:
                assert self._ext is not None
                C[6:n, 6:n] = self._ext.nominal_cov()
        if with_bias:
            C[n:, n:] = self._bias.cov_pred
        return C

    # ------------------------------------------------------------------ keyframes
    def _on_gps(self, ev: GpsEvent) -> None:
        """A GPS fix: placed, and the extrinsic initialized from it or the fix fused
        (:func:`gpsvwo.backends.smoother.gps.on_gps`)."""
        gps.on_gps(self, ev)

    def _on_keyframe(self, ev: KeyframeEvent) -> Estimate | None:
        t0 = time.perf_counter()
        cfg = self.config
        win = self._window
        stamp = int(ev.stamp_ns)
        if win.latest is not None and stamp <= win.latest[0]:
            self._c["keyframe_out_of_order"] += 1
            return None
        graph = gtsam.NonlinearFactorGraph()
        values = gtsam.Values()
        stamps: dict[int, float] = {}
        key = pose_key(win.next_index)
        win.next_index += 1
        remove: list[int] = []  # slots of revised wheel factors
        added: list[WheelAdded] = []  # wheel factors of this update
        pose = self._add_pose(ev, key, graph, remove, added)
        values.insert(key, pose)
        t_s = win.t(stamp)
        stamps[key] = t_s
        if cfg.planar_sigma_rad is not None:
            self._add_planar_prior(graph, key, pose)
        self._c["keyframes"] += 1
        self._wheel_degraded = bool(ev.wheel_degraded)
        self._c["wheel_slip_keyframes"] += int(ev.wheel_slip)
        self._c["wheel_degraded_keyframes"] += int(ev.wheel_degraded)
        if self._tracks is not None:
            self._tracks.add(ev, key, stamp, graph, win)
        ext = self._ext
        if (
            ext is not None
            and ext.estimated
            and not self._yaw_in_graph
            and not win.pending_values.exists(YAW_KEY)
        ):
            # a fresh graph after a failure: the yaw comes back with its last sigma (×2)
            values.insert(YAW_KEY, ext.value())
            graph.add(extrinsic_prior(ext, self._cov))
        win.take_pending(graph, values)
        if ext is not None and ext.estimated:
            stamps[YAW_KEY] = t_s  # refreshed: never marginalized
        self._bias.refresh(stamps, t_s)
        win.refresh_held(t_s, stamps, self._converging(), self._bias.held)
        self._degraded_now = False
        tu = time.perf_counter()
        yaw0 = ext.yaw if ext is not None else 0.0
        ok = self._update(graph, values, stamps, remove, added, key, pose, yaw0)
        self._t_update.append(1e3 * (time.perf_counter() - tu))
        self._dead_reckoning = not ok
        if ok and self._ext is not None and self._ext.estimated:
            self._yaw_in_graph = True
        win.latest = (stamp, key)
        if ok:
            win.advance(stamp, key, t_s, stamps)
            self._read_estimate(key, pose)
            if self._ext is not None and self._ext.estimated:
                self._yaw.step = abs(self._ext.yaw - yaw0)
            self._yaw.track(self._ext, t_s)
            if self._ext is not None and recovery.cov_blown_up(cfg, self._cov):
                self._div.reanchor = "covariance_blow_up"  # at the next keyframe
        else:
            self._degraded_now = True
            win.alive.clear()
            win.key_t.clear()
            self._pose = pose
            self._cov = self._cov.with_pose_noise(
                floor_covariance(np.asarray(ev.wheel.covariance), WHEEL_COV_FLOOR)
            )
            self._cov_full = self._cov
        self._record_extrinsic(stamp)
        self._estimate = self._make_estimate(stamp)
        self._t_kf.append(1e3 * (time.perf_counter() - t0))
        return self._estimate

    def _add_pose(
        self, ev: KeyframeEvent, key: int, graph: Any, remove: list[int], added: list[WheelAdded]
    ) -> Any:
        """The new keyframe's initial pose, with its wheel factor (or the gauge prior of the
        first keyframe, or a prior at the prediction after a failed update) in ``graph``."""
        cfg = self.config
        win = self._window
        stamp = int(ev.stamp_ns)
        if win.latest is None or self._pose is None:
            win.t0_ns = stamp
            sig = np.array([cfg.init.pose_sigma_rad] * 3 + [cfg.init.pose_sigma_m] * 3)
            pose = gtsam.Pose3()
            graph.add(gtsam.PriorFactorPose3(key, pose, gtsam.noiseModel.Diagonal.Sigmas(sig)))
            return pose
        w = ev.wheel
        if w.t0_ns != win.latest[0] or w.t1_ns != stamp:
            self._c["wheel_gap"] += 1
        win.last_dt_ns = stamp - win.latest[0]
        restart = self._dead_reckoning or win.latest[1] not in win.alive.values()
        if ev.wheel_revisions and not restart and self._div.reanchor is None:
            w = win.revise_wheel(ev, graph, remove, added)
        # the initial value where the earlier poses' revision will put it: the
        # front-end's delta, which carries the revisions' yaw
        pose = self._pose.compose(delta_pose(ev.wheel))
        if restart:
            # the previous pose is gone (failed update): restart from the prediction
            C = floor_covariance(self._cov.cov(POSE) + win.wheel_cov(w), 1e-8)
            graph.add(gtsam.PriorFactorPose3(key, pose, gtsam.noiseModel.Gaussian.Covariance(C)))
            self._c["restarts_from_prediction"] += 1
        else:
            win.add_wheel_factor(graph, win.latest[1], key, w, added)
        return pose

    def _update(
        self,
        graph: Any,
        values: Any,
        stamps: dict[int, float],
        remove: list[int],
        added: list[WheelAdded],
        key: int,
        pose: Any,
        yaw0: float,
    ) -> bool:
        """The keyframe's update (or a pending re-anchor), the extra iterations while the
        yaw converges, and the blow-up guard; False when the keyframe is dead-reckoned."""
        win = self._window
        if self._div.reanchor is not None:
            ok = recovery.divergence_recovery(self, self._div.reanchor, graph, values, stamps)
            self._div.reanchor = None
        else:
            ok = win.update(graph, values, stamps, remove)
            if not ok:
                ok = recovery.recover(self, graph, values, stamps)
        if ok and win.new_slots is not None:
            win.record_wheel_slots(added)
            self._c["wheel_factors_revised"] += len(remove)
        if ok and EXTRA_ITERATIONS and self._converging():
            self._iterate(yaw0)
        if ok and recovery.blown_up(self, key, pose):
            ok = recovery.divergence_recovery(self, "blow_up", graph, values, stamps)
        if ok:
            self._bias.commit()
        return ok

    def _read_estimate(self, key: int, fallback: Any) -> None:
        """The newest pose, yaw, bias and their marginal, read back from the smoother."""
        sm = self._window.smoother
        ext = self._ext
        try:
            self._pose = sm.calculateEstimatePose3(key)
            if ext is not None and ext.estimated:
                ext.set_value(np.asarray(sm.calculateEstimateVector(YAW_KEY)))
        except Exception as exc:  # noqa: BLE001
            self._health.failure("estimate", exc)
            self._pose = fallback
        self._bias.read(sm, self._health.failure)
        ext_dim = ext.dim if ext is not None and ext.estimated else 0
        if self.config.marginal_covariance or not self._cov_full.same_layout(
            ext_dim, self._bias.in_marginal
        ):
            self._cov_full = self.marginal(key)
            self._cov = self._cov_full.without_bias()
        self._bias.read_marginal(self._cov_full)
        if ext is not None and ext.estimated and self._cov.ext_dim == ext_dim:
            ext.yaw_sigma = math.sqrt(max(float(self._cov.matrix[6, 6]), 0.0))

    def _add_planar_prior(self, graph: Any, key: int, pose: Any) -> None:
        """Soft planar motion: roll, pitch and height of the keyframe in V pulled to 0."""
        cfg = self.config
        assert cfg.planar_sigma_rad is not None
        yaw = math.atan2(pose.rotation().matrix()[1, 0], pose.rotation().matrix()[0, 0])
        t = pose.translation()
        mean = gtsam.Pose3(gtsam.Rot3.Rz(yaw), np.array([t[0], t[1], 0.0]))
        free = 1e3
        sig = np.array(
            [cfg.planar_sigma_rad, cfg.planar_sigma_rad, free, free, free, cfg.planar_sigma_m]
        )
        graph.add(gtsam.PriorFactorPose3(key, mean, gtsam.noiseModel.Diagonal.Sigmas(sig)))

    # ------------------------------------------------------------------ outputs
    def _record_extrinsic(self, stamp: int) -> None:
        ext = self._ext
        if ext is None:
            return
        s = ext.yaw_sigma if ext.estimated else float("nan")
        self._history.append(
            ExtrinsicSample(
                stamp, wrap_angle(ext.yaw), ext.pitch, ext.roll, s, float("nan"), float("nan")
            )
        )

    def _make_estimate(self, stamp: int) -> Estimate:
        assert self._pose is not None
        R_V_O = self._pose.rotation().matrix()
        p_V_O = np.asarray(self._pose.translation(), dtype=np.float64)
        ext = self._ext
        if ext is None:
            T = np.eye(4)
            T[:3, :3] = R_V_O
            T[:3, 3] = p_V_O
            C6 = self._cov.cov(POSE)
            return Estimate(stamp, T, 0.5 * (C6 + C6.T), status=EstimateStatus.VWO_ONLY, frame="V")
        # the yaw turns V about E's up axis: R_E_V(ŷ + δ) = R_E_V Exp(R_E_Vᵀ e_z δ)
        T, J = pose_in_E(
            R_V_O,
            p_V_O,
            ext.R_E_V,
            ext.p_E_V,
            ext.R_E_V[2:3].T,
            position_error="body",
            offset=ext.offset,
        )
        cov = J @ self._cov.matrix @ J.T if self._cov.has(EXTRINSIC) else self._cov.cov(POSE)
        status = EstimateStatus.GPS_ALIGNED
        policy = self._policy
        if (
            self._degraded_now
            or self._wheel_degraded
            or policy.settling(stamp, self._div.recovered_at)
            or (self.config.fuses_gps and policy.stale(stamp, self._last_gps_ok, self._init_stamp))
        ):
            status = EstimateStatus.DEGRADED
        return Estimate(
            stamp,
            T,
            0.5 * (cov + cov.T),
            yaw_E_V_rad=wrap_angle(ext.yaw),
            yaw_sigma_rad=ext.yaw_sigma if ext.estimated else float("nan"),
            status=status,
            frame="E",
        )
