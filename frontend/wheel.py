"""Wheel odometry (paper eqs. 2–5): encoder ticks or twists -> body twists -> SE(3) preintegration.

Two pieces, used by :mod:`gpsvwo.frontend.frontend` and usable on their own:

- :class:`WheelModel` turns each wheel measurement (:class:`~gpsvwo.types.WheelTicks`,
  :class:`~gpsvwo.types.WheelTwist` or :class:`~gpsvwo.types.WheelAngles`) into a
  :class:`WheelSegment`: the body twist ``ξ = (ω, v)`` of O, constant between two consecutive
  wheel stamps, with the white-noise density of eq. (3). Stops, counter resets and time gaps
  are handled here (and counted in :attr:`WheelModel.counters`).
- :class:`WheelPreintegrator` buffers the segments and answers
  ``delta(t0_ns, t1_ns) -> WheelDelta`` for any ``t0 < t1`` in the buffered span: the motion
  ``T_O0_O1`` integrated exactly on SE(3) (``T_{k+1} = T_k · Exp(ξ_k Δt_k)``), its 6×6
  covariance (ordering ``(δθ, δp)``, right perturbation ``T = T̂ · Exp(ξ)``) and, on request,
  Jacobians w.r.t. the wheel calibration and the two stamps.

Noise model (docs/frontend.md): every σ of :class:`WheelNoise` is the square root of a
continuous-time white-noise power spectral density — velocities in m/s/√Hz (= m/√s), rates in
rad/s/√Hz (= rad/√s). A wheel interval of length Δt therefore carries a velocity error of
variance ``σ²/Δt`` and the covariance of a delta does not depend on the wheel rate.
"""

from __future__ import annotations

import math
from collections import Counter
from dataclasses import dataclass
from typing import Annotated, ClassVar, TypeAlias

import numpy as np
from numpy.typing import NDArray

from gpsvwo.config import Range, Section
from gpsvwo.errors import CalibrationError, ConfigError, GpsvwoError
from gpsvwo.geometry import project_to_so3, se3_exp, skew
from gpsvwo.types import EncoderCalibration, WheelAngles, WheelTicks, WheelTwist

from .events import WheelDelta

F64: TypeAlias = NDArray[np.float64]
WheelMeasurement: TypeAlias = WheelTicks | WheelTwist | WheelAngles

__all__ = [
    "WheelNoise",
    "WheelSegment",
    "WheelModel",
    "WheelPreintegrator",
    "DeltaJacobians",
    "OutOfBufferError",
    "step_jacobians",
    "se3_right_jacobian_batch",
]

_NS = 1e-9
_I3 = np.eye(3)


class OutOfBufferError(GpsvwoError):
    """A requested stamp lies outside the span of wheel data held by the preintegrator."""


# --------------------------------------------------------------------------- noise
@dataclass(frozen=True)
class WheelNoise(Section):
    """White-noise densities of the wheel model, paper eqs. (2)–(3); defaults from Sec. V.

    The paper gives ``σ_nl = σ_nr = 0.01``, ``σ_ωx = σ_ωy = 0.01``, ``σ_vy = 0.1``,
    ``σ_vz = 0.01`` without units. We read every value as the square root of a continuous-time
    power spectral density (the usual MSCKF convention for propagation noise):

    - a velocity σ is in m/s/√Hz (= m/√s): after ``t`` seconds of pure noise the position
      error has σ·√t metres;
    - a rate σ is in rad/s/√Hz (= rad/√s).

    ``σ_nl``/``σ_nr`` are added to the tick count Δm in eq. (2), so read literally they would
    be ticks per wheel sample. 0.01 tick is 30× below the quantization of an integer counter
    (1/√12 ≈ 0.29 tick) and would make the wheels almost noise-free (KAIST: 5 µm per 10 ms
    step), so we take them as the density of the wheel *speed* noise instead:
    ``sigma_wheel_speed = 0.01 m/s/√Hz``. Per 10 ms KAIST sample this is 0.1 m/s, i.e. about
    2 ticks of the 4096-tick encoder — a plausible slip-plus-quantization level — and it
    makes the covariance independent of the wheel rate. Through eq. (2) it gives
    ``σ_vx = σ/√2`` and ``σ_ωz = √2·σ/b`` (both wheels equal, so ``v_x`` and ``ω_z`` are
    uncorrelated).

    Attributes:
        sigma_wheel_speed: σ of each wheel speed ``v_l``, ``v_r`` (paper σ_nl = σ_nr), m/s/√Hz.
        sigma_omega_xy: σ of the roll and pitch rates ``ω_x``, ``ω_y`` (eq. 3), rad/s/√Hz.
        sigma_vy: σ of the lateral velocity ``v_y`` (eq. 3), m/s/√Hz.
        sigma_vz: σ of the vertical velocity ``v_z`` (eq. 3), m/s/√Hz.
    """

    SECTION: ClassVar[str] = "frontend.wheel_noise"

    sigma_wheel_speed: Annotated[float, Range(gt=0)] = 0.01
    sigma_omega_xy: Annotated[float, Range(gt=0)] = 0.01
    sigma_vy: Annotated[float, Range(gt=0)] = 0.1
    sigma_vz: Annotated[float, Range(gt=0)] = 0.01

    def densities(self, wheelbase_m: float | None) -> F64:
        """Variance densities of the body twist ``(ω_x, ω_y, ω_z, v_x, v_y, v_z)``, eq. (3).

        Args:
            wheelbase_m: ``b`` of eq. (2), m. ``None`` (a twist source without encoder
                calibration): ``σ_ωz`` falls back to ``sigma_omega_xy``.

        Returns:
            (6,) ``σ²`` in (rad/s)²/Hz and (m/s)²/Hz.
        """
        s = self.sigma_wheel_speed
        s_wz = math.sqrt(2.0) * s / wheelbase_m if wheelbase_m else self.sigma_omega_xy
        return np.array([self.sigma_omega_xy**2, self.sigma_omega_xy**2, s_wz**2,
                         0.5 * s * s, self.sigma_vy**2, self.sigma_vz**2])


