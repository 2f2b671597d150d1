"""Property suite for gpsvwo.geometry: SO(3), SE(3), quaternions, Euler angles, Jacobians."""

from __future__ import annotations

import functools
import itertools
import math
from collections.abc import Callable

import numpy as np
import pytest
import scipy.linalg
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.spatial.transform import Rotation, Slerp

from gpsvwo import geometry as g
from gpsvwo.errors import GeometryError
from gpsvwo.testing import assert_close_ulps as assert_ulps
from gpsvwo.testing import numerical_jacobian, ulp_tolerance

SEED = 20240611
ANGLES = [0.0, 1e-9, 1.0, math.pi - 1e-6]
AXES = [
    np.array([1.0, 0.0, 0.0]),
    np.array([0.0, 1.0, 0.0]),
    np.array([0.0, 0.0, 1.0]),
    np.array([1.0, 2.0, 3.0]) / math.sqrt(14.0),
    np.array([-0.3, 0.8, -0.52]) / np.linalg.norm([-0.3, 0.8, -0.52]),
]
PHIS = [a * ax for a, ax in itertools.product(ANGLES, AXES)]
PHI_IDS = [f"th={a:.3g}-ax{i}" for a, i in itertools.product(ANGLES, range(len(AXES)))]
# Jacobians are also checked across the Taylor-series switch points.
JAC_ANGLES = [*ANGLES, 1e-4 * (1 + 1e-9), 0.1 * (1 - 1e-9), 0.1 * (1 + 1e-9), 0.5, 2.5]
JAC_PHIS = [a * ax for a, ax in itertools.product(JAC_ANGLES, AXES[2:])]
JAC_IDS = [f"th={a:.3g}-ax{i}" for a, i in itertools.product(JAC_ANGLES, range(2, len(AXES)))]

# absolute tolerances only: numpy's default rtol=1e-7 would swamp the atol values below
assert_close = functools.partial(np.testing.assert_allclose, rtol=0.0)

fast = settings(max_examples=60, derandomize=True, deadline=None)
angle = st.floats(-math.pi, math.pi, allow_nan=False)


@pytest.fixture
def rng() -> np.random.Generator:
    return np.random.default_rng(SEED)


def random_rotation(rng: np.random.Generator) -> np.ndarray:
    return Rotation.random(rng=rng).as_matrix()


def random_pose(rng: np.random.Generator) -> np.ndarray:
    return g.make_T(random_rotation(rng), rng.normal(scale=5.0, size=3))


def assert_rotation(R: np.ndarray, tol: float = 1e-12) -> None:
    assert R.shape == (3, 3)
    assert_close(R.T @ R, np.eye(3), atol=tol)
    assert np.linalg.det(R) == pytest.approx(1.0, abs=tol)


def so3_local_left(R1: np.ndarray, R2: np.ndarray) -> np.ndarray:
    return g.so3_log(R2 @ R1.T)


def se3_local_left(T1: np.ndarray, T2: np.ndarray) -> np.ndarray:
    return g.se3_log(T2 @ g.T_inverse(T1))


# --------------------------------------------------------------------------- skew / vee
def test_skew_is_cross_product_and_vee_inverts(rng: np.random.Generator) -> None:
    v, u = rng.normal(size=(2, 3))
    W = g.skew(v)
    assert_ulps(W @ u, np.cross(v, u), scale=np.outer(v, u))
    np.testing.assert_array_equal(W, -W.T)
    np.testing.assert_array_equal(g.vee(W), v)
    M = rng.normal(size=(3, 3))
    assert_ulps(g.skew(g.vee(M)), 0.5 * (M - M.T), scale=M)


def test_skew_of_many_vectors_is_the_skew_of_each(rng: np.random.Generator) -> None:
    V = rng.normal(size=(2, 5, 3))
    S = g.skew(V)
    assert S.shape == (2, 5, 3, 3)
    for i, j in np.ndindex(2, 5):
        np.testing.assert_array_equal(S[i, j], g.skew(V[i, j]))   # the same matrix, bit for bit
    assert g.skew(np.zeros((0, 3))).shape == (0, 3, 3)


