"""The records of a KAIST folder's sensor files, checked row by row (the reader's parsers).

Every sensor file goes through the same two steps: :func:`stamped_rows` keeps the rows with
the right column count and an int64 stamp, and :func:`checked` keeps those whose stamp may
follow the previous one (:class:`StampGuard`) and whose fields parse. A rejected row is a
counted skip, through the ``skip(reason, detail, file, line)`` callback of
:class:`gpsvwo.datasets.kaist.KaistDataset`, and -- once its stamp is known -- a record
without a value, so that a ``data_stamp.csv`` row naming it is consumed silently.
"""

from __future__ import annotations

import math
import os
from array import array
from collections.abc import Callable, Container, Iterable, Iterator
from functools import partial
from pathlib import Path
from typing import Generic, NamedTuple, TypeVar

import numpy as np
from numpy.typing import NDArray

from gpsvwo.datasets.base import GPS_MAX_VARIANCE_M2, gps_covariance_problem
from gpsvwo.datasets.kaist_files import (
    decode_kaist_png,
    nearest_rotations,
    png_is_complete,
    read_png_header,
    rotmat_to_quat_wxyz,
)
from gpsvwo.datasets.kaist_layout import LEFT_YAML, VRS_COLUMNS_FULL, VRS_COLUMNS_SHORT
from gpsvwo.errors import DataFormatError
from gpsvwo.types import (
    CameraCalibration,
    GpsFix,
    GpsSource,
    Image,
    ImageEncoding,
    Trajectory,
    WheelTicks,
)

_INT64_MIN = -(2**63)
_INT64_MAX = 2**63 - 1

#: A stamp more than this far after the previous one of its file is taken for a corrupted
#: stamp and skipped, unless the next row confirms the jump (a real gap), ns.
MAX_STAMP_JUMP_NS = 3600 * 10**9

T = TypeVar("T")
V = TypeVar("V")
T_co = TypeVar("T_co", covariant=True)

#: ``skip(reason, detail, file, line)``: count (or, in strict mode, raise) one bad record.
SkipFn = Callable[[str, str, str | None, int | None], None]


class Stamped(NamedTuple, Generic[T_co]):
    """A row of a sensor file with its stamp: the raw fields, or the parsed value (None when
    the row was rejected), and where it stands (file, 1-based line or None)."""

    stamp_ns: int
    value: T_co
    file: str
    line: int | None


# --------------------------------------------------------------------------- fields
class FieldError(Exception):
    """A field failed to parse; ``kind`` is the reason suffix (e.g. ``non-numeric value``)."""

    def __init__(self, kind: str, detail: str) -> None:
        super().__init__(detail)
        self.kind = kind
        self.detail = detail


def csv_rows(path: Path) -> Iterator[tuple[int, list[str]]]:
    """Yield ``(1-based line, stripped comma-separated fields)`` of a CSV, skipping blanks."""
    with open(path, encoding="utf-8", errors="replace", newline="") as fh:
        for lineno, line in enumerate(fh, 1):
            s = line.strip()
            if s:
                yield lineno, [f.strip() for f in s.split(",")]


def data_stamp_rows(path: Path) -> Iterator[tuple[int, str, str | None]]:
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


def parse_stamp(s: str) -> int:
    """An int64 nanosecond stamp (decimal integer literal only)."""
    try:
        v = int(s)
    except ValueError:
        raise FieldError("bad stamp", f"stamp {s!r} is not an integer (ns)") from None
    if not _INT64_MIN <= v <= _INT64_MAX:
        raise FieldError("bad stamp", f"stamp {s} is outside int64")
    return v


def _parse_float(s: str, name: str) -> float:
    """The finite float of field ``name``."""
    try:
        v = float(s)
    except ValueError:
        raise FieldError("non-numeric value", f"{name} = {s!r} is not a number") from None
    if not math.isfinite(v):
        raise FieldError("non-finite value", f"{name} = {s}")
    return v


