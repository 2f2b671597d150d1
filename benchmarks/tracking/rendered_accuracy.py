"""KLT tracking error against the true projection, on images rendered by the simulator.

True projections use the true camera pose (``simulation/ground_truth.csv`` interpolated at
the image stamp, times the true ``T_O_C`` of ``simulation/truth.yaml``) and the true
intrinsics. Three figures:

1. **Landmark tracks** (the headline): a track born within 1 px of the true projection of a
   visible landmark (a texture-rectangle corner of ``simulation/landmarks.csv``, the points
   the renderer draws exactly), and no other landmark within 2 px, is that landmark's track;
   in every frame its error is ``|uv - project(landmark)|`` (the detection offset included).
   ``..._drift`` removes the birth offset: the error added by tracking alone.
2. **All tracks**: every track gets a true 3-D point at birth by casting the ray through its
   first pixel against the world's quads (rebuilt from the configuration in truth.yaml; the
   world is nothing but quads, so the nearest hit is what the renderer drew there); its error
   in later frames is the distance to that point's projection (zero at birth). This includes
   features of the fine surface texture and corners at depth discontinuities.
3. A self-check: the same projection of the landmarks against the simulator's noisy
   ``simulation/features.csv`` (median 1.18 sigma of its pixel noise).

Targets (issue 4): median tracking error < 0.5 px with >= 150 live tracks per frame.

    python benchmarks/tracking/rendered_accuracy.py DIR [--max-frames N] [--config FILE]
        [--out benchmarks/results/tracking_rendered.json]
"""

from __future__ import annotations

import argparse
import json
import sys
from collections import defaultdict
from pathlib import Path
from typing import Any

import numpy as np
import yaml
from numpy.typing import NDArray

sys.path.insert(0, str(Path(__file__).resolve().parents[2]))

from gpsvwo.commands.track import load_track_config  # noqa: E402
from gpsvwo.config import from_dict  # noqa: E402
from gpsvwo.datasets import open_dataset  # noqa: E402
from gpsvwo.frontend.vision.camera import CameraModel  # noqa: E402
from gpsvwo.frontend.vision.klt import KltTracker  # noqa: E402
from gpsvwo.frontend.vision.summary import TrackingSummary  # noqa: E402
from gpsvwo.geometry import interpolate_pose, make_T, rot_from_quat  # noqa: E402
from gpsvwo.provenance import PROVENANCE_KEY, provenance  # noqa: E402
from gpsvwo.types import CameraCalibration, Image  # noqa: E402

F64 = NDArray[np.float64]
RESULTS = Path(__file__).resolve().parents[2] / "benchmarks" / "results"


class TruePoses:
    """``T_E_O`` from simulation/ground_truth.csv, interpolated on SE(3)."""

    def __init__(self, path: Path) -> None:
        a = np.loadtxt(path, delimiter=",", dtype=np.float64, ndmin=2)
        self.t = np.loadtxt(path, delimiter=",", usecols=0, dtype=np.int64, ndmin=1)
        self.p = a[:, 1:4]
        self.q = a[:, 4:8]

    def T_E_O(self, t_ns: int) -> F64:
        i = int(np.searchsorted(self.t, t_ns, side="right")) - 1
        i = min(max(i, 0), len(self.t) - 2)
        T0 = make_T(rot_from_quat(self.q[i]), self.p[i])
        T1 = make_T(rot_from_quat(self.q[i + 1]), self.p[i + 1])
        alpha = (t_ns - int(self.t[i])) / float(self.t[i + 1] - self.t[i])
        return np.asarray(interpolate_pose(T0, T1, min(max(alpha, 0.0), 1.0)))


class QuadWorld:
    """The simulated world's quads, for ray casting (world frame W = E)."""

    def __init__(self, truth: dict[str, Any]) -> None:
        from gpsvwo.simulation.config import SimulationConfig
        from gpsvwo.simulation.simulate import build_simulation

        cfg = from_dict(SimulationConfig, truth["config"])
        scene = build_simulation(cfg).scene
        self.landmark_ids = scene.landmark_ids
        self.landmarks_W = scene.landmarks_W
        q = scene.quads
        self.origin = np.array([x.origin_W for x in q])
        self.axis_s = np.array([x.axis_s_W for x in q])
        self.axis_t = np.array([x.axis_t_W for x in q])
        self.size = np.array([(x.width_m, x.height_m) for x in q])
        self.normal = np.array([x.normal_W for x in q])

    def cast(self, p_W: F64, d_W: F64) -> tuple[F64, NDArray[np.bool_]]:
        """Nearest quad hit of rays ``p_W + λ d_W`` (d: (N, 3)); (N, 3) points, (N,) hit."""
        nd = d_W @ self.normal.T                               # (N, Q)
        num = np.einsum("qk,qk->q", self.normal, self.origin - p_W)  # (Q,)
        with np.errstate(divide="ignore", invalid="ignore"):
            lam = num[None, :] / nd
        X = p_W + lam[..., None] * d_W[:, None, :]              # (N, Q, 3)
        rel = X - self.origin[None]
        s = np.einsum("nqk,qk->nq", rel, self.axis_s)
        t = np.einsum("nqk,qk->nq", rel, self.axis_t)
        ok = ((lam > 1e-3) & (s >= 0) & (s <= self.size[:, 0]) & (t >= 0)
              & (t <= self.size[:, 1]) & np.isfinite(lam))
        lam = np.where(ok, lam, np.inf)
        best = np.argmin(lam, axis=1)
        hit = np.isfinite(lam[np.arange(len(best)), best])
        pts = p_W + lam[np.arange(len(best)), best, None] * d_W
        return np.where(hit[:, None], pts, np.nan), hit


