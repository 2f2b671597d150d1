"""The ``gpsvwo`` command line: a thin argparse layer over library functions.

Only parsing happens here; every check lives in the library. Start-up stays light: gtsam,
OpenCV and rosbags are imported only by the commands that need them, never for ``--help``.
"""

from __future__ import annotations

import argparse
import importlib
import json
import logging
import sys
from collections.abc import Callable, Sequence
from typing import Any

from gpsvwo import __version__
from gpsvwo.commands import add_reading_options
from gpsvwo.errors import GpsvwoError
from gpsvwo.outputs import RUN_OUTPUTS

#: Exit codes. A GpsvwoError exits with its ``exit_code``: EXIT_ERROR, or EXIT_USAGE for a
#: request that cannot be run as given (a scenario too short for its events); argparse's
#: own usage errors exit 2 as well.
EXIT_OK = 0
EXIT_ERROR = 1
EXIT_NOT_AVAILABLE = 2
EXIT_USAGE = 2
EXIT_INTERRUPTED = 130

#: Commands that later issues build: name -> (one-line help, where it is planned). Each is
#: listed in ``--help`` and, when called, says it is not available yet and exits 2.
PLANNED: dict[str, tuple[str, str]] = {}


def _add_common(p: argparse.ArgumentParser) -> None:
    p.add_argument("-v", "--verbose", action="count", default=0,
                   help="more log output (-vv for debug)")
    p.add_argument("-q", "--quiet", action="store_true", help="only errors on stderr")


#: The subcommands, in ``--help`` order: name -> (the module of :mod:`gpsvwo.commands` with
#: its ``add_arguments`` and ``run``, or "" for ``info`` here; one-line help; description).
_COMMANDS: dict[str, tuple[str, str, str]] = {
    "info": (
        "", "show the sensors, rates, distances, calibration and skipped records of a data set",
        "Show what a data set holds. DATASET is a KAIST-format folder, a ROS1 .bag file or a "
        "ROS2 bag folder."),
    "simulate": (
        "simulate", "write a simulated KAIST-format drive with exact ground truth",
        "Simulate a car driving through a city and write a complete KAIST-format folder "
        "(encoders, GPS, VRS, ground truth, calibration, feature-level camera side file; "
        "images with --images)."),
    "eval": (
        "evaluate", "evaluate a trajectory against ground truth (ATE, RPE)",
        "Evaluate an estimated TUM trajectory against ground truth: a TUM file in E or any "
        "data set gpsvwo reads."),
    "groundtruth": (
        "groundtruth", "write a data set's ground truth as a TUM file (in E or UTM)",
        "Write the ground truth of a data set as a TUM file: in E, the frame gpsvwo run "
        "evaluates in (for gpsvwo eval --gt or evo_ape), or in UTM as the data set holds it."),
    "track": (
        "track", "run the visual front-end on a data set and write the tracks",
        "Run the KLT (or simulated) tracker on every image of a data set; write "
        "t_ns,track_id,u_px,v_px and print tracking statistics."),
    "run": (
        "run", "run an estimator (msckf or smoother) on a data set",
        f"Run an estimator on a data set and write {', '.join(RUN_OUTPUTS)} (trajectory.tum: "
        "the pose of O in E)."),
    "observability": (
        "observability", "observability analysis of the extrinsic parameterizations",
        "Rank and unobservable directions of the GPS-VWO system (Lie derivatives, paper "
        "Sec. IV) for a state design."),
    "bench": (
        "bench", "run the benchmark suite and write Table I",
        "Run every sequence x back-end x variant (plus the raw GPS row) on local processes or "
        "Dask, and write results.json, a Table I shaped table.md and the Figs. 4-6 plots of "
        "each sequence."),
    "config": (
        "config", "print the full configuration (commented YAML) or its reference; validate a "
        "config file",
        "Print every configuration key with its default and its documentation (--dump, YAML "
        "that loads back as is), the Markdown reference (--markdown), or check a config file "
        "(--config FILE)."),
    "demo": (
        "demo", "simulate a short drive and compare every method (no arguments)",
        "Simulate a short city drive, run GPS / VWO / GPS-VWO-fixed / GPS-VWO on both "
        "back-ends, print the table and write the plots."),
}


def build_parser() -> argparse.ArgumentParser:
    """The full argument parser (cheap: imports nothing heavy)."""
    return _build()[0]


def command_parsers() -> dict[str, argparse.ArgumentParser]:
    """The parser of every subcommand by name, as :func:`build_parser` makes them (for the
    docs and the tests: ``command_parsers()["run"].get_default("out")``)."""
    return _build()[1]