@pytest.mark.parametrize(
    ("fn", "arg"),
    [
        (g.skew, np.zeros(4)),
        (g.skew, np.zeros((3, 1))),
        (g.skew, np.float64(1.0)),
        (g.vee, np.zeros((3, 4))),
        (g.so3_exp, np.zeros((1, 3))),
        (g.so3_log, np.eye(4)),
        (g.se3_exp, np.zeros(3)),
        (g.se3_log, np.eye(3)),
        (g.T_inverse, np.eye(3)),
        (g.rot_from_quat, np.zeros(3)),
        (g.quat_from_rot, np.eye(4)),
        (g.se3_adjoint, np.ones((4, 4))),  # bad last row
    ],
)
def test_bad_shapes_raise_geometry_error(
    fn: Callable[[np.ndarray], object], arg: np.ndarray
) -> None:
    with pytest.raises(GeometryError):
        fn(arg)


def test_non_rotations_and_zero_quaternion_raise() -> None:
    reflection = np.diag([1.0, 1.0, -1.0])
    for fn in (g.so3_log, g.quat_from_rot, g.ypr_from_rot, g.check_rotation):
        with pytest.raises(GeometryError):
            fn(reflection)
        with pytest.raises(GeometryError):
            fn(2.0 * np.eye(3))
    assert not g.is_rotation(reflection)
    assert not g.is_rotation(np.full((3, 3), np.nan))
    assert g.is_rotation(np.eye(3))
    with pytest.raises(GeometryError):
        g.rot_from_quat(np.zeros(4))
    with pytest.raises(GeometryError):
        g.quat_normalize([0.0, 0.0, 1e-300, 0.0])
    with pytest.raises(GeometryError):
        g.T_compose()


# --------------------------------------------------------------------------- SO(3) exp / log
@pytest.mark.parametrize("phi", PHIS, ids=PHI_IDS)
def test_so3_exp_matches_scipy_and_expm(phi: np.ndarray) -> None:
    R = g.so3_exp(phi)
    assert_rotation(R)
    assert_ulps(R, Rotation.from_rotvec(phi).as_matrix())
    assert_ulps(R, scipy.linalg.expm(g.skew(phi)), ulps=512)  # Padé + squaring


@pytest.mark.parametrize("phi", PHIS, ids=PHI_IDS)
def test_so3_log_of_exp_is_identity(phi: np.ndarray) -> None:
    out = g.so3_log(g.so3_exp(phi))
    np.testing.assert_allclose(out, phi, rtol=1e-9, atol=ulp_tolerance(phi))


@pytest.mark.parametrize("phi", PHIS, ids=PHI_IDS)
def test_so3_retract_local_roundtrip(phi: np.ndarray, rng: np.random.Generator) -> None:
    R1 = random_rotation(rng)
    R2 = g.so3_retract(R1, phi)
    assert_rotation(R2)
    np.testing.assert_allclose(g.so3_local(R1, R2), phi, rtol=1e-9, atol=ulp_tolerance(R1))
    assert_ulps(g.so3_retract(R1, g.so3_local(R1, R2)), R2)
    np.testing.assert_array_equal(g.so3_local(R1, R1), np.zeros(3))


def test_so3_identity() -> None:
    np.testing.assert_array_equal(g.so3_exp(np.zeros(3)), np.eye(3))
    np.testing.assert_array_equal(g.so3_log(np.eye(3)), np.zeros(3))


def test_so3_exp_of_log_random_and_at_pi(rng: np.random.Generator) -> None:
    rots = [random_rotation(rng) for _ in range(50)]
    rots += [g.so3_exp(math.pi * ax) for ax in AXES]  # exactly pi: log is ±pi*axis
    rots += [g.rot_x(math.pi), g.rot_y(-math.pi), g.rot_z(math.pi)]
    for R in rots:
        phi = g.so3_log(R)
        assert np.linalg.norm(phi) <= math.pi + 1e-12
        assert_ulps(g.so3_exp(phi), R)
    for R in rots[:50]:
        assert_close(g.so3_log(R), Rotation.from_matrix(R).as_rotvec(), atol=1e-12)


def test_so3_log_accurate_near_pi(rng: np.random.Generator) -> None:
    for _ in range(20):
        ax = rng.normal(size=3)
        ax /= np.linalg.norm(ax)
        for eps in (1e-6, 1e-9, 1e-12):
            phi = (math.pi - eps) * ax
            assert_ulps(g.so3_log(g.so3_exp(phi)), phi, ulps=256)


