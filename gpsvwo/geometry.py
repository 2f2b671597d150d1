"""SO(3)/SE(3) math in numpy: skew, exp/log, Jacobians, quaternions, yaw-pitch-roll.

Conventions (docs/architecture.md), fixed for the whole project:

- Vectors are float64 ``(3,)``, rotations ``(3, 3)``, poses ``(4, 4)``; shapes are checked at
  every public entry point and a wrong shape raises :class:`gpsvwo.errors.GeometryError`.
- Rotation error state is the right (local) perturbation ``R = R̂ · Exp(δθ)``, the same as
  GTSAM's ``Rot3.retract``. Jacobians returned here are with respect to that ``δθ``.
- The SE(3) tangent is ordered ``ξ = (φ, ρ)``, rotation first, as GTSAM's ``Pose3``:
  ``Exp(ξ) = [Exp(φ), J_l(φ) ρ; 0, 1]`` and ``T = T̂ · Exp(δξ)``.
- Quaternions are Hamilton, stored ``(w, x, y, z)``; ``R(q1 ⊗ q2) = R(q1) R(q2)``.
- Euler angles: ``R_E_V = Rz(yaw) · Ry(pitch) · Rx(roll)`` (paper eq. 7).
- Near zero angle the closed forms switch to Taylor series; ``so3_log`` goes through the
  quaternion (Shepperd's method), which stays accurate up to and at ``π``.

Jacobians are named ``H_<output>_D_<input>``, e.g. ``H_Rp_D_dtheta`` is ``∂(R p)/∂δθ``.
"""

from __future__ import annotations

import math
from typing import TypeAlias

import numpy as np
from numpy.typing import ArrayLike, NDArray

from gpsvwo.errors import GeometryError

FloatArray: TypeAlias = NDArray[np.float64]

__all__ = [
    "FloatArray",
    "skew",
    "vee",
    "is_rotation",
    "check_rotation",
    "project_to_so3",
    "so3_exp",
    "so3_log",
    "so3_right_jacobian",
    "so3_right_jacobian_inv",
    "so3_left_jacobian",
    "so3_left_jacobian_inv",
    "so3_retract",
    "so3_local",
    "rot_x",
    "rot_y",
    "rot_z",
    "d_rot_x",
    "d_rot_y",
    "d_rot_z",
    "rot_from_ypr",
    "ypr_from_rot",
    "d_rot_from_ypr",
    "rotate_point_ypr",
    "quat_from_rot",
    "rot_from_quat",
    "quat_multiply",
    "quat_conjugate",
    "quat_normalize",
    "quat_exp",
    "quat_log",
    "slerp",
    "interpolate_rotation",
    "interpolate_pose",
    "rotate_point",
    "rotate_point_inverse",
    "make_T",
    "T_inverse",
    "T_compose",
    "transform_point",
    "transform_points",
    "se3_exp",
    "se3_log",
    "se3_adjoint",
    "se3_right_jacobian",
    "se3_right_jacobian_inv",
    "se3_left_jacobian",
    "se3_left_jacobian_inv",
    "se3_retract",
    "se3_local",
]

#: Below this angle (rad) the Rodrigues-type coefficients use their Taylor series.
_SMALL_ANGLE = 1e-4
#: Below this angle (rad) the coefficients that cancel badly ((θ - sin θ)/θ³ and friends)
#: use their Taylor series; the series are carried far enough to be exact in float64 here.
_SERIES_ANGLE = 0.1
#: Tolerance of :func:`check_rotation` on ``max |RᵀR - I|``.
_ROTATION_TOL = 1e-6
#: Below this value of ``cos(pitch)`` :func:`ypr_from_rot` treats the rotation as gimbal-locked.
_GIMBAL_TOL = 1e-9

_I3 = np.eye(3)
_LAST_ROW = np.array([0.0, 0.0, 0.0, 1.0])


# --------------------------------------------------------------------------- shape checks
def _vec(v: ArrayLike, n: int, name: str) -> FloatArray:
    arr = np.asarray(v, dtype=np.float64)
    if arr.shape != (n,):
        raise GeometryError(f"{name} must have shape ({n},), got {arr.shape}")
    return arr


