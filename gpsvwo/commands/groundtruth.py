"""``gpsvwo groundtruth``: write a data set's ground truth as a TUM file (in E or in UTM).

Usage::

    gpsvwo groundtruth DATASET --out GT.tum [--frame E|utm] [--at EST.tum] [--max-gap S]
                       [--config FILE] [--strict]

The E file is what ``gpsvwo run`` evaluates against, so ``gpsvwo eval run/trajectory.tum
--gt GT.tum`` and ``evo_ape tum GT.tum run/trajectory.tum -a`` compare with the same ground
truth as ``gpsvwo eval ... --gt DATASET``. The module imports nothing heavy at import time.
"""

from __future__ import annotations

import argparse
from typing import Any

__all__ = ["add_arguments", "format_report", "run"]


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Add the ``groundtruth`` arguments to ``parser`` (no ``-v``/``-q``: the CLI adds those)."""
    parser.add_argument("dataset", metavar="DATASET",
                        help="a data set with ground truth (KAIST-format folder, real or "
                        "simulated)")
    parser.add_argument("--out", required=True, metavar="GT.tum",
                        help="the TUM file to write (stamp x y z qx qy qz qw)")
    parser.add_argument("--frame", choices=("E", "utm"), default="E",
                        help="E (default): the pose of the vehicle frame O in E, the "
                        "East-North-Up frame gpsvwo run writes and evaluates in (origin: the "
                        "first GPS fix, or dataset.origin_lat_lon_alt from --config); utm: the "
                        "data set's own ground truth as it is, T_UTM_O (KAIST "
                        "global_pose.csv: easting, northing, altitude of the vehicle)")
    parser.add_argument("--at", metavar="EST.tum",
                        help="write the ground truth interpolated at the stamps of this TUM "
                        "trajectory, as gpsvwo eval pairs them (evo_ape then pairs every pose; "
                        "without it evo keeps only the poses within 10 ms of a ground-truth "
                        "stamp)")
    parser.add_argument("--max-gap", type=float, default=None, metavar="S",
                        help="with --at: largest ground-truth gap to interpolate across, s "
                        "(default 0.5)")
    parser.add_argument("--config", metavar="FILE",
                        help="YAML config (the dataset section: UTM zone, hemisphere, origin "
                        "of E)")
    parser.add_argument("--strict", action="store_true",
                        help="stop at the first malformed record instead of skipping it")


def format_report(exp: Any) -> str:
    """The lines printed after writing (``exp``: a ``GroundTruthExport``)."""
    from gpsvwo.evaluation.trajectory_io import format_stamp

    frame = ("E (East-North-Up, origin " + (
        f"lat {exp.origin_lat_lon_alt[0]:.7f}, lon {exp.origin_lat_lon_alt[1]:.7f}, alt "
        f"{exp.origin_lat_lon_alt[2]:.2f} m: {exp.origin_source})"
        if exp.origin_lat_lon_alt is not None else "as the data set holds it)")
        if exp.frame == "E" else "UTM (T_UTM_O as the data set holds it)")
    at = ("" if exp.at_stamps is None else
          f" (interpolated at {exp.poses} of the {exp.at_stamps} stamps of --at)")
    return (f"wrote {exp.path}: {exp.poses} poses of {exp.dataset}{at}, "
            f"{format_stamp(exp.t0_ns)} to {format_stamp(exp.t1_ns)} "
            f"({exp.duration_s:.1f} s), frame {frame}")


def run(args: argparse.Namespace) -> int:
    """Execute ``gpsvwo groundtruth``; returns the exit code (0).

    Errors are raised as :class:`gpsvwo.errors.GpsvwoError` for the CLI to report.
    """
    from gpsvwo.evaluation.ground_truth import export_ground_truth
    from gpsvwo.run_config import load_config

    cfg = load_config(args.config)
    exp = export_ground_truth(args.dataset, args.out, frame=args.frame, config=cfg.dataset,
                              strict=args.strict or cfg.dataset.strict, at=args.at,
                              max_gap_s=args.max_gap)
    print(format_report(exp))
    return 0
