"""Many starts and sweeps: :func:`multi_start` over seeded guesses and continuations
(:class:`Continuation`) through any ``concurrent.futures.Executor``,
:func:`sweep_step_length` over the step-length floor and :func:`plot_eta_sweep`."""

from __future__ import annotations

import math
import os
import statistics
import time
from collections.abc import Callable, Sequence
from concurrent.futures import Executor, ProcessPoolExecutor
from dataclasses import dataclass, replace
from typing import Any

import numpy as np

from ..gait_file import Gait
from ..ocp.settings import GaitRequestError, GaitSettings
from .optimize import OptimalGait, optimize_gait, solve_one_shot
from .seeds import (
    controlled_symmetries_guess,
    crossing_shifted,
    inside_step_time,
    linear_guess,
    passive_seed,
)


def initial_guesses(settings: GaitSettings, count: int, seed: int = 0) -> list[tuple[str, Gait]]:
    """``count`` seeded initial guesses: the controlled-symmetries gait, the straight line
    between its boundary states, then in turn time-scaled (T x U(0.8, 1.6)), amplitude-scaled
    (angles, rates and torques x U(0.7, 1.1)) and perturbed (smooth noise of 0.02 rad on the
    path, 0.1 rad/s on the boundary rates, 3 N m on the torques) copies. A hip-only request
    also draws, every fourth guess, the passive walker of a downhill slope U(0.01, 0.035)
    rad placed on the target ground (:func:`passive_seed`): an exact zero-torque periodic
    orbit, in another basin of the hip-only NLP than the controlled-symmetries gait. With
    the strict clearance (``scuff_depth = 0``) a hip-only request also draws, every fifth
    guess, the controlled-symmetries gait with its legs crossing at U(0.25, 0.45) of the step
    (:func:`crossing_shifted`; its own crossing is at 0.40): the half-planes of the clearance
    fix that node, and the optimum depends on it (measured, N = 30, 100 N m: eta 0.279 / 0.109 /
    0.119 / 0.189 with the crossing after node 6 / 9 / 12 / 15; none validated: at node 9
    the replay ends 0.14 away and the 2N re-solve lands at 0.49).
    Reproducible from ``seed`` (NumPy's default generator)."""
    if count < 1:
        raise GaitRequestError(f"the number of starts must be >= 1, got {count}")
    cs = controlled_symmetries_guess(settings.params)
    rng = np.random.default_rng(seed)
    out: list[tuple[str, Gait]] = [("controlled-symmetries", cs)]
    if count > 1:
        out.append(("linear", linear_guess(cs)))
    kinds: tuple[str, ...] = ("time-scaled", "amplitude-scaled", "perturbed")
    if settings.actuation == "under":
        kinds = ("passive", *kinds)
        if settings.bounds.foot_clearance and settings.bounds.scuff_depth == 0.0:
            kinds = ("crossing-shifted", *kinds)
    i = 0
    while len(out) < count:
        kind = kinds[i % len(kinds)]
        i += 1
        if kind == "crossing-shifted":
            g = crossing_shifted(cs, float(rng.uniform(0.25, 0.45)))
        elif kind == "passive":
            slope = float(rng.uniform(0.01, 0.035))
            g = passive_seed(settings.params, settings.params.slope + slope)
            g = Gait(f"passive (slope {slope:.4f} rad)", g.time, g.q, g.dq, g.u, g.actuation,
                     g.params, dict(g.meta))  # fmt: skip
        elif kind == "time-scaled":
            f = float(rng.uniform(0.8, 1.6))
            g = Gait(f"{kind} x{f:.3f}", cs.time * f, cs.q, cs.dq / f, cs.u, cs.actuation,
                     cs.params)  # fmt: skip
        elif kind == "amplitude-scaled":
            a = float(rng.uniform(0.7, 1.1))
            g = Gait(f"{kind} x{a:.3f}", cs.time, cs.q * a, cs.dq * a, cs.u * a, cs.actuation,
                     cs.params)  # fmt: skip
        else:
            s = cs.time / cs.step_time
            bump = np.sin(np.pi * s)[:, None]
            q = (
                cs.q
                + 0.02
                * bump
                * rng.standard_normal(2)
                * np.sin(np.pi * rng.integers(1, 4) * s)[:, None]
            )
            dq = cs.dq.copy()
            dq[[0, -1]] += 0.1 * rng.standard_normal((2, 2))
            u = cs.u + 3.0 * rng.standard_normal(cs.u.shape[1]) * bump
            g = Gait(f"{kind} #{i}", cs.time, q, dq, u, cs.actuation, cs.params)
        out.append((g.name, g))
    return out


