"""The MSCKF GPS-VWO back-end: Jacobians, numerics, initialization, and synthetic drives.

Scenario tests run on the synthetic drives of ``gpsvwo.testing.drive`` (back-end events).
NEES bounds: with M Monte-Carlo runs and a d-dimensional error, the average NEES over the
runs at one time, ``ε̄ = (1/M) Σ εᵢ``, satisfies ``M ε̄ ~ χ²(M d)`` for a consistent filter,
so its two-sided 95% interval is ``[χ²₀.₀₂₅(Md)/M, χ²₀.₉₇₅(Md)/M]``. We check (i) that the
time average of ``ε̄`` lies inside that interval (conservative: averaging over time only
shrinks the spread) and (ii) that most keyframes' ``ε̄`` do.
"""

from __future__ import annotations

import functools
import math
import time
from collections.abc import Iterator
from dataclasses import replace

import numpy as np
import pytest
from scipy.stats import chi2

from gpsvwo.alignment import AlignMode, align_se3
from gpsvwo.backends.base import Backend, ExtrinsicParam, Variant, get_backend
from gpsvwo.backends.common.gps_init import GpsAligner, nonlinear_regime
from gpsvwo.backends.config import GpsBiasConfig, GpsConfig, InitConfig, VisualConfig
from gpsvwo.backends.msckf import MsckfBackend, MsckfConfig, helper
from gpsvwo.backends.msckf.models import (
    camera_residuals,
    extrinsic_second_order_cov,
    fej_transition,
    gps_residual,
    inverse_depth_residuals,
    propagate_pose,
)
from gpsvwo.backends.msckf.state import POSE, ExtrinsicState, MsckfState, clone_name
from gpsvwo.backends.msckf.visual import FeatureStore, compress, triangulate, visual_update
from gpsvwo.blas import single_threaded_blas
from gpsvwo.config import from_dict, with_keys
from gpsvwo.errors import ConfigError, NumericalError
from gpsvwo.frontend.events import GpsEvent, KeyframeEvent, WheelDelta
from gpsvwo.geometry import (
    rot_from_ypr,
    se3_exp,
    skew,
    so3_exp,
    so3_log,
    ypr_from_rot,
)
from gpsvwo.testing import LazyMap, numerical_jacobian, ulp_tolerance
from gpsvwo.testing.drive import P_O_C, R_O_C, SynthConfig, SynthDrive, make_drive
from gpsvwo.types import Calibration, EstimateStatus

#: white fixes: the GPS bias model off (the fixes of these drives are white)
WHITE = GpsConfig(bias=GpsBiasConfig(tau_s=0.0))


@pytest.fixture(scope="module", autouse=True)
def _one_blas_thread() -> Iterator[None]:
    """Small matrices: OpenBLAS threads only cost (see gpsvwo.blas.single_threaded_blas)."""
    with single_threaded_blas():
        yield


# --------------------------------------------------------------------------- helpers
def rand_rot(rng: np.random.Generator, scale: float = 1.0) -> np.ndarray:
    return so3_exp(rng.normal(size=3) * scale)


def T_of(R: np.ndarray, p: np.ndarray) -> np.ndarray:
    T = np.eye(4)
    T[:3, :3], T[:3, 3] = R, p
    return T


def pose_retract(T: np.ndarray, d: np.ndarray) -> np.ndarray:
    """The filter's pose retraction on a (4, 4): R Exp(δθ), p + δp (not SE(3)'s)."""
    return T_of(T[:3, :3] @ so3_exp(d[:3]), T[:3, 3] + d[3:])


