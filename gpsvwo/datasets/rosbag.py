"""ROS1 / ROS2 bag reader: odometry, joint states, NavSatFix and images as one sorted stream.

Built on ``rosbags.highlevel.AnyReader``. Message types and what they become:

- ``nav_msgs/msg/Odometry`` -> :class:`~gpsvwo.types.WheelTwist` (body twist ``v``, ``omega``);
- ``sensor_msgs/msg/JointState`` -> :class:`~gpsvwo.types.WheelAngles` (wheel angles, rad);
- ``sensor_msgs/msg/NavSatFix`` -> :class:`~gpsvwo.types.GpsFix` (covariance is ENU in ROS);
- ``sensor_msgs/msg/Image`` / ``CompressedImage`` -> :class:`~gpsvwo.types.Image`, decoded
  lazily to grey;
- ``sensor_msgs/msg/CameraInfo`` -> :class:`~gpsvwo.types.CameraCalibration` (first message).

rosbags, OpenCV and the typestores are imported inside the methods, so importing
``gpsvwo.datasets`` stays cheap.
"""

from __future__ import annotations

import heapq
import math
from collections import deque
from collections.abc import Callable, Iterable, Iterator, Sequence
from contextlib import contextmanager
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
from numpy.typing import NDArray

from gpsvwo.config import RosbagConfig
from gpsvwo.datasets.base import (
    FROM_CONFIG,
    FROM_DEFAULT,
    SENSOR_NAMES,
    Assumption,
    Dataset,
    gps_covariance_problem,
)
from gpsvwo.errors import DataFormatError, DatasetError
from gpsvwo.types import (
    Calibration,
    CameraCalibration,
    EncoderCalibration,
    GpsFix,
    Image,
    ImageEncoding,
    Measurement,
    Trajectory,
    WheelAngles,
    WheelTwist,
)

if TYPE_CHECKING:
    from rosbags.highlevel import AnyReader

ODOMETRY = "nav_msgs/msg/Odometry"
JOINT_STATE = "sensor_msgs/msg/JointState"
NAV_SAT_FIX = "sensor_msgs/msg/NavSatFix"
IMAGE = "sensor_msgs/msg/Image"
COMPRESSED_IMAGE = "sensor_msgs/msg/CompressedImage"
CAMERA_INFO = "sensor_msgs/msg/CameraInfo"

#: ROS image encoding -> (our encoding, channels). ``8UC1``/``8UC3`` are the OpenCV aliases.
_RAW_ENCODINGS: dict[str, tuple[ImageEncoding, int]] = {
    "mono8": (ImageEncoding.MONO8, 1),
    "8uc1": (ImageEncoding.MONO8, 1),
    "bgr8": (ImageEncoding.BGR8, 3),
    "8uc3": (ImageEncoding.BGR8, 3),
    "rgb8": (ImageEncoding.RGB8, 3),
    "bayer_bggr8": (ImageEncoding.BAYER_BGGR8, 1),
    "bayer_rggb8": (ImageEncoding.BAYER_RGGB8, 1),
    "bayer_gbrg8": (ImageEncoding.BAYER_GBRG8, 1),
    "bayer_grbg8": (ImageEncoding.BAYER_GRBG8, 1),
}

#: ROS Bayer layout -> OpenCV conversion code name. OpenCV names the pattern by the second
#: row's 2nd/3rd pixels, so ROS ``bggr`` is OpenCV ``BayerRG`` (checked by a round-trip test).
_BAYER_TO_CV: dict[ImageEncoding, str] = {
    ImageEncoding.BAYER_BGGR8: "COLOR_BayerRG2GRAY",
    ImageEncoding.BAYER_RGGB8: "COLOR_BayerBG2GRAY",
    ImageEncoding.BAYER_GBRG8: "COLOR_BayerGR2GRAY",
    ImageEncoding.BAYER_GRBG8: "COLOR_BayerGB2GRAY",
}


def is_rosbag(path: str | Path) -> bool:
    """Whether ``path`` looks like a ROS bag.

    A ``.bag`` file is a ROS1 bag; a folder holding ``metadata.yaml`` and at least one
    ``.db3`` or ``.mcap`` file is a ROS2 bag.
    """
    p = Path(path)
    if p.is_file():
        return p.suffix == ".bag"
    if p.is_dir() and (p / "metadata.yaml").is_file():
        return any(f.suffix in (".db3", ".mcap") for f in p.iterdir() if f.is_file())
    return False


