"""MSCKF: the GPS bias state, the honest alignment covariance and the divergence recovery.

* the bias enters the GPS model as ``z = h(x) + b + n``: its Jacobian is checked
  numerically, and the Gauss-Markov discretization is checked to be exact (it composes over
  any split of the interval and keeps the stationary covariance);
* the alignment covariance is the sandwich ``L C Lᵀ`` of the least-squares fit: ``L`` is
  checked against a perturbed re-solve, and the claimed yaw sigma against Monte-Carlo yaw
  errors with a Gauss-Markov GPS error (normalized RMS ~1, where white noise claims far
  too little);
* on synthetic drives (``gpsvwo.testing.drive``) whose fixes carry a Gauss-Markov bias the
  bias state lowers the ATE; a long persistent disagreement triggers one recovery (status
  DEGRADED meanwhile), and 50-500 m jumps lasting seconds are rejected without one.
"""

from __future__ import annotations

import logging
import math
from collections.abc import Iterator
from dataclasses import replace

import numpy as np
import pytest
from scipy.stats import binom, chi2

from gpsvwo.alignment import align_4dof, align_se3, alignment_covariance, alignment_gain, retract
from gpsvwo.backends.common.gps_init import AlignmentDeferred, GpsAligner
from gpsvwo.backends.config import GpsBiasConfig, GpsConfig, InitConfig, RecoveryConfig
from gpsvwo.backends.msckf import MsckfBackend, MsckfConfig
from gpsvwo.backends.msckf.models import gauss_markov_transition, gps_residual
from gpsvwo.backends.msckf.state import EXTRINSIC, GPS_BIAS, POSE
from gpsvwo.blas import single_threaded_blas
from gpsvwo.config import with_keys
from gpsvwo.errors import ConfigError
from gpsvwo.frontend.events import GpsEvent
from gpsvwo.geometry import rot_from_ypr, so3_exp, ypr_from_rot
from gpsvwo.simulation.sensors import gauss_markov
from gpsvwo.testing import assert_close_ulps, numerical_jacobian, ulp_tolerance
from gpsvwo.testing.drive import SynthConfig, SynthDrive, make_drive, with_gps_error
from gpsvwo.types import EstimateStatus

#: white fixes: the GPS bias model off (the fixes of these drives are white)
WHITE = GpsConfig(bias=GpsBiasConfig(tau_s=0.0))


@pytest.fixture(scope="module", autouse=True)
def _one_blas_thread() -> Iterator[None]:
    with single_threaded_blas():
        yield


def run(drive: SynthDrive, cfg: MsckfConfig, truth: bool = False):
    be = MsckfBackend(drive.calibration, cfg, origin=drive.origin,
                      initial_extrinsic=(drive.R_E_V, drive.p_E_V) if truth else None)
    ests = [e for e in (be.process(ev) for ev in drive.events) if e is not None]
    return be, ests


def aligned_ate(drive: SynthDrive, ests: list) -> float:
    P = np.array([e.T_E_O[:3, 3] for e in ests if e.frame == "E"])
    T = np.array([drive.p_E_O[i] for i, e in enumerate(ests) if e.frame == "E"])
    al = align_se3(P, T)
    return float(np.sqrt(np.mean(np.sum((al.apply(P) - T) ** 2, axis=1))))


def gps_aligned_ate(drive: SynthDrive) -> float:
    al = align_se3(drive.gps_E, drive.gps_true_E)
    return float(np.sqrt(np.mean(np.sum((al.apply(drive.gps_E) - drive.gps_true_E) ** 2, 1))))


# --------------------------------------------------------------------------- models
def test_gps_residual_bias_jacobian(seeded_rng):
    rng = seeded_rng
    Rk, pk = so3_exp(rng.normal(size=3)), rng.normal(size=3) * 20
    dR, dp = so3_exp(rng.normal(size=3) * 0.1), rng.normal(size=3)
    p_O_G = np.array([-0.32, 0.1, 1.75])
    R_E_V, p_E_V = rot_from_ypr(0.7, 0.1, -0.05), rng.normal(size=3)
    A = np.array([[0.0], [0.0], [1.0]])
    z, b = rng.normal(size=3) * 20, rng.normal(size=3) * 4

    def res(b_):
        return gps_residual(z, Rk, pk, dR, dp, p_O_G, R_E_V, p_E_V, A, b_).r

    g = gps_residual(z, Rk, pk, dR, dp, p_O_G, R_E_V, p_E_V, A, b)
    np.testing.assert_allclose(g.H_r_D_bias, numerical_jacobian(res, b), atol=1e-7)
    g0 = gps_residual(z, Rk, pk, dR, dp, p_O_G, R_E_V, p_E_V, A)
    np.testing.assert_allclose(g.r, g0.r - b, atol=1e-12)          # z = h(x) + b + n
    for k in ("H_r_D_pose", "H_r_D_ext", "H_r_D_delta"):
        np.testing.assert_allclose(getattr(g, k), getattr(g0, k), atol=0)  # the same operations


