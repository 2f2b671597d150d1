"""``gpsvwo bench``: run the benchmark suite and write Table I, ``results.json`` and the plots.

Usage::

    gpsvwo bench [--datasets DIR[:real|:sim] ...] [--scenarios NAME[:SEED] ...]
                 [--backends msckf,smoother] [--variants vwo,gps-vwo-fixed,gps-vwo]
                 [--jobs N] [--executor local|dask] [--scheduler ADDR] [--seed N]
                 [--duration-s S | --length-km K] [--config FILE] --out DIR [--force]

A thin layer over :func:`gpsvwo.bench.run_bench`; nothing heavy is imported until it runs.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path
from typing import TYPE_CHECKING

if TYPE_CHECKING:
    from gpsvwo.bench import BenchSpec

__all__ = ["add_arguments", "run", "spec_from_args"]


def _csv(text: str) -> tuple[str, ...]:
    items = tuple(t.strip() for t in text.split(",") if t.strip())
    if not items:
        raise argparse.ArgumentTypeError("expected a comma-separated list")
    return items


def add_arguments(p: argparse.ArgumentParser) -> None:
    """Arguments of ``gpsvwo bench`` (no ``-v``/``-q``: the CLI adds those)."""
    p.add_argument("--datasets", nargs="+", default=[], metavar="DIR",
                   help="data sets (KAIST folders, ROS bags); append :real or :sim to force "
                   "the row marking (default: real unless the folder has simulation/)")
    p.add_argument("--scenarios", nargs="+", default=[], metavar="NAME",
                   help="simulator presets (city, long, straight, outage, noisy-gps), each "
                   "optionally NAME:SEED; simulated into OUT/sequences/ first")
    p.add_argument("--backends", type=_csv, default=("msckf", "smoother"), metavar="LIST",
                   help="comma-separated back-ends (default msckf,smoother); one that is not "
                   "registered shows as failed")
    p.add_argument("--variants", type=_csv, default=("vwo", "gps-vwo-fixed", "gps-vwo"),
                   metavar="LIST", help="comma-separated variants (default "
                   "vwo,gps-vwo-fixed,gps-vwo)")
    p.add_argument("--jobs", type=int, default=2, metavar="N",
                   help="parallel workers: local processes, or LocalCluster workers (default 2)")
    p.add_argument("--executor", choices=("local", "dask"), default="local",
                   help="local processes (default) or Dask distributed")
    p.add_argument("--scheduler", metavar="ADDR", default=None,
                   help="Dask scheduler address, e.g. tcp://10.0.0.5:8786 (default: a "
                   "LocalCluster of --jobs workers); the workers must see --out and the data")
    p.add_argument("--seed", type=int, default=1, metavar="N",
                   help="simulation seed of the scenarios without :SEED (default 1)")
    drive = p.add_mutually_exclusive_group()
    drive.add_argument("--duration-s", type=float, default=None, metavar="S",
                       help="simulated duration of every scenario (default: the preset's "
                       "length); one too short for its scenario's outages is an error (exit 2)")
    drive.add_argument("--length-km", type=float, default=None, metavar="K",
                       help="simulated length of every scenario, instead of --duration-s")
    p.add_argument("--images", action="store_true",
                   help="simulate images (slow; the KLT tracker then runs) instead of the "
                   "feature-level camera")
    p.add_argument("--config", metavar="FILE", default=None,
                   help="YAML root configuration of every run (lever arm, noise, ...)")
    p.add_argument("--max-seconds", type=float, default=None, metavar="S",
                   help="process only the first S seconds of every sequence")
    p.add_argument("--time-budget-s", type=float, default=None, metavar="S",
                   help="wall-time budget of all runs: a run still going after S seconds is "
                   "stopped and shown as failed (default: none)")
    p.add_argument("--no-plots", action="store_true", help="skip the per-sequence plots")
    p.add_argument("--out", required=True, type=Path, metavar="DIR",
                   help="output folder: results.json, table.md, plots/, runs/, sequences/")
    p.add_argument("--force", action="store_true",
                   help="overwrite what a previous bench wrote in --out")
    p.add_argument("--no-progress", action="store_true",
                   help="print no progress (default: the runs done, of how many, and the time "
                   "left, on stderr)")


def spec_from_args(args: argparse.Namespace) -> BenchSpec:
    """The :class:`gpsvwo.bench.BenchSpec` of parsed arguments.

    Raises:
        ConfigError: nothing to run or an invalid value.
    """
    from gpsvwo.bench import BenchSpec

    return BenchSpec(out=args.out, datasets=tuple(args.datasets),
                     scenarios=tuple(args.scenarios), backends=tuple(args.backends),
                     variants=tuple(args.variants), jobs=args.jobs, executor=args.executor,
                     scheduler=args.scheduler, seed=args.seed, duration_s=args.duration_s,
                     images=args.images, config=args.config, max_seconds=args.max_seconds,
                     force=args.force, plots=not args.no_plots,
                     time_budget_s=args.time_budget_s, length_km=args.length_km)


def run(args: argparse.Namespace) -> int:
    """Execute ``gpsvwo bench``; prints the table and returns the exit code.

    The exit code is 0 when the bench completed, failed runs included (they are rows of the
    table, listed on stderr too).
    """
    from gpsvwo.bench import format_failures, run_bench, stderr_progress

    spec = spec_from_args(args)
    quiet = getattr(args, "quiet", False)
    progress = stderr_progress(not (args.no_progress or quiet), name="bench")
    try:
        report = run_bench(spec, progress=progress)
    finally:
        if progress is not None:
            progress.close()
    print(report.table)
    fails = format_failures(report.results)
    if fails:
        print(f"gpsvwo bench: {len(report.failures)} failed (shown as × in the table):\n{fails}",
              file=sys.stderr)
    print(f"wrote {report.results_path}, {report.table_path}, "
          f"{report.table_path.with_name('table_in_E.md')} and {len(report.plots)} plots "
          f"in {spec.out / 'plots'} ({report.wall_s:.0f} s)")
    return 0
