"""Empirical observability: rank of stacked H·Φ (or an information matrix) over a window.

Two uses:

- :func:`analyze_information` takes any stacked linearized system ``[H_0; H_1 Φ(1,0); ...]``
  or information matrix with its block names, so an estimator (the MSCKF's window, the
  smoother's Hessian) can be checked; :class:`ObservabilityAccumulator` builds the stack from
  the propagation and measurement Jacobians as a filter produces them.
- :func:`simulate_linearized` / :func:`numeric_analysis`: a self-contained numeric linearized
  GPS-VWO system (wheel propagation Jacobians Φ, the GPS Jacobian of eq. 11 with H_θ of eqs.
  12-13, camera Jacobians for a few features) over a drive with turns, a straight line or
  standing still. It imports nothing from ``backends/``.

Error state (tangent, docs/conventions.md): ``δθ_V_O`` (right perturbation, 3), ``δp_V_O``
(3), ``δp_f`` (3 per feature), the extrinsic (1 angle, or a 3-vector right perturbation of
``R_E_V``), ``δp_E_V`` (3, unless known).

The sign of H_θ for 3-DoF differs from the paper's eq. 12 only by the perturbation
convention: with ``R_E_V = R̂ Exp(δθ)``, ``∂(R_E_V p_V_G)/∂δθ = -R̂ [p_V_G]×``.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field, replace
from typing import TypedDict, Unpack

import numpy as np

from gpsvwo.errors import ConfigError
from gpsvwo.geometry import FloatArray, d_rot_from_ypr, skew, so3_exp
from gpsvwo.observability.core import MatrixKind, analyze_matrix
from gpsvwo.observability.model import (
    Case,
    Motion,
    Parameterization,
    StateKind,
    SystemParams,
    SystemState,
    active_axis_E,
    body_twist,
    evaluation_state,
    random_params,
)
from gpsvwo.observability.naming import Block, BlockKind, TangentLayout
from gpsvwo.observability.report import ObservabilityReport

__all__ = [
    "analyze_information",
    "ObservabilityAccumulator",
    "LinearizedWindow",
    "WindowOptions",
    "simulate_linearized",
    "numeric_analysis",
    "tangent_layout",
    "gps_jacobian",
    "camera_jacobian",
    "propagation_jacobian",
    "appendix_riccati",
    "CovarianceStudy",
    "covariance_study",
]


# --------------------------------------------------------------------------- generic entry
def analyze_information(
    H_or_info: np.ndarray,
    block_names: Sequence[tuple[str, int]],
    tol: float = 1e-8,
    *,
    kind: MatrixKind = "auto",
    layout: TangentLayout | None = None,
    parameterization: str = "unknown",
    lever_arm: bool = False,
    motion: str = "unknown",
    anchored: bool = False,
) -> ObservabilityReport:
    """Rank, singular values and named nullspace of a stacked H·Φ or an information matrix.

    Feed it the MSCKF's stacked ``[H_k Φ(k, k0)]`` over a window, or a smoother's information
    (Hessian) matrix. Without ``layout`` the nullspace is named by blocks only (a block that is
    unobservable on its own, or the share of each block in a joint direction); with a
    :class:`~gpsvwo.observability.naming.TangentLayout` carrying the linearization point it is
    named by gauge generators (translation of V, global yaw of V with the extrinsic yaw, ...).

    Args:
        H_or_info: (m, n) stacked Jacobian or (n, n) information matrix.
        block_names: ``(name, dim)`` per state block, in column order; dims add up to n.
        tol: relative singular-value tolerance (on square roots of eigenvalues for an
            information matrix).
        kind: ``jacobian``, ``information`` or ``auto`` (square, symmetric and PSD means
            information).
        layout: optional semantic layout of the same columns.
        parameterization, lever_arm, motion, anchored: labels copied to the report.

    Returns:
        The :class:`~gpsvwo.observability.report.ObservabilityReport` (method ``matrix``).
    """
    return analyze_matrix(np.asarray(H_or_info, dtype=np.float64), block_names, tol, kind=kind,
                          layout=layout, parameterization=parameterization,
                          lever_arm=lever_arm, motion=motion, anchored=anchored,
                          method="matrix")


class ObservabilityAccumulator:
    """Build ``O = [H_0; H_1 Φ(1,0); H_2 Φ(2,0); ...]`` as a filter runs.

    Call :meth:`propagate` with each state-transition Jacobian Φ (n, n) and :meth:`measure`
    with each measurement Jacobian H (m, n) at the current time; :meth:`matrix` returns the
    stack. The state dimension must stay fixed over the window (for an MSCKF, use the
    augmented state of the whole window and identity blocks for the clones).
    """

    def __init__(self, dim: int) -> None:
        """Start a window with state dimension ``dim`` and ``Φ(0, 0) = I``."""
        if dim <= 0:
            raise ConfigError(f"dim must be positive, got {dim}")
        self.dim = dim
        self._Phi = np.eye(dim)
        self._rows: list[FloatArray] = []

    def propagate(self, Phi: np.ndarray) -> None:
        """Advance the window by one transition: ``Φ(k+1, 0) = Φ_k Φ(k, 0)``."""
        P = np.asarray(Phi, dtype=np.float64)
        if P.shape != (self.dim, self.dim):
            raise ConfigError(f"Phi must have shape ({self.dim}, {self.dim}), got {P.shape}")
        self._Phi = P @ self._Phi

    def measure(self, H: np.ndarray) -> None:
        """Add the rows ``H Φ(k, 0)`` of a measurement Jacobian H (m, n) at the current time."""
        A = np.atleast_2d(np.asarray(H, dtype=np.float64))
        if A.shape[1] != self.dim:
            raise ConfigError(f"H must have {self.dim} columns, got {A.shape}")
        self._rows.append(A @ self._Phi)

    def matrix(self) -> FloatArray:
        """The stacked (Σm, n) observability matrix of the window so far."""
        if not self._rows:
            return np.zeros((0, self.dim))
        return np.vstack(self._rows)


# --------------------------------------------------------------------------- Jacobians
def tangent_layout(case: Case, state: SystemState, params: SystemParams) -> TangentLayout:
    """The tangent layout of the GPS-VWO state at ``state`` for ``case``.

    Blocks: ``theta_V_O`` (3), ``p_V_O`` (3), ``p_f`` (3; ``p_f1``, ``p_f2``, ... for several
    features), ``yaw_E_V``/``pitch_E_V``/``roll_E_V`` (1) or ``theta_E_V`` (3), ``p_E_V`` (3)
    unless ``case.estimate_translation`` is False.
    """
    F = state.n_features
    blocks = [Block("theta_V_O", BlockKind.ROTATION, 3, state.R_V_O, pose=0),
              Block("p_V_O", BlockKind.POSITION, 3, state.p_V_O, pose=0)]
    for i in range(F):
        blocks.append(Block("p_f" if F == 1 else f"p_f{i + 1}", BlockKind.POINT, 3,
                            state.p_V_f[i]))
    par = case.parameterization
    if par is Parameterization.THREE_DOF:
        blocks.append(Block("theta_E_V", BlockKind.EXT_ROTATION, 3))
    else:
        blocks.append(Block(f"{par.value}_E_V", BlockKind.EXT_ANGLE, 1))
    if case.estimate_translation:
        blocks.append(Block("p_E_V", BlockKind.EXT_TRANSLATION, 3))
    return TangentLayout(blocks=tuple(blocks), parameterization=par, R_E_V=state.R_E_V,
                         ypr_E_V=np.asarray(state.ypr_E_V), p_O_G=params.p_O_G,
                         p_O_C=params.p_O_C)


def _ext_dim(case: Case) -> int:
    return case.parameterization.dof


def _n_state(case: Case, n_features: int) -> int:
    return 6 + 3 * n_features + _ext_dim(case) + (3 if case.estimate_translation else 0)


def gps_jacobian(case: Case, R_V_O: FloatArray, p_V_O: FloatArray, state: SystemState,
                 params: SystemParams) -> FloatArray:
    """GPS Jacobian (eq. 11) of ``p_E_G = p_E_V + R_E_V (p_V_O + R_V_O p_O_G)`` (eq. 6).

    Columns in the order of :func:`tangent_layout`. ``H_θ`` is eq. 13 for a 1-DoF
    extrinsic (the derivative of eq. 7 by the active angle) and ``-R_E_V [p_V_G]×`` for
    3-DoF (eq. 12 in the right-perturbation convention).

    Returns:
        (3, n) Jacobian.
    """
    F = state.n_features
    n = _n_state(case, F)
    H = np.zeros((3, n))
    R_E_V = state.R_E_V
    p_V_G = p_V_O + R_V_O @ params.p_O_G
    H[:, 0:3] = -R_E_V @ R_V_O @ skew(params.p_O_G)
    H[:, 3:6] = R_E_V
    j = 6 + 3 * F
    par = case.parameterization
    if par is Parameterization.THREE_DOF:
        H[:, j:j + 3] = -R_E_V @ skew(p_V_G)
    else:
        dR = d_rot_from_ypr(*(float(a) for a in state.ypr_E_V))[par.angle_index]
        H[:, j] = dR @ p_V_G
    if case.estimate_translation:
        H[:, j + par.dof:j + par.dof + 3] = np.eye(3)
    return H


def camera_jacobian(case: Case, R_V_O: FloatArray, p_V_O: FloatArray, state: SystemState,
                    params: SystemParams, camera: str = "point") -> FloatArray:
    """Camera Jacobian of every feature.

    ``point`` is eq. 17, ``p_C_f = R_C_O R_V_Oᵀ (p_f - p_V_O) + p_C_O`` (3 rows per feature):
    ``∂/∂δθ = R_C_O [u]×`` with ``u = R_V_Oᵀ (p_f - p_V_O)``, ``∂/∂p_V_O = -R_C_O R_V_Oᵀ``,
    ``∂/∂p_f = R_C_O R_V_Oᵀ``. ``pixel`` is its normalized pinhole projection
    ``(x/z, y/z)`` (2 rows per feature).

    Returns:
        (3F or 2F, n) Jacobian.
    """
    if camera not in ("point", "pixel"):
        raise ConfigError(f"camera must be 'point' or 'pixel', got {camera!r}")
    F = state.n_features
    n = _n_state(case, F)
    rows = []
    for i in range(F):
        u = R_V_O.T @ (state.p_V_f[i] - p_V_O)
        c = params.R_C_O @ u + params.p_C_O
        H = np.zeros((3, n))
        H[:, 0:3] = params.R_C_O @ skew(u)
        H[:, 3:6] = -params.R_C_O @ R_V_O.T
        H[:, 6 + 3 * i:9 + 3 * i] = params.R_C_O @ R_V_O.T
        if camera == "pixel":
            x, y, z = c
            if abs(z) < 1e-6:
                raise ConfigError("a feature lies in the camera's focal plane (z = 0)")
            J = np.array([[1.0 / z, 0.0, -x / z**2], [0.0, 1.0 / z, -y / z**2]])
            H = J @ H
        rows.append(H)
    return np.vstack(rows)


def propagation_jacobian(case: Case, n_features: int, R_V_O: FloatArray, omega: FloatArray,
                         v: FloatArray, dt: float) -> FloatArray:
    """Error-state transition Φ of one wheel-odometry step (eq. 4, Euler discretization).

    ``R' = R Exp(ω dt)``, ``p' = p + R v dt`` give ``δθ' = Exp(-ω dt) δθ`` and
    ``δp' = δp - R [v dt]× δθ``; features and extrinsics are constant.

    Returns:
        (n, n) Φ.
    """
    n = _n_state(case, n_features)
    Phi = np.eye(n)
    Phi[0:3, 0:3] = so3_exp(-np.asarray(omega) * dt)
    Phi[3:6, 0:3] = -R_V_O @ skew(np.asarray(v) * dt)
    return Phi


# --------------------------------------------------------------------------- simulation
@dataclass(frozen=True)
class LinearizedWindow:
    """A simulated window of the linearized GPS-VWO system.

    Attributes:
        O: (m, n) stacked observability matrix ``[H_k Φ(k, 0)]``.
        layout: tangent layout at the first state (the point the nullspace refers to).
        state: the first state; params: the constants.
        poses: (K+1, 4, 4) odometer poses ``T_V_O`` along the window.
        details: how the window was simulated (``window``, ``state``, ``case``), for reports.
    """

    O: FloatArray
    layout: TangentLayout
    state: SystemState
    params: SystemParams
    poses: FloatArray
    details: dict[str, str] = field(default_factory=dict)


class WindowOptions(TypedDict, total=False):
    """The keyword arguments of :func:`simulate_linearized` (its defaults apply)."""

    seed: int
    state: SystemState | None
    params: SystemParams | None
    n_features: int
    camera: str
    steps: int
    dt: float
    state_kind: StateKind | str


def simulate_linearized(
    case: Case,
    *,
    seed: int = 0,
    state: SystemState | None = None,
    params: SystemParams | None = None,
    n_features: int = 3,
    camera: str = "point",
    steps: int = 30,
    dt: float = 0.5,
    state_kind: StateKind | str = StateKind.GENERIC,
) -> LinearizedWindow:
    """Simulate a window of the linearized GPS-VWO system and stack ``H_k Φ(k, 0)``.

    At every step the GPS and every feature are measured (noise-free Jacobians, evaluated on
    the true trajectory). The drive: ``general`` turns with a varying rate and speed (about
    6 m/s, ±0.45 rad/s), ``straight`` is 6 m/s without turning, ``still`` stands. With
    ``case.anchored`` the first pose is measured directly (rows ``[I 0; 0 I]`` on
    ``δθ_V_O, δp_V_O`` at k = 0), the linear counterpart of a prior on the first pose.

    Args:
        case: the analysis case.
        seed: seeds the random state and constants when they are not given.
        state: the first state (default: drawn by
            :func:`~gpsvwo.observability.model.evaluation_state` of ``state_kind``).
        params: the constants (default: :func:`~gpsvwo.observability.model.random_params`).
        n_features: number of features (ignored when ``state`` is given).
        camera: ``point`` (eq. 17) or ``pixel`` (normalized projection).
        steps: number of propagation steps K; dt: step, s.
        state_kind: ``generic``, ``vehicle`` or ``start`` (ignored when ``state`` is given).

    Returns:
        The :class:`LinearizedWindow`.
    """
    if steps < 1 or dt <= 0:
        raise ConfigError(f"need steps >= 1 and dt > 0, got {steps}, {dt}")
    rng = np.random.default_rng(seed)
    if params is None:
        params = random_params(rng, case.lever_arm)
    given_state = state is not None
    if state is None:
        state = evaluation_state(state_kind, rng, params, n_features)
    F = state.n_features
    n = _n_state(case, F)
    acc = ObservabilityAccumulator(n)
    R, p = state.R_V_O.copy(), state.p_V_O.copy()
    poses = []
    if case.anchored:
        H0 = np.zeros((6, n))
        H0[:, :6] = np.eye(6)
        acc.measure(H0)
    for k in range(steps + 1):
        T = np.eye(4)
        T[:3, :3], T[:3, 3] = R, p
        poses.append(T)
        acc.measure(gps_jacobian(case, R, p, state, params))
        acc.measure(camera_jacobian(case, R, p, state, params, camera))
        if k == steps:
            break
        w, v = body_twist(case, k * dt)
        acc.propagate(propagation_jacobian(case, F, R, w, v, dt))
        p = p + R @ v * dt
        R = R @ so3_exp(w * dt)
    layout = tangent_layout(case, state, params)
    if case.motion is Motion.STRAIGHT:
        _, v = body_twist(case, 0.0)
        d = state.R_E_V @ state.R_V_O @ v
        layout = replace(layout, motion_direction_E=d / np.linalg.norm(d))
    if camera == "point":
        layout = replace(layout, p_O_C=None)
    details = {"window": f"{steps} steps of {dt} s, {state.n_features} feature(s), "
                         f"camera {camera}, twist {case.twist.value}",
               "state": "given" if given_state else str(state_kind),
               "case": case.label()}
    return LinearizedWindow(O=acc.matrix(), layout=layout, state=state, params=params,
                            poses=np.array(poses), details=details)


def numeric_analysis(case: Case, *, tol: float = 1e-9,
                     **window: Unpack[WindowOptions]) -> ObservabilityReport:
    """Numeric observability analysis: rank and named nullspace of the simulated stacked H·Φ.

    Args:
        case: the analysis case.
        tol: the relative singular-value tolerance.
        **window: the window, as for :func:`simulate_linearized` (``seed``, ``state``,
            ``params``, ``n_features``, ``camera``, ``steps``, ``dt``, ``state_kind``).

    Returns:
        The report (method ``numeric``), nullspace in tangent coordinates at the first state.
    """
    win = simulate_linearized(case, **window)
    blocks = [(b.name, b.dim) for b in win.layout.blocks]
    return analyze_matrix(win.O, blocks, tol, kind="jacobian", layout=win.layout,
                          parameterization=case.parameterization.value,
                          lever_arm=case.lever_arm, motion=case.motion.value,
                          anchored=case.anchored, method="numeric", details=win.details)


# --------------------------------------------------------------------------- Appendix
def appendix_riccati(vx: float = 3.0, vy: float = 4.0, p0: float = 1.0, t_end: float = 20.0,
                     n_steps: int = 4000) -> tuple[FloatArray, FloatArray, FloatArray]:
    """The Appendix's example (eqs. 34-37): ``Ṗ = -P H_θᵀ H_θ P`` with ``H_θᵀH_θ = M t²``.

    Integrated with RK4 from ``P(0) = p0 I`` (R = I as in the paper) and compared with the
    closed form ``P(t) = (P(0)⁻¹ + M t³/3)⁻¹``, where
    ``M = [[vy², -vx vy, 0], [-vx vy, vx², 0], [0, 0, vx² + vy²]]``. ``M`` is singular: the
    rotation about the direction of travel ``(vx, vy, 0)`` is unobservable.

    Returns:
        ``(t (n_steps+1,), P_rk4 (n_steps+1, 3, 3), P_closed (n_steps+1, 3, 3))``.
    """
    if n_steps < 1 or t_end <= 0 or p0 <= 0:
        raise ConfigError("need n_steps >= 1, t_end > 0 and p0 > 0")
    M = np.array([[vy * vy, -vx * vy, 0.0], [-vx * vy, vx * vx, 0.0],
                  [0.0, 0.0, vx * vx + vy * vy]])

    def rhs(t: float, P: FloatArray) -> FloatArray:
        return np.asarray(-P @ (M * t * t) @ P)

    t = np.linspace(0.0, t_end, n_steps + 1)
    h = t[1] - t[0]
    P = p0 * np.eye(3)
    out = [P]
    for k in range(n_steps):
        tk = t[k]
        k1 = rhs(tk, P)
        k2 = rhs(tk + h / 2, P + h / 2 * k1)
        k3 = rhs(tk + h / 2, P + h / 2 * k2)
        k4 = rhs(tk + h, P + h * k3)
        P = P + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
        out.append(P)
    closed = np.array([np.linalg.inv(np.eye(3) / p0 + M * tk**3 / 3.0) for tk in t])
    return t, np.array(out), closed


# --------------------------------------------------------------------------- with noise
@dataclass(frozen=True)
class CovarianceStudy:
    """Marginal standard deviations of a linear-Gaussian GPS-VWO filter over a drive.

    Attributes:
        t: (K,) times, s.
        sigma_ext: (K, D) σ of the extrinsic rotation block (rad): the active angle, or the
            three components of the right perturbation of ``R_E_V``.
        sigma_p_E_V: (K, 3) σ of ``p_E_V`` (m); NaN when p_E_V is not estimated.
        sigma_yaw_V_O: (K,) σ of the current vehicle yaw in V (its rotation error about the
            E-up axis, with the extrinsic held fixed), rad: the drift of the odometry.
        sigma_heading_E: (K,) σ of the vehicle heading in E (E-up rotation of
            ``R_E_V R_V_O``), rad: what the GPS-VWO output actually delivers.
        case: the case.
    """

    t: FloatArray
    sigma_ext: FloatArray
    sigma_p_E_V: FloatArray
    sigma_yaw_V_O: FloatArray
    sigma_heading_E: FloatArray
    case: Case


def covariance_study(
    case: Case,
    *,
    seed: int = 0,
    duration: float = 300.0,
    dt: float = 0.1,
    gps_every: int = 2,
    sigma_omega: tuple[float, float, float] = (0.002, 0.002, 0.005),
    sigma_v: tuple[float, float, float] = (0.02, 0.02, 0.01),
    sigma_gps: tuple[float, float, float] = (1.0, 1.0, 2.0),
    sigma_ext0: float = 0.5,
    sigma_p_E_V0: float = 10.0,
    sigma_pose_free: float = 1e3,
) -> CovarianceStudy:
    """Covariance of an ideal (linearized at the truth) EKF over a drive, with process noise.

    The deterministic rank says *whether* a direction is observable; this says *how well*
    when the odometry drifts. The state is ``(δθ_V_O, δp_V_O, extrinsic, δp_E_V)`` (no
    features: the camera's effect is folded into the odometry noise; it does not touch the
    gauge of V). Wheel twist noise per step of ``dt`` (σ of ω in rad/s, of v in m/s, the
    paper's Sec. V-A has ``σ_ωx = σ_ωy = 0.01``, ``σ_vy = 0.1``, ``σ_vz = 0.01`` per
    sample); GPS every ``gps_every`` steps with σ ``sigma_gps`` (the paper's eq. 33 has
    diag(1, 1, 4) m²). Anchored: the first pose has σ = 0; free: ``sigma_pose_free`` (rad and
    m, i.e. no information).

    Returns:
        The :class:`CovarianceStudy`.
    """
    if duration <= 0 or dt <= 0 or gps_every < 1:
        raise ConfigError("need duration > 0, dt > 0 and gps_every >= 1")
    rng = np.random.default_rng(seed)
    params = random_params(rng, case.lever_arm)
    st = evaluation_state(StateKind.START, rng, params, 1)  # V = O at the start
    state = replace(st, p_V_f=np.zeros((0, 3)))
    n = _n_state(case, 0)
    D = case.parameterization.dof
    j = 6
    P = np.zeros((n, n))
    pose_var = 0.0 if case.anchored else sigma_pose_free**2
    P[:6, :6] = np.eye(6) * pose_var
    P[j:j + D, j:j + D] = np.eye(D) * sigma_ext0**2
    if case.estimate_translation:
        P[j + D:, j + D:] = np.eye(3) * sigma_p_E_V0**2
    Rg = np.diag(np.square(sigma_gps))
    Qw = np.diag(np.square(np.asarray(sigma_omega) * dt))
    Qv = np.diag(np.square(np.asarray(sigma_v) * dt))
    R, p = state.R_V_O.copy(), state.p_V_O.copy()
    steps = int(round(duration / dt))
    ts, s_ext, s_pev, s_yaw, s_head = [], [], [], [], []
    R_E_V = state.R_E_V
    up = np.array([0.0, 0.0, 1.0])

    def record(k: int) -> None:
        ts.append(k * dt)
        s_ext.append(np.sqrt(np.diag(P)[j:j + D]))
        s_pev.append(np.sqrt(np.diag(P)[j + D:j + D + 3]) if case.estimate_translation
                     else np.full(3, np.nan))
        # yaw of the vehicle in V: E-up component of the world-frame rotation error R δθ
        a = (R_E_V @ R).T @ up  # δθ direction that yaws the vehicle about E-up
        g = np.zeros(n)
        g[0:3] = a
        s_yaw.append(float(np.sqrt(g @ P @ g)))
        # heading in E: R_E_O = R_E_V R_V_O; its E-up error = up · (R_E_O δθ_V_O) plus the
        # extrinsic's E-frame rotation error up · (R_E_V δθ_E) (3-DoF) or the yaw itself
        h = g.copy()
        if case.parameterization is Parameterization.THREE_DOF:
            h[j:j + 3] = R_E_V.T @ up
        else:
            h[j] = float(up @ active_axis_E(case.parameterization, state.ypr_E_V))
        s_head.append(float(np.sqrt(h @ P @ h)))

    record(0)
    for k in range(steps):
        w, v = body_twist(case, k * dt)
        Phi = propagation_jacobian(case, 0, R, w, v, dt)
        G = np.zeros((n, 6))
        G[0:3, 0:3] = so3_exp(-w * dt)  # ω noise enters δθ (right Jacobian ~ I at small dt)
        G[3:6, 3:6] = R  # v noise enters δp through R
        P = Phi @ P @ Phi.T + G[:, :3] @ Qw @ G[:, :3].T + G[:, 3:] @ Qv @ G[:, 3:].T
        p = p + R @ v * dt
        R = R @ so3_exp(w * dt)
        if (k + 1) % gps_every == 0:
            H = gps_jacobian(case, R, p, state, params)
            S = H @ P @ H.T + Rg
            K = np.linalg.solve(S, H @ P).T
            IKH = np.eye(n) - K @ H
            P = IKH @ P @ IKH.T + K @ Rg @ K.T
            P = 0.5 * (P + P.T)
        record(k + 1)
    return CovarianceStudy(t=np.array(ts), sigma_ext=np.array(s_ext),
                           sigma_p_E_V=np.array(s_pev), sigma_yaw_V_O=np.array(s_yaw),
                           sigma_heading_E=np.array(s_head), case=case)
