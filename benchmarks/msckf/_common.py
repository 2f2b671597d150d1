"""Shared helpers of the MSCKF benchmarks (issue 5): drives, runs, machine facts, JSON.

Every script simulates its drives into a work folder (default ``/tmp/gpsvwo-bench``, kept
between runs: a drive is re-simulated only when its configuration changed), runs the
:class:`gpsvwo.pipeline.Estimator` in-process with one BLAS thread, and writes small JSON and
PNG files to ``benchmarks/results/``.
"""

from __future__ import annotations

import dataclasses
import datetime
import json
import math
import os
import platform
import sys
import time
from pathlib import Path
from typing import Any

REPO = Path(__file__).resolve().parents[2]
if str(REPO) not in sys.path:
    sys.path.insert(0, str(REPO))

import numpy as np  # noqa: E402

RESULTS = REPO / "benchmarks" / "results"

import logging  # noqa: E402

logging.getLogger("gpsvwo.datasets").setLevel(logging.ERROR)  # "camera disabled" etc.
SHARED_DATA = REPO.parent / "shared" / "data"
DEFAULT_WORK = Path(os.environ.get("GPSVWO_BENCH_WORK", "/tmp/gpsvwo-bench"))


def machine() -> dict[str, Any]:
    """Date, host facts and the current load average (the machines are shared)."""
    try:
        load = list(os.getloadavg())
    except OSError:
        load = None
    return {"date": datetime.date.today().isoformat(), "cpus": os.cpu_count(),
            "load_avg_1_5_15": load, "python": platform.python_version(),
            "platform": platform.platform(terse=True), **code_version()}


def code_version() -> dict[str, Any]:
    """The git commit of the code that ran, and whether the estimator's code was modified."""
    import subprocess

    try:
        head = subprocess.run(["git", "rev-parse", "--short", "HEAD"], cwd=REPO, text=True,
                              capture_output=True, check=True).stdout.strip()
        dirty = subprocess.run(["git", "status", "--porcelain", "--", "backends", "frontend",
                                "gpsvwo"], cwd=REPO, text=True, capture_output=True,
                               check=True).stdout.strip()
    except (OSError, subprocess.CalledProcessError):
        return {"git_commit": None}
    return {"git_commit": head, "estimator_code_modified": bool(dirty)}


def load_now() -> float | None:
    try:
        return round(os.getloadavg()[0], 2)
    except OSError:
        return None


def simulate_drive(work: Path, name: str, scenario: str, seed: int,
                   overrides: dict[str, Any] | None = None, *, images: bool = False,
                   gps_model: str | None = None) -> tuple[Path, dict[str, Any]]:
    """Simulate ``scenario`` (with ``overrides``) into ``work/name`` unless already there.

    Returns the folder and a summary (length, duration, GPS ATE, the config used).
    """
    from gpsvwo.simulation.scenarios import scenario_config
    from gpsvwo.simulation.simulate import simulate

    ov = json.loads(json.dumps(overrides or {}))
    if gps_model is not None:
        ov.setdefault("gps", {})["model"] = gps_model
    if images:
        ov.setdefault("camera", {})["images"] = True
    cfg = scenario_config(scenario, ov, seed=seed)
    key = {"scenario": scenario, "seed": seed, "overrides": ov, "images": images}
    out = work / name
    stamp = out / "bench_key.json"
    if stamp.exists() and json.loads(stamp.read_text()) == key:
        return out, json.loads((out / "bench_summary.json").read_text())
    t0 = time.perf_counter()
    rep = simulate(cfg, out, images=images, force=True)
    summary = {"folder": str(out), "scenario": scenario, "seed": seed, "overrides": ov,
               "images": images, "length_m": rep.length_m, "duration_s": rep.duration_s,
               "gps_model": rep.gps_model, "gps_ate_m_simulator": rep.gps_ate_m,
               "camera_frames": rep.counts.get("camera_frames"),
               "features_per_frame": rep.features_per_frame,
               "simulate_wall_s": time.perf_counter() - t0}
    (out / "bench_summary.json").write_text(json.dumps(summary, indent=1))
    stamp.write_text(json.dumps(key))
    return out, summary


