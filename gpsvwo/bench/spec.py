"""What a bench run is asked to do: the sequences, back-ends and variants (BenchSpec)."""

from __future__ import annotations

import logging
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from gpsvwo.errors import ConfigError, GpsvwoError

log = logging.getLogger("gpsvwo.bench")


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
