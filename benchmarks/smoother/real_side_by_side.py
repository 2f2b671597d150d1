"""The smoother next to the MSCKF on the real sequences: Plaza1, the KITTI excerpt, the Husky bag.

The data come from ``../shared/data`` (skipped cleanly, exit 0, when it is absent) and are
converted by ``benchmarks/real/`` (``plaza1_to_kaist.py``, ``kitti_to_kaist.py``), or reused
when a converted folder is already in the work folder (default ``/tmp/gpsvwo-bench``, the
MSCKF's real-data runs' folder). The Husky bag is read as it is. Every run goes through the
pipeline (``Estimator(config).run(dataset)``, what ``gpsvwo run`` does) in its own
subprocess (``benchmarks/smoother/compare.py``'s worker: its own peak RSS, one BLAS thread),
the two back-ends with their defaults and the same front-end:

* Plaza1 (real wheel odometry, simulated consumer GPS, ``--no-camera``): ``gps-vwo`` and
  ``gps-vwo-fixed``; ATE against the ground truth;
* KITTI seq. 1 excerpt (real images, the camera on): ``gps-vwo``; ATE;
* Husky ``test1.bag`` (real consumer GPS and wheel odometry, no camera, no ground truth):
  ``gps-vwo``; the RMS of the horizontal GPS residual of the estimate (antenna at each fix).

Writes ``benchmarks/results/smoother_real.json`` and ``smoother_real.png``.

    python benchmarks/smoother/real_side_by_side.py [--work DIR] [--max-seconds S]
        [--variants gps-vwo ...]
"""

from __future__ import annotations

import argparse
import datetime
import json
import math
import os
import platform
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

HERE = Path(__file__).resolve().parent
REPO = HERE.parents[1]
RESULTS = REPO / "benchmarks" / "results"
SHARED = Path(os.environ.get("GPSVWO_SHARED_DATA", REPO.parent / "shared" / "data"))
PY = sys.executable
KEYS = ("ate_rmse_m", "ate_rmse_unaligned_m", "gps_ate_rmse_m", "final_yaw_error_deg",
        "final_yaw_sigma_deg", "ms_per_frame_median", "ms_per_frame_p99", "realtime_factor",
        "runtime_s", "duration_s", "frames", "gps_fixes_used", "gps_fixes_rejected")


