"""Paper Fig. 2: the V→E extrinsic rotation converging from large initial errors, with 1σ.

The paper's Sec. V-A: GPS = ground truth + N(0, diag(1, 1, 4)) m²; the extrinsic starts from
the TRUE R_E_V perturbed by an initial error, with a large sigma (``--init-*-error-deg``):

* (a) the 1-DoF yaw from initial errors in [-170°, 170°];
* (b) the 1-DoF pitch (``extrinsic: pitch``) from [-80°, 80°];
* (c) the 1-DoF roll (``extrinsic: roll``) from [-80°, 80°];
* (d) the 3-DoF rotation (``extrinsic: 3dof``) from the perturbation [20°, 0, 0] (yaw,
  pitch, roll).

Drives (``--drive``):

* ``sim`` (default): a feature-level simulated city drive (``gpsvwo simulate --scenario city
  --gps-model white --duration-s 120 --seed 1``): ideal wheels, the simulator's camera
  features, the paper's white GPS;
* ``plaza1``: the real Plaza1 wheel odometry (``benchmarks/real/plaza1_to_kaist.py``, GPS =
  RTK + N(0, diag(1, 1, 4))), no camera.

Writes ``benchmarks/results/msckf_fig2[_plaza1].png`` and ``.json``: per run the initial,
final and largest-after-30-s error, the final sigma and the time after which the error stays
within 2°.

    python benchmarks/msckf/fig2_extrinsic_convergence.py [--drive sim|plaza1|both]
        [--duration-s 120] [--seed 1] [--n 9] [--work DIR]
"""

from __future__ import annotations

import argparse
import math
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))

import numpy as np  # noqa: E402
from _common import (  # noqa: E402
    DEFAULT_WORK,
    RESULTS,
    SHARED_DATA,
    backend_summary,
    converge_time,
    figure,
    load_now,
    machine,
    run,
    save_png,
    simulate_drive,
    wrap_deg,
    write_json,
)

from gpsvwo.backends.msckf.config import MsckfConfig  # noqa: E402  (after _common: sys.path)

ANGLES = ("yaw", "pitch", "roll")
RANGES = {"yaw": 170.0, "pitch": 80.0, "roll": 80.0}


GPS_BIAS = False


def prepare(drive: str, work: Path, duration_s: float, seed: int) -> tuple[Path, dict, bool]:
    """The data set folder, a description, and whether the camera is used."""
    if drive == "sim":
        folder, summ = simulate_drive(work, f"fig2_city_white_s{seed}_{duration_s:g}s", "city",
                                      seed, {"trajectory": {"duration_s": duration_s}},
                                      gps_model="white")
        summ["command"] = (f"gpsvwo simulate --scenario city --gps-model white --seed {seed} "
                           f"--duration-s {duration_s:g}")
        return folder, summ, True
    sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "real"))
    from plaza1_to_kaist import PLAZA1, convert, first_motion_s

    if not (PLAZA1 / "Plaza1_DR.txt").exists():
        raise FileNotFoundError(PLAZA1)
    # from 1 s before the robot first moves (it stands still for ~45 s at the start; see
    # run_plaza1.py for what that standstill does to a perturbed start)
    start = max(0.0, math.floor(first_motion_s()) - 1.0)
    folder = work / f"fig2_plaza1_from{start:g}s_{duration_s:g}s_seed{seed}"
    if not (folder / "sensor_data" / "data_stamp.csv").exists():
        facts = convert(folder, start_s=start, duration_s=duration_s, seed=seed)
    else:
        facts = {}
    return folder, {"folder": str(folder), "source": "Plaza1 (real wheel odometry, RTK GT)",
                    "start_s": start, "duration_s": duration_s,
                    "gps": "GT + N(0, diag(1,1,4))", **facts,
                    "command": f"plaza1_to_kaist.py OUT --start-s {start:g} --duration-s "
                               f"{duration_s:g} --seed {seed}"}, False