# --------------------------------------------------------------------------- segments
@dataclass(frozen=True, slots=True, eq=False)
class WheelSegment:
    """The body twist of O between two consecutive wheel stamps (constant in between).

    Attributes:
        t0_ns: start stamp, ns.
        t1_ns: end stamp, ns (> ``t0_ns``).
        twist: (6,) ``ξ = (ω, v)`` of O in O: rad/s then m/s.
        noise_density: (6,) white-noise variance densities of ``ξ`` ((rad/s)²/Hz, (m/s)²/Hz).
        H_twist_D_calib: (6, 3) ``∂ξ/∂(d_l, d_r, b)`` (1/s, per metre of each diameter and
            of the wheelbase), or None when the twist does not depend on the calibration.
        kind: ``"normal"``, ``"gap"`` (bridged time gap) or ``"reset"`` (bridged reset).
    """

    t0_ns: int
    t1_ns: int
    twist: F64
    noise_density: F64
    H_twist_D_calib: F64 | None = None
    kind: str = "normal"


class WheelModel:
    """Wheel measurements -> body-twist segments, paper eqs. (2)–(3).

    Per source:

    - :class:`WheelTicks`: eq. (2), ``v_l = Δm_l π d_l / (M Δt)`` (same for r),
      ``v_x = (v_l + v_r)/2``, ``ω_z = (v_r − v_l)/b``; the twist of eq. (3) is
      ``ω = (0, 0, ω_z)``, ``v = (v_x, 0, 0)``, exact over the interval (the counts are
      cumulative). A decrease of either counter is a reset (see below).
    - :class:`WheelAngles`: the same with the rolled distance ``Δangle · d/2`` (d from the
      calibration's diameters). Angles may decrease (reversing).
    - :class:`WheelTwist`: the interval uses the mean of its two end twists (trapezoid).
      Reported sigmas, when finite and > 0, replace ``σ_vx``/``σ_ωz``; they are per-message
      sigmas and are turned into densities as ``σ²·Δt``.

    Robustness (counted in :attr:`counters`):

    - ``samples``: measurements seen; ``segments``: segments produced.
    - ``standstill``: zero tick (or angle) deltas on both wheels, or a zero twist, give the
      zero twist of a stopped car. A parked car neither rolls nor tilts, so its noise
      densities are scaled by ``standstill_noise_scale`` (σ ×, variance ×²). The paper's
      densities are those of a moving car; accumulated over a 10 s stop at the red light,
      ``σ_ωx = 0.01 rad/√s`` alone would claim 1.8° of unseen roll, which the camera
      (without parallax at a stop) cannot take back.
    - ``stamp_not_increasing``: a stamp at or before the previous one; the measurement is
      ignored and the previous one stays the reference.
    - ``resets``: a counter decrease (ticks), or ``implausible_jumps``: a wheel speed above
      ``max_wheel_speed_mps`` (any source). The reading becomes the new reference and is never
      integrated as a jump; the interval before it holds the previous twist (zero if none)
      with noise inflated by ``gap_noise_scale``.
    - ``gaps``: an interval longer than ``max_gap_s``. Ticks and angles are cumulative, so
      the interval still knows the distance rolled and the heading change: it is bridged with
      the mean twist over the gap (zero if the car did not move); a twist source uses the
      mean of the two end twists. Either way the noise densities are inflated by
      ``gap_noise_scale`` (σ ×, variance ×²). A reset across a gap bridges with zero motion.

    Args:
        encoder: encoder intrinsics (needed for ticks and angles; optional for twists).
        noise: the white-noise densities.
        max_gap_s: longest normal interval between wheel stamps, s.
        gap_noise_scale: σ factor for bridged intervals (>= 1).
        max_wheel_speed_mps: fastest plausible wheel speed, m/s.
        standstill_noise_scale: σ factor for intervals in which neither wheel moved
            (0 < scale <= 1; 1 treats a stop like motion).
    """

    def __init__(self, encoder: EncoderCalibration | None, noise: WheelNoise | None = None, *,
                 max_gap_s: float = 0.5, gap_noise_scale: float = 10.0,
                 max_wheel_speed_mps: float = 60.0,
                 standstill_noise_scale: float = 0.01) -> None:
        if not (max_gap_s > 0.0 and math.isfinite(max_gap_s)):
            raise ConfigError(f"max_wheel_gap_s: must be finite and > 0, got {max_gap_s}")
        if not (gap_noise_scale >= 1.0 and math.isfinite(gap_noise_scale)):
            raise ConfigError(f"gap_noise_scale: must be finite and >= 1, got {gap_noise_scale}")
        if not (math.isfinite(standstill_noise_scale) and 0.0 < standstill_noise_scale <= 1.0):
            raise ConfigError("standstill_noise_scale: must be in (0, 1], got "
                              f"{standstill_noise_scale}")
        if not (max_wheel_speed_mps > 0.0):
            raise ConfigError(f"max_wheel_speed_mps: must be > 0, got {max_wheel_speed_mps}")
        self.encoder = encoder
        self.noise = noise if noise is not None else WheelNoise()
        self.max_gap_ns = int(round(max_gap_s * 1e9))
        self.gap_noise_scale = float(gap_noise_scale)
        self.max_wheel_speed_mps = float(max_wheel_speed_mps)
        self.counters: Counter[str] = Counter()
        b = encoder.wheelbase_m if encoder is not None else None
        self._q = self.noise.densities(b)
        self._q.setflags(write=False)
        self._q_gap = self._q * self.gap_noise_scale**2
        self._q_gap.setflags(write=False)
        self._q_still = self._q * float(standstill_noise_scale)**2
        self._q_still.setflags(write=False)
        self._zero6 = np.zeros(6)
        self._zero6.setflags(write=False)
        if encoder is not None:
            # metres per tick (eq. 2: π d / M) and per radian (d / 2)
            self._m_per_tick = (math.pi * encoder.left_diameter_m / encoder.resolution,
                                math.pi * encoder.right_diameter_m / encoder.resolution)
        self._prev: WheelMeasurement | None = None
        self._last: WheelSegment | None = None

    # ------------------------------------------------------------------- eq. (2)
    def wheel_speeds(self, d_left_ticks: float, d_right_ticks: float,
                     dt_s: float) -> tuple[float, float]:
        """Wheel speeds from tick deltas, paper eq. (2) without noise.

        ``v_l = Δm_l / (M Δt) · π d_l``, ``v_r = Δm_r / (M Δt) · π d_r``.

        Args:
            d_left_ticks, d_right_ticks: count differences, ticks.
            dt_s: time between the two readings, s (> 0).

        Returns:
            ``(v_l, v_r)`` in m/s.
        """
        if self.encoder is None:
            raise CalibrationError("wheel ticks need an encoder calibration "
                                   "(EncoderParameter.txt)")
        kl, kr = self._m_per_tick
        return d_left_ticks * kl / dt_s, d_right_ticks * kr / dt_s

    def body_twist(self, v_left: float, v_right: float) -> tuple[float, float]:
        """Forward speed and yaw rate of O from the wheel speeds, paper eq. (2).

        Args:
            v_left, v_right: wheel speeds, m/s.

        Returns:
            ``(v_x, ω_z)``: ``((v_l + v_r)/2, (v_r − v_l)/b)`` in m/s and rad/s.
        """
        if self.encoder is None:
            raise CalibrationError("the wheelbase needs an encoder calibration")
        return 0.5 * (v_left + v_right), (v_right - v_left) / self.encoder.wheelbase_m

    # ------------------------------------------------------------------- segments
    @property
    def last_stamp_ns(self) -> int | None:
        """Stamp of the current reference measurement (end of the covered span), ns."""
        return None if self._prev is None else self._prev.stamp_ns

    def update(self, m: WheelMeasurement) -> WheelSegment | None:
        """Take one wheel measurement; return the segment it closes (None for the first).

        Args:
            m: ticks, angles or twist (one kind per stream; the kind may not change).

        Returns:
            The :class:`WheelSegment` from the previous measurement's stamp to ``m``'s, or
            None (first measurement, or a measurement ignored for a non-increasing stamp).

        Raises:
            CalibrationError: ticks or angles without an encoder calibration.
            GpsvwoError: a measurement of a different kind than the previous one.
        """
        self.counters["samples"] += 1
        prev = self._prev
        if prev is None:
            if not isinstance(m, WheelTwist) and self.encoder is None:
                raise CalibrationError("wheel ticks/angles need an encoder calibration")
            self._prev = m
            return None
        if type(m) is not type(prev):
            raise GpsvwoError(f"wheel measurement kind changed from {type(prev).__name__} "
                              f"to {type(m).__name__}")
        dt_ns = m.stamp_ns - prev.stamp_ns
        if dt_ns <= 0:
            self.counters["stamp_not_increasing"] += 1
            return None
        dt = dt_ns * _NS
        gap = dt_ns > self.max_gap_ns
        if gap:
            self.counters["gaps"] += 1
        if isinstance(m, WheelTwist):
            assert isinstance(prev, WheelTwist)
            seg = self._from_twist(prev, m, dt, gap)
        else:
            seg = self._from_wheels(prev, m, dt, gap)
        self._prev = m
        self._last = seg
        self.counters["segments"] += 1
        return seg

    def _from_wheels(self, prev: WheelMeasurement, m: WheelMeasurement, dt: float,
                     gap: bool) -> WheelSegment:
        enc = self.encoder
        assert enc is not None
        if isinstance(m, WheelTicks):
            assert isinstance(prev, WheelTicks)
            dl, dr = m.left_ticks - prev.left_ticks, m.right_ticks - prev.right_ticks
            decreased = dl < 0 or dr < 0
            kl, kr = self._m_per_tick
            sl, sr = dl * kl, dr * kr  # rolled distances, m (eq. 2 numerators)
        else:
            assert isinstance(m, WheelAngles) and isinstance(prev, WheelAngles)
            decreased = False
            sl = (m.left_rad - prev.left_rad) * 0.5 * enc.left_diameter_m
            sr = (m.right_rad - prev.right_rad) * 0.5 * enc.right_diameter_m
        vl, vr = sl / dt, sr / dt
        implausible = max(abs(vl), abs(vr)) > self.max_wheel_speed_mps
        if decreased or implausible:
            self.counters["resets" if decreased else "implausible_jumps"] += 1
            return self._bridge(prev.stamp_ns, m.stamp_ns, gap)
        b = enc.wheelbase_m
        vx = 0.5 * (vl + vr)
        wz = (vr - vl) / b
        twist = np.array([0.0, 0.0, wz, vx, 0.0, 0.0])
        H = np.zeros((6, 3))
        dl_m, dr_m = enc.left_diameter_m, enc.right_diameter_m
        H[2, 0] = -vl / (b * dl_m)
        H[2, 1] = vr / (b * dr_m)
        H[2, 2] = -wz / b
        H[3, 0] = 0.5 * vl / dl_m
        H[3, 1] = 0.5 * vr / dr_m
        q = self._q_gap if gap else self._q
        if sl == 0.0 and sr == 0.0 and not gap:
            self.counters["standstill"] += 1
            q = self._q_still
        return WheelSegment(prev.stamp_ns, m.stamp_ns, twist, q, H, "gap" if gap else "normal")

    def _from_twist(self, prev: WheelTwist, m: WheelTwist, dt: float,
                    gap: bool) -> WheelSegment:
        v = 0.5 * (prev.v_mps + m.v_mps)
        w = 0.5 * (prev.omega_radps + m.omega_radps)
        if abs(v) > self.max_wheel_speed_mps:
            self.counters["implausible_jumps"] += 1
            return self._bridge(prev.stamp_ns, m.stamp_ns, gap)
        still = v == 0.0 and w == 0.0 and not gap
        q = self._q_still if still else self._q
        if still:
            self.counters["standstill"] += 1
        sv, sw = m.sigma_v_mps, m.sigma_omega_radps
        use_v = math.isfinite(sv) and sv > 0.0
        use_w = math.isfinite(sw) and sw > 0.0
        if use_v or use_w:
            self.counters["reported_sigma_used"] += 1
            q = q.copy()
            if use_v:
                q[3] = sv * sv * dt
            if use_w:
                q[2] = sw * sw * dt
        if gap:
            q = q * self.gap_noise_scale**2
        twist = np.array([0.0, 0.0, w, v, 0.0, 0.0])
        return WheelSegment(prev.stamp_ns, m.stamp_ns, twist, q, None,
                            "gap" if gap else "normal")

    def _bridge(self, t0: int, t1: int, gap: bool) -> WheelSegment:
        """Interval ending at a reset: hold the last twist (zero across a gap or at start)."""
        last = self._last
        if gap or last is None:
            return WheelSegment(t0, t1, self._zero6, self._q_gap, None, "reset")
        return WheelSegment(t0, t1, last.twist, self._q_gap, last.H_twist_D_calib, "reset")


