"""Where the keys of the back-end configs went when the shared sections came in.

One table drives both the loader's errors for old YAML keys (:data:`LEGACY`) and
``tools/config_codemod.py``, which rewrites code that reads the old attributes
(``cfg.gps_sigma_m`` -> ``cfg.gps.sigma_m``; ``cfg.psd_tolerance`` -> ``PSD_TOLERANCE``, the
constant, imported). Data only: no imports, so that anything may read it.
"""

from __future__ import annotations

__all__ = [
    "ATTRIBUTES", "CONSTANTS", "FIXES", "LEGACY_REMOVED", "LEGACY_RENAMED", "SECTION_CLASSES",
]

_SHARED = "gpsvwo.backends.config"
_MSCKF = "gpsvwo.backends.msckf.config"
_SMOOTHER = "gpsvwo.backends.smoother.config"

#: Old attribute of ``MsckfConfig`` / ``SmootherConfig`` -> its new attribute path on the same
#: object (a key of a composed section, or a property).
ATTRIBUTES: dict[str, str] = {
    # init (both back-ends)
    "init_min_fixes": "init.min_fixes",
    "init_min_distance_m": "init.min_distance_m",
    "init_max_yaw_sigma_deg": "init.max_yaw_sigma_deg",
    "init_max_distance_m": "init.max_distance_m",
    "init_alignment": "init.alignment",
    "init_max_tilt_sigma_deg": "init.max_tilt_sigma_deg",
    "init_tilt_sigma_deg": "init.tilt_sigma_deg",
    "init_yaw_error_deg": "init.yaw_error_deg",
    "init_pitch_error_deg": "init.pitch_error_deg",
    "init_roll_error_deg": "init.roll_error_deg",
    "init_perturbed_sigma_deg": "init.perturbed_sigma_deg",
    "init_pose_sigma_rad": "init.pose_sigma_rad",
    "init_pose_sigma_m": "init.pose_sigma_m",
    "perturbed_start": "init.perturbed_start",
    # gps
    "gps_covariance": "gps.covariance",
    "gps_sigma_m": "gps.sigma_m",
    "gps_chi2_prob": "gps.chi2_prob",
    "gps_gate_nonlinearity": "gps.gate_nonlinearity",
    "gps_nonlinear_chi2_prob": "gps.nonlinear_chi2_prob",
    "gps_second_order": "gps.second_order",
    "gps_degraded_after_s": "gps.degraded_after_s",
    # gps.bias
    "gps_bias": "bias_enabled",
    "aligns_with_gps_bias": "bias_enabled",
    "gps_bias_sigma": "gps.bias.sigma",
    "gps_bias_sigma_h_m": "gps.bias.sigma_h_m",
    "gps_bias_sigma_v_m": "gps.bias.sigma_v_m",
    "gps_bias_tau_s": "gps.bias.tau_s",
    "gps_bias_cap_window_s": "gps.bias.cap_window_s",
    # recovery: the MSCKF's and the smoother's names of the same ideas
    "gps_recovery": "recovery.enabled",
    "gps_recovery_after_s": "recovery.streak_s",
    "gps_reject_streak_s": "recovery.streak_s",
    "gps_recovery_min_rejects": "recovery.streak_min_rejects",
    "gps_reject_streak_min": "recovery.streak_min_rejects",
    "gps_recovery_sigma_m": "recovery_pose_sigma_m",
    "gps_recovery_yaw_sigma_deg": "recovery.yaw_sigma_deg",
    "recovery_yaw_sigma_deg": "recovery.yaw_sigma_deg",
    "gps_recovery_settle_s": "recovery.settle_s",
    "recovery_settle_s": "recovery.settle_s",
    "gps_recovery_realign_max_rmse_m": "recovery.realign_max_rmse_m",
    "recovery_realign_max_rmse_m": "recovery.realign_max_rmse_m",
    "gps_recovery_realign_min_sigma_deg": "recovery.realign_min_sigma_deg",
    "recovery_realign_min_sigma_deg": "recovery.realign_min_sigma_deg",
    # visual: the MSCKF's and the smoother's names of the same ideas
    "pixel_sigma_px": "visual.pixel_sigma_px",
    "max_features_per_update": "visual.max_features",
    "max_features_per_keyframe": "visual.max_features",
    "tri_min_observations": "visual.min_observations",
    "smart_min_observations": "visual.min_observations",
    "tri_max_depth_m": "visual.max_depth_m",
    "smart_max_distance_m": "visual.max_depth_m",
}

