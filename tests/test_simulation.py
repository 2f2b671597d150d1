"""Tests of the KAIST-format simulator: trajectory, world, sensors, the folder it writes."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest
import yaml

from gpsvwo.alignment import align_se3
from gpsvwo.camera import in_image, pixels_to_normalized, project
from gpsvwo.config import from_dict, to_dict
from gpsvwo.datasets import open_dataset
from gpsvwo.datasets.kaist_writer import KaistWriter
from gpsvwo.datasets.summary import summarize
from gpsvwo.errors import ConfigError, DatasetError
from gpsvwo.geodesy import GeodeticPoint, LocalFrame, utm_trajectory_to_enu
from gpsvwo.geometry import rot_from_quat
from gpsvwo.simulation import sensors as sn
from gpsvwo.simulation.config import (
    GpsConfig,
    GpsModel,
    SimulationConfig,
    TrajectoryConfig,
    WheelConfig,
    WorldConfig,
)
from gpsvwo.simulation.scenarios import SCENARIOS, scenario_config
from gpsvwo.simulation.simulate import (
    OutputExistsError,
    build_simulation,
    camera_stamps_ns,
    simulate,
)
from gpsvwo.simulation.trajectory import build_trajectory
from gpsvwo.simulation.world import build_world
from gpsvwo.types import WheelTicks

FLAT = {"max_grade": 0.0, "bumps_per_km": 0.0, "roughness_deg": 0.0}


def _read_features(path: Path, every: int = 1) -> dict[int, tuple[np.ndarray, np.ndarray]]:
    """stamp -> (ids, uv) of simulation/features.csv, for every ``every``-th frame."""
    rows: dict[str, list[str]] = {}
    for line in path.read_text().splitlines():
        rows.setdefault(line[:line.index(",")], []).append(line)
    out = {}
    for stamp in list(rows)[::every]:
        a = np.array([r.split(",") for r in rows[stamp]], dtype=object)
        out[int(stamp)] = (a[:, 1].astype(np.int64), a[:, 2:4].astype(np.float64))
    return out


def _read_landmarks(path: Path) -> dict[int, np.ndarray]:
    a = np.loadtxt(path, delimiter=",", ndmin=2)
    return {int(i): a[k, 1:] for k, i in enumerate(a[:, 0])}


# --------------------------------------------------------------------------- one small drive
@pytest.fixture(scope="module")
def drive(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, SimulationConfig]:
    """A 0.45 km drive with turns, slopes and bumps; exact (noise-free) feature pixels."""
    cfg = scenario_config("city", {"trajectory": {"length_km": 0.45, "turn_probability": 0.9},
                                   "camera": {"pixel_noise_px": 0.0}}, seed=11)
    out = tmp_path_factory.mktemp("sim") / "drive"
    report = simulate(cfg, out, images=False)
    assert report.counts["encoder"] > 0
    return out, cfg


def test_reader_parses_the_drive_with_zero_skips_at_the_configured_rates(drive):
    out, cfg = drive
    ds = open_dataset(out)
    summary = summarize(ds)
    assert summary.skipped == {}
    s = summary.sensors
    assert s["wheel"].rate_hz == pytest.approx(cfg.wheel.rate_hz, rel=1e-9)
    assert s["gps"].rate_hz == pytest.approx(cfg.gps.rate_hz, rel=1e-9)
    assert s["vrs_gps"].rate_hz == pytest.approx(cfg.gps.vrs.rate_hz, rel=1e-9)
    assert s["ground_truth"].rate_hz == pytest.approx(cfg.wheel.rate_hz, rel=1e-9)
    assert "camera" not in s  # feature-level mode writes no images
    # strict mode reads every record without complaint
    strict = open_dataset(out, strict=True)
    n = sum(1 for _ in strict.stream())
    assert n == s["wheel"].count + s["gps"].count + s["vrs_gps"].count
    cal = ds.calibration
    assert cal.encoder is not None and cal.encoder.resolution == 4096
    np.testing.assert_allclose(cal.R_O_C, sn.KAIST_R_O_C, atol=1e-12)
    np.testing.assert_allclose(cal.p_O_C, sn.KAIST_P_O_C, atol=1e-12)
    assert cal.camera is not None and cal.camera.fx == pytest.approx(816.90)


def test_ground_truth_reads_back_to_the_simulated_poses(drive):
    out, cfg = drive
    gt = open_dataset(out).ground_truth()
    assert gt is not None and gt.parent == "UTM"
    frame = LocalFrame(GeodeticPoint(*cfg.origin_lat_lon_alt))
    enu = utm_trajectory_to_enu(gt, frame, zone=cfg.utm_zone)
    sim = build_simulation(cfg)
    t = (enu.stamps_ns - cfg.start_time_ns) * 1e-9
    R, p = sim.trajectory.pose(t)
    assert np.max(np.linalg.norm(enu.p_A_B - p, axis=1)) < 1e-3
    R_read = np.array([rot_from_quat(q) for q in enu.q_A_B[::25]])
    dR = np.einsum("nji,njk->nik", R_read, R[::25])
    angle = np.arccos(np.clip((np.trace(dR, axis1=1, axis2=2) - 1) / 2, -1, 1))
    assert np.max(angle) < 1e-6
    yaw_err = np.arctan2(R_read[:, 1, 0], R_read[:, 0, 0]) - np.arctan2(R[::25, 1, 0],
                                                                          R[::25, 0, 0])
    assert np.max(np.abs((yaw_err + np.pi) % (2 * np.pi) - np.pi)) < 1e-6
    # the side file holds the same poses in E
    side = np.loadtxt(out / "simulation" / "ground_truth.csv", delimiter=",", ndmin=2)
    np.testing.assert_allclose(side[:, 1:4], p, atol=1e-9)


def test_truth_yaml(drive):
    out, cfg = drive
    truth = yaml.safe_load((out / "simulation" / "truth.yaml").read_text())
    assert truth["seed"] == 11 and truth["scenario"] == "city"
    assert truth["origin"]["lat_deg"] == cfg.origin_lat_lon_alt[0]
    sim = build_simulation(cfg)
    R0, p0 = sim.trajectory.pose(np.zeros(1))
    np.testing.assert_allclose(np.array(truth["R_E_V"]), R0[0], atol=1e-12)
    np.testing.assert_allclose(np.array(truth["p_E_V"]), p0[0], atol=1e-12)
    assert truth["gps"]["model"] == "kaist"
    assert truth["calibration"]["encoder_written_is_true"] is True
    assert from_dict(SimulationConfig, truth["config"]) == cfg


def test_features_are_the_exact_projections(drive):
    out, cfg = drive
    path = out / "simulation" / "features.csv"
    lms = _read_landmarks(out / "simulation" / "landmarks.csv")
    sim = build_simulation(cfg)
    t0 = cfg.start_time_ns
    n_frames = camera_stamps_ns(cfg, sim.trajectory.duration_s).size
    lines = path.read_text().splitlines()
    per_frame = np.unique([ln[:ln.index(",")] for ln in lines], return_counts=True)[1]
    assert per_frame.size == n_frames
    assert np.median(per_frame) > 150
    feats = _read_features(path, every=max(1, n_frames // 12))
    for s in sorted(feats):
        ids, uv = feats[s]
        R, p = sim.trajectory.pose(np.array([(s - t0) * 1e-9]))
        R_W_C = R[0] @ sn.KAIST_R_O_C
        p_W_C = p[0] + R[0] @ sn.KAIST_P_O_C
        P = np.array([lms[int(i)] for i in ids])
        uv_model, valid, _ = project((P - p_W_C) @ R_W_C, sn.KAIST_CAMERA)
        assert valid.all() and in_image(uv_model, sn.KAIST_CAMERA).all()
        np.testing.assert_allclose(uv, uv_model, atol=1e-5)  # written with 6 decimals


def test_visibility_equals_brute_force_ray_casting():
    cfg = scenario_config("city", {"trajectory": {"duration_s": 25.0}}, seed=5)
    sim = build_simulation(cfg)
    fp = sn.FeatureProjector(sim.scene, sn.KAIST_CAMERA, sn.KAIST_R_O_C, sn.KAIST_P_O_C)
    st = camera_stamps_ns(cfg, sim.trajectory.duration_s)[::50]
    R, p = sim.trajectory.pose(st * 1e-9)
    L = fp.landmarks_W
    for k in range(len(st)):
        idx, uv = fp.observe(R[k], p[k])
        R_W_C, c = fp.camera_pose(R[k], p[k])
        rel = L - c
        pC = rel @ R_W_C
        d = np.linalg.norm(rel, axis=1)
        m = ((pC[:, 2] > 0.05) & (d >= fp.min_range) & (d <= fp.max_range)
             & (fp.lm_two_sided | (np.einsum("ij,ij->i", rel, fp.lm_normal) < 0)))
        cand = np.flatnonzero(m)
        uvc, valid, _ = project(pC[cand], fp.camera)
        ok = valid & in_image(uvc, fp.camera)
        # the pixel must undistort back to the landmark's ray (principal branch of the lens)
        xn = pC[cand, :2] / pC[cand, 2:3]
        ok[ok] &= np.linalg.norm(pixels_to_normalized(uvc[ok], fp.camera) - xn[ok],
                                 axis=1) < 1e-6
        expect = []
        for i in cand[ok]:
            dd = L[i] - c
            oc = fp.q_origin - c
            dn = fp.q_n @ dd
            good = np.abs(dn) > 1e-12
            lam = np.where(good, np.einsum("ij,ij->i", oc, fp.q_n) / np.where(good, dn, 1), -1)
            hit = lam[:, None] * dd - oc
            s = np.einsum("ij,ij->i", hit, fp.q_s)
            t = np.einsum("ij,ij->i", hit, fp.q_t)
            occ = ((lam > 0) & (lam < 1 - 0.02 / np.linalg.norm(dd)) & (s >= 0) & (s <= fp.q_w)
                   & (t >= 0) & (t <= fp.q_h) & (np.arange(fp.q_w.size) != fp.landmark_quad[i])
                   & ~(fp.q_road & fp.lm_road[i]))
            if not occ.any():
                expect.append(i)
        np.testing.assert_array_equal(idx, np.array(expect, dtype=np.int64))
        assert 0 < idx.size < cand.size  # something is seen, something is hidden
    # the forked workers give the same observations, in order
    one = list(sn.observe_frames(fp, R, p, jobs=1))
    two = list(sn.observe_frames(fp, R, p, jobs=2, chunk=2))
    assert len(one) == len(two) == len(st)
    for (i1, u1), (i2, u2) in zip(one, two, strict=True):
        np.testing.assert_array_equal(i1, i2)
        np.testing.assert_array_equal(u1, u2)


# --------------------------------------------------------------------------- wheel encoders
def _integrate_ticks(ticks: list[WheelTicks], enc) -> tuple[float, float]:
    dl = (ticks[-1].left_ticks - ticks[0].left_ticks) * math.pi * enc.left_diameter_m \
        / enc.resolution
    dr = (ticks[-1].right_ticks - ticks[0].right_ticks) * math.pi * enc.right_diameter_m \
        / enc.resolution
    return 0.5 * (dl + dr), (dr - dl) / enc.wheelbase_m


def test_ticks_integrate_back_to_distance_and_yaw_on_a_flat_drive(tmp_path):
    cfg = scenario_config("city", {"trajectory": dict(FLAT, length_km=0.5, turn_probability=1.0),
                                   "camera": {"enabled": False}}, seed=4)
    out = tmp_path / "flat"
    simulate(cfg, out, images=False)
    ds = open_dataset(out)
    ticks = [m for m in ds.stream(["wheel"]) if isinstance(m, WheelTicks)]
    enc = ds.calibration.encoder
    dist, yaw = _integrate_ticks(ticks, enc)
    frame = LocalFrame(GeodeticPoint(*cfg.origin_lat_lon_alt))
    gt = utm_trajectory_to_enu(ds.ground_truth(), frame)
    gt_dist = float(np.linalg.norm(np.diff(gt.p_A_B, axis=0), axis=1).sum())
    R = np.array([rot_from_quat(q) for q in gt.q_A_B])
    gt_yaw = np.unwrap(np.arctan2(R[:, 1, 0], R[:, 0, 0]))
    tick_m = math.pi * enc.left_diameter_m / enc.resolution
    assert abs(dist - gt_dist) < 2 * tick_m + 1e-6 * gt_dist
    assert abs(yaw - (gt_yaw[-1] - gt_yaw[0])) < 2 * tick_m / enc.wheelbase_m
    assert abs(gt_yaw[-1] - gt_yaw[0]) > 1.0  # the drive turns
    # and over every second of the drive, within quantization
    lt = np.array([m.left_ticks for m in ticks])
    rt = np.array([m.right_ticks for m in ticks])
    step = 100
    dl = np.diff(lt[::step]) * math.pi * enc.left_diameter_m / enc.resolution
    dr = np.diff(rt[::step]) * math.pi * enc.right_diameter_m / enc.resolution
    dyaw = np.diff(gt_yaw[::step])
    np.testing.assert_allclose((dr - dl) / enc.wheelbase_m, dyaw,
                               atol=2 * tick_m / enc.wheelbase_m + 1e-6)


def test_ticks_match_the_rolled_distance_on_slopes_and_bumps():
    cfg = TrajectoryConfig(length_km=0.8, turn_probability=0.8, max_grade=0.06, bumps_per_km=10)
    traj = build_trajectory(cfg, np.random.default_rng(2))
    w = WheelConfig()
    enc = sn.simulate_encoders(traj, w, traj.duration_s, np.random.default_rng(3))
    res = w.resolution
    L_l = enc.left_ticks * math.pi * w.left_diameter_m / res
    L_r = enc.right_ticks * math.pi * w.right_diameter_m / res
    tick = math.pi * w.left_diameter_m / res
    assert np.max(np.abs(L_l - enc.left_rolled_m)) <= tick
    assert np.max(np.abs(L_r - enc.right_rolled_m)) <= tick
    assert np.all(np.diff(enc.left_ticks) >= 0) and np.all(np.diff(enc.right_ticks) >= 0)
    # the rolled distances are those of the road: mean = path length of O (3-D, road level)
    _, p = traj.pose(enc.stamps_ns * 1e-9)
    path3d = float(np.linalg.norm(np.diff(p, axis=0), axis=1).sum())
    mean_rolled = 0.5 * (enc.left_rolled_m[-1] + enc.right_rolled_m[-1])
    assert mean_rolled == pytest.approx(path3d, rel=2e-4)
    # differential drive: v_y of O stays tiny without slip, and is not tiny with slip
    t = np.linspace(5, traj.duration_s - 5, 2000)
    v, _ = traj.twist(t)
    assert np.max(np.abs(v[:, 1])) < 0.01
    slip = build_trajectory(TrajectoryConfig(length_km=0.8, turn_probability=0.8,
                                             lateral_slip_gain=0.01), np.random.default_rng(2))
    vs, _ = slip.twist(np.linspace(5, slip.duration_s - 5, 2000))
    assert np.max(np.abs(vs[:, 1])) > 0.05


def test_wrong_calibration_and_slip_bursts_are_written_and_kept_true(tmp_path):
    cfg = scenario_config("city", {"trajectory": {"length_km": 0.5},
                                   "wheel": {"written_left_diameter_scale": 1.01,
                                             "written_wheelbase_scale": 0.98,
                                             "slip_bursts_per_km": 10.0},
                                   "camera": {"enabled": False}}, seed=2)
    out = tmp_path / "bad"
    simulate(cfg, out, images=False)
    enc = open_dataset(out).calibration.encoder
    assert enc.left_diameter_m == pytest.approx(0.623479 * 1.01)
    assert enc.right_diameter_m == pytest.approx(0.622806)
    assert enc.wheelbase_m == pytest.approx(1.52439 * 0.98)
    truth = yaml.safe_load((out / "simulation" / "truth.yaml").read_text())
    cal = truth["calibration"]
    assert cal["encoder_written_is_true"] is False
    assert cal["encoder_true"]["left_diameter_m"] == pytest.approx(0.623479)
    bursts = truth["wheel"]["slip_bursts"]
    assert len(bursts) >= 1 and all(0.02 <= abs(b["fraction"]) <= 0.10 for b in bursts)


# --------------------------------------------------------------------------- trajectory
def test_trajectory_is_a_car_in_a_city():
    cfg = TrajectoryConfig(length_km=3.0)
    traj = build_trajectory(cfg, np.random.default_rng(8))
    assert traj.length_m == pytest.approx(3000.0, abs=0.5)
    t = np.arange(0.0, traj.duration_s, 0.05)
    s, v, a = traj.profile.at(t)
    _, _, kappa = traj.path.evaluate(s)
    assert np.max(v * v * np.abs(kappa)) < cfg.max_lateral_accel_mps2 * 1.05
    assert np.max(np.abs(kappa)) <= 1.0 / cfg.turn_radius_m[0] + 1e-9
    assert np.max(v) < cfg.speed_mps[1] + cfg.speed_variation_mps + 0.01
    assert -cfg.decel_mps2 - 1e-9 <= np.min(a) and np.max(a) <= cfg.accel_mps2 + 1e-9
    assert len(traj.path.turns) >= 2
    stops = traj.profile.stops[1:-1]
    assert stops and all(cfg.stop_s[0] <= d <= cfg.stop_s[1] for _, d, _ in stops)
    cruising = v > 7.5
    assert np.mean(cruising) > 0.4  # long stretches at speed
    R, p = traj.pose(t)
    grade = np.abs(np.diff(p[:, 2])) / np.maximum(np.linalg.norm(np.diff(p[:, :2], axis=0),
                                                                 axis=1), 1e-9)
    assert np.max(grade[np.diff(s) > 0.2]) <= cfg.max_grade * 1.05
    pitch = np.degrees(np.arcsin(-R[:, 2, 0]))
    assert 0.3 < np.ptp(pitch) < 10.0  # slopes and bumps pitch the car a little
    # turns by +-90 deg at intersections: heading changes are multiples of pi/2
    h = traj.heading(np.array([0.0, traj.duration_s]))
    assert (h[1] - h[0]) / (0.5 * math.pi) == pytest.approx(round((h[1] - h[0]) / (0.5 * math.pi)),
                                                            abs=1e-6)


def test_duration_override_and_straight_preset():
    traj = build_trajectory(TrajectoryConfig(duration_s=95.0), np.random.default_rng(1))
    assert traj.duration_s == pytest.approx(95.0, abs=1e-6)
    cfg = scenario_config("straight", seed=1)
    st = build_trajectory(cfg.trajectory, np.random.default_rng(1))
    t = np.linspace(0, st.duration_s, 4000)
    _, v, _ = st.profile.at(t)
    assert len(st.path.turns) == 0
    moving = v > 0.1
    assert np.mean(np.abs(v[moving] - 10.0) < 1e-9) > 0.85  # constant velocity
    assert np.ptp(st.heading(t)) < 1e-12


# --------------------------------------------------------------------------- world
def _assert_no_quads_intersect(scene, tol: float = 1e-3) -> None:
    """No edge of a quad crosses another quad's interior by more than ``tol`` (m)."""
    Q = scene.quads
    C = np.array([q.corners_W() for q in Q])
    O = np.array([q.origin_W for q in Q])
    S = np.array([q.axis_s_W for q in Q])
    T = np.array([q.axis_t_W for q in Q])
    N = np.cross(S, T)
    W = np.array([q.width_m for q in Q])
    H = np.array([q.height_m for q in Q])
    cen = C.mean(axis=1)
    rad = np.linalg.norm(C - cen[:, None], axis=2).max(axis=1)
    for b in range(len(Q)):
        near = np.flatnonzero(np.linalg.norm(cen - cen[b], axis=1) < rad + rad[b])
        near = near[near != b]
        d = (C[near] - O[b]) @ N[b]
        for e in range(4):
            d0, d1 = d[:, e], d[:, (e + 1) % 4]
            cross = (d0 * d1 < 0) & (np.minimum(np.abs(d0), np.abs(d1)) > tol)
            if not cross.any():
                continue
            k = near[cross]
            lam = d0[cross] / (d0[cross] - d1[cross])
            X = C[k, e] + lam[:, None] * (C[k, (e + 1) % 4] - C[k, e]) - O[b]
            s, t = X @ S[b], X @ T[b]
            inside = (s > tol) & (s < W[b] - tol) & (t > tol) & (t < H[b] - tol)
            assert not inside.any(), f"quads {k[inside]} cross quad {b}"


