"""End-to-end: data set -> front-end -> MSCKF -> outputs and metrics (gpsvwo run)."""

from __future__ import annotations

import json

import numpy as np
import pytest
from scipy.stats import chi2

from gpsvwo.cli import main
from gpsvwo.data import sample_dataset_path
from gpsvwo.errors import ConfigError, GpsvwoError
from gpsvwo.evaluation.trajectory_io import read_tum
from gpsvwo.pipeline import Estimator
from gpsvwo.run_config import load_config

METRIC_KEYS = {"dataset", "backend", "variant", "frames", "duration_s", "runtime_s",
               "realtime_factor", "ms_per_frame_median", "ms_per_frame_p99", "gps_fixes_used",
               "gps_fixes_rejected", "ate_rmse_m", "ate_rmse_unaligned_m", "gps_ate_rmse_m",
               "final_yaw_error_deg"}


@pytest.fixture(scope="module")
def sample_runs(tmp_path_factory):
    """The shipped Plaza1 sample (real wheel odometry, simulated white GPS), 3 variants."""
    out = {}
    for variant in ("vwo", "gps-vwo-fixed", "gps-vwo"):
        d = tmp_path_factory.mktemp(variant)
        cfg = load_config({"variant": variant, "tracker": "none"})
        res = Estimator(cfg).run(sample_dataset_path(), out_dir=d)
        out[variant] = (res, d)
    return out


def test_outputs_and_metric_keys(sample_runs):
    res, d = sample_runs["gps-vwo"]
    metrics = json.loads((d / "metrics.json").read_text())
    assert METRIC_KEYS <= set(metrics)
    traj = read_tum(d / "trajectory.tum")
    assert len(traj) == len(res.trajectory) == metrics["poses"]
    np.testing.assert_allclose(traj.p_A_B, res.trajectory.p_A_B, atol=1e-5)
    # the poses before the GPS alignment are written too, through the initial alignment
    assert traj.stamps_ns[0] == res.trajectory.stamps_ns[0]
    assert metrics["duration_s"] == pytest.approx(119.9, abs=0.2)
    header = (d / "extrinsic.csv").read_text().splitlines()[0]
    assert header.startswith("t_s,yaw_deg,pitch_deg,roll_deg,yaw_sigma_deg")
    # fixes before the 20 m initialization are used for the alignment only
    assert metrics["gps_fixes_used"] > 300


def test_gps_fusion_beats_gps_on_real_wheel_odometry(sample_runs):
    m = {k: v[0].metrics for k, v in sample_runs.items()}
    gps = m["gps-vwo"]["gps_ate_rmse_m"]
    # white N(0, diag(1, 1, 4)) fixes: |d|² has mean 6 and variance 36, so n·RMSE²/3 is
    # close to χ²(2n) (Satterthwaite); n = the fused fixes, fewer than the ATE's (the
    # interval only widens). Measured 2.42 m over 325 fused fixes: in [2.21, 2.66] (was
    # 1.5-3.5)
    n = m["gps-vwo"]["gps_fixes_used"]
    lo, hi = np.sqrt(3.0 * chi2.ppf([0.0005, 0.9995], 2 * n) / n)
    assert lo < gps < hi, (gps, lo, hi)
    assert m["gps-vwo"]["ate_rmse_m"] < 0.5 * gps
    assert m["gps-vwo-fixed"]["ate_rmse_m"] < gps
    # VWO is aligned once and never corrected: it cannot beat the fused variants in E
    assert m["vwo"]["gps_fixes_used"] == 0
    assert m["vwo"]["ate_rmse_unaligned_m"] > m["gps-vwo"]["ate_rmse_unaligned_m"]


def test_yaw_converges_from_120_degrees(tmp_path):
    cfg = load_config({"variant": "gps-vwo", "init": {"yaw_error_deg": 120.0},
                       "tracker": "none"})
    res = Estimator(cfg).run(sample_dataset_path(), ground_truth_extrinsic=True)
    m = res.metrics
    # 130 m of slow driving: from 120 deg off, the yaw ends within a few sigma of the truth
    # (measured 0.88 deg, sigma 4.47 deg). The 3-sigma bound is the test; 15 deg caps it
    # when the sigma itself stays large (3 sigma = 13.4 deg here)
    assert abs(m["final_yaw_error_deg"]) < 15.0
    assert abs(m["final_yaw_error_deg"]) < 3.0 * m["final_yaw_sigma_deg"]
    assert m["ate_rmse_m"] < m["gps_ate_rmse_m"]


