"""KLT tracker: grid FAST/GFTT detection, pyramidal LK with a forward-backward check, RANSAC.

The structure is OpenVINS ``TrackKLT``'s. One call per image, :meth:`KltTracker.process`,
returns the :class:`FeatureObservations` of that frame. Per frame:

1. optional CLAHE on the grey image (changing light);
2. pyramidal Lucas-Kanade from the previous frame, then back again: a track survives when both
   passes converge, ``|p_back - p_prev| < fb_threshold_px``, its window still looks alike
   (mean absolute difference <= ``max_patch_error``) and it stays ``border_px`` inside the
   image (the start of LK is predicted from the repeated camera motion);
3. RANSAC on the survivors: the fundamental matrix of undistorted pixels ``K·x_n``
   (``ransac = fundamental``) or the essential matrix of undistorted normalized coordinates
   ``x_n`` (``ransac = essential``, threshold ``ransac_threshold_px / f``);
4. when fewer than ``redetect_below · max_features`` tracks remain, new corners are detected
   only in grid cells below ``max_per_cell``, at least ``min_distance_px`` from every live
   track and from each other, strongest first and spread round-robin over the cells, and
   refined to sub-pixel precision with ``cv2.cornerSubPix`` (FAST fires about a pixel inside
   a corner; the refinement brings it to ~0.3 px of the true vertex on the rendered drives).

Bayer decoding is the reader's job (:meth:`gpsvwo.types.Image.gray`). OpenCV's Python binding
cannot pass a pyramid from ``cv2.buildOpticalFlowPyramid`` to ``cv2.calcOpticalFlowPyrLK``
(opencv/opencv#4777), so the previous frame is kept as its grey image and LK builds the
pyramids itself.
"""

from __future__ import annotations

import enum
import math
import time
from dataclasses import dataclass
from typing import Annotated, Any, ClassVar

import numpy as np
from numpy.typing import NDArray

from gpsvwo.config import Odd, Range, Section
from gpsvwo.errors import CalibrationError, DataFormatError
from gpsvwo.frontend.events import FeatureObservations
from gpsvwo.frontend.vision import motion
from gpsvwo.frontend.vision.camera import CameraModel
from gpsvwo.types import Image

F64 = NDArray[np.float64]
F32 = NDArray[np.float32]
I64 = NDArray[np.int64]


class Detector(enum.Enum):
    """Corner detector for new features."""

    FAST = "fast"
    GFTT = "gftt"


class RansacModel(enum.Enum):
    """Two-view model fitted by RANSAC to reject outlier tracks."""

    FUNDAMENTAL = "fundamental"
    ESSENTIAL = "essential"
    NONE = "none"


_Pos = Annotated[float, Range(gt=0)]
_Int0 = Annotated[int, Range(ge=0)]
_Int1 = Annotated[int, Range(ge=1)]

#: Tracks whose inverse depth a new corner borrows (the median of its nearest ones; was
#: ``klt.motion_neighbours``): enough for a median to ignore one track on another surface.
MOTION_NEIGHBOURS = 5
#: LK pyramid levels for the tracks whose start is predicted from the camera motion (was
#: ``klt.motion_pyramid_levels``): such a track starts within ~1-2 px, so the coarse levels,
#: whose windows straddle depth edges and scale change, are not needed.
MOTION_PYRAMID_LEVELS = 1
#: Below this median flow the two views carry no epipolar geometry (a stopped car) and RANSAC
#: is skipped, px (was ``klt.ransac_min_flow_px``): half the 1 px inlier threshold, where
#: every track is an inlier of any model.
RANSAC_MIN_FLOW_PX = 0.5
#: GFTT block size, px (was ``klt.gftt_block_size``): OpenCV's default 3×3 structure tensor.
GFTT_BLOCK_SIZE = 3
#: Half side of the ``cornerSubPix`` window of new corners, px (was
#: ``klt.subpixel_half_window_px``): the 9×9 window brings a new corner to about a third of a
#: pixel of the true vertex on the rendered drives; 5×5 rejected most refinements
#: (docs/frontend.md, "Why these defaults").
SUBPIXEL_HALF_WINDOW_PX = 4
#: A refined corner farther than this from the detected pixel is not a corner (an edge lets
#: the refinement slide) and keeps the detected pixel, px (was ``klt.subpixel_max_move_px``):
#: FAST fires 1-1.5 px inside a corner, so this must exceed ~1.5 px.
SUBPIXEL_MAX_MOVE_PX = 2.0
#: LK iterations per pyramid level (was ``klt.lk_max_iterations``).
LK_MAX_ITERATIONS = 20
#: LK convergence threshold, px (was ``klt.lk_epsilon_px``): a tenth of the 0.3 px
#: forward-backward threshold.
LK_EPSILON_PX = 0.03
#: LK minimum eigenvalue threshold (``minEigThreshold``; was ``klt.lk_min_eigen``): OpenCV's
#: default; a flat window fails.
LK_MIN_EIGEN = 1e-4
#: RANSAC confidence (was ``klt.ransac_confidence``).
RANSAC_CONFIDENCE = 0.999
#: RANSAC iterations (was ``klt.ransac_max_iterations``): with 96 % inliers (KITTI) the
#: 0.999 confidence needs a handful; 1000 bounds the worst frame.
RANSAC_MAX_ITERATIONS = 1000

