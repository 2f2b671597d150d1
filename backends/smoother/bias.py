"""The smoother's GPS bias chain: a ``Point3`` per fused fix, chained by Gauss-Markov factors.

One object holds the chain's whole state (docs/smoother.md, "GPS bias"): the newest bias
variable (pending in the next update, or in the smoother) with its predicted mean and
covariance, the newest one inside the smoother with its estimate, and the GM step
accumulated between the two, ``b_newest ≈ φ_acc b_sm + w``, ``Var(w) = Q_acc``, which the
gate uses to predict the next fix's bias jointly with the smoother's marginal.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import gtsam
import numpy as np
from numpy.typing import NDArray

from gpsvwo.backends.smoother.config import SmootherConfig
from gpsvwo.backends.smoother.factors import floor_covariance, gm_bias_factor, gm_discretization
from gpsvwo.backends.smoother.keys import bias_key
from gpsvwo.backends.smoother.marginal import GPS_BIAS, Marginal

F64 = NDArray[np.float64]

__all__ = ["BiasChain", "BiasPrediction"]


@dataclass(frozen=True, eq=False)
class BiasPrediction:
    """The bias at a new fix, predicted from the chain (``b = φ b_prev + w``).

    Attributes:
        phi: ``φ`` of the GM step from the newest bias (1 for a new chain).
        q: (3,) variances of its noise ``w``, m².
        b_pred: (3,) the predicted bias, m.
        S_extra: (3, 3) what the bias adds to the innovation covariance beyond ``H C Hᵀ``.
        S_bias: (3, 3) the bias's share of the innovation (for the nonlinear regime's
            reference spread).
        phi_joint: ``φ_acc φ``, the bias's column of ``H`` when predicted jointly with the
            smoother's marginal (``joint``).
        joint: the prediction uses the smoother's newest bias in the marginal.
    """

    phi: float
    q: F64
    b_pred: F64
    S_extra: F64
    S_bias: F64
    phi_joint: float
    joint: bool


class BiasChain:
    """The GPS bias variables of the smoother (``gps_bias_tau_s > 0``, GPS fused).

    Args:
        cfg: the smoother's config (``gps_bias_*``).
    """

    def __init__(self, cfg: SmootherConfig) -> None:
        self.cfg = cfg
        self.on = cfg.models_gps_bias
        self.sigma_cfg = np.asarray(cfg.gps.bias.sigma, dtype=np.float64)
        self.sigma = self.sigma_cfg.copy()  # at the newest fix (capped)
        self.next = 0  # bias variables created
        self.key: int | None = None  # newest bias (pending or in the smoother)
        self.stamp: int | None = None  # its fix's stamp, ns
        self.value = np.zeros(3)  # its mean (a prediction while pending)
        self.cov_pred = np.diag(self.sigma**2)  # its marginal (approx.)
        self.sm_mean = np.zeros(3)
        self.sm_stamp: int | None = None
        self.sm_key: int | None = None  # newest bias inside the smoother
        self.phi_acc = 1.0  # b_newest ≈ φ_acc b_sm + w, Var(w) = Q_acc
        self.Q_acc = np.zeros(3)
        self.pending: list[int] = []
        self.held: dict[int, int] = {}  # bias key -> its held pose key
        self.norms: list[float] = []

    # ------------------------------------------------------------------ a new fix
    def cap(self, sigma: F64) -> None:
        """The chain's stationary sigma capped by the fix's (the policy's
        ``bias_sigma``); a new chain starts at the capped level."""
        self.sigma = sigma
        if self.key is None:
            self.cov_pred = np.diag(np.minimum(np.diag(self.cov_pred), self.sigma**2))

    def predict(self, stamp_ns: int, C: Marginal) -> BiasPrediction:
        """The bias at the fix at ``stamp_ns``: ``b = φ b_prev + w`` from the newest bias.

        ``C`` is the marginal the gate uses: with the smoother's newest bias in it, the
        prediction is joint with the pose (and yaw).
        """
        cfg = self.cfg
        if self.key is None:
            q = np.zeros(3)
            return BiasPrediction(
                1.0, q, self.value.copy(), self.cov_pred, np.zeros((3, 3)), 1.0, False
            )
        assert self.stamp is not None
        phi, q = gm_discretization((stamp_ns - self.stamp) * 1e-9, self.sigma, cfg.gps.bias.tau_s)
        b_pred = phi * self.value
        phi_t = phi * self.phi_acc
        q_t = phi * phi * self.Q_acc + q
        if self.sm_key is not None and C.has(GPS_BIAS):
            # jointly with the pose (and yaw): the smoother's bias, propagated
            S_extra = np.diag(q_t)
            S_bias = phi_t * phi_t * C.cov(GPS_BIAS) + S_extra
            return BiasPrediction(phi, q, b_pred, S_extra, S_bias, phi_t, True)
        S_extra = phi * phi * self.cov_pred + np.diag(q)
        return BiasPrediction(phi, q, b_pred, S_extra, S_extra, phi_t, False)

    def add_variable(self, pred: BiasPrediction, stamp_ns: int, graph: Any, values: Any) -> int:
        """The fused fix's bias variable, with its prior (a new chain) or its GM factor,
        into ``graph`` and ``values`` (the next update's); returns its key."""
        phi, q = pred.phi, pred.q
        bk = bias_key(self.next)
        self.next += 1
        values.insertPoint3(bk, pred.b_pred)
        if self.key is None:
            graph.add(
                gtsam.PriorFactorPoint3(
                    bk,
                    self.value,
                    gtsam.noiseModel.Gaussian.Covariance(floor_covariance(self.cov_pred, 1e-8)),
                )
            )
            self.phi_acc, self.Q_acc = 1.0, np.zeros(3)
        else:
            graph.add(gm_bias_factor(self.key, bk, phi, q))
            self.phi_acc = phi * self.phi_acc
            self.Q_acc = phi * phi * self.Q_acc + q
        self.cov_pred = phi * phi * self.cov_pred + np.diag(q)
        self.key, self.stamp, self.value = bk, stamp_ns, pred.b_pred
        self.pending.append(bk)
        return bk

    # ------------------------------------------------------------------ at a keyframe
    def refresh(self, stamps: dict[int, float], t_s: float) -> None:
        """Give the pending biases and the newest one the keyframe's timestamp ``t_s``
        (the newest is never marginalized, so the chain never breaks)."""
        for b in self.pending:
            stamps[b] = t_s
        if self.key is not None:
            stamps[self.key] = t_s  # the newest bias: refreshed

    def commit(self) -> None:
        """The update went in: the newest bias is now the smoother's."""
        self.sm_key, self.sm_stamp = self.key, self.stamp
        self.pending = []
        self.phi_acc, self.Q_acc = 1.0, np.zeros(3)

    def read(self, smoother: Any, failure: Callable[[str, BaseException], None]) -> None:
        """Read the smoother's newest bias back (its estimate becomes the chain's mean)."""
        if not (self.on and self.sm_key is not None):
            return
        try:
            self.sm_mean = np.asarray(
                smoother.calculateEstimatePoint3(self.sm_key), dtype=np.float64
            )
        except Exception as exc:  # noqa: BLE001
            failure("estimate", exc)
        self.value = self.sm_mean.copy()
        self.norms.append(float(np.linalg.norm(self.value)))

    @property
    def in_marginal(self) -> bool:
        """Whether the marginal at a keyframe holds the smoother's newest bias."""
        return self.on and self.sm_key is not None

    def read_marginal(self, C: Marginal) -> None:
        """Take the newest bias's covariance from the keyframe's marginal ``C``."""
        if C.has(GPS_BIAS):
            self.cov_pred = C.cov(GPS_BIAS).copy()

    # ------------------------------------------------------------------ resets
    def sm_cov(self, C_full: Marginal) -> F64:
        """Marginal covariance of the smoother's newest bias, from ``C_full`` (the
        newest keyframe's marginal), or its stationary one."""
        if C_full.has(GPS_BIAS):
            return np.asarray(C_full.cov(GPS_BIAS))
        return np.diag(self.sigma**2)

    def drop_pending(self, C_full: Marginal) -> None:
        """Forget the biases of an update that is undone (a blow-up): back to the
        smoother's newest."""
        self.pending = []
        if self.key != self.sm_key:
            self.key = self.sm_key
            self.stamp = self.sm_stamp if self.sm_key is not None else None
            self.value = self.sm_mean.copy()
            self.cov_pred = self.sm_cov(C_full)
        self.phi_acc, self.Q_acc = 1.0, np.zeros(3)

    def reset_prior(self, C_full: Marginal, loosen: bool) -> tuple[F64, F64]:
        """The mean and covariance of the smoother's newest bias in a fresh graph: 4× its
        marginal, or (``loosen``, a divergence re-anchor) its stationary covariance."""
        Cb = np.diag(self.sigma**2) if loosen else floor_covariance(4.0 * self.sm_cov(C_full), 1e-8)
        return self.sm_mean.copy(), Cb

    def after_reset(self, kept: dict[int, float]) -> None:
        """A fresh smoother holds the keys of ``kept``: nothing is held, and the newest
        bias is the smoother's only if it is among them."""
        self.held.clear()
        if self.sm_key is not None and self.sm_key not in kept:
            self.sm_key = None

    def restart(self) -> None:
        """The graph is gone (dead reckoning): the next fused fix starts a new chain from
        the last value."""
        self.key = self.sm_key = self.stamp = None
        self.cov_pred = np.diag(self.sigma**2)
        self.pending = []
        self.held.clear()
        self.phi_acc, self.Q_acc = 1.0, np.zeros(3)

    # ------------------------------------------------------------------ outputs
    def estimate(self) -> tuple[F64, F64] | None:
        """The newest bias ``b_E_G`` (3,) m and its (3, 3) covariance, or None."""
        if not self.on or self.key is None:
            return None
        return self.value.copy(), self.cov_pred.copy()

    def diagnostics(self) -> dict[str, Any]:
        """The model's settings and, when on, the chain's size and final state."""
        cfg = self.cfg
        out: dict[str, Any] = {
            "enabled": self.on,
            "sigma_h_m": cfg.gps.bias.sigma_h_m,
            "sigma_v_m": cfg.gps.bias.sigma_v_m,
            "tau_s": cfg.gps.bias.tau_s,
        }
        if self.on:
            n = np.asarray(self.norms)
            out.update(
                {
                    "variables": self.next,
                    "final_m": [float(x) for x in self.value],
                    "final_sigma_m": np.sqrt(np.maximum(np.diag(self.cov_pred), 0.0)).tolist(),
                    "norm_mean_m": float(n.mean()) if n.size else float("nan"),
                    "norm_max_m": float(n.max()) if n.size else float("nan"),
                }
            )
        return out
