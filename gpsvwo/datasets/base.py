"""The reader contract: a :class:`Dataset` streams time-ordered measurements and counts skips.

Every reader reports bad input the same way, through a :class:`SkipLog`: a malformed record
is skipped, counted under a short reason and logged with its file and line; in strict mode
the same call raises :class:`gpsvwo.errors.DataFormatError` instead.
"""

from __future__ import annotations

import abc
import logging
from collections import Counter
from collections.abc import Iterable, Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from gpsvwo.errors import DataFormatError
from gpsvwo.types import Calibration, Measurement, Trajectory

if TYPE_CHECKING:
    from gpsvwo.config import DatasetConfig
    from gpsvwo.geodesy import GeodeticPoint

log = logging.getLogger("gpsvwo.datasets")

#: Sensor names used everywhere (info output, configs, the stream filter).
SENSOR_NAMES: tuple[str, ...] = ("wheel", "gps", "vrs_gps", "camera", "ground_truth")

#: Largest GPS position variance a reader accepts, m² (σ = 10 km): a fix reporting more
#: carries no information and is a counted skip, like one reporting 0 or less.
GPS_MAX_VARIANCE_M2 = 1e8


def gps_covariance_problem(cov: object) -> tuple[str, str] | None:
    """Why a reported GPS position covariance is absurd, or None when it is usable.

    Args:
        cov: the 3x3 ENU covariance (m²) as 9 row-major values or a (3, 3) array.

    Returns:
        ``(reason suffix, detail)``: ``"non-finite covariance"``, ``"negative covariance
        diagonal"``, ``"zero covariance diagonal"``, ``"covariance too large"`` (a variance
        above :data:`GPS_MAX_VARIANCE_M2`) or ``"covariance not positive definite"``
        (asymmetric, or an eigenvalue <= 0).
    """
    C = np.asarray(cov, dtype=np.float64).reshape(3, 3)
    d = np.diag(C)
    if not np.all(np.isfinite(C)):
        return "non-finite covariance", f"covariance {C.ravel().tolist()}"
    if np.any(d < 0):
        return "negative covariance diagonal", f"diagonal ({d[0]}, {d[1]}, {d[2]})"
    if np.any(d == 0):
        return "zero covariance diagonal", f"diagonal ({d[0]}, {d[1]}, {d[2]})"
    if np.any(d > GPS_MAX_VARIANCE_M2):
        return ("covariance too large",
                f"diagonal ({d[0]:.6g}, {d[1]:.6g}, {d[2]:.6g}) m² exceeds "
                f"{GPS_MAX_VARIANCE_M2:.0e} m²")
    scale = float(np.max(d))
    if np.max(np.abs(C - C.T)) > 1e-6 * scale or np.linalg.eigvalsh(0.5 * (C + C.T))[0] <= 0:
        return "covariance not positive definite", f"covariance {C.ravel().tolist()}"
    return None


class SkipLog:
    """Counts skipped records by reason; raises instead when ``strict``.

    Args:
        strict: turn every skip into a :class:`DataFormatError`.
        max_logged: how many messages per reason are logged as warnings (the rest are
            only counted, so a file full of bad lines cannot flood the log).
    """

    def __init__(self, strict: bool = False, max_logged: int = 5) -> None:
        self.strict = strict
        self.max_logged = max_logged
        self.counts: Counter[str] = Counter()
        self.examples: dict[str, list[str]] = {}

    def skip(self, reason: str, detail: str, *, file: str | None = None,
             line: int | None = None) -> None:
        """Record one skipped record (or raise in strict mode).

        Args:
            reason: short stable key, e.g. ``"gps: wrong column count"``.
            detail: human-readable explanation of this occurrence.
            file: the file (or bag) holding the record.
            line: 1-based line number (or message index).
        """
        err = DataFormatError(f"{reason}: {detail}", file=file, line=line)
        if self.strict:
            raise err
        self.counts[reason] += 1
        ex = self.examples.setdefault(reason, [])
        if len(ex) < self.max_logged:
            ex.append(str(err))
            log.warning("skipped %s", err)

    def total(self) -> int:
        """Number of records skipped so far."""
        return int(sum(self.counts.values()))

    def as_dict(self) -> dict[str, int]:
        """Reason -> count, sorted by reason."""
        return {k: int(self.counts[k]) for k in sorted(self.counts)}


@dataclass(frozen=True, slots=True)
class SensorInfo:
    """What a data set holds for one sensor.

    Attributes:
        count: number of valid records.
        t0_ns: first stamp, ns.
        t1_ns: last stamp, ns.
    """

    count: int
    t0_ns: int
    t1_ns: int

    @property
    def rate_hz(self) -> float:
        """Mean rate, Hz (0 with fewer than two records)."""
        if self.count < 2 or self.t1_ns <= self.t0_ns:
            return 0.0
        return (self.count - 1) / ((self.t1_ns - self.t0_ns) * 1e-9)


#: The ``source`` of an :class:`Assumption` that was set in the configuration.
FROM_CONFIG = "config"
#: The ``source`` of an :class:`Assumption` that nobody set: gpsvwo's default.
FROM_DEFAULT = "default"


