"""The smoother's GPS bias model and divergence guards (issue 6; issue 10 item 3).

* the Gauss-Markov bias factor (exact discretization, C++) and the GPS factors with a bias:
  Jacobians against numerical differentiation;
* a synthetic drive (``gpsvwo.testing.drive``) whose GPS carries a simulated first-order
  Gauss-Markov bias: with the bias modelled the smoother stops following it;
* the reject-streak re-anchor (a yaw locked 30° off with a tiny sigma) and the blow-up guard.
"""

from __future__ import annotations

import logging
import math
from collections.abc import Iterator
from dataclasses import replace

import gtsam
import numpy as np
import pytest

from gpsvwo.alignment import align_se3
from gpsvwo.backends.config import InitConfig
from gpsvwo.backends.smoother import SmootherBackend, SmootherConfig
from gpsvwo.backends.smoother.backend import bias_key, is_bias_key, pose_key
from gpsvwo.backends.smoother.factors import (
    gm_bias_factor,
    gm_discretization,
    gps_fixed_bias_error,
    gps_fixed_bias_factor,
    gps_yaw_bias_factor,
    gps_yaw_error,
    gps_yaw_factor,
    rot_pr,
)
from gpsvwo.backends.smoother.marginal import GPS_BIAS, Marginal
from gpsvwo.blas import single_threaded_blas
from gpsvwo.config import from_dict, with_keys
from gpsvwo.errors import ConfigError
from gpsvwo.frontend.events import GpsEvent, KeyframeEvent
from gpsvwo.geodesy import LocalFrame
from gpsvwo.geometry import rot_from_ypr, se3_retract, so3_exp
from gpsvwo.testing import numerical_jacobian
from gpsvwo.testing.drive import SynthConfig, SynthDrive, make_drive
from gpsvwo.types import EstimateStatus


@pytest.fixture(scope="module", autouse=True)
def _one_blas_thread() -> Iterator[None]:
    with single_threaded_blas():
        yield


def T_of(R: np.ndarray, p: np.ndarray) -> np.ndarray:
    T = np.eye(4)
    T[:3, :3], T[:3, 3] = R, p
    return T


def pose3(T: np.ndarray) -> gtsam.Pose3:
    return gtsam.Pose3(gtsam.Rot3(T[:3, :3]), T[:3, 3])


# --------------------------------------------------------------------------- config
def test_bias_config_fields_validate():
    c = SmootherConfig()
    assert c.models_gps_bias and c.gps.bias.tau_s > 0
    assert 1.0 <= c.gps.bias.sigma_h_m <= 10.0 and 20.0 <= c.gps.bias.tau_s <= 120.0
    off = from_dict(SmootherConfig, {"gps": {"bias": {"tau_s": 0.0}}})
    assert not off.models_gps_bias
    assert not replace(c, variant=from_dict(SmootherConfig, {"variant": "vwo"}).variant
                       ).models_gps_bias
    for bad, key in (({"gps.bias.tau_s": -1.0}, "gps.bias.tau_s"),
                     ({"gps.bias.sigma_h_m": 0.0}, "gps.bias.sigma_h_m"),
                     ({"gps.bias.sigma_v_m": float("nan")}, "gps.bias.sigma_v_m"),
                     ({"recovery.streak_min_rejects": 0}, "recovery.streak_min_rejects"),
                     ({"divergence_jump_m": 0.0}, "smoother.divergence_jump_m")):
        with pytest.raises(ConfigError, match=key.replace(".", r"\.")):
            with_keys(c, bad)
    # sigma 0 is fine while the bias is off
    assert not with_keys(c, {"gps.bias.tau_s": 0.0, "gps.bias.sigma_h_m": 0.0}).models_gps_bias


# --------------------------------------------------------------------------- factors
def test_gm_discretization_is_exact_and_stationary():
    sig, tau = np.array([3.0, 3.0, 6.0]), 60.0
    for dt in (0.0, 0.2, 1.0, 60.0, 1e4):
        phi, q = gm_discretization(dt, sig, tau)
        assert phi == pytest.approx(math.exp(-dt / tau))
        np.testing.assert_allclose(phi**2 * sig**2 + q, sig**2)         # stationary
    # composing two steps is one step of the sum (the process is Markov)
    p1, q1 = gm_discretization(0.7, sig, tau)
    p2, q2 = gm_discretization(1.6, sig, tau)
    p12, q12 = gm_discretization(2.3, sig, tau)
    assert p1 * p2 == pytest.approx(p12)
    np.testing.assert_allclose(p2**2 * q1 + q2, q12)


