"""Checks of the shared V→E initializer's options, as both back-end configs hold them.

Kept free of numpy so that the configs stay cheap to import.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import Any

__all__ = ["check_alignment_wait"]


def check_alignment_wait(cfg: Any, check: Callable[[bool, str, str], None]) -> None:
    """``init_max_yaw_sigma_deg`` and ``init_max_distance_m`` of ``cfg``, through the
    config's own ``check(cond, key, msg)`` (which names its section)."""
    s = cfg.init.max_yaw_sigma_deg
    check(s is None or (math.isfinite(s) and s > 0), "init_max_yaw_sigma_deg",
          f"must be None or finite and > 0, got {s}")
    check(cfg.init.max_distance_m >= cfg.init.min_distance_m, "init_max_distance_m",
          f"must be >= init_min_distance_m = {cfg.init_min_distance_m}, got "
          f"{cfg.init_max_distance_m}")