def make_config(*, use_camera: bool = True, tracker: str | None = None,
                max_seconds: float | None = None, **msckf: Any) -> Any:
    """The root :class:`gpsvwo.run_config.Config` with MSCKF options replaced.

    ``msckf``: ``variant`` (a string), a shared section as a dict of its dotted keys
    (``init={"yaw_error_deg": 120.0}``, ``gps={"bias.tau_s": 0.0}``), or a key of the
    ``msckf`` section (``extrinsic="pitch"``).
    """
    from gpsvwo.backends.base import ExtrinsicParam, Variant
    from gpsvwo.config import with_keys
    from gpsvwo.run_config import Config, TrackerKind

    cfg = Config()
    keys: dict[str, Any] = {}
    for k, v in msckf.items():
        if k == "variant":
            keys[k] = Variant(v) if isinstance(v, str) else v
        elif k in ("init", "gps", "recovery", "visual"):
            keys.update({f"{k}.{sub}": x for sub, x in v.items()})
        else:
            keys[f"msckf.{k}"] = ExtrinsicParam(v) if k == "extrinsic" and isinstance(
                v, str) else v
    cfg = with_keys(cfg, keys)
    changes: dict[str, Any] = {}
    if not use_camera:
        changes["frontend"] = dataclasses.replace(cfg.frontend, use_camera=False)
        changes["tracker"] = TrackerKind.NONE
    elif tracker is not None:
        changes["tracker"] = TrackerKind(tracker)
    if max_seconds is not None:
        changes["run"] = dataclasses.replace(cfg.run, max_seconds=max_seconds)
    return dataclasses.replace(cfg, **changes)


def run(dataset: Path | str, *, out_dir: Path | None = None, use_camera: bool = True,
        tracker: str | None = None, max_seconds: float | None = None, **msckf: Any) -> Any:
    """Run the MSCKF on ``dataset`` in-process; returns the pipeline's ``Result``.

    A perturbed start (``init={"yaw_error_deg": ...}``) starts from the ground truth, as
    ``gpsvwo run --init-yaw-error-deg`` does.
    """
    import logging

    from gpsvwo.pipeline import Estimator

    logging.getLogger("gpsvwo.datasets").setLevel(logging.ERROR)
    cfg = make_config(use_camera=use_camera, tracker=tracker, max_seconds=max_seconds,
                      **msckf)
    perturbed = cfg.msckf.init.perturbed_start
    return Estimator(cfg).run(dataset, out_dir=out_dir, ground_truth_extrinsic=perturbed)


def ground_truth(dataset: Path | str) -> Any:
    """The ground truth in E (origin: the first consumer-GPS fix, as the pipeline's E)."""
    from gpsvwo.evaluation.ground_truth import load_reference

    gt, _ = load_reference(Path(dataset))
    return gt


def gps_fixes_E(dataset: Path | str) -> tuple[np.ndarray, np.ndarray]:
    """Consumer-GPS fixes in E (origin: the first fix): ``(stamps_ns (K,), p (K, 3))``."""
    from gpsvwo.datasets import open_dataset
    from gpsvwo.geodesy import GeodeticPoint, LocalFrame
    from gpsvwo.types import GpsFix, GpsSource

    ds = open_dataset(Path(dataset))
    frame = None
    st, pts = [], []
    for m in ds.stream(sensors={"gps"}):
        if isinstance(m, GpsFix) and m.source is GpsSource.GPS:
            if frame is None:
                frame = LocalFrame(GeodeticPoint(m.lat_deg, m.lon_deg, m.alt_m))
            st.append(m.stamp_ns)
            pts.append(np.asarray(frame.to_enu(m.lat_deg, m.lon_deg, m.alt_m)).reshape(3))
    return np.asarray(st, dtype=np.int64), np.asarray(pts).reshape(-1, 3)


def gps_trajectory(dataset: Path | str) -> Any:
    """The raw consumer-GPS fixes (antenna positions in E) as a :class:`Trajectory`."""
    from gpsvwo.types import Trajectory

    st, p = gps_fixes_E(dataset)
    keep = np.concatenate([[True], np.diff(st) > 0])
    return Trajectory(st[keep], p[keep], np.tile([1.0, 0, 0, 0], (int(keep.sum()), 1)), "E", "G")


