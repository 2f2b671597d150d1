"""The root configuration of a run: one frozen section per component, loaded from YAML.

``gpsvwo.config`` holds the loading machinery and the reader's section; this module ties the
components' own config dataclasses (front-end, tracker, back-ends) together, which core
modules may not import. The back-end is chosen by ``backend:`` alone: ``variant`` and the
sections both back-ends use (``init``, ``gps``, ``recovery``, ``visual``) are top-level keys,
composed into ``msckf`` and ``smoother``, so switching the back-end keeps all of them.
"""

from __future__ import annotations

import dataclasses
import enum
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Annotated, Any, ClassVar

from gpsvwo.backends.base import Variant
from gpsvwo.backends.config import GpsConfig, InitConfig, RecoveryConfig, VisualConfig
from gpsvwo.backends.msckf.config import MsckfConfig
from gpsvwo.backends.smoother.config import SmootherConfig
from gpsvwo.config import DatasetConfig, Legacy, Range, Section, from_dict, read_yaml_mapping
from gpsvwo.config_renames import LEGACY_REMOVED, LEGACY_RENAMED
from gpsvwo.errors import ConfigError
from gpsvwo.frontend.frontend import LEGACY_FRONTEND_REMOVED, FrontendConfig
from gpsvwo.frontend.vision.klt import LEGACY_KLT_REMOVED, KltConfig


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
class RunConfig(Section):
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
        degraded_min_tracks: with the camera on, an image keyframe with fewer tracked
            features than this is a blind frame (a black, overexposed or featureless
            image, a dead camera) ...
        degraded_blind_s: ... and once the frames have been blind for this long, every
            estimate is reported ``DEGRADED`` until a frame with enough tracks comes back
            (the back-end runs on wheels and GPS meanwhile), s.
    """

    SECTION: ClassVar[str] = "run"

    max_seconds: Annotated[float, Range(gt=0)] | None = None
    flush_every_s: Annotated[float, Range(gt=0)] = 2.0
    reorder_window_s: Annotated[float, Range(ge=0, le=60)] = 0.1
    degraded_min_tracks: Annotated[int, Range(ge=0)] = 10
    degraded_blind_s: Annotated[float, Range(ge=0)] = 1.0


BACKENDS = ("msckf", "smoother")

#: Streaming only: the reorder buffer never holds more than this many measurements; beyond
#: it the oldest is released early (counted as ``forced``). Was ``run.reorder_max_items``: a
#: memory bound, 20 s of every sensor of a KAIST drive at the default 0.1 s window's rates.
REORDER_MAX_ITEMS = 2000

#: Keys of older releases: the loader's errors name the new key, or say why the key went.
LEGACY = Legacy(renamed=LEGACY_RENAMED,
                removed={**LEGACY_REMOVED, **LEGACY_FRONTEND_REMOVED, **LEGACY_KLT_REMOVED,
                         "run.reorder_max_items": "it is now the constant REORDER_MAX_ITEMS of "
                                                  "gpsvwo.run_config (a memory bound)"})

_SHARED = ("variant", "init", "gps", "recovery", "visual")


@dataclass(frozen=True)
class Config(Section):
    """Everything a run is tuned by (calibration comes from the data set).

    Attributes:
        dataset: reader options.
        frontend: wheel model and keyframe driver.
        tracker: which tracker (:class:`TrackerKind`).
        klt: KLT tracker options.
        backend: which estimator runs: ``msckf`` (the paper's filter) or ``smoother`` (the
            GTSAM fixed-lag smoother). Only its own section below is used; everything above
            ``msckf`` is shared, so changing this key alone compares the two estimators on
            the same variant, initialization, GPS model and recovery.
        variant: how GPS is used (paper Sec. V): ``vwo`` (not fused; the odometry placed in
            E by the initial alignment), ``gps-vwo-fixed`` (the extrinsic estimated at the
            initialization, then fixed) or ``gps-vwo`` (its active angle estimated online).
        init: the V→E initialization (both back-ends).
        gps: GPS fusion and the GPS bias model (both back-ends).
        recovery: divergence recovery (both back-ends).
        visual: how the back-ends use the feature tracks.
        msckf: options of the MSCKF back-end alone.
        smoother: options of the GTSAM fixed-lag smoother back-end alone.
        run: run control.
    """

    dataset: DatasetConfig = field(default_factory=DatasetConfig)
    frontend: FrontendConfig = field(default_factory=FrontendConfig)
    tracker: TrackerKind = TrackerKind.AUTO
    klt: KltConfig = field(default_factory=KltConfig)
    backend: str = "msckf"
    variant: Variant = Variant.GPS_VWO
    init: InitConfig = field(default_factory=InitConfig)
    gps: GpsConfig = field(default_factory=GpsConfig)
    recovery: RecoveryConfig = field(default_factory=RecoveryConfig)
    visual: VisualConfig = field(default_factory=VisualConfig)
    msckf: MsckfConfig = field(default_factory=MsckfConfig)
    smoother: SmootherConfig = field(default_factory=SmootherConfig)
    run: RunConfig = field(default_factory=RunConfig)

    def __post_init__(self) -> None:
        if self.backend not in BACKENDS:
            raise ConfigError(
                f"backend: unknown backend '{self.backend}'; valid: {', '.join(BACKENDS)}")
        super().__post_init__()
        shared = {k: getattr(self, k) for k in _SHARED}
        # the shared sections are the root's: compose them into both back-end sections
        for name in BACKENDS:
            sec = getattr(self, name)
            if any(getattr(sec, k) is not v for k, v in shared.items()):
                object.__setattr__(self, name, dataclasses.replace(sec, **shared))

    @property
    def backend_options(self) -> MsckfConfig | SmootherConfig:
        """The section of the selected back-end (``self.msckf`` or ``self.smoother``)."""
        return self.msckf if self.backend == "msckf" else self.smoother

    @property
    def active_variant(self) -> str:
        """The variant both back-ends run: ``vwo``, ``gps-vwo-fixed`` or ``gps-vwo``."""
        return self.variant.value


def load_config(source: str | Path | Mapping[str, Any] | Config | None = None) -> Config:
    """Load the root :class:`Config` from a YAML file, a mapping, or defaults (``None``).

    Raises:
        ConfigError: unreadable file, invalid YAML, unknown key (named, with the valid keys
            listed), a key of an older release (named with its new key, or why it went) or
            a bad value.
    """
    if source is None:
        return Config()
    if isinstance(source, Config):
        return source
    if isinstance(source, Mapping):
        return from_dict(Config, source, legacy=LEGACY)
    path = Path(source)
    data = read_yaml_mapping(path)
    try:
        return from_dict(Config, data, legacy=LEGACY)
    except ConfigError as e:
        raise ConfigError(f"{path}: {e}") from None
