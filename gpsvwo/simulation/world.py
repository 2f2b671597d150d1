"""The city along the route as a :class:`~gpsvwo.simulation.scene.Scene` of textured quads.

Only the streets the car drives (plus the first ``cross_street_m`` of the cross streets at
its intersections) are built, so memory grows with the route, not with the grid. Along each
such street segment:

* **Buildings** on both sides, ``setback_m`` behind the kerb, ``building_gap_m`` apart:
  a front facade (normal towards the street) with a grid of windows, shop windows and a
  door on the ground floor (plus stone blocks on ``brick_fraction`` of them), and a side
  wall at each end (``building_depth_m`` deep) with a column or two of windows. The first
  ``road_half_width + max setback + 1`` metres from each intersection stay free, so the
  corner buildings of the cross street show their side walls.
* **Poles** (with bands and, on some, a sign plate facing the traffic) and **trees** (trunk
  and crown) on the sidewalks; each is a pair of crossed quads, visible from any side.
* **Road tiles** about 8 m long covering carriageway and sidewalks, each in the terrain's
  tangent plane at its centre (within millimetres of the road the wheels roll on), carrying
  the lane dashes (centre line and lane dividers) and, next to intersections, zebra
  crossings; plain tiles cover the intersections.

Every texture rectangle's four corners are landmarks with unique ids (``Scene.landmark_ids``,
consecutive from 0 in creation order) and ``Scene.landmark_quad`` says which quad draws them.
Each street side draws from its own generator seeded by ``(world seed, segment, side)``, so a
street looks the same however long the drive is.
"""

from __future__ import annotations

import math
from collections.abc import Iterable

import numpy as np
from numpy.typing import NDArray

from gpsvwo.simulation.config import WorldConfig
from gpsvwo.simulation.scene import Quad, QuadKind, Scene
from gpsvwo.simulation.streets import STEPS, StreetGrid
from gpsvwo.simulation.trajectory import DriveTrajectory, Terrain
from gpsvwo.types import FloatArray

__all__ = ["build_world", "Edge"]

Edge = tuple[tuple[int, int], tuple[int, int]]
_UP = np.array([0.0, 0.0, 1.0])
#: Poles and trees stand this high above the terrain, so that they stay above the road
#: tiles (which deviate from the curved terrain by a few mm) and never intersect them, m.
_LIFT_M = 0.03
#: Road tiles end this far before the nearest possible facade, m.
_TILE_GAP_M = 0.2
#: Poles and trees stand this far beyond the kerb, on the sidewalk, m.
_POLE_M = 1.9
_TREE_M = 2.4
#: Nominal road tile length, m.
_TILE_M = 8.0
#: Base grey of the road tiles: the renderer's default ground grey, so cracks between tiles
#: do not show.
_ROAD_GRAY = 95.0


def _unit3(v: FloatArray) -> FloatArray:
    return np.asarray(v / np.linalg.norm(v), dtype=np.float64)


def _rects(rows: Iterable[tuple[float, float, float, float]]) -> FloatArray:
    a = np.asarray(list(rows), dtype=np.float64)
    return a.reshape(-1, 4)


class _Builder:
    """Accumulates quads and their landmarks."""

    def __init__(self) -> None:
        self.quads: list[Quad] = []
        self.points: list[FloatArray] = []
        self.owner: list[NDArray[np.int64]] = []

    def add(self, kind: QuadKind, origin: FloatArray, axis_s: FloatArray, axis_t: FloatArray,
            width: float, height: float, base_gray: float, rects: FloatArray,
            rect_gray: FloatArray, seed: int) -> None:
        """Add one quad; rectangles are clipped to lie strictly inside it."""
        if width <= 0.05 or height <= 0.05:
            return
        r = np.asarray(rects, dtype=np.float64).reshape(-1, 4)
        g = np.asarray(rect_gray, dtype=np.float64).reshape(-1)
        if r.shape[0]:
            eps = 0.01
            keep = ((r[:, 0] >= eps) & (r[:, 1] >= eps) & (r[:, 2] <= width - eps)
                    & (r[:, 3] <= height - eps) & (r[:, 2] - r[:, 0] > 0.05)
                    & (r[:, 3] - r[:, 1] > 0.05))
            r, g = r[keep], g[keep]
        q = Quad(kind=kind, origin_W=np.asarray(origin, dtype=np.float64),
                 axis_s_W=_unit3(np.asarray(axis_s, dtype=np.float64)),
                 axis_t_W=_unit3(np.asarray(axis_t, dtype=np.float64)),
                 width_m=float(width), height_m=float(height), base_gray=float(base_gray),
                 rects_st=r, rect_gray=g, seed=int(seed))
        idx = len(self.quads)
        self.quads.append(q)
        if r.shape[0]:
            self.points.append(q.rect_corners_W().reshape(-1, 3))
            self.owner.append(np.full(4 * r.shape[0], idx, dtype=np.int64))

    def scene(self) -> Scene:
        pts = np.concatenate(self.points) if self.points else np.zeros((0, 3))
        own = np.concatenate(self.owner) if self.owner else np.zeros(0, dtype=np.int64)
        return Scene(quads=self.quads, landmark_ids=np.arange(pts.shape[0], dtype=np.int64),
                     landmarks_W=pts, landmark_quad=own)


