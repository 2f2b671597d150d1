"""The Estimator: data-set stream → front-end → back-end → estimates, outputs and metrics.

This is the only place (with the CLI and the evaluation code) that ties the readers, the
front-end and the back-ends together. There is one path through it: :meth:`Estimator.feed`
processes one measurement as it arrives (streaming, for planners), and
:meth:`Estimator.run` is :meth:`~Estimator.start`, :meth:`~Estimator.feed` for every
measurement of a data set, and :meth:`~Estimator.finish`, with a
:class:`gpsvwo.run_report.RunRecorder` listening, so a batch run and a replayed stream give
the same estimates bit for bit.
"""

from __future__ import annotations

import functools
import heapq
import logging
import math
import time
from collections.abc import Callable, Iterable, Iterator, Mapping
from dataclasses import replace
from pathlib import Path
from typing import TYPE_CHECKING, Any, TypeAlias

import numpy as np

from gpsvwo.errors import ConfigError, DatasetError, GpsvwoError
from gpsvwo.run_config import REORDER_MAX_ITEMS, Config, TrackerKind, load_config
from gpsvwo.run_report import ExtrinsicHistory, Result, RunRecorder, read_result, report_run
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
#: An initial extrinsic ``(R_E_V, p_E_V)``, or a function of the first event's stamp that
#: gives it (a perturbed start knows the true extrinsic only there), or None.
ExtrinsicSource: TypeAlias = (tuple[F64, F64] | Callable[[int | None], tuple[F64, F64] | None]
                              | None)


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
        self._origin_E: Any = None
        self._initial_extrinsic: ExtrinsicSource = None
        self._frame_ms: list[float] = []     # processing time of each frame (see diagnostics)
        self._acc_ms = 0.0                   # time spent since the last frame's estimate
        self._every_keyframe_is_a_frame = True
        #: listeners of every published estimate after ``on_estimate`` (run()'s recorder)
        self._sinks: list[Callable[[Estimate], None]] = []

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
        from gpsvwo.datasets.base import origin_of_E

        return origin_of_E(dataset, self.config.dataset)

    # ------------------------------------------------------------------ streaming
    def start(self, source: Calibration | Dataset, *, origin: Any = None,
              initial_extrinsic: ExtrinsicSource = None, tracker: Any = "auto") -> None:
        """Prepare for :meth:`feed`: build the tracker, the front-end and the back-end.

        Args:
            source: an opened data set (its calibration, its origin of E and, with
                ``tracker: auto``, the tracker :meth:`run` would use: KLT on images, the
                simulator's feature file, or none), or just a :class:`Calibration` (live
                sensors; ``auto`` then means KLT when it has a camera, none otherwise).
            origin: origin of E (:class:`gpsvwo.geodesy.GeodeticPoint`); None =
                ``dataset.origin_lat_lon_alt``, else the data set's first fix (a data set
                ``source``), else the first fix fed.
            initial_extrinsic: the true ``(R_E_V, p_E_V)`` for perturbed-start experiments,
                or a function of the first event's stamp (ns) that gives it (V is O at the
                first keyframe): the back-end is then built when that event arrives.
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
        self._origin_E = origin
        self._initial_extrinsic = initial_extrinsic
        self._frontend = Frontend(calibration, self.config.frontend, tracker)
        self._every_keyframe_is_a_frame = tracker is None   # no camera: keyframes at a rate
        self._backend = (None if callable(initial_extrinsic)
                         else self._make_backend(calibration, origin, initial_extrinsic))
        self._frame_ms = []
        self._acc_ms = 0.0
        self._latest = None
        self._reorder = ReorderBuffer(self.config.run.reorder_window_s,
                                      REORDER_MAX_ITEMS)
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
        (``run.reorder_window_s``, at most ``REORDER_MAX_ITEMS``): they are processed in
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
        return self._process_events(lambda: self._frontend.process(m))

    def _process_events(self, events: Callable[[], list[Any]]) -> Estimate | None:
        """Run the back-end on the front-end's events and publish what it estimates, timing
        the work: a frame's time runs from the end of the previous frame's estimate to its
        own (every measurement between them: wheel, GPS, the image itself)."""
        c0 = time.perf_counter()
        newest = None
        for ev in events():
            if self._backend is None:        # a perturbed start: built at the first event
                assert self._calibration is not None    # start() set both
                source = self._initial_extrinsic
                init = source(getattr(ev, "stamp_ns", None)) if callable(source) else source
                self._backend = self._make_backend(self._calibration, self._origin_E, init)
            est = self._backend.process(ev)
            if est is None:
                continue
            newest = self._publish(est, ev)
            if getattr(ev, "has_image", False) or self._every_keyframe_is_a_frame:
                c1 = time.perf_counter()
                self._frame_ms.append(self._acc_ms + 1e3 * (c1 - c0))
                self._acc_ms, c0 = 0.0, c1
        self._acc_ms += 1e3 * (time.perf_counter() - c0)
        return newest

    def finish(self) -> Estimate | None:
        """End of stream: process what the reorder buffer and the front-end still hold."""
        newest = None
        if self._frontend is None:
            return None
        if self._reorder is not None:
            for m in self._reorder.drain():
                newest = self._process_one(m) or newest
        return self._process_events(self._frontend.flush) or newest

    def latest(self) -> Estimate | None:
        """The newest estimate, or None."""
        return self._latest

    def status(self) -> EstimateStatus:
        """``INITIALIZING`` before the first estimate, then the newest estimate's status."""
        return EstimateStatus.INITIALIZING if self._latest is None else self._latest.status

    def diagnostics(self) -> dict[str, Any]:
        """Counters of the running estimator: ``frontend``, ``backend``, ``reorder`` (see
        :meth:`ReorderBuffer.stats`), ``vrs_ignored``, ``camera_blind`` (see
        :meth:`BlindWatch.stats`) and ``frame_ms`` (``frames``, ``median``, ``p99``,
        ``max``: the processing time per camera frame, ms). JSON-serializable."""
        fm = self._frame_ms
        frame = ({"frames": len(fm), "median": float(np.median(fm)),
                  "p99": float(np.percentile(fm, 99)), "max": float(max(fm))} if fm
                 else {"frames": 0, "median": None, "p99": None, "max": None})
        return {"frontend": dict(self._frontend.stats) if self._frontend else {},
                "backend": self._backend.diagnostics() if self._backend else {},
                "reorder": self._reorder.stats() if self._reorder is not None else {},
                "vrs_ignored": self._vrs_ignored,
                "camera_blind": self._blind.stats(), "frame_ms": frame}

    def _publish(self, est: Estimate, ev: Any = None) -> Estimate:
        if getattr(ev, "has_image", False):
            self._blind.keyframe(ev.stamp_ns, len(ev.features))
        if (est.status in (EstimateStatus.GPS_ALIGNED, EstimateStatus.VWO_ONLY)
                and self._blind.degraded(est.stamp_ns)):
            est = replace(est, status=EstimateStatus.DEGRADED)
        self._latest = est
        if self.on_estimate is not None:
            self.on_estimate(est)
        for sink in self._sinks:
            sink(est)
        return est

    # ------------------------------------------------------------------ batch
    def run(self, dataset: Dataset | str | Path, *, out_dir: str | Path | None = None,
            initial_extrinsic: ExtrinsicSource = None,
            ground_truth_extrinsic: bool = False,
            progress: Callable[[float], None] | None = None) -> Result:
        """Process a whole data set: :meth:`start`, :meth:`feed` for each of
        :meth:`measurements`, :meth:`finish`, recording the outputs on the way.

        Args:
            dataset: an opened :class:`gpsvwo.datasets.Dataset` or a path
                (:func:`gpsvwo.datasets.open_dataset` opens it with ``config.dataset``).
            out_dir: where to write ``trajectory.tum``, ``extrinsic.csv``,
                ``metrics.json`` and ``diagnostics.json`` (the trajectory is flushed
                regularly while running); :func:`read_result` reads them back.
            initial_extrinsic: as in :meth:`start`.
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
             initial_extrinsic: ExtrinsicSource, ground_truth_extrinsic: bool,
             progress: Callable[[float], None] | None) -> Result:
        from gpsvwo.datasets import open_dataset

        if not hasattr(dataset, "stream"):
            dataset = open_dataset(dataset, self.config.dataset)
        cal = dataset.calibration
        sensors = set(dataset.sensors())
        path = Path(dataset.path) if dataset.path.is_dir() else None
        tracker, tracker_kind = self._make_tracker(cal, path, "camera" in sensors)
        origin = self._origin(dataset)

        gt_E = None
        if "ground_truth" in sensors and origin is not None:
            from gpsvwo.evaluation.ground_truth import ground_truth_in_E

            gt_E = ground_truth_in_E(dataset, origin=origin,
                                     utm_zone=self.config.dataset.utm_zone,
                                     utm_northern=self.config.dataset.utm_northern)
        if ground_truth_extrinsic and initial_extrinsic is None:
            if gt_E is None:
                raise ConfigError("init_*_error_deg start the extrinsic from the ground "
                                  "truth, and this data set has none (or no GPS to anchor E)")
            # the true extrinsic is known only at the first keyframe (V = O there)
            initial_extrinsic = functools.partial(self._truth_extrinsic, gt_E)
        self.start(cal, origin=origin, initial_extrinsic=initial_extrinsic, tracker=tracker)

        # The batch run is the streaming path: every measurement goes through feed(), in
        # the order the data set gives it (feed's reorder buffer keeps a sorted stream as
        # it is). The recorder keeps what the outputs and the metrics need.
        rec = RunRecorder(out_dir, self.config.run.flush_every_s, self.config.run.max_seconds,
                          self._current_T_E_V)
        self._sinks.append(rec.estimate)
        wall0 = time.perf_counter()
        completed = False
        try:
            for m in self.measurements(dataset):
                if not rec.measurement(m):
                    break
                self.feed(m)
                rec.maybe_flush()
                if progress is not None and rec.seen % 500 == 0:
                    progress((m.stamp_ns - (rec.t_first or m.stamp_ns)) * 1e-9)
            self.finish()
            completed = True
        finally:
            self._sinks.remove(rec.estimate)
            rec.close(completed)
        runtime_s = time.perf_counter() - wall0
        diag = {**self.diagnostics(), "dataset_skipped": dataset.skips.as_dict(),
                "status_counts": rec.status_counts, "tracker": tracker_kind.value,
                "poses_left_in_V": len(rec.pending_V)}
        true = (None if rec.first_keyframe_ns is None
                else self._truth_extrinsic(gt_E, rec.first_keyframe_ns))
        return report_run(self.config, dataset, rec, runtime_s=runtime_s,
                          frame_ms=list(self._frame_ms), diag=diag,
                          ext=self._extrinsic_history(), gt_E=gt_E, origin=origin,
                          tracker_kind=tracker_kind, true_extrinsic=true, out_dir=out_dir)

    # ------------------------------------------------------------------ helpers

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
        T = np.eye(4)
        T[:3, :3], T[:3, 3] = ext[0], ext[1]
        return T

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
