"""The GTSAM fixed-lag smoother back-end: factor Jacobians, variants, convergence, failure guards.

Scenario tests run on ``gpsvwo.testing.drive``'s synthetic drives (independent of the
simulator), the same data the MSCKF tests use, so the two back-ends are compared side by side.
"""

from __future__ import annotations

import math
import subprocess
import sys
from collections.abc import Iterator
from dataclasses import replace

import gtsam
import numpy as np
import pytest
from scipy.stats import chi2

from gpsvwo.alignment import align_se3
from gpsvwo.backends.base import Backend, ExtrinsicParam, Variant, get_backend
from gpsvwo.backends.config import InitConfig, VisualConfig
from gpsvwo.backends.msckf import MsckfBackend, MsckfConfig
from gpsvwo.backends.msckf.models import extrinsic_second_order_cov
from gpsvwo.backends.smoother import SmootherBackend, SmootherConfig
from gpsvwo.backends.smoother.backend import YAW_KEY, pose_key
from gpsvwo.backends.smoother.factors import (
    antenna_in_keyframe,
    floor_covariance,
    gps_fixed_factor,
    gps_yaw_error,
    gps_yaw_factor,
    rot_pr,
    wrap_angle,
    yaw_second_order_cov,
    yaw_sigma_of_rotation_cov,
    yaw_translation_cov,
)
from gpsvwo.backends.smoother.marginal import dense_marginal
from gpsvwo.blas import single_threaded_blas
from gpsvwo.config import from_dict
from gpsvwo.errors import ConfigError
from gpsvwo.frontend.events import GpsEvent, KeyframeEvent, WheelDelta
from gpsvwo.geometry import (
    rot_from_ypr,
    se3_retract,
    so3_exp,
    ypr_from_rot,
)
from gpsvwo.testing import LazyMap, assert_close_ulps, numerical_jacobian
from gpsvwo.testing.drive import SynthConfig, SynthDrive, make_drive
from gpsvwo.types import EstimateStatus


@pytest.fixture(scope="module", autouse=True)
def _one_blas_thread() -> Iterator[None]:
    """Small matrices: OpenBLAS threads only cost (see gpsvwo.blas.single_threaded_blas)."""
    with single_threaded_blas():
        yield


# --------------------------------------------------------------------------- helpers
def T_of(R: np.ndarray, p: np.ndarray) -> np.ndarray:
    T = np.eye(4)
    T[:3, :3], T[:3, 3] = R, p
    return T


def run(drive: SynthDrive, cfg: SmootherConfig | MsckfConfig, truth: bool = True
        ) -> tuple[Backend, list]:
    cls = SmootherBackend if isinstance(cfg, SmootherConfig) else MsckfBackend
    be = cls(drive.calibration, cfg, origin=drive.origin,  # type: ignore[arg-type]
             initial_extrinsic=(drive.R_E_V, drive.p_E_V) if truth else None)
    ests = []
    for ev in drive.events:
        e = be.process(ev)
        if e is not None:
            ests.append(e)
    return be, ests


def ate(drive: SynthDrive, ests: list) -> tuple[float, float]:
    """(unaligned RMSE in E, SE(3)-aligned RMSE) of O over the keyframes estimated in E."""
    P = np.array([e.T_E_O[:3, 3] for e in ests if e.frame == "E"])
    T = np.array([drive.p_E_O[i] for i, e in enumerate(ests) if e.frame == "E"])
    raw = float(np.sqrt(np.mean(np.sum((P - T) ** 2, axis=1))))
    al = align_se3(P, T)
    return raw, float(np.sqrt(np.mean(np.sum((al.apply(P) - T) ** 2, axis=1))))


def yaw_error_deg(be: Backend, drive: SynthDrive) -> float:
    h = be.extrinsic_history()[-1]
    return (math.degrees(h.yaw_rad) - drive.config.yaw0_deg + 180.0) % 360.0 - 180.0


