"""The Appendix example (eqs. 34-37, Fig. 7): which variance goes to zero; is it observable?

The example: the extrinsic rotation ``θ_E_V`` is constant (eq. 34), the antenna position is
measured in E and in V, ``E_p_G = R_E_V V_p_G``, on a straight line ``E_p_G = (v_x, v_y, 0) t``
(eq. 35) with ``v_x = 3``, ``v_y = 4`` m/s. With R_E_V = I, ``H_θ = [E_p_G]×`` up to sign
(eq. 36), ``H_θᵀ H_θ = M t²`` (eq. 37) and the covariance of θ follows the Riccati flow
``Ṗ = -P M t² P``. This script

1. integrates that flow (``gpsvwo.observability.empirical.appendix_riccati``: RK4 and the
   closed form ``P(t) = (P(0)⁻¹ + M t³/3)⁻¹``) and reports every variance and the variance
   along the unobservable direction ``n = (v_x, v_y, 0)/|v|`` (the null vector of M: a
   rotation about the line of travel does not move the antenna's straight path);
2. runs Kalman filters on the same example (Fig. 7a/b style): fixes at 5 Hz with the
   paper's noise N(0, diag(1, 1, 4)) m² (eq. 33), the V-frame positions known,
   * 1-DoF: only yaw of ``R_E_V = Rz(yaw)`` estimated, from initial errors of -170..170°;
   * 3-DoF: the rotation vector (left perturbation, ``H = -[R̂ V_p_G]×``), from 20° initial
     errors about x, y, z and a random axis; once as an EKF (Jacobians at the estimate, as a
     real filter) and once with the Jacobians at the truth (the ideal linear KF the Riccati
     flow describes).

It writes ``benchmarks/results/appendix_riccati.png`` and ``appendix_riccati.json`` and
prints which variance vanishes and whether that state is observable.

    python benchmarks/appendix_riccati.py [--t-end 60] [--seed 1] [--out benchmarks/results]
"""

from __future__ import annotations

import argparse
import json
import math
import sys
from pathlib import Path
from typing import Any

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import numpy as np  # noqa: E402

from gpsvwo.geometry import rot_z, skew, so3_exp, so3_log  # noqa: E402
from gpsvwo.observability.empirical import appendix_riccati  # noqa: E402
from gpsvwo.provenance import PROVENANCE_KEY, provenance  # noqa: E402

VX, VY = 3.0, 4.0
GPS_HZ = 5.0
R_GPS = np.diag([1.0, 1.0, 4.0])  # eq. 33, m²
N_TRAVEL = np.array([VX, VY, 0.0]) / math.hypot(VX, VY)


def wrap(a: float) -> float:
    return (a + math.pi) % (2 * math.pi) - math.pi


def riccati(t_end: float, p0: float) -> dict[str, Any]:
    t, P, P_closed = appendix_riccati(vx=VX, vy=VY, p0=p0, t_end=t_end, n_steps=6000)
    along = np.einsum("i,kij,j->k", N_TRAVEL, P, N_TRAVEL)
    eig = np.linalg.eigvalsh(P)
    return {"t": t, "P": P, "P_closed": P_closed, "along_travel": along, "eig": eig,
            "rk4_vs_closed_max_abs": float(np.abs(P - P_closed).max())}


def kf_1dof(t_end: float, rng: np.random.Generator, init_deg: list[float],
            sigma0_deg: float) -> dict[str, Any]:
    """EKF on yaw only: R_E_V = Rz(yaw), truth yaw 0, V_p_G = (vx, vy, 0) t."""
    n = int(t_end * GPS_HZ)
    t = np.arange(1, n + 1) / GPS_HZ
    L = np.linalg.cholesky(R_GPS)
    noise = rng.standard_normal((n, 3)) @ L.T
    err, sig = [], []
    for e0 in init_deg:
        yaw, P = math.radians(e0), math.radians(sigma0_deg) ** 2
        e_k, s_k = [], []
        for k in range(n):
            p_V = np.array([VX, VY, 0.0]) * t[k]
            z = p_V + noise[k]  # R_true = I
            h = rot_z(yaw) @ p_V
            H = (skew(np.array([0.0, 0.0, 1.0])) @ h).reshape(3, 1)
            S = H * P @ H.T + R_GPS
            K = P * H.T @ np.linalg.inv(S)
            yaw = wrap(yaw + float((K @ (z - h)).item()))
            IKH = 1.0 - float((K @ H).item())
            P = IKH * P * IKH + float((K @ R_GPS @ K.T).item())
            e_k.append(math.degrees(wrap(yaw)))
            s_k.append(math.degrees(math.sqrt(P)))
        err.append(e_k)
        sig.append(s_k)
    return {"t": t, "init_deg": init_deg, "error_deg": np.array(err), "sigma_deg": np.array(sig)}


