"""The whole bench: the three phases, results.json, the tables (run_bench, retable)."""

from __future__ import annotations

import dataclasses
import json
import logging
import os
import platform
import shutil
import time
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from gpsvwo.bench.executor import Progress, _drive_s, _Executor, _job_weight
from gpsvwo.bench.jobs import (
    _load_root_config,
    _RunJob,
    check_sequences,
    describe_sequence,
    run_variant,
    simulate_sequence,
)
from gpsvwo.bench.plots import plot_sequence
from gpsvwo.bench.spec import _OUTPUTS, VARIANTS, BenchSpec, SequenceSpec, resolve_sequences
from gpsvwo.bench.table import GOALS_KEY, build_table, evaluate_goals
from gpsvwo.errors import GpsvwoError
from gpsvwo.outputs import plain
from gpsvwo.provenance import PROVENANCE_KEY, provenance

log = logging.getLogger("gpsvwo.bench")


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


def _run_calls(spec: BenchSpec, seqs: list[SequenceSpec], failed: set[str], config: Any
               ) -> tuple[list[tuple[Any, ...]], int]:
    """The jobs of phase 2, longest sequences first: the raw GPS row of each sequence (the
    first ``n`` calls), then every back-end x variant run, GPS-VWO first (the slowest)."""
    def est_len(s: SequenceSpec) -> float:
        return -(s.duration_s or (s.length_km or 1e3) * 1e3) if s.scenario else -1e7

    calls: list[tuple[Any, ...]] = []
    jobs: list[_RunJob] = []
    deadline = (None if spec.time_budget_s is None
                else time.time() + spec.time_budget_s)
    for s in sorted(seqs, key=est_len):
        if s.id in failed:
            continue
        calls.append((s, str(spec.out / "runs" / s.id / "gps"), config, spec.max_seconds))
        for v in sorted(spec.variants, key=lambda v: -VARIANTS.index(v)):
            for b in spec.backends:
                jobs.append(_RunJob(s.id, s.path, b, v,
                                    str(spec.out / "runs" / s.id / b / v), config,
                                    spec.max_seconds, deadline, spec.time_budget_s))
    n_desc = len(calls)
    calls.extend((j,) for j in jobs)
    return calls, n_desc


def _records(spec: BenchSpec, seqs: list[SequenceSpec], desc_and_runs: list[dict[str, Any]],
             n_desc: int, sim_error: Mapping[str, str], sim_report: Mapping[str, Any],
             config: Any) -> tuple[list[dict[str, Any]], list[dict[str, Any]]]:
    """The sequence records and the run records of phase 2, in the spec's order; a sequence
    whose simulation failed gets a failed record, and so does each of its runs."""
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
    return [seq_recs[s.id] for s in seqs], run_recs


def _spec_record(spec: BenchSpec, config: Any) -> dict[str, Any]:
    """The ``spec`` of ``results.json``."""
    return {"datasets": list(spec.datasets), "scenarios": list(spec.scenarios),
            "backends": list(spec.backends), "variants": list(spec.variants),
            "jobs": spec.jobs, "seed": spec.seed, "duration_s": spec.duration_s,
            "length_km": spec.length_km,
            "images": spec.images, "max_seconds": spec.max_seconds,
            "time_budget_s": spec.time_budget_s,
            "config": config if isinstance(config, str | type(None)) else "custom"}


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
        calls, n_desc = _run_calls(spec, seqs, set(sim_error), config)
        drive = {s.id: _drive_s(s) for s in seqs}
        desc_and_runs = ex.map(_dispatch, [(c,) for c in calls],
                               lambda c, m: _dispatch_error(c[0], m), "run", progress,
                               weights=[_job_weight(c, drive) for c in calls])
        sequences, run_recs = _records(spec, seqs, desc_and_runs, n_desc, sim_error,
                                       sim_report, config)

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
        "spec": _spec_record(spec, config),
        "backends": list(spec.backends),
        "variants": list(spec.variants),
        "sequences": sequences,
        "runs": run_recs,
        "plots": plot_recs,
    }
    _add_goals(results)
    results["wall_s"] = time.perf_counter() - wall0
    results = plain(results)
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
    return plain(out)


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