def test_gauss_markov_discretization_is_exact():
    sig, tau = np.array([3.0, 3.0, 5.0]), 40.0
    P1, Q1 = gauss_markov_transition(7.0, sig, tau)
    P2, Q2 = gauss_markov_transition(13.0, sig, tau)
    P, Q = gauss_markov_transition(20.0, sig, tau)
    assert_close_ulps(P2 @ P1, P)
    np.testing.assert_allclose(P2 @ Q1 @ P2.T + Q2, Q, atol=1e-12)
    S = np.diag(sig**2)
    np.testing.assert_allclose(P @ S @ P.T + Q, S, atol=1e-12)     # stationary
    np.testing.assert_allclose(P[0, 0], math.exp(-0.5), rtol=ulp_tolerance(1.0))
    I, Z = gauss_markov_transition(0.0, sig, tau)
    assert np.array_equal(I, np.eye(3)) and not Z.any()


def test_config_of_the_bias_and_the_recovery():
    assert MsckfConfig().bias_enabled
    assert not MsckfConfig(gps=WHITE).bias_enabled
    with pytest.raises(ConfigError, match=r"gps\.bias\.sigma_h_m"):
        MsckfConfig(gps=GpsConfig(bias=GpsBiasConfig(sigma_h_m=-1.0)))
    with pytest.raises(ConfigError, match=r"gps\.bias\.sigma_h_m: the bias sigmas must be > 0"):
        GpsBiasConfig(sigma_h_m=0.0)
    assert not GpsBiasConfig(sigma_h_m=0.0, tau_s=0.0).enabled   # white: no sigma needed
    assert MsckfConfig().recovery.enabled
    assert not MsckfConfig(recovery=RecoveryConfig(streak_s=0.0)).recovery.enabled
    with pytest.raises(ConfigError, match=r"recovery\.streak_s"):
        RecoveryConfig(streak_s=-1.0)


# --------------------------------------------------------------------------- alignment
def test_alignment_gain_is_the_first_order_sensitivity(seeded_rng):
    rng = seeded_rng
    src = rng.normal(0.0, 10.0, (25, 3))
    R, t = so3_exp(np.array([0.1, -0.2, 0.9])), np.array([3.0, -1.0, 2.0])
    dst = src @ R.T + t
    w = rng.uniform(0.5, 2.0, 25)
    e = rng.normal(0.0, 1e-4, (25, 3))
    est = align_se3(src, dst + e, w)
    L, r = alignment_gain(src, dst + e, est, w)
    R1, t1, _ = retract(est, np.einsum("njk,nk->j", L, e))          # truth = est ⊞ L e
    assert np.abs(R1 - R).max() < 1e-9 and np.abs(t1 - t).max() < 1e-8
    assert np.abs(est.R - R).max() > 1e-7                         # (the error was not nil)
    # independent isotropic errors: the sandwich is the classic covariance
    L0, _ = alignment_gain(src, dst, align_se3(src, dst), None)
    C_classic = alignment_covariance(src, dst, align_se3(src, dst), 1.0)
    assert_close_ulps(np.einsum("njk,nlk->jl", L0, L0), C_classic, ulps=1024)  # two solves
    flat = src * [1.0, 1.0, 0.0]
    a4 = align_4dof(flat, flat @ R.T + t)
    assert alignment_gain(flat, flat @ R.T + t, a4)[0].shape == (25, 4, 3)


