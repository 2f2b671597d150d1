"""The state helper: the ONLY functions that write the MSCKF covariance (as OpenVINS's StateHelper).

* :func:`propagate` — ``P_xx ← Φ P_xx Φᵀ + Q`` on the current pose, ``P_xy ← Φ P_xy``;
* :func:`clone` — augment with a copy of the current pose (perfectly correlated);
* :func:`insert_block` / :func:`linear_map` — add a block with its covariance, change variables;
* :func:`update` — EKF update with a Cholesky-factored innovation covariance, optional chi²
  gate, Joseph-form (or symmetric) covariance update, then a PSD check;
* :func:`marginalize` — drop a block's rows and columns;
* :func:`propagate_block` — ``P ← Φ P Φᵀ + Q`` on one block (the GPS bias's Gauss-Markov step);
* :func:`add_covariance` — ``P ← P + J Σ Jᵀ`` (re-inflation along chosen directions, e.g.
  the divergence recovery);
* :func:`reset_block` — replace a block's covariance and zero its correlations.

Residuals and Jacobians follow the models' convention: ``r = z - h(x̂)`` and
``H_r_D_x = ∂r/∂δx = -∂h/∂δx``, so ``r ≈ -H_r_D_x δx + n``. Nothing here calls ``inv``.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from functools import lru_cache

import numpy as np
import scipy.linalg
from numpy.typing import NDArray
from scipy.stats import chi2 as _chi2

from gpsvwo.backends.msckf.state import POSE, MsckfState, clone_name
from gpsvwo.errors import NumericalError

F64 = NDArray[np.float64]

__all__ = ["UpdateResult", "add_covariance", "check_psd", "chi2_threshold", "chi2_test",
           "clone", "insert_block", "iterated_update", "linear_map", "marginalize", "propagate",
           "propagate_block", "reset_block", "update"]


@lru_cache(maxsize=4096)
def chi2_threshold(dof: int, prob: float) -> float:
    """The ``prob`` quantile of a chi² distribution with ``dof`` degrees of freedom."""
    return float(_chi2.ppf(prob, dof))


def check_psd(P: F64, tol: float = 1e-9, where: str = "covariance") -> None:
    """Raise :class:`NumericalError` unless ``P`` (n, n) is finite, symmetric and PSD.

    PSD means ``min eig(P) >= -tol · max(1, max eig(P))`` (eigenvalues of the symmetric
    part, ``numpy.linalg.eigvalsh``); the diagonal must be ``>= -tol`` too.
    """
    if P.size == 0:
        return
    if not np.all(np.isfinite(P)):
        raise NumericalError(f"{where}: covariance has NaN/inf entries")
    d = np.diag(P)
    if np.any(d < -tol):
        i = int(np.argmin(d))
        raise NumericalError(f"{where}: negative variance P[{i},{i}] = {d[i]:.3g}")
    asym = float(np.max(np.abs(P - P.T)))
    scale = max(1.0, float(np.max(np.abs(d))))
    if asym > 1e-6 * scale:
        raise NumericalError(f"{where}: covariance is not symmetric (max |P - Pᵀ| = {asym:.3g})")
    ev = np.linalg.eigvalsh(0.5 * (P + P.T))
    if ev[0] < -tol * max(1.0, float(ev[-1])):
        raise NumericalError(
            f"{where}: covariance is not positive semi-definite (min eigenvalue {ev[0]:.3g}, "
            f"max {ev[-1]:.3g})")


def _sym(P: F64) -> F64:
    return np.asarray(0.5 * (P + P.T), dtype=np.float64)


def propagate(state: MsckfState, stamp_ns: int, R_V_O: F64, p_V_O: F64, Phi: F64,
              Q: F64) -> None:
    """Propagate the current pose (eqs. 4-5): set its mean and ``P ← Φ P Φᵀ + Q`` on its block.

    Args:
        state: the filter state (modified).
        stamp_ns: new stamp of the current pose, ns.
        R_V_O: (3, 3) propagated attitude.
        p_V_O: (3,) propagated position, m.
        Phi: (6, 6) error-state transition of the pose block.
        Q: (6, 6) noise covariance added to the pose block (``G Σ Gᵀ``).
    """
    propagate_block(state, POSE, Phi, Q)
    state.stamp_ns = int(stamp_ns)
    state.R_V_O = np.asarray(R_V_O, dtype=np.float64).copy()
    state.p_V_O = np.asarray(p_V_O, dtype=np.float64).copy()
    state.fej[POSE] = (state.R_V_O.copy(), state.p_V_O.copy())


def propagate_block(state: MsckfState, name: str, Phi: F64, Q: F64) -> None:
    """Propagate one block: ``P_bb ← Φ P_bb Φᵀ + Q``, ``P_bx ← Φ P_bx`` (the caller moves its mean).

    Args:
        state: the filter state (modified).
        name: the block.
        Phi: (d, d) transition of the block's error.
        Q: (d, d) process noise added to the block.
    """
    P = state.cov()
    s = state.block(name).slice
    P[s, :] = Phi @ P[s, :]
    P[:, s] = P[:, s] @ Phi.T
    P[s, s] += Q
    state._set_P(_sym(P))


def add_covariance(state: MsckfState, J: F64, Sigma: F64, psd_tol: float = 1e-9) -> None:
    """Add uncertainty along the directions ``J`` (n, d): ``P ← P + J Σ Jᵀ`` (Σ (d, d) PSD)."""
    P = state.cov() + J @ Sigma @ J.T
    P = _sym(P)
    check_psd(P, psd_tol, "after covariance inflation")
    state._set_P(P)


def reset_block(state: MsckfState, name: str, P_block: F64) -> None:
    """Set a block's covariance to ``P_block`` (d, d) and zero its cross-covariances."""
    P = state.cov()
    s = state.block(name).slice
    P[s, :] = 0.0
    P[:, s] = 0.0
    P[s, s] = P_block
    state._set_P(_sym(P))


