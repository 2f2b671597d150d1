from __future__ import annotations

import numpy as np
import pytest

from gpsvwo.camera import (
    distort,
    in_image,
    normalized_to_pixels,
    pixels_to_normalized,
    project,
    undistort,
)
from gpsvwo.testing import numerical_jacobian
from gpsvwo.types import CameraCalibration

KAIST_LEFT = CameraCalibration(
    width=1280, height=560,
    K=np.array([[816.90, 0.0, 608.51], [0.0, 811.57, 263.48], [0.0, 0.0, 1.0]]),
    distortion=np.array([-0.056143, 0.139526, -0.0012156, -0.00097281, -0.080878]))


def test_matches_opencv(seeded_rng):
    cv2 = pytest.importorskip("cv2")
    P = seeded_rng.uniform([-5, -2, 2], [5, 2, 30], size=(200, 3))
    uv, valid, _ = project(P, KAIST_LEFT)
    ref, _ = cv2.projectPoints(P, np.zeros(3), np.zeros(3), KAIST_LEFT.K,
                               KAIST_LEFT.distortion)
    assert valid.all()
    np.testing.assert_allclose(uv, ref[:, 0, :], atol=1e-9, rtol=0)


def test_jacobians(seeded_rng):
    xn = seeded_rng.uniform(-0.7, 0.7, size=(20, 2))
    _, J = distort(xn, KAIST_LEFT.distortion)
    for i in range(len(xn)):
        num = numerical_jacobian(lambda x: distort(x[None], KAIST_LEFT.distortion)[0][0], xn[i])
        np.testing.assert_allclose(J[i], num, atol=1e-8, rtol=0)
    P = seeded_rng.uniform([-5, -2, 2], [5, 2, 30], size=(20, 3))
    _, _, H = project(P, KAIST_LEFT)
    for i in range(len(P)):
        num = numerical_jacobian(lambda p: project(p[None], KAIST_LEFT)[0][0], P[i])
        np.testing.assert_allclose(H[i], num, atol=1e-5, rtol=0)


def test_undistort_round_trip(seeded_rng):
    xn = seeded_rng.uniform(-0.75, 0.75, size=(500, 2)) * np.array([1.0, 0.4])
    xd, _ = distort(xn, KAIST_LEFT.distortion)
    np.testing.assert_allclose(undistort(xd, KAIST_LEFT.distortion), xn, atol=1e-12, rtol=0)
    uv, _ = normalized_to_pixels(xn, KAIST_LEFT)
    np.testing.assert_allclose(pixels_to_normalized(uv, KAIST_LEFT), xn, atol=1e-11, rtol=0)


def test_behind_camera_and_bounds():
    uv, valid, _ = project(np.array([[0.0, 0.0, -1.0], [0.0, 0.0, 5.0]]), KAIST_LEFT)
    assert valid.tolist() == [False, True]
    assert np.isnan(uv[0]).all()
    np.testing.assert_allclose(uv[1], [608.51, 263.48])
    assert in_image(uv, KAIST_LEFT).tolist() == [False, True]
    assert not in_image(np.array([[1280.0, 10.0]]), KAIST_LEFT)[0]