# --------------------------------------------------------------------------- SE(3) helpers
def _exp_step(xi: F64, dt: float) -> tuple[F64, F64]:
    """``Exp(ξ dt)`` as ``(R, p)``; closed form for the planar twist ``(0,0,ω,v,0,0)``."""
    wx, wy, wz, vx, vy, vz = xi.tolist()
    if wx == 0.0 and wy == 0.0 and vy == 0.0 and vz == 0.0:
        th = wz * dt
        d = vx * dt
        c, s = math.cos(th), math.sin(th)
        if abs(th) < 1e-4:
            t2 = th * th
            sinc = 1.0 - t2 / 6.0 + t2 * t2 / 120.0
            cosc = th * (0.5 - t2 / 24.0 + t2 * t2 / 720.0)  # (1 - cos θ)/θ
        else:
            sinc = s / th
            cosc = (1.0 - c) / th
        R = np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])
        return R, np.array([d * sinc, d * cosc, 0.0])
    T = se3_exp(xi * dt)
    return T[:3, :3], T[:3, 3]


_D_SERIES = tuple((-1) ** k * (k - 1) / math.factorial(2 * k + 1) for k in range(2, 9))


def _coefs_batch(th: F64) -> tuple[F64, F64, F64, F64]:
    """Vectorized ``a = (1−cos θ)/θ²``, ``b = (θ−sin θ)/θ³``, ``c``, ``d`` of gpsvwo.geometry."""
    t2 = th * th
    if th.size and float(th.max()) < 0.1:  # the usual case: series only (exact in float64)
        a = 0.5 + t2 * (-1.0 / 24.0 + t2 * (1.0 / 720.0 + t2 * (-1.0 / 40320.0
                                                                + t2 / 3628800.0)))
        b = 1.0 / 6.0 + t2 * (-1.0 / 120.0 + t2 * (1.0 / 5040.0 + t2 * (
            -1.0 / 362880.0 + t2 / 39916800.0)))
        c = 1.0 / 24.0 + t2 * (-1.0 / 720.0 + t2 * (1.0 / 40320.0 + t2 * (
            -1.0 / 3628800.0 + t2 / 479001600.0)))
        d = np.full_like(th, _D_SERIES[-1])
        for k in _D_SERIES[-2::-1]:
            d = d * t2 + k
        return a, b, c, d
    big = th >= 0.1
    ths = np.where(big, th, 1.0)
    s = np.sin(ths)
    # a: series below 1e-4 (as geometry), else 2 sin²(θ/2)/θ²
    tiny = th < 1e-4
    tha = np.where(tiny, 1.0, th)
    sh = np.sin(0.5 * tha)
    a = np.where(tiny, 0.5 - t2 / 24.0 + t2 * t2 / 720.0, 2.0 * sh * sh / (tha * tha))
    b_ser = 1.0 / 6.0 + t2 * (-1.0 / 120.0 + t2 * (1.0 / 5040.0 + t2 * (
        -1.0 / 362880.0 + t2 / 39916800.0)))
    b = np.where(big, (ths - s) / ths**3, b_ser)
    c_ser = 1.0 / 24.0 + t2 * (-1.0 / 720.0 + t2 * (1.0 / 40320.0 + t2 * (
        -1.0 / 3628800.0 + t2 / 479001600.0)))
    c_cl = (0.5 - np.where(big, a, 0.5)) / (ths * ths)
    cc = np.where(big, c_cl, c_ser)
    mid = th >= 0.5
    thd = np.where(mid, th, 1.0)
    d_ser = np.zeros_like(th)
    for k in _D_SERIES[::-1]:
        d_ser = d_ser * t2 + k
    d_cl = (2.0 * thd - 3.0 * np.sin(thd) + thd * np.cos(thd)) / (2.0 * thd**5)
    d = np.where(mid, d_cl, d_ser)
    return a, b, cc, d


