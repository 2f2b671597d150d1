"""Tests of the KAIST reader and writer on a hand-made folder and on a writer round trip."""

from __future__ import annotations

import math
import subprocess
import sys
from pathlib import Path

import cv2
import kaist_handmade as hm
import numpy as np
import pytest

from gpsvwo.datasets.kaist import (
    KaistDataset,
    is_kaist_folder,
    read_camera_yaml,
    read_encoder_parameter,
    rotmat_to_quat_wxyz,
)
from gpsvwo.datasets.kaist_writer import (
    KaistWriter,
    bayer_bggr_mosaic,
    write_bayer_png,
    write_gps_csv,
    write_vrs_gps_csv,
)
from gpsvwo.errors import CalibrationError, DataFormatError, DatasetError
from gpsvwo.testing import assert_close_ulps, ulp_tolerance
from gpsvwo.types import (
    CameraCalibration,
    EncoderCalibration,
    GpsFix,
    GpsSource,
    Image,
    ImageEncoding,
    WheelTicks,
)


@pytest.fixture
def root(tmp_path: Path) -> Path:
    return hm.make_handmade(tmp_path / "urban_hand")


@pytest.fixture
def rng() -> np.random.Generator:
    return np.random.default_rng(20240611)


def _tag(m: object) -> str:
    if isinstance(m, WheelTicks):
        return "E"
    if isinstance(m, GpsFix):
        return "V" if m.source is GpsSource.VRS else "G"
    assert isinstance(m, Image)
    return "C"


def _sig(ms: list) -> list[tuple[str, int]]:
    return [(_tag(m), m.stamp_ns) for m in ms]


E, G, V, C = (hm.STAMPS[k] for k in "EGVC")
# data_stamp.csv order (stereo before encoder at the shared stamp E[2] == C[1]).
ORDER_DATA_STAMP = [("E", E[0]), ("C", C[0]), ("G", G[0]), ("E", E[1]), ("V", V[0]),
                    ("C", C[1]), ("E", E[2]), ("E", E[3]), ("V", V[1]), ("E", E[4]),
                    ("C", C[2]), ("G", G[1]), ("E", E[5])]
# merge by stamp: equal stamps keep wheel, gps, vrs_gps, camera.
ORDER_BY_STAMP = [("E", E[0]), ("C", C[0]), ("G", G[0]), ("E", E[1]), ("V", V[0]),
                  ("E", E[2]), ("C", C[1]), ("E", E[3]), ("V", V[1]), ("E", E[4]),
                  ("C", C[2]), ("G", G[1]), ("E", E[5])]


# --------------------------------------------------------------------------- the good folder
def test_handmade_counts_order_and_types(root: Path) -> None:
    ds = KaistDataset(root)
    assert ds.format_name == "kaist"
    assert ds.name == "urban_hand"
    assert ds.sensors() == ["wheel", "gps", "vrs_gps", "camera", "ground_truth"]
    assert ds.warnings == []
    ms = list(ds.stream())
    assert _sig(ms) == ORDER_DATA_STAMP
    assert ds.skips.as_dict() == {}
    stamps = [m.stamp_ns for m in ms]
    assert stamps == sorted(stamps)
    assert all(isinstance(m.stamp_ns, int) for m in ms)


def test_merge_by_stamp_without_data_stamp(root: Path) -> None:
    (root / "sensor_data" / "data_stamp.csv").unlink()
    ds = KaistDataset(root)
    assert _sig(list(ds.stream())) == ORDER_BY_STAMP
    assert ds.skips.total() == 0


def test_encoder_values_are_exact_int64(root: Path) -> None:
    ticks = list(KaistDataset(root).stream(["wheel"]))
    assert [(t.stamp_ns, t.left_ticks, t.right_ticks) for t in ticks] == [
        (E[0], 1000, 2000), (E[1], 1004, 2005), (E[2], 1009, 2011), (E[3], 1013, 2016),
        (E[4], 1018, 2022), (E[5], 1022, 2027)]
    assert ticks[0].stamp_ns == 1544590798700000001  # not rounded through a float


def test_gps_values(root: Path) -> None:
    fixes = list(KaistDataset(root).stream(["gps"]))
    assert len(fixes) == 2
    f = fixes[0]
    assert f.source is GpsSource.GPS and f.stamp_ns == G[0]
    assert f.lat_deg == 37.39856834502311 and f.lon_deg == 127.1065889234567
    assert f.alt_m == 78.25
    np.testing.assert_array_equal(
        f.covariance_enu, [[2.25, 0.01, 0.0], [0.01, 2.25, 0.0], [0.0, 0.0, 9.0]])
    assert fixes[1].lon_deg == 127.10658911111109


