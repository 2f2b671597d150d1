"""The demo: a short simulated city drive, every method on every back-end, the table and plots.

:func:`run_demo` is :func:`gpsvwo.bench.run_bench` on one feature-level ``city`` drive of
:data:`DEMO_DURATION_S` seconds (seed 1) with GPS / VWO / GPS-VWO-fixed / GPS-VWO on the msckf
and the smoother. A back-end that is not available shows as failed with its reason. The
default duration keeps the whole demo within 2 minutes of wall time on 2 cores; a time
budget of :data:`DEMO_TIME_BUDGET_S` on the runs bounds it when the machine (or a back-end)
is slower: a run still going then is stopped and shown as failed, with the reason.
"""

from __future__ import annotations

import os
from pathlib import Path

from gpsvwo.bench import BACKEND_COLUMNS, VARIANTS, BenchReport, BenchSpec, Progress, run_bench

__all__ = ["DEMO_DURATION_S", "DEMO_OUT", "DEMO_SCENARIO", "DEMO_SEED", "DEMO_TIME_BUDGET_S",
           "demo_spec", "run_demo"]

#: Simulated drive length of the demo, s (see docs/benchmarks.md for the measured wall time).
DEMO_DURATION_S = 60.0
DEMO_SCENARIO = "city"
DEMO_SEED = 1
DEMO_OUT = Path("gpsvwo-demo")
#: Wall-time budget of the demo's runs, s (simulation, start-up and plots take ~10 s more).
DEMO_TIME_BUDGET_S = 100.0


def demo_spec(out: str | os.PathLike[str] = DEMO_OUT, *, force: bool = False,
              duration_s: float = DEMO_DURATION_S, seed: int = DEMO_SEED,
              jobs: int | None = None,
              time_budget_s: float | None = DEMO_TIME_BUDGET_S) -> BenchSpec:
    """The :class:`BenchSpec` of the demo.

    Args:
        out: output folder.
        force: overwrite a previous demo (or bench) in ``out``.
        duration_s: simulated drive, s.
        seed: simulation seed.
        jobs: worker processes (default: the CPU count, at most 4).
        time_budget_s: wall-time budget of the runs, s (None: unlimited).
    """
    n = jobs if jobs is not None else max(1, min(4, os.cpu_count() or 1))
    return BenchSpec(out=Path(out), scenarios=(f"{DEMO_SCENARIO}:{seed}",),
                     backends=BACKEND_COLUMNS, variants=VARIANTS, jobs=n, seed=seed,
                     duration_s=duration_s, force=force, time_budget_s=time_budget_s)


def run_demo(out: str | os.PathLike[str] = DEMO_OUT, *, force: bool = False,
             duration_s: float = DEMO_DURATION_S, seed: int = DEMO_SEED,
             jobs: int | None = None, time_budget_s: float | None = DEMO_TIME_BUDGET_S,
             progress: Progress | None = None) -> BenchReport:
    """Simulate the demo drive, run every method and write the table and plots in ``out``.

    The arguments are those of :func:`demo_spec`; ``progress`` that of
    :func:`gpsvwo.bench.run_bench`.

    Raises:
        GpsvwoError: ``out`` is not empty and ``force`` is False.
    """
    spec = demo_spec(out, force=force, duration_s=duration_s, seed=seed, jobs=jobs,
                     time_budget_s=time_budget_s)
    return run_bench(spec, progress=progress)
