"""SO(3): skew, exp/log, left/right Jacobians, retract/local, elementary rotations, rotated
points (right perturbation ``R = R̂ · Exp(δθ)``)."""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import ArrayLike

from gpsvwo.errors import GeometryError
from gpsvwo.geometry._series import _coef_a, _coef_b, _coef_e, _coef_sinc
from gpsvwo.geometry.checks import _I3, FloatArray, _mat, _vec, check_rotation
from gpsvwo.geometry.quaternion import _quat_from_rot_unchecked, quat_log


def skew(v: ArrayLike) -> FloatArray:
    """Skew-symmetric (cross-product) matrix: ``skew(v) @ u = v × u``; also of many vectors.

    Args:
        v: (3,) vector, or (..., 3) vectors.

    Returns:
        (3, 3) ``[v]× = [[0, -v_z, v_y], [v_z, 0, -v_x], [-v_y, v_x, 0]]``, or (..., 3, 3):
        one matrix per vector.

    Raises:
        GeometryError: the last axis is not of length 3.
    """
    a = np.asarray(v, dtype=np.float64)
    if a.ndim == 1:
        x, y, z = _vec(a, 3, "v")
        return np.array([[0.0, -z, y], [z, 0.0, -x], [-y, x, 0.0]])
    if a.ndim == 0 or a.shape[-1] != 3:
        raise GeometryError(f"v must have shape (3,) or (..., 3), got {a.shape}")
    S = np.zeros(a.shape + (3,))
    S[..., 0, 1] = -a[..., 2]
    S[..., 0, 2] = a[..., 1]
    S[..., 1, 0] = a[..., 2]
    S[..., 1, 2] = -a[..., 0]
    S[..., 2, 0] = -a[..., 1]
    S[..., 2, 1] = a[..., 0]
    return S


def vee(W: ArrayLike) -> FloatArray:
    """Inverse of :func:`skew`: the vector of the antisymmetric part of ``W``.

    Args:
        W: (3, 3) matrix (normally skew-symmetric).

    Returns:
        (3,) ``w`` with ``[w]× = (W - Wᵀ)/2``.
    """
    M = _mat(W, 3, "W")
    return 0.5 * np.array([M[2, 1] - M[1, 2], M[0, 2] - M[2, 0], M[1, 0] - M[0, 1]])


def so3_exp(phi: ArrayLike) -> FloatArray:
    """Exponential map so(3) -> SO(3) (Rodrigues).

    ``Exp(φ) = I + (sin θ/θ) [φ]× + ((1 - cos θ)/θ²) [φ]ײ``, ``θ = |φ|``; Taylor series
    below 1e-4 rad.

    Args:
        phi: (3,) rotation vector, rad.

    Returns:
        (3, 3) rotation.
    """
    p = _vec(phi, 3, "phi")
    theta = math.sqrt(float(p @ p))
    W = skew(p)
    return _I3 + _coef_sinc(theta) * W + _coef_a(theta) * (W @ W)


def so3_log(R: ArrayLike) -> FloatArray:
    """Logarithm SO(3) -> so(3), the inverse of :func:`so3_exp`, with ``|φ| <= π``.

    Computed through the unit quaternion ``q = (w, v)`` (Shepperd's method, ``w >= 0``):
    ``φ = 2 atan2(|v|, w) v/|v|``, with the series ``φ = (2/w)(1 - |v|²/(3w²)) v`` for tiny
    ``|v|``. This stays accurate near and at ``θ = π`` (where the trace formula fails); at
    exactly ``π`` either of the two equivalent vectors ``±π a`` may be returned.

    Args:
        R: (3, 3) rotation (checked to 1e-6).

    Returns:
        (3,) rotation vector, rad.
    """
    q = _quat_from_rot_unchecked(check_rotation(R))
    return quat_log(q)


def so3_right_jacobian(phi: ArrayLike) -> FloatArray:
    """Right Jacobian of SO(3): ``Exp(φ + δ) ≈ Exp(φ) Exp(J_r(φ) δ)``.

    ``J_r(φ) = I - ((1 - cos θ)/θ²) [φ]× + ((θ - sin θ)/θ³) [φ]ײ`` (GTSAM's
    ``Rot3::ExpmapDerivative``); Taylor series near 0.

    Args:
        phi: (3,) rotation vector, rad.

    Returns:
        (3, 3) ``J_r``.
    """
    p = _vec(phi, 3, "phi")
    theta = math.sqrt(float(p @ p))
    W = skew(p)
    return _I3 - _coef_a(theta) * W + _coef_b(theta) * (W @ W)


def so3_right_jacobian_inv(phi: ArrayLike) -> FloatArray:
    """Inverse right Jacobian: ``Log(Exp(φ) Exp(δ)) ≈ φ + J_r⁻¹(φ) δ``.

    ``J_r⁻¹(φ) = I + ½ [φ]× + (1/θ² - (1 + cos θ)/(2 θ sin θ)) [φ]ײ``; valid for
    ``θ < 2π`` (singular at 2π), Taylor series near 0.

    Args:
        phi: (3,) rotation vector, rad.

    Returns:
        (3, 3) ``J_r⁻¹``.
    """
    p = _vec(phi, 3, "phi")
    theta = math.sqrt(float(p @ p))
    W = skew(p)
    return _I3 + 0.5 * W + _coef_e(theta) * (W @ W)


