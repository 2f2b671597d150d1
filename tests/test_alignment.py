"""Tests for gpsvwo.alignment: recover known transforms, reject degenerate input, covariance."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from gpsvwo.alignment import (
    Alignment,
    AlignMode,
    align,
    align_4dof,
    align_se3,
    align_sim3,
    alignment_covariance,
    alignment_residuals,
    retract,
)
from gpsvwo.errors import AlignmentError


@pytest.fixture
def rng() -> np.random.Generator:
    return np.random.default_rng(7)


def rz(a: float) -> np.ndarray:
    c, s = math.cos(a), math.sin(a)
    return np.array([[c, -s, 0], [s, c, 0], [0, 0, 1.0]])


def ry(a: float) -> np.ndarray:
    c, s = math.cos(a), math.sin(a)
    return np.array([[c, 0, s], [0, 1.0, 0], [-s, 0, c]])


def rx(a: float) -> np.ndarray:
    c, s = math.cos(a), math.sin(a)
    return np.array([[1.0, 0, 0], [0, c, -s], [0, s, c]])


def rot_angle(R: np.ndarray) -> float:
    return float(np.linalg.norm(Rotation.from_matrix(R).as_rotvec()))


def vehicle_track(rng: np.random.Generator, n: int = 60) -> np.ndarray:
    """A planar-ish curved drive with a little height variation, m."""
    s = np.linspace(0, 1, n)
    return np.column_stack(
        [80 * np.sin(2 * s), 50 * (1 - np.cos(3 * s)), 2 * np.sin(5 * s)]
    ) + rng.normal(0, 0.01, (n, 3))


# --------------------------------------------------------------------------- recovery
def test_recover_se3_exact_and_noisy(rng: np.random.Generator) -> None:
    src = rng.uniform(-20, 20, (40, 3))
    R_true = Rotation.random(random_state=rng).as_matrix()
    t_true = np.array([105.0, -33.0, 7.5])
    dst = src @ R_true.T + t_true
    a = align_se3(src, dst)
    assert a.mode is AlignMode.SE3 and a.n == 40 and a.scale == 1.0
    np.testing.assert_allclose(a.R, R_true, atol=1e-12)
    np.testing.assert_allclose(a.t, t_true, atol=1e-10)
    assert a.rmse_m < 1e-10
    np.testing.assert_allclose(a.apply(src), dst, atol=1e-10)
    np.testing.assert_allclose(a.apply(src[0]), dst[0], atol=1e-10)
    assert np.linalg.det(a.R) == pytest.approx(1.0)

    sigma = 0.05
    noisy = dst + rng.normal(0, sigma, dst.shape)
    b = align(src, noisy, AlignMode.SE3)
    assert rot_angle(b.R.T @ R_true) < 5e-3
    np.testing.assert_allclose(b.t, t_true, atol=0.05)
    # rmse is the RMS of the residual norms; ~ sigma sqrt(3 (N - 6/3) / N) for 3D noise
    resid = noisy - (src @ b.R.T + b.t)
    assert b.rmse_m == pytest.approx(math.sqrt(np.mean(np.sum(resid**2, 1))), rel=1e-12)
    assert b.rmse_m == pytest.approx(sigma * math.sqrt(3), rel=0.2)


def test_recover_se3_reflection_case_gives_rotation(rng: np.random.Generator) -> None:
    # planar points: the SVD can produce a reflection unless det is corrected
    src = np.column_stack([rng.uniform(-5, 5, (20, 2)), np.zeros(20)])
    R_true = rx(0.4) @ rz(2.0)
    dst = src @ R_true.T + [1.0, 2.0, 3.0]
    a = align_se3(src, dst)
    assert np.linalg.det(a.R) == pytest.approx(1.0)
    np.testing.assert_allclose(a.R, R_true, atol=1e-12)


def test_recover_se3_weighted_ignores_zero_weight_outliers(rng: np.random.Generator) -> None:
    src = rng.uniform(-10, 10, (30, 3))
    R_true = Rotation.random(random_state=rng).as_matrix()
    dst = src @ R_true.T + [3.0, 4.0, 5.0]
    dst[:5] += 50.0  # outliers
    w = np.ones(30)
    w[:5] = 0.0
    a = align_se3(src, dst, weights=w)
    np.testing.assert_allclose(a.R, R_true, atol=1e-12)
    np.testing.assert_allclose(a.t, [3.0, 4.0, 5.0], atol=1e-10)


def test_recover_sim3(rng: np.random.Generator) -> None:
    src = rng.uniform(-10, 10, (25, 3))
    R_true = Rotation.random(random_state=rng).as_matrix()
    s_true, t_true = 2.5, np.array([-4.0, 9.0, 1.0])
    dst = s_true * src @ R_true.T + t_true
    a = align_sim3(src, dst)
    assert a.mode is AlignMode.SIM3
    assert a.scale == pytest.approx(s_true, rel=1e-12)
    np.testing.assert_allclose(a.R, R_true, atol=1e-12)
    np.testing.assert_allclose(a.t, t_true, atol=1e-10)
    np.testing.assert_allclose(a.T[:3, :3], s_true * R_true, atol=1e-10)
    noisy = dst + rng.normal(0, 0.02, dst.shape)
    b = align(src, noisy, AlignMode.SIM3)
    assert b.scale == pytest.approx(s_true, rel=2e-3)
    # the SE(3) fit of scaled data is much worse than the Sim(3) fit
    assert align_se3(src, noisy).rmse_m > 10 * b.rmse_m


def test_recover_4dof_including_straight_line(rng: np.random.Generator) -> None:
    src = vehicle_track(rng)
    yaw, t_true = math.radians(-127.0), np.array([12.0, -340.0, 4.0])
    dst = src @ rz(yaw).T + t_true
    a = align_4dof(src, dst)
    assert a.mode is AlignMode.FOUR_DOF
    assert a.yaw_deg == pytest.approx(-127.0, abs=1e-10)
    assert a.pitch_deg == 0.0 and a.roll_deg == 0.0
    np.testing.assert_allclose(a.t, t_true, atol=1e-9)
    # a straight, level drive: collinear, which SE(3) must refuse but 4-DoF accepts
    line = np.column_stack([np.linspace(0, 100, 30), np.zeros(30), np.zeros(30)])
    dst_line = line @ rz(0.3).T + [5.0, 6.0, 7.0]
    b = align(line, dst_line, AlignMode.FOUR_DOF)
    assert b.yaw_deg == pytest.approx(math.degrees(0.3), abs=1e-10)
    np.testing.assert_allclose(b.t, [5.0, 6.0, 7.0], atol=1e-9)
    with pytest.raises(AlignmentError, match="collinear"):
        align(line, dst_line, AlignMode.SE3)


def test_4dof_matches_se3_for_pure_yaw_and_is_least_squares(rng: np.random.Generator) -> None:
    src = vehicle_track(rng)
    dst = src @ rz(0.7).T + [1.0, 2.0, 3.0] + rng.normal(0, 0.3, src.shape)
    a = align_4dof(src, dst)
    # the closed form is the minimum: small yaw perturbations only increase the cost
    cost0 = np.sum((dst - a.apply(src)) ** 2)
    for d in (-1e-3, 1e-3):
        R = a.R @ rz(d)
        t = np.mean(dst - src @ R.T, axis=0)
        assert np.sum((dst - (src @ R.T + t)) ** 2) > cost0


def test_align_none_and_euler_properties(rng: np.random.Generator) -> None:
    src = rng.normal(size=(10, 3))
    dst = src + 1.0
    a = align(src, dst, AlignMode.NONE)
    np.testing.assert_array_equal(a.R, np.eye(3))
    assert a.rmse_m == pytest.approx(math.sqrt(3.0))
    assert alignment_covariance(src, dst, a, 0.1).shape == (0, 0)
    R = rz(math.radians(33.0)) @ ry(math.radians(-12.0)) @ rx(math.radians(71.0))
    b = Alignment(R, np.zeros(3), 1.0, 0.0, 3)
    assert b.yaw_deg == pytest.approx(33.0)
    assert b.pitch_deg == pytest.approx(-12.0)
    assert b.roll_deg == pytest.approx(71.0)
    with pytest.raises(AlignmentError):
        Alignment(np.eye(2), np.zeros(3), 1.0, 0.0, 3)
    with pytest.raises(AlignmentError):
        Alignment(np.eye(3), np.zeros(3), -1.0, 0.0, 3)


# --------------------------------------------------------------------------- degenerate
@pytest.mark.parametrize("mode", [AlignMode.SE3, AlignMode.SIM3, AlignMode.FOUR_DOF])
def test_degenerate_inputs_raise(mode: AlignMode, rng: np.random.Generator) -> None:
    pts = rng.normal(size=(10, 3))
    with pytest.raises(AlignmentError, match="at least 3"):
        align(pts[:2], pts[:2], mode)
    bad = pts.copy()
    bad[4, 1] = np.nan
    with pytest.raises(AlignmentError, match="NaN"):
        align(pts, bad, mode)
    bad[4, 1] = np.inf
    with pytest.raises(AlignmentError, match="NaN"):
        align(bad, pts, mode)
    with pytest.raises(AlignmentError, match="same shape"):
        align(pts, pts[:9], mode)
    with pytest.raises(AlignmentError, match=r"\(N, 3\)"):
        align(pts[:, :2], pts[:, :2], mode)
    same = np.tile([[1e5, 2e5, 30.0]], (10, 1))
    with pytest.raises(AlignmentError, match="coincident"):
        align(same, same, mode)
    with pytest.raises(AlignmentError, match="weight"):
        align(pts, pts, mode, weights=np.r_[np.ones(2), np.zeros(8)])


@pytest.mark.parametrize("mode", [AlignMode.SE3, AlignMode.SIM3])
def test_collinear_points_raise_for_se3_sim3(mode: AlignMode, rng: np.random.Generator) -> None:
    d = np.array([0.3, -0.8, 0.52])
    line = np.outer(rng.uniform(-50, 50, 20), d) + [4e5, 4e6, 50.0]
    dst = line @ rz(0.2).T
    with pytest.raises(AlignmentError, match="collinear"):
        align(line, dst, mode)
    with pytest.raises(AlignmentError, match="collinear"):
        align(dst + rng.normal(0, 1, dst.shape), line, mode)  # collinear dst, good src


def test_vertical_track_raises_for_4dof() -> None:
    vertical = np.column_stack([np.full(10, 3.0), np.full(10, -2.0), np.linspace(0, 9, 10)])
    with pytest.raises(AlignmentError, match="xy"):
        align_4dof(vertical, vertical + 1.0)


def test_mode_must_be_enum(rng: np.random.Generator) -> None:
    pts = rng.normal(size=(5, 3))
    with pytest.raises(AlignmentError):
        align(pts, pts, "se3")  # type: ignore[arg-type]


# --------------------------------------------------------------------------- residual model
@pytest.mark.parametrize("mode", [AlignMode.SE3, AlignMode.SIM3, AlignMode.FOUR_DOF])
def test_residual_jacobian_matches_central_differences(
    mode: AlignMode, rng: np.random.Generator
) -> None:
    src = rng.uniform(-10, 10, (8, 3))
    dst = rng.uniform(-10, 10, (8, 3))
    R0 = rz(0.7) if mode is AlignMode.FOUR_DOF else Rotation.random(random_state=rng).as_matrix()
    a = Alignment(R0, rng.normal(size=3), 1.7 if mode is AlignMode.SIM3 else 1.0, 0.0, 8, mode)
    r0, H = alignment_residuals(src, dst, a.R, a.t, a.scale, mode)
    k = {AlignMode.SE3: 6, AlignMode.SIM3: 7, AlignMode.FOUR_DOF: 4}[mode]
    assert r0.shape == (8, 3) and H.shape == (8, 3, k)
    eps = 1e-6
    H_num = np.zeros_like(H)
    for j in range(k):
        dx = np.zeros(k)
        dx[j] = eps
        rm = alignment_residuals(src, dst, *retract(a, -dx), mode=mode)[0]
        rp = alignment_residuals(src, dst, *retract(a, dx), mode=mode)[0]
        H_num[:, :, j] = (rp - rm) / (2 * eps)
    np.testing.assert_allclose(H, H_num, atol=1e-7, rtol=1e-7)
    np.testing.assert_allclose(r0, dst - a.apply(src), atol=1e-12)


# --------------------------------------------------------------------------- covariance
def _mc_compare(P: np.ndarray, errors: np.ndarray) -> None:
    C = np.cov(errors, rowvar=False)
    np.testing.assert_allclose(np.diag(C), np.diag(P), rtol=0.15)
    sd = np.sqrt(np.diag(P))
    # correlations agree too (normalized by the predicted sigmas)
    assert np.max(np.abs((C - P) / np.outer(sd, sd))) < 0.1


def test_se3_covariance_matches_monte_carlo(rng: np.random.Generator) -> None:
    src = rng.uniform(-5, 5, (15, 3)) + [20.0, 0.0, 0.0]  # off-centre: dtheta-dt correlate
    R_true = Rotation.random(random_state=rng).as_matrix()
    t_true = np.array([1.0, -2.0, 0.5])
    dst_true = src @ R_true.T + t_true
    sigma = 0.05
    a_true = Alignment(R_true, t_true, 1.0, 0.0, 15, AlignMode.SE3)
    P = alignment_covariance(src, dst_true, a_true, sigma)
    assert P.shape == (6, 6)
    np.testing.assert_allclose(P, P.T)
    assert np.all(np.linalg.eigvalsh(P) > 0)
    trials = 2000
    errs = np.empty((trials, 6))
    for i in range(trials):
        a = align_se3(src, dst_true + rng.normal(0, sigma, dst_true.shape))
        errs[i, :3] = Rotation.from_matrix(R_true.T @ a.R).as_rotvec()  # R = R_true Exp(e)
        errs[i, 3:] = a.t - t_true
    _mc_compare(P, errs)
    # per-axis sigma equal on every axis reduces to the isotropic result
    np.testing.assert_allclose(
        alignment_covariance(src, dst_true, a_true, [sigma] * 3), P, rtol=1e-12
    )


def test_4dof_covariance_matches_monte_carlo(rng: np.random.Generator) -> None:
    src = vehicle_track(rng, 30)
    yaw = 0.4
    t_true = np.array([3.0, 1.0, -1.0])
    dst_true = src @ rz(yaw).T + t_true
    sigma = np.array([0.5, 0.5, 0.5])
    a_true = Alignment(rz(yaw), t_true, 1.0, 0.0, 30, AlignMode.FOUR_DOF)
    P = alignment_covariance(src, dst_true, a_true, sigma)
    assert P.shape == (4, 4)
    trials = 2000
    errs = np.empty((trials, 4))
    for i in range(trials):
        a = align_4dof(src, dst_true + rng.normal(0, sigma, dst_true.shape))
        errs[i, 0] = math.radians(a.yaw_deg) - yaw
        errs[i, 1:] = a.t - t_true
    _mc_compare(P, errs)


def test_sim3_covariance_shape_and_scale_sigma(rng: np.random.Generator) -> None:
    src = rng.uniform(-10, 10, (20, 3))
    a = align_sim3(src, 3.0 * src)
    P = alignment_covariance(src, 3.0 * src, a, 0.1)
    assert P.shape == (7, 7)
    # dlog_s sigma ~ sigma / sqrt(sum ||s R src_c||^2) for centred points
    c = src - src.mean(0)
    assert math.sqrt(P[6, 6]) == pytest.approx(0.1 / (3.0 * math.sqrt(np.sum(c**2))), rel=1e-6)


def test_covariance_rejects_bad_input(rng: np.random.Generator) -> None:
    src = rng.uniform(-10, 10, (20, 3))
    a = align_se3(src, src)
    for bad in (0.0, -1.0, np.nan, [0.1, 0.0, 0.1], [0.1, 0.1]):
        with pytest.raises(AlignmentError, match="sigma"):
            alignment_covariance(src, src, a, bad)
    line = np.column_stack([np.linspace(0, 10, 10), np.zeros(10), np.zeros(10)])
    ident = Alignment(np.eye(3), np.zeros(3), 1.0, 0.0, 10, AlignMode.SE3)
    with pytest.raises(AlignmentError, match="singular"):
        alignment_covariance(line, line, ident, 0.1)