def _parse_int(s: str, name: str) -> int:
    """The int64 of field ``name``; an integral float below 2**53 (``4096.0``) counts too."""
    try:
        v = int(s)
    except ValueError:
        f = _parse_float(s, name)
        if not f.is_integer() or abs(f) >= 2.0**53:
            raise FieldError("non-integer value", f"{name} = {s} is not an integer") from None
        v = int(f)
    if not _INT64_MIN <= v <= _INT64_MAX:
        raise FieldError("value out of int64 range", f"{name} = {s}")
    return v


def _check_lat_lon(lat: float, lon: float) -> None:
    if not (-90.0 <= lat <= 90.0 and -180.0 <= lon <= 180.0):
        raise FieldError("latitude/longitude out of range", f"lat {lat}, lon {lon}")


class StampGuard:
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


# --------------------------------------------------------------------------- the two steps
def stamped_rows(path: Path, prefix: str, columns: Container[int], expected: str,
                 skip: SkipFn) -> Iterator[Stamped[list[str]]]:
    """The rows of a sensor CSV with a column count in ``columns`` and a valid stamp first.

    The others are skipped as ``"<prefix>: wrong column count"`` (detail ``expected
    <expected>, got <n>``) and ``"<prefix>: bad stamp"``.
    """
    f = str(path)
    for line, cols in csv_rows(path):
        if len(cols) not in columns:
            skip(f"{prefix}: wrong column count", f"expected {expected}, got {len(cols)}",
                 f, line)
            continue
        try:
            stamp = parse_stamp(cols[0])
        except FieldError as e:
            skip(f"{prefix}: bad stamp", e.detail, f, line)
            continue
        yield Stamped(stamp, cols, f, line)


def checked(rows: Iterable[Stamped[T]], prefix: str, parse: Callable[[Stamped[T]], V],
            skip: SkipFn) -> Iterator[Stamped[V | None]]:
    """Order-check and parse stamped rows; a rejected row comes out with the value None.

    A stamp that cannot follow (:class:`StampGuard`) is skipped as ``"<prefix>: <problem>"``;
    only a row that is not increasing is still yielded (without a value). ``parse`` raises
    :class:`FieldError` for a bad row: skipped as ``"<prefix>: <kind>"`` and yielded without
    a value. The stamp of a parsed row becomes the last accepted one.
    """
    order = StampGuard()
    for row in rows:
        stamp, f, line = row.stamp_ns, row.file, row.line
        bad = order.problem(stamp)
        if bad is not None:
            skip(f"{prefix}: {bad[0]}", bad[1], f, line)
            if bad[0] == "stamp not increasing":
                yield Stamped(stamp, None, f, line)
            continue
        try:
            value = parse(row)
        except FieldError as e:
            skip(f"{prefix}: {e.kind}", e.detail, f, line)
            yield Stamped(stamp, None, f, line)
            continue
        order.accept(stamp)
        yield Stamped(stamp, value, f, line)


# --------------------------------------------------------------------------- the sensors
class _EncoderCounts:
    """Parses encoder rows into counts that never decrease (module docstring of
    :mod:`gpsvwo.datasets.kaist`: a drop is a glitch, or a reset re-based by an offset)."""

    def __init__(self) -> None:
        self.last: tuple[int, int] | None = None      # last accepted (re-based) counts
        self.pending: tuple[int, int] | None = None   # re-based counts of the last dropped row
        self.off_l = self.off_r = 0

    def __call__(self, row: Stamped[list[str]]) -> WheelTicks:
        left = _parse_int(row.value[1], "left_count")
        right = _parse_int(row.value[2], "right_count")
        vl, vr = left + self.off_l, right + self.off_r
        last, pending = self.last, self.pending
        if last is not None and (vl < last[0] or vr < last[1]):
            if pending is not None and vl >= pending[0] and vr >= pending[1]:
                # the counter keeps growing from the dropped value: a reset -> re-base
                self.off_l += last[0] - pending[0]
                self.off_r += last[1] - pending[1]
                vl, vr = left + self.off_l, right + self.off_r
            else:
                self.pending = (vl, vr)
                raise FieldError("counter decreased (reset or wrap)",
                                 f"counts ({left}, {right}) after ({last[0] - self.off_l}, "
                                 f"{last[1] - self.off_r})")
        self.pending = None
        self.last = (vl, vr)
        return WheelTicks(row.stamp_ns, vl, vr)


