"""Writers of the KAIST Complex Urban folder layout (docs/kaist_format.md) for simulators.

Converters of real data use them too.

Everything written here is read back by :class:`gpsvwo.datasets.kaist.KaistDataset`:
no header rows, int64 ns stamps, floats at full precision (``repr``, 17 significant digits),
images as ``bayer_bggr8`` mosaics. Array functions write a whole file at once; the
:class:`KaistWriter` streams records into a sequence folder and writes the indexes
(``data_stamp.csv``, ``stereo_stamp.csv``) when closed.
"""

from __future__ import annotations

import os
from collections.abc import Iterable, Iterator, Sequence
from pathlib import Path
from types import TracebackType
from typing import Any, TextIO

import numpy as np
from numpy.typing import ArrayLike, NDArray

from gpsvwo.datasets.kaist_layout import (
    DATA_STAMP_CSV,
    ENCODER_CSV,
    ENCODER_PARAMETER_TXT,
    GLOBAL_POSE_CSV,
    GPS_CSV,
    LEFT_YAML,
    STEREO_LEFT_DIR,
    STEREO_STAMP_CSV,
    VEHICLE2STEREO_TXT,
    VRS_COLUMNS_FULL,
    VRS_COLUMNS_SHORT,
    VRS_GPS_CSV,
)
from gpsvwo.errors import DatasetError
from gpsvwo.types import CameraCalibration, EncoderCalibration

PathLike = str | os.PathLike[str]


# --------------------------------------------------------------------------- formatting
def _f(x: float) -> str:
    """Shortest string that reads back to the same float64 (``repr``)."""
    return repr(float(x))


def _stamps(stamps_ns: ArrayLike, name: str = "stamps_ns") -> NDArray[np.int64]:
    a = np.asarray(stamps_ns)
    if a.ndim != 1:
        raise ValueError(f"{name} must be 1-D, got shape {a.shape}")
    if a.size and not np.issubdtype(a.dtype, np.integer):
        raise ValueError(f"{name} must be integers (ns), got dtype {a.dtype}")
    a = a.astype(np.int64)
    if a.size > 1 and np.any(np.diff(a) <= 0):
        raise ValueError(f"{name} must be strictly increasing")
    return a


def _vec(x: ArrayLike, n: int, name: str) -> NDArray[np.float64]:
    a = np.asarray(x, dtype=np.float64)
    if a.ndim == 0:
        a = np.full(n, float(a))
    if a.shape != (n,):
        raise ValueError(f"{name} must have shape ({n},), got {a.shape}")
    return a


def _ints(x: ArrayLike, n: int, name: str) -> NDArray[np.int64]:
    a = np.asarray(x)
    if a.ndim == 0:
        a = np.full(n, a)
    if a.shape != (n,):
        raise ValueError(f"{name} must have shape ({n},), got {a.shape}")
    if a.size and not np.issubdtype(a.dtype, np.integer):
        if not np.all(np.isfinite(a)) or not np.all(np.asarray(a, float) % 1 == 0):
            raise ValueError(f"{name} must hold integers")
    return a.astype(np.int64)


def _write_lines(path: PathLike, lines: Iterable[str]) -> None:
    p = Path(path)
    p.parent.mkdir(parents=True, exist_ok=True)
    with open(p, "w", encoding="utf-8", newline="\n") as fh:
        for line in lines:
            fh.write(line)
            fh.write("\n")


def encoder_row(stamp_ns: int, left: int, right: int) -> str:
    """One ``encoder.csv`` line: ``ns,left_count,right_count``."""
    return f"{int(stamp_ns)},{int(left)},{int(right)}"


def gps_row(stamp_ns: int, lat_deg: float, lon_deg: float, alt_m: float,
            cov_enu: ArrayLike) -> str:
    """One ``gps.csv`` line: ``ns,lat,lon,alt`` + the row-major (3, 3) ENU covariance, m²."""
    c = np.asarray(cov_enu, dtype=np.float64)
    if c.shape != (3, 3):
        raise ValueError(f"cov_enu must have shape (3, 3), got {c.shape}")
    return ",".join([str(int(stamp_ns)), _f(lat_deg), _f(lon_deg), _f(alt_m)]
                    + [_f(v) for v in c.reshape(9)])