#: Removed ``klt`` keys and why (the loader's errors).
LEGACY_KLT_REMOVED: dict[str, str] = {
    "klt.subpixel_refine": "new corners are always refined (measured: FAST corners start "
    "1.1 px from the true vertex, refined about 0.3 px; docs/frontend.md)",
    "klt.predict_motion": "the motion prediction is the behaviour (measured: KITTI tracks "
    "reaching 5 frames 43 % against 38 % with constant image velocity, "
    "tracking_length_vs_precision)",
    **{f"klt.{k}": "the second LK attempt is gone: off was measured better (its rescued tracks "
       "drift more on the rendered drives and it costs tracking time; "
       "tracking_length_vs_precision)"
       for k in ("lk_retry", "lk_retry_window_px", "lk_retry_pyramid_levels",
                 "lk_retry_min_age")},
    **{f"klt.{k}": f"it is now the constant {k.upper()} of gpsvwo.frontend.vision.klt"
       for k in ("gftt_block_size", "subpixel_half_window_px", "subpixel_max_move_px",
                 "lk_max_iterations", "lk_epsilon_px", "motion_neighbours", "lk_min_eigen",
                 "ransac_confidence", "motion_pyramid_levels", "ransac_min_flow_px",
                 "ransac_max_iterations")},
}


@dataclass(frozen=True)
class KltConfig(Section):
    """Tuning of the KLT tracker (the ``klt`` section of the run configuration).

    New corners are always refined to sub-pixel precision, the prediction of a track uses
    the camera motion, and a failed track gets no second LK attempt: the former
    ``subpixel_refine``, ``predict_motion`` and ``lk_retry`` keys, whose better values were
    measured (docs/frontend.md, "Why these defaults"; ``tracking_length_vs_precision``).

    Attributes:
        max_features: number of live tracks to keep, N.
        redetect_below: detect new corners only when fewer than ``redetect_below · N`` tracks
            are live (1.0: top up at every frame), in (0, 1].
        min_distance_px: minimum distance between a new corner and any other feature, px.
        grid_rows: rows of the detection grid.
        grid_cols: columns of the detection grid.
        max_per_cell: cap of features per grid cell (live tracks included).
        detector: ``fast`` (FAST-9 + non-max suppression) or ``gftt`` (Shi-Tomasi).
        fast_threshold: FAST intensity threshold, grey levels.
        gftt_quality: GFTT quality level, relative to the best corner of the cell.
        pyramid_levels: LK pyramid levels above the full image (``maxLevel``).
        window_px: LK window side, px (odd).
        fb_threshold_px: maximum forward-backward error, px.
        max_patch_error: maximum mean absolute grey difference between a track's LK window in
            the two frames (OpenCV's ``err``), grey levels; catches the occlusions the
            forward-backward check misses on small motions.
        border_px: tracks and new corners stay this far inside the image, px.
        ransac: ``fundamental`` (undistorted pixels), ``essential`` (normalized) or ``none``.
        ransac_threshold_px: RANSAC inlier threshold (epipolar distance), px.
        predict_flow: start LK at a predicted position: from the camera motion recovered from
            the RANSAC essential matrix (each track's inverse depth triangulated from its last
            two positions, the motion repeated: constant velocity in 3-D, since a near point's
            image motion grows as it approaches, by 10-25 % per frame on KITTI), or where that
            is not available from the track's last image motion (new tracks: the affine
            motion of the last frame's tracks).
        motion_new: new corners get the same prediction with the median inverse depth of
            their ``MOTION_NEIGHBOURS`` nearest tracks (pyramid: ``motion_new_full_pyramid``).
        motion_new_full_pyramid: new corners keep ``pyramid_levels`` (their borrowed depth
            may belong to another surface); otherwise they use ``MOTION_PYRAMID_LEVELS``.
        motion_min_life: with a camera motion, new corners are not detected where a point (at
            the median inverse depth of the nearest tracks, in 32 px blocks) would leave the
            image, ``border_px`` inside, or pass behind the camera within this many frames of
            the same motion: at 12 m/s the outer image margins are left within a few frames,
            and corners there make tracks too short to be of use (0: off).
        clahe: apply CLAHE before tracking (changing light).
        clahe_clip_limit: CLAHE clip limit.
        clahe_tiles: CLAHE tiles per image side.
    """

    SECTION: ClassVar[str] = "klt"

    max_features: _Int1 = 200
    redetect_below: Annotated[float, Range(gt=0, le=1)] = 1.0
    min_distance_px: _Pos = 15.0
    grid_rows: _Int1 = 4
    grid_cols: _Int1 = 8
    max_per_cell: _Int1 = 12
    detector: Detector = Detector.FAST
    fast_threshold: _Int1 = 15
    gftt_quality: Annotated[float, Range(gt=0, lt=1)] = 0.01
    pyramid_levels: _Int0 = 3
    window_px: Annotated[int, Range(ge=3), Odd()] = 11
    fb_threshold_px: _Pos = 0.3
    max_patch_error: _Pos = 40.0
    border_px: _Int0 = 8
    ransac: RansacModel = RansacModel.FUNDAMENTAL
    ransac_threshold_px: _Pos = 1.0
    predict_flow: bool = True
    motion_new: bool = True
    motion_min_life: _Int0 = 5
    motion_new_full_pyramid: bool = False
    clahe: bool = False
    clahe_clip_limit: _Pos = 2.0
    clahe_tiles: _Int1 = 8