def _mat(M: ArrayLike, n: int, name: str) -> FloatArray:
    arr = np.asarray(M, dtype=np.float64)
    if arr.shape != (n, n):
        raise GeometryError(f"{name} must have shape ({n}, {n}), got {arr.shape}")
    return arr


def _pose(T: ArrayLike, name: str = "T") -> FloatArray:
    arr = _mat(T, 4, name)
    if np.max(np.abs(arr[3] - _LAST_ROW)) > 1e-9:
        raise GeometryError(f"{name} must have last row [0, 0, 0, 1], got {arr[3]}")
    return arr


def _det3(R: FloatArray) -> float:
    return float(
        R[0, 0] * (R[1, 1] * R[2, 2] - R[1, 2] * R[2, 1])
        - R[0, 1] * (R[1, 0] * R[2, 2] - R[1, 2] * R[2, 0])
        + R[0, 2] * (R[1, 0] * R[2, 1] - R[1, 1] * R[2, 0])
    )


# --------------------------------------------------------------------------- series coefficients
def _coef_a(theta: float) -> float:
    """(1 - cos θ)/θ², computed as 2 sin²(θ/2)/θ² (no cancellation)."""
    if theta < _SMALL_ANGLE:
        t2 = theta * theta
        return 0.5 - t2 / 24.0 + t2 * t2 / 720.0
    s = math.sin(0.5 * theta)
    return 2.0 * s * s / (theta * theta)


def _coef_sinc(theta: float) -> float:
    """sin θ / θ."""
    if theta < _SMALL_ANGLE:
        t2 = theta * theta
        return 1.0 - t2 / 6.0 + t2 * t2 / 120.0
    return math.sin(theta) / theta


def _coef_b(theta: float) -> float:
    """(θ - sin θ)/θ³."""
    if theta < _SERIES_ANGLE:
        t2 = theta * theta
        return 1.0 / 6.0 + t2 * (
            -1.0 / 120.0 + t2 * (1.0 / 5040.0 + t2 * (-1.0 / 362880.0 + t2 / 39916800.0))
        )
    return (theta - math.sin(theta)) / theta**3


def _coef_c(theta: float) -> float:
    """(θ² + 2 cos θ - 2)/(2 θ⁴) = (1/2 - (1 - cos θ)/θ²)/θ²."""
    if theta < _SERIES_ANGLE:
        t2 = theta * theta
        return 1.0 / 24.0 + t2 * (
            -1.0 / 720.0 + t2 * (1.0 / 40320.0 + t2 * (-1.0 / 3628800.0 + t2 / 479001600.0))
        )
    return (0.5 - _coef_a(theta)) / (theta * theta)


#: Taylor coefficients of (2θ - 3 sin θ + θ cos θ)/(2 θ⁵) in powers of θ²:
#: (-1)^k (k - 1)/(2k + 1)! for k = 2, 3, ...
_COEF_D_SERIES = tuple((-1) ** k * (k - 1) / math.factorial(2 * k + 1) for k in range(2, 9))


def _coef_d(theta: float) -> float:
    """(2θ - 3 sin θ + θ cos θ)/(2 θ⁵)."""
    if theta < 0.5:  # the closed form cancels worst here; the series reaches further
        t2 = theta * theta
        out = 0.0
        for k in _COEF_D_SERIES[::-1]:  # Horner in θ²
            out = out * t2 + k
        return out
    return (2.0 * theta - 3.0 * math.sin(theta) + theta * math.cos(theta)) / (2.0 * theta**5)


def _coef_e(theta: float) -> float:
    """1/θ² - (1 + cos θ)/(2 θ sin θ) = 1/θ² - cot(θ/2)/(2θ)."""
    if theta < _SERIES_ANGLE:
        t2 = theta * theta
        return 1.0 / 12.0 + t2 * (
            1.0 / 720.0 + t2 * (1.0 / 30240.0 + t2 * (1.0 / 1209600.0 + t2 / 47900160.0))
        )
    half = 0.5 * theta
    return 1.0 / (theta * theta) - math.cos(half) / (math.sin(half) * 2.0 * theta)


