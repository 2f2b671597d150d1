"""Husky bag (real consumer GPS + wheel odometry twist, no ground truth): the MSCKF without camera.

Runs ``gpsvwo run test1.bag --no-camera`` (``gps-vwo``, the 1-DoF yaw online, ``p_O_G = 0``,
the bag reader's default) and, for comparison, ``vwo`` and ``gps-vwo-fixed``. With no ground
truth the checks are self-consistency:

* GPS residuals: every fix against the estimated antenna position at its stamp
  (interpolated between keyframe poses), in E (east, north, up): mean, std, RMS, 95th
  percentile, and normalized by the fix's reported sigma; the filter's own counters (fixes
  used / rejected, mean NIS per degree of freedom);
* the extrinsic yaw over time with its 1σ (PNG), and its drift over the last half.

Writes ``benchmarks/results/real_husky.json`` and ``real_husky.png``. Skips (exit 0) when the
bag is absent.

    python benchmarks/real/run_husky.py [--bag PATH] [--max-seconds S]
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE.parent / "msckf"))

import numpy as np  # noqa: E402
from _common import (  # noqa: E402
    RESULTS,
    SHARED_DATA,
    backend_summary,
    figure,
    machine,
    run,
    save_png,
    write_json,
)

BAG = SHARED_DATA / "husky_robot_localization" / "test1.bag"


def fixes_E(bag: Path, origin) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Consumer fixes in the run's E: stamps, ENU positions and reported sigmas."""
    from gpsvwo.datasets import open_dataset
    from gpsvwo.geodesy import LocalFrame
    from gpsvwo.types import GpsFix, GpsSource

    ds = open_dataset(bag)
    frame = None
    st, p, sig = [], [], []
    for m in ds.stream(sensors={"gps"}):
        if not (isinstance(m, GpsFix) and m.source is GpsSource.GPS):
            continue
        if frame is None:
            frame = LocalFrame(origin) if origin is not None else None
            if frame is None:
                from gpsvwo.geodesy import GeodeticPoint

                frame = LocalFrame(GeodeticPoint(m.lat_deg, m.lon_deg, m.alt_m))
        st.append(m.stamp_ns)
        p.append(np.asarray(frame.to_enu(m.lat_deg, m.lon_deg, m.alt_m)).reshape(3))
        c = np.asarray(m.covariance_enu, dtype=float)
        sig.append(np.sqrt(np.clip(np.diag(c), 0, None)) if np.all(np.isfinite(c))
                   else np.full(3, np.nan))
    return np.asarray(st, np.int64), np.asarray(p), np.asarray(sig)


