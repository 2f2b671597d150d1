"""Running statistics of a tracker over a sequence: tracks per frame, track lengths, RANSAC, time.

Library half of ``gpsvwo track``: feed every frame's :class:`FeatureObservations` (and the
tracker's per-frame stats when it has them) to :class:`TrackingSummary.add`; memory grows
with the number of *finished* tracks only as one int32 each, so a 12 km drive is fine.
"""

from __future__ import annotations

import math
from array import array
from dataclasses import dataclass
from typing import Any

import numpy as np

from gpsvwo.frontend.events import FeatureObservations


@dataclass(frozen=True)
class TrackingReport:
    """The summary of a tracking run.

    Attributes:
        frames: frames processed.
        tracks_per_frame_median: median number of features per frame.
        track_length_median: median length, frames, of the tracks matched at least once (two
            or more observations; a corner detected and never found again is not a track).
            Tracks still alive at the end count with their length so far.
        track_length_median_all: the same over every track, single observations included.
        track_length_median_weighted: median over all observations of the length of the track
            they belong to (how long the typical feature of a frame is tracked), frames.
        single_observation_fraction: fraction of the tracks never matched beyond their
            first frame.
        inlier_ratio: RANSAC inliers / candidates over the whole run (NaN when RANSAC never ran).
        ms_per_frame_median: median tracker time per frame, ms (NaN when unknown).
        tracks_total: distinct tracks.
        tracks_per_frame_min: fewest features in one frame.
    """

    frames: int
    tracks_per_frame_median: float
    track_length_median: float
    inlier_ratio: float
    ms_per_frame_median: float
    tracks_total: int
    tracks_per_frame_min: int
    track_length_median_all: float = float("nan")
    track_length_median_weighted: float = float("nan")
    single_observation_fraction: float = float("nan")

    def to_json_dict(self) -> dict[str, Any]:
        """Plain-data view (NaN becomes None, so the JSON is standard)."""
        out: dict[str, Any] = {}
        for k, v in self.__dict__.items():
            out[k] = None if isinstance(v, float) and not math.isfinite(v) else v
        return out

    def format_text(self) -> str:
        """A few human-readable lines."""

        def f(v: float, fmt: str) -> str:
            return "n/a" if not math.isfinite(v) else format(v, fmt)

        return "\n".join([
            f"frames:              {self.frames}",
            f"tracks per frame:    {f(self.tracks_per_frame_median, '.1f')} (median), "
            f"{self.tracks_per_frame_min} (min)",
            f"track length:        {f(self.track_length_median, '.1f')} frames (median of "
            f"tracks matched at least once), {self.tracks_total} tracks, "
            f"{f(100 * self.single_observation_fraction, '.0f')}% never matched",
            f"RANSAC inlier ratio: {f(self.inlier_ratio, '.3f')}",
            f"time per frame:      {f(self.ms_per_frame_median, '.2f')} ms (median)",
        ])


class TrackingSummary:
    """Accumulates per-frame tracking statistics (see :class:`TrackingReport`)."""

    def __init__(self) -> None:
        self._per_frame = array("i")
        self._ms = array("d")
        self._finished = array("i")
        self._live: dict[int, int] = {}
        self._inliers = 0.0
        self._candidates = 0.0
        self._total = 0

    def add(self, obs: FeatureObservations, *, ms: float | None = None,
            n_inliers: int | None = None, n_candidates: int | None = None) -> None:
        """Account for one frame.

        Args:
            obs: the frame's observations.
            ms: tracker time for the frame, ms.
            n_inliers: RANSAC inliers of the frame.
            n_candidates: tracks RANSAC was run on (``n_inliers`` of them kept).
        """
        ids = obs.track_ids.tolist()
        self._per_frame.append(len(ids))
        if ms is not None:
            self._ms.append(float(ms))
        if n_inliers is not None and n_candidates:
            self._inliers += n_inliers
            self._candidates += n_candidates
        live = self._live
        new_live: dict[int, int] = {}
        for i in ids:
            n = live.pop(i, None)
            if n is None:
                self._total += 1
                n = 0
            new_live[i] = n + 1
        self._finished.extend(live.values())
        self._live = new_live

    def report(self) -> TrackingReport:
        """The summary so far."""
        per_frame = np.frombuffer(self._per_frame, dtype=np.int32) if self._per_frame else None
        lengths = np.concatenate([np.frombuffer(self._finished, dtype=np.int32),
                                  np.fromiter(self._live.values(), np.int32, len(self._live))]
                                 ) if (self._finished or self._live) else np.zeros(0)
        nan = float("nan")
        matched = lengths[lengths >= 2]
        weighted = nan
        if len(lengths):
            srt = np.sort(lengths).astype(np.int64)
            cum = np.cumsum(srt)
            weighted = float(srt[int(np.searchsorted(cum, 0.5 * cum[-1]))])
        return TrackingReport(
            frames=len(self._per_frame),
            tracks_per_frame_median=float(np.median(per_frame)) if per_frame is not None else nan,
            track_length_median=float(np.median(matched)) if len(matched) else nan,
            inlier_ratio=self._inliers / self._candidates if self._candidates else nan,
            ms_per_frame_median=float(np.median(np.frombuffer(self._ms))) if self._ms else nan,
            tracks_total=self._total,
            tracks_per_frame_min=int(per_frame.min()) if per_frame is not None else 0,
            track_length_median_all=float(np.median(lengths)) if len(lengths) else nan,
            track_length_median_weighted=weighted,
            single_observation_fraction=float(np.mean(lengths < 2)) if len(lengths) else nan,
        )