def test_so3_exp_log_over_all_magnitudes() -> None:
    ax = AXES[4]
    for theta in np.geomspace(1e-12, math.pi - 1e-9, 60):
        phi = theta * ax
        R = g.so3_exp(phi)
        # entries of order theta: elementwise relative, plus ulps of theta for the zeros
        np.testing.assert_allclose(R, Rotation.from_rotvec(phi).as_matrix(),
                                   rtol=ulp_tolerance(1.0), atol=ulp_tolerance(theta))
        assert_ulps(g.so3_log(R), phi)
        assert_close(
            g.se3_log(g.se3_exp(np.append(phi, [3.0, -1.0, 2.0]))),
            np.append(phi, [3.0, -1.0, 2.0]),
            atol=1e-13,
        )


# --------------------------------------------------------------------------- SO(3) Jacobians
@pytest.mark.parametrize("phi", JAC_PHIS, ids=JAC_IDS)
def test_so3_right_jacobian_numerical(phi: np.ndarray) -> None:
    # Exp(phi + d) ≈ Exp(phi) Exp(Jr d)
    H_num = numerical_jacobian(g.so3_exp, phi, local=g.so3_local)
    assert_close(g.so3_right_jacobian(phi), H_num, atol=1e-8)


@pytest.mark.parametrize("phi", JAC_PHIS, ids=JAC_IDS)
def test_so3_left_jacobian_numerical(phi: np.ndarray) -> None:
    # Exp(phi + d) ≈ Exp(Jl d) Exp(phi)
    H_num = numerical_jacobian(g.so3_exp, phi, local=so3_local_left)
    Jl = g.so3_left_jacobian(phi)
    assert_close(Jl, H_num, atol=1e-8)
    assert_ulps(Jl, g.so3_right_jacobian(phi).T)
    assert_ulps(Jl, g.so3_exp(phi) @ g.so3_right_jacobian(phi))


@pytest.mark.parametrize("phi", JAC_PHIS, ids=JAC_IDS)
def test_so3_inverse_jacobians(phi: np.ndarray) -> None:
    Jr, Jl = g.so3_right_jacobian(phi), g.so3_left_jacobian(phi)
    Jr_inv, Jl_inv = g.so3_right_jacobian_inv(phi), g.so3_left_jacobian_inv(phi)
    assert_ulps(Jr @ Jr_inv, np.eye(3), scale=Jr_inv, ulps=256)
    assert_ulps(Jr_inv @ Jr, np.eye(3), scale=Jr_inv, ulps=256)
    assert_ulps(Jl @ Jl_inv, np.eye(3), scale=Jl_inv, ulps=256)
    # Log(Exp(phi) Exp(d)) ≈ phi + Jr⁻¹ d; small step near pi so the log does not wrap.
    R = g.so3_exp(phi)
    eps = 1e-9 if np.linalg.norm(phi) > 3.0 else 1e-6
    H_num = numerical_jacobian(lambda d: g.so3_log(R @ g.so3_exp(d)), np.zeros(3), eps=eps)
    assert_close(g.so3_right_jacobian_inv(phi), H_num, atol=1e-5 if eps < 1e-6 else 1e-8)


def test_jacobians_continuous_across_series_switch() -> None:
    ax = AXES[3]
    for th in (1e-4, 0.1, 0.5):
        lo, hi = th * (1 - 1e-12) * ax, th * (1 + 1e-12) * ax
        xi_lo = np.concatenate((lo, [1.0, -2.0, 3.0]))
        xi_hi = np.concatenate((hi, [1.0, -2.0, 3.0]))
        for fn, a, b in [
            (g.so3_exp, lo, hi),
            (g.so3_right_jacobian, lo, hi),
            (g.so3_right_jacobian_inv, lo, hi),
            (g.se3_right_jacobian, xi_lo, xi_hi),
            (g.se3_right_jacobian_inv, xi_lo, xi_hi),
        ]:
            assert_close(fn(a), fn(b), atol=1e-12, err_msg=f"{fn.__name__} {th}")


