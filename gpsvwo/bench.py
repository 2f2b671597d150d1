"""The benchmark suite: every sequence × back-end × variant, a Table I and the Figs. 4-6 plots.

``run_bench(BenchSpec(...))`` is what ``gpsvwo bench`` and ``gpsvwo demo`` call. It works in
three phases, each a batch of independent jobs on one executor (local processes or Dask
distributed):

1. **simulate** every requested scenario into ``OUT/sequences/<id>/`` (feature level unless
   ``images``);
2. **run**: one job per sequence for the raw GPS row (length, GPS ATE, outages, the fixes
   in E as ``gps.tum``) and one per sequence × back-end × variant, each writing
   ``OUT/runs/<id>/<backend>/<variant>/{trajectory.tum, extrinsic.csv, metrics.json}``;
3. **plot** per sequence: aligned trajectories (Fig. 5), distance error over time with the
   GPS outages of 20 s or more shaded (Fig. 6), extrinsic yaw minus its initial value (Fig. 4).

A job never raises: a failure is captured with its message (and the traceback in
``error.txt``) and shows in the table as ``×``, like the paper's failed runs. Then
``results.json`` (every record), ``table.md`` (:func:`build_table`, SE(3)-aligned ATE as
Table I) and ``table_in_E.md`` (the same runs' ATE in E without alignment: the absolute error
a user of the output sees) are written.

Importing this module is cheap (no numpy); the jobs import what they need.
"""

from __future__ import annotations

import dataclasses
import json
import logging
import math
import os
import platform
import shutil
import sys
import time
import traceback
from collections.abc import Callable, Iterable, Iterator, Mapping, Sequence
from contextlib import contextmanager
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from gpsvwo.errors import ConfigError, GpsvwoError
from gpsvwo.provenance import PROVENANCE_KEY, provenance

log = logging.getLogger("gpsvwo.bench")

__all__ = [
    "BACKEND_COLUMNS", "BenchReport", "BenchSpec", "BackendUnavailableError", "GoalCheck",
    "SequenceSpec", "StderrProgress", "VARIANTS", "build_table", "check_sequences",
    "describe_sequence", "eta_s", "evaluate_goals", "figure_title", "job_config",
    "parse_dataset_arg", "parse_scenario_arg", "plot_sequence", "resolve_sequences",
    "retable", "run_bench", "run_variant", "simulate_sequence", "simulation_config",
    "stderr_progress",
]

#: The variants of the paper's Sec. V, in table order.
VARIANTS: tuple[str, ...] = ("vwo", "gps-vwo-fixed", "gps-vwo")
#: Back-ends that always have a GPS-VWO column in the table (Table I shape).
BACKEND_COLUMNS: tuple[str, ...] = ("msckf", "smoother")
VARIANT_LABELS: dict[str, str] = {"vwo": "VWO", "gps-vwo-fixed": "GPS-VWO-fixed",
                                  "gps-vwo": "GPS-VWO"}
EXECUTORS: tuple[str, ...] = ("local", "dask")
#: The issue's goal for the mean ATE ratio GPS-VWO / GPS, and the paper's value.
GOAL_RATIO = 0.4
PAPER_RATIO = 0.48
#: GPS gaps at least this long are shaded in Fig. 6 (the paper's 20 s).
OUTAGE_MIN_S = 20.0
#: The issue's suite: at least this many simulated sequences of 2-12 km.
SUITE_MIN_SEQUENCES = 6
SUITE_KM = (2.0, 12.0)

#: Files and folders ``run_bench`` writes in ``out`` (removed by ``force``).
_OUTPUTS = ("sequences", "runs", "plots", "results.json", "table.md", "table_in_E.md")


class BackendUnavailableError(GpsvwoError):
    """The back-end is not registered or the root config has no section for it."""


# --------------------------------------------------------------------------- specification
@dataclass(frozen=True)
class SequenceSpec:
    """One sequence of the suite.

    Attributes:
        id: row name in the table (folder name, or the scenario name).
        path: the data set (for a scenario: where it is simulated).
        real: real recording (None: detect, i.e. real unless it has ``simulation/``).
        scenario: the simulator preset, or None for an existing data set.
        seed: simulation seed.
        duration_s: simulated duration override, s (None: the preset's length).
        images: simulate Bayer images (the KLT tracker then runs) instead of feature level.
        length_km: simulated length override, km (None: the preset's; ``duration_s`` wins).
    """

    id: str
    path: str
    real: bool | None = None
    scenario: str | None = None
    seed: int | None = None
    duration_s: float | None = None
    images: bool = False
    length_km: float | None = None


@dataclass(frozen=True)
class BenchSpec:
    """What ``gpsvwo bench`` runs.

    Attributes:
        out: output folder.
        datasets: data sets, each ``PATH`` or ``PATH:real`` / ``PATH:sim`` to force the row
            marking (default: real unless the folder has ``simulation/``).
        scenarios: simulator presets, each ``NAME`` or ``NAME:SEED``.
        backends: back-end names (any registered name; unavailable ones fail visibly).
        variants: subset of :data:`VARIANTS`.
        jobs: parallel workers (local processes, or Dask workers of a LocalCluster).
        executor: ``local`` (``concurrent.futures.ProcessPoolExecutor``) or ``dask``.
        scheduler: Dask scheduler address (``tcp://host:8786``); None starts a LocalCluster.
        seed: seed of the scenarios without ``:SEED``.
        duration_s: simulated duration of every scenario, s (None: the preset's length).
            A scenario too short for its defining events (the outages of ``outage``) is a
            :class:`~gpsvwo.errors.ScenarioDurationError` before anything runs.
        length_km: simulated length of every scenario, km, instead of ``duration_s``
            (None: the preset's length; the same check).
        images: simulate images instead of feature level.
        config: root configuration (YAML path, mapping, Config or None for the defaults).
        max_seconds: process only the first S seconds of every sequence.
        force: overwrite what a previous bench wrote in ``out``.
        plots: draw the per-sequence plots.
        dask_processes: LocalCluster workers are processes (False: threads in this process,
            light, for tests).
        time_budget_s: wall-time budget of the run phase, s, counted from its start: a run
            still going when it runs out is stopped, and one not yet started is not started;
            both show as failed with the reason (None: no budget).
    """

    out: Path
    datasets: tuple[str, ...] = ()
    scenarios: tuple[str, ...] = ()
    backends: tuple[str, ...] = BACKEND_COLUMNS
    variants: tuple[str, ...] = VARIANTS
    jobs: int = 2
    executor: str = "local"
    scheduler: str | None = None
    seed: int = 1
    duration_s: float | None = None
    images: bool = False
    config: Any = None
    max_seconds: float | None = None
    force: bool = False
    plots: bool = True
    dask_processes: bool = True
    time_budget_s: float | None = None
    length_km: float | None = None

    def __post_init__(self) -> None:
        object.__setattr__(self, "out", Path(self.out))
        object.__setattr__(self, "datasets", tuple(self.datasets))
        object.__setattr__(self, "scenarios", tuple(self.scenarios))
        object.__setattr__(self, "backends", tuple(dict.fromkeys(self.backends)))
        object.__setattr__(self, "variants", tuple(dict.fromkeys(self.variants)))
        if not self.datasets and not self.scenarios:
            raise ConfigError("nothing to run: give --datasets DIR ... and/or --scenarios NAME ...")
        if not self.backends:
            raise ConfigError("backends: give at least one back-end")
        bad = [v for v in self.variants if v not in VARIANTS]
        if bad or not self.variants:
            raise ConfigError(f"variants: unknown {bad}; valid: {', '.join(VARIANTS)}")
        if self.executor not in EXECUTORS:
            raise ConfigError(f"executor: '{self.executor}'; valid: {', '.join(EXECUTORS)}")
        if not (isinstance(self.jobs, int) and 1 <= self.jobs <= 256):
            raise ConfigError(f"jobs: must be an integer in [1, 256], got {self.jobs!r}")
        if self.scheduler and self.executor != "dask":
            raise ConfigError("--scheduler needs --executor dask")
        if self.duration_s is not None and not self.duration_s > 0:
            raise ConfigError(f"duration_s: must be > 0, got {self.duration_s}")
        if self.length_km is not None and not self.length_km > 0:
            raise ConfigError(f"length_km: must be > 0, got {self.length_km}")
        if self.length_km is not None and self.duration_s is not None:
            raise ConfigError("give either a duration or a length of the scenarios, not both")
        if self.max_seconds is not None and not self.max_seconds > 0:
            raise ConfigError(f"max_seconds: must be > 0, got {self.max_seconds}")
        if self.time_budget_s is not None and not self.time_budget_s > 0:
            raise ConfigError(f"time_budget_s: must be > 0, got {self.time_budget_s}")