# --------------------------------------------------------------------------- so(3) basics
def skew(v: ArrayLike) -> FloatArray:
    """Skew-symmetric (cross-product) matrix: ``skew(v) @ u = v × u``.

    Args:
        v: (3,) vector.

    Returns:
        (3, 3) ``[v]× = [[0, -v_z, v_y], [v_z, 0, -v_x], [-v_y, v_x, 0]]``.
    """
    x, y, z = _vec(v, 3, "v")
    return np.array([[0.0, -z, y], [z, 0.0, -x], [-y, x, 0.0]])


def vee(W: ArrayLike) -> FloatArray:
    """Inverse of :func:`skew`: the vector of the antisymmetric part of ``W``.

    Args:
        W: (3, 3) matrix (normally skew-symmetric).

    Returns:
        (3,) ``w`` with ``[w]× = (W - Wᵀ)/2``.
    """
    M = _mat(W, 3, "W")
    return 0.5 * np.array([M[2, 1] - M[1, 2], M[0, 2] - M[2, 0], M[1, 0] - M[0, 1]])


def is_rotation(R: ArrayLike, tol: float = _ROTATION_TOL) -> bool:
    """Whether ``R`` is a (3, 3) rotation: ``max |RᵀR - I| <= tol`` and ``det R > 0``.

    Args:
        R: array of any shape (False unless (3, 3) and finite).
        tol: tolerance on the orthonormality error.
    """
    M = np.asarray(R, dtype=np.float64)
    if M.shape != (3, 3) or not np.all(np.isfinite(M)):
        return False
    return bool(np.max(np.abs(M.T @ M - _I3)) <= tol and _det3(M) > 0.0)


def check_rotation(R: ArrayLike, name: str = "R", tol: float = _ROTATION_TOL) -> FloatArray:
    """Return ``R`` as a float64 (3, 3) array, or raise GeometryError if it is no rotation.

    Args:
        R: (3, 3) candidate rotation.
        name: name used in the error message.
        tol: tolerance on ``max |RᵀR - I|``.

    Returns:
        (3, 3) float64 ``R``.

    Raises:
        GeometryError: wrong shape, non-finite, not orthonormal within ``tol`` or ``det <= 0``.
    """
    M = _mat(R, 3, name)
    if not is_rotation(M, tol):
        err = np.max(np.abs(M.T @ M - _I3)) if np.all(np.isfinite(M)) else float("nan")
        raise GeometryError(
            f"{name} is not a rotation: max|RᵀR - I| = {err:.3g}, det = {_det3(M):.6g}"
        )
    return M


def project_to_so3(M: ArrayLike) -> FloatArray:
    """Closest rotation to ``M`` in the Frobenius norm (SVD, det forced to +1).

    ``M = U S Vᵀ  ->  R = U diag(1, 1, det(U Vᵀ)) Vᵀ``.

    Args:
        M: (3, 3) matrix.

    Returns:
        (3, 3) rotation.
    """
    A = _mat(M, 3, "M")
    if not np.all(np.isfinite(A)):
        raise GeometryError("M must be finite")
    U, _, Vt = np.linalg.svd(A)
    d = 1.0 if np.linalg.det(U @ Vt) > 0.0 else -1.0
    return np.asarray((U * np.array([1.0, 1.0, d])) @ Vt, dtype=np.float64)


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


# --------------------------------------------------------------------------- yaw-pitch-roll
def rot_from_ypr(yaw: float, pitch: float, roll: float) -> FloatArray:
    """Rotation from Euler angles: ``R = Rz(yaw) · Ry(pitch) · Rx(roll)`` (paper eq. 7).

    Args:
        yaw, pitch, roll: angles, rad.

    Returns:
        (3, 3) rotation (e.g. ``R_E_V``).
    """
    return rot_z(yaw) @ rot_y(pitch) @ rot_x(roll)