#: Old attribute -> (module, constant): keys that became module constants.
CONSTANTS: dict[str, tuple[str, str]] = {
    "psd_tolerance": (_MSCKF, "PSD_TOLERANCE"),
    "tri_max_condition": (_MSCKF, "TRI_MAX_CONDITION"),
    "tri_gn_iterations": (_MSCKF, "TRI_GN_ITERATIONS"),
    "hold_max_poses": (_SMOOTHER, "HOLD_MAX_POSES"),
    "relinearize_threshold": (_SMOOTHER, "RELINEARIZE_THRESHOLD"),
    "relinearize_skip": (_SMOOTHER, "RELINEARIZE_SKIP"),
    "extra_iterations": (_SMOOTHER, "EXTRA_ITERATIONS"),
    "batch_max_iterations": (_SMOOTHER, "BATCH_MAX_ITERATIONS"),
    "wheel_cov_floor": (_SMOOTHER, "WHEEL_COV_FLOOR"),
    "smart_rank_tolerance": (_SMOOTHER, "SMART_RANK_TOLERANCE"),
    "smart_refine": (_SMOOTHER, "SMART_REFINE"),
    "divergence_sigma_m": (_SMOOTHER, "DIVERGENCE_SIGMA_M"),
    "max_recoveries": (_SMOOTHER, "MAX_RECOVERIES"),
}

#: The class of each composed section (for constructor keywords: ``init=InitConfig(...)``).
SECTION_CLASSES: dict[str, tuple[str, str]] = {
    "init": (_SHARED, "InitConfig"),
    "gps": (_SHARED, "GpsConfig"),
    "gps.bias": (_SHARED, "GpsBiasConfig"),
    "recovery": (_SHARED, "RecoveryConfig"),
    "visual": (_SHARED, "VisualConfig"),
}

#: Old keys whose better value was measured: it is the behaviour, the other branch is gone.
FIXES: dict[str, str] = {
    "init_outlier_rejection": "the V->E alignment always drops multipath-like outliers "
    "(normalized yaw RMS 1.16 with, 2.07 without; msckf_alignment_consistency)",
    "gps_bias_cap_by_fix": "the bias sigma is always capped by the receiver's reported sigma "
    "(Plaza1 sample ATE 0.46 m with the cap, 2.32 m without; docs/msckf.md 'GPS bias')",
    "gps_recovery_realign": "a recovery always re-solves the extrinsic from the streak's fixes "
    "(fault benchmark slip burst ATE 0.50 m with, 59.6 m without; docs/msckf.md)",
    "recovery_realign": "a recovery always re-solves the extrinsic from the streak's fixes "
    "(fault benchmark slip burst ATE 0.92 m with, 92.5 m without; docs/smoother.md)",
    "fej": "first-estimate Jacobians are always used while the filter is VWO (yaw ANEES 1.3 "
    "with, 3.7 without; docs/msckf.md 'First-estimate Jacobians')",
    "joseph_form": "the covariance update is always in Joseph form (positive semi-definite "
    "for any gain; docs/msckf.md)",
    "hold_gps_poses": "keyframes with a GPS factor are always held while the yaw converges "
    "(a 120 deg start locked 18-20 deg off without; docs/smoother.md 'Large-error starts')",
    "factorization": "iSAM2 always factorizes by QR (Cholesky failed with "
    "IndeterminantLinearSystem after minutes of data; docs/smoother.md)",
    "carry_p_E_V": "the alignment's p_E_V error is always carried as the offset of e0 "
    "(without, it stays in the GPS bias; docs/smoother.md 'The p_E_V offset')",
    "wheel_cov_scale": "the wheel noise is set once for both back-ends by frontend.wheel_noise",
    "revise_slip_deltas": "a late slip always revises the wheel factors still in the window "
    "(5 % slip heading error -0.37 deg with, -0.93 deg without; docs/smoother.md)",
}