def _aligner_yaw_errors(rng, bias: bool, n_trials: int, jump: float = 0.0):
    """Yaw error and claimed sigma over Monte-Carlo 20 m alignments with a GM GPS error."""
    sig_b, tau, white = np.array([4.0, 4.0, 5.0]), 40.0, np.array([1.0, 1.0, 2.0])
    t = np.arange(45) * 0.2                                       # 9 s at 5 Hz
    s = 2.2 * t
    src = np.column_stack([s, 0.04 * s**2, np.zeros_like(s)])     # gentle curve, ~20 m
    out = []
    for _ in range(n_trials):
        e = gauss_markov(rng, t, sig_b, tau) + rng.normal(0.0, white, (t.size, 3))
        if jump:
            e[20:30, 0] += jump
        al = GpsAligner(10, 20.0, "auto", bias_sigma_m=sig_b if bias else None,
                        bias_tau_s=tau if bias else None, outlier_rejection=bias,
                        variance_factor=bias)
        for i in range(t.size):
            al.add(int(t[i] * 1e9), src[i], src[i] + e[i], np.sqrt(sig_b**2 + white**2)
                   if bias else white)
        try:
            sol = al.solve()
        except AlignmentDeferred:      # the latest fix is an outlier: the filter retries
            continue
        out.append((ypr_from_rot(sol.R_E_V)[0], math.sqrt(sol.covariance[2, 2]), sol))
    assert len(out) >= 0.95 * n_trials
    return out


@pytest.mark.slow
def test_alignment_yaw_sigma_is_honest_with_a_gauss_markov_gps_error(seeded_rng):
    """Normalized yaw errors ~N(0, 1) with the bias model; white noise claims too little."""
    honest = _aligner_yaw_errors(seeded_rng, True, 300)
    z = np.array([y / s for y, s, _ in honest])
    white = _aligner_yaw_errors(seeded_rng, False, 300)
    zw = np.array([y / s for y, s, _ in white])
    print("normalized yaw RMS: bias model", np.sqrt(np.mean(z**2)), "white",
          np.sqrt(np.mean(zw**2)))
    # the sigma must not claim too little: Σz² ~ χ²(n), so the RMS stays under χ²(n)'s
    # 99.95% quantile (1.13 for n = 294; was 1.25) and the fraction inside ±1.96 over the
    # binomial(n, 0.95) 0.05% quantile (0.905; was 0.9). The other sides are recorded
    # baselines: the bias model is conservative on these 20 m tracks (measured RMS 0.856,
    # 98.3 % inside at 546e785), so 0.75 and 1.0 stay
    n = len(z)
    assert 0.75 < np.sqrt(np.mean(z**2)) < np.sqrt(chi2.ppf(0.9995, n) / n)
    assert binom.ppf(0.0005, n, 0.95) / n < np.mean(np.abs(z) < 1.96) <= 1.0
    assert np.sqrt(np.mean(zw**2)) > 2.0
    # the fit absorbs the bias common to its fixes (t̂ = t + b̄, so δt = t - t̂ = -b̄): the
    # bias state starts anti-correlated with the translation error
    sol = honest[0][2]
    assert sol.bias_cross is not None and sol.bias_cross.shape == (6, 3)
    assert np.all(np.diag(sol.bias_cross[3:]) < -0.5 * 16.0)


def test_alignment_drops_a_multipath_jump(seeded_rng):
    res = _aligner_yaw_errors(seeded_rng, True, 20, jump=30.0)       # fixes 20-29 jump
    assert all(sol.outliers >= 10 for _, _, sol in res)
    # a recorded baseline: measured 14.5 deg at 546e785 (sigmas up to 7.9 deg: a bound
    # from them would be looser)
    assert max(abs(math.degrees(y)) for y, _, _ in res) < 20.0
    # Σz² ~ χ²(n): the RMS under χ²(n)'s 99.9% quantile. The bare 1.5 was this bound for
    # n = 20; 19 alignments solve here (one is deferred), 1.52 (measured 0.72)
    z = np.array([y / s for y, s, _ in res])
    assert np.sqrt(np.mean(z**2)) < np.sqrt(chi2.ppf(0.999, len(z)) / len(z))


