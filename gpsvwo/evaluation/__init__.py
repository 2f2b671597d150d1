"""Trajectory evaluation: TUM/KITTI files, ATE and RPE metrics, ground truth in E, and plots.

The public names are loaded lazily (PEP 562), so ``import gpsvwo.evaluation`` costs nothing;
:mod:`gpsvwo.evaluation.plots` imports matplotlib only when a plot is drawn.

* :mod:`~gpsvwo.evaluation.trajectory_io`: :func:`read_tum`, :func:`write_tum`,
  :func:`read_kitti`, :func:`write_kitti`.
* :mod:`~gpsvwo.evaluation.metrics`: :func:`associate`, :func:`ate` (by the alignment rule of
  :func:`align_for_ate`), :func:`rpe_kitti`, :func:`rpe_delta`,
  :func:`distance_error_series`, :func:`gps_outages`.
* :mod:`~gpsvwo.evaluation.ground_truth`: :func:`ground_truth_in_E`, :func:`load_reference`,
  :func:`export_ground_truth`.
* :mod:`~gpsvwo.evaluation.plots`: :func:`plot_trajectories` (Fig. 5),
  :func:`plot_distance_error` (Fig. 6), :func:`plot_extrinsic_yaw` (Fig. 4),
  :func:`plot_ate`.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

from gpsvwo.lazy import lazy_dir, resolve_lazy

_EXPORTS: dict[str, str] = {
    # trajectory_io
    "format_stamp": "trajectory_io",
    "parse_stamp_ns": "trajectory_io",
    "read_tum": "trajectory_io",
    "write_tum": "trajectory_io",
    "read_kitti": "trajectory_io",
    "write_kitti": "trajectory_io",
    # metrics
    "DEFAULT_MAX_GAP_S": "metrics",
    "KITTI_LENGTHS_M": "metrics",
    "SE3_MIN_CONDITIONING": "metrics",
    "AlignmentChoice": "metrics",
    "Association": "metrics",
    "AteResult": "metrics",
    "ErrorSeries": "metrics",
    "ErrorStats": "metrics",
    "KittiRpeResult": "metrics",
    "RpeResult": "metrics",
    "associate": "metrics",
    "align_for_ate": "metrics",
    "ate": "metrics",
    "distance_error_series": "metrics",
    "gps_outages": "metrics",
    "parse_align_mode": "metrics",
    "rpe_delta": "metrics",
    "rpe_kitti": "metrics",
    # ground truth
    "GroundTruthExport": "ground_truth",
    "export_ground_truth": "ground_truth",
    "first_gps_fix": "ground_truth",
    "ground_truth_in_E": "ground_truth",
    "load_reference": "ground_truth",
    # plots
    "plot_ate": "plots",
    "plot_distance_error": "plots",
    "plot_extrinsic_yaw": "plots",
    "plot_trajectories": "plots",
}

__all__ = [
    "AlignmentChoice",
    "Association",
    "AteResult",
    "DEFAULT_MAX_GAP_S",
    "ErrorSeries",
    "ErrorStats",
    "GroundTruthExport",
    "KITTI_LENGTHS_M",
    "KittiRpeResult",
    "RpeResult",
    "SE3_MIN_CONDITIONING",
    "align_for_ate",
    "associate",
    "ate",
    "distance_error_series",
    "export_ground_truth",
    "first_gps_fix",
    "format_stamp",
    "gps_outages",
    "ground_truth_in_E",
    "load_reference",
    "parse_align_mode",
    "parse_stamp_ns",
    "plot_ate",
    "plot_distance_error",
    "plot_extrinsic_yaw",
    "plot_trajectories",
    "read_kitti",
    "read_tum",
    "rpe_delta",
    "rpe_kitti",
    "write_kitti",
    "write_tum",
]

if TYPE_CHECKING:  # pragma: no cover
    from gpsvwo.evaluation.ground_truth import (
        GroundTruthExport,
        export_ground_truth,
        first_gps_fix,
        ground_truth_in_E,
        load_reference,
    )
    from gpsvwo.evaluation.metrics import (
        DEFAULT_MAX_GAP_S,
        KITTI_LENGTHS_M,
        SE3_MIN_CONDITIONING,
        AlignmentChoice,
        Association,
        AteResult,
        ErrorSeries,
        ErrorStats,
        KittiRpeResult,
        RpeResult,
        align_for_ate,
        associate,
        ate,
        distance_error_series,
        gps_outages,
        parse_align_mode,
        rpe_delta,
        rpe_kitti,
    )
    from gpsvwo.evaluation.plots import (
        plot_ate,
        plot_distance_error,
        plot_extrinsic_yaw,
        plot_trajectories,
    )
    from gpsvwo.evaluation.trajectory_io import (
        format_stamp,
        parse_stamp_ns,
        read_kitti,
        read_tum,
        write_kitti,
        write_tum,
    )


def __getattr__(name: str) -> Any:
    return resolve_lazy("gpsvwo.evaluation", _EXPORTS, name, globals(), "gpsvwo.evaluation.")


def __dir__() -> list[str]:
    return lazy_dir(globals(), _EXPORTS)