# --------------------------------------------------------------------------- config
def test_config_validates_and_loads_from_dict():
    cfg = from_dict(SmootherConfig, {"variant": "gps-vwo-fixed", "lag_s": 3.0,
                                     "smoother": "batch", "gps_robust": "cauchy"})
    assert cfg.variant is Variant.GPS_VWO_FIXED and cfg.lag_s == 3.0 and not cfg.estimates_yaw
    assert cfg.extrinsic is ExtrinsicParam.YAW          # the yaw only, not a key
    for bad, key in (({"lag_s": 0.0}, "smoother.lag_s"), ({"smoother": "lm"}, "smoother.smoother"),
                     ({"gps_robust": "tukey"}, "smoother.gps_robust"),
                     ({"gps": {"chi2_prob": 0.0}}, "gps.chi2_prob"),
                     ({"init": {"yaw_error_deg": 200.0}}, "init.yaw_error_deg"),
                     ({"planar_sigma_rad": -1.0}, "smoother.planar_sigma_rad"),
                     ({"visual": {"min_observations": 1}}, "visual.min_observations"),
                     ({"extrinsic": "pitch"}, "valid keys")):
        with pytest.raises(ConfigError, match=key.replace(".", r"\.")):
            from_dict(SmootherConfig, bad)


def test_registered_lazily_and_wired_into_the_run_config():
    be = get_backend("smoother")(make_drive(SynthConfig(duration_s=1.0)).calibration)
    assert isinstance(be, Backend) and isinstance(be, SmootherBackend)
    code = ("import sys, gpsvwo.run_config as r, gpsvwo.backends.base as b; "
            "assert r.Config().smoother.lag_s > 0; assert 'smoother' in b.available(); "
            "assert 'gtsam' not in sys.modules, 'gtsam imported at start-up'")
    subprocess.run([sys.executable, "-c", code], check=True)


def test_cli_overrides_reach_the_smoother_section():
    import argparse

    from gpsvwo.commands.run import add_arguments, build_config

    p = argparse.ArgumentParser()
    add_arguments(p)
    args = p.parse_args(["DS", "--out", "X", "--backend", "smoother", "--variant", "vwo",
                         "--init-yaw-error-deg", "30"])
    cfg = build_config(args)
    assert cfg.backend == "smoother" and cfg.smoother.variant is Variant.VWO
    assert cfg.smoother.init.yaw_error_deg == 30.0
    with pytest.raises(ConfigError, match="yaw only"):
        build_config(p.parse_args(["DS", "--out", "X", "--backend", "smoother",
                                   "--extrinsic", "pitch"]))


def test_perturbed_start_without_truth_fails_clearly():
    cal = make_drive(SynthConfig(duration_s=1.0)).calibration
    with pytest.raises(ConfigError, match="initial_extrinsic"):
        SmootherBackend(cal, SmootherConfig(init=InitConfig(yaw_error_deg=10.0)))


# --------------------------------------------------------------------------- factors
def _check_gps_yaw_error(rng: np.random.Generator) -> None:
    T = T_of(so3_exp(rng.normal(size=3)), rng.normal(size=3) * 20.0)
    v = rng.normal(size=3)
    yaw, pitch, roll = rng.uniform(-math.pi, math.pi), *rng.normal(size=2) * 0.1
    R_pr, p_E_V, z = rot_pr(pitch, roll), rng.normal(size=3), rng.normal(size=3) * 10
    assert_close_ulps(R_pr, rot_from_ypr(0.0, pitch, roll))

    def e(X: np.ndarray, y: float, w: np.ndarray) -> np.ndarray:
        return gps_yaw_error(z, X[:3, :3], X[:3, 3], w, y, R_pr, p_E_V).e

    g = gps_yaw_error(z, T[:3, :3], T[:3, 3], v, yaw, R_pr, p_E_V)
    h = p_E_V + rot_from_ypr(yaw, pitch, roll) @ (T[:3, 3] + T[:3, :3] @ v)
    np.testing.assert_allclose(g.e, h - z, atol=1e-12)
    Hp = numerical_jacobian(lambda X: e(X, yaw, v), T, retract=se3_retract)
    Hy = numerical_jacobian(lambda y: e(T, y, v), yaw)
    Hv = numerical_jacobian(lambda w: e(T, yaw, w), v)
    np.testing.assert_allclose(g.H_e_D_pose, Hp, atol=1e-6)
    np.testing.assert_allclose(g.H_e_D_yaw, Hy, atol=1e-6)
    np.testing.assert_allclose(g.H_e_D_v, Hv, atol=1e-6)


def test_gps_yaw_error_jacobians(seeded_rng):
    for _ in range(5):
        _check_gps_yaw_error(seeded_rng)


def test_antenna_in_keyframe_jacobian(seeded_rng):
    D = T_of(so3_exp(seeded_rng.normal(size=3) * 0.1), seeded_rng.normal(size=3))
    p_O_G = np.array([-0.32, 0.0, 1.75])
    v, H = antenna_in_keyframe(D[:3, :3], D[:3, 3], p_O_G)
    np.testing.assert_allclose(v, D[:3, 3] + D[:3, :3] @ p_O_G)
    Hn = numerical_jacobian(lambda X: antenna_in_keyframe(X[:3, :3], X[:3, 3], p_O_G)[0], D,
                            retract=se3_retract)
    np.testing.assert_allclose(H, Hn, atol=1e-7)