def _stamp_ns(msg: Any, bag_ns: int) -> int:
    """``header.stamp`` in ns when it is non-zero, else the bag receive time."""
    stamp = msg.header.stamp
    ns = int(stamp.sec) * 1_000_000_000 + int(stamp.nanosec)
    return ns if ns != 0 else int(bag_ns)


def _sigma(var: float) -> float:
    """1-sigma from a reported variance; NaN when the variance is not positive."""
    v = float(var)
    return math.sqrt(v) if v > 0 and math.isfinite(v) else float("nan")


def _raw_loader(data: Any, encoding: ImageEncoding, height: int, width: int, step: int,
                channels: int, source: str) -> Callable[[], NDArray[np.uint8]]:
    """Closure decoding a raw ``sensor_msgs/Image`` buffer to ``(H, W) uint8`` grey on call."""

    def load() -> NDArray[np.uint8]:
        import cv2

        buf = np.frombuffer(data, dtype=np.uint8)
        need = step * height
        if buf.size < need:  # last row stored without its padding
            buf = np.concatenate([buf, np.zeros(need - buf.size, dtype=np.uint8)])
        rows = buf[:need].reshape(height, step)[:, : width * channels]
        if channels == 3:
            px = np.ascontiguousarray(rows.reshape(height, width, 3))
        else:
            px = np.ascontiguousarray(rows)
        try:
            if encoding is ImageEncoding.MONO8:
                return px
            if encoding is ImageEncoding.BGR8:
                return np.asarray(cv2.cvtColor(px, cv2.COLOR_BGR2GRAY), dtype=np.uint8)
            if encoding is ImageEncoding.RGB8:
                return np.asarray(cv2.cvtColor(px, cv2.COLOR_RGB2GRAY), dtype=np.uint8)
            code = getattr(cv2, _BAYER_TO_CV[encoding])
            return np.asarray(cv2.cvtColor(px, code), dtype=np.uint8)
        except cv2.error as e:
            raise DataFormatError(f"cannot decode {encoding.value} image: {e}",
                                  file=source) from None

    return load


def _compressed_loader(data: Any, source: str) -> Callable[[], NDArray[np.uint8]]:
    """Closure decoding a ``sensor_msgs/CompressedImage`` to ``(H, W) uint8`` grey on call."""

    def load() -> NDArray[np.uint8]:
        import cv2

        buf = np.frombuffer(data, dtype=np.uint8)
        # Decode as stored, then convert with cvtColor, so a PNG/JPEG frame gives the same
        # grey as the raw bgr8 frame (IMREAD_GRAYSCALE uses the codec's own weights).
        img = cv2.imdecode(buf, cv2.IMREAD_UNCHANGED) if buf.size else None
        if img is None:
            raise DataFormatError("cannot decode compressed image", file=source)
        if img.dtype != np.uint8:
            raise DataFormatError(f"cannot decode compressed image: {img.dtype} pixels, "
                                  "expected 8-bit", file=source)
        if img.ndim == 3 and img.shape[2] == 3:
            img = cv2.cvtColor(img, cv2.COLOR_BGR2GRAY)
        elif img.ndim == 3 and img.shape[2] == 4:
            img = cv2.cvtColor(img, cv2.COLOR_BGRA2GRAY)
        elif img.ndim == 3 and img.shape[2] == 1:
            img = img[..., 0]
        if img.ndim != 2:
            raise DataFormatError(f"cannot decode compressed image: shape {img.shape}",
                                  file=source)
        return np.ascontiguousarray(img, dtype=np.uint8)

    return load


