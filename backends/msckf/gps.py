"""The MSCKF's GPS fixes: the shared policy's decisions applied as EKF updates.

:mod:`gpsvwo.backends.common.gps_policy` decides what a fix does (placement, the
initialization, the gate, the second-order noise, the bias cap, the streak of rejected
fixes and the recovery); here the fix is placed at its base pose (the current pose or a
clone), fused by the iterated EKF update of :mod:`gpsvwo.backends.msckf.helper`, and a
recovery re-inflates the state (docs/msckf.md, "Divergence").
"""

from __future__ import annotations

import logging
import math
from typing import TYPE_CHECKING, Any

import numpy as np
from numpy.typing import NDArray

from gpsvwo.backends.common.gps_policy import (
    GpsPolicyParams,
    Outcome,
    Skip,
    Start,
    Streak,
    align,
    params_from_config,
    placement,
    receive_fix,
    start,
)
from gpsvwo.backends.msckf import helper
from gpsvwo.backends.msckf.config import PSD_TOLERANCE, MsckfConfig
from gpsvwo.backends.msckf.models import (
    extrinsic_second_order_cov,
    gauss_markov_transition,
    gps_residual,
)
from gpsvwo.backends.msckf.state import EXTRINSIC, GPS_BIAS, POSE, ExtrinsicState
from gpsvwo.errors import NumericalError
from gpsvwo.frontend.events import GpsEvent, WheelDelta
from gpsvwo.geometry import so3_exp
from gpsvwo.types import GpsFix

if TYPE_CHECKING:
    from gpsvwo.backends.msckf.filter import MsckfBackend

F64 = NDArray[np.float64]

__all__ = ["on_gps", "policy_params"]

_log = logging.getLogger("gpsvwo.backends.msckf.filter")


def policy_params(cfg: MsckfConfig) -> GpsPolicyParams:
    """The GPS policy's parameters from the MSCKF's config (the one place that maps its
    own settings onto the policy's; the shared sections' keys are mapped by
    :func:`~gpsvwo.backends.common.gps_policy.params_from_config`)."""
    return params_from_config(
        cfg,
        robust_k=None,
        recovery_sigma_from_residual=True,
        bias_cap=cfg.bias_enabled,
    )


def on_gps(be: MsckfBackend, ev: GpsEvent) -> None:
    """Place a fix at its base pose; initialize the extrinsic from it, or fuse it."""
    c = be._c
    c["gps_fixes"] += 1
    st = be._state
    base = be._base_pose(ev.keyframe_stamp_ns) if st is not None else None
    skip = placement(st is not None, base is not None)
    if skip is not None:
        c[skip.value] += 1
        return
    assert st is not None and base is not None
    name, R_k, p_k = base
    fix = ev.fix
    be._frame, z_E, R_gps = receive_fix(be._policy, be._frame, fix, be.config.gps, c)
    d = ev.wheel_from_keyframe
    step = start(st.extrinsic is not None, be._truth is not None)
    if step is Start.FROM_TRUTH:
        be._init_from_truth(fix.stamp_ns)  # then fused
    elif step is Start.COLLECT:
        p_V_G = p_k + R_k @ (d.p_O0_O1 + d.R_O0_O1 @ be._p_O_G)
        sol = align(be._aligner, fix.stamp_ns, p_V_G, z_E, np.sqrt(np.diag(R_gps)), c)
        if sol is not None:
            be._init_from_alignment(sol)
        return
    if not be.config.fuses_gps:
        c[Skip.NOT_FUSED.value] += 1
        return
    _update(be, fix, name, R_k, p_k, d, z_E, R_gps)


