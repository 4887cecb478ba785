"""Robust fitting of f(x) = Σ a_i exp(-((x - b_i)/c_i)²) (the paper's eq. 2) to a normalised contour.

A single least-squares run from one start fails often on this model (docs/beakfit.md "Fitting"):
the terms swap, amplitudes go negative, a width collapses onto one point (c -> 0 spike), a centre runs
off the data, or LM stops at its evaluation limit. :func:`fit_gauss` therefore

1. runs bounded trust-region least squares (a >= 0, c >= ``c_min``, b within half a data span of the
   data) with the analytic Jacobian from several deterministic starts (the Table 1 rows and their mean
   rescaled to the data, a "peel" start and a small grid over the anterior bump) and then seeded random
   starts, stopping early once ``agree`` admissible starts have reached the same optimum;
2. puts every result in the canonical order (|c|, then centres descending: term 1 = base-side rise);
3. rejects degenerate results: a width at its lower bound (spike), a vanishing amplitude, two terms
   on top of each other, a coefficient at a bound, or a non-base centre outside the data (±10 %);
4. keeps the admissible result with the lowest SSE and reports MATLAB-style goodness of fit.

If no start gives an admissible result the fit fails loudly (a falsy :class:`FailedFit`).
"""

from __future__ import annotations

import logging
import math
import warnings
from dataclasses import dataclass, field

import numpy as np
from scipy.optimize import least_squares

from beakfit.formats import TABLE1, GaussFit, GaussTerm
from beakplanter.errors import FailedResult

log = logging.getLogger(__name__)

METHODS = ("trf", "dogbox", "lm")


class FailedFit(FailedResult):
    """No admissible fit; ``message`` says why, ``best`` is the lowest-SSE inadmissible result (or None)."""

    def __init__(self, message: str, best: np.ndarray | None = None, n_starts: int = 0):
        super().__init__(message)
        self.best = best
        self.n_starts = n_starts


# ------------------------------------------------------------------------------------------------ model
def model(x: np.ndarray, p: np.ndarray) -> np.ndarray:
    """Sum of Gaussians at ``x`` for the flat parameter vector ``p`` = (a1, b1, c1, a2, ...)."""
    p = np.asarray(p, dtype=float).reshape(-1, 3)
    z = (np.asarray(x, dtype=float)[:, None] - p[:, 1]) / p[:, 2]
    return (p[:, 0] * np.exp(-(z**2))).sum(axis=1)


def jacobian(x: np.ndarray, p: np.ndarray) -> np.ndarray:
    """d model / d p, shape (len(x), len(p))."""
    p = np.asarray(p, dtype=float).reshape(-1, 3)
    x = np.asarray(x, dtype=float)[:, None]
    a, b, c = p[:, 0], p[:, 1], p[:, 2]
    z = (x - b) / c
    e = np.exp(-(z**2))
    j = np.empty((x.shape[0], p.shape[0], 3))
    j[:, :, 0] = e
    j[:, :, 1] = a * e * 2 * z / c
    j[:, :, 2] = a * e * 2 * z**2 / c
    return j.reshape(x.shape[0], -1)


def canonical(p: np.ndarray) -> np.ndarray:
    """|c|, then terms ordered by centre b descending (term 1 = base side, as in Table 1)."""
    q = np.asarray(p, dtype=float).reshape(-1, 3).copy()
    q[:, 2] = np.abs(q[:, 2])
    q = q[np.argsort(-q[:, 1], kind="stable")]
    return q.ravel()


def max_curve_diff(p: np.ndarray, q: np.ndarray, lo: float = 0.0, hi: float = 1.0, n: int = 401) -> float:
    """max |f_p - f_q| on [lo, hi]: the acceptance metric that does not suffer from the flat b1-c1 valley."""
    x = np.linspace(lo, hi, n)
    return float(np.max(np.abs(model(x, p) - model(x, q))))


# ------------------------------------------------------------------------------------------------ bounds
@dataclass
class Box:
    lo: np.ndarray
    hi: np.ndarray
    x_lo: float
    x_hi: float
    span: float
    c_min: float


def _box(x: np.ndarray, y: np.ndarray, n_terms: int, c_min: float) -> Box:
    x_lo, x_hi = float(np.min(x)), float(np.max(x))
    span = max(x_hi - x_lo, 1e-12)
    y_scale = max(float(np.max(np.abs(y))), 1e-12)
    lo = np.tile([0.0, x_lo - 0.5 * span, c_min * span], n_terms)
    hi = np.tile([3.0 * y_scale, x_hi + 0.5 * span, 3.0 * span], n_terms)
    return Box(lo, hi, x_lo, x_hi, span, c_min * span)


