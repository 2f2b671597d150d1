"""What a data set holds: sensor counts, rates, spans, distances, calibration and skips.

This is the library behind ``gpsvwo info``; it makes one streaming pass over the data (images
are never decoded).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from gpsvwo.datasets.base import Dataset, SensorInfo
from gpsvwo.types import (
    Calibration,
    GpsFix,
    Measurement,
    Trajectory,
    WheelAngles,
    WheelTicks,
    WheelTwist,
    measurement_kind,
)


@dataclass
class DatasetSummary:
    """The facts ``gpsvwo info`` prints.

    Attributes:
        name: data-set name.
        path: where it lives.
        format: reader format name.
        sensors: sensor name -> counts and span (``wheel``, ``gps``, ``vrs_gps``, ``camera``,
            ``ground_truth``).
        distances_m: ``gps`` (horizontal length of the decimated GPS track), ``vrs_gps``,
            ``ground_truth`` and ``wheel`` (from ticks or twist) path lengths, m.
        calibration: plain-data calibration values.
        skipped: reason -> count of skipped records.
        warnings: data-set level warnings (e.g. a missing optional sensor).
    """

    name: str
    path: str
    format: str
    sensors: dict[str, SensorInfo] = field(default_factory=dict)
    distances_m: dict[str, float] = field(default_factory=dict)
    calibration: dict[str, Any] = field(default_factory=dict)
    skipped: dict[str, int] = field(default_factory=dict)
    warnings: list[str] = field(default_factory=list)

    def to_json_dict(self) -> dict[str, Any]:
        """The ``--json`` object: ``sensors``, ``calibration``, ``skipped`` and more."""
        return {
            "dataset": self.name,
            "path": self.path,
            "format": self.format,
            "sensors": {
                k: {"count": v.count, "rate_hz": round(v.rate_hz, 6), "t0_ns": v.t0_ns,
                    "t1_ns": v.t1_ns}
                for k, v in self.sensors.items()
            },
            "distances_m": {k: round(v, 3) for k, v in self.distances_m.items()},
            "calibration": self.calibration,
            "skipped": dict(self.skipped),
            "warnings": list(self.warnings),
        }

    def format_text(self) -> str:
        """A one-screen human-readable report."""
        lines = [f"dataset   {self.name}  ({self.format})", f"path      {self.path}", ""]
        lines.append(f"{'sensor':<13}{'count':>9}{'rate Hz':>10}{'span s':>10}   first stamp ns")
        for k, v in self.sensors.items():
            span = (v.t1_ns - v.t0_ns) * 1e-9
            lines.append(f"{k:<13}{v.count:>9}{v.rate_hz:>10.2f}{span:>10.1f}   {v.t0_ns}")
        if not self.sensors:
            lines.append("  (no sensor data)")
        if self.distances_m:
            lines.append("")
            lines.append("distance travelled")
            for k, d in self.distances_m.items():
                lines.append(f"  {k:<13}{d / 1000.0:>10.3f} km")
        lines.append("")
        lines.append("calibration")
        lines.extend(_format_calibration(self.calibration))
        lines.append("")
        if self.skipped:
            lines.append(f"skipped records ({sum(self.skipped.values())})")
            for reason, n in self.skipped.items():
                lines.append(f"  {n:>7}  {reason}")
        else:
            lines.append("skipped records: none")
        for w in self.warnings:
            lines.append(f"warning: {w}")
        return "\n".join(lines)


def _fmt_val(v: Any) -> str:
    if isinstance(v, float):
        return f"{v:.9g}"
    if isinstance(v, list):
        return "[" + ", ".join(_fmt_val(x) for x in v) + "]"
    return str(v)


def _format_calibration(cal: dict[str, Any], indent: str = "  ") -> list[str]:
    out: list[str] = []
    if not cal:
        return [indent + "(none)"]
    for k, v in cal.items():
        if isinstance(v, dict):
            out.append(f"{indent}{k}:")
            out.extend(_format_calibration(v, indent + "  "))
        else:
            out.append(f"{indent}{k}: {_fmt_val(v)}")
    return out


def calibration_dict(cal: Calibration) -> dict[str, Any]:
    """Plain-data view of a :class:`Calibration` (lists, floats), for JSON and printing."""
    out: dict[str, Any] = {}
    if cal.encoder is not None:
        e = cal.encoder
        out["encoder"] = {"resolution": e.resolution, "left_diameter_m": e.left_diameter_m,
                          "right_diameter_m": e.right_diameter_m, "wheelbase_m": e.wheelbase_m}
    if cal.camera is not None:
        c = cal.camera
        out["camera"] = {"width": c.width, "height": c.height, "fx": c.fx, "fy": c.fy,
                         "cx": c.cx, "cy": c.cy, "distortion_model": c.distortion_model,
                         "distortion": [float(x) for x in c.distortion]}
    if cal.R_O_C is not None:
        out["R_O_C"] = [[float(x) for x in row] for row in cal.R_O_C]
    if cal.p_O_C is not None:
        out["p_O_C"] = [float(x) for x in cal.p_O_C]
    out["p_O_G"] = [float(x) for x in cal.p_O_G]
    return out


class _Span:
    __slots__ = ("count", "t0", "t1")

    def __init__(self) -> None:
        self.count = 0
        self.t0 = 0
        self.t1 = 0

    def add(self, t: int) -> None:
        if self.count == 0:
            self.t0 = t
        self.t1 = t
        self.count += 1

    def info(self) -> SensorInfo:
        return SensorInfo(self.count, self.t0, self.t1)


class _GpsDistance:
    """Horizontal length of a GPS track, in a local ENU frame at the first fix.

    Summing every fix-to-fix distance would mostly measure noise (a 5 Hz receiver with 1 m
    noise "travels" kilometres while parked), so the track is decimated first: a fix counts
    only once it is at least ``max(min_step_m, 3·σ_horizontal)`` from the last counted one,
    with σ from the fix's reported covariance when it has one.
    """

    def __init__(self, min_step_m: float = 5.0) -> None:
        self.frame: Any = None
        self.prev: np.ndarray | None = None
        self.total = 0.0
        self.min_step_m = min_step_m

    def add(self, fix: GpsFix) -> None:
        from gpsvwo.geodesy import GeodeticPoint, LocalFrame

        if self.frame is None:
            self.frame = LocalFrame(GeodeticPoint(fix.lat_deg, fix.lon_deg, fix.alt_m))
        p = np.asarray(self.frame.to_enu(fix.lat_deg, fix.lon_deg, fix.alt_m), dtype=float)[:2]
        if self.prev is None:
            self.prev = p
            return
        var = float(fix.covariance_enu[0, 0] + fix.covariance_enu[1, 1])
        step = max(self.min_step_m, 3.0 * math.sqrt(var)) if math.isfinite(var) and var > 0 \
            else self.min_step_m
        d = float(np.linalg.norm(p - self.prev))
        if d >= step:
            self.total += d
            self.prev = p


def _ground_truth_distance(gt: Trajectory, utm_zone: int, northern: bool) -> float:
    """Path length of the ground truth, m; UTM poses go through geodetic ENU first."""
    if len(gt) < 2:
        return 0.0
    if gt.parent.upper().startswith("UTM"):
        from gpsvwo.geodesy import GeodeticPoint, LocalFrame, utm_to_geodetic, utm_trajectory_to_enu

        lat0, lon0 = utm_to_geodetic(gt.p_A_B[0, 0], gt.p_A_B[0, 1], utm_zone, northern)
        frame = LocalFrame(GeodeticPoint(float(lat0), float(lon0), float(gt.p_A_B[0, 2])))
        gt = utm_trajectory_to_enu(gt, frame, utm_zone, northern)
    return gt.path_length_m()


def summarize(dataset: Dataset, *, utm_zone: int = 52, utm_northern: bool = True,
              progress: Callable[[Measurement], None] | None = None) -> DatasetSummary:
    """Make one streaming pass over ``dataset`` and collect what ``gpsvwo info`` shows.

    Args:
        dataset: an opened data set.
        utm_zone: zone of UTM ground truth.
        utm_northern: hemisphere of UTM ground truth.
        progress: called once per measurement (e.g. to tick a progress bar).
    """
    spans: dict[str, _Span] = {}
    gps_dist = {"gps": _GpsDistance(), "vrs_gps": _GpsDistance()}
    cal = dataset.calibration
    wheel_dist = 0.0
    prev_ticks: WheelTicks | None = None
    prev_twist: WheelTwist | None = None
    prev_angles: WheelAngles | None = None
    for m in dataset.stream():
        kind = measurement_kind(m)
        spans.setdefault(kind, _Span()).add(m.stamp_ns)
        if isinstance(m, GpsFix):
            gps_dist[kind].add(m)
        elif isinstance(m, WheelTicks):
            if prev_ticks is not None and cal.encoder is not None:
                e = cal.encoder
                dl = (m.left_ticks - prev_ticks.left_ticks) * math.pi * e.left_diameter_m
                dr = (m.right_ticks - prev_ticks.right_ticks) * math.pi * e.right_diameter_m
                if dl >= 0 and dr >= 0:
                    wheel_dist += 0.5 * (dl + dr) / e.resolution
            prev_ticks = m
        elif isinstance(m, WheelTwist):
            if prev_twist is not None:
                wheel_dist += abs(prev_twist.v_mps) * (m.stamp_ns - prev_twist.stamp_ns) * 1e-9
            prev_twist = m
        elif isinstance(m, WheelAngles):
            if prev_angles is not None and cal.encoder is not None:
                e = cal.encoder
                dl = (m.left_rad - prev_angles.left_rad) / (2 * math.pi) * math.pi \
                    * e.left_diameter_m
                dr = (m.right_rad - prev_angles.right_rad) / (2 * math.pi) * math.pi \
                    * e.right_diameter_m
                wheel_dist += abs(0.5 * (dl + dr))
            prev_angles = m
        if progress is not None:
            progress(m)
    order = ["wheel", "gps", "vrs_gps", "camera"]
    sensors = {k: spans[k].info() for k in order if k in spans}
    distances: dict[str, float] = {}
    if "wheel" in sensors and (cal.encoder is not None or prev_twist is not None):
        distances["wheel"] = wheel_dist
    for k in ("gps", "vrs_gps"):
        if k in sensors:
            distances[k] = gps_dist[k].total
    gt = dataset.ground_truth()
    if gt is not None and len(gt) > 0:
        sensors["ground_truth"] = SensorInfo(len(gt), int(gt.stamps_ns[0]), int(gt.stamps_ns[-1]))
        distances["ground_truth"] = _ground_truth_distance(gt, utm_zone, utm_northern)
    return DatasetSummary(
        name=dataset.name, path=str(dataset.path), format=dataset.format_name,
        sensors=sensors, distances_m=distances, calibration=calibration_dict(cal),
        skipped=dataset.skips.as_dict(), warnings=list(dataset.warnings))
