"""Observability analysis of GPS-VWO (issue 8): symbolic Lie derivatives vs stacked H·Φ."""

from __future__ import annotations

import argparse
import json
import sys
from dataclasses import replace

import numpy as np
import pytest

from gpsvwo.errors import ConfigError, GpsvwoError
from gpsvwo.geometry import so3_exp, so3_retract
from gpsvwo.observability import (
    Case,
    ObservabilityAccumulator,
    ObservabilityReport,
    analyze_information,
    appendix_riccati,
    numeric_analysis,
    random_params,
    random_state,
    simulate_linearized,
    symbolic_analysis,
)
from gpsvwo.observability.empirical import (
    camera_jacobian,
    covariance_study,
    gps_jacobian,
    propagation_jacobian,
)
from gpsvwo.observability.model import SystemState, evaluation_state
from gpsvwo.observability.naming import orthonormal_basis
from gpsvwo.testing import numerical_jacobian

pytest.importorskip("sympy")

ONE_DOF = ("yaw", "pitch", "roll")
ALL = (*ONE_DOF, "3dof")


def ext_block(par: str) -> str:
    return "theta_E_V" if par == "3dof" else f"{par}_E_V"


def sym(par: str, **kw: object) -> ObservabilityReport:
    return symbolic_analysis(Case(par, **kw), seed=1)  # type: ignore[arg-type]


def num(par: str, **kw: object) -> ObservabilityReport:
    return numeric_analysis(Case(par, **kw), seed=1)  # type: ignore[arg-type]


def has(report: ObservabilityReport, text: str) -> bool:
    return any(text in d for d in report.named_directions)


def same_subspace(A: np.ndarray, B: np.ndarray, tol: float = 1e-6) -> bool:
    """Whether the row spaces of A and B coincide (all principal angles ~ 0)."""
    Qa, Qb = orthonormal_basis(A.T), orthonormal_basis(B.T)
    if Qa.shape[1] != Qb.shape[1]:
        return False
    if Qa.shape[1] == 0:
        return True
    s = np.linalg.svd(Qa.T @ Qb, compute_uv=False)
    return bool(np.all(s > 1.0 - tol))


# --------------------------------------------------------------------------- the paper's claims
@pytest.mark.parametrize("par", ALL)
@pytest.mark.parametrize("lever", [False, True])
def test_p_E_V_is_unobservable_with_V_free(par, lever):
    for rep in (sym(par, lever_arm=lever), num(par, lever_arm=lever)):
        assert rep.unobservable_dof("p_E_V") == 3
        assert has(rep, "translation of V (3 DoF)")


@pytest.mark.parametrize("lever", [False, True])
def test_3dof_rotation_is_unobservable_with_V_free(lever):
    for rep in (sym("3dof", lever_arm=lever), num("3dof", lever_arm=lever)):
        assert rep.nullity == 6
        assert rep.unobservable_dof("theta_E_V") == 3
        assert has(rep, "rotation of V about its origin (3 DoF")


@pytest.mark.parametrize("par", ONE_DOF)
def test_1dof_rotation_is_unobservable_with_V_free_jointly_with_the_gauge_of_V(par):
    # Not the paper's conclusion: with no prior on V, the active angle and the rotation of V
    # about the same axis can trade off exactly (rank 10 of 14, nullity 4).
    rep = sym(par)
    assert (rep.rank, rep.dim) == (10, 14)
    assert rep.unobservable_dof(ext_block(par)) == 1
    assert has(rep, f"global {par} of V jointly with the {par} of E_V (1 DoF)")
    assert rep.unobservable_dof("theta_V_O") == 1  # only that one axis of V is free
    assert num(par).nullity == 4
    if par == "yaw":
        assert has(rep, "E-up")


@pytest.mark.parametrize("par", ALL)
def test_anchoring_V_makes_everything_observable_under_general_motion(par):
    for lever in (False, True):
        assert sym(par, lever_arm=lever, anchored=True).full_rank
        assert num(par, lever_arm=lever, anchored=True).full_rank


