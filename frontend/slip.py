"""Wheel-slip detection: the wheel's rotation between two keyframes checked against the camera's.

A wheel that spins or skids (a burst of slip on ice, gravel, a kerb) makes the encoder
counters disagree with the ground: with one wheel 15 % fast at 8 m/s the differential-drive
model of eq. (2) reads about 0.8 rad/s of yaw rate that the vehicle does not have. Nothing
downstream can see it in time -- the back-ends take the wheel delta as their motion model,
their visual update then fails to triangulate against the wrong poses, and the GPS fixes
look like outliers -- so the front-end checks every image keyframe's wheel rotation against
the rotation the camera saw between the two frames:

1. the tracks seen in both frames give two sets of unit bearings (undistorted normalized
   coordinates ``xn``);
2. their relative rotation ``R_C0_C1`` is the best rotation-only fit (Kabsch on the bearings)
   when the bearings, once de-rotated, hardly move (standstill, a spinning wheel, far
   points); otherwise the essential matrix (``cv2.findEssentialMat`` with RANSAC, then
   ``cv2.recoverPose``);
3. the wheel's ``R_O0_O1`` is taken into the camera, ``R_O_Cᵀ R_O0_O1 R_O_C``, and the
   discrepancy ``φ = Log(R_wheelᵀ R_camera)`` is chi²-tested (3 dof) against the wheel's own
   rotation covariance plus ``slip_rotation_sigma_rad²`` for the camera;
4. the front-end also tests the discrepancy summed over the last few consecutive checked
   keyframes (:func:`window_chi2`): a slip of a few percent turns the heading by a degree
   or two per keyframe, under the one-keyframe gate but not under the summed one;
5. a disagreement that starts where the camera's own yaw rate jumped more than the wheels'
   is the camera's error, not slip (:func:`camera_jumped`).

A keyframe that fails the test is *slip*: the front-end replaces the yaw of the delta's
rotation (about O's z, the only rotation the differential-drive model measures and so the
only one a slip corrupts) by the camera's, with variance ``slip_rotation_sigma_rad²``, and
widens its translation covariance by ``slip_translation_sigma_frac`` of the rolled distance
(the slipping wheel also overstates the distance). Both back-ends get this corrected delta, a
``wheel_slip`` flag on the event, and a ``wheel_degraded`` flag for ``slip_degraded_hold_s``
after the last slip (status DEGRADED). The camera rotation comes from the same tracks the
back-end's visual update uses: during a slip that information is counted twice, which the
conservative ``slip_rotation_sigma_rad`` (several times the fit's own accuracy) tempers.

Without a camera (or with too few common tracks) nothing is checked: there the back-ends'
GPS divergence recovery has to catch a slip.
"""

from __future__ import annotations

import math
from collections.abc import Iterable
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from gpsvwo.geometry import so3_exp, so3_log

F64 = NDArray[np.float64]

# points triangulated beyond this many baselines still count in recoverPose's chirality
# vote (a point at infinity is as good a witness of the rotation as a near one)
_CHIRALITY_MAX_DEPTH = 1e6

__all__ = ["RotationCheck", "camera_jumped", "camera_rotation", "check_rotation", "window_chi2",
           "window_chi2_run"]


@dataclass(frozen=True)
class RotationCheck:
    """The result of one wheel-vs-camera rotation check.

    Attributes:
        R_C0_C1: (3, 3) the camera's relative rotation (frame 1 into frame 0).
        method: ``"rotation"`` (Kabsch on the bearings) or ``"essential"``.
        inliers: correspondences the estimate rests on.
        angle_rad: ``|φ|``, the angle between the wheel's and the camera's rotation, rad.
        chi2: ``φᵀ S⁻¹ φ`` (3 dof).
        slip: whether ``chi2`` exceeds the gate.
        phi_O: (3,) ``φ`` in O: ``R_camera = R_wheel Exp(phi_O)`` in O's axes, rad.
    """

    R_C0_C1: F64
    method: str
    inliers: int
    angle_rad: float
    chi2: float
    slip: bool
    phi_O: F64


def _bearings(xn: F64) -> F64:
    b = np.hstack([xn, np.ones((xn.shape[0], 1))])
    return np.asarray(b / np.linalg.norm(b, axis=1, keepdims=True), dtype=np.float64)


