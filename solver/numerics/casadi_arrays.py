"""Constant CasADi matrices from numpy and scipy, built the fast way: ``ca.DM(scipy_matrix)`` takes casadi's
generic conversion (47 ms for a 1300 x 6000 torque-balance matrix of 39,000 nonzeros), where its compressed
columns as lists take 5 ms, and ``ca.diag`` of a long vector takes 8 ms, where a diagonal sparsity takes 0.8."""

from __future__ import annotations

import casadi as ca
import numpy as np
from scipy import sparse


def sparse_dm(matrix: sparse.spmatrix | sparse.sparray) -> ca.DM:
    """``matrix`` as a sparse DM with the same pattern (explicit zeros stay structural nonzeros)."""
    csc = sparse.csc_matrix(matrix)
    csc.sort_indices()
    pattern = ca.Sparsity(csc.shape[0], csc.shape[1], csc.indptr.tolist(), csc.indices.tolist())
    return ca.DM(pattern, csc.data.astype(float))


def diagonal_dm(values: np.ndarray) -> ca.DM:
    """A sparse diagonal DM of ``values``."""
    values = np.asarray(values, dtype=float).ravel()
    return ca.DM(ca.Sparsity.diag(values.size), values)
