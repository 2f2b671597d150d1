"""The smoother's GPS fixes: placement, the V→E initialization, the gate and the GPS factors."""

from __future__ import annotations

import math
from typing import TYPE_CHECKING, Any

import gtsam
import numpy as np
from numpy.typing import NDArray

from gpsvwo.backends.common.gps_init import nonlinear_regime
from gpsvwo.backends.smoother.extrinsic import start_from_alignment, start_from_truth
from gpsvwo.backends.smoother.factors import (
    antenna_in_keyframe,
    floor_covariance,
    gps_fixed_bias_factor,
    gps_fixed_factor,
    gps_yaw_bias_factor,
    gps_yaw_error,
    gps_yaw_factor,
    robust_noise,
    yaw_second_order_cov,
)
from gpsvwo.backends.smoother.keys import YAW_KEY
from gpsvwo.backends.smoother.marginal import EXTRINSIC, POSE
from gpsvwo.errors import AlignmentError
from gpsvwo.frontend.events import GpsEvent
from gpsvwo.geodesy import GeodeticPoint, LocalFrame
from gpsvwo.types import GpsFix

if TYPE_CHECKING:
    from gpsvwo.backends.smoother.backend import SmootherBackend

F64 = NDArray[np.float64]

__all__ = ["chi2_gate", "gps_covariance", "on_gps"]


def chi2_gate(prob: float) -> float:
    """The 3-dof chi² gate at ``prob`` (inf for 1: no gate)."""
    if prob < 1.0:
        from scipy.stats import chi2

        return float(chi2.ppf(prob, 3))
    return math.inf


def gps_covariance(be: SmootherBackend, fix: GpsFix) -> F64:
    """The fix's covariance in E: its own (``gps_covariance: fix``) when finite and PD,
    else the config's ``gps_sigma_m`` (counted)."""
    if be.config.gps_covariance == "fix":
        C = fix.covariance_enu
        if np.all(np.isfinite(C)):
            C = 0.5 * (C + C.T)
            try:
                np.linalg.cholesky(C)
                return np.asarray(C, dtype=np.float64)
            except np.linalg.LinAlgError:
                pass
    be._c["gps_cov_config"] += 1
    return np.diag(np.square(np.asarray(be.config.gps_sigma_m, dtype=np.float64)))


def on_gps(be: SmootherBackend, ev: GpsEvent) -> None:
    """Place a fix at its keyframe; initialize the extrinsic from it, or fuse it."""
    c = be._c
    win = be._window
    c["gps_fixes"] += 1
    if win.latest is None:
        c["gps_before_first_keyframe"] += 1
        return
    kstamp = int(ev.keyframe_stamp_ns)
    key = win.alive.get(kstamp)
    if key is None:
        c["gps_unplaceable"] += 1
        return
    fix = ev.fix
    if be._frame is None:
        be._frame = LocalFrame(GeodeticPoint(fix.lat_deg, fix.lon_deg, fix.alt_m))
    z_E = np.asarray(
        be._frame.to_enu(fix.lat_deg, fix.lon_deg, fix.alt_m), dtype=np.float64
    ).reshape(3)
    R_gps = gps_covariance(be, fix)
    be._bias.note_fix(fix.stamp_ns, np.sqrt(np.diag(R_gps)))
    d = ev.wheel_from_keyframe
    v, H_v_D = antenna_in_keyframe(np.asarray(d.R_O0_O1), np.asarray(d.p_O0_O1), be._p_O_G)
    if key == win.latest[1]:
        pose, C = be._pose, be._cov_full
    else:
        try:
            pose = win.smoother.calculateEstimatePose3(key)
        except Exception as exc:  # noqa: BLE001
            be._health.failure("estimate", exc)
            c["gps_unplaceable"] += 1
            return
        C = be.marginal(key)
    R_V_O = pose.rotation().matrix()
    p_V_O = np.asarray(pose.translation(), dtype=np.float64)
    if be._ext is None and not _initialize(be, fix, p_V_O + R_V_O @ v, z_E, R_gps):
        return
    if not be.config.fuses_gps:
        c["gps_not_fused"] += 1
        return
    _fuse(be, fix, key, kstamp, z_E, R_gps, R_V_O, p_V_O, v, H_v_D, d.covariance, C)


def _initialize(be: SmootherBackend, fix: GpsFix, p_V_G: F64, z_E: F64, R_gps: F64) -> bool:
    """Start the extrinsic: from the truth (a perturbed start; the fix is then fused), or
    by the alignment once the aligner has enough fixes (its fixes are not fused again).

    Returns:
        whether the fix is to be fused now.
    """
    if be._truth is not None:
        be._start_extrinsic(start_from_truth(be.config, be._truth, fix.stamp_ns), fix.stamp_ns)
        return True
    be._aligner.add(fix.stamp_ns, p_V_G, z_E, np.sqrt(np.diag(R_gps)))
    be._c["gps_init"] += 1
    if be._aligner.ready():
        try:
            sol = be._aligner.solve()
        except AlignmentError as exc:
            be._c[
                "alignment_deferred"
                if type(exc).__name__ == "AlignmentDeferred"
                else "alignment_failed"
            ] += 1
            return False
        be._start_extrinsic(start_from_alignment(be.config, sol), sol.stamp_ns)
    return False


