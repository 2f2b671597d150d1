"""Write one simulated drive as a complete KAIST-format folder with exact ground truth.

:func:`simulate` builds the drive, the city and the sensors from a
:class:`~gpsvwo.simulation.config.SimulationConfig` and writes, with
:class:`gpsvwo.datasets.kaist_writer.KaistWriter`::

    OUT/global_pose.csv                   T_UTM_O at the encoder rate (UTM zone 52 north)
    OUT/sensor_data/encoder.csv           cumulative rear-wheel ticks, 100 Hz
    OUT/sensor_data/gps.csv               consumer GPS, 5 Hz (NavSatFix layout)
    OUT/sensor_data/vrs_gps.csv           RTK/VRS fixes, 18 columns
    OUT/sensor_data/data_stamp.csv        merged index;  stereo_stamp.csv with images
    OUT/image/stereo_left/<ns>.png        Bayer BGGR images (images=True only)
    OUT/calibration/{EncoderParameter.txt, Vehicle2Stereo.txt, left.yaml}
    OUT/simulation/truth.yaml             origin, R_E_V/p_E_V, true calibration, GPS model...
    OUT/simulation/landmarks.csv          id,x,y,z of every landmark in E
    OUT/simulation/features.csv           t_ns,landmark_id,u_px,v_px per camera frame
    OUT/simulation/camera_stamps.csv      ns of every camera frame (with or without images)
    OUT/simulation/ground_truth.csv       exact pose and body twist of O in E, encoder rate

Every random choice comes from ``np.random.SeedSequence(config.seed)`` spawned into one
child per component (trajectory, world, encoders, GPS, VRS, camera), so the output is a
function of the configuration alone, and the images do not change the other files.
"""

from __future__ import annotations

import math
import os
import secrets
import shutil
import time
from collections.abc import Callable
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
from numpy.typing import NDArray

from gpsvwo.errors import GpsvwoError
from gpsvwo.simulation.config import SimulationConfig
from gpsvwo.simulation.scene import Scene
from gpsvwo.simulation.trajectory import DriveTrajectory
from gpsvwo.types import FloatArray

if TYPE_CHECKING:
    from gpsvwo.simulation.sensors import EncoderData, GpsData, VrsData

__all__ = ["OutputExistsError", "SimulationReport", "Simulation", "build_simulation",
           "drive_duration_s", "simulate", "camera_stamps_ns", "T_UTM_O_from_E", "SIDE_DIR"]

#: Folder of the side files (ground truth and feature-level camera) inside a drive.
SIDE_DIR = "simulation"
#: Phases of the first stamps after the start, ns (sensors are not synchronized).
_CAMERA_PHASE_NS = 3_000_000
_GPS_PHASE_NS = 7_000_000
_VRS_PHASE_NS = 11_000_000
#: What simulate() writes at the top of a drive folder (removed again with force=True).
_OUTPUTS = ("global_pose.csv", "sensor_data", "image", "calibration", SIDE_DIR)

Progress = Callable[[str, int, int], None]


class OutputExistsError(GpsvwoError):
    """The output folder is not empty and overwriting was not asked for."""


