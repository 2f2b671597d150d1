"""Simulated sensors of the KAIST car: rear-wheel encoders, consumer and VRS GPS, the camera.

All models act on the exact trajectory (:class:`~gpsvwo.simulation.trajectory.DriveTrajectory`)
and never look at an estimator:

* **Encoders** (:func:`simulate_encoders`): each rear wheel's rolled distance is the
  integral of its contact point's velocity along the rolling direction (no slip: the 3-D
  arc length of the contact path), evaluated on a grid at twice the encoder rate; the count
  is ``floor(rolled * resolution / (pi * d) + phase)`` with a random phase in [0, 1), like a
  real incremental encoder. Optional slip bursts make one or both wheels turn more (or less)
  than they roll; an optional wrong calibration is written while the truth is kept.
* **GPS** (:func:`simulate_gps`): the antenna ``p_E_G = p_E_O + R_E_O p_O_G`` plus noise:
  ``white`` = N(0, diag(1, 1, 4)) m² with the honest covariance (paper Sec. V-A, eq. 33), or
  ``kaist`` = first-order Gauss-Markov bias + white noise + multipath jumps, reported with a
  covariance that wanders and is optimistic in some windows. Outage windows remove fixes.
* **VRS** (:func:`simulate_vrs`): centimetre-level white noise, RTK fixed (``fix_state`` 4).
* **Camera** (:class:`FeatureProjector`): for a camera pose, the landmarks in front of the
  camera, inside the image, within range, facing the camera (facades and road) and not
  hidden by a nearer quad, projected with :func:`gpsvwo.camera.project`.
"""

from __future__ import annotations

import math
from collections.abc import Iterator
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from gpsvwo.camera import in_image, pixels_to_normalized, project
from gpsvwo.geometry import project_to_so3
from gpsvwo.simulation.config import (
    OUTAGE_SPACING_S,
    GpsConfig,
    GpsModel,
    VrsConfig,
    WheelConfig,
)
from gpsvwo.simulation.scene import QuadKind, Scene
from gpsvwo.simulation.trajectory import DriveTrajectory
from gpsvwo.types import CameraCalibration, EncoderCalibration, FloatArray, IntArray

__all__ = [
    "KAIST_R_O_C_PUBLISHED",
    "KAIST_R_O_C",
    "KAIST_P_O_C",
    "KAIST_CAMERA",
    "EncoderData",
    "AntennaFixes",
    "GpsData",
    "VrsData",
    "simulate_encoders",
    "gauss_markov",
    "plan_outages",
    "simulate_gps",
    "simulate_vrs",
    "FeatureProjector",
    "observe_frames",
    "pool_worker_init",
    "sensor_stamps_ns",
]

#: Published ``Vehicle2Stereo.txt`` rotation (not exactly orthonormal).
KAIST_R_O_C_PUBLISHED: FloatArray = np.array([
    [-0.00680499, -0.0153215, 0.99985],
    [-0.999977, 0.000334627, -0.00680066],
    [-0.000230383, -0.999883, -0.0153234]])
#: The published rotation projected onto SO(3) (SVD): ``R_O_C`` of the simulated car.
KAIST_R_O_C: FloatArray = project_to_so3(KAIST_R_O_C_PUBLISHED)
#: Published ``Vehicle2Stereo.txt`` translation: the left camera in O, m.
KAIST_P_O_C: FloatArray = np.array([1.64239, 0.247401, 1.58411])
#: KAIST's left camera: 1280x560, pinhole + plumb_bob (published values, no skew).
KAIST_CAMERA = CameraCalibration(
    width=1280, height=560,
    K=np.array([[816.90, 0.0, 608.51], [0.0, 811.57, 263.48], [0.0, 0.0, 1.0]]),
    distortion=np.array([-0.056143, 0.139526, -0.0012156, -0.00097281, -0.080878]),
    distortion_model="plumb_bob")


def sensor_stamps_ns(rate_hz: float, duration_s: float, phase_ns: int = 0) -> IntArray:
    """Regular stamps ``phase + k * period`` (ns, relative to the start) within the drive.

    Args:
        rate_hz: rate, Hz (the period is rounded to whole ns).
        duration_s: drive duration, s.
        phase_ns: offset of the first stamp, ns.

    Returns:
        (N,) int64 stamps relative to the start of the drive, ns.
    """
    period = int(round(1e9 / rate_hz))
    end = int(math.floor(duration_s * 1e9))
    if end < phase_ns:
        return np.zeros(0, dtype=np.int64)
    return np.arange(phase_ns, end + 1, period, dtype=np.int64)


# --------------------------------------------------------------------------- encoders
@dataclass(frozen=True, eq=False)
class EncoderData:
    """Simulated encoder readings and what produced them.

    Attributes:
        stamps_ns: (N,) stamps relative to the start, ns.
        left_ticks: (N,) cumulative left counts.
        right_ticks: (N,) cumulative right counts.
        left_rolled_m: (N,) true rolled distance of the left wheel, m.
        right_rolled_m: (N,) true rolled distance of the right wheel, m.
        true_calibration: the car's real wheel constants.
        written_calibration: what ``EncoderParameter.txt`` says.
        slip_bursts: ``{"t_s", "duration_s", "wheel", "fraction"}`` for each burst.
    """

    stamps_ns: IntArray
    left_ticks: IntArray
    right_ticks: IntArray
    left_rolled_m: FloatArray
    right_rolled_m: FloatArray
    true_calibration: EncoderCalibration
    written_calibration: EncoderCalibration
    slip_bursts: list[dict[str, Any]] = field(default_factory=list)


