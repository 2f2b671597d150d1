"""Trajectory evaluation: TUM/KITTI files, association, ATE, RPE, evo cross-check, eval command."""

from __future__ import annotations

import argparse
import json
import math
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from gpsvwo.alignment import AlignMode
from gpsvwo.datasets import open_dataset
from gpsvwo.datasets.base import SkipLog
from gpsvwo.datasets.kaist_writer import KaistWriter
from gpsvwo.errors import AlignmentError, DataFormatError, DatasetError
from gpsvwo.evaluation import (
    ErrorStats,
    associate,
    ate,
    distance_error_series,
    format_stamp,
    gps_outages,
    ground_truth_in_E,
    parse_stamp_ns,
    read_kitti,
    read_tum,
    rpe_delta,
    rpe_kitti,
    write_kitti,
    write_tum,
)
from gpsvwo.geodesy import GeodeticPoint, LocalFrame, enu_trajectory_to_utm
from gpsvwo.geometry import interpolate_pose, make_T, rot_from_quat
from gpsvwo.types import Trajectory

EVO_DIR = Path(__file__).resolve().parent / "data" / "evo"
T0_NS = 1_544_590_798_700_000_001


# --------------------------------------------------------------------------- helpers
def _traj(stamps_ns, p, R, parent="E", child="O") -> Trajectory:
    q = Rotation.from_matrix(np.asarray(R)).as_quat()[:, [3, 0, 1, 2]]
    q *= np.where(q[:, :1] < 0, -1.0, 1.0)
    return Trajectory(np.asarray(stamps_ns, dtype=np.int64), np.asarray(p, float), q, parent,
                      child)


def drive_state(t: np.ndarray, hills: bool = True) -> tuple[np.ndarray, np.ndarray]:
    """Analytic smooth vehicle motion: positions (N, 3) and rotations (N, 3, 3) at t [s]."""
    x = 10.0 * t + 30.0 * np.sin(0.05 * t)
    y = 80.0 * np.sin(0.03 * t) + 5.0 * np.cos(0.11 * t)
    z = (4.0 * np.sin(0.02 * t) if hills else 0.0 * t)
    dx = 10.0 + 1.5 * np.cos(0.05 * t)
    dy = 2.4 * np.cos(0.03 * t) - 0.55 * np.sin(0.11 * t)
    dz = (0.08 * np.cos(0.02 * t) if hills else 0.0 * t)
    yaw = np.arctan2(dy, dx)
    pitch = -np.arctan2(dz, np.hypot(dx, dy))
    R = Rotation.from_euler("ZYX", np.column_stack([yaw, pitch, 0.02 * np.sin(0.3 * t)]))
    return np.column_stack([x, y, z]), R.as_matrix()


def make_drive(duration_s: float = 120.0, rate_hz: float = 10.0, t_shift_ns: int = 0,
               hills: bool = True) -> Trajectory:
    n = int(round(duration_s * rate_hz)) + 1
    stamps = T0_NS + t_shift_ns + np.round(np.arange(n) * (1e9 / rate_hz)).astype(np.int64)
    t = (stamps - T0_NS) * 1e-9
    p, R = drive_state(t, hills)
    return _traj(stamps, p, R)


def transformed(traj: Trajectory, R: np.ndarray, t: np.ndarray, scale: float = 1.0) -> Trajectory:
    Rs = Rotation.from_quat(traj.q_A_B[:, [1, 2, 3, 0]]).as_matrix()
    return _traj(traj.stamps_ns, scale * traj.p_A_B @ R.T + t, R @ Rs, traj.parent, traj.child)


def rz(a: float) -> np.ndarray:
    return Rotation.from_euler("z", a).as_matrix()


# --------------------------------------------------------------------------- TUM files
def test_tum_round_trip_is_faithful(tmp_path, seeded_rng):
    n = 500
    stamps = T0_NS + np.cumsum(seeded_rng.integers(1, 50_000_000, n)).astype(np.int64)
    stamps[0] = 7  # a stamp below one second, with leading zeros in the fraction
    stamps = np.sort(stamps)
    p = seeded_rng.normal(0, 1000.0, (n, 3))
    R = Rotation.random(n, random_state=3).as_matrix()
    traj = _traj(stamps, p, R, "E", "O")
    path = write_tum(tmp_path / "sub" / "t.tum", traj)
    back = read_tum(path)
    np.testing.assert_array_equal(back.stamps_ns, traj.stamps_ns)
    np.testing.assert_allclose(back.p_A_B, traj.p_A_B, rtol=0, atol=1e-9)
    np.testing.assert_allclose(back.q_A_B, traj.q_A_B, rtol=0, atol=1e-12)
    # the layout evo_ape reads: '#' comments, 8 fields, stamp in s with 9 decimals, qw last
    lines = path.read_text().splitlines()
    assert lines[0].startswith("# ")
    body = [ln.split() for ln in lines if not ln.startswith("#")]
    assert all(len(f) == 8 for f in body)
    assert body[0][0] == "0.000000007"
    assert all(len(f[0].split(".")[1]) == 9 for f in body)
    assert float(body[5][0]) == pytest.approx(traj.stamps_ns[5] * 1e-9, abs=1e-6)
    w_first = np.array([float(f[7]) for f in body])
    np.testing.assert_array_equal(w_first, traj.q_A_B[:, 0])  # repr round-trips exactly