def test_custom_factor_linearizes_to_the_analytic_jacobians(seeded_rng):
    rng = seeded_rng
    T = T_of(so3_exp(rng.normal(size=3)), rng.normal(size=3) * 5.0)
    v, z, p_E_V = rng.normal(size=3), rng.normal(size=3), rng.normal(size=3)
    R_pr, yaw = rot_pr(0.02, -0.03), 0.4
    f = gps_yaw_factor(1, 2, z, v, R_pr, p_E_V, gtsam.noiseModel.Unit.Create(3))
    vals = gtsam.Values()
    vals.insert(1, gtsam.Pose3(gtsam.Rot3(T[:3, :3]), T[:3, 3]))
    vals.insert(2, np.array([yaw]))
    A, b = f.linearize(vals).jacobian()
    g = gps_yaw_error(z, T[:3, :3], T[:3, 3], v, yaw, R_pr, p_E_V)
    np.testing.assert_allclose(A, np.hstack([g.H_e_D_pose, g.H_e_D_yaw]), atol=1e-12)
    np.testing.assert_allclose(b, -g.e, atol=1e-12)
    # the built-in constant-yaw factor is the same error, rotated into V
    R_E_V = rot_from_ypr(yaw, 0.02, -0.03)
    fa = gps_fixed_factor(1, z, v, R_E_V, p_E_V, np.eye(3), "none", 1.0)
    np.testing.assert_allclose(fa.unwhitenedError(vals), R_E_V.T @ g.e, atol=1e-12)
    Aa, _ = fa.linearize(vals).jacobian()
    np.testing.assert_allclose(Aa, R_E_V.T @ g.H_e_D_pose, atol=1e-12)


def test_yaw_translation_cov_keeps_the_cross_covariance(seeded_rng):
    rng = seeded_rng
    L = rng.normal(size=(6, 6))
    C = L @ L.T * 1e-2
    for pitch, roll in ((0.0, 0.0), (0.05, -0.08)):
        R = rot_from_ypr(1.1, pitch, roll)
        C4 = yaw_translation_cov(R, C)
        assert C4[0, 0] == pytest.approx(yaw_sigma_of_rotation_cov(R, C[:3, :3]) ** 2)
        assert_close_ulps(C4[1:, 1:], C[3:, 3:])
        if pitch == 0.0:
            # a level R: the yaw is the rotation about z, so its cross terms are C's row 2
            assert_close_ulps(C4[0, 1:], C[2, 3:], scale=C)
        # Monte Carlo: the yaw of R Exp(δθ) against δt
        S = rng.multivariate_normal(np.zeros(6), C, size=20000)
        yaws = np.array([ypr_from_rot(R @ so3_exp(s[:3]))[0] for s in S]) - 1.1
        emp = np.cov(np.column_stack([yaws, S[:, 3:]]).T)
        np.testing.assert_allclose(C4, emp, atol=3e-3 + 0.05 * np.abs(C4).max())


def test_second_order_term_and_yaw_sigma(seeded_rng):
    rng = seeded_rng
    R_E_V, p_V_G, s = rot_from_ypr(0.3, 0.05, -0.02), rng.normal(size=3) * 20, 0.4
    axis = (rot_from_ypr(0.0, 0.05, -0.02)).T @ np.array([0.0, 0.0, 1.0])
    ref = extrinsic_second_order_cov(R_E_V, p_V_G, axis[:, None], np.array([[s * s]]))
    # the MSCKF's general formula, with the yaw axis, has the same leading term
    np.testing.assert_allclose(yaw_second_order_cov(R_E_V, p_V_G, s), ref, rtol=0.05,
                               atol=1e-3 * np.abs(ref).max())
    # the yaw sigma of a rotation covariance: Monte Carlo through the angles
    C = np.diag([1e-4, 4e-4, 9e-4])
    n = 20000
    ys = [wrap_angle(math.atan2(M[1, 0], M[0, 0]) - 0.3) for M in
          (R_E_V @ so3_exp(d) for d in rng.multivariate_normal(np.zeros(3), C, n))]
    assert yaw_sigma_of_rotation_cov(R_E_V, C) == pytest.approx(np.std(ys), rel=0.03)


