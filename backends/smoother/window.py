"""The smoother's window: the GTSAM smoother, its live keys and stamps, held poses, wheel factors.

:class:`Window` owns the ``IncrementalFixedLagSmoother`` (or the batch one) and what the
back-end must know about its content without asking it: which keyframe poses are alive
(``stamp → key``, pruned with the smoother's own lag rule), their timestamps, the GPS
keyframes held while the yaw converges, the slot of every wheel factor (so that a late
wheel-slip revision can replace it), and the factors and values waiting for the next
update. :class:`Health` counts what happened and logs each kind of failure once.
"""

from __future__ import annotations

import logging
import math
from collections import Counter
from typing import Any

import gtsam
import numpy as np
from numpy.typing import NDArray

from gpsvwo.backends.smoother.config import (
    BATCH_MAX_ITERATIONS,
    HOLD_MAX_POSES,
    RELINEARIZE_SKIP,
    RELINEARIZE_THRESHOLD,
    WHEEL_COV_FLOOR,
    SmootherConfig,
)
from gpsvwo.backends.smoother.factors import floor_covariance
from gpsvwo.backends.smoother.keys import YAW_KEY, delta_pose, factor_keys, is_bias_key
from gpsvwo.frontend.events import KeyframeEvent, WheelDelta
from gpsvwo.geometry import so3_exp

F64 = NDArray[np.float64]

__all__ = ["Health", "WheelAdded", "Window"]

log = logging.getLogger("gpsvwo.smoother")

WheelAdded = tuple[int, int, int, int, int, Any]
"""A wheel factor of this update: (t0 stamp, t1 stamp, key0, key1, position in the graph,
measured ``Pose3``)."""


class Health:
    """Counters of the run, and the failures by kind (each kind logged once)."""

    def __init__(self) -> None:
        self.c: Counter[str] = Counter()
        self.failures: Counter[str] = Counter()
        self._logged: set[str] = set()

    def failure(self, where: str, exc: BaseException) -> None:
        """Count a failure at ``where`` by the exception's type (logged the first time)."""
        kind = f"{where}:{type(exc).__name__}"
        self.failures[kind] += 1
        if kind not in self._logged:
            self._logged.add(kind)
            msg = " ".join(str(exc).split())[:200]
            log.warning(
                "smoother: %s failed (%s: %s); recovering (logged once)",
                where,
                type(exc).__name__,
                msg,
            )


