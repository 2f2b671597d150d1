"""KITTI excerpt (real images, wheel ticks from the ground truth, left diameter +2 %): VWO
with the camera against ``--no-camera``.

Converts ``../shared/data/kitti_odometry_seq1`` with ``kitti_to_kaist.py`` (cached in the
work folder) and, as a control, a copy whose calibration states the TRUE diameters. Runs, as
``gpsvwo run OUT [--no-camera] --variant vwo`` does (camera: the KLT tracker on the decoded
Bayer PNGs):

* VWO with the camera / without, on the wrong (+2 %) and on the true calibration;
* GPS-VWO with the camera / without (wrong calibration), for reference.

The heading drift is the error of the heading change since the first pose
(``Δψ_est - Δψ_true``), which no alignment changes; the ATE is SE(3)-aligned. Writes
``benchmarks/results/real_kitti.json`` and ``real_kitti.png``; skips (exit 0) without the
data.

    python benchmarks/real/run_kitti.py [--work DIR] [--mosaic inverse|grey]
"""

from __future__ import annotations

import argparse
import json
import shutil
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
    backend_summary,
    figure,
    ground_truth,
    machine,
    run,
    save_png,
    wrap_deg,
    write_json,
)
from kitti_to_kaist import KITTI, TRUE_ENCODER, convert  # noqa: E402


def heading_deg(traj) -> np.ndarray:
    from gpsvwo.geometry import rot_from_quat, ypr_from_rot

    return np.degrees(np.unwrap([ypr_from_rot(rot_from_quat(q))[0] for q in traj.q_A_B]))


