"""Readers under bad input (issue 10.1): every case ends in a counted skip naming the file
and the line, or, in strict mode, in a DataFormatError (a GpsvwoError) -- never a traceback.

The good hand-made KAIST folder of ``kaist_handmade`` gets one bad record per case; the other
records must still come, in order, and exactly one skip must be counted.
"""

from __future__ import annotations

import json
import shutil
import subprocess
import sys
import zlib
from pathlib import Path

import cv2
import kaist_handmade as hm
import numpy as np
import pytest

from gpsvwo.data import sample_dataset_path
from gpsvwo.datasets.base import gps_covariance_problem
from gpsvwo.datasets.kaist import KaistDataset
from gpsvwo.errors import DataFormatError, GpsvwoError
from gpsvwo.types import GpsFix, GpsSource, Image, WheelTicks

E, G, V, C = (hm.STAMPS[k] for k in "EGVC")
ENC, GPS, VRS = "sensor_data/encoder.csv", "sensor_data/gps.csv", "sensor_data/vrs_gps.csv"
STEREO = "sensor_data/stereo_stamp.csv"
T_E = E[0] + 5_000_000        # between E[0] and E[1]
T_G = G[0] + 20_000_000       # between G[0] and G[1]
T_V = V[0] + 10_000_000       # between V[0] and V[1]
COV = "2.25,0,0,0,2.25,0,0,0,9"
LL = "37.3985683,127.1065889,78.2"
VRS_HEAD = "37.3985683,127.1065889,353122.1,4140312.4,78.1"


def _vrs(fix_state: str = "4", lat_std: str = "0.012", lon_std: str = "0.011",
         alt_std: str = "0.025", head: str = VRS_HEAD) -> str:
    return f"{head},{fix_state},12,0.7,{lat_std},{lon_std},{alt_std},0,0.0,4.1,7.6,A,52.31"


def _tag(m: object) -> str:
    if isinstance(m, WheelTicks):
        return "E"
    if isinstance(m, GpsFix):
        return "V" if m.source is GpsSource.VRS else "G"
    assert isinstance(m, Image)
    return "C"


def _sig(ms: list) -> list[tuple[str, int]]:
    return [(_tag(m), m.stamp_ns) for m in ms]


@pytest.fixture
def root(tmp_path: Path) -> Path:
    return hm.make_handmade(tmp_path / "urban_hand")


@pytest.fixture
def good_order(root: Path) -> list[tuple[str, int]]:
    return _sig(list(KaistDataset(root).stream()))


def insert_bytes(path: Path, lineno: int, raw: bytes) -> None:
    lines = path.read_bytes().split(b"\n")
    lines.insert(lineno - 1, raw)
    path.write_bytes(b"\n".join(lines))


