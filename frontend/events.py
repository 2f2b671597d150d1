"""What the front-end hands to a back-end: wheel deltas, keyframes and GPS events.

These types are the whole contract between ``frontend`` and ``backends``. Every stamp is int
ns; every covariance orders the error state as ``(δθ, δp)`` — rotation first, right
perturbation, like GTSAM's ``Pose3`` — so a delta maps directly onto a ``BetweenFactorPose3``.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray

from gpsvwo.types import GpsFix

F64 = NDArray[np.float64]
I64 = NDArray[np.int64]


@dataclass(frozen=True, eq=False)
class WheelDelta:
    """Preintegrated wheel motion of O between two stamps, expressed in O at ``t0_ns``.

    ``T_O0_O1 = [[R_O0_O1, p_O0_O1], [0, 1]]``, with a right-perturbation error
    ``T = T̂ · Exp(ξ)``, ``ξ = (δθ, δp)``.

    Attributes:
        t0_ns: start stamp, ns.
        t1_ns: end stamp, ns (``t1_ns >= t0_ns``; equal stamps give the identity).
        R_O0_O1: (3, 3) rotation of O at t1 into O at t0.
        p_O0_O1: (3,) position of O at t1 in O at t0, m.
        covariance: (6, 6) covariance of ``ξ``, (rad², m²).
        distance_m: distance rolled along the way (mean of both wheels), m.
    """

    t0_ns: int
    t1_ns: int
    R_O0_O1: F64
    p_O0_O1: F64
    covariance: F64
    distance_m: float = 0.0

    @property
    def T_O0_O1(self) -> F64:
        """(4, 4) homogeneous transform."""
        T = np.eye(4)
        T[:3, :3] = self.R_O0_O1
        T[:3, 3] = self.p_O0_O1
        return T

    @staticmethod
    def identity(t_ns: int) -> WheelDelta:
        """The zero motion at ``t_ns`` (zero covariance)."""
        return WheelDelta(t_ns, t_ns, np.eye(3), np.zeros(3), np.zeros((6, 6)), 0.0)


@dataclass(frozen=True, eq=False)
class FeatureObservations:
    """The feature observations of one camera frame.

    Attributes:
        stamp_ns: image stamp, ns.
        track_ids: (K,) int64 track ids (for simulated tracks: the landmark ids).
        uv_px: (K, 2) raw (distorted) pixel coordinates, px.
        xn: (K, 2) undistorted normalized coordinates ``(X/Z, Y/Z)`` in C.
    """

    stamp_ns: int
    track_ids: I64
    uv_px: F64
    xn: F64

    def __len__(self) -> int:
        return int(self.track_ids.shape[0])

    @staticmethod
    def empty(stamp_ns: int) -> FeatureObservations:
        """No features at ``stamp_ns``."""
        return FeatureObservations(stamp_ns, np.zeros(0, np.int64), np.zeros((0, 2)),
                                   np.zeros((0, 2)))


@dataclass(frozen=True, eq=False)
class WheelRevision:
    """A camera-corrected wheel delta for an earlier keyframe interval.

    The front-end's summed slip test fires only after the keyframes of its run were emitted
    with their wheel yaw (:mod:`gpsvwo.frontend.slip`, docs/frontend.md "Wheel slip"). The slip
    keyframe's ``wheel`` takes their yaw error back, which is all a filter can use. A
    back-end that still holds those intervals (the fixed-lag smoother) can instead replace
    each interval's wheel factor by ``delta`` and take ``yaw_correction_rad`` out of the
    slip keyframe's ``wheel``, so that no correction is counted twice.

    Attributes:
        delta: the corrected motion of that interval: ``t0_ns``/``t1_ns`` name the two
            consecutive keyframes, the yaw is the camera's.
        yaw_correction_rad: the yaw added to the interval's wheel rotation (about O's z,
            right-multiplied), rad; the slip keyframe's ``wheel`` also carries it, with
            ``delta.covariance[2, 2]`` of its yaw variance.
    """

    delta: WheelDelta
    yaw_correction_rad: float


@dataclass(frozen=True, eq=False)
class KeyframeEvent:
    """One keyframe: an image stamp (or a fixed-rate tick without camera).

    Attributes:
        stamp_ns: keyframe stamp, ns.
        wheel: preintegrated motion from the previous keyframe to this one (for the first
            keyframe: the identity at ``stamp_ns``).
        features: observations in this frame (empty without a camera).
        lost_track_ids: (L,) tracks seen before but not in this frame: their observation
            sequence is complete.
        has_image: whether a camera image belongs to this keyframe.
        wheel_slip: the camera contradicted the wheel rotation over this interval (wheel
            slip, :mod:`gpsvwo.frontend.slip`): ``wheel`` then carries the camera's rotation and a
            widened covariance.
        wheel_degraded: a slip was detected at this keyframe or within the front-end's
            ``slip_degraded_hold_s`` before it: the back-ends report status DEGRADED.
        wheel_revisions: on a slip found late, the corrected deltas of the earlier
            keyframes of the run (oldest first), whose yaw ``wheel`` also takes back;
            empty otherwise (:class:`WheelRevision`).
    """

    stamp_ns: int
    wheel: WheelDelta
    features: FeatureObservations
    lost_track_ids: I64 = field(default_factory=lambda: np.zeros(0, np.int64))
    has_image: bool = False
    wheel_slip: bool = False
    wheel_degraded: bool = False
    wheel_revisions: tuple[WheelRevision, ...] = ()


@dataclass(frozen=True, eq=False)
class GpsEvent:
    """A GPS fix with the wheel motion that places it in time.

    Attributes:
        fix: the fix.
        keyframe_stamp_ns: stamp of the last keyframe at or before the fix.
        wheel_from_keyframe: motion of O from that keyframe to the fix's stamp.
    """

    fix: GpsFix
    keyframe_stamp_ns: int
    wheel_from_keyframe: WheelDelta


FrontendEvent = KeyframeEvent | GpsEvent
