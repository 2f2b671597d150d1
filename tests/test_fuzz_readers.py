"""Fuzzing the CSV and YAML readers with hypothesis (issue 10.1).

Properties: whatever the bytes, a non-strict KAIST reader never raises, yields only valid,
time-ordered records, and accounts for every non-blank line (yielded or counted as a skip);
a strict reader raises only DataFormatError. The calibration and configuration readers
raise only their typed errors (CalibrationError / ConfigError, both GpsvwoError).
Each test is bounded by ``max_examples`` (the whole file takes a few seconds).
"""

from __future__ import annotations

import math
import os
import shutil
import tempfile
from pathlib import Path

import kaist_handmade as hm
import numpy as np
import pytest
import yaml
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from gpsvwo.datasets.kaist import (
    KaistDataset,
    read_camera_yaml,
    read_encoder_parameter,
    read_vehicle2stereo,
)
from gpsvwo.errors import CalibrationError, ConfigError, DataFormatError
from gpsvwo.run_config import load_config
from gpsvwo.types import GpsFix, GpsSource, WheelTicks

#: GPSVWO_FUZZ_EXAMPLES=2000 for a long local run; the default keeps the file at ~15 s.
N_EXAMPLES = int(os.environ.get("GPSVWO_FUZZ_EXAMPLES", "60"))
FUZZ = settings(max_examples=N_EXAMPLES, deadline=None,
                suppress_health_check=[HealthCheck.function_scoped_fixture,
                                       HealthCheck.too_slow])

STAMP0 = hm.STAMPS["E"][0]

# --------------------------------------------------------------------------- CSV fields
_number_text = st.one_of(
    st.integers(min_value=-(2**70), max_value=2**70).map(str),
    st.floats(allow_nan=True, allow_infinity=True).map(repr),
    st.sampled_from(["nan", "inf", "-inf", "NaN", "1e400", "-0", "0x10", "1_000", "", " ",
                     "+5", "1e12", "0.0", "91", "-181", "4"]),
)
_garbage_text = st.text(
    alphabet=st.characters(blacklist_categories=("Cs",), blacklist_characters="\n\r,"),
    max_size=12)
_field = st.one_of(_number_text, _number_text, _garbage_text)
_stamp_text = st.one_of(
    st.integers(min_value=STAMP0 - 10**9, max_value=STAMP0 + 10**10).map(str),
    st.integers(min_value=-(2**64), max_value=2**64).map(str),
    _garbage_text,
)


def _line(n_cols: int | None = None) -> st.SearchStrategy[str]:
    cols = (st.integers(min_value=0, max_value=20) if n_cols is None
            else st.sampled_from([n_cols, n_cols, n_cols, n_cols - 1, n_cols + 1]))
    return cols.flatmap(lambda n: st.tuples(_stamp_text, st.lists(_field, min_size=max(n - 1, 0),
                                                                  max_size=max(n - 1, 0))))\
        .map(lambda t: ",".join([t[0], *t[1]]))


def _valid_stamped(n: int, make: st.SearchStrategy[str]) -> st.SearchStrategy[list[str]]:
    """Mostly valid rows with increasing stamps, some replaced by fuzzed lines."""
    return st.lists(st.one_of(make, make, _line(n)), min_size=0, max_size=25)


_enc_row = st.tuples(st.integers(0, 10**6), st.integers(0, 10**6)).map(
    lambda lr: f"{lr[0]},{lr[1]}")
_gps_row = st.tuples(st.floats(-95, 95), st.floats(-185, 185), st.floats(-1e3, 1e4),
                     st.lists(st.sampled_from(["0", "1", "2.25", "-1", "1e12", "nan", "0.5"]),
                              min_size=9, max_size=9)).map(
    lambda t: f"{t[0]!r},{t[1]!r},{t[2]!r}," + ",".join(t[3]))


def _with_stamps(rows: list[str], data: st.DataObject) -> list[str]:
    out = []
    t = STAMP0
    for r in rows:
        if r.count(",") in (1, 12) and not r.startswith(("-", "+")) and data.draw(st.booleans()):
            t += data.draw(st.integers(-5 * 10**7, 10**8))
            out.append(f"{t},{r}")
        else:
            out.append(r)
    return out


def _nonblank_lines(path: Path) -> int:
    with open(path, encoding="utf-8", errors="replace", newline="") as fh:
        return sum(1 for line in fh if line.strip())


def _folder() -> Path:
    d = Path(tempfile.mkdtemp(prefix="gpsvwo_fuzz_"))
    hm.make_handmade(d / "seq")
    root = d / "seq"
    shutil.rmtree(root / "image")          # camera rows are fuzzed separately
    (root / "sensor_data" / "stereo_stamp.csv").unlink()
    (root / "sensor_data" / "data_stamp.csv").unlink()
    return root


@pytest.fixture(scope="module")
def fuzz_root() -> Path:
    root = _folder()
    yield root
    shutil.rmtree(root.parent, ignore_errors=True)


