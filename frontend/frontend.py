"""The front-end driver: the merged measurement stream in, keyframe and GPS events out.

:class:`Frontend` feeds wheel data to :class:`~gpsvwo.frontend.wheel.WheelModel` and
:class:`~gpsvwo.frontend.wheel.WheelPreintegrator`, images to a tracker, and emits the events of
:mod:`gpsvwo.frontend.events` (docs/frontend.md, "The driver"):

- a :class:`~gpsvwo.frontend.events.KeyframeEvent` at each image (camera mode) or at a fixed rate
  (no camera), carrying the wheel delta since the previous keyframe;
- a :class:`~gpsvwo.frontend.events.GpsEvent` per fix, with the wheel delta from the last keyframe
  to the fix's stamp (the paper's footnote 1: the fix is placed exactly in time).

An event at stamp ``s`` is emitted once wheel data reach ``s``; events come out with
non-decreasing stamps (a keyframe before a fix of the same stamp).
"""

from __future__ import annotations

import heapq
import logging
import math
from collections import Counter, deque
from dataclasses import dataclass, field
from typing import Annotated, ClassVar, Protocol

import numpy as np

from gpsvwo.config import Range, Rule, Section
from gpsvwo.geometry import so3_exp, so3_log
from gpsvwo.types import (
    Calibration,
    GpsFix,
    Image,
    Measurement,
    WheelAngles,
    WheelTicks,
    WheelTwist,
)

from .events import (
    FeatureObservations,
    FrontendEvent,
    GpsEvent,
    KeyframeEvent,
    WheelDelta,
    WheelRevision,
)
from .slip import camera_jumped, check_rotation, window_chi2_run
from .wheel import WheelModel, WheelNoise, WheelPreintegrator

__all__ = ["FrontendConfig", "Frontend", "Tracker", "slip_corrected", "MAX_BUFFER_SEGMENTS",
           "MAX_PENDING", "MAX_WHEEL_SPEED_MPS", "SLIP_MAX_POINTS", "SLIP_MAX_YAW_ACCEL_RADPS2"]

_IMAGE, _GPS = 0, 1  # priorities at equal stamps: keyframes first
log = logging.getLogger(__name__)


def slip_corrected(wheel: WheelDelta, dz_rad: float, n_yaw: int, yaw_sigma_rad: float,
                   translation_sigma_frac: float, *, extra_yaw_rad: float = 0.0) -> WheelDelta:
    """``wheel`` with the camera's yaw: its rotation turned by ``dz_rad`` (+ ``extra_yaw_rad``).

    The correction is about O's z, right-multiplied (``R Exp((dz + extra) e_z)``); the
    translation is turned by half of ``dz_rad`` (the chord of an arc of constant rate); the
    yaw is decorrelated from the rest with variance ``n_yaw * yaw_sigma_rad²`` (one camera
    rotation per keyframe it stands for), and the translation gets
    ``(translation_sigma_frac * distance)²`` more variance (the slipping wheel also
    overstates the distance).
    """
    R = np.asarray(wheel.R_O0_O1, dtype=np.float64) @ so3_exp(
        np.array([0.0, 0.0, dz_rad + extra_yaw_rad]))
    p = so3_exp(np.array([0.0, 0.0, 0.5 * dz_rad])) @ np.asarray(wheel.p_O0_O1,
                                                                dtype=np.float64)
    C = np.array(wheel.covariance, dtype=np.float64)
    C[2, :] = 0.0
    C[:, 2] = 0.0
    C[2, 2] = n_yaw * yaw_sigma_rad**2
    C[3:, 3:] += (translation_sigma_frac * wheel.distance_m) ** 2 * np.eye(3)
    return WheelDelta(wheel.t0_ns, wheel.t1_ns, R, p, C, wheel.distance_m)


class Tracker(Protocol):
    """What the driver needs from a feature tracker (KLT tracker, SimTracker)."""

    def process(self, stamp_ns: int, image: Image | None) -> FeatureObservations:
        """Track features into the frame at ``stamp_ns``; return its observations."""
        ...