@dataclass(frozen=True)
class SimulationReport:
    """What one call of :func:`simulate` produced.

    Attributes:
        out: the drive folder.
        scenario: preset name.
        seed: the seed.
        length_m: horizontal distance driven by O, m.
        duration_s: duration, s.
        counts: records per file (``encoder``, ``gps``, ``vrs_gps``, ``ground_truth``,
            ``camera_frames``, ``images``, ``features``, ``landmarks``, ``quads``).
        gps_model: ``white`` or ``kaist``.
        gps_ate_m: SE(3)-aligned RMSE of the GPS fixes against the true vehicle positions, m.
        vrs_ate_m: the same for the VRS fixes against the true antenna positions (their
            noise level; NaN without VRS), m.
        outages: GPS outage windows ``(start_s, duration_s)`` from the start of the drive.
        missed_outages: requested outage durations that did not fit, s.
        features_per_frame: mean number of observed landmarks per camera frame.
        images: whether images were rendered.
        wall_time_s: time taken, s.
        timings_s: time per stage, s.
    """

    out: Path
    scenario: str
    seed: int
    length_m: float
    duration_s: float
    counts: dict[str, int]
    gps_model: str
    gps_ate_m: float
    vrs_ate_m: float
    outages: list[tuple[float, float]]
    missed_outages: list[float]
    features_per_frame: float
    images: bool
    wall_time_s: float
    timings_s: dict[str, float] = field(default_factory=dict)

    def format_text(self) -> str:
        """A short human-readable summary."""
        c = self.counts
        lines = [
            f"simulated {self.scenario} (seed {self.seed}) -> {self.out}",
            f"  drive      {self.length_m / 1000.0:.3f} km in {self.duration_s:.1f} s",
            f"  encoder    {c.get('encoder', 0)} readings",
            f"  gps        {c.get('gps', 0)} fixes ({self.gps_model}), ATE {self.gps_ate_m:.2f} m",
            f"  vrs_gps    {c.get('vrs_gps', 0)} fixes, ATE {self.vrs_ate_m:.3f} m (antenna)",
            f"  camera     {c.get('camera_frames', 0)} frames, {c.get('images', 0)} images, "
            f"{c.get('features', 0)} features ({self.features_per_frame:.0f} per frame)",
            f"  world      {c.get('landmarks', 0)} landmarks on {c.get('quads', 0)} quads",
        ]
        if self.outages:
            w = ", ".join(f"{d:.0f} s at {a:.0f} s" for a, d in self.outages)
            lines.append(f"  outages    {w}")
        if self.missed_outages:
            lines.append("  warning    outages that did not fit: "
                         + ", ".join(f"{d:.0f} s" for d in self.missed_outages))
        lines.append(f"  wall time  {self.wall_time_s:.1f} s")
        return "\n".join(lines)


@dataclass(eq=False)
class Simulation:
    """The simulated world before anything is written: drive, scene and sensor models.

    Attributes:
        config: the configuration.
        trajectory: the exact drive.
        scene: the city.
        generators: ``{"wheel", "gps", "vrs", "camera"}`` -> the components' generators.
    """

    config: SimulationConfig
    trajectory: DriveTrajectory
    scene: Scene
    generators: dict[str, np.random.Generator]


def _build_trajectory(config: SimulationConfig,
                      s_traj: np.random.SeedSequence) -> DriveTrajectory:
    from gpsvwo.simulation.trajectory import build_trajectory

    w = config.wheel
    return build_trajectory(config.trajectory, np.random.default_rng(s_traj),
                            road_half_width_m=config.world.road_half_width_m,
                            wheel_radius_m=0.25 * (w.left_diameter_m + w.right_diameter_m),
                            wheel_track_m=w.wheelbase_m)


def drive_duration_s(config: SimulationConfig) -> float:
    """How long the drive of ``config`` lasts, s (``trajectory.duration_s``, or the duration
    of its ``length_km``: the route alone is built, in milliseconds)."""
    if config.trajectory.duration_s is not None:
        return float(config.trajectory.duration_s)
    s_traj = np.random.SeedSequence(config.seed).spawn(6)[0]
    return float(_build_trajectory(config, s_traj).duration_s)


def build_simulation(config: SimulationConfig) -> Simulation:
    """Build the drive and the city of ``config`` (deterministic in ``config.seed``)."""
    from gpsvwo.simulation.world import build_world

    ss = np.random.SeedSequence(config.seed)
    s_traj, s_world, s_wheel, s_gps, s_vrs, s_cam = ss.spawn(6)
    traj = _build_trajectory(config, s_traj)
    world_seed = int(s_world.generate_state(1, dtype=np.uint32)[0])
    scene = build_world(traj, config.world, world_seed)
    gens = {"wheel": np.random.default_rng(s_wheel), "gps": np.random.default_rng(s_gps),
            "vrs": np.random.default_rng(s_vrs), "camera": np.random.default_rng(s_cam)}
    return Simulation(config, traj, scene, gens)