# --------------------------------------------------------------------------- rotated points
@pytest.mark.parametrize("phi", PHIS[::3], ids=PHI_IDS[::3])
def test_rotate_point_jacobians(phi: np.ndarray, rng: np.random.Generator) -> None:
    R = g.so3_exp(phi) @ random_rotation(rng)
    p = rng.normal(scale=3.0, size=3)
    Rp, H_Rp_D_dtheta, H_Rp_D_p = g.rotate_point(R, p)
    assert_ulps(Rp, R @ p, scale=p)
    num_theta = numerical_jacobian(lambda X: X @ p, R, retract=g.so3_retract)
    num_p = numerical_jacobian(lambda x: R @ x, p)
    assert_close(H_Rp_D_dtheta, num_theta, atol=1e-8)
    assert_close(H_Rp_D_p, num_p, atol=1e-8)

    Rtp, H_Rtp_D_dtheta, H_Rtp_D_p = g.rotate_point_inverse(R, p)
    assert_ulps(Rtp, R.T @ p, scale=p)
    num_theta = numerical_jacobian(lambda X: X.T @ p, R, retract=g.so3_retract)
    num_p = numerical_jacobian(lambda x: R.T @ x, p)
    assert_close(H_Rtp_D_dtheta, num_theta, atol=1e-8)
    assert_close(H_Rtp_D_p, num_p, atol=1e-8)


# --------------------------------------------------------------------------- elementary rotations
def flat_rot(rot: Callable[[float], np.ndarray], t: float) -> np.ndarray:
    return rot(t).ravel()


@pytest.mark.parametrize("a", [*ANGLES, -2.0, 3.0])
def test_elementary_rotations_and_derivatives(a: float) -> None:
    for i, (rot, d_rot) in enumerate(
        [(g.rot_x, g.d_rot_x), (g.rot_y, g.d_rot_y), (g.rot_z, g.d_rot_z)]
    ):
        e = np.eye(3)[i]
        assert_ulps(rot(a), g.so3_exp(a * e))
        assert_ulps(rot(a), Rotation.from_rotvec(a * e).as_matrix())
        num = numerical_jacobian(functools.partial(flat_rot, rot), a).reshape(3, 3)
        assert_close(d_rot(a), num, atol=1e-9)
        assert_ulps(d_rot(a), rot(a) @ g.skew(e), scale=1.0)


# --------------------------------------------------------------------------- yaw-pitch-roll
@fast
@given(yaw=angle, pitch=st.floats(-1.55, 1.55), roll=angle)
def test_ypr_matches_exp_composition_and_scipy(yaw: float, pitch: float, roll: float) -> None:
    R = g.rot_from_ypr(yaw, pitch, roll)
    ez, ey, ex = np.eye(3)[2], np.eye(3)[1], np.eye(3)[0]
    composed = g.so3_exp(yaw * ez) @ g.so3_exp(pitch * ey) @ g.so3_exp(roll * ex)
    assert_ulps(R, composed)
    scipy_R = Rotation.from_euler("ZYX", [yaw, pitch, roll]).as_matrix()
    assert_ulps(R, scipy_R)
    y2, p2, r2 = g.ypr_from_rot(R)
    # angles in (-pi, pi]: compare modulo 2 pi
    for a, b in ((yaw, y2), (pitch, p2), (roll, r2)):
        assert abs(math.remainder(a - b, 2 * math.pi)) < 1e-9
    assert_ulps(g.rot_from_ypr(y2, p2, r2), R)


@pytest.mark.parametrize("pitch", [math.pi / 2, -math.pi / 2, math.pi / 2 - 1e-12])
def test_ypr_gimbal_lock(pitch: float) -> None:
    R = g.rot_from_ypr(0.7, pitch, -0.4)
    yaw, p, roll = g.ypr_from_rot(R)
    assert p == pytest.approx(pitch, abs=1e-6)
    if abs(math.cos(pitch)) < 1e-9:
        assert roll == 0.0
    assert_close(g.rot_from_ypr(yaw, p, roll), R, atol=1e-9)


@pytest.mark.parametrize(("yaw", "pitch", "roll"), [(0.3, -0.2, 0.1), (-2.9, 1.2, 3.0), (0, 0, 0)])
def test_ypr_jacobians(yaw: float, pitch: float, roll: float, rng: np.random.Generator) -> None:
    v = rng.normal(scale=2.0, size=3)
    Rv, J_Rv_D_ypr = g.rotate_point_ypr(yaw, pitch, roll, v)
    assert_ulps(Rv, g.rot_from_ypr(yaw, pitch, roll) @ v, scale=v)
    num = numerical_jacobian(lambda a: g.rot_from_ypr(*a) @ v, np.array([yaw, pitch, roll]))
    assert_close(J_Rv_D_ypr, num, atol=1e-9)
    # paper eq. (13), written out literally
    s, c = math.sin(yaw), math.cos(yaw)
    eq13 = np.array([[-s, -c, 0], [c, -s, 0], [0, 0, 0]]) @ g.rot_y(pitch) @ g.rot_x(roll) @ v
    assert_ulps(J_Rv_D_ypr[:, 0], eq13, scale=v)
    dR = g.d_rot_from_ypr(yaw, pitch, roll)
    for k in range(3):
        assert_ulps(dR[k] @ v, J_Rv_D_ypr[:, k], scale=v)


