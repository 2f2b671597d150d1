"""KLT tracker on the real KITTI excerpt: Sampson error against ground truth, track lengths.

For every pair of consecutive frames, F = K^-T [t]x R K^-1 comes from P0's K and the
ground-truth camera poses of poses.txt (T_C1_C0 = T_W_C1^-1 T_W_C0); the Sampson distance of
each track observed in both frames is its first-order geometric epipolar error in px. The
KITTI images are rectified (no distortion).

Why tracks end (``track_ends_matched``): for every track observed at least twice, the reason the
tracker gave when it dropped it (``KltTracker.last_lost``: ``left_image``, ``lk`` = LK /
forward-backward / patch check inside the image, ``ransac``) or ``alive_at_end``. Its
*geometric life* is how many frames from its birth its triangulated point (midpoint of the
rays of its first and last observation under the ground-truth poses) stays in front of the
camera and inside the tracker's border: the length it would reach if only leaving the view
ended tracks (capped by the 51-frame excerpt; noisy for far points).

Targets (issue 4): median Sampson error < 1 px; tracks last >= 5 frames on median.

    python benchmarks/tracking/kitti_sampson.py [--out benchmarks/results/tracking_kitti.json]
        [--config FILE]  (its klt section)
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import cv2
import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[2]))
sys.path.insert(0, str(Path(__file__).resolve().parent))

from _kitti import (  # noqa: E402
    KITTI,
    RESULTS,
    fundamental,
    kitti_camera,
    kitti_frames,
    kitti_poses,
    sampson_px,
)

from gpsvwo.commands.track import load_track_config  # noqa: E402
from gpsvwo.frontend.vision.camera import CameraModel  # noqa: E402
from gpsvwo.frontend.vision.klt import KltConfig, KltTracker  # noqa: E402
from gpsvwo.frontend.vision.summary import TrackingSummary  # noqa: E402
from gpsvwo.provenance import PROVENANCE_KEY, provenance  # noqa: E402


def run(config: KltConfig, root: Path = KITTI) -> dict[str, object]:
    """Track the excerpt and return the figures (JSON-ready)."""
    cam = kitti_camera(root)
    T = kitti_poses(root)
    frames = kitti_frames(root)
    tracker = KltTracker(CameraModel(cam), config)
    summary = TrackingSummary()
    errs: list[np.ndarray] = []
    per_pair: list[float] = []
    prev = None
    first: dict[int, tuple[int, np.ndarray]] = {}
    last: dict[int, tuple[int, np.ndarray]] = {}
    nobs: dict[int, int] = {}
    end: dict[int, str] = {}
    for k, f in enumerate(frames):
        obs = tracker.process(k, np.asarray(cv2.imread(str(f), cv2.IMREAD_GRAYSCALE),
                                            dtype=np.uint8))
        st = tracker.last_stats
        assert st is not None
        ran = st.inlier_ratio == st.inlier_ratio
        summary.add(obs, ms=st.ms, n_inliers=st.n_tracked if ran else None,
                    n_candidates=st.n_tracked + st.n_ransac_rejected if ran else None)
        for reason, ids in tracker.last_lost.items():
            end.update(dict.fromkeys(ids.tolist(), reason))
        for tid, uv in zip(obs.track_ids.tolist(), obs.uv_px, strict=True):
            first.setdefault(tid, (k, uv))
            last[tid] = (k, uv)
            nobs[tid] = nobs.get(tid, 0) + 1
        if prev is not None:
            _, i0, i1 = np.intersect1d(prev.track_ids, obs.track_ids, return_indices=True)
            e = sampson_px(fundamental(cam.K, T[k - 1], T[k]), prev.uv_px[i0], obs.uv_px[i1])
            errs.append(e)
            per_pair.append(float(np.median(e)))
        prev = obs
    e = np.concatenate(errs)
    rep = summary.report()
    matched = [t for t, n in nobs.items() if n >= 2]
    ends = [end.get(t, "alive_at_end") for t in matched]
    born_once = [end.get(t, "alive_at_end") for t, n in nobs.items() if n < 2]
    geo = np.array([geometric_life(cam.K, T, *first[t], *last[t], cam.width, cam.height,
                                   config.border_px) for t in matched])
    length = np.array([nobs[t] for t in matched])
    return {
        "frames": rep.frames,
        "sampson_median_px": float(np.median(e)),
        "sampson_p90_px": float(np.percentile(e, 90)),
        "sampson_mean_px": float(np.mean(e)),
        "sampson_worst_pair_median_px": float(np.max(per_pair)),
        "matches": int(e.size),
        "track_length_median": rep.track_length_median,
        "track_length_median_all": rep.track_length_median_all,
        "track_length_median_weighted": rep.track_length_median_weighted,
        "single_observation_fraction": rep.single_observation_fraction,
        "track_length_fraction_ge5_matched": float(np.mean(length >= 5)),
        "track_ends_matched": {r: ends.count(r) for r in sorted(set(ends))},
        "track_ends_single_observation": {r: born_once.count(r) for r in sorted(set(born_once))},
        "geometric_life_median_matched": float(np.median(geo)),
        "geometric_life_fraction_ge5_matched": float(np.mean(geo >= 5)),
        "matched_reaching_geometric_life_fraction": float(np.mean(length >= geo - 1)),
        "tracks_per_frame_median": rep.tracks_per_frame_median,
        "tracks_per_frame_min": rep.tracks_per_frame_min,
        "inlier_ratio": rep.inlier_ratio,
        "ms_per_frame_median": rep.ms_per_frame_median,
        "targets": {"sampson_median_px": "< 1", "track_length_median": ">= 5"},
    }


def geometric_life(K: np.ndarray, T: np.ndarray, k0: int, uv0: np.ndarray, k1: int,
                   uv1: np.ndarray, width: int, height: int, border: int) -> int:
    """Frames from ``k0`` during which the point triangulated from two observations stays
    in front of the camera (> 0.5 m) and ``border`` px inside the image (poses ``T_W_Ck``)."""
    Ki = np.linalg.inv(K)
    c0, c1 = T[k0][:3, 3], T[k1][:3, 3]
    d0 = T[k0][:3, :3] @ (Ki @ np.r_[uv0, 1.0])
    d1 = T[k1][:3, :3] @ (Ki @ np.r_[uv1, 1.0])
    lam = np.linalg.lstsq(np.column_stack([d0, -d1]), c1 - c0, rcond=None)[0]
    X = 0.5 * (c0 + lam[0] * d0 + c1 + lam[1] * d1)
    n = 0
    for k in range(k0, len(T)):
        p = np.linalg.inv(T[k]) @ np.r_[X, 1.0]
        if p[2] <= 0.5:
            break
        u = K @ p[:3]
        u = u[:2] / u[2]
        if not (border <= u[0] <= width - 1 - border and border <= u[1] <= height - 1 - border):
            break
        n += 1
    return max(n, 1)


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", type=Path, default=RESULTS / "tracking_kitti.json")
    ap.add_argument("--config", help="YAML run config (its klt section is used)")
    args = ap.parse_args()
    if not KITTI.exists():
        print(f"KITTI excerpt not found at {KITTI}; nothing to do", file=sys.stderr)
        return 2
    _, cfg = load_track_config(args.config)
    res = run(cfg)
    res = {PROVENANCE_KEY: provenance({"args": vars(args), "klt": cfg}), **res,
           "data": "the KITTI odometry excerpt (sequence 1, 51 frames, 1226x370)"}
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(res, indent=2) + "\n")
    print(json.dumps(res, indent=2))
    return 0


if __name__ == "__main__":
    sys.exit(main())