def _update(
    be: MsckfBackend,
    fix: GpsFix,
    name: str,
    R_k: F64,
    p_k: F64,
    d: WheelDelta,
    z_E: F64,
    R_gps: F64,
) -> None:
    """The fix's EKF update at the base pose ``name``, gated by the policy (iterated in the
    extrinsic's nonlinear regime); a rejected fix goes to the policy's streak."""
    cfg = be.config
    policy = be._policy
    st = be._state
    assert st is not None and st.extrinsic is not None
    ext = st.extrinsic
    A = ext.axes() if ext.estimated else np.zeros((3, 0))
    has_b = st.has(GPS_BIAS)
    if has_b:
        _propagate_bias(be, fix.stamp_ns, np.sqrt(np.diag(R_gps)))
    b0 = st.gps_bias if has_b else None
    g = gps_residual(z_E, R_k, p_k, d.R_O0_O1, d.p_O0_O1, be._p_O_G, ext.R_E_V, ext.p_E_V, A, b0)
    names = [name] + ([EXTRINSIC] if ext.estimated else []) + ([GPS_BIAS] if has_b else [])
    n_e = A.shape[1]
    gate = policy.gate(None, 0.0, 0.0)
    P_e = st.cov([EXTRINSIC]) if ext.estimated else np.zeros((0, 0))
    if ext.estimated:
        s_e = float(np.sqrt(np.max(np.linalg.eigvalsh(P_e))))
        # the innovation's spread without the extrinsic's share: the fix's noise, the
        # base pose's and the bias's uncertainty (the scale a chord error is judged by)
        o_names = [name] + ([GPS_BIAS] if has_b else [])
        H_o = np.hstack([g.H_r_D_pose] + ([g.H_r_D_bias] if has_b else []))
        S_o = H_o @ st.cov(o_names) @ H_o.T + R_gps
        s_ref = float(np.sqrt(max(float(np.min(np.linalg.eigvalsh(S_o))), 0.0)))
        gate = policy.gate(s_e, float(np.linalg.norm(g.p_V_G)), s_ref)
        if gate.nonlinear:
            # the gate is loosened (S includes the second-order term), or suspended
            be._c["gps_ungated"] += 1
    second_order = policy.second_order(ext.estimated)
    p_O_G = be._p_O_G

    def model(dx: F64) -> tuple[F64, F64, F64]:
        """GPS residual at the iterate x̂ ⊞ dx (base pose, then extrinsic)."""
        Rb = R_k @ so3_exp(dx[:3])
        pb = p_k + dx[3:6]
        if ext.estimated:
            e = ext.copy()
            e.retract(dx[6 : 6 + n_e])
            Ri, Ai = e.R_E_V, e.axes()
        else:
            Ri, Ai = ext.R_E_V, A
        bi = None if b0 is None else b0 + dx[6 + n_e : 9 + n_e]
        gi = gps_residual(z_E, Rb, pb, d.R_O0_O1, d.p_O0_O1, p_O_G, Ri, ext.p_E_V, Ai, bi)
        # the delta's noise enters through its Jacobian (independent of the state)
        Rx = gi.H_r_D_delta @ d.covariance @ gi.H_r_D_delta.T
        H = gi.H_r_D_pose
        if ext.estimated:
            H = np.hstack([H, gi.H_r_D_ext])
            if second_order:
                Rx = Rx + extrinsic_second_order_cov(Ri, gi.p_V_G, Ai, P_e)
        if bi is not None:
            H = np.hstack([H, gi.H_r_D_bias])
        return gi.r, H, Rx

    # nonlinear regime: iterated EKF; otherwise one EKF step
    iters = cfg.gps_iterations if gate.nonlinear else 1
    try:
        out = helper.iterated_update(
            st, names, model, R_gps, gate.prob, iters, 1e-9, True, PSD_TOLERANCE
        )
    except NumericalError as e:
        # nothing was written to the state: count the fix as skipped and go on
        be._c["gps_numerical_skipped"] += 1
        _log.warning("GPS update at %.3f s skipped: %s", fix.stamp_ns * 1e-9, e)
        return
    if out.accepted:
        be._c["gps_used"] += 1
        be._gps_nis.append(out.chi2)
        be._last_gps_ok = fix.stamp_ns
        policy.record(fix.stamp_ns, Outcome.INLIER)
        return
    be._c["gps_rejected"] += 1
    pair = (
        int(fix.stamp_ns),
        np.asarray(g.p_V_G, dtype=np.float64),
        z_E,
        np.sqrt(np.diag(R_gps)),
    )
    streak = policy.record(fix.stamp_ns, Outcome.REJECTED, pair, g.r)
    if streak is not None:
        _recover(be, int(fix.stamp_ns), streak)


def _propagate_bias(be: MsckfBackend, stamp_ns: int, sigma_fix: F64) -> None:
    """Gauss-Markov step of the GPS bias (mean and covariance) to ``stamp_ns``.

    The stationary sigma is the configured one, capped by the policy (the largest sigma
    the receiver reported over ``gps_bias_cap_window_s``, with ``gps_bias_cap_by_fix``):
    ``P ← φ² P + (1 - φ²) Σ`` relaxes towards the level of the current fixes.
    """
    st = be._state
    assert st is not None and st.gps_bias_stamp_ns is not None
    be._bias_sigma = be._policy.bias_sigma(be._bias_sigma_cfg, be._bias_sigma, stamp_ns, sigma_fix)
    dt = (int(stamp_ns) - st.gps_bias_stamp_ns) * 1e-9
    if dt <= 0.0:
        return
    Phi, Q = gauss_markov_transition(dt, be._bias_sigma, be.config.gps.bias.tau_s)
    helper.propagate_block(st, GPS_BIAS, Phi, Q)
    st.gps_bias = Phi @ st.gps_bias
    st.gps_bias_stamp_ns = int(stamp_ns)