def worker(dataset: str, backend: str, overrides: dict[str, Any], no_camera: bool,
           max_seconds: float | None, husky: bool) -> dict[str, Any]:
    """One pipeline run in this process: its figures, a decimated xy track, GPS residuals."""
    import logging
    import resource

    import numpy as np

    sys.path.insert(0, str(REPO))
    sys.path.insert(0, str(REPO / "benchmarks" / "real"))
    sys.path.insert(0, str(REPO / "benchmarks" / "msckf"))
    logging.getLogger("gpsvwo.datasets").setLevel(logging.ERROR)
    from gpsvwo.pipeline import Estimator
    from gpsvwo.run_config import load_config

    shared = {k: overrides.pop(k) for k in ("variant", "init", "gps", "recovery", "visual")
              if k in overrides}  # the sections both back-ends share sit at the top level
    cfg: dict[str, Any] = {"backend": backend, **shared, backend: overrides}
    if no_camera:
        cfg["frontend"] = {"use_camera": False}
        cfg["tracker"] = "none"
    if max_seconds is not None:
        cfg["run"] = {"max_seconds": max_seconds}
    c0 = time.process_time()
    res = Estimator(load_config(cfg)).run(dataset)
    cpu = time.process_time() - c0
    m = res.metrics
    out: dict[str, Any] = {k: m.get(k) for k in KEYS}
    b = res.diagnostics.get("backend", {})
    t = b.get("timing_ms", {}).get("keyframe", {})
    p = np.asarray(res.trajectory.p_A_B)
    step = max(1, len(p) // 1500)
    out.update({
        "backend_ms_per_keyframe_median": t.get("median"),
        "backend_ms_per_keyframe_p99": t.get("p99"),
        "cpu_s": cpu,
        "peak_rss_mb": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0,
        "gps_used": b.get("gps_used"), "gps_rejected": b.get("gps_rejected"),
        "failures": b.get("failures"), "recoveries": b.get("recoveries"),
        "divergence_recoveries": b.get("divergence_recoveries"),
        "xy": np.round(p[::step, :2], 2).tolist(),
    })
    if husky:
        from run_husky import fixes_E, residuals

        st, pf, sig = fixes_E(Path(dataset), None)
        rr = residuals(res.trajectory, st, pf, sig, _husky_lever_arm(dataset))
        out["gps_residuals"] = json.loads(json.dumps(rr["summary"], default=_plain))
    return out


def _plain(o: Any) -> Any:
    return o.tolist() if hasattr(o, "tolist") else str(o)


def _husky_lever_arm(bag: str) -> Any:
    import numpy as np

    from gpsvwo.datasets import open_dataset

    return np.asarray(open_dataset(Path(bag)).calibration.p_O_G, dtype=float)


def run_one(dataset: Path, backend: str, overrides: dict[str, Any], *, no_camera: bool,
            max_seconds: float | None, husky: bool = False) -> dict[str, Any]:
    """:func:`worker` in a fresh subprocess (its own peak memory, one BLAS thread)."""
    env = dict(os.environ, OPENBLAS_NUM_THREADS="1", OMP_NUM_THREADS="1")
    cmd = [PY, __file__, "--worker", str(dataset), backend, json.dumps(overrides)]
    if no_camera:
        cmd.append("--no-camera")
    if husky:
        cmd.append("--husky")
    if max_seconds is not None:
        cmd += ["--max-seconds", str(max_seconds)]
    w0 = time.perf_counter()
    p = subprocess.run(cmd, capture_output=True, text=True, env=env, check=False)
    wall = time.perf_counter() - w0
    if p.returncode != 0:
        return {"error": (p.stderr or p.stdout).strip().splitlines()[-3:], "wall_s": wall}
    r: dict[str, Any] = json.loads(p.stdout.strip().splitlines()[-1])
    r["wall_s"] = wall
    return r


def datasets(work: Path) -> list[dict[str, Any]]:
    """The real sequences available, converted (or reused) into ``work``."""
    sys.path.insert(0, str(REPO / "benchmarks" / "real"))
    sys.path.insert(0, str(REPO))
    out: list[dict[str, Any]] = []
    if (SHARED / "plaza1_wheel" / "Plaza1_DR.txt").exists():
        d = work / "plaza1_all_seed0"           # run_plaza1.py's folder name
        try:
            if not (d / "sensor_data" / "data_stamp.csv").exists():
                from plaza1_to_kaist import convert

                convert(d, seed=0)
            out.append({"name": "Plaza1 (no camera)", "path": d, "no_camera": True,
                        "variants": ("gps-vwo", "gps-vwo-fixed")})
        except Exception as e:  # noqa: BLE001 - a converter in flux must not stop the rest
            print(f"Plaza1 skipped: {e}", file=sys.stderr)
    if (SHARED / "kitti_odometry_seq1").exists():
        d = work / "kitti_seq1_inverse_seed0"   # run_kitti.py's folder name
        try:
            if not (d / "sensor_data" / "data_stamp.csv").exists():
                from kitti_to_kaist import convert as kitti

                kitti(d, seed=0, mosaic="inverse")
            out.append({"name": "KITTI seq. 1 excerpt (camera)", "path": d,
                        "no_camera": False, "variants": ("gps-vwo",)})
        except Exception as e:  # noqa: BLE001
            print(f"KITTI skipped: {e}", file=sys.stderr)
    bag = SHARED / "husky_robot_localization" / "test1.bag"
    if bag.exists():
        out.append({"name": "Husky test1.bag (no camera, no GT)", "path": bag,
                    "no_camera": True, "variants": ("gps-vwo",), "husky": True})
    return out


def _f(v: Any, fmt: str = ".2f") -> str:
    if v is None or (isinstance(v, float) and not math.isfinite(v)):
        return "n/a"
    return f"{v:{fmt}}"


def row(name: str, variant: str, m: dict[str, Any], s: dict[str, Any]) -> str:
    def acc(r: dict[str, Any]) -> str:
        if "gps_residuals" in r:
            return _f(r["gps_residuals"]["horizontal_m"]["rms"])
        return _f(r.get("ate_rmse_m"), ".3f")

    return (f"| {name} | {variant} | {acc(m)} / {acc(s)} | "
            f"{_f(m.get('ms_per_frame_median'), '.2f')} / {_f(s.get('ms_per_frame_median'), '.2f')}"
            f" | {_f(m.get('backend_ms_per_keyframe_median'), '.2f')} / "
            f"{_f(s.get('backend_ms_per_keyframe_median'), '.2f')} | "
            f"{_f(m.get('realtime_factor'), '.0f')} / {_f(s.get('realtime_factor'), '.0f')} | "
            f"{_f(m.get('cpu_s'), '.1f')} / {_f(s.get('cpu_s'), '.1f')} | "
            f"{_f(m.get('peak_rss_mb'), '.0f')} / {_f(s.get('peak_rss_mb'), '.0f')} | "
            f"{m.get('gps_used')}/{m.get('gps_rejected')} / "
            f"{s.get('gps_used')}/{s.get('gps_rejected')} |")


def plot(res: dict[str, Any], path: Path) -> None:
    sys.path.insert(0, str(REPO / "benchmarks" / "msckf"))
    from _common import figure, save_png

    seqs = list(res["runs"])
    fig = figure(4.2 * max(1, len(seqs)), 3.8)
    for i, name in enumerate(seqs):
        ax = fig.add_subplot(1, len(seqs), i + 1)
        for label, r in res["runs"][name].items():
            for b, c in (("msckf", "tab:blue"), ("smoother", "tab:orange")):
                xy = r.get(b, {}).get("xy")
                if xy:
                    ls = "-" if label == "gps-vwo" else ":"
                    ax.plot([q[0] for q in xy], [q[1] for q in xy], ls, color=c, lw=0.9,
                            label=f"{b} {label}")
        ax.set_aspect("equal", adjustable="datalim")
        ax.set_title(name, fontsize=8)
        ax.legend(fontsize=6)
    save_png(fig, path)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--work", type=Path, default=Path(os.environ.get(
        "GPSVWO_BENCH_WORK", "/tmp/gpsvwo-bench")))
    ap.add_argument("--max-seconds", type=float, default=None)
    ap.add_argument("--out", type=Path, default=RESULTS / "smoother_real.json")
    ap.add_argument("--variants", nargs="+", default=None,
                    help="only these variants (default: gps-vwo, and gps-vwo-fixed on Plaza1)")
    ap.add_argument("--worker", nargs=3, help=argparse.SUPPRESS)
    ap.add_argument("--no-camera", action="store_true", help=argparse.SUPPRESS)
    ap.add_argument("--husky", action="store_true", help=argparse.SUPPRESS)
    a = ap.parse_args(argv)
    if a.worker:
        ds, backend, js = a.worker
        print(json.dumps(worker(ds, backend, json.loads(js), a.no_camera, a.max_seconds,
                                a.husky), default=_plain))
        return 0
    if not SHARED.exists():
        print(f"{SHARED} not found: skipped")
        return 0
    a.work.mkdir(parents=True, exist_ok=True)
    t0 = time.perf_counter()
    try:
        load = list(os.getloadavg())
    except OSError:
        load = None
    from gpsvwo.provenance import PROVENANCE_KEY, provenance
    from gpsvwo.run_config import load_config

    res: dict[str, Any] = {
        PROVENANCE_KEY: provenance({"args": vars(a), "config": load_config(None)}),
        "what": "MSCKF and smoother side by side on the real sequences (defaults of both)",
        "machine": {"date": datetime.datetime.now(datetime.UTC).isoformat(timespec="minutes"),
                    "cpus": os.cpu_count(), "load_avg_1_5_15": load,
                    "python": platform.python_version(),
                    "platform": platform.platform(terse=True)},
        "command": "python benchmarks/smoother/real_side_by_side.py " + " ".join(sys.argv[1:]),
        "accuracy": "ATE (SE(3)-aligned) m; Husky: RMS horizontal GPS residual m (no GT)",
        "runs": {}}
    data = datasets(a.work)
    if not data:
        print("no real sequence available: skipped")
        return 0
    lines = ["| data | variant | accuracy m | ms/frame median | back-end ms/kf median | "
             "realtime × | CPU s | peak RSS MB | GPS used/rejected |",
             "|---|---|---|---|---|---|---|---|---|"]
    for i, d in enumerate(data):
        res["runs"][d["name"]] = {}
        variants = [v for v in d["variants"] if a.variants is None or v in a.variants]
        for j, variant in enumerate(variants):
            order = ("msckf", "smoother") if (i + j) % 2 == 0 else ("smoother", "msckf")
            pair = {b: run_one(d["path"], b, {"variant": variant}, no_camera=d["no_camera"],
                               max_seconds=a.max_seconds, husky=d.get("husky", False))
                    for b in order}
            pair["dataset"] = str(d["path"])
            res["runs"][d["name"]][variant] = pair
            lines.append(row(d["name"], variant, pair["msckf"], pair["smoother"]))
            print(lines[-1], flush=True)
            for b in order:
                if "error" in pair[b]:
                    print(f"  {b} failed: {pair[b]['error']}", flush=True)
    res["table_md"] = "\n".join(lines)
    res["wall_s"] = time.perf_counter() - t0
    res[PROVENANCE_KEY] = provenance({"args": vars(a), "config": load_config(None)})  # the cost
    a.out.parent.mkdir(parents=True, exist_ok=True)
    a.out.write_text(json.dumps(res, indent=1, default=str) + "\n", encoding="utf-8")
    plot(res, a.out.with_suffix(".png"))
    print(res["table_md"])
    return 0


if __name__ == "__main__":
    sys.exit(main())
