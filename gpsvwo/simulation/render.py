"""Image renderer of the simulator: textured quads drawn exactly where the camera projects them.

Pipeline of one frame (:meth:`Renderer.render`):

1. Cull the scene's quads against the view frustum and a maximum range (vectorized) and clip
   the rest, and every texture rectangle, against the near plane and a guard band around an
   enlarged *pinhole canvas* (Sutherland–Hodgman in camera coordinates).
2. Sort the visible quads back to front: painter's algorithm with Newell's plane-side test
   (a quad wholly on the camera's side of another's plane is in front), falling back to the
   distance of the quads' nearest points.
3. Albedo layer, filled at ``supersampling``× the canvas resolution and box-filtered down.
   Each quad is a projected polygon in its base grey, then its rectangles in their greys,
   layer by layer where rectangles overlap. Rectangles of at least ``_AA_MIN_PX`` px are
   filled one by one with OpenCV's anti-aliasing, every edge inset to cancel the ~0.66 px
   by which that fill grows a polygon; smaller ones share one non-AA ``cv2.fillPoly`` call
   per grey. Corners are never resampled from a low-resolution texture: they land within
   ~0.05 px (median) of the pinhole projection.
4. Fine texture layer: a periodic pink-noise tile, mip-mapped, attached to each quad through
   the quad's plane homography (``cv2.warpPerspective`` of the visible polygon only, cut
   into depth bands of one mip level each, at half the canvas resolution) and added to the
   albedo. Lucas–Kanade gets gradients everywhere on the surfaces, and they move with them.
5. Slow global lighting (gain and offset of ``t_s``), then the lens distortion of the whole
   canvas with one ``cv2.remap`` whose maps come once per camera from
   :func:`gpsvwo.camera.pixels_to_normalized`, then optional Gaussian blur and pixel noise.

The canvas is the undistorted pinhole image with the camera's own K, its principal point
shifted so that it covers the field of view of the distorted image. A point drawn at its
pinhole position therefore appears in the output where :func:`gpsvwo.camera.project` puts
it. Caveat for users of ``project``: with KAIST's coefficients the radtan polynomial folds
back beyond the field of view (a point far outside can "project" into the image), so check
that ``pixels_to_normalized(project(p))`` returns ``p``'s normalized coordinates.

The sky (above the world horizon) and the ground below it are flat greys; only quads carry
texture, so every trackable feature lies on scene geometry. The polygon clipping, insetting
and layering helpers live in :mod:`gpsvwo.simulation.polygons`.
"""

from __future__ import annotations

import functools
import math
import multiprocessing
from collections.abc import Callable, Sequence
from concurrent.futures import FIRST_COMPLETED, Future, ProcessPoolExecutor, wait
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import cv2
import numpy as np
from numpy.typing import ArrayLike, NDArray

from gpsvwo.camera import pixels_to_normalized
from gpsvwo.datasets.kaist_writer import write_bayer_png
from gpsvwo.errors import ConfigError
from gpsvwo.geometry import check_rotation
from gpsvwo.simulation.polygons import (
    SHIFT,
    clip_polygon,
    inset,
    inset_one,
    rect_layers,
    to_fixed,
)
from gpsvwo.simulation.scene import Scene
from gpsvwo.types import CameraCalibration

F64 = NDArray[np.float64]
U8 = NDArray[np.uint8]
# one drawing layer of a quad's rectangles: ([(grey, polygons)], (polygons, greys))
_RectLayer = tuple[list[tuple[int, list[NDArray[np.int32]]]],
                   tuple[list[NDArray[np.int32]], list[int]]]

_CANVAS_MARGIN_PX = 4  # canvas pixels beyond the distorted field of view (bilinear support)
_CLIP_MARGIN_PX = 2.0  # frustum side planes this far outside the canvas
_AA_MIN_PX = 6.0  # rectangles at least this large (canvas px) are filled one by one with AA
_SMALL_GRAY_STEP = 4  # greys of smaller rectangles are quantized to group their fills
_GUARD_BAND = 0.75  # polygons within this many canvas sizes around the canvas are not clipped
_MIN_TEXTURE_PX = 48.0  # quads covering fewer texture-layer pixels get no fine texture
_BAND_OVERLAP = 0.08  # relative depth by which a mip band reaches under the next one
_TILE_SIZE = 1024  # texels of the periodic fine-texture tile (power of two)
_TILE_LEVELS = 7  # mip levels of the tile: 1024 ... 16 texels
_NEUTRAL = 128  # value of "no texture" in the texture layer
_TEXTURE_SCALE = 2  # the texture layer has 1/_TEXTURE_SCALE of the canvas resolution (1 or 2)


