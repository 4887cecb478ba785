"""Blocks of a replicated design as model columns, and the distinct design points that the replicates repeat.

A block is fitted as Design-Expert fits it: K - 1 effect-coded columns (+1 in block j, -1 in the last block,
0 elsewhere), so the block effects sum to zero, the intercept is the mean over blocks and the block terms stay
out of the model equation. Pure error (``doe.anova.pure_error``) is the residual of the cell-means model with the
same block columns (one mean per distinct design point, plus the blocks): what no model of the factors can
explain. Without blocks this is the classical pooled within-point sum of squares.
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


def cells(coded: np.ndarray) -> np.ndarray:
    """The index of each run's distinct design point (rows equal to 9 decimals are one point)."""
    keys = [tuple(np.round(row, 9)) for row in np.asarray(coded, dtype=float)]
    index: dict[tuple, int] = {}
    return np.array([index.setdefault(k, len(index)) for k in keys])
