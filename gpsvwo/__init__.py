"""gpsvwo: GPS-aided visual-wheel odometry (an MSCKF and a GTSAM smoother, one front-end).

The public API is importable from here::

    import gpsvwo

    cfg = gpsvwo.load_config({"backend": "smoother"})
    result = gpsvwo.Estimator(cfg).run(gpsvwo.open_dataset("drive"))

Importing this package is cheap: the names below are resolved on first use (module
``__getattr__``), so ``import gpsvwo`` pulls in neither numpy nor the pipeline nor gtsam
nor OpenCV. docs/api.md lists every name with its documentation.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

from gpsvwo.lazy import lazy_dir, resolve_lazy

__version__ = "0.1.0"

#: public name -> the module that defines it (imported on first access)
_LAZY: dict[str, str] = {
    # configuration
    "Config": "gpsvwo.run_config",
    "RunConfig": "gpsvwo.run_config",
    "TrackerKind": "gpsvwo.run_config",
    "load_config": "gpsvwo.run_config",
    "to_dict": "gpsvwo.config",
    # estimation
    "Estimator": "gpsvwo.pipeline",
    "Result": "gpsvwo.pipeline",
    "ExtrinsicHistory": "gpsvwo.pipeline",
    "ReorderBuffer": "gpsvwo.pipeline",
    "read_result": "gpsvwo.pipeline",
    "Estimate": "gpsvwo.types",
    "EstimateStatus": "gpsvwo.types",
    # data
    "open_dataset": "gpsvwo.datasets",
    "Dataset": "gpsvwo.datasets",
    "sample_dataset_path": "gpsvwo.data",
    "Calibration": "gpsvwo.types",
    "CameraCalibration": "gpsvwo.types",
    "EncoderCalibration": "gpsvwo.types",
    "Measurement": "gpsvwo.types",
    "WheelTicks": "gpsvwo.types",
    "WheelTwist": "gpsvwo.types",
    "WheelAngles": "gpsvwo.types",
    "Image": "gpsvwo.types",
    "ImageEncoding": "gpsvwo.types",
    "GpsFix": "gpsvwo.types",
    "GpsSource": "gpsvwo.types",
    "Trajectory": "gpsvwo.types",
    # errors
    "GpsvwoError": "gpsvwo.errors",
    "ConfigError": "gpsvwo.errors",
    "DatasetError": "gpsvwo.errors",
    "DataFormatError": "gpsvwo.errors",
    "NumericalError": "gpsvwo.errors",
}

__all__ = [
    "__version__", "Calibration", "CameraCalibration", "Config", "ConfigError", "DataFormatError",
    "Dataset", "DatasetError", "EncoderCalibration", "Estimate", "EstimateStatus", "Estimator",
    "ExtrinsicHistory", "GpsFix", "GpsSource", "GpsvwoError", "Image", "ImageEncoding",
    "Measurement", "NumericalError", "ReorderBuffer", "Result", "RunConfig", "TrackerKind",
    "Trajectory", "WheelAngles", "WheelTicks", "WheelTwist", "load_config", "open_dataset",
    "read_result", "sample_dataset_path", "to_dict",
]

if TYPE_CHECKING:  # what type checkers and IDEs see; nothing is imported at run time
    from gpsvwo.config import to_dict
    from gpsvwo.data import sample_dataset_path
    from gpsvwo.datasets import Dataset, open_dataset
    from gpsvwo.errors import (
        ConfigError,
        DataFormatError,
        DatasetError,
        GpsvwoError,
        NumericalError,
    )
    from gpsvwo.pipeline import Estimator, ExtrinsicHistory, ReorderBuffer, Result, read_result
    from gpsvwo.run_config import Config, RunConfig, TrackerKind, load_config
    from gpsvwo.types import (
        Calibration,
        CameraCalibration,
        EncoderCalibration,
        Estimate,
        EstimateStatus,
        GpsFix,
        GpsSource,
        Image,
        ImageEncoding,
        Measurement,
        Trajectory,
        WheelAngles,
        WheelTicks,
        WheelTwist,
    )


def __getattr__(name: str) -> Any:
    return resolve_lazy("gpsvwo", _LAZY, name, globals())


def __dir__() -> list[str]:
    return lazy_dir(globals(), _LAZY)
