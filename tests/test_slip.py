"""Wheel slip (issue 10, "a burst of wheel slip"): the front-end's wheel-vs-camera rotation
check, the back-ends' GPS re-alignment after a divergence, and a short simulated drive with
camera where a slip burst is injected (``benchmarks/faults/faults.py``).

The no-camera case (only the GPS re-alignment can recover) is in ``tests/test_faults.py``.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest
import yaml
from fault_runs import run_against_truth  # noqa: E402
from scipy.spatial.transform import Rotation
from scipy.stats import chi2

from gpsvwo.backends.common.gps_init import realign_extrinsic
from gpsvwo.errors import ConfigError
from gpsvwo.frontend.events import KeyframeEvent
from gpsvwo.frontend.frontend import Frontend, FrontendConfig
from gpsvwo.frontend.slip import (
    camera_jumped,
    camera_rotation,
    check_rotation,
    rotation_about,
    window_chi2,
    window_chi2_run,
)
from gpsvwo.geometry import rot_z, so3_exp, so3_log
from gpsvwo.pipeline import Estimator
from gpsvwo.simulation.scenarios import scenario_config
from gpsvwo.simulation.simulate import simulate
from gpsvwo.testing import faults

# camera of the simulated car: x right, y down, z forward (R_O_C maps C into O)
R_O_C = np.array([[0.0, 0.0, 1.0], [-1.0, 0.0, 0.0], [0.0, -1.0, 0.0]])


def _views(R_C0_C1: np.ndarray, t_C0_C1: np.ndarray, n: int = 400, noise: float = 6e-4,
           seed: int = 0) -> tuple[np.ndarray, np.ndarray]:
    """Normalized coordinates of n points seen from C0 and from C1 (pose in C0)."""
    rng = np.random.default_rng(seed)
    P0 = np.column_stack([rng.uniform(-20, 20, n), rng.uniform(-4, 2, n), rng.uniform(6, 60, n)])
    P1 = (P0 - t_C0_C1) @ R_C0_C1            # X_C1 = R_C0_C1ᵀ (X_C0 - t)
    x0 = P0[:, :2] / P0[:, 2:] + rng.normal(0, noise, (n, 2))
    x1 = P1[:, :2] / P1[:, 2:] + rng.normal(0, noise, (n, 2))
    return x0, x1


def _angle_deg(Ra: np.ndarray, Rb: np.ndarray) -> float:
    return math.degrees(float(np.linalg.norm(so3_log(Ra.T @ Rb))))


@pytest.mark.parametrize("fast", [True, False])
def test_camera_rotation_forward_motion_and_pure_rotation(fast):
    R = rotation_about([0.05, 1.0, 0.02], 0.06)          # mostly yaw (about C's y)
    x0, x1 = _views(R, np.array([0.03, 0.0, 0.8]))
    out = camera_rotation(x0, x1, max_points=None if not fast else 400, thorough=not fast)
    assert out is not None
    R_est, method, inliers = out
    assert method == "essential" and inliers > 200
    # no sigma reported: a bound of the slip check's scale (half its 0.43 deg camera
    # sigma), not of the estimate's accuracy (measured 0.004 deg at 546e785)
    assert _angle_deg(R_est, R) < 0.2
    # no translation: the rotation-only fit, exact up to the noise
    x0, x1 = _views(R, np.zeros(3), noise=0.0)
    R_est, method, _ = camera_rotation(x0, x1)
    assert method == "rotation" and _angle_deg(R_est, R) < 1e-6
    # too few points: no estimate
    assert camera_rotation(x0[:5], x1[:5]) is None


@pytest.mark.parametrize("thorough", [False, True])
def test_camera_rotation_of_a_slow_turn_counts_the_far_points(thorough):
    """A turn at walking pace: 0.3 m between the frames, the points 6-60 m away (up to 200
    baselines). All of them vote in the chirality check; OpenCV's default overload counted
    only those within 50 baselines and this rotation went unchecked (city-slip-s3, 284 s)."""
    R = rotation_about([0.0, 1.0, 0.0], math.radians(1.8))
    x0, x1 = _views(R, np.array([0.02, 0.0, 0.3]), n=100)
    out = camera_rotation(x0, x1, max_points=100, thorough=thorough)
    assert out is not None
    R_est, method, inliers = out
    assert method == "essential" and inliers >= 80
    # little parallax: the rotation / translation ambiguity leaves ~0.6-0.8 deg here,
    # under the slip check's 0.43 deg camera sigma times its gate
    assert _angle_deg(R_est, R) < 1.0


def test_check_rotation_flags_a_slipping_wheel_and_passes_a_rolling_one():
    yaw = 0.03                                            # true yaw of O over the interval
    R_O0_O1 = rot_z(yaw)
    R_C = R_O_C.T @ R_O0_O1 @ R_O_C
    t_C = R_O_C.T @ np.array([0.8, 0.0, 0.0])
    x0, x1 = _views(R_C, t_C, seed=1)
    cov = (0.003**2) * np.eye(3)
    kw = dict(camera_sigma_rad=0.0075, gate_chi2=25.9)
    ok = check_rotation(R_O0_O1, cov, R_O_C, x0, x1, **kw)
    # ``slip`` is the χ² gate; the angles are bounds of the check's scale (its camera sigma
    # is 0.43 deg): measured 0.034 deg here, 0.012 deg off the slip and 0.013 deg for the
    # camera's rotation below, at 546e785
    assert ok is not None and not ok.slip and math.degrees(ok.angle_rad) < 0.3
    # the left wheel 15 % fast at 8 m/s for 0.1 s: ~0.08 rad of yaw that is not there
    bad = check_rotation(rot_z(yaw - 0.08), cov, R_O_C, x0, x1, **kw)
    assert bad is not None and bad.slip
    assert abs(math.degrees(bad.angle_rad) - math.degrees(0.08)) < 0.3
    assert _angle_deg(bad.R_C0_C1, R_C) < 0.2               # the camera's rotation is right


def test_window_chi2_sums_a_sustained_discrepancy_not_a_lone_one():
    """A slip of -1.5 deg per keyframe (under the one-keyframe gate) stands out over 3
    keyframes; one 1.4 deg error among clean keyframes does not (city-slip-s3, 260 s)."""
    S = (0.0075**2 + 0.003**2) * np.eye(3)
    gate = 25.9
    yaw = lambda deg: np.array([0.0, 0.0, math.radians(deg)])  # noqa: E731
    sustained = [(yaw(d), S) for d in (0.18, -0.94, -1.77, -1.69)]
    assert max(float(p @ np.linalg.solve(S, p)) for p, _ in sustained) < gate
    assert window_chi2(sustained[:3]) < gate < window_chi2(sustained)
    # the newest run of 3 is what trips: -0.94 - 1.77 - 1.69 deg over 3 keyframes
    p3 = sum(p for p, _ in sustained[1:])
    assert window_chi2(sustained) == pytest.approx(float(p3 @ np.linalg.solve(3 * S, p3)))
    assert window_chi2_run(sustained) == (window_chi2(sustained), 3)
    assert window_chi2_run([]) == (0.0, 0)
    lone = [(yaw(d), S) for d in (0.15, 0.12, 1.39, 0.15, 0.46)]
    assert window_chi2(lone) < gate
    # a sum that cancels is not slip, and an empty window is 0
    assert window_chi2([(yaw(-1.7), S), (yaw(1.7), S)]) < gate
    assert window_chi2([]) == 0.0


def test_camera_jump_tells_a_camera_error_from_a_slip_onset():
    """Fig. 3's clean drive at 158.9 s: the camera reads 3.3 deg in 0.1 s on a straight road
    (0.58 rad/s) after 0: its rate jumped, the wheels' did not -- a camera error. A wheel
    starting to slip reads 0.8 rad/s the camera does not see: slip."""
    straight = (0.0, 0.0)
    assert camera_jumped(straight, (0.0, 0.58))
    assert not camera_jumped(straight, (0.8, 0.0))
    # in a turn both rates move together: the wheels' change is the larger one here
    assert not camera_jumped((0.3, 0.3), (0.5, 0.45))
    # a slip against the turn's yaw acceleration: the camera's change (0.15 rad/s, the real
    # turn) is larger than the wheels' (0.05) but within what a car does in 0.1 s
    assert camera_jumped((0.3, 0.3), (0.35, 0.45))
    assert not camera_jumped((0.3, 0.3), (0.35, 0.45), min_jump_radps=2.0 * 0.1)
    assert camera_jumped(straight, (0.0, 0.58), min_jump_radps=2.0 * 0.1)


def test_frontend_slip_config_is_checked():
    with pytest.raises(ConfigError, match="slip_chi2_prob"):
        FrontendConfig(slip_chi2_prob=1.0)
    with pytest.raises(ConfigError, match="slip_min_tracks"):
        FrontendConfig(slip_min_tracks=3)
    with pytest.raises(ConfigError, match="slip_check"):
        FrontendConfig(slip_check="yes")  # type: ignore[arg-type]
    with pytest.raises(ConfigError, match="slip_window"):
        FrontendConfig(slip_window=0)
    with pytest.raises(ConfigError, match="slip_keyframe_chi2_prob"):
        FrontendConfig(slip_keyframe_chi2_prob=0.999999)   # above slip_chi2_prob


def test_realign_extrinsic_turns_the_yaw_back():
    """Odometry turned by 70 deg against E (a slip burst) is re-aligned from 50 fixes."""
    rng = np.random.default_rng(2)
    s = np.linspace(0.0, 100.0, 50)
    p_V = np.column_stack([s, 5.0 * np.sin(s / 30.0), np.zeros_like(s)])   # odometry in V
    R_E_V, p_E_V = rot_z(0.4), np.array([10.0, -5.0, 1.0])                # current (wrong)
    turn = math.radians(-70.0)
    R_true, p_true = rot_z(turn) @ R_E_V, np.array([30.0, 7.0, 1.0])
    z = p_V @ R_true.T + p_true + rng.normal(0.0, 1.0, p_V.shape)
    re = realign_extrinsic(R_E_V, p_E_V, p_V, z, np.ones_like(z))
    assert re is not None
    # the turn is about E's z only, so the rotation error is the yaw error: within 3 of the
    # reported sigma (measured 0.31 deg against 0.45 deg; were bare 1.5 deg)
    assert abs(math.degrees(re.dyaw_rad) + 70.0) < 3.0 * math.degrees(re.yaw_sigma_rad)
    assert _angle_deg(re.R_E_V, R_true) < 3.0 * math.degrees(re.yaw_sigma_rad)
    # no sigma reported for p_E_V: 1 m fixes over 50 fixes give ~0.14 m at their centroid
    # and the yaw sigma ~0.40 m over the 50 m to V's origin: 2 m is ~4.7 sigma (0.32 m
    # measured at 546e785)
    assert np.linalg.norm(re.p_E_V[:2] - p_true[:2]) < 2.0
    # the sigma itself: a sanity band (measured 0.45 deg)
    assert 0.1 < math.degrees(re.yaw_sigma_rad) < 2.0
    # the residual of N(0, I) fixes after a 4-parameter fit (yaw, translation):
    # n·rmse² ~ χ²(3n - 4); measured 1.65 m in [1.39, 2.04] (was < 2.5 m)
    lo, hi = np.sqrt(chi2.ppf([0.0005, 0.9995], 3 * re.n - 4) / re.n)
    assert lo < re.rmse_m < hi, (re.rmse_m, lo, hi)
    # too short a path, or an inconsistent odometry: no re-alignment
    assert realign_extrinsic(R_E_V, p_E_V, p_V[:5] * 0.1, z[:5], np.ones((5, 3)),
                             min_fixes=3) is None
    z_bad = z.copy()
    z_bad[25:] += np.array([60.0, 0.0, 0.0])
    assert realign_extrinsic(R_E_V, p_E_V, p_V, z_bad, np.ones_like(z)) is None


# --------------------------------------------------------------------------- a drive
@pytest.fixture(scope="module")
def slip_drive(tmp_path_factory) -> Path:
    """A 60 s city drive with the feature-level camera; the left wheel slips 15 % over
    40-42 s."""
    cfg = scenario_config("city", {"trajectory": {"duration_s": 60.0},
                                   "gps": {"model": "white"}}, seed=2)
    out = tmp_path_factory.mktemp("slip") / "base"
    simulate(cfg, out, images=False)
    folder = faults.copy_sequence(out, out.parent / "slip")
    faults.wheel_slip(folder, start_s=40.0, duration_s=2.0, fraction=0.15)
    return folder


def _run(folder: Path, backend: str, extra: dict | None = None) -> dict:
    return run_against_truth(folder, {"backend": backend, "tracker": "sim", **(extra or {})})


@pytest.mark.slow
def test_slip_burst_with_camera_is_detected_and_bridged(slip_drive):
    """With the camera the slip is seen at once: the estimate never diverges, the status is
    DEGRADED while it lasts, and the slip is counted by the front-end and the back-end."""
    r = _run(slip_drive, "msckf")
    fe = r["diag"]["frontend"]
    assert fe["slip_episodes"] == 1 and 15 <= fe["slip_keyframes"] <= 21
    assert r["diag"]["backend"]["wheel_slip_keyframes"] == fe["slip_keyframes"]
    assert r["diag"]["backend"]["recoveries"] == 0
    during = (r["t"] >= 40.0) & (r["t"] < 42.0)
    assert np.mean(r["status"][during] == "degraded") > 0.9
    assert not np.any(r["status"][(r["t"] > 30.0) & (r["t"] < 39.9)] == "degraded")
    after = r["t"] >= 40.0
    # a recorded baseline: measured 0.62 m at 546e785; 4 m is 1.6x the white fixes' RMSE
    # (sqrt(6) m), i.e. the estimate never leaves the GPS level. The position NEES stays
    # under χ²(3)'s 99.9% (measured max 0.37); it does not replace the 4 m: the covariance
    # is conservative and its bound reaches 7.4 m
    assert np.max(r["err"][after]) < 4.0, np.max(r["err"][after])
    assert np.max(r["nees"][after]) < chi2.ppf(0.999, 3), np.max(r["nees"][after])


@pytest.mark.slow
def test_slip_check_off_reproduces_the_divergence(slip_drive):
    """The same drive with the check off: the heading error makes the position run away
    (what the check prevents)."""
    r = _run(slip_drive, "msckf", {"frontend": {"slip_check": False}})
    assert "slip_keyframes" not in r["diag"]["frontend"]
    assert np.max(r["err"][r["t"] >= 40.0]) > 20.0


@pytest.fixture(scope="module")
def slip5_drive(slip_drive) -> Path:
    """The same drive with a milder slip: the left wheel 5 % slow over 40-41 s."""
    folder = faults.copy_sequence(slip_drive.parent / "base", slip_drive.parent / "slip5")
    faults.wheel_slip(folder, start_s=40.0, duration_s=1.0, fraction=0.05)
    return folder


def _keyframes(folder: Path, monkeypatch, **settings) -> tuple[list, object]:
    """Run the MSCKF's VWO on ``folder`` (``settings`` added to its config); return the
    front-end's keyframe events and the run's result."""
    kfs: list = []
    orig = Frontend.process

    def process(self, m):
        out = orig(self, m)
        kfs.extend(e for e in out if isinstance(e, KeyframeEvent))
        return out

    with monkeypatch.context() as mp:
        mp.setattr(Frontend, "process", process)
        res = Estimator({"backend": "msckf", "tracker": "sim", "variant": "vwo",
                         **settings}).run(folder)
    return kfs, res


@pytest.mark.slow
def test_summed_slip_test_also_takes_back_the_keyframes_it_let_pass(slip5_drive, monkeypatch):
    """A 5 % slip of one wheel: ~1.9° of false yaw per keyframe, outside the keyframe's own
    gate but under the one-keyframe gate, so the summed test fires only on the second
    keyframe. The corrected delta also takes back the first one's error: over the burst the
    emitted deltas turn as the car did, within a degree."""
    folder = slip5_drive
    o = yaml.safe_load((folder / "simulation" / "truth.yaml").read_text())["origin"]
    kfs, res = _keyframes(folder, monkeypatch, dataset={
        "origin_lat_lon_alt": [o["lat_deg"], o["lon_deg"], o["alt_m"]]})
    assert res.diagnostics["frontend"]["slip_episodes"] >= 1
    t0 = faults.t0_ns(folder)
    a, b = t0 + int(39.5e9), t0 + int(42.0e9)
    span = [e for e in kfs if a < e.stamp_ns <= b]
    yaw = sum(float(so3_log(np.asarray(e.wheel.R_O0_O1))[2]) for e in span)
    g = np.loadtxt(folder / "simulation" / "ground_truth.csv", delimiter=",")
    i0 = int(np.searchsorted(g[:, 0], span[0].wheel.t0_ns))
    i1 = int(np.searchsorted(g[:, 0], span[-1].wheel.t1_ns))
    q = g[[i0, i1]][:, [5, 6, 7, 4]]           # ground_truth.csv: qw qx qy qz
    R0, R1 = Rotation.from_quat(q).as_matrix()
    true_yaw = float(so3_log(R0.T @ R1)[2])
    # a recorded baseline: measured -0.39 deg at 546e785; 1 deg sits between it and the
    # ~1.9 deg of the first keyframe that would stay in without the take-back (the deltas'
    # own yaw sigma, summed over the 25 keyframes, is 1.6 deg: no tighter bound)
    assert abs(math.degrees(yaw - true_yaw)) < 1.0, math.degrees(yaw - true_yaw)
    # the same correction as revisions of the earlier keyframes (for the smoother): each
    # names an emitted interval and turns its delta by what the slip keyframe takes back
    by_t1 = {e.stamp_ns: e for e in span}
    revised = {e.stamp_ns: e for e in span if e.wheel_revisions}
    assert revised and all(e.wheel_slip for e in revised.values())
    for e in revised.values():
        for r in e.wheel_revisions:
            prev = by_t1[r.delta.t1_ns]
            assert (r.delta.t0_ns, r.delta.t1_ns) == (prev.wheel.t0_ns, prev.wheel.t1_ns)
            assert not prev.wheel_slip and r.yaw_correction_rad != 0.0
            np.testing.assert_allclose(
                r.delta.R_O0_O1, np.asarray(prev.wheel.R_O0_O1) @ so3_exp(
                    np.array([0.0, 0.0, r.yaw_correction_rad])), atol=1e-12)
            assert r.delta.covariance[2, 2] == pytest.approx(0.0075**2)
        # the slip keyframe's own yaw variance plus one per revision it takes back
        assert e.wheel.covariance[2, 2] == pytest.approx(
            (1 + len(e.wheel_revisions)) * 0.0075**2)


def _yaw_error_deg(folder: Path, settings: dict, at_s: tuple[float, ...]) -> list[float]:
    """The estimate's heading minus the truth's (deg) at the first estimates after ``at_s``."""
    o = yaml.safe_load((folder / "simulation" / "truth.yaml").read_text())["origin"]
    g = np.loadtxt(folder / "simulation" / "ground_truth.csv", delimiter=",")
    rows: list[tuple[int, float]] = []

    def on(e) -> None:
        i = min(int(np.searchsorted(g[:, 0], e.stamp_ns)), len(g) - 1)
        R = Rotation.from_quat(g[i, [5, 6, 7, 4]]).as_matrix()
        d = so3_log(R.T @ e.T_E_O[:3, :3])
        rows.append((e.stamp_ns, math.degrees(float(d[2]))))

    Estimator({**settings, "tracker": "sim", "dataset": {"origin_lat_lon_alt": [
        o["lat_deg"], o["lon_deg"], o["alt_m"]]}}, on_estimate=on).run(folder)
    t0 = faults.t0_ns(folder)
    t = np.array([(r[0] - t0) * 1e-9 for r in rows])
    return [rows[int(np.searchsorted(t, s))][1] for s in at_s]


@pytest.mark.slow
def test_the_smoother_revises_the_keyframes_a_late_slip_let_pass(slip5_drive):
    """The 5 % slip is found late, so the smoother replaces the wheel factors of the
    keyframes it let pass (still in its window) instead of taking their yaw back in the slip
    keyframe's factor. With the camera's factors also turning those keyframes, taking it back
    counted part of the correction twice: the heading came out of the burst 0.93° further off
    than it went in (measured before the revision became the behaviour; docs/smoother.md)."""
    before, after = _yaw_error_deg(slip5_drive, {"backend": "smoother", "variant": "vwo"},
                                   (39.5, 45.0))
    print(f"heading turn through the burst: {after - before:+.2f} deg")
    # a recorded baseline: measured +0.03 deg at 546e785, against 0.93 deg when the
    # correction was counted twice
    assert abs(after - before) < 0.2


@pytest.fixture(scope="module")
def slip_edges_drive(slip_drive) -> Path:
    """The same drive with a 5 % slip (the left wheel fast) that starts and ends inside
    keyframe intervals: 40.07-41.27 s."""
    folder = faults.copy_sequence(slip_drive.parent / "base", slip_drive.parent / "edges")
    faults.wheel_slip(folder, start_s=40.07, duration_s=1.2, fraction=-0.05)
    return folder


@pytest.mark.slow
def test_the_slip_bracket_corrects_the_keyframes_where_the_burst_starts_and_ends(
        slip_edges_drive, monkeypatch):
    """A burst that starts and ends inside keyframe intervals leaves part of its yaw in the
    first and last keyframe, under their own gate. The bracket also gives those two the
    camera's yaw: the emitted deltas then turn as the car did (without it, measured before the
    bracket became the behaviour, 1.4° of the slip got through)."""
    folder = slip_edges_drive
    g = np.loadtxt(folder / "simulation" / "ground_truth.csv", delimiter=",")
    t0 = faults.t0_ns(folder)
    kfs, _ = _keyframes(folder, monkeypatch, run={"max_seconds": 45.0})
    span = [e for e in kfs if t0 + int(39.5e9) < e.stamp_ns <= t0 + int(42.8e9)]
    yaw = sum(float(so3_log(np.asarray(e.wheel.R_O0_O1))[2]) for e in span)
    i0 = int(np.searchsorted(g[:, 0], span[0].wheel.t0_ns))
    i1 = int(np.searchsorted(g[:, 0], span[-1].wheel.t1_ns))
    R0, R1 = Rotation.from_quat(g[[i0, i1]][:, [5, 6, 7, 4]]).as_matrix()
    err = math.degrees(yaw - float(so3_log(R0.T @ R1)[2]))
    slips = [i for i, e in enumerate(span) if e.wheel_slip]
    assert slips, "the burst was not detected"
    after = span[slips[-1] + 1]   # the keyframe after the last slip keyframe
    # the tail took the camera's yaw (its variance) without being a slip keyframe, and the
    # slip keyframe's revisions reach one keyframe before the summed run
    assert not after.wheel_slip
    assert float(after.wheel.covariance[2, 2]) == pytest.approx(0.0075**2)
    first = span[slips[0]]
    assert first.wheel_revisions
    assert first.wheel_revisions[0].delta.t1_ns == span[slips[0] - len(
        first.wheel_revisions)].stamp_ns
    print(f"yaw error over the burst: {err:+.2f} deg")
    # a recorded baseline: measured +0.10 deg at 546e785, against 1.4 deg without the
    # bracket (the deltas' summed yaw sigma, 1.7 deg, gives no tighter bound)
    assert abs(err) < 0.4
