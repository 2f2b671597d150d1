"""The bench's jobs: simulate a sequence, describe its raw GPS, run one back-end variant."""

from __future__ import annotations

import dataclasses
import logging
import math
import time
import traceback
from collections.abc import Iterable, Iterator, Mapping
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from gpsvwo.bench.spec import OUTAGE_MIN_S, BackendUnavailableError, SequenceSpec
from gpsvwo.errors import ConfigError, GpsvwoError
from gpsvwo.outputs import plain

log = logging.getLogger("gpsvwo.bench")


# --------------------------------------------------------------------------- job helpers
def _error_text(e: BaseException) -> str:
    if isinstance(e, BackendUnavailableError):
        return f"backend not available: {e}"
    if isinstance(e, _BudgetExceededError):
        return str(e)
    msg = str(e).strip().splitlines()[0] if str(e).strip() else ""
    return f"{type(e).__name__}: {msg}" if msg else type(e).__name__


@contextmanager
def _captured_warnings(sink: list[str], limit: int = 20) -> Iterator[None]:
    """Collect the ``gpsvwo``/``frontend``/``backends`` log warnings of a job into ``sink``."""

    class _Sink(logging.Handler):
        def emit(self, record: logging.LogRecord) -> None:
            msg = f"{record.name}: {record.getMessage()}"
            if msg not in sink and len(sink) < limit:
                sink.append(msg)

    handler = _Sink(logging.WARNING)
    loggers = [logging.getLogger("gpsvwo")]
    saved = [(lg.propagate, lg.level) for lg in loggers]
    for lg in loggers:
        lg.addHandler(handler)
        lg.propagate = False
        if lg.level == logging.NOTSET or lg.level > logging.WARNING:
            lg.setLevel(logging.WARNING)
    try:
        yield
    finally:
        for lg, (prop, level) in zip(loggers, saved, strict=True):
            lg.removeHandler(handler)
            lg.propagate = prop
            lg.setLevel(level)


def _load_root_config(source: Any) -> Any:
    from gpsvwo.run_config import load_config

    return load_config(source)


def job_config(base: Any, backend: str, variant: str, max_seconds: float | None = None) -> Any:
    """The root config of one run: ``base`` with the back-end and the variant set.

    Args:
        base: the root :class:`gpsvwo.run_config.Config`.
        backend: a registered back-end name.
        variant: one of :data:`VARIANTS`.
        max_seconds: process only the first S seconds (None: the config's).

    Raises:
        BackendUnavailableError: ``backend`` is not registered, or the config has no
            section for it.
        ConfigError: an invalid variant.
    """
    from gpsvwo.backends.base import Variant, available

    names = available()
    if backend not in names:
        raise BackendUnavailableError(
            f"'{backend}' is not registered (registered: {', '.join(names) or 'none'})")
    section: Any = getattr(base, backend, None)
    if section is None:
        raise BackendUnavailableError(f"the root config has no '{backend}' section")
    changes: dict[str, Any] = {"backend": backend}
    try:
        changes["variant"] = Variant(variant)
    except ValueError as e:
        raise ConfigError(f"variant '{variant}': {e}") from None
    if max_seconds is not None:
        changes["run"] = dataclasses.replace(base.run, max_seconds=max_seconds)
    try:
        return dataclasses.replace(base, **changes)
    except ConfigError as e:
        raise BackendUnavailableError(str(e)) from None


# --------------------------------------------------------------------------- phase 1: simulate
def simulation_config(seq: SequenceSpec) -> Any:
    """The :class:`~gpsvwo.simulation.config.SimulationConfig` a scenario sequence is
    simulated with (its preset, seed, duration or length; one camera worker).

    Raises:
        ConfigError: an unknown preset or an invalid value.
    """
    from gpsvwo.simulation.scenarios import scenario_config

    over: dict[str, Any] = {"camera": {"jobs": 1}}  # parallelism is the executor's
    if seq.duration_s is not None:
        over["trajectory"] = {"duration_s": float(seq.duration_s)}
    elif seq.length_km is not None:
        over["trajectory"] = {"length_km": float(seq.length_km)}
    return scenario_config(seq.scenario or "city", over, seed=int(seq.seed or 0))


