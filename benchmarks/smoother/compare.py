"""Filter against smoother: the MSCKF and the GTSAM fixed-lag smoother side by side (issue 6).

Every run goes through the pipeline (``Estimator(config).run(dataset)``, what ``gpsvwo run``
does) in its own subprocess, so that its peak memory (``resource.getrusage``'s
``ru_maxrss``) is its own; the back-ends alternate, run after run, so that the load of the
shared machine falls on both alike. Reported per run: ATE (SE(3)-aligned and in E), GPS ATE,
final yaw error and sigma, ms per keyframe (the pipeline's per-frame time, front-end included,
median and p99, and the back-end's own), realtime factor, CPU seconds, peak RSS.

Data sets (simulated with ``gpsvwo simulate --scenario city --seed S --duration-s D``,
feature level, into ``--work``):

* ``--seeds`` (default 1 2 3) with the simulator's default KAIST-like consumer GPS
  (Gauss-Markov bias, white noise, multipath);
* ``--white-seeds`` (default 1) with ``--gps-model white``.

Both back-ends run with their defaults (the smoother: iSAM2 + QR, 1.1 s lag, GPS bias
modelled; the MSCKF: whatever its config holds). Then a sweep of the smoother's lag on the
first drive (``--lags``, default 1.1 2 4 8 s) and a few options (bias off for either
back-end, batch smoother, no gate). ``--real`` adds Plaza1 / KITTI / Husky when
``../shared/data`` holds them (benchmarks/smoother/real_side_by_side.py does that in full).
Writes ``benchmarks/results/smoother_vs_msckf.json`` and ``.png``.

    python benchmarks/smoother/compare.py [--seeds 1 2 3] [--white-seeds 1]
        [--duration-s 180] [--lags 1.1 2 4 8] [--no-options] [--real] [--work DIR]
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

import numpy as np

REPO = Path(__file__).resolve().parents[2]
RESULTS = REPO / "benchmarks" / "results"
SHARED = Path(os.environ.get("GPSVWO_SHARED_DATA", REPO.parent / "shared" / "data"))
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
    from gpsvwo.config import with_keys
    from gpsvwo.pipeline import Estimator
    from gpsvwo.run_config import load_config

    cfg: dict[str, Any] = {"backend": backend}
    if no_camera:
        cfg["frontend"] = {"use_camera": False}
        cfg["tracker"] = "none"
    if max_seconds is not None:
        cfg["run"] = {"max_seconds": max_seconds}
    conf = with_keys(load_config(cfg), overrides)   # dotted keys from the root
    c0 = time.process_time()
    res = Estimator(conf).run(dataset)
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
        "divergence_recoveries": b.get("divergence_recoveries"),
        "gps_bias": b.get("gps_bias"),
        "bias_fields": {f"gps.bias.{k}": getattr(conf.gps.bias, k) for k in
                        ("sigma_h_m", "sigma_v_m", "tau_s")},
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
def simulate(work: Path, seed: int, duration_s: float, gps_model: str | None = None) -> Path:
    """``gpsvwo simulate --scenario city`` into ``work`` (kept when already there)."""
    tag = "" if gps_model is None else f"{gps_model}_"
    out = work / f"city_{tag}s{seed}_{int(duration_s)}s"
    if not (out / "sensor_data" / "gps.csv").exists():
        cmd = [PY, "-m", "gpsvwo", "simulate", "--scenario", "city", "--seed", str(seed),
               "--duration-s", str(duration_s), "--jobs", "1", "--no-progress", "--out",
               str(out)]
        if gps_model is not None:
            cmd += ["--gps-model", gps_model]
        subprocess.run(cmd, check=True, capture_output=True)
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
        "- `compare.py [--seeds 1 2 3] [--white-seeds 1] [--duration-s 180] [--lags ...]` "
        "→ `results/smoother_vs_msckf.json`/`.png`: the MSCKF and the GTSAM fixed-lag smoother "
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
def summary(res: dict[str, Any]) -> dict[str, Any]:
    """The issue's goal on the simulated pairs: smoother ATE ≤ MSCKF ATE at ≤ 2× runtime."""
    rows = []
    for name, pair in res["pairs"].items():
        m, s = pair["msckf"], pair["smoother"]
        if not name.startswith("city") or "error" in m or "error" in s:
            continue
        rows.append({"data": name,
                     "ate_ratio": s["ate_rmse_m"] / m["ate_rmse_m"],
                     "cpu_ratio": s["cpu_s"] / m["cpu_s"],
                     "ms_median_ratio": s["ms_per_frame_median"] / m["ms_per_frame_median"],
                     "backend_ms_median_ratio": (s["backend_ms_per_keyframe_median"]
                                                 / m["backend_ms_per_keyframe_median"])
                     if m.get("backend_ms_per_keyframe_median") else None,
                     "rss_ratio": s["peak_rss_mb"] / m["peak_rss_mb"],
                     "goal_met": bool(s["ate_rmse_m"] <= m["ate_rmse_m"]
                                      and s["cpu_s"] <= 2.0 * m["cpu_s"])})
    out: dict[str, Any] = {"rows": rows}
    if rows:
        out["ate_ratio_geomean"] = float(math.exp(np.mean([math.log(r["ate_ratio"])
                                                           for r in rows])))
        out["cpu_ratio_geomean"] = float(math.exp(np.mean([math.log(r["cpu_ratio"])
                                                           for r in rows])))
        out["goal_met_on"] = f"{sum(r['goal_met'] for r in rows)}/{len(rows)}"
    return out


