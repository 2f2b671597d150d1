"""The public library API: lazy top-level names, typing, streaming with reordering, results."""

from __future__ import annotations

import json
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

import gpsvwo
from gpsvwo.data import sample_dataset_path
from gpsvwo.errors import DatasetError, GpsvwoError
from gpsvwo.pipeline import ReorderBuffer
from gpsvwo.types import (
    Calibration,
    Estimate,
    EstimateStatus,
    GpsFix,
    GpsSource,
    WheelTicks,
)

REPO = Path(__file__).resolve().parents[1]
HEAVY = ("numpy", "gtsam", "cv2", "scipy", "rosbags", "matplotlib", "yaml", "frontend",
         "backends", "gpsvwo.pipeline", "gpsvwo.run_config", "gpsvwo.datasets")


def _modules_after(code: str) -> set[str]:
    out = subprocess.run([sys.executable, "-c", code + "\nimport sys\n"
                          "print('\\n'.join(sorted(sys.modules)))"],
                         capture_output=True, text=True, check=True, cwd=REPO)
    return set(out.stdout.split())


# --------------------------------------------------------------------------- lazy API
def test_import_gpsvwo_is_cheap():
    mods = _modules_after("import gpsvwo")
    loaded = [h for h in HEAVY if h in mods]
    assert loaded == [], f"import gpsvwo loaded {loaded}"


def test_names_resolve_on_first_use_without_gtsam_or_opencv():
    mods = _modules_after("import gpsvwo\ngpsvwo.Estimator\ngpsvwo.load_config\n"
                          "gpsvwo.open_dataset")
    assert "gpsvwo.pipeline" in mods and "gpsvwo.run_config" in mods
    assert "gtsam" not in mods and "cv2" not in mods


def test_every_public_name_resolves_and_is_listed():
    # the names a fresh ``import gpsvwo`` offers (dir) but has not loaded (vars): the lazy ones
    out = subprocess.run([sys.executable, "-c", "import json, gpsvwo; print(json.dumps("
                          "sorted(set(dir(gpsvwo)) - set(vars(gpsvwo)))))"],
                         capture_output=True, text=True, check=True, cwd=REPO)
    lazy = set(json.loads(out.stdout))
    assert set(gpsvwo.__all__) == {"__version__", *lazy}
    for name in lazy:
        assert getattr(gpsvwo, name) is not None, name
    assert "Estimator" in dir(gpsvwo)
    with pytest.raises(AttributeError, match="no attribute 'Estimater'"):
        gpsvwo.Estimater  # noqa: B018
    assert gpsvwo.Estimate is Estimate and gpsvwo.GpsvwoError is GpsvwoError
    assert [s.name for s in gpsvwo.EstimateStatus] == [
        "INITIALIZING", "VWO_ONLY", "GPS_ALIGNED", "DEGRADED"]


def test_mypy_strict_on_the_public_api():
    pytest.importorskip("mypy")
    files = ["tests/typing_client.py", "gpsvwo/__init__.py", "gpsvwo/pipeline.py",
             "gpsvwo/types.py", "gpsvwo/run_config.py", "gpsvwo/config.py",
             "gpsvwo/errors.py", "gpsvwo/commands/config.py", "gpsvwo/datasets/__init__.py"]
    # --follow-imports=silent: the modules behind the API are analysed for their types,
    # but only the files listed here must be strict-clean
    out = subprocess.run([sys.executable, "-m", "mypy", "--strict", "--follow-imports=silent",
                          "--cache-dir", str(REPO / ".mypy_cache"), *files],
                         capture_output=True, text=True, cwd=REPO)
    assert out.returncode == 0, out.stdout + out.stderr


