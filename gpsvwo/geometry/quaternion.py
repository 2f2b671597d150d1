"""Hamilton quaternions ``(w, x, y, z)``: from and to rotations, product, exp/log."""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import ArrayLike

from gpsvwo.errors import GeometryError
from gpsvwo.geometry._series import _coef_sinc
from gpsvwo.geometry.checks import FloatArray, _vec, check_rotation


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
