"""The Estimator: data-set stream → front-end → back-end → estimates, outputs and metrics.

This is the only place (with the CLI and the evaluation code) that ties the readers, the
front-end and the back-ends together. :meth:`Estimator.run` processes a whole data set and
returns a :class:`Result`; :meth:`Estimator.feed` is the streaming path for planners.
"""

from __future__ import annotations

import heapq
import json
import logging
import math
import time
from collections.abc import Callable, Iterable, Iterator, Mapping
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import TYPE_CHECKING, Any, TextIO

import numpy as np

from gpsvwo.datasets.base import SENSOR_NAMES
from gpsvwo.errors import ConfigError, DatasetError, GpsvwoError
from gpsvwo.outputs import RUN_OUTPUTS_REQUIRED
from gpsvwo.run_config import Config, TrackerKind, load_config
from gpsvwo.types import (
    Calibration,
    Estimate,
    EstimateStatus,
    GpsFix,
    GpsSource,
    Image,
    ImageEncoding,
    Measurement,
    Trajectory,
    WheelAngles,
    WheelTicks,
    WheelTwist,
)

if TYPE_CHECKING:
    from gpsvwo.datasets.base import Dataset

__all__ = ["Estimator", "ExtrinsicHistory", "ReorderBuffer", "Result", "read_result"]

log = logging.getLogger("gpsvwo.pipeline")

F64 = np.ndarray


@dataclass
class ExtrinsicHistory:
    """The extrinsic ``R_E_V`` angles over time (NaN sigma where not estimated).

    Attributes:
        stamps_ns: (N,) keyframe stamps.
        ypr_rad: (N, 3) yaw, pitch, roll of ``R_E_V`` (eq. 7), rad.
        sigma_rad: (N, 3) their 1-sigma, rad.
    """

    stamps_ns: np.ndarray
    ypr_rad: np.ndarray
    sigma_rad: np.ndarray


@dataclass
class Result:
    """What a batch run produced (:meth:`Estimator.run`, or :func:`read_result` from disk).

    Attributes:
        trajectory: poses of O in E at every keyframe (parent ``"E"``), including the
            poses before the GPS alignment, expressed in E through the initial alignment.
        extrinsic: the extrinsic history.
        metrics: the ``metrics.json`` content (accuracy when the data set has ground truth,
            counts, timings, ``sensor_spans_s``, ``trajectory_span_s``, ``warnings`` and
            ``assumptions``; docs/data_formats.md).
        diagnostics: the front-end's and back-end's counters (``frontend``, ``backend``,
            ``dataset_skipped``, ``status_counts``, ``tracker``, ``poses_left_in_V``,
            ``camera_blind``).
        estimates: the number of estimates produced.
        timings: ``runtime_s`` (wall time), ``duration_s`` (data time),
            ``realtime_factor``, ``frames`` and the processing time per frame
            ``ms_per_frame_mean``, ``ms_per_frame_median``, ``ms_per_frame_p99`` (ms).
    """

    trajectory: Trajectory
    extrinsic: ExtrinsicHistory
    metrics: dict[str, Any]
    diagnostics: dict[str, Any] = field(default_factory=dict)
    estimates: int = 0
    timings: dict[str, float] = field(default_factory=dict)


#: Release order of measurements with equal stamps: wheel, then image, then GPS.
_PRIORITY: dict[type, int] = {WheelTicks: 0, WheelTwist: 0, WheelAngles: 0, Image: 1,
                              GpsFix: 2}


class ReorderBuffer:
    """A bounded buffer that puts a slightly out-of-order measurement stream in stamp order.

    A measurement is held until the newest stamp pushed is ``window_s`` past it, then
    released; equal stamps come out wheel first, then image, then GPS, then in arrival
    order. A measurement older than the last one released cannot be placed any more: it is
    dropped and counted (``late_dropped``). The buffer never holds more than ``max_items``:
    beyond that the oldest is released early (``forced``).

    Args:
        window_s: how long (data time) a measurement waits for older ones, s; 0 passes the
            stream through (still dropping what goes backwards).
        max_items: capacity.
    """

    def __init__(self, window_s: float, max_items: int) -> None:
        if not (math.isfinite(window_s) and window_s >= 0):
            raise ConfigError(f"reorder window must be >= 0 s, got {window_s}")
        if max_items < 1:
            raise ConfigError(f"reorder buffer capacity must be >= 1, got {max_items}")
        self.window_ns = int(round(window_s * 1e9))
        self.max_items = int(max_items)
        self._heap: list[tuple[int, int, int, Measurement]] = []
        self._seq = 0
        self._newest: int | None = None
        self._released: int | None = None
        self.late_dropped = 0
        self.forced = 0
        self.max_depth = 0

    def __len__(self) -> int:
        return len(self._heap)

    def push(self, m: Measurement) -> list[Measurement]:
        """Add one measurement; return those now released, in stamp order."""
        s = int(m.stamp_ns)
        if self._released is not None and s < self._released:
            self.late_dropped += 1
            return []
        heapq.heappush(self._heap, (s, _PRIORITY.get(type(m), 3), self._seq, m))
        self._seq += 1
        if self._newest is None or s > self._newest:
            self._newest = s
        self.max_depth = max(self.max_depth, len(self._heap))
        limit = self._newest - self.window_ns
        out: list[Measurement] = []
        while self._heap and (self._heap[0][0] <= limit or len(self._heap) > self.max_items):
            if self._heap[0][0] > limit:
                self.forced += 1
            item = heapq.heappop(self._heap)
            self._released = item[0]
            out.append(item[3])
        return out

    def drain(self) -> list[Measurement]:
        """Release everything still held (end of stream), in stamp order."""
        out: list[Measurement] = []
        while self._heap:
            item = heapq.heappop(self._heap)
            self._released = item[0]
            out.append(item[3])
        return out

    def stats(self) -> dict[str, int]:
        """``held``, ``late_dropped``, ``forced`` and ``max_depth`` (the most ever held)."""
        return {"held": len(self._heap), "late_dropped": self.late_dropped,
                "forced": self.forced, "max_depth": self.max_depth}


def _T(R: F64, p: F64) -> F64:
    T = np.eye(4)
    T[:3, :3] = R
    T[:3, 3] = p
    return T