def pose_local(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Inverse of :func:`pose_retract`."""
    return np.concatenate([so3_log(a[:3, :3].T @ b[:3, :3]), b[:3, 3] - a[:3, 3]])


def run(drive: SynthDrive, cfg: MsckfConfig, truth: bool = True) -> MsckfBackend:
    be = MsckfBackend(drive.calibration, cfg, origin=drive.origin,
                      initial_extrinsic=(drive.R_E_V, drive.p_E_V) if truth else None)
    for ev in drive.events:
        be.process(ev)
    return be


def run_estimates(drive: SynthDrive, cfg: MsckfConfig, truth: bool = True
                  ) -> tuple[MsckfBackend, list]:
    be = MsckfBackend(drive.calibration, cfg, origin=drive.origin,
                      initial_extrinsic=(drive.R_E_V, drive.p_E_V) if truth else None)
    ests = []
    for ev in drive.events:
        e = be.process(ev)
        if e is not None:
            ests.append(e)
    return be, ests


def ate(drive: SynthDrive, ests: list, t_from_s: float = 0.0) -> tuple[float, float]:
    """(unaligned RMSE in E, SE(3)-aligned RMSE) of O over the keyframes estimated in E."""
    P, T = [], []
    for i, e in enumerate(ests):
        if e.frame == "E" and e.stamp_ns >= t_from_s * 1e9:
            P.append(e.T_E_O[:3, 3])
            T.append(drive.p_E_O[i])
    P, T = np.asarray(P), np.asarray(T)
    raw = float(np.sqrt(np.mean(np.sum((P - T) ** 2, axis=1))))
    al = align_se3(P, T)
    return raw, float(np.sqrt(np.mean(np.sum((al.apply(P) - T) ** 2, axis=1))))


def gps_ate(drive: SynthDrive) -> tuple[float, float]:
    """(unaligned, SE(3)-aligned) RMSE of the raw fixes against the true antenna."""
    d = drive.gps_E - drive.gps_true_E
    raw = float(np.sqrt(np.mean(np.sum(d**2, axis=1))))
    al = align_se3(drive.gps_E, drive.gps_true_E)
    aligned = float(np.sqrt(np.mean(np.sum((al.apply(drive.gps_E) - drive.gps_true_E) ** 2,
                                           axis=1))))
    return raw, aligned


def yaw_error_deg(be: MsckfBackend, drive: SynthDrive) -> float:
    h = be.extrinsic_history()[-1]
    return (math.degrees(h.yaw_rad) - drive.config.yaw0_deg + 180.0) % 360.0 - 180.0


# --------------------------------------------------------------------------- config
def test_config_validates_and_loads_from_dict():
    cfg = from_dict(MsckfConfig, {"variant": "gps-vwo-fixed", "extrinsic": "pitch",
                                  "gps": {"sigma_m": [1, 1, 3]}, "init": {"yaw_error_deg": 120}})
    assert cfg.variant is Variant.GPS_VWO_FIXED and cfg.extrinsic is ExtrinsicParam.PITCH
    assert cfg.init.perturbed_start and cfg.fuses_gps and not cfg.estimates_extrinsic
    assert cfg.gps.sigma_m == (1.0, 1.0, 3.0)
    for bad, key in (({"max_clones": 1}, "msckf.max_clones"),
                     ({"gps": {"chi2_prob": 1.5}}, "gps.chi2_prob"),
                     ({"visual": {"pixel_sigma_px": 0}}, "visual.pixel_sigma_px"),
                     ({"init": {"yaw_error_deg": 400}}, "init.yaw_error_deg"),
                     ({"tri_min_depth_m": 200.0}, "msckf.tri_min_depth_m"),
                     ({"gps": {"covariance": "file"}}, "gps.covariance"),
                     ({"init": {"min_fixes": 2}}, "init.min_fixes")):
        with pytest.raises(ConfigError, match=key.replace(".", r"\.")):
            from_dict(MsckfConfig, bad)
    with pytest.raises(ConfigError, match="valid keys"):
        from_dict(MsckfConfig, {"max_clone": 3})


def test_perturbed_start_without_truth_fails_clearly():
    with pytest.raises(ConfigError, match="initial_extrinsic"):
        MsckfBackend(Calibration(), MsckfConfig(init=InitConfig(yaw_error_deg=120.0)))
    with pytest.raises(ConfigError, match="initial_extrinsic"):
        MsckfBackend(Calibration(), MsckfConfig(init=InitConfig(roll_error_deg=1.0)),
                     initial_extrinsic=(np.ones((3, 3)), np.zeros(3)))


def test_registered_and_implements_the_protocol():
    assert get_backend("msckf") is MsckfBackend
    be = MsckfBackend(Calibration())
    assert isinstance(be, Backend)
    assert be.estimate() is None and be.nees_inputs() is None
    assert be.diagnostics()["keyframes"] == 0


# --------------------------------------------------------------------------- Jacobians
def test_propagation_jacobians(seeded_rng):
    rng = seeded_rng
    R0, p0 = rand_rot(rng), rng.normal(size=3)
    dR, dp = rand_rot(rng, 0.3), rng.normal(size=3)
    _, _, Phi, G = propagate_pose(R0, p0, dR, dp)

    def f_state(x):
        R1, p1, _, _ = propagate_pose(x[:3, :3], x[:3, 3], dR, dp)
        return T_of(R1, p1)

    def f_delta(T):
        R1, p1, _, _ = propagate_pose(R0, p0, T[:3, :3], T[:3, 3])
        return T_of(R1, p1)

    Tdelta = T_of(dR, dp)
    Phi_num = numerical_jacobian(f_state, T_of(R0, p0), retract=pose_retract,
                                 local=pose_local)
    G_num = numerical_jacobian(f_delta, Tdelta, retract=lambda T, d: T @ se3_exp(d),
                               local=pose_local)
    np.testing.assert_allclose(Phi, Phi_num, atol=1e-7)
    np.testing.assert_allclose(G, G_num, atol=1e-7)


def test_fej_transition_keeps_the_vwo_nullspace(seeded_rng):
    rng = seeded_rng
    R0, p0 = rand_rot(rng), rng.normal(size=3) * 5
    dR, dp = rand_rot(rng, 0.2), rng.normal(size=3)
    R1, p1, Phi, _ = propagate_pose(R0, p0, dR, dp)
    np.testing.assert_allclose(fej_transition(R0, p0, R1, p1), Phi, atol=1e-12)
    # after an update of the pose at t0 the plain Φ (at the new estimate) breaks the
    # nullspace; FEJ (first estimates at t0 and t1) maps it exactly
    R0u, p0u = R0 @ so3_exp([0.01, -0.02, 0.03]), p0 + 0.1
    R1u, p1u, Phi_u, _ = propagate_pose(R0u, p0u, dR, dp)

    def N(R, p):                          # global translation (3) and rotation (3)
        return np.vstack([np.hstack([np.zeros((3, 3)), R.T]),
                          np.hstack([np.eye(3), -skew(p)])])

    Phi_f = fej_transition(R0, p0, R1u, p1u)
    np.testing.assert_allclose(Phi_f @ N(R0, p0), N(R1u, p1u), atol=1e-12)
    assert np.max(np.abs(Phi_u @ N(R0, p0) - N(R1u, p1u))) > 1e-3


@pytest.mark.parametrize("param", list(ExtrinsicParam))
def test_gps_residual_jacobians(seeded_rng, param):
    rng = seeded_rng
    Rk, pk = rand_rot(rng), rng.normal(size=3) * 20
    dR, dp = rand_rot(rng, 0.1), rng.normal(size=3)
    p_O_G = np.array([-0.32, 0.1, 1.75])
    ypr = np.array([0.7, 0.2, -0.1])
    ext = ExtrinsicState.from_ypr(ypr, rng.normal(size=3), param, True)
    z = rng.normal(size=3) * 20

    def res(Rk_, pk_, dR_, dp_, e):
        return gps_residual(z, Rk_, pk_, dR_, dp_, p_O_G, e.R_E_V, e.p_E_V, e.axes()).r

    g = gps_residual(z, Rk, pk, dR, dp, p_O_G, ext.R_E_V, ext.p_E_V, ext.axes())
    H_pose = numerical_jacobian(lambda x: res(x[:3, :3], x[:3, 3], dR, dp, ext),
                                T_of(Rk, pk), retract=pose_retract)
    T = np.eye(4)
    T[:3, :3], T[:3, 3] = dR, dp
    H_delta = numerical_jacobian(lambda T_: res(Rk, pk, T_[:3, :3], T_[:3, 3], ext), T,
                                 retract=lambda T_, d: T_ @ se3_exp(d))

    def ext_retract(e, d):
        e2 = e.copy()
        e2.retract(d)
        return e2

    H_ext = numerical_jacobian(lambda e: res(Rk, pk, dR, dp, e), ext, retract=ext_retract,
                               dim=ext.dim)
    np.testing.assert_allclose(g.H_r_D_pose, H_pose, atol=1e-6)
    np.testing.assert_allclose(g.H_r_D_delta, H_delta, atol=1e-6)
    np.testing.assert_allclose(g.H_r_D_ext, H_ext, atol=1e-6)
    if param is ExtrinsicParam.YAW:
        # paper eq. 13: ∂h/∂α = Rz'(α) Ry(β) Rx(γ) p_V_G
        from gpsvwo.geometry import d_rot_z, rot_x, rot_y
        eq13 = d_rot_z(ypr[0]) @ rot_y(ypr[1]) @ rot_x(ypr[2]) @ g.p_V_G
        np.testing.assert_allclose(-g.H_r_D_ext[:, 0], eq13, atol=1e-12)


def test_extrinsic_axes_and_ypr_jacobian(seeded_rng):
    ypr = np.array([2.0, -0.4, 0.3])
    for param in ExtrinsicParam:
        ext = ExtrinsicState.from_ypr(ypr, np.zeros(3), param, True)

        def f(e):
            return e.R_E_V

        def ext_retract(e, d):
            e2 = e.copy()
            e2.retract(d)
            return e2

        A_num = numerical_jacobian(f, ext, retract=ext_retract,
                                   local=lambda a, b: so3_log(a.T @ b), dim=ext.dim)
        np.testing.assert_allclose(ext.axes(), A_num, atol=1e-7)
        J_num = numerical_jacobian(lambda e: np.array(ypr_from_rot(e.R_E_V)), ext,
                                   retract=ext_retract, dim=ext.dim)
        np.testing.assert_allclose(ext.ypr_jacobian(), J_num, atol=1e-6)


def test_camera_residual_jacobians(seeded_rng):
    rng = seeded_rng
    R_O_C = np.array([[0.0, 0.0, 1.0], [-1.0, 0.0, 0.0], [0.0, -1.0, 0.0]])
    p_O_C = np.array([1.7, 0.0, 1.4])
    R, p = rand_rot(rng, 0.2), rng.normal(size=3)
    p_f = p + R @ (p_O_C + R_O_C @ np.array([1.0, -0.5, 12.0]))
    xn = np.array([0.05, -0.03])

    def r_of(x, pf):
        return camera_residuals(xn, x[:3, :3], x[:3, 3], R_O_C, p_O_C, pf)[0]

    r, H_pose, H_pf, Z = camera_residuals(xn, R, p, R_O_C, p_O_C, p_f)
    assert Z == pytest.approx(12.0)
    np.testing.assert_allclose(H_pose, numerical_jacobian(lambda x: r_of(x, p_f), T_of(R, p),
                                                          retract=pose_retract),
                               atol=1e-8)
    np.testing.assert_allclose(H_pf, numerical_jacobian(lambda pf: r_of(T_of(R, p), pf), p_f),
                               atol=1e-8)
    # batched over observations
    Rs, ps = np.stack([R, R.T]), np.stack([p, -p])
    rb, Hb, Hfb, _ = camera_residuals(np.stack([xn, xn]), Rs, ps, R_O_C, p_O_C, p_f)
    np.testing.assert_allclose(rb[0], r)
    np.testing.assert_allclose(Hb[0], H_pose)
    np.testing.assert_allclose(Hfb[1], camera_residuals(xn, R.T, -p, R_O_C, p_O_C, p_f)[2])


def test_inverse_depth_residual_jacobian(seeded_rng):
    rng = seeded_rng
    R, p = rand_rot(rng, 0.1), rng.normal(size=3)
    abr = np.array([0.1, -0.2, 1 / 15.0])
    xn = np.array([0.02, 0.01])
    r, H, depth = inverse_depth_residuals(xn, R, p, abr)
    H_num = numerical_jacobian(lambda a: inverse_depth_residuals(xn, R, p, a)[0], abr)
    np.testing.assert_allclose(H, H_num, atol=1e-7)
    p_A = np.array([0.1, -0.2, 1.0]) * 15.0
    assert depth == pytest.approx((R @ p_A + p)[2])


def test_nonlinear_regime_is_judged_against_the_innovation_without_the_extrinsic():
    """outage-s1 at 218 s: a 1 deg yaw sigma 800 m from V's origin has a 3-sigma chord of
    1.1 m. Against the receiver's optimistic 0.9 m alone that was the nonlinear regime (and
    its iterated update turned the heading by 15 deg); against the innovation's 3.6 m spread
    with the pose's and the bias's uncertainty it is linear. A 100 deg start is not."""
    s_e, p = math.radians(1.0), 800.0
    chord = 0.5 * (3.0 * s_e) ** 2 * p
    assert chord == pytest.approx(1.1, abs=0.05)
    assert nonlinear_regime(s_e, p, 0.9, 1.0)
    assert not nonlinear_regime(s_e, p, 3.6, 1.0)
    assert nonlinear_regime(math.radians(100.0), 50.0, 3.6, 1.0)
    # the boundary is the chord itself
    assert nonlinear_regime(s_e, p, chord * 0.99, 1.0)
    assert not nonlinear_regime(s_e, p, chord * 1.01, 1.0)


def test_second_order_term_matches_the_hessian(seeded_rng):
    rng = seeded_rng
    p_V_G = rng.normal(size=3) * 10
    for param in ExtrinsicParam:
        ext = ExtrinsicState.from_ypr(np.array([0.5, 0.2, 0.1]), np.zeros(3), param, True)
        A = ext.axes()
        d = ext.dim
        P = np.diag(rng.uniform(0.01, 0.1, d))

        def h(x, ext=ext):
            e = ext.copy()
            e.retract(x)
            return e.R_E_V @ p_V_G

        # numerical Hessians of each component at 0 (central second differences)
        eps = 1e-4
        Hs = np.zeros((3, d, d))
        for i in range(d):
            for j in range(d):
                ei, ej = np.eye(d)[i] * eps, np.eye(d)[j] * eps
                Hs[:, i, j] = (h(ei + ej) - h(ei - ej) - h(-ei + ej) + h(-ei - ej)) / (4 * eps**2)
        C_num = np.array([[0.5 * np.trace(Hs[k] @ P @ Hs[l] @ P) for l in range(3)]
                          for k in range(3)])
        C = extrinsic_second_order_cov(ext.R_E_V, p_V_G, A, P)
        # the 1-DoF pitch/yaw/roll retraction is exact; 3-DoF Hessians equal ours after
        # symmetrization (right-perturbation Exp is second-order exact in its own term)
        np.testing.assert_allclose(C, C_num, rtol=1e-4, atol=1e-8)


# --------------------------------------------------------------------------- helper
def _toy_state(rng: np.random.Generator, n_clones: int = 3) -> MsckfState:
    st = MsckfState(0, np.eye(3), np.zeros(3), np.diag(rng.uniform(0.01, 0.1, 6)))
    for k in range(n_clones):
        if k:
            R1, p1, Phi, G = propagate_pose(st.R_V_O, st.p_V_O, rand_rot(rng, 0.05),
                                            np.array([1.0, 0.0, 0.0]))
            helper.propagate(st, k * 100, R1, p1, Phi, G @ (1e-3 * np.eye(6)) @ G.T)
        helper.clone(st)
    return st


def test_psd_check_raises_on_a_broken_covariance(seeded_rng):
    P = np.diag([1.0, 2.0, 3.0])
    helper.check_psd(P)
    bad = P.copy()
    bad[0, 1] = bad[1, 0] = 5.0                      # indefinite
    with pytest.raises(NumericalError, match="positive semi-definite"):
        helper.check_psd(bad)
    with pytest.raises(NumericalError, match="NaN"):
        helper.check_psd(np.diag([1.0, np.nan, 1.0]))
    with pytest.raises(NumericalError, match="negative variance"):
        helper.check_psd(np.diag([1.0, -1.0, 1.0]))
    asym = P.copy()
    asym[0, 2] = 0.5
    with pytest.raises(NumericalError, match="symmetric"):
        helper.check_psd(asym)
    # an update whose noise is not positive definite fails in the Cholesky, typed
    st = _toy_state(seeded_rng)
    with pytest.raises(NumericalError, match="not positive definite"):
        helper.update(st, [POSE], np.eye(6)[:3], np.zeros(3), -10.0 * np.eye(3))


def test_clone_marginalize_and_index_map(seeded_rng):
    st = _toy_state(seeded_rng, 3)
    names = [b.name for b in st.blocks]
    assert names == [POSE, clone_name(0), clone_name(100), clone_name(200)]
    assert st.dim == 24
    # the newest clone is the current pose, perfectly correlated
    np.testing.assert_allclose(st.cov([POSE]), st.cov([clone_name(200)]))
    np.testing.assert_allclose(st.cov([POSE, clone_name(200)])[:6, 6:], st.cov([POSE]))
    keep = st.cov([POSE, clone_name(100), clone_name(200)])
    helper.marginalize(st, clone_name(0))
    assert 0 not in st.clones and st.dim == 18
    np.testing.assert_allclose(st.cov(), keep)
    assert st.block(clone_name(100)).offset == 6
    with pytest.raises(ValueError):
        st.P[0, 0] = 1.0                             # read-only view


def test_update_matches_the_kalman_equations_and_stays_symmetric(seeded_rng):
    rng = seeded_rng
    for joseph in (True, False):
        st = _toy_state(rng, 3)
        P0 = st.cov()
        names = [clone_name(0), clone_name(200)]
        H_r = rng.normal(size=(5, 12))
        r = rng.normal(size=5) * 0.1
        Rn = np.diag(rng.uniform(0.01, 0.1, 5))
        x_before = (st.R_V_O.copy(), st.p_V_O.copy())
        out = helper.update(st, names, H_r, r, Rn, None, joseph)
        assert out.accepted and out.dof == 5
        idx = np.r_[6:12, 18:24]
        H = np.zeros((5, st.dim))
        H[:, idx] = -H_r
        S = H @ P0 @ H.T + Rn
        K = P0 @ H.T @ np.linalg.solve(S, np.eye(5))
        np.testing.assert_allclose(st.cov(), P0 - K @ S @ K.T, atol=1e-12)
        assert np.array_equal(st.P, st.P.T)
        dx = K @ r
        np.testing.assert_allclose(st.R_V_O, x_before[0] @ so3_exp(dx[:3]), atol=1e-12)
        np.testing.assert_allclose(st.p_V_O, x_before[1] + dx[3:6], atol=1e-12)
        assert out.chi2 == pytest.approx(float(r @ np.linalg.solve(S, r)))


def test_chi2_gate_rejects_without_touching_the_state(seeded_rng):
    st = _toy_state(seeded_rng, 2)
    P0, p0 = st.cov(), st.p_V_O.copy()
    H = np.hstack([np.zeros((3, 3)), -np.eye(3)])
    out = helper.update(st, [POSE], H, np.array([100.0, 0, 0]), np.eye(3), 0.95)
    assert not out.accepted and out.chi2 > out.threshold == pytest.approx(chi2.ppf(0.95, 3))
    np.testing.assert_array_equal(st.cov(), P0)
    np.testing.assert_array_equal(st.p_V_O, p0)
    assert helper.update(st, [POSE], H, np.array([0.1, 0, 0]), np.eye(3), 0.95).accepted


def test_iterated_update_equals_the_ekf_on_a_linear_model(seeded_rng):
    st1, st2 = _toy_state(np.random.default_rng(5), 2), _toy_state(np.random.default_rng(5), 2)
    H_r = seeded_rng.normal(size=(3, 6))
    r = seeded_rng.normal(size=3) * 0.1

    def linear(dx):                                  # r(x̂ ⊞ dx) = r + H_r dx, exactly
        return r + H_r @ dx, H_r, np.zeros((3, 3))

    helper.update(st1, [POSE], H_r, r, 0.1 * np.eye(3))
    out = helper.iterated_update(st2, [POSE], linear, 0.1 * np.eye(3), max_iterations=5)
    assert out.accepted
    np.testing.assert_allclose(st2.cov(), st1.cov(), atol=1e-12)
    np.testing.assert_allclose(st2.p_V_O, st1.p_V_O, atol=1e-12)
    np.testing.assert_allclose(st2.R_V_O, st1.R_V_O, atol=1e-12)


def test_compression_is_equivalent_to_the_full_update(seeded_rng):
    rng = seeded_rng
    H = rng.normal(size=(60, 12))
    H[:, 0] = 0.0                                   # a direction the measurement misses
    r = rng.normal(size=60)
    Hc, rc = compress(H, r)
    assert Hc.shape[0] <= 11
    np.testing.assert_allclose(Hc.T @ Hc, H.T @ H, atol=1e-9)
    np.testing.assert_allclose(Hc.T @ rc, H.T @ r, atol=1e-9)


# --------------------------------------------------------------------------- triangulation
def _cams(n: int) -> tuple[np.ndarray, np.ndarray]:
    R_V_C = np.stack([so3_exp([0.0, 0.02 * i, 0.0]) for i in range(n)])
    p_V_C = np.stack([np.array([1.0 * i, 0.0, 0.0]) for i in range(n)])
    return R_V_C, p_V_C


def test_triangulation_recovers_points_and_rejects_bad_ones():
    cfg = MsckfConfig()
    R_V_C, p_V_C = _cams(6)
    pts = np.array([[8.0, 2.0, 20.0],        # good
                    [0.5, 0.0, 400.0],       # far: 0.7° parallax over 5 m, rejected
                    [3.0, 1.0, -10.0]])      # behind every camera
    p_C = np.einsum("mji,fmj->fmi", R_V_C, pts[:, None, :] - p_V_C[None])
    xn = p_C[..., :2] / p_C[..., 2:]
    tri = triangulate(xn, np.broadcast_to(R_V_C, (3, 6, 3, 3)),
                      np.broadcast_to(p_V_C, (3, 6, 3)), cfg, 800.0)
    assert tri.ok.tolist() == [True, False, False]
    np.testing.assert_allclose(tri.p_V_f[0], pts[0], atol=1e-6)
    assert tri.reason[1] in ("parallax", "condition", "depth")
    assert tri.reason[2] in ("depth", "parallax", "condition")
    # a large outlier observation fails the reprojection check
    xn2 = xn[:1].copy()
    xn2[0, 3] += 40.0 / 800.0
    tri2 = triangulate(xn2, R_V_C[None], p_V_C[None], cfg, 800.0)
    assert not tri2.ok[0] and tri2.reason[0] == "reprojection"


def test_visual_update_with_100_features_is_fast_and_consistent(seeded_rng):
    rng = seeded_rng
    st = MsckfState(0, np.eye(3), np.zeros(3), 1e-8 * np.eye(6))
    store = FeatureStore()
    lm = np.column_stack([rng.uniform(15, 60, 100), rng.uniform(-15, 15, 100),
                          rng.uniform(-1, 6, 100)])
    truth = []
    for i in range(11):
        R, p = so3_exp([0, 0, 0.01 * i]), np.array([1.0 * i, 0, 0])
        if i:
            # the filter believes a slightly wrong pose, with a matching covariance
            helper.propagate(st, i * 100, R @ so3_exp(rng.normal(0, 3e-4, 3)),
                             p + rng.normal(0, 0.01, 3), np.eye(6),
                             np.diag([9e-8] * 3 + [1e-4] * 3))
        helper.clone(st)
        truth.append((R, p))
        Rc, pc = R @ R_O_C, p + R @ P_O_C
        pC = (lm - pc) @ Rc
        store.add(i * 100, np.arange(100), pC[:, :2] / pC[:, 2:] + rng.normal(0, 1 / 800,
                                                                              (100, 2)))
    err_before = np.linalg.norm([st.clones[i * 100][1] - truth[i][1] for i in range(11)])
    t0 = time.process_time()
    res = visual_update(st, store, list(range(100)), R_O_C, P_O_C, 800.0, MsckfConfig())
    ms = 1e3 * (time.process_time() - t0)
    err_after = np.linalg.norm([st.clones[i * 100][1] - truth[i][1] for i in range(11)])
    assert res.accepted and res.used >= 70 and len(store) == 0
    # upper bound from χ²: the stacked χ² of the used features is at most χ²(rows) (the
    # per-feature gate trims its top tail), so their mean χ²/dof stays under χ²(rows)'s
    # 99.95% quantile over rows (1.11 here). Lower bound: a recorded baseline. The
    # covariance is conservative (propagate accumulates noise that each clone's
    # independent perturbation does not), measured 0.90 at 546e785 on the fixed seed; 0.5
    # only catches a covariance inflated several-fold
    hi = chi2.ppf(0.9995, res.rows) / res.rows
    assert 0.5 < res.chi2_per_dof < hi, (res.chi2_per_dof, hi, res.rows)
    assert err_after < err_before
    assert ms < 100.0, f"visual update took {ms:.1f} ms of CPU"


def _window_with_features(rng: np.random.Generator) -> tuple[MsckfState, FeatureStore]:
    """11 clones 1 m apart seeing 60 landmarks (1 px noise); FEJ = the clones' estimates."""
    st = MsckfState(0, np.eye(3), np.zeros(3), 1e-8 * np.eye(6))
    store = FeatureStore()
    lm = np.column_stack([rng.uniform(8, 40, 60), rng.uniform(-10, 10, 60),
                          rng.uniform(-1, 5, 60)])
    for i in range(11):
        R, p = so3_exp([0, 0, 0.01 * i]), np.array([1.0 * i, 0, 0])
        if i:
            helper.propagate(st, i * 100, R, p, np.eye(6), np.diag([9e-8] * 3 + [1e-4] * 3))
        helper.clone(st)
        Rc, pc = R @ R_O_C, p + R @ P_O_C
        pC = (lm - pc) @ Rc
        store.add(i * 100, np.arange(60), pC[:, :2] / pC[:, 2:] + rng.normal(0, 1 / 800,
                                                                             (60, 2)))
    return st, store


