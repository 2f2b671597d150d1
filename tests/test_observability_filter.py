"""The empirical observability check on the running MSCKF (issue 8, item 2)."""

from __future__ import annotations

import argparse
import json
from collections.abc import Iterator

import numpy as np
import pytest
from scipy.linalg import subspace_angles

from gpsvwo.backends.msckf import MsckfBackend
from gpsvwo.blas import single_threaded_blas
from gpsvwo.commands.observability import MsckfProbe, filter_check_drive, msckf_filter_check
from gpsvwo.geometry import ypr_from_rot
from gpsvwo.observability.filter_check import (
    FilterCheck,
    analyze_filter_covariance,
    information_added,
    run_filter_check,
)
from gpsvwo.testing import ulp_tolerance
from gpsvwo.testing.drive import SynthConfig, make_drive

ALL = ("yaw", "pitch", "roll", "3dof")
G1 = "jointly with the {0} of E_V (1 DoF)"  # the global angle of V traded with the extrinsic's
G3 = "rotation of V about its origin (3 DoF"
B = "rotation of the vehicle and the features about the GPS antenna ({0} DoF"


@pytest.fixture(scope="module", autouse=True)
def _one_blas_thread() -> Iterator[None]:
    with single_threaded_blas():
        yield


def check(par: str, anchored: bool, motion: str = "general", **kw: object) -> FilterCheck:
    kw.setdefault("camera", False)  # the camera only constrains relative motion (tested below)
    kw.setdefault("duration_s", 30.0)
    return msckf_filter_check(par, anchored=anchored, motion=motion, **kw)  # type: ignore[arg-type]


def dof(par: str) -> int:
    return 3 if par == "3dof" else 1


def ext(par: str) -> str:
    return "theta_E_V" if par == "3dof" else f"{par}_E_V"


def has(c: FilterCheck, text: str) -> bool:
    return any(text in d for d in c.report.named_directions)


# --------------------------------------------------------------------------- the method
def test_information_added_recovers_HtRH_across_scales(seeded_rng):
    """Linear-Gaussian: P_post⁻¹ - P_prior⁻¹ = Hᵀ R⁻¹ H, with variances from 1e-12 to 1e6."""
    n = 7
    P0 = np.diag([1e2, 1e2, 1e2, 1e6, 1e6, 1e6, 3e-2])
    H = seeded_rng.normal(size=(12, n))
    H[:, 6] = -H[:, 2]  # the combination x2 + x6 is unobservable
    Rn = np.diag(seeded_rng.uniform(0.5, 2.0, 12))
    info = H.T @ np.linalg.solve(Rn, H)
    P1 = np.linalg.inv(np.linalg.inv(P0) + info)
    got = information_added(P0, P1)
    assert np.allclose(got, info, rtol=1e-6, atol=1e-6 * np.abs(info).max())
    # anchored: a 1e-12 prior on the first six; the extrinsic block keeps its precision
    Pa = np.diag([1e-12] * 6 + [3e-2])
    P1a = np.linalg.inv(np.linalg.inv(Pa) + info)
    e = slice(6, 7)
    assert information_added(Pa[e, e], P1a[e, e])[0, 0] == pytest.approx(info[6, 6], rel=1e-6)


def test_analysis_names_the_gauge_of_a_linear_model():
    """The generator of G1 in (θ0, p0, yaw) at V = O is (e_z, 0, -1): remove it from I."""
    v = np.array([0.0, 0.0, 1.0, 0.0, 0.0, 0.0, -1.0]) / np.sqrt(2.0)
    rng = np.random.default_rng(3)
    A = rng.normal(size=(20, 7))
    A -= np.outer(A @ v, v)
    P0 = np.diag([100.0] * 3 + [1e6] * 3 + [0.03])
    P1 = np.linalg.inv(np.linalg.inv(P0) + A.T @ A)
    c = analyze_filter_covariance(P0, P1, parameterization="yaw", anchored=False,
                                  R_E_V=np.eye(3), ypr_E_V=np.zeros(3), p_O_G=np.zeros(3))
    assert c.report.nullity == 1 and has(c, G1.format("yaw"))
    assert c.null_information_ratio == pytest.approx([1.0], abs=1e-9)