def camera_stamps_ns(config: SimulationConfig, duration_s: float) -> NDArray[np.int64]:
    """(N,) camera stamps relative to the start of the drive, ns."""
    from gpsvwo.simulation.sensors import sensor_stamps_ns

    return sensor_stamps_ns(config.camera.rate_hz, duration_s, _CAMERA_PHASE_NS)


def T_UTM_O_from_E(R_E_O: FloatArray, p_E_O: FloatArray, origin_lat_lon_alt:
                   tuple[float, float, float], zone: int) -> FloatArray:
    """Vehicle poses in E -> ``T_UTM_O`` rows of ``global_pose.csv``.

    The exact inverse of :func:`gpsvwo.geodesy.utm_trajectory_to_enu`: positions go through
    geodetic coordinates point by point (``p_E -> (lat, lon, h) -> (easting, northing), h``)
    and ``R_UTM_O = Rz(gamma(p)) · R_E_ENU(p)^T · R_E_O`` (gamma: meridian convergence), by
    :func:`gpsvwo.geodesy.enu_poses_to_utm`.

    Args:
        R_E_O: (N, 3, 3) rotations.
        p_E_O: (N, 3) positions in E, m.
        origin_lat_lon_alt: origin of E (deg, deg, m).
        zone: UTM zone (northern hemisphere).

    Returns:
        (N, 3, 4) ``[R_UTM_O | p_UTM_O]`` (easting, northing, ellipsoidal height), m.
    """
    from gpsvwo.geodesy import GeodeticPoint, LocalFrame, enu_poses_to_utm

    frame = LocalFrame(GeodeticPoint(*origin_lat_lon_alt))
    R_U_O, p_U_O = enu_poses_to_utm(R_E_O, p_E_O, frame, zone)
    out = np.zeros((p_E_O.shape[0], 3, 4))
    out[:, :, :3] = R_U_O
    out[:, :, 3] = p_U_O
    return out


def _check_out(out: Path, force: bool) -> None:
    """Refuse a file, or a non-empty folder without ``force`` (nothing is removed yet)."""
    if out.exists() and not out.is_dir():
        raise OutputExistsError(f"{out} exists and is not a folder")
    if out.is_dir() and any(out.iterdir()) and not force:
        raise OutputExistsError(
            f"{out} is not empty; refusing to overwrite it (use --force, or choose another "
            "folder)")


def _remove(p: Path) -> None:
    if p.is_dir() and not p.is_symlink():
        shutil.rmtree(p)
    elif p.exists() or p.is_symlink():
        p.unlink()


def _publish(work: Path, out: Path) -> None:
    """Move the finished drive from ``work`` to ``out``.

    An absent or empty ``out`` is replaced by one rename (atomic). Over a non-empty ``out``
    (``force``) the marker goes into ``out`` first, the entries an earlier simulation wrote
    are removed, the new ones renamed in, and the marker removed last: an interruption in
    between leaves a folder the readers refuse as an incomplete simulation.
    """
    from gpsvwo.datasets.kaist_layout import INCOMPLETE_SIMULATION_MARKER

    (work / INCOMPLETE_SIMULATION_MARKER).unlink()
    if not out.exists() or not any(out.iterdir()):
        try:
            os.replace(work, out)
            return
        except OSError:
            if out.exists() and not out.is_dir():
                raise
    marker = out / INCOMPLETE_SIMULATION_MARKER
    marker.write_text(_MARKER_TEXT, encoding="utf-8")
    for name in _OUTPUTS:
        _remove(out / name)
    for entry in sorted(work.iterdir()):
        _remove(out / entry.name)
        os.replace(entry, out / entry.name)
    work.rmdir()
    marker.unlink()


_MARKER_TEXT = ("gpsvwo simulate is writing this folder, or was interrupted while writing it;\n"
                "the readers refuse a folder holding this file. Simulate again (--force).\n")


def _quat_wxyz(R: FloatArray) -> FloatArray:
    from scipy.spatial.transform import Rotation

    q = Rotation.from_matrix(R).as_quat()[:, [3, 0, 1, 2]]
    q *= np.where(q[:, :1] < 0.0, -1.0, 1.0)
    return np.asarray(q, dtype=np.float64)