def test_free_V_observes_exactly_the_E_frame_quantities():
    # rank 10 everywhere: E-pose of O (6) + feature in E (3) + the quaternion norm (1)
    for par in ALL:
        assert sym(par).rank == 10
        assert sym(par, estimate_translation=False).rank == 10
    # with p_E_V known, only the rotation gauge that the extrinsic absorbs remains
    assert sym("yaw", estimate_translation=False).nullity == 1
    assert sym("3dof", estimate_translation=False).nullity == 3


# --------------------------------------------------------------------------- degenerate motions
@pytest.mark.parametrize("par", ["yaw", "3dof"])
@pytest.mark.parametrize("lever", [False, True])
def test_straight_line_loses_the_rotation_about_the_line_through_the_antenna(par, lever):
    general = num(par, lever_arm=lever)
    for rep in (sym(par, lever_arm=lever, motion="straight"),
                num(par, lever_arm=lever, motion="straight")):
        assert rep.nullity == general.nullity + 1
        assert has(rep, "about the GPS antenna (1 DoF")
        assert has(rep, "the direction of motion")


@pytest.mark.parametrize("par", ["yaw", "3dof"])
def test_standing_still_loses_the_vehicle_orientation(par):
    general = num(par)
    for rep in (sym(par, motion="still"), num(par, motion="still")):
        assert rep.nullity == general.nullity + 3
        assert has(rep, "rotation of the vehicle and the features about the GPS antenna "
                        "(3 DoF, about every axis)")


def test_degenerate_motions_with_V_anchored():
    # 1-DoF: a straight line is enough; standing still the angle trades with p_E_V
    for par in ONE_DOF:
        assert num(par, anchored=True, motion="straight").full_rank
        still = num(par, anchored=True, motion="still")
        assert still.nullity == 1
        assert has(still, f"{par} of E_V about the GPS antenna (1 DoF")
    # 3-DoF: the rotation about the direction of travel is lost (the Appendix's case)
    for rep in (sym("3dof", anchored=True, motion="straight"),
                num("3dof", anchored=True, motion="straight")):
        assert rep.nullity == 1
        assert has(rep, "rotation of E_V about the GPS antenna (1 DoF")
        assert has(rep, "the direction of motion")
    assert sym("3dof", anchored=True, motion="still").nullity == 3


def test_roll_is_lost_on_a_straight_drive_from_the_start_even_with_V_anchored():
    # V = O at the start: driving straight ahead moves along V's x axis, which is the roll
    # axis of R_E_V = Rz Ry Rx(roll). A generic state does not show this (see above).
    for rep in (symbolic_analysis(Case("roll", anchored=True, motion="straight"), seed=1,
                                  state_kind="start"),
                numeric_analysis(Case("roll", anchored=True, motion="straight"), seed=1,
                                 state_kind="start")):
        assert rep.nullity == 1
        assert has(rep, "roll of E_V about the GPS antenna (1 DoF")
        assert has(rep, "the direction of motion")
    for par in ("yaw", "pitch"):
        assert numeric_analysis(Case(par, anchored=True, motion="straight"), seed=1,
                                state_kind="start").full_rank
    # after a turn (a generic heading in V) roll is observable on a straight line again
    assert numeric_analysis(Case("roll", anchored=True, motion="straight"), seed=1,
                            state_kind="vehicle").full_rank


def test_pixel_camera_standing_still_also_loses_the_feature_depths():
    rep = numeric_analysis(Case("yaw", motion="still"), seed=2, n_features=3, camera="pixel")
    assert rep.nullity == 7 + 3
    assert sum("depth of p_f" in d for d in rep.named_directions) == 3
    assert numeric_analysis(Case("yaw"), seed=2, camera="pixel").nullity == 4


def test_full_twist_gives_the_same_nullspace_numerically():
    for par in ("yaw", "3dof"):
        assert num(par, twist="full").nullity == num(par).nullity
        assert num(par, twist="full", anchored=True).full_rank


# --------------------------------------------------------------------------- agreement
CASES = [(p, lev, anch, mot) for p in ALL for lev in (False, True) for anch in (False, True)
         for mot in ("general", "straight", "still")
         if lev is False or mot == "general"]