def _quat_wxyz(R: F64) -> F64:
    from gpsvwo.geometry import quat_from_rot

    return np.asarray(quat_from_rot(R), dtype=np.float64)


def _virtual_images(stamps_csv: Path) -> Iterator[Image]:
    """Stand-in images at the camera stamps of a feature-level simulation.

    The simulated tracker ignores pixels; the front-end only needs to know when a frame was
    taken. Reads the first column of ``simulation/camera_stamps.csv`` (or, for older
    folders, of ``features.csv``), streaming.
    """

    def no_pixels() -> np.ndarray:
        raise GpsvwoError("feature-level simulation: this frame has no pixels")

    last: int | None = None
    with open(stamps_csv, encoding="utf-8") as fh:
        for line in fh:
            head = line.split(",", 1)[0].strip()
            if not head or not head.lstrip("-").isdigit():
                continue
            t = int(head)
            if t != last and (last is None or t > last):
                last = t
                yield Image(t, f"{stamps_csv}#t={t}", ImageEncoding.MONO8, no_pixels)


def _merge(stream: Iterable[Measurement], extra: Iterable[Image]) -> Iterator[Measurement]:
    """Merge two time-ordered streams by stamp (ties: the data set's record first)."""
    return heapq.merge(stream, extra, key=lambda m: m.stamp_ns)


class BlindWatch:
    """Camera health for the status: DEGRADED while the image keyframes carry no tracks.

    A back-end keeps running on wheels and GPS through a camera blackout (black or
    overexposed frames, a featureless scene, a dead camera) and does not see it as a fault.
    This watch does: an image keyframe with fewer than ``min_tracks`` features is blind;
    once the frames have been blind for ``blind_s`` (data time), estimates are reported
    ``DEGRADED`` until a frame with enough tracks comes back. Keyframes without an image
    (no camera) never count.
    """

    def __init__(self, min_tracks: int, blind_s: float) -> None:
        self.min_tracks = int(min_tracks)
        self.blind_ns = int(round(blind_s * 1e9))
        self._blind_since: int | None = None
        self.blind_frames = 0
        self.episodes = 0
        self.degraded_estimates = 0
        self._counted = False

    def keyframe(self, stamp_ns: int, n_tracks: int) -> None:
        """An image keyframe with ``n_tracks`` features."""
        if n_tracks >= self.min_tracks:
            self._blind_since, self._counted = None, False
            return
        self.blind_frames += 1
        if self._blind_since is None:
            self._blind_since = int(stamp_ns)

    def degraded(self, stamp_ns: int) -> bool:
        """Whether an estimate at ``stamp_ns`` falls in a blind stretch."""
        if self._blind_since is None or int(stamp_ns) - self._blind_since < self.blind_ns:
            return False
        if not self._counted:
            self.episodes += 1
            self._counted = True
        self.degraded_estimates += 1
        return True

    def stats(self) -> dict[str, int]:
        """``blind_frames``, ``episodes`` (stretches long enough to degrade) and
        ``degraded_estimates``."""
        return {"blind_frames": self.blind_frames, "episodes": self.episodes,
                "degraded_estimates": self.degraded_estimates}