def check_sequences(seqs: Iterable[SequenceSpec]) -> None:
    """Refuse, before anything runs, a scenario too short for its defining events.

    Raises:
        ScenarioDurationError: names the scenario, its events and the shortest duration
            that holds them (exit 2 in the CLI).
        ConfigError: an invalid simulation value.
    """
    from gpsvwo.simulation.scenarios import check_scenario_duration

    for seq in seqs:
        if seq.scenario is not None:
            check_scenario_duration(simulation_config(seq))


def simulate_sequence(seq: SequenceSpec) -> dict[str, Any]:
    """Job: simulate a scenario into ``seq.path`` (one process, feature level by default).

    Returns:
        ``{"id", "status": "ok"|"failed", "error", "report", "wall_s"}``; never raises.
    """
    t0 = time.perf_counter()
    rec: dict[str, Any] = {"id": seq.id, "status": "ok", "error": None, "report": None}
    try:
        from gpsvwo.simulation.simulate import simulate

        cfg = simulation_config(seq)
        rep = simulate(cfg, seq.path, images=seq.images, force=True)
        rec["report"] = {"length_m": rep.length_m, "duration_s": rep.duration_s,
                         "gps_ate_m": rep.gps_ate_m, "outages": rep.outages,
                         "wall_time_s": rep.wall_time_s}
    except Exception as e:  # noqa: BLE001 - every failure becomes a row entry
        rec.update(status="failed", error=f"simulation failed: {_error_text(e)}")
    rec["wall_s"] = time.perf_counter() - t0
    return plain(rec)


# --------------------------------------------------------------------------- phase 2: runs
@dataclass(frozen=True)
class _RunJob:
    sequence: str
    dataset: str
    backend: str
    variant: str
    out_dir: str
    config: Any
    max_seconds: float | None
    deadline: float | None = None   # time.time() after which the run is stopped
    budget_s: float | None = None


class _BudgetExceededError(GpsvwoError):
    """The bench's time budget ran out during a run."""


def _origin(dataset: Any, config: Any) -> Any:
    """E's origin exactly as the pipeline picks it (config, else the first consumer fix)."""
    from gpsvwo.datasets.base import origin_of_E

    return origin_of_E(dataset, config.dataset)


def _antenna_truth(gt_E: Any, p_O_G: Any) -> Any:
    import numpy as np

    from gpsvwo.geometry import rot_from_quat
    from gpsvwo.types import Trajectory

    p = np.asarray(p_O_G, dtype=np.float64)
    R = np.stack([rot_from_quat(q) for q in gt_E.q_A_B])
    return Trajectory(gt_E.stamps_ns, gt_E.p_A_B + R @ p, gt_E.q_A_B, "E", "G")


def _crop(traj: Any, start_ns: int | None, end_ns: int | None) -> Any:
    from gpsvwo.types import Trajectory

    keep = traj.stamps_ns >= (start_ns if start_ns is not None else traj.stamps_ns[0])
    if end_ns is not None:
        keep &= traj.stamps_ns <= end_ns
    return Trajectory(traj.stamps_ns[keep], traj.p_A_B[keep], traj.q_A_B[keep], traj.parent,
                      traj.child)


def describe_sequence(seq: SequenceSpec, out_dir: str, config: Any = None,
                      max_seconds: float | None = None) -> dict[str, Any]:
    """Job: the raw GPS row and what the plots need.

    Opens the data set, converts its ground truth to E (origin as the pipeline picks it),
    measures the horizontal path length, the SE(3)-aligned ATE of the consumer GPS fixes
    against the true antenna (the paper's GPS column), the GPS gaps of 20 s or more, and
    writes the fixes in E to ``out_dir/gps.tum``.

    Returns:
        the sequence record (``status`` ``ok``/``failed``, ``error``, ``real``,
        ``length_km``, ``duration_s``, ``gps_ate_rmse_m``, ``outages_ns``, ...); never raises.
    """
    t0 = time.perf_counter()
    rec: dict[str, Any] = {"id": seq.id, "path": seq.path, "scenario": seq.scenario,
                           "seed": seq.seed, "real": seq.real, "status": "ok", "error": None}
    warnings: list[str] = []
    try:
        with _captured_warnings(warnings):
            rec.update(_describe(seq, Path(out_dir), _load_root_config(config), max_seconds))
    except Exception as e:  # noqa: BLE001 - every failure becomes a row entry
        rec.update(status="failed", error=_error_text(e))
        _write_error(Path(out_dir), e)
    if rec.get("real") is None:
        rec["real"] = not (Path(seq.path) / "simulation").is_dir()
    rec["warnings"] = warnings
    rec["wall_s"] = time.perf_counter() - t0
    return plain(rec)


