"""Ground truth in E: a data set's poses (KAIST ``global_pose.csv`` is UTM) or a TUM file.

E is the East-North-Up frame whose origin is the data set's first GPS fix, unless the
configuration names another origin (docs/conventions.md). The estimators report ``T_E_O``
in that frame, so the ground truth is converted into it before any comparison.
"""

from __future__ import annotations

import os
from collections.abc import Iterable
from dataclasses import dataclass
from pathlib import Path

from gpsvwo.config import DatasetConfig
from gpsvwo.datasets.base import Dataset, SkipLog
from gpsvwo.errors import DatasetError
from gpsvwo.geodesy import GeodeticPoint, LocalFrame, utm_trajectory_to_enu
from gpsvwo.types import GpsFix, Trajectory

PathLike = str | os.PathLike[str]

__all__ = ["DATASET_SUFFIXES", "GROUND_TRUTH_FRAMES", "GroundTruthExport", "export_ground_truth",
           "first_gps_fix", "ground_truth_in_E", "load_reference"]

#: File suffixes that :func:`load_reference` hands to the data-set readers, not the TUM reader.
DATASET_SUFFIXES: frozenset[str] = frozenset({".bag", ".db3", ".mcap"})

#: What :func:`load_reference` accepts, for its error messages.
REFERENCE_KINDS = ("accepted: a TUM trajectory file (lines 'stamp x y z qx qy qz qw', in E) "
                   "or a data set with ground truth (a KAIST-format folder, a ROS1 .bag, a "
                   "ROS2 bag folder or .db3/.mcap file)")


def first_gps_fix(dataset: Dataset, sensor: str = "gps") -> GpsFix | None:
    """The first valid fix of ``sensor`` (``"gps"`` or ``"vrs_gps"``) in the stream, or None."""
    for m in dataset.stream(sensors={sensor}):
        if isinstance(m, GpsFix):
            return m
    return None


def _frame(origin: GeodeticPoint | LocalFrame | Iterable[float]) -> LocalFrame:
    if isinstance(origin, LocalFrame):
        return origin
    if isinstance(origin, GeodeticPoint):
        return LocalFrame(origin)
    vals = [float(v) for v in origin]
    if len(vals) != 3:
        raise DatasetError(f"origin must be (lat_deg, lon_deg, alt_m), got {vals}")
    return LocalFrame(GeodeticPoint(*vals))


def ground_truth_in_E(dataset: Dataset,
                      origin: GeodeticPoint | LocalFrame | Iterable[float] | None = None,
                      utm_zone: int = 52, *, utm_northern: bool = True,
                      gps_sensor: str = "gps") -> Trajectory:
    """The data set's ground truth ``T_E_O``.

    UTM ground truth (KAIST ``global_pose.csv``, parent ``"UTM"``) is converted with
    :func:`gpsvwo.geodesy.utm_trajectory_to_enu`; ground truth already in ``"E"`` is
    returned as it is.

    Args:
        dataset: an opened data set.
        origin: origin of E: a :class:`GeodeticPoint`, a :class:`LocalFrame` or
            ``(lat_deg, lon_deg, alt_m)``; None = the first fix of ``gps_sensor`` in
            ``dataset.stream``.
        utm_zone: UTM zone of the ground truth (KAIST: 52).
        utm_northern: hemisphere of the UTM grid.
        gps_sensor: which receiver's first fix defines E when ``origin`` is None.

    Returns:
        (N,) poses with parent ``"E"``.

    Raises:
        DatasetError: no ground truth, an unknown parent frame, or no GPS fix to anchor E
            (pass ``origin``).
    """
    gt = dataset.ground_truth()
    if gt is None or len(gt) == 0:
        raise DatasetError(f"{dataset.path}: the data set has no ground truth")
    if gt.parent == "E":
        return gt
    if not gt.parent.upper().startswith("UTM"):
        raise DatasetError(f"{dataset.path}: ground truth in frame {gt.parent!r}; expected "
                           "'UTM' or 'E'")
    if origin is None:
        fix = first_gps_fix(dataset, gps_sensor)
        if fix is None:
            raise DatasetError(
                f"{dataset.path}: no {gps_sensor} fix to anchor E (its origin is the first "
                "GPS fix); set dataset.origin_lat_lon_alt in the config")
        frame = LocalFrame(GeodeticPoint(fix.lat_deg, fix.lon_deg, fix.alt_m))
    else:
        frame = _frame(origin)
    return utm_trajectory_to_enu(gt, frame, zone=utm_zone, northern=utm_northern)