def project_W(X_W: F64, T_W_C: F64, cam: CameraModel) -> F64:
    """(N, 2) pixels of world points (NaN behind the camera)."""
    R_C_W = T_W_C[:3, :3].T
    p_C = (X_W - T_W_C[:3, 3]) @ R_C_W.T
    uv, valid, _ = cam.project(p_C)
    uv[~valid] = np.nan
    return uv


def read_features(path: Path) -> dict[int, tuple[NDArray[np.int64], F64]]:
    """stamp -> (ids, noisy uv) of simulation/features.csv."""
    t = np.loadtxt(path, delimiter=",", usecols=(0, 1), dtype=np.int64, ndmin=2)
    uv = np.loadtxt(path, delimiter=",", usecols=(2, 3), dtype=np.float64, ndmin=2)
    out: dict[int, tuple[NDArray[np.int64], F64]] = {}
    starts = np.flatnonzero(np.r_[True, np.diff(t[:, 0]) != 0, True])
    for a, b in zip(starts[:-1], starts[1:], strict=True):
        out[int(t[a, 0])] = (t[a:b, 1], uv[a:b])
    return out


def run(root: Path, max_frames: int | None, config_path: str | None) -> dict[str, object]:
    """Track the rendered images of ``root`` and return the figures."""
    side = root / "simulation"
    truth = yaml.safe_load((side / "truth.yaml").read_text())
    c = truth["calibration"]
    cam_true = CameraModel(CameraCalibration(
        c["camera"]["width"], c["camera"]["height"], np.array(c["camera"]["K"]),
        np.array(c["camera"]["distortion"])))
    T_O_C = make_T(np.array(c["R_O_C"]), np.array(c["p_O_C"]))
    poses = TruePoses(side / "ground_truth.csv")
    world = QuadWorld(truth)
    feats = read_features(side / "features.csv")
    lm_index = {int(i): k for k, i in enumerate(world.landmark_ids.tolist())}

    ds = open_dataset(root)
    cal = ds.calibration.camera
    assert cal is not None
    _, cfg = load_track_config(config_path)
    tracker = KltTracker(CameraModel(cal), cfg)   # the tracker uses the written calibration
    summary = TrackingSummary()
    X_of: dict[int, F64] = {}
    lm_of: dict[int, int] = {}
    lm_off: dict[int, F64] = {}
    lm_err: list[float] = []
    lm_drift: list[float] = []
    lm_err_by_age: dict[int, list[float]] = defaultdict(list)
    errs: list[F64] = []
    err_by_age: dict[int, list[float]] = defaultdict(list)
    birth: dict[int, int] = {}
    selfcheck: list[F64] = []
    n_cast = n_hit = 0
    frames = 0
    for m in ds.stream(["camera"]):
        if not isinstance(m, Image):
            continue
        if max_frames is not None and frames >= max_frames:
            break
        obs = tracker.process(m.stamp_ns, m.gray())
        st = tracker.last_stats
        assert st is not None
        summary.add(obs, ms=st.ms)
        T_W_C = poses.T_E_O(m.stamp_ns) @ T_O_C
        # self-check of the truth pipeline on the simulator's own (noisy) projections
        vis_rows = np.zeros(0, np.intp)
        uv_vis = np.zeros((0, 2))
        if m.stamp_ns in feats:
            ids, uv_noisy = feats[m.stamp_ns]
            vis_rows = np.array([lm_index[int(i)] for i in ids.tolist()], dtype=np.intp)
            uv_vis = project_W(world.landmarks_W[vis_rows], T_W_C, cam_true)
            selfcheck.append(np.linalg.norm(uv_vis - uv_noisy, axis=1))
        # landmark tracks: associate at birth, then compare with the landmark's projection
        for k, tid in enumerate(obs.track_ids.tolist()):
            if tid in X_of or len(vis_rows) < 2:
                continue
            d = np.linalg.norm(uv_vis - obs.uv_px[k], axis=1)
            two = np.argpartition(d, 1)[:2]
            a, b2 = (two[0], two[1]) if d[two[0]] <= d[two[1]] else (two[1], two[0])
            if d[a] < 1.0 and d[b2] > 2.0:
                lm_of[tid] = int(vis_rows[a])
                lm_off[tid] = obs.uv_px[k] - uv_vis[a]
        lm_k = [k for k, i in enumerate(obs.track_ids.tolist()) if i in lm_of]
        if lm_k:
            rows = [lm_of[int(obs.track_ids[k])] for k in lm_k]
            uv_t = project_W(world.landmarks_W[rows], T_W_C, cam_true)
            for k, uvt in zip(lm_k, uv_t, strict=True):
                tid = int(obs.track_ids[k])
                if not np.all(np.isfinite(uvt)):
                    continue
                ek = float(np.linalg.norm(obs.uv_px[k] - uvt))
                lm_err.append(ek)
                age = frames - birth.get(tid, frames)
                lm_err_by_age[min(age, 20)].append(ek)
                if age > 0:
                    lm_drift.append(float(np.linalg.norm(obs.uv_px[k] - uvt - lm_off[tid])))
        # true 3-D points of the tracks born in this frame
        new = [k for k, i in enumerate(obs.track_ids.tolist()) if i not in X_of]
        if new:
            xn = cam_true.undistort(obs.uv_px[new])
            d_C = np.column_stack([xn, np.ones(len(new))])
            d_W = d_C @ T_W_C[:3, :3].T
            X, hit = world.cast(T_W_C[:3, 3], d_W)
            n_cast += len(new)
            n_hit += int(hit.sum())
            for j, k in enumerate(new):
                tid = int(obs.track_ids[k])
                X_of[tid] = X[j]
                birth[tid] = frames
        old = np.array([k for k, i in enumerate(obs.track_ids.tolist())
                        if birth[int(i)] < frames], dtype=np.intp)
        if old.size:
            X = np.array([X_of[int(obs.track_ids[k])] for k in old])
            e = np.linalg.norm(obs.uv_px[old] - project_W(X, T_W_C, cam_true), axis=1)
            keep = np.isfinite(e)
            errs.append(e[keep])
            for k, ek in zip(old[keep].tolist(), e[keep].tolist(), strict=True):
                err_by_age[min(frames - birth[int(obs.track_ids[k])], 20)].append(ek)
        frames += 1
    e = np.concatenate(errs) if errs else np.zeros(0)
    sc = np.concatenate(selfcheck) if selfcheck else np.zeros(0)
    rep = summary.report()
    le = np.asarray(lm_err)
    ld = np.asarray(lm_drift)
    return {
        "frames": rep.frames,
        "tracking_error_median_px": float(np.median(le)) if le.size else None,
        "tracking_error_p75_px": float(np.percentile(le, 75)) if le.size else None,
        "tracking_error_p90_px": float(np.percentile(le, 90)) if le.size else None,
        "tracking_error_drift_median_px": float(np.median(ld)) if ld.size else None,
        "tracking_error_median_by_age_px": {str(a): float(np.median(v))
                                            for a, v in sorted(lm_err_by_age.items())},
        "landmark_tracks": len(lm_of),
        "landmark_observations": int(le.size),
        "all_tracks_error_median_px": float(np.median(e)) if e.size else None,
        "all_tracks_error_p75_px": float(np.percentile(e, 75)) if e.size else None,
        "all_tracks_error_p90_px": float(np.percentile(e, 90)) if e.size else None,
        "all_tracks_error_median_by_age_px": {str(a): float(np.median(v))
                                              for a, v in sorted(err_by_age.items())},
        "all_tracks_observations": int(e.size),
        "tracks_with_true_point_fraction": n_hit / n_cast if n_cast else None,
        "tracks_per_frame_median": rep.tracks_per_frame_median,
        "tracks_per_frame_min": rep.tracks_per_frame_min,
        "track_length_median": rep.track_length_median,
        "track_length_median_weighted": rep.track_length_median_weighted,
        "single_observation_fraction": rep.single_observation_fraction,
        "ms_per_frame_median": rep.ms_per_frame_median,
        "selfcheck_landmark_vs_features_csv_median_px": float(np.median(sc)) if sc.size
        else None,
        "selfcheck_note": "features.csv carries N(0, sigma^2) pixel noise (camera."
                          "pixel_noise_px, default 0.5): the median distance is 1.18 sigma",
        "targets": {"tracking_error_median_px": "< 0.5", "tracks_per_frame_median": ">= 150"},
    }


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("dataset", type=Path, help="folder written by gpsvwo simulate --images")
    ap.add_argument("--max-frames", type=int)
    ap.add_argument("--config", help="YAML run config (its klt section is used)")
    ap.add_argument("--out", type=Path, default=RESULTS / "tracking_rendered.json")
    args = ap.parse_args()
    for need in ("simulation/truth.yaml", "simulation/ground_truth.csv",
                 "simulation/features.csv", "image/stereo_left"):
        if not (args.dataset / need).exists():
            print(f"{args.dataset / need} is missing: run gpsvwo simulate --images first",
                  file=sys.stderr)
            return 2
    res = run(args.dataset, args.max_frames, args.config)
    _, klt = load_track_config(args.config)
    res = {PROVENANCE_KEY: provenance({"args": vars(args), "klt": klt}), **res,
           "data": str(args.dataset)}
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(res, indent=2) + "\n")
    print(json.dumps(res, indent=2))
    return 0


if __name__ == "__main__":
    sys.exit(main())