def kf_3dof(t_end: float, rng: np.random.Generator, inits: dict[str, np.ndarray],
            sigma0_deg: float, at_truth: bool) -> dict[str, Any]:
    """Filter on the rotation vector (left perturbation R = Exp(δ) R̂), truth R = I."""
    n = int(t_end * GPS_HZ)
    t = np.arange(1, n + 1) / GPS_HZ
    L = np.linalg.cholesky(R_GPS)
    noise = rng.standard_normal((n, 3)) @ L.T
    out: dict[str, Any] = {"t": t, "runs": {}}
    for name, e0 in inits.items():
        R_hat = so3_exp(-e0)  # error δθ = Log(R_true R̂ᵀ) = e0 at the start
        P = np.eye(3) * math.radians(sigma0_deg) ** 2
        errs, sigs, along = [], [], []
        for k in range(n):
            p_V = np.array([VX, VY, 0.0]) * t[k]
            z = p_V + noise[k]
            h = R_hat @ p_V
            H = -skew(p_V if at_truth else h)
            S = H @ P @ H.T + R_GPS
            K = P @ H.T @ np.linalg.inv(S)
            d = K @ (z - h)
            R_hat = so3_exp(d) @ R_hat
            IKH = np.eye(3) - K @ H
            P = IKH @ P @ IKH.T + K @ R_GPS @ K.T
            P = 0.5 * (P + P.T)
            errs.append(np.degrees(so3_log(R_hat.T)))  # Log(R_true R̂ᵀ) with R_true = I
            sigs.append(np.degrees(np.sqrt(np.diag(P))))
            along.append(math.degrees(math.sqrt(max(N_TRAVEL @ P @ N_TRAVEL, 0.0))))
        out["runs"][name] = {"init_deg": np.degrees(e0), "error_deg": np.array(errs),
                             "sigma_deg": np.array(sigs), "sigma_along_travel_deg":
                             np.array(along)}
    return out


