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

The code lives in one module per part (:mod:`~gpsvwo.geometry.so3`, ``se3``, ``quaternion``,
``euler``, ``interpolation``, ``checks``); import the names from ``gpsvwo.geometry``, whose
``__all__`` lists them.
"""

from __future__ import annotations

from gpsvwo.geometry.checks import FloatArray, check_rotation, is_rotation, project_to_so3
from gpsvwo.geometry.euler import d_rot_from_ypr, rot_from_ypr, rotate_point_ypr, ypr_from_rot
from gpsvwo.geometry.interpolation import interpolate_pose, interpolate_rotation, slerp
from gpsvwo.geometry.quaternion import (
    quat_conjugate,
    quat_exp,
    quat_from_rot,
    quat_log,
    quat_multiply,
    quat_normalize,
    rot_from_quat,
)
from gpsvwo.geometry.se3 import (
    T_compose,
    T_inverse,
    make_T,
    se3_adjoint,
    se3_exp,
    se3_left_jacobian,
    se3_left_jacobian_inv,
    se3_local,
    se3_log,
    se3_retract,
    se3_right_jacobian,
    se3_right_jacobian_inv,
    transform_point,
    transform_points,
)
from gpsvwo.geometry.so3 import (
    d_rot_x,
    d_rot_y,
    d_rot_z,
    rot_x,
    rot_y,
    rot_z,
    rotate_point,
    rotate_point_inverse,
    skew,
    so3_exp,
    so3_left_jacobian,
    so3_left_jacobian_inv,
    so3_local,
    so3_log,
    so3_retract,
    so3_right_jacobian,
    so3_right_jacobian_inv,
    vee,
)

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
