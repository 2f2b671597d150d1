"""The smoother's failure and divergence guards: resets, re-anchors, dead reckoning.

* :func:`recover` resets the smoother around the newest estimate after a GTSAM failure
  (or, loosened, for a divergence re-anchor) and re-adds what still fits;
* :func:`give_up` dead-reckons a keyframe when that fails too;
* :func:`divergence_recovery` re-anchors after a reject streak or a blow-up with the
  GPS policy's recovery plan (:mod:`gpsvwo.backends.common.gps_policy`: first re-solving
  the extrinsic from the streak's fixes, ``recovery_realign``);
* :class:`Divergence` holds the guards' state (the pending re-anchor, what happened).

docs/smoother.md, "Failure guards", gives the reasons.
"""

from __future__ import annotations

import logging
import math
from collections import Counter
from typing import TYPE_CHECKING, Any

import gtsam
import numpy as np
from numpy.typing import NDArray

from gpsvwo.backends.common.gps_policy import RecoveryPlan
from gpsvwo.backends.smoother.config import DIVERGENCE_SIGMA_M, MAX_RECOVERIES, SmootherConfig
from gpsvwo.backends.smoother.extrinsic import extrinsic_prior
from gpsvwo.backends.smoother.factors import floor_covariance
from gpsvwo.backends.smoother.keys import YAW_KEY, copy_value, factor_keys, is_bias_key
from gpsvwo.backends.smoother.marginal import POSE, Marginal

if TYPE_CHECKING:
    from gpsvwo.backends.smoother.backend import SmootherBackend

F64 = NDArray[np.float64]

__all__ = [
    "Divergence",
    "blown_up",
    "cov_blown_up",
    "divergence_recovery",
    "give_up",
    "loosened_pose_cov",
    "recover",
]

log = logging.getLogger("gpsvwo.smoother")


class Divergence:
    """The divergence guards' state (the streak of bad fixes is the GPS policy's).

    Attributes:
        reanchor: the reason of a re-anchor due at the next keyframe, or None.
        counts: re-anchors by reason.
        realigns: the re-alignments (for the diagnostics).
        recovered_at: stamp of the last re-anchor, ns (the status stays DEGRADED after it).
    """

    def __init__(self) -> None:
        self.reanchor: str | None = None
        self.counts: Counter[str] = Counter()
        self.realigns: list[dict[str, Any]] = []
        self.recovered_at: int | None = None


def loosened_pose_cov(cfg: SmootherConfig, C: F64, sigma_m: float) -> F64:
    """``C`` with its position block raised to at least ``sigma_m``² (a blown-up ``C``:
    replaced)."""
    C = np.array(C, dtype=np.float64)
    s2 = sigma_m**2
    if not np.all(np.isfinite(C)) or np.max(np.linalg.eigvalsh(0.5 * (C + C.T))) > (
        DIVERGENCE_SIGMA_M**2
    ):
        # a blown-up covariance is no prior: restart from (0.1 rad, the recovery sigma)
        return np.diag([0.01] * 3 + [s2] * 3)
    w, V = np.linalg.eigh(0.5 * (C[3:, 3:] + C[3:, 3:].T))
    C[3:, 3:] = (V * np.maximum(w, s2)) @ V.T
    return C


def cov_blown_up(cfg: SmootherConfig, cov: Marginal) -> bool:
    """Whether the newest marginal is not finite or its position sigma is absurd."""
    P = cov.matrix[3:6, 3:6]
    if not np.all(np.isfinite(cov.matrix)):
        return True
    return bool(np.max(np.linalg.eigvalsh(0.5 * (P + P.T))) > DIVERGENCE_SIGMA_M**2)


def blown_up(be: SmootherBackend, key: int, prediction: Any) -> bool:
    """Whether the update diverged: a non-finite estimate, or (once the yaw has
    converged) one farther than ``divergence_jump_m`` from the wheel prediction."""
    if be._ext is None:
        return False
    try:
        p = be._window.smoother.calculateEstimatePose3(key)
        R, t = p.rotation().matrix(), np.asarray(p.translation())
    except Exception:  # noqa: BLE001 - a failing estimate is handled by _read_estimate
        return False
    if not (np.all(np.isfinite(R)) and np.all(np.isfinite(t))):
        return True
    if be._converging():
        return False
    return bool(
        np.linalg.norm(t - np.asarray(prediction.translation())) > be.config.divergence_jump_m
    )


