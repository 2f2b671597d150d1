"""The KAIST Complex Urban folder layout: where each file lives, shared by reader and writer.

The format itself is described in docs/kaist_format.md; :mod:`gpsvwo.datasets.kaist` reads
it and :mod:`gpsvwo.datasets.kaist_writer` writes it.
"""

from __future__ import annotations

import os
from pathlib import Path

#: Paths relative to the sequence folder.
SENSOR_DATA_DIR = "sensor_data"
CALIBRATION_DIR = "calibration"
DATA_STAMP_CSV = "sensor_data/data_stamp.csv"
ENCODER_CSV = "sensor_data/encoder.csv"
GPS_CSV = "sensor_data/gps.csv"
VRS_GPS_CSV = "sensor_data/vrs_gps.csv"
STEREO_STAMP_CSV = "sensor_data/stereo_stamp.csv"
STEREO_LEFT_DIR = "image/stereo_left"
GLOBAL_POSE_CSV = "global_pose.csv"
ENCODER_PARAMETER_TXT = "calibration/EncoderParameter.txt"
VEHICLE2STEREO_TXT = "calibration/Vehicle2Stereo.txt"
LEFT_YAML = "calibration/left.yaml"
#: Written first by ``gpsvwo simulate`` into the folder it fills and removed last: a folder
#: holding it is an interrupted simulation, which the reader refuses.
INCOMPLETE_SIMULATION_MARKER = "SIMULATION_INCOMPLETE"
#: The GPS lever arm ``p_O_G`` of the KAIST car, m: the default of KAIST-format folders,
#: which hold no file for it (``dataset.gps_lever_arm_m`` overrides it).
KAIST_GPS_LEVER_ARM_M: tuple[float, float, float] = (-0.32, 0.0, 1.75)
#: The feature side file of a simulated drive without images (``gpsvwo simulate``).
SIMULATED_FEATURES_CSV = "simulation/features.csv"

#: Column counts of ``vrs_gps.csv`` (some sequences have the 17-column form).
VRS_COLUMNS_FULL = 18
VRS_COLUMNS_SHORT = 17  # lacks the last column, altitude_orthometric


def is_kaist_folder(path: str | os.PathLike[str]) -> bool:
    """Whether ``path`` looks like a KAIST sequence folder (cheap: only checks names).

    True for a directory holding ``sensor_data/``, ``image/stereo_left/``, ``global_pose.csv``
    or a ``calibration/`` folder with ``EncoderParameter.txt`` or ``Vehicle2Stereo.txt``.
    """
    p = Path(path)
    if not p.is_dir():
        return False
    return (
        (p / SENSOR_DATA_DIR).is_dir()
        or (p / STEREO_LEFT_DIR).is_dir()
        or (p / GLOBAL_POSE_CSV).is_file()
        or (p / ENCODER_PARAMETER_TXT).is_file()
        or (p / VEHICLE2STEREO_TXT).is_file()
    )

