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

#: Accepted physical parameters [kg, kg, m, m/s^2]: beyond these ratios the dynamics
#: overflow double precision.
PARAMETER_RANGES = {
    "mass_leg": (1e-3, 1e4),
    "mass_hip": (1e-3, 1e4),
    "leg_length": (1e-3, 1e3),
    "gravity": (1e-3, 1e3),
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


def add_parameter_arguments(parser: argparse.ArgumentParser, slope_help: str) -> None:
    """Add ``--mass-leg --mass-hip --leg-length --gravity --slope`` (defaults: the paper's).

    ``--slope`` defaults to None so that each command can choose its own (passive walkers
    need a downhill slope); read the values back with :func:`parameters_from_args`.
    """
    d = CompassParameters()
    group = parser.add_argument_group("physical parameters (the paper's by default)")
    group.add_argument("--mass-leg", type=float, default=d.mass_leg, metavar="KG", help="m")
    group.add_argument("--mass-hip", type=float, default=d.mass_hip, metavar="KG", help="M")
    group.add_argument("--leg-length", type=float, default=d.leg_length, metavar="M", help="l")
    group.add_argument("--gravity", type=float, default=d.gravity, metavar="MPS2", help="g")
    group.add_argument("--slope", type=float, default=None, metavar="RAD", help=slope_help)


def parameters_from_args(args: argparse.Namespace, slope: float) -> CompassParameters:
    """The :class:`CompassParameters` of :func:`add_parameter_arguments`'s options.

    Raises :class:`~compass_dmoc.parameters.ParameterError` or :class:`UserError` (exit
    code 2) for bad values or values outside :data:`PARAMETER_RANGES`.
    """
    params = CompassParameters(
        mass_leg=args.mass_leg,
        mass_hip=args.mass_hip,
        leg_length=args.leg_length,
        gravity=args.gravity,
        slope=slope,
    )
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
