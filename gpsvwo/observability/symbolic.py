"""Symbolic observability analysis of GPS-VWO by Lie derivatives (paper Sec. IV, eqs. 14-32).

The system of eqs. 14-19 is built with sympy (an optional extra: ``pip install
'gpsvwo[analysis]'``):

- state (eq. 14) ``x = (q_V_O (4), p_V_O (3), p_f (3), θ_E_V (D), p_E_V (3))``, with
  ``q_V_O`` a Hamilton quaternion ``(w, x, y, z)`` of ``R_V_O``;
- the extrinsic rotation ``R_E_V = Rz(yaw) Ry(pitch) Rx(roll)`` (eq. 7). 1-DoF: the active
  angle is the state (D = 1), the two others are known constants. 3-DoF: the three Euler
  angles are the state (D = 3, as the paper's ``θ_E_V``; a chart of SO(3) that is smooth
  away from pitch = ±90°, so it gives the same rank as any other local parameterization and
  needs no extra unit-norm constraint);
- input vector fields (eq. 15): ``q̇ = ½ Ξ(q) ω`` (``Ξ(q) ω = q ⊗ (0, ω)``),
  ``ṗ_V_O = R_V_O v``; the drift f0 is zero. Planar: one ω-field (ω_z) and one v-field
  (v_x); full twist: three of each;
- measurements: h1 camera (eq. 17), h2 quaternion norm (eq. 18), h3 GPS (eq. 19, or eq. 6
  with the lever arm ``p_O_G``); with ``anchored`` also ``h0 = (q_V_O, p_V_O)``, the known
  first pose.

The camera is ``h1 = R_C_O g + p_C_O`` with ``g = R_V_Oᵀ (p_f - p_V_O)``: every Lie derivative
of h1 is ``R_C_O`` times that of g (the constants are known), so g is differentiated
symbolically and the numeric ``R_C_O`` applied to the gradients; the rank is the same.

Lie derivatives of h1 and h3 along every input field are taken order by order (all mixed
products), their gradients lambdified once per case (cached) and evaluated at a random state;
the iteration stops when the rank stops growing (at least order 2). Lie derivatives of h2 and
h0 add nothing: ``L_f h2 = 2 qᵀ ½ Ξ(q) ω = 0`` and those of h0 are functions of the pose.

Motions: ``general`` uses every input field separately (Hermann-Krener: observability under
some input); ``straight`` uses the single field ``v f_v`` (ω = 0, constant v); ``still``
only the zeroth order.
"""

from __future__ import annotations

import functools
from collections.abc import Callable
from dataclasses import replace
from typing import Any

import numpy as np

from gpsvwo.errors import GpsvwoError
from gpsvwo.geometry import FloatArray, d_rot_from_ypr, quat_from_rot, vee
from gpsvwo.observability.core import analyze_matrix
from gpsvwo.observability.empirical import tangent_layout
from gpsvwo.observability.model import (
    Case,
    Motion,
    Parameterization,
    StateKind,
    SystemParams,
    SystemState,
    Twist,
    body_twist,
    evaluation_state,
    random_params,
)
from gpsvwo.observability.naming import TangentLayout
from gpsvwo.observability.report import ObservabilityReport

__all__ = ["MissingDependencyError", "symbolic_analysis", "symbolic_blocks", "require_sympy"]


class MissingDependencyError(GpsvwoError):
    """An optional dependency (sympy for the symbolic analysis) is not installed."""


def require_sympy() -> Any:
    """Import sympy or raise :class:`MissingDependencyError` saying how to install it."""
    try:
        import sympy
    except ImportError:
        raise MissingDependencyError(
            "the symbolic observability analysis needs sympy, which is not installed: "
            "pip install 'gpsvwo[analysis]' (or use the numeric method)") from None
    return sympy


