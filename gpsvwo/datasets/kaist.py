"""Reader for KAIST Complex Urban sequences (layout and semantics: docs/kaist_format.md).

A sequence folder holds ``sensor_data/*.csv`` (no header rows, int64 ns stamps), raw Bayer
PNGs in ``image/stereo_left/<ns>.png``, the calibration folder and ``global_pose.csv``.
:class:`KaistDataset` streams wheel ticks, GPS / VRS fixes and lazily decoded images as one
time-ordered stream; every malformed record is skipped and counted (or raises in strict
mode) with its file and 1-based line.

Decisions the rest of the project relies on:

* **Merge order.** With ``sensor_data/data_stamp.csv`` the stream follows its rows (the
  order the data set's own player replays). Rows of sensors that are not read (``imu``,
  ``fog``, ``velodyne_left`` ...) or not selected are ignored. A row whose record is missing
  counts as ``"data_stamp: no matching record"``; a record no row lists counts as
  ``"<sensor>: record not in data_stamp"`` and is dropped. A record that was already
  rejected as a bad row silently consumes its data_stamp row (one bad line, one skip). A
  sensor that data_stamp.csv never mentions is merged in by stamp (with a warning). Without
  data_stamp.csv the sensors are merged by stamp; equal stamps come in the fixed order
  wheel, gps, vrs_gps, camera (motion first).
* **Encoder resets.** Yielded :class:`WheelTicks` never decrease. A row whose count is
  below the last accepted one (either wheel) is skipped as ``"encoder: counter decreased
  (reset or wrap)"``. If the next row climbs back to the last accepted count the drop was a
  glitch and reading goes on unchanged. If it instead keeps growing from the dropped value,
  the drop was a reset (or wrap): every later count is re-based by the offset
  ``last_accepted - dropped`` so the cumulative counts stay continuous. A reset therefore
  costs one skipped row (counted once) and the motion of that one interval; the front-end
  never sees a negative delta.
* **Repeated passes.** ``stream()`` may be called any number of times, with any sensor
  selection; each bad record is counted once per dataset object (keyed by reason, file and
  line), so :attr:`skips` holds the union over all passes. Strict mode raises every time.
"""

from __future__ import annotations

import heapq
import os
from collections.abc import Iterable, Iterator
from pathlib import Path
from typing import Any

import numpy as np

from gpsvwo.datasets import kaist_layout as layout
from gpsvwo.datasets import kaist_records as records
from gpsvwo.datasets.base import FROM_CONFIG, FROM_DEFAULT, SENSOR_NAMES, Assumption, Dataset
from gpsvwo.datasets.kaist_files import (
    decode_kaist_png,
    png_is_complete,
    read_camera_yaml,
    read_encoder_parameter,
    read_png_header,
    read_vehicle2stereo,
    rotmat_to_quat_wxyz,
)
from gpsvwo.datasets.kaist_layout import is_kaist_folder
from gpsvwo.datasets.kaist_records import FieldError, Stamped, parse_stamp
from gpsvwo.errors import CalibrationError, ConfigError, DatasetError
from gpsvwo.types import (
    Calibration,
    CameraCalibration,
    EncoderCalibration,
    FloatArray,
    Measurement,
    Trajectory,
)

#: The reader, and the file parsers (defined in :mod:`gpsvwo.datasets.kaist_files`).
__all__ = [
    "DATA_STAMP_SENSORS", "SENSOR_TO_DATA_STAMP", "STREAM_SENSORS",
    "KaistDataset", "decode_kaist_png", "is_kaist_folder", "png_is_complete", "read_camera_yaml",
    "read_encoder_parameter", "read_png_header", "read_vehicle2stereo", "rotmat_to_quat_wxyz",
]

#: data_stamp.csv sensor name -> our sensor name (other data_stamp names are ignored).
DATA_STAMP_SENSORS: dict[str, str] = {
    "encoder": "wheel",
    "gps": "gps",
    "vrs": "vrs_gps",
    "stereo": "camera",
}
#: our sensor name -> data_stamp.csv sensor name.
SENSOR_TO_DATA_STAMP: dict[str, str] = {v: k for k, v in DATA_STAMP_SENSORS.items()}

