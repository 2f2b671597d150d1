"""Streets of the simulated city: the grid, a random route on it and the lane path it drives.

Layers 1 and 2 of the drive (:mod:`gpsvwo.simulation.trajectory` adds the timing and the
attitude): :class:`StreetGrid` is two perpendicular families of parallel streets,
``block_m`` apart and rotated by a random yaw; :func:`random_route` walks over its
intersections (straight, left or right, never a U-turn, drifting back towards the start on
long drives); :func:`build_path` lays the car's path ``lane_offset_m`` right of the centre
line, each turn a clothoid-arc-clothoid, stored segment by segment (:class:`Path2D`) so
that it has no integration drift.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import ArrayLike

from gpsvwo.errors import ConfigError
from gpsvwo.simulation.config import TrajectoryConfig
from gpsvwo.types import FloatArray, IntArray

#: Arc-length step of the tabulated turns, m.
_TURN_DS = 0.01
#: Grid half-size in blocks per direction (streets are generated for indices -K..K).
_GRID_HALF = 400


# --------------------------------------------------------------------------- street grid
@dataclass(frozen=True, eq=False)
class StreetGrid:
    """Two families of parallel streets, rotated by ``yaw_rad`` about the origin of W.

    Street ``i`` of the first family runs along the grid's y axis at grid-x ``xs[i + K]``;
    street ``j`` of the second runs along the grid's x axis at grid-y ``ys[j + K]``
    (``K = half``). Intersection ``(i, j)`` sits at grid ``(xs[i+K], ys[j+K])``.

    Attributes:
        xs: (2K+1,) grid-x of the streets, m (``xs[K] = 0``).
        ys: (2K+1,) grid-y of the streets, m (``ys[K] = 0``).
        yaw_rad: rotation of the grid axes from E's x axis (east), rad.
        half: K.
    """

    xs: FloatArray
    ys: FloatArray
    yaw_rad: float
    half: int

    @staticmethod
    def random(rng: np.random.Generator, block_m: tuple[float, float],
               half: int = _GRID_HALF) -> StreetGrid:
        """A grid with block lengths uniform in ``block_m`` and a uniform random yaw."""
        def line(n: int) -> FloatArray:
            gaps = rng.uniform(block_m[0], block_m[1], size=2 * n)
            pos = np.concatenate([-np.cumsum(gaps[:n])[::-1], [0.0], np.cumsum(gaps[n:])])
            return np.asarray(pos, dtype=np.float64)

        xs = line(half)
        ys = line(half)
        yaw = float(rng.uniform(0.0, 0.5 * math.pi))
        return StreetGrid(xs, ys, yaw, half)

    @property
    def R_W_grid(self) -> FloatArray:
        """(2, 2) rotation of grid coordinates into W's horizontal plane."""
        c, s = math.cos(self.yaw_rad), math.sin(self.yaw_rad)
        return np.array([[c, -s], [s, c]])

    def node_grid(self, i: int, j: int) -> FloatArray:
        """(2,) grid coordinates of intersection (i, j), m."""
        k = self.half
        if not (-k <= i <= k and -k <= j <= k):
            raise ConfigError(f"trajectory: the route left the street grid at ({i}, {j}); "
                              "use a shorter drive")
        return np.array([self.xs[i + k], self.ys[j + k]])

    def node_W(self, i: int, j: int) -> FloatArray:
        """(2,) horizontal W coordinates of intersection (i, j), m."""
        return self.R_W_grid @ self.node_grid(i, j)


#: Grid step of each direction code: 0 = +x (grid east), 1 = +y, 2 = -x, 3 = -y.
STEPS = ((1, 0), (0, 1), (-1, 0), (0, -1))


@dataclass(frozen=True, eq=False)
class Route:
    """The intersections the car passes, in order, and where it turns.

    Attributes:
        nodes: (M, 2) int grid indices ``(i, j)`` of the intersections, in driving order.
        directions: (M + 1,) direction code of each leg: ``directions[0]`` leads to
            ``nodes[0]``, ``directions[k]`` from ``nodes[k-1]`` to ``nodes[k]``,
            ``directions[M]`` leaves the last node.
        start_grid: (2,) grid coordinates of the start (on the street before ``nodes[0]``).
    """

    nodes: IntArray
    directions: IntArray
    start_grid: FloatArray

    def edges(self) -> list[tuple[tuple[int, int], tuple[int, int]]]:
        """Driven street segments between consecutive nodes, as sorted node pairs."""
        out = []
        for a, b in zip(self.nodes[:-1], self.nodes[1:], strict=True):
            na, nb = (int(a[0]), int(a[1])), (int(b[0]), int(b[1]))
            out.append((min(na, nb), max(na, nb)))
        return out


