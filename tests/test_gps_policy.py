"""The GPS-fusion policy both back-ends apply (gpsvwo.backends.common.gps_policy)."""

from __future__ import annotations

import math
from collections import Counter
from dataclasses import replace

import numpy as np
import pytest
from scipy.stats import chi2

from gpsvwo.backends.common.gps_init import AlignmentDeferred, nonlinear_regime
from gpsvwo.backends.common.gps_policy import (
    GpsPolicy,
    GpsPolicyParams,
    Outcome,
    Skip,
    Start,
    align,
    fix_covariance,
    placement,
    start,
)
from gpsvwo.backends.config import GpsBiasConfig, GpsConfig, RecoveryConfig
from gpsvwo.backends.msckf import MsckfConfig
from gpsvwo.backends.msckf.gps import policy_params as msckf_params
from gpsvwo.backends.smoother import SmootherConfig
from gpsvwo.errors import AlignmentError
from gpsvwo.geometry import rot_z
from gpsvwo.types import GpsFix

S = 1_000_000_000  # ns per s

PARAMS = GpsPolicyParams(
    chi2_prob=0.95,
    nonlinear_chi2_prob=0.9999,
    gate_nonlinearity=1.0,
    second_order=True,
    robust_k=2.5,
    recovery=True,
    streak_s=2.0,
    streak_min=3,
    realign_min_fixes=10,
    realign_min_distance_m=20.0,
    realign_max_rmse_m=5.0,
    realign_min_sigma_deg=1.0,
    recovery_sigma_m=5.0,
    recovery_yaw_sigma_deg=10.0,
    recovery_sigma_from_residual=False,
    settle_s=5.0,
    degraded_after_s=10.0,
    bias_cap=True,
    bias_cap_window_s=120.0,
)


def _fix(cov: np.ndarray) -> GpsFix:
    return GpsFix(0, 37.0, 127.0, 10.0, np.asarray(cov, dtype=np.float64))


# --------------------------------------------------------------------------- placement, start
def test_placement_and_start():
    assert placement(False, False) is Skip.BEFORE_FIRST_KEYFRAME
    assert placement(False, True) is Skip.BEFORE_FIRST_KEYFRAME
    assert placement(True, False) is Skip.UNPLACEABLE
    assert placement(True, True) is None
    assert start(True, True) is Start.DONE and start(True, False) is Start.DONE
    assert start(False, True) is Start.FROM_TRUTH
    assert start(False, False) is Start.COLLECT
    # the values are the counters both back-ends keep
    assert {s.value for s in Skip} == {
        "gps_before_first_keyframe",
        "gps_unplaceable",
        "gps_not_fused",
        "alignment_deferred",
        "alignment_failed",
    }


class _Aligner:
    def __init__(self, ready: bool, result: object) -> None:
        self._ready, self._result, self.added = ready, result, []

    def add(self, stamp_ns, p_V_G, p_E_G, sigma_m=(1.0, 1.0, 2.0)):
        self.added.append((stamp_ns, p_V_G, p_E_G, sigma_m))

    def ready(self):
        return self._ready

    def solve(self):
        if isinstance(self._result, Exception):
            raise self._result
        return self._result


def test_align_adds_the_pair_and_reads_the_solver():
    p, z, s = np.zeros(3), np.ones(3), np.full(3, 2.0)
    c: Counter[str] = Counter()
    a = _Aligner(False, "never")
    assert align(a, 5, p, z, s, c) is None and a.added == [(5, p, z, s)]
    assert c == {"gps_init": 1}
    sol = object()
    assert align(_Aligner(True, sol), 5, p, z, s, c) is sol and c == {"gps_init": 2}
    assert align(_Aligner(True, AlignmentDeferred("later")), 5, p, z, s, c) is None
    assert c == {"gps_init": 3, Skip.ALIGNMENT_DEFERRED.value: 1}
    assert align(_Aligner(True, AlignmentError("collinear")), 5, p, z, s, c) is None
    assert c == {"gps_init": 4, "alignment_deferred": 1, "alignment_failed": 1}


