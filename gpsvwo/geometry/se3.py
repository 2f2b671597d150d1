"""SE(3): homogeneous transforms, exp/log, the adjoint, left/right Jacobians, retract/local
(tangent ``ξ = (φ, ρ)``, rotation first, right perturbation ``T = T̂ · Exp(δξ)``)."""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import ArrayLike

from gpsvwo.errors import GeometryError
from gpsvwo.geometry._series import _coef_b, _coef_c, _coef_d
from gpsvwo.geometry.checks import FloatArray, _mat, _pose, _vec
from gpsvwo.geometry.so3 import (
    skew,
    so3_exp,
    so3_left_jacobian,
    so3_left_jacobian_inv,
    so3_log,
    so3_right_jacobian,
    so3_right_jacobian_inv,
)


def make_T(R: ArrayLike, p: ArrayLike) -> FloatArray:
    """Homogeneous transform ``T = [R p; 0 1]``.

    Args:
        R: (3, 3) rotation (not checked).
        p: (3,) translation.

    Returns:
        (4, 4) pose.
    """
    T = np.eye(4)
    T[:3, :3] = _mat(R, 3, "R")
    T[:3, 3] = _vec(p, 3, "p")
    return T


def T_inverse(T: ArrayLike) -> FloatArray:
    """Inverse pose ``T⁻¹ = [Rᵀ, -Rᵀ p; 0 1]``, (4, 4) from (4, 4)."""
    A = _pose(T)
    Rt = A[:3, :3].T
    return make_T(Rt, -Rt @ A[:3, 3])


def T_compose(*Ts: ArrayLike) -> FloatArray:
    """Product ``T_1 · T_2 · … · T_n`` of (4, 4) poses (at least one), (4, 4)."""
    if not Ts:
        raise GeometryError("T_compose needs at least one pose")
    out = _pose(Ts[0], "Ts[0]").copy()
    for i, T in enumerate(Ts[1:], start=1):
        out = out @ _pose(T, f"Ts[{i}]")
    return out


def transform_point(T: ArrayLike, p: ArrayLike) -> FloatArray:
    """Apply a pose to a point: ``T · p = R p + t``.

    Args:
        T: (4, 4) pose ``T_A_B``.
        p: (3,) point in B.

    Returns:
        (3,) point in A.
    """
    A = _pose(T)
    return A[:3, :3] @ _vec(p, 3, "p") + A[:3, 3]


def transform_points(T: ArrayLike, P: ArrayLike) -> FloatArray:
    """Apply a pose to many points: row-wise ``R p_i + t``.

    Args:
        T: (4, 4) pose ``T_A_B``.
        P: (N, 3) points in B.

    Returns:
        (N, 3) points in A.
    """
    A = _pose(T)
    X = np.asarray(P, dtype=np.float64)
    if X.ndim != 2 or X.shape[1] != 3:
        raise GeometryError(f"P must have shape (N, 3), got {X.shape}")
    return np.asarray(X @ A[:3, :3].T + A[:3, 3], dtype=np.float64)


def se3_exp(xi: ArrayLike) -> FloatArray:
    """Exponential map se(3) -> SE(3), tangent ``ξ = (φ, ρ)`` (GTSAM ``Pose3.Expmap``).

    ``Exp(ξ) = [Exp(φ), J_l(φ) ρ; 0, 1]``.

    Args:
        xi: (6,) twist, rotation (rad) first, then translation.

    Returns:
        (4, 4) pose.
    """
    x = _vec(xi, 6, "xi")
    phi = x[:3]
    return make_T(so3_exp(phi), so3_left_jacobian(phi) @ x[3:])


def se3_log(T: ArrayLike) -> FloatArray:
    """Logarithm SE(3) -> se(3), inverse of :func:`se3_exp`.

    ``φ = Log(R)``, ``ρ = J_l⁻¹(φ) p``.

    Args:
        T: (4, 4) pose (rotation checked to 1e-6).

    Returns:
        (6,) ``ξ = (φ, ρ)``.
    """
    A = _pose(T)
    phi = so3_log(A[:3, :3])
    return np.concatenate((phi, so3_left_jacobian_inv(phi) @ A[:3, 3]))


def se3_adjoint(T: ArrayLike) -> FloatArray:
    """Adjoint of a pose in the ``(φ, ρ)`` ordering: ``T Exp(ξ) T⁻¹ = Exp(Ad_T ξ)``.

    ``Ad_T = [[R, 0], [[p]× R, R]]`` (GTSAM ``Pose3.AdjointMap``).

    Args:
        T: (4, 4) pose.

    Returns:
        (6, 6) adjoint.
    """
    A = _pose(T)
    R = A[:3, :3]
    Ad = np.zeros((6, 6))
    Ad[:3, :3] = R
    Ad[3:, 3:] = R
    Ad[3:, :3] = skew(A[:3, 3]) @ R
    return Ad


