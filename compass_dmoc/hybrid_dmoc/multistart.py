"""Many starts and sweeps: :func:`multi_start` over seeded guesses through any
``concurrent.futures.Executor``, :func:`sweep_step_length` over the step-length floor
and :func:`plot_eta_sweep`."""

from __future__ import annotations

import math
import os
from collections.abc import Callable, Mapping, Sequence
from concurrent.futures import Executor, ProcessPoolExecutor
from dataclasses import dataclass, replace
from typing import Any

import numpy as np

from ..gait_file import Gait
from .optimize import OptimalGait, optimize_gait
from .seeds import controlled_symmetries_guess, crossing_shifted, linear_guess, passive_seed
from .settings import GaitRequestError, GaitSettings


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


def _run_start(task: tuple[GaitSettings, str, Gait, str, bool, int]) -> OptimalGait:
    settings, label, guess, formulation, validate, cap = task
    return optimize_gait(settings, guess, label, formulation, validate, max_iterations=cap)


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
    """

    optima: tuple[OptimalGait, ...]
    runs: tuple[OptimalGait, ...]
    seed: int
    starts: int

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
            "runs": start_table(self.runs, self.returned),
        }


def start_table(runs: Sequence[OptimalGait], returned: OptimalGait) -> list[dict[str, Any]]:
    """One row per start: its label, solver status, eta, whether it validated, its solver
    iterations and whether it is the gait ``returned`` (the same object)."""
    return [
        {
            "start": r.start_label,
            "status": r.solver.status,
            "eta": float(r.eta),
            "impact_loss_bound": float(r.impact_loss_bound),
            "valid": bool(r.valid),
            "iterations": int(r.solver.iterations),
            "returned": r is returned,
        }
        for r in runs
    ]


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
    """Optimize from :func:`initial_guesses` through ``executor`` (any
    ``concurrent.futures.Executor``: a process pool by default, or e.g. a Dask client's
    ``get_executor()``), each start's solves capped at ``max_iterations``, and return the
    distinct local optima sorted by eta. Results do not depend on the executor or on the
    completion order."""
    settings.check()
    guesses = initial_guesses(settings, starts, seed)
    tasks = [(settings, label, g, formulation, validate, int(max_iterations))
             for label, g in guesses]  # fmt: skip
    own = executor is None
    ex: Executor = (
        executor
        if executor is not None
        else ProcessPoolExecutor(max_workers=max(1, min(len(tasks), os.cpu_count() or 1)))
    )
    try:
        futures = [ex.submit(_run_start, t) for t in tasks]
        runs = []
        for k, fut in enumerate(futures):
            r = fut.result()
            runs.append(r)
            if progress is not None:
                progress(
                    f"start {k + 1}/{len(futures)} ({r.start_label}): {r.solver.status}, "
                    f"eta = {r.eta:.6f}, {'valid' if r.valid else 'not valid'}"
                )
    finally:
        if own:
            ex.shutdown()
    ok = sorted((r for r in runs if r.converged), key=lambda r: (r.eta, r.start_label))
    distinct: list[OptimalGait] = []
    for r in ok:
        if not any(same_optimum(r, d) for d in distinct):
            distinct.append(r)
    return MultiStartResult(tuple(distinct), tuple(runs), int(seed), int(starts))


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


def plot_eta_sweep(ax: Any, sweeps: Mapping[str, Sequence[SweepPoint | Mapping[str, Any]]]) -> Any:
    """eta against the step-length floor, per actuation: the lowest converged optimum's
    discrete eta (filled marker: validated, open: not), the continuous-time eta of its
    replayed torques (dotted), and its impact-loss lower bound (dashed); T / speed annotated.

    The points are :class:`SweepPoint` or their :meth:`SweepPoint.to_dict` (a sweep's JSON
    file, reloaded)."""
    for label, pts in sweeps.items():
        rows = [p.to_dict() if isinstance(p, SweepPoint) else dict(p) for p in pts]
        found = [(r["min_step_length_m"], r["lowest_converged"]) for r in rows]
        d = [x for x, o in found if o]
        opt = [o for _, o in found if o]
        eta = [o["eta"] for o in opt]
        (line,) = ax.plot(d, eta, "-", label=f"{label}: discrete eta (DMOC optimum)")
        c = line.get_color()
        for x, o in zip(d, opt, strict=True):
            ax.plot([x], [o["eta"]], "o", color=c, mfc=c if o["valid"] else "none")
            ax.annotate(f"T={o['step_time_s']:.2f}s\nv={o['speed_mps']:.2f}m/s", (x, o["eta"]),
                        fontsize=6, textcoords="offset points", xytext=(2, 4))  # fmt: skip
        rep = [o.get("eta_replay", math.nan) for o in opt]
        ax.plot(d, rep, "s:", color=c, ms=3, label=f"{label}: eta of the replayed torques")
        lb = [o["impact_loss_lower_bound"] for o in opt]
        ax.plot(d, lb, "--", color=c, label=f"{label}: impact-loss bound")
    ax.set_xlabel("step-length bound d_min [m]")
    ax.set_ylabel("specific cost of transport eta [1]")
    ax.legend(fontsize=7)
    ax.grid(True, alpha=0.3)
    return ax