class Estimator:
    """Runs one back-end on a data set, in batch (:meth:`run`) or streaming (:meth:`feed`).

    Streaming: call :meth:`start` with the data set (or its calibration), then
    :meth:`feed` every measurement as it arrives (several sensors, slightly out of order
    within ``run.reorder_window_s``), then :meth:`finish`. Each new estimate is returned by
    the call that produced it, passed to ``on_estimate`` and kept as :meth:`latest`.

    Args:
        config: the root configuration (a :class:`Config`, a mapping, a YAML path or None
            for the defaults). The back-end is chosen by ``config.backend`` alone.
        on_estimate: called with every new :class:`Estimate`, in stamp order.

    Raises:
        ConfigError: the configuration is invalid (unknown key, bad value).
    """

    def __init__(self, config: Config | str | Path | Mapping[str, Any] | None = None, *,
                 on_estimate: Callable[[Estimate], None] | None = None) -> None:
        self.config = load_config(config)
        self.on_estimate = on_estimate
        self._frontend: Any = None
        self._backend: Any = None
        self._latest: Estimate | None = None
        self._calibration: Calibration | None = None
        self._reorder: ReorderBuffer | None = None
        self._vrs_ignored = 0
        self._blind = self._new_blind_watch()

    # ------------------------------------------------------------------ building blocks
    def _tracker_kind(self, dataset_path: Path | None, has_images: bool) -> TrackerKind:
        kind = self.config.tracker
        sim_csv = None if dataset_path is None else dataset_path / "simulation" / "features.csv"
        if kind is TrackerKind.AUTO:
            if has_images:
                kind = TrackerKind.KLT
            elif sim_csv is not None and sim_csv.exists():
                kind = TrackerKind.SIM
            else:
                kind = TrackerKind.NONE
        if not self.config.frontend.use_camera:
            kind = TrackerKind.NONE
        return kind

    def _make_tracker(self, calibration: Calibration, dataset_path: Path | None,
                      has_images: bool) -> Any:
        kind = self._tracker_kind(dataset_path, has_images)
        sim_csv = None if dataset_path is None else dataset_path / "simulation" / "features.csv"
        if kind is TrackerKind.NONE:
            return None, TrackerKind.NONE
        if calibration.camera is None or calibration.R_O_C is None:
            raise DatasetError("a camera tracker was requested but the data set has no camera "
                               "calibration (left.yaml and Vehicle2Stereo.txt)")
        from gpsvwo.frontend.vision.camera import CameraModel

        camera = CameraModel(calibration.camera)
        if kind is TrackerKind.KLT:
            if not has_images:
                raise DatasetError("tracker 'klt' needs images, and the data set has none")
            from gpsvwo.frontend.vision.klt import KltTracker

            return KltTracker(camera, self.config.klt), kind
        if sim_csv is None or not sim_csv.exists():
            raise DatasetError(f"tracker 'sim' needs the simulator's side file {sim_csv}")
        from gpsvwo.frontend.vision.sim_tracker import SimTracker

        return SimTracker(sim_csv, camera, strict=self.config.dataset.strict), kind

    def _make_backend(self, calibration: Calibration, origin: Any,
                      initial_extrinsic: tuple[F64, F64] | None) -> Any:
        from gpsvwo.backends.base import get_backend

        factory = get_backend(self.config.backend)
        section = getattr(self.config, self.config.backend, None)
        return factory(calibration, section, origin=origin, initial_extrinsic=initial_extrinsic)

    def _config_origin(self) -> Any:
        from gpsvwo.geodesy import GeodeticPoint

        o = self.config.dataset.origin_lat_lon_alt
        return None if o is None else GeodeticPoint(*o)

    def _origin(self, dataset: Any) -> Any:
        from gpsvwo.geodesy import GeodeticPoint

        o = self.config.dataset.origin_lat_lon_alt
        if o is not None:
            return GeodeticPoint(*o)
        for m in dataset.stream(sensors={"gps"}):
            if isinstance(m, GpsFix) and m.source is GpsSource.GPS:
                return GeodeticPoint(m.lat_deg, m.lon_deg, m.alt_m)
        return None

    # ------------------------------------------------------------------ streaming
    def start(self, source: Calibration | Dataset, *, origin: Any = None,
              initial_extrinsic: tuple[F64, F64] | None = None, tracker: Any = "auto",
              _defer_backend: bool = False) -> None:
        """Prepare for :meth:`feed`: build the tracker, the front-end and the back-end.

        Args:
            source: an opened data set (its calibration, its origin of E and, with
                ``tracker: auto``, the tracker :meth:`run` would use: KLT on images, the
                simulator's feature file, or none), or just a :class:`Calibration` (live
                sensors; ``auto`` then means KLT when it has a camera, none otherwise).
            origin: origin of E (:class:`gpsvwo.geodesy.GeodeticPoint`); None =
                ``dataset.origin_lat_lon_alt``, else the data set's first fix (a data set
                ``source``), else the first fix fed.
            initial_extrinsic: the true ``(R_E_V, p_E_V)`` for perturbed-start experiments.
            tracker: ``"auto"`` (from ``config.tracker`` as above), a tracker object
                (``process(stamp_ns, image) -> FeatureObservations``) or None (no camera).

        Raises:
            DatasetError: the configured tracker cannot run on this source.
        """
        from gpsvwo.frontend.frontend import Frontend

        if isinstance(source, Calibration):
            calibration = source
            if isinstance(tracker, str):
                tracker = self._live_tracker(calibration)
            if origin is None:
                origin = self._config_origin()
        else:
            calibration = source.calibration
            if isinstance(tracker, str):
                path = Path(source.path) if Path(source.path).is_dir() else None
                tracker, _ = self._make_tracker(calibration, path, "camera" in source.sensors())
            if origin is None:
                origin = self._origin(source)
        self._calibration = calibration
        self._frontend = Frontend(calibration, self.config.frontend, tracker)
        self._backend = (None if _defer_backend
                         else self._make_backend(calibration, origin, initial_extrinsic))
        self._latest = None
        self._reorder = ReorderBuffer(self.config.run.reorder_window_s,
                                      self.config.run.reorder_max_items)
        self._vrs_ignored = 0
        self._blind = self._new_blind_watch()

    def _new_blind_watch(self) -> BlindWatch:
        r = self.config.run
        return BlindWatch(r.degraded_min_tracks, r.degraded_blind_s)

    def _live_tracker(self, calibration: Calibration) -> Any:
        kind = self.config.tracker
        if kind is TrackerKind.SIM:
            raise DatasetError("tracker 'sim' reads the simulator's feature file: pass the "
                               "data set itself to start(), not its calibration")
        if kind is TrackerKind.NONE or not self.config.frontend.use_camera:
            return None
        if calibration.camera is None or calibration.R_O_C is None:
            if kind is TrackerKind.KLT:
                raise DatasetError("tracker 'klt' needs a camera calibration (intrinsics and "
                                   "R_O_C), and this calibration has none")
            return None
        return self._make_tracker(calibration, None, True)[0]

    def measurements(self, dataset: Dataset) -> Iterator[Measurement]:
        """The time-ordered stream :meth:`run` processes: every sensor but the VRS/RTK
        reference receiver, plus stand-in frames at the camera stamps of a feature-level
        simulation (its tracker needs to know when frames were taken). Feed it to
        :meth:`feed` to replay a data set as a stream."""
        sensors = set(dataset.sensors())
        has_images = "camera" in sensors
        path = Path(dataset.path) if Path(dataset.path).is_dir() else None
        stream: Iterable[Measurement] = dataset.stream(
            sensors=[s for s in sensors if s != "vrs_gps"])
        if (self._tracker_kind(path, has_images) is TrackerKind.SIM and not has_images
                and path is not None):
            side = path / "simulation"
            stamps = side / "camera_stamps.csv"
            stream = _merge(stream, _virtual_images(stamps if stamps.exists()
                                                    else side / "features.csv"))
        return iter(stream)

    def feed(self, measurement: Measurement) -> Estimate | None:
        """Process one measurement as it arrives; return the newest estimate it produced.

        Measurements of every sensor go through one reorder buffer
        (``run.reorder_window_s``, at most ``run.reorder_max_items``): they are processed in
        stamp order once the stream is that far past them, so an estimate comes out about
        one window after its data. A measurement older than one already processed is
        dropped and counted (``diagnostics()["reorder"]["late_dropped"]``). Fixes of the
        VRS/RTK reference receiver are ignored (counted as ``vrs_ignored``).

        Raises:
            GpsvwoError: :meth:`start` was not called, or ``measurement`` is not one.
        """
        if self._frontend is None or self._reorder is None:
            raise GpsvwoError("Estimator.feed: call start(dataset or calibration) first")
        if type(measurement) not in _PRIORITY:
            raise GpsvwoError(
                "Estimator.feed: expected a measurement (WheelTicks, WheelTwist, WheelAngles, "
                f"Image or GpsFix), got {type(measurement).__name__}")
        if isinstance(measurement, GpsFix) and measurement.source is GpsSource.VRS:
            self._vrs_ignored += 1
            return None
        newest = None
        for m in self._reorder.push(measurement):
            newest = self._process_one(m) or newest
        return newest

    def _process_one(self, m: Measurement) -> Estimate | None:
        newest = None
        for ev in self._frontend.process(m):
            est = self._backend.process(ev)
            if est is not None:
                newest = self._publish(est, ev)
        return newest

    def finish(self) -> Estimate | None:
        """End of stream: process what the reorder buffer and the front-end still hold."""
        newest = None
        if self._frontend is None:
            return None
        if self._reorder is not None:
            for m in self._reorder.drain():
                newest = self._process_one(m) or newest
        for ev in self._frontend.flush():
            est = self._backend.process(ev)
            if est is not None:
                newest = self._publish(est, ev)
        return newest

    def latest(self) -> Estimate | None:
        """The newest estimate, or None."""
        return self._latest

    def status(self) -> EstimateStatus:
        """``INITIALIZING`` before the first estimate, then the newest estimate's status."""
        return EstimateStatus.INITIALIZING if self._latest is None else self._latest.status

    def diagnostics(self) -> dict[str, Any]:
        """Counters of the running estimator: ``frontend``, ``backend``, ``reorder`` (see
        :meth:`ReorderBuffer.stats`), ``vrs_ignored`` and ``camera_blind`` (see
        :meth:`BlindWatch.stats`). JSON-serializable."""
        return {"frontend": dict(self._frontend.stats) if self._frontend else {},
                "backend": self._backend.diagnostics() if self._backend else {},
                "reorder": self._reorder.stats() if self._reorder is not None else {},
                "vrs_ignored": self._vrs_ignored,
                "camera_blind": self._blind.stats()}

    def _publish(self, est: Estimate, ev: Any = None) -> Estimate:
        if getattr(ev, "has_image", False):
            self._blind.keyframe(ev.stamp_ns, len(ev.features))
        if (est.status in (EstimateStatus.GPS_ALIGNED, EstimateStatus.VWO_ONLY)
                and self._blind.degraded(est.stamp_ns)):
            est = replace(est, status=EstimateStatus.DEGRADED)
        self._latest = est
        if self.on_estimate is not None:
            self.on_estimate(est)
        return est

    # ------------------------------------------------------------------ batch
    def run(self, dataset: Dataset | str | Path, *, out_dir: str | Path | None = None,
            initial_extrinsic: tuple[F64, F64] | None = None,
            ground_truth_extrinsic: bool = False,
            progress: Callable[[float], None] | None = None) -> Result:
        """Process a whole data set.

        Args:
            dataset: an opened :class:`gpsvwo.datasets.Dataset` or a path
                (:func:`gpsvwo.datasets.open_dataset` opens it with ``config.dataset``).
            out_dir: where to write ``trajectory.tum``, ``extrinsic.csv``,
                ``metrics.json`` and ``diagnostics.json`` (the trajectory is flushed
                regularly while running); :func:`read_result` reads them back.
            initial_extrinsic: the true ``(R_E_V, p_E_V)`` for perturbed-start runs.
            ground_truth_extrinsic: derive ``initial_extrinsic`` from the data set's ground
                truth (V = O at the first keyframe); needed by ``init_*_error_deg``.
            progress: called with the seconds of data processed so far.

        Raises:
            GpsvwoError: bad data set, bad configuration, numerical failure.
        """
        from gpsvwo.blas import single_threaded_blas

        with single_threaded_blas():
            return self._run(dataset, out_dir=None if out_dir is None else Path(out_dir),
                             initial_extrinsic=initial_extrinsic,
                             ground_truth_extrinsic=ground_truth_extrinsic, progress=progress)

    def _run(self, dataset: Any, *, out_dir: Path | None,
             initial_extrinsic: tuple[F64, F64] | None, ground_truth_extrinsic: bool,
             progress: Callable[[float], None] | None) -> Result:
        from gpsvwo.datasets import open_dataset

        if not hasattr(dataset, "stream"):
            dataset = open_dataset(dataset, self.config.dataset)
        cal = dataset.calibration
        sensors = set(dataset.sensors())
        has_images = "camera" in sensors
        path = Path(dataset.path) if dataset.path.is_dir() else None
        tracker, tracker_kind = self._make_tracker(cal, path, has_images)
        origin = self._origin(dataset)

        gt_E = None
        if "ground_truth" in sensors and origin is not None:
            from gpsvwo.evaluation.ground_truth import ground_truth_in_E

            gt_E = ground_truth_in_E(dataset, origin=origin,
                                     utm_zone=self.config.dataset.utm_zone,
                                     utm_northern=self.config.dataset.utm_northern)
        # the true extrinsic of a perturbed start is known only at the first keyframe
        # (V = O there): the back-end is then built when that keyframe arrives
        defer = ground_truth_extrinsic and initial_extrinsic is None
        if defer and gt_E is None:
            raise ConfigError("init_*_error_deg start the extrinsic from the ground truth, "
                              "and this data set has none (or no GPS to anchor E)")
        self.start(cal, origin=origin, initial_extrinsic=initial_extrinsic, tracker=tracker,
                   _defer_backend=defer)

        # Only the consumer GPS is fused. The VRS/RTK receiver (KAIST's vrs_gps.csv) is a
        # reference of cm accuracy that the ground truth is built from, never an input.
        stream = self.measurements(dataset)

        writer = _OutputWriter(out_dir, self.config.run.flush_every_s) if out_dir else None
        poses: list[tuple[int, F64]] = []          # (stamp, T_E_O) once in E
        pending_V: list[tuple[int, F64]] = []      # (stamp, T_V_O) before the alignment
        status_counts: dict[str, int] = {}
        frame_ms: list[float] = []
        t_first: int | None = None
        t_last: int | None = None
        max_ns = (None if self.config.run.max_seconds is None
                  else int(self.config.run.max_seconds * 1e9))
        acc_ms = 0.0
        n_est = 0
        wall0 = time.perf_counter()
        n_seen = 0

        first_kf: list[int] = []                   # stamp of the first keyframe (V = O there)
        spans: dict[str, list[int]] = {}           # sensor -> [first, last] stamp streamed

        def handle(est: Estimate) -> None:
            nonlocal n_est
            n_est += 1
            if not first_kf:
                first_kf.append(est.stamp_ns)
            status_counts[est.status.value] = status_counts.get(est.status.value, 0) + 1
            if est.frame == "V":
                pending_V.append((est.stamp_ns, est.T_E_O))
                return
            if pending_V:
                T_E_V = self._current_T_E_V()
                if T_E_V is not None:
                    for s, T_V_O in pending_V:
                        poses.append((s, T_E_V @ T_V_O))
                        if writer:
                            writer.pose(s, T_E_V @ T_V_O)
                pending_V.clear()
            poses.append((est.stamp_ns, est.T_E_O))
            if writer:
                writer.pose(est.stamp_ns, est.T_E_O)

        def process_events(events: list[Any]) -> None:
            nonlocal acc_ms
            for ev in events:
                if self._backend is None:
                    self._backend = self._make_backend(
                        cal, origin, self._truth_extrinsic(gt_E, ev.stamp_ns
                                                           if hasattr(ev, "stamp_ns") else None))
                est = self._backend.process(ev)
                if est is not None:
                    est = self._publish(est, ev)
                    handle(est)
                    if getattr(ev, "has_image", False) or tracker is None:
                        frame_ms.append(acc_ms)
                        acc_ms = 0.0

        completed = False
        try:
            for m in stream:
                n_seen += 1
                if t_first is None:
                    t_first = m.stamp_ns
                if max_ns is not None and m.stamp_ns - t_first > max_ns:
                    break
                t_last = m.stamp_ns
                kind = _SENSOR_OF.get(type(m), "camera")
                span = spans.get(kind)
                if span is None:
                    spans[kind] = [m.stamp_ns, m.stamp_ns]
                else:
                    span[1] = m.stamp_ns
                c0 = time.perf_counter()
                events = self._frontend.process(m)
                acc_ms += 1e3 * (time.perf_counter() - c0)
                if events:
                    c1 = time.perf_counter()
                    process_events(events)
                    acc_ms += 1e3 * (time.perf_counter() - c1)
                if writer:
                    writer.maybe_flush()
                if progress is not None and n_seen % 500 == 0:
                    progress((m.stamp_ns - t_first) * 1e-9)
            process_events(self._frontend.flush())
            completed = True
        finally:
            if writer:
                writer.close(complete=completed)
        runtime_s = time.perf_counter() - wall0
        if pending_V:
            log.warning("GPS alignment never happened: %d poses stayed in V and are not "
                        "written in E", len(pending_V))
        traj = _trajectory(poses)
        ext = self._extrinsic_history()
        duration_s = 0.0 if t_first is None or t_last is None else (t_last - t_first) * 1e-9
        diag = {"frontend": dict(self._frontend.stats) if self._frontend else {},
                "backend": self._backend.diagnostics() if self._backend else {},
                "dataset_skipped": dataset.skips.as_dict(),
                "status_counts": status_counts, "tracker": tracker_kind.value,
                "poses_left_in_V": len(pending_V), "camera_blind": self._blind.stats()}
        metrics = self._metrics(dataset, traj, ext, gt_E, origin, duration_s, runtime_s,
                                frame_ms, diag, first_kf[0] if first_kf else None)
        source_of = getattr(dataset, "source_of", lambda _sensor: None)
        in_use = {"wheel", "gps"} | ({"camera"} if tracker_kind is not TrackerKind.NONE
                                     else set())
        coverage = _coverage({k: (v[0], v[1]) for k, v in spans.items()}, t_first,
                             traj.stamps_ns, in_use=in_use,
                             ground_truth_ns=None if gt_E is None or not len(gt_E) else
                             (int(gt_E.stamps_ns[0]), int(gt_E.stamps_ns[-1])),
                             sources={k: source_of(k) for k in SENSOR_NAMES})
        for w in coverage["warnings"]:
            log.warning("%s: %s", dataset.name, w)
        if metrics.get("ate_alignment_warning"):        # the fallback of a degenerate SE(3)
            coverage["warnings"].append(metrics["ate_alignment_warning"])
        metrics.update(coverage)
        metrics["assumptions"] = [a.to_dict() for a in self._assumptions(dataset, origin, gt_E,
                                                                          diag)]
        if out_dir is not None:
            _write_extrinsic_csv(out_dir / "extrinsic.csv", ext)
            (out_dir / "metrics.json").write_text(json.dumps(_jsonable(metrics), indent=2)
                                                  + "\n", encoding="utf-8")
            (out_dir / "diagnostics.json").write_text(json.dumps(_jsonable(diag), indent=2)
                                                      + "\n", encoding="utf-8")
        fm = np.asarray(frame_ms, dtype=np.float64)
        timings = {"runtime_s": runtime_s, "duration_s": duration_s,
                   "realtime_factor": metrics["realtime_factor"], "frames": float(len(fm)),
                   "ms_per_frame_mean": float(fm.mean()) if len(fm) else float("nan"),
                   "ms_per_frame_median": metrics["ms_per_frame_median"],
                   "ms_per_frame_p99": metrics["ms_per_frame_p99"]}
        return Result(traj, ext, metrics, diag, n_est, timings)

    # ------------------------------------------------------------------ helpers
    def _assumptions(self, dataset: Any, origin: Any, gt_E: Trajectory | None,
                     diag: dict[str, Any]) -> list[Any]:
        """The calibration values this run took and where from: the reader's (files, the
        lever arm) and the run's own (origin of E, UTM zone, GPS noise, time offsets)."""
        from gpsvwo.config import DatasetConfig
        from gpsvwo.datasets.base import FROM_CONFIG, FROM_DEFAULT, Assumption

        out = list(getattr(dataset, "assumptions", []))
        dcfg = self.config.dataset
        if dcfg.origin_lat_lon_alt is not None:
            out.append(Assumption("origin of E (lat, lon, alt)", list(dcfg.origin_lat_lon_alt),
                                  "deg, deg, m", FROM_CONFIG, "dataset.origin_lat_lon_alt"))
        elif origin is not None:
            out.append(Assumption("origin of E (lat, lon, alt)",
                                  [origin.lat_deg, origin.lon_deg, origin.alt_m], "deg, deg, m",
                                  getattr(dataset, "source_of", lambda _s: None)("gps")
                                  or "the GPS data",
                                  "dataset.origin_lat_lon_alt", "its first fix"))
        if gt_E is not None:
            gt = dataset.ground_truth()
            if gt is not None and gt.parent.upper().startswith("UTM"):
                d = DatasetConfig()
                zone = f"{dcfg.utm_zone}{'N' if dcfg.utm_northern else 'S'}"
                default = (dcfg.utm_zone, dcfg.utm_northern) == (d.utm_zone, d.utm_northern)
                out.append(Assumption(
                    "UTM zone of the ground truth", zone, "",
                    FROM_DEFAULT if default else FROM_CONFIG,
                    "dataset.utm_zone, dataset.utm_northern",
                    "KAIST's, as the ground-truth file does not name its zone" if default
                    else ""))
        sec = self.config.backend_options
        n_cfg = int(diag.get("backend", {}).get("gps_covariance_from_config", 0))
        if sec.gps_covariance == "config" or n_cfg:
            sigma = [float(x) for x in sec.gps_sigma_m]
            default = tuple(sigma) == tuple(type(sec)().gps_sigma_m)
            why = (f"for every fix ({self.config.backend}.gps_covariance: config)"
                   if sec.gps_covariance == "config" else
                   f"for the {n_cfg} fixes whose receiver reported no usable covariance")
            out.append(Assumption("GPS noise sigma (east, north, up)", sigma, "m",
                                  FROM_DEFAULT if default else FROM_CONFIG,
                                  f"{self.config.backend}.gps_sigma_m", why))
        out.append(Assumption("time offsets between the sensors", 0.0, "s", FROM_DEFAULT, None,
                              "every stamp is taken as one clock"))
        return out

    def _truth_extrinsic(self, gt_E: Trajectory | None, stamp_ns: int | None
                         ) -> tuple[F64, F64] | None:
        """True ``(R_E_V, p_E_V)``: V is O at the first keyframe, so T_E_V = T_E_O_gt(t0)."""
        if gt_E is None or stamp_ns is None:
            return None
        from gpsvwo.evaluation.metrics import associate
        from gpsvwo.geometry import rot_from_quat

        probe = Trajectory(np.array([stamp_ns], dtype=np.int64), np.zeros((1, 3)),
                           np.array([[1.0, 0.0, 0.0, 0.0]]), "E", "O")
        a = associate(probe, gt_E, max_gap_s=1.0)
        if a.matched != 1:
            raise ConfigError("the ground truth does not cover the first keyframe, so the "
                              "true extrinsic R_E_V (V = O at that keyframe) is unknown")
        return rot_from_quat(a.reference.q_A_B[0]), a.reference.p_A_B[0].copy()

    def _current_T_E_V(self) -> F64 | None:
        b = self._backend
        fn = getattr(b, "current_extrinsic", None)
        if fn is None:
            return None
        ext = fn()
        if ext is None:
            return None
        return _T(ext[0], ext[1])

    def _extrinsic_history(self) -> ExtrinsicHistory:
        hist = []
        fn = getattr(self._backend, "extrinsic_history", None)
        if fn is not None:
            hist = fn()
        if not hist:
            return ExtrinsicHistory(np.zeros(0, np.int64), np.zeros((0, 3)), np.zeros((0, 3)))
        return ExtrinsicHistory(
            np.array([h.stamp_ns for h in hist], dtype=np.int64),
            np.array([[h.yaw_rad, h.pitch_rad, h.roll_rad] for h in hist]),
            np.array([[h.yaw_sigma_rad, h.pitch_sigma_rad, h.roll_sigma_rad] for h in hist]))

    def _metrics(self, dataset: Any, traj: Trajectory, ext: ExtrinsicHistory,
                 gt_E: Trajectory | None, origin: Any, duration_s: float, runtime_s: float,
                 frame_ms: list[float], diag: dict[str, Any],
                 first_keyframe_ns: int | None) -> dict[str, Any]:
        b = diag.get("backend", {})
        cfg = self.config
        variant = getattr(getattr(cfg, cfg.backend, None), "variant", None)
        m: dict[str, Any] = {
            "dataset": str(dataset.name),
            "backend": cfg.backend,
            "variant": getattr(variant, "value", str(variant)),
            "extrinsic": getattr(getattr(getattr(cfg, cfg.backend, None), "extrinsic", None),
                                 "value", None),
            "tracker": diag.get("tracker"),
            "frames": len(frame_ms),
            "poses": len(traj),
            "duration_s": duration_s,
            "runtime_s": runtime_s,
            "realtime_factor": duration_s / runtime_s if runtime_s > 0 else float("nan"),
            "ms_per_frame_median": float(np.median(frame_ms)) if frame_ms else float("nan"),
            "ms_per_frame_p99": (float(np.percentile(frame_ms, 99)) if frame_ms
                                 else float("nan")),
            "gps_aligned": len(traj) > 0,
            "poses_left_in_V": int(diag.get("poses_left_in_V", 0)),
            "gps_fixes_used": int(b.get("gps_used", 0)),
            "gps_fixes_rejected": int(b.get("gps_rejected", 0)),
        }
        if gt_E is not None and len(traj) >= 3:
            from gpsvwo.evaluation.metrics import ate

            try:   # the alignment rule of gpsvwo eval (align_for_ate): SE(3) or 4-DoF
                a = ate(traj, gt_E, "se3")
                m["ate_alignment"] = a.mode.value
                m["ate_alignment_requested"] = a.requested_mode.value
                m["ate_alignment_warning"] = a.warning
                m["ate_rmse_m"] = a.rmse
                m["ate_horizontal_rmse_m"] = a.horizontal_rmse
                m["ate_matched"] = a.matched
                u = ate(traj, gt_E, "none")
                m["ate_rmse_unaligned_m"] = u.rmse
                m["ate_horizontal_rmse_unaligned_m"] = u.horizontal_rmse
            except GpsvwoError as e:
                m["ate_error"] = str(e)
            span = (int(traj.stamps_ns[0]), int(traj.stamps_ns[-1]))
            g = _gps_ate(dataset, gt_E, origin, span)
            m["gps_ate_rmse_m"] = None if g is None else g.rmse
            m["gps_ate_alignment"] = None if g is None else g.mode.value
            if len(ext.stamps_ns) and first_keyframe_ns is not None:
                true = self._truth_extrinsic(gt_E, first_keyframe_ns)
                if true is not None:
                    from gpsvwo.geometry import ypr_from_rot

                    yaw_true = ypr_from_rot(true[0])[0]
                    err = math.degrees(ext.ypr_rad[-1, 0] - yaw_true)
                    m["final_yaw_error_deg"] = (err + 180.0) % 360.0 - 180.0
                    m["final_yaw_sigma_deg"] = math.degrees(ext.sigma_rad[-1, 0])
        return m


