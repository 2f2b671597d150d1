"""Is the V→E alignment's claimed yaw sigma honest? Normalized yaw errors over many drives.

For each seed the ``city`` drive and its KAIST-like GPS (the simulator's default ``kaist``
model) are generated with the simulator's own functions (only the trajectory and the GPS:
no world, no files). The initializer (:class:`gpsvwo.backends.common.gps_init.GpsAligner`, as the
MSCKF configures it from :class:`gpsvwo.backends.msckf.MsckfConfig`) is then fed the TRUE antenna
positions as the "VWO" track (VWO drifts by centimetres over 20 m, so this isolates the GPS
part) and the fixes, from several start times per drive, until ``init_min_fixes`` fixes and
``init_min_distance_m`` of travel. The yaw error divided by the claimed sigma should be
~N(0, 1): its RMS ~1, and ~95% inside ±1.96. The same is done with the white-noise
covariance (the previous initializer: no bias model, no outlier rejection, no variance
factor) and without ``gps_bias_cap_by_fix`` (the cap trusts the reported sigma, which the
``kaist`` model makes optimistic 30% of the time) for comparison.

Writes ``benchmarks/results/msckf_alignment_consistency.json``.

    python benchmarks/msckf/alignment_consistency.py [--seeds 60] [--starts-per-drive 6]
        [--min-distance-m 20]
"""

from __future__ import annotations

import argparse
import math
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))

import numpy as np  # noqa: E402
from _common import RESULTS, machine, write_json  # noqa: E402


def drive_gps(seed: int):
    from gpsvwo.simulation import sensors as sn
    from gpsvwo.simulation.scenarios import scenario_config
    from gpsvwo.simulation.trajectory import build_trajectory

    cfg = scenario_config("city", {}, seed=seed)
    ss = np.random.SeedSequence(cfg.seed)
    s_traj, _, _, s_gps, _, _ = ss.spawn(6)
    w = cfg.wheel
    traj = build_trajectory(cfg.trajectory, np.random.default_rng(s_traj),
                            road_half_width_m=cfg.world.road_half_width_m,
                            wheel_radius_m=0.25 * (w.left_diameter_m + w.right_diameter_m),
                            wheel_track_m=w.wheelbase_m)
    return sn.simulate_gps(traj, cfg.gps, traj.duration_s, np.random.default_rng(s_gps),
                           phase_ns=7_000_000)


def one_alignment(gps, i0: int, aligner) -> tuple[float, float] | None:
    from gpsvwo.backends.common.gps_init import AlignmentDeferred
    from gpsvwo.geometry import ypr_from_rot

    for i in range(i0, len(gps.stamps_ns)):
        sig = np.sqrt(np.diag(gps.cov_enu[i]))
        aligner.add(int(gps.stamps_ns[i]), gps.p_E_G_true[i], gps.p_E_G[i], sig)
        if aligner.ready():
            try:
                sol = aligner.solve()
            except AlignmentDeferred:            # a jump in progress: the filter retries
                continue
            yaw = ypr_from_rot(sol.R_E_V)[0]
            # 4-DoF: cov[2, 2] is the yaw; SE(3): yaw sigma from the right perturbation
            return float(yaw), float(math.sqrt(sol.covariance[2, 2]))
    return None


def main(argv: list[str] | None = None) -> int:
    from gpsvwo.backends.common.gps_init import GpsAligner
    from gpsvwo.backends.msckf import MsckfConfig

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", type=int, default=60)
    ap.add_argument("--starts-per-drive", type=int, default=6)
    ap.add_argument("--min-distance-m", type=float, default=None)
    args = ap.parse_args(argv)
    cfg = MsckfConfig()
    dist = cfg.init.min_distance_m if args.min_distance_m is None else args.min_distance_m
    t0 = time.perf_counter()

    def new(kind: str) -> GpsAligner:
        if kind == "white (previous)":
            return GpsAligner(cfg.init.min_fixes, dist, cfg.init.alignment,
                              cfg.init.max_tilt_sigma_deg, cfg.init.tilt_sigma_deg,
                              outlier_rejection=False, variance_factor=False)
        return GpsAligner(cfg.init.min_fixes, dist, cfg.init.alignment,
                          cfg.init.max_tilt_sigma_deg, cfg.init.tilt_sigma_deg,
                          bias_sigma_m=cfg.gps.bias.sigma if cfg.bias_enabled else None,
                          bias_tau_s=cfg.gps.bias.tau_s,
                          bias_cap_by_fix="no cap" not in kind)

    kinds = ("white (previous)", "bias model + robust (now)",
             "bias model + robust, no cap by the fix's sigma")
    rows: dict[str, list[tuple[float, float]]] = {k: [] for k in kinds}
    for seed in range(1, args.seeds + 1):
        gps = drive_gps(seed)
        n = len(gps.stamps_ns)
        for j in range(args.starts_per_drive):
            i0 = int(j * n / args.starts_per_drive)
            for k in kinds:
                r = one_alignment(gps, i0, new(k))
                if r is not None:
                    rows[k].append(r)
    out: dict = {"what": "normalized yaw error of the V->E alignment on simulated city "
                         "drives with the kaist GPS model (VWO track = truth)",
                 "command": "python benchmarks/msckf/alignment_consistency.py "
                            + " ".join(argv if argv is not None else sys.argv[1:]),
                 "machine": machine(), "min_fixes": cfg.init.min_fixes,
                 "min_distance_m": dist, "bias_model": {
                     "sigma_m": cfg.gps.bias.sigma, "tau_s": cfg.gps.bias.tau_s},
                 "results": {}}
    for k in kinds:
        a = np.asarray(rows[k])
        err = np.degrees((a[:, 0] + math.pi) % (2 * math.pi) - math.pi)
        sig = np.degrees(a[:, 1])
        z = err / sig
        res = {"n": int(a.shape[0]), "yaw_error_deg_rms": float(np.sqrt(np.mean(err**2))),
               "yaw_error_deg_abs_max": float(np.max(np.abs(err))),
               "yaw_error_deg_abs_p95": float(np.percentile(np.abs(err), 95)),
               "sigma_deg_median": float(np.median(sig)),
               "normalized_rms": float(np.sqrt(np.mean(z**2))),
               "fraction_within_1.96": float(np.mean(np.abs(z) < 1.96)),
               "fraction_within_3": float(np.mean(np.abs(z) < 3.0)),
               "normalized_abs_max": float(np.max(np.abs(z)))}
        out["results"][k] = res
        print(k, {kk: round(v, 3) for kk, v in res.items()}, flush=True)
    out["wall_s"] = time.perf_counter() - t0
    write_json(RESULTS / "msckf_alignment_consistency.json", out)
    return 0


if __name__ == "__main__":
    sys.exit(main())
