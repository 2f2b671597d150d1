"""Trajectory files: TUM (``stamp x y z qx qy qz qw``) read and write, KITTI pose files read.

TUM files are what ``evo_ape tum`` and the TUM RGB-D tools read: one pose per line, fields
separated by whitespace, ``#`` starts a comment line, the stamp in seconds. gpsvwo writes
the stamp with exactly 9 decimals, formatted from the integer nanoseconds (no float
rounding), and parses stamps back as decimal strings, so a round trip keeps every
nanosecond. Positions and quaternions are written with ``repr`` (17 significant digits),
so they read back bit for bit. The quaternion is written ``qx qy qz qw`` (Hamilton); in
memory it is ``(w, x, y, z)`` (docs/conventions.md).

KITTI odometry pose files hold the row-major 3x4 matrix ``[R | t]`` of ``T_A_B`` per line and
no stamps; give the stamps separately (an array, a ``times.txt`` file) or a rate.

Bad records follow the readers' rule (:class:`gpsvwo.datasets.base.SkipLog`): a malformed
line is skipped, counted under a short reason and logged with ``file:line``; with
``strict=True`` the same line raises :class:`gpsvwo.errors.DataFormatError` naming the file
and the 1-based line.
"""

from __future__ import annotations

import math
import os
from collections.abc import Iterator
from decimal import Decimal, InvalidOperation
from pathlib import Path

import numpy as np
from numpy.typing import ArrayLike, NDArray

from gpsvwo.datasets.base import SkipLog
from gpsvwo.errors import DatasetError
from gpsvwo.geometry import project_to_so3, quat_from_rot, rot_from_quat
from gpsvwo.types import Trajectory

PathLike = str | os.PathLike[str]

__all__ = [
    "format_stamp",
    "parse_stamp_ns",
    "read_kitti",
    "read_tum",
    "write_kitti",
    "write_tum",
]

_NS_PER_S = 1_000_000_000
_ROTATION_TOL = 1e-2
"""A KITTI 3x3 block is accepted as a rotation when ``|R^T R - I|_max`` is below this
(KITTI files carry 6-9 significant digits); it is then projected onto SO(3)."""


# --------------------------------------------------------------------------- stamps
def format_stamp(stamp_ns: int) -> str:
    """Seconds with exactly 9 decimals, formatted from integer ns (exact, no float).

    Args:
        stamp_ns: stamp, ns (may be negative).

    Returns:
        e.g. ``"1544590798.700000001"`` for ``1544590798700000001``.
    """
    s = int(stamp_ns)
    sign = "-" if s < 0 else ""
    sec, frac = divmod(abs(s), _NS_PER_S)
    return f"{sign}{sec}.{frac:09d}"


def parse_stamp_ns(text: str) -> int:
    """Integer nanoseconds of a stamp in seconds written as a decimal string.

    The string is parsed exactly (no float on the way), so ``"1544590798.700000001"`` gives
    ``1544590798700000001``. Exponent notation (``"1.403715278862139940e+09"``, as numpy's
    ``savetxt`` writes) is accepted; digits beyond the nanosecond are rounded half to even.

    Args:
        text: the stamp, seconds.

    Returns:
        stamp, ns.

    Raises:
        ValueError: not a finite decimal number.
    """
    t = text.strip()
    body = t[1:] if t[:1] in "+-" else t
    head, dot, frac = body.partition(".")
    if head.isdigit() and (not dot or frac.isdigit() or frac == "") and len(frac) <= 9:
        ns = int(head) * _NS_PER_S + (int(frac.ljust(9, "0")) if frac else 0)
        return -ns if t.startswith("-") else ns
    try:
        d = Decimal(t)
    except InvalidOperation as exc:
        raise ValueError(f"not a number: {text!r}") from exc
    if not d.is_finite():
        raise ValueError(f"not a finite stamp: {text!r}")
    return int((d * _NS_PER_S).to_integral_value())


# --------------------------------------------------------------------------- helpers
def _lines(path: Path) -> Iterator[tuple[int, list[str]]]:
    """1-based line number and whitespace-split fields of every non-blank, non-comment line."""
    try:
        fh = open(path, encoding="utf-8")
    except FileNotFoundError as exc:
        raise DatasetError(f"{path}: no such file") from exc
    except OSError as exc:
        raise DatasetError(f"{path}: cannot read ({exc})") from exc
    with fh:
        try:
            for i, raw in enumerate(fh, start=1):
                s = raw.strip()
                if not s or s.startswith("#"):
                    continue
                yield i, s.replace(",", " ").split()
        except UnicodeDecodeError as exc:
            raise DatasetError(f"{path}: not a text file ({exc})") from exc


