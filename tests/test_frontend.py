"""The front-end driver: keyframes, GPS events, timing rules, lost tracks, bounded memory."""

from __future__ import annotations

import math

import numpy as np
import pytest

from gpsvwo.config import from_dict
from gpsvwo.errors import ConfigError
from gpsvwo.frontend.events import FeatureObservations, GpsEvent, KeyframeEvent
from gpsvwo.frontend.frontend import Frontend, FrontendConfig
from gpsvwo.frontend.wheel import WheelNoise
from gpsvwo.geometry import T_inverse, rot_z
from gpsvwo.types import (
    Calibration,
    CameraCalibration,
    EncoderCalibration,
    GpsFix,
    Image,
    ImageEncoding,
    WheelTicks,
    WheelTwist,
)

FINE = EncoderCalibration(1e9, 0.623479, 0.622806, 1.52439)  # negligible tick quantization
CAMERA = CameraCalibration(640, 480, np.array([[500.0, 0, 320], [0, 500, 240], [0, 0, 1]]),
                           np.zeros(5))
CALIB = Calibration(encoder=FINE, camera=CAMERA)
MS = 1_000_000
T0 = 1_600_000_000 * 1_000_000_000  # a Unix-time start, ns
V, W = 7.0, 0.2


def pose(t_ns: int) -> np.ndarray:
    """Analytic T_V_O at ``t_ns`` of the constant (V, W) arc starting at T0."""
    t = (t_ns - T0) * 1e-9
    T = np.eye(4)
    T[:3, :3] = rot_z(W * t)
    T[:3, 3] = (V / W * math.sin(W * t), V / W * (1 - math.cos(W * t)), 0.0)
    return T


def rel(t0: int, t1: int) -> np.ndarray:
    return T_inverse(pose(t0)) @ pose(t1)


def ticks(t_ns: int) -> WheelTicks:
    t = (t_ns - T0) * 1e-9
    b = FINE.wheelbase_m
    left = (V - 0.5 * W * b) * t / (math.pi * FINE.left_diameter_m) * FINE.resolution
    right = (V + 0.5 * W * b) * t / (math.pi * FINE.right_diameter_m) * FINE.resolution
    return WheelTicks(t_ns, int(round(left)), int(round(right)))


def image(t_ns: int) -> Image:
    return Image(t_ns, f"img{t_ns}", ImageEncoding.MONO8, lambda: np.zeros((4, 4), np.uint8))


def fix(t_ns: int) -> GpsFix:
    return GpsFix(t_ns, 37.0, 127.0, 10.0, np.eye(3))


def merged(duration_s: float = 3.0, wheel_ms: float = 10.0, img_off_ms: float = 3.3,
           gps_off_ms: float = 7.1, t_first_wheel: int = T0):
    """Wheel at 100 Hz, images at 10 Hz, GPS at 5 Hz, merged by stamp (wheel first on ties)."""
    n = int(duration_s * 1000 / wheel_ms)
    items = [(t_first_wheel + int(round(k * wheel_ms * MS)), 0, "w") for k in range(n + 1)]
    items += [(T0 + int(round((img_off_ms + 100 * k) * MS)), 2, "i")
              for k in range(int(duration_s * 10))]
    items += [(T0 + int(round((gps_off_ms + 200 * k) * MS)), 1, "g")
              for k in range(int(duration_s * 5))]
    items.sort()
    make = {"w": ticks, "i": image, "g": fix}
    return [make[kind](t) for t, _, kind in items]


class FakeTracker:
    """Frame k sees the track ids k .. k+4, so id k-1 is lost at frame k."""

    def __init__(self) -> None:
        self.calls: list[tuple[int, Image | None]] = []

    def process(self, stamp_ns: int, image: Image | None) -> FeatureObservations:
        k = len(self.calls)
        self.calls.append((stamp_ns, image))
        ids = np.arange(k, k + 5, dtype=np.int64)
        uv = np.tile([100.0, 200.0], (5, 1))
        return FeatureObservations(stamp_ns, ids, uv, uv / 500.0)


def run(stream, frontend: Frontend) -> list:
    out = []
    for m in stream:
        out += frontend.process(m)
    return out + frontend.flush()


def split(events):
    return ([e for e in events if isinstance(e, KeyframeEvent)],
            [e for e in events if isinstance(e, GpsEvent)])


