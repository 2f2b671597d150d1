"""A small typed client of the public API; tests/test_api.py runs ``mypy --strict`` on it.

It is never executed: it only has to type-check, so that a planner written against
``gpsvwo`` gets useful types (no ``Any`` leaking out of the documented surface).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
from numpy.typing import NDArray

import gpsvwo
from gpsvwo import (
    Config,
    Dataset,
    Estimate,
    EstimateStatus,
    Estimator,
    GpsvwoError,
    Measurement,
    Result,
    load_config,
    open_dataset,
    read_result,
)


def position(e: Estimate) -> NDArray[np.float64]:
    return e.p_E_O


def yaw_deg(e: Estimate) -> float:
    return float(np.degrees(e.yaw_E_V_rad))


def is_usable(e: Estimate) -> bool:
    return e.status in (EstimateStatus.GPS_ALIGNED, EstimateStatus.DEGRADED)


def batch(path: Path) -> float:
    cfg: Config = load_config({"backend": "smoother", "variant": "gps-vwo"})
    ds: Dataset = open_dataset(path, cfg.dataset)
    result: Result = Estimator(cfg).run(ds, out_dir=path / "out")
    again: Result = read_result(path / "out")
    assert len(again.trajectory) == len(result.trajectory)
    rmse = result.metrics.get("ate_rmse_m")
    return float(rmse) if isinstance(rmse, float) else float("nan")


def stream(path: Path) -> list[Estimate]:
    seen: list[Estimate] = []
    est = Estimator(load_config(None), on_estimate=seen.append)
    ds = open_dataset(path)
    est.start(ds)
    for m in est.measurements(ds):
        item: Measurement = m
        out: Estimate | None = est.feed(item)
        if out is not None:
            _ = out.T_E_O @ np.eye(4)
    est.finish()
    status: EstimateStatus = est.status()
    latest: Estimate | None = est.latest()
    late: int = est.diagnostics()["reorder"]["late_dropped"]
    print(status, latest, late, gpsvwo.__version__)
    return seen


def guarded(path: Path) -> str:
    try:
        batch(path)
    except GpsvwoError as e:
        return str(e)
    return "ok"