def plot(res: dict[str, Any], path: Path) -> None:
    """ATE, CPU ms per keyframe and peak RSS per drive; the lag sweep (ATE and CPU).

    CPU time, not wall time: the machine is shared, and the wall-clock ms per keyframe
    follow its load (both are in the JSON)."""
    sys.path.insert(0, str(REPO / "benchmarks" / "msckf"))
    from _common import figure, save_png

    names = [n for n, p in res["pairs"].items() if "error" not in p["msckf"]
             and "error" not in p["smoother"]]
    fig = figure(13.0, 3.6)
    x = np.arange(len(names))
    short = [n.replace("city ", "").replace(", ", "\n") for n in names]
    def val(r: dict[str, Any], key: str) -> float:
        if key == "cpu_ms_per_frame":
            return 1e3 * r["cpu_s"] / r["frames"]
        return float(r[key])

    for j, (key, lab) in enumerate((("ate_rmse_m", "ATE (SE3) m"),
                                    ("cpu_ms_per_frame", "CPU ms / keyframe (mean, all)"),
                                    ("peak_rss_mb", "peak RSS MB"))):
        ax = fig.add_subplot(1, 4, j + 1)
        for k, (b, c) in enumerate((("msckf", "tab:blue"), ("smoother", "tab:orange"))):
            ax.bar(x + (k - 0.5) * 0.38, [val(res["pairs"][n][b], key) for n in names], 0.38,
                   label=b, color=c)
        if key == "ate_rmse_m":
            ax.plot(x, [res["pairs"][n]["msckf"].get("gps_ate_rmse_m") or np.nan
                        for n in names], "k_", ms=18, label="GPS ATE")
            ax.set_yscale("log")
        ax.set_xticks(x, short, fontsize=7)
        ax.set_title(lab, fontsize=9)
        if j == 0:
            ax.legend(fontsize=7)
    ax = fig.add_subplot(1, 4, 4)
    lags = [float(k) for k, r in res["lag_sweep"].items() if "error" not in r]
    if lags:
        rs = [res["lag_sweep"][str(lag)] for lag in lags]
        ax.plot(lags, [r["ate_rmse_m"] for r in rs], "o-", color="tab:orange", label="ATE m")
        ax.set_xticks(lags, [f"{v:g}" for v in lags])
        ax.set_xlabel("lag s")
        ax.set_ylabel("ATE (SE3) m", color="tab:orange")
        ax2 = ax.twinx()
        ax2.plot(lags, [1e3 * r["cpu_s"] / r["frames"] for r in rs], "s--", color="tab:gray",
                 label="CPU ms/kf")
        ax2.set_ylabel("CPU ms / keyframe (mean, all)", color="tab:gray")
        ax.set_title(f"lag sweep ({res['lag_sweep_data']})", fontsize=8)
    save_png(fig, path)


