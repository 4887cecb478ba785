"""Blocks of a replicated design as model columns, and the pure error that the replicates give.

A block is fitted as Design-Expert fits it: K - 1 effect-coded columns (+1 in block j, -1 in the last block,
0 elsewhere), so the block effects sum to zero, the intercept is the mean over blocks and the block terms stay
out of the model equation. Pure error is the residual of the cell-means model with the same block columns
(one mean per distinct design point, plus the blocks): what no model of the factors can explain. Without
blocks this is the classical pooled within-point sum of squares.
"""

from __future__ import annotations

import numpy as np


def block_columns(blocks) -> np.ndarray:
    """The (n, K-1) effect-coded block columns; (n, 0) when there is no block or only one."""
    if blocks is None:
        return np.zeros((0, 0))
    b = np.asarray(blocks)
    levels = sorted(set(b.tolist()))
    if len(levels) < 2:
        return np.zeros((len(b), 0))
    cols = np.zeros((len(b), len(levels) - 1))
    for j, lv in enumerate(levels[:-1]):
        cols[b == lv, j] = 1.0
        cols[b == levels[-1], j] = -1.0
    return cols


def _with_blocks(X: np.ndarray, B: np.ndarray) -> np.ndarray:
    return X if B.size == 0 else np.column_stack([X, B])


def cells(coded: np.ndarray) -> np.ndarray:
    """The index of each run's distinct design point (rows equal to 9 decimals are one point)."""
    keys = [tuple(np.round(row, 9)) for row in np.asarray(coded, dtype=float)]
    index: dict[tuple, int] = {}
    return np.array([index.setdefault(k, len(index)) for k in keys])


def sse_rank(X: np.ndarray, y: np.ndarray) -> tuple[float, int]:
    """Residual sum of squares of a least-squares fit and the rank of X."""
    beta, _, rank, _ = np.linalg.lstsq(X, y, rcond=None)
    r = y - X @ beta
    return float(r @ r), int(rank)


def pure_error_blocked(coded: np.ndarray, y: np.ndarray, blocks) -> tuple[float, int]:
    """Pure error (SS, df) of a blocked design: the residual of y ~ blocks + one mean per design point."""
    c = cells(coded)
    onehot = np.zeros((len(y), int(c.max()) + 1))
    onehot[np.arange(len(y)), c] = 1.0
    X = _with_blocks(onehot, block_columns(blocks))
    ss, rank = sse_rank(X, y)
    return ss, len(y) - rank
