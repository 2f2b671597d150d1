"""What both back-ends report alike: the extrinsic at a keyframe, the GPS counters and the
timing summaries of their diagnostics."""

from __future__ import annotations

from collections import Counter
from dataclasses import dataclass
from typing import Any

import numpy as np

__all__ = ["ExtrinsicSample", "gps_counters", "ms_stats", "warning_counters"]


@dataclass(frozen=True)
class ExtrinsicSample:
    """The extrinsic ``R_E_V`` at one keyframe (angles of eq. 7; sigma NaN when not estimated).

    Attributes:
        stamp_ns: keyframe stamp, ns.
        yaw_rad: yaw, rad.
        pitch_rad: pitch, rad.
        roll_rad: roll, rad.
        yaw_sigma_rad: 1-sigma of the yaw, rad.
        pitch_sigma_rad: 1-sigma of the pitch, rad (NaN: held fixed).
        roll_sigma_rad: 1-sigma of the roll, rad (NaN: held fixed).
    """

    stamp_ns: int
    yaw_rad: float
    pitch_rad: float
    roll_rad: float
    yaw_sigma_rad: float
    pitch_sigma_rad: float
    roll_sigma_rad: float


def gps_counters(c: Counter[str]) -> dict[str, int]:
    """The GPS counters of the diagnostics, from a back-end's counter (the names the
    shared policy's skips count under)."""
    return {
        "gps_fixes": c["gps_fixes"],
        "gps_used": c["gps_used"],
        "gps_rejected": c["gps_rejected"],
        "gps_used_for_init": c["gps_init"],
        "gps_ungated": c["gps_ungated"],
        "gps_not_fused": c["gps_not_fused"],
        "gps_before_first_keyframe": c["gps_before_first_keyframe"],
        "gps_unplaceable": c["gps_unplaceable"],
        "gps_covariance_from_config": c["gps_cov_config"],
    }


def warning_counters(c: Counter[str]) -> dict[str, Any]:
    """The diagnostics' ``warnings``: the counters of unusual input that are not zero."""
    keys = ("wheel_gap", "keyframe_out_of_order", "alignment_failed", "alignment_deferred")
    return {k: c[k] for k in keys if c[k]}


def ms_stats(v: list[float]) -> dict[str, float]:
    """Count, mean, median and 99th percentile of ``v`` (milliseconds; NaN when empty)."""
    if not v:
        return {"n": 0, "mean": float("nan"), "median": float("nan"), "p99": float("nan")}
    a = np.asarray(v)
    return {
        "n": int(a.size),
        "mean": float(a.mean()),
        "median": float(np.median(a)),
        "p99": float(np.percentile(a, 99)),
    }
