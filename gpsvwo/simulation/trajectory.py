"""A car in a city: a random route on a street grid, timed, with slopes and bumps; exact poses.

The drive is built in four layers, each exact and deterministic for its random generator
(the first two in :mod:`gpsvwo.simulation.streets`):

1. **Street grid** (:class:`StreetGrid`): parallel streets ``block_m`` apart in two
   perpendicular directions, rotated by a random grid yaw about the origin of the world
   frame W (= E, ENU at the simulation origin).
2. **Route and path** (:class:`Path2D`): a random walk over the intersections (straight,
   left or right; never a U-turn, drifting back towards the start on long drives). The car
   keeps ``lane_offset_m`` right of the centre line; each turn is a clothoid-arc-clothoid
   (curvature rising linearly over ``transition_m``, constant ``1/R``, falling again), so
   heading and curvature are continuous. The path is stored segment by segment, so it has no
   integration drift: ``x, y, heading, curvature`` at any arc length ``s``.
3. **Timing** (:class:`SpeedProfile`): the speed limit along the path (cruise speed of the
   leg with a slow variation, ``v <= sqrt(a_lat / |kappa|)`` in turns, zero at stops and at
   both ends) is cut by the acceleration and braking limits (forward/backward passes,
   closed form with cumulative minima). Between grid nodes ``0.2 m`` apart the acceleration
   is constant, so ``s(t)``, ``v(t)`` and ``a(t)`` are exact piecewise polynomials; stops
   insert a standstill.
4. **Attitude**: the road surface is a smooth terrain ``z(x, y)`` (a few plane waves, grade
   at most ``max_grade``); the road frame has x along the 3-D tangent, y towards the left
   wheel, z along the surface normal. The body O adds bump and roughness oscillations in
   pitch and roll about its origin (the rear-axle midpoint, ``wheel radius`` above the
   road) and, optionally, a sideslip yaw ``beta = gain * v^2 kappa``.

:meth:`DriveTrajectory.pose` evaluates ``R_W_O, p_W_O`` at any times (vectorized),
:meth:`DriveTrajectory.twist` the body twist, and :meth:`DriveTrajectory.wheel_contacts`
the rear-wheel contact points from which the encoders count.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike

from gpsvwo.errors import ConfigError
from gpsvwo.simulation.config import TrajectoryConfig
from gpsvwo.simulation.streets import STEPS, Path2D, Route, StreetGrid, build_path, random_route
from gpsvwo.types import FloatArray

__all__ = [
    "StreetGrid",
    "Route",
    "Path2D",
    "Terrain",
    "SpeedProfile",
    "Bumps",
    "DriveTrajectory",
    "build_trajectory",
]

#: Arc-length step of the speed profile, m.
_PROFILE_DS = 0.2


# --------------------------------------------------------------------------- terrain
@dataclass(frozen=True, eq=False)
class Terrain:
    """Smooth road height ``z(x, y) = sum_i A_i sin(k_i . (x, y) + phi_i) - z0``.

    The grade ``|grad z|`` never exceeds ``sum_i A_i |k_i|`` (= ``max_grade``).

    Attributes:
        k: (K, 2) wave vectors, rad/m.
        amp: (K,) amplitudes, m.
        phase: (K,) phases, rad.
        z0: offset making ``z = 0`` at the start, m.
    """

    k: FloatArray
    amp: FloatArray
    phase: FloatArray
    z0: float = 0.0

    @staticmethod
    def random(rng: np.random.Generator, max_grade: float,
               wavelength_m: tuple[float, float], n_waves: int = 4) -> Terrain:
        """Random plane waves whose grades add up to ``max_grade``."""
        lam = rng.uniform(wavelength_m[0], wavelength_m[1], size=n_waves)
        ang = rng.uniform(0.0, 2 * math.pi, size=n_waves)
        kn = 2 * math.pi / lam
        k = np.stack([kn * np.cos(ang), kn * np.sin(ang)], axis=1)
        share = rng.uniform(0.5, 1.0, size=n_waves)
        grade = max_grade * share / share.sum()
        amp = grade / kn
        phase = rng.uniform(0.0, 2 * math.pi, size=n_waves)
        return Terrain(k, amp, phase)

    def with_zero_at(self, xy: FloatArray) -> Terrain:
        """The same terrain shifted so that ``z(xy) = 0``."""
        z, _ = Terrain(self.k, self.amp, self.phase).height(np.atleast_2d(xy))
        return Terrain(self.k, self.amp, self.phase, float(z[0]))

    def height(self, xy: FloatArray) -> tuple[FloatArray, FloatArray]:
        """Height and gradient at horizontal points.

        Args:
            xy: (N, 2) W positions, m.

        Returns:
            z: (N,) height, m; grad: (N, 2) ``(dz/dx, dz/dy)``.
        """
        arg = xy @ self.k.T + self.phase
        z = np.sin(arg) @ self.amp - self.z0
        grad = (np.cos(arg) * self.amp) @ self.k
        return np.asarray(z, dtype=np.float64), np.asarray(grad, dtype=np.float64)


# --------------------------------------------------------------------------- timing
@dataclass(frozen=True, eq=False)
class SpeedProfile:
    """``s(t)`` as constant-acceleration cells (standstill cells included).

    Attributes:
        t0: (C,) start time of each cell, s (from the start of the drive).
        s0: (C,) arc length at the start of each cell, m.
        v0: (C,) speed at the start of each cell, m/s.
        a: (C,) constant acceleration in the cell, m/s².
        dur: (C,) duration of the cell, s.
        stops: list of ``(t_start_s, duration_s, s_m)`` standstills (start, stops, end).
    """

    t0: FloatArray
    s0: FloatArray
    v0: FloatArray
    a: FloatArray
    dur: FloatArray
    stops: list[tuple[float, float, float]]

    @property
    def duration(self) -> float:
        """Total duration, s."""
        return float(self.t0[-1] + self.dur[-1])

    @property
    def length(self) -> float:
        """Distance covered, m."""
        return float(self.s0[-1] + self.v0[-1] * self.dur[-1]
                     + 0.5 * self.a[-1] * self.dur[-1] ** 2)

    def at(self, t: ArrayLike) -> tuple[FloatArray, FloatArray, FloatArray]:
        """Arc length, speed and acceleration at times ``t`` (s, clipped to the drive).

        Returns:
            s: (N,) m; v: (N,) m/s; a: (N,) m/s².
        """
        t = np.clip(np.asarray(t, dtype=np.float64), 0.0, self.duration)
        c = np.clip(np.searchsorted(self.t0, t, side="right") - 1, 0, self.t0.size - 1)
        tau = np.minimum(t - self.t0[c], self.dur[c])
        a = self.a[c]
        v = np.maximum(self.v0[c] + a * tau, 0.0)
        s = self.s0[c] + self.v0[c] * tau + 0.5 * a * tau * tau
        return s, v, a

    def time_at(self, s: ArrayLike) -> FloatArray:
        """First time at which the car reaches arc length ``s`` (m), s."""
        s = np.asarray(s, dtype=np.float64)
        moving = self.dur > 0
        s_end = self.s0 + self.v0 * self.dur + 0.5 * self.a * self.dur ** 2
        mv = np.flatnonzero(moving & (s_end > self.s0))
        c = mv[np.clip(np.searchsorted(s_end[mv], s, side="left"), 0, mv.size - 1)]
        ds = np.clip(s - self.s0[c], 0.0, None)
        v0, a = self.v0[c], self.a[c]
        disc = np.sqrt(np.maximum(v0 * v0 + 2 * a * ds, 0.0))
        with np.errstate(divide="ignore", invalid="ignore"):
            tau = np.where(np.abs(a) > 1e-12, (disc - v0) / np.where(a == 0, 1, a),
                           ds / np.maximum(v0, 1e-12))
        return np.asarray(self.t0[c] + np.clip(tau, 0.0, self.dur[c]), dtype=np.float64)


def _speed_profile(v_lim: FloatArray, ds: float, accel: float, decel: float,
                   stop_nodes: list[tuple[int, float]], start_still: float,
                   end_still: float) -> SpeedProfile:
    """Cut the speed limit by the acceleration limits and build the timed cells.

    ``v_lim``: (K+1,) speed limit at nodes ``s_k = k ds`` (0 at stops and both ends).
    """
    n = v_lim.size
    s: FloatArray = np.arange(n, dtype=np.float64) * ds
    v2 = v_lim * v_lim
    for k, _ in stop_nodes:
        v2[k] = 0.0
    v2[0] = v2[-1] = 0.0
    fwd = 2 * accel * s + np.minimum.accumulate(v2 - 2 * accel * s)
    rs = s[-1] - s
    bwd = (2 * decel * rs + np.minimum.accumulate((v2 - 2 * decel * rs)[::-1])[::-1])
    v = np.sqrt(np.clip(np.minimum(np.minimum(fwd, bwd), v2), 0.0, None))
    for k, _ in stop_nodes:
        v[k] = 0.0
    v[0] = v[-1] = 0.0
    vs = v[:-1] + v[1:]
    if np.any(vs <= 0):
        raise ConfigError("trajectory: two standstills are too close together")
    dur = 2 * ds / vs
    acc = (v[1:] ** 2 - v[:-1] ** 2) / (2 * ds)
    dwell = dict(stop_nodes)
    cells: list[tuple[FloatArray, ...]] = []  # blocks of (t0, s0, v0, a, duration)
    stops: list[tuple[float, float, float]] = []

    def stand(t: float, duration: float, s_at: float) -> float:
        """Insert a standstill of ``duration`` at ``s_at`` from ``t``; the time it ends."""
        cells.append((np.array([t]), np.array([s_at]), np.zeros(1), np.zeros(1),
                      np.array([duration])))
        stops.append((t, duration, s_at))
        return t + duration

    # split the cells at the stop nodes and insert the standstills
    bounds = [0] + sorted(k for k in dwell if 0 < k < n - 1) + [n - 1]
    t = 0.0
    pending = start_still
    pending_s = 0.0
    for a_, b_ in zip(bounds[:-1], bounds[1:], strict=True):
        if pending > 0:
            t = stand(t, pending, pending_s)
        d = dur[a_:b_]
        cells.append((np.asarray(t + np.concatenate([[0.0], np.cumsum(d)[:-1]]),
                                 dtype=np.float64), s[a_:b_], v[a_:b_], acc[a_:b_], d))
        t += float(d.sum())
        pending = dwell.get(b_, 0.0) if b_ < n - 1 else end_still
        pending_s = float(s[b_])
    if pending > 0:
        stand(t, pending, pending_s)
    t0, s0, v0, a, d = (np.concatenate(column) for column in zip(*cells, strict=True))
    return SpeedProfile(t0, s0, v0, a, d, stops)


# --------------------------------------------------------------------------- bumps
@dataclass(frozen=True, eq=False)
class Bumps:
    """Pitch and roll of the body relative to the road: bump responses plus roughness.

    A bump at time ``t_b`` adds ``A exp(-zeta w (t - t_b)) sin(w_d (t - t_b))`` for
    ``t >= t_b`` (a damped suspension mode); roughness adds
    ``sum_i r_i sin(2 pi s / lambda_i + phi_i)`` along the arc length.

    Attributes:
        t_b: (B,) bump times, s.
        s_b: (B,) bump positions along the path, m.
        pitch_amp: (B,) pitch amplitudes, rad.
        roll_amp: (B,) roll amplitudes, rad.
        omega: (B,) natural angular frequencies, rad/s.
        zeta: damping ratio.
        rough_wavelength: (2, R) roughness wavelengths (pitch row, roll row), m.
        rough_amp: (2, R) roughness amplitudes, rad.
        rough_phase: (2, R) roughness phases, rad.
    """

    t_b: FloatArray
    s_b: FloatArray
    pitch_amp: FloatArray
    roll_amp: FloatArray
    omega: FloatArray
    zeta: float
    rough_wavelength: FloatArray
    rough_amp: FloatArray
    rough_phase: FloatArray

    def angles(self, t: ArrayLike, s: ArrayLike) -> tuple[FloatArray, FloatArray]:
        """Pitch and roll offsets at times ``t`` (s) and arc lengths ``s`` (m); rad, (N,)."""
        t = np.asarray(t, dtype=np.float64)
        s = np.asarray(s, dtype=np.float64)
        arg = (2 * math.pi * s[None, None, :] / self.rough_wavelength[:, :, None]
               + self.rough_phase[:, :, None])
        rough = np.einsum("ij,ijn->in", self.rough_amp, np.sin(arg))
        pitch = rough[0].copy()
        roll = rough[1].copy()
        if self.t_b.size == 0:
            return pitch, roll
        order = np.argsort(t, kind="stable")
        ts = t[order]
        horizon = 8.0 / (self.zeta * np.maximum(self.omega, 1e-9))
        dp = np.zeros(t.size)
        dr = np.zeros(t.size)
        for b in range(self.t_b.size):
            lo = np.searchsorted(ts, self.t_b[b], side="left")
            hi = np.searchsorted(ts, self.t_b[b] + horizon[b], side="right")
            if hi <= lo:
                continue
            tau = ts[lo:hi] - self.t_b[b]
            w = self.omega[b]
            wd = w * math.sqrt(1 - self.zeta**2)
            g = np.exp(-self.zeta * w * tau) * np.sin(wd * tau)
            dp[lo:hi] += self.pitch_amp[b] * g
            dr[lo:hi] += self.roll_amp[b] * g
        pitch[order] += dp
        roll[order] += dr
        return pitch, roll


# --------------------------------------------------------------------------- the drive
def _rot_y(a: FloatArray) -> FloatArray:
    c, s = np.cos(a), np.sin(a)
    R = np.zeros(a.shape + (3, 3))
    R[..., 0, 0] = c
    R[..., 0, 2] = s
    R[..., 1, 1] = 1.0
    R[..., 2, 0] = -s
    R[..., 2, 2] = c
    return R


def _rot_x(a: FloatArray) -> FloatArray:
    c, s = np.cos(a), np.sin(a)
    R = np.zeros(a.shape + (3, 3))
    R[..., 0, 0] = 1.0
    R[..., 1, 1] = c
    R[..., 1, 2] = -s
    R[..., 2, 1] = s
    R[..., 2, 2] = c
    return R


@dataclass(eq=False)
class DriveTrajectory:
    """The exact continuous pose of the vehicle frame O in W (= E) over the drive.

    Times are seconds from the start of the drive (``t = 0`` at the first stamp).

    Attributes:
        grid: the street grid.
        route: the intersections driven through.
        path: the horizontal path of O's origin.
        terrain: the road height.
        profile: ``s(t)``.
        bumps: pitch/roll oscillations of the body.
        axle_height_m: height of O (rear-axle midpoint) above the road, m.
        wheel_track_m: distance between the rear wheels' contact points, m (``b``).
        slip_gain: sideslip ``beta = slip_gain v^2 kappa``, rad/(m/s²).
    """

    grid: StreetGrid
    route: Route
    path: Path2D
    terrain: Terrain
    profile: SpeedProfile
    bumps: Bumps
    axle_height_m: float
    wheel_track_m: float
    slip_gain: float = 0.0

    @property
    def duration_s(self) -> float:
        """Length of the drive in time, s."""
        return self.profile.duration

    @property
    def length_m(self) -> float:
        """Horizontal arc length driven by O's origin, m."""
        return self.profile.length

    def _road(self, t: ArrayLike) -> dict[str, FloatArray]:
        s, v, a = self.profile.at(t)
        xy, theta, kappa = self.path.evaluate(s)
        psi = theta + self.slip_gain * v * v * kappa
        z, grad = self.terrain.height(xy)
        c, sn = np.cos(psi), np.sin(psi)
        gx, gy = grad[:, 0], grad[:, 1]
        t3 = np.stack([c, sn, gx * c + gy * sn], axis=1)
        t3 /= np.linalg.norm(t3, axis=1, keepdims=True)
        l3p = np.stack([-sn, c, -gx * sn + gy * c], axis=1)
        n3 = np.cross(t3, l3p)
        n3 /= np.linalg.norm(n3, axis=1, keepdims=True)
        l3 = np.cross(n3, t3)
        R_road = np.stack([t3, l3, n3], axis=2)
        ground = np.column_stack([xy, z])
        return {"s": s, "v": v, "a": a, "kappa": kappa, "psi": psi, "theta": theta,
                "R_road": R_road, "ground": ground, "t3": t3, "l3": l3, "n3": n3}

    def pose(self, t: ArrayLike) -> tuple[FloatArray, FloatArray]:
        """Exact pose of O at times ``t``.

        ``R_W_O = R_road Ry(pitch_bump) Rx(roll_bump)``, ``p_W_O = ground + axle_height n``.

        Args:
            t: (N,) times from the start of the drive, s.

        Returns:
            R_W_O: (N, 3, 3) rotations; p_W_O: (N, 3) positions, m.
        """
        t = np.atleast_1d(np.asarray(t, dtype=np.float64))
        r = self._road(t)
        pitch, roll = self.bumps.angles(t, r["s"])
        R_W_O = r["R_road"] @ _rot_y(pitch) @ _rot_x(roll)
        p_W_O = r["ground"] + self.axle_height_m * r["n3"]
        return R_W_O, p_W_O

    def poses_T(self, t: ArrayLike) -> FloatArray:
        """(N, 4, 4) ``T_W_O`` at times ``t`` (s)."""
        R, p = self.pose(t)
        T = np.zeros((R.shape[0], 4, 4))
        T[:, :3, :3] = R
        T[:, :3, 3] = p
        T[:, 3, 3] = 1.0
        return T

    def twist(self, t: ArrayLike, h: float = 1e-4) -> tuple[FloatArray, FloatArray]:
        """Body twist of O at times ``t`` by central differences of the exact pose.

        ``v_O = R_W_O^T dp_W_O/dt``, ``omega_O = Log(R(t-h)^T R(t+h)) / (2h)``; the error is
        O(h²) (below 1e-7 of the values for h = 1e-4 s).

        Args:
            t: (N,) times, s.
            h: half step, s.

        Returns:
            v_O: (N, 3) linear velocity in O, m/s; omega_O: (N, 3) angular velocity in O, rad/s.
        """
        from scipy.spatial.transform import Rotation

        t = np.atleast_1d(np.asarray(t, dtype=np.float64))
        R0, _ = self.pose(t)
        Rm, pm = self.pose(t - h)
        Rp, pp = self.pose(t + h)
        v_W = (pp - pm) / (2 * h)
        v_O = np.einsum("nji,nj->ni", R0, v_W)
        fwd = Rotation.from_matrix(np.einsum("nji,njk->nik", R0, Rp)).as_rotvec()
        bwd = Rotation.from_matrix(np.einsum("nji,njk->nik", R0, Rm)).as_rotvec()
        omega = (fwd - bwd) / (2 * h)
        return v_O, np.asarray(omega, dtype=np.float64)

    def wheel_contacts(self, t: ArrayLike) -> tuple[FloatArray, FloatArray, FloatArray]:
        """Contact points of the rear wheels and the wheels' rolling direction.

        The left wheel touches the road at ``ground + (b/2) y_road`` and the right one at
        ``ground - (b/2) y_road`` (O's y axis points left); both roll along ``x_road``.

        Args:
            t: (N,) times, s.

        Returns:
            p_left: (N, 3) m; p_right: (N, 3) m; forward: (N, 3) unit rolling direction.
        """
        t = np.atleast_1d(np.asarray(t, dtype=np.float64))
        r = self._road(t)
        half = 0.5 * self.wheel_track_m
        return r["ground"] + half * r["l3"], r["ground"] - half * r["l3"], r["t3"]

    def driven_edges(self, lookahead_m: float = 120.0) -> list[tuple[tuple[int, int],
                                                                      tuple[int, int]]]:
        """Street segments the drive uses or sees: the start segment, every segment the car
        enters, and those within ``lookahead_m`` ahead of where it stops (sorted node pairs).
        """
        nodes = [(int(i), int(j)) for i, j in self.route.nodes]
        d0 = STEPS[int(self.route.directions[0])]
        behind = (nodes[0][0] - d0[0], nodes[0][1] - d0[1])
        edges = {(min(behind, nodes[0]), max(behind, nodes[0]))}
        end = self.length_m + lookahead_m
        for k in range(1, len(nodes)):
            if self.path.node_s[k - 1] < end:
                a, b = nodes[k - 1], nodes[k]
                edges.add((min(a, b), max(a, b)))
        return sorted(edges)

    def heading(self, t: ArrayLike) -> FloatArray:
        """Unwrapped heading of the road frame (path heading + sideslip) at ``t``, rad."""
        s, v, _ = self.profile.at(np.atleast_1d(np.asarray(t, dtype=np.float64)))
        _, theta, kappa = self.path.evaluate(s)
        return np.asarray(theta + self.slip_gain * v * v * kappa, dtype=np.float64)