def one_run(folder: Path, camera: bool, extrinsic: str, errors: dict[str, float]) -> dict:
    kw = {"init": {f"{a}_error_deg": v for a, v in errors.items()}}
    t0 = time.perf_counter()
    # the paper's Sec. V-A GPS is white with an honest covariance: the GPS bias state is off
    # (GPS_BIAS; --gps-bias turns it on to show what it does to a large initial error)
    res = run(folder, use_camera=camera, extrinsic=extrinsic,
              **({} if GPS_BIAS else {"gps": {"bias.tau_s": 0.0}}), **kw)
    wall = time.perf_counter() - t0
    init = res.diagnostics["backend"]["init"]
    true = np.array([init["yaw_deg"], init["pitch_deg"], init["roll_deg"]]) - np.array(
        init["error_deg"])
    ext = res.extrinsic
    # the curve starts at the initialization (the first fix): the initial error and sigma,
    # then the value after every keyframe
    t_init = int(init["stamp_ns"])
    ypr0 = np.radians([init["yaw_deg"], init["pitch_deg"], init["roll_deg"]])
    active = [i for i in range(3) if np.any(np.isfinite(ext.sigma_rad[:, i]))]
    sig0 = np.full(3, np.nan)
    sig0[active] = MsckfConfig().init.perturbed_sigma_deg
    t = np.concatenate([[0.0], (ext.stamps_ns - t_init) * 1e-9])
    err = wrap_deg(np.degrees(np.vstack([ypr0, ext.ypr_rad])) - true[None, :])
    sig = np.vstack([sig0, np.degrees(ext.sigma_rad)])
    out = {"extrinsic": extrinsic, "initial_error_deg": errors, "true_ypr_deg": true,
           "wall_s": wall, "load": load_now(), "t_s": t, "err_deg": err, "sigma_deg": sig,
           "active": active, "run": backend_summary(res)}
    late = t >= 30.0
    per = {}
    for i in active:
        per[ANGLES[i]] = {
            "initial_error_deg": float(err[0, i]), "final_error_deg": float(err[-1, i]),
            "final_sigma_deg": float(sig[-1, i]),
            "max_abs_error_after_30s_deg": (float(np.max(np.abs(err[late, i])))
                                            if late.any() else None),
            "converged_within_2deg_after_s": converge_time(t, err[:, i], 2.0),
            "final_error_over_sigma": float(err[-1, i] / sig[-1, i]),
        }
    out["summary"] = per
    if extrinsic == "3dof":
        from gpsvwo.geometry import rot_from_ypr, so3_log

        Rt = rot_from_ypr(*np.radians(true))
        ang = [math.degrees(float(np.linalg.norm(so3_log(Rt.T @ rot_from_ypr(*ypr)))))
               for ypr in np.vstack([ypr0, ext.ypr_rad])]
        out["rotation_error_angle_deg"] = np.asarray(ang)
        out["summary"]["rotation_angle"] = {
            "initial_deg": ang[0], "final_deg": ang[-1],
            "converged_within_2deg_after_s": converge_time(t, np.asarray(ang), 2.0)}
    return out


def plot(runs: dict[str, list[dict]], path: Path, title: str) -> Path:
    fig = figure(15.0, 6.2)
    gs = fig.add_gridspec(2, 4, height_ratios=[1.6, 1.0])
    colors = [f"C{k}" for k in range(10)]
    letters = {"yaw": "a", "pitch": "b", "roll": "c"}
    for col, ang in enumerate(ANGLES):
        top = fig.add_subplot(gs[0, col])
        bot = fig.add_subplot(gs[1, col], sharex=top)
        i = ANGLES.index(ang)
        for k, r in enumerate(runs.get(ang, [])):
            e0 = r["initial_error_deg"][ang]
            c = colors[k % 10]
            top.plot(r["t_s"], r["err_deg"][:, i], color=c, lw=0.9, label=f"{e0:+.0f}°")
            bot.plot(r["t_s"], r["sigma_deg"][:, i], color=c, lw=0.9)
        top.set_title(f"({letters[ang]}) 1-DoF {ang}: error")
        top.set_ylabel(f"{ang} error [deg]")
        top.grid(True, lw=0.3)
        top.legend(fontsize=6, ncol=3, loc="upper right")
        bot.set_yscale("log")
        bot.set_ylabel("1σ [deg]")
        bot.set_xlabel("time [s]")
        bot.grid(True, lw=0.3, which="both")
    top = fig.add_subplot(gs[0, 3])
    bot = fig.add_subplot(gs[1, 3], sharex=top)
    for r in runs.get("3dof", []):
        for i, ang in enumerate(ANGLES):
            top.plot(r["t_s"], r["err_deg"][:, i], color=f"C{i}", lw=0.9, label=ang)
            bot.plot(r["t_s"], r["sigma_deg"][:, i], color=f"C{i}", lw=0.9, label=ang)
            top.fill_between(r["t_s"], -r["sigma_deg"][:, i], r["sigma_deg"][:, i],
                             color=f"C{i}", alpha=0.12, lw=0)
    top.set_title("(d) 3-DoF from [20°, 0, 0]: error, ±1σ")
    top.set_ylabel("error [deg]")
    top.set_ylim(-30, 30)
    top.grid(True, lw=0.3)
    top.legend(fontsize=7)
    bot.set_yscale("log")
    bot.set_ylabel("1σ [deg]")
    bot.set_xlabel("time [s]")
    bot.grid(True, lw=0.3, which="both")
    fig.suptitle(title, fontsize=10)
    return save_png(fig, path, dpi=80)


