"""The QP data as ProxQP factorizes it fast: the lifted QP (:class:`_Lifting`) and, as a
reference, the banded KKT system of a QP without inequality rows (:class:`_BandedKKT`).

**QP subproblems: what is given to ProxQP, and why** (measured on the DMOC NLP of
:mod:`compass_dmoc.ocp.dmoc`, 4 SQP iterations, N = 25 / 100 / 400 intervals, n = 98 / 398 /
1598 variables):

* *Reference without ProxQP* (``qp_direct``, off: the QPs go to ProxQP). A QP without
  inequality rows (the DMOC NLP without torque limits) is one linear system;
  :class:`_BandedKKT` factorizes it by a banded LU in reverse Cuthill-McKee order
  (half-width 9 at every N here): 0.06 / 0.23 / 0.8 ms per QP at N = 25 / 100 / 400
  against 0.33 / 1.1 / 4.3 ms for ProxQP's lifted QP below, the same SQP iterates
  (objective equal to 4e-13). It measures what ProxQP's set-up and iteration cost on
  top of one factorization (``bench/dmoc_solvers.py``, solver ``sqp-direct``).
* *Lifted QP* (``qp_lift_hessian``). ProxQP 0.8's sparse LDL^T of its KKT matrix
  ``[[H + rho I, A^T], [A, -mu I]]`` fills in as if every primal variable were
  eliminated before any multiplier (a single dense column of ``A``, or a tridiagonal
  ``H``, makes each factorization O(n^3)): with the banded DMOC Hessian one QP took
  250-600 ms at N = 400, with a diagonal ``H`` and the same ``A`` 0.9 ms. So the QP is
  handed over lifted (:class:`_Lifting`): the variables are cut into blocks of
  ``qp_lift_block`` consecutive variables along a reverse Cuthill-McKee order of the
  graph of ``W``; couplings inside a block stay, each coupling ``v = W_ij`` between blocks
  becomes an auxiliary variable ``w = d_i - sign(v) d_j`` with curvature ``-|v|`` (and
  ``|v|`` added to ``W_ii``, ``W_jj``), an exact rewriting of ``d^T W d``. The Hessian is
  then block-diagonal, the constraint rows (``J``, then the ``w`` definitions) are
  ordered by reverse Cuthill-McKee on the pattern of the Schur complement, and the
  factor stays banded. The multipliers of ``J d = -c`` are those of the original QP.
  N = 400: 1600 ms -> 62 ms for the whole solve with everything else as before. The
  symbolic part is built once per pattern and reused (repeat solves, continuation).
  Restoration QPs (``J^T J`` Hessian, rare) use the plain QP.
"""

from __future__ import annotations

from typing import Any

import numpy as np
import scipy.linalg as sla
import scipy.sparse as sp
from numpy.typing import NDArray
from scipy.sparse.csgraph import reverse_cuthill_mckee

from ..nlp import Array


def _pattern(
    a: sp.csc_matrix | None, n: int
) -> tuple[tuple[bytes, bytes], NDArray[np.int64], NDArray[np.int64]]:
    """The pattern of a CSC matrix with ``n`` columns: its key (``indptr``, ``indices`` as
    bytes, compared in place of the arrays) and its entries' row and column indices
    (empty for ``None``)."""
    if a is None:
        empty = np.zeros(0, dtype=np.int64)
        return (b"", b""), empty, empty
    rows = a.indices.astype(np.int64)
    cols = np.repeat(np.arange(n, dtype=np.int64), np.diff(a.indptr))
    return (a.indptr.tobytes(), a.indices.tobytes()), rows, cols


def _blocks(
    ei: NDArray[np.int64], ej: NDArray[np.int64], n: int, max_block: int
) -> NDArray[np.int64]:
    """The block of each of the ``n`` variables, given the couplings ``(ei, ej)`` of ``H``."""
    # blocks: consecutive runs of max_block variables along a reverse Cuthill-McKee
    # order of the graph of H (so that coupled variables tend to share a block); an
    # entry inside a block is kept, one between blocks is lifted. A block-diagonal
    # Hessian keeps the Schur complement as sparse as a diagonal one does.
    graph = sp.csr_matrix((np.ones(ei.size), (ei, ej)), shape=(n, n))
    rcm = reverse_cuthill_mckee((graph + graph.T).tocsr(), symmetric_mode=True)
    block = np.empty(n, dtype=np.int64)
    block[np.asarray(rcm, dtype=np.int64)] = np.arange(n) // max(1, max_block)
    return block