def _stop_positions(path: Path2D, rng: np.random.Generator, cfg: TrajectoryConfig,
                    stop_line_m: float, s_end: float) -> list[tuple[float, float]]:
    """``(s, dwell_s)`` of the stops before intersections (random, deterministic)."""
    out: list[tuple[float, float]] = []
    u = rng.uniform(size=path.node_s.size)
    dwell = rng.uniform(cfg.stop_s[0], cfg.stop_s[1], size=path.node_s.size)
    for k in range(path.node_s.size):
        if u[k] >= cfg.stop_probability or cfg.stop_s[1] <= 0:
            continue
        s_stop = path.node_s[k] - stop_line_m
        if not math.isnan(path.node_turn_start_s[k]):
            s_stop = min(s_stop, path.node_turn_start_s[k])
        if 40.0 < s_stop < s_end - 40.0 and dwell[k] > 0:
            out.append((float(s_stop), float(dwell[k])))
    return out


def _speed_limit(path: Path2D, rng: np.random.Generator, cfg: TrajectoryConfig,
                 n_nodes: int) -> FloatArray:
    """Speed limit at the profile nodes: cruise speed of the leg, its variation, turns."""
    s = np.arange(n_nodes, dtype=np.float64) * _PROFILE_DS
    breaks = np.asarray(path.leg_breaks_s)
    leg = np.clip(np.searchsorted(breaks, s, side="right") - 1, 0, None)
    v_leg = rng.uniform(cfg.speed_mps[0], cfg.speed_mps[1], size=breaks.size)
    lam = rng.uniform(150.0, 500.0, size=2)
    ph = rng.uniform(0.0, 2 * math.pi, size=2)
    var = cfg.speed_variation_mps * (0.7 * np.sin(2 * math.pi * s / lam[0] + ph[0])
                                     + 0.3 * np.sin(2 * math.pi * s / lam[1] + ph[1]))
    v = v_leg[leg] + var
    _, _, kappa = path.evaluate(s)
    with np.errstate(divide="ignore"):
        v_turn = np.sqrt(cfg.max_lateral_accel_mps2 / np.maximum(np.abs(kappa), 1e-12))
    return np.asarray(np.minimum(v, v_turn), dtype=np.float64)


