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
from collections.abc import Callable, Iterable, Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, TextIO

import numpy as np

from gpsvwo.errors import ConfigError, DatasetError, GpsvwoError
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
)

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
    """What a batch run produced.

    Attributes:
        trajectory: poses of O in E at every keyframe (parent ``"E"``), including the
            poses before the GPS alignment, expressed in E through the initial alignment.
        extrinsic: the extrinsic history.
        metrics: the ``metrics.json`` content.
        diagnostics: the front-end's and back-end's counters.
        estimates: the number of estimates produced.
    """

    trajectory: Trajectory
    extrinsic: ExtrinsicHistory
    metrics: dict[str, Any]
    diagnostics: dict[str, Any] = field(default_factory=dict)
    estimates: int = 0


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


class Estimator:
    """Runs one back-end on a data set, in batch (:meth:`run`) or streaming (:meth:`feed`).

    Args:
        config: the root configuration (a :class:`Config`, a mapping, a YAML path or None
            for the defaults). The back-end is chosen by ``config.backend`` alone.
        on_estimate: called with every new :class:`Estimate`.
    """

    def __init__(self, config: Config | str | Path | dict[str, Any] | None = None, *,
                 on_estimate: Callable[[Estimate], None] | None = None) -> None:
        self.config = load_config(config)
        self.on_estimate = on_estimate
        self._frontend: Any = None
        self._backend: Any = None
        self._latest: Estimate | None = None
        self._calibration: Calibration | None = None

    # ------------------------------------------------------------------ building blocks
    def _make_tracker(self, calibration: Calibration, dataset_path: Path | None,
                      has_images: bool) -> Any:
        kind = self.config.tracker
        sim_csv = None if dataset_path is None else dataset_path / "simulation" / "features.csv"
        if kind is TrackerKind.AUTO:
            if has_images:
                kind = TrackerKind.KLT
            elif sim_csv is not None and sim_csv.exists():
                kind = TrackerKind.SIM
            else:
                kind = TrackerKind.NONE
        if kind is TrackerKind.NONE or not self.config.frontend.use_camera:
            return None, TrackerKind.NONE
        if calibration.camera is None or calibration.R_O_C is None:
            raise DatasetError("a camera tracker was requested but the data set has no camera "
                               "calibration (left.yaml and Vehicle2Stereo.txt)")
        from frontend.vision.camera import CameraModel

        camera = CameraModel(calibration.camera)
        if kind is TrackerKind.KLT:
            if not has_images:
                raise DatasetError("tracker 'klt' needs images, and the data set has none")
            from frontend.vision.klt import KltTracker

            return KltTracker(camera, self.config.klt), kind
        if sim_csv is None or not sim_csv.exists():
            raise DatasetError(f"tracker 'sim' needs the simulator's side file {sim_csv}")
        from frontend.vision.sim_tracker import SimTracker

        return SimTracker(sim_csv, camera, strict=self.config.dataset.strict), kind

    def _make_backend(self, calibration: Calibration, origin: Any,
                      initial_extrinsic: tuple[F64, F64] | None) -> Any:
        from backends.base import get_backend

        factory = get_backend(self.config.backend)
        section = getattr(self.config, self.config.backend, None)
        return factory(calibration, section, origin=origin, initial_extrinsic=initial_extrinsic)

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
    def start(self, calibration: Calibration, *, origin: Any = None,
              initial_extrinsic: tuple[F64, F64] | None = None, tracker: Any = None,
              _defer_backend: bool = False) -> None:
        """Prepare for :meth:`feed`: build the front-end and the back-end.

        Args:
            calibration: the sensors' calibration.
            origin: origin of E (:class:`gpsvwo.geodesy.GeodeticPoint`); None = the first fix.
            initial_extrinsic: the true ``(R_E_V, p_E_V)`` for perturbed-start experiments.
            tracker: a tracker (``process(stamp_ns, image)``), or None for no camera.
        """
        from frontend.frontend import Frontend

        self._calibration = calibration
        self._frontend = Frontend(calibration, self.config.frontend, tracker)
        self._backend = (None if _defer_backend
                         else self._make_backend(calibration, origin, initial_extrinsic))
        self._latest = None

    def feed(self, measurement: Measurement) -> Estimate | None:
        """Process one measurement; returns the newest estimate it produced, if any.

        Raises:
            GpsvwoError: :meth:`start` was not called.
        """
        if self._frontend is None:
            raise GpsvwoError("Estimator.feed: call start(calibration) first")
        newest = None
        for ev in self._frontend.process(measurement):
            est = self._backend.process(ev)
            if est is not None:
                newest = self._publish(est)
        return newest

    def finish(self) -> Estimate | None:
        """Flush the front-end's buffered events at the end of a stream."""
        newest = None
        if self._frontend is None:
            return None
        for ev in self._frontend.flush():
            est = self._backend.process(ev)
            if est is not None:
                newest = self._publish(est)
        return newest

    def latest(self) -> Estimate | None:
        """The newest estimate, or None."""
        return self._latest

    def _publish(self, est: Estimate) -> Estimate:
        self._latest = est
        if self.on_estimate is not None:
            self.on_estimate(est)
        return est

    # ------------------------------------------------------------------ batch
    def run(self, dataset: Any, *, out_dir: Path | None = None,
            initial_extrinsic: tuple[F64, F64] | None = None,
            ground_truth_extrinsic: bool = False,
            progress: Callable[[float], None] | None = None) -> Result:
        """Process a whole data set.

        Args:
            dataset: an opened :class:`gpsvwo.datasets.Dataset` or a path.
            out_dir: where to write ``trajectory.tum``, ``extrinsic.csv`` and
                ``metrics.json`` (the trajectory is flushed regularly while running).
            initial_extrinsic: the true ``(R_E_V, p_E_V)`` for perturbed-start runs.
            ground_truth_extrinsic: derive ``initial_extrinsic`` from the data set's ground
                truth (V = O at the first keyframe); needed by ``init_*_error_deg``.
            progress: called with the seconds of data processed so far.

        Raises:
            GpsvwoError: bad data set, bad configuration, numerical failure.
        """
        from gpsvwo.blas import single_threaded_blas

        with single_threaded_blas():
            return self._run(dataset, out_dir=out_dir, initial_extrinsic=initial_extrinsic,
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
                                     utm_zone=self.config.dataset.utm_zone)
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
        stream: Iterable[Measurement] = dataset.stream(
            sensors=[s for s in sensors if s != "vrs_gps"])
        if tracker_kind is TrackerKind.SIM and not has_images and path is not None:
            side = path / "simulation"
            stamps = side / "camera_stamps.csv"
            stream = _merge(stream, _virtual_images(stamps if stamps.exists()
                                                    else side / "features.csv"))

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
                    self._publish(est)
                    handle(est)
                    if getattr(ev, "has_image", False) or tracker is None:
                        frame_ms.append(acc_ms)
                        acc_ms = 0.0

        try:
            for m in stream:
                n_seen += 1
                if t_first is None:
                    t_first = m.stamp_ns
                if max_ns is not None and m.stamp_ns - t_first > max_ns:
                    break
                t_last = m.stamp_ns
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
        finally:
            if writer:
                writer.close()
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
                "poses_left_in_V": len(pending_V)}
        metrics = self._metrics(dataset, traj, ext, gt_E, origin, duration_s, runtime_s,
                                frame_ms, diag, first_kf[0] if first_kf else None)
        if out_dir is not None:
            _write_extrinsic_csv(out_dir / "extrinsic.csv", ext)
            (out_dir / "metrics.json").write_text(json.dumps(_jsonable(metrics), indent=2)
                                                  + "\n", encoding="utf-8")
        return Result(traj, ext, metrics, diag, n_est)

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

            try:
                a = ate(traj, gt_E, "se3")
                m["ate_rmse_m"] = a.rmse
                m["ate_matched"] = a.matched
                m["ate_rmse_unaligned_m"] = ate(traj, gt_E, "none").rmse
            except GpsvwoError as e:
                m["ate_error"] = str(e)
            span = (int(traj.stamps_ns[0]), int(traj.stamps_ns[-1]))
            m["gps_ate_rmse_m"] = _gps_ate(dataset, gt_E, origin, span)
            if len(ext.stamps_ns) and first_keyframe_ns is not None:
                true = self._truth_extrinsic(gt_E, first_keyframe_ns)
                if true is not None:
                    from gpsvwo.geometry import ypr_from_rot

                    yaw_true = ypr_from_rot(true[0])[0]
                    err = math.degrees(ext.ypr_rad[-1, 0] - yaw_true)
                    m["final_yaw_error_deg"] = (err + 180.0) % 360.0 - 180.0
                    m["final_yaw_sigma_deg"] = math.degrees(ext.sigma_rad[-1, 0])
        return m


