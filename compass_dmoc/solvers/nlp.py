r"""What a nonlinear program is to the solvers: the :class:`NLP` protocol.

.. math:: \min_x f(x) \quad \text{s.t.}\ c(x) = 0,\quad l \le C x \le u,\quad lb \le x \le ub

The solvers see only these callbacks, never the problem's meaning (model, hybrid system,
discretization): the problem does not know its solver, the solver does not know the
problem.
"""

from __future__ import annotations

from typing import Any, Protocol, runtime_checkable

import numpy as np
from numpy.typing import NDArray

Array = NDArray[np.float64]


@runtime_checkable
class NLP(Protocol):
    """A nonlinear program in the form :func:`compass_dmoc.solvers.sqp.solve_sqp` takes.

    ``jacobian`` and ``lagrangian_hessian`` return scipy.sparse matrices of a fixed
    pattern; the Hessian's pattern stores the whole diagonal. ``bounds()`` returns
    ``(lb, ub)`` (infinite where unbounded).
    """

    @property
    def n_variables(self) -> int:
        """Number of variables ``n``."""

    @property
    def n_equalities(self) -> int:
        """Number of equality rows ``m`` of ``c(x) = 0``."""

    def objective(self, x: Array) -> float:
        """``f(x)``."""

    def gradient(self, x: Array) -> Array:
        """``grad f(x)``, shape ``(n,)``."""

    def constraints(self, x: Array) -> Array:
        """``c(x)``, shape ``(m,)``."""

    def jacobian(self, x: Array) -> Any:
        """``dc/dx``, ``(m, n)`` scipy.sparse."""

    def lagrangian_hessian(self, x: Array, lam: Array) -> Any:
        """``d^2/dx^2 (f + lam^T c)``, ``(n, n)`` scipy.sparse."""

    def bounds(self) -> tuple[Array, Array]:
        """``(lb, ub)``, each of shape ``(n,)``."""


@runtime_checkable
class LinearInequalities(Protocol):
    """An :class:`NLP` with linear inequality rows ``l <= C x <= u`` besides its bounds (an
    optional member of the protocol)."""

    def linear_inequalities(self) -> tuple[Any, Array, Array] | None:
        """``(C, l, u)`` (``C`` scipy.sparse ``(m_in, n)``), or None when there are none."""


def linear_inequalities(problem: NLP) -> tuple[Any, Array, Array] | None:
    """``(C, l, u)`` of the rows ``l <= C x <= u`` of ``problem``, None without such rows."""
    return problem.linear_inequalities() if isinstance(problem, LinearInequalities) else None
