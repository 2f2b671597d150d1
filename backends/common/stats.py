"""Summary statistics of the back-ends' timings, for their diagnostics."""

from __future__ import annotations

import numpy as np

__all__ = ["ms_stats"]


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