# (case, file, line, the inserted text, the reason counted)
ROW_CASES = [
    # truncated and garbled lines, wrong column counts
    ("truncated encoder line", ENC, 2, f"{T_E},100", "encoder: wrong column count"),
    ("encoder line cut inside the stamp", ENC, 2, "15445907987", "encoder: wrong column count"),
    ("truncated gps line", GPS, 2, f"{T_G},{LL},2.25,0,0", "gps: wrong column count"),
    ("gps line with an extra column", GPS, 2, f"{T_G},{LL},{COV},7", "gps: wrong column count"),
    ("vrs line with 12 columns", VRS, 2, f"{T_V},{VRS_HEAD},4,12,0.7,0.01,0.01",
     "vrs_gps: wrong column count"),
    ("stereo_stamp line with 2 columns", STEREO, 2, f"{C[0] + 1},{C[0] + 2}",
     "camera: wrong column count"),
    ("garbled encoder text", ENC, 2, "#!~@,l0O2,zz", "encoder: bad stamp"),
    ("garbled gps value", GPS, 2, f"{T_G},37.3985683,12?.1,78.2,{COV}", "gps: non-numeric value"),
    ("float stamp", ENC, 2, f"{T_E}.5,1002,2003", "encoder: bad stamp"),
    # NaN and inf
    ("nan encoder count", ENC, 2, f"{T_E},nan,2003", "encoder: non-finite value"),
    ("inf encoder count", ENC, 2, f"{T_E},1002,inf", "encoder: non-finite value"),
    ("nan gps latitude", GPS, 2, f"{T_G},nan,127.1,78.2,{COV}", "gps: non-finite value"),
    ("-inf gps altitude", GPS, 2, f"{T_G},37.4,127.1,-inf,{COV}", "gps: non-finite value"),
    ("inf gps covariance", GPS, 2, f"{T_G},{LL},inf,0,0,0,2.25,0,0,0,9", "gps: non-finite value"),
    ("nan vrs latitude", VRS, 2, f"{T_V},{_vrs(head='nan,127.1,353122.1,4140312.4,78.1')}",
     "vrs_gps: non-finite value"),
    ("nan stamp", GPS, 2, f"nan,{LL},{COV}", "gps: bad stamp"),
    # duplicate and out-of-order stamps
    ("duplicate encoder stamp", ENC, 2, f"{E[0]},1001,2001", "encoder: stamp not increasing"),
    ("out-of-order encoder stamp", ENC, 3, f"{E[0] - 1},1004,2005",
     "encoder: stamp not increasing"),
    ("duplicate gps stamp", GPS, 2, f"{G[0]},{LL},{COV}", "gps: stamp not increasing"),
    ("out-of-order gps stamp", GPS, 2, f"{G[0] - 10**9},{LL},{COV}", "gps: stamp not increasing"),
    ("duplicate vrs stamp", VRS, 2, f"{V[0]},{_vrs()}", "vrs_gps: stamp not increasing"),
    ("duplicate image stamp", STEREO, 2, f"{C[0]}", "camera: stamp not increasing"),
    ("encoder stamp decades ahead", ENC, 2, f"{T_E + 10**18},1002,2003",
     "encoder: stamp jumps forward"),
    ("gps stamp a day ahead", GPS, 2, f"{T_G + 86400 * 10**9},{LL},{COV}",
     "gps: stamp jumps forward"),
    # GPS fixes: no fix, latitude / longitude out of range, absurd covariances
    ("gps no fix (0, 0)", GPS, 2, f"{T_G},0.0,0.0,0.0,{COV}",
     "gps: no fix (latitude = longitude = 0)"),
    ("vrs no fix (fix_state 0)", VRS, 2, f"{T_V},{_vrs(fix_state='0')}",
     "vrs_gps: no fix (fix_state 0)"),
    ("latitude 91", GPS, 2, f"{T_G},91.0,127.1,78.2,{COV}",
     "gps: latitude/longitude out of range"),
    ("latitude -90.5", GPS, 2, f"{T_G},-90.5,127.1,78.2,{COV}",
     "gps: latitude/longitude out of range"),
    ("longitude 180.1", GPS, 2, f"{T_G},37.4,180.1,78.2,{COV}",
     "gps: latitude/longitude out of range"),
    ("vrs longitude -200", VRS, 2, f"{T_V},{_vrs(head='37.4,-200.0,353122.1,4140312.4,78.1')}",
     "vrs_gps: latitude/longitude out of range"),
    ("gps covariance 0", GPS, 2, f"{T_G},{LL},0,0,0,0,0,0,0,0,0", "gps: zero covariance diagonal"),
    ("gps covariance negative", GPS, 2, f"{T_G},{LL},-2.25,0,0,0,2.25,0,0,0,9",
     "gps: negative covariance diagonal"),
    ("gps covariance 1e12", GPS, 2, f"{T_G},{LL},1e12,0,0,0,1e12,0,0,0,1e12",
     "gps: covariance too large"),
    ("gps covariance not positive definite", GPS, 2, f"{T_G},{LL},1,5,0,5,1,0,0,0,1",
     "gps: covariance not positive definite"),
    ("gps covariance asymmetric", GPS, 2, f"{T_G},{LL},1,0.5,0,0,1,0,0,0,1",
     "gps: covariance not positive definite"),
    ("vrs std 0", VRS, 2, f"{T_V},{_vrs(lat_std='0')}", "vrs_gps: zero standard deviation"),
    ("vrs std negative", VRS, 2, f"{T_V},{_vrs(alt_std='-0.1')}",
     "vrs_gps: negative standard deviation"),
    ("vrs std 1e6", VRS, 2, f"{T_V},{_vrs(lon_std='1e6')}",
     "vrs_gps: standard deviation too large"),
]