def se3_right_jacobian_batch(xi: F64) -> tuple[F64, F64]:
    """SE(3) right Jacobians of many twists at once (same formulas as gpsvwo.geometry).

    ``J_r(ξ) = [[J_r(φ), 0], [Q_r(φ, ρ), J_r(φ)]]``, ``ξ = (φ, ρ)``.

    Args:
        xi: (K, 6) twists ``(φ, ρ)``.

    Returns:
        ``(Jr_so3, Q)``: (K, 3, 3) ``J_r(φ)`` and (K, 3, 3) ``Q_r(φ, ρ)``.
    """
    phi, rho = xi[:, :3], xi[:, 3:]
    th = np.sqrt(np.einsum("ki,ki->k", phi, phi))
    a, b, c, d = _coefs_batch(th)
    a, b, c, d = (x[:, None, None] for x in (a, b, c, d))
    W = skew(phi)
    V = skew(rho)
    WW = W @ W
    Jr = _I3 - a * W + b * WW
    WV = W @ V
    VW = V @ W
    WVW = WV @ W
    Q = (-0.5 * V + b * (WV + VW - WVW) - c * (WW @ V + V @ WW - 3.0 * WVW)
         + d * (WVW @ W + W @ WVW))
    return Jr, Q


def step_jacobians(twist: F64, dt: float) -> tuple[F64, F64]:
    """Linearization of one constant-twist step ``T_{k+1} = T_k · Exp(ξ dt)``.

    With ``T_k = T̂_k Exp(δ_k)`` and the twist error ``n`` (constant over the step):
    ``δ_{k+1} ≈ A δ_k + B n``, ``A = Ad(Exp(−ξ dt))``, ``B = dt · J_r(ξ dt)``. The
    covariance of a step with white noise of density ``Q`` is then ``dt · J_r Q J_rᵀ``
    (eqs. 3–5 discretized exactly for a twist constant over the step).

    Args:
        twist: (6,) ``ξ = (ω, v)``, rad/s and m/s.
        dt: step length, s.

    Returns:
        ``(A, B)``: (6, 6) each, ordering ``(δθ, δp)``.
    """
    xi = np.asarray(twist, dtype=np.float64).reshape(1, 6)
    R, p = _exp_step(xi[0], dt)
    Rt = R.T
    A = np.zeros((6, 6))
    A[:3, :3] = Rt
    A[3:, 3:] = Rt
    A[3:, :3] = -Rt @ skew(p)  # Ad(T⁻¹) = [[Rᵀ,0],[-Rᵀ[p]×, Rᵀ]]
    Jr, Q = se3_right_jacobian_batch(xi * dt)
    B = np.zeros((6, 6))
    B[:3, :3] = Jr[0]
    B[3:, 3:] = Jr[0]
    B[3:, :3] = Q[0]
    return A, dt * B