@pytest.mark.slow
def test_mypy_catches_a_misuse(tmp_path):
    """The check above can fail: a client that misuses the API is rejected."""
    pytest.importorskip("mypy")
    bad = tmp_path / "bad_client.py"
    bad.write_text("import gpsvwo\n\n\ndef f(e: gpsvwo.Estimate) -> str:\n"
                   "    return e.stamp_ns\n")
    out = subprocess.run([sys.executable, "-m", "mypy", "--strict", "--follow-imports=silent",
                          "--cache-dir", str(REPO / ".mypy_cache"), str(bad)],
                         capture_output=True, text=True, cwd=REPO)
    assert out.returncode != 0 and "Incompatible return value" in out.stdout


# --------------------------------------------------------------------------- Estimate
def test_estimate_accessors():
    T = np.eye(4)
    T[:3, 3] = (1.0, 2.0, 3.0)
    e = Estimate(5, T, np.eye(6), yaw_E_V_rad=0.1, yaw_sigma_rad=0.01,
                 status=EstimateStatus.GPS_ALIGNED)
    np.testing.assert_array_equal(e.p_E_O, [1.0, 2.0, 3.0])
    np.testing.assert_array_equal(e.R_E_O, np.eye(3))
    assert e.gps_aligned and not Estimate(5, T, np.eye(6), frame="V").gps_aligned
    with pytest.raises(ValueError, match="covariance"):
        Estimate(5, T, np.eye(3))


# --------------------------------------------------------------------------- reordering
def _ticks(stamps_ms: list[int]) -> list[WheelTicks]:
    return [WheelTicks(s * 1_000_000, s, s) for s in stamps_ms]


