"""What a run reports about itself (issue 22): sensor coverage and its warnings, the
assumptions it made (each with its source), the files it wrote, the progress bar's total, and
no false "camera disabled" warning on a feature-level simulation.

One 20 s simulated city drive (white GPS, feature-level camera) serves every run here; the
runs are short (wheel + GPS, or 8 s with the simulated camera).
"""

from __future__ import annotations

import json
import logging
import re
import shutil
from pathlib import Path

import pytest
from kaist_handmade import make_handmade

from gpsvwo.cli import main
from gpsvwo.commands.run import (
    format_assumptions,
    progress_bar_options,
    progress_total_s,
)
from gpsvwo.datasets import open_dataset
from gpsvwo.outputs import RUN_OUTPUTS
from gpsvwo.run_report import COVERAGE_TOLERANCE_S, sensor_coverage

NS = 10**9


@pytest.fixture(scope="module")
def drive(tmp_path_factory) -> Path:
    from fault_runs import white_city_drive

    return white_city_drive(tmp_path_factory.mktemp("report") / "drive", 20.0, 5)


def _run(capsys, caplog, *args: str) -> tuple[int, str, str]:
    """``gpsvwo run ARGS`` in-process: exit code, stdout, and the log (warnings)."""
    capsys.readouterr()
    caplog.clear()
    # the reader's logger too: an in-process `gpsvwo info` of an earlier test sets it to ERROR
    with caplog.at_level(logging.WARNING), \
            caplog.at_level(logging.WARNING, logger="gpsvwo.datasets"):
        rc = main(["run", *args, "--no-progress"])
    out = capsys.readouterr()
    return rc, out.out, caplog.text + out.err


def _wrote(summary: str) -> tuple[Path, list[str]]:
    line = next(ln for ln in summary.splitlines() if ln.strip().startswith("wrote "))
    head, _, rest = line.strip()[len("wrote "):].partition(", ")
    folder, _, first = head.rpartition("/")
    return Path(folder), [first] + (rest.split(", ") if rest else [])


# --------------------------------------------------------------------------- coverage
def test_coverage_names_the_sensor_that_ends_early_or_starts_late() -> None:
    t0 = 1_000 * NS
    spans = {"wheel": (t0, t0 + 30_800_000_000), "gps": (t0 + 7_000_000, t0 + 59_900_000_000),
             "camera": (t0 + 3_000_000, t0 + 59_903_000_000)}
    traj = [t0 + NS, t0 + 30 * NS]
    c = sensor_coverage(spans, t0, traj, in_use={"wheel", "gps", "camera"},
                  sources={"wheel": "sensor_data/encoder.csv"})
    assert c["sensor_spans_s"]["wheel"] == [0.0, 30.8]
    assert c["trajectory_span_s"] == [1.0, 30.0]
    assert c["warnings"] == ["wheel data (sensor_data/encoder.csv) ends at 30.8 s, 29.1 s "
                             "before the other sensors (truncated encoder.csv?)"]
    # the others (gps, camera) are not blamed for the wheel's end
    # a late start, against the earliest start of the others; within the tolerance: nothing
    late = {"wheel": (t0, t0 + 60 * NS), "gps": (t0 + 12 * NS, t0 + 60 * NS)}
    c = sensor_coverage(late, t0, traj, in_use={"wheel", "gps"}, sources={"gps": "x.bag:/fix"})
    assert len(c["warnings"]) == 1
    assert c["warnings"][0].startswith("gps data (x.bag:/fix) starts at 12.0 s, 12.0 s after")
    near = {"wheel": (t0, t0 + 60 * NS),
            "gps": (t0 + int(0.9 * COVERAGE_TOLERANCE_S * NS), t0 + 60 * NS)}
    assert sensor_coverage(near, t0, traj, in_use={"wheel", "gps"})["warnings"] == []


def test_coverage_ignores_unused_sensors_and_checks_the_ground_truth() -> None:
    t0 = 0
    spans = {"wheel": (0, 60 * NS), "gps": (0, 60 * NS), "camera": (0, 10 * NS)}
    # the camera ends early, but the run did not use it (--no-camera)
    c = sensor_coverage(spans, t0, [], in_use={"wheel", "gps"}, ground_truth_ns=(0, 40 * NS),
                  sources={"ground_truth": "global_pose.csv"})
    assert c["trajectory_span_s"] is None
    assert c["sensor_spans_s"]["camera"] == [0.0, 10.0]
    assert c["sensor_spans_s"]["ground_truth"] == [0.0, 40.0]
    assert len(c["warnings"]) == 1 and "ground truth data (global_pose.csv) ends at 40.0 s, " \
        "20.0 s before the sensors" in c["warnings"][0]
    # one sensor alone has nobody to disagree with
    assert sensor_coverage({"wheel": (0, NS)}, 0, [], in_use={"wheel", "gps"})["warnings"] == []