def admissible(p: np.ndarray, box: Box, y_scale: float) -> str:
    """'' if the canonical parameter vector ``p`` is an acceptable fit, else the reason it is not."""
    q = p.reshape(-1, 3)
    for i, (a, b, c) in enumerate(q, start=1):
        if not np.all(np.isfinite((a, b, c))):
            return "non-finite coefficient"
        if a < 0:
            return f"negative amplitude a{i}"
        if c <= box.c_min * (1 + 1e-3):
            return f"c{i} -> 0 spike"
        if a < 1e-3 * y_scale:
            return f"vanishing term {i}"
        if a >= box.hi[0] * (1 - 1e-6) or c >= box.hi[2] * (1 - 1e-6):
            return f"term {i} at an upper bound"
        eps = 1e-6 * box.span
        lo_b, hi_b = box.lo[1] + eps, box.hi[1] - eps
        if i > 1:  # only the base-side term may centre beyond the data (its flank is the rise)
            lo_b, hi_b = box.x_lo - 0.1 * box.span, box.x_hi + 0.1 * box.span
        if not (lo_b < b < hi_b):
            return f"centre b{i} outside the data"
    for i in range(len(q)):
        for j in range(i + 1, len(q)):
            if abs(q[i, 1] - q[j, 1]) < 0.02 * box.span and abs(q[i, 2] - q[j, 2]) < 0.1 * max(q[i, 2], q[j, 2]):
                return f"duplicate terms {i + 1} and {j + 1}"
    return ""


# ------------------------------------------------------------------------------------------------ starts
def _peel(x: np.ndarray, y: np.ndarray, n_terms: int, box: Box) -> np.ndarray:
    """Put a term at the residual's maximum with the width of its a/e level, subtract, repeat."""
    r = np.array(y, dtype=float)
    out = []
    for _ in range(n_terms):
        k = int(np.argmax(r))
        a = max(float(r[k]), 1e-3)
        below = r < a / math.e
        widths = []
        left = np.nonzero(below[:k])[0]
        right = np.nonzero(below[k:])[0]
        if left.size:
            widths.append(x[k] - x[left[-1]])
        if right.size:
            widths.append(x[k + right[0]] - x[k])
        c = float(np.mean(widths)) if widths else 0.5 * box.span
        c = float(np.clip(c, 2 * box.c_min, box.span))
        out += [a, float(x[k]), c]
        r = r - a * np.exp(-(((x - x[k]) / c) ** 2))
    return np.array(out)


def _starts(x: np.ndarray, y: np.ndarray, n_terms: int, box: Box, rng: np.random.Generator, n_random: int,
            deterministic: bool = True):
    y_max = max(float(np.max(y)), 1e-3)
    lo, span = box.x_lo, box.span
    det = []
    if n_terms == 2:
        rows = np.array(list(TABLE1.values()))
        for p in [rows.mean(axis=0), *rows]:
            q = p.copy()
            q[0::3] *= y_max
            q[1::3] = lo + q[1::3] * span
            q[2::3] *= span
            det.append(q)
    det.append(_peel(x, y, n_terms, box))
    base = [y_max, lo + 0.95 * span, 0.4 * span]
    if n_terms == 1:
        det.append(np.array(base))
    else:
        # a grid over the anterior terms below a broad base-side rise
        for width in (0.08, 0.18):
            for shift in (0.0, 0.5):
                centres = lo + span * (np.arange(n_terms - 1) + 0.5 + shift) / (n_terms - 0.5)
                p = list(base)
                for b in centres:
                    p += [0.35 * y_max, float(b), width * span]
                det.append(np.array(p))
    if not deterministic:
        det = []
    for _ in range(n_random):
        p = np.column_stack([rng.uniform(0.05, 1.0, n_terms) * y_max, lo + rng.uniform(0, 1, n_terms) * span,
                             rng.uniform(0.05, 0.6, n_terms) * span]).ravel()
        det.append(p)
    for p in det:
        yield np.clip(p, box.lo + 1e-9, box.hi - 1e-9)


# ------------------------------------------------------------------------------------------------ fitting
@dataclass
class Attempt:
    start: np.ndarray
    p: np.ndarray
    sse: float
    status: int
    reason: str
    active: np.ndarray = field(default_factory=lambda: np.zeros(0, bool))


