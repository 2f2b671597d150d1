"""``gpsvwo track``: run the visual front-end on a data set, write the tracks and summarize them.

Library first: :func:`track_dataset` does the work and returns a
:class:`gpsvwo.frontend.vision.summary.TrackingReport`; :func:`add_arguments` and :func:`run` are
the thin command-line layer (``gpsvwo.cli`` wires them in). OpenCV is imported only when a
tracker is built, never for ``--help``.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import TYPE_CHECKING, Any, TextIO

from gpsvwo.commands import add_reading_options
from gpsvwo.errors import CalibrationError, ConfigError, DatasetError, GpsvwoError

if TYPE_CHECKING:
    from gpsvwo.config import DatasetConfig
    from gpsvwo.datasets import Dataset
    from gpsvwo.frontend.events import FeatureObservations
    from gpsvwo.frontend.vision.klt import KltConfig
    from gpsvwo.frontend.vision.summary import TrackingReport

#: Header of the tracks file.
TRACKS_HEADER = "t_ns,track_id,u_px,v_px"
TRACKERS = ("klt", "sim")


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Add the options of ``gpsvwo track`` to ``parser``."""
    parser.add_argument("dataset", metavar="DATASET",
                        help="KAIST-format folder, ROS1 .bag file or ROS2 bag folder")
    parser.add_argument("--out", metavar="FILE", required=True,
                        help="tracks file to write (CSV t_ns,track_id,u_px,v_px)")
    parser.add_argument("--max-frames", metavar="N", type=int, default=None,
                        help="stop after N camera frames")
    parser.add_argument("--tracker", choices=TRACKERS, default="klt",
                        help="klt: track the images (default); sim: replay the simulator's "
                        "simulation/features.csv")
    parser.add_argument("--config", metavar="FILE",
                        help="YAML run config; its dataset and klt sections are used")
    parser.add_argument("--json", action="store_true", help="print the summary as one JSON object")
    parser.add_argument("--force", action="store_true", help="overwrite an existing --out file")
    add_reading_options(parser)


def load_track_config(path: str | Path | None) -> tuple[DatasetConfig, KltConfig]:
    """The ``dataset`` and ``klt`` sections of a run configuration (defaults when None).

    The whole file is validated as the root :class:`gpsvwo.run_config.Config`, so a YAML file
    written for ``gpsvwo run`` works here too.

    Raises:
        ConfigError: unreadable file, invalid YAML, unknown key or bad value.
    """
    from gpsvwo.run_config import load_config

    cfg = load_config(path)
    return cfg.dataset, cfg.klt


def _camera_frames(ds: Dataset) -> Iterator[Any]:
    from gpsvwo.types import Image

    for m in ds.stream(["camera"]):
        if isinstance(m, Image):
            yield m