@pytest.mark.slow
def test_alignment_waits_for_a_small_yaw_sigma(seeded_rng):
    """``max_yaw_sigma_deg``: deferred while the yaw sigma is large, solved once the track
    is long enough, and solved anyway past ``max_distance_m``."""
    sig_b, tau, white = np.array([4.0, 4.0, 5.0]), 40.0, np.array([1.0, 1.0, 2.0])
    t = np.arange(400) * 0.2                                      # 80 s at 5 Hz, 2.2 m/s
    s = 2.2 * t
    src = np.column_stack([s, 0.002 * s**2, np.zeros_like(s)])
    e = gauss_markov(seeded_rng, t, sig_b, tau) + seeded_rng.normal(0.0, white, (t.size, 3))

    def first_solution(**kw):
        al = GpsAligner(10, 20.0, "4dof", bias_sigma_m=sig_b, bias_tau_s=tau, **kw)
        for i in range(t.size):
            al.add(int(t[i] * 1e9), src[i], src[i] + e[i], np.sqrt(sig_b**2 + white**2))
            if al.ready():
                try:
                    return al.solve()
                except AlignmentDeferred:
                    continue
        raise AssertionError("never solved")

    early = first_solution()
    late = first_solution(max_yaw_sigma_deg=3.0)
    capped = first_solution(max_yaw_sigma_deg=0.01, max_distance_m=60.0)
    sy = [math.degrees(math.sqrt(x.covariance[2, 2])) for x in (early, late, capped)]
    print("distance", early.distance_m, late.distance_m, capped.distance_m, "yaw sigma", sy)
    assert early.distance_m < 25.0 and sy[0] > 3.0
    assert late.distance_m > early.distance_m and sy[1] <= 3.0
    assert 60.0 <= capped.distance_m < 63.0
    with pytest.raises(ConfigError, match="max_yaw_sigma_deg"):
        GpsAligner(max_yaw_sigma_deg=0.0)
    with pytest.raises(ConfigError, match=r"init\.max_distance_m"):
        MsckfConfig(init=InitConfig(min_distance_m=50.0, max_distance_m=40.0))


# --------------------------------------------------------------------------- filter
@pytest.fixture(scope="module")
def biased() -> tuple[SynthDrive, SynthDrive]:
    """A 90 s drive; its fixes carry a GM bias (σ 4/4/5 m, τ 40 s) + N(0, diag(1, 1, 4))."""
    d = make_drive(SynthConfig(duration_s=90.0, seed=21, camera=False))
    rng = np.random.default_rng(5)
    t = (d.gps_stamps - d.gps_stamps[0]) * 1e-9
    err = gauss_markov(rng, t, np.array([4.0, 4.0, 5.0]), 40.0) + rng.normal(
        0.0, [1.0, 1.0, 2.0], (t.size, 3))
    # the receiver reports its total error (bias + white), as consumer receivers do
    return d, with_gps_error(d, err, (4.1, 4.1, 5.4))


def test_bias_state_lowers_the_ate_on_biased_gps(biased):
    _, drive = biased
    be, ests = run(drive, MsckfConfig())
    st = be.state
    assert st is not None and st.has(GPS_BIAS) and st.block(GPS_BIAS).dim == 3
    assert [b.name for b in st.blocks][0] == POSE and st.has(EXTRINSIC)
    d = be.diagnostics()
    assert d["gps_bias_state"] and len(d["gps_bias_sigma_m"]) == 3
    _, ests_w = run(drive, MsckfConfig(gps=WHITE))
    assert not run(drive, MsckfConfig(gps=WHITE))[0].state.has(GPS_BIAS)
    a_b, a_w, a_g = aligned_ate(drive, ests), aligned_ate(drive, ests_w), gps_aligned_ate(drive)
    print(f"aligned ATE: bias state {a_b:.2f} m, white GPS model {a_w:.2f} m, GPS {a_g:.2f} m")
    assert a_b < 0.8 * a_w
    assert a_b < 0.5 * a_g


