"""Speed of the KLT tracker against decoding the same 1280x560 Bayer PNG, side by side in one run.

Per frame, in one process and interleaved: decode = ``cv2.imread`` + Bayer->grey
(``gpsvwo.datasets.kaist.decode_kaist_png``, the reader's own path), track =
``KltTracker.process`` on the decoded image (its ``last_stats.ms``: CLAHE if on, LK forward
and backward, RANSAC, detection, undistortion). Target (issue 4): track <= 1.5x decode.

Frames: a KAIST-format folder (``--dataset``, e.g. one rendered by ``gpsvwo simulate
--images``), or by default the KITTI excerpt scaled to 560 rows, centre-cropped to 1280
columns and written as Bayer PNGs into a temporary folder.

    python benchmarks/tracking/speed.py [--dataset DIR] [--passes 2] [--out FILE.json]
"""

from __future__ import annotations

import argparse
import json
import statistics
import sys
import tempfile
import time
from pathlib import Path

import cv2
import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[2]))
sys.path.insert(0, str(Path(__file__).resolve().parent))

from _kitti import KITTI, RESULTS, kitti_camera, kitti_frames  # noqa: E402

from gpsvwo.commands.track import load_track_config  # noqa: E402
from gpsvwo.datasets.kaist import decode_kaist_png  # noqa: E402
from gpsvwo.datasets.kaist_writer import write_bayer_png  # noqa: E402
from gpsvwo.frontend.vision.camera import CameraModel  # noqa: E402
from gpsvwo.frontend.vision.klt import KltTracker  # noqa: E402
from gpsvwo.provenance import PROVENANCE_KEY, provenance  # noqa: E402
from gpsvwo.types import CameraCalibration  # noqa: E402

W, H = 1280, 560


def kitti_as_kaist_pngs(out: Path) -> tuple[list[Path], CameraCalibration]:
    """KITTI frames scaled to 560 rows, centre-cropped to 1280 columns, as Bayer PNGs."""
    cam = kitti_camera()
    s = H / cam.height
    new_w = int(round(cam.width * s))
    x0 = (new_w - W) // 2
    paths = []
    for k, f in enumerate(kitti_frames()):
        g0 = cv2.imread(str(f), cv2.IMREAD_GRAYSCALE)
        if g0 is None:
            raise SystemExit(f"cannot read {f}")
        g = cv2.resize(g0, (new_w, H), interpolation=cv2.INTER_LINEAR)[:, x0:x0 + W]
        # a plausible colour image (warm/cool casts by row), mosaicked like KAIST's camera
        bgr = np.dstack([g, g, g]).astype(np.float32)
        bgr *= np.array([0.85, 1.0, 1.1], np.float32)
        p = out / f"{k:06d}.png"
        write_bayer_png(p, np.clip(bgr, 0, 255).astype(np.uint8))
        paths.append(p)
    K = cam.K.copy()
    K[:2] *= s
    K[0, 2] -= x0
    return paths, CameraCalibration(W, H, K, np.zeros(5))


def dataset_pngs(root: Path) -> tuple[list[Path], CameraCalibration]:
    """The left PNGs and the intrinsics of a KAIST-format folder."""
    from gpsvwo.datasets import open_dataset

    ds = open_dataset(root)
    cam = ds.calibration.camera
    if cam is None:
        raise SystemExit(f"{root}: no camera calibration")
    paths = sorted((root / "image" / "stereo_left").glob("*.png"))
    if not paths:
        raise SystemExit(f"{root}: no images")
    return paths, cam


def measure(paths: list[Path], cam: CameraCalibration, passes: int, config_path: str | None
            ) -> dict[str, object]:
    """Interleaved decode and track timings over ``passes`` passes."""
    _, cfg = load_track_config(config_path)
    decode_ms: list[float] = []
    track_ms: list[float] = []
    feats: list[int] = []
    for _ in range(passes):
        tracker = KltTracker(CameraModel(cam), cfg)
        for k, p in enumerate(paths):
            t0 = time.perf_counter()
            gray = decode_kaist_png(str(p), cam.width, cam.height)
            t1 = time.perf_counter()
            obs = tracker.process(k, gray)
            st = tracker.last_stats
            assert st is not None
            decode_ms.append((t1 - t0) * 1e3)
            track_ms.append(st.ms)
            feats.append(len(obs))
    # the first frame of each pass only detects; keep it (it is part of the cost)
    dm, tm = statistics.median(decode_ms), statistics.median(track_ms)
    return {
        "frames": len(paths), "passes": passes,
        "decode_ms_median": dm, "track_ms_median": tm,
        "decode_ms_mean": statistics.fmean(decode_ms), "track_ms_mean": statistics.fmean(track_ms),
        "ratio_track_over_decode_median": tm / dm,
        "ratio_track_over_decode_total": sum(track_ms) / sum(decode_ms),
        "tracks_per_frame_median": statistics.median(feats),
        "opencv_threads": cv2.getNumThreads(),
        "target": "ratio <= 1.5",
    }


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--dataset", type=Path, help="KAIST-format folder with 1280x560 images")
    ap.add_argument("--passes", type=int, default=2)
    ap.add_argument("--config", help="YAML run config (its klt section is used)")
    ap.add_argument("--out", type=Path, default=RESULTS / "tracking_speed.json")
    args = ap.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        if args.dataset is not None:
            paths, cam = dataset_pngs(args.dataset)
            source = f"{args.dataset} ({len(paths)} images)"
        else:
            if not KITTI.exists():
                print(f"KITTI excerpt not found at {KITTI}; pass --dataset", file=sys.stderr)
                return 2
            paths, cam = kitti_as_kaist_pngs(Path(tmp))
            source = "KITTI excerpt scaled to 1280x560, Bayer BGGR PNGs"
        res = measure(paths, cam, args.passes, args.config)
    _, klt = load_track_config(args.config)
    res = {PROVENANCE_KEY: provenance({"args": vars(args), "klt": klt}), **res,
           "images": source}
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(res, indent=2) + "\n")
    print(json.dumps(res, indent=2))
    return 0


if __name__ == "__main__":
    sys.exit(main())