def _check_stream(root: Path, files: dict[str, str]) -> int:
    ds = KaistDataset(root)
    ms = list(ds.stream())                  # must not raise
    by = {"wheel": [], "gps": [], "vrs_gps": []}
    for m in ms:
        if isinstance(m, WheelTicks):
            by["wheel"].append(m)
        elif isinstance(m, GpsFix):
            by["gps" if m.source is GpsSource.GPS else "vrs_gps"].append(m)
            assert -90 <= m.lat_deg <= 90 and -180 <= m.lon_deg <= 180
            assert math.isfinite(m.alt_m)
            C = np.asarray(m.covariance_enu)
            assert np.all(np.isfinite(C)) and np.linalg.eigvalsh(0.5 * (C + C.T))[0] > 0
    stamps = [m.stamp_ns for m in ms]
    assert stamps == sorted(stamps)
    for sensor, recs in by.items():
        s = [m.stamp_ns for m in recs]
        assert all(b > a for a, b in zip(s, s[1:], strict=False)), sensor
    ticks = np.array([(t.left_ticks, t.right_ticks) for t in by["wheel"]]).reshape(-1, 2)
    assert np.all(np.diff(ticks, axis=0) >= 0)      # never a negative tick delta
    # every non-blank line is either yielded or counted, exactly once
    prefixes = {"wheel": "encoder:", "gps": "gps:", "vrs_gps": "vrs_gps:"}
    for sensor, rel in files.items():
        skipped = sum(v for k, v in ds.skips.counts.items() if k.startswith(prefixes[sensor]))
        assert len(by[sensor]) + skipped == _nonblank_lines(root / rel), (sensor, ds.skips.counts)
    gt = ds.ground_truth()
    if gt is not None:
        assert np.all(np.diff(gt.stamps_ns) > 0) and np.all(np.isfinite(gt.p_A_B))
    # strict: only DataFormatError
    try:
        list(KaistDataset(root, strict=True).stream())
        KaistDataset(root, strict=True).ground_truth()
    except DataFormatError as e:
        assert e.file is not None and e.line is not None
    return len(ms)


@FUZZ
@given(data=st.data())
def test_fuzz_kaist_csv(fuzz_root: Path, data: st.DataObject) -> None:
    enc = _with_stamps(data.draw(_valid_stamped(3, _enc_row)), data)
    gps = _with_stamps(data.draw(_valid_stamped(13, _gps_row)), data)
    vrs = data.draw(st.lists(_line(18), max_size=8))
    pose = data.draw(st.lists(_line(13), max_size=8))
    files = {"wheel": "sensor_data/encoder.csv", "gps": "sensor_data/gps.csv",
             "vrs_gps": "sensor_data/vrs_gps.csv"}
    for rel, rows in zip([*files.values(), "global_pose.csv"], (enc, gps, vrs, pose),
                         strict=True):
        (fuzz_root / rel).write_text("\n".join(rows) + ("\n" if rows else ""), encoding="utf-8")
    n = _check_stream(fuzz_root, files)
    from hypothesis import event

    event(f"records yielded: {'0' if n == 0 else '1-9' if n < 10 else '10+'}")


@FUZZ
@given(raw=st.lists(st.binary(max_size=60), max_size=20))
def test_fuzz_kaist_csv_raw_bytes(fuzz_root: Path, raw: list[bytes]) -> None:
    (fuzz_root / "sensor_data" / "gps.csv").write_bytes(b"\n".join(raw))
    (fuzz_root / "sensor_data" / "encoder.csv").write_bytes(b"\r\n".join(reversed(raw)))
    ds = KaistDataset(fuzz_root)
    list(ds.stream())
    try:
        list(KaistDataset(fuzz_root, strict=True).stream())
    except DataFormatError:
        pass


@pytest.fixture(scope="module")
def cam_root() -> Path:
    d = Path(tempfile.mkdtemp(prefix="gpsvwo_fuzz_cam_"))
    root = hm.make_handmade(d / "seq")
    (root / "sensor_data" / "data_stamp.csv").unlink()
    yield root
    shutil.rmtree(d, ignore_errors=True)


@FUZZ
@given(rows=st.lists(st.one_of(st.sampled_from([str(c) for c in hm.STAMPS["C"]]), _line(1)),
                     max_size=12))
def test_fuzz_stereo_stamp(cam_root: Path, rows: list[str]) -> None:
    p = cam_root / "sensor_data" / "stereo_stamp.csv"
    p.write_text("\n".join(rows) + "\n", encoding="utf-8")
    ds = KaistDataset(cam_root)
    ims = list(ds.stream(["camera"]))
    s = [m.stamp_ns for m in ims]
    assert s == sorted(set(s))
    assert len(ims) + sum(v for k, v in ds.skips.counts.items() if k.startswith("camera:")) \
        == _nonblank_lines(p)


# --------------------------------------------------------------------------- YAML / text
_scalar = st.one_of(st.none(), st.booleans(), st.integers(-(2**70), 2**70),
                    st.floats(allow_nan=True, allow_infinity=True),
                    st.text(max_size=8))