def _check_one_skip(root: Path, good_order: list, rel: str, line: int, reason: str,
                    expect_order: bool = True) -> None:
    ds = KaistDataset(root)
    ms = list(ds.stream())
    if expect_order:
        assert _sig(ms) == good_order            # every good record still comes, in order
    assert ds.skips.as_dict() == {reason: 1}     # and nothing else is counted
    assert ds.skips.examples[reason][0].startswith(f"{root / rel}:{line}: {reason}")
    strict = KaistDataset(root, strict=True)
    with pytest.raises(DataFormatError) as ei:
        list(strict.stream())
    assert isinstance(ei.value, GpsvwoError)
    assert (ei.value.file, ei.value.line) == (str(root / rel), line)
    assert ei.value.reason.startswith(reason)


@pytest.mark.parametrize(("case", "rel", "line", "text", "reason"), ROW_CASES,
                         ids=[c[0] for c in ROW_CASES])
def test_bad_record(root: Path, good_order: list, case: str, rel: str, line: int, text: str,
                    reason: str) -> None:
    if rel == STEREO:
        # a listed image needs its file, so that only the stamp is wrong
        png = root / "image" / "stereo_left"
        stamp = text.split(",")[0]
        if not (png / f"{stamp}.png").exists():
            shutil.copy(png / f"{C[0]}.png", png / f"{stamp}.png")
    hm.insert_line(root / rel, line, text)
    _check_one_skip(root, good_order, rel, line, reason)


def test_binary_garbage_line(root: Path, good_order: list) -> None:
    insert_bytes(root / GPS, 2, b"\x89\xfe\x00\x01garbage,\xff\xfe," + b"\x00" * 11)
    _check_one_skip(root, good_order, GPS, 2, "gps: wrong column count")


def test_file_cut_mid_line(root: Path, good_order: list) -> None:
    """The last line of a file a crashed logger left: cut in the middle of a number."""
    p = root / GPS
    text = p.read_text().rstrip("\n")
    p.write_text(text + "\n" + f"{G[1] + 10**8},37.39856,127.10")   # no newline, 3 columns
    _check_one_skip(root, good_order, GPS, 3, "gps: wrong column count")


# --------------------------------------------------------------------------- images
def _png(root: Path, i: int) -> Path:
    return root / "image" / "stereo_left" / f"{C[i]}.png"


def _missing(root: Path) -> None:
    _png(root, 1).unlink()


