"""Fault injection into a copy of a KAIST-format folder: the faults of docs/reliability.md.

Every fault edits the data files only -- ``sensor_data/*.csv`` and, for the feature-level
camera of a simulated drive, ``simulation/features.csv`` -- never the simulator's world model
and never the estimator. The copy hard-links every file and replaces only the files a fault
rewrites, so a copy of a 200 MB folder costs almost nothing.

Times are seconds from the first encoder stamp of the folder.
"""

from __future__ import annotations

import os
import shutil
from collections.abc import Callable, Iterable
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

GPS_CSV = "sensor_data/gps.csv"
ENCODER_CSV = "sensor_data/encoder.csv"
DATA_STAMP_CSV = "sensor_data/data_stamp.csv"
FEATURES_CSV = "simulation/features.csv"
STEREO_LEFT = "image/stereo_left"

_EARTH_R = 6378137.0


@dataclass
class FaultRecord:
    """What an injection did (for the results file)."""

    name: str
    start_s: float
    end_s: float
    params: dict = field(default_factory=dict)
    edited: dict = field(default_factory=dict)   # file -> rows changed / removed

    def as_dict(self) -> dict:
        """Plain data, for a results file."""
        return {"name": self.name, "start_s": self.start_s, "end_s": self.end_s,
                "params": self.params, "edited": self.edited}


def copy_sequence(src: Path, dst: Path) -> Path:
    """A copy of ``src`` at ``dst`` made of hard links (falls back to real copies)."""
    if dst.exists():
        shutil.rmtree(dst)

    def link(a: str, b: str) -> None:
        try:
            os.link(a, b)
        except OSError:
            shutil.copy2(a, b)

    shutil.copytree(src, dst, copy_function=link)
    return dst


def t0_ns(folder: Path) -> int:
    """The first encoder stamp: time zero of the fault windows."""
    with open(folder / ENCODER_CSV, encoding="utf-8") as fh:
        return int(fh.readline().split(",", 1)[0])


def _window(folder: Path, start_s: float, end_s: float) -> tuple[int, int]:
    t0 = t0_ns(folder)
    return t0 + int(round(start_s * 1e9)), t0 + int(round(end_s * 1e9))


def _rewrite(path: Path, fn: Callable[[str], str | None]) -> int:
    """Rewrite ``path`` line by line (``fn``: new line, or None to drop); returns changes.

    Writes a new file and renames it over the old one, so a hard link to the original (the
    un-faulted sequence) is left untouched.
    """
    tmp = path.with_name(path.name + ".tmp")
    n = 0
    with open(path, encoding="utf-8") as src, open(tmp, "w", encoding="utf-8") as dst:
        for line in src:
            new = fn(line)
            if new != line:
                n += 1
            if new is not None:
                dst.write(new)
    os.replace(tmp, path)
    return n


def _stamp(line: str) -> int | None:
    head = line.split(",", 1)[0].strip()
    try:
        return int(head)
    except ValueError:
        return None


def rebuild_data_stamp(folder: Path, sensor: str, stamps: Iterable[int]) -> None:
    """Replace the ``sensor`` rows of data_stamp.csv by ``stamps`` (stable sort by stamp)."""
    path = folder / DATA_STAMP_CSV
    rows: list[tuple[int, int, str]] = []
    with open(path, encoding="utf-8") as fh:
        for i, line in enumerate(fh):
            ns_s, _, name = line.strip().partition(",")
            if name != sensor:
                rows.append((int(ns_s), i, name))
    rows += [(int(s), len(rows) + k, sensor) for k, s in enumerate(stamps)]
    rows.sort(key=lambda r: r[0])
    tmp = path.with_name(path.name + ".tmp")
    with open(tmp, "w", encoding="utf-8") as fh:
        fh.writelines(f"{ns},{name}\n" for ns, _, name in rows)
    os.replace(tmp, path)


def _file_stamps(path: Path) -> list[int]:
    with open(path, encoding="utf-8") as fh:
        return [s for s in (_stamp(line) for line in fh) if s is not None]


# --------------------------------------------------------------------------- GPS
def gps_jump(folder: Path, start_s: float, duration_s: float, offset_m: float,
             bearing_deg: float = 60.0) -> FaultRecord:
    """Every consumer-GPS fix in the window is moved ``offset_m`` horizontally (a step jump
    of the reported position, as a multipath or a receiver reset gives; the covariance stays
    as reported)."""
    a, b = _window(folder, start_s, start_s + duration_s)
    de = offset_m * np.sin(np.radians(bearing_deg))
    dn = offset_m * np.cos(np.radians(bearing_deg))

    def fn(line: str) -> str | None:
        t = _stamp(line)
        if t is None or not a <= t < b:
            return line
        c = line.rstrip("\n").split(",")
        lat, lon = float(c[1]), float(c[2])
        c[1] = repr(float(lat + np.degrees(dn / _EARTH_R)))
        c[2] = repr(float(lon + np.degrees(de / (_EARTH_R * np.cos(np.radians(lat))))))
        return ",".join(c) + "\n"

    n = _rewrite(folder / GPS_CSV, fn)
    return FaultRecord(f"gps_jump_{offset_m:.0f}m", start_s, start_s + duration_s,
                       {"offset_m": offset_m, "bearing_deg": bearing_deg},
                       {GPS_CSV: n})