def residuals(traj, st: np.ndarray, p: np.ndarray, sig: np.ndarray, p_O_G: np.ndarray) -> dict:
    """Fix minus estimated antenna at the fix stamps (linear interpolation of positions)."""
    from gpsvwo.geometry import rot_from_quat

    ts = traj.stamps_ns
    inside = (st >= ts[0]) & (st <= ts[-1])
    R = np.stack([rot_from_quat(q) for q in traj.q_A_B])
    pg = traj.p_A_B + R @ p_O_G
    est = np.column_stack([np.interp(st[inside], ts, pg[:, k]) for k in range(3)])
    r = p[inside] - est
    h = np.linalg.norm(r[:, :2], axis=1)
    z = r / sig[inside]
    out = {"fixes_compared": int(inside.sum()),
           "mean_enu_m": r.mean(axis=0), "std_enu_m": r.std(axis=0),
           "rms_enu_m": np.sqrt((r**2).mean(axis=0)),
           "horizontal_m": {"rms": float(np.sqrt(np.mean(h**2))), "median": float(np.median(h)),
                            "p95": float(np.percentile(h, 95)), "max": float(h.max())},
           "reported_sigma_enu_m_median": np.nanmedian(sig[inside], axis=0)}
    if np.all(np.isfinite(z)):
        out["normalized_rms_enu"] = np.sqrt((z**2).mean(axis=0))
    return {"summary": out, "t_ns": st[inside], "r": r}


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--bag", type=Path, default=BAG)
    ap.add_argument("--max-seconds", type=float, default=None)
    args = ap.parse_args(argv)
    if not args.bag.exists():
        print(f"{args.bag} not found: skipped")
        return 0
    from gpsvwo.datasets import open_dataset

    t_start = time.perf_counter()
    ds = open_dataset(args.bag)
    p_O_G = np.asarray(ds.calibration.p_O_G, dtype=float)
    out: dict = {"what": "Husky test1.bag: real consumer GPS + wheel odometry, no camera, no GT",
                 "bag": str(args.bag), "p_O_G_m": p_O_G, "runs": {}}
    curves = {}
    st = None
    # The bag's fixes report sigma 0.8-1.5 m horizontally and 1.6-3 m vertically, but the
    # altitude wanders by ~35 m over the loop (start and end 2.5 m apart horizontally differ
    # by 25 m in height). The last run is a diagnosis, not a tuning: the fix covariance is
    # replaced by sigma (3, 3, 15) m (typical consumer-GPS horizontal error; the vertical
    # from that loop mismatch).
    cases = (("gps-vwo", {"variant": "gps-vwo"}),
             ("gps-vwo-fixed", {"variant": "gps-vwo-fixed"}),
             ("vwo", {"variant": "vwo"}),
             ("gps-vwo, sigma (3, 3, 15) m", {"variant": "gps-vwo", "gps": {
                 "covariance": "config", "sigma_m": (3.0, 3.0, 15.0)}}))
    for variant, kw in cases:
        res = run(args.bag, use_camera=False, max_seconds=args.max_seconds, **kw)
        if st is None:
            st, p, sig = fixes_E(args.bag, None)
        if "gps_facts" not in out:
            out["gps_facts"] = {
                "fixes": len(st), "up_range_m": float(np.ptp(p[:, 2])),
                "first_to_last_fix_horizontal_m": float(np.linalg.norm(p[-1, :2] - p[0, :2])),
                "first_to_last_fix_up_m": float(p[-1, 2] - p[0, 2]),
                "reported_sigma_median_enu_m": np.median(sig, axis=0)}
        r = backend_summary(res)
        rr = residuals(res.trajectory, st, p, sig, p_O_G)
        r["gps_residuals"] = rr["summary"]
        ext = res.extrinsic
        if len(ext.stamps_ns):
            t = (ext.stamps_ns - ext.stamps_ns[0]) * 1e-9
            y = np.degrees(np.unwrap(ext.ypr_rad[:, 0]))
            s = np.degrees(ext.sigma_rad[:, 0])
            half = t >= t[-1] / 2
            r["yaw"] = {"initial_deg": float(y[0]), "final_deg": float(y[-1]),
                        "initial_sigma_deg": float(s[0]), "final_sigma_deg": float(s[-1]),
                        "change_over_last_half_deg": float(y[-1] - y[half][0]),
                        "range_over_last_half_deg": float(np.ptp(y[half])),
                        "finite": bool(np.all(np.isfinite(y)))}
            curves[variant] = (ext.stamps_ns, y, s)
        r["trajectory_xy"] = res.trajectory.p_A_B[:, :2]
        r["residual_series"] = rr
        out["runs"][variant] = r
        h = rr["summary"]["horizontal_m"]
        print(f"{variant:28s} fixes used {r['gps_used']} rejected {r['gps_rejected']}  "
              f"NIS/dof {r['gps_nis_per_dof_mean']}  horizontal residual RMS {h['rms']:.2f} m "
              f"(p95 {h['p95']:.2f})  yaw {r.get('yaw', {}).get('final_deg')}", flush=True)

    fig = figure(13.0, 4.2)
    ax = fig.add_subplot(1, 3, 1)
    ax.plot(p[:, 0], p[:, 1], ".", ms=1.5, color="0.6", label="GPS fixes")
    for v, c in (("vwo", "C0"), ("gps-vwo", "C3"), ("gps-vwo, sigma (3, 3, 15) m", "C4")):
        xy = out["runs"][v]["trajectory_xy"]
        ax.plot(xy[:, 0], xy[:, 1], color=c, lw=1.0, label=v)
    ax.set_aspect("equal", adjustable="datalim")
    ax.set_xlabel("east [m]")
    ax.set_ylabel("north [m]")
    ax.set_title("top view (E: first fix)")
    ax.grid(True, lw=0.3)
    ax.legend(fontsize=7)
    ax2 = fig.add_subplot(1, 3, 2)
    t0 = int(st[0])
    for v, c in (("vwo", "C0"), ("gps-vwo", "C3"), ("gps-vwo, sigma (3, 3, 15) m", "C4")):
        rr = out["runs"][v]["residual_series"]
        rms = out["runs"][v]["gps_residuals"]["horizontal_m"]["rms"]
        ax2.plot((rr["t_ns"] - t0) * 1e-9, np.linalg.norm(rr["r"][:, :2], axis=1), lw=0.8,
                 color=c, label=f"{v} (RMS {rms:.2f} m)")
    ax2.set_yscale("log")
    ax2.set_xlabel("time [s]")
    ax2.set_ylabel("horizontal |fix - estimate| [m]")
    ax2.set_title("GPS residuals")
    ax2.grid(True, lw=0.3, which="both")
    ax2.legend(fontsize=7)
    ax3 = fig.add_subplot(1, 3, 3)
    ts, y, s = curves["gps-vwo"]
    tt = (ts - t0) * 1e-9
    ax3.plot(tt, y, color="C3", lw=1.0, label="gps-vwo yaw of R_E_V")
    ax3.fill_between(tt, y - s, y + s, color="C3", alpha=0.2, lw=0, label="±1σ")
    tc, yc, sc = curves["gps-vwo, sigma (3, 3, 15) m"]
    ax3.plot((tc - t0) * 1e-9, yc, color="C4", lw=1.0, label="gps-vwo, sigma (3, 3, 15) m")
    ax3.fill_between((tc - t0) * 1e-9, yc - sc, yc + sc, color="C4", alpha=0.15, lw=0)
    if "gps-vwo-fixed" in curves:
        tf, yf, _ = curves["gps-vwo-fixed"]
        ax3.plot((tf - t0) * 1e-9, yf, color="C2", lw=1.0, ls="--",
                 label="gps-vwo-fixed (alignment)")
    ax3.set_xlabel("time [s]")
    ax3.set_ylabel("yaw [deg]")
    ax3.set_title("extrinsic yaw over time")
    ax3.grid(True, lw=0.3)
    ax3.legend(fontsize=7)
    fig.suptitle("Husky test1.bag (robot_localization): wheel odometry + consumer GPS, "
                 "no camera, no ground truth", fontsize=10)
    png = save_png(fig, RESULTS / "real_husky.png", dpi=90)
    for v in out["runs"].values():
        v.pop("trajectory_xy", None)
        v.pop("residual_series", None)
    out.update({"machine": machine(), "wall_s_total": time.perf_counter() - t_start,
                "command": "python benchmarks/real/run_husky.py",
                "equivalent_cli": f"gpsvwo run {args.bag} --no-camera --out DIR",
                "png": str(png.relative_to(RESULTS.parents[1]))})
    write_json(RESULTS / "real_husky.json", out)
    return 0


if __name__ == "__main__":
    sys.exit(main())