def load_reference(path: PathLike, *, config: DatasetConfig | None = None, strict: bool = False,
                   skips: SkipLog | None = None) -> tuple[Trajectory, str]:
    """Read a reference trajectory in E from a TUM file or from any data set.

    A folder, or a file ending in ``.bag``/``.db3``/``.mcap``, is opened with
    :func:`gpsvwo.datasets.open_dataset` and its ground truth converted to E
    (:func:`ground_truth_in_E`, with the zone, hemisphere and origin of ``config``). Any
    other file is read as TUM (:func:`gpsvwo.evaluation.trajectory_io.read_tum`), taken to be
    in E already.

    Args:
        path: TUM file or data-set path.
        config: a :class:`gpsvwo.config.DatasetConfig` (defaults when None).
        strict: stop at the first malformed record.
        skips: where to count skipped TUM lines (data sets count their own).

    Returns:
        ``(trajectory, description)``, the description saying where it came from.

    Raises:
        DatasetError: unreadable path, a file that is neither a data set nor a TUM
            trajectory (the message says what a reference may be), an empty TUM file, no
            ground truth, no GPS fix for E's origin.
    """
    cfg = config if config is not None else DatasetConfig()
    p = Path(path)
    if not p.exists():
        raise DatasetError(f"{p}: no such file or folder")
    if p.is_dir() or p.suffix.lower() in DATASET_SUFFIXES:
        from gpsvwo.datasets import open_dataset

        ds = open_dataset(p, cfg, strict=strict)
        gt = ground_truth_in_E(ds, cfg.origin_lat_lon_alt, cfg.utm_zone,
                               utm_northern=cfg.utm_northern)
        if skips is not None:
            for reason, n in ds.skips.as_dict().items():
                skips.counts[reason] += n
        return gt, f"{ds.name} ({ds.format_name} ground truth, in E)"
    from gpsvwo.errors import DataFormatError
    from gpsvwo.evaluation.trajectory_io import read_tum

    try:
        traj = read_tum(p, strict=strict, skips=skips)
    except DataFormatError:
        raise
    except DatasetError as e:
        raise DatasetError(f"{e}; {REFERENCE_KINDS}") from e
    if len(traj) == 0:
        raise DatasetError(f"{p}: holds no poses; {REFERENCE_KINDS}")
    return traj, f"{p.name} (TUM)"


#: The frames :func:`export_ground_truth` writes.
GROUND_TRUTH_FRAMES: tuple[str, ...] = ("E", "utm")


@dataclass(frozen=True, slots=True)
class GroundTruthExport:
    """What :func:`export_ground_truth` wrote.

    Attributes:
        path: the TUM file.
        dataset: the data set's name.
        frame: ``"E"`` or ``"utm"``.
        poses: number of poses written.
        t0_ns: first stamp, ns.
        t1_ns: last stamp, ns.
        origin_lat_lon_alt: E's origin (deg, deg, m) for frame E, else None.
        origin_source: where E's origin came from (``"the first GPS fix"`` or
            ``"dataset.origin_lat_lon_alt"``), or ``""`` for frame utm.
        at_stamps: with ``at``: how many stamps were asked for (the poses written are those
            inside the ground truth); None otherwise.
    """

    path: Path
    dataset: str
    frame: str
    poses: int
    t0_ns: int
    t1_ns: int
    origin_lat_lon_alt: tuple[float, float, float] | None
    origin_source: str
    at_stamps: int | None = None

    @property
    def duration_s(self) -> float:
        """Time span of the poses, s."""
        return (self.t1_ns - self.t0_ns) * 1e-9


