"""The empirical observability check on the running MSCKF: every case, noise-free and noisy.

Noise-free (the filter linearizes at the truth, so the information is the linearized
system's): every parameterization × V free/anchored × general/straight/still × without/with
the lever arm, on the built-in drive of :func:`gpsvwo.commands.observability.filter_check_drive`.
Noisy: yaw and 3-DoF, V free/anchored, general motion, several seeds, at the default
configuration and, for V free, with single-step GPS updates (``gps_iterations = 1``): the
information the noisy run gains along the noise-free run's unobservable directions is the
spurious information of an inconsistent linearization.

    python benchmarks/observability/filter_check.py [--duration-s 40] [--seeds 3]
        [--out benchmarks/results/observability_filter.json]

Writes the JSON and a PNG next to it (``observability_filter.png``): the extrinsic's sigma
over the drive, V free against anchored, and the singular values of every noise-free case.
"""

from __future__ import annotations

import argparse
import itertools
import json
import os
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[2]))

from gpsvwo.commands.observability import msckf_filter_check  # noqa: E402
from gpsvwo.observability.filter_check import FilterCheck  # noqa: E402
from gpsvwo.provenance import PROVENANCE_KEY, provenance  # noqa: E402

PARS = ("yaw", "pitch", "roll", "3dof")
MOTIONS = ("general", "straight", "still")



def _short(d: str) -> str:
    return d.split(":")[0]


def _row(c: FilterCheck, wall: float, **extra: Any) -> dict[str, Any]:
    out = c.summary()
    out["named_directions_short"] = [_short(d) for d in c.report.named_directions]
    out["updates"] = c.report.details.get("updates")
    out["wall_s"] = round(wall, 2)
    out.update(extra)
    return out