#: Iteration cap of one start's N-interval solve: a start that has not converged by then is
#: recorded as such (and not validated: no 2N re-solve), and the search goes on.
START_ITERATIONS: int = 400

#: What a :class:`Continuation` may vary: two bounds of :class:`GaitBounds` [m] and the grid.
CONTINUATION_PARAMETERS: tuple[str, ...] = ("scuff_depth", "min_step_length", "intervals")


@dataclass(frozen=True)
class Continuation:
    """A start that solves easier problems first: the request with ``parameter`` (one of
    :data:`CONTINUATION_PARAMETERS`) set to each of ``values`` in turn, each solve
    warm-started from the last converged optimum (its step time moved inside the bounds,
    :func:`inside_step_time`); the request itself is then solved from the last one
    (:func:`continued_guess`). A problem of the path that does not converge is skipped:
    the next one starts from the last optimum that did.

    Attributes
    ----------
    parameter : "scuff_depth" [m], "min_step_length" [m] (the ceiling raised to it if
        needed) or "intervals" (N)
    values : the path, in the order solved (the request's own value is not in it)
    """

    parameter: str
    values: tuple[float, ...]

    def __post_init__(self) -> None:
        if self.parameter not in CONTINUATION_PARAMETERS:
            raise GaitRequestError(
                f"a continuation varies one of {CONTINUATION_PARAMETERS}, got {self.parameter!r}"
            )
        if not self.values or not all(math.isfinite(v) for v in self.values):
            raise GaitRequestError(f"a continuation needs finite values, got {self.values!r}")

    def settings_at(self, settings: GaitSettings, value: float) -> GaitSettings:
        """``settings`` with the parameter at ``value``."""
        if self.parameter == "intervals":
            return settings.with_(intervals=int(value))
        v, b = float(value), settings.bounds
        if self.parameter == "scuff_depth":
            return settings.with_(bounds=replace(b, scuff_depth=v))
        top = max(b.max_step_length, v)
        return settings.with_(bounds=replace(b, min_step_length=v, max_step_length=top))

    def describe(self) -> str:
        """E.g. ``"scuff_depth 0.01 -> 0.003"``."""
        return f"{self.parameter} " + " -> ".join(f"{v:g}" for v in self.values)


def continued_guess(
    settings: GaitSettings,
    guess: Gait,
    continuation: Continuation,
    max_iterations: int = START_ITERATIONS,
) -> tuple[Gait, int, list[dict[str, Any]]]:
    """Walk ``continuation`` from ``guess``: each problem of the path (``settings`` with the
    parameter at one of its values, :meth:`Continuation.settings_at`) solved by
    :func:`solve_one_shot` with our SQP (capped at ``max_iterations``) from the last
    converged optimum.

    Returns the last converged optimum (``guess`` if none converged), the iterations of all
    the path's solves and one row per solve (value, status, eta, iterations)."""
    g, iterations, rows = guess, 0, []
    for value in continuation.values:
        st = continuation.settings_at(settings, value)
        st.check()
        # our SQP alone: a path problem it does not solve is skipped, not finished by
        # trust-constr at many times the cost
        prob, z, rep = solve_one_shot(st, inside_step_time(g, st.bounds), "continuation",
                                      max_iterations=max_iterations, method="sqp")  # fmt: skip
        iterations += rep.iterations
        eta = float(prob.objective(z))
        rows.append({continuation.parameter: value, "status": rep.status, "eta": eta,
                     "iterations": int(rep.iterations)})  # fmt: skip
        if rep.status == "converged":
            g = prob.to_gait(z)
    return g, iterations, rows


@dataclass(frozen=True)
class SearchStart:
    """One start of a search: a label, an initial guess and, optionally, the continuation
    walked from it before the request's own solve."""

    label: str
    guess: Gait
    continuation: Continuation | None = None


