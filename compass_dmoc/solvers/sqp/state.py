"""What one run of :func:`~compass_dmoc.solvers.sqp.solve_sqp` holds: the fixed set-up
(:class:`_Setup`: the problem, its inequality rows, the evaluator and the QP) and the
iteration's state (:class:`_State`), with the best iterate (:class:`_BestIterate`) and the
reported one (:class:`_Iterate`)."""

from __future__ import annotations

import math
import sys
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import scipy.sparse as sp
from numpy.typing import NDArray

from ..nlp import NLP, Array, linear_inequalities
from .evaluator import _abs_max, _Evaluator, _nonneg_max, _transpose_product
from .options import SQPOptions, SQPResult
from .qp import _QP


@dataclass(frozen=True)
class _Rows:
    """The linear inequality rows ``lo <= C x <= up`` of the QPs: the problem's own (the
    first ``n_lin``), then one per variable with a finite bound (the variables ``bidx``)."""

    c: sp.csc_matrix | None
    lo: Array
    up: Array
    n_lin: int
    bidx: NDArray[np.int64]

    @property
    def m(self) -> int:
        """Number of rows ``m_in``."""
        return int(self.lo.size)


def _inequality_rows(problem: NLP, lb: Array, ub: Array, n: int) -> _Rows:
    """The problem's linear inequality rows, then the finite variable bounds."""
    bidx = np.flatnonzero(np.isfinite(lb) | np.isfinite(ub))
    blocks, lows, ups = [], [], []
    lin = linear_inequalities(problem)
    n_lin = 0
    if lin is not None:
        blocks.append(sp.csc_matrix(lin[0]))
        lows.append(np.asarray(lin[1], dtype=float))
        ups.append(np.asarray(lin[2], dtype=float))
        n_lin = blocks[0].shape[0]
    if bidx.size:
        blocks.append(
            sp.csc_matrix((np.ones(bidx.size), (np.arange(bidx.size), bidx)), shape=(bidx.size, n))
        )
        lows.append(lb[bidx])
        ups.append(ub[bidx])
    c_in = sp.vstack(blocks, format="csc") if blocks else None
    lo_in = np.concatenate(lows) if lows else np.zeros(0)
    up_in = np.concatenate(ups) if ups else np.zeros(0)
    return _Rows(c_in, lo_in, up_in, n_lin, bidx)


@dataclass(frozen=True)
class _Iterate:
    """An iterate as reported: ``x``, the multiplier estimates ``lam`` (equalities) and
    ``zin`` (inequality rows), objective, violation and scaled stationarity."""

    x: Array
    lam: Array
    zin: Array
    f: float
    viol: float
    stat: float


@dataclass(frozen=True)
class _BestIterate:
    """The best iterate so far, ordered by ``key``: ``(0, f)`` for a point within 1e-8 of
    feasible (the lowest objective wins), else ``(1, violation)``."""

    key: tuple[int, float]
    point: _Iterate


@dataclass
class _Setup:
    """What stays fixed during one solve."""

    problem: NLP
    opts: SQPOptions
    n: int
    m: int
    rows: _Rows
    ev: _Evaluator
    qp: _QP
    dense: bool
    t_start: float
    callback: Callable[[dict[str, float]], None] | None
    #: ``C^T``, a CSR view of the inequality rows, built once
    c_t: Any = None

    def measures(self, pt: dict[str, Any], lam: Array, zin: Array) -> tuple[float, float]:
        """``(violation, scaled stationarity)`` of a point with these multipliers."""
        viol = max(_abs_max(pt["c"]), _nonneg_max(pt["ineq"]))
        grad_l = pt["g"] + _transpose_product(pt["J"], lam)
        if self.c_t is not None:
            grad_l = grad_l + self.c_t @ zin
        s_d = max(100.0, (np.abs(lam).sum() + np.abs(zin).sum()) / max(1, self.m + self.rows.m))
        s_d = s_d / 100.0
        return viol, _abs_max(grad_l) / s_d

    def log(self, history: list[dict[str, float]], rec: dict[str, float]) -> None:
        """Record one iteration (and pass it to the callback, print it when verbose)."""
        history.append(rec)
        if self.callback is not None:
            self.callback(rec)
        if self.opts.verbose:
            print(
                f"{int(rec['iteration']):4d} f={rec['objective']: .10e} viol={rec['violation']:.2e}"
                f" stat={rec['stationarity']:.2e} step={rec['step']:.2e} alpha={rec['alpha']:.2e}"
                f" delta={rec['delta']:.1e} qp={1e3 * rec['qp_time']:.2f}ms",
                file=sys.stderr,
            )

    def result(self, status: str, message: str, point: _Iterate, iterations: int,
               qp_time: float, history: list[dict[str, float]]) -> SQPResult:  # fmt: skip
        """The :class:`SQPResult` of ``point``; the inequality multipliers split into those
        of the problem's rows and those of the bounds."""
        zb = np.zeros(self.n)
        zb[self.rows.bidx] = point.zin[self.rows.n_lin :]
        return SQPResult(
            status,
            np.asarray(point.x, dtype=float).copy(),
            point.lam.copy(),
            point.zin[: self.rows.n_lin].copy(),
            zb,
            float(point.f),
            float(point.viol),
            float(point.stat),
            iterations,
            time.perf_counter() - self.t_start,
            qp_time,
            history,
            message,
        )


def _feasibility_measures(pt: dict[str, Any]) -> tuple[float, float]:
    """``(violation, inf)``: a point without multipliers (the restoration's minimizer)."""
    return max(_abs_max(pt["c"]), _nonneg_max(pt["ineq"])), math.inf


@dataclass
class _State:
    """The iteration's state: the current point ``pt`` (a dict of the evaluator: ``x``,
    ``f``, ``c``, ``ineq``, ``g``, ``J``), multiplier estimates, penalty weights, the
    regularization carried to the next iteration, and the statistics."""

    pt: dict[str, Any]
    lam: Array
    zin: Array
    viol: float
    stat: float
    delta_last: float
    it: int = 0
    nu: float = 1.0
    nu_vec: tuple[Array, Array] | None = None
    hold: int = 0
    recent: list[dict[str, Any]] = field(default_factory=list)
    best: _BestIterate | None = None
    qp_time: float = 0.0
    history: list[dict[str, float]] = field(default_factory=list)
    status: str = "max_iterations"
    message: str = ""

    def keep_best(self) -> None:
        """Keep the current point if it is the best so far (:class:`_BestIterate`)."""
        key = (0, self.pt["f"]) if self.viol <= 1e-8 else (1, self.viol)
        if self.best is None or key < self.best.key:
            point = _Iterate(self.pt["x"].copy(), self.lam.copy(), self.zin.copy(),
                             self.pt["f"], self.viol, self.stat)  # fmt: skip
            self.best = _BestIterate(key, point)

    def reported(self) -> _Iterate:
        """The iterate the result reports: the last one when converged or infeasible
        (then the minimizer of the violation), else the best one."""
        if self.status in ("converged", "infeasible"):
            return _Iterate(self.pt["x"], self.lam, self.zin, self.pt["f"], self.viol, self.stat)
        assert self.best is not None
        return self.best.point