@dataclass(frozen=True)
class Assumption:
    """One calibration value a run relies on, and where it came from.

    Attributes:
        name: what it is, e.g. ``"GPS lever arm p_O_G"``.
        value: the value as plain data (a number, a string or a list of numbers).
        unit: its unit (``"m"``, ``"s"``, ``""``).
        source: the file it was read from (relative to the data set folder, or
            ``bag:topic``), :data:`FROM_CONFIG` or :data:`FROM_DEFAULT`.
        set_by: the configuration key that sets it, or None when there is none.
        note: what the value stands for, e.g. which car a default describes.
    """

    name: str
    value: Any
    unit: str
    source: str
    set_by: str | None = None
    note: str = ""

    @property
    def assumed(self) -> bool:
        """True when the value comes from the configuration or a default, not the data."""
        return self.source in (FROM_CONFIG, FROM_DEFAULT)

    def to_dict(self) -> dict[str, Any]:
        """The ``metrics.json`` entry: ``name``, ``value``, ``unit``, ``source``, ``set_by``,
        ``note``."""
        return {"name": self.name, "value": self.value, "unit": self.unit,
                "source": self.source, "set_by": self.set_by, "note": self.note}

    def format(self) -> str:
        """One line, e.g. ``GPS lever arm p_O_G = (-0.32, 0, 1.75) m (default ...)``."""
        v = self.value
        if isinstance(v, list | tuple):
            text = "(" + ", ".join(f"{x:.6g}" for x in v) + ")"
        elif isinstance(v, float):
            text = f"{v:.6g}"
        else:
            text = str(v)
        if self.unit:
            text += f" {self.unit}"
        note = f"{self.note}; " if self.note else ""
        if self.source == FROM_DEFAULT:
            how = (f"set {self.set_by} in a config" if self.set_by
                   else "gpsvwo has no setting for it")
            where = f"default: {note}{how}"
        elif self.source == FROM_CONFIG:
            where = f"{note}config {self.set_by}" if self.set_by else f"{note}config"
        else:
            where = f"{note}from {self.source}"
        return f"{self.name} = {text} ({where})"


class Dataset(abc.ABC):
    """One recorded (or simulated) sequence.

    Attributes:
        path: where it lives.
        name: short name (folder or bag stem).
        skips: the skip counter shared by every pass over the data.
        warnings: human-readable notes, e.g. a missing optional sensor.
        assumptions: where each calibration value came from (a file of the data set, the
            configuration or a default), as the reader found it.
    """

    def __init__(self, path: Path, *, strict: bool = False) -> None:
        self.path = Path(path)
        self.name = self.path.stem if self.path.is_file() else self.path.name
        self.skips = SkipLog(strict=strict)
        self.warnings: list[str] = []
        self.assumptions: list[Assumption] = []

    def warn(self, message: str) -> None:
        """Record and log a warning about the data set as a whole."""
        self.warnings.append(message)
        log.warning("%s: %s", self.name, message)

    @property
    @abc.abstractmethod
    def format_name(self) -> str:
        """Short description of the format, e.g. ``"kaist"`` or ``"ros1-bag"``."""

    @property
    @abc.abstractmethod
    def calibration(self) -> Calibration:
        """Sensor calibration found in (or implied by) the data set."""

    @abc.abstractmethod
    def sensors(self) -> list[str]:
        """Names (from :data:`SENSOR_NAMES`) of the sensors present, ground truth included."""

    @abc.abstractmethod
    def stream(self, sensors: Iterable[str] | None = None) -> Iterator[Measurement]:
        """Yield every valid measurement in time order (ties keep file order).

        Args:
            sensors: restrict to these sensor names (default: all present).
        """

    @abc.abstractmethod
    def ground_truth(self) -> Trajectory | None:
        """Ground-truth poses of O in the data set's native frame, or None."""

    def source_of(self, sensor: str) -> str | None:
        """Where ``sensor``'s records come from (a file of the folder, ``bag:topic``), for
        messages; None when unknown."""
        return None

    def duration_hint_s(self) -> float | None:
        """The recording's length, s, when it is known without reading the data (for a
        progress bar's total); None otherwise."""
        return None


def origin_of_E(dataset: Dataset, config: DatasetConfig) -> GeodeticPoint | None:
    """The origin of E, picked the same way by every part of gpsvwo (run, eval, groundtruth,
    bench): ``dataset.origin_lat_lon_alt`` when it is set, else the data set's first
    consumer-GPS fix; None without either."""
    from gpsvwo.geodesy import GeodeticPoint
    from gpsvwo.types import GpsFix, GpsSource

    o = config.origin_lat_lon_alt
    if o is not None:
        return GeodeticPoint(*o)
    for m in dataset.stream(sensors={"gps"}):
        if isinstance(m, GpsFix) and m.source is GpsSource.GPS:
            return GeodeticPoint(m.lat_deg, m.lon_deg, m.alt_m)
    return None