def symbolic_blocks(case: Case) -> list[tuple[str, int]]:
    """``(name, dim)`` of the state blocks of eq. 14 for ``case`` (paper coordinates)."""
    par = case.parameterization
    blocks = [("q_V_O", 4), ("p_V_O", 3), ("p_f", 3)]
    blocks.append(("ypr_E_V", 3) if par is Parameterization.THREE_DOF
                  else (f"{par.value}_E_V", 1))
    if case.estimate_translation:
        blocks.append(("p_E_V", 3))
    return blocks


# --------------------------------------------------------------------------- the system
class _System:
    """Symbols, vector fields and measurement functions of one case, with lazy Lie orders."""

    def __init__(self, case: Case) -> None:
        sp = require_sympy()
        self.sp = sp
        self.case = case
        par = case.parameterization
        qw, qx, qy, qz = sp.symbols("qw qx qy qz", real=True)
        p = sp.Matrix(sp.symbols("px py pz", real=True))
        f = sp.Matrix(sp.symbols("fx fy fz", real=True))
        e = sp.Matrix(sp.symbols("ex ey ez", real=True))
        yaw, pitch, roll = sp.symbols("yaw pitch roll", real=True)
        lever = sp.Matrix(sp.symbols("gx gy gz", real=True))
        vel = sp.Matrix(sp.symbols("vx vy vz", real=True))
        q = sp.Matrix([qw, qx, qy, qz])
        v3 = sp.Matrix([qx, qy, qz])

        def sk(a: Any) -> Any:
            return sp.Matrix([[0, -a[2], a[1]], [a[2], 0, -a[0]], [-a[1], a[0], 0]])

        # homogeneous quadratic form: a rotation for unit q (eq. 18 keeps |q| = 1)
        R_V_O = (qw**2 - (v3.T * v3)[0]) * sp.eye(3) + 2 * v3 * v3.T + 2 * qw * sk(v3)
        Xi = sp.Matrix.vstack(-v3.T, qw * sp.eye(3) + sk(v3))  # q ⊗ (0, ω) = Ξ(q) ω

        def Rz(a: Any) -> Any:
            return sp.Matrix([[sp.cos(a), -sp.sin(a), 0], [sp.sin(a), sp.cos(a), 0], [0, 0, 1]])

        def Ry(a: Any) -> Any:
            return sp.Matrix([[sp.cos(a), 0, sp.sin(a)], [0, 1, 0], [-sp.sin(a), 0, sp.cos(a)]])

        def Rx(a: Any) -> Any:
            return sp.Matrix([[1, 0, 0], [0, sp.cos(a), -sp.sin(a)], [0, sp.sin(a), sp.cos(a)]])

        R_E_V = Rz(yaw) * Ry(pitch) * Rx(roll)
        angles = [yaw, pitch, roll]
        if par is Parameterization.THREE_DOF:
            ext_state = angles
            fixed_angles: list[Any] = []
        else:
            ext_state = [angles[par.angle_index]]
            fixed_angles = [a for i, a in enumerate(angles) if i != par.angle_index]
        x: list[Any] = [qw, qx, qy, qz, *p, *f, *ext_state]
        params: list[Any] = list(fixed_angles)
        if case.estimate_translation:
            x += list(e)
        else:
            params += list(e)
        if case.lever_arm:
            params += list(lever)
            p_V_G = p + R_V_O * lever
        else:
            p_V_G = p
        self.x = x
        self.n = len(x)

        # input vector fields (eq. 15)
        zero = sp.zeros(self.n, 1)

        def field(dq: Any, dp: Any) -> Any:
            col = zero.copy()
            col[0:4, 0] = dq
            col[4:7, 0] = dp
            return col

        axes = [2] if case.twist is Twist.PLANAR else [0, 1, 2]
        vaxes = [0] if case.twist is Twist.PLANAR else [0, 1, 2]
        f_w = [field(Xi[:, i] / 2, sp.zeros(3, 1)) for i in axes]
        f_v = [field(sp.zeros(4, 1), R_V_O[:, i]) for i in vaxes]
        if case.motion is Motion.GENERAL:
            self.fields = f_w + f_v
        elif case.motion is Motion.STRAIGHT:
            self.fields = [sum((vel[i] * fv for i, fv in zip(vaxes, f_v, strict=True)), zero)]
            params += [vel[i] for i in vaxes]
        else:
            self.fields = []
        self.params = params

        g = R_V_O.T * (f - p)  # camera without its known constants (h1 = R_C_O g + p_C_O)
        h2 = sp.Matrix([(q.T * q)[0] - 1])
        h3 = e + R_E_V * p_V_G
        zeroth: list[tuple[str, Any]] = [("g", g), ("h2", h2), ("h3", h3)]
        if case.anchored:
            zeroth.append(("h0", sp.Matrix([*q, *p])))
        self._X = sp.Matrix(x)
        # frontier: functions whose Lie derivatives continue (h1 via g, and h3)
        self._frontier: list[tuple[str, Any]] = [("g", g), ("h3", h3)]
        self._zeroth = zeroth
        self._orders: list[tuple[list[str], Callable[..., Any]]] = []

    def _lambdify(self, named: list[tuple[str, Any]]) -> tuple[list[str], Callable[..., Any]]:
        sp = self.sp
        kinds = [k for k, m in named for _ in range(m.shape[0])]
        M = sp.Matrix.vstack(*[m for _, m in named])
        fn = sp.lambdify([self.x, self.params], M, modules="numpy")
        return kinds, fn

    def order(self, k: int) -> tuple[list[str], Callable[..., Any]]:
        """Row kinds and the lambdified gradient block of the Lie derivatives of order k."""
        while len(self._orders) <= k:
            j = len(self._orders)
            if j == 0:
                grads = [(name, fn.jacobian(self._X)) for name, fn in self._zeroth]
                self._frontier_jac = [(name, fn.jacobian(self._X)) for name, fn in self._frontier]
            else:
                children = [(name, J * fld) for name, J in self._frontier_jac
                            for fld in self.fields]
                self._frontier_jac = [(name, c.jacobian(self._X)) for name, c in children]
                grads = self._frontier_jac
            self._orders.append(self._lambdify(grads) if grads else ([], lambda *a: None))
        return self._orders[k]