def _se3_q_right(phi: FloatArray, rho: FloatArray) -> FloatArray:
    """Lower-left block of the SE(3) right Jacobian (GTSAM ComputeQforExpmapDerivative)."""
    theta = math.sqrt(float(phi @ phi))
    W = skew(phi)
    V = skew(rho)
    WV = W @ V
    VW = V @ W
    WVW = WV @ W
    WW = W @ W
    return (
        -0.5 * V
        + _coef_b(theta) * (WV + VW - WVW)
        - _coef_c(theta) * (WW @ V + V @ WW - 3.0 * WVW)
        + _coef_d(theta) * (WVW @ W + W @ WVW)
    )


def se3_right_jacobian(xi: ArrayLike) -> FloatArray:
    """Right Jacobian of SE(3): ``Exp(ξ + δ) ≈ Exp(ξ) Exp(J_r(ξ) δ)``, ordering ``(φ, ρ)``.

    ``J_r(ξ) = [[J_r(φ), 0], [Q_r(φ, ρ), J_r(φ)]]`` with (``W = [φ]×``, ``V = [ρ]×``)
    ``Q_r = -½V + b(θ)(WV + VW - WVW) - c(θ)(W²V + VW² - 3WVW) + d(θ)(WVW² + W²VW)``,
    ``b = (θ - sin θ)/θ³``, ``c = (θ² + 2cos θ - 2)/(2θ⁴)``,
    ``d = (2θ - 3 sin θ + θ cos θ)/(2θ⁵)`` (Barfoot's ``Q_l(-ρ, -φ)``; GTSAM
    ``Pose3::ExpmapDerivative``). Taylor series below 0.1 rad.

    Args:
        xi: (6,) twist ``(φ, ρ)``.

    Returns:
        (6, 6) ``J_r``.
    """
    x = _vec(xi, 6, "xi")
    Jr = so3_right_jacobian(x[:3])
    J = np.zeros((6, 6))
    J[:3, :3] = Jr
    J[3:, 3:] = Jr
    J[3:, :3] = _se3_q_right(x[:3], x[3:])
    return J


def se3_right_jacobian_inv(xi: ArrayLike) -> FloatArray:
    """Inverse right Jacobian of SE(3): ``Log(Exp(ξ) Exp(δ)) ≈ ξ + J_r⁻¹(ξ) δ``.

    ``J_r⁻¹ = [[J_r⁻¹(φ), 0], [-J_r⁻¹(φ) Q_r J_r⁻¹(φ), J_r⁻¹(φ)]]``.

    Args:
        xi: (6,) twist ``(φ, ρ)``.

    Returns:
        (6, 6) ``J_r⁻¹``.
    """
    x = _vec(xi, 6, "xi")
    Ji = so3_right_jacobian_inv(x[:3])
    J = np.zeros((6, 6))
    J[:3, :3] = Ji
    J[3:, 3:] = Ji
    J[3:, :3] = -Ji @ _se3_q_right(x[:3], x[3:]) @ Ji
    return J


def se3_left_jacobian(xi: ArrayLike) -> FloatArray:
    """Left Jacobian of SE(3): ``Exp(ξ + δ) ≈ Exp(J_l(ξ) δ) Exp(ξ)``; ``J_l(ξ) = J_r(-ξ)``.

    Args:
        xi: (6,) twist ``(φ, ρ)``.

    Returns:
        (6, 6) ``J_l``.
    """
    return se3_right_jacobian(-_vec(xi, 6, "xi"))


def se3_left_jacobian_inv(xi: ArrayLike) -> FloatArray:
    """Inverse left Jacobian of SE(3): ``J_l⁻¹(ξ) = J_r⁻¹(-ξ)``, (6, 6) from (6,)."""
    return se3_right_jacobian_inv(-_vec(xi, 6, "xi"))


def se3_retract(T: ArrayLike, xi: ArrayLike) -> FloatArray:
    """Right retraction (boxplus): ``T ⊞ ξ = T · Exp(ξ)``, ``ξ = (φ, ρ)`` (GTSAM ``retract``).

    Args:
        T: (4, 4) pose.
        xi: (6,) local perturbation.

    Returns:
        (4, 4) pose.
    """
    return _pose(T) @ se3_exp(xi)


def se3_local(T1: ArrayLike, T2: ArrayLike) -> FloatArray:
    """Local coordinates (boxminus): ``Log(T1⁻¹ T2)``, so ``T1 ⊞ local = T2``.

    Args:
        T1: (4, 4) base pose.
        T2: (4, 4) pose.

    Returns:
        (6,) ``ξ = (φ, ρ)``.
    """
    return se3_log(T_inverse(T1) @ _pose(T2, "T2"))
