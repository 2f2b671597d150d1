"""Pinhole + radtan (plumb_bob) camera model: projection with Jacobians, and undistortion.

Shared by the simulator (which must draw exactly what the model predicts) and the front-end.
Distortion acts on normalized coordinates ``x_n = (X/Z, Y/Z)``:

    r² = x² + y²,  radial = 1 + k1 r² + k2 r⁴ + k3 r⁶
    x_d = x·radial + 2 p1 x y + p2 (r² + 2x²)
    y_d = y·radial + p1 (r² + 2y²) + 2 p2 x y
    u = fx x_d + s y_d + cx,  v = fy y_d + cy          (OpenCV's / ROS plumb_bob model)
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray

from gpsvwo.types import CameraCalibration

F64 = NDArray[np.float64]


def _coeffs(D: ArrayLike) -> tuple[float, float, float, float, float]:
    d = np.zeros(5)
    dd = np.asarray(D, dtype=np.float64).ravel()
    d[: min(5, dd.size)] = dd[:5]
    return float(d[0]), float(d[1]), float(d[2]), float(d[3]), float(d[4])


def distort(xn: ArrayLike, D: ArrayLike) -> tuple[F64, F64]:
    """Apply radtan distortion to normalized points.

    Args:
        xn: (N, 2) undistorted normalized coordinates.
        D: (5,) ``(k1, k2, p1, p2, k3)``.

    Returns:
        xd: (N, 2) distorted normalized coordinates.
        H_xd_D_xn: (N, 2, 2) Jacobian of ``xd`` with respect to ``xn``.
    """
    k1, k2, p1, p2, k3 = _coeffs(D)
    p = np.atleast_2d(np.asarray(xn, dtype=np.float64))
    x, y = p[:, 0], p[:, 1]
    r2 = x * x + y * y
    radial = 1.0 + r2 * (k1 + r2 * (k2 + r2 * k3))
    xd = x * radial + 2 * p1 * x * y + p2 * (r2 + 2 * x * x)
    yd = y * radial + p1 * (r2 + 2 * y * y) + 2 * p2 * x * y
    drad_dr2 = k1 + r2 * (2 * k2 + 3 * k3 * r2)
    J = np.empty((p.shape[0], 2, 2))
    J[:, 0, 0] = radial + 2 * x * x * drad_dr2 + 2 * p1 * y + 6 * p2 * x
    J[:, 0, 1] = 2 * x * y * drad_dr2 + 2 * p1 * x + 2 * p2 * y
    J[:, 1, 0] = 2 * x * y * drad_dr2 + 2 * p1 * x + 2 * p2 * y
    J[:, 1, 1] = radial + 2 * y * y * drad_dr2 + 6 * p1 * y + 2 * p2 * x
    return np.stack([xd, yd], axis=1), J


def undistort(xd: ArrayLike, D: ArrayLike, iterations: int = 20) -> F64:
    """Invert :func:`distort` by Gauss-Newton iterations (exact to ~1e-12 inside the image).

    Args:
        xd: (N, 2) distorted normalized coordinates.
        D: (5,) radtan coefficients.
        iterations: Gauss-Newton steps.

    Returns:
        (N, 2) undistorted normalized coordinates.
    """
    target = np.atleast_2d(np.asarray(xd, dtype=np.float64))
    x = target.copy()
    for _ in range(iterations):
        f, J = distort(x, D)
        r = f - target
        step = np.linalg.solve(J, r[:, :, None])[:, :, 0]
        x -= step
        if float(np.max(np.abs(step), initial=0.0)) < 1e-14:
            break
    return x


def pixels_to_normalized(uv: ArrayLike, cam: CameraCalibration) -> F64:
    """Undistorted normalized coordinates of raw pixels.

    Args:
        uv: (N, 2) raw (distorted) pixel coordinates, px.
        cam: intrinsics.

    Returns:
        (N, 2) undistorted normalized coordinates ``(X/Z, Y/Z)``.
    """
    px = np.atleast_2d(np.asarray(uv, dtype=np.float64))
    K = cam.K
    yd = (px[:, 1] - K[1, 2]) / K[1, 1]
    xd = (px[:, 0] - K[0, 2] - K[0, 1] * yd) / K[0, 0]
    return undistort(np.stack([xd, yd], axis=1), cam.distortion)


def normalized_to_pixels(xn: ArrayLike, cam: CameraCalibration) -> tuple[F64, F64]:
    """Raw pixels of undistorted normalized points.

    Returns:
        uv: (N, 2) pixels.
        H_uv_D_xn: (N, 2, 2) Jacobian.
    """
    xd, J = distort(xn, cam.distortion)
    K = cam.K
    A = K[:2, :2]
    uv = xd @ A.T + K[:2, 2]
    return uv, np.einsum("ij,njk->nik", A, J)


def project(p_C: ArrayLike, cam: CameraCalibration, min_depth_m: float = 1e-6
            ) -> tuple[F64, NDArray[np.bool_], F64]:
    """Project points in the camera frame to raw pixels.

    Args:
        p_C: (N, 3) points in C (z forward), m.
        cam: intrinsics.
        min_depth_m: points with ``z <= min_depth_m`` are flagged invalid.

    Returns:
        uv: (N, 2) pixels (NaN where invalid).
        valid: (N,) in front of the camera (image bounds are not checked).
        H_uv_D_pC: (N, 2, 3) Jacobian of ``uv`` with respect to ``p_C``.
    """
    P = np.atleast_2d(np.asarray(p_C, dtype=np.float64))
    z = P[:, 2]
    valid = z > min_depth_m
    zs = np.where(valid, z, 1.0)
    xn = P[:, :2] / zs[:, None]
    uv, H_uv_D_xn = normalized_to_pixels(xn, cam)
    H_xn_D_p = np.zeros((P.shape[0], 2, 3))
    H_xn_D_p[:, 0, 0] = 1.0 / zs
    H_xn_D_p[:, 1, 1] = 1.0 / zs
    H_xn_D_p[:, 0, 2] = -P[:, 0] / zs**2
    H_xn_D_p[:, 1, 2] = -P[:, 1] / zs**2
    H = np.einsum("nij,njk->nik", H_uv_D_xn, H_xn_D_p)
    uv[~valid] = np.nan
    return uv, valid, H


def in_image(uv: ArrayLike, cam: CameraCalibration, margin_px: float = 0.0) -> NDArray[np.bool_]:
    """(N,) whether pixels lie inside the image, at least ``margin_px`` from the border."""
    p = np.atleast_2d(np.asarray(uv, dtype=np.float64))
    with np.errstate(invalid="ignore"):
        return np.asarray(
            (p[:, 0] >= margin_px) & (p[:, 0] <= cam.width - 1 - margin_px)
            & (p[:, 1] >= margin_px) & (p[:, 1] <= cam.height - 1 - margin_px))