def test_vrs_values_18_and_17_columns(root: Path) -> None:
    fixes = list(KaistDataset(root).stream(["vrs_gps"]))
    assert [f.stamp_ns for f in fixes] == V
    a, b = fixes
    assert a.source is GpsSource.VRS and a.status == 4 and b.status == 5
    assert a.lat_deg == float("37.398568123456789") and a.lon_deg == 127.10658898765432
    assert a.alt_m == 78.11 and b.alt_m == 78.13  # alt column, not altitude_orthometric
    assert_close_ulps(a.covariance_enu, np.diag([0.011**2, 0.012**2, 0.025**2]),
                               )
    assert_close_ulps(b.covariance_enu, np.diag([0.04**2, 0.05**2, 0.09**2]),
                               )


def test_calibration_values(root: Path) -> None:
    cal = KaistDataset(root, gps_lever_arm_m=(-0.32, 0.0, 1.8)).calibration
    assert cal.encoder == EncoderCalibration(4096.0, 0.623479, 0.622806, 1.52439)
    np.testing.assert_allclose(cal.R_O_C, hm.R_PUBLISHED, atol=2e-5)  # 0.99985 is rounded
    np.testing.assert_allclose(cal.R_O_C @ cal.R_O_C.T, np.eye(3), atol=1e-12)
    assert np.linalg.det(cal.R_O_C) == pytest.approx(1.0, abs=1e-12)
    np.testing.assert_array_equal(cal.p_O_C, hm.T_PUBLISHED)
    np.testing.assert_array_equal(cal.p_O_G, [-0.32, 0.0, 1.8])
    cam = cal.camera
    assert cam is not None
    assert (cam.width, cam.height) == (64, 40)
    assert (cam.fx, cam.fy, cam.cx, cam.cy) == (816.90, 811.57, 608.51, 263.48)
    np.testing.assert_array_equal(cam.distortion,
                                  [-0.056143, 0.139526, -0.0012156, -0.00097281, -0.080878])
    assert cam.distortion_model == "plumb_bob"


def test_ground_truth(root: Path) -> None:
    gt = KaistDataset(root).ground_truth()
    assert gt is not None and (gt.parent, gt.child) == ("UTM", "O")
    np.testing.assert_array_equal(gt.stamps_ns, [E[0], E[2], E[4]])
    np.testing.assert_array_equal(gt.p_A_B, [[353100.5, 4140300.25, 40.0],
                                             [353100.75, 4140300.5, 40.125],
                                             [353101.0, 4140300.75, 40.25]])
    c45, s45 = math.cos(math.pi / 4), math.sin(math.pi / 4)
    c15, s15 = math.cos(math.pi / 12), math.sin(math.pi / 12)
    assert_close_ulps(gt.q_A_B[0], [1, 0, 0, 0])
    assert_close_ulps(gt.q_A_B[1], [c45, 0, 0, s45])
    np.testing.assert_allclose(gt.q_A_B[2], [c15, 0, 0, s15], atol=1e-6)


# --------------------------------------------------------------------------- images
def test_images_are_lazy_and_decode_bggr(root: Path) -> None:
    images = list(KaistDataset(root).stream(["camera"]))
    assert [im.stamp_ns for im in images] == C
    png0 = root / "image" / "stereo_left" / f"{C[0]}.png"
    assert images[0].source == str(png0)
    assert all(im.encoding is ImageEncoding.BAYER_BGGR8 for im in images)
    g0 = images[0].gray()
    assert g0.shape == (40, 64) and g0.dtype == np.uint8
    np.testing.assert_array_equal(g0, cv2.cvtColor(hm.MOSAICS[0], cv2.COLOR_BayerRG2GRAY))
    # inside the constant patches the BGGR pattern gives 0.114 B + 0.587 G + 0.299 R
    assert np.all(g0[2:-2, 2:28] == 96) and np.all(g0[2:-2, 36:-2] == 122)
    assert np.all(images[1].gray() == 77)
    g2 = images[2].gray()
    assert np.all(g2[2:-2, 2:28] == 122) and np.all(g2[2:-2, 36:-2] == 96)
    # the pixels are read at gray(), not while streaming: a file gone (or undecodable) by
    # then gives a black frame and a counted skip, or an error in strict mode
    strict_images = list(KaistDataset(root, strict=True).stream(["camera"]))
    png0.unlink()
    ds = KaistDataset(root)
    assert np.all(images[0].gray() == 0)
    ds_images = list(ds.stream(["camera"]))   # png0 is now missing at stream time
    assert [im.stamp_ns for im in ds_images] == C[1:]
    with pytest.raises(DataFormatError) as ei:
        strict_images[0].gray()
    assert ei.value.reason.startswith("camera: cannot decode image")
    assert str(png0) in str(ei.value)