def fit_once(x: np.ndarray, y: np.ndarray, p0: np.ndarray, method: str, box: Box | None = None,
             tol: float = 1e-10, max_nfev: int | None = None) -> Attempt:
    """One least-squares run from ``p0``; the result is canonicalised and classified (``reason`` '' = good)."""
    n_terms = len(p0) // 3
    if box is None:
        box = _box(x, y, n_terms, 0.02)
    y_scale = max(float(np.max(np.abs(y))), 1e-12)

    def res(p):
        return model(x, p) - y

    def jac(p):
        return jacobian(x, p)

    kw = dict(jac=jac, ftol=tol, xtol=tol, gtol=tol, max_nfev=max_nfev)
    try:
        with warnings.catch_warnings(), np.errstate(all="ignore"):
            warnings.simplefilter("ignore")
            if method == "lm":
                r = least_squares(res, p0, method="lm", **kw)
            else:
                r = least_squares(res, p0, method=method, bounds=(box.lo, box.hi), x_scale="jac", **kw)
    except (ValueError, np.linalg.LinAlgError) as exc:
        return Attempt(p0, p0, math.inf, -1, f"solver error: {exc}")
    p = canonical(r.x)
    sse = float(np.sum(res(p) ** 2))
    if r.status <= 0:
        reason = "no convergence"
    elif method == "lm":
        # LM is unbounded: classify it against the same box as the bounded methods
        reason = admissible(p, box, y_scale)
    else:
        reason = admissible(p, box, y_scale)
    order = np.argsort(-np.asarray(r.x).reshape(-1, 3)[:, 1], kind="stable")
    active = np.zeros(len(p), bool)
    if method != "lm":
        active = (np.asarray(r.active_mask).reshape(-1, 3)[order] != 0).ravel()
    return Attempt(np.asarray(p0), p, sse if np.isfinite(sse) else math.inf, int(r.status), reason, active)


def fit_gauss(x, y, n_terms: int = 2, *, method: str = "trf", n_random: int = 24, agree: int = 3,
              min_starts: int = 4, c_min: float = 0.02, rng: np.random.Generator | int | None = 0,
              tol: float = 1e-10, deterministic: bool = True) -> GaussFit | FailedFit:
    """Multi-start bounded fit of ``n_terms`` Gaussians to (x, y); see the module docstring.

    ``c_min`` is the smallest admissible width as a fraction of the x span (0.02 = two point spacings
    of a 100-point contour). ``agree`` admissible starts in the best basin end the search early
    (after at least ``min_starts``); ``agree=0`` runs every start. ``deterministic=False`` uses only the
    random starts (for the benchmarks).
    """
    x = np.asarray(x, dtype=float)
    y = np.asarray(y, dtype=float)
    if x.shape != y.shape or x.ndim != 1:
        raise ValueError("x and y must be 1-D arrays of the same length")
    if method not in METHODS:
        raise ValueError(f"method must be one of {METHODS}, got {method!r}")
    m_all = 3 * n_terms
    if x.size <= m_all:
        return FailedFit(f"{x.size} points cannot determine {m_all} coefficients; use fewer --terms")
    if not (np.all(np.isfinite(x)) and np.all(np.isfinite(y))):
        return FailedFit("the data contain NaN or inf")
    rng = rng if isinstance(rng, np.random.Generator) else np.random.default_rng(rng)
    box = _box(x, y, n_terms, c_min)
    y_scale = max(float(np.max(np.abs(y))), 1e-12)
    best: Attempt | None = None
    best_bad: Attempt | None = None
    good: list[Attempt] = []
    n_run = 0
    reasons: dict[str, int] = {}
    for p0 in _starts(x, y, n_terms, box, rng, n_random, deterministic):
        a = fit_once(x, y, p0, method, box, tol=tol)
        n_run += 1
        if a.reason:
            key = next((k for k in ("spike", "vanishing", "duplicate", "bound", "outside", "negative",
                                    "convergence", "solver", "non-finite") if k in a.reason), a.reason)
            reasons[key] = reasons.get(key, 0) + 1
            if best_bad is None or a.sse < best_bad.sse:
                best_bad = a
        else:
            good.append(a)
            if best is None or a.sse < best.sse:
                best = a
        if agree and best is not None and n_run >= min_starts:
            if sum(_same(g, best, box) for g in good) >= agree:
                break
    if best is None:
        why = ", ".join(f"{k}: {v}" for k, v in sorted(reasons.items()))
        return FailedFit(f"no admissible {n_terms}-term fit from {n_run} starts ({why}); "
                         f"try fewer --terms or check the contour",
                         best=None if best_bad is None else best_bad.p, n_starts=n_run)
    n_basin = sum(_same(g, best, box) for g in good)
    return _summarise(x, y, best, method, n_run, n_basin, box, y_scale)