def test_visual_update_fej_flag_chooses_the_linearization_point(seeded_rng):
    """After a correction (a GPS fix) the clones are no longer at their first estimates:
    ``fej=True`` linearizes at the first estimates, ``fej=False`` at the current ones."""
    import copy

    st, store = _window_with_features(seeded_rng)
    dx = np.zeros(st.dim)
    for s in st.clones:                        # a common 0.8 m shift and 0.5° of yaw
        sl = st.block(clone_name(s)).slice
        dx[sl] = [0.0, 0.0, math.radians(0.5), 0.8, -0.5, 0.0]
    st.apply_correction(dx)
    fresh = copy.deepcopy(st)                  # FEJ moved to the current estimates
    for s in fresh.clones:
        fresh.fej[clone_name(s)] = (fresh.clones[s][0].copy(), fresh.clones[s][1].copy())
    runs = {}
    for name, state, fej in (("current", st, False), ("fresh", fresh, True),
                             ("stale", copy.deepcopy(st), True)):
        res = visual_update(state, copy.deepcopy(store), list(range(60)), R_O_C, P_O_C, 800.0,
                            MsckfConfig(), fej=fej)
        assert res.accepted
        runs[name] = state
    np.testing.assert_allclose(runs["current"].P, runs["fresh"].P, rtol=1e-9,
                               atol=ulp_tolerance(runs["fresh"].P))
    np.testing.assert_allclose(runs["current"].p_V_O, runs["fresh"].p_V_O, atol=1e-9)
    assert not np.allclose(runs["stale"].P, runs["current"].P, rtol=1e-6,
                           atol=ulp_tolerance(runs["current"].P))