def random_route(rng: np.random.Generator, grid: StreetGrid, cfg: TrajectoryConfig,
                  min_length_m: float) -> Route:
    """A random walk on the grid long enough to cover ``min_length_m`` of centre line."""
    soft_radius = max(400.0, 300.0 * math.sqrt(max(min_length_m, 1.0) / 1000.0))
    node = (0, 0)
    direction = 0
    prev = grid.node_grid(-1, 0)
    here = grid.node_grid(0, 0)
    start = prev + 0.5 * (here - prev)
    nodes = [node]
    dirs = [direction]
    length = float(np.linalg.norm(here - start))
    visited: set[tuple[tuple[int, int], tuple[int, int]]] = set()
    p_turn = cfg.turn_probability
    while length < min_length_m:
        pos = grid.node_grid(*node)
        r = float(np.linalg.norm(pos))
        options = []
        weights = []
        for turn, w in ((0, 1.0 - p_turn), (1, 0.5 * p_turn), (3, 0.5 * p_turn)):
            if w <= 0:
                continue
            d = (direction + turn) % 4
            nxt = (node[0] + STEPS[d][0], node[1] + STEPS[d][1])
            if max(abs(nxt[0]), abs(nxt[1])) >= grid.half:
                continue
            weight = w
            if r > soft_radius and p_turn > 0:
                step = np.array(STEPS[d], dtype=float)
                weight *= 3.0 if float(step @ pos) < 0 else 0.3
            key = (min(node, nxt), max(node, nxt))
            if key in visited:
                weight *= 0.35
            options.append((d, nxt))
            weights.append(weight)
        if not options:
            raise ConfigError("trajectory: the route reached the edge of the street grid; "
                              "use a shorter drive or a larger turn_probability")
        wts = np.asarray(weights)
        k = int(rng.choice(len(options), p=wts / wts.sum()))
        d, nxt = options[k]
        visited.add((min(node, nxt), max(node, nxt)))
        length += float(np.linalg.norm(grid.node_grid(*nxt) - pos))
        node, direction = nxt, d
        nodes.append(node)
        dirs.append(d)
    dirs.append(dirs[-1])  # leave the last node straight on
    return Route(np.asarray(nodes, dtype=np.int64), np.asarray(dirs, dtype=np.int64),
                 np.asarray(start, dtype=np.float64))


# --------------------------------------------------------------------------- path
@dataclass(frozen=True, eq=False)
class _TurnTable:
    """A left turn by +90 deg in its own frame (start at the origin, heading +x)."""

    length: float
    kappa_max: float
    transition: float
    u: FloatArray  # (K,) arc length samples
    x: FloatArray
    y: FloatArray
    theta: FloatArray

    @staticmethod
    def make(radius: float, transition: float) -> _TurnTable:
        kmax = 1.0 / radius
        L1 = transition
        L2 = 0.5 * math.pi * radius - L1
        if L2 < 0:
            raise ConfigError("trajectory.transition_m is too long for the turn radius")
        length = 2 * L1 + L2
        n = max(int(math.ceil(length / _TURN_DS)), 8)
        u = np.linspace(0.0, length, n + 1)
        th = _turn_theta(u, kmax, L1, L2, length)
        # Integrate cos/sin(theta) with 3-point Gauss-Legendre on each interval.
        g = np.array([-math.sqrt(0.6), 0.0, math.sqrt(0.6)])
        wg = np.array([5.0, 8.0, 5.0]) / 18.0
        a, b = u[:-1], u[1:]
        mid, half = 0.5 * (a + b), 0.5 * (b - a)
        uq = mid[:, None] + half[:, None] * g[None, :]
        tq = _turn_theta(uq, kmax, L1, L2, length)
        dx = (np.cos(tq) @ wg) * (b - a)
        dy = (np.sin(tq) @ wg) * (b - a)
        x = np.concatenate([[0.0], np.cumsum(dx)])
        y = np.concatenate([[0.0], np.cumsum(dy)])
        return _TurnTable(length, kmax, L1, u, x, y, th)

    def kappa(self, u: FloatArray) -> FloatArray:
        """Curvature at arc length ``u`` (left turn: positive), 1/m."""
        L1, L = self.transition, self.length
        k = np.minimum(np.minimum(u, L - u) / L1, 1.0)
        return np.asarray(self.kappa_max * np.clip(k, 0.0, 1.0), dtype=np.float64)


