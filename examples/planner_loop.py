"""A planner consuming pose estimates as they come: ``Estimator.feed`` + ``on_estimate``.

A robot's sensor drivers would call ``estimator.feed(measurement)`` from their callbacks;
here a recorded data set stands in for them, its measurements delivered with a small random
delay per sensor message (as a real system would see them: slightly out of order across
sensors). The estimator puts them back in order (``run.reorder_window_s``) and calls the
planner with every new estimate.

    python examples/planner_loop.py                    # the sample shipped with gpsvwo
    python examples/planner_loop.py DATASET --seconds 120 --backend smoother
"""

from __future__ import annotations

import argparse
import math
import random
import sys
from collections.abc import Iterator, Sequence

import numpy as np

import gpsvwo


class Planner:
    """Keeps the newest usable pose and reports it every ``report_every_s`` of data.

    Only estimates in E (after the GPS alignment) are used for planning: before it, the
    pose is in the odometry frame V, whose heading relative to East-North is unknown.
    """

    def __init__(self, report_every_s: float = 5.0) -> None:
        self.pose: gpsvwo.Estimate | None = None
        self.received = 0
        self.statuses: list[gpsvwo.EstimateStatus] = []
        self._every_ns = int(report_every_s * 1e9)
        self._next_report_ns: int | None = None
        self._t0: int | None = None

    def on_estimate(self, est: gpsvwo.Estimate) -> None:
        """Called by the estimator with every new estimate, in stamp order."""
        self.received += 1
        if self._t0 is None:
            self._t0 = est.stamp_ns
        if not self.statuses or self.statuses[-1] is not est.status:
            self.statuses.append(est.status)
            print(f"status -> {est.status.name} at t={self._t(est):.1f} s")
        if est.status in (gpsvwo.EstimateStatus.GPS_ALIGNED, gpsvwo.EstimateStatus.DEGRADED):
            self.pose = est
            if self._next_report_ns is None or est.stamp_ns >= self._next_report_ns:
                self._next_report_ns = est.stamp_ns + self._every_ns
                self.report(est)

    def _t(self, est: gpsvwo.Estimate) -> float:
        return 0.0 if self._t0 is None else (est.stamp_ns - self._t0) * 1e-9

    def report(self, est: gpsvwo.Estimate) -> None:
        """What a planner would do with a pose: here, print it and its uncertainty."""
        x, y, _ = est.p_E_O
        heading = math.degrees(math.atan2(est.R_E_O[1, 0], est.R_E_O[0, 0]))
        sigma_xy = math.sqrt(max(0.0, float(np.trace(est.covariance[3:5, 3:5]))))
        print(f"  t={self._t(est):5.1f} s  east {x:8.2f} m  north {y:8.2f} m  "
              f"heading {heading:7.2f} deg  sigma_xy {sigma_xy:.2f} m  "
              f"extrinsic yaw {math.degrees(est.yaw_E_V_rad):7.2f} "
              f"+- {math.degrees(est.yaw_sigma_rad):.2f} deg")


def jittered(stream: Iterator[gpsvwo.Measurement], max_delay_s: float,
             seed: int = 0) -> Iterator[gpsvwo.Measurement]:
    """Deliver ``stream`` as sensors would: each message delayed by up to ``max_delay_s``."""
    rng = random.Random(seed)
    pending: list[tuple[float, int, gpsvwo.Measurement]] = []
    import heapq

    for i, m in enumerate(stream):
        now = m.stamp_ns * 1e-9
        heapq.heappush(pending, (now + rng.uniform(0.0, max_delay_s), i, m))
        while pending and pending[0][0] <= now:
            yield heapq.heappop(pending)[2]
    while pending:
        yield heapq.heappop(pending)[2]


def main(argv: Sequence[str] | None = None) -> int:
    """Stream a data set through the estimator and print what the planner sees."""
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("dataset", nargs="?", default=str(gpsvwo.sample_dataset_path()))
    ap.add_argument("--seconds", type=float, default=90.0, help="data to stream, s")
    ap.add_argument("--backend", choices=("msckf", "smoother"), default="msckf")
    ap.add_argument("--jitter-s", type=float, default=0.05,
                    help="largest delivery delay per message, s (< run.reorder_window_s)")
    ap.add_argument("--report-every-s", type=float, default=5.0)
    args = ap.parse_args(argv)

    config = gpsvwo.load_config({"backend": args.backend,
                                 "run": {"reorder_window_s": 0.1}})
    planner = Planner(args.report_every_s)
    estimator = gpsvwo.Estimator(config, on_estimate=planner.on_estimate)
    try:
        dataset = gpsvwo.open_dataset(args.dataset, config.dataset)
        estimator.start(dataset)
        t0: int | None = None
        for m in jittered(estimator.measurements(dataset), args.jitter_s):
            t0 = m.stamp_ns if t0 is None else t0
            if m.stamp_ns - t0 > args.seconds * 1e9:
                break
            estimator.feed(m)          # returns the new estimate too, or None
        estimator.finish()
    except gpsvwo.GpsvwoError as e:
        print(f"planner_loop: {e}", file=sys.stderr)
        return 1
    reorder = estimator.diagnostics()["reorder"]
    print(f"estimates received: {planner.received}; final status "
          f"{estimator.status().name}; reorder buffer: at most {reorder['max_depth']} "
          f"messages held, {reorder['late_dropped']} dropped as too late")
    return 0 if planner.pose is not None else 1


if __name__ == "__main__":
    sys.exit(main())
