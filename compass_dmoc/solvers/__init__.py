"""Solvers of nonlinear programs given as the :class:`~compass_dmoc.solvers.nlp.NLP`
protocol: the hand-written SQP (:mod:`compass_dmoc.solvers.sqp`), whose QP subproblems go
to ProxSuite's ProxQP."""

from .nlp import NLP
from .sqp import STATUSES, SQPOptions, SQPResult, solve_sqp

__all__ = ["NLP", "STATUSES", "SQPOptions", "SQPResult", "solve_sqp"]
