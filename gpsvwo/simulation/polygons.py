"""Polygon helpers of the renderer (:mod:`gpsvwo.simulation.render`), in canvas pixels.

Sutherland–Hodgman clipping, the inset that cancels the dilation of OpenCV's polygon fills,
the drawing layers of a quad's overlapping rectangles, and OpenCV's fixed-point vertices.
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import NDArray

from gpsvwo.types import FloatArray

#: Fractional bits of the polygon vertices handed to OpenCV.
SHIFT = 8
_SHIFT_SCALE = float(1 << SHIFT)
#: Outward shift of an edge filled by ``cv2.fillConvexPoly(LINE_AA)``, px.
AA_DILATION_PX = 0.66
#: An inset vertex moves ``d / sin(angle / 2)``: allow corners of at least ~6 deg.
_MAX_INSET_MOVE_PX = 12.0


def clip_polygon(P: FloatArray, planes: FloatArray) -> FloatArray:
    """Sutherland–Hodgman: the part of convex polygon ``P`` (n, 3) with ``planes @ [p, 1] >= 0``.

    Returns an (m, 3) array, m = 0 when nothing is left.
    """
    for L in planes:
        d = P @ L[:3] + L[3]
        inside = d >= 0.0
        if inside.all():
            continue
        if not inside.any():
            return np.empty((0, 3))
        out: list[FloatArray] = []
        n = P.shape[0]
        for i in range(n):
            j = (i + 1) % n
            if inside[i]:
                out.append(P[i])
            if inside[i] != inside[j]:
                a = d[i] / (d[i] - d[j])
                out.append(P[i] + a * (P[j] - P[i]))
        P = np.asarray(out)
        if P.shape[0] < 3:
            return np.empty((0, 3))
    return P


def inset(X: FloatArray, aa: bool) -> FloatArray:
    """Cancel OpenCV's polygon dilation: move each edge of convex polygons X (M, n, 2) inward.

    Measured on OpenCV 4/5 against exact coverage (box-filtered supersampling):

    * ``LINE_8`` (``cv2.fillPoly``) fills, on each scanline, the pixels from
      ``round(x_left)`` to ``round(x_right)`` and the rows ``round(y_min)..round(y_max)``:
      an edge of unit normal n moves out by about ``0.5·|n_x| + 0.25·|n_y|`` px on average.
    * ``LINE_AA`` (``cv2.fillConvexPoly``) blends a one-pixel-wide anti-aliased rim: every
      edge moves out by ``AA_DILATION_PX`` px, with a scatter of only ~0.03 px.

    Degenerate polygons (tiny, thinner than the inset, or whose vertices would move more than
    ``_MAX_INSET_MOVE_PX``) are returned unchanged.
    """
    E = np.roll(X, -1, axis=1) - X
    L = np.linalg.norm(E, axis=2)
    area2 = np.sum(X[:, :, 0] * np.roll(X[:, :, 1], -1, axis=1)
                   - np.roll(X[:, :, 0], -1, axis=1) * X[:, :, 1], axis=1)
    sgn = np.sign(area2)[:, None]
    with np.errstate(invalid="ignore", divide="ignore"):
        N = np.stack([E[:, :, 1], -E[:, :, 0]], axis=2) * (sgn / L)[:, :, None]  # outward
    if aa:
        d = np.full(N.shape[:2], AA_DILATION_PX)
    else:
        d = 0.5 * np.abs(N[..., 0]) + 0.25 * np.abs(N[..., 1])
    c = np.sum(N * X, axis=2) - d  # line i: N_i · x = c_i
    Np, cp = np.roll(N, 1, axis=1), np.roll(c, 1, axis=1)  # previous edge
    det = Np[..., 0] * N[..., 1] - Np[..., 1] * N[..., 0]
    with np.errstate(invalid="ignore", divide="ignore"):
        x = (cp * N[..., 1] - c * Np[..., 1]) / det
        y = (Np[..., 0] * c - N[..., 0] * cp) / det
    Y = np.stack([x, y], axis=2)
    with np.errstate(invalid="ignore"):
        # valid when finite, no vertex runs away and no edge flips (a sliver thinner than
        # the inset would turn inside out)
        ok = (np.abs(area2) > 8.0) & np.all(np.isfinite(Y), axis=(1, 2)) \
            & np.all(np.linalg.norm(Y - X, axis=2) < _MAX_INSET_MOVE_PX, axis=1) \
            & np.all(np.sum((np.roll(Y, -1, axis=1) - Y) * E, axis=2) > 0.0, axis=1)
    out = X.copy()
    out[ok] = Y[ok]
    return out


def inset_one(X: FloatArray, aa: bool) -> NDArray[np.int32]:
    """:func:`inset` of one convex polygon (n, 2), to fixed point, in plain floats (fast)."""
    pts = X.tolist()
    n = len(pts)
    area2 = 0.0
    for i in range(n):
        x0, y0 = pts[i]
        x1, y1 = pts[(i + 1) % n]
        area2 += x0 * y1 - x1 * y0
    out = X
    if abs(area2) > 8.0:
        sgn = 1.0 if area2 > 0 else -1.0
        lines: list[tuple[float, float, float] | None] = []
        for i in range(n):
            x0, y0 = pts[i]
            x1, y1 = pts[(i + 1) % n]
            ex, ey = x1 - x0, y1 - y0
            L = math.hypot(ex, ey)
            if L < 1e-9:
                lines.append(None)
                continue
            nx, ny = sgn * ey / L, -sgn * ex / L
            d = AA_DILATION_PX if aa else 0.5 * abs(nx) + 0.25 * abs(ny)
            lines.append((nx, ny, nx * x0 + ny * y0 - d))
        res = []
        ok = True
        for i in range(n):
            a, b = lines[i - 1], lines[i]
            if a is None or b is None:
                ok = False
                break
            det = a[0] * b[1] - a[1] * b[0]
            if abs(det) < 1e-12:
                ok = False
                break
            x = (a[2] * b[1] - b[2] * a[1]) / det
            y = (a[0] * b[2] - b[0] * a[2]) / det
            if math.hypot(x - pts[i][0], y - pts[i][1]) >= _MAX_INSET_MOVE_PX:
                ok = False
                break
            res.append((x, y))
        if ok:
            for i in range(n):  # no edge may flip
                j = (i + 1) % n
                if ((res[j][0] - res[i][0]) * (pts[j][0] - pts[i][0])
                        + (res[j][1] - res[i][1]) * (pts[j][1] - pts[i][1])) <= 0.0:
                    ok = False
                    break
        if ok:
            out = np.array(res)
    return to_fixed(out)


def rect_layers(st: FloatArray) -> NDArray[np.int64]:
    """Drawing layer of each axis-aligned rectangle ``(s0, t0, s1, t1)`` (K, 4), in order.

    A rectangle's layer is one more than the highest layer of the earlier rectangles it
    overlaps (0 when none), so drawing layer by layer keeps the given painter order while the
    rectangles of one layer, which never overlap, can be filled by one call.
    """
    K = st.shape[0]
    layers = np.zeros(K, dtype=np.int64)
    if K < 2:
        return layers
    order = np.argsort(st[:, 0], kind="stable")
    s0 = st[order, 0]
    hi = np.searchsorted(s0, st[order, 2], side="left")  # sorted j < hi: s0_j < s1_i
    counts = np.maximum(hi - np.arange(K) - 1, 0)
    if int(counts.sum()) > 100_000_000:  # pathological: keep the order, one rect per layer
        layers[:] = np.arange(K)
        return layers
    # candidate pairs (i, j > i in s0 order) whose s intervals overlap, in bounded blocks
    ends = np.cumsum(counts)
    found_lo: list[NDArray[np.int64]] = []
    found_up: list[NDArray[np.int64]] = []
    i0 = 0
    while i0 < K:
        i1 = int(np.searchsorted(ends, (ends[i0 - 1] if i0 else 0) + 2_000_000, side="right"))
        i1 = min(max(i1, i0 + 1), K)
        c = counts[i0:i1]
        tot = int(c.sum())
        if tot:
            ii = np.repeat(np.arange(i0, i1), c)
            jj = ii + 1 + np.arange(tot) - np.repeat(np.cumsum(c) - c, c)
            a, b = order[ii], order[jj]
            ov = ((st[a, 0] < st[b, 2]) & (st[b, 0] < st[a, 2])
                  & (st[a, 1] < st[b, 3]) & (st[b, 1] < st[a, 3]))
            if ov.any():
                found_lo.append(np.minimum(a[ov], b[ov]))
                found_up.append(np.maximum(a[ov], b[ov]))
        i0 = i1
    if not found_lo:
        return layers
    lo, up = np.concatenate(found_lo), np.concatenate(found_up)
    srt = np.lexsort((lo, up))
    for i_lo, i_up in zip(lo[srt].tolist(), up[srt].tolist(), strict=True):
        if layers[i_up] <= layers[i_lo]:
            layers[i_up] = layers[i_lo] + 1
    return layers


def to_fixed(X: FloatArray) -> NDArray[np.int32]:
    """Vertices in supersampled pixels to OpenCV's fixed point with ``SHIFT`` bits."""
    return np.rint(X * _SHIFT_SCALE).astype(np.int32)