@pytest.mark.parametrize("par,lever,anchored,motion", CASES)
def test_symbolic_and_numeric_agree_on_rank_and_nullspace(par, lever, anchored, motion):
    case = Case(par, lever_arm=lever, anchored=anchored, motion=motion)
    rng = np.random.default_rng(7)
    params = random_params(rng, lever)
    state = random_state(rng, params, 1)
    s = symbolic_analysis(case, state=state, params=params)
    n = numeric_analysis(case, state=state, params=params)
    assert s.nullity == n.nullity
    assert s.tangent_blocks == n.tangent_blocks
    assert same_subspace(s.tangent_nullspace, n.tangent_nullspace)
    assert [d.split(" (")[0] for d in s.named_directions] == \
        [d.split(" (")[0] for d in n.named_directions]
    assert s.gap() > 1e6 and n.gap() > 1e6


def test_the_numeric_rank_does_not_depend_on_the_seed():
    for seed in range(3):
        assert numeric_analysis(Case("yaw"), seed=seed).nullity == 4
        assert numeric_analysis(Case("pitch", anchored=True), seed=seed).full_rank


def test_symbolic_lie_orders_stop_when_the_rank_stops_growing():
    rep = sym("yaw")
    assert rep.details["lie_orders"].startswith("0..3")
    assert "[7, 9, 10, 10]" in rep.details["lie_orders"]


# --------------------------------------------------------------------------- Jacobians
@pytest.fixture()
def setup():
    rng = np.random.default_rng(3)
    params = random_params(rng, True)
    state = random_state(rng, params, 2)
    return params, state


def _perturbed(case, state, dx):
    """State perturbed in tangent coordinates (θ_V_O, p_V_O, p_f..., ext, p_E_V)."""
    F = state.n_features
    R = so3_retract(state.R_V_O, dx[0:3])
    p = state.p_V_O + dx[3:6]
    f = state.p_V_f + dx[6:6 + 3 * F].reshape(F, 3)
    j = 6 + 3 * F
    ypr = state.ypr_E_V.copy()
    R_E_V = state.R_E_V
    if case.parameterization.value == "3dof":
        R_E_V = so3_retract(R_E_V, dx[j:j + 3])
        j += 3
    else:
        ypr[case.parameterization.angle_index] += dx[j]
        j += 1
    pev = state.p_E_V + (dx[j:j + 3] if case.estimate_translation else 0.0)
    return R, p, f, ypr, R_E_V, pev


@pytest.mark.parametrize("par", ALL)
def test_gps_jacobian_matches_central_differences(setup, par):
    params, state = setup
    case = Case(par, lever_arm=True)
    n = 6 + 3 * state.n_features + case.parameterization.dof + 3

    def h(dx):
        R, p, _, ypr, R_E_V, pev = _perturbed(case, state, dx)
        if par != "3dof":
            from gpsvwo.geometry import rot_from_ypr
            R_E_V = rot_from_ypr(*ypr)
        return pev + R_E_V @ (p + R @ params.p_O_G)

    H_num = numerical_jacobian(h, np.zeros(n))
    H = gps_jacobian(case, state.R_V_O, state.p_V_O, state, params)
    np.testing.assert_allclose(H, H_num, atol=1e-6)


@pytest.mark.parametrize("camera", ["point", "pixel"])
def test_camera_jacobian_matches_central_differences(setup, camera):
    params, state = setup
    case = Case("yaw")
    n = 6 + 3 * state.n_features + 1 + 3

    def h(dx):
        R, p, f, *_ = _perturbed(case, state, dx)
        out = []
        for fi in f:
            c = params.R_C_O @ R.T @ (fi - p) + params.p_C_O
            out.append(c if camera == "point" else c[:2] / c[2])
        return np.concatenate(out)

    H_num = numerical_jacobian(h, np.zeros(n))
    H = camera_jacobian(case, state.R_V_O, state.p_V_O, state, params, camera)
    np.testing.assert_allclose(H, H_num, atol=1e-6)


