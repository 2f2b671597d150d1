"""Wheel model (eqs. 2–3) and SE(3) preintegration: exactness, noise, Jacobians, memory."""

from __future__ import annotations

import math

import numpy as np
import pytest

from gpsvwo.config import from_dict
from gpsvwo.errors import CalibrationError, ConfigError, GpsvwoError
from gpsvwo.frontend.frontend import FrontendConfig
from gpsvwo.frontend.wheel import (
    OutOfBufferError,
    WheelModel,
    WheelNoise,
    WheelPreintegrator,
    se3_right_jacobian_batch,
    step_jacobians,
)
from gpsvwo.geometry import (
    T_inverse,
    rot_z,
    se3_adjoint,
    se3_exp,
    se3_local,
    se3_retract,
    se3_right_jacobian,
)
from gpsvwo.testing import assert_close_ulps, numerical_jacobian, ulp_tolerance
from gpsvwo.types import EncoderCalibration, WheelAngles, WheelTicks, WheelTwist

KAIST = EncoderCalibration(4096, 0.623479, 0.622806, 1.52439)
#: a very fine encoder: integer ticks of ~2 nm make quantization negligible
FINE = EncoderCalibration(1e9, 0.623479, 0.622806, 1.52439)
MS = 1_000_000


def arc_pose(v: float, w: float, t: float) -> np.ndarray:
    """Closed-form pose after ``t`` s of constant forward speed ``v`` and yaw rate ``w``."""
    T = np.eye(4)
    T[:3, :3] = rot_z(w * t)
    if abs(w) < 1e-12:
        T[:3, 3] = (v * t, 0.0, 0.0)
    else:
        T[:3, 3] = (v / w * math.sin(w * t), v / w * (1.0 - math.cos(w * t)), 0.0)
    return T


def ticks_stream(enc: EncoderCalibration, v: float, w: float, stamps_ns: np.ndarray,
                 start: tuple[int, int] = (0, 0)) -> list[WheelTicks]:
    """Cumulative ticks of constant (v, ω): each wheel rolls ``(v ∓ ω b/2) t``."""
    vl, vr = v - 0.5 * w * enc.wheelbase_m, v + 0.5 * w * enc.wheelbase_m
    kl = enc.resolution / (math.pi * enc.left_diameter_m)
    kr = enc.resolution / (math.pi * enc.right_diameter_m)
    t = (stamps_ns - stamps_ns[0]) * 1e-9
    return [WheelTicks(int(s), start[0] + int(round(vl * tk * kl)),
                       start[1] + int(round(vr * tk * kr))) for s, tk in zip(stamps_ns, t,
                                                                         strict=True)]


def feed(model: WheelModel, pre: WheelPreintegrator, ms) -> None:
    for m in ms:
        seg = model.update(m)
        if seg is not None:
            pre.add(seg)


def build(ms, enc=FINE, **kw) -> tuple[WheelModel, WheelPreintegrator]:
    model = WheelModel(enc, **kw)
    pre = WheelPreintegrator()
    feed(model, pre, ms)
    return model, pre


def stamps(n: int, dt_ms: float = 10.0, t0_ns: int = 1_000_000_000) -> np.ndarray:
    return t0_ns + np.round(np.arange(n) * dt_ms * MS).astype(np.int64)


# --------------------------------------------------------------------------- noise / config
def test_noise_defaults_validation_and_config_loading():
    n = WheelNoise()
    assert (n.sigma_wheel_speed, n.sigma_omega_xy, n.sigma_vy, n.sigma_vz) == (
        0.01, 0.01, 0.1, 0.01)
    q = n.densities(KAIST.wheelbase_m)
    assert q[3] == pytest.approx(0.5 * 0.01**2)  # σ_vx² = (σ_l² + σ_r²)/4
    assert q[2] == pytest.approx(2 * 0.01**2 / KAIST.wheelbase_m**2)  # σ_ωz² = 2σ²/b²
    assert q[4] == pytest.approx(0.01) and q[5] == pytest.approx(1e-4)
    assert n.densities(None)[2] == pytest.approx(1e-4)  # fallback σ_ωxy
    for bad in (0.0, -1.0, float("nan"), float("inf")):
        with pytest.raises(ConfigError, match="sigma_vy"):
            WheelNoise(sigma_vy=bad)
    assert from_dict(WheelNoise, {"sigma_vy": 0.2}).sigma_vy == 0.2
    with pytest.raises(ConfigError, match="valid keys"):
        from_dict(WheelNoise, {"sigma_ticks": 0.2})
    with pytest.raises(ConfigError):
        WheelModel(KAIST, max_gap_s=0.0)
    with pytest.raises(ConfigError):
        WheelModel(KAIST, gap_noise_scale=0.5)