def test_fix_covariance_falls_back_to_the_config():
    good = np.array([[4.0, 0.5, 0.0], [0.5, 9.0, 0.0], [0.0, 0.0, 16.0]])
    C, from_cfg = fix_covariance(_fix(good), "fix", (1.0, 2.0, 3.0))
    assert not from_cfg and np.array_equal(C, good)
    asym = good.copy()
    asym[0, 1] = 0.7  # symmetrized
    C, _ = fix_covariance(_fix(asym), "fix", (1.0, 2.0, 3.0))
    assert C[0, 1] == C[1, 0] == pytest.approx(0.6)
    cfg = np.diag([1.0, 4.0, 9.0])
    for bad in (np.full((3, 3), np.nan), -np.eye(3), np.zeros((3, 3))):
        C, from_cfg = fix_covariance(_fix(bad), "fix", (1.0, 2.0, 3.0))
        assert from_cfg and np.array_equal(C, cfg)
    C, from_cfg = fix_covariance(_fix(good), "config", (1.0, 2.0, 3.0))
    assert from_cfg and np.array_equal(C, cfg)


# --------------------------------------------------------------------------- gate, noise
def test_gate_is_loosened_in_the_nonlinear_regime_only():
    pol = GpsPolicy(PARAMS)
    g = pol.gate(None, 1e6, 1e-3)  # extrinsic not estimated: never loosened
    assert g.prob == 0.95 and not g.nonlinear and g.robust
    assert g.threshold == pytest.approx(chi2.ppf(0.95, 3)) and g.threshold == pytest.approx(
        7.8147, abs=1e-4
    )
    # chord at 3 sigma: 0.5 (3 * 0.1)² * 100 m = 4.5 m against k * sigma_ref
    assert nonlinear_regime(0.1, 100.0, 4.4, 1.0) and not nonlinear_regime(0.1, 100.0, 4.6, 1.0)
    nl = pol.gate(0.1, 100.0, 4.4)
    assert nl.nonlinear and nl.prob == 0.9999 and nl.robust
    assert nl.threshold == pytest.approx(chi2.ppf(0.9999, 3))
    assert not pol.gate(0.1, 100.0, 4.6).nonlinear
    # a looser gate_nonlinearity moves the boundary
    assert not GpsPolicy(replace(PARAMS, gate_nonlinearity=2.0)).gate(0.1, 100.0, 4.4).nonlinear
    # a nonlinear gate of probability 1 is no gate and no robust loss
    off = GpsPolicy(replace(PARAMS, nonlinear_chi2_prob=1.0)).gate(0.1, 100.0, 4.4)
    assert off.prob is None and off.threshold == math.inf and not off.robust
    # chi2_prob 1 turns the normal gate off (the MSCKF still passes the probability on)
    g1 = GpsPolicy(replace(PARAMS, chi2_prob=1.0)).gate(None, 0.0, 0.0)
    assert g1.prob == 1.0 and g1.threshold == math.inf and not g1.robust


def test_second_order_noise_only_for_an_estimated_extrinsic():
    pol = GpsPolicy(PARAMS)
    assert pol.second_order(True) and not pol.second_order(False)
    assert not GpsPolicy(replace(PARAMS, second_order=False)).second_order(True)


def test_outcome_of_a_fix():
    pol = GpsPolicy(PARAMS)
    g = pol.gate(None, 0.0, 0.0)
    thr = g.threshold
    assert pol.classify(thr * 1.0001, g) is Outcome.REJECTED
    assert pol.classify(float("nan"), g) is Outcome.REJECTED
    assert pol.classify(thr, g) is Outcome.DOWNWEIGHTED  # inside, beyond 2.5² = 6.25
    assert pol.classify(6.3, g) is Outcome.DOWNWEIGHTED
    assert pol.classify(6.2, g) is Outcome.INLIER
    # without a robust loss (the MSCKF) a fix inside the gate is an inlier
    assert GpsPolicy(replace(PARAMS, robust_k=None)).classify(7.0, g) is Outcome.INLIER
    # an ungated fix is never down-weighted (its residual is the linearization's)
    ungated = GpsPolicy(replace(PARAMS, nonlinear_chi2_prob=1.0)).gate(0.1, 100.0, 4.4)
    assert pol.classify(1e6, ungated) is Outcome.INLIER


