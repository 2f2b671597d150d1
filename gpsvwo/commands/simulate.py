"""``gpsvwo simulate``: parse the options, layer the configuration, run :func:`simulate`.

The configuration is layered from the bottom up: the defaults of
:class:`~gpsvwo.simulation.config.SimulationConfig`, the ``--scenario`` preset, the
``--config`` YAML file (SimulationConfig keys at its top level, or under ``simulation:``),
then the command-line flags (``--seed``, ``--length-km`` / ``--duration-s``,
``--gps-model``, ``--jobs``). Only this module's :func:`run` imports numpy and the simulator.
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Mapping
from pathlib import Path
from typing import Any

from gpsvwo.errors import ConfigError
from gpsvwo.simulation.scenarios import SCENARIOS, scenario_names

__all__ = ["add_arguments", "run", "config_from_args"]


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Add the options of ``gpsvwo simulate`` to ``parser`` (imports nothing heavy)."""
    presets = "; ".join(f"{k}: {v[0]}" for k, v in SCENARIOS.items())
    parser.add_argument("--scenario", default="city", choices=scenario_names(),
                        help=f"preset (default city). {presets}")
    parser.add_argument("--seed", type=int, default=None,
                        help="seed of every random choice (default 1, or the config's)")
    parser.add_argument("--images", action="store_true",
                        help="also render the Bayer PNGs of image/stereo_left (slow)")
    length = parser.add_mutually_exclusive_group()
    length.add_argument("--duration-s", type=float, default=None, metavar="S",
                        help="drive this long (s), overriding the preset's length")
    length.add_argument("--length-km", type=float, default=None, metavar="K",
                        help="drive this far (km), overriding the preset's length")
    parser.add_argument("--config", metavar="FILE",
                        help="YAML file of SimulationConfig overrides (see docs/simulation.md)")
    parser.add_argument("--gps-model", choices=["white", "kaist"], default=None,
                        help="consumer-GPS noise model (default: the preset's)")
    parser.add_argument("--jobs", type=int, default=None, metavar="N",
                        help="worker processes for features and images (default 2)")
    parser.add_argument("--out", required=True, metavar="DIR",
                        help="output folder (KAIST layout); must be empty unless --force")
    parser.add_argument("--force", action="store_true",
                        help="overwrite what a previous simulation wrote in DIR")
    parser.add_argument("--no-progress", action="store_true", help="never show a progress bar")


def _read_yaml(path: str) -> Mapping[str, Any]:
    """The overrides of a YAML file: its mapping, or the mapping under its only key
    ``simulation``."""
    from gpsvwo.config import read_yaml_mapping

    p = Path(path)
    data: Mapping[str, Any] = read_yaml_mapping(p)
    if set(data) == {"simulation"}:
        data = data["simulation"]
        if not isinstance(data, Mapping):
            raise ConfigError(f"{p}: 'simulation' must be a mapping")
    return data


def config_from_args(args: argparse.Namespace) -> Any:
    """The validated :class:`SimulationConfig` of parsed ``gpsvwo simulate`` arguments.

    Raises:
        ConfigError: unknown preset, unreadable or invalid YAML, or a bad value.
    """
    from gpsvwo.simulation.scenarios import merge_overrides, scenario_config

    data: dict[str, Any] = dict(_read_yaml(args.config)) if args.config else {}
    cli: dict[str, Any] = {}
    if args.seed is not None:
        cli["seed"] = args.seed
    if args.length_km is not None:
        cli.setdefault("trajectory", {}).update(length_km=args.length_km, duration_s=None)
    if args.duration_s is not None:
        cli.setdefault("trajectory", {})["duration_s"] = args.duration_s
    if args.gps_model is not None:
        cli.setdefault("gps", {})["model"] = args.gps_model
    if args.jobs is not None:
        cli.setdefault("camera", {})["jobs"] = args.jobs
    try:
        return scenario_config(args.scenario, merge_overrides(data, cli))
    except ConfigError as e:
        where = f"{args.config}: " if args.config else ""
        raise ConfigError(f"{where}{e}") from None


class _Bar:
    """One tqdm bar on stderr that follows the stages of :func:`simulate`."""

    def __init__(self, enabled: bool) -> None:
        self.enabled = enabled and sys.stderr.isatty()
        self.bar: Any = None
        self.stage = ""

    def __call__(self, stage: str, done: int, total: int) -> None:
        if not self.enabled:
            return
        from tqdm import tqdm

        if stage != self.stage:
            self.close()
            self.stage = stage
            unit = {"camera": " frame", "images": " image"}.get(stage, " step")
            self.bar = tqdm(total=total, desc=f"simulate: {stage}", unit=unit,
                            file=sys.stderr, leave=False)
        self.bar.n = done
        self.bar.refresh()

    def close(self) -> None:
        if self.bar is not None:
            self.bar.close()
            self.bar = None


def run(args: argparse.Namespace) -> int:
    """Run ``gpsvwo simulate``; prints a summary on stdout and returns the exit code (0)."""
    from gpsvwo.commands.run import sigterm_as_interrupt
    from gpsvwo.simulation.simulate import simulate

    cfg = config_from_args(args)
    bar = _Bar(not args.no_progress and not getattr(args, "quiet", False))
    try:
        with sigterm_as_interrupt():
            report = simulate(cfg, Path(args.out), images=args.images, force=args.force,
                              progress=bar)
    except KeyboardInterrupt:
        bar.close()
        print(f"gpsvwo simulate: stopped; {args.out} is as it was (the partial drive was "
              "removed)", file=sys.stderr)
        raise
    finally:
        bar.close()
    print(report.format_text())
    return 0