def parse_dataset_arg(text: str) -> tuple[str, bool | None]:
    """``PATH`` → ``(PATH, None)``; ``PATH:real`` / ``PATH:sim`` → ``(PATH, True/False)``."""
    for suffix, real in ((":real", True), (":sim", False)):
        if text.endswith(suffix) and len(text) > len(suffix):
            return text[: -len(suffix)], real
    return text, None


def parse_scenario_arg(text: str, default_seed: int) -> tuple[str, int]:
    """``NAME`` → ``(NAME, default_seed)``; ``NAME:SEED`` → ``(NAME, SEED)``.

    Raises:
        ConfigError: unknown preset or a seed that is not an integer.
    """
    from gpsvwo.simulation.scenarios import scenario_names

    name, _, seed_text = text.partition(":")
    if name not in scenario_names():
        raise ConfigError(f"unknown scenario '{name}'; valid: {', '.join(scenario_names())}")
    if not seed_text:
        return name, default_seed
    try:
        return name, int(seed_text)
    except ValueError:
        raise ConfigError(f"scenario '{text}': the seed after ':' must be an integer") from None


def _unique(ids: list[str], name: str) -> str:
    if name not in ids:
        return name
    k = 2
    while f"{name}-{k}" in ids:
        k += 1
    return f"{name}-{k}"


def resolve_sequences(spec: BenchSpec) -> list[SequenceSpec]:
    """The sequences of ``spec`` with unique ids: the data sets first, then the scenarios.

    Raises:
        ConfigError: an unknown scenario.
    """
    seqs: list[SequenceSpec] = []
    ids: list[str] = []
    for text in spec.datasets:
        path, real = parse_dataset_arg(text)
        p = Path(path)
        sid = _unique(ids, p.stem if p.suffix in (".bag", ".db3", ".mcap") else p.name or path)
        ids.append(sid)
        seqs.append(SequenceSpec(sid, str(p), real))
    named = [parse_scenario_arg(s, spec.seed) for s in spec.scenarios]
    counts: dict[str, int] = {}
    for name, _ in named:
        counts[name] = counts.get(name, 0) + 1
    for name, seed in named:
        sid = _unique(ids, name if counts[name] == 1 else f"{name}-s{seed}")
        ids.append(sid)
        seqs.append(SequenceSpec(sid, str(spec.out / "sequences" / sid), False, name, seed,
                                 spec.duration_s, spec.images, spec.length_km))
    return seqs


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


def _jsonable(x: Any) -> Any:
    """Plain JSON types (NaN/inf → None, numpy scalars and arrays → Python)."""
    if isinstance(x, Mapping):
        return {str(k): _jsonable(v) for k, v in x.items()}
    if isinstance(x, list | tuple):
        return [_jsonable(v) for v in x]
    if hasattr(x, "tolist") and not isinstance(x, str | bytes):
        return _jsonable(x.tolist())
    if isinstance(x, float) and not math.isfinite(x):
        return None
    if isinstance(x, Path):
        return str(x)
    if hasattr(x, "value") and not isinstance(x, int | float | str | bool):
        return x.value
    return x


def _load_root_config(source: Any) -> Any:
    from gpsvwo.run_config import load_config

    return load_config(source)


