"""Switch back-ends from the configuration alone: the same run with the MSCKF, then the
GTSAM fixed-lag smoother.

Nothing in the code names a back-end: the YAML below does (``backend:``). The variant and the
sections both back-ends use (``init``, ``gps``, ``recovery``, ``visual``) are top-level keys,
so both runs use the same ones by construction; each back-end also reads its own section
(``msckf:``, ``smoother:``). A config file passed as argument replaces the built-in text.

    python examples/switch_backends.py                   # the shipped sample, 75 s
    python examples/switch_backends.py my_config.yaml --dataset DATASET
"""

from __future__ import annotations

import argparse
import dataclasses
import sys
from collections.abc import Sequence
from pathlib import Path

import yaml

import gpsvwo

CONFIG = """
backend: msckf            # overridden below: msckf, then smoother
variant: gps-vwo          # the paper: 1-DoF extrinsic yaw estimated online (both back-ends)
tracker: auto             # KLT on images, the simulator's features, or wheel + GPS only
msckf:
  max_clones: 11
smoother:
  lag_s: 1.1
run:
  max_seconds: 75.0
"""


def main(argv: Sequence[str] | None = None) -> int:
    """Run every back-end on one data set, configured by one YAML text."""
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("config", nargs="?", type=Path, help="YAML config (default: built in)")
    ap.add_argument("--dataset", default=str(gpsvwo.sample_dataset_path()))
    args = ap.parse_args(argv)
    try:
        base = gpsvwo.load_config(args.config if args.config else yaml.safe_load(CONFIG))
        dataset = gpsvwo.open_dataset(args.dataset, base.dataset)
        rows = []
        for backend in ("msckf", "smoother"):
            cfg = dataclasses.replace(base, backend=backend)   # the only change
            result = gpsvwo.Estimator(cfg).run(dataset)
            m = result.metrics
            rows.append((backend, cfg.active_variant, len(result.trajectory),
                         m.get("ate_rmse_m"), m.get("gps_ate_rmse_m"),
                         result.timings["ms_per_frame_median"]))
    except gpsvwo.GpsvwoError as e:
        print(f"switch_backends: {e}", file=sys.stderr)
        return 1

    def num(v: object) -> str:
        return f"{v:.2f}" if isinstance(v, float) else "n/a"

    print(f"{'backend':<10}{'variant':<10}{'poses':>7}{'ATE m':>9}{'GPS ATE m':>11}"
          f"{'ms/frame':>10}")
    for b, v, n, a, g, ms in rows:
        print(f"{b:<10}{v:<10}{n:>7}{num(a):>9}{num(g):>11}{num(ms):>10}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
