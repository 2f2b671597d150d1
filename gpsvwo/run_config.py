"""The root configuration of a run: one frozen section per component, loaded from YAML.

``gpsvwo.config`` holds the loading machinery and the reader's section; this module ties the
components' own config dataclasses (front-end, tracker, back-ends) together, which core
modules may not import. The back-end is chosen by ``backend:`` alone.
"""

from __future__ import annotations

import enum
import math
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from gpsvwo.backends.msckf.config import MsckfConfig
from gpsvwo.backends.smoother.config import SmootherConfig
from gpsvwo.config import DatasetConfig, from_dict, read_yaml_mapping
from gpsvwo.errors import ConfigError
from gpsvwo.frontend.frontend import FrontendConfig
from gpsvwo.frontend.vision.klt import KltConfig


class TrackerKind(enum.Enum):
    """Which visual tracker feeds the back-end.

    * ``auto`` — KLT on the data set's images; the simulator's feature side file when the
      data set has no images but has ``simulation/features.csv``; none otherwise.
    * ``klt`` — the KLT tracker (needs images).
    * ``sim`` — the simulated tracker (needs ``simulation/features.csv``).
    * ``none`` — no camera: keyframes at a fixed rate.
    """

    AUTO = "auto"
    KLT = "klt"
    SIM = "sim"
    NONE = "none"


@dataclass(frozen=True)
class RunConfig:
    """How a run is driven.

    Attributes:
        max_seconds: stop after this many seconds of data (None: the whole data set).
        flush_every_s: write the trajectory to disk at least this often (wall time), s.
        reorder_window_s: streaming (``Estimator.feed``) only: measurements are held this
            long (in data time, behind the newest stamp fed) and released in stamp order, so
            sensors that arrive slightly out of order are merged correctly; a measurement
            older than the last one released is dropped and counted
            (``Estimator.diagnostics()["reorder"]["late_dropped"]``). The estimates come
            out this much later. 0 disables the buffer (the feed must then be in stamp
            order), s.
        reorder_max_items: streaming only: the reorder buffer never holds more than this
            many measurements; beyond it the oldest is released early (counted as
            ``forced``).
        degraded_min_tracks: with the camera on, an image keyframe with fewer tracked
            features than this is a blind frame (a black, overexposed or featureless
            image, a dead camera) ...
        degraded_blind_s: ... and once the frames have been blind for this long, every
            estimate is reported ``DEGRADED`` until a frame with enough tracks comes back
            (the back-end runs on wheels and GPS meanwhile), s.
    """

    max_seconds: float | None = None
    flush_every_s: float = 2.0
    reorder_window_s: float = 0.1
    reorder_max_items: int = 2000
    degraded_min_tracks: int = 10
    degraded_blind_s: float = 1.0

    def __post_init__(self) -> None:
        if self.max_seconds is not None and not self.max_seconds > 0:
            raise ConfigError(f"run.max_seconds: must be > 0, got {self.max_seconds}")
        if not self.flush_every_s > 0:
            raise ConfigError(f"run.flush_every_s: must be > 0, got {self.flush_every_s}")
        if not (math.isfinite(self.reorder_window_s) and 0 <= self.reorder_window_s <= 60):
            raise ConfigError("run.reorder_window_s: must be in [0, 60] s, got "
                              f"{self.reorder_window_s}")
        if isinstance(self.reorder_max_items, bool) or not (
                isinstance(self.reorder_max_items, int) and self.reorder_max_items >= 1):
            raise ConfigError("run.reorder_max_items: must be an integer >= 1, got "
                              f"{self.reorder_max_items!r}")
        if isinstance(self.degraded_min_tracks, bool) or not (
                isinstance(self.degraded_min_tracks, int) and self.degraded_min_tracks >= 0):
            raise ConfigError("run.degraded_min_tracks: must be an integer >= 0, got "
                              f"{self.degraded_min_tracks!r}")
        if not (isinstance(self.degraded_blind_s, int | float)
                and math.isfinite(self.degraded_blind_s) and self.degraded_blind_s >= 0):
            raise ConfigError("run.degraded_blind_s: must be finite and >= 0, got "
                              f"{self.degraded_blind_s!r}")


BACKENDS = ("msckf", "smoother")


@dataclass(frozen=True)
class Config:
    """Everything a run is tuned by (calibration comes from the data set).

    Attributes:
        dataset: reader options.
        frontend: wheel model and keyframe driver.
        tracker: which tracker (:class:`TrackerKind`).
        klt: KLT tracker options.
        backend: which estimator runs: ``msckf`` (the paper's filter) or ``smoother`` (the
            GTSAM fixed-lag smoother). Each has its own section below, with its own
            ``variant``; only the selected one is used.
        msckf: options of the MSCKF back-end.
        smoother: options of the GTSAM fixed-lag smoother back-end.
        run: run control.
    """

    dataset: DatasetConfig = field(default_factory=DatasetConfig)
    frontend: FrontendConfig = field(default_factory=FrontendConfig)
    tracker: TrackerKind = TrackerKind.AUTO
    klt: KltConfig = field(default_factory=KltConfig)
    backend: str = "msckf"
    msckf: MsckfConfig = field(default_factory=MsckfConfig)
    smoother: SmootherConfig = field(default_factory=SmootherConfig)
    run: RunConfig = field(default_factory=RunConfig)

    def __post_init__(self) -> None:
        if self.backend not in BACKENDS:
            raise ConfigError(
                f"backend: unknown backend '{self.backend}'; valid: {', '.join(BACKENDS)}")

    @property
    def backend_options(self) -> MsckfConfig | SmootherConfig:
        """The section of the selected back-end (``self.msckf`` or ``self.smoother``)."""
        return self.msckf if self.backend == "msckf" else self.smoother

    @property
    def active_variant(self) -> str:
        """The variant of the selected back-end: ``vwo``, ``gps-vwo-fixed`` or ``gps-vwo``."""
        return self.backend_options.variant.value


def load_config(source: str | Path | Mapping[str, Any] | Config | None = None) -> Config:
    """Load the root :class:`Config` from a YAML file, a mapping, or defaults (``None``).

    Raises:
        ConfigError: unreadable file, invalid YAML, unknown key (named, with the valid keys
            listed) or bad value.
    """
    if source is None:
        return Config()
    if isinstance(source, Config):
        return source
    if isinstance(source, Mapping):
        return from_dict(Config, source)
    path = Path(source)
    data = read_yaml_mapping(path)
    try:
        return from_dict(Config, data)
    except ConfigError as e:
        raise ConfigError(f"{path}: {e}") from None
