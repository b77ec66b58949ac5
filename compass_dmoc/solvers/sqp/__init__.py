r"""A hand-written SQP method whose QP subproblems are solved by ProxSuite's ProxQP.

Problem form (the method sees only these callbacks)::

    min_x f(x)   s.t.   c(x) = 0,   l <= C x <= u (linear),   lb <= x <= ub

``problem`` provides ``n_variables``, ``n_equalities``, ``objective(x)``, ``gradient(x)``,
``constraints(x)``, ``jacobian(x)`` (scipy.sparse, fixed pattern),
``lagrangian_hessian(x, lam)`` (``d^2/dx^2 (f + lam^T c)``, scipy.sparse, fixed pattern
that stores the whole diagonal), ``bounds()`` and optionally ``linear_inequalities()``
returning ``(C, l, u)`` or None. The Lagrangian is ``L = f + lam^T c + z^T (C x)``
(ProxQP's sign convention: ``z > 0`` on an active upper bound, ``z < 0`` on a lower one).

Each iteration solves the QP

.. math::

    \min_d\ \nabla f^T d + \tfrac12 d^T (W + \delta I) d \quad
    \text{s.t.}\ J d = -c,\quad l - Cx \le C d \le u - Cx,

with ``W`` the exact Lagrangian Hessian. ProxQP (sparse backend for large problems,
dense below :attr:`SQPOptions.dense_below` variables) is built once; later iterations
only ``update()`` the values (same pattern) and warm-start from the current
multipliers.

The method, one concept per module:

* :mod:`~compass_dmoc.solvers.sqp.options`: :class:`SQPOptions`, :class:`SQPResult`,
  :data:`STATUSES`;
* :mod:`~compass_dmoc.solvers.sqp.lifting` and :mod:`~compass_dmoc.solvers.sqp.qp`: the QP
  subproblems as given to ProxQP, and why (measurements);
* :mod:`~compass_dmoc.solvers.sqp.convexity`: convex QPs for ProxQP (bound curvature,
  inertia test);
* :mod:`~compass_dmoc.solvers.sqp.step`: the QP step with inertia correction;
* :mod:`~compass_dmoc.solvers.sqp.evaluator`: the NLP at a point, and its norms;
* :mod:`~compass_dmoc.solvers.sqp.merit`: the l1 merit function and its penalties;
* :mod:`~compass_dmoc.solvers.sqp.linesearch`: the line search on it (second-order
  correction, re-solves at a larger ``delta``, backtracking);
* :mod:`~compass_dmoc.solvers.sqp.restoration`: the restoration phase (infeasibility);
* :mod:`~compass_dmoc.solvers.sqp.state`: what one solve holds (set-up, state, best
  iterate);
* :mod:`~compass_dmoc.solvers.sqp.loop`: :func:`solve_sqp`, the regularized steps and the
  termination test.

Numerical failures never raise: the result carries a status and the best iterate.
"""

from .loop import solve_sqp
from .options import STATUSES, SQPOptions, SQPResult

__all__ = ["STATUSES", "SQPOptions", "SQPResult", "solve_sqp"]