class _Lifting:
    r"""The QP with a diagonal Hessian that ProxQP's sparse backend factorizes fast.

    ProxQP (0.8) factorizes its KKT matrix ``[[H + rho I, A^T], [A, -mu I]]`` with the
    primal block first; measured, its fill is then that of eliminating all primal
    variables before any multiplier, so a banded (non-diagonal) ``H`` makes the Schur
    complement ``A (H + rho I)^{-1} A^T`` dense and every factorization O(n^3): 250 ms
    at N = 400 here (a diagonal ``H`` with the same ``A``: 0.9 ms). So each off-diagonal
    entry ``v = H_ij`` (``i < j``) is split with an auxiliary ``w_e = d_i - s d_j``
    (``s = sign v``) and the identity ``2 v d_i d_j = -|v| ((d_i - s d_j)^2 - d_i^2 -
    d_j^2)``:

    .. math::

        d^T H d = \sum_i (H_{ii} + \sum_{j \ne i} |H_{ij}|) d_i^2 - \sum_e |v_e| w_e^2,
        \qquad w_e - d_i + s_e d_j = 0,

    the same QP in ``(d, w)`` with a diagonal Hessian (``-|v|`` on ``w`` rather than
    ``+|v|``: measured, fewer ProxQP ``mu`` updates). Its multipliers of ``J d = -c``
    are those of the original QP. The constraint rows are ordered by reverse
    Cuthill-McKee on the pattern of the Schur complement ``A pat(H) A^T`` of the lifted
    (block-diagonal) ``H`` (computed once), so that it stays banded when factorized in
    that order.
    """

    def __init__(
        self, h: sp.csc_matrix, a: sp.csc_matrix | None, n: int, max_block: int = 4
    ) -> None:
        h = sp.csc_matrix(h)
        h.sort_indices()
        self.n = n
        self.h_key = (h.indptr.tobytes(), h.indices.tobytes())
        h_cols = np.repeat(np.arange(n), np.diff(h.indptr))
        off_idx = np.flatnonzero(h.indices < h_cols)  # strict upper triangle in h.data
        ei, ej = h.indices[off_idx].astype(np.int64), h_cols[off_idx].astype(np.int64)
        block = _blocks(ei, ej, n, max_block)
        keep = block[ei] == block[ej]
        self.kept_idx, self.lift_idx = off_idx[keep], off_idx[~keep]
        self.rows, self.cols = ei[~keep], ej[~keep]
        kept_rows, kept_cols = ei[keep], ej[keep]
        diag_idx = np.flatnonzero(h.indices == h_cols)
        self.diag_idx = diag_idx if diag_idx.size == n else None
        self.n_aux = e = self.lift_idx.size
        self.m = m = 0 if a is None else a.shape[0]
        ar = np.arange(e)
        # the lifted Hessian (upper triangle, CSC): diagonal, kept entries, -|v| on w
        h_rows = np.concatenate([np.arange(n), kept_rows, n + ar])
        h_cols_l = np.concatenate([np.arange(n), kept_cols, n + ar])
        self.h_perm = np.lexsort((h_rows, h_cols_l))
        self.h_l_indices = h_rows[self.h_perm].astype(np.int32)
        self.h_l_indptr = np.concatenate(
            [[0], np.cumsum(np.bincount(h_cols_l, minlength=n + e))]
        ).astype(np.int32)
        # the lifted A: [A 0; lift], rows reordered by reverse Cuthill-McKee on the
        # pattern of the Schur complement (rows coupled through a shared block)
        if a is not None:
            a = sp.csc_matrix(a)
        self.a_key, a_rows, a_cols = _pattern(a, n)
        rows = np.concatenate([a_rows, m + ar, m + ar, m + ar])
        cols = np.concatenate([a_cols, self.rows, self.cols, n + ar])
        shape = (m + e, n + e)
        # the Schur complement's pattern is that of A_l pat(H_l) A_l^T with the kept
        # (within-block) couplings only: rows sharing a block but no coupled variable
        # (e.g. inputs with a diagonal Hessian) are not coupled. Measured at N = 400:
        # ProxQP's factorization time depends on the order of the rows it is given
        # (randomly permuted: 30x slower), not on that of the columns; RCM on this
        # pattern rather than on "rows touching a common block" halves it.
        a_pat = sp.csr_matrix((np.ones(rows.size), (rows, cols)), shape=shape)
        n_l = n + e
        h_pat = sp.csr_matrix(
            (
                np.ones(n_l + 2 * kept_rows.size),
                (
                    np.concatenate([np.arange(n_l), kept_rows, kept_cols]),
                    np.concatenate([np.arange(n_l), kept_cols, kept_rows]),
                ),
            ),
            shape=(n_l, n_l),
        )
        schur = (a_pat @ h_pat @ a_pat.T).tocsr()
        self.order = np.asarray(reverse_cuthill_mckee(schur, symmetric_mode=True), dtype=np.int64)
        self.inverse = np.empty_like(self.order)
        self.inverse[self.order] = np.arange(self.order.size)
        new_rows = self.inverse[rows]
        self.a_perm = np.lexsort((new_rows, cols))  # COO -> CSC order of the lifted A
        self.a_l_indices = new_rows[self.a_perm].astype(np.int32)
        counts = np.bincount(cols, minlength=n + e)
        self.a_l_indptr = np.concatenate([[0], np.cumsum(counts)]).astype(np.int32)
        self.a_shape = shape
        self._ones_e, self._zeros_e = np.ones(e), np.zeros(e)
        self._zeros_m = np.zeros(m)
        self._h_l = sp.csc_matrix(
            (np.zeros(self.h_l_indices.size), self.h_l_indices, self.h_l_indptr),
            shape=(n + e, n + e),
        )
        self._a_l = sp.csc_matrix(
            (np.zeros(self.a_l_indices.size), self.a_l_indices, self.a_l_indptr), shape=shape
        )

    def matches(self, h: sp.csc_matrix, a: sp.csc_matrix | None) -> bool:
        """Whether ``h`` and ``a`` have the patterns this lifting was built for."""
        # byte comparisons: np.array_equal costs ~10 us per call at these sizes
        same_h = (
            sp.isspmatrix_csc(h)
            and h.has_sorted_indices
            and h.indices.tobytes() == self.h_key[1]
            and h.indptr.tobytes() == self.h_key[0]
        )
        if a is None:
            return bool(same_h and self.m == 0)
        return bool(
            same_h
            and sp.isspmatrix_csc(a)
            and a.indices.tobytes() == self.a_key[1]
            and a.indptr.tobytes() == self.a_key[0]
        )

    def transform(
        self, h: sp.csc_matrix, g: Array, a: sp.csc_matrix | None, b: Array | None
    ) -> tuple[sp.csc_matrix, Array, sp.csc_matrix, Array]:
        n = self.n
        v = h.data[self.lift_idx]
        av = np.abs(v)
        diag = h.data[self.diag_idx] if self.diag_idx is not None else h.diagonal()
        hd = diag + np.bincount(self.rows, av, n) + np.bincount(self.cols, av, n)
        # built from fixed index arrays: ProxQP's update() needs the same pattern, and a
        # scipy constructor would drop entries that happen to be zero
        # (values written into matrices of a fixed pattern built once: ProxQP copies them)
        h_vals = np.concatenate([hd, h.data[self.kept_idx], -av])
        h_l = self._h_l
        h_l.data = h_vals[self.h_perm]
        a_data = a.data if a is not None else self._zeros_m[:0]
        coo = np.concatenate([a_data, -self._ones_e, np.where(v >= 0.0, 1.0, -1.0), self._ones_e])
        a_l = self._a_l
        a_l.data = coo[self.a_perm]
        b_l = np.concatenate([b if b is not None else self._zeros_m[:0], self._zeros_e])
        return h_l, np.concatenate([g, self._zeros_e]), a_l, b_l[self.order]

    def widen(self, c: sp.csc_matrix | None) -> sp.csc_matrix | None:
        if c is None:
            return None
        return sp.hstack([c, sp.csc_matrix((c.shape[0], self.n_aux))], format="csc")

    def warm(self, y: Array) -> tuple[Array, Array]:
        return np.zeros(self.n + self.n_aux), np.concatenate([y, self._zeros_e])[self.order]

    def multipliers(self, y_lifted: Array) -> Array:
        return np.asarray(y_lifted, dtype=float)[self.inverse][: self.m]