def _rolled_distance(traj: DriveTrajectory, t: FloatArray,
                     chunk: int = 200_000) -> tuple[FloatArray, FloatArray]:
    """Cumulative rolled distance of the left and right wheels on the time grid ``t`` (m)."""
    n = t.size
    inc_l = np.zeros(n)
    inc_r = np.zeros(n)
    prev: tuple[FloatArray, FloatArray, FloatArray] | None = None
    for a in range(0, n, chunk):
        pl, pr, f = traj.wheel_contacts(t[a:a + chunk])
        if prev is not None:
            pl = np.concatenate([prev[0], pl])
            pr = np.concatenate([prev[1], pr])
            f = np.concatenate([prev[2], f])
            lo = a - 1
        else:
            lo = 0
        fm = 0.5 * (f[1:] + f[:-1])
        inc_l[lo + 1:lo + pl.shape[0]] = np.einsum("ij,ij->i", np.diff(pl, axis=0), fm)
        inc_r[lo + 1:lo + pr.shape[0]] = np.einsum("ij,ij->i", np.diff(pr, axis=0), fm)
        prev = (pl[-1:], pr[-1:], f[-1:])
    return np.maximum(inc_l, 0.0), np.maximum(inc_r, 0.0)


def simulate_encoders(traj: DriveTrajectory, cfg: WheelConfig, duration_s: float,
                      rng: np.random.Generator) -> EncoderData:
    """Cumulative ticks of both rear wheels at ``cfg.rate_hz``.

    Rolled distance ``L(t) = int (dp_contact/dt) . x_road dt`` (trapezoid on a grid at twice
    the encoder rate, exact to well below a tick); ticks
    ``floor((L + slip) * resolution / (pi * d_true) + phase)``.

    Args:
        traj: the drive.
        cfg: encoder configuration (true constants, written-calibration scales, slip).
        duration_s: drive duration, s.
        rng: generator of the phases and slip bursts.

    Returns:
        the readings, the true rolled distances and both calibrations.
    """
    stamps = sensor_stamps_ns(cfg.rate_hz, duration_s)
    period = int(round(1e9 / cfg.rate_hz))
    fine = np.arange(2 * (stamps.size - 1) + 1, dtype=np.float64) * (0.5 * period * 1e-9)
    inc_l, inc_r = _rolled_distance(traj, fine)
    roll_l, roll_r = np.cumsum(inc_l), np.cumsum(inc_r)
    meas_l, meas_r = inc_l.copy(), inc_r.copy()
    bursts: list[dict[str, Any]] = []
    length_km = traj.length_m / 1000.0
    phase = rng.uniform(0.0, 1.0, size=2)
    n_b = int(rng.poisson(cfg.slip_bursts_per_km * length_km)) if cfg.slip_bursts_per_km > 0 \
        else 0
    if n_b:
        s_b = rng.uniform(min(50.0, traj.length_m / 2), max(traj.length_m - 50.0, 1.0), size=n_b)
        t_b = traj.profile.time_at(np.sort(s_b))
        dur = rng.uniform(cfg.slip_burst_s[0], cfg.slip_burst_s[1], size=n_b)
        which = rng.integers(0, 3, size=n_b)
        frac = rng.uniform(cfg.slip_fraction[0], cfg.slip_fraction[1], size=n_b) \
            * rng.choice([-1.0, 1.0], size=n_b)
        for k in range(n_b):
            m = (fine > t_b[k]) & (fine <= t_b[k] + dur[k])
            wheel = ("left", "right", "both")[int(which[k])]
            if wheel in ("left", "both"):
                meas_l[m] *= 1.0 + frac[k]
            if wheel in ("right", "both"):
                meas_r[m] *= 1.0 + frac[k]
            bursts.append({"t_s": float(t_b[k]), "duration_s": float(dur[k]), "wheel": wheel,
                           "fraction": float(frac[k])})
    cum_l, cum_r = np.cumsum(meas_l)[::2], np.cumsum(meas_r)[::2]
    res = cfg.resolution
    ticks_l = np.floor(cum_l * res / (math.pi * cfg.left_diameter_m) + phase[0])
    ticks_r = np.floor(cum_r * res / (math.pi * cfg.right_diameter_m) + phase[1])
    true = EncoderCalibration(float(res), cfg.left_diameter_m, cfg.right_diameter_m,
                              cfg.wheelbase_m)
    written = EncoderCalibration(
        float(res), cfg.left_diameter_m * cfg.written_left_diameter_scale,
        cfg.right_diameter_m * cfg.written_right_diameter_scale,
        cfg.wheelbase_m * cfg.written_wheelbase_scale)
    return EncoderData(stamps, ticks_l.astype(np.int64), ticks_r.astype(np.int64),
                       roll_l[::2], roll_r[::2], true, written, bursts)