def continuation_starts(settings: GaitSettings) -> list[SearchStart]:
    """The continuation starts of a request (:func:`search_starts`), each from the
    controlled-symmetries gait: with the strict clearance (``scuff_depth = 0``) a hip-only
    request first solves the same problem on ``N/2`` intervals.

    Measured (hip only, strict clearance, N = 30, 100 N m, d >= 0.37 m, machine at load
    5-20): from the N = 15 optimum (eta 0.168, 22 iterations) the N = 30 solve reaches
    eta 0.11864 (4.5x its impact-loss bound 0.0266; 2N 0.1121, 5.5 %; the replay ends 0.31
    away: not validated), the optimum of the default command (eta 0.119), in 59 iterations
    in all, 29 s of CPU with the validation; the default command from the seed itself
    reaches the same optimum in 22 iterations, 16 s of CPU with the validation (ProxQP's
    inner budget of 12, :data:`~compass_dmoc.design.nlp.GAIT_SQP_OPTIONS`; with
    30 it had not finished after 18 min). From N = 10 the same optimum, 64 s. The
    1 cm scuff optimum (eta 0.0218) as a start crosses its legs at node 7 and ends at
    0.286; the other starts of the search (seed 0) end at 0.189 (linear), 0.101 (legs
    crossing at 0.377 T: 2N 0.163, replay 0.41 away) and 0.136 (passive walker): no strict
    optimum found validates.
    """
    out: list[SearchStart] = []
    b = settings.bounds
    if settings.actuation == "under" and b.foot_clearance and b.scuff_depth == 0.0:
        coarse = settings.intervals // 2
        if coarse >= 4:
            cont = Continuation("intervals", (float(coarse),))
            out.append(SearchStart(f"controlled-symmetries via N = {coarse}",
                                   controlled_symmetries_guess(settings.params), cont))  # fmt: skip
    return out


def search_starts(settings: GaitSettings, count: int, seed: int = 0) -> list[SearchStart]:
    """The ``count`` starts of :func:`multi_start`: the controlled-symmetries gait, then the
    request's continuations (:func:`continuation_starts`), then the rest of
    :func:`initial_guesses` (same ``seed``)."""
    guesses = [SearchStart(label, g) for label, g in initial_guesses(settings, count, seed)]
    return (guesses[:1] + continuation_starts(settings) + guesses[1:])[:count]


def _run_start(
    task: tuple[GaitSettings, SearchStart, str, bool, int],
) -> tuple[OptimalGait, float]:
    """One start in a worker: its optimum (the solver report's iterations include the
    continuation's) and the worker's CPU time for it [s]."""
    settings, start, formulation, validate, cap = task
    cpu0 = time.process_time()
    guess, before = start.guess, 0
    rows: list[dict[str, Any]] = []
    if start.continuation is not None:
        guess, before, rows = continued_guess(settings, guess, start.continuation, cap)
    r = optimize_gait(settings, guess, start.label, formulation, validate, max_iterations=cap)
    if start.continuation is not None:
        rep = r.solver
        path = ", ".join(str(row["status"]) for row in rows)
        r = replace(r, solver=replace(rep, iterations=rep.iterations + before,
                                      message=f"{rep.message} (after the continuation "
                                      f"{start.continuation.describe()}: {path})"))  # fmt: skip
    return r, time.process_time() - cpu0


def same_optimum(a: OptimalGait, b: OptimalGait, tol: float = 1e-5) -> bool:
    """Two optima are one when eta, T and the end state agree to ``tol`` (relative for eta)."""
    return (
        abs(a.eta - b.eta) <= tol * max(abs(a.eta), 1e-12)
        and abs(a.step_time - b.step_time) <= 10 * tol
        and float(np.max(np.abs(a.end_state - b.end_state))) <= 10 * tol
    )


