"""The MSCKF GPS-VWO back-end (the paper): wheel propagation, visual and GPS updates, V→E init."""

from __future__ import annotations

import logging
import math
import time
from collections import Counter
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

from gpsvwo.backends.base import register
from gpsvwo.backends.common.frames import pose_in_E
from gpsvwo.backends.common.gps_init import GpsAlignment
from gpsvwo.backends.common.gps_policy import GpsPolicy, aligner_from_config
from gpsvwo.backends.common.loop import EventBackend
from gpsvwo.backends.common.outputs import (
    ExtrinsicSample,
    gps_counters,
    ms_stats,
    warning_counters,
)
from gpsvwo.backends.common.truth import perturbed_truth
from gpsvwo.backends.msckf import gps, helper
from gpsvwo.backends.msckf.config import MsckfConfig
from gpsvwo.backends.msckf.models import (
    fej_transition,
    propagate_pose,
)
from gpsvwo.backends.msckf.state import (
    EXTRINSIC,
    GPS_BIAS,
    POSE,
    ExtrinsicState,
    MsckfState,
    clone_name,
    ypr_rates_to_body,
)
from gpsvwo.backends.msckf.visual import FeatureStore, focal_length, visual_update
from gpsvwo.errors import NumericalError
from gpsvwo.frontend.events import GpsEvent, KeyframeEvent
from gpsvwo.geodesy import GeodeticPoint, LocalFrame
from gpsvwo.types import Calibration, Estimate, EstimateStatus

F64 = NDArray[np.float64]

__all__ = ["ExtrinsicSample", "MsckfBackend", "NeesInputs"]

_TMP_P_E_V = "p_E_V(init)"
_log = logging.getLogger(__name__)


@dataclass(frozen=True, eq=False)
class NeesInputs:
    """The current estimate and its covariance, for consistency (NEES) tests.

    Error conventions: ``R_V_O = R̂ Exp(δθ)``, ``p_V_O = p̂ + δp``; extrinsic error as
    :class:`gpsvwo.backends.msckf.state.ExtrinsicState` (additive angle or right perturbation).

    Attributes:
        stamp_ns: stamp, ns.
        R_V_O: (3, 3) attitude in V.
        p_V_O: (3,) position in V, m.
        P_pose: (6, 6) covariance of ``(δθ, δp)``.
        R_E_V: (3, 3) extrinsic rotation, or None before the initialization.
        p_E_V: (3,) extrinsic translation, m, or None.
        ypr_E_V: (3,) extrinsic angles, rad, or None.
        P_ext: (d, d) covariance of the estimated extrinsic error (d = 0 when not estimated).
        P_pose_ext: (6 + d, 6 + d) joint covariance.
    """

    stamp_ns: int
    R_V_O: F64
    p_V_O: F64
    P_pose: F64
    R_E_V: F64 | None
    p_E_V: F64 | None
    ypr_E_V: F64 | None
    P_ext: F64
    P_pose_ext: F64