def _turn_theta(u: FloatArray, kmax: float, L1: float, L2: float, L: float) -> FloatArray:
    """Heading of the clothoid-arc-clothoid left turn at arc length ``u``, rad."""
    u = np.clip(u, 0.0, L)
    ramp = kmax * u * u / (2 * L1)
    arc = kmax * L1 / 2 + kmax * (u - L1)
    down = 0.5 * math.pi - kmax * (L - u) ** 2 / (2 * L1)
    return np.asarray(np.where(u < L1, ramp, np.where(u <= L1 + L2, arc, down)),
                      dtype=np.float64)


@dataclass(eq=False)
class Path2D:
    """The horizontal path of the rear-axle midpoint: lines and tabulated turns.

    Attributes:
        seg_s0: (S,) arc length at the start of each segment, m.
        seg_len: (S,) segment lengths, m.
        seg_xy0: (S, 2) W position at the start of each segment, m.
        seg_heading0: (S,) heading at the start of each segment (unwrapped), rad.
        seg_turn: (S,) index into ``turns`` (-1 for a straight line).
        seg_sign: (S,) +1 left turn, -1 right turn, 0 line.
        turns: the turn tables.
        node_s: (M,) arc length at which the path passes each route node (closest point).
        node_turn_start_s: (M,) arc length where the turn at the node starts (NaN: straight).
        leg_breaks_s: arc lengths where a new cruise leg starts (turn midpoints).
    """

    seg_s0: FloatArray
    seg_len: FloatArray
    seg_xy0: FloatArray
    seg_heading0: FloatArray
    seg_turn: IntArray
    seg_sign: FloatArray
    turns: list[_TurnTable]
    node_s: FloatArray
    node_turn_start_s: FloatArray
    leg_breaks_s: FloatArray
    _turn_offsets: IntArray = field(init=False, repr=False)
    _turn_n: IntArray = field(init=False, repr=False)
    _turn_step: FloatArray = field(init=False, repr=False)
    _turn_kmax: FloatArray = field(init=False, repr=False)
    _turn_l1: FloatArray = field(init=False, repr=False)
    _turn_len: FloatArray = field(init=False, repr=False)
    _turn_x: FloatArray = field(init=False, repr=False)
    _turn_y: FloatArray = field(init=False, repr=False)
    _turn_th: FloatArray = field(init=False, repr=False)

    def __post_init__(self) -> None:
        ts = self.turns
        sizes = np.array([t.u.size for t in ts], dtype=np.int64)
        self._turn_offsets = np.concatenate([[0], np.cumsum(sizes)[:-1]]).astype(np.int64) \
            if ts else np.zeros(0, dtype=np.int64)
        self._turn_n = sizes
        self._turn_step = np.array([t.u[1] - t.u[0] for t in ts])
        self._turn_kmax = np.array([t.kappa_max for t in ts])
        self._turn_l1 = np.array([t.transition for t in ts])
        self._turn_len = np.array([t.length for t in ts])
        cat = (lambda name: np.concatenate([getattr(t, name) for t in ts])) if ts else \
            (lambda name: np.zeros(0))
        self._turn_x = cat("x")
        self._turn_y = cat("y")
        self._turn_th = cat("theta")

    @property
    def length(self) -> float:
        """Total arc length, m."""
        return float(self.seg_s0[-1] + self.seg_len[-1])

    def evaluate(self, s: ArrayLike) -> tuple[FloatArray, FloatArray, FloatArray]:
        """Horizontal position, heading and curvature at arc lengths ``s``.

        Args:
            s: (N,) arc lengths, m (clipped to ``[0, length]``).

        Returns:
            xy: (N, 2) W position, m; heading: (N,) unwrapped heading from E's x axis, rad;
            kappa: (N,) signed curvature (left positive), 1/m.
        """
        s = np.clip(np.asarray(s, dtype=np.float64), 0.0, self.length)
        k = np.clip(np.searchsorted(self.seg_s0, s, side="right") - 1, 0, self.seg_s0.size - 1)
        u = s - self.seg_s0[k]
        h0 = self.seg_heading0[k]
        c0, s0 = np.cos(h0), np.sin(h0)
        lx = u.copy()
        ly = np.zeros_like(u)
        th = np.zeros_like(u)
        kap = np.zeros_like(u)
        is_turn = self.seg_turn[k] >= 0
        if np.any(is_turn):
            ti = self.seg_turn[k][is_turn]
            ut = u[is_turn]
            off = self._turn_offsets[ti]
            f = ut / self._turn_step[ti]
            j = np.clip(np.floor(f).astype(np.int64), 0, self._turn_n[ti] - 2)
            w = f - j
            idx = off + j
            sign = self.seg_sign[k][is_turn]
            lx[is_turn] = (1 - w) * self._turn_x[idx] + w * self._turn_x[idx + 1]
            ly[is_turn] = sign * ((1 - w) * self._turn_y[idx] + w * self._turn_y[idx + 1])
            th[is_turn] = sign * ((1 - w) * self._turn_th[idx] + w * self._turn_th[idx + 1])
            ramp = np.minimum(ut, self._turn_len[ti] - ut) / self._turn_l1[ti]
            kap[is_turn] = sign * self._turn_kmax[ti] * np.clip(ramp, 0.0, 1.0)
        xy = self.seg_xy0[k] + np.stack([c0 * lx - s0 * ly, s0 * lx + c0 * ly], axis=1)
        return xy, h0 + th, kap


