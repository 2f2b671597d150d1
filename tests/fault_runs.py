"""Helpers of the fault tests: simulate a drive, run the pipeline on a simulated folder and
compare its live estimates with the simulator's exact ground truth (``test_faults.py``,
``test_slip.py``, ``test_interrupt.py``)."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
import yaml

from gpsvwo.pipeline import Estimator
from gpsvwo.run_config import load_config
from gpsvwo.simulation.scenarios import scenario_config
from gpsvwo.simulation.simulate import simulate
from gpsvwo.testing import faults


def white_city_drive(out: Path, duration_s: float, seed: int, *, camera: bool = True) -> Path:
    """Simulate a ``city`` drive with white GPS (the paper's Sec. V-A fixes) into ``out``;
    ``camera=False`` writes no feature file (wheel + GPS only). Returns ``out``."""
    over: dict[str, Any] = {"trajectory": {"duration_s": duration_s}, "gps": {"model": "white"}}
    if not camera:
        over["camera"] = {"enabled": False}
    simulate(scenario_config("city", over, seed=seed), out, images=False)
    return out


def run_against_truth(folder: Path, settings: dict[str, Any]) -> dict[str, Any]:
    """Run ``settings`` (a config mapping; E's origin is the simulation's) on ``folder``.

    Returns:
        ``t`` (s after the first data), ``t_ns``, ``status``, ``p`` and ``err`` (|p - p_true|,
        m) of every estimate in E, ``nees`` (the position error against the estimate's
        position covariance ``cov_E``, turned into E: ~χ²(3) when consistent), the run's
        ``metrics``,
        ``diag`` (its diagnostics),
        ``skipped`` (the reader's counted skips) and ``end_s`` (the ground truth's end).
    """
    o = yaml.safe_load((folder / "simulation" / "truth.yaml").read_text())["origin"]
    cfg = load_config({**settings, "dataset": {"origin_lat_lon_alt": [o["lat_deg"], o["lon_deg"],
                                                                      o["alt_m"]]}})
    rows: list[tuple[int, str, np.ndarray, np.ndarray]] = []

    def on_estimate(e: Any) -> None:
        if e.frame == "E":
            R = e.T_E_O[:3, :3]
            rows.append((e.stamp_ns, e.status.value, e.T_E_O[:3, 3].copy(),
                         R @ e.covariance[3:, 3:] @ R.T))

    res = Estimator(cfg, on_estimate=on_estimate).run(folder)
    t0 = faults.t0_ns(folder)
    g = np.loadtxt(folder / "simulation" / "ground_truth.csv", delimiter=",",
                   usecols=(0, 1, 2, 3))
    t_ns = np.array([r[0] for r in rows], dtype=np.int64)
    p = np.array([r[2] for r in rows])
    truth_p = np.column_stack([np.interp(t_ns.astype(float), g[:, 0], g[:, k])
                               for k in (1, 2, 3)])
    d = truth_p - p
    cov = np.array([r[3] for r in rows])
    nees = np.einsum("ni,ni->n", d, np.linalg.solve(cov, d[:, :, None])[:, :, 0])
    return {"t": (t_ns - t0) * 1e-9, "t_ns": t_ns, "status": np.array([r[1] for r in rows]),
            "p": p, "err": np.linalg.norm(d, axis=1), "nees": nees, "cov_E": cov,
            "metrics": res.metrics,
            "diag": res.diagnostics, "skipped": res.diagnostics["dataset_skipped"],
            "end_s": (g[-1, 0] - t0) * 1e-9}
