"""Name the nullspace of an observability matrix by interpretable generators (gauge motions).

The nullspace of an observability (or information) matrix is a subspace of the error-state
tangent space. Its raw basis vectors mix every block; this module explains it with a fixed list
of *generator families*, each the infinitesimal form of a motion of the whole state that leaves
the measurements unchanged in some case:

1. **translation of V**: every V-frame position (poses, features) moves by ``t``,
   ``p_E_V`` by ``-R_E_V t`` (the GPS sees no change);
2. **rotation of V about its origin**, absorbed by the extrinsic rotation: every V-frame
   quantity rotates by ``Exp(ε a)`` and ``R_E_V`` by ``Exp(-ε a)`` on the right. A 3-DoF
   extrinsic absorbs every axis; a 1-DoF one only its active axis ``a = R_E_Vᵀ b`` (``b`` the
   E-axis of the active angle, :func:`~gpsvwo.observability.model.active_axis_E`);
3. **rigid rotation of the vehicle and the features about the GPS antenna** (extrinsic fixed);
4. **rotation of E_V about the antenna**: ``R_E_V`` rotates in E about an axis through the
   antenna, ``p_E_V`` compensates so that the antenna stays put;
5. **depth of a feature** along the camera ray (pinhole measurements while standing still);
6. any single block alone (e.g. ``p_E_V (3)`` when nothing else moves).

Families are tried in that order; for each the intersection of its span with the nullspace,
minus what earlier families already explain, is reported with its dimension and, for rotations,
its axis. Anything left is reported as an unnamed joint direction with the share of each block.

Tangent coordinates follow docs/conventions.md: rotations are right perturbations
``R = R̂ Exp(δθ)``; a 1-DoF extrinsic is its angle; positions are plain vectors.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from enum import StrEnum

import numpy as np

from gpsvwo.errors import ConfigError
from gpsvwo.geometry import FloatArray, skew
from gpsvwo.observability.model import Parameterization, active_axis_E

__all__ = ["BlockKind", "Block", "TangentLayout", "name_nullspace", "block_unobservable",
           "generic_layout", "orthonormal_basis"]

#: Relative tolerance for "this generator lies in the nullspace".
MEMBERSHIP_TOL = 1e-6


class BlockKind(StrEnum):
    """The meaning of a state block in tangent coordinates."""

    ROTATION = "rotation"  #: right perturbation δθ of a pose orientation R_V_X (3)
    POSITION = "position"  #: a pose position p_V_X (3)
    POINT = "point"  #: a landmark p_V_f (3)
    EXT_ANGLE = "ext_angle"  #: the active angle of a 1-DoF R_E_V (1)
    EXT_ROTATION = "ext_rotation"  #: right perturbation of R_E_V (3)
    EXT_TRANSLATION = "ext_translation"  #: p_E_V (3)
    OTHER = "other"  #: anything else (named only as a block)


@dataclass(frozen=True)
class Block:
    """One block of the tangent state.

    Attributes:
        name: display name, e.g. ``"theta_V_O"``.
        kind: what it is.
        dim: its tangent dimension.
        value: linearization value: (3, 3) ``R_V_X`` for ROTATION, (3,) for POSITION/POINT.
        pose: index of the pose a ROTATION/POSITION block belongs to (clones: 0, 1, ...).
    """

    name: str
    kind: BlockKind
    dim: int
    value: FloatArray | None = None
    pose: int | None = None


@dataclass(frozen=True)
class TangentLayout:
    """The tangent state with the values the generators need.

    Attributes:
        blocks: the blocks in state order.
        parameterization: the extrinsic rotation parameterization (None: not in the state).
        R_E_V: (3, 3) extrinsic rotation (None: unknown; axes are then given in V).
        ypr_E_V: (3,) its yaw, pitch, roll (for the active axis of a 1-DoF extrinsic).
        p_O_G: (3,) antenna lever arm in O.
        p_O_C: (3,) camera origin in O (None: no feature-depth generators).
        reference_pose: the pose whose antenna is the centre of the rotations of families 3-4
            and whose camera defines the rays of family 5.
        motion_direction_E: (3,) direction of a straight-line motion in E, for naming an axis.
    """

    blocks: tuple[Block, ...]
    parameterization: Parameterization | None = None
    R_E_V: FloatArray | None = None
    ypr_E_V: FloatArray | None = None
    p_O_G: FloatArray = field(default_factory=lambda: np.zeros(3))
    p_O_C: FloatArray | None = None
    reference_pose: int = 0
    motion_direction_E: FloatArray | None = None

    @property
    def dim(self) -> int:
        """Tangent dimension."""
        return sum(b.dim for b in self.blocks)

    def offsets(self) -> list[int]:
        """Start index of each block."""
        out, k = [], 0
        for b in self.blocks:
            out.append(k)
            k += b.dim
        return out


def generic_layout(block_names: Sequence[tuple[str, int]]) -> TangentLayout:
    """A layout that knows only block names and sizes (no generators beyond single blocks)."""
    blocks = []
    for name, dim in block_names:
        if int(dim) <= 0:
            raise ConfigError(f"block {name!r}: dimension must be positive, got {dim}")
        blocks.append(Block(str(name), BlockKind.OTHER, int(dim)))
    return TangentLayout(blocks=tuple(blocks))


def orthonormal_basis(A: FloatArray, tol: float = 1e-10) -> FloatArray:
    """Orthonormal basis (n, r) of the column span of ``A`` (n, m), via SVD."""
    if A.size == 0:
        return np.zeros((A.shape[0], 0))
    U, s, _ = np.linalg.svd(A, full_matrices=False)
    if s.size == 0 or s[0] == 0.0:
        return np.zeros((A.shape[0], 0))
    r = int(np.sum(s > tol * s[0]))
    return np.asarray(U[:, :r])


# --------------------------------------------------------------------------- text helpers
def _fmt_vec(v: FloatArray) -> str:
    v = np.where(np.abs(v) < 5e-4, 0.0, v)
    return "(" + ", ".join(f"{x:+.3f}" for x in v) + ")"


def _axis_text(b_E: FloatArray, layout: TangentLayout, frame: str = "E") -> str:
    b = b_E / np.linalg.norm(b_E)
    if b[int(np.argmax(np.abs(b)))] < 0:
        b = -b
    tags = []
    if frame == "E" and abs(b[2]) > 0.999:
        tags.append("E-up")
    md = layout.motion_direction_E
    if frame == "E" and md is not None and abs(float(b @ md) / np.linalg.norm(md)) > 0.999:
        tags.append("the direction of motion")
    tag = f" = {' = '.join(tags)}" if tags else ""
    return f"axis {_fmt_vec(b)} in {frame}{tag}"


def _axes_text(B_E: FloatArray, layout: TangentLayout, frame: str = "E") -> str:
    """Describe the span of the columns of ``B_E`` (3, r) of rotation axes."""
    r = B_E.shape[1]
    if r == 1:
        return _axis_text(B_E[:, 0], layout, frame)
    if r == 2:
        normal = np.cross(B_E[:, 0], B_E[:, 1])
        return f"axes in the plane normal to {_axis_text(normal, layout, frame)}"
    return "about every axis"


# --------------------------------------------------------------------------- families
@dataclass(frozen=True)
class _Family:
    basis: FloatArray  # (n, m)
    describe: Callable[[FloatArray], str]  # coefficients (m, r) -> text


def _poses(layout: TangentLayout) -> dict[int, dict[str, tuple[int, FloatArray]]]:
    out: dict[int, dict[str, tuple[int, FloatArray]]] = {}
    for off, b in zip(layout.offsets(), layout.blocks, strict=True):
        if b.kind in (BlockKind.ROTATION, BlockKind.POSITION) and b.value is not None:
            out.setdefault(b.pose or 0, {})[b.kind.value] = (off, np.asarray(b.value))
    return out


def _antenna_V(layout: TangentLayout) -> FloatArray | None:
    pose = _poses(layout).get(layout.reference_pose, {})
    if "position" not in pose:
        return None
    p = pose["position"][1]
    if "rotation" in pose:
        return np.asarray(p + pose["rotation"][1] @ layout.p_O_G)
    return p


def _find(layout: TangentLayout, kind: BlockKind) -> list[tuple[int, Block]]:
    return [(o, b) for o, b in zip(layout.offsets(), layout.blocks, strict=True) if b.kind is kind]


def _rigid_rotation_V(layout: TangentLayout, a_V: FloatArray, centre_V: FloatArray
                      ) -> FloatArray:
    """Tangent vector of rotating every V-frame quantity by Exp(ε a_V) about centre_V."""
    v = np.zeros(layout.dim)
    A = skew(a_V)
    for off, b in zip(layout.offsets(), layout.blocks, strict=True):
        if b.value is None:
            continue
        if b.kind is BlockKind.ROTATION:
            v[off:off + 3] = np.asarray(b.value).T @ a_V
        elif b.kind in (BlockKind.POSITION, BlockKind.POINT):
            v[off:off + 3] = A @ (np.asarray(b.value) - centre_V)
    return v


@dataclass(frozen=True)
class _Facts:
    """What the families of a layout depend on, found once."""

    layout: TangentLayout
    ext_t: list[tuple[int, Block]]   # extrinsic translation blocks (offset, block)
    ext_r: list[tuple[int, Block]]   # extrinsic 3-D rotation blocks
    ext_a: list[tuple[int, Block]]   # extrinsic single-angle blocks
    has_v_quantities: bool           # a V-frame position, point or rotation with a value
    to_E: FloatArray                 # R_E_V, or I when unknown
    frame: str                       # "E", or "V" when R_E_V is unknown
    centre: FloatArray | None        # the GPS antenna in V at the reference pose

    @staticmethod
    def of(layout: TangentLayout) -> _Facts:
        R_E_V = layout.R_E_V
        return _Facts(
            layout, _find(layout, BlockKind.EXT_TRANSLATION),
            _find(layout, BlockKind.EXT_ROTATION), _find(layout, BlockKind.EXT_ANGLE),
            any(b.kind in (BlockKind.POSITION, BlockKind.POINT, BlockKind.ROTATION)
                and b.value is not None for b in layout.blocks),
            R_E_V if R_E_V is not None else np.eye(3), "E" if R_E_V is not None else "V",
            _antenna_V(layout))


def _families(layout: TangentLayout) -> list[_Family]:
    """The candidate unobservable families of ``layout``, in the order they are named."""
    f = _Facts.of(layout)
    return [*_translation_of_V(f), *_rotation_of_V(f), *_rotation_about_antenna(f),
            *_rotation_of_E_V(f), *_feature_depths(f), *_single_blocks(f)]


def _translation_of_V(f: _Facts) -> list[_Family]:
    """1. Translation of V."""
    layout = f.layout
    if not f.has_v_quantities:
        return []
    B = np.zeros((layout.dim, 3))
    for i in range(3):
        t = np.eye(3)[i]
        for off, b in zip(layout.offsets(), layout.blocks, strict=True):
            if b.kind in (BlockKind.POSITION, BlockKind.POINT):
                B[off:off + 3, i] = t
        for off, _ in f.ext_t:
            B[off:off + 3, i] = -f.to_E @ t
    comp = ", p_E_V by -R_E_V·t" if f.ext_t else ""

    def d_trans(C: FloatArray) -> str:
        r = C.shape[1]
        what = "" if r == 3 else f", t along {_axes_text(f.to_E @ C, layout, f.frame)}"
        return (f"translation of V ({r} DoF): every V-frame position (p_V_O, features) "
                f"shifts by t{comp}{what}")

    return [_Family(B, d_trans)]


def _rotation_of_V(f: _Facts) -> list[_Family]:
    """2. Rotation of V about its origin, absorbed by the extrinsic rotation."""
    layout, R_E_V, param = f.layout, f.layout.R_E_V, f.layout.parameterization
    if not (f.has_v_quantities and (f.ext_r or f.ext_a) and R_E_V is not None):
        return []
    if f.ext_r:
        B = np.zeros((layout.dim, 3))
        for i in range(3):
            a = np.eye(3)[i]
            B[:, i] = _rigid_rotation_V(layout, a, np.zeros(3))
            for off, _ in f.ext_r:
                B[off:off + 3, i] = -a

        def d_rot3(C: FloatArray) -> str:
            r = C.shape[1]
            return (f"rotation of V about its origin ({r} DoF, "
                    f"{_axes_text(f.to_E @ C, layout)}): every V-frame quantity rotates "
                    "and R_E_V compensates (the orientation of V is free)")

        return [_Family(B, d_rot3)]
    if param is None or layout.ypr_E_V is None:
        return []
    b_E = active_axis_E(param, layout.ypr_E_V)
    a_V = R_E_V.T @ b_E
    B = _rigid_rotation_V(layout, a_V, np.zeros(3))[:, None]
    for off, _ in f.ext_a:
        B[off, 0] = -1.0
    angle = param.value
    where = "E-up" if param is Parameterization.YAW else _fmt_vec(b_E) + " in E"

    def d_rot1(C: FloatArray) -> str:
        return (f"global {angle} of V jointly with the {angle} of E_V (1 DoF): every "
                f"V-frame quantity rotates about the {angle} axis ({where}) and the "
                f"extrinsic {angle} compensates")

    return [_Family(B, d_rot1)]


def _rotation_about_antenna(f: _Facts) -> list[_Family]:
    """3. Rigid rotation of vehicle and features about the antenna, extrinsic fixed."""
    layout, centre = f.layout, f.centre
    if centre is None:
        return []
    B = np.zeros((layout.dim, 3))
    for i in range(3):
        b_E = np.eye(3)[i]
        B[:, i] = _rigid_rotation_V(layout, f.to_E.T @ b_E, centre)

    def d_body(C: FloatArray) -> str:
        r = C.shape[1]
        return (f"rotation of the vehicle and the features about the GPS antenna ({r} DoF, "
                f"{_axes_text(C, layout, f.frame)}), extrinsic fixed")

    return [_Family(B, d_body)]


def _rotation_of_E_V(f: _Facts) -> list[_Family]:
    """4. Rotation of E_V about the antenna, p_E_V compensating."""
    layout, R_E_V, param = f.layout, f.layout.R_E_V, f.layout.parameterization
    if f.centre is None or R_E_V is None or not f.ext_t or not (f.ext_r or f.ext_a):
        return []
    c_E = R_E_V @ f.centre
    if f.ext_r:
        B = np.zeros((layout.dim, 3))
        for i in range(3):
            b_E = np.eye(3)[i]
            for off, _ in f.ext_r:
                B[off:off + 3, i] = R_E_V.T @ b_E
            for off, _ in f.ext_t:
                B[off:off + 3, i] = -skew(b_E) @ c_E

        def d_ext3(C: FloatArray) -> str:
            r = C.shape[1]
            return (f"rotation of E_V about the GPS antenna ({r} DoF, "
                    f"{_axes_text(C, layout)}), p_E_V compensating")

        return [_Family(B, d_ext3)]
    if param is None or layout.ypr_E_V is None:
        return []
    axis_E = active_axis_E(param, layout.ypr_E_V)
    B = np.zeros((layout.dim, 1))
    for off, _ in f.ext_a:
        B[off, 0] = 1.0
    for off, _ in f.ext_t:
        B[off:off + 3, 0] = -skew(axis_E) @ c_E
    angle = param.value

    def d_ext1(C: FloatArray) -> str:
        return (f"{angle} of E_V about the GPS antenna (1 DoF, "
                f"{_axis_text(axis_E, layout)}), p_E_V compensating")

    return [_Family(B, d_ext1)]


def _feature_depths(f: _Facts) -> list[_Family]:
    """5. Depth of each feature along its camera ray."""
    layout = f.layout
    pose = _poses(layout).get(layout.reference_pose, {})
    if layout.p_O_C is None or "position" not in pose or "rotation" not in pose:
        return []
    cam = pose["position"][1] + pose["rotation"][1] @ layout.p_O_C
    out = []
    for off, b in _find(layout, BlockKind.POINT):
        if b.value is None:
            continue
        B = np.zeros((layout.dim, 1))
        ray = np.asarray(b.value) - cam
        B[off:off + 3, 0] = ray / np.linalg.norm(ray)

        def d_depth(C: FloatArray, name: str = b.name) -> str:
            return f"depth of {name} along its camera ray (1 DoF)"

        out.append(_Family(B, d_depth))
    return out


def _single_blocks(f: _Facts) -> list[_Family]:
    """6. Each block alone."""
    layout = f.layout
    out = []
    for off, b in zip(layout.offsets(), layout.blocks, strict=True):
        B = np.zeros((layout.dim, b.dim))
        B[off:off + b.dim, :] = np.eye(b.dim)

        def d_single(C: FloatArray, b: Block = b) -> str:
            r = C.shape[1]
            if b.kind is BlockKind.EXT_ROTATION:
                return (f"{b.name} alone ({r} of {b.dim} DoF): rotation of E_V about V's "
                        f"origin, {_axes_text(f.to_E @ C, layout, f.frame)}, p_E_V fixed")
            return f"{b.name} alone ({r} of {b.dim} DoF)"

        out.append(_Family(B, d_single))
    return out


def _participation(v: FloatArray, layout: TangentLayout) -> str:
    shares = []
    tot = float(v @ v)
    for off, b in zip(layout.offsets(), layout.blocks, strict=True):
        s = float(v[off:off + b.dim] @ v[off:off + b.dim]) / tot
        if s > 0.02:
            shares.append((s, b.name))
    shares.sort(reverse=True)
    return ", ".join(f"{name} {100 * s:.0f}%" for s, name in shares)


def name_nullspace(N: FloatArray, layout: TangentLayout, tol: float = MEMBERSHIP_TOL
                   ) -> list[str]:
    """Describe the nullspace spanned by the rows of ``N`` with the generator families.

    Args:
        N: (k, n) nullspace basis in the tangent coordinates of ``layout`` (rows).
        layout: the tangent layout with linearization values.
        tol: relative tolerance for a generator to count as lying in the nullspace.

    Returns:
        One description per named subspace, each with its number of DoF; the DoF add up to k.
    """
    k, n = N.shape
    if n != layout.dim:
        raise ConfigError(f"nullspace has {n} columns but the layout has dimension {layout.dim}")
    if k == 0:
        return []
    Nq = orthonormal_basis(N.T)
    P_perp = np.eye(n) - Nq @ Nq.T
    E = np.zeros((n, 0))
    names: list[str] = []
    for fam in _families(layout):
        if E.shape[1] >= Nq.shape[1]:
            break
        B = fam.basis
        norms = np.linalg.norm(B, axis=0)
        keep = norms > 0
        if not np.any(keep):
            continue
        B = B[:, keep] / norms[keep]
        Bq, Rb = np.linalg.qr(B)
        if np.min(np.abs(np.diag(Rb))) < 1e-12:
            continue
        _, s, Vt = np.linalg.svd(P_perp @ Bq)
        inside = Vt[s <= tol] if s.size else Vt
        # svd returns min(n, m) values; m <= n here so every right vector has a value
        if inside.shape[0] == 0:
            continue
        U = inside.T  # (m, j) directions in the orthonormal coordinates of the family
        W = Bq @ U
        W_new = W - E @ (E.T @ W)
        Uw, sw, Vtw = np.linalg.svd(W_new, full_matrices=False)
        r = int(np.sum(sw > 1e-6))
        if r == 0:
            continue
        U_sel = U @ Vtw[:r].T  # (m, r)
        coeffs = np.zeros((keep.size, r))
        coeffs[keep] = np.linalg.solve(Rb, U_sel) / norms[keep][:, None]
        names.append(fam.describe(coeffs))
        E = orthonormal_basis(np.hstack([E, Bq @ U_sel]))
    if E.shape[1] < Nq.shape[1]:
        R = Nq - E @ (E.T @ Nq)
        Rq = orthonormal_basis(R, tol=1e-6)
        for j in range(Rq.shape[1]):
            names.append("unnamed joint direction (1 DoF): " + _participation(Rq[:, j], layout))
    return names


def block_unobservable(N: FloatArray, layout: TangentLayout, tol: float = 1e-6
                       ) -> list[tuple[str, int, int]]:
    """How many DoF of each block the nullspace reaches.

    A block is (partly) unobservable when some nullspace direction moves it: the number of
    unobservable DoF of the block is the rank of the nullspace restricted to its rows.

    Args:
        N: (k, n) nullspace basis (rows) in tangent coordinates.
        layout: the tangent layout.
        tol: singular values below ``tol`` (the basis is orthonormal) count as zero.

    Returns:
        ``(name, unobservable DoF, DoF)`` per block.
    """
    out = []
    Nq = orthonormal_basis(N.T) if N.shape[0] else np.zeros((layout.dim, 0))
    for off, b in zip(layout.offsets(), layout.blocks, strict=True):
        sub = Nq[off:off + b.dim, :]
        r = 0 if sub.size == 0 else int(np.sum(np.linalg.svd(sub, compute_uv=False) > tol))
        out.append((b.name, r, b.dim))
    return out