def _kabsch(b0: F64, b1: F64) -> F64:
    """The rotation R minimizing ``Σ |b0_i - R b1_i|²`` (so ``b0 ≈ R b1``: ``R = R_C0_C1``)."""
    H = b1.T @ b0
    U, _, Vt = np.linalg.svd(H)
    D = np.diag([1.0, 1.0, np.sign(np.linalg.det(Vt.T @ U.T))])
    return np.asarray(Vt.T @ D @ U.T, dtype=np.float64)


def camera_rotation(xn0: F64, xn1: F64, *, pure_rotation_rad: float = 2e-3,
                    ransac_threshold: float = 2e-3, min_inliers: int = 15,
                    max_points: int | None = 100, thorough: bool = False
                    ) -> tuple[F64, str, int] | None:
    """The relative rotation ``R_C0_C1`` of the camera from K matched normalized points.

    Args:
        xn0: (K, 2) undistorted normalized coordinates in frame 0.
        xn1: (K, 2) the same tracks in frame 1.
        pure_rotation_rad: the rotation-only fit is kept when the median angle between the
            de-rotated bearings is below this (no measurable parallax), rad.
        ransac_threshold: RANSAC threshold of the essential matrix, in normalized units.
        min_inliers: fewer inliers: no estimate.
        max_points: use at most this many correspondences (evenly spread over the list;
            None: all).
        thorough: OpenCV's USAC_ACCURATE (graph-cut RANSAC with local optimization) at
            0.999 confidence instead of USAC_FAST at 0.99 (slower; used to confirm a
            suspected slip).

    Returns:
        ``(R_C0_C1, method, inliers)``, or None when the geometry does not determine it.
    """
    n = int(xn0.shape[0])
    if n < max(min_inliers, 5):
        return None
    if max_points is not None and n > max_points:
        idx = np.linspace(0, n - 1, max_points).round().astype(np.int64)
        xn0, xn1, n = xn0[idx], xn1[idx], max_points
    b0, b1 = _bearings(xn0), _bearings(xn1)
    R = _kabsch(b0, b1)
    resid = np.arccos(np.clip(np.einsum("ij,ij->i", b0, b1 @ R.T), -1.0, 1.0))
    if float(np.median(resid)) < pure_rotation_rad:
        return R, "rotation", n
    import cv2  # imported here: importing the front-end never pulls in OpenCV

    p0 = np.ascontiguousarray(xn0, dtype=np.float64)
    p1 = np.ascontiguousarray(xn1, dtype=np.float64)
    method = getattr(cv2, "USAC_ACCURATE" if thorough else "USAC_FAST", cv2.RANSAC)
    try:
        E, mask = cv2.findEssentialMat(p0, p1, np.eye(3), method,
                                       0.999 if thorough else 0.99, ransac_threshold)
    except cv2.error:
        return None
    if E is None or E.shape != (3, 3) or mask is None:
        return None   # several solutions (E stacked) or none: degenerate
    m = mask.ravel().astype(bool)
    if int(m.sum()) < min_inliers:
        return None
    try:
        # the overload without distanceThresh drops points beyond 50 baselines from the
        # chirality count: at walking pace (0.3 m per keyframe) that is every point past
        # 15 m, and the rotation of a slow turn went unchecked
        good, Rc, _, _, _ = cv2.recoverPose(E, p0, p1, np.eye(3),
                                            distanceThresh=_CHIRALITY_MAX_DEPTH,
                                            mask=mask.copy())
    except cv2.error:
        return None
    if int(good) < min_inliers:
        return None
    # recoverPose: X_1 = Rc X_0 + t, i.e. Rc = R_C1_C0
    return np.asarray(Rc, dtype=np.float64).T, "essential", int(good)


