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
import math
import os
import re
import struct
from array import array
from collections.abc import Iterable, Iterator, Mapping
from functools import partial
from pathlib import Path
from typing import Any, NamedTuple

import numpy as np
from numpy.typing import NDArray

from gpsvwo.datasets.base import (
    FROM_CONFIG,
    FROM_DEFAULT,
    GPS_MAX_VARIANCE_M2,
    SENSOR_NAMES,
    Assumption,
    Dataset,
    gps_covariance_problem,
)
from gpsvwo.errors import CalibrationError, ConfigError, DataFormatError, DatasetError
from gpsvwo.types import (
    Calibration,
    CameraCalibration,
    EncoderCalibration,
    FloatArray,
    GpsFix,
    GpsSource,
    Image,
    ImageEncoding,
    Measurement,
    Trajectory,
    WheelTicks,
)

# --------------------------------------------------------------------------- layout
#: Paths relative to the sequence folder (shared with :mod:`gpsvwo.datasets.kaist_writer`).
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

VRS_COLUMNS_FULL = 18
VRS_COLUMNS_SHORT = 17  # lacks the last column, altitude_orthometric

_INT64_MIN = -(2**63)
_INT64_MAX = 2**63 - 1
_PNG_SIGNATURE = b"\x89PNG\r\n\x1a\n"
_PNG_IEND = b"\x00\x00\x00\x00IEND\xaeB`\x82"

#: A stamp more than this far after the previous one of its file is taken for a corrupted
#: stamp and skipped, unless the next row confirms the jump (a real gap), ns.
MAX_STAMP_JUMP_NS = 3600 * 10**9


# --------------------------------------------------------------------------- detection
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


# --------------------------------------------------------------------------- parsing helpers
class _FieldError(Exception):
    """A field failed to parse; ``kind`` is the reason suffix (e.g. ``non-numeric value``)."""

    def __init__(self, kind: str, detail: str) -> None:
        super().__init__(detail)
        self.kind = kind
        self.detail = detail


def _rows(path: Path) -> Iterator[tuple[int, list[str]]]:
    """Yield ``(1-based line, stripped comma-separated fields)`` of a CSV, skipping blanks."""
    with open(path, encoding="utf-8", errors="replace", newline="") as fh:
        for lineno, line in enumerate(fh, 1):
            s = line.strip()
            if s:
                yield lineno, [f.strip() for f in s.split(",")]


def _data_stamp_rows(path: Path) -> Iterator[tuple[int, str, str | None]]:
    """Yield ``(line, stamp text, sensor name)`` of data_stamp.csv (name None: not 2 columns).

    A fast path: data_stamp.csv has a row for every record of every sensor (millions).
    """
    with open(path, encoding="utf-8", errors="replace", newline="") as fh:
        for lineno, raw in enumerate(fh, 1):
            s = raw.strip()
            if not s:
                continue
            stamp_s, sep, name = s.partition(",")
            if not sep or "," in name:
                yield lineno, s, None
            else:
                yield lineno, stamp_s.strip(), name.strip()


def _parse_stamp(s: str) -> int:
    """An int64 nanosecond stamp (decimal integer literal only)."""
    try:
        v = int(s)
    except ValueError:
        raise _FieldError("bad stamp", f"stamp {s!r} is not an integer (ns)") from None
    if not _INT64_MIN <= v <= _INT64_MAX:
        raise _FieldError("bad stamp", f"stamp {s} is outside int64")
    return v


def _parse_float(s: str, name: str) -> float:
    try:
        v = float(s)
    except ValueError:
        raise _FieldError("non-numeric value", f"{name} = {s!r} is not a number") from None
    if not math.isfinite(v):
        raise _FieldError("non-finite value", f"{name} = {s}")
    return v


def _parse_int(s: str, name: str) -> int:
    try:
        v = int(s)
    except ValueError:
        f = _parse_float(s, name)
        if not f.is_integer() or abs(f) >= 2.0**53:
            raise _FieldError("non-integer value", f"{name} = {s} is not an integer") from None
        v = int(f)
    if not _INT64_MIN <= v <= _INT64_MAX:
        raise _FieldError("value out of int64 range", f"{name} = {s}")
    return v


def _check_lat_lon(lat: float, lon: float) -> None:
    if not (-90.0 <= lat <= 90.0 and -180.0 <= lon <= 180.0):
        raise _FieldError("latitude/longitude out of range", f"lat {lat}, lon {lon}")


class _StampGuard:
    """Order check of one file's stamps: strictly increasing, no absurd forward jump.

    A stamp at or before the last accepted one is ``stamp not increasing`` (duplicates and
    time going backwards). A stamp more than :data:`MAX_STAMP_JUMP_NS` after it is ``stamp
    jumps forward`` -- one corrupted stamp far in the future would otherwise make every
    later row look out of order -- unless the row after it continues from the jumped value
    (then the gap is real and reading goes on from there).
    """

    __slots__ = ("last", "pending")

    def __init__(self) -> None:
        self.last: int | None = None
        self.pending: int | None = None

    def problem(self, stamp: int) -> tuple[str, str] | None:
        """``(reason suffix, detail)`` when ``stamp`` cannot follow, else None."""
        last = self.last
        if last is None:
            return None
        if stamp <= last:
            return "stamp not increasing", f"{stamp} after {last}"
        if stamp - last > MAX_STAMP_JUMP_NS:
            pend = self.pending
            if pend is not None and pend < stamp <= pend + MAX_STAMP_JUMP_NS:
                return None
            self.pending = stamp
            return ("stamp jumps forward",
                    f"{stamp} is {(stamp - last) * 1e-9:.0f} s after {last} (more than "
                    f"{MAX_STAMP_JUMP_NS // 10**9} s)")
        return None

    def accept(self, stamp: int) -> None:
        """Record ``stamp`` as the last accepted one."""
        self.last = stamp
        self.pending = None