def heading_drift(est, gt) -> tuple[np.ndarray, np.ndarray]:
    """``(t_s, Δψ_est - Δψ_true)`` at the estimate's stamps inside the truth."""
    from gpsvwo.evaluation.metrics import associate

    a = associate(est, gt)
    he = heading_deg(a.estimate)
    hg = heading_deg(a.reference)
    t = (a.estimate.stamps_ns - a.estimate.stamps_ns[0]) * 1e-9
    return t, wrap_deg((he - he[0]) - (hg - hg[0]))


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--work", type=Path, default=DEFAULT_WORK)
    ap.add_argument("--mosaic", choices=("inverse", "grey"), default="inverse")
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args(argv)
    if not (KITTI / "poses.txt").exists():
        print(f"KITTI excerpt not found in {KITTI}: skipped")
        return 0
    from gpsvwo.datasets.kaist_writer import write_encoder_parameter
    from gpsvwo.evaluation.metrics import ate

    t_start = time.perf_counter()
    wrong = args.work / f"kitti_seq1_{args.mosaic}_seed{args.seed}"
    if not (wrong / "conversion.json").exists():
        if wrong.exists():
            shutil.rmtree(wrong)
        convert(wrong, seed=args.seed, mosaic=args.mosaic)
    facts = json.loads((wrong / "conversion.json").read_text())
    true = args.work / f"kitti_seq1_{args.mosaic}_seed{args.seed}_truecal"
    if not (true / "conversion.json").exists():
        if true.exists():
            shutil.rmtree(true)
        shutil.copytree(wrong, true)
        write_encoder_parameter(true / "calibration" / "EncoderParameter.txt", TRUE_ENCODER)
    gt = ground_truth(wrong)
    runs = {}
    curves = {}
    for label, folder, kw in (
            ("VWO, camera, diameter +2 %", wrong, {"variant": "vwo"}),
            ("VWO, no camera, diameter +2 %", wrong, {"variant": "vwo", "use_camera": False}),
            ("VWO, camera, true calibration", true, {"variant": "vwo"}),
            ("VWO, no camera, true calibration", true, {"variant": "vwo",
                                                        "use_camera": False}),
            ("GPS-VWO, camera, diameter +2 %", wrong, {"variant": "gps-vwo"}),
            ("GPS-VWO, no camera, diameter +2 %", wrong, {"variant": "gps-vwo",
                                                          "use_camera": False})):
        res = run(folder, **kw)
        r = backend_summary(res)
        r["frontend"] = {k: res.diagnostics["frontend"].get(k)
                         for k in ("keyframes", "keyframes_image", "gps_events")}
        r["features_rejected"] = res.diagnostics["backend"].get("features_rejected")
        t, d = heading_drift(res.trajectory, gt)
        r["heading_drift_final_deg"] = float(d[-1])
        r["heading_drift_max_abs_deg"] = float(np.max(np.abs(d)))
        a = ate(res.trajectory, gt, "se3")
        r["final_position_error_se3_m"] = float(a.errors[-1])
        runs[label] = r
        curves[label] = (t, d, a.aligned)
        print(f"{label:36s} ATE {r['ate_rmse_m']:.2f} m  heading drift final "
              f"{d[-1]:+.2f}° (max {r['heading_drift_max_abs_deg']:.2f}°)  features used "
              f"{r['features_used']}  visual updates {r['visual_updates']}", flush=True)
    w, n = runs["VWO, camera, diameter +2 %"], runs["VWO, no camera, diameter +2 %"]
    verdict = {
        "vwo_ate_camera_m": w["ate_rmse_m"], "vwo_ate_no_camera_m": n["ate_rmse_m"],
        "heading_drift_camera_deg": w["heading_drift_final_deg"],
        "heading_drift_no_camera_deg": n["heading_drift_final_deg"],
        "fraction_of_heading_drift_removed": 1.0 - abs(w["heading_drift_final_deg"])
        / max(abs(n["heading_drift_final_deg"]), 1e-9),
        "fraction_of_ate_removed": 1.0 - w["ate_rmse_m"] / n["ate_rmse_m"],
    }
    fig = figure(12.0, 4.2)
    ax = fig.add_subplot(1, 2, 1)
    ax.plot(gt.p_A_B[:, 0], gt.p_A_B[:, 1], "k", lw=1.6, label="ground truth")
    for label, c in (("VWO, camera, diameter +2 %", "C3"), ("VWO, no camera, diameter +2 %",
                                                           "C0"),
                     ("VWO, camera, true calibration", "C2")):
        tr = curves[label][2]
        ax.plot(tr.p_A_B[:, 0], tr.p_A_B[:, 1], color=c, lw=1.0,
                label=f"{label} ({runs[label]['ate_rmse_m']:.2f} m)")
    ax.set_aspect("equal", adjustable="datalim")
    ax.set_xlabel("east [m]")
    ax.set_ylabel("north [m]")
    ax.set_title("top view, SE(3)-aligned (ATE in legend)")
    ax.grid(True, lw=0.3)
    ax.legend(fontsize=7)
    ax2 = fig.add_subplot(1, 2, 2)
    for k, label in enumerate(runs):
        t, d, _ = curves[label]
        ax2.plot(t, d, lw=1.0, color=f"C{k}", ls="-" if "camera," in label and "no camera"
                 not in label else "--", label=label)
    ax2.set_xlabel("time [s]")
    ax2.set_ylabel("heading change error [deg]")
    ax2.set_title("heading drift since the first frame")
    ax2.grid(True, lw=0.3)
    ax2.legend(fontsize=6)
    fig.suptitle(f"KITTI excerpt: {facts['frames']} real frames, {facts['length_m']:.0f} m in "
                 f"{facts['duration_s']:.1f} s; wheel ticks from the truth, left diameter "
                 "stated +2 %", fontsize=10)
    png = save_png(fig, RESULTS / "real_kitti.png", dpi=90)
    write_json(RESULTS / "real_kitti.json", {
        "what": "KITTI excerpt: VWO with the camera vs without, left wheel diameter +2 %",
        "conversion": facts, "runs": runs, "verdict": verdict, "machine": machine(),
        "wall_s_total": time.perf_counter() - t_start,
        "command": f"python benchmarks/real/run_kitti.py --mosaic {args.mosaic}",
        "equivalent_cli": "python benchmarks/real/kitti_to_kaist.py K && gpsvwo run K "
                          "--variant vwo [--no-camera] --out R",
        "png": str(png.relative_to(RESULTS.parents[1]))})
    print(json.dumps({k: round(v, 3) for k, v in verdict.items()}))
    return 0


if __name__ == "__main__":
    sys.exit(main())