# --------------------------------------------------------------------------- GPS
def plan_outages(cfg: GpsConfig, duration_s: float, length_km: float,
                 rng: np.random.Generator) -> tuple[list[tuple[float, float]], list[float]]:
    """Outage windows ``(start_s, duration_s)``: explicit, placed and random ones.

    Placed and random windows keep ``outage_margin_s`` from both ends of the drive and
    :data:`~gpsvwo.simulation.config.OUTAGE_SPACING_S` (10 s) from every other window. The
    placed ones (``outage_durations_s``) go first, longest first, then the random ones. A
    start is drawn uniformly; after 200 draws that all collide, it is drawn uniformly from
    the start times still free (computed exactly), so a drive of at least
    :meth:`GpsConfig.outages_min_duration_s` always holds every placed outage.

    Returns:
        the windows sorted by start, and the durations that could not be placed.
    """
    windows = [(float(a), float(d)) for a, d in cfg.outages if a < duration_s]
    wanted = sorted((float(d) for d in cfg.outage_durations_s), reverse=True)
    if cfg.outage_rate_per_km > 0:
        n = int(rng.poisson(cfg.outage_rate_per_km * length_km))
        wanted += sorted(rng.uniform(cfg.random_outage_s[0], cfg.random_outage_s[1],
                                     size=n).tolist(), reverse=True)
    missed: list[float] = []
    lo, hi = cfg.outage_margin_s, duration_s - cfg.outage_margin_s
    gap = OUTAGE_SPACING_S
    for d in wanted:
        ok = False
        for _ in range(200):
            if hi - d <= lo:
                break
            a = float(rng.uniform(lo, hi - d))
            if all(a + d + gap <= w0 or w0 + wd + gap <= a for w0, wd in windows):
                windows.append((a, d))
                ok = True
                break
        if not ok and hi - d > lo:
            a_free = _free_start(lo, hi - d, [(w0 - d - gap, w0 + wd + gap)
                                              for w0, wd in windows], rng)
            if a_free is not None:
                windows.append((a_free, d))
                ok = True
        if not ok:
            missed.append(d)
    return sorted(windows), missed


def _free_start(lo: float, hi: float, blocked: list[tuple[float, float]],
                rng: np.random.Generator) -> float | None:
    """A start drawn uniformly from ``[lo, hi)`` minus the open intervals ``blocked``."""
    free: list[tuple[float, float]] = []
    at = lo
    for b0, b1 in sorted(blocked):
        if b0 > at:
            free.append((at, min(b0, hi)))
        at = max(at, b1)
        if at >= hi:
            break
    if at < hi:
        free.append((at, hi))
    free = [(a, b) for a, b in free if b > a]
    total = sum(b - a for a, b in free)
    if total <= 0:
        return None
    u = float(rng.uniform(0.0, total))
    for a, b in free:
        if u < b - a:
            return a + u
        u -= b - a
    return free[-1][1] - 1e-9 * total


def _in_windows(t: ArrayLike, windows: list[tuple[float, float]]) -> NDArray[np.bool_]:
    t = np.asarray(t, dtype=np.float64)
    m = np.zeros(t.shape, dtype=bool)
    for a, d in windows:
        m |= (t >= a) & (t < a + d)
    return m


def gauss_markov(rng: np.random.Generator, t: ArrayLike, sigma: ArrayLike,
                 tau: float) -> FloatArray:
    """First-order Gauss-Markov process sampled exactly at times ``t``.

    ``b_{k+1} = phi b_k + sqrt(1 - phi²) sigma w_k``, ``phi = exp(-dt / tau)``, stationary
    from the start. ``sigma``: (D,) stationary 1-sigma per axis; returns (N, D).
    """
    t = np.asarray(t, dtype=np.float64)
    sigma = np.asarray(sigma, dtype=np.float64)
    n, dim = t.size, sigma.size
    out = np.zeros((n, dim))
    if n == 0:
        return out
    w = rng.standard_normal((n, dim))
    out[0] = sigma * w[0]
    phi = np.exp(-np.diff(t) / tau)
    q = np.sqrt(1.0 - phi * phi)
    for k in range(1, n):
        out[k] = phi[k - 1] * out[k - 1] + q[k - 1] * sigma * w[k]
    return out


@dataclass(frozen=True, eq=False)
class AntennaFixes:
    """Simulated fixes of a receiver (the common part of :class:`GpsData` and
    :class:`VrsData`).

    Attributes:
        stamps_ns: (N,) stamps relative to the start, ns.
        p_E_G: (N, 3) measured antenna positions in E, m.
    """

    stamps_ns: IntArray
    p_E_G: FloatArray


@dataclass(frozen=True, eq=False)
class GpsData(AntennaFixes):
    """Simulated consumer-GPS fixes (only those outside the outages).

    Attributes:
        p_E_G_true: (N, 3) true antenna positions, m.
        p_E_O_true: (N, 3) true vehicle positions at the same stamps, m.
        cov_enu: (N, 3, 3) reported ENU covariances, m².
        multipath: (N,) the fix carries a multipath jump.
        optimistic: (N,) the reported covariance was scaled down (optimistic window).
        outages: outage windows ``(start_s, duration_s)``.
        missed_outages: requested outage durations that did not fit in the drive, s.
        multipath_events: ``{"t_s", "duration_s", "offset_m"}`` for each jump.
    """

    p_E_G_true: FloatArray
    p_E_O_true: FloatArray
    cov_enu: FloatArray
    multipath: NDArray[np.bool_]
    optimistic: NDArray[np.bool_]
    outages: list[tuple[float, float]]
    missed_outages: list[float]
    multipath_events: list[dict[str, Any]] = field(default_factory=list)

    @property
    def error_m(self) -> FloatArray:
        """(N, 3) measurement errors ``p_E_G - p_E_G_true``, m."""
        return np.asarray(self.p_E_G - self.p_E_G_true, dtype=np.float64)


