"""Frozen, validated configuration dataclasses, loaded from YAML or a dict.

One dataclass per component (conventions.md §8), each defined next to its component. This
module holds what every section shares:

* **Declared constraints.** A field states what it accepts in its annotation,
  ``Annotated[float, Range(gt=0)]``, ``Annotated[tuple[float, float, float],
  Each(Range(gt=0))]``, ``Literal[...]``, an enum or a nested section. A section derives
  from :class:`Section`, whose ``__post_init__`` checks every field against its type and its
  constraints once, whether the section comes from YAML (:func:`from_dict`) or from Python
  (``MsckfConfig(max_clones=1)``). A rule across fields that no single field can state is a
  declared :class:`Rule` in the section's ``RULES``. Every failure is a
  :class:`gpsvwo.errors.ConfigError` whose message starts with the dotted key
  (``gps.sigma_m: element 0: must be > 0, got -1.0``).
* **Composed sections.** A field made with :func:`composed` holds a section shared by
  several components (the back-ends' ``variant``, ``init``, ``gps``, ``recovery`` and
  ``visual``). The root configuration keeps one copy at the top level and hands it to
  every component that composes it; inside a component's YAML section such a key is an
  error that names the top-level key, and :func:`to_dict` writes it once.
* **Loading.** :func:`from_dict` builds a section from a mapping: an unknown key is an
  error naming it and listing the valid ones; a key of an older release is an error that
  names its new key or says why it went (:class:`Legacy`).

The root of a run's configuration is :class:`gpsvwo.run_config.Config` (it ties the
front-end and the back-ends together, which core modules may not import). Tuning lives in
these files; calibration stays in the data set's files.
"""

from __future__ import annotations

import dataclasses
import difflib
import enum
import math
import types
import typing
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Annotated, Any, ClassVar, TypeVar, get_args, get_origin, get_type_hints

from gpsvwo.errors import ConfigError

T = TypeVar("T")

__all__ = [
    "DatasetConfig", "Each", "Legacy", "Odd", "Range", "RosbagConfig", "Rule", "Section",
    "composed", "constraints_text", "from_dict", "read_yaml_mapping", "to_dict", "with_keys",
]


# --------------------------------------------------------------------------- constraints
def _num(x: float) -> str:
    return f"{x:g}"


@dataclass(frozen=True)
class Range:
    """A number within bounds (``gt``/``ge`` below, ``lt``/``le`` above); finite unless
    ``finite=False``."""

    gt: float | None = None
    ge: float | None = None
    lt: float | None = None
    le: float | None = None
    finite: bool = True

    @property
    def text(self) -> str:
        """The constraint in words (``> 0``, ``in (0, 1]``)."""
        lo = (f"({_num(self.gt)}" if self.gt is not None else
              f"[{_num(self.ge)}" if self.ge is not None else None)
        hi = (f"{_num(self.lt)})" if self.lt is not None else
              f"{_num(self.le)}]" if self.le is not None else None)
        if lo is not None and hi is not None:
            return f"in {lo}, {hi}"
        if lo is not None:
            return f"{'>' if self.gt is not None else '>='} {lo[1:]}"
        if hi is not None:
            return f"{'<' if self.lt is not None else '<='} {hi[:-1]}"
        return "finite" if self.finite else "any number"

    def check(self, v: Any) -> str | None:
        """``None`` when ``v`` satisfies the range, else what is wrong."""
        if self.finite and not math.isfinite(v):
            return f"must be finite, got {v!r}"
        ok = ((self.gt is None or v > self.gt) and (self.ge is None or v >= self.ge)
              and (self.lt is None or v < self.lt) and (self.le is None or v <= self.le))
        return None if ok else f"must be {self.text}, got {v!r}"


@dataclass(frozen=True)
class Each:
    """Every element of a tuple or list satisfies ``inner``."""

    inner: Range

    @property
    def text(self) -> str:
        """The constraint in words."""
        return f"each {self.inner.text}"

    def check(self, v: Any) -> str | None:
        """``None`` when every element passes, else the first failure."""
        for i, x in enumerate(v):
            msg = self.inner.check(x)
            if msg:
                return f"element {i}: {msg}"
        return None


