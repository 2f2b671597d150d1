"""A small KAIST-format sequence written by hand, as literal text, for the reader tests."""

from __future__ import annotations

from pathlib import Path

import numpy as np

ENCODER_CSV = """\
1544590798700000001,1000,2000
1544590798710000001,1004,2005
1544590798720000001,1009,2011
1544590798730000001,1013,2016
1544590798740000001,1018,2022
1544590798750000001,1022,2027
"""

GPS_CSV = """\
1544590798705000002,37.39856834502311,127.1065889234567,78.25,2.25,0.01,0.0,0.01,2.25,0.0,0.0,0.0,9.0
1544590798745000002,37.39856890000001,127.10658911111109,78.3,1.44,0.0,0.0,0.0,1.44,0.0,0.0,0.0,4.0
"""

# Row 1 has the 18-column layout, row 2 the 17-column one (no altitude_orthometric).
VRS_GPS_CSV = """\
1544590798715000003,37.398568123456789,127.10658898765432,353122.123,4140312.456,78.11,4,12,0.7,0.012,0.011,0.025,0,0.0,4.1,7.6,A,52.31
1544590798735000003,37.398568523456789,127.10658938765432,353122.523,4140312.856,78.13,5,11,0.9,0.05,0.04,0.09,1,123.4,4.2,7.8,A
"""

# identity; Rz(90 deg) exactly; Rz(30 deg) rounded to 6 digits (must be projected).
GLOBAL_POSE_CSV = """\
1544590798700000001,1,0,0,353100.5,0,1,0,4140300.25,0,0,1,40.0
1544590798720000001,0,-1,0,353100.75,1,0,0,4140300.5,0,0,1,40.125
1544590798740000001,0.866025,-0.5,0,353101.0,0.5,0.866025,0,4140300.75,0,0,1,40.25
"""

STEREO_STAMP_CSV = """\
1544590798702000004
1544590798720000001
1544590798742000004
"""

# The stereo row at ...720000001 comes before the encoder row with the same stamp.
DATA_STAMP_CSV = """\
1544590798700000001,encoder
1544590798700500000,imu
1544590798701000000,fog
1544590798702000004,stereo
1544590798705000002,gps
1544590798710000001,encoder
1544590798715000003,vrs
1544590798720000001,stereo
1544590798720000001,encoder
1544590798730000001,encoder
1544590798735000003,vrs
1544590798740000001,encoder
1544590798742000004,stereo
1544590798745000002,gps
1544590798750000001,encoder
1544590798750500000,velodyne_left
"""

ENCODER_PARAMETER_TXT = """\
# Encoder calibration (keys deliberately out of order)
Encoder wheel base: 1.52439
Encoder resolution: 4096
Encoder left wheel diameter: 0.623479
Encoder right wheel diameter: 0.622806
"""

VEHICLE2STEREO_TXT = (
    "Vehicle2Stereo calibration\n"
    "R: -0.00680499 -0.0153215 0.99985 -0.999977 0.000334627 -0.00680066"
    " -0.000230383 -0.999883 -0.0153234\n"  # one line in the file
    "T: 1.64239 0.247401 1.58411\n"
)

LEFT_YAML = """\
image_width: 64
image_height: 40
camera_name: stereo_left
camera_matrix:
  rows: 3
  cols: 3
  data: [816.90, 0.0, 608.51, 0.0, 811.57, 263.48, 0.0, 0.0, 1.0]
distortion_model: plumb_bob
distortion_coefficients:
  rows: 1
  cols: 5
  data: [-0.056143, 0.139526, -0.0012156, -0.00097281, -0.080878]
rectification_matrix:
  rows: 3
  cols: 3
  data: [1, 0, 0, 0, 1, 0, 0, 0, 1]
projection_matrix:
  rows: 3
  cols: 4
  data: [816.90, 0.0, 608.51, 0.0, 0.0, 811.57, 263.48, 0.0, 0.0, 0.0, 1.0, 0.0]
"""