def test_floor_covariance_makes_singular_covariances_usable():
    C = floor_covariance(np.zeros((6, 6)), 1e-12)
    assert np.all(np.linalg.eigvalsh(C) >= 1e-12 * 0.999)
    S = np.diag([1.0, 2.0, 3.0])
    np.testing.assert_array_equal(floor_covariance(S, 1e-9), S)
    assert wrap_angle(3 * math.pi) == pytest.approx(math.pi)
    assert wrap_angle(-math.pi / 2 - 2 * math.pi) == pytest.approx(-math.pi / 2)


# --------------------------------------------------------------------------- drives
CITY = SynthConfig(duration_s=60.0, seed=7, landmarks_per_m=0.3, pixel_sigma_px=1.5,
                   q_rot=(1e-4, 1e-4, 4e-5), q_pos=(4e-3, 4e-3, 4e-4))
"""The MSCKF tests' city drive: ~500 m with turns, sparse landmarks, 1 m GPS noise."""


@pytest.fixture(scope="module")
def city() -> SynthDrive:
    return make_drive(CITY)


def white_gps(cfg):
    """``cfg`` without the GPS bias model, where the config has one (the drives' GPS here is
    white: the matched model; tests/test_smoother_bias.py covers the biased case)."""
    return replace(cfg, gps=replace(cfg.gps, bias=replace(cfg.gps.bias, tau_s=0.0)))


@pytest.fixture(scope="module")
def city_runs(city: SynthDrive) -> LazyMap:
    s = white_gps(SmootherConfig(visual=VisualConfig(pixel_sigma_px=CITY.pixel_sigma_px)))
    m = white_gps(MsckfConfig(visual=VisualConfig(pixel_sigma_px=CITY.pixel_sigma_px)))
    # each run is made when a test first asks for it (the msckf's only by a slow test)
    return LazyMap({"smoother": lambda: run(city, s, truth=False),
                    "msckf": lambda: run(city, m, truth=False),
                    "vwo": lambda: run(city, replace(s, variant=Variant.VWO), truth=False),
                    "fixed": lambda: run(city, replace(s, variant=Variant.GPS_VWO_FIXED),
                                         truth=False)})


@pytest.mark.slow
def test_ate_is_at_least_as_good_as_the_msckf(city, city_runs):
    s_raw, s_al = ate(city, city_runs["smoother"][1])
    m_raw, m_al = ate(city, city_runs["msckf"][1])
    print(f"smoother ATE {s_raw:.3f} (aligned {s_al:.3f}); msckf {m_raw:.3f} ({m_al:.3f})")
    assert s_al <= 1.1 * m_al and s_raw <= 1.1 * m_raw
    be = city_runs["smoother"][0]
    d = be.diagnostics()
    assert d["smart_factors"] > 1000 and d["gps_used"] > 200 and not d["failures"]
    # measured -0.02 deg against a 0.20 deg sigma at 546e785 (the bound had + 0.2 deg, not
    # needed)
    assert abs(yaw_error_deg(be, city)) < 3.0 * math.degrees(be.extrinsic_history()[-1]
                                                              .yaw_sigma_rad)


def test_variants_and_statuses(city, city_runs):
    be, ests = city_runs["smoother"]
    info = be.diagnostics()["init"]
    assert info["method"].startswith("alignment") and info["fixes"] >= 10
    assert ests[0].frame == "V" and ests[0].status is EstimateStatus.VWO_ONLY
    assert ests[-1].frame == "E" and ests[-1].status is EstimateStatus.GPS_ALIGNED
    assert np.isfinite(ests[-1].yaw_sigma_rad) and ests[-1].yaw_sigma_rad < math.radians(1)
    for e in ests:
        assert np.all(np.linalg.eigvalsh(e.covariance) > -1e-12)
    vwo = city_runs["vwo"][0].diagnostics()
    assert vwo["gps_used"] == 0 and vwo["gps_not_fused"] > 200
    fixed = city_runs["fixed"][0].extrinsic_history()
    assert all(np.isnan(h.yaw_sigma_rad) for h in fixed)
    assert len({h.yaw_rad for h in fixed}) == 1                  # held constant
    # GPS helps: fused beats VWO alone in E (unaligned; VWO's shape alone is already good)
    assert ate(city, city_runs["smoother"][1])[0] < 0.5 * ate(city, city_runs["vwo"][1])[0]
    # the window stays bounded and the yaw is never marginalized
    ts = {int(k) for k in be.smoother.timestamps().keys()}
    assert YAW_KEY in ts and len(ts) <= 13
    n_slots = be.smoother.getFactors().size()       # slots reused, not grown (~9000 otherwise)
    print("factor slots", n_slots)
    assert n_slots < 1000
    assert set(be.window_poses().values()) <= ts               # bookkeeping matches gtsam


