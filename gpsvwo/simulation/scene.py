"""The simulated world as the renderer and the feature projector both see it: textured quads.

Everything visible is a planar quad (a building facade, a pole, a road marking) carrying a
texture of axis-aligned rectangles in the quad's own 2-D coordinates. The corners of those
rectangles are the landmarks, so the rendered corner and the projected landmark are the same
3-D point by construction.
"""

from __future__ import annotations

import enum
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray


class QuadKind(enum.Enum):
    """What a quad stands for."""

    FACADE = "facade"
    POLE = "pole"
    TREE = "tree"
    ROAD = "road"


@dataclass(frozen=True, eq=False)
class Quad:
    """A textured planar rectangle in the world frame W (= E, ENU at the simulation origin).

    The quad spans ``origin_W + s * axis_s_W + t * axis_t_W`` for ``s in [0, width_m]`` and
    ``t in [0, height_m]``; ``axis_s_W`` and ``axis_t_W`` are orthonormal. For a facade,
    ``axis_s_W`` runs along the street and ``axis_t_W`` is up; for a road marking both lie in
    the road plane.

    Attributes:
        kind: what it is.
        origin_W: (3,) corner at (s, t) = (0, 0), m.
        axis_s_W: (3,) unit vector of the s axis.
        axis_t_W: (3,) unit vector of the t axis.
        width_m: extent along s, m.
        height_m: extent along t, m.
        base_gray: background intensity of the texture, 0..255.
        rects_st: (K, 4) texture rectangles ``(s0, t0, s1, t1)`` in metres, inside the quad.
        rect_gray: (K,) intensity of each rectangle, 0..255.
        seed: seed of the fine texture noise the renderer may add (stable per quad).
    """

    kind: QuadKind
    origin_W: NDArray[np.float64]
    axis_s_W: NDArray[np.float64]
    axis_t_W: NDArray[np.float64]
    width_m: float
    height_m: float
    base_gray: float
    rects_st: NDArray[np.float64]
    rect_gray: NDArray[np.float64]
    seed: int = 0

    @property
    def normal_W(self) -> NDArray[np.float64]:
        """(3,) unit normal ``axis_s × axis_t``."""
        n = np.cross(self.axis_s_W, self.axis_t_W)
        return np.asarray(n / np.linalg.norm(n), dtype=np.float64)

    def point_W(self, s: NDArray[np.float64] | float, t: NDArray[np.float64] | float
                ) -> NDArray[np.float64]:
        """World points of quad coordinates ``(s, t)``; (..., 3)."""
        s_arr = np.asarray(s, dtype=np.float64)[..., None]
        t_arr = np.asarray(t, dtype=np.float64)[..., None]
        return np.asarray(self.origin_W + s_arr * self.axis_s_W + t_arr * self.axis_t_W)

    def corners_W(self) -> NDArray[np.float64]:
        """(4, 3) corners in order (0,0), (w,0), (w,h), (0,h)."""
        s = np.array([0.0, self.width_m, self.width_m, 0.0])
        t = np.array([0.0, 0.0, self.height_m, self.height_m])
        return self.point_W(s, t)

    def rect_corners_W(self) -> NDArray[np.float64]:
        """(K, 4, 3) world corners of every texture rectangle: (s0,t0),(s1,t0),(s1,t1),(s0,t1)."""
        r = self.rects_st
        s = np.stack([r[:, 0], r[:, 2], r[:, 2], r[:, 0]], axis=1)
        t = np.stack([r[:, 1], r[:, 1], r[:, 3], r[:, 3]], axis=1)
        return self.point_W(s, t)


@dataclass(frozen=True, eq=False)
class Scene:
    """Every quad and every landmark of a simulated world.

    Attributes:
        quads: the textured quads.
        landmark_ids: (N,) int64 ids, unique.
        landmarks_W: (N, 3) landmark positions in W, m.
        landmark_quad: (N,) index into ``quads`` of the quad whose texture draws the landmark.
    """

    quads: list[Quad]
    landmark_ids: NDArray[np.int64]
    landmarks_W: NDArray[np.float64]
    landmark_quad: NDArray[np.int64]
