"""Convert the real Plaza1 wheel dead-reckoning + RTK ground truth into a KAIST-format folder.

Plaza1 (CMU ground robot, shipped in GTSAM's data folder; see ../shared/data/README.md) has
real wheel odometry at ~5 Hz as per-step travelled distance and heading change, and an
RTK-derived ground truth at the same stamps. The conversion:

* Wheel ticks at 100 Hz: within each odometry step the twist is constant (the step's
  distance and heading change spread uniformly over its duration). Each wheel's rolled
  distance is ``d ∓ dθ·b/2``; cumulative counts are ``floor(distance · resolution /
  (π · diameter))``, written with the virtual encoder calibration below. The ticks thus
  encode the REAL odometry (and its real errors) up to tick quantization.
* Ground truth: the planar RTK track (x east, y north, heading from x) placed at a geodetic
  origin, written as ``global_pose.csv`` in UTM. Placing the local track at an origin is a
  choice of coordinates only; the default origin is near Daejeon so KAIST's defaults (UTM
  zone 52) apply.
* GPS: as in the paper's Sec. V-A, the ground-truth antenna position (at the KAIST lever arm
  ``p_O_G = (-0.32, 0, 1.75)`` m, the reader's default) plus N(0, diag(1, 1, 4)) m² noise,
  at every ground-truth stamp (~5 Hz). The reported covariance is the true diag(1, 1, 4).
* No camera.

Usage: ``python benchmarks/real/plaza1_to_kaist.py OUT [--start-s S] [--duration-s D]``.
"""

from __future__ import annotations

import argparse
import math
import sys
from pathlib import Path

import numpy as np

from gpsvwo.datasets.kaist_writer import KaistWriter
from gpsvwo.geodesy import GeodeticPoint, LocalFrame, enu_trajectory_to_utm
from gpsvwo.geometry import rot_z
from gpsvwo.types import EncoderCalibration, Trajectory

PLAZA1 = Path(__file__).resolve().parents[3] / "shared" / "data" / "plaza1_wheel"

#: Virtual encoder written in the calibration (the Plaza1 robot's own is not published).
ENCODER = EncoderCalibration(resolution=4096, left_diameter_m=0.3, right_diameter_m=0.3,
                             wheelbase_m=0.5)
#: Antenna lever arm p_O_G, m: the KAIST reader's default.
P_O_G = np.array([-0.32, 0.0, 1.75])
#: Paper Sec. V-A: GPS noise covariance, m².
GPS_COV = np.diag([1.0, 1.0, 4.0])
#: Stamps: Plaza1's seconds plus this Unix epoch offset, ns.
EPOCH_NS = 1_500_000_000 * 10**9
DEFAULT_ORIGIN = GeodeticPoint(36.3721, 127.3604, 60.0)


def load_plaza1(folder: Path = PLAZA1) -> tuple[np.ndarray, np.ndarray]:
    """Return ``DR`` (N, 3) ``t_s, d_m, dtheta_rad`` and ``GT`` (N+1, 4) ``t_s, x, y, heading``."""
    import scipy.io

    dr = np.loadtxt(folder / "Plaza1_DR.txt")
    gt = scipy.io.loadmat(str(folder / "Plaza1_.mat"))["GT"].astype(np.float64)
    if dr.ndim != 2 or dr.shape[1] != 3 or gt.shape[1] != 4:
        raise ValueError("unexpected Plaza1 file layout")
    return dr, gt


def first_motion_s(folder: Path = PLAZA1, threshold_m: float = 0.01) -> float:
    """Seconds from the first ground-truth stamp to the first odometry step longer than
    ``threshold_m`` (the robot stands still for the first ~45 s)."""
    dr, gt = load_plaza1(folder)
    return float(dr[int(np.argmax(np.abs(dr[:, 1]) > threshold_m)), 0] - gt[0, 0])


