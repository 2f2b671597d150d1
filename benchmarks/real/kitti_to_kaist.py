"""Convert the KITTI odometry excerpt (real images + ground-truth poses) to a KAIST-format folder.

Input (``../shared/data/kitti_odometry_seq1``): 51 grey 1226x370 frames at 10 Hz, ``calib.txt``
(P0) and ``poses.txt`` (camera-0 → world, camera axes x right, y down, z forward).

What is written, and how it is derived:

* **Vehicle frame O** from the camera: x forward = camera z, y left = -camera x, z up =
  -camera y, so ``R_O_C = [[0, 0, 1], [-1, 0, 0], [0, -1, 0]]``; the camera sits at
  ``p_O_C = (1.0, 0, 1.65)`` m (KITTI's camera is 1.65 m above the road; O is put 1 m behind
  it). ``T_W_O = T_W_C T_C_O``.
* **Frame E**: O at the first frame, heading east (ENU), placed at a geodetic origin near
  Daejeon (so KAIST's UTM zone 52 applies); ground truth ``global_pose.csv`` in UTM through
  ``gpsvwo.geodesy.enu_trajectory_to_utm``, at the 100 Hz encoder stamps.
* **Motion between frames**: a cubic spline of the O positions and a rotation spline
  (``scipy.spatial.transform.RotationSpline``) through the 10 Hz poses.
* **Wheel ticks at 100 Hz**: from that motion on a 1 kHz grid, each rear wheel's rolled
  distance ``Σ (δx ∓ δψ b/2)`` (body forward step, body yaw step, wheelbase b), cumulative
  counts ``floor(d · 4096 / (π · diameter))`` with KAIST's true diameters (0.623479 /
  0.622806 m) and wheelbase (1.52439 m). The calibration file then **mis-states the left
  wheel diameter by +2 %** (``--left-diameter-error``); the lateral and vertical motion of O
  (the derived O is not exactly on the rear axle) are what the wheel model's v_y, v_z noise
  absorbs.
* **GPS at 5 Hz**: the true antenna (``p_O_G = (-0.32, 0, 1.75)`` m, the KAIST reader's
  default) + N(0, diag(1, 1, 4)) m², reported covariance diag(1, 1, 4).
* **Images** as ``bayer_bggr8`` PNGs that the reader decodes with
  ``cv2.COLOR_BayerRG2GRAY``. A grey image written as its own mosaic (``--mosaic grey``)
  decodes to a 3x3-blurred copy with a 2-pixel pattern at edges (OpenCV's bilinear
  demosaicing). The default ``--mosaic inverse`` instead solves for the mosaic whose
  decoding is closest to the grey image (box-constrained least squares on the exact linear
  model of the demosaicing: a few CG iterations, then projected gradient, rounding); the
  decode error statistics of both are written to ``conversion.json``.
* Stamps: camera at ``5 ms + k·100 ms``, encoder at ``k·10 ms``, GPS at ``7 ms + k·200 ms``
  from ``1 500 000 000 s`` (Unix).

Usage: ``python benchmarks/real/kitti_to_kaist.py OUT [--seed 0] [--mosaic inverse|grey]
[--left-diameter-error 0.02]``.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import math
import sys
import time
from pathlib import Path

import numpy as np

from gpsvwo.datasets.kaist_writer import KaistWriter
from gpsvwo.geodesy import GeodeticPoint, LocalFrame, enu_trajectory_to_utm
from gpsvwo.types import CameraCalibration, EncoderCalibration, Trajectory

KITTI = Path(__file__).resolve().parents[3] / "shared" / "data" / "kitti_odometry_seq1"

R_O_C = np.array([[0.0, 0.0, 1.0], [-1.0, 0.0, 0.0], [0.0, -1.0, 0.0]])
P_O_C = np.array([1.0, 0.0, 1.65])
P_O_G = np.array([-0.32, 0.0, 1.75])
GPS_COV = np.diag([1.0, 1.0, 4.0])
TRUE_ENCODER = EncoderCalibration(resolution=4096, left_diameter_m=0.623479,
                                  right_diameter_m=0.622806, wheelbase_m=1.52439)
EPOCH_NS = 1_500_000_000 * 10**9
CAMERA_PHASE_NS = 5_000_000
GPS_PHASE_NS = 7_000_000
DEFAULT_ORIGIN = GeodeticPoint(36.3721, 127.3604, 60.0)


def load_kitti(root: Path = KITTI) -> tuple[list[Path], np.ndarray, np.ndarray]:
    """``(frames, K (3, 3), T_W_C (N, 4, 4))``."""
    frames = sorted((root / "image_l").glob("*.png"))
    P0 = np.array((root / "calib.txt").read_text().splitlines()[0].split()[-12:],
                  dtype=float).reshape(3, 4)
    rows = np.loadtxt(root / "poses.txt").reshape(-1, 3, 4)
    T = np.tile(np.eye(4), (len(rows), 1, 1))
    T[:, :3, :] = rows
    if len(frames) != len(T):
        raise ValueError(f"{len(frames)} images but {len(T)} poses")
    return frames, P0[:, :3], T


# --------------------------------------------------------------------------- mosaic
def _kernels() -> dict[tuple[int, int], np.ndarray]:
    """OpenCV's BayerRG2GRAY as a linear map: the grey output's response to a unit input at
    each mosaic phase (row % 2, col % 2) of a bggr8 mosaic, measured with 16-bit impulses."""
    import cv2

    out = {}
    for ph in ((0, 0), (0, 1), (1, 0), (1, 1)):
        m = np.zeros((16, 16), np.uint16)
        m[8 + ph[0], 8 + ph[1]] = 60000
        r = cv2.cvtColor(m, cv2.COLOR_BayerRG2GRAY).astype(np.float64) / 60000.0
        out[ph] = r[7 + ph[0]:10 + ph[0], 7 + ph[1]:10 + ph[1]]
    return out


def inverse_mosaic(grey: np.ndarray, lam: float = 0.01, cg_iters: int = 40,
                   pg_iters: int = 25) -> np.ndarray:
    """The uint8 mosaic whose BayerRG2GRAY decoding is closest to ``grey``.

    Minimizes ``|D m - g|² + lam |m - g|²`` over ``0 <= m <= 255`` (D: the demosaicing's
    linear model, symmetric 3x3 kernels per phase): conjugate gradients without the bounds,
    then projected gradient steps with them, then rounding.
    """
    from scipy import ndimage
    from scipy.sparse.linalg import LinearOperator, cg

    g = grey.astype(np.float64)
    h, w = g.shape
    ks = _kernels()
    masks = {}
    for ph in ks:
        mk = np.zeros((h, w))
        mk[ph[0]::2, ph[1]::2] = 1.0
        masks[ph] = mk

    def D(m: np.ndarray) -> np.ndarray:
        return sum(ndimage.convolve(m * masks[p], ks[p][::-1, ::-1], mode="mirror")
                   for p in ks)

    def Dt(y: np.ndarray) -> np.ndarray:
        return sum(masks[p] * ndimage.correlate(y, ks[p][::-1, ::-1], mode="mirror")
                   for p in ks)

    op = LinearOperator((h * w, h * w), dtype=np.float64,
                        matvec=lambda v: (Dt(D(v.reshape(h, w))) + lam * v.reshape(h, w)).ravel())
    x, _ = cg(op, (Dt(g) + lam * g).ravel(), x0=g.ravel(), maxiter=cg_iters)
    m = np.clip(x.reshape(h, w), 0.0, 255.0)
    for _ in range(pg_iters):
        m = np.clip(m - (Dt(D(m) - g) + lam * (m - g)) / (1.0 + lam), 0.0, 255.0)
    return np.clip(np.round(m), 0, 255).astype(np.uint8)


def decode_error(grey: np.ndarray, mosaic: np.ndarray) -> dict[str, float]:
    import cv2

    e = cv2.cvtColor(mosaic, cv2.COLOR_BayerRG2GRAY).astype(int) - grey.astype(int)
    a = np.abs(e)
    return {"mean_abs": float(a.mean()), "median_abs": float(np.median(a)),
            "p99_abs": float(np.percentile(a, 99)), "max_abs": float(a.max()),
            "exact_fraction": float(np.mean(e == 0))}


# --------------------------------------------------------------------------- motion
def motion(T_W_C: np.ndarray, cam_t_s: np.ndarray):
    """Splines of the O pose in E (O at frame 0 = E's origin, heading east).

    Returns ``(pos(t) -> (N, 3), rot(t) -> Rotation)``.
    """
    from scipy.interpolate import CubicSpline
    from scipy.spatial.transform import Rotation, RotationSpline

    T_C_O = np.eye(4)
    T_C_O[:3, :3] = R_O_C.T
    T_C_O[:3, 3] = -R_O_C.T @ P_O_C
    T_W_O = T_W_C @ T_C_O
    T_E_O = np.linalg.inv(T_W_O[0]) @ T_W_O
    pos = CubicSpline(cam_t_s, T_E_O[:, :3, 3], axis=0)
    rot = RotationSpline(cam_t_s, Rotation.from_matrix(T_E_O[:, :3, :3]))
    return pos, rot


def wheel_ticks(pos, rot, t_s: np.ndarray, enc: EncoderCalibration,
                fine_hz: float = 1000.0) -> tuple[np.ndarray, np.ndarray]:
    """Cumulative (left, right) ticks at ``t_s`` from the rolled distances."""
    tf = np.arange(t_s[0], t_s[-1] + 0.5 / fine_hz, 1.0 / fine_hz)
    p = pos(tf)
    R = rot(tf).as_matrix()
    dp = np.einsum("nji,nj->ni", R[:-1], p[1:] - p[:-1])         # body-frame steps
    from scipy.spatial.transform import Rotation

    dth = Rotation.from_matrix(np.einsum("nji,njk->nik", R[:-1], R[1:])).as_rotvec()
    b = enc.wheelbase_m
    dl = dp[:, 0] - dth[:, 2] * b / 2
    dr = dp[:, 0] + dth[:, 2] * b / 2
    cl = np.concatenate([[0.0], np.cumsum(dl)])
    cr = np.concatenate([[0.0], np.cumsum(dr)])
    dist_l = np.interp(t_s, tf, cl)
    dist_r = np.interp(t_s, tf, cr)
    left = np.floor(dist_l * enc.resolution / (math.pi * enc.left_diameter_m)).astype(np.int64)
    right = np.floor(dist_r * enc.resolution / (math.pi * enc.right_diameter_m)).astype(np.int64)
    return left, right


def convert(out: Path, *, seed: int = 0, mosaic: str = "inverse",
            left_diameter_error: float = 0.02, root: Path = KITTI,
            origin: GeodeticPoint = DEFAULT_ORIGIN) -> dict:
    """Write the KAIST-format folder ``out``; returns facts about it (also in
    ``out/conversion.json``)."""
    import cv2
    from scipy.spatial.transform import Rotation

    t_start = time.perf_counter()
    frames, K, T_W_C = load_kitti(root)
    n = len(frames)
    cam_ns = EPOCH_NS + CAMERA_PHASE_NS + np.arange(n, dtype=np.int64) * 100_000_000
    cam_t = (cam_ns - EPOCH_NS) * 1e-9
    pos, rot = motion(T_W_C, cam_t)
    end_ns = int(cam_ns[-1]) + 10_000_000
    enc_ns = EPOCH_NS + np.arange(0, end_ns - EPOCH_NS + 1, 10_000_000, dtype=np.int64)
    enc_t = (enc_ns - EPOCH_NS) * 1e-9
    left, right = wheel_ticks(pos, rot, enc_t, TRUE_ENCODER)
    written = EncoderCalibration(
        resolution=TRUE_ENCODER.resolution,
        left_diameter_m=TRUE_ENCODER.left_diameter_m * (1.0 + left_diameter_error),
        right_diameter_m=TRUE_ENCODER.right_diameter_m, wheelbase_m=TRUE_ENCODER.wheelbase_m)

    frame = LocalFrame(origin)
    p_E_O = pos(enc_t)
    rots = rot(enc_t)
    q = rots.as_quat()[:, [3, 0, 1, 2]]
    q *= np.where(q[:, :1] < 0, -1.0, 1.0)
    utm = enu_trajectory_to_utm(Trajectory(enc_ns, p_E_O, q, parent="E"), frame)
    T_utm = np.tile(np.eye(4), (len(enc_ns), 1, 1))
    T_utm[:, :3, :3] = Rotation.from_quat(utm.q_A_B[:, [1, 2, 3, 0]]).as_matrix()
    T_utm[:, :3, 3] = utm.p_A_B

    gps_ns = EPOCH_NS + GPS_PHASE_NS + np.arange(0, end_ns - EPOCH_NS - GPS_PHASE_NS,
                                                 200_000_000, dtype=np.int64)
    gps_t = (gps_ns - EPOCH_NS) * 1e-9
    p_G = pos(gps_t) + rot(gps_t).apply(P_O_G)
    rng = np.random.default_rng(seed)
    noisy = p_G + rng.multivariate_normal(np.zeros(3), GPS_COV, size=len(gps_ns))
    lat, lon, alt = frame.to_geodetic(noisy)

    camera = CameraCalibration(width=1226, height=370, K=K, distortion=np.zeros(5))
    out.mkdir(parents=True, exist_ok=True)
    errs = {"grey": [], "inverse": []}
    with KaistWriter(out) as w:
        w.write_calibration(encoder=written, camera=camera, R_O_C=R_O_C, p_O_C=P_O_C)
        for i in range(len(enc_ns)):
            w.add_encoder(int(enc_ns[i]), int(left[i]), int(right[i]))
            w.add_pose(int(enc_ns[i]), T_utm[i])
        for i in range(len(gps_ns)):
            w.add_gps(int(gps_ns[i]), float(lat[i]), float(lon[i]), float(alt[i]), GPS_COV)
        for k, f in enumerate(frames):
            g = cv2.imread(str(f), cv2.IMREAD_GRAYSCALE)
            if g is None:
                raise ValueError(f"cannot read {f}")
            errs["grey"].append(decode_error(g, g))
            m = inverse_mosaic(g) if mosaic == "inverse" else g
            if mosaic == "inverse":
                errs["inverse"].append(decode_error(g, m))
            w.add_image(int(cam_ns[k]), m)
    length = float(np.linalg.norm(np.diff(p_E_O, axis=0), axis=1).sum())
    yaw = np.unwrap(rots.as_euler("ZYX")[:, 0])
    facts = {
        "source": str(root), "frames": n, "duration_s": float((cam_ns[-1] - cam_ns[0]) * 1e-9),
        "length_m": length, "heading_change_deg": math.degrees(float(yaw[-1] - yaw[0])),
        "encoder_rows": int(len(enc_ns)), "gps_fixes": int(len(gps_ns)), "seed": seed,
        "R_O_C": R_O_C, "p_O_C_m": P_O_C, "p_O_G_m": P_O_G,
        "encoder_true": dataclasses.asdict(TRUE_ENCODER),
        "encoder_written": {"left_diameter_m": written.left_diameter_m,
                            "right_diameter_m": written.right_diameter_m,
                            "wheelbase_m": written.wheelbase_m,
                            "resolution": written.resolution},
        "left_diameter_error": left_diameter_error, "mosaic": mosaic,
        "decode_error_grey_levels": {k: {s: float(np.mean([e[s] for e in v])) for s in v[0]}
                                     for k, v in errs.items() if v},
        "wall_s": time.perf_counter() - t_start,
    }
    (out / "conversion.json").write_text(json.dumps(_plain(facts), indent=1) + "\n")
    return facts


def _plain(x):
    if isinstance(x, dict):
        return {k: _plain(v) for k, v in x.items()}
    if isinstance(x, np.ndarray):
        return x.tolist()
    if isinstance(x, list | tuple):
        return [_plain(v) for v in x]
    return x


def main(argv: list[str] | None = None) -> int:
    """Command line of the converter."""
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("out", type=Path)
    ap.add_argument("--seed", type=int, default=0, help="GPS noise seed")
    ap.add_argument("--mosaic", choices=("inverse", "grey"), default="inverse")
    ap.add_argument("--left-diameter-error", type=float, default=0.02,
                    help="relative error of the left wheel diameter written to the calibration")
    ap.add_argument("--kitti", type=Path, default=KITTI, help="folder of the KITTI excerpt")
    args = ap.parse_args(argv)
    if not (args.kitti / "poses.txt").exists():
        print(f"KITTI excerpt not found in {args.kitti}", file=sys.stderr)
        return 2
    if args.out.exists() and any(args.out.iterdir()):
        print(f"{args.out} exists and is not empty; refusing to overwrite", file=sys.stderr)
        return 2
    facts = convert(args.out, seed=args.seed, mosaic=args.mosaic,
                    left_diameter_error=args.left_diameter_error, root=args.kitti)
    print(json.dumps(_plain({k: facts[k] for k in ("frames", "duration_s", "length_m",
                                                   "heading_change_deg", "gps_fixes",
                                                   "decode_error_grey_levels", "wall_s")})))
    return 0


if __name__ == "__main__":
    sys.exit(main())
