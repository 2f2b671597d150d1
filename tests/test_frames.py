"""The pose both back-ends output in E (gpsvwo.backends.common.frames.pose_in_E) and its
Jacobian, against central differences, in both back-ends' error conventions."""

from __future__ import annotations

import numpy as np
import pytest

from gpsvwo.backends.base import ExtrinsicParam
from gpsvwo.backends.common.frames import pose_in_E
from gpsvwo.backends.msckf.state import ExtrinsicState
from gpsvwo.geometry import rot_from_ypr, se3_local, se3_retract, so3_exp
from gpsvwo.testing import assert_close_ulps, numerical_jacobian


def T_of(R: np.ndarray, p: np.ndarray) -> np.ndarray:
    T = np.eye(4)
    T[:3, :3], T[:3, 3] = R, p
    return T


def parent_retract(T: np.ndarray, d: np.ndarray) -> np.ndarray:
    """The MSCKF's pose retraction: R Exp(δθ), p + δp (δp in V)."""
    return T_of(T[:3, :3] @ so3_exp(d[:3]), T[:3, 3] + d[3:])


def test_pose_is_T_E_V_T_V_O(seeded_rng):
    rng = seeded_rng
    R, p = so3_exp(rng.normal(size=3)), rng.normal(size=3) * 30.0
    R_E_V, p_E_V = rot_from_ypr(0.8, 0.03, -0.02), rng.normal(size=3)
    T, J = pose_in_E(R, p, R_E_V, p_E_V, np.zeros((3, 0)))
    assert_close_ulps(T, T_of(R_E_V, p_E_V) @ T_of(R, p))
    assert J.shape == (6, 6)


@pytest.mark.parametrize("param", list(ExtrinsicParam))
def test_jacobian_in_the_msckf_convention(seeded_rng, param):
    """Pose error (δθ, δp in V), extrinsic error on ExtrinsicState's axes (1 or 3 dims)."""
    rng = seeded_rng
    R, p = so3_exp(rng.normal(size=3)), rng.normal(size=3) * 30.0
    ext = ExtrinsicState.from_ypr(np.array([1.0, 0.1, -0.2]), rng.normal(size=3), param, True)
    T, J = pose_in_E(R, p, ext.R_E_V, ext.p_E_V, ext.axes())
    assert J.shape == (6, 6 + ext.dim)

    def f(x: np.ndarray) -> np.ndarray:
        e = ext.copy()
        e.retract(x[6:])
        Tn = parent_retract(T_of(R, p), x[:6])
        return pose_in_E(Tn[:3, :3], Tn[:3, 3], e.R_E_V, e.p_E_V, e.axes())[0]

    J_num = numerical_jacobian(f, np.zeros(6 + ext.dim), local=se3_local)
    np.testing.assert_allclose(J, J_num, atol=1e-6)


@pytest.mark.parametrize("offset", [False, True])
def test_jacobian_in_the_smoother_convention(seeded_rng, offset):
    """Pose error on GTSAM's Pose3 tangent, the additive yaw (axis R_E_Vᵀ e_z), and the
    p_E_V offset δt in E."""
    rng = seeded_rng
    R, p = so3_exp(rng.normal(size=3)), rng.normal(size=3) * 30.0
    yaw, pitch, roll = 0.8, 0.03, -0.02
    p_E_V = rng.normal(size=3)
    R_E_V = rot_from_ypr(yaw, pitch, roll)
    T, J = pose_in_E(R, p, R_E_V, p_E_V, R_E_V[2:3].T, position_error="body", offset=offset)
    assert J.shape == (6, 10 if offset else 7)
    Jp = numerical_jacobian(
        lambda X: pose_in_E(X[:3, :3], X[:3, 3], R_E_V, p_E_V, R_E_V[2:3].T, position_error="body")[
            0
        ],
        T_of(R, p),
        retract=se3_retract,
        local=se3_local,
    )
    Jy = numerical_jacobian(
        lambda y: pose_in_E(R, p, rot_from_ypr(y, pitch, roll), p_E_V, np.zeros((3, 0)))[0],
        yaw,
        local=se3_local,
    )
    np.testing.assert_allclose(J[:, :6], Jp, atol=1e-6)
    np.testing.assert_allclose(J[:, 6:7], Jy, atol=1e-6)
    if offset:
        Jt = numerical_jacobian(
            lambda d: pose_in_E(R, p, R_E_V, p_E_V + d, np.zeros((3, 0)))[0],
            np.zeros(3),
            local=se3_local,
        )
        np.testing.assert_allclose(J[:, 7:], Jt, atol=1e-6)
    # the two conventions differ in the position column only: δp (in V) = R δρ
    _, J_parent = pose_in_E(R, p, R_E_V, p_E_V, R_E_V[2:3].T, offset=offset)
    assert_close_ulps(J_parent[:, 3:6] @ R, J[:, 3:6])
    assert_close_ulps(np.delete(J_parent, np.s_[3:6], axis=1), np.delete(J, np.s_[3:6], axis=1))
