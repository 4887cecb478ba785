"""Maximise a function over a box: multi-start local search plus differential evolution.

Works on plain vectorised callables ``fun(x) -> values`` with ``x`` of shape ``(n, k)`` in real units and
values of shape ``(n,)``, so it knows nothing about response models or desirability. Internally it works in
the unit cube ``u = (x - lower) / (upper - lower)`` (for a Box–Behnken box that is the coded space shifted to
[0, 1]), so every tolerance below is a fraction of each factor's range.

What it does, in the order Design-Expert's numerical optimisation reports things:

1. local searches (L-BFGS-B, bounded) from the points of a ``grid_levels``-per-axis grid (when it has at
   most 100 points) and ``n_starts`` Latin-hypercube points, plus one differential-evolution run (scipy,
   polished by L-BFGS-B);
2. every end point is a candidate solution; candidates closer than ``distinct_tol`` (in unit-cube distance)
   to a better one are duplicates; the rest are ranked by value (ties, ``|dv| <= value_tol``, by the
   ``tiebreak`` function) and listed like Design-Expert's solutions table;
3. solutions whose coordinates lie within ``boundary_tol`` of a face are flagged (a response-surface model
   is not valid outside its box, so a boundary optimum says "the optimum may lie outside what was tested");
4. if the best value is attained on a set of positive volume (the ``D = 1`` plateau of a clipped
   desirability), the plateau is measured: bounding box, volume fraction, centroid and the plateau point
   closest to the box centre, by uniform sampling of a box that is grown until it contains every plateau
   point found with a margin.

On a plateau every point is equally optimal, and a plain maximiser stops wherever it first lands on it. The
point reported as *the* optimum is then the plateau point with the largest ``tiebreak`` value (for
desirability: the point that beats the response limits by the most), found by a second, penalised local
search that maximises ``tiebreak`` while staying on the plateau. Every other candidate that ended on the
plateau is the same optimum and is not listed again. The centroid and the plateau point closest to the box
centre are reported beside it, for a user who prefers a point away from the box faces.
"""

from __future__ import annotations

import logging
import math
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np
from scipy.optimize import differential_evolution, minimize
from scipy.stats import qmc

log = logging.getLogger(__name__)

Fun = Callable[[np.ndarray], np.ndarray]


@dataclass
class Solution:
    """One distinct local optimum found by the search (real units)."""

    x: np.ndarray
    value: float
    tiebreak: float
    source: str  # "local" (from a start point) or "de" (differential evolution)
    on_boundary: list[tuple[int, str]] = field(default_factory=list)  # (axis, "low"|"high")


@dataclass
class Plateau:
    """The set where the objective equals its maximum (within ``value_tol``), measured by sampling."""

    level: float
    fraction: float  # of the box volume
    lower: np.ndarray  # bounding box of the plateau points sampled (real units)
    upper: np.ndarray
    centroid: np.ndarray
    centroid_value: float  # the objective at the centroid (below ``level`` if the plateau is not convex)
    closest_to_centre: np.ndarray
    n_samples: int
    n_inside: int


@dataclass
class SearchResult:
    best: Solution
    solutions: list[Solution]  # distinct, ranked best first; ``solutions[0] is best``
    plateau: Plateau | None
    de: Solution | None  # the differential-evolution end point alone (for comparisons)
    n_evaluations: int
    lower: np.ndarray
    upper: np.ndarray