def ypr_from_rot(R: ArrayLike) -> tuple[float, float, float]:
    """Euler angles of ``R = Rz(yaw) · Ry(pitch) · Rx(roll)``.

    ``pitch = atan2(-R₂₀, √(R₀₀² + R₁₀²)) ∈ [-π/2, π/2]``, ``yaw = atan2(R₁₀, R₀₀)``,
    ``roll = atan2(R₂₁, R₂₂)``, yaw and roll in ``(-π, π]``.

    Gimbal lock (``cos(pitch) < 1e-9``, pitch = ±π/2): only ``yaw ∓ roll`` is defined. Then
    ``roll = 0`` and ``yaw = atan2(-R₀₁, R₁₁)``, so ``rot_from_ypr(*ypr_from_rot(R)) == R``
    still holds.

    Args:
        R: (3, 3) rotation (checked to 1e-6).

    Returns:
        ``(yaw, pitch, roll)`` in rad.
    """
    M = check_rotation(R)
    cp = math.hypot(M[0, 0], M[1, 0])
    pitch = math.atan2(-M[2, 0], cp)
    if cp < _GIMBAL_TOL:
        return math.atan2(-M[0, 1], M[1, 1]), pitch, 0.0
    return math.atan2(M[1, 0], M[0, 0]), pitch, math.atan2(M[2, 1], M[2, 2])


def d_rot_from_ypr(
    yaw: float, pitch: float, roll: float
) -> tuple[FloatArray, FloatArray, FloatArray]:
    """Partial derivatives of ``R = Rz(yaw) Ry(pitch) Rx(roll)`` with respect to each angle.

    ``∂R/∂yaw = Rz' Ry Rx``, ``∂R/∂pitch = Rz Ry' Rx``, ``∂R/∂roll = Rz Ry Rx'``.

    Args:
        yaw, pitch, roll: angles, rad.

    Returns:
        ``(dR_D_yaw, dR_D_pitch, dR_D_roll)``, each (3, 3).
    """
    Rz, Ry, Rx = rot_z(yaw), rot_y(pitch), rot_x(roll)
    return d_rot_z(yaw) @ Ry @ Rx, Rz @ d_rot_y(pitch) @ Rx, Rz @ Ry @ d_rot_x(roll)


def rotate_point_ypr(
    yaw: float, pitch: float, roll: float, v: ArrayLike
) -> tuple[FloatArray, FloatArray]:
    """Rotate ``v`` by ``Rz(yaw) Ry(pitch) Rx(roll)`` and differentiate by the three angles.

    Column 0 is the 1-DoF (active yaw) extrinsic Jacobian of paper eq. 13:
    ``∂(R v)/∂α = [[-sin α, -cos α, 0], [cos α, -sin α, 0], [0, 0, 0]] Ry(β) Rx(γ) v``;
    columns 1 and 2 serve pitch or roll as the active DoF.

    Args:
        yaw, pitch, roll: angles, rad.
        v: (3,) vector (e.g. ``p_V_G``).

    Returns:
        ``(R v, J_Rv_D_ypr)``: (3,) rotated vector and (3, 3) Jacobian with columns
        ``(∂/∂yaw, ∂/∂pitch, ∂/∂roll)``.
    """
    x = _vec(v, 3, "v")
    Rz, Ry, Rx = rot_z(yaw), rot_y(pitch), rot_x(roll)
    Rx_v = Rx @ x
    RyRx_v = Ry @ Rx_v
    J_Rv_D_ypr = np.column_stack(
        (d_rot_z(yaw) @ RyRx_v, Rz @ (d_rot_y(pitch) @ Rx_v), Rz @ (Ry @ (d_rot_x(roll) @ x)))
    )
    return Rz @ RyRx_v, J_Rv_D_ypr


# --------------------------------------------------------------------------- quaternions
def _canonical(q: FloatArray) -> FloatArray:
    """Sign so that w > 0, or (w == 0) the first non-zero of x, y, z is > 0."""
    for c in q:
        if c != 0.0:
            return q if c > 0.0 else -q
    return q


def _quat_from_rot_unchecked(R: FloatArray) -> FloatArray:
    r00, r11, r22 = R[0, 0], R[1, 1], R[2, 2]
    tr = r00 + r11 + r22
    if tr >= r00 and tr >= r11 and tr >= r22:
        s = 2.0 * math.sqrt(max(1.0 + tr, 0.0))
        q = np.array(
            [0.25 * s, (R[2, 1] - R[1, 2]) / s, (R[0, 2] - R[2, 0]) / s, (R[1, 0] - R[0, 1]) / s]
        )
    elif r00 >= r11 and r00 >= r22:
        s = 2.0 * math.sqrt(max(1.0 + r00 - r11 - r22, 0.0))
        q = np.array(
            [(R[2, 1] - R[1, 2]) / s, 0.25 * s, (R[0, 1] + R[1, 0]) / s, (R[0, 2] + R[2, 0]) / s]
        )
    elif r11 >= r22:
        s = 2.0 * math.sqrt(max(1.0 + r11 - r00 - r22, 0.0))
        q = np.array(
            [(R[0, 2] - R[2, 0]) / s, (R[0, 1] + R[1, 0]) / s, 0.25 * s, (R[1, 2] + R[2, 1]) / s]
        )
    else:
        s = 2.0 * math.sqrt(max(1.0 + r22 - r00 - r11, 0.0))
        q = np.array(
            [(R[1, 0] - R[0, 1]) / s, (R[0, 2] + R[2, 0]) / s, (R[1, 2] + R[2, 1]) / s, 0.25 * s]
        )
    return _canonical(q / math.sqrt(float(q @ q)))