def vrs_gps_row(stamp_ns: int, lat_deg: float, lon_deg: float, alt_m: float,
                lat_std_m: float, lon_std_m: float, alt_std_m: float, *, fix_state: int = 4,
                utm_x: float = float("nan"), utm_y: float = float("nan"),
                n_satellites: int = 12, horizontal_precision: float = 1.0,
                heading_valid: int = 0, heading_magnet: float = 0.0, speed_knot: float = 0.0,
                speed_km: float | None = None, gnvtg_mode: str = "A",
                altitude_orthometric: float | None = None,
                columns: int = VRS_COLUMNS_FULL) -> str:
    """One ``vrs_gps.csv`` line (18 columns, or 17 without ``altitude_orthometric``).

    Columns: ``ns, lat, lon, utm_x, utm_y, alt, fix_state, n_satellites,
    horizontal_precision, lat_std, lon_std, alt_std, heading_valid, heading_magnet,
    speed_knot, speed_km, GNVTG_mode[, altitude_orthometric]``. ``utm_x``/``utm_y`` default
    to NaN (unknown) because this module does no projection; ``speed_km`` defaults to
    ``1.852 * speed_knot`` and ``altitude_orthometric`` to ``alt_m``.
    """
    if columns not in (VRS_COLUMNS_FULL, VRS_COLUMNS_SHORT):
        raise ValueError(f"columns must be {VRS_COLUMNS_FULL} or {VRS_COLUMNS_SHORT}")
    mode = str(gnvtg_mode)
    if len(mode) != 1 or mode in ", \n\r\t":
        raise ValueError(f"gnvtg_mode must be one character, got {gnvtg_mode!r}")
    fields = [
        str(int(stamp_ns)), _f(lat_deg), _f(lon_deg), _f(utm_x), _f(utm_y), _f(alt_m),
        str(int(fix_state)), str(int(n_satellites)), _f(horizontal_precision),
        _f(lat_std_m), _f(lon_std_m), _f(alt_std_m), str(int(heading_valid)),
        _f(heading_magnet), _f(speed_knot),
        _f(1.852 * speed_knot if speed_km is None else speed_km), mode,
    ]
    if columns == VRS_COLUMNS_FULL:
        fields.append(_f(alt_m if altitude_orthometric is None else altitude_orthometric))
    return ",".join(fields)


def global_pose_row(stamp_ns: int, T_UTM_O: ArrayLike) -> str:
    """One ``global_pose.csv`` line: ``ns`` + the row-major 3x4 ``[R | t]`` of T_UTM_O."""
    T = np.asarray(T_UTM_O, dtype=np.float64)
    if T.shape not in ((4, 4), (3, 4)):
        raise ValueError(f"T_UTM_O must have shape (4, 4) or (3, 4), got {T.shape}")
    return ",".join([str(int(stamp_ns))] + [_f(v) for v in T[:3].reshape(12)])


# --------------------------------------------------------------------------- whole files
def write_encoder_csv(path: PathLike, stamps_ns: ArrayLike, left: ArrayLike,
                      right: ArrayLike) -> None:
    """Write ``encoder.csv``.

    Args:
        path: the file.
        stamps_ns: (N,) int64 strictly increasing stamps, ns.
        left: (N,) cumulative left counts, ticks (integers).
        right: (N,) cumulative right counts, ticks (integers).
    """
    s = _stamps(stamps_ns)
    n = s.shape[0]
    lft, rgt = _ints(left, n, "left"), _ints(right, n, "right")
    _write_lines(path, (encoder_row(*row) for row in zip(s.tolist(), lft.tolist(),
                                                         rgt.tolist(), strict=True)))


def write_gps_csv(path: PathLike, stamps_ns: ArrayLike, lat: ArrayLike, lon: ArrayLike,
                  alt: ArrayLike, cov: ArrayLike) -> None:
    """Write ``gps.csv`` (``NavSatFix`` layout).

    Args:
        path: the file.
        stamps_ns: (N,) int64 strictly increasing stamps, ns.
        lat: (N,) WGS84 latitudes, deg.
        lon: (N,) longitudes, deg.
        alt: (N,) altitudes, m.
        cov: (N, 3, 3) ENU position covariances, m² (or one (3, 3) for every row).
    """
    s = _stamps(stamps_ns)
    n = s.shape[0]
    la, lo, al = _vec(lat, n, "lat"), _vec(lon, n, "lon"), _vec(alt, n, "alt")
    c = np.asarray(cov, dtype=np.float64)
    if c.shape == (3, 3):
        c = np.broadcast_to(c, (n, 3, 3))
    if c.shape != (n, 3, 3):
        raise ValueError(f"cov must have shape ({n}, 3, 3), got {c.shape}")
    _write_lines(path, (gps_row(int(s[i]), la[i], lo[i], al[i], c[i]) for i in range(n)))


