"""The smoother's GTSAM keys (poses, the extrinsic, the GPS bias) and small value helpers."""

from __future__ import annotations

from typing import Any

import gtsam
import numpy as np

from gpsvwo.frontend.events import WheelDelta

__all__ = [
    "YAW_KEY",
    "bias_key",
    "copy_value",
    "delta_pose",
    "factor_keys",
    "is_bias_key",
    "pose_key",
]

YAW_KEY = gtsam.symbol("e", 0)
"""Key of the extrinsic ``e0``: the yaw, or ``(yaw, δt)`` (a ``Vector`` value)."""

_B = ord("b")


def pose_key(i: int) -> int:
    """Key of the i-th keyframe's ``Pose3`` (O in V)."""
    return int(gtsam.symbol("x", i))


def bias_key(j: int) -> int:
    """Key of the GPS bias ``b_E_G`` (``Point3``, in E) at the j-th fused fix."""
    return int(gtsam.symbol("b", j))


def is_bias_key(k: int) -> bool:
    """Whether ``k`` is a GPS bias key."""
    return bool(gtsam.Symbol(int(k)).chr() == _B)


def factor_keys(f: Any) -> list[int]:
    """The keys of the factor ``f``."""
    return [int(k) for k in f.keys()]


def delta_pose(d: WheelDelta) -> Any:
    """``d``'s motion ``T_O0_O1`` as a ``gtsam.Pose3``."""
    return gtsam.Pose3(gtsam.Rot3(d.R_O0_O1), np.asarray(d.p_O0_O1, dtype=np.float64))


def copy_value(src: Any, dst: Any, k: int) -> None:
    """Copy the value of key ``k`` from the ``gtsam.Values`` ``src`` into ``dst``."""
    if k == YAW_KEY:
        dst.insert(k, src.atVector(k))
    elif is_bias_key(k):
        dst.insertPoint3(k, src.atPoint3(k))
    else:
        dst.insert(k, src.atPose3(k))
