"""The line search of one SQP iteration on the l1 merit function (:mod:`.merit`): the full
step, the second-order correction, the re-solves at a larger ``delta``
(``step_regularizations``), then Armijo backtracking."""

from __future__ import annotations

import math
import time
from dataclasses import dataclass
from typing import Any

from ..nlp import Array
from .evaluator import _abs_max, _finite
from .merit import _l1_infeasibility, _least_norm_correction, _merit, _powell_penalties
from .state import _Setup, _State
from .step import _StepQP, _Trial


@dataclass(frozen=True)
class _MeritTest:
    """Armijo's test on the l1 merit with penalty ``weights``: against the reference
    ``phi_ref`` (the current merit, or the largest recent one: ``nonmonotone``), the
    directional derivative ``dphi`` and a round-off allowance ``noise``."""

    weights: Any
    phi_ref: float
    dphi: float
    noise: float
    armijo: float

    def full_step(self, phi: float) -> bool:
        """Sufficient decrease of the full step (or its second-order correction)."""
        return phi <= self.phi_ref + self.armijo * min(self.dphi, 0.0) + self.noise

    def backtrack(self, phi: float, alpha: float) -> bool:
        """Sufficient decrease of the step of length ``alpha``."""
        return phi <= self.phi_ref + self.armijo * alpha * min(self.dphi, 0.0) + self.noise


@dataclass(frozen=True)
class _Search:
    """The accepted point (None when the line search failed), its step length ``alpha``,
    the QP step ``(d, y, zq)`` it was taken along and the number of re-solves."""

    accepted: dict[str, Any] | None
    alpha: float
    d: Array
    y: Array
    zq: Array
    rejections: int


def _merit_test(setup: _Setup, s: _State, trial: _Trial, infeas1: float, relax: bool) -> _MeritTest:
    """The penalty weights raised to the step's multipliers (``relax``: Powell's weights
    may also fall), and Armijo's test with them."""
    opts, pt = setup.opts, s.pt
    assert trial.step is not None
    d, y, zq = trial.step
    if opts.penalty == "powell":
        s.nu_vec = _powell_penalties(s.nu_vec, y, zq, opts, relax)
        weights: Any = s.nu_vec
    else:
        s.nu = max(
            s.nu,
            opts.penalty_margin * max(_abs_max(y), _abs_max(zq)),
        )
        weights = s.nu
    phi0 = _merit(pt, weights)
    # nonmonotone (watchdog-like) reference: the largest merit of the last iterates
    phi_ref = phi0
    if s.recent and s.viol <= opts.nonmonotone_below:
        phi_ref = max([phi0] + [_merit(p_, weights) for p_ in s.recent])
    penalty1 = trial.theta * (phi0 - pt["f"] if isinstance(weights, tuple) else s.nu * infeas1)
    dphi = float(pt["g"] @ d) - penalty1
    noise = 1e-14 * (1.0 + abs(phi0))
    return _MeritTest(weights, phi_ref, dphi, noise, opts.armijo)


def _second_order_correction(
    setup: _Setup, sub: _StepQP, trial: _Trial, point: dict[str, Any], test: _MeritTest
) -> dict[str, Any] | None:
    """The corrected full step ``x + d + p`` if it passes the test, else None: ``p`` from
    the QP with ``c(x) -> c(x + d) - J d`` (``soc_qp``) or least-norm ``J p = -c(x + d)``."""
    assert trial.step is not None
    d, y, zq = trial.step
    pt = sub.pt
    corr = None
    if setup.opts.soc_qp:
        # Fletcher's correction: the same QP with the constraints shifted by
        # their second-order error, c(x) -> c(x + d) - J d, bounds kept
        t0 = time.perf_counter()
        ok2, _, d2, _, _ = sub.qp.solve(
            trial.h_qp, pt["g"], pt["J"], pt["J"] @ d - point["c"], sub.c_in, sub.lo_d,
            sub.up_d, (d, y, zq),
        )  # fmt: skip
        sub.t_qp += time.perf_counter() - t0
        corr = d2 - d if ok2 and _finite(d2) else None
    else:
        corr = _least_norm_correction(pt["J"], point["c"])
    if corr is not None:
        soc = setup.ev.point(pt["x"] + d + corr)
        if _finite(soc["f"], soc["c"]) and test.full_step(_merit(soc, test.weights)):
            return soc
    return None


def _line_search(setup: _Setup, s: _State, sub: _StepQP, trial: _Trial) -> _Search:
    """Armijo on the l1 merit along ``trial``'s step; ``trial`` holds the step finally
    taken (a re-solve at a larger ``delta`` replaces its step, ``delta`` and Hessian)."""
    opts, pt = setup.opts, s.pt
    infeas1 = _l1_infeasibility(pt)
    rejections = 0
    while True:
        assert trial.step is not None
        d, y, zq = trial.step
        test = _merit_test(setup, s, trial, infeas1, rejections == 0)
        point = setup.ev.point(pt["x"] + d)
        phi_t = _merit(point, test.weights) if _finite(point["f"], point["c"]) else math.inf
        if test.full_step(phi_t):
            return _Search(point, 1.0, d, y, zq, rejections)
        if opts.second_order_correction and math.isfinite(phi_t):
            soc = _second_order_correction(setup, sub, trial, point, test)
            if soc is not None:
                return _Search(soc, 1.0, d, y, zq, rejections)
        infeas_t = _l1_infeasibility(point)
        if rejections < opts.step_regularizations and infeas_t <= max(infeas1, opts.tol_violation):
            # the objective's model, not the constraints', was wrong: a shorter step
            # in a better direction (W + delta I with a larger delta, as a trust
            # region would shrink) rather than a backtrack along this one
            rejections += 1
            new_step, _, new_delta, new_h = sub.solve(
                max(opts.delta_raise * trial.delta, opts.delta_reject_min), theta=trial.theta
            )
            if new_step is not None:
                trial.step, trial.delta, trial.h_qp = new_step, new_delta, new_h
                continue
        break
    accepted, alpha = _backtrack(setup, pt, d, test)
    return _Search(accepted, alpha, d, y, zq, rejections)


def _backtrack(
    setup: _Setup, pt: dict[str, Any], d: Array, test: _MeritTest
) -> tuple[dict[str, Any] | None, float]:
    """Armijo backtracking along ``d`` from ``alpha = backtrack``: ``(point, alpha)``,
    ``(None, alpha)`` when no step of ``max_backtracks`` passes."""
    opts = setup.opts
    alpha = opts.backtrack
    for _nb in range(1, opts.max_backtracks):
        point = setup.ev.point(pt["x"] + alpha * d)
        phi_t = _merit(point, test.weights) if _finite(point["f"], point["c"]) else math.inf
        if test.backtrack(phi_t, alpha):
            return point, alpha
        alpha *= opts.backtrack
    return None, alpha
