"""``gpsvwo run``: run an estimator on a data set and write its trajectory and metrics."""

from __future__ import annotations

import argparse
import contextlib
import dataclasses
import json
import math
import signal
import sys
from collections.abc import Iterator
from pathlib import Path
from typing import Any

from gpsvwo.errors import ConfigError, GpsvwoError
from gpsvwo.outputs import RUN_OUTPUTS

VARIANTS = ("vwo", "gps-vwo-fixed", "gps-vwo")
EXTRINSICS = ("yaw", "pitch", "roll", "3dof")


def add_arguments(p: argparse.ArgumentParser) -> None:
    """Arguments of ``gpsvwo run``."""
    p.add_argument("dataset", metavar="DATASET",
                   help="KAIST-format folder (real or simulated), ROS1 bag or ROS2 bag folder")
    p.add_argument("--out", required=True, type=Path, metavar="DIR",
                   help=f"output folder: {', '.join(RUN_OUTPUTS)}")
    p.add_argument("--backend", choices=("msckf", "smoother"), default=None,
                   help="estimator (default: the config's, msckf)")
    p.add_argument("--variant", choices=VARIANTS, default=None,
                   help="vwo (no GPS fused), gps-vwo-fixed (extrinsic fixed after "
                   "initialization), gps-vwo (1-DoF extrinsic online; default)")
    p.add_argument("--extrinsic", choices=EXTRINSICS, default=None,
                   help="which part of R_E_V gps-vwo estimates (default yaw)")
    p.add_argument("--config", metavar="FILE", help="YAML configuration")
    p.add_argument("--no-camera", action="store_true", help="ignore the camera")
    p.add_argument("--tracker", choices=("auto", "klt", "sim", "none"), default=None,
                   help="visual tracker (default auto: KLT on images, the simulator's "
                   "feature file otherwise)")
    p.add_argument("--max-seconds", type=float, default=None, metavar="S",
                   help="process only the first S seconds of data")
    for ang in ("yaw", "pitch", "roll"):
        p.add_argument(f"--init-{ang}-error-deg", type=float, default=None, metavar="X",
                       help=f"start the extrinsic from the ground truth with {ang} off by X "
                       "degrees and a large sigma (paper Sec. V-A; needs ground truth)")
    p.add_argument("--strict", action="store_true", help="stop at the first malformed record")
    p.add_argument("--force", action="store_true", help="overwrite a non-empty --out folder")
    p.add_argument("--no-progress", action="store_true", help="never show a progress bar")


def build_config(args: argparse.Namespace) -> Any:
    """The root config: the file (or defaults) with the command-line overrides applied."""
    from gpsvwo.run_config import TrackerKind, load_config

    cfg = load_config(args.config)
    backend = args.backend or cfg.backend
    changes: dict[str, Any] = {"backend": backend}
    if args.no_camera:
        changes["frontend"] = dataclasses.replace(cfg.frontend, use_camera=False)
        changes["tracker"] = TrackerKind.NONE
    elif args.tracker is not None:
        changes["tracker"] = TrackerKind(args.tracker)
    if args.strict:
        changes["dataset"] = dataclasses.replace(cfg.dataset, strict=True)
    if args.max_seconds is not None:
        changes["run"] = dataclasses.replace(cfg.run, max_seconds=args.max_seconds)
    if getattr(cfg, backend, None) is None:
        raise ConfigError(f"backend '{backend}' is not available yet")
    from gpsvwo.backends.base import ExtrinsicParam, Variant

    if args.variant is not None:
        changes["variant"] = Variant(args.variant)
    if args.extrinsic is not None:
        if backend != "msckf" and ExtrinsicParam(args.extrinsic) is not ExtrinsicParam.YAW:
            raise ConfigError(f"--extrinsic {args.extrinsic}: the {backend} back-end estimates "
                              "the yaw only; use --backend msckf")
        if backend == "msckf":
            changes["msckf"] = dataclasses.replace(cfg.msckf,
                                                   extrinsic=ExtrinsicParam(args.extrinsic))
    init = {f"{ang}_error_deg": getattr(args, f"init_{ang}_error_deg")
            for ang in ("yaw", "pitch", "roll")}
    init = {k: v for k, v in init.items() if v is not None}
    if init:
        changes["init"] = dataclasses.replace(cfg.init, **init)
    return dataclasses.replace(cfg, **changes)


