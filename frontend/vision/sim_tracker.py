"""Simulated tracker: the KLT tracker's interface, fed by the simulator's feature side file.

OpenVINS's ``TrackSIM`` next to ``TrackKLT``: every back-end test can run without pixels. The
file is ``<sequence>/simulation/features.csv`` with rows ``t_ns,landmark_id,u_px,v_px``
(noisy raw, i.e. distorted, pixels; the landmark id is the track id), grouped by increasing
``t_ns``; an optional header line and ``#`` comments are ignored. The file is streamed: each
:meth:`SimTracker.process` call reads forward only as far as the requested stamp, so a 12 km
file never sits in memory.

A malformed row is skipped and counted under a short reason with its file and 1-based line
(logged for the first few); with ``strict=True`` it raises
:class:`gpsvwo.errors.DataFormatError` instead.
"""

from __future__ import annotations

import logging
import math
import time
from collections import Counter
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path
from types import TracebackType
from typing import TextIO

import numpy as np
from numpy.typing import NDArray

from gpsvwo.errors import DataFormatError, DatasetError
from gpsvwo.frontend.events import FeatureObservations
from gpsvwo.frontend.vision.camera import CameraModel
from gpsvwo.frontend.vision.klt import KltStats
from gpsvwo.types import Image

log = logging.getLogger("gpsvwo.frontend.vision")

#: Where a KAIST-format sequence keeps the side file.
FEATURES_CSV = Path("simulation") / "features.csv"
#: Bytes of the feature file parsed at a time (about 20 000 rows).
_CHUNK_BYTES = 1 << 20


