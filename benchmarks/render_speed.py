"""Speed of the simulator's image renderer: ms per frame to render and to write the PNG.

Builds a KAIST-like street (buildings 12-40 m wide and 6-30 m high with window grids, a
quarter of them with brick panels, side walls, poles, trees, lane dashes and crosswalks, as
``gpsvwo.simulation.config.WorldConfig`` describes it) without depending on the world
generator, drives the KAIST camera along it at 10 m/s, and times ``Renderer.render`` and
``write_bayer_png`` side by side on the same frames, single-threaded (one core, as each of
the ``jobs`` worker processes runs), in wall-clock and in process CPU time (the machines
are shared: CPU time is the steadier figure). Optionally times ``render_frames`` end to end.

    python benchmarks/render_speed.py [--frames N] [--jobs J] [--out results.json]
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import statistics
import sys
import tempfile
import time
from pathlib import Path

import cv2
import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from gpsvwo.datasets.kaist_writer import write_bayer_png  # noqa: E402
from gpsvwo.geometry import project_to_so3, rot_from_ypr  # noqa: E402
from gpsvwo.provenance import PROVENANCE_KEY, provenance  # noqa: E402
from gpsvwo.simulation.render import Renderer, RenderOptions, render_frames  # noqa: E402
from gpsvwo.simulation.scene import Quad, QuadKind, Scene  # noqa: E402
from gpsvwo.types import CameraCalibration  # noqa: E402

KAIST_CAMERA = CameraCalibration(
    1280, 560, np.array([[816.90, 0.0, 608.51], [0.0, 811.57, 263.48], [0.0, 0.0, 1.0]]),
    np.array([-0.056143, 0.139526, -0.0012156, -0.00097281, -0.080878]))
KAIST_R_O_C = project_to_so3(np.array([[-0.00680499, -0.0153215, 0.99985],
                                       [-0.999977, 0.000334627, -0.00680066],
                                       [-0.000230383, -0.999883, -0.0153234]]))
KAIST_P_O_C = np.array([1.64239, 0.247401, 1.58411])


def _quad(kind: QuadKind, origin, axis_s, axis_t, w, h, base, rects, grays, seed) -> Quad:
    r = np.asarray(rects, dtype=np.float64).reshape(-1, 4)
    g = np.asarray(grays, dtype=np.float64).reshape(-1)
    if g.size == 1 and r.shape[0] != 1:
        g = np.full(r.shape[0], float(g[0]))
    return Quad(kind, np.asarray(origin, float), np.asarray(axis_s, float),
                np.asarray(axis_t, float), float(w), float(h), float(base), r, g, seed)


def _grid(w: float, h: float, rw: float, rh: float, ps: float, pt: float, m: float,
          stagger: bool = False) -> np.ndarray:
    out = []
    t, row = m, 0
    while t + rh <= h - m:
        s = m + (0.5 * ps if stagger and row % 2 else 0.0)
        while s + rw <= w - m:
            out.append((s, t, s + rw, t + rh))
            s += ps
        t += pt
        row += 1
    return np.array(out).reshape(-1, 4)


def street_scene(length_m: float = 900.0, seed: int = 0) -> Scene:
    """Both sides of a straight street along +x (kerbs at y = ±7 m) with cross streets."""
    rng = np.random.default_rng(seed)
    quads: list[Quad] = []
    cross = np.arange(150.0, length_m, 160.0)  # cross streets (14 m wide)

    def free(x0: float, x1: float) -> bool:
        return not np.any((cross + 7.0 > x0) & (cross - 7.0 < x1))

    for side in (+1.0, -1.0):
        x = -60.0
        while x < length_m:
            w = rng.uniform(12.0, 40.0)
            h = rng.uniform(6.0, 30.0)
            if not free(x, x + w):
                x += w + rng.uniform(0.0, 8.0)
                continue
            y = side * (7.0 + rng.uniform(2.0, 5.0))
            base = rng.uniform(50.0, 170.0)
            if rng.uniform() < 0.25:
                rects = _grid(w, h, 0.9, 0.4, 1.0, 0.5, 0.2, stagger=True)
                grays = np.clip(base + rng.normal(0.0, 35.0, rects.shape[0]), 0, 255)
            else:
                rects = _grid(w, h, rng.uniform(1.0, 1.6), rng.uniform(1.2, 1.8), 3.0, 3.4, 1.0)
                grays = np.clip(base + rng.choice([-60.0, 70.0]) + rng.normal(0, 10, len(rects)),
                                0, 255)
            # facade faces the street: normal = -side * y
            if side > 0:
                q = _quad(QuadKind.FACADE, (x, y, 0), (1, 0, 0), (0, 0, 1), w, h, base,
                          rects, grays, len(quads))
            else:
                q = _quad(QuadKind.FACADE, (x + w, y, 0), (-1, 0, 0), (0, 0, 1), w, h, base,
                          rects, grays, len(quads))
            quads.append(q)
            d = 12.0  # side walls
            for xe in (x, x + w):
                sw = _grid(d, h, 1.2, 1.5, 3.0, 3.4, 1.0)
                quads.append(_quad(QuadKind.FACADE, (xe, y, 0), (0, side, 0), (0, 0, 1), d, h,
                                   base * 0.8, sw, np.clip(base * 0.8 + 60, 0, 255), len(quads)))
            x += w + rng.uniform(0.0, 8.0)
        for xp in np.arange(-50.0, length_m, 30.0) + rng.uniform(0, 10):  # poles
            quads.append(_quad(QuadKind.POLE, (xp, side * 7.3, 0), (0, -side, 0), (0, 0, 1),
                               0.3, 6.0, 60, [(0.02, 4.0, 0.28, 4.6)], 220, len(quads)))
        for xt in np.arange(-40.0, length_m, 25.0) + rng.uniform(0, 10):  # trees
            quads.append(_quad(QuadKind.TREE, (xt, side * 7.8, 0), (0, -side, 0), (0, 0, 1),
                               0.4, 3.0, 70, np.zeros((0, 4)), [], len(quads)))
            leaves = _grid(3.0, 3.0, 0.35, 0.3, 0.5, 0.45, 0.1, stagger=True)
            quads.append(_quad(QuadKind.TREE, (xt - 1.5 * side, side * 7.8, 2.8), (0, -side, 0),
                               (0, 0, 1), 3.0, 3.0, 60, leaves,
                               np.clip(60 + rng.normal(0, 30, len(leaves)), 0, 255), len(quads)))
    # road surface with centre dashes and crosswalks
    dash = np.array([(s, 6.92, s + 3.0, 7.08) for s in np.arange(0.0, length_m + 60, 8.0)])
    quads.append(_quad(QuadKind.ROAD, (-60, 7, 0.0), (1, 0, 0), (0, -1, 0), length_m + 60, 14.0,
                       90, dash, 230, len(quads)))
    for xc in cross:
        zebra = np.array([(0.2, t, 3.2, t + 0.5) for t in np.arange(0.5, 13.5, 1.0)])
        quads.append(_quad(QuadKind.ROAD, (xc - 12.0, 7, 0.001), (1, 0, 0), (0, -1, 0), 3.4,
                           14.0, 90, zebra, 235, len(quads)))
    lm, lq = [], []
    for i, q in enumerate(quads):
        c = q.rect_corners_W().reshape(-1, 3)
        lm.append(c)
        lq += [i] * len(c)
    L = np.concatenate(lm)
    return Scene(quads, np.arange(len(L), dtype=np.int64), L, np.array(lq, dtype=np.int64))


def drive(n: int, speed_mps: float = 10.0, rate_hz: float = 10.0) -> list[tuple[int, np.ndarray]]:
    """Poses along the right lane with a gentle weave, pitch and roll bumps."""
    out = []
    for i in range(n):
        t = i / rate_hz
        T = np.eye(4)
        T[:3, :3] = rot_from_ypr(0.03 * np.sin(0.3 * t), 0.01 * np.sin(2.1 * t),
                                 0.008 * np.sin(1.7 * t))
        T[:3, 3] = (speed_mps * t, -3.5 + 0.3 * np.sin(0.2 * t), 0.0)
        out.append((1_600_000_000_000_000_000 + int(round(t * 1e9)), T))
    return out


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--frames", type=int, default=300)
    ap.add_argument("--jobs", type=int, default=2, help="also time render_frames with J jobs")
    ap.add_argument("--out", type=Path,
                    default=Path(__file__).parent / "results" / "render_speed.json")
    ap.add_argument("--supersampling", type=int, default=RenderOptions().supersampling)
    args = ap.parse_args()

    scene = street_scene()
    n_rects = sum(q.rects_st.shape[0] for q in scene.quads)
    frames = drive(args.frames)
    opts = RenderOptions(blur_sigma_px=0.6, noise_sigma=2.0, supersampling=args.supersampling)
    cv2.setNumThreads(1)
    t0 = time.perf_counter()
    r = Renderer(scene, KAIST_CAMERA, KAIST_R_O_C, KAIST_P_O_C, opts)
    setup_s = time.perf_counter() - t0
    render_ms, write_ms, render_cpu, write_cpu = [], [], [], []
    with tempfile.TemporaryDirectory() as tmp:
        for stamp, T in frames:
            a, ac = time.perf_counter(), time.process_time()
            img = r.render(T, stamp * 1e-9, frame_index=stamp)
            b, bc = time.perf_counter(), time.process_time()
            write_bayer_png(Path(tmp) / f"{stamp}.png", img)
            c, cc = time.perf_counter(), time.process_time()
            render_ms.append(1e3 * (b - a))
            write_ms.append(1e3 * (c - b))
            render_cpu.append(1e3 * (bc - ac))
            write_cpu.append(1e3 * (cc - bc))
        png_kb = statistics.mean(p.stat().st_size for p in Path(tmp).glob("*.png")) / 1024
    cv2.setNumThreads(-1)
    res = {
        "scene": {"quads": len(scene.quads), "rects": n_rects},
        "image": [KAIST_CAMERA.width, KAIST_CAMERA.height],
        "options": {"supersampling": opts.supersampling, "blur_sigma_px": opts.blur_sigma_px,
                    "noise_sigma": opts.noise_sigma, "texture_noise": opts.texture_noise},
        "frames": len(frames),
        "setup_s": round(setup_s, 3),
        "render_ms_per_frame": {"mean": round(statistics.mean(render_ms), 2),
                                "median": round(statistics.median(render_ms), 2),
                                "p95": round(float(np.percentile(render_ms, 95)), 2)},
        "write_png_ms_per_frame": {"mean": round(statistics.mean(write_ms), 2),
                                   "median": round(statistics.median(write_ms), 2)},
        "cpu_ms_per_frame": {"render": round(statistics.mean(render_cpu), 2),
                             "write_png": round(statistics.mean(write_cpu), 2)},
        "load_average_1min": round(os.getloadavg()[0], 2),
        "png_kib": round(png_kb, 1),
    }
    total = res["render_ms_per_frame"]["mean"] + res["write_png_ms_per_frame"]["mean"]
    res["one_core_ms_per_frame"] = round(total, 2)
    cpu = res["cpu_ms_per_frame"]
    res["projected_6000_frames_2_cores_min_from_cpu"] = round(
        (cpu["render"] + cpu["write_png"]) * 6000 / 2 / 60e3, 2)
    if args.jobs > 1:
        with tempfile.TemporaryDirectory() as tmp:
            a = time.perf_counter()
            c0 = resource.getrusage(resource.RUSAGE_CHILDREN)
            render_frames(scene, KAIST_CAMERA, KAIST_R_O_C, KAIST_P_O_C, frames, Path(tmp),
                          options=opts, jobs=args.jobs)
            wall = time.perf_counter() - a
            c1 = resource.getrusage(resource.RUSAGE_CHILDREN)  # the workers, once joined
        child_cpu = (c1.ru_utime - c0.ru_utime) + (c1.ru_stime - c0.ru_stime)
        res["render_frames"] = {
            "jobs": args.jobs, "wall_s": round(wall, 2),
            "ms_per_frame_wall": round(1e3 * wall / len(frames), 2),
            "worker_cpu_ms_per_frame": round(1e3 * child_cpu / len(frames), 2),
            "worker_cpu_s_total_incl_startup": round(child_cpu, 2)}
        res["projected_6000_frames_min"] = round(wall / len(frames) * 6000 / 60, 2)
        res["load_average_1min_after"] = round(os.getloadavg()[0], 2)
    res = {PROVENANCE_KEY: provenance({"args": vars(args), "options": opts}), **res}
    print(json.dumps(res, indent=2))
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(res, indent=2) + "\n")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
