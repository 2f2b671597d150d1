"""A straight drive: the SE(3) alignment is degenerate (rotation about the line), so the
simulator's GPS ATE and the pipeline's ATE fall back to the 4-DoF alignment instead of
failing (found when the suite's straight scenario crashed `gpsvwo simulate`)."""

from __future__ import annotations

import numpy as np
import pytest

from gpsvwo.errors import AlignmentError
from gpsvwo.evaluation.metrics import ate
from gpsvwo.pipeline import _ate_se3
from gpsvwo.simulation.simulate import _aligned_rmse
from gpsvwo.types import Trajectory


def _line(n: int, offset: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    x = np.linspace(0.0, 200.0, n)
    p = np.stack([x, 0.5 * x, np.zeros(n)], axis=1)
    return p + offset + 0.3 * rng.standard_normal((n, 3))


def test_collinear_reference_uses_4dof_and_matches_it():
    rng = np.random.default_rng(3)
    n = 200
    st = np.arange(n, dtype=np.int64) * 100_000_000
    q = np.tile([1.0, 0.0, 0.0, 0.0], (n, 1))
    x = np.linspace(0.0, 200.0, n)
    gt = Trajectory(st, np.stack([x, 0.5 * x, np.zeros(n)], axis=1), q, "E", "O")
    est = Trajectory(st, _line(n, np.array([5.0, -3.0, 1.0]), rng), q, "E", "O")
    with pytest.raises(AlignmentError, match="collinear"):
        ate(est, gt, "se3")
    res, mode = _ate_se3(est, gt)
    assert mode == "4dof"
    assert res.rmse == pytest.approx(ate(est, gt, "4dof").rmse)
    assert 0.2 < res.rmse < 0.8  # the 0.3 m per-axis noise, the offset removed
    # a curved reference keeps SE(3)
    gt2 = Trajectory(st, np.stack([x, 0.002 * (x - 100.0) ** 2, np.zeros(n)], axis=1), q,
                     "E", "O")
    assert _ate_se3(est, gt2)[1] == "se3"


def test_simulator_gps_ate_on_a_straight_line():
    rng = np.random.default_rng(4)
    x = np.linspace(0.0, 300.0, 150)
    truth = np.stack([x, np.zeros_like(x), np.zeros_like(x)], axis=1)
    noisy = truth + rng.standard_normal(truth.shape) * [1.0, 1.0, 2.0]
    r = _aligned_rmse(noisy, truth)
    assert np.isfinite(r) and 1.2 < r < 3.0
    # a curved path takes the SE(3) route and gives a similar number
    curved = truth + np.stack([np.zeros_like(x), 1e-3 * (x - 150) ** 2, np.zeros_like(x)], 1)
    assert 1.2 < _aligned_rmse(curved + (noisy - truth), curved) < 3.0