def _write_csv_rows(path: Path, fmt: str, cols: list[Any], chunk: int = 50_000) -> None:
    """Write rows ``fmt % (cols[0][i], cols[1][i], ...)`` quickly (formatting in C)."""
    n = len(cols[0])
    with open(path, "w", encoding="utf-8", newline="\n") as fh:
        for a in range(0, n, chunk):
            b = min(n, a + chunk)
            vals = [c[a:b].tolist() if hasattr(c, "tolist") else list(c[a:b]) for c in cols]
            flat = [v for row in zip(*vals, strict=True) for v in row]
            fh.write((fmt * (b - a)) % tuple(flat))


def simulate(config: SimulationConfig, out: str | Path, *, images: bool,
             force: bool = False, progress: Progress | None = None) -> SimulationReport:
    """Simulate one drive and write it as a KAIST-format folder (see the module docstring).

    The drive is written into a hidden folder beside ``out`` (``.NAME.incomplete-*``,
    holding the marker :data:`gpsvwo.datasets.kaist_layout.INCOMPLETE_SIMULATION_MARKER`) and
    moved to ``out`` once complete, so an interrupted simulation never leaves a half-written
    ``out``: on an exception or Ctrl-C the hidden folder is removed; a killed process
    leaves it (marked, refused by the readers) and ``out`` untouched.

    Args:
        config: the drive, world and sensors (``config.seed`` fixes every random choice).
        out: the output folder (created).
        images: render ``image/stereo_left/<ns>.png`` with
            :func:`gpsvwo.simulation.render.render_frames` (slow); the feature side file is
            written either way.
        force: overwrite a non-empty folder (only the entries simulate writes are replaced,
            once the new drive is complete).
        progress: called as ``progress(stage, done, total)`` while working; stages are
            ``build``, ``sensors``, ``camera``, ``images`` and ``write``.

    Returns:
        counts, figures and timings of the drive.

    Raises:
        OutputExistsError: ``out`` is not empty and ``force`` is False.
        ScenarioDurationError: the drive is too short for its scenario's outages.
        ConfigError: the drive cannot be built from ``config``.
    """
    from gpsvwo.datasets.kaist_layout import INCOMPLETE_SIMULATION_MARKER
    from gpsvwo.simulation.scenarios import check_scenario_duration

    t_start = time.perf_counter()
    out = Path(out)
    check_scenario_duration(config)  # before anything is written or removed
    _check_out(out, force)
    out.parent.mkdir(parents=True, exist_ok=True)
    # mkdir (not mkdtemp, whose 0700 the published folder would keep): the umask applies
    work = out.parent / f".{out.name}.incomplete-{os.getpid()}-{secrets.token_hex(4)}"
    work.mkdir()
    try:
        (work / INCOMPLETE_SIMULATION_MARKER).write_text(_MARKER_TEXT, encoding="utf-8")
        report = _simulate_into(config, work, images=images, progress=progress)
        _publish(work, out)
    except BaseException:
        shutil.rmtree(work, ignore_errors=True)
        raise
    return replace(report, out=out, wall_time_s=time.perf_counter() - t_start)


class _Stages:
    """Progress ticks and wall-time laps of the stages of one simulation."""

    def __init__(self, progress: Progress | None) -> None:
        self.progress = progress
        self.timings: dict[str, float] = {}
        self._t0 = time.perf_counter()

    def tick(self, stage: str, done: int, total: int) -> None:
        """Report ``done`` of ``total`` steps of ``stage``."""
        if self.progress is not None:
            self.progress(stage, done, total)

    def lap(self, stage: str) -> None:
        """Add the time since the previous lap to ``stage``."""
        t1 = time.perf_counter()
        self.timings[stage] = self.timings.get(stage, 0.0) + (t1 - self._t0)
        self._t0 = t1


