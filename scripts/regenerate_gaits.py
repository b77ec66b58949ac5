"""Recompute the optimal gaits shipped in ``compass_dmoc/data/`` and write them atomically.

Usage: ``python scripts/regenerate_gaits.py [optimal-full] [optimal-under]
[optimal-under-strict]`` (all three by default; about 1, 5 and 2 minutes on 2 cores).

Each file is the production path's result (:func:`compass_dmoc.design.optimize.optimize_gait`,
:func:`~compass_dmoc.design.continuation.underactuated_optimum`,
:func:`~compass_dmoc.design.continuation.underactuated_optimum_strict`) with its validation
figures in ``meta`` (``valid``, ``eta``, ``eta_2N``, ``eta_replay``); a gait that fails
validation is written all the same, marked ``valid = False``, and the script exits 1.
"""

from __future__ import annotations

import dataclasses
import sys
import time
from collections.abc import Callable

from compass_dmoc.design import (
    OptimalGait,
    optimize_gait,
    underactuated_optimum,
    underactuated_optimum_strict,
)
from compass_dmoc.gaits.registry import DATA_DIR
from compass_dmoc.ocp import GaitSettings

PRODUCERS: dict[str, tuple[str, Callable[[], OptimalGait]]] = {
    "optimal-full": (
        "optimal_full.npz",
        lambda: optimize_gait(GaitSettings(actuation="full", intervals=24)),
    ),
    "optimal-under": ("optimal_under.npz", underactuated_optimum),
    "optimal-under-strict": ("optimal_under_strict.npz", underactuated_optimum_strict),
}


def main(names: list[str]) -> int:
    unknown = [n for n in names if n not in PRODUCERS]
    if unknown:
        print(f"unknown gait(s) {unknown}; expected some of {list(PRODUCERS)}", file=sys.stderr)
        return 2
    ok = True
    for name in names or list(PRODUCERS):
        fname, produce = PRODUCERS[name]
        print(f"{name}: optimizing and validating ...", file=sys.stderr, flush=True)
        t0 = time.perf_counter()
        opt = produce()
        v = opt.validation
        # The file carries the name it is registered under (the producers name their
        # gaits after the actuation only).
        path = dataclasses.replace(opt.gait, name=name).save(DATA_DIR / fname)
        print(
            f"{name}: eta {opt.eta:.5f}, eta(2N) {v.eta_2N if v else float('nan'):.5f}, "
            f"replayed {v.eta_replay if v else float('nan'):.5f}, valid {opt.valid} "
            f"{'' if opt.valid else (v.reasons if v else opt.solver.status)}; "
            f"{time.perf_counter() - t0:.0f} s -> {path}",
            flush=True,
        )
        ok = ok and opt.valid
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
