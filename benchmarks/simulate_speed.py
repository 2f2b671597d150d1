"""Speed of ``gpsvwo simulate``: wall time of a 10-minute drive, feature-level and with images.

Runs :func:`gpsvwo.simulation.simulate.simulate` on the ``city`` preset with
``--duration-s`` (600 s by default) once in feature-level mode and, with ``--images``, once
more rendering every frame, and writes the wall times, the time per stage, the counts and the
machine's load to a JSON file. These machines are shared: the load average is recorded with
every figure.

    python benchmarks/simulate_speed.py [--duration-s 600] [--images] [--jobs 2]
        [--seed 1] [--out benchmarks/results/simulate_speed.json]
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from gpsvwo.provenance import PROVENANCE_KEY, provenance  # noqa: E402
from gpsvwo.simulation.scenarios import scenario_config  # noqa: E402
from gpsvwo.simulation.simulate import simulate  # noqa: E402


def _run(duration_s: float, seed: int, jobs: int, images: bool) -> dict[str, Any]:
    cfg = scenario_config("city", {"trajectory": {"duration_s": duration_s},
                                   "camera": {"jobs": jobs}}, seed=seed)
    with tempfile.TemporaryDirectory(prefix="simspeed_") as tmp:
        load0 = os.getloadavg()
        t0 = time.perf_counter()
        rep = simulate(cfg, Path(tmp) / "drive", images=images)
        wall = time.perf_counter() - t0
        load1 = os.getloadavg()
        feat = Path(tmp) / "drive" / "simulation" / "features.csv"
        size = feat.stat().st_size if feat.exists() else 0
    return {
        "mode": "images" if images else "features",
        "duration_s": rep.duration_s,
        "length_km": round(rep.length_m / 1000.0, 3),
        "wall_s": round(wall, 2),
        "stages_s": {k: round(v, 2) for k, v in rep.timings_s.items()},
        "counts": rep.counts,
        "features_per_frame": round(rep.features_per_frame, 1),
        "features_csv_mb": round(size / 1e6, 1),
        "gps_ate_m": round(rep.gps_ate_m, 2),
        "load_average_before_after": [round(load0[0], 2), round(load1[0], 2)],
        "jobs": jobs,
    }


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--duration-s", type=float, default=600.0)
    ap.add_argument("--images", action="store_true", help="also time a run with images")
    ap.add_argument("--jobs", type=int, default=2)
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--out", type=Path, default=Path(__file__).resolve().parent / "results"
                    / "simulate_speed.json")
    args = ap.parse_args()
    runs: list[dict[str, Any]] = [_run(args.duration_s, args.seed, args.jobs, images=False)]
    print(json.dumps(runs[-1], indent=2), flush=True)
    if args.images:
        runs.append(_run(args.duration_s, args.seed, args.jobs, images=True))
        print(json.dumps(runs[-1], indent=2), flush=True)
    result: dict[str, Any] = {
        "benchmark": "simulate_speed",
        PROVENANCE_KEY: provenance({"args": vars(args)}),
        "runs": runs,
    }
    args.out.parent.mkdir(parents=True, exist_ok=True)
    if args.out.exists() and not args.images:
        # keep an earlier images run when only the feature-level figure is refreshed; it
        # keeps the provenance of the run that measured it (None: a file written before
        # provenance existed)
        old = json.loads(args.out.read_text())
        runs += [{**r, "from_earlier_run": r.get("from_earlier_run") or {
                     PROVENANCE_KEY: old.get(PROVENANCE_KEY), "date": old.get("date"),
                     "command": old.get("command")}}
                 for r in old.get("runs", []) if r.get("mode") == "images"]
    args.out.write_text(json.dumps(result, indent=2) + "\n")
    print(f"wrote {args.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