def test_propagation_jacobian_matches_central_differences(setup):
    _, state = setup
    case = Case("yaw")
    F = state.n_features
    n = 6 + 3 * F + 4
    w, v, dt = np.array([0.1, -0.2, 0.3]), np.array([5.0, 0.3, -0.1]), 0.5

    def step(dx):
        R, p, *_ = _perturbed(case, state, dx)
        R1, p1 = R @ so3_exp(w * dt), p + R @ v * dt
        R1_hat = state.R_V_O @ so3_exp(w * dt)
        from gpsvwo.geometry import so3_local
        return np.concatenate([so3_local(R1_hat, R1), p1 - (state.p_V_O + state.R_V_O @ v * dt)])

    J = numerical_jacobian(step, np.zeros(n))
    Phi = propagation_jacobian(case, F, state.R_V_O, w, v, dt)
    np.testing.assert_allclose(Phi[:6], J, atol=1e-6)


# --------------------------------------------------------------------------- generic API
def test_analyze_information_accepts_jacobians_and_information_matrices():
    win = simulate_linearized(Case("yaw"), seed=4)
    blocks = [(b.name, b.dim) for b in win.layout.blocks]
    a = analyze_information(win.O, blocks)
    b = analyze_information(win.O.T @ win.O, blocks, tol=1e-7)
    assert a.nullity == b.nullity == 4
    assert b.details["matrix"].startswith("information")
    assert same_subspace(a.nullspace, b.nullspace, tol=1e-4)
    # without a layout: named by blocks; p_f appears in every gauge direction
    assert all("joint direction" in d for d in a.named_directions)
    assert a.unobservable_dof("p_E_V") == 3
    # with the layout: named by generators
    c = analyze_information(win.O, blocks, layout=win.layout)
    assert has(c, "global yaw of V jointly with the yaw of E_V")


def test_analyze_information_names_a_single_unobservable_block():
    H = np.hstack([np.eye(3), np.zeros((3, 2))])
    rep = analyze_information(H, [("a", 3), ("b", 2)])
    assert (rep.rank, rep.dim, rep.nullity) == (3, 5, 2)
    assert rep.named_directions == ("b alone (2 of 2 DoF)",)
    assert rep.block_unobservable == (("a", 0, 3), ("b", 2, 2))


def test_analyze_information_rejects_bad_input():
    with pytest.raises(ConfigError):
        analyze_information(np.eye(3), [("a", 2)])
    with pytest.raises(GpsvwoError):
        analyze_information(np.full((2, 2), np.nan), [("a", 2)])
    with pytest.raises(ConfigError):
        analyze_information(np.eye(2), [("a", 2)], tol=2.0)


def test_accumulator_stacks_H_Phi():
    acc = ObservabilityAccumulator(2)
    acc.measure(np.array([[1.0, 0.0]]))
    acc.propagate(np.array([[1.0, 1.0], [0.0, 1.0]]))  # x1 += x2
    acc.measure(np.array([[1.0, 0.0]]))
    np.testing.assert_allclose(acc.matrix(), [[1.0, 0.0], [1.0, 1.0]])
    with pytest.raises(ConfigError):
        acc.measure(np.eye(3))


def test_report_is_frozen_and_serializes():
    rep = sym("yaw")
    with pytest.raises(AttributeError):
        rep.rank = 3  # type: ignore[misc]
    with pytest.raises(ValueError):
        rep.nullspace[0, 0] = 1.0
    d = json.loads(json.dumps(rep.to_json_dict()))
    assert d["rank"] == 10 and d["dim"] == 14 and d["nullity"] == 4
    assert len(d["nullspace"]) == 4 and len(d["nullspace"][0]) == 14
    text = rep.format_text()
    assert "rank 10 of state dimension 14" in text and "global yaw of V" in text