def quat_from_rot(R: ArrayLike) -> FloatArray:
    """Unit Hamilton quaternion of a rotation (Shepperd's method), canonical sign.

    Canonical: ``w >= 0``; for ``w == 0`` (θ = π) the first non-zero of ``x, y, z`` is > 0.

    Args:
        R: (3, 3) rotation (checked to 1e-6).

    Returns:
        (4,) ``q = (w, x, y, z)`` with ``R(q) = R``.
    """
    return _quat_from_rot_unchecked(check_rotation(R))


def quat_normalize(q: ArrayLike) -> FloatArray:
    """Unit quaternion ``q/|q|`` (sign kept).

    Args:
        q: (4,) quaternion ``(w, x, y, z)``.

    Returns:
        (4,) unit quaternion.

    Raises:
        GeometryError: ``|q|`` is zero (< 1e-12) or not finite.
    """
    x = _vec(q, 4, "q")
    n = math.sqrt(float(x @ x))
    if not (n > 1e-12 and math.isfinite(n)):
        raise GeometryError(f"quaternion has zero or non-finite norm: {x}")
    return x / n


def rot_from_quat(q: ArrayLike) -> FloatArray:
    """Rotation matrix of a Hamilton quaternion (normalized first).

    ``R = [[1-2(y²+z²), 2(xy-wz), 2(xz+wy)], [2(xy+wz), 1-2(x²+z²), 2(yz-wx)],
    [2(xz-wy), 2(yz+wx), 1-2(x²+y²)]]``.

    Args:
        q: (4,) ``(w, x, y, z)``, any non-zero norm.

    Returns:
        (3, 3) rotation.

    Raises:
        GeometryError: zero-norm quaternion.
    """
    w, x, y, z = quat_normalize(q)
    return np.array(
        [
            [1.0 - 2.0 * (y * y + z * z), 2.0 * (x * y - w * z), 2.0 * (x * z + w * y)],
            [2.0 * (x * y + w * z), 1.0 - 2.0 * (x * x + z * z), 2.0 * (y * z - w * x)],
            [2.0 * (x * z - w * y), 2.0 * (y * z + w * x), 1.0 - 2.0 * (x * x + y * y)],
        ]
    )


def quat_multiply(q1: ArrayLike, q2: ArrayLike) -> FloatArray:
    """Hamilton product ``q1 ⊗ q2``, so that ``R(q1 ⊗ q2) = R(q1) R(q2)``.

    ``(w1 w2 - v1·v2,  w1 v2 + w2 v1 + v1 × v2)``.

    Args:
        q1, q2: (4,) ``(w, x, y, z)``.

    Returns:
        (4,) product (not renormalized).
    """
    w1, x1, y1, z1 = _vec(q1, 4, "q1")
    w2, x2, y2, z2 = _vec(q2, 4, "q2")
    return np.array(
        [
            w1 * w2 - x1 * x2 - y1 * y2 - z1 * z2,
            w1 * x2 + x1 * w2 + y1 * z2 - z1 * y2,
            w1 * y2 - x1 * z2 + y1 * w2 + z1 * x2,
            w1 * z2 + x1 * y2 - y1 * x2 + z1 * w2,
        ]
    )


def quat_conjugate(q: ArrayLike) -> FloatArray:
    """Conjugate ``q* = (w, -x, -y, -z)`` (the inverse of a unit quaternion), (4,)."""
    x = _vec(q, 4, "q")
    return np.array([x[0], -x[1], -x[2], -x[3]])