class Window:
    """The GTSAM smoother and the back-end's account of the keys in it.

    Attributes:
        smoother: the GTSAM fixed-lag smoother (replaced on a reset).
        alive: stamp_ns -> pose key of the keyframes in the smoother.
        key_t: pose key -> its smoother timestamp, s.
        held: pose key -> stamp_ns of the GPS keyframes held while the yaw converges.
        latest: (stamp_ns, key) of the newest keyframe, or None before the first.
        pending_graph, pending_values: factors and values for the next update (the GPS
            fixes since the last keyframe, a new extrinsic's prior).
        wheel_factors: t1 stamp -> (t0 stamp, factor slot, key0, key1, measured) of each
            keyframe interval's wheel factor in the smoother (revisable on a late slip).
        new_slots: the factor slots of the newest direct update (None after a reset).
    """

    def __init__(self, cfg: SmootherConfig, health: Health) -> None:
        self.cfg = cfg
        self.health = health
        self.smoother: Any = self.new_smoother()
        self.t0_ns: int | None = None
        self.alive: dict[int, int] = {}
        self.key_t: dict[int, float] = {}
        self.held: dict[int, int] = {}
        self.next_index = 0
        self.latest: tuple[int, int] | None = None
        self.pending_graph = gtsam.NonlinearFactorGraph()
        self.pending_values = gtsam.Values()
        self.last_dt_ns = 100_000_000
        self.wheel_factors: dict[int, tuple[int, int, int, int, Any]] = {}
        self.new_slots: list[int] | None = None

    # ------------------------------------------------------------------ the smoother
    def new_smoother(self) -> Any:
        """A fresh GTSAM smoother of the configured kind."""
        cfg = self.cfg
        if cfg.smoother == "batch":
            lm = gtsam.LevenbergMarquardtParams()
            lm.setMaxIterations(BATCH_MAX_ITERATIONS)
            lm.setLinearSolverType("MULTIFRONTAL_QR")
            return gtsam.BatchFixedLagSmoother(cfg.lag_s, lm)
        p = gtsam.ISAM2Params()
        p.setFactorization("QR")
        p.setRelinearizeThreshold(RELINEARIZE_THRESHOLD)
        p.relinearizeSkip = RELINEARIZE_SKIP
        p.findUnusedFactorSlots = True  # the marginalized factors' slots are reused
        return gtsam.IncrementalFixedLagSmoother(cfg.lag_s, p)

    def t(self, stamp_ns: int) -> float:
        """The smoother timestamp of ``stamp_ns``: s from the first keyframe."""
        assert self.t0_ns is not None
        return (stamp_ns - self.t0_ns) * 1e-9

    def take_pending(self, graph: Any, values: Any) -> None:
        """Move the pending factors and values into ``graph`` and ``values``."""
        graph.push_back(self.pending_graph)
        values.insert(self.pending_values)
        self.pending_graph = gtsam.NonlinearFactorGraph()
        self.pending_values = gtsam.Values()

    def guard_orphans(self, graph: Any, values: Any) -> None:
        """Give every new value without a factor a weak prior (a key without a factor)."""
        missing = {int(k) for k in values.keys()}
        for i in range(graph.size()):
            if not missing:
                return
            f = graph.at(i)
            if f is not None:
                missing.difference_update(factor_keys(f))
        for k in sorted(missing):
            self.health.c["orphan_keys_guarded"] += 1
            if int(k) == YAW_KEY:
                x = values.atVector(k)
                graph.add(
                    gtsam.PriorFactorVector(k, x, gtsam.noiseModel.Isotropic.Sigma(len(x), math.pi))
                )
            elif is_bias_key(k):
                graph.add(
                    gtsam.PriorFactorPoint3(
                        k, values.atPoint3(k), gtsam.noiseModel.Isotropic.Sigma(3, 1e3)
                    )
                )
            else:
                graph.add(
                    gtsam.PriorFactorPose3(
                        k, values.atPose3(k), gtsam.noiseModel.Isotropic.Sigma(6, 1e3)
                    )
                )

    def update(
        self, graph: Any, values: Any, stamps: dict[int, float], remove: list[int] | None = None
    ) -> bool:
        """One smoother update (orphans guarded first); False on a GTSAM failure (counted).

        Args:
            remove: slots of the smoother's factors to remove in the same update (revised
                wheel factors).
        """
        self.guard_orphans(graph, values)
        self.new_slots = None
        try:
            self.smoother.update(graph, values, stamps, remove or [])
            if self.cfg.smoother == "incremental":
                self.new_slots = [
                    int(i) for i in self.smoother.getISAM2Result().getNewFactorsIndices()
                ]
            return True
        except Exception as exc:  # noqa: BLE001 - gtsam raises RuntimeError/IndexError/...
            self.health.failure("update", exc)
        return False

    # ------------------------------------------------------------------ keys
    def refresh_held(
        self, t_s: float, stamps: dict[int, float], converging: bool, bias_held: dict[int, int]
    ) -> None:
        """Refresh the held GPS keyframes (and their biases) while the yaw converges;
        release them after (they are marginalized one lag later)."""
        if not self.held:
            return
        if not converging:
            self.held.clear()
            bias_held.clear()
            return
        for k in self.held:
            stamps[k] = t_s
        for b in bias_held:
            stamps[b] = t_s

    def hold(
        self, key: int, stamp_ns: int, bias_key: int | None, bias_held: dict[int, int]
    ) -> None:
        """Hold the GPS keyframe ``key`` (and its bias) while the yaw converges (at most
        ``hold_max_poses``: the oldest are released first)."""
        self.held[key] = stamp_ns
        if bias_key is not None:
            bias_held[bias_key] = key
        while len(self.held) > HOLD_MAX_POSES:
            del self.held[next(iter(self.held))]
        if len(bias_held) > len(self.held):
            kept = {b: k for b, k in bias_held.items() if k in self.held}
            bias_held.clear()
            bias_held.update(kept)
        self.health.c["held_max"] = max(self.health.c["held_max"], len(self.held))

    def advance(self, stamp_ns: int, key: int, t_s: float, stamps: dict[int, float]) -> None:
        """After a successful update: the new keyframe is alive, and the keys older than
        the lag (by the smoother's rule) are not."""
        self.alive[stamp_ns] = key
        for k, t in stamps.items():
            if k != YAW_KEY and not is_bias_key(k):
                self.key_t[k] = t
        horizon = t_s - self.cfg.lag_s
        self.alive = {
            s: k for s, k in self.alive.items() if self.key_t.get(k, -math.inf) >= horizon
        }
        self.key_t = {k: t for k, t in self.key_t.items() if t >= horizon}
        self.wheel_factors = {
            t1: e
            for t1, e in self.wheel_factors.items()
            if e[2] in self.key_t and e[3] in self.key_t
        }

    def keep_only(self, kept: dict[int, float]) -> None:
        """A fresh smoother holds the keys of ``kept``: forget the others and the holds."""
        self.alive = {s: k for s, k in self.alive.items() if k in kept}
        self.key_t = {k: t for k, t in self.key_t.items() if k in kept}
        self.held.clear()

    def forget_slots(self) -> None:
        """A new smoother: no factor slot is valid any more."""
        self.wheel_factors.clear()
        self.new_slots = None

    def clear(self) -> None:
        """The graph is gone (dead reckoning): a fresh smoother, nothing alive."""
        self.smoother = self.new_smoother()
        self.forget_slots()
        self.alive.clear()
        self.key_t.clear()
        self.held.clear()

    # ------------------------------------------------------------------ wheel factors
    def wheel_cov(self, d: WheelDelta) -> F64:
        """The wheel factor's covariance of ``d`` (scaled, eigenvalues floored)."""
        return floor_covariance(np.asarray(d.covariance), WHEEL_COV_FLOOR)

    def add_wheel_factor(
        self, graph: Any, k0: int, k1: int, d: WheelDelta, added: list[WheelAdded]
    ) -> None:
        """Add the wheel factor of ``d`` between ``k0`` and ``k1`` to ``graph``, noted in
        ``added`` (its stamps, keys, position in ``graph`` and measurement)."""
        m = delta_pose(d)
        added.append((d.t0_ns, d.t1_ns, k0, k1, graph.size(), m))
        graph.add(
            gtsam.BetweenFactorPose3(
                k0, k1, m, gtsam.noiseModel.Gaussian.Covariance(self.wheel_cov(d))
            )
        )

    def record_wheel_slots(self, added: list[WheelAdded]) -> None:
        """Remember the smoother's slot of each wheel factor of the last direct update."""
        if self.new_slots is None:
            return
        for t0w, t1w, k0, k1, pos, meas in added:
            self.wheel_factors[t1w] = (t0w, self.new_slots[pos], k0, k1, meas)

    def revise_wheel(
        self, ev: KeyframeEvent, graph: Any, remove: list[int], added: list[WheelAdded]
    ) -> WheelDelta:
        """Replace the wheel factors a late slip revises; return this keyframe's delta.

        Each of ``ev.wheel_revisions`` whose interval's factor is still in the smoother gets
        its factor's slot in ``remove`` and a new factor with the corrected delta in
        ``graph`` (noted in ``added``); its yaw correction is then taken out of the slip
        keyframe's delta, which carries it for the back-ends that cannot revise. The others
        (marginalized, or a prior after a restart) stay in that delta.
        """
        cfg = self.cfg
        w = ev.wheel
        if cfg.smoother != "incremental":
            return w
        factors = self.smoother.getFactors()
        dz = 0.0
        var = 0.0
        for r in ev.wheel_revisions:
            d = r.delta
            e = self.wheel_factors.get(int(d.t1_ns))
            if e is None or e[0] != d.t0_ns:
                self.health.c["wheel_revisions_missed"] += 1
                continue
            _, slot, k0, k1, meas = e
            f = factors.at(slot) if slot < factors.size() else None
            if (
                not isinstance(f, gtsam.BetweenFactorPose3)
                or factor_keys(f) != [k0, k1]
                or not f.measured().equals(meas, 1e-12)
            ):
                self.health.c["wheel_revisions_missed"] += 1  # gone (marginalized)
                continue
            remove.append(slot)
            self.add_wheel_factor(graph, k0, k1, d, added)
            dz += r.yaw_correction_rad
            var += float(d.covariance[2, 2])
        if not remove:
            return w
        R = np.asarray(w.R_O0_O1, dtype=np.float64) @ so3_exp(np.array([0.0, 0.0, -dz]))
        C = np.array(w.covariance, dtype=np.float64)
        n = 1 + len(ev.wheel_revisions)
        C[2, 2] = max(C[2, 2] - var, C[2, 2] / n)
        return WheelDelta(
            w.t0_ns, w.t1_ns, R, np.asarray(w.p_O0_O1, dtype=np.float64), C, w.distance_m
        )