def _truncated(root: Path) -> None:
    p = _png(root, 1)
    p.write_bytes(p.read_bytes()[: len(p.read_bytes()) // 2])


def _not_png(root: Path) -> None:
    _png(root, 1).write_text("this is not an image\n")


def _wrong_size(root: Path) -> None:
    cv2.imwrite(str(_png(root, 1)), np.zeros((20, 32), np.uint8))


def _sixteen_bit(root: Path) -> None:
    cv2.imwrite(str(_png(root, 1)), np.zeros((hm.HEIGHT, hm.WIDTH), np.uint16))


IMAGE_CASES = [
    ("missing image file", _missing, "camera: image file missing"),
    ("truncated PNG", _truncated, "camera: truncated PNG file"),
    ("not a PNG", _not_png, "camera: not a PNG file"),
    ("image of the wrong size", _wrong_size, "camera: image size differs from calibration"),
    ("16-bit PNG", _sixteen_bit, "camera: not an 8-bit PNG"),
]


@pytest.mark.parametrize(("case", "damage", "reason"), IMAGE_CASES,
                         ids=[c[0] for c in IMAGE_CASES])
def test_bad_image(root: Path, good_order: list, case: str, damage, reason: str) -> None:
    damage(root)
    ds = KaistDataset(root)
    ms = list(ds.stream())
    assert _sig(ms) == [s for s in good_order if s != ("C", C[1])]
    assert ds.skips.as_dict() == {reason: 1}
    assert ds.skips.examples[reason][0].startswith(f"{root / STEREO}:2: {reason}")
    with pytest.raises(DataFormatError) as ei:
        list(KaistDataset(root, strict=True).stream())
    assert (ei.value.file, ei.value.line) == (str(root / STEREO), 2)


def _corrupt_idat(path: Path) -> None:
    """Flip bytes inside the IDAT chunk, keep the header and IEND (the CRC no longer fits)."""
    raw = bytearray(path.read_bytes())
    i = raw.find(b"IDAT")
    n = int.from_bytes(raw[i - 4:i], "big")
    assert n > 8
    for k in range(i + 4, i + 4 + n):
        raw[k] ^= 0x5A
    assert zlib.crc32(bytes(raw[i:i + 4 + n])) != int.from_bytes(raw[i + 4 + n:i + 8 + n],
                                                                   "big")
    path.write_bytes(bytes(raw))


def test_corrupt_png_body_becomes_black_frame_and_a_skip(root: Path, good_order: list) -> None:
    _corrupt_idat(_png(root, 1))
    ds = KaistDataset(root)
    ms = list(ds.stream())
    assert _sig(ms) == good_order             # the header is fine: the frame is streamed
    img = next(m for m in ms if isinstance(m, Image) and m.stamp_ns == C[1])
    gray = img.gray()                         # decoding fails -> black, counted
    assert gray.shape == (hm.HEIGHT, hm.WIDTH) and not gray.any()
    assert ds.skips.as_dict() == {"camera: cannot decode image": 1}
    ex = ds.skips.examples["camera: cannot decode image"][0]
    assert ex.startswith(f"{root / STEREO}:2: camera: cannot decode image: {_png(root, 1)}")
    strict = [m for m in KaistDataset(root, strict=True).stream() if isinstance(m, Image)]
    with pytest.raises(DataFormatError) as ei:
        strict[1].gray()
    assert (ei.value.file, ei.value.line) == (str(root / STEREO), 2)


# --------------------------------------------------------------------------- encoder counters
def _ticks(root: Path) -> tuple[list[tuple[int, int]], KaistDataset]:
    ds = KaistDataset(root)
    return [(t.left_ticks, t.right_ticks) for t in ds.stream(["wheel"])], ds


def test_encoder_reset_to_zero(root: Path) -> None:
    (root / ENC).write_text(f"{E[0]},1000,2000\n{E[1]},1004,2005\n{E[2]},0,0\n"
                            f"{E[3]},4,5\n{E[4]},9,11\n{E[5]},13,16\n")
    ticks, ds = _ticks(root)
    # the reset row is dropped, later counts continue from the last good one
    assert ticks == [(1000, 2000), (1004, 2005), (1008, 2010), (1013, 2016), (1017, 2021)]
    assert ds.skips.as_dict() == {"encoder: counter decreased (reset or wrap)": 1}
    assert ds.skips.examples["encoder: counter decreased (reset or wrap)"][0].startswith(
        f"{root / ENC}:3:")
    with pytest.raises(DataFormatError):
        list(KaistDataset(root, strict=True).stream(["wheel"]))


def test_encoder_32_bit_wrap(root: Path) -> None:
    top = 2**32
    (root / ENC).write_text(f"{E[0]},{top - 9},{top - 12}\n{E[1]},{top - 5},{top - 7}\n"
                            f"{E[2]},1,3\n{E[3]},5,8\n{E[4]},10,14\n{E[5]},14,19\n")
    ticks, ds = _ticks(root)
    deltas = np.diff(np.array(ticks), axis=0)
    assert np.all(deltas >= 0) and np.all(deltas < 10)  # no 4-billion-tick jump either way
    assert ticks[:2] == [(top - 9, top - 12), (top - 5, top - 7)]
    assert ticks[2:] == [(top - 5 + 4, top - 7 + 5), (top - 5 + 9, top - 7 + 11),
                         (top - 5 + 13, top - 7 + 16)]
    assert ds.skips.as_dict() == {"encoder: counter decreased (reset or wrap)": 1}


def test_encoder_signed_wrap(root: Path) -> None:
    """A signed 32-bit counter wrapping from +2^31-1 to -2^31."""
    hi = 2**31 - 1
    (root / ENC).write_text(f"{E[0]},{hi - 8},{hi - 9}\n{E[1]},{hi - 3},{hi - 4}\n"
                            f"{E[2]},{-hi},{-hi + 1}\n{E[3]},{-hi + 4},{-hi + 6}\n"
                            f"{E[4]},{-hi + 9},{-hi + 12}\n{E[5]},{-hi + 13},{-hi + 17}\n")
    ticks, ds = _ticks(root)
    assert np.all(np.diff(np.array(ticks), axis=0) >= 0)
    assert ticks[-1] == (hi - 3 + 13, hi - 4 + 16)
    assert ds.skips.total() == 1


# --------------------------------------------------------------------------- covariance helper
@pytest.mark.parametrize(("cov", "reason"), [
    (np.eye(3), None),
    (np.zeros((3, 3)), "zero covariance diagonal"),
    (-np.eye(3), "negative covariance diagonal"),
    (1e12 * np.eye(3), "covariance too large"),
    (np.array([[1, 2, 0], [2, 1, 0], [0, 0, 1]]), "covariance not positive definite"),
    (np.full((3, 3), np.nan), "non-finite covariance"),
])
def test_gps_covariance_problem(cov, reason) -> None:
    got = gps_covariance_problem(cov)
    assert (got[0] if got else None) == reason


# --------------------------------------------------------------------------- the CLI
def _corrupted_sample(tmp_path: Path) -> Path:
    """The shipped Plaza1 sample with one bad line of most kinds in its sensor files."""
    d = tmp_path / "corrupted"
    shutil.copytree(sample_dataset_path(), d)
    gps = d / GPS
    lines = gps.read_text().splitlines()

    def after(prev: str) -> int:
        return int(prev.split(",")[0]) + 1

    cov = ",".join(lines[0].split(",")[4:])
    bad = {   # final line number -> the bad line, from the line before it
        5: lambda prev: f"{after(prev)},nan,127.36,62.0,{cov}",
        9: lambda prev: prev,                                     # a duplicate
        12: lambda prev: f"{after(prev)},0.0,0.0,0.0,{cov}",
        15: lambda prev: f"{after(prev)},36.37,127.36,62.0,0,0,0,0,0,0,0,0,0",
        18: lambda prev: f"{after(prev)},36.37,127.36,62.0,1e12,0,0,0,1e12,0,0,0,1e12",
        21: lambda prev: "\x00\x01garbage",
        24: lambda prev: f"{after(prev)},95.0,127.36,62.0,{cov}",
    }
    for ln in sorted(bad):
        lines.insert(ln - 1, bad[ln](lines[ln - 2]))
    gps.write_text("\n".join(lines) + "\n")
    enc = d / ENC
    lines = enc.read_text().splitlines()
    lines.insert(300, lines[299])                        # a duplicate
    lines.insert(600, "1500003,12")                      # truncated
    enc.write_text("\n".join(lines) + "\n")
    return d


def _gpsvwo(*args: str, timeout: float = 300) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "gpsvwo", *args], capture_output=True,
                          text=True, timeout=timeout,
                          env={**__import__("os").environ, "OPENBLAS_NUM_THREADS": "1"})


