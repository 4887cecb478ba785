"""Main effects of a two-level screening design (Table 5) and the factor selection for the next design.

Conventions that reproduce the paper's Table 5 (research/doe.md):

- effect = mean(y at +1) - mean(y at -1);
- contribution % = effect^2 / sum(effect^2 over the design's factors) x 100 (= SS_factor / sum SS_factors):
  the residual is *not* in the denominator, and the percentages come from the unrounded effects.

The standardized effect of the Pareto chart (Fig. 7) is the t statistic of the main-effects model
coefficient, t = coef / SE(coef) with the residual of the unassigned columns (5 df for 6 factors in 12
runs); when the design leaves no residual, Lenth's pseudo standard error stands in (Lenth 1989).
"""

from __future__ import annotations

import logging
from dataclasses import dataclass

import numpy as np
from scipy import stats

from beakplanter.errors import FitError, InputError
from doe.formats import DesignTable, Factor, FactorSpace

log = logging.getLogger(__name__)


@dataclass
class ResponseEffects:
    response: str
    effects: dict[str, float]
    contribution_pct: dict[str, float]
    coef: dict[str, float]
    t: dict[str, float]
    p: dict[str, float]
    df_resid: int
    ms_resid: float | None
    ss_total: float
    t_crit: float
    method: str  # "residual" or "lenth"

    def ranked(self) -> list[str]:
        # ties (an exact fit makes every t infinite) are broken by the size of the effect
        return sorted(self.effects, key=lambda f: (-abs(np.nan_to_num(self.t[f])), -abs(self.effects[f])))


def _lenth_pse(c: np.ndarray) -> float:
    s0 = 1.5 * np.median(np.abs(c))
    return float(1.5 * np.median(np.abs(c[np.abs(c) < 2.5 * s0]))) if s0 > 0 else 0.0


def main_effects(table: DesignTable, response: str, alpha: float = 0.05) -> ResponseEffects:
    """Effects, contributions and standardized effects of one response of a two-level design."""
    col = table.response_name(response)
    y = table.response(col)
    x = table.coded
    names = table.names
    if not np.all(np.isin(x, (-1.0, 1.0))):
        bad = names[int(np.flatnonzero(~np.all(np.isin(x, (-1.0, 1.0)), axis=0))[0])]
        raise InputError(f"{table.source}: factor {bad} has levels other than -1/+1; main effects need a "
                         f"two-level design (use 'doe fit' for a response surface design)")
    n, k = x.shape
    effects = {}
    for j, f in enumerate(names):
        hi, lo = y[x[:, j] == 1.0], y[x[:, j] == -1.0]
        if hi.size == 0 or lo.size == 0:
            raise InputError(f"{table.source}: factor {f} is never at one of its levels; it has no effect to estimate")
        effects[f] = float(hi.mean() - lo.mean())
    e2 = np.array([effects[f] ** 2 for f in names])
    total = float(e2.sum())
    contribution = {f: (float(100.0 * effects[f] ** 2 / total) if total > 0 else 0.0) for f in names}

    X = np.column_stack([np.ones(n), x])
    if np.linalg.matrix_rank(X) < k + 1:
        raise FitError(f"{table.source}: the factor columns are not independent; the main effects are aliased")
    beta, *_ = np.linalg.lstsq(X, y, rcond=None)
    resid = y - X @ beta
    df_resid = n - k - 1
    ss_total = float(np.sum((y - y.mean()) ** 2))
    # the same value in every run (to round-off): no effect is estimable against anything, so no t or p
    constant = ss_total <= n * (1e-12 * float(np.max(np.abs(y)))) ** 2
    xtx_inv = np.linalg.inv(X.T @ X)
    coef = {f: float(beta[j + 1]) for j, f in enumerate(names)}
    if df_resid > 0:
        ms = float(resid @ resid / df_resid)
        if ms * df_resid <= 1e-24 * ss_total or constant:  # round-off of an exact fit, not an error estimate
            ms = 0.0
        if ms == 0.0 and not constant:
            log.warning("%s: %s: the main effects reproduce every run exactly; standardized effects are undefined",
                        table.source, col)
        se = np.sqrt(ms * np.diag(xtx_inv)[1:])
        with np.errstate(divide="ignore", invalid="ignore"):
            t = beta[1:] / se if ms > 0 else np.where(beta[1:] == 0, 0.0, np.inf * np.sign(beta[1:]))
        p = 2 * stats.t.sf(np.abs(t), df_resid)
        t_crit = float(stats.t.ppf(1 - alpha / 2, df_resid))
        method = "residual"
    else:
        ms = None
        pse = _lenth_pse(beta[1:])
        d = max(k / 3.0, 1.0)
        t = beta[1:] / pse if pse > 0 else np.zeros(k)
        p = 2 * stats.t.sf(np.abs(t), d)
        t_crit = float(stats.t.ppf(1 - alpha / 2, d))
        method = "lenth"
        log.warning("%s: %s: no residual degrees of freedom; standardized effects use Lenth's pseudo standard error",
                    table.source, col)
    if constant:
        log.warning("%s: %s is the same in every run; it has no effects, and no t or p is reported", table.source, col)
        effects = {f: 0.0 for f in names}
        contribution = {f: 0.0 for f in names}
        t = p = np.full(k, np.nan)
    return ResponseEffects(col, effects, contribution, coef, {f: float(v) for f, v in zip(names, t, strict=True)},
                           {f: float(v) for f, v in zip(names, p, strict=True)}, df_resid, ms, ss_total, t_crit,
                           method)