def _fuse(
    be: SmootherBackend,
    fix: GpsFix,
    key: int,
    kstamp: int,
    z_E: F64,
    R_gps: F64,
    R_V_O: F64,
    p_V_O: F64,
    v: F64,
    H_v_D: F64,
    cov_delta: F64,
    C: Any,
) -> None:
    """Gate the fix against the marginal ``C`` of its keyframe; fuse it as a factor."""
    cfg = be.config
    ext = be._ext
    assert ext is not None
    g = gps_yaw_error(z_E, R_V_O, p_V_O, v, ext.yaw, ext.R_pr, ext.p_E_V)
    H_d = g.H_e_D_v @ H_v_D
    noise = R_gps + H_d @ np.asarray(cov_delta) @ H_d.T
    gate = be._gate
    H = (
        np.hstack([g.H_e_D_pose, g.H_e_D_yaw] + ([np.eye(3)] if ext.offset else []))
        if ext.estimated
        else g.H_e_D_pose
    )
    n = H.shape[1]
    if ext.estimated and C.has(EXTRINSIC):
        Cx = C.cov(POSE, EXTRINSIC)
    elif ext.estimated:
        Cx = np.pad(C.cov(POSE), ((0, n - 6),) * 2)
    else:
        Cx = C.cov(POSE)
    e_pred = g.e
    S_extra = np.zeros((3, 3))
    S_bias = np.zeros((3, 3))  # the bias's share of the innovation
    pred = None
    if be._bias.on:
        pred = be._bias.predict(fix.stamp_ns, np.sqrt(np.diag(R_gps)), C)
        if pred.joint:
            H = np.hstack([H, pred.phi_joint * np.eye(3)])
            Cx = C.matrix
        S_extra, S_bias = pred.S_extra, pred.S_bias
        e_pred = g.e + pred.b_pred
    if ext.estimated:
        s_y = ext.yaw_sigma
        # the nonlinear regime is judged against the innovation's spread without the
        # yaw's share (the MSCKF's rule): fix noise, pose and bias uncertainty
        Hp = g.H_e_D_pose
        S_o = Hp @ C.cov(POSE) @ Hp.T + noise + S_bias
        s_ref = float(np.sqrt(max(float(np.min(np.linalg.eigvalsh(0.5 * (S_o + S_o.T)))), 0.0)))
        if nonlinear_regime(
            s_y, float(np.linalg.norm(g.p_V_G[:2])), s_ref, cfg.gps_gate_nonlinearity
        ):
            gate = be._gate_nonlinear
            be._c["gps_ungated"] += 1
        if cfg.gps_second_order:
            noise = noise + yaw_second_order_cov(ext.R_E_V, g.p_V_G, s_y)
    S = H @ Cx @ H.T + noise + S_extra
    try:
        nis = float(e_pred @ np.linalg.solve(S, e_pred))
    except np.linalg.LinAlgError:
        nis = math.inf
    pair = (int(fix.stamp_ns), p_V_O + R_V_O @ v, z_E, np.sqrt(np.diag(R_gps)))
    if not nis <= gate:
        be._c["gps_rejected"] += 1
        be._div.streak(fix.stamp_ns, bad=True, pair=pair)
        return
    be._div.streak(fix.stamp_ns, bad=math.isfinite(gate) and nis > cfg.gps_robust_k**2, pair=pair)
    noise = floor_covariance(noise, 1e-6)
    win = be._window
    bk = (
        be._bias.add_variable(pred, fix.stamp_ns, win.pending_graph, win.pending_values)
        if pred is not None
        else None
    )
    win.pending_graph.add(_factor(be, key, bk, z_E, v, noise, math.isfinite(gate)))
    if ext.estimated and cfg.hold_gps_poses and be._converging():
        win.hold(key, kstamp, bk, be._bias.held)
    be._c["gps_used"] += 1
    if math.isfinite(nis):
        be._gps_nis.append(nis)
    be._last_gps_ok = fix.stamp_ns


def _factor(
    be: SmootherBackend, key: int, bk: int | None, z_E: F64, v: F64, noise: F64, gated: bool
) -> Any:
    """The GPS factor of a fused fix: on the pose, the yaw (estimated) and the bias (when
    modelled); an ungated fix (nonlinear regime) gets no robust loss."""
    cfg = be.config
    ext = be._ext
    assert ext is not None
    if ext.estimated:
        # an ungated fix (nonlinear regime) is fused without the robust loss: its large
        # residual is the yaw's linearization error, not an outlier (Huber would stall
        # the yaw half-way and the gate would then lock it out)
        nm = robust_noise(
            gtsam.noiseModel.Gaussian.Covariance(noise),
            cfg.gps_robust if gated else "none",
            cfg.gps_robust_k,
        )
        if bk is None:
            return gps_yaw_factor(key, YAW_KEY, z_E, v, ext.R_pr, ext.p_E_V_base, nm, ext.offset)
        return gps_yaw_bias_factor(
            key, YAW_KEY, bk, z_E, v, ext.R_pr, ext.p_E_V_base, nm, ext.offset
        )
    if bk is None:
        return gps_fixed_factor(
            key, z_E, v, ext.R_E_V, ext.p_E_V, noise, cfg.gps_robust, cfg.gps_robust_k
        )
    nm = robust_noise(gtsam.noiseModel.Gaussian.Covariance(noise), cfg.gps_robust, cfg.gps_robust_k)
    return gps_fixed_bias_factor(key, bk, z_E, v, ext.R_E_V, ext.p_E_V, nm)
