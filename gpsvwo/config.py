"""Frozen, validated configuration dataclasses, loaded from YAML or a dict.

One dataclass per component (conventions.md §8), each defined next to its component and
validated in its ``__post_init__``; this module holds the generic loader (:func:`from_dict`,
:func:`to_dict`, :func:`read_yaml_mapping`) and the reader's section. An unknown key is a
:class:`gpsvwo.errors.ConfigError` that names the key and lists the valid ones. The root of
a run's configuration is :class:`gpsvwo.run_config.Config` (it ties the front-end and the
back-ends together, which core modules may not import). Tuning lives in these files;
calibration stays in the data set's files.
"""

from __future__ import annotations

import dataclasses
import difflib
import enum
import types
import typing
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, TypeVar, get_args, get_origin, get_type_hints

from gpsvwo.errors import ConfigError

T = TypeVar("T")


def _check(cond: bool, key: str, msg: str) -> None:
    if not cond:
        raise ConfigError(f"{key}: {msg}")


@dataclass(frozen=True)
class RosbagConfig:
    """Which topics of a ROS bag to read; ``None`` means detect (only one topic of the type).

    Attributes:
        odom_topic: ``nav_msgs/Odometry`` wheel odometry; its body twist is used.
        joint_state_topic: ``sensor_msgs/JointState`` with wheel angles (rad).
        left_wheel_joint: joint name of the left wheel (default: the name containing "left").
        right_wheel_joint: joint name of the right wheel (default: containing "right").
        gps_topic: ``sensor_msgs/NavSatFix``.
        image_topic: ``sensor_msgs/Image`` or ``sensor_msgs/CompressedImage``.
        camera_info_topic: ``sensor_msgs/CameraInfo`` for the intrinsics.
        wheel_radius_m: wheel radius for joint-state wheel angles, m.
        wheelbase_m: distance between the wheels for joint-state wheel angles, m.
    """

    odom_topic: str | None = None
    joint_state_topic: str | None = None
    left_wheel_joint: str | None = None
    right_wheel_joint: str | None = None
    gps_topic: str | None = None
    image_topic: str | None = None
    camera_info_topic: str | None = None
    wheel_radius_m: float | None = None
    wheelbase_m: float | None = None

    def __post_init__(self) -> None:
        for k in ("wheel_radius_m", "wheelbase_m"):
            v = getattr(self, k)
            _check(v is None or v > 0, f"rosbag.{k}", f"must be > 0, got {v}")


@dataclass(frozen=True)
class DatasetConfig:
    """How to read a data set.

    Attributes:
        strict: turn every skipped record into an error.
        utm_zone: UTM zone of the ground truth (KAIST: 52).
        utm_northern: northern hemisphere.
        gps_lever_arm_m: antenna position ``p_O_G`` in the odometer frame, m. ``None`` takes
            the reader's default: (-0.32, 0, 1.75) m for KAIST folders (the KAIST car; no
            file holds it), zero for ROS bags.
        origin_lat_lon_alt: origin of E, (deg, deg, m); ``None`` = the first GPS fix.
        rosbag: topic selection for ROS bags.
    """

    strict: bool = False
    utm_zone: int = 52
    utm_northern: bool = True
    gps_lever_arm_m: tuple[float, float, float] | None = None
    origin_lat_lon_alt: tuple[float, float, float] | None = None
    rosbag: RosbagConfig = field(default_factory=RosbagConfig)

    def __post_init__(self) -> None:
        _check(1 <= self.utm_zone <= 60, "dataset.utm_zone", f"must be 1..60, got {self.utm_zone}")
        if self.origin_lat_lon_alt is not None:
            lat, lon, _ = self.origin_lat_lon_alt
            _check(-90 <= lat <= 90 and -180 <= lon <= 180, "dataset.origin_lat_lon_alt",
                   f"latitude/longitude out of range: {self.origin_lat_lon_alt}")


