"""Scenario presets of ``gpsvwo simulate``: named overrides of the default SimulationConfig.

A preset is plain data (nested dicts), merged under the user's YAML overrides and the command
line, then validated by :func:`gpsvwo.config.from_dict`. Importing this module is cheap (no
numpy), so the CLI can list the presets for ``--help``.

A preset's **defining events** are the ones its overrides place at fixed times or with fixed
lengths: today the GPS outages (``gps.outages``, ``gps.outage_durations_s``; ``outage``
declares three). :func:`check_scenario_duration` refuses a drive too short to hold them
(:class:`~gpsvwo.errors.ScenarioDurationError`, exit 2 in the CLI) instead of simulating a
drive without them. Events given as rates (wheel-slip bursts per km, multipath jumps per
minute, random outages per km) scale with the drive and are not checked.
"""

from __future__ import annotations

import copy
from collections.abc import Mapping
from typing import Any

from gpsvwo.errors import ConfigError, ScenarioDurationError

__all__ = ["SCENARIOS", "scenario_names", "scenario_overrides", "merge_overrides",
           "scenario_config", "scenario_events", "check_scenario_duration"]

#: name -> (one-line description, overrides of the SimulationConfig defaults).
SCENARIOS: dict[str, tuple[str, dict[str, Any]]] = {
    "city": (
        "2.5 km through a street grid: turns, stops, slopes, bumps; KAIST-like GPS "
        "(ATE 6-20 m), no outage",
        {}),
    "long": (
        "11 km city drive like the longer KAIST sequences (urban28/31/37-39)",
        {"trajectory": {"length_km": 11.0}}),
    "straight": (
        "2 km straight on at a constant 10 m/s on flat, smooth road; white GPS "
        "N(0, diag(1, 1, 4)) as in the paper's simulation",
        {"trajectory": {"length_km": 2.0, "turn_probability": 0.0, "stop_probability": 0.0,
                        "speed_mps": [10.0, 10.0], "speed_variation_mps": 0.0,
                        "max_grade": 0.0, "bumps_per_km": 0.0, "roughness_deg": 0.0},
         "gps": {"model": "white"}}),
    "outage": (
        "4 km city drive with GPS outages of 20, 45 and 75 s (paper Fig. 6: at least 20 s, "
        "the longest beyond 70 s)",
        {"trajectory": {"length_km": 4.0},
         "gps": {"outage_durations_s": [20.0, 45.0, 75.0], "outage_margin_s": 45.0}}),
    "noisy-gps": (
        "5 km city drive with a poor receiver: GPS ATE about 20 m, like urban36",
        {"trajectory": {"length_km": 5.0},
         "gps": {"bias_sigma_h_m": 10.0, "bias_sigma_v_m": 12.0, "bias_tau_s": 60.0,
                 "multipath_per_min": 1.0, "multipath_m": [15.0, 60.0],
                 "reported_sigma_h_m": 6.0, "reported_sigma_v_m": 9.0}}),
}


def scenario_names() -> list[str]:
    """The preset names, ``city`` first."""
    return list(SCENARIOS)


def scenario_overrides(name: str) -> dict[str, Any]:
    """A deep copy of the overrides of preset ``name``.

    Raises:
        ConfigError: unknown preset (the message lists the valid ones).
    """
    if name not in SCENARIOS:
        raise ConfigError(f"unknown scenario '{name}'; valid: {', '.join(SCENARIOS)}")
    return copy.deepcopy(SCENARIOS[name][1])


def merge_overrides(base: Mapping[str, Any], top: Mapping[str, Any]) -> dict[str, Any]:
    """Recursive merge: mappings merge key by key, anything else in ``top`` replaces ``base``."""
    out: dict[str, Any] = copy.deepcopy(dict(base))
    for k, v in top.items():
        if isinstance(v, Mapping) and isinstance(out.get(k), Mapping):
            out[k] = merge_overrides(out[k], v)
        else:
            out[k] = copy.deepcopy(v)
    return out


def scenario_config(name: str = "city", overrides: Mapping[str, Any] | None = None,
                    **top: Any) -> Any:
    """The validated :class:`~gpsvwo.simulation.config.SimulationConfig` of a preset.

    Args:
        name: preset name.
        overrides: nested overrides applied over the preset (e.g. from a YAML file).
        top: last-word top-level values, e.g. ``seed=3``.

    Raises:
        ConfigError: unknown preset, unknown key or invalid value.
    """
    from gpsvwo.config import from_dict
    from gpsvwo.simulation.config import SimulationConfig

    data = merge_overrides(scenario_overrides(name), overrides or {})
    data = merge_overrides(data, top)
    data.setdefault("scenario", name)
    return from_dict(SimulationConfig, data)


def scenario_events(cfg: Any) -> str:
    """The defining events of a :class:`~gpsvwo.simulation.config.SimulationConfig`, in
    words (empty when it has none), e.g. ``GPS outages of 75, 45 and 20 s``."""
    gps = cfg.gps
    parts = []
    if gps.outage_durations_s:
        ds = sorted((float(d) for d in gps.outage_durations_s), reverse=True)
        parts.append(f"GPS outage{'s' if len(ds) > 1 else ''} of {_join(ds)} s (each at "
                     f"least {gps.outage_margin_s:g} s from either end of the drive and "
                     "10 s from the others)")
    if gps.outages:
        ends = ", ".join(f"{float(d):g} s at {float(a):g} s" for a, d in gps.outages)
        parts.append(f"GPS outage{'s' if len(gps.outages) > 1 else ''} of {ends}")
    return " and ".join(parts)


def _join(xs: list[float]) -> str:
    words = [f"{x:g}" for x in xs]
    return words[0] if len(words) == 1 else ", ".join(words[:-1]) + " and " + words[-1]


def check_scenario_duration(cfg: Any, duration_s: float | None = None) -> None:
    """Refuse a drive too short for the defining events of its scenario.

    Args:
        cfg: the :class:`~gpsvwo.simulation.config.SimulationConfig` (its ``scenario`` names
            the preset in the message).
        duration_s: the drive's duration, s (None: ``trajectory.duration_s``, or the
            duration of ``trajectory.length_km``, for which the route is built).

    Raises:
        ScenarioDurationError: the drive is shorter than
            :meth:`~gpsvwo.simulation.config.GpsConfig.outages_min_duration_s`; the message
            names the scenario, its events and that shortest duration.
    """
    need = cfg.gps.outages_min_duration_s()
    if need <= 0:
        return
    if duration_s is None:
        from gpsvwo.simulation.simulate import drive_duration_s

        duration_s = drive_duration_s(cfg)
    if duration_s >= need:
        return
    how = ("" if cfg.trajectory.duration_s is not None
           else f" ({cfg.trajectory.length_km:g} km)")
    raise ScenarioDurationError(
        f"scenario '{cfg.scenario}' needs a drive of at least {need:.0f} s for its "
        f"{scenario_events(cfg)}, but this drive lasts {duration_s:.0f} s{how}: give "
        f"--duration-s {need:.0f} or more, or leave the preset's length")
