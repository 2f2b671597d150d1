"""``gpsvwo eval``: ATE (and optionally KITTI RPE) of a TUM trajectory against ground truth.

Usage::

    gpsvwo eval EST.tum --gt DATASET_OR_TUM [--align se3|4dof|none|sim3] [--json] [--rpe]
                [--plot OUT.png] [--max-gap S] [--config FILE] [--strict]

``--gt`` is a TUM file (taken to be in E) or any data set :func:`gpsvwo.datasets.open_dataset`
reads; a data set's ground truth is converted to E (origin: its first GPS fix, or
``dataset.origin_lat_lon_alt`` from ``--config``). The module imports nothing heavy at
import time, so the CLI's ``--help`` stays fast.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
from typing import Any

__all__ = ["add_arguments", "evaluate", "format_report", "run"]

ALIGN_CHOICES = ("se3", "4dof", "none", "sim3")


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Add the ``eval`` arguments to ``parser`` (no ``-v``/``-q``: the CLI adds those)."""
    parser.add_argument("estimate", metavar="EST.tum",
                        help="estimated trajectory, TUM format (stamp x y z qx qy qz qw)")
    parser.add_argument("--gt", required=True, metavar="DATASET_OR_TUM",
                        help="ground truth: a TUM file in E, or a data set (KAIST folder, "
                        "ROS bag) whose ground truth is converted to E")
    parser.add_argument("--align", choices=ALIGN_CHOICES, default="se3",
                        help="alignment of the estimate before the ATE: se3 (Umeyama without "
                        "scale, the paper's metric; default; replaced by 4dof, with a warning, "
                        "where the drive is too straight to determine it), 4dof (yaw + "
                        "translation), none (compare in E), sim3 (with scale)")
    parser.add_argument("--json", action="store_true", help="print one JSON object")
    parser.add_argument("--rpe", action="store_true",
                        help="also compute the KITTI relative pose error over 100-800 m")
    parser.add_argument("--rpe-step", type=int, default=10, metavar="N",
                        help="start an RPE segment at every N-th matched pose (default 10)")
    parser.add_argument("--plot", metavar="OUT.png",
                        help="write the aligned trajectory and the error over time as a PNG")
    parser.add_argument("--max-gap", type=float, default=None, metavar="S",
                        help="largest ground-truth gap to interpolate across, s (default 0.5)")
    parser.add_argument("--config", metavar="FILE",
                        help="YAML config (the dataset section: UTM zone, origin of E)")
    parser.add_argument("--strict", action="store_true",
                        help="stop at the first malformed line or record instead of skipping it")


def evaluate(estimate_path: str, gt_path: str, *, align: str = "se3", rpe: bool = False,
             rpe_step: int = 10, max_gap_s: float | None = None, config: str | None = None,
             strict: bool = False, plot: str | None = None) -> dict[str, Any]:
    """Run the evaluation behind ``gpsvwo eval`` and return the JSON-ready report.

    Args:
        estimate_path: TUM file of the estimate.
        gt_path: TUM file or data-set path of the ground truth.
        align: ``"se3"``, ``"4dof"``, ``"none"`` or ``"sim3"``.
        rpe: add the KITTI RPE (``rpe`` key).
        rpe_step: start a segment every ``rpe_step`` matched poses.
        max_gap_s: association gap limit, s (None: the default).
        config: YAML config path (its ``dataset`` section).
        strict: turn skipped records into errors.
        plot: write :func:`gpsvwo.evaluation.plots.plot_ate` there.

    Returns:
        a dict with ``ate_rmse_m``, ``ate_horizontal_rmse_m``, ``ate_mean_m``,
        ``ate_median_m``, ``ate_max_m``, ``matched``, ``alignment`` (used),
        ``alignment_requested``, ``alignment_warning`` and more (see docs/evaluation.md).

    Raises:
        GpsvwoError: unreadable input (naming the file), no overlap, a degenerate alignment
            that has no fallback (``sim3``, or ``4dof`` without horizontal motion).
    """
    from gpsvwo.datasets.base import SkipLog
    from gpsvwo.errors import AlignmentError, DataFormatError, DatasetError
    from gpsvwo.evaluation.ground_truth import load_reference
    from gpsvwo.evaluation.metrics import DEFAULT_MAX_GAP_S, associate, ate, rpe_kitti
    from gpsvwo.evaluation.trajectory_io import read_tum
    from gpsvwo.run_config import load_config

    cfg = load_config(config)
    strict = strict or cfg.dataset.strict
    gap = DEFAULT_MAX_GAP_S if max_gap_s is None else float(max_gap_s)
    est_skips = SkipLog(strict=strict)
    gt_skips = SkipLog(strict=strict)
    est = read_tum(estimate_path, skips=est_skips)
    if len(est) == 0:
        raise DatasetError(f"{estimate_path}: holds no poses (an empty TUM file?)")
    try:
        ref, ref_desc = load_reference(gt_path, config=cfg.dataset, strict=strict,
                                       skips=gt_skips)
    except DataFormatError:
        raise
    except DatasetError as e:
        raise DatasetError(f"--gt {e}") from e
    assoc = associate(est, ref, max_gap_s=gap)
    if assoc.matched == 0:
        raise AlignmentError(
            f"no pose of {estimate_path} ({_span(est)}) lies inside the time span of the "
            f"ground truth {gt_path} ({_span(ref)}); are the stamps in the same clock?")
    try:
        res = ate(est, ref, align, association=assoc)
    except AlignmentError as e:
        alternatives = ("--align none compares in E as they are" if align == "4dof" else
                        "--align 4dof aligns yaw + translation only; --align none compares "
                        "in E as they are")
        raise AlignmentError(f"--align {align}: {e} ({alternatives})") from e
    report: dict[str, Any] = {
        "estimate": str(estimate_path),
        "ground_truth": str(gt_path),
        "ground_truth_source": ref_desc,
        "estimate_poses": len(est),
        "ground_truth_poses": len(ref),
        "dropped_outside_gt": assoc.dropped_outside,
        "dropped_gt_gap": assoc.dropped_gap,
        "max_gap_s": gap,
    }
    report.update(res.to_dict())
    report["path_length_m"] = res.reference.path_length_m()
    if rpe:
        report["rpe"] = rpe_kitti(est, ref, step=rpe_step, association=assoc).to_dict()
    report["skipped"] = {"estimate": est_skips.as_dict(), "ground_truth": gt_skips.as_dict()}
    if plot:
        from gpsvwo.errors import GpsvwoError
        from gpsvwo.evaluation.plots import plot_ate

        try:
            report["plot"] = str(plot_ate(plot, res, label="estimate"))
        except OSError as exc:
            raise GpsvwoError(f"cannot write the plot {plot}: {exc}") from exc
    return report