def insert_block(state: MsckfState, name: str, P_block: F64, P_cross: F64 | None = None) -> None:
    """Append a block with covariance ``P_block`` (d, d) and cross-covariance ``P_cross`` (n, d).

    The caller sets the block's mean (clones and the extrinsic live in ``state``).
    """
    if state.has(name):
        raise NumericalError(f"state block '{name}' exists already")
    d = P_block.shape[0]
    n = state.dim
    P = np.zeros((n + d, n + d))
    P[:n, :n] = state.P
    P[n:, n:] = P_block
    if P_cross is not None:
        P[:n, n:] = P_cross
        P[n:, :n] = P_cross.T
    layout = [(b.name, b.dim) for b in state.blocks] + [(name, d)]
    state._set_layout(layout, _sym(P))


def clone(state: MsckfState) -> str:
    """Clone the current pose at its stamp (eq. 1); returns the new block's name."""
    name = clone_name(state.stamp_ns)
    s = state.block(POSE).slice
    P = state.P
    insert_block(state, name, np.array(P[s, s]), np.array(P[:, s]))
    state.clones[state.stamp_ns] = (state.R_V_O.copy(), state.p_V_O.copy())
    state.fej[name] = state.fej[POSE]
    return name


def linear_map(state: MsckfState, M: F64) -> None:
    """Change error-state variables ``δx' = M δx``: ``P ← M P Mᵀ`` (M (n, n))."""
    P = state.P
    state._set_P(_sym(M @ P @ M.T))


def marginalize(state: MsckfState, name: str) -> None:
    """Remove a block: delete its rows and columns of ``P`` (and the clone's mean)."""
    b = state.block(name)
    keep = np.r_[0:b.offset, b.offset + b.dim:state.dim]
    P = np.asarray(state.P[np.ix_(keep, keep)], dtype=np.float64)
    layout = [(x.name, x.dim) for x in state.blocks if x.name != name]
    state._set_layout(layout, P)
    if name.startswith("clone:"):
        del state.clones[int(name[6:])]
    state.fej.pop(name, None)