_Pos = Annotated[float, Range(gt=0)]
_NonNeg = Annotated[float, Range(ge=0)]
_Prob = Annotated[float, Range(gt=0, lt=1)]

#: Fastest plausible wheel speed, m/s (was ``frontend.max_wheel_speed_mps``): 60 m/s is
#: 216 km/h, beyond any car of the data sets; a faster reading is a counter jump (skipped).
MAX_WHEEL_SPEED_MPS = 60.0
#: Hard cap on the buffered wheel segments (was ``frontend.max_buffer_segments``): 1000 s of
#: 100 Hz wheel data, far beyond the longest keyframe interval; a memory bound only.
MAX_BUFFER_SEGMENTS = 100_000
#: Hard cap on the images and GPS fixes waiting for wheel data to cover their stamps (was
#: ``frontend.max_pending``): 300 is 20 s of 10 Hz images and 5 Hz fixes; beyond it the
#: oldest is dropped and counted (``images_pending_overflow``, ``gps_pending_overflow``).
MAX_PENDING = 300
#: Correspondences used by the fast slip check (was ``frontend.slip_max_points``); a
#: suspected slip is confirmed with all of them, so this bounds the cost, not the result.
SLIP_MAX_POINTS = 100
#: A disagreement that starts at a keyframe is the camera's (a one-frame error, not slip)
#: when the camera's yaw rate changed by more than this yaw acceleration allows over the
#: keyframe interval, rad/s² (was ``frontend.slip_max_yaw_accel_radps2``): a car turns into a
#: bend at well under 1 rad/s².
SLIP_MAX_YAW_ACCEL_RADPS2 = 2.0

#: Removed ``frontend`` keys and why (the loader's errors).
LEGACY_FRONTEND_REMOVED: dict[str, str] = {
    "frontend.slip_bracket": "the bracket is the behaviour (measured: the deltas over a 5 % "
    "slip burst turn as the car did within 0.10°, 1.42° off without; docs/frontend.md)",
    "frontend.slip_camera_jump_check": "the camera-jump rule is the behaviour (measured: "
    "without it a 3.3° one-frame camera error on the Fig. 3 drive was taken as slip)",
    **{f"frontend.{k}": f"it is now the constant {k.upper()} of gpsvwo.frontend.frontend"
       for k in ("max_wheel_speed_mps", "max_buffer_segments", "max_pending",
                 "slip_max_points", "slip_max_yaw_accel_radps2")},
}


