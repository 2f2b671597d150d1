"""Every script in examples/ runs, as a user would run it, and prints what it promises."""

from __future__ import annotations

import math
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from conftest import SHARED_DATA

REPO = Path(__file__).resolve().parents[1]
EXAMPLES = REPO / "examples"
HUSKY = SHARED_DATA / "husky_robot_localization" / "test1.bag"


def run_example(name: str, *args: str, timeout: float = 300.0) -> str:
    env = dict(os.environ, OPENBLAS_NUM_THREADS="1")
    out = subprocess.run([sys.executable, str(EXAMPLES / name), *args], capture_output=True,
                         text=True, timeout=timeout, cwd=REPO, env=env)
    assert out.returncode == 0, out.stdout + out.stderr
    assert "Traceback" not in out.stderr
    return out.stdout


def test_every_example_has_a_test():
    tested = {"planner_loop.py", "read_results.py", "switch_backends.py", "read_rosbag.py"}
    assert {p.name for p in EXAMPLES.glob("*.py")} == tested


@pytest.mark.slow
def test_planner_loop():
    out = run_example("planner_loop.py", "--seconds", "90")
    assert "status -> VWO_ONLY" in out and "status -> GPS_ALIGNED" in out
    assert "east" in out and "extrinsic yaw" in out
    assert "0 dropped as too late" in out


@pytest.mark.slow
def test_read_results(tmp_path):
    out = run_example("read_results.py")
    assert "poses of O in E" in out and "ATE" in out and "raw: 750 TUM rows" in out
    # and on a folder written by `gpsvwo run`
    from gpsvwo.cli import main
    from gpsvwo.data import sample_dataset_path

    run_dir = tmp_path / "r"
    assert main(["run", str(sample_dataset_path()), "--out", str(run_dir), "--no-camera",
                 "--max-seconds", "75", "--backend", "smoother"]) == 0
    out = run_example("read_results.py", str(run_dir))
    assert "smoother / gps-vwo" in out
    bad = subprocess.run([sys.executable, str(EXAMPLES / "read_results.py"), str(tmp_path)],
                         capture_output=True, text=True, cwd=REPO)
    assert bad.returncode == 1 and "not a gpsvwo run folder" in bad.stderr


@pytest.mark.slow
def test_switch_backends():
    out = run_example("switch_backends.py")
    lines = [ln.split() for ln in out.splitlines()]
    rows = {ln[0]: ln for ln in lines if ln and ln[0] in ("msckf", "smoother")}
    assert set(rows) == {"msckf", "smoother"}
    for r in rows.values():
        assert int(r[2]) == 750           # 75 s of keyframes at 10 Hz, all in E
        assert 0 < float(r[3]) < 10 and 1 < float(r[4]) < 4   # ATE and the GPS's own ATE


# --------------------------------------------------------------------------- ROS bags
def write_tiny_bag(path: Path, seconds: float = 60.0) -> Path:
    """A ROS1 bag of a vehicle driving an S-curve: 20 Hz odometry, 2 Hz noisy GPS fixes."""
    from rosbags.rosbag1 import Writer
    from rosbags.typesys import Stores, get_typestore

    ts = get_typestore(Stores.ROS1_NOETIC)
    T = ts.types
    rng = np.random.default_rng(4)
    S = 10**9
    t0 = 1_700_000_000 * S

    def header(t: int):
        return T["std_msgs/msg/Header"](seq=0, stamp=T["builtin_interfaces/msg/Time"](
            sec=t // S, nanosec=t % S), frame_id="base")

    V3 = T["geometry_msgs/msg/Vector3"]
    lat0, lon0 = 47.0, 8.0
    m_per_deg_lat = 111_132.0
    m_per_deg_lon = 111_320.0 * math.cos(math.radians(lat0))
    x = y = yaw = 0.0
    dt = 0.05
    with Writer(path) as w:
        odom = w.add_connection("/odom", "nav_msgs/msg/Odometry", typestore=ts)
        fix = w.add_connection("/gps/fix", "sensor_msgs/msg/NavSatFix", typestore=ts)
        for k in range(int(seconds / dt)):
            t = t0 + int(k * dt * S)
            v, om = 3.0, 0.25 * math.sin(2 * math.pi * k * dt / 20.0)
            cov = np.zeros(36)
            cov[0], cov[35] = 0.01, 0.001
            pose = T["geometry_msgs/msg/PoseWithCovariance"](
                pose=T["geometry_msgs/msg/Pose"](
                    position=T["geometry_msgs/msg/Point"](x=x, y=y, z=0.0),
                    orientation=T["geometry_msgs/msg/Quaternion"](
                        x=0.0, y=0.0, z=math.sin(yaw / 2), w=math.cos(yaw / 2))),
                covariance=np.zeros(36))
            twist = T["geometry_msgs/msg/TwistWithCovariance"](
                twist=T["geometry_msgs/msg/Twist"](linear=V3(x=v, y=0.0, z=0.0),
                                                   angular=V3(x=0.0, y=0.0, z=om)),
                covariance=cov)
            msg = T["nav_msgs/msg/Odometry"](header=header(t), child_frame_id="base",
                                             pose=pose, twist=twist)
            w.write(odom, t, ts.serialize_ros1(msg, "nav_msgs/msg/Odometry"))
            if k % 10 == 0:
                e, n = x + rng.normal(0, 1.0), y + rng.normal(0, 1.0)
                st = T["sensor_msgs/msg/NavSatStatus"](status=0, service=1)
                f = T["sensor_msgs/msg/NavSatFix"](
                    header=header(t), status=st, latitude=lat0 + n / m_per_deg_lat,
                    longitude=lon0 + e / m_per_deg_lon, altitude=400.0 + rng.normal(0, 2.0),
                    position_covariance=np.diag([1.0, 1.0, 4.0]).ravel(),
                    position_covariance_type=2)
                w.write(fix, t, ts.serialize_ros1(f, "sensor_msgs/msg/NavSatFix"))
            x += v * math.cos(yaw) * dt
            y += v * math.sin(yaw) * dt
            yaw += om * dt
    return path


def test_read_rosbag_on_a_written_bag(tmp_path):
    pytest.importorskip("rosbags")
    bag = write_tiny_bag(tmp_path / "tiny.bag")
    out = run_example("read_rosbag.py", str(bag), "--seconds", "60")
    assert "ros1-bag, sensors wheel, gps" in out
    assert "odom     <- /odom" in out and "gps      <- /gps/fix" in out
    line = next(ln for ln in out.splitlines() if "GPS fixes used" in ln)
    used = int(line.split("used")[1].split(",")[0])
    assert used > 80                               # 2 Hz over the ~50 s after alignment


def test_read_rosbag_on_the_husky_bag():
    if not HUSKY.exists():
        pytest.skip(f"real recording not available: {HUSKY}")
    out = run_example("read_rosbag.py", str(HUSKY), "--seconds", "60")
    assert "odom     <- /husky_velocity_controller/odom" in out and "gps      <- /fix" in out
    assert "600 poses" in out