@dataclass(frozen=True)
class KltStats:
    """What one :meth:`KltTracker.process` call did.

    Attributes:
        stamp_ns: image stamp, ns.
        n_tracked: tracks carried over from the previous frame (after every check).
        n_new: tracks started in this frame.
        n_lost: tracks of the previous frame that were dropped.
        n_fb_rejected: dropped by LK failure, the forward-backward or patch check, the border.
        n_ransac_rejected: dropped by RANSAC.
        inlier_ratio: RANSAC inliers / candidates (NaN when RANSAC did not run).
        ms: tracking time of the call, ms (CLAHE, LK, RANSAC, detection, undistortion).
        decode_ms: time spent obtaining the grey image (``Image.gray()``), ms.
    """

    stamp_ns: int
    n_tracked: int
    n_new: int
    n_lost: int
    n_fb_rejected: int
    n_ransac_rejected: int
    inlier_ratio: float
    ms: float
    decode_ms: float = 0.0

    @property
    def n_features(self) -> int:
        """Features in the frame's observations."""
        return self.n_tracked + self.n_new


def epipolar_inliers(uv0: NDArray[np.floating], uv1: NDArray[np.floating], camera: CameraModel,
                     config: KltConfig, *, xn0: F64 | None = None, xn1: F64 | None = None
                     ) -> NDArray[np.bool_] | None:
    """RANSAC inlier mask of matched raw pixels under the two-view epipolar model (see
    :func:`_epipolar_fit`, which also returns the essential matrix)."""
    return _epipolar_fit(uv0, uv1, camera, config, xn0=xn0, xn1=xn1)[0]