def test_gm_bias_factor_is_the_exact_linear_error(seeded_rng):
    for _ in range(3):
        _check_gm_factor(seeded_rng)
    assert is_bias_key(bias_key(5)) and not is_bias_key(pose_key(5))


def _check_gm_factor(rng: np.random.Generator) -> None:
    phi, var = 0.93, np.array([0.4, 0.5, 1.3])
    f = gm_bias_factor(bias_key(0), bias_key(1), phi, var)
    b0, b1 = rng.normal(size=3) * 4, rng.normal(size=3) * 4
    vals = gtsam.Values()
    vals.insertPoint3(bias_key(0), b0)
    vals.insertPoint3(bias_key(1), b1)
    r = b1 - phi * b0
    assert f.error(vals) == pytest.approx(0.5 * float(r @ (r / var)), rel=1e-12)
    A, b = f.linearize(vals).jacobian()
    W = np.diag(1.0 / np.sqrt(var))
    Hn = numerical_jacobian(lambda x: W @ (x[3:] - phi * x[:3]), np.hstack([b0, b1]))
    np.testing.assert_allclose(A, Hn, atol=1e-8)
    np.testing.assert_allclose(b, -W @ r, atol=1e-12)
    # linear: the linearization is exact far from the point
    d = rng.normal(size=6) * 10
    v2 = gtsam.Values()
    v2.insertPoint3(bias_key(0), b0 + d[:3])
    v2.insertPoint3(bias_key(1), b1 + d[3:])
    assert f.error(v2) == pytest.approx(0.5 * float(np.sum((A @ d - b) ** 2)), rel=1e-10)


def test_gps_bias_factors_jacobians(seeded_rng):
    for _ in range(3):
        _check_bias_factors(seeded_rng)


def _check_bias_factors(rng: np.random.Generator) -> None:
    T = T_of(so3_exp(rng.normal(size=3)), rng.normal(size=3) * 20.0)
    v, z, p_E_V, b = (rng.normal(size=3), rng.normal(size=3) * 10, rng.normal(size=3),
                      rng.normal(size=3) * 3)
    yaw, pitch, roll = rng.uniform(-math.pi, math.pi), *rng.normal(size=2) * 0.1
    R_pr = rot_pr(pitch, roll)
    vals = gtsam.Values()
    vals.insert(1, pose3(T))
    vals.insert(2, np.array([yaw]))
    vals.insertPoint3(3, b)
    # yaw variable: e = h(x, yaw) + b - z
    f = gps_yaw_bias_factor(1, 2, 3, z, v, R_pr, p_E_V, gtsam.noiseModel.Unit.Create(3))
    g = gps_yaw_error(z, T[:3, :3], T[:3, 3], v, yaw, R_pr, p_E_V)
    np.testing.assert_allclose(f.unwhitenedError(vals), g.e + b, atol=1e-12)

    def e(X, y, bb):
        return gps_yaw_error(z, X[:3, :3], X[:3, 3], v, y, R_pr, p_E_V).e + bb

    Hp = numerical_jacobian(lambda X: e(X, yaw, b), T, retract=se3_retract)
    Hy = numerical_jacobian(lambda y: e(T, y, b), yaw)
    Hb = numerical_jacobian(lambda bb: e(T, yaw, bb), b)
    A, rhs = f.linearize(vals).jacobian()
    np.testing.assert_allclose(A, np.hstack([Hp, Hy, Hb]), atol=1e-6)
    np.testing.assert_allclose(rhs, -(g.e + b), atol=1e-12)
    # constant extrinsic: e = p_E_V + R_E_V (p + R v) + b - z
    R_E_V = rot_from_ypr(yaw, pitch, roll)
    ef, Hf = gps_fixed_bias_error(z, T[:3, :3], T[:3, 3], v, R_E_V, p_E_V, b)
    np.testing.assert_allclose(ef, g.e + b, atol=1e-12)
    Hpn = numerical_jacobian(lambda X: gps_fixed_bias_error(
        z, X[:3, :3], X[:3, 3], v, R_E_V, p_E_V, b)[0], T, retract=se3_retract)
    np.testing.assert_allclose(Hf, Hpn, atol=1e-6)
    ff = gps_fixed_bias_factor(1, 3, z, v, R_E_V, p_E_V, gtsam.noiseModel.Unit.Create(3))
    Af, _ = ff.linearize(vals).jacobian()
    np.testing.assert_allclose(Af, np.hstack([Hpn, Hb]), atol=1e-6)