def _gps_ate(dataset: Any, gt_E: Trajectory, origin: Any,
             span_ns: tuple[int, int] | None = None) -> float | None:
    """ATE of the raw consumer-GPS fixes against the ground-truth antenna, SE(3)-aligned.

    Only the fixes inside ``span_ns`` (the processed part of the data) count.
    """
    from gpsvwo.evaluation.metrics import ate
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
    try:
        return float(ate(est, gt_G, "se3").rmse)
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
    """Writes ``trajectory.tum`` as the run goes, flushed to disk regularly."""

    def __init__(self, out_dir: Path, flush_every_s: float) -> None:
        out_dir.mkdir(parents=True, exist_ok=True)
        self._fh: TextIO = open(out_dir / "trajectory.tum", "w", encoding="utf-8")  # noqa: SIM115
        self._fh.write("# stamp_s x y z qx qy qz qw  (pose of O in E; gpsvwo)\n")
        self._every = flush_every_s
        self._last = time.monotonic()
        self._last_stamp: int | None = None

    def pose(self, stamp_ns: int, T: F64) -> None:
        if self._last_stamp is not None and stamp_ns <= self._last_stamp:
            return
        self._last_stamp = stamp_ns
        q = _quat_wxyz(T[:3, :3])
        p = T[:3, 3]
        self._fh.write(f"{stamp_ns // 10**9}.{stamp_ns % 10**9:09d} {p[0]:.6f} {p[1]:.6f} "
                       f"{p[2]:.6f} {q[1]:.9f} {q[2]:.9f} {q[3]:.9f} {q[0]:.9f}\n")

    def maybe_flush(self) -> None:
        now = time.monotonic()
        if now - self._last >= self._every:
            self._fh.flush()
            self._last = now

    def close(self) -> None:
        self._fh.flush()
        self._fh.close()
