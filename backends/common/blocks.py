"""A named block of an estimator's covariance: the index maps of the MSCKF's state and of the
smoother's marginals."""

from __future__ import annotations

from dataclasses import dataclass

__all__ = ["Block"]


@dataclass(frozen=True)
class Block:
    """One entry of an index map: a named block of a covariance.

    Attributes:
        name: block name (``pose``, ``clone:<ns>``, ``extrinsic``, ``gps_bias``, ...).
        dim: its dimension.
        offset: its first row/column in the covariance.
    """

    name: str
    dim: int
    offset: int

    @property
    def slice(self) -> slice:
        """Rows/columns of the block in the covariance."""
        return slice(self.offset, self.offset + self.dim)
