"""Tests of the simulator's image renderer: corners where the camera model projects them."""

from __future__ import annotations

import math
from pathlib import Path

import cv2
import numpy as np
import pytest

from gpsvwo.camera import in_image, pixels_to_normalized, project
from gpsvwo.datasets.kaist import decode_kaist_png
from gpsvwo.errors import ConfigError, GeometryError
from gpsvwo.geometry import project_to_so3, rot_from_ypr
from gpsvwo.simulation.render import Renderer, RenderOptions, render_frames
from gpsvwo.simulation.scene import Quad, QuadKind, Scene
from gpsvwo.types import CameraCalibration

# KAIST Complex Urban left camera and Vehicle2Stereo (docs/kaist_format.md)
KAIST_CAMERA = CameraCalibration(
    1280, 560, np.array([[816.90, 0.0, 608.51], [0.0, 811.57, 263.48], [0.0, 0.0, 1.0]]),
    np.array([-0.056143, 0.139526, -0.0012156, -0.00097281, -0.080878]))
R_O_C = project_to_so3(np.array([[-0.00680499, -0.0153215, 0.99985],
                                 [-0.999977, 0.000334627, -0.00680066],
                                 [-0.000230383, -0.999883, -0.0153234]]))
P_O_C = np.array([1.64239, 0.247401, 1.58411])
# a smaller camera with strong barrel distortion and skew
WIDE_CAMERA = CameraCalibration(
    640, 480, np.array([[420.0, 0.4, 331.0], [0.0, 425.0, 236.0], [0.0, 0.0, 1.0]]),
    np.array([-0.30, 0.10, 0.0008, -0.0005, -0.01]))

FLAT = RenderOptions(texture_noise=0.0, lighting_amplitude=0.0)
FACADE_GRAY, RECT_GRAY = 50.0, 205.0


# --------------------------------------------------------------------------- scenes
def _grid(w: float, h: float, size: float, pitch: float, margin: float = 0.3) -> np.ndarray:
    out = [(s, t, s + size, t + size)
           for s in np.arange(margin, w - margin - size + 1e-9, pitch)
           for t in np.arange(margin, h - margin - size + 1e-9, pitch)]
    return np.array(out).reshape(-1, 4)


def _quad(kind: QuadKind, origin, axis_s, axis_t, w: float, h: float, base: float,
          rects, gray: float, seed: int) -> Quad:
    r = np.asarray(rects, dtype=np.float64).reshape(-1, 4)
    return Quad(kind, np.asarray(origin, float), np.asarray(axis_s, float),
                np.asarray(axis_t, float), w, h, base, r, np.full(r.shape[0], gray), seed)


def _scene(quads: list[Quad]) -> Scene:
    pts = [q.rect_corners_W().reshape(-1, 3) for q in quads]
    owner = np.concatenate([np.full(p.shape[0], i) for i, p in enumerate(pts)]).astype(np.int64)
    L = np.concatenate(pts)
    return Scene(quads, np.arange(L.shape[0], dtype=np.int64), L, owner)


def street_scene() -> Scene:
    """A facade across the street (x = 12), two side facades, a pole and a road marking."""
    return _scene([
        _quad(QuadKind.FACADE, (12, 20, 0), (0, -1, 0), (0, 0, 1), 40.0, 10.0, FACADE_GRAY,
              _grid(40, 10, 0.6, 1.3), RECT_GRAY, 1),
        _quad(QuadKind.FACADE, (-5, 7, 0), (1, 0, 0), (0, 0, 1), 17.0, 9.0, 70.0,
              _grid(17, 9, 0.8, 1.7), 220.0, 2),
        _quad(QuadKind.FACADE, (12, -7, 0), (-1, 0, 0), (0, 0, 1), 17.0, 9.0, 60.0,
              _grid(17, 9, 0.8, 1.7), 200.0, 3),
        _quad(QuadKind.POLE, (8, 3.0, 0), (0, -1, 0), (0, 0, 1), 0.3, 5.0, 30.0,
              [(0.05, 3.0, 0.25, 3.3)], 230.0, 4),
        _quad(QuadKind.ROAD, (4, 1.5, 0), (1, 0, 0), (0, -1, 0), 6.0, 3.0, 100.0,
              [(0.5, 0.5, 2.0, 1.0), (3.0, 1.5, 5.0, 2.5)], 235.0, 5),
    ])