# --------------------------------------------------------------------------- eq. (2)
def test_tick_to_velocity_units_kaist_by_hand():
    m = WheelModel(KAIST)
    # one tick = π d / M: π·0.623479/4096 = 4.78202404e-4 m (left),
    # π·0.622806/4096 = 4.77686219e-4 m (right)
    vl, vr = m.wheel_speeds(100, 104, 0.01)
    assert vl == pytest.approx(100 * 4.78202404e-4 / 0.01, rel=1e-8)  # 4.78202 m/s
    assert vr == pytest.approx(104 * 4.77686219e-4 / 0.01, rel=1e-8)  # 4.96794 m/s
    vx, wz = m.body_twist(vl, vr)
    assert vx == pytest.approx(0.5 * (4.78202404 + 4.96793668), rel=1e-8)  # 4.87498 m/s
    assert wz == pytest.approx((4.96793668 - 4.78202404) / 1.52439, rel=1e-6)  # 0.121959 rad/s
    assert m.update(WheelTicks(0, 1000, 2000)) is None
    seg = m.update(WheelTicks(10 * MS, 1100, 2104))
    assert seg is not None and (seg.t0_ns, seg.t1_ns) == (0, 10 * MS)
    np.testing.assert_allclose(seg.twist, [0, 0, wz, vx, 0, 0], rtol=1e-12)


def test_ticks_need_an_encoder_calibration():
    m = WheelModel(None)
    with pytest.raises(CalibrationError):
        m.update(WheelTicks(0, 0, 0))
    assert WheelModel(None).update(WheelTwist(0, 1.0, 0.0)) is None  # twists need none


def test_wheel_angles_roll_the_diameter():
    enc = EncoderCalibration(2 * math.pi, 0.6, 0.6, 1.5)
    m = WheelModel(enc)
    m.update(WheelAngles(0, 1.0, 2.0))
    seg = m.update(WheelAngles(100 * MS, 1.5, 2.4))  # left 0.5 rad·0.3 m, right 0.4 rad·0.3 m
    assert seg is not None
    vl, vr = 0.15 / 0.1, 0.12 / 0.1
    np.testing.assert_allclose(seg.twist, [0, 0, (vr - vl) / 1.5, 0.5 * (vl + vr), 0, 0])
    seg = m.update(WheelAngles(200 * MS, 1.0, 2.0))  # reversing is motion, not a reset
    assert seg is not None and seg.twist[3] < 0 and m.counters["resets"] == 0


# --------------------------------------------------------------------------- exactness
@pytest.mark.parametrize("v,w", [(8.0, 0.3), (3.0, -0.7), (1.0, 2.0)])
def test_exact_on_circular_arcs_from_twists(v, w):
    ts = stamps(300, dt_ms=10.0)
    _, pre = build([WheelTwist(int(s), v, w) for s in ts], enc=None)
    t0, t1 = int(ts[17]) + 3_456_789, int(ts[250]) + 6_543_210  # both ends interpolated
    d = pre.delta(t0, t1)
    T = arc_pose(v, w, (t1 - t0) * 1e-9)
    np.testing.assert_allclose(d.T_O0_O1, T, atol=1e-12)
    assert d.distance_m == pytest.approx(abs(v) * (t1 - t0) * 1e-9, rel=1e-12)


