r"""Basin slices of a closed loop's limit cycle (and the two-dimensional slice of the
figure).

Basin slices (:func:`basin_radii`)
    Along each direction ``e`` of the section coordinates ``z = (theta_s, dtheta_s,
    dtheta_ns)`` (both signs), the largest ``r`` such that the walker started at the
    post-impact state ``chart(z* + r e)`` converges back to ``x*``; bisection on ``r``
    over simulated steps (the basin is assumed star-shaped along ``e``: the answer is the
    first failure found by bisection, a lower estimate where it is not). A perturbation
    of ``theta_s`` on the section moves ``theta_ns = -2 slope - theta_s`` with it (the
    inter-leg angle changes).
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from concurrent.futures import Executor
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from ..hybrid import SimpleHybridSystem
from ..hybrid.system import Controller
from ..parallel import Job, run_jobs
from .floquet import WALK_RTOL, run_steps

Array = NDArray[Any]


@dataclass
class BasinSlice:
    """Largest converging perturbation along one direction of the section.

    Attributes
    ----------
    coordinate : name of the section coordinate perturbed
    sign : +1 or -1
    radius : largest converging perturbation found [rad or rad/s]
    unit : "rad" or "rad/s"
    at_limit : True if the walker still converged at ``r_max`` (radius is a lower bound)
    first_failure : smallest failing perturbation found (inf if none)
    failure_status : status of the run at ``first_failure``
    """

    coordinate: str
    sign: int
    radius: float
    unit: str
    at_limit: bool
    first_failure: float
    failure_status: str

    def to_dict(self) -> dict[str, Any]:
        return {
            "coordinate": self.coordinate,
            "sign": self.sign,
            "radius": self.radius,
            "unit": self.unit,
            "at_limit": self.at_limit,
            "first_failure": self.first_failure if math.isfinite(self.first_failure) else None,
            "failure_status": self.failure_status,
        }


def bisect_radius(
    converges: Callable[[float], tuple[bool, str]], r_max: float, iterations: int
) -> tuple[float, float, bool, str]:
    """``(largest converging r, smallest failing r, converged at r_max, failure status)``."""
    ok, status = converges(r_max)
    if ok:
        return r_max, math.inf, True, ""
    lo, hi, fail_status = 0.0, r_max, status
    for _ in range(iterations):
        mid = 0.5 * (lo + hi)
        ok, status = converges(mid)
        if ok:
            lo = mid
        else:
            hi, fail_status = mid, status
    return lo, hi, False, fail_status


def basin_radii(
    system: SimpleHybridSystem,
    controller: Controller,
    x_star: ArrayLike,
    *,
    coordinates: Sequence[str] | None = None,
    r_max: float | dict[str, float] | None = None,
    iterations: int = 8,
    n_steps: int = 25,
    rtol: float = WALK_RTOL,
    executor: Executor | None = None,
    linearization: ArrayLike | None = None,
) -> list[BasinSlice]:
    """Basin slices along ``coordinates`` (default all three section coordinates), both signs.

    ``r_max`` [rad or rad/s]: the largest perturbation tried (default 0.6 rad for
    ``theta_s``, 4 rad/s for the rates); bisection with ``iterations`` halvings gives the
    radius to ``r_max / 2^iterations``. ``rtol``: ODE tolerance of the walks;
    ``linearization``: ``DP_z`` at ``x*`` for the early verdicts of :func:`run_steps`. Each
    slice is one job on ``executor`` (:mod:`compass_dmoc.parallel`; None: in this process).
    """
    jobs = basin_jobs(
        system, controller, x_star, coordinates, r_max, iterations, n_steps, rtol, linearization
    )
    return list(run_jobs(executor, jobs))


def basin_jobs(
    system: SimpleHybridSystem,
    controller: Controller,
    x_star: ArrayLike,
    coordinates: Sequence[str] | None,
    r_max: float | dict[str, float] | None,
    iterations: int,
    n_steps: int,
    rtol: float,
    linearization: ArrayLike | None = None,
) -> list[Job]:
    """One :func:`basin_slice` job per coordinate and sign (the order of the slices)."""
    section = system.section
    assert section is not None
    xs = np.asarray(x_star, dtype=float)
    names = section.coordinate_names
    chosen = tuple(coordinates) if coordinates is not None else names
    defaults = {n: (0.6 if not n.startswith("d") else 4.0) for n in names}
    if isinstance(r_max, dict):
        defaults.update(r_max)
    elif r_max is not None:
        defaults = {n: float(r_max) for n in names}
    jobs: list[Job] = []
    for name in chosen:
        if name not in names:
            raise ValueError(f"unknown section coordinate {name!r}; valid: {names}")
        for sign in (1, -1):
            args = (system, controller, xs, name, sign, defaults[name], iterations, n_steps, rtol,
                    linearization)  # fmt: skip
            jobs.append((basin_slice, args))
    return jobs


def basin_slice(
    system: SimpleHybridSystem,
    controller: Controller,
    x_star: ArrayLike,
    coordinate: str,
    sign: int,
    r_max: float,
    iterations: int = 8,
    n_steps: int = 25,
    rtol: float = WALK_RTOL,
    linearization: ArrayLike | None = None,
) -> BasinSlice:
    """The basin slice along ``sign`` times the section coordinate ``coordinate``
    (bisection on ``[0, r_max]``, see :func:`basin_radii`)."""
    section = system.section
    assert section is not None
    xs = np.asarray(x_star, dtype=float)
    zs = section.coordinates(xs)
    j = section.coordinate_names.index(coordinate)

    def converges(r: float) -> tuple[bool, str]:
        z = zs.copy()
        z[j] += sign * r
        run = run_steps(
            system, controller, section.chart(z), xs, n_steps=n_steps, rtol=rtol,
            linearization=linearization,
        )  # fmt: skip
        return run.converged, run.status

    radius, fail, at_limit, status = bisect_radius(converges, r_max, iterations)
    unit = "rad/s" if coordinate.startswith("d") else "rad"
    return BasinSlice(coordinate, sign, radius, unit, at_limit, fail, status)


@dataclass
class BasinGrid:
    """Convergence on a grid of perturbations of two section coordinates.

    Attributes
    ----------
    coordinates : (name_a, name_b)
    offsets_a, offsets_b : (n_a,), (n_b,) perturbations [rad or rad/s]
    converged : (n_b, n_a) bool
    steps : (n_b, n_a) impacts walked before the verdict
    """

    coordinates: tuple[str, str]
    offsets_a: Array
    offsets_b: Array
    converged: Array
    steps: Array


def basin_grid(
    system: SimpleHybridSystem,
    controller: Controller,
    x_star: ArrayLike,
    *,
    coordinates: tuple[str, str] = ("theta_s", "dtheta_ns"),
    extent: tuple[float, float] = (0.3, 1.5),
    n: int = 11,
    n_steps: int = 25,
    progress: Callable[[str], None] | None = None,
) -> BasinGrid:
    """Converge-or-not on an ``n x n`` grid of post-impact perturbations
    ``z* + (a e_a + b e_b)``, ``|a| <= extent[0]``, ``|b| <= extent[1]``."""
    section = system.section
    assert section is not None
    xs = np.asarray(x_star, dtype=float)
    zs = section.coordinates(xs)
    names = section.coordinate_names
    ja, jb = names.index(coordinates[0]), names.index(coordinates[1])
    oa = np.linspace(-extent[0], extent[0], n)
    ob = np.linspace(-extent[1], extent[1], n)
    conv = np.zeros((n, n), dtype=bool)
    steps = np.zeros((n, n), dtype=int)
    for i, b in enumerate(ob):
        for k, a in enumerate(oa):
            z = zs.copy()
            z[ja] += a
            z[jb] += b
            run = run_steps(system, controller, section.chart(z), xs, n_steps=n_steps)
            conv[i, k], steps[i, k] = run.converged, run.steps
        if progress is not None:
            progress(f"  basin grid row {i + 1}/{n}")
    return BasinGrid((coordinates[0], coordinates[1]), oa, ob, conv, steps)
