"""``compass-dmoc`` command line: one module per sub-command in this package.

Each sub-command module defines ``register(subparsers)``, which adds its parser and
sets ``func`` (taking the parsed arguments, returning an exit code). User errors
(bad parameters, missing files, no limit cycle found) raise :class:`UserError` or
:class:`~compass_dmoc.parameters.ParameterError` and end in a one-line message and
exit code 2, never a traceback.
"""

from __future__ import annotations

import argparse
import importlib
import sys
from collections.abc import Sequence

from ..parameters import ParameterError


class UserError(Exception):
    """An error the user can fix: the message says what was wrong and what was expected."""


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
    except (UserError, ParameterError, FileNotFoundError) as exc:
        print(f"compass-dmoc {args.command}: error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("compass-dmoc: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
