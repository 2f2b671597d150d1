"""Plaza1 (real wheel odometry, RTK ground truth, simulated white GPS): the MSCKF variants.

Converts ``../shared/data/plaza1_wheel`` with ``plaza1_to_kaist.py`` (GPS = RTK truth +
N(0, diag(1, 1, 4)) m², seed 0) and runs, as ``gpsvwo run OUT --no-camera`` does:

* ``vwo``, ``gps-vwo-fixed`` and ``gps-vwo`` from the GPS alignment (the normal start);
* ``gps-vwo`` from the true extrinsic with the yaw 120° off (``--init-yaw-error-deg 120``)
  and -120°: the yaw convergence on real odometry.

Reports the ATE (SE(3)-aligned RMSE) of GPS, VWO, GPS-VWO-fixed and GPS-VWO, their ratios to
the GPS ATE, and the yaw error over time (truth: V = O at the first keyframe, from the RTK
track). Writes ``benchmarks/results/real_plaza1.json`` and ``real_plaza1.png``. Skips
(exit 0) when the data are absent.

    python benchmarks/real/run_plaza1.py [--duration-s D] [--work DIR]
"""

from __future__ import annotations

import argparse
import math
import sys
import time
from pathlib import Path

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE))
sys.path.insert(0, str(HERE.parent / "msckf"))

import numpy as np  # noqa: E402
from _common import (  # noqa: E402
    DEFAULT_WORK,
    RESULTS,
    antenna_truth,
    backend_summary,
    converge_time,
    figure,
    gps_trajectory,
    ground_truth,
    machine,
    run,
    save_png,
    wrap_deg,
    write_json,
)
from plaza1_to_kaist import P_O_G, PLAZA1, convert  # noqa: E402