#: Sensor name of each measurement type of the stream (VRS fixes are never streamed).
_SENSOR_OF: dict[type, str] = {WheelTicks: "wheel", WheelTwist: "wheel", WheelAngles: "wheel",
                               GpsFix: "gps", Image: "camera"}

#: A sensor whose data starts or ends more than this far from the other sensors' is a
#: warning of the run (a truncated file, a late start), s.
COVERAGE_TOLERANCE_S = 2.0


def _coverage(spans_ns: Mapping[str, tuple[int, int]], t0_ns: int | None,
              trajectory_ns: np.ndarray, *, in_use: set[str],
              ground_truth_ns: tuple[int, int] | None = None,
              sources: Mapping[str, str | None] | None = None) -> dict[str, Any]:
    """What each sensor covered and which ones start late or end early.

    Args:
        spans_ns: sensor -> (first, last) stamp of what the run streamed, ns.
        t0_ns: the first stamp streamed (the data set's start for this run), ns.
        trajectory_ns: the estimate's stamps, ns.
        in_use: the sensors the run used (a streamed camera without a tracker is not).
        ground_truth_ns: (first, last) stamp of the ground truth, or None.
        sources: sensor -> its file or topic, named in the warnings.

    Returns:
        ``sensor_spans_s`` (sensor -> [first, last], s after ``t0_ns``; ground truth
        included), ``trajectory_span_s`` ([first, last] or None) and ``warnings``: a sensor
        in use whose first stamp is more than :data:`COVERAGE_TOLERANCE_S` after the
        earliest first stamp of the other sensors in use, or whose last stamp is more than
        that before their latest last stamp; the ground truth likewise against all the
        sensors in use.
    """
    sources = sources or {}
    t0 = 0 if t0_ns is None else int(t0_ns)

    def rel(ns: int) -> float:
        return round((int(ns) - t0) * 1e-9, 3)

    spans_s = {k: [rel(a), rel(b)] for k, (a, b) in spans_ns.items()}
    if ground_truth_ns is not None:
        spans_s["ground_truth"] = [rel(ground_truth_ns[0]), rel(ground_truth_ns[1])]
    traj = (None if len(trajectory_ns) == 0
            else [rel(trajectory_ns[0]), rel(trajectory_ns[-1])])
    warnings: list[str] = []
    used = [k for k in spans_s if k in in_use]

    def check(name: str, first: float, last: float, others: list[list[float]],
              against: str) -> None:
        src = sources.get(name)
        label = f"{name.replace('_', ' ')} data" + (f" ({src})" if src else "")
        file_hint = src is not None and ":" not in src
        start, end = min(o[0] for o in others), max(o[1] for o in others)
        if last < end - COVERAGE_TOLERANCE_S:
            hint = (f"truncated {Path(src).name}?" if file_hint and src
                    else "did its recording stop early?")
            warnings.append(f"{label} ends at {last:.1f} s, {end - last:.1f} s before "
                            f"{against} ({hint})")
        if first > start + COVERAGE_TOLERANCE_S:
            hint = (f"the start of {Path(src).name} missing?" if file_hint and src
                    else "did its recording start late?")
            warnings.append(f"{label} starts at {first:.1f} s, {first - start:.1f} s after "
                            f"{against} ({hint})")

    for k in used:
        others = [spans_s[o] for o in used if o != k]
        if others:
            check(k, spans_s[k][0], spans_s[k][1], others, "the other sensors")
    if "ground_truth" in spans_s and used:
        gt_first, gt_last = spans_s["ground_truth"]
        check("ground_truth", gt_first, gt_last, [spans_s[o] for o in used],
              "the sensors: the accuracy covers only its span")
    return {"sensor_spans_s": spans_s, "trajectory_span_s": traj, "warnings": warnings}