def _floats(fields: list[str]) -> list[float] | None:
    try:
        vals = [float(f) for f in fields]
    except ValueError:
        return None
    return vals if all(math.isfinite(v) for v in vals) else None


def _skips(skips: SkipLog | None, strict: bool) -> SkipLog:
    if skips is None:
        return SkipLog(strict=strict)
    return skips


def _trajectory(stamps: list[int], p: list[list[float]], q: list[list[float]], parent: str,
                child: str) -> Trajectory:
    return Trajectory(np.asarray(stamps, dtype=np.int64).reshape(-1),
                      np.asarray(p, dtype=np.float64).reshape(-1, 3),
                      np.asarray(q, dtype=np.float64).reshape(-1, 4), parent, child)


# --------------------------------------------------------------------------- TUM
def read_tum(path: PathLike, *, strict: bool = False, skips: SkipLog | None = None,
             parent: str = "E", child: str = "O") -> Trajectory:
    """Read a TUM trajectory file ``stamp x y z qx qy qz qw``.

    Lines that are blank or start with ``#`` are ignored; commas are accepted as separators
    too. Each malformed line is skipped under one of these reasons (or raises in strict
    mode): ``"tum: wrong column count"``, ``"tum: bad number"``, ``"tum: zero quaternion"``,
    ``"tum: stamp not increasing"``. Quaternions are normalized and made canonical (w >= 0).

    A file that is not a TUM trajectory at all is an error, not a list of skips: when no
    line is a pose (a 7-column file, a JSON file), or when most lines go back in time (a
    reversed file), :class:`gpsvwo.errors.DatasetError` names the file, the first bad line
    and the problem.

    Args:
        path: the file.
        strict: raise :class:`gpsvwo.errors.DataFormatError` (``file:line: reason``) at the
            first bad line instead of skipping it. Ignored when ``skips`` is given (its own
            ``strict`` applies).
        skips: where to count skipped lines (a fresh :class:`SkipLog` when None).
        parent: parent frame name of the poses (``T_parent_child``).
        child: child frame name.

    Returns:
        the trajectory: stamps (N,) int64 ns, ``p_A_B`` (N, 3) m, ``q_A_B`` (N, 4) ``wxyz``.

    Raises:
        DatasetError: the file does not exist or is not text; no line of it is a pose;
            most of its stamps are not increasing.
        DataFormatError: a bad line in strict mode.
    """
    p = Path(path)
    log = _skips(skips, strict)
    stamps: list[int] = []
    pos: list[list[float]] = []
    quat: list[list[float]] = []
    where = str(p)
    n_lines = 0
    first_bad: dict[str, tuple[int, str]] = {}   # reason -> (line, detail), for the summary
    bad_count: dict[str, int] = {}

    def skip(reason: str, detail: str, line: int) -> None:
        first_bad.setdefault(reason, (line, detail))
        bad_count[reason] = bad_count.get(reason, 0) + 1
        log.skip(reason, detail, file=where, line=line)

    for line, fields in _lines(p):
        n_lines += 1
        if n_lines == 1 and fields[0][:1] in ("{", "["):  # not a trajectory: before any skip
            raise DatasetError(f"{where}: not a TUM trajectory: it looks like JSON (e.g. a "
                               f"run's metrics.json) from line {line}; {_TUM_LINE}")
        if len(fields) != 8:
            skip("tum: wrong column count", _column_detail(len(fields)), line)
            continue
        try:
            t = parse_stamp_ns(fields[0])
        except ValueError:
            skip("tum: bad number", f"stamp {fields[0]!r} is not a number", line)
            continue
        vals = _floats(fields[1:])
        if vals is None:
            skip("tum: bad number", "a pose field is not a finite number", line)
            continue
        x, y, z, qx, qy, qz, qw = vals
        n = math.sqrt(qx * qx + qy * qy + qz * qz + qw * qw)
        if n < 1e-9:
            skip("tum: zero quaternion", "the quaternion has zero norm", line)
            continue
        if stamps and t <= stamps[-1]:
            skip("tum: stamp not increasing",
                 f"stamp {fields[0]} is not after the previous pose's "
                 f"({format_stamp(stamps[-1])})", line)
            continue
        q = [qw / n, qx / n, qy / n, qz / n]
        if q[0] < 0.0:
            q = [-c for c in q]
        stamps.append(t)
        pos.append([x, y, z])
        quat.append(q)
    _check_tum_summary(where, n_lines, len(stamps), first_bad, bad_count)
    return _trajectory(stamps, pos, quat, parent, child)


_TUM_LINE = "a TUM line holds 8 fields: stamp x y z qx qy qz qw"