def test_three_channel_png_uses_bgr2gray(root: Path) -> None:
    bgr = np.zeros((40, 64, 3), np.uint8)
    bgr[:] = (10, 20, 30)
    cv2.imwrite(str(root / "image" / "stereo_left" / f"{C[1]}.png"), bgr)
    images = list(KaistDataset(root).stream(["camera"]))
    assert images[1].encoding is ImageEncoding.BGR8
    assert np.all(images[1].gray() == 22)  # 0.114*10 + 0.587*20 + 0.299*30 = 21.85


def test_cv2_not_imported_until_gray(root: Path) -> None:
    code = (
        "import sys\n"
        "from gpsvwo.datasets.kaist import KaistDataset\n"
        "ims = [m for m in KaistDataset(sys.argv[1]).stream() if hasattr(m, 'gray')]\n"
        "assert len(ims) == 3\n"
        "assert 'cv2' not in sys.modules, 'cv2 imported while streaming'\n"
        "ims[0].gray()\n"
        "assert 'cv2' in sys.modules\n"
    )
    r = subprocess.run([sys.executable, "-c", code, str(root)], capture_output=True,
                       text=True, timeout=60)
    assert r.returncode == 0, r.stderr


def test_missing_png_and_size_mismatch_are_counted(root: Path) -> None:
    img_dir = root / "image" / "stereo_left"
    (img_dir / f"{C[1]}.png").unlink()
    cv2.imwrite(str(img_dir / f"{C[2]}.png"), np.zeros((20, 32), np.uint8))
    ds = KaistDataset(root)
    assert [m.stamp_ns for m in ds.stream() if isinstance(m, Image)] == [C[0]]
    assert ds.skips.as_dict() == {"camera: image file missing": 1,
                                  "camera: image size differs from calibration": 1}
    stereo = str(root / "sensor_data" / "stereo_stamp.csv")
    ex = ds.skips.examples
    assert ex["camera: image file missing"][0].startswith(f"{stereo}:2:")
    assert ex["camera: image size differs from calibration"][0].startswith(f"{stereo}:3:")


def test_images_listed_from_folder_without_stereo_stamp(root: Path) -> None:
    (root / "sensor_data" / "stereo_stamp.csv").unlink()
    (root / "image" / "stereo_left" / "thumbnail.png").write_bytes(b"x")
    ds = KaistDataset(root)
    assert [m.stamp_ns for m in ds.stream(["camera"])] == C
    assert ds.skips.as_dict() == {"camera: file name is not a stamp": 1}


# --------------------------------------------------------------------------- bad rows
ENC, GPS, VRS = "sensor_data/encoder.csv", "sensor_data/gps.csv", "sensor_data/vrs_gps.csv"
POSE, DSTAMP = "global_pose.csv", "sensor_data/data_stamp.csv"
T_E = "1544590798705000001"   # between E[0] and E[1]
T_G = "1544590798725000002"   # between G[0] and G[1]
T_V = "1544590798725000003"   # between V[0] and V[1]
T_P = "1544590798710000001"   # between the first two poses
COV = "2.25,0,0,0,2.25,0,0,0,9"
VRS_TAIL = "353122.1,4140312.4,78.1,4,12,0.7,0.012,0.011,0.025,0,0.0,4.1,7.6,A,52.31"
ROT = "1,0,0,353100.6,0,1,0,4140300.3,0,0,1,40.0"