# --------------------------------------------------------------------------- biased drives
def with_gm_bias(drive: SynthDrive, sigma: tuple[float, float, float], tau_s: float,
                 seed: int, honest: bool = False) -> tuple[SynthDrive, np.ndarray, np.ndarray]:
    """The drive with a first-order Gauss-Markov bias added to every GPS fix (in E).

    ``honest``: the receiver's reported covariance also covers the bias (``diag(sigma²)``
    added), as a receiver's accuracy estimate should; otherwise it reports the white noise
    only (an under-reporting receiver, which the cap of the bias by the fix's sigma trusts).

    Returns the new drive, the fix stamps and the true bias at them (n, 3).
    """
    rng = np.random.default_rng(seed)
    frame = LocalFrame(drive.origin)
    sig = np.asarray(sigma)
    b = rng.normal(size=3) * sig
    t_prev: int | None = None
    events, stamps, biases = [], [], []
    for ev in drive.events:
        if isinstance(ev, GpsEvent):
            t = ev.fix.stamp_ns
            if t_prev is not None:
                phi, q = gm_discretization((t - t_prev) * 1e-9, sig, tau_s)
                b = phi * b + rng.normal(size=3) * np.sqrt(q)
            t_prev = t
            z = np.asarray(frame.to_enu(ev.fix.lat_deg, ev.fix.lon_deg, ev.fix.alt_m)) + b
            lat, lon, alt = frame.to_geodetic(z)
            cov = ev.fix.covariance_enu + (np.diag(sig**2) if honest else 0.0)
            ev = replace(ev, fix=replace(ev.fix, lat_deg=float(lat), lon_deg=float(lon),
                                         alt_m=float(alt), covariance_enu=cov))
            stamps.append(t)
            biases.append(b.copy())
        events.append(ev)
    return replace(drive, events=events), np.asarray(stamps), np.asarray(biases)


def run_logged(drive: SynthDrive, cfg: SmootherConfig, inject=None):
    be = SmootherBackend(drive.calibration, cfg, origin=drive.origin,
                         initial_extrinsic=(drive.R_E_V, drive.p_E_V))
    ests, bias, n_kf = [], [], 0
    for ev in drive.events:
        if isinstance(ev, KeyframeEvent):
            n_kf += 1
            if inject is not None:
                inject(be, n_kf)
        e = be.process(ev)
        if e is not None:
            ests.append(e)
            b = be.gps_bias()
            bias.append((e.stamp_ns, None if b is None else b[0]))
    return be, ests, bias


def ate_E(drive: SynthDrive, ests: list) -> tuple[float, float]:
    """(unaligned RMSE in E, SE(3)-aligned RMSE) of O over the keyframes estimated in E."""
    idx = [i for i, e in enumerate(ests) if e.frame == "E"]
    P = np.array([ests[i].T_E_O[:3, 3] for i in idx])
    G = drive.p_E_O[idx]
    raw = float(np.sqrt(np.mean(np.sum((P - G) ** 2, axis=1))))
    al = align_se3(P, G)
    return raw, float(np.sqrt(np.mean(np.sum((al.apply(P) - G) ** 2, axis=1))))


BIASED = SynthConfig(duration_s=90.0, seed=21, landmarks_per_m=0.5)