@pytest.mark.parametrize("variant,fej_with_gps,after",
                         [(Variant.GPS_VWO, False, False), (Variant.GPS_VWO, True, True),
                          (Variant.GPS_VWO_FIXED, False, False), (Variant.VWO, False, True)])
def test_fej_is_used_until_gps_is_fused(monkeypatch, variant, fej_with_gps, after):
    """FEJ (propagation and visual Jacobians) while the filter is VWO; once fixes are fused
    (after the alignment) current-estimate Jacobians, unless ``fej_with_gps``."""
    import gpsvwo.backends.msckf.filter as flt
    drive = make_drive(SynthConfig(duration_s=14.0, seed=5))
    calls: list[tuple[bool, bool, str]] = []
    be = MsckfBackend(drive.calibration, MsckfConfig(variant=variant, fej_with_gps=fej_with_gps,
                                                     gps=WHITE), origin=drive.origin)
    real_vis, real_fej = flt.visual_update, flt.fej_transition

    def spy_vis(*a, **k):
        calls.append((be.current_extrinsic() is not None, bool(k["fej"]), "visual"))
        return real_vis(*a, **k)

    def spy_fej(*a, **k):
        calls.append((be.current_extrinsic() is not None, True, "propagation"))
        return real_fej(*a, **k)

    monkeypatch.setattr(flt, "visual_update", spy_vis)
    monkeypatch.setattr(flt, "fej_transition", spy_fej)
    for ev in drive.events:
        be.process(ev)
    before = [c for c in calls if not c[0]]
    aligned = [c for c in calls if c[0]]
    assert before and all(c[1] for c in before)            # VWO phase: FEJ
    assert be.current_extrinsic() is not None and be.diagnostics()["init"] is not None
    vis_after = [c for c in aligned if c[2] == "visual"]
    prop_after = [c for c in aligned if c[2] == "propagation"]
    assert vis_after and all(c[1] is after for c in vis_after)
    assert bool(prop_after) is after