def _antenna(traj: DriveTrajectory, t: ArrayLike,
             p_O_G: FloatArray) -> tuple[FloatArray, FloatArray, FloatArray]:
    R, p = traj.pose(t)
    return p + R @ p_O_G, p, R


def simulate_gps(traj: DriveTrajectory, cfg: GpsConfig, duration_s: float,
                 rng: np.random.Generator, *, phase_ns: int = 7_000_000) -> GpsData:
    """Consumer-GPS fixes at ``cfg.rate_hz`` with the configured noise model and outages.

    ``white``: ``e ~ N(0, diag(white_sigma²))``, reported covariance ``diag(white_sigma²)``.
    ``kaist``: ``e = b + w + m`` with ``b`` a first-order Gauss-Markov bias (sigma
    ``bias_sigma_h/v``, time constant ``bias_tau_s``), ``w ~ N(0, diag(white_sigma²))`` and
    ``m`` a multipath jump (Poisson at ``multipath_per_min``, horizontal size uniform in
    ``multipath_m``, a third of it vertically, for ``multipath_s``). The reported sigma is
    ``reported_sigma_h/v`` times a slowly wandering factor (log-normal, 0.4 in log, 120 s),
    times ``optimistic_scale`` inside optimistic windows (``optimistic_fraction`` of the
    time); half of the multipath jumps inflate it threefold, half go unnoticed.

    Args:
        traj: the drive.
        cfg: GPS configuration.
        duration_s: drive duration, s.
        rng: generator of the noise, the outages and the windows.
        phase_ns: first stamp after the start, ns.

    Returns:
        the fixes outside the outages.
    """
    rng_out, rng_noise, rng_mp, rng_cov = rng.spawn(4)
    stamps = sensor_stamps_ns(cfg.rate_hz, duration_s, phase_ns)
    t = stamps * 1e-9
    lever = np.asarray(cfg.lever_arm_m, dtype=np.float64)
    p_G, p_O, _ = _antenna(traj, t, lever)
    n = t.size
    white = rng_noise.standard_normal((n, 3)) * np.asarray(cfg.white_sigma_m)
    mp_mask = np.zeros(n, dtype=bool)
    opt_mask = np.zeros(n, dtype=bool)
    events: list[dict[str, Any]] = []
    if cfg.model is GpsModel.WHITE:
        err = white
        cov = np.broadcast_to(np.diag(np.square(cfg.white_sigma_m)), (n, 3, 3)).copy()
    else:
        sig_b = np.array([cfg.bias_sigma_h_m, cfg.bias_sigma_h_m, cfg.bias_sigma_v_m])
        bias = gauss_markov(rng_noise, t, sig_b, cfg.bias_tau_s)
        jumps = np.zeros((n, 3))
        rate_s = cfg.multipath_per_min / 60.0
        ts = 0.0
        while rate_s > 0:
            ts += float(rng_mp.exponential(1.0 / rate_s))
            if ts >= duration_s:
                break
            d = float(rng_mp.uniform(*cfg.multipath_s))
            size = float(rng_mp.uniform(*cfg.multipath_m))
            ang = float(rng_mp.uniform(0.0, 2 * math.pi))
            off = np.array([size * math.cos(ang), size * math.sin(ang),
                            float(rng_mp.normal(0.0, size / 3.0))])
            seen = bool(rng_mp.uniform() < 0.5)
            m = (t >= ts) & (t < ts + d)
            jumps[m] += off
            mp_mask |= m
            events.append({"t_s": ts, "duration_s": d, "offset_m": off.tolist(),
                           "reported": seen})
            ts += d
        err = bias + white + jumps
        # reported sigma: slow log-normal wander, optimistic windows, some multipath seen
        wander = np.exp(0.4 * gauss_markov(rng_cov, t, np.ones(1), 120.0)[:, 0])
        opt_mask = _optimistic_windows(rng_cov, t, duration_s, cfg)
        scale = wander * np.where(opt_mask, cfg.optimistic_scale, 1.0)
        for ev in events:
            if ev["reported"]:
                scale[(t >= ev["t_s"]) & (t < ev["t_s"] + ev["duration_s"])] *= 3.0
        sh, sv = cfg.reported_sigma_h_m * scale, cfg.reported_sigma_v_m * scale
        cov = np.zeros((n, 3, 3))
        cov[:, 0, 0] = sh * sh
        cov[:, 1, 1] = sh * sh
        cov[:, 2, 2] = sv * sv
    windows, missed = plan_outages(cfg, duration_s, traj.length_m / 1000.0, rng_out)
    keep = ~_in_windows(t, windows)
    return GpsData(stamps[keep], (p_G + err)[keep], p_G[keep], p_O[keep], cov[keep],
                   mp_mask[keep], opt_mask[keep], windows, missed, events)


def _optimistic_windows(rng: np.random.Generator, t: ArrayLike, duration_s: float,
                        cfg: GpsConfig) -> NDArray[np.bool_]:
    """Alternating honest/optimistic windows covering ``optimistic_fraction`` of the time."""
    t = np.asarray(t, dtype=np.float64)
    mask = np.zeros(t.shape, dtype=bool)
    f = cfg.optimistic_fraction
    if f <= 0:
        return mask
    lo, hi = cfg.optimistic_window_s
    mean_on = 0.5 * (lo + hi)
    mean_off = mean_on * (1.0 - f) / f
    ts = float(rng.exponential(mean_off))
    while ts < duration_s:
        d = float(rng.uniform(lo, hi))
        mask |= (t >= ts) & (t < ts + d)
        ts += d + float(rng.exponential(mean_off))
    return mask