def so3_left_jacobian(phi: ArrayLike) -> FloatArray:
    """Left Jacobian of SO(3): ``Exp(φ + δ) ≈ Exp(J_l(φ) δ) Exp(φ)``.

    ``J_l(φ) = J_r(-φ) = J_r(φ)ᵀ = I + ((1 - cos θ)/θ²) [φ]× + ((θ - sin θ)/θ³) [φ]ײ``.
    It is also the ``V`` matrix of :func:`se3_exp`.

    Args:
        phi: (3,) rotation vector, rad.

    Returns:
        (3, 3) ``J_l``.
    """
    return so3_right_jacobian(-_vec(phi, 3, "phi"))


def so3_left_jacobian_inv(phi: ArrayLike) -> FloatArray:
    """Inverse left Jacobian: ``J_l⁻¹(φ) = J_r⁻¹(-φ) = I - ½ [φ]× + e(θ) [φ]ײ``.

    ``e(θ) = 1/θ² - (1 + cos θ)/(2 θ sin θ)``.

    Args:
        phi: (3,) rotation vector, rad.

    Returns:
        (3, 3) ``J_l⁻¹``.
    """
    return so3_right_jacobian_inv(-_vec(phi, 3, "phi"))


def so3_retract(R: ArrayLike, dtheta: ArrayLike) -> FloatArray:
    """Right retraction (boxplus): ``R ⊞ δθ = R · Exp(δθ)``.

    Args:
        R: (3, 3) rotation.
        dtheta: (3,) local perturbation, rad.

    Returns:
        (3, 3) rotation.
    """
    return _mat(R, 3, "R") @ so3_exp(dtheta)


def so3_local(R1: ArrayLike, R2: ArrayLike) -> FloatArray:
    """Local coordinates (boxminus): ``R2 ⊟ R1 = Log(R1ᵀ R2)``, so ``R1 ⊞ local = R2``.

    Args:
        R1: (3, 3) base rotation.
        R2: (3, 3) rotation.

    Returns:
        (3,) rotation vector, rad.
    """
    return so3_log(_mat(R1, 3, "R1").T @ _mat(R2, 3, "R2"))


# --------------------------------------------------------------------------- elementary rotations
def rot_x(a: float) -> FloatArray:
    """Rotation about x by ``a`` rad: ``[[1, 0, 0], [0, c, -s], [0, s, c]]``."""
    c, s = math.cos(a), math.sin(a)
    return np.array([[1.0, 0.0, 0.0], [0.0, c, -s], [0.0, s, c]])


def rot_y(a: float) -> FloatArray:
    """Rotation about y by ``a`` rad: ``[[c, 0, s], [0, 1, 0], [-s, 0, c]]``."""
    c, s = math.cos(a), math.sin(a)
    return np.array([[c, 0.0, s], [0.0, 1.0, 0.0], [-s, 0.0, c]])


def rot_z(a: float) -> FloatArray:
    """Rotation about z by ``a`` rad: ``[[c, -s, 0], [s, c, 0], [0, 0, 1]]`` (paper eq. 7)."""
    c, s = math.cos(a), math.sin(a)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def d_rot_x(a: float) -> FloatArray:
    """Derivative ``dRx/da = Rx(a) [e_x]× = [[0, 0, 0], [0, -s, -c], [0, c, -s]]``, (3, 3)."""
    c, s = math.cos(a), math.sin(a)
    return np.array([[0.0, 0.0, 0.0], [0.0, -s, -c], [0.0, c, -s]])


def d_rot_y(a: float) -> FloatArray:
    """Derivative ``dRy/da = Ry(a) [e_y]× = [[-s, 0, c], [0, 0, 0], [-c, 0, -s]]``, (3, 3)."""
    c, s = math.cos(a), math.sin(a)
    return np.array([[-s, 0.0, c], [0.0, 0.0, 0.0], [-c, 0.0, -s]])


def d_rot_z(a: float) -> FloatArray:
    """Derivative ``dRz/da = Rz(a) [e_z]× = [[-s, -c, 0], [c, -s, 0], [0, 0, 0]]`` (eq. 13)."""
    c, s = math.cos(a), math.sin(a)
    return np.array([[-s, -c, 0.0], [c, -s, 0.0], [0.0, 0.0, 0.0]])


# --------------------------------------------------------------------------- rotated points
def rotate_point(R: ArrayLike, p: ArrayLike) -> tuple[FloatArray, FloatArray, FloatArray]:
    """Rotate a point and differentiate under the right perturbation ``R = R̂ Exp(δθ)``.

    ``R Exp(δθ) p ≈ R p - R [p]× δθ``.

    Args:
        R: (3, 3) rotation.
        p: (3,) point.

    Returns:
        ``(R p, H_Rp_D_dtheta, H_Rp_D_p)``: (3,), (3, 3) ``-R [p]×``, (3, 3) ``R``.
    """
    M = _mat(R, 3, "R")
    x = _vec(p, 3, "p")
    return M @ x, -M @ skew(x), M.copy()


def rotate_point_inverse(R: ArrayLike, p: ArrayLike) -> tuple[FloatArray, FloatArray, FloatArray]:
    """Rotate a point by ``Rᵀ`` and differentiate under ``R = R̂ Exp(δθ)``.

    ``(R Exp(δθ))ᵀ p = Exp(-δθ) Rᵀ p ≈ Rᵀ p + [Rᵀ p]× δθ``.

    Args:
        R: (3, 3) rotation.
        p: (3,) point.

    Returns:
        ``(Rᵀ p, H_Rtp_D_dtheta, H_Rtp_D_p)``: (3,), (3, 3) ``[Rᵀ p]×``, (3, 3) ``Rᵀ``.
    """
    M = _mat(R, 3, "R")
    x = _vec(p, 3, "p")
    y = M.T @ x
    return y, skew(y), M.T.copy()
