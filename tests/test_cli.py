from __future__ import annotations

import json
import subprocess
import sys

import numpy as np
import pytest
from conftest import shared_data
from kaist_handmade import R_PUBLISHED, T_PUBLISHED, make_handmade

from gpsvwo import cli
from gpsvwo.cli import main

COMMANDS = ["info", "simulate", "track", "run", "eval", "groundtruth", "bench", "demo",
            "observability"]


def run_cli(*args: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run([sys.executable, "-m", "gpsvwo", *args], capture_output=True,
                          text=True, timeout=120)


def test_help_lists_every_command():
    r = run_cli("--help")
    assert r.returncode == 0
    for c in COMMANDS:
        assert f"    {c}" in r.stdout, c


def test_help_does_not_import_heavy_modules():
    code = ("import sys\nfrom gpsvwo.cli import main\n"
            "try:\n    main(['--help'])\nexcept SystemExit:\n    pass\n"
            "print(sorted(m for m in ('gtsam', 'cv2', 'rosbags', 'matplotlib', 'scipy') "
            "if m in sys.modules))\n")
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=60)
    assert r.returncode == 0, r.stderr
    assert r.stdout.strip().splitlines()[-1] == "[]"


def test_unbuilt_commands_say_so_and_exit_2(capsys, monkeypatch):
    """Every command is built now; the mechanism for planned ones still says so and exits 2."""
    assert cli.PLANNED == {}
    monkeypatch.setitem(cli.PLANNED, "future", ("a later command", "issue 99"))
    assert main(["future", "x", "--some-option"]) == 2
    captured = capsys.readouterr()
    assert "not available yet" in captured.err and "issue 99" in captured.err
    assert captured.out == ""


def test_info_json_on_handmade_folder(tmp_path, capsys):
    root = make_handmade(tmp_path / "seq")
    assert main(["info", str(root), "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert set(out) >= {"sensors", "calibration", "skipped"}
    s = out["sensors"]
    assert {k: v["count"] for k, v in s.items()} == {
        "wheel": 6, "gps": 2, "vrs_gps": 2, "camera": 3, "ground_truth": 3}
    assert s["wheel"]["t0_ns"] == 1544590798700000001
    assert s["wheel"]["t1_ns"] == 1544590798750000001
    assert s["wheel"]["rate_hz"] == pytest.approx(100.0, rel=1e-6)
    assert s["camera"]["t0_ns"] == 1544590798702000004
    assert s["gps"]["t1_ns"] == 1544590798745000002
    cal = out["calibration"]
    assert cal["encoder"] == {"resolution": 4096, "left_diameter_m": 0.623479,
                              "right_diameter_m": 0.622806, "wheelbase_m": 1.52439}
    cam = cal["camera"]
    assert (cam["width"], cam["height"]) == (64, 40)
    assert (cam["fx"], cam["fy"], cam["cx"], cam["cy"]) == (816.90, 811.57, 608.51, 263.48)
    assert cam["distortion"] == [-0.056143, 0.139526, -0.0012156, -0.00097281, -0.080878]
    assert cal["p_O_C"] == T_PUBLISHED
    # R is projected onto SO(3); the published digits are rounded at ~1e-5
    np.testing.assert_allclose(cal["R_O_C"], R_PUBLISHED, atol=5e-5, rtol=0)
    assert cal["p_O_G"] == [-0.32, 0.0, 1.75]
    assert out["skipped"] == {}


def test_info_counts_skips_and_strict(tmp_path, capsys):
    root = make_handmade(tmp_path / "seq")
    enc = root / "sensor_data" / "encoder.csv"
    lines = enc.read_text().splitlines()
    lines.insert(2, "1544590798715000001,abc,2003")
    enc.write_text("\n".join(lines) + "\n")
    assert main(["info", str(root), "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["sensors"]["wheel"]["count"] == 6
    assert sum(out["skipped"].values()) == 1
    (reason,) = out["skipped"]
    assert reason.startswith("encoder")
    assert main(["info", str(root), "--strict"]) == 1
    err = capsys.readouterr().err
    assert "encoder.csv:3" in err and "Traceback" not in err


def test_info_text_and_errors(tmp_path, capsys):
    root = make_handmade(tmp_path / "seq")
    assert main(["info", str(root)]) == 0
    text = capsys.readouterr().out
    assert "wheel" in text and "resolution: 4096" in text
    assert main(["info", str(tmp_path / "nope")]) == 1
    assert "no such file" in capsys.readouterr().err
    (tmp_path / "empty").mkdir()
    assert main(["info", str(tmp_path / "empty")]) == 1
    assert "KAIST-format folder" in capsys.readouterr().err
    assert main(["info"]) == 1
    assert "DATASET is required" in capsys.readouterr().err


def test_info_on_shipped_sample(capsys):
    assert main(["info", "--sample", "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["format"] == "kaist"
    assert out["sensors"]["wheel"]["count"] == 11990
    assert out["sensors"]["gps"]["count"] == 600
    assert out["skipped"] == {}
    # real Plaza1 odometry against its RTK ground truth: ~130 m in both
    assert out["distances_m"]["wheel"] == pytest.approx(out["distances_m"]["ground_truth"],
                                                        rel=0.03)


def test_info_on_husky_bag(capsys):
    bag = shared_data("husky_robot_localization", "test1.bag")
    assert main(["info", str(bag), "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["sensors"]["wheel"]["count"] == 3952
    assert out["sensors"]["gps"]["count"] == 989
    assert out["skipped"] == {}
    assert out["sensors"]["gps"]["rate_hz"] == pytest.approx(2.5, abs=0.01)
