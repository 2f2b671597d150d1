"""The MSCKF state: an ordered index map of error-state blocks, their means, and P.

Error state (paper eqs. 1 and 8, right perturbations as in docs/conventions.md):

* ``pose``: the current pose of O in V, ``(δθ, δp)``: ``R_V_O = R̂ Exp(δθ)``,
  ``p_V_O = p̂ + δp`` (δp in V's axes, additive, as OpenVINS does), 6 dims;
* ``clone:<stamp_ns>``: a past pose, same layout, 6 dims each, in time order;
* ``extrinsic`` (``gps-vwo`` only, after the initialization): the rotation ``R_E_V``,
  1 dim (the active angle of eq. 7, additive: ``α = α̂ + δα``) or 3 dims
  (``R_E_V = R̂ Exp(δθ)``);
* ``gps_bias`` (optional, the fused variants after the initialization): the GPS error
  ``b_E_G`` in E, a first-order Gauss-Markov process, 3 dims, additive (``b = b̂ + δb``);
  its mean is :attr:`MsckfState.gps_bias`, valid at :attr:`MsckfState.gps_bias_stamp_ns`.

``p_E_V`` is NOT a state: Sec. IV of the paper shows it unobservable, so it is held fixed
after the initialization (its initial uncertainty is folded into the positions, see
``docs/msckf.md``). Only :mod:`gpsvwo.backends.msckf.helper` writes ``P``; everything else reads
it through :meth:`MsckfState.cov`. ``fej`` keeps the first (predicted) estimate of the pose
and of each clone for first-estimate Jacobians.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from gpsvwo.backends.base import ExtrinsicParam
from gpsvwo.backends.common.blocks import Block
from gpsvwo.geometry import rot_from_ypr, rot_x, rot_y, so3_exp, ypr_from_rot

F64 = NDArray[np.float64]

__all__ = [
    "Block",
    "ExtrinsicState",
    "GPS_BIAS",
    "MsckfState",
    "POSE",
    "EXTRINSIC",
    "clone_name",
    "ypr_rates_to_body",
]

POSE = "pose"
EXTRINSIC = "extrinsic"
GPS_BIAS = "gps_bias"


def clone_name(stamp_ns: int) -> str:
    """Block name of the clone taken at ``stamp_ns``."""
    return f"clone:{int(stamp_ns)}"


def ypr_rates_to_body(pitch: float, roll: float) -> F64:
    """(3, 3) ``A`` with ``R(ypr + δ) ≈ R(ypr) Exp(A δ)`` for ``R = Rz Ry Rx`` (eq. 7).

    Columns: ``(Ry Rx)ᵀ e_z`` (yaw), ``Rxᵀ e_y`` (pitch), ``e_x`` (roll). It does not depend
    on the yaw. ``A⁻¹`` maps a right perturbation onto yaw-pitch-roll increments.
    """
    Rx = rot_x(roll)
    RyRx = rot_y(pitch) @ Rx
    return np.column_stack((RyRx.T[:, 2], Rx.T[:, 1], np.array([1.0, 0.0, 0.0])))


class ExtrinsicState:
    """The V→E extrinsic: ``R_E_V = Rz(yaw) Ry(pitch) Rx(roll)`` (eq. 7) and ``p_E_V``.

    Attributes:
        param: which part is (or would be) estimated.
        p_E_V: (3,) V's origin in E, m (fixed after the initialization).
        estimated: whether the rotation is a filter state (``gps-vwo``).
    """

    _ACTIVE = {ExtrinsicParam.YAW: 0, ExtrinsicParam.PITCH: 1, ExtrinsicParam.ROLL: 2}

    def __init__(self, R_E_V: F64, p_E_V: F64, param: ExtrinsicParam, estimated: bool) -> None:
        self.param = param
        self.estimated = estimated
        self.p_E_V = np.asarray(p_E_V, dtype=np.float64).copy()
        self._ypr = np.array(ypr_from_rot(R_E_V))
        self._R = np.asarray(R_E_V, dtype=np.float64).copy()
        if param is not ExtrinsicParam.FULL:
            self._R = rot_from_ypr(*self._ypr)

    @classmethod
    def from_ypr(
        cls, ypr: F64, p_E_V: F64, param: ExtrinsicParam, estimated: bool
    ) -> ExtrinsicState:
        """Build from ``(yaw, pitch, roll)`` (3,) rad, kept as given (no canonicalization)."""
        ext = cls(rot_from_ypr(*ypr), p_E_V, param, estimated)
        ext._ypr = np.asarray(ypr, dtype=np.float64).copy()
        ext._R = rot_from_ypr(*ext._ypr)
        return ext

    def copy(self) -> ExtrinsicState:
        """An independent copy."""
        ext = ExtrinsicState.__new__(ExtrinsicState)
        ext.param, ext.estimated = self.param, self.estimated
        ext.p_E_V, ext._ypr, ext._R = self.p_E_V.copy(), self._ypr.copy(), self._R.copy()
        return ext

    @property
    def R_E_V(self) -> F64:
        """(3, 3) rotation of V into E."""
        return self._R

    @property
    def ypr(self) -> F64:
        """(3,) ``(yaw, pitch, roll)`` of ``R_E_V``, rad."""
        return self._ypr.copy()

    @property
    def dim(self) -> int:
        """Error-state dimension when estimated (1 or 3)."""
        return 3 if self.param is ExtrinsicParam.FULL else 1

    @property
    def active_index(self) -> int | None:
        """Index (0 yaw, 1 pitch, 2 roll) of the active angle of a 1-DoF extrinsic."""
        return self._ACTIVE.get(self.param)

    def axes(self) -> F64:
        """(3, dim) ``A`` with ``R_E_V(x ⊞ δ) ≈ R_E_V Exp(A δ)``.

        1-DoF: one column of :func:`ypr_rates_to_body` (exact, since e.g.
        ``Ry(β + δ) = Ry(β) Exp(e_y δ)``); 3-DoF: the identity.
        """
        if self.param is ExtrinsicParam.FULL:
            return np.eye(3)
        i = self.active_index
        assert i is not None
        return ypr_rates_to_body(float(self._ypr[1]), float(self._ypr[2]))[:, i : i + 1]

    def retract(self, delta: F64) -> None:
        """Apply an error-state correction ``δ`` ((1,) or (3,))."""
        if self.param is ExtrinsicParam.FULL:
            self._R = self._R @ so3_exp(delta)
            self._ypr = np.array(ypr_from_rot(self._R))
            return
        i = self.active_index
        assert i is not None
        a = float(self._ypr[i] + delta[0])
        # yaw and roll wrap to (-π, π]; pitch stays as estimated (no re-canonicalization,
        # which would flip the other two angles by π and the sign of the error state)
        self._ypr[i] = (a + np.pi) % (2.0 * np.pi) - np.pi if i != 1 else a
        self._R = rot_from_ypr(*self._ypr)

    def ypr_jacobian(self) -> F64:
        """(3, dim) ``∂(yaw, pitch, roll)/∂δ`` of the error state (for reporting sigmas)."""
        if self.param is ExtrinsicParam.FULL:
            A = ypr_rates_to_body(float(self._ypr[1]), float(self._ypr[2]))
            return np.asarray(np.linalg.solve(A, np.eye(3)), dtype=np.float64)
        J = np.zeros((3, 1))
        i = self.active_index
        assert i is not None
        J[i, 0] = 1.0
        return J


class MsckfState:
    """Means of the filter and its covariance behind an ordered index map.

    Attributes:
        stamp_ns: stamp of the current pose, ns.
        R_V_O: (3, 3) current attitude of O in V.
        p_V_O: (3,) current position of O in V, m.
        clones: stamp -> ``(R_V_O, p_V_O)`` of each clone, oldest first.
        extrinsic: the V→E extrinsic once initialized, else None.
        gps_bias: (3,) mean of the GPS bias ``b_E_G`` in E, m (zero while not a state).
        gps_bias_stamp_ns: stamp the bias mean and covariance refer to, ns (None: no bias).
    """

    def __init__(self, stamp_ns: int, R_V_O: F64, p_V_O: F64, P_pose: F64) -> None:
        self.stamp_ns = int(stamp_ns)
        self.R_V_O = np.asarray(R_V_O, dtype=np.float64).copy()
        self.p_V_O = np.asarray(p_V_O, dtype=np.float64).copy()
        self.clones: dict[int, tuple[F64, F64]] = {}
        # first estimates (FEJ): the predicted pose at propagation, kept by its clones
        self.fej: dict[str, tuple[F64, F64]] = {POSE: (self.R_V_O.copy(), self.p_V_O.copy())}
        self.extrinsic: ExtrinsicState | None = None
        self.gps_bias: F64 = np.zeros(3)
        self.gps_bias_stamp_ns: int | None = None
        self._blocks: list[Block] = [Block(POSE, 6, 0)]
        self._index: dict[str, Block] = {POSE: self._blocks[0]}
        self._P = np.asarray(P_pose, dtype=np.float64).copy()
        assert self._P.shape == (6, 6)

    # ------------------------------------------------------------------ index map
    @property
    def dim(self) -> int:
        """Total error-state dimension."""
        return int(self._P.shape[0])

    @property
    def blocks(self) -> tuple[Block, ...]:
        """The index map, in covariance order."""
        return tuple(self._blocks)

    def block(self, name: str) -> Block:
        """The block called ``name`` (KeyError when absent)."""
        return self._index[name]

    def has(self, name: str) -> bool:
        """Whether a block called ``name`` exists."""
        return name in self._index

    def indices(self, names: list[str] | tuple[str, ...]) -> NDArray[np.intp]:
        """Concatenated covariance indices of the named blocks, in the given order."""
        return np.concatenate(
            [
                np.arange(self._index[n].offset, self._index[n].offset + self._index[n].dim)
                for n in names
            ]
        ).astype(np.intp)

    def _rebuild(self, blocks: list[tuple[str, int]]) -> None:
        off = 0
        self._blocks = []
        for name, dim in blocks:
            self._blocks.append(Block(name, dim, off))
            off += dim
        self._index = {b.name: b for b in self._blocks}

    # Only gpsvwo.backends.msckf.helper calls the two methods below.
    def _set_layout(self, blocks: list[tuple[str, int]], P: F64) -> None:
        self._rebuild(blocks)
        assert P.shape == (self._blocks[-1].offset + self._blocks[-1].dim,) * 2
        self._P = P

    def _set_P(self, P: F64) -> None:
        assert P.shape == self._P.shape
        self._P = P

    # ------------------------------------------------------------------ reading P
    def cov(self, names: list[str] | tuple[str, ...] | None = None) -> F64:
        """A copy of the covariance of the named blocks (all blocks when None)."""
        if names is None:
            return self._P.copy()
        idx = self.indices(names)
        return np.asarray(self._P[np.ix_(idx, idx)], dtype=np.float64)

    @property
    def P(self) -> F64:
        """A read-only view of the full covariance (write it through the helper only)."""
        v = self._P.view()
        v.flags.writeable = False
        return v

    # ------------------------------------------------------------------ means
    def clone_pose(self, stamp_ns: int) -> tuple[F64, F64]:
        """``(R_V_O, p_V_O)`` of the clone at ``stamp_ns``."""
        return self.clones[int(stamp_ns)]

    def apply_correction(self, dx: F64) -> None:
        """Retract every block by its part of the error-state correction ``dx`` (n,)."""
        for b in self._blocks:
            d = dx[b.slice]
            if b.name == POSE:
                self.R_V_O = self.R_V_O @ so3_exp(d[:3])
                self.p_V_O = self.p_V_O + d[3:]
            elif b.name.startswith("clone:"):
                s = int(b.name[6:])
                R, p = self.clones[s]
                self.clones[s] = (R @ so3_exp(d[:3]), p + d[3:])
            elif b.name == EXTRINSIC:
                assert self.extrinsic is not None
                self.extrinsic.retract(d)
            elif b.name == GPS_BIAS:
                self.gps_bias = self.gps_bias + d
            # temporary blocks (e.g. the alignment translation) have no mean to update