@pytest.mark.slow
def test_bias_model_stops_the_smoother_following_a_biased_gps():
    # the receiver reports its whole error (white + bias): the bias's sigma is capped by the
    # reported sigma (the behaviour), which an under-reporting receiver would defeat
    drive, st, b_true = with_gm_bias(make_drive(BIASED), (4.5, 4.5, 5.0), 40.0, seed=3,
                                     honest=True)
    cfg = SmootherConfig(init=InitConfig(yaw_error_deg=2.0, perturbed_sigma_deg=5.0))
    on, e_on, b_on = run_logged(drive, cfg)
    off, e_off, _ = run_logged(drive, with_keys(cfg, {"gps.bias.tau_s": 0.0}))
    raw_on, al_on = ate_E(drive, e_on)
    raw_off, al_off = ate_E(drive, e_off)
    # the GPS's own error, for scale
    gps_rms = float(np.sqrt(np.mean(np.sum((drive.gps_E + b_true - drive.gps_true_E) ** 2,
                                           axis=1))))
    print(f"GPS error {gps_rms:.2f} m; ATE aligned bias on {al_on:.3f} off {al_off:.3f}; "
          f"in E on {raw_on:.3f} off {raw_off:.3f}")
    assert al_on < 0.6 * al_off
    assert raw_on < raw_off
    d = on.diagnostics()
    assert d["gps_bias"]["enabled"] and d["gps_bias"]["variables"] == d["gps_used"]
    assert not d["failures"] and not d["divergence_recoveries"]
    assert off.diagnostics()["gps_bias"]["enabled"] is False
    # the reported covariance (white + bias) is also the white noise of the factor, so with the
    # bias modelled the error is counted twice and the NIS is below chi²(3)'s mean 3 (issue 25):
    # no lower than 3 w/(w + b) per axis, the share of the white variance w in what is reported
    w2 = np.square(np.asarray(BIASED.gps_sigma_m))
    floor = 3.0 * float(np.min(w2 / (w2 + np.square([4.5, 4.5, 5.0]))))
    assert floor < d["gps_nis_mean"] < 3.0
    # the gate rejects few fixes; the absolute bias itself is only weakly observable (it trades
    # with the position in E: the SE(3)-aligned ATE is what the model fixes)
    assert d["gps_rejected"] < 0.15 * (d["gps_used"] + d["gps_rejected"])
    est = [b for _, b in b_on if b is not None]
    assert len(est) > 0.9 * len(b_on) and max(np.linalg.norm(b) for b in est) > 2.0
    # the window stays bounded: only the newest biases are in the smoother
    keys = [int(k) for k in on.smoother.timestamps().keys()]
    assert 0 < sum(is_bias_key(k) for k in keys) <= 15


def test_reject_streak_reanchors_a_locked_yaw(caplog):
    """A yaw 30° off with a 0.3° sigma: the gate rejects every fix; the guard re-anchors."""
    drive = make_drive(SynthConfig(duration_s=80.0, seed=8, camera=False))
    cfg = SmootherConfig(init=InitConfig(yaw_error_deg=30.0, perturbed_sigma_deg=0.3))
    with caplog.at_level(logging.WARNING, logger="gpsvwo.smoother"):
        be, ests, _ = run_logged(drive, cfg)
    stuck, _, _ = run_logged(drive, with_keys(cfg, {"recovery.streak_s": 0.0}))
    d, ds = be.diagnostics(), stuck.diagnostics()
    y_err = (math.degrees(be.extrinsic_history()[-1].yaw_rad) - drive.config.yaw0_deg
             + 180) % 360 - 180
    y_stuck = (math.degrees(stuck.extrinsic_history()[-1].yaw_rad) - drive.config.yaw0_deg
               + 180) % 360 - 180
    print(d["divergence_recoveries"], d["gps_used"], d["gps_rejected"], f"yaw {y_err:.2f}",
          ds["gps_used"], ds["gps_rejected"], f"stuck yaw {y_stuck:.2f}")
    assert d["divergence_recoveries"].get("gps_reject_streak", 0) >= 1
    # recorded baselines: measured -0.06 deg re-anchored and 29.93 deg stuck (of the 30 deg
    # start) at 546e785. 2 deg stays rather than 3 sigma: the reported sigma (0.73 deg) is
    # conservative here and 3 of it (2.2 deg) would be looser
    assert abs(y_err) < 2.0 and abs(y_stuck) > 10.0
    assert d["gps_used"] > 2 * ds["gps_used"]
    assert not ds["divergence_recoveries"]
    lines = [r.getMessage() for r in caplog.records if "divergence" in r.getMessage()]
    assert len(lines) == sum(d["divergence_recoveries"].values())
    assert any(e.status is EstimateStatus.DEGRADED for e in ests)
    assert ests[-1].status is EstimateStatus.GPS_ALIGNED
    assert len(ests) == len(drive.kf_stamps)