@pytest.mark.parametrize("e0", [-120.0, 120.0])
def test_yaw_converges_from_120_deg_only_when_estimated(e0):
    drive = make_drive(SynthConfig(duration_s=30.0, seed=11, camera=False))
    be, _ = run(drive, SmootherConfig(init=InitConfig(yaw_error_deg=e0)))
    h = be.extrinsic_history()
    # measured 0.57-0.60 deg against a 0.39 deg sigma (from ~100 deg) at 546e785; the
    # bound was 3 sigma + 0.2 deg, the 0.2 is not needed. The sigma's own 1 deg is the
    # convergence asked for (2.5x the measured)
    assert abs(yaw_error_deg(be, drive)) < 3 * math.degrees(h[-1].yaw_sigma_rad)
    assert math.degrees(h[-1].yaw_sigma_rad) < 1.0 < math.degrees(h[0].yaw_sigma_rad)
    assert be.diagnostics()["poses_held_max"] > 0            # held while converging
    fixed, _ = run(drive, SmootherConfig(variant=Variant.GPS_VWO_FIXED,
                                         init=InitConfig(yaw_error_deg=e0)))
    assert abs(yaw_error_deg(fixed, drive) - e0) < 1e-9       # never estimated


@pytest.mark.slow
def test_a_levelled_off_yaw_sigma_releases_the_held_gps_poses():
    """A yaw sigma that stops shrinking above the threshold ends the hold (the Husky case).

    The threshold is set below what this camera-less drive can reach, so only the stall
    test can call the yaw converged: with it the held keyframes are released and the
    window stays small; without it (``converged_yaw_stall_s: 0``) up to ``HOLD_MAX_POSES``
    keyframes stay in the window to the end.
    """
    drive = make_drive(SynthConfig(duration_s=70.0, seed=12, camera=False))
    cfg = SmootherConfig(converged_yaw_sigma_deg=0.01, converged_yaw_stall_s=20.0)
    stall, _ = run(drive, cfg)
    hold, _ = run(drive, replace(cfg, converged_yaw_stall_s=0.0))
    ds, dh = stall.diagnostics(), hold.diagnostics()
    assert ds["yaw_sigma_stalls"] >= 1 and dh["yaw_sigma_stalls"] == 0
    assert dh["poses_in_window"] > 100 > 30 > ds["poses_in_window"]
    # the released fixes cost the yaw nothing measurable
    assert abs(yaw_error_deg(stall, drive)) < abs(yaw_error_deg(hold, drive)) + 0.2
    with pytest.raises(ConfigError, match="converged_yaw_stall_ratio"):
        SmootherConfig(converged_yaw_stall_ratio=1.0)


def test_gps_jump_is_rejected_and_counted():
    jumpy = make_drive(SynthConfig(duration_s=30.0, seed=3, camera=False,
                                   gps_jump=(20.0, (100.0, 0.0, 0.0))))
    t_jump = int(jumpy.gps_stamps[np.argmin(np.abs(jumpy.gps_stamps - 20 * 10**9))])
    dropped = replace(jumpy, events=[e for e in jumpy.events if not (
        isinstance(e, GpsEvent) and e.fix.stamp_ns == t_jump)])
    cfg = SmootherConfig(init=InitConfig(yaw_error_deg=2.0, perturbed_sigma_deg=5.0))
    be_j, est_j = run(jumpy, cfg)
    be_d, est_d = run(dropped, cfg)
    assert be_j.diagnostics()["gps_rejected"] == be_d.diagnostics()["gps_rejected"] + 1
    np.testing.assert_allclose(est_j[-1].T_E_O, est_d[-1].T_E_O, atol=1e-6)


