"""Yaw-pitch-roll: ``R_E_V = Rz(yaw) · Ry(pitch) · Rx(roll)`` (paper eq. 7) and its derivatives."""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import ArrayLike

from gpsvwo.geometry.checks import FloatArray, _vec, check_rotation
from gpsvwo.geometry.so3 import d_rot_x, d_rot_y, d_rot_z, rot_x, rot_y, rot_z

#: Below this value of ``cos(pitch)`` :func:`ypr_from_rot` treats the rotation as gimbal-locked.
_GIMBAL_TOL = 1e-9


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