# --------------------------------------------------------------------------- noise and Appendix
def test_appendix_riccati_the_unobservable_direction_keeps_its_prior():
    t, P, P_closed = appendix_riccati(vx=3.0, vy=4.0, p0=1.0, t_end=20.0, n_steps=2000)
    np.testing.assert_allclose(P, P_closed, atol=1e-7)
    n = np.array([3.0, 4.0, 0.0]) / 5.0  # rotation about the direction of travel
    assert n @ P[-1] @ n == pytest.approx(1.0, abs=1e-9)  # unobservable: stays at the prior
    assert P[-1, 2, 2] < 1e-4  # the z-axis (yaw) component converges to zero
    # the x and y components do not: 0.36 and 0.64 of the prior (= n_x², n_y²)
    assert P[-1, 0, 0] == pytest.approx(0.36, abs=1e-3)
    assert P[-1, 1, 1] == pytest.approx(0.64, abs=1e-3)


def test_covariance_study_extrinsic_converges_only_with_V_anchored():
    free = covariance_study(Case("yaw"), duration=60.0)
    anch = covariance_study(Case("yaw", anchored=True), duration=60.0)
    assert free.sigma_ext[-1, 0] == pytest.approx(0.5, rel=1e-3)  # the prior
    assert np.degrees(anch.sigma_ext[-1, 0]) < 1.0
    # either way the heading in E (what GPS-VWO outputs) is well determined
    assert np.degrees(free.sigma_heading_E[-1]) < 1.0
    straight = covariance_study(Case("3dof", anchored=True, motion="straight"), duration=60.0)
    assert straight.sigma_ext[-1, 0] == pytest.approx(0.5, rel=1e-3)  # about the travel axis
    assert np.degrees(straight.sigma_ext[-1, 1:]).max() < 1.0


# --------------------------------------------------------------------------- command and extras
def _args(*argv: str) -> argparse.Namespace:
    from gpsvwo.commands import observability as observability_command

    p = argparse.ArgumentParser()
    observability_command.add_arguments(p)
    return p.parse_args(list(argv))


def test_command_prints_rank_dimension_and_directions(capsys):
    from gpsvwo.commands.observability import run

    assert run(_args("--parameterization", "yaw")) == 0
    out = capsys.readouterr().out
    assert "rank 10 of state dimension 14" in out and "translation of V" in out
    assert run(_args("--parameterization", "3dof", "--anchored", "--method", "numeric",
                     "--json")) == 0
    d = json.loads(capsys.readouterr().out)
    assert d["nullity"] == 0 and d["method"] == "numeric"
    assert run(_args("--method", "numeric", "--table", "--lever-arm")) == 0
    out = capsys.readouterr().out
    assert out.count("\n") > 48 and "3dof" in out


def test_missing_sympy_gives_a_clear_error(monkeypatch):
    from gpsvwo.observability.symbolic import MissingDependencyError, require_sympy

    monkeypatch.setitem(sys.modules, "sympy", None)
    with pytest.raises(MissingDependencyError, match=r"pip install 'gpsvwo\[analysis\]'"):
        require_sympy()


def test_case_validation():
    with pytest.raises(ConfigError, match="parameterization"):
        Case("6dof")  # type: ignore[arg-type]
    with pytest.raises(ConfigError, match="motion"):
        Case("yaw", motion="circle")  # type: ignore[arg-type]
    st = random_state(np.random.default_rng(0), random_params(np.random.default_rng(0), False))
    assert isinstance(replace(st, p_V_f=st.p_V_f[:1]), SystemState)
    params = random_params(np.random.default_rng(0), False)
    start = evaluation_state("start", np.random.default_rng(0), params, 2)
    np.testing.assert_allclose(start.R_V_O, np.eye(3))
    np.testing.assert_allclose(start.p_V_O, 0.0)
    veh = evaluation_state("vehicle", np.random.default_rng(0), params, 2)
    assert veh.p_V_O[2] == 0.0 and abs(veh.R_V_O[2, 2] - 1.0) < 1e-12
    # the features stay in front of the camera
    for f in veh.p_V_f:
        assert (params.R_C_O @ veh.R_V_O.T @ (f - veh.p_V_O) + params.p_C_O)[2] > 3.0
    with pytest.raises(ConfigError, match="state"):
        evaluation_state("moon", np.random.default_rng(0), params)