def test_stamp_parsing_is_exact():
    assert parse_stamp_ns("1544590798.700000001") == 1544590798700000001
    assert parse_stamp_ns("1.403715278862139940e+09") == 1403715278862139940
    assert parse_stamp_ns("12") == 12_000_000_000
    assert parse_stamp_ns("-0.5") == -500_000_000
    assert parse_stamp_ns("0.0000000015") == 2  # beyond ns: half to even
    assert format_stamp(-1_500_000_001) == "-1.500000001"
    for bad in ("abc", "nan", "inf", ""):
        with pytest.raises(ValueError):
            parse_stamp_ns(bad)


def test_bad_tum_line_names_file_and_line(tmp_path):
    f = tmp_path / "bad.tum"
    f.write_text("# header\n"
                 "1.0 0 0 0 0 0 0 1\n"
                 "\n"
                 "2.0 1 0 0 0 0 0 x\n"          # line 4: bad number
                 "3.0 2 0 0 0 0 0 1 9\n"        # line 5: 9 fields
                 "0.5 3 0 0 0 0 0 1\n"          # line 6: goes back in time
                 "4.0 4 0 0 0 0 0 0\n"          # line 7: zero quaternion
                 "5.0 5 0 0 0 0 0 2\n")         # fine (normalized)
    with pytest.raises(DataFormatError) as ei:
        read_tum(f, strict=True)
    assert f"{f}:4:" in str(ei.value)
    assert ei.value.line == 4 and ei.value.file == str(f)
    log = SkipLog()
    traj = read_tum(f, skips=log)
    assert len(traj) == 2
    np.testing.assert_array_equal(traj.stamps_ns, [1_000_000_000, 5_000_000_000])
    np.testing.assert_allclose(traj.q_A_B[1], [1, 0, 0, 0])
    assert log.as_dict() == {"tum: bad number": 1, "tum: stamp not increasing": 1,
                             "tum: wrong column count": 1, "tum: zero quaternion": 1}
    assert any(f"{f}:6:" in e for e in log.examples["tum: stamp not increasing"])
    with pytest.raises(DatasetError, match="no such file"):
        read_tum(tmp_path / "missing.tum")


def test_kitti_pose_files(tmp_path):
    traj = make_drive(20.0, 10.0)
    poses = write_kitti(tmp_path / "poses.txt", traj, times_path=tmp_path / "times.txt")
    a = read_kitti(poses, traj.stamps_ns)
    np.testing.assert_array_equal(a.stamps_ns, traj.stamps_ns)
    np.testing.assert_allclose(a.p_A_B, traj.p_A_B, atol=1e-12)
    np.testing.assert_allclose(a.q_A_B, traj.q_A_B, atol=1e-12)
    b = read_kitti(poses, tmp_path / "times.txt")
    np.testing.assert_array_equal(b.stamps_ns, traj.stamps_ns)
    c = read_kitti(poses, rate_hz=10.0, t0_ns=int(traj.stamps_ns[0]))
    np.testing.assert_array_equal(c.stamps_ns, traj.stamps_ns)
    with pytest.raises(DatasetError, match="stamps"):
        read_kitti(poses, traj.stamps_ns[:-1])
    with pytest.raises(DatasetError, match="no stamps"):
        read_kitti(poses)
    # a bad line is skipped together with its stamp (rows 2 and 3 stay paired)
    lines = poses.read_text().splitlines()
    lines[1] = "1 0 0 0 0 1 0 0 0 0 1"  # 11 fields
    lines[2] = " ".join(["2"] * 12)     # not a rotation
    poses.write_text("\n".join(lines) + "\n")
    log = SkipLog()
    d = read_kitti(poses, traj.stamps_ns, skips=log)
    assert len(d) == len(traj) - 2
    assert d.stamps_ns[1] == traj.stamps_ns[3]
    np.testing.assert_allclose(d.p_A_B[1], traj.p_A_B[3], atol=1e-12)
    assert log.as_dict() == {"kitti: not a rotation": 1, "kitti: wrong column count": 1}
    with pytest.raises(DataFormatError, match=r"poses.txt:2:"):
        read_kitti(poses, traj.stamps_ns, strict=True)