# --------------------------------------------------------------------------- quaternions
def scipy_quat_wxyz(R: np.ndarray) -> np.ndarray:
    return Rotation.from_matrix(R).as_quat(canonical=True, scalar_first=True)


@pytest.mark.parametrize("phi", PHIS, ids=PHI_IDS)
def test_quaternion_round_trip(phi: np.ndarray) -> None:
    R = g.so3_exp(phi)
    q = g.quat_from_rot(R)
    assert q[0] >= 0.0
    assert np.linalg.norm(q) == pytest.approx(1.0, abs=ulp_tolerance(1.0))
    assert_ulps(q, scipy_quat_wxyz(R))
    assert_ulps(g.rot_from_quat(q), R)
    assert_ulps(g.quat_exp(phi), q)  # w >= 0 since |phi| < pi
    np.testing.assert_allclose(g.quat_log(q), phi, rtol=1e-9, atol=ulp_tolerance(phi))
    assert_ulps(g.quat_from_rot(g.rot_from_quat(-3.0 * q)), q)


def test_quaternion_at_pi_is_canonical() -> None:
    # exactly w == 0: the first non-zero vector component is made positive
    np.testing.assert_array_equal(g.quat_from_rot(np.diag([-1.0, -1.0, 1.0])), [0, 0, 0, 1])
    np.testing.assert_array_equal(g.quat_from_rot(np.diag([-1.0, 1.0, -1.0])), [0, 0, 1, 0])
    for ax in AXES:
        q = g.quat_from_rot(g.so3_exp(math.pi * ax))
        assert 0.0 <= q[0] < 1e-15  # w is round-off here; only its sign is fixed
        assert_ulps(g.rot_from_quat(q), g.so3_exp(math.pi * ax))


def test_quaternion_algebra(rng: np.random.Generator) -> None:
    for _ in range(20):
        R1, R2 = random_rotation(rng), random_rotation(rng)
        q1, q2 = g.quat_from_rot(R1), g.quat_from_rot(R2)
        assert_ulps(g.rot_from_quat(g.quat_multiply(q1, q2)), R1 @ R2)
        assert_ulps(g.rot_from_quat(g.quat_conjugate(q1)), R1.T)
        assert_ulps(g.quat_multiply(q1, g.quat_conjugate(q1)), [1.0, 0, 0, 0])
        sp = Rotation.from_quat(q1, scalar_first=True) * Rotation.from_quat(q2, scalar_first=True)
        prod = g.quat_multiply(q1, q2)
        assert_ulps(prod * np.sign(prod[0]), sp.as_quat(canonical=True, scalar_first=True))
        q = rng.normal(size=4)
        assert_ulps(g.quat_normalize(q), q / np.linalg.norm(q))
        assert_ulps(g.rot_from_quat(q), g.rot_from_quat(q / 7.0))


def test_slerp(rng: np.random.Generator) -> None:
    for _ in range(10):
        R0, R1 = random_rotation(rng), random_rotation(rng)
        q0, q1 = g.quat_from_rot(R0), g.quat_from_rot(R1)
        assert_ulps(g.slerp(q0, q1, 0.0), q0)
        end = g.slerp(q0, q1, 1.0)
        assert_ulps(end * np.sign(end @ q1), q1)
        ref = Slerp([0.0, 1.0], Rotation.from_matrix(np.stack([R0, R1])))
        for alpha in (0.25, 0.5, 0.9):
            q = g.slerp(q0, q1, alpha)
            assert_ulps(g.rot_from_quat(q), ref(alpha).as_matrix(), ulps=512)
            # shortest path: the sign of either end does not matter
            q_neg = g.slerp(q0, -q1, alpha)
            assert_ulps(g.rot_from_quat(q_neg), g.rot_from_quat(q))
            assert_ulps(g.rot_from_quat(q), g.interpolate_rotation(R0, R1, alpha), ulps=512)
    q = g.quat_from_rot(g.rot_z(0.3))
    assert_ulps(g.slerp(q, q, 0.5), q)