def _line_intersection(p1: FloatArray, u1: FloatArray, p2: FloatArray,
                       u2: FloatArray) -> FloatArray:
    A = np.column_stack([u1, -u2])
    t = np.linalg.solve(A, p2 - p1)
    return np.asarray(p1 + t[0] * u1, dtype=np.float64)


def build_path(route: Route, grid: StreetGrid, cfg: TrajectoryConfig,
                rng: np.random.Generator) -> Path2D:
    """Lines along the right lane joined by clothoid turns at the turning nodes."""
    R = grid.R_W_grid
    dir_W = [R @ np.array(st, dtype=float) for st in STEPS]

    def left(u: FloatArray) -> FloatArray:
        return np.array([-u[1], u[0]])

    lane = cfg.lane_offset_m
    r_lo, r_hi = cfg.turn_radius_m
    r_mid = 0.5 * (r_lo + r_hi)
    turns: list[_TurnTable] = []
    seg_s0: list[float] = []
    seg_len: list[float] = []
    seg_xy0: list[FloatArray] = []
    seg_h0: list[float] = []
    seg_turn: list[int] = []
    seg_sign: list[float] = []
    leg_breaks: list[float] = [0.0]
    node_s: list[float] = []
    node_turn: list[float] = []

    d0 = int(route.directions[0])
    u = dir_W[d0]
    pos = R @ route.start_grid - lane * left(u)
    heading = math.atan2(float(u[1]), float(u[0]))
    s = 0.0
    M = route.nodes.shape[0]
    for k in range(M):
        d_in, d_out = int(route.directions[k]), int(route.directions[k + 1])
        node = grid.node_W(int(route.nodes[k, 0]), int(route.nodes[k, 1]))
        u1 = dir_W[d_in]
        # Where the path passes the node (closest point on the incoming lane line).
        s_node = s + float((node - pos) @ u1)
        if d_in == d_out:
            node_s.append(s_node)
            node_turn.append(float("nan"))
            continue
        u2 = dir_W[d_out]
        sign = 1.0 if (d_out - d_in) % 4 == 1 else -1.0
        radius = float(rng.uniform(r_lo, r_mid) if sign < 0 else rng.uniform(r_mid, r_hi))
        table = _TurnTable.make(radius, cfg.transition_m)
        corner = _line_intersection(node - lane * left(u1), u1, node - lane * left(u2), u2)
        d_in_m = float(table.x[-1])
        d_out_m = float(table.y[-1])
        turn_start = corner - d_in_m * u1
        line_len = float((turn_start - pos) @ u1)
        if line_len < 0.0:
            raise ConfigError("trajectory: two turns overlap; increase trajectory.block_m or "
                              "decrease trajectory.turn_radius_m")
        seg_s0.append(s)
        seg_len.append(line_len)
        seg_xy0.append(pos.copy())
        seg_h0.append(heading)
        seg_turn.append(-1)
        seg_sign.append(0.0)
        s += line_len
        node_s.append(s_node)
        node_turn.append(s)
        turns.append(table)
        seg_s0.append(s)
        seg_len.append(table.length)
        seg_xy0.append(turn_start.copy())
        seg_h0.append(heading)
        seg_turn.append(len(turns) - 1)
        seg_sign.append(sign)
        leg_breaks.append(s + 0.5 * table.length)
        s += table.length
        heading += sign * 0.5 * math.pi
        pos = corner + d_out_m * u2
    # Final straight on through the last nodes and 400 m past them (the drive ends earlier).
    last = grid.node_W(int(route.nodes[-1, 0]), int(route.nodes[-1, 1]))
    seg_s0.append(s)
    seg_len.append(max(float((last - pos) @ dir_W[int(route.directions[-1])]), 0.0) + 400.0)
    seg_xy0.append(pos.copy())
    seg_h0.append(heading)
    seg_turn.append(-1)
    seg_sign.append(0.0)
    return Path2D(np.asarray(seg_s0), np.asarray(seg_len), np.asarray(seg_xy0),
                  np.asarray(seg_h0), np.asarray(seg_turn, dtype=np.int64),
                  np.asarray(seg_sign), turns, np.asarray(node_s), np.asarray(node_turn),
                  np.asarray(leg_breaks))

