"""The result of an observability analysis: rank, singular values, named nullspace."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np

from gpsvwo.geometry import FloatArray

__all__ = ["ObservabilityReport"]


def _frozen(a: Any) -> FloatArray:
    arr = np.array(a, dtype=np.float64, copy=True)
    arr.setflags(write=False)
    return arr


@dataclass(frozen=True)
class ObservabilityReport:
    """Rank and nullspace of an observability matrix (or information matrix).

    Attributes:
        rank: numerical rank (singular values above ``tol · σ_max``).
        dim: state dimension in the coordinates of the matrix (the paper's eq. 14 coordinates
            for the symbolic analysis: a quaternion counts 4, the 1-DoF angle 1).
        nullspace: (dim - rank, dim) orthonormal basis of the nullspace, rows, in the matrix's
            coordinates.
        named_directions: human-readable description of the nullspace, one entry per named
            subspace with its DoF (they add up to ``dim - rank``).
        singular_values: all singular values, descending (for an information matrix: the
            square roots of its eigenvalues, so that the tolerance means the same).
        parameterization: ``yaw``, ``pitch``, ``roll``, ``3dof`` or ``unknown``.
        lever_arm: whether the GPS lever arm ``p_O_G`` was non-zero.
        motion: ``general``, ``straight``, ``still`` or ``unknown``.
        anchored: whether the first pose was known (a prior that fixes the gauge of V).
        method: ``symbolic`` (Lie derivatives), ``numeric`` (stacked H·Φ), or ``matrix``.
        blocks: ``(name, dim)`` of the state blocks in the matrix's coordinates.
        block_unobservable: ``(name, unobservable DoF, tangent DoF)`` per block.
        tol: the relative singular-value tolerance used.
        tangent_nullspace: (dim - rank, n_t) the nullspace in tangent coordinates (rotations
            as right-perturbation vectors), rows; equal to ``nullspace`` when the matrix is
            already in tangent coordinates.
        tangent_blocks: ``(name, dim)`` of the tangent coordinates.
        details: extra facts (Lie orders, window length, rank per order, gap, ...).
    """

    rank: int
    dim: int
    nullspace: FloatArray
    named_directions: tuple[str, ...]
    singular_values: FloatArray
    parameterization: str = "unknown"
    lever_arm: bool = False
    motion: str = "unknown"
    anchored: bool = False
    method: str = "matrix"
    blocks: tuple[tuple[str, int], ...] = ()
    block_unobservable: tuple[tuple[str, int, int], ...] = ()
    tol: float = 1e-9
    tangent_nullspace: FloatArray | None = None
    tangent_blocks: tuple[tuple[str, int], ...] = ()
    details: dict[str, Any] = field(default_factory=dict)

    def __post_init__(self) -> None:
        object.__setattr__(self, "nullspace", _frozen(self.nullspace))
        object.__setattr__(self, "singular_values", _frozen(self.singular_values))
        object.__setattr__(self, "named_directions", tuple(self.named_directions))
        tn = self.nullspace if self.tangent_nullspace is None else self.tangent_nullspace
        object.__setattr__(self, "tangent_nullspace", _frozen(tn))
        tb = self.tangent_blocks or self.blocks
        object.__setattr__(self, "tangent_blocks", tuple((str(a), int(b)) for a, b in tb))
        object.__setattr__(self, "blocks", tuple((str(a), int(b)) for a, b in self.blocks))
        object.__setattr__(self, "block_unobservable",
                           tuple((str(a), int(b), int(c)) for a, b, c in self.block_unobservable))

    @property
    def nullity(self) -> int:
        """Number of unobservable directions, ``dim - rank``."""
        return self.dim - self.rank

    @property
    def full_rank(self) -> bool:
        """Whether every state direction is observable."""
        return self.rank == self.dim

    def unobservable_dof(self, block: str) -> int:
        """Number of unobservable DoF of the block named ``block`` (0: fully observable)."""
        for name, k, _ in self.block_unobservable:
            if name == block:
                return k
        raise KeyError(f"no block {block!r}; blocks: {[b[0] for b in self.block_unobservable]}")

    def gap(self) -> float:
        """Ratio of the smallest kept to the largest discarded singular value (inf if none).

        A large gap (say > 1e4) means the rank is unambiguous.
        """
        s = self.singular_values
        if self.rank == 0 or self.rank >= s.size:
            return float("inf")
        lo = float(s[self.rank])
        return float("inf") if lo == 0.0 else float(s[self.rank - 1]) / lo

    def format_text(self) -> str:
        """Plain-text report: the case, the rank, the state dimension, the directions."""
        lines = [
            f"observability ({self.method}): parameterization {self.parameterization}, "
            f"{'lever arm' if self.lever_arm else 'no lever arm'}, "
            f"{'V anchored' if self.anchored else 'V free'}, {self.motion} motion",
            f"  rank {self.rank} of state dimension {self.dim} "
            f"({self.nullity} unobservable direction{'s' if self.nullity != 1 else ''})",
        ]
        if self.blocks:
            lines.append("  state: " + ", ".join(f"{n} ({d})" for n, d in self.blocks))
        if self.named_directions:
            lines.append("  unobservable directions:")
            lines += [f"    - {d}" for d in self.named_directions]
        else:
            lines.append("  unobservable directions: none (fully observable)")
        if self.block_unobservable:
            part = [f"{n} {k}/{d}" for n, k, d in self.block_unobservable if k]
            lines.append("  unobservable DoF per block: " + (", ".join(part) if part else "none"))
        g = self.gap()
        gap = "inf" if g == float("inf") else f"{g:.3g}"
        sv = ", ".join(f"{x:.3g}" for x in self.singular_values)
        lines.append(f"  singular values: {sv}")
        lines.append(f"  rank tolerance {self.tol:g} (relative), singular-value gap {gap}")
        for k, v in self.details.items():
            lines.append(f"  {k}: {v}")
        return "\n".join(lines)

    def to_json_dict(self) -> dict[str, Any]:
        """JSON-safe dict of every field (arrays as nested lists)."""

        def clean(v: Any) -> Any:
            if isinstance(v, np.ndarray):
                return v.tolist()
            if isinstance(v, np.generic):
                return v.item()
            if isinstance(v, dict):
                return {str(k): clean(x) for k, x in v.items()}
            if isinstance(v, list | tuple):
                return [clean(x) for x in v]
            if isinstance(v, float) and v == float("inf"):
                return None
            return v

        return {
            "rank": self.rank,
            "dim": self.dim,
            "nullity": self.nullity,
            "parameterization": self.parameterization,
            "lever_arm": self.lever_arm,
            "anchored": self.anchored,
            "motion": self.motion,
            "method": self.method,
            "blocks": [list(b) for b in self.blocks],
            "named_directions": list(self.named_directions),
            "block_unobservable": [list(b) for b in self.block_unobservable],
            "singular_values": self.singular_values.tolist(),
            "nullspace": self.nullspace.tolist(),
            "tangent_blocks": [list(b) for b in self.tangent_blocks],
            "tangent_nullspace": np.asarray(self.tangent_nullspace).tolist(),
            "tol": self.tol,
            "gap": clean(self.gap()),
            "details": clean(self.details),
        }