@pytest.mark.parametrize("start", ["truth", "alignment"])
def test_blow_up_is_undone(start):
    """Two diverging estimates and an absurd marginal are undone; from a GPS alignment the
    re-anchors also carry the ``p_E_V`` offset (``e0 = (yaw, δt)``)."""
    drive = make_drive(SynthConfig(duration_s=40.0, seed=2, camera=False))
    if start == "truth":
        cfg = SmootherConfig(init=InitConfig(yaw_error_deg=2.0, perturbed_sigma_deg=5.0))
    else:
        cfg = SmootherConfig()          # no perturbation: the truth is ignored, GPS aligns
    ref, e_ref, _ = run_logged(drive, cfg)

    def inject(be: SmootherBackend, n: int) -> None:
        if n == 350:                              # an absurd marginal once
            real_marginal = be.marginal
            calls = {"n": 0}

            def marginal(key):
                calls["n"] += 1
                C = real_marginal(key)
                return (Marginal(C.matrix * 1e9, C.ext_dim, C.has(GPS_BIAS))
                        if calls["n"] == 1 else C)

            be.marginal = marginal
        if n not in (250, 300):
            return
        real = be.smoother
        state = {"armed": True}

        class Diverging:
            def __getattr__(self, name):
                return getattr(real, name)

            def calculateEstimatePose3(self, k):
                p = real.calculateEstimatePose3(k)
                if state["armed"]:
                    state["armed"] = False
                    shift = np.full(3, np.nan) if n == 300 else np.array([500.0, 0.0, 0.0])
                    return gtsam.Pose3(p.rotation(), p.translation() + shift)
                return p

        be.smoother = Diverging()

    be, ests, _ = run_logged(drive, cfg, inject)
    d = be.diagnostics()
    print(d["divergence_recoveries"], ate_E(drive, ests), ate_E(drive, e_ref),
          d["p_E_V_offset"])
    assert d["divergence_recoveries"] == {"blow_up": 2, "covariance_blow_up": 1}
    assert (d["p_E_V_offset"] is None) == (start == "truth")
    assert be.pose_covariance().shape == ((7, 7) if start == "truth" else (10, 10))
    assert len(ests) == len(e_ref)
    assert all(np.all(np.isfinite(e.T_E_O)) for e in ests)
    assert ate_E(drive, ests)[0] < 1.5 * ate_E(drive, e_ref)[0] + 0.3


@pytest.mark.slow
def test_bias_capped_by_the_reported_sigma_of_honest_fixes():
    """White fixes reported honestly: the bias (and the alignment's yaw sigma) stay at their level.

    The bias's sigma is the smaller of the configured 10 m and the largest sigma the receiver
    reported (docs/smoother.md, "Cap by the fix"): on 2 m fixes an uncapped 10 m bias prior
    made the alignment's yaw sigma several times larger and held the GPS keyframes as "not
    converged" much longer (20-40x slower on camera-less real data).
    """
    drive = make_drive(SynthConfig(duration_s=40.0, seed=22, landmarks_per_m=0.5))
    sig_fix = max(float(np.sqrt(np.max(np.diag(ev.fix.covariance_enu)))) for ev in drive.events
                  if isinstance(ev, GpsEvent))
    cfg = SmootherConfig()
    be = SmootherBackend(drive.calibration, cfg, origin=drive.origin)
    for ev in drive.events:
        be.process(ev)
    d = be.diagnostics()
    assert d["gps_used"] > 50 and not d["failures"]
    yaw_cap, b_cap = d["init"]["sigma_deg"][2], max(d["gps_bias"]["final_sigma_m"])
    print(f"fix sigma {sig_fix:.2f} m; yaw {yaw_cap:.2f} deg, bias {b_cap:.2f} m after "
          f"{d['init']['distance_m']:.0f} m")
    assert b_cap <= sig_fix + 1e-9 < cfg.gps.bias.sigma_h_m
    # the alignment's wait for a yaw sigma below init.max_yaw_sigma_deg ended
    assert yaw_cap < cfg.init.max_yaw_sigma_deg