# --------------------------------------------------------------------------- options
@dataclass(frozen=True)
class RenderOptions:
    """How frames look: lighting, texture, optics. Validated on construction.

    Attributes:
        blur_sigma_px: sigma of a Gaussian blur of the output (defocus), px; 0 = none.
        noise_sigma: standard deviation of white Gaussian pixel noise, grey levels; 0 = none.
        lighting_amplitude: relative amplitude of the slow global gain change (0.15 = ±15 %);
            an offset of ``±50·lighting_amplitude`` grey levels varies at another rate.
        lighting_period_s: period of the gain change, s.
        sky_gray: intensity of the sky background, 0..255.
        road_gray: intensity of the ground below the horizon (world ``z`` up), 0..255.
        texture_noise: standard deviation of the fine surface texture (pink noise added to
            every quad and rectangle), grey levels; 0 = flat fills. At 16, KLT tracks the
            texture alone to ~0.08 px (median) over 30 px of motion.
        texture_texel_m: size of the finest texel of the surface texture, m.
        supersampling: the albedo layer is filled at this factor (1, 2 or 4) and box-filtered.
            Large rectangles are anti-aliased at any factor (corner error ~0.04 px median at
            2, ~0.03 px at 4); the small non-AA ones have 1/(2·factor) px steps. 4 costs about
            7 ms more per frame than 2.
        max_range_m: quads whose nearest point is farther are not drawn, m.
        near_m: near clipping plane, m.
        seed: seed of the texture tile and of the pixel noise (noise is drawn per frame from
            ``(seed, frame_index)``).
    """

    blur_sigma_px: float = 0.0
    noise_sigma: float = 0.0
    lighting_amplitude: float = 0.15
    lighting_period_s: float = 120.0
    sky_gray: float = 215.0
    road_gray: float = 95.0
    texture_noise: float = 16.0
    texture_texel_m: float = 0.03
    supersampling: int = 2
    max_range_m: float = 250.0
    near_m: float = 0.1
    seed: int = 0

    def __post_init__(self) -> None:
        def finite(name: str, lo: float, hi: float, lo_open: bool = False) -> None:
            v = getattr(self, name)
            ok = isinstance(v, int | float) and math.isfinite(v) and lo <= v <= hi
            if ok and lo_open:
                ok = v > lo
            if not ok:
                rng = f"({lo}, {hi}]" if lo_open else f"[{lo}, {hi}]"
                raise ConfigError(f"RenderOptions.{name} must be a finite number in {rng}, "
                                  f"got {v!r}")

        finite("blur_sigma_px", 0.0, 50.0)
        finite("noise_sigma", 0.0, 100.0)
        finite("lighting_amplitude", 0.0, 0.9)
        finite("lighting_period_s", 0.0, 1e9, lo_open=True)
        finite("sky_gray", 0.0, 255.0)
        finite("road_gray", 0.0, 255.0)
        finite("texture_noise", 0.0, 60.0)
        finite("texture_texel_m", 0.0, 10.0, lo_open=True)
        finite("near_m", 0.0, 100.0, lo_open=True)
        finite("max_range_m", 0.0, 1e6, lo_open=True)
        if self.max_range_m <= self.near_m:
            raise ConfigError(f"RenderOptions.max_range_m ({self.max_range_m}) must exceed "
                              f"near_m ({self.near_m})")
        if not isinstance(self.supersampling, int) or self.supersampling not in (1, 2, 4):
            raise ConfigError(f"RenderOptions.supersampling must be 1, 2 or 4, "
                              f"got {self.supersampling!r}")
        if not isinstance(self.seed, int) or isinstance(self.seed, bool) or self.seed < 0:
            raise ConfigError(f"RenderOptions.seed must be a non-negative int, got {self.seed!r}")

    def lighting(self, t_s: float) -> tuple[float, float]:
        """``(gain, offset_gray)`` of the global lighting at time ``t_s`` (s).

        ``gain = 1 + a·sin(2π t / P)`` and ``offset = 50·a·sin(2π t / (φ P) + 1)`` with
        ``a = lighting_amplitude``, ``P = lighting_period_s`` and φ the golden ratio, so gain
        and offset never repeat in step. The largest change per 0.1 s frame at the defaults
        is 0.08 % of gain.
        """
        a = self.lighting_amplitude
        if a == 0.0:
            return 1.0, 0.0
        ph = 2.0 * math.pi * (t_s / self.lighting_period_s)
        return 1.0 + a * math.sin(ph), 50.0 * a * math.sin(ph / 1.618033988749895 + 1.0)


# --------------------------------------------------------------------------- cached setup
_Maps = tuple[NDArray[Any], NDArray[Any], F64, tuple[int, int]]
_MAPS: dict[tuple[int, int, bytes, bytes], _Maps] = {}
_LEVELS: dict[tuple[int, float], tuple[U8, ...]] = {}


def _camera_key(cam: CameraCalibration) -> tuple[int, int, bytes, bytes]:
    return cam.width, cam.height, cam.K.tobytes(), cam.distortion.tobytes()


def _distortion_maps(cam: CameraCalibration) -> _Maps:
    """Remap maps from the pinhole canvas to the distorted image, the canvas K and size.

    Computed once per camera and process (about a second for 1280×560).
    """
    key = _camera_key(cam)
    maps = _MAPS.get(key)
    if maps is None:
        maps = _MAPS[key] = _compute_maps(cam)
    return maps


def _compute_maps(cam: CameraCalibration) -> _Maps:
    K = cam.K
    v, u = np.mgrid[0:cam.height, 0:cam.width]
    uv = np.stack([u.ravel(), v.ravel()], axis=1).astype(np.float64)
    xn = pixels_to_normalized(uv, cam)
    uc = K[0, 0] * xn[:, 0] + K[0, 1] * xn[:, 1] + K[0, 2]
    vc = K[1, 1] * xn[:, 1] + K[1, 2]
    ox = _CANVAS_MARGIN_PX - math.floor(float(uc.min()))
    oy = _CANVAS_MARGIN_PX - math.floor(float(vc.min()))
    cw = int(math.ceil(float(uc.max()))) + ox + _CANVAS_MARGIN_PX + 1
    ch = int(math.ceil(float(vc.max()))) + oy + _CANVAS_MARGIN_PX + 1
    cw += cw % 2  # even, so that the half-resolution texture layer upsamples exactly
    ch += ch % 2
    Kc = K.copy()
    Kc[0, 2] += ox
    Kc[1, 2] += oy
    mx = (uc + ox).reshape(cam.height, cam.width).astype(np.float32)
    my = (vc + oy).reshape(cam.height, cam.width).astype(np.float32)
    m1, m2 = cv2.convertMaps(mx, my, cv2.CV_16SC2)
    return np.asarray(m1), np.asarray(m2), Kc, (cw, ch)


