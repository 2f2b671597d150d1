"""The event loop both back-ends share: their construction from a config and the dispatch
of the front-end's events.

A back-end subclasses :class:`EventBackend`, names itself (``NAME``, the prefix of its
messages) and its config class (``CONFIG``), and implements ``_on_keyframe`` and
``_on_gps``; :meth:`EventBackend.process` and :meth:`EventBackend.estimate` are the
:class:`gpsvwo.backends.base.Backend` protocol's, the same for both.
"""

from __future__ import annotations

import time
from typing import Any, ClassVar, Generic, TypeVar

import numpy as np
from numpy.typing import NDArray

from gpsvwo.backends.common.truth import checked_initial_extrinsic
from gpsvwo.backends.config import BackendSections
from gpsvwo.errors import ConfigError
from gpsvwo.frontend.events import FrontendEvent, GpsEvent, KeyframeEvent
from gpsvwo.types import Calibration, Estimate

F64 = NDArray[np.float64]
C = TypeVar("C", bound=BackendSections)

__all__ = ["EventBackend"]


class EventBackend(Generic[C]):
    """Base of the back-ends: the config check, the perturbed start's truth and the event
    dispatch (a keyframe returns the new estimate, a GPS fix returns None and is timed in
    ``_t_gps``, ms)."""

    NAME: ClassVar[str] = ""
    CONFIG: ClassVar[type[Any]] = BackendSections
    config: C
    calibration: Calibration
    _truth: tuple[F64, F64] | None
    _estimate: Estimate | None
    _t_gps: list[float]

    def _configure(
        self,
        calibration: Calibration,
        config: C | None,
        initial_extrinsic: tuple[F64, F64] | None,
    ) -> C:
        """Set ``config`` (the default ``CONFIG()`` when None), ``calibration`` and the
        perturbed start's checked truth; returns the config.

        Raises:
            ConfigError: a config of another type, or a bad or missing ``initial_extrinsic``
                for a perturbed start.
        """
        self.config = cfg = config if config is not None else self.CONFIG()
        if not isinstance(cfg, self.CONFIG):
            raise ConfigError(
                f"{self.NAME}: config must be a {self.CONFIG.__name__}, got {type(cfg).__name__}"
            )
        self.calibration = calibration
        self._truth = checked_initial_extrinsic(
            self.NAME, cfg.init.perturbed_start, initial_extrinsic
        )
        return cfg

    def process(self, event: FrontendEvent) -> Estimate | None:
        """Consume one event; a keyframe returns the new estimate, a GPS fix returns None."""
        if isinstance(event, KeyframeEvent):
            return self._on_keyframe(event)
        if isinstance(event, GpsEvent):
            t0 = time.perf_counter()
            self._on_gps(event)
            self._t_gps.append(1e3 * (time.perf_counter() - t0))
            return None
        raise TypeError(f"{self.NAME}: unknown event type {type(event).__name__}")

    def estimate(self) -> Estimate | None:
        """The estimate at the latest keyframe (None before the first)."""
        return self._estimate

    def _on_keyframe(self, ev: KeyframeEvent) -> Estimate | None:
        raise NotImplementedError

    def _on_gps(self, ev: GpsEvent) -> None:
        raise NotImplementedError
