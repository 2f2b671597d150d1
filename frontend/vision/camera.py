"""The front-end's camera model: a thin wrapper over the core's :mod:`gpsvwo.camera`.

The math (pinhole + radtan projection, Jacobians, undistortion) lives in the core, because
the simulator must draw exactly what the front-end predicts; this class only binds it to one
:class:`gpsvwo.types.CameraCalibration` and checks shapes at the boundary.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray

from gpsvwo import camera as core
from gpsvwo.types import CameraCalibration

F64 = NDArray[np.float64]


def _points(a: ArrayLike, dim: int, name: str) -> F64:
    arr = np.asarray(a, dtype=np.float64)
    if arr.ndim == 1 and arr.shape == (dim,):
        arr = arr[None, :]
    if arr.ndim != 2 or arr.shape[1] != dim:
        raise ValueError(f"{name} must have shape (N, {dim}), got {arr.shape}")
    return arr


class CameraModel:
    """Pinhole + radtan (plumb_bob) camera bound to one calibration.

    Args:
        calibration: the intrinsics (image size, ``K``, ``(k1, k2, p1, p2, k3)``).
    """

    def __init__(self, calibration: CameraCalibration) -> None:
        self.calibration = calibration

    @property
    def width(self) -> int:
        """Image width, px."""
        return int(self.calibration.width)

    @property
    def height(self) -> int:
        """Image height, px."""
        return int(self.calibration.height)

    @property
    def K(self) -> F64:
        """(3, 3) camera matrix, px."""
        return self.calibration.K

    @property
    def focal_px(self) -> float:
        """Mean focal length ``(fx + fy) / 2``, px (to turn pixel thresholds into normalized)."""
        return 0.5 * (self.calibration.fx + self.calibration.fy)

    def project(self, p_C: ArrayLike, min_depth_m: float = 1e-6
                ) -> tuple[F64, NDArray[np.bool_], F64]:
        """Project points in C to raw (distorted) pixels.

        Args:
            p_C: (N, 3) points in the camera frame, m (a single (3,) point is accepted).
            min_depth_m: points with ``z <= min_depth_m`` are invalid.

        Returns:
            uv: (N, 2) pixels (NaN where invalid).
            valid: (N,) in front of the camera (image bounds not checked; see :meth:`in_image`).
            H_uv_D_pC: (N, 2, 3) Jacobian of ``uv`` with respect to ``p_C``.
        """
        return core.project(_points(p_C, 3, "p_C"), self.calibration, min_depth_m)

    def normalized_to_pixels(self, xn: ArrayLike) -> tuple[F64, F64]:
        """Raw pixels of undistorted normalized points.

        Args:
            xn: (N, 2) undistorted normalized coordinates ``(X/Z, Y/Z)``.

        Returns:
            uv: (N, 2) pixels; H_uv_D_xn: (N, 2, 2) Jacobian.
        """
        return core.normalized_to_pixels(_points(xn, 2, "xn"), self.calibration)

    def undistort(self, uv: ArrayLike) -> F64:
        """Undistorted normalized coordinates of raw pixels.

        Args:
            uv: (N, 2) raw (distorted) pixels, px.

        Returns:
            (N, 2) undistorted normalized coordinates ``(X/Z, Y/Z)``.
        """
        pts = _points(uv, 2, "uv")
        if pts.shape[0] == 0:
            return np.zeros((0, 2))
        return core.pixels_to_normalized(pts, self.calibration)

    def in_image(self, uv: ArrayLike, margin_px: float = 0.0) -> NDArray[np.bool_]:
        """(N,) whether pixels ``uv`` (N, 2) lie inside the image, ``margin_px`` from the border."""
        pts = _points(uv, 2, "uv")
        if pts.shape[0] == 0:
            return np.zeros(0, dtype=bool)
        return core.in_image(pts, self.calibration, margin_px)
