"""Paper Fig. 3: distance error over time of GPS, VWO and GPS-VWO from initial yaw errors.

As the paper's Sec. V-A: GPS = truth + N(0, diag(1, 1, 4)) m² (the simulator's ``white``
model), and the extrinsic starts from the TRUE R_E_V with the yaw off by 70° and by 120°
(``--init-yaw-error-deg``). VWO (``variant: vwo``) keeps that wrong extrinsic, so its error
in E grows with the distance from the start; GPS-VWO (``variant: gps-vwo``, the 1-DoF yaw
online) corrects it. The distance error is measured in E without any alignment: for the
estimates against the true O, for the GPS fixes against the true antenna.

Drive (default): ``gpsvwo simulate --scenario city --gps-model white --seed 1
--duration-s 300`` (feature-level camera, ideal wheels).

Writes ``benchmarks/results/msckf_fig3.png`` and ``msckf_fig3.json``.

    python benchmarks/msckf/fig3_distance_error.py [--duration-s 300] [--seed 1] [--work DIR]
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))

import numpy as np  # noqa: E402
from _common import (  # noqa: E402
    DEFAULT_WORK,
    RESULTS,
    antenna_truth,
    backend_summary,
    figure,
    gps_trajectory,
    ground_truth,
    load_now,
    machine,
    run,
    save_png,
    simulate_drive,
    write_json,
)

YAW_ERRORS = (70.0, 120.0)


def stats(e: np.ndarray) -> dict[str, float]:
    return {"rmse_m": float(np.sqrt(np.mean(e**2))), "mean_m": float(np.mean(e)),
            "median_m": float(np.median(e)), "max_m": float(np.max(e))}


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--duration-s", type=float, default=300.0)
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--work", type=Path, default=DEFAULT_WORK)
    args = ap.parse_args(argv)

    from gpsvwo.datasets import open_dataset
    from gpsvwo.evaluation.metrics import ate, distance_error_series

    t_start = time.perf_counter()
    folder, desc = simulate_drive(args.work, f"fig3_city_white_s{args.seed}_"
                                  f"{args.duration_s:g}s", "city", args.seed,
                                  {"trajectory": {"duration_s": args.duration_s}},
                                  gps_model="white")
    desc["command"] = (f"gpsvwo simulate --scenario city --gps-model white --seed {args.seed} "
                       f"--duration-s {args.duration_s:g}")
    gt = ground_truth(folder)
    t0 = int(gt.stamps_ns[0])
    p_O_G = open_dataset(folder).calibration.p_O_G
    gps = gps_trajectory(folder)
    s_gps = distance_error_series(gps, antenna_truth(gt, p_O_G), "none", t0_ns=t0)
    series = {}
    out: dict = {"GPS": {"distance_error": stats(s_gps.error_m),
                         "ate_se3_m": ate(gps, antenna_truth(gt, p_O_G), "se3").rmse}}
    for e0 in YAW_ERRORS:
        for variant, label in (("vwo", "VWO"), ("gps-vwo", "GPS-VWO")):
            res = run(folder, variant=variant, init={"yaw_error_deg": e0})
            s = distance_error_series(res.trajectory, gt, "none", t0_ns=t0)
            key = f"{label} (yaw {e0:.0f}°)"
            series[key] = s
            out[key] = {"distance_error": stats(s.error_m), "run": backend_summary(res),
                        "load": load_now()}
            if variant == "gps-vwo":
                # how often GPS-VWO beats the raw fix nearest in time
                g = np.interp(s.time_s, s_gps.time_s, s_gps.error_m)
                out[key]["fraction_of_time_below_gps"] = float(np.mean(s.error_m < g))
                late = s.time_s >= 30.0
                out[key]["distance_error_after_30s"] = stats(s.error_m[late])
            print(f"{key}: RMSE {out[key]['distance_error']['rmse_m']:.2f} m, "
                  f"max {out[key]['distance_error']['max_m']:.1f} m", flush=True)
    print(f"GPS: RMSE {out['GPS']['distance_error']['rmse_m']:.2f} m", flush=True)

    fig = figure(12.0, 4.2)
    for k, e0 in enumerate(YAW_ERRORS):
        ax = fig.add_subplot(1, 2, k + 1)
        ax.plot(s_gps.time_s, s_gps.error_m, ".", ms=1.5, color="0.55", label="GPS")
        for label, c in (("VWO", "C0"), ("GPS-VWO", "C3")):
            s = series[f"{label} (yaw {e0:.0f}°)"]
            ax.plot(s.time_s, s.error_m, lw=1.1, color=c, label=label)
        ax.set_yscale("log")
        ax.set_ylim(0.05, None)
        ax.set_xlabel("time [s]")
        ax.set_ylabel("distance error in E [m]")
        ax.set_title(f"initial yaw error {e0:.0f}°")
        ax.grid(True, lw=0.3, which="both")
        ax.legend(fontsize=8, loc="lower right")
    fig.suptitle("Fig. 3 reproduction: simulated city drive, white GPS N(0, diag(1,1,4)), "
                 "no alignment", fontsize=10)
    png = save_png(fig, RESULTS / "msckf_fig3.png", dpi=90)
    write_json(RESULTS / "msckf_fig3.json", {
        "what": "paper Fig. 3: distance error in E (no alignment) over time",
        "drive": desc, "machine": machine(), "wall_s_total": time.perf_counter() - t_start,
        "command": f"python benchmarks/msckf/fig3_distance_error.py --duration-s "
                   f"{args.duration_s:g} --seed {args.seed}",
        "png": str(png.relative_to(RESULTS.parents[1])), "methods": out})
    return 0


if __name__ == "__main__":
    sys.exit(main())
