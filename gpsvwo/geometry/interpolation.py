"""Interpolation of rotations and poses: slerp, the SO(3) geodesic, poses between stamps."""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike

from gpsvwo.geometry.checks import FloatArray, _mat, _pose
from gpsvwo.geometry.quaternion import (
    quat_conjugate,
    quat_exp,
    quat_log,
    quat_multiply,
    quat_normalize,
)
from gpsvwo.geometry.so3 import so3_exp, so3_local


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
