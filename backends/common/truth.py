"""The ground-truth extrinsic of a perturbed start (paper Sec. V-A), checked once for both
back-ends, and its perturbation."""

from __future__ import annotations

import math
from typing import Any

import numpy as np
from numpy.typing import NDArray

from gpsvwo.errors import ConfigError, GeometryError
from gpsvwo.geometry import check_rotation, ypr_from_rot

F64 = NDArray[np.float64]

__all__ = ["checked_initial_extrinsic", "perturbed_truth"]


def checked_initial_extrinsic(
    who: str, perturbed_start: bool, initial_extrinsic: tuple[F64, F64] | None
) -> tuple[F64, F64] | None:
    """The true ``(R_E_V, p_E_V)`` a perturbed start begins from, validated.

    Args:
        who: the back-end's name, for the messages.
        perturbed_start: whether the config asks for ``init_*_error_deg``.
        initial_extrinsic: what the caller passed (ground truth), or None.

    Returns:
        ``(R_E_V, p_E_V)`` when ``perturbed_start``, else None.

    Raises:
        ConfigError: a perturbed start without ground truth, or a malformed one.
    """
    if not perturbed_start:
        return None
    if initial_extrinsic is None:
        raise ConfigError(
            f"{who}: init_yaw/pitch/roll_error_deg start the extrinsic from the true "
            "R_E_V, p_E_V (paper Sec. V-A), which needs ground truth: pass "
            "initial_extrinsic=(R_E_V, p_E_V)"
        )
    try:
        R = check_rotation(np.asarray(initial_extrinsic[0], dtype=np.float64), "R_E_V")
        p = np.asarray(initial_extrinsic[1], dtype=np.float64)
    except (GeometryError, ValueError, TypeError, IndexError) as exc:
        raise ConfigError(f"{who}: bad initial_extrinsic: {exc}") from exc
    if p.shape != (3,) or not np.all(np.isfinite(p)):
        raise ConfigError(
            f"{who}: initial_extrinsic p_E_V must be a finite (3,), got shape {p.shape}"
        )
    return R, p


def perturbed_truth(R_true: F64, cfg: Any, stamp_ns: int) -> tuple[F64, dict[str, Any]]:
    """The angles a perturbed start begins from, and its record for the diagnostics.

    Args:
        R_true: (3, 3) the true ``R_E_V``.
        cfg: a back-end config with ``init_yaw_error_deg``, ``init_pitch_error_deg`` and
            ``init_roll_error_deg`` (None: 0).
        stamp_ns: the stamp of the start (the first fix).

    Returns:
        ``(yaw, pitch, roll)`` (3,) of ``R_true`` plus the errors, rad, and the ``init``
        entry of the diagnostics.
    """
    err = np.radians(
        [
            cfg.init.yaw_error_deg or 0.0,
            cfg.init.pitch_error_deg or 0.0,
            cfg.init.roll_error_deg or 0.0,
        ]
    )
    ypr = np.array(ypr_from_rot(R_true)) + err
    info = {
        "method": "truth+perturbation",
        "stamp_ns": int(stamp_ns),
        "yaw_deg": math.degrees(ypr[0]),
        "pitch_deg": math.degrees(ypr[1]),
        "roll_deg": math.degrees(ypr[2]),
        "error_deg": np.degrees(err).tolist(),
    }
    return ypr, info