def _span(traj: Any) -> str:
    """``"N poses, t0 to t1 s"`` of a non-empty trajectory."""
    return (f"{len(traj)} poses, {traj.stamps_ns[0] * 1e-9:.3f} to "
            f"{traj.stamps_ns[-1] * 1e-9:.3f} s")


def _f(v: Any, spec: str = ".3f") -> str:
    if v is None or (isinstance(v, float) and not math.isfinite(v)):
        return "n/a"
    return format(v, spec)


def format_report(r: dict[str, Any]) -> str:
    """Human-readable text of an :func:`evaluate` report."""
    lines = [
        f"estimate      {r['estimate']}  ({r['estimate_poses']} poses)",
        f"ground truth  {r['ground_truth_source']}  ({r['ground_truth_poses']} poses, "
        f"{_f(r['path_length_m'] / 1000.0)} km matched)",
        f"matched       {r['matched']} poses  (dropped: {r['dropped_outside_gt']} outside the "
        f"ground truth, {r['dropped_gt_gap']} in gaps > {r['max_gap_s']:g} s)",
        f"alignment     {r['alignment']}"
        + (f" (--align {r['alignment_requested']} was degenerate)"
           if r.get("alignment_requested", r["alignment"]) != r["alignment"] else "")
        + f"  (rotation {_f(r['alignment_rotation_deg'])} deg, "
        f"yaw {_f(r['alignment_yaw_deg'])} deg, t = "
        f"[{', '.join(_f(v) for v in r['alignment_t_m'])}] m"
        + (f", scale {r['alignment_scale']:.6f}" if r['alignment'] == "sim3" else "") + ")",
    ]
    if r.get("alignment_warning"):
        lines.append(f"warning       {r['alignment_warning']}")
    lines += [
        "",
        f"ATE [m]   rmse {_f(r['ate_rmse_m'])}   mean {_f(r['ate_mean_m'])}   median "
        f"{_f(r['ate_median_m'])}   max {_f(r['ate_max_m'])}   std {_f(r['ate_std_m'])}",
        f"ATE horizontal (east/north) rmse {_f(r.get('ate_horizontal_rmse_m'))} m",
        f"ATE rot   rmse {_f(r['ate_rot_rmse_deg'])} deg",
    ]
    rpe = r.get("rpe")
    if rpe is not None:
        lines.append("")
        lines.append(f"RPE (KITTI, {rpe['segments']} segments)   translation "
                     f"{_f(rpe['rpe_t_err_pct'])} %   rotation "
                     f"{_f(rpe['rpe_r_err_deg_per_m'], '.5f')} deg/m")
        for row in rpe["per_length"]:
            lines.append(f"  {row['length_m']:>5.0f} m  {row['count']:>6} segments  "
                         f"{_f(row['t_err_pct']):>8} %  {_f(row['r_err_deg_per_m'], '.5f'):>9}"
                         " deg/m")
    for which, counts in r["skipped"].items():
        for reason, n in counts.items():
            lines.append(f"skipped {which}: {n} x {reason}")
    if r.get("plot"):
        lines.append(f"plot          {r['plot']}")
    return "\n".join(lines)


def run(args: argparse.Namespace) -> int:
    """Execute ``gpsvwo eval`` from parsed arguments; returns the exit code (0).

    Errors are raised as :class:`gpsvwo.errors.GpsvwoError` for the CLI to report.
    """
    report = evaluate(args.estimate, args.gt, align=args.align, rpe=args.rpe,
                      rpe_step=args.rpe_step, max_gap_s=args.max_gap, config=args.config,
                      strict=args.strict, plot=args.plot)
    if args.json:
        if report.get("alignment_warning"):
            print(f"gpsvwo eval: warning: {report['alignment_warning']}", file=sys.stderr)
        print(json.dumps(report, indent=2, allow_nan=False))
    else:
        print(format_report(report))
    return 0
