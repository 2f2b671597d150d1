"""Tests of the ROS bag reader on a real Husky bag and on bags written with rosbags' Writer."""

from __future__ import annotations

import math
import subprocess
import sys
from collections import Counter
from collections.abc import Callable
from pathlib import Path
from typing import Any

import cv2
import numpy as np
import pytest

from gpsvwo.config import RosbagConfig
from gpsvwo.datasets.rosbag import RosbagDataset, is_rosbag
from gpsvwo.errors import DataFormatError, DatasetError
from gpsvwo.types import GpsFix, Image, ImageEncoding, WheelAngles, WheelTwist

HUSKY = (Path(__file__).resolve().parents[1].parent / "shared" / "data"
         / "husky_robot_localization" / "test1.bag")

T0 = 1_700_000_000_000_000_000
MS = 1_000_000
S = 1_000_000_000

ODOM = "nav_msgs/msg/Odometry"
JOINTS = "sensor_msgs/msg/JointState"
FIX = "sensor_msgs/msg/NavSatFix"
IMG = "sensor_msgs/msg/Image"
CIMG = "sensor_msgs/msg/CompressedImage"
INFO = "sensor_msgs/msg/CameraInfo"


# --------------------------------------------------------------------------- bag writing
class Msgs:
    """Builds messages in the typestore of one ROS version."""

    def __init__(self, ros: int) -> None:
        from rosbags.typesys import Stores, get_typestore

        self.ros = ros
        self.ts = get_typestore(Stores.ROS1_NOETIC if ros == 1 else Stores.ROS2_HUMBLE)
        self.T = self.ts.types

    def header(self, stamp_ns: int) -> Any:
        t = self.T["builtin_interfaces/msg/Time"](sec=stamp_ns // S, nanosec=stamp_ns % S)
        H = self.T["std_msgs/msg/Header"]
        return H(seq=0, stamp=t, frame_id="f") if self.ros == 1 else H(stamp=t, frame_id="f")

    def odom(self, stamp: int, v: float, w: float, var_v: float = 0.04,
             var_w: float = 0.01) -> Any:
        T = self.T
        cov = np.zeros(36)
        cov[0], cov[35] = var_v, var_w
        pose = T["geometry_msgs/msg/PoseWithCovariance"](
            pose=T["geometry_msgs/msg/Pose"](
                position=T["geometry_msgs/msg/Point"](x=0.0, y=0.0, z=0.0),
                orientation=T["geometry_msgs/msg/Quaternion"](x=0.0, y=0.0, z=0.0, w=1.0)),
            covariance=np.zeros(36))
        V3 = T["geometry_msgs/msg/Vector3"]
        twist = T["geometry_msgs/msg/TwistWithCovariance"](
            twist=T["geometry_msgs/msg/Twist"](linear=V3(x=v, y=0.0, z=0.0),
                                               angular=V3(x=0.0, y=0.0, z=w)),
            covariance=cov)
        return T[ODOM](header=self.header(stamp), child_frame_id="base", pose=pose,
                       twist=twist)

    def joints(self, stamp: int, names: list[str], pos: list[float]) -> Any:
        return self.T[JOINTS](header=self.header(stamp), name=names,
                              position=np.array(pos, dtype=np.float64),
                              velocity=np.zeros(0), effort=np.zeros(0))

    def fix(self, stamp: int, lat: float, lon: float, alt: float, *, status: int = 0,
            cov_type: int = 2, var: tuple[float, float, float] = (0.81, 0.81, 3.24)) -> Any:
        st = self.T["sensor_msgs/msg/NavSatStatus"](status=status, service=1)
        return self.T[FIX](header=self.header(stamp), status=st, latitude=lat, longitude=lon,
                           altitude=alt, position_covariance=np.diag(var).ravel(),
                           position_covariance_type=cov_type)

    def image(self, stamp: int, encoding: str, px: np.ndarray, step: int | None = None) -> Any:
        h, w = px.shape[:2]
        row = px.reshape(h, -1)
        step = row.shape[1] if step is None else step
        buf = np.zeros((h, step), dtype=np.uint8)
        n = min(step, row.shape[1])
        buf[:, :n] = row[:, :n]
        return self.T[IMG](header=self.header(stamp), height=h, width=w, encoding=encoding,
                           is_bigendian=0, step=step, data=buf.ravel())

    def compressed(self, stamp: int, data: bytes, fmt: str = "png") -> Any:
        return self.T[CIMG](header=self.header(stamp), format=fmt,
                            data=np.frombuffer(data, dtype=np.uint8))

    def camera_info(self, stamp: int, K: np.ndarray, D: list[float], w: int, h: int) -> Any:
        roi = self.T["sensor_msgs/msg/RegionOfInterest"](
            x_offset=0, y_offset=0, height=0, width=0, do_rectify=False)
        lower = self.ros == 2
        fields = {("d" if lower else "D"): np.array(D, dtype=np.float64),
                  ("k" if lower else "K"): np.asarray(K, dtype=np.float64).ravel(),
                  ("r" if lower else "R"): np.eye(3).ravel(),
                  ("p" if lower else "P"): np.zeros(12)}
        return self.T[INFO](header=self.header(stamp), height=h, width=w,
                            distortion_model="plumb_bob", binning_x=0, binning_y=0, roi=roi,
                            **fields)


#: One bag entry: (topic, msgtype, bag time ns, message object or raw bytes).
Entry = tuple[str, str, int, Any]


def write_bag(base: Path, ros: int, entries: list[Entry], msgs: Msgs) -> Path:
    """Write ``entries`` as a ROS1 ``.bag`` or a ROS2 folder; return its path."""
    if ros == 1:
        from rosbags.rosbag1 import Writer as Writer1

        path = base.with_suffix(".bag")
        writer: Any = Writer1(path)
    else:
        from rosbags.rosbag2 import Writer as Writer2

        path = base
        writer = Writer2(path, version=9)
    conns: dict[str, Any] = {}
    with writer:
        for topic, typ, _, _ in entries:
            if topic not in conns:
                conns[topic] = writer.add_connection(topic, typ, typestore=msgs.ts)
        for topic, typ, t, msg in sorted(entries, key=lambda e: e[2]):
            if isinstance(msg, bytes):
                raw = msg
            elif ros == 1:
                raw = msgs.ts.serialize_ros1(msg, typ)
            else:
                raw = msgs.ts.serialize_cdr(msg, typ)
            writer.write(conns[topic], t, raw)
    return path


@pytest.fixture(params=[1, 2], ids=["ros1", "ros2"])
def ros(request: pytest.FixtureRequest) -> int:
    return int(request.param)


@pytest.fixture
def make_bag(tmp_path: Path, ros: int) -> Callable[..., Path]:
    msgs = Msgs(ros)
    counter = iter(range(1000))

    def make(build: Callable[[Msgs], list[Entry]]) -> Path:
        return write_bag(tmp_path / f"bag{next(counter)}", ros, build(msgs), msgs)

    return make


def colour_image(h: int = 24, w: int = 32) -> np.ndarray:
    """A smooth BGR test image whose blue and red differ strongly (so Bayer swaps show)."""
    yy, xx = np.mgrid[0:h, 0:w]
    img = np.empty((h, w, 3), dtype=np.uint8)
    img[..., 0] = 200
    img[..., 1] = 60 + xx + yy
    img[..., 2] = 30
    return img


def mosaic(bgr: np.ndarray, pattern: str) -> np.ndarray:
    """Sample a BGR image in the ROS Bayer layout ``pattern`` (e.g. ``"bggr"``)."""
    chan = {"b": 0, "g": 1, "r": 2}
    out = np.zeros(bgr.shape[:2], dtype=np.uint8)
    for k, (dy, dx) in enumerate([(0, 0), (0, 1), (1, 0), (1, 1)]):
        out[dy::2, dx::2] = bgr[dy::2, dx::2, chan[pattern[k]]]
    return out


K_CAM = np.array([[400.0, 0.0, 16.0], [0.0, 410.0, 12.0], [0.0, 0.0, 1.0]])


def main_entries(m: Msgs) -> list[Entry]:
    """Odometry, joint states, GPS, raw images and CameraInfo with planted defects."""
    e: list[Entry] = []
    for k in range(10):  # 10 Hz odometry, received 5 ms after its stamp
        st = T0 + k * 100 * MS
        var = (0.0, 0.0) if k == 3 else (0.04, 0.01)
        e.append(("/odom", ODOM, st + 5 * MS, m.odom(st, 0.5 + 0.01 * k, 0.1, *var)))
    e.append(("/odom", ODOM, T0 + 950 * MS, m.odom(T0 + 900 * MS, 9.0, 9.0)))  # duplicate
    e.append(("/odom", ODOM, T0 + 1000 * MS, m.odom(T0 + 1100 * MS, 0.61, 0.1)))
    e.append(("/odom", ODOM, T0 + 1030 * MS, m.odom(T0 + 1060 * MS, 0.605, 0.1)))  # reordered
    e.append(("/odom", ODOM, T0 + 1050 * MS, m.odom(T0 + 1050 * MS, 0.60, 0.1)))  # reordered
    e.append(("/odom", ODOM, T0 + 1200 * MS, m.odom(0, 0.62, 0.1)))  # zero stamp -> bag time

    wheels = ["front_left_wheel", "front_right_wheel", "arm_joint"]
    for k in range(3):
        st = T0 + k * 200 * MS
        e.append(("/joint_states", JOINTS, st + MS, m.joints(st, wheels, [k, 2 * k, 7.0])))
    e.append(("/joint_states", JOINTS, T0 + 700 * MS, m.joints(T0 + 700 * MS, ["arm"], [1.0])))

    fixes = [
        m.fix(T0 + 250 * MS, 36.37, 127.36, 80.0),
        m.fix(T0 + 500 * MS, 36.37, 127.36, 80.0, status=-1),
        m.fix(T0 + 750 * MS, 36.371, 127.361, 81.0, cov_type=0),
        m.fix(T0 + 1000 * MS, math.nan, 127.36, 80.0),
        m.fix(T0 + 1250 * MS, 95.0, 127.36, 80.0),
        m.fix(T0 + 1500 * MS, 36.372, 127.362, 82.0, status=2),
        m.fix(T0 + 100 * MS, 36.37, 127.36, 80.0),  # received 1.5 s late: out of order
    ]
    for k, f in enumerate(fixes[:-1]):
        e.append(("/fix", FIX, T0 + (250 + 250 * k) * MS + 10 * MS, f))
    e.append(("/fix", FIX, T0 + 1600 * MS, fixes[-1]))
    e.append(("/fix", FIX, T0 + 1700 * MS, b"\x01\x02\x03"))  # 8th /fix message: corrupt

    src = colour_image()
    grey = cv2.cvtColor(src, cv2.COLOR_BGR2GRAY)
    imgs = [
        m.image(T0 + 20 * MS, "mono8", grey, step=src.shape[1] + 4),  # padded rows
        m.image(T0 + 120 * MS, "bgr8", src),
        m.image(T0 + 220 * MS, "rgb8", src[..., ::-1].copy()),
        m.image(T0 + 320 * MS, "bayer_bggr8", mosaic(src, "bggr")),
        m.image(T0 + 420 * MS, "yuv422", grey),
        m.image(T0 + 520 * MS, "mono8", grey, step=src.shape[1] - 1),  # step < width
    ]
    for k, im in enumerate(imgs):
        e.append(("/cam/image_raw", IMG, T0 + (20 + 100 * k) * MS + 2 * MS, im))
    e.append(("/cam/camera_info", INFO, T0 + 30 * MS,
              m.camera_info(T0 + 30 * MS, K_CAM, [0.1, -0.2, 0.001, 0.002], 32, 24)))
    return e


# --------------------------------------------------------------------------- real bag
@pytest.fixture(scope="module")
def husky() -> RosbagDataset:
    if not HUSKY.is_file():
        pytest.skip(f"real data not available: {HUSKY}")
    return RosbagDataset(HUSKY)


def test_husky_counts_order_and_values(husky: RosbagDataset) -> None:
    assert husky.format_name == "ros1-bag"
    assert husky.sensors() == ["wheel", "gps"]
    assert husky.selected_topics == {"odom": "/husky_velocity_controller/odom", "gps": "/fix"}
    items = list(husky.stream())
    kinds = Counter(type(x).__name__ for x in items)
    assert kinds == {"WheelTwist": 3952, "GpsFix": 989}
    stamps = np.array([x.stamp_ns for x in items], dtype=np.int64)
    assert np.all(np.diff(stamps) >= 0)
    first = next(x for x in items if isinstance(x, GpsFix))
    assert first.lat_deg == pytest.approx(42.3758, abs=1e-4)
    assert np.allclose(np.diag(first.covariance_enu), [0.81, 0.81, 3.24])
    assert first.status >= 0
    odo = [x for x in items if isinstance(x, WheelTwist)]
    assert math.isclose(odo[0].sigma_v_mps, math.sqrt(0.001))
    assert math.isclose(odo[0].sigma_omega_radps, math.sqrt(0.03))
    assert husky.skips.total() == 0
    assert husky.ground_truth() is None
    assert husky.calibration.encoder is None and husky.calibration.camera is None


# --------------------------------------------------------------------------- written bags
def test_main_bag_default_topics(make_bag: Callable[..., Path], ros: int) -> None:
    path = make_bag(main_entries)
    assert is_rosbag(path)
    ds = RosbagDataset(path, gps_lever_arm_m=(0.1, 0.0, 1.5))
    assert ds.format_name == f"ros{ros}-bag"
    assert ds.selected_topics == {"odom": "/odom", "gps": "/fix",
                                  "image": "/cam/image_raw",
                                  "camera_info": "/cam/camera_info"}
    assert ds.sensors() == ["wheel", "gps", "camera"]
    assert any("joint states ignored" in w for w in ds.warnings)
    cal = ds.calibration
    assert cal.encoder is None
    assert np.allclose(cal.p_O_G, [0.1, 0.0, 1.5])
    assert cal.camera is not None
    assert np.allclose(cal.camera.K, K_CAM)
    assert np.allclose(cal.camera.distortion, [0.1, -0.2, 0.001, 0.002, 0.0])
    assert (cal.camera.width, cal.camera.height) == (32, 24)

    items = list(ds.stream())
    stamps = [x.stamp_ns for x in items]
    assert stamps == sorted(stamps)
    kinds = Counter(type(x).__name__ for x in items)
    assert kinds == {"WheelTwist": 14, "GpsFix": 3, "Image": 4}

    assert ds.skips.as_dict() == {
        "camera: image size mismatch": 1,
        "camera: unsupported encoding": 1,
        "gps: invalid latitude/longitude": 2,
        "gps: no fix (status < 0)": 1,
        "gps: out-of-order stamp": 1,
        "gps: undeserializable message": 1,
        "wheel: duplicate stamp": 1,
    }
    bad = ds.skips.examples["gps: undeserializable message"][0]
    assert f"{path}:/fix:8:" in bad

    odo = [x for x in items if isinstance(x, WheelTwist)]
    # reordered within the window; a zero stamp takes the bag time
    assert [o.stamp_ns for o in odo[-5:]] == [T0 + t * MS for t in (900, 1050, 1060, 1100, 1200)]
    assert [o.v_mps for o in odo[-4:]] == pytest.approx([0.60, 0.605, 0.61, 0.62])
    assert odo[-5].v_mps == pytest.approx(0.59)  # the first of the duplicated stamp is kept
    assert odo[0].v_mps == pytest.approx(0.5) and odo[0].omega_radps == pytest.approx(0.1)
    assert odo[0].sigma_v_mps == pytest.approx(0.2)
    assert odo[0].sigma_omega_radps == pytest.approx(0.1)
    assert math.isnan(odo[3].sigma_v_mps) and math.isnan(odo[3].sigma_omega_radps)

    fixes = [x for x in items if isinstance(x, GpsFix)]
    assert [f.stamp_ns for f in fixes] == [T0 + 250 * MS, T0 + 750 * MS, T0 + 1500 * MS]
    assert fixes[0].lat_deg == pytest.approx(36.37) and fixes[0].alt_m == pytest.approx(80.0)
    assert np.allclose(fixes[0].covariance_enu, np.diag([0.81, 0.81, 3.24]))
    assert np.all(np.isnan(fixes[1].covariance_enu))
    assert fixes[2].status == 2

    src = colour_image()
    grey = cv2.cvtColor(src, cv2.COLOR_BGR2GRAY)
    imgs = [x for x in items if isinstance(x, Image)]
    assert [i.encoding for i in imgs] == [ImageEncoding.MONO8, ImageEncoding.BGR8,
                                          ImageEncoding.RGB8, ImageEncoding.BAYER_BGGR8]
    assert imgs[0].source == f"{path}:/cam/image_raw#1"
    for im in imgs[:3]:
        g = im.gray()
        assert g.dtype == np.uint8 and g.shape == (24, 32)
        assert np.array_equal(g, grey), im.encoding
    bayer = imgs[3].gray().astype(int)
    assert bayer.shape == (24, 32)
    assert np.abs(bayer - grey.astype(int))[2:-2, 2:-2].max() <= 1


def test_stream_sensor_filter(make_bag: Callable[..., Path]) -> None:
    ds = RosbagDataset(make_bag(main_entries))
    gps = list(ds.stream(["gps"]))
    assert len(gps) == 3 and all(isinstance(x, GpsFix) for x in gps)
    assert set(ds.skips.as_dict()) == {"gps: invalid latitude/longitude",
                                       "gps: no fix (status < 0)", "gps: out-of-order stamp",
                                       "gps: undeserializable message"}
    with pytest.raises(DatasetError, match="unknown sensor"):
        list(ds.stream(["lidar"]))


def test_joint_states_with_wheel_sizes(make_bag: Callable[..., Path]) -> None:
    cfg = RosbagConfig(wheel_radius_m=0.165, wheelbase_m=0.555)
    ds = RosbagDataset(make_bag(main_entries), config=cfg)
    assert ds.selected_topics["joint_state"] == "/joint_states"
    assert "odom" not in ds.selected_topics
    enc = ds.calibration.encoder
    assert enc is not None
    assert enc.resolution == pytest.approx(2 * math.pi)
    assert enc.left_diameter_m == pytest.approx(0.33)
    assert enc.right_diameter_m == pytest.approx(0.33)
    assert enc.wheelbase_m == pytest.approx(0.555)
    wheel = list(ds.stream(["wheel"]))
    assert all(isinstance(w, WheelAngles) for w in wheel)
    assert [(w.left_rad, w.right_rad) for w in wheel] == [(0.0, 0.0), (1.0, 2.0), (2.0, 4.0)]
    assert [w.stamp_ns for w in wheel] == [T0, T0 + 200 * MS, T0 + 400 * MS]
    assert ds.skips.as_dict() == {"wheel: joint state without wheel joints": 1}


def test_configured_joint_names_and_no_sizes(make_bag: Callable[..., Path]) -> None:
    cfg = RosbagConfig(joint_state_topic="/joint_states", left_wheel_joint="arm_joint",
                       right_wheel_joint="front_left_wheel")
    ds = RosbagDataset(make_bag(main_entries), config=cfg)
    assert "odom" not in ds.selected_topics  # an explicit wheel topic disables detection
    assert ds.calibration.encoder is None
    assert any("wheel_radius_m" in w for w in ds.warnings)
    wheel = list(ds.stream(["wheel"]))
    assert [(w.left_rad, w.right_rad) for w in wheel] == [(7.0, 0.0), (7.0, 1.0), (7.0, 2.0)]


def test_strict_mode_raises(make_bag: Callable[..., Path]) -> None:
    ds = RosbagDataset(make_bag(main_entries), strict=True)
    with pytest.raises(DataFormatError):
        list(ds.stream())


def test_bayer_patterns_round_trip(make_bag: Callable[..., Path]) -> None:
    src = colour_image()
    pats = ["bggr", "rggb", "gbrg", "grbg"]
    path = make_bag(lambda m: [("/img", IMG, T0 + k * S, m.image(T0 + k * S, f"bayer_{p}8",
                                                                   mosaic(src, p)))
                               for k, p in enumerate(pats)])
    ds = RosbagDataset(path)
    grey = cv2.cvtColor(src, cv2.COLOR_BGR2GRAY).astype(int)
    imgs = list(ds.stream())
    assert [i.encoding.value for i in imgs if isinstance(i, Image)] == [f"bayer_{p}8"
                                                                       for p in pats]
    for im in imgs:
        assert isinstance(im, Image)
        err = np.abs(im.gray().astype(int) - grey)[2:-2, 2:-2].max()
        assert err <= 1, (im.encoding, err)


def test_compressed_images_are_lazy(make_bag: Callable[..., Path]) -> None:
    src = colour_image()
    ok, png = cv2.imencode(".png", src)
    assert ok

    def build(m: Msgs) -> list[Entry]:
        return [("/cam/image_raw/compressed", CIMG, T0, m.compressed(T0, png.tobytes())),
                ("/cam/image_raw/compressed", CIMG, T0 + S,
                 m.compressed(T0 + S, b"not a png")),
                ("/cam/camera_info", INFO, T0, m.camera_info(T0, K_CAM, [0.0] * 5, 32, 24)),
                ("/other/camera_info", INFO, T0, m.camera_info(T0, 2 * K_CAM, [], 64, 48))]

    ds = RosbagDataset(make_bag(build))
    assert ds.selected_topics["image"] == "/cam/image_raw/compressed"
    assert ds.selected_topics["camera_info"] == "/cam/camera_info"  # next to the image
    assert ds.calibration.camera is not None and ds.calibration.camera.width == 32
    imgs = list(ds.stream())
    assert len(imgs) == 2 and ds.skips.total() == 0  # the bad bytes are not decoded yet
    good, bad = imgs
    assert isinstance(good, Image) and isinstance(bad, Image)
    assert good.encoding is ImageEncoding.COMPRESSED
    assert np.array_equal(good.gray(), cv2.cvtColor(src, cv2.COLOR_BGR2GRAY))
    with pytest.raises(DataFormatError, match="cannot decode"):
        bad.gray()


def test_ambiguous_and_missing_topics(make_bag: Callable[..., Path]) -> None:
    def build(m: Msgs) -> list[Entry]:
        return [("/gps1/fix", FIX, T0, m.fix(T0, 36.0, 127.0, 1.0)),
                ("/gps2/fix", FIX, T0 + MS, m.fix(T0 + MS, 37.0, 128.0, 1.0)),
                ("/odom", ODOM, T0, m.odom(T0, 1.0, 0.0))]

    path = make_bag(build)
    with pytest.raises(DatasetError, match=r"rosbag\.gps_topic") as exc:
        RosbagDataset(path)
    assert "/gps1/fix" in str(exc.value) and "/gps2/fix" in str(exc.value)

    ds = RosbagDataset(path, config=RosbagConfig(gps_topic="/gps2/fix"))
    fixes = [x for x in ds.stream() if isinstance(x, GpsFix)]
    assert [f.lat_deg for f in fixes] == [37.0]

    with pytest.raises(DatasetError, match="not in the bag") as exc:
        RosbagDataset(path, config=RosbagConfig(gps_topic="/gps/fix"))
    assert "/gps1/fix" in str(exc.value) and "/odom" in str(exc.value)
    with pytest.raises(DatasetError, match="has type nav_msgs/msg/Odometry"):
        RosbagDataset(path, config=RosbagConfig(gps_topic="/odom"))


def test_raw_and_compressed_image_topics_are_ambiguous(make_bag: Callable[..., Path]) -> None:
    grey = np.zeros((4, 4), dtype=np.uint8)
    ok, png = cv2.imencode(".png", grey)
    path = make_bag(lambda m: [("/cam/image", IMG, T0, m.image(T0, "mono8", grey)),
                               ("/cam/image/compressed", CIMG, T0,
                                m.compressed(T0, png.tobytes()))])
    with pytest.raises(DatasetError, match=r"rosbag\.image_topic"):
        RosbagDataset(path)
    ds = RosbagDataset(path, config=RosbagConfig(image_topic="/cam/image"))
    assert ds.sensors() == ["camera"] and ds.calibration.camera is None


def test_is_rosbag_and_unopenable(tmp_path: Path) -> None:
    junk = tmp_path / "junk.bag"
    junk.write_bytes(b"this is not a bag")
    assert is_rosbag(junk)
    with pytest.raises(DatasetError, match="cannot open bag"):
        RosbagDataset(junk)
    (tmp_path / "notes.txt").write_text("x")
    assert not is_rosbag(tmp_path / "notes.txt")
    assert not is_rosbag(tmp_path)  # no metadata.yaml
    ros2 = tmp_path / "r2"
    ros2.mkdir()
    (ros2 / "metadata.yaml").write_text("rosbag2_bagfile_information: {}\n")
    assert not is_rosbag(ros2)  # no storage file
    (ros2 / "r2_0.mcap").write_bytes(b"")
    assert is_rosbag(ros2)
    with pytest.raises(DatasetError, match="cannot open bag"):
        RosbagDataset(ros2)
    with pytest.raises(DatasetError, match="no such file"):
        RosbagDataset(tmp_path / "missing.bag")
    with pytest.raises(DatasetError, match="not a ROS bag"):
        RosbagDataset(tmp_path / "notes.txt")


def test_import_is_lazy() -> None:
    code = ("import sys, gpsvwo.datasets.rosbag; "
            "print('rosbags' in sys.modules, 'cv2' in sys.modules)")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         check=True)
    assert out.stdout.split() == ["False", "False"]