@dataclass(frozen=True)
class FrontendConfig(Section):
    """Tuning of the front-end driver and of the wheel model.

    The slip check always brackets a slip (the keyframes just before and after a slip run
    take the camera's yaw too) and always takes a disagreement that starts where the
    camera's yaw rate jumped for a camera error (the former ``slip_bracket`` and
    ``slip_camera_jump_check``, both measured better; docs/frontend.md "Wheel slip").

    Attributes:
        use_camera: make keyframes at the images (needs a tracker and a camera calibration;
            otherwise keyframes come at ``keyframe_rate_hz_without_camera``).
        keyframe_rate_hz_without_camera: keyframe rate without camera, Hz.
        max_keyframe_interval_s: with a camera, a wheel-only keyframe is inserted when no image
            came for this long, s (bounds the wheel buffer during camera outages).
        max_wheel_gap_s: longest normal interval between wheel stamps, s; longer ones are
            bridged (see :class:`~gpsvwo.frontend.wheel.WheelModel`).
        gap_noise_scale: σ factor of the wheel noise over bridged gaps and resets (>= 1).
        standstill_noise_scale: σ factor of the wheel noise while neither wheel turns (a
            stopped car neither rolls nor tilts; in (0, 1], 1 = as when moving).
        wheel_noise: the wheel-model noise densities (paper Sec. V).
        slip_check: camera mode only: check each image keyframe's wheel rotation against
            the rotation the camera saw since the previous image keyframe (the tracks both
            frames share) and, on a gross disagreement (wheel slip), replace the delta's
            rotation by the camera's (:mod:`gpsvwo.frontend.slip`, docs/frontend.md "Wheel slip").
        slip_rotation_sigma_rad: 1-sigma per axis of the camera's relative rotation between
            two keyframes, rad: the camera's share of the slip test's covariance and the
            yaw sigma of a corrected delta.
        slip_chi2_prob: gate probability of the slip test (chi², 3 dof): a wheel rotation
            outside it is slip. The test is made on the discrepancy of the keyframe alone and
            on its sums over the last 2 .. ``slip_window`` checked keyframes.
        slip_window: the longest run of consecutive checked keyframes whose summed
            discrepancy is tested (1: each keyframe alone). A slip of a few percent on one
            wheel turns the heading by a degree or two per keyframe -- tens of degrees per
            second, but under the single-keyframe gate, which the camera's occasional
            one-frame error of that size sets; summed over a few keyframes it stands out.
        slip_keyframe_chi2_prob: a keyframe is slip only when its own discrepancy is also
            outside this (lower) gate (chi², 3 dof): a clean keyframe after a slip, whose
            window still holds the slip's discrepancy, stays clean.
        slip_min_tracks: tracks both keyframes must share for the check (fewer: unchecked).
        slip_translation_sigma_frac: a corrected delta's translation gets an added isotropic
            1-sigma of this fraction of the rolled distance (the slipping wheel also
            overstates the distance).
        slip_degraded_hold_s: keyframes within this long after the last slip carry
            ``wheel_degraded`` (status DEGRADED), s.
    """

    SECTION: ClassVar[str] = "frontend"
    RULES: ClassVar[tuple[Rule, ...]] = (
        Rule("slip_keyframe_chi2_prob", lambda c: c.slip_keyframe_chi2_prob <= c.slip_chi2_prob,
             "({slip_keyframe_chi2_prob}) must not exceed frontend.slip_chi2_prob "
             "({slip_chi2_prob})"),)

    use_camera: bool = True
    keyframe_rate_hz_without_camera: _Pos = 10.0
    max_keyframe_interval_s: _Pos = 1.0
    max_wheel_gap_s: _Pos = 0.5
    gap_noise_scale: Annotated[float, Range(ge=1)] = 10.0
    standstill_noise_scale: Annotated[float, Range(gt=0, le=1)] = 0.01
    wheel_noise: WheelNoise = field(default_factory=WheelNoise)
    slip_check: bool = True
    slip_rotation_sigma_rad: _Pos = 0.0075
    slip_chi2_prob: _Prob = 0.99999
    slip_window: Annotated[int, Range(ge=1, le=100)] = 5
    slip_keyframe_chi2_prob: _Prob = 0.9
    slip_min_tracks: Annotated[int, Range(ge=8)] = 30
    slip_translation_sigma_frac: _NonNeg = 0.2
    slip_degraded_hold_s: _NonNeg = 1.0