def effects_document(table: DesignTable, results: list[ResponseEffects], alpha: float) -> dict:
    """The ``doe.effects/1`` body (schema and provenance are added by the writer)."""
    return {
        "alpha": alpha,
        "runs": table.n_runs,
        "factors": {k: {"low": lo, "high": hi} for k, (lo, hi) in table.factors.items()},
        "fixed": dict(table.fixed),
        "responses": {
            r.response: {
                "factors": {f: {"effect": r.effects[f], "contribution_pct": r.contribution_pct[f], "coef": r.coef[f],
                                "t": r.t[f], "p": r.p[f]} for f in r.effects},
                "ranking": r.ranked(),
                "df_resid": r.df_resid,
                "ms_resid": r.ms_resid,
                "ss_total": r.ss_total,
                "t_crit": r.t_crit,
                "standardized_by": r.method,
            }
            for r in results
        },
    }


def _centre(level: dict) -> float:
    return float(f"{(float(level['low']) + float(level['high'])) / 2.0:.12g}")


def select_factors(doc: dict, top: int, response: str | None = None) -> tuple[FactorSpace, list[str]]:
    """The ``top`` factors by contribution (mean over responses, or one response); the rest fixed at their centre.

    Returns the factor space for the next design (selected factors in their original order) and the ranking.
    """
    factors = doc["factors"]
    responses = doc["responses"]
    if response is not None:
        from doe.formats import resolve_response

        col = resolve_response(response)
        if col not in responses:
            raise InputError(f"effects file has no response {response!r} (has: {', '.join(responses)})")
        chosen = [col]
    else:
        chosen = list(responses)
    if not 1 <= top <= len(factors):
        raise InputError(f"--top must be between 1 and the number of factors ({len(factors)}), got {top}")
    score = {f: float(np.mean([responses[r]["factors"][f]["contribution_pct"] for r in chosen])) for f in factors}
    ranking = sorted(factors, key=lambda f: -score[f])
    keep = set(ranking[:top])
    if top < len(ranking) and np.isclose(score[ranking[top - 1]], score[ranking[top]]):
        log.warning("factors %s and %s tie on contribution (%.4g %%); kept %s", ranking[top - 1], ranking[top],
                    score[ranking[top]], ranking[top - 1])
    space = FactorSpace(
        {f: Factor(float(v["low"]), float(v["high"])) for f, v in factors.items() if f in keep},
        # 12 significant digits: 0.969, not 0.9690000000000001, for a centre far above float noise
        {**{f: _centre(v) for f, v in factors.items() if f not in keep},
         **{k: float(v) for k, v in doc.get("fixed", {}).items()}},
    )
    return space, ranking