def _simulate_into(config: SimulationConfig, out: Path, *, images: bool,
                   progress: Progress | None) -> SimulationReport:
    """The body of :func:`simulate`: write the drive into the (new, empty) folder ``out``."""
    from gpsvwo import __version__

    t_start = time.perf_counter()
    stages = _Stages(progress)
    stages.tick("build", 0, 1)
    sim = build_simulation(config)
    traj = sim.trajectory
    duration = traj.duration_s
    stages.tick("build", 1, 1)
    stages.lap("build")

    enc, gps, vrs = _simulate_sensors(sim, config, duration, stages.tick)
    stages.lap("sensors")

    cam_rel = (camera_stamps_ns(config, duration) if config.camera.enabled
               else np.zeros(0, np.int64))
    R_cam, p_cam = traj.pose(cam_rel * 1e-9) if cam_rel.size else (np.zeros((0, 3, 3)),
                                                                    np.zeros((0, 3)))
    t_abs0 = int(config.start_time_ns)
    side = out / SIDE_DIR
    side.mkdir(parents=True, exist_ok=True)
    n_features = (_write_features(side, sim, config, cam_rel, R_cam, p_cam, stages.tick)
                  if cam_rel.size else 0)
    stages.lap("camera")

    n_images = 0
    if (images or config.camera.images) and cam_rel.size:
        n_images = _render_images(out, sim.scene, config, cam_rel, R_cam, p_cam, stages.tick)
    stages.lap("images")

    stages.tick("write", 0, 1)
    t_enc = enc.stamps_ns * 1e-9
    R_gt, p_gt = traj.pose(t_enc)
    _write_kaist_folder(out, config, enc, gps, vrs, R_gt, p_gt, cam_rel[:n_images])
    _write_side_files(side, sim.scene, traj, enc.stamps_ns + t_abs0, t_enc, R_gt, p_gt)
    gps_ate, vrs_ate = _sensor_ates(config, traj, gps, vrs)
    counts = {"encoder": int(enc.stamps_ns.size), "ground_truth": int(enc.stamps_ns.size),
              "gps": int(gps.stamps_ns.size),
              "vrs_gps": int(vrs.stamps_ns.size) if vrs is not None else 0,
              "camera_frames": int(cam_rel.size), "images": n_images,
              "features": n_features, "landmarks": int(sim.scene.landmark_ids.size),
              "quads": len(sim.scene.quads)}
    truth = _truth_dict(sim, enc, gps, vrs, gps_ate, vrs_ate, counts, __version__, R_gt[0],
                        p_gt[0])
    import yaml

    with open(side / "truth.yaml", "w", encoding="utf-8") as fh:
        yaml.safe_dump(truth, fh, sort_keys=False, default_flow_style=None, width=100)
    stages.tick("write", 1, 1)
    stages.lap("write")
    return SimulationReport(
        out=out, scenario=config.scenario, seed=config.seed, length_m=traj.length_m,
        duration_s=duration, counts=counts, gps_model=config.gps.model.value,
        gps_ate_m=float(gps_ate), vrs_ate_m=float(vrs_ate), outages=list(gps.outages),
        missed_outages=list(gps.missed_outages),
        features_per_frame=n_features / max(int(cam_rel.size), 1), images=n_images > 0,
        wall_time_s=time.perf_counter() - t_start, timings_s=stages.timings)


def _simulate_sensors(sim: Simulation, config: SimulationConfig, duration: float,
                      tick: Progress) -> tuple[EncoderData, GpsData, VrsData | None]:
    """Encoders, consumer GPS and VRS (None when disabled) along the drive."""
    from gpsvwo.simulation import sensors as sn

    traj = sim.trajectory
    tick("sensors", 0, 3)
    enc = sn.simulate_encoders(traj, config.wheel, duration, sim.generators["wheel"])
    tick("sensors", 1, 3)
    gps = sn.simulate_gps(traj, config.gps, duration, sim.generators["gps"],
                          phase_ns=_GPS_PHASE_NS)
    tick("sensors", 2, 3)
    vrs = (sn.simulate_vrs(traj, config.gps.vrs, config.gps.lever_arm_m, duration,
                           gps.outages, sim.generators["vrs"], phase_ns=_VRS_PHASE_NS)
           if config.gps.vrs.enabled else None)
    tick("sensors", 3, 3)
    return enc, gps, vrs