def test_exact_on_circular_arcs_from_ticks():
    v, w = 6.0, 0.25
    ts = stamps(500, dt_ms=10.0)
    _, pre = build(ticks_stream(FINE, v, w, ts))
    t0, t1 = int(ts[40]), int(ts[480])
    T = arc_pose(v, w, (t1 - t0) * 1e-9)
    np.testing.assert_allclose(pre.delta(t0, t1).T_O0_O1, T, atol=1e-7)
    # KAIST's 4096-tick encoder: only the quantization of the counts remains (0.48 mm a
    # tick, 0.3 mrad of heading): a few mm after 26 m
    _, pre_k = build(ticks_stream(KAIST, v, w, ts), enc=KAIST)
    d = pre_k.delta(t0, t1)
    assert np.abs(d.p_O0_O1 - T[:3, 3]).max() < 1e-2
    assert np.abs(d.R_O0_O1 - T[:3, :3]).max() < 5e-4


def test_straight_line_and_stop():
    enc = EncoderCalibration(1e9, 0.6, 0.6, 1.5)
    ts = stamps(101)
    _, pre = build(ticks_stream(enc, 5.0, 0.0, ts), enc=enc)
    d = pre.delta(int(ts[0]), int(ts[100]))
    np.testing.assert_allclose(d.R_O0_O1, np.eye(3), atol=1e-12)
    np.testing.assert_allclose(d.p_O0_O1, [5.0, 0.0, 0.0], atol=1e-8)
    # stopped: zero tick deltas -> zero twist, identity motion, noise still propagated
    model, pre = build([WheelTicks(int(s), 777, 888) for s in ts], enc=KAIST)
    d = pre.delta(int(ts[3]) + 5 * MS, int(ts[90]))
    np.testing.assert_array_equal(d.R_O0_O1, np.eye(3))
    np.testing.assert_array_equal(d.p_O0_O1, np.zeros(3))
    assert d.distance_m == 0.0
    assert np.all(np.diag(d.covariance) > 0)
    assert model.counters["resets"] == 0 and model.counters["gaps"] == 0
    assert model.counters["standstill"] == 100


def test_standstill_noise_is_scaled_down_and_motion_keeps_the_full_density():
    """A parked car neither rolls nor tilts: its densities are σ-scaled by the config's factor;
    one tick on either wheel is motion again, with the full density."""
    ts = stamps(3)
    moving = WheelTicks(int(ts[2]), 778, 888)
    for scale in (0.01, 0.3, 1.0):
        model = WheelModel(KAIST, max_gap_s=0.5, standstill_noise_scale=scale)
        model.update(WheelTicks(int(ts[0]), 777, 888))
        still = model.update(WheelTicks(int(ts[1]), 777, 888))
        move = model.update(moving)
        assert still is not None and move is not None
        full = WheelNoise().densities(KAIST.wheelbase_m)
        np.testing.assert_allclose(still.noise_density, full * scale**2, rtol=1e-12)
        np.testing.assert_allclose(move.noise_density, full, rtol=1e-12)
        assert model.counters["standstill"] == 1
    # a stopped twist source (ROS Odometry at rest) is a standstill too; a creeping one is not
    m = WheelModel(None, standstill_noise_scale=0.1)
    m.update(WheelTwist(0, 0.0, 0.0, float("nan"), float("nan")))
    seg = m.update(WheelTwist(20 * MS, 0.0, 0.0, float("nan"), float("nan")))
    assert seg is not None and m.counters["standstill"] == 1
    np.testing.assert_allclose(seg.noise_density, WheelNoise().densities(None) * 0.01)
    seg = m.update(WheelTwist(40 * MS, 0.01, 0.0, float("nan"), float("nan")))
    assert seg is not None and m.counters["standstill"] == 1
    for bad in (0.0, -0.1, 1.5, float("nan")):
        with pytest.raises(ConfigError, match="standstill_noise_scale"):
            WheelModel(KAIST, standstill_noise_scale=bad)
    with pytest.raises(ConfigError, match="frontend.standstill_noise_scale"):
        FrontendConfig(standstill_noise_scale=0.0)