def build_trajectory(cfg: TrajectoryConfig, rng: np.random.Generator, *,
                     road_half_width_m: float = 7.0, wheel_radius_m: float = 0.3116,
                     wheel_track_m: float = 1.52439) -> DriveTrajectory:
    """Build the whole drive from its configuration and one random generator.

    Args:
        cfg: the trajectory configuration (length or duration, speeds, turns ...).
        rng: the generator of every random choice of the drive (route, speeds, stops,
            terrain, bumps), drawn in a fixed order.
        road_half_width_m: centre line to kerb, m (stop lines sit 3 m before the kerb
            of the crossing street).
        wheel_radius_m: height of O above the road, m.
        wheel_track_m: distance between the rear wheels' contact points, m.

    Returns:
        the drive.

    Raises:
        ConfigError: the requested drive does not fit the grid or the turn geometry.
    """
    rng_grid, rng_route, rng_path, rng_speed, rng_terrain, rng_bumps = rng.spawn(6)
    grid = StreetGrid.random(rng_grid, cfg.block_m)
    if cfg.duration_s is not None:
        want = cfg.duration_s * cfg.speed_mps[1] * 1.05 + 500.0
    else:
        want = cfg.length_km * 1000.0 + 500.0
    route = random_route(rng_route, grid, cfg, want)
    path = build_path(route, grid, cfg, rng_path)
    stop_line = road_half_width_m + 3.0
    n_all = int(math.floor(min(path.length, want) / _PROFILE_DS))
    v_lim_all = _speed_limit(path, rng_speed, cfg, n_all + 1)
    stops_all = _stop_positions(path, rng_speed, cfg, stop_line, n_all * _PROFILE_DS)

    def profile_for(n_nodes: int, end_still: float) -> SpeedProfile:
        v_lim = v_lim_all[:n_nodes + 1].copy()
        s_end = n_nodes * _PROFILE_DS
        stop_nodes = [(int(round(s / _PROFILE_DS)), d) for s, d in stops_all
                      if s < s_end - 40.0]
        return _speed_profile(v_lim, _PROFILE_DS, cfg.accel_mps2, cfg.decel_mps2,
                              stop_nodes, cfg.start_still_s, end_still)

    if cfg.duration_s is None:
        n_nodes = int(round(cfg.length_km * 1000.0 / _PROFILE_DS))
        profile = profile_for(n_nodes, cfg.end_still_s)
    else:
        target = cfg.duration_s
        lo, hi = 10, n_all
        if profile_for(lo, cfg.end_still_s).duration > target:
            raise ConfigError(f"trajectory.duration_s: {target} s is too short for the "
                              "start and end standstills")
        if profile_for(hi, cfg.end_still_s).duration < target:
            raise ConfigError("trajectory.duration_s: the route is too short (internal)")
        while hi - lo > 1:
            mid = (lo + hi) // 2
            if profile_for(mid, cfg.end_still_s).duration <= target:
                lo = mid
            else:
                hi = mid
        base = profile_for(lo, cfg.end_still_s)
        profile = profile_for(lo, cfg.end_still_s + (target - base.duration))
    start_xy, _, _ = path.evaluate(np.zeros(1))
    terrain = Terrain.random(rng_terrain, cfg.max_grade,
                             cfg.terrain_wavelength_m).with_zero_at(start_xy[0])
    bumps = _random_bumps(rng_bumps, cfg, profile)
    return DriveTrajectory(grid, route, path, terrain, profile, bumps, wheel_radius_m,
                           wheel_track_m, cfg.lateral_slip_gain)


