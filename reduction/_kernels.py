"""Compiled (numba) loops of the invariance checks, imported on first use so that ``import reduction`` stays fast."""

from __future__ import annotations

import numba as nb
import numpy as np


@nb.njit(cache=True, nogil=True, boundscheck=False)
def positional_mismatch(indptr, indices, data, block, ref):
    """Rows whose entries differ, position by position, from their reference row ``ref[r]``.

    A row differs when its length differs from the reference's or when some
    ``k``-th entry goes to another block (``block[indices]``) or has another
    probability. Rows that do not differ have bitwise-equal aggregated rows;
    the others need the exact aggregated comparison.
    """
    nrows = ref.size
    odd = np.zeros(nrows, dtype=np.bool_)
    for r in range(nrows):
        q = ref[r]
        a, b = indptr[r], indptr[r + 1]
        c = indptr[q]
        if b - a != indptr[q + 1] - c:
            odd[r] = True
            continue
        for k in range(b - a):
            if block[indices[a + k]] != block[indices[c + k]] or data[a + k] != data[c + k]:
                odd[r] = True
                break
    return odd