def give_up(be: SmootherBackend) -> bool:
    """Dead-reckon this keyframe; the next one starts a fresh graph at its prediction."""
    be._c["dead_reckoning"] += 1
    be._window.clear()
    be._yaw_in_graph = False
    # the bias chain is gone: the next fused fix starts a new one from the last value
    be._bias.restart()
    if be._tracks is not None:
        be._tracks.clear()
    return False


def _without_gps(graph: Any, values: Any) -> tuple[Any, Any]:
    """``graph`` and ``values`` without the GPS factors and the bias variables."""
    g0 = gtsam.NonlinearFactorGraph()
    for i in range(graph.size()):
        f = graph.at(i)
        if (
            f is None
            or isinstance(f, gtsam.CustomFactor | gtsam.GPSFactorArm)
            or any(is_bias_key(k) for k in factor_keys(f))
        ):
            continue
        g0.add(f)
    v0 = gtsam.Values()
    for k in values.keys():
        if not is_bias_key(k):
            copy_value(values, v0, int(k))
    return g0, v0


def _pose_prior_cov(be: SmootherBackend, plan: RecoveryPlan | None, floor: float) -> F64:
    """4× the newest pose's marginal (loosened to the plan's position sigma for a
    re-anchor), floored."""
    C = 4.0 * be._cov.cov(POSE)
    if plan is not None:
        C = loosened_pose_cov(be.config, C, plan.position_sigma_m)
    return floor_covariance(C, floor)


def _fresh_graph(
    be: SmootherBackend,
    attempt: int,
    graph: Any,
    values: Any,
    stamps: dict[int, float],
    new_keys: set[int],
    plan: RecoveryPlan | None,
) -> tuple[Any, Any, dict[int, float]]:
    """The graph of a fresh smoother: priors on the kept state (the newest pose at attempt
    0, the yaw, the smoother's newest bias), the new factors on kept keys and the new keys
    (at attempt 1, or without an anchor, each new pose with a prior at its prediction)."""
    win = be._window
    g = gtsam.NonlinearFactorGraph()
    v = gtsam.Values()
    ts: dict[int, float] = {}
    keep = set(new_keys)
    anchor: tuple[int, int] | None = None
    if (
        attempt == 0
        and win.latest is not None
        and be._pose is not None
        and win.latest[1] not in new_keys
    ):
        anchor = win.latest
        keep.add(anchor[1])
        v.insert(anchor[1], be._pose)
        g.add(
            gtsam.PriorFactorPose3(
                anchor[1],
                be._pose,
                gtsam.noiseModel.Gaussian.Covariance(_pose_prior_cov(be, plan, 1e-10)),
            )
        )
        ts[anchor[1]] = win.t(anchor[0])
    ext = be._ext
    if ext is not None and ext.estimated:
        keep.add(YAW_KEY)
        if YAW_KEY not in new_keys:
            v.insert(YAW_KEY, ext.value())
            s = max(2.0 * ext.yaw_sigma, 1e-4)
            if plan is None:
                g.add(extrinsic_prior(ext, be._cov))
            else:
                # re-aligned: the fit's sigma; else at least the recovery sigma
                s = (
                    plan.extrinsic_sigma_rad
                    if plan.realignment is not None
                    else max(s, plan.extrinsic_sigma_rad)
                )
                ext.yaw_sigma = s
                g.add(extrinsic_prior(ext, be._cov, s, plan.position_sigma_m))
    bias = be._bias
    b = bias.sm_key
    if bias.on and b is not None and b not in new_keys:
        keep.add(b)
        mean, Cb = bias.reset_prior(be._cov_full, plan is not None)
        v.insertPoint3(b, mean)
        g.add(gtsam.PriorFactorPoint3(b, mean, gtsam.noiseModel.Gaussian.Covariance(Cb)))
        ts[b] = stamps.get(b, max(stamps.values()) if stamps else 0.0)
    for i in range(graph.size()):
        f = graph.at(i)
        if f is not None and set(factor_keys(f)) <= keep:
            g.add(f)
    for k in new_keys:
        if values.exists(k):
            copy_value(values, v, k)
    if attempt == 1 or anchor is None:
        # no anchor: the new poses get a prior at their prediction
        for k in new_keys:
            if int(k) != YAW_KEY and not is_bias_key(k):
                g.add(
                    gtsam.PriorFactorPose3(
                        k,
                        values.atPose3(k),
                        gtsam.noiseModel.Gaussian.Covariance(_pose_prior_cov(be, plan, 1e-8)),
                    )
                )
    for k, t in stamps.items():
        if int(k) in keep:
            ts[int(k)] = t
    return g, v, ts