def test_world_landmarks_are_texture_corners_with_unique_ids():
    traj = build_trajectory(TrajectoryConfig(length_km=0.8), np.random.default_rng(3))
    scene = build_world(traj, WorldConfig(), seed=9)
    ids = scene.landmark_ids
    assert np.unique(ids).size == ids.size == scene.landmarks_W.shape[0]
    kinds = {q.kind.value for q in scene.quads}
    assert kinds == {"facade", "pole", "tree", "road"}
    corners = np.concatenate([q.rect_corners_W().reshape(-1, 3) for q in scene.quads
                              if q.rects_st.shape[0]])
    np.testing.assert_array_equal(corners, scene.landmarks_W)
    for k in range(0, ids.size, max(1, ids.size // 500)):
        q = scene.quads[int(scene.landmark_quad[k])]
        rel = scene.landmarks_W[k] - q.origin_W
        assert abs(rel @ q.normal_W) < 1e-9
        assert -1e-9 <= rel @ q.axis_s_W <= q.width_m + 1e-9
        assert -1e-9 <= rel @ q.axis_t_W <= q.height_m + 1e-9
    _assert_no_quads_intersect(scene)
    # same street, same buildings, however long the drive
    longer = build_world(build_trajectory(TrajectoryConfig(length_km=0.8),
                                          np.random.default_rng(3)), WorldConfig(), seed=9)
    np.testing.assert_array_equal(longer.landmarks_W, scene.landmarks_W)


# --------------------------------------------------------------------------- GPS
@pytest.fixture(scope="module")
def traj3km():
    return build_trajectory(TrajectoryConfig(length_km=3.0), np.random.default_rng(21))


def test_white_gps_matches_the_papers_model(traj3km):
    cfg = GpsConfig(model=GpsModel.WHITE, rate_hz=20.0)
    g = sn.simulate_gps(traj3km, cfg, traj3km.duration_s, np.random.default_rng(5))
    e = g.error_m
    n = e.shape[0]
    assert n > 5000
    np.testing.assert_allclose(e.std(axis=0), [1.0, 1.0, 2.0], rtol=0.04)
    assert np.all(np.abs(e.mean(axis=0)) < 4 * np.array([1.0, 1.0, 2.0]) / math.sqrt(n))
    np.testing.assert_allclose(g.cov_enu, np.broadcast_to(np.diag([1.0, 1.0, 4.0]), (n, 3, 3)))
    # the antenna sits at the lever arm
    R, p = traj3km.pose(g.stamps_ns[:50] * 1e-9)
    np.testing.assert_allclose(g.p_E_G_true[:50], p + R @ np.array(cfg.lever_arm_m), atol=1e-12)


def test_kaist_gps_ate_lies_in_table_one_range(traj3km):
    g = sn.simulate_gps(traj3km, GpsConfig(), traj3km.duration_s, np.random.default_rng(6))
    ate = align_se3(g.p_E_G, g.p_E_O_true).rmse_m
    assert 6.0 <= ate <= 20.0
    # the error is dominated by the slow bias: strongly correlated one second apart
    e = g.error_m[~g.multipath]
    for axis in range(3):
        assert np.corrcoef(e[:-5, axis], e[5:, axis])[0, 1] > 0.6
    # the reported covariance is sometimes optimistic
    assert 0.05 < np.mean(g.optimistic) < 0.7
    sig_rep = np.sqrt(g.cov_enu[:, 0, 0])
    assert np.min(sig_rep[g.optimistic]) < 0.5 * np.std(e[:, 0])


def test_gauss_markov_bias_statistics():
    t = np.arange(0.0, 40000.0, 1.0)
    b = sn.gauss_markov(np.random.default_rng(1), t, np.array([4.0]), 40.0)[:, 0]
    assert np.std(b) == pytest.approx(4.0, rel=0.1)
    r = np.corrcoef(b[:-40], b[40:])[0, 1]
    assert r == pytest.approx(math.exp(-1.0), abs=0.06)


def test_outages_remove_fixes_for_the_configured_lengths(traj3km):
    cfg = GpsConfig(outages=((100.0, 30.0),), outage_durations_s=(20.0, 75.0))
    g = sn.simulate_gps(traj3km, cfg, traj3km.duration_s, np.random.default_rng(7))
    assert sorted(round(d) for _, d in g.outages) == [20, 30, 75]
    assert g.missed_outages == []
    t = g.stamps_ns * 1e-9
    for a, d in g.outages:
        assert not np.any((t >= a) & (t < a + d))
    gaps = np.diff(t)
    long_gaps = np.sort(gaps[gaps > 1.0])
    np.testing.assert_allclose(long_gaps, [20.0, 30.0, 75.0], atol=1.0 / cfg.rate_hz + 1e-6)
    vrs = sn.simulate_vrs(traj3km, cfg.vrs, cfg.lever_arm_m, traj3km.duration_s, g.outages,
                          np.random.default_rng(8))
    tv = vrs.stamps_ns * 1e-9
    for a, d in g.outages:
        assert not np.any((tv >= a) & (tv < a + d))
    # an outage too long for the drive is reported, not silently dropped
    g2 = sn.simulate_gps(traj3km, GpsConfig(outage_durations_s=(5000.0,)), traj3km.duration_s,
                         np.random.default_rng(7))
    assert g2.missed_outages == [5000.0] and g2.outages == []


# --------------------------------------------------------------------------- whole folder
def test_determinism_noise_and_seed(tmp_path):
    cfg = scenario_config("city", {"trajectory": {"duration_s": 12.0}}, seed=3)
    a, b = tmp_path / "a", tmp_path / "b"
    simulate(cfg, a, images=False)
    simulate(cfg, b, images=False)
    files = sorted(p.relative_to(a) for p in a.rglob("*") if p.is_file())
    assert len(files) >= 10
    for f in files:
        assert (a / f).read_bytes() == (b / f).read_bytes(), f
    c = tmp_path / "c"
    simulate(scenario_config("city", {"trajectory": {"duration_s": 12.0},
                                      "camera": {"enabled": False}}, seed=4), c, images=False)
    assert (a / "sensor_data/gps.csv").read_bytes() != (c / "sensor_data/gps.csv").read_bytes()
    # pixel noise is N(0, 0.5^2) around the exact projection
    feats = _read_features(a / "simulation" / "features.csv", every=10)
    lms = _read_landmarks(a / "simulation" / "landmarks.csv")
    sim = build_simulation(cfg)
    res = []
    for s, (ids, uv) in feats.items():
        R, p = sim.trajectory.pose(np.array([(s - cfg.start_time_ns) * 1e-9]))
        P = np.array([lms[int(i)] for i in ids])
        uvm, _, _ = project((P - p[0] - R[0] @ sn.KAIST_P_O_C) @ (R[0] @ sn.KAIST_R_O_C),
                            sn.KAIST_CAMERA)
        res.append(uv - uvm)
    r = np.concatenate(res)
    assert r.shape[0] > 2000
    np.testing.assert_allclose(r.std(axis=0), [0.5, 0.5], rtol=0.08)
    assert np.all(np.abs(r.mean(axis=0)) < 0.05)


def test_refuses_to_overwrite_unless_forced(tmp_path):
    out = tmp_path / "busy"
    out.mkdir()
    (out / "notes.txt").write_text("mine")
    cfg = scenario_config("city", {"trajectory": {"duration_s": 12.0},
                                   "camera": {"enabled": False}}, seed=1)
    with pytest.raises(OutputExistsError, match="refusing to overwrite"):
        simulate(cfg, out, images=False)
    simulate(cfg, out, images=False, force=True)
    assert (out / "notes.txt").read_text() == "mine"
    assert (out / "sensor_data" / "encoder.csv").is_file()


def test_presets_and_config_validation():
    assert list(SCENARIOS) == ["city", "long", "straight", "outage", "noisy-gps"]
    city = scenario_config("city")
    assert 2.0 <= city.trajectory.length_km <= 3.0 and city.gps.model is GpsModel.KAIST
    assert city.gps.outages == () and city.gps.outage_durations_s == ()
    assert scenario_config("long").trajectory.length_km == pytest.approx(11.0)
    assert scenario_config("straight").trajectory.turn_probability == 0.0
    assert max(scenario_config("outage").gps.outage_durations_s) > 70.0
    assert scenario_config("noisy-gps").gps.bias_sigma_h_m > city.gps.bias_sigma_h_m
    assert city.origin_lat_lon_alt == (36.3721, 127.3604, 60.0) and city.utm_zone == 52
    assert from_dict(SimulationConfig, to_dict(city)) == city
    with pytest.raises(ConfigError, match="unknown scenario"):
        scenario_config("moon")
    for data, key in [({"gps": {"rate_hz": -1.0}}, "gps.rate_hz"),
                      ({"trajectory": {"turn_radius_m": [3.0, 4.0]}}, "trajectory.turn_radius_m"),
                      ({"wheel": {"resolution": 0}}, "wheel.resolution"),
                      ({"camera": {"pixel_noise_px": -0.1}}, "camera.pixel_noise_px"),
                      ({"gps": {"model": "gauss"}}, "gps.model"),
                      ({"world": {"setback_m": [1.0, 2.0]}}, "world.setback_m"),
                      ({"trajectory": {"lenght_km": 1.0}}, "length_km")]:
        with pytest.raises(ConfigError, match=key.replace(".", r"\.")):
            from_dict(SimulationConfig, data)


def test_cli_simulate(tmp_path, capsys):
    from gpsvwo.cli import main

    out = tmp_path / "cli"
    cfg_file = tmp_path / "over.yaml"
    cfg_file.write_text("gps:\n  rate_hz: 4.0\ncamera:\n  enabled: false\n")
    args = ["simulate", "--scenario", "city", "--seed", "2", "--duration-s", "12",
            "--gps-model", "white", "--config", str(cfg_file), "--out", str(out)]
    assert main(args) == 0
    text = capsys.readouterr().out
    assert "simulated city (seed 2)" in text and "ATE" in text
    s = summarize(open_dataset(out)).sensors
    assert s["gps"].rate_hz == pytest.approx(4.0)
    truth = yaml.safe_load((out / "simulation" / "truth.yaml").read_text())
    assert truth["gps"]["model"] == "white" and truth["duration_s"] == pytest.approx(12.0)
    assert main(args) == 1
    assert "refusing to overwrite" in capsys.readouterr().err
    assert main(args + ["--force"]) == 0
    cfg_file.write_text("gps:\n  rate_hz: fast\n")
    assert main(args + ["--force"]) == 1
    assert "gps.rate_hz" in capsys.readouterr().err


def test_a_scenario_too_short_for_its_outages_is_an_error_with_exit_2(tmp_path, capsys):
    from gpsvwo.cli import main

    out = tmp_path / "short"
    assert main(["simulate", "--scenario", "outage", "--duration-s", "60", "--out",
                 str(out), "--no-progress"]) == 2
    err = capsys.readouterr().err
    assert "scenario 'outage'" in err and "at least 311 s" in err and "lasts 60 s" in err
    assert "--duration-s 311" in err and "Traceback" not in err
    assert not out.exists()  # refused before anything was written
    # a length too short for them is refused the same way (the route alone is built)
    assert main(["simulate", "--scenario", "outage", "--length-km", "0.5", "--out",
                 str(out), "--no-progress"]) == 2
    assert "scenario 'outage'" in capsys.readouterr().err and not out.exists()


def test_outage_minimum_duration_holds_the_outages_wherever_they_fall():
    from gpsvwo.errors import ScenarioDurationError
    from gpsvwo.simulation.scenarios import check_scenario_duration

    cfg = scenario_config("outage")
    # 2 × 45 s margin + 20 s + (75 + 20 + 20) + (45 + 20 + 20) s blocked by the two longer
    need = cfg.gps.outages_min_duration_s()
    assert need == 311.0
    with pytest.raises(ScenarioDurationError, match=r"'outage' needs .* at least 311 s"):
        check_scenario_duration(cfg, 310.0)
    check_scenario_duration(cfg, 311.0)
    check_scenario_duration(scenario_config("city"), 5.0)  # no defining event: no minimum
    # at that duration every outage is placed, for any seed: with 200 random draws alone
    # seeds 170, 303 and 1019 (of the first 1100) missed one
    for seed in range(1100):
        windows, missed = sn.plan_outages(cfg.gps, need, 4.0, np.random.default_rng(seed))
        assert not missed, seed
        assert sorted(d for _, d in windows) == [20.0, 45.0, 75.0]
        assert windows[0][0] >= 45.0 and windows[-1][0] + windows[-1][1] <= need - 45.0
        for (a, d), (b, _) in zip(windows, windows[1:], strict=False):
            assert a + d + 10.0 <= b + 1e-9
    # an explicit window has to end inside the drive
    explicit = GpsConfig(outages=((100.0, 30.0),))
    assert explicit.outages_min_duration_s() == 130.0
    assert GpsConfig().outages_min_duration_s() == 0.0


def test_kaist_writer_register_image(tmp_path):
    with KaistWriter(tmp_path / "w") as w:
        png = tmp_path / "w" / "image" / "stereo_left" / "100.png"
        png.write_bytes(b"x")
        w.register_image(100)
        with pytest.raises(DatasetError, match="no such file"):
            w.register_image(200)
        with pytest.raises(ValueError):
            w.register_image(50)
    assert (tmp_path / "w" / "sensor_data" / "stereo_stamp.csv").read_text() == "100\n"
    assert "100,stereo" in (tmp_path / "w" / "sensor_data" / "data_stamp.csv").read_text()


def test_images_end_to_end(tmp_path):
    pytest.importorskip("cv2")
    render = Path(__file__).resolve().parents[1] / "gpsvwo" / "simulation" / "render.py"
    if not render.is_file():
        pytest.skip("the renderer is not there yet")
    cfg = scenario_config("city", {"trajectory": {"duration_s": 4.0, "start_still_s": 0.5,
                                                  "end_still_s": 0.5}},
                          seed=6)
    out = tmp_path / "img"
    report = simulate(cfg, out, images=True)
    ds = open_dataset(out)
    summary = summarize(ds)
    assert summary.skipped == {}
    cam = summary.sensors["camera"]
    assert cam.count == report.counts["camera_frames"] == report.counts["images"]
    assert cam.rate_hz == pytest.approx(cfg.camera.rate_hz, rel=1e-9)
    img = next(m for m in ds.stream(["camera"]))
    g = img.gray()
    assert g.shape == (560, 1280) and g.std() > 10
