"""The smoother's measurement models: pure functions with analytic Jacobians, and their factors.

Conventions (docs/conventions.md): GTSAM's ``Pose3`` right perturbation ``T = T̂ Exp(ξ)``,
``ξ = (δθ, δρ)``, so ``R = R̂ Exp(δθ)`` and ``p = p̂ + R̂ δρ`` to first order; a wheel delta
perturbs the same way (``gpsvwo.frontend.events.WheelDelta``). GTSAM factors return the error
``e = h(x) - z`` (the MSCKF's residual is ``z - h``), and Jacobians are ``H_e_D_x = ∂e/∂δx``.
The yaw is a 1-D ``Vector`` value (additive: ``yaw = ŷ + δ``), wrapped to (-π, π] on output.

Three factors are Python ``CustomFactor``s (each about 100× the cost of a built-in factor,
gtsam #875), all GPS fixes: :func:`gps_yaw_factor` (the yaw a variable),
:func:`gps_yaw_bias_factor` (the yaw and the GPS bias) and :func:`gps_fixed_bias_factor` (a
constant yaw with the bias). The others are built-in: with a constant yaw and no bias the fix
is a ``GPSFactorArm`` in V (:func:`gps_fixed_factor`), and the bias's Gauss-Markov step a
linear ``JacobianFactor`` (:func:`gm_bias_factor`). Every Jacobian here is checked against
:func:`gpsvwo.testing.numerical_jacobian` in ``tests/test_smoother.py`` and
``tests/test_smoother_bias.py``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import gtsam
import numpy as np
from numpy.typing import NDArray

from gpsvwo.geometry import skew as _skew

F64 = NDArray[np.float64]

__all__ = [
    "GpsYawError",
    "antenna_in_keyframe",
    "floor_covariance",
    "gm_bias_factor",
    "gm_discretization",
    "gps_fixed_bias_error",
    "gps_fixed_bias_factor",
    "gps_fixed_factor",
    "gps_yaw_bias_factor",
    "gps_yaw_error",
    "gps_yaw_factor",
    "robust_noise",
    "rot_pr",
    "wrap_angle",
    "yaw_second_order_cov",
    "yaw_sigma_of_rotation_cov",
    "yaw_translation_cov",
]

_EZ = np.array([0.0, 0.0, 1.0])


def wrap_angle(a: float) -> float:
    """``a`` wrapped to (-π, π], rad."""
    return float(math.pi - (math.pi - a) % (2.0 * math.pi))


def rot_pr(pitch: float, roll: float) -> F64:
    """``Ry(pitch) Rx(roll)``, (3, 3): the constant part of ``R_E_V = Rz(yaw) Ry Rx`` (eq. 7)."""
    cp, sp = math.cos(pitch), math.sin(pitch)
    cr, sr = math.cos(roll), math.sin(roll)
    return np.array([[cp, sp * sr, sp * cr], [0.0, cr, -sr], [-sp, cp * sr, cp * cr]])


def _rz(yaw: float) -> F64:
    c, s = math.cos(yaw), math.sin(yaw)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def antenna_in_keyframe(R_Ok_Og: F64, p_Ok_Og: F64, p_O_G: F64) -> tuple[F64, F64]:
    """The antenna at the fix's stamp, in the keyframe's O: ``v = Δp + ΔR p_O_G``.

    The fix is placed at its own stamp by the front-end's delta from the keyframe (paper
    footnote 1; the MSCKF does the same). With ``Δ = Δ̂ Exp(ξ)``:
    ``∂v/∂δθ = -ΔR [p_O_G]×``, ``∂v/∂δρ = ΔR``.

    Args:
        R_Ok_Og: (3, 3) rotation of the keyframe→fix delta.
        p_Ok_Og: (3,) its translation, m.
        p_O_G: (3,) antenna lever arm in O, m.

    Returns:
        ``v`` (3,) m, and ``H_v_D_delta`` (3, 6).
    """
    v = p_Ok_Og + R_Ok_Og @ p_O_G
    H = np.empty((3, 6))
    H[:, :3] = -R_Ok_Og @ _skew(p_O_G)
    H[:, 3:] = R_Ok_Og
    return v, H


@dataclass(frozen=True, eq=False)
class GpsYawError:
    """Error of a GPS fix against the pose of its keyframe and the extrinsic yaw (eq. 6).

    Attributes:
        e: (3,) ``h - z_E``, m.
        p_V_G: (3,) predicted antenna position in V, m.
        H_e_D_pose: (3, 6) w.r.t. the keyframe pose's ``ξ = (δθ, δρ)``.
        H_e_D_yaw: (3, 1) w.r.t. the yaw, m/rad.
        H_e_D_v: (3, 3) w.r.t. the antenna position ``v`` in the keyframe's O (the delta's
            noise enters through ``H_e_D_v @ H_v_D_delta``).
    """

    e: F64
    p_V_G: F64
    H_e_D_pose: F64
    H_e_D_yaw: F64
    H_e_D_v: F64


def gps_yaw_error(
    z_E: F64, R_V_Ok: F64, p_V_Ok: F64, v_Ok_G: F64, yaw: float, R_pr: F64, p_E_V: F64
) -> GpsYawError:
    """GPS antenna in E at the fix's stamp, with the yaw of ``R_E_V`` as a variable.

    ``h = p_E_V + R_E_V(yaw) (p_V_Ok + R_V_Ok v)``, ``R_E_V = Rz(yaw) Ry(pitch) Rx(roll)``
    (eqs. 6-7; pitch, roll and ``p_E_V`` fixed at the initialization). Jacobians of
    ``e = h - z``:

    * ``∂e/∂δθ = -R_E_Ok [v]×``, ``∂e/∂δρ = R_E_Ok`` (eq. 11, GTSAM's pose tangent);
    * ``∂e/∂yaw = e_z × (R_E_V p_V_G)`` (eq. 13: ``Rz'(α) Ry Rx p_V_G``);
    * ``∂e/∂v = R_E_Ok``.

    Args:
        z_E: (3,) the fix in E, m.
        R_V_Ok: (3, 3) attitude of the keyframe in V.
        p_V_Ok: (3,) its position in V, m.
        v_Ok_G: (3,) antenna at the fix's stamp in the keyframe's O
            (:func:`antenna_in_keyframe`), m.
        yaw: extrinsic yaw, rad.
        R_pr: (3, 3) ``Ry(pitch) Rx(roll)`` (:func:`rot_pr`).
        p_E_V: (3,) extrinsic translation, m.

    Returns:
        the :class:`GpsYawError`.
    """
    e, p_V_G, H_pose, H_yaw, R_E_Ok = _gps_yaw(z_E, R_V_Ok, p_V_Ok, v_Ok_G, yaw, R_pr, p_E_V)
    return GpsYawError(e, p_V_G, H_pose, H_yaw, R_E_Ok)


def _gps_yaw(
    z_E: F64, R_V_Ok: F64, p_V_Ok: F64, v: F64, yaw: float, R_pr: F64, p_E_V: F64
) -> tuple[F64, F64, F64, F64, F64]:
    """:func:`gps_yaw_error`'s arithmetic (the custom factor's hot path, no dataclass)."""
    c, s = math.cos(yaw), math.sin(yaw)
    R_E_V = np.array(
        (
            (
                c * R_pr[0, 0] - s * R_pr[1, 0],
                c * R_pr[0, 1] - s * R_pr[1, 1],
                c * R_pr[0, 2] - s * R_pr[1, 2],
            ),
            (
                s * R_pr[0, 0] + c * R_pr[1, 0],
                s * R_pr[0, 1] + c * R_pr[1, 1],
                s * R_pr[0, 2] + c * R_pr[1, 2],
            ),
            (R_pr[2, 0], R_pr[2, 1], R_pr[2, 2]),
        )
    )
    p_V_G = p_V_Ok + R_V_Ok @ v
    q = R_E_V @ p_V_G
    R_E_Ok = R_E_V @ R_V_Ok
    H_pose = np.empty((3, 6))
    H_pose[:, :3] = R_E_Ok @ np.array(
        ((0.0, v[2], -v[1]), (-v[2], 0.0, v[0]), (v[1], -v[0], 0.0))
    )  # -R_E_Ok [v]×
    H_pose[:, 3:] = R_E_Ok
    H_yaw = np.array(((-q[1],), (q[0],), (0.0,)))
    return p_E_V + q - z_E, p_V_G, H_pose, H_yaw, R_E_Ok


def yaw_second_order_cov(R_E_V: F64, p_V_G: F64, sigma_yaw: float) -> F64:
    """Covariance of the GPS model's second-order term in the yaw error.

    ``h(ŷ + δ) = Rz(δ) q`` with ``q = R_E_V p_V_G``: the second-order part is
    ``½ δ² [e_z]×² q = -½ δ² (q_x, q_y, 0)``. With ``δ ~ N(0, σ²)``, ``Var(δ²) = 2σ⁴``, so
    its covariance is ``½ σ⁴ u uᵀ``, ``u = (q_x, q_y, 0)`` (the MSCKF's Gaussian
    second-order term for the 1-DoF yaw). Added to a fix's noise at insertion, it keeps an
    uncertain yaw's linearization error from being taken for information.

    Args:
        R_E_V: (3, 3) current extrinsic rotation.
        p_V_G: (3,) antenna in V, m.
        sigma_yaw: yaw 1-sigma, rad.

    Returns:
        (3, 3) covariance, m².
    """
    q = R_E_V @ p_V_G
    u = np.array([q[0], q[1], 0.0])
    return 0.5 * sigma_yaw**4 * np.outer(u, u)


def yaw_sigma_of_rotation_cov(R_E_V: F64, cov_theta: F64) -> float:
    """1-sigma of the yaw of ``R_E_V = Rz Ry Rx`` from its right-perturbation covariance.

    ``R(ypr + δ) = R Exp(A δ)`` with ``A = [(Ry Rx)ᵀ e_z, Rxᵀ e_y, e_x]``, so
    ``δ = A⁻¹ δθ`` and ``σ_yaw² = (A⁻¹ C A⁻ᵀ)₀₀``.

    Args:
        R_E_V: (3, 3) rotation.
        cov_theta: (3, 3) covariance of ``δθ`` (``R = R̂ Exp(δθ)``), rad².

    Returns:
        the yaw sigma, rad.
    """
    row = _yaw_row(R_E_V)
    return math.sqrt(max(float(row @ cov_theta @ row), 0.0))


def _yaw_row(R_E_V: F64) -> F64:
    """The first row of ``A⁻¹`` (:func:`yaw_sigma_of_rotation_cov`): ``δyaw = row · δθ``."""
    pitch = math.atan2(-R_E_V[2, 0], math.hypot(R_E_V[0, 0], R_E_V[1, 0]))
    roll = math.atan2(R_E_V[2, 1], R_E_V[2, 2])
    R_pr = rot_pr(pitch, roll)
    cr, sr = math.cos(roll), math.sin(roll)
    A = np.column_stack((R_pr.T @ _EZ, [0.0, cr, -sr], [1.0, 0.0, 0.0]))
    return np.asarray(np.linalg.solve(A.T, np.array([1.0, 0.0, 0.0])), dtype=np.float64)


def floor_covariance(S: F64, floor: float) -> F64:
    """``S`` symmetrized, with its eigenvalues clipped from below at ``floor``.

    Guards a zero or singular covariance (identical stamps, a still vehicle, a degenerate
    preintegration) before it becomes a noise model.

    Args:
        S: (n, n) covariance.
        floor: smallest eigenvalue allowed (> 0).

    Returns:
        (n, n) positive-definite covariance.
    """
    S = np.asarray(S, dtype=np.float64)
    S = 0.5 * (S + S.T)
    if not np.all(np.isfinite(S)):
        return np.eye(S.shape[0]) * max(floor, 1.0)
    try:  # all eigenvalues above the floor: keep S as it is
        np.linalg.cholesky(S - floor * np.eye(S.shape[0]))
        return S
    except np.linalg.LinAlgError:
        pass
    w, V = np.linalg.eigh(S)
    if w[0] >= floor:
        return S
    w = np.maximum(w, floor)
    return np.asarray((V * w) @ V.T, dtype=np.float64)


def robust_noise(base: Any, kind: str, k: float) -> Any:
    """``base`` wrapped in a Huber or Cauchy m-estimator (``kind`` ``none`` returns it)."""
    if kind == "none":
        return base
    est = (
        gtsam.noiseModel.mEstimator.Huber.Create(k)
        if kind == "huber"
        else gtsam.noiseModel.mEstimator.Cauchy.Create(k)
    )
    return gtsam.noiseModel.Robust.Create(est, base)


def _ext_value(values: Any, key: int, t: F64, offset: bool) -> tuple[float, F64]:
    """(yaw, p_E_V) from the extrinsic variable: ``(yaw)`` or ``(yaw, δt)`` with
    ``p_E_V = t + δt``."""
    x = values.atVector(key)
    return float(x[0]), (t + x[1:4] if offset else t)


def _ext_jacobian(H_yaw: F64, offset: bool) -> F64:
    """∂e/∂(yaw[, δt]): ``H_yaw`` (3, 1), and ``I₃`` for the offset (it adds to p_E_V)."""
    return np.hstack([H_yaw, np.eye(3)]) if offset else H_yaw


def yaw_translation_cov(R_E_V: F64, covariance: F64) -> F64:
    """(4, 4) covariance of ``(δyaw, δt)`` from an alignment's ``(δθ, δt)`` covariance.

    ``δyaw = a₀ᵀ δθ`` with ``a₀ᵀ`` the first row of ``A⁻¹`` (see
    :func:`yaw_sigma_of_rotation_cov`); the yaw's cross-covariance with ``δt`` is kept (a
    4-DoF fit's yaw and translation errors are strongly correlated: it turns about the
    centroid of the fixes, not about V's origin).
    """
    C = np.asarray(covariance, dtype=np.float64)
    a0 = _yaw_row(np.asarray(R_E_V, dtype=np.float64))
    J = np.zeros((4, 6))
    J[0, :3] = a0
    J[1:, 3:] = np.eye(3)
    out: F64 = J @ C @ J.T
    return 0.5 * (out + out.T)


def _gps_yaw_custom(
    pose_key: int,
    yaw_key: int,
    bias_key: int | None,
    z_E: F64,
    v_Ok_G: F64,
    R_pr: F64,
    p_E_V: F64,
    noise: Any,
    offset: bool,
) -> Any:
    """The ``CustomFactor`` of :func:`gps_yaw_factor` (``bias_key`` None) and of
    :func:`gps_yaw_bias_factor` (the error plus the bias at ``bias_key``, ``∂e/∂b = I``)."""
    z = np.array(z_E, dtype=np.float64)
    v = np.array(v_Ok_G, dtype=np.float64)
    R = np.array(R_pr, dtype=np.float64)
    t = np.array(p_E_V, dtype=np.float64)
    eye = np.eye(3)

    def error(this: Any, values: Any, H: Any) -> F64:
        pose = values.atPose3(pose_key)
        yaw, t_e = _ext_value(values, yaw_key, t, offset)
        e, _, H_pose, H_yaw, _ = _gps_yaw(
            z, pose.rotation().matrix(), pose.translation(), v, yaw, R, t_e
        )
        if H is not None:
            H[0] = H_pose
            H[1] = _ext_jacobian(H_yaw, offset)
            if bias_key is not None:
                H[2] = eye
        if bias_key is None:
            return e
        return e + values.atPoint3(bias_key)

    keys = [pose_key, yaw_key] if bias_key is None else [pose_key, yaw_key, bias_key]
    return gtsam.CustomFactor(noise, keys, error)


def gps_yaw_factor(
    pose_key: int,
    yaw_key: int,
    z_E: F64,
    v_Ok_G: F64,
    R_pr: F64,
    p_E_V: F64,
    noise: Any,
    offset: bool = False,
) -> Any:
    """The GPS fix as a ``CustomFactor`` on (keyframe pose, yaw): :func:`gps_yaw_error`.

    Args:
        pose_key: key of the keyframe's ``Pose3`` (O in V).
        yaw_key: key of the yaw (1-D ``Vector``).
        z_E: (3,) the fix in E, m.
        v_Ok_G: (3,) antenna at the fix's stamp in the keyframe's O, m.
        R_pr: (3, 3) ``Ry(pitch) Rx(roll)`` of ``R_E_V``.
        p_E_V: (3,) extrinsic translation, m.
        noise: the noise model (3-D; robust or not).
        offset: the variable at ``yaw_key`` is ``(yaw, δt)`` (4-D), and the fix's
            ``p_E_V`` is ``p_E_V + δt`` (``carry_p_E_V``); ``∂e/∂δt = I``.

    Returns:
        a ``gtsam.CustomFactor``.
    """
    return _gps_yaw_custom(pose_key, yaw_key, None, z_E, v_Ok_G, R_pr, p_E_V, noise, offset)


def gps_fixed_factor(
    pose_key: int, z_E: F64, v_Ok_G: F64, R_E_V: F64, p_E_V: F64, cov_E: F64, robust: str, k: float
) -> Any:
    """The GPS fix with a constant extrinsic: the built-in ``GPSFactorArm`` in V.

    ``p_V_Ok + R_V_Ok v = R_E_Vᵀ (z_E - p_E_V)``, noise ``R_E_Vᵀ Σ_E R_E_V``: the same
    error as :func:`gps_yaw_error` rotated into V, with no Python in the loop.

    Args:
        pose_key: key of the keyframe's ``Pose3``.
        z_E: (3,) the fix in E, m.
        v_Ok_G: (3,) antenna at the fix's stamp in the keyframe's O (the lever arm), m.
        R_E_V: (3, 3) extrinsic rotation (constant).
        p_E_V: (3,) extrinsic translation, m.
        cov_E: (3, 3) noise of the fix in E (delta noise folded in), m².
        robust: ``none``, ``huber`` or ``cauchy``.
        k: the robust threshold.

    Returns:
        a ``gtsam.GPSFactorArm``.
    """
    z_V = R_E_V.T @ (np.asarray(z_E) - np.asarray(p_E_V))
    cov_V = R_E_V.T @ cov_E @ R_E_V
    noise = robust_noise(gtsam.noiseModel.Gaussian.Covariance(0.5 * (cov_V + cov_V.T)), robust, k)
    return gtsam.GPSFactorArm(pose_key, z_V, np.asarray(v_Ok_G, dtype=np.float64), noise)


# --------------------------------------------------------------------------- GPS bias
def gm_discretization(dt_s: float, sigma: F64, tau_s: float) -> tuple[float, F64]:
    """Exact discretization of a first-order Gauss-Markov process over ``dt_s``.

    ``ḃ = -b/τ + w`` with stationary 1-sigma ``σ`` (per axis):
    ``b(t + dt) = φ b(t) + w_d``, ``φ = e^{-dt/τ}``, ``Var(w_d) = σ² (1 - φ²)``.

    Args:
        dt_s: time step (>= 0), s.
        sigma: (3,) stationary 1-sigma per axis (E, N, U), m.
        tau_s: time constant (> 0), s.

    Returns:
        ``φ`` and the (3,) variances of ``w_d``, m².
    """
    phi = math.exp(-max(float(dt_s), 0.0) / tau_s)
    return phi, np.square(np.asarray(sigma, dtype=np.float64)) * (1.0 - phi * phi)


def gm_bias_factor(key0: int, key1: int, phi: float, var: F64, floor: float = 1e-8) -> Any:
    """The Gauss-Markov step ``b1 = φ b0 + w``, ``w ~ N(0, diag(var))``, as a C++ factor.

    The error ``e = b1 - φ b0`` is linear, so a ``JacobianFactor`` ``[-φ I, I]`` linearized at
    ``b0 = b1 = 0`` inside a ``LinearContainerFactor`` is exact at every value (its error is
    evaluated at ``x ⊖ 0 = x``): no Python in the loop. A plain ``BetweenFactorPoint3`` is
    the special case ``φ = 1`` (a random walk). ``var`` is floored at ``floor`` (``dt = 0``).

    Args:
        key0: key of the earlier bias (``Point3``).
        key1: key of the later bias.
        phi: ``e^{-dt/τ}`` (:func:`gm_discretization`).
        var: (3,) variances of the step's noise, m².
        floor: smallest variance, m².

    Returns:
        a ``gtsam.LinearContainerFactor``.
    """
    v = np.maximum(np.asarray(var, dtype=np.float64), floor)
    jf = gtsam.JacobianFactor(
        key0,
        -float(phi) * np.eye(3),
        key1,
        np.eye(3),
        np.zeros(3),
        gtsam.noiseModel.Diagonal.Variances(v),
    )
    lp = gtsam.Values()
    lp.insertPoint3(key0, np.zeros(3))
    lp.insertPoint3(key1, np.zeros(3))
    return gtsam.LinearContainerFactor(jf, lp)


def gps_yaw_bias_factor(
    pose_key: int,
    yaw_key: int,
    bias_key: int,
    z_E: F64,
    v_Ok_G: F64,
    R_pr: F64,
    p_E_V: F64,
    noise: Any,
    offset: bool = False,
) -> Any:
    """The GPS fix with the yaw and a GPS bias: ``z_E = h(x, yaw) + b`` (``CustomFactor``).

    The error is :func:`gps_yaw_error`'s plus ``b`` (``∂e/∂b = I``).

    Args:
        pose_key: key of the keyframe's ``Pose3``.
        yaw_key: key of the yaw (1-D ``Vector``).
        bias_key: key of the GPS bias ``b_E_G`` (``Point3``, in E) at the fix.
        z_E, v_Ok_G, R_pr, p_E_V, noise, offset: as :func:`gps_yaw_factor`.

    Returns:
        a ``gtsam.CustomFactor`` on (pose, yaw, bias).
    """
    return _gps_yaw_custom(pose_key, yaw_key, bias_key, z_E, v_Ok_G, R_pr, p_E_V, noise, offset)


def gps_fixed_bias_error(
    z_E: F64, R_V_Ok: F64, p_V_Ok: F64, v_Ok_G: F64, R_E_V: F64, p_E_V: F64, b_E: F64
) -> tuple[F64, F64]:
    """Error of a fix with a constant extrinsic and a GPS bias, and its pose Jacobian.

    ``e = p_E_V + R_E_V (p_V_Ok + R_V_Ok v) + b - z_E``; ``∂e/∂δθ = -R_E_Ok [v]×``,
    ``∂e/∂δρ = R_E_Ok``, ``∂e/∂b = I``.

    Returns:
        ``e`` (3,) m and ``H_e_D_pose`` (3, 6).
    """
    R_E_Ok = R_E_V @ R_V_Ok
    e = p_E_V + R_E_V @ (p_V_Ok + R_V_Ok @ v_Ok_G) + b_E - z_E
    H = np.empty((3, 6))
    H[:, :3] = -R_E_Ok @ _skew(v_Ok_G)
    H[:, 3:] = R_E_Ok
    return e, H


def gps_fixed_bias_factor(
    pose_key: int, bias_key: int, z_E: F64, v_Ok_G: F64, R_E_V: F64, p_E_V: F64, noise: Any
) -> Any:
    """The fix with a constant extrinsic and a GPS bias (``gps-vwo-fixed``): ``CustomFactor``.

    :func:`gps_fixed_bias_error` on (pose, bias); the built-in ``GPSFactorArm`` has no bias.
    """
    z = np.array(z_E, dtype=np.float64)
    v = np.array(v_Ok_G, dtype=np.float64)
    R = np.array(R_E_V, dtype=np.float64)
    t = np.array(p_E_V, dtype=np.float64)
    eye = np.eye(3)

    def error(this: Any, values: Any, H: Any) -> F64:
        pose = values.atPose3(pose_key)
        e, H_pose = gps_fixed_bias_error(
            z, pose.rotation().matrix(), pose.translation(), v, R, t, values.atPoint3(bias_key)
        )
        if H is not None:
            H[0] = H_pose
            H[1] = eye
        return e

    return gtsam.CustomFactor(noise, [pose_key, bias_key], error)