def _gps_ate(dataset: Any, gt_E: Trajectory, origin: Any,
             span_ns: tuple[int, int] | None = None) -> Any:
    """ATE (:class:`gpsvwo.evaluation.metrics.AteResult`, or None) of the raw consumer-GPS
    fixes against the ground-truth antenna, SE(3)-aligned by the rule of every ATE
    (:func:`gpsvwo.alignment.align_for_ate`: 4-DoF when SE(3) is degenerate).

    Only the fixes inside ``span_ns`` (the processed part of the data) count.
    """
    from gpsvwo.geodesy import LocalFrame

    if origin is None:
        return None
    frame = LocalFrame(origin)
    stamps, pts = [], []
    for m in dataset.stream(sensors={"gps"}):
        if isinstance(m, GpsFix) and m.source is GpsSource.GPS:
            if span_ns is not None and not span_ns[0] <= m.stamp_ns <= span_ns[1]:
                continue
            stamps.append(m.stamp_ns)
            pts.append(frame.to_enu(m.lat_deg, m.lon_deg, m.alt_m))
    if len(stamps) < 3:
        return None
    from gpsvwo.geometry import rot_from_quat

    p_O_G = np.asarray(dataset.calibration.p_O_G, dtype=np.float64)
    R = np.stack([rot_from_quat(q) for q in gt_E.q_A_B])
    gt_G = Trajectory(gt_E.stamps_ns, gt_E.p_A_B + R @ p_O_G, gt_E.q_A_B, "E", "G")
    s = np.asarray(stamps, dtype=np.int64)
    keep = np.concatenate([[True], np.diff(s) > 0])
    est = Trajectory(s[keep], np.asarray(pts)[keep], np.tile([1.0, 0, 0, 0], (int(keep.sum()), 1)),
                     "E", "G")
    from gpsvwo.evaluation.metrics import ate

    try:
        return ate(est, gt_G, "se3")
    except GpsvwoError:
        return None