def test_counter_reset_is_counted_and_never_a_jump():
    v, w = 5.0, 0.2
    ts = stamps(200)
    ms = ticks_stream(FINE, v, w, ts, start=(10**12, 10**12))
    # the counters restart from zero at sample 100 and keep counting from there
    off = (ms[100].left_ticks - 5, ms[100].right_ticks - 7)
    ms = ms[:100] + [WheelTicks(m.stamp_ns, m.left_ticks - off[0], m.right_ticks - off[1])
                     for m in ms[100:]]
    model, pre = build(ms)
    assert model.counters["resets"] == 1
    d = pre.delta(int(ts[0]), int(ts[199]))
    # the reset interval holds the previous twist: exact for constant motion
    np.testing.assert_allclose(d.T_O0_O1, arc_pose(v, w, 1.99), atol=1e-6)
    # an implausible jump (1e6 ticks in 10 ms on KAIST = 48 km/s) is skipped the same way
    ms2 = ticks_stream(KAIST, v, w, ts)
    ms2 = ms2[:50] + [WheelTicks(m.stamp_ns, m.left_ticks + 10**6, m.right_ticks + 10**6)
                      for m in ms2[50:]]
    model2, pre2 = build(ms2, enc=KAIST)
    assert model2.counters["implausible_jumps"] == 1
    assert np.linalg.norm(pre2.delta(int(ts[0]), int(ts[199])).p_O0_O1) < 11.0


def test_non_increasing_stamps_are_ignored():
    m = WheelModel(KAIST)
    m.update(WheelTicks(100, 0, 0))
    assert m.update(WheelTicks(100, 5, 5)) is None
    assert m.update(WheelTicks(50, 5, 5)) is None
    assert m.counters["stamp_not_increasing"] == 2
    seg = m.update(WheelTicks(100 + 10 * MS, 10, 10))
    assert seg is not None and seg.t0_ns == 100
    with pytest.raises(GpsvwoError, match="kind changed"):
        m.update(WheelTwist(200 * MS, 1.0, 0.0))


def test_time_gap_is_counted_and_bridged_with_inflated_noise():
    v, w = 4.0, 0.1
    ts = np.concatenate([stamps(50), stamps(50, t0_ns=int(1e9) + 2_490 * MS)])  # 2 s gap
    model, pre = build(ticks_stream(FINE, v, w, ts))
    assert model.counters["gaps"] == 1
    t_a, t_b = int(ts[49]), int(ts[50])
    d = pre.delta(int(ts[0]), int(ts[-1]))
    # cumulative counters: the bridged gap keeps the distance and heading change
    np.testing.assert_allclose(d.T_O0_O1, arc_pose(v, w, (ts[-1] - ts[0]) * 1e-9), atol=1e-6)
    gap_cov = pre.delta(t_a, t_b).covariance
    tau = (t_b - t_a) * 1e-9
    _, B = step_jacobians(np.array([0, 0, w, v, 0, 0]), tau)
    q = WheelNoise().densities(FINE.wheelbase_m)
    np.testing.assert_allclose(gap_cov, 100.0 * B @ np.diag(q) @ B.T / tau, rtol=1e-6,
                               atol=1e-12)
    # a reset across a gap: zero motion
    ms = [WheelTicks(0, 1000, 1000), WheelTicks(2_000 * MS, 10, 10)]
    model, pre = build(ms, enc=KAIST)
    assert model.counters["gaps"] == 1 and model.counters["resets"] == 1
    np.testing.assert_array_equal(pre.delta(0, 2_000 * MS).p_O0_O1, np.zeros(3))