class _Counted:
    """Evaluate ``fun`` on unit-cube points, counting evaluations and guarding against NaN."""

    def __init__(self, fun: Fun, lower: np.ndarray, upper: np.ndarray, tiebreak: Fun | None):
        self.fun, self.lower, self.span = fun, lower, upper - lower
        self.tiebreak = tiebreak
        self.count = 0

    def to_real(self, u: np.ndarray) -> np.ndarray:
        return self.lower + np.clip(u, 0.0, 1.0) * self.span

    def values(self, u: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The objective and the tiebreak at ``u`` (n, k)."""
        u = np.atleast_2d(u)
        x = self.to_real(u)
        v = self._value(x)
        t = np.zeros(len(u)) if self.tiebreak is None else np.asarray(self.tiebreak(x), dtype=float).reshape(len(u))
        return v, np.where(np.isfinite(t), t, 0.0)

    def value(self, u: np.ndarray) -> np.ndarray:
        """The objective alone (what the searches need), at ``u`` (n, k)."""
        return self._value(self.to_real(np.atleast_2d(u)))

    def neg_with_grad(self, u: np.ndarray, h: float = 1e-7) -> tuple[float, np.ndarray]:
        """``-value`` and its forward-difference gradient from one batched call of k + 1 points
        (stepping backwards at an upper face so the box is never left)."""
        k = u.size
        steps = np.where(u + h <= 1.0, h, -h)
        pts = np.repeat(u[None], k + 1, axis=0)
        pts[1:] += np.diag(steps)
        v = self.value(pts)
        if not np.isfinite(v[0]):
            return np.inf, np.zeros(k)
        g = (v[1:] - v[0]) / steps
        return -float(v[0]), -np.where(np.isfinite(g), g, 0.0)

    def _value(self, x: np.ndarray) -> np.ndarray:
        self.count += len(x)
        v = np.asarray(self.fun(x), dtype=float).reshape(len(x))
        return np.where(np.isfinite(v), v, -np.inf)


def grid_points(lower: np.ndarray, upper: np.ndarray, levels: int) -> np.ndarray:
    """All points of a ``levels``-per-axis full factorial grid over the box (real units), shape (levels**k, k)."""
    lower, upper = np.asarray(lower, float), np.asarray(upper, float)
    axes = [np.linspace(lo, hi, levels) for lo, hi in zip(lower, upper, strict=True)]
    return np.stack(np.meshgrid(*axes, indexing="ij"), axis=-1).reshape(-1, len(lower))


def grid_maximum(fun: Fun, lower, upper, levels: int, chunk: int = 250_000,
                 tiebreak: Fun | None = None) -> tuple[np.ndarray, float, float]:
    """Brute force: the best grid point of a ``levels``-per-axis grid, its value and the share of grid
    points within 1e-9 of that value (a plateau shows up as a share above one point). Among those, the one
    with the largest ``tiebreak`` is returned."""
    pts = grid_points(lower, upper, levels)
    vals = np.concatenate([np.asarray(fun(pts[i:i + chunk]), dtype=float) for i in range(0, len(pts), chunk)])
    i = int(np.nanargmax(vals))
    top = vals >= vals[i] - 1e-9
    if tiebreak is not None and top.sum() > 1:
        cand = np.flatnonzero(top)
        i = int(cand[np.argmax(np.asarray(tiebreak(pts[cand]), dtype=float))])
    return pts[i], float(vals[i]), float(np.mean(top))


def maximize(
    fun: Fun,
    lower,
    upper,
    *,
    tiebreak: Fun | None = None,
    grid_levels: int = 3,
    n_starts: int = 32,
    de: bool = True,
    de_popsize: int = 15,
    de_maxiter: int = 300,
    de_tol: float = 1e-10,
    seed: int = 0,
    distinct_tol: float = 0.01,
    value_tol: float = 1e-9,
    boundary_tol: float = 1e-4,
    max_solutions: int = 20,
    plateau_samples: int = 4000,
) -> SearchResult:
    """Maximise ``fun`` over the box ``[lower, upper]``; see the module docstring.

    ``plateau_samples`` points per round measure a plateau (0: detect it and pick its tiebreak point, but
    do not measure its volume).
    """
    lower, upper = np.asarray(lower, dtype=float), np.asarray(upper, dtype=float)
    if lower.ndim != 1 or lower.shape != upper.shape or lower.size == 0:
        raise ValueError("lower and upper must be 1-D arrays of the same length")
    if not np.all(upper > lower):
        raise ValueError("every upper bound must exceed its lower bound")
    k = lower.size
    rng = np.random.default_rng(seed)
    ev = _Counted(fun, lower, upper, tiebreak)

    starts = [np.empty((0, k))]
    # A full grid of starts stops paying beyond ~100 points (3 levels, 4 factors); Latin hypercube covers the rest.
    if grid_levels >= 2 and grid_levels ** k <= 100:
        starts.append(grid_points(np.zeros(k), np.ones(k), grid_levels))
    if n_starts > 0:
        starts.append(qmc.LatinHypercube(d=k, seed=rng).random(n_starts))
    starts = np.concatenate(starts)

    candidates: list[tuple[np.ndarray, str]] = []
    for u0 in starts:
        res = minimize(ev.neg_with_grad, u0, jac=True, method="L-BFGS-B", bounds=[(0.0, 1.0)] * k)
        candidates.append((np.clip(res.x, 0.0, 1.0), "local"))

    de_u = None
    if de:
        def neg(u):
            # scipy passes (k,) when polishing and (k, S) for a vectorised population.
            u = np.asarray(u)
            return -ev.value(u.T) if u.ndim == 2 else -ev.value(u[None])[0]

        res = differential_evolution(neg, [(0.0, 1.0)] * k, seed=rng, popsize=de_popsize, maxiter=de_maxiter,
                                     tol=de_tol, polish=True, vectorized=True, updating="deferred",
                                     init="latinhypercube")
        de_u = np.clip(res.x, 0.0, 1.0)
        candidates.append((de_u, "de"))

    if not candidates:
        raise ValueError("nothing to search with: give grid_levels >= 2, n_starts > 0 or de=True")

    us = np.stack([c[0] for c in candidates])
    sources = [c[1] for c in candidates]
    vals, ties = ev.values(us)
    top = float(vals.max())
    on_top = vals >= top - value_tol
    plateau = None
    probe_hits = _probe_plateau(ev, us[int(np.argmax(vals))], top - value_tol, rng) if math.isfinite(top) else None
    if probe_hits is not None:
        known = np.concatenate([us[on_top], probe_hits])
        if tiebreak is not None:
            # One optimum, not many: every plateau end point is replaced by the plateau's best tiebreak point.
            u_tb = _climb_plateau(ev, us[on_top], top - value_tol)
            known = np.concatenate([known, u_tb[None]])
            keep = ~on_top
            v_tb, t_tb = ev.values(u_tb)
            us, vals, ties = np.concatenate([u_tb[None], us[keep]]), np.concatenate([v_tb, vals[keep]]), \
                np.concatenate([t_tb, ties[keep]])
            sources = ["plateau"] + [src for src, kept in zip(sources, keep, strict=True) if kept]
        plateau = _measure_plateau(ev, top, known, value_tol, plateau_samples, rng)
    order = _rank(vals, ties, value_tol)
    distinct: list[int] = []
    for i in order:
        if all(np.linalg.norm(us[i] - us[j]) > distinct_tol for j in distinct):
            distinct.append(i)
    sols = [_solution(ev, us[i], vals[i], ties[i], sources[i], boundary_tol) for i in distinct][:max_solutions]
    best = sols[0]
    de_sol = None
    if de_u is not None:
        v, t = ev.values(de_u)
        de_sol = _solution(ev, de_u, v[0], t[0], "de", boundary_tol)

    log.debug("search: %d evaluations, best %.6g, %d distinct solutions", ev.count, best.value, len(sols))
    return SearchResult(best, sols, plateau, de_sol, ev.count, lower, upper)


def _rank(vals: np.ndarray, ties: np.ndarray, value_tol: float) -> list[int]:
    """Indices best first: by value, and among values within ``value_tol`` of each other by tiebreak."""
    order = sorted(range(len(vals)), key=lambda i: -vals[i])
    ranked: list[int] = []
    i = 0
    while i < len(order):
        j = i
        while j + 1 < len(order) and vals[order[i]] - vals[order[j + 1]] <= value_tol:
            j += 1
        ranked.extend(sorted(order[i:j + 1], key=lambda m: -ties[m]))
        i = j + 1
    return ranked


def _solution(ev: _Counted, u: np.ndarray, value: float, tie: float, source: str, boundary_tol: float) -> Solution:
    flags = []
    for axis, ui in enumerate(u):
        if ui <= boundary_tol:
            flags.append((axis, "low"))
        elif ui >= 1.0 - boundary_tol:
            flags.append((axis, "high"))
    return Solution(ev.to_real(u), float(value), float(tie), source, flags)


def _climb_plateau(ev: _Counted, starts: np.ndarray, thr: float, penalty: float = 1e3) -> np.ndarray:
    """The point of ``{value >= thr}`` with the largest tiebreak, by penalised L-BFGS-B from each start."""

    def neg(u):
        v, t = ev.values(u)
        return -(t[0] - penalty * max(0.0, thr - v[0]))

    best_u, best_t = None, -np.inf
    # Plateau end points are usually many and close together; a handful of the best spread is enough.
    _, t0 = ev.values(starts)
    for u0 in starts[np.argsort(-t0)[:8]]:
        u = np.clip(minimize(neg, u0, method="L-BFGS-B", bounds=[(0.0, 1.0)] * len(u0)).x, 0.0, 1.0)
        v, t = ev.values(u)
        if v[0] < thr:  # the penalty let it step off the edge; the start itself is on the plateau
            u = u0
            t = ev.values(u0)[1]
        if t[0] > best_t:
            best_u, best_t = u, t[0]
    return best_u


def _probe_plateau(ev: _Counted, u_best: np.ndarray, thr: float, rng: np.random.Generator) -> np.ndarray | None:
    """Plateau points near ``u_best`` if ``{value >= thr}`` has volume there, else None.

    A strict maximum loses at least ~1e-5 of its value 0.5 % of the range away; a plateau loses nothing. So
    5 % of 256 random points within 1 % of the range (clipped to the box) still at the level means a plateau;
    plateaus thinner than about 1 % of a factor's range are not detected.
    """
    lo, hi = np.clip(u_best - 0.01, 0, 1), np.clip(u_best + 0.01, 0, 1)
    probe = lo + rng.random((256, u_best.size)) * (hi - lo)
    pv = ev.value(probe)
    if np.mean(pv >= thr) < 0.05:
        return None
    return probe[pv >= thr]


def _measure_plateau(ev: _Counted, level: float, inside: np.ndarray, value_tol: float, n_samples: int,
                     rng: np.random.Generator) -> Plateau:
    """Bounding box, volume share, centroid and closest-to-centre point of the plateau through ``inside``."""
    k = inside.shape[1]
    thr = level - value_tol
    hit = inside
    sample_lo = sample_hi = None
    if n_samples > 0:
        box_lo, box_hi = _expand(inside, 0.25, 0.02)
        for _ in range(10):
            sample_lo, sample_hi = box_lo, box_hi
            sample = box_lo + qmc.LatinHypercube(d=k, seed=rng).random(n_samples) * (box_hi - box_lo)
            hit = sample[ev.value(sample) >= thr]
            inside = np.concatenate([inside, hit])
            new_lo, new_hi = _expand(inside, 0.1, 0.005)
            if np.all(new_lo >= box_lo - 1e-12) and np.all(new_hi <= box_hi + 1e-12):
                break
            # Not contained yet: grow generously, so a large plateau needs a few rounds, not dozens.
            grow_lo, grow_hi = _expand(inside, 0.5, 0.05)
            box_lo, box_hi = np.minimum(box_lo, grow_lo), np.maximum(box_hi, grow_hi)
        else:
            log.warning("the optimum plateau kept growing after 10 rounds; its extent is a lower bound")
        if len(hit) == 0:
            hit = inside
    # Shares and means come from the last uniform sample (unbiased); the bounding box from every point found.
    fraction = float(np.prod(sample_hi - sample_lo)) * len(hit) / n_samples if n_samples > 0 else float("nan")
    centroid = hit.mean(axis=0)
    cv = ev.value(centroid)
    nearest = hit[np.argmin(np.linalg.norm(hit - 0.5, axis=1))]
    return Plateau(level=float(level), fraction=fraction, lower=ev.to_real(inside.min(axis=0)),
                   upper=ev.to_real(inside.max(axis=0)), centroid=ev.to_real(centroid), centroid_value=float(cv[0]),
                   closest_to_centre=ev.to_real(nearest), n_samples=max(n_samples, 0),
                   n_inside=len(hit) if n_samples > 0 else 0)


def _expand(points: np.ndarray, rel: float, floor: float) -> tuple[np.ndarray, np.ndarray]:
    lo, hi = points.min(axis=0), points.max(axis=0)
    pad = np.maximum(rel * (hi - lo), floor)
    return np.clip(lo - pad, 0.0, 1.0), np.clip(hi + pad, 0.0, 1.0)