# --------------------------------------------------------------------------- projection
def test_project_to_so3(rng: np.random.Generator) -> None:
    R = random_rotation(rng)
    noisy = R + 1e-3 * rng.normal(size=(3, 3))
    P = g.project_to_so3(noisy)
    assert_rotation(P)
    # the polar factor is the closest orthogonal matrix; here it is a proper rotation
    U, _ = scipy.linalg.polar(noisy)
    assert_ulps(P, U, ulps=256)  # two SVD-based algorithms
    assert_ulps(g.project_to_so3(R), R)
    assert_rotation(g.project_to_so3(np.diag([1.0, 1.0, -1.0])))
    for _ in range(10):
        assert_rotation(g.project_to_so3(rng.normal(size=(3, 3))))


# --------------------------------------------------------------------------- SE(3)
def test_pose_algebra(rng: np.random.Generator) -> None:
    A, B, C = random_pose(rng), random_pose(rng), random_pose(rng)
    assert_ulps(g.T_compose(A, g.T_inverse(A)), np.eye(4), scale=A)
    assert_ulps(g.T_inverse(A), np.linalg.inv(A), ulps=256)  # LU
    assert_close(g.T_compose(A, B, C), A @ B @ C, atol=1e-12)
    assert_close(g.T_compose(A), A)
    p = rng.normal(size=3)
    assert_ulps(g.transform_point(A, p), (A @ np.append(p, 1.0))[:3], scale=(A, p))
    P = rng.normal(size=(5, 3))
    expected = np.stack([g.transform_point(A, x) for x in P])
    assert_ulps(g.transform_points(A, P), expected, scale=(A, P))
    T = g.make_T(A[:3, :3], A[:3, 3])
    np.testing.assert_array_equal(T, A)


def twist_hat(xi: np.ndarray) -> np.ndarray:
    X = np.zeros((4, 4))
    X[:3, :3] = g.skew(xi[:3])
    X[:3, 3] = xi[3:]
    return X


@pytest.mark.parametrize("phi", PHIS, ids=PHI_IDS)
def test_se3_exp_log(phi: np.ndarray, rng: np.random.Generator) -> None:
    xi = np.concatenate((phi, rng.normal(scale=2.0, size=3)))
    T = g.se3_exp(xi)
    assert_rotation(T[:3, :3])
    assert_close(T, scipy.linalg.expm(twist_hat(xi)), atol=1e-12)
    assert_close(g.se3_log(T), xi, rtol=1e-9, atol=1e-12)
    T0 = random_pose(rng)
    T1 = g.se3_retract(T0, xi)
    assert_close(g.se3_local(T0, T1), xi, rtol=1e-9, atol=1e-11)
    assert_close(g.se3_retract(T0, g.se3_local(T0, T1)), T1, atol=1e-12)


def test_se3_identity_and_exp_of_log(rng: np.random.Generator) -> None:
    np.testing.assert_array_equal(g.se3_exp(np.zeros(6)), np.eye(4))
    np.testing.assert_array_equal(g.se3_log(np.eye(4)), np.zeros(6))
    for _ in range(20):
        T = random_pose(rng)
        assert_close(g.se3_exp(g.se3_log(T)), T, atol=1e-12)
        assert_ulps(g.se3_local(T, T), np.zeros(6), scale=T)


@pytest.mark.parametrize("phi", PHIS[::2], ids=PHI_IDS[::2])
def test_se3_adjoint(phi: np.ndarray, rng: np.random.Generator) -> None:
    T = random_pose(rng)
    xi = np.concatenate((phi, rng.normal(size=3)))
    lhs = T @ g.se3_exp(xi) @ g.T_inverse(T)
    assert_close(lhs, g.se3_exp(g.se3_adjoint(T) @ xi), atol=1e-12)
    # the adjoint of a product is the product of adjoints, and of the inverse the inverse
    T2 = random_pose(rng)
    assert_close(g.se3_adjoint(T @ T2), g.se3_adjoint(T) @ g.se3_adjoint(T2), atol=1e-12)
    assert_close(g.se3_adjoint(g.T_inverse(T)) @ g.se3_adjoint(T), np.eye(6), atol=1e-12)