def test_perturbed_start_needs_ground_truth(tmp_path):
    bag_free = load_config({"init": {"yaw_error_deg": 30.0}, "tracker": "none"})
    with pytest.raises(ConfigError, match="initial_extrinsic|ground truth"):
        Estimator(bag_free).run(sample_dataset_path())


def test_cli_run_and_refusal_to_overwrite(tmp_path, capsys):
    out = tmp_path / "run"
    assert main(["run", str(sample_dataset_path()), "--no-camera", "--max-seconds", "80",
                 "--out", str(out), "--no-progress"]) == 0
    text = capsys.readouterr().out
    assert "ATE" in text and "GPS ATE" in text
    m = json.loads((out / "metrics.json").read_text())
    assert m["duration_s"] <= 80.0 + 1e-6
    assert main(["run", str(sample_dataset_path()), "--no-camera", "--out", str(out)]) == 1
    assert "not empty" in capsys.readouterr().err
    with pytest.raises(SystemExit) as e:  # argparse rejects the choice
        main(["run", str(sample_dataset_path()), "--out", str(tmp_path / "x"),
              "--backend", "nope"])
    assert e.value.code == 2


def test_batch_is_the_streaming_path_bit_for_bit(tmp_path):
    """run() is start() + feed() of every measurement + finish(): a replayed stream gives
    the same estimates, to the last bit, and the batch trajectory is made of them."""
    from gpsvwo.datasets import open_dataset

    cfg = load_config({"tracker": "none", "run": {"max_seconds": 70.0}})
    ds = open_dataset(sample_dataset_path())
    batch: list = []
    res = Estimator(cfg, on_estimate=batch.append).run(ds, out_dir=tmp_path / "run")
    streamed: list = []
    est = Estimator(cfg, on_estimate=streamed.append)
    est.start(ds)
    ms = est.measurements(ds)
    t0 = None
    for m in ms:
        t0 = m.stamp_ns if t0 is None else t0
        if m.stamp_ns - t0 > 70e9:
            break
        est.feed(m)
    est.finish()
    assert len(batch) == len(streamed) > 300
    for a, b in zip(batch, streamed, strict=True):
        assert (a.stamp_ns, a.status, a.frame) == (b.stamp_ns, b.status, b.frame)
        np.testing.assert_array_equal(a.T_E_O, b.T_E_O)
        np.testing.assert_array_equal(a.covariance, b.covariance)
    in_E = [e for e in streamed if e.frame == "E"]
    assert len(in_E) > 100
    np.testing.assert_array_equal(res.trajectory.stamps_ns[-len(in_E):],
                                  [e.stamp_ns for e in in_E])
    np.testing.assert_array_equal(res.trajectory.p_A_B[-len(in_E):],
                                  [e.T_E_O[:3, 3] for e in in_E])
    # the poses before the alignment are written in E through the extrinsic
    assert len(res.trajectory) == len(streamed)
    # the batch run reports the streaming path's own counters
    d = res.diagnostics
    assert d["reorder"]["late_dropped"] == 0 and d["frame_ms"]["frames"] == len(batch)
    assert est.diagnostics()["frame_ms"]["frames"] == len(streamed)
    with pytest.raises(GpsvwoError, match="start"):
        Estimator().feed(next(iter(ds.stream())))


@pytest.mark.slow
def test_simulated_drive_with_simulated_tracker(tmp_path):
    from gpsvwo.simulation.scenarios import scenario_config
    from gpsvwo.simulation.simulate import simulate

    seq = tmp_path / "seq"
    simulate(scenario_config("city", {"trajectory": {"duration_s": 45.0}}, seed=3), seq,
             images=False)
    res = Estimator(load_config({})).run(seq)
    m = res.metrics
    assert m["tracker"] == "sim"
    assert m["frames"] > 400                      # 10 Hz camera keyframes
    assert res.diagnostics["backend"]["visual_updates"] > 100
    assert m["ate_rmse_m"] < 0.5 * m["gps_ate_rmse_m"]