@dataclass(frozen=True)
class MultiStartResult:
    """All starts and the distinct local optima.

    Attributes
    ----------
    optima : distinct converged optima sorted by eta (validated or not; see ``valid``)
    runs : one OptimalGait per start, in start order
    seed, starts : how the guesses were drawn
    cpu_times : s, the CPU time of each start (its continuation, solve and validation) in
        the process that ran it, in start order
    """

    optima: tuple[OptimalGait, ...]
    runs: tuple[OptimalGait, ...]
    seed: int
    starts: int
    cpu_times: tuple[float, ...] = ()

    @property
    def best_valid(self) -> OptimalGait | None:
        """The validated optimum with the lowest eta, or None."""
        return next((o for o in self.optima if o.valid), None)

    @property
    def returned(self) -> OptimalGait:
        """What a search answers with: :attr:`best_valid`, else the converged optimum with the
        lowest eta, else the first start's result."""
        return self.best_valid or (self.optima[0] if self.optima else self.runs[0])

    def to_dict(self) -> dict[str, Any]:
        best = self.best_valid
        return {
            "seed": self.seed,
            "starts": self.starts,
            "best_valid": None if best is None else best.to_dict(),
            "optima": [o.to_dict() for o in self.optima],
            "runs": start_table(self.runs, self.returned, self.cpu_times),
            "distribution": optima_distribution(self.runs),
        }


def start_table(
    runs: Sequence[OptimalGait], returned: OptimalGait, cpu_times: Sequence[float] = ()
) -> list[dict[str, Any]]:
    """One row per start: its label, solver status, eta, impact-loss bound, eta at 2N and
    of the replay, whether it validated, its solver iterations (with its continuation's),
    its CPU time [s] if known and whether it is the gait ``returned`` (the same object)."""
    rows = []
    for i, r in enumerate(runs):
        v = r.validation
        rows.append({
            "start": r.start_label,
            "status": r.solver.status,
            "eta": float(r.eta),
            "impact_loss_bound": float(r.impact_loss_bound),
            "eta_2N": None if v is None else float(v.eta_2N),
            "eta_replay": None if v is None else float(v.eta_replay),
            "valid": bool(r.valid),
            "iterations": int(r.solver.iterations),
            "cpu_s": float(cpu_times[i]) if i < len(cpu_times) else None,
            "returned": r is returned,
        })  # fmt: skip
    return rows


def _group_optima(runs: Sequence[OptimalGait]) -> list[list[OptimalGait]]:
    """The converged runs grouped by local optimum (:func:`same_optimum` with the group's
    first, lowest-eta member), groups sorted by eta."""
    ok = sorted((r for r in runs if r.converged), key=lambda r: (r.eta, r.start_label))
    groups: list[list[OptimalGait]] = []
    for r in ok:
        home = next((g for g in groups if same_optimum(r, g[0])), None)
        if home is None:
            groups.append([r])
        else:
            home.append(r)
    return groups


def optima_distribution(runs: Sequence[OptimalGait]) -> dict[str, Any]:
    """The distinct local optima the starts ``runs`` reached (:func:`same_optimum`), sorted by
    eta: each with eta, its impact-loss bound and their ratio, T [s], d [m], whether it
    validated (and why not) and the starts that reached it; with the counts of starts
    (converged, validated) and the lowest, median and highest eta of the distinct optima."""
    groups = _group_optima(runs)
    etas = [g[0].eta for g in groups]
    valid = [g[0].eta for g in groups if g[0].valid]
    return {
        "starts": len(runs),
        "converged_starts": sum(len(g) for g in groups),
        "valid_starts": sum(bool(r.valid) for r in runs),
        "distinct_optima": [
            {
                "eta": float(g[0].eta),
                "impact_loss_bound": float(g[0].impact_loss_bound),
                "eta_over_bound": float(g[0].eta / g[0].impact_loss_bound)
                if g[0].impact_loss_bound > 0.0
                else math.nan,
                "step_time_s": float(g[0].step_time),
                "step_length_m": float(g[0].step_length),
                "valid": bool(g[0].valid),
                "reasons": [] if g[0].validation is None else list(g[0].validation.reasons),
                "starts": [r.start_label for r in g],
            }
            for g in groups
        ],
        "eta_min": min(etas) if etas else None,
        "eta_median": float(statistics.median(etas)) if etas else None,
        "eta_max": max(etas) if etas else None,
        "eta_min_valid": min(valid) if valid else None,
    }


