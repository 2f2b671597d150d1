"""Rank, singular values and named nullspace of a stacked observability or information matrix."""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any, Literal

import numpy as np

from gpsvwo.errors import ConfigError, NumericalError
from gpsvwo.geometry import FloatArray
from gpsvwo.observability.naming import (
    TangentLayout,
    block_unobservable,
    generic_layout,
    name_nullspace,
)
from gpsvwo.observability.report import ObservabilityReport

__all__ = ["analyze_matrix", "MatrixKind"]

MatrixKind = Literal["auto", "jacobian", "information"]


def _decompose(M: FloatArray, kind: MatrixKind) -> tuple[FloatArray, FloatArray, str]:
    """Singular values (n,) descending and right singular vectors (n, n) as rows."""
    m, n = M.shape
    if kind == "auto":
        sym = m == n and np.allclose(M, M.T, rtol=1e-10, atol=1e-12 * max(1.0, np.abs(M).max()))
        if sym:
            w = np.linalg.eigvalsh(M)
            sym = bool(w.min() >= -1e-9 * max(1.0, abs(w.max())))
        kind = "information" if sym else "jacobian"
    if kind == "information":
        if m != n:
            raise ConfigError(f"an information matrix must be square, got {M.shape}")
        w, V = np.linalg.eigh(0.5 * (M + M.T))
        order = np.argsort(w)[::-1]
        s = np.sqrt(np.clip(w[order], 0.0, None))
        return s, np.asarray(V[:, order].T), "information"
    # Vt must be (n, n): economy size suffices when m >= n (no (m, m) U for tall stacks)
    _, s, Vt = np.linalg.svd(M, full_matrices=m < n)
    s_full = np.zeros(n)
    s_full[: s.size] = s
    return s_full, np.asarray(Vt), "jacobian"


def analyze_matrix(
    M: FloatArray,
    blocks: Sequence[tuple[str, int]],
    tol: float = 1e-9,
    *,
    kind: MatrixKind = "auto",
    layout: TangentLayout | None = None,
    to_tangent: FloatArray | None = None,
    parameterization: str = "unknown",
    lever_arm: bool = False,
    motion: str = "unknown",
    anchored: bool = False,
    method: str = "matrix",
    details: dict[str, Any] | None = None,
) -> ObservabilityReport:
    """Rank, singular values and the named nullspace of an observability/information matrix.

    Args:
        M: (m, n) stacked observability matrix (rows ``H_k Φ(k, 0)`` or gradients of Lie
            derivatives), or (n, n) information matrix ``Σ Oᵀ O``.
        blocks: ``(name, dim)`` of the state blocks in the coordinates of ``M``; dims add to n.
        tol: relative tolerance: singular values ``<= tol · σ_max`` count as zero.
        kind: ``jacobian``, ``information`` or ``auto`` (symmetric PSD square = information).
        layout: tangent layout used to name the nullspace (default: the blocks alone).
        to_tangent: (n_t, n) map from the coordinates of ``M`` to the tangent coordinates of
            ``layout`` (e.g. quaternion -> rotation vector); identity when None.
        parameterization, lever_arm, motion, anchored, method, details: copied to the report.

    Returns:
        The :class:`ObservabilityReport`.

    Raises:
        ConfigError: inconsistent shapes or block sizes.
        NumericalError: a non-finite matrix.
    """
    A = np.asarray(M, dtype=np.float64)
    if A.ndim != 2 or A.shape[1] == 0:
        raise ConfigError(f"expected a 2-D matrix with columns, got shape {A.shape}")
    if not np.all(np.isfinite(A)):
        raise NumericalError("observability matrix has non-finite entries")
    n = A.shape[1]
    if sum(int(d) for _, d in blocks) != n:
        raise ConfigError(f"block dimensions {list(blocks)} add up to "
                          f"{sum(int(d) for _, d in blocks)}, the matrix has {n} columns")
    if not (0.0 < tol < 1.0):
        raise ConfigError(f"tol must be in (0, 1), got {tol}")
    s, Vt, kind_used = _decompose(A, kind)
    smax = float(s[0]) if s.size else 0.0
    rank = 0 if smax == 0.0 else int(np.sum(s > tol * smax))
    N = Vt[rank:]
    lay = layout if layout is not None else generic_layout(blocks)
    if to_tangent is not None:
        T = np.asarray(to_tangent, dtype=np.float64)
        if T.shape != (lay.dim, n):
            raise ConfigError(f"to_tangent must have shape ({lay.dim}, {n}), got {T.shape}")
        N_tan = N @ T.T
    else:
        if lay.dim != n:
            raise ConfigError(f"layout dimension {lay.dim} != matrix columns {n}")
        N_tan = N
    names = name_nullspace(N_tan, lay) if N.shape[0] else []
    blk = block_unobservable(N_tan, lay)
    det = dict(details or {})
    det.setdefault("matrix", f"{kind_used} {A.shape[0]}x{n}")
    return ObservabilityReport(
        rank=rank, dim=n, nullspace=N, named_directions=tuple(names), singular_values=s,
        parameterization=parameterization, lever_arm=lever_arm, motion=motion,
        anchored=anchored, method=method, blocks=tuple((str(a), int(b)) for a, b in blocks),
        block_unobservable=tuple(blk), tol=tol, tangent_nullspace=N_tan,
        tangent_blocks=tuple((b.name, b.dim) for b in lay.blocks), details=det)