def test_the_anchor_copy_changes_nothing_in_the_filter():
    """Same drive with and without the anchor block: same estimates, same covariance."""
    drive = filter_check_drive("general", duration_s=12.0, noise=True, seed=4)
    probe = MsckfProbe(drive.calibration, "yaw", anchored=True, R_E_V=drive.R_E_V,
                       p_E_V=drive.p_E_V, origin=drive.origin)
    plain = MsckfBackend(drive.calibration, probe.config, origin=drive.origin,
                         initial_extrinsic=(drive.R_E_V, drive.p_E_V))
    c = run_filter_check(probe, drive.events, parameterization="yaw", anchored=True,
                         p_O_G=drive.calibration.p_O_G)
    for ev in drive.events:
        plain.process(ev)
    a, b = probe.backend.estimate(), plain.estimate()
    assert a is not None and b is not None
    assert np.allclose(a.T_E_O, b.T_E_O, atol=1e-9)
    assert np.allclose(a.covariance, b.covariance, rtol=1e-7, atol=ulp_tolerance(b.covariance))
    na, nb = probe.backend.nees_inputs(), plain.nees_inputs()
    assert na is not None and nb is not None
    assert np.allclose(na.P_pose_ext, nb.P_pose_ext, rtol=1e-7, atol=ulp_tolerance(nb.P_pose_ext))
    assert probe.backend.diagnostics()["visual_updates"] > 20  # the camera was on
    assert c.report.full_rank


# --------------------------------------------------------------------------- the findings
@pytest.mark.parametrize("par", ALL)
def test_v_free_the_gauge_keeps_its_prior(par):
    """V free: yaw (pitch, roll) of V jointly with that of E_V; all three axes for 3-DoF."""
    c = check(par, anchored=False)
    D = dof(par)
    assert c.report.nullity == D and c.report.dim == 6 + D
    assert has(c, G3) if par == "3dof" else has(c, G1.format(par))
    assert c.report.unobservable_dof(ext(par)) == D
    assert c.report.unobservable_dof("p_V_O") == 0  # p_E_V fixed: no translation gauge
    assert c.report.gap() > 1e4
    assert c.null_information_ratio == pytest.approx(np.ones(D), abs=1e-6)
    assert np.all(c.ext_variance_ratio > 0.999)  # the extrinsic stays at its prior
    assert np.all(np.abs(c.ext_error_deg) < 1e-6)  # noise-free: the estimate stays at truth


@pytest.mark.parametrize("par", ALL)
def test_v_anchored_the_extrinsic_is_learnt(par):
    c = check(par, anchored=True)
    assert c.report.full_rank and c.report.dim == dof(par)
    assert np.all(c.ext_variance_ratio < 0.01)
    assert np.all(c.ext_sigma_post_deg < 0.1 * c.ext_sigma_prior_deg)
    h = c.ext_sigma_history_deg
    assert h.shape == (len(c.t_s), dof(par)) and np.all(h[-1] < h[0])


def test_straight_line_loses_a_rotation_about_the_direction_of_travel():
    free = check("yaw", anchored=False, motion="straight")
    assert free.report.nullity == 2 and has(free, G1.format("yaw"))
    assert has(free, B.format(1)) and has(free, "the direction of motion")
    free3 = check("3dof", anchored=False, motion="straight")
    assert free3.report.nullity == 4 and has(free3, G3) and has(free3, B.format(1))
    # anchored, antenna at O: E_V rotates freely about the line of travel (through V's
    # origin); for roll that is the whole angle, since V's x axis is the direction of travel
    roll = check("roll", anchored=True, motion="straight")
    assert roll.report.nullity == 1 and roll.ext_variance_ratio[0] > 0.999
    three = check("3dof", anchored=True, motion="straight")
    assert three.report.nullity == 1 and has(three, "= the direction of motion, p_E_V fixed")
    yaw = check("yaw", anchored=True, motion="straight")
    assert yaw.report.full_rank and yaw.ext_variance_ratio[0] < 1e-3
    # with the lever arm the antenna is off the line: roll observable, but only weakly
    lev = check("roll", anchored=True, motion="straight", lever_arm=True)
    assert lev.report.full_rank and 0.02 < lev.ext_variance_ratio[0] < 0.5