def write_vrs_gps_csv(path: PathLike, stamps_ns: ArrayLike, lat: ArrayLike, lon: ArrayLike,
                      alt: ArrayLike, lat_std: ArrayLike, lon_std: ArrayLike,
                      alt_std: ArrayLike, *, fix_state: ArrayLike = 4,
                      utm_x: ArrayLike | None = None, utm_y: ArrayLike | None = None,
                      n_satellites: ArrayLike = 12, horizontal_precision: ArrayLike = 1.0,
                      speed_knot: ArrayLike = 0.0, gnvtg_mode: str = "A",
                      altitude_orthometric: ArrayLike | None = None,
                      columns: int = VRS_COLUMNS_FULL) -> None:
    """Write ``vrs_gps.csv`` in the 18-column layout (or the 17-column variant).

    Args:
        path: the file.
        stamps_ns: (N,) int64 strictly increasing stamps, ns.
        lat: (N,) latitudes, deg.
        lon: (N,) longitudes, deg.
        alt: (N,) altitudes, m.
        lat_std: (N,) north 1-sigma, m.
        lon_std: (N,) east 1-sigma, m.
        alt_std: (N,) up 1-sigma, m.
        fix_state: scalar or (N,): 1 normal, 4 fixed RTK, 5 float RTK.
        utm_x: (N,) UTM easting, m (default NaN: unknown).
        utm_y: (N,) UTM northing, m (default NaN).
        n_satellites: scalar or (N,).
        horizontal_precision: scalar or (N,) (HDOP-like).
        speed_knot: scalar or (N,) ground speed, knots (``speed_km`` is derived).
        gnvtg_mode: one character (``A`` autonomous, ``D`` differential ...).
        altitude_orthometric: (N,), m (default ``alt``); only in the 18-column layout.
        columns: 18 or 17.
    """
    s = _stamps(stamps_ns)
    n = s.shape[0]
    nan = np.full(n, np.nan)
    cols = {
        "lat": _vec(lat, n, "lat"), "lon": _vec(lon, n, "lon"), "alt": _vec(alt, n, "alt"),
        "lat_std": _vec(lat_std, n, "lat_std"), "lon_std": _vec(lon_std, n, "lon_std"),
        "alt_std": _vec(alt_std, n, "alt_std"),
        "utm_x": nan if utm_x is None else _vec(utm_x, n, "utm_x"),
        "utm_y": nan if utm_y is None else _vec(utm_y, n, "utm_y"),
        "hp": _vec(horizontal_precision, n, "horizontal_precision"),
        "kn": _vec(speed_knot, n, "speed_knot"),
    }
    alt_o = cols["alt"] if altitude_orthometric is None else _vec(
        altitude_orthometric, n, "altitude_orthometric")
    fix = _ints(fix_state, n, "fix_state")
    sats = _ints(n_satellites, n, "n_satellites")

    def rows() -> Iterator[str]:
        for i in range(n):
            yield vrs_gps_row(
                int(s[i]), cols["lat"][i], cols["lon"][i], cols["alt"][i], cols["lat_std"][i],
                cols["lon_std"][i], cols["alt_std"][i], fix_state=int(fix[i]),
                utm_x=cols["utm_x"][i], utm_y=cols["utm_y"][i], n_satellites=int(sats[i]),
                horizontal_precision=cols["hp"][i], speed_knot=cols["kn"][i],
                gnvtg_mode=gnvtg_mode, altitude_orthometric=alt_o[i], columns=columns)

    _write_lines(path, rows())


