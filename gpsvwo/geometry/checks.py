"""Shape checks and rotation tests: the guards of the public functions of :mod:`gpsvwo.geometry`."""

from __future__ import annotations

from typing import TypeAlias

import numpy as np
from numpy.typing import ArrayLike, NDArray

from gpsvwo.errors import GeometryError

FloatArray: TypeAlias = NDArray[np.float64]


#: Tolerance of :func:`check_rotation` on ``max |RᵀR - I|``.
_ROTATION_TOL = 1e-6

_I3 = np.eye(3)
_LAST_ROW = np.array([0.0, 0.0, 0.0, 1.0])


# --------------------------------------------------------------------------- shape checks
def _vec(v: ArrayLike, n: int, name: str) -> FloatArray:
    arr = np.asarray(v, dtype=np.float64)
    if arr.shape != (n,):
        raise GeometryError(f"{name} must have shape ({n},), got {arr.shape}")
    return arr


def _mat(M: ArrayLike, n: int, name: str) -> FloatArray:
    arr = np.asarray(M, dtype=np.float64)
    if arr.shape != (n, n):
        raise GeometryError(f"{name} must have shape ({n}, {n}), got {arr.shape}")
    return arr


def _pose(T: ArrayLike, name: str = "T") -> FloatArray:
    arr = _mat(T, 4, name)
    if np.max(np.abs(arr[3] - _LAST_ROW)) > 1e-9:
        raise GeometryError(f"{name} must have last row [0, 0, 0, 1], got {arr[3]}")
    return arr


def _det3(R: FloatArray) -> float:
    return float(
        R[0, 0] * (R[1, 1] * R[2, 2] - R[1, 2] * R[2, 1])
        - R[0, 1] * (R[1, 0] * R[2, 2] - R[1, 2] * R[2, 0])
        + R[0, 2] * (R[1, 0] * R[2, 1] - R[1, 1] * R[2, 0])
    )


def is_rotation(R: ArrayLike, tol: float = _ROTATION_TOL) -> bool:
    """Whether ``R`` is a (3, 3) rotation: ``max |RᵀR - I| <= tol`` and ``det R > 0``.

    Args:
        R: array of any shape (False unless (3, 3) and finite).
        tol: tolerance on the orthonormality error.
    """
    M = np.asarray(R, dtype=np.float64)
    if M.shape != (3, 3) or not np.all(np.isfinite(M)):
        return False
    return bool(np.max(np.abs(M.T @ M - _I3)) <= tol and _det3(M) > 0.0)


def check_rotation(R: ArrayLike, name: str = "R", tol: float = _ROTATION_TOL) -> FloatArray:
    """Return ``R`` as a float64 (3, 3) array, or raise GeometryError if it is no rotation.

    Args:
        R: (3, 3) candidate rotation.
        name: name used in the error message.
        tol: tolerance on ``max |RᵀR - I|``.

    Returns:
        (3, 3) float64 ``R``.

    Raises:
        GeometryError: wrong shape, non-finite, not orthonormal within ``tol`` or ``det <= 0``.
    """
    M = _mat(R, 3, name)
    if not is_rotation(M, tol):
        err = np.max(np.abs(M.T @ M - _I3)) if np.all(np.isfinite(M)) else float("nan")
        raise GeometryError(
            f"{name} is not a rotation: max|RᵀR - I| = {err:.3g}, det = {_det3(M):.6g}"
        )
    return M


def project_to_so3(M: ArrayLike) -> FloatArray:
    """Closest rotation to ``M`` in the Frobenius norm (SVD, det forced to +1).

    ``M = U S Vᵀ  ->  R = U diag(1, 1, det(U Vᵀ)) Vᵀ``.

    Args:
        M: (3, 3) matrix.

    Returns:
        (3, 3) rotation.
    """
    A = _mat(M, 3, "M")
    if not np.all(np.isfinite(A)):
        raise GeometryError("M must be finite")
    U, _, Vt = np.linalg.svd(A)
    d = 1.0 if np.linalg.det(U @ Vt) > 0.0 else -1.0
    return np.asarray((U * np.array([1.0, 1.0, d])) @ Vt, dtype=np.float64)