def _column_detail(n: int) -> str:
    """The skip detail of a TUM line with ``n`` fields."""
    hint = ""
    if n == 7:
        hint = " (one is missing: the stamp, or qw of 'stamp x y z qx qy qz'?)"
    elif n in (3, 4):
        hint = " (a position only, 'x y z' or 'stamp x y z'?)"
    return f"{_TUM_LINE}, this one has {n}{hint}"


def _check_tum_summary(where: str, n_lines: int, n_poses: int,
                       first_bad: dict[str, tuple[int, str]], bad_count: dict[str, int]
                       ) -> None:
    """Raise when the file as a whole is not a TUM trajectory (see :func:`read_tum`)."""
    if n_lines == 0:
        return
    back = bad_count.get("tum: stamp not increasing", 0)
    if back * 2 > n_lines:
        line, detail = first_bad["tum: stamp not increasing"]
        raise DatasetError(
            f"{where}: stamps are not increasing (reversed file?): {back} of its {n_lines} "
            f"lines are not later than the pose before them, the first at line {line} "
            f"({detail}); a TUM trajectory lists its poses in time order (sort it by the "
            "first column)")
    if n_poses > 0:
        return
    reason = max(bad_count, key=lambda k: (bad_count[k], k))
    line, detail = first_bad[reason]
    raise DatasetError(
        f"{where}: not a TUM trajectory: none of its {n_lines} lines is a pose"
        + f"; {bad_count[reason]} x {reason}, the first at line {line}: {detail}"
        + ("" if reason == "tum: wrong column count" else f" ({_TUM_LINE})"))


def write_tum(path: PathLike, trajectory: Trajectory, *, header: str | None = None) -> Path:
    """Write a TUM trajectory file that ``evo_ape tum`` reads.

    Format: an optional ``#`` header, then one line per pose
    ``stamp x y z qx qy qz qw`` with the stamp in seconds with 9 decimals (exact from the
    int ns), positions in metres and the quaternion ``qx qy qz qw`` (Hamilton), all
    floats at full precision (``repr``).

    Args:
        path: output file (parent folders are created).
        trajectory: the poses ``T_A_B``.
        header: comment text; every line is written prefixed with ``# ``. Default: a line
            naming the format and the frames.

    Returns:
        the path written.
    """
    out = Path(path)
    out.parent.mkdir(parents=True, exist_ok=True)
    if header is None:
        header = (f"T_{trajectory.parent}_{trajectory.child}: "
                  "stamp[s] x[m] y[m] z[m] qx qy qz qw (Hamilton)")
    q = np.asarray(trajectory.q_A_B, dtype=np.float64)
    p = np.asarray(trajectory.p_A_B, dtype=np.float64)
    with open(out, "w", encoding="utf-8", newline="\n") as fh:
        for h in header.splitlines():
            fh.write(f"# {h}\n")
        for k in range(len(trajectory)):
            w, x, y, z = q[k]
            fields = (repr(float(v)) for v in (p[k, 0], p[k, 1], p[k, 2], x, y, z, w))
            fh.write(format_stamp(int(trajectory.stamps_ns[k])) + " " + " ".join(fields) + "\n")
    return out


# --------------------------------------------------------------------------- KITTI
def _kitti_stamps(stamps_ns: ArrayLike | PathLike | None, rate_hz: float | None,
                  t0_ns: int, n: int) -> NDArray[np.int64]:
    if stamps_ns is not None and rate_hz is not None:
        raise DatasetError("give either stamps_ns or rate_hz for a KITTI pose file, not both")
    if isinstance(stamps_ns, str | os.PathLike):
        times: list[int] = []
        tp = Path(stamps_ns)
        for line, fields in _lines(tp):
            try:
                times.append(parse_stamp_ns(fields[0]))
            except ValueError as exc:
                raise DatasetError(f"{tp}:{line}: bad stamp {fields[0]!r}") from exc
        return np.asarray(times, dtype=np.int64) + int(t0_ns)
    if stamps_ns is not None:
        a = np.asarray(stamps_ns)
        if a.ndim != 1 or (a.size and not np.issubdtype(a.dtype, np.integer)):
            raise DatasetError(f"stamps_ns must be a 1-D integer array (ns), got {a.dtype} "
                               f"shape {a.shape}")
        return a.astype(np.int64)
    if rate_hz is None:
        raise DatasetError("a KITTI pose file has no stamps: give stamps_ns (array or "
                           "times file) or rate_hz")
    if not (math.isfinite(rate_hz) and rate_hz > 0):
        raise DatasetError(f"rate_hz must be finite and > 0, got {rate_hz}")
    return int(t0_ns) + np.round(np.arange(n) * (_NS_PER_S / rate_hz)).astype(np.int64)


