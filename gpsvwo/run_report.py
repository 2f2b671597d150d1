"""What a batch run records and reports: poses, outputs, coverage, assumptions, metrics.

:meth:`gpsvwo.pipeline.Estimator.run` streams a data set through the estimator's own
streaming path (``start`` / ``feed`` / ``finish``) and hands every measurement read and
every estimate published to a :class:`RunRecorder`; :func:`report_run` then turns what it
kept into the run's :class:`Result` and its files (``trajectory.tum`` as the run goes,
``extrinsic.csv``, ``metrics.json``, ``diagnostics.json``; docs/data_formats.md).
:func:`read_result` reads such a folder back.
"""

from __future__ import annotations

import json
import logging
import math
import time
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, TextIO

import numpy as np

from gpsvwo.datasets.base import SENSOR_NAMES
from gpsvwo.errors import DatasetError, GpsvwoError
from gpsvwo.outputs import RUN_OUTPUTS_REQUIRED, plain
from gpsvwo.run_config import Config, TrackerKind
from gpsvwo.types import (
    Estimate,
    GpsFix,
    GpsSource,
    Image,
    Measurement,
    Trajectory,
    WheelAngles,
    WheelTicks,
    WheelTwist,
)

__all__ = ["ExtrinsicHistory", "Result", "RunRecorder", "read_result", "report_run"]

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


class RunRecorder:
    """What a batch run keeps while the estimator streams: the data's span per sensor, the
    poses in E (written to ``trajectory.tum`` as they come), the statuses.

    Poses published in V before the GPS alignment are held and written in E, through the
    back-end's extrinsic, once the first pose in E arrives.

    Args:
        out_dir: the run folder, or None to write nothing.
        flush_every_s: wall time between flushes of ``trajectory.tum``, s.
        max_seconds: stop after this many seconds of data (``run.max_seconds``), or None.
        current_T_E_V: the back-end's current extrinsic ``T_E_V`` (4, 4), or None.
    """

    def __init__(self, out_dir: Path | None, flush_every_s: float, max_seconds: float | None,
                 current_T_E_V: Callable[[], F64 | None]) -> None:
        self.writer = _OutputWriter(out_dir, flush_every_s) if out_dir is not None else None
        self.poses: list[tuple[int, F64]] = []          # (stamp, T_E_O) once in E
        self.pending_V: list[tuple[int, F64]] = []      # (stamp, T_V_O) before the alignment
        self.status_counts: dict[str, int] = {}
        self.estimates = 0
        self.first_keyframe_ns: int | None = None      # V = O there
        self.spans: dict[str, list[int]] = {}           # sensor -> [first, last] stamp read
        self.t_first: int | None = None
        self.t_last: int | None = None
        self.seen = 0
        self._max_ns = None if max_seconds is None else int(max_seconds * 1e9)
        self._T_E_V = current_T_E_V

    def measurement(self, m: Measurement) -> bool:
        """Note one measurement read from the data set; False once it is past
        ``max_seconds`` (the run stops there)."""
        self.seen += 1
        if self.t_first is None:
            self.t_first = m.stamp_ns
        if self._max_ns is not None and m.stamp_ns - self.t_first > self._max_ns:
            return False
        self.t_last = m.stamp_ns
        kind = _SENSOR_OF.get(type(m), "camera")
        span = self.spans.get(kind)
        if span is None:
            self.spans[kind] = [m.stamp_ns, m.stamp_ns]
        else:
            span[1] = m.stamp_ns
        return True

    def estimate(self, est: Estimate) -> None:
        """Keep one published estimate (an ``on_estimate`` sink of the estimator)."""
        self.estimates += 1
        if self.first_keyframe_ns is None:
            self.first_keyframe_ns = est.stamp_ns
        self.status_counts[est.status.value] = self.status_counts.get(est.status.value, 0) + 1
        if est.frame == "V":
            self.pending_V.append((est.stamp_ns, est.T_E_O))
            return
        if self.pending_V:
            T_E_V = self._T_E_V()
            if T_E_V is not None:
                for s, T_V_O in self.pending_V:
                    self._pose(s, T_E_V @ T_V_O)
            self.pending_V.clear()
        self._pose(est.stamp_ns, est.T_E_O)

    def _pose(self, stamp_ns: int, T_E_O: F64) -> None:
        self.poses.append((stamp_ns, T_E_O))
        if self.writer is not None:
            self.writer.pose(stamp_ns, T_E_O)

    def maybe_flush(self) -> None:
        """Flush ``trajectory.tum`` when ``flush_every_s`` has passed."""
        if self.writer is not None:
            self.writer.maybe_flush()

    def close(self, complete: bool) -> None:
        """Write what is pending; ``complete``: the run finished (the file then exists even
        without a pose)."""
        if self.writer is not None:
            self.writer.close(complete=complete)

    @property
    def duration_s(self) -> float:
        """Seconds of data processed."""
        if self.t_first is None or self.t_last is None:
            return 0.0
        return (self.t_last - self.t_first) * 1e-9


