"""``gpsvwo demo``: simulate a 1 km city drive and compare every method (no arguments needed)."""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

__all__ = ["add_arguments", "run"]


def add_arguments(p: argparse.ArgumentParser) -> None:
    """Arguments of ``gpsvwo demo`` (all optional)."""
    p.add_argument("--out", type=Path, default=Path("gpsvwo-demo"), metavar="DIR",
                   help="output folder (default ./gpsvwo-demo)")
    p.add_argument("--force", action="store_true", help="overwrite a previous demo in --out")
    drive = p.add_mutually_exclusive_group()
    drive.add_argument("--length-km", type=float, default=None, metavar="K",
                       help="simulated drive, km (default 1)")
    drive.add_argument("--duration-s", type=float, default=None, metavar="S",
                       help="simulated drive, s, instead of --length-km")
    p.add_argument("--seed", type=int, default=1, metavar="N", help="simulation seed (default 1)")
    p.add_argument("--jobs", type=int, default=None, metavar="N",
                   help="worker processes (default: the CPU count, at most 4)")
    p.add_argument("--no-progress", action="store_true",
                   help="print no progress (default: what is done and the time left, on stderr)")


def footnote() -> str:
    """What the demo prints under its table: how to read it, and where that is explained."""
    from gpsvwo.demo import DEMO_DOC

    return ("How to read it: every ATE is in metres against the simulator's exact ground "
            "truth, after an SE(3) alignment of each trajectory to it (the paper's Table I; "
            "table_in_E.md has the same runs without alignment). The simulated wheels drift "
            "far less than real ones, so VWO keeps an almost perfect shape and fusing a GPS "
            "with a slowly wandering bias of metres can only bend it; in E every method is "
            f"at the GPS bias's level. Every figure is explained in {DEMO_DOC}.")


def run(args: argparse.Namespace) -> int:
    """Execute ``gpsvwo demo``: print the table and where the plots are; returns 0."""
    from gpsvwo.bench import format_failures, stderr_progress
    from gpsvwo.demo import DEMO_LENGTH_KM, DEMO_SCENARIO, run_demo

    length = DEMO_LENGTH_KM if args.length_km is None else args.length_km
    drive = f"{args.duration_s:g} s" if args.duration_s is not None else f"{length:g} km"
    quiet = getattr(args, "quiet", False)
    if not quiet:
        print(f"gpsvwo demo: simulating a {drive} {DEMO_SCENARIO} drive (seed {args.seed}) "
              f"and running GPS / VWO / GPS-VWO-fixed / GPS-VWO on msckf and smoother into "
              f"{args.out} ...", file=sys.stderr)
    t0 = time.perf_counter()
    progress = stderr_progress(not (args.no_progress or quiet), name="demo")
    try:
        report = run_demo(args.out, force=args.force, length_km=length,
                          duration_s=args.duration_s, seed=args.seed, jobs=args.jobs,
                          progress=progress)
    finally:
        if progress is not None:
            progress.close()
    print(report.table)
    print(footnote() + "\n")
    fails = format_failures(report.results)
    if fails:
        print(f"failed runs (× in the table):\n{fails}\n")
    print(f"plots ({len(report.plots)}):")
    for p in report.plots:
        print(f"  {p}")
    print(f"table: {report.table_path} (in E, without alignment: "
          f"{report.table_path.with_name('table_in_E.md')})\nresults: {report.results_path}\n"
          f"run folders: {report.out / 'runs'}\nwall time: {time.perf_counter() - t0:.0f} s")
    return 0