def gps_outage(folder: Path, start_s: float, duration_s: float) -> FaultRecord:
    """No consumer-GPS fix in the window (rows removed from gps.csv and data_stamp.csv)."""
    a, b = _window(folder, start_s, start_s + duration_s)

    def fn(line: str) -> str | None:
        t = _stamp(line)
        return None if t is not None and a <= t < b else line

    n = _rewrite(folder / GPS_CSV, fn)
    rebuild_data_stamp(folder, "gps", _file_stamps(folder / GPS_CSV))
    return FaultRecord(f"gps_outage_{duration_s:.0f}s", start_s, start_s + duration_s,
                       {"duration_s": duration_s}, {GPS_CSV: n})


def time_backwards(folder: Path, start_s: float, duration_s: float, back_s: float,
                   sensor_file: str = GPS_CSV, data_stamp_name: str = "gps") -> FaultRecord:
    """One sensor's clock jumps back by ``back_s`` for the window, then is right again.

    The stamps of that sensor's records in the window are decreased by ``back_s`` (in the
    sensor file and in data_stamp.csv); the records keep their content and file order.
    """
    a, b = _window(folder, start_s, start_s + duration_s)
    shift = int(round(back_s * 1e9))

    def fn(line: str) -> str | None:
        t = _stamp(line)
        if t is None or not a <= t < b:
            return line
        return f"{t - shift}," + line.split(",", 1)[1]

    n = _rewrite(folder / sensor_file, fn)
    rebuild_data_stamp(folder, data_stamp_name, _file_stamps(folder / sensor_file))
    return FaultRecord(f"time_backwards_{data_stamp_name}", start_s, start_s + duration_s,
                       {"back_s": back_s, "file": sensor_file}, {sensor_file: n})


# --------------------------------------------------------------------------- camera
def camera_blackout(folder: Path, start_s: float, duration_s: float,
                    mode: str = "black") -> FaultRecord:
    """Frames in the window see nothing.

    Feature level (a simulated folder without images): the window's rows of
    ``simulation/features.csv`` are removed; the frames stay in ``camera_stamps.csv`` (the
    camera keeps running, its frames have no features). With rendered images, the PNGs of
    the window are overwritten by black (``mode="black"``) or saturated (``"overexposed"``)
    frames of the same size.
    """
    a, b = _window(folder, start_s, start_s + duration_s)
    edited: dict[str, int] = {}
    img_dir = folder / STEREO_LEFT
    pngs = sorted(img_dir.glob("*.png")) if img_dir.is_dir() else []
    if pngs:
        import cv2

        value = 0 if mode == "black" else 255
        n = 0
        for p in pngs:
            t = int(p.stem)
            if a <= t < b:
                img = cv2.imread(str(p), cv2.IMREAD_UNCHANGED)
                tmp = p.with_name(p.stem + ".tmp.png")
                cv2.imwrite(str(tmp), np.full_like(img, value))
                os.replace(tmp, p)
                n += 1
        edited[STEREO_LEFT] = n
    if (folder / FEATURES_CSV).exists():
        def fn(line: str) -> str | None:
            t = _stamp(line)
            return None if t is not None and a <= t < b else line

        edited[FEATURES_CSV] = _rewrite(folder / FEATURES_CSV, fn)
    return FaultRecord("camera_blackout", start_s, start_s + duration_s, {"mode": mode}, edited)


# --------------------------------------------------------------------------- wheels
def wheel_slip(folder: Path, start_s: float, duration_s: float, fraction: float,
               wheel: str = "left") -> FaultRecord:
    """A burst of wheel slip: one wheel's counter runs ``fraction`` faster than it rolls.

    In the window the extra ticks grow with the wheel's own count since the start of the
    burst; after it the (cumulative) counter keeps the extra ticks it gained, as a real
    spinning wheel's encoder does.
    """
    a, b = _window(folder, start_s, start_s + duration_s)
    col = 1 if wheel == "left" else 2
    state: dict[str, int] = {}

    def fn(line: str) -> str | None:
        t = _stamp(line)
        if t is None or t < a:
            return line
        c = line.rstrip("\n").split(",")
        v = int(c[col])
        if "base" not in state:
            state["base"] = v
        if t < b:
            state["extra"] = int(round(fraction * (v - state["base"])))
        c[col] = str(v + state.get("extra", 0))
        return ",".join(c) + "\n"

    n = _rewrite(folder / ENCODER_CSV, fn)
    return FaultRecord("wheel_slip", start_s, start_s + duration_s,
                       {"fraction": fraction, "wheel": wheel,
                        "extra_ticks": state.get("extra", 0)}, {ENCODER_CSV: n})
