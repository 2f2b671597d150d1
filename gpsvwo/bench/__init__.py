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

The package's modules follow those steps: :mod:`~gpsvwo.bench.spec` (what is asked),
:mod:`~gpsvwo.bench.jobs` (simulate, describe, run), :mod:`~gpsvwo.bench.executor` (local
processes or Dask, progress), :mod:`~gpsvwo.bench.plots`, :mod:`~gpsvwo.bench.table` (Table I
and the goals) and :mod:`~gpsvwo.bench.core` (the whole bench). Importing it is cheap (no
numpy); the jobs import what they need.
"""

from gpsvwo.bench.core import BenchReport, retable, run_bench
from gpsvwo.bench.executor import (
    Progress,
    StderrProgress,
    eta_s,
    stderr_progress,
)
from gpsvwo.bench.jobs import (
    check_sequences,
    describe_sequence,
    job_config,
    run_variant,
    simulate_sequence,
    simulation_config,
)
from gpsvwo.bench.plots import figure_title, plot_sequence
from gpsvwo.bench.spec import (
    BACKEND_COLUMNS,
    GOAL_RATIO,
    PAPER_RATIO,
    VARIANT_LABELS,
    VARIANTS,
    BackendUnavailableError,
    BenchSpec,
    SequenceSpec,
    parse_dataset_arg,
    parse_scenario_arg,
    resolve_sequences,
)
from gpsvwo.bench.table import (
    FALLBACK_NOTE,
    GoalCheck,
    build_table,
    evaluate_goals,
    format_failures,
)

__all__ = [
    "BACKEND_COLUMNS", "BenchReport", "BenchSpec", "BackendUnavailableError", "FALLBACK_NOTE",
    "GOAL_RATIO", "GoalCheck", "PAPER_RATIO", "Progress", "SequenceSpec", "StderrProgress",
    "VARIANTS", "VARIANT_LABELS", "build_table", "check_sequences", "describe_sequence",
    "eta_s", "evaluate_goals", "figure_title", "format_failures", "job_config",
    "parse_dataset_arg", "parse_scenario_arg", "plot_sequence", "resolve_sequences",
    "retable", "run_bench", "run_variant", "simulate_sequence", "simulation_config",
    "stderr_progress",
]