BAD_ROWS = [
    (ENC, 2, f"{T_E},1002", "encoder: wrong column count"),
    (ENC, 2, f"{T_E},10x2,2003", "encoder: non-numeric value"),
    (ENC, 2, f"{T_E},nan,2003", "encoder: non-finite value"),
    (ENC, 2, f"{T_E},1002.5,2003", "encoder: non-integer value"),
    (ENC, 2, "15445907987O5000001,1002,2003", "encoder: bad stamp"),
    (ENC, 2, f"{E[0]},1002,2003", "encoder: stamp not increasing"),
    (ENC, 2, f"{T_E},999,2003", "encoder: counter decreased (reset or wrap)"),
    (GPS, 2, f"{T_G},37.4,127.1,78.0,2.25,0,0,0,2.25,0,0,0", "gps: wrong column count"),
    (GPS, 2, f"{T_G},abc,127.1,78.0,{COV}", "gps: non-numeric value"),
    (GPS, 2, f"{T_G},37.4,127.1,inf,{COV}", "gps: non-finite value"),
    (GPS, 2, f"{T_G},91.0,127.1,78.0,{COV}", "gps: latitude/longitude out of range"),
    (GPS, 2, f"{T_G},37.4,-181.0,78.0,{COV}", "gps: latitude/longitude out of range"),
    (GPS, 2, f"{T_G},37.4,127.1,78.0,2.25,0,0,0,-1,0,0,0,9", "gps: negative covariance diagonal"),
    (GPS, 2, f"{G[0]},37.4,127.1,78.0,{COV}", "gps: stamp not increasing"),
    (VRS, 2, f"{T_V},37.4,127.1,353122.1,4140312.4,78.1,4,12", "vrs_gps: wrong column count"),
    (VRS, 2, f"{T_V},nan,127.1,{VRS_TAIL}", "vrs_gps: non-finite value"),
    (VRS, 2, f"{T_V},37.4,127.1,353122.1,4140312.4,78.1,x,12,0.7,0.012,0.011,0.025,0,0.0,"
             "4.1,7.6,A,52.31", "vrs_gps: non-numeric value"),
    (VRS, 2, f"{T_V},37.4,127.1,353122.1,4140312.4,78.1,4,12,0.7,-0.1,0.011,0.025,0,0.0,"
             "4.1,7.6,A", "vrs_gps: negative standard deviation"),
    (DSTAMP, 2, "1544590798700300000", "data_stamp: wrong column count"),
    (DSTAMP, 6, "1544590798700000001,gps", "data_stamp: stamp decreased"),
    (DSTAMP, 8, "1544590798716000000,encoder", "data_stamp: no matching record"),
    (DSTAMP, 2, "15445907987003OOOOO,encoder", "data_stamp: bad stamp"),
]
BAD_POSES = [
    (POSE, 2, f"{T_P},1,0,0,353100.6,0,1,0,4140300.3,0,0,1", "global_pose: wrong column count"),
    (POSE, 2, f"{T_P},1,0,0,353100.6,0,1,0,4140300.3,0,0,one,40", "global_pose: non-numeric value"),
    (POSE, 2, f"{T_P},0,0,0,353100.6,0,0,0,4140300.3,0,0,0,40",
     "global_pose: not a rotation matrix"),
    (POSE, 2, f"{E[0]},{ROT}", "global_pose: stamp not increasing"),
]


@pytest.mark.parametrize(("rel", "line", "text", "reason"), BAD_ROWS,
                         ids=[c[3] + f"@{i}" for i, c in enumerate(BAD_ROWS)])
def test_bad_row_is_skipped_with_reason_file_and_line(root: Path, rel: str, line: int,
                                                      text: str, reason: str) -> None:
    hm.insert_line(root / rel, line, text)
    ds = KaistDataset(root)
    ms = list(ds.stream())
    assert _sig(ms) == ORDER_DATA_STAMP        # every good record still comes, in order
    assert ds.skips.as_dict() == {reason: 1}   # and nothing else is counted
    assert ds.skips.examples[reason][0].startswith(f"{root / rel}:{line}: {reason}: ")
    list(ds.stream())                          # a second pass does not count it again
    assert ds.skips.as_dict() == {reason: 1}

    strict = KaistDataset(root, strict=True)
    with pytest.raises(DataFormatError) as ei:
        list(strict.stream())
    assert (ei.value.file, ei.value.line, ei.value.reason.split(":")[0]) == (
        str(root / rel), line, reason.split(":")[0])
    assert ei.value.reason.startswith(reason)


@pytest.mark.parametrize(("rel", "line", "text", "reason"), BAD_POSES,
                         ids=[c[3] for c in BAD_POSES])
def test_bad_pose_row(root: Path, rel: str, line: int, text: str, reason: str) -> None:
    hm.insert_line(root / rel, line, text)
    ds = KaistDataset(root)
    gt = ds.ground_truth()
    assert gt is not None and len(gt) == 3
    assert ds.skips.as_dict() == {reason: 1}
    assert ds.skips.examples[reason][0].startswith(f"{root / rel}:{line}: {reason}")
    with pytest.raises(DataFormatError) as ei:
        KaistDataset(root, strict=True).ground_truth()
    assert (ei.value.file, ei.value.line) == (str(root / rel), line)