# --------------------------------------------------------------------------- camera mode
def test_keyframe_deltas_compose_to_the_true_motion():
    tracker = FakeTracker()
    events = run(merged(), Frontend(CALIB, tracker=tracker))
    kfs, gps = split(events)
    assert kfs[0].stamp_ns == T0 and not kfs[0].has_image  # first wheel stamp, identity
    np.testing.assert_array_equal(kfs[0].wheel.T_O0_O1, np.eye(4))
    assert [k.stamp_ns for k in kfs[1:]] == [T0 + int(round((3.3 + 100 * k) * MS))
                                             for k in range(30)]
    assert all(k.has_image for k in kfs[1:])
    T = np.eye(4)
    for prev, k in zip(kfs, kfs[1:], strict=False):
        assert (k.wheel.t0_ns, k.wheel.t1_ns) == (prev.stamp_ns, k.stamp_ns)
        np.testing.assert_allclose(k.wheel.T_O0_O1, rel(prev.stamp_ns, k.stamp_ns), atol=1e-7)
        assert np.all(np.linalg.eigvalsh(k.wheel.covariance) > 0)
        T = T @ k.wheel.T_O0_O1
    np.testing.assert_allclose(T, rel(kfs[0].stamp_ns, kfs[-1].stamp_ns), atol=1e-6)
    assert [c[0] for c in tracker.calls] == [k.stamp_ns for k in kfs[1:]]


def test_gps_deltas_place_the_fix_exactly():
    events = run(merged(), Frontend(CALIB, tracker=FakeTracker()))
    kfs, gps = split(events)
    assert len(gps) == 15
    kf_stamps = [k.stamp_ns for k in kfs]
    for g in gps:
        t = g.fix.stamp_ns
        assert g.keyframe_stamp_ns == max(s for s in kf_stamps if s <= t)
        d = g.wheel_from_keyframe
        assert (d.t0_ns, d.t1_ns) == (g.keyframe_stamp_ns, t)
        np.testing.assert_allclose(d.T_O0_O1, rel(g.keyframe_stamp_ns, t), atol=1e-7)
        # the fix's pose: keyframe pose (composed deltas) times the delta
        T_kf = pose(kfs[0].stamp_ns)
        for k in kfs[1:]:
            if k.stamp_ns > g.keyframe_stamp_ns:
                break
            T_kf = T_kf @ k.wheel.T_O0_O1
        np.testing.assert_allclose(T_kf @ d.T_O0_O1, pose(t), atol=1e-6)


def test_events_are_ordered_and_keyframes_come_before_fixes_at_equal_stamps():
    # GPS exactly at the image stamps: each fix gets its keyframe and the identity delta
    stream = merged(gps_off_ms=3.3)
    events = run(stream, Frontend(CALIB, tracker=FakeTracker()))
    stamps = [e.stamp_ns if isinstance(e, KeyframeEvent) else e.fix.stamp_ns for e in events]
    assert stamps == sorted(stamps)
    for a, b in zip(events, events[1:], strict=False):
        if isinstance(b, GpsEvent) and isinstance(a, KeyframeEvent):
            if a.stamp_ns == b.fix.stamp_ns:
                np.testing.assert_array_equal(b.wheel_from_keyframe.T_O0_O1, np.eye(4))
    kfs, gps = split(events)
    assert all(g.keyframe_stamp_ns == g.fix.stamp_ns for g in gps)


def test_lost_tracks_with_a_fake_tracker():
    events = run(merged(duration_s=1.0), Frontend(CALIB, tracker=FakeTracker()))
    kfs, _ = split(events)
    img = [k for k in kfs if k.has_image]
    assert len(img[0].lost_track_ids) == 0
    for k, kf in enumerate(img[1:], start=1):
        np.testing.assert_array_equal(kf.features.track_ids, np.arange(k, k + 5))
        np.testing.assert_array_equal(kf.lost_track_ids, [k - 1])
        assert kf.lost_track_ids.dtype == np.int64


def test_events_wait_for_wheel_coverage():
    fe = Frontend(CALIB, tracker=FakeTracker())
    assert fe.process(ticks(T0)) == []
    ev = fe.process(fix(T0 + 5 * MS))  # a later stamp: the first keyframe (at T0) can go
    assert len(ev) == 1 and isinstance(ev[0], KeyframeEvent) and ev[0].stamp_ns == T0
    assert fe.process(image(T0 + 8 * MS)) == []  # not covered by wheel data yet
    ev = fe.process(ticks(T0 + 10 * MS))  # covers the fix and the image
    assert [type(e) for e in ev] == [GpsEvent, KeyframeEvent]
    assert ev[1].stamp_ns == T0 + 8 * MS
    np.testing.assert_allclose(ev[0].wheel_from_keyframe.T_O0_O1, rel(T0, T0 + 5 * MS),
                               atol=1e-9)
    # a wheel measurement exactly at an image's stamp covers it
    assert fe.process(image(T0 + 20 * MS)) == []
    ev = fe.process(ticks(T0 + 20 * MS))
    assert len(ev) == 1 and ev[0].stamp_ns == T0 + 20 * MS
    # flush: nothing beyond the wheel data is invented
    fe.process(fix(T0 + 25 * MS))
    fe.process(image(T0 + 26 * MS))
    assert fe.flush() == []
    assert fe.stats["gps_after_wheel_end"] == 1 and fe.stats["images_after_wheel_end"] == 1