_NUM_SPLIT = re.compile(r"[\s,;\[\]]+")


def _numbers(text: str, file: Path, key: str) -> list[float]:
    out = []
    for tok in _NUM_SPLIT.split(text):
        if not tok:
            continue
        try:
            v = float(tok)
        except ValueError:
            raise CalibrationError(f"{file}: key '{key}': {tok!r} is not a number") from None
        if not math.isfinite(v):
            raise CalibrationError(f"{file}: key '{key}': non-finite value {tok}")
        out.append(v)
    return out


def _norm_key(key: str) -> str:
    return re.sub(r"[^0-9a-z]", "", key.lower())


def _read_keyed_text(path: Path) -> dict[str, tuple[str, str]]:
    """``normalized key -> (key as written, value text)`` of a ``Key: values`` text file.

    Lines starting with ``#`` are comments; a line without a colon continues the previous
    key's value (so a matrix may span several lines).
    """
    try:
        text = path.read_text(encoding="utf-8", errors="replace")
    except OSError as e:
        raise CalibrationError(f"cannot read {path}: {e.strerror}") from None
    out: dict[str, tuple[str, str]] = {}
    current: str | None = None
    for raw in text.splitlines():
        line = raw.strip()
        if not line or line.startswith("#"):
            continue
        key, sep, value = line.partition(":")
        if sep:
            current = _norm_key(key)
            out.setdefault(current, (key.strip(), value.strip()))
        elif current is not None:
            written, prev = out[current]
            out[current] = (written, f"{prev} {line}")
    return out


# --------------------------------------------------------------------------- calibration
def read_encoder_parameter(path: str | os.PathLike[str]) -> EncoderCalibration:
    """Parse ``EncoderParameter.txt`` by key (``Encoder resolution: 4096`` ...).

    Keys are matched case- and punctuation-insensitively, with or without the ``Encoder``
    prefix; their order and any other lines do not matter.

    Raises:
        CalibrationError: unreadable file, missing key (named), bad or impossible value.
    """
    p = Path(path)
    kv = _read_keyed_text(p)
    stripped = {(k[len("encoder"):] if k.startswith("encoder") else k): v for k, v in kv.items()}
    wanted = (
        ("resolution", "Encoder resolution"),
        ("leftwheeldiameter", "Encoder left wheel diameter"),
        ("rightwheeldiameter", "Encoder right wheel diameter"),
        ("wheelbase", "Encoder wheel base"),
    )
    vals: list[float] = []
    for k, human in wanted:
        if k not in stripped:
            raise CalibrationError(f"{p}: missing key '{human}'")
        nums = _numbers(stripped[k][1], p, human)
        if len(nums) != 1:
            raise CalibrationError(f"{p}: key '{human}' needs one number, got {len(nums)}")
        vals.append(nums[0])
    try:
        return EncoderCalibration(*vals)
    except ValueError as e:
        raise CalibrationError(f"{p}: {e}") from None


def _project_to_so3(M: NDArray[np.float64]) -> NDArray[np.float64]:
    """Nearest rotation(s) to ``M`` (..., 3, 3) in the Frobenius norm (SVD, det fixed to +1)."""
    U, _, Vt = np.linalg.svd(M)
    d = np.sign(np.linalg.det(U @ Vt))
    d = np.where(d == 0, 1.0, d)
    D = np.zeros(M.shape, dtype=np.float64)
    D[..., 0, 0] = 1.0
    D[..., 1, 1] = 1.0
    D[..., 2, 2] = d
    R: NDArray[np.float64] = U @ D @ Vt
    return R


def read_vehicle2stereo(path: str | os.PathLike[str]) -> tuple[FloatArray, FloatArray]:
    """Parse ``Vehicle2Stereo.txt`` into ``(R_O_C (3, 3), p_O_C (3,))``.

    The file holds ``R:`` (9 values, row-major) and ``T:`` (3 values, m): the left camera's
    pose in the vehicle frame, ``T_vehicle_camera`` = ``T_O_C``. R is projected onto SO(3)
    (the published values are orthonormal to about 1e-6 only).

    Raises:
        CalibrationError: unreadable file, missing ``R``/``T``, wrong value count, or an R
            that is not close to a rotation.
    """
    p = Path(path)
    kv = _read_keyed_text(p)
    out: list[FloatArray] = []
    for key, n in (("r", 9), ("t", 3)):
        if key not in kv:
            raise CalibrationError(f"{p}: missing key '{key.upper()}'")
        nums = _numbers(kv[key][1], p, key.upper())
        if len(nums) != n:
            raise CalibrationError(f"{p}: key '{key.upper()}' needs {n} values, got {len(nums)}")
        out.append(np.array(nums, dtype=np.float64))
    M = out[0].reshape(3, 3)
    R = _project_to_so3(M)
    if np.linalg.det(M) <= 0 or np.max(np.abs(M - R)) > 1e-3:
        raise CalibrationError(f"{p}: R is not a rotation matrix: {M.tolist()}")
    return R, out[1]