@pytest.mark.parametrize("phi", JAC_PHIS, ids=JAC_IDS)
def test_se3_jacobians_numerical(phi: np.ndarray, rng: np.random.Generator) -> None:
    xi = np.concatenate((phi, rng.normal(scale=2.0, size=3)))
    # Exp(xi + d) ≈ Exp(xi) Exp(Jr d)  and  ≈ Exp(Jl d) Exp(xi)
    H_num_r = numerical_jacobian(g.se3_exp, xi, local=g.se3_local)
    H_num_l = numerical_jacobian(g.se3_exp, xi, local=se3_local_left)
    Jr, Jl = g.se3_right_jacobian(xi), g.se3_left_jacobian(xi)
    assert_close(Jr, H_num_r, atol=1e-7)
    assert_close(Jl, H_num_l, atol=1e-7)
    assert_close(Jr @ g.se3_right_jacobian_inv(xi), np.eye(6), atol=1e-12)
    assert_close(Jl @ g.se3_left_jacobian_inv(xi), np.eye(6), atol=1e-12)
    # Jl = Ad_{Exp(xi)} Jr
    assert_close(Jl, g.se3_adjoint(g.se3_exp(xi)) @ Jr, atol=1e-12)


# --------------------------------------------------------------------------- interpolation
def test_interpolate_pose(rng: np.random.Generator) -> None:
    for _ in range(10):
        T0, T1 = random_pose(rng), random_pose(rng)
        assert_ulps(g.interpolate_pose(T0, T1, 0.0), T0)
        assert_ulps(g.interpolate_pose(T0, T1, 1.0), T1, scale=T0)
        Tm = g.interpolate_pose(T0, T1, 0.5)
        assert_rotation(Tm[:3, :3])
        assert_ulps(Tm[:3, 3], 0.5 * (T0[:3, 3] + T1[:3, 3]), scale=(T0, T1))
        # the midpoint is equidistant on the geodesic
        d0 = g.so3_local(T0[:3, :3], Tm[:3, :3])
        d1 = g.so3_local(Tm[:3, :3], T1[:3, :3])
        assert_ulps(d0, d1, scale=1.0, ulps=512)  # two logs of products
        ref = Slerp([0.0, 1.0], Rotation.from_matrix(np.stack([T0[:3, :3], T1[:3, :3]])))
        alpha = float(rng.uniform())
        Ta = g.interpolate_pose(T0, T1, alpha)
        assert_ulps(Ta[:3, :3], ref(alpha).as_matrix(), ulps=512)
        np.testing.assert_array_equal(Ta[3], [0.0, 0.0, 0.0, 1.0])


# --------------------------------------------------------------------------- the helper itself
def test_numerical_jacobian_helper(rng: np.random.Generator) -> None:
    A = rng.normal(size=(4, 3))
    assert_close(numerical_jacobian(lambda x: A @ x, rng.normal(size=3)), A, atol=1e-9)
    assert numerical_jacobian(lambda a: a * a, 3.0).shape == (1, 1)
    assert numerical_jacobian(lambda a: a * a, 3.0)[0, 0] == pytest.approx(6.0, abs=1e-8)
    T = random_pose(rng)
    assert numerical_jacobian(lambda X: X[:3, 3], T, retract=g.se3_retract).shape == (3, 6)
    with pytest.raises(ValueError, match="dim"):
        numerical_jacobian(lambda x: x, np.zeros(2), retract=lambda x, d: x + d)


def test_ulp_tolerance_follows_the_magnitude() -> None:
    eps = np.finfo(np.float64).eps
    assert ulp_tolerance(1.0) == 64 * eps
    assert ulp_tolerance(np.array([1e6, -3e6]), 2.0) == 64 * eps * 3e6
    assert ulp_tolerance(np.zeros(3)) == 0.0            # exact zeros carry no rounding
    # a zero by cancellation passes only with the inputs as its scale
    T = g.make_T(g.rot_z(0.3), np.array([1e4, -2e4, 5e3]))
    err = T[:3, 3] - (T[:3, 3] * (1 + 2 * eps))            # a few ulps of |t|
    assert_ulps(err, np.zeros(3), scale=T)
    with pytest.raises(AssertionError):
        assert_ulps(err, np.zeros(3))
    # a real error of 1e3 ulps of the magnitude fails the default
    x = np.array([3.0, -7.0, 1e-3])
    assert_ulps(x * (1 + 8 * eps), x)
    with pytest.raises(AssertionError):
        assert_ulps(x + 1e3 * eps * 7.0, x)