# --------------------------------------------------------------------------- initializer
def test_gps_aligner_recovers_a_known_transform(seeded_rng):
    rng = seeded_rng
    R_true = rot_from_ypr(0.8, 0.0, 0.0)
    t_true = np.array([10.0, -5.0, 2.0])
    al = GpsAligner(min_fixes=10, min_distance_m=20.0, mode="auto")
    s = np.linspace(0, 40, 30)
    pts = np.column_stack([s, 8 * np.sin(s / 10), np.zeros_like(s)])      # planar S-curve
    for i, pv in enumerate(pts):
        assert not al.ready() or i >= 10
        al.add(i, pv, R_true @ pv + t_true + rng.normal(0, [0.05, 0.05, 0.1]), [0.05, 0.05, 0.1])
    assert al.ready() and al.distance_m > 20
    sol = al.solve()
    R, t, cov = sol
    assert sol.mode is AlignMode.SE3
    assert cov.shape == (6, 6) and np.all(np.linalg.eigvalsh(cov) > 0)
    # the error (truth = R̂ Exp(δθ), t̂ + δt) against the reported covariance: NEES ~ χ²(6),
    # measured 4.95 (rotation 0.20 deg, translation 0.04 m; sigmas 0.31/0.11/0.04 deg and
    # 0.015/0.013/0.053 m). It replaces 0.5 deg on the rotation (1.6 sigma of its weakest
    # axis: ~11 % of seeds would fail it) and atol 0.2 m on t (13-16 sigma horizontally)
    e = np.concatenate([so3_log(R.T @ R_true), t_true - t])
    assert float(e @ np.linalg.solve(cov, e)) < chi2.ppf(0.999, 6)
    # a straight line: SE(3) is degenerate, auto falls back to 4-DoF (pitch = roll = 0)
    line = GpsAligner(min_fixes=3, min_distance_m=1.0, mode="auto")
    for i in range(12):
        pv = np.array([2.0 * i, 0.0, 0.0])
        line.add(i, pv, R_true @ pv + t_true + rng.normal(0, 0.5, 3), 0.5)
    sol = line.solve()
    assert sol.mode is AlignMode.FOUR_DOF
    _, pitch, roll = ypr_from_rot(sol.R_E_V)
    assert pitch == 0.0 and roll == 0.0
    # R = Rz(yaw): the right perturbation's z-component is the yaw error
    # (measured -2.10 deg against a 1.20 deg sigma; was < 5 deg)
    dyaw, s_yaw = ypr_from_rot(sol.R_E_V)[0] - 0.8, math.sqrt(sol.covariance[2, 2])
    assert abs(dyaw) < 3.0 * s_yaw, (math.degrees(dyaw), math.degrees(s_yaw))