def _describe(seq: SequenceSpec, out: Path, cfg: Any, max_seconds: float | None
              ) -> dict[str, Any]:
    import numpy as np

    from gpsvwo.datasets import open_dataset
    from gpsvwo.evaluation.ground_truth import ground_truth_in_E
    from gpsvwo.evaluation.metrics import ate, gps_outages
    from gpsvwo.evaluation.trajectory_io import write_tum
    from gpsvwo.geodesy import LocalFrame
    from gpsvwo.types import GpsFix, GpsSource, Trajectory

    ds = open_dataset(seq.path, cfg.dataset)
    rec: dict[str, Any] = {"dataset_name": ds.name}
    first = next(iter(ds.stream()), None)
    if first is None:
        raise GpsvwoError("the data set holds no measurement")
    start_ns = int(first.stamp_ns)
    end_ns = None if max_seconds is None else start_ns + int(max_seconds * 1e9)
    origin = _origin(ds, cfg)
    if origin is None:
        raise GpsvwoError("no consumer GPS fix: E cannot be anchored")
    frame = LocalFrame(origin)
    stamps: list[int] = []
    pts: list[Any] = []
    all_stamps: list[int] = []
    for m in ds.stream(sensors={"gps"}):
        if end_ns is not None and m.stamp_ns > end_ns:
            break
        if isinstance(m, GpsFix) and m.source is GpsSource.GPS:
            all_stamps.append(int(m.stamp_ns))
            if not stamps or m.stamp_ns > stamps[-1]:
                stamps.append(int(m.stamp_ns))
                pts.append(frame.to_enu(m.lat_deg, m.lon_deg, m.alt_m))
    rec["gps_fixes"] = len(all_stamps)
    p_O_G = np.asarray(ds.calibration.p_O_G, dtype=np.float64)
    rec["p_O_G"] = p_O_G.tolist()
    gps = None
    if stamps:
        gps = Trajectory(np.asarray(stamps, np.int64), np.asarray(pts, np.float64),
                         np.tile([1.0, 0.0, 0.0, 0.0], (len(stamps), 1)), "E", "G")
        out.mkdir(parents=True, exist_ok=True)
        write_tum(out / "gps.tum", gps, header="consumer GPS fixes in E (antenna G; identity "
                  "orientation); gpsvwo bench")
        rec["gps_tum"] = str(out / "gps.tum")
    gt = None
    if "ground_truth" in ds.sensors():
        gt = _crop(ground_truth_in_E(ds, origin=origin, utm_zone=cfg.dataset.utm_zone,
                                     utm_northern=cfg.dataset.utm_northern), None, end_ns)
    if gt is not None and len(gt) >= 2:
        d = np.linalg.norm(np.diff(gt.p_A_B[:, :2], axis=0), axis=1)
        rec["length_km"] = float(d.sum() / 1000.0)
        rec["duration_s"] = float((gt.stamps_ns[-1] - gt.stamps_ns[0]) * 1e-9)
        rec["gt_start_ns"], rec["gt_end_ns"] = int(gt.stamps_ns[0]), int(gt.stamps_ns[-1])
        if gps is not None and len(gps) >= 3:
            try:
                g_true = _antenna_truth(gt, p_O_G)
                g_ate = ate(gps, g_true, "se3")   # the rule of every ATE: 4-DoF if degenerate
                rec["gps_ate_rmse_m"] = float(g_ate.rmse)
                rec["gps_ate_alignment"] = g_ate.mode.value
                rec["gps_ate_rmse_unaligned_m"] = float(ate(gps, g_true, "none").rmse)
            except GpsvwoError as e:
                rec["gps_ate_error"] = _error_text(e)
        run_end = int(gt.stamps_ns[-1]) if end_ns is None else min(end_ns, int(gt.stamps_ns[-1]))
        outs = gps_outages(all_stamps, OUTAGE_MIN_S, start_ns=int(gt.stamps_ns[0]),
                           end_ns=run_end)
        rec["outages_ns"] = [[int(a), int(b)] for a, b in outs]
        rec["outages_s"] = [[(a - int(gt.stamps_ns[0])) * 1e-9, (b - a) * 1e-9]
                            for a, b in outs]
    else:
        rec["gps_ate_error"] = "no ground truth"
    truth = Path(seq.path) / "simulation" / "truth.yaml"
    if truth.is_file():
        import yaml

        t = yaml.safe_load(truth.read_text(encoding="utf-8")) or {}
        ypr = t.get("ypr_E_V_deg")
        if isinstance(ypr, list) and ypr:
            rec["truth_yaw_rad"] = math.radians(float(ypr[0]))
    return rec