def test_cli_run_on_corrupted_folder(tmp_path: Path) -> None:
    d = _corrupted_sample(tmp_path)
    out = tmp_path / "run"
    r = _gpsvwo("run", str(d), "--no-camera", "--max-seconds", "25", "--out", str(out),
                "--no-progress")
    assert r.returncode == 0, r.stderr
    assert "Traceback" not in r.stderr
    assert "skipped 9 malformed records" in r.stdout
    assert f"{d / GPS}:5: gps: non-finite value" in r.stderr
    assert f"{d / ENC}:601: encoder: wrong column count" in r.stderr
    assert (out / "trajectory.tum").stat().st_size > 0
    m = json.loads((out / "metrics.json").read_text())
    assert m["duration_s"] > 20

    r = _gpsvwo("run", str(d), "--no-camera", "--max-seconds", "25", "--out",
                str(tmp_path / "strict"), "--no-progress", "--strict")
    assert r.returncode == 1
    assert "Traceback" not in r.stderr
    assert r.stderr.strip().splitlines()[-1].startswith(f"gpsvwo run: error: {d / GPS}:5: gps: ")


def test_cli_info_and_run_on_broken_calibration(tmp_path: Path) -> None:
    d = tmp_path / "badcal"
    shutil.copytree(sample_dataset_path(), d)
    (d / "calibration" / "EncoderParameter.txt").write_text("Encoder resolution: four\n")
    for cmd in (["info", str(d)], ["run", str(d), "--no-camera", "--out", str(tmp_path / "o")]):
        r = _gpsvwo(*cmd)
        assert r.returncode == 1
        assert "Traceback" not in r.stderr
        assert "EncoderParameter.txt" in r.stderr and "error:" in r.stderr


def test_cli_info_strict_names_file_and_line(tmp_path: Path) -> None:
    d = _corrupted_sample(tmp_path)
    r = _gpsvwo("info", str(d), "--strict")
    assert r.returncode == 1 and "Traceback" not in r.stderr
    assert f"{d / GPS}:5: gps: non-finite value" in r.stderr
    r = _gpsvwo("info", str(d), "--json")
    assert r.returncode == 0 and "Traceback" not in r.stderr
    skipped = json.loads(r.stdout)
    assert "gps: non-finite value" in json.dumps(skipped)