def test_reorder_buffer_sorts_within_the_window_and_drops_what_is_too_late():
    buf = ReorderBuffer(0.1, 1000)
    out = []
    for m in _ticks([0, 30, 10, 20, 120, 50, 40, 300, 60, 5, 400]):
        out += buf.push(m)
    out += buf.drain()
    stamps = [m.stamp_ns // 1_000_000 for m in out]
    assert stamps == sorted(stamps)
    # 60 and 5 came after 200 ms (released when 300 arrived) had gone out: too late
    assert 60 not in stamps and 5 not in stamps
    assert buf.late_dropped == 2 and buf.stats()["held"] == 0


def test_reorder_buffer_is_bounded():
    buf = ReorderBuffer(10.0, 5)
    released = []
    for m in _ticks(list(range(0, 100, 10))):
        released += buf.push(m)
        assert len(buf) <= 5
    assert buf.forced == 5 and buf.max_depth == 6
    assert [m.stamp_ns for m in released] == sorted(m.stamp_ns for m in released)


def test_reorder_window_zero_passes_through():
    buf = ReorderBuffer(0.0, 10)
    assert [len(buf.push(m)) for m in _ticks([0, 10, 5, 20])] == [1, 1, 0, 1]
    assert buf.late_dropped == 1


def test_equal_stamps_come_out_wheel_first():
    buf = ReorderBuffer(0.05, 100)
    t = 1_000_000_000
    fix = GpsFix(t, 36.0, 127.0, 10.0, np.eye(3))
    out = buf.push(fix) + buf.push(WheelTicks(t, 1, 1)) + buf.drain()
    assert isinstance(out[0], WheelTicks) and out[1] is fix


# --------------------------------------------------------------------------- streaming
SPAN_NS = 90 * 10**9        # the sample's GPS alignment needs ~50-60 s


def _stream_estimates(ds, stream, window_s=0.1):
    got: list[Estimate] = []
    est = gpsvwo.Estimator({"tracker": "none", "run": {"reorder_window_s": window_s}},
                           on_estimate=got.append)
    assert est.status() is EstimateStatus.INITIALIZING
    est.start(ds)
    for m in stream:
        est.feed(m)
    est.finish()
    return got, est


@pytest.fixture(scope="module")
def sample_stream():
    ds = gpsvwo.open_dataset(sample_dataset_path())
    est = gpsvwo.Estimator({"tracker": "none"})
    ms = list(est.measurements(ds))
    t0 = ms[0].stamp_ns
    return ds, [m for m in ms if m.stamp_ns - t0 <= SPAN_NS]


@pytest.mark.slow
def test_shuffled_within_the_window_gives_the_sorted_trajectory(sample_stream):
    ds, ms = sample_stream
    sorted_est, _ = _stream_estimates(ds, ms)
    rng = np.random.default_rng(9)
    arrival = np.array([m.stamp_ns for m in ms]) + rng.uniform(0, 0.09e9, len(ms))
    shuffled = [ms[i] for i in np.argsort(arrival, kind="stable")]
    pairs = list(zip(shuffled, shuffled[1:], strict=False))
    inversions = sum(b.stamp_ns < a.stamp_ns for a, b in pairs)
    assert inversions > 1000                       # the stream really is out of order
    kinds = {type(a).__name__ + type(b).__name__ for a, b in pairs if b.stamp_ns < a.stamp_ns}
    assert "WheelTicksGpsFix" in kinds or "GpsFixWheelTicks" in kinds   # across sensors
    shuffled_est, est = _stream_estimates(ds, shuffled)
    assert est.diagnostics()["reorder"]["late_dropped"] == 0
    assert len(shuffled_est) == len(sorted_est) > 500
    for a, b in zip(sorted_est, shuffled_est, strict=True):
        assert a.stamp_ns == b.stamp_ns and a.status is b.status
        np.testing.assert_array_equal(a.T_E_O, b.T_E_O)
    assert est.status() is sorted_est[-1].status
    assert est.status() in (EstimateStatus.GPS_ALIGNED, EstimateStatus.DEGRADED)
    assert any(e.frame == "E" for e in shuffled_est)
    assert est.latest() is shuffled_est[-1]


def test_stream_matches_the_batch_run(sample_stream):
    ds, ms = sample_stream
    streamed, _ = _stream_estimates(ds, ms)
    batch: list[Estimate] = []
    gpsvwo.Estimator({"tracker": "none", "run": {"max_seconds": 90.0}},
                     on_estimate=batch.append).run(ds)
    assert [e.stamp_ns for e in batch] == [e.stamp_ns for e in streamed]
    np.testing.assert_allclose(batch[-1].T_E_O, streamed[-1].T_E_O, atol=1e-9)


def test_too_late_measurements_are_counted_and_dropped(sample_stream):
    ds, ms = sample_stream
    late = [m for m in ms[:3000]]
    # a GPS fix and an encoder reading that arrive 2 s late, and a VRS fix
    late.insert(2500, late[2000 - 200])
    late.insert(2600, next(m for m in late[1000:2000] if isinstance(m, GpsFix)))
    late.insert(10, GpsFix(ms[5].stamp_ns, 36.0, 127.0, 60.0, np.eye(3),
                           source=GpsSource.VRS))
    got, est = _stream_estimates(ds, late)
    d = est.diagnostics()
    assert d["reorder"]["late_dropped"] == 2 and d["vrs_ignored"] == 1
    assert d["reorder"]["max_depth"] <= 20          # 0.1 s of 100 Hz wheel + 5 Hz GPS
    assert got and all(b.stamp_ns > a.stamp_ns for a, b in zip(got, got[1:], strict=False))


def test_feed_before_start_and_sim_tracker_without_data_set():
    with pytest.raises(GpsvwoError, match="start"):
        gpsvwo.Estimator().feed(WheelTicks(0, 0, 0))
    with pytest.raises(DatasetError, match="sim"):
        gpsvwo.Estimator({"tracker": "sim"}).start(Calibration())
    est = gpsvwo.Estimator({"tracker": "none"})
    est.start(Calibration())
    with pytest.raises(GpsvwoError, match="expected a measurement .* got dict"):
        est.feed({"stamp_ns": 0})  # type: ignore[arg-type]
    with pytest.raises(gpsvwo.ConfigError, match="reorder_window_s"):
        gpsvwo.Estimator({"run": {"reorder_window_s": -1.0}})


# --------------------------------------------------------------------------- results
def test_run_result_and_reading_it_back(tmp_path):
    out = tmp_path / "run"
    res = gpsvwo.Estimator({"tracker": "none", "run": {"max_seconds": 90.0}}).run(
        sample_dataset_path(), out_dir=out)
    assert len(res.trajectory) > 300 and len(res.extrinsic.stamps_ns) > 100
    assert {"runtime_s", "ms_per_frame_median", "ms_per_frame_p99", "frames"} <= set(res.timings)
    assert res.timings["frames"] == res.metrics["frames"] > 300
    assert res.diagnostics["frontend"]["keyframes"] > 300
    back = gpsvwo.read_result(out)
    assert len(back.trajectory) == len(res.trajectory)
    np.testing.assert_allclose(back.trajectory.p_A_B, res.trajectory.p_A_B, atol=1e-5)
    np.testing.assert_array_equal(back.extrinsic.stamps_ns // 1000,
                                  res.extrinsic.stamps_ns // 1000)
    np.testing.assert_allclose(back.extrinsic.ypr_rad, res.extrinsic.ypr_rad, atol=1e-7)
    assert back.metrics["ate_rmse_m"] == pytest.approx(res.metrics["ate_rmse_m"])
    assert back.diagnostics["frontend"] == res.diagnostics["frontend"]
    assert back.timings["ms_per_frame_median"] == pytest.approx(res.timings["ms_per_frame_median"])
    # an older run folder without diagnostics.json still reads
    (out / "diagnostics.json").unlink()
    assert gpsvwo.read_result(out).diagnostics == {}
    with pytest.raises(DatasetError, match="missing trajectory.tum"):
        gpsvwo.read_result(tmp_path)
    bad = tmp_path / "bad"
    shutil.copytree(out, bad)
    (bad / "metrics.json").write_text("[1, 2]")
    with pytest.raises(DatasetError, match="JSON object"):
        gpsvwo.read_result(bad)
    (bad / "metrics.json").write_text(json.dumps(res.metrics, default=str))
    (bad / "extrinsic.csv").write_text("t_s,yaw_deg\n1.0,2.0\n")
    with pytest.raises(DatasetError, match="extrinsic.csv:2"):
        gpsvwo.read_result(bad)


@pytest.mark.slow
def test_stream_of_a_simulated_drive_with_its_tracker_matches_the_batch_run(tmp_path):
    """start(dataset) builds the simulated tracker and measurements() adds its frames."""
    from gpsvwo.simulation.scenarios import scenario_config
    from gpsvwo.simulation.simulate import simulate

    seq = tmp_path / "seq"
    simulate(scenario_config("city", {"trajectory": {"duration_s": 20.0}}, seed=5), seq,
             images=False)
    batch: list[Estimate] = []
    res = gpsvwo.Estimator(None, on_estimate=batch.append).run(seq)
    assert res.metrics["tracker"] == "sim" and res.diagnostics["backend"]["visual_updates"] > 20
    streamed: list[Estimate] = []
    est = gpsvwo.Estimator(None, on_estimate=streamed.append)
    ds = gpsvwo.open_dataset(seq)
    est.start(ds)
    for m in est.measurements(ds):
        est.feed(m)
    est.finish()
    assert est.diagnostics()["backend"]["visual_updates"] == res.diagnostics["backend"][
        "visual_updates"]
    assert [e.stamp_ns for e in streamed] == [e.stamp_ns for e in batch]
    # the same operations in the same order; a multi-threaded BLAS (a fresh CI venv) may
    # still sum in another order: 1.5e-6 m was seen after 60 m, so 10 µm is the bound
    np.testing.assert_allclose(streamed[-1].T_E_O, batch[-1].T_E_O, atol=1e-5)
