"""Pure measurement and motion models of the MSCKF with analytic Jacobians.

Conventions (docs/conventions.md): right perturbations for rotations, ``R = R̂ Exp(δθ)``;
the pose error is ``(δθ, δp)`` with ``p = p̂ + δp`` (δp in the parent frame); a wheel delta
perturbs as ``T_O0_O1 = T̂ Exp(ξ)``, ``ξ = (δθ, δρ)`` (gpsvwo.frontend.events). Residuals are
``r = z - h(x̂)`` and Jacobians are ``H_r_D_x = ∂r/∂δx`` (so ``-∂h/∂δx``). Every Jacobian is
checked against :func:`gpsvwo.testing.numerical_jacobian` in ``tests/test_msckf.py``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from gpsvwo.geometry import skew

F64 = NDArray[np.float64]

__all__ = [
    "GpsResidual",
    "camera_residuals",
    "extrinsic_second_order_cov",
    "fej_transition",
    "gauss_markov_transition",
    "gps_residual",
    "inverse_depth_residuals",
    "propagate_pose",
    "skew_batch",
]


skew_batch = skew  # (..., 3) -> (..., 3, 3): gpsvwo.geometry.skew takes batches


# --------------------------------------------------------------------------- propagation
def propagate_pose(
    R_V_O0: F64, p_V_O0: F64, R_O0_O1: F64, p_O0_O1: F64
) -> tuple[F64, F64, F64, F64]:
    """Wheel-odometry propagation of the pose by a preintegrated delta (eqs. 4-5, discrete).

    ``R_V_O1 = R_V_O0 ΔR``, ``p_V_O1 = p_V_O0 + R_V_O0 Δp``. Error propagation
    ``δx1 = Φ δx0 + G ξ`` with ``x = (δθ, δp)`` and the delta's ``ξ = (δθ_Δ, δρ_Δ)``::

        Φ = [[ΔRᵀ, 0], [-R_V_O0 [Δp]×, I]],   G = [[I, 0], [0, R_V_O1]].

    Args:
        R_V_O0: (3, 3) attitude at t0.
        p_V_O0: (3,) position at t0, m.
        R_O0_O1: (3, 3) rotation of the delta.
        p_O0_O1: (3,) translation of the delta, m.

    Returns:
        ``(R_V_O1, p_V_O1, Phi (6, 6), G (6, 6))``.
    """
    R1 = R_V_O0 @ R_O0_O1
    p1 = p_V_O0 + R_V_O0 @ p_O0_O1
    Phi = np.eye(6)
    Phi[:3, :3] = R_O0_O1.T
    Phi[3:, :3] = -R_V_O0 @ skew(p_O0_O1)
    G = np.eye(6)
    G[3:, 3:] = R1
    return R1, p1, Phi, G


def fej_transition(R0: F64, p0: F64, R1: F64, p1: F64) -> F64:
    """First-estimate transition (Huang et al.; Li & Mourikis 2013) of the pose error.

    ``Φ = [[R1ᵀ R0, 0], [-[p1 - p0]× R0, I]]`` with the FIRST estimates (the predicted
    poses) at t0 and t1. It equals :func:`propagate_pose`'s Φ when ``R1 = R0 ΔR``,
    ``p1 = p0 + R0 Δp``, and maps the unobservable VWO directions (global translation
    ``δp = t``; global rotation ``δθ = Rᵀφ``, ``δp = -[p]×φ``) at t0 onto those at t1, so
    the filter gains no spurious information along them.

    Args:
        R0, p0: (3, 3), (3,) first estimate at t0.
        R1, p1: (3, 3), (3,) first estimate at t1.

    Returns:
        (6, 6) ``Φ``.
    """
    Phi = np.eye(6)
    Phi[:3, :3] = R1.T @ R0
    Phi[3:, :3] = -skew(p1 - p0) @ R0
    return Phi


# --------------------------------------------------------------------------- GPS
@dataclass(frozen=True, eq=False)
class GpsResidual:
    """Residual of a GPS fix and its Jacobians (eqs. 6, 11-13).

    Attributes:
        r: (3,) ``z_E - h``, m.
        p_V_G: (3,) predicted antenna position in V, m.
        H_r_D_pose: (3, 6) w.r.t. the base pose ``(δθ, δp)`` (a clone or the current pose).
        H_r_D_ext: (3, d) w.r.t. the extrinsic error state (d = 1 or 3).
        H_r_D_delta: (3, 6) w.r.t. the wheel delta's ``ξ = (δθ_Δ, δρ_Δ)``.
        H_r_D_bias: (3, 3) w.r.t. the GPS bias ``δb`` (``-I``; used when it is a state).
    """

    r: F64
    p_V_G: F64
    H_r_D_pose: F64
    H_r_D_ext: F64
    H_r_D_delta: F64
    H_r_D_bias: F64


def gauss_markov_transition(dt_s: float, sigma_m: F64, tau_s: float) -> tuple[F64, F64]:
    """Exact discretization of a first-order Gauss-Markov process over ``dt_s``.

    ``ḃ = -b / τ + w`` with the stationary covariance ``Σ = diag(σ²)`` gives
    ``b(t + Δt) = φ b(t) + q``, ``φ = exp(-Δt / τ)``, ``q ~ N(0, (1 - φ²) Σ)`` (exact for any
    ``Δt``; the stationary covariance is preserved).

    Args:
        dt_s: time step, s (``<= 0``: identity, no noise).
        sigma_m: (3,) stationary 1-sigma per axis, m.
        tau_s: correlation time, s (> 0).

    Returns:
        ``Phi`` (3, 3) and ``Q`` (3, 3).
    """
    s = np.asarray(sigma_m, dtype=np.float64)
    if dt_s <= 0.0:
        return np.eye(3), np.zeros((3, 3))
    phi = float(np.exp(-dt_s / tau_s))
    return phi * np.eye(3), np.diag((1.0 - phi * phi) * s * s)


def gps_residual(
    z_E: F64,
    R_V_Ok: F64,
    p_V_Ok: F64,
    R_Ok_Og: F64,
    p_Ok_Og: F64,
    p_O_G: F64,
    R_E_V: F64,
    p_E_V: F64,
    A_ext: F64,
    b_E_G: F64 | None = None,
) -> GpsResidual:
    """GPS antenna position at the fix's stamp, placed by the wheel delta from keyframe k.

    ``h = p_E_V + R_E_V (p_V_Ok + R_V_Ok (Δp + ΔR p_O_G)) + b_E_G`` — eq. (6) (plus the
    optional GPS bias ``b_E_G``, a Gauss-Markov state: ``z = h(x) + b + n``) with the pose at the
    fix's own stamp written as the keyframe pose composed with the front-end's delta (the
    paper's footnote 1 places the fix in time; we use the delta instead of interpolation).
    Jacobians of ``h`` (``H_r = -∂h``):

    * ``∂h/∂δθ_k = -R_E_V R_V_Ok [Δp + ΔR p_O_G]×``, ``∂h/∂δp_k = R_E_V``
      (eq. 11, with the delta folded in);
    * ``∂h/∂δe = -R_E_V [p_V_G]× A``, ``A`` from :meth:`ExtrinsicState.axes`: for 3-DoF
      (A = I) this is eq. (12) ``[R_E_V p_V_G]× R_E_V``-equivalent, for the 1-DoF yaw
      ``Rz'(α) Ry(β) Rx(γ) p_V_G`` (eq. 13);
    * ``∂h/∂δθ_Δ = -R_E_V R_V_Ok ΔR [p_O_G]×``, ``∂h/∂δρ_Δ = R_E_V R_V_Ok ΔR``;
    * ``∂h/∂δb = I``.

    Args:
        z_E: (3,) the fix in E, m.
        R_V_Ok: (3, 3) attitude of the base pose (keyframe k).
        p_V_Ok: (3,) position of the base pose, m.
        R_Ok_Og: (3, 3) wheel delta from keyframe k to the fix's stamp.
        p_Ok_Og: (3,) its translation, m.
        p_O_G: (3,) antenna lever arm in O, m.
        R_E_V: (3, 3) extrinsic rotation.
        p_E_V: (3,) extrinsic translation, m.
        A_ext: (3, d) extrinsic perturbation axes.
        b_E_G: (3,) GPS bias in E, m (None: no bias).

    Returns:
        the :class:`GpsResidual`.
    """
    v = p_Ok_Og + R_Ok_Og @ p_O_G  # antenna in O_k
    p_V_G = p_V_Ok + R_V_Ok @ v
    h = p_E_V + R_E_V @ p_V_G
    if b_E_G is not None:
        h = h + np.asarray(b_E_G, dtype=np.float64)
    R_E_Ok = R_E_V @ R_V_Ok
    R_E_Og = R_E_Ok @ R_Ok_Og
    H_pose = np.empty((3, 6))
    H_pose[:, :3] = R_E_Ok @ skew(v)  # -(∂h/∂δθ)
    H_pose[:, 3:] = -R_E_V
    H_ext = R_E_V @ skew(p_V_G) @ A_ext
    H_delta = np.empty((3, 6))
    H_delta[:, :3] = R_E_Og @ skew(p_O_G)
    H_delta[:, 3:] = -R_E_Og
    return GpsResidual(z_E - h, p_V_G, H_pose, H_ext, H_delta, -np.eye(3))


def extrinsic_second_order_cov(R_E_V: F64, p_V_G: F64, A_ext: F64, P_ext: F64) -> F64:
    """Second-order term of the GPS model in the extrinsic error (Gaussian second-order filter).

    ``h(δ) = R_E_V Exp(u) p_V_G`` with ``u = A δ``, ``δ ~ N(0, P_ext)``; its second-order
    part ``s = ½ R_E_V [u]×² p_V_G`` has components ``s_k = ½ uᵀ M_k u`` with
    ``M_k = sym(r_k p_V_Gᵀ) - (r_k · p_V_G) I`` (``r_k`` row k of R_E_V, ``M_k`` the Hessian
    of ``h_k``). For Gaussian ``u`` with covariance ``C = A P_ext Aᵀ``:
    ``Cov(s)_kl = ½ tr(M_k C M_l C)``. Added to the GPS noise it keeps the filter from
    growing overconfident while the extrinsic is far from converged (a 1-DoF yaw with
    σ = 90° at 10 m from V's origin adds ~ (10 m · σ²)²/2).

    Args:
        R_E_V: (3, 3) extrinsic rotation.
        p_V_G: (3,) antenna position in V, m.
        A_ext: (3, d) perturbation axes.
        P_ext: (d, d) extrinsic error covariance.

    Returns:
        (3, 3) covariance, m².
    """
    C = A_ext @ P_ext @ A_ext.T
    M = []
    for k in range(3):
        rp = np.outer(R_E_V[k], p_V_G)
        M.append(0.5 * (rp + rp.T) - float(R_E_V[k] @ p_V_G) * np.eye(3))
    MC = [m @ C for m in M]
    out = np.empty((3, 3))
    for k in range(3):
        for l in range(k, 3):
            out[k, l] = out[l, k] = 0.5 * float(np.trace(MC[k] @ MC[l]))
    return out


# --------------------------------------------------------------------------- camera
def _projection_jacobian(h: F64, iz: F64) -> F64:
    """(..., 2, 3) Jacobian of the projection ``h = (x/z, y/z)`` w.r.t. ``(x, y, z)``, from
    ``h`` (..., 2) and ``1/z`` (...,)."""
    Jz = np.zeros(iz.shape + (2, 3))
    Jz[..., 0, 0] = iz
    Jz[..., 1, 1] = iz
    Jz[..., 0, 2] = -h[..., 0] * iz
    Jz[..., 1, 2] = -h[..., 1] * iz
    return Jz


def camera_residuals(
    xn: F64, R_V_O: F64, p_V_O: F64, R_O_C: F64, p_O_C: F64, p_V_f: F64
) -> tuple[F64, F64, F64, F64]:
    """Normalized-coordinate residuals of a feature seen from clones (batched).

    ``p_C = R_C_O (R_V_Oᵀ (p_V_f - p_V_O) - p_O_C)`` with ``R_C_O = R_O_Cᵀ``;
    ``h = (X/Z, Y/Z)``. With ``q = R_V_Oᵀ (p_V_f - p_V_O)`` and ``J_z = ∂h/∂p_C``:
    ``∂h/∂δθ = J_z R_C_O [q]×``, ``∂h/∂δp = -J_z R_C_O R_V_Oᵀ``,
    ``∂h/∂p_V_f = J_z R_C_O R_V_Oᵀ``.

    Args:
        xn: (..., 2) observed undistorted normalized coordinates.
        R_V_O: (..., 3, 3) clone attitudes.
        p_V_O: (..., 3) clone positions, m.
        R_O_C: (3, 3) camera-to-odometer rotation.
        p_O_C: (3,) camera position in O, m.
        p_V_f: (..., 3) feature position in V (broadcast), m.

    Returns:
        ``r`` (..., 2), ``H_r_D_pose`` (..., 2, 6), ``H_r_D_pf`` (..., 2, 3), depth ``Z``
        (...,) in each camera, m.
    """
    R_C_O = R_O_C.T
    d = p_V_f - p_V_O
    q = np.einsum("...ji,...j->...i", R_V_O, d)
    p_C = (q - p_O_C) @ R_C_O.T
    Z = p_C[..., 2]
    iz = 1.0 / Z
    h = p_C[..., :2] * iz[..., None]
    Jz = _projection_jacobian(h, iz)
    JzR = Jz @ R_C_O  # (..., 2, 3)
    H_pf = -np.einsum("...ij,...kj->...ik", JzR, R_V_O)  # -(J_z R_C_O R_V_Oᵀ)
    H_pose = np.empty(p_C.shape[:-1] + (2, 6))
    H_pose[..., :3] = -(JzR @ skew_batch(q))
    H_pose[..., 3:] = -H_pf
    return xn - h, H_pose, H_pf, Z


def inverse_depth_residuals(xn: F64, R_Ci_A: F64, p_Ci_A: F64, abr: F64) -> tuple[F64, F64, F64]:
    """Triangulation residuals of an anchored inverse-depth feature (batched).

    ``abr = (α, β, ρ) = (x/z, y/z, 1/z)`` of the feature in the anchor camera A; in camera
    ``Ci``: ``g = R_Ci_A (α, β, 1) + ρ p_Ci_A`` (= ρ p_Ci_f), ``h = (g_x/g_z, g_y/g_z)``,
    ``∂g/∂abr = [R_Ci_A e_1, R_Ci_A e_2, p_Ci_A]``.

    Args:
        xn: (..., 2) observed normalized coordinates.
        R_Ci_A: (..., 3, 3) anchor-to-camera rotations.
        p_Ci_A: (..., 3) anchor origin in each camera, m.
        abr: (..., 3) inverse-depth parameters (broadcast).

    Returns:
        ``r`` (..., 2), ``H_r_D_abr`` (..., 2, 3), depth in each camera (...,), m.
    """
    b = np.concatenate([abr[..., :2], np.ones(abr.shape[:-1] + (1,))], axis=-1)
    rho = abr[..., 2]
    g = np.einsum("...ij,...j->...i", R_Ci_A, b) + rho[..., None] * p_Ci_A
    ig = 1.0 / g[..., 2]
    h = g[..., :2] * ig[..., None]
    Jz = _projection_jacobian(h, ig)
    Dg = np.concatenate([R_Ci_A[..., :, :2], p_Ci_A[..., :, None]], axis=-1)
    with np.errstate(divide="ignore", invalid="ignore"):
        depth = g[..., 2] / rho
    return xn - h, -(Jz @ Dg), depth