class SimTracker:
    """Replay simulated feature tracks frame by frame.

    Args:
        features_csv: the side file (``<seq>/simulation/features.csv``).
        camera: the camera model, for the undistorted normalized coordinates.
        strict: raise :class:`DataFormatError` at the first bad row instead of skipping it.
        tolerance_ns: a row belongs to a requested stamp when ``|t - stamp| <= tolerance_ns``.
        max_logged: warnings logged per skip reason (the rest are only counted).
        chunk_bytes: bytes of the file parsed at a time (a block with a bad line is read line
            by line); what is read does not depend on it.

    Attributes:
        skips: counts of skipped rows by reason.
        skip_examples: the first messages (``file:line: reason: detail``) per reason.
        last_stats: :class:`KltStats` of the latest call (no RANSAC: ``inlier_ratio`` NaN).

    Raises:
        DatasetError: the file does not exist.
    """

    def __init__(self, features_csv: str | Path, camera: CameraModel, *, strict: bool = False,
                 tolerance_ns: int = 0, max_logged: int = 5,
                 chunk_bytes: int = _CHUNK_BYTES) -> None:
        self.path = Path(features_csv)
        if not self.path.is_file():
            raise DatasetError(f"{self.path}: no simulated feature file (expected rows "
                               "t_ns,landmark_id,u_px,v_px)")
        if tolerance_ns < 0:
            raise ValueError(f"tolerance_ns must be >= 0, got {tolerance_ns}")
        self.camera = camera
        self.strict = strict
        self.tolerance_ns = int(tolerance_ns)
        self.max_logged = max_logged
        self.chunk_bytes = int(chunk_bytes)
        self.skips: Counter[str] = Counter()
        self.skip_examples: dict[str, list[str]] = {}
        self.last_stats: KltStats | None = None
        self._fh: TextIO | None = None
        self._buf = _Rows.empty()       # rows read and not yet passed (from self._pos on)
        self._pos = 0
        self._lineno = 0                # lines read so far
        self._last_t: int | None = None  # stamp of the last good row read
        self._eof = False
        #: skips found while reading, reported when the reader passes them (``process``
        #: then behaves as if it read row by row): (buffer index of the next good row,
        #: line, reason, detail)
        self._deferred: list[tuple[int, int, str, str]] = []
        self._last_request: int | None = None
        self._prev_ids = np.zeros(0, dtype=np.int64)

    @classmethod
    def for_sequence(cls, sequence: str | Path, camera: CameraModel, **kwargs: object
                     ) -> SimTracker:
        """The tracker of a KAIST-format sequence folder (``<seq>/simulation/features.csv``)."""
        return cls(Path(sequence) / FEATURES_CSV, camera, **kwargs)  # type: ignore[arg-type]

    # ------------------------------------------------------------------ public
    def process(self, stamp_ns: int, image: Image | None = None) -> FeatureObservations:
        """The simulated observations at ``stamp_ns`` (the image, if any, is ignored).

        Stamps are expected in increasing order; asking for an earlier stamp rereads the file
        from the start. Rows with stamps between two requests are passed over.

        Returns:
            the observations whose row stamp is within ``tolerance_ns`` of ``stamp_ns``
            (empty when there are none).

        Raises:
            DataFormatError: a bad row in strict mode.
        """
        t0 = time.perf_counter()
        stamp = int(stamp_ns)
        if self._last_request is not None and stamp < self._last_request:
            self._rewind()
        self._last_request = stamp
        lo, hi = stamp - self.tolerance_ns, stamp + self.tolerance_ns
        buf = self._buffer_through(hi)
        i0 = self._pos + int(np.searchsorted(buf.t[self._pos:], lo, side="left"))
        i1 = self._pos + int(np.searchsorted(buf.t[self._pos:], hi, side="right"))
        ids, uv = buf.ids[i0:i1], buf.uv[i0:i1]
        first = np.unique(ids, return_index=True)[1]
        repeats = ([] if first.size == ids.size else
                   [i0 + k for k in sorted(set(range(ids.size)) - set(first.tolist()))])
        self._report_through(i1, repeats)
        self._pos = i1
        if repeats:
            keep = np.sort(first)
            ids, uv = ids[keep], uv[keep]
        if not ids.size:
            obs = FeatureObservations.empty(stamp)
        else:
            uv_arr = np.array(uv, dtype=np.float64)
            obs = FeatureObservations(stamp, ids.copy(), uv_arr, self.camera.undistort(uv_arr))
        n_tracked = int(np.isin(ids, self._prev_ids, assume_unique=True).sum())
        self.last_stats = KltStats(stamp, n_tracked, int(ids.size) - n_tracked,
                                   int(self._prev_ids.size) - n_tracked, 0, 0, float("nan"),
                                   (time.perf_counter() - t0) * 1e3)
        self._prev_ids = ids
        return obs

    def frames(self) -> Iterator[FeatureObservations]:
        """Every frame of the file in order (for tools that have no image stamps)."""
        self._rewind()
        while True:
            buf = self._buffer_through(None)
            if self._pos >= buf.t.size:
                self._report_through(self._pos, [])
                return
            yield self.process(int(buf.t[self._pos]))

    def close(self) -> None:
        """Close the file (a later call reopens it)."""
        if self._fh is not None:
            self._fh.close()
        self._fh = None
        self._buf = _Rows.empty()
        self._pos = 0
        self._lineno = 0
        self._last_t = None
        self._eof = False
        self._deferred = []

    def __enter__(self) -> SimTracker:
        return self

    def __exit__(self, exc_type: type[BaseException] | None, exc: BaseException | None,
                 tb: TracebackType | None) -> None:
        self.close()

    def skipped_total(self) -> int:
        """Rows skipped so far."""
        return int(sum(self.skips.values()))

    # ------------------------------------------------------------------ reading
    def _rewind(self) -> None:
        self.close()
        self._last_request = None
        self._prev_ids = np.zeros(0, dtype=np.int64)

    def _skip(self, reason: str, detail: str, line: int) -> None:
        err = DataFormatError(f"{reason}: {detail}", file=str(self.path), line=line)
        if self.strict:
            raise err
        self.skips[reason] += 1
        ex = self.skip_examples.setdefault(reason, [])
        if len(ex) < self.max_logged:
            ex.append(str(err))
            log.warning("skipped %s", err)

    def _report_through(self, i_next: int, repeats: list[int]) -> None:
        """Report, in file order, the skips a row-by-row reader meets before it peeks the
        row at buffer index ``i_next``: bad lines read before it, and ``repeats`` (buffer
        indices of repeated landmark ids in the frame being returned)."""
        items = [(line, reason, detail) for i, line, reason, detail in self._deferred
                 if i <= i_next]
        if not items and not repeats:
            return
        self._deferred = [d for d in self._deferred if d[0] > i_next]
        buf = self._buf
        items += [(int(buf.line[k]), "features: repeated landmark id in one frame",
                   f"landmark {int(buf.ids[k])} appears twice at t={int(buf.t[k])}")
                  for k in repeats]
        for line, reason, detail in sorted(items):
            self._skip(reason, detail, line)

    def _buffer_through(self, hi: int | None) -> _Rows:
        """The buffer, read on until it holds a row after ``hi`` (None: one row past
        ``self._pos``) or the file ends. Rows already passed are dropped first."""
        if self._pos and self._pos >= self._buf.t.size // 2:
            self._buf = self._buf.tail(self._pos)
            self._deferred = [(i - self._pos, *rest) for i, *rest in self._deferred]
            self._pos = 0
        while not self._eof:
            t = self._buf.t
            if t.size > self._pos and (t[-1] > hi if hi is not None else True):
                break
            self._read_chunk()
        return self._buf

    def _read_chunk(self) -> None:
        """Parse the next block of lines into the buffer (numpy's parser; a block with any
        bad line, comment, blank or decreasing stamp goes through :meth:`_parse_lines`)."""
        if self._fh is None:
            self._fh = open(self.path, encoding="utf-8", newline="")
        lines = self._fh.readlines(self.chunk_bytes)
        if not lines:
            self._eof = True
            self._fh.close()
            self._fh = None
            return
        first_line = self._lineno + 1
        self._lineno += len(lines)
        if first_line == 1 and lines[0].strip().lower().startswith("t"):
            lines, first_line = lines[1:], 2    # the header
        rows = self._parse_fast(lines, first_line)
        if rows is None:
            rows = self._parse_lines(lines, first_line)
        if rows.t.size:
            self._last_t = int(rows.t[-1])
        self._buf = self._buf.append(rows)

    def _parse_fast(self, lines: list[str], first_line: int) -> _Rows | None:
        """The block as arrays when every line is a good row; None otherwise."""
        if not lines:
            return _Rows.empty()
        try:     # no comment character: a line that Python's int()/float() reject fails here
            a = np.loadtxt(lines, delimiter=",", dtype=_ROW_DTYPE, comments=None, ndmin=1)
        except (ValueError, OverflowError):
            return None
        if a.size != len(lines):        # blank lines were dropped
            return None
        t = a["t"]
        uv = np.column_stack((a["u"], a["v"]))
        if not np.isfinite(uv).all() or (t.size > 1 and (np.diff(t) < 0).any()) or (
                self._last_t is not None and t[0] < self._last_t):
            return None
        return _Rows(t, a["id"], uv, np.arange(first_line, first_line + len(lines)))

    def _parse_lines(self, lines: list[str], first_line: int) -> _Rows:
        """The block line by line: bad lines are deferred skips (file, line, reason)."""
        t_out: list[int] = []
        id_out: list[int] = []
        uv_out: list[tuple[float, float]] = []
        line_out: list[int] = []
        base = self._buf.t.size        # buffer index the next good row will get
        last_t = self._last_t

        def bad(reason: str, detail: str) -> None:
            self._deferred.append((base + len(t_out), lineno, reason, detail))

        for lineno, raw in enumerate(lines, start=first_line):
            text = raw.strip()
            if not text or text.startswith("#"):
                continue
            cols = [c.strip() for c in text.split(",")]
            if len(cols) != 4:
                bad("features: wrong column count",
                    f"expected 4 columns (t_ns,landmark_id,u_px,v_px), got {len(cols)}")
                continue
            try:
                t = int(cols[0])
                tid = int(cols[1])
                if not (_I64_MIN <= t <= _I64_MAX and _I64_MIN <= tid <= _I64_MAX):
                    raise ValueError
            except ValueError:
                bad("features: bad integer", f"t_ns {cols[0]!r} / landmark_id {cols[1]!r} "
                    "are not integers")
                continue
            try:
                u = float(cols[2])
                v = float(cols[3])
            except ValueError:
                bad("features: bad number", f"u/v {cols[2]!r}, {cols[3]!r}")
                continue
            if not (math.isfinite(u) and math.isfinite(v)):
                bad("features: non-finite value", f"u={u}, v={v}")
                continue
            if last_t is not None and t < last_t:
                bad("features: stamp decreases", f"{t} after {last_t}")
                continue
            last_t = t
            t_out.append(t)
            id_out.append(tid)
            uv_out.append((u, v))
            line_out.append(lineno)
        return _Rows(np.array(t_out, dtype=np.int64), np.array(id_out, dtype=np.int64),
                     np.array(uv_out, dtype=np.float64).reshape(-1, 2),
                     np.array(line_out, dtype=np.int64))


_I64_MIN, _I64_MAX = int(np.iinfo(np.int64).min), int(np.iinfo(np.int64).max)
_ROW_DTYPE = np.dtype([("t", np.int64), ("id", np.int64), ("u", np.float64), ("v", np.float64)])


@dataclass(frozen=True)
class _Rows:
    """Good rows of the feature file: stamps, landmark ids, (n, 2) raw pixels, file lines."""

    t: NDArray[np.int64]
    ids: NDArray[np.int64]
    uv: NDArray[np.float64]
    line: NDArray[np.int64]

    @classmethod
    def empty(cls) -> _Rows:
        z = np.zeros(0, dtype=np.int64)
        return cls(z, z, np.zeros((0, 2)), z)

    def tail(self, start: int) -> _Rows:
        return _Rows(self.t[start:], self.ids[start:], self.uv[start:], self.line[start:])

    def append(self, other: _Rows) -> _Rows:
        if not self.t.size:
            return other
        return _Rows(np.concatenate((self.t, other.t)), np.concatenate((self.ids, other.ids)),
                     np.concatenate((self.uv, other.uv)),
                     np.concatenate((self.line, other.line)))