@dataclass(frozen=True)
class Odd:
    """An odd integer (an image window side)."""

    text: ClassVar[str] = "odd"

    def check(self, v: Any) -> str | None:
        """``None`` for an odd value."""
        return None if v % 2 == 1 else f"must be odd, got {v!r}"


@dataclass(frozen=True)
class Rule:
    """A check across fields of one section: ``test(section)`` must hold.

    Attributes:
        key: the key the message is about (relative to the section).
        test: the condition on the section instance.
        message: what must hold; ``{name}`` fields are filled from the section.
    """

    key: str
    test: Callable[[Any], bool]
    message: str


def _split(tp: Any) -> tuple[Any, tuple[Any, ...]]:
    """``Annotated[T, c1, c2]`` -> ``(T, (c1, c2))``; other types -> ``(tp, ())``."""
    if get_origin(tp) is Annotated:
        base, *meta = get_args(tp)
        return base, tuple(m for m in meta if hasattr(m, "check"))
    return tp, ()


def constraints_text(tp: Any) -> str:
    """The declared constraints of an annotation in words ('' when there are none)."""
    if get_origin(tp) in (typing.Union, types.UnionType):
        return "; ".join(t for t in (constraints_text(a) for a in get_args(tp)) if t)
    return ", ".join(c.text for c in _split(tp)[1])


def _problem(v: Any, tp: Any) -> str | None:
    """What is wrong with ``v`` as a value of the annotation ``tp`` (None: nothing)."""
    tp, cons = _split(tp)
    origin = get_origin(tp)
    if tp is Any:
        return None
    if origin in (typing.Union, types.UnionType):
        args = get_args(tp)
        if v is None:
            return None if type(None) in args else "must not be null"
        probs = [_problem(v, a) for a in args if a is not type(None)]
        return None if any(p is None for p in probs) else probs[0]
    if v is None:
        return "must not be null"
    if origin is typing.Literal:
        ok = v in get_args(tp)
        return None if ok else f"must be one of {list(get_args(tp))}, got {v!r}"
    if isinstance(tp, type) and issubclass(tp, enum.Enum):
        if not isinstance(v, tp):
            return f"must be one of {[m.value for m in tp]}, got {v!r}"
    elif tp is bool:
        if not isinstance(v, bool):
            return f"expected true/false, got {v!r}"
    elif tp is int:
        if isinstance(v, bool) or not isinstance(v, int):
            return f"expected an integer, got {v!r}"
    elif tp is float:
        if isinstance(v, bool) or not isinstance(v, int | float):
            return f"expected a number, got {v!r}"
    elif tp is str:
        if not isinstance(v, str):
            return f"expected a string, got {v!r}"
    elif origin is tuple:
        args = get_args(tp)
        if not isinstance(v, tuple):
            return f"expected a tuple, got {v!r}"
        if not (len(args) == 2 and args[1] is Ellipsis):
            if len(v) != len(args):
                return f"expected {len(args)} values, got {len(v)}"
            for i, (x, a) in enumerate(zip(v, args, strict=True)):
                p = _problem(x, a)
                if p:
                    return f"element {i}: {p}"
    elif isinstance(tp, type) and not isinstance(v, tp):
        return f"expected a {tp.__name__}, got {type(v).__name__}"
    for c in cons:
        msg = c.check(v)
        if msg:
            return str(msg)
    return None


def composed(factory: Callable[[], Any], root_key: str) -> Any:
    """A field holding a section shared by several components, set at the root's
    ``root_key`` (see the module docstring)."""
    if isinstance(factory, type) and issubclass(factory, enum.Enum):
        raise TypeError("composed() takes a factory; give a lambda for an enum default")
    return field(default_factory=factory, metadata={"composed": root_key})


def composed_key(f: dataclasses.Field[Any]) -> str | None:
    """The root key a composed field comes from, or None for an own field."""
    key = f.metadata.get("composed")
    return str(key) if key is not None else None