def job_config(base: Any, backend: str, variant: str, max_seconds: float | None = None) -> Any:
    """The root config of one run: ``base`` with the back-end and its variant set.

    Args:
        base: the root :class:`gpsvwo.run_config.Config`.
        backend: a registered back-end name.
        variant: one of :data:`VARIANTS`.
        max_seconds: process only the first S seconds (None: the config's).

    Raises:
        BackendUnavailableError: ``backend`` is not registered, or the config has no
            section for it.
        ConfigError: an invalid variant for that back-end.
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
        changes[backend] = dataclasses.replace(section, variant=Variant(variant))
    except (TypeError, ValueError) as e:
        raise ConfigError(f"{backend}: variant '{variant}': {e}") from None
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
    return _jsonable(rec)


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
    from gpsvwo.geodesy import GeodeticPoint
    from gpsvwo.types import GpsFix, GpsSource

    o = config.dataset.origin_lat_lon_alt
    if o is not None:
        return GeodeticPoint(*o)
    for m in dataset.stream(sensors={"gps"}):
        if isinstance(m, GpsFix) and m.source is GpsSource.GPS:
            return GeodeticPoint(m.lat_deg, m.lon_deg, m.alt_m)
    return None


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
    return _jsonable(rec)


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
    return _jsonable(rec)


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


# --------------------------------------------------------------------------- phase 3: plots
def _label(backend: str, variant: str) -> str:
    return f"{VARIANT_LABELS.get(variant, variant)} ({backend})"


def _read_extrinsic_csv(path: Path) -> tuple[Any, Any, Any]:
    import numpy as np

    from gpsvwo.evaluation.trajectory_io import parse_stamp_ns

    st, yaw, sig = [], [], []
    with open(path, encoding="utf-8") as fh:
        for line in fh:
            f = line.strip().split(",")
            if len(f) < 5 or not f[0][:1].isdigit():
                continue
            st.append(parse_stamp_ns(f[0]))
            yaw.append(math.radians(float(f[1])))
            sig.append(math.radians(float(f[4])))
    return (np.asarray(st, np.int64), np.asarray(yaw, np.float64),
            np.asarray(sig, np.float64))


def plot_sequence(seq: Mapping[str, Any], runs: Sequence[Mapping[str, Any]], plots_dir: str,
                  config: Any = None) -> dict[str, Any]:
    """Job: the three figures of one sequence; never raises.

    Writes ``<id>_trajectories.png`` (Fig. 5: SE(3)-aligned estimates, GPS fixes, ground
    truth), ``<id>_distance_error.png`` (Fig. 6: SE(3)-aligned distance error over time,
    GPS gaps >= 20 s shaded when there are any, GPS spikes above the methods clipped) and
    ``<id>_extrinsic_yaw.png`` (Fig. 4: yaw of ``R_E_V`` minus its initial value, ±1σ, the
    truth dotted black on simulated drives) into ``plots_dir``, in the colours of
    :mod:`gpsvwo.evaluation.palette`.

    Returns:
        ``{"sequence", "plots": [paths], "error"}``.
    """
    t0 = time.perf_counter()
    rec: dict[str, Any] = {"sequence": seq["id"], "plots": [], "error": None}
    warnings: list[str] = []
    try:
        with _captured_warnings(warnings):
            rec["plots"] = _plot(seq, runs, Path(plots_dir), _load_root_config(config))
    except Exception as e:  # noqa: BLE001 - a missing plot must not lose the table
        rec["error"] = _error_text(e)
    rec["warnings"] = warnings
    rec["wall_s"] = time.perf_counter() - t0
    return _jsonable(rec)


def _plot(seq: Mapping[str, Any], runs: Sequence[Mapping[str, Any]], plots_dir: Path,
          cfg: Any) -> list[str]:
    from gpsvwo.datasets import open_dataset
    from gpsvwo.evaluation.ground_truth import ground_truth_in_E
    from gpsvwo.evaluation.metrics import ate, distance_error_series
    from gpsvwo.evaluation.plots import (
        plot_distance_error,
        plot_extrinsic_yaw,
        plot_trajectories,
    )
    from gpsvwo.evaluation.trajectory_io import read_tum

    if seq.get("status") != "ok" or "gt_start_ns" not in seq:
        raise GpsvwoError("no ground truth for this sequence")
    ds = open_dataset(seq["path"], cfg.dataset)
    gt = _crop(ground_truth_in_E(ds, origin=_origin(ds, cfg), utm_zone=cfg.dataset.utm_zone,
                                 utm_northern=cfg.dataset.utm_northern),
               int(seq["gt_start_ns"]), int(seq["gt_end_ns"]))
    sid = str(seq["id"])
    title = f"{sid}{' (real)' if seq.get('real') else ''}"
    gps = read_tum(seq["gps_tum"], parent="E", child="G") if seq.get("gps_tum") else None
    order = {v: i for i, v in enumerate(VARIANTS)}
    ok = sorted((r for r in runs if r.get("status") == "ok"),
                key=lambda r: (order.get(str(r["variant"]), 9), str(r["backend"])))
    aligned: dict[str, Any] = {}
    series: dict[str, Any] = {}
    if gps is not None and len(gps) >= 3:
        try:
            series["GPS"] = distance_error_series(gps, _antenna_truth(gt, seq["p_O_G"]), "se3")
        except GpsvwoError:
            pass
    curves: dict[str, Any] = {}
    for r in ok:
        label = _label(str(r["backend"]), str(r["variant"]))
        traj_path = Path(r["out_dir"]) / "trajectory.tum"
        try:
            traj = read_tum(traj_path)
            aligned[label] = ate(traj, gt, "se3")
            series[label] = distance_error_series(traj, gt, "se3")
        except (GpsvwoError, OSError, ValueError):
            continue
        ext = Path(r["out_dir"]) / "extrinsic.csv"
        if r["variant"] != "vwo" and ext.is_file():
            t, y, s = _read_extrinsic_csv(ext)
            if t.size:
                curves[label] = (t, y, s)
    outages = [tuple(o) for o in seq.get("outages_ns") or []]
    t0 = int(seq["gt_start_ns"])
    out = [
        plot_trajectories(plots_dir / f"{sid}_trajectories.png", gt, aligned,
                          gps_xy=None if gps is None else gps.p_A_B[:, :2],
                          title=f"{title}: SE(3)-aligned trajectories (Fig. 5)"),
        plot_distance_error(plots_dir / f"{sid}_distance_error.png", series, outages=outages,
                            t0_ns=t0, title=figure_title(title, "distance error (Fig. 6)",
                                                         outages)),
        plot_extrinsic_yaw(plots_dir / f"{sid}_extrinsic_yaw.png", curves, t0_ns=t0,
                           truth_rad=seq.get("truth_yaw_rad"), outages=outages,
                           title=figure_title(title, "extrinsic yaw minus its initial value "
                                              "(Fig. 4)", outages)),
    ]
    return [str(p) for p in out]


def figure_title(name: str, what: str, outages: Sequence[Any] = ()) -> str:
    """``NAME: WHAT``, plus ``; GPS outages >= 20 s shaded`` when there is such an outage."""
    shaded = (f"; GPS outages >= {OUTAGE_MIN_S:.0f} s shaded" if len(outages) else "")
    return f"{name}: {what}{shaded}"


# --------------------------------------------------------------------------- executors
Progress = Callable[[str, int, int], None]
"""``progress(stage, done, total)``. An object that also has a method
``job_done(stage, label, done, total, eta_s, wall_s)`` gets that call after each finished
job too: the job's label (``msckf gps-vwo on city``), the estimated seconds left in the
stage (:func:`eta_s`; None while no job has finished) and the job's own wall time."""

#: Relative cost of the jobs of the run stage, per drive second (measured on the demo's
#: 1 km drive: VWO runs take about half as long as the fused ones, the GPS row ~nothing).
_RUN_COST = {"vwo": 0.55, "gps-vwo-fixed": 1.0, "gps-vwo": 1.0, "gps": 0.08}


def eta_s(running_left_s: Sequence[float], queued_s: Sequence[float],
          workers: int) -> float:
    """Seconds until the last job of a stage ends, by list scheduling.

    Args:
        running_left_s: the expected seconds left of each job now running.
        queued_s: the expected seconds of each job not started, in the order they start.
        workers: parallel workers; each queued job goes to the first one free.

    Returns:
        when the last worker finishes, s from now.
    """
    free = sorted([max(0.0, float(x)) for x in running_left_s])
    free += [0.0] * max(0, int(workers) - len(free))
    for d in queued_s:
        k = min(range(len(free)), key=free.__getitem__)
        free[k] += max(0.0, float(d))
    return max(free, default=0.0)