def _write_features(side: Path, sim: Simulation, config: SimulationConfig,
                    cam_rel: NDArray[np.int64], R_cam: FloatArray, p_cam: FloatArray,
                    tick: Progress) -> int:
    """The feature-level camera: project the landmarks into every frame, add pixel noise and
    write ``features.csv`` (unless disabled) and ``camera_stamps.csv``; the feature count."""
    from gpsvwo.simulation import sensors as sn

    scene, cam_cfg, cam = sim.scene, config.camera, sn.KAIST_CAMERA
    t_abs0 = int(config.start_time_ns)
    n_features = 0
    projector = sn.FeatureProjector(scene, sn.KAIST_CAMERA, sn.KAIST_R_O_C, sn.KAIST_P_O_C,
                                    max_range_m=cam_cfg.max_range_m,
                                    min_range_m=cam_cfg.min_range_m)
    observed = sn.observe_frames(projector, R_cam, p_cam, jobs=cam_cfg.jobs,
                                 progress=lambda d: tick("camera", d, cam_rel.size))
    rng_cam = sim.generators["camera"]
    feat_path = side / "features.csv"
    fh = open(feat_path, "w", encoding="utf-8", newline="\n") if cam_cfg.write_features \
        else None
    try:
        for k, (idx, uv) in enumerate(observed):
            noisy = uv + rng_cam.standard_normal(uv.shape) * cam_cfg.pixel_noise_px \
                if cam_cfg.pixel_noise_px > 0 else uv
            keep = ((noisy[:, 0] >= 0) & (noisy[:, 0] <= cam.width - 1)
                    & (noisy[:, 1] >= 0) & (noisy[:, 1] <= cam.height - 1))
            ids = scene.landmark_ids[idx[keep]]
            nz = noisy[keep]
            n_features += int(ids.size)
            if fh is not None and ids.size:
                stamp = t_abs0 + int(cam_rel[k])
                flat = np.empty((ids.size, 3), dtype=object)
                flat[:, 0] = ids.tolist()
                flat[:, 1] = nz[:, 0].tolist()
                flat[:, 2] = nz[:, 1].tolist()
                fh.write((f"{stamp},%d,%.6f,%.6f\n" * ids.size) % tuple(flat.ravel()))
    finally:
        if fh is not None:
            fh.close()
    (side / "camera_stamps.csv").write_text(
        "".join(f"{t_abs0 + int(s)}\n" for s in cam_rel), encoding="utf-8")
    return n_features


def _render_images(out: Path, scene: Scene, config: SimulationConfig,
                   cam_rel: NDArray[np.int64], R_cam: FloatArray, p_cam: FloatArray,
                   tick: Progress) -> int:
    """Render the Bayer PNG of every camera frame into the drive; the number of images."""
    from gpsvwo.datasets.kaist_layout import STEREO_LEFT_DIR
    from gpsvwo.simulation import sensors as sn
    from gpsvwo.simulation.render import render_frames

    t_abs0 = int(config.start_time_ns)
    T = np.zeros((cam_rel.size, 4, 4))
    T[:, :3, :3] = R_cam
    T[:, :3, 3] = p_cam
    T[:, 3, 3] = 1.0
    frames = [(t_abs0 + int(s), T[k]) for k, s in enumerate(cam_rel)]
    render_frames(scene, sn.KAIST_CAMERA, sn.KAIST_R_O_C, sn.KAIST_P_O_C, frames,
                  out / STEREO_LEFT_DIR, jobs=config.camera.jobs,
                  progress=lambda d: tick("images", d, len(frames)))
    return len(frames)


