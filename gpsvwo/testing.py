"""Test helpers: central-difference Jacobians on manifolds, to check analytic Jacobians.

Used by the tests of :mod:`gpsvwo.geometry` and of every measurement model::

    H_num = numerical_jacobian(lambda R: R @ p, R, retract=so3_retract, dim=3)
    H_num = numerical_jacobian(so3_exp, phi, local=so3_local)   # output on SO(3)
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import numpy as np
from numpy.typing import NDArray

__all__ = ["numerical_jacobian"]


def _tangent_dim(x: Any) -> int:
    shape = np.shape(x)
    if shape == (3, 3):
        return 3
    if shape == (4, 4):
        return 6
    raise ValueError(f"cannot infer the tangent dimension of an input of shape {shape}; pass dim=")


def numerical_jacobian(
    f: Callable[[Any], Any],
    x: Any,
    retract: Callable[[Any, NDArray[np.float64]], Any] | None = None,
    local: Callable[[Any, Any], Any] | None = None,
    eps: float = 1e-6,
    dim: int | None = None,
) -> NDArray[np.float64]:
    """Central-difference Jacobian of ``f`` at ``x``, on manifolds.

    Column ``i``: ``J[:, i] = (local(y0, f(retract(x, +h eᵢ))) - local(y0, f(retract(x,
    -h eᵢ)))) / (2h)`` with ``y0 = f(x)``. With GTSAM-style right retractions
    (``R Exp(δ)``, ``T Exp(ξ)``) and ``local(a, b) = Log(a⁻¹ b)`` this is the Jacobian in the
    right-perturbation convention of :mod:`gpsvwo.geometry`.

    Args:
        f: function of one argument (array, matrix or float) returning an array or float.
        x: evaluation point. A Python/NumPy scalar stays a scalar for ``f``.
        retract: ``retract(x, δ) -> x'`` of the input manifold; ``None`` means vector
            space, ``x + δ`` (δ shaped like ``x``, flattened order).
        local: ``local(y0, y) -> (m,)`` tangent of the output manifold; ``None`` means
            vector space, ``(y - y0).ravel()``.
        eps: step ``h``.
        dim: tangent dimension of the input; inferred for vector-space inputs (``x.size``)
            and for (3, 3) -> 3 and (4, 4) -> 6 when ``retract`` is given.

    Returns:
        (m, n) Jacobian, ``m`` the output tangent dimension (1 for a scalar output) and
        ``n`` the input tangent dimension.
    """
    scalar_in = np.ndim(x) == 0 and retract is None
    if retract is None:
        x_arr = np.asarray(x, dtype=np.float64)
        n = x_arr.size if dim is None else dim

        def _retract(base: Any, d: NDArray[np.float64]) -> Any:
            if scalar_in:
                return float(base) + float(d[0])
            return np.asarray(base, dtype=np.float64) + d.reshape(x_arr.shape)

        ret: Callable[[Any, NDArray[np.float64]], Any] = _retract
    else:
        n = _tangent_dim(x) if dim is None else dim
        ret = retract

    def _loc(a: Any, b: Any) -> NDArray[np.float64]:
        if local is None:
            diff = np.asarray(b, dtype=np.float64) - np.asarray(a, dtype=np.float64)
            return np.atleast_1d(diff).ravel()
        return np.atleast_1d(np.asarray(local(a, b), dtype=np.float64)).ravel()

    y0 = f(x)
    m = _loc(y0, y0).size
    J = np.zeros((m, n))
    for i in range(n):
        d = np.zeros(n)
        d[i] = eps
        y_plus = f(ret(x, d))
        y_minus = f(ret(x, -d))
        J[:, i] = (_loc(y0, y_plus) - _loc(y0, y_minus)) / (2.0 * eps)
    return J