def test_standing_still_loses_the_whole_vehicle_orientation():
    for par in ("yaw", "3dof"):
        c = check(par, anchored=False, motion="still")
        assert c.report.nullity == dof(par) + 3 and has(c, B.format(3))
    # anchored at the start with the antenna at V's origin: nothing about the extrinsic
    for par in ALL:
        c = check(par, anchored=True, motion="still")
        assert c.report.nullity == dof(par) and np.all(c.ext_variance_ratio > 0.999)
    # with the lever arm, a 3-DoF extrinsic keeps one axis free: the one through the antenna
    c = check("3dof", anchored=True, motion="still", lever_arm=True)
    assert c.report.nullity == 1
    antenna_V = np.array([-0.32, 0.0, 1.75])  # V = O at the start
    n = c.report.tangent_nullspace[0]
    assert abs(n @ antenna_V) / np.linalg.norm(antenna_V) > 0.999


def test_the_camera_does_not_change_the_nullspace():
    with_cam = check("yaw", anchored=False, camera=True, duration_s=20.0)
    without = check("yaw", anchored=False, camera=False, duration_s=20.0)
    assert with_cam.report.details["updates"].endswith("visual")
    assert int(with_cam.report.details["updates"].split(", ")[1].split()[0]) > 50
    assert with_cam.report.nullity == without.report.nullity == 1
    angles = subspace_angles(with_cam.report.nullspace.T, without.report.nullspace.T)
    assert np.max(angles) < 1e-6


def test_another_drive_gives_the_same_result():
    """The tests' default drive (random turns, lever arm, acceleration from rest; no camera)
    instead of the built-in one, noise-free."""
    drv = make_drive(SynthConfig(duration_s=30.0, camera=False, wheel_noise=False,
                                 gps_sigma_m=(0.0, 0.0, 0.0)))
    out = {}
    for anchored in (False, True):
        probe = MsckfProbe(drv.calibration, "yaw", anchored=anchored, R_E_V=drv.R_E_V,
                           p_E_V=drv.p_E_V, origin=drv.origin, gps_covariance="config")
        out[anchored] = run_filter_check(probe, drv.events, parameterization="yaw",
                                         anchored=anchored, p_O_G=drv.calibration.p_O_G,
                                         truth_ypr_E_V=ypr_from_rot(drv.R_E_V))
    assert out[False].report.nullity == 1 and has(out[False], G1.format("yaw"))
    assert out[False].ext_variance_ratio[0] > 0.999
    assert out[True].report.full_rank and out[True].ext_variance_ratio[0] < 0.01


# --------------------------------------------------------------------------- the command
def _args(*argv: str) -> argparse.Namespace:
    from gpsvwo.commands import observability as observability_command

    p = argparse.ArgumentParser()
    observability_command.add_arguments(p)
    return p.parse_args(list(argv))


def test_command_filter_method(capsys):
    from gpsvwo.commands.observability import run

    assert run(_args("--method", "filter", "--duration", "15")) == 0
    out = capsys.readouterr().out
    assert "rank 6 of state dimension 7" in out
    assert "global yaw of V jointly with the yaw of E_V" in out
    assert "posterior/prior information along each unobservable direction: 1.000000" in out
    assert run(_args("--method", "filter", "--parameterization", "3dof", "--anchored",
                     "--duration", "15", "--json")) == 0
    d = json.loads(capsys.readouterr().out)
    assert d["method"] == "filter" and d["anchored"] and d["nullity"] == 0 and d["dim"] == 3