def quat_exp(phi: ArrayLike) -> FloatArray:
    """Unit quaternion of a rotation vector: ``q = (cos(θ/2), sin(θ/2) φ/θ)``.

    Args:
        phi: (3,) rotation vector, rad.

    Returns:
        (4,) ``(w, x, y, z)`` with ``R(q) = Exp(φ)`` (not sign-canonicalized).
    """
    p = _vec(phi, 3, "phi")
    theta = math.sqrt(float(p @ p))
    half = 0.5 * theta
    # sin(θ/2)/θ = ½ sinc(θ/2)
    k = 0.5 * _coef_sinc(half)
    return np.array([math.cos(half), k * p[0], k * p[1], k * p[2]])


def quat_log(q: ArrayLike) -> FloatArray:
    """Rotation vector of a quaternion (normalized first), on the shortest arc, ``|φ| <= π``.

    ``φ = 2 atan2(|v|, |w|) sign(w) v/|v|``; series ``(2/w)(1 - |v|²/(3w²)) v`` for tiny |v|.

    Args:
        q: (4,) ``(w, x, y, z)``, non-zero.

    Returns:
        (3,) rotation vector, rad, with ``Exp(φ) = R(q)``.
    """
    u = quat_normalize(q)
    if u[0] < 0.0:
        u = -u
    w = float(u[0])
    v = u[1:]
    n = math.sqrt(float(v @ v))
    if n < 1e-8:
        k = (2.0 / w) * (1.0 - n * n / (3.0 * w * w))
    else:
        k = 2.0 * math.atan2(n, w) / n
    return np.asarray(k * v, dtype=np.float64)


def slerp(q0: ArrayLike, q1: ArrayLike, alpha: float) -> FloatArray:
    """Spherical linear interpolation on the shortest path.

    ``q(α) = q0 ⊗ exp(α · log(q0* ⊗ q1))``, with ``q1`` sign-flipped if ``q0·q1 < 0``.

    Args:
        q0, q1: (4,) quaternions ``(w, x, y, z)`` (normalized here).
        alpha: interpolation parameter; 0 -> q0, 1 -> ±q1 (values outside [0, 1]
            extrapolate).

    Returns:
        (4,) unit quaternion.
    """
    a = quat_normalize(q0)
    b = quat_normalize(q1)
    if float(a @ b) < 0.0:
        b = -b
    dq = quat_multiply(quat_conjugate(a), b)
    return quat_normalize(quat_multiply(a, quat_exp(alpha * quat_log(dq))))


def interpolate_rotation(R0: ArrayLike, R1: ArrayLike, alpha: float) -> FloatArray:
    """SO(3) geodesic: ``R(α) = R0 · Exp(α · Log(R0ᵀ R1))``.

    Args:
        R0, R1: (3, 3) rotations.
        alpha: 0 -> R0, 1 -> R1; outside [0, 1] extrapolates.

    Returns:
        (3, 3) rotation. For a relative angle of exactly π the direction is arbitrary.
    """
    A = _mat(R0, 3, "R0")
    return A @ so3_exp(alpha * so3_local(A, R1))


def interpolate_pose(T0: ArrayLike, T1: ArrayLike, alpha: float) -> FloatArray:
    """Pose between two stamped poses (used to match ground truth by stamp).

    Rotation on the SO(3) geodesic, position linear (not the SE(3) screw motion, which
    would bend the path):
    ``R(α) = R0 Exp(α Log(R0ᵀ R1))``, ``p(α) = (1 - α) p0 + α p1``.
    For stamps ``t0 <= t <= t1`` use ``α = (t - t0)/(t1 - t0)``.

    Args:
        T0, T1: (4, 4) poses.
        alpha: 0 -> T0, 1 -> T1; outside [0, 1] extrapolates.

    Returns:
        (4, 4) pose.
    """
    A = _pose(T0, "T0")
    B = _pose(T1, "T1")
    T = np.eye(4)
    T[:3, :3] = interpolate_rotation(A[:3, :3], B[:3, :3], alpha)
    T[:3, 3] = (1.0 - alpha) * A[:3, 3] + alpha * B[:3, 3]
    return T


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


# --------------------------------------------------------------------------- SE(3)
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