def write_global_pose_csv(path: PathLike, stamps_ns: ArrayLike, T_UTM_O: ArrayLike) -> None:
    """Write ``global_pose.csv``.

    Args:
        path: the file.
        stamps_ns: (N,) int64 strictly increasing stamps, ns.
        T_UTM_O: (N, 4, 4) or (N, 3, 4) poses of the vehicle in UTM.
    """
    s = _stamps(stamps_ns)
    T = np.asarray(T_UTM_O, dtype=np.float64)
    if T.ndim != 3 or T.shape[0] != s.shape[0] or T.shape[1:] not in ((4, 4), (3, 4)):
        raise ValueError(f"T_UTM_O must have shape ({s.shape[0]}, 4, 4) or "
                         f"({s.shape[0]}, 3, 4), got {T.shape}")
    _write_lines(path, (global_pose_row(int(s[i]), T[i]) for i in range(s.shape[0])))


def write_data_stamp_csv(path: PathLike, entries: Iterable[tuple[int, str]]) -> None:
    """Write ``data_stamp.csv``: ``ns,sensor`` rows, sorted by stamp (stable: ties keep order).

    Args:
        path: the file.
        entries: ``(stamp_ns, sensor)`` with sensor ``encoder``, ``gps``, ``vrs``,
            ``stereo``, ``imu`` ...
    """
    items = [(int(ns), str(name)) for ns, name in entries]
    for _, name in items:
        if not name or any(c in name for c in ", \t\r\n"):
            raise ValueError(f"invalid data_stamp sensor name {name!r}")
    items.sort(key=lambda e: e[0])
    _write_lines(path, (f"{ns},{name}" for ns, name in items))


def write_stereo_stamp_csv(path: PathLike, stamps_ns: ArrayLike) -> None:
    """Write ``stereo_stamp.csv``: one ns stamp per line (strictly increasing)."""
    _write_lines(path, (str(v) for v in _stamps(stamps_ns).tolist()))


def write_encoder_parameter(path: PathLike, encoder: EncoderCalibration) -> None:
    """Write ``EncoderParameter.txt`` (``Encoder resolution: 4096`` ...; m and ticks/rev)."""
    res = encoder.resolution
    res_s = str(int(res)) if float(res).is_integer() else _f(res)
    _write_lines(path, [
        f"Encoder resolution: {res_s}",
        f"Encoder left wheel diameter: {_f(encoder.left_diameter_m)}",
        f"Encoder right wheel diameter: {_f(encoder.right_diameter_m)}",
        f"Encoder wheel base: {_f(encoder.wheelbase_m)}",
    ])


def write_vehicle2stereo(path: PathLike, R_O_C: ArrayLike, p_O_C: ArrayLike) -> None:
    """Write ``Vehicle2Stereo.txt``: ``R:`` 9 row-major values and ``T:`` 3 values (m).

    Args:
        path: the file.
        R_O_C: (3, 3) rotation of the left camera frame into the vehicle frame.
        p_O_C: (3,) left camera origin in the vehicle frame, m.
    """
    R = np.asarray(R_O_C, dtype=np.float64)
    p = np.asarray(p_O_C, dtype=np.float64)
    if R.shape != (3, 3) or p.shape != (3,):
        raise ValueError(f"R_O_C must be (3, 3) and p_O_C (3,), got {R.shape}, {p.shape}")
    _write_lines(path, [
        "R: " + " ".join(_f(v) for v in R.reshape(9)),
        "T: " + " ".join(_f(v) for v in p),
    ])


def write_camera_yaml(path: PathLike, camera: CameraCalibration,
                      camera_name: str = "stereo_left") -> None:
    """Write a ROS camera-calibration YAML (``left.yaml``): pinhole + plumb_bob, 5 coefficients.

    The projection matrix is ``[K | 0]`` and the rectification matrix the identity.
    """
    K = camera.K
    P = np.hstack([K, np.zeros((3, 1))])

    def block(name: str, rows: int, cols: int, data: Sequence[float]) -> list[str]:
        return [f"{name}:", f"  rows: {rows}", f"  cols: {cols}",
                "  data: [" + ", ".join(_f(v) for v in data) + "]"]

    lines = [f"image_width: {int(camera.width)}", f"image_height: {int(camera.height)}",
             f"camera_name: {camera_name}"]
    lines += block("camera_matrix", 3, 3, K.reshape(9).tolist())
    lines.append(f"distortion_model: {camera.distortion_model}")
    lines += block("distortion_coefficients", 1, 5, camera.distortion.tolist())
    lines += block("rectification_matrix", 3, 3, np.eye(3).reshape(9).tolist())
    lines += block("projection_matrix", 3, 4, P.reshape(12).tolist())
    _write_lines(path, lines)


