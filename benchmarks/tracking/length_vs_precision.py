"""Track length against tracking precision, side by side for a few KLT profiles.

Issue 4 asks for two things of the KLT tracker on real images that pull against each other:
tracks that last >= 5 frames on median on the KITTI excerpt, and precise tracks. The checks
that end tracks early (a strict 0.3 px forward-backward error, a 1 px epipolar RANSAC
threshold, no second LK attempt) are also what keeps drifting tracks out; the image-velocity
tracker reached a median of 4 there. This script measures, for a few tracker profiles, side
by side:

* on the KITTI excerpt (``kitti_sampson.py``'s figures): median track length, the fraction of
  matched tracks reaching 5 frames, median and p90 Sampson error against the ground truth;
* the same excerpt converted to KAIST format (``benchmarks/real/kitti_to_kaist.py``, left
  diameter stated 2 % wrong): the VWO and GPS-VWO ATE of the MSCKF with that tracker, the
  number the tracks are for;
* optionally (``--rendered DIR``, a folder from ``make_rendered.py``): the median and p90
  tracking error against the true projection (``rendered_accuracy.py``).

Profiles: ``default`` (the current ``KltConfig``: motion prediction and predicted-life
detection, ``motion_min_life`` 5); ``motion`` (the next position predicted from the repeated
camera motion, LK on 1 pyramid level, detection everywhere); ``motion_life3`` /
``motion_life4`` (no new corners where the point would leave the image within 3 / 4 frames).

    python benchmarks/tracking/length_vs_precision.py [--rendered DIR] [--work DIR]
        [--out benchmarks/results/tracking_length_vs_precision.json]

Skips (exit 0) without the KITTI excerpt.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import subprocess
import sys
import tempfile
from pathlib import Path

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE.parents[1]))
sys.path.insert(0, str(HERE))
sys.path.insert(0, str(HERE.parent / "real"))

from _kitti import KITTI, RESULTS  # noqa: E402

#: The ``velocity``, ``retry`` and ``loose`` profiles of the committed record (constant image
#: velocity, the second LK attempt) measured the keys ``predict_motion`` and ``lk_retry``; their
#: better values are now the tracker's behaviour and the keys are gone, so the profiles cannot
#: run any more: a regenerated record has the ones below.
PROFILES: dict[str, dict[str, object]] = {
    "motion": {"motion_min_life": 0},
    "motion_life3": {"motion_min_life": 3},
    "motion_life4": {"motion_min_life": 4},
    "default": {},
}


def _yaml(profile: dict[str, object], folder: Path, name: str) -> Path:
    path = folder / f"{name}.yaml"
    lines = ["klt:"] + [f"  {k}: {str(v).lower() if isinstance(v, bool) else v}"
                        for k, v in profile.items()]
    path.write_text("\n".join(lines if profile else ["{}"]) + "\n")
    return path


def _run_estimator(dataset: Path, variant: str, config: Path, out: Path) -> dict[str, float]:
    cmd = [sys.executable, "-m", "gpsvwo", "run", str(dataset), "--backend", "msckf",
           "--variant", variant, "--config", str(config), "--out", str(out), "--force"]
    subprocess.run(cmd, check=True, capture_output=True, text=True)
    m = json.loads((out / "metrics.json").read_text())
    return {"ate_rmse_m": m["ate_rmse_m"], "ms_per_frame_median": m["ms_per_frame_median"]}


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--rendered", type=Path, help="a rendered simulated drive (make_rendered.py)")
    ap.add_argument("--work", type=Path, default=Path(tempfile.gettempdir()) / "gpsvwo-bench")
    ap.add_argument("--out", type=Path, default=RESULTS / "tracking_length_vs_precision.json")
    args = ap.parse_args(argv)
    if not (KITTI / "poses.txt").exists():
        print(f"KITTI excerpt not found in {KITTI}: skipped")
        return 0
    from kitti_sampson import run as kitti_tracking
    from kitti_to_kaist import convert

    from gpsvwo.frontend.vision.klt import KltConfig
    from gpsvwo.provenance import PROVENANCE_KEY, provenance

    converted = args.work / "kitti_seq1_inverse_seed0"
    if not (converted / "conversion.json").exists():
        convert(converted, seed=0, mosaic="inverse")
    rows: dict[str, dict[str, object]] = {}
    with tempfile.TemporaryDirectory() as tmp:
        folder = Path(tmp)
        for name, profile in PROFILES.items():
            k = kitti_tracking(dataclasses.replace(KltConfig(), **profile))  # type: ignore[arg-type]
            row: dict[str, object] = {
                "klt": profile,
                "kitti_track_length_median": k["track_length_median"],
                "kitti_fraction_ge5": k["track_length_fraction_ge5_matched"],
                "kitti_sampson_median_px": k["sampson_median_px"],
                "kitti_sampson_p90_px": k["sampson_p90_px"],
                "kitti_track_ends": k["track_ends_matched"],
            }
            cfg = _yaml(profile, folder, name)
            for variant in ("vwo", "gps-vwo"):
                r = _run_estimator(converted, variant, cfg, folder / f"{name}-{variant}")
                row[f"kitti_{variant}_ate_m"] = r["ate_rmse_m"]
            if args.rendered is not None:
                out = folder / f"{name}-rendered.json"
                subprocess.run([sys.executable, str(HERE / "rendered_accuracy.py"),
                                str(args.rendered), "--config", str(cfg), "--out", str(out)],
                               check=True, capture_output=True, text=True)
                rr = json.loads(out.read_text())
                row["rendered_error_median_px"] = rr["tracking_error_median_px"]
                row["rendered_error_p90_px"] = rr["tracking_error_p90_px"]
                row["rendered_tracks_per_frame_median"] = rr["tracks_per_frame_median"]
            rows[name] = row
            print(f"{name:8s} KITTI length {row['kitti_track_length_median']} "
                  f"(>=5: {row['kitti_fraction_ge5']:.1%}), Sampson "
                  f"{row['kitti_sampson_median_px']:.3f}/{row['kitti_sampson_p90_px']:.3f} px, "
                  f"VWO {row['kitti_vwo_ate_m']:.2f} m, GPS-VWO {row['kitti_gps-vwo_ate_m']:.2f} m"
                  + (f", rendered {row['rendered_error_median_px']:.3f}/"
                     f"{row['rendered_error_p90_px']:.3f} px" if args.rendered else ""),
                  flush=True)
    res = {
        "profiles": rows,
        PROVENANCE_KEY: provenance({"args": vars(args), "klt": KltConfig(),
                                    "profiles": PROFILES}),
        "data": "the KITTI odometry excerpt (sequence 1, 51 frames); converted with "
                "benchmarks/real/kitti_to_kaist.py (seed 0, left diameter +2 %)",
    }
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(res, indent=2) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
