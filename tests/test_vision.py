"""The visual front-end: camera wrapper, KLT tracker, feature database, SimTracker, gpsvwo track."""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np
import pytest
from conftest import shared_data

from gpsvwo import camera as core
from gpsvwo.config import from_dict
from gpsvwo.errors import CalibrationError, ConfigError, DataFormatError, GpsvwoError
from gpsvwo.frontend.events import FeatureObservations
from gpsvwo.frontend.vision.camera import CameraModel
from gpsvwo.frontend.vision.database import FeatureDatabase
from gpsvwo.frontend.vision.klt import (
    MOTION_NEIGHBOURS,
    KltConfig,
    KltTracker,
    RansacModel,
    epipolar_inliers,
)
from gpsvwo.frontend.vision.motion import (
    CameraMotion,
    block_centres_xn,
    mask_short_life,
    repeat_motion,
)
from gpsvwo.frontend.vision.sim_tracker import SimTracker
from gpsvwo.frontend.vision.summary import TrackingSummary
from gpsvwo.types import CameraCalibration, Image, ImageEncoding

cv2 = pytest.importorskip("cv2")

KAIST_LEFT = CameraCalibration(
    width=1280, height=560,
    K=np.array([[816.90, 0.0, 608.51], [0.0, 811.57, 263.48], [0.0, 0.0, 1.0]]),
    distortion=np.array([-0.056143, 0.139526, -0.0012156, -0.00097281, -0.080878]))
W, H = 480, 360
PINHOLE = CameraCalibration(width=W, height=H, K=np.array([[400.0, 0, 240], [0, 400.0, 180],
                                                           [0, 0, 1]]), distortion=np.zeros(5))


def texture(rng: np.random.Generator, h: int = H, w: int = W, sigma: float = 2.0,
            contrast: float = 1.0) -> np.ndarray:
    """Smooth random texture, rich in corners, (h, w) uint8."""
    noise = rng.uniform(0, 1, size=(h, w)).astype(np.float32)
    t = cv2.GaussianBlur(noise, (0, 0), sigma)
    t = (t - t.min()) / (t.max() - t.min())
    return np.clip(128 + contrast * 127 * (2 * t - 1), 0, 255).astype(np.uint8)


def warp(img: np.ndarray, Hm: np.ndarray) -> np.ndarray:
    return cv2.warpPerspective(img, Hm, (img.shape[1], img.shape[0]), flags=cv2.INTER_CUBIC,
                               borderMode=cv2.BORDER_REFLECT)


def apply_h(Hm: np.ndarray, uv: np.ndarray) -> np.ndarray:
    p = np.column_stack([uv, np.ones(len(uv))]) @ Hm.T
    return p[:, :2] / p[:, 2:]


# --------------------------------------------------------------------------- camera
def test_camera_wrapper_delegates_to_core(seeded_rng):
    cam = CameraModel(KAIST_LEFT)
    P = seeded_rng.uniform([-5, -2, 2], [5, 2, 30], size=(50, 3))
    uv, valid, H_ = cam.project(P)
    uv_c, valid_c, H_c = core.project(P, KAIST_LEFT)
    np.testing.assert_array_equal(uv, uv_c)
    np.testing.assert_array_equal(valid, valid_c)
    np.testing.assert_array_equal(H_, H_c)
    np.testing.assert_array_equal(cam.undistort(uv), core.pixels_to_normalized(uv, KAIST_LEFT))
    inside = cam.in_image(uv)
    assert inside.sum() > 20
    np.testing.assert_allclose(cam.undistort(uv[inside]), (P[:, :2] / P[:, 2:])[inside],
                               atol=1e-9)
    back, _ = cam.normalized_to_pixels(cam.undistort(uv))
    np.testing.assert_allclose(back, uv, atol=1e-8)
    np.testing.assert_array_equal(cam.in_image(uv, 5.0), core.in_image(uv, KAIST_LEFT, 5.0))
    assert cam.project(P[0])[0].shape == (1, 2)
    assert cam.undistort(np.zeros((0, 2))).shape == (0, 2)
    assert cam.in_image(np.zeros((0, 2))).shape == (0,)
    with pytest.raises(ValueError):
        cam.undistort(np.zeros((3, 3)))
    assert (cam.width, cam.height) == (1280, 560)
    assert cam.focal_px == pytest.approx((816.90 + 811.57) / 2)


# --------------------------------------------------------------------------- KLT
def test_subpixel_translation_is_tracked(seeded_rng):
    img0 = texture(seeded_rng)
    d = np.array([0.37, -0.61])
    Hm = np.array([[1, 0, d[0]], [0, 1, d[1]], [0, 0, 1.0]])
    tr = KltTracker(CameraModel(PINHOLE))
    o0 = tr.process(0, img0)
    o1 = tr.process(1, warp(img0, Hm))
    assert len(o0) >= 190
    common, i0, i1 = np.intersect1d(o0.track_ids, o1.track_ids, return_indices=True)
    assert len(common) >= 0.95 * len(o0)
    err = np.linalg.norm(o1.uv_px[i1] - (o0.uv_px[i0] + d), axis=1)
    assert np.median(err) < 0.1
    assert np.percentile(err, 95) < 0.3
    np.testing.assert_allclose(o1.xn, CameraModel(PINHOLE).undistort(o1.uv_px))


