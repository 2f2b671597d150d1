"""Read a ROS bag and run wheel odometry + GPS on it.

gpsvwo reads ROS1 ``.bag`` files and ROS2 bag folders (through rosbags, no ROS install
needed): ``nav_msgs/Odometry`` or ``sensor_msgs/JointState`` for the wheels,
``sensor_msgs/NavSatFix`` for GPS, ``sensor_msgs/Image``/``CompressedImage`` and
``CameraInfo`` for a camera. Topics are detected when a bag holds one of a type; name them
in the ``dataset.rosbag`` section of the config otherwise.

    python examples/read_rosbag.py recording.bag --seconds 60
    python examples/read_rosbag.py ros2_folder --gps-topic /gps/fix --odom-topic /odom
"""

from __future__ import annotations

import argparse
import math
import sys
from collections import Counter
from collections.abc import Sequence
from itertools import islice
from typing import Any

import gpsvwo


def main(argv: Sequence[str] | None = None) -> int:
    """Describe a bag, then run the estimator on it without the camera."""
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("bag", help="a ROS1 .bag file or a ROS2 bag folder")
    ap.add_argument("--seconds", type=float, default=60.0, help="data to process, s")
    ap.add_argument("--gps-topic")
    ap.add_argument("--odom-topic")
    ap.add_argument("--lever-arm", type=float, nargs=3, metavar=("X", "Y", "Z"),
                    help="GPS antenna in the vehicle frame, m (ROS bags carry none)")
    args = ap.parse_args(argv)

    rosbag: dict[str, Any] = {}
    if args.gps_topic:
        rosbag["gps_topic"] = args.gps_topic
    if args.odom_topic:
        rosbag["odom_topic"] = args.odom_topic
    dataset_cfg: dict[str, Any] = {"rosbag": rosbag}
    if args.lever_arm:
        dataset_cfg["gps_lever_arm_m"] = list(args.lever_arm)
    try:
        cfg = gpsvwo.load_config({"dataset": dataset_cfg, "tracker": "none",
                                  "run": {"max_seconds": args.seconds}})
        ds = gpsvwo.open_dataset(args.bag, cfg.dataset)
        print(f"{ds.name}: {ds.format_name}, sensors {', '.join(ds.sensors())}")
        for role, topic in getattr(ds, "selected_topics", {}).items():
            print(f"  {role:<8} <- {topic}")
        kinds = Counter(type(m).__name__ for m in islice(ds.stream(), 2000))
        print("  first 2000 messages: " + ", ".join(f"{n} {k}" for k, n in kinds.items()))

        result = gpsvwo.Estimator(cfg).run(ds)
    except gpsvwo.GpsvwoError as e:
        print(f"read_rosbag: {e}", file=sys.stderr)
        return 1
    m = result.metrics
    print(f"  processed {m['duration_s']:.1f} s: {len(result.trajectory)} poses, "
          f"{result.trajectory.path_length_m():.1f} m; GPS fixes used {m['gps_fixes_used']}, "
          f"rejected {m['gps_fixes_rejected']}")
    ext = result.extrinsic
    if len(ext.stamps_ns):
        print(f"  extrinsic yaw {math.degrees(ext.ypr_rad[-1, 0]):.2f} deg "
              f"+- {math.degrees(ext.sigma_rad[-1, 0]):.2f} deg")
    if not len(result.trajectory):
        print("  the GPS alignment never happened (too few fixes or too little travel)")
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