def track_dataset(ds: Dataset, out: TextIO | None, *, tracker: str = "klt",
                  klt_config: KltConfig | None = None, max_frames: int | None = None,
                  strict: bool = False, progress: Callable[[], None] | None = None
                  ) -> TrackingReport:
    """Run a tracker over every camera frame of a data set.

    Args:
        ds: the opened data set (its calibration must hold the camera).
        out: where to write the CSV ``t_ns,track_id,u_px,v_px`` (header included); None
            writes nothing.
        tracker: ``klt`` (track the decoded images) or ``sim`` (replay
            ``<ds>/simulation/features.csv``; its own frame stamps are used).
        klt_config: tuning of the KLT tracker.
        max_frames: stop after this many frames.
        strict: malformed rows of the simulated feature file raise.
        progress: called once per frame.

    Raises:
        CalibrationError: the data set has no camera calibration.
        DatasetError: no camera images (klt) or no simulated feature file (sim).
    """
    from gpsvwo.frontend.vision.camera import CameraModel
    from gpsvwo.frontend.vision.klt import KltTracker
    from gpsvwo.frontend.vision.sim_tracker import FEATURES_CSV, SimTracker
    from gpsvwo.frontend.vision.summary import TrackingSummary

    if tracker not in TRACKERS:
        raise ConfigError(f"tracker must be one of {list(TRACKERS)}, got {tracker!r}")
    if max_frames is not None and max_frames < 1:
        raise ConfigError(f"--max-frames must be >= 1, got {max_frames}")
    cal = ds.calibration.camera
    if cal is None:
        raise CalibrationError(
            f"{ds.name}: the data set has no camera calibration (KAIST: calibration/left.yaml; "
            "ROS bags: a sensor_msgs/CameraInfo topic); gpsvwo track needs the intrinsics")
    camera = CameraModel(cal)
    summary = TrackingSummary()
    if out is not None:
        out.write(TRACKS_HEADER + "\n")

    def emit(obs: FeatureObservations, ms: float, n_in: int | None, n_cand: int | None) -> None:
        summary.add(obs, ms=ms, n_inliers=n_in, n_candidates=n_cand)
        if out is not None and len(obs):
            t = obs.stamp_ns
            out.write("".join(f"{t},{i},{u:.4f},{v:.4f}\n" for i, (u, v)
                              in zip(obs.track_ids.tolist(), obs.uv_px.tolist(), strict=True)))
        if progress is not None:
            progress()

    n = 0
    if tracker == "sim":
        if not isinstance(ds.path, Path) or not (ds.path / FEATURES_CSV).is_file():
            raise DatasetError(f"{ds.path / FEATURES_CSV}: no simulated feature file; "
                               "--tracker sim needs a sequence written by gpsvwo simulate")
        with SimTracker(ds.path / FEATURES_CSV, camera, strict=strict) as sim:
            for obs in sim.frames():
                if max_frames is not None and n >= max_frames:
                    break
                st = sim.last_stats
                emit(obs, st.ms if st is not None else float("nan"), None, None)
                n += 1
        return summary.report()

    klt = KltTracker(camera, klt_config)
    for img in _camera_frames(ds):
        if max_frames is not None and n >= max_frames:
            break
        try:
            gray = img.gray()
        except GpsvwoError as e:
            if strict:
                raise
            ds.warn(f"camera frame {img.stamp_ns} not decoded ({e}); its tracks end there")
            gray = None
        obs = klt.process(img.stamp_ns, gray)
        st = klt.last_stats
        assert st is not None
        ran = st.inlier_ratio == st.inlier_ratio  # not NaN: RANSAC ran
        emit(obs, st.ms, st.n_tracked if ran else None,
             st.n_tracked + st.n_ransac_rejected if ran else None)
        n += 1
    if n == 0:
        raise DatasetError(f"{ds.name}: no camera images to track")
    return summary.report()


def run(args: argparse.Namespace) -> int:
    """Run ``gpsvwo track`` with parsed arguments; returns the exit code.

    Raises:
        GpsvwoError: bad arguments, an existing output without ``--force``, unreadable data.
    """
    from gpsvwo.datasets import open_dataset

    out = Path(args.out)
    if out.exists() and not args.force:
        raise GpsvwoError(f"{out} exists; pass --force to overwrite it")
    if out.exists() and out.is_dir():
        raise GpsvwoError(f"{out} is a folder")
    if args.max_frames is not None and args.max_frames < 1:
        raise ConfigError(f"--max-frames must be >= 1, got {args.max_frames}")
    ds_cfg, klt_cfg = load_track_config(args.config)
    strict = bool(args.strict or ds_cfg.strict)
    ds = open_dataset(args.dataset, ds_cfg, strict=strict)

    bar = None
    if not getattr(args, "no_progress", False) and sys.stderr.isatty():
        from tqdm import tqdm

        bar = tqdm(desc=f"tracking {ds.name}", unit=" frame", total=args.max_frames,
                   file=sys.stderr, leave=False)
    tmp = out.with_name(out.name + ".partial")
    try:
        out.parent.mkdir(parents=True, exist_ok=True)
        with open(tmp, "w", encoding="utf-8", newline="\n") as fh:
            report = track_dataset(ds, fh, tracker=args.tracker, klt_config=klt_cfg,
                                   max_frames=args.max_frames, strict=strict,
                                   progress=(lambda: bar.update(1)) if bar is not None else None)
        os.replace(tmp, out)
    except OSError as e:
        raise GpsvwoError(f"cannot write {out}: {e.strerror or e}") from None
    finally:
        if bar is not None:
            bar.close()
        if tmp.exists():
            tmp.unlink()
    if args.json:
        print(json.dumps(report.to_json_dict(), indent=2))
    else:
        print(f"{ds.name}: {args.tracker} tracks written to {out}")
        print(report.format_text())
    return 0