# --------------------------------------------------------------------------- ATE
def test_ate_of_rigidly_moved_copy():
    ref = make_drive()
    R = Rotation.from_euler("ZYX", [0.7, 0.05, -0.03]).as_matrix()
    t = np.array([120.0, -40.0, 3.0])
    est = transformed(ref, R, t)
    r = ate(est, ref, AlignMode.SE3)
    assert r.matched == len(ref) and r.dropped == 0
    assert r.rmse < 1e-9 and r.max < 1e-9
    assert np.max(r.rot_errors_deg) < 1e-6
    np.testing.assert_allclose(r.alignment.R @ R, np.eye(3), atol=1e-9)
    # without alignment the error is the transform's displacement of each point
    n = ate(est, ref, "none")
    expected = np.linalg.norm(est.p_A_B - ref.p_A_B, axis=1)
    np.testing.assert_allclose(n.errors, expected, rtol=1e-12)
    assert n.rmse == pytest.approx(math.sqrt(np.mean(expected**2)), rel=1e-12)
    # a pure offset: every error is its length
    d = np.array([3.0, -4.0, 12.0])
    off = ate(transformed(ref, np.eye(3), d), ref, AlignMode.NONE)
    assert off.rmse == pytest.approx(13.0, rel=1e-12)
    assert off.mean == pytest.approx(13.0) and off.max == pytest.approx(13.0)
    assert off.std == pytest.approx(0.0, abs=1e-9)
    assert np.max(off.rot_errors_deg) < 1e-9
    assert off.to_dict()["ate_rmse_m"] == pytest.approx(13.0)


def test_4dof_versus_se3_on_a_tilted_trajectory():
    ref = make_drive()
    yaw_only = transformed(ref, rz(1.1), np.array([5.0, 6.0, -2.0]))
    for mode in (AlignMode.SE3, AlignMode.FOUR_DOF):
        assert ate(yaw_only, ref, mode).rmse < 1e-8
    tilt = Rotation.from_euler("ZYX", [1.1, 0.03, 0.02]).as_matrix()  # ~2 deg of tilt
    tilted = transformed(ref, tilt, np.array([5.0, 6.0, -2.0]))
    se3 = ate(tilted, ref, AlignMode.SE3)
    four = ate(tilted, ref, AlignMode.FOUR_DOF)
    assert se3.rmse < 1e-8
    assert four.rmse > 1.0  # a 4-DoF alignment cannot remove roll/pitch
    assert four.alignment.R[2, 2] == pytest.approx(1.0)
    # 4-DoF rotation error keeps the tilt: about the 2-deg tilt angle at every pose
    tilt_deg = math.degrees(Rotation.from_matrix(rz(-1.1) @ tilt).magnitude())
    assert np.median(four.rot_errors_deg) == pytest.approx(tilt_deg, abs=0.3)


def test_4dof_is_the_best_yaw(tmp_path):
    """4-DoF ATE equals a brute-force search over yaw (translation = centroid difference)."""
    ref = read_tum(EVO_DIR / "vehicle_drive_gt.tum")
    est = read_tum(EVO_DIR / "vehicle_drive_est.tum")
    r = ate(est, ref, "4dof")
    a = associate(est, ref)
    P, Q = a.estimate.p_A_B, a.reference.p_A_B

    def rmse(yaw: float) -> float:
        Pa = P @ rz(yaw).T
        Pa += Q.mean(0) - Pa.mean(0)
        return float(np.sqrt(np.mean(np.sum((Q - Pa) ** 2, 1))))

    grid = np.linspace(-np.pi, np.pi, 3601)
    y0 = grid[np.argmin([rmse(y) for y in grid])]
    fine = np.linspace(y0 - 0.002, y0 + 0.002, 801)
    best = min(rmse(y) for y in fine)
    assert r.rmse == pytest.approx(best, rel=1e-6)
    assert r.rmse > ate(est, ref, "se3").rmse