def test_bias_sigma_is_capped_by_the_largest_recent_report():
    pol = GpsPolicy(PARAMS)
    cfg, cur = np.array([10.0, 10.0, 12.0]), np.array([7.0, 7.0, 7.0])
    pol.note_fix(0, np.array([1.0, 1.0, 3.0]))
    pol.note_fix(10 * S, np.array([0.5, 0.5, 1.0]))
    # the largest report of the last 120 s, per axis, never more than the configured sigma
    np.testing.assert_array_equal(
        pol.bias_sigma(cfg, cur, 10 * S, np.array([0.5, 20.0, 1.0])), [1.0, 10.0, 3.0]
    )
    np.testing.assert_array_equal(
        pol.bias_sigma(cfg, cur, 200 * S, np.array([0.5, 0.5, 1.0])), [0.5, 0.5, 1.0]
    )  # the old reports are out
    off = GpsPolicy(replace(PARAMS, bias_cap=False))
    off.note_fix(0, np.ones(3))
    assert off.bias_sigma(cfg, cur, 0, np.ones(3)) is cur


def test_status_settling_and_stale():
    pol = GpsPolicy(PARAMS)
    assert pol.settling(4 * S, 0) and not pol.settling(5 * S, 0) and not pol.settling(1, None)
    assert not pol.stale(10 * S, 0, None) and pol.stale(10 * S + 1, 0, None)
    assert pol.stale(11 * S, None, 0)  # from the initialization
    assert not pol.stale(11 * S, 5 * S, 0) and not pol.stale(100 * S, None, None)