#: Streamed sensors in tie-break order (equal stamps: motion first).
STREAM_SENSORS: tuple[str, ...] = ("wheel", "gps", "vrs_gps", "camera")

#: Prefix of the skip reasons of each sensor.
_PREFIX = {"wheel": "encoder", "gps": "gps", "vrs_gps": "vrs_gps", "camera": "camera"}

#: One row of a sensor file: its measurement, or None when the row was rejected.
_Record = Stamped[Measurement | None]


# --------------------------------------------------------------------------- the reader
class KaistDataset(Dataset):
    """One KAIST Complex Urban sequence folder (real, or simulated in the same layout).

    Sensors: ``wheel`` (``sensor_data/encoder.csv``, :class:`WheelTicks`), ``gps``
    (``gps.csv``, :class:`GpsFix` source GPS, ENU covariance as in ``NavSatFix``),
    ``vrs_gps`` (``vrs_gps.csv``, 17 or 18 columns, :class:`GpsFix` source VRS, status =
    ``fix_state``, covariance ``diag(lon_std², lat_std², alt_std²)``), ``camera``
    (``image/stereo_left/<ns>.png`` listed by ``stereo_stamp.csv``, or by the folder's
    PNG names when that file is absent; :class:`Image` decoded lazily) and
    ``ground_truth`` (``global_pose.csv``). See the module docstring for merge order,
    encoder resets and skip counting.

    Skip reasons (``"<prefix>: <kind>"``, prefixes ``encoder``, ``gps``, ``vrs_gps``,
    ``camera``, ``global_pose``, ``data_stamp``): ``wrong column count``, ``bad stamp``,
    ``stamp not increasing``, ``non-numeric value``, ``non-finite value``,
    ``non-integer value``, ``value out of int64 range``, ``latitude/longitude out of
    range``, ``negative covariance diagonal`` (gps), ``negative standard deviation``
    (vrs_gps), ``counter decreased (reset or wrap)`` (encoder), ``image file missing``,
    ``unreadable image file``, ``not a PNG file``, ``not an 8-bit PNG``, ``image size
    differs from calibration``, ``file name is not a stamp`` (camera), ``not a rotation
    matrix`` (global_pose), ``record not in data_stamp``, and for data_stamp itself
    ``stamp decreased`` and ``no matching record``.

    Args:
        path: the sequence folder (the one holding ``sensor_data/``).
        strict: raise :class:`DataFormatError` at the first bad record instead of skipping.
        gps_lever_arm_m: GPS antenna ``p_O_G`` in the vehicle frame, m (not in the data set);
            None: the KAIST car's, :data:`~gpsvwo.datasets.kaist_layout.KAIST_GPS_LEVER_ARM_M`
            (recorded as a default in :attr:`assumptions`).

    Raises:
        DatasetError: not a KAIST folder, none of the sensor files is present, or the folder
            is an interrupted simulation (it holds
            :data:`~gpsvwo.datasets.kaist_layout.INCOMPLETE_SIMULATION_MARKER`).
        CalibrationError: a calibration file needed by a present sensor is missing or bad
            (EncoderParameter.txt for encoder.csv; left.yaml and Vehicle2Stereo.txt for
            images).
    """

    def __init__(self, path: str | os.PathLike[str], *, strict: bool = False,
                 gps_lever_arm_m: Iterable[float] | None = None) -> None:
        super().__init__(Path(path), strict=strict)
        root = self.path
        if not root.exists():
            raise DatasetError(f"{root}: no such folder")
        if (root / layout.INCOMPLETE_SIMULATION_MARKER).exists():
            raise DatasetError(
                f"{root}: incomplete simulation (interrupted?): "
                f"{layout.INCOMPLETE_SIMULATION_MARKER} is still there; run gpsvwo simulate "
                "again (with --force)")
        if not is_kaist_folder(root):
            raise DatasetError(
                f"{root}: not a KAIST-format folder (expected sensor_data/, calibration/, "
                f"image/stereo_left/ or global_pose.csv)")
        self._lever_from_config = gps_lever_arm_m is not None
        lever = np.asarray(tuple(layout.KAIST_GPS_LEVER_ARM_M if gps_lever_arm_m is None
                                 else gps_lever_arm_m), dtype=np.float64)
        if lever.shape != (3,) or not np.all(np.isfinite(lever)):
            raise ConfigError(f"dataset.gps_lever_arm_m: expected 3 finite values, got {lever}")

        self._seen: set[tuple[str, str | None, int | None]] = set()
        self._data_stamp_names: frozenset[str] | None = None
        self._ground_truth: Trajectory | None = None
        self._ground_truth_read = False
        self.data_stamp_path: Path | None = (
            root / layout.DATA_STAMP_CSV if (root / layout.DATA_STAMP_CSV).is_file() else None)
        self.stereo_stamp_path: Path | None = (
            root / layout.STEREO_STAMP_CSV if (root / layout.STEREO_STAMP_CSV).is_file()
            else None)
        #: sensor name -> the file (or folder) it is read from, for the sensors present.
        self.files: dict[str, Path] = {}

        for sensor, rel, what in (
                ("wheel", layout.ENCODER_CSV, "wheel encoders"),
                ("gps", layout.GPS_CSV, "consumer GPS"),
                ("vrs_gps", layout.VRS_GPS_CSV, "VRS/RTK GPS"),
                ("ground_truth", layout.GLOBAL_POSE_CSV, "ground truth")):
            if (root / rel).is_file():
                self.files[sensor] = root / rel
            else:
                self.warn(f"{rel} not found: {what} disabled")
        img_dir = root / layout.STEREO_LEFT_DIR
        #: a feature-level simulation: no images, its camera is the simulator's feature file
        #: (read by the simulated tracker), so "camera disabled" would be false
        self.feature_level_simulation = (root / layout.SIMULATED_FEATURES_CSV).is_file()
        if img_dir.is_dir() and (self.stereo_stamp_path is not None or _has_png(img_dir)):
            self.files["camera"] = img_dir
        elif self.feature_level_simulation:
            pass
        elif img_dir.is_dir():
            self.warn(f"{layout.STEREO_LEFT_DIR}/ holds no PNG and there is no "
                      f"{layout.STEREO_STAMP_CSV}: camera disabled")
        elif self.stereo_stamp_path is not None:
            self.warn(f"{layout.STEREO_STAMP_CSV} found but no {layout.STEREO_LEFT_DIR}/: "
                      "camera disabled")
        else:
            self.warn(f"{layout.STEREO_LEFT_DIR}/ not found: camera disabled")
        if not self.files:
            raise DatasetError(
                f"{root}: none of the KAIST sensor files is present ({layout.ENCODER_CSV}, "
                f"{layout.GPS_CSV}, {layout.VRS_GPS_CSV}, {layout.STEREO_LEFT_DIR}/, "
                f"{layout.GLOBAL_POSE_CSV})")
        self._calibration = self._read_calibration(lever)

    @classmethod
    def from_config(cls, path: str | os.PathLike[str], config: Any) -> KaistDataset:
        """Open ``path`` with the options of a :class:`gpsvwo.config.DatasetConfig`."""
        return cls(path, strict=config.strict, gps_lever_arm_m=config.gps_lever_arm_m)

    is_kaist_folder = staticmethod(is_kaist_folder)

    # ------------------------------------------------------------------ Dataset API
    @property
    def format_name(self) -> str:
        """Always ``"kaist"``."""
        return "kaist"

    @property
    def calibration(self) -> Calibration:
        """Encoder, camera, ``R_O_C``/``p_O_C`` (Vehicle2Stereo.txt) and ``p_O_G`` (config)."""
        return self._calibration

    def sensors(self) -> list[str]:
        """Present sensors in :data:`SENSOR_NAMES` order (ground truth included)."""
        return [s for s in SENSOR_NAMES if s in self.files]

    def stream(self, sensors: Iterable[str] | None = None) -> Iterator[Measurement]:
        """Yield every valid measurement in time order (see the module docstring).

        Args:
            sensors: restrict to these names (``wheel``, ``gps``, ``vrs_gps``, ``camera``;
                ``ground_truth`` is accepted and ignored: use :meth:`ground_truth`).
                Default: all present. A name that is absent here yields nothing.

        Raises:
            DatasetError: an unknown sensor name.
            DataFormatError: in strict mode, the first bad record.
        """
        wanted = self._select(sensors)
        return self._stream(wanted)

    def ground_truth(self) -> Trajectory | None:
        """``T_UTM_O`` poses from ``global_pose.csv`` (parent ``"UTM"``, child ``"O"``), or None.

        Rotations are projected onto SO(3) (SVD) before conversion to quaternions; rows
        whose 3x3 block is far from a rotation are skipped. The UTM zone is not in the file
        (KAIST: 52 north); it belongs to :class:`gpsvwo.config.DatasetConfig`. The result is
        cached.
        """
        if not self._ground_truth_read:
            self._ground_truth = self._read_ground_truth()
            self._ground_truth_read = True
        return self._ground_truth

    def source_of(self, sensor: str) -> str | None:
        """The file (or folder) ``sensor`` is read from, relative to the folder; for the
        camera of a feature-level simulation its feature file."""
        if sensor == "camera" and "camera" not in self.files and self.feature_level_simulation:
            return layout.SIMULATED_FEATURES_CSV
        if sensor == "camera" and self.stereo_stamp_path is not None and "camera" in self.files:
            return layout.STEREO_STAMP_CSV
        f = self.files.get(sensor)
        if f is None:
            return None
        rel = f.relative_to(self.path).as_posix()
        return rel + "/" if f.is_dir() else rel

    def duration_hint_s(self) -> float | None:
        """First to last stamp of ``data_stamp.csv`` (else of ``encoder.csv``), read from the
        two ends of the file only; None when neither is there or readable."""
        for path in (self.data_stamp_path, self.files.get("wheel")):
            if path is None:
                continue
            ends = _first_and_last_stamp(path)
            if ends is not None and ends[1] >= ends[0]:
                return (ends[1] - ends[0]) * 1e-9
        return None

    # ------------------------------------------------------------------ internals
    def _skip(self, reason: str, detail: str, file: str | None, line: int | None) -> None:
        key = (reason, file, line)
        if self.skips.strict or key not in self._seen:
            self._seen.add(key)
            self.skips.skip(reason, detail, file=file, line=line)

    def _select(self, sensors: Iterable[str] | None) -> tuple[str, ...]:
        if sensors is None:
            return tuple(s for s in STREAM_SENSORS if s in self.files)
        names = [sensors] if isinstance(sensors, str) else list(sensors)
        unknown = [s for s in names if s not in SENSOR_NAMES]
        if unknown:
            raise DatasetError(
                f"unknown sensor name(s) {unknown}; valid: {', '.join(SENSOR_NAMES)}")
        return tuple(s for s in STREAM_SENSORS if s in names and s in self.files)

    def _read_calibration(self, lever: FloatArray) -> Calibration:
        root = self.path
        encoder = None
        enc_path = root / layout.ENCODER_PARAMETER_TXT
        if "wheel" in self.files:
            if not enc_path.is_file():
                raise CalibrationError(
                    f"{enc_path}: not found (required by {layout.ENCODER_CSV})")
            encoder = read_encoder_parameter(enc_path)
        elif enc_path.is_file():
            try:
                encoder = read_encoder_parameter(enc_path)
            except CalibrationError as e:
                self.warn(f"ignoring the encoder calibration: {e}")
        camera = None
        R_O_C = p_O_C = None
        cam_path, ext_path = root / layout.LEFT_YAML, root / layout.VEHICLE2STEREO_TXT
        if "camera" in self.files:
            for p in (cam_path, ext_path):
                if not p.is_file():
                    raise CalibrationError(
                        f"{p}: not found (required by {layout.STEREO_LEFT_DIR}/)")
            camera = read_camera_yaml(cam_path)
            R_O_C, p_O_C = read_vehicle2stereo(ext_path)
        else:
            try:
                if cam_path.is_file():
                    camera = read_camera_yaml(cam_path)
                if ext_path.is_file():
                    R_O_C, p_O_C = read_vehicle2stereo(ext_path)
            except CalibrationError as e:
                self.warn(f"ignoring the camera calibration: {e}")
        self._record_assumptions(encoder, camera, R_O_C, p_O_C, lever)
        return Calibration(encoder=encoder, camera=camera, R_O_C=R_O_C, p_O_C=p_O_C,
                           p_O_G=lever)

    def _record_assumptions(self, encoder: EncoderCalibration | None,
                            camera: CameraCalibration | None, R_O_C: FloatArray | None,
                            p_O_C: FloatArray | None, lever: FloatArray) -> None:
        """Fill :attr:`assumptions`: the calibration files read, and the lever arm."""
        a = self.assumptions
        if encoder is not None:
            a.append(Assumption("wheel encoder (resolution, left/right diameter, wheel base)",
                                [encoder.resolution, encoder.left_diameter_m,
                                 encoder.right_diameter_m, encoder.wheelbase_m], "",
                                layout.ENCODER_PARAMETER_TXT))
        if camera is not None:
            a.append(Assumption("camera intrinsics (fx, fy, cx, cy)",
                                [camera.fx, camera.fy, camera.cx, camera.cy], "px",
                                layout.LEFT_YAML))
        if R_O_C is not None and p_O_C is not None:
            a.append(Assumption("camera position p_O_C", [float(x) for x in p_O_C], "m",
                                layout.VEHICLE2STEREO_TXT, note="with its rotation R_O_C"))
        if self._lever_from_config:
            a.append(Assumption("GPS lever arm p_O_G", [float(x) for x in lever], "m",
                                FROM_CONFIG, "dataset.gps_lever_arm_m"))
        else:
            a.append(Assumption("GPS lever arm p_O_G", [float(x) for x in lever], "m",
                                FROM_DEFAULT, "dataset.gps_lever_arm_m",
                                "the KAIST car's antenna, as KAIST-format folders hold no "
                                "lever arm"))

    def _stream(self, wanted: tuple[str, ...]) -> Iterator[Measurement]:
        if not wanted:
            return
        if self.data_stamp_path is None:
            yield from self._merge_by_stamp(wanted)
            return
        listed = self._data_stamp_sensor_names()
        by_index = tuple(s for s in wanted if SENSOR_TO_DATA_STAMP[s] in listed)
        by_stamp = tuple(s for s in wanted if s not in by_index)
        for s in by_stamp:
            msg = (f"{layout.DATA_STAMP_CSV} lists no '{SENSOR_TO_DATA_STAMP[s]}' rows: "
                   f"{s} merged by stamp")
            if msg not in self.warnings:
                self.warn(msg)
        if not by_stamp:
            yield from self._merge_data_stamp(by_index)
            return
        if not by_index:
            yield from self._merge_by_stamp(by_stamp)
            return
        streams = [
            ((m.stamp_ns, 0, m) for m in self._merge_data_stamp(by_index)),
            ((m.stamp_ns, 1, m) for m in self._merge_by_stamp(by_stamp)),
        ]
        for _, _, m in heapq.merge(*streams, key=lambda t: (t[0], t[1])):
            yield m

    def _merge_by_stamp(self, wanted: tuple[str, ...]) -> Iterator[Measurement]:
        streams = [
            ((r.stamp_ns, i, r.value) for r in self._generator(s) if r.value is not None)
            for i, s in enumerate(wanted)
        ]
        for _, _, m in heapq.merge(*streams, key=lambda t: (t[0], t[1])):
            assert m is not None
            yield m

    def _data_stamp_sensor_names(self) -> frozenset[str]:
        if self._data_stamp_names is None:
            assert self.data_stamp_path is not None
            names: set[str] = set()
            with open(self.data_stamp_path, encoding="utf-8", errors="replace") as fh:
                for line in fh:
                    _, sep, name = line.partition(",")
                    if sep:
                        names.add(name.strip())
            self._data_stamp_names = frozenset(names)
        return self._data_stamp_names

    def _merge_data_stamp(self, wanted: tuple[str, ...]) -> Iterator[Measurement]:
        """Replay data_stamp.csv: each row pulls that sensor's record with that stamp."""
        assert self.data_stamp_path is not None
        ds_file = str(self.data_stamp_path)
        wanted_names = {SENSOR_TO_DATA_STAMP[s]: s for s in wanted}
        gens = {s: self._generator(s) for s in wanted}
        heads: dict[str, _Record | None] = {s: next(g, None) for s, g in gens.items()}

        def unlisted(s: str, r: _Record) -> None:
            if r.value is not None:
                self._skip(f"{_PREFIX[s]}: record not in data_stamp",
                           f"stamp {r.stamp_ns} has no row in {layout.DATA_STAMP_CSV}", r.file,
                           r.line)

        last_ns: int | None = None
        for line, stamp_s, name in records.data_stamp_rows(self.data_stamp_path):
            if name is None:
                self._skip("data_stamp: wrong column count",
                           f"expected 2 columns (ns,sensor): {stamp_s!r}", ds_file, line)
                continue
            sensor = wanted_names.get(name)
            if sensor is None:
                continue  # a sensor we do not read (imu, fog, velodyne...) or not selected
            try:
                ns = parse_stamp(stamp_s)
            except FieldError as e:
                self._skip("data_stamp: bad stamp", e.detail, ds_file, line)
                continue
            if last_ns is not None and ns < last_ns:
                self._skip("data_stamp: stamp decreased",
                           f"{ns} after {last_ns}", ds_file, line)
                continue
            last_ns = ns
            it, head = gens[sensor], heads[sensor]
            while head is not None and head.stamp_ns < ns:
                unlisted(sensor, head)
                head = next(it, None)
            if head is not None and head.stamp_ns == ns:
                if head.value is not None:
                    yield head.value
                head = next(it, None)
            else:
                self._skip("data_stamp: no matching record",
                           f"no valid {name} record with stamp {ns}", ds_file, line)
            heads[sensor] = head
        for sensor, it in gens.items():
            head = heads[sensor]
            while head is not None:
                unlisted(sensor, head)
                head = next(it, None)

    # ------------------------------------------------------------------ per-sensor readers
    def _generator(self, sensor: str) -> Iterator[_Record]:
        """The records of one sensor, in file order; a rejected row has the value None."""
        if sensor == "wheel":
            return records.encoder_records(self.files["wheel"], self._skip)
        if sensor == "gps":
            return records.gps_records(self.files["gps"], self._skip)
        if sensor == "vrs_gps":
            return records.vrs_records(self.files["vrs_gps"], self._skip)
        cam = self._calibration.camera
        assert cam is not None
        return records.camera_records(self.files["camera"], self.stereo_stamp_path, cam,
                                      self._skip)

    def _read_ground_truth(self) -> Trajectory | None:
        path = self.files.get("ground_truth")
        if path is None:
            return None
        trajectory = records.read_global_pose(path, self._skip)
        if trajectory is None:
            self.warn(f"{layout.GLOBAL_POSE_CSV} holds no valid pose: no ground truth")
        return trajectory


def _first_and_last_stamp(path: Path) -> tuple[int, int] | None:
    """The stamps (first column) of the first and the last line of a CSV, reading only a few
    kB at each end; None when either does not parse."""

    def stamp(line: bytes) -> int | None:
        head = line.split(b",", 1)[0].strip()
        try:
            return int(head)
        except ValueError:
            return None

    try:
        with open(path, "rb") as fh:
            first = next((ln for ln in fh.read(4096).splitlines() if ln.strip()), b"")
            fh.seek(0, os.SEEK_END)
            size = fh.tell()
            fh.seek(max(0, size - 4096))
            tail = [ln for ln in fh.read().splitlines() if ln.strip()]
    except OSError:
        return None
    a = stamp(first)
    b = stamp(tail[-1]) if tail else None
    return None if a is None or b is None else (a, b)


def _has_png(folder: Path) -> bool:
    with os.scandir(folder) as it:
        return any(e.name.lower().endswith(".png") for e in it)