R_PUBLISHED = [[-0.00680499, -0.0153215, 0.99985], [-0.999977, 0.000334627, -0.00680066],
               [-0.000230383, -0.999883, -0.0153234]]
T_PUBLISHED = [1.64239, 0.247401, 1.58411]

WIDTH, HEIGHT = 64, 40
STAMPS = {
    "E": [1544590798700000001, 1544590798710000001, 1544590798720000001,
          1544590798730000001, 1544590798740000001, 1544590798750000001],
    "G": [1544590798705000002, 1544590798745000002],
    "V": [1544590798715000003, 1544590798735000003],
    "C": [1544590798702000004, 1544590798720000001, 1544590798742000004],
}

# Colours (B, G, R) of the literal mosaics, and the grey values OpenCV's BayerRG2GRAY gives
# inside a patch of constant colour: 0.114 B + 0.587 G + 0.299 R, rounded.
COLOUR_A = (200, 100, 50)    # grey 96 (a swapped R/B pattern would give 124)
COLOUR_B = (30, 90, 220)     # grey 122 (swapped: 87)


def mosaic_of(colour_left: tuple[int, int, int],
              colour_right: tuple[int, int, int]) -> np.ndarray:
    """A literal BGGR mosaic, 64x40: left half ``colour_left``, right half ``colour_right``."""
    m = np.zeros((HEIGHT, WIDTH), dtype=np.uint8)
    for x0, (b, g, r) in ((0, colour_left), (WIDTH // 2, colour_right)):
        sl = slice(x0, x0 + WIDTH // 2)
        block = np.zeros((HEIGHT, WIDTH // 2), dtype=np.uint8)
        block[0::2, 0::2] = b
        block[0::2, 1::2] = g
        block[1::2, 0::2] = g
        block[1::2, 1::2] = r
        m[:, sl] = block
    return m


MOSAICS = [mosaic_of(COLOUR_A, COLOUR_B), np.full((HEIGHT, WIDTH), 77, np.uint8),
           mosaic_of(COLOUR_B, COLOUR_A)]


def make_handmade(root: Path) -> Path:
    """Write the hand-made sequence into ``root`` and return it."""
    import cv2

    files = {
        "sensor_data/encoder.csv": ENCODER_CSV,
        "sensor_data/gps.csv": GPS_CSV,
        "sensor_data/vrs_gps.csv": VRS_GPS_CSV,
        "sensor_data/stereo_stamp.csv": STEREO_STAMP_CSV,
        "sensor_data/data_stamp.csv": DATA_STAMP_CSV,
        "global_pose.csv": GLOBAL_POSE_CSV,
        "calibration/EncoderParameter.txt": ENCODER_PARAMETER_TXT,
        "calibration/Vehicle2Stereo.txt": VEHICLE2STEREO_TXT,
        "calibration/left.yaml": LEFT_YAML,
    }
    for rel, text in files.items():
        p = root / rel
        p.parent.mkdir(parents=True, exist_ok=True)
        p.write_text(text)
    img_dir = root / "image" / "stereo_left"
    img_dir.mkdir(parents=True, exist_ok=True)
    for stamp, mosaic in zip(STAMPS["C"], MOSAICS, strict=True):
        assert cv2.imwrite(str(img_dir / f"{stamp}.png"), mosaic)
    return root


def insert_line(path: Path, lineno: int, text: str) -> None:
    """Insert ``text`` so that it becomes 1-based line ``lineno`` of ``path``."""
    lines = path.read_text().splitlines()
    lines.insert(lineno - 1, text)
    path.write_text("\n".join(lines) + "\n")


def delete_line(path: Path, lineno: int) -> str:
    """Delete 1-based line ``lineno`` of ``path``; returns it."""
    lines = path.read_text().splitlines()
    gone = lines.pop(lineno - 1)
    path.write_text("\n".join(lines) + "\n")
    return gone
