"""The demo: a 1 km simulated city drive, every method on every back-end, the table and plots.

:func:`run_demo` is :func:`gpsvwo.bench.run_bench` on one feature-level ``city`` drive of
:data:`DEMO_LENGTH_KM` (seed 1; about 160 s of driving at the preset's speeds and stops)
with GPS / VWO / GPS-VWO-fixed / GPS-VWO on the msckf and the smoother. A back-end that is
not available shows as failed with its reason. The demo has no time budget: a slow machine
makes it slower, never a cell of its table fail; the progress on stderr says what is done
and about how long is left. docs/benchmarks.md ("What the demo's table says") explains
every figure it prints.
"""

from __future__ import annotations

import os
from pathlib import Path

from gpsvwo.bench import BACKEND_COLUMNS, VARIANTS, BenchReport, BenchSpec, Progress, run_bench

__all__ = ["DEMO_DOC", "DEMO_LENGTH_KM", "DEMO_OUT", "DEMO_SCENARIO", "DEMO_SEED",
           "demo_spec", "run_demo"]

#: Simulated drive of the demo, km (see docs/benchmarks.md for its duration and wall time).
DEMO_LENGTH_KM = 1.0
DEMO_SCENARIO = "city"
DEMO_SEED = 1
DEMO_OUT = Path("gpsvwo-demo")
#: Where the demo's figures are explained (the footnote it prints points there).
DEMO_DOC = "docs/benchmarks.md, section \"What the demo's table says\""


def demo_spec(out: str | os.PathLike[str] = DEMO_OUT, *, force: bool = False,
              length_km: float | None = DEMO_LENGTH_KM, duration_s: float | None = None,
              seed: int = DEMO_SEED, jobs: int | None = None) -> BenchSpec:
    """The :class:`BenchSpec` of the demo.

    Args:
        out: output folder.
        force: overwrite a previous demo (or bench) in ``out``.
        length_km: simulated drive, km (ignored when ``duration_s`` is given).
        duration_s: simulated drive, s, instead of ``length_km``.
        seed: simulation seed.
        jobs: worker processes (default: the CPU count, at most 4).
    """
    n = jobs if jobs is not None else max(1, min(4, os.cpu_count() or 1))
    return BenchSpec(out=Path(out), scenarios=(f"{DEMO_SCENARIO}:{seed}",),
                     backends=BACKEND_COLUMNS, variants=VARIANTS, jobs=n, seed=seed,
                     duration_s=duration_s,
                     length_km=None if duration_s is not None else length_km, force=force)


def run_demo(out: str | os.PathLike[str] = DEMO_OUT, *, force: bool = False,
             length_km: float | None = DEMO_LENGTH_KM, duration_s: float | None = None,
             seed: int = DEMO_SEED, jobs: int | None = None,
             progress: Progress | None = None) -> BenchReport:
    """Simulate the demo drive, run every method and write the table and plots in ``out``.

    The arguments are those of :func:`demo_spec`; ``progress`` that of
    :func:`gpsvwo.bench.run_bench`.

    Raises:
        GpsvwoError: ``out`` is not empty and ``force`` is False.
    """
    spec = demo_spec(out, force=force, length_km=length_km, duration_s=duration_s, seed=seed,
                     jobs=jobs)
    return run_bench(spec, progress=progress)
