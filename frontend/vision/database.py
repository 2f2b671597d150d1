"""Feature database: track id -> its observations (stamp, undistorted normalized xy, raw pixel).

The tracker writes it (``add`` once per frame), a back-end reads it (OpenVINS's
``FeatureDatabase``): which tracks ended at this keyframe, which are long enough to use, and
``remove`` once they have been used. Each track stores its observations in growing numpy
buffers. Memory stays bounded on arbitrarily long drives by three optional limits applied at
every ``add``: an age window (``max_age_ns``), a number of tracks (``max_tracks``; finished
tracks are evicted first, the longest-unseen first) and a number of observations per track
(``max_observations``; the oldest are dropped, like a sliding clone window).
"""

from __future__ import annotations

from collections.abc import Iterable, Iterator
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from gpsvwo.frontend.events import FeatureObservations

F64 = NDArray[np.float64]
I64 = NDArray[np.int64]


@dataclass(frozen=True, eq=False)
class Track:
    """All stored observations of one track, oldest first.

    Attributes:
        track_id: the id.
        stamps_ns: (n,) int64 stamps, increasing, ns.
        xn: (n, 2) undistorted normalized coordinates ``(X/Z, Y/Z)``.
        uv_px: (n, 2) raw (distorted) pixels, px.
    """

    track_id: int
    stamps_ns: I64
    xn: F64
    uv_px: F64

    def __len__(self) -> int:
        return int(self.stamps_ns.shape[0])


class _Buffer:
    """Growing storage of one track: stamps (cap,) and [xn, uv] (cap, 4), live part [lo, hi)."""

    __slots__ = ("data", "hi", "lo", "stamps")

    def __init__(self, capacity: int = 8) -> None:
        self.stamps = np.empty(capacity, np.int64)
        self.data = np.empty((capacity, 4), np.float64)
        self.lo = 0
        self.hi = 0

    def __len__(self) -> int:
        return self.hi - self.lo

    def append(self, stamp_ns: int, row: F64) -> None:
        if self.hi == self.stamps.shape[0]:
            n = self.hi - self.lo
            cap = max(8, 2 * n)
            stamps = np.empty(cap, np.int64)
            data = np.empty((cap, 4), np.float64)
            stamps[:n] = self.stamps[self.lo:self.hi]
            data[:n] = self.data[self.lo:self.hi]
            self.stamps, self.data, self.lo, self.hi = stamps, data, 0, n
        self.stamps[self.hi] = stamp_ns
        self.data[self.hi] = row
        self.hi += 1

    def first_stamp(self) -> int:
        return int(self.stamps[self.lo])

    def drop_before(self, stamp_ns: int) -> None:
        k = int(np.searchsorted(self.stamps[self.lo:self.hi], stamp_ns, side="left"))
        self.lo += k

    def keep_last(self, n: int) -> None:
        if self.hi - self.lo > n:
            self.lo = self.hi - n

    def nbytes(self) -> int:
        return int(self.stamps.nbytes + self.data.nbytes)