def recover(
    be: SmootherBackend,
    graph: Any,
    values: Any,
    stamps: dict[int, float],
    *,
    plan: RecoveryPlan | None = None,
    drop_gps: bool = False,
) -> bool:
    """Reset the smoother around the newest estimate and re-add what still fits.

    The previous keyframe's pose, the yaw and the GPS bias get priors from their last
    marginals (inflated 4× in variance); the new factors whose keys are among them and
    the new keys are re-added; the visual factors reaching further back are dropped.

    Args:
        be: the back-end.
        graph, values, stamps: the update that failed (or is undone).
        plan: a divergence re-anchor (the GPS policy's recovery): the pose's position
            sigma is raised to at least the plan's, the yaw's set to the plan's (to at
            least it without a re-alignment) and the bias goes back to its stationary sigma.
        drop_gps: leave out this update's GPS factors and new bias variables (a blow-up:
            they are the likely cause).

    Returns:
        True when the graph is updated, False when the keyframe is dead-reckoned.
    """
    if plan is None and be._c["recoveries"] >= MAX_RECOVERIES:
        return give_up(be)
    be._c["recoveries"] += 1
    be._degraded_now = True
    if drop_gps:
        graph, values = _without_gps(graph, values)
        be._bias.drop_pending(be._cov_full)
    new_keys = {int(k) for k in values.keys()}
    win = be._window
    win.forget_slots()  # a new smoother: no slot is valid
    for attempt in (0, 1):
        win.smoother = win.new_smoother()
        g, v, ts = _fresh_graph(be, attempt, graph, values, stamps, new_keys, plan)
        win.guard_orphans(g, v)
        try:
            win.smoother.update(g, v, ts)
        except Exception as exc:  # noqa: BLE001
            be._health.failure(f"recovery{attempt}", exc)
            continue
        win.keep_only(ts)
        be._bias.after_reset(ts)
        if be._tracks is not None:
            be._tracks.clear()
        return True
    return give_up(be)


def divergence_recovery(
    be: SmootherBackend, reason: str, graph: Any, values: Any, stamps: dict[int, float]
) -> bool:
    """Re-anchor the smoother at the newest pose with the GPS policy's recovery (one log
    line).

    After a streak of bad fixes (``gps_reject_streak``) the policy first re-solves the
    extrinsic's yaw and translation from the streak's newest fixes (``recovery_realign``,
    :func:`gpsvwo.backends.common.gps_init.realign_extrinsic`): the poses in V are kept and
    the yaw restarts at the fit with the fit's sigma. ``gps-vwo-fixed`` keeps its extrinsic
    (the variant's definition): re-anchoring only.
    """
    div = be._div
    div.counts[reason] += 1
    ext = be._ext
    ys = math.degrees(ext.yaw_sigma) if ext is not None and ext.estimated else float("nan")
    t_now = max(stamps.values()) if stamps else float("nan")
    plan = be._policy.recovery_plan(
        ext.R_E_V if ext is not None else None,
        ext.p_E_V if ext is not None else None,
        realign=reason == "gps_reject_streak" and ext is not None and ext.estimated,
    )
    re = plan.realignment
    if re is not None and ext is not None:
        dyaw = re.dyaw_rad
        ext.yaw = ext.yaw + dyaw
        ext.rebase(re.p_E_V)
        div.realigns.append(
            {
                "t_s": t_now,
                "yaw_turn_deg": math.degrees(dyaw),
                "yaw_sigma_deg": math.degrees(plan.extrinsic_sigma_rad),
                "fixes": re.n,
                "distance_m": re.distance_m,
                "rmse_m": re.rmse_m,
            }
        )
        log.warning(
            "smoother: divergence (%s) at t=%.1f s; re-initializing from GPS: "
            "extrinsic yaw turned by %.1f deg (fit of the last %d fixes over %.0f "
            "m, rmse %.1f m), re-anchoring at the last pose with position sigma >= "
            "%.1f m [%d so far]",
            reason,
            t_now,
            math.degrees(dyaw),
            re.n,
            re.distance_m,
            re.rmse_m,
            plan.position_sigma_m,
            sum(div.counts.values()),
        )
    else:
        log.warning(
            "smoother: divergence (%s) at t=%.1f s; re-anchoring at the last pose "
            "with position sigma >= %.1f m, yaw sigma >= %.1f deg (was %.2f), bias "
            "back to its stationary sigma [%d so far]",
            reason,
            t_now,
            plan.position_sigma_m,
            math.degrees(plan.extrinsic_sigma_rad),
            ys,
            sum(div.counts.values()),
        )
    if be._window.latest is not None:
        div.recovered_at = be._window.latest[0]
    return recover(be, graph, values, stamps, plan=plan, drop_gps=reason == "blow_up")