@dataclass(frozen=True)
class UpdateResult:
    """Outcome of an EKF update.

    Attributes:
        accepted: whether the update was applied (passed the gate).
        chi2: Mahalanobis distance ``rᵀ S⁻¹ r``.
        dof: number of residual rows.
        threshold: the gate (inf when not gated).
    """

    accepted: bool
    chi2: float
    dof: int
    threshold: float


def _innovation(state: MsckfState, idx: NDArray[np.intp], H_r: F64, R: F64
                ) -> tuple[F64, tuple[F64, bool]]:
    P_ii = state.P[np.ix_(idx, idx)]
    S = _sym(H_r @ P_ii @ H_r.T + R)
    try:
        cho = scipy.linalg.cho_factor(S, lower=True, check_finite=True)
    except (np.linalg.LinAlgError, ValueError) as exc:
        raise NumericalError(f"innovation covariance is not positive definite: {exc}") from exc
    return S, cho


def chi2_test(state: MsckfState, names: list[str], H_r_D_x: F64, r: F64, R: F64,
              prob: float) -> tuple[float, float, bool]:
    """Chi² test of a residual without updating: ``rᵀ (H P Hᵀ + R)⁻¹ r <= χ²_prob(m)``.

    Args:
        state: the filter state (not modified).
        names: blocks the Jacobian's columns refer to, in order.
        H_r_D_x: (m, k) Jacobian of ``r`` w.r.t. those blocks.
        r: (m,) residual.
        R: (m, m) measurement noise covariance.
        prob: gate probability.

    Returns:
        ``(chi2, threshold, passed)``.
    """
    _, cho = _innovation(state, state.indices(names), H_r_D_x, R)
    return _gate(cho, r, prob)


def _gate(cho: tuple[F64, bool], r: F64, chi2_prob: float | None) -> tuple[float, float, bool]:
    """The innovation's chi² ``rᵀ S⁻¹ r`` (``cho``: ``S``'s Cholesky factor), the gate's
    threshold at ``chi2_prob`` (inf without a gate) and whether the measurement passes."""
    c2 = float(r @ scipy.linalg.cho_solve(cho, r))
    if chi2_prob is None:
        return c2, float("inf"), True
    thr = chi2_threshold(int(r.shape[0]), chi2_prob)
    return c2, thr, bool(c2 <= thr)


def _correct(state: MsckfState, idx: NDArray[np.intp], P: F64, K: F64, H: F64, R: F64,
             PHt: F64, dx: F64, joseph: bool, psd_tol: float, what: str) -> None:
    """The accepted update's covariance (Joseph form ``(I - K H) P (I - K H)ᵀ + K R Kᵀ`` or
    ``P - K (P Hᵀ)ᵀ``; symmetrized, checked PSD; ``P`` the prior) and its correction ``dx``
    applied."""
    if joseph:
        IKH = np.eye(state.dim)
        IKH[:, idx] -= K @ H
        P_new = IKH @ P @ IKH.T + K @ R @ K.T
    else:
        P_new = P - K @ PHt.T
    P_new = _sym(P_new)
    check_psd(P_new, psd_tol, what)
    state._set_P(P_new)
    state.apply_correction(dx)