def _yaml_load_tolerant(text: str) -> Any:
    """YAML that also accepts OpenCV FileStorage files (``%YAML:1.0``, ``!!opencv-matrix``)."""
    import yaml

    class _Loader(yaml.SafeLoader):
        pass

    def _mapping(loader: yaml.SafeLoader, node: yaml.Node) -> Any:
        assert isinstance(node, yaml.MappingNode)
        return loader.construct_mapping(node, deep=True)

    _Loader.add_constructor("tag:yaml.org,2002:opencv-matrix", _mapping)
    lines = text.splitlines()
    if lines and lines[0].lstrip().startswith("%YAML:"):
        lines = lines[1:]
    return yaml.load("\n".join(lines), Loader=_Loader)  # a SafeLoader subclass


def _yaml_get(data: Mapping[str, Any], keys: tuple[str, ...], p: Path) -> Any:
    for k in keys:
        if k in data:
            return data[k]
    raise CalibrationError(f"{p}: missing key '{keys[0]}'")


def _yaml_numbers(value: Any, key: str, p: Path) -> list[float]:
    """Numbers of a ``{rows, cols, data}`` mapping or a (nested) list."""
    if isinstance(value, Mapping):
        if "data" not in value:
            raise CalibrationError(f"{p}: missing key '{key}.data'")
        value = value["data"]
    flat: list[Any] = []

    def _flatten(v: Any) -> None:
        if isinstance(v, list | tuple):
            for x in v:
                _flatten(x)
        else:
            flat.append(v)

    _flatten(value)
    out = []
    for v in flat:
        if isinstance(v, bool) or not isinstance(v, int | float):
            raise CalibrationError(f"{p}: key '{key}': {v!r} is not a number")
        if not math.isfinite(v):
            raise CalibrationError(f"{p}: key '{key}': non-finite value {v}")
        out.append(float(v))
    return out


def _yaml_int(value: Any, key: str, p: Path) -> int:
    if isinstance(value, bool) or not isinstance(value, int | float) or not float(
            value).is_integer():
        raise CalibrationError(f"{p}: key '{key}' must be an integer, got {value!r}")
    return int(value)


def read_camera_yaml(path: str | os.PathLike[str]) -> CameraCalibration:
    """Parse a ROS camera-calibration YAML (``left.yaml``) into pinhole + radtan intrinsics.

    Keys: ``image_width``, ``image_height``, ``camera_matrix`` (``{rows, cols, data}`` or a
    list; alias ``K``), ``distortion_coefficients`` (alias ``D``; 4 values get k3 = 0, 5 are
    kept as ``(k1, k2, p1, p2, k3)``), optional ``distortion_model`` (``plumb_bob``/
    ``radtan``). OpenCV FileStorage syntax is accepted too. K is kept as written (skew
    included).

    Raises:
        CalibrationError: unreadable/invalid YAML, missing key (named), bad values.
    """
    p = Path(path)
    try:
        text = p.read_text(encoding="utf-8", errors="replace")
    except OSError as e:
        raise CalibrationError(f"cannot read {p}: {e.strerror}") from None
    import yaml

    try:
        data = _yaml_load_tolerant(text)
    except yaml.YAMLError as e:
        raise CalibrationError(f"{p}: invalid YAML: {e}") from None
    if not isinstance(data, Mapping):
        raise CalibrationError(f"{p}: expected a mapping of camera-calibration keys")
    width = _yaml_int(_yaml_get(data, ("image_width", "width"), p), "image_width", p)
    height = _yaml_int(_yaml_get(data, ("image_height", "height"), p), "image_height", p)
    k = _yaml_numbers(_yaml_get(data, ("camera_matrix", "K"), p), "camera_matrix", p)
    if len(k) != 9:
        raise CalibrationError(f"{p}: key 'camera_matrix' needs 9 values, got {len(k)}")
    d = _yaml_numbers(_yaml_get(data, ("distortion_coefficients", "D"), p),
                      "distortion_coefficients", p)
    if len(d) == 4:
        d.append(0.0)
    elif len(d) > 5 and all(v == 0.0 for v in d[5:]):
        d = d[:5]
    if len(d) != 5:
        raise CalibrationError(
            f"{p}: key 'distortion_coefficients' needs 4 or 5 radtan values, got {len(d)}")
    model = str(data.get("distortion_model", "plumb_bob")).strip().lower()
    if model not in ("plumb_bob", "radtan", "radial-tangential"):
        raise CalibrationError(
            f"{p}: distortion_model '{model}' is not supported (expected plumb_bob/radtan)")
    K = np.array(k, dtype=np.float64).reshape(3, 3)
    if not (K[0, 0] > 0 and K[1, 1] > 0):
        raise CalibrationError(f"{p}: camera_matrix must have fx, fy > 0, got {k}")
    try:
        return CameraCalibration(width=width, height=height, K=K,
                                 distortion=np.array(d, dtype=np.float64),
                                 distortion_model="plumb_bob" if model != "radtan" else "radtan")
    except ValueError as e:
        raise CalibrationError(f"{p}: {e}") from None