def test_gps_aligner_needs_data():
    al = GpsAligner()
    assert not al.ready()
    with pytest.raises(Exception, match="3 fixes"):
        al.solve()
    with pytest.raises(ConfigError):
        GpsAligner(min_fixes=2)


# --------------------------------------------------------------------------- drives
CITY = SynthConfig(duration_s=60.0, seed=7, landmarks_per_m=0.3, pixel_sigma_px=1.5,
                   q_rot=(1e-4, 1e-4, 4e-5), q_pos=(4e-3, 4e-3, 4e-4))
"""~500 m with turns; wheel noise and sparse landmarks give a VWO drift of ~1.5 m (aligned)."""


@pytest.fixture(scope="module")
def city() -> SynthDrive:
    """The city drive: 10 Hz keyframes, 5 Hz GPS with diag(1, 1, 4) m² noise."""
    return make_drive(CITY)


@pytest.fixture(scope="module")
def city_runs(city: SynthDrive) -> LazyMap:
    """The variants on the same drive: extrinsic from the alignment, or truth + error.

    The synthetic fixes are white (the paper's Sec. V-A model), so the filter uses the
    matching white GPS model (``gps=WHITE``); the bias state is tested on fixes with a
    Gauss-Markov error in ``tests/test_msckf_gps_bias.py``.
    """
    base = MsckfConfig(gps=WHITE, visual=VisualConfig(pixel_sigma_px=CITY.pixel_sigma_px))
    cases = (("vwo", replace(base, variant=Variant.VWO), False),
             ("fixed", replace(base, variant=Variant.GPS_VWO_FIXED), False),
             ("gps-vwo", base, False),
             ("fixed+5", with_keys(base, {"variant": Variant.GPS_VWO_FIXED,
                                          "init.yaw_error_deg": 5.0}), True),
             ("gps-vwo+5", with_keys(base, {"init.yaw_error_deg": 5.0}), True),
             ("gps-vwo+120", with_keys(base, {"init.yaw_error_deg": 120.0}), True))
    # each run is made when a test first asks for it (the quick tier needs three)
    return LazyMap({name: functools.partial(run_estimates, city, cfg, truth)
                    for name, cfg, truth in cases})