def plain_facade_scene() -> Scene:
    """One facade with no rectangles (texture only) at x = 10, facing the car."""
    return _scene([_quad(QuadKind.FACADE, (10, 15, -2), (0, -1, 0), (0, 0, 1), 30.0, 14.0,
                         110.0, np.zeros((0, 4)), 0.0, 7)])


def pose(x: float = 0.0, y: float = 0.0, z: float = 0.0, yaw: float = 0.0,
         pitch: float = 0.0, roll: float = 0.0) -> np.ndarray:
    T = np.eye(4)
    T[:3, :3] = rot_from_ypr(yaw, pitch, roll)
    T[:3, 3] = (x, y, z)
    return T


POSES = [pose(), pose(x=4), pose(x=3, y=1, yaw=0.25), pose(x=1, y=-1, yaw=-0.35, pitch=0.03,
         roll=0.04), pose(x=6, yaw=0.1), pose(x=8.5, yaw=0.5), pose(x=-20, y=3, yaw=0.05),
         pose(x=2, y=2, yaw=-0.6, roll=-0.05), pose(x=5, y=-2, yaw=0.7, pitch=-0.04)]


# --------------------------------------------------------------------------- measuring
def _camera(T_W_O: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    T_W_C = T_W_O @ np.block([[R_O_C, P_O_C[:, None]], [np.zeros((1, 3)), np.ones((1, 1))]])
    R_C_W = T_W_C[:3, :3].T
    return R_C_W, -R_C_W @ T_W_C[:3, 3]


def first_hit(scene: Scene, R_C_W: np.ndarray, p_C_W: np.ndarray, uv: np.ndarray,
              cam: CameraCalibration) -> np.ndarray:
    """Index of the first quad hit by the ray of each pixel (-1: none); independent ray cast."""
    xn = pixels_to_normalized(uv, cam)
    d_W = np.column_stack([xn, np.ones(len(xn))]) @ R_C_W  # R_W_C @ d_C
    c_W = -R_C_W.T @ p_C_W
    best = np.full(len(uv), np.inf)
    hit = np.full(len(uv), -1)
    for i, q in enumerate(scene.quads):
        n = q.normal_W
        den = d_W @ n
        with np.errstate(divide="ignore", invalid="ignore"):
            lam = ((q.origin_W - c_W) @ n) / den
        p = c_W + lam[:, None] * d_W - q.origin_W
        s, t = p @ q.axis_s_W, p @ q.axis_t_W
        ok = (lam > 0) & (s >= 0) & (s <= q.width_m) & (t >= 0) & (t <= q.height_m) & (lam < best)
        best[ok], hit[ok] = lam[ok], i
    return hit


def _bilinear(img: np.ndarray, pts: np.ndarray) -> np.ndarray:
    x, y = pts[..., 0], pts[..., 1]
    x0 = np.clip(np.floor(x).astype(int), 0, img.shape[1] - 2)
    y0 = np.clip(np.floor(y).astype(int), 0, img.shape[0] - 2)
    fx, fy = x - x0, y - y0
    im = img.astype(np.float64)
    return (im[y0, x0] * (1 - fx) * (1 - fy) + im[y0, x0 + 1] * fx * (1 - fy)
            + im[y0 + 1, x0] * (1 - fx) * fy + im[y0 + 1, x0 + 1] * fx * fy)


def _edge_line(img: np.ndarray, start: np.ndarray, along: np.ndarray, inward: np.ndarray,
               dists: np.ndarray) -> tuple[np.ndarray, float] | None:
    """Line (n, c: n·x = c) through the gradient centroids of profiles across an edge."""
    nrm = np.array([-along[1], along[0]])
    if nrm @ inward < 0:
        nrm = -nrm
    ts = np.arange(-4.0, 4.0 + 1e-9, 0.05)
    base = start[None] + dists[:, None] * along[None]  # (nd, 2)
    v = _bilinear(img, base[:, None, :] + ts[None, :, None] * nrm[None, None, :])  # (nd, nt)
    step = v[:, -1] - v[:, 0]
    if np.any(np.abs(step) < 40):
        return None
    w = np.clip(np.diff(v, axis=1) * np.sign(step)[:, None], 0, None)
    off = np.sum(w * 0.5 * (ts[1:] + ts[:-1]), axis=1) / np.sum(w, axis=1)
    P = base + off[:, None] * nrm[None]
    c = P.mean(axis=0)
    d = np.linalg.svd(P - c)[2][0]
    n = np.array([-d[1], d[0]])
    return n, float(n @ c)


def locate_corner(img: np.ndarray, guess: np.ndarray, dir_a: np.ndarray, dir_b: np.ndarray,
                  length_px: float) -> np.ndarray | None:
    """Intersect lines fitted to the two drawn edges that leave the corner near ``guess``.

    The guess only says where to put the intensity profiles; the edges are found from the
    pixels (centroid of the gradient along each profile, unbiased for a symmetric blur).
    """
    # profiles reach 4 px inside: start far enough from the corner not to cross the other
    # edge (and its anti-aliased rim) when the corner is acute
    cos_t = float(np.clip(dir_a @ dir_b, -1.0, 1.0))
    sin_t = math.sqrt(1.0 - cos_t * cos_t)
    start = max(3.0, (2.0 + 4.0 * max(cos_t, 0.0)) / max(sin_t, 1e-3))
    dists = np.arange(start, min(start + 9.0, 0.6 * length_px) + 1e-9, 1.0)
    if dists.size < 4:
        return None
    la = _edge_line(img, guess, dir_a, dir_b, dists)
    lb = _edge_line(img, guess, dir_b, dir_a, dists)
    if la is None or lb is None:
        return None
    A = np.array([la[0], lb[0]])
    if abs(np.linalg.det(A)) < 0.1:
        return None
    return np.asarray(np.linalg.solve(A, [la[1], lb[1]]))


def measure_corners(img: np.ndarray, scene: Scene, cam: CameraCalibration, T_W_O: np.ndarray,
                    quads: list[int], max_corners: int = 10_000
                    ) -> list[tuple[np.ndarray, np.ndarray, np.ndarray]]:
    """``(predicted, drawn, pinhole-only)`` pixels of every cleanly visible rectangle corner.

    A corner counts when it and a ring of 15 px around it see only its own quad (ray cast
    independently of the renderer), it lies in the camera's field of view (``project`` is
    invertible there) and both edges are at least 10 px long. At most ``max_corners``
    corners are measured, those nearest to the image border first.
    """
    R_C_W, p_C_W = _camera(T_W_O)
    rng = np.random.default_rng(5)
    ring = 15.0 * np.stack([np.cos(np.arange(8) * np.pi / 4), np.sin(np.arange(8) * np.pi / 4)], 1)
    X, owner = [], []
    for qi in quads:
        rc = scene.quads[qi].rect_corners_W()
        for c in range(4):  # the corner and its two neighbours along the edges
            X.append(rc[:, [c, (c + 1) % 4, (c - 1) % 4]])
            owner.append(np.full(rc.shape[0], qi))
    P = np.concatenate(X) @ R_C_W.T + p_C_W  # (n, 3, 3)
    own = np.concatenate(owner)
    n = P.shape[0]
    uv, valid, _ = project(P.reshape(-1, 3), cam)
    uv = uv.reshape(n, 3, 2)
    ok = valid.reshape(n, 3).all(axis=1)
    ok[ok] &= in_image(uv[ok, 0], cam, 18.0)
    xn = P[:, 0, :2] / P[:, 0, 2:3]
    ok[ok] &= np.abs(pixels_to_normalized(uv[ok, 0], cam) - xn[ok]).max(axis=1) < 1e-7
    la = np.linalg.norm(uv[:, 1] - uv[:, 0], axis=1)
    lb = np.linalg.norm(uv[:, 2] - uv[:, 0], axis=1)
    ok &= np.minimum(la, lb) >= 10.0
    idx = np.flatnonzero(ok)
    probe = (uv[idx, 0][:, None, :] + np.vstack([[0.0, 0.0], ring])[None]).reshape(-1, 2)
    inside = in_image(probe, cam).reshape(-1, 9).all(axis=1)
    hit = first_hit(scene, R_C_W, p_C_W, probe, cam).reshape(-1, 9)
    idx = idx[inside & np.all(hit == own[idx][:, None], axis=1)]
    b = uv[idx, 0]
    border = np.minimum.reduce([b[:, 0], cam.width - 1 - b[:, 0], b[:, 1],
                                cam.height - 1 - b[:, 1]])
    idx = idx[np.argsort(border, kind="stable")[:max_corners]]
    out = []
    for j in idx:
        guess = uv[j, 0] + rng.uniform(-1.0, 1.0, 2)
        drawn = locate_corner(img, guess, (uv[j, 1] - uv[j, 0]) / la[j],
                              (uv[j, 2] - uv[j, 0]) / lb[j], min(la[j], lb[j]))
        if drawn is not None:
            out.append((uv[j, 0], drawn, xn[j] @ cam.K[:2, :2].T + cam.K[:2, 2]))
    return out


# --------------------------------------------------------------------------- tests
def test_options_are_validated() -> None:
    for bad in ({"blur_sigma_px": -1.0}, {"noise_sigma": float("nan")},
                {"lighting_amplitude": 1.5}, {"lighting_period_s": 0.0}, {"sky_gray": 300.0},
                {"supersampling": 3}, {"seed": -1}, {"max_range_m": 0.05},
                {"texture_texel_m": 0.0}):
        with pytest.raises(ConfigError):
            RenderOptions(**bad)  # type: ignore[arg-type]
    with pytest.raises(GeometryError):
        Renderer(street_scene(), KAIST_CAMERA, np.eye(3) * 2.0, P_O_C)
    with pytest.raises(ValueError):
        Renderer(street_scene(), KAIST_CAMERA, R_O_C, np.zeros(2))
    r = Renderer(street_scene(), KAIST_CAMERA, R_O_C, P_O_C, FLAT)
    with pytest.raises(ValueError):
        r.render(np.eye(3), 0.0)


@pytest.mark.parametrize("cam", [KAIST_CAMERA, WIDE_CAMERA], ids=["kaist", "wide"])
def test_drawn_corners_are_where_the_camera_model_projects_them(cam: CameraCalibration) -> None:
    scene = street_scene()
    r = Renderer(scene, cam, R_O_C, P_O_C, FLAT)
    # the canvas covers the field of view of the distorted image
    assert r.canvas_size[0] >= cam.width and r.canvas_size[1] >= cam.height
    res = []
    for T in POSES:
        img = r.render(T, 0.0)
        assert img.shape == (cam.height, cam.width) and img.dtype == np.uint8
        res += measure_corners(img, scene, cam, T, quads=[0, 1, 2, 4])
    pred = np.array([a for a, _, _ in res])
    drawn = np.array([b for _, b, _ in res])
    pin = np.array([c for _, _, c in res])
    err = np.linalg.norm(drawn - pred, axis=1)
    border = np.minimum.reduce([pred[:, 0], cam.width - 1 - pred[:, 0], pred[:, 1],
                                cam.height - 1 - pred[:, 1]])
    assert len(res) > 300
    assert (border < 40).sum() >= 10  # corners near the border, where distortion is largest
    print(f"{cam.width}x{cam.height}: {len(err)} corners, error max {err.max():.3f} px, "
          f"median {np.median(err):.3f} px, p95 {np.percentile(err, 95):.3f} px; "
          f"{(border < 40).sum()} near the border, max {err[border < 40].max():.3f} px")
    assert err.max() < 1.0, f"max corner error {err.max():.3f} px"  # the requirement
    assert err.max() < 0.5 and np.median(err) < 0.1  # what the renderer achieves
    # the test can tell: ignoring the distortion misses the border corners by over 1 px
    assert np.linalg.norm(drawn - pin, axis=1)[border < 40].max() > 1.0


def test_corners_stay_within_a_pixel_on_textured_noisy_blurred_images() -> None:
    scene = street_scene()
    r = Renderer(scene, KAIST_CAMERA, R_O_C, P_O_C,
                 RenderOptions(texture_noise=6.0, noise_sigma=2.0, blur_sigma_px=0.7))
    res = []
    for i, T in enumerate(POSES[:5]):
        res += measure_corners(r.render(T, 30.0 * i, frame_index=i), scene, KAIST_CAMERA, T,
                               quads=[0, 1, 2])
    err = np.array([np.linalg.norm(b - a) for a, b, _ in res])
    print(f"textured: {len(err)} corners, error max {err.max():.3f} px, "
          f"median {np.median(err):.3f} px")
    assert len(err) > 150
    assert err.max() < 0.5 and np.median(err) < 0.15


def test_drawn_corner_moves_as_the_pose_predicts() -> None:
    scene = street_scene()
    r = Renderer(scene, KAIST_CAMERA, R_O_C, P_O_C, FLAT)
    A, B = pose(x=1.0), pose(x=1.8, y=0.1, yaw=0.03)  # 0.8 m forward, a small turn
    ma = {tuple(np.round(p, 6)): d for p, d, _ in measure_corners(
        r.render(A, 0.0), scene, KAIST_CAMERA, A, [0])}
    mb = measure_corners(r.render(B, 0.0), scene, KAIST_CAMERA, B, [0])
    # pair corners through their landmark: re-project B's corners into A
    R_A, p_A = _camera(A)
    R_B, p_B = _camera(B)
    L = scene.quads[0].rect_corners_W().reshape(-1, 3)
    uv_a = project(L @ R_A.T + p_A, KAIST_CAMERA)[0]
    uv_b = project(L @ R_B.T + p_B, KAIST_CAMERA)[0]
    moves = []
    for pred_b, drawn_b, _ in mb:
        j = int(np.argmin(np.linalg.norm(uv_b - pred_b, axis=1)))
        key = tuple(np.round(uv_a[j], 6))
        if key in ma:
            moves.append((uv_b[j] - uv_a[j], drawn_b - ma[key]))
    assert len(moves) > 50
    pred_move = np.array([m for m, _ in moves])
    drawn_move = np.array([d for _, d in moves])
    assert np.median(np.linalg.norm(pred_move, axis=1)) > 15.0  # the corners really moved
    assert np.abs(drawn_move - pred_move).max() < 0.5


def test_fine_texture_has_gradients_and_moves_with_the_surface() -> None:
    scene = plain_facade_scene()
    A, B = pose(), pose(y=0.3, yaw=0.01)  # sideways, ~30 px of image motion
    r = Renderer(scene, KAIST_CAMERA, R_O_C, P_O_C, RenderOptions(lighting_amplitude=0.0))
    ia, ib = r.render(A, 0.0), r.render(B, 0.1)
    flat = Renderer(scene, KAIST_CAMERA, R_O_C, P_O_C, FLAT).render(A, 0.0)
    # gradient energy on the facade (which fills the central region of the image)
    roi = (slice(60, 480), slice(100, 1180))

    def grad(im: np.ndarray) -> float:
        g = im.astype(np.float64)
        return float(np.mean(np.hypot(*np.gradient(g)[::-1])[roi]))

    assert grad(flat) < 0.05
    assert grad(ia) > 1.0
    # KLT features on the texture alone follow the plane-induced motion
    pts = cv2.goodFeaturesToTrack(ia, 300, 0.01, 12, mask=None)[:, 0, :]
    pts = pts[(pts[:, 0] > 40) & (pts[:, 0] < 1240) & (pts[:, 1] > 40) & (pts[:, 1] < 520)]
    R_a, p_a = _camera(A)
    R_b, p_b = _camera(B)
    assert np.all(first_hit(scene, R_a, p_a, pts.astype(float), KAIST_CAMERA) == 0)
    xn = pixels_to_normalized(pts.astype(float), KAIST_CAMERA)
    d_W = np.column_stack([xn, np.ones(len(xn))]) @ R_a
    c_W = -R_a.T @ p_a
    lam = (10.0 - c_W[0]) / d_W[:, 0]  # facade plane x = 10
    X_W = c_W + lam[:, None] * d_W
    pred = project(X_W @ R_b.T + p_b, KAIST_CAMERA)[0]
    tracked, status, _ = cv2.calcOpticalFlowPyrLK(
        ia, ib, pts.reshape(-1, 1, 2).astype(np.float32), None, winSize=(21, 21), maxLevel=3,
        criteria=(cv2.TERM_CRITERIA_EPS | cv2.TERM_CRITERIA_COUNT, 50, 0.001))
    ok = status[:, 0] == 1
    assert len(pts) > 100 and ok.mean() > 0.95
    e = np.linalg.norm(tracked[ok, 0, :] - pred[ok], axis=1)
    assert np.median(np.linalg.norm(pred - pts, axis=1)) > 10.0
    assert np.median(e) < 0.1 and np.percentile(e, 90) < 0.25


def test_image_size_determinism_and_occlusion() -> None:
    scene = street_scene()
    r1 = Renderer(scene, WIDE_CAMERA, R_O_C, P_O_C)
    r2 = Renderer(scene, WIDE_CAMERA, R_O_C, P_O_C)
    a, b = r1.render(pose(x=2), 3.0, 7), r2.render(pose(x=2), 3.0, 7)
    assert a.shape == (480, 640) and np.array_equal(a, b)
    # the pole (quad 3, x = 8) hides the facade behind it; facing away shows sky and road
    r = Renderer(scene, KAIST_CAMERA, R_O_C, P_O_C, FLAT)
    T = pose(x=0.0)
    R_C_W, p_C_W = _camera(T)
    pole_mid = np.array([8.0, 2.85, 2.0]) @ R_C_W.T + p_C_W
    uv = project(pole_mid[None], KAIST_CAMERA)[0][0]
    img = r.render(T, 0.0)
    assert abs(int(img[int(round(uv[1])), int(round(uv[0]))]) - 30) <= 1
    back = r.render(pose(x=0.0, yaw=np.pi), 0.0)
    o = RenderOptions()
    assert set(np.unique(back[:200]).tolist()) <= {int(o.sky_gray)}
    assert set(np.unique(back[-150:]).tolist()) <= {int(o.road_gray)}


def test_lighting_changes_slowly() -> None:
    scene = street_scene()
    o = RenderOptions(lighting_amplitude=0.15, lighting_period_s=120.0)
    r = Renderer(scene, KAIST_CAMERA, R_O_C, P_O_C, o)
    T = pose(x=2)
    i0, i1, i30 = (r.render(T, t).astype(np.float64) for t in (0.0, 0.1, 30.0))
    assert np.mean(np.abs(i1 - i0)) < 0.5  # one frame apart
    assert np.mean(np.abs(i30 - i0)) > 5.0  # a quarter period apart
    g0, _ = o.lighting(0.0)
    g30, _ = o.lighting(30.0)
    assert abs(g30 - g0) > 0.05 and max(abs(g0 - 1), abs(g30 - 1)) <= 0.15 + 1e-12
    still = Renderer(scene, KAIST_CAMERA, R_O_C, P_O_C, RenderOptions(lighting_amplitude=0.0))
    assert np.array_equal(still.render(T, 10.0), still.render(T, 77.0))


def test_blur_and_noise_options() -> None:
    scene = street_scene()
    T = pose(x=3, yaw=0.1)
    sharp = Renderer(scene, KAIST_CAMERA, R_O_C, P_O_C).render(T, 1.0, 4)
    blurred = Renderer(scene, KAIST_CAMERA, R_O_C, P_O_C,
                       RenderOptions(blur_sigma_px=1.5)).render(T, 1.0, 4)
    assert np.array_equal(blurred, cv2.GaussianBlur(sharp, (0, 0), 1.5))
    g2 = np.mean(np.diff(sharp.astype(float), axis=1) ** 2)
    assert np.mean(np.diff(blurred.astype(float), axis=1) ** 2) < 0.5 * g2
    rn = Renderer(scene, KAIST_CAMERA, R_O_C, P_O_C, RenderOptions(noise_sigma=3.0))
    n4, n4b, n5 = rn.render(T, 1.0, 4), rn.render(T, 1.0, 4), rn.render(T, 1.0, 5)
    assert np.array_equal(n4, n4b) and not np.array_equal(n4, n5)
    inner = (sharp > 12) & (sharp < 243)
    diff = n4.astype(float)[inner] - sharp.astype(float)[inner]
    assert abs(diff.mean()) < 0.1
    assert 2.8 < diff.std() < 3.2


def test_render_frames_writes_bayer_pngs_identically_for_any_jobs(tmp_path: Path) -> None:
    scene = street_scene()
    opts = RenderOptions(noise_sigma=1.0)
    t0 = 1_544_000_000_000_000_000
    frames = [(t0 + k * 100_000_000, pose(x=0.8 * k, yaw=0.02 * k)) for k in range(5)]
    seen: list[int] = []
    render_frames(scene, KAIST_CAMERA, R_O_C, P_O_C, frames, tmp_path / "j1", options=opts,
                  jobs=1, progress=seen.append)
    render_frames(scene, KAIST_CAMERA, R_O_C, P_O_C, frames, tmp_path / "j2", options=opts,
                  jobs=2)
    assert seen == [1, 2, 3, 4, 5]
    r = Renderer(scene, KAIST_CAMERA, R_O_C, P_O_C, opts)
    for stamp, T in frames:
        f1, f2 = tmp_path / "j1" / f"{stamp}.png", tmp_path / "j2" / f"{stamp}.png"
        assert f1.read_bytes() == f2.read_bytes()
        raw = cv2.imread(str(f1), cv2.IMREAD_UNCHANGED)
        assert raw.shape == (560, 1280) and raw.dtype == np.uint8
        gray = decode_kaist_png(str(f1), 1280, 560)  # cv2.COLOR_BayerRG2GRAY, as the reader
        ref = r.render(T, stamp * 1e-9, frame_index=stamp)
        assert np.array_equal(raw, ref)  # a grey image is its own mosaic
        d = np.abs(gray.astype(float) - ref.astype(float))[2:-2, 2:-2]
        assert d.mean() < 2.0 and np.percentile(d, 99) < 25.0
    with pytest.raises(ValueError):
        render_frames(scene, KAIST_CAMERA, R_O_C, P_O_C, frames[:1] * 2, tmp_path / "dup")


def test_overlapping_rectangles_keep_their_order() -> None:
    def center_gray(rects: list[tuple[float, float, float, float]], grays: list[float]) -> int:
        q = Quad(QuadKind.FACADE, np.array([10.0, 4.0, 0.0]), np.array([0.0, -1.0, 0.0]),
                 np.array([0.0, 0.0, 1.0]), 8.0, 4.0, 90.0, np.array(rects), np.array(grays), 3)
        r = Renderer(_scene([q]), KAIST_CAMERA, R_O_C, P_O_C, FLAT)
        T = pose()
        R_C_W, p_C_W = _camera(T)
        uv = project((q.point_W(4.0, 2.0))[None] @ R_C_W.T + p_C_W, KAIST_CAMERA)[0][0]
        return int(r.render(T, 0.0)[int(round(uv[1])), int(round(uv[0]))])

    frame, pane = (3.0, 1.0, 5.0, 3.0), (3.5, 1.5, 4.5, 2.5)
    assert center_gray([frame, pane, (6.0, 1.0, 7.0, 2.0)], [200.0, 60.0, 150.0]) == 60
    assert center_gray([pane, frame], [60.0, 200.0]) == 200
