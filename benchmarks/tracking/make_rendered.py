"""Render a short simulated drive for the tracking benchmarks (as `gpsvwo simulate --images`).

    python benchmarks/tracking/make_rendered.py OUT [--seed 1] [--duration-s 30] [--scenario city]
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[2]))

from gpsvwo.simulation.scenarios import scenario_config  # noqa: E402
from gpsvwo.simulation.simulate import simulate  # noqa: E402


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("out", type=Path)
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--duration-s", type=float, default=30.0)
    ap.add_argument("--scenario", default="city")
    ap.add_argument("--force", action="store_true")
    args = ap.parse_args()
    cfg = scenario_config(args.scenario, {"trajectory": {"duration_s": args.duration_s}},
                          seed=args.seed)
    print(simulate(cfg, args.out, images=True, force=args.force).format_text())
    return 0


if __name__ == "__main__":  # the renderer's worker processes re-import this module
    sys.exit(main())
