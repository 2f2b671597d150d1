"""The pose both back-ends output: O in E from the estimate in V and the V→E extrinsic, with
the Jacobian of its error (``pose_in_E``)."""

from __future__ import annotations

from typing import Literal

import numpy as np
from numpy.typing import NDArray

from gpsvwo.geometry import skew

F64 = NDArray[np.float64]

__all__ = ["pose_in_E"]


def pose_in_E(
    R_V_O: F64,
    p_V_O: F64,
    R_E_V: F64,
    p_E_V: F64,
    A_ext: F64,
    *,
    position_error: Literal["parent", "body"] = "parent",
    offset: bool = False,
) -> tuple[F64, F64]:
    """Pose of O in E and its Jacobian from the estimator's error state.

    ``T_E_O = T_E_V T_V_O``. The output error is the SE(3) right perturbation
    ``T_E_O = T̂ Exp(ξ)``, ``ξ = (φ, ρ)`` (the :class:`gpsvwo.types.Estimate` convention).
    The inputs are ``x = (δθ, δp, δe[, δt])``:

    * the pose's error: ``R_V_O = R̂ Exp(δθ)`` and ``p_V_O = p̂ + δp`` with ``δp`` in V
      (``position_error="parent"``, the MSCKF's), or ``p_V_O = p̂ + R̂ δp`` (``"body"``,
      GTSAM's ``Pose3`` tangent, the smoother's): ``∂ξ/∂δθ = [I; 0]``,
      ``∂ξ/∂δp = [0; R_V_Oᵀ]`` or ``[0; I]``;
    * the extrinsic's error ``R_E_V(x ⊞ δe) = R_E_V Exp(A δe)`` (``A`` (3, d), d = 0 when
      not estimated; for the 1-DoF yaw ``A = R_E_Vᵀ e_z``: the yaw turns V about E's up
      axis through V's origin): ``T_E_O = T̂ Exp(ξ + Ad(T_V_O⁻¹) [A δe; 0])``, so
      ``∂φ/∂δe = R_V_Oᵀ A`` and ``∂ρ/∂δe = -R_V_Oᵀ [p_V_O]× A``;
    * with ``offset``, the ``p_E_V`` offset ``δt`` in E (the smoother's ``carry_p_E_V``):
      ``∂ξ/∂δt = [0; R_E_Oᵀ]``.

    Args:
        R_V_O: (3, 3) attitude in V.
        p_V_O: (3,) position in V, m.
        R_E_V: (3, 3) extrinsic rotation.
        p_E_V: (3,) extrinsic translation, m.
        A_ext: (3, d) the extrinsic's perturbation axes.
        position_error: how the position error is defined (above).
        offset: ``x`` ends with the offset ``δt`` (3 more columns).

    Returns:
        ``T_E_O`` (4, 4) and ``H_xi_D_x`` (6, 6 + d), or (6, 9 + d) with ``offset``.
    """
    T = np.empty((4, 4))
    T[:3, :3] = R_E_V @ R_V_O
    T[:3, 3] = p_E_V + R_E_V @ p_V_O
    T[3] = (0.0, 0.0, 0.0, 1.0)
    d = A_ext.shape[1]
    J = np.zeros((6, 6 + d + (3 if offset else 0)))
    J[:3, :3] = np.eye(3)
    J[3:, 3:6] = R_V_O.T if position_error == "parent" else np.eye(3)
    if d:
        J[:3, 6 : 6 + d] = R_V_O.T @ A_ext
        J[3:, 6 : 6 + d] = -R_V_O.T @ skew(p_V_O) @ A_ext
    if offset:
        J[3:, 6 + d :] = T[:3, :3].T
    return T, J
