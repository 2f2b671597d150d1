"""Speed of the wheel front-end: µs per wheel sample and ms per keyframe delta.

Usage: python benchmarks/frontend/wheel_speed.py [--samples N] [--out FILE]
Prints one JSON object (CPU time of this process, so a busy machine inflates it less) and,
with ``--out``, writes it with its provenance.
"""

from __future__ import annotations

import argparse
import json
import math
import time
from pathlib import Path

from gpsvwo.frontend.frontend import Frontend, FrontendConfig
from gpsvwo.frontend.wheel import WheelModel, WheelPreintegrator
from gpsvwo.provenance import PROVENANCE_KEY, provenance
from gpsvwo.types import Calibration, EncoderCalibration, WheelTicks

KAIST = EncoderCalibration(4096, 0.623479, 0.622806, 1.52439)
MS = 1_000_000


def ticks(n: int) -> list[WheelTicks]:
    out = []
    left = right = 0.0
    for k in range(n):
        v, w = 8.0 + 2.0 * math.sin(k / 500.0), 0.3 * math.sin(k / 300.0)
        left += (v - 0.5 * w * KAIST.wheelbase_m) * 0.01 / (math.pi * KAIST.left_diameter_m)
        right += (v + 0.5 * w * KAIST.wheelbase_m) * 0.01 / (math.pi * KAIST.right_diameter_m)
        out.append(WheelTicks(k * 10 * MS, int(left * 4096), int(right * 4096)))
    return out


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--samples", type=int, default=200_000)
    ap.add_argument("--out", type=Path, default=None, help="also write the JSON here")
    args = ap.parse_args()
    ms = ticks(args.samples)
    model, pre = WheelModel(KAIST), WheelPreintegrator()
    t = time.process_time()
    for k, m in enumerate(ms):
        seg = model.update(m)
        if seg is not None:
            pre.add(seg)
        if k % 10 == 0:
            pre.discard_before(m.stamp_ns - 1_000 * MS)
    us_sample = (time.process_time() - t) / len(ms) * 1e6
    te = pre.t_end_ns
    assert te is not None
    reps = 2000
    t = time.process_time()
    for _ in range(reps):
        pre.delta(te - 103 * MS, te - 3 * MS)  # a 0.1 s keyframe delta, both ends split
    ms_delta = (time.process_time() - t) / reps * 1e3
    t = time.process_time()
    for _ in range(reps):
        pre.delta_with_jacobians(te - 103 * MS, te - 3 * MS)
    ms_delta_j = (time.process_time() - t) / reps * 1e3
    fe = Frontend(Calibration(encoder=KAIST), FrontendConfig(use_camera=False))
    t = time.process_time()
    n_ev = 0
    for m in ms:
        n_ev += len(fe.process(m))
    us_driver = (time.process_time() - t) / len(ms) * 1e6
    res = {"samples": len(ms), "us_per_wheel_sample": round(us_sample, 2),
           "ms_per_keyframe_delta": round(ms_delta, 4),
           "ms_per_keyframe_delta_with_jacobians": round(ms_delta_j, 4),
           "driver_us_per_wheel_sample_incl_10hz_keyframes": round(us_driver, 2),
           "keyframes": n_ev}
    print(json.dumps(res))
    if args.out is not None:
        res = {PROVENANCE_KEY: provenance({"args": vars(args), "frontend": fe.config}), **res}
        args.out.parent.mkdir(parents=True, exist_ok=True)
        args.out.write_text(json.dumps(res, indent=2) + "\n", encoding="utf-8")


if __name__ == "__main__":
    main()