# --------------------------------------------------------------------------- streaks
def test_a_streak_needs_both_its_span_and_its_count():
    pol = GpsPolicy(PARAMS)  # 3 bad fixes over at least 2 s
    r = np.array([1.0, 0.0, 0.0])
    assert pol.record(0, Outcome.REJECTED, residual=r) is None
    assert pol.record(1 * S, Outcome.DOWNWEIGHTED, residual=3 * r) is None
    st = pol.record(2 * S, Outcome.REJECTED, residual=2 * r)
    assert st is not None and st.n == 3 and st.span_s == pytest.approx(2.0)
    assert st.mean_residual_m == pytest.approx(2.0)
    assert pol.longest_streak == 3
    # the count restarts after it
    assert pol.record(3 * S, Outcome.REJECTED) is None
    # many bad fixes within a short span are no streak; an inlier breaks one
    pol = GpsPolicy(PARAMS)
    for t in range(10):
        assert pol.record(t * S // 10, Outcome.REJECTED) is None
    assert pol.record(1 * S, Outcome.INLIER) is None
    assert pol.record(2 * S, Outcome.REJECTED) is None
    assert pol.record(3 * S, Outcome.REJECTED) is None  # span 1 s since the inlier
    assert pol.record(4 * S, Outcome.REJECTED) is not None
    # without recovery the streak is counted, never called
    off = GpsPolicy(replace(PARAMS, recovery=False))
    for t in range(20):
        assert off.record(t * S, Outcome.REJECTED) is None
    assert off.longest_streak == 20


def _pairs(R_E_V: np.ndarray, p_E_V: np.ndarray, t0_s: float, n: int, step_m: float = 5.0):
    """Bad fixes along a straight then curved path in V, placed in E by (R_E_V, p_E_V)."""
    out = []
    for i in range(n):
        a = 0.05 * i
        p_V = np.array([step_m * i, 20.0 * (1 - math.cos(a)), 0.0])
        z = R_E_V @ p_V + p_E_V
        out.append((int((t0_s + i) * S), p_V, z, np.ones(3)))
    return out


def test_recovery_realigns_on_the_newest_half_of_the_streak():
    """The older half of the streak straddles the fault (here: fixes of another heading);
    the re-alignment uses the newest half only and recovers the turn of the extrinsic."""
    pol = GpsPolicy(replace(PARAMS, streak_s=39.0, streak_min=40))
    R_true, p_true = rot_z(math.radians(30.0)), np.array([3.0, -2.0, 0.0])
    old = _pairs(rot_z(math.radians(-40.0)), p_true, 0.0, 20)
    new = _pairs(R_true, p_true, 20.0, 20)
    fired = [pol.record(q[0], Outcome.REJECTED, q) for q in old + new]
    assert fired[-1] is not None and not any(fired[:-1])
    plan = pol.recovery_plan(np.eye(3), np.zeros(3), realign=True)
    re = plan.realignment
    assert re is not None and re.n == 20
    assert math.degrees(re.dyaw_rad) == pytest.approx(30.0, abs=1e-6)
    np.testing.assert_allclose(re.p_E_V, p_true, atol=1e-6)
    assert plan.extrinsic_sigma_rad == pytest.approx(max(re.yaw_sigma_rad, math.radians(1.0)))
    assert plan.position_sigma_m == 5.0
    # the fixes were used up: the next recovery has none to realign on
    assert pol.recovery_plan(np.eye(3), np.zeros(3), realign=True).realignment is None


def test_recovery_without_realignment_and_the_residual():
    pol = GpsPolicy(replace(PARAMS, streak_s=30.0, streak_min=30))
    for q in _pairs(rot_z(0.5), np.zeros(3), 0.0, 40):
        pol.record(q[0], Outcome.REJECTED, q)
    plan = pol.recovery_plan(np.eye(3), np.zeros(3), realign=False, residual_m=12.0)
    assert plan.realignment is None
    assert plan.extrinsic_sigma_rad == pytest.approx(math.radians(10.0))
    assert plan.position_sigma_m == 5.0  # the smoother's rule
    msckf_like = GpsPolicy(replace(PARAMS, recovery_sigma_from_residual=True))
    assert (
        msckf_like.recovery_plan(None, None, realign=True, residual_m=12.0).position_sigma_m == 12.0
    )  # the MSCKF's: the mean residual
    assert (
        msckf_like.recovery_plan(None, None, realign=True, residual_m=1.0).position_sigma_m == 5.0
    )


def test_a_pending_recovery_keeps_the_streaks_fixes():
    """A streak called while its recovery waits for the next keyframe (the smoother): the
    fixes of a new streak join the kept ones instead of replacing them."""

    def after(pending: bool):
        pol = GpsPolicy(replace(PARAMS, streak_s=20.0, streak_min=24))
        fired = [
            pol.record(q[0], Outcome.REJECTED, q) for q in _pairs(rot_z(0.5), np.zeros(3), 0.0, 24)
        ]
        assert fired[-1] is not None and not any(fired[:-1])
        q = _pairs(rot_z(0.5), np.zeros(3), 24.0, 1)[0]
        pol.record(q[0], Outcome.REJECTED, q, recovery_pending=pending)
        return pol.recovery_plan(np.eye(3), np.zeros(3), realign=True).realignment

    assert after(False) is None  # one fix: nothing to fit
    kept = after(True)
    assert kept is not None and math.degrees(kept.dyaw_rad) == pytest.approx(
        math.degrees(0.5), abs=1e-6
    )


# --------------------------------------------------------------------------- the two configs
def test_each_back_end_maps_its_keys_onto_the_policy():
    rec = RecoveryConfig(
        pose_sigma_m=7.0, streak_s=33.0, streak_min_rejects=4, settle_s=2.5, yaw_sigma_deg=6.0
    )

    def recovery_of(p):
        return (p.recovery_sigma_m, p.streak_s, p.streak_min, p.settle_s, p.recovery_yaw_sigma_deg)

    m = msckf_params(MsckfConfig(recovery=rec))
    assert recovery_of(m) == (7.0, 33.0, 4, 2.5, 6.0)
    assert m.robust_k is None and m.recovery_sigma_from_residual and m.recovery
    pytest.importorskip("gtsam")
    from gpsvwo.backends.smoother.gps import policy_params as smoother_params

    s = smoother_params(SmootherConfig(gps_robust_k=3.0, recovery=rec))
    assert recovery_of(s) == (7.0, 33.0, 4, 2.5, 6.0)
    assert s.robust_k == 3.0 and not s.recovery_sigma_from_residual and s.recovery
    assert not smoother_params(SmootherConfig(recovery=RecoveryConfig(streak_s=0.0))).recovery
    # the bias cap needs a modelled bias
    assert not smoother_params(
        SmootherConfig(gps=GpsConfig(bias=GpsBiasConfig(tau_s=0.0)))
    ).bias_cap
    assert not msckf_params(MsckfConfig(gps=GpsConfig(bias=GpsBiasConfig(tau_s=0.0)))).bias_cap
