"""Read the results of a run: trajectory.tum, extrinsic.csv, metrics.json, diagnostics.json.

``gpsvwo run DATASET --out DIR`` (or ``Estimator.run(dataset, out_dir=DIR)``) writes them;
``gpsvwo.read_result(DIR)`` reads them back into the same ``Result`` the run returned. The
files are plain text, so the second half shows how to read them without gpsvwo.

    python examples/read_results.py RUN_DIR
    python examples/read_results.py            # first makes a 75 s run of the shipped sample
"""

from __future__ import annotations

import argparse
import csv
import json
import math
import sys
import tempfile
from collections.abc import Sequence
from pathlib import Path

import numpy as np

import gpsvwo


def summarize(run_dir: Path) -> None:
    """Print what a run folder holds, through the library."""
    result = gpsvwo.read_result(run_dir)
    traj = result.trajectory
    m = result.metrics
    print(f"{run_dir}: {m.get('backend')} / {m.get('variant')} on {m.get('dataset')}")
    print(f"  {len(traj)} poses of O in E over {m.get('duration_s', float('nan')):.1f} s, "
          f"{traj.path_length_m():.1f} m driven")
    if "ate_rmse_m" in m:
        print(f"  ATE {m['ate_rmse_m']:.2f} m (the GPS alone: {m.get('gps_ate_rmse_m'):.2f} m)")
    ext = result.extrinsic
    if len(ext.stamps_ns):
        print(f"  final extrinsic yaw {math.degrees(ext.ypr_rad[-1, 0]):.2f} deg "
              f"+- {math.degrees(ext.sigma_rad[-1, 0]):.2f} deg")
    t = result.timings
    print(f"  {t.get('ms_per_frame_median', float('nan')):.2f} ms per frame (median), "
          f"x{t.get('realtime_factor', float('nan')):.1f} real time")
    fe = result.diagnostics.get("frontend", {})
    if fe:
        print(f"  front-end: {fe.get('keyframes')} keyframes, {fe.get('gps_events')} GPS events")


def read_raw(run_dir: Path) -> None:
    """The same files with numpy, csv and json only (no gpsvwo needed)."""
    rows = np.loadtxt(run_dir / "trajectory.tum", comments="#", ndmin=2)
    stamps_s, xyz, q_xyzw = rows[:, 0], rows[:, 1:4], rows[:, 4:8]
    with open(run_dir / "extrinsic.csv", newline="", encoding="utf-8") as fh:
        ext = list(csv.DictReader(fh))
    metrics = json.loads((run_dir / "metrics.json").read_text(encoding="utf-8"))
    print(f"  raw: {len(stamps_s)} TUM rows (t x y z qx qy qz qw), last position "
          f"{np.round(xyz[-1], 2).tolist()}, |q| = {np.linalg.norm(q_xyzw[-1]):.6f}; "
          f"{len(ext)} extrinsic rows with columns {list(ext[0]) if ext else []}; "
          f"{len(metrics)} metrics")


def main(argv: Sequence[str] | None = None) -> int:
    """Summarize RUN_DIR (or a fresh run of the shipped sample)."""
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("run_dir", nargs="?", type=Path)
    args = ap.parse_args(argv)
    try:
        if args.run_dir is not None:
            summarize(args.run_dir)
            read_raw(args.run_dir)
            return 0
        with tempfile.TemporaryDirectory() as tmp:
            run_dir = Path(tmp) / "run"
            cfg = gpsvwo.load_config({"run": {"max_seconds": 75.0}})
            gpsvwo.Estimator(cfg).run(gpsvwo.sample_dataset_path(), out_dir=run_dir)
            summarize(run_dir)
            read_raw(run_dir)
    except gpsvwo.GpsvwoError as e:
        print(f"read_results: {e}", file=sys.stderr)
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