# --------------------------------------------------------------------------- preintegration
@dataclass(frozen=True, slots=True, eq=False)
class DeltaJacobians:
    """First-order sensitivities of a :class:`WheelDelta` (right perturbation, ``(δθ, δp)``).

    ``Δ(c + δc, t0 + δt0, t1 + δt1) ≈ Δ̂ · Exp(H_delta_D_calib δc + H_delta_D_t0 δt0 +
    H_delta_D_t1 δt1)``.

    Attributes:
        H_delta_D_calib: (6, 3) w.r.t. ``(left_diameter_m, right_diameter_m, wheelbase_m)``
            (zero for twist sources), per metre.
        H_delta_D_t0: (6,) w.r.t. the start stamp, per second: ``−Ad(Δ⁻¹) ξ(t0)``.
        H_delta_D_t1: (6,) w.r.t. the end stamp, per second: ``ξ(t1)``.
    """

    H_delta_D_calib: F64
    H_delta_D_t0: F64
    H_delta_D_t1: F64


class WheelPreintegrator:
    """Bounded buffer of twist segments answering ``delta(t0, t1)`` for any buffered span.

    The segments must be contiguous (each starts where the previous ended). For each one the
    pose of O at its start is kept relative to an anchor (the oldest kept segment), built by
    ``T_{k+1} = T_k · Exp(ξ_k Δt_k)`` — exact for a twist constant over the step, so exact on
    circular arcs. A query splits the segments containing ``t0`` and ``t1``:

    - ``T_O0_O1 = T(t0)⁻¹ T(t1)`` with ``T(t) = T(s_i) · Exp(ξ_i (t − s_i))``;
    - ``Σ = Σ_k Ad(T(t1)⁻¹ T(e_k)) · τ_k J_r(ξ_k τ_k) Q_k J_r(ξ_k τ_k)ᵀ · Ad(...)ᵀ`` over the
      (clipped) segments ``k`` of length ``τ_k`` ending at ``e_k`` — the closed form of the
      recursion ``Σ_{k+1} = A Σ_k Aᵀ + B Q Bᵀ/τ`` of :func:`step_jacobians`, vectorized.

    Memory: :meth:`discard_before` drops the segments that end at or before a stamp (the
    driver calls it at each keyframe); the arrays are compacted and re-anchored when half of
    them is dead. ``max_segments`` is a hard cap (the oldest are dropped, counted under
    ``"overflow_dropped"``).

    Args:
        max_segments: most segments kept.
    """

    def __init__(self, max_segments: int = 100_000) -> None:
        if max_segments < 2:
            raise ConfigError(f"max_buffer_segments: must be >= 2, got {max_segments}")
        self.max_segments = int(max_segments)
        self.counters: Counter[str] = Counter()
        self._alloc(min(256, self.max_segments))
        self._h = 0  # first live segment
        self._n = 0  # one past the last
        self._R_end = np.eye(3)
        self._p_end = np.zeros(3)
        self._dist_end = 0.0
        self._t_end: int | None = None

    def _alloc(self, cap: int) -> None:
        self._ts = np.zeros(cap + 1, np.int64)  # ts[n] = end of the last segment
        self._xi = np.zeros((cap, 6))
        self._q = np.zeros((cap, 6))
        self._G = np.zeros((cap, 6, 3))
        self._R = np.zeros((cap + 1, 3, 3))  # pose at each segment start (and at the end)
        self._p = np.zeros((cap + 1, 3))
        self._dist = np.zeros(cap + 1)

    @property
    def capacity(self) -> int:
        """Allocated segment slots (memory bound check)."""
        return int(self._xi.shape[0])

    def __len__(self) -> int:
        return self._n - self._h

    @property
    def t_begin_ns(self) -> int | None:
        """Start of the buffered span, ns (None when empty)."""
        return int(self._ts[self._h]) if self._n > self._h else self._t_end

    @property
    def t_end_ns(self) -> int | None:
        """End of the buffered span, ns (None before the first segment)."""
        return self._t_end

    # ------------------------------------------------------------------- input
    def add(self, seg: WheelSegment) -> None:
        """Append a :class:`WheelSegment` (see :meth:`add_segment`)."""
        self.add_segment(seg.t0_ns, seg.t1_ns, seg.twist, seg.noise_density,
                         seg.H_twist_D_calib)

    def add_segment(self, t0_ns: int, t1_ns: int, twist: F64, noise_density: F64,
                    H_twist_D_calib: F64 | None = None) -> None:
        """Append one constant-twist segment ``[t0_ns, t1_ns]``.

        Args:
            t0_ns: start, ns; must equal the end of the previous segment (if any).
            t1_ns: end, ns (> ``t0_ns``).
            twist: (6,) ``ξ = (ω, v)``, rad/s and m/s.
            noise_density: (6,) variance densities of ``ξ``, (rad/s)²/Hz and (m/s)²/Hz.
            H_twist_D_calib: optional (6, 3) ``∂ξ/∂(d_l, d_r, b)``.

        Raises:
            GpsvwoError: non-contiguous or empty segment.
        """
        if t1_ns <= t0_ns:
            raise GpsvwoError(f"wheel segment must have t1 > t0, got [{t0_ns}, {t1_ns}]")
        if self._t_end is not None and t0_ns != self._t_end:
            raise GpsvwoError(f"wheel segment starts at {t0_ns} ns but the buffer ends at "
                              f"{self._t_end} ns (segments must be contiguous)")
        if self._n - self._h >= self.max_segments:
            self.counters["overflow_dropped"] += 1
            self._h += 1
        if self._n >= self.capacity:
            self._make_room()
        i = self._n
        if i == self._h:  # empty buffer: (re)start the anchor here
            self._ts[i] = t0_ns
            self._R[i] = self._R_end
            self._p[i] = self._p_end
            self._dist[i] = self._dist_end
        dt = (t1_ns - t0_ns) * _NS
        self._xi[i] = twist
        self._q[i] = noise_density
        if H_twist_D_calib is None:
            self._G[i] = 0.0
        else:
            self._G[i] = H_twist_D_calib
        dR, dp = _exp_step(self._xi[i], dt)
        R = self._R_end
        self._p_end = self._p_end + R @ dp
        self._R_end = R @ dR
        self._dist_end += abs(float(self._xi[i, 3])) * dt
        self._n = i + 1
        self._ts[i + 1] = t1_ns
        self._R[i + 1] = self._R_end
        self._p[i + 1] = self._p_end
        self._dist[i + 1] = self._dist_end
        self._t_end = t1_ns
        self.counters["segments"] += 1

    def _make_room(self) -> None:
        live = self._n - self._h
        cap = self.capacity
        # up to 1.25 × max_segments slots, so that at the hard cap a compaction (O(max)) runs
        # only every max/4 segments
        cap_limit = self.max_segments + max(1, self.max_segments // 4)
        if live > cap // 2 and cap < cap_limit:
            new_cap = min(2 * cap, cap_limit)
        else:
            new_cap = cap
        h, n = self._h, self._n
        # re-anchor at the first live segment's start pose
        R0 = project_to_so3(self._R[h])
        p0 = self._p[h].copy()
        R0t = R0.T
        ts, xi, q, G = self._ts[h:n + 1].copy(), self._xi[h:n].copy(), self._q[h:n].copy(), \
            self._G[h:n].copy()
        Rs = R0t @ self._R[h:n + 1]
        ps = (self._p[h:n + 1] - p0) @ R0  # rows: R0ᵀ (p - p0)
        dist = self._dist[h:n + 1] - self._dist[h]
        if new_cap != cap:
            self._alloc(new_cap)
        self._ts[:live + 1] = ts
        self._xi[:live] = xi
        self._q[:live] = q
        self._G[:live] = G
        self._R[:live + 1] = Rs
        self._p[:live + 1] = ps
        self._dist[:live + 1] = dist
        self._h, self._n = 0, live
        self._R_end = project_to_so3(Rs[live]) if live else np.eye(3)
        self._R[live] = self._R_end
        self._p_end = ps[live].copy()
        self._dist_end = float(dist[live])
        self.counters["compactions"] += 1

    def discard_before(self, t_ns: int) -> None:
        """Forget the segments that end at or before ``t_ns`` (deltas from ``t_ns`` on stay).

        Args:
            t_ns: stamp, ns.
        """
        if self._n == self._h:
            return
        k = int(np.searchsorted(self._ts[self._h + 1:self._n + 1], t_ns, side="right"))
        self._h += min(k, self._n - self._h - 1)  # keep at least the last segment
        if self._h > self.capacity // 2:
            self._make_room()

    # ------------------------------------------------------------------- queries
    def _locate(self, t0_ns: int, t1_ns: int) -> tuple[int, int]:
        h, n = self._h, self._n
        if n == h or t0_ns < self._ts[h] or t1_ns > self._ts[n]:
            span = (f"[{self._ts[h]}, {self._ts[n]}] ns" if n > h else "empty")
            raise OutOfBufferError(f"wheel delta [{t0_ns}, {t1_ns}] ns is outside the "
                                   f"buffered wheel data {span}")
        ts = self._ts[h:n]
        i0 = h + int(np.searchsorted(ts, t0_ns, side="right")) - 1
        i1 = h + int(np.searchsorted(ts, t1_ns, side="left")) - 1
        return i0, i1

    def _pose_at(self, i: int, t_ns: int) -> tuple[F64, F64]:
        dt_ns = t_ns - int(self._ts[i])
        if dt_ns == 0:
            return self._R[i], self._p[i]
        if t_ns == self._ts[i + 1]:
            return self._R[i + 1], self._p[i + 1]
        dR, dp = _exp_step(self._xi[i], dt_ns * _NS)
        R = self._R[i]
        return R @ dR, self._p[i] + R @ dp

    def delta(self, t0_ns: int, t1_ns: int) -> WheelDelta:
        """Preintegrated motion of O from ``t0_ns`` to ``t1_ns``, eqs. (3)–(5).

        Args:
            t0_ns: start, ns, inside the buffered span.
            t1_ns: end, ns, ``t0_ns <= t1_ns <= t_end_ns``.

        Returns:
            :class:`~gpsvwo.frontend.events.WheelDelta` with ``R_O0_O1`` (3, 3), ``p_O0_O1`` (3,) m,
            covariance (6, 6) of ``(δθ, δp)`` in (rad², m²) and the distance rolled (m).

        Raises:
            OutOfBufferError: a stamp outside the buffered span.
            GpsvwoError: ``t1_ns < t0_ns``.
        """
        return self._delta(t0_ns, t1_ns, jacobians=False)[0]

    def delta_with_jacobians(self, t0_ns: int, t1_ns: int) -> tuple[WheelDelta, DeltaJacobians]:
        """:meth:`delta` plus its :class:`DeltaJacobians` (calibration and stamps)."""
        d, J = self._delta(t0_ns, t1_ns, jacobians=True)
        assert J is not None
        return d, J

    def _delta(self, t0_ns: int, t1_ns: int,
               jacobians: bool) -> tuple[WheelDelta, DeltaJacobians | None]:
        if t1_ns < t0_ns:
            raise GpsvwoError(f"wheel delta needs t0 <= t1, got [{t0_ns}, {t1_ns}]")
        h, n = self._h, self._n
        if t1_ns == t0_ns:
            if n > h and not (self._ts[h] <= t0_ns <= self._ts[n]):
                self._locate(t0_ns, t1_ns)  # raises OutOfBufferError
            d0 = WheelDelta.identity(t0_ns)
            if not jacobians:
                return d0, None
            xi0 = np.zeros(6)
            if n > h:
                i = h + int(np.searchsorted(self._ts[h:n], t0_ns, side="right")) - 1
                xi0 = self._xi[min(max(i, h), n - 1)].copy()
            return d0, DeltaJacobians(np.zeros((6, 3)), -xi0, xi0)
        i0, i1 = self._locate(t0_ns, t1_ns)
        R0, p0 = self._pose_at(i0, t0_ns)
        R1, p1 = self._pose_at(i1, t1_ns)
        R0t = R0.T
        R01 = R0t @ R1
        p01 = R0t @ (p1 - p0)
        # clipped segment lengths
        ts = self._ts
        starts = ts[i0:i1 + 1].copy()
        ends = ts[i0 + 1:i1 + 2].copy()
        starts[0] = t0_ns
        ends[-1] = t1_ns
        tau = (ends - starts) * _NS
        xi = self._xi[i0:i1 + 1]
        # end pose of each clipped segment relative to T(t1): M_k = T(t1)⁻¹ T(e_k)
        R1t = R1.T
        Re = self._R[i0 + 1:i1 + 2].copy()
        pe = self._p[i0 + 1:i1 + 2].copy()
        Re[-1] = R1
        pe[-1] = p1
        Rm = R1t @ Re  # (K, 3, 3)
        pm = (pe - p1) @ R1  # rows: R1ᵀ (p_e − p1)
        Jr, Q = se3_right_jacobian_batch(xi * tau[:, None])
        RJ = Rm @ Jr
        # Ad(M) J_r(ξτ) = [[R J, 0], [[p]× R J + R Q, R J]]
        L = np.zeros((len(tau), 6, 6))
        L[:, :3, :3] = RJ
        L[:, 3:, 3:] = RJ
        L[:, 3:, :3] = skew(pm) @ RJ + Rm @ Q
        Ls = L * np.sqrt(tau[:, None] * self._q[i0:i1 + 1])[:, None, :]
        cov = np.einsum("kij,klj->il", Ls, Ls)
        cov = 0.5 * (cov + cov.T)
        dist0 = self._dist[i0] + abs(float(xi[0, 3])) * (t0_ns - int(ts[i0])) * _NS
        dist1 = self._dist[i1] + abs(float(xi[-1, 3])) * (t1_ns - int(ts[i1])) * _NS
        d = WheelDelta(t0_ns, t1_ns, R01, p01, cov, float(dist1 - dist0))
        if not jacobians:
            return d, None
        H_c = np.einsum("kij,kjl->il", L * tau[:, None, None], self._G[i0:i1 + 1])
        # Ad(Δ⁻¹) ξ0 with Δ⁻¹ = [R01ᵀ, −R01ᵀ p01]
        x0 = self._xi[i0]
        R10 = R01.T
        w = R10 @ x0[:3]
        v = R10 @ x0[3:] - np.cross(R10 @ p01, w)
        H_t0 = -np.concatenate((w, v))
        return d, DeltaJacobians(H_c, H_t0, self._xi[i1].copy())
