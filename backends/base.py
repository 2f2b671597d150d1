"""The back-end protocol and the registry that maps a name to a back-end class.

A back-end consumes the front-end's events (``gpsvwo.frontend.events``) one at a time and keeps
the current estimate. The pipeline only ever talks to this protocol, so the MSCKF and the
smoother are interchangeable by configuration.
"""

from __future__ import annotations

import enum
from collections.abc import Callable
from typing import Any, Protocol, runtime_checkable

from gpsvwo.errors import ConfigError
from gpsvwo.frontend.events import FrontendEvent
from gpsvwo.types import Estimate


class Variant(enum.Enum):
    """How GPS is used (the paper's Sec. V).

    * ``VWO`` — GPS is not fused; output expressed in E through the initial alignment.
    * ``GPS_VWO_FIXED`` — the extrinsic is estimated at initialization, then fixed
      (Lee et al. 2020).
    * ``GPS_VWO`` — the 1-DoF active angle of the extrinsic is estimated online (the paper).
    """

    VWO = "vwo"
    GPS_VWO_FIXED = "gps-vwo-fixed"
    GPS_VWO = "gps-vwo"


class ExtrinsicParam(enum.Enum):
    """Which part of ``R_E_V = Rz(yaw)·Ry(pitch)·Rx(roll)`` is estimated online."""

    YAW = "yaw"
    PITCH = "pitch"
    ROLL = "roll"
    FULL = "3dof"


@runtime_checkable
class Backend(Protocol):
    """What every estimator offers the pipeline."""

    def process(self, event: FrontendEvent) -> Estimate | None:
        """Consume one front-end event; return a new estimate when the event produced one."""
        ...

    def estimate(self) -> Estimate | None:
        """The latest estimate (None before the first keyframe)."""
        ...

    def diagnostics(self) -> dict[str, Any]:
        """Counters and timings (updates, rejections, ...), JSON-serializable."""
        ...

    def current_extrinsic(self) -> tuple[Any, Any] | None:
        """The current ``(R_E_V (3, 3), p_E_V (3,))``, or None before the GPS alignment."""
        ...

    def extrinsic_history(self) -> list[Any]:
        """Samples with ``stamp_ns``, ``yaw_rad`` ... ``roll_sigma_rad`` per keyframe."""
        ...


_REGISTRY: dict[str, Callable[..., Backend]] = {}


def register(name: str) -> Callable[[Callable[..., Backend]], Callable[..., Backend]]:
    """Class decorator: make a back-end available under ``name``."""

    def deco(cls: Callable[..., Backend]) -> Callable[..., Backend]:
        _REGISTRY[name] = cls
        return cls

    return deco


def available() -> list[str]:
    """Names of the registered back-ends (imports the built-in ones first)."""
    _load_builtin()
    return sorted(_REGISTRY)


def get_backend(name: str) -> Callable[..., Backend]:
    """The back-end factory registered as ``name``.

    Raises:
        ConfigError: unknown name (the message lists the valid ones).
    """
    _load_builtin()
    try:
        return _REGISTRY[name]
    except KeyError:
        raise ConfigError(
            f"unknown backend '{name}'; valid backends: {', '.join(sorted(_REGISTRY))}"
        ) from None


def _load_builtin() -> None:
    import importlib

    for mod in ("gpsvwo.backends.msckf", "gpsvwo.backends.smoother"):
        try:
            importlib.import_module(mod)
        except ModuleNotFoundError as e:
            if e.name != mod:
                raise