def _contrast_gray(rng: np.random.Generator, base: float, n: int) -> FloatArray:
    """Rectangle intensities at least 50 grey levels away from ``base``."""
    dark = rng.uniform(15.0, max(base - 50.0, 20.0), size=n)
    light = rng.uniform(min(base + 50.0, 235.0), 245.0, size=n)
    use_dark = (base > 110.0) | (rng.uniform(size=n) < 0.15)
    return np.asarray(np.where(use_dark, dark, light), dtype=np.float64)


# --------------------------------------------------------------------------- textures
def _facade_texture(rng: np.random.Generator, width: float, height: float, g0: float,
                    brick: bool) -> tuple[FloatArray, float]:
    """Window grid, ground floor and (optionally) stone blocks of a facade.

    Args:
        width, height: quad size, m; ``g0``: ``t`` of the highest ground point, m.

    Returns:
        rects (K, 4) in (s, t), and the base grey.
    """
    base = float(rng.choice([rng.uniform(140, 210), rng.uniform(60, 100)], p=[0.7, 0.3]))
    rows: list[tuple[float, float, float, float]] = []
    gf = rng.uniform(3.5, 4.5)
    # ground floor: shop windows and a door
    s = rng.uniform(0.4, 1.2)
    door_done = False
    while s < width - 1.0:
        if not door_done and rng.uniform() < 0.4:
            w = rng.uniform(0.9, 1.6)
            if s + w > width - 0.4:
                break
            rows.append((s, g0 + 0.05, s + w, g0 + rng.uniform(2.1, 2.5)))
            door_done = True
        else:
            w = rng.uniform(1.5, 4.5)
            if s + w > width - 0.4:
                w = width - 0.4 - s
                if w < 0.8:
                    break
            rows.append((s, g0 + rng.uniform(0.4, 0.8), s + w, g0 + gf - rng.uniform(0.5, 0.9)))
        s += w + rng.uniform(0.4, 1.5)
    # upper floors: a regular grid of windows
    fh = rng.uniform(3.0, 3.8)
    ws = rng.uniform(2.4, 4.0)
    ww = ws * rng.uniform(0.35, 0.65)
    wh = fh * rng.uniform(0.4, 0.6)
    sill = rng.uniform(0.8, 1.0)
    n_col = int((width - 1.0) // ws)
    n_floor = int((height - g0 - gf - 0.6) // fh)
    if n_col >= 1 and n_floor >= 1:
        s0 = 0.5 * (width - n_col * ws) + 0.5 * (ws - ww)
        cols = s0 + ws * np.arange(n_col)
        t_lo = g0 + gf + sill + fh * np.arange(n_floor)
        S, T = np.meshgrid(cols, t_lo, indexing="xy")
        skip = rng.uniform(size=S.shape) < 0.05  # a few blind windows
        for sv, tv in zip(S[~skip].ravel(), T[~skip].ravel(), strict=True):
            rows.append((float(sv), float(tv), float(sv + ww), float(tv + wh)))
    r = _rects(rows)
    if brick:
        bw, bh = rng.uniform(0.8, 1.4), rng.uniform(0.4, 0.6)
        stones: list[tuple[float, float, float, float]] = []
        for k in range(2):
            t0 = g0 + 0.05 + k * (bh + 0.06)
            sv = 0.05 + 0.5 * bw * (k % 2)
            while sv + bw < width - 0.05:
                stones.append((sv, t0, sv + bw - 0.06, t0 + bh))
                sv += bw
        st = _rects(stones)
        if st.shape[0] and r.shape[0]:
            ov = ((st[:, None, 0] < r[None, :, 2]) & (r[None, :, 0] < st[:, None, 2])
                  & (st[:, None, 1] < r[None, :, 3]) & (r[None, :, 1] < st[:, None, 3]))
            st = st[~ov.any(axis=1)]
        r = np.concatenate([r, st])
    return r, base


def _drop_overlaps(r: FloatArray) -> FloatArray:
    """Drop rectangles that overlap an earlier one (keeps corners unambiguous)."""
    keep: list[int] = []
    for i in range(r.shape[0]):
        ok = True
        for j in keep:
            if (r[i, 0] < r[j, 2] and r[j, 0] < r[i, 2] and r[i, 1] < r[j, 3]
                    and r[j, 1] < r[i, 3]):
                ok = False
                break
        if ok:
            keep.append(i)
    return r[keep]


def _side_texture(rng: np.random.Generator, depth: float, height: float,
                  g0: float) -> tuple[FloatArray, float]:
    base = float(rng.uniform(110, 190))
    rows: list[tuple[float, float, float, float]] = []
    n_col = int(rng.integers(0, 3)) if depth > 4 else 0
    fh = rng.uniform(3.0, 3.8)
    n_floor = int((height - g0 - 1.0) // fh)
    for c in range(n_col):
        s0 = depth * (c + 1) / (n_col + 1) - 0.6
        for f in range(n_floor):
            t0 = g0 + 1.0 + f * fh
            rows.append((s0, t0, s0 + 1.2, t0 + 1.4))
    return _rects(rows), base


# --------------------------------------------------------------------------- geometry
class _Street:
    """A straight street segment between two intersections, in W."""

    def __init__(self, grid: StreetGrid, edge: Edge) -> None:
        (ia, ja), (ib, jb) = edge
        self.a = grid.node_W(ia, ja)
        self.b = grid.node_W(ib, jb)
        d = self.b - self.a
        self.length = float(np.linalg.norm(d))
        self.u = d / self.length
        self.n = np.array([-self.u[1], self.u[0]])

    def xy(self, along: float | FloatArray, lateral: float | FloatArray) -> FloatArray:
        al = np.asarray(along, dtype=np.float64)[..., None]
        la = np.asarray(lateral, dtype=np.float64)[..., None]
        return np.asarray(self.a + al * self.u + la * self.n, dtype=np.float64)


def _face_rng(seed: int, edge: Edge, side: int, kind: int, half: int) -> np.random.Generator:
    (ia, ja), (ib, jb) = edge
    return np.random.default_rng([seed, ia + half, ja + half, ib + half, jb + half,
                                  side + 1, kind])


def _ground(terrain: Terrain, xy: FloatArray) -> FloatArray:
    z, _ = terrain.height(np.atleast_2d(xy))
    return z


def _buildings(b: _Builder, st: _Street, side: int, intervals: list[tuple[float, float]],
               cfg: WorldConfig, terrain: Terrain, rng: np.random.Generator,
               clear: float) -> None:
    """Buildings along one side of a street within the along-street ``intervals``.

    A side wall within reach of the cross street is cut short of the plane ``clear`` m from
    the street's centre line, where the cross street's corner building has its own side
    wall, so that no two quads intersect.
    """
    hw = cfg.road_half_width_m
    reach = clear + 1.25 * cfg.building_depth_m
    u3 = np.array([st.u[0], st.u[1], 0.0])
    for lo, hi in intervals:
        a = lo + rng.uniform(0.0, cfg.building_gap_m[1])
        while a < hi - 4.0:
            w = float(rng.uniform(*cfg.building_width_m))
            if a + w > hi:
                w = hi - a
            if w < 4.0:
                break
            setback = float(rng.uniform(*cfg.setback_m))
            height = float(rng.uniform(*cfg.building_height_m))
            depth = cfg.building_depth_m * float(rng.uniform(0.8, 1.2))
            lat = side * (hw + setback)
            samples = np.linspace(a, a + w, max(int(w // 2) + 2, 3))
            zs = _ground(terrain, st.xy(samples, np.full(samples.size, lat)))
            z_lo, z_hi = float(zs.min()) - 0.02, float(zs.max())
            g0 = z_hi - z_lo
            qh = height + g0
            # front facade: normal (axis_s x up) must point to the street (-side * n)
            if side > 0:
                origin_xy, axis_s = st.xy(a, lat), u3
            else:
                origin_xy, axis_s = st.xy(a + w, lat), -u3
            rects, base = _facade_texture(rng, w, qh, g0, rng.uniform() < cfg.brick_fraction)
            b.add(QuadKind.FACADE, np.array([origin_xy[0], origin_xy[1], z_lo]), axis_s, _UP,
                  w, qh, base, rects, _contrast_gray(rng, base, rects.shape[0]),
                  int(rng.integers(2**31)))
            # side walls at both ends, outward normals -u (at a) and +u (at a + w)
            if depth > 0.5:
                for along, m in ((a, -u3), (a + w, u3)):
                    wall = depth
                    if along < reach or along > st.length - reach:
                        wall = min(depth, clear - (hw + setback) - 0.3)
                    if wall < 0.5:
                        continue
                    axis = np.cross(_UP, m)
                    front = st.xy(along, lat)
                    back = st.xy(along, lat + side * wall)
                    toward_back = np.array([back[0] - front[0], back[1] - front[1], 0.0])
                    start = front if float(axis @ toward_back) > 0 else back
                    zs2 = _ground(terrain, st.xy(np.full(3, along),
                                                 lat + side * np.linspace(0, wall, 3)))
                    z2_lo = min(float(zs2.min()) - 0.02, z_lo)
                    g2 = float(zs2.max()) - z2_lo
                    r2, base2 = _side_texture(rng, wall, height + g2, g2)
                    b.add(QuadKind.FACADE, np.array([start[0], start[1], z2_lo]), axis, _UP,
                          wall, height + g2, base2, r2,
                          _contrast_gray(rng, base2, r2.shape[0]), int(rng.integers(2**31)))
            # sidewalk in front of a building set back beyond the road tiles
            edge = _tile_edge(cfg)
            strip = hw + setback - 0.05 - edge
            if strip > 0.1:
                n_p = max(1, int(math.ceil(w / _TILE_M)))
                for k in range(n_p):
                    a_mid = a + (k + 0.5) * w / n_p
                    center = st.xy(a_mid, side * (edge + 0.5 * strip))
                    _tile(b, terrain, center, st.u, w / n_p, strip, np.zeros((0, 4)), rng)
            a += w + float(rng.uniform(*cfg.building_gap_m))


def _billboard(b: _Builder, kind: QuadKind, center: FloatArray, u3: FloatArray, side: int,
               width: float, height: float, base: float, rects: FloatArray, gray: FloatArray,
               rng: np.random.Generator) -> None:
    """A vertical quad standing on ``center`` (bottom centre), turned 45 deg from the street.

    Turned so that traffic in both directions sees it at 45 deg; it never intersects another
    quad (the renderer sorts quads back to front and needs that).
    """
    c45 = math.sqrt(0.5)
    perp = np.cross(_UP, u3)
    ax = c45 * u3 + side * c45 * perp
    origin = center - 0.5 * width * ax
    b.add(kind, origin, ax, _UP, width, height, base, rects, gray, int(rng.integers(2**31)))


def _street_furniture(b: _Builder, st: _Street, side: int, lo: float, hi: float,
                      cfg: WorldConfig, terrain: Terrain, rng: np.random.Generator) -> None:
    hw = cfg.road_half_width_m
    u3 = np.array([st.u[0], st.u[1], 0.0])
    poles: list[float] = []
    if cfg.pole_spacing_m > 0:
        a = lo + rng.uniform(0.0, cfg.pole_spacing_m)
        while a < hi:
            poles.append(a)
            a += cfg.pole_spacing_m * rng.uniform(0.7, 1.3)
    for a in poles:
        xy = st.xy(a, side * (hw + _POLE_M))
        z = float(_ground(terrain, xy)[0]) + _LIFT_M
        h = float(rng.uniform(5.0, 8.0))
        w = 0.28
        nb = int(rng.integers(2, 4))
        ts = np.sort(rng.uniform(1.2, h - 0.8, size=nb))
        rects = _rects((0.04, t, w - 0.04, t + rng.uniform(0.25, 0.5)) for t in ts)
        rects = _drop_overlaps(rects)
        base = float(rng.uniform(70, 120))
        _billboard(b, QuadKind.POLE, np.array([xy[0], xy[1], z]), u3, side, w, h, base, rects,
                   _contrast_gray(rng, base, rects.shape[0]), rng)
        if rng.uniform() < 0.5:
            # a sign plate facing the traffic of this side (right-hand traffic)
            face = -u3 if side < 0 else u3
            axis = np.cross(_UP, face)
            sw, sh = float(rng.uniform(0.6, 0.9)), float(rng.uniform(0.6, 1.0))
            zb = z + float(rng.uniform(2.2, 3.0))
            origin = np.array([xy[0], xy[1], zb]) - 0.5 * sw * axis + 0.2 * face
            sb = float(rng.uniform(180, 240))
            r = _rects([(0.1, 0.1, sw - 0.1, 0.45 * sh), (0.15, 0.55 * sh, sw - 0.15, sh - 0.1)])
            b.add(QuadKind.POLE, origin, axis, _UP, sw, sh, sb, r,
                  _contrast_gray(rng, sb, 2), int(rng.integers(2**31)))
    if cfg.tree_spacing_m > 0:
        a = lo + rng.uniform(0.0, cfg.tree_spacing_m)
        while a < hi:
            if not poles or min(abs(a - p) for p in poles) > 3.0:
                xy = st.xy(a, side * (hw + _TREE_M))
                z = float(_ground(terrain, xy)[0]) + _LIFT_M
                th = float(rng.uniform(2.3, 3.2))
                tw = 0.35
                tr = _rects([(0.05, rng.uniform(0.5, 1.0), tw - 0.05, rng.uniform(1.4, 2.0))])
                tb = float(rng.uniform(50, 90))
                _billboard(b, QuadKind.TREE, np.array([xy[0], xy[1], z]), u3, side, tw, th, tb,
                           tr, _contrast_gray(rng, tb, 1), rng)
                cw, ch = float(rng.uniform(2.0, 3.0)), float(rng.uniform(2.5, 4.0))
                cb = float(rng.uniform(60, 110))
                leaves = []
                for _ in range(int(rng.integers(6, 11))):
                    sz = float(rng.uniform(0.3, 0.8))
                    s0 = float(rng.uniform(0.05, cw - sz - 0.05))
                    t0 = float(rng.uniform(0.05, ch - sz - 0.05))
                    leaves.append((s0, t0, s0 + sz, t0 + sz * rng.uniform(0.6, 1.2)))
                lr = _drop_overlaps(_rects(leaves))
                _billboard(b, QuadKind.TREE, np.array([xy[0], xy[1], z + th]), u3, side, cw,
                           ch, cb, lr, _contrast_gray(rng, cb, lr.shape[0]), rng)
            a += cfg.tree_spacing_m * rng.uniform(0.7, 1.3)


def _tile(b: _Builder, terrain: Terrain, center_xy: FloatArray, u: FloatArray,
          length: float, width: float, rects: FloatArray, rng: np.random.Generator) -> None:
    """A road tile in the terrain's tangent plane at its centre; ``u`` along ``length``."""
    z, grad = terrain.height(np.atleast_2d(center_xy))
    n3 = _unit3(np.array([-grad[0, 0], -grad[0, 1], 1.0]))
    s3 = np.array([u[0], u[1], float(grad[0] @ u)])
    s3 = _unit3(s3 - (s3 @ n3) * n3)
    t3 = np.cross(n3, s3)
    c3 = np.array([center_xy[0], center_xy[1], float(z[0])])
    origin = c3 - 0.5 * length * s3 - 0.5 * width * t3
    base = _ROAD_GRAY
    gray = np.full(rects.shape[0], 225.0)
    b.add(QuadKind.ROAD, origin, s3, t3, length, width, base, rects, gray,
          int(rng.integers(2**31)))


def _tile_edge(cfg: WorldConfig) -> float:
    """Distance from a street's centre line to the edge of its road tiles, m."""
    return cfg.road_half_width_m + cfg.setback_m[0] - _TILE_GAP_M


def _road(b: _Builder, st: _Street, intervals: list[tuple[float, float]], cfg: WorldConfig,
          terrain: Terrain, rng: np.random.Generator, crosswalk_ends: tuple[bool, bool]) -> None:
    hw = cfg.road_half_width_m
    edge = _tile_edge(cfg)
    width = 2 * edge
    dash = cfg.lane_dash_m[0]
    lanes = [0.0]
    if hw >= 6.0:
        lanes += [-0.5 * hw, 0.5 * hw]
    for lo, hi in intervals:
        span = hi - lo
        if span < 1.0:
            continue
        n = max(1, int(round(span / _TILE_M)))
        tl = span / n
        for k in range(n):
            a0 = lo + k * tl
            rows: list[tuple[float, float, float, float]] = []
            first = k == 0 and crosswalk_ends[0] and abs(lo - edge) < 1e-6
            last = k == n - 1 and crosswalk_ends[1] and abs(hi - (st.length - edge)) < 1e-6
            if (first or last) and cfg.crosswalks and tl >= 4.5:
                # zebra stripes across the carriageway, 0.5 m wide, 1 m apart
                s0 = 0.5 if first else tl - 3.5
                t = edge - hw + 0.3
                while t + 0.5 < edge + hw - 0.3:
                    rows.append((s0, t, s0 + 3.0, t + 0.5))
                    t += 1.0
            elif dash > 0 and tl > dash + 0.4:
                s0 = 0.5 * (tl - dash)
                for lat in lanes:
                    tc = 0.5 * width + lat
                    rows.append((s0, tc - 0.075, s0 + dash, tc + 0.075))
            center = st.xy(a0 + 0.5 * tl, 0.0)
            _tile(b, terrain, center, st.u, tl, width, _rects(rows), rng)


def _intervals(length: float, clear: float, ends: tuple[bool, bool], stub: float,
               driven: bool) -> list[tuple[float, float]]:
    """Along-street intervals to build: the whole segment, or stubs from driven ends."""
    lo, hi = clear, length - clear
    if hi <= lo:
        return []
    if driven:
        return [(lo, hi)]
    out: list[tuple[float, float]] = []
    if ends[0]:
        out.append((lo, min(hi, stub)))
    if ends[1]:
        out.append((max(lo, length - stub), hi))
    if len(out) == 2 and out[0][1] >= out[1][0]:
        out = [(out[0][0], out[1][1])]
    return [(a, c) for a, c in out if c - a > 1.0]


def build_world(traj: DriveTrajectory, cfg: WorldConfig, seed: int) -> Scene:
    """Build the city along the driven streets of ``traj``.

    Args:
        traj: the drive (its grid, route and terrain).
        cfg: world configuration.
        seed: world seed (each street side derives its own generator from it).

    Returns:
        the scene: quads in W (= E) and their texture corners as landmarks.
    """
    grid, terrain = traj.grid, traj.terrain
    half = grid.half
    driven = set(traj.driven_edges())
    nodes = {n for e in driven for n in e}
    stubs: dict[Edge, tuple[bool, bool]] = {}
    if cfg.cross_street_m > 0:
        for nd in sorted(nodes):
            for di, dj in STEPS:
                other = (nd[0] + di, nd[1] + dj)
                if max(abs(other[0]), abs(other[1])) >= half:
                    continue
                e = (min(nd, other), max(nd, other))
                if e in driven:
                    continue
                a_end, b_end = stubs.get(e, (False, False))
                stubs[e] = (a_end or e[0] == nd, b_end or e[1] == nd)
    hw = cfg.road_half_width_m
    clear = hw + cfg.setback_m[1] + 1.0
    b = _Builder()
    items: list[tuple[Edge, bool, tuple[bool, bool]]] = [(e, True, (True, True))
                                                          for e in sorted(driven)]
    items += [(e, False, ends) for e, ends in sorted(stubs.items())]
    for edge, is_driven, ends in items:
        st = _Street(grid, edge)
        for side in (1, -1):
            rng = _face_rng(seed, edge, side, 0, half)
            iv = _intervals(st.length, clear, ends, cfg.cross_street_m, is_driven)
            _buildings(b, st, side, iv, cfg, terrain, rng, clear)
            if is_driven:
                _street_furniture(b, st, side, hw + 4.0, st.length - hw - 4.0, cfg, terrain,
                                  _face_rng(seed, edge, side, 1, half))
        road_iv = _intervals(st.length, _tile_edge(cfg), ends, cfg.cross_street_m, is_driven)
        _road(b, st, road_iv, cfg, terrain, _face_rng(seed, edge, 0, 2, half),
              (is_driven, is_driven))
    rng_x = np.random.default_rng([seed, 7])
    for nd in sorted(nodes):
        center = grid.node_W(*nd)
        u = grid.R_W_grid[:, 0]
        size = 2 * _tile_edge(cfg)
        _tile(b, terrain, center, u, size, size, np.zeros((0, 4)), rng_x)
    return b.scene()