def test_truncated_encoder_is_a_warning_of_the_run(tmp_path, drive, capsys, caplog) -> None:
    seq = tmp_path / "truncated"
    shutil.copytree(drive, seq)
    enc = seq / "sensor_data" / "encoder.csv"
    lines = enc.read_text().splitlines(keepends=True)
    enc.write_text("".join(lines[:len(lines) // 2]))
    out = tmp_path / "run"
    rc, summary, log = _run(capsys, caplog, str(seq), "--out", str(out), "--no-camera")
    assert rc == 0
    m = json.loads((out / "metrics.json").read_text())
    # (10 s of a nearly straight start: the ATE's SE(3) fit may also fall back, a 2nd warning)
    (w,) = [x for x in m["warnings"] if "encoder.csv" in x]
    assert "ends at 10.0 s" in w and "before the other sensors" in w
    assert w in log                                    # logged during the run
    assert f"warning: {w}" in summary                  # and in the summary
    spans = m["sensor_spans_s"]
    assert spans["wheel"][1] == pytest.approx(10.0, abs=0.02)
    assert spans["gps"][1] == pytest.approx(19.8, abs=0.2)
    # the summary shows how much the estimate covers next to the data's length
    assert m["trajectory_span_s"][1] <= spans["wheel"][1] + 0.01
    data_line = next(ln for ln in summary.splitlines() if ln.strip().startswith("data "))
    assert re.search(r"estimate \d+\.\d-(9\.9|10\.0) s", data_line), data_line


def test_untouched_drive_has_no_warnings_and_lists_its_files(tmp_path, drive, capsys,
                                                             caplog) -> None:
    out = tmp_path / "run"
    rc, summary, log = _run(capsys, caplog, str(drive), "--out", str(out), "--no-camera")
    assert rc == 0
    m = json.loads((out / "metrics.json").read_text())
    assert m["warnings"] == []
    assert "warning:" not in summary
    assert set(m["sensor_spans_s"]) == {"wheel", "gps", "ground_truth"}
    assert m["trajectory_span_s"][1] == pytest.approx(m["sensor_spans_s"]["wheel"][1], abs=0.2)
    # the summary lists exactly the files the run wrote
    folder, names = _wrote(summary)
    assert folder == out
    assert sorted(names) == sorted(p.name for p in out.iterdir())
    assert tuple(names) == RUN_OUTPUTS


def test_run_help_names_every_output(capsys) -> None:
    with pytest.raises(SystemExit):
        main(["run", "--help"])
    text = " ".join(capsys.readouterr().out.split())
    for name in RUN_OUTPUTS:
        assert name in text


# --------------------------------------------------------------------------- assumptions
def _lever(assumptions: list[dict]) -> dict:
    (a,) = [a for a in assumptions if a["name"] == "GPS lever arm p_O_G"]
    return a


def test_lever_arm_is_a_default_on_kaist_folders_and_config_when_set(tmp_path, drive, capsys,
                                                                     caplog) -> None:
    out = tmp_path / "default"
    rc, summary, _ = _run(capsys, caplog, str(drive), "--out", str(out), "--no-camera",
                          "--max-seconds", "6")
    assert rc == 0
    m = json.loads((out / "metrics.json").read_text())
    a = _lever(m["assumptions"])
    assert a["source"] == "default" and a["value"] == [-0.32, 0.0, 1.75]
    assert a["set_by"] == "dataset.gps_lever_arm_m"
    assert ("assumed: GPS lever arm p_O_G = (-0.32, 0, 1.75) m (default: the KAIST car's "
            "antenna") in summary
    assert "set dataset.gps_lever_arm_m in a config" in summary
    # the simulated folder writes its own encoder and camera calibration: files, not defaults
    src = {x["name"]: x["source"] for x in m["assumptions"]}
    assert src["wheel encoder (resolution, left/right diameter, wheel base)"] == \
        "calibration/EncoderParameter.txt"
    assert src["camera intrinsics (fx, fy, cx, cy)"] == "calibration/left.yaml"
    assert src["camera position p_O_C"] == "calibration/Vehicle2Stereo.txt"
    assert src["origin of E (lat, lon, alt)"] == "sensor_data/gps.csv"
    assert src["UTM zone of the ground truth"] == "default"
    assert "read from the data: calibration/EncoderParameter.txt" in summary

    cfg = tmp_path / "lever.yaml"
    cfg.write_text("dataset:\n  gps_lever_arm_m: [0.0, 0.0, 0.0]\n"
                   "gps:\n  covariance: config\n  sigma_m: [2.0, 2.0, 4.0]\n")
    out2 = tmp_path / "config"
    rc, summary, _ = _run(capsys, caplog, str(drive), "--out", str(out2), "--no-camera",
                          "--max-seconds", "6", "--config", str(cfg))
    assert rc == 0
    assumptions = json.loads((out2 / "metrics.json").read_text())["assumptions"]
    a = _lever(assumptions)
    assert a["source"] == "config" and a["value"] == [0.0, 0.0, 0.0]
    assert "assumed: GPS lever arm p_O_G = (0, 0, 0) m (config dataset.gps_lever_arm_m)" \
        in summary
    (noise,) = [x for x in assumptions if x["name"].startswith("GPS noise")]
    assert noise["source"] == "config" and noise["value"] == [2.0, 2.0, 4.0]
    assert noise["set_by"] == "gps.sigma_m" and "every fix" in noise["note"]
    # without the setting the fixes' own covariances are used: no GPS-noise assumption
    assert not any(x["name"].startswith("GPS noise") for x in m["assumptions"])


def test_lever_arm_of_a_ros_bag_is_a_zero_default() -> None:
    from conftest import shared_data

    ds = open_dataset(shared_data("husky_robot_localization", "test1.bag"))
    a = _lever([x.to_dict() for x in ds.assumptions])
    assert a["source"] == "default" and a["value"] == [0.0, 0.0, 0.0]
    assert "ROS bags hold no lever arm" in a["note"]
    assert ds.source_of("gps") == "test1.bag:/fix"
    assert ds.duration_hint_s() == pytest.approx(395.3, abs=0.1)


def test_gps_noise_from_the_config_is_an_assumption() -> None:
    from gpsvwo.datasets.base import Assumption

    lines = format_assumptions([
        Assumption("GPS noise sigma (east, north, up)", [1.0, 1.0, 2.0], "m", "default",
                   "gps.sigma_m", "for the 3 fixes whose receiver reported no usable "
                   "covariance").to_dict(),
        Assumption("camera intrinsics (fx, fy, cx, cy)", [1.0, 2.0, 3.0, 4.0], "px",
                   "calibration/left.yaml").to_dict()])
    assert lines == ["  assumed: GPS noise sigma (east, north, up) = (1, 1, 2) m (default: for "
                     "the 3 fixes whose receiver reported no usable covariance; set "
                     "gps.sigma_m in a config)",
                     "  read from the data: calibration/left.yaml"]


# --------------------------------------------------------------------------- no false warning
def test_feature_level_simulation_does_not_say_camera_disabled(tmp_path, drive, capsys,
                                                               caplog) -> None:
    out = tmp_path / "run"
    rc, summary, log = _run(capsys, caplog, str(drive), "--out", str(out),
                            "--max-seconds", "8")
    assert rc == 0
    assert "tracker=sim" in summary
    assert "holds no PNG" not in log and "camera disabled" not in log
    m = json.loads((out / "metrics.json").read_text())
    assert m["warnings"] == [] and "camera" in m["sensor_spans_s"]


def test_a_camera_less_kaist_folder_still_says_camera_disabled(tmp_path, caplog) -> None:
    from gpsvwo.data import sample_dataset_path

    # (an in-process CLI call of an earlier test may have left the reader's logger at ERROR)
    with caplog.at_level(logging.WARNING, logger="gpsvwo.datasets"):
        ds = open_dataset(sample_dataset_path())
    assert any("camera disabled" in w for w in ds.warnings)
    assert "camera disabled" in caplog.text
    root = make_handmade(tmp_path / "seq")
    for p in (root / "image" / "stereo_left").iterdir():
        p.unlink()
    (root / "sensor_data" / "stereo_stamp.csv").unlink()
    ds = open_dataset(root)
    assert any("holds no PNG" in w and "camera disabled" in w for w in ds.warnings)


# --------------------------------------------------------------------------- progress
def test_progress_bar_shows_the_total_and_the_time_left() -> None:
    from tqdm import tqdm

    opts = progress_bar_options("msckf drive", 60.0)
    text = tqdm.format_meter(30, opts["total"], 10.0, prefix=opts["desc"],
                             bar_format=opts["bar_format"], ncols=80, unit=opts["unit"])
    assert "30/60 s of data" in text and "50%" in text and "00:10<00:10" in text
    opts = progress_bar_options("msckf bag", None)
    assert "total" not in opts
    text = tqdm.format_meter(30, None, 10.0, prefix=opts["desc"],
                             bar_format=opts["bar_format"], unit=opts["unit"])
    assert "30 s of data" in text
    assert progress_total_s(120.0, None) == 120.0
    assert progress_total_s(120.0, 75.0) == 75.0
    assert progress_total_s(None, 75.0) == 75.0
    assert progress_total_s(None, None) is None


def test_duration_is_known_before_reading(drive, tmp_path) -> None:
    assert open_dataset(drive).duration_hint_s() == pytest.approx(20.0, abs=0.02)
    root = make_handmade(tmp_path / "seq")
    assert open_dataset(root).duration_hint_s() == pytest.approx(0.0505, abs=1e-6)
    (root / "sensor_data" / "data_stamp.csv").unlink()       # falls back to encoder.csv
    assert open_dataset(root).duration_hint_s() == pytest.approx(0.05, abs=1e-6)