def test_record_missing_from_data_stamp_is_counted(root: Path) -> None:
    gone = hm.delete_line(root / DSTAMP, 10)
    assert gone == f"{E[3]},encoder"
    ds = KaistDataset(root)
    ms = list(ds.stream())
    assert _sig(ms) == [s for s in ORDER_DATA_STAMP if s != ("E", E[3])]
    assert ds.skips.as_dict() == {"encoder: record not in data_stamp": 1}
    assert ds.skips.examples["encoder: record not in data_stamp"][0].startswith(
        f"{root / ENC}:4:")


def test_sensor_absent_from_data_stamp_is_merged_by_stamp(root: Path) -> None:
    p = root / DSTAMP
    p.write_text("".join(ln + "\n" for ln in p.read_text().splitlines()
                         if not ln.endswith(",vrs")))
    ds = KaistDataset(root)
    assert _sig(list(ds.stream())) == ORDER_DATA_STAMP
    assert ds.skips.total() == 0
    assert any("vrs" in w for w in ds.warnings)


def test_encoder_reset_is_rebased(root: Path) -> None:
    (root / ENC).write_text(
        f"{E[0]},1000,2000\n{E[1]},1004,2005\n{E[2]},3,7\n{E[3]},7,12\n{E[4]},12,18\n"
        f"{E[5]},16,23\n")
    ds = KaistDataset(root)
    ticks = list(ds.stream(["wheel"]))
    # the reset row is dropped; later counts continue from the last good one
    assert [(t.stamp_ns, t.left_ticks, t.right_ticks) for t in ticks] == [
        (E[0], 1000, 2000), (E[1], 1004, 2005), (E[3], 1008, 2010), (E[4], 1013, 2016),
        (E[5], 1017, 2021)]
    assert ds.skips.as_dict() == {"encoder: counter decreased (reset or wrap)": 1}
    assert ds.skips.examples["encoder: counter decreased (reset or wrap)"][0].startswith(
        f"{root / ENC}:3:")


def test_encoder_glitch_is_dropped_without_rebasing(root: Path) -> None:
    (root / ENC).write_text(
        f"{E[0]},1000,2000\n{E[1]},1004,2005\n{E[2]},3,7\n{E[3]},1013,2016\n"
        f"{E[4]},1018,2022\n{E[5]},1022,2027\n")
    ds = KaistDataset(root)
    ticks = list(ds.stream(["wheel"]))
    assert [(t.left_ticks, t.right_ticks) for t in ticks] == [
        (1000, 2000), (1004, 2005), (1013, 2016), (1018, 2022), (1022, 2027)]
    assert ds.skips.as_dict() == {"encoder: counter decreased (reset or wrap)": 1}


def test_blank_lines_are_ignored(root: Path) -> None:
    p = root / ENC
    p.write_text(p.read_text().replace("\n", "\r\n\n"))
    ds = KaistDataset(root)
    assert len(list(ds.stream(["wheel"]))) == 6 and ds.skips.total() == 0


# --------------------------------------------------------------------------- folders, calibration
def test_missing_optional_sensor_warns(root: Path) -> None:
    (root / GPS).unlink()
    ds = KaistDataset(root)
    assert "gps" not in ds.sensors()
    assert any("sensor_data/gps.csv" in w for w in ds.warnings)
    assert _sig(list(ds.stream())) == [s for s in ORDER_DATA_STAMP if s[0] != "G"]
    assert ds.skips.total() == 0


def test_missing_images_disable_camera_and_their_calibration_is_optional(root: Path) -> None:
    for p in (root / "image" / "stereo_left").iterdir():
        p.unlink()
    (root / "image" / "stereo_left").rmdir()
    (root / "calibration" / "left.yaml").unlink()
    ds = KaistDataset(root)
    assert "camera" not in ds.sensors() and ds.calibration.camera is None
    assert any("camera disabled" in w for w in ds.warnings)
    assert all(not isinstance(m, Image) for m in ds.stream())