def update(state: MsckfState, names: list[str], H_r_D_x: F64, r: F64, R: F64,
           chi2_prob: float | None = None, joseph: bool = True,
           psd_tol: float = 1e-9) -> UpdateResult:
    """EKF update of the whole state from a measurement on some blocks.

    ``S = H P Hᵀ + R`` is Cholesky-factored (scipy ``cho_factor``); ``K = P Hᵀ S⁻¹`` by
    ``cho_solve``; ``δx = K r`` with ``H = -H_r_D_x``. Covariance: Joseph form
    ``(I - K H) P (I - K H)ᵀ + K R Kᵀ`` (valid for any gain) or ``P - K S Kᵀ``, then
    symmetrized and checked PSD.

    Args:
        state: the filter state (modified when accepted).
        names: blocks the Jacobian's columns refer to, in order.
        H_r_D_x: (m, k) Jacobian of ``r`` w.r.t. those blocks (``∂r/∂δx``).
        r: (m,) residual ``z - h(x̂)``.
        R: (m, m) measurement noise covariance.
        chi2_prob: gate probability, or None for no gate.
        joseph: Joseph form (else the symmetric form).
        psd_tol: tolerance of :func:`check_psd`.

    Returns:
        the :class:`UpdateResult`.

    Raises:
        NumericalError: ``S`` not positive definite, or ``P`` not PSD after the update.
    """
    m = int(r.shape[0])
    if H_r_D_x.shape[0] != m or R.shape != (m, m):
        raise NumericalError(f"update shapes disagree: H {H_r_D_x.shape}, r {r.shape}, "
                             f"R {R.shape}")
    if not (np.all(np.isfinite(H_r_D_x)) and np.all(np.isfinite(r))):
        raise NumericalError("update: NaN/inf in the residual or its Jacobian")
    idx = state.indices(names)
    S, cho = _innovation(state, idx, H_r_D_x, R)
    c2, thr, passed = _gate(cho, r, chi2_prob)
    if not passed:
        return UpdateResult(False, c2, m, thr)
    P = state.P
    H = -H_r_D_x
    PHt = P[:, idx] @ H.T                                   # (n, m)
    K = scipy.linalg.cho_solve(cho, PHt.T).T                # (n, m)
    dx = K @ r
    _correct(state, idx, P, K, H, R, PHt, dx, joseph, psd_tol, "after EKF update")
    return UpdateResult(True, c2, m, thr)


def iterated_update(state: MsckfState, names: list[str],
                    model: Callable[[F64], tuple[F64, F64, F64]], R: F64,
                    chi2_prob: float | None = None, max_iterations: int = 5,
                    tol: float = 1e-9, joseph: bool = True,
                    psd_tol: float = 1e-9) -> UpdateResult:
    """Iterated EKF update (Gauss-Newton on the MAP cost), for strongly nonlinear models.

    ``model(dx)`` evaluates the measurement at ``x̂ ⊞ dx`` (``dx`` (k,) on the named blocks)
    and returns ``(r, H_r_D_x, R_extra)``: the residual, its Jacobian at that point and an
    extra noise term (e.g. a second-order term), (m,), (m, k), (m, m). Iterates
    ``dx_{i+1} = K_i (r_i - H_r,i dx_i)``, ``K_i = P Hᵢᵀ S_i⁻¹`` with the prior ``P`` (the
    classic IEKF; perturbations at the iterate are taken equal to those at the prior, which
    is exact for additive blocks and first-order for rotations), until the step changes by
    less than ``tol``. The chi² gate uses the first (prior) linearization. With one
    iteration this is :func:`update`.

    Returns:
        the :class:`UpdateResult` (chi² of the prior linearization).
    """
    idx = state.indices(names)
    k = idx.shape[0]
    r, H_r, R_x = model(np.zeros(k))
    m = int(r.shape[0])
    Rt = R + R_x
    S, cho = _innovation(state, idx, H_r, Rt)
    c2, thr, passed = _gate(cho, r, chi2_prob)
    if not passed:
        return UpdateResult(False, c2, m, thr)
    P = state.P
    dx = np.zeros(state.dim)
    for it in range(max_iterations):
        if it:
            r, H_r, R_x = model(dx[idx])
            Rt = R + R_x
            S, cho = _innovation(state, idx, H_r, Rt)
        if not (np.all(np.isfinite(H_r)) and np.all(np.isfinite(r))):
            raise NumericalError("iterated update: NaN/inf in the residual or its Jacobian")
        PHt = P[:, idx] @ (-H_r).T
        K = scipy.linalg.cho_solve(cho, PHt.T).T
        dx_new = K @ (r - H_r @ dx[idx])
        done = float(np.max(np.abs(dx_new - dx))) < tol
        dx = dx_new
        if done:
            break
    _correct(state, idx, P, K, -H_r, Rt, PHt, dx, joseph, psd_tol,
             "after iterated EKF update")
    return UpdateResult(True, c2, m, thr)