def test_twist_source_trapezoid_and_reported_sigmas():
    m = WheelModel(None)
    m.update(WheelTwist(0, 1.0, 0.1, 0.05, float("nan")))
    seg = m.update(WheelTwist(20 * MS, 2.0, 0.3, 0.05, float("nan")))
    assert seg is not None
    np.testing.assert_allclose(seg.twist, [0, 0, 0.2, 1.5, 0, 0])
    assert seg.noise_density[3] == pytest.approx(0.05**2 * 0.02)  # per-message σ -> density
    assert seg.noise_density[2] == pytest.approx(0.01**2)  # config (fallback σ_ωz)
    assert m.counters["reported_sigma_used"] == 1


# --------------------------------------------------------------------------- interpolation
def random_segments(rng, n, dt_ms=10):
    ts = stamps(n + 1, dt_ms=dt_ms)
    tw = np.zeros((n, 6))
    tw[:, 2] = rng.uniform(-0.5, 0.5, n)
    tw[:, 3] = rng.uniform(0.0, 12.0, n)
    return ts, tw


def fill(pre, ts, tw, q, cuts=()):
    """Add segments, splitting them at the stamps ``cuts`` (same twist on both sides)."""
    for k in range(len(tw)):
        a, b = int(ts[k]), int(ts[k + 1])
        inner = sorted(c for c in cuts if a < c < b)
        for x, y in zip([a, *inner], [*inner, b], strict=True):
            pre.add_segment(x, y, tw[k], q)


def test_interpolation_at_both_ends_equals_integrating_finer_data(seeded_rng):
    ts, tw = random_segments(seeded_rng, 60)
    q = WheelNoise().densities(1.5)
    t0, t1 = int(ts[5]) + 2_345_678, int(ts[47]) + 8_765_432
    coarse = WheelPreintegrator()
    fill(coarse, ts, tw, q)
    fine = WheelPreintegrator()
    fill(fine, ts, tw, q, cuts=(t0, t1))
    d_c, d_f = coarse.delta(t0, t1), fine.delta(t0, t1)
    np.testing.assert_allclose(d_c.T_O0_O1, d_f.T_O0_O1, atol=1e-12)
    np.testing.assert_allclose(d_c.covariance, d_f.covariance, rtol=1e-10,
                               atol=ulp_tolerance(d_f.covariance))
    # data 5× finer everywhere: same motion, covariance equal to second order in the step
    finer = WheelPreintegrator()
    cuts = [int(a) + j * 2 * MS for a in ts[:-1] for j in range(1, 5)] + [t0, t1]
    fill(finer, ts, tw, q, cuts=cuts)
    d_5 = finer.delta(t0, t1)
    np.testing.assert_allclose(d_5.T_O0_O1, d_c.T_O0_O1, atol=1e-12)
    np.testing.assert_allclose(d_5.covariance, d_c.covariance, rtol=1e-3, atol=1e-12)


def test_composition_of_deltas_and_of_their_covariances(seeded_rng):
    ts, tw = random_segments(seeded_rng, 100)
    q = WheelNoise().densities(1.5)
    pre = WheelPreintegrator()
    fill(pre, ts, tw, q)
    t0, t2 = int(ts[3]) + 4 * MS, int(ts[95]) + 7 * MS
    for t1, rtol in ((int(ts[50]), 1e-9), (int(ts[50]) + 3_333_333, 1e-5)):
        d01, d12, d02 = pre.delta(t0, t1), pre.delta(t1, t2), pre.delta(t0, t2)
        np.testing.assert_allclose(d01.T_O0_O1 @ d12.T_O0_O1, d02.T_O0_O1, atol=1e-12)
        Ad = se3_adjoint(T_inverse(d12.T_O0_O1))
        P = Ad @ d01.covariance @ Ad.T + d12.covariance
        np.testing.assert_allclose(P, d02.covariance, rtol=rtol, atol=1e-12 * rtol)
        assert d01.distance_m + d12.distance_m == pytest.approx(d02.distance_m, rel=1e-12)
    # the closed-form sum equals the step-by-step recursion Σ ← A Σ Aᵀ + B Q Bᵀ / τ
    P = np.zeros((6, 6))
    for k in range(3, 95):
        a, b = max(int(ts[k]), t0), min(int(ts[k + 1]), t2)
        A, B = step_jacobians(tw[k], (b - a) * 1e-9)
        P = A @ P @ A.T + B @ np.diag(q) @ B.T / ((b - a) * 1e-9)
    A, B = step_jacobians(tw[95], 7e-3)
    P = A @ P @ A.T + B @ np.diag(q) @ B.T / 7e-3
    np.testing.assert_allclose(P, pre.delta(t0, t2).covariance, rtol=1e-9, atol=ulp_tolerance(P))