def bench(drive: str, work: Path, duration_s: float, seed: int, n: int) -> dict:
    folder, desc, camera = prepare(drive, work, duration_s, seed)
    runs: dict[str, list[dict]] = {}
    t0 = time.perf_counter()
    for ang in ANGLES:
        for e in np.linspace(-RANGES[ang], RANGES[ang], n):
            r = one_run(folder, camera, ang, {ang: float(e)})
            s = r["summary"][ang]
            print(f"{drive} {ang} {e:+7.1f}: final {s['final_error_deg']:+.3f}° "
                  f"σ {s['final_sigma_deg']:.3f}° within 2° after "
                  f"{s['converged_within_2deg_after_s']} s ({r['wall_s']:.1f} s wall)",
                  flush=True)
            runs.setdefault(ang, []).append(r)
    r = one_run(folder, camera, "3dof", {"yaw": 20.0})
    runs["3dof"] = [r]
    print(f"{drive} 3dof [20,0,0]: " + ", ".join(
        f"{a} final {r['summary'][a]['final_error_deg']:+.3f}° σ "
        f"{r['summary'][a]['final_sigma_deg']:.3f}°" for a in ANGLES), flush=True)
    suffix = "" if drive == "sim" else f"_{drive}"
    what = ("simulated city drive, feature-level camera, ideal wheels, white GPS"
            if drive == "sim" else "Plaza1 real wheel odometry, no camera, white GPS")
    png = plot(runs, RESULTS / f"msckf_fig2{suffix}.png",
               f"Fig. 2 reproduction: {what} ({duration_s:g} s); gps-vwo from the true "
               "extrinsic + the initial error, σ0 = 103.9°")
    result = {
        "what": "paper Fig. 2: extrinsic rotation error vs time from perturbed starts",
        "drive": desc, "camera": camera, "machine": machine(),
        "wall_s_total": time.perf_counter() - t0,
        "command": f"python benchmarks/msckf/fig2_extrinsic_convergence.py --drive {drive} "
                   f"--duration-s {duration_s:g} --seed {seed} --n {n}",
        "png": str(png.relative_to(RESULTS.parents[1])),
        "runs": {k: [{kk: vv for kk, vv in x.items()
                      if kk not in ("t_s", "err_deg", "sigma_deg", "rotation_error_angle_deg")}
                     for x in v] for k, v in runs.items()},
    }
    # a coarse copy of the 3-DoF curves (about 120 samples), for the record
    r3 = runs["3dof"][0]
    step = max(1.0, float(np.floor(r3["t_s"][-1] / 120.0)))
    idx = np.searchsorted(r3["t_s"], np.arange(0.0, r3["t_s"][-1], step))
    result["curve_3dof"] = {"step_s": step,"t_s": r3["t_s"][idx], "err_deg": r3["err_deg"][idx],
                                "sigma_deg": r3["sigma_deg"][idx],
                                "rotation_angle_deg": r3["rotation_error_angle_deg"][idx]}
    write_json(RESULTS / f"msckf_fig2{suffix}.json", result)
    return result


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--drive", choices=("sim", "plaza1", "both"), default="sim")
    ap.add_argument("--duration-s", type=float, default=None,
                    help="drive length, s (default 120 for sim, 600 for plaza1)")
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--n", type=int, default=9, help="initial errors per angle")
    ap.add_argument("--gps-bias", action="store_true",
                    help="keep the MSCKF's GPS bias state on (default off: the GPS is white)")
    ap.add_argument("--work", type=Path, default=DEFAULT_WORK)
    args = ap.parse_args(argv)
    global GPS_BIAS
    GPS_BIAS = bool(args.gps_bias)
    drives = ("sim", "plaza1") if args.drive == "both" else (args.drive,)
    for d in drives:
        dur = args.duration_s or (120.0 if d == "sim" else 600.0)
        if d == "plaza1" and not (SHARED_DATA / "plaza1_wheel" / "Plaza1_DR.txt").exists():
            print("Plaza1 not available: skipped", file=sys.stderr)
            continue
        bench(d, args.work, dur, args.seed, args.n)
    return 0


if __name__ == "__main__":
    sys.exit(main())
