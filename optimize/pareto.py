"""The Pareto front of two responses over a box.

``fun(x) -> y`` is vectorised: ``x`` (n, k) in real units, ``y`` (n, 2). Each response is minimised or
maximised (``senses``). The front is found in two passes:

1. a dense grid over the box and a non-dominated filter (robust, finds every branch of the front, but only
   to the grid's resolution);
2. an epsilon-constraint refinement: for ``n_points`` levels ``t`` of the second response between its two
   extreme front values, minimise the first subject to ``second <= t`` (SLSQP, bounded) from the grid front
   point nearest the level. The response-surface models are polynomials, so SLSQP converges to the
   constrained optimum to ~1e-9; a refinement that fails or ends infeasible is dropped (the grid point stays).

The union goes through the non-dominated filter again, so a refined point never hides a better grid point.
"""

from __future__ import annotations

import logging
from collections.abc import Callable, Sequence
from dataclasses import dataclass

import numpy as np
from scipy.optimize import minimize

from optimize.search import grid_points

log = logging.getLogger(__name__)


@dataclass
class ParetoFront:
    x: np.ndarray  # (n, k) factor settings, real units
    y: np.ndarray  # (n, 2) responses, in the responses' own units and signs
    refined: np.ndarray  # (n,) bool: True where the point came from the epsilon-constraint pass
    n_evaluations: int


def nondominated(y_min: np.ndarray, rtol: float = 1e-9) -> np.ndarray:
    """Indices of the non-dominated rows of ``y_min`` (n, 2), both columns minimised, sorted by column 0.

    Responses equal to ``rtol`` (relative) count as equal: a refined point that matches a grid point to round-off
    replaces it rather than standing beside it as a second point that no printed digit tells apart."""
    order = np.lexsort((y_min[:, 1], y_min[:, 0]))
    keep = []
    best2 = np.inf
    for i in order:
        a, b = y_min[i, 0], y_min[i, 1]
        if not b < best2 - rtol * max(1.0, abs(b)):
            continue
        if keep and abs(a - y_min[keep[-1], 0]) <= rtol * max(1.0, abs(a)):
            keep[-1] = i  # the same first response: this one is better in the second
        else:
            keep.append(i)
        best2 = b
    return np.asarray(keep, dtype=int)


def pareto_front(fun: Callable[[np.ndarray], np.ndarray], lower, upper, *, senses: Sequence[str] = ("min", "min"),
                 grid_levels: int | None = None, n_points: int = 40) -> ParetoFront:
    lower, upper = np.asarray(lower, dtype=float), np.asarray(upper, dtype=float)
    k = lower.size
    if len(senses) != 2 or any(s not in ("min", "max") for s in senses):
        raise ValueError(f"senses must be two of 'min'/'max', got {senses!r}")
    sign = np.array([1.0 if s == "min" else -1.0 for s in senses])
    if grid_levels is None:
        grid_levels = max(3, int(round(60_000 ** (1.0 / k))))  # ~60k points whatever k is
    count = 0

    def f_min(x: np.ndarray) -> np.ndarray:
        nonlocal count
        x = np.atleast_2d(x)
        count += len(x)
        return np.asarray(fun(x), dtype=float).reshape(len(x), 2) * sign

    pts = grid_points(lower, upper, grid_levels)
    vals = f_min(pts)
    front = nondominated(vals)
    gx, gy = pts[front], vals[front]

    span = upper - lower
    bounds = [(0.0, 1.0)] * k

    def to_x(u):
        return lower + np.clip(u, 0.0, 1.0) * span

    rx, ry = [], []
    levels = np.linspace(gy[:, 1].min(), gy[:, 1].max(), n_points) if len(gy) > 1 else gy[:1, 1]
    for t in levels:
        j = int(np.argmin(np.where(gy[:, 1] <= t, gy[:, 0], np.inf)))
        u0 = (gx[j] - lower) / span
        res = minimize(lambda u: f_min(to_x(u)[None])[0, 0], u0, method="SLSQP", bounds=bounds,
                       constraints=[{"type": "ineq", "fun": lambda u, t=t: t - f_min(to_x(u)[None])[0, 1]}],
                       options={"ftol": 1e-12, "maxiter": 200})
        x = to_x(res.x)
        y = f_min(x[None])[0]
        if res.success and y[1] <= t + 1e-9:
            rx.append(x)
            ry.append(y)
    all_x = np.concatenate([gx, np.asarray(rx).reshape(-1, k)])
    all_y = np.concatenate([gy, np.asarray(ry).reshape(-1, 2)])
    refined = np.concatenate([np.zeros(len(gx), bool), np.ones(len(rx), bool)])
    keep = nondominated(all_y)
    log.debug("pareto: %d grid front points, %d refined, %d kept", len(gx), len(rx), len(keep))
    return ParetoFront(all_x[keep], all_y[keep] * sign, refined[keep], count)