class Section:
    """Base of the config dataclasses: the declared constraints are checked on construction.

    A subclass sets ``SECTION`` (its dotted path in the root configuration, the prefix of
    its messages) and, for checks across its fields, ``RULES``.
    """

    SECTION: ClassVar[str] = ""
    RULES: ClassVar[tuple[Rule, ...]] = ()

    def __post_init__(self) -> None:
        validate(self)


def _hints(cls: type) -> dict[str, Any]:
    return get_type_hints(cls, include_extras=True)


def validate(obj: Any) -> None:
    """Check every field of the section ``obj`` against its annotation, then its rules.

    Raises:
        ConfigError: ``"<section>.<key>: <what is wrong>"``.
    """
    cls = type(obj)
    prefix = getattr(cls, "SECTION", "")
    hints = _hints(cls)
    for f in dataclasses.fields(obj):
        if not f.init:
            continue
        key = composed_key(f) or (f"{prefix}.{f.name}" if prefix else f.name)
        msg = _problem(getattr(obj, f.name), hints[f.name])
        if msg:
            raise ConfigError(f"{key}: {msg}")
    for rule in getattr(cls, "RULES", ()):
        if not rule.test(obj):
            fields = {f.name: getattr(obj, f.name) for f in dataclasses.fields(obj)}
            key = f"{prefix}.{rule.key}" if prefix else rule.key
            raise ConfigError(f"{key}: {rule.message.format(**fields)}")


# --------------------------------------------------------------------------- sections
@dataclass(frozen=True)
class RosbagConfig(Section):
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

    SECTION: ClassVar[str] = "dataset.rosbag"

    odom_topic: str | None = None
    joint_state_topic: str | None = None
    left_wheel_joint: str | None = None
    right_wheel_joint: str | None = None
    gps_topic: str | None = None
    image_topic: str | None = None
    camera_info_topic: str | None = None
    wheel_radius_m: Annotated[float, Range(gt=0)] | None = None
    wheelbase_m: Annotated[float, Range(gt=0)] | None = None


def _lat_lon_ok(c: DatasetConfig) -> bool:
    o = c.origin_lat_lon_alt
    return o is None or (-90 <= o[0] <= 90 and -180 <= o[1] <= 180)


@dataclass(frozen=True)
class DatasetConfig(Section):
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

    SECTION: ClassVar[str] = "dataset"
    RULES: ClassVar[tuple[Rule, ...]] = (
        Rule("origin_lat_lon_alt", _lat_lon_ok,
             "latitude/longitude out of range: {origin_lat_lon_alt}"),)

    strict: bool = False
    utm_zone: Annotated[int, Range(ge=1, le=60)] = 52
    utm_northern: bool = True
    gps_lever_arm_m: Annotated[tuple[float, float, float], Each(Range())] | None = None
    origin_lat_lon_alt: Annotated[tuple[float, float, float], Each(Range())] | None = None
    rosbag: RosbagConfig = field(default_factory=RosbagConfig)


# --------------------------------------------------------------------------- loading
@dataclass(frozen=True)
class Legacy:
    """Keys of older releases (dotted paths from the root), for errors that help.

    Attributes:
        renamed: old path -> the new path of the same setting.
        removed: old path -> why it went (its measured better value became the behaviour,
            or it became a constant nobody should tune).
    """

    renamed: Mapping[str, str] = field(default_factory=dict)
    removed: Mapping[str, str] = field(default_factory=dict)

    def error(self, path: str) -> ConfigError | None:
        """The error for an old key ``path``, or None when it is not one."""
        if path in self.renamed:
            return ConfigError(f"config key '{path}' was renamed: use '{self.renamed[path]}'")
        if path in self.removed:
            return ConfigError(f"config key '{path}' was removed: {self.removed[path]}")
        return None


def _convert(value: Any, tp: Any, key: str, legacy: Legacy | None = None) -> Any:
    """Convert a YAML value to the annotated type ``tp`` or raise ConfigError naming ``key``."""
    tp, _ = _split(tp)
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
                return _convert(value, a, key, legacy)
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
        return from_dict(tp, value, prefix=key, legacy=legacy, nested=True)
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


