"""Estimation under injected faults (issue 10.2): the behaviour that matters most, fast.

A 200 s simulated city drive without camera (wheel + white GPS; simulating it takes ~2 s, a
run ~7 s) gets faults injected into copies of its data files by
``benchmarks/faults/faults.py`` -- the same injector as the benchmark. The full benchmark,
with the camera and every fault, is ``benchmarks/faults/run_faults.py``.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from fault_runs import run_against_truth, white_city_drive  # noqa: E402
from scipy.stats import chi2

from gpsvwo.datasets.kaist import KaistDataset
from gpsvwo.errors import DataFormatError
from gpsvwo.testing import faults

#: RMSE of the simulated white fixes, N(0, diag(1, 1, 4)) m²: sqrt(6) m. "Back at the GPS
#: level" is twice that (the errors measured at 546e785 are 1-2.2 m: see the tests)
GPS_RMSE_M = float(np.sqrt(6.0))

#: the position NEES (``run_against_truth``'s ``nees``, ~χ²(3) for a consistent
#: estimate) stays under this where the estimate is not diverged. It does not replace
#: the error bounds: the reported covariance is conservative (measured NEES ≤ 3.2 in
#: these windows) and its vertical sigma large, so the NEES bound reaches 8.6-28 m
NEES_MAX = float(chi2.ppf(0.999, 3))

#: the smoother's runs of these fault tests are in the slow tier; the msckf's stay quick
SMOOTHER_SLOW = pytest.param("smoother", marks=pytest.mark.slow)


@pytest.fixture(scope="module")
def drive(tmp_path_factory) -> Path:
    return white_city_drive(tmp_path_factory.mktemp("faults") / "base", 200.0, 3, camera=False)


def _run(folder: Path, backend: str, max_seconds: float | None = None) -> dict:
    return run_against_truth(folder, {"backend": backend, "tracker": "none",
                                      "frontend": {"use_camera": False},
                                      "run": {"max_seconds": max_seconds}})


@pytest.mark.slow
@pytest.mark.parametrize("backend", ["msckf", "smoother"])
def test_200m_gps_jump_is_rejected(drive, tmp_path, backend) -> None:
    """A 200 m jump held for 10 s changes the estimate no more than losing those fixes."""
    folder = faults.copy_sequence(drive, tmp_path / "jump")
    rec = faults.gps_jump(folder, start_s=100.0, duration_s=10.0, offset_m=200.0)
    assert rec.edited["sensor_data/gps.csv"] == 50
    ref_folder = faults.copy_sequence(drive, tmp_path / "gap")
    faults.gps_outage(ref_folder, start_s=100.0, duration_s=10.0)
    f, ref = _run(folder, backend, 125.0), _run(ref_folder, backend, 125.0)
    # the jump moves the estimate by no more than a few metres from where it is without
    # those fixes ...
    common, i, j = np.intersect1d(f["t_ns"], ref["t_ns"], return_indices=True)
    assert len(common) > 0.95 * len(ref["t_ns"])
    # (measured 5e-12 m for the msckf, 2e-10 m for the smoother at 546e785: a rejected
    # fix leaves no trace but rounding; 1 mm leaves 6 orders of magnitude for other
    # BLAS builds. Was 3 m)
    shift = np.linalg.norm(f["p"][i] - ref["p"][j], axis=1)
    assert shift.max() < 1e-3, f"moved {shift.max():.3g} m at t = {f['t'][i][shift.argmax()]:.1f}"
    # ... because the chi-square gate rejects the 50 jumped fixes
    rejected = f["metrics"]["gps_fixes_rejected"] - ref["metrics"]["gps_fixes_rejected"]
    assert rejected >= 45, (f["metrics"], ref["metrics"])
    # measured 2.21 m (msckf), 1.94 m (smoother), NEES 1.10 and 3.18 (was a bare 15 m)
    assert f["err"].max() < 2.0 * GPS_RMSE_M and f["nees"].max() < NEES_MAX
    assert f["t"][-1] >= 123.0


@pytest.mark.parametrize("backend", ["msckf", SMOOTHER_SLOW])
def test_120s_gps_outage_finishes_degraded(drive, tmp_path, backend) -> None:
    folder = faults.copy_sequence(drive, tmp_path / "outage")
    faults.gps_outage(folder, start_s=50.0, duration_s=120.0)
    f = _run(folder, backend)
    t, st = f["t"], f["status"]
    assert t[-1] >= f["end_s"] - 2.0                      # finished
    before = (t > 30.0) & (t < 50.0)
    during = (t > 60.0) & (t < 170.0)                     # 10 s in: degraded_after_s passed
    after = t > 185.0
    assert np.mean(st[before] == "degraded") < 0.05
    assert np.mean(st[during] == "degraded") > 0.95       # DEGRADED while the fault lasts
    assert np.mean(st[after] == "degraded") < 0.05        # and not once GPS is back
    # wheel-only dead reckoning for 120 s drifts, but the GPS brings it back
    # (measured 1.22 m msckf, 1.29 m smoother, NEES 0.86 and 0.82; was 5 m)
    assert f["err"][after].max() < 2.0 * GPS_RMSE_M, f["err"][after].max()
    assert f["nees"][after].max() < NEES_MAX, f["nees"][after].max()


@pytest.mark.slow
def test_time_going_backwards_is_skipped_and_counted(drive, tmp_path) -> None:
    folder = faults.copy_sequence(drive, tmp_path / "backwards")
    faults.time_backwards(folder, start_s=100.0, duration_s=20.0, back_s=3.0)
    ds = KaistDataset(folder)
    gps = [m.stamp_ns for m in ds.stream(["gps"])]
    assert np.all(np.diff(gps) > 0)
    # 3 s of 5 Hz fixes stamped at or before the last good one: 15 skipped records (their
    # rows in the re-sorted data_stamp.csv then find no record: counted too)
    assert ds.skips.counts["gps: stamp not increasing"] == 15
    assert set(ds.skips.counts) <= {"gps: stamp not increasing",
                                    "data_stamp: no matching record"}
    ex = ds.skips.examples["gps: stamp not increasing"][0]
    assert ex.startswith(f"{folder / 'sensor_data' / 'gps.csv'}:")
    with pytest.raises(DataFormatError):
        list(KaistDataset(folder, strict=True).stream(["gps"]))
    f = _run(folder, "msckf")
    assert f["t"][-1] >= f["end_s"] - 2.0
    assert f["skipped"].get("gps: stamp not increasing") == 15


@pytest.mark.parametrize("backend", ["msckf", SMOOTHER_SLOW])
def test_wheel_slip_burst_without_camera_recovers_from_gps(drive, tmp_path, backend) -> None:
    """A 2 s burst of 15 % left-wheel slip turns the heading by tens of degrees; without a
    camera nothing sees it until the GPS fixes are rejected for the streak length. The
    recovery then re-solves the extrinsic's yaw from the streak's fixes (one log line) and the
    error comes back to the GPS level, instead of running away for the rest of the drive."""
    folder = faults.copy_sequence(drive, tmp_path / "slip")
    faults.wheel_slip(folder, start_s=100.0, duration_s=2.0, fraction=0.15)
    f = _run(folder, backend, 150.0)
    t, err, st = f["t"], f["err"], f["status"]
    assert err[(t > 110.0) & (t < 118.0)].min() > 10.0     # it did diverge (103 m measured)
    late = t > 130.0
    # (measured 0.98 m msckf, 0.99 m smoother, NEES 0.64 and 0.70; was 6 m)
    assert err[late].max() < 2.0 * GPS_RMSE_M, err[late].max()
    assert f["nees"][late].max() < NEES_MAX, f["nees"][late].max()
    # DEGRADED from the GPS timeout on until the recovery has settled, not afterwards
    assert np.mean(st[(t > 114.0) & (t < 120.0)] == "degraded") > 0.95
    assert np.mean(st[t > 135.0] == "degraded") < 0.05


def test_blind_watch_counts_blind_stretches() -> None:
    from gpsvwo.pipeline import BlindWatch

    w = BlindWatch(min_tracks=10, blind_s=1.0)
    s = 1_000_000_000
    w.keyframe(0, 50)
    assert not w.degraded(0)
    for k in range(1, 31):                   # 3 s of blind frames at 10 Hz
        w.keyframe(k * s // 10, 3)
    assert not w.degraded(s // 10 + s // 2)  # 0.5 s into the stretch
    assert w.degraded(30 * s // 10)          # 2.9 s into it
    w.keyframe(31 * s // 10, 40)             # tracks are back
    assert not w.degraded(31 * s // 10)
    assert w.stats() == {"blind_frames": 30, "episodes": 1, "degraded_estimates": 1}


@pytest.fixture(scope="module")
def camera_drive(tmp_path_factory) -> Path:
    return white_city_drive(tmp_path_factory.mktemp("faults_cam") / "base", 60.0, 3)


@pytest.mark.slow
def test_camera_blackout_is_reported_degraded(camera_drive, tmp_path) -> None:
    """Frames without features for 10 s: DEGRADED from 1 s in until the tracks return."""
    folder = faults.copy_sequence(camera_drive, tmp_path / "blind")
    faults.camera_blackout(folder, start_s=35.0, duration_s=10.0)
    r = run_against_truth(folder, {"backend": "msckf", "tracker": "sim"})
    t, st = r["t"], r["status"]
    assert t[-1] > 58.0                                            # finished
    assert np.all(st[(t > 25.0) & (t < 35.0)] != "degraded")
    assert np.all(st[(t > 36.2) & (t < 44.9)] == "degraded")
    assert np.all(st[(t > 45.5)] != "degraded")
    blind = r["diag"]["camera_blind"]
    assert blind["episodes"] == 1 and 95 <= blind["blind_frames"] <= 101