def test_homography_is_tracked_over_several_frames(seeded_rng):
    img0 = texture(seeded_rng)
    c, s = np.cos(0.01), np.sin(0.01)
    step = np.array([[1.004 * c, -s, 1.3], [s, 1.004 * c, -0.8], [2e-6, -1e-6, 1.0]])
    cam = CameraModel(PINHOLE)
    tr = KltTracker(cam, KltConfig(ransac=RansacModel.NONE))
    first = tr.process(0, img0)
    Hk = np.eye(3)
    errs = []
    for k in range(1, 5):
        Hk = step @ Hk
        obs = tr.process(k, warp(img0, Hk))
        common, i0, i1 = np.intersect1d(first.track_ids, obs.track_ids, return_indices=True)
        assert len(common) > 100
        errs.append(np.linalg.norm(obs.uv_px[i1] - apply_h(Hk, first.uv_px[i0]), axis=1))
    e = np.concatenate(errs)
    assert np.median(e) < 0.15
    assert np.percentile(e, 90) < 0.3


def corner_image(rng: np.random.Generator, S: int = 8) -> tuple[np.ndarray, np.ndarray]:
    """Anti-aliased bright quadrilaterals with known sub-pixel vertices on a flat grey: the
    image (H, W) uint8 and the vertices (K, 2), px (pixel centres at integers)."""
    big = np.full((H * S, W * S), 90, np.uint8)
    verts = []
    for cy in range(40, H - 40, 70):
        for cx in range(40, W - 40, 70):
            c = np.array([cx, cy]) + rng.uniform(-5, 5, 2)
            ang = (rng.uniform(0, 2 * np.pi) + np.arange(4) * np.pi / 2
                   + rng.uniform(-0.25, 0.25, 4))
            q = c + rng.uniform(25, 35) * np.column_stack([np.cos(ang), np.sin(ang)])
            cv2.fillConvexPoly(big, np.rint(((q + 0.5) * S - 0.5) * 256).astype(np.int32),
                               int(rng.integers(160, 230)), lineType=cv2.LINE_8, shift=8)
            verts.append(q)
    img = cv2.resize(big, (W, H), interpolation=cv2.INTER_AREA)
    img = np.clip(img + rng.normal(0, 2.0, img.shape), 0, 255).astype(np.uint8)
    return img, np.concatenate(verts)


def test_new_corners_are_refined_to_the_vertex(seeded_rng):
    # FAST fires 1-2 px inside a corner: the refinement (9x9 cornerSubPix, accepted up to 2 px
    # away) must bring it to the vertex; the former 5x5 window accepted only within 1 px, so it
    # kept the FAST pixel almost everywhere
    img, V = corner_image(seeded_rng)
    o = KltTracker(CameraModel(PINHOLE), KltConfig()).process(0, img)
    d = np.linalg.norm(o.uv_px[:, None] - V[None], axis=2).min(axis=1)
    assert (d < 2.0).sum() >= 0.6 * len(V)
    err = d[d < 2.0]
    assert np.median(err) < 0.25
    assert np.percentile(err, 90) < 0.4


def test_last_lost_gives_the_reason_of_every_dropped_track(seeded_rng):
    img0 = texture(seeded_rng, w=W + 40)
    tr = KltTracker(CameraModel(PINHOLE))
    o0 = tr.process(0, np.ascontiguousarray(img0[:, 20:20 + W]))
    assert all(len(v) == 0 for v in tr.last_lost.values())
    o1 = tr.process(1, np.ascontiguousarray(img0[:, 30:30 + W]))   # 10 px to the left
    o2 = tr.process(2, np.ascontiguousarray(img0[:, 40:40 + W]))
    lost = set(o1.track_ids.tolist()) - set(o2.track_ids.tolist())
    got = [i for v in tr.last_lost.values() for i in v.tolist()]
    assert sorted(got) == sorted(lost)
    left = np.isin(o1.track_ids, tr.last_lost["left_image"])
    assert left.sum() >= 3 and np.all(o1.uv_px[left, 0] < 10 + 8 + 1)
    assert np.isin(o0.track_ids, o2.track_ids).sum() >= 100
    tr.process(3, None)
    assert all(len(v) == 0 for v in tr.last_lost.values())


def test_forward_backward_check_drops_occluded_points(seeded_rng):
    img0 = texture(seeded_rng)
    d = np.array([1.2, 0.4])
    img1 = warp(img0, np.array([[1, 0, d[0]], [0, 1, d[1]], [0, 0, 1.0]]))
    x0, y0, x1, y1 = 100, 60, 380, 300           # an occluder covers this box in frame 1
    img1[y0:y1, x0:x1] = texture(np.random.default_rng(7), y1 - y0, x1 - x0)
    tr = KltTracker(CameraModel(PINHOLE), KltConfig(ransac=RansacModel.NONE))
    o0 = tr.process(0, img0)
    o1 = tr.process(1, img1)
    inside = ((o0.uv_px[:, 0] > x0 + 10) & (o0.uv_px[:, 0] < x1 - 10)
              & (o0.uv_px[:, 1] > y0 + 10) & (o0.uv_px[:, 1] < y1 - 10))
    assert inside.sum() >= 10
    survivors = np.isin(o0.track_ids, o1.track_ids)
    # on a 1.3 px motion a few occluded windows come back by chance: the FB check drops the
    # rest, the patch-error check (tighter than the default, which real lighting needs) all
    assert (survivors & inside).sum() <= 0.15 * inside.sum()
    assert tr.last_stats is not None and tr.last_stats.n_fb_rejected >= 0.85 * inside.sum()
    common, i0, i1 = np.intersect1d(o0.track_ids, o1.track_ids, return_indices=True)
    err = np.linalg.norm(o1.uv_px[i1] - (o0.uv_px[i0] + d), axis=1)
    assert np.median(err) < 0.1
    tight = KltTracker(CameraModel(PINHOLE), KltConfig(ransac=RansacModel.NONE,
                                                         max_patch_error=12.0))
    t0 = tight.process(0, img0)
    t1 = tight.process(1, img1)
    assert not np.any(np.isin(t0.track_ids, t1.track_ids) & inside)
    clear = ((t0.uv_px[:, 0] < x0 - 10) | (t0.uv_px[:, 0] > x1 + 10)
             | (t0.uv_px[:, 1] < y0 - 10) | (t0.uv_px[:, 1] > y1 + 10))
    assert np.isin(t0.track_ids[clear], t1.track_ids).mean() >= 0.9