# --------------------------------------------------------------------------- loading
def _convert(value: Any, tp: Any, key: str) -> Any:
    """Convert a YAML value to the annotated type ``tp`` or raise ConfigError naming ``key``."""
    origin = get_origin(tp)
    if tp is Any:
        return value
    if origin in (typing.Union, types.UnionType):
        args = get_args(tp)
        if value is None and type(None) in args:
            return None
        errors = []
        for a in args:
            if a is type(None):
                continue
            try:
                return _convert(value, a, key)
            except ConfigError as e:
                errors.append(str(e))
        raise ConfigError(errors[0] if len(errors) == 1 else f"{key}: invalid value {value!r}")
    if origin is typing.Literal:
        _check(value in get_args(tp), key, f"must be one of {list(get_args(tp))}, got {value!r}")
        return value
    if origin is tuple:
        args = get_args(tp)
        _check(isinstance(value, list | tuple), key, f"expected a list, got {value!r}")
        if len(args) == 2 and args[1] is Ellipsis:
            return tuple(_convert(v, args[0], f"{key}[{i}]") for i, v in enumerate(value))
        _check(len(value) == len(args), key, f"expected {len(args)} values, got {len(value)}")
        pairs = enumerate(zip(value, args, strict=True))
        return tuple(_convert(v, a, f"{key}[{i}]") for i, (v, a) in pairs)
    if origin is list:
        (a,) = get_args(tp)
        _check(isinstance(value, list | tuple), key, f"expected a list, got {value!r}")
        return [_convert(v, a, f"{key}[{i}]") for i, v in enumerate(value)]
    if dataclasses.is_dataclass(tp) and isinstance(tp, type):
        _check(isinstance(value, Mapping), key, f"expected a mapping, got {value!r}")
        return from_dict(tp, value, prefix=key)
    if isinstance(tp, type) and issubclass(tp, enum.Enum):
        try:
            return tp(value)
        except ValueError:
            raise ConfigError(
                f"{key}: must be one of {[m.value for m in tp]}, got {value!r}") from None
    if tp is bool:
        _check(isinstance(value, bool), key, f"expected true/false, got {value!r}")
        return value
    if tp is int:
        _check(isinstance(value, int) and not isinstance(value, bool), key,
               f"expected an integer, got {value!r}")
        return value
    if tp is float:
        _check(isinstance(value, int | float) and not isinstance(value, bool), key,
               f"expected a number, got {value!r}")
        return float(value)
    if tp is str:
        _check(isinstance(value, str), key, f"expected a string, got {value!r}")
        return value
    if tp is Path:
        _check(isinstance(value, str | Path), key, f"expected a path, got {value!r}")
        return Path(value)
    raise ConfigError(f"{key}: unsupported config type {tp!r}")


def from_dict(cls: type[T], data: Mapping[str, Any], prefix: str = "") -> T:
    """Build the dataclass ``cls`` from a mapping, validating keys and types.

    Raises:
        ConfigError: for an unknown key (the message lists the valid keys), a value of the
            wrong type, or a value ``__post_init__`` rejects.
    """
    if not dataclasses.is_dataclass(cls):
        raise TypeError(f"{cls!r} is not a dataclass")
    hints = get_type_hints(cls)
    fields = {f.name: f for f in dataclasses.fields(cls) if f.init}
    kwargs: dict[str, Any] = {}
    for k, v in data.items():
        full = f"{prefix}.{k}" if prefix else str(k)
        if k not in fields:
            close = difflib.get_close_matches(str(k), list(fields), n=1)
            hint = f" (did you mean '{close[0]}'?)" if close else ""
            raise ConfigError(
                f"unknown config key '{full}'{hint}; valid keys"
                f"{' of ' + prefix if prefix else ''}: {', '.join(sorted(fields))}")
        kwargs[k] = _convert(v, hints[k], full)
    try:
        return cls(**kwargs)
    except ConfigError:
        raise
    except (TypeError, ValueError) as e:
        raise ConfigError(f"{prefix or cls.__name__}: {e}") from None


def to_dict(cfg: Any) -> Any:
    """Plain-data (YAML-safe) view of a config dataclass."""
    if dataclasses.is_dataclass(cfg) and not isinstance(cfg, type):
        return {f.name: to_dict(getattr(cfg, f.name)) for f in dataclasses.fields(cfg)}
    if isinstance(cfg, enum.Enum):
        return cfg.value
    if isinstance(cfg, tuple | list):
        return [to_dict(v) for v in cfg]
    if isinstance(cfg, Path):
        return str(cfg)
    return cfg


def read_yaml_mapping(path: str | Path) -> dict[str, Any]:
    """Read a YAML file whose top level is a mapping (an empty file gives ``{}``).

    Raises:
        ConfigError: the file cannot be read, is not valid YAML, or is not a mapping.
    """
    import yaml

    path = Path(path)
    try:
        text = path.read_text(encoding="utf-8")
    except OSError as e:
        raise ConfigError(f"cannot read config file {path}: {e.strerror}") from None
    try:
        data = yaml.safe_load(text)
    except yaml.YAMLError as e:
        raise ConfigError(f"{path}: invalid YAML: {e}") from None
    if data is None:
        return {}
    if not isinstance(data, Mapping):
        raise ConfigError(f"{path}: the top level must be a mapping, got {type(data).__name__}")
    return dict(data)