# --------------------------------------------------------------------------- images
def read_png_header(path: str | os.PathLike[str]) -> tuple[int, int, int, int]:
    """``(width, height, bit_depth, colour_type)`` from a PNG's IHDR (reads 26 bytes).

    Raises:
        FileNotFoundError: no such file.
        OSError: unreadable file.
        DataFormatError: not a PNG.
    """
    with open(path, "rb") as fh:
        head = fh.read(26)
    if len(head) < 26 or head[:8] != _PNG_SIGNATURE or head[12:16] != b"IHDR":
        raise DataFormatError("not a PNG file", file=str(path))
    width, height, depth, colour = struct.unpack(">IIBB", head[16:26])
    return int(width), int(height), int(depth), int(colour)


def png_is_complete(path: str | os.PathLike[str]) -> bool:
    """Whether a PNG file ends with its IEND chunk (a cut-off file does not; reads 12 bytes).

    Raises:
        OSError: unreadable file.
    """
    with open(path, "rb") as fh:
        fh.seek(0, os.SEEK_END)
        size = fh.tell()
        if size < 8 + 25 + 12:
            return False
        fh.seek(size - 12)
        return fh.read(12) == _PNG_IEND


def decode_kaist_png(path: str, width: int, height: int) -> NDArray[np.uint8]:
    """Decode one KAIST left image to grey, ``(height, width) uint8``.

    A single-channel PNG is a ``bayer_bggr8`` mosaic, decoded with
    ``cv2.COLOR_BayerRG2GRAY`` (OpenCV names the pattern by its second row); a 3- or
    4-channel PNG is converted with ``BGR2GRAY`` / ``BGRA2GRAY``. OpenCV is imported here,
    not at module import.

    Raises:
        DataFormatError: unreadable or undecodable file, not 8-bit, or a size other than
            the one its header announced when the stream was read.
    """
    import cv2

    img = cv2.imread(path, cv2.IMREAD_UNCHANGED)
    if img is None:
        raise DataFormatError("cannot read or decode the image", file=path)
    if img.dtype != np.uint8:
        raise DataFormatError(f"expected 8-bit pixels, got {img.dtype}", file=path)
    if img.shape[:2] != (height, width):
        raise DataFormatError(
            f"image is {img.shape[1]}x{img.shape[0]}, expected {width}x{height}", file=path)
    try:
        if img.ndim == 2:
            gray = cv2.cvtColor(img, cv2.COLOR_BayerRG2GRAY)
        elif img.ndim == 3 and img.shape[2] == 3:
            gray = cv2.cvtColor(img, cv2.COLOR_BGR2GRAY)
        elif img.ndim == 3 and img.shape[2] == 4:
            gray = cv2.cvtColor(img, cv2.COLOR_BGRA2GRAY)
        else:
            raise DataFormatError(f"unsupported image shape {img.shape}", file=path)
    except cv2.error as e:
        raise DataFormatError(f"cannot convert the image to grey: {e}", file=path) from None
    return np.ascontiguousarray(gray, dtype=np.uint8)


# --------------------------------------------------------------------------- ground truth
def rotmat_to_quat_wxyz(R: NDArray[np.float64]) -> NDArray[np.float64]:
    """Hamilton quaternions ``(w, x, y, z)`` with ``w >= 0`` of rotations ``R`` (N, 3, 3).

    Shepperd's method (the largest of ``w, x, y, z`` is computed from the diagonal, the rest
    from off-diagonal sums), vectorized. ``R`` must already be a rotation (project first).

    Returns:
        (N, 4) unit quaternions.
    """
    R = np.asarray(R, dtype=np.float64)
    if R.ndim != 3 or R.shape[1:] != (3, 3):
        raise ValueError(f"R must have shape (N, 3, 3), got {R.shape}")
    r00, r01, r02 = R[:, 0, 0], R[:, 0, 1], R[:, 0, 2]
    r10, r11, r12 = R[:, 1, 0], R[:, 1, 1], R[:, 1, 2]
    r20, r21, r22 = R[:, 2, 0], R[:, 2, 1], R[:, 2, 2]
    tr = r00 + r11 + r22
    case = np.argmax(np.stack([tr, r00, r11, r22], axis=1), axis=1)
    q = np.empty((R.shape[0], 4), dtype=np.float64)
    with np.errstate(invalid="ignore", divide="ignore"):
        s0 = 2.0 * np.sqrt(np.maximum(1.0 + tr, 0.0))
        s1 = 2.0 * np.sqrt(np.maximum(1.0 + r00 - r11 - r22, 0.0))
        s2 = 2.0 * np.sqrt(np.maximum(1.0 + r11 - r00 - r22, 0.0))
        s3 = 2.0 * np.sqrt(np.maximum(1.0 + r22 - r00 - r11, 0.0))
        cands = (
            np.stack([0.25 * s0, (r21 - r12) / s0, (r02 - r20) / s0, (r10 - r01) / s0], 1),
            np.stack([(r21 - r12) / s1, 0.25 * s1, (r01 + r10) / s1, (r02 + r20) / s1], 1),
            np.stack([(r02 - r20) / s2, (r01 + r10) / s2, 0.25 * s2, (r12 + r21) / s2], 1),
            np.stack([(r10 - r01) / s3, (r02 + r20) / s3, (r12 + r21) / s3, 0.25 * s3], 1),
        )
    for c in range(4):
        m = case == c
        q[m] = cands[c][m]
    q /= np.linalg.norm(q, axis=1, keepdims=True)
    q[q[:, 0] < 0] *= -1.0
    return q


