"""Fixed sparsity patterns: assemble CSC matrices from COO values without re-sorting.

The NLPs of :mod:`compass_dmoc.ocp.dmoc` and :mod:`compass_dmoc.ocp.periodic_gait` compute their
Jacobian and Hessian entries as flat COO value arrays in an order fixed at construction;
this map sums duplicates and lays them out as CSC data in one ``bincount``. Entries
whose row or column is negative (e.g. derivatives with respect to fixed variables) are
accepted and dropped, so value arrays can be handed over whole, without a mask.
"""

from __future__ import annotations

from typing import Any

import numpy as np
import scipy.sparse as sp
from numpy.typing import NDArray


class SparsityPattern:
    """A fixed COO -> CSC map: ``matrix(values)`` sums duplicates in one bincount.

    Parameters
    ----------
    rows, cols : (nnz_coo,) int
        COO coordinates, in the order the values will be given; an entry with a
        negative row or column is dropped.
    shape : (rows, cols) of the matrix
    """

    def __init__(self, rows: NDArray[Any], cols: NDArray[Any], shape: tuple[int, int]) -> None:
        r = np.asarray(rows).astype(np.int64)
        c = np.asarray(cols).astype(np.int64)
        valid = (r >= 0) & (c >= 0)
        key = c[valid] * shape[0] + r[valid]
        uniq, inv = np.unique(key, return_inverse=True)
        self.shape = shape
        self.nnz = int(uniq.size)
        # dropped entries go to an extra bin past the last stored entry
        self.inverse = np.full(r.size, self.nnz, dtype=np.int64)
        self.inverse[valid] = inv.ravel()
        self._trash = bool(not np.all(valid))
        self.indices = (uniq % shape[0]).astype(np.int32)
        counts = np.bincount((uniq // shape[0]).astype(np.int64), minlength=shape[1])
        self.indptr = np.concatenate([[0], np.cumsum(counts)]).astype(np.int32)
        self._template: sp.csc_matrix | None = None

    def data(
        self, values: NDArray[Any], first: int = 0, base: NDArray[Any] | None = None
    ) -> NDArray[Any]:
        """CSC data (nnz,) of the COO entries ``first, first + 1, ...`` given by ``values``
        (the other entries zero), plus ``base`` (nnz,) if given (e.g. the data of the
        constant entries, computed once)."""
        idx = self.inverse[first : first + values.size]
        out = np.bincount(idx, weights=values.ravel(), minlength=self.nnz + self._trash)
        out = out[: self.nnz]
        if base is not None:
            out += base
        return out

    def csc(self, data: NDArray[Any]) -> sp.csc_matrix:
        """The CSC matrix with this pattern and CSC ``data`` (nnz,), float64.

        A copy of a template built (and format-checked) once, with its own
        ``data``, ``indices`` and ``indptr`` arrays: scipy's constructor re-checks the
        format on every call, which costs more than the rest of a small Jacobian.
        """
        if self._template is None:
            self._template = sp.csc_matrix(
                (np.zeros(self.nnz), self.indices, self.indptr), shape=self.shape
            )
            self._template.has_sorted_indices = True
        # scipy keeps a sparse matrix's state in its __dict__; copying it is a shallow
        # copy without the constructor's checks (the arrays are then replaced)
        out = sp.csc_matrix.__new__(sp.csc_matrix)
        out.__dict__.update(self._template.__dict__)
        out.data = np.asarray(data, dtype=np.float64)
        out.indices = self.indices.copy()
        out.indptr = self.indptr.copy()
        return out

    def matrix(self, values: NDArray[Any]) -> sp.csc_matrix:
        """The CSC matrix whose COO entries (in construction order) are ``values``."""
        return self.csc(self.data(values))
