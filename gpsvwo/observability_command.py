"""The ``gpsvwo observability`` command: rank, dimension and unobservable directions of a design."""

from __future__ import annotations

import argparse
import itertools
import json
from typing import Any

__all__ = ["add_arguments", "run"]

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
    parser.add_argument("--method", choices=("symbolic", "numeric"), default="symbolic",
                        help="Lie derivatives with sympy (needs gpsvwo[analysis]) or the "
                        "stacked H·Φ of a simulated window (default symbolic)")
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
    parser.add_argument("--tol", type=float, default=1e-9,
                        help="relative singular-value tolerance (default 1e-9)")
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

    case = Case(Parameterization(parameterization), lever_arm=lever_arm, anchored=anchored,
                motion=Motion(motion), twist=Twist(args.twist),
                estimate_translation=not args.p_E_V_known)
    if args.method == "symbolic":
        return symbolic_analysis(case, seed=args.seed, tol=args.tol, state_kind=args.state)
    if args.features < 1:
        raise ConfigError(f"--features must be >= 1, got {args.features}")
    return numeric_analysis(case, seed=args.seed, tol=args.tol, n_features=args.features,
                            camera=args.camera, state_kind=args.state)


def run(args: argparse.Namespace) -> int:
    """Run ``gpsvwo observability``; print the report(s); return the exit code (0)."""
    if not args.table:
        rep = _analyse(args, args.parameterization, args.lever_arm, args.anchored, args.motion)
        print(json.dumps(rep.to_json_dict(), indent=2) if args.json else rep.format_text())
        return 0
    reports = []
    for par, lever, anch, mot in itertools.product(_PARAMETERIZATIONS, (False, True),
                                                   (False, True), _MOTIONS):
        reports.append(_analyse(args, par, lever, anch, mot))
    if args.json:
        print(json.dumps([r.to_json_dict() for r in reports], indent=2))
        return 0
    head = f"{'param':6} {'lever':5} {'V':8} {'motion':8} {'rank':>9}  unobservable directions"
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
