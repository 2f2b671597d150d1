"""Where the bench's jobs run (local processes or Dask distributed) and how progress is shown."""

from __future__ import annotations

import logging
import os
import sys
import time
from collections.abc import Callable, Mapping, Sequence
from typing import Any

from gpsvwo.bench.jobs import _error_text, _RunJob, simulation_config
from gpsvwo.bench.spec import SequenceSpec
from gpsvwo.bench.table import _num
from gpsvwo.errors import ConfigError, GpsvwoError

log = logging.getLogger("gpsvwo.bench")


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


class Pace:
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
        pace = Pace([1.0] * total if weights is None else weights, self.jobs)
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