def _write_kaist_folder(out: Path, config: SimulationConfig, enc: EncoderData, gps: GpsData,
                        vrs: VrsData | None, R_gt: FloatArray, p_gt: FloatArray,
                        image_stamps: NDArray[np.int64]) -> None:
    """The KAIST files of the drive: calibration, sensors, ground truth and the indexes
    (``image_stamps``: the stamps, relative to the start, of the rendered images)."""
    from gpsvwo.datasets.kaist_writer import KaistWriter
    from gpsvwo.geodesy import GeodeticPoint, LocalFrame, geodetic_to_utm
    from gpsvwo.simulation import sensors as sn

    t_abs0 = int(config.start_time_ns)
    origin = config.origin_lat_lon_alt
    frame = LocalFrame(GeodeticPoint(*origin))
    zone = config.utm_zone
    T_U = T_UTM_O_from_E(R_gt, p_gt, origin, zone)
    with KaistWriter(out) as w:
        w.write_calibration(encoder=enc.written_calibration, camera=sn.KAIST_CAMERA,
                            R_O_C=sn.KAIST_R_O_C, p_O_C=sn.KAIST_P_O_C)
        for s, left, right in zip(enc.stamps_ns.tolist(), enc.left_ticks.tolist(),
                                  enc.right_ticks.tolist(), strict=True):
            w.add_encoder(t_abs0 + s, left, right)
        for k, s in enumerate(enc.stamps_ns.tolist()):
            w.add_pose(t_abs0 + s, T_U[k])
        if gps.stamps_ns.size:
            lat, lon, alt = frame.to_geodetic(gps.p_E_G)
            for k, s in enumerate(gps.stamps_ns.tolist()):
                w.add_gps(t_abs0 + s, float(lat[k]), float(lon[k]), float(alt[k]),
                          gps.cov_enu[k])
        if vrs is not None and vrs.stamps_ns.size:
            vlat, vlon, valt = frame.to_geodetic(vrs.p_E_G)
            ve, vn = geodetic_to_utm(vlat, vlon, zone=zone)
            geoid = config.gps.vrs.geoid_height_m
            for k, s in enumerate(vrs.stamps_ns.tolist()):
                w.add_vrs_gps(t_abs0 + s, float(vlat[k]), float(vlon[k]), float(valt[k]),
                              float(vrs.sigma_enu[1]), float(vrs.sigma_enu[0]),
                              float(vrs.sigma_enu[2]), fix_state=4, utm_x=float(ve[k]),
                              utm_y=float(vn[k]), n_satellites=int(vrs.n_satellites[k]),
                              horizontal_precision=float(vrs.hdop[k]),
                              speed_knot=float(vrs.speed_mps[k]) / 0.514444,
                              gnvtg_mode="D", altitude_orthometric=float(valt[k]) - geoid)
        for s in image_stamps:
            w.register_image(t_abs0 + int(s))


def _write_side_files(side: Path, scene: Scene, traj: DriveTrajectory,
                      stamps_ns: NDArray[np.int64], t_enc: NDArray[np.floating[Any]],
                      R_gt: FloatArray, p_gt: FloatArray) -> None:
    """``landmarks.csv`` and ``ground_truth.csv``: the pose and body twist of O at
    ``stamps_ns`` (``t_enc`` s after the start)."""
    _write_csv_rows(side / "landmarks.csv", "%d,%.17g,%.17g,%.17g\n",
                    [scene.landmark_ids, scene.landmarks_W[:, 0], scene.landmarks_W[:, 1],
                     scene.landmarks_W[:, 2]])
    v_O, w_O = traj.twist(t_enc)
    q = _quat_wxyz(R_gt)
    cols: list[Any] = [stamps_ns]
    cols += [p_gt[:, i] for i in range(3)] + [q[:, i] for i in range(4)]
    cols += [v_O[:, i] for i in range(3)] + [w_O[:, i] for i in range(3)]
    _write_csv_rows(side / "ground_truth.csv", "%d" + ",%.17g" * 13 + "\n", cols)


def _sensor_ates(config: SimulationConfig, traj: DriveTrajectory, gps: GpsData,
                 vrs: VrsData | None) -> tuple[float, float]:
    """The aligned position RMSE of the GPS and of the VRS fixes (NaN below three), by the
    rule of every ATE (:func:`gpsvwo.alignment.align_for_ate`, SE(3)): 4-DoF when SE(3) is
    degenerate (a straight drive: the rotation about the line is undetermined, E is
    gravity-aligned)."""
    from gpsvwo.alignment import align_for_ate

    gps_ate = (float(align_for_ate(gps.p_E_G, gps.p_E_O_true, "se3")[0].rmse_m)
               if gps.stamps_ns.size >= 3 else float("nan"))
    vrs_ate = float("nan")
    if vrs is not None and vrs.stamps_ns.size >= 3:
        R_v, p_v = traj.pose(vrs.stamps_ns * 1e-9)
        p_v_G = p_v + R_v @ np.asarray(config.gps.lever_arm_m, dtype=np.float64)
        vrs_ate = float(align_for_ate(vrs.p_E_G, p_v_G, "se3")[0].rmse_m)
    return gps_ate, vrs_ate