def _random_bumps(rng: np.random.Generator, cfg: TrajectoryConfig,
                  profile: SpeedProfile) -> Bumps:
    length = profile.length
    n = int(rng.poisson(cfg.bumps_per_km * length / 1000.0)) if cfg.bumps_per_km > 0 else 0
    s_b = np.sort(rng.uniform(20.0, max(length - 20.0, 21.0), size=n))
    t_b = profile.time_at(s_b) if n else np.zeros(0)
    _, v_b, _ = profile.at(t_b) if n else (None, np.zeros(0), None)
    scale = np.clip(np.asarray(v_b) / 10.0, 0.3, 1.5)
    sign = rng.choice([-1.0, 1.0], size=n)
    pitch = np.deg2rad(cfg.bump_pitch_deg) * rng.uniform(0.5, 1.0, size=n) * sign * scale
    roll = np.deg2rad(cfg.bump_roll_deg) * rng.uniform(-1.0, 1.0, size=n) * scale
    omega = 2 * math.pi * rng.uniform(1.0, 1.6, size=n)
    lam = rng.uniform(3.0, 20.0, size=(2, 3))
    amp = np.deg2rad(cfg.roughness_deg) * rng.uniform(0.3, 0.7, size=(2, 3))
    phase = rng.uniform(0.0, 2 * math.pi, size=(2, 3))
    order = np.argsort(t_b, kind="stable")
    return Bumps(t_b[order], s_b[order], pitch[order], roll[order], omega[order], 0.3,
                 lam, amp, phase)
