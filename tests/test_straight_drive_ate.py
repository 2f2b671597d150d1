"""The alignment rule of every ATE (gpsvwo.alignment.align_for_ate): a straight or
nearly straight drive leaves the SE(3) alignment's rotation about the direction of travel
undetermined, so the ATE falls back to 4-DoF and says so, in `gpsvwo run`'s metrics and in
`gpsvwo eval` alike (issue 22: `run` said "4DOF-aligned" where `eval` failed with a Python
name, and `eval` of a 16 s nearly straight drive reported an SE(3) rotation of 113 deg)."""

from __future__ import annotations

import ast
import math
from pathlib import Path

import numpy as np
import pytest

from gpsvwo.alignment import SE3_MIN_CONDITIONING, align_for_ate, align_se3
from gpsvwo.errors import AlignmentError
from gpsvwo.evaluation.metrics import ate
from gpsvwo.types import Trajectory

REPO = Path(__file__).resolve().parents[1]


def _traj(p: np.ndarray) -> Trajectory:
    n = p.shape[0]
    st = 1_500_000_000_000_000_000 + np.arange(n, dtype=np.int64) * 100_000_000
    return Trajectory(st, p, np.tile([1.0, 0.0, 0.0, 0.0], (n, 1)), "E", "O")


def _line(n: int, offset: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    x = np.linspace(0.0, 200.0, n)
    p = np.stack([x, 0.5 * x, np.zeros(n)], axis=1)
    return p + offset + 0.3 * rng.standard_normal((n, 3))


def test_collinear_reference_falls_back_to_4dof_and_says_so():
    rng = np.random.default_rng(3)
    n = 200
    x = np.linspace(0.0, 200.0, n)
    gt = _traj(np.stack([x, 0.5 * x, np.zeros(n)], axis=1))
    est = _traj(_line(n, np.array([5.0, -3.0, 1.0]), rng))
    res = ate(est, gt, "se3")
    assert res.mode.value == "4dof" and res.requested_mode.value == "se3"
    assert res.warning is not None and "degenerate" in res.warning and "line" in res.warning
    assert res.rmse == pytest.approx(ate(est, gt, "4dof").rmse, rel=1e-12)
    assert 0.2 < res.rmse < 0.8  # the 0.3 m per-axis noise, the offset removed
    d = res.to_dict()
    assert (d["alignment"], d["alignment_requested"]) == ("4dof", "se3")
    assert d["alignment_warning"] == res.warning
    with pytest.raises(AlignmentError, match="degenerate"):
        ate(est, gt, "se3", fallback=False)
    # a curved drive keeps SE(3), without a warning
    curve = np.stack([x, 0.002 * (x - 100.0) ** 2, np.zeros(n)], axis=1)
    gt2 = _traj(curve)
    r2 = ate(_traj(curve + [5.0, -3.0, 1.0] + 0.3 * rng.standard_normal((n, 3))), gt2, "se3")
    assert r2.mode.value == "se3" and r2.warning is None
    assert r2.to_dict()["alignment_warning"] is None


def _nearly_straight_16s() -> tuple[Trajectory, Trajectory]:
    """16 s at 10 m/s on a nearly straight road (2 cm of sway, 1 cm of bumps), and an
    estimate with 0.5 m of slowly drifting error: the case of the issue."""
    rng = np.random.default_rng(11)
    n = 161
    s = np.linspace(0.0, 160.0, n)
    heading = np.array([math.cos(0.4), math.sin(0.4), 0.0])
    side = np.array([-math.sin(0.4), math.cos(0.4), 0.0])
    ref = (s[:, None] * heading + 0.02 * np.sin(s / 25.0)[:, None] * side
           + 0.01 * np.cos(s / 9.0)[:, None] * np.array([0.0, 0.0, 1.0]))
    drift = np.cumsum(rng.standard_normal((n, 3)), axis=0)
    drift -= drift.mean(axis=0)
    drift *= 0.5 / np.sqrt(np.mean(np.sum(drift ** 2, axis=1)))
    return _traj(ref + drift + [3.0, -2.0, 1.0]), _traj(ref)


def test_nearly_straight_16s_drive_falls_back_instead_of_tilting():
    est, ref = _nearly_straight_16s()
    # what the plain SE(3) solver does (and gpsvwo eval reported): a large, meaningless tilt
    raw = align_se3(est.p_A_B, ref.p_A_B)
    tilt_deg = math.degrees(math.acos(np.clip(raw.R[2, 2], -1.0, 1.0)))
    assert tilt_deg > 20.0
    res = ate(est, ref, "se3")
    assert res.mode.value == "4dof" and res.requested_mode.value == "se3"
    assert res.warning is not None and "conditioning" in res.warning
    d = res.to_dict()
    assert d["alignment_rotation_deg"] < 5.0      # a yaw only; the estimate is not tilted
    assert d["ate_rot_rmse_deg"] < 5.0            # the estimate's orientations are exact
    # the conditioning is the documented one: spread about the principal axis / SE(3) rmse
    c = ref.p_A_B - ref.p_A_B.mean(axis=0)
    ev = np.sort(np.linalg.eigvalsh(c.T @ c / len(c)))
    ce = est.p_A_B - est.p_A_B.mean(axis=0)
    ev_e = np.sort(np.linalg.eigvalsh(ce.T @ ce / len(ce)))
    rho = min(math.sqrt(ev[0] + ev[1]), math.sqrt(ev_e[0] + ev_e[1]))
    assert res.choice is not None
    assert res.choice.conditioning == pytest.approx(rho / raw.rmse_m, rel=1e-9)
    assert res.choice.conditioning < SE3_MIN_CONDITIONING


@pytest.mark.parametrize("sway_m, expect", [(2.0, "4dof"), (40.0, "se3")])
def test_the_threshold_decides(sway_m, expect):
    """The same 0.5 m error on a road that sways 2 m (kappa ~ 3) or 40 m (kappa ~ 60)."""
    rng = np.random.default_rng(5)
    n = 300
    s = np.linspace(0.0, 300.0, n)
    ref = np.stack([s, sway_m * np.sin(s / 60.0), np.zeros(n)], axis=1)
    est = ref + 0.5 / math.sqrt(3.0) * rng.standard_normal((n, 3))
    al, choice = align_for_ate(est, ref, "se3")
    assert choice.used.value == expect and (choice.warning is None) == (expect == "se3")
    assert (choice.conditioning < SE3_MIN_CONDITIONING) == (expect == "4dof")
    assert choice.fell_back == (expect == "4dof")


def test_sim3_and_4dof_on_degenerate_geometry_say_what_is_wrong():
    est, ref = _nearly_straight_16s()
    with pytest.raises(AlignmentError, match="Sim.3. alignment is degenerate.*no scale"):
        ate(est, ref, "sim3")
    # 4-DoF needs horizontal motion only; a vertical track has none
    up = np.stack([np.zeros(50), np.zeros(50), np.linspace(0, 10, 50)], axis=1)
    with pytest.raises(AlignmentError, match="coincident in xy") as ei:
        ate(_traj(up + 0.1), _traj(up), "4dof")
    assert "AlignMode" not in str(ei.value)
    # a yaw that only the noise determines: a warning, nothing simpler to fall back to
    rng = np.random.default_rng(2)
    blob = np.column_stack([0.05 * rng.standard_normal((40, 2)), np.zeros(40)])
    r = ate(_traj(blob + 0.5 * rng.standard_normal((40, 3))), _traj(blob), "4dof")
    assert r.mode.value == "4dof" and r.warning is not None and "yaw" in r.warning


def _raise_messages(path: Path) -> list[str]:
    """The string literals (f-string parts included) of every ``raise`` in a module."""
    out = []
    for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
        if isinstance(node, ast.Raise) and node.exc is not None:
            for sub in ast.walk(node.exc):
                if isinstance(sub, ast.Constant) and isinstance(sub.value, str):
                    out.append(sub.value)
    return out


def test_no_error_message_names_a_python_alignment_name():
    """CLI messages name CLI options (``--align 4dof``), never ``AlignMode.FOUR_DOF``."""
    offenders = [(str(f.relative_to(REPO)), m)
                 for pkg in ("gpsvwo", "backends", "frontend")
                 for f in sorted((REPO / pkg).rglob("*.py"))
                 for m in _raise_messages(f) if "AlignMode." in m]
    assert offenders == []
    rng = np.random.default_rng(3)
    x = np.linspace(0.0, 200.0, 100)
    line = np.stack([x, 0.5 * x, np.zeros(100)], axis=1)
    with pytest.raises(AlignmentError) as ei:
        align_se3(line + 0.0 * rng.standard_normal((100, 3)), line)
    assert "AlignMode" not in str(ei.value) and "4-DoF" in str(ei.value)


def test_simulator_gps_ate_on_a_straight_line():
    """The simulator reports its GPS ATE (``SimulationReport.gps_ate_m``, truth.yaml) with
    ``align_for_ate(..., "se3")``: finite on a straight line (the 4-DoF route)."""
    rng = np.random.default_rng(4)
    x = np.linspace(0.0, 300.0, 150)
    truth = np.stack([x, np.zeros_like(x), np.zeros_like(x)], axis=1)
    noisy = truth + rng.standard_normal(truth.shape) * [1.0, 1.0, 2.0]
    res, choice = align_for_ate(noisy, truth, "se3")
    assert choice.used.value == "4dof"
    assert np.isfinite(res.rmse_m) and 1.2 < res.rmse_m < 3.0
    # a curved path takes the SE(3) route and gives a similar number
    curved = truth + np.stack([np.zeros_like(x), 1e-1 * (x - 150) ** 2, np.zeros_like(x)], 1)
    res, choice = align_for_ate(curved + (noisy - truth), curved, "se3")
    assert choice.used.value == "se3" and 1.2 < res.rmse_m < 3.0
