"""The GTSAM fixed-lag smoother back-end (issue 6): wheel, visual and GPS factors, online yaw.

Importing this package registers ``"smoother"`` in :mod:`backends.base` without importing
gtsam: the factory imports :mod:`backends.smoother.backend` on first use, so that the CLI and
the config loader stay light (docs/conventions.md §9).
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

from backends.base import register
from backends.smoother.config import SmootherConfig

if TYPE_CHECKING:
    from backends.smoother.backend import ExtrinsicSample, SmootherBackend

__all__ = ["ExtrinsicSample", "SmootherBackend", "SmootherConfig", "make_smoother"]


@register("smoother")
def make_smoother(calibration: Any, config: SmootherConfig | None = None, *,
                  origin: Any = None, initial_extrinsic: Any = None) -> SmootherBackend:
    """Build a :class:`SmootherBackend` (the registered factory; imports gtsam lazily)."""
    from backends.smoother.backend import SmootherBackend

    return SmootherBackend(calibration, config, origin=origin,
                           initial_extrinsic=initial_extrinsic)


def __getattr__(name: str) -> Any:
    if name in ("SmootherBackend", "ExtrinsicSample"):
        from backends.smoother import backend

        return getattr(backend, name)
    raise AttributeError(f"module 'backends.smoother' has no attribute {name!r}")
