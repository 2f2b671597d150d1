"""The ``gpsvwo observability`` command: rank, dimension and unobservable directions of a design."""

from __future__ import annotations

import argparse
import itertools
import json
import math
from typing import TYPE_CHECKING, Any, Literal

if TYPE_CHECKING:
    import numpy as np

    from gpsvwo.observability.filter_check import FilterCheck
    from gpsvwo.testing.drive import SynthDrive
    from gpsvwo.types import Calibration

__all__ = ["add_arguments", "run", "MsckfProbe", "filter_check_drive", "msckf_filter_check"]

_PARAMETERIZATIONS = ("yaw", "pitch", "roll", "3dof")
_MOTIONS = ("general", "straight", "still")


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Add the options of ``gpsvwo observability`` to ``parser`` (imports nothing heavy)."""
    parser.add_argument("--parameterization", choices=_PARAMETERIZATIONS, default="yaw",
                        help="extrinsic rotation R_E_V: one active angle or 3-DoF (default yaw)")
    parser.add_argument("--lever-arm", action="store_true",
                        help="GPS antenna offset p_O_G != 0 (eq. 6 instead of eq. 19)")
    parser.add_argument("--anchored", action="store_true",
                        help="anchor V: the first pose is known (a prior on the first pose); "
                        "default: V free, as in the paper")
    parser.add_argument("--motion", choices=_MOTIONS, default="general",
                        help="general (turns), straight (constant velocity) or still")
    parser.add_argument("--method", choices=("symbolic", "numeric", "filter"),
                        default="symbolic",
                        help="Lie derivatives with sympy (needs gpsvwo[analysis]), the "
                        "stacked H·Φ of a simulated window, or the running MSCKF on a "
                        "built-in synthetic drive (the information it gains about its first "
                        "pose and extrinsic; p_E_V is held fixed) (default symbolic)")
    parser.add_argument("--twist", choices=("planar", "full"), default="planar",
                        help="body twist: planar (v_x, ω_z) or the full 6-D twist")
    parser.add_argument("--p-E-V-known", dest="p_E_V_known", action="store_true",
                        help="p_E_V is a known constant, not a state (the MSCKF after init)")
    parser.add_argument("--camera", choices=("point", "pixel"), default="point",
                        help="numeric method: 3-D point (eq. 17) or pinhole measurements")
    parser.add_argument("--features", type=int, default=3, metavar="N",
                        help="numeric method: number of features (default 3)")
    parser.add_argument("--state", choices=("generic", "vehicle", "start"), default="generic",
                        help="evaluation point: a random 3-D state (generic rank), a ground "
                        "vehicle (V z-up), or the vehicle at the start where V = O")
    parser.add_argument("--table", action="store_true",
                        help="analyse every parameterization x lever arm x anchoring x motion")
    parser.add_argument("--duration", type=float, default=40.0, metavar="S",
                        help="filter method: length of the built-in drive, s (default 40)")
    parser.add_argument("--noise", action="store_true",
                        help="filter method: noisy measurements (default noise-free, so the "
                        "filter linearizes at the truth)")
    parser.add_argument("--tol", type=float, default=None,
                        help="relative singular-value tolerance (default 1e-9; 1e-5 for the "
                        "filter method, whose information comes from covariances)")
    parser.add_argument("--seed", type=int, default=0, help="random state seed (default 0)")
    parser.add_argument("--json", action="store_true", help="print JSON")


def _analyse(args: argparse.Namespace, parameterization: str, lever_arm: bool,
             anchored: bool, motion: str) -> Any:
    from gpsvwo.errors import ConfigError
    from gpsvwo.observability import (
        Case,
        Motion,
        Parameterization,
        Twist,
        numeric_analysis,
        symbolic_analysis,
    )

    if args.method == "filter":
        if not args.duration > 0:
            raise ConfigError(f"--duration must be > 0, got {args.duration}")
        return msckf_filter_check(parameterization, anchored=anchored, motion=motion,
                                  lever_arm=lever_arm, seed=args.seed,
                                  duration_s=args.duration, noise=args.noise,
                                  tol=1e-5 if args.tol is None else args.tol).report
    tol = 1e-9 if args.tol is None else args.tol
    case = Case(Parameterization(parameterization), lever_arm=lever_arm, anchored=anchored,
                motion=Motion(motion), twist=Twist(args.twist),
                estimate_translation=not args.p_E_V_known)
    if args.method == "symbolic":
        return symbolic_analysis(case, seed=args.seed, tol=tol, state_kind=args.state)
    if args.features < 1:
        raise ConfigError(f"--features must be >= 1, got {args.features}")
    return numeric_analysis(case, seed=args.seed, tol=tol, n_features=args.features,
                            camera=args.camera, state_kind=args.state)


def run(args: argparse.Namespace) -> int:
    """Run ``gpsvwo observability``; print the report(s); return the exit code (0)."""
    if not args.table:
        rep = _analyse(args, args.parameterization, args.lever_arm, args.anchored, args.motion)
        print(json.dumps(rep.to_json_dict(), indent=2) if args.json else rep.format_text())
        return 0
    reports = []
    # the filter runs a drive per case: the lever arm follows --lever-arm instead of both
    levers = (args.lever_arm,) if args.method == "filter" else (False, True)
    for par, lever, anch, mot in itertools.product(_PARAMETERIZATIONS, levers,
                                                   (False, True), _MOTIONS):
        reports.append(_analyse(args, par, lever, anch, mot))
    if args.json:
        print(json.dumps([r.to_json_dict() for r in reports], indent=2))
        return 0
    head = f"{'param':6} {'lever':5} {'V':8} {'motion':8} {'rank':>9}  unobservable directions"
    if args.method == "filter":
        print(f"observability table (filter: MSCKF on a {args.duration:g} s built-in drive, "
              f"p_E_V fixed, {'noisy' if args.noise else 'noise-free'} measurements, "
              f"seed {args.seed}; V anchored: the extrinsic given the first pose)")
    else:
        print(f"observability table ({args.method}, twist {args.twist}"
              f"{', p_E_V known' if args.p_E_V_known else ''}, state {args.state}, "
              f"seed {args.seed})")
    print(head)
    print("-" * len(head))
    for r in reports:
        dirs = "; ".join(_short(d) for d in r.named_directions) or "none"
        print(f"{r.parameterization:6} {'yes' if r.lever_arm else 'no':5} "
              f"{'anchored' if r.anchored else 'free':8} {r.motion:8} "
              f"{f'{r.rank}/{r.dim}':>9}  {dirs}")
    return 0


def _short(description: str) -> str:
    """The head of a direction description: its name and DoF."""
    return description.split(":")[0]


# --------------------------------------------------------------------------- --method filter
# The MSCKF side of gpsvwo.observability.filter_check and its drive: they live here because
# only the CLI layer (with gpsvwo.testing), the pipeline and gpsvwo.evaluation may import
# backends/ and frontend/.
_ANCHOR = "observability:anchor"


def filter_check_drive(motion: str = "general", *, duration_s: float = 40.0,
                       lever_arm: bool = False, camera: bool = True, noise: bool = False,
                       seed: int = 0) -> SynthDrive:
    """The built-in drive of ``--method filter``, a :func:`gpsvwo.testing.drive.make_drive`.

    ``general`` is straight for 3 s, then turns with a varying rate (up to ~0.4 rad/s) at a
    varying speed (8 m/s ± 25 %); ``straight`` keeps 8 m/s and its heading; ``still`` stands.
    Keyframes at 10 Hz, GPS at 5 Hz (30 ms after the keyframes), the 1280×560 camera without
    distortion, 0.5 landmarks per metre and side. Every measurement carries its nominal
    covariance; with ``noise=False`` (the default) the values themselves are exact.

    Args:
        motion: ``general``, ``straight`` or ``still``.
        duration_s: length, s.
        lever_arm: GPS antenna at ``(-0.32, 0, 1.75)`` m in O, else at O.
        camera: camera features.
        noise: noisy wheel deltas, pixels and fixes.
        seed: seeds the landmarks and the noise.
    """
    from gpsvwo.testing.drive import P_O_G, SynthConfig, make_drive

    lever = (float(P_O_G[0]), float(P_O_G[1]), float(P_O_G[2])) if lever_arm else (0.0, 0.0, 0.0)
    return make_drive(SynthConfig(
        motion=motion, duration_s=duration_s, speed_mps=8.0, accel_mps2=0.0,
        first_straight_s=3.0, landmarks_per_m=0.5, seed=seed, camera=camera,
        wheel_noise=noise, pixel_noise=noise, gps_noise=noise,
        p_O_G=lever, distortion=(0.0, 0.0, 0.0, 0.0, 0.0)))


class MsckfProbe:
    """The MSCKF back-end as a :class:`~gpsvwo.observability.filter_check.FilterProbe`.

    The filter runs at its default configuration except for:

    - a truth start (``init_yaw_error_deg = 0``): the extrinsic starts at the true
      ``(R_E_V, p_E_V)`` at the first GPS fix with a 1-sigma of ``ext_sigma_deg`` on every
      estimated angle, and ``p_E_V`` stays fixed there (the MSCKF never estimates it);
    - V free: a prior of ``free_sigma_rad`` / ``free_sigma_m`` on the first pose instead of the
      default ``init_pose_sigma_rad`` / ``init_pose_sigma_m`` (1e-6, the anchor).

    :meth:`add_anchor` appends an unmeasured copy of the first pose to the filter's state
    through ``gpsvwo.backends.msckf.helper.insert_block`` (the filter ignores blocks it does not
    own: no propagation, update of its mean or marginalization touches it).

    Args:
        calibration: the drive's sensors.
        parameterization: ``yaw``, ``pitch``, ``roll`` or ``3dof``.
        anchored: keep the default tiny prior on the first pose (else V free).
        R_E_V: (3, 3) true extrinsic rotation; p_E_V: (3,) translation, m.
        origin: origin of E.
        ext_sigma_deg: prior 1-sigma of the extrinsic angles, deg.
        free_sigma_rad, free_sigma_m: the V-free prior on the first pose.
        gps_covariance: ``gps.covariance`` (the GPS bias is off: the paper's white model).
        **config: further :class:`gpsvwo.backends.msckf.MsckfConfig` fields of its own.
    """

    def __init__(self, calibration: Calibration, parameterization: str, *, anchored: bool,
                 R_E_V: np.ndarray, p_E_V: np.ndarray, origin: Any = None,
                 ext_sigma_deg: float = 10.0, free_sigma_rad: float = 10.0,
                 free_sigma_m: float = 1e3, gps_covariance: Literal["fix", "config"] = "fix",
                 **config: Any) -> None:
        from gpsvwo.backends.base import ExtrinsicParam
        from gpsvwo.backends.config import GpsBiasConfig, GpsConfig, InitConfig
        from gpsvwo.backends.msckf import MsckfBackend, MsckfConfig

        base = InitConfig()
        # the analysis is of the paper's model (white GPS, eqs. 6-13); the optional GPS
        # bias state of the MSCKF (docs/msckf.md) would add its own directions
        gps = GpsConfig(covariance=gps_covariance, bias=GpsBiasConfig(tau_s=0.0))
        init = InitConfig(yaw_error_deg=0.0, perturbed_sigma_deg=ext_sigma_deg,
                          pose_sigma_rad=base.pose_sigma_rad if anchored else free_sigma_rad,
                          pose_sigma_m=base.pose_sigma_m if anchored else free_sigma_m)
        self.config = MsckfConfig(extrinsic=ExtrinsicParam(parameterization), init=init,
                                  gps=gps, **config)
        self.backend = MsckfBackend(calibration, self.config, origin=origin,
                                    initial_extrinsic=(R_E_V, p_E_V))
        self._dof = 3 if parameterization == "3dof" else 1
        self._anchor: tuple[np.ndarray, np.ndarray] | None = None

    def process(self, record: Any) -> None:
        """Feed a front-end event (a keyframe or a GPS fix) to the filter."""
        self.backend.process(record)

    def add_anchor(self) -> bool:
        """Append the anchor copy of the pose once the filter has a state (first keyframe)."""
        if self._anchor is not None:
            return True
        st = self.backend.state
        if st is None:
            return False
        import numpy as np

        from gpsvwo.backends.msckf import helper
        from gpsvwo.backends.msckf.state import POSE

        s = st.block(POSE).slice
        helper.insert_block(st, _ANCHOR, np.array(st.P[s, s]), np.array(st.P[:, s]))
        self._anchor = (st.R_V_O.copy(), st.p_V_O.copy())
        return True

    def joint_covariance(self) -> np.ndarray | None:
        """Covariance of (anchor, extrinsic), or None before the extrinsic exists."""
        from gpsvwo.backends.msckf.state import EXTRINSIC

        st = self.backend.state
        if st is None or not st.has(_ANCHOR) or not st.has(EXTRINSIC):
            return None
        return st.cov([_ANCHOR, EXTRINSIC])

    def prior_covariance(self) -> np.ndarray:
        """The prior of (first pose, extrinsic): the config's sigmas, independent blocks."""
        import numpy as np

        c = self.config
        return np.diag([c.init.pose_sigma_rad**2] * 3 + [c.init.pose_sigma_m**2] * 3
                       + [math.radians(c.init.perturbed_sigma_deg) ** 2] * self._dof)

    def anchor_mean(self) -> tuple[np.ndarray, np.ndarray]:
        """The first pose ``(R_V_O, p_V_O)`` (identity and zero: V = O at the start)."""
        if self._anchor is None:
            raise RuntimeError("no anchor yet: process the first keyframe first")
        return self._anchor

    def extrinsic(self) -> tuple[np.ndarray, np.ndarray]:
        """The current ``(R_E_V, ypr)``."""
        st = self.backend.state
        if st is None or st.extrinsic is None:
            raise RuntimeError("the extrinsic is not initialized yet")
        return st.extrinsic.R_E_V.copy(), st.extrinsic.ypr


def msckf_filter_check(parameterization: str = "yaw", *, anchored: bool = False,
                       motion: str = "general", lever_arm: bool = False, seed: int = 0,
                       duration_s: float = 40.0, noise: bool = False,
                       camera: bool | None = None,
                       tol: float = 1e-5, drive: SynthDrive | None = None,
                       **probe_options: Any) -> FilterCheck:
    """The empirical observability check of the MSCKF on the built-in synthetic drive.

    Runs :class:`MsckfProbe` over :func:`filter_check_drive` (single-threaded BLAS) and
    analyses the information the drive added about the first pose and the extrinsic
    (:func:`~gpsvwo.observability.filter_check.run_filter_check`).

    Args:
        parameterization: ``yaw``, ``pitch``, ``roll`` or ``3dof``.
        anchored: V anchored (the default tiny prior on the first pose) or free (1e3 m, 10 rad).
        motion: ``general``, ``straight`` or ``still``.
        lever_arm: GPS antenna away from O.
        seed: drive seed.
        duration_s: drive length, s.
        noise: noisy measurements (default exact, so the filter linearizes at the truth).
        camera: camera features (visual updates); None: on, except standing still (no
            parallax, so no visual update; and exact, identical bearings make the MSCKF's
            linear triangulation solve a singular system).
        tol: relative singular-value tolerance.
        drive: use this drive instead of generating one (the other drive options are ignored).
        **probe_options: passed to :class:`MsckfProbe` (e.g. ``ext_sigma_deg``).

    Returns:
        The :class:`~gpsvwo.observability.filter_check.FilterCheck`.
    """
    from gpsvwo.blas import single_threaded_blas
    from gpsvwo.geometry import ypr_from_rot
    from gpsvwo.observability.filter_check import run_filter_check

    if drive is None:
        cam = motion != "still" if camera is None else camera
        drive = filter_check_drive(motion, duration_s=duration_s, lever_arm=lever_arm,
                                   camera=cam, noise=noise, seed=seed)
    probe = MsckfProbe(drive.calibration, parameterization, anchored=anchored,
                       R_E_V=drive.R_E_V, p_E_V=drive.p_E_V, origin=drive.origin,
                       **probe_options)
    details = {"drive": f"{drive.config.motion}, {drive.duration_s:.0f} s, "
                        f"{drive.distance_m:.0f} m, "
                        f"{'camera' if drive.calibration.camera is not None else 'no camera'}, "
                        f"{'noisy' if drive.config.noisy else 'noise-free'} measurements",
               "filter": "MSCKF gps-vwo, truth start, p_E_V fixed, V "
                         + ("anchored (prior 1e-6 on the first pose)" if anchored else
                            f"free (prior {probe.config.init.pose_sigma_m:g} m, "
                            f"{probe.config.init.pose_sigma_rad:g} rad on the first pose)")}
    with single_threaded_blas():
        check = run_filter_check(probe, drive.events, parameterization=parameterization,
                                 anchored=anchored, p_O_G=drive.calibration.p_O_G,
                                 motion=drive.config.motion,
                                 motion_direction_E=drive.motion_direction_E,
                                 truth_ypr_E_V=ypr_from_rot(drive.R_E_V), tol=tol,
                                 details=details)
    diag = probe.backend.diagnostics()
    extra = {
        "extrinsic sigma prior -> posterior (deg)": ", ".join(
            f"{a:.3g} -> {b:.3g}" for a, b in zip(check.ext_sigma_prior_deg,
                                                   check.ext_sigma_post_deg, strict=True)),
        "posterior/prior variance of the extrinsic": ", ".join(
            f"{x:.3g}" for x in check.ext_variance_ratio),
        "posterior/prior information along each unobservable direction": ", ".join(
            f"{x:.6f}" for x in check.null_information_ratio) or "-",
        "extrinsic error (deg)": ", ".join(f"{x:.3g}" for x in check.ext_error_deg),
        "updates": f"{diag['gps_used']} GPS ({diag['gps_rejected']} rejected), "
                   f"{diag['visual_updates']} visual",
    }
    check.report.details.update(extra)
    return check