@functools.lru_cache(maxsize=64)
def _system(case: Case) -> _System:
    return _System(case)


# --------------------------------------------------------------------------- evaluation
def _point(case: Case, state: SystemState, params: SystemParams) -> tuple[list[float],
                                                                            list[float]]:
    par = case.parameterization
    q = quat_from_rot(state.R_V_O)
    ypr = [float(a) for a in state.ypr_E_V]
    if par is Parameterization.THREE_DOF:
        ext, fixed = ypr, []
    else:
        ext = [ypr[par.angle_index]]
        fixed = [a for i, a in enumerate(ypr) if i != par.angle_index]
    x = [*q, *state.p_V_O, *state.p_V_f[0], *ext]
    prm = list(fixed)
    if case.estimate_translation:
        x += list(state.p_E_V)
    else:
        prm += list(state.p_E_V)
    if case.lever_arm:
        prm += list(params.p_O_G)
    if case.motion is Motion.STRAIGHT:
        _, v = body_twist(case, 0.0)
        prm += [float(v[0])] if case.twist is Twist.PLANAR else [float(a) for a in v]
    return [float(a) for a in x], [float(a) for a in prm]


def _to_tangent(case: Case, state: SystemState) -> FloatArray:
    """(n_t, n) map from eq. 14 coordinates to the tangent coordinates of the layout."""
    blocks = symbolic_blocks(case)
    n = sum(d for _, d in blocks)
    n_t = n - 1
    T = np.zeros((n_t, n))
    w, x, y, z = quat_from_rot(state.R_V_O)
    Xi = np.array([[-x, -y, -z], [w, -z, y], [z, w, -x], [-y, x, w]])
    T[0:3, 0:4] = 2.0 * Xi.T  # δθ = 2 Im(q* ⊗ δq) for the right perturbation
    T[3:9, 4:10] = np.eye(6)
    j, jt = 10, 9
    if case.parameterization is Parameterization.THREE_DOF:
        R = state.R_E_V
        dR = d_rot_from_ypr(*(float(a) for a in state.ypr_E_V))
        T[jt:jt + 3, j:j + 3] = np.column_stack([vee(R.T @ d) for d in dR])
        j, jt = j + 3, jt + 3
    else:
        T[jt, j] = 1.0
        j, jt = j + 1, jt + 1
    if case.estimate_translation:
        T[jt:jt + 3, j:j + 3] = np.eye(3)
    return T