def _recover(be: MsckfBackend, stamp_ns: int, streak: Streak) -> None:
    """Re-initialize from GPS after a divergence (a long streak of rejected fixes), with the
    policy's recovery plan.

    First, with ``gps_recovery_realign``, the policy re-solves the extrinsic's yaw and
    translation from the newest half of the streak's fixes against the odometry
    (:func:`gpsvwo.backends.common.gps_init.realign_extrinsic`): a heading error of any size
    (a wheel-slip burst turns it by tens of degrees) becomes a turn of ``R_E_V``; the
    estimated extrinsic angle(s) then restart, decorrelated, from the plan's sigma (the
    fit's, at least ``gps_recovery_realign_min_sigma_deg``). Without a usable fit the
    estimated angle(s) get the plan's ``gps_recovery_yaw_sigma_deg`` added instead.

    Then every position (the current pose and the clones) gets a common offset of the plan's
    1-sigma, ``max(gps_recovery_sigma_m, |mean residual|)`` (after a re-alignment: its RMS
    residual), a global translation of V the visual and wheel updates are blind to, so their
    information is kept; the GPS bias restarts from its stationary covariance. The fixes that
    follow then pass the gate and pull the filter back to GPS.
    """
    cfg = be.config
    st = be._state
    assert st is not None and st.extrinsic is not None
    # gps-vwo-fixed keeps its extrinsic (the variant's definition): position only
    plan = be._policy.recovery_plan(
        st.extrinsic.R_E_V,
        st.extrinsic.p_E_V,
        realign=st.extrinsic.estimated,
        residual_m=streak.mean_residual_m,
    )
    re = plan.realignment
    if st.has(GPS_BIAS):
        helper.reset_block(st, GPS_BIAS, np.diag(be._bias_sigma**2))
        st.gps_bias = np.zeros(3)
    if re is not None:
        st.extrinsic = ExtrinsicState(re.R_E_V, re.p_E_V, cfg.extrinsic, cfg.estimates_extrinsic)
        if st.has(EXTRINSIC):
            s_e = plan.extrinsic_sigma_rad
            helper.reset_block(st, EXTRINSIC, s_e**2 * np.eye(st.block(EXTRINSIC).dim))
    sig = plan.position_sigma_m
    cols = 3 + (st.block(EXTRINSIC).dim if st.has(EXTRINSIC) and re is None else 0)
    J = np.zeros((st.dim, cols))
    RT = st.extrinsic.R_E_V.T
    for b in st.blocks:
        if b.name == POSE or b.name.startswith("clone:"):
            J[b.offset + 3 : b.offset + 6, :3] = RT
    S = np.zeros((cols, cols))
    S[:3, :3] = sig**2 * np.eye(3)
    if cols > 3:
        e = st.block(EXTRINSIC)
        J[e.slice, 3:] = np.eye(e.dim)
        S[3:, 3:] = plan.extrinsic_sigma_rad**2 * np.eye(e.dim)
    helper.add_covariance(st, J, S, PSD_TOLERANCE)
    _log_recovery(be, stamp_ns, streak, plan.position_sigma_m, re)
    be._recovered_at = int(stamp_ns)


def _log_recovery(be: MsckfBackend, stamp_ns: int, streak: Streak, sig: float, re: Any) -> None:
    """Record the recovery in the diagnostics and log it (one line)."""
    st = be._state
    assert st is not None
    ev: dict[str, Any] = {
        "stamp_ns": int(stamp_ns),
        "rejected_fixes": int(streak.n),
        "span_s": float(streak.span_s),
        "mean_residual_m": streak.mean_residual_m,
        "position_sigma_added_m": sig,
        "realigned": re is not None,
    }
    if re is not None:
        ev.update(
            realign_yaw_turn_deg=math.degrees(re.dyaw_rad),
            realign_yaw_sigma_deg=math.degrees(re.yaw_sigma_rad),
            realign_fixes=re.n,
            realign_distance_m=re.distance_m,
            realign_rmse_m=re.rmse_m,
        )
        _log.warning(
            "msckf: divergence: %d GPS fixes rejected over %.1f s (mean residual "
            "%.1f m); re-initializing from GPS: extrinsic yaw turned by %.1f deg "
            "(fit of the last %d fixes over %.0f m, rmse %.1f m), position "
            "re-inflated by %.1f m (1-sigma)",
            streak.n,
            streak.span_s,
            ev["mean_residual_m"],
            ev["realign_yaw_turn_deg"],
            re.n,
            re.distance_m,
            re.rmse_m,
            sig,
        )
    else:
        _log.warning(
            "msckf: divergence: %d GPS fixes rejected over %.1f s (mean residual "
            "%.1f m); re-inflating the position by %.1f m (1-sigma)%s and "
            "recovering from GPS",
            streak.n,
            streak.span_s,
            ev["mean_residual_m"],
            sig,
            " and the extrinsic" if st.has(EXTRINSIC) else "",
        )
    be._recoveries.append(ev)
