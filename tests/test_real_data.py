"""Short pipeline runs on the real recordings in ../shared/data (skipped when absent).

The long runs and their figures are in benchmarks/real/ (see benchmarks/README.md); these
check in well under a minute that the pipeline still works on real data:

* Plaza1 (real wheel odometry, RTK truth, GPS = truth + N(0, diag(1, 1, 4)) m²), the first
  300 s without a camera: GPS-VWO well below the GPS ATE;
* the Husky bag (real consumer GPS, wheel odometry twist, no truth), the first 120 s through
  ``gpsvwo run``: it finishes, fuses fixes and the extrinsic yaw is finite.
"""

from __future__ import annotations

import dataclasses
import importlib.util
import json
import math
from pathlib import Path

import pytest
from conftest import REPO, shared_data

from gpsvwo.run_config import Config, TrackerKind


def _load(path: Path, name: str):
    spec = importlib.util.spec_from_file_location(name, path)
    assert spec is not None and spec.loader is not None
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def _no_camera(variant: str = "gps-vwo", **run) -> Config:
    from gpsvwo.backends.base import Variant

    cfg = Config()
    return dataclasses.replace(
        cfg, frontend=dataclasses.replace(cfg.frontend, use_camera=False),
        tracker=TrackerKind.NONE, msckf=dataclasses.replace(cfg.msckf, variant=Variant(variant)),
        run=dataclasses.replace(cfg.run, **run))


@pytest.fixture(scope="module")
def plaza1_300s(tmp_path_factory) -> Path:
    folder = shared_data("plaza1_wheel")
    conv = _load(REPO / "benchmarks" / "real" / "plaza1_to_kaist.py", "plaza1_to_kaist")
    out = tmp_path_factory.mktemp("plaza1") / "plaza1_300s"
    conv.convert(out, duration_s=300.0, seed=0, folder=folder)
    return out


@pytest.mark.slow
def test_plaza1_gps_vwo_beats_gps(plaza1_300s):
    from gpsvwo.pipeline import Estimator

    res = Estimator(_no_camera("gps-vwo")).run(plaza1_300s)
    m = res.metrics
    assert m["gps_fixes_used"] > 500                       # ~1000 of 1500 fixes
    assert m["gps_ate_rmse_m"] > 1.5                       # N(0, diag(1,1,4)): ~2.4 m
    # real odometry + GPS: several times below the GPS (full 1933 s run: 0.51 vs 2.44 m)
    assert m["ate_rmse_m"] < 0.5 * m["gps_ate_rmse_m"]
    assert abs(m["final_yaw_error_deg"]) < 10.0


def test_husky_bag_first_120s_through_the_cli(tmp_path, capsys):
    bag = shared_data("husky_robot_localization", "test1.bag")
    from gpsvwo.cli import main

    out = tmp_path / "husky"
    assert main(["run", str(bag), "--no-camera", "--max-seconds", "120", "--no-progress",
                 "--out", str(out)]) == 0
    m = json.loads((out / "metrics.json").read_text())
    assert m["gps_fixes_used"] > 0
    assert m["poses"] > 1000                                # 10 Hz for 120 s
    rows = (out / "extrinsic.csv").read_text().splitlines()[1:]
    assert rows
    yaw = [float(r.split(",")[1]) for r in rows]
    assert all(math.isfinite(y) for y in yaw)
    assert math.isfinite(float(rows[-1].split(",")[4]))    # the yaw sigma
    assert "GPS fixes used" in capsys.readouterr().out
