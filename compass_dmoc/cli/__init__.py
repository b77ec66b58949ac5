"""``compass-dmoc`` command line: one module per sub-command in this package.

Each sub-command module defines ``register(subparsers)``, which adds its parser and
sets ``func`` (taking the parsed arguments, returning an exit code). User errors
(bad parameters, missing files, no limit cycle found) raise :class:`UserError` or
:class:`~compass_dmoc.parameters.ParameterError`, and a path that cannot be read or
written raises :class:`OSError`: each ends in a one-line message and exit code 2, never a
traceback.
"""

from __future__ import annotations

import argparse
import importlib
import sys
from collections.abc import Sequence

from ..parameters import CompassParameters, ParameterError


class UserError(Exception):
    """An error the user can fix: the message says what was wrong and what was expected."""


#: The finest time grid a sub-command builds (the mesh study's finest is 400 intervals):
#: beyond it a request exhausts memory or time instead of answering.
MAX_INTERVALS = 2000

#: Accepted physical parameters [kg, kg, m, m/s^2, kg m^2]: beyond these ratios the dynamics
#: overflow double precision.
PARAMETER_RANGES = {
    "mass_leg": (1e-3, 1e4),
    "mass_hip": (1e-3, 1e4),
    "leg_length": (1e-3, 1e3),
    "gravity": (1e-3, 1e3),
    "leg_inertia": (0.0, 1e7),
}


def check_count(option: str, value: int, lo: int, hi: int) -> int:
    """``value`` if ``lo <= value <= hi``, else a :class:`UserError` naming ``option``."""
    if not lo <= value <= hi:
        raise UserError(f"{option} must be >= {lo} and <= {hi}, got {value}")
    return value


class HelpFormatter(argparse.RawDescriptionHelpFormatter, argparse.ArgumentDefaultsHelpFormatter):
    """Keeps the module docstring's layout and appends each option's default to its help.

    Defaults are shown from the code (``GaitBounds``, ``CompassParameters``), so the help
    text never repeats a number that could drift from it. Options without a default
    (None) or flags keep their help as written.
    """

    def _get_help_string(self, action: argparse.Action) -> str | None:
        if action.default is None or isinstance(action.default, bool):
            return action.help
        return super()._get_help_string(action)


#: The options of :func:`add_parameter_arguments` that describe the robot itself (refused
#: together with ``--urdf``, which describes it too).
ROBOT_PARAMETER_OPTIONS: dict[str, str] = {
    "mass_leg": "--mass-leg",
    "mass_hip": "--mass-hip",
    "leg_length": "--leg-length",
    "leg_com": "--leg-com",
    "leg_inertia": "--leg-inertia",
}


def add_parameter_arguments(parser: argparse.ArgumentParser, slope_help: str) -> None:
    """Add ``--mass-leg --mass-hip --leg-length --leg-com --leg-inertia --gravity --slope``.

    The robot's options default to None (shown as the paper's values) so that a command can
    tell whether they were given; ``--slope`` defaults to None so that each command can
    choose its own (passive walkers need a downhill slope); read the values back with
    :func:`parameters_from_args`.
    """
    d = CompassParameters()
    group = parser.add_argument_group("physical parameters (the paper's by default)")
    for name, text, metavar in (
        ("mass_leg", f"m [default {d.mass_leg:g}]", "KG"),
        ("mass_hip", f"M [default {d.mass_hip:g}]", "KG"),
        ("leg_length", f"l [default {d.leg_length:g}]", "M"),
        ("leg_com", "a: each leg's centre of mass from its foot [default l/2]", "M"),
        (
            "leg_inertia",
            f"I_c: each leg's inertia about its centre of mass [default {d.leg_inertia:g}]",
            "KGM2",
        ),
    ):
        group.add_argument(
            ROBOT_PARAMETER_OPTIONS[name], type=float, default=None, metavar=metavar, help=text
        )
    group.add_argument("--gravity", type=float, default=d.gravity, metavar="MPS2", help="g")
    group.add_argument("--slope", type=float, default=None, metavar="RAD", help=slope_help)


def parameters_from_args(args: argparse.Namespace, slope: float) -> CompassParameters:
    """The :class:`CompassParameters` of :func:`add_parameter_arguments`'s options.

    Raises :class:`~compass_dmoc.parameters.ParameterError` or :class:`UserError` (exit
    code 2) for bad values or values outside :data:`PARAMETER_RANGES`.
    """
    d = CompassParameters()
    given = {k: getattr(args, k) for k in ROBOT_PARAMETER_OPTIONS if getattr(args, k) is not None}
    params = d.with_(**given, gravity=args.gravity, slope=slope)
    for name, (lo, hi) in PARAMETER_RANGES.items():
        value = getattr(params, name)
        if not lo <= value <= hi:
            option = "--" + name.replace("_", "-")
            raise UserError(f"{option} must be within [{lo:g}, {hi:g}] (SI units), got {value!r}")
    return params


#: Sub-command modules, in the order ``--help`` lists them.
COMMANDS: tuple[str, ...] = (
    "limit_cycle",
    "dmoc",
    "gait",
    "stability",
    "reproduce",
    "export_bag",
)


def build_parser() -> argparse.ArgumentParser:
    """The argument parser with every sub-command registered."""
    parser = argparse.ArgumentParser(
        prog="compass-dmoc",
        description="Discrete Mechanics and Optimal Control for the compass gait biped.",
    )
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", required=True)
    for name in COMMANDS:
        importlib.import_module(f"{__name__}.{name}").register(sub)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of the ``compass-dmoc`` console script."""
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        return int(args.func(args))
    except (UserError, ParameterError, OSError) as exc:  # OSError: an unreadable/unwritable path
        print(f"compass-dmoc {args.command}: error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("compass-dmoc: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