def two_plane_views(rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray, tuple[int, ...]]:
    """Sideways motion over a far (upper half) and a near (lower half) plane, plus a box that
    moves on its own (vertically): epipolar outliers. The flows are several px: RANSAC
    cannot tell a 1 px flow from any epipolar line at a 1 px threshold."""
    big = texture(rng, H + 40, W + 40)
    def crop(dx: float, dy: float) -> np.ndarray:
        M = np.array([[1, 0, 20 + dx], [0, 1, 20 + dy]], dtype=np.float64)
        return cv2.warpAffine(big, M, (W, H), flags=cv2.INTER_CUBIC | cv2.WARP_INVERSE_MAP)
    img0 = crop(0, 0)
    far, near = crop(6.0, 0), crop(14.0, 0)
    img1 = np.where(np.arange(H)[:, None] < H // 2, far, near).astype(np.uint8)
    box = (60, 40, 200, 150)                     # x0, y0, x1, y1, in the far half
    moved = crop(0.0, 9.0)
    img1[box[1]:box[3], box[0]:box[2]] = moved[box[1]:box[3], box[0]:box[2]]
    return img0, img1, box


def test_ransac_drops_independently_moving_points(seeded_rng):
    img0, img1, (x0, y0, x1, y1) = two_plane_views(seeded_rng)
    for model in (RansacModel.FUNDAMENTAL, RansacModel.ESSENTIAL):
        tr = KltTracker(CameraModel(PINHOLE), KltConfig(ransac=model))
        o0 = tr.process(0, img0)
        o1 = tr.process(1, img1)
        inside = ((o0.uv_px[:, 0] > x0 + 10) & (o0.uv_px[:, 0] < x1 - 10)
                  & (o0.uv_px[:, 1] > y0 + 10) & (o0.uv_px[:, 1] < y1 - 10))
        assert inside.sum() >= 10
        survivors = np.isin(o0.track_ids, o1.track_ids)
        assert not np.any(survivors & inside), model
        st = tr.last_stats
        assert st is not None and st.n_ransac_rejected >= 0.8 * inside.sum()
        assert 0.6 < st.inlier_ratio < 1.0


def test_epipolar_inliers_on_3d_points(seeded_rng):
    cam = CameraModel(KAIST_LEFT)
    P0 = seeded_rng.uniform([-8, -3, 4], [8, 3, 40], size=(150, 3))
    ang = 0.05
    R = np.array([[np.cos(ang), 0, np.sin(ang)], [0, 1, 0], [-np.sin(ang), 0, np.cos(ang)]])
    P1 = P0 @ R.T + np.array([0.2, 0.0, -1.0])
    uv0 = cam.project(P0)[0]
    uv1 = cam.project(P1)[0]
    bad = np.arange(0, 150, 10)
    sign = seeded_rng.choice([-1, 1], size=(len(bad), 2))
    uv1[bad] += seeded_rng.uniform(8, 20, size=(len(bad), 2)) * sign
    for model in ("fundamental", "essential"):
        inl = epipolar_inliers(uv0, uv1, cam, from_dict(KltConfig, {"ransac": model}))
        assert inl is not None
        assert not inl[bad].any()
        assert inl.sum() >= 0.95 * (150 - len(bad))
    assert epipolar_inliers(uv0, uv0, cam, KltConfig()) is None  # no motion: no geometry
    assert epipolar_inliers(uv0[:5], uv1[:5], cam, KltConfig()) is None
    assert epipolar_inliers(uv0, uv1, cam, KltConfig(ransac=RansacModel.NONE)) is None


def _forward_motion(rng: np.random.Generator, n: int = 120):
    """Points seen by a camera that repeats one motion (a slight turn, 1.2 m forward)."""
    P0 = rng.uniform([-8, -2, 6], [8, 2, 40], size=(n, 3))
    ang = 0.01
    R = np.array([[np.cos(ang), 0, np.sin(ang)], [0, 1, 0], [-np.sin(ang), 0, np.cos(ang)]])
    t = np.array([0.05, 0.0, -1.2])                    # points move towards the camera
    P1 = P0 @ R.T + t
    P2 = P1 @ R.T + t
    return R, t, P0, P1, P2


def test_motion_prediction_repeats_the_camera_motion(seeded_rng):
    """``predict_motion``: the next position from the repeated 3-D motion (each track's inverse
    depth from its last two positions) is exact for a constant motion, where constant image
    velocity misses the looming of near points by pixels."""
    cam = CameraModel(KAIST_LEFT)
    R, t, P0, P1, P2 = _forward_motion(seeded_rng)
    uv0, uv1, uv2 = (cam.project(P)[0] for P in (P0, P1, P2))
    xn0, xn1 = cam.undistort(uv0), cam.undistort(uv1)
    tx = np.array([[0, -t[2], t[1]], [t[2], 0, -t[0]], [-t[1], t[0], 0]])
    pred, motion = repeat_motion(tx @ R, xn0, xn1, cam)
    assert pred is not None and motion is not None and np.isfinite(pred).all()
    err = np.linalg.norm(pred - uv2, axis=1)
    assert np.median(err) < 1e-3 and err.max() < 0.05
    velocity = np.linalg.norm(2 * uv1 - uv0 - uv2, axis=1)     # constant image velocity
    assert np.median(velocity) > 1.0
    # the inverse depth kept for new corners is that of the current frame, in units of |t|
    np.testing.assert_allclose(motion.rho, np.linalg.norm(t) / P1[:, 2], rtol=1e-6)
    assert len(motion.xn) == len(P1)
    assert repeat_motion(tx @ R, xn0[:5], xn1[:5], cam) == (None, None)   # too few tracks


def test_predicted_life_detection_skips_the_margins_a_forward_drive_leaves():
    """``motion_min_life``: no new corners where a point at the surrounding tracks' depth
    would leave the image within that many frames of the same motion; the centre stays open."""
    cam = CameraModel(PINHOLE)
    life = 5
    cfg = KltConfig(motion_min_life=life)
    g = np.stack(np.meshgrid(np.linspace(-0.55, 0.55, 9), np.linspace(-0.4, 0.4, 7)),
                 -1).reshape(-1, 2)
    rho = 0.1                                # depth 10 steps of the motion, everywhere
    blocks = block_centres_xn(cam, (H, W))

    def short_life(mask, motion):
        mask_short_life(mask, motion, cam, blocks, min_life=cfg.motion_min_life,
                        neighbours=MOTION_NEIGHBOURS, border_px=cfg.border_px)

    forward = np.array([0.0, 0.0, -1.0])
    mask = np.full((H, W), 255, np.uint8)
    short_life(mask, CameraMotion(np.eye(3), forward, g, np.full(len(g), rho)))
    # after `life` steps a point at depth 1 is at depth 1 - life*rho: its image radius grows
    # by 1 / (1 - life * rho) = 2 about the principal point (240, 180)
    k = 1.0 / (1.0 - life * rho)
    b = cfg.border_px
    assert mask[180, 240] == 255 and mask[5, 5] == 0 and mask[H - 5, W - 5] == 0
    for u, v in ((240 + 60, 180), (240 - 60, 180 + 40), (240, 180 - 50)):
        assert mask[v, u] == 255                      # 2x the offset stays inside
    for u, v in ((240 + 200, 180), (240, 180 + 150), (20, 20)):
        assert mask[v, u] == 0                        # leaves the image
    open_frac = (mask > 0).mean()
    expect = ((W / k - 2 * b / k) * (H / k - 2 * b / k)) / (W * H)
    assert abs(open_frac - expect) < 0.12             # 32 px blocks
    # too few tracks to borrow a depth from: nothing is masked
    mask2 = np.full((H, W), 255, np.uint8)
    short_life(mask2, CameraMotion(np.eye(3), forward, g[:4], np.full(4, rho)))
    assert (mask2 == 255).all()


def test_grid_cap_and_min_distance(seeded_rng):
    cfg = KltConfig(max_features=150, grid_rows=3, grid_cols=4, max_per_cell=9,
                    min_distance_px=25.0)
    tr = KltTracker(CameraModel(PINHOLE), cfg)
    obs = tr.process(0, texture(seeded_rng, sigma=1.5))
    uv = obs.uv_px
    assert 0 < len(obs) <= 3 * 4 * 9
    i = np.minimum((uv[:, 1] * 3 / H).astype(int), 2)
    j = np.minimum((uv[:, 0] * 4 / W).astype(int), 3)
    assert np.bincount(i * 4 + j, minlength=12).max() <= 9
    dist = np.linalg.norm(uv[:, None] - uv[None], axis=2) + np.eye(len(uv)) * 1e9
    assert dist.min() >= 25.0
    b = cfg.border_px
    assert np.all((uv >= b) & (uv <= np.array([W - 1 - b, H - 1 - b])))


def test_new_corners_keep_distance_from_live_tracks_and_ids_increase(seeded_rng):
    img0 = texture(seeded_rng)
    cfg = KltConfig(min_distance_px=18.0)
    tr = KltTracker(CameraModel(PINHOLE), cfg)
    seen_max = -1
    d = np.zeros(2)
    for k in range(6):
        d += (0.8, 0.3)
        img = warp(img0, np.array([[1, 0, d[0]], [0, 1, d[1]], [0, 0, 1.0]]))
        obs = tr.process(k, img)
        st = tr.last_stats
        assert st is not None
        new = obs.track_ids[st.n_tracked:]
        old_uv, new_uv = obs.uv_px[:st.n_tracked], obs.uv_px[st.n_tracked:]
        assert len(np.unique(obs.track_ids)) == len(obs)
        if len(new):
            assert new.min() > seen_max
            assert np.all(np.diff(new) > 0)
            seen_max = int(new.max())
            if len(old_uv):
                dist = np.linalg.norm(new_uv[:, None] - old_uv[None], axis=2)
                assert dist.min() >= 18.0
        assert tr.next_id == seen_max + 1


def test_clahe_path_finds_features_in_a_dim_image(seeded_rng):
    dim = (texture(seeded_rng).astype(np.float32) * 0.2 + 10).astype(np.uint8)  # dark, flat
    plain = KltTracker(CameraModel(PINHOLE))
    clahe = KltTracker(CameraModel(PINHOLE), KltConfig(clahe=True, clahe_clip_limit=4.0))
    n_plain = len(plain.process(0, dim))
    o0 = clahe.process(0, dim)
    o1 = clahe.process(1, dim)
    assert n_plain < 20
    assert len(o0) >= 150
    assert len(np.intersect1d(o0.track_ids, o1.track_ids)) >= 0.9 * len(o0)


@pytest.mark.parametrize("value", [0, 255])
def test_black_or_overexposed_frame_gives_no_features(seeded_rng, value):
    tr = KltTracker(CameraModel(PINHOLE))
    n0 = len(tr.process(0, texture(seeded_rng)))
    assert n0 >= 190
    flat = np.full((H, W), value, np.uint8)
    obs = tr.process(1, flat)
    assert len(obs) == 0
    assert tr.last_stats is not None and tr.last_stats.n_lost == n0
    assert len(tr.process(2, flat)) == 0
    assert len(KltTracker(CameraModel(PINHOLE)).process(0, flat)) == 0


def test_none_image_ends_tracks_and_image_objects_are_decoded(seeded_rng):
    img0 = texture(seeded_rng)
    tr = KltTracker(CameraModel(PINHOLE))
    image = Image(0, "mem", ImageEncoding.MONO8, load=lambda: img0)
    o0 = tr.process(0, image)
    assert len(o0) >= 190
    assert tr.last_stats is not None and tr.last_stats.decode_ms >= 0
    empty = tr.process(1, None)
    assert len(empty) == 0 and empty.stamp_ns == 1
    o2 = tr.process(2, img0)
    assert o2.track_ids.min() > o0.track_ids.max()   # old tracks do not come back


def test_bad_images_raise_typed_errors(seeded_rng):
    tr = KltTracker(CameraModel(PINHOLE))
    with pytest.raises(CalibrationError, match="480x360"):
        tr.process(0, np.zeros((100, 100), np.uint8))
    with pytest.raises(DataFormatError):
        tr.process(0, np.zeros((H, W, 3), np.uint8))
    with pytest.raises(DataFormatError):
        tr.process(0, np.zeros((H, W), np.float32))


def test_klt_config_validation():
    with pytest.raises(ConfigError, match="window_px"):
        KltConfig(window_px=10)
    with pytest.raises(ConfigError, match="max_features"):
        KltConfig(max_features=0)
    with pytest.raises(ConfigError, match="fb_threshold_px"):
        KltConfig(fb_threshold_px=0.0)
    with pytest.raises(ConfigError, match="motion_min_life"):
        KltConfig(motion_min_life=-1)
    with pytest.raises(ConfigError, match="valid keys"):
        from_dict(KltConfig, {"max_feature": 3})
    with pytest.raises(ConfigError, match="detector"):
        from_dict(KltConfig, {"detector": "orb"})
    cfg = from_dict(KltConfig, {"detector": "gftt", "ransac": "essential", "clahe": True})
    assert cfg.detector.value == "gftt" and cfg.ransac is RansacModel.ESSENTIAL


def test_gftt_detector(seeded_rng):
    tr = KltTracker(CameraModel(PINHOLE), from_dict(KltConfig, {"detector": "gftt"}))
    img0 = texture(seeded_rng)
    o0 = tr.process(0, img0)
    o1 = tr.process(1, warp(img0, np.array([[1, 0, 0.5], [0, 1, 0.25], [0, 0, 1.0]])))
    assert len(o0) >= 150
    common, i0, i1 = np.intersect1d(o0.track_ids, o1.track_ids, return_indices=True)
    err = np.linalg.norm(o1.uv_px[i1] - o0.uv_px[i0] - (0.5, 0.25), axis=1)
    assert np.median(err) < 0.1


def test_kitti_excerpt_epipolar_error_and_counts():
    root = shared_data("kitti_odometry_seq1")
    P0 = np.array((root / "calib.txt").read_text().splitlines()[0].split()[-12:], float)
    K = P0.reshape(3, 4)[:, :3]
    poses = np.loadtxt(root / "poses.txt").reshape(-1, 3, 4)
    cam = CameraModel(CameraCalibration(width=1226, height=370, K=K, distortion=np.zeros(5)))
    tr = KltTracker(cam)
    prev = None
    errs = []
    for k, f in enumerate(sorted((root / "image_l").glob("*.png"))[:8]):
        obs = tr.process(k, cv2.imread(str(f), cv2.IMREAD_GRAYSCALE))
        assert len(obs) >= 150
        if prev is not None:
            T0, T1 = np.eye(4), np.eye(4)
            T0[:3], T1[:3] = poses[k - 1], poses[k]
            T = np.linalg.inv(T1) @ T0
            t = T[:3, 3]
            tx = np.array([[0, -t[2], t[1]], [t[2], 0, -t[0]], [-t[1], t[0], 0]])
            F = np.linalg.inv(K).T @ tx @ T[:3, :3] @ np.linalg.inv(K)
            _, i0, i1 = np.intersect1d(prev.track_ids, obs.track_ids, return_indices=True)
            h0 = np.column_stack([prev.uv_px[i0], np.ones(len(i0))])
            h1 = np.column_stack([obs.uv_px[i1], np.ones(len(i1))])
            Fx0, Ftx1 = h0 @ F.T, h1 @ F
            num = np.einsum("ij,ij->i", h1, Fx0)
            errs.append(np.abs(num) / np.sqrt(Fx0[:, 0] ** 2 + Fx0[:, 1] ** 2
                                              + Ftx1[:, 0] ** 2 + Ftx1[:, 1] ** 2))
        prev = obs
    assert np.median(np.concatenate(errs)) < 1.0


# --------------------------------------------------------------------------- database
def obs_at(t: int, ids, uv=None) -> FeatureObservations:
    ids = np.asarray(ids, dtype=np.int64)
    uv = np.asarray(uv if uv is not None else np.column_stack([ids, ids + 0.5]), dtype=float)
    return FeatureObservations(t, ids, uv, uv / 100.0)


def test_database_queries():
    db = FeatureDatabase()
    db.add(obs_at(10, [1, 2, 3]))
    db.add(obs_at(20, [1, 2, 4]))
    db.add(obs_at(30, [1, 4, 5]))
    assert len(db) == 5 and db.latest_stamp_ns == 30
    tr = db.track(1)
    np.testing.assert_array_equal(tr.stamps_ns, [10, 20, 30])
    np.testing.assert_allclose(tr.uv_px, [[1, 1.5]] * 3)
    np.testing.assert_allclose(tr.xn, [[0.01, 0.015]] * 3)
    assert tr.xn.shape == (3, 2) and len(tr) == 3
    np.testing.assert_array_equal(db.live(), [1, 4, 5])
    np.testing.assert_array_equal(db.lost(), [2, 3])
    np.testing.assert_array_equal(db.lost_since(20), [2])      # 3 ended before 20
    np.testing.assert_array_equal(db.lost_since(0), [2, 3])
    np.testing.assert_array_equal(db.longer_than(1), [1, 2, 4])
    np.testing.assert_array_equal(db.longer_than(2), [1])
    assert db.last_seen_ns(2) == 20 and db.length(4) == 2 and db.length(99) == 0
    assert db.remove([2, 3, 99]) == 2
    np.testing.assert_array_equal(db.ids(), [1, 4, 5])
    assert 2 not in db and 1 in db
    with pytest.raises(KeyError):
        db.track(2)
    db.discard_before(25)
    np.testing.assert_array_equal(db.track(1).stamps_ns, [30])
    np.testing.assert_array_equal(db.ids(), [1, 4, 5])
    db.discard_before(31)
    assert len(db) == 0 and db.n_observations == 0
    with pytest.raises(ValueError, match="increase"):
        db.add(obs_at(30, [1]))
    with pytest.raises(ValueError, match="repeat"):
        db.add(obs_at(40, [1, 1]))
    db.add(obs_at(50, []))
    assert len(db.live()) == 0


def test_database_bounds_on_a_long_stream(seeded_rng):
    """A long drive (~8 min at 10 Hz, 60 live tracks, ~6 new per frame) stays bounded."""
    age = 3_000_000_000
    db = FeatureDatabase(max_tracks=400, max_age_ns=age, max_observations=30)
    live = list(range(60))
    next_id = 60
    sizes = []
    for k in range(5000):
        t = k * 100_000_000
        db.add(obs_at(t, live))
        # each track ends with probability 0.1 and is replaced
        ended = seeded_rng.random(len(live)) < 0.1
        if k % 200 == 0:
            db.remove(db.lost()[: len(db.lost()) // 2])     # a back-end consumes some
        live = [i for i, e in zip(live, ended, strict=True) if not e]
        live += list(range(next_id, next_id + 60 - len(live)))
        next_id += 60 - len(live) if len(live) < 60 else 0
        next_id = max(next_id, max(live) + 1)
        sizes.append((len(db), db.n_observations, db.nbytes()))
        if k % 25 == 0:
            oldest = min(db.track(i).stamps_ns[0] for i in db.live())
            assert oldest >= t - age
    s = np.array(sizes)
    assert s[:, 0].max() <= 400
    assert s[:, 1].max() <= 400 * 30
    assert s[-1000:, 2].max() <= 1.5 * s[1000:2000, 2].max()   # no growth in the second half
    assert all(len(db.track(i)) <= 30 for i in db.ids())


def test_database_max_tracks_evicts_finished_tracks_first():
    db = FeatureDatabase(max_tracks=5)
    db.add(obs_at(1, [0, 1, 2]))
    db.add(obs_at(2, [0, 3, 4]))
    db.add(obs_at(3, [0, 3, 5]))        # 6 tracks: 1 (unseen longest) goes
    np.testing.assert_array_equal(db.ids(), [0, 2, 3, 4, 5])
    db.add(obs_at(4, [0, 6]))           # then 2; live 0 and 6 stay
    np.testing.assert_array_equal(db.ids(), [0, 3, 4, 5, 6])


# --------------------------------------------------------------------------- SimTracker
FEATURES_CSV = """\
t_ns,landmark_id,u_px,v_px
100,7,640.25,280.5
100,9,100.0,50.75
200,7,641.5,281.0
200,12,1200.125,500.0
200,12,1.0,1.0
250,3,10,10
300,9,oops,1.0
300,7,642.0,282.0
300,8,300.0,200.0,5
"""


def test_sim_tracker_streams_the_side_file(tmp_path):
    f = tmp_path / "simulation" / "features.csv"
    f.parent.mkdir()
    f.write_text(FEATURES_CSV)
    cam = CameraModel(KAIST_LEFT)
    sim = SimTracker.for_sequence(tmp_path, cam)
    o = sim.process(100)
    np.testing.assert_array_equal(o.track_ids, [7, 9])
    np.testing.assert_array_equal(o.uv_px, [[640.25, 280.5], [100.0, 50.75]])
    np.testing.assert_allclose(o.xn, core.pixels_to_normalized(o.uv_px, KAIST_LEFT), atol=1e-12)
    assert len(sim.process(150)) == 0
    o = sim.process(200)
    np.testing.assert_array_equal(o.track_ids, [7, 12])
    assert sim.last_stats is not None and sim.last_stats.n_tracked == 0  # 150 had none
    assert sim.skips["features: repeated landmark id in one frame"] == 1
    o = sim.process(300)                    # the 250 row is passed over
    np.testing.assert_array_equal(o.track_ids, [7])
    assert sim.last_stats.n_tracked == 1 and sim.last_stats.n_lost == 1
    assert sim.skips["features: bad number"] == 1
    assert len(sim.process(400)) == 0
    assert sim.skips["features: wrong column count"] == 1
    assert sim.skipped_total() == 3
    assert any(f"{f}:8:" in m for m in sim.skip_examples["features: bad number"])
    # an earlier stamp rereads from the start
    np.testing.assert_array_equal(sim.process(100).track_ids, [7, 9])
    frames = [x.stamp_ns for x in sim.frames()]
    assert frames == [100, 200, 250, 300]
    sim.close()


def test_sim_tracker_strict_mode_and_missing_file(tmp_path):
    f = tmp_path / "features.csv"
    f.write_text(FEATURES_CSV)
    sim = SimTracker(f, CameraModel(KAIST_LEFT), strict=True)
    sim.process(100)
    with pytest.raises(DataFormatError) as e:
        sim.process(300)
    # rows of stamps never asked for are not checked for repeats: the first error is line 8
    assert e.value.file == str(f) and e.value.line == 8
    with pytest.raises(GpsvwoError, match="no simulated feature file"):
        SimTracker(tmp_path / "nope.csv", CameraModel(KAIST_LEFT))


def test_tracking_summary():
    s = TrackingSummary()
    s.add(obs_at(1, [1, 2, 3]), ms=2.0, n_inliers=0, n_candidates=0)
    s.add(obs_at(2, [1, 2, 4]), ms=4.0, n_inliers=2, n_candidates=2)
    s.add(obs_at(3, [1, 5]), ms=3.0, n_inliers=1, n_candidates=2)
    r = s.report()
    assert r.frames == 3 and r.tracks_per_frame_median == 3 and r.tracks_per_frame_min == 2
    # lengths: 1 -> 3, 2 -> 2, 3 -> 1, 4 -> 1, 5 -> 1
    assert r.track_length_median == 2.5 and r.track_length_median_all == 1
    assert r.single_observation_fraction == pytest.approx(0.6)
    assert r.track_length_median_weighted == 2   # observations: 3x len 3, 2x len 2, 3x len 1
    assert r.inlier_ratio == pytest.approx(0.75) and r.ms_per_frame_median == 3.0
    assert r.tracks_total == 5
    js = r.to_json_dict()
    assert json.loads(json.dumps(js)) == js
    assert "tracks per frame" in r.format_text()
    assert TrackingSummary().report().to_json_dict()["inlier_ratio"] is None


# --------------------------------------------------------------------------- gpsvwo track
def make_sequence(root: Path, rng: np.random.Generator, n: int = 4, with_camera: bool = True
                  ) -> Path:
    from gpsvwo.datasets.kaist_writer import KaistWriter
    from gpsvwo.types import EncoderCalibration

    cal = CameraCalibration(width=W, height=H, K=PINHOLE.K, distortion=np.zeros(5))
    img0 = texture(rng)
    with KaistWriter(root) as w:
        w.write_calibration(camera=cal if with_camera else None,
                            encoder=EncoderCalibration(4096, 0.62, 0.62, 1.52),
                            R_O_C=np.array([[0, 0, 1], [-1, 0, 0], [0, -1, 0.0]]),
                            p_O_C=np.array([1.6, 0.2, 1.5]))
        for k in range(n):
            w.add_encoder(1_000_000_000 + k * 100_000_000, 10 * k, 10 * k)
            if with_camera:
                Hm = np.array([[1, 0, 0.7 * k], [0, 1, 0.3 * k], [0, 0, 1.0]])
                w.add_image(1_000_000_000 + k * 100_000_000 + 1, warp(img0, Hm))
    return root


def parse(*argv: str) -> argparse.Namespace:
    from gpsvwo.commands.track import add_arguments

    p = argparse.ArgumentParser(prog="gpsvwo track")
    add_arguments(p)
    return p.parse_args(list(argv))


def test_track_command_writes_csv_and_json(tmp_path, seeded_rng, capsys):
    from gpsvwo.commands.track import run

    seq = make_sequence(tmp_path / "seq", seeded_rng)
    out = tmp_path / "tracks.csv"
    assert run(parse(str(seq), "--out", str(out), "--json", "--no-progress")) == 0
    js = json.loads(capsys.readouterr().out)
    assert {"frames", "tracks_per_frame_median", "track_length_median", "inlier_ratio",
            "ms_per_frame_median"} <= set(js)
    assert js["frames"] == 4 and js["tracks_per_frame_median"] >= 190
    assert js["track_length_median"] >= 3
    lines = out.read_text().splitlines()
    assert lines[0] == "t_ns,track_id,u_px,v_px"
    rows = np.array([ln.split(",") for ln in lines[1:]], dtype=float)
    assert len(rows) >= 4 * 190
    assert set(rows[:, 0].astype(np.int64)) == {1_000_000_000 + k * 100_000_000 + 1
                                                for k in range(4)}
    # refuses to overwrite, unless --force; --max-frames limits the run
    with pytest.raises(GpsvwoError, match="--force"):
        run(parse(str(seq), "--out", str(out)))
    assert run(parse(str(seq), "--out", str(out), "--force", "--max-frames", "2")) == 0
    text = capsys.readouterr().out
    assert "frames:" in text and "tracks per frame" in text
    assert len({ln.split(",")[0] for ln in out.read_text().splitlines()[1:]}) == 2
    assert not (tmp_path / "tracks.csv.partial").exists()


def test_track_command_config_and_sim_tracker(tmp_path, seeded_rng, capsys):
    from gpsvwo.commands.track import run

    seq = make_sequence(tmp_path / "seq", seeded_rng, n=2)
    cfg = tmp_path / "cfg.yaml"
    cfg.write_text("klt:\n  max_features: 50\nbackend: msckf\n")
    out = tmp_path / "t.csv"
    assert run(parse(str(seq), "--out", str(out), "--json", "--config", str(cfg))) == 0
    assert json.loads(capsys.readouterr().out)["tracks_per_frame_median"] == 50
    cfg.write_text("klt:\n  max_feature: 50\n")
    with pytest.raises(ConfigError, match="klt.max_feature"):
        run(parse(str(seq), "--out", str(tmp_path / "u.csv"), "--config", str(cfg)))

    (seq / "simulation").mkdir()
    (seq / "simulation" / "features.csv").write_text(FEATURES_CSV)
    out2 = tmp_path / "sim.csv"
    assert run(parse(str(seq), "--out", str(out2), "--tracker", "sim", "--json")) == 0
    js = json.loads(capsys.readouterr().out)
    assert js["frames"] == 4 and js["inlier_ratio"] is None
    assert out2.read_text().splitlines()[1] == "100,7,640.2500,280.5000"
    with pytest.raises(DataFormatError):
        run(parse(str(seq), "--out", str(tmp_path / "s2.csv"), "--tracker", "sim", "--strict"))


def test_track_command_needs_a_camera_calibration(tmp_path, seeded_rng):
    from gpsvwo.commands.track import run

    seq = make_sequence(tmp_path / "seq", seeded_rng, n=2, with_camera=False)
    with pytest.raises(CalibrationError, match="no camera calibration"):
        run(parse(str(seq), "--out", str(tmp_path / "t.csv")))
    assert not (tmp_path / "t.csv").exists()


@pytest.mark.parametrize("chunk_bytes", [64, 1000, 1 << 20])
def test_sim_tracker_reads_the_same_in_any_block_size(tmp_path, chunk_bytes):
    # numpy parses whole blocks; a block with a bad line is read line by line, and its skips
    # are reported when a row-by-row reader would meet them, whatever the block size
    rows = [f"{t},{k},{100.0 + k + 0.001 * t:.6f},{50.5 + k:.3f}"
            for t in range(100, 400, 10) for k in range(5)]
    rows[7] = "110,3,oops,1.0"                         # bad number inside frame 110
    rows[33] = rows[32]                                 # a repeated id in frame 160
    rows.insert(60, "# a comment")
    rows.insert(90, "160,1,2.0,3.0")                    # stamp decreases
    rows.insert(120, "")                                # a blank line
    f = tmp_path / "features.csv"
    f.write_text("t_ns,landmark_id,u_px,v_px\n" + "\n".join(rows) + "\n")
    sim = SimTracker(f, CameraModel(KAIST_LEFT), chunk_bytes=chunk_bytes)
    frames = {s: sim.process(s) for s in (110, 160, 175, 300, 390)}
    assert frames[110].track_ids.tolist() == [0, 1, 3, 4]
    assert frames[160].track_ids.tolist() == [0, 1, 2, 4]
    assert len(frames[175]) == 0
    assert frames[300].uv_px[2].tolist() == [102.3, 52.5]
    assert dict(sim.skips) == {"features: bad number": 1,
                               "features: repeated landmark id in one frame": 1,
                               "features: stamp decreases": 1}
    assert f"{f}:9:" in sim.skip_examples["features: bad number"][0]
    assert f"{f}:92:" in sim.skip_examples["features: stamp decreases"][0]
    # strict: the first bad line is met by the call that reaches it, not before
    strict = SimTracker(f, CameraModel(KAIST_LEFT), strict=True)
    strict.process(100)
    with pytest.raises(DataFormatError) as e:
        strict.process(110)
    assert e.value.line == 9