def encoder_records(path: Path, skip: SkipFn) -> Iterator[Stamped[WheelTicks | None]]:
    """The rows of ``encoder.csv`` (``ns, left_count, right_count``) as :class:`WheelTicks`."""
    rows = stamped_rows(path, "encoder", (3,), "3 columns", skip)
    return checked(rows, "encoder", _EncoderCounts(), skip)


def _gps_fix(row: Stamped[list[str]]) -> GpsFix:
    cols = row.value
    lat = _parse_float(cols[1], "latitude")
    lon = _parse_float(cols[2], "longitude")
    alt = _parse_float(cols[3], "altitude")
    cov = [_parse_float(c, f"covariance[{i}]") for i, c in enumerate(cols[4:])]
    _check_lat_lon(lat, lon)
    if lat == 0.0 and lon == 0.0:
        raise FieldError("no fix (latitude = longitude = 0)",
                         "a receiver without a fix reports 0, 0")
    cov_bad = gps_covariance_problem(cov)
    if cov_bad is not None:
        raise FieldError(*cov_bad)
    return GpsFix(row.stamp_ns, lat, lon, alt, np.array(cov, dtype=np.float64).reshape(3, 3),
                  status=0, source=GpsSource.GPS)


def gps_records(path: Path, skip: SkipFn) -> Iterator[Stamped[GpsFix | None]]:
    """The rows of ``gps.csv`` (``ns, lat, lon, alt``, 9 covariance values) as fixes."""
    rows = stamped_rows(path, "gps", (13,), "13 columns", skip)
    return checked(rows, "gps", _gps_fix, skip)


def _vrs_fix(row: Stamped[list[str]]) -> GpsFix:
    cols = row.value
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
        raise FieldError("negative standard deviation", stds)
    if lat_std == 0 or lon_std == 0 or alt_std == 0:
        raise FieldError("zero standard deviation", stds)
    if max(lat_std, lon_std, alt_std) ** 2 > GPS_MAX_VARIANCE_M2:
        raise FieldError("standard deviation too large", stds)
    if fix_state == 0:
        raise FieldError("no fix (fix_state 0)", "fix_state 0 means no fix")
    cov = np.diag([lon_std**2, lat_std**2, alt_std**2])  # ENU: east=lon, north=lat
    return GpsFix(row.stamp_ns, lat, lon, alt, cov, status=fix_state, source=GpsSource.VRS)


def vrs_records(path: Path, skip: SkipFn) -> Iterator[Stamped[GpsFix | None]]:
    """The rows of ``vrs_gps.csv`` (17 or 18 columns) as VRS fixes, status ``fix_state``."""
    rows = stamped_rows(path, "vrs_gps", (VRS_COLUMNS_FULL, VRS_COLUMNS_SHORT),
                        f"{VRS_COLUMNS_FULL} or {VRS_COLUMNS_SHORT} columns", skip)
    return checked(rows, "vrs_gps", _vrs_fix, skip)


def _camera_stamps(img_dir: Path, stereo_stamp_path: Path | None,
                   skip: SkipFn) -> Iterator[Stamped[Path]]:
    """The PNG of each stamp, from stereo_stamp.csv or else the folder's listing (sorted)."""
    if stereo_stamp_path is not None:
        for row in stamped_rows(stereo_stamp_path, "camera", (1,), "1 column (ns)", skip):
            yield Stamped(row.stamp_ns, img_dir / f"{row.stamp_ns}.png", row.file, row.line)
        return
    found: list[tuple[int, str]] = []
    with os.scandir(img_dir) as it:
        for entry in it:
            if not entry.name.lower().endswith(".png"):
                continue
            try:
                found.append((parse_stamp(entry.name[:-4]), entry.name))
            except FieldError:
                skip("camera: file name is not a stamp",
                     f"{entry.name} is not <ns>.png", str(img_dir / entry.name), None)
    found.sort()
    for stamp, name in found:
        yield Stamped(stamp, img_dir / name, str(img_dir / name), None)


