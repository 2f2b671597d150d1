"""A bench sequence's figures: trajectories (Fig. 5), distance error (Fig. 6), yaw (Fig. 4)."""

from __future__ import annotations

import logging
import math
import time
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

from gpsvwo.bench.jobs import (
    _antenna_truth,
    _captured_warnings,
    _crop,
    _error_text,
    _load_root_config,
    _origin,
)
from gpsvwo.bench.spec import OUTAGE_MIN_S, VARIANT_LABELS, VARIANTS
from gpsvwo.errors import GpsvwoError
from gpsvwo.outputs import plain

log = logging.getLogger("gpsvwo.bench")


# --------------------------------------------------------------------------- phase 3: plots
def method_label(backend: str, variant: str) -> str:
    """A method's name in the plots and the table, e.g. ``GPS-VWO (smoother)``."""
    return f"{VARIANT_LABELS.get(variant, variant)} ({backend})"


def _read_extrinsic_csv(path: Path) -> tuple[Any, Any, Any]:
    import numpy as np

    from gpsvwo.evaluation.trajectory_io import parse_stamp_ns

    st, yaw, sig = [], [], []
    with open(path, encoding="utf-8") as fh:
        for line in fh:
            f = line.strip().split(",")
            if len(f) < 5 or not f[0][:1].isdigit():
                continue
            st.append(parse_stamp_ns(f[0]))
            yaw.append(math.radians(float(f[1])))
            sig.append(math.radians(float(f[4])))
    return (np.asarray(st, np.int64), np.asarray(yaw, np.float64),
            np.asarray(sig, np.float64))


def plot_sequence(seq: Mapping[str, Any], runs: Sequence[Mapping[str, Any]], plots_dir: str,
                  config: Any = None) -> dict[str, Any]:
    """Job: the three figures of one sequence; never raises.

    Writes ``<id>_trajectories.png`` (Fig. 5: SE(3)-aligned estimates, GPS fixes, ground
    truth), ``<id>_distance_error.png`` (Fig. 6: SE(3)-aligned distance error over time,
    GPS gaps >= 20 s shaded when there are any, GPS spikes above the methods clipped) and
    ``<id>_extrinsic_yaw.png`` (Fig. 4: yaw of ``R_E_V`` minus its initial value, ±1σ, the
    truth dotted black on simulated drives) into ``plots_dir``, in the colours of
    :mod:`gpsvwo.evaluation.palette`.

    Returns:
        ``{"sequence", "plots": [paths], "error"}``.
    """
    t0 = time.perf_counter()
    rec: dict[str, Any] = {"sequence": seq["id"], "plots": [], "error": None}
    warnings: list[str] = []
    try:
        with _captured_warnings(warnings):
            rec["plots"] = _plot(seq, runs, Path(plots_dir), _load_root_config(config))
    except Exception as e:  # noqa: BLE001 - a missing plot must not lose the table
        rec["error"] = _error_text(e)
    rec["warnings"] = warnings
    rec["wall_s"] = time.perf_counter() - t0
    return plain(rec)


def _plot(seq: Mapping[str, Any], runs: Sequence[Mapping[str, Any]], plots_dir: Path,
          cfg: Any) -> list[str]:
    from gpsvwo.datasets import open_dataset
    from gpsvwo.evaluation.ground_truth import ground_truth_in_E
    from gpsvwo.evaluation.metrics import ate, distance_error_series
    from gpsvwo.evaluation.plots import (
        plot_distance_error,
        plot_extrinsic_yaw,
        plot_trajectories,
    )
    from gpsvwo.evaluation.trajectory_io import read_tum

    if seq.get("status") != "ok" or "gt_start_ns" not in seq:
        raise GpsvwoError("no ground truth for this sequence")
    ds = open_dataset(seq["path"], cfg.dataset)
    gt = _crop(ground_truth_in_E(ds, origin=_origin(ds, cfg), utm_zone=cfg.dataset.utm_zone,
                                 utm_northern=cfg.dataset.utm_northern),
               int(seq["gt_start_ns"]), int(seq["gt_end_ns"]))
    sid = str(seq["id"])
    title = f"{sid}{' (real)' if seq.get('real') else ''}"
    gps = read_tum(seq["gps_tum"], parent="E", child="G") if seq.get("gps_tum") else None
    order = {v: i for i, v in enumerate(VARIANTS)}
    ok = sorted((r for r in runs if r.get("status") == "ok"),
                key=lambda r: (order.get(str(r["variant"]), 9), str(r["backend"])))
    aligned: dict[str, Any] = {}
    series: dict[str, Any] = {}
    if gps is not None and len(gps) >= 3:
        try:
            series["GPS"] = distance_error_series(gps, _antenna_truth(gt, seq["p_O_G"]), "se3")
        except GpsvwoError:
            pass
    curves: dict[str, Any] = {}
    for r in ok:
        label = method_label(str(r["backend"]), str(r["variant"]))
        traj_path = Path(r["out_dir"]) / "trajectory.tum"
        try:
            traj = read_tum(traj_path)
            aligned[label] = ate(traj, gt, "se3")
            series[label] = distance_error_series(traj, gt, "se3")
        except (GpsvwoError, OSError, ValueError):
            continue
        ext = Path(r["out_dir"]) / "extrinsic.csv"
        if r["variant"] != "vwo" and ext.is_file():
            t, y, s = _read_extrinsic_csv(ext)
            if t.size:
                curves[label] = (t, y, s)
    outages = [tuple(o) for o in seq.get("outages_ns") or []]
    t0 = int(seq["gt_start_ns"])
    out = [
        plot_trajectories(plots_dir / f"{sid}_trajectories.png", gt, aligned,
                          gps_xy=None if gps is None else gps.p_A_B[:, :2],
                          title=f"{title}: SE(3)-aligned trajectories (Fig. 5)"),
        plot_distance_error(plots_dir / f"{sid}_distance_error.png", series, outages=outages,
                            t0_ns=t0, title=figure_title(title, "distance error (Fig. 6)",
                                                         outages)),
        plot_extrinsic_yaw(plots_dir / f"{sid}_extrinsic_yaw.png", curves, t0_ns=t0,
                           truth_rad=seq.get("truth_yaw_rad"), outages=outages,
                           title=figure_title(title, "extrinsic yaw minus its initial value "
                                              "(Fig. 4)", outages)),
    ]
    return [str(p) for p in out]


def figure_title(name: str, what: str, outages: Sequence[Any] = ()) -> str:
    """``NAME: WHAT``, plus ``; GPS outages >= 20 s shaded`` when there is such an outage."""
    shaded = (f"; GPS outages >= {OUTAGE_MIN_S:.0f} s shaded" if len(outages) else "")
    return f"{name}: {what}{shaded}"
