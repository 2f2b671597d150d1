"""Helpers for the tracking benchmarks: the KITTI excerpt in ../shared/data and Sampson errors."""

from __future__ import annotations

from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from gpsvwo.types import CameraCalibration

REPO = Path(__file__).resolve().parents[2]
KITTI = REPO.parent / "shared" / "data" / "kitti_odometry_seq1"
RESULTS = REPO / "benchmarks" / "results"


def kitti_frames(root: Path = KITTI) -> list[Path]:
    """The excerpt's PNGs in order."""
    return sorted((root / "image_l").glob("*.png"))


def kitti_camera(root: Path = KITTI, width: int = 1226, height: int = 370) -> CameraCalibration:
    """P0 of calib.txt as a distortion-free pinhole camera."""
    P0 = np.array(next(iter((root / "calib.txt").read_text().splitlines())).split()[-12:],
                  dtype=float).reshape(3, 4)
    return CameraCalibration(width=width, height=height, K=P0[:, :3], distortion=np.zeros(5))


def kitti_poses(root: Path = KITTI) -> NDArray[np.float64]:
    """(N, 4, 4) camera-to-world poses ``T_W_Ck``."""
    rows = np.loadtxt(root / "poses.txt").reshape(-1, 3, 4)
    T = np.tile(np.eye(4), (len(rows), 1, 1))
    T[:, :3, :] = rows
    return T


def fundamental(K: NDArray[np.float64], T_W_C0: NDArray[np.float64],
                T_W_C1: NDArray[np.float64]) -> NDArray[np.float64]:
    """(3, 3) F with ``u1^T F u0 = 0`` for pixels of frame 0 and frame 1."""
    T_C1_C0 = np.linalg.inv(T_W_C1) @ T_W_C0
    R, t = T_C1_C0[:3, :3], T_C1_C0[:3, 3]
    tx = np.array([[0, -t[2], t[1]], [t[2], 0, -t[0]], [-t[1], t[0], 0]])
    Ki = np.linalg.inv(K)
    return np.asarray(Ki.T @ tx @ R @ Ki)


def sampson_px(F: NDArray[np.float64], u0: NDArray[np.float64], u1: NDArray[np.float64]
               ) -> NDArray[np.float64]:
    """(N,) Sampson distance (first-order geometric epipolar error), px, of pixel pairs (N, 2)."""
    h0 = np.column_stack([u0, np.ones(len(u0))])
    h1 = np.column_stack([u1, np.ones(len(u1))])
    Fx0 = h0 @ F.T
    Ftx1 = h1 @ F
    num = np.einsum("ij,ij->i", h1, Fx0)
    den = Fx0[:, 0] ** 2 + Fx0[:, 1] ** 2 + Ftx1[:, 0] ** 2 + Ftx1[:, 1] ** 2
    return np.asarray(np.abs(num) / np.sqrt(den))