_LIFTING_CACHE: dict[tuple[Any, ...], _Lifting] = {}


def _csc_sorted(mat: Any) -> sp.csc_matrix:
    """``mat`` as CSC with sorted indices; no copy when it already is one."""
    if sp.isspmatrix_csc(mat) and mat.has_sorted_indices:
        return mat
    out = sp.csc_matrix(mat, copy=True)
    out.sort_indices()
    return out


def _lifting_for(h: sp.csc_matrix, a: sp.csc_matrix | None, n: int, max_block: int) -> _Lifting:
    """The lifting of these patterns, built once per pattern (a symbolic analysis: a
    problem solved again, e.g. in a continuation, a mesh study or a benchmark repeat,
    reuses it). At most 8 patterns are kept."""
    h = _csc_sorted(h)
    key: tuple[Any, ...] = (n, max_block, h.indptr.tobytes(), h.indices.tobytes())
    if a is not None:
        a = _csc_sorted(a)
        key += (a.shape, a.indptr.tobytes(), a.indices.tobytes())
    lifting = _LIFTING_CACHE.get(key)
    if lifting is None:
        lifting = _Lifting(h, a, n, max_block)
        if len(_LIFTING_CACHE) >= 8:
            _LIFTING_CACHE.pop(next(iter(_LIFTING_CACHE)))
        _LIFTING_CACHE[key] = lifting
    return lifting