def test_not_a_kaist_folder(tmp_path: Path) -> None:
    other = tmp_path / "other"
    other.mkdir()
    (other / "notes.txt").write_text("hello")
    assert not is_kaist_folder(other)
    with pytest.raises(DatasetError, match="not a KAIST"):
        KaistDataset(other)
    with pytest.raises(DatasetError, match="no such folder"):
        KaistDataset(tmp_path / "missing")
    empty = tmp_path / "empty"
    (empty / "sensor_data").mkdir(parents=True)
    assert is_kaist_folder(empty)
    with pytest.raises(DatasetError, match="none of the KAIST sensor files"):
        KaistDataset(empty)


def test_unknown_sensor_name(root: Path) -> None:
    with pytest.raises(DatasetError, match="unknown sensor"):
        KaistDataset(root).stream(["lidar"])


def test_required_calibration_files(root: Path) -> None:
    (root / "calibration" / "EncoderParameter.txt").unlink()
    with pytest.raises(CalibrationError, match="EncoderParameter.txt"):
        KaistDataset(root)
    (root / ENC).unlink()
    assert KaistDataset(root).calibration.encoder is None
    (root / "calibration" / "Vehicle2Stereo.txt").unlink()
    with pytest.raises(CalibrationError, match="Vehicle2Stereo.txt"):
        KaistDataset(root)


def test_encoder_parameter_missing_key(tmp_path: Path) -> None:
    p = tmp_path / "EncoderParameter.txt"
    p.write_text("Encoder resolution: 4096\nEncoder left wheel diameter: 0.6\n"
                 "Encoder right wheel diameter: 0.6\n")
    with pytest.raises(CalibrationError, match=r"EncoderParameter.txt: missing key "
                                               r"'Encoder wheel base'"):
        read_encoder_parameter(p)


def test_camera_yaml_missing_key_names_file_and_key(root: Path) -> None:
    p = root / "calibration" / "left.yaml"
    p.write_text(hm.LEFT_YAML.replace("camera_matrix:", "camera_matrx:"))
    with pytest.raises(CalibrationError, match=r"left.yaml: missing key 'camera_matrix'"):
        KaistDataset(root)


def test_camera_yaml_tolerant_forms(tmp_path: Path) -> None:
    p = tmp_path / "left.yaml"
    p.write_text("%YAML:1.0\n---\nimage_width: 1280\nimage_height: 560\n"
                 "camera_matrix: !!opencv-matrix\n  rows: 3\n  cols: 3\n  dt: d\n"
                 "  data: [816.9, 0., 608.5, 0., 811.6, 263.5, 0., 0., 1.]\n"
                 "distortion_coefficients: [[-0.05], [0.13], [-0.001], [-0.0009]]\n")
    cam = read_camera_yaml(p)
    assert (cam.width, cam.height, cam.fx, cam.cy) == (1280, 560, 816.9, 263.5)
    np.testing.assert_array_equal(cam.distortion, [-0.05, 0.13, -0.001, -0.0009, 0.0])


def test_image_size_is_read_from_the_png_not_hard_coded(root: Path) -> None:
    p = root / "calibration" / "left.yaml"
    p.write_text(hm.LEFT_YAML.replace("image_width: 64", "image_width: 1280")
                 .replace("image_height: 40", "image_height: 560"))
    ds = KaistDataset(root)
    assert list(ds.stream(["camera"])) == []
    assert ds.skips.as_dict() == {"camera: image size differs from calibration": 3}