def symbolic_analysis(
    case: Case,
    *,
    seed: int = 0,
    state: SystemState | None = None,
    params: SystemParams | None = None,
    tol: float = 1e-9,
    min_order: int = 2,
    max_order: int = 4,
    state_kind: StateKind | str = StateKind.GENERIC,
) -> ObservabilityReport:
    """Lie-derivative observability analysis of eqs. 14-19 for one case.

    Args:
        case: parameterization, lever arm, anchoring, motion, twist, p_E_V estimated or not.
        seed: seeds the random evaluation state and constants when they are not given.
        state: evaluation state (only its first feature is used).
        params: constants ``R_C_O``, ``p_C_O``, ``p_O_G``.
        tol: relative singular-value tolerance.
        min_order: always compute Lie derivatives up to this order (>= 1).
        max_order: never beyond this order.
        state_kind: ``generic`` (random 3-D state, the generic rank), ``vehicle`` or
            ``start`` (see :class:`~gpsvwo.observability.model.StateKind`); ignored when
            ``state`` is given.

    Returns:
        The report (method ``symbolic``): rank and dimension in eq. 14 coordinates, the
        nullspace named in tangent coordinates; ``details`` gives the rank per Lie order.

    Raises:
        MissingDependencyError: sympy is not installed.
    """
    rng = np.random.default_rng(seed)
    if params is None:
        params = random_params(rng, case.lever_arm)
    given = state is not None
    if state is None:
        state = evaluation_state(state_kind, rng, params, 1)
    state = replace(state, p_V_f=np.asarray(state.p_V_f)[:1])
    sysm = _system(case)
    xv, pv = _point(case, state, params)
    rows: list[FloatArray] = []
    ranks: list[int] = []
    n = sysm.n
    last_order = 0
    for k in range(max_order + 1):
        if k > 0 and not sysm.fields:
            break
        kinds, fn = sysm.order(k)
        if not kinds:
            break
        G = np.asarray(fn(xv, pv), dtype=np.float64).reshape(len(kinds), n)
        # apply the known camera rotation to the rows of g (h1 = R_C_O g + p_C_O)
        idx = [i for i, kd in enumerate(kinds) if kd == "g"]
        for s in range(0, len(idx), 3):
            sl = idx[s:s + 3]
            G[sl] = params.R_C_O @ G[sl]
        rows.append(G)
        O = np.vstack(rows)
        sv = np.linalg.svd(O, compute_uv=False)
        ranks.append(int(np.sum(sv > tol * sv[0])))
        last_order = k
        if ranks[-1] == n:
            break
        if k >= min_order and len(ranks) >= 2 and ranks[-1] == ranks[-2]:
            break
    O = np.vstack(rows)
    layout: TangentLayout = replace(tangent_layout(case, state, params), p_O_C=None)
    if case.motion is Motion.STRAIGHT:
        _, v = body_twist(case, 0.0)
        d = state.R_E_V @ state.R_V_O @ v
        layout = replace(layout, motion_direction_E=d / np.linalg.norm(d))
    details = {"lie_orders": f"0..{last_order}, rank per order {ranks}",
               "observability_matrix_rows": int(O.shape[0]), "case": case.label(),
               "state": "given" if given else str(state_kind)}
    return analyze_matrix(O, symbolic_blocks(case), tol, kind="jacobian", layout=layout,
                          to_tangent=_to_tangent(case, state),
                          parameterization=case.parameterization.value,
                          lever_arm=case.lever_arm, motion=case.motion.value,
                          anchored=case.anchored, method="symbolic", details=details)
