"""The repeated camera motion behind the KLT tracker's predictions (``predict_motion``).

From the essential matrix of the last two frames the tracker recovers the camera motion
``x1 ~ R x0 + rho t`` (``|t| = 1``) and each track's inverse depth ``rho``, in units of the
translation. If the camera repeats that motion (constant velocity in 3-D, not in the image:
a near point's image motion grows as it approaches), a track's next position is
``x2 ~ R x1 + rho' t``; a new corner takes the median inverse depth of its nearest tracks,
and a block of the image whose points would leave the image within a few frames gets no new
corners (``motion_min_life``). :class:`~gpsvwo.frontend.vision.klt.KltTracker` calls these
functions; they are pure (given the camera) and tested on their own.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from gpsvwo.frontend.vision.camera import CameraModel

F64 = NDArray[np.float64]
F32 = NDArray[np.float32]

__all__ = [
    "CameraMotion",
    "block_centres_xn",
    "inside_image",
    "mask_short_life",
    "neighbour_rho",
    "pixels_in_front",
    "predict_new_corners",
    "repeat_motion",
]


@dataclass(frozen=True, eq=False)
class CameraMotion:
    """The camera motion between the last two frames and the depths of the tracks.

    Attributes:
        R: (3, 3) rotation of the motion (``x1 ~ R x0 + rho t``).
        t: (3,) its translation, unit length.
        xn: (K, 2) the tracks in the current frame, undistorted normalized coordinates.
        rho: (K,) their inverse depths in the current frame, in units of ``|t|``.
    """

    R: F64
    t: F64
    xn: F64
    rho: F64


def pixels_in_front(camera: CameraModel, X: F64, front: NDArray[np.bool_]) -> F64:
    """(K, 2) raw pixels of the camera-frame points ``X`` (K, 3); NaN where not ``front``."""
    out = np.full((len(X), 2), np.nan)
    if front.any():
        out[front] = camera.normalized_to_pixels(X[front, :2] / X[front, 2:3])[0]
    return out


def inside_image(camera: CameraModel, uv: F32, border_px: int) -> NDArray[np.bool_]:
    """(K,) finite pixels ``uv`` (K, 2) at least ``border_px`` inside the image."""
    b = border_px
    h, w = camera.height, camera.width
    with np.errstate(invalid="ignore"):
        return np.asarray(
            np.isfinite(uv).all(axis=1)
            & (uv[:, 0] >= b)
            & (uv[:, 0] <= w - 1 - b)
            & (uv[:, 1] >= b)
            & (uv[:, 1] <= h - 1 - b)
        )


def repeat_motion(
    E: F64, xn0: F64, xn1: F64, camera: CameraModel
) -> tuple[F32 | None, CameraMotion | None]:
    """Where the tracks ``xn0 -> xn1`` will be in the next frame if the camera repeats its
    motion.

    ``R, t`` (unit ``|t|``) from ``E`` (``cv2.recoverPose``); each track's inverse depth
    ``rho`` in the previous frame from ``x1 ~ R x0 + rho t`` (least squares); the prediction
    is ``x2 ~ R (R x0 + rho t) + rho t``.

    Args:
        E: (3, 3) essential matrix of the two frames.
        xn0: (M, 2) the tracks in the previous frame (undistorted normalized, RANSAC inliers
            of ``E``).
        xn1: (M, 2) the same tracks in the current frame.
        camera: the camera model (for the pixels).

    Returns:
        (M, 2) raw pixels of the prediction (NaN where unknown) and the motion with the
        inverse depths in the current frame of the tracks in front of the camera; ``(None,
        None)`` when the motion cannot be recovered (fewer than 8 tracks, or fewer than half
        of them in front of both cameras).
    """
    import cv2

    n = len(xn0)
    if n < 8:
        return None, None
    h0 = np.column_stack([xn0, np.ones(n)])
    h1 = np.column_stack([xn1, np.ones(n)])
    n_good, R, t, _ = cv2.recoverPose(E, xn0.reshape(-1, 1, 2), xn1.reshape(-1, 1, 2), np.eye(3))
    if n_good < 0.5 * n:
        return None, None
    t = t.ravel()
    y = h0 @ R.T  # R x0
    a = np.cross(h1, y)
    b = np.cross(h1, t)
    bb = np.einsum("ij,ij->i", b, b)
    with np.errstate(invalid="ignore", divide="ignore"):
        rho = -np.einsum("ij,ij->i", a, b) / bb
    # near the epipole rho is ill-conditioned but barely moves the point; behind the camera
    # or closer than two baselines is noise
    rho = np.clip(np.nan_to_num(rho, nan=0.0), 0.0, 0.5)
    X1 = y + rho[:, None] * t
    X2 = X1 @ R.T + rho[:, None] * t
    front = (X1[:, 2] > 1e-6) & (X2[:, 2] > 1e-6)
    out = pixels_in_front(camera, X2, front)
    # inverse depth in the current frame, for new corners near these tracks
    motion = CameraMotion(
        np.asarray(R, np.float64), np.asarray(t, np.float64), xn1[front], rho[front] / X1[front, 2]
    )
    return out.astype(np.float32), motion


def neighbour_rho(q: F64, motion: CameraMotion, neighbours: int) -> F64:
    """(K,) median inverse depth of the ``neighbours`` tracks of ``motion`` nearest to each of
    the points ``q`` (K, 2)."""
    from scipy.spatial import cKDTree

    xn, rho = motion.xn, motion.rho
    k = min(neighbours, len(xn))
    if k == 1:
        return np.asarray(rho[cKDTree(xn).query(q, k=1)[1]])
    return np.asarray(np.median(rho[cKDTree(xn).query(q, k=k)[1]], axis=1))


def predict_new_corners(
    motion: CameraMotion | None, new_xn: F64, camera: CameraModel, neighbours: int
) -> F32 | None:
    """(K, 2) raw pixels of new corners (undistorted normalized ``new_xn``) in the next frame
    under the repeated camera motion, with the median inverse depth of their nearest
    tracks; None without a motion (or with fewer than 8 tracks)."""
    if motion is None or len(motion.xn) < 8 or len(new_xn) == 0:
        return None
    r = neighbour_rho(new_xn, motion, neighbours)
    X = np.column_stack([new_xn, np.ones(len(new_xn))]) @ motion.R.T + r[:, None] * motion.t
    return pixels_in_front(camera, X, X[:, 2] > 1e-6).astype(np.float32)


def block_centres_xn(camera: CameraModel, shape: tuple[int, int], block: int = 32) -> F64:
    """(B, 2) undistorted normalized centres of the ``block``-pixel blocks of an image of
    ``shape`` (rows first; the last block of a row or column is clipped to the image)."""
    h, w = shape
    nby, nbx = -(-h // block), -(-w // block)
    by, bx = np.mgrid[0:nby, 0:nbx]
    uv = np.column_stack(
        [
            np.minimum((bx.ravel() + 0.5) * block, w - 1),
            np.minimum((by.ravel() + 0.5) * block, h - 1),
        ]
    )
    return camera.undistort(uv)


def mask_short_life(
    mask: NDArray[np.uint8],
    motion: CameraMotion,
    camera: CameraModel,
    block_xn: F64,
    *,
    min_life: int,
    neighbours: int,
    border_px: int,
    block: int = 32,
) -> None:
    """Clear the blocks of ``mask`` whose centre, at the median inverse depth of its nearest
    tracks, would leave the image within ``min_life`` frames of repeated motion.

    Args:
        mask: (H, W) detection mask (255 open, 0 closed), changed in place.
        motion: the camera motion; nothing is masked with fewer than 8 tracks.
        camera: the camera model.
        block_xn: :func:`block_centres_xn` of the mask's shape and ``block``.
        min_life: frames a new corner should stay in the image.
        neighbours: tracks whose median inverse depth a block takes.
        border_px: the margin a point must keep from the image edge.
        block: block size, px.
    """
    import cv2

    if len(motion.xn) < 8:
        return
    h, w = mask.shape
    nby, nbx = -(-h // block), -(-w // block)
    # only the blocks where a corner may still be detected
    padded = cv2.copyMakeBorder(
        mask, 0, nby * block - h, 0, nbx * block - w, cv2.BORDER_CONSTANT, value=0
    )
    # exact block means (integer factor): > 0 where any pixel is open
    open_ = np.asarray(cv2.resize(padded, (nbx, nby), interpolation=cv2.INTER_AREA)).ravel() > 0
    if not open_.any():
        return
    bxn = block_xn[open_]
    r = neighbour_rho(bxn, motion, neighbours)
    X = np.column_stack([bxn, np.ones(len(bxn))])
    front = np.ones(len(X), bool)
    for _ in range(min_life):
        X = X @ motion.R.T + r[:, None] * motion.t
        front &= X[:, 2] > 1e-6
    # the image motion of a forward drive only expands: checking the last frame suffices
    p = pixels_in_front(camera, X, front)
    alive = np.full(nby * nbx, 255, np.uint8)
    alive[np.flatnonzero(open_)] = 255 * inside_image(camera, p.astype(np.float32), border_px)
    keep = cv2.resize(
        alive.reshape(nby, nbx), (nbx * block, nby * block), interpolation=cv2.INTER_NEAREST
    )
    cv2.bitwise_and(mask, np.ascontiguousarray(keep[:h, :w]), dst=mask)