def read_kitti(path: PathLike, stamps_ns: ArrayLike | PathLike | None = None, *,
               rate_hz: float | None = None, t0_ns: int = 0, strict: bool = False,
               skips: SkipLog | None = None, parent: str = "E",
               child: str = "O") -> Trajectory:
    """Read a KITTI odometry pose file: 12 numbers per line, the row-major 3x4 ``[R | t]``.

    Stamps come from ``stamps_ns`` (one per pose line, in order) or from ``rate_hz``
    (``t0_ns + k / rate_hz``). A skipped line drops its stamp too, so the stamps stay paired
    with their poses. Rotations are projected onto SO(3); skip reasons:
    ``"kitti: wrong column count"``, ``"kitti: bad number"``, ``"kitti: not a rotation"``.

    Args:
        path: the pose file.
        stamps_ns: (N,) int ns stamps, or the path of a KITTI ``times.txt`` (seconds per
            line, ``t0_ns`` is added).
        rate_hz: frame rate, when there are no stamps (KITTI odometry: 10 Hz).
        t0_ns: stamp of the first pose with ``rate_hz``; offset of a times file.
        strict: raise at the first bad line (see :func:`read_tum`).
        skips: where to count skipped lines.
        parent: parent frame name.
        child: child frame name.

    Returns:
        the trajectory.

    Raises:
        DatasetError: missing file, no stamps given, a stamp count that differs from the
            number of pose lines, or stamps that do not increase.
        DataFormatError: a bad line in strict mode.
    """
    p = Path(path)
    log = _skips(skips, strict)
    where = str(p)
    rows: list[tuple[int, list[float] | None]] = []
    for line, fields in _lines(p):
        if len(fields) != 12:
            log.skip("kitti: wrong column count", f"expected 12 fields, got {len(fields)}",
                     file=where, line=line)
            rows.append((line, None))
            continue
        vals = _floats(fields)
        if vals is None:
            log.skip("kitti: bad number", "a field is not a finite number", file=where,
                     line=line)
            rows.append((line, None))
            continue
        M = np.asarray(vals).reshape(3, 4)
        if np.max(np.abs(M[:, :3].T @ M[:, :3] - np.eye(3))) > _ROTATION_TOL \
                or np.linalg.det(M[:, :3]) <= 0:
            log.skip("kitti: not a rotation", "the 3x3 block is not a rotation matrix",
                     file=where, line=line)
            rows.append((line, None))
            continue
        rows.append((line, vals))
    stamps = _kitti_stamps(stamps_ns, rate_hz, t0_ns, len(rows))
    if stamps.shape[0] != len(rows):
        raise DatasetError(f"{p}: {len(rows)} pose lines but {stamps.shape[0]} stamps")
    if stamps.size > 1 and np.any(np.diff(stamps) <= 0):
        raise DatasetError(f"{p}: the stamps of the poses do not increase")
    keep_t: list[int] = []
    pos: list[list[float]] = []
    quat: list[list[float]] = []
    for k, (_, vals) in enumerate(rows):
        if vals is None:
            continue
        M = np.asarray(vals).reshape(3, 4)
        keep_t.append(int(stamps[k]))
        pos.append([float(v) for v in M[:, 3]])
        quat.append([float(v) for v in quat_from_rot(project_to_so3(M[:, :3]))])
    return _trajectory(keep_t, pos, quat, parent, child)


def write_kitti(path: PathLike, trajectory: Trajectory, *,
                times_path: PathLike | None = None) -> Path:
    """Write a KITTI pose file (row-major 3x4 ``[R | t]`` per line, ``repr`` floats).

    Args:
        path: the pose file.
        trajectory: the poses.
        times_path: when given, also write the stamps there (seconds, 9 decimals, one per
            line), as KITTI's ``times.txt``.

    Returns:
        the pose-file path.
    """
    out = Path(path)
    out.parent.mkdir(parents=True, exist_ok=True)
    with open(out, "w", encoding="utf-8", newline="\n") as fh:
        for k in range(len(trajectory)):
            M = np.column_stack([rot_from_quat(trajectory.q_A_B[k]), trajectory.p_A_B[k]])
            fh.write(" ".join(repr(float(v)) for v in M.reshape(12)) + "\n")
    if times_path is not None:
        tp = Path(times_path)
        tp.parent.mkdir(parents=True, exist_ok=True)
        tp.write_text("".join(format_stamp(int(s)) + "\n" for s in trajectory.stamps_ns),
                      encoding="utf-8")
    return out
