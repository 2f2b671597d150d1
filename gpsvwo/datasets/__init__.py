"""Data-set readers: KAIST-format folders, ROS1 bags and ROS2 bag folders.

:func:`open_dataset` picks the reader from the path. Readers are imported lazily, so that
``import gpsvwo.datasets`` pulls in neither rosbags nor OpenCV.
"""

from __future__ import annotations

from pathlib import Path

from gpsvwo.config import DatasetConfig
from gpsvwo.datasets.base import SENSOR_NAMES, Dataset, SensorInfo, SkipLog
from gpsvwo.errors import DatasetError

__all__ = ["SENSOR_NAMES", "Dataset", "SensorInfo", "SkipLog", "open_dataset"]


def open_dataset(path: str | Path, config: DatasetConfig | None = None,
                 *, strict: bool | None = None) -> Dataset:
    """Open a data set, choosing the reader from what ``path`` is.

    Args:
        path: a KAIST-format folder (with ``sensor_data/`` or ``calibration/``), a ROS1
            ``.bag`` file, or a ROS2 bag folder (``metadata.yaml`` plus ``.db3``/``.mcap``).
        config: reader options (lever arm, topics, strictness); defaults when ``None``.
        strict: overrides ``config.strict`` when given.

    Raises:
        DatasetError: the path does not exist or is none of the supported formats.
    """
    cfg = config or DatasetConfig()
    strict_mode = cfg.strict if strict is None else strict
    p = Path(path)
    if not p.exists():
        raise DatasetError(f"{p}: no such file or folder")
    from gpsvwo.datasets.kaist import KaistDataset, is_kaist_folder
    from gpsvwo.datasets.rosbag import RosbagDataset, is_rosbag

    lever = {} if cfg.gps_lever_arm_m is None else {"gps_lever_arm_m": cfg.gps_lever_arm_m}
    if p.is_dir() and is_kaist_folder(p):
        return KaistDataset(p, strict=strict_mode, **lever)
    if is_rosbag(p):
        return RosbagDataset(p, config=cfg.rosbag, strict=strict_mode, **lever)
    raise DatasetError(
        f"{p}: not a data set gpsvwo can read; expected a KAIST-format folder (with "
        "sensor_data/ and calibration/), a ROS1 .bag file, or a ROS2 bag folder (with "
        "metadata.yaml)")
