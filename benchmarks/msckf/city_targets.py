"""Issue 5's targets on simulated ``city`` drives with KAIST-like GPS.

1. ATE (SE(3)-aligned RMSE, as the paper's Table I) of GPS, VWO, GPS-VWO-fixed and GPS-VWO
   (camera: the simulator's feature-level tracks), and the ratio GPS-VWO / GPS (target
   <= 0.5; the paper's Table I has a mean of 0.48). GPS-VWO without the camera (wheel + GPS)
   is reported as well.
2. The median ms per frame: feature-level (the runs of 1.), and WITH tracking of rendered
   1280x560 images (``gpsvwo simulate --images``, a short drive, the KLT tracker): decoding +
   tracking + the filter, per camera frame, as ``metrics.json`` measures it.

The simulator's default wheels are ideal (the written calibration is exact, no slip), which
makes VWO unrealistically good. Every drive is therefore run three times: ``ideal`` wheels;
``calib``: the calibration file states the left wheel diameter 0.5 % too large and the
wheelbase 1 % too large; ``calib+slip``: the same, and the wheels slip in bursts (2 per km
of 0.3-1.5 s with 2-10 % extra or missing rotation of one or both wheels: the simulator's
default burst model). These values were chosen as plausible for a car before any run (tyre
pressure and load change the rolling radius by tenths of a percent; the effective track
width of the contact patches is uncertain by about a centimetre; slip bursts stand for wet
paint, manhole covers, hard braking) and were NOT tuned to the estimator. ``--decompose``
adds VWO with and without the camera on seed 1 with each error alone.

Writes ``benchmarks/results/msckf_city_targets.json`` and ``msckf_city_targets.png``.

    python benchmarks/msckf/city_targets.py [--seeds 1 2 3] [--wheels ideal calib calib+slip]
        [--images-duration-s 90] [--skip-images] [--decompose] [--merge] [--work DIR]
        [--results FILE] [--combine PART.json ...]

``--merge`` keeps the drives, image timing and decomposition already in the results file
and replaces only what this invocation ran. Parts can run in parallel: each with
``--results /tmp/part_X.json`` (its own file), then ``--combine /tmp/part_*.json`` merges
their drives into the results file (with ``--merge``: into what it already holds) and
recomputes the summary and the figure without running anything.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))

import numpy as np  # noqa: E402
from _common import (  # noqa: E402
    DEFAULT_WORK,
    RESULTS,
    backend_summary,
    figure,
    load_now,
    machine,
    run,
    save_png,
    simulate_drive,
    write_json,
)

CALIB_ERRORS = {"written_left_diameter_scale": 1.005, "written_wheelbase_scale": 1.01}
WHEELS = {
    "ideal": {},
    "calib": {"wheel": dict(CALIB_ERRORS)},
    "calib+slip": {"wheel": {**CALIB_ERRORS, "slip_bursts_per_km": 2.0}},
}
METHODS = (("VWO", {"variant": "vwo"}),
           ("GPS-VWO-fixed", {"variant": "gps-vwo-fixed"}),
           ("GPS-VWO", {"variant": "gps-vwo"}),
           ("GPS-VWO (no camera)", {"variant": "gps-vwo", "use_camera": False}))


def drive_runs(work: Path, seed: int, wheels: str, methods: list[str] | None = None) -> dict:
    folder, desc = simulate_drive(work, f"city_kaist_s{seed}_{wheels}", "city", seed,
                                  WHEELS[wheels])
    desc["command"] = f"gpsvwo simulate --scenario city --seed {seed}" + (
        " --config wheel_errors.yaml" if WHEELS[wheels] else "")
    out: dict = {"drive": desc, "methods": {}}
    for label, kw in METHODS:
        if methods is not None and label not in methods:
            continue
        t0 = time.perf_counter()
        res = run(folder, **kw)
        r = backend_summary(res)
        r["wall_s"] = time.perf_counter() - t0
        r["load"] = load_now()
        out["methods"][label] = r
        out["gps_ate_m"] = res.metrics.get("gps_ate_rmse_m")
        print(f"seed {seed} {wheels:6s} {label:20s} ATE {r['ate_rmse_m']:.2f} m "
              f"(GPS {out['gps_ate_m']:.2f} m)  ms/frame {r['ms_per_frame_median']:.1f}  "
              f"fixes used {r['gps_used']} rejected {r['gps_rejected']}  "
              f"final yaw err {r['final_yaw_error_deg']:+.2f}°", flush=True)
    return with_ratios(out)


def with_ratios(out: dict) -> dict:
    """Add the ratios to the GPS ATE of the methods that ran."""
    g = out.get("gps_ate_m")
    for key, label in (("ratio_gps_vwo_to_gps", "GPS-VWO"),
                       ("ratio_fixed_to_gps", "GPS-VWO-fixed")):
        if g and label in out["methods"]:
            out[key] = out["methods"][label]["ate_rmse_m"] / g
    return out


def images_timing(work: Path, seed: int, duration_s: float) -> dict:
    t0 = time.perf_counter()
    folder, desc = simulate_drive(work, f"city_images_s{seed}_{duration_s:g}s", "city", seed,
                                  {"trajectory": {"duration_s": duration_s}}, images=True)
    desc["command"] = (f"gpsvwo simulate --scenario city --seed {seed} --images "
                       f"--duration-s {duration_s:g}")
    sim_s = time.perf_counter() - t0
    out: dict = {"drive": desc, "simulate_or_reuse_s": sim_s}
    for label, kw in (("GPS-VWO, KLT on 1280x560 images", {"tracker": "klt"}),
                      ("GPS-VWO, feature-level (same drive)", {"tracker": "sim"})):
        load0 = load_now()
        res = run(folder, variant="gps-vwo", **kw)
        r = backend_summary(res)
        r["load_before_after"] = [load0, load_now()]
        r["backend_keyframe_ms"] = res.diagnostics["backend"]["timing_ms"]["keyframe"]
        r["backend_visual_update_ms"] = res.diagnostics["backend"]["timing_ms"][
            "visual_update"]
        out[label] = r
        print(f"{label}: ms/frame median {r['ms_per_frame_median']:.1f} "
              f"(p99 {r['ms_per_frame_p99']:.1f}; filter keyframe median "
              f"{r['backend_keyframe_ms']['median']:.1f} ms), ATE {r['ate_rmse_m']:.2f} m, "
              f"GPS {r['gps_ate_rmse_m']:.2f} m", flush=True)
    return out


def decompose(work: Path, seed: int = 1) -> dict:
    """VWO with and without the camera with each wheel error alone (seed 1)."""
    cases = {"left diameter +0.5 %": {"written_left_diameter_scale": 1.005},
             "wheelbase +1 %": {"written_wheelbase_scale": 1.01},
             "slip bursts 2/km": {"slip_bursts_per_km": 2.0}}
    out = {}
    for name, wheel in cases.items():
        folder, desc = simulate_drive(work, f"decomp_s{seed}_" + "_".join(
            f"{k}{v:g}" for k, v in wheel.items()), "city", seed, {"wheel": wheel})
        row: dict = {"wheel": wheel}
        for label, kw in (("VWO", {"variant": "vwo"}),
                          ("VWO (no camera)", {"variant": "vwo", "use_camera": False}),
                          ("GPS-VWO", {"variant": "gps-vwo"})):
            res = run(folder, **kw)
            r = backend_summary(res)
            r["features_rejected"] = res.diagnostics["backend"].get("features_rejected")
            row[label] = r
            print(f"decompose seed {seed} {name:22s} {label:16s} ATE {r['ate_rmse_m']:.2f} m",
                  flush=True)
        out[name] = row
    return out


def plot(drives: dict, path: Path) -> Path:
    fig = figure(15.0, 3.8)
    for k, wheels in enumerate(WHEELS):
        ax = fig.add_subplot(1, len(WHEELS), k + 1)
        keys = sorted(d for d in drives if d.endswith(f"/{wheels}"))
        labels = ["GPS"] + [m for m, _ in METHODS]
        w = 0.8 / len(labels)
        for j, lab in enumerate(labels):
            vals = [drives[d]["gps_ate_m"] if lab == "GPS" else
                    drives[d]["methods"].get(lab, {}).get("ate_rmse_m", np.nan)
                    for d in keys]
            ax.bar(np.arange(len(keys)) + (j - len(labels) / 2 + 0.5) * w, vals, w,
                   label=lab, color="0.6" if lab == "GPS" else f"C{j - 1}")
        ax.set_xticks(np.arange(len(keys)), [d.split("/")[0] for d in keys])
        ax.set_yscale("log")
        ax.set_ylabel("ATE (SE(3)-aligned) [m]")
        ax.set_title(f"city, KAIST-like GPS, {wheels} wheels")
        ax.grid(True, axis="y", lw=0.3, which="both")
        if k == 0:
            fig.legend(*ax.get_legend_handles_labels(), loc="outside lower center", ncol=5,
                       fontsize=8)
    return save_png(fig, path, dpi=90)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", type=int, nargs="+", default=[1, 2, 3])
    ap.add_argument("--images-duration-s", type=float, default=90.0)
    ap.add_argument("--images-seed", type=int, default=1)
    ap.add_argument("--skip-images", action="store_true")
    ap.add_argument("--wheels", nargs="+", choices=tuple(WHEELS), default=list(WHEELS))
    ap.add_argument("--decompose", action="store_true")
    ap.add_argument("--merge", action="store_true")
    ap.add_argument("--work", type=Path, default=DEFAULT_WORK)
    ap.add_argument("--results", type=Path, default=RESULTS / "msckf_city_targets.json")
    ap.add_argument("--combine", type=Path, nargs="+", default=None)
    ap.add_argument("--methods", nargs="+", choices=[m for m, _ in METHODS], default=None,
                    help="run only these (parts; --combine merges them per drive)")
    args = ap.parse_args(argv)
    t_start = time.perf_counter()
    path = args.results
    result: dict = {"drives": {}}
    if args.merge and path.exists():
        result = json.loads(path.read_text())
    result.update({"what": "issue 5 targets on simulated city drives, KAIST-like GPS",
                   "wheel_variants": WHEELS})
    result.setdefault("invocations", []).append({"machine_at_start": machine(), "argv": argv
                                                 if argv is not None else sys.argv[1:]})
    if args.combine:
        seen: set[str] = set()
        for part in args.combine:
            pr = json.loads(part.read_text())
            for key, d in pr["drives"].items():
                if key in seen:              # another part of the same drive: its methods
                    result["drives"][key]["methods"].update(d["methods"])
                else:                        # the first part replaces the drive
                    result["drives"][key] = d
                seen.add(key)
                with_ratios(result["drives"][key])
            result["invocations"][-1].setdefault("combined", []).append(
                {"part": str(part), "invocations": pr.get("invocations")})
        args.skip_images = True
    else:
        for seed in args.seeds:
            for wheels in args.wheels:
                result["drives"][f"seed {seed}/{wheels}"] = drive_runs(args.work, seed, wheels,
                                                                       args.methods)
    summ = {}
    for wheels in WHEELS:
        ds = [v for k, v in result["drives"].items() if k.endswith(f"/{wheels}")]
        if not ds:
            continue
        ds = [d for d in ds if "ratio_gps_vwo_to_gps" in d and "ratio_fixed_to_gps" in d]
        if not ds:
            continue
        summ[wheels] = {
            "drives": [k for k, v in result["drives"].items() if v in ds],
            "gps_ate_m": [d["gps_ate_m"] for d in ds],
            **{f"{m}_ate_m": [d["methods"].get(m, {}).get("ate_rmse_m") for d in ds]
               for m, _ in METHODS},
            "ratio_gps_vwo_to_gps": [d["ratio_gps_vwo_to_gps"] for d in ds],
            "ratio_gps_vwo_to_gps_mean": float(np.mean([d["ratio_gps_vwo_to_gps"]
                                                        for d in ds])),
            "ratio_fixed_to_gps_mean": float(np.mean([d["ratio_fixed_to_gps"] for d in ds])),
            "target_ratio_le_0.5_met": bool(np.mean([d["ratio_gps_vwo_to_gps"]
                                                     for d in ds]) <= 0.5),
            "ms_per_frame_median_feature_level": [d["methods"]["GPS-VWO"]["ms_per_frame_median"]
                                                  for d in ds],
        }
    result["summary"] = summ
    if args.decompose:
        result["decomposition_seed1"] = decompose(args.work)
    if not args.skip_images:
        result["images"] = images_timing(args.work, args.images_seed, args.images_duration_s)
    result["invocations"][-1].update({"machine_at_end": machine(),
                                      "wall_s": time.perf_counter() - t_start})
    result["command"] = ("python benchmarks/msckf/city_targets.py --seeds 1 2 3 --decompose "
                         "--images-duration-s 90  (or in parts with --merge)")
    png = plot(result["drives"], path.with_suffix(".png"))
    result["png"] = (str(png.relative_to(RESULTS.parents[1])) if png.is_relative_to(
        RESULTS.parents[1]) else str(png))
    write_json(path, result)
    for wheels, s in summ.items():
        print(f"{wheels}: GPS-VWO/GPS mean ratio {s['ratio_gps_vwo_to_gps_mean']:.2f} "
              f"(target <= 0.5: {'met' if s['target_ratio_le_0.5_met'] else 'MISSED'})")
    return 0


if __name__ == "__main__":
    sys.exit(main())
