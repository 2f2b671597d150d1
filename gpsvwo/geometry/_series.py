"""The coefficients of the SO(3)/SE(3) closed forms, with Taylor series where they cancel."""

from __future__ import annotations

import math

#: Below this angle (rad) the Rodrigues-type coefficients use their Taylor series.
_SMALL_ANGLE = 1e-4
#: Below this angle (rad) the coefficients that cancel badly ((θ - sin θ)/θ³ and friends)
#: use their Taylor series; the series are carried far enough to be exact in float64 here.
_SERIES_ANGLE = 0.1


def _coef_a(theta: float) -> float:
    """(1 - cos θ)/θ², computed as 2 sin²(θ/2)/θ² (no cancellation)."""
    if theta < _SMALL_ANGLE:
        t2 = theta * theta
        return 0.5 - t2 / 24.0 + t2 * t2 / 720.0
    s = math.sin(0.5 * theta)
    return 2.0 * s * s / (theta * theta)


def _coef_sinc(theta: float) -> float:
    """sin θ / θ."""
    if theta < _SMALL_ANGLE:
        t2 = theta * theta
        return 1.0 - t2 / 6.0 + t2 * t2 / 120.0
    return math.sin(theta) / theta


def _coef_b(theta: float) -> float:
    """(θ - sin θ)/θ³."""
    if theta < _SERIES_ANGLE:
        t2 = theta * theta
        return 1.0 / 6.0 + t2 * (
            -1.0 / 120.0 + t2 * (1.0 / 5040.0 + t2 * (-1.0 / 362880.0 + t2 / 39916800.0))
        )
    return (theta - math.sin(theta)) / theta**3


def _coef_c(theta: float) -> float:
    """(θ² + 2 cos θ - 2)/(2 θ⁴) = (1/2 - (1 - cos θ)/θ²)/θ²."""
    if theta < _SERIES_ANGLE:
        t2 = theta * theta
        return 1.0 / 24.0 + t2 * (
            -1.0 / 720.0 + t2 * (1.0 / 40320.0 + t2 * (-1.0 / 3628800.0 + t2 / 479001600.0))
        )
    return (0.5 - _coef_a(theta)) / (theta * theta)


#: Taylor coefficients of (2θ - 3 sin θ + θ cos θ)/(2 θ⁵) in powers of θ²:
#: (-1)^k (k - 1)/(2k + 1)! for k = 2, 3, ...
_COEF_D_SERIES = tuple((-1) ** k * (k - 1) / math.factorial(2 * k + 1) for k in range(2, 9))


def _coef_d(theta: float) -> float:
    """(2θ - 3 sin θ + θ cos θ)/(2 θ⁵)."""
    if theta < 0.5:  # the closed form cancels worst here; the series reaches further
        t2 = theta * theta
        out = 0.0
        for k in _COEF_D_SERIES[::-1]:  # Horner in θ²
            out = out * t2 + k
        return out
    return (2.0 * theta - 3.0 * math.sin(theta) + theta * math.cos(theta)) / (2.0 * theta**5)


def _coef_e(theta: float) -> float:
    """1/θ² - (1 + cos θ)/(2 θ sin θ) = 1/θ² - cot(θ/2)/(2θ)."""
    if theta < _SERIES_ANGLE:
        t2 = theta * theta
        return 1.0 / 12.0 + t2 * (
            1.0 / 720.0 + t2 * (1.0 / 30240.0 + t2 * (1.0 / 1209600.0 + t2 / 47900160.0))
        )
    half = 0.5 * theta
    return 1.0 / (theta * theta) - math.cos(half) / (math.sin(half) * 2.0 * theta)
