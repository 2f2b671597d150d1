"""Filter against smoother: the MSCKF and the GTSAM fixed-lag smoother side by side (issue 6).

Every run goes through the pipeline (``Estimator(config).run(dataset)``, what ``gpsvwo run``
does) in its own subprocess, so that its peak memory (``resource.getrusage``'s
``ru_maxrss``) is its own; the back-ends alternate, run after run, so that the load of the
shared machine falls on both alike. Reported per run: ATE (SE(3)-aligned and in E), GPS ATE,
final yaw error and sigma, ms per keyframe (the pipeline's per-frame time, front-end included,
median and p99, and the back-end's own), realtime factor, CPU seconds, peak RSS.

Data sets:

* simulated ``city`` drives (``gpsvwo simulate --scenario city --seed S --duration-s D``,
  feature level, KAIST-like consumer GPS with a Gauss-Markov bias and multipath);
* ``--real``: Plaza1 (real wheel odometry, converted by ``benchmarks/real/plaza1_to_kaist.py``,
  ``--no-camera``), the KITTI excerpt (``benchmarks/real/kitti_to_kaist.py``) and the Husky
  bag, when ``../shared/data`` holds them (skipped otherwise).

Then a sweep of the smoother's lag on the first city drive, and a few smoother options (batch
smoother, no GPS gate). Writes ``benchmarks/results/smoother_vs_msckf.json`` and, with
``--readme``, appends a section to ``benchmarks/README.md``.

    python benchmarks/smoother/compare.py [--seeds 1 2 3] [--duration-s 120]
        [--lags 0.5 1.1 2 3 5] [--real] [--work DIR] [--readme]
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

REPO = Path(__file__).resolve().parents[2]
RESULTS = REPO / "benchmarks" / "results"
SHARED = REPO.parent / "shared" / "data"
PY = sys.executable
KEYS = ("ate_rmse_m", "ate_rmse_unaligned_m", "gps_ate_rmse_m", "final_yaw_error_deg",
        "final_yaw_sigma_deg", "ms_per_frame_median", "ms_per_frame_p99", "realtime_factor",
        "runtime_s", "duration_s", "frames", "gps_fixes_used", "gps_fixes_rejected")


# --------------------------------------------------------------------------- worker
def worker(dataset: str, backend: str, overrides: dict[str, Any], no_camera: bool,
           max_seconds: float | None) -> dict[str, Any]:
    """One pipeline run in this process; returns its figures (printed as JSON by ``main``)."""
    import logging
    import resource

    sys.path.insert(0, str(REPO))
    logging.getLogger("gpsvwo.datasets").setLevel(logging.ERROR)
    from gpsvwo.pipeline import Estimator
    from gpsvwo.run_config import load_config

    cfg: dict[str, Any] = {"backend": backend, backend: overrides}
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
    out.update({
        "backend_ms_per_keyframe_median": t.get("median"),
        "backend_ms_per_keyframe_p99": t.get("p99"),
        "cpu_s": cpu,
        "peak_rss_mb": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0,
        "failures": b.get("failures"), "recoveries": b.get("recoveries"),
    })
    return out


def run_one(dataset: Path | str, backend: str, overrides: dict[str, Any] | None = None, *,
            no_camera: bool = False, max_seconds: float | None = None) -> dict[str, Any]:
    """Run :func:`worker` in a fresh subprocess (its own peak memory, one BLAS thread)."""
    env = dict(os.environ, OPENBLAS_NUM_THREADS="1", OMP_NUM_THREADS="1")
    cmd = [PY, __file__, "--worker", str(dataset), backend, json.dumps(overrides or {})]
    if no_camera:
        cmd.append("--no-camera")
    if max_seconds is not None:
        cmd += ["--max-seconds", str(max_seconds)]
    w0 = time.perf_counter()
    p = subprocess.run(cmd, capture_output=True, text=True, env=env, check=False)
    wall = time.perf_counter() - w0
    if p.returncode != 0:
        return {"error": (p.stderr or p.stdout).strip().splitlines()[-1:], "wall_s": wall}
    r: dict[str, Any] = json.loads(p.stdout.strip().splitlines()[-1])
    r["wall_s"] = wall
    try:
        r["load_avg_1"] = round(os.getloadavg()[0], 2)
    except OSError:
        pass
    return r


# --------------------------------------------------------------------------- data
def simulate(work: Path, seed: int, duration_s: float) -> Path:
    """``gpsvwo simulate --scenario city`` into ``work`` (kept when already there)."""
    out = work / f"city_s{seed}_{int(duration_s)}s"
    if not (out / "sensor_data" / "gps.csv").exists():
        subprocess.run([PY, "-m", "gpsvwo", "simulate", "--scenario", "city", "--seed",
                        str(seed), "--duration-s", str(duration_s), "--out", str(out)],
                       check=True, capture_output=True)
    return out


def real_datasets(work: Path) -> list[tuple[str, Path, bool]]:
    """(name, folder or bag, no_camera) for the real recordings that are available."""
    sys.path.insert(0, str(REPO / "benchmarks" / "real"))
    sys.path.insert(0, str(REPO))
    out: list[tuple[str, Path, bool]] = []
    if (SHARED / "plaza1_wheel").exists():
        try:
            from plaza1_to_kaist import convert as plaza1

            d = work / "plaza1"
            if not (d / "sensor_data").exists():
                plaza1(d, seed=0)
            out.append(("plaza1", d, True))
        except Exception as e:  # noqa: BLE001 - a converter in flux must not stop the rest
            print(f"plaza1 skipped: {e}", file=sys.stderr)
    if (SHARED / "kitti_odometry_seq1").exists():
        try:
            from kitti_to_kaist import convert as kitti

            d = work / "kitti_seq1"
            if not (d / "sensor_data").exists():
                kitti(d, seed=0)
            out.append(("kitti_seq1", d, False))
        except Exception as e:  # noqa: BLE001
            print(f"kitti skipped: {e}", file=sys.stderr)
    bag = SHARED / "husky_robot_localization" / "test1.bag"
    if bag.exists():
        out.append(("husky", bag, True))
    return out


# --------------------------------------------------------------------------- report
def _f(v: Any, fmt: str = ".2f") -> str:
    if v is None or (isinstance(v, float) and not math.isfinite(v)):
        return "n/a"
    return f"{v:{fmt}}"


def pair_row(name: str, m: dict[str, Any], s: dict[str, Any]) -> str:
    """One Markdown table row: the MSCKF | the smoother, and their ratios."""
    def ratio(k: str) -> str:
        a, b = s.get(k), m.get(k)
        if not isinstance(a, int | float) or not isinstance(b, int | float) or not b:
            return "n/a"
        return f"{a / b:.2f}"

    return (f"| {name} | {_f(m.get('gps_ate_rmse_m'))} | {_f(m.get('ate_rmse_m'))} / "
            f"{_f(s.get('ate_rmse_m'))} ({ratio('ate_rmse_m')}) | "
            f"{_f(m.get('ate_rmse_unaligned_m'))} / {_f(s.get('ate_rmse_unaligned_m'))} | "
            f"{_f(m.get('final_yaw_error_deg'))} / {_f(s.get('final_yaw_error_deg'))} | "
            f"{_f(m.get('ms_per_frame_median'), '.1f')} / {_f(s.get('ms_per_frame_median'), '.1f')}"
            f" ({ratio('ms_per_frame_median')}) | {_f(m.get('ms_per_frame_p99'), '.0f')} / "
            f"{_f(s.get('ms_per_frame_p99'), '.0f')} | {_f(m.get('realtime_factor'), '.1f')} / "
            f"{_f(s.get('realtime_factor'), '.1f')} | {_f(m.get('cpu_s'), '.0f')} / "
            f"{_f(s.get('cpu_s'), '.0f')} ({ratio('cpu_s')}) | {_f(m.get('peak_rss_mb'), '.0f')}"
            f" / {_f(s.get('peak_rss_mb'), '.0f')} | {m.get('gps_fixes_used')}/"
            f"{m.get('gps_fixes_rejected')} / {s.get('gps_fixes_used')}/"
            f"{s.get('gps_fixes_rejected')} |")


def markdown(res: dict[str, Any]) -> str:
    """The README section."""
    mc = res["machine"]
    lines = [
        "",
        "## Filter against smoother (`benchmarks/smoother/`)",
        "",
        "- `compare.py [--seeds 1 2 3] [--duration-s 120] [--lags ...] [--real] [--readme]` "
        "→ `results/smoother_vs_msckf.json`: the MSCKF and the GTSAM fixed-lag smoother "
        "(`--backend smoother`, defaults: iSAM2 + QR, 1.1 s lag) through the pipeline on the "
        "same data, each run in its own subprocess (peak RSS from `getrusage`), the two "
        "back-ends alternating so the machine's load falls on both. "
        f"{mc['date']}, {mc['cpus']}-core container shared with other sessions (load "
        f"{_f(mc['load_avg_1_5_15'][0], '.1f') if mc.get('load_avg_1_5_15') else 'n/a'} at "
        "the start). Cells are `msckf / smoother (smoother ÷ msckf)`; ms per keyframe is "
        "the pipeline's per-frame time (front-end included).",
        "",
        "| data | GPS ATE m | ATE m (SE3) | ATE m in E | final yaw err ° | ms/kf median | "
        "ms/kf p99 | realtime × | CPU s | peak RSS MB | GPS used/rejected |",
        "|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for name, pair in res["pairs"].items():
        lines.append(pair_row(name, pair["msckf"], pair["smoother"]))
    if res.get("lag_sweep"):
        lines += ["", f"Lag sweep (smoother, `{res['lag_sweep_data']}`):", "",
                  "| lag s | ATE m (SE3) | ATE m in E | final yaw err ° | ms/kf median | "
                  "ms/kf p99 | back-end ms/kf median | CPU s |",
                  "|---|---|---|---|---|---|---|---|"]
        for lag, r in res["lag_sweep"].items():
            lines.append(f"| {lag} | {_f(r.get('ate_rmse_m'))} | "
                         f"{_f(r.get('ate_rmse_unaligned_m'))} | "
                         f"{_f(r.get('final_yaw_error_deg'))} | "
                         f"{_f(r.get('ms_per_frame_median'), '.1f')} | "
                         f"{_f(r.get('ms_per_frame_p99'), '.0f')} | "
                         f"{_f(r.get('backend_ms_per_keyframe_median'), '.1f')} | "
                         f"{_f(r.get('cpu_s'), '.0f')} |")
    if res.get("options"):
        lines += ["", "Smoother options on the same drive:", "",
                  "| option | ATE m (SE3) | ATE m in E | final yaw err ° | ms/kf median | "
                  "CPU s |", "|---|---|---|---|---|---|"]
        for name, r in res["options"].items():
            lines.append(f"| {name} | {_f(r.get('ate_rmse_m'))} | "
                         f"{_f(r.get('ate_rmse_unaligned_m'))} | "
                         f"{_f(r.get('final_yaw_error_deg'))} | "
                         f"{_f(r.get('ms_per_frame_median'), '.1f')} | "
                         f"{_f(r.get('cpu_s'), '.0f')} |")
    return "\n".join(lines) + "\n"


# --------------------------------------------------------------------------- main
def main(argv: list[str] | None = None) -> int:
    """Entry point (see the module docstring)."""
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", type=int, nargs="+", default=[1])
    ap.add_argument("--duration-s", type=float, default=120.0)
    ap.add_argument("--lags", type=float, nargs="*", default=[0.5, 1.1, 2.0, 3.0, 5.0])
    ap.add_argument("--no-options", action="store_true", help="skip the option runs")
    ap.add_argument("--real", action="store_true", help="also the real recordings")
    ap.add_argument("--real-max-seconds", type=float, default=None)
    ap.add_argument("--work", type=Path, default=Path("/tmp/gpsvwo-bench-smoother"))
    ap.add_argument("--out", type=Path, default=RESULTS / "smoother_vs_msckf.json")
    ap.add_argument("--readme", action="store_true", help="append to benchmarks/README.md")
    ap.add_argument("--worker", nargs=3, metavar=("DATASET", "BACKEND", "JSON"),
                    help=argparse.SUPPRESS)
    ap.add_argument("--no-camera", action="store_true", help=argparse.SUPPRESS)
    ap.add_argument("--max-seconds", type=float, default=None, help=argparse.SUPPRESS)
    a = ap.parse_args(argv)
    if a.worker:
        ds, backend, js = a.worker
        print(json.dumps(worker(ds, backend, json.loads(js), a.no_camera, a.max_seconds)))
        return 0
    a.work.mkdir(parents=True, exist_ok=True)
    try:
        load = list(os.getloadavg())
    except OSError:
        load = None
    res: dict[str, Any] = {
        "machine": {"date": datetime.date.today().isoformat(), "cpus": os.cpu_count(),
                    "load_avg_1_5_15": load, "python": platform.python_version(),
                    "platform": platform.platform(terse=True)},
        "pairs": {}, "lag_sweep": {}, "options": {}}
    data: list[tuple[str, Path, bool, float | None]] = [
        (f"city seed {s}, {int(a.duration_s)} s", simulate(a.work, s, a.duration_s), False, None)
        for s in a.seeds]
    if a.real:
        data += [(n, p, nc, a.real_max_seconds) for n, p, nc in real_datasets(a.work)]
    for i, (name, path, no_cam, max_s) in enumerate(data):
        order = ("msckf", "smoother") if i % 2 == 0 else ("smoother", "msckf")
        pair = {b: run_one(path, b, no_camera=no_cam, max_seconds=max_s) for b in order}
        res["pairs"][name] = {"msckf": pair["msckf"], "smoother": pair["smoother"],
                              "dataset": str(path), "no_camera": no_cam}
        print(pair_row(name, pair["msckf"], pair["smoother"]), flush=True)
    first = data[0][1]
    res["lag_sweep_data"] = data[0][0]
    for lag in a.lags:
        r = run_one(first, "smoother", {"lag_s": lag})
        res["lag_sweep"][str(lag)] = r
        print("lag", lag, {k: r.get(k) for k in ("ate_rmse_m", "final_yaw_error_deg",
                                                 "ms_per_frame_median", "cpu_s")}, flush=True)
    if not a.no_options:
        for name, over in (("batch smoother (LM, QR)", {"smoother": "batch"}),
                           ("no GPS gate (Huber only)", {"gps_chi2_prob": 1.0}),
                           ("Cauchy loss", {"gps_robust": "cauchy"}),
                           ("planar prior 0.01 rad / 0.05 m", {"planar_sigma_rad": 0.01}),
                           ("Cholesky", {"factorization": "CHOLESKY"})):
            r = run_one(first, "smoother", over)
            res["options"][name] = {"overrides": over, **r}
            print(name, {k: r.get(k) for k in ("ate_rmse_m", "final_yaw_error_deg",
                                               "ms_per_frame_median", "failures")}, flush=True)
    a.out.parent.mkdir(parents=True, exist_ok=True)
    a.out.write_text(json.dumps(res, indent=1, default=str) + "\n", encoding="utf-8")
    md = markdown(res)
    print(md)
    if a.readme:
        with open(REPO / "benchmarks" / "README.md", "a", encoding="utf-8") as fh:
            fh.write(md)
    return 0


if __name__ == "__main__":
    sys.exit(main())