def _check(cond: bool, key: str, msg: str) -> None:
    if not cond:
        raise ConfigError(f"{key}: {msg}")


def from_dict(cls: type[T], data: Mapping[str, Any], prefix: str = "", *,
              legacy: Legacy | None = None, nested: bool = False) -> T:
    """Build the dataclass ``cls`` from a mapping, validating keys and types.

    Args:
        cls: a config dataclass.
        data: its keys.
        prefix: its dotted path (for the messages; default: the section's ``SECTION``).
        legacy: old keys, for errors that name their replacement.
        nested: ``cls`` is a section inside a root configuration: its composed fields
            (:func:`composed`) are set at the root and are an error here.

    Raises:
        ConfigError: for an unknown key (the message lists the valid keys, or names the
            key that replaced an old one), a value of the wrong type, or a value the
            declared constraints reject.
    """
    if not dataclasses.is_dataclass(cls):
        raise TypeError(f"{cls!r} is not a dataclass")
    prefix = prefix or getattr(cls, "SECTION", "")
    hints = _hints(cls)
    fields = {f.name: f for f in dataclasses.fields(cls) if f.init}
    own = sorted(k for k, f in fields.items() if not (nested and composed_key(f)))
    kwargs: dict[str, Any] = {}
    for k, v in data.items():
        full = f"{prefix}.{k}" if prefix else str(k)
        if k not in fields:
            old = legacy.error(full) if legacy is not None else None
            if old is not None:
                raise old
            close = difflib.get_close_matches(str(k), own, n=1)
            hint = f" (did you mean '{close[0]}'?)" if close else ""
            raise ConfigError(
                f"unknown config key '{full}'{hint}; valid keys"
                f"{' of ' + prefix if prefix else ''}: {', '.join(own)}")
        root_key = composed_key(fields[k])
        if nested and root_key:
            old = legacy.error(full) if legacy is not None else None
            if old is not None:
                raise old
            raise ConfigError(f"config key '{full}': '{root_key}' is shared by both back-ends; "
                              f"set it at the top level ('{root_key}:')")
        kwargs[k] = _convert(v, hints[k], full, legacy)
    try:
        return cls(**kwargs)
    except ConfigError:
        raise
    except (TypeError, ValueError) as e:
        raise ConfigError(f"{prefix or cls.__name__}: {e}") from None


def with_keys(cfg: T, changes: Mapping[str, Any]) -> T:
    """``cfg`` with the dotted keys of ``changes`` replaced, validated again.

    ``with_keys(MsckfConfig(), {"gps.bias.tau_s": 0.0, "max_clones": 8})``; on a root
    :class:`gpsvwo.run_config.Config` the shared sections are then composed again.
    """
    direct: dict[str, Any] = {}
    nested: dict[str, dict[str, Any]] = {}
    for path, v in changes.items():
        head, _, rest = path.partition(".")
        if rest:
            nested.setdefault(head, {})[rest] = v
        else:
            direct[head] = v
    for head, sub in nested.items():
        direct[head] = with_keys(getattr(cfg, head), sub)
    return dataclasses.replace(cfg, **direct)  # type: ignore[type-var]


def to_dict(cfg: Any, _nested: bool = False) -> Any:
    """Plain-data (YAML-safe) view of a config dataclass.

    A section's composed fields are written only where the section is the value given
    (``to_dict(cfg.msckf)`` has ``gps``; ``to_dict(cfg)`` has it once, at the top level).
    """
    if dataclasses.is_dataclass(cfg) and not isinstance(cfg, type):
        return {f.name: to_dict(getattr(cfg, f.name), True) for f in dataclasses.fields(cfg)
                if not (_nested and composed_key(f))}
    if isinstance(cfg, enum.Enum):
        return cfg.value
    if isinstance(cfg, tuple | list):
        return [to_dict(v, _nested) for v in cfg]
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