def _prepare_out(out: Path, force: bool) -> None:
    """Refuse a non-empty ``out`` unless ``force``; with it, remove the earlier outputs
    (:data:`RUN_OUTPUTS`), so that an interrupted new run never leaves an earlier run's
    metrics next to its own trajectory."""
    if out.exists() and not out.is_dir():
        raise GpsvwoError(f"--out {out} exists and is not a folder")
    if out.exists() and any(out.iterdir()):
        if not force:
            raise GpsvwoError(f"--out {out} is not empty (an earlier run?); use --force to "
                              "overwrite it")
        for name in RUN_OUTPUTS:
            (out / name).unlink(missing_ok=True)
    out.mkdir(parents=True, exist_ok=True)


@contextlib.contextmanager
def sigterm_as_interrupt() -> Iterator[None]:
    """Treat SIGTERM like Ctrl-C while running: the trajectory is flushed and closed."""

    def handler(signum: int, frame: Any) -> None:
        raise KeyboardInterrupt

    try:
        previous = signal.signal(signal.SIGTERM, handler)
    except ValueError:  # not the main thread
        yield
        return
    try:
        yield
    finally:
        signal.signal(signal.SIGTERM, previous)


def format_skips(skipped: dict[str, int]) -> str | None:
    """The summary line of the records the reader skipped, or None when there were none."""
    n = sum(skipped.values())
    if not n:
        return None
    top = sorted(skipped.items(), key=lambda kv: (-kv[1], kv[0]))
    shown = ", ".join(f"{k} ({v})" for k, v in top[:4]) + (", ..." if len(top) > 4 else "")
    return (f"  skipped {n} malformed record{'s' if n != 1 else ''}: {shown} (the first of "
            "each kind are logged with file:line; --strict stops at the first)")


def format_summary(metrics: dict[str, Any], out: Path,
                   skipped: dict[str, int] | None = None) -> str:
    """The one-screen summary printed after a run (``skipped``: reason -> count)."""

    def f(key: str, unit: str = "", fmt: str = ".2f") -> str:
        v = metrics.get(key)
        if v is None or (isinstance(v, float) and not math.isfinite(v)):
            return "n/a"
        return f"{v:{fmt}}{unit}"

    span = metrics.get("trajectory_span_s")
    estimate = ("none" if not span else f"{span[0]:.1f}-{span[1]:.1f} s "
                f"({span[1] - span[0]:.1f} s)") if "trajectory_span_s" in metrics else None
    lines = [
        f"gpsvwo run: {metrics.get('dataset')}  backend={metrics.get('backend')}  "
        f"variant={metrics.get('variant')}  extrinsic={metrics.get('extrinsic')}  "
        f"tracker={metrics.get('tracker')}",
        f"  data {f('duration_s', ' s', '.1f')}"
        + (f", estimate {estimate}" if estimate is not None else "")
        + f"   runtime {f('runtime_s', ' s', '.1f')}   "
        f"realtime x{f('realtime_factor', '', '.1f')}   frames {metrics.get('frames')}   "
        f"ms/frame median {f('ms_per_frame_median')} p99 {f('ms_per_frame_p99')}",
        f"  GPS fixes used {metrics.get('gps_fixes_used')}  rejected "
        f"{metrics.get('gps_fixes_rejected')}",
    ]
    skip_line = format_skips(skipped or {})
    if skip_line:
        lines.append(skip_line)
    if not metrics.get("gps_aligned", True):
        lines.append(f"  GPS alignment never happened ({metrics.get('poses_left_in_V')} poses "
                     "stayed in V and were not written): too few fixes or too little travel")
    if "ate_rmse_m" in metrics:
        used = str(metrics.get("ate_alignment") or "se3")
        asked = str(metrics.get("ate_alignment_requested") or used)
        how = f"{used}-aligned" + ("" if asked == used else f", {asked} was degenerate")
        lines.append(
            f"  ATE ({how}) {f('ate_rmse_m', ' m')} (horizontal "
            f"{f('ate_horizontal_rmse_m', ' m')})   unaligned "
            f"{f('ate_rmse_unaligned_m', ' m')} (horizontal "
            f"{f('ate_horizontal_rmse_unaligned_m', ' m')})   GPS ATE "
            f"{f('gps_ate_rmse_m', ' m')}")
    if "final_yaw_error_deg" in metrics:
        lines.append(f"  final yaw error {f('final_yaw_error_deg', ' deg', '.3f')}"
                     f" (1σ {f('final_yaw_sigma_deg', ' deg', '.3f')})")
    lines.extend(format_assumptions(metrics.get("assumptions") or []))
    lines.extend(f"  warning: {w}" for w in metrics.get("warnings") or [])
    lines.append(f"  wrote {out}/{', '.join(RUN_OUTPUTS)}")
    return "\n".join(lines)