def test_association_interpolates_the_reference():
    ref = make_drive(60.0, 100.0)
    shift = 3_700_000  # 3.7 ms: nearest-neighbour matching would be ~3.7 cm off at 10 m/s
    est_stamps = T0_NS + shift + np.arange(-5, 601) * 100_000_000  # 10 Hz, some outside
    t = (est_stamps - T0_NS) * 1e-9
    p, R = drive_state(t)
    est = _traj(est_stamps, p, R)
    a = associate(est, ref)
    assert a.dropped_outside == 5 + 1  # 5 before the start, the last one after the end
    assert a.matched == len(est) - 6
    r = ate(est, ref, "none")
    assert r.matched == a.matched
    assert r.max < 2e-4  # interpolation error of the smooth motion over 10 ms
    assert r.max < 0.01 * 10.0 * shift * 1e-9
    assert np.max(r.rot_errors_deg) < 1e-3
    # the interpolated pose is interpolate_pose between the bracketing reference poses
    k = 17
    i = int(np.searchsorted(ref.stamps_ns, a.stamps_ns[k]) - 1)
    alpha = (a.stamps_ns[k] - ref.stamps_ns[i]) / (ref.stamps_ns[i + 1] - ref.stamps_ns[i])
    T = interpolate_pose(make_T(rot_from_quat(ref.q_A_B[i]), ref.p_A_B[i]),
                         make_T(rot_from_quat(ref.q_A_B[i + 1]), ref.p_A_B[i + 1]), alpha)
    np.testing.assert_allclose(a.reference.p_A_B[k], T[:3, 3], atol=1e-12)
    np.testing.assert_allclose(rot_from_quat(a.reference.q_A_B[k]), T[:3, :3], atol=1e-12)
    # a hole of 2 s in the reference drops the estimates inside it
    keep = ~((ref.stamps_ns > T0_NS + 20_000_000_000) & (ref.stamps_ns < T0_NS + 22_000_000_000))
    holey = Trajectory(ref.stamps_ns[keep], ref.p_A_B[keep], ref.q_A_B[keep])
    b = associate(est, holey, max_gap_s=0.5)
    assert b.dropped_gap == 20
    assert associate(est, holey, max_gap_s=3.0).dropped_gap == 0


def test_no_overlap_is_an_error():
    ref = make_drive(10.0)
    late = make_drive(10.0, t_shift_ns=100_000_000_000)
    with pytest.raises(AlignmentError, match="time span"):
        ate(late, ref)
    with pytest.raises(AlignmentError, match="unknown alignment"):
        ate(ref, ref, "umeyama")


def test_known_noise_gives_expected_rmse(seeded_rng):
    ref = make_drive(400.0, 50.0)  # 20001 poses
    sigma = 0.5
    noisy = Trajectory(ref.stamps_ns, ref.p_A_B + seeded_rng.normal(0, sigma, ref.p_A_B.shape),
                       ref.q_A_B)
    n = len(ref)
    expected = sigma * math.sqrt(3.0)
    # the RMS of chi(3)*sigma over n samples has a relative spread of ~1/sqrt(6 n) = 0.3 %
    for mode in ("none", "se3", "4dof"):
        r = ate(noisy, ref, mode)
        assert r.rmse == pytest.approx(expected, rel=0.015), mode
    r = ate(noisy, ref, "none")
    assert r.mean == pytest.approx(sigma * 2 * math.sqrt(2 / math.pi), rel=0.015)
    assert r.matched == n


# --------------------------------------------------------------------------- RPE
def test_kitti_rpe_of_a_constant_scale_error():
    s = 0.02
    ref = make_drive(200.0, 10.0, hills=False)  # ~2 km, 2001 poses
    est = Trajectory(ref.stamps_ns, (1 + s) * ref.p_A_B, ref.q_A_B)
    r = rpe_kitti(est, ref)
    assert r.segments > 500
    assert r.per_length_count[0] > r.per_length_count[-1] > 0
    # each segment: ||t(E)|| = s * chord, so the % error is 100 s chord / L (<= 100 s)
    idx = {int(t): k for k, t in enumerate(ref.stamps_ns)}
    i = np.array([idx[int(t)] for t in r.segment_start_ns])
    j = np.array([idx[int(t)] for t in r.segment_end_ns])
    chord = np.linalg.norm(ref.p_A_B[j] - ref.p_A_B[i], axis=1)
    np.testing.assert_allclose(r.segment_t_err_pct, 100 * s * chord / r.segment_length_m,
                               rtol=1e-9)
    assert r.t_err_pct == pytest.approx(100 * s, rel=0.02)
    assert r.r_err_deg_per_m == pytest.approx(0.0, abs=1e-9)
    np.testing.assert_allclose(r.per_length_t_err_pct, 100 * s, rtol=0.03)
    # straight line: exactly s (up to the 1-m spacing of the poses at the segment ends)
    line_t = T0_NS + np.arange(1700) * 100_000_000
    line = Trajectory(line_t, np.column_stack([np.arange(1700.0), np.zeros(1700),
                                               np.zeros(1700)]), np.tile([1.0, 0, 0, 0],
                                                                         (1700, 1)))
    line_est = Trajectory(line_t, (1 + s) * line.p_A_B, line.q_A_B)
    rl = rpe_kitti(line_est, line)
    assert rl.t_err_pct == pytest.approx(100 * s * (1 + 1 / 450), rel=0.01)
    starts = np.arange(0, 1700, 10)
    for k, L in enumerate(rl.lengths_m):
        assert rl.per_length_count[k] == int(np.count_nonzero(starts + L + 1 <= 1699))
    assert rpe_kitti(line_est, line, step=1).segments > 9 * rl.segments
    # shorter than 100 m: no segment, NaN means
    short = rpe_kitti(make_drive(5.0), make_drive(5.0))
    assert short.segments == 0 and math.isnan(short.t_err_pct)
    assert short.to_dict()["rpe_t_err_pct"] is None