def _epipolar_fit(uv0: NDArray[np.floating], uv1: NDArray[np.floating], camera: CameraModel,
                  config: KltConfig, *, xn0: F64 | None = None, xn1: F64 | None = None
                  ) -> tuple[NDArray[np.bool_] | None, F64 | None]:
    """RANSAC inlier mask of matched raw pixels under the two-view epipolar model.

    ``fundamental``: ``F`` of the undistorted pixels ``K·x_n`` with the threshold in px;
    ``essential``: ``E`` of the undistorted normalized points ``x_n`` with the threshold
    ``ransac_threshold_px / f``.

    Args:
        uv0: (N, 2) raw pixels in the first image.
        uv1: (N, 2) raw pixels of the same points in the second image.
        camera: the camera model (undistortion).
        config: ``ransac``, ``ransac_threshold_px``.
        xn0: (N, 2) undistorted normalized coordinates of ``uv0`` when already known.
        xn1: (N, 2) the same for ``uv1``.

    Returns:
        (N,) bool inliers, or None when RANSAC cannot run: disabled, too few points (8 for F,
        5 for E), a median flow below ``RANSAC_MIN_FLOW_PX`` (no epipolar geometry), or a
        degenerate sample set; and the essential matrix of the normalized points
        (``x1^T E x0 = 0``), or None with the mask.
    """
    import cv2

    c = config
    if c.ransac is RansacModel.NONE:
        return None, None
    n_min = 8 if c.ransac is RansacModel.FUNDAMENTAL else 5
    p0 = np.asarray(uv0, dtype=np.float64).reshape(-1, 2)
    p1 = np.asarray(uv1, dtype=np.float64).reshape(-1, 2)
    if p0.shape != p1.shape:
        raise ValueError(f"uv0 {p0.shape} and uv1 {p1.shape} differ")
    if len(p0) < n_min:
        return None, None
    if float(np.median(np.linalg.norm(p1 - p0, axis=1))) < RANSAC_MIN_FLOW_PX:
        return None, None
    x0 = camera.undistort(p0) if xn0 is None else np.asarray(xn0, dtype=np.float64)
    x1 = camera.undistort(p1) if xn1 is None else np.asarray(xn1, dtype=np.float64)
    K = camera.K
    if c.ransac is RansacModel.FUNDAMENTAL:
        a0 = x0 @ K[:2, :2].T + K[:2, 2]
        a1 = x1 @ K[:2, :2].T + K[:2, 2]
        M, mask = cv2.findFundamentalMat(a0, a1, cv2.FM_RANSAC, c.ransac_threshold_px,
                                         RANSAC_CONFIDENCE, RANSAC_MAX_ITERATIONS)
    else:
        M, mask = cv2.findEssentialMat(x0, x1, np.eye(3), cv2.RANSAC, RANSAC_CONFIDENCE,
                                       c.ransac_threshold_px / camera.focal_px,
                                       RANSAC_MAX_ITERATIONS)
    if M is None or mask is None or M.shape[0] != 3:
        return None, None  # degenerate sample set: keep the tracks, the next frame retries
    E = K.T @ M[:3] @ K if c.ransac is RansacModel.FUNDAMENTAL else M[:3]
    return np.asarray(mask.ravel() != 0), np.asarray(E, dtype=np.float64)