@register("msckf")
class MsckfBackend(EventBackend[MsckfConfig]):
    """MSCKF GPS-VWO (the paper): implements :class:`gpsvwo.backends.base.Backend`.

    Args:
        calibration: sensors (camera intrinsics and ``R_O_C``/``p_O_C`` enable the visual
            update; ``p_O_G`` is the GPS lever arm).
        config: tuning (defaults: ``gps-vwo`` with the 1-DoF yaw).
        origin: origin of E; None = the first GPS fix.
        initial_extrinsic: the TRUE ``(R_E_V (3, 3), p_E_V (3,))`` in that E, needed by the
            ``init_*_error_deg`` experiments (paper Sec. V-A); ignored otherwise.

    Raises:
        ConfigError: a perturbed start without ``initial_extrinsic``, or a bad one.
    """

    NAME = "msckf"
    CONFIG = MsckfConfig

    def __init__(
        self,
        calibration: Calibration,
        config: MsckfConfig | None = None,
        *,
        origin: GeodeticPoint | None = None,
        initial_extrinsic: tuple[F64, F64] | None = None,
    ) -> None:
        cfg = self._configure(calibration, config, initial_extrinsic)
        cam = calibration.camera
        self._camera_on = (
            cam is not None and calibration.R_O_C is not None and calibration.p_O_C is not None
        )
        self._R_O_C: F64 = calibration.R_O_C if calibration.R_O_C is not None else np.eye(3)
        self._p_O_C: F64 = calibration.p_O_C if calibration.p_O_C is not None else np.zeros(3)
        self._focal = focal_length(cam.fx, cam.fy) if cam is not None else 1.0
        self._p_O_G = np.asarray(calibration.p_O_G, dtype=np.float64)
        self._window = cfg.max_clones if self._camera_on else 2
        self._frame = LocalFrame(origin) if origin is not None else None
        self._aligner = aligner_from_config(cfg)
        self._bias_sigma_cfg = np.asarray(cfg.gps.bias.sigma, dtype=np.float64)
        self._bias_sigma = self._bias_sigma_cfg.copy()  # at the latest fix (capped)
        # what to do with each fix (gate, bias cap, reject streak, recovery): shared
        self._policy = GpsPolicy(gps.policy_params(cfg))
        self._recovered_at: int | None = None
        self._wheel_degraded = False
        self._recoveries: list[dict[str, Any]] = []
        self._state: MsckfState | None = None
        self._store = FeatureStore()
        self._estimate: Estimate | None = None
        self._history: list[ExtrinsicSample] = []
        self._init_info: dict[str, Any] | None = None
        self._init_stamp: int | None = None
        self._last_gps_ok: int | None = None
        self._c: Counter[str] = Counter()
        self._rej: Counter[str] = Counter()
        self._gps_nis: list[float] = []
        self._vis_c2: list[float] = []
        self._t_kf: list[float] = []
        self._t_vis: list[float] = []
        self._t_gps: list[float] = []

    # ------------------------------------------------------------------ protocol
    def diagnostics(self) -> dict[str, Any]:
        """Counters, chi² statistics and timings (JSON-serializable)."""
        c = self._c
        st = self._state
        return {
            "keyframes": c["keyframes"],
            "clones": len(st.clones) if st is not None else 0,
            "state_dim": st.dim if st is not None else 0,
            "visual_updates": c["visual_updates"],
            "features_candidates": c["features_candidates"],
            "features_used": c["features_used"],
            "features_rejected": dict(self._rej),
            "visual_chi2_per_dof_mean": (
                float(np.mean(self._vis_c2)) if self._vis_c2 else float("nan")
            ),
            **gps_counters(c),
            "gps_bias_state": bool(st is not None and st.has(GPS_BIAS)),
            "gps_bias_m": (st.gps_bias.tolist() if st is not None and st.has(GPS_BIAS) else None),
            "gps_bias_sigma_m": (
                np.sqrt(np.diag(st.cov([GPS_BIAS]))).tolist()
                if st is not None and st.has(GPS_BIAS)
                else None
            ),
            "gps_reject_streak_max": self._policy.longest_streak,
            "visual_numerical_skipped": c["visual_numerical_skipped"],
            "gps_numerical_skipped": c["gps_numerical_skipped"],
            "recoveries": len(self._recoveries),
            "recovery_events": list(self._recoveries),
            "wheel_slip_keyframes": c["wheel_slip_keyframes"],
            "wheel_degraded_keyframes": c["wheel_degraded_keyframes"],
            "gps_nis_mean": float(np.mean(self._gps_nis)) if self._gps_nis else float("nan"),
            "gps_nis_per_dof_mean": (
                float(np.mean(self._gps_nis)) / 3.0 if self._gps_nis else float("nan")
            ),
            "init": self._init_info,
            "warnings": warning_counters(c),
            "timing_ms": {
                "keyframe": ms_stats(self._t_kf),
                "visual_update": ms_stats(self._t_vis),
                "gps_event": ms_stats(self._t_gps),
            },
        }

    # ------------------------------------------------------------------ accessors
    @property
    def state(self) -> MsckfState | None:
        """The filter state (read it; never write it)."""
        return self._state

    @property
    def initialized(self) -> bool:
        """Whether the V→E extrinsic has been initialized."""
        return self._state is not None and self._state.extrinsic is not None

    def current_extrinsic(self) -> tuple[F64, F64] | None:
        """The current ``(R_E_V (3, 3), p_E_V (3,))``, or None before the initialization."""
        st = self._state
        if st is None or st.extrinsic is None:
            return None
        return st.extrinsic.R_E_V.copy(), st.extrinsic.p_E_V.copy()

    def extrinsic_history(self) -> list[ExtrinsicSample]:
        """The extrinsic at every keyframe since the initialization."""
        return list(self._history)

    def nees_inputs(self) -> NeesInputs | None:
        """The current pose, extrinsic and their covariance (None before the first keyframe)."""
        st = self._state
        if st is None:
            return None
        ext = st.extrinsic
        names = [POSE] + ([EXTRINSIC] if st.has(EXTRINSIC) else [])
        P = st.cov(names)
        return NeesInputs(
            st.stamp_ns,
            st.R_V_O.copy(),
            st.p_V_O.copy(),
            P[:6, :6],
            None if ext is None else ext.R_E_V.copy(),
            None if ext is None else ext.p_E_V.copy(),
            None if ext is None else ext.ypr,
            P[6:, 6:],
            P,
        )

    # ------------------------------------------------------------------ keyframes
    def _on_gps(self, ev: GpsEvent) -> None:
        """A GPS fix: placed, and the extrinsic initialized from it or the fix fused
        (:func:`gpsvwo.backends.msckf.gps.on_gps`)."""
        gps.on_gps(self, ev)

    def _on_keyframe(self, ev: KeyframeEvent) -> Estimate | None:
        t0 = time.perf_counter()
        cfg = self.config
        st = self._state
        if st is None:
            P0 = np.diag([cfg.init.pose_sigma_rad**2] * 3 + [cfg.init.pose_sigma_m**2] * 3)
            st = self._state = MsckfState(ev.stamp_ns, np.eye(3), np.zeros(3), P0)
        else:
            if ev.stamp_ns <= st.stamp_ns:
                self._c["keyframe_out_of_order"] += 1
                return None
            w = ev.wheel
            if w.t0_ns != st.stamp_ns or w.t1_ns != ev.stamp_ns:
                self._c["wheel_gap"] += 1
            R1, p1, Phi, G = propagate_pose(st.R_V_O, st.p_V_O, w.R_O0_O1, w.p_O0_O1)
            if self._use_fej():
                R0f, p0f = st.fej[POSE]
                Phi = fej_transition(R0f, p0f, R1, p1)
            helper.propagate(st, ev.stamp_ns, R1, p1, Phi, G @ w.covariance @ G.T)
        self._c["keyframes"] += 1
        self._wheel_degraded = bool(ev.wheel_degraded)
        self._c["wheel_slip_keyframes"] += int(ev.wheel_slip)
        self._c["wheel_degraded_keyframes"] += int(ev.wheel_degraded)
        helper.clone(st)
        stamp = st.stamp_ns
        if self._camera_on and len(ev.features):
            self._store.add(stamp, ev.features.track_ids, ev.features.xn)
        n_marg = max(0, len(st.clones) - self._window)
        marg = set(list(st.clones)[:n_marg])
        if self._camera_on and len(self._store):
            lost = {int(t) for t in ev.lost_track_ids.tolist() if int(t) in self._store}
            lost |= self._store.not_seen_at(stamp)
            cand = lost | self._store.seen_at(marg)
            res = None
            if cand:
                tv = time.perf_counter()
                ordered = sorted(cand, key=lambda t: -self._store.length(t))
                try:
                    res = visual_update(
                        st,
                        self._store,
                        ordered,
                        self._R_O_C,
                        self._p_O_C,
                        self._focal,
                        cfg,
                        fej=self._use_fej(),
                    )
                except NumericalError as e:
                    # the update did not touch the state (S is factored and P checked
                    # before anything is written): skip it, count it, go on
                    self._c["visual_numerical_skipped"] += 1
                    _log.warning("visual update at %.3f s skipped: %s", stamp * 1e-9, e)
                    res = None
                self._t_vis.append(1e3 * (time.perf_counter() - tv))
            if cand and res is not None:
                self._c["features_candidates"] += res.candidates
                self._c["features_used"] += res.used
                self._rej.update(res.rejected)
                if res.accepted:
                    self._c["visual_updates"] += 1
                    self._vis_c2.append(res.chi2_per_dof)
        for s in sorted(marg):
            helper.marginalize(st, clone_name(s))
            self._store.drop_stamp(s)
        self._record_extrinsic()
        self._estimate = self._make_estimate()
        self._t_kf.append(1e3 * (time.perf_counter() - t0))
        return self._estimate

    # ------------------------------------------------------------------ GPS
    def _use_fej(self) -> bool:
        """First-estimate Jacobians now: while the filter is VWO (no extrinsic yet, or a
        variant that fuses no GPS); once GPS is fused only with ``fej_with_gps``."""
        cfg = self.config
        fused = self._state is not None and self._state.extrinsic is not None and cfg.fuses_gps
        return cfg.fej_with_gps or not fused

    def _base_pose(self, stamp_ns: int) -> tuple[str, F64, F64] | None:
        st = self._state
        assert st is not None
        if stamp_ns == st.stamp_ns:
            return POSE, st.R_V_O, st.p_V_O
        if stamp_ns in st.clones:
            R, p = st.clones[stamp_ns]
            return clone_name(stamp_ns), R, p
        return None

    # ------------------------------------------------------------------ initialization
    def _init_from_truth(self, stamp_ns: int) -> None:
        """Start from the true extrinsic perturbed by ``init_*_error_deg`` (Sec. V-A)."""
        cfg = self.config
        st = self._state
        assert st is not None and self._truth is not None
        R_true, p_true = self._truth
        ypr, info = perturbed_truth(R_true, cfg, stamp_ns)
        ext = ExtrinsicState.from_ypr(ypr, p_true, cfg.extrinsic, cfg.estimates_extrinsic)
        st.extrinsic = ext
        if ext.estimated:
            s = math.radians(cfg.init.perturbed_sigma_deg)
            helper.insert_block(st, EXTRINSIC, s**2 * np.eye(ext.dim))
        if cfg.fuses_gps and cfg.bias_enabled:
            helper.insert_block(st, GPS_BIAS, np.diag(self._bias_sigma**2))
            st.gps_bias, st.gps_bias_stamp_ns = np.zeros(3), int(stamp_ns)
        self._init_stamp = stamp_ns
        self._init_info = info

    def _init_from_alignment(self, sol: GpsAlignment) -> None:
        """Initialize from the SE(3)/4-DoF alignment; fold the p_E_V uncertainty into V."""
        cfg = self.config
        st = self._state
        assert st is not None
        ext = ExtrinsicState(sol.R_E_V, sol.p_E_V, cfg.extrinsic, cfg.estimates_extrinsic)
        st.extrinsic = ext
        C = sol.covariance
        C_tt = C[3:, 3:]
        if ext.estimated:
            # right perturbation δθ of R_E_V -> error state: identity (3-DoF), or the
            # active row of A⁻¹ (1-DoF, marginal of the active angle)
            J: F64 = np.eye(3)
            if ext.dim == 1:
                i = ext.active_index
                assert i is not None
                _, pitch, roll = ext.ypr
                Jyp = np.linalg.solve(ypr_rates_to_body(float(pitch), float(roll)), np.eye(3))
                J = np.asarray(Jyp[i : i + 1], dtype=np.float64)
            C_ee = J @ C[:3, :3] @ J.T
            C_et = J @ C[:3, 3:]
            helper.insert_block(st, EXTRINSIC, C_ee)
        X = sol.bias_cross  # (6, 3) Cov((δθ, δt), b) or None
        if cfg.fuses_gps and cfg.bias_enabled:
            # the bias at the last fix, correlated with the alignment error (the fit has
            # absorbed the bias common to its fixes into p_E_V): Cov(δe, b), Cov(δt, b)
            cross_b = np.zeros((st.dim, 3))
            if X is not None and ext.estimated:
                cross_b[st.block(EXTRINSIC).slice] = J @ X[:3]
            sb = self._aligner.bias_sigma_at_end()
            if sb is not None:
                self._bias_sigma = sb
            helper.insert_block(st, GPS_BIAS, np.diag(self._bias_sigma**2), cross_b)
            st.gps_bias, st.gps_bias_stamp_ns = np.zeros(3), int(sol.stamp_ns)
        if cfg.fuses_gps:
            # p_E_V is held fixed (unobservable, Sec. IV): its uncertainty δt becomes a common
            # offset R_E_Vᵀ δt of every position in V (exact change of variables), then δt
            # is marginalized.
            cross = np.zeros((st.dim, 3))
            if ext.estimated:
                cross[st.block(EXTRINSIC).slice] = C_et
            if st.has(GPS_BIAS) and X is not None:
                cross[st.block(GPS_BIAS).slice] = X[3:].T
            helper.insert_block(st, _TMP_P_E_V, C_tt, cross)
            M = np.eye(st.dim)
            t = st.block(_TMP_P_E_V).slice
            for b in st.blocks:
                if b.name == POSE or b.name.startswith("clone:"):
                    M[b.offset + 3 : b.offset + 6, t] = ext.R_E_V.T
            helper.linear_map(st, M)
            helper.marginalize(st, _TMP_P_E_V)
        self._init_stamp = sol.stamp_ns
        y, p, r = ext.ypr
        self._init_info = {
            "method": f"alignment-{sol.mode.value}",
            "stamp_ns": sol.stamp_ns,
            "fixes": sol.n,
            "distance_m": sol.distance_m,
            "rmse_m": sol.rmse_m,
            "yaw_deg": math.degrees(y),
            "pitch_deg": math.degrees(p),
            "roll_deg": math.degrees(r),
            "sigma_deg": np.degrees(np.sqrt(np.diag(C[:3, :3]))).tolist(),
            "sigma_p_E_V_m": np.sqrt(np.diag(C_tt)).tolist(),
            "outliers": sol.outliers,
            "variance_factor": sol.variance_factor,
        }

    # ------------------------------------------------------------------ outputs
    def _ext_sigmas(self) -> F64:
        st = self._state
        assert st is not None and st.extrinsic is not None
        out = np.full(3, np.nan)
        if st.has(EXTRINSIC):
            J = st.extrinsic.ypr_jacobian()
            C = J @ st.cov([EXTRINSIC]) @ J.T
            est = np.abs(J).sum(axis=1) > 0
            out[est] = np.sqrt(np.clip(np.diag(C)[est], 0.0, None))
        return out

    def _record_extrinsic(self) -> None:
        st = self._state
        assert st is not None
        if st.extrinsic is None:
            return
        y, p, r = st.extrinsic.ypr
        s = self._ext_sigmas()
        self._history.append(
            ExtrinsicSample(
                st.stamp_ns, float(y), float(p), float(r), float(s[0]), float(s[1]), float(s[2])
            )
        )

    def _make_estimate(self) -> Estimate:
        st = self._state
        assert st is not None
        ext = st.extrinsic
        if ext is None:
            T = np.eye(4)
            T[:3, :3] = st.R_V_O
            T[:3, 3] = st.p_V_O
            J = np.eye(6)
            J[3:, 3:] = st.R_V_O.T
            cov = J @ st.cov([POSE]) @ J.T
            return Estimate(
                st.stamp_ns, T, 0.5 * (cov + cov.T), status=EstimateStatus.VWO_ONLY, frame="V"
            )
        A = ext.axes() if st.has(EXTRINSIC) else np.zeros((3, 0))
        names = [POSE] + ([EXTRINSIC] if st.has(EXTRINSIC) else [])
        T, J = pose_in_E(st.R_V_O, st.p_V_O, ext.R_E_V, ext.p_E_V, A)
        cov = J @ st.cov(names) @ J.T
        status = EstimateStatus.GPS_ALIGNED
        policy = self._policy
        if self.config.fuses_gps and (
            policy.stale(st.stamp_ns, self._last_gps_ok, self._init_stamp)
            or policy.settling(st.stamp_ns, self._recovered_at)
        ):
            status = EstimateStatus.DEGRADED
        if self._wheel_degraded:
            status = EstimateStatus.DEGRADED  # the front-end saw wheel slip
        return Estimate(
            st.stamp_ns,
            T,
            0.5 * (cov + cov.T),
            yaw_E_V_rad=float(ext.ypr[0]),
            yaw_sigma_rad=float(self._ext_sigmas()[0]),
            status=status,
            frame="E",
        )