def test_kitti_rpe_of_a_heading_drift():
    """A heading drift of w rad per metre gives w * (d_j - d_i) rad over each segment."""
    ref = make_drive(200.0, 10.0, hills=False)
    d = np.concatenate([[0], np.cumsum(np.linalg.norm(np.diff(ref.p_A_B, axis=0), axis=1))])
    w = 1e-4  # rad/m
    R_ref = Rotation.from_quat(ref.q_A_B[:, [1, 2, 3, 0]]).as_matrix()
    R_est = np.einsum("nij,njk->nik", Rotation.from_euler("z", w * d[:, None]).as_matrix(), R_ref)
    est = _traj(ref.stamps_ns, ref.p_A_B, R_est)
    r = rpe_kitti(est, ref)
    idx = {int(t): k for k, t in enumerate(ref.stamps_ns)}
    i = np.array([idx[int(t)] for t in r.segment_start_ns])
    j = np.array([idx[int(t)] for t in r.segment_end_ns])
    assert np.all(d[j] - d[i] > r.segment_length_m)
    assert np.all(d[j - 1] - d[i] <= r.segment_length_m)  # the first pose past the length
    np.testing.assert_allclose(r.segment_r_err_deg_per_m,
                               np.degrees(w * (d[j] - d[i])) / r.segment_length_m, rtol=1e-6)
    assert r.r_err_deg_per_m == pytest.approx(math.degrees(w), rel=0.01)


def test_rpe_delta_frames_and_seconds():
    ref = make_drive(60.0, 10.0)
    R = Rotation.from_euler("ZYX", [0.4, 0.0, 0.0]).as_matrix()
    est = transformed(ref, R, np.array([1.0, 2.0, 3.0]))
    assert rpe_delta(est, ref, 1).trans.max < 1e-9  # a global transform leaves no RPE
    s = 0.01
    scaled = Trajectory(ref.stamps_ns, (1 + s) * ref.p_A_B, ref.q_A_B)
    r = rpe_delta(scaled, ref, 5, "frames", step=1)
    assert r.trans.n == len(ref) - 5
    step = np.linalg.norm(ref.p_A_B[5:] - ref.p_A_B[:-5], axis=1)
    np.testing.assert_allclose(r.trans_errors, s * step, rtol=1e-9)
    sec = rpe_delta(scaled, ref, 0.5, "seconds", step=1)
    np.testing.assert_array_equal(sec.pairs_j - sec.pairs_i, 5)
    m = rpe_delta(scaled, ref, 20.0, "meters", step=3)
    assert np.all(np.diff(m.pairs_i) == 3)


# --------------------------------------------------------------------------- evo cross-check
def _evo_cases():
    data = json.loads((EVO_DIR / "evo_values.json").read_text())
    for pair, spec in data["pairs"].items():
        for case, res in spec["results"].items():
            yield pytest.param(spec["reference"], spec["estimate"], case, res["stats"],
                               id=f"{pair}-{case}")


@pytest.mark.parametrize(("ref_name", "est_name", "case", "stats"), list(_evo_cases()))
def test_matches_evo(ref_name, est_name, case, stats):
    ref = read_tum(EVO_DIR / ref_name)
    est = read_tum(EVO_DIR / est_name)
    kind, *rest = case.split("_")
    angle = case.endswith("angle_deg")
    if kind == "ape":
        r = ate(est, ref, rest[0])
        st = ErrorStats.of(r.rot_errors_deg) if angle else ErrorStats.of(r.errors)
        if not angle:  # the result's own statistics are those of its errors
            assert (r.rmse, r.mean, r.median, r.max, r.min, r.std) == (
                st.rmse, st.mean, st.median, st.max, st.min, st.std)
    else:
        delta = int(rest[0].rstrip("f"))
        step = 1 if "all_pairs" in case else delta
        r2 = rpe_delta(est, ref, delta, "frames", step=step)
        st = r2.rot_deg if angle else r2.trans
    ours = {k: getattr(st, k) for k in ("rmse", "mean", "median", "max", "min", "std")}
    for k, v in ours.items():
        assert v == pytest.approx(stats[k], rel=1e-6, abs=1e-9), (k, v, stats[k])