def _same(a: Attempt, b: Attempt, box: Box) -> bool:
    return abs(a.sse - b.sse) <= 1e-6 * b.sse + 1e-14 and \
        max_curve_diff(a.p, b.p, box.x_lo, box.x_hi, 101) < 1e-4 * max(1.0, box.span)


def goodness(x: np.ndarray, y: np.ndarray, p: np.ndarray, at_bound: np.ndarray | None = None) -> dict:
    """MATLAB-style goodness of fit of ``p``: sse, r2, dfe, rmse, rmse_n, stderr, aic, bic."""
    n = x.size
    r = model(x, p) - y
    sse = float(np.sum(r**2))
    sst = float(np.sum((y - y.mean()) ** 2))
    at_bound = np.zeros(len(p), bool) if at_bound is None else np.asarray(at_bound, bool)
    m = int(len(p) - at_bound.sum())  # MATLAB: coefficients at a bound are not counted
    dfe = max(n - m, 1)
    s2 = sse / dfe
    j = jacobian(x, p)[:, ~at_bound]
    stderr = np.full(len(p), np.nan)
    try:
        cov = s2 * np.linalg.inv(j.T @ j)
        stderr[~at_bound] = np.sqrt(np.clip(np.diag(cov), 0, None))
    except np.linalg.LinAlgError:
        pass
    # log-likelihood of iid normal residuals with the variance estimated (k = m + 1)
    sse_floor = max(sse, n * 1e-300)
    k = m + 1
    aic = n * math.log(sse_floor / n) + 2 * k
    bic = n * math.log(sse_floor / n) + k * math.log(n)
    return dict(sse=sse, sst=sst, r2=1 - sse / sst if sst > 0 else float("nan"), dfe=dfe,
                rmse=math.sqrt(s2), rmse_n=math.sqrt(sse / n), stderr=stderr, aic=aic, bic=bic, m=m)


def _summarise(x, y, best: Attempt, method, n_run, n_basin, box, y_scale) -> GaussFit:
    g = goodness(x, y, best.p, best.active)
    terms = [GaussTerm(*map(float, t)) for t in best.p.reshape(-1, 3)]
    return GaussFit(terms=terms, r2=g["r2"], rmse=g["rmse"], rmse_n=g["rmse_n"], sse=g["sse"], n_points=int(x.size),
                    stderr=[float(s) for s in g["stderr"]], converged=True, aic=g["aic"], bic=g["bic"],
                    dfe=g["dfe"], method=method, n_starts=n_run, n_in_basin=n_basin)


@dataclass
class Selection:
    """Fits for each term count and the one the criterion chose."""

    best: GaussFit
    criterion: str
    table: dict[int, dict] = field(default_factory=dict)


def select_terms(x, y, max_terms: int = 4, criterion: str = "bic", rmse_tol: float = 0.01,
                 **kw) -> Selection | FailedFit:
    """Fit 1..max_terms terms and choose how many the contour needs.

    ``aic``/``bic``: the lowest information criterion. Both assume white residuals; an extracted
    contour's residuals are mostly systematic (model misfit, edge bias), so on clean photos they keep
    adding terms (docs/beakfit.md). ``rmse``: the fewest terms whose ``rmse`` is at most ``rmse_tol``
    (the extraction accuracy), else the lowest BIC.
    """
    if criterion not in ("aic", "bic", "rmse"):
        raise ValueError("criterion must be 'aic', 'bic' or 'rmse'")
    fits: dict[int, GaussFit] = {}
    table: dict[int, dict] = {}
    for n in range(1, max_terms + 1):
        f = fit_gauss(x, y, n, **kw)
        if f:
            fits[n] = f
            table[n] = {"sse": f.sse, "aic": f.aic, "bic": f.bic, "r2": f.r2}
        else:
            table[n] = {"failed": f.message}
    if not fits:
        return FailedFit("no admissible fit for any number of terms 1.." + str(max_terms))
    if criterion == "rmse":
        within = [n for n in sorted(fits) if fits[n].rmse <= rmse_tol]
        n_best = within[0] if within else min(fits, key=lambda n: fits[n].bic)
    else:
        n_best = min(fits, key=lambda n: getattr(fits[n], criterion))
    return Selection(fits[n_best], criterion, table)