class FeatureDatabase:
    """Observations of every track, with the queries a back-end needs and bounded memory.

    Args:
        max_tracks: most tracks kept (None: unbounded). When exceeded after an ``add``,
            finished tracks go first (the longest-unseen first), then the oldest live ones.
        max_age_ns: observations older than ``latest stamp - max_age_ns`` are discarded at each
            ``add`` (None: kept).
        max_observations: most observations kept per track; older ones are dropped (None: all).
    """

    def __init__(self, *, max_tracks: int | None = 20000, max_age_ns: int | None = None,
                 max_observations: int | None = None) -> None:
        for name, v in (("max_tracks", max_tracks), ("max_age_ns", max_age_ns),
                        ("max_observations", max_observations)):
            if v is not None and v < 1:
                raise ValueError(f"{name} must be >= 1 or None, got {v}")
        self.max_tracks = max_tracks
        self.max_age_ns = max_age_ns
        self.max_observations = max_observations
        self._tracks: dict[int, _Buffer] = {}
        self._last_seen: dict[int, int] = {}  # insertion order = order of last sighting
        self._latest_ids: I64 = np.zeros(0, np.int64)
        self._latest_stamp: int | None = None

    # ------------------------------------------------------------------ writing
    def add(self, obs: FeatureObservations) -> None:
        """Append one frame's observations (frames must come in increasing stamp order).

        Raises:
            ValueError: the stamp does not increase, a track id repeats, or shapes disagree.
        """
        stamp = int(obs.stamp_ns)
        if self._latest_stamp is not None and stamp <= self._latest_stamp:
            raise ValueError(f"stamp {stamp} does not increase (latest {self._latest_stamp})")
        ids = np.asarray(obs.track_ids, dtype=np.int64)
        k = ids.shape[0]
        if obs.xn.shape != (k, 2) or obs.uv_px.shape != (k, 2):
            raise ValueError(f"xn {obs.xn.shape} and uv_px {obs.uv_px.shape} must be ({k}, 2)")
        if np.unique(ids).shape[0] != k:
            raise ValueError("track ids repeat within one frame")
        rows = np.concatenate([obs.xn, obs.uv_px], axis=1)
        tracks, last_seen = self._tracks, self._last_seen
        for i, tid in enumerate(ids.tolist()):
            buf = tracks.get(tid)
            if buf is None:
                buf = tracks[tid] = _Buffer()
            buf.append(stamp, rows[i])
            last_seen.pop(tid, None)
            last_seen[tid] = stamp
        self._latest_ids = ids.copy()
        self._latest_stamp = stamp
        self._enforce_bounds()

    def remove(self, ids: Iterable[int] | ArrayLike) -> int:
        """Forget these tracks (e.g. once a back-end has used them); unknown ids are ignored.

        Returns:
            how many tracks were removed.
        """
        n = 0
        for tid in np.asarray(ids, dtype=np.int64).ravel().tolist():
            if self._tracks.pop(tid, None) is not None:
                self._last_seen.pop(tid, None)
                n += 1
        return n

    def discard_before(self, stamp_ns: int) -> None:
        """Drop every observation older than ``stamp_ns``; tracks left empty are removed."""
        empty: list[int] = []
        for tid, buf in self._tracks.items():
            if buf.first_stamp() < stamp_ns:
                buf.drop_before(stamp_ns)
                if len(buf) == 0:
                    empty.append(tid)
        self.remove(empty)

    def clear(self) -> None:
        """Forget everything."""
        self._tracks.clear()
        self._last_seen.clear()
        self._latest_ids = np.zeros(0, np.int64)
        self._latest_stamp = None

    # ------------------------------------------------------------------ reading
    def __len__(self) -> int:
        return len(self._tracks)

    def __contains__(self, track_id: object) -> bool:
        return track_id in self._tracks

    def __iter__(self) -> Iterator[int]:
        return iter(list(self._tracks))

    @property
    def latest_stamp_ns(self) -> int | None:
        """Stamp of the latest frame added, ns (None before the first)."""
        return self._latest_stamp

    def track(self, track_id: int) -> Track:
        """The stored observations of one track (copies).

        Raises:
            KeyError: unknown (or removed) track id.
        """
        buf = self._tracks.get(int(track_id))
        if buf is None:
            raise KeyError(f"no track {track_id} in the feature database")
        sl = slice(buf.lo, buf.hi)
        return Track(int(track_id), buf.stamps[sl].copy(), buf.data[sl, :2].copy(),
                     buf.data[sl, 2:].copy())

    def length(self, track_id: int) -> int:
        """Number of stored observations of a track (0 when unknown)."""
        buf = self._tracks.get(int(track_id))
        return 0 if buf is None else len(buf)

    def ids(self) -> I64:
        """(T,) ids of every stored track, ascending."""
        return np.sort(np.fromiter(self._tracks, np.int64, len(self._tracks)))

    def live(self) -> I64:
        """(L,) ids seen in the latest frame (still stored), ascending."""
        keep = [t for t in self._latest_ids.tolist() if t in self._tracks]
        return np.sort(np.asarray(keep, dtype=np.int64))

    def last_seen_ns(self, track_id: int) -> int:
        """Stamp of the latest observation of a track, ns.

        Raises:
            KeyError: unknown track id.
        """
        try:
            return self._last_seen[int(track_id)]
        except KeyError:
            raise KeyError(f"no track {track_id} in the feature database") from None

    def lost(self) -> I64:
        """(L,) ids of stored tracks not seen in the latest frame (their sequence is complete)."""
        latest = self._latest_stamp
        out = [t for t, s in self._last_seen.items() if s != latest]
        return np.sort(np.asarray(out, dtype=np.int64))

    def lost_since(self, stamp_ns: int) -> I64:
        """(L,) tracks lost after ``stamp_ns``: last seen at or after it, not in the latest frame.

        At a keyframe, ``lost_since(previous_keyframe_stamp)`` gives the tracks that ended in
        between (the ones an MSCKF update uses).
        """
        latest = self._latest_stamp
        out = [t for t, s in self._last_seen.items() if stamp_ns <= s and s != latest]
        return np.sort(np.asarray(out, dtype=np.int64))

    def longer_than(self, n: int) -> I64:
        """(L,) ids of tracks with more than ``n`` stored observations, ascending."""
        out = [t for t, b in self._tracks.items() if b.hi - b.lo > n]
        return np.sort(np.asarray(out, dtype=np.int64))

    @property
    def n_observations(self) -> int:
        """Observations stored over all tracks."""
        return int(sum(len(b) for b in self._tracks.values()))

    def nbytes(self) -> int:
        """Bytes held by the numpy buffers (Python object overhead not included)."""
        return int(sum(b.nbytes() for b in self._tracks.values()))

    # ------------------------------------------------------------------ bounds
    def _enforce_bounds(self) -> None:
        latest = self._latest_stamp
        assert latest is not None
        if self.max_observations is not None:
            for tid in self._latest_ids.tolist():
                self._tracks[tid].keep_last(self.max_observations)
        if self.max_age_ns is not None:
            cutoff = latest - self.max_age_ns
            # tracks last seen before the cutoff are empty after the cut: drop them whole
            stale: list[int] = []
            for tid, s in self._last_seen.items():
                if s >= cutoff:
                    break
                stale.append(tid)
            self.remove(stale)
            # every remaining track was seen at or after the cutoff; only those whose first
            # observation predates it need a cut (newest-seen first; all are >= cutoff now)
            for tid in reversed(self._last_seen):
                buf = self._tracks[tid]
                if buf.first_stamp() < cutoff:
                    buf.drop_before(cutoff)
        if self.max_tracks is not None and len(self._tracks) > self.max_tracks:
            excess = len(self._tracks) - self.max_tracks
            # _last_seen is ordered by last sighting: the first entries were unseen longest
            victims: list[int] = []
            for tid in self._last_seen:
                if len(victims) >= excess:
                    break
                victims.append(tid)
            self.remove(victims)