def bayer_bggr_mosaic(image: ArrayLike) -> NDArray[np.uint8]:
    """The ``bayer_bggr8`` mosaic of a BGR ``(H, W, 3)`` or grey ``(H, W)`` uint8 image.

    Layout (even rows ``B G B G ...``, odd rows ``G R G R ...``): ``m[0::2, 0::2] = B``,
    ``m[0::2, 1::2] = m[1::2, 0::2] = G``, ``m[1::2, 1::2] = R``. A grey image is its own
    mosaic. ``cv2.COLOR_BayerRG2BGR`` / ``BayerRG2GRAY`` undo it (exactly, for an image of
    constant colour away from the border).
    """
    a = np.asarray(image)
    if a.dtype != np.uint8:
        raise ValueError(f"image must be uint8, got {a.dtype}")
    if a.ndim == 2:
        return a.copy()
    if a.ndim != 3 or a.shape[2] != 3:
        raise ValueError(f"image must be (H, W) or (H, W, 3), got {a.shape}")
    m = np.empty(a.shape[:2], dtype=np.uint8)
    m[0::2, 0::2] = a[0::2, 0::2, 0]
    m[0::2, 1::2] = a[0::2, 1::2, 1]
    m[1::2, 0::2] = a[1::2, 0::2, 1]
    m[1::2, 1::2] = a[1::2, 1::2, 2]
    return m


def write_bayer_png(path: PathLike, image: ArrayLike) -> None:
    """Write ``image`` (BGR or grey uint8) as a single-channel ``bayer_bggr8`` PNG.

    Raises:
        DatasetError: OpenCV could not write the file.
    """
    import cv2

    mosaic = bayer_bggr_mosaic(image)
    p = Path(path)
    p.parent.mkdir(parents=True, exist_ok=True)
    if not cv2.imwrite(str(p), mosaic):
        raise DatasetError(f"cannot write the PNG {p}")