def multi_start(
    settings: GaitSettings,
    starts: int = 4,
    seed: int = 0,
    executor: Executor | None = None,
    formulation: str = "one-shot",
    validate: bool = True,
    progress: Callable[[str], None] | None = None,
    max_iterations: int = START_ITERATIONS,
) -> MultiStartResult:
    """Optimize from the starts of :func:`search_starts` through ``executor`` (any
    ``concurrent.futures.Executor``: a process pool by default, or e.g. a Dask client's
    ``get_executor()``), each start's solves capped at ``max_iterations``, and return the
    distinct local optima sorted by eta. Results do not depend on the executor or on the
    completion order."""
    settings.check()
    plan = search_starts(settings, starts, seed)
    tasks = [(settings, st, formulation, validate, int(max_iterations)) for st in plan]
    own = executor is None
    ex: Executor = (
        executor
        if executor is not None
        else ProcessPoolExecutor(max_workers=max(1, min(len(tasks), os.cpu_count() or 1)))
    )
    try:
        futures = [ex.submit(_run_start, t) for t in tasks]
        runs, cpu = [], []
        for k, fut in enumerate(futures):
            r, c = fut.result()
            runs.append(r)
            cpu.append(c)
            if progress is not None:
                progress(
                    f"start {k + 1}/{len(futures)} ({r.start_label}): {r.solver.status}, "
                    f"eta = {r.eta:.6f}, {'valid' if r.valid else 'not valid'}"
                )
    finally:
        if own:
            ex.shutdown()
    distinct = [g[0] for g in _group_optima(runs)]
    return MultiStartResult(tuple(distinct), tuple(runs), int(seed), int(starts), tuple(cpu))


# ============================================================================================
# Sweep over the step-length floor
# ============================================================================================
@dataclass(frozen=True)
class SweepPoint:
    """Lowest validated eta at one step-length floor.

    The dictionary of :meth:`to_dict` adds eta, step length [m], step time [s], speed
    [m/s] and the impact-loss bound (1) of ``best`` (NaN without one).

    Attributes
    ----------
    min_step_length : m, the bound
    best : the validated optimum with the lowest eta, or None
    optima : number of distinct local optima found
    lowest : the converged optimum with the lowest eta, validated or not
    """

    min_step_length: float
    best: OptimalGait | None
    optima: int
    lowest: OptimalGait | None = None

    def to_dict(self) -> dict[str, Any]:
        b = self.best
        low = self.lowest or self.best
        nan = float("nan")
        return {
            "lowest_converged": None
            if low is None
            else {
                "eta": low.eta,
                "step_time_s": low.step_time,
                "speed_mps": low.speed,
                "impact_loss_lower_bound": low.impact_loss_bound,
                "valid": low.valid,
                "reasons": [] if low.validation is None else list(low.validation.reasons),
                "eta_replay": math.nan if low.validation is None else low.validation.eta_replay,
            },
            "min_step_length_m": self.min_step_length,
            "eta": b.eta if b else nan,
            "step_length_m": b.step_length if b else nan,
            "step_time_s": b.step_time if b else nan,
            "speed_mps": b.speed if b else nan,
            "impact_loss_lower_bound": b.impact_loss_bound if b else nan,
            "distinct_optima": self.optima,
            "valid_found": b is not None,
        }


def sweep_step_length(
    settings: GaitSettings,
    lengths: Sequence[float],
    starts: int = 2,
    seed: int = 0,
    executor: Executor | None = None,
    progress: Callable[[str], None] | None = None,
) -> list[SweepPoint]:
    """For each step-length floor, a multi-start search; the lowest validated eta."""
    out = []
    for d in lengths:
        bnd = replace(settings.bounds, min_step_length=float(d),
                      max_step_length=max(settings.bounds.max_step_length, float(d)))  # fmt: skip
        res = multi_start(settings.with_(bounds=bnd), starts, seed, executor)
        low = res.optima[0] if res.optima else None
        out.append(SweepPoint(float(d), res.best_valid, len(res.optima), low))
        if progress is not None:
            b = res.best_valid
            why = ""
            if b is None and low is not None and low.validation is not None:
                why = f" (lowest eta {low.eta:.6f}: " + "; ".join(low.validation.reasons) + ")"
            progress(
                f"d_min = {d:.3f} m: "
                + (f"eta = {b.eta:.6f}, T = {b.step_time:.3f} s" if b else "no validated gait")
                + why
            )
    return out
