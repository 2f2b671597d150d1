"""Observability analysis of GPS-VWO state designs: symbolic (Lie derivatives) and numeric.

sympy is needed only by :func:`symbolic_analysis` (``pip install 'gpsvwo[analysis]'``); it is
imported when that function first runs. See docs/observability.md for the results.
"""

from __future__ import annotations

from gpsvwo.observability.core import analyze_matrix
from gpsvwo.observability.empirical import (
    LinearizedWindow,
    ObservabilityAccumulator,
    analyze_information,
    appendix_riccati,
    numeric_analysis,
    simulate_linearized,
    tangent_layout,
)
from gpsvwo.observability.model import (
    Case,
    Motion,
    Parameterization,
    SystemParams,
    SystemState,
    Twist,
    random_params,
    random_state,
)
from gpsvwo.observability.naming import Block, BlockKind, TangentLayout
from gpsvwo.observability.report import ObservabilityReport
from gpsvwo.observability.symbolic import MissingDependencyError, symbolic_analysis

__all__ = [
    "Block",
    "BlockKind",
    "Case",
    "LinearizedWindow",
    "MissingDependencyError",
    "Motion",
    "ObservabilityAccumulator",
    "ObservabilityReport",
    "Parameterization",
    "SystemParams",
    "SystemState",
    "TangentLayout",
    "Twist",
    "analyze_information",
    "analyze_matrix",
    "appendix_riccati",
    "numeric_analysis",
    "random_params",
    "random_state",
    "simulate_linearized",
    "symbolic_analysis",
    "tangent_layout",
]