def test_zero_length_delta_and_out_of_buffer_errors():
    ts, tw = random_segments(np.random.default_rng(1), 10)
    pre = WheelPreintegrator()
    fill(pre, ts, tw, WheelNoise().densities(1.5))
    d = pre.delta(int(ts[4]) + 1, int(ts[4]) + 1)
    np.testing.assert_array_equal(d.T_O0_O1, np.eye(4))
    np.testing.assert_array_equal(d.covariance, np.zeros((6, 6)))
    with pytest.raises(OutOfBufferError):
        pre.delta(int(ts[0]) - 1, int(ts[3]))
    with pytest.raises(OutOfBufferError):
        pre.delta(int(ts[2]), int(ts[-1]) + 1)
    with pytest.raises(GpsvwoError, match="t0 <= t1"):
        pre.delta(int(ts[3]), int(ts[2]))
    with pytest.raises(GpsvwoError, match="contiguous"):
        pre.add_segment(int(ts[-1]) + 5, int(ts[-1]) + 10, tw[0], tw[0])


# --------------------------------------------------------------------------- Monte Carlo
def _so3_exp_batch(phi):
    th = np.linalg.norm(phi, axis=1)[:, None, None]
    K = np.zeros((len(phi), 3, 3))
    K[:, 0, 1], K[:, 0, 2], K[:, 1, 2] = -phi[:, 2], phi[:, 1], -phi[:, 0]
    K = K - K.transpose(0, 2, 1)
    ths = np.where(th < 1e-8, 1.0, th)
    A = np.where(th < 1e-8, 1.0, np.sin(ths) / ths)
    B = np.where(th < 1e-8, 0.5, (1 - np.cos(ths)) / ths**2)
    C = np.where(th < 1e-8, 1 / 6, (ths - np.sin(ths)) / ths**3)
    KK = K @ K
    return np.eye(3) + A * K + B * KK, np.eye(3) + B * K + C * KK, K


def test_covariance_matches_monte_carlo(seeded_rng):
    """Sample the model's noise (white, density σ²: N(0, σ²/τ) per interval) and integrate."""
    rng = seeded_rng
    noise = WheelNoise()
    enc = KAIST
    ts = stamps(101)
    ms = ticks_stream(enc, 8.0, 0.35, ts)
    model, pre = build(ms, enc=enc)
    t0, t1 = int(ts[2]) + 4 * MS, int(ts[98]) + 6 * MS
    d = pre.delta(t0, t1)
    segs = _segments(enc, ms)
    N = 20000
    R = np.broadcast_to(np.eye(3), (N, 3, 3)).copy()
    p = np.zeros((N, 3))
    b = enc.wheelbase_m
    for seg in segs:
        a, e = max(seg.t0_ns, t0), min(seg.t1_ns, t1)
        if e <= a:
            continue
        tau = (e - a) * 1e-9
        s = 1.0 / math.sqrt(tau)
        n_l = rng.normal(0, noise.sigma_wheel_speed * s, N)  # wheel speeds, eq. (2)
        n_r = rng.normal(0, noise.sigma_wheel_speed * s, N)
        xi = np.tile(seg.twist, (N, 1))
        xi[:, 0] += rng.normal(0, noise.sigma_omega_xy * s, N)
        xi[:, 1] += rng.normal(0, noise.sigma_omega_xy * s, N)
        xi[:, 2] += (n_r - n_l) / b
        xi[:, 3] += 0.5 * (n_l + n_r)
        xi[:, 4] += rng.normal(0, noise.sigma_vy * s, N)
        xi[:, 5] += rng.normal(0, noise.sigma_vz * s, N)
        dR, Jl, _ = _so3_exp_batch(xi[:, :3] * tau)
        dp = np.einsum("nij,nj->ni", Jl, xi[:, 3:] * tau)
        p = p + np.einsum("nij,nj->ni", R, dp)
        R = R @ dR
    # ξ = Log(T̂⁻¹ T): δθ from the rotation, δp = J_l(δθ)⁻¹ R̂ᵀ (p − p̂)
    Rh, ph = d.R_O0_O1, d.p_O0_O1
    E = Rh.T @ R
    W = 0.5 * (E - E.transpose(0, 2, 1))
    phi = np.stack([W[:, 2, 1], W[:, 0, 2], W[:, 1, 0]], axis=1)
    phi *= (np.arcsin(np.clip(np.linalg.norm(phi, axis=1), 0, 1)) /
            np.maximum(np.linalg.norm(phi, axis=1), 1e-300))[:, None]
    _, Jl, K = _so3_exp_batch(phi)
    dp = np.linalg.solve(Jl, ((p - ph) @ Rh)[..., None])[..., 0]
    X = np.hstack([phi, dp])
    S = np.cov(X.T)
    P = d.covariance
    np.testing.assert_allclose(np.diag(S), np.diag(P), rtol=0.10)
    Li = np.linalg.inv(np.linalg.cholesky(P))
    assert np.abs(Li @ S @ Li.T - np.eye(6)).max() < 0.10