def antenna_truth(gt: Any, p_O_G: np.ndarray) -> Any:
    """The true antenna track ``p_E_G = p_E_O + R_E_O p_O_G`` as a Trajectory."""
    from gpsvwo.geometry import rot_from_quat
    from gpsvwo.types import Trajectory

    R = np.stack([rot_from_quat(q) for q in gt.q_A_B])
    return Trajectory(gt.stamps_ns, gt.p_A_B + R @ np.asarray(p_O_G, dtype=np.float64),
                      gt.q_A_B, "E", "G")


def wrap_deg(x: np.ndarray | float) -> np.ndarray:
    return (np.asarray(x, dtype=np.float64) + 180.0) % 360.0 - 180.0


def converge_time(t_s: np.ndarray, err_deg: np.ndarray, tol_deg: float = 2.0) -> float | None:
    """First time after which ``|err|`` stays below ``tol_deg`` to the end (None: never)."""
    bad = np.nonzero(np.abs(err_deg) >= tol_deg)[0]
    if bad.size == 0:
        return float(t_s[0])
    if bad[-1] == len(t_s) - 1:
        return None
    return float(t_s[bad[-1] + 1])


def clean(x: Any) -> Any:
    """JSON-safe copy: numpy scalars/arrays to Python, non-finite floats to None, rounding."""
    if isinstance(x, dict):
        return {str(k): clean(v) for k, v in x.items()}
    if isinstance(x, list | tuple):
        return [clean(v) for v in x]
    if isinstance(x, np.ndarray):
        return clean(x.tolist())
    if isinstance(x, np.generic):
        return clean(x.item())
    if isinstance(x, float):
        if not math.isfinite(x):
            return None
        return float(f"{x:.6g}")
    if isinstance(x, Path):
        return str(x)
    return x


def write_json(path: Path, obj: Any) -> Path:
    """``obj`` as JSON in ``path``, first with its provenance (``gpsvwo.provenance``).

    The configuration hashed is the command's arguments and the default root config the
    script's runs start from (their overrides are in the script, pinned by the commit).
    """
    from gpsvwo.provenance import PROVENANCE_KEY, provenance
    from gpsvwo.run_config import load_config

    prov = provenance({"argv": sys.argv[1:], "config": load_config(None)})
    obj = {PROVENANCE_KEY: prov, **{k: v for k, v in obj.items() if k != PROVENANCE_KEY}}
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps(clean(obj), indent=1) + "\n", encoding="utf-8")
    return path


def figure(width_in: float, height_in: float) -> Any:
    """A matplotlib Figure on the Agg canvas (no pyplot)."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    fig = Figure(figsize=(width_in, height_in), layout="constrained")
    FigureCanvasAgg(fig)
    return fig


def save_png(fig: Any, path: Path, dpi: int = 90) -> Path:
    """Write the figure, then re-encode it with a 256-colour palette (the plots have few
    colours; this keeps the committed PNGs well under 200 kB)."""
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=dpi, format="png")
    quantize_png(path)
    return path


def quantize_png(path: Path) -> None:
    try:
        from PIL import Image
    except ImportError:
        return
    with Image.open(path) as im:
        q = im.convert("RGB").quantize(colors=256, method=Image.Quantize.MEDIANCUT)
    q.save(path, format="PNG", optimize=True)


def backend_summary(res: Any) -> dict[str, Any]:
    """The counters of a run worth keeping in a results file."""
    b = res.diagnostics.get("backend", {})
    keys = ("gps_fixes", "gps_used", "gps_rejected", "gps_ungated", "gps_used_for_init",
            "gps_nis_per_dof_mean", "visual_updates", "features_used", "recoveries",
            "gps_reject_streak_max", "gps_bias_state")
    out = {k: b.get(k) for k in keys}
    out["warnings"] = b.get("warnings")
    out["init"] = b.get("init")
    m = res.metrics
    for k in ("frames", "duration_s", "runtime_s", "ms_per_frame_median", "ms_per_frame_p99",
              "ate_rmse_m", "ate_rmse_unaligned_m", "gps_ate_rmse_m", "final_yaw_error_deg",
              "final_yaw_sigma_deg", "tracker"):
        out[k] = m.get(k)
    return out