# --------------------------------------------------------------------------- helpers, writer
def _quat_to_rotmat(q: np.ndarray) -> np.ndarray:
    w, x, y, z = q / np.linalg.norm(q)
    return np.array([[1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
                     [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
                     [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)]])


def test_rotmat_to_quat_all_branches(rng: np.random.Generator) -> None:
    qs = rng.normal(size=(200, 4))
    qs = np.vstack([qs, [[0, 1, 0, 0], [0, 0, 1, 0], [0, 0, 0, 1], [1, 0, 0, 0],
                         [1e-9, 1, 1e-9, 0]]])
    qs /= np.linalg.norm(qs, axis=1, keepdims=True)
    qs[qs[:, 0] < 0] *= -1
    R = np.stack([_quat_to_rotmat(q) for q in qs])
    got = rotmat_to_quat_wxyz(R)
    # q and -q are the same rotation: compare up to sign
    err = np.minimum(np.abs(got - qs).max(axis=1), np.abs(got + qs).max(axis=1))
    assert err.max() < 1e-12
    assert np.all(got[:, 0] >= 0)


def test_bayer_mosaic_inverts_with_bayer_rg(tmp_path: Path) -> None:
    bgr = np.zeros((40, 64, 3), np.uint8)
    bgr[:, :32] = hm.COLOUR_A
    bgr[:, 32:] = hm.COLOUR_B
    m = bayer_bggr_mosaic(bgr)
    np.testing.assert_array_equal(m, hm.mosaic_of(hm.COLOUR_A, hm.COLOUR_B))
    back = cv2.cvtColor(m, cv2.COLOR_BayerRG2BGR)
    assert np.all(back[2:-2, 2:28] == hm.COLOUR_A) and np.all(back[2:-2, 36:-2] == hm.COLOUR_B)
    write_bayer_png(tmp_path / "x.png", bgr)
    np.testing.assert_array_equal(cv2.imread(str(tmp_path / "x.png"), cv2.IMREAD_UNCHANGED), m)


def test_writer_rejects_bad_input(tmp_path: Path) -> None:
    with pytest.raises(ValueError, match="strictly increasing"):
        write_gps_csv(tmp_path / "g.csv", [2, 1], [0, 0], [0, 0], [0, 0], np.eye(3))
    with pytest.raises(ValueError, match="integers"):
        write_gps_csv(tmp_path / "g.csv", [1.0, 2.0], [0, 0], [0, 0], [0, 0], np.eye(3))
    with KaistWriter(tmp_path / "w") as w:
        w.add_encoder(10, 0, 0)
        with pytest.raises(ValueError, match="does not increase"):
            w.add_encoder(10, 1, 1)


def test_writer_reader_round_trip(tmp_path: Path, rng: np.random.Generator) -> None:
    root = tmp_path / "sim"
    t0 = 1_600_000_000_123_456_789
    n_e, n_g, n_v, n_c, n_p = 50, 5, 5, 4, 10
    te = t0 + np.arange(n_e) * 10_000_000
    tg = t0 + 3_000_001 + np.arange(n_g) * 100_000_000
    tv = t0 + 5_000_002 + np.arange(n_v) * 100_000_000
    tc = t0 + np.arange(n_c) * 100_000_000        # shares stamps with the encoder
    tp = t0 + np.arange(n_p) * 50_000_000
    left = np.cumsum(rng.integers(0, 40, n_e)) + 10**9
    right = np.cumsum(rng.integers(0, 40, n_e)) + 2 * 10**9
    lat = 36.37 + rng.uniform(-1e-3, 1e-3, n_g)
    lon = 127.36 + rng.uniform(-1e-3, 1e-3, n_g)
    alt = 80 + rng.normal(size=n_g)
    A = rng.normal(size=(n_g, 3, 3))
    cov = A @ A.transpose(0, 2, 1)
    vlat = 36.37 + rng.uniform(-1e-3, 1e-3, n_v)
    vlon = 127.36 + rng.uniform(-1e-3, 1e-3, n_v)
    stds = rng.uniform(0.01, 0.1, (n_v, 3))
    qs = rng.normal(size=(n_p, 4))
    qs /= np.linalg.norm(qs, axis=1, keepdims=True)
    qs[qs[:, 0] < 0] *= -1
    T = np.tile(np.eye(4), (n_p, 1, 1))
    T[:, :3, :3] = [_quat_to_rotmat(q) for q in qs]
    T[:, :3, 3] = rng.uniform(-1, 1, (n_p, 3)) * 1e3 + [350000.0, 4000000.0, 50.0]
    colours = [tuple(int(v) for v in rng.integers(0, 256, 3)) for _ in range(n_c)]
    enc = EncoderCalibration(4096.0, 0.623479, 0.622806, 1.52439)
    cam = CameraCalibration(width=64, height=40,
                            K=[[816.9, 0.0, 32.1], [0.0, 811.57, 19.9], [0.0, 0.0, 1.0]],
                            distortion=[-0.056143, 0.139526, -0.0012156, -0.00097281,
                                        -0.080878])
    R_O_C = np.array(hm.R_PUBLISHED)
    R_O_C = np.linalg.svd(R_O_C)[0] @ np.linalg.svd(R_O_C)[2]

    with KaistWriter(root, vrs_columns=17) as w:
        w.write_calibration(encoder=enc, camera=cam, R_O_C=R_O_C, p_O_C=hm.T_PUBLISHED)
        for i in range(n_e):
            w.add_encoder(int(te[i]), int(left[i]), int(right[i]))
        for i in range(n_c):
            bgr = np.zeros((40, 64, 3), np.uint8)
            bgr[:] = colours[i]
            w.add_image(int(tc[i]), bgr)
        for i in range(n_g):
            w.add_gps(int(tg[i]), lat[i], lon[i], alt[i], cov[i])
        for i in range(n_v):
            w.add_vrs_gps(int(tv[i]), vlat[i], vlon[i], 70.0 + i, stds[i, 0], stds[i, 1],
                          stds[i, 2], fix_state=4 if i % 2 else 5)
        for i in range(n_p):
            w.add_pose(int(tp[i]), T[i])
    assert len((root / "sensor_data" / "vrs_gps.csv").read_text().splitlines()[0]
               .split(",")) == 17

    ds = KaistDataset(root)
    assert ds.sensors() == ["wheel", "gps", "vrs_gps", "camera", "ground_truth"]
    ms = list(ds.stream())
    assert ds.skips.total() == 0
    assert len(ms) == n_e + n_g + n_v + n_c
    stamps = [m.stamp_ns for m in ms]
    assert stamps == sorted(stamps)
    ticks = [m for m in ms if isinstance(m, WheelTicks)]
    assert [t.stamp_ns for t in ticks] == te.tolist()
    assert [t.left_ticks for t in ticks] == left.tolist()
    assert [t.right_ticks for t in ticks] == right.tolist()
    gps = [m for m in ms if isinstance(m, GpsFix) and m.source is GpsSource.GPS]
    np.testing.assert_allclose([g.lat_deg for g in gps], lat, rtol=0, atol=1e-9)
    np.testing.assert_allclose([g.lon_deg for g in gps], lon, rtol=0, atol=1e-9)
    assert [g.lat_deg for g in gps] == lat.tolist()   # repr round-trips exactly
    np.testing.assert_array_equal(np.stack([g.covariance_enu for g in gps]), cov)
    np.testing.assert_array_equal([g.alt_m for g in gps], alt)
    vrs = [m for m in ms if isinstance(m, GpsFix) and m.source is GpsSource.VRS]
    assert [v.stamp_ns for v in vrs] == tv.tolist()
    assert [v.status for v in vrs] == [5, 4, 5, 4, 5]
    np.testing.assert_allclose([v.lon_deg for v in vrs], vlon, rtol=0, atol=1e-9)
    np.testing.assert_allclose(np.stack([np.diag(v.covariance_enu) for v in vrs]),
                               stds[:, [1, 0, 2]] ** 2, rtol=ulp_tolerance(1.0))
    images = [m for m in ms if isinstance(m, Image)]
    assert [im.stamp_ns for im in images] == tc.tolist()
    for im, (b, g, r) in zip(images, colours, strict=True):
        expected = round(0.114 * b + 0.587 * g + 0.299 * r)
        assert np.all(np.abs(im.gray()[2:-2, 2:-2].astype(int) - expected) <= 1)
    # equal stamps: data_stamp.csv keeps the writer's call order (encoder first)
    first = [type(m).__name__ for m in ms if m.stamp_ns == int(tc[1])]
    assert first == ["WheelTicks", "Image"]

    cal = ds.calibration
    assert cal.encoder == enc
    assert cal.camera is not None
    np.testing.assert_array_equal(cal.camera.K, cam.K)
    np.testing.assert_array_equal(cal.camera.distortion, cam.distortion)
    assert_close_ulps(cal.R_O_C, R_O_C)
    np.testing.assert_array_equal(cal.p_O_C, hm.T_PUBLISHED)

    gt = ds.ground_truth()
    assert gt is not None
    np.testing.assert_array_equal(gt.stamps_ns, tp)
    np.testing.assert_array_equal(gt.p_A_B, T[:, :3, 3])
    np.testing.assert_allclose(gt.q_A_B, qs, atol=1e-12)


def test_vrs_writer_18_columns_round_trip(tmp_path: Path) -> None:
    root = hm.make_handmade(tmp_path / "seq")
    write_vrs_gps_csv(root / VRS, [V[0], V[1]], [37.123456789012, 37.2], [127.1, 127.2],
                      [10.0, 11.0], [0.1, 0.2], [0.3, 0.4], [0.5, 0.6], fix_state=[4, 1])
    first = (root / VRS).read_text().splitlines()[0].split(",")
    assert len(first) == 18 and first[1] == "37.123456789012"
    fixes = list(KaistDataset(root).stream(["vrs_gps"]))
    assert [f.status for f in fixes] == [4, 1]
    assert fixes[0].lat_deg == 37.123456789012
    np.testing.assert_allclose(np.diag(fixes[1].covariance_enu), [0.16, 0.04, 0.36])