class _BandedKKT:
    r"""Direct solve of a QP without inequality rows (off by default, a reference for
    comparison: :attr:`SQPOptions.qp_direct`): its KKT system

    .. math::

        \begin{bmatrix} H & A^T \\ A & 0 \end{bmatrix}
        \begin{bmatrix} d \\ y \end{bmatrix} = \begin{bmatrix} -g \\ b \end{bmatrix}

    (``H`` read from its upper triangle, as ProxQP does; ``y`` in ProxQP's sign
    convention), permuted once per pattern by reverse Cuthill-McKee into a band and
    factorized by LAPACK's banded LU with partial pivoting (``gbtrf``/``gbtrs``), then one
    step of iterative refinement. Such a QP needs no iterative QP solver: on the DMOC NLP
    (band half-width 9 at every N) one solve takes 0.06 / 0.23 / 0.8 ms at N = 25 / 100 /
    400, against 0.33 / 1.1 / 4.3 ms for ProxQP's lifted sparse QP (same data, measured
    in one run). :meth:`solve` returns None when the system is singular to working
    accuracy (rank-deficient ``A``, or ``H`` singular on its null space): then ProxQP's
    regularized iteration takes the QP.
    """

    def __init__(self, h: sp.csc_matrix, a: sp.csc_matrix | None, n: int) -> None:
        self.n = n
        self.m = m = 0 if a is None else a.shape[0]
        self.h_key = (h.indptr.tobytes(), h.indices.tobytes())
        h_cols = np.repeat(np.arange(n), np.diff(h.indptr))
        self.h_upper = np.flatnonzero(h.indices <= h_cols)
        hi, hj = h.indices[self.h_upper].astype(np.int64), h_cols[self.h_upper]
        off = np.flatnonzero(hi != hj)
        self.a_key, a_rows, a_cols = _pattern(a, n)
        nh, na = self.h_upper.size, a_rows.size
        rows = np.concatenate([hi, hj[off], n + a_rows, a_cols])
        cols = np.concatenate([hj, hi[off], a_cols, n + a_rows])
        # entry k of K takes values[src[k]], values = [H's upper triangle, A's data]
        src = np.concatenate([np.arange(nh), off, nh + np.arange(na), nh + np.arange(na)])
        self.size = nk = n + m
        pattern = sp.csr_matrix((np.ones(rows.size), (rows, cols)), shape=(nk, nk))
        self.order = np.asarray(reverse_cuthill_mckee(pattern, symmetric_mode=True), np.int64)
        inverse = np.empty_like(self.order)
        inverse[self.order] = np.arange(nk)
        self.y_rows = inverse[n:]  # where the multipliers sit in the permuted solution
        pr, pc = inverse[rows], inverse[cols]
        self.bandwidth = bw = int(np.max(np.abs(pr - pc), initial=0))
        # LAPACK's band storage for gbtrf with kl = ku = bw: K[i, j] at ab[2 bw + i - j, j]
        # (the top bw rows hold the fill of the pivoting); ab is the transpose of a
        # C-ordered buffer, i.e. column-major as LAPACK wants it, filled by flat indices
        self.ldab = 3 * bw + 1
        self._band_t = np.zeros((nk, self.ldab))
        self.band_pos = pc * self.ldab + (2 * bw + pr - pc)
        self.src = src
        perm = np.lexsort((pr, pc))  # COO -> CSC order of the permuted K
        self.k_src = src[perm]
        self._k = sp.csc_matrix(
            (
                np.zeros(perm.size),
                pr[perm],
                np.concatenate([[0], np.cumsum(np.bincount(pc, minlength=nk))]),
            ),
            shape=(nk, nk),
        )
        self._gbtrf, self._gbtrs = sla.get_lapack_funcs(("gbtrf", "gbtrs"), (self._band_t,))

    def matches(self, h: sp.csc_matrix, a: sp.csc_matrix | None) -> bool:
        """Whether ``h`` and ``a`` have the patterns this system was built for (byte
        comparisons: ``np.array_equal`` costs ~10 us per call at these sizes)."""
        if h.indices.tobytes() != self.h_key[1] or h.indptr.tobytes() != self.h_key[0]:
            return False
        if a is None:
            return self.m == 0
        return a.indices.tobytes() == self.a_key[1] and a.indptr.tobytes() == self.a_key[0]

    def solve(
        self, h: sp.csc_matrix, g: Array, a: sp.csc_matrix | None, b: Array | None, eps: float
    ) -> tuple[Array, Array] | None:
        """``(d, y)``, or None when the factorization is singular or the residual exceeds
        ``10 eps + 1e-13 (1 + max|A| max|y|)`` (as :meth:`_QP._outcome` accepts an
        unfinished ProxQP solve, with a bound of ``||A^T y||_inf`` that costs no product)."""
        values = h.data[self.h_upper]
        if a is not None:
            values = np.concatenate([values, a.data])
        band = self._band_t
        band.fill(0.0)
        band.reshape(-1)[self.band_pos] = values[self.src]
        bw = self.bandwidth
        lu, piv, info = self._gbtrf(band.T, bw, bw, overwrite_ab=True)
        if info != 0:
            return None
        rhs = (np.concatenate([-g, b]) if b is not None else -g)[self.order]
        sol, info = self._gbtrs(lu, bw, bw, rhs, piv)
        if info != 0 or not np.isfinite(sol).all():
            return None
        k = self._k
        k.data = values[self.k_src]
        y_max = float(np.abs(sol[self.y_rows]).max(initial=0.0))
        a_max = float(np.abs(a.data).max(initial=0.0)) if a is not None else 0.0
        tol = 10.0 * eps + 1e-13 * (1.0 + a_max * y_max)
        # one step of iterative refinement, always (the LU is at hand): the QP solution to
        # round-off whatever the inexact SQP's tolerance; measured on DMOC at N = 400, the
        # final violation 5e-11 without it (residuals accepted up to that tolerance),
        # 5e-13 with it, as with ProxQP
        corr, info = self._gbtrs(lu, bw, bw, rhs - k @ sol, piv)
        if info != 0 or not np.isfinite(corr).all():
            return None
        sol = sol + corr
        if float(np.abs(rhs - k @ sol).max(initial=0.0)) > tol:
            return None
        full = np.empty(self.size)
        full[self.order] = sol
        return full[: self.n], full[self.n :]


