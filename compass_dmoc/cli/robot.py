"""The robot options shared by the sub-commands: ``--urdf`` and the names it may need.

``--urdf FILE`` loads your compass walker (:func:`compass_dmoc.model.pinocchio.load_compass_urdf`);
``--ankle-joint``, ``--hip-joint`` and ``--foot-frame`` name its parts when the URDF does
not make them unambiguous. ``--urdf`` describes the robot, so it is refused together with
``--mass-leg``, ``--mass-hip``, ``--leg-length``, ``--leg-com`` or ``--leg-inertia``;
gravity and slope stay options.
"""

from __future__ import annotations

import argparse
from typing import Any

from ..model import PinocchioCompassModel, load_compass_urdf
from ..model.loading import URDFModelError
from ..parameters import CompassParameters
from . import ROBOT_PARAMETER_OPTIONS, UserError, parameters_from_args


def add_robot_arguments(parser: argparse.ArgumentParser) -> None:
    """Add ``--urdf --ankle-joint --hip-joint --foot-frame`` (all default None)."""
    group = parser.add_argument_group("your robot (default: the paper's compass)")
    group.add_argument(
        "--urdf",
        default=None,
        metavar="FILE",
        help="a compass-walker URDF: two revolute/continuous joints (ankle, hip) about y, "
        "identical legs, a hip point mass, the swing foot as a fixed frame",
    )
    group.add_argument("--ankle-joint", default=None, metavar="NAME", help="the URDF's ankle joint")
    group.add_argument("--hip-joint", default=None, metavar="NAME", help="the URDF's hip joint")
    group.add_argument(
        "--foot-frame", default=None, metavar="NAME", help="the URDF's swing-foot frame"
    )


def load_robot(args: argparse.Namespace, gravity: float, slope: float) -> PinocchioCompassModel:
    """The model of ``--urdf`` (with the naming options), or :class:`UserError` (exit 2)."""
    try:
        return load_compass_urdf(
            args.urdf,
            ankle_joint=args.ankle_joint,
            hip_joint=args.hip_joint,
            foot_frame=args.foot_frame,
            gravity=gravity,
            slope=slope,
        )
    except URDFModelError as exc:
        raise UserError(f"--urdf {args.urdf}: {exc}") from None


def robot_from_args(args: argparse.Namespace, slope: float) -> tuple[CompassParameters, Any]:
    """``(params, model)``: from ``--urdf`` the loaded model and its identified parameters;
    otherwise the parameters of the options and ``None`` (the analytic compass).

    Raises :class:`UserError` for ``--urdf`` combined with a robot parameter, for the naming
    options without ``--urdf``, and for a URDF that is refused.
    """
    names = [o for o in ("ankle_joint", "hip_joint", "foot_frame") if getattr(args, o)]
    if args.urdf is None:
        if names:
            flags = ", ".join("--" + n.replace("_", "-") for n in names)
            raise UserError(f"{flags} name parts of a URDF: give it with --urdf")
        return parameters_from_args(args, slope), None
    clash = [
        flag for k, flag in ROBOT_PARAMETER_OPTIONS.items() if getattr(args, k, None) is not None
    ]
    if clash:
        raise UserError(f"--urdf describes the robot: do not combine it with {', '.join(clash)}")
    model = load_robot(args, args.gravity, slope)
    return model.params, model
