"""The smoother's GPS fixes: the shared policy's decisions applied as factors.

:mod:`gpsvwo.backends.common.gps_policy` decides what a fix does (placement, the
initialization, the gate, the second-order noise, the bias cap, the streak of bad fixes and
the recovery); here the fix is placed at its keyframe, predicted against the keyframe's
joint marginal (with the GPS bias chain) and, when fused, becomes a GPS factor.
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING, Any

import gtsam
import numpy as np
from numpy.typing import NDArray

from gpsvwo.backends.common.gps_policy import (
    GpsPolicyParams,
    Outcome,
    Skip,
    Start,
    align,
    params_from_config,
    placement,
    receive_fix,
    start,
)
from gpsvwo.backends.smoother.bias import BiasPrediction
from gpsvwo.backends.smoother.config import SmootherConfig
from gpsvwo.backends.smoother.extrinsic import start_from_alignment, start_from_truth
from gpsvwo.backends.smoother.factors import (
    GpsYawError,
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
from gpsvwo.backends.smoother.marginal import EXTRINSIC, POSE, Marginal
from gpsvwo.frontend.events import GpsEvent
from gpsvwo.types import GpsFix

if TYPE_CHECKING:
    from gpsvwo.backends.smoother.backend import SmootherBackend

F64 = NDArray[np.float64]

__all__ = ["on_gps", "policy_params"]


def policy_params(cfg: SmootherConfig) -> GpsPolicyParams:
    """The GPS policy's parameters from the smoother's config (the one place that maps its
    own settings onto the policy's; the shared sections' keys are mapped by
    :func:`~gpsvwo.backends.common.gps_policy.params_from_config`)."""
    return params_from_config(
        cfg,
        robust_k=cfg.gps_robust_k,
        recovery_sigma_from_residual=False,
        bias_cap=cfg.models_gps_bias,
    )


def on_gps(be: SmootherBackend, ev: GpsEvent) -> None:
    """Place a fix at its keyframe; initialize the extrinsic from it, or fuse it."""
    c = be._c
    win = be._window
    c["gps_fixes"] += 1
    kstamp = int(ev.keyframe_stamp_ns)
    key = win.alive.get(kstamp)
    skip = placement(win.latest is not None, key is not None)
    if skip is not None:
        c[skip.value] += 1
        return
    assert key is not None and win.latest is not None
    fix = ev.fix
    be._frame, z_E, R_gps = receive_fix(be._policy, be._frame, fix, be.config.gps, c)
    d = ev.wheel_from_keyframe
    v, H_v_D = antenna_in_keyframe(np.asarray(d.R_O0_O1), np.asarray(d.p_O0_O1), be._p_O_G)
    if key == win.latest[1]:
        pose, C = be._pose, be._cov_full
    else:
        try:
            pose = win.smoother.calculateEstimatePose3(key)
        except Exception as exc:  # noqa: BLE001
            be._health.failure("estimate", exc)
            c[Skip.UNPLACEABLE.value] += 1
            return
        C = be.marginal(key)
    R_V_O = pose.rotation().matrix()
    p_V_O = np.asarray(pose.translation(), dtype=np.float64)
    if not _initialize(be, fix, p_V_O + R_V_O @ v, z_E, R_gps):
        return
    if not be.config.fuses_gps:
        c[Skip.NOT_FUSED.value] += 1
        return
    _fuse(be, fix, key, kstamp, z_E, R_gps, R_V_O, p_V_O, v, H_v_D, d.covariance, C)


def _initialize(be: SmootherBackend, fix: GpsFix, p_V_G: F64, z_E: F64, R_gps: F64) -> bool:
    """The policy's initialization step: from the truth (a perturbed start; the fix is then
    fused), or by the alignment once the aligner solves (its fixes are not fused again).

    Returns:
        whether the fix is to be fused now.
    """
    step = start(be._ext is not None, be._truth is not None)
    if step is Start.DONE:
        return True
    if step is Start.FROM_TRUTH:
        assert be._truth is not None
        be._start_extrinsic(start_from_truth(be.config, be._truth, fix.stamp_ns), fix.stamp_ns)
        return True
    sol = align(be._aligner, fix.stamp_ns, p_V_G, z_E, np.sqrt(np.diag(R_gps)), be._c)
    if sol is not None:
        be._start_extrinsic(start_from_alignment(be.config, sol), sol.stamp_ns)
    return False


def _predict(
    be: SmootherBackend, g: GpsYawError, stamp_ns: int, sigma_fix: F64, C: Marginal
) -> tuple[F64, F64, F64, F64, F64, BiasPrediction | None]:
    """The fix's predicted error and its Jacobian on the marginal's variables:
    ``(e_pred, H, Cx, S_extra, S_bias, bias prediction)``, ``S = H Cx Hᵀ + noise + S_extra``;
    ``S_bias`` is the bias's share of the innovation."""
    ext = be._ext
    assert ext is not None
    H = (
        np.hstack([g.H_e_D_pose, g.H_e_D_yaw] + ([np.eye(3)] if ext.offset else []))
        if ext.estimated
        else g.H_e_D_pose
    )
    n = H.shape[1]
    if ext.estimated and C.has(EXTRINSIC):
        Cx = C.cov(POSE, EXTRINSIC)
    elif ext.estimated:  # the marginal predates the yaw (a truth start at this fix)
        Cx = np.pad(C.cov(POSE), ((0, n - 6),) * 2)
    else:
        Cx = C.cov(POSE)
    bias = be._bias
    if not bias.on:
        return g.e, H, Cx, np.zeros((3, 3)), np.zeros((3, 3)), None
    if be._policy.params.bias_cap:
        bias.cap(be._policy.bias_sigma(bias.sigma_cfg, bias.sigma, stamp_ns, sigma_fix))
    pred = bias.predict(stamp_ns, C)
    if pred.joint:
        H = np.hstack([H, pred.phi_joint * np.eye(3)])
        Cx = C.matrix
    return g.e + pred.b_pred, H, Cx, pred.S_extra, pred.S_bias, pred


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
    C: Marginal,
) -> None:
    """Gate the fix against the marginal ``C`` of its keyframe; fuse it as a factor."""
    policy = be._policy
    ext = be._ext
    assert ext is not None
    g = gps_yaw_error(z_E, R_V_O, p_V_O, v, ext.yaw, ext.R_pr, ext.p_E_V)
    H_d = g.H_e_D_v @ H_v_D
    noise = R_gps + H_d @ np.asarray(cov_delta) @ H_d.T
    sigma_fix = np.sqrt(np.diag(R_gps))
    e_pred, H, Cx, S_extra, S_bias, pred = _predict(be, g, fix.stamp_ns, sigma_fix, C)
    gate = policy.gate(None, 0.0, 0.0)
    if ext.estimated:
        s_y = ext.yaw_sigma
        # the nonlinear regime is judged against the innovation's spread without the
        # yaw's share (the MSCKF's rule): fix noise, pose and bias uncertainty
        Hp = g.H_e_D_pose
        S_o = Hp @ C.cov(POSE) @ Hp.T + noise + S_bias
        s_ref = float(np.sqrt(max(float(np.min(np.linalg.eigvalsh(0.5 * (S_o + S_o.T)))), 0.0)))
        gate = policy.gate(s_y, float(np.linalg.norm(g.p_V_G[:2])), s_ref)
        if gate.nonlinear:
            be._c["gps_ungated"] += 1
        if policy.second_order(ext.estimated):
            noise = noise + yaw_second_order_cov(ext.R_E_V, g.p_V_G, s_y)
    S = H @ Cx @ H.T + noise + S_extra
    try:
        nis = float(e_pred @ np.linalg.solve(S, e_pred))
    except np.linalg.LinAlgError:
        nis = math.inf
    pair = (int(fix.stamp_ns), p_V_O + R_V_O @ v, z_E, sigma_fix)
    outcome = policy.classify(nis, gate)
    if outcome is Outcome.REJECTED:
        be._c["gps_rejected"] += 1
    if (
        policy.record(fix.stamp_ns, outcome, pair, recovery_pending=be._div.reanchor is not None)
        is not None
    ):
        be._div.reanchor = "gps_reject_streak"  # at the next keyframe
    if outcome is Outcome.REJECTED:
        return
    noise = floor_covariance(noise, 1e-6)
    win = be._window
    bk = (
        be._bias.add_variable(pred, fix.stamp_ns, win.pending_graph, win.pending_values)
        if pred is not None
        else None
    )
    win.pending_graph.add(_factor(be, key, bk, z_E, v, noise, gate.robust))
    if ext.estimated and be._converging():
        win.hold(key, kstamp, bk, be._bias.held)
    be._c["gps_used"] += 1
    if math.isfinite(nis):
        be._gps_nis.append(nis)
    be._last_gps_ok = fix.stamp_ns


def _factor(
    be: SmootherBackend, key: int, bk: int | None, z_E: F64, v: F64, noise: F64, robust: bool
) -> Any:
    """The GPS factor of a fused fix: on the pose, the yaw (estimated) and the bias (when
    modelled); without a robust gate (an ungated fix) no robust loss."""
    cfg = be.config
    ext = be._ext
    assert ext is not None
    if ext.estimated:
        # an ungated fix (nonlinear regime) is fused without the robust loss: its large
        # residual is the yaw's linearization error, not an outlier (Huber would stall
        # the yaw half-way and the gate would then lock it out)
        nm = robust_noise(
            gtsam.noiseModel.Gaussian.Covariance(noise),
            cfg.gps_robust if robust else "none",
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
