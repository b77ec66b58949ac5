"""``compass-dmoc reproduce``: run the paper's experiments and write the report.

Writes into ``--out`` (default ``results/``): ``report.md``, ``report.html`` (self-contained,
figures embedded), ``results.json`` (every number of the report, with units), ``figures/``
(PNG and SVG), ``gaits/`` (NPZ gait files) and ``animations/`` (GIF). Results of stages
whose settings and code did not change are taken from ``<out>/.cache/``; ``--no-cache``
recomputes everything. ``--quick`` runs every stage at a coarse setting (under a minute).
``--only STAGE[,STAGE...]`` runs those stages and the ones they need (their results, from
the cache or computed); the report then holds just those.
Exit code 0 if every stage ran (warnings, e.g. a solver that did not converge, are
printed and written into the report), 1 if a stage failed or was skipped.
"""

from __future__ import annotations

import argparse
import re
import sys
from typing import Any

from .. import reproduce
from . import HelpFormatter, UserError
from .progress import Progress, is_terminal

#: The line :func:`~compass_dmoc.reproduce.run_reproduce` logs when stage I of N starts.
STAGE_START = re.compile(r"stage (\d+)/(\d+): ")


def register(subparsers: Any) -> None:
    """Add the ``reproduce`` sub-command."""
    p = subparsers.add_parser(
        "reproduce",
        help="run the paper's experiments and write report.md / report.html / results.json",
        description=__doc__,
        formatter_class=HelpFormatter,
    )
    p.add_argument("--out", default="results", metavar="DIR", help="output directory")
    p.add_argument("--quick", action="store_true", help="coarse settings, under a minute")
    p.add_argument("--no-cache", action="store_true", help="recompute every stage")
    p.add_argument(
        "--only",
        action="extend",
        type=_stage_names,
        metavar="STAGE[,STAGE...]",
        help="run only these stages (and those they need); repeatable; stages: "
        + ", ".join(s.name for s in reproduce.registered_stages()),
    )
    p.add_argument("--quiet-solver", action="store_true", help="hide the SQP iteration logs")
    p.set_defaults(func=_run)


def _stage_names(text: str) -> list[str]:
    """``--only``'s argument: comma-separated names of registered stages."""
    names = [n.strip() for n in text.split(",") if n.strip()]
    known = [s.name for s in reproduce.registered_stages()]
    unknown = [n for n in names if n not in known]
    if unknown or not names:
        raise argparse.ArgumentTypeError(
            f"unknown stage {', '.join(map(repr, unknown)) or repr(text)}; stages: "
            + ", ".join(known)
        )
    return names


def _stage_counter(bar: Progress) -> Any:
    """A ``run_reproduce`` log that moves ``bar`` to the stages finished so far."""

    def log(message: str) -> None:
        start = STAGE_START.match(message)
        if start:
            bar.reached(int(start[1]) - 1, int(start[2]))
        bar(message)

    return log


def _run(args: argparse.Namespace) -> int:
    if not args.out:
        raise UserError("--out must name an output directory, got ''")
    # On a terminal, a bar over the stages; otherwise run_reproduce's own timed lines.
    with Progress("reproduce: ", unit="stage", counts=lambda _m: False) as bar:
        try:
            results = reproduce.run_reproduce(
                args.out,
                quick=args.quick,
                use_cache=not args.no_cache,
                only=args.only,
                verbose=not args.quiet_solver,
                log=_stage_counter(bar) if is_terminal(sys.stderr) else None,
            )
        except OSError as exc:
            raise UserError(str(exc)) from exc
        bar.reached(len(results["stages"]))
    for s in results["stages"]:
        for w in s.get("warnings", []):
            print(f"warning [{s['name']}]: {w}")
    bad = [s["name"] for s in results["stages"] if s["status"] != "ok"]
    if bad:
        print(f"compass-dmoc reproduce: stages not completed: {', '.join(bad)}")
        return 1
    print(f"report: {args.out}/report.md (and report.html, results.json)")
    return 0
