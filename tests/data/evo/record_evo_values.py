"""Run evo on the trajectory pairs in this folder and record its numbers in evo_values.json.

evo is not a dependency of gpsvwo, not even for the tests: this script is run by hand, in
an environment that has evo (``python -m venv /tmp/evo && /tmp/evo/bin/pip install evo``,
then ``/tmp/evo/bin/python tests/data/evo/record_evo_values.py``), and the JSON it writes is
committed. ``tests/test_evaluation.py`` compares gpsvwo's metrics with the recorded values.
"""

from __future__ import annotations

import json
import os
import shlex
import subprocess
import sys
import tempfile
import zipfile
from pathlib import Path

HERE = Path(__file__).resolve().parent

PAIRS = {
    # evo's own test trajectories (evo repository, test/data/); see README.md here
    "fr1_xyz_rgbdslam_drift_short": ("freiburg1_xyz-rgbdslam_head.txt",
                                     "freiburg1_xyz-rgbdslam_drift_short.txt"),
    # gpsvwo's synthetic vehicle drive (make_vehicle_drive.py)
    "vehicle_drive": ("vehicle_drive_gt.tum", "vehicle_drive_est.tum"),
}

CASES = {
    "ape_none": ["evo_ape"],
    "ape_se3": ["evo_ape", "-a"],
    "ape_sim3": ["evo_ape", "-as"],
    "ape_se3_angle_deg": ["evo_ape", "-a", "-r", "angle_deg"],
    "ape_none_angle_deg": ["evo_ape", "-r", "angle_deg"],
    "rpe_1f": ["evo_rpe", "--delta", "1", "--delta_unit", "f"],
    "rpe_10f": ["evo_rpe", "--delta", "10", "--delta_unit", "f"],
    "rpe_10f_all_pairs": ["evo_rpe", "--delta", "10", "--delta_unit", "f", "--all_pairs"],
    "rpe_1f_angle_deg": ["evo_rpe", "--delta", "1", "--delta_unit", "f", "-r", "angle_deg"],
    "rpe_10f_all_pairs_angle_deg": ["evo_rpe", "--delta", "10", "--delta_unit", "f",
                                    "--all_pairs", "-r", "angle_deg"],
}


def main() -> None:
    from importlib.metadata import version

    import evo  # noqa: F401  (fails early without evo)

    bindir = Path(sys.executable).parent
    env = dict(os.environ, MPLBACKEND="Agg")
    pairs: dict[str, object] = {}
    out: dict[str, object] = {
        "evo_version": version("evo"),
        "note": "evo's statistics (stats.json of --save_results) per pair and command; "
                "run from tests/data/evo/",
        "pairs": pairs,
    }
    for pair, (ref, est) in PAIRS.items():
        results: dict[str, object] = {}
        for case, argv in CASES.items():
            with tempfile.TemporaryDirectory() as tmp:
                zpath = Path(tmp) / "r.zip"
                cmd = [argv[0], "tum", ref, est, *argv[1:]]
                subprocess.run([str(bindir / cmd[0]), *cmd[1:], "--save_results", str(zpath),
                                "--no_warnings"], cwd=HERE, env=env, check=True,
                               capture_output=True)
                with zipfile.ZipFile(zpath) as z:
                    stats = json.loads(z.read("stats.json"))
            results[case] = {"command": shlex.join(cmd), "stats": stats}
        pairs[pair] = {"reference": ref, "estimate": est, "results": results}
    (HERE / "evo_values.json").write_text(json.dumps(out, indent=2) + "\n", encoding="utf-8")


if __name__ == "__main__":
    main()