_WHY_CONSTANT = "it is now the constant {c} in {m} (its docstring says why: measured or derived)"
_SHARED_MOVED = (
    "variant",
    "init_min_fixes",
    "init_min_distance_m",
    "init_max_yaw_sigma_deg",
    "init_max_distance_m",
    "init_alignment",
    "init_max_tilt_sigma_deg",
    "init_tilt_sigma_deg",
    "init_yaw_error_deg",
    "init_pitch_error_deg",
    "init_roll_error_deg",
    "init_perturbed_sigma_deg",
    "init_pose_sigma_rad",
    "init_pose_sigma_m",
    "gps_covariance",
    "gps_sigma_m",
    "gps_chi2_prob",
    "gps_gate_nonlinearity",
    "gps_nonlinear_chi2_prob",
    "gps_second_order",
    "gps_degraded_after_s",
    "gps_bias_sigma_h_m",
    "gps_bias_sigma_v_m",
    "gps_bias_tau_s",
    "gps_bias_cap_window_s",
    "pixel_sigma_px",
)
#: Keys of each old back-end section: moved to a shared section, or made constants.
_OLD: dict[str, tuple[tuple[str, ...], tuple[str, ...]]] = {
    "msckf": (
        _SHARED_MOVED
        + (
            "gps_recovery_after_s",
            "gps_recovery_min_rejects",
            "gps_recovery_sigma_m",
            "gps_recovery_yaw_sigma_deg",
            "gps_recovery_settle_s",
            "gps_recovery_realign_max_rmse_m",
            "gps_recovery_realign_min_sigma_deg",
            "max_features_per_update",
            "tri_min_observations",
            "tri_max_depth_m",
        ),
        (
            "init_outlier_rejection",
            "gps_bias_cap_by_fix",
            "gps_recovery_realign",
            "fej",
            "joseph_form",
            "psd_tolerance",
            "tri_max_condition",
            "tri_gn_iterations",
        ),
    ),
    "smoother": (
        _SHARED_MOVED
        + (
            "gps_reject_streak_s",
            "gps_reject_streak_min",
            "recovery_pose_sigma_m",
            "recovery_yaw_sigma_deg",
            "recovery_settle_s",
            "recovery_realign_max_rmse_m",
            "recovery_realign_min_sigma_deg",
            "smart_min_observations",
            "max_features_per_keyframe",
            "smart_max_distance_m",
        ),
        (
            "gps_bias_cap_by_fix",
            "recovery_realign",
            "hold_gps_poses",
            "hold_max_poses",
            "factorization",
            "relinearize_threshold",
            "relinearize_skip",
            "extra_iterations",
            "batch_max_iterations",
            "carry_p_E_V",
            "wheel_cov_floor",
            "wheel_cov_scale",
            "revise_slip_deltas",
            "smart_rank_tolerance",
            "smart_refine",
            "divergence_sigma_m",
            "max_recoveries",
        ),
    ),
}
_GPS_BIAS_GONE = (
    "the GPS bias model is the behaviour (measured: without it the 180 s city drive's ATE was "
    "3.88 m against 2.82 m with the MSCKF and 4.51 m against 1.97 m with the smoother, "
    "smoother_vs_msckf); set gps.bias.tau_s: 0 for white fixes"
)


def _legacy() -> tuple[dict[str, str], dict[str, str]]:
    renamed: dict[str, str] = {}
    removed: dict[str, str] = {}
    for section, (moved, constants) in _OLD.items():
        for k in moved:
            new = {
                "variant": "variant",
                "gps_recovery_sigma_m": "recovery.pose_sigma_m",
                "recovery_pose_sigma_m": "recovery.pose_sigma_m",
            }.get(k) or ATTRIBUTES[k]
            renamed[f"{section}.{k}"] = new
        for k in constants:
            if k in FIXES:
                removed[f"{section}.{k}"] = f"its fix is the behaviour: {FIXES[k]}"
                continue
            mod, const = CONSTANTS[k]
            removed[f"{section}.{k}"] = _WHY_CONSTANT.format(c=const, m=mod)
        removed[f"{section}.gps_bias"] = _GPS_BIAS_GONE
    removed["msckf.gps_recovery"] = (
        "recovery is on while recovery.streak_s > 0; set recovery.streak_s: 0 to turn it off"
    )
    removed["smoother.extrinsic"] = (
        "the smoother estimates the yaw only; msckf.extrinsic "
        "(with backend: msckf) estimates pitch, roll or 3dof"
    )
    return renamed, removed


LEGACY_RENAMED, LEGACY_REMOVED = _legacy()