def _pink_tile(seed: int) -> NDArray[np.float32]:
    """A periodic (``_TILE_SIZE``²) pink-noise tile of unit standard deviation."""
    n = _TILE_SIZE
    rng = np.random.default_rng([seed, 0x7E57])
    white = rng.standard_normal((n, n))
    f = np.fft.fftfreq(n)
    fr = np.sqrt(f[:, None] ** 2 + f[None, :] ** 2)
    fr[0, 0] = 1.0
    # amplitude 1/f (equal energy per octave), band-limited below the texel Nyquist
    gain = np.exp(-((fr / 0.3) ** 2)) / fr
    gain[0, 0] = 0.0
    tile = np.fft.ifft2(np.fft.fft2(white) * gain).real
    tile /= tile.std()
    return tile.astype(np.float32)


def _texture_levels(seed: int, texture_noise: float) -> tuple[U8, ...]:
    """Mip levels of the uint8 texture tile (128 = no change), finest first (cached)."""
    levels = _LEVELS.get((seed, texture_noise))
    if levels is None:
        levels = _LEVELS[(seed, texture_noise)] = _compute_levels(seed, texture_noise)
    return levels


def _compute_levels(seed: int, texture_noise: float) -> tuple[U8, ...]:
    t = _pink_tile(seed) * np.float32(texture_noise) + np.float32(_NEUTRAL)
    levels = [np.clip(np.rint(t), 0, 255).astype(np.uint8)]
    cur = t
    for _ in range(1, _TILE_LEVELS):
        cur = np.asarray(cv2.resize(cur, (cur.shape[1] // 2, cur.shape[0] // 2),
                                    interpolation=cv2.INTER_AREA), dtype=np.float32)
        levels.append(np.clip(np.rint(cur), 0, 255).astype(np.uint8))
    return tuple(levels)


def _pose(T: ArrayLike, name: str) -> F64:
    M = np.asarray(T, dtype=np.float64)
    if M.shape != (4, 4) or not np.all(np.isfinite(M)):
        raise ValueError(f"{name} must be a finite 4x4 pose, got shape {M.shape}")
    return M


# --------------------------------------------------------------------------- renderer
class Renderer:
    """Render grey camera frames of a :class:`Scene` seen by a calibrated camera on the vehicle.

    Args:
        scene: the textured quads.
        camera: intrinsics; the output size is ``(camera.height, camera.width)``.
        R_O_C: (3, 3) camera orientation in the vehicle frame O.
        p_O_C: (3,) camera position in O, m.
        options: look of the frames (defaults: :class:`RenderOptions`).

    The distortion maps and the texture tile are computed once per process and cached.
    """

    def __init__(self, scene: Scene, camera: CameraCalibration, R_O_C: ArrayLike,
                 p_O_C: ArrayLike, options: RenderOptions | None = None) -> None:
        self.scene = scene
        self.camera = camera
        self.options = options if options is not None else RenderOptions()
        R = check_rotation(R_O_C, "R_O_C")
        p = np.asarray(p_O_C, dtype=np.float64)
        if p.shape != (3,) or not np.all(np.isfinite(p)):
            raise ValueError(f"p_O_C must be a finite (3,) vector, got shape {p.shape}")
        self.T_O_C = np.eye(4)
        self.T_O_C[:3, :3] = R
        self.T_O_C[:3, 3] = p

        self._map1, self._map2, self._Kc, (self._cw, self._ch) = _distortion_maps(camera)
        S = self.options.supersampling
        self._S = S
        self._albedo = np.empty((self._ch * S, self._cw * S), dtype=np.uint8)
        # the fine texture may be warped at a fraction of the canvas resolution and upsampled
        ts = _TEXTURE_SCALE
        self._texture = np.empty((self._ch // ts, self._cw // ts), dtype=np.uint8)
        scale = np.array([[1 / ts, 0.0, 0.5 / ts - 0.5], [0.0, 1 / ts, 0.5 / ts - 0.5],
                          [0.0, 0.0, 1.0]])
        self._Kt = scale @ self._Kc
        self._planes = self._frustum_planes(0.0)
        # OpenCV's polygon fill works in 16.16 fixed point: keep supersampled vertices < 2^15
        guard = min(_GUARD_BAND, (30_000.0 / (S * max(self._cw, self._ch)) - 1.0) / 2.0)
        self._guard = self._frustum_planes(max(guard, 0.0))
        self._prepare_scene()
        self._rect_key_cache: dict[int, NDArray[np.int64]] = {}
        self._tex_levels: tuple[U8, ...] = ()
        if self.options.texture_noise > 0.0:
            self._tex_levels = _texture_levels(self.options.seed, float(self.options.texture_noise))

    # ----------------------------------------------------------------- setup
    @property
    def canvas_size(self) -> tuple[int, int]:
        """``(width, height)`` of the undistorted pinhole canvas, px."""
        return self._cw, self._ch

    @property
    def canvas_K(self) -> F64:
        """(3, 3) intrinsics of the pinhole canvas (the camera's K, principal point shifted)."""
        return self._Kc.copy()

    def _frustum_planes(self, guard: float) -> F64:
        """(5, 4) linear forms ``a·x + b·y + c·z + d >= 0`` of a frustum in C.

        The near plane and the four sides of the canvas widened by ``guard`` canvas sizes on
        every side. With ``guard = 0`` it culls; polygons inside the widened ("guard band")
        frustum need no clipping, because OpenCV clips them to the image itself and their
        fixed-point coordinates stay far below its 2^15 px limit.
        """
        Kc = self._Kc
        gu, gv = guard * self._cw, guard * self._ch
        lo_u, hi_u = -_CLIP_MARGIN_PX - gu, self._cw - 1 + _CLIP_MARGIN_PX + gu
        lo_v, hi_v = -_CLIP_MARGIN_PX - gv, self._ch - 1 + _CLIP_MARGIN_PX + gv
        rows = [
            np.array([0.0, 0.0, 1.0, -self.options.near_m]),
            np.append(Kc[0] - lo_u * Kc[2], 0.0),
            np.append(hi_u * Kc[2] - Kc[0], 0.0),
            np.append(Kc[1] - lo_v * Kc[2], 0.0),
            np.append(hi_v * Kc[2] - Kc[1], 0.0),
        ]
        P = np.array(rows)
        P[1:, :3] /= np.linalg.norm(P[1:, :3], axis=1, keepdims=True)
        return P

    def _prepare_scene(self) -> None:
        quads = self.scene.quads
        nq = len(quads)
        self._q_corners = np.zeros((nq, 4, 3))
        self._q_origin = np.zeros((nq, 3))
        self._q_axes = np.zeros((nq, 2, 3))
        self._q_size = np.zeros((nq, 2))
        self._q_normal = np.zeros((nq, 3))
        self._q_gray = np.zeros(nq, dtype=np.int64)
        self._q_tex_off = np.zeros((nq, 2))
        starts = np.zeros(nq + 1, dtype=np.int64)
        rect_corners: list[F64] = []
        rect_gray: list[F64] = []
        for i, q in enumerate(quads):
            self._q_corners[i] = q.corners_W()
            self._q_origin[i] = q.origin_W
            self._q_axes[i, 0] = q.axis_s_W
            self._q_axes[i, 1] = q.axis_t_W
            self._q_size[i] = (q.width_m, q.height_m)
            self._q_normal[i] = q.normal_W
            self._q_gray[i] = int(np.clip(np.rint(q.base_gray), 0, 255))
            rng = np.random.default_rng([self.options.seed, int(q.seed) % (1 << 63), i])
            self._q_tex_off[i] = rng.uniform(0.0, _TILE_SIZE, 2)
            r = np.asarray(q.rects_st, dtype=np.float64).reshape(-1, 4)
            g = np.asarray(q.rect_gray, dtype=np.float64).reshape(-1)
            if g.shape[0] != r.shape[0]:
                raise ValueError(f"quad {i}: {r.shape[0]} rectangles but {g.shape[0]} greys")
            starts[i + 1] = starts[i] + r.shape[0]
            if r.shape[0]:
                rect_corners.append(q.rect_corners_W().reshape(-1, 4, 3))
                rect_gray.append(g)
        self._rect_start = starts
        self._rect_corners = (np.concatenate(rect_corners) if rect_corners
                              else np.zeros((0, 4, 3)))
        gray = np.concatenate(rect_gray) if rect_gray else np.zeros(0)
        self._rect_gray = np.clip(np.rint(gray), 0, 255).astype(np.int64)
        self._q_center = self._q_corners.mean(axis=1)
        self._q_radius = np.linalg.norm(self._q_corners - self._q_center[:, None], axis=2).max(
            axis=1) if nq else np.zeros(0)

    # ----------------------------------------------------------------- per frame
    def camera_pose(self, T_W_O: ArrayLike) -> F64:
        """(4, 4) ``T_W_C = T_W_O · T_O_C``."""
        return _pose(T_W_O, "T_W_O") @ self.T_O_C

    def render(self, T_W_O: ArrayLike, t_s: float, frame_index: int = 0) -> U8:
        """Render the frame seen from vehicle pose ``T_W_O`` at time ``t_s``.

        Args:
            T_W_O: (4, 4) vehicle pose in the world (ENU, z up).
            t_s: time, s (drives the lighting only).
            frame_index: non-negative int seeding the pixel noise of this frame.

        Returns:
            ``(camera.height, camera.width)`` uint8 grey image, distorted like the real camera.
        """
        T_W_C = self.camera_pose(T_W_O)
        R_C_W = T_W_C[:3, :3].T
        p_C_W = -R_C_W @ T_W_C[:3, 3]
        S = self._S
        o = self.options
        albedo, texture = self._albedo, self._texture
        albedo.fill(int(round(o.sky_gray)))
        self._draw_ground(R_C_W)
        use_texture = bool(self._tex_levels)
        if use_texture:
            texture.fill(_NEUTRAL)

        vis, polys, polys_C = self._visible_quads(R_C_W, p_C_W)
        if vis.size:
            order = self._painter_order(vis, R_C_W, p_C_W)
            rect_groups = self._visible_rects(vis, order, R_C_W, p_C_W)
            for pos, k in enumerate(order):
                qi = int(vis[k])
                Xq = polys[k]
                X = S * (Xq + 0.5) - 0.5
                # quad outlines are not landmarks: the cheaper non-AA fill is enough
                cv2.fillConvexPoly(albedo, inset_one(X, False), int(self._q_gray[qi]),
                                   cv2.LINE_8, SHIFT)
                for small, (large, large_gray) in rect_groups.get(pos, ()):
                    for g, rect_polys in small:
                        cv2.fillPoly(albedo, rect_polys, g, cv2.LINE_8, SHIFT)
                    for pts, g in zip(large, large_gray, strict=True):
                        cv2.fillConvexPoly(albedo, pts, g, cv2.LINE_AA, SHIFT)
                if use_texture:
                    self._draw_texture(qi, Xq, polys_C[k], R_C_W, p_C_W)

        # box filter down to the canvas (exact 2x2 averages with INTER_AREA)
        base = albedo
        while base.shape[0] > self._ch:
            base = np.asarray(cv2.resize(base, (base.shape[1] // 2, base.shape[0] // 2),
                                         interpolation=cv2.INTER_AREA), dtype=np.uint8)
        gain, offset = o.lighting(t_s)
        if use_texture:
            tex = texture if _TEXTURE_SCALE == 1 else cv2.resize(
                texture, (self._cw, self._ch), interpolation=cv2.INTER_LINEAR)
            canvas = cv2.addWeighted(base, gain, tex, gain, offset - _NEUTRAL * gain)
        else:
            canvas = cv2.addWeighted(base, gain, base, 0.0, offset)
        img = np.asarray(cv2.remap(canvas, self._map1, self._map2, cv2.INTER_LINEAR,
                                   borderMode=cv2.BORDER_REPLICATE), dtype=np.uint8)
        if o.blur_sigma_px > 0.0:
            img = np.asarray(cv2.GaussianBlur(img, (0, 0), o.blur_sigma_px), dtype=np.uint8)
        if o.noise_sigma > 0.0:
            img = self._add_noise(img, frame_index)
        return np.asarray(img, dtype=np.uint8)

    def _add_noise(self, img: U8, frame_index: int) -> U8:
        if frame_index < 0:
            raise ValueError(f"frame_index must be >= 0, got {frame_index}")
        seq = np.random.SeedSequence([self.options.seed, 0x401CE, int(frame_index)])
        cv2.setRNGSeed(int(seq.generate_state(1, dtype=np.uint32)[0]) & 0x7FFFFFFF)
        n = np.empty(img.shape, dtype=np.float32)
        cv2.randn(n, np.zeros(1), np.full(1, float(self.options.noise_sigma)))
        return np.asarray(cv2.add(img, n, dtype=cv2.CV_8U), dtype=np.uint8)

    def _draw_ground(self, R_C_W: F64) -> None:
        """Fill the canvas below the world horizon (rays going down in W) with road grey."""
        up_C = R_C_W[:, 2]
        line = np.linalg.solve(self._Kc.T, up_C)  # up_C · K^-1 [u, v, 1]
        cw, ch = self._cw, self._ch
        rect = np.array([[-1.0, -1.0], [cw, -1.0], [cw, ch], [-1.0, ch]])
        P = np.column_stack([rect, np.zeros(4)])
        # keep line·[u, v, 1] <= 0 (the ray points down); reuse the 3-D clipper on z = 0
        L = np.array([[-line[0], -line[1], 0.0, -line[2]]])
        G = clip_polygon(P, L)
        if G.shape[0] >= 3:
            S = self._S
            X = S * (G[:, :2] + 0.5) - 0.5
            cv2.fillConvexPoly(self._albedo, inset_one(X, False),
                               int(round(self.options.road_gray)), cv2.LINE_8, SHIFT)

    def _project(self, P_C: F64) -> F64:
        """Pinhole canvas pixels of points (..., 3) in C."""
        h = P_C @ self._Kc.T
        return np.asarray(h[..., :2] / h[..., 2:3])

    def _visible_quads(self, R_C_W: F64, p_C_W: F64
                       ) -> tuple[NDArray[np.int64], list[F64], list[F64]]:
        """Quads that reach the canvas: indices, clipped canvas polygons, clipped polygons in C."""
        empty = np.zeros(0, dtype=np.int64)
        if not len(self.scene.quads):
            return empty, [], []
        o = self.options
        c_C = self._q_center @ R_C_W.T + p_C_W
        r = self._q_radius
        sd = c_C @ self._planes[:, :3].T + self._planes[:, 3]
        keep = np.all(sd >= -r[:, None], axis=1) & (np.linalg.norm(c_C, axis=1) - r
                                                    <= o.max_range_m)
        cand = np.flatnonzero(keep)
        if not cand.size:
            return empty, [], []
        # exact range test on the nearest point of each candidate
        near_d = self._nearest_distance(cand, R_C_W, p_C_W)
        cand = cand[near_d <= o.max_range_m]
        corners_C = self._q_corners[cand] @ R_C_W.T + p_C_W
        d = corners_C @ self._planes[:, :3].T + self._planes[:, 3]  # (k, 4, 5)
        out_any = np.any(np.all(d < 0.0, axis=1), axis=1)
        dg = corners_C @ self._guard[:, :3].T + self._guard[:, 3]
        inside = np.all(dg >= 0.0, axis=(1, 2))
        vis: list[int] = []
        polys: list[F64] = []
        polys_C: list[F64] = []
        for j in np.flatnonzero(~out_any):
            P = corners_C[j] if inside[j] else clip_polygon(corners_C[j], self._guard)
            if P.shape[0] < 3:
                continue
            vis.append(int(cand[j]))
            polys.append(self._project(P))
            polys_C.append(P)
        return np.asarray(vis, dtype=np.int64), polys, polys_C

    def _nearest_distance(self, idx: NDArray[np.int64], R_C_W: F64, p_C_W: F64) -> F64:
        """Distance from the camera to the nearest point of each quad in ``idx``, m."""
        p_W_C = -R_C_W.T @ p_C_W
        rel = p_W_C - self._q_origin[idx]
        s = np.clip(np.einsum("ij,ij->i", rel, self._q_axes[idx, 0]), 0.0, self._q_size[idx, 0])
        t = np.clip(np.einsum("ij,ij->i", rel, self._q_axes[idx, 1]), 0.0, self._q_size[idx, 1])
        nearest = (self._q_origin[idx] + s[:, None] * self._q_axes[idx, 0]
                   + t[:, None] * self._q_axes[idx, 1])
        return np.asarray(np.linalg.norm(nearest - p_W_C, axis=1))

    def _painter_order(self, vis: NDArray[np.int64], R_C_W: F64, p_C_W: F64) -> list[int]:
        """Drawing order (positions into ``vis``), back to front.

        Quad A is in front of quad B when all of A lies on the camera's side of B's plane
        and not conversely; otherwise the farther nearest point is drawn first.
        """
        n = vis.size
        dist = self._nearest_distance(vis, R_C_W, p_C_W)
        if n == 1:
            return [0]
        corners_C = self._q_corners[vis] @ R_C_W.T + p_C_W  # (n, 4, 3)
        normal_C = self._q_normal[vis] @ R_C_W.T  # (n, 3)
        off = np.einsum("ij,ij->i", normal_C, corners_C[:, 0])  # plane: n·x = off
        cam_side = np.where(off < 0.0, 1.0, -1.0)  # sign of n·0 - off
        # sd[a, b, k]: signed distance of corner k of a to plane b, positive on camera side
        sd = (np.einsum("akx,bx->abk", corners_C, normal_C) - off[None, :, None]) \
            * cam_side[None, :, None]
        eps = 1e-6
        front = np.all(sd >= -eps, axis=2) & np.any(sd > eps, axis=2)  # a in front of b

        def cmp(a: int, b: int) -> int:
            fa, fb = bool(front[a, b]), bool(front[b, a])
            if fa and not fb:
                return 1
            if fb and not fa:
                return -1
            if dist[a] != dist[b]:
                return -1 if dist[a] > dist[b] else 1
            return a - b

        return sorted(range(n), key=functools.cmp_to_key(cmp))

    def _rect_keys(self, qi: int) -> NDArray[np.int64]:
        """Draw-group key ``layer · 256 + grey`` of each rectangle of quad ``qi`` (cached)."""
        keys = self._rect_key_cache.get(qi)
        if keys is None:
            a, b = int(self._rect_start[qi]), int(self._rect_start[qi + 1])
            st = np.asarray(self.scene.quads[qi].rects_st, dtype=np.float64).reshape(-1, 4)
            keys = rect_layers(st) * 256 + self._rect_gray[a:b]
            self._rect_key_cache[qi] = keys
        return keys

    def _visible_rects(self, vis: NDArray[np.int64], order: Sequence[int], R_C_W: F64,
                       p_C_W: F64) -> dict[int, list[_RectLayer]]:
        """Supersampled fixed-point polygons of the visible rectangles, grouped for drawing.

        Returns, for each painter position, its layers in drawing order, each
        ``(small, large)``: ``small`` is ``[(grey, polygons), ...]`` for rectangles under
        ``_AA_MIN_PX`` (one ``cv2.fillPoly`` call per grey, quantized to ``_SMALL_GRAY_STEP``);
        ``large`` is ``(polygons, greys)``, filled one by one with anti-aliasing, which is
        about three times more precise. Rectangles of one layer never overlap.
        """
        starts, ends = self._rect_start[vis], self._rect_start[vis + 1]
        counts = ends - starts
        total = int(counts.sum())
        if total == 0:
            return {}
        pos_of = np.empty(vis.size, dtype=np.int64)
        pos_of[np.asarray(order, dtype=np.int64)] = np.arange(vis.size)
        idx = np.repeat(starts - np.cumsum(counts) + counts, counts) + np.arange(total)
        owner_pos = np.repeat(pos_of, counts)
        keys = np.concatenate([self._rect_keys(int(q)) for q, c in zip(vis, counts, strict=True)
                               if c])
        layer_all, gray_all = keys >> 8, keys & 255
        P = self._rect_corners[idx] @ R_C_W.T + p_C_W  # (m, 4, 3)
        d = P @ self._planes[:, :3].T + self._planes[:, 3]  # (m, 4, 5)
        out_any = np.any(np.all(d < 0.0, axis=1), axis=1)
        dg = P @ self._guard[:, :3].T + self._guard[:, 3]
        inside = np.all(dg >= 0.0, axis=(1, 2)) & ~out_any
        S = self._S
        small: dict[tuple[int, int], list[tuple[int, list[NDArray[np.int32]]]]] = {}
        large: dict[tuple[int, int], tuple[list[NDArray[np.int32]], list[int]]] = {}

        def runs(*cols: NDArray[np.int64]) -> list[tuple[int, int]]:
            change = np.zeros(cols[0].size - 1, dtype=bool)
            for c in cols:
                change |= np.diff(c) != 0
            cut = np.flatnonzero(change) + 1
            return list(zip(np.r_[0, cut].tolist(), np.r_[cut, cols[0].size].tolist(),
                            strict=True))

        ins = np.flatnonzero(inside)
        if ins.size:
            uv = self._project(P[ins])
            ext = np.max(uv.max(axis=1) - uv.min(axis=1), axis=1)
            is_large = ext >= _AA_MIN_PX
            X = S * (uv + 0.5) - 0.5
            sel = np.flatnonzero(~is_large)
            if sel.size:
                Xi = to_fixed(inset(X[sel], False))
                op, ly = owner_pos[ins[sel]], layer_all[ins[sel]]
                gq = np.minimum((gray_all[ins[sel]] + _SMALL_GRAY_STEP // 2) // _SMALL_GRAY_STEP
                                * _SMALL_GRAY_STEP, 255)
                srt = np.lexsort((gq, ly, op))
                op, ly, gq, Xi = op[srt], ly[srt], gq[srt], Xi[srt]
                for a, b in runs(op, ly, gq):
                    small.setdefault((int(op[a]), int(ly[a])), []).append(
                        (int(gq[a]), list(Xi[a:b])))
            sel = np.flatnonzero(is_large)
            if sel.size:
                Xi = to_fixed(inset(X[sel], True))
                op, ly, gr = owner_pos[ins[sel]], layer_all[ins[sel]], gray_all[ins[sel]]
                srt = np.lexsort((ly, op))
                op, ly, gr, Xi = op[srt], ly[srt], gr[srt], Xi[srt]
                for a, b in runs(op, ly):
                    large[(int(op[a]), int(ly[a]))] = (list(Xi[a:b]), gr[a:b].tolist())
        for j in np.flatnonzero(~inside & ~out_any).tolist():
            C = clip_polygon(P[j], self._guard)
            if C.shape[0] < 3:
                continue
            X = S * (self._project(C) + 0.5) - 0.5
            pl, gl = large.setdefault((int(owner_pos[j]), int(layer_all[j])), ([], []))
            pl.append(inset_one(X, True))
            gl.append(int(gray_all[j]))
        out: dict[int, list[_RectLayer]] = {}
        no_large: tuple[list[NDArray[np.int32]], list[int]] = ([], [])
        keys_sorted: list[tuple[int, int]] = sorted(set(small) | set(large))
        for at, layer in keys_sorted:
            out.setdefault(at, []).append((small.get((at, layer), []),
                                           large.get((at, layer), no_large)))
        return out

    def _draw_texture(self, qi: int, Xq: F64, P_C: F64, R_C_W: F64, p_C_W: F64) -> None:
        """Warp the fine texture onto quad ``qi`` (its polygon ``P_C`` in C, ``Xq`` on canvas).

        The polygon is cut into depth bands, one per mip level, so that a texel covers one
        to two texture-layer pixels wherever it is drawn (no shimmering far away, full detail
        near). Quads smaller than ``_MIN_TEXTURE_PX`` texture-layer pixels are skipped.
        """
        if abs(cv2.contourArea(Xq.astype(np.float32))) < _TEXTURE_SCALE ** 2 * _MIN_TEXTURE_PX:
            return
        A = np.column_stack([R_C_W @ self._q_axes[qi, 0], R_C_W @ self._q_axes[qi, 1],
                             R_C_W @ self._q_origin[qi] + p_C_W])  # p_C = A [s, t, 1]
        z_one = self._Kt[0, 0] * self.options.texture_texel_m  # depth of 1 px per texel
        z = P_C[:, 2]

        def level(depth: float) -> int:
            if depth <= z_one:
                return 0
            return min(int(math.ceil(math.log2(depth / z_one))), _TILE_LEVELS - 1)

        k_lo, k_hi = level(float(z.min())), level(float(z.max()))
        for k in range(k_lo, k_hi + 1):
            band = P_C
            if k_hi > k_lo:
                planes = []
                if k > k_lo:
                    planes.append((0.0, 0.0, 1.0, -z_one * 2.0 ** (k - 1)))
                if k < k_hi:  # overlap the next band, which blends its rim over this one
                    planes.append((0.0, 0.0, -1.0, z_one * 2.0 ** k * (1.0 + _BAND_OVERLAP)))
                band = clip_polygon(P_C, np.array(planes))
                if band.shape[0] < 3:
                    continue
            self._warp_band(qi, A, k, band)

    def _warp_band(self, qi: int, A: F64, level: int, P_C: F64) -> None:
        """Warp mip ``level`` of the texture into the canvas polygon of ``P_C`` (on plane A)."""
        h = P_C @ self._Kt.T
        X = h[:, :2] / h[:, 2:3]  # texture-layer pixels
        th, tw = self._texture.shape
        (xmin, ymin), (xmax, ymax) = X.min(axis=0).tolist(), X.max(axis=0).tolist()
        x0, y0 = max(int(math.floor(xmin)), 0), max(int(math.floor(ymin)), 0)
        x1, y1 = min(int(math.ceil(xmax)) + 1, tw), min(int(math.ceil(ymax)) + 1, th)
        if x1 <= x0 or y1 <= y0:
            return
        bw, bh = x1 - x0, y1 - y0
        # anti-aliased coverage of the band: no staircase where the texture ends
        mask = np.zeros((bh, bw), dtype=np.uint8)
        cv2.fillConvexPoly(mask, inset_one(X - (x0, y0), True), 255, cv2.LINE_AA, SHIFT)
        tex = self._tex_levels[level]
        n = tex.shape[0]
        texel = self.options.texture_texel_m * (1 << level)
        off = self._q_tex_off[qi] / (1 << level)
        # keep the texture coordinates of this band near [0, n): the tile is periodic
        st = (P_C[0] - A[:, 2]) @ A[:, :2]  # (s, t) of a vertex (A's columns orthonormal)
        ref = st / texel + off
        off = off - n * np.floor(ref / n)
        D = np.array([[texel, 0.0, texel * (0.5 - off[0])],
                      [0.0, texel, texel * (0.5 - off[1])],
                      [0.0, 0.0, 1.0]])
        T = np.array([[1.0, 0.0, -x0], [0.0, 1.0, -y0], [0.0, 0.0, 1.0]])
        H = T @ self._Kt @ A @ D  # texel -> ROI pixel
        warped = cv2.warpPerspective(tex, H, (bw, bh), flags=cv2.INTER_LINEAR,
                                     borderMode=cv2.BORDER_WRAP)
        roi = self._texture[y0:y1, x0:x1]
        step = cv2.multiply(cv2.subtract(warped, roi, dtype=cv2.CV_16S), mask,
                            scale=1.0 / 255.0, dtype=cv2.CV_16S)
        cv2.add(roi, step, dst=roi, dtype=cv2.CV_8U)


# --------------------------------------------------------------------------- batch rendering
_WORKER: dict[str, Any] = {}


def _worker_init(scene: Scene, camera: CameraCalibration, R_O_C: F64, p_O_C: F64,
                 options: RenderOptions, out_dir: str, maps: _Maps,
                 levels: tuple[U8, ...]) -> None:
    """Per-process setup: the scene arrives once, with the parent's precomputed tables."""
    cv2.setNumThreads(1)
    _MAPS[_camera_key(camera)] = maps
    if levels:
        _LEVELS[(options.seed, float(options.texture_noise))] = levels
    _WORKER["renderer"] = Renderer(scene, camera, R_O_C, p_O_C, options)
    _WORKER["out_dir"] = Path(out_dir)


def _render_write(renderer: Renderer, out_dir: Path, stamp_ns: int, T_W_O: F64) -> None:
    img = renderer.render(T_W_O, stamp_ns * 1e-9, frame_index=stamp_ns)
    write_bayer_png(out_dir / f"{stamp_ns}.png", img)


def _worker_chunk(chunk: list[tuple[int, F64]]) -> int:
    renderer: Renderer = _WORKER["renderer"]
    out_dir: Path = _WORKER["out_dir"]
    for stamp_ns, T in chunk:
        _render_write(renderer, out_dir, stamp_ns, T)
    return len(chunk)


def render_frames(scene: Scene, camera: CameraCalibration, R_O_C: ArrayLike, p_O_C: ArrayLike,
                  frames: Sequence[tuple[int, ArrayLike]], out_dir: Path | str, *,
                  options: RenderOptions | None = None, jobs: int = 2,
                  progress: Callable[[int], None] | None = None) -> None:
    """Render and write every frame as ``out_dir/<stamp_ns>.png`` (``bayer_bggr8``).

    Each frame is ``(stamp_ns, T_W_O)``; it is rendered at ``t_s = stamp_ns · 1e-9`` with
    ``frame_index = stamp_ns`` (so its pixel noise does not depend on how a drive is split
    into calls or processes) and written with
    :func:`gpsvwo.datasets.kaist_writer.write_bayer_png`. With ``jobs > 1`` the frames are
    rendered by that many spawned processes, each receiving the scene once through its
    initializer; the files are identical for any ``jobs``.

    Args:
        scene: the textured quads.
        camera: intrinsics.
        R_O_C: (3, 3) camera orientation in O.
        p_O_C: (3,) camera position in O, m.
        frames: ``(stamp_ns, (4, 4) T_W_O)`` pairs; stamps must be non-negative and unique.
        out_dir: folder of the PNG files (created).
        options: look of the frames.
        jobs: worker processes (1 = render in this process).
        progress: called in this process with the number of frames written so far.

    Raises:
        ValueError: bad pose, duplicate or negative stamp, ``jobs < 1``.
        gpsvwo.errors.DatasetError: a file could not be written.
    """
    if jobs < 1:
        raise ValueError(f"jobs must be >= 1, got {jobs}")
    items: list[tuple[int, F64]] = []
    for stamp, T in frames:
        s = int(stamp)
        if s < 0:
            raise ValueError(f"stamps must be non-negative, got {s}")
        items.append((s, _pose(T, "T_W_O")))
    if len({s for s, _ in items}) != len(items):
        raise ValueError("frame stamps must be unique")
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    R = check_rotation(R_O_C, "R_O_C")
    p = np.asarray(p_O_C, dtype=np.float64)
    if not items:
        return
    if jobs == 1 or len(items) == 1:
        renderer = Renderer(scene, camera, R, p, options)
        for n, (s, T) in enumerate(items, start=1):
            _render_write(renderer, out, s, T)
            if progress is not None:
                progress(n)
        return
    opts = options if options is not None else RenderOptions()
    maps = _distortion_maps(camera)
    levels = (_texture_levels(opts.seed, float(opts.texture_noise))
              if opts.texture_noise > 0 else ())
    chunk = max(1, min(16, len(items) // (jobs * 8)))
    chunks = [items[i:i + chunk] for i in range(0, len(items), chunk)]
    ctx = multiprocessing.get_context("spawn")
    done = 0
    with ProcessPoolExecutor(max_workers=min(jobs, len(chunks)), mp_context=ctx,
                             initializer=_worker_init,
                             initargs=(scene, camera, R, p, opts, str(out), maps, levels)) as ex:
        pending: set[Future[int]] = {ex.submit(_worker_chunk, c) for c in chunks}
        try:
            while pending:
                finished, pending = wait(pending, return_when=FIRST_COMPLETED)
                for f in finished:
                    done += f.result()
                    if progress is not None:
                        progress(done)
        except BaseException:
            for f in pending:
                f.cancel()
            raise