def test_vwo_variant_aligns_like_the_fused_ones():
    """The alignment counts the receiver's bias in every variant, as the MSCKF's does.

    Before any fix is fused the VWO and GPS-VWO variants run the same odometry, so their
    V->E alignments must be the same. The VWO variant used to align with white fixes: a
    smaller yaw sigma, handed over earlier (24° off on a rendered 4 km drive).
    """
    drive = make_drive(SynthConfig(duration_s=40.0, seed=22, landmarks_per_m=0.5))
    inits = {}
    for variant in ("vwo", "gps-vwo"):
        cfg = from_dict(SmootherConfig, {"variant": variant})
        assert cfg.bias_enabled and cfg.models_gps_bias == (variant == "gps-vwo")
        be = SmootherBackend(drive.calibration, cfg, origin=drive.origin)
        for ev in drive.events:
            be.process(ev)
        inits[variant] = be.diagnostics()["init"]
    vwo, fused = inits["vwo"], inits["gps-vwo"]
    assert vwo["distance_m"] == pytest.approx(fused["distance_m"], rel=1e-9)
    np.testing.assert_allclose(vwo["sigma_deg"], fused["sigma_deg"], rtol=1e-6)
    off = from_dict(SmootherConfig, {"variant": "vwo", "gps": {"bias": {"tau_s": 0.0}}})
    assert not off.bias_enabled


# --------------------------------------------------------------------------- p_E_V offset
def test_gps_factors_with_the_p_E_V_offset(seeded_rng):
    """``CARRY_P_E_V``: e0 = (yaw, δt) and the fixes see p_E_V + δt (∂e/∂δt = I)."""
    rng = seeded_rng
    T = T_of(so3_exp(rng.normal(size=3)), rng.normal(size=3) * 20.0)
    v, z, p_E_V, b, dt = (rng.normal(size=3), rng.normal(size=3) * 10, rng.normal(size=3),
                          rng.normal(size=3) * 3, rng.normal(size=3) * 4)
    yaw, R_pr = 0.7, rot_pr(0.03, -0.05)
    x = np.concatenate([[yaw], dt])
    vals = gtsam.Values()
    vals.insert(1, pose3(T))
    vals.insert(2, x)
    vals.insertPoint3(3, b)

    def e(X, xx, bb):
        return gps_yaw_error(z, X[:3, :3], X[:3, 3], v, float(xx[0]), R_pr,
                             p_E_V + xx[1:4]).e + bb

    for with_bias in (False, True):
        bb = b if with_bias else np.zeros(3)
        f = (gps_yaw_bias_factor(1, 2, 3, z, v, R_pr, p_E_V, gtsam.noiseModel.Unit.Create(3),
                                 offset=True) if with_bias else
             gps_yaw_factor(1, 2, z, v, R_pr, p_E_V, gtsam.noiseModel.Unit.Create(3),
                            offset=True))
        np.testing.assert_allclose(f.unwhitenedError(vals), e(T, x, bb), atol=1e-12)
        Hp = numerical_jacobian(lambda X, bb=bb: e(X, x, bb), T, retract=se3_retract)
        Hx = numerical_jacobian(lambda xx, bb=bb: e(T, xx, bb), x)
        A, _ = f.linearize(vals).jacobian()
        want = [Hp, Hx] + ([numerical_jacobian(lambda q: e(T, x, q), b)] if with_bias else [])
        np.testing.assert_allclose(A, np.hstack(want), atol=1e-6)


@pytest.mark.slow
def test_p_E_V_offset_takes_the_alignment_error_out_of_the_bias():
    """Aligned from the fixes (no truth), the alignment's p_E_V error is carried as δt, which
    the zero-mean bias lets the fixes correct (without δt it stayed in the GPS bias: a
    trajectory offset in E)."""
    drive, _, _ = with_gm_bias(make_drive(BIASED), (4.5, 4.5, 5.0), 40.0, seed=3, honest=True)
    be_on = SmootherBackend(drive.calibration, SmootherConfig(), origin=drive.origin)
    ests = [e for e in map(be_on.process, drive.events) if e is not None]
    d_on = be_on.diagnostics()
    print(f"in E: {ate_E(drive, ests)[0]:.2f} m; offset {d_on['p_E_V_offset']}")
    assert d_on["init"]["method"].startswith("alignment")
    off = d_on["p_E_V_offset"]
    assert off is not None and np.linalg.norm(off["final_m"]) > 0.3
    assert all(0 < s < 20 for s in off["final_sigma_m"])
    assert be_on.pose_covariance().shape == (10, 10)
    # the final p_E_V is closer to the truth than the alignment's
    p1 = be_on.current_extrinsic()[1]
    p0 = p1 - np.asarray(off["final_m"])            # the alignment's p_E_V (the factors')
    assert np.linalg.norm(p1 - drive.p_E_V) < np.linalg.norm(p0 - drive.p_E_V), (
        p0, p1, drive.p_E_V)
    assert not d_on["failures"] and not d_on["divergence_recoveries"]