def test_persistent_disagreement_is_recovered_and_short_jumps_are_not(biased, caplog):
    base, _ = biased
    t = (base.gps_stamps - base.gps_stamps[0]) * 1e-9
    rng = np.random.default_rng(9)
    white = rng.normal(0.0, [1.0, 1.0, 2.0], (t.size, 3))
    cfg = MsckfConfig(gps=WHITE)
    # short jumps (8 s) of 50 and 500 m: rejected, no recovery
    err = white.copy()
    err[(t >= 40) & (t < 48), 0] += 500.0
    err[(t >= 60) & (t < 68), 1] += 50.0
    be, _ = run(with_gps_error(base, err, (1.0, 1.0, 2.0)), cfg)
    d = be.diagnostics()
    assert d["recoveries"] == 0 and d["gps_rejected"] >= 70
    # a disagreement that persists (a filter that diverged looks the same): one recovery
    err = white.copy()
    err[t >= 40, 0] += 80.0
    drive = with_gps_error(base, err, (1.0, 1.0, 2.0))
    with caplog.at_level(logging.WARNING, logger="gpsvwo.backends.msckf.filter"):
        be, ests = run(drive, cfg)
    d = be.diagnostics()
    assert d["recoveries"] == 1, d["recovery_events"]
    assert sum("divergence" in r.getMessage() for r in caplog.records) == 1
    ev = d["recovery_events"][0]
    assert 20.0 <= ev["span_s"] < 22.0 and ev["mean_residual_m"] > 60.0
    status = {round(e.stamp_ns * 1e-9 - base.kf_stamps[0] * 1e-9, 1): e.status for e in ests}
    assert status[55.0] is EstimateStatus.DEGRADED            # streak > gps_degraded_after_s
    assert status[62.0] is EstimateStatus.DEGRADED            # settling after the recovery
    assert status[85.0] is EstimateStatus.GPS_ALIGNED
    # follows the GPS again: 80 m off the truth along x, within the reported position
    # covariance (NEES ~ χ²(3)): measured 0.08 m, NEES 0.93 at 546e785 (the bound reaches
    # 2 m; was a bare 5 m on x)
    end = ests[-1].T_E_O[:3, 3] - base.p_E_O[len(ests) - 1] - np.array([80.0, 0.0, 0.0])
    R = ests[-1].T_E_O[:3, :3]
    nees = float(end @ np.linalg.solve(R @ ests[-1].covariance[3:, 3:] @ R.T, end))
    assert nees < chi2.ppf(0.999, 3), (end, nees)
    # without the recovery the filter never comes back
    be_n, _ = run(drive, with_keys(cfg, {"recovery.streak_s": 0.0}))
    assert be_n.diagnostics()["recoveries"] == 0
    assert be_n.diagnostics()["gps_rejected"] > 200


@pytest.mark.slow
def test_bias_cap_follows_the_reported_level_not_a_brief_optimism(biased):
    """An optimistic report (sigma ×0.3 for 20 s) collapses a cap by the latest fix; the
    windowed cap (the largest sigma reported over ``gps_bias_cap_window_s``) keeps the
    bias at the level the receiver reported before, and a receiver that always reports a
    small sigma still gets a small bias."""
    base, drive = biased
    t = (base.gps_stamps - base.gps_stamps[0]) * 1e-9
    opt = (t >= 60.0) & (t < 80.0)
    sig = np.tile([4.1, 4.1, 5.4], (t.size, 1))
    sig[opt] *= 0.3
    events, k = [], 0
    for ev in drive.events:
        if isinstance(ev, GpsEvent):
            ev = replace(ev, fix=replace(ev.fix, covariance_enu=np.diag(sig[k] ** 2)))
            k += 1
        events.append(ev)
    optimistic = replace(drive, events=events)
    stop = base.gps_stamps[np.nonzero(t >= 79.0)[0][0]]

    def bias_sigma(cfg: MsckfConfig, d: SynthDrive) -> np.ndarray:
        be = MsckfBackend(d.calibration, cfg, origin=d.origin)
        for ev in d.events:
            if getattr(ev, "stamp_ns", 0) > stop:
                break
            be.process(ev)
        assert be.state is not None and be.state.has(GPS_BIAS)
        return np.sqrt(np.diag(be.state.cov([GPS_BIAS])))

    def capped(window_s: float) -> MsckfConfig:
        return MsckfConfig(gps=GpsConfig(bias=GpsBiasConfig(cap_window_s=window_s)))

    latest = bias_sigma(capped(0.0), optimistic)
    windowed = bias_sigma(capped(120.0), optimistic)
    honest = bias_sigma(capped(0.0), drive)   # no optimism
    print("bias sigma at the end of the optimistic window: latest fix", latest,
          "windowed", windowed, "honest report", honest)
    assert np.all(latest[:2] < 0.8 * honest[:2])    # relaxing towards 0.3 × 4.1 m
    assert np.allclose(windowed, honest, rtol=0.1)
    # an honest small report (1 m throughout, white-like fixes) keeps a small bias
    small = replace(drive, events=[replace(ev, fix=replace(ev.fix, covariance_enu=np.diag(
        [1.0, 1.0, 4.0]))) if isinstance(ev, GpsEvent) else ev for ev in drive.events])
    assert np.all(bias_sigma(capped(120.0), small)[:2] <= 1.0 + 1e-9)