def test_evo_values_are_recorded_with_version_and_commands():
    data = json.loads((EVO_DIR / "evo_values.json").read_text())
    assert data["evo_version"]
    cmds = [r["command"] for p in data["pairs"].values() for r in p["results"].values()]
    assert len(cmds) >= 20 and all(c.startswith(("evo_ape tum", "evo_rpe tum")) for c in cmds)
    vd = data["pairs"]["vehicle_drive"]["results"]
    assert vd["ape_se3"]["stats"]["rmse"] > 1.0  # the synthetic pair is not trivial


def test_against_live_evo_when_installed():
    evo_sync = pytest.importorskip("evo.core.sync")
    from evo.core import metrics as evo_metrics
    from evo.tools import file_interface

    ref_e = file_interface.read_tum_trajectory_file(str(EVO_DIR / "vehicle_drive_gt.tum"))
    est_e = file_interface.read_tum_trajectory_file(str(EVO_DIR / "vehicle_drive_est.tum"))
    ref_e, est_e = evo_sync.associate_trajectories(ref_e, est_e)
    est_e.align(ref_e)
    ape = evo_metrics.APE(evo_metrics.PoseRelation.translation_part)
    ape.process_data((ref_e, est_e))
    ours = ate(read_tum(EVO_DIR / "vehicle_drive_est.tum"),
               read_tum(EVO_DIR / "vehicle_drive_gt.tum"), "se3")
    assert ours.rmse == pytest.approx(ape.get_statistic(evo_metrics.StatisticsType.rmse),
                                      rel=1e-6)


# --------------------------------------------------------------------------- series, outages
def test_distance_error_series_and_outages():
    ref = make_drive(100.0)
    est = transformed(ref, np.eye(3), np.array([3.0, 4.0, 12.0]))
    s = distance_error_series(est, ref)
    np.testing.assert_allclose(s.error_m, 13.0)
    assert s.time_s[0] == 0.0 and s.time_s[-1] == pytest.approx(100.0)
    h = distance_error_series(est, ref, horizontal=True)
    np.testing.assert_allclose(h.error_m, 5.0)
    fixes = T0_NS + np.concatenate([np.arange(0, 30), np.arange(55, 60), np.arange(70, 80)]) \
        * 1_000_000_000
    out = gps_outages(fixes, 20.0)
    assert out == [(T0_NS + 29_000_000_000, T0_NS + 55_000_000_000)]
    out2 = gps_outages(fixes, 10.0, start_ns=T0_NS - 30_000_000_000,
                       end_ns=T0_NS + 100_000_000_000)
    assert out2 == [(T0_NS - 30_000_000_000, T0_NS),
                    (T0_NS + 29_000_000_000, T0_NS + 55_000_000_000),
                    (T0_NS + 59_000_000_000, T0_NS + 70_000_000_000),
                    (T0_NS + 79_000_000_000, T0_NS + 100_000_000_000)]


# --------------------------------------------------------------------------- plots
def _assert_png(path: Path) -> None:
    import matplotlib.image as mpimg

    assert path.is_file() and path.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert path.stat().st_size > 10_000
    img = mpimg.imread(path)
    assert img.shape[0] > 200 and img.shape[1] > 300
    rgb = (img[..., :3] * 255).astype(np.int64).reshape(-1, 3)
    colours = np.unique(rgb[:, 0] * 65536 + rgb[:, 1] * 256 + rgb[:, 2])
    assert len(colours) > 20  # lines, text and shading, not a blank canvas


