"""Fault-injection benchmark (issue 10.2 and 10.4): both back-ends, every fault.

    nice python benchmarks/faults/run_faults.py --work /tmp/faults [--jobs 2]

1. Simulates a city drive (feature-level camera, white GPS N(0, diag(1, 1, 4)) m², so that
   the fault, not the receiver, dominates the error) and, for the standstill, a second drive
   whose simulator config has one 120 s stop (the simulator's ``stop_s``; no splicing).
2. Copies the folder once per fault and injects the fault into the copy's data files
   (``faults.py``): GPS jumps of 50, 200 and 500 m held for 10 s, a 120 s GPS outage, a 20 s
   camera blackout (no features), a 2 s burst of 15 % slip of the left wheel, and the GPS
   clock going 3 s backwards for 20 s.
3. Runs ``backend: msckf`` and ``backend: smoother`` (variant gps-vwo, default config) on
   each, one subprocess per run (``run_one.py``), two at a time.
4. Per run: finished or not, ATE (SE(3)-aligned RMSE, the pipeline's), the position error
   in E against the simulator's exact ground truth (no alignment), its maximum from the
   fault's start on, the recovery time (after the fault's end, until the error is back below
   ``max(2 x its RMS over the 40 s before the fault, 0.5 m)`` and stays there for 5 s), and
   the share of estimates with status DEGRADED during the fault (and before it).

Writes ``benchmarks/results/faults.json``, ``faults.md`` and ``faults.png``.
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
import yaml

HERE = Path(__file__).resolve().parent
REPO = HERE.parents[1]
RESULTS = REPO / "benchmarks" / "results"
sys.path.insert(0, str(HERE))

from gpsvwo.provenance import PROVENANCE_KEY, provenance  # noqa: E402
from gpsvwo.run_config import load_config  # noqa: E402
from gpsvwo.testing import faults  # noqa: E402

BACKENDS = ("msckf", "smoother")
BASE_SEED, BASE_DURATION_S = 2, 220.0
STANDSTILL_SEED = 7
STANDSTILL_CONFIG = {"trajectory": {"duration_s": 290.0, "stop_probability": 0.12,
                                    "stop_s": [120.0, 120.0]}}
PRE_WINDOW_S = 40.0
SETTLE_S = 5.0
FLOOR_M = 0.5

#: name -> (injector, kwargs); times in s from the first encoder stamp.
FAULTS = {
    "baseline": (None, {}),
    "gps_jump_50m": (faults.gps_jump, dict(start_s=100.0, duration_s=10.0, offset_m=50.0)),
    "gps_jump_200m": (faults.gps_jump, dict(start_s=100.0, duration_s=10.0, offset_m=200.0)),
    "gps_jump_500m": (faults.gps_jump, dict(start_s=100.0, duration_s=10.0, offset_m=500.0)),
    "gps_outage_120s": (faults.gps_outage, dict(start_s=60.0, duration_s=120.0)),
    "camera_blackout_20s": (faults.camera_blackout, dict(start_s=100.0, duration_s=20.0)),
    "wheel_slip_burst": (faults.wheel_slip, dict(start_s=100.0, duration_s=2.0,
                                                 fraction=0.15)),
    "gps_time_backwards": (faults.time_backwards, dict(start_s=100.0, duration_s=20.0,
                                                       back_s=3.0)),
    "standstill_120s": ("standstill", {}),
}


def _sh(cmd: list[str], log: Path, timeout: float | None = None) -> int:
    with open(log, "w") as fh:
        return subprocess.run(["nice", "-n", "5", *cmd], stdout=fh, stderr=subprocess.STDOUT,
                              timeout=timeout,
                              env={**os.environ, "OPENBLAS_NUM_THREADS": "1"}).returncode


def simulate(work: Path) -> tuple[Path, Path]:
    base, still = work / "base", work / "standstill_drive"
    py = sys.executable
    if not (base / "simulation" / "truth.yaml").exists():
        rc = _sh([py, "-m", "gpsvwo", "simulate", "--scenario", "city", "--seed",
                  str(BASE_SEED), "--duration-s", str(BASE_DURATION_S), "--gps-model", "white",
                  "--out", str(base), "--force", "--no-progress"], work / "simulate_base.log")
        assert rc == 0, (work / "simulate_base.log").read_text()
    if not (still / "simulation" / "truth.yaml").exists():
        cfg = work / "standstill.yaml"
        cfg.write_text(yaml.safe_dump(STANDSTILL_CONFIG))
        rc = _sh([py, "-m", "gpsvwo", "simulate", "--scenario", "city", "--seed",
                  str(STANDSTILL_SEED), "--config", str(cfg), "--gps-model", "white",
                  "--out", str(still), "--force", "--no-progress"],
                 work / "simulate_standstill.log")
        assert rc == 0, (work / "simulate_standstill.log").read_text()
    return base, still


def prepare(work: Path, base: Path, still: Path, names: list[str]) -> dict[str, dict]:
    cases: dict[str, dict] = {}
    for name in names:
        fn, kw = FAULTS[name]
        if fn is None:
            cases[name] = {"folder": base, "fault": None}
        elif fn == "standstill":
            truth = yaml.safe_load((still / "simulation" / "truth.yaml").read_text())
            long_stops = [s for s in truth["trajectory"]["standstills_s"] if s[1] >= 60.0]
            a, d = long_stops[0]
            cases[name] = {"folder": still, "fault": {
                "name": name, "start_s": float(a), "end_s": float(a + d),
                "params": {"how": "simulator config (one 120 s stop), no injection",
                           "config": STANDSTILL_CONFIG, "seed": STANDSTILL_SEED},
                "edited": {}}}
        else:
            dst = faults.copy_sequence(base, work / "cases" / name)
            rec = fn(dst, **kw)
            cases[name] = {"folder": dst, "fault": rec.as_dict()}
    return cases


def run_all(work: Path, cases: dict[str, dict], jobs: int, timeout_s: float,
            keep: bool = False) -> None:
    todo = [(name, b) for name in cases for b in BACKENDS
            if not (keep and (work / "runs" / f"{name}__{b}" / "result.json").exists())]

    def one(item: tuple[str, str]) -> None:
        name, b = item
        out = work / "runs" / f"{name}__{b}"
        out.mkdir(parents=True, exist_ok=True)
        t0 = time.perf_counter()
        try:
            rc = _sh([sys.executable, str(HERE / "run_one.py"), str(cases[name]["folder"]), b,
                      str(out)], out / "log.txt", timeout=timeout_s)
        except subprocess.TimeoutExpired:
            rc = "timeout"
        if not (out / "result.json").exists():
            (out / "result.json").write_text(json.dumps(
                {"finished": False, "error": f"process ended without a result (exit {rc})"}))
        print(f"  {name:22s} {b:8s} exit {rc}  {time.perf_counter() - t0:6.0f} s", flush=True)

    with ThreadPoolExecutor(max_workers=jobs) as ex:
        list(ex.map(one, todo))


# --------------------------------------------------------------------------- analysis
def _ground_truth(folder: Path) -> tuple[np.ndarray, np.ndarray]:
    g = np.loadtxt(folder / "simulation" / "ground_truth.csv", delimiter=",", usecols=(0, 1, 2, 3),
                   dtype=np.float64)
    return g[:, 0], g[:, 1:4]


def _estimates(path: Path) -> dict[str, np.ndarray]:
    t, st, fr, p = [], [], [], []
    with open(path) as fh:
        next(fh)
        for line in fh:
            c = line.rstrip("\n").split(",")
            t.append(int(c[0]))
            st.append(c[1])
            fr.append(c[2])
            p.append([float(c[3]), float(c[4]), float(c[5])])
    return {"t": np.array(t, dtype=np.int64), "status": np.array(st), "frame": np.array(fr),
            "p": np.array(p, dtype=np.float64).reshape(-1, 3)}


def analyze_run(folder: Path, run_dir: Path, fault: dict | None) -> dict:
    res = json.loads((run_dir / "result.json").read_text())
    row: dict = {"finished": bool(res.get("finished")), "error": res.get("error"),
                 "wall_s": res.get("wall_s"), "peak_rss_mb": res.get("peak_rss_mb"),
                 "code": res.get("code")}
    m = res.get("metrics") or {}
    row.update(ate_se3_m=m.get("ate_rmse_m"), ate_unaligned_m=m.get("ate_rmse_unaligned_m"),
               gps_used=m.get("gps_fixes_used"), gps_rejected=m.get("gps_fixes_rejected"),
               skipped=res.get("skipped"), status_counts=res.get("status_counts"))
    bd = res.get("backend_diagnostics") or {}
    row["backend_notes"] = {k: v for k, v in bd.items()
                            if any(w in k for w in ("diverg", "reinit", "recover", "guard",
                                                    "reset", "zupt", "stand", "slip"))}
    est_file = run_dir / "estimates.csv"
    if not est_file.exists():
        return row
    est = _estimates(est_file)
    t0 = faults.t0_ns(folder)
    gt_t, gt_p = _ground_truth(folder)
    end_s = (gt_t[-1] - t0) * 1e-9
    inE = est["frame"] == "E"
    t = (est["t"][inE] - t0) * 1e-9
    if len(t) == 0:
        row["note"] = "no estimate in E"
        return row
    p_gt = np.column_stack([np.interp(est["t"][inE].astype(np.float64), gt_t, gt_p[:, k])
                            for k in range(3)])
    err = np.linalg.norm(est["p"][inE] - p_gt, axis=1)
    status = est["status"][inE]
    row["last_estimate_s"] = float(t[-1])
    row["data_end_s"] = float(end_s)
    row["finished"] = row["finished"] and bool(t[-1] >= end_s - 2.0)
    row["err_rms_m"] = float(np.sqrt(np.mean(err**2)))
    row["err_max_m"] = float(np.max(err))
    row["series"] = {"t_s": np.round(t[::5], 2).tolist(), "err_m": np.round(err[::5], 3).tolist()}
    if fault is None:
        return row
    a, b = fault["start_s"], fault["end_s"]
    pre = (t >= a - PRE_WINDOW_S) & (t < a)
    pre_rms = float(np.sqrt(np.mean(err[pre] ** 2))) if np.any(pre) else float("nan")
    thr = max(2.0 * pre_rms, FLOOR_M) if np.isfinite(pre_rms) else float("nan")
    during = (t >= a) & (t < b)
    after_start = t >= a
    row.update(pre_fault_rms_m=pre_rms, threshold_m=thr,
               err_max_from_fault_m=float(np.max(err[after_start])) if np.any(after_start)
               else None,
               err_at_fault_end_m=float(np.interp(b, t, err)) if t[-1] >= b else None,
               err_rms_last_20s_m=float(np.sqrt(np.mean(err[t >= t[-1] - 20.0] ** 2))))
    row["degraded_during_fault"] = (float(np.mean(status[during] == "degraded"))
                                    if np.any(during) else None)
    row["degraded_before_fault"] = (float(np.mean(status[pre] == "degraded"))
                                    if np.any(pre) else None)
    post = t >= b
    row["degraded_after_fault"] = (float(np.mean(status[post] == "degraded"))
                                   if np.any(post) else None)
    # recovery: first t_r >= b with err < thr on [t_r, t_r + SETTLE_S]
    if not np.isfinite(thr) or t[-1] < b:
        row["recovery_s"] = None
        return row
    if np.all(err[after_start] < thr):
        row["recovery_s"] = 0.0
        row["recovery_note"] = "error never left the band"
        return row
    rec = None
    idx = np.flatnonzero(post)
    bad = err >= thr
    for i in idx:
        j = (t >= t[i]) & (t <= t[i] + SETTLE_S)
        if not np.any(bad[j]) and t[i] + SETTLE_S <= t[-1] + 1e-9:
            rec = float(t[i] - b)
            break
    row["recovery_s"] = rec
    if rec is None:
        row["recovery_note"] = "not back within the band before the end of the data"
    return row


def analyze(work: Path, cases: dict[str, dict], fallback: Path | None = None) -> dict:
    """Analyze every run of ``work``; a run missing there is taken from ``fallback`` (an
    earlier benchmark's work folder) and marked so in its row."""
    out: dict = {}
    fb_cases = (json.loads((fallback / "cases.json").read_text())
                if fallback is not None and (fallback / "cases.json").exists() else {})
    for name, case in cases.items():
        rows = {}
        for b in BACKENDS:
            d = work / "runs" / f"{name}__{b}"
            if (d / "result.json").exists():
                rows[b] = analyze_run(Path(case["folder"]), d, case["fault"])
                rows[b]["from"] = str(work)
            elif name in fb_cases and (fallback / "runs" / f"{name}__{b}" / "result.json").exists():
                fc = fb_cases[name]
                rows[b] = analyze_run(Path(fc["folder"]), fallback / "runs" / f"{name}__{b}",
                                      fc["fault"])
                rows[b]["from"] = f"{fallback} (earlier run)"
        out[name] = {"fault": case["fault"], "runs": rows}
    return out


def _fmt(v, spec=".2f", none="—") -> str:
    if v is None or (isinstance(v, float) and not np.isfinite(v)):
        return none
    return f"{v:{spec}}"


def _when_and_machine(res: dict) -> str:
    prov = res.get(PROVENANCE_KEY) or {}
    m = prov.get("machine") or {}
    return (f"{prov.get('date', '?')}, commit {str(prov.get('commit'))[:12]}"
            f"{' (dirty)' if prov.get('dirty') else ''}, {m.get('arch', '?')}, "
            f"{m.get('cpus', '?')} cores, Python {m.get('python', '?')}")


def write_markdown(res: dict, path: Path) -> None:
    lines = [
        "# Fault-injection benchmark (`benchmarks/faults/run_faults.py`)",
        "",
        f"{_when_and_machine(res)}. Drive: `gpsvwo simulate --scenario city --seed "
        f"{BASE_SEED} --duration-s {BASE_DURATION_S:.0f} --gps-model white` (feature-level "
        f"camera); standstill: seed {STANDSTILL_SEED} with `{STANDSTILL_CONFIG}`. Variant "
        "gps-vwo, default config, tracker sim. Error = |p_est - p_true| in E, live estimates, "
        "no alignment. Band = max(2 x pre-fault RMS, 0.5 m); recovery = time after the "
        f"fault's end until the error is inside the band for {SETTLE_S:.0f} s.",
        "",
        "| fault | window (s) | back-end | finished | ATE SE3 (m) | max error from fault (m)"
        " | pre-fault RMS (m) | recovery (s) | DEGRADED during / before fault | GPS used / "
        "rejected | skipped records |",
        "|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for name, case in res["cases"].items():
        f = case["fault"]
        win = "—" if f is None else f"{f['start_s']:.0f}–{f['end_s']:.0f}"
        for b, r in case["runs"].items():
            fin = "yes" if r.get("finished") else f"**no** ({r.get('error') or r.get('note')})"
            if "earlier run" in str(r.get("from", "")):
                fin += " ¹"
            deg = "—"
            if r.get("degraded_during_fault") is not None:
                deg = (f"{100 * r['degraded_during_fault']:.0f} % / "
                       f"{100 * (r.get('degraded_before_fault') or 0):.0f} %")
            rec = _fmt(r.get("recovery_s"), ".1f", none="not recovered") if f else "—"
            maxe = r.get("err_max_from_fault_m") if f else r.get("err_max_m")
            skipped = r.get("skipped") or {}
            sk = ", ".join(f"{k}: {v}" for k, v in skipped.items()) or "0"
            lines.append(
                f"| {name} | {win} | {b} | {fin} | {_fmt(r.get('ate_se3_m'))} | {_fmt(maxe)} | "
                f"{_fmt(r.get('pre_fault_rms_m'))} | {rec} | {deg} | "
                f"{r.get('gps_used', '—')} / {r.get('gps_rejected', '—')} | {sk} |")
    if any("earlier run" in str(r.get("from", "")) for c in res["cases"].values()
           for r in c["runs"].values()):
        lines += ["", "¹ from the earlier benchmark run (not re-run in time)."]
    versions = sorted({json.dumps(r.get("code"), sort_keys=True)
                       for c in res["cases"].values() for r in c["runs"].values()})
    lines += ["", "Code of the runs (commit, hash of uncommitted back-end/front-end changes; "
              "the work tree is shared with the back-end work): "
              + "; ".join(f"`{v}`" for v in versions)]
    lines += ["", "Back-end diagnostics mentioning divergence / re-initialization / standstill "
              "(when the back-end reports any):", ""]
    for name, case in res["cases"].items():
        for b, r in case["runs"].items():
            if r.get("backend_notes"):
                lines.append(f"- {name} / {b}: `{json.dumps(r['backend_notes'])}`")
    path.write_text("\n".join(lines) + "\n")


def plot(res: dict, path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    names = list(res["cases"])
    ncol = 3
    nrow = (len(names) + ncol - 1) // ncol
    fig, axes = plt.subplots(nrow, ncol, figsize=(13, 3.1 * nrow), squeeze=False)
    colors = {"msckf": "tab:blue", "smoother": "tab:orange"}
    for ax, name in zip(axes.ravel(), names, strict=False):
        case = res["cases"][name]
        f = case["fault"]
        if f is not None:
            ax.axvspan(f["start_s"], f["end_s"], color="tab:red", alpha=0.15, lw=0)
        for b, r in case["runs"].items():
            s = r.get("series")
            if not s:
                continue
            ax.plot(s["t_s"], np.maximum(s["err_m"], 1e-2), color=colors.get(b), lw=0.9,
                    label=f"{b}" + ("" if r.get("finished") else " (did not finish)"))
            if r.get("threshold_m"):
                ax.axhline(r["threshold_m"], color=colors.get(b), lw=0.6, ls=":")
        ax.set_yscale("log")
        ax.set_title(name, fontsize=9)
        ax.grid(alpha=0.3, which="both")
        ax.set_xlabel("t (s)", fontsize=8)
        ax.set_ylabel("position error (m)", fontsize=8)
        ax.tick_params(labelsize=7)
        ax.legend(fontsize=7)
    for ax in axes.ravel()[len(names):]:
        ax.axis("off")
    fig.suptitle("Position error in E under injected faults (shaded: fault; dotted: recovery band)",
                 fontsize=10)
    fig.tight_layout()
    fig.savefig(path, dpi=80)


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--work", type=Path, default=Path("/tmp/gpsvwo_faults"))
    ap.add_argument("--jobs", type=int, default=2)
    ap.add_argument("--only", nargs="*", default=None, help="fault names (default: all)")
    ap.add_argument("--analyze-only", action="store_true")
    ap.add_argument("--keep", action="store_true",
                    help="do not re-run a case x back-end whose result is already in --work")
    ap.add_argument("--timeout-s", type=float, default=3600.0)
    ap.add_argument("--results", type=Path, default=RESULTS)
    ap.add_argument("--fallback-work", type=Path, default=None,
                    help="an earlier --work folder: its runs stand in for runs missing here")
    a = ap.parse_args()
    names = a.only or list(FAULTS)
    a.work.mkdir(parents=True, exist_ok=True)
    t0 = time.perf_counter()
    base, still = simulate(a.work)
    cases = prepare(a.work, base, still, names) if not a.analyze_only else None
    if cases is None:
        cases = json.loads((a.work / "cases.json").read_text())
        if a.fallback_work is not None:
            fb = json.loads((a.fallback_work / "cases.json").read_text())
            cases = {n: cases.get(n, fb.get(n)) for n in FAULTS if n in cases or n in fb}
    else:
        run_all_cases = cases
        cj = a.work / "cases.json"
        merged = json.loads(cj.read_text()) if (a.keep and cj.exists()) else {}
        merged.update({k: {"folder": str(v["folder"]), "fault": v["fault"]}
                       for k, v in cases.items()})
        cj.write_text(json.dumps(merged, indent=1))
        run_all(a.work, run_all_cases, a.jobs, a.timeout_s, keep=a.keep)
        cases = {n: merged[n] for n in FAULTS if n in merged}
        crashed = sorted(p.parent.name for p in (a.work / "runs").glob("*/result.json")
                         if str(json.loads(p.read_text()).get("error") or "").startswith(
                             "process ended without a result"))
        if crashed:
            print(f"error: {len(crashed)} runs ended without a result ({', '.join(crashed)}); "
                  f"their log.txt under {a.work / 'runs'} says why; no results written",
                  file=sys.stderr)
            return 1
    res = {"what": "issue 10 fault-injection benchmark",
           PROVENANCE_KEY: provenance({"args": vars(a), "config": load_config(None)}),
           "analyze_only": a.analyze_only,
           "definitions": {"pre_window_s": PRE_WINDOW_S, "band": "max(2 x pre-fault RMS, "
                           f"{FLOOR_M} m)", "settle_s": SETTLE_S},
           "cases": analyze(a.work, cases, a.fallback_work),
           "wall_s": time.perf_counter() - t0}
    a.results.mkdir(parents=True, exist_ok=True)
    slim = json.loads(json.dumps(res, default=str))
    (a.results / "faults.json").write_text(json.dumps(slim, indent=1) + "\n")
    write_markdown(slim, a.results / "faults.md")
    plot(slim, a.results / "faults.png")
    print((a.results / "faults.md").read_text())
    return 0


if __name__ == "__main__":
    sys.exit(main())