def test_alignment_initialization_and_statuses(city, city_runs):
    be, ests = city_runs["gps-vwo"]
    info = be.diagnostics()["init"]
    assert info["method"].startswith("alignment") and info["fixes"] >= 10
    assert info["distance_m"] >= 20.0
    assert ests[0].frame == "V" and ests[0].status is EstimateStatus.VWO_ONLY
    assert ests[-1].frame == "E" and ests[-1].status is EstimateStatus.GPS_ALIGNED
    assert np.isfinite(ests[-1].yaw_sigma_rad) and ests[-1].yaw_sigma_rad < math.radians(1)
    # the extrinsic yaw and the VWO heading are one direction (the global yaw V cannot
    # observe), so consistency is checked on the heading of O in E: T̂ Exp(φ) = T, φ's
    # z-component in E against its sigma
    R_hat = ests[-1].T_E_O[:3, :3]
    phi_E = R_hat @ so3_log(R_hat.T @ city.R_E_O[len(ests) - 1])
    var_E = R_hat @ ests[-1].covariance[:3, :3] @ R_hat.T
    assert abs(phi_E[2]) < 3.0 * math.sqrt(var_E[2, 2])
    # the extrinsic yaw alone: a recorded baseline, not its sigma. Its marginal sigma
    # (0.41 deg) leaves out the VWO heading drift it absorbs (the direction above), so the
    # error is 3.9 of those sigmas: measured -1.60 deg at 546e785; 3 deg (1.9x) for seed
    # and BLAS variation of that drift
    assert abs(yaw_error_deg(be, city)) < 3.0
    vwo = city_runs["vwo"][0].diagnostics()
    assert vwo["gps_used"] == 0 and vwo["gps_not_fused"] > 200
    assert all(np.isnan(h.yaw_sigma_rad) for h in city_runs["fixed"][0].extrinsic_history())
    for e in ests:
        assert np.all(np.linalg.eigvalsh(e.covariance) > -1e-12)


@pytest.mark.slow
def test_gps_vwo_beats_gps_and_the_fixed_extrinsic(city, city_runs):
    gps_raw, gps_al = gps_ate(city)
    res = {k: ate(city, v[1]) for k, v in city_runs.items()}
    # (unaligned in E, SE(3)-aligned as the paper's Table I)
    print({k: tuple(round(x, 2) for x in v) for k, v in res.items()},
          "GPS:", round(gps_raw, 2), round(gps_al, 2))
    # fused below GPS (Table I: ratio 0.48 on average) from the alignment
    assert res["gps-vwo"][1] < 0.5 * gps_al and res["gps-vwo"][0] < 0.5 * gps_raw
    assert res["gps-vwo"][1] < res["vwo"][1]
    # with a perturbed initial extrinsic (Sec. V-A): online calibration beats fixed
    for i in (0, 1):
        assert res["gps-vwo+5"][i] < 0.5 * (gps_raw, gps_al)[i]
        assert res["gps-vwo+5"][i] < res["fixed+5"][i]
    assert res["gps-vwo+120"][0] < 0.5 * gps_raw
    # a recorded baseline, not the yaw sigma (0.40 deg: the extrinsic yaw absorbs the VWO
    # heading drift, see test_alignment_initialization_and_statuses): measured -1.41 deg
    # at 546e785, 3 deg (2.1x) for seed and BLAS variation
    assert abs(yaw_error_deg(city_runs["gps-vwo+120"][0], city)) < 3.0


@pytest.mark.parametrize("e0", [-120.0, 120.0])
def test_yaw_converges_from_120_deg_only_when_estimated(e0):
    drive = make_drive(SynthConfig(duration_s=30.0, seed=11, camera=False))
    be = run(drive, MsckfConfig(init=InitConfig(yaw_error_deg=e0)))
    h = be.extrinsic_history()
    # measured 0.57-0.60 deg against a 0.39 deg sigma (from ~100 deg) at 546e785; the
    # bound was 3 sigma + 0.2 deg, the 0.2 is not needed. The sigma's own 1 deg is the
    # convergence asked for (2.5x the measured)
    assert abs(yaw_error_deg(be, drive)) < 3 * math.degrees(h[-1].yaw_sigma_rad)
    assert math.degrees(h[-1].yaw_sigma_rad) < 1.0 < math.degrees(h[0].yaw_sigma_rad)
    fixed = run(drive, MsckfConfig(variant=Variant.GPS_VWO_FIXED,
                                   init=InitConfig(yaw_error_deg=e0)))
    assert abs(yaw_error_deg(fixed, drive) - e0) < 1e-9        # never estimated


def test_gps_jump_is_rejected_and_counted():
    jumpy = make_drive(SynthConfig(duration_s=30.0, seed=3, camera=False,
                                   gps_jump=(20.0, (100.0, 0.0, 0.0))))
    i_jump = int(np.argmin(np.abs(jumpy.gps_stamps - 20 * 10**9)))
    t_jump = int(jumpy.gps_stamps[i_jump])
    assert np.linalg.norm(jumpy.gps_E[i_jump] - jumpy.gps_true_E[i_jump]) > 90.0
    dropped = replace(jumpy, events=[e for e in jumpy.events if not (
        isinstance(e, GpsEvent) and e.fix.stamp_ns == t_jump)])
    cfg = MsckfConfig(init=InitConfig(yaw_error_deg=2.0, perturbed_sigma_deg=5.0))
    be_j, est_j = run_estimates(jumpy, cfg)
    be_d, est_d = run_estimates(dropped, cfg)
    assert be_j.diagnostics()["gps_rejected"] == be_d.diagnostics()["gps_rejected"] + 1
    # a rejected fix leaves no trace: the run equals the one without that fix
    np.testing.assert_allclose(est_j[-1].T_E_O, est_d[-1].T_E_O, atol=1e-9)
    np.testing.assert_allclose(est_j[-1].covariance, est_d[-1].covariance, atol=1e-12)