def _trajectory(poses: list[tuple[int, F64]]) -> Trajectory:
    if not poses:
        return Trajectory(np.zeros(0, np.int64), np.zeros((0, 3)), np.zeros((0, 4)), "E", "O")
    poses = sorted(poses, key=lambda x: x[0])
    out: list[tuple[int, F64]] = []
    for s, T in poses:
        if out and s <= out[-1][0]:
            continue
        out.append((s, T))
    st = np.array([s for s, _ in out], dtype=np.int64)
    p = np.array([T[:3, 3] for _, T in out])
    q = np.array([_quat_wxyz(T[:3, :3]) for _, T in out])
    return Trajectory(st, p, q, "E", "O")


def _write_extrinsic_csv(path: Path, ext: ExtrinsicHistory) -> None:
    with open(path, "w", encoding="utf-8") as fh:
        fh.write("t_s,yaw_deg,pitch_deg,roll_deg,yaw_sigma_deg,pitch_sigma_deg,roll_sigma_deg\n")
        for s, ypr, sig in zip(ext.stamps_ns, ext.ypr_rad, ext.sigma_rad, strict=True):
            vals = [math.degrees(v) for v in ypr] + [math.degrees(v) for v in sig]
            fh.write(f"{int(s) // 10**9}.{int(s) % 10**9:09d}," +
                     ",".join("nan" if not math.isfinite(v) else f"{v:.6f}" for v in vals) + "\n")