def check_rotation(R_O0_O1: F64, cov_rot_O: F64, R_O_C: F64, xn0: F64, xn1: F64, *,
                   camera_sigma_rad: float, gate_chi2: float, min_inliers: int = 15,
                   max_points: int = 100) -> RotationCheck | None:
    """Test the wheel rotation ``R_O0_O1`` (right-perturbation covariance ``cov_rot_O``, 3x3)
    against the camera's rotation from the matched normalized points ``xn0``/``xn1``.

    A fast estimate from ``max_points`` correspondences is tested first; a failed test is
    confirmed by a thorough estimate from all of them, which then decides: the fast one is
    occasionally a degree or two off on forward motion (the rotation / lateral-translation
    ambiguity of a narrow field of view), the thorough one not.

    Returns:
        the :class:`RotationCheck`, or None when the camera cannot tell (too few tracks,
        degenerate geometry).
    """
    R_wheel = R_O_C.T @ R_O0_O1 @ R_O_C
    S = R_O_C.T @ cov_rot_O @ R_O_C + camera_sigma_rad**2 * np.eye(3)
    S = 0.5 * (S + S.T)

    def test(thorough: bool) -> RotationCheck | None:
        cam = camera_rotation(xn0, xn1, min_inliers=min_inliers,
                              max_points=None if thorough else max_points,
                              thorough=thorough)
        if cam is None:
            return None
        R_cam, method, inl = cam
        phi = so3_log(R_wheel.T @ R_cam)
        try:
            chi2 = float(phi @ np.linalg.solve(S, phi))
        except np.linalg.LinAlgError:
            return None
        if not math.isfinite(chi2):
            return None
        return RotationCheck(R_cam, method, inl, float(np.linalg.norm(phi)), chi2,
                             chi2 > gate_chi2, np.asarray(R_O_C @ phi, dtype=np.float64))

    first = test(False)
    if first is None or not first.slip or first.method == "rotation":
        return first
    return test(True)


def window_chi2(window: Iterable[tuple[F64, F64]]) -> float:
    """The largest chi² of the summed discrepancy over the trailing runs of a window.

    Args:
        window: ``(phi, S)`` of consecutive keyframes, oldest first: each discrepancy
            ``phi`` (3,) and its covariance ``S`` (3, 3), in one frame.

    Returns:
        ``max_k (Σ phi)ᵀ (Σ S)⁻¹ (Σ phi)`` over the runs of the newest ``k = 1 .. len``
        keyframes (the discrepancies of separate keyframe pairs taken as independent); 0
        for an empty window.
    """
    return window_chi2_run(window)[0]


def window_chi2_run(window: Iterable[tuple[F64, F64]]) -> tuple[float, int]:
    """:func:`window_chi2` and the length ``k`` of the trailing run that gives it (0 for an
    empty window)."""
    best, best_k = 0.0, 0
    phi_sum = np.zeros(3)
    S_sum = np.zeros((3, 3))
    for k, (phi, S) in enumerate(reversed(list(window)), start=1):
        phi_sum = phi_sum + phi
        S_sum = S_sum + S
        try:
            c = float(phi_sum @ np.linalg.solve(S_sum, phi_sum))
        except np.linalg.LinAlgError:
            continue
        if math.isfinite(c) and c > best:
            best, best_k = c, k
    return best, best_k


def camera_jumped(prev_rates: tuple[float, float], rates: tuple[float, float],
                  min_jump_radps: float = 0.0) -> bool:
    """Whether a wheel-camera disagreement that starts at this keyframe is the camera's.

    A car's yaw rate cannot jump between two keyframes 0.1 s apart. When a disagreement
    starts, the sensor whose own yaw rate jumped is the faulty one: a wheel that starts to
    slip reads a rate the camera does not see; a one-frame camera error (a wrong essential
    matrix, seen on clean drives about once in 3000 keyframes) shows a rate the wheels and
    the camera's previous frame do not.

    Args:
        prev_rates: ``(wheel, camera)`` yaw rates about O's z at the previous checked
            keyframe, rad/s.
        rates: the same at this keyframe.
        min_jump_radps: the camera's change must also exceed this (a car's largest yaw
            acceleration times the keyframe interval): a slip that starts while the car
            enters or leaves a turn changes the camera's rate by the real yaw acceleration,
            and the wheels' by that plus the slip, which can be smaller.

    Returns:
        True when the camera's rate changed by more than ``min_jump_radps`` and more than
        the wheels'.
    """
    jc = abs(rates[1] - prev_rates[1])
    return jc > min_jump_radps and jc > abs(rates[0] - prev_rates[0])


def rotation_about(axis: F64, angle: float) -> F64:
    """``Exp(angle · axis / |axis|)`` (for tests and synthetic data)."""
    a = np.asarray(axis, dtype=np.float64)
    return so3_exp(angle * a / np.linalg.norm(a))
