"""The GTSAM fixed-lag smoother back-end (issue 6): wheel, visual and GPS factors, online yaw.

Importing this package registers ``"smoother"`` in :mod:`gpsvwo.backends.base` without importing
gtsam: the factory imports :mod:`gpsvwo.backends.smoother.backend` on first use, so that the CLI and
the config loader stay light (docs/conventions.md §9).
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

from gpsvwo.backends.base import register
from gpsvwo.backends.smoother.config import SmootherConfig

if TYPE_CHECKING:
    from gpsvwo.backends.smoother.backend import ExtrinsicSample, SmootherBackend

__all__ = ["ExtrinsicSample", "SmootherBackend", "SmootherConfig", "make_smoother"]


@register("smoother")
def make_smoother(calibration: Any, config: SmootherConfig | None = None, *,
                  origin: Any = None, initial_extrinsic: Any = None) -> SmootherBackend:
    """Build a :class:`SmootherBackend` (the registered factory; imports gtsam lazily)."""
    from gpsvwo.backends.smoother.backend import SmootherBackend

    return SmootherBackend(calibration, config, origin=origin,
                           initial_extrinsic=initial_extrinsic)


def __getattr__(name: str) -> Any:
    if name in ("SmootherBackend", "ExtrinsicSample"):
        from gpsvwo.backends.smoother import backend

        return getattr(backend, name)
    raise AttributeError(f"module 'gpsvwo.backends.smoother' has no attribute {name!r}")