_yaml_value = st.recursive(_scalar, lambda inner: st.one_of(
    st.lists(inner, max_size=10), st.dictionaries(st.sampled_from(["rows", "cols", "data", "x"]),
                                                  inner, max_size=4)), max_leaves=20)
_CAM_KEYS = ["image_width", "image_height", "width", "height", "camera_matrix", "K",
             "distortion_coefficients", "D", "distortion_model", "camera_name", "other"]


def _good_camera() -> dict:
    return yaml.safe_load(hm.LEFT_YAML)


@pytest.fixture(scope="module")
def yaml_dir() -> Path:
    d = Path(tempfile.mkdtemp(prefix="gpsvwo_fuzz_yaml_"))
    yield d
    shutil.rmtree(d, ignore_errors=True)


def _camera_ok_or_calibration_error(path: Path) -> None:
    try:
        cam = read_camera_yaml(path)
    except CalibrationError:
        return
    assert cam.width > 0 and cam.height > 0
    assert np.all(np.isfinite(cam.K)) and np.all(np.isfinite(cam.distortion))


@FUZZ
@given(changes=st.dictionaries(st.sampled_from(_CAM_KEYS), _yaml_value, max_size=4),
       drop=st.lists(st.sampled_from(_CAM_KEYS), max_size=3))
def test_fuzz_camera_yaml_values(yaml_dir: Path, changes: dict, drop: list) -> None:
    data = _good_camera()
    for k in drop:
        data.pop(k, None)
    data.update(changes)
    p = yaml_dir / "left.yaml"
    p.write_text(yaml.safe_dump(data), encoding="utf-8")
    _camera_ok_or_calibration_error(p)


@FUZZ
@given(text=st.one_of(st.text(max_size=300),
                      st.binary(max_size=300).map(lambda b: b.decode("latin-1")),
                      st.integers(0, len(hm.LEFT_YAML)).map(lambda n: hm.LEFT_YAML[:n]),
                      st.tuples(st.integers(0, len(hm.LEFT_YAML) - 1), st.text(max_size=5)).map(
                          lambda t: hm.LEFT_YAML[:t[0]] + t[1] + hm.LEFT_YAML[t[0] + 1:])))
def test_fuzz_camera_yaml_text(yaml_dir: Path, text: str) -> None:
    p = yaml_dir / "left_text.yaml"
    p.write_text(text, encoding="utf-8", errors="surrogatepass")
    _camera_ok_or_calibration_error(p)


def _mutate(base: str) -> st.SearchStrategy[str]:
    n = len(base)
    return st.one_of(
        st.integers(0, n).map(lambda k: base[:k]),                       # truncated
        st.tuples(st.integers(0, n - 1), st.text(max_size=6)).map(       # garbled
            lambda t: base[:t[0]] + t[1] + base[t[0] + 1:]),
        st.text(max_size=200))


@FUZZ
@given(enc=_mutate(hm.ENCODER_PARAMETER_TXT), ext=_mutate(hm.VEHICLE2STEREO_TXT))
def test_fuzz_keyed_calibration_text(yaml_dir: Path, enc: str, ext: str) -> None:
    pe, px = yaml_dir / "EncoderParameter.txt", yaml_dir / "Vehicle2Stereo.txt"
    pe.write_text(enc, encoding="utf-8", errors="surrogatepass")
    px.write_text(ext, encoding="utf-8", errors="surrogatepass")
    try:
        e = read_encoder_parameter(pe)
        assert e.resolution > 0 and e.wheelbase_m > 0
    except CalibrationError:
        pass
    try:
        R, p = read_vehicle2stereo(px)
        assert np.allclose(R @ R.T, np.eye(3), atol=1e-9) and np.all(np.isfinite(p))
    except CalibrationError:
        pass


_CONFIG_SECTIONS = ["backend", "tracker", "dataset", "frontend", "msckf", "smoother", "run",
                    "klt", "nope"]


@FUZZ
@given(data=st.dictionaries(st.sampled_from(_CONFIG_SECTIONS),
                            st.one_of(_scalar, st.dictionaries(
                                st.sampled_from(["strict", "max_seconds", "flush_every_s",
                                                 "variant", "use_camera", "utm_zone",
                                                 "gps_lever_arm_m", "x"]), _yaml_value,
                                max_size=3)), max_size=3))
def test_fuzz_run_config_yaml(yaml_dir: Path, data: dict) -> None:
    p = yaml_dir / "config.yaml"
    p.write_text(yaml.safe_dump(data), encoding="utf-8")
    try:
        load_config(p)
    except ConfigError:
        pass


@FUZZ
@given(text=st.one_of(st.text(max_size=200),
                      st.binary(max_size=200).map(lambda b: b.decode("latin-1"))))
def test_fuzz_run_config_text(yaml_dir: Path, text: str) -> None:
    p = yaml_dir / "config_text.yaml"
    p.write_text(text, encoding="utf-8", errors="surrogatepass")
    try:
        load_config(p)
    except ConfigError:
        pass