def _segments(enc, ms):
    model = WheelModel(enc)
    out = []
    for m in ms:
        seg = model.update(m)
        if seg is not None:
            out.append(seg)
    return out


# --------------------------------------------------------------------------- Jacobians
def test_batched_right_jacobian_matches_geometry(seeded_rng):
    xs = seeded_rng.normal(size=(40, 6))
    for i, th in enumerate(np.geomspace(1e-9, 3.0, 40)):
        xs[i, :3] *= th / np.linalg.norm(xs[i, :3])
    xs[0, :3] = 0.0
    Jr, Q = se3_right_jacobian_batch(xs)
    for x, J, Qk in zip(xs, Jr, Q, strict=True):
        ref = se3_right_jacobian(x)
        assert_close_ulps(J, ref[:3, :3])
        assert_close_ulps(Qk, ref[3:, :3], scale=x, ulps=256)


@pytest.mark.parametrize("twist", [[0, 0, 0.4, 9.0, 0, 0], [0.1, -0.2, 0.3, 2.0, 0.5, -0.4],
                                   [0, 0, 0, 3.0, 0, 0]])
def test_step_jacobians_numerically(twist):
    xi = np.asarray(twist, dtype=float)
    dt = 0.05
    A, B = step_jacobians(xi, dt)
    step = se3_exp(xi * dt)
    T0 = se3_exp(np.array([0.1, 0.2, -0.3, 1.0, 2.0, 3.0]))
    # δ_{k+1} w.r.t. δ_k: T0 Exp(δ) · step
    A_num = numerical_jacobian(lambda T: T @ step, T0, retract=se3_retract, local=se3_local)
    np.testing.assert_allclose(A, A_num, atol=1e-7)
    B_num = numerical_jacobian(lambda n: T0 @ se3_exp((xi + n) * dt), np.zeros(6),
                               local=se3_local)
    np.testing.assert_allclose(B, B_num, atol=1e-7)


