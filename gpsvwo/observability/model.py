"""The GPS-VWO system shared by the symbolic and the numeric analyses: cases, states, constants.

The system is the paper's Sec. IV (eqs. 14-19) with the conventions of docs/conventions.md:

- state ``x = (R_V_O, p_V_O, p_f, θ_E_V, p_E_V)``: the odometer pose in the VWO frame V, one
  (or more) feature(s) in V, the extrinsic rotation ``R_E_V`` and translation ``p_E_V``;
- kinematics (eq. 4): ``Ṙ_V_O = R_V_O [ω]×``, ``ṗ_V_O = R_V_O v`` with the body twist of eq. 3
  (planar: ``v = (v_x, 0, 0)``, ``ω = (0, 0, ω_z)``; or the full noise-free 6-D twist);
- camera (eq. 17): ``p_C_f = R_C_O R_V_Oᵀ (p_f - p_V_O) + p_C_O`` (a 3-D point, as in the paper;
  the numeric model can also use its pinhole projection);
- quaternion norm (eq. 18), GPS (eq. 19, or eq. 6 with the lever arm):
  ``p_E_G = p_E_V + R_E_V (p_V_O + R_V_O p_O_G)``;
- extrinsic rotation ``R_E_V = Rz(yaw) Ry(pitch) Rx(roll)`` (eq. 7): 1-DoF (one active angle,
  the other two known constants) or 3-DoF.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from enum import Enum, StrEnum

import numpy as np

from gpsvwo.errors import ConfigError
from gpsvwo.geometry import FloatArray, rot_from_ypr, rot_y, rot_z, so3_exp

__all__ = [
    "Parameterization",
    "Motion",
    "Twist",
    "Case",
    "SystemParams",
    "SystemState",
    "random_params",
    "random_state",
    "StateKind",
    "evaluation_state",
    "active_axis_E",
    "rand_rotation",
    "body_twist",
]


class Parameterization(StrEnum):
    """How the extrinsic rotation ``R_E_V`` is parameterized (paper eq. 7 and Sec. III-C)."""

    YAW = "yaw"
    PITCH = "pitch"
    ROLL = "roll"
    THREE_DOF = "3dof"

    @property
    def dof(self) -> int:
        """Number of rotational degrees of freedom estimated (1 or 3)."""
        return 3 if self is Parameterization.THREE_DOF else 1

    @property
    def angle_index(self) -> int:
        """Index of the active angle in ``(yaw, pitch, roll)``; -1 for 3-DoF."""
        return {"yaw": 0, "pitch": 1, "roll": 2}.get(self.value, -1)


class Motion(StrEnum):
    """The motion the analysis assumes.

    ``general``: any sufficiently exciting input (Lie derivatives along every input field
    separately; numerically a drive with turns and speed changes). ``straight``: a straight
    line at constant velocity (ω = 0, constant v). ``still``: standing still (v = ω = 0).
    """

    GENERAL = "general"
    STRAIGHT = "straight"
    STILL = "still"


class Twist(StrEnum):
    """The body twist of eq. 3: planar (v_x, ω_z) or the full noise-free 6-D twist."""

    PLANAR = "planar"
    FULL = "full"


def _enum(cls: type[Enum], value: object, what: str) -> Enum:
    if isinstance(value, cls):
        return value
    try:
        return cls(value)
    except ValueError:
        valid = [m.value for m in cls]
        raise ConfigError(f"{what}: must be one of {valid}, got {value!r}") from None


@dataclass(frozen=True)
class Case:
    """One analysis case: which state design, anchoring and motion.

    Attributes:
        parameterization: the extrinsic rotation parameterization.
        lever_arm: use eq. 6 with a non-zero ``p_O_G`` (else eq. 19, ``p_O_G = 0``).
        anchored: the V frame is anchored: the first pose ``(R_V_O, p_V_O)`` is known (a prior
            on the first pose). ``False`` is the paper's setting (eq. 14, no prior).
        motion: the motion of the vehicle.
        twist: planar or full 6-D body twist.
        estimate_translation: ``p_E_V`` is part of the state (paper eq. 14). ``False``: it is a
            known constant (the MSCKF after initialization).
    """

    parameterization: Parameterization = Parameterization.YAW
    lever_arm: bool = False
    anchored: bool = False
    motion: Motion = Motion.GENERAL
    twist: Twist = Twist.PLANAR
    estimate_translation: bool = True

    def __post_init__(self) -> None:
        object.__setattr__(self, "parameterization",
                           _enum(Parameterization, self.parameterization, "parameterization"))
        object.__setattr__(self, "motion", _enum(Motion, self.motion, "motion"))
        object.__setattr__(self, "twist", _enum(Twist, self.twist, "twist"))

    def label(self) -> str:
        """Short human-readable label, e.g. ``yaw, lever arm, V free, general motion``."""
        parts = [self.parameterization.value,
                 "lever arm" if self.lever_arm else "no lever arm",
                 "V anchored" if self.anchored else "V free",
                 f"{self.motion.value} motion"]
        if self.twist is Twist.FULL:
            parts.append("6-D twist")
        if not self.estimate_translation:
            parts.append("p_E_V known")
        return ", ".join(parts)


@dataclass(frozen=True)
class SystemParams:
    """Known constants of the system.

    Attributes:
        R_C_O: (3, 3) camera-from-odometer rotation.
        p_C_O: (3,) origin of O in C, m.
        p_O_G: (3,) GPS antenna in O, m (zeros: no lever arm).
    """

    R_C_O: FloatArray
    p_C_O: FloatArray
    p_O_G: FloatArray = field(default_factory=lambda: np.zeros(3))

    @property
    def R_O_C(self) -> FloatArray:
        """(3, 3) ``R_C_Oᵀ``."""
        return np.asarray(self.R_C_O.T)

    @property
    def p_O_C(self) -> FloatArray:
        """(3,) origin of C in O: ``-R_C_Oᵀ p_C_O``."""
        return np.asarray(-self.R_C_O.T @ self.p_C_O)


@dataclass(frozen=True)
class SystemState:
    """A (true or linearization) state of the GPS-VWO system.

    Attributes:
        R_V_O: (3, 3) odometer orientation in V.
        p_V_O: (3,) odometer position in V, m.
        p_V_f: (F, 3) feature positions in V, m.
        ypr_E_V: (3,) ``(yaw, pitch, roll)`` of ``R_E_V``, rad (eq. 7).
        p_E_V: (3,) origin of V in E, m.
    """

    R_V_O: FloatArray
    p_V_O: FloatArray
    p_V_f: FloatArray
    ypr_E_V: FloatArray
    p_E_V: FloatArray

    @property
    def R_E_V(self) -> FloatArray:
        """(3, 3) ``Rz(yaw) Ry(pitch) Rx(roll)``."""
        y, p, r = (float(a) for a in self.ypr_E_V)
        return rot_from_ypr(y, p, r)

    @property
    def n_features(self) -> int:
        """Number of features F."""
        return int(self.p_V_f.shape[0])


def rand_rotation(rng: np.random.Generator) -> FloatArray:
    """A uniformly random rotation (3, 3) from a random unit quaternion."""
    q = rng.normal(size=4)
    q /= np.linalg.norm(q)
    w, x, y, z = q
    return np.array([
        [1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
        [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
        [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)],
    ])


def random_params(rng: np.random.Generator, lever_arm: bool) -> SystemParams:
    """Random known constants: a forward-looking camera, tilted randomly, and a lever arm.

    Args:
        rng: random generator.
        lever_arm: draw a generic ``p_O_G`` (else zeros).
    """
    # camera z forward = O's x; x right = -O's y; y down = -O's z; plus a random tilt
    R_O_C_nominal = np.array([[0.0, 0.0, 1.0], [-1.0, 0.0, 0.0], [0.0, -1.0, 0.0]])
    R_O_C = R_O_C_nominal @ so3_exp(rng.normal(scale=0.2, size=3))
    p_O_C = np.array([1.5, 0.0, 1.2]) + rng.normal(scale=0.2, size=3)
    R_C_O = R_O_C.T
    p_C_O = -R_C_O @ p_O_C
    p_O_G = (np.array([-0.4, 0.3, 1.6]) + rng.normal(scale=0.2, size=3)) if lever_arm \
        else np.zeros(3)
    return SystemParams(R_C_O=R_C_O, p_C_O=p_C_O, p_O_G=p_O_G)


def random_state(rng: np.random.Generator, params: SystemParams, n_features: int = 1
                 ) -> SystemState:
    """A generic random state: random 3-D orientation, features 4-15 m in front of the camera.

    Generic means: no special alignment (the rank found is the generic rank). Pitch and roll of
    ``R_E_V`` are drawn in ±0.5 rad, away from gimbal lock.

    Args:
        rng: random generator.
        params: the constants (the camera pose places the features in front of it).
        n_features: number F of features.
    """
    R_V_O = rand_rotation(rng)
    p_V_O = rng.normal(scale=10.0, size=3)
    pts = []
    for _ in range(n_features):
        p_C = np.array([rng.uniform(-3, 3), rng.uniform(-2, 2), rng.uniform(4, 15)])
        p_O = params.R_O_C @ (p_C - params.p_C_O)
        pts.append(p_V_O + R_V_O @ p_O)
    ypr = np.array([rng.uniform(-math.pi, math.pi), rng.uniform(-0.5, 0.5),
                    rng.uniform(-0.5, 0.5)])
    p_E_V = rng.normal(scale=30.0, size=3)
    return SystemState(R_V_O=R_V_O, p_V_O=p_V_O, p_V_f=np.array(pts).reshape(n_features, 3),
                       ypr_E_V=ypr, p_E_V=p_E_V)


class StateKind(StrEnum):
    """Where the analysis is evaluated.

    ``generic``: a random 3-D state (the generic rank). ``vehicle``: a ground vehicle, V's z
    up: ``R_V_O = Rz(ψ)``, ``p_V_O`` in V's xy-plane, ``R_E_V`` with pitch and roll ~ 1°.
    ``start``: the vehicle at the start of the run, where V = O (``R_V_O = I``,
    ``p_V_O = 0``), heading along V's x axis.
    """

    GENERIC = "generic"
    VEHICLE = "vehicle"
    START = "start"


def evaluation_state(kind: StateKind | str, rng: np.random.Generator, params: SystemParams,
                     n_features: int = 1) -> SystemState:
    """A random state of the given :class:`StateKind` (features in front of the camera).

    Args:
        kind: ``generic``, ``vehicle`` or ``start``.
        rng: random generator.
        params: the constants.
        n_features: number F of features.
    """
    k = _enum(StateKind, kind, "state")
    st = random_state(rng, params, n_features)
    if k is StateKind.GENERIC:
        return st
    if k is StateKind.START:
        R, p = np.eye(3), np.zeros(3)
    else:
        R = rot_z(rng.uniform(-math.pi, math.pi))
        p = np.array([rng.normal(scale=30.0), rng.normal(scale=30.0), 0.0])
    pts = [p + R @ (st.R_V_O.T @ (f - st.p_V_O)) for f in st.p_V_f]
    ypr = np.array([st.ypr_E_V[0], rng.normal(scale=0.02), rng.normal(scale=0.02)])
    return SystemState(R_V_O=R, p_V_O=p, p_V_f=np.array(pts).reshape(n_features, 3),
                       ypr_E_V=ypr, p_E_V=st.p_E_V)


def active_axis_E(parameterization: Parameterization, ypr: FloatArray) -> FloatArray:
    """The E-frame axis about which the active angle of a 1-DoF extrinsic rotates ``R_E_V``.

    ``∂R_E_V/∂yaw = [e_z]× R_E_V``, ``∂R_E_V/∂pitch = [Rz e_y]× R_E_V``,
    ``∂R_E_V/∂roll = [Rz Ry e_x]× R_E_V``: a change of the active angle is a left (E-frame)
    rotation of ``R_E_V`` about this unit axis.

    Args:
        parameterization: yaw, pitch or roll.
        ypr: (3,) ``(yaw, pitch, roll)``.

    Returns:
        (3,) unit axis in E.
    """
    y, p, _ = (float(a) for a in ypr)
    if parameterization is Parameterization.YAW:
        return np.array([0.0, 0.0, 1.0])
    if parameterization is Parameterization.PITCH:
        return rot_z(y) @ np.array([0.0, 1.0, 0.0])
    if parameterization is Parameterization.ROLL:
        return rot_z(y) @ rot_y(p) @ np.array([1.0, 0.0, 0.0])
    raise ConfigError("active_axis_E: a 3-DoF extrinsic has no single active axis")


def body_twist(case: Case, t: float) -> tuple[FloatArray, FloatArray]:
    """The body twist ``(ω, v)`` (eq. 3) of the simulated motion at time ``t``, each (3,).

    ``general``: v_x = 6 + 2 sin(0.35 t) m/s, ω_z = 0.3 sin(0.25 t) + 0.15 cos(0.6 t) rad/s
    (plus small ω_x, ω_y, v_y, v_z with the full twist); ``straight``: v = (6, 0, 0) m/s
    ((6, 0.4, 0.2) with the full twist), ω = 0; ``still``: zeros.
    """
    if case.motion is Motion.STILL:
        return np.zeros(3), np.zeros(3)
    full = case.twist is Twist.FULL
    if case.motion is Motion.STRAIGHT:
        v = np.array([6.0, 0.4, 0.2]) if full else np.array([6.0, 0.0, 0.0])
        return np.zeros(3), v
    w = np.array([0.0, 0.0, 0.3 * np.sin(0.25 * t) + 0.15 * np.cos(0.6 * t)])
    v = np.array([6.0 + 2.0 * np.sin(0.35 * t), 0.0, 0.0])
    if full:
        w[:2] = [0.05 * np.sin(0.5 * t), 0.04 * np.cos(0.3 * t)]
        v[1:] = [0.2 * np.sin(0.4 * t), 0.1 * np.cos(0.7 * t)]
    return w, v
