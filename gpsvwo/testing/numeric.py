"""Central-difference Jacobians on manifolds, and tolerances in units of rounding.

Used by the tests of :mod:`gpsvwo.geometry` and of every measurement model::

    H_num = numerical_jacobian(lambda R: R @ p, R, retract=so3_retract, dim=3)
    H_num = numerical_jacobian(so3_exp, phi, local=so3_local)   # output on SO(3)
    assert_close_ulps(se3_local(T, T), np.zeros(6), scale=T)    # zero, to rounding of |T|
"""

from __future__ import annotations

from collections.abc import Callable, Iterator, Mapping
from typing import Any

import numpy as np
from numpy.typing import NDArray

__all__ = ["ULPS", "LazyMap", "assert_close_ulps", "numerical_jacobian", "ulp_tolerance"]

#: Default tolerance of :func:`assert_close_ulps`, in units in the last place of the scale.
#: Floating-point results of a few dozen operations differ between numpy/BLAS builds and
#: CPUs by a few ulps each; 64 ulps (1.4e-14 of the magnitude) covers that and still fails
#: on any real error.
ULPS = 64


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


def ulp_tolerance(*magnitudes: Any, ulps: float = ULPS) -> float:
    """Absolute tolerance of ``ulps`` units in the last place of the largest magnitude.

    Args:
        magnitudes: arrays or numbers; the scale is the largest absolute value among them
            (the size of what is compared, or of the inputs a zero result was computed from).
        ulps: how many units of rounding (``eps * scale``) to allow.

    A zero scale gives a zero tolerance: exact zeros carry no rounding. A result that is
    zero by cancellation (``se3_local(T, T)``) is not: pass the inputs it came from.
    """
    scale = max((float(np.max(np.abs(np.asarray(m, dtype=np.float64)))) for m in magnitudes
                 if np.size(m)), default=0.0)
    return float(ulps) * float(np.finfo(np.float64).eps) * scale


def assert_close_ulps(actual: Any, desired: Any, *, scale: Any = None, ulps: float = ULPS,
                      err_msg: str = "") -> None:
    """Assert ``|actual - desired| <= ulps * eps * scale`` elementwise.

    The scale is the largest of ``|desired|`` and ``|scale|`` (an array, a number, or a
    tuple of them): the magnitude of what is compared, or, for a result that should be
    zero, of the inputs it was computed from.
    The tolerance therefore follows the numbers, never drops below rounding, and does not
    depend on one numpy/BLAS build.
    """
    d = np.asarray(desired, dtype=np.float64)
    extra = () if scale is None else scale if isinstance(scale, tuple) else (scale,)
    tol = ulp_tolerance(d, *extra, ulps=ulps)
    note = err_msg or f"tolerance: {ulps:g} ulps of the scale, {tol:.3g}"
    np.testing.assert_allclose(np.asarray(actual, dtype=np.float64), d, rtol=0.0, atol=tol,
                               err_msg=note)


class LazyMap(Mapping[str, Any]):
    """A read-only mapping whose values are computed on first access and kept.

    A module fixture holding several estimator runs returns one, so that a test run that
    needs only some of them (the quick tier) computes only those::

        return LazyMap({"vwo": lambda: run(drive, vwo_cfg), "gps-vwo": lambda: run(...)})
    """

    def __init__(self, makers: Mapping[str, Callable[[], Any]]) -> None:
        self._makers = dict(makers)
        self._values: dict[str, Any] = {}

    def __getitem__(self, key: str) -> Any:
        if key not in self._values:
            self._values[key] = self._makers[key]()
        return self._values[key]

    def __iter__(self) -> Iterator[str]:
        return iter(self._makers)

    def __len__(self) -> int:
        return len(self._makers)
