"""Fixed sparsity patterns: assemble CSC matrices from COO values without re-sorting.

The NLPs of :mod:`compass_dmoc.dmoc` and :mod:`compass_dmoc.hybrid_dmoc` compute their
Jacobian and Hessian entries as flat COO value arrays in an order fixed at construction;
this map sums duplicates and lays them out as CSC data in one ``bincount``.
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
        COO coordinates, in the order the values will be given.
    shape : (rows, cols) of the matrix
    """

    def __init__(self, rows: NDArray[Any], cols: NDArray[Any], shape: tuple[int, int]) -> None:
        key = cols.astype(np.int64) * shape[0] + rows.astype(np.int64)
        uniq, self.inverse = np.unique(key, return_inverse=True)
        self.shape = shape
        self.indices = (uniq % shape[0]).astype(np.int32)
        counts = np.bincount((uniq // shape[0]).astype(np.int64), minlength=shape[1])
        self.indptr = np.concatenate([[0], np.cumsum(counts)]).astype(np.int32)
        self.nnz = int(uniq.size)

    def matrix(self, values: NDArray[Any]) -> sp.csc_matrix:
        """The CSC matrix whose COO entries (in construction order) are ``values``."""
        data = np.bincount(self.inverse, weights=values, minlength=self.nnz)
        return sp.csc_matrix((data, self.indices.copy(), self.indptr.copy()), shape=self.shape)