def export_ground_truth(dataset: PathLike | Dataset, out: PathLike, *, frame: str = "E",
                        config: DatasetConfig | None = None, strict: bool = False,
                        at: PathLike | Trajectory | None = None,
                        max_gap_s: float | None = None) -> GroundTruthExport:
    """Write a data set's ground truth as a TUM file (``stamp x y z qx qy qz qw``).

    Frame ``"E"`` is the frame ``gpsvwo run`` writes its trajectory in and evaluates against:
    ENU at the data set's first GPS fix, or at ``config.origin_lat_lon_alt``; the poses are
    ``T_E_O`` (:func:`ground_truth_in_E` with the config's zone and hemisphere), so
    ``gpsvwo eval EST.tum --gt OUT`` gives the same ATE as ``--gt DATASET``, and so does
    ``evo_ape tum OUT EST.tum -a`` up to evo's nearest-stamp association. Frame ``"utm"``
    is the data set's own ground truth as it is, ``T_UTM_O`` (KAIST ``global_pose.csv``:
    easting, northing, altitude of the vehicle frame O).

    evo pairs each estimate pose with the ground-truth pose of the nearest stamp (within
    10 ms) and drops the others; with sparse ground truth (a 5 Hz one, say) that is most of
    the poses. ``at`` writes the ground truth interpolated at the stamps of a trajectory
    instead (:func:`gpsvwo.evaluation.metrics.associate`, as ``gpsvwo eval`` pairs them), so
    evo pairs every pose and gives ``gpsvwo eval``'s numbers.

    Args:
        dataset: a data-set path (anything :func:`gpsvwo.datasets.open_dataset` reads) or an
            opened data set.
        out: the TUM file to write (parent folders are created).
        frame: ``"E"`` or ``"utm"`` (case-insensitive).
        config: a :class:`gpsvwo.config.DatasetConfig` (defaults when None).
        strict: stop at the first malformed record.
        at: a trajectory (or its TUM file) whose stamps to write the ground truth at; stamps
            outside the ground truth or in a gap longer than ``max_gap_s`` are left out.
        max_gap_s: with ``at``, the largest ground-truth gap to interpolate across, s
            (None: :data:`gpsvwo.evaluation.metrics.DEFAULT_MAX_GAP_S`).

    Returns:
        what was written.

    Raises:
        DatasetError: the data set has no ground truth (a ROS bag), its ground truth is in
            no UTM frame while ``"utm"`` is asked for, no GPS fix anchors E, or ``out``
            cannot be written.
        ConfigError: an unknown ``frame``.
    """
    from gpsvwo.errors import ConfigError
    from gpsvwo.evaluation.trajectory_io import write_tum

    cfg = config if config is not None else DatasetConfig()
    key = str(frame).strip().lower()
    if key not in ("e", "utm"):
        raise ConfigError(f"frame must be one of {', '.join(GROUND_TRUTH_FRAMES)}, got "
                          f"{frame!r}")
    if isinstance(dataset, Dataset):
        ds = dataset
    else:
        from gpsvwo.datasets import open_dataset

        p = Path(dataset)
        if not p.exists():
            raise DatasetError(f"{p}: no such file or folder")
        ds = open_dataset(p, cfg, strict=strict)
    gt = ds.ground_truth()
    if gt is None or len(gt) == 0:
        raise DatasetError(f"{ds.path}: the data set has no ground truth ({ds.format_name}); "
                           "only a data set with ground-truth poses (a KAIST "
                           "global_pose.csv) can be exported")
    origin: tuple[float, float, float] | None = None
    origin_source = ""
    if key == "utm":
        if not gt.parent.upper().startswith("UTM"):
            raise DatasetError(f"{ds.path}: the ground truth is in frame {gt.parent!r}, not "
                               "UTM; write it in frame E")
        traj = gt
        hemi = "N" if cfg.utm_northern else "S"
        header = (f"T_UTM_O: ground truth of {ds.name} as the data set holds it: UTM zone "
                  f"{cfg.utm_zone}{hemi} (easting, northing, altitude) of the vehicle frame O")
    else:
        if cfg.origin_lat_lon_alt is not None:
            origin = tuple(float(v) for v in cfg.origin_lat_lon_alt)  # type: ignore[assignment]
            origin_source = "dataset.origin_lat_lon_alt"
        elif gt.parent != "E":
            fix = first_gps_fix(ds)
            if fix is None:
                raise DatasetError(
                    f"{ds.path}: no gps fix to anchor E (its origin is the first GPS fix); "
                    "set dataset.origin_lat_lon_alt in the config")
            origin = (fix.lat_deg, fix.lon_deg, fix.alt_m)
            origin_source = "the first GPS fix"
        traj = ground_truth_in_E(ds, origin, cfg.utm_zone, utm_northern=cfg.utm_northern)
        where = ("" if origin is None else
                 f" at lat {origin[0]:.9f} deg, lon {origin[1]:.9f} deg, alt {origin[2]:.3f} m"
                 f" ({origin_source})")
        header = (f"T_E_O: ground truth of {ds.name} in E, the East-North-Up frame of gpsvwo "
                  f"run{where}")
    at_stamps = None
    if at is not None:
        from gpsvwo.evaluation.metrics import DEFAULT_MAX_GAP_S, associate
        from gpsvwo.evaluation.trajectory_io import read_tum

        at_name = "the trajectory" if isinstance(at, Trajectory) else str(at)
        probe = at if isinstance(at, Trajectory) else read_tum(at, strict=strict)
        at_stamps = len(probe)
        gap = DEFAULT_MAX_GAP_S if max_gap_s is None else max_gap_s
        traj = associate(probe, traj, max_gap_s=gap).reference
        if len(traj) == 0:
            raise DatasetError(f"{ds.path}: none of the {at_stamps} stamps of {at_name} lies "
                               "inside the ground truth's time span")
        header += f"\ninterpolated at the stamps of {at_name}"
    header += "\nstamp[s] x[m] y[m] z[m] qx qy qz qw (Hamilton); written by gpsvwo groundtruth"
    try:
        path = write_tum(out, traj, header=header)
    except OSError as exc:
        raise DatasetError(f"cannot write {out}: {exc}") from exc
    return GroundTruthExport(path, str(ds.name), "utm" if key == "utm" else "E", len(traj),
                             int(traj.stamps_ns[0]), int(traj.stamps_ns[-1]), origin,
                             origin_source, at_stamps)