def camera_records(img_dir: Path, stereo_stamp_path: Path | None, cam: CameraCalibration,
                   skip: SkipFn) -> Iterator[Stamped[Image | None]]:
    """The left images, decoded lazily (:class:`Image`), their PNG headers checked against
    ``cam``; one whose pixels turn out undecodable comes out black (a counted skip)."""

    def image(row: Stamped[Path]) -> Image:
        png = row.value
        try:
            width, height, depth, colour = read_png_header(png)
            complete = png_is_complete(png)
        except FileNotFoundError:
            raise FieldError("image file missing", f"{png} does not exist") from None
        except DataFormatError:
            raise FieldError("not a PNG file", f"{png} has no PNG header") from None
        except OSError as e:
            raise FieldError("unreadable image file", f"{png}: {e.strerror}") from None
        if not complete:
            raise FieldError("truncated PNG file", f"{png} does not end with IEND")
        if depth != 8:
            raise FieldError("not an 8-bit PNG", f"{png} has bit depth {depth}")
        if (width, height) != (cam.width, cam.height):
            raise FieldError("image size differs from calibration",
                             f"{png} is {width}x{height}, {LEFT_YAML} says "
                             f"{cam.width}x{cam.height}")
        encoding = ImageEncoding.BAYER_BGGR8 if colour == 0 else ImageEncoding.BGR8
        return Image(stamp_ns=row.stamp_ns, source=str(png), encoding=encoding,
                     load=partial(_load_image, skip, str(png), width, height, row.file,
                                  row.line),
                     camera="left")

    return checked(_camera_stamps(img_dir, stereo_stamp_path, skip), "camera", image, skip)


def _load_image(skip: SkipFn, png: str, width: int, height: int, file: str,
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
        skip("camera: cannot decode image", f"{png}: {e.reason}", file, line)
        return np.zeros((height, width), dtype=np.uint8)


def _pose_values(row: Stamped[list[str]]) -> list[float]:
    return [_parse_float(c, f"T[{i // 4},{i % 4}]") for i, c in enumerate(row.value[1:])]


def read_global_pose(path: Path, skip: SkipFn) -> Trajectory | None:
    """``T_UTM_O`` poses of ``global_pose.csv`` (``ns`` + a 3x4 ``[R | p]``, row-major).

    Rotations are projected onto SO(3) (SVD); a row whose 3x3 block is far from a rotation
    is skipped as ``"global_pose: not a rotation matrix"``. None when no row is valid.
    """
    # typed arrays, not lists of Python floats: a 12 km drive has 150 k poses, which as
    # lists took ~180 MB (the run's peak memory); as arrays 15 MB
    stamps = array("q")
    mats = array("d")
    lines = array("q")
    rows = stamped_rows(path, "global_pose", (13,), "13 columns (ns + 3x4)", skip)
    for rec in checked(rows, "global_pose", _pose_values, skip):
        if rec.value is not None:
            assert rec.line is not None  # a row of a CSV
            stamps.append(rec.stamp_ns)
            mats.extend(rec.value)
            lines.append(rec.line)
    if not stamps:
        return None
    T = np.frombuffer(mats, dtype=np.float64).reshape(-1, 3, 4).copy()
    del mats
    M = T[:, :, :3]
    R = np.empty_like(M)
    not_rot = np.zeros(len(M), dtype=bool)
    for a in range(0, len(M), 20000):   # in blocks: the SVD's temporaries stay small
        Ma = M[a:a + 20000]
        R[a:a + 20000] = Ra = nearest_rotations(Ma)
        not_rot[a:a + 20000] = (np.linalg.det(Ma) <= 0) | (
            np.max(np.abs(Ma - Ra), axis=(1, 2)) > 1e-2)
    f = str(path)
    for i in np.flatnonzero(not_rot):
        skip("global_pose: not a rotation matrix",
             f"the 3x3 block {M[i].round(6).tolist()} is not a rotation", f, lines[i])
    keep = ~not_rot
    if not np.any(keep):
        return None
    return Trajectory(stamps_ns=np.frombuffer(stamps, dtype=np.int64)[keep].copy(),
                      p_A_B=T[keep, :, 3], q_A_B=rotmat_to_quat_wxyz(R[keep]),
                      parent="UTM", child="O")