@pytest.mark.slow
def test_survives_a_60_s_gps_outage():
    drive = make_drive(SynthConfig(duration_s=110.0, seed=5, outage_s=(30.0, 90.0),
                                   landmarks_per_m=0.5))
    # white GPS: the matched model has no bias. With the bias on, the drift of the outage is
    # taken for bias after it (sigma 2.8 m after 60 s) and is worked off over tau instead:
    # tests/test_smoother_bias.py::test_bias_model_after_an_outage
    init = InitConfig(yaw_error_deg=5.0, perturbed_sigma_deg=10.0)
    be, ests = run(drive, white_gps(SmootherConfig(init=init)))
    st = {e.stamp_ns // 10**9: e.status for e in ests}
    assert st[25] is EstimateStatus.GPS_ALIGNED
    assert st[60] is EstimateStatus.DEGRADED and st[89] is EstimateStatus.DEGRADED
    assert st[105] is EstimateStatus.GPS_ALIGNED
    err = np.array([np.linalg.norm(e.T_E_O[:3, 3] - drive.p_E_O[i])
                    for i, e in enumerate(ests)])
    i89 = int(np.searchsorted(drive.kf_stamps, 89 * 10**9))
    i95 = int(np.searchsorted(drive.kf_stamps, 95 * 10**9))
    # VWO drift over 60 s (~600 m), then recovered: on this seed the MSCKF gets 2.25 m and
    # 0.42 m RMS, the smoother 2.18 m and 0.97 m (its slower recovery: docs/smoother.md).
    # The position error against the reported covariance (O's axes): NEES ~ χ²(3) at 89 s
    # (measured 5.44 at 546e785; the bound reaches 5.3 m there, was a bare 10 m) and at
    # every keyframe from 95 s on (max 7.07)
    def nees(i: int) -> float:
        e = ests[i].T_E_O[:3, :3].T @ (drive.p_E_O[i] - ests[i].T_E_O[:3, 3])
        return float(e @ np.linalg.solve(ests[i].covariance[3:, 3:], e))

    assert nees(i89) < chi2.ppf(0.999, 3)
    assert max(nees(i) for i in range(i95, len(ests))) < chi2.ppf(0.999, 3)
    # the end error: a recorded baseline (the NEES bound reaches 2.7 m there): 1.18 m
    # measured at 546e785, 1.5 m (1.27x)
    assert np.sqrt(np.mean(err[i95:] ** 2)) < 0.5 * err[i89] and err[-1] < 1.5
    sig = [math.sqrt(e.covariance[3, 3] + e.covariance[4, 4]) for e in ests]
    assert sig[i89] > 3 * sig[int(np.searchsorted(drive.kf_stamps, 29 * 10**9))]
    assert not be.diagnostics()["failures"]


def _fail_once_at(be: SmootherBackend, n: int) -> None:
    """Make the n-th next smoother update raise gtsam's IndeterminantLinearSystem message."""
    real = be.smoother
    calls = {"n": 0}

    class Failing:
        def __getattr__(self, name):
            return getattr(real, name)

        def update(self, *a):
            calls["n"] += 1
            if calls["n"] == n:
                raise RuntimeError("Indeterminant linear system detected while working near "
                                   "variable 8646911284551352322 (Symbol: x2).")
            return real.update(*a)

    be.smoother = Failing()


@pytest.mark.slow
def test_recovers_from_failures_without_crashing(set_constant):
    drive = make_drive(SynthConfig(duration_s=40.0, seed=2, landmarks_per_m=0.5))
    ref, ref_ests = run(drive, SmootherConfig(init=InitConfig(yaw_error_deg=3.0)))
    be = SmootherBackend(drive.calibration, SmootherConfig(init=InitConfig(yaw_error_deg=3.0)),
                         origin=drive.origin, initial_extrinsic=(drive.R_E_V, drive.p_E_V))
    ests, n_kf = [], 0
    for ev in drive.events:
        if isinstance(ev, KeyframeEvent):
            n_kf += 1
            if n_kf == 150:                       # a mocked failure inside gtsam
                _fail_once_at(be, 1)
            if n_kf == 250:                       # a real one: a rank-deficient new key
                k = pose_key(10**6)
                g, v = gtsam.NonlinearFactorGraph(), gtsam.Values()
                v.insert(k, gtsam.Pose3())
                g.add(gtsam.GPSFactor(k, np.zeros(3), gtsam.noiseModel.Isotropic.Sigma(3, 1.0)))
                be.add_to_next_update(g, v)
            if n_kf == 300:                       # a key without any factor
                v = gtsam.Values()
                v.insert(pose_key(10**6 + 1), gtsam.Pose3())
                be.add_to_next_update(values=v)
        e = be.process(ev)
        if e is not None:
            ests.append(e)
    d = be.diagnostics()
    print(d["failures"], d["recoveries"])
    assert d["recoveries"] == 2 and d["orphan_keys_guarded"] == 1
    assert any("RuntimeError" in k for k in d["failures"])
    assert len(ests) == len(ref_ests)
    assert sum(e.status is EstimateStatus.DEGRADED for e in ests) >= 2
    assert ate(drive, ests)[0] < 1.5 * ate(drive, ref_ests)[0] + 0.3
    # measured 0.11 deg against a 0.44 deg sigma at 546e785 (was a bare 2 deg)
    assert abs(yaw_error_deg(be, drive)) < 3.0 * math.degrees(
        be.extrinsic_history()[-1].yaw_sigma_rad)
    # no recoveries allowed: the keyframe is dead-reckoned, the next starts a fresh graph
    # (the constant is read by the recovery module since the split of the back-end)
    from gpsvwo.backends.smoother.recovery import Divergence
    set_constant(Divergence, "MAX_RECOVERIES", 0)
    dr = SmootherBackend(drive.calibration, SmootherConfig(init=InitConfig(yaw_error_deg=3.0)),
                         origin=drive.origin, initial_extrinsic=(drive.R_E_V, drive.p_E_V))
    ests_dr = []
    for i, ev in enumerate(drive.events):
        if i == len(drive.events) // 2:
            _fail_once_at(dr, 1)
        e = dr.process(ev)
        if e is not None:
            ests_dr.append(e)
    d = dr.diagnostics()
    assert d["dead_reckoning_keyframes"] == 1 and d["recoveries"] == 0
    # measured 0.23 deg against a 0.23 deg sigma at 546e785 (was a bare 2 deg)
    assert len(ests_dr) == len(ref_ests)
    assert abs(yaw_error_deg(dr, drive)) < 3.0 * math.degrees(
        dr.extrinsic_history()[-1].yaw_sigma_rad)
    assert YAW_KEY in {int(k) for k in dr.smoother.timestamps().keys()}
    assert ate(drive, ests_dr)[0] < 1.5 * ate(drive, ref_ests)[0] + 0.3


@pytest.mark.slow
def test_batch_smoother_and_planar_prior_run():
    drive = make_drive(SynthConfig(duration_s=20.0, seed=4, landmarks_per_m=0.4))
    inc, ei = run(drive, SmootherConfig(init=InitConfig(yaw_error_deg=10.0)))
    bat, eb = run(drive, SmootherConfig(smoother="batch", init=InitConfig(yaw_error_deg=10.0)))
    pla, ep = run(drive, SmootherConfig(planar_sigma_rad=0.01,
                                        init=InitConfig(yaw_error_deg=10.0)))
    a_i, a_b, a_p = ate(drive, ei)[0], ate(drive, eb)[0], ate(drive, ep)[0]
    print(f"ATE incremental {a_i:.3f} batch {a_b:.3f} planar {a_p:.3f}")
    assert a_b < 1.5 * a_i + 0.2 and a_p < 1.5 * a_i + 0.2
    # measured -0.05 deg against a 0.31 deg sigma at 546e785 (was a bare 3 deg)
    assert abs(yaw_error_deg(bat, drive)) < 3.0 * math.degrees(
        bat.extrinsic_history()[-1].yaw_sigma_rad)
    assert not bat.diagnostics()["failures"]
    # the batch smoother's dense-QR marginal equals gtsam.Marginals where that works
    key = bat.latest_key
    ref = gtsam.Marginals(bat.smoother.getFactors(), bat.smoother.calculateEstimate())
    np.testing.assert_allclose(dense_marginal(bat.smoother, [key, YAW_KEY], 1),
                               ref.jointMarginalCovariance([key, YAW_KEY]).fullMatrix(),
                               rtol=1e-6, atol=1e-12)
    # the planar prior keeps the (flat) drive's height at 0: within the reported height
    # sigma (χ²(1) 99.9%, 3.29 sigma) at every estimate in E (max 1.76 sigma, 0.020 m at
    # 546e785), and at most half the incremental run's height error (0.073 m). The old
    # bare 1 m could not fail: without the prior the height error is 0.07 m
    def dz(e, i: int) -> float:
        return abs(e.T_E_O[2, 3] - drive.p_E_O[i, 2])

    for i, e in enumerate(ep):
        if e.frame == "E":
            R = e.T_E_O[:3, :3]
            var_z = (R @ e.covariance[3:, 3:] @ R.T)[2, 2]
            assert dz(e, i) ** 2 < chi2.ppf(0.999, 1) * var_z, (i, dz(e, i), var_z)
    assert max(dz(e, i) for i, e in enumerate(ep)) < 0.5 * max(
        dz(e, i) for i, e in enumerate(ei))


def test_gps_events_before_a_keyframe_and_unplaceable_are_counted(city):
    be = SmootherBackend(city.calibration, SmootherConfig(), origin=city.origin)
    gps = [e for e in city.events if isinstance(e, GpsEvent)]
    be.process(gps[0])
    assert be.diagnostics()["gps_before_first_keyframe"] == 1
    kf = [e for e in city.events if isinstance(e, KeyframeEvent)]
    assert be.process(kf[0]) is not None
    be.process(GpsEvent(gps[5].fix, 123, WheelDelta.identity(123)))
    assert be.diagnostics()["gps_unplaceable"] == 1
    assert be.process(kf[0]) is None                          # out of order
    assert be.diagnostics()["warnings"]["keyframe_out_of_order"] == 1
    with pytest.raises(TypeError):
        be.process("not an event")  # type: ignore[arg-type]


def _revision_events(dz: float) -> list[KeyframeEvent]:
    """Four keyframes 1 m apart, straight ahead; a late slip at the fourth revises the third's
    interval by a yaw of ``dz`` (its pass-on ``wheel`` carries ``dz`` and its own 0.01)."""
    from gpsvwo.frontend.events import FeatureObservations, WheelRevision
    from gpsvwo.frontend.frontend import slip_corrected

    sig, frac = 0.0075, 0.2
    C = np.diag([1e-6, 1e-6, 1e-4, 1e-3, 1e-3, 1e-3])

    def d(i: int) -> WheelDelta:
        return WheelDelta(i * 10**8, (i + 1) * 10**8, np.eye(3), np.array([1.0, 0, 0]), C, 1.0)

    def kf(i: int, w: WheelDelta, **kw) -> KeyframeEvent:
        return KeyframeEvent(i * 10**8, w, FeatureObservations.empty(i * 10**8), **kw)

    rev = WheelRevision(slip_corrected(d(1), dz, 1, sig, frac), dz)
    late = slip_corrected(d(2), 0.01, 2, sig, frac, extra_yaw_rad=dz)
    return [kf(0, WheelDelta.identity(0)), kf(1, d(0)), kf(2, d(1)),
            kf(3, late, wheel_slip=True, wheel_revisions=(rev,))]


def test_a_late_slip_replaces_the_wheel_factors_still_in_the_window():
    """The third interval's factor is replaced by its corrected delta and the slip keyframe's
    factor keeps only its own 0.01 rad; the last pose turns by the whole total."""
    dz = 0.03
    cal = make_drive(SynthConfig(duration_s=1.0)).calibration
    be = SmootherBackend(cal, SmootherConfig(variant=Variant.VWO, lag_s=5.0))
    for ev in _revision_events(dz):
        be.process(ev)
    yaws: dict[tuple[int, int], list[float]] = {}
    g = be.smoother.getFactors()
    for i in range(g.size()):
        f = g.at(i)
        if isinstance(f, gtsam.BetweenFactorPose3):
            k = tuple(int(x) for x in f.keys())
            yaws.setdefault(k, []).append(float(f.measured().rotation().yaw()))
    p = [pose_key(i) for i in range(4)]
    assert yaws[(p[0], p[1])] == [0.0]
    assert yaws[(p[1], p[2])] == [pytest.approx(dz)]
    assert yaws[(p[2], p[3])] == [pytest.approx(0.01)]
    assert be.diagnostics()["wheel_factors_revised"] == 1
    assert be.diagnostics()["wheel_revisions_missed"] == 0
    est = be.smoother.calculateEstimate()
    assert est.atPose3(p[3]).rotation().yaw() == pytest.approx(0.01 + dz, abs=1e-6)
    assert est.atPose3(p[2]).rotation().yaw() == pytest.approx(dz, abs=1e-6)


def test_a_revision_of_a_marginalized_interval_stays_in_the_slip_keyframe():
    """A lag shorter than the revised interval's age: its factor is gone, the revision is
    counted as missed and the slip keyframe's delta keeps the whole correction."""
    dz = 0.03
    cal = make_drive(SynthConfig(duration_s=1.0)).calibration
    be = SmootherBackend(cal, SmootherConfig(variant=Variant.VWO, lag_s=0.05))
    for ev in _revision_events(dz):
        be.process(ev)
    d = be.diagnostics()
    assert d["wheel_factors_revised"] == 0 and d["wheel_revisions_missed"] == 1
    assert be.estimate() is not None
    e = be.estimate()
    assert e is not None and e.frame == "V"          # VWO before any fix: T_E_O holds T_V_O
    yaw = float(ypr_from_rot(e.T_E_O[:3, :3])[0])
    assert yaw == pytest.approx(0.01 + dz, abs=1e-6)