# --------------------------------------------------------------------------- folder writer
class KaistWriter:
    """Stream records into a KAIST-format sequence folder.

    Each ``add_*`` call appends one row (stamps must increase per sensor) and records a
    ``data_stamp.csv`` entry; :meth:`close` writes ``data_stamp.csv`` (time-sorted, ties in
    call order) and ``stereo_stamp.csv``. Use it as a context manager.

    Args:
        root: the sequence folder (created, with ``sensor_data/``, ``calibration/`` and
            ``image/stereo_left/``).
        vrs_columns: 18 or 17 (the layout of ``vrs_gps.csv``).
    """

    def __init__(self, root: PathLike, *, vrs_columns: int = VRS_COLUMNS_FULL) -> None:
        if vrs_columns not in (VRS_COLUMNS_FULL, VRS_COLUMNS_SHORT):
            raise ValueError(f"vrs_columns must be {VRS_COLUMNS_FULL} or {VRS_COLUMNS_SHORT}")
        self.root = Path(root)
        self.vrs_columns = vrs_columns
        for d in ("sensor_data", "calibration", STEREO_LEFT_DIR):
            (self.root / d).mkdir(parents=True, exist_ok=True)
        self._files: dict[str, TextIO] = {}
        self._last: dict[str, int] = {}
        self._entries: list[tuple[int, str]] = []
        self._stereo: list[int] = []
        self._closed = False

    def __enter__(self) -> KaistWriter:
        return self

    def __exit__(self, exc_type: type[BaseException] | None, exc: BaseException | None,
                 tb: TracebackType | None) -> None:
        self.close()

    def _append(self, rel: str, sensor: str | None, stamp_ns: int, line: str) -> None:
        if self._closed:
            raise ValueError("KaistWriter is closed")
        last = self._last.get(rel)
        if last is not None and stamp_ns <= last:
            raise ValueError(f"{rel}: stamp {stamp_ns} does not increase (last {last})")
        fh = self._files.get(rel)
        if fh is None:
            fh = open(self.root / rel, "w", encoding="utf-8", newline="\n")
            self._files[rel] = fh
        fh.write(line + "\n")
        self._last[rel] = stamp_ns
        if sensor is not None:
            self._entries.append((stamp_ns, sensor))

    def add_encoder(self, stamp_ns: int, left: int, right: int) -> None:
        """Append one encoder reading (cumulative ticks)."""
        self._append(ENCODER_CSV, "encoder", int(stamp_ns), encoder_row(stamp_ns, left, right))

    def add_gps(self, stamp_ns: int, lat_deg: float, lon_deg: float, alt_m: float,
                cov_enu: ArrayLike) -> None:
        """Append one consumer-GPS fix; ``cov_enu`` (3, 3) ENU covariance, m²."""
        self._append(GPS_CSV, "gps", int(stamp_ns),
                     gps_row(stamp_ns, lat_deg, lon_deg, alt_m, cov_enu))

    def add_vrs_gps(self, stamp_ns: int, lat_deg: float, lon_deg: float, alt_m: float,
                    lat_std_m: float, lon_std_m: float, alt_std_m: float,
                    **kwargs: Any) -> None:
        """Append one VRS fix (``kwargs`` as :func:`vrs_gps_row`, e.g. ``fix_state=4``)."""
        kwargs.setdefault("columns", self.vrs_columns)
        self._append(VRS_GPS_CSV, "vrs", int(stamp_ns),
                     vrs_gps_row(stamp_ns, lat_deg, lon_deg, alt_m, lat_std_m, lon_std_m,
                                 alt_std_m, **kwargs))

    def add_image(self, stamp_ns: int, image: ArrayLike) -> Path:
        """Write ``image/stereo_left/<ns>.png`` (BGR or grey -> Bayer BGGR); returns its path."""
        stamp_ns = int(stamp_ns)
        if self._stereo and stamp_ns <= self._stereo[-1]:
            raise ValueError(f"image stamp {stamp_ns} does not increase")
        path = self.root / STEREO_LEFT_DIR / f"{stamp_ns}.png"
        write_bayer_png(path, image)
        self._stereo.append(stamp_ns)
        self._entries.append((stamp_ns, "stereo"))
        return path

    def register_image(self, stamp_ns: int) -> Path:
        """Index ``image/stereo_left/<ns>.png`` written by someone else (e.g. a renderer).

        The stamp goes into ``stereo_stamp.csv`` and ``data_stamp.csv`` as if
        :meth:`add_image` had written the file.

        Raises:
            DatasetError: the PNG does not exist.
            ValueError: the stamp does not increase.
        """
        stamp_ns = int(stamp_ns)
        if self._closed:
            raise ValueError("KaistWriter is closed")
        if self._stereo and stamp_ns <= self._stereo[-1]:
            raise ValueError(f"image stamp {stamp_ns} does not increase")
        path = self.root / STEREO_LEFT_DIR / f"{stamp_ns}.png"
        if not path.is_file():
            raise DatasetError(f"cannot register {path}: no such file")
        self._stereo.append(stamp_ns)
        self._entries.append((stamp_ns, "stereo"))
        return path

    def add_pose(self, stamp_ns: int, T_UTM_O: ArrayLike) -> None:
        """Append one ground-truth pose (4x4 or 3x4 ``T_UTM_O``) to ``global_pose.csv``."""
        self._append(GLOBAL_POSE_CSV, None, int(stamp_ns), global_pose_row(stamp_ns, T_UTM_O))

    def write_calibration(self, *, encoder: EncoderCalibration | None = None,
                          camera: CameraCalibration | None = None,
                          R_O_C: ArrayLike | None = None,
                          p_O_C: ArrayLike | None = None) -> None:
        """Write the calibration files for whatever is given."""
        if encoder is not None:
            write_encoder_parameter(self.root / ENCODER_PARAMETER_TXT, encoder)
        if camera is not None:
            write_camera_yaml(self.root / LEFT_YAML, camera)
        if (R_O_C is None) != (p_O_C is None):
            raise ValueError("R_O_C and p_O_C go together")
        if R_O_C is not None and p_O_C is not None:
            write_vehicle2stereo(self.root / VEHICLE2STEREO_TXT, R_O_C, p_O_C)

    def close(self) -> None:
        """Close the row files and write ``data_stamp.csv`` and ``stereo_stamp.csv``."""
        if self._closed:
            return
        self._closed = True
        for fh in self._files.values():
            fh.close()
        self._files.clear()
        write_data_stamp_csv(self.root / DATA_STAMP_CSV, self._entries)
        if self._stereo:
            write_stereo_stamp_csv(self.root / STEREO_STAMP_CSV, self._stereo)
