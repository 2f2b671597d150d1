"""How far residual errors tilt an SE(3) alignment on nearly straight drives, by conditioning.

The ATE keeps its SE(3) alignment when ``kappa = rho_perp / rmse_se3 >= 5``
(``gpsvwo.alignment.SE3_MIN_CONDITIONING``, docs/evaluation.md). This Monte Carlo
draws nearly straight drives (20-300 m, 30-400 poses, a sideways and vertical sway of
1 cm to 30 m RMS) and estimates that are the truth plus 1 m RMS of error (a random mix of
white noise and a random-walk drift), so the true alignment is the identity. It reports the
tilt of the SE(3) alignment (the angle by which its rotation moves the vertical) per band of
kappa, and whether ``kappa`` times the tilt stays near the bound 1 rad.

    python benchmarks/evaluation/se3_conditioning.py [--trials 4000] [--seed 0] [--out FILE]
"""

from __future__ import annotations

import argparse
import json
import math
from pathlib import Path

import numpy as np

from gpsvwo.alignment import SE3_MIN_CONDITIONING, align_for_ate, align_se3
from gpsvwo.provenance import PROVENANCE_KEY, provenance

BANDS = [(0.0, 1.0), (1.0, 2.0), (2.0, 3.0), (3.0, 5.0), (5.0, 10.0), (10.0, math.inf)]


def trial(rng: np.random.Generator) -> tuple[float, float]:
    """One drive: (kappa of align_for_ate, tilt of the plain SE(3) alignment, deg)."""
    n = int(rng.integers(30, 400))
    length = rng.uniform(20.0, 300.0)
    s = np.linspace(0.0, length, n)
    rho = 10.0 ** rng.uniform(-2.0, 1.5)
    mix = rng.uniform(0.0, 1.0)
    side = np.sin(np.pi * s / length * rng.uniform(0.5, 2.0) + rng.uniform(0.0, 6.0))
    up = np.cos(np.pi * s / length * rng.uniform(0.5, 2.0) + rng.uniform(0.0, 6.0))
    off = np.stack([mix * side, (1.0 - mix) * up], axis=1)
    off -= off.mean(axis=0)
    off *= rho / math.sqrt(float(np.mean(np.sum(off ** 2, axis=1))))
    ref = np.stack([s, off[:, 0], off[:, 1]], axis=1)
    b = rng.uniform(0.0, 1.0)
    drift = np.cumsum(rng.standard_normal((n, 3)), axis=0)
    drift -= drift.mean(axis=0)
    drift /= math.sqrt(float(np.mean(np.sum(drift ** 2, axis=1))))
    est = ref + b * drift + (1.0 - b) * rng.standard_normal((n, 3)) / math.sqrt(3.0)
    R = align_se3(est, ref).R
    kappa = align_for_ate(est, ref)[1].conditioning
    return float(kappa if kappa is not None else 0.0), math.degrees(
        math.acos(max(-1.0, min(1.0, float(R[2, 2])))))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--trials", type=int, default=4000)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--out", type=Path, default=None, help="write the table as JSON")
    args = ap.parse_args()
    rng = np.random.default_rng(args.seed)
    rows = np.array([trial(rng) for _ in range(args.trials)])
    k, tilt = rows[:, 0], rows[:, 1]
    bands = []
    for lo, hi in BANDS:
        m = (k >= lo) & (k < hi)
        if not m.any():
            continue
        band = {"kappa_from": lo, "kappa_to": None if math.isinf(hi) else hi,
                "drives": int(m.sum()), "tilt_median_deg": float(np.median(tilt[m])),
                "tilt_p95_deg": float(np.percentile(tilt[m], 95)),
                "tilt_max_deg": float(tilt[m].max())}
        bands.append(band)
        print(f"kappa {lo:>4g}-{hi:<4g} {band['drives']:5d} drives  tilt median "
              f"{band['tilt_median_deg']:6.2f}  p95 {band['tilt_p95_deg']:6.2f}  max "
              f"{band['tilt_max_deg']:6.2f} deg")
    kept = k >= SE3_MIN_CONDITIONING
    summary = {PROVENANCE_KEY: provenance({"args": vars(args)}),
               "trials": args.trials, "seed": args.seed, "threshold": SE3_MIN_CONDITIONING,
               "kept": int(kept.sum()),
               "kept_tilt_p95_deg": float(np.percentile(tilt[kept], 95)),
               "kept_tilt_p99_deg": float(np.percentile(tilt[kept], 99)),
               "kept_tilt_max_deg": float(tilt[kept].max()),
               "max_kappa_times_tilt_rad": float(np.max(k[k >= 1] * np.radians(tilt[k >= 1]))),
               "bands": bands}
    print(f"kept SE(3) (kappa >= {SE3_MIN_CONDITIONING:g}): {summary['kept']} drives, tilt p95 "
          f"{summary['kept_tilt_p95_deg']:.2f}, p99 {summary['kept_tilt_p99_deg']:.2f}, max "
          f"{summary['kept_tilt_max_deg']:.2f} deg; max kappa * tilt "
          f"{summary['max_kappa_times_tilt_rad']:.2f} rad")
    if args.out is not None:
        args.out.write_text(json.dumps(summary, indent=2) + "\n", encoding="utf-8")


if __name__ == "__main__":
    main()
