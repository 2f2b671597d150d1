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
from pathlib import Path
from types import TracebackType
from typing import TextIO

import numpy as np

from frontend.events import FeatureObservations
from frontend.vision.camera import CameraModel
from frontend.vision.klt import KltStats
from gpsvwo.errors import DataFormatError, DatasetError
from gpsvwo.types import Image

log = logging.getLogger("frontend.vision")

#: Where a KAIST-format sequence keeps the side file.
FEATURES_CSV = Path("simulation") / "features.csv"

_Row = tuple[int, int, float, float, int]  # t_ns, id, u, v, line


class SimTracker:
    """Replay simulated feature tracks frame by frame.

    Args:
        features_csv: the side file (``<seq>/simulation/features.csv``).
        camera: the camera model, for the undistorted normalized coordinates.
        strict: raise :class:`DataFormatError` at the first bad row instead of skipping it.
        tolerance_ns: a row belongs to a requested stamp when ``|t - stamp| <= tolerance_ns``.
        max_logged: warnings logged per skip reason (the rest are only counted).

    Attributes:
        skips: counts of skipped rows by reason.
        skip_examples: the first messages (``file:line: reason: detail``) per reason.
        last_stats: :class:`KltStats` of the latest call (no RANSAC: ``inlier_ratio`` NaN).

    Raises:
        DatasetError: the file does not exist.
    """

    def __init__(self, features_csv: str | Path, camera: CameraModel, *, strict: bool = False,
                 tolerance_ns: int = 0, max_logged: int = 5) -> None:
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
        self.skips: Counter[str] = Counter()
        self.skip_examples: dict[str, list[str]] = {}
        self.last_stats: KltStats | None = None
        self._fh: TextIO | None = None
        self._rows: Iterator[_Row] | None = None
        self._pending: _Row | None = None
        self._last_request: int | None = None
        self._prev_ids: set[int] = set()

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
        ids: list[int] = []
        uv: list[tuple[float, float]] = []
        seen: set[int] = set()
        lo, hi = stamp - self.tolerance_ns, stamp + self.tolerance_ns
        while True:
            row = self._peek()
            if row is None or row[0] > hi:
                break
            self._pending = None
            t, tid, u, v, line = row
            if t < lo:
                continue
            if tid in seen:
                self._skip("features: repeated landmark id in one frame",
                           f"landmark {tid} appears twice at t={t}", line)
                continue
            seen.add(tid)
            ids.append(tid)
            uv.append((u, v))
        if not ids:
            obs = FeatureObservations.empty(stamp)
        else:
            uv_arr = np.asarray(uv, dtype=np.float64)
            obs = FeatureObservations(stamp, np.asarray(ids, dtype=np.int64), uv_arr,
                                      self.camera.undistort(uv_arr))
        n_tracked = len(seen & self._prev_ids)
        self.last_stats = KltStats(stamp, n_tracked, len(ids) - n_tracked,
                                   len(self._prev_ids - seen), 0, 0, float("nan"),
                                   (time.perf_counter() - t0) * 1e3)
        self._prev_ids = seen
        return obs

    def frames(self) -> Iterator[FeatureObservations]:
        """Every frame of the file in order (for tools that have no image stamps)."""
        self._rewind()
        while True:
            row = self._peek()
            if row is None:
                return
            yield self.process(row[0])

    def close(self) -> None:
        """Close the file (a later call reopens it)."""
        if self._fh is not None:
            self._fh.close()
        self._fh = None
        self._rows = None
        self._pending = None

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
        self._prev_ids = set()

    def _peek(self) -> _Row | None:
        if self._pending is None:
            if self._rows is None:
                self._rows = self._read()
            self._pending = next(self._rows, None)
        return self._pending

    def _skip(self, reason: str, detail: str, line: int) -> None:
        err = DataFormatError(f"{reason}: {detail}", file=str(self.path), line=line)
        if self.strict:
            raise err
        self.skips[reason] += 1
        ex = self.skip_examples.setdefault(reason, [])
        if len(ex) < self.max_logged:
            ex.append(str(err))
            log.warning("skipped %s", err)

    def _read(self) -> Iterator[_Row]:
        self._fh = open(self.path, encoding="utf-8", newline="")
        last_t: int | None = None
        for lineno, raw in enumerate(self._fh, start=1):
            text = raw.strip()
            if not text or text.startswith("#"):
                continue
            cols = [c.strip() for c in text.split(",")]
            if lineno == 1 and cols and cols[0].lower().startswith("t"):
                continue  # header
            if len(cols) != 4:
                self._skip("features: wrong column count",
                           f"expected 4 columns (t_ns,landmark_id,u_px,v_px), got {len(cols)}",
                           lineno)
                continue
            try:
                t = int(cols[0])
                tid = int(cols[1])
            except ValueError:
                self._skip("features: bad integer", f"t_ns {cols[0]!r} / landmark_id "
                           f"{cols[1]!r} are not integers", lineno)
                continue
            try:
                u = float(cols[2])
                v = float(cols[3])
            except ValueError:
                self._skip("features: bad number", f"u/v {cols[2]!r}, {cols[3]!r}", lineno)
                continue
            if not (math.isfinite(u) and math.isfinite(v)):
                self._skip("features: non-finite value", f"u={u}, v={v}", lineno)
                continue
            if last_t is not None and t < last_t:
                self._skip("features: stamp decreases", f"{t} after {last_t}", lineno)
                continue
            last_t = t
            yield t, tid, u, v, lineno
        self._fh.close()
        self._fh = None
