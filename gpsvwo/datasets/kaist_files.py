"""Parsers of the single files of a KAIST folder: calibration texts and YAML, PNG images.

Used by :class:`gpsvwo.datasets.kaist.KaistDataset` (and re-exported there); each raises
:class:`~gpsvwo.errors.CalibrationError` or :class:`~gpsvwo.errors.DataFormatError` naming
the file and what is wrong in it.
"""

from __future__ import annotations

import math
import os
import re
import struct
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from gpsvwo.errors import CalibrationError, DataFormatError
from gpsvwo.types import CameraCalibration, EncoderCalibration, FloatArray

_PNG_SIGNATURE = b"\x89PNG\r\n\x1a\n"
_PNG_IEND = b"\x00\x00\x00\x00IEND\xaeB`\x82"


# --------------------------------------------------------------------------- keyed text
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
    R = nearest_rotations(M)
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


# --------------------------------------------------------------------------- rotations
def nearest_rotations(M: NDArray[np.float64]) -> NDArray[np.float64]:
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


