"""Long run (issue 10.5): a simulated 12 km city drive on both back-ends, memory vs length.

    nice python benchmarks/long_run/run_long.py --work /tmp/gpsvwo_long [--jobs 2]

Simulates ``gpsvwo simulate --scenario city --seed 1 --length-km K`` (feature-level camera,
the preset's KAIST-like GPS) for K = 2 and 12, runs ``backend: msckf`` and ``smoother``
(variant gps-vwo, default config, simulated tracker) on each in its own subprocess
(``../faults/run_one.py``), so that every peak RSS (``resource.getrusage().ru_maxrss``) is
that run's alone, and samples the resident set size every 30 s of data. Writes
``benchmarks/results/long_run.json`` and ``long_run.png`` (RSS against the distance driven).
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import time
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import numpy as np

from gpsvwo.provenance import PROVENANCE_KEY, provenance
from gpsvwo.run_config import load_config

HERE = Path(__file__).resolve().parent
REPO = HERE.parents[1]
RUN_ONE = REPO / "benchmarks" / "faults" / "run_one.py"
RESULTS = REPO / "benchmarks" / "results"
BACKENDS = ("msckf", "smoother")
LENGTHS_KM = (2.0, 12.0)
SEED = 1
SAMPLE_EVERY_S = 30.0
PROBE_S = 60.0


def _env() -> dict:
    return {**os.environ, "OPENBLAS_NUM_THREADS": "1"}


def simulate(work: Path, km: float) -> Path:
    out = work / f"city_{km:g}km"
    if not (out / "simulation" / "truth.yaml").exists():
        with open(work / f"simulate_{km:g}km.log", "w") as fh:
            rc = subprocess.run(["nice", "-n", "5", sys.executable, "-m", "gpsvwo", "simulate",
                                 "--scenario", "city", "--seed", str(SEED), "--length-km",
                                 str(km), "--out", str(out), "--force", "--no-progress"],
                                stdout=fh, stderr=subprocess.STDOUT, env=_env()).returncode
        assert rc == 0, (work / f"simulate_{km:g}km.log").read_text()
    return out


def _distance(folder: Path) -> tuple[np.ndarray, np.ndarray]:
    g = np.loadtxt(folder / "simulation" / "ground_truth.csv", delimiter=",",
                   usecols=(0, 1, 2, 3))
    s = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(g[:, 1:4], axis=0), axis=1))])
    return (g[:, 0] - g[0, 0]) * 1e-9, s


def _memory(path: Path) -> dict:
    if not path.exists():
        return {}
    a = np.loadtxt(path, delimiter=",", skiprows=1, ndmin=2)
    return {"t_data_s": a[:, 0].tolist(), "t_wall_s": a[:, 1].tolist(),
            "rss_mb": a[:, 2].tolist(), "peak_rss_mb": a[:, 3].tolist()}


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--work", type=Path, default=Path("/tmp/gpsvwo_long"))
    ap.add_argument("--jobs", type=int, default=2)
    ap.add_argument("--results", type=Path, default=RESULTS)
    ap.add_argument("--analyze-only", action="store_true")
    ap.add_argument("--probe", action="store_true",
                    help=f"also measure the peak RSS of the first {60} s of every run")
    a = ap.parse_args()
    a.work.mkdir(parents=True, exist_ok=True)
    t0 = time.perf_counter()
    folders = {km: simulate(a.work, km) for km in LENGTHS_KM}
    todo = [(km, b) for km in sorted(LENGTHS_KM, reverse=True) for b in BACKENDS]

    def one(item: tuple[float, str]) -> None:
        km, b = item
        out = a.work / "runs" / f"{km:g}km__{b}"
        out.mkdir(parents=True, exist_ok=True)
        t = time.perf_counter()
        with open(out / "log.txt", "w") as fh:
            rc = subprocess.run(["nice", "-n", "5", sys.executable, str(RUN_ONE),
                                 str(folders[km]), b, str(out), "--memory-every-s",
                                 str(SAMPLE_EVERY_S)], stdout=fh, stderr=subprocess.STDOUT,
                                env=_env()).returncode
        print(f"  {km:g} km {b:8s} exit {rc} {time.perf_counter() - t:6.0f} s", flush=True)

    def probe(item: tuple[float, str]) -> None:
        km, b = item
        out = a.work / "probe" / f"{km:g}km__{b}"
        out.mkdir(parents=True, exist_ok=True)
        with open(out / "log.txt", "w") as fh:
            subprocess.run(["nice", "-n", "5", sys.executable, str(RUN_ONE), str(folders[km]),
                            b, str(out), "--max-seconds", str(PROBE_S), "--memory-every-s", "10"],
                           stdout=fh, stderr=subprocess.STDOUT, env=_env())

    if not a.analyze_only:
        with ThreadPoolExecutor(max_workers=a.jobs) as ex:
            list(ex.map(one, todo))
    if a.probe:
        for item in todo:
            probe(item)
    probes = {}
    for km, b in todo:
        f = a.work / "probe" / f"{km:g}km__{b}" / "result.json"
        if f.exists():
            r = json.loads(f.read_text())
            probes[f"{km:g}km/{b}"] = {"peak_rss_mb": r.get("peak_rss_mb"),
                                       "finished": r.get("finished"),
                                       "code": r.get("code"), "wall_s": r.get("wall_s")}

    runs: dict = {}
    for km, b in todo:
        out = a.work / "runs" / f"{km:g}km__{b}"
        res = json.loads((out / "result.json").read_text()) if (out / "result.json").exists() \
            else {"finished": False, "error": "no result"}
        m = res.get("metrics") or {}
        t_s, dist = _distance(folders[km])
        mem = _memory(out / "memory.csv")
        if mem:
            mem["distance_km"] = (np.interp(mem["t_data_s"], t_s, dist) / 1e3).round(3).tolist()
        est_last = None
        if (out / "estimates.csv").exists():
            with open(out / "estimates.csv") as fh:
                lines = fh.readlines()
            if len(lines) > 1:
                est_last = (int(lines[-1].split(",")[0]) - int(lines[1].split(",")[0])) * 1e-9
        runs[f"{km:g}km/{b}"] = {
            "length_km": float(dist[-1] / 1e3), "duration_s": float(t_s[-1]), "backend": b,
            "finished": bool(bool(res.get("finished")) and est_last is not None
                             and est_last >= t_s[-1] - 15.0),
            "error": res.get("error"), "peak_rss_mb": res.get("peak_rss_mb"),
            "wall_s": res.get("wall_s"), "cpu_s": res.get("cpu_s"),
            "ate_se3_m": m.get("ate_rmse_m"), "ate_unaligned_m": m.get("ate_rmse_unaligned_m"),
            "gps_ate_m": m.get("gps_ate_rmse_m"), "realtime_factor": m.get("realtime_factor"),
            "frames": m.get("frames"), "last_estimate_s": est_last,
            "status_counts": res.get("status_counts"), "memory": mem}
    summary = {}
    for b in BACKENDS:
        r2, r12 = runs.get(f"2km/{b}"), runs.get(f"12km/{b}")
        if not (r2 and r12 and r2.get("peak_rss_mb") and r12.get("peak_rss_mb")):
            continue
        mem = r12["memory"]
        growth = None
        if mem and len(mem["rss_mb"]) > 4:
            d = np.array(mem["distance_km"])
            rss = np.array(mem["rss_mb"])
            keep = d >= 1.0   # after the start-up allocations
            if keep.sum() > 3:
                growth = float(np.polyfit(d[keep], rss[keep], 1)[0])
        summary[b] = {"peak_rss_2km_mb": r2["peak_rss_mb"], "peak_rss_12km_mb": r12["peak_rss_mb"],
                      "ratio_12_over_2": r12["peak_rss_mb"] / r2["peak_rss_mb"],
                      "rss_slope_mb_per_km_after_1km": growth}
    res = {"what": "issue 10 long run: memory against drive length",
           PROVENANCE_KEY: provenance({"args": vars(a), "config": load_config(None)}),
           "analyze_only": a.analyze_only,
           "simulate": f"gpsvwo simulate --scenario city --seed {SEED} --length-km K",
           "summary": summary, "runs": runs,
           "startup_probe": {"what": f"peak RSS of the first {PROBE_S:.0f} s of data only "
                             "(start-up: reading and converting the ground truth, the "
                             "initialization), separate subprocesses", "runs": probes},
           "wall_s": time.perf_counter() - t0}
    a.results.mkdir(parents=True, exist_ok=True)
    (a.results / "long_run.json").write_text(json.dumps(res, indent=1, default=str) + "\n")
    _plot(res, a.results / "long_run.png")
    print(json.dumps({"summary": summary, **{k: {kk: v[kk] for kk in (
        "length_km", "finished", "peak_rss_mb", "wall_s", "ate_se3_m", "error")}
        for k, v in runs.items()}}, indent=1, default=str))
    return 0


def _plot(res: dict, path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(1, 2, figsize=(11, 3.8))
    colors = {"msckf": "tab:blue", "smoother": "tab:orange"}
    for key, r in res["runs"].items():
        mem = r.get("memory")
        if not mem:
            continue
        ls = "-" if key.startswith("12") else "--"
        ax[0].plot(mem["distance_km"], mem["rss_mb"], ls, color=colors[r["backend"]], lw=1,
                   label=f"{key} (peak {r['peak_rss_mb']:.0f} MB)")
    ax[0].set_xlabel("distance driven (km)")
    ax[0].set_ylabel("resident set size (MB)")
    ax[0].set_ylim(bottom=0)
    ax[0].grid(alpha=0.3)
    ax[0].legend(fontsize=7)
    ax[0].set_title("RSS sampled every 30 s of data", fontsize=9)
    labels, vals, cols, probe = [], [], [], []
    probes = res.get("startup_probe", {}).get("runs", {})
    for b in BACKENDS:
        for km in ("2km", "12km"):
            r = res["runs"].get(f"{km}/{b}")
            if r and r.get("peak_rss_mb"):
                labels.append(f"{b}\n{km}")
                vals.append(r["peak_rss_mb"])
                cols.append(colors[b])
                probe.append((probes.get(f"{km}/{b}") or {}).get("peak_rss_mb") or 0.0)
    x = np.arange(len(labels))
    ax[1].bar(x - 0.2, vals, 0.4, color=cols, label="whole run")
    if any(probe):
        ax[1].bar(x + 0.2, probe, 0.4, color=cols, alpha=0.45, hatch="//",
                  label=f"first {PROBE_S:.0f} s only (after the reader's ground-truth fix)")
    ax[1].set_xticks(x, labels)
    ax[1].legend(fontsize=7, loc="upper left")
    ax[1].set_ylabel("peak RSS (MB), ru_maxrss")
    ax[1].set_title("peak memory: 2 km vs 12 km", fontsize=9)
    ax[1].grid(alpha=0.3, axis="y")
    fig.tight_layout()
    fig.savefig(path, dpi=80)


if __name__ == "__main__":
    sys.exit(main())