def _plot(path: Path, hist: dict[tuple[str, bool], FilterCheck],
          clean: list[tuple[str, FilterCheck]]) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, (ax0, ax1) = plt.subplots(1, 2, figsize=(11, 4.2))
    colors = {"yaw": "C0", "pitch": "C1", "roll": "C2", "3dof": "C3"}
    for (par, anch), c in hist.items():
        r = c.ext_sigma_history_deg / c.ext_sigma_prior_deg[None, :]
        for j in range(r.shape[1]):
            ax0.semilogy(c.t_s, r[:, j], color=colors[par], ls="-" if anch else "--",
                         lw=1.2, label=(f"{par} {'anchored' if anch else 'free'}"
                                        if j == 0 else None))
    ax0.set_xlabel("time, s")
    ax0.set_ylabel("σ(extrinsic) / prior σ")
    ax0.set_title("general drive, no lever arm, noise-free")
    ax0.legend(fontsize=7, ncol=2)
    ax0.grid(True, which="both", alpha=0.3)
    floor = 1e-9
    for i, (_label, c) in enumerate(clean):
        s = c.report.singular_values
        s = s / s[0] if s[0] > 0 else np.zeros_like(s)
        kept = s[: c.report.rank]
        lost = np.full(c.report.nullity, floor)
        ax1.semilogy(np.full(kept.size, i), kept, "o", ms=3, color="C0")
        ax1.semilogy(np.full(lost.size, i), lost, "x", ms=5, color="C3")
    ax1.set_xticks(range(len(clean)))
    ax1.set_xticklabels([lab for lab, _ in clean], rotation=90, fontsize=6)
    ax1.set_ylabel("singular value / largest (x: unobservable)")
    ax1.set_title("information the drive added (no lever arm)")
    ax1.grid(True, axis="y", which="both", alpha=0.3)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--duration-s", type=float, default=40.0)
    ap.add_argument("--seeds", type=int, default=3, help="noisy runs per case")
    ap.add_argument("--out", type=Path,
                    default=Path(__file__).resolve().parents[1] / "results"
                    / "observability_filter.json")
    a = ap.parse_args()
    t_all = time.perf_counter()
    load0 = os.getloadavg()
    clean_rows, noisy_rows = [], []
    hist: dict[tuple[str, bool], FilterCheck] = {}
    clean_plot: list[tuple[str, FilterCheck]] = []
    null_of: dict[tuple[str, bool], np.ndarray] = {}
    for lever, par, anch, mot in itertools.product((False, True), PARS, (False, True),
                                                   MOTIONS):
        t0 = time.perf_counter()
        c = msckf_filter_check(par, anchored=anch, motion=mot, lever_arm=lever,
                               duration_s=a.duration_s)
        wall = time.perf_counter() - t0
        clean_rows.append(_row(c, wall))
        tag = f"{par} {'anch' if anch else 'free'} {mot}"
        print(f"{'lever' if lever else '     '} {tag:22} {c.report.rank}/{c.report.dim} "
              f"{'; '.join(_short(d) for d in c.report.named_directions) or 'none'}  "
              f"var ratio {np.array2string(c.ext_variance_ratio, precision=3)}  {wall:.1f}s",
              flush=True)
        if not lever:
            clean_plot.append((tag, c))
            if mot == "general":
                hist[(par, anch)] = c
                if not anch:
                    null_of[(par, anch)] = c.report.nullspace.copy()
    variants: list[tuple[str, dict[str, Any]]] = [("default", {})]
    variants_free = variants + [("gps_iterations=1", {"gps_iterations": 1})]
    for par, anch in itertools.product(("yaw", "3dof"), (False, True)):
        for name, opts in (variants if anch else variants_free):
            for seed in range(a.seeds):
                t0 = time.perf_counter()
                c = msckf_filter_check(par, anchored=anch, noise=True, seed=seed,
                                       duration_s=a.duration_s, **opts)
                wall = time.perf_counter() - t0
                extra: dict[str, Any] = {"noise": True, "seed": seed, "variant": name}
                if not anch:
                    N = null_of[(par, False)]
                    extra["information_ratio_along_clean_nullspace"] = [
                        c.information_ratio_along(v) for v in N]
                noisy_rows.append(_row(c, wall, **extra))
                inr = extra.get("information_ratio_along_clean_nullspace", [])
                print(f"noisy {par:5} {'anch' if anch else 'free'} {name:17} seed {seed}: "
                      f"{c.report.rank}/{c.report.dim}  var ratio "
                      f"{np.array2string(c.ext_variance_ratio, precision=3)}  error "
                      f"{np.array2string(c.ext_error_deg, precision=2)} deg  info along "
                      f"clean null {np.array2string(np.asarray(inr), precision=3)}  "
                      f"{wall:.1f}s", flush=True)
    load1 = os.getloadavg()
    out = {
        PROVENANCE_KEY: provenance({"args": vars(a)}),
        "load_average_before_after": [round(load0[0], 2), round(load1[0], 2)],
        "wall_s": round(time.perf_counter() - t_all, 1),
        "method": "anchor copy of the first pose; information added = P_post^-1 - P_prior^-1 "
                  "over (first pose, extrinsic) with V free, over the extrinsic with V "
                  "anchored; p_E_V fixed at the truth (truth start)",
        "drive": {"duration_s": a.duration_s, "speed_mps": 8.0, "camera": "on except still",
                  "gps_hz": 5.0, "gps_sigma_m": [1.0, 1.0, 2.0], "keyframe_hz": 10.0,
                  "extrinsic_prior_sigma_deg": 10.0,
                  "V_free_prior": "1e3 m, 10 rad", "V_anchored_prior": "1e-6 m, 1e-6 rad"},
        "noise_free": clean_rows,
        "noisy": noisy_rows,
    }
    a.out.parent.mkdir(parents=True, exist_ok=True)
    a.out.write_text(json.dumps(out, indent=1) + "\n", encoding="utf-8")
    png = a.out.with_suffix(".png")
    _plot(png, hist, clean_plot)
    print(f"wrote {a.out} and {png} in {out['wall_s']} s")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