@dataclass(frozen=True, eq=False)
class VrsData(AntennaFixes):
    """Simulated VRS/RTK fixes.

    Attributes:
        sigma_enu: (3,) reported 1-sigma (east, north, up), m.
        speed_mps: (N,) ground speed, m/s.
        n_satellites: (N,) satellites used.
        hdop: (N,) horizontal dilution of precision.
    """

    sigma_enu: FloatArray
    speed_mps: FloatArray
    n_satellites: IntArray
    hdop: FloatArray


def simulate_vrs(traj: DriveTrajectory, cfg: VrsConfig, lever_arm_m: tuple[float, float, float],
                 duration_s: float, outages: list[tuple[float, float]],
                 rng: np.random.Generator, *, phase_ns: int = 11_000_000) -> VrsData:
    """RTK-fixed VRS fixes: the true antenna plus N(0, diag(sigma_h², sigma_h², sigma_v²)).

    Args:
        traj: the drive.
        cfg: VRS configuration.
        lever_arm_m: antenna ``p_O_G``, m.
        duration_s: drive duration, s.
        outages: consumer-GPS outages, removed too when ``cfg.follows_outages``.
        rng: generator of the noise.
        phase_ns: first stamp after the start, ns.
    """
    stamps = sensor_stamps_ns(cfg.rate_hz, duration_s, phase_ns)
    t = stamps * 1e-9
    p_G, _, _ = _antenna(traj, t, np.asarray(lever_arm_m, dtype=np.float64))
    sig = np.array([cfg.sigma_h_m, cfg.sigma_h_m, cfg.sigma_v_m])
    meas = p_G + rng.standard_normal(p_G.shape) * sig
    _, v, _ = traj.profile.at(t)
    sats = rng.integers(10, 19, size=t.size)
    hdop = rng.uniform(0.6, 1.2, size=t.size)
    keep = ~_in_windows(t, outages) if cfg.follows_outages else np.ones(t.size, dtype=bool)
    return VrsData(stamps[keep], meas[keep], sig, v[keep], sats[keep].astype(np.int64),
                   hdop[keep])


# --------------------------------------------------------------------------- camera
def _cell_keys(ix: IntArray, iy: IntArray) -> IntArray:
    return np.asarray((ix + (1 << 20)) * (1 << 21) + (iy + (1 << 20)), dtype=np.int64)


def _csr(keys: IntArray) -> tuple[IntArray, IntArray, IntArray, IntArray]:
    """Sort ``keys``: (order, unique keys, start of each, count of each)."""
    order = np.argsort(keys, kind="stable")
    uk, start, count = np.unique(keys[order], return_index=True, return_counts=True)
    return order, uk, start.astype(np.int64), count.astype(np.int64)


def _gather(order: IntArray, uk: IntArray, start: IntArray, count: IntArray,
            want: IntArray) -> IntArray:
    """Concatenated members of the cells ``want`` (missing cells are empty)."""
    pos = np.searchsorted(uk, want)
    pos = np.clip(pos, 0, max(uk.size - 1, 0))
    hit = (uk.size > 0) & (uk[pos] == want) if uk.size else np.zeros(want.size, dtype=bool)
    st, ct = start[pos[hit]], count[pos[hit]]
    total = int(ct.sum())
    if total == 0:
        return np.zeros(0, dtype=np.int64)
    offs = np.repeat(st - np.concatenate([[0], np.cumsum(ct)[:-1]]), ct)
    return np.asarray(order[offs + np.arange(total)], dtype=np.int64)