def test_measurements_before_the_first_wheel_data_are_dropped():
    fe = Frontend(CALIB, tracker=FakeTracker())
    pre = [fix(T0 - 50 * MS), image(T0 - 40 * MS), fix(T0 - 1)]
    stream = pre + merged(duration_s=1.0, img_off_ms=0.0)  # an image exactly at T0
    events = run(stream, fe)
    kfs, gps = split(events)
    assert fe.stats["gps_before_wheel"] == 2 and fe.stats["images_before_wheel"] == 1
    assert kfs[0].stamp_ns == T0 and kfs[0].has_image  # the image at T0 is the first keyframe
    np.testing.assert_array_equal(kfs[0].wheel.T_O0_O1, np.eye(4))
    assert all(g.fix.stamp_ns >= T0 for g in gps)


def test_late_measurements_are_dropped_not_reordered():
    fe = Frontend(CALIB, tracker=FakeTracker())
    out = run([ticks(T0), image(T0 + 5 * MS), ticks(T0 + 10 * MS), ticks(T0 + 20 * MS),
               image(T0 + 4 * MS), fix(T0 + 3 * MS), image(T0 + 15 * MS),
               ticks(T0 + 30 * MS)], fe)
    assert [e.stamp_ns for e in out] == [T0, T0 + 5 * MS, T0 + 15 * MS]
    assert fe.stats["images_late"] == 1 and fe.stats["gps_late"] == 1


# --------------------------------------------------------------------------- without camera
@pytest.mark.parametrize("how", ["no_tracker", "use_camera_false", "no_camera_calibration"])
def test_no_camera_keyframes_at_the_configured_rate(how):
    cfg = FrontendConfig(keyframe_rate_hz_without_camera=4.0,
                         use_camera=how != "use_camera_false")
    calib = Calibration(encoder=FINE) if how == "no_camera_calibration" else CALIB
    tracker = None if how == "no_tracker" else FakeTracker()
    fe = Frontend(calib, cfg, tracker)
    assert not fe.camera_mode
    kfs, gps = split(run(merged(duration_s=3.0), fe))
    assert [k.stamp_ns for k in kfs] == [T0 + k * 250 * MS for k in range(13)]
    assert not any(k.has_image for k in kfs) and all(len(k.features) == 0 for k in kfs)
    assert fe.stats["images_ignored"] == 30 and fe.stats["keyframes"] == 13
    assert len(gps) == 15
    for g in gps:
        np.testing.assert_allclose(g.wheel_from_keyframe.T_O0_O1,
                                   rel(g.keyframe_stamp_ns, g.fix.stamp_ns), atol=1e-7)
    if tracker is not None:
        assert tracker.calls == []


def test_camera_outage_inserts_wheel_only_keyframes():
    stream = [m for m in merged(duration_s=5.0)
              if not (isinstance(m, Image) and T0 + 1_000 * MS < m.stamp_ns < T0 + 4_000 * MS)]
    fe = Frontend(CALIB, FrontendConfig(max_keyframe_interval_s=1.0), FakeTracker())
    kfs, _ = split(run(stream, fe))
    last_before = T0 + int(903.3 * MS)
    filler = [k for k in kfs if not k.has_image and k.stamp_ns > T0]
    assert [k.stamp_ns for k in filler] == [last_before + 1_000 * MS, last_before + 2_000 * MS,
                                            last_before + 3_000 * MS]
    assert all(len(k.lost_track_ids) == 0 for k in filler)
    # lost tracks are counted between image keyframes
    first_after = next(k for k in kfs if k.has_image and k.stamp_ns > T0 + 4_000 * MS)
    assert len(first_after.lost_track_ids) == 1
    assert fe.stats["keyframes_wheel_only"] == 4  # the first keyframe and the three fillers