def true_yaw_deg(res) -> float | None:
    """True yaw of R_E_V, from the run's final yaw error (V = O at the first keyframe)."""
    m = res.metrics
    if "final_yaw_error_deg" not in m or not len(res.extrinsic.stamps_ns):
        return None
    return math.degrees(res.extrinsic.ypr_rad[-1, 0]) - m["final_yaw_error_deg"]


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--duration-s", type=float, default=None, help="default: all 1933 s")
    ap.add_argument("--seed", type=int, default=0, help="GPS noise seed of the converter")
    ap.add_argument("--work", type=Path, default=DEFAULT_WORK)
    args = ap.parse_args(argv)
    if not (PLAZA1 / "Plaza1_DR.txt").exists():
        print(f"Plaza1 not found in {PLAZA1}: skipped")
        return 0
    from gpsvwo.evaluation.metrics import ate, distance_error_series

    t_start = time.perf_counter()
    dur = "all" if args.duration_s is None else f"{args.duration_s:g}s"
    folder = args.work / f"plaza1_{dur}_seed{args.seed}"
    if not (folder / "sensor_data" / "data_stamp.csv").exists():
        facts = convert(folder, duration_s=args.duration_s, seed=args.seed)
    else:
        facts = None
    gt = ground_truth(folder)
    gps = gps_trajectory(folder)
    gps_ate = ate(gps, antenna_truth(gt, P_O_G), "se3").rmse
    t0 = int(gt.stamps_ns[0])
    runs = {}
    series: dict = {}
    aligned = {}
    # The robot stands still for the first ~48 s: the wheel model's additive noise lets V's
    # heading random-walk meanwhile, which is what the perturbed start then fights. The
    # same two starts are also run on the data from the first motion on.
    from plaza1_to_kaist import first_motion_s

    moving = first_motion_s()
    start2 = max(0.0, math.floor(moving) - 1.0)
    folder2 = args.work / f"plaza1_from{start2:g}s_{dur}_seed{args.seed}"
    if not (folder2 / "sensor_data" / "data_stamp.csv").exists():
        convert(folder2, start_s=start2, duration_s=args.duration_s, seed=args.seed)
    gt2 = ground_truth(folder2)
    cases = [("VWO", folder, {"variant": "vwo"}),
             ("GPS-VWO-fixed", folder, {"variant": "gps-vwo-fixed"}),
             ("GPS-VWO", folder, {"variant": "gps-vwo"}),
             ("GPS-VWO from yaw +120°", folder, {"variant": "gps-vwo",
                                                 "init": {"yaw_error_deg": 120.0}}),
             ("GPS-VWO from yaw -120°", folder, {"variant": "gps-vwo",
                                                 "init": {"yaw_error_deg": -120.0}}),
             ("from yaw +120° (after the standstill)", folder2,
              {"variant": "gps-vwo", "init": {"yaw_error_deg": 120.0}}),
             ("from yaw -120° (after the standstill)", folder2,
              {"variant": "gps-vwo", "init": {"yaw_error_deg": -120.0}})]
    for label, fold, kw in cases:
        res = run(fold, use_camera=False, **kw)
        r = backend_summary(res)
        r["ratio_to_gps_ate"] = r["ate_rmse_m"] / gps_ate
        ty = true_yaw_deg(res)
        ext = res.extrinsic
        if ty is not None and "init" in kw:
            init = res.diagnostics["backend"]["init"]
            t = np.concatenate([[0.0], (ext.stamps_ns - init["stamp_ns"]) * 1e-9])
            err = wrap_deg(np.concatenate([[init["yaw_deg"]],
                                           np.degrees(ext.ypr_rad[:, 0])]) - ty)
            sig = np.concatenate([[180 / math.sqrt(3)], np.degrees(ext.sigma_rad[:, 0])])
            r["yaw"] = {"true_yaw_deg": ty, "final_error_deg": float(err[-1]),
                        "final_sigma_deg": float(sig[-1]),
                        "within_5deg_after_s": converge_time(t, err, 5.0),
                        "within_2deg_after_s": converge_time(t, err, 2.0),
                        "error_at_s": {str(s): float(np.interp(s, t, err))
                                       for s in (10, 30, 60, 120, 300, 600)
                                       if s <= t[-1]}}
            series[label] = (t, err, sig)
        elif ty is not None:
            r["yaw_true_deg"] = ty
        r["data_start_s"] = 0.0 if fold == folder else start2
        runs[label] = r
        if fold == folder:
            aligned[label] = ate(res.trajectory, gt, "se3").aligned
            series.setdefault("dist", {})[label] = distance_error_series(
                res.trajectory, gt, "se3", t0_ns=t0)
        y = r.get("yaw", {})
        print(f"{label:24s} ATE {r['ate_rmse_m']:.3f} m (x{r['ratio_to_gps_ate']:.2f} GPS)"
              f"  final yaw err {r['final_yaw_error_deg']:+.2f}° σ {r['final_yaw_sigma_deg']}"
              + (f"  within 2° after {y.get('within_2deg_after_s')} s" if y else ""),
              flush=True)
    print(f"GPS ATE {gps_ate:.3f} m")

    fig = figure(13.0, 4.2)
    ax = fig.add_subplot(1, 3, 1)
    ax.plot(gt.p_A_B[:, 0], gt.p_A_B[:, 1], "k", lw=1.4, label="RTK truth")
    for label, c in (("VWO", "C0"), ("GPS-VWO", "C3")):
        tr = aligned[label]
        ax.plot(tr.p_A_B[:, 0], tr.p_A_B[:, 1], color=c, lw=0.9, label=f"{label} (aligned)")
    ax.legend(fontsize=7)
    ax.set_title("top view")
    ax.set_aspect("equal", adjustable="datalim")
    ax.set_xlabel("east [m]")
    ax.set_ylabel("north [m]")
    ax.grid(True, lw=0.3)
    ax2 = fig.add_subplot(1, 3, 2)
    sg = distance_error_series(gps, antenna_truth(gt, P_O_G), "se3", t0_ns=t0)
    # decimated (every 5th fix, every 10th keyframe) to keep the PNG small
    ax2.plot(sg.time_s[::5], sg.error_m[::5], ".", ms=1, color="0.6",
             label=f"GPS ({gps_ate:.2f} m)")
    for label, c in (("VWO", "C0"), ("GPS-VWO-fixed", "C2"), ("GPS-VWO", "C3")):
        s = series["dist"][label]
        ax2.plot(s.time_s[::10], s.error_m[::10], lw=0.8, color=c,
                 label=f"{label} ({runs[label]['ate_rmse_m']:.2f} m)")
    ax2.set_yscale("log")
    ax2.set_xlabel("time [s]")
    ax2.set_ylabel("error after SE(3) alignment [m]")
    ax2.set_title("position error (ATE in legend)")
    ax2.grid(True, lw=0.3, which="both")
    ax2.legend(fontsize=7)
    ax3 = fig.add_subplot(1, 3, 3)
    for label, c in (("GPS-VWO from yaw +120°", "C3"), ("GPS-VWO from yaw -120°", "C1")):
        if label in series:
            t, e, sg_ = (x[::5] for x in series[label])
            ax3.plot(t, e, color=c, lw=1.0, label=label)
            ax3.fill_between(t, e - sg_, e + sg_, color=c, alpha=0.2, lw=0)
    for label, c in (("from yaw +120° (after the standstill)", "C4"),
                     ("from yaw -120° (after the standstill)", "C9")):
        if label in series:
            t, e, sg_ = (x[::5] for x in series[label])
            ax3.plot(t, e, color=c, lw=1.0, ls="--", label=label)
    ax3.set_ylim(-130, 130)
    ax3.set_xscale("symlog", linthresh=10.0)
    ax3.set_xlim(0, None)
    ax3.set_xlabel("time since the start [s] (log beyond 10 s)")
    ax3.set_ylabel("yaw error of R_E_V [deg], ±1σ")
    ax3.set_title("yaw convergence from ±120°")
    ax3.grid(True, lw=0.3, which="both")
    ax3.legend(fontsize=7)
    fig.suptitle("Plaza1: real wheel odometry (no camera), GPS = RTK + N(0, diag(1,1,4))",
                 fontsize=10)
    png = save_png(fig, RESULTS / "real_plaza1.png", dpi=80)
    write_json(RESULTS / "real_plaza1.json", {
        "what": "Plaza1 real wheel odometry + simulated white GPS, MSCKF without camera",
        "data": str(PLAZA1), "converted": str(folder), "converter_facts": facts,
        "first_motion_s": moving, "second_conversion_start_s": start2,
        "second_conversion_gt_poses": len(gt2),
        "gps_ate_m": gps_ate, "runs": runs, "machine": machine(),
        "wall_s_total": time.perf_counter() - t_start,
        "command": "python benchmarks/real/run_plaza1.py"
                   + ("" if args.duration_s is None else f" --duration-s {args.duration_s:g}"),
        "equivalent_cli": "python benchmarks/real/plaza1_to_kaist.py P && gpsvwo run P "
                          "--no-camera --variant {vwo,gps-vwo-fixed,gps-vwo} "
                          "[--init-yaw-error-deg 120] --out R",
        "png": str(png.relative_to(RESULTS.parents[1]))})
    return 0


if __name__ == "__main__":
    sys.exit(main())