class RosbagDataset(Dataset):
    """A ROS1 (``.bag``) or ROS2 (folder) recording read through rosbags.

    Topics are taken from :class:`~gpsvwo.config.RosbagConfig`; a topic left ``None`` is
    detected when the bag holds exactly one topic of the type. The wheel source is one of
    odometry or joint states: when neither is configured and both exist, joint states are
    used only if ``wheel_radius_m`` and ``wheelbase_m`` are set; configuring either wheel topic
    turns detection of the other off (configuring both reads both).

    Args:
        path: the ``.bag`` file or the ROS2 bag folder.
        config: topic selection (default: detect everything).
        strict: turn every skipped message into a :class:`DataFormatError`.
        gps_lever_arm_m: antenna position ``p_O_G`` in the odometer frame, m (bags carry
            none); None: zero (recorded as a default in :attr:`assumptions`).

    Raises:
        DatasetError: the bag cannot be opened, a configured topic is missing or has the
            wrong type, or a topic type is ambiguous (the message names the config key).
    """

    #: Reorder window, ns of bag (receive) time: a message stays at most this long in the
    #: buffer that sorts the stream by stamp.
    REORDER_WINDOW_NS: int = 500_000_000

    def __init__(self, path: str | Path, *, config: RosbagConfig | None = None,
                 strict: bool = False,
                 gps_lever_arm_m: Sequence[float] | None = None) -> None:
        super().__init__(Path(path), strict=strict)
        if not self.path.exists():
            raise DatasetError(f"{self.path}: no such file or folder")
        if not is_rosbag(self.path):
            raise DatasetError(
                f"{self.path}: not a ROS bag (expected a .bag file or a folder with "
                "metadata.yaml and .db3/.mcap files)")
        self.config = config if config is not None else RosbagConfig()
        self.is_ros2 = self.path.is_dir()
        p_O_G = np.asarray((0.0, 0.0, 0.0) if gps_lever_arm_m is None else gps_lever_arm_m,
                           dtype=np.float64)
        if p_O_G.shape != (3,):
            raise DatasetError(f"gps_lever_arm_m must have 3 values, got {p_O_G.shape}")

        self._span_ns: tuple[int, int] | None = None
        with self._open() as reader:
            self.topic_types: dict[str, str] = {
                name: str(info.msgtype) for name, info in reader.topics.items()
                if info.msgtype is not None}
            try:
                self._span_ns = (int(reader.start_time), int(reader.end_time))
            except Exception:  # an empty or odd bag: no duration hint
                self._span_ns = None
            self._resolve_topics()
            camera = self._read_camera_info(reader) if self.camera_info_topic else None

        encoder = None
        if self.joint_state_topic is not None:
            r, b = self.config.wheel_radius_m, self.config.wheelbase_m
            if r is not None and b is not None:
                encoder = EncoderCalibration(resolution=2 * math.pi, left_diameter_m=2 * r,
                                             right_diameter_m=2 * r, wheelbase_m=b)
            else:
                self.warn("joint states give wheel angles but rosbag.wheel_radius_m / "
                          "rosbag.wheelbase_m are not set: no encoder calibration")
        self._calibration = Calibration(encoder=encoder, camera=camera, p_O_G=p_O_G)
        self._joint_names_warned = False
        if encoder is not None:
            self.assumptions.append(Assumption(
                "wheel radius and wheel base", [self.config.wheel_radius_m,
                                                self.config.wheelbase_m], "m", FROM_CONFIG,
                "dataset.rosbag.wheel_radius_m, dataset.rosbag.wheelbase_m",
                f"for the wheel angles of {self.joint_state_topic}"))
        if camera is not None:
            self.assumptions.append(Assumption(
                "camera intrinsics (fx, fy, cx, cy)", [camera.fx, camera.fy, camera.cx,
                                                       camera.cy], "px",
                f"{self.path.name}:{self.camera_info_topic}"))
        lever = [float(x) for x in p_O_G]
        self.assumptions.append(
            Assumption("GPS lever arm p_O_G", lever, "m", FROM_CONFIG, "dataset.gps_lever_arm_m")
            if gps_lever_arm_m is not None else
            Assumption("GPS lever arm p_O_G", lever, "m", FROM_DEFAULT,
                       "dataset.gps_lever_arm_m",
                       "the antenna at the vehicle origin, as ROS bags hold no lever arm"))

    # ----------------------------------------------------------------------- opening
    @contextmanager
    def _open(self) -> Iterator[AnyReader]:
        """Open the bag with AnyReader; every failure becomes a DatasetError with the reason."""
        from rosbags.highlevel import AnyReader
        from rosbags.typesys import Stores, get_typestore

        default = get_typestore(Stores.ROS2_HUMBLE) if self.is_ros2 else None
        try:
            reader = AnyReader([self.path], default_typestore=default)
            reader.open()
        except Exception as e:  # rosbags raises several unrelated types for broken bags
            raise DatasetError(f"{self.path}: cannot open bag: {e}") from None
        try:
            yield reader
        finally:
            try:
                reader.close()
            except Exception:  # closing a broken bag must not mask the original error
                pass

    # ----------------------------------------------------------------------- topics
    def _present(self) -> str:
        return ", ".join(f"{t} ({ty})" for t, ty in sorted(self.topic_types.items())) or "none"

    def _candidates(self, types: Iterable[str]) -> list[str]:
        wanted = set(types)
        return sorted(t for t, ty in self.topic_types.items() if ty in wanted)

    def _configured(self, key: str, topic: str, types: Sequence[str]) -> str:
        if topic not in self.topic_types:
            raise DatasetError(
                f"{self.path}: rosbag.{key} = {topic!r} is not in the bag; topics present: "
                f"{self._present()}")
        if self.topic_types[topic] not in types:
            raise DatasetError(
                f"{self.path}: rosbag.{key} = {topic!r} has type {self.topic_types[topic]}, "
                f"expected {' or '.join(types)}")
        return topic

    def _detect(self, key: str, types: Sequence[str], prefer: str | None = None) -> str | None:
        cands = self._candidates(types)
        if len(cands) <= 1:
            return cands[0] if cands else None
        if prefer is not None and prefer in cands:
            return prefer
        raise DatasetError(
            f"{self.path}: the bag holds {len(cands)} {' / '.join(types)} topics "
            f"({', '.join(cands)}); set rosbag.{key} to choose one")

    def _resolve_topics(self) -> None:
        cfg = self.config
        odom_t, joint_t = (ODOMETRY,), (JOINT_STATE,)
        if cfg.odom_topic is not None or cfg.joint_state_topic is not None:
            self.odom_topic = (None if cfg.odom_topic is None
                               else self._configured("odom_topic", cfg.odom_topic, odom_t))
            self.joint_state_topic = (
                None if cfg.joint_state_topic is None
                else self._configured("joint_state_topic", cfg.joint_state_topic, joint_t))
        else:
            have_odom = bool(self._candidates(odom_t))
            have_joint = bool(self._candidates(joint_t))
            scale = cfg.wheel_radius_m is not None and cfg.wheelbase_m is not None
            self.odom_topic = self.joint_state_topic = None
            if have_joint and (scale or not have_odom):
                self.joint_state_topic = self._detect("joint_state_topic", joint_t)
                if have_odom:
                    self.warn("using joint states for the wheels; odometry topics ignored")
            elif have_odom:
                self.odom_topic = self._detect("odom_topic", odom_t)
                if have_joint:
                    self.warn("using wheel odometry; joint states ignored (set "
                              "rosbag.wheel_radius_m and rosbag.wheelbase_m to use them)")

        gps_t = (NAV_SAT_FIX,)
        self.gps_topic = (self._configured("gps_topic", cfg.gps_topic, gps_t)
                          if cfg.gps_topic is not None else self._detect("gps_topic", gps_t))
        img_t = (IMAGE, COMPRESSED_IMAGE)
        self.image_topic = (self._configured("image_topic", cfg.image_topic, img_t)
                            if cfg.image_topic is not None
                            else self._detect("image_topic", img_t))
        info_t = (CAMERA_INFO,)
        if cfg.camera_info_topic is not None:
            self.camera_info_topic: str | None = self._configured(
                "camera_info_topic", cfg.camera_info_topic, info_t)
        elif self.image_topic is None:
            self.camera_info_topic = None
        else:
            # Several cameras: take the camera_info next to the image topic.
            sibling = self.image_topic.rsplit("/", 1)[0] + "/camera_info"
            if self.image_topic.endswith("/compressed"):
                sibling = self.image_topic.rsplit("/", 2)[0] + "/camera_info"
            self.camera_info_topic = self._detect("camera_info_topic", info_t, prefer=sibling)

    @property
    def selected_topics(self) -> dict[str, str]:
        """Role (``odom``, ``joint_state``, ``gps``, ``image``, ``camera_info``) -> topic read."""
        roles = {"odom": self.odom_topic, "joint_state": self.joint_state_topic,
                 "gps": self.gps_topic, "image": self.image_topic,
                 "camera_info": self.camera_info_topic}
        return {k: v for k, v in roles.items() if v is not None}

    def _read_camera_info(self, reader: AnyReader) -> CameraCalibration | None:
        """Intrinsics from the first CameraInfo message, or None (with a warning)."""
        topic = self.camera_info_topic
        conns = [c for c in reader.connections if c.topic == topic]
        try:
            for conn, _, raw in reader.messages(connections=conns):
                msg: Any = reader.deserialize(raw, conn.msgtype)
                break
            else:
                self.warn(f"{topic}: no CameraInfo message; no camera intrinsics")
                return None
            # ROS2 names the fields k/d, ROS1 K/D.
            K = np.asarray(msg.k if hasattr(msg, "k") else msg.K, dtype=np.float64)
            K = K.reshape(3, 3)
            D = np.asarray(msg.d if hasattr(msg, "d") else msg.D, dtype=np.float64).ravel()
            model = str(msg.distortion_model).lower()
            width, height = int(msg.width), int(msg.height)
        except Exception as e:
            self.warn(f"{topic}: unreadable CameraInfo ({e}); no camera intrinsics")
            return None
        if model not in ("plumb_bob", "radtan", "") or D.size > 5:
            self.warn(f"{topic}: distortion model {model!r} with {D.size} coefficients is "
                      "not plumb_bob; no camera intrinsics")
            return None
        if K[0, 0] <= 0 or K[1, 1] <= 0 or width <= 0 or height <= 0:
            self.warn(f"{topic}: uncalibrated CameraInfo (zero K or size); no intrinsics")
            return None
        return CameraCalibration(width=width, height=height, K=K,
                                 distortion=np.pad(D, (0, 5 - D.size)),
                                 distortion_model="plumb_bob")

    # ----------------------------------------------------------------------- contract
    @property
    def format_name(self) -> str:
        """``"ros1-bag"`` or ``"ros2-bag"``."""
        return "ros2-bag" if self.is_ros2 else "ros1-bag"

    @property
    def calibration(self) -> Calibration:
        """Encoder (joint states + configured wheel sizes), camera (CameraInfo), ``p_O_G``."""
        return self._calibration

    def sensors(self) -> list[str]:
        """``wheel``, ``gps``, ``camera`` as present (a bag has no ground truth)."""
        present = {"wheel": self.odom_topic is not None or self.joint_state_topic is not None,
                   "gps": self.gps_topic is not None, "camera": self.image_topic is not None}
        return [s for s in SENSOR_NAMES if present.get(s, False)]

    def ground_truth(self) -> Trajectory | None:
        """Always None: bags carry no ground truth."""
        return None

    def source_of(self, sensor: str) -> str | None:
        """``bag:topic`` of ``sensor`` (None when it has no topic)."""
        topic = {"wheel": self.odom_topic or self.joint_state_topic, "gps": self.gps_topic,
                 "camera": self.image_topic}.get(sensor)
        return None if topic is None else f"{self.path.name}:{topic}"

    def duration_hint_s(self) -> float | None:
        """The bag's span from its metadata (first to last message), s."""
        if self._span_ns is None or self._span_ns[1] < self._span_ns[0]:
            return None
        return (self._span_ns[1] - self._span_ns[0]) * 1e-9

    def stream(self, sensors: Iterable[str] | None = None) -> Iterator[Measurement]:
        """Yield every valid measurement sorted by stamp (ties keep bag order).

        A heap holds each message for at most :attr:`REORDER_WINDOW_NS` of bag time; a
        message whose stamp is older than one already yielded is skipped
        (``"<sensor>: out-of-order stamp"``), as is a repeat of a topic's stamp.

        Args:
            sensors: restrict to these sensor names (default: all present).

        Raises:
            DatasetError: unknown sensor name, or the bag breaks while being read.
        """
        wanted = set(self.sensors() if sensors is None else sensors)
        if unknown := wanted - set(SENSOR_NAMES):
            raise DatasetError(f"unknown sensor name(s) {sorted(unknown)}; valid: "
                               f"{', '.join(SENSOR_NAMES)}")
        roles: dict[str, tuple[str, Callable[[Any, int, str, int], Measurement | None]]] = {}
        if "wheel" in wanted and self.odom_topic is not None:
            roles[self.odom_topic] = ("wheel", self._odometry)
        if "wheel" in wanted and self.joint_state_topic is not None:
            roles[self.joint_state_topic] = ("wheel", self._joint_state)
        if "gps" in wanted and self.gps_topic is not None:
            roles[self.gps_topic] = ("gps", self._nav_sat_fix)
        if "camera" in wanted and self.image_topic is not None:
            conv = (self._image if self.topic_types[self.image_topic] == IMAGE
                    else self._compressed)
            roles[self.image_topic] = ("camera", conv)
        if not roles:
            return
        yield from self._sorted(roles)

    # ----------------------------------------------------------------------- streaming
    def _sorted(self, roles: dict[str, tuple[str, Callable[[Any, int, str, int],
                                                             Measurement | None]]]
                ) -> Iterator[Measurement]:
        heap: list[tuple[int, int, Measurement, str]] = []
        arrivals: deque[tuple[int, int]] = deque()  # (bag ns, seq) in arrival order
        done: set[int] = set()  # seqs popped from the heap but still in ``arrivals``
        pending: dict[str, set[int]] = {t: set() for t in roles}
        last_topic: dict[str, int] = {}
        last_out: int | None = None
        index = dict.fromkeys(roles, 0)
        seq = 0

        def pop() -> Measurement:
            nonlocal last_out
            stamp, s, meas, topic = heapq.heappop(heap)
            done.add(s)
            pending[topic].discard(stamp)
            last_topic[topic] = stamp
            last_out = stamp
            return meas

        with self._open() as reader:
            conns = [c for c in reader.connections if c.topic in roles]
            messages = reader.messages(connections=conns)
            while True:
                try:
                    item = next(messages, None)
                except Exception as e:
                    raise DatasetError(f"{self.path}: cannot read messages: {e}") from None
                if item is None:
                    break
                conn, bag_ns, raw = item
                topic = conn.topic
                sensor, convert = roles[topic]
                index[topic] += 1
                i = index[topic]
                file = f"{self.path}:{topic}"
                try:
                    msg = reader.deserialize(raw, conn.msgtype)
                except Exception as e:
                    self.skips.skip(f"{sensor}: undeserializable message",
                                    f"{type(e).__name__}: {e}", file=file, line=i)
                    continue
                try:
                    meas = convert(msg, int(bag_ns), topic, i)
                except DataFormatError:
                    raise
                except Exception as e:
                    self.skips.skip(f"{sensor}: malformed message",
                                    f"{type(e).__name__}: {e}", file=file, line=i)
                    continue
                if meas is None:
                    continue
                stamp = meas.stamp_ns
                if stamp in pending[topic] or last_topic.get(topic) == stamp:
                    self.skips.skip(f"{sensor}: duplicate stamp", f"stamp {stamp} ns repeated",
                                    file=file, line=i)
                    continue
                if last_out is not None and stamp < last_out:
                    self.skips.skip(f"{sensor}: out-of-order stamp",
                                    f"stamp {stamp} ns is {(last_out - stamp) * 1e-9:.3f} s "
                                    "older than one already yielded", file=file, line=i)
                    continue
                heapq.heappush(heap, (stamp, seq, meas, topic))
                pending[topic].add(stamp)
                arrivals.append((int(bag_ns), seq))
                seq += 1
                horizon = int(bag_ns) - self.REORDER_WINDOW_NS
                while arrivals:
                    t_arr, s_arr = arrivals[0]
                    if s_arr in done:
                        arrivals.popleft()
                        done.discard(s_arr)
                    elif t_arr < horizon:
                        yield pop()
                    else:
                        break
        while heap:
            yield pop()

    # ----------------------------------------------------------------------- converters
    def _odometry(self, msg: Any, bag_ns: int, topic: str, i: int) -> Measurement | None:
        tw = msg.twist
        v, w = float(tw.twist.linear.x), float(tw.twist.angular.z)
        if not (math.isfinite(v) and math.isfinite(w)):
            self.skips.skip("wheel: non-finite twist", f"v={v}, omega={w}",
                            file=f"{self.path}:{topic}", line=i)
            return None
        cov = np.asarray(tw.covariance, dtype=np.float64).ravel()
        sv, sw = (_sigma(cov[0]), _sigma(cov[35])) if cov.size == 36 else (math.nan, math.nan)
        return WheelTwist(_stamp_ns(msg, bag_ns), v, w, sv, sw)

    def _wheel_joint(self, names: list[str], side: str) -> int | None:
        configured = (self.config.left_wheel_joint if side == "left"
                      else self.config.right_wheel_joint)
        if configured is not None:
            return names.index(configured) if configured in names else None
        cands = [k for k, n in enumerate(names) if side in n.lower()]
        if len(cands) > 1:
            wheels = [k for k in cands if "wheel" in names[k].lower()]
            cands = wheels or cands
            if len(cands) > 1 and not self._joint_names_warned:
                self._joint_names_warned = True
                self.warn(f"several {side} joints ({', '.join(names[k] for k in cands)}); "
                          f"using {names[cands[0]]!r} (set rosbag.{side}_wheel_joint)")
        return cands[0] if cands else None

    def _joint_state(self, msg: Any, bag_ns: int, topic: str, i: int) -> Measurement | None:
        names = [str(n) for n in msg.name]
        pos = np.asarray(msg.position, dtype=np.float64).ravel()
        file = f"{self.path}:{topic}"
        il, ir = self._wheel_joint(names, "left"), self._wheel_joint(names, "right")
        if il is None or ir is None or il == ir:
            self.skips.skip("wheel: joint state without wheel joints",
                            f"joints {names}", file=file, line=i)
            return None
        if max(il, ir) >= pos.size:
            self.skips.skip("wheel: joint state without positions",
                            f"{len(names)} names but {pos.size} positions", file=file, line=i)
            return None
        left, right = float(pos[il]), float(pos[ir])
        if not (math.isfinite(left) and math.isfinite(right)):
            self.skips.skip("wheel: non-finite wheel angle", f"left={left}, right={right}",
                            file=file, line=i)
            return None
        return WheelAngles(_stamp_ns(msg, bag_ns), left, right)

    def _nav_sat_fix(self, msg: Any, bag_ns: int, topic: str, i: int) -> Measurement | None:
        file = f"{self.path}:{topic}"
        status = int(msg.status.status)
        if status < 0:
            self.skips.skip("gps: no fix (status < 0)", f"status {status}", file=file, line=i)
            return None
        lat, lon, alt = float(msg.latitude), float(msg.longitude), float(msg.altitude)
        if not (math.isfinite(lat) and math.isfinite(lon)
                and -90.0 <= lat <= 90.0 and -180.0 <= lon <= 180.0):
            self.skips.skip("gps: invalid latitude/longitude", f"lat={lat}, lon={lon}",
                            file=file, line=i)
            return None
        if not math.isfinite(alt):
            self.skips.skip("gps: non-finite altitude", f"alt={alt}", file=file, line=i)
            return None
        if int(msg.position_covariance_type) == 0:
            cov = np.full((3, 3), np.nan)
        else:
            cov = np.asarray(msg.position_covariance, dtype=np.float64).reshape(3, 3)
            bad = gps_covariance_problem(cov)
            if bad is not None:
                self.skips.skip(f"gps: {bad[0]}", bad[1], file=file, line=i)
                return None
        return GpsFix(_stamp_ns(msg, bag_ns), lat, lon, alt, cov, status=status)

    def _image(self, msg: Any, bag_ns: int, topic: str, i: int) -> Measurement | None:
        file = f"{self.path}:{topic}"
        name = str(msg.encoding).lower()
        if name not in _RAW_ENCODINGS:
            self.skips.skip("camera: unsupported encoding", f"encoding {msg.encoding!r}",
                            file=file, line=i)
            return None
        enc, ch = _RAW_ENCODINGS[name]
        h, w, step = int(msg.height), int(msg.width), int(msg.step)
        size = len(msg.data)
        if h <= 0 or w <= 0 or step < w * ch or size < step * (h - 1) + w * ch:
            self.skips.skip("camera: image size mismatch",
                            f"{w}x{h} {name}, step {step}, {size} bytes", file=file, line=i)
            return None
        source = f"{self.path}:{topic}#{i}"
        load = _raw_loader(msg.data, enc, h, w, step, ch, source)
        return Image(_stamp_ns(msg, bag_ns), source, enc, load)

    def _compressed(self, msg: Any, bag_ns: int, topic: str, i: int) -> Measurement | None:
        file = f"{self.path}:{topic}"
        fmt = str(msg.format).lower()
        if "compresseddepth" in fmt:
            self.skips.skip("camera: unsupported encoding", f"format {msg.format!r}",
                            file=file, line=i)
            return None
        if len(msg.data) == 0:
            self.skips.skip("camera: empty compressed image", "no data", file=file, line=i)
            return None
        source = f"{self.path}:{topic}#{i}"
        return Image(_stamp_ns(msg, bag_ns), source, ImageEncoding.COMPRESSED,
                     _compressed_loader(msg.data, source))