def test_wheel_resets_and_gaps_are_counted_in_stats():
    stream = merged(duration_s=1.0)
    out = []
    k_reset = 0
    for m in stream:
        if isinstance(m, WheelTicks):
            if m.stamp_ns == T0 + 500 * MS:
                k_reset = 1
            if k_reset:  # the counters restart at 0 from here on
                base = ticks(T0 + 500 * MS)
                m = WheelTicks(m.stamp_ns, m.left_ticks - base.left_ticks,
                               m.right_ticks - base.right_ticks)
        out.append(m)
    stream = [m for m in out if not (isinstance(m, WheelTicks)
                                     and T0 + 700 * MS < m.stamp_ns < T0 + 1_300 * MS)]
    stream += [ticks(T0 + 1_300 * MS)]  # bigger than any reset value: a normal count
    fe = Frontend(CALIB, tracker=FakeTracker())
    run(stream, fe)
    s = fe.stats
    assert s["wheel_resets"] == 1 and s["wheel_gaps"] == 1
    assert s["keyframes"] == 1 + 10 and s["gps_events"] == 5


def test_twist_stream_works_without_encoder_calibration():
    calib = Calibration(camera=CAMERA)
    stream = [WheelTwist(T0 + k * 20 * MS, V, W) for k in range(101)]
    stream += [image(T0 + int((3.3 + 100 * k) * MS)) for k in range(20)]
    stream.sort(key=lambda m: m.stamp_ns)
    kfs, _ = split(run(stream, Frontend(calib, tracker=FakeTracker())))
    assert len(kfs) == 21
    for a, b in zip(kfs, kfs[1:], strict=False):
        np.testing.assert_allclose(b.wheel.T_O0_O1, rel(a.stamp_ns, b.stamp_ns), atol=1e-12)


# --------------------------------------------------------------------------- config / memory
def test_frontend_config_validation_and_loading():
    cfg = from_dict(FrontendConfig, {"keyframe_rate_hz_without_camera": 5,
                                     "wheel_noise": {"sigma_vy": 0.2}})
    assert cfg.keyframe_rate_hz_without_camera == 5.0 and cfg.wheel_noise.sigma_vy == 0.2
    assert isinstance(cfg.wheel_noise, WheelNoise)
    for bad in ({"keyframe_rate_hz_without_camera": 0}, {"max_wheel_gap_s": -1.0},
                {"gap_noise_scale": 0.5}, {"standstill_noise_scale": 2.0},
                {"wheel_noise": {"sigma_wheel_speed": 0}}, {"unknown": 1}):
        with pytest.raises(ConfigError):
            from_dict(FrontendConfig, bad)


@pytest.mark.slow
def test_memory_stays_bounded_over_a_long_stream():
    fe = Frontend(Calibration(encoder=FINE), FrontendConfig(use_camera=False))
    n = 100_000
    caps = []
    n_kf = n_gps = 0
    for k in range(n):
        t = T0 + k * 10 * MS
        events = fe.process(ticks(t))
        if k % 20 == 7:
            events += fe.process(fix(t + 3 * MS))
        for e in events:
            n_kf += isinstance(e, KeyframeEvent)
            n_gps += isinstance(e, GpsEvent)
        if k % 10_000 == 9_999:
            caps.append((len(fe.preintegrator), fe.preintegrator.capacity))
    assert fe.flush() == []
    assert n_kf == 10_000 and n_gps == 5_000
    assert max(c[0] for c in caps) <= 12 and max(c[1] for c in caps) <= 256
    assert fe.stats["wheel_samples"] == n


def test_pending_queue_is_bounded_when_the_wheel_data_stop(set_constant):
    set_constant(Frontend, "MAX_PENDING", 20)
    fe = Frontend(CALIB, FrontendConfig(), tracker=FakeTracker())
    fe.process(ticks(T0))
    for k in range(1, 200):  # the wheels stop; images and fixes keep coming
        fe.process(image(T0 + k * 100 * MS))
        fe.process(fix(T0 + k * 100 * MS + 50 * MS))
        assert fe.pending <= 20
    st = fe.stats
    assert st["images_pending_overflow"] + st["gps_pending_overflow"] == 2 * 199 - 20
    # the newest items survive: once the wheels resume they are emitted
    ev = fe.process(ticks(T0 + 200 * 100 * MS))
    kfs, gps = split(ev)
    img = [e.stamp_ns for e in kfs if e.has_image]
    assert len(img) + len(gps) == 20
    assert min(img + [g.fix.stamp_ns for g in gps]) >= T0 + 189 * 100 * MS