class FeatureProjector:
    """Which landmarks a camera sees, and where: exact projections with occlusion.

    A landmark is observed when it lies in front of the camera, within
    ``[min_range_m, max_range_m]``, projects inside the image (:func:`gpsvwo.camera.project`,
    pinhole + radtan) from the principal branch of the distortion (its undistorted normalized
    radius is below the radius where the radial polynomial folds back, so that undistorting
    its pixel gives the landmark's ray again), its quad faces the camera (facades and road
    tiles are one-sided; poles and trees two-sided), and no other quad crosses the ray from
    the camera centre to it more than 2 cm before it (road tiles never hide road markings).
    The occlusion test is
    vectorized: quads and landmarks are binned into 16x8 tiles of the undistorted image
    plane and each landmark is tested only against the quads overlapping its tile.

    Args:
        scene: the world.
        camera: intrinsics.
        R_O_C: (3, 3) camera rotation in O.
        p_O_C: (3,) camera position in O, m.
        max_range_m: farthest observed landmark, m.
        min_range_m: nearest observed landmark, m.
        cell_m: size of the horizontal hash cells, m.
    """

    _TILES = (16, 8)
    _NEAR = 0.05

    def __init__(self, scene: Scene, camera: CameraCalibration, R_O_C: FloatArray,
                 p_O_C: FloatArray, *, max_range_m: float = 80.0, min_range_m: float = 0.5,
                 cell_m: float = 20.0) -> None:
        self.camera = camera
        self.R_O_C = np.asarray(R_O_C, dtype=np.float64)
        self.p_O_C = np.asarray(p_O_C, dtype=np.float64)
        self.max_range = float(max_range_m)
        self.min_range = float(min_range_m)
        self.cell = float(cell_m)
        self.landmarks_W = np.asarray(scene.landmarks_W, dtype=np.float64)
        self.landmark_ids = np.asarray(scene.landmark_ids, dtype=np.int64)
        self.landmark_quad = np.asarray(scene.landmark_quad, dtype=np.int64)
        quads = scene.quads
        nq = len(quads)
        self.q_origin = np.array([q.origin_W for q in quads]).reshape(nq, 3)
        self.q_s = np.array([q.axis_s_W for q in quads]).reshape(nq, 3)
        self.q_t = np.array([q.axis_t_W for q in quads]).reshape(nq, 3)
        self.q_n = np.cross(self.q_s, self.q_t) if nq else np.zeros((0, 3))
        self.q_w = np.array([q.width_m for q in quads], dtype=np.float64)
        self.q_h = np.array([q.height_m for q in quads], dtype=np.float64)
        self.q_road = np.array([q.kind is QuadKind.ROAD for q in quads], dtype=bool)
        self.q_two_sided = np.array([q.kind in (QuadKind.POLE, QuadKind.TREE) for q in quads],
                                    dtype=bool)
        corners = (self.q_origin[:, None, :]
                   + np.array([0.0, 1.0, 1.0, 0.0])[None, :, None] * (self.q_w[:, None, None]
                                                                     * self.q_s[:, None, :])
                   + np.array([0.0, 0.0, 1.0, 1.0])[None, :, None] * (self.q_h[:, None, None]
                                                                     * self.q_t[:, None, :]))
        self.q_corners = corners.reshape(nq, 4, 3)
        self.lm_road = self.q_road[self.landmark_quad] if nq else np.zeros(0, dtype=bool)
        self.lm_normal = self.q_n[self.landmark_quad] if nq else np.zeros((0, 3))
        self.lm_two_sided = (self.q_two_sided[self.landmark_quad] if nq
                             else np.zeros(0, dtype=bool))
        # hash landmarks by cell
        c = np.floor(self.landmarks_W[:, :2] / self.cell).astype(np.int64)
        self._lm = _csr(_cell_keys(c[:, 0], c[:, 1]))
        # hash quads by every cell their horizontal bounding box touches
        lo = np.floor(self.q_corners[:, :, :2].min(axis=1) / self.cell).astype(np.int64)
        hi = np.floor(self.q_corners[:, :, :2].max(axis=1) / self.cell).astype(np.int64)
        keys, owners = [], []
        span = hi - lo + 1
        for dx in range(int(span[:, 0].max(initial=1))):
            for dy in range(int(span[:, 1].max(initial=1))):
                m = (dx < span[:, 0]) & (dy < span[:, 1])
                keys.append(_cell_keys(lo[m, 0] + dx, lo[m, 1] + dy))
                owners.append(np.flatnonzero(m))
        qk = np.concatenate(keys) if keys else np.zeros(0, dtype=np.int64)
        qo = np.concatenate(owners) if owners else np.zeros(0, dtype=np.int64)
        order, uk, st, ct = _csr(qk)
        self._q = (qo[order], uk, st, ct)
        r = int(math.ceil(self.max_range / self.cell)) + 1
        ox, oy = np.meshgrid(np.arange(-r, r + 1), np.arange(-r, r + 1), indexing="ij")
        self._off = np.stack([ox.ravel(), oy.ravel()], axis=1).astype(np.int64)
        # extent of the undistorted image plane, for the tiles
        w, h = camera.width, camera.height
        border = np.concatenate([
            np.stack([np.linspace(0, w - 1, 64), np.zeros(64)], axis=1),
            np.stack([np.linspace(0, w - 1, 64), np.full(64, h - 1.0)], axis=1),
            np.stack([np.zeros(32), np.linspace(0, h - 1, 32)], axis=1),
            np.stack([np.full(32, w - 1.0), np.linspace(0, h - 1, 32)], axis=1)])
        xn = pixels_to_normalized(border, camera)
        pad = 0.02
        self._ext = (float(xn[:, 0].min()) - pad, float(xn[:, 0].max()) + pad,
                     float(xn[:, 1].min()) - pad, float(xn[:, 1].max()) + pad)
        # radius (normalized, undistorted) where the radial polynomial folds back: points
        # beyond it would "project" into the image although the lens cannot see them
        k1, k2, _, _, k3 = (float(v) for v in camera.distortion)
        radius = np.linspace(1e-3, 5.0, 50_000)
        slope = 1 + 3 * k1 * radius**2 + 5 * k2 * radius**4 + 7 * k3 * radius**6
        bad = np.flatnonzero(slope <= 0)
        self.fold_radius = float(radius[bad[0]]) if bad.size else math.inf
        half_fov = math.atan(max(abs(self._ext[0]), abs(self._ext[1])))
        self._cos_fov = math.cos(min(half_fov + math.radians(15.0), math.pi / 2))

    def camera_pose(self, R_W_O: FloatArray, p_W_O: FloatArray) -> tuple[FloatArray, FloatArray]:
        """``(R_W_C, p_W_C)`` of the camera for a vehicle pose (3, 3), (3,)."""
        return R_W_O @ self.R_O_C, p_W_O + R_W_O @ self.p_O_C

    def _cells(self, c: FloatArray, R_W_C: FloatArray) -> IntArray:
        base = np.floor(c[:2] / self.cell).astype(np.int64)
        cells = base + self._off
        centers = (cells + 0.5) * self.cell - c[:2]
        d = np.linalg.norm(centers, axis=1)
        diag = self.cell * math.sqrt(0.5)
        f = R_W_C[:2, 2]
        fn = float(np.linalg.norm(f))
        keep = d <= self.max_range + diag
        if fn > 0.3:
            f = f / fn
            keep &= (d <= 2 * diag) | (centers @ f >= self._cos_fov * d - diag)
        return _cell_keys(cells[keep, 0], cells[keep, 1])

    def observe(self, R_W_O: FloatArray, p_W_O: FloatArray) -> tuple[IntArray, FloatArray]:
        """Landmarks seen from the vehicle pose ``(R_W_O, p_W_O)``, and their exact pixels.

        Args:
            R_W_O: (3, 3) vehicle rotation in W.
            p_W_O: (3,) vehicle position in W, m.

        Returns:
            idx: (M,) indices into the scene's landmark arrays, ascending;
            uv: (M, 2) raw (distorted) pixel coordinates, px, noise-free.
        """
        R_W_C, c = self.camera_pose(np.asarray(R_W_O, dtype=np.float64),
                                    np.asarray(p_W_O, dtype=np.float64))
        cells = self._cells(c, R_W_C)
        cand = _gather(*self._lm, cells)
        empty = (np.zeros(0, dtype=np.int64), np.zeros((0, 2)))
        if cand.size == 0:
            return empty
        cand.sort()
        rel = self.landmarks_W[cand] - c
        p_C = rel @ R_W_C
        dist = np.linalg.norm(rel, axis=1)
        m = (p_C[:, 2] > self._NEAR) & (dist >= self.min_range) & (dist <= self.max_range)
        facing = self.lm_two_sided[cand] | (np.einsum("ij,ij->i", rel, self.lm_normal[cand]) < 0)
        m &= facing
        cand, p_C, rel = cand[m], p_C[m], rel[m]
        # cheap superset of "inside the image": the padded undistorted image plane
        xn = p_C[:, :2] / p_C[:, 2:3]
        x0, x1, y0, y1 = self._ext
        m = ((xn[:, 0] >= x0) & (xn[:, 0] <= x1) & (xn[:, 1] >= y0) & (xn[:, 1] <= y1)
             & (np.einsum("ij,ij->i", xn, xn) < (0.999 * self.fold_radius) ** 2))
        cand, p_C, rel, xn = cand[m], p_C[m], rel[m], xn[m]
        if cand.size == 0:
            return empty
        hidden = self._occluded(cand, p_C, xn, rel, c, R_W_C, cells)
        cand, p_C = cand[~hidden], p_C[~hidden]
        if cand.size == 0:
            return empty
        uv, valid, _ = project(p_C, self.camera)
        m = valid & in_image(uv, self.camera)
        return cand[m], uv[m]

    def _occluded(self, cand: IntArray, p_C: FloatArray, xn: FloatArray, rel: FloatArray,
                  c: FloatArray, R_W_C: FloatArray, cells: IntArray) -> NDArray[np.bool_]:
        """(M,) whether another quad crosses the ray to each candidate landmark first."""
        nl = cand.size
        hidden = np.zeros(nl, dtype=bool)
        qs = np.unique(_gather(*self._q, cells))
        if qs.size == 0:
            return hidden
        corners_C = (self.q_corners[qs] - c) @ R_W_C  # (Q, 4, 3)
        z = corners_C[:, :, 2]
        front = z > self._NEAR
        keep = front.any(axis=1)
        qs, corners_C, z, front = qs[keep], corners_C[keep], z[keep], front[keep]
        if qs.size == 0:
            return hidden
        # bounding boxes in the normalized image plane, clipped at the near plane
        nxt = np.roll(corners_C, -1, axis=1)
        zn = nxt[:, :, 2]
        cross = (z - self._NEAR) * (zn - self._NEAR) < 0
        with np.errstate(divide="ignore", invalid="ignore"):
            lam = (self._NEAR - z) / (zn - z)
        clip = corners_C + lam[:, :, None] * (nxt - corners_C)
        zs = np.where(front, z, 1.0)
        allx = np.concatenate([np.where(front, corners_C[:, :, 0] / zs, np.nan),
                               np.where(cross, clip[:, :, 0] / self._NEAR, np.nan)], axis=1)
        ally = np.concatenate([np.where(front, corners_C[:, :, 1] / zs, np.nan),
                               np.where(cross, clip[:, :, 1] / self._NEAR, np.nan)], axis=1)
        zmin = np.where(cross.any(axis=1), self._NEAR, np.where(front, z, np.inf).min(axis=1))
        x0, x1, y0, y1 = self._ext
        ntx, nty = self._TILES
        fx, fy = ntx / (x1 - x0), nty / (y1 - y0)
        ax0, ax1 = np.nanmin(allx, axis=1), np.nanmax(allx, axis=1)
        ay0, ay1 = np.nanmin(ally, axis=1), np.nanmax(ally, axis=1)
        inside = (ax1 >= x0) & (ax0 <= x1) & (ay1 >= y0) & (ay0 <= y1)
        tx0 = np.clip(np.floor((ax0 - x0) * fx), 0, ntx - 1).astype(np.int64)
        tx1 = np.clip(np.floor((ax1 - x0) * fx), 0, ntx - 1).astype(np.int64)
        ty0 = np.clip(np.floor((ay0 - y0) * fy), 0, nty - 1).astype(np.int64)
        ty1 = np.clip(np.floor((ay1 - y0) * fy), 0, nty - 1).astype(np.int64)
        # (quad, tile) pairs, grouped by tile
        nx = np.where(inside, tx1 - tx0 + 1, 0)
        cnt = nx * np.where(inside, ty1 - ty0 + 1, 0)
        tot = int(cnt.sum())
        if tot == 0:
            return hidden
        qi = np.repeat(np.arange(qs.size), cnt)
        k = np.arange(tot) - np.repeat(np.cumsum(cnt) - cnt, cnt)
        tiles = (ty0[qi] + k // nx[qi]) * ntx + (tx0[qi] + k % nx[qi])
        order = np.argsort(tiles, kind="stable")
        qi = qi[order]
        tcount = np.bincount(tiles, minlength=ntx * nty)
        tstart = np.cumsum(tcount) - tcount
        # (landmark, quad) pairs sharing a tile
        lx = np.clip(np.floor((xn[:, 0] - x0) * fx), 0, ntx - 1).astype(np.int64)
        ly = np.clip(np.floor((xn[:, 1] - y0) * fy), 0, nty - 1).astype(np.int64)
        lt = ly * ntx + lx
        lc = tcount[lt]
        ptot = int(lc.sum())
        if ptot == 0:
            return hidden
        li = np.repeat(np.arange(nl), lc)
        qj = qi[np.repeat(tstart[lt], lc) + np.arange(ptot) - np.repeat(np.cumsum(lc) - lc, lc)]
        pq = qs[qj]
        m = ((zmin[qj] < p_C[li, 2]) & (pq != self.landmark_quad[cand[li]])
             & ~(self.q_road[pq] & self.lm_road[cand[li]]))
        li, pq, qj = li[m], pq[m], qj[m]
        if li.size == 0:
            return hidden
        # ray c + lam d (d = landmark - c) against the plane of the quad, inside its extent
        oc = self.q_origin[qs] - c
        oc_n = np.einsum("ij,ij->i", oc, self.q_n[qs])[qj]
        oc_s = np.einsum("ij,ij->i", oc, self.q_s[qs])[qj]
        oc_t = np.einsum("ij,ij->i", oc, self.q_t[qs])[qj]
        d = rel[li]
        d_n = np.einsum("ij,ij->i", d, self.q_n[pq])
        ok = np.abs(d_n) > 1e-12
        lam = np.where(ok, oc_n / np.where(ok, d_n, 1.0), -1.0)
        ok &= (lam > 0) & (lam < 1.0 - 0.02 / np.sqrt(np.einsum("ij,ij->i", d, d)))
        s = lam * np.einsum("ij,ij->i", d, self.q_s[pq]) - oc_s
        t = lam * np.einsum("ij,ij->i", d, self.q_t[pq]) - oc_t
        ok &= (s >= 0) & (s <= self.q_w[pq]) & (t >= 0) & (t <= self.q_h[pq])
        hidden[li[ok]] = True
        return hidden


_POOL_STATE: dict[str, Any] = {}


def _observe_chunk(bounds: tuple[int, int]) -> list[tuple[IntArray, FloatArray]]:
    proj: FeatureProjector = _POOL_STATE["projector"]
    R, p = _POOL_STATE["R"], _POOL_STATE["p"]
    return [proj.observe(R[k], p[k]) for k in range(bounds[0], bounds[1])]


def observe_frames(projector: FeatureProjector, R_W_O: FloatArray, p_W_O: FloatArray, *,
                   jobs: int = 1, progress: Any = None,
                   chunk: int = 100) -> Iterator[tuple[IntArray, FloatArray]]:
    """:meth:`FeatureProjector.observe` for many vehicle poses, yielded in order.

    With ``jobs > 1`` (and the ``fork`` start method available) the frames are split over
    that many forked processes, which share the scene copy-on-write, and the results stream
    back in order while the caller consumes them; they are the same as with ``jobs = 1``.

    Args:
        projector: the visibility model.
        R_W_O: (N, 3, 3) vehicle rotations.
        p_W_O: (N, 3) vehicle positions, m.
        jobs: processes.
        progress: called with the number of frames done so far.
        chunk: frames per task.

    Yields:
        ``(landmark indices (M,), pixels (M, 2))`` per frame.
    """
    import multiprocessing

    n = R_W_O.shape[0]
    bounds = [(a, min(n, a + chunk)) for a in range(0, n, chunk)]
    use_pool = (jobs > 1 and len(bounds) > 1
                and "fork" in multiprocessing.get_all_start_methods())
    if not use_pool:
        for a, b in bounds:
            for k in range(a, b):
                yield projector.observe(R_W_O[k], p_W_O[k])
            if progress is not None:
                progress(b)
        return
    _POOL_STATE.update(projector=projector, R=R_W_O, p=p_W_O)
    try:
        ctx = multiprocessing.get_context("fork")
        with ctx.Pool(processes=min(jobs, len(bounds)), initializer=pool_worker_init) as pool:
            done = 0
            for part in pool.imap(_observe_chunk, bounds):
                yield from part
                done += len(part)
                if progress is not None:
                    progress(done)
            pool.close()     # the workers end on their own; leaving the block would kill them
            pool.join()
    finally:
        _POOL_STATE.clear()


def pool_worker_init() -> None:
    """The initializer of :func:`observe_frames`' forked workers: it resets their signals.
    The parent's handlers (``gpsvwo simulate`` turns SIGTERM into KeyboardInterrupt) would
    print a traceback when the pool stops its workers, and Ctrl-C is the parent's to
    handle."""
    import signal

    signal.signal(signal.SIGTERM, signal.SIG_DFL)
    signal.signal(signal.SIGINT, signal.SIG_IGN)