def run_variant(job: _RunJob) -> dict[str, Any]:
    """Job: one estimator run; writes its run folder and returns its record; never raises.

    Returns:
        ``{"sequence", "backend", "variant", "status": "ok"|"failed", "error", "metrics",
        "out_dir", "wall_s", "warnings"}``.
    """
    t0 = time.perf_counter()
    rec: dict[str, Any] = {"sequence": job.sequence, "backend": job.backend,
                           "variant": job.variant, "status": "ok", "error": None,
                           "metrics": {}, "out_dir": job.out_dir}
    warnings: list[str] = []
    out = Path(job.out_dir)
    try:
        with _captured_warnings(warnings):
            base = _load_root_config(job.config)
            cfg = job_config(base, job.backend, job.variant, job.max_seconds)
            from gpsvwo.datasets import open_dataset
            from gpsvwo.pipeline import Estimator

            ds = open_dataset(job.dataset, cfg.dataset)
            out.mkdir(parents=True, exist_ok=True)
            deadline, budget = job.deadline, job.budget_s
            if deadline is not None and time.time() > deadline:
                raise _BudgetExceededError(f"not started: the time budget of {budget:g} s "
                                           "ran out")

            def check(t_s: float) -> None:
                if deadline is not None and time.time() > deadline:
                    raise _BudgetExceededError(f"stopped: the time budget of {budget:g} s "
                                               f"ran out after {t_s:.0f} s of data")

            res = Estimator(cfg).run(ds, out_dir=out,
                                     progress=check if deadline is not None else None)
            rec["metrics"] = res.metrics
            if "ate_rmse_m" not in res.metrics:
                why = res.metrics.get("ate_error") or ("no ground truth" if res.metrics.get(
                    "poses", 0) >= 3 else "fewer than 3 poses estimated")
                if why == "no ground truth":
                    # the run finished; a recording without ground truth has no ATE
                    rec.update(status=NO_TRUTH, error=None)
                else:
                    rec.update(status="failed", error=f"no ATE: {why}")
    except Exception as e:  # noqa: BLE001 - every failure becomes a table entry
        rec.update(status="failed", error=_error_text(e))
        _write_error(out, e)
    rec["warnings"] = warnings
    rec["wall_s"] = time.perf_counter() - t0
    return plain(rec)


NO_TRUTH = "no_truth"
"""Status of a run that finished on a recording without ground truth (no ATE)."""


def _finished(r: Mapping[str, Any]) -> bool:
    """Whether a run record finished (with an ATE, or without ground truth)."""
    return r.get("status") in ("ok", NO_TRUTH) or (
        r.get("status") == "failed" and r.get("error") == "no ATE: no ground truth")


def _write_error(out: Path, e: BaseException) -> None:
    try:
        out.mkdir(parents=True, exist_ok=True)
        (out / "error.txt").write_text("".join(traceback.format_exception(e)), encoding="utf-8")
    except OSError:
        pass