def wheel_ticks(dr: np.ndarray, gt_t0_s: float, rate_hz: float = 100.0,
                enc: EncoderCalibration = ENCODER) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Cumulative ticks at ``rate_hz`` from the per-step odometry.

    Step k spans ``[t_{k-1}, t_k]`` (``t_{-1}`` = the first ground-truth stamp) with constant
    twist. Returns ``(t_s (M,), left (M,) int64, right (M,) int64)``.
    """
    t_end = dr[:, 0]
    t_start = np.concatenate([[gt_t0_s], t_end[:-1]])
    d_l = dr[:, 1] - dr[:, 2] * enc.wheelbase_m / 2
    d_r = dr[:, 1] + dr[:, 2] * enc.wheelbase_m / 2
    cum_l = np.concatenate([[0.0], np.cumsum(d_l)])
    cum_r = np.concatenate([[0.0], np.cumsum(d_r)])
    knots = np.concatenate([[gt_t0_s], t_end])
    t = np.arange(t_start[0], t_end[-1], 1.0 / rate_hz)
    dist_l = np.interp(t, knots, cum_l)
    dist_r = np.interp(t, knots, cum_r)
    left = np.floor(dist_l * enc.resolution / (math.pi * enc.left_diameter_m)).astype(np.int64)
    right = np.floor(dist_r * enc.resolution / (math.pi * enc.right_diameter_m)).astype(np.int64)
    # Ticks never decrease; a wheel rolling backwards (turn in place) holds its count.
    return t, np.maximum.accumulate(left), np.maximum.accumulate(right)


def convert(out: Path, *, start_s: float = 0.0, duration_s: float | None = None,
            seed: int = 0, origin: GeodeticPoint = DEFAULT_ORIGIN,
            folder: Path = PLAZA1) -> dict[str, float]:
    """Write the KAIST-format folder ``out``; returns a few facts about it."""
    dr, gt = load_plaza1(folder)
    t0 = gt[0, 0] + start_s
    t1 = gt[-1, 0] if duration_s is None else t0 + duration_s
    keep_gt = (gt[:, 0] >= t0) & (gt[:, 0] <= t1)
    keep_dr = (dr[:, 0] > t0) & (dr[:, 0] <= t1)
    gt = gt[keep_gt]
    dr = dr[keep_dr]
    rng = np.random.default_rng(seed)
    frame = LocalFrame(origin)

    n = gt.shape[0]
    stamps = EPOCH_NS + np.round(gt[:, 0] * 1e9).astype(np.int64)
    p_E_O = np.column_stack([gt[:, 1], gt[:, 2], np.zeros(n)])
    R_E_O = np.stack([rot_z(h) for h in gt[:, 3]])
    half = gt[:, 3] / 2
    q = np.column_stack([np.cos(half), np.zeros(n), np.zeros(n), np.sin(half)])
    utm = enu_trajectory_to_utm(Trajectory(stamps, p_E_O, q, parent="E"), frame)
    T = np.tile(np.eye(4), (n, 1, 1))
    from scipy.spatial.transform import Rotation

    T[:, :3, :3] = Rotation.from_quat(utm.q_A_B[:, [1, 2, 3, 0]]).as_matrix()
    T[:, :3, 3] = utm.p_A_B

    p_E_G = p_E_O + R_E_O @ P_O_G
    noisy = p_E_G + rng.multivariate_normal(np.zeros(3), GPS_COV, size=n)
    lat, lon, alt = frame.to_geodetic(noisy)

    t_enc, left, right = wheel_ticks(dr, gt[0, 0])
    enc_stamps = EPOCH_NS + np.round(t_enc * 1e9).astype(np.int64)

    out.mkdir(parents=True, exist_ok=True)
    with KaistWriter(out) as w:
        w.write_calibration(encoder=ENCODER)
        for i in range(len(enc_stamps)):
            w.add_encoder(int(enc_stamps[i]), int(left[i]), int(right[i]))
        for i in range(n):
            w.add_gps(int(stamps[i]), float(lat[i]), float(lon[i]), float(alt[i]), GPS_COV)
            w.add_pose(int(stamps[i]), T[i])
    length = float(np.linalg.norm(np.diff(p_E_O, axis=0), axis=1).sum())
    return {"duration_s": float(gt[-1, 0] - gt[0, 0]), "length_m": length,
            "gps_fixes": float(n), "encoder_rows": float(len(enc_stamps))}


def main(argv: list[str] | None = None) -> int:
    """Command line of the converter."""
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("out", type=Path)
    ap.add_argument("--start-s", type=float, default=0.0)
    ap.add_argument("--duration-s", type=float, default=None)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--plaza1", type=Path, default=PLAZA1, help="folder of the Plaza1 files")
    args = ap.parse_args(argv)
    if not (args.plaza1 / "Plaza1_DR.txt").exists():
        print(f"Plaza1 data not found in {args.plaza1}", file=sys.stderr)
        return 2
    if args.out.exists() and any(args.out.iterdir()):
        print(f"{args.out} exists and is not empty; refusing to overwrite", file=sys.stderr)
        return 2
    facts = convert(args.out, start_s=args.start_s, duration_s=args.duration_s,
                    seed=args.seed, folder=args.plaza1)
    print(", ".join(f"{k}={v:.1f}" for k, v in facts.items()))
    return 0


if __name__ == "__main__":
    sys.exit(main())