_TIMING_KEYS = ("runtime_s", "duration_s", "realtime_factor", "frames", "ms_per_frame_median",
                "ms_per_frame_p99")


def read_result(out_dir: str | Path) -> Result:
    """Read back the outputs :meth:`Estimator.run` (or ``gpsvwo run``) wrote to a folder.

    ``trajectory.tum``, ``extrinsic.csv`` and ``metrics.json`` are required;
    ``diagnostics.json`` is read when present (older run folders lack it).

    Raises:
        DatasetError: the folder is not a run folder, or a file is unreadable.
    """
    from gpsvwo.evaluation.trajectory_io import read_tum

    d = Path(out_dir)
    missing = [n for n in RUN_OUTPUTS_REQUIRED if not (d / n).is_file()]
    if missing:
        raise DatasetError(f"{d}: not a gpsvwo run folder (missing {', '.join(missing)})")
    traj = read_tum(d / "trajectory.tum", strict=True, parent="E", child="O")
    ext = _read_extrinsic_csv(d / "extrinsic.csv")

    def load_json(name: str) -> dict[str, Any]:
        try:
            data = json.loads((d / name).read_text(encoding="utf-8"))
        except (OSError, ValueError) as e:
            raise DatasetError(f"{d / name}: unreadable ({e})") from None
        if not isinstance(data, dict):
            raise DatasetError(f"{d / name}: expected a JSON object")
        return data

    metrics = load_json("metrics.json")
    diag = load_json("diagnostics.json") if (d / "diagnostics.json").is_file() else {}
    timings = {k: (float("nan") if metrics.get(k) is None else float(metrics[k]))
               for k in _TIMING_KEYS if k in metrics}
    return Result(traj, ext, metrics, diag, int(metrics.get("poses", len(traj))), timings)


