"""Typed errors: every failure gpsvwo reports derives from :class:`GpsvwoError`.

Library code raises these and never exits the process; the CLI turns them into a one-line
message and exits with the error's :attr:`GpsvwoError.exit_code` (1, or 2 for a request
that cannot be run as given, like argparse's usage errors).
"""

from __future__ import annotations


class GpsvwoError(Exception):
    """Root of every error gpsvwo raises on purpose.

    Attributes:
        exit_code: the CLI's exit status for this error (1; a subclass may say otherwise).
    """

    exit_code: int = 1


class ConfigError(GpsvwoError):
    """A configuration value or key is invalid (names the key and the valid choices)."""


class ScenarioDurationError(ConfigError):
    """A simulated drive is too short for its scenario's defining events (e.g. the outages
    of ``outage``); the message names the scenario and the shortest drive that holds them.
    The CLI exits with 2."""

    exit_code = 2


class DatasetError(GpsvwoError):
    """A data set cannot be opened: wrong layout, missing mandatory file, unknown format."""


class DataFormatError(DatasetError):
    """One record of a data file is malformed.

    Carries the file and the 1-based line number (or message index for bags) so the
    message points at the bad input.
    """

    def __init__(self, message: str, *, file: str | None = None, line: int | None = None):
        self.file = file
        self.line = line
        self.reason = message
        where = ""
        if file is not None:
            where = f"{file}:{line}: " if line is not None else f"{file}: "
        super().__init__(f"{where}{message}")


class CalibrationError(DatasetError):
    """A calibration file is missing a key or holds an impossible value."""


class GeometryError(GpsvwoError):
    """A geometric quantity is invalid (not a rotation, zero-norm quaternion, ...)."""


class AlignmentError(GpsvwoError):
    """Trajectory alignment is impossible: too few points or degenerate geometry."""


class GeodesyError(GpsvwoError):
    """A geodetic coordinate is out of range or a projection is undefined."""


class NumericalError(GpsvwoError):
    """An estimator's numerics failed: non-PSD covariance, failed Cholesky, NaN state."""


class NotAvailableError(GpsvwoError):
    """A capability that is planned but not built yet."""