def main(argv: list[str] | None = None) -> int:
    """Entry point (see the module docstring)."""
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", type=int, nargs="*", default=[1, 2, 3])
    ap.add_argument("--white-seeds", type=int, nargs="*", default=[1])
    ap.add_argument("--duration-s", type=float, default=180.0)
    ap.add_argument("--lags", type=float, nargs="*", default=[1.1, 2.0, 4.0, 8.0])
    ap.add_argument("--no-options", action="store_true", help="skip the option runs")
    ap.add_argument("--real", action="store_true", help="also the real recordings")
    ap.add_argument("--real-max-seconds", type=float, default=None)
    ap.add_argument("--work", type=Path, default=Path("/tmp/gpsvwo-bench-smoother2"))
    ap.add_argument("--out", type=Path, default=RESULTS / "smoother_vs_msckf.json")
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
    t_start = time.perf_counter()
    from gpsvwo.provenance import PROVENANCE_KEY, provenance
    from gpsvwo.run_config import load_config

    res: dict[str, Any] = {
        PROVENANCE_KEY: provenance({"args": vars(a), "config": load_config(None)}),
        "machine": {"date": datetime.datetime.now(datetime.UTC).isoformat(timespec="minutes"),
                    "cpus": os.cpu_count(), "load_avg_1_5_15": load,
                    "python": platform.python_version(),
                    "platform": platform.platform(terse=True), "git_commit": git_commit()},
        "command": "python benchmarks/smoother/compare.py " + " ".join(sys.argv[1:]),
        "pairs": {}, "lag_sweep": {}, "options": {}}
    dur = int(a.duration_s)
    data: list[tuple[str, Path, bool, float | None]] = [
        (f"city seed {s}, kaist GPS, {dur} s", simulate(a.work, s, a.duration_s), False, None)
        for s in a.seeds]
    data += [(f"city seed {s}, white GPS, {dur} s", simulate(a.work, s, a.duration_s, "white"),
              False, None) for s in a.white_seeds]
    if a.real:
        data += [(n, p, nc, a.real_max_seconds) for n, p, nc in real_datasets(a.work)]
    for i, (name, path, no_cam, max_s) in enumerate(data):
        order = ("msckf", "smoother") if i % 2 == 0 else ("smoother", "msckf")
        pair = {b: run_one(path, b, no_camera=no_cam, max_seconds=max_s) for b in order}
        res["pairs"][name] = {"msckf": pair["msckf"], "smoother": pair["smoother"],
                              "dataset": str(path), "no_camera": no_cam}
        print(pair_row(name, pair["msckf"], pair["smoother"]), flush=True)
        save(res, a.out)
    first = data[0][1]
    res["lag_sweep_data"] = data[0][0]
    for lag in a.lags:
        r = run_one(first, "smoother", {"smoother.lag_s": lag})
        res["lag_sweep"][str(lag)] = r
        save(res, a.out)
        print("lag", lag, {k: r.get(k) for k in ("ate_rmse_m", "final_yaw_error_deg",
                                                 "ms_per_frame_median", "cpu_s", "error")},
              flush=True)
    if not a.no_options:
        for name, backend, over in (
                ("smoother, GPS bias off", "smoother", {"gps.bias.tau_s": 0.0}),
                ("msckf, GPS bias off", "msckf", {"gps.bias.tau_s": 0.0}),
                ("smoother, batch (LM, QR)", "smoother", {"smoother.smoother": "batch"}),
                ("smoother, no GPS gate (Huber only)", "smoother", {"gps.chi2_prob": 1.0})):
            r = run_one(first, backend, over)
            res["options"][name] = {"backend": backend, "overrides": over, **r}
            save(res, a.out)
            print(name, {k: r.get(k) for k in ("ate_rmse_m", "final_yaw_error_deg",
                                               "ms_per_frame_median", "failures", "skipped",
                                               "error")}, flush=True)
    res["wall_s"] = time.perf_counter() - t_start
    res[PROVENANCE_KEY] = provenance({"args": vars(a), "config": load_config(None)})  # the cost
    save(res, a.out)
    plot(res, a.out.with_suffix(".png"))
    print(markdown(res))
    print(json.dumps(res["summary"], indent=1))
    return 0


def save(res: dict[str, Any], out: Path) -> None:
    """Write the JSON so far (a partial run still leaves its figures), with the summary."""
    res["summary"] = summary(res)
    res["complete"] = "wall_s" in res
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(json.dumps(res, indent=1, default=str) + "\n", encoding="utf-8")


def git_commit() -> dict[str, Any]:
    """HEAD and the estimator files modified in the work tree (shared with other sessions).

    A snapshot copy of the tree (run from ``/tmp``, no ``.git``) carries them in
    ``GIT_HEAD.txt`` and ``WORKTREE_MODIFIED.txt``."""
    snap = REPO / "GIT_HEAD.txt"
    if snap.exists():
        mod = REPO / "WORKTREE_MODIFIED.txt"
        return {"head": snap.read_text().strip(), "snapshot_of_work_tree": True,
                "modified": mod.read_text().split() if mod.exists() else None}
    try:
        head = subprocess.run(["git", "rev-parse", "--short", "HEAD"], cwd=REPO, text=True,
                              capture_output=True, check=True).stdout.strip()
        mod = subprocess.run(["git", "status", "--porcelain", "--", "backends", "frontend",
                              "gpsvwo"], cwd=REPO, text=True, capture_output=True,
                             check=True).stdout.split()
    except (OSError, subprocess.CalledProcessError):
        return {"head": None}
    return {"head": head, "modified": mod}


if __name__ == "__main__":
    sys.exit(main())