class _Pace:
    """The ETA of one stage: which jobs run since when, and what a unit of weight takes.

    The executor runs the jobs in submission order on ``workers`` workers (FIFO), so job
    ``k`` starts when the ``k - workers``-th one finishes. The pace is the finished jobs'
    wall time over their weight; a running job is expected to take its weight × the pace,
    minus the time it has run already. Jobs under a quarter of the median weight (the GPS
    row, mostly start-up) do not set the pace.
    """

    def __init__(self, weights: Sequence[float], workers: int) -> None:
        self.w = [max(float(x), 1e-9) for x in weights]
        self.workers = max(1, int(workers))
        now = time.perf_counter()
        self.start: dict[int, float] = {i: now for i in range(min(self.workers, len(self.w)))}
        self.done: set[int] = set()
        self.w_done = 0.0
        self.wall_done = 0.0
        ws = sorted(self.w)
        self.light = 0.25 * ws[len(ws) // 2] if ws else 0.0

    def finished(self, i: int, wall_s: float | None) -> float | None:
        """Job ``i`` finished after ``wall_s`` (None: it crashed); the seconds left, or None
        while no job has told the pace."""
        now = time.perf_counter()
        self.done.add(i)
        if wall_s is not None and wall_s > 0 and self.w[i] >= self.light:
            # a crashed job, or one that is mostly start-up, says nothing of the pace
            self.w_done += self.w[i]
            self.wall_done += wall_s
        nxt = next((k for k in range(len(self.w)) if k not in self.start), None)
        if nxt is not None:
            self.start[nxt] = now
        if self.w_done <= 0:
            return None
        pace = self.wall_done / self.w_done
        running = [self.w[k] * pace - (now - t) for k, t in self.start.items()
                   if k not in self.done]
        queued = [self.w[k] * pace for k in range(len(self.w)) if k not in self.start]
        return eta_s(running, queued, self.workers)


def _job_label(call: tuple[Any, ...]) -> str:
    """How the progress names a job of any stage."""
    job = call[0]
    if isinstance(job, tuple):  # the run stage's _dispatch((c,)) calls
        return _job_label(job)
    if isinstance(job, _RunJob):
        return f"{job.backend} {job.variant} on {job.sequence}"
    if isinstance(job, SequenceSpec):
        return f"GPS row of {job.id}" if len(call) > 1 else f"{job.id}"
    if isinstance(job, Mapping):
        return str(job.get("id", "?"))
    return str(job)


def _drive_s(seq: SequenceSpec) -> float:
    """A rough duration of a sequence, s, for the weights of the ETA (600 s when unknown)."""
    if seq.duration_s is not None:
        return float(seq.duration_s)
    if seq.scenario is not None:
        try:
            km = float(simulation_config(seq).trajectory.length_km)
        except GpsvwoError:
            km = 2.5
        return 150.0 * km  # about 6.7 m/s with the city's stops and turns
    return 600.0


def _job_weight(call: tuple[Any, ...], drive_s: Mapping[str, float]) -> float:
    job = call[0]
    if isinstance(job, tuple):
        return _job_weight(job, drive_s)
    if isinstance(job, _RunJob):
        return _RUN_COST.get(job.variant, 1.0) * drive_s.get(job.sequence, 600.0)
    if isinstance(job, SequenceSpec) and len(call) > 1:
        return _RUN_COST["gps"] * drive_s.get(job.id, 600.0)
    return 1.0


def _worker_init() -> None:
    """Local worker start-up: one BLAS thread (set before numpy loads in the child)."""
    for k in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
        os.environ.setdefault(k, "1")


class _Executor:
    """Runs batches of independent jobs on local processes or Dask; results in input order."""

    def __init__(self, kind: str, jobs: int, scheduler: str | None,
                 dask_processes: bool) -> None:
        self.kind = kind
        self.jobs = jobs
        self.scheduler = scheduler
        self.dask_processes = dask_processes
        self._pool: Any = None
        self._client: Any = None
        self._cluster: Any = None
        self.description = ""

    def _local_pool(self) -> Any:
        """The process pool, (re)created when missing or broken by a crashed worker."""
        if self._pool is None:
            import multiprocessing
            from concurrent.futures import ProcessPoolExecutor

            # spawn: no fork of a process that may hold threads (tqdm, TBB, OpenBLAS)
            self._pool = ProcessPoolExecutor(max_workers=self.jobs,
                                             mp_context=multiprocessing.get_context("spawn"),
                                             initializer=_worker_init)
        return self._pool

    def __enter__(self) -> _Executor:
        if self.kind == "local":
            self.description = f"local: {self.jobs} processes"
            return self
        try:
            from dask.distributed import Client, LocalCluster
        except ImportError:
            raise ConfigError("--executor dask needs Dask distributed: "
                              "pip install 'gpsvwo[bench]' (dask[distributed])") from None
        # Dask's own logging config says INFO; follow ours (-v shows it, the default hides it)
        logging.getLogger("distributed").setLevel(
            max(logging.getLogger().getEffectiveLevel(), logging.WARNING)
            if not log.isEnabledFor(logging.INFO) else logging.INFO)
        if self.scheduler:
            self._client = Client(self.scheduler)
            self.description = f"dask: scheduler {self.scheduler}"
        else:
            self._cluster = LocalCluster(n_workers=self.jobs, threads_per_worker=1,
                                         processes=self.dask_processes,
                                         dashboard_address=None, silence_logs=logging.ERROR)
            self._client = Client(self._cluster)
            kind = "processes" if self.dask_processes else "threads"
            self.description = f"dask: LocalCluster of {self.jobs} worker {kind}"
        return self

    def __exit__(self, *exc: object) -> None:
        if self._pool is not None:
            self._pool.shutdown(wait=True, cancel_futures=True)
        if self._client is not None:
            self._client.close()
        if self._cluster is not None:
            self._cluster.close()

    def map(self, fn: Callable[..., dict[str, Any]], calls: Sequence[tuple[Any, ...]],
            on_error: Callable[[tuple[Any, ...], str], dict[str, Any]],
            stage: str, progress: Progress | None,
            weights: Sequence[float] | None = None) -> list[dict[str, Any]]:
        """``[fn(*c) for c in calls]`` in parallel; a crashed worker gives ``on_error(c, msg)``.

        ``progress`` hears of every finished job (see :data:`Progress`); ``weights`` are the
        jobs' relative costs for its ETA (default: all equal).
        """
        total = len(calls)
        results: list[dict[str, Any] | None] = [None] * total
        if progress is not None:
            progress(stage, 0, total)
        if not total:
            return []
        done = 0
        pace = _Pace([1.0] * total if weights is None else weights, self.jobs)
        job_done = getattr(progress, "job_done", None)

        def report(i: int) -> None:
            wall = _num((results[i] or {}).get("wall_s"))
            left = pace.finished(i, wall)
            if progress is not None:
                progress(stage, done, total)
            if callable(job_done):
                job_done(stage, _job_label(calls[i]), done, total, left, wall)
        if self.kind == "local":
            from concurrent.futures import as_completed
            from concurrent.futures.process import BrokenProcessPool

            pool = self._local_pool()
            futs = {pool.submit(fn, *c): i for i, c in enumerate(calls)}
            broken = False
            for f in as_completed(futs):
                i = futs[f]
                try:
                    results[i] = f.result()
                except Exception as e:  # noqa: BLE001 - worker died (segfault, OOM, ...)
                    broken |= isinstance(e, BrokenProcessPool)
                    results[i] = on_error(calls[i], f"worker failed: {_error_text(e)}")
                done += 1
                report(i)
            if broken:  # the next batch gets a fresh pool
                pool.shutdown(wait=False, cancel_futures=True)
                self._pool = None
        else:
            from dask.distributed import as_completed as dask_completed

            dfuts = [self._client.submit(fn, *c, pure=False) for c in calls]
            index = {f.key: i for i, f in enumerate(dfuts)}
            for f in dask_completed(dfuts):
                i = index[f.key]
                try:
                    results[i] = f.result()
                except Exception as e:  # noqa: BLE001 - worker lost, unpicklable, ...
                    results[i] = on_error(calls[i], f"worker failed: {_error_text(e)}")
                done += 1
                report(i)
        return [r if r is not None else on_error(c, "no result") for r, c in
                zip(results, calls, strict=True)]


# --------------------------------------------------------------------------- the whole bench
@dataclass
class BenchReport:
    """What :func:`run_bench` wrote.

    Attributes:
        out: output folder.
        results: the ``results.json`` content.
        table: the ``table.md`` content.
        results_path: ``out/results.json``.
        table_path: ``out/table.md``.
        plots: every PNG written.
        wall_s: wall time of the whole bench, s.
    """

    out: Path
    results: dict[str, Any]
    table: str
    results_path: Path
    table_path: Path
    plots: list[str] = field(default_factory=list)
    wall_s: float = 0.0

    @property
    def failures(self) -> list[dict[str, Any]]:
        """The failed runs (and failed sequences), each with its ``error``."""
        seqs = [s for s in self.results["sequences"] if s["status"] != "ok"]
        return seqs + [r for r in self.results["runs"] if r["status"] != "ok"]


def _prepare_out(out: Path, force: bool) -> None:
    if out.exists() and not out.is_dir():
        raise GpsvwoError(f"--out {out} exists and is not a folder")
    if out.exists() and any(out.iterdir()):
        if not force:
            raise GpsvwoError(f"--out {out} is not empty; use --force to overwrite it")
        for name in _OUTPUTS:
            p = out / name
            if p.is_dir():
                shutil.rmtree(p)
            elif p.exists():
                p.unlink()
    out.mkdir(parents=True, exist_ok=True)


def _machine() -> dict[str, Any]:
    info: dict[str, Any] = {"platform": platform.platform(), "machine": platform.machine(),
                            "python": platform.python_version(), "cpus": os.cpu_count()}
    try:
        info["load_average"] = list(os.getloadavg())
    except OSError:
        pass
    return info


def _failed_run(job: _RunJob, error: str) -> dict[str, Any]:
    return {"sequence": job.sequence, "backend": job.backend, "variant": job.variant,
            "status": "failed", "error": error, "metrics": {}, "out_dir": job.out_dir,
            "wall_s": 0.0, "warnings": []}


def run_bench(spec: BenchSpec, progress: Progress | None = None) -> BenchReport:
    """Run the whole benchmark of ``spec``; write ``results.json``, ``table.md`` and the plots.

    Args:
        spec: what to run.
        progress: called as ``progress(stage, done, total)`` with the stages ``simulate``,
            ``run`` and ``plot``.

    Returns:
        the :class:`BenchReport`.

    Raises:
        GpsvwoError: ``out`` is not empty without ``force``; an unknown scenario; an invalid
            root configuration; Dask missing for ``executor="dask"``. A failing run never
            raises: it is a ``failed`` record.
    """
    from gpsvwo import __version__

    wall0 = time.perf_counter()
    started = time.strftime("%Y-%m-%dT%H:%M:%S%z")
    seqs = resolve_sequences(spec)
    check_sequences(seqs)  # a scenario too short for its events fails here, not as a row
    root_config = _load_root_config(spec.config)  # a bad config fails here, not in every job
    _prepare_out(spec.out, spec.force)
    os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
    config = spec.config if not isinstance(spec.config, Path) else str(spec.config)
    with _Executor(spec.executor, spec.jobs, spec.scheduler, spec.dask_processes) as ex:
        # phase 1: simulate the scenarios
        sims = [s for s in seqs if s.scenario is not None]
        sim_recs = ex.map(simulate_sequence, [(s,) for s in sims],
                          lambda c, m: {"id": c[0].id, "status": "failed",
                                        "error": f"simulation failed: {m}"},
                          "simulate", progress)
        sim_error = {r["id"]: r["error"] for r in sim_recs if r["status"] != "ok"}
        sim_report = {r["id"]: r.get("report") for r in sim_recs}

        # phase 2: the raw GPS row and every run, longest sequences first
        def est_len(s: SequenceSpec) -> float:
            return -(s.duration_s or (s.length_km or 1e3) * 1e3) if s.scenario else -1e7

        calls: list[tuple[Any, ...]] = []
        jobs: list[_RunJob] = []
        deadline = (None if spec.time_budget_s is None
                    else time.time() + spec.time_budget_s)
        for s in sorted(seqs, key=est_len):
            if s.id in sim_error:
                continue
            calls.append((s, str(spec.out / "runs" / s.id / "gps"), config, spec.max_seconds))
            # GPS-VWO first: it is the slowest variant (iterated updates while converging)
            for v in sorted(spec.variants, key=lambda v: -VARIANTS.index(v)):
                for b in spec.backends:
                    jobs.append(_RunJob(s.id, s.path, b, v,
                                        str(spec.out / "runs" / s.id / b / v), config,
                                        spec.max_seconds, deadline, spec.time_budget_s))
        n_desc = len(calls)
        calls.extend((j,) for j in jobs)
        drive = {s.id: _drive_s(s) for s in seqs}

        desc_and_runs = ex.map(_dispatch, [(c,) for c in calls],
                               lambda c, m: _dispatch_error(c[0], m), "run", progress,
                               weights=[_job_weight(c, drive) for c in calls])
        seq_recs = {r["id"]: r for r in desc_and_runs[:n_desc]}
        run_recs = desc_and_runs[n_desc:]
        for s in seqs:
            if s.id in sim_error:
                seq_recs[s.id] = {"id": s.id, "path": s.path, "scenario": s.scenario,
                                  "seed": s.seed, "real": False, "status": "failed",
                                  "error": sim_error[s.id]}
                run_recs.extend(
                    _failed_run(_RunJob(s.id, s.path, b, v, str(spec.out / "runs" / s.id / b / v),
                                        config, spec.max_seconds), sim_error[s.id])
                    for b in spec.backends for v in spec.variants)
            if s.id in sim_report:
                seq_recs[s.id]["simulation"] = sim_report[s.id]
        order = {s.id: i for i, s in enumerate(seqs)}
        bpos = {b: i for i, b in enumerate(spec.backends)}
        vpos = {v: i for i, v in enumerate(spec.variants)}
        run_recs.sort(key=lambda r: (order[r["sequence"]], bpos[r["backend"]],
                                     vpos[r["variant"]]))
        sequences = [seq_recs[s.id] for s in seqs]

        # phase 3: plots
        plot_recs: list[dict[str, Any]] = []
        if spec.plots:
            plot_calls = [(sq, [r for r in run_recs if r["sequence"] == sq["id"]],
                           str(spec.out / "plots"), config)
                          for sq in sequences if sq["status"] == "ok"]
            plot_recs = ex.map(plot_sequence, plot_calls,
                               lambda c, m: {"sequence": c[0]["id"], "plots": [], "error": m},
                               "plot", progress)
        executor_desc = ex.description

    results: dict[str, Any] = {
        "gpsvwo_version": __version__,
        PROVENANCE_KEY: provenance(root_config),
        "started": started,
        "machine": _machine(),
        "executor": executor_desc,
        "spec": {"datasets": list(spec.datasets), "scenarios": list(spec.scenarios),
                 "backends": list(spec.backends), "variants": list(spec.variants),
                 "jobs": spec.jobs, "seed": spec.seed, "duration_s": spec.duration_s,
                 "length_km": spec.length_km,
                 "images": spec.images, "max_seconds": spec.max_seconds,
                 "time_budget_s": spec.time_budget_s,
                 "config": config if isinstance(config, str | type(None)) else "custom"},
        "backends": list(spec.backends),
        "variants": list(spec.variants),
        "sequences": sequences,
        "runs": run_recs,
        "plots": plot_recs,
    }
    _add_goals(results)
    results["wall_s"] = time.perf_counter() - wall0
    results = _jsonable(results)
    table = build_table(results)
    results_path = spec.out / "results.json"
    table_path = spec.out / "table.md"
    results_path.write_text(json.dumps(results, indent=2) + "\n", encoding="utf-8")
    table_path.write_text(table, encoding="utf-8")
    (spec.out / "table_in_E.md").write_text(build_table(results, "none"), encoding="utf-8")
    plots = [p for r in plot_recs for p in r.get("plots") or []]
    return BenchReport(spec.out, results, table, results_path, table_path, plots,
                       results["wall_s"])


def retable(results: Mapping[str, Any], config: Any = None,
            max_seconds: float | None = None) -> dict[str, Any]:
    """``results`` with its sequence rows described again and its goals re-evaluated.

    For a results set written before a sequence metric existed (``gps_ate_rmse_unaligned_m``
    and the in-E goals came later): each sequence is described again from its data set
    (:func:`describe_sequence`, cheap: GPS and ground truth only, ``gps.tum`` rewritten in
    place); the runs are not repeated. A sequence that can no longer be described keeps its
    old record. Write the tables with :func:`build_table`.
    """
    out = dict(results)
    seqs = []
    for rec in results.get("sequences") or []:
        new = dict(rec)
        if rec.get("status") == "ok" and rec.get("path") and Path(str(rec["path"])).exists():
            spec = SequenceSpec(str(rec["id"]), str(rec["path"]), rec.get("real"),
                                rec.get("scenario"), rec.get("seed"))
            gps_dir = (Path(str(rec["gps_tum"])).parent if rec.get("gps_tum")
                       else Path(str(rec["path"])) / "_gpsvwo_gps")
            d = describe_sequence(spec, str(gps_dir), config, max_seconds)
            if d.get("status") == "ok":
                new.update({k: v for k, v in d.items() if k not in ("wall_s", "warnings")})
        seqs.append(new)
    out["sequences"] = seqs
    _add_goals(out)
    return _jsonable(out)


def _add_goals(results: dict[str, Any]) -> None:
    """``results[GOALS_KEY[a]]`` for both alignments: the goals as JSON records."""
    for alignment, key in GOALS_KEY.items():
        results[key] = [dataclasses.asdict(g) for g in evaluate_goals(results, alignment)]


def _dispatch(call: tuple[Any, ...]) -> dict[str, Any]:
    """One phase-2 job: the raw GPS row (a 4-tuple) or an estimator run (a ``_RunJob``)."""
    if len(call) == 1:
        return run_variant(call[0])
    return describe_sequence(*call)


def _dispatch_error(call: tuple[Any, ...], msg: str) -> dict[str, Any]:
    if len(call) == 1:
        return _failed_run(call[0], msg)
    s = call[0]
    return {"id": s.id, "path": s.path, "scenario": s.scenario, "seed": s.seed,
            "real": s.real, "status": "failed", "error": msg}


# --------------------------------------------------------------------------- table and goals
@dataclass(frozen=True)
class GoalCheck:
    """One of the issue's goals, checked on a results set.

    Attributes:
        name: the goal.
        status: ``met``, ``missed`` or ``not evaluated``.
        detail: the numbers behind the status.
    """

    name: str
    status: str
    detail: str


def _num(x: Any) -> float | None:
    if isinstance(x, int | float) and not isinstance(x, bool) and math.isfinite(x):
        return float(x)
    return None


#: the ATE metrics of a table: ``se3`` (Table I, the shape) or ``none`` (in E, the absolute
#: error a user of the output sees): (run metric, GPS metric of the sequence, description)
ATE_KEYS: dict[str, tuple[str, str, str]] = {
    "se3": ("ate_rmse_m", "gps_ate_rmse_m", "SE(3)-aligned RMSE"),
    "none": ("ate_rmse_unaligned_m", "gps_ate_rmse_unaligned_m",
             "RMSE in E without any alignment"),
}


#: the footnote of an ATE cell whose SE(3) alignment fell back to 4-DoF
#: (:func:`gpsvwo.alignment.align_for_ate`)
FALLBACK_NOTE = ("4-DoF-aligned (yaw + translation): the geometry leaves the SE(3) "
                 "alignment's rotation about the direction of travel undetermined "
                 "(docs/evaluation.md)")


#: where ``results.json`` keeps the goals of each alignment
GOALS_KEY: dict[str, str] = {"se3": "goals", "none": "goals_in_E"}


def _ate_keys(alignment: str) -> tuple[str, str, str]:
    if alignment not in ATE_KEYS:
        raise ConfigError(f"bench: alignment must be one of {sorted(ATE_KEYS)}, "
                          f"got {alignment!r}")
    return ATE_KEYS[alignment]


class _Index:
    """Lookups over a results dict: ATE per (sequence, backend, variant), failures, ..."""

    def __init__(self, results: Mapping[str, Any], alignment: str = "se3") -> None:
        self.ate_key, self.gps_key, _ = _ate_keys(alignment)
        self.sequences: list[Mapping[str, Any]] = list(results.get("sequences") or [])
        self.runs: dict[tuple[str, str, str], Mapping[str, Any]] = {
            (str(r["sequence"]), str(r["backend"]), str(r["variant"])): r
            for r in results.get("runs") or []}
        self.backends: list[str] = list(results.get("backends") or
                                        dict.fromkeys(k[1] for k in self.runs))
        self.variants: list[str] = list(results.get("variants") or
                                        dict.fromkeys(k[2] for k in self.runs))

    def run(self, sid: str, backend: str, variant: str) -> Mapping[str, Any] | None:
        return self.runs.get((sid, backend, variant))

    def ate(self, sid: str, backend: str, variant: str) -> float | None:
        r = self.run(sid, backend, variant)
        if r is None or r.get("status") != "ok":
            return None
        return _num((r.get("metrics") or {}).get(self.ate_key))

    def gps(self, seq: Mapping[str, Any]) -> float | None:
        v = _num(seq.get(self.gps_key))
        if v is None:  # fall back on a run's own GPS ATE
            for (sid, _, _), r in self.runs.items():
                if sid == seq["id"] and r.get("status") == "ok":
                    v = _num((r.get("metrics") or {}).get(self.gps_key))
                    if v is not None:
                        break
        return v

    def requested(self, backend: str, variant: str) -> bool:
        return backend in self.backends and variant in self.variants


def _complete(pairs: Iterable[tuple[float | None, float | None]]) -> list[tuple[float, float]]:
    return [(a, b) for a, b in pairs if a is not None and b is not None]


def _ratio_of_means(pairs: Iterable[tuple[float | None, float | None]]) -> float | None:
    """mean(b) / mean(a) over the pairs where both are present (None when there are none)."""
    both = _complete(pairs)
    if not both:
        return None
    den = sum(a for a, _ in both)
    return None if den <= 0 else sum(b for _, b in both) / den


def _mean(xs: Iterable[float | None]) -> tuple[float | None, int]:
    vals = [x for x in xs if x is not None]
    return (sum(vals) / len(vals) if vals else None), len(vals)


def _goal_rows(ix: _Index) -> tuple[list[Mapping[str, Any]], str]:
    sim = [s for s in ix.sequences if not s.get("real")]
    if sim:
        return sim, f"{len(sim)} simulated sequence{'s' if len(sim) != 1 else ''}"
    # real rows: those without ground truth cannot count for or against an ATE goal
    rows = [s for s in ix.sequences if s.get("gps_ate_error") != "no ground truth"]
    return rows, f"{len(rows)} sequence{'s' if len(rows) != 1 else ''} with ground truth"


def evaluate_goals(results: Mapping[str, Any], alignment: str = "se3") -> list[GoalCheck]:
    """The issue's goals, checked honestly on ``results`` (simulated rows, else all rows).

    ``alignment`` chooses the ATE: ``se3`` (Table I, the default) or ``none`` (in E, against
    the GPS fixes' own error in E; ``VWO`` is then the odometry placed in E by the initial
    alignment).

    * the mean ATE ratio GPS-VWO / GPS (mean of GPS-VWO over mean of GPS, as the paper's
      0.48) is at most 0.4, for every requested back-end;
    * GPS-VWO < GPS-VWO-fixed < VWO on every sequence, for every back-end that ran all three;
    * the smoother's GPS-VWO ATE is at most the filter's on every sequence;
    * the suite itself: at least 6 simulated sequences of 2-12 km with an outage case and a
      noisy-GPS case (not evaluated on a set without simulated sequences).

    A failed run needed by a goal makes it ``missed``; a goal whose runs were not requested
    is ``not evaluated``.
    """
    ix = _Index(results, alignment)
    rows, where = _goal_rows(ix)
    goals: list[GoalCheck] = []

    # 1. mean ratio
    name = f"mean ATE ratio GPS-VWO / GPS <= {GOAL_RATIO} (paper {PAPER_RATIO})"
    parts, ok = [], True
    backends = [b for b in ix.backends if ix.requested(b, "gps-vwo")]
    for b in backends:
        pairs = [(ix.gps(s), ix.ate(str(s["id"]), b, "gps-vwo")) for s in rows]
        n_failed = sum(1 for _, e in pairs if e is None)
        ratio = _ratio_of_means(pairs)
        if n_failed or ratio is None:
            ok = False
            parts.append(f"{b}: failed on {n_failed} of {len(rows)}")
            continue
        ok &= ratio <= GOAL_RATIO
        parts.append(f"{b} {ratio:.2f}")
    if not backends or not rows:
        goals.append(GoalCheck(name, "not evaluated", "no GPS-VWO run"))
    else:
        goals.append(GoalCheck(name, "met" if ok else "missed", "; ".join(parts) + f" ({where})"))

    # 2. ordering
    name = "GPS-VWO < GPS-VWO-fixed < VWO on every sequence"
    full = [b for b in ix.backends if all(ix.requested(b, v) for v in VARIANTS)]
    if not full or not rows:
        goals.append(GoalCheck(name, "not evaluated", "needs all three variants"))
    else:
        parts, ok = [], True
        for b in full:
            bad: list[str] = []
            for s in rows:
                sid = str(s["id"])
                a, f, w = (ix.ate(sid, b, "gps-vwo"), ix.ate(sid, b, "gps-vwo-fixed"),
                           ix.ate(sid, b, "vwo"))
                if a is None or f is None or w is None or not a < f < w:
                    bad.append(sid)
            ok &= not bad
            parts.append(f"{b} {len(rows) - len(bad)}/{len(rows)}"
                         + (f" (not on {', '.join(bad)})" if bad else ""))
        goals.append(GoalCheck(name, "met" if ok else "missed", "; ".join(parts)))

    # 3. smoother <= filter
    name = "smoother <= filter (GPS-VWO ATE on every sequence)"
    if not (ix.requested("smoother", "gps-vwo") and ix.requested("msckf", "gps-vwo")) or not rows:
        goals.append(GoalCheck(name, "not evaluated", "needs GPS-VWO on both msckf and "
                               "smoother"))
    else:
        worse: list[str] = []
        failed: list[str] = []
        for s in rows:
            sid = str(s["id"])
            sm, fi = ix.ate(sid, "smoother", "gps-vwo"), ix.ate(sid, "msckf", "gps-vwo")
            if sm is None or fi is None:
                failed.append(sid)
            elif sm > fi:
                worse.append(sid)
        detail = f"{len(rows) - len(worse) - len(failed)}/{len(rows)}"
        if worse:
            detail += f"; smoother worse on {', '.join(worse)}"
        if failed:
            detail += f"; failed on {', '.join(failed)}"
        goals.append(GoalCheck(name, "missed" if worse or failed else "met", detail))

    # 4. the suite
    name = (f"suite: >= {SUITE_MIN_SEQUENCES} simulated sequences of {SUITE_KM[0]:.0f}-"
            f"{SUITE_KM[1]:.0f} km with outage and noisy-GPS cases")
    sim = [s for s in ix.sequences if not s.get("real")]
    if not sim:  # a real-only set (the suite's table_real.md, real KAIST): not a suite
        goals.append(GoalCheck(name, "not evaluated", "no simulated sequence"))
        return goals
    kms = [_num(s.get("length_km")) for s in sim]
    in_range = sum(1 for k in kms if k is not None and SUITE_KM[0] <= k <= SUITE_KM[1])
    outage = any(s.get("outages_ns") for s in sim)
    noisy = any(s.get("scenario") == "noisy-gps" or (_num(s.get("gps_ate_rmse_m")) or 0) >= 15
                for s in sim)
    ok = in_range >= SUITE_MIN_SEQUENCES and in_range == len(sim) and outage and noisy
    goals.append(GoalCheck(name, "met" if ok else "missed",
                           f"{len(sim)} simulated, {in_range} of {SUITE_KM[0]:.0f}-"
                           f"{SUITE_KM[1]:.0f} km, outage case {'yes' if outage else 'no'}, "
                           f"noisy-GPS case {'yes' if noisy else 'no'}"))
    return goals


def _fmt(x: float | None, fmt: str = ".2f") -> str:
    return "–" if x is None else f"{x:{fmt}}"


def build_table(results: Mapping[str, Any], alignment: str = "se3") -> str:
    """The Markdown table of a results set, shaped like the paper's Table I.

    ``alignment``: ``se3`` (the default, Table I) or ``none`` (every ATE in E without
    alignment, the GPS's too; its goals are ``results["goals_in_E"]`` when present).

    Columns: ID, length (km), GPS, VWO, GPS-VWO-fixed, GPS-VWO (msckf), GPS-VWO (smoother)
    (any further back-end gets its own GPS-VWO column, and the non-primary back-ends' VWO and
    GPS-VWO-fixed runs get theirs), then per requested back-end the median ms per frame and
    the realtime factor of its GPS-VWO run. ATE is the SE(3)-aligned RMSE in metres (4-DoF,
    with a footnote, where :func:`gpsvwo.alignment.align_for_ate` finds SE(3)
    degenerate). A failed
    run is ``× [k]`` with footnote k giving the reason; ``–`` is not run. Footer: the means,
    the means over GPS, then the mean ratio GPS-VWO / GPS and the goals (met/missed).
    """
    ix = _Index(results, alignment)
    ate_text = _ate_keys(alignment)[2]
    backends = ix.backends
    primary = "msckf" if "msckf" in backends else (backends[0] if backends else "msckf")
    notes: dict[str, int] = {}

    def cell(sid: str, b: str, v: str) -> tuple[str, float | None]:
        r = ix.run(sid, b, v)
        if r is None:
            return "–", None
        if r.get("status") != "ok" and _finished(r):
            k = notes.setdefault("finished; no ground truth, so no ATE", len(notes) + 1)
            return f"n/a [{k}]", None
        if r.get("status") != "ok":
            k = notes.setdefault(str(r.get("error") or "failed"), len(notes) + 1)
            return f"× [{k}]", None
        m = r.get("metrics") or {}
        val = _num(m.get(ix.ate_key))
        if alignment == "se3" and val is not None and m.get("ate_alignment") not in (None, "se3"):
            k = notes.setdefault(FALLBACK_NOTE, len(notes) + 1)
            return f"{_fmt(val)} [{k}]", val
        return _fmt(val), val

    def metric(sid: str, b: str, key: str) -> float | None:
        for v in ("gps-vwo", *reversed(VARIANTS)):
            r = ix.run(sid, b, v)
            if r is not None and _finished(r):
                return _num((r.get("metrics") or {}).get(key))
        return None

    Cell = tuple[str, float | None]
    ColFn = Callable[[Mapping[str, Any]], Cell]

    def ate_col(b: str, v: str) -> ColFn:
        return lambda s: cell(str(s["id"]), b, v)

    def runtime_col(b: str, key: str) -> ColFn:
        def fn(s: Mapping[str, Any]) -> Cell:
            x = metric(str(s["id"]), b, key)
            return _fmt(x, ".1f"), x
        return fn

    def gps_col(s: Mapping[str, Any]) -> Cell:
        text, val = _gps_cell(ix, s, notes)
        if alignment == "se3" and val is not None and s.get("gps_ate_alignment") not in (
                None, "se3"):
            text += f" [{notes.setdefault(FALLBACK_NOTE, len(notes) + 1)}]"
        return text, val

    cols: list[tuple[str, ColFn]] = [("GPS", gps_col)]
    for v in ("vwo", "gps-vwo-fixed"):
        cols.append((VARIANT_LABELS[v] if primary == "msckf" else _label(primary, v),
                     ate_col(primary, v)))
    gv_backends = list(BACKEND_COLUMNS) + [b for b in backends if b not in BACKEND_COLUMNS]
    for b in gv_backends:
        cols.append((_label(b, "gps-vwo"), ate_col(b, "gps-vwo")))
    for b in backends:
        if b == primary:
            continue
        for v in ("vwo", "gps-vwo-fixed"):
            if ix.requested(b, v):
                cols.append((_label(b, v), ate_col(b, v)))
    ate_cols = len(cols)
    for b in backends:
        cols.append((f"ms/frame ({b})", runtime_col(b, "ms_per_frame_median")))
    for b in backends:
        cols.append((f"× realtime ({b})", runtime_col(b, "realtime_factor")))

    header = ["ID", "length (km)"] + [c[0] for c in cols]
    lines = ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    values: list[list[float | None]] = []
    lengths: list[float | None] = []
    for s in ix.sequences:
        sid = str(s["id"])
        km = _num(s.get("length_km"))
        lengths.append(km)
        row = [sid + (" (real)" if s.get("real") else ""),
               _fmt(km, ".1f" if km is None or km >= 1 else ".2f")]
        vals = []
        for _, fn in cols:
            text, val = fn(s)
            row.append(text)
            vals.append(val)
        values.append(vals)
        lines.append("| " + " | ".join(row) + " |")
    n = len(ix.sequences)

    def mean_cell(j: int) -> str:
        m, k = _mean(v[j] for v in values)
        fmt = ".2f" if j < ate_cols else ".1f"
        return _fmt(m, fmt) + ("" if k == n or m is None else f" ({k}/{n})")

    km_mean, km_k = _mean(lengths)
    lines.append("| **mean** | " + _fmt(km_mean, ".1f" if (km_mean or 0) >= 1 else ".2f")
                 + ("" if km_k == n or km_mean is None else f" ({km_k}/{n})") + " | "
                 + " | ".join(mean_cell(j) for j in range(len(cols))) + " |")
    ratio_cells = []
    for j in range(len(cols)):
        if j >= ate_cols:
            ratio_cells.append("")
            continue
        r = _ratio_of_means([(v[0], v[j]) for v in values])
        ratio_cells.append("–" if r is None else f"{r:.2f}")
    lines.append("| **mean / GPS** | | " + " | ".join(ratio_cells) + " |")

    out = [_title(results, alignment), "", *lines, ""]
    ratios = []
    for b in gv_backends:
        if not ix.requested(b, "gps-vwo"):
            continue
        pairs = [(ix.gps(s), ix.ate(str(s["id"]), b, "gps-vwo")) for s in ix.sequences
                 if s.get("gps_ate_error") != "no ground truth"]
        both = _complete(pairs)
        failed = sum(1 for _, e in pairs if e is None)
        r_means = _ratio_of_means(pairs)
        if r_means is not None:
            r_each = sum(e / g for g, e in both) / len(both)
            txt = f"{b} **{r_means:.2f}** (mean of per-sequence ratios {r_each:.2f})"
            if failed:
                txt += f", {failed} failed"
        else:
            txt = f"{b} × (no successful run)"
        ratios.append(txt)
    if ratios:
        out.append(f"Mean ratio GPS-VWO / GPS (mean over mean, as the paper's {PAPER_RATIO}): "
                   + "; ".join(ratios) + ".")
        out.append("")
    goals = results.get(GOALS_KEY[alignment])
    checks = ([GoalCheck(**g) for g in goals] if goals else evaluate_goals(results, alignment))
    for chk in checks:
        out.append(f"- **Goal** {chk.name}: **{chk.status}** — {chk.detail}")
    out.append("")
    out.append(f"ATE: {ate_text} in metres against the ground truth"
               + (" (Table I)" if alignment == "se3" else
                  "; VWO is the odometry placed in E by its initial GPS alignment") + ". GPS: the "
               f"consumer fixes against the true antenna. VWO and GPS-VWO-fixed: the {primary} "
               "back-end. Runtime columns: the GPS-VWO run's median ms per camera frame and "
               "data seconds per wall second (all jobs shared the machine). × = failed "
               "(below), – = not run." + _tracker_note(results))
    if notes:
        out.append("")
        for msg, k in notes.items():
            out.append(f"[{k}] {msg}" if msg.startswith("finished") or msg == FALLBACK_NOTE
                       else f"[{k}] failed: {msg}")
    return "\n".join(out) + "\n"


#: How the table names the visual tracker a run used (``metrics["tracker"]``).
TRACKER_LABELS = {"sim": "the simulator's feature tracks", "klt": "KLT on the images",
                  "none": "no camera"}


def _tracker_note(results: Mapping[str, Any]) -> str:
    """`` Camera: ...`` — which visual tracker the finished runs used, with counts."""
    counts: dict[str, int] = {}
    for r in results.get("runs", []):
        t = (r.get("metrics") or {}).get("tracker")
        if isinstance(t, str) and t:
            counts[t] = counts.get(t, 0) + 1
    if not counts:
        return ""
    parts = [f"{TRACKER_LABELS.get(t, t)} ({n} run{'s' if n != 1 else ''})"
             for t, n in sorted(counts.items(), key=lambda kv: -kv[1])]
    return " Camera: " + ", ".join(parts) + "."


def _gps_cell(ix: _Index, seq: Mapping[str, Any], notes: dict[str, int]
              ) -> tuple[str, float | None]:
    v = ix.gps(seq)
    if v is not None:
        return _fmt(v), v
    if seq.get("status") not in (None, "ok"):
        k = notes.setdefault(str(seq.get("error") or "failed"), len(notes) + 1)
        return f"× [{k}]", None
    return "–", None


def _title(results: Mapping[str, Any], alignment: str = "se3") -> str:
    m = results.get("machine") or {}
    bits = [f"gpsvwo {results.get('gpsvwo_version', '?')}"]
    if results.get("started"):
        bits.append(str(results["started"])[:10])
    if m:
        bits.append(f"{m.get('cpus', '?')} CPUs {m.get('machine', '')}".strip())
    if results.get("executor"):
        bits.append(str(results["executor"]))
    what = "(Table I)" if alignment == "se3" else "in E, without alignment"
    return f"# ATE (m) of GPS, VWO, GPS-VWO-fixed and GPS-VWO {what}\n\n" + ", ".join(bits)


def format_failures(results: Mapping[str, Any]) -> str:
    """One line per failed sequence or run, for the terminal."""
    lines = []
    for s in results.get("sequences") or []:
        if s.get("status") != "ok":
            lines.append(f"  {s['id']}: {s.get('error')}")
    for r in results.get("runs") or []:
        if r.get("status") != "ok":
            lines.append(f"  {r['sequence']} {r['backend']} {r['variant']}: {r.get('error')}")
    return "\n".join(lines)


def _fmt_s(x: float) -> str:
    """``45 s``, ``2 min 05 s``."""
    x = max(0.0, float(x))
    if x < 99.5:
        return f"{x:.0f} s"
    m, sec = divmod(int(round(x)), 60)
    return f"{m} min {sec:02d} s"


class StderrProgress:
    """The bench's (and the demo's) progress on stderr: what is done, of how many, the ETA.

    On a TTY, a tqdm bar per stage whose text gives the jobs done of the total, the time
    spent, the estimated time left (:func:`eta_s`) and the last job finished. Otherwise
    (a log file, a pipe) one line per finished job::

        gpsvwo demo: run 3/7 done (msckf vwo on city, 21 s); about 1 min 05 s left in this stage
    """

    def __init__(self, name: str = "bench", tty: bool | None = None) -> None:
        self.name = name
        self.tty = sys.stderr.isatty() if tty is None else tty
        self._bar: Any = None
        self._stage: str | None = None

    def __call__(self, stage: str, done: int, total: int) -> None:
        """The ``Progress`` call: opens the stage's bar on a TTY."""
        if not self.tty:
            return
        if stage != self._stage:
            self.close()
            from tqdm import tqdm

            self._stage = stage
            self._bar = tqdm(total=total, desc=f"{self.name}: {stage}", unit=" job",
                             file=sys.stderr, leave=False,
                             bar_format="{desc} {n_fmt}/{total_fmt} |{bar}| {elapsed}"
                                        "{postfix}")
        self._bar.n = done
        self._bar.refresh()
        if done >= total:
            self.close()

    def job_done(self, stage: str, label: str, done: int, total: int, eta: float | None,
                 wall_s: float | None) -> None:
        """One job of ``stage`` finished: say which, how many of how many, the time left."""
        took = f", {_fmt_s(wall_s)}" if wall_s is not None else ""
        left = ("" if done >= total or eta is None else f"about {_fmt_s(eta)} left")
        if self.tty:
            if self._bar is not None:
                self._bar.set_postfix_str(f"{left}{'; ' if left else ''}done: {label}"
                                          f"{took}", refresh=True)
            return
        tail = f"; {left} in this stage" if left else ""
        print(f"gpsvwo {self.name}: {stage} {done}/{total} done ({label}{took}){tail}",
              file=sys.stderr, flush=True)

    def close(self) -> None:
        """Close the open bar, if any."""
        if self._bar is not None:
            self._bar.close()
        self._bar, self._stage = None, None


def stderr_progress(enabled: bool = True, name: str = "bench") -> StderrProgress | None:
    """The progress of ``gpsvwo bench`` / ``demo`` on stderr, or None when not ``enabled``.

    A tqdm bar per stage on a TTY, one line per finished job otherwise; both say how many
    jobs of how many are done and about how long the stage has left
    (:class:`StderrProgress`).
    """
    if not enabled:
        return None
    return StderrProgress(name)