def report_run(config: Config, dataset: Any, rec: RunRecorder, *, runtime_s: float,
               frame_ms: list[float], diag: dict[str, Any], ext: ExtrinsicHistory,
               gt_E: Trajectory | None, origin: Any, tracker_kind: TrackerKind,
               true_extrinsic: tuple[F64, F64] | None, out_dir: Path | None) -> Result:
    """The :class:`Result` of a finished batch run, and its files in ``out_dir``.

    Args:
        config: the run's root configuration.
        dataset: the data set it ran on.
        rec: what the run recorded.
        runtime_s: wall time of the run, s.
        frame_ms: processing time of each camera frame (every keyframe without a camera), ms.
        diag: the run's diagnostics (written to ``diagnostics.json``).
        ext: the back-end's extrinsic history.
        gt_E: the ground truth in E, or None.
        origin: the origin of E.
        tracker_kind: the tracker the run used.
        true_extrinsic: the true ``(R_E_V, p_E_V)`` at the first keyframe, or None.
        out_dir: where to write ``extrinsic.csv``, ``metrics.json``, ``diagnostics.json``.
    """
    if rec.pending_V:
        log.warning("GPS alignment never happened: %d poses stayed in V and are not "
                    "written in E", len(rec.pending_V))
    traj = _trajectory(rec.poses)
    duration_s = rec.duration_s
    metrics = run_metrics(config, dataset, traj, ext, gt_E, origin, duration_s, runtime_s,
                          frame_ms, diag, true_extrinsic)
    source_of = getattr(dataset, "source_of", lambda _sensor: None)
    in_use = {"wheel", "gps"} | ({"camera"} if tracker_kind is not TrackerKind.NONE
                                 else set())
    coverage = sensor_coverage({k: (v[0], v[1]) for k, v in rec.spans.items()}, rec.t_first,
                               traj.stamps_ns, in_use=in_use,
                               ground_truth_ns=None if gt_E is None or not len(gt_E) else
                               (int(gt_E.stamps_ns[0]), int(gt_E.stamps_ns[-1])),
                               sources={k: source_of(k) for k in SENSOR_NAMES})
    for w in coverage["warnings"]:
        log.warning("%s: %s", dataset.name, w)
    if metrics.get("ate_alignment_warning"):        # the fallback of a degenerate SE(3)
        coverage["warnings"].append(metrics["ate_alignment_warning"])
    metrics.update(coverage)
    metrics["assumptions"] = [a.to_dict() for a in assumptions(config, dataset, origin, gt_E,
                                                                diag)]
    if out_dir is not None:
        _write_extrinsic_csv(out_dir / "extrinsic.csv", ext)
        (out_dir / "metrics.json").write_text(json.dumps(plain(metrics), indent=2)
                                              + "\n", encoding="utf-8")
        (out_dir / "diagnostics.json").write_text(json.dumps(plain(diag), indent=2)
                                                  + "\n", encoding="utf-8")
    fm = np.asarray(frame_ms, dtype=np.float64)
    timings = {"runtime_s": runtime_s, "duration_s": duration_s,
               "realtime_factor": metrics["realtime_factor"], "frames": float(len(fm)),
               "ms_per_frame_mean": float(fm.mean()) if len(fm) else float("nan"),
               "ms_per_frame_median": metrics["ms_per_frame_median"],
               "ms_per_frame_p99": metrics["ms_per_frame_p99"]}
    return Result(traj, ext, metrics, diag, rec.estimates, timings)


def _T(R: F64, p: F64) -> F64:
    T = np.eye(4)
    T[:3, :3] = R
    T[:3, 3] = p
    return T


def _quat_wxyz(R: F64) -> F64:
    from gpsvwo.geometry import quat_from_rot

    return np.asarray(quat_from_rot(R), dtype=np.float64)


def assumptions(config: Config, dataset: Any, origin: Any, gt_E: Trajectory | None,
                diag: dict[str, Any]) -> list[Any]:
    """The calibration values this run took and where from: the reader's (files, the
    lever arm) and the run's own (origin of E, UTM zone, GPS noise, time offsets)."""
    from gpsvwo.config import DatasetConfig
    from gpsvwo.datasets.base import FROM_CONFIG, FROM_DEFAULT, Assumption

    out = list(getattr(dataset, "assumptions", []))
    dcfg = config.dataset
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
    sec = config.backend_options
    n_cfg = int(diag.get("backend", {}).get("gps_covariance_from_config", 0))
    if sec.gps.covariance == "config" or n_cfg:
        sigma = [float(x) for x in sec.gps.sigma_m]
        default = tuple(sigma) == tuple(type(sec.gps)().sigma_m)
        why = ("for every fix (gps.covariance: config)"
               if sec.gps.covariance == "config" else
               f"for the {n_cfg} fixes whose receiver reported no usable covariance")
        out.append(Assumption("GPS noise sigma (east, north, up)", sigma, "m",
                              FROM_DEFAULT if default else FROM_CONFIG,
                              "gps.sigma_m", why))
    out.append(Assumption("time offsets between the sensors", 0.0, "s", FROM_DEFAULT, None,
                          "every stamp is taken as one clock"))
    return out


def run_metrics(config: Config, dataset: Any, traj: Trajectory, ext: ExtrinsicHistory,
                gt_E: Trajectory | None, origin: Any, duration_s: float, runtime_s: float,
                frame_ms: list[float], diag: dict[str, Any],
                true_extrinsic: tuple[F64, F64] | None) -> dict[str, Any]:
    b = diag.get("backend", {})
    cfg = config
    variant = cfg.variant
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
        if len(ext.stamps_ns) and true_extrinsic is not None:
            from gpsvwo.geometry import ypr_from_rot

            yaw_true = ypr_from_rot(true_extrinsic[0])[0]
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


def sensor_coverage(spans_ns: Mapping[str, tuple[int, int]], t0_ns: int | None,
                    trajectory_ns: np.ndarray, *, in_use: set[str],
                    ground_truth_ns: tuple[int, int] | None = None,
                    sources: Mapping[str, str | None] | None = None) -> dict[str, Any]:
    """What each sensor covered and which ones start late or end early (the keys it returns
    go into metrics.json).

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
