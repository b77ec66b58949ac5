"""Named gaits: a registry from a name to a function computing that gait as a :class:`Gait`.

The ROS 2 node (parameter ``gait``) and ``compass-dmoc export-bag`` accept these names
besides gait files. Built in:

* ``controlled-symmetries``: the limit cycle of the paper's controlled-symmetries walker
  (level ground, gamma = pi/50),
  :func:`compass_dmoc.control.symmetries.controlled_symmetries_limit_cycle`;
* ``passive``: the passive limit cycle down a slope of :data:`PASSIVE_SLOPE`,
  :func:`compass_dmoc.hybrid.limit_cycle.passive_limit_cycle`;
* ``optimal-full``: the fully actuated Simple Hybrid DMOC optimum (step length >= 0.35 m,
  N = 24, endpoint-power cost; validated: eta 0.00907, 0.00923 at 2N, 0.00920 for its
  replayed torques), shipped as ``compass_dmoc/data/optimal_full.npz`` because computing
  and validating it takes ~1 min. A DMOC gait lives on its own grid, so ``n_intervals``
  does not resample it;
* ``optimal-under``: the hip-only (underactuated) optimum on flat ground (step length >=
  0.37 m, the swing foot allowed 1 cm below the ground at a node, N = 60; validated: eta
  0.0184, 0.0175 at 2N, 0.0183 replayed), shipped as ``compass_dmoc/data/optimal_under.npz``
  from :func:`compass_dmoc.design.continuation.underactuated_optimum` (~5 min with validation).
  Its ankle torque is identically zero (actuation ``under``);
* ``optimal-under-strict``: the same with the swing foot at or above the ground at every
  node (T <= 1.5 s, |u_hip| <= 50 N m, heel strike at >= 0.1 m/s), from
  :func:`~compass_dmoc.design.continuation.underactuated_optimum_strict` (N = 60; validated: eta
  0.106): about 6x the cost of transport, because hip-only actuation must then pass both
  legs through the vertical together.

Each shipped file's ``meta`` holds its validation figures (``valid``, ``eta``, ``eta_2N``,
``eta_replay``); ``python scripts/regenerate_gaits.py`` recomputes all three.

Later modules add theirs with :func:`register_gait`. Gaits are computed when asked for
(nothing is computed at import).
"""

from __future__ import annotations

import os
from collections.abc import Callable
from pathlib import Path

from ..gait_file import Gait, GaitFileError
from ..parameters import PAPER_GAMMA, CompassParameters

#: A function ``n_intervals -> Gait``.
GaitFactory = Callable[[int], Gait]

#: Nodes per step of a gait computed from a continuous limit cycle.
DEFAULT_INTERVALS: int = 200

#: Ground slope of the built-in passive gait [rad]: pi/50, as ``compass-dmoc limit-cycle
#: --controller passive`` (the controlled-symmetries walker mimics this slope on flat ground).
PASSIVE_SLOPE: float = PAPER_GAMMA


class UnknownGaitError(ValueError):
    """A gait name that is not registered (the message lists the valid ones)."""


_REGISTRY: dict[str, tuple[str, GaitFactory]] = {}


def register_gait(name: str, factory: GaitFactory, description: str) -> None:
    """Register ``factory`` (``n_intervals -> Gait``) under ``name``; replaces an old entry."""
    if not name or name != name.strip():
        raise ValueError(f"gait name must be a non-empty word, got {name!r}")
    _REGISTRY[name] = (description, factory)


def gait_names() -> tuple[str, ...]:
    """Registered gait names, sorted."""
    return tuple(sorted(_REGISTRY))


def gait_descriptions() -> dict[str, str]:
    """``name -> one-line description`` of every registered gait."""
    return {name: _REGISTRY[name][0] for name in gait_names()}


def named_gait(name: str, n_intervals: int = DEFAULT_INTERVALS) -> Gait:
    """Compute the registered gait ``name`` on ``n_intervals`` intervals.

    Raises
    ------
    UnknownGaitError
        ``name`` is not registered; the message lists the valid names.
    """
    if name not in _REGISTRY:
        raise UnknownGaitError(
            f"unknown gait {name!r}; valid gait names: {', '.join(gait_names())}"
        )
    if n_intervals < 1:
        raise ValueError(f"n_intervals must be >= 1, got {n_intervals}")
    return _REGISTRY[name][1](n_intervals)


def load_gait(spec: str | os.PathLike[str], n_intervals: int = DEFAULT_INTERVALS) -> Gait:
    """A gait file path (an existing file, or a name ending in ``.npz``) or a gait name.

    Raises :class:`~compass_dmoc.gait_file.GaitFileError` for a missing or corrupt file
    and :class:`UnknownGaitError` for an unknown name.
    """
    text = os.fspath(spec)
    path = Path(text)
    if path.is_file() or path.suffix == ".npz" or os.sep in text:
        return Gait.load(path)
    if text not in _REGISTRY:
        raise UnknownGaitError(
            f"{text!r} is neither a gait file nor a gait name; "
            f"valid gait names: {', '.join(gait_names())}"
        )
    return named_gait(text, n_intervals)


def _controlled_symmetries(n_intervals: int) -> Gait:
    # the simulator (and scipy) is imported when a gait is computed: a shipped gait, and the
    # ROS node's start, need none of it
    from ..control.symmetries import controlled_symmetries_limit_cycle

    cycle = controlled_symmetries_limit_cycle(CompassParameters(), gamma=PAPER_GAMMA)
    return cycle.to_gait(n_intervals, "controlled-symmetries")


def _passive(n_intervals: int) -> Gait:
    from ..hybrid.limit_cycle import passive_limit_cycle  # as in _controlled_symmetries

    cycle = passive_limit_cycle(CompassParameters(slope=PASSIVE_SLOPE))
    return cycle.to_gait(n_intervals, "passive")


#: Gait files shipped with the package.
DATA_DIR: Path = Path(__file__).resolve().parents[1] / "data"


def _optimal_full(n_intervals: int) -> Gait:
    return Gait.load(DATA_DIR / "optimal_full.npz")


def _optimal_under(n_intervals: int) -> Gait:
    return Gait.load(DATA_DIR / "optimal_under.npz")


def _optimal_under_strict(n_intervals: int) -> Gait:
    return Gait.load(DATA_DIR / "optimal_under_strict.npz")


register_gait(
    "controlled-symmetries",
    _controlled_symmetries,
    "limit cycle of the paper's controlled-symmetries walker (level ground, gamma = pi/50)",
)
register_gait(
    "passive",
    _passive,
    "passive limit cycle down a slope of pi/50 rad (no torques)",
)
register_gait(
    "optimal-full",
    _optimal_full,
    "fully actuated minimum cost-of-transport gait, step >= 0.35 m (DMOC, N = 24)",
)
register_gait(
    "optimal-under",
    _optimal_under,
    "hip-only minimum cost-of-transport gait, step >= 0.37 m, 1 cm scuff allowed (DMOC, N = 60)",
)
register_gait(
    "optimal-under-strict",
    _optimal_under_strict,
    "hip-only minimum cost-of-transport gait, step >= 0.37 m, foot never below the "
    "ground at a node (DMOC, N = 60)",
)

__all__ = [
    "DATA_DIR",
    "DEFAULT_INTERVALS",
    "PASSIVE_SLOPE",
    "GaitFactory",
    "GaitFileError",
    "UnknownGaitError",
    "gait_descriptions",
    "gait_names",
    "load_gait",
    "named_gait",
    "register_gait",
]
