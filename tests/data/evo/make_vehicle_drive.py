"""Write the synthetic vehicle drive used to cross-check gpsvwo's metrics against evo.

Run once (``python tests/data/evo/make_vehicle_drive.py``); the two TUM files it writes are
committed, so the test never depends on numpy's random streams. The drive: 300 s at 2 Hz
over about 2.3 km in E, with curves and a 6 m hill (so pitch is non-zero); the estimate has
a random-walk drift, a yaw drift, white noise, small rotation errors, a rigid offset and
covers only part of the ground truth (at every ground-truth stamp up to 290 s).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
from scipy.spatial.transform import Rotation

HERE = Path(__file__).resolve().parent


def main() -> None:
    rng = np.random.default_rng(7)
    t = np.arange(0.0, 300.0, 0.5)
    stamps_ns = 1_544_590_798_000_000_000 + np.round(t * 1e9).astype(np.int64)
    yaw_rate = 0.12 * np.sin(2 * np.pi * t / 70.0) + 0.05 * np.sin(2 * np.pi * t / 23.0)
    yaw = np.cumsum(yaw_rate) * 0.5
    v = 8.0 + 1.5 * np.sin(2 * np.pi * t / 90.0)
    x = np.cumsum(v * np.cos(yaw)) * 0.5
    y = np.cumsum(v * np.sin(yaw)) * 0.5
    s = np.concatenate([[0.0], np.cumsum(np.hypot(np.diff(x), np.diff(y)))])
    z = 6.0 * np.sin(2 * np.pi * s / 900.0)
    pitch = -np.arctan(np.gradient(z, s, edge_order=2))
    R_gt = Rotation.from_euler("ZYX", np.column_stack([yaw, pitch, np.zeros_like(t)]))
    p_gt = np.column_stack([x, y, z])

    n = t.size
    walk = np.cumsum(rng.normal(0.0, 0.05, (n, 3)), axis=0)
    yaw_drift = 0.00015 * t
    R_drift = Rotation.from_euler("z", yaw_drift[:, None])
    p_est = R_drift.apply(p_gt) + walk + rng.normal(0.0, 0.2, (n, 3))
    R_est = R_drift * R_gt * Rotation.from_rotvec(rng.normal(0.0, 0.01, (n, 3)))
    offset = Rotation.from_euler("ZYX", [0.3, 0.02, -0.01])
    p_est = offset.apply(p_est) + np.array([12.0, -5.0, 1.5])
    R_est = offset * R_est
    keep = t <= 290.0

    def write(path: Path, st: np.ndarray, p: np.ndarray, R: Rotation, header: str) -> None:
        q = R.as_quat()  # x y z w
        with open(path, "w", encoding="utf-8", newline="\n") as fh:
            fh.write(f"# {header}\n# stamp x y z qx qy qz qw\n")
            for k in range(st.size):
                sec, frac = divmod(int(st[k]), 1_000_000_000)
                fh.write(f"{sec}.{frac:09d} {p[k, 0]:.6f} {p[k, 1]:.6f} {p[k, 2]:.6f} "
                         f"{q[k, 0]:.9f} {q[k, 1]:.9f} {q[k, 2]:.9f} {q[k, 3]:.9f}\n")

    write(HERE / "vehicle_drive_gt.tum", stamps_ns, p_gt, R_gt,
          "gpsvwo synthetic vehicle drive: ground truth T_E_O")
    write(HERE / "vehicle_drive_est.tum", stamps_ns[keep], p_est[keep], R_est[keep],
          "gpsvwo synthetic vehicle drive: drifting, noisy, offset estimate")


if __name__ == "__main__":
    main()