def format_assumptions(assumptions: list[dict[str, Any]]) -> list[str]:
    """Summary lines of a run's ``assumptions`` (``metrics.json``): one ``assumed:`` line per
    value set by the configuration or a default, then one line naming the calibration files
    (or topics) the other values were read from."""
    from gpsvwo.datasets.base import Assumption

    out: list[str] = []
    files: list[str] = []
    for d in assumptions:
        a = Assumption(**d)
        if a.assumed:
            out.append(f"  assumed: {a.format()}")
        elif a.source not in files:
            files.append(a.source)
    if files:
        out.append(f"  read from the data: {', '.join(files)}")
    return out


def progress_bar_options(desc: str, total_s: float | None) -> dict[str, Any]:
    """tqdm options of the run's progress bar (seconds of data): with a known ``total_s`` it
    shows the total, the fraction and the time left; without, the seconds done only."""
    if total_s is not None and math.isfinite(total_s) and total_s > 0:
        return {"desc": desc, "total": total_s, "unit": " s", "leave": False,
                "bar_format": "{desc}: {percentage:3.0f}%|{bar}| {n:.0f}/{total:.0f} s of data "
                "[{elapsed}<{remaining}]"}
    return {"desc": desc, "unit": " s", "leave": False,
            "bar_format": "{desc}: {n:.0f} s of data [{elapsed}, {rate_fmt}]"}


def progress_total_s(duration_hint_s: float | None, max_seconds: float | None) -> float | None:
    """Seconds of data the run will process: the recording's length, at most
    ``--max-seconds``; None when neither is known."""
    if duration_hint_s is None:
        return max_seconds
    return duration_hint_s if max_seconds is None else min(duration_hint_s, max_seconds)


def run(args: argparse.Namespace) -> int:
    """Execute ``gpsvwo run``; returns the exit code."""
    from gpsvwo.datasets import open_dataset
    from gpsvwo.pipeline import Estimator

    cfg = build_config(args)
    ds = open_dataset(args.dataset, cfg.dataset)
    _prepare_out(args.out, args.force)
    perturbed = any(getattr(args, f"init_{a}_error_deg") is not None
                    for a in ("yaw", "pitch", "roll"))
    bar = None
    if not args.no_progress and sys.stderr.isatty():
        from tqdm import tqdm

        total = progress_total_s(ds.duration_hint_s(), cfg.run.max_seconds)
        bar = tqdm(file=sys.stderr, **progress_bar_options(f"{cfg.backend} {ds.name}", total))

    def progress(t_s: float) -> None:
        if bar is not None:
            bar.n = min(t_s, bar.total) if bar.total else t_s
            bar.refresh()

    try:
        with sigterm_as_interrupt():
            res = Estimator(cfg).run(ds, out_dir=args.out, ground_truth_extrinsic=perturbed,
                                     progress=progress)
    except KeyboardInterrupt:
        print(f"gpsvwo run: stopped; {args.out / 'trajectory.tum'} holds the poses up to here "
              "(no metrics.json)", file=sys.stderr)
        raise
    finally:
        if bar is not None:
            bar.close()
    print(format_summary(res.metrics, args.out, res.diagnostics.get("dataset_skipped")))
    if getattr(args, "json", False):
        print(json.dumps(res.metrics))
    return 0
