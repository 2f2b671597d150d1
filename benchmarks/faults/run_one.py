"""Run one back-end on one KAIST-format folder, in this process, and record every estimate.

``python benchmarks/faults/run_one.py FOLDER BACKEND OUT [--variant gps-vwo]
[--memory-every-s S] [--tracemalloc]`` writes ``OUT/estimates.csv`` (``t_ns,status,frame,x,y,z``
of every estimate, live, as the back-end published it), ``OUT/result.json`` (finished or the
error, metrics, the reader's skip counts, the back-end's diagnostics, peak RSS) and the
usual ``trajectory.tum``/``metrics.json``. With ``--memory-every-s`` it also samples the
resident set size (and with ``--tracemalloc`` the traced Python heap) every S seconds of data
into ``OUT/memory.csv``. Used by ``run_faults.py`` and ``../long_run/run_long.py``, one
subprocess per run so that each peak RSS is its own.

The origin of E is the simulator's (``simulation/truth.yaml``), so that the estimates and
``simulation/ground_truth.csv`` share one frame.
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import sys
import time
import traceback
from pathlib import Path

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")


def _rss_mb() -> float:
    with open("/proc/self/statm") as fh:
        return int(fh.read().split()[1]) * os.sysconf("SC_PAGE_SIZE") / 2**20


def _code_version() -> dict:
    """The commit, and a hash of the uncommitted back-end / front-end changes, at the start
    (the work tree is shared with people editing the back-ends while benchmarks run)."""
    import hashlib
    import subprocess

    repo = Path(__file__).resolve().parents[2]

    def git(*args: str) -> str:
        return subprocess.run(["git", "-C", str(repo), *args], capture_output=True,
                              text=True).stdout

    diff = git("diff", "HEAD", "--", "backends", "frontend", "gpsvwo/pipeline.py")
    return {"head": git("rev-parse", "--short", "HEAD").strip(),
            "uncommitted_diff_sha1": hashlib.sha1(diff.encode()).hexdigest()[:10] if diff
            else None}


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser()
    ap.add_argument("folder", type=Path)
    ap.add_argument("backend")
    ap.add_argument("out", type=Path)
    ap.add_argument("--variant", default="gps-vwo")
    ap.add_argument("--memory-every-s", type=float, default=None)
    ap.add_argument("--tracemalloc", action="store_true")
    ap.add_argument("--max-seconds", type=float, default=None,
                    help="process only the first S seconds of data")
    a = ap.parse_args(argv)

    import yaml

    from gpsvwo.pipeline import Estimator
    from gpsvwo.run_config import load_config

    truth = yaml.safe_load((a.folder / "simulation" / "truth.yaml").read_text())
    o = truth["origin"]
    cfg = load_config({"backend": a.backend, "variant": a.variant,
                       "tracker": "sim", "run": {"max_seconds": a.max_seconds},
                       "dataset": {"origin_lat_lon_alt": [o["lat_deg"], o["lon_deg"],
                                                          o["alt_m"]]}})
    a.out.mkdir(parents=True, exist_ok=True)
    est_fh = open(a.out / "estimates.csv", "w", encoding="utf-8")  # noqa: SIM115
    est_fh.write("t_ns,status,frame,x,y,z\n")
    mem_rows: list[tuple] = []
    if a.tracemalloc:
        import tracemalloc

        tracemalloc.start()
    state = {"t_first": None, "next_mem": 0.0}
    wall0 = time.perf_counter()

    def on_estimate(e) -> None:
        p = e.T_E_O[:3, 3]
        est_fh.write(f"{e.stamp_ns},{e.status.value},{e.frame},{p[0]:.4f},{p[1]:.4f},"
                     f"{p[2]:.4f}\n")
        if a.memory_every_s is None:
            return
        if state["t_first"] is None:
            state["t_first"] = e.stamp_ns
        t = (e.stamp_ns - state["t_first"]) * 1e-9
        if t >= state["next_mem"]:
            state["next_mem"] = t + a.memory_every_s
            row = [t, time.perf_counter() - wall0, _rss_mb(),
                   resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0]
            if a.tracemalloc:
                cur, peak = tracemalloc.get_traced_memory()
                row += [cur / 2**20, peak / 2**20]
            mem_rows.append(tuple(row))

    out: dict = {"folder": str(a.folder), "backend": a.backend, "variant": a.variant,
                 "code": _code_version()}
    try:
        res = Estimator(cfg, on_estimate=on_estimate).run(a.folder, out_dir=a.out)
        out.update(finished=True, metrics=res.metrics,
                   skipped=res.diagnostics.get("dataset_skipped", {}),
                   status_counts=res.diagnostics.get("status_counts", {}),
                   backend_diagnostics=res.diagnostics.get("backend", {}))
    except Exception as e:  # noqa: BLE001 - a failed run is a result
        out.update(finished=False, error=f"{type(e).__name__}: {e}",
                   traceback=traceback.format_exc(limit=8))
    finally:
        est_fh.close()
    out["wall_s"] = time.perf_counter() - wall0
    out["cpu_s"] = time.process_time()
    out["peak_rss_mb"] = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0
    if mem_rows:
        cols = "t_data_s,t_wall_s,rss_mb,peak_rss_mb" + (
            ",traced_mb,traced_peak_mb" if a.tracemalloc else "")
        (a.out / "memory.csv").write_text(
            cols + "\n" + "".join(",".join(f"{v:.3f}" for v in r) + "\n" for r in mem_rows))
    (a.out / "result.json").write_text(json.dumps(out, indent=1, default=str) + "\n")
    return 0 if out["finished"] else 3


if __name__ == "__main__":
    sys.exit(main())