@pytest.mark.slow
def test_survives_a_60_s_gps_outage():
    drive = make_drive(SynthConfig(duration_s=110.0, seed=5, outage_s=(30.0, 90.0),
                                   landmarks_per_m=0.5))
    # white fixes: the white GPS model (a bias state trusts the first fixes after a long
    # outage less, which is right for a consumer receiver, not for these fixes)
    init = InitConfig(yaw_error_deg=5.0, perturbed_sigma_deg=10.0)
    be, ests = run_estimates(drive, MsckfConfig(gps=WHITE, init=init))
    st = {e.stamp_ns // 10**9: e.status for e in ests}
    assert st[25] is EstimateStatus.GPS_ALIGNED
    assert st[60] is EstimateStatus.DEGRADED and st[89] is EstimateStatus.DEGRADED
    assert st[105] is EstimateStatus.GPS_ALIGNED
    i_end = len(ests) - 1
    err = [np.linalg.norm(ests[i].T_E_O[:3, 3] - drive.p_E_O[i]) for i in range(len(ests))]
    i89 = int(np.searchsorted(drive.kf_stamps, 89 * 10**9))
    # the position error against the reported covariance (in O's axes): NEES ~ χ²(3).
    # Measured at 546e785: 1.83 m, NEES 5.27 after 60 s of VWO drift (~600 m; the bound
    # reaches 4.2 m there, was a bare 10 m); 0.43 m, NEES 2.73 at the end
    def nees(i: int) -> float:
        e = ests[i].T_E_O[:3, :3].T @ (drive.p_E_O[i] - ests[i].T_E_O[:3, 3])
        return float(e @ np.linalg.solve(ests[i].covariance[3:, 3:], e))

    assert nees(i89) < chi2.ppf(0.999, 3) and nees(i_end) < chi2.ppf(0.999, 3)
    # recovered after the outage: the NEES bound reaches 1.39 m at the end (vertical sigma
    # 0.35 m), so the recorded baseline stays too: 0.43 m measured, 1 m (2.3x)
    assert err[i_end] < 1.0
    d = be.diagnostics()
    assert d["gps_used"] > 200 and d["gps_rejected"] < 0.1 * d["gps_used"]
    sig = [math.sqrt(e.covariance[3, 3] + e.covariance[4, 4]) for e in ests]
    assert sig[i89] > 3 * sig[int(np.searchsorted(drive.kf_stamps, 29 * 10**9))]


def test_full_3dof_extrinsic_runs():
    drive = make_drive(SynthConfig(duration_s=30.0, seed=4, camera=False))
    be = run(drive, MsckfConfig(extrinsic=ExtrinsicParam.FULL,
                                init=InitConfig(yaw_error_deg=20.0, perturbed_sigma_deg=20.0)))
    h = be.extrinsic_history()
    s0 = np.array([h[0].yaw_sigma_rad, h[0].pitch_sigma_rad, h[0].roll_sigma_rad])
    s1 = np.array([h[-1].yaw_sigma_rad, h[-1].pitch_sigma_rad, h[-1].roll_sigma_rad])
    assert np.all(np.isfinite(s1)) and np.all(s1 < s0)
    ni = be.nees_inputs()
    assert ni is not None and ni.P_ext.shape == (3, 3)
    helper.check_psd(be.state.cov())        # type: ignore[union-attr]
    # convergence of the rotation error is reported, not asserted (Sec. IV: unobservable)
    err = so3_log(drive.R_E_V.T @ ni.R_E_V)
    print("3-DoF final rotation error (deg):", np.degrees(err), "sigma (deg):",
          np.degrees(s1))


@pytest.mark.slow
def test_nees_of_pose_and_yaw_within_chi2_bounds():
    """gps-vwo with camera: M runs, each its own drive, yaw start error ~ N(0, 5°)."""
    M, s0 = 8, 5.0
    nees_pose, nees_yaw = [], []
    for run_i in range(M):
        rng = np.random.default_rng(1000 + run_i)
        drive = make_drive(SynthConfig(duration_s=25.0, seed=1000 + run_i))
        init = InitConfig(yaw_error_deg=float(rng.normal(0.0, s0)), perturbed_sigma_deg=s0)
        cfg = MsckfConfig(gps=WHITE, init=init)   # white fixes
        be = MsckfBackend(drive.calibration, cfg, origin=drive.origin,
                          initial_extrinsic=(drive.R_E_V, drive.p_E_V))
        k, ep, ey = -1, [], []
        for ev in drive.events:
            be.process(ev)
            if not isinstance(ev, KeyframeEvent):
                continue
            k += 1
            ni = be.nees_inputs()
            R, p = drive.T_V_O_true(k)
            e = np.concatenate([so3_log(ni.R_V_O.T @ R), p - ni.p_V_O])
            ep.append(float(e @ np.linalg.solve(ni.P_pose, e)))
            if ni.P_ext.size:
                dy = (ni.ypr_E_V[0] - math.radians(drive.config.yaw0_deg) + math.pi) % (
                    2 * math.pi) - math.pi
                ey.append(dy**2 / float(ni.P_ext[0, 0]))
            else:
                ey.append(np.nan)
        nees_pose.append(ep)
        nees_yaw.append(ey)
    for nees, dof in ((np.array(nees_pose), 6), (np.array(nees_yaw), 1)):
        avg = np.nanmean(nees[:, 10:], axis=0)        # from 1 s on
        lo, hi = chi2.ppf([0.025, 0.975], M * dof) / M
        print(f"ANEES dof={dof}: time mean {avg.mean():.2f} in [{lo:.2f}, {hi:.2f}], "
              f"{np.mean((avg > lo) & (avg < hi)):.0%} of keyframes inside")
        assert lo < avg.mean() < hi
        assert np.mean((avg > lo) & (avg < hi)) > 0.8


def test_gps_events_before_a_keyframe_and_unplaceable_are_counted(city):
    be = MsckfBackend(city.calibration, MsckfConfig(), origin=city.origin)
    gps = [e for e in city.events if isinstance(e, GpsEvent)]
    be.process(gps[0])
    assert be.diagnostics()["gps_before_first_keyframe"] == 1
    kf = [e for e in city.events if isinstance(e, KeyframeEvent)]
    be.process(kf[0])
    stale = GpsEvent(gps[5].fix, 123, WheelDelta.identity(123))
    be.process(stale)
    assert be.diagnostics()["gps_unplaceable"] == 1
    with pytest.raises(TypeError):
        be.process("not an event")  # type: ignore[arg-type]


def test_a_numerical_failure_in_an_update_is_skipped_and_counted(city, city_runs,
                                                                monkeypatch):
    """A visual or GPS update whose innovation covariance cannot be factored leaves the
    state untouched; the filter counts it and keeps running (no exception escapes)."""
    import gpsvwo.backends.msckf.filter as flt
    from gpsvwo.errors import NumericalError

    calls = {"n": 0}
    real_visual = flt.visual_update

    def flaky_visual(*a, **k):
        calls["n"] += 1
        if calls["n"] % 3 == 0:
            raise NumericalError("innovation covariance is not positive definite (test)")
        return real_visual(*a, **k)

    real_iter = flt.helper.iterated_update

    def flaky_iter(*a, **k):
        calls["n"] += 1
        if calls["n"] % 5 == 0:
            raise NumericalError("innovation covariance is not positive definite (test)")
        return real_iter(*a, **k)

    monkeypatch.setattr(flt, "visual_update", flaky_visual)
    monkeypatch.setattr(flt.helper, "iterated_update", flaky_iter)
    cfg = MsckfConfig(gps=WHITE, visual=VisualConfig(pixel_sigma_px=CITY.pixel_sigma_px))
    be, ests = run_estimates(city, cfg, truth=False)
    d = be.diagnostics()
    assert d["visual_numerical_skipped"] > 0 and d["gps_numerical_skipped"] > 0
    assert len(ests) > 0.9 * len(city.kf_stamps)
    a, _ = ate(city, ests)
    # against the same run without failures (city_runs' gps-vwo: same config, no truth):
    # measured 1.06 m against 0.96 m at 546e785 (was a bare < 5 m)
    clean, _ = ate(city, city_runs["gps-vwo"][1])
    assert np.isfinite(a) and a < 1.5 * clean, (a, clean)