class Frontend:
    """Turns the time-ordered measurement stream into back-end events.

    Timing rules (docs/frontend.md):

    - The first keyframe is at the first wheel stamp ``t_w0`` (identity delta; it carries an
      image only if one has exactly that stamp). Images and fixes stamped before ``t_w0``
      are dropped and counted (``images_before_wheel``, ``gps_before_wheel``).
    - Camera mode (``use_camera``, a tracker and a camera calibration): one keyframe per
      image, the tracker called in stamp order; ``lost_track_ids`` are the ids of the
      previous image keyframe missing from this one. If no image comes for
      ``max_keyframe_interval_s``, a wheel-only keyframe (no features, no lost ids) is made.
      Otherwise keyframes come every ``1/keyframe_rate_hz_without_camera`` from ``t_w0`` and
      images are ignored (``images_ignored``).
    - A fix becomes a :class:`GpsEvent` with the delta from the last keyframe at or before
      it. A keyframe and a fix at the same stamp: keyframe first (the fix gets the identity).
    - An image or fix waits until a wheel measurement at or after its stamp arrived; a
      wheel-only keyframe at ``s`` also waits for any measurement after ``s`` (an image at
      exactly ``s`` would take its place). Items stamped before the last emitted event are
      late and dropped (``images_late``, ``gps_late``).
    - :meth:`flush` emits what the wheel data cover; later items are dropped
      (``images_after_wheel_end``, ``gps_after_wheel_end``).

    Args:
        calibration: the data set's calibration (encoder intrinsics for ticks/angles).
        config: driver tuning.
        tracker: feature tracker (``process(stamp_ns, image) -> FeatureObservations``), or
            None for wheel + GPS only.
    """

    def __init__(self, calibration: Calibration, config: FrontendConfig | None = None,
                 tracker: Tracker | None = None) -> None:
        self.calibration = calibration
        self.config = config if config is not None else FrontendConfig()
        cfg = self.config
        self.tracker = tracker
        self.camera_mode = bool(cfg.use_camera and tracker is not None
                                and calibration.camera is not None)
        self.wheel = WheelModel(calibration.encoder, cfg.wheel_noise,
                                max_gap_s=cfg.max_wheel_gap_s,
                                gap_noise_scale=cfg.gap_noise_scale,
                                standstill_noise_scale=cfg.standstill_noise_scale,
                                max_wheel_speed_mps=MAX_WHEEL_SPEED_MPS)
        self.preintegrator = WheelPreintegrator(MAX_BUFFER_SEGMENTS)
        self._period_ns = max(1, int(round(1e9 / cfg.keyframe_rate_hz_without_camera)))
        self._max_kf_ns = max(1, int(round(cfg.max_keyframe_interval_s * 1e9)))
        self._counts: Counter[str] = Counter()
        self._pending: list[tuple[int, int, int, Image | GpsFix]] = []  # (stamp, prio, seq, m)
        self._seq = 0
        self._wheel_kind: type | None = None
        self._t_w0: int | None = None  # first wheel stamp
        self._t_cov: int | None = None  # wheel data cover up to here
        self._stream_t: int | None = None  # latest stamp seen
        self._last_kf: int | None = None
        self._last_emitted: int | None = None
        self._prev_ids = np.zeros(0, np.int64)
        # wheel-slip check (camera mode)
        self._R_O_C: np.ndarray | None = (np.asarray(calibration.R_O_C, dtype=np.float64)
                                          if calibration.R_O_C is not None else None)
        self._slip_on = bool(self.camera_mode and cfg.slip_check and self._R_O_C is not None)
        self._prev_img: tuple[int, np.ndarray, np.ndarray] | None = None  # (stamp, ids, xn)
        self._slip_gate = 0.0
        self._slip_kf_gate = 0.0
        # (phi_O, S_O) of the latest consecutive checked keyframes, newest last
        self._slip_window: deque[tuple[np.ndarray, np.ndarray]] = deque(maxlen=cfg.slip_window)
        # per keyframe of the window: the yaw discrepancy (rad) it passed on uncorrected (its
        # phi_z, or 0 once corrected (slip) or taken for a camera error) and the wheel delta
        # it was emitted with
        self._slip_passed: deque[tuple[float, WheelDelta]] = deque(maxlen=cfg.slip_window)
        # the revisions of the earlier keyframes found by the latest slip check
        self._revisions: tuple[WheelRevision, ...] = ()
        # (wheel, camera) yaw rates of the previous checked keyframe and whether its own
        # discrepancy was outside the keyframe gate (a disagreement already under way)
        self._slip_rates: tuple[float, float, bool] | None = None
        # the previous checked keyframe was slip: this one holds the burst's end
        self._after_slip = False
        if self._slip_on:
            from scipy.stats import chi2

            self._slip_gate = float(chi2.ppf(cfg.slip_chi2_prob, 3))
            self._slip_kf_gate = float(chi2.ppf(cfg.slip_keyframe_chi2_prob, 3))
        self._hold_ns = int(round(cfg.slip_degraded_hold_s * 1e9))
        self._last_slip: int | None = None
        self._slip_episode: dict[str, float] | None = None

    # ------------------------------------------------------------------- public
    @property
    def pending(self) -> int:
        """Images and GPS fixes waiting for wheel data to cover their stamps (at most
        ``config.max_pending``)."""
        return len(self._pending)

    @property
    def stats(self) -> dict[str, int]:
        """Counters: ``keyframes``, ``keyframes_image``, ``keyframes_wheel_only``,
        ``gps_events``, the drop reasons of the class docstring, and the wheel model's and
        preintegrator's counters prefixed ``wheel_`` (``wheel_samples``, ``wheel_resets``,
        ``wheel_gaps``, ``wheel_implausible_jumps``, ``wheel_standstill`` (intervals with
        neither wheel turning), ``wheel_stamp_not_increasing``,
        ``wheel_other_kind_ignored``, ``wheel_overflow_dropped``, ...) and, with the slip
        check on, ``slip_checks`` (keyframes checked), ``slip_unchecked`` (too few shared
        tracks or a degenerate geometry), ``slip_keyframes`` (deltas corrected),
        ``slip_episodes`` (runs of slip keyframes), ``slip_camera_outliers`` (one-frame
        camera errors, not taken as slip) and ``slip_bracket_keyframes`` (the keyframes just
        before and after a slip run that also took the camera's yaw)."""
        out: dict[str, int] = {"keyframes": 0, "keyframes_image": 0,
                               "keyframes_wheel_only": 0, "gps_events": 0}
        out.update(self._counts)
        for k, v in self.wheel.counters.items():
            out[f"wheel_{k}"] = v
        for k in ("overflow_dropped",):
            if self.preintegrator.counters[k]:
                out[f"wheel_{k}"] = self.preintegrator.counters[k]
        for k in ("resets", "gaps", "implausible_jumps", "standstill"):
            out.setdefault(f"wheel_{k}", 0)
        if self._slip_on:
            for k in ("slip_checks", "slip_unchecked", "slip_keyframes", "slip_episodes",
                      "slip_camera_outliers", "slip_bracket_keyframes"):
                out.setdefault(k, 0)
        return out

    def process(self, m: Measurement) -> list[FrontendEvent]:
        """Consume one measurement; return the events that became complete (maybe none).

        Args:
            m: the next measurement of the merged, time-ordered stream.

        Returns:
            Events in non-decreasing stamp order.
        """
        t = m.stamp_ns
        if self._stream_t is None or t > self._stream_t:
            self._stream_t = t
        if isinstance(m, WheelTicks | WheelTwist | WheelAngles):
            self._wheel(m)
        elif isinstance(m, GpsFix):
            self._enqueue(m, _GPS, "gps")
        elif isinstance(m, Image):
            if self.camera_mode:
                self._enqueue(m, _IMAGE, "images")
            else:
                self._counts["images_ignored"] += 1
        else:
            self._counts["unknown_measurements_ignored"] += 1
        return self._drain(final=False)

    def flush(self) -> list[FrontendEvent]:
        """End of stream: emit every event the wheel data cover; drop (and count) the rest."""
        out = self._drain(final=True)
        while self._pending:
            _, prio, _, m = heapq.heappop(self._pending)
            what = "images" if prio == _IMAGE else "gps"
            where = "before_wheel" if self._t_cov is None else "after_wheel_end"
            self._counts[f"{what}_{where}"] += 1
        return out

    # ------------------------------------------------------------------- input
    def _wheel(self, m: WheelTicks | WheelTwist | WheelAngles) -> None:
        if self._wheel_kind is None:
            self._wheel_kind = type(m)
        elif type(m) is not self._wheel_kind:
            self.wheel.counters["other_kind_ignored"] += 1
            return
        seg = self.wheel.update(m)
        if self._t_w0 is None:
            self._t_w0 = m.stamp_ns
            self._t_cov = m.stamp_ns
            self._drop_before(m.stamp_ns)
        if seg is not None:
            self.preintegrator.add(seg)
            self._t_cov = seg.t1_ns

    def _enqueue(self, m: Image | GpsFix, prio: int, what: str) -> None:
        s = m.stamp_ns
        if self._t_w0 is not None and s < self._t_w0:
            self._counts[f"{what}_before_wheel"] += 1
            return
        late = self._last_emitted is not None and s < self._last_emitted
        if prio == _IMAGE and self._last_kf is not None and s <= self._last_kf:
            late = True
        if late:
            self._counts[f"{what}_late"] += 1
            return
        heapq.heappush(self._pending, (s, prio, self._seq, m))
        self._seq += 1
        if len(self._pending) > MAX_PENDING:
            _, p_old, _, _ = heapq.heappop(self._pending)   # the oldest stamp
            self._counts[f"{'images' if p_old == _IMAGE else 'gps'}_pending_overflow"] += 1

    def _drop_before(self, t0: int) -> None:
        keep = []
        for item in self._pending:
            if item[0] < t0:
                what = "images" if item[1] == _IMAGE else "gps"
                self._counts[f"{what}_before_wheel"] += 1
            else:
                keep.append(item)
        heapq.heapify(keep)
        self._pending = keep

    # ------------------------------------------------------------------- output
    def _next_synthetic(self) -> int | None:
        """Stamp of the next wheel-only keyframe (None in camera mode's normal flow)."""
        if self._t_w0 is None:
            return None
        if self._last_kf is None:
            return self._t_w0
        step = self._max_kf_ns if self.camera_mode else self._period_ns
        return self._last_kf + step

    def _drain(self, final: bool) -> list[FrontendEvent]:
        out: list[FrontendEvent] = []
        t_cov = self._t_cov
        if t_cov is None:
            return out
        while True:
            syn = self._next_synthetic()
            head = self._pending[0] if self._pending else None
            if head is not None and (syn is None or head[0] < syn
                                     or (head[0] == syn and head[1] == _IMAGE)):
                if head[0] > t_cov:
                    break
                if head[1] == _GPS and self._last_kf is None:
                    break  # the first keyframe comes first
                heapq.heappop(self._pending)
                m = head[3]
                if isinstance(m, Image):
                    out.append(self._keyframe(m.stamp_ns, m))
                else:
                    assert isinstance(m, GpsFix)
                    out.append(self._gps(m))
                continue
            if syn is None or syn > t_cov:
                break
            assert self._stream_t is not None
            if not final and syn >= self._stream_t:
                break  # an image with exactly this stamp could still come
            out.append(self._keyframe(syn, None))
        return out

    def _keyframe(self, s: int, image: Image | None) -> KeyframeEvent:
        if self._last_kf is None:
            wheel = WheelDelta.identity(s)
        else:
            wheel = self._delta(self._last_kf, s)
        lost = np.zeros(0, np.int64)
        slip = False
        self._revisions = ()
        if image is not None:
            assert self.tracker is not None
            feats = self.tracker.process(s, image)
            ids = np.asarray(feats.track_ids, dtype=np.int64)
            lost = np.setdiff1d(self._prev_ids, ids).astype(np.int64)
            self._prev_ids = ids
            self._counts["keyframes_image"] += 1
            if self._slip_on:
                prev = self._prev_img
                if prev is not None and prev[0] == self._last_kf:
                    wheel, slip = self._slip_check(wheel, prev, ids, np.asarray(feats.xn))
                else:
                    self._break_slip_history()   # it holds consecutive keyframes only
                self._prev_img = (s, ids, np.asarray(feats.xn, dtype=np.float64))
        else:
            feats = FeatureObservations.empty(s)
            self._counts["keyframes_wheel_only"] += 1
        self._counts["keyframes"] += 1
        self._last_kf = s
        self._last_emitted = s
        self.preintegrator.discard_before(s)
        degraded = self._last_slip is not None and s - self._last_slip <= self._hold_ns
        if not slip and self._slip_episode is not None and not degraded:
            ep = self._slip_episode
            log.info("frontend: wheel slip over at t=%.2f s (%d keyframes corrected, up to "
                     "%.1f deg per keyframe)", s * 1e-9, int(ep["n"]), ep["max_deg"])
            self._slip_episode = None
        return KeyframeEvent(s, wheel, feats, lost, has_image=image is not None,
                             wheel_slip=slip, wheel_degraded=degraded,
                             wheel_revisions=self._revisions)

    def _break_slip_history(self) -> None:
        """An unchecked keyframe: the summed test and the camera-jump rule start afresh."""
        self._slip_window.clear()
        self._slip_passed.clear()
        self._slip_rates = None
        self._after_slip = False

    def _slip_check(self, wheel: WheelDelta, prev: tuple[int, np.ndarray, np.ndarray],
                    ids: np.ndarray, xn: np.ndarray) -> tuple[WheelDelta, bool]:
        """Check ``wheel`` against the camera's rotation since ``prev`` (stamp, ids, xn);
        return the delta (corrected on a slip) and whether it was slip."""
        cfg = self.config
        assert self._R_O_C is not None
        _, i0, i1 = np.intersect1d(prev[1], ids, assume_unique=True, return_indices=True)
        if i0.size < cfg.slip_min_tracks:
            self._counts["slip_unchecked"] += 1
            self._break_slip_history()
            return wheel, False
        cov_rot_O = np.asarray(wheel.covariance, dtype=np.float64)[:3, :3]
        res = check_rotation(wheel.R_O0_O1, cov_rot_O, self._R_O_C,
                             prev[2][i0], xn[i1], camera_sigma_rad=cfg.slip_rotation_sigma_rad,
                             gate_chi2=self._slip_kf_gate, min_inliers=min(15, cfg.slip_min_tracks),
                             max_points=SLIP_MAX_POINTS)
        if res is None:
            self._counts["slip_unchecked"] += 1
            self._break_slip_history()
            return wheel, False
        self._counts["slip_checks"] += 1
        # chi² is frame-invariant: phi_O = R_O_C phi_C, S_O = cov_rot_O + sigma_c² I
        S_O = cov_rot_O + cfg.slip_rotation_sigma_rad**2 * np.eye(3)
        self._slip_window.append((np.asarray(res.phi_O, dtype=np.float64), S_O))
        self._slip_passed.append((float(res.phi_O[2]), wheel))
        dt = max((wheel.t1_ns - wheel.t0_ns) * 1e-9, 1e-9)
        w_rate = float(so3_log(np.asarray(wheel.R_O0_O1, dtype=np.float64))[2]) / dt
        rates = (w_rate, w_rate + float(res.phi_O[2]) / dt)
        prev_rates, self._slip_rates = self._slip_rates, (rates[0], rates[1], bool(res.slip))
        tail, self._after_slip = self._after_slip, False
        if not res.slip:   # inside the keyframe's own (lower) gate
            return self._slip_tail(wheel, float(res.phi_O[2])) if tail else (wheel, False)
        chi2_max, run = window_chi2_run(self._slip_window)
        if chi2_max <= self._slip_gate:
            return self._slip_tail(wheel, float(res.phi_O[2])) if tail else (wheel, False)
        if (prev_rates is not None and not prev_rates[2]
                and camera_jumped(prev_rates[:2], rates, SLIP_MAX_YAW_ACCEL_RADPS2 * dt)):
            # the disagreement starts here (the previous keyframe agreed) and it is the
            # camera's rate that jumped: a one-frame camera error, not slip -- the wheel
            # delta stands
            self._counts["slip_camera_outliers"] += 1
            self._slip_passed[-1] = (0.0, wheel)
            return wheel, False
        # slip: the yaw (about O's z) becomes the camera's -- roll and pitch, which the
        # wheel model gets from its zero-rate prior, are not what a slip corrupts. The
        # earlier keyframes of the run that made the summed test fire were emitted before it
        # fired, with their yaw error: this delta also takes that back, so that the heading
        # from here on is the camera's, and their corrected deltas go out as revisions for a
        # back-end that can still replace them. The run is taken one keyframe further back
        # (the bracket): the burst most likely began inside that interval.
        dz = float(res.phi_O[2])
        n = min(run + 1, len(self._slip_passed))   # run >= 1: the window fired
        earlier = list(self._slip_passed)[-n:-1]
        self._revisions = tuple(
            WheelRevision(slip_corrected(d, x, 1, cfg.slip_rotation_sigma_rad,
                                         cfg.slip_translation_sigma_frac), x)
            for x, d in earlier if x != 0.0)
        if n > run and earlier and earlier[0][0] != 0.0:
            self._counts["slip_bracket_keyframes"] += 1
        dz_passed = float(sum(r.yaw_correction_rad for r in self._revisions))
        for i in range(1, n + 1):   # the window and _slip_passed have the same length
            self._slip_passed[-i] = (0.0, self._slip_passed[-i][1])
        self._after_slip = True
        out = slip_corrected(wheel, dz, 1 + len(self._revisions), cfg.slip_rotation_sigma_rad,
                             cfg.slip_translation_sigma_frac, extra_yaw_rad=dz_passed)
        self._counts["slip_keyframes"] += 1
        self._last_slip = wheel.t1_ns
        deg = math.degrees(res.angle_rad)
        if self._slip_episode is None:
            self._counts["slip_episodes"] += 1
            self._slip_episode = {"n": 0, "max_deg": 0.0}
            log.warning("frontend: wheel slip at t=%.2f s: the wheels' rotation disagrees with "
                        "the camera's by %.1f deg over %.2f s (chi2 %.0f, %d tracks, %s); using "
                        "the camera's yaw while it lasts", wheel.t1_ns * 1e-9, deg, dt,
                        chi2_max, res.inliers, res.method)
        self._slip_episode["n"] += 1
        self._slip_episode["max_deg"] = max(self._slip_episode["max_deg"], deg)
        return out, True

    def _slip_tail(self, wheel: WheelDelta, dz: float) -> tuple[WheelDelta, bool]:
        """The checked keyframe after a slip's last one (the bracket): the burst ended
        inside its interval, so it takes the camera's yaw too, though its own discrepancy
        passed. It is not a slip keyframe (its flag stays False and the hold is not
        extended)."""
        cfg = self.config
        self._slip_passed[-1] = (0.0, self._slip_passed[-1][1])
        self._counts["slip_bracket_keyframes"] += 1
        return slip_corrected(wheel, dz, 1, cfg.slip_rotation_sigma_rad,
                              cfg.slip_translation_sigma_frac), False

    def _delta(self, t0: int, t1: int) -> WheelDelta:
        begin = self.preintegrator.t_begin_ns
        if begin is not None and t0 < begin:
            # only after a buffer overflow (MAX_BUFFER_SEGMENTS too small for the keyframe
            # period): the motion before the buffer is lost
            self._counts["wheel_delta_truncated"] += 1
            t0 = begin
        return self.preintegrator.delta(t0, t1)

    def _gps(self, fix: GpsFix) -> GpsEvent:
        assert self._last_kf is not None
        d = self._delta(self._last_kf, fix.stamp_ns)
        self._counts["gps_events"] += 1
        self._last_emitted = fix.stamp_ns
        return GpsEvent(fix, self._last_kf, d)
