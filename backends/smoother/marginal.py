"""The smoother's joint marginals with a named index map (as the MSCKF's ``MsckfState``).

A marginal the back-end keeps is the joint covariance of, in this order:

* ``pose``: the keyframe pose's tangent ``ξ = (δθ, δρ)``, 6 dims, always;
* ``extrinsic``: the variable ``e0``, 1 dim (the yaw) or 4 (yaw and the ``p_E_V``
  offset ``δt``, ``carry_p_E_V``), when the yaw is estimated;
* ``gps_bias``: the smoother's newest GPS bias ``b_E_G``, 3 dims, when one is in the window.

Which blocks a matrix holds is said by its :class:`Marginal`, never inferred from its
size (a 10 × 10 matrix is ``pose + e0(4)`` or ``pose + yaw + bias``).
:func:`dense_marginal` is the batch smoother's marginal by a dense QR of the window.
"""

from __future__ import annotations

from typing import Any

import gtsam
import numpy as np
from numpy.typing import NDArray

from gpsvwo.backends.common.blocks import Block
from gpsvwo.backends.smoother.keys import YAW_KEY, is_bias_key

F64 = NDArray[np.float64]

__all__ = ["EXTRINSIC", "GPS_BIAS", "POSE", "Block", "Marginal", "dense_marginal"]

POSE = "pose"
EXTRINSIC = "extrinsic"
GPS_BIAS = "gps_bias"


class Marginal:
    """A joint marginal covariance and the blocks it holds (``pose``, ``extrinsic``,
    ``gps_bias``, in that order).

    Args:
        matrix: (n, n) the covariance; kept as given (not copied).
        ext_dim: dimension of the ``extrinsic`` block (0: absent).
        bias: whether the ``gps_bias`` block is present.

    Raises:
        ValueError: ``matrix`` is not of the size the blocks say.
    """

    def __init__(self, matrix: F64, ext_dim: int = 0, bias: bool = False) -> None:
        blocks = [Block(POSE, 6, 0)]
        if ext_dim:
            blocks.append(Block(EXTRINSIC, int(ext_dim), 6))
        if bias:
            blocks.append(Block(GPS_BIAS, 3, 6 + int(ext_dim)))
        n = blocks[-1].offset + blocks[-1].dim
        if matrix.shape != (n, n):
            raise ValueError(f"marginal: a {matrix.shape} matrix for blocks of {n} dims")
        self._blocks = tuple(blocks)
        self._index = {b.name: b for b in blocks}
        self._M = matrix

    # ------------------------------------------------------------------ index map
    @property
    def dim(self) -> int:
        """Total dimension."""
        return int(self._M.shape[0])

    @property
    def ext_dim(self) -> int:
        """Dimension of the ``extrinsic`` block (0 when absent)."""
        b = self._index.get(EXTRINSIC)
        return b.dim if b is not None else 0

    @property
    def blocks(self) -> tuple[Block, ...]:
        """The index map, in matrix order."""
        return self._blocks

    def block(self, name: str) -> Block:
        """The block called ``name`` (KeyError when absent)."""
        return self._index[name]

    def has(self, name: str) -> bool:
        """Whether the block ``name`` is present."""
        return name in self._index

    def same_layout(self, ext_dim: int, bias: bool) -> bool:
        """Whether the blocks are those of ``Marginal(·, ext_dim, bias)``."""
        return self.ext_dim == ext_dim and self.has(GPS_BIAS) == bias

    # ------------------------------------------------------------------ reading
    @property
    def matrix(self) -> F64:
        """The whole covariance (read it; a new :class:`Marginal` replaces it)."""
        return self._M

    def cov(self, first: str, last: str | None = None) -> F64:
        """The covariance of the blocks from ``first`` to ``last`` (default: ``first``
        alone), consecutive in matrix order: a view of the matrix."""
        a = self._index[first].offset
        b = self._index[last if last is not None else first]
        s = slice(a, b.offset + b.dim)
        return self._M[s, s]

    def without_bias(self) -> Marginal:
        """A copy without the ``gps_bias`` block."""
        n = 6 + self.ext_dim
        return Marginal(self._M[:n, :n].copy(), self.ext_dim)

    def with_pose_noise(self, Q: F64) -> Marginal:
        """A copy with ``Q`` (6, 6) added to the pose block (a dead-reckoned keyframe)."""
        M = self._M.copy()
        M[:6, :6] = M[:6, :6] + Q
        return Marginal(M, self.ext_dim, self.has(GPS_BIAS))


def dense_marginal(smoother: Any, keys: list[int], ext_dim: int) -> F64:
    """Joint marginal of ``keys`` by a dense QR of the smoother's window.

    ``gtsam.Marginals`` factors the information with Cholesky, which failed on 131 of
    1 200 keyframes of the city drive. Here the window is linearized at the estimate with
    ``keys`` ordered last; the marginal information of those is ``R_llᵀ R_ll`` from the R
    factor of the whitened Jacobian.

    Args:
        smoother: a GTSAM fixed-lag smoother (the batch one: its factors are the window).
        keys: the keys of the marginal, in its order (poses, ``YAW_KEY``, bias keys).
        ext_dim: dimension of the value at ``YAW_KEY`` (1 or 4).

    Returns:
        (n, n) the covariance.

    Raises:
        numpy.linalg.LinAlgError: the window is under-determined.
    """
    values = smoother.calculateEstimate()
    gfg = smoother.getFactors().linearize(values)
    order = gtsam.Ordering()
    last = set(keys)
    for k in values.keys():
        if int(k) not in last:
            order.push_back(k)
    for k in keys:
        order.push_back(k)
    A, _ = gfg.jacobian(order)
    n = sum(ext_dim if k == YAW_KEY else 3 if is_bias_key(k) else 6 for k in keys)
    if A.shape[0] < A.shape[1]:
        raise np.linalg.LinAlgError("the window is under-determined")
    R_ll = np.asarray(np.linalg.qr(A, mode="r"))[-n:, -n:]
    Ri = np.linalg.solve(R_ll, np.eye(n))  # triangular: cov = R⁻¹ R⁻ᵀ
    return np.asarray(Ri @ Ri.T, dtype=np.float64)