def _truth_dict(sim: Simulation, enc: Any, gps: Any, vrs: Any, gps_ate: float, vrs_ate: float,
                counts: dict[str, int], version: str, R_E_V: FloatArray,
                p_E_V: FloatArray) -> dict[str, Any]:
    from gpsvwo.config import to_dict
    from gpsvwo.geometry import ypr_from_rot
    from gpsvwo.simulation.sensors import KAIST_CAMERA, KAIST_P_O_C, KAIST_R_O_C

    cfg = sim.config
    traj = sim.trajectory
    t0 = int(cfg.start_time_ns)
    yaw, pitch, roll = ypr_from_rot(R_E_V)

    def enc_dict(e: Any) -> dict[str, float]:
        return {"resolution": e.resolution, "left_diameter_m": e.left_diameter_m,
                "right_diameter_m": e.right_diameter_m, "wheelbase_m": e.wheelbase_m}

    outages = [{"start_s": a, "duration_s": d, "start_ns": t0 + int(round(a * 1e9)),
                "end_ns": t0 + int(round((a + d) * 1e9))} for a, d in gps.outages]
    stops = [[a, d] for a, d, _ in traj.profile.stops]
    written_ok = enc_dict(enc.true_calibration) == enc_dict(enc.written_calibration)
    return _yaml_plain({
        "gpsvwo_version": version,
        "scenario": cfg.scenario,
        "seed": cfg.seed,
        "frames": {"W": "E: ENU tangent to WGS84 at origin (the world of the simulation)",
                   "V": "O at the first stamp", "O": "rear-axle midpoint, x fwd, y left, z up"},
        "origin": {"lat_deg": cfg.origin_lat_lon_alt[0], "lon_deg": cfg.origin_lat_lon_alt[1],
                   "alt_m": cfg.origin_lat_lon_alt[2]},
        "utm_zone": cfg.utm_zone,
        "start_time_ns": t0,
        "duration_s": traj.duration_s,
        "length_m": traj.length_m,
        "R_E_V": R_E_V,
        "p_E_V": p_E_V,
        "ypr_E_V_deg": [math.degrees(yaw), math.degrees(pitch), math.degrees(roll)],
        "calibration": {
            "encoder_true": enc_dict(enc.true_calibration),
            "encoder_written": enc_dict(enc.written_calibration),
            "encoder_written_is_true": written_ok,
            "p_O_G": list(cfg.gps.lever_arm_m),
            "R_O_C": KAIST_R_O_C, "p_O_C": KAIST_P_O_C,
            "camera": {"width": KAIST_CAMERA.width, "height": KAIST_CAMERA.height,
                       "K": KAIST_CAMERA.K, "distortion": KAIST_CAMERA.distortion},
        },
        "gps": {"model": cfg.gps.model.value, "rate_hz": cfg.gps.rate_hz,
                "ate_m": gps_ate, "outages": outages, "missed_outages_s": gps.missed_outages,
                "multipath_events": gps.multipath_events,
                "fraction_optimistic": float(np.mean(gps.optimistic)) if gps.optimistic.size
                else 0.0},
        "vrs": {"enabled": vrs is not None, "ate_m": vrs_ate},
        "wheel": {"slip_bursts": enc.slip_bursts},
        "trajectory": {"grid_yaw_deg": math.degrees(traj.grid.yaw_rad),
                       "turns": len(traj.path.turns), "standstills_s": stops,
                       "bumps": int(traj.bumps.t_b.size)},
        "counts": counts,
        "config": to_dict(cfg),
    })


def _yaml_plain(x: Any) -> Any:
    """numpy -> plain Python for YAML (a non-finite float as its text)."""
    from gpsvwo.outputs import plain

    return plain(x, nonfinite="text")