_KKT_CACHE: dict[tuple[Any, ...], _BandedKKT | None] = {}

#: Largest ``size * bandwidth^2`` (about the flops of the banded LU) of a KKT system that
#: :class:`_QP` solves directly with ``qp_direct``; wider ones go to ProxQP (DMOC at N = 400,
#: 2e5: 0.8 ms per LU, so 4e6 is of the order of 15 ms).
BAND_WORK_MAX = 4e6


def _kkt_for(h: sp.csc_matrix, a: sp.csc_matrix | None, n: int) -> _BandedKKT | None:
    """The banded KKT system of these patterns (built once per pattern, at most 8 kept), or
    None when its band is too wide (:data:`BAND_WORK_MAX`)."""
    key: tuple[Any, ...] = (n, h.indptr.tobytes(), h.indices.tobytes())
    if a is not None:
        key += (a.shape, a.indptr.tobytes(), a.indices.tobytes())
    if key in _KKT_CACHE:
        return _KKT_CACHE[key]
    canonical = h.has_canonical_format and (a is None or a.has_canonical_format)
    kkt = _BandedKKT(h, a, n) if canonical else None  # the band is filled by assignment
    if kkt is not None and kkt.size * kkt.bandwidth**2 > BAND_WORK_MAX:
        kkt = None
    if len(_KKT_CACHE) >= 8:
        _KKT_CACHE.pop(next(iter(_KKT_CACHE)))
    _KKT_CACHE[key] = kkt
    return kkt