def _read_extrinsic_csv(path: Path) -> ExtrinsicHistory:
    stamps: list[int] = []
    rows: list[list[float]] = []
    with open(path, encoding="utf-8") as fh:
        for i, line in enumerate(fh, 1):
            line = line.strip()
            if not line or line.startswith("t_s"):
                continue
            parts = line.split(",")
            try:
                if len(parts) != 7:
                    raise ValueError(f"expected 7 columns, got {len(parts)}")
                sec, _, frac = parts[0].partition(".")
                stamps.append(int(sec) * 10**9 + int((frac + "000000000")[:9]))
                rows.append([math.radians(float(v)) for v in parts[1:]])
            except ValueError as e:
                raise DatasetError(f"{path}:{i}: bad extrinsic row ({e})") from None
    a = np.asarray(rows, dtype=np.float64).reshape(-1, 6)
    return ExtrinsicHistory(np.asarray(stamps, dtype=np.int64), a[:, :3], a[:, 3:])


def _jsonable(x: Any) -> Any:
    if isinstance(x, dict):
        return {str(k): _jsonable(v) for k, v in x.items()}
    if isinstance(x, list | tuple):
        return [_jsonable(v) for v in x]
    if isinstance(x, np.generic):
        return _jsonable(x.item())
    if isinstance(x, np.ndarray):
        return _jsonable(x.tolist())
    if isinstance(x, float) and not math.isfinite(x):
        return None
    if isinstance(x, EstimateStatus):
        return x.value
    return x


class _OutputWriter:
    """Writes ``trajectory.tum`` as the run goes, flushed to disk regularly.

    Poses are kept as whole lines and written together at each flush (at least every
    ``flush_every_s`` of wall time), so a killed process leaves a file of complete lines
    holding every pose up to the last flush. The file is created with the first pose (or
    by a run that completes without any): a run that fails before its first pose leaves
    none, not a header-only file that would pass for an empty result.
    """

    def __init__(self, out_dir: Path, flush_every_s: float) -> None:
        out_dir.mkdir(parents=True, exist_ok=True)
        self._path = out_dir / "trajectory.tum"
        self._path.unlink(missing_ok=True)   # never an earlier run's poses next to this run
        self._fh: TextIO | None = None
        self._every = flush_every_s
        self._last = time.monotonic()
        self._last_stamp: int | None = None
        self._lines: list[str] = []

    def pose(self, stamp_ns: int, T: F64) -> None:
        if self._last_stamp is not None and stamp_ns <= self._last_stamp:
            return
        self._last_stamp = stamp_ns
        q = _quat_wxyz(T[:3, :3])
        p = T[:3, 3]
        self._lines.append(f"{stamp_ns // 10**9}.{stamp_ns % 10**9:09d} {p[0]:.6f} {p[1]:.6f} "
                           f"{p[2]:.6f} {q[1]:.9f} {q[2]:.9f} {q[3]:.9f} {q[0]:.9f}\n")

    def _open(self) -> TextIO:
        if self._fh is None:
            self._fh = open(self._path, "w", encoding="utf-8")  # noqa: SIM115
            self._fh.write("# stamp_s x y z qx qy qz qw  (pose of O in E; gpsvwo)\n")
        return self._fh

    def _write(self) -> None:
        if self._lines:
            self._open().write("".join(self._lines))
            self._lines.clear()
        if self._fh is not None:
            self._fh.flush()

    def maybe_flush(self) -> None:
        now = time.monotonic()
        if now - self._last >= self._every:
            self._write()
            self._last = now

    def close(self, complete: bool = True) -> None:
        """Write what is pending and close; ``complete``: the run finished, so the file
        exists even without a pose."""
        if complete:
            self._open()
        self._write()
        if self._fh is not None:
            self._fh.close()
