"""``gpsvwo demo``: simulate a short city drive and compare every method (no arguments needed)."""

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
    p.add_argument("--duration-s", type=float, default=None, metavar="S",
                   help="simulated drive, s (default 60)")
    p.add_argument("--time-budget-s", type=float, default=None, metavar="S",
                   help="wall-time budget of the runs; a run still going then is stopped and "
                   "shown as failed (default 100, which keeps the demo within 2 minutes; "
                   "0 = none)")
    p.add_argument("--seed", type=int, default=1, metavar="N", help="simulation seed (default 1)")
    p.add_argument("--jobs", type=int, default=None, metavar="N",
                   help="worker processes (default: the CPU count, at most 4)")
    p.add_argument("--no-progress", action="store_true", help="never show a progress bar")


def run(args: argparse.Namespace) -> int:
    """Execute ``gpsvwo demo``: print the table and where the plots are; returns 0."""
    from gpsvwo.bench import format_failures, stderr_progress
    from gpsvwo.demo import DEMO_DURATION_S, DEMO_SCENARIO, DEMO_TIME_BUDGET_S, run_demo

    duration = DEMO_DURATION_S if args.duration_s is None else args.duration_s
    budget = DEMO_TIME_BUDGET_S if args.time_budget_s is None else args.time_budget_s
    quiet = getattr(args, "quiet", False)
    if not quiet:
        print(f"gpsvwo demo: simulating a {duration:.0f} s {DEMO_SCENARIO} drive (seed "
              f"{args.seed}) and running GPS / VWO / GPS-VWO-fixed / GPS-VWO on msckf and "
              f"smoother into {args.out} ...", file=sys.stderr)
    t0 = time.perf_counter()
    report = run_demo(args.out, force=args.force, duration_s=duration, seed=args.seed,
                      jobs=args.jobs, time_budget_s=budget if budget > 0 else None,
                      progress=stderr_progress(not (args.no_progress or quiet)))
    print(report.table)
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