def test_plots_write_nontrivial_pngs(tmp_path):
    from gpsvwo.evaluation.plots import (
        plot_ate,
        plot_distance_error,
        plot_extrinsic_yaw,
        plot_trajectories,
    )

    ref = make_drive(100.0, 5.0)
    est = transformed(ref, rz(0.05), np.array([2.0, 1.0, 0.0]))
    r = ate(est, ref, "se3")
    r_none = ate(est, ref, "none")
    p1 = plot_trajectories(tmp_path / "fig5.png", ref, {"GPS-VWO": r, "raw": est},
                           gps_xy=ref.p_A_B[::5, :2] + 1.0, title="Fig. 5")
    outages = gps_outages(ref.stamps_ns[(ref.stamps_ns < T0_NS + 30e9)
                                        | (ref.stamps_ns > T0_NS + 60e9)], 20.0)
    assert len(outages) == 1
    p2 = plot_distance_error(tmp_path / "fig6.png",
                             {"none": distance_error_series(est, ref), "se3": r_none},
                             outages=outages, title="Fig. 6")
    yaw = 0.01 * np.sin((ref.stamps_ns - T0_NS) * 1e-10) + 0.3
    p3 = plot_extrinsic_yaw(tmp_path / "deep" / "fig4.png",
                            {"msckf": (ref.stamps_ns, yaw, np.full(len(ref), 0.002)),
                             "smoother": (ref.stamps_ns, yaw * 0.99)},
                            truth_rad=0.305, outages=outages, title="Fig. 4")
    p4 = plot_ate(tmp_path / "ate.png", r)
    for p in (p1, p2, p3, p4):
        _assert_png(p)


def test_break_gaps_splits_a_line_at_an_outage_only():
    from gpsvwo.evaluation.plots import break_gaps

    t = np.r_[np.arange(0.0, 10.0, 0.5), np.arange(40.0, 50.0, 0.5)]   # 2 Hz, a 30.5 s gap
    y = np.arange(t.size, dtype=float)
    tb, yb = break_gaps(t, y)
    assert tb.size == t.size + 1 and np.isnan(yb).sum() == 1
    k = int(np.flatnonzero(np.isnan(yb))[0])
    assert tb[k - 1] == 9.5 and tb[k + 1] == 40.0 and 9.5 < tb[k] < 40.0
    np.testing.assert_array_equal(yb[~np.isnan(yb)], y)
    # regular data, a short dropout (1.5 s < min_gap_s) and too few points stay as they are
    t2 = np.r_[np.arange(0.0, 5.0, 0.1), np.arange(6.5, 9.0, 0.1)]
    for tt in (np.arange(0.0, 10.0, 0.1), t2, np.array([0.0, 100.0])):
        assert break_gaps(tt, np.zeros(tt.size))[0].size == tt.size


def test_importing_evaluation_does_not_import_matplotlib():
    code = ("import sys, gpsvwo.evaluation as ev, gpsvwo.commands.evaluate\n"
            "ev.ate; ev.read_tum\n"
            "print('matplotlib' in sys.modules)\n")
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=60)
    assert r.returncode == 0, r.stderr
    assert r.stdout.strip() == "False"


# --------------------------------------------------------------------------- eval command
def run_eval(argv: list[str], capsys) -> tuple[int, str]:
    from gpsvwo.commands import evaluate as eval_command

    parser = argparse.ArgumentParser(prog="gpsvwo eval")
    eval_command.add_arguments(parser)
    code = eval_command.run(parser.parse_args(argv))
    return code, capsys.readouterr().out


def test_eval_command_on_a_tum_pair(tmp_path, capsys):
    ref = make_drive(150.0, 10.0)
    est = transformed(ref, np.eye(3), np.array([0.6, -0.8, 0.0]))
    est = Trajectory(est.stamps_ns[5:-5], est.p_A_B[5:-5], est.q_A_B[5:-5])
    write_tum(tmp_path / "gt.tum", ref)
    write_tum(tmp_path / "est.tum", est)
    code, out = run_eval([str(tmp_path / "est.tum"), "--gt", str(tmp_path / "gt.tum"),
                          "--align", "none", "--json", "--rpe", "--plot",
                          str(tmp_path / "e.png")], capsys)
    assert code == 0
    j = json.loads(out)
    assert set(j) >= {"ate_rmse_m", "ate_mean_m", "ate_median_m", "ate_max_m", "matched"}
    assert j["matched"] == len(est)
    for k in ("ate_rmse_m", "ate_mean_m", "ate_median_m", "ate_max_m"):
        assert j[k] == pytest.approx(1.0, rel=1e-9), k
    assert j["alignment"] == "none"
    assert j["rpe"]["segments"] > 0 and j["rpe"]["rpe_t_err_pct"] == pytest.approx(0, abs=1e-9)
    _assert_png(tmp_path / "e.png")
    code, out = run_eval([str(tmp_path / "est.tum"), "--gt", str(tmp_path / "gt.tum"),
                          "--json"], capsys)
    j = json.loads(out)
    assert j["alignment"] == "se3" and j["ate_rmse_m"] < 1e-9
    assert "rpe" not in j
    code, out = run_eval([str(tmp_path / "est.tum"), "--gt", str(tmp_path / "gt.tum"),
                          "--align", "4dof", "--rpe"], capsys)
    assert code == 0 and "ATE [m]" in out and "RPE (KITTI" in out and "4dof" in out


