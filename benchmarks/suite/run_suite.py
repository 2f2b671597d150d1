"""The issue-7 benchmark suite: Table I on simulated KAIST-format drives plus the real rows.

Sequences (simulated with ``gpsvwo simulate --config benchmarks/suite/world.yaml``, KAIST
layout, feature-level camera; rendered images and the KLT tracker with ``--images``):

======================  =====  ===========================================================
ID                      km     what
======================  =====  ===========================================================
city-s1, city-s2        2.5    street grid, KAIST-like GPS (Gauss-Markov bias + multipath)
city-slip-s3            2.5    the same, plus wheel-slip bursts (2 per km)
outage-s1               4      GPS outages of 20, 45 and 75 s (paper Fig. 6)
noisy-gps-s1            5      a poor receiver (GPS ATE about 20 m, like urban36)
city-s4                 2.5    street grid, KAIST-like GPS (a fourth seed)
long-s1                 11     the long KAIST sequences (urban28/31/37-39); --with-long
======================  =====  ===========================================================

Real rows (``../shared/data``, skipped when absent), converted by ``benchmarks/real/``:
Plaza1 (real wheels, RTK truth, simulated white GPS), KITTI seq1 (real images, left wheel
diameter +2 %), the Husky bag (real consumer GPS, no ground truth).

Then ``gpsvwo bench`` runs every sequence x {msckf, smoother} x {vwo, gps-vwo-fixed,
gps-vwo} on a Dask ``LocalCluster`` and writes the tables; this script copies ``table.md``
(SE(3)-aligned, Table I), ``table_in_E.md`` (no alignment), ``results.json`` and
palette-quantized plots into ``benchmarks/results/suite/``.

    python benchmarks/suite/run_suite.py [--work /tmp/gpsvwo-suite] [--jobs 2]
        [--only city-s1 ...] [--duration-s S (smoke test)] [--no-real]
        [--images (rendered drives, the KLT tracker; results in suite_rendered/)]
    python benchmarks/suite/run_suite.py --retable     # the committed results re-tabled
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import subprocess
import sys
import time
from pathlib import Path

from gpsvwo.provenance import PROVENANCE_KEY, provenance

ROOT = Path(__file__).resolve().parents[2]
RESULTS = ROOT / "benchmarks" / "results" / "suite"
RESULTS_RENDERED = ROOT / "benchmarks" / "results" / "suite_rendered"
WORLD = Path(__file__).resolve().parent / "world.yaml"
SHARED = Path(os.environ.get("GPSVWO_SHARED_DATA", ROOT.parent / "shared" / "data"))

# id -> (scenario, seed, extra simulate arguments)
SIMULATED: dict[str, tuple[str, int, list[str]]] = {
    "city-s1": ("city", 1, []),
    "city-s2": ("city", 2, []),
    "city-slip-s3": ("city", 3, ["slip"]),
    "outage-s1": ("outage", 1, []),
    "noisy-gps-s1": ("noisy-gps", 1, []),
    "city-s4": ("city", 4, []),
    "long-s1": ("long", 1, []),
}
# long-s1 (11 km, 40 % of the suite's data) only with --with-long: on this 2-core machine the
# whole suite with it takes ~1.5 h; the 12 km memory run is benchmarks/long_run/.
DEFAULT = [k for k in SIMULATED if k != "long-s1"]


def _run(cmd: list[str], **kw) -> None:
    print("+", " ".join(str(c) for c in cmd), flush=True)
    subprocess.run([str(c) for c in cmd], check=True, **kw)


def _gpsvwo() -> str:
    exe = Path(sys.executable).with_name("gpsvwo")
    return str(exe) if exe.exists() else "gpsvwo"


def simulate(work: Path, only: list[str] | None, duration_s: float | None,
             images: bool = False) -> list[Path]:
    out = []
    for sid, (scenario, seed, extra) in SIMULATED.items():
        if sid not in (only or DEFAULT):
            continue
        folder = work / "sequences" / sid
        if not (folder / "simulation" / "truth.yaml").exists():
            cfg = WORLD
            if "slip" in extra:
                cfg = work / "world_slip.yaml"
                cfg.write_text(WORLD.read_text() + "  slip_bursts_per_km: 2.0\n")
            cmd = [_gpsvwo(), "simulate", "--scenario", scenario, "--seed", seed,
                   "--config", cfg, "--out", folder, "--force", "--no-progress"]
            if duration_s:
                cmd += ["--duration-s", duration_s]
            if images:
                cmd.append("--images")
            _run(cmd)
        out.append(folder)
    return out


def real_rows(work: Path) -> list[str]:
    rows: list[str] = []
    py = sys.executable
    plaza = SHARED / "plaza1_wheel"
    if plaza.is_dir():
        f = work / "real" / "plaza1"
        if not (f / "calibration").exists():
            _run([py, ROOT / "benchmarks/real/plaza1_to_kaist.py", f, "--seed", 0])
        rows.append(f"{f}:real")
    kitti = SHARED / "kitti_odometry_seq1"
    if kitti.is_dir():
        f = work / "real" / "kitti-seq1"
        if not (f / "calibration").exists():
            _run([py, ROOT / "benchmarks/real/kitti_to_kaist.py", f, "--seed", 0,
                  "--mosaic", "inverse"])
        rows.append(f"{f}:real")
    bag = SHARED / "husky_robot_localization" / "test1.bag"
    if bag.is_file():
        rows.append(f"{bag}:real")
    return rows


def quantize(src: Path, dst: Path) -> None:
    try:
        from PIL import Image
    except ImportError:
        shutil.copy(src, dst)
        return
    with Image.open(src) as im:
        q = im.convert("RGB").quantize(colors=128, method=Image.Quantize.MEDIANCUT)
    q.save(dst, format="PNG", optimize=True)


def retable_results(results_dir: Path, real_max_seconds: float) -> int:
    """``--retable``: the committed results re-described and re-tabled (no run repeated)."""
    from gpsvwo.bench import build_table, retable

    for name in ("_real", ""):
        path = results_dir / f"results{name}.json"
        if not path.is_file():
            continue
        old = json.loads(path.read_text())
        secs = real_max_seconds if name and real_max_seconds else None
        res = retable(old, max_seconds=secs)
        res.setdefault("suite", {})["retabled"] = (
            f"{time.strftime('%Y-%m-%d %H:%M UTC', time.gmtime())}: sequences described "
            "again and tables rewritten by run_suite.py --retable; the runs are those above")
        path.write_text(json.dumps(res, indent=1) + "\n")
        (results_dir / f"table{name}.md").write_text(build_table(res))
        (results_dir / f"table{name}_in_E.md").write_text(build_table(res, "none"))
        print(f"rewrote {path} and its tables")
    return 0


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--work", type=Path, default=None,
                    help="scratch folder (default /tmp/gpsvwo-suite, with --images "
                         "/tmp/gpsvwo-suite-rendered)")
    ap.add_argument("--jobs", type=int, default=2)
    ap.add_argument("--executor", choices=["local", "dask"], default="dask")
    ap.add_argument("--only", nargs="*", help="simulated sequence ids to keep")
    ap.add_argument("--duration-s", type=float, help="shorten every simulated drive (smoke)")
    ap.add_argument("--no-real", action="store_true")
    ap.add_argument("--with-long", action="store_true", help="add the 11 km long-s1 drive")
    ap.add_argument("--backends", default="msckf,smoother")
    ap.add_argument("--real-max-seconds", type=float, default=0.0,
                    help="the real rows run as a second bench on their first S seconds "
                         "(0, the default: whole; both back-ends need ~0.02-0.03 CPU s per "
                         "data second on the camera-less Plaza1 and Husky)")
    ap.add_argument("--images", action="store_true",
                    help="render the simulated drives (0.9 GB per 2.5 km) so that the runs use "
                         "the front-end's KLT tracker on the images instead of the simulator's "
                         "feature tracks; default --work /tmp/gpsvwo-suite-rendered and "
                         "--results benchmarks/results/suite_rendered, real rows off")
    ap.add_argument("--results", type=Path, default=None)
    ap.add_argument("--retable", action="store_true",
                    help="run nothing: describe the committed results' sequences again (their "
                         "data must still be where the results say) and rewrite the tables, "
                         "results{,_real}.json and table{,_real}_in_E.md in --results")
    args = ap.parse_args(argv)
    if args.results is None:
        args.results = RESULTS_RENDERED if args.images else RESULTS
    if args.work is None:
        args.work = Path("/tmp/gpsvwo-suite-rendered" if args.images else "/tmp/gpsvwo-suite")
    if args.images:
        args.no_real = True  # the real rows are the same with or without rendering
    t0 = time.time()
    if args.retable:
        return retable_results(args.results, args.real_max_seconds)
    args.work.mkdir(parents=True, exist_ok=True)
    only = args.only or (list(SIMULATED) if args.with_long else None)
    datasets = [f"{p}:sim" for p in simulate(args.work, only, args.duration_s, args.images)]
    real = [] if args.no_real else real_rows(args.work)
    env = dict(os.environ, OPENBLAS_NUM_THREADS="1")
    args.results.mkdir(parents=True, exist_ok=True)
    for name, sets, extra in (("_real", real, ["--max-seconds", args.real_max_seconds]
                               if args.real_max_seconds else []),
                              ("", datasets, [])):
        if not sets:
            continue
        bench = args.work / f"bench{name}"
        _run([_gpsvwo(), "bench", "--datasets", *sets, "--backends", args.backends,
              "--executor", args.executor, "--jobs", args.jobs, "--out", bench, "--force",
              "--no-progress", *extra], env=env)
        shutil.copy(bench / "table.md", args.results / f"table{name}.md")
        shutil.copy(bench / "table_in_E.md", args.results / f"table{name}_in_E.md")
        res = json.loads((bench / "results.json").read_text())
        res["suite"] = {"world": WORLD.read_text(), "bench_args": [str(x) for x in extra],
                        "bench_provenance": res.pop(PROVENANCE_KEY, None),
                        "wall_s": round(time.time() - t0, 1)}
        prov = provenance({"args": vars(args), "world": WORLD.read_text(),
                           "bench_config_sha256": (res["suite"]["bench_provenance"] or {}).get(
                               "config_sha256")},
                          argv=None if argv is None else [sys.argv[0], *argv])
        res = {PROVENANCE_KEY: prov, **res}
        (args.results / f"results{name}.json").write_text(json.dumps(res, indent=1) + "\n")
        for png in sorted((bench / "plots").glob("*.png")):
            quantize(png, args.results / png.name)
    print(f"wrote {args.results} ({time.time() - t0:.0f} s)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