class KltTracker:
    """Track corners across images with pyramidal Lucas-Kanade.

    Track ids are unique and increase monotonically (a new track always gets a larger id).

    Args:
        camera: the camera model (image size, undistortion).
        config: tuning (defaults when ``None``).

    Attributes:
        last_stats: :class:`KltStats` of the latest call (None before the first).
        last_lost: the ids of the tracks the latest call dropped, by reason: ``left_image``
            (LK converged, or the predicted position lies, outside the ``border_px`` margin),
            ``lk`` (LK, forward-backward or patch check failed inside the image), ``ransac``.
            Empty after ``image=None`` (every track ends there) and before the first call.
    """

    def __init__(self, camera: CameraModel, config: KltConfig | None = None) -> None:
        import cv2  # imported here: importing the front-end never pulls in OpenCV

        self._cv2 = cv2
        self.camera = camera
        self.config = config or KltConfig()
        c = self.config
        self._lk_kwargs = dict(
            winSize=(c.window_px, c.window_px), maxLevel=c.pyramid_levels,
            criteria=(cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, LK_MAX_ITERATIONS,
                      LK_EPSILON_PX),
            minEigThreshold=LK_MIN_EIGEN)
        self._lk_motion_kwargs = dict(self._lk_kwargs, maxLevel=MOTION_PYRAMID_LEVELS)
        self._fast = cv2.FastFeatureDetector.create(threshold=c.fast_threshold,
                                                    nonmaxSuppression=True)
        self._clahe = (cv2.createCLAHE(clipLimit=c.clahe_clip_limit,
                                       tileGridSize=(c.clahe_tiles, c.clahe_tiles))
                       if c.clahe else None)
        self._next_id = 0
        self._prev_img: NDArray[np.uint8] | None = None
        self._prev_uv: F32 = np.zeros((0, 2), np.float32)
        self._prev_ids: I64 = np.zeros(0, np.int64)
        self._prev_flow: F32 = np.zeros((0, 2), np.float32)
        self._prev_age: I64 = np.zeros(0, np.int64)
        self._prev_geo: NDArray[np.bool_] = np.zeros(0, bool)
        self._motion: motion.CameraMotion | None = None
        self._block_xn: F64 | None = None
        self._prev_xn: F64 = np.zeros((0, 2))
        self.last_stats: KltStats | None = None
        self.last_lost: dict[str, I64] = {k: np.zeros(0, np.int64)
                                          for k in ("left_image", "lk", "ransac")}

    # ------------------------------------------------------------------ public
    @property
    def next_id(self) -> int:
        """The id the next new track will get."""
        return self._next_id

    def reset(self) -> None:
        """Drop every live track (ids keep increasing)."""
        self._prev_img = None
        self._prev_uv = np.zeros((0, 2), np.float32)
        self._prev_ids = np.zeros(0, np.int64)
        self._prev_flow = np.zeros((0, 2), np.float32)
        self._prev_age = np.zeros(0, np.int64)
        self._prev_geo = np.zeros(0, bool)
        self._motion = None
        self._prev_xn = np.zeros((0, 2))

    def process(self, stamp_ns: int, image: Image | NDArray[np.uint8] | None
                ) -> FeatureObservations:
        """Track the live features into ``image`` and top them up with new corners.

        Args:
            stamp_ns: image stamp, ns.
            image: the frame (its :meth:`~gpsvwo.types.Image.gray` is decoded here), a grey
                ``(H, W) uint8`` array, or None (no usable image: every track ends and the
                result is empty).

        Returns:
            The observations of this frame: tracked features first, then the new ones.

        Raises:
            CalibrationError: the image size differs from the calibration's.
            DataFormatError: the image is not 8-bit grey (or its decoding failed).
        """
        t_decode = time.perf_counter()
        n_prev = len(self._prev_ids)
        if image is None:
            self.reset()
            self.last_lost = {k: np.zeros(0, np.int64) for k in ("left_image", "lk", "ransac")}
            self._set_stats(stamp_ns, 0, 0, n_prev, n_prev, 0, float("nan"), t_decode, t_decode)
            return FeatureObservations.empty(int(stamp_ns))
        gray = self._gray(image)
        t0 = time.perf_counter()
        if self._clahe is not None:
            gray = np.asarray(self._clahe.apply(gray), dtype=np.uint8)

        uv, ids, xn, flow, age, geo, n_fb, n_rs, ratio = self._track(gray)
        n_tracked = len(ids)
        new_uv = self._detect(gray, uv)
        new_ids = np.arange(self._next_id, self._next_id + len(new_uv), dtype=np.int64)
        self._next_id += len(new_uv)
        new_xn = self.camera.undistort(new_uv.astype(np.float64))
        new_flow = self._predict_new_flow(uv, flow, new_uv)
        nxt = (motion.predict_new_corners(self._motion, new_xn, self.camera,
                                          MOTION_NEIGHBOURS)
               if self.config.motion_new else None)
        new_geo = np.zeros(len(new_ids), bool)
        if nxt is not None:
            fin = np.isfinite(nxt).all(axis=1)
            new_flow[fin] = nxt[fin] - new_uv[fin]
            new_geo = np.asarray(fin & (not self.config.motion_new_full_pyramid))
        flow = np.concatenate([flow, new_flow])
        uv = np.concatenate([uv, new_uv]).astype(np.float32)
        ids = np.concatenate([ids, new_ids])
        xn = np.concatenate([xn, new_xn])

        self._prev_img = gray
        self._prev_uv = uv
        self._prev_ids = ids
        self._prev_flow = flow.astype(np.float32)
        self._prev_age = np.concatenate([age, np.zeros(len(new_ids), np.int64)])
        self._prev_geo = np.concatenate([geo, new_geo])
        self._prev_xn = xn
        obs = FeatureObservations(int(stamp_ns), ids.copy(), uv.astype(np.float64), xn.copy())
        self._set_stats(stamp_ns, n_tracked, len(new_ids), n_prev - n_tracked, n_fb, n_rs,
                        ratio, t_decode, t0)
        return obs

    # ------------------------------------------------------------------ steps
    def _set_stats(self, stamp_ns: int, n_tracked: int, n_new: int, n_lost: int, n_fb: int,
                   n_rs: int, ratio: float, t_decode: float, t0: float) -> None:
        self.last_stats = KltStats(int(stamp_ns), n_tracked, n_new, n_lost, n_fb, n_rs, ratio,
                                   (time.perf_counter() - t0) * 1e3, (t0 - t_decode) * 1e3)

    def _gray(self, image: Image | NDArray[np.uint8]) -> NDArray[np.uint8]:
        source = "array"
        if isinstance(image, Image):
            source = image.source
            arr = np.asarray(image.gray())
        else:
            arr = np.asarray(image)
        if arr.ndim != 2 or arr.dtype != np.uint8:
            raise DataFormatError(
                f"expected a grey (H, W) uint8 image, got {arr.dtype} {arr.shape}", file=source)
        h, w = arr.shape
        if (w, h) != (self.camera.width, self.camera.height):
            raise CalibrationError(
                f"{source}: image is {w}x{h} but the camera calibration says "
                f"{self.camera.width}x{self.camera.height}")
        return np.ascontiguousarray(arr)

    def _inside(self, uv: F32) -> NDArray[np.bool_]:
        return motion.inside_image(self.camera, uv, self.config.border_px)

    def _track(self, gray: NDArray[np.uint8]
               ) -> tuple[F32, I64, F64, F32, I64, NDArray[np.bool_], int, int, float]:
        """LK forward and back (and the second attempt), FB check, RANSAC.

        Returns:
            uv: (M, 2) surviving positions; ids: (M,); xn: (M, 2) their undistorted
            normalized coordinates; flow: (M, 2) their image motion, px; age: (M,) times each
            was matched; geo: (M,) whether ``flow`` is the constant-camera-velocity prediction of
            the next motion (``predict_motion``) rather than the last motion; the FB and RANSAC
            drop counts; the RANSAC inlier ratio.
        """
        p0 = self._prev_uv
        self.last_lost = {k: np.zeros(0, np.int64) for k in ("left_image", "lk", "ransac")}
        if self._prev_img is None or len(p0) == 0:
            z = np.zeros((0, 2), np.float32)
            return (z, np.zeros(0, np.int64), np.zeros((0, 2)), z, np.zeros(0, np.int64),
                    np.zeros(0, bool), 0, 0, float("nan"))
        p0c = np.ascontiguousarray(p0.reshape(-1, 1, 2))
        pred = (self._prev_flow if self.config.predict_flow
                else np.zeros_like(p0)).reshape(-1, 1, 2)
        geo = self._prev_geo
        if geo.any():
            # a track predicted from the camera motion starts close: the coarse pyramid levels
            # (whose windows straddle depth edges and scale change) are not needed
            p1 = np.empty((len(p0), 2), np.float32)
            ok = np.empty(len(p0), bool)
            lk_ok = np.empty(len(p0), bool)
            for sel, kw in ((geo, self._lk_motion_kwargs), (~geo, self._lk_kwargs)):
                if sel.any():
                    p1[sel], ok[sel], lk_ok[sel] = self._lk_fb(
                        gray, np.ascontiguousarray(p0c[sel]), np.ascontiguousarray(pred[sel]), kw)
        else:
            p1, ok, lk_ok = self._lk_fb(gray, p0c, pred, self._lk_kwargs)
        n_fb = int((~ok).sum())
        failed = np.flatnonzero(~ok)
        # a failed track left the image when LK converged outside it or its prediction lies
        # outside it
        out = ((lk_ok[failed] & ~self._inside(p1[failed]))
               | ~self._inside(p0[failed] + pred[failed, 0]))
        self.last_lost = {"left_image": self._prev_ids[failed[out]].copy(),
                          "lk": self._prev_ids[failed[~out]].copy(),
                          "ransac": np.zeros(0, np.int64)}
        idx = np.flatnonzero(ok)
        xn1 = self.camera.undistort(p1[idx].astype(np.float64))
        n_rs = 0
        ratio = float("nan")
        xn0 = self._prev_xn[idx]
        inl, E = _epipolar_fit(p0[idx], p1[idx], self.camera, self.config, xn0=xn0, xn1=xn1)
        if inl is not None:
            n_rs = int((~inl).sum())
            self.last_lost["ransac"] = self._prev_ids[idx[~inl]].copy()
            ratio = float(inl.mean()) if len(inl) else float("nan")
            idx = idx[inl]
            xn0 = xn0[inl]
            xn1 = xn1[inl]
        uv = np.ascontiguousarray(p1[idx], dtype=np.float32)
        flow = np.ascontiguousarray(p1[idx] - p0[idx], dtype=np.float32)
        geo1 = np.zeros(len(idx), bool)
        self._motion = None
        if E is not None:
            nxt, self._motion = motion.repeat_motion(E, xn0, xn1, self.camera)
            if nxt is not None:
                geo1 = np.asarray(np.isfinite(nxt).all(axis=1))
                flow[geo1] = nxt[geo1] - uv[geo1]
        return (uv, self._prev_ids[idx].copy(), xn1, flow, self._prev_age[idx] + 1, geo1, n_fb,
                n_rs, ratio)

    def _lk_fb(self, gray: NDArray[np.uint8], p0c: F32, pred: F32, lk: dict[str, Any]
               ) -> tuple[F32, NDArray[np.bool_], NDArray[np.bool_]]:
        """LK of ``p0c`` (K, 1, 2) from the previous image, then back.

        Returns:
            (K, 2) positions; (K,) passed every check; (K,) passed all but the border check.
        """
        cv2 = self._cv2
        c = self.config
        flags = cv2.OPTFLOW_USE_INITIAL_FLOW
        p1, st1, err = cv2.calcOpticalFlowPyrLK(self._prev_img, gray, p0c, p0c + pred,
                                                flags=flags, **lk)
        # the backward pass starts as far from p0 as the forward pass started from p1
        p0b, st2, _ = cv2.calcOpticalFlowPyrLK(gray, self._prev_img, p1, p1 - pred,
                                               flags=flags, **lk)
        p1 = p1.reshape(-1, 2)
        fb = np.linalg.norm(p0b.reshape(-1, 2) - p0c.reshape(-1, 2), axis=1)
        lk_ok = np.asarray((st1.ravel() == 1) & (st2.ravel() == 1) & (fb < c.fb_threshold_px)
                           & (err.ravel() <= c.max_patch_error))
        return p1, lk_ok & self._inside(p1), lk_ok

    def _predict_new_flow(self, uv: F32, flow: F32, new_uv: F32) -> F32:
        """(K, 2) image motion of new corners: the affine fit of the tracked flow at them."""
        if len(new_uv) == 0 or len(uv) < 3 or not self.config.predict_flow:
            return np.zeros((len(new_uv), 2), np.float32)
        A, _ = self._cv2.estimateAffine2D(uv, uv + flow, method=self._cv2.LMEDS)
        if A is None:
            return np.zeros((len(new_uv), 2), np.float32)
        return np.asarray(new_uv @ A[:, :2].T + A[:, 2] - new_uv, dtype=np.float32)

    def _detect(self, gray: NDArray[np.uint8], existing: F32) -> F32:
        """New corners in the cells that lack features, away from ``existing`` (K, 2)."""
        cv2 = self._cv2
        c = self.config
        need = c.max_features - len(existing)
        if need <= 0 or len(existing) > c.redetect_below * c.max_features:
            return np.zeros((0, 2), np.float32)
        h, w = gray.shape
        rows, cols = c.grid_rows, c.grid_cols
        counts = np.bincount(self._cell_of(existing, w, h), minlength=rows * cols)
        free = c.max_per_cell - counts
        if np.all(free <= 0):
            return np.zeros((0, 2), np.float32)
        # circles are drawn at rounded centres and refinement may move a corner: the margin
        # keeps the true distances >= min_distance_px
        r = int(math.ceil(c.min_distance_px + 3.0))
        mask = np.zeros((h, w), np.uint8)
        b = c.border_px
        mask[b:h - b, b:w - b] = 255
        for x, y in np.rint(existing).astype(np.int32).tolist():
            cv2.circle(mask, (x, y), r, 0, -1)
        # integer pixel y lies in cell floor(y * rows / h): cell i spans [ceil(i h / rows), ...)
        ys = -(-np.arange(rows + 1) * h // rows)
        xs = -(-np.arange(cols + 1) * w // cols)
        for cell in np.flatnonzero(free <= 0).tolist():
            i, j = divmod(cell, cols)
            mask[ys[i]:ys[i + 1], xs[j]:xs[j + 1]] = 0
        if c.motion_min_life > 0 and self._motion is not None:
            if self._block_xn is None:
                self._block_xn = motion.block_centres_xn(self.camera, (h, w))
            motion.mask_short_life(mask, self._motion, self.camera, self._block_xn,
                                   min_life=c.motion_min_life, neighbours=MOTION_NEIGHBOURS,
                                   border_px=c.border_px)
        xy, score = self._candidates(gray, mask, free, xs, ys)
        if len(xy) == 0:
            return np.zeros((0, 2), np.float32)
        # per cell, the best few (by score); then round-robin over the cells: the k-th best
        # of every cell before any (k+1)-th, ties by score
        cells = self._cell_of(xy, w, h)
        order = np.lexsort((-score, cells))
        cs = cells[order]
        rank = np.arange(len(order)) - np.searchsorted(cs, cs, side="left")
        keep = rank < 8 * free[cs]
        order, rank = order[keep], rank[keep]
        order = order[np.lexsort((-score[order], rank))]
        cand = np.rint(xy[order]).astype(np.int32)
        cand_cells = cells[order]
        taken: list[int] = []
        for k, (x, y) in enumerate(cand.tolist()):
            cell = int(cand_cells[k])
            if free[cell] <= 0 or mask[y, x] == 0:
                continue
            taken.append(int(order[k]))
            free[cell] -= 1
            cv2.circle(mask, (x, y), r, 0, -1)
            if len(taken) >= need:
                break
        new = np.ascontiguousarray(xy[taken], dtype=np.float32)
        if len(new):
            hw = SUBPIXEL_HALF_WINDOW_PX
            ref = cv2.cornerSubPix(gray, new.reshape(-1, 1, 2).copy(), (hw, hw), (-1, -1),
                                   (cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, 10, 0.03))
            ref = ref.reshape(-1, 2)
            # keep the refinement only where it stays near (a corner, not an edge)
            moved = np.linalg.norm(ref - new, axis=1) <= SUBPIXEL_MAX_MOVE_PX
            new[moved] = ref[moved]
        return new[self._inside(new)]

    def _candidates(self, gray: NDArray[np.uint8], mask: NDArray[np.uint8],
                    free: NDArray[np.int64], xs: NDArray[np.int64], ys: NDArray[np.int64]
                    ) -> tuple[F32, NDArray[np.float64]]:
        """Corners (M, 2) allowed by ``mask`` and their scores (M,), higher is better.

        FAST runs once over the image (its response is the score); GFTT runs per cell that
        has room, so a dim cell still gets its own best corners (the order is the score).
        """
        cv2 = self._cv2
        c = self.config
        if c.detector is Detector.FAST:
            kps = self._fast.detect(gray, mask)
            if not kps:
                return np.zeros((0, 2), np.float32), np.zeros(0)
            xy = np.asarray(cv2.KeyPoint_convert(kps), dtype=np.float32).reshape(-1, 2)
            return xy, np.fromiter((k.response for k in kps), np.float64, len(kps))
        out_xy: list[F32] = []
        out_score: list[NDArray[np.float64]] = []
        for cell in np.flatnonzero(free > 0).tolist():
            i, j = divmod(cell, c.grid_cols)
            y0, y1, x0, x1 = int(ys[i]), int(ys[i + 1]), int(xs[j]), int(xs[j + 1])
            roi_mask = mask[y0:y1, x0:x1]
            if not roi_mask.any():
                continue
            pts = cv2.goodFeaturesToTrack(gray[y0:y1, x0:x1], maxCorners=4 * c.max_per_cell,
                                          qualityLevel=c.gftt_quality,
                                          minDistance=c.min_distance_px, mask=roi_mask,
                                          blockSize=GFTT_BLOCK_SIZE)
            if pts is None:
                continue
            xy = pts.reshape(-1, 2).astype(np.float32) + np.array([x0, y0], np.float32)
            out_xy.append(xy)
            out_score.append(-np.arange(len(xy), dtype=np.float64))  # strongest first
        if not out_xy:
            return np.zeros((0, 2), np.float32), np.zeros(0)
        return np.concatenate(out_xy), np.concatenate(out_score)

    def _cell_of(self, uv: F32, w: int, h: int) -> NDArray[np.intp]:
        c = self.config
        if len(uv) == 0:
            return np.zeros(0, np.intp)
        i = np.clip((uv[:, 1] * c.grid_rows / h).astype(np.intp), 0, c.grid_rows - 1)
        j = np.clip((uv[:, 0] * c.grid_cols / w).astype(np.intp), 0, c.grid_cols - 1)
        return np.asarray(i * c.grid_cols + j)