def _build() -> tuple[argparse.ArgumentParser, dict[str, argparse.ArgumentParser]]:
    parsers: dict[str, argparse.ArgumentParser] = {}
    parser = argparse.ArgumentParser(
        prog="gpsvwo",
        description="GPS-aided visual-wheel odometry: read, simulate, estimate and evaluate.")
    parser.add_argument("--version", action="version", version=f"gpsvwo {__version__}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    for name, (module, help_text, description) in _COMMANDS.items():
        p = parsers[name] = sub.add_parser(name, help=help_text, description=description)
        if module:
            command = importlib.import_module(f"gpsvwo.commands.{module}")
            add_arguments, run = command.add_arguments, command.run
        else:
            add_arguments, run = _info_arguments, _cmd_info
        add_arguments(p)
        _add_common(p)
        p.set_defaults(func=run)
    for name, (help_text, planned) in PLANNED.items():
        q = parsers[name] = sub.add_parser(
            name, help=f"{help_text} [not available yet]",
            description=f"{help_text}. Not available yet ({planned}).")
        q.add_argument("args", nargs=argparse.REMAINDER, help=argparse.SUPPRESS)
        _add_common(q)
        q.set_defaults(func=_not_available(name, planned))
    return parser, parsers


def _info_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("dataset", metavar="DATASET", nargs="?", help="data-set path")
    p.add_argument("--sample", action="store_true",
                   help="use the small KAIST-format sample shipped with gpsvwo")
    p.add_argument("--json", action="store_true", help="print one JSON object")
    p.add_argument("--config", metavar="FILE", help="YAML config (dataset section is used)")
    add_reading_options(p)


def _not_available(name: str, planned: str) -> Callable[[argparse.Namespace], int]:
    def run(_: argparse.Namespace) -> int:
        print(f"gpsvwo {name}: not available yet (planned in {planned}); "
              "nothing was run.", file=sys.stderr)
        return EXIT_NOT_AVAILABLE

    return run


def _setup_logging(args: argparse.Namespace) -> None:
    level = logging.WARNING
    if getattr(args, "quiet", False):
        level = logging.ERROR
    elif getattr(args, "verbose", 0) >= 2:
        level = logging.DEBUG
    elif getattr(args, "verbose", 0) == 1:
        level = logging.INFO
    logging.basicConfig(level=level, format="%(levelname)s %(name)s: %(message)s",
                        stream=sys.stderr)


def _progress_bar(enabled: bool, desc: str) -> Any:
    """A tqdm bar on stderr when it is a TTY and ``enabled``; otherwise None."""
    if not enabled or not sys.stderr.isatty():
        return None
    from tqdm import tqdm

    return tqdm(desc=desc, unit=" rec", file=sys.stderr, leave=False)


def _dataset_arg(args: argparse.Namespace) -> str:
    """DATASET, or the shipped sample with ``--sample``; exactly one of them is required."""
    from gpsvwo.errors import ConfigError

    if args.sample and args.dataset:
        raise ConfigError("give either DATASET or --sample, not both")
    if args.sample:
        from gpsvwo.data import sample_dataset_path

        return str(sample_dataset_path())
    if not args.dataset:
        raise ConfigError("DATASET is required (or --sample for the shipped sample)")
    return str(args.dataset)


def _cmd_info(args: argparse.Namespace) -> int:
    from gpsvwo.datasets import open_dataset
    from gpsvwo.datasets.summary import summarize
    from gpsvwo.run_config import load_config

    if not args.verbose:
        # the report itself lists warnings and skip counts; do not print them twice
        logging.getLogger("gpsvwo.datasets").setLevel(logging.ERROR)
    cfg = load_config(args.config)
    ds = open_dataset(_dataset_arg(args), cfg.dataset, strict=args.strict or cfg.dataset.strict)
    bar = _progress_bar(not args.no_progress, f"reading {ds.name}")
    try:
        summary = summarize(ds, utm_zone=cfg.dataset.utm_zone,
                            utm_northern=cfg.dataset.utm_northern,
                            progress=(lambda _m: bar.update(1)) if bar is not None else None)
    finally:
        if bar is not None:
            bar.close()
    if args.json:
        print(json.dumps(summary.to_json_dict(), indent=2))
    else:
        print(summary.format_text())
    return EXIT_OK


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of the ``gpsvwo`` console script; returns the exit code."""
    # The estimators multiply small matrices; OpenBLAS's worker threads only cost there
    # (30-150x slower on a loaded 2-core machine). Must be set before numpy loads.
    import os

    os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
    parser = build_parser()
    args = parser.parse_args(argv)
    if args.command is None:
        parser.print_help()
        return EXIT_NOT_AVAILABLE
    _setup_logging(args)
    try:
        return int(args.func(args))
    except GpsvwoError as e:
        print(f"gpsvwo {args.command}: error: {e}", file=sys.stderr)
        return int(getattr(e, "exit_code", EXIT_ERROR))
    except KeyboardInterrupt:
        print(f"gpsvwo {args.command}: interrupted", file=sys.stderr)
        return EXIT_INTERRUPTED
    except BrokenPipeError:
        return EXIT_OK


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
