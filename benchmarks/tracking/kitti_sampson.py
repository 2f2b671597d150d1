"""KLT tracker on the real KITTI excerpt: Sampson error against ground truth, track lengths.

For every pair of consecutive frames, F = K^-T [t]x R K^-1 comes from P0's K and the
ground-truth camera poses of poses.txt (T_C1_C0 = T_W_C1^-1 T_W_C0); the Sampson distance of
each track observed in both frames is its first-order geometric epipolar error in px. The
KITTI images are rectified (no distortion).

Targets (issue 4): median Sampson error < 1 px; tracks last >= 5 frames on median.

    python benchmarks/tracking/kitti_sampson.py [--out benchmarks/results/tracking_kitti.json]
        [--config FILE]  (its klt section)
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import sys
from datetime import date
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

from frontend.vision.camera import CameraModel  # noqa: E402
from frontend.vision.klt import KltConfig, KltTracker  # noqa: E402
from frontend.vision.summary import TrackingSummary  # noqa: E402
from gpsvwo.track_command import load_track_config  # noqa: E402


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
    for k, f in enumerate(frames):
        obs = tracker.process(k, np.asarray(cv2.imread(str(f), cv2.IMREAD_GRAYSCALE),
                                            dtype=np.uint8))
        st = tracker.last_stats
        assert st is not None
        ran = st.inlier_ratio == st.inlier_ratio
        summary.add(obs, ms=st.ms, n_inliers=st.n_tracked if ran else None,
                    n_candidates=st.n_tracked + st.n_ransac_rejected if ran else None)
        if prev is not None:
            _, i0, i1 = np.intersect1d(prev.track_ids, obs.track_ids, return_indices=True)
            e = sampson_px(fundamental(cam.K, T[k - 1], T[k]), prev.uv_px[i0], obs.uv_px[i1])
            errs.append(e)
            per_pair.append(float(np.median(e)))
        prev = obs
    e = np.concatenate(errs)
    rep = summary.report()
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
        "tracks_per_frame_median": rep.tracks_per_frame_median,
        "tracks_per_frame_min": rep.tracks_per_frame_min,
        "inlier_ratio": rep.inlier_ratio,
        "ms_per_frame_median": rep.ms_per_frame_median,
        "targets": {"sampson_median_px": "< 1", "track_length_median": ">= 5"},
    }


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
    res.update({"date": date.today().isoformat(), "machine": f"{platform.machine()}, "
                f"{os.cpu_count()} cores, {platform.python_implementation()} "
                f"{platform.python_version()}, OpenCV {cv2.__version__}",
                "command": "python benchmarks/tracking/kitti_sampson.py",
                "data": "../shared/data/kitti_odometry_seq1 (51 frames, 1226x370)"})
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(res, indent=2) + "\n")
    print(json.dumps(res, indent=2))
    return 0


if __name__ == "__main__":
    sys.exit(main())
