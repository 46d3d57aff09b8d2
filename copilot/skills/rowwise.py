"""Matrix products whose every row comes out the same bits however many rows go in.

Batching the skill models across runs (``batch.py``) must not change a single decision, so a
row's result may not depend on the rows beside it. OpenBLAS multiplies one row (gemv) in
another order than several (gemm), and a product with a handful of output columns (the
classifier's head, a discriminator's last layer) in another order again as the rows grow.
So a single row goes through gemm as two, and narrow products are sums of elementwise
products, which numpy reduces row by row in one fixed order. ``tests/test_batch.py`` checks a
batch equals its cores stepped one by one, decision by decision.
"""

from __future__ import annotations

import numpy as np

__all__ = ["narrow", "product"]


def product(rows: np.ndarray, weight: np.ndarray) -> np.ndarray:
    """``rows @ weight`` for (n, in) ``rows`` and a wide (in, out) ``weight``."""
    if len(rows) == 1:
        return (np.repeat(rows, 2, axis=0) @ weight)[:1]
    return rows @ weight


def narrow(rows: np.ndarray, weight_t: np.ndarray) -> np.ndarray:
    """``rows @ weight_t.T`` for (..., in) ``rows`` and a narrow (out, in) ``weight_t``: (..., out)."""
    return (rows[..., None, :] * weight_t).sum(axis=-1)
