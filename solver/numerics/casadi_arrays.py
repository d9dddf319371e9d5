"""Constant CasADi matrices from numpy and scipy, built from their sparsity patterns: ``ca.DM(scipy_matrix)`` and
``ca.diag`` of a long vector take CasADi's generic, much slower conversions. Use these for big constant matrices of
an NLP (README, The solver, has the times)."""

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