def test_calibration_and_stamp_jacobians_numerically():
    ts = stamps(60)
    # a varying path: speed and curvature change along the way
    v = 5.0 + 2.0 * np.sin(np.arange(60) / 7.0)
    w = 0.4 * np.cos(np.arange(60) / 9.0)
    left = np.cumsum(np.r_[0, (v[1:] - 0.5 * w[1:] * KAIST.wheelbase_m) * 0.01]) / (
        math.pi * KAIST.left_diameter_m) * KAIST.resolution
    right = np.cumsum(np.r_[0, (v[1:] + 0.5 * w[1:] * KAIST.wheelbase_m) * 0.01]) / (
        math.pi * KAIST.right_diameter_m) * KAIST.resolution
    ms = [WheelTicks(int(s), int(round(a)), int(round(b)))
          for s, a, b in zip(ts, left, right, strict=True)]
    t0, t1 = int(ts[4]) + 3 * MS, int(ts[55]) + 6 * MS
    _, pre = build(ms, enc=KAIST)
    d, J = pre.delta_with_jacobians(t0, t1)
    np.testing.assert_array_equal(d.T_O0_O1, pre.delta(t0, t1).T_O0_O1)

    def delta_for(c):
        enc = EncoderCalibration(KAIST.resolution, *c)
        return build(ms, enc=enc)[1].delta(t0, t1).T_O0_O1

    c0 = np.array([KAIST.left_diameter_m, KAIST.right_diameter_m, KAIST.wheelbase_m])
    H_num = numerical_jacobian(delta_for, c0, local=se3_local, eps=1e-6)
    np.testing.assert_allclose(J.H_delta_D_calib, H_num, rtol=1e-5, atol=1e-7)
    H_t1 = numerical_jacobian(lambda s: pre.delta(t0, t1 + int(round(s * 1e9))).T_O0_O1, 0.0,
                              local=se3_local, eps=1e-4)
    np.testing.assert_allclose(J.H_delta_D_t1, H_t1[:, 0], atol=1e-6)
    H_t0 = numerical_jacobian(lambda s: pre.delta(t0 + int(round(s * 1e9)), t1).T_O0_O1, 0.0,
                              local=se3_local, eps=1e-4)
    np.testing.assert_allclose(J.H_delta_D_t0, H_t0[:, 0], atol=1e-6)


# --------------------------------------------------------------------------- memory
def test_discard_before_bounds_memory_and_keeps_deltas(seeded_rng):
    ts, tw = random_segments(seeded_rng, 20000)
    q = WheelNoise().densities(1.5)
    pre = WheelPreintegrator()
    ref = WheelPreintegrator()
    fill(ref, ts[:301], tw[:300], q)
    t0, t1 = int(ts[120]) + 1_234_567, int(ts[290]) + 7 * MS
    before = ref.delta(t0, t1)
    for k in range(len(tw)):
        pre.add_segment(int(ts[k]), int(ts[k + 1]), tw[k], q)
        if k == 299:
            d = pre.delta(t0, t1)
            np.testing.assert_allclose(d.T_O0_O1, before.T_O0_O1, atol=1e-12)
        if k % 10 == 0 and k >= 300:
            pre.discard_before(int(ts[k]) - 500 * MS)
        if k == 1000:
            cap = pre.capacity
    assert len(pre) <= 70 and pre.capacity == cap <= 512
    assert pre.counters["compactions"] > 10
    # deltas after many re-anchorings are the same as on a fresh buffer
    fresh = WheelPreintegrator()
    fill(fresh, ts[-61:], tw[-60:], q)
    a, b = int(ts[-50]) + 3 * MS, int(ts[-2]) + 1 * MS
    np.testing.assert_allclose(pre.delta(a, b).T_O0_O1, fresh.delta(a, b).T_O0_O1, atol=1e-9)
    np.testing.assert_allclose(pre.delta(a, b).covariance, fresh.delta(a, b).covariance,
                               rtol=1e-7, atol=ulp_tolerance(fresh.delta(a, b).covariance))
    with pytest.raises(OutOfBufferError):
        pre.delta(int(ts[0]), int(ts[5]))


def test_hard_cap_drops_the_oldest():
    ts, tw = random_segments(np.random.default_rng(3), 500)
    pre = WheelPreintegrator(max_segments=100)
    fill(pre, ts, tw, WheelNoise().densities(1.5))
    assert len(pre) == 100 and pre.counters["overflow_dropped"] == 400
    assert pre.t_begin_ns == int(ts[400])
    pre.delta(int(ts[400]), int(ts[500]))
    assert pre.capacity <= 125 and pre.counters["compactions"] <= 400 // 25 + 2
