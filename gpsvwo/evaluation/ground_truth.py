"""Ground truth in E: a data set's poses (KAIST ``global_pose.csv`` is UTM) or a TUM file.

E is the East-North-Up frame whose origin is the data set's first GPS fix, unless the
configuration names another origin (docs/conventions.md). The estimators report ``T_E_O``
in that frame, so the ground truth is converted into it before any comparison.
"""

from __future__ import annotations

import os
from collections.abc import Iterable
from pathlib import Path

from gpsvwo.config import DatasetConfig
from gpsvwo.datasets.base import Dataset, SkipLog
from gpsvwo.errors import DatasetError
from gpsvwo.geodesy import GeodeticPoint, LocalFrame, utm_trajectory_to_enu
from gpsvwo.types import GpsFix, Trajectory

PathLike = str | os.PathLike[str]

__all__ = ["DATASET_SUFFIXES", "first_gps_fix", "ground_truth_in_E", "load_reference"]

#: File suffixes that :func:`load_reference` hands to the data-set readers, not the TUM reader.
DATASET_SUFFIXES: frozenset[str] = frozenset({".bag", ".db3", ".mcap"})


def first_gps_fix(dataset: Dataset, sensor: str = "gps") -> GpsFix | None:
    """The first valid fix of ``sensor`` (``"gps"`` or ``"vrs_gps"``) in the stream, or None."""
    for m in dataset.stream(sensors={sensor}):
        if isinstance(m, GpsFix):
            return m
    return None


def _frame(origin: GeodeticPoint | LocalFrame | Iterable[float]) -> LocalFrame:
    if isinstance(origin, LocalFrame):
        return origin
    if isinstance(origin, GeodeticPoint):
        return LocalFrame(origin)
    vals = [float(v) for v in origin]
    if len(vals) != 3:
        raise DatasetError(f"origin must be (lat_deg, lon_deg, alt_m), got {vals}")
    return LocalFrame(GeodeticPoint(*vals))


def ground_truth_in_E(dataset: Dataset,
                      origin: GeodeticPoint | LocalFrame | Iterable[float] | None = None,
                      utm_zone: int = 52, *, utm_northern: bool = True,
                      gps_sensor: str = "gps") -> Trajectory:
    """The data set's ground truth ``T_E_O``.

    UTM ground truth (KAIST ``global_pose.csv``, parent ``"UTM"``) is converted with
    :func:`gpsvwo.geodesy.utm_trajectory_to_enu`; ground truth already in ``"E"`` is
    returned as it is.

    Args:
        dataset: an opened data set.
        origin: origin of E: a :class:`GeodeticPoint`, a :class:`LocalFrame` or
            ``(lat_deg, lon_deg, alt_m)``; None = the first fix of ``gps_sensor`` in
            ``dataset.stream``.
        utm_zone: UTM zone of the ground truth (KAIST: 52).
        utm_northern: hemisphere of the UTM grid.
        gps_sensor: which receiver's first fix defines E when ``origin`` is None.

    Returns:
        (N,) poses with parent ``"E"``.

    Raises:
        DatasetError: no ground truth, an unknown parent frame, or no GPS fix to anchor E
            (pass ``origin``).
    """
    gt = dataset.ground_truth()
    if gt is None or len(gt) == 0:
        raise DatasetError(f"{dataset.path}: the data set has no ground truth")
    if gt.parent == "E":
        return gt
    if not gt.parent.upper().startswith("UTM"):
        raise DatasetError(f"{dataset.path}: ground truth in frame {gt.parent!r}; expected "
                           "'UTM' or 'E'")
    if origin is None:
        fix = first_gps_fix(dataset, gps_sensor)
        if fix is None:
            raise DatasetError(
                f"{dataset.path}: no {gps_sensor} fix to anchor E (its origin is the first "
                "GPS fix); set dataset.origin_lat_lon_alt in the config")
        frame = LocalFrame(GeodeticPoint(fix.lat_deg, fix.lon_deg, fix.alt_m))
    else:
        frame = _frame(origin)
    return utm_trajectory_to_enu(gt, frame, zone=utm_zone, northern=utm_northern)


def load_reference(path: PathLike, *, config: DatasetConfig | None = None, strict: bool = False,
                   skips: SkipLog | None = None) -> tuple[Trajectory, str]:
    """Read a reference trajectory in E from a TUM file or from any data set.

    A folder, or a file ending in ``.bag``/``.db3``/``.mcap``, is opened with
    :func:`gpsvwo.datasets.open_dataset` and its ground truth converted to E
    (:func:`ground_truth_in_E`, with the zone, hemisphere and origin of ``config``). Any
    other file is read as TUM (:func:`gpsvwo.evaluation.trajectory_io.read_tum`), taken to be
    in E already.

    Args:
        path: TUM file or data-set path.
        config: a :class:`gpsvwo.config.DatasetConfig` (defaults when None).
        strict: stop at the first malformed record.
        skips: where to count skipped TUM lines (data sets count their own).

    Returns:
        ``(trajectory, description)``, the description saying where it came from.

    Raises:
        DatasetError: unreadable path, no ground truth, no GPS fix for E's origin.
    """
    cfg = config if config is not None else DatasetConfig()
    p = Path(path)
    if not p.exists():
        raise DatasetError(f"{p}: no such file or folder")
    if p.is_dir() or p.suffix.lower() in DATASET_SUFFIXES:
        from gpsvwo.datasets import open_dataset

        ds = open_dataset(p, cfg, strict=strict)
        gt = ground_truth_in_E(ds, cfg.origin_lat_lon_alt, cfg.utm_zone,
                               utm_northern=cfg.utm_northern)
        if skips is not None:
            for reason, n in ds.skips.as_dict().items():
                skips.counts[reason] += n
        return gt, f"{ds.name} ({ds.format_name} ground truth, in E)"
    from gpsvwo.evaluation.trajectory_io import read_tum

    return read_tum(p, strict=strict, skips=skips), f"{p.name} (TUM)"