def write_kaist_folder(root: Path, truth_E: Trajectory, origin: GeodeticPoint) -> None:
    frame = LocalFrame(origin)
    utm = enu_trajectory_to_utm(truth_E, frame, zone=52)
    R_utm = Rotation.from_quat(utm.q_A_B[:, [1, 2, 3, 0]]).as_matrix()
    cov = np.diag([1.0, 1.0, 4.0])
    with KaistWriter(root) as w:
        for k in range(len(utm)):
            w.add_pose(int(utm.stamps_ns[k]), make_T(R_utm[k], utm.p_A_B[k]))
        # GPS at 1 Hz; the first fix is E's origin (it sits 1 m east of the first pose)
        w.add_gps(int(truth_E.stamps_ns[0]) + 1, origin.lat_deg, origin.lon_deg, origin.alt_m,
                  cov)
        for k in range(10, len(truth_E), 10):
            lat, lon, alt = frame.to_geodetic(truth_E.p_A_B[k])
            w.add_gps(int(truth_E.stamps_ns[k]) + 1, float(lat), float(lon), float(alt), cov)


def test_eval_command_on_a_kaist_folder(tmp_path, capsys):
    origin = GeodeticPoint(36.3700, 127.3600, 60.0)
    truth = make_drive(100.0, 10.0)
    truth = Trajectory(truth.stamps_ns, truth.p_A_B - truth.p_A_B[0] + [-1.0, 0.0, 0.0],
                       truth.q_A_B)
    seq = tmp_path / "seq"
    write_kaist_folder(seq, truth, origin)
    # the ground truth read back and converted to E is the truth (geodesy round trip)
    ds = open_dataset(seq)
    gt = ground_truth_in_E(ds)
    assert gt.parent == "E"
    np.testing.assert_allclose(gt.p_A_B, truth.p_A_B, atol=1e-6)
    np.testing.assert_allclose(np.abs(np.sum(gt.q_A_B * truth.q_A_B, 1)), 1.0, atol=1e-12)
    gt2 = ground_truth_in_E(ds, origin=(origin.lat_deg, origin.lon_deg, origin.alt_m))
    np.testing.assert_allclose(gt2.p_A_B, gt.p_A_B, atol=1e-9)
    # an estimate 5 m off in E
    est = transformed(truth, np.eye(3), np.array([3.0, 4.0, 0.0]))
    write_tum(tmp_path / "est.tum", est)
    code, out = run_eval([str(tmp_path / "est.tum"), "--gt", str(seq), "--align", "none",
                          "--json"], capsys)
    assert code == 0
    j = json.loads(out)
    assert j["matched"] == len(truth)
    assert j["ate_rmse_m"] == pytest.approx(5.0, abs=1e-5)
    assert j["ate_max_m"] == pytest.approx(5.0, abs=1e-5)
    assert "kaist" in j["ground_truth_source"]
    code, out = run_eval([str(tmp_path / "est.tum"), "--gt", str(seq), "--json"], capsys)
    assert json.loads(out)["ate_rmse_m"] < 1e-5
    # without any GPS fix, E has no origin
    nogps = tmp_path / "nogps"
    write_kaist_folder(nogps, truth, origin)
    (nogps / "sensor_data" / "gps.csv").unlink()
    with pytest.raises(DatasetError, match="origin"):
        ground_truth_in_E(open_dataset(nogps))


def test_eval_command_errors_are_gpsvwo_errors(tmp_path, capsys):
    write_tum(tmp_path / "a.tum", make_drive(10.0))
    write_tum(tmp_path / "b.tum", make_drive(10.0, t_shift_ns=60_000_000_000))
    with pytest.raises(AlignmentError):
        run_eval([str(tmp_path / "a.tum"), "--gt", str(tmp_path / "b.tum")], capsys)
    with pytest.raises(DatasetError, match="no such file"):
        run_eval([str(tmp_path / "a.tum"), "--gt", str(tmp_path / "nope")], capsys)
    (tmp_path / "bad.tum").write_text("1.0 0 0 0 0 0 0 1\n2.0 oops\n")
    with pytest.raises(DataFormatError, match=r"bad.tum:2:"):
        run_eval([str(tmp_path / "bad.tum"), "--gt", str(tmp_path / "a.tum"), "--strict"],
                 capsys)