# --------------------------------------------------------------------------- the reader
class _Rec(NamedTuple):
    """One row of a sensor file: its measurement, or None when the row was rejected."""

    stamp_ns: int
    meas: Measurement | None
    file: str
    line: int | None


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
            None: the KAIST car's, :data:`KAIST_GPS_LEVER_ARM_M` (recorded as a default in
            :attr:`assumptions`).

    Raises:
        DatasetError: not a KAIST folder, none of the sensor files is present, or the folder
            is an interrupted simulation (it holds :data:`INCOMPLETE_SIMULATION_MARKER`).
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
        if (root / INCOMPLETE_SIMULATION_MARKER).exists():
            raise DatasetError(
                f"{root}: incomplete simulation (interrupted?): {INCOMPLETE_SIMULATION_MARKER} "
                "is still there; run gpsvwo simulate again (with --force)")
        if not is_kaist_folder(root):
            raise DatasetError(
                f"{root}: not a KAIST-format folder (expected sensor_data/, calibration/, "
                f"image/stereo_left/ or global_pose.csv)")
        self._lever_from_config = gps_lever_arm_m is not None
        lever = np.asarray(tuple(KAIST_GPS_LEVER_ARM_M if gps_lever_arm_m is None
                                 else gps_lever_arm_m), dtype=np.float64)
        if lever.shape != (3,) or not np.all(np.isfinite(lever)):
            raise ConfigError(f"dataset.gps_lever_arm_m: expected 3 finite values, got {lever}")

        self._seen: set[tuple[str, str | None, int | None]] = set()
        self._data_stamp_names: frozenset[str] | None = None
        self._ground_truth: Trajectory | None = None
        self._ground_truth_read = False
        self.data_stamp_path: Path | None = (
            root / DATA_STAMP_CSV if (root / DATA_STAMP_CSV).is_file() else None)
        self.stereo_stamp_path: Path | None = (
            root / STEREO_STAMP_CSV if (root / STEREO_STAMP_CSV).is_file() else None)
        #: sensor name -> the file (or folder) it is read from, for the sensors present.
        self.files: dict[str, Path] = {}

        for sensor, rel, what in (
                ("wheel", ENCODER_CSV, "wheel encoders"),
                ("gps", GPS_CSV, "consumer GPS"),
                ("vrs_gps", VRS_GPS_CSV, "VRS/RTK GPS"),
                ("ground_truth", GLOBAL_POSE_CSV, "ground truth")):
            if (root / rel).is_file():
                self.files[sensor] = root / rel
            else:
                self.warn(f"{rel} not found: {what} disabled")
        img_dir = root / STEREO_LEFT_DIR
        #: a feature-level simulation: no images, its camera is the simulator's feature file
        #: (read by the simulated tracker), so "camera disabled" would be false
        self.feature_level_simulation = (root / SIMULATED_FEATURES_CSV).is_file()
        if img_dir.is_dir() and (self.stereo_stamp_path is not None or _has_png(img_dir)):
            self.files["camera"] = img_dir
        elif self.feature_level_simulation:
            pass
        elif img_dir.is_dir():
            self.warn(f"{STEREO_LEFT_DIR}/ holds no PNG and there is no {STEREO_STAMP_CSV}: "
                      f"camera disabled")
        elif self.stereo_stamp_path is not None:
            self.warn(f"{STEREO_STAMP_CSV} found but no {STEREO_LEFT_DIR}/: camera disabled")
        else:
            self.warn(f"{STEREO_LEFT_DIR}/ not found: camera disabled")
        if not self.files:
            raise DatasetError(
                f"{root}: none of the KAIST sensor files is present ({ENCODER_CSV}, {GPS_CSV},"
                f" {VRS_GPS_CSV}, {STEREO_LEFT_DIR}/, {GLOBAL_POSE_CSV})")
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
            return SIMULATED_FEATURES_CSV
        if sensor == "camera" and self.stereo_stamp_path is not None and "camera" in self.files:
            return STEREO_STAMP_CSV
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
        enc_path = root / ENCODER_PARAMETER_TXT
        if "wheel" in self.files:
            if not enc_path.is_file():
                raise CalibrationError(
                    f"{enc_path}: not found (required by {ENCODER_CSV})")
            encoder = read_encoder_parameter(enc_path)
        elif enc_path.is_file():
            try:
                encoder = read_encoder_parameter(enc_path)
            except CalibrationError as e:
                self.warn(f"ignoring the encoder calibration: {e}")
        camera = None
        R_O_C = p_O_C = None
        cam_path, ext_path = root / LEFT_YAML, root / VEHICLE2STEREO_TXT
        if "camera" in self.files:
            for p in (cam_path, ext_path):
                if not p.is_file():
                    raise CalibrationError(f"{p}: not found (required by {STEREO_LEFT_DIR}/)")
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
                                ENCODER_PARAMETER_TXT))
        if camera is not None:
            a.append(Assumption("camera intrinsics (fx, fy, cx, cy)",
                                [camera.fx, camera.fy, camera.cx, camera.cy], "px", LEFT_YAML))
        if R_O_C is not None and p_O_C is not None:
            a.append(Assumption("camera position p_O_C", [float(x) for x in p_O_C], "m",
                                VEHICLE2STEREO_TXT, note="with its rotation R_O_C"))
        if self._lever_from_config:
            a.append(Assumption("GPS lever arm p_O_G", [float(x) for x in lever], "m",
                                FROM_CONFIG, "dataset.gps_lever_arm_m"))
        else:
            a.append(Assumption("GPS lever arm p_O_G", [float(x) for x in lever], "m",
                                FROM_DEFAULT, "dataset.gps_lever_arm_m",
                                "the KAIST car's antenna, as KAIST-format folders hold no "
                                "lever arm"))

    def _generator(self, sensor: str) -> Iterator[_Rec]:
        if sensor == "wheel":
            return self._iter_encoder()
        if sensor == "gps":
            return self._iter_gps()
        if sensor == "vrs_gps":
            return self._iter_vrs()
        return self._iter_camera()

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
            msg = (f"{DATA_STAMP_CSV} lists no '{SENSOR_TO_DATA_STAMP[s]}' rows: "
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
            ((r.stamp_ns, i, r.meas) for r in self._generator(s) if r.meas is not None)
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
        heads: dict[str, _Rec | None] = {s: next(g, None) for s, g in gens.items()}

        def unlisted(s: str, r: _Rec) -> None:
            if r.meas is not None:
                self._skip(f"{_PREFIX[s]}: record not in data_stamp",
                           f"stamp {r.stamp_ns} has no row in {DATA_STAMP_CSV}", r.file, r.line)

        last_ns: int | None = None
        for line, stamp_s, name in _data_stamp_rows(self.data_stamp_path):
            if name is None:
                self._skip("data_stamp: wrong column count",
                           f"expected 2 columns (ns,sensor): {stamp_s!r}", ds_file, line)
                continue
            sensor = wanted_names.get(name)
            if sensor is None:
                continue  # a sensor we do not read (imu, fog, velodyne...) or not selected
            try:
                ns = _parse_stamp(stamp_s)
            except _FieldError as e:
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
                if head.meas is not None:
                    yield head.meas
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
    def _iter_encoder(self) -> Iterator[_Rec]:
        path = self.files["wheel"]
        f = str(path)
        order = _StampGuard()
        last: tuple[int, int] | None = None      # last accepted (re-based) counts
        pending: tuple[int, int] | None = None   # re-based counts of the last dropped row
        off_l = off_r = 0
        for line, cols in _rows(path):
            if len(cols) != 3:
                self._skip("encoder: wrong column count",
                           f"expected 3 columns, got {len(cols)}", f, line)
                continue
            try:
                stamp = _parse_stamp(cols[0])
            except _FieldError as e:
                self._skip("encoder: bad stamp", e.detail, f, line)
                continue
            bad = order.problem(stamp)
            if bad is not None:
                self._skip(f"encoder: {bad[0]}", bad[1], f, line)
                if bad[0] == "stamp not increasing":
                    yield _Rec(stamp, None, f, line)
                continue
            try:
                left = _parse_int(cols[1], "left_count")
                right = _parse_int(cols[2], "right_count")
            except _FieldError as e:
                self._skip(f"encoder: {e.kind}", e.detail, f, line)
                yield _Rec(stamp, None, f, line)
                continue
            vl, vr = left + off_l, right + off_r
            if last is not None and (vl < last[0] or vr < last[1]):
                if pending is not None and vl >= pending[0] and vr >= pending[1]:
                    # the counter keeps growing from the dropped value: a reset -> re-base
                    off_l += last[0] - pending[0]
                    off_r += last[1] - pending[1]
                    vl, vr = left + off_l, right + off_r
                else:
                    self._skip("encoder: counter decreased (reset or wrap)",
                               f"counts ({left}, {right}) after ({last[0] - off_l}, "
                               f"{last[1] - off_r})", f, line)
                    pending = (vl, vr)
                    yield _Rec(stamp, None, f, line)
                    continue
            pending = None
            last = (vl, vr)
            order.accept(stamp)
            yield _Rec(stamp, WheelTicks(stamp, vl, vr), f, line)

    def _iter_gps(self) -> Iterator[_Rec]:
        path = self.files["gps"]
        f = str(path)
        order = _StampGuard()
        for line, cols in _rows(path):
            if len(cols) != 13:
                self._skip("gps: wrong column count", f"expected 13 columns, got {len(cols)}",
                           f, line)
                continue
            try:
                stamp = _parse_stamp(cols[0])
            except _FieldError as e:
                self._skip("gps: bad stamp", e.detail, f, line)
                continue
            bad = order.problem(stamp)
            if bad is not None:
                self._skip(f"gps: {bad[0]}", bad[1], f, line)
                if bad[0] == "stamp not increasing":
                    yield _Rec(stamp, None, f, line)
                continue
            try:
                lat = _parse_float(cols[1], "latitude")
                lon = _parse_float(cols[2], "longitude")
                alt = _parse_float(cols[3], "altitude")
                cov = [_parse_float(c, f"covariance[{i}]") for i, c in enumerate(cols[4:])]
                _check_lat_lon(lat, lon)
                if lat == 0.0 and lon == 0.0:
                    raise _FieldError("no fix (latitude = longitude = 0)",
                                      "a receiver without a fix reports 0, 0")
                cov_bad = gps_covariance_problem(cov)
                if cov_bad is not None:
                    raise _FieldError(*cov_bad)
            except _FieldError as e:
                self._skip(f"gps: {e.kind}", e.detail, f, line)
                yield _Rec(stamp, None, f, line)
                continue
            order.accept(stamp)
            fix = GpsFix(stamp, lat, lon, alt, np.array(cov, dtype=np.float64).reshape(3, 3),
                         status=0, source=GpsSource.GPS)
            yield _Rec(stamp, fix, f, line)

    def _iter_vrs(self) -> Iterator[_Rec]:
        path = self.files["vrs_gps"]
        f = str(path)
        order = _StampGuard()
        for line, cols in _rows(path):
            if len(cols) not in (VRS_COLUMNS_FULL, VRS_COLUMNS_SHORT):
                self._skip("vrs_gps: wrong column count",
                           f"expected {VRS_COLUMNS_FULL} or {VRS_COLUMNS_SHORT} columns, got "
                           f"{len(cols)}", f, line)
                continue
            try:
                stamp = _parse_stamp(cols[0])
            except _FieldError as e:
                self._skip("vrs_gps: bad stamp", e.detail, f, line)
                continue
            bad = order.problem(stamp)
            if bad is not None:
                self._skip(f"vrs_gps: {bad[0]}", bad[1], f, line)
                if bad[0] == "stamp not increasing":
                    yield _Rec(stamp, None, f, line)
                continue
            try:
                lat = _parse_float(cols[1], "lat")
                lon = _parse_float(cols[2], "lon")
                alt = _parse_float(cols[5], "alt")
                fix_state = _parse_int(cols[6], "fix_state")
                lat_std = _parse_float(cols[9], "lat_std")
                lon_std = _parse_float(cols[10], "lon_std")
                alt_std = _parse_float(cols[11], "alt_std")
                _check_lat_lon(lat, lon)
                stds = f"lat_std {lat_std}, lon_std {lon_std}, alt_std {alt_std}"
                if lat_std < 0 or lon_std < 0 or alt_std < 0:
                    raise _FieldError("negative standard deviation", stds)
                if lat_std == 0 or lon_std == 0 or alt_std == 0:
                    raise _FieldError("zero standard deviation", stds)
                if max(lat_std, lon_std, alt_std) ** 2 > GPS_MAX_VARIANCE_M2:
                    raise _FieldError("standard deviation too large", stds)
                if fix_state == 0:
                    raise _FieldError("no fix (fix_state 0)", "fix_state 0 means no fix")
            except _FieldError as e:
                self._skip(f"vrs_gps: {e.kind}", e.detail, f, line)
                yield _Rec(stamp, None, f, line)
                continue
            order.accept(stamp)
            cov = np.diag([lon_std**2, lat_std**2, alt_std**2])  # ENU: east=lon, north=lat
            fix = GpsFix(stamp, lat, lon, alt, cov, status=fix_state, source=GpsSource.VRS)
            yield _Rec(stamp, fix, f, line)

    def _camera_stamps(self) -> Iterator[tuple[int, Path, str, int | None]]:
        """``(stamp, png path, file to blame, line)`` from stereo_stamp.csv or the listing."""
        img_dir = self.files["camera"]
        if self.stereo_stamp_path is not None:
            f = str(self.stereo_stamp_path)
            for line, cols in _rows(self.stereo_stamp_path):
                if len(cols) != 1:
                    self._skip("camera: wrong column count",
                               f"expected 1 column (ns), got {len(cols)}", f, line)
                    continue
                try:
                    stamp = _parse_stamp(cols[0])
                except _FieldError as e:
                    self._skip("camera: bad stamp", e.detail, f, line)
                    continue
                yield stamp, img_dir / f"{stamp}.png", f, line
            return
        found: list[tuple[int, str]] = []
        with os.scandir(img_dir) as it:
            for entry in it:
                if not entry.name.lower().endswith(".png"):
                    continue
                try:
                    found.append((_parse_stamp(entry.name[:-4]), entry.name))
                except _FieldError:
                    self._skip("camera: file name is not a stamp",
                               f"{entry.name} is not <ns>.png", str(img_dir / entry.name), None)
        found.sort()
        for stamp, name in found:
            yield stamp, img_dir / name, str(img_dir / name), None

    def _iter_camera(self) -> Iterator[_Rec]:
        cam = self._calibration.camera
        assert cam is not None
        order = _StampGuard()
        for stamp, png, f, line in self._camera_stamps():
            bad = order.problem(stamp)
            if bad is not None:
                self._skip(f"camera: {bad[0]}", bad[1], f, line)
                if bad[0] == "stamp not increasing":
                    yield _Rec(stamp, None, f, line)
                continue
            try:
                width, height, depth, colour = read_png_header(png)
                complete = png_is_complete(png)
            except FileNotFoundError:
                self._skip("camera: image file missing", f"{png} does not exist", f, line)
                yield _Rec(stamp, None, f, line)
                continue
            except DataFormatError:
                self._skip("camera: not a PNG file", f"{png} has no PNG header", f, line)
                yield _Rec(stamp, None, f, line)
                continue
            except OSError as e:
                self._skip("camera: unreadable image file", f"{png}: {e.strerror}", f, line)
                yield _Rec(stamp, None, f, line)
                continue
            if not complete:
                self._skip("camera: truncated PNG file", f"{png} does not end with IEND",
                           f, line)
                yield _Rec(stamp, None, f, line)
                continue
            if depth != 8:
                self._skip("camera: not an 8-bit PNG", f"{png} has bit depth {depth}", f, line)
                yield _Rec(stamp, None, f, line)
                continue
            if (width, height) != (cam.width, cam.height):
                self._skip("camera: image size differs from calibration",
                           f"{png} is {width}x{height}, {LEFT_YAML} says "
                           f"{cam.width}x{cam.height}", f, line)
                yield _Rec(stamp, None, f, line)
                continue
            order.accept(stamp)
            encoding = ImageEncoding.BAYER_BGGR8 if colour == 0 else ImageEncoding.BGR8
            img = Image(stamp_ns=stamp, source=str(png), encoding=encoding,
                        load=partial(self._load_image, str(png), width, height, f, line),
                        camera="left")
            yield _Rec(stamp, img, f, line)

    def _load_image(self, png: str, width: int, height: int, file: str,
                    line: int | None) -> NDArray[np.uint8]:
        """Decode one image; an undecodable one is a counted skip and becomes a black frame.

        The frame was already handed to the front-end when its pixels turn out to be corrupt
        (the PNG is decoded lazily), so it cannot vanish from the stream any more: it comes
        out black, which the tracker treats like a camera blackout (no features). Strict
        mode raises instead.
        """
        try:
            return decode_kaist_png(png, width, height)
        except DataFormatError as e:
            self._skip("camera: cannot decode image", f"{png}: {e.reason}", file, line)
            return np.zeros((height, width), dtype=np.uint8)

    def _read_ground_truth(self) -> Trajectory | None:
        path = self.files.get("ground_truth")
        if path is None:
            return None
        f = str(path)
        # typed arrays, not lists of Python floats: a 12 km drive has 150 k poses, which as
        # lists took ~180 MB (the run's peak memory); as arrays 15 MB
        stamps = array("q")
        mats = array("d")
        lines = array("q")
        order = _StampGuard()
        for line, cols in _rows(path):
            if len(cols) != 13:
                self._skip("global_pose: wrong column count",
                           f"expected 13 columns (ns + 3x4), got {len(cols)}", f, line)
                continue
            try:
                stamp = _parse_stamp(cols[0])
                bad = order.problem(stamp)
                if bad is not None:
                    raise _FieldError(*bad)
                vals = [_parse_float(c, f"T[{i // 4},{i % 4}]") for i, c in enumerate(cols[1:])]
            except _FieldError as e:
                self._skip(f"global_pose: {e.kind}", e.detail, f, line)
                continue
            order.accept(stamp)
            stamps.append(stamp)
            mats.extend(vals)
            lines.append(line)
        if not stamps:
            self.warn(f"{GLOBAL_POSE_CSV} holds no valid pose: no ground truth")
            return None
        T = np.frombuffer(mats, dtype=np.float64).reshape(-1, 3, 4).copy()
        del mats
        M = T[:, :, :3]
        R = np.empty_like(M)
        not_rot = np.zeros(len(M), dtype=bool)
        for a in range(0, len(M), 20000):   # in blocks: the SVD's temporaries stay small
            Ma = M[a:a + 20000]
            R[a:a + 20000] = Ra = _project_to_so3(Ma)
            not_rot[a:a + 20000] = (np.linalg.det(Ma) <= 0) | (
                np.max(np.abs(Ma - Ra), axis=(1, 2)) > 1e-2)
        for i in np.flatnonzero(not_rot):
            self._skip("global_pose: not a rotation matrix",
                       f"the 3x3 block {M[i].round(6).tolist()} is not a rotation", f,
                       lines[i])
        keep = ~not_rot
        if not np.any(keep):
            self.warn(f"{GLOBAL_POSE_CSV} holds no valid pose: no ground truth")
            return None
        return Trajectory(stamps_ns=np.frombuffer(stamps, dtype=np.int64)[keep].copy(),
                          p_A_B=T[keep, :, 3], q_A_B=rotmat_to_quat_wxyz(R[keep]),
                          parent="UTM", child="O")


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