def plot(path: Path, ric: dict[str, Any], one: dict[str, Any], ekf: dict[str, Any],
         ideal: dict[str, Any], p0: float) -> None:
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    fig = Figure(figsize=(16, 8.5), layout="constrained")
    FigureCanvasAgg(fig)
    gs = fig.add_gridspec(2, 3)
    # (a) Riccati flow
    ax = fig.add_subplot(gs[:, 0])
    t, P = ric["t"], ric["P"]
    for i, (lab, c) in enumerate((("P11 (about x)", "tab:blue"), ("P22 (about y)", "tab:orange"),
                                  ("P33 (about z: yaw)", "tab:green"))):
        ax.plot(t[1:], P[1:, i, i] / p0, color=c, lw=1.5, label=lab)
        ax.plot(t[1:], ric["P_closed"][1:, i, i] / p0, color="k", lw=0.6, ls=":")
    ax.plot(t[1:], ric["along_travel"][1:] / p0, color="tab:red", lw=2.0, ls="--",
            label="nᵀPn, n = (3, 4, 0)/5 (unobservable)")
    ax.set_yscale("log")
    ax.set_ylim(1e-6, 3)
    ax.set_xlabel("t [s]")
    ax.set_ylabel("variance / P(0)")
    ax.set_title("Riccati flow Ṗ = -P HᵀH P, eqs. 36-37\n(RK4; closed form dotted)")
    ax.grid(True, lw=0.3, which="both")
    ax.legend(fontsize="small", loc="lower left")
    # (b) 1-DoF
    ax1, ax2 = fig.add_subplot(gs[0, 1]), fig.add_subplot(gs[1, 1])
    for e, s, e0 in zip(one["error_deg"], one["sigma_deg"], one["init_deg"], strict=True):
        ax1.plot(one["t"], e, lw=1.0, label=f"{e0:+.0f}°")
        ax2.plot(one["t"], s, lw=1.0)
    ax1.set_title("1-DoF (yaw) EKF: yaw error (Fig. 7a top)")
    ax1.set_ylabel("yaw error [deg]")
    ax1.grid(True, lw=0.3)
    ax1.legend(fontsize="x-small", ncol=4)
    ax2.set_yscale("log")
    ax2.set_title("1-DoF: 1σ of yaw (Fig. 7a bottom)")
    ax2.set_ylabel("1σ [deg]")
    ax2.set_xlabel("t [s]")
    ax2.grid(True, lw=0.3, which="both")
    # (c) 3-DoF
    ax3, ax4 = fig.add_subplot(gs[0, 2]), fig.add_subplot(gs[1, 2])
    colors = {"x": "tab:blue", "y": "tab:orange", "z": "tab:green"}
    run = ekf["runs"]["about x (20°)"]
    for i, c in enumerate("xyz"):
        ax3.plot(ekf["t"], run["error_deg"][:, i], color=colors[c], lw=1.2,
                 label=f"δθ_{c}, EKF")
        ax3.plot(ideal["t"], ideal["runs"]["about x (20°)"]["error_deg"][:, i],
                 color=colors[c], lw=0.8, ls="--")
        ax4.plot(ekf["t"], run["sigma_deg"][:, i], color=colors[c], lw=1.2,
                 label=f"σ_{c}, EKF")
        ax4.plot(ideal["t"], ideal["runs"]["about x (20°)"]["sigma_deg"][:, i],
                 color=colors[c], lw=0.8, ls="--")
    ax4.plot(ekf["t"], run["sigma_along_travel_deg"], color="tab:red", lw=1.6,
             label="σ along n, EKF")
    ax4.plot(ideal["t"], ideal["runs"]["about x (20°)"]["sigma_along_travel_deg"],
             color="tab:red", lw=1.0, ls="--", label="σ along n, Jacobians at truth")
    ax3.set_title("3-DoF: rotation error, 20° about x (Fig. 7b top)\n"
                  "solid: EKF; dashed: Jacobians at the truth")
    ax3.set_ylabel("error [deg]")
    ax3.grid(True, lw=0.3)
    ax3.legend(fontsize="x-small")
    ax4.set_yscale("log")
    ax4.set_title("3-DoF: 1σ per component (Fig. 7b bottom)")
    ax4.set_ylabel("1σ [deg]")
    ax4.set_xlabel("t [s]")
    ax4.grid(True, lw=0.3, which="both")
    ax4.legend(fontsize="x-small")
    fig.suptitle("Appendix example (v_x = 3, v_y = 4 m/s, straight line). The variance that "
                 "vanishes is P33 (rotation about z: observable).\nThe unobservable rotation "
                 "about the line of travel keeps its prior in the linear KF; the EKF shrinks "
                 "it spuriously.")
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110)


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n", 1)[0])
    ap.add_argument("--t-end", type=float, default=60.0, help="duration, s (default 60)")
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--out", type=Path, default=Path(__file__).resolve().parent / "results")
    args = ap.parse_args()

    p0 = 1.0
    ric = riccati(min(args.t_end, 20.0), p0)
    P_end = ric["P"][-1]
    rng = np.random.default_rng(args.seed)
    sigma0 = 180.0 / math.sqrt(3.0)  # the MSCKF's init_perturbed_sigma_deg
    one = kf_1dof(args.t_end, rng, [-170.0, -120.0, -70.0, -20.0, 20.0, 70.0, 120.0, 170.0],
                  sigma0)
    twenty = math.radians(20.0)
    axis = rng.standard_normal(3)
    inits = {"about x (20°)": np.array([twenty, 0.0, 0.0]),
             "about y (20°)": np.array([0.0, twenty, 0.0]),
             "about z (20°)": np.array([0.0, 0.0, twenty]),
             "random axis (20°)": twenty * axis / np.linalg.norm(axis)}
    s3 = math.degrees(0.5)  # a 0.5 rad prior, as the covariance study of docs/observability.md
    ekf = kf_3dof(args.t_end, np.random.default_rng(args.seed + 1), inits, s3, at_truth=False)
    ideal = kf_3dof(args.t_end, np.random.default_rng(args.seed + 1), inits, s3, at_truth=True)

    def final(run: dict[str, Any]) -> dict[str, Any]:
        e0 = np.radians(run["init_deg"])
        return {"init_error_deg": run["init_deg"].tolist(),
                "init_error_along_travel_deg": math.degrees(float(N_TRAVEL @ e0)),
                "final_error_deg": run["error_deg"][-1].tolist(),
                "final_error_along_travel_deg": float(N_TRAVEL @ run["error_deg"][-1]),
                "final_sigma_deg": run["sigma_deg"][-1].tolist(),
                "final_sigma_along_travel_deg": float(run["sigma_along_travel_deg"][-1])}

    vanish = [i for i in range(3) if P_end[i, i] < 1e-3 * p0]
    names = ["x", "y", "z"]
    result: dict[str, Any] = {
        "what": "paper Appendix eqs. 34-37 and Fig. 7: Riccati flow of the 3-DoF θ_E_V "
                "covariance on a straight line (vx=3, vy=4) and 1-DoF / 3-DoF Kalman filters",
        PROVENANCE_KEY: provenance({"args": vars(args)}),
        "riccati": {
            "p0": p0, "t_end_s": float(ric["t"][-1]),
            "final_variance_over_p0": {"P11": float(P_end[0, 0]), "P22": float(P_end[1, 1]),
                                       "P33": float(P_end[2, 2])},
            "final_variance_along_travel_over_p0": float(ric["along_travel"][-1]),
            "final_eigenvalues_over_p0": ric["eig"][-1].tolist(),
            "limits_t_to_inf_over_p0": {"P11": N_TRAVEL[0] ** 2, "P22": N_TRAVEL[1] ** 2,
                                        "P33": 0.0, "along_travel": 1.0},
            "rk4_vs_closed_form_max_abs": ric["rk4_vs_closed_max_abs"],
            "vanishing_components": [names[i] for i in vanish],
        },
        "kf_1dof_yaw": {
            "gps_hz": GPS_HZ, "R_m2": np.diag(R_GPS).tolist(), "sigma0_deg": sigma0,
            "t_end_s": args.t_end,
            "init_error_deg": one["init_deg"],
            "final_error_deg": one["error_deg"][:, -1].tolist(),
            "final_sigma_deg": one["sigma_deg"][:, -1].tolist(),
        },
        "kf_3dof": {"sigma0_deg": s3,
                    "ekf_jacobians_at_estimate": {k: final(v) for k, v in ekf["runs"].items()},
                    "kf_jacobians_at_truth": {k: final(v) for k, v in ideal["runs"].items()}},
    }
    ideal_along = [v["final_sigma_along_travel_deg"]
                   for v in result["kf_3dof"]["kf_jacobians_at_truth"].values()]
    ekf_along = [v["final_sigma_along_travel_deg"]
                 for v in result["kf_3dof"]["ekf_jacobians_at_estimate"].values()]
    conclusion = (
        f"Riccati flow (eq. 37, P(0) = I): after {ric['t'][-1]:.0f} s P33 = {P_end[2, 2]:.2e} "
        f"(-> 0), P11 = {P_end[0, 0]:.3f} (-> {N_TRAVEL[0] ** 2:.2f}), P22 = {P_end[1, 1]:.3f} "
        f"(-> {N_TRAVEL[1] ** 2:.2f}); the variance along n = (0.6, 0.8, 0), the rotation "
        f"about the line of travel, stays {ric['along_travel'][-1]:.6f} = P(0). "
        "The variance that goes to zero is P33, the rotation about z (yaw), which is "
        "OBSERVABLE on this line (z is orthogonal to the null vector n of HᵀH). The "
        "unobservable state (the component along n) keeps its prior exactly, as "
        "docs/observability.md (item 5) states: the paper's argument that positive "
        "diagonal entries of HᵀH make the variance of an unobservable state vanish does "
        "not hold for a linear KF. "
        f"3-DoF filters on the same line: with Jacobians at the truth σ along n stays "
        f"{min(ideal_along):.1f}-{max(ideal_along):.1f}° (the prior {s3:.1f}°); the EKF "
        f"(Jacobians at the estimate) ends at {min(ekf_along):.2f}-{max(ekf_along):.2f}°"
        + (" — it gains spurious information along the unobservable direction "
           "(EKF inconsistency), which is how an unobservable variance can shrink in a "
           "real filter." if min(ekf_along) < 0.5 * s3 else
           " — no spurious shrinking in this example either.")
        + " 1-DoF yaw (observable): final |errors| "
        f"{max(abs(x) for x in result['kf_1dof_yaw']['final_error_deg']):.2f}° or less "
        f"from -170..170° starts, σ {max(result['kf_1dof_yaw']['final_sigma_deg']):.3f}°.")
    result["conclusion"] = conclusion
    args.out.mkdir(parents=True, exist_ok=True)
    png = args.out / "appendix_riccati.png"
    plot(png, ric, one, ekf, ideal, p0)
    (args.out / "appendix_riccati.json").write_text(json.dumps(result, indent=2) + "\n",
                                                    encoding="utf-8")
    print(conclusion)
    print(f"wrote {png} and {args.out / 'appendix_riccati.json'}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
